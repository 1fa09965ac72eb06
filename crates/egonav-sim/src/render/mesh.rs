//! Tessellation of solids into triangles with their surface attributes.

use egonav_core::math::{Real, Vector3};

use crate::geometry::{Pattern, ShapeKind, Solid};

/// Per-triangle surface attributes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Outward unit normal, world frame.
    pub normal: Vector3,
    /// Base colour.
    pub color: [u8; 3],
    /// Semantic class index.
    pub class: u8,
    /// Glass.
    pub glass: bool,
    /// Texture.
    pub pattern: Pattern,
}

/// A triangle soup in the world frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangleSoup {
    /// Vertices, three per triangle.
    pub vertices: Vec<[Vector3; 3]>,
    /// Attributes, one per triangle.
    pub surfaces: Vec<Surface>,
}

/// Number of sides of a tessellated cylinder.
pub const CYLINDER_SIDES: usize = 16;

impl TriangleSoup {
    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.vertices.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }

    fn quad(&mut self, a: Vector3, b: Vector3, c: Vector3, d: Vector3, s: Surface) {
        self.vertices.push([a, b, c]);
        self.surfaces.push(s);
        self.vertices.push([a, c, d]);
        self.surfaces.push(s);
    }

    /// Appends a solid.
    pub fn push_solid(&mut self, solid: &Solid) {
        let pose = solid.pose();
        let surface = |normal: Vector3| Surface {
            normal,
            color: solid.material.color,
            class: solid.class.index(),
            glass: solid.material.glass,
            pattern: solid.material.pattern,
        };
        match solid.shape {
            ShapeKind::Box { half } => {
                let corner = |sx: Real, sy: Real, sz: Real| {
                    (pose * nalgebra::Point3::new(sx * half.x, sy * half.y, sz * half.z)).coords
                };
                let faces: [([Real; 3], [[Real; 3]; 4]); 6] = [
                    (
                        [1.0, 0.0, 0.0],
                        [[1.0, -1.0, -1.0], [1.0, 1.0, -1.0], [1.0, 1.0, 1.0], [1.0, -1.0, 1.0]],
                    ),
                    (
                        [-1.0, 0.0, 0.0],
                        [[-1.0, 1.0, -1.0], [-1.0, -1.0, -1.0], [-1.0, -1.0, 1.0], [-1.0, 1.0, 1.0]],
                    ),
                    (
                        [0.0, 1.0, 0.0],
                        [[1.0, 1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, 1.0, 1.0], [1.0, 1.0, 1.0]],
                    ),
                    (
                        [0.0, -1.0, 0.0],
                        [[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, -1.0, 1.0], [-1.0, -1.0, 1.0]],
                    ),
                    (
                        [0.0, 0.0, 1.0],
                        [[-1.0, -1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]],
                    ),
                    (
                        [0.0, 0.0, -1.0],
                        [[-1.0, 1.0, -1.0], [1.0, 1.0, -1.0], [1.0, -1.0, -1.0], [-1.0, -1.0, -1.0]],
                    ),
                ];
                for (n, c) in faces {
                    let normal = pose.rotation * Vector3::new(n[0], n[1], n[2]);
                    let v = c.map(|p| corner(p[0], p[1], p[2]));
                    self.quad(v[0], v[1], v[2], v[3], surface(normal));
                }
            }
            ShapeKind::Cylinder { radius, half_height } => {
                let c = solid.center.coords;
                let ring = |k: usize| {
                    let a = std::f32::consts::TAU * k as Real / CYLINDER_SIDES as Real;
                    Vector3::new(a.cos() * radius, a.sin() * radius, 0.0)
                };
                let (bot, top) = (c - Vector3::z() * half_height, c + Vector3::z() * half_height);
                for k in 0..CYLINDER_SIDES {
                    let (r0, r1) = (ring(k), ring(k + 1));
                    let mid = std::f32::consts::TAU * (k as Real + 0.5) / CYLINDER_SIDES as Real;
                    let n = Vector3::new(mid.cos(), mid.sin(), 0.0);
                    self.quad(bot + r0, bot + r1, top + r1, top + r0, surface(n));
                    self.vertices.push([top, top + r0, top + r1]);
                    self.surfaces.push(surface(Vector3::z()));
                    self.vertices.push([bot, bot + r1, bot + r0]);
                    self.surfaces.push(surface(-Vector3::z()));
                }
            }
        }
    }
}
