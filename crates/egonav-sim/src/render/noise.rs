//! D455-like depth noise: range limits, RMS error growing with range squared, flying pixels and
//! holes at depth edges, the stereo shadow beside foreground objects, and sparse dropouts.
//!
//! Model (Intel's D400 depth-error formula): `σ_z = z² · s / (f · B)` with subpixel RMS `s`
//! (0.08 px), focal length `f` in pixels of the stream, baseline `B` (95 mm). Every draw comes from
//! a stream seeded per frame; with `enabled = false` only the range limits apply.

use rand::{Rng as _, RngCore as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::{IndexedParallelIterator as _, ParallelIterator as _, ParallelSliceMut as _};

use super::CameraConfig;

/// Depth noise settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthNoise {
    /// Master switch (true).
    pub enabled: bool,
    /// Subpixel disparity RMS, px (0.08).
    pub subpixel: f32,
    /// Stereo baseline, m (0.095).
    pub baseline: f32,
    /// A depth edge is a jump larger than `edge_abs + edge_rel · z` to a 4-neighbour, m (0.08, 0.04).
    pub edge_abs: f32,
    /// Relative part of the edge threshold (0.04).
    pub edge_rel: f32,
    /// Probability that an edge pixel becomes a flying pixel (between fore- and background) (0.35).
    pub flying_prob: f32,
    /// Probability that an edge pixel becomes a hole (0.3).
    pub edge_hole_prob: f32,
    /// Blank the stereo shadow left of foreground objects (true).
    pub stereo_shadow: bool,
    /// Random dropout probability anywhere (0.003).
    pub dropout_prob: f32,
}

impl Default for DepthNoise {
    fn default() -> Self {
        Self {
            enabled: true,
            subpixel: 0.08,
            baseline: 0.095,
            edge_abs: 0.08,
            edge_rel: 0.04,
            flying_prob: 0.35,
            edge_hole_prob: 0.3,
            stereo_shadow: true,
            dropout_prob: 0.003,
        }
    }
}

impl DepthNoise {
    /// No noise at all (range limits still apply).
    pub const OFF: Self = Self {
        enabled: false,
        subpixel: 0.08,
        baseline: 0.095,
        edge_abs: 0.08,
        edge_rel: 0.04,
        flying_prob: 0.0,
        edge_hole_prob: 0.0,
        stereo_shadow: false,
        dropout_prob: 0.0,
    };

    /// RMS depth error at range `z` for focal length `fx` (pixels).
    pub fn rms_at(&self, z: f32, fx: f32) -> f32 {
        z * z * self.subpixel / (fx * self.baseline)
    }
}

/// Standard normal draw from an Irwin–Hall sum of four uniforms (variance-corrected): cheap and
/// deterministic; tails are bounded at ±3.46 σ, fine for a sensor model.
fn fast_normal(rng: &mut ChaCha8Rng) -> f32 {
    let x = rng.next_u64();
    let s: u32 = (0..4).map(|k| ((x >> (16 * k)) & 0xffff) as u32).sum();
    (s as f32 / 65535.0 - 2.0) * 3.0f32.sqrt()
}

/// Applies range limits and (if enabled) noise to clean optical-z depth (`INFINITY` = no return).
/// Returns depth with 0 for "no return".
pub fn apply(config: &CameraConfig, clean: &[f32], seed: u64) -> Vec<f32> {
    let k = config.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let n = &config.noise;
    let (lo, hi) = (config.min_range, config.max_range);
    let limit = |z: f32| if z.is_finite() && z >= lo && z <= hi { z } else { 0.0 };
    if !n.enabled {
        return clean.iter().map(|z| limit(*z)).collect();
    }
    let fx = k.fx;
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (v as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let at = |u: usize, v: usize| clean[v * w + u];
        for (u, out) in row.iter_mut().enumerate() {
            let z = at(u, v);
            if !z.is_finite() {
                *out = 0.0;
                continue;
            }
            // Edge test against the 4-neighbourhood.
            let thresh = n.edge_abs + n.edge_rel * z;
            let mut far_neighbour: Option<f32> = None;
            for (du, dv) in [(-1i32, 0i32), (1, 0), (0, -1), (0, 1)] {
                let (uu, vv) = (u as i32 + du, v as i32 + dv);
                if uu < 0 || vv < 0 || uu >= w as i32 || vv >= h as i32 {
                    continue;
                }
                let zn = at(uu as usize, vv as usize);
                if (zn - z).abs() > thresh || !zn.is_finite() {
                    far_neighbour =
                        Some(far_neighbour.map_or(zn, |f: f32| if zn.is_finite() { f.max(zn) } else { f }));
                }
            }
            let r: f32 = rng.random();
            let mut d = z + n.rms_at(z, fx) * fast_normal(&mut rng);
            if let Some(zn) = far_neighbour {
                if r < n.flying_prob && zn.is_finite() {
                    let t: f32 = rng.random_range(0.2..0.8);
                    d = z + (zn - z) * t;
                } else if r < n.flying_prob + n.edge_hole_prob {
                    d = 0.0;
                }
            }
            if rng.random::<f32>() < n.dropout_prob {
                d = 0.0;
            }
            *out = if d > 0.0 { limit(d) } else { 0.0 };
        }
        if n.stereo_shadow {
            // The depth image is registered to the left imager: background just left of a
            // foreground object is not seen by the right imager. Shadow width in pixels is
            // f·B·(1/z_fg − 1/z_bg).
            let mut u = w - 1;
            while u > 0 {
                let (z_fg, z_bg) = (at(u, v), at(u - 1, v));
                if z_fg.is_finite() && z_bg > z_fg + n.edge_abs + n.edge_rel * z_fg {
                    let inv_bg = if z_bg.is_finite() { 1.0 / z_bg } else { 0.0 };
                    let width = (fx * n.baseline * (1.0 / z_fg - inv_bg)).round() as usize;
                    for s in 1..=width.min(u) {
                        let uu = u - s;
                        if at(uu, v) > z_fg + n.edge_abs {
                            row[uu] = 0.0;
                        }
                    }
                }
                u -= 1;
            }
        }
    });
    out
}
