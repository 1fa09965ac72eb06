//! The simulation-in-the-loop test bench: what turns the simulated world of `egonav-sim` into
//! scored field trials of the stack.
//!
//! - [`scenario`]: scenario files (world, sensors, latency, operator, stack overrides), validated
//!   with errors naming the file, the key path and the value; overrides applied to the raw tree.
//! - [`operator`]: the virtual safety operator (takeovers on contact, imminent contact, being stuck,
//!   leaving the area, stairs; 3 s each; back to a safe pose).
//! - [`attribution`]: why each intervention happened (perception, prediction, selection,
//!   tracking, dynamic, other), decided from the ground truth at the takeover, and the episode's
//!   plan figures by ground truth.
//! - [`episode`]: one episode in lockstep through the stack's `Robot`/`Clock` seam, scored as an
//!   `egonav_score::EpisodeScore`.
//! - [`faults`]: a scenario's `[faults]` (frame drops, delay, stalls, odometry jumps and drift,
//!   depth holes, latency spikes, bad predictions, a person stepping out, a door closing), their
//!   seeded injection at the robot adapter, predictor and plan timing, and the measurement of
//!   each event (time to a safe stop, to recovery, interventions) into the report's fault table.
//! - [`suite`]: suites, shards, the thread pool, `report.json`/`report.md`/`junit.xml`, merging
//!   shard reports, the baseline check; [`sweep`]: parameter grids over a suite.
//!
//! Invariants: the bench reaches the stack only through `egonav-stack`'s public API (the stack
//! never depends on this crate); it knows no model (the binary passes a
//! [`episode::PredictorFactory`]); every random stream is seeded from scenario name, seed and
//! repeat, so an episode's result is a pure function of them in lockstep mode; reports carry no
//! wall-clock figure; no printing.

#![forbid(unsafe_code)]

pub mod attribution;
pub mod episode;
pub mod faults;
pub mod operator;
pub mod paths;
pub mod scenario;
pub mod suite;
pub mod sweep;

use std::path::{Path, PathBuf};

pub use self::episode::{
    BaselineFactory, EpisodeId, EpisodeObserver, EpisodeResult, EpisodeTiming, ObserverFactory,
    PredictorFactory, ServedEpisode, Unobserved, run_episode, run_episode_observed,
};
pub use self::operator::{OperatorParams, SafetyOperator};
pub use self::scenario::{PredictorKind, Scenario};
pub use self::suite::{Shard, Suite, SuiteReport, Tolerance, run_suite, run_suite_observed};

/// A bench error. Each names the file (or episode), and the key and value where there is one.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Reading or writing a file.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file that is not valid TOML or JSON.
    #[error("{}: {message}", file.display())]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// An unknown, misspelt or mistyped key.
    #[error("{}: key `{key}`: {message}", file.display())]
    Schema {
        /// The file.
        file: PathBuf,
        /// The key path (`stack.rhc.momentum_weight`).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A value out of range.
    #[error("{}: {key} = {value}: expected {expected}", file.display())]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The key.
        key: String,
        /// The value.
        value: String,
        /// What is allowed.
        expected: String,
    },
    /// The scene of a scenario.
    #[error("{}: scene: {message}", file.display())]
    Scene {
        /// The scenario file.
        file: PathBuf,
        /// The scene's error.
        message: String,
    },
    /// An episode that could not run.
    #[error("episode {episode}: {message}")]
    Episode {
        /// `scenario/seed/repeat`.
        episode: String,
        /// Why.
        message: String,
    },
}

impl BenchError {
    pub(crate) fn io(file: &Path, source: std::io::Error) -> Self {
        Self::Io { file: file.to_path_buf(), source }
    }

    pub(crate) fn invalid(file: &Path, key: &str, value: String, expected: &str) -> Self {
        Self::Invalid {
            file: file.to_path_buf(),
            key: key.to_string(),
            value,
            expected: expected.to_string(),
        }
    }
}

/// The bench's result type.
pub type Result<T> = std::result::Result<T, BenchError>;
