//! EgoNav over DDS: the same stack that runs on the bench drives the Unitree G1 through its real
//! interfaces, and the bench can play the robot on those interfaces.
//!
//! - [`idl`]: the messages, field for field as Unitree's and ROS 2's published IDL (sources in
//!   the module doc), with serde for CDR.
//! - [`topics`]: topic names, the loco API's ids, the DDS domains and QoS.
//! - [`codec`]: velocity command ↔ `SET_VELOCITY` request; frame ↔ three `sensor_msgs/Image`s
//!   and a `CameraInfo`; pose ↔ `nav_msgs/Odometry`; the operator's override ↔ a remote key in
//!   `LowState`.
//! - [`DdsRobot`] and [`WallClock`]: the stack's `Robot` and `Clock` on the drive side, refusing
//!   stale and out-of-order frames and poses (counted in [`DriveStats`]) and reporting a lost
//!   connection; commands go through the [`Watchdog`], which commands zero when the loop stalls
//!   or ends.
//! - [`ServedRobot`]: the robot's endpoints for whoever plays the robot (the bench).
//!
//! Architecture invariant: knows neither the bench nor the simulator (the bench drives
//! [`ServedRobot`] from the binary); the stack crates do not depend on this one. The only crate
//! that sees rustdds.

#![forbid(unsafe_code)]

pub mod codec;
pub mod idl;
mod robot;
mod served;
pub mod topics;
mod transport;
mod watchdog;

pub use self::robot::{DdsRobot, DriveConfig, DriveStats, TimeBase, WallClock, epoch_now};
pub use self::served::{ReceivedCommand, ServedRobot, ServedStats};
pub use self::transport::{Network, Reader, Writer, drain, drain_stamped, reader, write, writer};
pub use self::watchdog::{Watchdog, WatchdogConfig, WatchdogReport};

/// A DDS or message error, naming the topic, field or value.
#[derive(Debug, thiserror::Error)]
pub enum DdsError {
    /// From rustdds (participant, endpoint, write).
    #[error("dds: {0}")]
    Dds(String),
    /// A message that could not be encoded.
    #[error("encode: {0}")]
    Encode(String),
    /// A message that does not say what it must.
    #[error("decode: {0}")]
    Decode(String),
}

/// This crate's result.
pub type Result<T> = std::result::Result<T, DdsError>;
