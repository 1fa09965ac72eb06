//! `[faults.non_finite_prediction]`: predictions started during the event carry a non-finite
//! value (`nan`, `inf`, `-inf`) in a seeded `fraction` of their candidates. Bad from the batch's
//! arrival until a good batch arrives.
//!
//! ```toml
//! [faults.non_finite_prediction]
//! at_s = [6.0]
//! duration_s = 0.8
//! value = "inf"
//! ```

use egonav_core::Trajectory;
use egonav_stack::PredictorError;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::Result;
use crate::faults::inject::{Counters, Streams, Thresholds};
use crate::faults::measure::TickRecord;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

scheduled!(
    /// The settings.
    NonFinitePrediction {
        /// The value written (`nan`).
        value: NonFinite = NonFinite::Nan,
        /// Share of the candidates corrupted, (0, 1], at least one (`1`).
        fraction: f64 = 1.0,
    }
);

/// A non-finite value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NonFinite {
    /// NaN.
    Nan,
    /// +∞.
    Inf,
    /// −∞.
    #[serde(rename = "-inf")]
    NegInf,
}

impl NonFinite {
    /// The value.
    pub fn value(self) -> f32 {
        match self {
            Self::Nan => f32::NAN,
            Self::Inf => f32::INFINITY,
            Self::NegInf => f32::NEG_INFINITY,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::Nan => "nan",
            Self::Inf => "inf",
            Self::NegInf => "-inf",
        }
    }
}

impl KindSettings for NonFinitePrediction {
    const NAME: &'static str = "non_finite_prediction";
}

impl Settings for NonFinitePrediction {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, None)?;
        check.value("fraction", self.fraction, self.fraction > 0.0 && self.fraction <= 1.0, "a share in (0, 1]")
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        let corrupt = Corrupt { value: self.value, fraction: self.fraction };
        self.timing().plan(true, duration_s, rng, |_| Box::new(corrupt))
    }
}

/// Non-finite candidates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corrupt {
    /// The value.
    pub value: NonFinite,
    /// Share of candidates.
    pub fraction: f64,
}

impl Event for Corrupt {
    fn describe(&self, span: &Span) -> String {
        format!(
            "{} in {:.0}% of candidates for {:.2} s",
            self.value.name(),
            self.fraction * 100.0,
            span.length_s()
        )
    }

    fn predict(
        &mut self,
        span: &mut Span,
        observed_at: f64,
        out: &mut std::result::Result<Vec<Trajectory>, PredictorError>,
        streams: &mut Streams,
    ) -> bool {
        if !span.active_at(observed_at) {
            return false;
        }
        let Ok(candidates) = out else {
            span.count(false);
            return false;
        };
        corrupt(candidates, self.value.value(), self.fraction, streams.get("faults/non_finite_prediction/candidates"));
        span.count(true);
        true
    }

    fn bad_since(&self, rec: &TickRecord, me: usize) -> Option<f64> {
        rec.plan_invalid_by(me)
    }

    fn window(&self, start_s: f64, _end_s: f64, _th: &Thresholds) -> (f64, f64) {
        // Answerable wherever its id shows, until a good batch replaces the bad one.
        (start_s, f64::INFINITY)
    }

    fn detail(&self, c: Counters) -> Option<String> {
        Some(format!("{} predictions corrupted", c.hit))
    }
}

/// Writes `value` into one seeded element of each of a seeded `fraction` of the candidates (at
/// least one).
pub fn corrupt(candidates: &mut [Trajectory], value: f32, fraction: f64, rng: &mut ChaCha8Rng) {
    let n = candidates.len();
    if n == 0 {
        return;
    }
    let k = ((fraction * n as f64).ceil() as usize).clamp(1, n);
    let mut order: Vec<usize> = (0..n).collect();
    for i in 0..k {
        let j = rng.random_range(i..n);
        order.swap(i, j);
    }
    for &i in &order[..k] {
        let mut data = candidates[i].as_tensor().to_vec();
        if data.is_empty() {
            continue;
        }
        let at = rng.random_range(0..data.len());
        data[at] = value;
        if let Ok(t) = Trajectory::from_tensor(data) {
            candidates[i] = t;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use egonav_core::math::Isometry3;
    use rand::SeedableRng as _;

    use super::*;

    #[test]
    fn corruption_hits_the_share_of_candidates_asked_for() {
        let poses = [Isometry3::identity(); 100];
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for (fraction, expect) in [(1.0, 64), (0.25, 16), (0.001, 1)] {
            let mut c = vec![Trajectory::from_poses(&poses); 64];
            corrupt(&mut c, f32::NAN, fraction, &mut rng);
            let bad = c.iter().filter(|t| t.as_tensor().iter().any(|v| v.is_nan())).count();
            assert_eq!(bad, expect, "{fraction}");
        }
    }
}
