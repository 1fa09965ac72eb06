//! Online estimate of the system latency: from the observation a plan was computed from to the
//! moment the plan is available.

use crate::LatencyParams;

/// An exponential moving average of measured latencies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatencyEstimator {
    params: LatencyParams,
    estimate_s: f64,
    samples: u64,
}

impl LatencyEstimator {
    /// An estimator starting at `params.initial_s`.
    pub fn new(params: LatencyParams) -> Self {
        Self { params, estimate_s: params.initial_s, samples: 0 }
    }

    /// Adds one measurement (clamped to `[0, max_s]`; non-finite ones are ignored) and returns the
    /// new estimate. The first measurement replaces the initial guess.
    pub fn observe(&mut self, latency_s: f64) -> f64 {
        if latency_s.is_finite() {
            let l = latency_s.clamp(0.0, self.params.max_s);
            self.estimate_s = if self.samples == 0 {
                l
            } else {
                self.params.smoothing * l + (1.0 - self.params.smoothing) * self.estimate_s
            };
            self.samples += 1;
        }
        self.estimate_s
    }

    /// The current estimate, s.
    pub fn estimate_s(&self) -> f64 {
        self.estimate_s
    }

    /// Number of measurements so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converges_to_the_measured_latency() {
        let mut est = LatencyEstimator::new(LatencyParams::default());
        assert_eq!(est.estimate_s(), 0.5);
        assert_eq!(est.observe(0.8), 0.8, "the first measurement replaces the guess");
        for _ in 0..30 {
            est.observe(0.3);
        }
        assert!((est.estimate_s() - 0.3).abs() < 1e-3);
        est.observe(f64::NAN);
        assert!((est.estimate_s() - 0.3).abs() < 1e-3);
        let before = est.estimate_s();
        assert_eq!(est.observe(100.0), 0.3 * 3.0 + 0.7 * before, "clamped to max_s");
    }
}
