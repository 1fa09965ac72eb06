//! `[faults.drop_burst]`: every frame lost for the event's length.
//!
//! ```toml
//! [faults.drop_burst]
//! at_s = [6.0, 14.0]   # or every_s = 8.0 (seeded Poisson in from_s..until_s)
//! duration_s = 0.8     # duration_max_s = 1.5: each length drawn from [0.8, 1.5]
//! ```

use egonav_core::RgbdFrame;
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::inject::{Counters, Streams};
use crate::faults::measure::TickRecord;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

scheduled!(
    /// The settings.
    DropBurst {}
);

impl KindSettings for DropBurst {
    const NAME: &'static str = "drop_burst";
}

impl Settings for DropBurst {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, None)
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        self.timing().plan(true, duration_s, rng, |_| Box::new(Burst))
    }
}

/// Every frame lost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Burst;

impl Event for Burst {
    fn describe(&self, span: &Span) -> String {
        format!("every frame lost for {:.2} s", span.length_s())
    }

    fn frame(&mut self, span: &mut Span, t: f64, _frame: &mut RgbdFrame, _streams: &mut Streams) -> bool {
        let lost = span.active_at(t);
        if lost {
            span.count(true);
        }
        lost
    }

    fn bad_since(&self, rec: &TickRecord, _me: usize) -> Option<f64> {
        rec.frame_stale
    }

    fn detail(&self, c: Counters) -> Option<String> {
        Some(format!("lost {} frames", c.hit))
    }
}
