//! The 360° visual memory (VM) of EgoNav: a rolling buffer of RGB-D + semantic keyframes,
//! reprojected into the current egocentric frame and rasterised into one 180×360×5 equirectangular
//! panorama (R, G, B, range, semantic class; 1 pixel per degree), and the VM's point cloud with the
//! obstacle index the controller and the offline evaluation query.
//!
//! The pieces, in data-flow order:
//! - [`DepthCleaning`] removes stereo flying pixels along depth edges (Canny) and out-of-range
//!   returns, once per frame, as [`FrameBuffer::push`] takes it;
//! - [`FrameBuffer`] keeps the last 32 keyframes (policy: [`KeyframePolicy`]) as points in their
//!   rig frame with the world pose they were seen from;
//! - [`VisualMemory::build`] reprojects them into the egocentric frame at the present and keeps
//!   the nearest point per panorama pixel (DESIGN.md §4: [`panorama::column_of`],
//!   [`panorama::row_of`]); with [`Carving`], the newest frame enters too and drops the older
//!   keyframes' points it sees past;
//! - [`VmPointCloud`] and [`ObstacleIndex`] turn the panorama back into classified points and answer
//!   the paper's collision query (20 nearest, more than 10 within 16 cm); with [`GroundContact`],
//!   what was seen through a glass pane stands where the floor ends, and [`ObstacleMemory`] keeps
//!   those panes (and, as an option, the walls and obstacles seen close by) in the world frame
//!   beyond the keyframes.
//!
//! [`synthetic`] renders analytic box rooms, for tests, benchmarks and the demo.
//!
//! Invariant: depends on `egonav-core` only among our crates; knows nothing of the model, the
//! controller or the bench, does no file I/O, and keeps no global state.

#![forbid(unsafe_code)]

mod buffer;
pub mod cleaning;
mod cloud;
mod memory;
pub mod panorama;
pub mod synthetic;

pub use self::buffer::{FrameBuffer, KeyframePolicy, PreparedFrame};
pub use self::cleaning::DepthCleaning;
pub use self::cloud::{CollisionQuery, Footprint, GroundContact, ObstacleIndex, VmPointCloud};
pub use self::memory::{OBSTACLE_MEMORY_CAPACITY, OBSTACLE_MEMORY_REACH_M, ObstacleMemory};
pub use self::panorama::{Carving, VisualMemory, VmConfig, rasteriser_path};

/// Errors of the visual memory.
#[derive(Debug, thiserror::Error)]
pub enum VmError {
    /// A configuration value is out of its range.
    #[error("invalid VM configuration: {field} = {value} ({reason})")]
    Config {
        /// The field's name.
        field: &'static str,
        /// Its value, formatted.
        value: String,
        /// What range it must be in.
        reason: &'static str,
    },
    /// A pose or frame value is not finite.
    #[error("non-finite {what}")]
    NonFinite {
        /// What was not finite.
        what: &'static str,
    },
    /// An error from the core types.
    #[error(transparent)]
    Core(#[from] egonav_core::CoreError),
}

/// Result alias of this crate.
pub type Result<T, E = VmError> = std::result::Result<T, E>;
