//! What the stack asks of a trajectory predictor, and the constant-velocity baseline.

use egonav_core::math::{Isometry3, Translation3, UnitQuaternion, Vector3, wrap_angle, yaw_of};
use egonav_core::{RgbdFrame, Trajectory};
use egonav_vm::VisualMemory;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

/// Everything a predictor is conditioned on at one cycle.
#[derive(Clone, Copy, Debug)]
pub struct PredictionInput<'a> {
    /// Time of the observation, s.
    pub observed_at: f64,
    /// Its egocentric frame.
    pub world_from_ego: Isometry3,
    /// The past 5 s (100 × 9, 20 Hz) ending at the present, egocentric.
    pub past: &'a Trajectory,
    /// The visual memory at the present.
    pub vm: &'a VisualMemory,
    /// The latest camera frame (for the video branch), if any.
    pub latest_frame: Option<&'a RgbdFrame>,
}

/// A predictor failure: the stack stops safely and retries next cycle. The message says what
/// happened; the variant says which kind of failure it was.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictorError {
    /// The input cannot be predicted from (a past too short or of the wrong length).
    #[error("predictor: {0}")]
    InvalidInput(String),
    /// The predictor ran but its output is unusable (non-finite values, a malformed trajectory).
    #[error("predictor: {0}")]
    BadOutput(String),
    /// The prediction worker is gone (it panicked, or its thread ended): every later prediction
    /// of that stack fails.
    #[error("predictor: {0}")]
    WorkerLost(String),
    /// The predictor itself failed (sampling, encoding, an injected fault).
    #[error("predictor: {0}")]
    Failed(String),
}

impl PredictorError {
    /// What happened, without the `predictor: ` prefix of the message.
    pub fn message(&self) -> &str {
        match self {
            Self::InvalidInput(m) | Self::BadOutput(m) | Self::WorkerLost(m) | Self::Failed(m) => m,
        }
    }
}

/// Which predictor drives the stack, as configuration files name it (`predictor = "model"` or
/// `"constant-velocity"`: a scenario's `[stack]`, `egonav drive`'s file).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PredictorKind {
    /// The learned model (the shipped default model unless the configuration names one).
    #[default]
    Model,
    /// The constant-velocity baseline ([`ConstantVelocity`]; named as a baseline in every report).
    ConstantVelocity,
}

impl PredictorKind {
    /// The name used in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Model => "model",
            Self::ConstantVelocity => "constant-velocity",
        }
    }
}

/// Draws candidate futures (100 × 9 each, egocentric, steps t+1 … t+100).
pub trait Predictor {
    /// The candidates for one observation.
    fn predict(&mut self, input: &PredictionInput<'_>) -> Result<Vec<Trajectory>, PredictorError>;
    /// A short name for reports.
    fn name(&self) -> &str;

    /// Seconds spent so far in each of the predictor's own stages, summed over its predictions
    /// (a learned model: its encoders and its sampler), for `egonav bench loop`; none by default.
    fn stage_seconds(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
}

/// The constant-velocity baseline (a named baseline, not the paper's model): the speed measured
/// over the last 0.5 s of the past (at least `min_speed`, so a standing robot starts walking),
/// along arcs whose yaw rates spread uniformly by ±`yaw_rate_spread` around the measured one,
/// drawn from a seeded RNG per cycle. It sees no scene: the controller's collision filter is what
/// keeps it off walls.
#[derive(Clone, Debug)]
pub struct ConstantVelocity {
    /// Candidates per cycle (`64`).
    pub samples: usize,
    /// Speed floor, m/s (`0.8`).
    pub min_speed: f32,
    /// Half-width of the yaw-rate spread, rad/s (`0.6`).
    pub yaw_rate_spread: f32,
    /// Seed (derive it from scenario, episode and seed).
    pub seed: u64,
    cycle: u64,
}

impl ConstantVelocity {
    /// The baseline with its defaults and `seed`.
    pub fn new(seed: u64) -> Self {
        Self { samples: 64, min_speed: 0.8, yaw_rate_spread: 0.6, seed, cycle: 0 }
    }
}

impl Predictor for ConstantVelocity {
    fn predict(&mut self, input: &PredictionInput<'_>) -> Result<Vec<Trajectory>, PredictorError> {
        let steps = input.past.steps();
        let (now, before) =
            match (input.past.pose(steps.saturating_sub(1)), input.past.pose(steps.saturating_sub(11))) {
                (Some(a), Some(b)) if steps >= 11 => (a, b),
                _ => {
                    return Err(PredictorError::InvalidInput(
                        "the past trajectory needs at least 11 valid steps".into(),
                    ));
                }
            };
        let dt: f32 = 0.5;
        let velocity = (now.translation.vector - before.translation.vector) / dt;
        let speed = velocity.xy().norm().max(self.min_speed);
        let turned = yaw_of(&now.rotation) - yaw_of(&before.rotation);
        let yaw_rate = wrap_angle(turned) / dt;
        let heading =
            if velocity.xy().norm() > 0.1 { velocity.y.atan2(velocity.x) } else { yaw_of(&now.rotation) };
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ self.cycle.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        self.cycle += 1;
        let candidates = (0..self.samples)
            .map(|_| {
                let w = yaw_rate + self.yaw_rate_spread * rng.random_range(-1.0f32..=1.0);
                let (mut x, mut y, mut yaw) = (now.translation.x, now.translation.y, heading);
                let poses: Vec<Isometry3> = (0..egonav_core::TRAJECTORY_STEPS)
                    .map(|_| {
                        yaw += w * 0.05;
                        x += speed * 0.05 * yaw.cos();
                        y += speed * 0.05 * yaw.sin();
                        Isometry3::from_parts(
                            Translation3::new(x, y, now.translation.z),
                            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                        )
                    })
                    .collect();
                Trajectory::from_poses(&poses)
            })
            .collect();
        Ok(candidates)
    }

    fn name(&self) -> &str {
        "constant-velocity"
    }
}
