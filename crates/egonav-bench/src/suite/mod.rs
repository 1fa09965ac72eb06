//! Suites (`scenarios/<suite>.toml`): scenario files with seeds, overrides and regression
//! tolerances; their expansion into episodes; shards; running with a thread pool; the report
//! (JSON, Markdown, JUnit), merging shard reports and the check against a baseline.
//!
//! ```toml
//! name = "ci"
//! repeats = 1                     # --repeat overrides
//! [overrides]                     # applied to every scenario (scenario keys, nested or dotted)
//! duration_s = 30.0
//! [[episodes]]
//! scenario = "office.toml"        # relative to this file
//! seeds = [0, 1]
//! overrides = { "stack.samples" = 32 }
//! [tolerance]                     # the smallest change against a baseline that matters
//! interventions_per_min = 0.5
//! autonomous_pct = 2.0
//! ```
//!
//! Determinism: an episode's result depends only on its scenario, seed and repeat, episodes are
//! stored in suite order whatever ran them, and the report holds no wall-clock figure; so the same
//! suite gives a byte-identical `report.json` with any `--jobs`, and shards merge into it.
//!
//! An episode that panics is caught and reported as a failure (`panicked: …`), never taking the
//! suite down. Suites with faults get a fault table (`faults` in `report.json`, computed from the
//! episodes like Table II, so merging recomputes it); without faults the key is absent and the
//! report reads and writes exactly as before (format version 1 either way).

mod compare;
mod config;
mod junit;
mod markdown;
mod report;
mod run;
mod shard;

pub use self::compare::{
    COMPARISON_FORMAT, COMPARISON_VERSION, Comparison, Difference, EpisodeChange, MOST_CHANGED, MapLinks,
    RowComparison, Side, Verdict, compare, compare_files, verdict,
};
pub use self::config::{Params, Suite, SuiteEntry, Tolerance};
pub use self::junit::junit;
pub use self::markdown::{categories, markdown, metrics};
pub use self::report::{
    EpisodeFailure, PANIC_PREFIX, REPORT_FORMAT, REPORT_VERSION, RowStats, SpreadRow, Stat, SuiteReport,
};
pub use self::run::{run_suite, run_suite_observed};
pub use self::shard::Shard;
