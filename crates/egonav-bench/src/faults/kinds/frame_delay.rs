//! `[faults.frame_delay]`: frames captured during the event arrive `delay_s` ± `jitter_s`
//! (uniform) late; late frames that overtake each other are delivered in arrival order.
//!
//! ```toml
//! [faults.frame_delay]
//! at_s = [5.0]
//! duration_s = 1.5
//! delay_s = 0.7
//! jitter_s = 0.05
//! ```

use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::inject::{Counters, Streams};
use crate::faults::measure::TickRecord;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

scheduled!(
    /// The settings.
    FrameDelay {
        /// Delay, s (`0.3`).
        delay_s: f64 = 0.3,
        /// Half-width of a uniform jitter around the delay, s (`0`).
        jitter_s: f64 = 0.0,
    }
);

impl KindSettings for FrameDelay {
    const NAME: &'static str = "frame_delay";
}

impl Settings for FrameDelay {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, None)?;
        check.value("delay_s", self.delay_s, (0.0..=10.0).contains(&self.delay_s), "seconds in [0, 10]")?;
        check.value("jitter_s", self.jitter_s, (0.0..=10.0).contains(&self.jitter_s), "seconds in [0, 10]")
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        let delay = Delay { delay_s: self.delay_s, jitter_s: self.jitter_s };
        self.timing().plan(true, duration_s, rng, |_| Box::new(delay))
    }
}

/// Late frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Delay {
    /// Delay, s.
    pub delay_s: f64,
    /// Jitter half-width, s.
    pub jitter_s: f64,
}

impl Event for Delay {
    fn describe(&self, span: &Span) -> String {
        format!("frames {:.2} ± {:.2} s late for {:.2} s", self.delay_s, self.jitter_s, span.length_s())
    }

    fn delivery(&mut self, span: &mut Span, t: f64, streams: &mut Streams) -> Option<f64> {
        if !span.active_at(t) {
            return None;
        }
        let jitter = if self.jitter_s > 0.0 {
            streams.get("faults/frame_delay/frames").random_range(-self.jitter_s..=self.jitter_s)
        } else {
            0.0
        };
        span.count(true);
        Some(t + (self.delay_s + jitter).max(0.0))
    }

    fn bad_since(&self, rec: &TickRecord, _me: usize) -> Option<f64> {
        rec.frame_stale
    }

    fn detail(&self, c: Counters) -> Option<String> {
        Some(format!("{} frames late", c.hit))
    }
}
