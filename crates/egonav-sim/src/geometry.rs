//! The primitive solids every scene is built from, with their semantic class and look.
//!
//! Scenes are made of boxes (rotated about z) and upright cylinders: walls, floors, furniture,
//! glass panes, stairs, doors, pedestrians and carts. The same list feeds the physics colliders,
//! the renderer and the top-down map, so what the robot bumps into is exactly what it sees.

use egonav_core::SemanticClass;
use egonav_core::math::{Isometry3, Point3, Real, Translation3, Vector3, yaw_rotation};

/// A solid's shape, centred on its pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShapeKind {
    /// A box with half extents along its local axes.
    Box {
        /// Half extents, metres.
        half: Vector3,
    },
    /// An upright cylinder.
    Cylinder {
        /// Radius, metres.
        radius: Real,
        /// Half height, metres.
        half_height: Real,
    },
}

/// Surface pattern for the RGB renderer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    /// One colour.
    Plain,
    /// A checkerboard of `size` metre squares in world x/y (floors) with a darker second colour.
    Checker {
        /// Square size, metres.
        size: Real,
    },
    /// Stripes across the horizontal direction (wood, tiles on walls).
    Stripes {
        /// Stripe width, metres.
        width: Real,
    },
}

/// How a surface looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Base colour (sRGB).
    pub color: [u8; 3],
    /// Texture.
    pub pattern: Pattern,
    /// Transparent to depth; tinted and reflective in RGB.
    pub glass: bool,
}

impl Material {
    /// A plain material.
    pub const fn plain(color: [u8; 3]) -> Self {
        Self { color, pattern: Pattern::Plain, glass: false }
    }

    /// Clear architectural glass with a faint blue-green tint.
    pub const GLASS: Self = Self { color: [150, 200, 205], pattern: Pattern::Plain, glass: true };
}

/// One solid in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solid {
    /// Centre, world frame.
    pub center: Point3,
    /// Rotation about world z, radians.
    pub yaw: Real,
    /// Shape.
    pub shape: ShapeKind,
    /// Semantic class of every surface of this solid.
    pub class: SemanticClass,
    /// Look.
    pub material: Material,
}

impl Solid {
    /// A box resting on `z0` (bottom face at `z0`), centred at `(x, y)` in the plane.
    #[allow(clippy::too_many_arguments)]
    pub fn box_on(
        x: Real,
        y: Real,
        z0: Real,
        size: [Real; 3],
        yaw: Real,
        class: SemanticClass,
        material: Material,
    ) -> Self {
        Self {
            center: Point3::new(x, y, z0 + size[2] / 2.0),
            yaw,
            shape: ShapeKind::Box { half: Vector3::new(size[0] / 2.0, size[1] / 2.0, size[2] / 2.0) },
            class,
            material,
        }
    }

    /// An upright cylinder standing on `z0`.
    pub fn cylinder_on(
        x: Real,
        y: Real,
        z0: Real,
        radius: Real,
        height: Real,
        class: SemanticClass,
        material: Material,
    ) -> Self {
        Self {
            center: Point3::new(x, y, z0 + height / 2.0),
            yaw: 0.0,
            shape: ShapeKind::Cylinder { radius, half_height: height / 2.0 },
            class,
            material,
        }
    }

    /// `world_from_solid`.
    pub fn pose(&self) -> Isometry3 {
        Isometry3::from_parts(Translation3::from(self.center.coords), yaw_rotation(self.yaw))
    }

    /// The footprint's corners (counter-clockwise) for boxes, or `None` for cylinders.
    pub fn footprint(&self) -> Option<[[Real; 2]; 4]> {
        let ShapeKind::Box { half } = self.shape else { return None };
        let (s, c) = self.yaw.sin_cos();
        let corner = |sx: Real, sy: Real| {
            let (lx, ly) = (sx * half.x, sy * half.y);
            [self.center.x + c * lx - s * ly, self.center.y + s * lx + c * ly]
        };
        Some([corner(-1.0, -1.0), corner(1.0, -1.0), corner(1.0, 1.0), corner(-1.0, 1.0)])
    }

    /// Lowest and highest z.
    pub fn z_range(&self) -> (Real, Real) {
        let hz = match self.shape {
            ShapeKind::Box { half } => half.z,
            ShapeKind::Cylinder { half_height, .. } => half_height,
        };
        (self.center.z - hz, self.center.z + hz)
    }

    /// Signed distance in the plane from `p` to the solid's footprint (negative inside).
    pub fn distance_2d(&self, p: [Real; 2]) -> Real {
        let (dx, dy) = (p[0] - self.center.x, p[1] - self.center.y);
        match self.shape {
            ShapeKind::Cylinder { radius, .. } => dx.hypot(dy) - radius,
            ShapeKind::Box { half } => {
                let (s, c) = self.yaw.sin_cos();
                let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
                let (qx, qy) = (lx.abs() - half.x, ly.abs() - half.y);
                let outside = qx.max(0.0).hypot(qy.max(0.0));
                outside + qx.max(qy).min(0.0)
            }
        }
    }

    /// Closest point of the footprint boundary/interior to `p`, in the plane (for repulsion).
    pub fn closest_point_2d(&self, p: [Real; 2]) -> [Real; 2] {
        let (dx, dy) = (p[0] - self.center.x, p[1] - self.center.y);
        match self.shape {
            ShapeKind::Cylinder { radius, .. } => {
                let d = dx.hypot(dy).max(1e-6);
                [self.center.x + dx / d * radius, self.center.y + dy / d * radius]
            }
            ShapeKind::Box { half } => {
                let (s, c) = self.yaw.sin_cos();
                let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
                let (mut qx, mut qy) = (lx.clamp(-half.x, half.x), ly.clamp(-half.y, half.y));
                if lx.abs() <= half.x && ly.abs() <= half.y {
                    // Inside: project to the nearest side.
                    if half.x - lx.abs() < half.y - ly.abs() {
                        qx = half.x.copysign(lx);
                    } else {
                        qy = half.y.copysign(ly);
                    }
                }
                [self.center.x + c * qx - s * qy, self.center.y + s * qx + c * qy]
            }
        }
    }
}
