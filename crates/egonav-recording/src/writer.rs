//! Writing a recording, crash-safely, and resuming one a crash interrupted.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};

use egonav_core::{PinholeIntrinsics, RgbdFrame, StampedPose};
use image::ImageEncoder as _;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};

use crate::error::io;
use crate::manifest::Manifest;
use crate::tables::{frame_row, parse_frames, parse_poses, pose_row, read_table};
use crate::{RecordingError, RecordingInfo, Result, layout};

/// How durable each write is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WriterOptions {
    /// fsync every image before it is renamed into place and the tables after every frame, so a
    /// power cut (not only a crash of the process) keeps what was reported written (`true`).
    pub sync: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self { sync: true }
    }
}

/// Writes one recording. Dropping it without [`Self::finish`] leaves an unfinished recording that
/// [`RecordingWriter::resume`] continues.
#[derive(Debug)]
pub struct RecordingWriter {
    dir: PathBuf,
    manifest: Manifest,
    intrinsics: PinholeIntrinsics,
    poses: File,
    frames: File,
    pose_count: u64,
    frame_count: u64,
    last_pose_t: Option<f64>,
    last_frame_t: Option<f64>,
    options: WriterOptions,
}

/// Writes `bytes` to `path` atomically (`egonav_fsio`), durably when `sync`.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8], sync: bool) -> Result<()> {
    let written = if sync {
        egonav_fsio::write_atomic(path, bytes)
    } else {
        egonav_fsio::write_atomic_unsynced(path, bytes)
    };
    written.map_err(|e| RecordingError::Io { path: e.path, source: e.source })
}

fn png(width: u32, height: u32, bytes: &[u8], color: image::ExtendedColorType) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(bytes, width, height, color)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

/// Metres to the format's 16-bit millimetres; beyond 65.535 m there is no return (0).
fn depth_to_mm(d: f32) -> u16 {
    let mm = (d * 1000.0).round();
    if mm > 0.0 && mm <= f32::from(u16::MAX) { mm as u16 } else { 0 }
}

impl RecordingWriter {
    /// Starts a recording in `dir`, which must not exist or be empty.
    pub fn create(dir: impl Into<PathBuf>, info: &RecordingInfo, options: WriterOptions) -> Result<Self> {
        let dir = dir.into();
        let invalid = |reason: String| RecordingError::InvalidInput { path: dir.clone(), reason };
        info.intrinsics.validate().map_err(|e| invalid(e.to_string()))?;
        if dir.exists() && std::fs::read_dir(&dir).map_err(io(&dir))?.next().is_some() {
            return Err(invalid("exists and is not empty: resume it, or choose another directory".into()));
        }
        for sub in [layout::RGB_DIR, layout::DEPTH_DIR, layout::SEMANTIC_DIR] {
            std::fs::create_dir_all(dir.join(sub)).map_err(io(dir.join(sub)))?;
        }
        let sync = options.sync;
        write_atomic(&dir.join(layout::POSES), format!("{}\n", layout::POSES_HEADER).as_bytes(), sync)?;
        write_atomic(&dir.join(layout::FRAMES), format!("{}\n", layout::FRAMES_HEADER).as_bytes(), sync)?;
        let manifest = Manifest::new(info);
        // The manifest goes last: a directory without one was never a recording.
        write_manifest(&dir, &manifest, sync)?;
        Self::open_tables(dir, manifest, info.intrinsics, options, 0, 0, None, None)
    }

    #[allow(clippy::too_many_arguments)]
    fn open_tables(
        dir: PathBuf,
        manifest: Manifest,
        intrinsics: PinholeIntrinsics,
        options: WriterOptions,
        pose_count: u64,
        frame_count: u64,
        last_pose_t: Option<f64>,
        last_frame_t: Option<f64>,
    ) -> Result<Self> {
        let append = |name: &str| {
            let path = dir.join(name);
            OpenOptions::new().append(true).open(&path).map_err(io(path))
        };
        Ok(Self {
            poses: append(layout::POSES)?,
            frames: append(layout::FRAMES)?,
            dir,
            manifest,
            intrinsics,
            pose_count,
            frame_count,
            last_pose_t,
            last_frame_t,
            options,
        })
    }

    /// Continues an unfinished recording: cuts a partial last row off each table, removes images
    /// no row refers to (and temp files), and appends after the last complete row.
    pub fn resume(dir: impl Into<PathBuf>, options: WriterOptions) -> Result<Self> {
        let dir = dir.into();
        let manifest_path = dir.join(layout::MANIFEST);
        let text = std::fs::read_to_string(&manifest_path).map_err(io(&manifest_path))?;
        let manifest = Manifest::parse(&text, &manifest_path)?;
        if manifest.complete {
            return Err(RecordingError::InvalidInput {
                path: dir,
                reason: "the recording is finished; nothing to resume".into(),
            });
        }
        let intrinsics = manifest.intrinsics(&manifest_path)?;
        let poses_path = dir.join(layout::POSES);
        let frames_path = dir.join(layout::FRAMES);
        let pose_table = read_table(&poses_path, layout::POSES_HEADER, true)?;
        let frame_table = read_table(&frames_path, layout::FRAMES_HEADER, true)?;
        let poses = parse_poses(&poses_path, &pose_table)?;
        let frames = parse_frames(&frames_path, &frame_table)?;
        for (path, table) in [(&poses_path, &pose_table), (&frames_path, &frame_table)] {
            let file = OpenOptions::new().write(true).open(path).map_err(io(path))?;
            file.set_len(table.complete_len).map_err(io(path))?;
            file.sync_all().map_err(io(path))?;
        }
        // Images beyond the last row (written before a crash, never listed) and temp files.
        let listed = frames.len() as u64;
        for sub in [layout::RGB_DIR, layout::DEPTH_DIR, layout::SEMANTIC_DIR] {
            let sub_dir = dir.join(sub);
            for entry in std::fs::read_dir(&sub_dir).map_err(io(&sub_dir))? {
                let path = entry.map_err(io(&sub_dir))?.path();
                let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
                let index = name.strip_suffix(".png").and_then(|s| s.parse::<u64>().ok());
                if index.is_none_or(|i| i >= listed) {
                    std::fs::remove_file(&path).map_err(io(&path))?;
                }
            }
        }
        Self::open_tables(
            dir,
            manifest,
            intrinsics,
            options,
            poses.len() as u64,
            listed,
            poses.last().map(|p| p.t),
            frames.last().map(|f| f.t),
        )
    }

    /// Appends a pose; time stamps must increase strictly.
    pub fn write_pose(&mut self, pose: &StampedPose) -> Result<()> {
        let finite = pose.t.is_finite() && pose.world_from_rig.to_homogeneous().iter().all(|v| v.is_finite());
        if !finite {
            return Err(RecordingError::InvalidInput {
                path: self.dir.join(layout::POSES),
                reason: format!("pose at t = {} is not finite", pose.t),
            });
        }
        if let Some(previous) = self.last_pose_t
            && pose.t <= previous
        {
            return Err(RecordingError::NonMonotonic {
                path: self.dir.join(layout::POSES),
                line: self.pose_count as usize + 2,
                t: pose.t,
                previous,
            });
        }
        let path = self.dir.join(layout::POSES);
        self.poses.write_all(pose_row(pose).as_bytes()).map_err(io(path))?;
        self.last_pose_t = Some(pose.t);
        self.pose_count += 1;
        Ok(())
    }

    /// Appends a frame (its images first, then its row); returns its index.
    pub fn write_frame(&mut self, frame: &RgbdFrame) -> Result<u64> {
        let frames_path = self.dir.join(layout::FRAMES);
        if frame.intrinsics() != &self.intrinsics {
            return Err(RecordingError::InvalidInput {
                path: frames_path,
                reason: format!(
                    "frame intrinsics {:?} differ from the manifest's {:?}",
                    frame.intrinsics(),
                    self.intrinsics
                ),
            });
        }
        if let Some(previous) = self.last_frame_t
            && frame.stamp() <= previous
        {
            return Err(RecordingError::NonMonotonic {
                path: frames_path,
                line: self.frame_count as usize + 2,
                t: frame.stamp(),
                previous,
            });
        }
        let index = self.frame_count;
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let rgb: Vec<u8> = frame.rgb().iter().flatten().copied().collect();
        let depth: Vec<u8> = frame.depth().iter().flat_map(|d| depth_to_mm(*d).to_ne_bytes()).collect();
        let encoded = [
            png(w, h, &rgb, image::ExtendedColorType::Rgb8),
            png(w, h, &depth, image::ExtendedColorType::L16),
            png(w, h, frame.semantic(), image::ExtendedColorType::L8),
        ];
        for (name, bytes) in layout::frame_files(index).iter().zip(encoded) {
            let path = self.dir.join(name);
            let bytes = bytes.map_err(|reason| RecordingError::Image { path: path.clone(), reason })?;
            write_atomic(&path, &bytes, self.options.sync)?;
        }
        self.frames.write_all(frame_row(index, frame.stamp()).as_bytes()).map_err(io(&frames_path))?;
        if self.options.sync {
            self.frames.sync_data().map_err(io(&frames_path))?;
            let poses_path = self.dir.join(layout::POSES);
            self.poses.sync_data().map_err(io(poses_path))?;
        }
        self.frame_count += 1;
        self.last_frame_t = Some(frame.stamp());
        Ok(index)
    }

    /// Frames written so far.
    pub fn frame_count(&self) -> u64 {
        self.frame_count
    }

    /// Poses written so far.
    pub fn pose_count(&self) -> u64 {
        self.pose_count
    }

    /// The recording's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Flushes the tables and marks the recording complete with its counts.
    pub fn finish(mut self) -> Result<Manifest> {
        for (file, name) in [(&self.poses, layout::POSES), (&self.frames, layout::FRAMES)] {
            file.sync_all().map_err(io(self.dir.join(name)))?;
        }
        self.manifest.complete = true;
        self.manifest.frame_count = Some(self.frame_count);
        self.manifest.pose_count = Some(self.pose_count);
        write_manifest(&self.dir, &self.manifest, true)?;
        Ok(self.manifest)
    }
}

fn write_manifest(dir: &Path, manifest: &Manifest, sync: bool) -> Result<()> {
    let path = dir.join(layout::MANIFEST);
    let mut text = serde_json::to_string_pretty(manifest)
        .map_err(|e| RecordingError::InvalidInput { path: path.clone(), reason: e.to_string() })?;
    text.push('\n');
    write_atomic(&path, text.as_bytes(), sync)
}
