//! The paired comparison on synthetic reports (no simulation: fast): noise alone is no significant
//! change, a handicapped stack is a regression that fails the check, and reports that cannot be
//! compared are refused naming what differs.

#![allow(clippy::unwrap_used)]

use std::path::Path;

use egonav_bench::suite::{Side, Tolerance, Verdict, compare};
use egonav_bench::{EpisodeId, EpisodeResult, SuiteReport};
use egonav_score::stats::SplitMix64;
use egonav_score::{Category, EpisodeScore, Takeover};

/// Layouts per category, repeats per layout, and an episode's length.
const LAYOUTS: u64 = 8;
const REPEATS: u32 = 2;
const EPISODE_S: f64 = 60.0;

/// A Poisson draw (Knuth's product of uniforms; small means only).
fn poisson(rng: &mut SplitMix64, mean: f64) -> usize {
    let limit = (-mean).exp();
    let (mut n, mut p) = (0, 1.0);
    loop {
        p *= (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        if p <= limit {
            return n;
        }
        n += 1;
    }
}

/// A suite's episodes: every category has `LAYOUTS` layouts of their own difficulty (0.3 to 2.4
/// interventions per minute), each run `REPEATS` times; a run draws its interventions from
/// `draws` around each layout's rate times `handicap`, plus `extra` per minute.
fn run(draws: u64, handicap: f64, extra: f64) -> SuiteReport {
    let mut layouts = SplitMix64::new(1);
    let mut rng = SplitMix64::new(draws);
    let mut episodes = Vec::new();
    for category in Category::ALL {
        for seed in 0..LAYOUTS {
            let rate = 0.3 + 2.1 * (layouts.below(1000) as f64 / 1000.0);
            for repeat in 0..REPEATS {
                let n = poisson(&mut rng, (rate * handicap + extra) * EPISODE_S / 60.0);
                episodes.push(episode(episodes.len(), category, seed, repeat, n));
            }
        }
    }
    SuiteReport::of_episodes("synthetic", "0000000000000001", REPEATS, Tolerance::default(), episodes)
}

fn episode(index: usize, category: Category, seed: u64, repeat: u32, interventions: usize) -> EpisodeResult {
    let takeover = |i: usize| Takeover {
        t: 5.0 + 3.5 * i as f64,
        duration_s: 3.0,
        cause: "contact".into(),
        hit: Some("wall".into()),
        position: None,
        stage: None,
    };
    let score = EpisodeScore {
        category,
        duration_s: EPISODE_S,
        distance_m: 30.0,
        takeovers: (0..interventions).map(takeover).collect(),
    };
    let id = EpisodeId { index, scenario: category.name().into(), seed, repeat };
    EpisodeResult { ticks: 1200, batches: 60, ..EpisodeResult::scored(id, "synthetic", score) }
}

fn sides<'a>(base: &'a SuiteReport, new: &'a SuiteReport) -> (Side<'a>, Side<'a>) {
    (
        Side { path: Path::new("base/report.json"), report: base },
        Side { path: Path::new("new/report.json"), report: new },
    )
}

#[test]
fn noise_alone_is_no_significant_change() {
    let base = run(10, 1.0, 0.0);
    let other_draws = run(11, 1.0, 0.0);
    let (b, n) = sides(&base, &other_draws);
    let c = compare(b, n, &Tolerance::default()).unwrap();
    assert_eq!(c.matched, 64);
    assert!(!c.changed.is_empty(), "the draws differ episode by episode");
    for r in &c.rows {
        for d in [&r.interventions_per_min, &r.autonomous_pct] {
            assert_eq!(d.verdict, Verdict::NoSignificantChange, "{}: {d:?}", r.name);
        }
    }
    assert!(c.passed(), "{:?}", c.failure_lines());
    // The paired interval of the total is narrower than the base's own interval.
    let total = c.rows.iter().find(|r| r.name == "total").unwrap();
    let [lo, hi] = total.interventions_per_min.interval.unwrap();
    let [blo, bhi] = base.table.row("total").unwrap().interventions_per_min_ci.unwrap();
    assert!(lo < 0.0 && 0.0 < hi && hi - lo < 1.5 * (bhi - blo), "{lo} {hi} against {blo} {bhi}");
}

#[test]
fn a_handicapped_stack_regresses_and_fails_the_check() {
    let base = run(10, 1.0, 0.0);
    // Twice the interventions and one more every two minutes everywhere: a controller without its
    // collision radius.
    let handicapped = run(11, 2.0, 0.5);
    let (b, n) = sides(&base, &handicapped);
    let c = compare(b, n, &Tolerance::default()).unwrap();
    let total = c.rows.iter().find(|r| r.name == "total").unwrap();
    assert_eq!(total.interventions_per_min.verdict, Verdict::Regressed, "{total:?}");
    assert_eq!(total.autonomous_pct.verdict, Verdict::Regressed, "{total:?}");
    assert!(total.interventions_per_min.fails && total.autonomous_pct.fails);
    assert!(!c.passed());
    assert!(c.failure_lines().iter().any(|l| l.starts_with("regression: total interventions_per_min")));
    // The most changed episodes first, rises before falls of the same size, at most ten.
    assert_eq!(c.changed.len(), 10);
    let rise =
        |e: &egonav_bench::suite::EpisodeChange| e.new_interventions as i64 - e.base_interventions as i64;
    assert!(c.changed.windows(2).all(|w| rise(&w[0]).abs() >= rise(&w[1]).abs()));
    // The other way round it is an improvement, and passes.
    let (b, n) = sides(&handicapped, &base);
    let back = compare(b, n, &Tolerance::default()).unwrap();
    let total = back.rows.iter().find(|r| r.name == "total").unwrap();
    assert_eq!(total.interventions_per_min.verdict, Verdict::Improved);
    assert!(back.passed());
    // A tolerance above the change: significant, reported, not failed.
    let wide = Tolerance { interventions_per_min: 10.0, autonomous_pct: 50.0 };
    let (b, n) = sides(&base, &handicapped);
    let c = compare(b, n, &wide).unwrap();
    assert!(c.passed() && c.metrics().any(|(_, _, d)| d.verdict == Verdict::Regressed));
}

#[test]
fn reports_that_cannot_be_compared_are_refused_naming_what_differs() {
    let base = run(10, 1.0, 0.0);
    let mut other = run(11, 1.0, 0.0);
    other.suite = "ci".into();
    let (b, n) = sides(&base, &other);
    let e = compare(b, n, &Tolerance::default()).unwrap_err().to_string();
    assert!(
        e.contains("new/report.json") && e.contains("suite = \"ci\"") && e.contains("\"synthetic\""),
        "{e}"
    );
    // One episode fewer, and one with another repeat.
    let mut fewer = run(11, 1.0, 0.0);
    fewer.episodes.pop();
    fewer.episodes[0].id.repeat = 7;
    let (b, n) = sides(&base, &fewer);
    let e = compare(b, n, &Tolerance::default()).unwrap_err().to_string();
    assert!(e.contains("episodes = "), "{e}");
    assert!(e.contains("1 only here: static/seed0/repeat7"), "{e}");
    assert!(e.contains("2 only in the base: dynamic/seed7/repeat1, static/seed0/repeat0"), "{e}");
    // A shard's partial report.
    let mut shard = run(11, 1.0, 0.0);
    shard.shard = Some(egonav_bench::Shard { index: 0, count: 2 });
    let (b, n) = sides(&base, &shard);
    let e = compare(b, n, &Tolerance::default()).unwrap_err().to_string();
    assert!(e.contains("shard = 0/2") && e.contains("report merge"), "{e}");
    // Reports of old (no intervals in the table) still compare: the episodes decide.
    let mut old = base.clone();
    for r in &mut old.table.rows {
        r.interventions_per_min_ci = None;
        r.autonomous_pct_ci = None;
    }
    let json = old.to_json();
    assert!(!json.contains("_ci"));
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("old.json"), json).unwrap();
    let read = SuiteReport::read(&tmp.path().join("old.json")).unwrap();
    let (b, n) = sides(&read, &base);
    assert!(compare(b, n, &Tolerance::default()).unwrap().passed());
}

/// Repeats of the same layouts: the report says how much of the spread is between layouts.
#[test]
fn reports_with_repeats_split_the_spread_between_layouts_and_repeats() {
    let report = run(10, 1.0, 0.0);
    let total = report.spread.iter().find(|r| r.name == "total").unwrap();
    assert_eq!((total.interventions_per_min.groups, total.interventions_per_min.observations), (32, 64));
    let share = total.interventions_per_min.between_share();
    assert!(share > 0.0 && share < 1.0, "{share}");
    assert_eq!(report.spread.len(), 5, "four categories and the total");
    let md = egonav_bench::suite::markdown(&report, None, &[]);
    assert!(md.contains("## Spread: between layouts and between repeats"), "{md}");
    assert!(md.contains("| Interventions/min, 95% CI | ["), "{md}");
}
