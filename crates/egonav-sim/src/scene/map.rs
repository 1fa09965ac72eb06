//! Top-down maps of a scene, as PNG-ready RGB images.

use egonav_core::math::Real;
use image::RgbImage;

use super::Scene;
use crate::geometry::{ShapeKind, Solid};

/// How a map is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapStyle {
    /// Resolution, pixels per metre (25 by default).
    pub pixels_per_metre: Real,
    /// Margin around the scene bounds, metres (0.5 by default).
    pub margin: Real,
}

impl Default for MapStyle {
    fn default() -> Self {
        Self { pixels_per_metre: 25.0, margin: 0.5 }
    }
}

/// Draws the scene's static solids, its doors at `door_openness` (closed when empty), the
/// `dynamic` solids (pedestrians, carts at some instant), an optional robot path, and the start
/// (green) and goal (magenta) markers.
pub fn render_map(
    scene: &Scene,
    style: &MapStyle,
    door_openness: &[Real],
    dynamic: &[Solid],
    path: &[[Real; 2]],
) -> RgbImage {
    let [x0, y0, x1, y1] = scene.bounds;
    let (x0, y0, x1, y1) = (x0 - style.margin, y0 - style.margin, x1 + style.margin, y1 + style.margin);
    let ppm = style.pixels_per_metre;
    let w = ((x1 - x0) * ppm).ceil().max(1.0) as u32;
    let h = ((y1 - y0) * ppm).ceil().max(1.0) as u32;
    let mut img = RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let to_px = |x: Real, y: Real| ((x - x0) * ppm, (y1 - y) * ppm);
    let mut layers: Vec<&Solid> = scene.solids.iter().filter(|s| s.z_range().0 < 1.9).collect();
    // Low things first so walls and glass draw on top.
    layers.sort_by(|a, b| a.z_range().1.total_cmp(&b.z_range().1));
    let doors: Vec<Solid> = scene
        .doors
        .iter()
        .enumerate()
        .map(|(i, d)| d.leaf(door_openness.get(i).copied().unwrap_or(0.0)))
        .collect();
    for solid in layers.into_iter().chain(&doors).chain(dynamic) {
        let color = if solid.material.glass { [60, 200, 230] } else { solid.class.color() };
        fill_solid(&mut img, solid, &to_px, ppm, color);
    }
    for p in path {
        let (u, v) = to_px(p[0], p[1]);
        dot(&mut img, u, v, 1.2, [20, 160, 60]);
    }
    let (u, v) = to_px(scene.start[0], scene.start[1]);
    dot(&mut img, u, v, 5.0, [0, 170, 0]);
    let (c, s) = (scene.start[2].cos(), scene.start[2].sin());
    for k in 0..12 {
        dot(&mut img, u + c * k as Real * 1.2, v - s * k as Real * 1.2, 1.5, [0, 110, 0]);
    }
    if let Some(g) = scene.goal {
        let (u, v) = to_px(g[0], g[1]);
        dot(&mut img, u, v, 5.0, [200, 0, 200]);
    }
    img
}

fn fill_solid(
    img: &mut RgbImage,
    solid: &Solid,
    to_px: &dyn Fn(Real, Real) -> (Real, Real),
    ppm: Real,
    color: [u8; 3],
) {
    match solid.shape {
        ShapeKind::Cylinder { radius, .. } => {
            let (u, v) = to_px(solid.center.x, solid.center.y);
            dot(img, u, v, (radius * ppm).max(1.0), color);
        }
        ShapeKind::Box { .. } => {
            let Some(corners) = solid.footprint() else { return };
            let pts = corners.map(|c| to_px(c[0], c[1]));
            let (umin, umax) = pts.iter().fold((Real::MAX, Real::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
            let (vmin, vmax) = pts.iter().fold((Real::MAX, Real::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
            let (w, h) = (img.width() as i64, img.height() as i64);
            let inside = |u: Real, v: Real| {
                // Image y points down, so the footprint's winding flips: accept either sign.
                let mut sign = 0i8;
                for k in 0..4 {
                    let (a, b) = (pts[k], pts[(k + 1) % 4]);
                    let cross = (b.0 - a.0) * (v - a.1) - (b.1 - a.1) * (u - a.0);
                    let s = if cross > 0.0 {
                        1
                    } else if cross < 0.0 {
                        -1
                    } else {
                        0
                    };
                    if s != 0 {
                        if sign != 0 && s != sign {
                            return false;
                        }
                        sign = s;
                    }
                }
                true
            };
            let thin = umax - umin < 1.5 || vmax - vmin < 1.5;
            for v in (vmin.floor() as i64).max(0)..=(vmax.ceil() as i64).min(h - 1) {
                for u in (umin.floor() as i64).max(0)..=(umax.ceil() as i64).min(w - 1) {
                    if thin || inside(u as Real + 0.5, v as Real + 0.5) {
                        img.put_pixel(u as u32, v as u32, image::Rgb(color));
                    }
                }
            }
        }
    }
}

fn dot(img: &mut RgbImage, u: Real, v: Real, r: Real, color: [u8; 3]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    for y in ((v - r).floor() as i64).max(0)..=((v + r).ceil() as i64).min(h - 1) {
        for x in ((u - r).floor() as i64).max(0)..=((u + r).ceil() as i64).min(w - 1) {
            if (x as Real + 0.5 - u).hypot(y as Real + 0.5 - v) <= r {
                img.put_pixel(x as u32, y as u32, image::Rgb(color));
            }
        }
    }
}
