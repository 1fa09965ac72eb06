//! `[faults.odometry_drift]`: the odometry drifts fast for the event's length (`speed_m_s` in a
//! seeded direction, `yaw_rate_deg_s` with a seeded sign). A hazard: drift is undetectable from
//! the stack's inputs by design, so no deadline applies.
//!
//! ```toml
//! [faults.odometry_drift]
//! at_s = [4.0]
//! duration_s = 3.0
//! speed_m_s = 0.1
//! yaw_rate_deg_s = 5.0
//! ```

use egonav_core::math::Isometry3;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::inject::planar_shift;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Odometry, Settings, Span};

scheduled!(
    /// The settings.
    OdometryDrift {
        /// Translation drift, m/s, in a seeded direction (`0.1`).
        speed_m_s: f64 = 0.1,
        /// Heading drift, degrees/s, with a seeded sign (`5`).
        yaw_rate_deg_s: f64 = 5.0,
    }
);

impl KindSettings for OdometryDrift {
    const NAME: &'static str = "odometry_drift";
}

impl Settings for OdometryDrift {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, None)?;
        check.value("speed_m_s", self.speed_m_s, (0.0..=5.0).contains(&self.speed_m_s), "m/s in [0, 5]")?;
        check.value(
            "yaw_rate_deg_s",
            self.yaw_rate_deg_s,
            self.yaw_rate_deg_s.abs() <= 180.0,
            "degrees/s in [-180, 180]",
        )
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        self.timing().plan(true, duration_s, rng, |r| {
            let a = r.random_range(0.0..std::f64::consts::TAU);
            let sign = if r.random_bool(0.5) { 1.0 } else { -1.0 };
            Box::new(Drift {
                vx: self.speed_m_s * a.cos(),
                vy: self.speed_m_s * a.sin(),
                wz: sign * self.yaw_rate_deg_s.to_radians(),
            })
        })
    }
}

/// Drift rates in the odometry frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drift {
    /// m/s.
    pub vx: f64,
    /// m/s.
    pub vy: f64,
    /// rad/s.
    pub wz: f64,
}

impl Event for Drift {
    fn describe(&self, span: &Span) -> String {
        format!(
            "drift ({:+.2}, {:+.2}) m/s, {:+.1}°/s for {:.2} s",
            self.vx,
            self.vy,
            self.wz.to_degrees(),
            span.length_s()
        )
    }

    fn odometry(&mut self, span: &mut Span, t: f64, dt: f64, reported: &Isometry3) -> Odometry {
        if !span.active_at(t) {
            return Odometry::default();
        }
        span.count(false);
        Odometry {
            shift: Some(planar_shift(reported, self.vx * dt, self.vy * dt, self.wz * dt)),
            ..Odometry::default()
        }
    }
}
