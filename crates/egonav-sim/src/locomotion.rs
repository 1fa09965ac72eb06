//! A G1-like locomotion model: how the pelvis follows velocity commands.
//!
//! Simplified model, not a walking controller: commands are clamped to the G1's speed and
//! yaw-rate limits, followed with a first-order lag under acceleration limits, and perturbed by
//! seeded Ornstein–Uhlenbeck tracking noise (stronger on rough ground). A procedural gait
//! ([`egonav_robot::GaitPhase`]) gives the torso's bob, sway and small roll/pitch, which move the
//! chest camera as walking does.

use egonav_core::math::{Isometry3, Real, Translation3, UnitQuaternion};
use rand_chacha::ChaCha8Rng;

use crate::rng::normal;
use egonav_robot::GaitPhase;

/// The command the stack sends (forward, left, counter-clockwise, in the heading frame): the same
/// type on the bench and on the robot.
pub use egonav_core::VelocityCommand;

/// Parameters of the locomotion model. Defaults are G1-like (Unitree's published walking limits
/// are about 2 m/s; the RL locomotion policies used for navigation run at most ~1 m/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocomotionParams {
    /// Forward speed limit, m/s (1.0).
    pub max_forward: Real,
    /// Backward speed limit, m/s (0.5).
    pub max_backward: Real,
    /// Lateral speed limit, m/s (0.4).
    pub max_lateral: Real,
    /// Yaw-rate limit, rad/s (1.2).
    pub max_yaw_rate: Real,
    /// Linear acceleration limit, m/s² (1.5).
    pub max_accel: Real,
    /// Yaw acceleration limit, rad/s² (3.0).
    pub max_yaw_accel: Real,
    /// Time constant of the first-order lag, s (0.25).
    pub lag_tau: Real,
    /// Tracking noise, standard deviation of the linear velocity error, m/s (0.03).
    pub noise_linear: Real,
    /// Tracking noise of the yaw rate, rad/s (0.04).
    pub noise_yaw: Real,
    /// Correlation time of the tracking noise, s (0.5).
    pub noise_tau: Real,
    /// Noise multiplier on rough ground (2.0).
    pub rough_noise_gain: Real,
    /// Peak-to-mean vertical bob of the torso at 1 m/s, m (0.012).
    pub bob_amplitude: Real,
    /// Lateral sway amplitude, m (0.018).
    pub sway_amplitude: Real,
    /// Whether tracking noise is on (true).
    pub noise: bool,
    /// Whether gait bob and sway are on (true).
    pub gait_motion: bool,
}

impl Default for LocomotionParams {
    fn default() -> Self {
        Self {
            max_forward: 1.0,
            max_backward: 0.5,
            max_lateral: 0.4,
            max_yaw_rate: 1.2,
            max_accel: 1.5,
            max_yaw_accel: 3.0,
            lag_tau: 0.25,
            noise_linear: 0.03,
            noise_yaw: 0.04,
            noise_tau: 0.5,
            rough_noise_gain: 2.0,
            bob_amplitude: 0.012,
            sway_amplitude: 0.018,
            noise: true,
            gait_motion: true,
        }
    }
}

/// The locomotion state of one robot.
#[derive(Clone, Debug)]
pub struct Locomotion {
    /// Parameters.
    pub params: LocomotionParams,
    velocity: [Real; 3],
    noise: [Real; 3],
    gait: GaitPhase,
    rng: ChaCha8Rng,
}

impl Locomotion {
    /// A robot at rest; `rng` drives the tracking noise.
    pub fn new(params: LocomotionParams, rng: ChaCha8Rng) -> Self {
        Self { params, velocity: [0.0; 3], noise: [0.0; 3], gait: GaitPhase::default(), rng }
    }

    /// The achieved body velocity `(vx, vy, wz)` after the last step.
    pub fn velocity(&self) -> [Real; 3] {
        self.velocity
    }

    /// The gait phase.
    pub fn gait(&self) -> GaitPhase {
        self.gait
    }

    /// Advances by `dt` under `cmd`; returns the body velocity to apply this step (the physics may
    /// still block the motion).
    pub fn step(&mut self, cmd: VelocityCommand, dt: Real, on_rough_ground: bool) -> [Real; 3] {
        let p = self.params;
        let target = [
            cmd.vx.clamp(-p.max_backward, p.max_forward),
            cmd.vy.clamp(-p.max_lateral, p.max_lateral),
            cmd.wz.clamp(-p.max_yaw_rate, p.max_yaw_rate),
        ];
        let alpha = (dt / p.lag_tau.max(dt)).min(1.0);
        let limits = [p.max_accel * dt, p.max_accel * dt, p.max_yaw_accel * dt];
        for k in 0..3 {
            let dv = ((target[k] - self.velocity[k]) * alpha).clamp(-limits[k], limits[k]);
            self.velocity[k] += dv;
        }
        if p.noise {
            let gain = if on_rough_ground { p.rough_noise_gain } else { 1.0 };
            let decay = (-dt / p.noise_tau).exp();
            let drive = (1.0 - decay * decay).sqrt();
            let sigmas = [p.noise_linear, p.noise_linear, p.noise_yaw];
            for (noise, sigma) in self.noise.iter_mut().zip(sigmas) {
                *noise = decay * *noise + drive * sigma * gain * normal(&mut self.rng);
            }
        }
        // Noise scales with how hard the robot is walking, so a robot at rest does not drift.
        let effort = (self.velocity[0].hypot(self.velocity[1]) + 0.3 * self.velocity[2].abs()).min(1.0);
        let out = [
            self.velocity[0] + self.noise[0] * effort,
            self.velocity[1] + self.noise[1] * effort,
            self.velocity[2] + self.noise[2] * effort,
        ];
        let speed = out[0].hypot(out[1]);
        if speed > 0.02 || out[2].abs() > 0.05 {
            self.gait.advance(dt, speed);
        } else {
            // Standing: settle the gait towards double support.
            self.gait.speed = 0.0;
        }
        out
    }

    /// Torso motion from the gait, as `nominal_from_actual` of the pelvis: bob (z), sway (y) and
    /// the small roll/pitch that come with them.
    pub fn gait_offset(&self) -> Isometry3 {
        if !self.params.gait_motion || self.gait.speed <= 0.0 {
            return Isometry3::identity();
        }
        let s = self.gait.speed.min(1.5);
        let bob = self.gait.bob(self.params.bob_amplitude * s);
        let sway = self.gait.sway(self.params.sway_amplitude * s.sqrt());
        let roll = -sway * 0.6;
        let pitch = 0.02 * s + 0.5 * bob;
        Isometry3::from_parts(
            Translation3::new(0.0, sway, bob),
            UnitQuaternion::from_euler_angles(roll, pitch, 0.0),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;

    #[test]
    fn respects_limits_and_lag() {
        let params = LocomotionParams { noise: false, ..LocomotionParams::default() };
        let mut loco = Locomotion::new(params, rng_for("t", 0, "loco"));
        let v = loco.step(VelocityCommand::new(5.0, -3.0, 9.0), 0.01, false);
        assert!(v[0] <= params.max_accel * 0.01 + 1e-6, "acceleration limited: {v:?}");
        for _ in 0..500 {
            loco.step(VelocityCommand::new(5.0, -3.0, 9.0), 0.01, false);
        }
        let v = loco.velocity();
        assert!((v[0] - 1.0).abs() < 1e-3 && (v[1] + 0.4).abs() < 1e-3 && (v[2] - 1.2).abs() < 1e-3, "{v:?}");
        // After 0.25 s (one time constant) of a step from rest, the lag has reached about 63%.
        let mut loco =
            Locomotion::new(LocomotionParams { max_accel: 100.0, ..params }, rng_for("t", 0, "loco"));
        for _ in 0..25 {
            loco.step(VelocityCommand::new(0.5, 0.0, 0.0), 0.01, false);
        }
        let v = loco.velocity()[0];
        assert!((v - 0.5 * 0.635).abs() < 0.02, "{v}");
    }
}
