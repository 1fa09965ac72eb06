//! The simulated chest camera: aligned RGB + depth + semantic images, D455-like.
//!
//! A CPU rasteriser (z-buffer, perspective-correct depth, row bands in parallel with rayon) over
//! the scene's solids tessellated once ([`mesh`]), plus the moving solids each frame. Rasterising
//! is exact for the box-and-cylinder scenes and far cheaper than one ray per pixel (DESIGN.md §8);
//! [`crate::world::World::cast_ray`] (parry) is the reference it is tested against.
//!
//! Glass is drawn into its own buffer: it tints and reflects in RGB, takes the configured label in
//! the semantic image, and is invisible to depth, which sees the surface behind it. Depth noise
//! ([`noise`]) is applied after rasterising.

pub mod images;
mod mesh;
pub mod noise;

use egonav_core::math::{Isometry3, Real, Vector3};
use egonav_core::{PinholeIntrinsics, RgbdFrame, SemanticClass};
use rayon::prelude::{IndexedParallelIterator as _, ParallelIterator as _, ParallelSliceMut as _};

pub use self::mesh::{CYLINDER_SIDES, Surface, TriangleSoup};
pub use self::noise::DepthNoise;
use crate::Result;
use crate::geometry::{Pattern, Solid};
use crate::scene::Scene;

/// Camera settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraConfig {
    /// Intrinsics (D455-like 424×240, 87°×58° by default).
    pub intrinsics: PinholeIntrinsics,
    /// Near clipping plane, m (0.05).
    pub near: Real,
    /// Depth range limit: farther returns read 0, m (10.0; the D455 is usable to 6–10 m).
    pub max_range: Real,
    /// Minimum depth: nearer returns read 0, m (0.3).
    pub min_range: Real,
    /// Label glass gets in the semantic image (`None`: the class of what is behind it).
    pub glass_class: Option<SemanticClass>,
    /// Depth noise.
    pub noise: DepthNoise,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            intrinsics: PinholeIntrinsics::d455(424, 240),
            near: 0.05,
            max_range: 10.0,
            min_range: 0.3,
            glass_class: Some(SemanticClass::Wall),
            noise: DepthNoise::default(),
        }
    }
}

/// Noise-free render buffers.
#[derive(Clone, Debug, PartialEq)]
pub struct CleanImages {
    /// Optical z of the nearest opaque surface, `INFINITY` where nothing was hit.
    pub depth: Vec<f32>,
    /// Colour.
    pub rgb: Vec<[u8; 3]>,
    /// Semantic class index.
    pub semantic: Vec<u8>,
}

/// Screen-space triangle.
#[derive(Clone, Copy)]
struct ScreenTri {
    /// (u, v, 1/z) per vertex.
    v: [[f32; 3]; 3],
    bbox: [i32; 4],
    surface: u32,
    glass: bool,
}

/// Row band height of the parallel rasteriser.
const BAND: usize = 8;

/// The renderer of one scene.
pub struct Renderer {
    config: CameraConfig,
    statics: TriangleSoup,
    /// Rays per pixel in the optical frame, scaled so that `ray.z = 1`.
    rays: Vec<Vector3>,
    /// `1 / |ray|` per pixel.
    inv_norms: Vec<f32>,
}

impl Renderer {
    /// Tessellates the scene's static solids.
    pub fn new(scene: &Scene, config: CameraConfig) -> Self {
        let mut statics = TriangleSoup::default();
        for s in &scene.solids {
            statics.push_solid(s);
        }
        let k = config.intrinsics;
        let mut rays = Vec::with_capacity(k.pixel_count());
        for v in 0..k.height {
            for u in 0..k.width {
                rays.push(k.unproject(u, v, 1.0).coords);
            }
        }
        let inv_norms = rays.iter().map(|r| 1.0 / r.norm()).collect();
        Self { config, statics, rays, inv_norms }
    }

    /// The settings.
    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    /// Number of static triangles.
    pub fn static_triangles(&self) -> usize {
        self.statics.len()
    }

    /// Renders noise-free images from `world_from_optical`, with `dynamic` solids added.
    pub fn render_clean(&self, world_from_optical: &Isometry3, dynamic: &[Solid]) -> CleanImages {
        let mut extra = TriangleSoup::default();
        for s in dynamic {
            extra.push_solid(s);
        }
        let k = self.config.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let optical_from_world = world_from_optical.inverse();
        let surfaces: Vec<&Surface> = self.statics.surfaces.iter().chain(&extra.surfaces).collect();
        let mut tris: Vec<ScreenTri> = Vec::with_capacity(self.statics.len() + extra.len());
        let near = self.config.near;
        for (i, tri) in self.statics.vertices.iter().chain(&extra.vertices).enumerate() {
            let s = surfaces[i];
            let c = tri.map(|p| optical_from_world.rotation * p + optical_from_world.translation.vector);
            // Back faces of closed solids never show; glass panes are thin boxes, same rule.
            let n = optical_from_world.rotation * s.normal;
            if n.dot(&c[0]) >= 0.0 {
                continue;
            }
            clip_and_project(&c, near, &k, i as u32, s.glass, &mut tris);
        }
        // Bin triangles by row band.
        let bands = h.div_ceil(BAND);
        let mut bins: Vec<Vec<u32>> = vec![Vec::new(); bands];
        for (ti, t) in tris.iter().enumerate() {
            let (b0, b1) =
                ((t.bbox[1].max(0) as usize) / BAND, (t.bbox[3].max(0) as usize).min(h - 1) / BAND);
            for bin in bins.iter_mut().take(b1 + 1).skip(b0) {
                bin.push(ti as u32);
            }
        }
        let mut depth = vec![f32::INFINITY; w * h];
        let mut rgb = vec![[0u8; 3]; w * h];
        let mut semantic = vec![SemanticClass::Unlabeled.index(); w * h];
        let glass_class = self.config.glass_class;
        let world_rot = world_from_optical.rotation.to_rotation_matrix().into_inner();
        let cam_pos = world_from_optical.translation.vector;
        depth
            .par_chunks_mut(BAND * w)
            .zip(rgb.par_chunks_mut(BAND * w))
            .zip(semantic.par_chunks_mut(BAND * w))
            .enumerate()
            .for_each(|(band, ((depth, rgb), semantic))| {
                let rows = depth.len() / w;
                let v0 = band * BAND;
                let mut opaque_id = vec![u32::MAX; rows * w];
                let mut glass_z = vec![f32::INFINITY; rows * w];
                let mut glass_id = vec![u32::MAX; rows * w];
                for &ti in &bins[band] {
                    let t = &tris[ti as usize];
                    let (zb, ib) = if t.glass {
                        (&mut glass_z[..], &mut glass_id[..])
                    } else {
                        (&mut depth[..], &mut opaque_id[..])
                    };
                    raster(t, v0, rows, w, zb, ib);
                }
                for i in 0..rows * w {
                    let (u, v) = (i % w, v0 + i / w);
                    let ray_c = self.rays[v * w + u];
                    let inv_norm = self.inv_norms[v * w + u];
                    let dir_w = world_rot * ray_c;
                    let view = dir_w * inv_norm;
                    let z = depth[i];
                    let (mut color, mut class) = if let Some(s) = surfaces.get(opaque_id[i] as usize) {
                        let p_w = cam_pos + dir_w * z;
                        (shade(s, &p_w, &view), s.class)
                    } else {
                        // No surface: a dim horizon gradient.
                        let up = view.z;
                        ([0.55 + 0.3 * up, 0.6 + 0.3 * up, 0.7 + 0.25 * up], SemanticClass::Unlabeled.index())
                    };
                    if glass_z[i] < z
                        && let Some(g) = surfaces.get(glass_id[i] as usize)
                    {
                        let cos = g.normal.dot(&view).abs();
                        let fresnel = 0.06 + 0.6 * (1.0 - cos).powi(5);
                        let tint = g.color.map(|c| c as f32 / 255.0);
                        let r = view - g.normal * (2.0 * g.normal.dot(&view));
                        let env = 0.75 + 0.25 * r.z;
                        for k in 0..3 {
                            let through = color[k] * (0.78 + 0.22 * tint[k]);
                            color[k] = through * (1.0 - fresnel) + env * fresnel;
                        }
                        if let Some(gc) = glass_class {
                            class = gc.index();
                        }
                    }
                    rgb[i] = color.map(|c| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8);
                    semantic[i] = class;
                }
            });
        CleanImages { depth, rgb, semantic }
    }

    /// Renders a frame: clean images, the range limits, then depth noise from `noise_seed` (when
    /// noise is enabled). `stamp` is the frame time.
    pub fn render(
        &self,
        world_from_optical: &Isometry3,
        dynamic: &[Solid],
        stamp: f64,
        noise_seed: u64,
    ) -> Result<RgbdFrame> {
        let clean = self.render_clean(world_from_optical, dynamic);
        let depth = noise::apply(&self.config, &clean.depth, noise_seed);
        Ok(RgbdFrame::new(stamp, self.config.intrinsics, clean.rgb, depth, clean.semantic)?)
    }
}

fn shade(s: &Surface, p_w: &Vector3, view: &Vector3) -> [f32; 3] {
    // (0.35, 0.25, 0.9) normalised: light mostly from above.
    let light = Vector3::new(0.350_931, 0.250_665, 0.902_394);
    let lambert = s.normal.dot(&light).max(0.0);
    let facing = s.normal.dot(view).abs();
    let mut k = 0.42 + 0.33 * lambert + 0.25 * facing;
    match s.pattern {
        Pattern::Plain => {}
        Pattern::Checker { size } => {
            let cell = fast_floor(p_w.x / size) + fast_floor(p_w.y / size);
            if cell.rem_euclid(2) == 1 {
                k *= 0.85;
            }
        }
        Pattern::Stripes { width } => {
            if fast_floor((p_w.x + p_w.y) / width).rem_euclid(2) == 0 {
                k *= 0.88;
            }
        }
    }
    // Faint distance falloff, as indoor lighting has.
    s.color.map(|c| c as f32 / 255.0 * k)
}

/// `floor` without a libm call (the baseline x86-64 target has no SSE4.1 `roundss`).
fn fast_floor(x: f32) -> i64 {
    let t = x as i64;
    if (t as f32) > x { t - 1 } else { t }
}

fn clip_and_project(
    c: &[Vector3; 3],
    near: Real,
    k: &PinholeIntrinsics,
    id: u32,
    glass: bool,
    out: &mut Vec<ScreenTri>,
) {
    let inside = c.map(|p| p.z >= near);
    let n_in = inside.iter().filter(|b| **b).count();
    if n_in == 0 {
        return;
    }
    let mut poly: [Vector3; 4] = [Vector3::zeros(); 4];
    let mut n = 0;
    if n_in == 3 {
        poly[..3].copy_from_slice(c);
        n = 3;
    } else {
        for i in 0..3 {
            let (a, b) = (c[i], c[(i + 1) % 3]);
            if inside[i] {
                poly[n] = a;
                n += 1;
            }
            if inside[i] != inside[(i + 1) % 3] {
                let t = (near - a.z) / (b.z - a.z);
                poly[n] = a + (b - a) * t;
                n += 1;
            }
        }
    }
    let proj = |p: &Vector3| [k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, 1.0 / p.z];
    let (w, h) = (k.width as i32, k.height as i32);
    for j in 1..n.saturating_sub(1) {
        let v = [proj(&poly[0]), proj(&poly[j]), proj(&poly[j + 1])];
        let umin = v.iter().map(|p| p[0]).fold(f32::INFINITY, f32::min);
        let umax = v.iter().map(|p| p[0]).fold(f32::NEG_INFINITY, f32::max);
        let vmin = v.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
        let vmax = v.iter().map(|p| p[1]).fold(f32::NEG_INFINITY, f32::max);
        let bbox = [
            (umin - 0.5).ceil().max(0.0) as i32,
            (vmin - 0.5).ceil().max(0.0) as i32,
            ((umax - 0.5).floor() as i32).min(w - 1),
            ((vmax - 0.5).floor() as i32).min(h - 1),
        ];
        if bbox[0] > bbox[2] || bbox[1] > bbox[3] {
            continue;
        }
        out.push(ScreenTri { v, bbox, surface: id, glass });
    }
}

/// Rasterises one triangle into a band of `rows` rows starting at image row `v0`.
fn raster(t: &ScreenTri, v0: usize, rows: usize, w: usize, zbuf: &mut [f32], ibuf: &mut [u32]) {
    let [a, b, c] = t.v;
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if area.abs() < 1e-12 {
        return;
    }
    let inv_area = 1.0 / area;
    let y0 = (t.bbox[1] as usize).max(v0);
    let y1 = (t.bbox[3] as usize).min(v0 + rows - 1);
    if y0 > y1 {
        return;
    }
    let (x0, x1) = (t.bbox[0] as usize, t.bbox[2] as usize);
    // Edge functions, normalised so that inside is >= 0 whatever the winding.
    let edge = |p: [f32; 3], q: [f32; 3]| {
        let (ea, eb) = ((p[1] - q[1]) * inv_area, (q[0] - p[0]) * inv_area);
        let ec = (p[0] * q[1] - p[1] * q[0]) * inv_area;
        (ea, eb, ec)
    };
    let e0 = edge(b, c); // weight of a
    let e1 = edge(c, a); // weight of b
    let e2 = edge(a, b); // weight of c
    for y in y0..=y1 {
        let py = y as f32 + 0.5;
        let row = (y - v0) * w;
        let px = x0 as f32 + 0.5;
        let mut w0 = e0.0 * px + e0.1 * py + e0.2;
        let mut w1 = e1.0 * px + e1.1 * py + e1.2;
        let mut w2 = e2.0 * px + e2.1 * py + e2.2;
        for x in x0..=x1 {
            if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                let inv_z = w0 * a[2] + w1 * b[2] + w2 * c[2];
                let z = 1.0 / inv_z;
                let i = row + x;
                if z < zbuf[i] {
                    zbuf[i] = z;
                    ibuf[i] = t.surface;
                }
            }
            w0 += e0.0;
            w1 += e1.0;
            w2 += e2.0;
        }
    }
}
