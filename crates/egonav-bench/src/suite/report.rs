//! `report.json`: the report's data, reading and writing it, and merging shard reports.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use egonav_score::stats::{Totals, VarianceComponents, variance_components};
use egonav_score::{Category, EpisodeScore, Row, TableII};
use serde::{Deserialize, Serialize};

use super::{Shard, Suite, Tolerance};
use crate::episode::{EpisodeId, EpisodeResult};
use crate::faults::measure::all_stops_in_time;
use crate::faults::{FaultRow, fault_table};
use crate::{BenchError, Result};

/// The report's format name.
pub const REPORT_FORMAT: &str = "egonav-suite-report";
/// The report's format version.
pub const REPORT_VERSION: u32 = 1;

/// Mean and standard deviation (population) of one metric over repeats.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Standard deviation over repeats (0 with one repeat).
    pub std: f64,
}

impl Stat {
    fn of(values: &[f64]) -> Self {
        let n = values.len().max(1) as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        Self { mean, std: var.sqrt() }
    }
}

/// One Table II row as mean ± std over the repeats (each repeat's table computed alone).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowStats {
    /// Row name (a category or `total`).
    pub name: String,
    /// Minutes.
    pub duration_min: Stat,
    /// Metres.
    pub distance_m: Stat,
    /// Count.
    pub interventions: Stat,
    /// Per minute.
    pub interventions_per_min: Stat,
    /// Percent.
    pub autonomous_pct: Stat,
}

/// One row's variance decomposition of per-episode rates: a one-way random-effects analysis of
/// variance with the layout (scenario and seed) as the group and its repeats as the
/// observations (`egonav_score::stats::variance_components`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpreadRow {
    /// Row name (a category or `total`).
    pub name: String,
    /// Of each episode's interventions per minute.
    pub interventions_per_min: VarianceComponents,
    /// Of each episode's autonomous time, %.
    pub autonomous_pct: VarianceComponents,
}

impl SpreadRow {
    /// The rows of `episodes` whose layouts were repeated: categories in Table II's order, then
    /// the total; a row with fewer than two layouts or no repeat is left out.
    pub fn of(episodes: &[EpisodeResult]) -> Vec<Self> {
        let row = |name: &str, of: &dyn Fn(&EpisodeResult) -> bool| {
            let mut layouts: BTreeMap<(&str, u64), Vec<Totals>> = BTreeMap::new();
            for e in episodes.iter().filter(|e| of(e)) {
                layouts.entry((e.id.scenario.as_str(), e.id.seed)).or_default().push(Totals::of(&e.score));
            }
            let groups = |f: fn(&Totals) -> f64| -> Vec<Vec<f64>> {
                layouts.values().map(|g| g.iter().map(f).collect()).collect()
            };
            Some(Self {
                name: name.to_string(),
                interventions_per_min: variance_components(&groups(Totals::interventions_per_min))?,
                autonomous_pct: variance_components(&groups(Totals::autonomous_pct))?,
            })
        };
        let mut rows: Vec<Self> = Category::ALL
            .into_iter()
            .filter_map(|c| row(c.name(), &|e: &EpisodeResult| e.score.category == c))
            .collect();
        rows.extend(row("total", &|_: &EpisodeResult| true));
        rows
    }
}

/// An episode that could not run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeFailure {
    /// Which.
    pub id: EpisodeId,
    /// Why.
    pub error: String,
}

/// `report.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteReport {
    /// [`REPORT_FORMAT`].
    pub format: String,
    /// [`REPORT_VERSION`].
    pub version: u32,
    /// Suite name.
    pub suite: String,
    /// [`Suite::identity`].
    pub suite_identity: String,
    /// Repeats.
    pub repeats: u32,
    /// Episodes in the whole suite.
    pub episodes_total: usize,
    /// Set on a shard's partial report.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    /// Regression tolerances.
    pub tolerance: Tolerance,
    /// Table II over every episode.
    pub table: TableII,
    /// Table II as mean ± std over repeats.
    pub over_repeats: Vec<RowStats>,
    /// With repeats: how the spread of per-episode rates divides between layouts and repeats,
    /// per category and in total (absent with one repeat, and in reports written before it).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub spread: Vec<SpreadRow>,
    /// Episodes, in suite order.
    pub episodes: Vec<EpisodeResult>,
    /// Episodes that failed to run.
    pub failures: Vec<EpisodeFailure>,
    /// The fault table (absent when nothing was injected).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultRow>,
}

/// The prefix of a failure's error when the episode panicked.
pub const PANIC_PREFIX: &str = "panicked: ";

impl SuiteReport {
    /// Episodes that panicked.
    pub fn panics(&self) -> usize {
        self.failures.iter().filter(|f| f.error.starts_with(PANIC_PREFIX)).count()
    }

    /// The predictors' names, sorted, joined by commas.
    pub fn predictors(&self) -> String {
        distinct(self.episodes.iter().map(|e| e.predictor.as_str()))
    }

    /// The robot bodies its episodes ran on, sorted (`kinematic`, `mujoco`).
    pub fn backends(&self) -> String {
        distinct(self.episodes.iter().map(|e| e.backend.name()))
    }

    /// Whether every safe stop due (faulted data) came within the deadline.
    pub fn safe_stops_in_time(&self) -> bool {
        all_stops_in_time(&self.faults)
    }

    /// Builds the report of `suite` from its episodes (in any order).
    pub fn new(
        suite: &Suite,
        shard: Option<Shard>,
        mut episodes: Vec<EpisodeResult>,
        mut failures: Vec<EpisodeFailure>,
    ) -> Self {
        episodes.sort_by_key(|e| e.id.index);
        failures.sort_by_key(|f| f.id.index);
        Self::assemble(
            suite.name.clone(),
            suite.identity(),
            suite.repeats,
            suite.episodes().len(),
            shard,
            suite.tolerance,
            episodes,
            failures,
        )
    }

    /// A whole suite's report of `episodes` (in any order; their ids' `index` is the suite order)
    /// that ran by other means than [`super::run_suite`]: a report rebuilt by a tool, or made up
    /// by a test.
    pub fn of_episodes(
        suite: &str,
        suite_identity: &str,
        repeats: u32,
        tolerance: Tolerance,
        mut episodes: Vec<EpisodeResult>,
    ) -> Self {
        episodes.sort_by_key(|e| e.id.index);
        let total = episodes.len();
        Self::assemble(
            suite.into(),
            suite_identity.into(),
            repeats,
            total,
            None,
            tolerance,
            episodes,
            Vec::new(),
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble(
        suite: String,
        suite_identity: String,
        repeats: u32,
        episodes_total: usize,
        shard: Option<Shard>,
        tolerance: Tolerance,
        episodes: Vec<EpisodeResult>,
        failures: Vec<EpisodeFailure>,
    ) -> Self {
        let scores: Vec<EpisodeScore> = episodes.iter().map(|e| e.score.clone()).collect();
        let table = TableII::from_episodes(&scores);
        let per_repeat: Vec<TableII> = (0..repeats)
            .map(|r| {
                let s: Vec<EpisodeScore> =
                    episodes.iter().filter(|e| e.id.repeat == r).map(|e| e.score.clone()).collect();
                TableII::from_episodes(&s)
            })
            .collect();
        let over_repeats = table
            .rows
            .iter()
            .map(|row| {
                let rows: Vec<&Row> = per_repeat.iter().filter_map(|t| t.row(&row.name)).collect();
                let stat = |f: fn(&Row) -> f64| Stat::of(&rows.iter().map(|r| f(r)).collect::<Vec<_>>());
                RowStats {
                    name: row.name.clone(),
                    duration_min: stat(|r| r.duration_min),
                    distance_m: stat(|r| r.distance_m),
                    interventions: stat(|r| r.interventions as f64),
                    interventions_per_min: stat(|r| r.interventions_per_min),
                    autonomous_pct: stat(|r| r.autonomous_pct),
                }
            })
            .collect();
        let faults = fault_table(&episodes);
        let spread = if repeats > 1 { SpreadRow::of(&episodes) } else { Vec::new() };
        Self {
            format: REPORT_FORMAT.into(),
            version: REPORT_VERSION,
            suite,
            suite_identity,
            repeats,
            episodes_total,
            shard,
            tolerance,
            table,
            over_repeats,
            spread,
            episodes,
            failures,
            faults,
        }
    }

    /// Reads a report, refusing other formats and versions.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, e))?;
        let report: Self = serde_json::from_str(&text)
            .map_err(|e| BenchError::Parse { file: path.to_path_buf(), message: e.to_string() })?;
        if report.format != REPORT_FORMAT || report.version != REPORT_VERSION {
            return Err(BenchError::invalid(
                path,
                "format",
                format!("{} v{}", report.format, report.version),
                "an egonav-suite-report, version 1",
            ));
        }
        Ok(report)
    }

    /// The JSON text (pretty, with a final newline). Floats round-trip exactly through
    /// [`SuiteReport::read`] (serde_json's `float_roundtrip`), so merged shards are byte-identical.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Joins shard reports of one suite into the whole suite's report, identical to a report
    /// of an unsharded run.
    pub fn merge(parts: Vec<(PathBuf, Self)>) -> Result<Self> {
        let Some((first_path, first)) = parts.first() else {
            return Err(BenchError::invalid(
                Path::new("report merge"),
                "reports",
                "none".into(),
                "at least one",
            ));
        };
        let (first_path, first) = (first_path.clone(), first.clone());
        let mut episodes = Vec::new();
        let mut failures = Vec::new();
        let mut seen = vec![false; first.episodes_total];
        for (path, part) in parts {
            for (field, a, b) in [
                ("suite_identity", &part.suite_identity, &first.suite_identity),
                ("suite", &part.suite, &first.suite),
            ] {
                if a != b {
                    return Err(BenchError::invalid(
                        &path,
                        field,
                        a.clone(),
                        &format!("{b} as in {}", first_path.display()),
                    ));
                }
            }
            if part.repeats != first.repeats || part.episodes_total != first.episodes_total {
                return Err(BenchError::invalid(
                    &path,
                    "episodes_total",
                    part.episodes_total.to_string(),
                    "the same suite as the other reports",
                ));
            }
            let ids = part.episodes.iter().map(|e| &e.id).chain(part.failures.iter().map(|f| &f.id));
            for id in ids {
                match seen.get_mut(id.index) {
                    Some(s) if !*s => *s = true,
                    _ => {
                        return Err(BenchError::invalid(
                            &path,
                            "episodes",
                            id.label(),
                            "each episode in exactly one shard",
                        ));
                    }
                }
            }
            episodes.extend(part.episodes);
            failures.extend(part.failures);
        }
        if let Some(missing) = seen.iter().position(|s| !s) {
            return Err(BenchError::invalid(
                Path::new("report merge"),
                "episodes",
                format!("episode {missing} missing"),
                "every shard's report",
            ));
        }
        episodes.sort_by_key(|e| e.id.index);
        failures.sort_by_key(|f| f.id.index);
        Ok(Self::assemble(
            first.suite,
            first.suite_identity,
            first.repeats,
            first.episodes_total,
            None,
            first.tolerance,
            episodes,
            failures,
        ))
    }
}

/// Each name once, sorted, joined by ", ".
fn distinct<'a>(names: impl Iterator<Item = &'a str>) -> String {
    let mut names: Vec<&str> = names.collect();
    names.sort_unstable();
    names.dedup();
    names.join(", ")
}
