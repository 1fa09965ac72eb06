//! The vocabulary every EgoNav crate shares: poses and their frames, the `[steps, 9]` trajectory
//! tensor with its ortho6d rotation encoding, the gravity-aligned egocentric frame, pinhole cameras
//! and their mounts, RGB-D + semantic frames, the eight semantic classes, and the velocity command
//! the stack sends to the robot, and the one fixed hash ([`hash::fnv1a`]).
//!
//! Conventions (DESIGN.md §4), fixed here once:
//! - metres, seconds, radians; `f32` geometry ([`math::Real`]), `f64` time stamps;
//! - world frame right-handed, z up; rig/body frame x forward, y left, z up; camera optical frame
//!   x right, y down, z forward ([`camera::body_from_optical`]);
//! - transforms are named `a_from_b` and act on points expressed in `b`.
//!
//! Invariant: this crate depends on no other egonav crate and does no I/O and no serialization;
//! the on-disk formats keep their own serializable copies (`egonav-recording`).

#![forbid(unsafe_code)]

pub mod camera;
pub mod command;
pub mod egocentric;
pub mod frame;
pub mod hash;
pub mod math;
pub mod pose;
pub mod sampling;
pub mod semantic;
pub mod trajectory;

mod error;

pub use self::camera::{CameraMount, PinholeIntrinsics, body_from_optical};
pub use self::command::VelocityCommand;
pub use self::egocentric::EgocentricFrame;
pub use self::error::{CoreError, Result};
pub use self::frame::{RgbdFrame, VIDEO_FRAME_HEIGHT, VIDEO_FRAME_WIDTH};
pub use self::pose::{PoseTrack, StampedPose};
pub use self::semantic::{ClassSet, SemanticClass};
pub use self::trajectory::{
    STEP_WIDTH, TRAJECTORY_STEPS, Trajectory, ortho6d_from_rotation, rotation_from_ortho6d,
};

/// Third-party crates whose types appear in this crate's API.
pub mod external {
    pub use nalgebra;
}
