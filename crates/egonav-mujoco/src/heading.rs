//! The locomotion service's outer heading loop: between the velocity command the stack sends and
//! Unitree's policy, as the real G1's locomotion service stands between `SetVelocity` and its
//! walking controller.
//!
//! Unitree's policy follows a yaw-rate command open loop, and walking straight it turns slowly
//! to its right: at (0.5, 0, 0) the heading drifts 0.17 rad in 10 s and the robot ends 0.39 m to
//! the side, at (1, 0, 0) 0.26 rad and 1.04 m (`examples/step_response.rs`; Unitree's own probe
//! saw 3.6 m over 17.5 m at 1 m/s). The loop integrates the commanded yaw rate into a reference
//! heading and adds `gain` × (reference − measured heading) to the rate the policy gets, so the
//! commanded turn is what the body turns. The error it may build up is bounded (`max_error_rad`:
//! a body held by something it touches does not wind the reference away), and the policy's rate
//! limit holds after the correction.

use egonav_g1_locomotion::COMMAND_LIMIT;

/// The loop's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadingLoop {
    /// Yaw rate added per radian of heading error, 1/s (`1.0`: a steady drift of 0.02 rad/s
    /// leaves 0.02 rad of error; well under the policy's own yaw response, about 0.05 s).
    pub gain: f64,
    /// The reference stays within this of the measured heading, rad (`0.3`).
    pub max_error_rad: f64,
}

impl Default for HeadingLoop {
    fn default() -> Self {
        Self { gain: 1.0, max_error_rad: 0.3 }
    }
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The loop running: its settings and the reference heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct HeadingHold {
    settings: HeadingLoop,
    reference: f64,
}

impl HeadingHold {
    /// Holding `heading` (rad) from now.
    pub(crate) fn new(settings: HeadingLoop, heading: f64) -> Self {
        Self { settings, reference: heading }
    }

    /// Holds `heading` from now (the robot put back somewhere).
    pub(crate) fn reset(&mut self, heading: f64) {
        self.reference = heading;
    }

    /// The yaw rate the policy gets for a commanded `wz` (rad/s) when the body's heading is
    /// `heading` (rad), after advancing the reference by `dt` (s) at the commanded rate.
    pub(crate) fn rate(&mut self, wz: f64, heading: f64, dt: f64) -> f64 {
        let limit = COMMAND_LIMIT[2];
        let wz = if wz.is_finite() { wz.clamp(-limit, limit) } else { 0.0 };
        self.reference = wrap(self.reference + wz * dt);
        let max = self.settings.max_error_rad;
        let error = wrap(self.reference - heading);
        let error = if error.abs() > max {
            self.reference = wrap(heading + max.copysign(error));
            max.copysign(error)
        } else {
            error
        };
        (wz + self.settings.gain * error).clamp(-limit, limit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A body that turns at the rate it gets plus a drift, integrated at the policy's 50 Hz.
    fn turn(hold: &mut HeadingHold, wz: f64, drift: f64, seconds: f64, heading: &mut f64) {
        let dt = 0.02;
        for _ in 0..(seconds / dt).round() as usize {
            let rate = hold.rate(wz, *heading, dt);
            *heading = wrap(*heading + (rate + drift) * dt);
        }
    }

    #[test]
    fn a_steady_drift_leaves_drift_over_gain_of_error() {
        let mut heading = 0.0;
        let mut hold = HeadingHold::new(HeadingLoop::default(), heading);
        // Walking straight with the policy's drift of −0.02 rad/s: open loop 10 s would turn it
        // −0.2 rad; held, the error settles at drift / gain = 0.02 rad.
        turn(&mut hold, 0.0, -0.02, 10.0, &mut heading);
        assert!((heading + 0.02).abs() < 1e-3, "heading {heading}");
    }

    #[test]
    fn a_commanded_turn_is_turned_and_crosses_pi() {
        let mut heading = 3.0;
        let mut hold = HeadingHold::new(HeadingLoop::default(), heading);
        // 0.6 rad/s for 2 s from 3.0 rad, the body 10% slow: ends at 4.2 rad = −2.083 (wrapped),
        // less the error the 0.06 rad/s shortfall leaves, approached as 1 − e^(−gain·t): 0.06 /
        // gain, less the step the reference leads by (it is advanced before the error is taken:
        // gain·wz·dt / gain = 0.012 rad at this test's 20 ms; 1.2 mrad at the 2 ms physics step).
        turn(&mut hold, 0.6, -0.06, 2.0, &mut heading);
        let steady = 0.06 - 0.6 * 0.02;
        let expected = wrap(4.2 - steady * (1.0 - (-2.0f64).exp()));
        assert!((heading - expected).abs() < 5e-3, "heading {heading}, expected {expected}");
    }

    #[test]
    fn the_error_is_bounded_and_the_rate_limited() {
        let mut hold = HeadingHold::new(HeadingLoop::default(), 0.0);
        // The body is held (heading stays 0) while the command turns it for 5 s: the reference
        // stops 0.3 rad ahead, and the rate stays within the policy's limit.
        let mut rate = 0.0;
        for _ in 0..250 {
            rate = hold.rate(0.8, 0.0, 0.02);
        }
        assert_eq!(rate, 1.0);
        assert!((hold.reference - 0.3).abs() < 1e-12);
        assert!((hold.rate(f64::NAN, 0.0, 0.02) - 0.3).abs() < 1e-12);
        hold.reset(1.0);
        assert_eq!(hold.rate(0.0, 1.0, 0.02), 0.0);
    }
}
