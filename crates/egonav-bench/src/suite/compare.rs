//! The paired comparison of two reports of one suite (`egonav report compare`, `egonav suite
//! --baseline`).
//!
//! Episodes are matched by scenario, seed and repeat (the k-th occurrence of a key with the
//! k-th, should a suite list a scenario twice); reports of different suites, a shard's partial
//! report, or reports whose episode sets differ are refused, naming what differs. Per category and
//! in total, the change `new − base` of interventions per minute and of autonomous time comes with
//! its paired 95% interval (`egonav_score::stats::paired_rate_intervals`: the same episodes of both
//! runs resampled together) and a [`Verdict`]. A change *fails* the check when it is a
//! significant regression larger than the suite's [`Tolerance`], the smallest change that matters.
//! Different suite identities (a `--param`, another model) are allowed: that is what one
//! compares.
//!
//! Why paired: a hard layout is hard for both runs, so the per-episode differences vary far less
//! than the rates themselves; on `ci.toml`'s five 30 s episodes one intervention more is
//! +0.4/min on the total, which only a paired interval can tell from noise.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

use egonav_score::stats::{LEVEL, paired_rate_intervals};
use egonav_score::{Category, EpisodeScore, TableII, row_stream};
use serde::{Deserialize, Serialize};

use super::{SuiteReport, Tolerance};
use crate::episode::{EpisodeId, EpisodeResult};
use crate::{BenchError, Result};

/// The comparison's format name (`compare.json`).
pub const COMPARISON_FORMAT: &str = "egonav-suite-comparison";
/// The comparison's format version.
pub const COMPARISON_VERSION: u32 = 1;
/// How many of the most changed episodes a comparison names.
pub const MOST_CHANGED: usize = 10;

/// What a change amounts to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The paired interval lies wholly on the worse side of 0.
    Regressed,
    /// The paired interval lies wholly on the better side of 0.
    Improved,
    /// The paired interval holds 0.
    NoSignificantChange,
    /// Fewer than two matched episodes: no interval, no verdict.
    TooFewEpisodes,
}

impl Verdict {
    /// As written in reports.
    pub fn text(self) -> &'static str {
        match self {
            Self::Regressed => "regressed",
            Self::Improved => "improved",
            Self::NoSignificantChange => "no significant change",
            Self::TooFewEpisodes => "too few episodes",
        }
    }
}

/// One metric of one row: both runs' values, the change and its paired interval.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Difference {
    /// The base's value over the matched episodes.
    pub base: f64,
    /// The new run's value over the matched episodes.
    pub new: f64,
    /// `new − base`.
    pub change: f64,
    /// The paired 95% interval of the change (none with fewer than two matched episodes).
    pub interval: Option<[f64; 2]>,
    /// What it amounts to, by `interval`.
    pub verdict: Verdict,
    /// The paired interval the check reads, at [`Comparison::check_level`] (wider: one run
    /// checks many metrics).
    pub check_interval: Option<[f64; 2]>,
    /// A regression significant at the check's level and larger than the tolerance: the check
    /// fails.
    pub fails: bool,
}

/// What an interval of a change says; `higher_is_worse` for interventions per minute, autonomous
/// time is the other way round.
pub fn verdict(interval: Option<[f64; 2]>, higher_is_worse: bool) -> Verdict {
    let Some([lo, hi]) = interval else { return Verdict::TooFewEpisodes };
    let (worse_lo, worse_hi) = if higher_is_worse { (lo, hi) } else { (-hi, -lo) };
    if worse_lo > 0.0 {
        Verdict::Regressed
    } else if worse_hi < 0.0 {
        Verdict::Improved
    } else {
        Verdict::NoSignificantChange
    }
}

impl Difference {
    /// The change from `base` to `new` with its 95% interval and the check's wider one.
    fn new(
        (base, new): (f64, f64),
        interval: Option<[f64; 2]>,
        check_interval: Option<[f64; 2]>,
        higher_is_worse: bool,
        tolerance: f64,
    ) -> Self {
        let change = new - base;
        let worse = if higher_is_worse { change } else { -change };
        let fails = verdict(check_interval, higher_is_worse) == Verdict::Regressed && worse > tolerance;
        Self {
            base,
            new,
            change,
            interval,
            verdict: verdict(interval, higher_is_worse),
            check_interval,
            fails,
        }
    }

    /// Worse by more than `tolerance`, whatever the interval says.
    fn beyond(&self, tolerance: f64, higher_is_worse: bool) -> bool {
        (if higher_is_worse { self.change } else { -self.change }) > tolerance
    }
}

/// One row (a category or the total).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowComparison {
    /// `static`, …, or `total`.
    pub name: String,
    /// Matched episodes in it.
    pub episodes: usize,
    /// Interventions per minute.
    pub interventions_per_min: Difference,
    /// Autonomous time, %.
    pub autonomous_pct: Difference,
}

/// An episode whose intervention count changed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeChange {
    /// `scenario/seedS/repeatR`.
    pub episode: String,
    /// Its category.
    pub category: Category,
    /// Interventions in the base.
    pub base_interventions: usize,
    /// Interventions in the new run.
    pub new_interventions: usize,
    /// Its map beside the base's report (`maps/….png`), when it is there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_map: Option<String>,
    /// Its map beside the new report, when it is there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub new_map: Option<String>,
}

/// `compare.json`: two reports of one suite, episode by episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    /// [`COMPARISON_FORMAT`].
    pub format: String,
    /// [`COMPARISON_VERSION`].
    pub version: u32,
    /// The suite.
    pub suite: String,
    /// The base's report file, as given.
    pub base_report: String,
    /// The new report file, as given.
    pub new_report: String,
    /// The base's suite identity.
    pub base_identity: String,
    /// The new run's suite identity (differs when scenario settings differ).
    pub new_identity: String,
    /// The base's predictor(s).
    pub base_predictors: String,
    /// The new run's predictor(s).
    pub new_predictors: String,
    /// The tolerance the check used (the new run's suite's).
    pub tolerance: Tolerance,
    /// The confidence level of the intervals the check reads: 1 − 5% / m for the m metrics
    /// compared (Bonferroni), so that a run of an unchanged stack fails with a chance of at most
    /// 2.5% however many rows the suite has; the verdicts read the 95% intervals.
    pub check_level: f64,
    /// Episodes compared.
    pub matched: usize,
    /// Episodes that failed to run in either report, left out.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub not_compared: Vec<String>,
    /// Per category (in Table II's order), then `total`.
    pub rows: Vec<RowComparison>,
    /// The episodes whose intervention count changed most (at most [`MOST_CHANGED`]), rises
    /// before falls of the same size.
    pub changed: Vec<EpisodeChange>,
}

/// One side of a comparison: a report and the file it is (or will be) in, for errors and for
/// finding its maps.
#[derive(Clone, Copy, Debug)]
pub struct Side<'a> {
    /// The report file.
    pub path: &'a Path,
    /// The report.
    pub report: &'a SuiteReport,
}

type Key = (String, u64, u32, usize);

/// Successful and failed episodes by (scenario, seed, repeat, occurrence in suite order).
fn keyed(report: &SuiteReport) -> (BTreeMap<Key, &EpisodeResult>, BTreeMap<Key, String>) {
    let mut all: Vec<(&EpisodeId, Option<&EpisodeResult>)> =
        report.episodes.iter().map(|e| (&e.id, Some(e))).collect();
    all.extend(report.failures.iter().map(|f| (&f.id, None)));
    all.sort_by_key(|(id, _)| id.index);
    let mut seen: BTreeMap<(&str, u64, u32), usize> = BTreeMap::new();
    let (mut ok, mut failed) = (BTreeMap::new(), BTreeMap::new());
    for (id, episode) in all {
        let n = seen.entry((id.scenario.as_str(), id.seed, id.repeat)).or_insert(0);
        let key = (id.scenario.clone(), id.seed, id.repeat, *n);
        *n += 1;
        match episode {
            Some(e) => {
                ok.insert(key, e);
            }
            None => {
                failed.insert(key, id.label());
            }
        }
    }
    (ok, failed)
}

fn label(k: &Key) -> String {
    let occurrence = if k.3 > 0 { format!(" (occurrence {})", k.3 + 1) } else { String::new() };
    format!("{}/seed{}/repeat{}{occurrence}", k.0, k.1, k.2)
}

fn listed(keys: &[&Key]) -> String {
    let shown: Vec<String> = keys.iter().take(5).map(|k| label(k)).collect();
    let more = keys.len().saturating_sub(5);
    if more > 0 { format!("{} and {more} more", shown.join(", ")) } else { shown.join(", ") }
}

/// Whether `map` (relative to the report's folder) is there beside `report`.
fn map_beside(report: &Path, map: &str) -> Option<String> {
    let dir = report.parent().unwrap_or(Path::new(""));
    dir.join(map).is_file().then(|| map.to_string())
}

/// Compares `new` with `base`, episode by episode; `tolerance` decides which significant
/// regressions fail. Refuses reports of different suites, shard reports and different episode
/// sets, naming the file, the field and what differs.
pub fn compare(base: Side<'_>, new: Side<'_>, tolerance: &Tolerance) -> Result<Comparison> {
    for side in [&base, &new] {
        if let Some(s) = side.report.shard {
            return Err(BenchError::invalid(
                side.path,
                "shard",
                format!("{}/{}", s.index, s.count),
                "a whole suite's report (join the shards with `egonav report merge` first)",
            ));
        }
    }
    if new.report.suite != base.report.suite {
        return Err(BenchError::invalid(
            new.path,
            "suite",
            format!("{:?}", new.report.suite),
            &format!("{:?} as in {} (reports of one suite)", base.report.suite, base.path.display()),
        ));
    }
    let (base_ok, base_failed) = keyed(base.report);
    let (new_ok, new_failed) = keyed(new.report);
    let base_keys: Vec<&Key> = base_ok.keys().chain(base_failed.keys()).collect();
    let new_keys: Vec<&Key> = new_ok.keys().chain(new_failed.keys()).collect();
    let in_base = |k: &Key| base_ok.contains_key(k) || base_failed.contains_key(k);
    let in_new = |k: &Key| new_ok.contains_key(k) || new_failed.contains_key(k);
    let only_new: Vec<&Key> = new_keys.iter().copied().filter(|k| !in_base(k)).collect();
    let only_base: Vec<&Key> = base_keys.iter().copied().filter(|k| !in_new(k)).collect();
    if !only_new.is_empty() || !only_base.is_empty() {
        let mut what = Vec::new();
        if !only_new.is_empty() {
            what.push(format!("{} only here: {}", only_new.len(), listed(&only_new)));
        }
        if !only_base.is_empty() {
            what.push(format!("{} only in the base: {}", only_base.len(), listed(&only_base)));
        }
        return Err(BenchError::invalid(
            new.path,
            "episodes",
            what.join("; "),
            &format!("the episodes of {} (same scenarios, seeds and repeats)", base.path.display()),
        ));
    }
    let mut pairs: Vec<(&EpisodeResult, &EpisodeResult)> = Vec::new();
    for (k, b) in &base_ok {
        let Some(n) = new_ok.get(k) else { continue };
        if b.score.category != n.score.category {
            return Err(BenchError::invalid(
                new.path,
                &format!("episodes[{}].score.category", n.id.index),
                n.score.category.name().into(),
                &format!("{} as in {} ({})", b.score.category.name(), base.path.display(), label(k)),
            ));
        }
        pairs.push((b, n));
    }
    // Suite order of the new run, whatever the keys' order.
    pairs.sort_by_key(|(_, n)| n.id.index);
    let mut not_compared: Vec<String> = base_failed.values().chain(new_failed.values()).cloned().collect();
    not_compared.sort();
    not_compared.dedup();

    let base_scores: Vec<&EpisodeScore> = pairs.iter().map(|p| &p.0.score).collect();
    let new_scores: Vec<&EpisodeScore> = pairs.iter().map(|p| &p.1.score).collect();
    let (base_table, new_table) = (TableII::from_scores(&base_scores), TableII::from_scores(&new_scores));
    let check_level = 1.0 - (1.0 - LEVEL) / (2 * base_table.rows.len()) as f64;
    let mut rows = Vec::new();
    for (b, n) in base_table.rows.iter().zip(&new_table.rows) {
        let in_row: Vec<(&EpisodeScore, &EpisodeScore)> = pairs
            .iter()
            .filter(|(e, _)| b.name == "total" || e.score.category.name() == b.name)
            .map(|(e, f)| (&e.score, &f.score))
            .collect();
        let ci = paired_rate_intervals(&in_row, row_stream(&b.name), LEVEL);
        let check = paired_rate_intervals(&in_row, row_stream(&b.name), check_level);
        let interventions_per_min = Difference::new(
            (b.interventions_per_min, n.interventions_per_min),
            ci.map(|c| c.interventions_per_min),
            check.map(|c| c.interventions_per_min),
            true,
            tolerance.interventions_per_min,
        );
        let autonomous_pct = Difference::new(
            (b.autonomous_pct, n.autonomous_pct),
            ci.map(|c| c.autonomous_pct),
            check.map(|c| c.autonomous_pct),
            false,
            tolerance.autonomous_pct,
        );
        rows.push(RowComparison {
            name: b.name.clone(),
            episodes: in_row.len(),
            interventions_per_min,
            autonomous_pct,
        });
    }
    let mut changed: Vec<(i64, usize, EpisodeChange)> = pairs
        .iter()
        .filter(|(b, n)| b.score.takeovers.len() != n.score.takeovers.len())
        .map(|(b, n)| {
            let map = n.id.map_file();
            let (bn, nn) = (b.score.takeovers.len(), n.score.takeovers.len());
            let change = EpisodeChange {
                episode: n.id.label(),
                category: n.score.category,
                base_interventions: bn,
                new_interventions: nn,
                base_map: map_beside(base.path, &b.id.map_file()),
                new_map: map_beside(new.path, &map),
            };
            (nn as i64 - bn as i64, n.id.index, change)
        })
        .collect();
    changed.sort_by_key(|(d, index, _)| (std::cmp::Reverse(d.abs()), std::cmp::Reverse(*d), *index));
    Ok(Comparison {
        format: COMPARISON_FORMAT.into(),
        version: COMPARISON_VERSION,
        suite: new.report.suite.clone(),
        base_report: base.path.display().to_string(),
        new_report: new.path.display().to_string(),
        base_identity: base.report.suite_identity.clone(),
        new_identity: new.report.suite_identity.clone(),
        base_predictors: base.report.predictors(),
        new_predictors: new.report.predictors(),
        tolerance: *tolerance,
        check_level,
        matched: pairs.len(),
        not_compared,
        rows,
        changed: changed.into_iter().take(MOST_CHANGED).map(|(_, _, c)| c).collect(),
    })
}

/// Reads two `report.json` files and compares them ([`compare`]) with the new report's
/// tolerance.
pub fn compare_files(base: &Path, new: &Path) -> Result<Comparison> {
    let (b, n) = (SuiteReport::read(base)?, SuiteReport::read(new)?);
    compare(Side { path: base, report: &b }, Side { path: new, report: &n }, &n.tolerance)
}

/// Where a comparison's Markdown links the two reports' maps: each report's folder as seen from
/// the folder the Markdown is in (`""` for the same folder).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MapLinks {
    /// The base report's folder, with a trailing `/` (or empty).
    pub base: String,
    /// The new report's folder, likewise.
    pub new: String,
}

impl MapLinks {
    /// The links from a Markdown file in `dir` to the maps beside the reports `base` and `new`
    /// (relative where both resolve, else the reports' folders as given).
    pub fn from_dir(dir: &Path, base: &Path, new: &Path) -> Self {
        let folder = |report: &Path| {
            let parent = report.parent().unwrap_or(Path::new(""));
            let link = relative(dir, parent).unwrap_or_else(|| parent.to_path_buf());
            let s = link.to_string_lossy().replace('\\', "/");
            if s.is_empty() || s == "." { String::new() } else { format!("{}/", s.trim_end_matches('/')) }
        };
        Self { base: folder(base), new: folder(new) }
    }
}

/// `to` relative to `from` (both folders), once both are made absolute and canonical.
fn relative(from: &Path, to: &Path) -> Option<PathBuf> {
    let canon = |p: &Path| {
        let p = if p.as_os_str().is_empty() { Path::new(".") } else { p };
        p.canonicalize().ok()
    };
    let (from, to) = (canon(from)?, canon(to)?);
    let (f, t): (Vec<Component<'_>>, Vec<Component<'_>>) =
        (from.components().collect(), to.components().collect());
    let common = f.iter().zip(&t).take_while(|(a, b)| a == b).count();
    let mut out = PathBuf::new();
    for _ in common..f.len() {
        out.push("..");
    }
    for c in &t[common..] {
        out.push(c.as_os_str());
    }
    Some(out)
}

fn signed(v: f64, d: usize) -> String {
    let s = format!("{v:+.d$}");
    // No "-0.00": a change that rounds to nothing reads as nothing.
    if s.trim_start_matches(['+', '-']).chars().all(|c| c == '0' || c == '.') {
        format!("{:.d$}", 0.0)
    } else {
        s
    }
}

impl Comparison {
    /// Whether no metric failed the check.
    pub fn passed(&self) -> bool {
        self.failures().next().is_none()
    }

    /// The failing metrics: (row, metric, difference).
    pub fn failures(&self) -> impl Iterator<Item = (&str, &'static str, &Difference)> {
        self.metrics().filter(|(_, _, d)| d.fails)
    }

    /// Every metric: (row, metric name as in `report.json`, difference).
    pub fn metrics(&self) -> impl Iterator<Item = (&str, &'static str, &Difference)> {
        self.rows.iter().flat_map(|r| {
            [
                (r.name.as_str(), "interventions_per_min", &r.interventions_per_min),
                (r.name.as_str(), "autonomous_pct", &r.autonomous_pct),
            ]
        })
    }

    /// The JSON text (pretty, final newline).
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// One line per failing metric, for the terminal.
    pub fn failure_lines(&self) -> Vec<String> {
        self.failures()
            .map(|(row, metric, d)| {
                let [lo, hi] = d.check_interval.unwrap_or([f64::NAN; 2]);
                format!(
                    "regression: {row} {metric} {:.3} → {:.3} ({} [{lo:.3}, {hi:.3}] at {:.2}%), beyond the tolerance {}",
                    d.base,
                    d.new,
                    signed(d.change, 3),
                    100.0 * self.check_level,
                    if metric == "interventions_per_min" {
                        self.tolerance.interventions_per_min
                    } else {
                        self.tolerance.autonomous_pct
                    }
                )
            })
            .collect()
    }

    /// The comparison table, its verdicts, and the most changed episodes with links to their maps
    /// (`links`), Markdown, starting at heading level `level` (`"#"` alone, `"##"` in a report).
    pub fn markdown(&self, links: &MapLinks, level: &str) -> String {
        let mut md = String::new();
        let t = &self.tolerance;
        let _ = writeln!(
            md,
            "Base `{}` ({}), new `{}` ({}); {} episodes matched by scenario, seed and repeat{}. \
             Changes are new − base with a paired 95% interval (a bootstrap over the matched episodes); \
             a change fails when it is a regression larger than the tolerance \
             (+{} interventions/min, −{} points of autonomous time) and significant at the {:.2}% level \
             over all {} metrics (Bonferroni).\n",
            self.base_report,
            self.base_predictors,
            self.new_report,
            self.new_predictors,
            self.matched,
            if self.base_identity == self.new_identity {
                String::new()
            } else {
                format!(
                    "; suite identities `{}` and `{}` (scenario settings differ)",
                    self.base_identity, self.new_identity
                )
            },
            t.interventions_per_min,
            t.autonomous_pct,
            100.0 * self.check_level,
            2 * self.rows.len(),
        );
        if !self.not_compared.is_empty() {
            let _ = writeln!(md, "Not compared (failed to run): {}.\n", self.not_compared.join(", "));
        }
        let _ = writeln!(
            md,
            "| Row | Episodes | Interventions/min | Change [95% CI] | Verdict | Autonomous % | Change [95% CI] | Verdict |\n\
             |---|---|---|---|---|---|---|---|"
        );
        let metrics = 2 * self.rows.len();
        let cell = |d: &Difference, p: usize, tolerance: f64, higher_is_worse: bool| {
            let ci =
                d.interval.map_or(String::new(), |[a, b]| format!(" [{}, {}]", signed(a, p), signed(b, p)));
            let verdict = match d.verdict {
                _ if d.fails => "**regressed** (fails)".to_string(),
                Verdict::Regressed if !d.beyond(tolerance, higher_is_worse) => {
                    "regressed, within the tolerance".to_string()
                }
                Verdict::Regressed => format!("regressed, not significant over all {metrics} metrics"),
                v => v.text().to_string(),
            };
            (format!("{:.p$} → {:.p$}", d.base, d.new), format!("{}{ci}", signed(d.change, p)), verdict)
        };
        for r in &self.rows {
            let (a, b, c) = cell(&r.interventions_per_min, 2, t.interventions_per_min, true);
            let (x, y, z) = cell(&r.autonomous_pct, 1, t.autonomous_pct, false);
            let _ = writeln!(md, "| {} | {} | {a} | {b} | {c} | {x} | {y} | {z} |", r.name, r.episodes);
        }
        if t.interventions_per_min > 0.0 {
            let cells: Vec<String> = self
                .rows
                .iter()
                .filter_map(|r| {
                    let ci = r.interventions_per_min.interval?;
                    let n = egonav_score::stats::episodes_for_power(
                        ci,
                        r.episodes,
                        t.interventions_per_min,
                        true,
                    );
                    Some(format!(
                        "{} {} (has {})",
                        r.name,
                        n.map_or("— (no spread)".into(), |n| n.to_string()),
                        r.episodes
                    ))
                })
                .collect();
            if !cells.is_empty() {
                let _ = writeln!(
                    md,
                    "\nEpisodes to find a change of the tolerance's {} interventions/min at 80% power, paired as \
                     here (from the paired intervals): {}.",
                    t.interventions_per_min,
                    cells.join("; ")
                );
            }
        }
        let _ = writeln!(md, "\n{level}# Episodes that changed most\n");
        if self.changed.is_empty() {
            let _ = writeln!(md, "No episode's intervention count changed.");
        } else {
            let _ = writeln!(md, "| Episode | Category | Interventions | Maps |\n|---|---|---|---|");
            for c in &self.changed {
                let mut maps = Vec::new();
                if let Some(m) = &c.base_map {
                    maps.push(format!("[base]({}{m})", links.base));
                }
                if let Some(m) = &c.new_map {
                    maps.push(format!("[new]({}{m})", links.new));
                }
                let d = c.new_interventions as i64 - c.base_interventions as i64;
                let _ = writeln!(
                    md,
                    "| {} | {} | {} → {} ({d:+}) | {} |",
                    c.episode,
                    c.category.name(),
                    c.base_interventions,
                    c.new_interventions,
                    maps.join(", ")
                );
            }
        }
        md
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn verdicts_read_the_interval_and_the_tolerance() {
        let d = |b, n, ci, up| Difference::new((b, n), ci, ci, up, 0.5);
        let r = d(1.0, 2.0, Some([0.4, 1.6]), true);
        assert_eq!((r.verdict, r.fails), (Verdict::Regressed, true));
        let small = d(1.0, 1.3, Some([0.1, 0.5]), true);
        assert_eq!((small.verdict, small.fails), (Verdict::Regressed, false), "significant but below 0.5");
        let noise = d(1.0, 2.0, Some([-0.2, 2.2]), true);
        assert_eq!((noise.verdict, noise.fails), (Verdict::NoSignificantChange, false));
        assert_eq!(d(2.0, 1.0, Some([-1.5, -0.5]), true).verdict, Verdict::Improved);
        assert_eq!(d(2.0, 2.0, Some([0.0, 0.0]), true).verdict, Verdict::NoSignificantChange);
        assert_eq!(d(2.0, 9.0, None, true).verdict, Verdict::TooFewEpisodes);
        // Autonomous time: lower is worse.
        let a = Difference::new((95.0, 90.0), Some([-7.0, -3.0]), Some([-7.0, -3.0]), false, 2.0);
        assert_eq!((a.verdict, a.fails), (Verdict::Regressed, true));
        let up = Some([3.0, 7.0]);
        assert_eq!(Difference::new((90.0, 95.0), up, up, false, 2.0).verdict, Verdict::Improved);
        // Significant at 95%, not at the check's level: reported, not failed.
        let r = Difference::new((1.0, 2.0), Some([0.4, 1.6]), Some([-0.1, 2.1]), true, 0.5);
        assert_eq!((r.verdict, r.fails), (Verdict::Regressed, false));
    }

    #[test]
    fn links_are_relative_between_folders() {
        let tmp = tempfile::tempdir().unwrap();
        for d in ["a/base", "a/new", "out"] {
            std::fs::create_dir_all(tmp.path().join(d)).unwrap();
        }
        let l = MapLinks::from_dir(
            &tmp.path().join("out"),
            &tmp.path().join("a/base/report.json"),
            &tmp.path().join("a/new/report.json"),
        );
        assert_eq!((l.base.as_str(), l.new.as_str()), ("../a/base/", "../a/new/"));
        let same =
            MapLinks::from_dir(&tmp.path().join("out"), &tmp.path().join("out/report.json"), Path::new("x"));
        assert_eq!(same.base, "");
        assert_eq!(signed(-0.0001, 2), "0.00");
        assert_eq!(signed(0.25, 2), "+0.25");
    }
}
