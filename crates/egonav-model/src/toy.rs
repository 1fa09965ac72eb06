//! Toy data with known answers: a T-junction where the walker turns left or right, with the
//! choice set by a condition carried in the VM-latent slot. Used to show that the diffusion model
//! learns a multi-modal conditional distribution, and for quick end-to-end runs.
//!
//! Layout: the walker comes along +x at ≈1.2 m/s and reaches the junction centre 1 m ahead of
//! its position at t, then follows a quarter circle of radius 1 m to heading ±90° and walks on.
//! Conditions: only the left branch open, only the right open, or both (left with probability
//! `p_left_both`). The latent grid marks each branch open (+1) or closed (−1) in channel 0 at the
//! latent column of its direction (left = VM column 90 → latent column 5, right = 270 → 15).

use candle_core::{Device, Result, Tensor};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

use egonav_core::{STEP_WIDTH, TRAJECTORY_STEPS, VIDEO_FRAME_HEIGHT, VIDEO_FRAME_WIDTH};

use crate::train::DiffusionCache;

/// Which branches of the junction are open.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Junction {
    /// Only left.
    LeftOnly,
    /// Only right.
    RightOnly,
    /// Both.
    Both,
}

impl Junction {
    /// All kinds.
    pub const ALL: [Self; 3] = [Self::LeftOnly, Self::RightOnly, Self::Both];

    /// Probability of turning left.
    pub fn p_left(self, p_left_both: f64) -> f64 {
        match self {
            Self::LeftOnly => 1.0,
            Self::RightOnly => 0.0,
            Self::Both => p_left_both,
        }
    }
}

/// One toy case.
#[derive(Debug, Clone)]
pub struct ToyCase {
    /// Junction kind.
    pub junction: Junction,
    /// Whether this future turns left.
    pub left: bool,
    /// Past, 100 × 9.
    pub past: Vec<f32>,
    /// Future, 100 × 9.
    pub future: Vec<f32>,
    /// Latent grid 8 × 20 × 8 (rows, columns, channels).
    pub latent: Vec<f32>,
}

fn push_step(out: &mut Vec<f32>, x: f32, y: f32, yaw: f32) {
    let (s, c) = yaw.sin_cos();
    out.extend_from_slice(&[x, y, 0.0, c, s, 0.0, -s, c, 0.0]);
}

/// Positions along the toy path at arc length `d` from the junction approach point (t = 0).
fn path_point(d: f32, left: bool) -> (f32, f32, f32) {
    let approach = 1.0;
    let r = 1.0;
    let sign = if left { 1.0 } else { -1.0 };
    if d <= approach {
        return (d, 0.0, 0.0);
    }
    let arc = std::f32::consts::FRAC_PI_2 * r;
    if d <= approach + arc {
        let a = (d - approach) / r;
        return (approach + r * a.sin(), sign * r * (1.0 - a.cos()), sign * a);
    }
    let rest = d - approach - arc;
    (approach + r, sign * (r + rest), sign * std::f32::consts::FRAC_PI_2)
}

/// Latent grid of a junction kind, with small seeded noise.
pub fn junction_latent(j: Junction, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let (rows, cols, ch) = (8, 20, 8);
    let mut g: Vec<f32> = (0..rows * cols * ch).map(|_| rng.random_range(-0.1..0.1)).collect();
    let (left_open, right_open) = match j {
        Junction::LeftOnly => (true, false),
        Junction::RightOnly => (false, true),
        Junction::Both => (true, true),
    };
    for r in 0..rows {
        for (col, open) in [(4, left_open), (5, left_open), (14, right_open), (15, right_open)] {
            g[(r * cols + col) * ch] = if open { 1.0 } else { -1.0 };
        }
    }
    g
}

/// `n` cases with kinds cycling through [`Junction::ALL`], seeded.
pub fn tjunction_cases(n: usize, p_left_both: f64, seed: u64) -> Vec<ToyCase> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dt = 0.05f32;
    (0..n)
        .map(|i| {
            let junction = Junction::ALL[i % 3];
            let left = rng.random::<f64>() < junction.p_left(p_left_both);
            let speed: f32 = rng.random_range(1.0..1.4);
            let mut past = Vec::with_capacity(TRAJECTORY_STEPS * STEP_WIDTH);
            for k in 0..TRAJECTORY_STEPS {
                let back = (TRAJECTORY_STEPS - 1 - k) as f32 * dt * speed;
                push_step(&mut past, -back, 0.0, 0.0);
            }
            let mut future = Vec::with_capacity(TRAJECTORY_STEPS * STEP_WIDTH);
            for k in 1..=TRAJECTORY_STEPS {
                let (x, y, yaw) = path_point(k as f32 * dt * speed, left);
                push_step(&mut future, x, y, yaw);
            }
            ToyCase { junction, left, past, future, latent: junction_latent(junction, &mut rng) }
        })
        .collect()
}

/// The diffusion cache of a set of cases (VM latent slot filled, no video tokens).
pub fn cache_of(cases: &[ToyCase], device: &Device) -> Result<DiffusionCache> {
    let n = cases.len();
    let past: Vec<f32> = cases.iter().flat_map(|c| c.past.iter().copied()).collect();
    let future: Vec<f32> = cases.iter().flat_map(|c| c.future.iter().copied()).collect();
    let latent: Vec<f32> = cases.iter().flat_map(|c| c.latent.iter().copied()).collect();
    Ok(DiffusionCache {
        past: Tensor::from_vec(past, (n, TRAJECTORY_STEPS, STEP_WIDTH), device)?,
        future: Tensor::from_vec(future, (n, TRAJECTORY_STEPS, STEP_WIDTH), device)?,
        vm_latent: Some(Tensor::from_vec(latent, (n, 8, 20, 8), device)?),
        video_tokens: None,
    })
}

/// Synthetic VMs `[N, 5, 180, 360]` of the cases' junctions: ground below the horizon (class 0,
/// depth from a 1.2 m eye height), walls (class 3) 1 m to each side and 2 m ahead, with the open
/// branches (left around column 90, right around 270) showing far space instead of wall.
pub fn junction_vms(cases: &[ToyCase], device: &Device) -> Result<Tensor> {
    let (h, w) = (180usize, 360usize);
    let plane = h * w;
    let mut data = vec![0f32; cases.len() * 5 * plane];
    for (i, c) in cases.iter().enumerate() {
        let (left_open, right_open) = match c.junction {
            Junction::LeftOnly => (true, false),
            Junction::RightOnly => (false, true),
            Junction::Both => (true, true),
        };
        let base = i * 5 * plane;
        for r in 0..h {
            let elev = (90.0 - r as f32 - 0.5).to_radians();
            for col in 0..w {
                let az = (col as f32 + 0.5 - 180.0).to_radians(); // 0 = forward, +90° = right
                let open = (left_open && (col as i32 - 90).abs() < 25)
                    || (right_open && (col as i32 - 270).abs() < 25);
                let (depth, class, rgb) = if elev < -0.05 {
                    ((1.2 / (-elev).sin()).min(10.0), 0.0, [0.45, 0.42, 0.38])
                } else if open {
                    (0.0, 7.0, [0.6, 0.7, 0.9])
                } else {
                    // Distance to the corridor walls (|y| = 1) or the end wall (x = 2).
                    let (s, cz) = az.sin_cos();
                    let side = if s.abs() > 1e-3 { 1.0 / s.abs() } else { f32::INFINITY };
                    let end = if cz > 1e-3 { 2.0 / cz } else { f32::INFINITY };
                    let d = side.min(end) / elev.cos().max(0.05);
                    (d.min(10.0), 3.0, [0.8, 0.8, 0.75])
                };
                let p = r * w + col;
                data[base + p] = rgb[0];
                data[base + plane + p] = rgb[1];
                data[base + 2 * plane + p] = rgb[2];
                data[base + 3 * plane + p] = depth;
                data[base + 4 * plane + p] = class;
            }
        }
    }
    Tensor::from_vec(data, (cases.len(), 5, h, w), device)
}

/// Synthetic forward camera images `[N, 3, 240, 432]` of the cases: floor below the middle row,
/// wall above, and a darker opening at the image edge on each open side.
pub fn junction_images(cases: &[ToyCase], device: &Device) -> Result<Tensor> {
    let (h, w) = (VIDEO_FRAME_HEIGHT, VIDEO_FRAME_WIDTH);
    let plane = h * w;
    let mut data = vec![0f32; cases.len() * 3 * plane];
    for (i, c) in cases.iter().enumerate() {
        let (left_open, right_open) = match c.junction {
            Junction::LeftOnly => (true, false),
            Junction::RightOnly => (false, true),
            Junction::Both => (true, true),
        };
        for r in 0..h {
            for col in 0..w {
                let floor = r >= h / 2;
                let opening = !floor && ((left_open && col < w / 6) || (right_open && col >= w - w / 6));
                let rgb = if floor {
                    [0.45, 0.42, 0.38]
                } else if opening {
                    [0.15, 0.15, 0.2]
                } else {
                    [0.8, 0.8, 0.75]
                };
                for (ch, v) in rgb.iter().enumerate() {
                    data[i * 3 * plane + ch * plane + r * w + col] = *v;
                }
            }
        }
    }
    Tensor::from_vec(data, (cases.len(), 3, h, w), device)
}

/// Average displacement error (over all steps) between two trajectories `[100 × 9]` (x, y only).
pub fn ade(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len() / STEP_WIDTH;
    (0..n)
        .map(|k| {
            let (dx, dy) =
                (a[k * STEP_WIDTH] - b[k * STEP_WIDTH], a[k * STEP_WIDTH + 1] - b[k * STEP_WIDTH + 1]);
            (dx * dx + dy * dy).sqrt()
        })
        .sum::<f32>()
        / n.max(1) as f32
}

/// Final displacement error (x, y).
pub fn fde(a: &[f32], b: &[f32]) -> f32 {
    let k = a.len() / STEP_WIDTH - 1;
    let (dx, dy) = (a[k * STEP_WIDTH] - b[k * STEP_WIDTH], a[k * STEP_WIDTH + 1] - b[k * STEP_WIDTH + 1]);
    (dx * dx + dy * dy).sqrt()
}

/// Constant-velocity extrapolation of a past `[steps × 9]` for `steps` future steps (the
/// trajectory-only baseline).
pub fn constant_velocity(past: &[f32], steps: usize) -> Vec<f32> {
    let n = past.len() / STEP_WIDTH;
    let last = &past[(n - 1) * STEP_WIDTH..n * STEP_WIDTH];
    let prev = &past[(n - 2) * STEP_WIDTH..(n - 1) * STEP_WIDTH];
    let (vx, vy, vz) = (last[0] - prev[0], last[1] - prev[1], last[2] - prev[2]);
    let mut out = Vec::with_capacity(steps * STEP_WIDTH);
    for k in 1..=steps {
        let f = k as f32;
        out.extend_from_slice(&[last[0] + f * vx, last[1] + f * vy, last[2] + f * vz]);
        out.extend_from_slice(&last[3..9]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toy_paths_turn_the_right_way() {
        let cases = tjunction_cases(30, 0.7, 1);
        for c in &cases {
            let end_y = c.future[(TRAJECTORY_STEPS - 1) * STEP_WIDTH + 1];
            assert_eq!(end_y > 1.0, c.left);
            assert_eq!(end_y < -1.0, !c.left);
            match c.junction {
                Junction::LeftOnly => assert!(c.left),
                Junction::RightOnly => assert!(!c.left),
                Junction::Both => {}
            }
            // The past ends at the origin and the constant-velocity guess goes straight on.
            assert!(c.past[(TRAJECTORY_STEPS - 1) * STEP_WIDTH].abs() < 1e-6);
            let cv = constant_velocity(&c.past, TRAJECTORY_STEPS);
            assert!(fde(&cv, &c.future) > 2.0);
        }
    }
}

/// How a model does on toy cases.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ToyReport {
    /// Per junction kind: (left samples, right samples, all samples).
    pub modes: Vec<(String, usize, usize, usize)>,
    /// Mean over cases of the best-of-20 ADE (m).
    pub min_ade_20: f32,
    /// Mean constant-velocity ADE (m).
    pub cv_ade: f32,
}

impl ToyReport {
    /// (left share, right share) of a kind.
    pub fn shares(&self, kind: Junction) -> (f64, f64) {
        let name = format!("{kind:?}");
        self.modes
            .iter()
            .find(|m| m.0 == name)
            .map_or((0.0, 0.0), |m| (m.1 as f64 / m.3.max(1) as f64, m.2 as f64 / m.3.max(1) as f64))
    }
}

/// Samples `n` futures per case (`n ≥ 20`) and scores mode shares and minADE-20.
pub fn evaluate(
    model: &crate::TrajectoryModel,
    cases: &[ToyCase],
    n: usize,
    guidance: Option<f64>,
    seed: u64,
) -> Result<ToyReport> {
    let dev = Device::Cpu;
    let sampler = model.sampler(crate::HybridConfig::default())?;
    let mut modes: Vec<(String, usize, usize, usize)> =
        Junction::ALL.iter().map(|j| (format!("{j:?}"), 0, 0, 0)).collect();
    let (mut ade_sum, mut cv_sum) = (0.0f32, 0.0f32);
    let per = TRAJECTORY_STEPS * STEP_WIDTH;
    for (i, case) in cases.iter().enumerate() {
        let cond = crate::Conditions {
            past: Tensor::from_vec(case.past.clone(), (1, TRAJECTORY_STEPS, STEP_WIDTH), &dev)?,
            vm_latent: Some(Tensor::from_vec(case.latent.clone(), (1, 8, 20, 8), &dev)?),
            video_tokens: None,
        };
        let mut state = crate::SamplerState::new(seed.wrapping_add(i as u64));
        let out: Vec<f32> =
            model.sample(&cond, n, guidance, &sampler, &mut state)?.flatten_all()?.to_vec1()?;
        let trajs: Vec<&[f32]> = out.chunks_exact(per).collect();
        let k = Junction::ALL.iter().position(|j| *j == case.junction).unwrap_or(0);
        modes[k].1 += trajs.iter().filter(|t| t[per - STEP_WIDTH + 1] > 0.5).count();
        modes[k].2 += trajs.iter().filter(|t| t[per - STEP_WIDTH + 1] < -0.5).count();
        modes[k].3 += n;
        ade_sum += trajs.iter().take(20).map(|t| ade(t, &case.future)).fold(f32::INFINITY, f32::min);
        cv_sum += ade(&constant_velocity(&case.past, TRAJECTORY_STEPS), &case.future);
    }
    let m = cases.len().max(1) as f32;
    Ok(ToyReport { modes, min_ade_20: ade_sum / m, cv_ade: cv_sum / m })
}
