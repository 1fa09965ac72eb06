//! Sweeps: a grid of `KEY=V1,V2,…` parameters over a suite (tuning the momentum weight and the
//! latency compensation), each point a whole suite run.

use std::path::Path;

use egonav_score::TableII;
use serde::{Deserialize, Serialize};

use crate::attribution::PlanStats;
use crate::suite::{Difference, Side, SuiteReport, Verdict, compare};

/// One axis of the grid: a scenario key and its values (as written on the command line).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Axis {
    /// Dotted key (`stack.rhc.momentum_weight`).
    pub key: String,
    /// Values.
    pub values: Vec<String>,
}

impl Axis {
    /// Parses `KEY=V1,V2,…`. Values may not be empty; a TOML array value needs a single point
    /// per axis (`KEY=[1, 2]` is one value).
    pub fn parse(text: &str) -> Result<Self, String> {
        let (key, values) =
            text.split_once('=').ok_or_else(|| format!("--param {text:?}: expected KEY=V1,V2,…"))?;
        let key = key.trim();
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(format!("--param {text:?}: the key {key:?} is not a dotted scenario key"));
        }
        let values: Vec<String> = if values.trim_start().starts_with('[') {
            vec![values.trim().to_string()]
        } else {
            values.split(',').map(|v| v.trim().to_string()).collect()
        };
        if values.iter().any(String::is_empty) {
            return Err(format!("--param {text:?}: an empty value"));
        }
        Ok(Self { key: key.to_string(), values })
    }
}

/// A point of the grid: one value per axis, in axis order.
pub type Point = Vec<(String, String)>;

/// The grid's points, the last axis varying fastest.
pub fn grid(axes: &[Axis]) -> Vec<Point> {
    let mut points: Vec<Point> = vec![Vec::new()];
    for axis in axes {
        points = points
            .into_iter()
            .flat_map(|p| {
                axis.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push((axis.key.clone(), v.clone()));
                    q
                })
            })
            .collect();
    }
    points
}

/// A key's last part (`stack.rhc.momentum_weight` → `momentum_weight`).
fn short_key(key: &str) -> &str {
    key.rsplit('.').next().unwrap_or(key)
}

/// Values of (part of) a point as `momentum_weight=0.5` pairs joined by `sep`, for people to read.
pub fn describe(values: &[(String, String)], sep: &str) -> String {
    values.iter().map(|(k, v)| format!("{}={v}", short_key(k))).collect::<Vec<_>>().join(sep)
}

/// A folder-safe label of a point (`momentum_weight=0.5,compensate=true`).
pub fn label(point: &Point) -> String {
    point
        .iter()
        .map(|(k, v)| {
            let short = short_key(k);
            let v: String = v
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() || c == '.' || c == '-' { c } else { '_' })
                .collect();
            format!("{short}={v}")
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// [`SweepReport::format`].
pub const SWEEP_FORMAT: &str = "egonav-sweep";
/// [`SweepReport::version`].
pub const SWEEP_VERSION: u32 = 1;

/// The tuning figures of one point over all its episodes (the totals of report.md's plans table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tuning {
    /// Switches of the executed cluster between consecutive plans, per minute.
    pub cluster_switches_per_min: f64,
    /// Mean distance off the plan 0.5 s and 1 s after it arrived, m.
    pub tracking_m: [Option<f64>; 2],
    /// Mean error of the latency estimate, ms.
    pub latency_error_ms: Option<f64>,
}

impl Tuning {
    /// The totals of a report.
    pub fn of(report: &SuiteReport) -> Self {
        let (stats, minutes) = PlanStats::of_episodes(&report.episodes);
        Self {
            cluster_switches_per_min: stats.cluster_switches_per_min(minutes).unwrap_or(0.0),
            tracking_m: stats.tracking_m(),
            latency_error_ms: stats.latency_error_mean_ms(),
        }
    }
}

/// One point of a sweep: its values, its Table II (with intervals), its tuning figures, and how
/// it stands against the best point, paired over the same episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    /// The point's value of each axis.
    pub point: Point,
    /// Its report's folder, beside sweep.json ([`label`]).
    pub folder: String,
    /// Its Table II.
    pub table: TableII,
    /// Episodes that failed to run.
    pub failures: usize,
    /// Its tuning figures.
    pub tuning: Tuning,
    /// Total interventions/min minus the best point's, with the paired 95% interval and verdict;
    /// `None` for the best point itself.
    pub against_best: Option<Difference>,
}

impl SweepPoint {
    /// Whether the point is the best or not significantly worse than it.
    pub fn holds_up(&self) -> bool {
        self.against_best.as_ref().is_none_or(|d| d.verdict != Verdict::Regressed)
    }
}

/// A sweep's results: every point on the same episodes, the best point (fewest interventions
/// per minute in total, then most autonomous time) and each other point compared with it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    /// [`SWEEP_FORMAT`].
    pub format: String,
    /// [`SWEEP_VERSION`].
    pub version: u32,
    /// The suite file, as given.
    pub suite: String,
    /// The grid's axes.
    pub axes: Vec<Axis>,
    /// The points, in grid order.
    pub points: Vec<SweepPoint>,
    /// Index of the best point.
    pub best: usize,
}

impl SweepReport {
    /// The report of `runs`: each point, its folder and the path and report of its suite run
    /// (all of one suite, on the same episodes).
    pub fn new(suite: &str, axes: &[Axis], runs: &[(Point, &Path, &SuiteReport)]) -> crate::Result<Self> {
        let total = |r: &SuiteReport| {
            r.table.row("total").map_or((f64::INFINITY, 0.0), |t| (t.interventions_per_min, t.autonomous_pct))
        };
        let best = (0..runs.len())
            .min_by(|&a, &b| {
                let (ia, aa) = total(runs[a].2);
                let (ib, ab) = total(runs[b].2);
                ia.total_cmp(&ib).then(ab.total_cmp(&aa))
            })
            .unwrap_or(0);
        let mut points = Vec::with_capacity(runs.len());
        for (i, (point, path, report)) in runs.iter().enumerate() {
            let against_best = if i == best {
                None
            } else {
                let (best_path, best_report) = (runs[best].1, runs[best].2);
                let c = compare(
                    Side { path: best_path, report: best_report },
                    Side { path, report },
                    &report.tolerance,
                )?;
                c.rows.into_iter().find(|r| r.name == "total").map(|r| r.interventions_per_min)
            };
            points.push(SweepPoint {
                point: point.clone(),
                folder: label(point),
                table: report.table.clone(),
                failures: report.failures.len(),
                tuning: Tuning::of(report),
                against_best,
            });
        }
        Ok(Self {
            format: SWEEP_FORMAT.into(),
            version: SWEEP_VERSION,
            suite: suite.into(),
            axes: axes.to_vec(),
            points,
            best,
        })
    }

    /// sweep.md: a row per point with each metric and its interval, the best point and the
    /// points not significantly worse than it named. `figures` are PNGs beside it to link.
    pub fn markdown(&self, figures: &[String]) -> String {
        let mut md = format!("# Sweep of `{}`\n\n", self.suite);
        let keys: Vec<&str> = self.axes.iter().map(|a| a.key.as_str()).collect();
        md += &format!(
            "| {} | Interventions/min [95%] | Autonomous % [95%] | Distance (m) | Against the best (paired) | \
             Cluster switches/min | Off the plan at 0.5 s / 1 s (m) | Latency estimate error (ms) | Failed |\n",
            keys.join(" | ")
        );
        md += &format!("|{}---|---|---|---|---|---|---|---|\n", "---|".repeat(keys.len()));
        let ci = |c: Option<[f64; 2]>, digits: usize| {
            c.map_or(String::new(), |[a, b]| format!(" [{a:.digits$}, {b:.digits$}]"))
        };
        let opt = |v: Option<f64>, digits: usize| v.map_or("—".into(), |v| format!("{v:.digits$}"));
        for (i, p) in self.points.iter().enumerate() {
            let vals: Vec<&str> = p.point.iter().map(|(_, v)| v.as_str()).collect();
            let total = p.table.row("total");
            let against = match &p.against_best {
                None if i == self.best => "**best**".to_string(),
                None => String::new(),
                Some(d) => format!(
                    "{:+.2}{}, {}",
                    d.change,
                    ci(d.interval, 2),
                    if d.verdict == Verdict::Regressed { "worse" } else { "not significantly worse" }
                ),
            };
            md += &format!(
                "| {} | {}{} | {}{} | {} | {against} | {:.2} | {} / {} | {} | {} |\n",
                vals.join(" | "),
                total.map_or("—".into(), |t| format!("{:.2}", t.interventions_per_min)),
                ci(total.and_then(|t| t.interventions_per_min_ci), 2),
                total.map_or("—".into(), |t| format!("{:.1}", t.autonomous_pct)),
                ci(total.and_then(|t| t.autonomous_pct_ci), 1),
                total.map_or("—".into(), |t| format!("{:.0}", t.distance_m)),
                p.tuning.cluster_switches_per_min,
                opt(p.tuning.tracking_m[0], 3),
                opt(p.tuning.tracking_m[1], 3),
                opt(p.tuning.latency_error_ms, 0),
                p.failures
            );
        }
        let name = |p: &SweepPoint| describe(&p.point, ", ");
        if let Some(best) = self.points.get(self.best) {
            let others: Vec<String> = self
                .points
                .iter()
                .enumerate()
                .filter(|(i, p)| *i != self.best && p.holds_up())
                .map(|(_, p)| name(p))
                .collect();
            md += &format!(
                "\nBest: **{}** (fewest interventions/min in total). Not significantly worse than it (paired 95% \
                 interval of the difference in total interventions/min holding 0 or below): {}.\n",
                name(best),
                if others.is_empty() { "none".to_string() } else { others.join("; ") }
            );
        }
        for f in figures {
            md += &format!("\n![{f}]({f})\n");
        }
        md
    }

    /// The total-row value of `metric` (`interventions_per_min`, `autonomous_pct`, `distance_m`)
    /// with its interval where it has one, per point.
    pub fn metric(&self, metric: &str) -> Vec<(f64, Option<[f64; 2]>)> {
        self.points
            .iter()
            .map(|p| {
                p.table.row("total").map_or((f64::NAN, None), |t| match metric {
                    "interventions_per_min" => (t.interventions_per_min, t.interventions_per_min_ci),
                    "autonomous_pct" => (t.autonomous_pct, t.autonomous_pct_ci),
                    _ => (t.distance_m, None),
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn axes_parse_and_the_grid_is_their_product_in_order() {
        let a = Axis::parse("stack.rhc.momentum_weight=0.2, 0.5,1.0").unwrap();
        assert_eq!(a.values, ["0.2", "0.5", "1.0"]);
        let b = Axis::parse("stack.rhc.latency_compensation=true,false").unwrap();
        let g = grid(&[a, b]);
        assert_eq!(g.len(), 6);
        assert_eq!(label(&g[1]), "momentum_weight=0.2,latency_compensation=false");
        assert!(Axis::parse("momentum").is_err());
        assert!(Axis::parse("a..b=1").is_err());
        assert!(Axis::parse("a=1,,2").is_err());
        assert_eq!(Axis::parse("start=[1.0, 2.0, 0.0]").unwrap().values.len(), 1);
    }
}
