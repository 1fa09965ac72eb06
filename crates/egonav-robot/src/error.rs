//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong while loading a robot description or a rig file. Each names the
/// file.
#[derive(Debug, thiserror::Error)]
pub enum RobotModelError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A URDF file did not parse.
    #[error("{path}: not a URDF robot description: {message}")]
    Urdf {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A robot description is well-formed XML but not a usable kinematic tree.
    #[error("{path}: {message}")]
    Robot {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An STL mesh did not parse.
    #[error("{path}: not an STL mesh: {message}")]
    Stl {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A TOML file did not parse (the message names line, column and key).
    #[error("{path}: {message}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A field of a rig file has a value we refuse.
    #[error("{path}: field `{field}` = {value}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Dotted field name, for example `camera.hfov_deg`.
        field: String,
        /// The offending value as written.
        value: String,
        /// Why it is refused.
        reason: String,
    },
}

/// Result with [`RobotModelError`].
pub type Result<T, E = RobotModelError> = std::result::Result<T, E>;
