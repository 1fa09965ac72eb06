//! When a prediction started at some time becomes available to the controller.

use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

/// Decides a plan's arrival time from its start time and the measured compute time.
pub trait PlanTiming {
    /// Arrival time of a prediction started at `started_at` whose computation took
    /// `measured_compute_s` of real time.
    fn arrival(&mut self, started_at: f64, measured_compute_s: f64) -> f64;
}

/// The latency models of the bench's lockstep mode, and the budgeted mode.
#[derive(Clone, Debug)]
pub enum LatencyModel {
    /// Every plan arrives this many seconds after it started.
    Fixed {
        /// Seconds.
        seconds: f64,
    },
    /// Drawn from a normal distribution, clamped to `[min, max]`, from a seeded RNG.
    Normal {
        /// Mean, s.
        mean: f64,
        /// Standard deviation, s.
        std: f64,
        /// Lower clamp, s.
        min: f64,
        /// Upper clamp, s.
        max: f64,
        /// The RNG (seed it from the scenario, episode and seed).
        rng: Box<ChaCha8Rng>,
    },
    /// Replays measured timings in order, cycling.
    Replay {
        /// Seconds.
        timings: Vec<f64>,
        /// Next index.
        next: usize,
    },
    /// Budgeted: the measured compute time itself advances time.
    Measured,
}

impl LatencyModel {
    /// A seeded normal model.
    pub fn normal(mean: f64, std: f64, seed: u64) -> Self {
        Self::Normal {
            mean,
            std,
            min: 0.0,
            max: mean + 6.0 * std,
            rng: Box::new(ChaCha8Rng::seed_from_u64(seed)),
        }
    }
}

impl PlanTiming for LatencyModel {
    fn arrival(&mut self, started_at: f64, measured_compute_s: f64) -> f64 {
        let latency = match self {
            Self::Fixed { seconds } => *seconds,
            Self::Normal { mean, std, min, max, rng } => {
                // Box-Muller from two uniform draws: deterministic for a seed on every platform.
                let u1: f64 = rand::Rng::random_range(rng.as_mut(), f64::EPSILON..1.0);
                let u2: f64 = rand::Rng::random_range(rng.as_mut(), 0.0..1.0);
                let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                (*mean + *std * z).clamp(*min, *max)
            }
            Self::Replay { timings, next } => {
                let l = timings.get(*next % timings.len().max(1)).copied().unwrap_or(0.0);
                *next += 1;
                l
            }
            Self::Measured => measured_compute_s,
        };
        started_at + latency.max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn models() {
        assert_eq!(LatencyModel::Fixed { seconds: 0.4 }.arrival(1.0, 9.0), 1.4);
        assert_eq!(LatencyModel::Measured.arrival(1.0, 0.25), 1.25);
        let mut replay = LatencyModel::Replay { timings: vec![0.1, 0.3], next: 0 };
        let got: Vec<f64> = (0..3).map(|_| replay.arrival(0.0, 0.0)).collect();
        assert_eq!(got, [0.1, 0.3, 0.1]);
        let draw = |seed| {
            let mut m = LatencyModel::normal(0.5, 0.1, seed);
            (0..200).map(|_| m.arrival(0.0, 0.0)).collect::<Vec<f64>>()
        };
        assert_eq!(draw(3), draw(3), "seeded");
        assert_ne!(draw(3), draw(4));
        let d = draw(3);
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        assert!((mean - 0.5).abs() < 0.03 && d.iter().all(|l| *l >= 0.0), "{mean}");
    }
}
