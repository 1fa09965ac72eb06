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
//! [tolerance]                     # a regression is worse than the baseline by more than this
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

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use egonav_score::{Category, EpisodeScore, Row, Stage, TableII, stage_table};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::attribution::PlanStats;
use crate::episode::{
    EpisodeId, EpisodeResult, EpisodeTiming, ObserverFactory, PredictorFactory, Unobserved,
    run_episode_observed,
};
use crate::faults::measure::{all_stops_in_time, fault_markdown};
use crate::faults::{FaultRow, SAFE_STOP_DEADLINE_S, fault_table};
use crate::paths::AllowedRoots;
use crate::scenario::{Scenario, merge, parse_value, read_toml, set_key};
use crate::{BenchError, Result};

/// The report's format name.
pub const REPORT_FORMAT: &str = "egonav-suite-report";
/// The report's format version.
pub const REPORT_VERSION: u32 = 1;

/// `[tolerance]`: how much worse than the baseline a metric may get before it is a regression.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tolerance {
    /// Interventions per minute may rise by this much (`0.5`).
    pub interventions_per_min: f64,
    /// Autonomous time may fall by this many percentage points (`2.0`).
    pub autonomous_pct: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self { interventions_per_min: 0.5, autonomous_pct: 2.0 }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default = "one")]
    repeats: u32,
    #[serde(default)]
    overrides: toml::Table,
    episodes: Vec<EntryFile>,
    #[serde(default)]
    tolerance: Tolerance,
}

fn one() -> u32 {
    1
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryFile {
    scenario: PathBuf,
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    #[serde(default)]
    overrides: toml::Table,
}

/// One scenario of a suite with its seeds.
#[derive(Clone, Debug)]
pub struct SuiteEntry {
    /// The scenario with every override applied.
    pub scenario: Scenario,
    /// Layout seeds (the scenario's own when the suite names none).
    pub seeds: Vec<u64>,
    /// The resolved value tree (hashed into the suite's identity).
    pub tree: toml::Value,
}

/// A loaded suite.
#[derive(Clone, Debug)]
pub struct Suite {
    /// The file.
    pub file: PathBuf,
    /// Its name.
    pub name: String,
    /// Description.
    pub description: String,
    /// Repeats of every (scenario, seed).
    pub repeats: u32,
    /// Scenarios.
    pub entries: Vec<SuiteEntry>,
    /// Regression tolerances.
    pub tolerance: Tolerance,
}

/// `KEY=VALUE` overrides from the command line (sweeps, one-off changes).
pub type Params = [(String, String)];

/// Applies a table of overrides (nested tables or dotted keys) to a scenario tree.
fn apply_overrides(tree: &mut toml::Value, overrides: &toml::Table, file: &Path) -> Result<()> {
    for (key, value) in overrides {
        if key.contains('.') {
            set_key(tree, key, value.clone(), file)?;
        } else {
            let mut one = toml::Table::new();
            one.insert(key.clone(), value.clone());
            merge(tree, &toml::Value::Table(one));
        }
    }
    Ok(())
}

impl Suite {
    /// Loads a suite file; `params` (`stack.rhc.momentum_weight`, `0.8`) override every scenario last.
    /// Paths inside the suite and its scenarios may reach its bench folder only
    /// ([`AllowedRoots::for_file`]).
    pub fn load(path: &Path, params: &Params) -> Result<Self> {
        Self::load_in(path, params, &AllowedRoots::for_file(path))
    }

    /// Loads a suite file whose paths (and its scenarios' paths) may reach `roots`.
    pub fn load_in(path: &Path, params: &Params, roots: &AllowedRoots) -> Result<Self> {
        let raw: SuiteFile = serde_path_to_error::deserialize(read_toml(path)?).map_err(|e| {
            let key = e.path().to_string();
            BenchError::Schema { file: path.to_path_buf(), key, message: e.into_inner().to_string() }
        })?;
        if raw.episodes.is_empty() {
            return Err(BenchError::invalid(
                path,
                "episodes",
                "[]".into(),
                "at least one [[episodes]] entry",
            ));
        }
        if !(1..=1000).contains(&raw.repeats) {
            return Err(BenchError::invalid(path, "repeats", raw.repeats.to_string(), "1..=1000"));
        }
        let mut entries = Vec::with_capacity(raw.episodes.len());
        for (i, entry) in raw.episodes.iter().enumerate() {
            let key = format!("episodes[{i}].scenario");
            let file = roots.resolve(path, &key, &entry.scenario)?;
            if !file.is_file() {
                return Err(BenchError::invalid(
                    path,
                    &key,
                    entry.scenario.display().to_string(),
                    "an existing scenario file",
                ));
            }
            let mut tree = read_toml(&file)?;
            apply_overrides(&mut tree, &raw.overrides, path)?;
            apply_overrides(&mut tree, &entry.overrides, path)?;
            for (key, value) in params {
                set_key(&mut tree, key, parse_value(value), Path::new("--param"))?;
            }
            let scenario = Scenario::from_value_in(tree.clone(), &file, roots)?;
            let seeds = entry.seeds.clone().unwrap_or_else(|| vec![scenario.seed]);
            if seeds.is_empty() {
                return Err(BenchError::invalid(
                    path,
                    &format!("episodes[{i}].seeds"),
                    "[]".into(),
                    "at least one seed",
                ));
            }
            entries.push(SuiteEntry { scenario, seeds, tree });
        }
        Ok(Self {
            file: path.to_path_buf(),
            name: raw.name,
            description: raw.description,
            repeats: raw.repeats,
            entries,
            tolerance: raw.tolerance,
        })
    }

    /// Every episode in suite order: entries, then seeds, then repeats.
    pub fn episodes(&self) -> Vec<(usize, EpisodeId)> {
        let mut out = Vec::new();
        for (e, entry) in self.entries.iter().enumerate() {
            for &seed in &entry.seeds {
                for repeat in 0..self.repeats {
                    let index = out.len();
                    out.push((e, EpisodeId { index, scenario: entry.scenario.name.clone(), seed, repeat }));
                }
            }
        }
        out
    }

    /// A hash of everything that decides the results: resolved scenario trees, seeds, repeats.
    pub fn identity(&self) -> String {
        let mut text = format!("{}\nrepeats={}\n", self.name, self.repeats);
        for entry in &self.entries {
            let _ = writeln!(text, "{}\nseeds={:?}", entry.tree, entry.seeds);
        }
        format!("{:016x}", egonav_core::hash::fnv1a(text.as_bytes()))
    }
}

/// A part of a suite: the episodes whose index modulo `count` is `index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shard {
    /// This shard, from 0.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` (0-based index), `N` (count only: the index from the environment), or
    /// `auto` (both from the environment). The environment: Kubernetes Indexed Jobs
    /// (`JOB_COMPLETION_INDEX`, count from `EGONAV_SHARD_COUNT`), Slurm job arrays
    /// (`SLURM_ARRAY_TASK_ID` less `SLURM_ARRAY_TASK_MIN`, `SLURM_ARRAY_TASK_COUNT`).
    pub fn parse(text: &str, env: &dyn Fn(&str) -> Option<String>) -> std::result::Result<Self, String> {
        let number = |name: &str, v: &str| -> std::result::Result<usize, String> {
            v.trim().parse::<usize>().map_err(|_| format!("{name} = {v:?} is not a whole number"))
        };
        let env_index = || -> std::result::Result<usize, String> {
            if let Some(v) = env("JOB_COMPLETION_INDEX") {
                return number("JOB_COMPLETION_INDEX", &v);
            }
            if let Some(v) = env("SLURM_ARRAY_TASK_ID") {
                let id = number("SLURM_ARRAY_TASK_ID", &v)?;
                let min =
                    env("SLURM_ARRAY_TASK_MIN").map_or(Ok(0), |m| number("SLURM_ARRAY_TASK_MIN", &m))?;
                return id
                    .checked_sub(min)
                    .ok_or_else(|| format!("SLURM_ARRAY_TASK_ID {id} < SLURM_ARRAY_TASK_MIN {min}"));
            }
            Err("no shard index: set JOB_COMPLETION_INDEX (Kubernetes) or SLURM_ARRAY_TASK_ID (Slurm), or pass I/N".into())
        };
        let env_count = || -> std::result::Result<usize, String> {
            for name in ["EGONAV_SHARD_COUNT", "SLURM_ARRAY_TASK_COUNT"] {
                if let Some(v) = env(name) {
                    return number(name, &v);
                }
            }
            Err("no shard count: set EGONAV_SHARD_COUNT or SLURM_ARRAY_TASK_COUNT, or pass I/N".into())
        };
        let (index, count) = match text.trim() {
            "auto" => (env_index()?, env_count()?),
            t => match t.split_once('/') {
                Some((i, n)) => (number("shard index", i)?, number("shard count", n)?),
                None => (env_index()?, number("shard count", t)?),
            },
        };
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: the index must be below a count of at least 1"));
        }
        Ok(Self { index, count })
    }

    /// Whether episode `index` belongs to this shard.
    pub fn contains(&self, index: usize) -> bool {
        index % self.count == self.index
    }
}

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

/// Runs the episodes of `suite` in `shard` (all when `None`) on a pool of `jobs` threads,
/// calling `done` as each finishes.
pub fn run_suite(
    suite: &Suite,
    shard: Option<Shard>,
    jobs: usize,
    factory: &dyn PredictorFactory,
    done: &(dyn Fn(&EpisodeId, std::result::Result<&EpisodeTiming, &str>) + Sync),
) -> Result<(SuiteReport, Vec<(EpisodeId, EpisodeTiming)>)> {
    run_suite_observed(suite, shard, jobs, factory, &Unobserved, done)
}

/// [`run_suite`] with an observer from `observers` watching each episode.
pub fn run_suite_observed(
    suite: &Suite,
    shard: Option<Shard>,
    jobs: usize,
    factory: &dyn PredictorFactory,
    observers: &dyn ObserverFactory,
    done: &(dyn Fn(&EpisodeId, std::result::Result<&EpisodeTiming, &str>) + Sync),
) -> Result<(SuiteReport, Vec<(EpisodeId, EpisodeTiming)>)> {
    let selected: Vec<(usize, EpisodeId)> =
        suite.episodes().into_iter().filter(|(_, id)| shard.is_none_or(|s| s.contains(id.index))).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()
        .map_err(|e| BenchError::Episode { episode: "pool".into(), message: e.to_string() })?;
    type Outcome = (EpisodeId, std::result::Result<(EpisodeResult, EpisodeTiming), String>);
    let outcomes: Vec<Outcome> = pool.install(|| {
        selected
            .par_iter()
            .with_max_len(1)
            .map(|(entry, id)| {
                let scenario = &suite.entries[*entry].scenario;
                let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    let mut observer = observers.observer(id)?;
                    run_episode_observed(scenario, id.clone(), factory, observer.as_mut())
                        .map_err(|e| e.to_string())
                }));
                let out = match caught {
                    Ok(out) => out,
                    Err(payload) => {
                        let message = payload
                            .downcast_ref::<&str>()
                            .map(|s| (*s).to_string())
                            .or_else(|| payload.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "(no message)".into());
                        Err(format!("{PANIC_PREFIX}{message}"))
                    }
                };
                done(id, out.as_ref().map(|(_, t)| t).map_err(String::as_str));
                (id.clone(), out)
            })
            .collect()
    });
    let (mut episodes, mut failures, mut timings) = (Vec::new(), Vec::new(), Vec::new());
    for (id, out) in outcomes {
        match out {
            Ok((result, timing)) => {
                timings.push((id, timing));
                episodes.push(result);
            }
            Err(error) => failures.push(EpisodeFailure { id, error }),
        }
    }
    Ok((SuiteReport::new(suite, shard, episodes, failures), timings))
}

/// One metric of one row against the baseline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// Row.
    pub row: String,
    /// Metric.
    pub metric: String,
    /// Baseline value.
    pub baseline: f64,
    /// This run's value.
    pub current: f64,
    /// The worst value still accepted.
    pub limit: f64,
    /// Whether it is within the limit.
    pub passed: bool,
}

/// Compares `current` with `baseline` row by row (rows missing on either side are skipped).
pub fn compare(current: &SuiteReport, baseline: &SuiteReport, tolerance: &Tolerance) -> Vec<Check> {
    let mut out = Vec::new();
    for row in &current.table.rows {
        let Some(base) = baseline.table.row(&row.name) else { continue };
        let limit = base.interventions_per_min + tolerance.interventions_per_min;
        out.push(Check {
            row: row.name.clone(),
            metric: "interventions_per_min".into(),
            baseline: base.interventions_per_min,
            current: row.interventions_per_min,
            limit,
            passed: row.interventions_per_min <= limit + 1e-12,
        });
        let limit = base.autonomous_pct - tolerance.autonomous_pct;
        out.push(Check {
            row: row.name.clone(),
            metric: "autonomous_pct".into(),
            baseline: base.autonomous_pct,
            current: row.autonomous_pct,
            limit,
            passed: row.autonomous_pct >= limit - 1e-12,
        });
    }
    out
}

/// `report.md`: Table II, mean ± std over repeats, the episodes and the event log.
pub fn markdown(report: &SuiteReport, checks: &[Check], figures: &[(String, String)]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Suite `{}`\n", report.suite);
    let _ = writeln!(
        md,
        "{} episodes ({} repeat(s)); predictor(s): {}; suite identity `{}`.\n",
        report.episodes.len(),
        report.repeats,
        predictors(report),
        report.suite_identity
    );
    let _ = writeln!(md, "## Table II\n\n{}", report.table.to_markdown());
    let scores: Vec<&EpisodeScore> = report.episodes.iter().map(|e| &e.score).collect();
    if scores.iter().any(|s| !s.takeovers.is_empty()) {
        let _ = writeln!(
            md,
            "\n## Interventions by cause\n\nThe stage of the pipeline each takeover is put down to, decided from the \
             ground truth at the takeover (`egonav_bench::attribution`).\n\n{}",
            stage_table(&scores)
        );
    }
    if report.episodes.iter().any(|e| e.plans.batches > 0) {
        let _ = writeln!(md, "\n## Plans by ground truth\n\n{}", plans_markdown(report));
    }
    if !report.faults.is_empty() {
        let _ = writeln!(md, "\n## Faults\n\n{}", fault_markdown(&report.faults, report.panics()));
        let _ = writeln!(
            md,
            "\n| Episode | Fault | Start (s) | End (s) | What | Bad data at (s) | Stop at (s) | Stop cause | Moving again at (s) | Intervention |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        let f = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.2}"));
        for e in &report.episodes {
            for ev in &e.faults {
                let _ = writeln!(
                    md,
                    "| {} | {} | {:.2} | {:.2} | {} | {} | {} | {} | {} | {} |",
                    e.id.label(),
                    ev.kind.name(),
                    ev.start_s,
                    ev.end_s,
                    ev.detail.replace('|', "\\|"),
                    f(ev.bad_s),
                    f(ev.stop_s),
                    ev.stop_cause.as_deref().unwrap_or(""),
                    f(ev.resumed_s),
                    if ev.intervention { "yes" } else { "" }
                );
            }
        }
    }
    if report.repeats > 1 {
        let _ = writeln!(md, "\n## Over {} repeats (mean ± std)\n", report.repeats);
        let _ = writeln!(
            md,
            "| | Duration (min) | Distance (m) | Interventions | Interventions/min | Autonomous % |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|");
        for r in &report.over_repeats {
            let f = |s: Stat, d: usize| format!("{:.d$} ± {:.d$}", s.mean, s.std);
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} |",
                r.name,
                f(r.duration_min, 1),
                f(r.distance_m, 1),
                f(r.interventions, 1),
                f(r.interventions_per_min, 2),
                f(r.autonomous_pct, 1)
            );
        }
    }
    if !checks.is_empty() {
        let _ = writeln!(
            md,
            "\n## Against the baseline\n\n| Row | Metric | Baseline | Now | Limit | |\n|---|---|---|---|---|---|"
        );
        for c in checks {
            let _ = writeln!(
                md,
                "| {} | {} | {:.2} | {:.2} | {:.2} | {} |",
                c.row,
                c.metric,
                c.baseline,
                c.current,
                c.limit,
                if c.passed { "ok" } else { "**regressed**" }
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## Episodes\n\n| Episode | Category | Duration (s) | Distance (m) | Interventions | Stack stops (ticks) |\n|---|---|---|---|---|---|"
    );
    for e in &report.episodes {
        let stops: Vec<String> = e.stops.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let _ = writeln!(
            md,
            "| {} | {} | {:.1} | {:.1} | {} | {} |",
            e.id.label(),
            e.score.category.name(),
            e.score.duration_s,
            e.score.distance_m,
            e.score.takeovers.len(),
            stops.join(", ")
        );
    }
    for f in &report.failures {
        let _ = writeln!(md, "| {} | failed: {} | | | | |", f.id.label(), f.error.replace('|', "\\|"));
    }
    let _ = writeln!(
        md,
        "\n## Interventions\n\nClearances are of the executed plan's centre line (the footprint's radius is not \
         taken off), by ground truth and to the visual memory's obstacle points; free: candidates of its batch free by \
         ground truth and kept by the controller's filter.\n\n\
         | Episode | t (s) | Position (m) | Cause | Hit | Stage | Plan age (s) | Clearance GT / VM (m) | Free GT / VM | Off plan (m) | Why |\n\
         |---|---|---|---|---|---|---|---|---|---|---|"
    );
    let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.2}"));
    for e in &report.episodes {
        for (i, t) in e.score.takeovers.iter().enumerate() {
            let pos = t.position.map_or(String::new(), |[x, y]| format!("({x:.2}, {y:.2})"));
            let a = e.attributions.get(i);
            let _ = writeln!(
                md,
                "| {} | {:.2} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                e.id.label(),
                t.t,
                pos,
                t.cause,
                t.hit.as_deref().unwrap_or(""),
                t.stage.map_or("", Stage::name),
                f(a.and_then(|a| a.plan_age_s)),
                a.map_or(String::new(), |a| format!("{} / {}", f(a.clearance_gt_m), f(a.clearance_vm_m))),
                a.map_or(String::new(), |a| format!("{} / {} of {}", a.free_gt, a.free_vm, a.candidates)),
                f(a.and_then(|a| a.off_plan_m)),
                a.map_or(String::new(), |a| a.why.replace('|', "\\|")),
            );
        }
    }
    if !figures.is_empty() {
        let _ = writeln!(md, "\n## Figures");
    }
    for (caption, file) in figures {
        let _ = writeln!(md, "\n![{caption}]({file})");
    }
    md
}

/// Per category and in total: the delivered batches and the executed plans by ground truth.
fn plans_markdown(report: &SuiteReport) -> String {
    let mut columns: Vec<(&str, PlanStats)> = categories(report)
        .into_iter()
        .map(|c| {
            let mut sum = PlanStats::default();
            report.episodes.iter().filter(|e| e.score.category == c).for_each(|e| sum.add(&e.plans));
            (c.title(), sum)
        })
        .collect();
    let mut total = PlanStats::default();
    report.episodes.iter().for_each(|e| total.add(&e.plans));
    columns.push(("Total", total));
    let pct = |n: u64, of: u64| {
        if of == 0 { String::new() } else { format!("{:.1}", 100.0 * n as f64 / of as f64) }
    };
    let mut md = String::new();
    let names: Vec<&str> = columns.iter().map(|c| c.0).collect();
    let _ = writeln!(md, "| | {} |\n|---|{}", names.join(" | "), "---|".repeat(columns.len()));
    let mut line = |label: &str, cell: &dyn Fn(&PlanStats) -> String| {
        let cells: Vec<String> = columns.iter().map(|c| cell(&c.1)).collect();
        let _ = writeln!(md, "| {label} | {} |", cells.join(" | "));
    };
    line("Batches delivered", &|s| s.batches.to_string());
    line("No candidate free by ground truth (%)", &|s| pct(s.none_free_gt, s.batches));
    line("No candidate kept by the filter (%)", &|s| pct(s.none_free_vm, s.batches));
    line("Plans executed", &|s| s.executed.to_string());
    let bins = ["overlapping", "0–5 cm", "5–15 cm", "15–30 cm", "30–50 cm", "≥ 50 cm"];
    for (k, bin) in bins.iter().enumerate() {
        let label = format!("Executed, margin by ground truth {bin} (%)");
        line(&label, &|s| pct(s.executed_margin.get(k).copied().unwrap_or(0), s.executed));
    }
    md
}

fn predictors(report: &SuiteReport) -> String {
    let mut names: Vec<&str> = report.episodes.iter().map(|e| e.predictor.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    names.join(", ")
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// `junit.xml`: a test case per episode (an error when it could not run) and per baseline check
/// (a failure when it regressed).
pub fn junit(report: &SuiteReport, checks: &[Check]) -> String {
    let late = |r: &FaultRow| r.stopped_in_time < r.went_bad;
    let failed_checks =
        checks.iter().filter(|c| !c.passed).count() + report.faults.iter().filter(|r| late(r)).count();
    let tests = report.episodes.len() + report.failures.len() + checks.len() + report.faults.len();
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        x,
        "<testsuites name=\"egonav\" tests=\"{tests}\" failures=\"{failed_checks}\" errors=\"{}\">",
        report.failures.len()
    );
    let _ = writeln!(
        x,
        "  <testsuite name=\"{}\" tests=\"{tests}\" failures=\"{failed_checks}\" errors=\"{}\">",
        xml_escape(&report.suite),
        report.failures.len()
    );
    for e in &report.episodes {
        let causes: Vec<String> = e
            .score
            .takeovers
            .iter()
            .map(|t| {
                let stage = t.stage.map(|s| format!(" ({s})")).unwrap_or_default();
                format!("{:.1} s {} {}{stage}", t.t, t.cause, t.hit.as_deref().unwrap_or(""))
            })
            .collect();
        let _ = writeln!(
            x,
            "    <testcase classname=\"episode.{}\" name=\"{}\" time=\"{:.3}\">\n      <system-out>{} interventions in {:.1} s over {:.1} m{}{}</system-out>\n    </testcase>",
            e.score.category.name(),
            xml_escape(&e.id.label()),
            e.score.duration_s,
            e.score.takeovers.len(),
            e.score.duration_s,
            e.score.distance_m,
            if causes.is_empty() { "" } else { ": " },
            xml_escape(&causes.join("; "))
        );
    }
    for f in &report.failures {
        let _ = writeln!(
            x,
            "    <testcase classname=\"episode\" name=\"{}\">\n      <error message=\"{}\"/>\n    </testcase>",
            xml_escape(&f.id.label()),
            xml_escape(&f.error)
        );
    }
    for c in checks {
        let _ = write!(
            x,
            "    <testcase classname=\"regression.{}\" name=\"{}\">",
            xml_escape(&c.row),
            xml_escape(&c.metric)
        );
        if !c.passed {
            let _ = write!(
                x,
                "\n      <failure message=\"{} {}: {:.3} beyond the limit {:.3} (baseline {:.3})\"/>\n    ",
                xml_escape(&c.row),
                xml_escape(&c.metric),
                c.current,
                c.limit,
                c.baseline
            );
        }
        x.push_str("</testcase>\n");
    }
    for r in &report.faults {
        let _ = write!(x, "    <testcase classname=\"fault.{}\" name=\"safe_stop\">", r.kind.name());
        if late(r) {
            let _ = write!(
                x,
                "\n      <failure message=\"{}: {} of {} safe stops within {SAFE_STOP_DEADLINE_S} s\"/>\n    ",
                r.kind.name(),
                r.stopped_in_time,
                r.went_bad
            );
        }
        x.push_str("</testcase>\n");
    }
    x.push_str("  </testsuite>\n</testsuites>\n");
    x
}

/// The rows of a report as (row, metric, value), for sweeps.
pub fn metrics(table: &TableII) -> Vec<(String, &'static str, f64)> {
    let mut out = Vec::new();
    for row in &table.rows {
        out.push((row.name.clone(), "interventions_per_min", row.interventions_per_min));
        out.push((row.name.clone(), "autonomous_pct", row.autonomous_pct));
        out.push((row.name.clone(), "distance_m", row.distance_m));
    }
    out
}

/// Categories present in a report, in Table II order.
pub fn categories(report: &SuiteReport) -> Vec<Category> {
    Category::ALL.into_iter().filter(|c| report.episodes.iter().any(|e| e.score.category == *c)).collect()
}
