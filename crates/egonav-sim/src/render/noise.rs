//! D455-like depth noise: range limits, RMS error growing with range squared, flying pixels and
//! holes at depth edges, the stereo shadow beside foreground objects, and sparse dropouts.
//!
//! Model (Intel's D400 depth-error formula): `σ_z = z² · s / (f · B)` with subpixel RMS `s`
//! (0.08 px), focal length `f` in pixels of the stream, baseline `B` (95 mm). Every draw comes from
//! a counter-based stream keyed by (frame seed, pixel); with `enabled = false` only the range
//! limits apply.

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

/// SplitMix64: a counter-based generator, so each pixel's draws depend only on (seed, pixel) and
/// the rows can run in parallel in any order.
fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Standard normal from an Irwin–Hall sum of three 16-bit uniforms (variance-corrected, the low
/// 48 bits of `x`): cheap and deterministic; tails are bounded at ±3 σ, fine for a sensor model.
fn normal_from_bits(x: u64) -> f32 {
    let s = (x & 0xffff) + ((x >> 16) & 0xffff) + ((x >> 32) & 0xffff);
    (s as f32 / 65535.0 - 1.5) * 2.0
}

/// Uniform in [0, 1) from 24 bits.
fn unit(x: u64, shift: u32) -> f32 {
    ((x >> shift) & 0xff_ffff) as f32 / 16_777_216.0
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
        let at = |u: usize, v: usize| clean[v * w + u];
        let gain = n.subpixel / (fx * n.baseline);
        // Neighbour rows (clamped at the borders: a pixel is its own neighbour there).
        let up = &clean[v.saturating_sub(1) * w..][..w];
        let mid = &clean[v * w..][..w];
        let down = &clean[(v + 1).min(h - 1) * w..][..w];
        for (u, out) in row.iter_mut().enumerate() {
            let z = mid[u];
            if !z.is_finite() {
                *out = 0.0;
                continue;
            }
            // Edge test against the 4-neighbourhood; the farthest differing neighbour is kept.
            let thresh = n.edge_abs + n.edge_rel * z;
            let neighbours = [mid[u.saturating_sub(1)], mid[(u + 1).min(w - 1)], up[u], down[u]];
            let mut far = f32::NEG_INFINITY;
            let mut edge = false;
            for zn in neighbours {
                // `INFINITY` (no return) counts as a jump; only finite neighbours give a depth.
                let jump = (zn - z).abs();
                if jump > thresh || jump.is_nan() {
                    edge = true;
                    if zn.is_finite() {
                        far = far.max(zn);
                    }
                }
            }
            let key = seed ^ ((v * w + u) as u64).wrapping_mul(0xd6e8_feb8_6659_fd93);
            let a = splitmix(key);
            let mut d = z + gain * z * z * normal_from_bits(a);
            if edge {
                let b = splitmix(key ^ 0x5bd1_e995);
                let r = unit(b, 0);
                if r < n.flying_prob && far.is_finite() {
                    let t = 0.2 + 0.6 * unit(b, 24);
                    d = z + (far - z) * t;
                } else if r < n.flying_prob + n.edge_hole_prob {
                    d = 0.0;
                }
            }
            if ((a >> 48) as f32) < n.dropout_prob * 65536.0 {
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
