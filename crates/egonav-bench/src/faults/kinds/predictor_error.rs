//! `[faults.predictor_error]`: every prediction started during the event fails. Bad from the
//! error's arrival until a good batch arrives.
//!
//! ```toml
//! [faults.predictor_error]
//! at_s = [8.0]
//! duration_s = 0.8
//! ```

use egonav_core::Trajectory;
use egonav_stack::PredictorError;
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::inject::{Counters, Streams, Thresholds};
use crate::faults::measure::TickRecord;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

scheduled!(
    /// The settings.
    PredictorFailure {}
);

impl KindSettings for PredictorFailure {
    const NAME: &'static str = "predictor_error";
}

impl Settings for PredictorFailure {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, None)
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        self.timing().plan(true, duration_s, rng, |_| Box::new(Failure))
    }
}

/// Failing predictions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Failure;

impl Event for Failure {
    fn describe(&self, span: &Span) -> String {
        format!("predictions fail for {:.2} s", span.length_s())
    }

    fn predict(
        &mut self,
        span: &mut Span,
        observed_at: f64,
        out: &mut std::result::Result<Vec<Trajectory>, PredictorError>,
        _streams: &mut Streams,
    ) -> bool {
        if !span.active_at(observed_at) {
            return false;
        }
        span.count(true);
        *out = Err(PredictorError::Failed(format!("injected fault: predictor error ({})", self.describe(span))));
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
        Some(format!("{} predictions failed", c.hit))
    }
}
