//! The G1's real body on the bench: a MuJoCo world holding the G1's MJCF, the floor, the scene's
//! static solids and kinematic movers, in which Unitree's own walking policy
//! (`egonav-g1-locomotion`) follows the velocity commands the stack sends, at Unitree's rates
//! (PD torques every 2 ms, the policy at 50 Hz).
//!
//! - [`world`]: the world as data ([`WorldSpec`]: static [`WorldSolid`]s and movers) and the one MJCF
//!   document it becomes with the robot's ([`RobotMjcf`]; the bench's G1 is
//!   `robots/g1/g1_12dof.xml`, Unitree's 12-DoF model with boxes for meshes and no self-collision).
//! - [`MujocoG1`]: the robot in that world: command in, state out (pose, heading-frame velocity,
//!   any link's pose for the camera mount), contacts by link, falls, put back standing.
//! - [`HeadingLoop`]: the locomotion service's outer heading loop, which a caller may put between
//!   the command and the policy (the policy alone drifts to its right walking straight).
//!
//! MuJoCo is MuJoCo 3.17.0's C library from the PyPI wheel, linked through `mujoco-rs`
//! (`ci/mujoco-install` fetches it; `.cargo/config.toml` points the build at it).
//!
//! Invariant: the scene comes in as data from the caller (this crate knows no scene files and no
//! bench); the same world, weights and commands give the same motion on one machine.

#![forbid(unsafe_code)]

mod body;
mod heading;
pub mod world;

pub use body::{Contact, FALL_HEIGHT_M, FALL_TILT_RAD, FEET, Fall, G1_BODIES, MujocoG1, PELVIS};
pub use heading::HeadingLoop;
pub use world::{RobotMjcf, Shape, WorldSolid, WorldSpec, world_mjcf};

use std::path::PathBuf;

/// Why a world could not be made.
#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The robot's MJCF, or the world made with it, is not what MuJoCo or this crate needs.
    #[error("{}: {reason}", path.display())]
    Mjcf {
        /// The robot's MJCF file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}
