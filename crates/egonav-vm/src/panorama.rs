//! The panorama itself: 180 rows × 360 columns, 1 pixel per degree, equirectangular, in the
//! egocentric frame at the present (DESIGN.md §4).
//!
//! With (x, y, z) in the egocentric frame:
//! - column = ⌊deg(atan2(x, y)) + 90⌋ mod 360: forward (+x) is column 180, left (+y) column 90,
//!   right column 270, and the seam (columns 359 | 0) lies straight behind;
//! - row = ⌊−deg(atan2(z, hypot(x, y)))⌋ + 90: up is toward row 0, the horizon between rows 89
//!   and 90; straight down is clamped into row 179;
//! - the nearest point wins each pixel, ties going to the older keyframe;
//! - with [`Carving`] (an option; not the paper's), the newest frame clears what it
//!   sees past: an older keyframe's point is dropped where the newest frame's points lie beyond
//!   it, so a door that opened or a person who walked on leaves the memory once the robot looks.
//!
//! The hot loop evaluates atan2 with a polynomial (Abramowitz & Stegun 4.4.49, error below 1e-7 rad,
//! i.e. at most 3e-5° after rounding to f32), so it vectorises; [`column_of`] and
//! [`row_of`] are the reference in f64, and a point's bin can differ from theirs only within
//! ~3e-5° of a bin boundary.

use egonav_core::EgocentricFrame;
use egonav_core::math::{Isometry3, Point3};
use rayon::prelude::*;

use crate::{FrameBuffer, PreparedFrame, Result, VmError};

/// Panorama height, rows (1° each, from straight up to straight down).
pub const ROWS: usize = 180;
/// Panorama width, columns (1° each).
pub const COLS: usize = 360;
/// Channels: R, G, B, range, semantic class.
pub const CHANNELS: usize = 5;
/// Index of the red channel (green and blue follow).
pub const CHANNEL_RGB: usize = 0;
/// Index of the range channel.
pub const CHANNEL_RANGE: usize = 3;
/// Index of the semantic channel.
pub const CHANNEL_SEMANTIC: usize = 4;

const PIXELS: usize = ROWS * COLS;
/// An empty pixel's key; also the dummy slot's index offset.
const EMPTY: u64 = u64::MAX;

/// How the panorama is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VmConfig {
    /// Points farther from the egocentric origin than this are dropped, metres (`10.0`; the range
    /// channel's maximum).
    pub max_range: f32,
    /// Semantic value written to pixels no point reached (`7`, unlabeled); their range is 0.
    pub unobserved_class: u8,
    /// Free-space carving by the newest frame (`None`, the paper's panorama: the nearest point of
    /// the keyframes wins, and the newest frame counts only once it is a keyframe).
    pub carving: Option<Carving>,
}

impl Default for VmConfig {
    fn default() -> Self {
        Self {
            max_range: 10.0,
            unobserved_class: egonav_core::SemanticClass::Unlabeled.index(),
            carving: None,
        }
    }
}

/// Free-space carving: the newest frame the buffer was offered (a keyframe or not) enters the
/// panorama, and it clears what it sees past. A point of an older keyframe is dropped when the
/// newest frame observed every pixel of the 3 × 3 neighbourhood of the point's pixel, each at a
/// range beyond the point's by more than `margin_m + margin_fraction × range`: along those rays
/// the space is free now (a door opened, a person walked on). Where the newest frame did not look
/// (behind the robot, outside its field of view, a hole in its depth) the keyframes stand as
/// they were. The neighbourhood and the margin keep the depth noise, flying pixels and the
/// camera's offset from the panorama's origin from carving what is still there: a point survives
/// wherever the newest frame sees anything at or before it within a degree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Carving {
    /// Absolute part of the margin, m (`0.15`).
    pub margin_m: f32,
    /// Part of the margin proportional to the point's range (`0.05`; the D455's depth error is
    /// about 1.5% at 4 m, 4% at 10 m).
    pub margin_fraction: f32,
}

impl Carving {
    /// The margins `[stack] carve_free_space = true` carves with (see the fields).
    pub const DEFAULT: Self = Self { margin_m: 0.15, margin_fraction: 0.05 };
}

impl Default for Carving {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl VmConfig {
    /// Checks the ranges of every field.
    pub fn validate(&self) -> Result<()> {
        if !(self.max_range.is_finite() && self.max_range > 0.0) {
            return Err(VmError::Config {
                field: "vm.max_range",
                value: self.max_range.to_string(),
                reason: "positive and finite",
            });
        }
        if usize::from(self.unobserved_class) >= egonav_core::SemanticClass::COUNT {
            return Err(VmError::Config {
                field: "vm.unobserved_class",
                value: self.unobserved_class.to_string(),
                reason: "a class index below 8",
            });
        }
        if let Some(c) = self.carving
            && !(c.margin_m.is_finite()
                && c.margin_m >= 0.0
                && c.margin_fraction.is_finite()
                && c.margin_fraction >= 0.0)
        {
            return Err(VmError::Config {
                field: "vm.carving",
                value: format!("{} m + {} of the range", c.margin_m, c.margin_fraction),
                reason: "finite, non-negative margins",
            });
        }
        Ok(())
    }
}

/// The reference column of a point in the egocentric frame.
pub fn column_of(p_in_ego: &Point3) -> usize {
    let deg = f64::from(p_in_ego.x).atan2(f64::from(p_in_ego.y)).to_degrees();
    ((deg + 90.0).floor() as i64).rem_euclid(COLS as i64) as usize
}

/// The reference row of a point in the egocentric frame.
pub fn row_of(p_in_ego: &Point3) -> usize {
    let (x, y, z) = (f64::from(p_in_ego.x), f64::from(p_in_ego.y), f64::from(p_in_ego.z));
    let deg = z.atan2(x.hypot(y)).to_degrees();
    ((-deg).floor() as i64 + 90).clamp(0, ROWS as i64 - 1) as usize
}

/// Elevation of the centre of pixel row `row`, rad (up positive; row 0 looks straight up).
pub fn row_elevation(row: usize) -> f32 {
    (89.5 - row as f32).to_radians()
}

/// Direction (unit vector in the egocentric frame) through the centre of pixel (`row`, `col`).
pub fn pixel_direction(row: usize, col: usize) -> nalgebra::Vector3<f32> {
    let azimuth = (col as f32 + 0.5 - 90.0).to_radians(); // atan2(x, y)
    let elevation = row_elevation(row);
    let (sa, ca) = azimuth.sin_cos();
    let (se, ce) = elevation.sin_cos();
    nalgebra::Vector3::new(sa * ce, ca * ce, se)
}

/// atan2(num, den) in degrees, branch-free so the loop around it vectorises.
#[inline(always)]
fn atan2_deg(num: f32, den: f32) -> f32 {
    let (an, ad) = (num.abs(), den.abs());
    let (hi, lo) = (an.max(ad), an.min(ad));
    let a = if hi > 0.0 { lo / hi } else { 0.0 };
    let s = a * a;
    // Abramowitz & Stegun 4.4.49: atan(a) on [0, 1], |error| ≤ 2e-8.
    // Plain multiply-adds: `mul_add` is a (slow) libm call on targets without FMA.
    let p = -0.004_054_058_f32;
    let p = p * s + 0.021_861_23;
    let p = p * s - 0.055_909_886;
    let p = p * s + 0.096_420_04;
    let p = p * s - 0.139_085_33;
    let p = p * s + 0.199_465_36;
    let p = p * s - 0.333_298_56;
    let p = p * s + 0.999_999_33;
    let r = p * a;
    let r = if an > ad { std::f32::consts::FRAC_PI_2 - r } else { r };
    let r = if den < 0.0 { std::f32::consts::PI - r } else { r };
    let r = if num < 0.0 { -r } else { r };
    r.to_degrees()
}

/// The visual memory: a 5 × 180 × 360 channels-first `f32` panorama, the layout the VM encoder
/// takes. R, G, B in [0, 1]; range in metres (0 = unobserved); semantic class index.
#[derive(Clone, Debug, PartialEq)]
pub struct VisualMemory {
    data: Vec<f32>,
    world_from_ego: Isometry3,
}

impl Default for VisualMemory {
    fn default() -> Self {
        Self::new()
    }
}

impl VisualMemory {
    /// An empty (all unobserved) panorama at the world origin.
    pub fn new() -> Self {
        let mut data = vec![0.0; CHANNELS * PIXELS];
        data[CHANNEL_SEMANTIC * PIXELS..].fill(f32::from(egonav_core::SemanticClass::Unlabeled.index()));
        Self { data, world_from_ego: Isometry3::identity() }
    }

    /// Builds the panorama of `buffer`'s keyframes in the egocentric frame of a rig at
    /// `world_from_rig` (its yaw only: roll and pitch do not tilt the panorama), on the current
    /// rayon thread pool; with [`VmConfig::carving`], with the buffer's newest frame too, which
    /// carves the older keyframes' points ([`Carving`]).
    pub fn build(buffer: &FrameBuffer, world_from_rig: &Isometry3, config: &VmConfig) -> Result<Self> {
        let mut vm = Self::new();
        vm.rebuild(buffer, world_from_rig, config)?;
        Ok(vm)
    }

    /// [`Self::build`] into this panorama's storage.
    pub fn rebuild(
        &mut self,
        buffer: &FrameBuffer,
        world_from_rig: &Isometry3,
        config: &VmConfig,
    ) -> Result<()> {
        config.validate()?;
        if !world_from_rig.to_homogeneous().iter().all(|v| v.is_finite()) {
            return Err(VmError::NonFinite { what: "rig pose" });
        }
        let ego = EgocentricFrame::of_rig(world_from_rig);
        let ego_from_world = ego.ego_from_world();
        let newest = match config.carving {
            Some(_) => buffer.newest_non_keyframe()?,
            None => None,
        };
        let mut frames: Vec<&PreparedFrame> = buffer.frames().collect();
        frames.extend(newest.as_ref());
        let mut offsets = Vec::with_capacity(frames.len() + 1);
        offsets.push(0u32);
        for f in &frames {
            let last = offsets.last().copied().unwrap_or(0);
            offsets.push(last + f.len() as u32);
        }

        let max_range = config.max_range;
        // With carving, the newest frame is rasterised first, on its own: what it sees decides
        // which older points are dropped.
        let (older, carved_by) = match (config.carving, frames.split_last()) {
            (Some(carving), Some((&last, older))) => {
                let mut keys = vec![EMPTY; PIXELS + 1];
                let ego_from_rig = ego_from_world * last.world_from_rig;
                rasterise(last, &ego_from_rig, offsets[older.len()], max_range, None, &mut keys);
                let below = carving_thresholds(&keys, carving);
                (older, Some((keys, below)))
            }
            _ => (&frames[..], None),
        };
        let below = carved_by.as_ref().map(|(_, below)| below.as_slice());

        // Split the keyframes into one contiguous group per thread, each with its own key buffer.
        let threads = rayon::current_num_threads().clamp(1, older.len().max(1));
        let per_group = older.len().div_ceil(threads).max(1);
        let groups: Vec<(usize, &[&PreparedFrame])> =
            older.chunks(per_group).enumerate().map(|(g, c)| (g * per_group, c)).collect();
        let rasterise_group = |&(first, group): &(usize, &[&PreparedFrame])| {
            let mut keys = vec![EMPTY; PIXELS + 1];
            for (i, frame) in group.iter().enumerate() {
                let ego_from_rig = ego_from_world * frame.world_from_rig;
                rasterise(frame, &ego_from_rig, offsets[first + i], max_range, below, &mut keys);
            }
            keys
        };
        let keys = if groups.len() <= 1 {
            groups.first().map(rasterise_group).unwrap_or_else(|| vec![EMPTY; PIXELS + 1])
        } else {
            groups
                .par_iter()
                .map(rasterise_group)
                .reduce_with(merge_min)
                .unwrap_or_else(|| vec![EMPTY; PIXELS + 1])
        };
        let keys = match carved_by {
            Some((newest_keys, _)) => merge_min(keys, newest_keys),
            None => keys,
        };

        self.world_from_ego = ego.world_from_ego;
        self.fill(&keys[..PIXELS], &frames, &offsets, config);
        Ok(())
    }

    /// What the newest frame `buffer` was offered (a keyframe or not) sees, on its own, from the
    /// egocentric frame of a rig at `world_from_rig`: per pixel (row-major, as the panorama), the
    /// range of the nearest point it put there, m, `0` where it put none; `None` for an empty
    /// buffer. The [`ObstacleMemory`](crate::ObstacleMemory) forgets what this view sees past.
    pub fn newest_ranges(
        buffer: &FrameBuffer,
        world_from_rig: &Isometry3,
        config: &VmConfig,
    ) -> Result<Option<Vec<f32>>> {
        config.validate()?;
        if !world_from_rig.to_homogeneous().iter().all(|v| v.is_finite()) {
            return Err(VmError::NonFinite { what: "rig pose" });
        }
        let newest = buffer.newest_non_keyframe()?;
        let Some(frame) = newest.as_ref().or(buffer.frames().last()) else {
            return Ok(None);
        };
        let ego_from_world = EgocentricFrame::of_rig(world_from_rig).ego_from_world();
        let mut keys = vec![EMPTY; PIXELS + 1];
        rasterise(frame, &(ego_from_world * frame.world_from_rig), 0, config.max_range, None, &mut keys);
        keys.truncate(PIXELS);
        Ok(Some(
            keys.into_iter()
                .map(|key| if key == EMPTY { 0.0 } else { f32::from_bits((key >> 32) as u32).sqrt() })
                .collect(),
        ))
    }

    fn fill(&mut self, keys: &[u64], frames: &[&PreparedFrame], offsets: &[u32], config: &VmConfig) {
        let (rgb, rest) = self.data.split_at_mut(CHANNEL_RANGE * PIXELS);
        let (range, semantic) = rest.split_at_mut(PIXELS);
        for (pixel, &key) in keys.iter().enumerate() {
            if key == EMPTY {
                rgb[pixel] = 0.0;
                rgb[PIXELS + pixel] = 0.0;
                rgb[2 * PIXELS + pixel] = 0.0;
                range[pixel] = 0.0;
                semantic[pixel] = f32::from(config.unobserved_class);
                continue;
            }
            let index = (key & 0xffff_ffff) as u32;
            let frame_index = offsets.partition_point(|&o| o <= index) - 1;
            let frame = frames[frame_index];
            let point = (index - offsets[frame_index]) as usize;
            let [r, g, b] = frame.rgb[point];
            rgb[pixel] = f32::from(r) / 255.0;
            rgb[PIXELS + pixel] = f32::from(g) / 255.0;
            rgb[2 * PIXELS + pixel] = f32::from(b) / 255.0;
            range[pixel] = f32::from_bits((key >> 32) as u32).sqrt();
            semantic[pixel] = f32::from(frame.class[point]);
        }
    }

    /// A panorama from its channels-first tensor `[5, 180, 360]` (as [`Self::as_tensor`] gives
    /// it) and its frame; `None` if the length is wrong.
    pub fn from_tensor(data: Vec<f32>, world_from_ego: Isometry3) -> Option<Self> {
        (data.len() == CHANNELS * PIXELS).then_some(Self { data, world_from_ego })
    }

    /// The channels-first tensor `[5, 180, 360]`.
    pub fn as_tensor(&self) -> &[f32] {
        &self.data
    }

    /// One channel, row-major `[180, 360]`.
    pub fn channel(&self, channel: usize) -> &[f32] {
        &self.data[channel * PIXELS..(channel + 1) * PIXELS]
    }

    /// Range at a pixel, metres (0 = unobserved).
    pub fn range(&self, row: usize, col: usize) -> f32 {
        self.data[CHANNEL_RANGE * PIXELS + row * COLS + col]
    }

    /// Semantic class index at a pixel.
    pub fn class(&self, row: usize, col: usize) -> u8 {
        self.data[CHANNEL_SEMANTIC * PIXELS + row * COLS + col] as u8
    }

    /// Colour at a pixel, [0, 1].
    pub fn rgb(&self, row: usize, col: usize) -> [f32; 3] {
        let i = row * COLS + col;
        [self.data[i], self.data[PIXELS + i], self.data[2 * PIXELS + i]]
    }

    /// Whether any point reached the pixel.
    pub fn observed(&self, row: usize, col: usize) -> bool {
        self.range(row, col) > 0.0
    }

    /// Number of observed pixels.
    pub fn observed_count(&self) -> usize {
        self.channel(CHANNEL_RANGE).iter().filter(|r| **r > 0.0).count()
    }

    /// The egocentric frame the panorama is expressed in.
    pub fn world_from_ego(&self) -> &Isometry3 {
        &self.world_from_ego
    }
}

/// The clone of the rasteriser this CPU takes (see [`rasterise`]): `avx512`, `avx2+fma`,
/// `sse4.1`, `baseline` (x86-64's SSE2), or `other` off x86. Figures of `egonav bench vm` name it.
pub fn rasteriser_path() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma");
        if cfg!(feature = "avx512") && avx2 && has!("avx512f") && has!("avx512bw") && has!("avx512vl") {
            "avx512"
        } else if avx2 {
            "avx2+fma"
        } else if has!("sse4.1") {
            "sse4.1"
        } else {
            "baseline"
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        "other"
    }
}

/// Compiled for AVX-512 (with the crate's `avx512` feature, on by default), AVX2+FMA and SSE4.1
/// too (where `floor` is one instruction and the loop vectorises), picked at run time by CPU
/// detection (`multiversion`), so the default x86-64 build keeps running everywhere; without the
/// feature an AVX-512 CPU takes the AVX2 clone, which is how it measures an AVX2 runner's path.
///
/// Reprojects one keyframe and keeps, per pixel, the smallest key: the bits of the squared range
/// (positive f32s order like their bit patterns, and r² like r) above the point's global index.
/// With `carve_below` (a squared range per pixel, [`carving_thresholds`]), a point nearer than
/// its pixel's threshold is dropped.
#[cfg_attr(
    feature = "avx512",
    multiversion::multiversion(targets(
        "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
        "x86_64+avx2+fma",
        "x86_64+sse4.1"
    ))
)]
#[cfg_attr(not(feature = "avx512"), multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+sse4.1")))]
fn rasterise(
    frame: &PreparedFrame,
    ego_from_rig: &Isometry3,
    base: u32,
    max_range: f32,
    carve_below: Option<&[f32]>,
    keys: &mut [u64],
) {
    const CHUNK: usize = 256;
    let r = ego_from_rig.rotation.to_rotation_matrix().into_inner();
    let [r00, r01, r02, r10, r11, r12, r20, r21, r22] =
        [r[(0, 0)], r[(0, 1)], r[(0, 2)], r[(1, 0)], r[(1, 1)], r[(1, 2)], r[(2, 0)], r[(2, 1)], r[(2, 2)]];
    let [tx, ty, tz] = [ego_from_rig.translation.x, ego_from_rig.translation.y, ego_from_rig.translation.z];
    let max_range2 = max_range * max_range;
    let mut slots = [0f32; CHUNK];
    let mut ranges2 = [0f32; CHUNK];
    for start in (0..frame.len()).step_by(CHUNK) {
        let end = (start + CHUNK).min(frame.len());
        let (xs, ys, zs) = (&frame.x[start..end], &frame.y[start..end], &frame.z[start..end]);
        // Pass 1, vectorisable: pixel slot and range of each point; dropped points go to the dummy
        // slot at PIXELS.
        let n = end - start;
        // Zipped output slices, not indexing: a bounds check in the loop stops it vectorising.
        let outputs = slots[..n].iter_mut().zip(&mut ranges2[..n]);
        for (((&px, &py), &pz), (slot_out, range2_out)) in xs.iter().zip(ys).zip(zs).zip(outputs) {
            let x = r00 * px + r01 * py + r02 * pz + tx;
            let y = r10 * px + r11 * py + r12 * pz + ty;
            let z = r20 * px + r21 * py + r22 * pz + tz;
            let h2 = x * x + y * y;
            let r2 = h2 + z * z;
            let azimuth = atan2_deg(x, y);
            let elevation = atan2_deg(z, h2.sqrt());
            // Bins in f32 (exact for these small integers): a float-to-int cast per point would be
            // scalarised (Rust's casts saturate), so the one cast happens in the scalar pass 2.
            let col = (azimuth + 90.0).floor();
            let col = if col < 0.0 { col + COLS as f32 } else { col };
            let col = if col >= COLS as f32 { col - COLS as f32 } else { col };
            let row = ((-elevation).floor() + 90.0).max(0.0).min(ROWS as f32 - 1.0);
            let keep = r2 > 0.0 && r2 <= max_range2;
            *slot_out = if keep { row * COLS as f32 + col } else { PIXELS as f32 };
            *range2_out = r2;
        }
        // Pass 2: scatter, nearest wins.
        let points = slots[..n].iter().zip(&ranges2[..n]).enumerate();
        match carve_below {
            None => {
                for (k, (&slot, &range2)) in points {
                    let key = (u64::from(range2.to_bits()) << 32) | u64::from(base + (start + k) as u32);
                    // Branch-free: whether a point wins is data-dependent and mispredicts often.
                    let slot = &mut keys[(slot as usize).min(PIXELS)];
                    *slot = (*slot).min(key);
                }
            }
            Some(below) => {
                for (k, (&slot, &range2)) in points {
                    let key = (u64::from(range2.to_bits()) << 32) | u64::from(base + (start + k) as u32);
                    let slot = (slot as usize).min(PIXELS);
                    let key = if range2 < below[slot] { EMPTY } else { key };
                    keys[slot] = keys[slot].min(key);
                }
            }
        }
    }
}

/// Per pixel (and the dummy slot), the squared range below which an older point is carved, from
/// the newest frame's keys (0: nothing is carved there; see [`Carving`]).
fn carving_thresholds(newest: &[u64], carving: Carving) -> Vec<f32> {
    let mut below = vec![0.0f32; PIXELS + 1];
    // The top and bottom rows have no full neighbourhood: nothing is carved there.
    for row in 1..ROWS - 1 {
        for col in 0..COLS {
            let mut nearest2 = f32::INFINITY;
            let covered = (row - 1..=row + 1).all(|r| {
                [COLS - 1, 0, 1].iter().all(|dc| {
                    let key = newest[r * COLS + (col + dc) % COLS];
                    nearest2 = nearest2.min(f32::from_bits((key >> 32) as u32));
                    key != EMPTY
                })
            });
            let threshold = (nearest2.sqrt() - carving.margin_m) / (1.0 + carving.margin_fraction);
            if covered && threshold > 0.0 {
                below[row * COLS + col] = threshold * threshold;
            }
        }
    }
    below
}

fn merge_min(mut a: Vec<u64>, b: Vec<u64>) -> Vec<u64> {
    for (x, y) in a.iter_mut().zip(&b) {
        *x = (*x).min(*y);
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn fast_atan2_matches_libm() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut worst = 0.0f64;
        for _ in 0..200_000 {
            let (a, b): (f32, f32) = (rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0));
            let exact = f64::from(a).atan2(f64::from(b)).to_degrees();
            let err = (f64::from(atan2_deg(a, b)) - exact).abs();
            worst = worst.max(err);
            assert!(err < 6e-5, "atan2({a}, {b}): error {err} degrees");
        }
        println!("worst fast atan2 error: {worst:e} degrees");
        for (a, b) in [(0.0, 1.0), (1.0, 0.0), (-1.0, 0.0), (0.0, -1.0), (0.0, 0.0), (-1.0, -1e-30)] {
            let exact = f64::from(a).atan2(f64::from(b)).to_degrees();
            let fast = f64::from(atan2_deg(a, b));
            assert!(
                (fast - exact).abs() < 6e-5 || (fast.abs() - 180.0).abs() < 6e-5,
                "atan2({a}, {b}) = {fast}"
            );
        }
    }

    #[test]
    fn reference_bins_follow_the_convention() {
        let p = |x, y, z| Point3::new(x, y, z);
        assert_eq!(column_of(&p(1.0, 0.0, 0.0)), 180, "forward");
        assert_eq!(column_of(&p(0.0, 1.0, 0.0)), 90, "left");
        assert_eq!(column_of(&p(0.0, -1.0, 0.0)), 270, "right");
        assert_eq!(column_of(&p(-1.0, 0.001, 0.0)), 0, "behind, a little left");
        assert_eq!(column_of(&p(-1.0, -0.001, 0.0)), 359, "behind, a little right: the seam wraps");
        assert_eq!(row_of(&p(1.0, 0.0, 0.001)), 89, "just above the horizon");
        assert_eq!(row_of(&p(1.0, 0.0, -0.001)), 90, "just below the horizon");
        assert_eq!(row_of(&p(0.0, 0.0, 1.0)), 0, "straight up");
        assert_eq!(row_of(&p(0.0, 0.0, -1.0)), 179, "straight down, clamped");
        for (row, col) in [(0, 0), (45, 180), (89, 359), (90, 90), (179, 271)] {
            let d = pixel_direction(row, col);
            let p = Point3::from(d * 3.0);
            assert_eq!((row_of(&p), column_of(&p)), (row, col));
        }
    }
}
