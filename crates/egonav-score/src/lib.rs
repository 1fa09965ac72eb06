//! Scoring as the paper's field trials (its Table II): per category and in total, duration (min),
//! distance (m), interventions, interventions per minute and autonomous time
//! % = 100 · (1 − takeover time / duration). The bench and real field trials are scored by the same
//! code: the bench hands [`EpisodeScore`]s over directly, a field trial is read from its log
//! ([`trial_log`]). Every row carries 95% intervals of its rates ([`stats`]: a seeded bootstrap
//! over episodes), and [`stats`] also compares two runs of the same episodes.
//!
//! Invariant: no dependency on the simulator or the stack; scoring returns data (and text tables
//! as strings), it never prints.

#![forbid(unsafe_code)]

pub mod stats;
mod table;
pub mod trial_log;

pub use self::table::{
    Category, EpisodeScore, Row, Stage, TOTAL_STREAM, TableII, Takeover, row_stream, stage_table,
};
