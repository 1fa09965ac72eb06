//! `[faults.frame_repeat]`: the camera returns the same frame again: from the onset to the event's
//! end every frame delivered is the one captured at the onset (pixels, depth and labels). By
//! default the repeats keep that frame's stamp, as a driver re-publishing its last buffer does:
//! the stack sees no newer frame, its frames go stale and a safe stop is due. With `restamp =
//! true` each repeat carries the time it was delivered, as a frozen sensor whose driver stamps on
//! receipt does: nothing in the stamps shows it, so it is a hazard (the VM places an old image at
//! the new pose), measured with no deadline.
//!
//! ```toml
//! [faults.frame_repeat]
//! at_s = [4.2]
//! duration_s = 0.8
//! restamp = false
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
    FrameRepeat {
        /// Whether each repeat is stamped with its delivery time (`false`: the held frame's stamp).
        restamp: bool = false,
    }
);

impl KindSettings for FrameRepeat {
    const NAME: &'static str = "frame_repeat";
}

impl Settings for FrameRepeat {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, None)
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        let restamp = self.restamp;
        self.timing().plan(true, duration_s, rng, |_| Box::new(Repeat { restamp, held: None }))
    }
}

/// The same frame again.
#[derive(Clone, Debug, PartialEq)]
pub struct Repeat {
    /// Whether repeats carry their delivery time.
    pub restamp: bool,
    /// The frame captured at the onset.
    held: Option<RgbdFrame>,
}

impl Event for Repeat {
    fn describe(&self, span: &Span) -> String {
        let stamps = if self.restamp { "new stamps" } else { "its stamp" };
        format!("the same frame again, with {stamps}, for {:.2} s", span.length_s())
    }

    fn frame(&mut self, span: &mut Span, t: f64, frame: &mut RgbdFrame, _streams: &mut Streams) -> bool {
        if !span.active_at(t) {
            self.held = None;
            return false;
        }
        let Some(held) = &self.held else {
            // The first frame of the event is delivered as it is, and held.
            self.held = Some(frame.clone());
            span.count(false);
            return false;
        };
        let repeat = if self.restamp {
            RgbdFrame::new(
                frame.stamp(),
                *held.intrinsics(),
                held.rgb().to_vec(),
                held.depth().to_vec(),
                held.semantic().to_vec(),
            )
            .unwrap_or_else(|_| held.clone())
        } else {
            held.clone()
        };
        *frame = repeat;
        span.count(true);
        false
    }

    fn bad_since(&self, rec: &TickRecord, _me: usize) -> Option<f64> {
        if self.restamp { None } else { rec.frame_stale }
    }

    fn detail(&self, c: Counters) -> Option<String> {
        Some(format!("{} frames repeated", c.hit))
    }
}
