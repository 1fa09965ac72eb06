//! Analytic scenes: an axis-aligned box room with box obstacles, rendered exactly by ray casting.
//! Used by tests (known ranges at known pixels), benchmarks and the VM demo. A baseline for checks,
//! not the bench's renderer.

use egonav_core::math::{Isometry3, Point3, Vector3};
use egonav_core::{CameraMount, PinholeIntrinsics, RgbdFrame, SemanticClass};

use crate::Result;

/// An axis-aligned solid box inside the room.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolidBox {
    /// Minimum corner, world frame.
    pub min: Point3,
    /// Maximum corner, world frame.
    pub max: Point3,
    /// Its semantic class.
    pub class: SemanticClass,
    /// Its colour.
    pub color: [u8; 3],
}

/// A closed box room `[min, max]` seen from inside: floor (ground), four walls, a ceiling
/// (unlabeled), and solid boxes standing in it.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxRoom {
    /// Minimum corner (floor at `min.z`).
    pub min: Point3,
    /// Maximum corner (ceiling at `max.z`).
    pub max: Point3,
    /// Obstacles.
    pub boxes: Vec<SolidBox>,
}

/// What a ray hit: z-depth along the optical axis, class and colour.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Hit {
    t: f32,
    class: SemanticClass,
    color: [u8; 3],
}

impl BoxRoom {
    /// An empty room `size_x` × `size_y` × `height` with one corner at the origin.
    pub fn new(size_x: f32, size_y: f32, height: f32) -> Self {
        Self { min: Point3::origin(), max: Point3::new(size_x, size_y, height), boxes: Vec::new() }
    }

    /// The room with a box added.
    #[must_use]
    pub fn with_box(mut self, b: SolidBox) -> Self {
        self.boxes.push(b);
        self
    }

    /// The nearest surface along `origin + t·dir`, `t > 0`.
    fn cast(&self, origin: &Point3, dir: &Vector3) -> Option<Hit> {
        // Leaving the room: the nearest exit over the three slabs.
        let mut best: Option<Hit> = None;
        for axis in 0..3 {
            let d = dir[axis];
            if d == 0.0 {
                continue;
            }
            let bound = if d > 0.0 { self.max[axis] } else { self.min[axis] };
            let t = (bound - origin[axis]) / d;
            if t > 0.0 && best.is_none_or(|b| t < b.t) {
                let (class, color) = match (axis, d > 0.0) {
                    (2, false) => (SemanticClass::Ground, [120, 110, 100]),
                    (2, true) => (SemanticClass::Unlabeled, [230, 230, 230]),
                    (0, true) => (SemanticClass::Wall, [200, 60, 60]),
                    (0, false) => (SemanticClass::Wall, [60, 200, 60]),
                    (_, true) => (SemanticClass::Wall, [60, 60, 200]),
                    (_, false) => (SemanticClass::Wall, [200, 200, 60]),
                };
                best = Some(Hit { t, class, color });
            }
        }
        for b in &self.boxes {
            let (mut t_in, mut t_out) = (f32::NEG_INFINITY, f32::INFINITY);
            for axis in 0..3 {
                let inv = 1.0 / dir[axis];
                let t1 = (b.min[axis] - origin[axis]) * inv;
                let t2 = (b.max[axis] - origin[axis]) * inv;
                t_in = t_in.max(t1.min(t2));
                t_out = t_out.min(t1.max(t2));
            }
            if t_in <= t_out && t_in > 0.0 && best.is_none_or(|h| t_in < h.t) {
                best = Some(Hit { t: t_in, class: b.class, color: b.color });
            }
        }
        best
    }

    /// Renders an aligned RGB-D + semantic frame of a camera with intrinsics `k`, mounted by
    /// `mount` on a rig at `world_from_rig`. Depth is exact (optical z), with no noise.
    pub fn render(
        &self,
        stamp: f64,
        k: &PinholeIntrinsics,
        mount: &CameraMount,
        world_from_rig: &Isometry3,
    ) -> Result<RgbdFrame> {
        let world_from_optical = world_from_rig * mount.rig_from_optical;
        let origin = Point3::from(world_from_optical.translation.vector);
        let n = k.pixel_count();
        let (mut rgb, mut depth, mut semantic) =
            (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        for v in 0..k.height {
            for u in 0..k.width {
                // A ray with optical z = 1, so its parameter at the hit is the z-depth.
                let ray = Vector3::new((u as f32 + 0.5 - k.cx) / k.fx, (v as f32 + 0.5 - k.cy) / k.fy, 1.0);
                match self.cast(&origin, &(world_from_optical.rotation * ray)) {
                    Some(hit) => {
                        rgb.push(hit.color);
                        depth.push(hit.t);
                        semantic.push(hit.class.index());
                    }
                    None => {
                        rgb.push([0; 3]);
                        depth.push(0.0);
                        semantic.push(SemanticClass::Unlabeled.index());
                    }
                }
            }
        }
        Ok(RgbdFrame::new(stamp, *k, rgb, depth, semantic)?)
    }

    /// The exact distance from `origin` to the first surface along the unit direction `dir`.
    pub fn range_along(&self, origin: &Point3, dir: &Vector3) -> Option<f32> {
        self.cast(origin, dir).map(|h| h.t * dir.norm())
    }
}
