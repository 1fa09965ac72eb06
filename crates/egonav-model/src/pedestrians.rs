//! Trajectory-only mode on the standard pedestrian benchmark format (ETH/UCY as used by Social GAN
//! and its successors): text lines `frame ped x y`, whitespace separated, frame ids in steps of
//! 10 at 2.5 Hz; 8 observed and 12 predicted positions; scored by minADE / minFDE over 20 samples.
//!
//! Each 20-frame window of one pedestrian becomes a sample in its own frame (origin at the last
//! observed position, x along the last observed step), so the model needs no scene coordinates.

use std::collections::BTreeMap;

use candle_core::{Device, Result, Tensor};
use serde::Serialize;

use crate::model::{Conditions, ModelConfig, TrajectoryModel};
use crate::sampler::{HybridConfig, SamplerState};
use crate::train::{DiffusionCache, DiffusionTrainer, TrainConfig};

/// Observed positions per window.
pub const OBSERVED: usize = 8;
/// Predicted positions per window.
pub const PREDICTED: usize = 12;
/// Frame id step between consecutive positions.
pub const FRAME_STEP: i64 = 10;

/// One window in the pedestrian's local frame: positions `(x, y)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// 8 observed positions, the last at the origin.
    pub observed: Vec<[f32; 2]>,
    /// 12 future positions.
    pub future: Vec<[f32; 2]>,
}

/// The largest frame or pedestrian id [`parse`] accepts: 2^53, below which every whole number is
/// exact as a float.
const ID_LIMIT: f64 = 9_007_199_254_740_992.0;

/// Per-pedestrian tracks: pedestrian id → `(frame, x, y)`, frame-sorted.
pub type Tracks = BTreeMap<i64, Vec<(i64, f32, f32)>>;

/// Parses one file's text into per-pedestrian tracks `ped → [(frame, x, y)]` (frame-sorted).
/// Blank lines and `#` comments are skipped; a malformed line is an error naming its number.
pub fn parse(text: &str) -> std::result::Result<Tracks, String> {
    let mut tracks = Tracks::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 4 {
            return Err(format!("line {}: expected `frame ped x y`, got {line:?}", i + 1));
        }
        let num = |name: &str, s: &str| {
            let v = s.parse::<f64>().map_err(|e| format!("line {}: {name} {s:?}: {e}", i + 1))?;
            if v.is_finite() { Ok(v) } else { Err(format!("line {}: {name} {s:?} is not finite", i + 1)) }
        };
        // Ids are whole numbers stored as floats: beyond ±2^53 they are not exact, and frame steps
        // between ids near the i64 limits would overflow.
        let id = |name: &str, s: &str| {
            let v = num(name, s)?.round();
            if v.abs() <= ID_LIMIT {
                Ok(v as i64)
            } else {
                Err(format!("line {}: {name} {s:?} is outside ±2^53", i + 1))
            }
        };
        let frame = id("frame", f[0])?;
        let ped = id("ped", f[1])?;
        tracks.entry(ped).or_default().push((frame, num("x", f[2])? as f32, num("y", f[3])? as f32));
    }
    for t in tracks.values_mut() {
        t.sort_by_key(|p| p.0);
    }
    Ok(tracks)
}

/// All windows of 20 consecutive frames (step [`FRAME_STEP`]) of every track, sliding by
/// `stride` positions, in local frames.
pub fn windows(tracks: &Tracks, stride: usize) -> Vec<Window> {
    let n = OBSERVED + PREDICTED;
    let mut out = Vec::new();
    for track in tracks.values() {
        let mut start = 0;
        while start + n <= track.len() {
            let w = &track[start..start + n];
            if w.windows(2).all(|p| p[1].0.checked_sub(p[0].0) == Some(FRAME_STEP)) {
                out.push(localise(w));
            }
            start += stride.max(1);
        }
    }
    out
}

fn localise(w: &[(i64, f32, f32)]) -> Window {
    let (ox, oy) = (w[OBSERVED - 1].1, w[OBSERVED - 1].2);
    let (px, py) = (w[OBSERVED - 2].1, w[OBSERVED - 2].2);
    let (dx, dy) = (ox - px, oy - py);
    let heading = if dx.abs() + dy.abs() > 1e-6 { dy.atan2(dx) } else { 0.0 };
    let (s, c) = heading.sin_cos();
    let local = |p: &(i64, f32, f32)| {
        let (x, y) = (p.1 - ox, p.2 - oy);
        [c * x + s * y, -s * x + c * y]
    };
    Window {
        observed: w[..OBSERVED].iter().map(local).collect(),
        future: w[OBSERVED..].iter().map(local).collect(),
    }
}

/// The trajectory-only model for this benchmark: 8-step past, 12-step future, (x, y) channels.
pub fn model_config() -> ModelConfig {
    let mut cfg = ModelConfig::bench().trajectory_only();
    cfg.name = "pedestrians".into();
    cfg.unet.horizon = PREDICTED;
    cfg.unet.traj_dim = 2;
    cfg.unet.down_dims = vec![32, 64];
    cfg.condition.past_steps = OBSERVED;
    cfg.condition.traj_dim = 2;
    cfg.condition.past_hidden = 64;
    cfg.condition.past_dim = 32;
    cfg.position_scale = 2.0;
    cfg
}

fn flat(points: &[[f32; 2]]) -> Vec<f32> {
    points.iter().flat_map(|p| p.iter().copied()).collect()
}

/// The diffusion cache of a set of windows.
pub fn cache_of(windows: &[Window], device: &Device) -> Result<DiffusionCache> {
    let n = windows.len();
    if n == 0 {
        candle_core::bail!("no complete 20-frame windows in the training data");
    }
    let past: Vec<f32> = windows.iter().flat_map(|w| flat(&w.observed)).collect();
    let future: Vec<f32> = windows.iter().flat_map(|w| flat(&w.future)).collect();
    Ok(DiffusionCache {
        past: Tensor::from_vec(past, (n, OBSERVED, 2), device)?,
        future: Tensor::from_vec(future, (n, PREDICTED, 2), device)?,
        vm_latent: None,
        video_tokens: None,
    })
}

/// minADE / minFDE over `samples` draws, averaged over windows, plus the constant-velocity
/// baseline on the same windows.
#[derive(Debug, Clone, Serialize)]
pub struct PedestrianScores {
    /// Training windows.
    pub train_windows: usize,
    /// Test windows.
    pub test_windows: usize,
    /// Samples per window.
    pub samples: usize,
    /// Mean over windows of the best sample's average displacement error (m).
    pub min_ade: f64,
    /// Mean over windows of the best sample's final displacement error (m).
    pub min_fde: f64,
    /// Constant-velocity ADE (m).
    pub cv_ade: f64,
    /// Constant-velocity FDE (m).
    pub cv_fde: f64,
    /// Final training loss.
    pub final_loss: f32,
}

fn displacement(a: &[[f32; 2]], b: &[[f32; 2]]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(p, q)| f64::from((p[0] - q[0]).hypot(p[1] - q[1]))).collect();
    (d.iter().sum::<f64>() / d.len().max(1) as f64, d.last().copied().unwrap_or(0.0))
}

/// Trains a trajectory-only model on `train` windows and scores it on `test` windows.
pub fn train_and_evaluate(
    train: &[Window],
    test: &[Window],
    cfg: &TrainConfig,
    samples: usize,
) -> Result<PedestrianScores> {
    let dev = Device::Cpu;
    let cache = cache_of(train, &dev)?;
    let model_cfg = model_config();
    let mut trainer = DiffusionTrainer::new(&model_cfg, cfg)?;
    let mut final_loss = f32::NAN;
    while trainer.state.step < cfg.steps {
        final_loss = trainer.step(&cache)?.loss;
    }
    let model: TrajectoryModel = trainer.inference_model()?;
    let sampler = model.sampler(HybridConfig::default())?;
    let (mut ade, mut fde, mut cv_ade, mut cv_fde) = (0.0, 0.0, 0.0, 0.0);
    for (i, w) in test.iter().enumerate() {
        let cond = Conditions {
            past: Tensor::from_vec(flat(&w.observed), (1, OBSERVED, 2), &dev)?,
            vm_latent: None,
            video_tokens: None,
        };
        let out: Vec<f32> = model
            .sample(&cond, samples, None, &sampler, &mut SamplerState::new(cfg.seed ^ i as u64))?
            .flatten_all()?
            .to_vec1()?;
        let mut best = (f64::INFINITY, f64::INFINITY);
        for s in out.chunks_exact(PREDICTED * 2) {
            let pts: Vec<[f32; 2]> = s.chunks_exact(2).map(|p| [p[0], p[1]]).collect();
            let (a, f) = displacement(&pts, &w.future);
            best = (best.0.min(a), best.1.min(f));
        }
        ade += best.0;
        fde += best.1;
        let last = w.observed[OBSERVED - 1];
        let prev = w.observed[OBSERVED - 2];
        let cv: Vec<[f32; 2]> = (1..=PREDICTED)
            .map(|k| [last[0] + k as f32 * (last[0] - prev[0]), last[1] + k as f32 * (last[1] - prev[1])])
            .collect();
        let (a, f) = displacement(&cv, &w.future);
        cv_ade += a;
        cv_fde += f;
    }
    let n = test.len().max(1) as f64;
    Ok(PedestrianScores {
        train_windows: train.len(),
        test_windows: test.len(),
        samples,
        min_ade: ade / n,
        min_fde: fde / n,
        cv_ade: cv_ade / n,
        cv_fde: cv_fde / n,
        final_loss,
    })
}

/// Generated benchmark text: `peds` pedestrians walking 20+ frames at 1–1.6 m/s that, after the
/// observed part, either keep going or turn ±60° (the multi-modality a constant-velocity model
/// misses). Seeded.
pub fn synthetic_file(peds: usize, seed: u64) -> String {
    use rand::{Rng as _, SeedableRng as _};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut lines = Vec::new();
    for p in 0..peds {
        let start_frame = 10 * rng.random_range(0..20) as i64;
        let (mut x, mut y) = (rng.random_range(-5.0..5.0f32), rng.random_range(-5.0..5.0f32));
        let mut heading: f32 = rng.random_range(-3.1..3.1);
        let speed: f32 = rng.random_range(1.0..1.6) * 0.4; // metres per 0.4 s frame step
        let turn = match rng.random_range(0..3) {
            0 => 0.0,
            1 => 1.05,
            _ => -1.05,
        };
        let len = OBSERVED + PREDICTED + rng.random_range(0..4);
        for k in 0..len {
            lines.push(format!("{} {} {:.3} {:.3}", start_frame + FRAME_STEP * k as i64, p, x, y));
            if k + 1 >= OBSERVED && k + 1 < OBSERVED + 3 {
                heading += turn / 3.0;
            }
            x += speed * heading.cos();
            y += speed * heading.sin();
        }
    }
    lines.join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_windows_the_benchmark_format() {
        let text = "# comment\n0 1 0.0 0.0\n10\t1 1.0 0.0\n\n".to_string()
            + &(2..20).map(|k| format!("{} 1 {}.0 0.0", k * 10, k)).collect::<Vec<_>>().join("\n");
        let tracks = parse(&text).unwrap();
        let w = windows(&tracks, 1);
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].observed[OBSERVED - 1], [0.0, 0.0]);
        assert_eq!(w[0].future[PREDICTED - 1], [12.0, 0.0]);
        assert!(parse("0 1 x 2").unwrap_err().contains("line 1"));
        // A gap in frame ids breaks the window.
        let gappy = text.replace("50 1 5.0", "55 1 5.0");
        assert!(windows(&parse(&gappy).unwrap(), 1).is_empty());
    }

    /// Found while fuzzing (`fuzz/`, target `trial_log`; a hand-made input, not one the fuzzer
    /// reached): frame ids of ±1e300 saturated to the i64 limits and the frame step between
    /// them overflowed in `windows` (a panic in debug builds). Such ids, and NaN or infinite
    /// values (NaN became frame 0), are refused naming the line and the value.
    #[test]
    fn huge_or_non_finite_values_are_refused_naming_the_line() {
        let mut text = "-1e300 1 0 0\n1e300 1 0 0\n".to_string();
        for k in 0..18 {
            text += &format!("{} 1 {k} 0\n", k * 10);
        }
        let err = parse(&text).unwrap_err();
        assert!(err.contains("line 1") && err.contains("frame \"-1e300\"") && err.contains("2^53"), "{err}");
        let err = parse("0 1 0 0\nNaN 1 0 0\n").unwrap_err();
        assert!(
            err.contains("line 2") && err.contains("frame \"NaN\"") && err.contains("not finite"),
            "{err}"
        );
        let err = parse("0 1 inf 0\n").unwrap_err();
        assert!(err.contains("line 1") && err.contains("x \"inf\""), "{err}");
        assert!(parse("0 9007199254740992 0 0\n").is_ok());
        // Tracks built by hand still window without overflow.
        let mut tracks = Tracks::new();
        tracks.insert(
            1,
            (0..20).map(|k| (if k == 0 { i64::MIN } else { i64::MAX - 19 + k }, 0.0, 0.0)).collect(),
        );
        assert!(windows(&tracks, 1).is_empty());
    }

    #[test]
    fn trajectory_only_model_learns_turning_pedestrians() {
        let train = windows(&parse(&synthetic_file(120, 1)).unwrap(), 1);
        let test: Vec<Window> = windows(&parse(&synthetic_file(20, 2)).unwrap(), 4);
        let cfg = TrainConfig {
            steps: 300,
            batch_size: 64,
            lr: 2e-3,
            warmup_steps: 20,
            weight_decay: 0.0,
            ema_decay: 0.99,
            seed: 5,
            checkpoint_every: 0,
        };
        let s = train_and_evaluate(&train, &test, &cfg, 20).unwrap();
        assert!(s.min_ade.is_finite() && s.min_fde.is_finite());
        assert!(s.min_fde < 0.7 * s.cv_fde, "minFDE {} vs constant velocity {}", s.min_fde, s.cv_fde);
        assert!(s.min_ade < s.cv_ade, "minADE {} vs constant velocity {}", s.min_ade, s.cv_ade);
    }
}
