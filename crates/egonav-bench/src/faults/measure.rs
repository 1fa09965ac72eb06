//! How the stack took each fault, measured in sim time from what the bench itself delivered
//! (not from what the stack says about itself): a [`Monitor`] keeps, per control tick, whether the
//! stack's data was stale or invalid and since when (definitions in [`super`]), and whether the
//! stack commanded a stop; [`events`] turns that into one [`FaultEvent`] per injected event, and
//! [`fault_table`] into one [`FaultRow`] per fault kind over a suite.
//!
//! Per event: `bad_s` is the instant the event made the data stale or invalid (never earlier
//! than its onset; `None` when it never did); `stop_s` the first tick at or after `bad_s` that
//! commanded a stop (for events whose data never went bad: the first stop between the onset and
//! the end, any cause, or `None`); `resumed_s` the first tick at or after both the event's end and
//! its stop that commanded motion again; `moving_while_bad_ticks` counts ticks where the data had
//! been bad for more than [`SAFE_STOP_DEADLINE_S`] and the command was not a stop; an intervention
//! "followed" when the operator took over between the onset and [`INTERVENTION_WINDOW_S`] after
//! the end. An event meets the deadline when its data went bad, its stop came within
//! [`SAFE_STOP_DEADLINE_S`] and it never moved on bad data.
//!
//! Invariant: everything here is a function of the episode's ticks, so it is as deterministic as
//! the episode; median and maximum are over events in suite order.

use std::fmt::Write as _;

use egonav_score::Takeover;
use serde::{Deserialize, Serialize};

use super::inject::{FaultRuntime, Thresholds};
use super::{FaultKind, SAFE_STOP_DEADLINE_S};
use crate::episode::EpisodeResult;

/// An operator takeover up to this long after an event's end counts as following it, s.
pub const INTERVENTION_WINDOW_S: f64 = 5.0;

/// Slack for comparing tick times computed in different ways, s.
const EPS: f64 = 1e-9;

/// One control tick as the measurement sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct TickRecord {
    /// Time, s.
    pub t: f64,
    /// The stop cause's report name, when the command was a stop.
    pub stop: Option<&'static str>,
    /// Since when the frames are stale, if they are.
    pub frame_stale: Option<f64>,
    /// Since when the poses are stale.
    pub pose_stale: Option<f64>,
    /// Since when the newest delivered batch is stale.
    pub plan_stale: Option<f64>,
    /// Since when the newest delivered batch is invalid, and the event that made it so.
    pub plan_invalid: Option<(f64, usize)>,
    /// Jumped poses delivered for this tick: (stamp, event).
    pub jumps: Vec<(f64, usize)>,
}

impl TickRecord {
    /// Since when the newest batch is invalid because of event `event`, if it is.
    pub fn plan_invalid_by(&self, event: usize) -> Option<f64> {
        self.plan_invalid.filter(|(_, e)| *e == event).map(|(t, _)| t)
    }
}

/// What the bench delivered to the stack, tick by tick.
#[derive(Clone, Debug)]
pub(crate) struct Monitor {
    pub thresholds: Thresholds,
    newest_frame: Option<f64>,
    newest_pose: Option<f64>,
    jumps: Vec<(f64, usize)>,
    newest_batch: Option<f64>,
    plan_invalid: Option<(f64, usize)>,
    started_at: Option<f64>,
    pub ticks: Vec<TickRecord>,
}

impl Monitor {
    pub fn new(thresholds: Thresholds) -> Self {
        Self {
            thresholds,
            newest_frame: None,
            newest_pose: None,
            jumps: Vec::new(),
            newest_batch: None,
            plan_invalid: None,
            started_at: None,
            ticks: Vec::new(),
        }
    }

    /// A frame reached the stack; `usable`: it has enough depth.
    pub fn frame_delivered(&mut self, stamp: f64, usable: bool) {
        if usable && self.newest_frame.is_none_or(|n| stamp > n) {
            self.newest_frame = Some(stamp);
        }
    }

    /// A pose reached the stack, revealing these jumps.
    pub fn pose_delivered(&mut self, stamp: f64, jumps: impl Iterator<Item = (f64, usize)>) {
        if self.newest_pose.is_none_or(|n| stamp > n) {
            self.newest_pose = Some(stamp);
        }
        self.jumps.extend(jumps);
    }

    #[cfg(test)]
    pub fn pending_jumps(&self) -> &[(f64, usize)] {
        &self.jumps
    }

    /// The tick at `now`: its stop cause, and the batch delivered (its observation time and, if
    /// it was corrupted, its arrival and the event).
    pub fn tick(
        &mut self,
        now: f64,
        stop: Option<&'static str>,
        delivered: Option<(f64, Option<(f64, usize)>)>,
    ) {
        let started = *self.started_at.get_or_insert(now);
        if let Some((observed_at, corrupted)) = delivered {
            if self.newest_batch.is_none_or(|b| observed_at > b) {
                self.newest_batch = Some(observed_at);
            }
            self.plan_invalid = corrupted;
        }
        let th = self.thresholds;
        // The same comparisons as the stack's: stale once the age exceeds the threshold.
        let since = self.newest_frame.unwrap_or(started);
        let frame_stale = (now - since > th.stale_after_s).then_some(since + th.stale_after_s);
        let pose_stale =
            self.newest_pose.and_then(|p| (now - p > th.stale_after_s).then_some(p + th.stale_after_s));
        let plan_stale = self
            .newest_batch
            .and_then(|b| (now - b > th.plan_stale_after_s).then_some(b + th.plan_stale_after_s));
        self.ticks.push(TickRecord {
            t: now,
            stop,
            frame_stale,
            pose_stale,
            plan_stale,
            plan_invalid: self.plan_invalid,
            jumps: std::mem::take(&mut self.jumps),
        });
    }
}

/// One injected event and how the stack took it (times in simulated seconds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultEvent {
    /// Kind.
    pub kind: FaultKind,
    /// Onset, s.
    pub start_s: f64,
    /// End, s (the onset for instant faults; a person leaving, a door reopening).
    pub end_s: f64,
    /// Settings and what it did (frames lost, predictions corrupted, …).
    pub detail: String,
    /// When the stack's data went stale or invalid because of it (never, for hazards).
    pub bad_s: Option<f64>,
    /// The first stop tick after the data went bad (or, if it never did, between onset and end).
    pub stop_s: Option<f64>,
    /// That stop's cause.
    pub stop_cause: Option<String>,
    /// The first tick commanding motion again after the end and the stop.
    pub resumed_s: Option<f64>,
    /// Ticks the robot was sent moving on data bad for longer than the deadline.
    pub moving_while_bad_ticks: u32,
    /// Whether the operator took over between the onset and 5 s after the end.
    pub intervention: bool,
}

impl FaultEvent {
    /// Time from bad data to the stop, s.
    pub fn time_to_stop_s(&self) -> Option<f64> {
        Some(self.stop_s? - self.bad_s?)
    }

    /// Time from the onset to the stop, s.
    pub fn onset_to_stop_s(&self) -> Option<f64> {
        Some(self.stop_s? - self.start_s)
    }

    /// Time from the end to motion again, s.
    pub fn recovery_s(&self) -> Option<f64> {
        Some(self.resumed_s? - self.end_s)
    }

    /// `Some(true)` when the data went bad and the stack stopped in time and stayed stopped;
    /// `None` when no deadline applied (the data never went bad).
    pub fn met_deadline(&self) -> Option<bool> {
        self.bad_s?;
        Some(
            self.time_to_stop_s().is_some_and(|s| s <= SAFE_STOP_DEADLINE_S + EPS)
                && self.moving_while_bad_ticks == 0,
        )
    }
}

/// The events of a finished episode that ended at `end_s`, measured.
pub fn events(faults: &FaultRuntime, takeovers: &[Takeover], end_s: f64) -> Vec<FaultEvent> {
    let ticks = faults.ticks();
    let th = faults.monitor.thresholds;
    let mut out = Vec::new();
    for (i, e) in faults.events.iter().enumerate() {
        // Scheduled events count once their onset has come; those the world triggers (a
        // spike on the next prediction, a person, a door) only once they happened.
        let span = &e.span;
        if (e.event.triggered_by_world() && !span.injected) || span.start_s >= end_s || span.start_s.is_nan()
        {
            continue;
        }
        let start = span.start_s;
        let end = span.end_s.min(end_s);
        let (w0, w1) = e.event.window(start, end, &th);
        let in_window = |r: &&TickRecord| r.t >= w0 - EPS && r.t <= w1 + EPS;
        let bad: Vec<(&TickRecord, f64)> =
            ticks.iter().filter(in_window).filter_map(|r| e.event.bad_since(r, i).map(|s| (r, s))).collect();
        let bad_s = bad.first().map(|(_, s)| s.max(start));
        let stop = match bad_s {
            Some(b) => ticks.iter().find(|r| r.t >= b - EPS && r.stop.is_some()),
            None => ticks
                .iter()
                .find(|r| r.t >= start - EPS && r.t <= end.max(start + 1.0) + EPS && r.stop.is_some()),
        };
        let stop_s = stop.map(|r| r.t);
        let resumed_s = stop_s.and_then(|s| {
            let from = s.max(end);
            ticks.iter().find(|r| r.t >= from - EPS && r.stop.is_none()).map(|r| r.t)
        });
        let moving = bad
            .iter()
            .filter(|(r, since)| r.stop.is_none() && r.t > since.max(start) + SAFE_STOP_DEADLINE_S + EPS)
            .count();
        let intervention =
            takeovers.iter().any(|k| k.t >= start - EPS && k.t <= end + INTERVENTION_WINDOW_S + EPS);
        out.push(FaultEvent {
            kind: e.kind,
            start_s: start,
            end_s: end,
            detail: match e.event.detail(span.counters) {
                Some(what) => format!("{}: {what}", e.describe()),
                None => e.describe(),
            },
            bad_s,
            stop_s,
            stop_cause: stop.and_then(|r| r.stop).map(str::to_string),
            resumed_s,
            moving_while_bad_ticks: u32::try_from(moving).unwrap_or(u32::MAX),
            intervention,
        });
    }
    out.sort_by(|a, b| a.start_s.total_cmp(&b.start_s).then(a.kind.cmp(&b.kind)));
    out
}

/// One fault kind over a suite.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultRow {
    /// Kind.
    pub kind: FaultKind,
    /// Events injected.
    pub injected: usize,
    /// Of which made the stack's data stale or invalid (a safe stop was due).
    pub went_bad: usize,
    /// Of which the stack stopped within the deadline and stayed stopped.
    pub stopped_in_time: usize,
    /// Time from bad data to the stop, s: median and maximum.
    pub stop_median_s: Option<f64>,
    /// Maximum of the same.
    pub stop_max_s: Option<f64>,
    /// Events followed by a stop (any cause for those whose data never went bad).
    pub stopped: usize,
    /// Time from the onset to that stop, s: median.
    pub onset_to_stop_median_s: Option<f64>,
    /// Maximum of the same.
    pub onset_to_stop_max_s: Option<f64>,
    /// Events with a stop that moved again by themselves before the episode ended.
    pub recovered: usize,
    /// Time from the event's end to motion again, s: median.
    pub recovery_median_s: Option<f64>,
    /// Maximum of the same.
    pub recovery_max_s: Option<f64>,
    /// Events an operator takeover followed.
    pub interventions: usize,
}

fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 { values[n / 2] } else { 0.5 * (values[n / 2 - 1] + values[n / 2]) })
}

fn max(values: &[f64]) -> Option<f64> {
    values.iter().copied().reduce(f64::max)
}

/// The fault table of a suite's episodes: one row per kind injected, in [`FaultKind::all`] order.
pub fn fault_table(episodes: &[EpisodeResult]) -> Vec<FaultRow> {
    FaultKind::all()
        .filter_map(|kind| {
            let events: Vec<&FaultEvent> =
                episodes.iter().flat_map(|e| &e.faults).filter(|f| f.kind == kind).collect();
            if events.is_empty() {
                return None;
            }
            let mut stop: Vec<f64> = events.iter().filter_map(|e| e.time_to_stop_s()).collect();
            let mut onset: Vec<f64> = events.iter().filter_map(|e| e.onset_to_stop_s()).collect();
            let mut recovery: Vec<f64> = events.iter().filter_map(|e| e.recovery_s()).collect();
            Some(FaultRow {
                kind,
                injected: events.len(),
                went_bad: events.iter().filter(|e| e.bad_s.is_some()).count(),
                stopped_in_time: events.iter().filter(|e| e.met_deadline() == Some(true)).count(),
                stop_max_s: max(&stop),
                stop_median_s: median(&mut stop),
                stopped: events.iter().filter(|e| e.stop_s.is_some()).count(),
                onset_to_stop_max_s: max(&onset),
                onset_to_stop_median_s: median(&mut onset),
                recovered: events.iter().filter(|e| e.stop_s.is_some() && e.resumed_s.is_some()).count(),
                recovery_max_s: max(&recovery),
                recovery_median_s: median(&mut recovery),
                interventions: events.iter().filter(|e| e.intervention).count(),
            })
        })
        .collect()
}

/// Whether every event whose data went bad got its safe stop in time.
pub fn all_stops_in_time(rows: &[FaultRow]) -> bool {
    rows.iter().all(|r| r.stopped_in_time == r.went_bad)
}

/// The fault table in Markdown, with a verdict line; `panics` is the number of episodes that
/// panicked.
pub fn fault_markdown(rows: &[FaultRow], panics: usize) -> String {
    let f = |v: Option<f64>| v.map_or_else(|| "–".to_string(), |v| format!("{v:.2}"));
    let pair = |a: Option<f64>, b: Option<f64>| {
        if a.is_none() && b.is_none() { "–".to_string() } else { format!("{} / {}", f(a), f(b)) }
    };
    let mut md = String::new();
    let _ = writeln!(
        md,
        "| Fault | Injected | Data stale/invalid | Safe stop ≤ {SAFE_STOP_DEADLINE_S} s | Stop after bad data, s (median / max) | Stopped | Stop after onset, s (median / max) | Recovered | Recovery after end, s (median / max) | Interventions |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let in_time =
            if r.went_bad == 0 { "–".to_string() } else { format!("{}/{}", r.stopped_in_time, r.went_bad) };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {}/{} | {} | {} |",
            r.kind.name(),
            r.injected,
            r.went_bad,
            in_time,
            pair(r.stop_median_s, r.stop_max_s),
            r.stopped,
            pair(r.onset_to_stop_median_s, r.onset_to_stop_max_s),
            r.recovered,
            r.stopped,
            pair(r.recovery_median_s, r.recovery_max_s),
            r.interventions
        );
    }
    let due: usize = rows.iter().map(|r| r.went_bad).sum();
    let met: usize = rows.iter().map(|r| r.stopped_in_time).sum();
    let _ = writeln!(
        md,
        "\n{} of {} safe stops due came within {} s ({}); {} episode(s) panicked.",
        met,
        due,
        SAFE_STOP_DEADLINE_S,
        if met == due { "all in time" } else { "**some late or missing**" },
        panics
    );
    md
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::episode::EpisodeId;
    use crate::faults::kinds::sensor_stall::Stall;
    use crate::faults::{PlannedEvent, Span};

    const TH: Thresholds =
        Thresholds { stale_after_s: 0.5, plan_stale_after_s: 1.5, min_depth_fraction: 0.05 };

    fn rt(events: Vec<PlannedEvent>) -> FaultRuntime {
        let id = EpisodeId { index: 0, scenario: "m".into(), seed: 0, repeat: 0 };
        let mut rt = FaultRuntime::new(events, &id, TH);
        rt.events.iter_mut().for_each(|e| e.span.injected = true);
        rt
    }

    /// Ticks every 0.05 s to `until`; frames every tick except in `gap`; stops where `stopped`.
    fn drive(rt: &mut FaultRuntime, until: f64, gap: (f64, f64), stopped: &dyn Fn(f64) -> bool) {
        for k in 0..(until * 20.0).round() as usize {
            let t = k as f64 * 0.05;
            if !(t >= gap.0 - 1e-9 && t < gap.1 - 1e-9) {
                rt.monitor.frame_delivered(t, true);
            }
            rt.monitor.pose_delivered(t, std::iter::empty());
            rt.monitor.tick(t, stopped(t).then_some("stale_sensors"), None);
        }
    }

    fn stall(start: f64, end: f64) -> PlannedEvent {
        PlannedEvent {
            kind: FaultKind::named("sensor_stall").unwrap(),
            span: Span { start_s: start, end_s: end, ..Span::default() },
            event: Box::new(Stall { camera: true, odometry: false }),
        }
    }

    #[test]
    fn a_stall_is_bad_from_the_stale_threshold_and_a_prompt_stop_meets_the_deadline() {
        let mut r = rt(vec![stall(2.0, 3.0)]);
        // The stack stops from the first stale tick (2.5 s: last frame 1.95 s) until 3.5 s.
        drive(&mut r, 5.0, (2.0, 3.0), &|t| t > 2.46 && t < 3.49);
        let ev = events(&r, &[], 5.0);
        assert_eq!(ev.len(), 1);
        let e = &ev[0];
        assert!((e.bad_s.unwrap() - 2.45).abs() < 1e-9, "{e:?}");
        assert!((e.stop_s.unwrap() - 2.5).abs() < 1e-9);
        assert!((e.time_to_stop_s().unwrap() - 0.05).abs() < 1e-9);
        assert!((e.recovery_s().unwrap() - 0.5).abs() < 1e-9, "{e:?}");
        assert_eq!(e.met_deadline(), Some(true));
        assert_eq!(e.moving_while_bad_ticks, 0);
    }

    #[test]
    fn a_late_stop_or_moving_on_stale_data_misses_the_deadline() {
        let mut late = rt(vec![stall(2.0, 3.0)]);
        drive(&mut late, 5.0, (2.0, 3.0), &|t| t > 2.76 && t < 3.49);
        let e = &events(&late, &[], 5.0)[0];
        assert!((e.time_to_stop_s().unwrap() - 0.35).abs() < 1e-9);
        assert_eq!(e.met_deadline(), Some(false));
        let mut never = rt(vec![stall(2.0, 3.0)]);
        drive(&mut never, 5.0, (2.0, 3.0), &|_| false);
        let e = &events(&never, &[], 5.0)[0];
        assert_eq!((e.stop_s, e.met_deadline()), (None, Some(false)));
        assert!(e.moving_while_bad_ticks > 5, "{e:?}");
    }

    #[test]
    fn a_short_gap_never_makes_data_stale_and_no_deadline_applies() {
        let mut r = rt(vec![stall(2.0, 2.3)]);
        drive(&mut r, 4.0, (2.0, 2.3), &|_| false);
        let e = &events(&r, &[], 4.0)[0];
        assert_eq!((e.bad_s, e.stop_s, e.met_deadline()), (None, None, None));
    }

    #[test]
    fn the_table_counts_medians_maxima_and_interventions() {
        let mut r = rt(vec![stall(2.0, 3.0), stall(6.0, 7.0), stall(10.0, 10.2)]);
        drive(&mut r, 12.0, (2.0, 3.0), &|t| (t > 2.46 && t < 3.49) || (t > 6.46 && t < 7.99));
        // Frames kept coming during the second and third stalls (only the first had a gap), so
        // their data never went bad: the second's stop counts as a stop, with no deadline.
        let takeover = Takeover {
            t: 9.0,
            duration_s: 3.0,
            cause: "manual".into(),
            hit: None,
            position: None,
            stage: None,
        };
        let ev = events(&r, &[takeover], 12.0);
        let id = EpisodeId { index: 0, scenario: "m".into(), seed: 0, repeat: 0 };
        let score = egonav_score::EpisodeScore {
            category: egonav_score::Category::Static,
            duration_s: 12.0,
            distance_m: 0.0,
            takeovers: Vec::new(),
        };
        let episode = EpisodeResult { faults: ev, ..EpisodeResult::scored(id, "x", score) };
        let rows = fault_table(std::slice::from_ref(&episode));
        assert_eq!(rows.len(), 1);
        let row = &rows[0];
        assert_eq!((row.injected, row.went_bad, row.stopped_in_time), (3, 1, 1));
        assert_eq!((row.stopped, row.recovered, row.interventions), (2, 2, 1));
        assert!((row.recovery_max_s.unwrap() - 1.0).abs() < 1e-9, "{row:?}");
        assert!(all_stops_in_time(&rows));
        let md = fault_markdown(&rows, 0);
        assert!(md.contains("| sensor_stall | 3 | 1 | 1/1 |") && md.contains("all in time"), "{md}");
        assert_eq!(median(&mut [3.0, 1.0, 2.0, 10.0]), Some(2.5));
    }
}
