//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong while loading scenes or building a world.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The robot's description (URDF, STL meshes, rig file) was refused (`egonav-robot`).
    #[error(transparent)]
    RobotModel(#[from] egonav_robot::RobotModelError),
    /// A TOML file did not parse (the message names line, column and key).
    #[error("{path}: {message}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A field of a configuration file has a value we refuse.
    #[error("{path}: field `{field}` = {value}: {reason}")]
    Invalid {
        /// The file (or `<inline>` for specs built in code).
        path: PathBuf,
        /// Dotted field name, for example `room.width`.
        field: String,
        /// The offending value as written.
        value: String,
        /// Why it is refused.
        reason: String,
    },
    /// An image could not be written.
    #[error("cannot write image {path}: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// The MuJoCo world could not be made (`egonav-mujoco`).
    #[error(transparent)]
    Mujoco(#[from] egonav_mujoco::MujocoError),
    /// Unitree's walking policy's weights were refused (`egonav-g1-locomotion`).
    #[error(transparent)]
    LocomotionWeights(#[from] egonav_g1_locomotion::WeightsError),
    /// A core type refused a value.
    #[error(transparent)]
    Core(#[from] egonav_core::CoreError),
}

/// Result with [`SimError`].
pub type Result<T, E = SimError> = std::result::Result<T, E>;
