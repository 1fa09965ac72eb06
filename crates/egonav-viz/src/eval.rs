//! The rerun recording of an offline evaluation (`egonav eval offline --rrd FILE.rrd`): one
//! step of the `window` timeline per evaluated window, with the window's visual memory, its past,
//! its true future and each row's predicted futures, all in the recording's odometry frame.

use std::path::{Path, PathBuf};

use egonav_core::Trajectory;
use egonav_vm::VisualMemory;
use re_sdk_types::archetypes::{LineStrips3D, TextLog};

use crate::rrd::{self, FUTURE_Z, RrdFile, color};
use crate::{Result, entity};

/// The timeline of evaluation recordings: the window's number.
pub const WINDOW: &str = "window";

/// Colours of the predicted rows, in row order.
const ROW_COLORS: [[u8; 3]; 5] =
    [[31, 119, 180], [44, 160, 44], [148, 103, 189], [214, 39, 40], [140, 86, 75]];

/// Records the windows of an offline evaluation.
pub struct EvalRecorder {
    file: RrdFile,
    windows: u64,
}

/// The entity of a row's futures: `world/eval/<row>` with the name lower-cased, anything but
/// letters and digits turned into `_`.
pub fn row_entity(row: &str) -> String {
    let slug: String =
        row.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '_' }).collect();
    format!("{}/{}", entity::EVAL_ROWS, slug.trim_matches('_'))
}

impl EvalRecorder {
    /// A recording to be written at `path`.
    pub fn create(path: &Path) -> Result<Self> {
        let file = RrdFile::create(path, "egonav eval offline")?;
        file.stream().log_static(entity::VM, &rrd::class_annotations()).map_err(|e| file.error(e))?;
        Ok(Self { file, windows: 0 })
    }

    /// Logs window `w` (present `t` on its recording's clock): its visual memory, past and true
    /// future, and each row's futures.
    pub fn window(
        &mut self,
        w: u64,
        t: f64,
        vm: &VisualMemory,
        past: &Trajectory,
        truth: &Trajectory,
        rows: &[(&str, &[Trajectory])],
    ) -> Result<()> {
        let s = self.file.stream();
        let e = |e: re_sdk::RecordingStreamError| self.file.error(e);
        s.set_time_sequence(WINDOW, w as i64);
        let world_from_ego = vm.world_from_ego();
        let (rgb, range, semantic) = rrd::vm_images(vm);
        s.log(entity::VM_RGB, &rgb).map_err(e)?;
        s.log(entity::VM_RANGE, &range).map_err(e)?;
        s.log(entity::VM_SEMANTIC, &semantic).map_err(e)?;
        let line = |t: &Trajectory, rgb: [u8; 3], alpha: u8, radius: f32| {
            LineStrips3D::new([rrd::world_path(t, world_from_ego, FUTURE_Z)])
                .with_colors([color(rgb, alpha)])
                .with_radii([radius])
        };
        s.log(entity::PAST, &line(past, [20, 20, 20], 255, 0.03)).map_err(e)?;
        s.log(entity::TRUTH, &line(truth, [255, 127, 14], 255, 0.04)).map_err(e)?;
        for (i, (name, futures)) in rows.iter().enumerate() {
            let strips: Vec<Vec<[f32; 3]>> =
                futures.iter().map(|f| rrd::world_path(f, world_from_ego, FUTURE_Z)).collect();
            let rgb = ROW_COLORS[i % ROW_COLORS.len()];
            s.log(
                row_entity(name),
                &LineStrips3D::new(strips).with_colors([color(rgb, 150)]).with_radii([0.01]),
            )
            .map_err(e)?;
        }
        s.log(entity::STACK_LOG, &TextLog::new(format!("window {w} at {t:.2} s"))).map_err(e)?;
        self.windows += 1;
        Ok(())
    }

    /// Windows logged so far.
    pub fn windows(&self) -> u64 {
        self.windows
    }

    /// Flushes and closes the file under its final name.
    pub fn finish(self) -> Result<PathBuf> {
        self.file.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_entities_are_path_safe_slugs() {
        assert_eq!(row_entity("Ours"), "world/eval/ours");
        assert_eq!(row_entity("w/o video features"), "world/eval/w_o_video_features");
        assert_eq!(row_entity("w/o VM or video (traj only)"), "world/eval/w_o_vm_or_video__traj_only");
    }
}
