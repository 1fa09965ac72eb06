//! Seeing runs: PNG figures ([`figures`]: episode maps, sweep plots, hybrid-step heatmaps, loss
//! curves, VM panels) and rerun recordings of bench episodes, training walks and offline
//! evaluations.
//!
//! People debugging a navigation stack look before they read. With the `rerun` feature (on by
//! default) this crate writes `.rrd` files with rerun's SDK (`re_sdk`, the recording-stream half
//! of the `rerun` crate; no viewer, no server) for the rerun viewer to open:
//!
//! - [`episode::Recorder`]: a bench episode, as an [`egonav_bench::EpisodeObserver`]
//!   ([`episode::EpisodeRecordings`] makes one per episode of a suite), or a training walk of
//!   the human-like walker as `egonav record` writes it;
//! - [`eval::EvalRecorder`]: the windows of an offline evaluation, with the visual memory, the
//!   past, the true future and each row's predicted futures.
//!
//! The stack crates never depend on this one: the robot's build stays lean. Every entity path
//! is a constant of [`entity`], which the tests read the files back with.
#![forbid(unsafe_code)]

use std::path::PathBuf;

pub mod entity;
#[cfg(all(feature = "rerun", feature = "bench"))]
pub mod episode;
#[cfg(feature = "rerun")]
pub mod eval;
pub mod figures;
#[cfg(feature = "bench")]
pub mod maps;
#[cfg(feature = "rerun")]
pub mod rrd;

/// A visualisation error, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// Drawing a figure.
    #[error("{0}")]
    Figure(String),
    /// Writing a file.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Results of this crate.
pub type Result<T> = std::result::Result<T, VizError>;
