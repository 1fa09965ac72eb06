//! Depth cleaning: stereo cameras smear depth across object boundaries ("flying pixels"); the paper
//! removes them with a Canny edge filter on the depth image and drops returns outside the sensor's
//! trusted range.

use crate::{Result, VmError};
use egonav_core::RgbdFrame;

/// Depth of code 1 in the log-depth image the edge detector sees, metres.
const LOG_DEPTH_NEAR: f32 = 0.1;
/// Depth of code 255 (anything farther saturates), metres.
const LOG_DEPTH_FAR: f32 = 20.0;

/// How a depth image is cleaned before it enters the frame buffer.
///
/// The edge detector runs on an 8-bit *log-depth* image (code 1 at 0.1 m, 255 at 20 m and beyond,
/// 0 for no return, ≈ 48 codes per unit of ln(depth)), so its thresholds mean a relative depth step
/// whatever the range: a 1.5 m box in front of a 4 m wall gives a Sobel magnitude near 100, a floor
/// seen from chest height stays below 15 down to the 10 m limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthCleaning {
    /// Returns nearer than this are dropped, metres (`0.3`, the paper's).
    pub min_depth: f32,
    /// Returns farther than this are dropped, metres (`10.0`, the paper's).
    pub max_depth: f32,
    /// Whether the Canny edge filter runs at all (`true`).
    pub edge_filter: bool,
    /// Canny hysteresis low threshold, Sobel magnitude in log-depth codes (`30.0`).
    pub canny_low: f32,
    /// Canny hysteresis high threshold (`60.0`).
    pub canny_high: f32,
    /// Pixels within this many pixels of an edge are dropped too, since flying pixels straddle
    /// both sides of the boundary (`1`).
    pub edge_margin_px: u32,
    /// Only every `pixel_stride`-th pixel along both image axes enters the buffer (`1`: all, as
    /// the paper describes). 2 quarters the VM build's work at 0.4° sampling for a 424-wide
    /// D455 stream, still finer than the panorama's 1° pixels; the edge filter always runs at
    /// full resolution.
    pub pixel_stride: u32,
}

impl Default for DepthCleaning {
    fn default() -> Self {
        Self {
            min_depth: 0.3,
            max_depth: 10.0,
            edge_filter: true,
            canny_low: 30.0,
            canny_high: 60.0,
            edge_margin_px: 1,
            pixel_stride: 1,
        }
    }
}

impl DepthCleaning {
    /// Checks the ranges of every field.
    pub fn validate(&self) -> Result<()> {
        if !(self.min_depth >= 0.0 && self.min_depth < self.max_depth && self.max_depth.is_finite()) {
            return Err(VmError::Config {
                field: "depth_cleaning.min_depth/max_depth",
                value: format!("{}..{}", self.min_depth, self.max_depth),
                reason: "need 0 <= min_depth < max_depth < inf",
            });
        }
        if !(self.canny_low >= 0.0 && self.canny_low <= self.canny_high && self.canny_high.is_finite()) {
            return Err(VmError::Config {
                field: "depth_cleaning.canny_low/canny_high",
                value: format!("{}..{}", self.canny_low, self.canny_high),
                reason: "need 0 <= canny_low <= canny_high",
            });
        }
        if !(1..=16).contains(&self.pixel_stride) {
            return Err(VmError::Config {
                field: "depth_cleaning.pixel_stride",
                value: self.pixel_stride.to_string(),
                reason: "1 to 16",
            });
        }
        if self.edge_margin_px > 16 {
            return Err(VmError::Config {
                field: "depth_cleaning.edge_margin_px",
                value: self.edge_margin_px.to_string(),
                reason: "at most 16",
            });
        }
        Ok(())
    }

    /// The cleaned depth image of `frame` (metres, `0.0` = dropped), row-major.
    pub fn clean(&self, frame: &RgbdFrame) -> Vec<f32> {
        let (w, h) = (frame.intrinsics().width, frame.intrinsics().height);
        let depth = frame.depth();
        let in_range = |d: f32| d >= self.min_depth && d <= self.max_depth;
        if !self.edge_filter {
            return depth.iter().map(|&d| if in_range(d) { d } else { 0.0 }).collect();
        }
        let edges = self.edge_mask(w, h, depth);
        depth.iter().zip(&edges).map(|(&d, &edge)| if in_range(d) && !edge { d } else { 0.0 }).collect()
    }

    /// Pixels on or next to a Canny edge of the log-depth image.
    fn edge_mask(&self, w: u32, h: u32, depth: &[f32]) -> Vec<bool> {
        let scale = 254.0 / (LOG_DEPTH_FAR / LOG_DEPTH_NEAR).ln();
        let codes: Vec<f32> = depth
            .iter()
            .map(
                |&d| if d <= 0.0 { 0.0 } else { (1.0 + scale * (d / LOG_DEPTH_NEAR).ln()).clamp(1.0, 255.0) },
            )
            .collect();
        let (w, h) = (w as usize, h as usize);
        let edges = canny(&codes, w, h, self.canny_low, self.canny_high);
        let m = self.edge_margin_px as usize;
        // Separable dilation by the margin: rows, then columns.
        let mut rows = vec![false; w * h];
        for v in 0..h {
            let line = &edges[v * w..(v + 1) * w];
            for (u, out) in rows[v * w..(v + 1) * w].iter_mut().enumerate() {
                *out = line[u.saturating_sub(m)..(u + m + 1).min(w)].iter().any(|&e| e);
            }
        }
        let mut mask = vec![false; w * h];
        for v in 0..h {
            for u in 0..w {
                mask[v * w + u] = (v.saturating_sub(m)..(v + m + 1).min(h)).any(|vv| rows[vv * w + u]);
            }
        }
        mask
    }
}

/// Canny's edge detector on an `f32` image, row-major `w` × `h`: Gaussian blur (σ = 1.4, as
/// `imageproc`'s), Sobel gradients, non-maximum suppression along the gradient direction
/// (quantised to 0°, 45°, 90°, 135° by comparisons, not atan2), and hysteresis (edges are pixels
/// at or above `high`, grown through 8-connected pixels at or above `low`). Borders are clamped.
///
/// Written here rather than taken from `imageproc` because its generic filters cost ~850
/// instructions per pixel (12 ms for a 424×240 frame, measured), a quarter of a core at 20 Hz;
/// this one works on the log-depth values directly, without 8-bit rounding.
pub fn canny(img: &[f32], w: usize, h: usize, low: f32, high: f32) -> Vec<bool> {
    if w == 0 || h == 0 || img.len() != w * h {
        return vec![false; img.len()];
    }
    const SIGMA: f32 = 1.4;
    const RADIUS: usize = 4; // ⌈3σ⌉
    let mut kernel = [0f32; 2 * RADIUS + 1];
    for (i, k) in kernel.iter_mut().enumerate() {
        let x = i as f32 - RADIUS as f32;
        *k = (-x * x / (2.0 * SIGMA * SIGMA)).exp();
    }
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;

    // Separable blur: horizontal, then vertical.
    let mut tmp = vec![0f32; w * h];
    for v in 0..h {
        let row = &img[v * w..(v + 1) * w];
        for u in 0..w {
            let mut acc = 0.0;
            for (i, k) in kernel.iter().enumerate() {
                acc += k * row[clamp(u as isize + i as isize - RADIUS as isize, w)];
            }
            tmp[v * w + u] = acc;
        }
    }
    let mut blurred = vec![0f32; w * h];
    for v in 0..h {
        let out = &mut blurred[v * w..(v + 1) * w];
        for (i, k) in kernel.iter().enumerate() {
            let src = &tmp[clamp(v as isize + i as isize - RADIUS as isize, h) * w..][..w];
            for (o, s) in out.iter_mut().zip(src) {
                *o += k * s;
            }
        }
    }

    // Sobel gradients and their magnitude.
    let mut gx = vec![0f32; w * h];
    let mut gy = vec![0f32; w * h];
    let mut mag = vec![0f32; w * h];
    for v in 0..h {
        let (up, down) = (clamp(v as isize - 1, h) * w, clamp(v as isize + 1, h) * w);
        let mid = v * w;
        for u in 0..w {
            let (l, r) = (clamp(u as isize - 1, w), clamp(u as isize + 1, w));
            let p = |row: usize, col: usize| blurred[row + col];
            let x = (p(up, r) + 2.0 * p(mid, r) + p(down, r)) - (p(up, l) + 2.0 * p(mid, l) + p(down, l));
            let y = (p(down, l) + 2.0 * p(down, u) + p(down, r)) - (p(up, l) + 2.0 * p(up, u) + p(up, r));
            gx[mid + u] = x;
            gy[mid + u] = y;
            mag[mid + u] = (x * x + y * y).sqrt();
        }
    }

    // Non-maximum suppression: keep a pixel only if it is a maximum along its gradient.
    const TAN_22_5: f32 = 0.414_213_57;
    let mut strength = vec![0u8; w * h]; // 0 none, 1 weak, 2 strong
    for v in 1..h.saturating_sub(1) {
        for u in 1..w.saturating_sub(1) {
            let i = v * w + u;
            let m = mag[i];
            if m < low {
                continue;
            }
            let (x, y) = (gx[i], gy[i]);
            let (ax, ay) = (x.abs(), y.abs());
            let (a, b) = if ay <= TAN_22_5 * ax {
                (mag[i - 1], mag[i + 1]) // horizontal gradient
            } else if ax <= TAN_22_5 * ay {
                (mag[i - w], mag[i + w]) // vertical gradient
            } else if (x > 0.0) == (y > 0.0) {
                (mag[i - w - 1], mag[i + w + 1]) // down-right diagonal
            } else {
                (mag[i - w + 1], mag[i + w - 1]) // down-left diagonal
            };
            if m >= a && m >= b {
                strength[i] = if m >= high { 2 } else { 1 };
            }
        }
    }

    // Hysteresis: grow strong edges through weak ones.
    let mut edges = vec![false; w * h];
    let mut stack: Vec<usize> = Vec::new();
    for start in 0..w * h {
        if strength[start] != 2 || edges[start] {
            continue;
        }
        edges[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (u, v) = ((i % w) as isize, (i / w) as isize);
            for dv in -1..=1 {
                for du in -1..=1 {
                    let (nu, nv) = (u + du, v + dv);
                    if nu < 0 || nv < 0 || nu >= w as isize || nv >= h as isize {
                        continue;
                    }
                    let n = nv as usize * w + nu as usize;
                    if strength[n] > 0 && !edges[n] {
                        edges[n] = true;
                        stack.push(n);
                    }
                }
            }
        }
    }
    edges
}

#[cfg(test)]
mod tests {
    use super::*;
    use egonav_core::PinholeIntrinsics;

    fn frame_from_depth(w: u32, h: u32, depth: Vec<f32>) -> RgbdFrame {
        let k = PinholeIntrinsics::from_hfov(w, h, 1.5).unwrap();
        let n = (w * h) as usize;
        RgbdFrame::new(0.0, k, vec![[128; 3]; n], depth, vec![3; n]).unwrap()
    }

    /// A box at 1.5 m in front of a wall at 4 m, with a two-pixel band of flying pixels
    /// interpolated between them, as a stereo matcher produces.
    fn step_scene() -> (u32, u32, Vec<f32>) {
        let (w, h) = (120u32, 80u32);
        let mut depth = vec![4.0f32; (w * h) as usize];
        for v in 20..60 {
            for u in 30..70 {
                depth[v * w as usize + u] = 1.5;
            }
            // Flying pixels on the right edge of the box.
            depth[v * w as usize + 70] = 2.3;
            depth[v * w as usize + 71] = 3.1;
        }
        (w, h, depth)
    }

    #[test]
    fn removes_flying_pixels_at_a_depth_step() {
        let (w, h, depth) = step_scene();
        let cleaned = DepthCleaning::default().clean(&frame_from_depth(w, h, depth));
        for v in 22..58 {
            for u in [70usize, 71] {
                assert_eq!(cleaned[v * w as usize + u], 0.0, "flying pixel at ({u}, {v}) survived");
            }
        }
    }

    #[test]
    fn keeps_flat_surfaces_intact() {
        let (w, h, depth) = step_scene();
        let cleaned = DepthCleaning::default().clean(&frame_from_depth(w, h, depth.clone()));
        // Away from the box boundary (more than 4 px) every pixel survives, on the box and the wall.
        let mut kept = 0;
        let mut total = 0;
        for v in 0..h as usize {
            for u in 0..w as usize {
                let near_boundary = (16..=64).contains(&v)
                    && (26..=76).contains(&u)
                    && !((24..=56).contains(&v) && (34..=66).contains(&u));
                if !near_boundary {
                    total += 1;
                    kept += usize::from(cleaned[v * w as usize + u] == depth[v * w as usize + u]);
                }
            }
        }
        assert_eq!(kept, total, "flat pixels dropped: {}", total - kept);
    }

    #[test]
    fn keeps_a_floor_seen_from_chest_height() {
        // A floor 1.3 m below a level camera: depth = 1.3 fy / (v + 0.5 - cy) below the horizon.
        let (w, h) = (424u32, 240u32);
        let k = PinholeIntrinsics::d455(w, h);
        let mut depth = vec![0.0f32; (w * h) as usize];
        for v in 0..h {
            let dv = v as f32 + 0.5 - k.cy;
            if dv > 0.0 {
                for u in 0..w {
                    depth[(v * w + u) as usize] = 1.3 * k.fy / dv;
                }
            }
        }
        let frame = RgbdFrame::new(0.0, k, vec![[0; 3]; depth.len()], depth.clone(), vec![0; depth.len()]);
        let cleaned = DepthCleaning::default().clean(&frame.unwrap());
        let valid = depth.iter().filter(|d| (0.3..=10.0).contains(*d)).count();
        let kept = cleaned.iter().filter(|d| **d > 0.0).count();
        // Only the band next to the 10 m cut-off and the image border may go.
        assert!(kept as f32 > 0.97 * valid as f32, "kept {kept} of {valid}");
    }

    #[test]
    fn canny_finds_a_thin_edge_and_applies_hysteresis() {
        let (w, h) = (40usize, 30usize);
        assert!(canny(&vec![50.0; w * h], w, h, 30.0, 60.0).iter().all(|e| !e), "flat: no edge");
        // A vertical step of 100 between columns 19 and 20: one thin line of edge pixels.
        let step: Vec<f32> = (0..w * h).map(|i| if i % w < 20 { 0.0 } else { 100.0 }).collect();
        let edges = canny(&step, w, h, 30.0, 60.0);
        for v in 2..h - 2 {
            let cols: Vec<usize> = (0..w).filter(|u| edges[v * w + u]).collect();
            assert!(cols.len() == 1 && (19..=20).contains(&cols[0]), "row {v}: {cols:?}");
        }
        // A step fading down the image, 100·exp(−v/8): strong (Sobel ≥ 60) in the top rows, weak
        // (≥ 10) down to about row 24. Hysteresis keeps the weak part grown from the strong part…
        let fading = |gain: f32| -> Vec<f32> {
            (0..w * h)
                .map(|i| if i % w < 20 { 0.0 } else { gain * 100.0 * (-((i / w) as f32) / 8.0).exp() })
                .collect()
        };
        let edges = canny(&fading(1.0), w, h, 10.0, 60.0);
        assert!(edges[20 * w + 19] || edges[20 * w + 20], "weak part grown from the strong part");
        assert!(!edges[28 * w + 19] && !edges[28 * w + 20], "below the low threshold");
        // … and drops the same weak edge when nothing strong touches it.
        let edges = canny(&fading(0.2), w, h, 10.0, 60.0);
        assert!(edges.iter().all(|e| !e));
    }

    #[test]
    fn drops_out_of_range_returns() {
        let depth = vec![0.2, 0.3, 5.0, 10.0, 10.5, 0.0];
        let cfg = DepthCleaning { edge_filter: false, ..Default::default() };
        let cleaned = cfg.clean(&frame_from_depth(6, 1, depth));
        assert_eq!(cleaned, [0.0, 0.3, 5.0, 10.0, 0.0, 0.0]);
        assert!(DepthCleaning { min_depth: 3.0, max_depth: 1.0, ..Default::default() }.validate().is_err());
    }
}
