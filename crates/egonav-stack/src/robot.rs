//! The seam between the stack and a robot, real or simulated.

use egonav_core::{CameraMount, RgbdFrame, StampedPose, VelocityCommand};

/// Something a robot sensed.
#[derive(Clone, Debug, PartialEq)]
pub enum SensorEvent {
    /// An aligned RGB + depth + semantic frame.
    Frame(RgbdFrame),
    /// A pose of the rig from odometry.
    Pose(StampedPose),
    /// A human operator took over (`active: true`: the wireless remote's override on the G1, the
    /// safety operator on the bench) or handed back (`false`). While active the stack sends stops
    /// and starts no predictions; at either edge it forgets its plan, since the robot may have
    /// been moved.
    OperatorOverride {
        /// Whether the operator holds the robot now.
        active: bool,
    },
}

/// Why the robot (or its clock) ended the loop: a failure the stack cannot fix by itself, or a
/// stop that was asked for. Callers tell the cases apart by variant, never by message.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// Asked to stop (a signal: SIGINT, SIGTERM): not a failure.
    #[error("robot: stopped by a signal")]
    Stopped,
    /// The robot was shut down, and no more commands can reach it.
    #[error("robot: the robot was shut down")]
    ShutDown,
    /// The connection to the robot is lost for good (what was lost and for how long).
    #[error("robot: {0}")]
    ConnectionLost(String),
    /// Any other failure of the robot or of its transport.
    #[error("robot: {0}")]
    Failed(String),
}

/// A robot: sensors in, velocity commands out.
pub trait Robot {
    /// Everything sensed since the last call, in time order.
    fn poll(&mut self) -> Result<Vec<SensorEvent>, RobotError>;
    /// Sends a command to the locomotion controller (which holds it until the next one, or stops
    /// by itself when commands stop coming).
    fn send(&mut self, command: VelocityCommand) -> Result<(), RobotError>;
    /// Where the camera sits on the rig.
    fn camera_mount(&self) -> CameraMount;
}

/// Time, as the robot lives it: wall-clock on hardware, simulated time on the bench.
pub trait Clock {
    /// The present, s.
    fn now(&self) -> f64;
    /// Waits until `t` (the bench steps its world there).
    fn wait_until(&mut self, t: f64) -> Result<(), RobotError>;
}
