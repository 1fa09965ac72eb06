//! `[faults.latency_spike]`: the first prediction started at or after each onset arrives
//! `seconds` later than its latency model says (in sim time, so also in lockstep mode).
//!
//! ```toml
//! [faults.latency_spike]
//! at_s = [2.0]
//! seconds = 2.0
//! ```

use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::inject::Thresholds;
use crate::faults::measure::TickRecord;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

scheduled!(
    /// The settings.
    LatencySpike {
        /// Extra latency, s (`2`).
        seconds: f64 = 2.0,
    }
);

impl KindSettings for LatencySpike {
    const NAME: &'static str = "latency_spike";
}

impl Settings for LatencySpike {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), false, None)?;
        check.value("seconds", self.seconds, self.seconds > 0.0 && self.seconds <= 60.0, "seconds in (0, 60]")
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        let spike = Spike { seconds: self.seconds };
        self.timing().plan(false, duration_s, rng, |_| Box::new(spike))
    }
}

/// Extra latency for one prediction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spike {
    /// Seconds.
    pub seconds: f64,
}

impl Event for Spike {
    fn describe(&self, _span: &Span) -> String {
        format!("+{:.2} s latency", self.seconds)
    }

    fn triggered_by_world(&self) -> bool {
        true
    }

    fn arrival(&mut self, span: &mut Span, started_at: f64, arrival: f64) -> Option<f64> {
        if span.injected || !span.begun_by(started_at) {
            return None;
        }
        span.injected = true;
        span.start_s = started_at;
        span.end_s = arrival + self.seconds;
        Some(span.end_s)
    }

    fn bad_since(&self, rec: &TickRecord, _me: usize) -> Option<f64> {
        rec.plan_stale
    }

    fn window(&self, start_s: f64, end_s: f64, _th: &Thresholds) -> (f64, f64) {
        (start_s, end_s)
    }
}
