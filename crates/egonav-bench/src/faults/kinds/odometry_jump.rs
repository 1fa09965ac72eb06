//! `[faults.odometry_jump]`: the odometry frame shifts at once (a relocalisation), for good:
//! `translation_m` in a seeded direction and `yaw_deg` with a seeded sign, about the robot's
//! position. Bad from the delivery of the first jumped pose.
//!
//! ```toml
//! [faults.odometry_jump]
//! at_s = [5.5]
//! translation_m = 0.5
//! yaw_deg = 15.0
//! ```

use egonav_core::math::Isometry3;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::inject::{Thresholds, planar_shift};
use crate::faults::measure::TickRecord;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Odometry, Settings, Span};

scheduled!(
    /// The settings.
    OdometryJump {
        /// Planar translation, m, in a seeded direction (`0.5`).
        translation_m: f64 = 0.5,
        /// Heading change, degrees, with a seeded sign (`0`), about the robot's position.
        yaw_deg: f64 = 0.0,
    }
);

impl KindSettings for OdometryJump {
    const NAME: &'static str = "odometry_jump";
}

impl Settings for OdometryJump {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), false, None)?;
        check.value(
            "translation_m",
            self.translation_m,
            (0.0..=100.0).contains(&self.translation_m),
            "metres in [0, 100]",
        )?;
        check.value("yaw_deg", self.yaw_deg, self.yaw_deg.abs() <= 180.0, "degrees in [-180, 180]")?;
        if self.translation_m == 0.0 && self.yaw_deg == 0.0 {
            return Err(check.bad("translation_m", "0".into(), "a jump (translation_m or yaw_deg not 0)"));
        }
        Ok(())
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        self.timing().plan(false, duration_s, rng, |r| {
            let a = r.random_range(0.0..std::f64::consts::TAU);
            let sign = if r.random_bool(0.5) { 1.0 } else { -1.0 };
            Box::new(Jump {
                dx: self.translation_m * a.cos(),
                dy: self.translation_m * a.sin(),
                dyaw: sign * self.yaw_deg.to_radians(),
            })
        })
    }
}

/// A jump in the odometry frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jump {
    /// Translation, m (odometry frame).
    pub dx: f64,
    /// Translation, m.
    pub dy: f64,
    /// Heading change, rad.
    pub dyaw: f64,
}

impl Event for Jump {
    fn describe(&self, _span: &Span) -> String {
        format!("jump ({:+.2}, {:+.2}) m, {:+.1}°", self.dx, self.dy, self.dyaw.to_degrees())
    }

    fn odometry(&mut self, span: &mut Span, t: f64, _dt: f64, reported: &Isometry3) -> Odometry {
        if span.injected || !span.begun_by(t) {
            return Odometry::default();
        }
        span.injected = true;
        Odometry { shift: Some(planar_shift(reported, self.dx, self.dy, self.dyaw)), stalled: false, jumped: true }
    }

    fn bad_since(&self, rec: &TickRecord, me: usize) -> Option<f64> {
        rec.jumps.iter().find(|(_, e)| *e == me).map(|(t, _)| *t)
    }

    fn window(&self, start_s: f64, _end_s: f64, _th: &Thresholds) -> (f64, f64) {
        (start_s, f64::INFINITY)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use rand::SeedableRng as _;

    use super::*;

    #[test]
    fn the_direction_is_drawn_and_the_size_is_the_setting() {
        let s = OdometryJump { at_s: vec![4.0], translation_m: 0.5, ..OdometryJump::default() };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let plan = s.plan(20.0, &mut rng);
        assert_eq!(plan.len(), 1);
        assert_eq!((plan[0].0, plan[0].1), (4.0, 4.0));
        let described = plan[0].2.describe(&Span::default());
        let numbers: Vec<f64> = described
            .trim_start_matches("jump (")
            .split([',', ')'])
            .take(2)
            .map(|v| v.trim().parse().unwrap())
            .collect();
        assert!((numbers[0].hypot(numbers[1]) - 0.5).abs() < 0.01, "{described}");
        assert!(described.ends_with("+0.0°"), "{described}");
    }
}
