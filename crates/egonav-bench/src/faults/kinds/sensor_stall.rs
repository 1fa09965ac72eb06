//! `[faults.sensor_stall]`: nothing from the stalled sensors (`camera = true`, `odometry =
//! false` by default) for the event's length.
//!
//! ```toml
//! [faults.sensor_stall]
//! at_s = [2.5]
//! duration_s = 1.0
//! camera = false
//! odometry = true
//! ```

use egonav_core::RgbdFrame;
use egonav_core::math::Isometry3;
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::inject::{Counters, Streams};
use crate::faults::measure::TickRecord;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Odometry, Settings, Span};

scheduled!(
    /// The settings.
    SensorStall {
        /// The camera stalls (`true`).
        camera: bool = true,
        /// The odometry stalls (`false`).
        odometry: bool = false,
    }
);

impl KindSettings for SensorStall {
    const NAME: &'static str = "sensor_stall";
}

impl Settings for SensorStall {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, None)?;
        if !(self.camera || self.odometry) {
            return Err(check.bad("camera", "false".into(), "camera, odometry or both to stall"));
        }
        Ok(())
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        let stall = Stall { camera: self.camera, odometry: self.odometry };
        self.timing().plan(true, duration_s, rng, |_| Box::new(stall))
    }
}

/// Stalled sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stall {
    /// The camera.
    pub camera: bool,
    /// The odometry.
    pub odometry: bool,
}

impl Event for Stall {
    fn describe(&self, span: &Span) -> String {
        let what = match (self.camera, self.odometry) {
            (true, true) => "camera and odometry",
            (true, false) => "camera",
            _ => "odometry",
        };
        format!("{what} silent for {:.2} s", span.length_s())
    }

    fn odometry(&mut self, span: &mut Span, t: f64, _dt: f64, _reported: &Isometry3) -> Odometry {
        let stalled = self.odometry && span.active_at(t);
        if stalled {
            span.count(true);
        }
        Odometry { stalled, ..Odometry::default() }
    }

    fn frame(&mut self, span: &mut Span, t: f64, _frame: &mut RgbdFrame, _streams: &mut Streams) -> bool {
        let lost = self.camera && span.active_at(t);
        if lost {
            span.count(true);
        }
        lost
    }

    fn bad_since(&self, rec: &TickRecord, _me: usize) -> Option<f64> {
        let f = rec.frame_stale.filter(|_| self.camera);
        let p = rec.pose_stale.filter(|_| self.odometry);
        match (f, p) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    fn detail(&self, c: Counters) -> Option<String> {
        Some(format!("{} readings held back", c.hit))
    }
}
