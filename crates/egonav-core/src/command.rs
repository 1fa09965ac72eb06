//! What the stack sends to the robot's own locomotion controller.

use crate::math::Real;

/// A velocity command in the robot's heading frame: forward, left, counter-clockwise.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VelocityCommand {
    /// Forward speed, m/s.
    pub vx: Real,
    /// Leftward speed, m/s.
    pub vy: Real,
    /// Yaw rate, rad/s.
    pub wz: Real,
}

impl VelocityCommand {
    /// Standing still.
    pub const STOP: Self = Self { vx: 0.0, vy: 0.0, wz: 0.0 };

    /// A command.
    pub const fn new(vx: Real, vy: Real, wz: Real) -> Self {
        Self { vx, vy, wz }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.vx.is_finite() && self.vy.is_finite() && self.wz.is_finite()
    }
}
