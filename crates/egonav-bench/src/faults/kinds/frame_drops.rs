//! `[faults.frame_drops]`: each frame lost with probability `rate` in `from_s..until_s` (one
//! event: the window).
//!
//! ```toml
//! [faults.frame_drops]
//! rate = 0.2
//! from_s = 0.5
//! until_s = 2.0
//! ```

use egonav_core::RgbdFrame;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use crate::Result;
use crate::faults::inject::{Counters, Streams};
use crate::faults::measure::TickRecord;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

/// The settings.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameDrops {
    /// Probability that a frame is lost (`0.1`).
    pub rate: f64,
    /// Start of the window, s (`0`).
    pub from_s: f64,
    /// End of the window, s (the episode's end).
    pub until_s: Option<f64>,
}

impl Default for FrameDrops {
    fn default() -> Self {
        Self { rate: 0.1, from_s: 0.0, until_s: None }
    }
}

impl KindSettings for FrameDrops {
    const NAME: &'static str = "frame_drops";
}

impl Settings for FrameDrops {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.value("rate", self.rate, (0.0..=1.0).contains(&self.rate), "a probability in [0, 1]")?;
        check.window(self.from_s, self.until_s)
    }

    fn plan(&self, duration_s: f64, _rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        let end = self.until_s.unwrap_or(duration_s).min(duration_s);
        if self.rate > 0.0 && self.from_s < end {
            vec![(self.from_s, end, Box::new(Drops { rate: self.rate }))]
        } else {
            Vec::new()
        }
    }
}

/// Random losses with this probability.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drops {
    /// Probability.
    pub rate: f64,
}

impl Event for Drops {
    fn describe(&self, _span: &Span) -> String {
        format!("each frame lost with p = {}", self.rate)
    }

    fn frame(&mut self, span: &mut Span, t: f64, _frame: &mut RgbdFrame, streams: &mut Streams) -> bool {
        if !span.active_at(t) {
            return false;
        }
        // Drawn whatever else happens to the frame, so the stream does not depend on it.
        let lost = streams.get("faults/frame_drops/frames").random_bool(self.rate.clamp(0.0, 1.0));
        span.count(lost);
        lost
    }

    fn bad_since(&self, rec: &TickRecord, _me: usize) -> Option<f64> {
        rec.frame_stale
    }

    fn detail(&self, c: Counters) -> Option<String> {
        Some(format!("lost {} of {} frames", c.hit, c.seen))
    }
}
