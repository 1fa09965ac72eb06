//! `report.md`.

use std::fmt::Write as _;

use egonav_score::{Category, EpisodeScore, Stage, TableII, stage_table};

use super::{Comparison, MapLinks, Stat, SuiteReport};
use crate::attribution::{PlanStats, TRACKING_AFTER_S};
use crate::episode::EpisodeResult;
use crate::faults::measure::fault_markdown;

/// `report.md`: Table II with its intervals, mean ± std over repeats and the spread between layouts
/// and repeats, the comparison with a baseline (its maps linked by `MapLinks`), the episodes and
/// the event log.
pub fn markdown(
    report: &SuiteReport,
    baseline: Option<(&Comparison, &MapLinks)>,
    figures: &[(String, String)],
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Suite `{}`\n", report.suite);
    let _ = writeln!(
        md,
        "{} episodes ({} repeat(s)); predictor(s): {}; suite identity `{}`.\n",
        report.episodes.len(),
        report.repeats,
        report.predictors(),
        report.suite_identity
    );
    // The kinematic baseline body goes unsaid, so reports made before there was a choice read
    // alike.
    if report.episodes.iter().any(|e| !e.backend.is_kinematic()) {
        let _ = writeln!(md, "Robot body: {} (`[robot] backend`).\n", report.backends());
    }
    let _ = writeln!(md, "## Table II\n\n{}", report.table.to_markdown());
    if report.table.rows.iter().any(|r| r.interventions_per_min_ci.is_some()) {
        let _ = writeln!(
            md,
            "95% CI: a percentile bootstrap over episodes, {} resamples with a fixed seed \
             (`egonav_score::stats`); — for a row of one episode. Few episodes make it too narrow.",
            egonav_score::stats::RESAMPLES
        );
        let _ = writeln!(md, "\n## How many episodes\n\n{}", power_markdown(report));
    }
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
        if !report.spread.is_empty() {
            let _ = writeln!(md, "\n{}", spread_markdown(report));
        }
    }
    if let Some((comparison, links)) = baseline {
        let _ = writeln!(md, "\n## Against the baseline\n\n{}", comparison.markdown(links, "##"));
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

/// The spread of per-episode rates between layouts and between repeats.
fn spread_markdown(report: &SuiteReport) -> String {
    let mut md = String::from(
        "## Spread: between layouts and between repeats\n\n\
         Per-episode rates, a one-way analysis of variance with the layout (scenario and seed) as the \
         group: the standard deviation of the layouts' true rates, that of repeats of one layout \
         (sensor noise, latency, pedestrians, the sampler), and the share of the variance between \
         layouts.\n\n\
         | | Layouts | Episodes | Interventions/min: SD layouts | SD repeats | Share layouts | \
         Autonomous %: SD layouts | SD repeats | Share layouts |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &report.spread {
        let (a, b) = (&r.interventions_per_min, &r.autonomous_pct);
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.2} | {:.2} | {:.0}% | {:.1} | {:.1} | {:.0}% |",
            r.name,
            a.groups,
            a.observations,
            a.between.sqrt(),
            a.within.sqrt(),
            100.0 * a.between_share(),
            b.between.sqrt(),
            b.within.sqrt(),
            100.0 * b.between_share()
        );
    }
    md
}

/// The episodes each row needs to detect a change in interventions/min at 80% power: the
/// suite's tolerance (the smallest change that matters) and 0.5 and 1 per minute.
fn power_markdown(report: &SuiteReport) -> String {
    let mut deltas = vec![0.5, 1.0];
    let tolerance = report.tolerance.interventions_per_min;
    if tolerance > 0.0 && !deltas.iter().any(|d| (d - tolerance).abs() < 1e-9) {
        deltas.push(tolerance);
        deltas.sort_by(f64::total_cmp);
    }
    let mut md = String::from(
        "From each row's 95% interval (the normal approximation, `egonav_score::stats::episodes_for_power`): \
         the episodes each of two runs needs for a two-sided 5% test to find a change in interventions/min \
         with 80% power, the runs' episodes drawn independently. Two runs of the same episodes compared \
         pairwise (`--baseline`, `egonav report compare`, whose comparison gives the paired count) need \
         fewer.\n\n",
    );
    let heads: Vec<String> = deltas.iter().map(|d| format!("±{d}/min")).collect();
    let _ =
        writeln!(md, "| Row | Episodes | {} |\n|---|---|{}", heads.join(" | "), "---|".repeat(deltas.len()));
    for row in &report.table.rows {
        let Some(ci) = row.interventions_per_min_ci else { continue };
        let cells: Vec<String> = deltas
            .iter()
            .map(|d| {
                egonav_score::stats::episodes_for_power(ci, row.episodes, *d, false)
                    .map_or("— (no spread)".into(), |n| n.to_string())
            })
            .collect();
        let _ = writeln!(md, "| {} | {} | {} |", row.name, row.episodes, cells.join(" | "));
    }
    md
}

/// Per category and in total: the delivered batches and the executed plans by ground truth, and
/// the tuning metrics (cluster switches, tracking, the latency estimate's error, the commands'
/// jerk and yaw-rate reversals).
fn plans_markdown(report: &SuiteReport) -> String {
    let sum = |keep: &dyn Fn(&EpisodeResult) -> bool| {
        PlanStats::of_episodes(report.episodes.iter().filter(|e| keep(e)))
    };
    let mut columns: Vec<(&str, (PlanStats, f64))> =
        categories(report).into_iter().map(|c| (c.title(), sum(&|e| e.score.category == c))).collect();
    columns.push(("Total", sum(&|_| true)));
    let pct = |n: u64, of: u64| {
        if of == 0 { String::new() } else { format!("{:.1}", 100.0 * n as f64 / of as f64) }
    };
    let mut md = String::new();
    let names: Vec<&str> = columns.iter().map(|c| c.0).collect();
    let _ = writeln!(md, "| | {} |\n|---|{}", names.join(" | "), "---|".repeat(columns.len()));
    let mut line = |label: &str, cell: &dyn Fn(&PlanStats, f64) -> String| {
        let cells: Vec<String> = columns.iter().map(|(_, (s, min))| cell(s, *min)).collect();
        let _ = writeln!(md, "| {label} | {} |", cells.join(" | "));
    };
    line("Batches delivered", &|s, _| s.batches.to_string());
    line("No candidate free by ground truth (%)", &|s, _| pct(s.none_free_gt, s.batches));
    line("No candidate kept by the filter (%)", &|s, _| pct(s.none_free_vm, s.batches));
    line("Plans executed", &|s, _| s.executed.to_string());
    let bins = ["overlapping", "0–5 cm", "5–15 cm", "15–30 cm", "30–50 cm", "≥ 50 cm"];
    for (k, bin) in bins.iter().enumerate() {
        let label = format!("Executed, margin by ground truth {bin} (%)");
        line(&label, &|s, _| pct(s.executed_margin.get(k).copied().unwrap_or(0), s.executed));
    }
    line("Cluster switches between consecutive plans (%)", &|s, _| pct(s.cluster_switches, s.executed));
    line("Cluster switches per minute", &|s, min| {
        s.cluster_switches_per_min(min).map_or(String::new(), |v| format!("{v:.2}"))
    });
    for (k, after) in TRACKING_AFTER_S.iter().enumerate() {
        let label = format!("Tracking: off the plan {after} s after it arrived, mean (m)");
        line(&label, &|s, _| s.tracking_m()[k].map_or(String::new(), |m| format!("{m:.3}")));
    }
    for (k, after) in TRACKING_AFTER_S.iter().enumerate() {
        let label = format!("Tracking: off the plan's path {after} s after it arrived, mean (m)");
        line(&label, &|s, _| s.path_off_m()[k].map_or(String::new(), |m| format!("{m:.3}")));
    }
    line("Latency estimate's error, mean (ms)", &|s, _| {
        s.latency_error_mean_ms().map_or(String::new(), |v| format!("{v:.0}"))
    });
    line("Commanded forward jerk, mean absolute (m/s³)", &|s, _| {
        s.command_jerk_m_s3().map_or(String::new(), |v| format!("{v:.2}"))
    });
    line("Commanded yaw-rate reversals per minute", &|s, min| {
        s.yaw_reversals_per_min(min).map_or(String::new(), |v| format!("{v:.2}"))
    });
    md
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
