//! Reading a recording, refusing anything incomplete or inconsistent.

use std::path::{Path, PathBuf};

use egonav_core::math::Isometry3;
use egonav_core::{CameraMount, PinholeIntrinsics, PoseTrack, RgbdFrame, SemanticClass};

use crate::error::io;
use crate::manifest::Manifest;
use crate::tables::{FrameRow, parse_frames, parse_poses, pose_track, read_table};
use crate::{RecordingError, RecordingInfo, Result, layout};

/// The PNG end chunk: length 0, "IEND", CRC. A file that does not end with it was cut short.
const PNG_END: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];

/// An open recording: manifest and tables are parsed and checked at open; images are decoded
/// (and checked) when a frame is read.
#[derive(Debug)]
pub struct RecordingReader {
    dir: PathBuf,
    manifest: Manifest,
    info: RecordingInfo,
    poses: PoseTrack,
    frames: Vec<FrameRow>,
    partial_tail: bool,
}

impl RecordingReader {
    /// Opens a finished recording. Refuses an unfinished one, a manifest of another version,
    /// malformed or truncated tables, counts that disagree with the manifest, non-increasing time
    /// stamps, and missing images.
    pub fn open(dir: impl Into<PathBuf>) -> Result<Self> {
        Self::open_with(dir.into(), false)
    }

    /// Opens a recording whose writer did not finish (crashed or still running): its complete
    /// rows, dropping at most a partial last line per table.
    pub fn open_unfinished(dir: impl Into<PathBuf>) -> Result<Self> {
        Self::open_with(dir.into(), true)
    }

    fn open_with(dir: PathBuf, unfinished_ok: bool) -> Result<Self> {
        let manifest_path = dir.join(layout::MANIFEST);
        let text = std::fs::read_to_string(&manifest_path).map_err(io(&manifest_path))?;
        let manifest = Manifest::parse(&text, &manifest_path)?;
        if !manifest.complete && !unfinished_ok {
            return Err(RecordingError::Unfinished { path: manifest_path });
        }
        let info = manifest.info(&manifest_path)?;
        let allow_partial = !manifest.complete;
        let poses_path = dir.join(layout::POSES);
        let frames_path = dir.join(layout::FRAMES);
        let pose_table = read_table(&poses_path, layout::POSES_HEADER, allow_partial)?;
        let frame_table = read_table(&frames_path, layout::FRAMES_HEADER, allow_partial)?;
        let poses = parse_poses(&poses_path, &pose_table)?;
        let frames = parse_frames(&frames_path, &frame_table)?;
        if manifest.complete {
            for (path, field, stated, found) in [
                (&poses_path, "pose_count", manifest.pose_count, poses.len()),
                (&frames_path, "frame_count", manifest.frame_count, frames.len()),
            ] {
                if stated != Some(found as u64) {
                    return Err(RecordingError::Table {
                        path: path.clone(),
                        line: found + 1,
                        reason: format!(
                            "{found} rows, but the manifest's `{field}` is {}: the table is truncated or was edited",
                            stated.map_or("null".into(), |n| n.to_string())
                        ),
                    });
                }
            }
        }
        for row in &frames {
            for name in layout::frame_files(row.index) {
                let path = dir.join(&name);
                let len = std::fs::metadata(&path).map_err(|e| RecordingError::Image {
                    path: path.clone(),
                    reason: format!("listed in {} but unreadable: {e}", layout::FRAMES),
                })?;
                if len.len() < PNG_END.len() as u64 {
                    return Err(RecordingError::Image {
                        path,
                        reason: format!("{} bytes: truncated", len.len()),
                    });
                }
            }
        }
        let poses = pose_track(&poses_path, poses)?;
        Ok(Self {
            dir,
            manifest,
            info,
            poses,
            frames,
            partial_tail: pose_table.partial_tail || frame_table.partial_tail,
        })
    }

    /// The manifest as stored.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The recording's info (camera, mounts, rates, source).
    pub fn info(&self) -> &RecordingInfo {
        &self.info
    }

    /// The camera intrinsics.
    pub fn intrinsics(&self) -> &PinholeIntrinsics {
        &self.info.intrinsics
    }

    /// The camera's mount on the rig.
    pub fn camera_mount(&self) -> &CameraMount {
        &self.info.camera_mount
    }

    /// The rig's pose track.
    pub fn poses(&self) -> &PoseTrack {
        &self.poses
    }

    /// The rig pose at `t`, interpolated; `None` outside the pose table's span.
    pub fn pose_at(&self, t: f64) -> Option<Isometry3> {
        self.poses.at(t)
    }

    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// Time stamp of frame `index`.
    pub fn frame_stamp(&self, index: usize) -> Option<f64> {
        self.frames.get(index).map(|f| f.t)
    }

    /// Index of the last frame captured at or before `t`.
    pub fn frame_index_at(&self, t: f64) -> Option<usize> {
        self.frames.partition_point(|f| f.t <= t).checked_sub(1)
    }

    /// Whether a partial last row was dropped (unfinished recordings only).
    pub fn had_partial_tail(&self) -> bool {
        self.partial_tail
    }

    /// The recording's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Decodes frame `index`, refusing truncated or corrupt images, images whose size or pixel
    /// type disagrees with the manifest, and semantic values that are not class indices.
    pub fn frame(&self, index: usize) -> Result<RgbdFrame> {
        let row = self.frames.get(index).ok_or_else(|| RecordingError::InvalidInput {
            path: self.dir.clone(),
            reason: format!("frame {index} out of range (the recording has {})", self.frames.len()),
        })?;
        let paths = layout::frame_files(row.index).map(|name| self.dir.join(name));
        let mut bytes: [Vec<u8>; 3] = Default::default();
        for (b, path) in bytes.iter_mut().zip(&paths) {
            *b = std::fs::read(path).map_err(io(path))?;
        }
        let [rgb, depth, semantic] = &bytes;
        let [rgb_path, depth_path, semantic_path] = &paths;
        decode_frame(
            row.t,
            &self.info.intrinsics,
            [(rgb, rgb_path), (depth, depth_path), (semantic, semantic_path)],
        )
    }

    /// Decodes every frame, so a damaged image anywhere is found now rather than mid-training.
    pub fn verify(&self) -> Result<()> {
        (0..self.frames.len()).try_for_each(|i| self.frame(i).map(drop))
    }
}

/// Decodes one frame from the bytes of its three PNG images, `(bytes, path)` for RGB, depth and
/// semantic, as [`RecordingReader::frame`] reads them: each must end with the PNG end chunk, have
/// the size of `intrinsics` (checked from the header, before any pixel is decoded) and the pixel
/// type of its kind, and semantic values must be class indices. `t` is the frame's time stamp;
/// the paths name the images in errors.
pub fn decode_frame(
    t: f64,
    intrinsics: &PinholeIntrinsics,
    images: [(&[u8], &Path); 3],
) -> Result<RgbdFrame> {
    let [(rgb_bytes, rgb_path), (depth_bytes, depth_path), (semantic_bytes, semantic_path)] = images;
    let rgb = match decode_png(rgb_bytes, rgb_path, intrinsics)? {
        image::DynamicImage::ImageRgb8(img) => img.pixels().map(|p| p.0).collect(),
        _ => return Err(wrong_type(rgb_path.to_owned(), "8-bit RGB")),
    };
    let depth = match decode_png(depth_bytes, depth_path, intrinsics)? {
        image::DynamicImage::ImageLuma16(img) => {
            img.as_raw().iter().map(|mm| f32::from(*mm) / 1000.0).collect()
        }
        _ => return Err(wrong_type(depth_path.to_owned(), "16-bit grey (millimetres)")),
    };
    let semantic: Vec<u8> = match decode_png(semantic_bytes, semantic_path, intrinsics)? {
        image::DynamicImage::ImageLuma8(img) => {
            let raw = img.into_raw();
            if let Some((i, c)) =
                raw.iter().enumerate().find(|(_, c)| usize::from(**c) >= SemanticClass::COUNT)
            {
                return Err(RecordingError::Image {
                    path: semantic_path.to_owned(),
                    reason: format!("pixel {i} has class {c}; classes are 0..{}", SemanticClass::COUNT),
                });
            }
            raw
        }
        _ => return Err(wrong_type(semantic_path.to_owned(), "8-bit grey (class index)")),
    };
    RgbdFrame::new(t, *intrinsics, rgb, depth, semantic)
        .map_err(|e| RecordingError::Image { path: rgb_path.to_owned(), reason: e.to_string() })
}

/// Decodes one PNG, refusing it before decoding pixels when its header's size is not the
/// camera's (so a damaged header cannot make the reader allocate for a huge image).
fn decode_png(bytes: &[u8], path: &Path, k: &PinholeIntrinsics) -> Result<image::DynamicImage> {
    use image::ImageDecoder as _;
    if !bytes.ends_with(&PNG_END) {
        return Err(RecordingError::Image {
            path: path.to_owned(),
            reason: format!("{} bytes and no PNG end chunk: truncated", bytes.len()),
        });
    }
    let corrupt = |e: image::ImageError| RecordingError::Image {
        path: path.to_owned(),
        reason: format!("corrupt PNG: {e}"),
    };
    // `image`'s default limits (512 MiB) as `load_from_memory` applies them, for a manifest that
    // states a huge camera.
    let decoder =
        image::codecs::png::PngDecoder::with_limits(std::io::Cursor::new(bytes), image::Limits::default())
            .map_err(corrupt)?;
    let (width, height) = decoder.dimensions();
    if (width, height) != (k.width, k.height) {
        return Err(RecordingError::Image {
            path: path.to_owned(),
            reason: format!("{width}x{height} pixels, the manifest says {}x{}", k.width, k.height),
        });
    }
    image::DynamicImage::from_decoder(decoder).map_err(corrupt)
}

fn wrong_type(path: PathBuf, expected: &str) -> RecordingError {
    RecordingError::Image { path, reason: format!("wrong pixel type, expected {expected}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 == 1 { (c >> 1) ^ 0xedb8_8320 } else { c >> 1 };
            }
        }
        !c
    }

    fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
        let mut out = (data.len() as u32).to_be_bytes().to_vec();
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        let mut crc_input = kind.to_vec();
        crc_input.extend_from_slice(data);
        out.extend_from_slice(&crc32(&crc_input).to_be_bytes());
        out
    }

    #[test]
    fn a_png_header_of_another_size_is_refused_before_its_pixels_are_decoded() {
        // A valid header claiming 60000 × 60000 RGB (10 GB of pixels), two bytes of pixel data.
        let mut ihdr = 60_000u32.to_be_bytes().to_vec();
        ihdr.extend_from_slice(&60_000u32.to_be_bytes());
        ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        png.extend(chunk(b"IHDR", &ihdr));
        png.extend(chunk(b"IDAT", &[0x78, 0x9c]));
        png.extend(chunk(b"IEND", &[]));
        assert!(png.ends_with(&PNG_END));
        let k = PinholeIntrinsics::d455(16, 12);
        let path = Path::new("walk/rgb/000000.png");
        let images: [(&[u8], &Path); 3] = [(&png, path), (&png, path), (&png, path)];
        let err = decode_frame(0.0, &k, images).unwrap_err().to_string();
        assert!(err.contains("walk/rgb/000000.png") && err.contains("60000x60000 pixels"), "{err}");
        assert!(err.contains("16x12"), "{err}");
    }
}
