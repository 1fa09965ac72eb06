//! A procedural walking gait for the legs, for rendering and for the camera's bob and sway.
//!
//! Simplified model (not a locomotion controller): a sinusoidal hip-pitch swing whose amplitude
//! grows with speed, knee flexion during each leg's swing half, ankle pitch keeping the sole
//! roughly level, and the two legs in anti-phase.

use egonav_core::math::Real;

use crate::JointPositions;

/// Where the gait is in its stride cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GaitPhase {
    /// Cycle phase in [0, 1): 0 = left heel strike, 0.5 = right heel strike.
    pub phase: Real,
    /// Forward speed the stride is sized for, m/s.
    pub speed: Real,
}

impl GaitPhase {
    /// Step frequency (steps per second, two per stride) a G1-like walker uses at `speed`: about
    /// 1.6 Hz when stepping in place, rising with speed.
    pub fn step_frequency(speed: Real) -> Real {
        1.6 + 0.6 * speed.abs().min(1.5)
    }

    /// Advances the phase by `dt` at `speed`. Stepping continues in place at low speed, as the
    /// G1's controller does.
    pub fn advance(&mut self, dt: Real, speed: Real) {
        self.speed = speed;
        self.phase = (self.phase + dt * Self::step_frequency(speed) / 2.0).rem_euclid(1.0);
    }

    /// Vertical pelvis bob (m): two bobs per stride, lowest at heel strike.
    pub fn bob(&self, amplitude: Real) -> Real {
        -amplitude * (2.0 * std::f32::consts::TAU * self.phase).cos()
    }

    /// Lateral sway (m) toward the stance foot: one sway per stride.
    pub fn sway(&self, amplitude: Real) -> Real {
        amplitude * (std::f32::consts::TAU * self.phase).sin()
    }
}

/// Leg joint positions of the G1 at this gait phase (joint names of the 29-DoF model).
pub fn gait_joint_positions(gait: &GaitPhase) -> JointPositions {
    let mut q = JointPositions::new();
    let swing = (0.15 + 0.3 * gait.speed.abs().min(1.2)).min(0.5);
    for (side, offset) in [("left", 0.0), ("right", 0.5)] {
        let p = (gait.phase + offset).rem_euclid(1.0);
        let s = std::f32::consts::TAU * p;
        // Hip forward at heel strike (p = 0), back at toe-off.
        let hip = -swing * s.cos();
        // Knee bends only in the swing half (p in [0.5, 1)).
        let knee = if p >= 0.5 { 0.2 + 0.9 * swing * (std::f32::consts::TAU * (p - 0.5)).sin() } else { 0.2 };
        let ankle = -(hip + knee) * 0.6;
        q.insert(format!("{side}_hip_pitch_joint"), hip - 0.1);
        q.insert(format!("{side}_knee_joint"), knee);
        q.insert(format!("{side}_ankle_pitch_joint"), ankle);
        // Arms swing opposite to the legs.
        q.insert(format!("{side}_shoulder_pitch_joint"), 0.5 * swing * s.cos());
        q.insert(format!("{side}_elbow_joint"), 0.4);
    }
    q
}
