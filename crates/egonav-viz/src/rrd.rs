//! Writing `.rrd` files: one rerun recording stream per file, written whole or not at all, and
//! the conversions every recording shares (poses, colours, camera images, the VM, paths).

use std::path::{Path, PathBuf};

use egonav_core::math::{Isometry3, Real, UnitQuaternion};
use egonav_core::{PinholeIntrinsics, RgbdFrame, SemanticClass, Trajectory};
use egonav_vm::VisualMemory;
use egonav_vm::panorama::{CHANNEL_RANGE, CHANNEL_RGB, CHANNEL_SEMANTIC, COLS, ROWS};
use re_sdk::{RecordingStream, RecordingStreamBuilder};
use re_sdk_types::archetypes::{
    AnnotationContext, DepthImage, Image, Pinhole, SegmentationImage, Transform3D, ViewCoordinates,
};
use re_sdk_types::components::Color;
use re_sdk_types::datatypes::{ChannelDatatype, ImageFormat, Quaternion};

use crate::{Result, VizError, entity};

/// The application id every recording carries (the viewer groups recordings by it).
pub const APPLICATION_ID: &str = "egonav";
/// The timeline of bench and walk recordings: simulated (or recorded) time, s.
pub const SIM_TIME: &str = "sim_time";
/// Height at which futures are drawn above the floor, m.
pub const FUTURE_Z: Real = 0.05;

/// An `.rrd` file being written: the stream writes to `FILE.rrd.partial`, and
/// [`RrdFile::finish`] flushes it and renames it into place, so a run that dies leaves no
/// half-written recording under the final name.
pub struct RrdFile {
    stream: Option<RecordingStream>,
    partial: PathBuf,
    path: PathBuf,
}

impl RrdFile {
    /// Starts a recording named `name` at `path`.
    pub fn create(path: &Path, name: &str) -> Result<Self> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .map_err(|e| VizError::Io { path: parent.to_path_buf(), message: e.to_string() })?;
        }
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        let stream = RecordingStreamBuilder::new(APPLICATION_ID)
            .recording_name(name)
            .save(&partial)
            .map_err(|e| VizError::Io { path: partial.clone(), message: e.to_string() })?;
        // Wall-clock stamps would make every recording of a run different; sim time is the clock.
        stream.set_log_time_enabled(false);
        let file = Self { stream: Some(stream), partial, path: path.to_path_buf() };
        // World frame: x forward, y left, z up, as the bench's.
        file.stream().log_static("world", &ViewCoordinates::RIGHT_HAND_Z_UP()).map_err(|e| file.error(e))?;
        Ok(file)
    }

    /// The stream to log to.
    pub fn stream(&self) -> &RecordingStream {
        // Taken only by `finish`, which consumes `self`.
        self.stream.as_ref().unwrap_or_else(|| unreachable!("the stream lives until finish"))
    }

    /// Where the finished recording goes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// An error of this file.
    pub fn error(&self, e: impl std::fmt::Display) -> VizError {
        VizError::Io { path: self.partial.clone(), message: e.to_string() }
    }

    /// Flushes everything logged, closes the file and moves it to its final name.
    pub fn finish(mut self) -> Result<PathBuf> {
        if let Some(stream) = self.stream.take() {
            stream.flush_blocking().map_err(|e| self.error(e))?;
            // Dropping the last handle closes the sink, which writes the footer and joins its
            // writer thread.
            drop(stream);
        }
        std::fs::rename(&self.partial, &self.path).map_err(|e| self.error(e))?;
        Ok(self.path.clone())
    }
}

impl Drop for RrdFile {
    fn drop(&mut self) {
        // Not finished: an error on the way. The partial file is no recording.
        if let Some(stream) = self.stream.take() {
            drop(stream);
            std::fs::remove_file(&self.partial).ok();
        }
    }
}

/// A rerun colour.
pub fn color([r, g, b]: [u8; 3], alpha: u8) -> Color {
    Color::from_unmultiplied_rgba(r, g, b, alpha)
}

/// A rotation as rerun's quaternion (xyzw).
pub fn quaternion(rotation: &UnitQuaternion) -> Quaternion {
    let q = rotation.coords;
    Quaternion::from_xyzw([q.x, q.y, q.z, q.w])
}

/// A pose as a rerun transform (the child's frame in the parent's).
pub fn transform(iso: &Isometry3) -> Transform3D {
    let t = iso.translation.vector;
    Transform3D::from_translation_rotation([t.x, t.y, t.z], quaternion(&iso.rotation))
}

/// The semantic classes with their map colours, for segmentation images and class ids.
pub fn class_annotations() -> AnnotationContext {
    AnnotationContext::new(
        SemanticClass::ALL
            .iter()
            .map(|&c| (u16::from(c.index()), c.name(), re_sdk_types::datatypes::Rgba32::from(c.color()))),
    )
}

/// The pinhole of a camera's intrinsics (optical frame: x right, y down, z forward).
pub fn pinhole(k: &PinholeIntrinsics) -> Pinhole {
    Pinhole::from_focal_length_and_resolution([k.fx, k.fy], [k.width as f32, k.height as f32])
        .with_principal_point([k.cx, k.cy])
        .with_camera_xyz(re_sdk_types::components::ViewCoordinates::RDF)
        .with_image_plane_distance(0.5)
}

/// Logs a camera frame's three images (colour, depth in millimetres, semantic classes) under
/// [`entity::CAMERA`].
pub fn log_frame(stream: &RecordingStream, frame: &RgbdFrame) -> std::result::Result<(), String> {
    let k = frame.intrinsics();
    let size = [k.width, k.height];
    let rgb: Vec<u8> = frame.rgb().iter().flatten().copied().collect();
    // Millimetres in 16 bits (the RealSense's own format): half the size of metres in f32.
    let depth: Vec<u8> = frame
        .depth()
        .iter()
        .flat_map(|d| ((d * 1000.0).round().clamp(0.0, 65535.0) as u16).to_le_bytes())
        .collect();
    let err = |e: re_sdk::RecordingStreamError| e.to_string();
    stream.log(entity::CAMERA_RGB, &Image::from_rgb24(rgb, size)).map_err(err)?;
    stream
        .log(
            entity::CAMERA_DEPTH,
            &DepthImage::new(depth, ImageFormat::depth(size, ChannelDatatype::U16)).with_meter(1000.0),
        )
        .map_err(err)?;
    stream
        .log(
            entity::CAMERA_SEMANTIC,
            &SegmentationImage::new(
                frame.semantic().to_vec(),
                ImageFormat::segmentation(size, ChannelDatatype::U8),
            ),
        )
        .map_err(err)?;
    Ok(())
}

/// The visual memory's channels as images: colour, range (m) and semantic classes.
pub fn vm_images(vm: &VisualMemory) -> (Image, DepthImage, SegmentationImage) {
    let size = [COLS as u32, ROWS as u32];
    let planes: Vec<&[f32]> = (0..3).map(|i| vm.channel(CHANNEL_RGB + i)).collect();
    let rgb: Vec<u8> = (0..ROWS * COLS)
        .flat_map(|p| planes.iter().map(move |c| (c[p].clamp(0.0, 1.0) * 255.0).round() as u8))
        .collect();
    let range: Vec<u8> = vm.channel(CHANNEL_RANGE).iter().flat_map(|d| d.to_le_bytes()).collect();
    let semantic: Vec<u8> = vm.channel(CHANNEL_SEMANTIC).iter().map(|&c| c.clamp(0.0, 255.0) as u8).collect();
    (
        Image::from_rgb24(rgb, size),
        DepthImage::new(range, ImageFormat::depth(size, ChannelDatatype::F32)).with_meter(1.0),
        SegmentationImage::new(semantic, ImageFormat::segmentation(size, ChannelDatatype::U8)),
    )
}

/// The planar `(x, y)` of a point at height `z`, as a rerun position.
pub fn at_height([x, y]: [Real; 2], z: Real) -> [f32; 3] {
    [x, y, z]
}

/// A trajectory's positions in the world (`world_from_ego` places its egocentric frame), drawn
/// at height `z`.
pub fn world_path(trajectory: &Trajectory, world_from_ego: &Isometry3, z: Real) -> Vec<[f32; 3]> {
    trajectory
        .positions()
        .map(|p| {
            let w = world_from_ego.transform_point(&p);
            [w.x, w.y, z]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_finished_file_appears_whole_and_an_unfinished_one_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let (done, dropped) = (dir.path().join("sub/done.rrd"), dir.path().join("dropped.rrd"));
        let partial = |p: &Path| PathBuf::from(format!("{}.partial", p.display()));

        let file = RrdFile::create(&done, "done").unwrap();
        file.stream().set_duration_secs(SIM_TIME, 1.0);
        file.stream().log("world/p", &re_sdk_types::archetypes::Points3D::new([[1.0, 2.0, 3.0]])).unwrap();
        assert!(!done.exists(), "nothing under the final name while writing");
        assert_eq!(file.finish().unwrap(), done);
        assert!(!partial(&done).exists());
        let bytes = std::fs::read(&done).unwrap();
        assert!(bytes.len() > 100 && bytes.starts_with(b"RRF2"), "an rrd file: {:?}", &bytes[..8]);

        let file = RrdFile::create(&dropped, "dropped").unwrap();
        file.stream().log("world/p", &re_sdk_types::archetypes::Points3D::new([[1.0, 2.0, 3.0]])).unwrap();
        drop(file);
        assert!(!dropped.exists() && !partial(&dropped).exists(), "an unfinished recording leaves nothing");
    }
}
