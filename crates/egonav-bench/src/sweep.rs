//! Sweeps: a grid of `KEY=V1,V2,…` parameters over a suite (tuning the momentum weight and the
//! latency compensation), each point a whole suite run.

use egonav_score::stats::{LEVEL, Ratio, episodes_for_power, paired_ratio_interval, ratio_interval};
use egonav_score::{Category, TableII, row_stream};
use serde::{Deserialize, Serialize};

use crate::EpisodeResult;
use crate::suite::{SuiteReport, Verdict, verdict};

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
/// [`SweepReport::version`] (2: the objective, and intervals of the tuning metrics).
pub const SWEEP_VERSION: u32 = 2;

/// What a sweep settles on: a metric over all of a point's episodes, lower is better. Each is a
/// ratio of sums over episodes ([`Ratio`]), so its intervals are bootstrapped over episodes as
/// Table II's are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// Interventions per minute (Table II's total).
    InterventionsPerMin,
    /// Switches of the executed cluster between consecutive plans per minute (what the momentum
    /// term is for).
    ClusterSwitchesPerMin,
    /// Distance off the plan 0.5 s after it arrived, m (what latency compensation is for).
    TrackingM,
    /// The same 1 s after, m.
    #[serde(rename = "tracking_1s_m")]
    Tracking1sM,
    /// Error of the latency estimate, ms.
    LatencyErrorMs,
    /// Reversals of the commanded yaw rate per minute (the oscillation momentum prevents).
    YawReversalsPerMin,
    /// Mean absolute jerk of the commanded forward speed, m/s³.
    CommandJerk,
    /// Distance from the executed plan's path 0.5 s after it arrived, m (whatever the plan's
    /// timing: what latency compensation is for).
    PathOffM,
    /// The same 1 s after, m.
    #[serde(rename = "path_off_1s_m")]
    PathOff1sM,
}

impl Objective {
    /// Every objective.
    pub const ALL: [Self; 9] = [
        Self::InterventionsPerMin,
        Self::ClusterSwitchesPerMin,
        Self::TrackingM,
        Self::Tracking1sM,
        Self::LatencyErrorMs,
        Self::YawReversalsPerMin,
        Self::CommandJerk,
        Self::PathOffM,
        Self::PathOff1sM,
    ];

    /// Its name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::InterventionsPerMin => "interventions_per_min",
            Self::ClusterSwitchesPerMin => "cluster_switches_per_min",
            Self::TrackingM => "tracking_m",
            Self::Tracking1sM => "tracking_1s_m",
            Self::LatencyErrorMs => "latency_error_ms",
            Self::YawReversalsPerMin => "yaw_reversals_per_min",
            Self::CommandJerk => "command_jerk_m_s3",
            Self::PathOffM => "path_off_m",
            Self::PathOff1sM => "path_off_1s_m",
        }
    }

    /// Its name for people.
    pub fn title(self) -> &'static str {
        match self {
            Self::InterventionsPerMin => "Interventions/min",
            Self::ClusterSwitchesPerMin => "Cluster switches/min",
            Self::TrackingM => "Off the plan at 0.5 s (m)",
            Self::Tracking1sM => "Off the plan at 1 s (m)",
            Self::LatencyErrorMs => "Latency estimate error (ms)",
            Self::YawReversalsPerMin => "Yaw-rate reversals/min",
            Self::CommandJerk => "Forward jerk (m/s³)",
            Self::PathOffM => "Off the plan's path at 0.5 s (m)",
            Self::PathOff1sM => "Off the plan's path at 1 s (m)",
        }
    }

    /// The objective of this name.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|o| o.name() == name).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|o| o.name()).collect();
            format!("--objective {name:?}: expected one of {}", names.join(", "))
        })
    }

    /// One episode's part of the metric.
    pub fn part(self, e: &EpisodeResult) -> Ratio {
        let minutes = e.score.duration_s / 60.0;
        let p = &e.plans;
        match self {
            Self::InterventionsPerMin => Ratio { num: e.score.takeovers.len() as f64, den: minutes },
            Self::ClusterSwitchesPerMin => Ratio { num: p.cluster_switches as f64, den: minutes },
            Self::TrackingM => Ratio { num: p.tracking_mm[0] as f64 / 1e3, den: p.tracking_checks[0] as f64 },
            Self::Tracking1sM => {
                Ratio { num: p.tracking_mm[1] as f64 / 1e3, den: p.tracking_checks[1] as f64 }
            }
            Self::LatencyErrorMs => Ratio { num: p.latency_error_ms as f64, den: p.executed as f64 },
            Self::YawReversalsPerMin => Ratio { num: p.yaw_reversals as f64, den: minutes },
            Self::CommandJerk => {
                Ratio { num: p.command_jerk_mm_s3 as f64 / 1e3, den: p.command_jerk_ticks as f64 }
            }
            Self::PathOffM => Ratio { num: p.path_off_mm[0] as f64 / 1e3, den: p.tracking_checks[0] as f64 },
            Self::PathOff1sM => {
                Ratio { num: p.path_off_mm[1] as f64 / 1e3, den: p.tracking_checks[1] as f64 }
            }
        }
    }

    /// The bootstrap stream of its intervals (interventions: Table II's total row's).
    fn stream(self) -> u64 {
        match self {
            Self::InterventionsPerMin => row_stream("total"),
            other => 0x7_0000 + other as u64,
        }
    }

    /// Its value over `episodes` with the 95% interval.
    pub fn estimate(self, episodes: &[EpisodeResult]) -> Estimate {
        let parts: Vec<(Category, Ratio)> =
            episodes.iter().map(|e| (e.score.category, self.part(e))).collect();
        Estimate {
            value: Ratio::sum(parts.iter().map(|(_, r)| r)).value(),
            interval: ratio_interval(&parts, self.stream()),
        }
    }
}

/// A metric over a point's episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Its value (`None` without a denominator: no plan, no time).
    pub value: Option<f64>,
    /// Its 95% interval, bootstrapped over episodes (`None` with fewer than two).
    pub interval: Option<[f64; 2]>,
}

impl Estimate {
    /// No value, no interval.
    pub fn none() -> Self {
        Self { value: None, interval: None }
    }
}

/// The tuning metrics of one point over all its episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tuning {
    /// Switches of the executed cluster between consecutive plans, per minute.
    pub cluster_switches_per_min: Estimate,
    /// Mean distance off the plan 0.5 s after it arrived, m.
    pub tracking_m: Estimate,
    /// The same 1 s after, m.
    pub tracking_1s_m: Estimate,
    /// Mean error of the latency estimate, ms.
    pub latency_error_ms: Estimate,
    /// Reversals of the commanded yaw rate per minute.
    #[serde(default = "Estimate::none")]
    pub yaw_reversals_per_min: Estimate,
    /// Mean absolute jerk of the commanded forward speed, m/s³.
    #[serde(default = "Estimate::none")]
    pub command_jerk_m_s3: Estimate,
    /// Mean distance from the executed plan's path 0.5 s after it arrived, m.
    #[serde(default = "Estimate::none")]
    pub path_off_m: Estimate,
    /// The same 1 s after, m.
    #[serde(default = "Estimate::none")]
    pub path_off_1s_m: Estimate,
}

impl Tuning {
    /// The metrics over `episodes`.
    pub fn of(episodes: &[EpisodeResult]) -> Self {
        Self {
            cluster_switches_per_min: Objective::ClusterSwitchesPerMin.estimate(episodes),
            tracking_m: Objective::TrackingM.estimate(episodes),
            tracking_1s_m: Objective::Tracking1sM.estimate(episodes),
            latency_error_ms: Objective::LatencyErrorMs.estimate(episodes),
            yaw_reversals_per_min: Objective::YawReversalsPerMin.estimate(episodes),
            command_jerk_m_s3: Objective::CommandJerk.estimate(episodes),
            path_off_m: Objective::PathOffM.estimate(episodes),
            path_off_1s_m: Objective::PathOff1sM.estimate(episodes),
        }
    }
}

/// A point's objective against the best point's, paired over the same episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Against {
    /// Its value minus the best point's.
    pub change: f64,
    /// The paired 95% interval of the change (`None` with fewer than two episodes).
    pub interval: Option<[f64; 2]>,
    /// *regressed* when the interval lies above 0, else *no significant change*.
    pub verdict: Verdict,
    /// Paired episodes a suite needs to tell a change of this size from 0 at 80% power, from the
    /// spread of this interval ([`egonav_score::stats::episodes_for_power`]).
    pub episodes_needed: Option<usize>,
}

/// One point of a sweep: its values, its Table II (with intervals), its tuning metrics, and how
/// its objective stands against the best point's.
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
    /// Its tuning metrics.
    pub tuning: Tuning,
    /// The objective against the best point; `None` for the best point itself.
    pub against_best: Option<Against>,
}

impl SweepPoint {
    /// Whether the point is the best or not significantly worse than it.
    pub fn holds_up(&self) -> bool {
        self.against_best.as_ref().is_none_or(|d| d.verdict != Verdict::Regressed)
    }

    /// Its value of `metric` (a Table II total: `interventions_per_min`, `autonomous_pct`,
    /// `distance_m`; or a tuning metric) with the interval where it has one.
    pub fn metric(&self, metric: &str) -> (Option<f64>, Option<[f64; 2]>) {
        let total = self.table.row("total");
        let t = &self.tuning;
        let est = |e: &Estimate| (e.value, e.interval);
        match metric {
            "interventions_per_min" => {
                (total.map(|t| t.interventions_per_min), total.and_then(|t| t.interventions_per_min_ci))
            }
            "autonomous_pct" => (total.map(|t| t.autonomous_pct), total.and_then(|t| t.autonomous_pct_ci)),
            "distance_m" => (total.map(|t| t.distance_m), None),
            "cluster_switches_per_min" => est(&t.cluster_switches_per_min),
            "tracking_m" => est(&t.tracking_m),
            "tracking_1s_m" => est(&t.tracking_1s_m),
            "latency_error_ms" => est(&t.latency_error_ms),
            "yaw_reversals_per_min" => est(&t.yaw_reversals_per_min),
            "command_jerk_m_s3" => est(&t.command_jerk_m_s3),
            "path_off_m" => est(&t.path_off_m),
            "path_off_1s_m" => est(&t.path_off_1s_m),
            _ => (None, None),
        }
    }
}

/// A sweep's results: every point on the same episodes, the best point (the lowest objective,
/// then the most autonomous time) and each other point's objective compared with it. Every
/// episode of every point ran: a sweep with a failed episode is refused, not ranked.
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
    /// What the best point is chosen by.
    pub objective: Objective,
    /// Episodes per point.
    pub episodes: usize,
    /// The points, in grid order.
    pub points: Vec<SweepPoint>,
    /// Index of the best point.
    pub best: usize,
}

/// Episodes paired by scenario, seed and repeat: `(category, best's part, point's part)`; an
/// error names what differs when the two did not run the same episodes.
fn paired(
    objective: Objective,
    best: &SuiteReport,
    point: &SuiteReport,
    folder: &str,
) -> crate::Result<Vec<(Category, Ratio, Ratio)>> {
    let key = |e: &EpisodeResult| (e.id.scenario.clone(), e.id.seed, e.id.repeat);
    let mut out = Vec::with_capacity(point.episodes.len());
    for e in &point.episodes {
        let Some(b) = best.episodes.iter().find(|b| key(b) == key(e)) else {
            return Err(crate::BenchError::Invalid {
                file: folder.into(),
                key: "episodes".into(),
                value: e.id.label(),
                expected: "the same episodes as the best point (a sweep runs every point on one suite)"
                    .into(),
            });
        };
        out.push((b.score.category, objective.part(b), objective.part(e)));
    }
    Ok(out)
}

impl SweepReport {
    /// The report of `runs`: each point and its suite run (all of one suite, on the same
    /// episodes), settled on `objective`.
    pub fn new(
        suite: &str,
        axes: &[Axis],
        objective: Objective,
        runs: &[(Point, &SuiteReport)],
    ) -> crate::Result<Self> {
        if let Some((point, report)) = runs.iter().find(|(_, r)| !r.failures.is_empty()) {
            let first = &report.failures[0];
            return Err(crate::BenchError::Episode {
                episode: first.id.label(),
                message: format!(
                    "sweep point {}: {} of its {} episodes failed, the first with: {}. A point with a failed \
                     episode settles nothing: mend the cause and run the sweep again with --resume (it keeps \
                     the points that ran whole and runs this one again)",
                    label(point),
                    report.failures.len(),
                    report.failures.len() + report.episodes.len(),
                    first.error
                ),
            });
        }
        let values: Vec<(f64, f64)> = runs
            .iter()
            .map(|(_, r)| {
                let v = objective.estimate(&r.episodes).value.unwrap_or(f64::INFINITY);
                (v, r.table.row("total").map_or(0.0, |t| t.autonomous_pct))
            })
            .collect();
        let best = (0..runs.len())
            .min_by(|&a, &b| values[a].0.total_cmp(&values[b].0).then(values[b].1.total_cmp(&values[a].1)))
            .unwrap_or(0);
        let mut points = Vec::with_capacity(runs.len());
        for (i, (point, report)) in runs.iter().enumerate() {
            let folder = label(point);
            let against_best = if i == best {
                None
            } else {
                let pairs = paired(objective, runs[best].1, report, &folder)?;
                let interval = paired_ratio_interval(&pairs, objective.stream(), LEVEL);
                let change = values[i].0 - values[best].0;
                Some(Against {
                    change,
                    interval,
                    verdict: verdict(interval, true),
                    episodes_needed: interval
                        .and_then(|iv| episodes_for_power(iv, pairs.len(), change.abs(), true)),
                })
            };
            points.push(SweepPoint {
                point: point.clone(),
                folder,
                table: report.table.clone(),
                failures: report.failures.len(),
                tuning: Tuning::of(&report.episodes),
                against_best,
            });
        }
        Ok(Self {
            format: SWEEP_FORMAT.into(),
            version: SWEEP_VERSION,
            suite: suite.into(),
            axes: axes.to_vec(),
            objective,
            episodes: runs.first().map_or(0, |(_, r)| r.episodes.len()),
            points,
            best,
        })
    }

    /// sweep.md: a row per point with each metric and its interval, the best point and the
    /// points not significantly worse than it named, and how many episodes each difference
    /// needs. `figures` are PNGs beside it to link.
    pub fn markdown(&self, figures: &[String]) -> String {
        let mut md = format!("# Sweep of `{}`\n\n", self.suite);
        let keys: Vec<&str> = self.axes.iter().map(|a| a.key.as_str()).collect();
        md += &format!(
            "| {} | Interventions/min [95%] | Autonomous % [95%] | Distance (m) | Cluster switches/min [95%] | \
             Off the plan at 0.5 s (m) [95%] | at 1 s (m) | Off its path at 0.5 s (m) [95%] | at 1 s (m) | Latency estimate error (ms) | Yaw-rate reversals/min [95%] | \
             Forward jerk (m/s³) | {} against the best (paired) | Failed |\n",
            keys.join(" | "),
            self.objective.title()
        );
        md +=
            &format!("|{}---|---|---|---|---|---|---|---|---|---|---|---|---|\n", "---|".repeat(keys.len()));
        let ci = |c: Option<[f64; 2]>, digits: usize| {
            c.map_or(String::new(), |[a, b]| format!(" [{a:.digits$}, {b:.digits$}]"))
        };
        let est = |(v, c): (Option<f64>, Option<[f64; 2]>), digits: usize| {
            v.map_or("—".into(), |v| format!("{v:.digits$}{}", ci(c, digits)))
        };
        let digits = match self.objective {
            Objective::TrackingM | Objective::Tracking1sM | Objective::PathOffM | Objective::PathOff1sM => 3,
            Objective::LatencyErrorMs => 0,
            _ => 2,
        };
        for (i, p) in self.points.iter().enumerate() {
            let vals: Vec<&str> = p.point.iter().map(|(_, v)| v.as_str()).collect();
            let against = match &p.against_best {
                None if i == self.best => "**best**".to_string(),
                None => String::new(),
                Some(d) => format!(
                    "{:+.digits$}{}, {}{}",
                    d.change,
                    ci(d.interval, digits),
                    if d.verdict == Verdict::Regressed { "worse" } else { "not significantly worse" },
                    d.episodes_needed.map_or(String::new(), |n| format!(" (needs {n} episodes)"))
                ),
            };
            md += &format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {against} | {} |\n",
                vals.join(" | "),
                est(p.metric("interventions_per_min"), 2),
                est(p.metric("autonomous_pct"), 1),
                p.metric("distance_m").0.map_or("—".into(), |v| format!("{v:.0}")),
                est(p.metric("cluster_switches_per_min"), 2),
                est(p.metric("tracking_m"), 3),
                est(p.metric("tracking_1s_m"), 3),
                est(p.metric("path_off_m"), 3),
                est(p.metric("path_off_1s_m"), 3),
                est(p.metric("latency_error_ms"), 0),
                est(p.metric("yaw_reversals_per_min"), 2),
                est(p.metric("command_jerk_m_s3"), 2),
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
                "\nBest: **{}** (the lowest {}). Not significantly worse than it (paired 95% interval of the \
                 difference holding 0 or below): {}.\n",
                name(best),
                self.objective.title().to_lowercase(),
                if others.is_empty() { "none".to_string() } else { others.join("; ") }
            );
            md += &format!(
                "\n{} episodes per point. \"Needs N episodes\": the paired episodes a suite needs to tell a \
                 difference of that size from 0 at 80% power, from the spread seen here (with under about ten \
                 episodes a lower bound); a point needing more than the suite has is not told apart from the best \
                 by this suite.\n",
                self.episodes
            );
        }
        for f in figures {
            md += &format!("\n![{f}]({f})\n");
        }
        md
    }

    /// The value of `metric` ([`SweepPoint::metric`]) with its interval where it has one, per
    /// point (NaN without a value).
    pub fn metric(&self, metric: &str) -> Vec<(f64, Option<[f64; 2]>)> {
        self.points
            .iter()
            .map(|p| {
                let (v, c) = p.metric(metric);
                (v.unwrap_or(f64::NAN), c)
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
