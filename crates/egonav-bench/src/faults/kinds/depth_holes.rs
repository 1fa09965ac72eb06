//! `[faults.depth_holes]`: a share of every frame's pixels without depth, in seeded rectangular
//! holes (a new pattern per frame); `fraction = 1` blanks the depth. Overlapping events punch
//! their holes in turn.
//!
//! ```toml
//! [faults.depth_holes]
//! at_s = [5.0, 15.0]
//! duration_s = 3.0
//! fraction = 0.6
//! ```

use egonav_core::RgbdFrame;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::inject::{Counters, Streams};
use crate::faults::measure::TickRecord;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

scheduled!(
    /// The settings.
    DepthHoles {
        /// Share of the pixels, (0, 1] (`0.5`; `1` blanks the depth).
        fraction: f64 = 0.5,
    }
);

impl KindSettings for DepthHoles {
    const NAME: &'static str = "depth_holes";
}

impl Settings for DepthHoles {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, None)?;
        check.value("fraction", self.fraction, self.fraction > 0.0 && self.fraction <= 1.0, "a share in (0, 1]")
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        let holes = Holes { fraction: self.fraction };
        self.timing().plan(true, duration_s, rng, |_| Box::new(holes))
    }
}

/// Depth holes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Holes {
    /// Share of pixels.
    pub fraction: f64,
}

impl Event for Holes {
    fn describe(&self, span: &Span) -> String {
        format!("{:.0}% of depth in holes for {:.2} s", self.fraction * 100.0, span.length_s())
    }

    fn frame(&mut self, span: &mut Span, t: f64, frame: &mut RgbdFrame, streams: &mut Streams) -> bool {
        if !span.active_at(t) {
            return false;
        }
        span.count(true);
        let (w, h) = (frame.intrinsics().width as usize, frame.intrinsics().height as usize);
        let depth = punch_holes(frame.depth(), w, h, self.fraction, streams.get("faults/depth_holes/frames"));
        if let Ok(holed) = frame.clone().with_depth(depth) {
            *frame = holed;
        }
        false
    }

    fn bad_since(&self, rec: &TickRecord, _me: usize) -> Option<f64> {
        rec.frame_stale
    }

    fn detail(&self, c: Counters) -> Option<String> {
        Some(format!("{} frames holed", c.hit))
    }
}

/// `depth` with seeded rectangular holes over at least `fraction` of its pixels (all of them at
/// `1`), up to 400 rectangles.
pub fn punch_holes(depth: &[f32], width: usize, height: usize, fraction: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n = depth.len();
    if fraction >= 1.0 || width == 0 || height == 0 || width * height != n {
        return vec![0.0; n];
    }
    let target = (fraction * n as f64).ceil() as usize;
    let mut hole = vec![false; n];
    let mut covered = 0usize;
    for _ in 0..400 {
        if covered >= target {
            break;
        }
        let w = ((rng.random_range(0.05..0.35) * width as f64) as usize).max(1);
        let h = ((rng.random_range(0.05..0.35) * height as f64) as usize).max(1);
        let x0 = rng.random_range(0..=width - w.min(width));
        let y0 = rng.random_range(0..=height - h.min(height));
        for v in y0..(y0 + h).min(height) {
            for u in x0..(x0 + w).min(width) {
                let k = v * width + u;
                if !hole[k] {
                    hole[k] = true;
                    covered += 1;
                }
            }
        }
    }
    depth.iter().zip(&hole).map(|(d, h)| if *h { 0.0 } else { *d }).collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use rand::SeedableRng as _;

    use super::*;

    #[test]
    fn holes_cover_at_least_their_fraction_and_a_full_one_blanks_the_frame() {
        let depth = vec![1.0f32; 424 * 240];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for fraction in [0.1, 0.5, 0.9] {
            let out = punch_holes(&depth, 424, 240, fraction, &mut rng);
            let holes = out.iter().filter(|d| **d == 0.0).count() as f64 / out.len() as f64;
            assert!(holes >= fraction && holes < fraction + 0.25, "{fraction}: {holes}");
        }
        assert!(punch_holes(&depth, 424, 240, 1.0, &mut rng).iter().all(|d| *d == 0.0));
    }
}
