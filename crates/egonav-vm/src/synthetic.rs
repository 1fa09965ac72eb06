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
/// (unlabeled), solid boxes standing in it, and glass panes.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxRoom {
    /// Minimum corner (floor at `min.z`).
    pub min: Point3,
    /// Maximum corner (ceiling at `max.z`).
    pub max: Point3,
    /// Obstacles.
    pub boxes: Vec<SolidBox>,
    /// Glass panes: depth sees through them (to what lies behind), the segmenter labels them
    /// with their class, and their colour tints what is seen through them.
    pub panes: Vec<SolidBox>,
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
        Self {
            min: Point3::origin(),
            max: Point3::new(size_x, size_y, height),
            boxes: Vec::new(),
            panes: Vec::new(),
        }
    }

    /// The room with a box added.
    #[must_use]
    pub fn with_box(mut self, b: SolidBox) -> Self {
        self.boxes.push(b);
        self
    }

    /// The room with a glass pane added (see [`Self::panes`]).
    #[must_use]
    pub fn with_pane(mut self, b: SolidBox) -> Self {
        self.panes.push(b);
        self
    }

    /// Where the ray `origin + t·dir` enters `b`, if it does at some `t > 0`.
    fn enters(b: &SolidBox, origin: &Point3, dir: &Vector3) -> Option<f32> {
        let (mut t_in, mut t_out) = (f32::NEG_INFINITY, f32::INFINITY);
        for axis in 0..3 {
            let inv = 1.0 / dir[axis];
            let t1 = (b.min[axis] - origin[axis]) * inv;
            let t2 = (b.max[axis] - origin[axis]) * inv;
            t_in = t_in.max(t1.min(t2));
            t_out = t_out.min(t1.max(t2));
        }
        (t_in <= t_out && t_in > 0.0).then_some(t_in)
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
            if let Some(t_in) = Self::enters(b, origin, dir)
                && best.is_none_or(|h| t_in < h.t)
            {
                best = Some(Hit { t: t_in, class: b.class, color: b.color });
            }
        }
        let mut hit = best?;
        let pane = self
            .panes
            .iter()
            .filter_map(|b| Self::enters(b, origin, dir).filter(|&t| t < hit.t).map(|t| (t, b)))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((_, b)) = pane {
            hit.class = b.class;
            hit.color =
                std::array::from_fn(|i| ((u16::from(hit.color[i]) + u16::from(b.color[i])) / 2) as u8);
        }
        Some(hit)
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

    /// The exact distance from `origin` to the first surface along the unit direction `dir` (as
    /// depth sees it: through the panes).
    pub fn range_along(&self, origin: &Point3, dir: &Vector3) -> Option<f32> {
        self.cast(origin, dir).map(|h| h.t * dir.norm())
    }
}

impl BoxRoom {
    /// The demo room: 10 × 8 × 3 m with a cabinet, a door panel on the far wall, a person-sized
    /// movable box and a low obstacle, so every channel of the VM has something to show.
    pub fn demo() -> Self {
        let solid = |min: [f32; 3], max: [f32; 3], class, color| SolidBox {
            min: Point3::from(min),
            max: Point3::from(max),
            class,
            color,
        };
        Self::new(10.0, 8.0, 3.0)
            .with_box(solid([4.2, 3.4, 0.0], [5.8, 4.6, 1.1], SemanticClass::Obstacle, [140, 90, 40]))
            .with_box(solid([9.9, 3.5, 0.0], [10.0, 4.5, 2.1], SemanticClass::Door, [90, 50, 20]))
            .with_box(solid([1.6, 1.2, 0.0], [2.0, 1.6, 1.75], SemanticClass::Movable, [240, 180, 60]))
            .with_box(solid([7.5, 6.4, 0.0], [8.6, 7.2, 0.5], SemanticClass::Obstacle, [80, 80, 160]))
    }
}

/// The rig's pose at time `t` on the demo walk: a 2.8 m-radius circle round the room's centre,
/// counter-clockwise at 1.1 m/s, heading along the path, with a chest bob (2 cm at step
/// frequency 1.8 Hz) and sway (2° roll at stride frequency, 1.5° pitch). A simplified walker,
/// named as such: the bench's human-like walker replaces it.
pub fn demo_walk(t: f64) -> Isometry3 {
    use std::f64::consts::TAU;
    let (speed, radius, step_hz) = (1.1, 2.8, 1.8);
    let angle = -std::f64::consts::FRAC_PI_2 + speed * t / radius;
    let x = 5.0 + radius * angle.cos();
    let y = 4.0 + radius * angle.sin();
    let z = 1.3 + 0.02 * (TAU * step_hz * t).sin();
    let yaw = angle + std::f64::consts::FRAC_PI_2;
    let roll = 2f64.to_radians() * (TAU * step_hz / 2.0 * t).sin();
    let pitch = 1.5f64.to_radians() * (TAU * step_hz * t).cos();
    Isometry3::from_parts(
        egonav_core::math::Translation3::new(x as f32, y as f32, z as f32),
        egonav_core::math::yaw_rotation(yaw as f32)
            * egonav_core::math::UnitQuaternion::from_euler_angles(roll as f32, pitch as f32, 0.0),
    )
}

/// The chest camera of the demo rig: 8 cm ahead of the rig origin, pitched 15° down.
pub fn demo_mount() -> CameraMount {
    CameraMount::forward_looking(Vector3::new(0.08, 0.0, 0.0), 15f32.to_radians())
}
