//! Suites end to end with the constant-velocity baseline: determinism across `--jobs` and shards,
//! the baseline check, and the report formats.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use egonav_bench::paths::AllowedRoots;
use egonav_bench::suite::{MapLinks, Side, Tolerance, Verdict, compare, junit, markdown};
use egonav_bench::{BaselineFactory, Shard, Suite, SuiteReport, run_suite};

/// Loads a suite from a temp dir whose scenarios name the repository's scenes (outside the temp
/// dir's own bench folder, so they are allowed explicitly).
fn load(path: &Path, params: &egonav_bench::suite::Params) -> egonav_bench::Result<Suite> {
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
    Suite::load_in(path, params, &AllowedRoots::for_file(path).allow(&scenes)?)
}

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes").canonicalize().unwrap()
}

/// A suite of two short scenarios (a room and a corridor with people), two seeds each.
fn suite_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (name, scene) in [("room", "office"), ("people", "dynamic_pedestrians")] {
        let text = format!(
            "name = \"{name}\"\nscene = \"{}\"\nduration_s = 3.0\n[stack]\npredictor = \"constant-velocity\"\nsamples = 24\n",
            scenes().join(format!("{scene}.toml")).display()
        );
        std::fs::write(dir.path().join(format!("{name}.toml")), text).unwrap();
    }
    std::fs::write(
        dir.path().join("suite.toml"),
        "name = \"tiny\"\n[[episodes]]\nscenario = \"room.toml\"\nseeds = [0, 1]\n\
         [[episodes]]\nscenario = \"people.toml\"\nseeds = [2]\n",
    )
    .unwrap();
    dir
}

fn run(suite: &Suite, shard: Option<Shard>, jobs: usize) -> SuiteReport {
    run_suite(suite, shard, jobs, &BaselineFactory, &|_, _| {}).unwrap().0
}

#[test]
fn the_same_suite_gives_byte_identical_reports_across_jobs_and_merged_shards() {
    let dir = suite_dir();
    let suite = load(&dir.path().join("suite.toml"), &[]).unwrap();
    assert_eq!(suite.episodes().len(), 3);
    let one = run(&suite, None, 1).to_json();
    let two = run(&suite, None, 2).to_json();
    assert_eq!(one, two, "--jobs 1 and --jobs 2");
    assert!(!one.contains("\"faults\""), "no faults, no fault keys: the report keeps its old form");
    let parts: Vec<(PathBuf, SuiteReport)> = (0..2)
        .map(|i| (PathBuf::from(format!("shard{i}")), run(&suite, Some(Shard { index: i, count: 2 }), 1)))
        .collect();
    assert_eq!(parts[0].1.episodes.len(), 2);
    assert!(parts[0].1.to_json().contains("\"shard\""));
    let merged = SuiteReport::merge(parts.clone()).unwrap().to_json();
    assert_eq!(one, merged, "shards merged");
    // A report read back is the same report.
    let path = dir.path().join("report.json");
    std::fs::write(&path, &one).unwrap();
    assert_eq!(SuiteReport::read(&path).unwrap().to_json(), one);
    // Merging refuses a missing shard and a duplicated one.
    assert!(SuiteReport::merge(parts[..1].to_vec()).unwrap_err().to_string().contains("missing"));
    let dup = vec![parts[0].clone(), parts[0].clone(), parts[1].clone()];
    assert!(SuiteReport::merge(dup).is_err());
}

#[test]
fn a_regression_against_the_baseline_fails_its_check_and_junit_says_so() {
    let dir = suite_dir();
    let suite = load(&dir.path().join("suite.toml"), &[]).unwrap();
    let report = run(&suite, None, 2);
    let side = |report| Side { path: Path::new("report.json"), report };
    let tolerance = Tolerance::default();
    let same = compare(side(&report), side(&report), &tolerance).unwrap();
    assert_eq!(same.matched, 3);
    assert!(same.passed() && same.changed.is_empty());
    assert!(same.metrics().all(|(row, _, d)| d.change == 0.0
        && (d.verdict == Verdict::NoSignificantChange
            || (row == "dynamic" && d.verdict == Verdict::TooFewEpisodes))));
    // One takeover more in every episode: 20 more per minute in 3 s episodes.
    let mut worse = report.clone();
    for e in &mut worse.episodes {
        let t = egonav_score::Takeover {
            t: 1.0,
            duration_s: 1.0,
            cause: "contact".into(),
            hit: Some("wall".into()),
            position: None,
            stage: None,
        };
        e.score.takeovers.push(t);
    }
    let checks = compare(side(&report), side(&worse), &tolerance).unwrap();
    let total = checks.rows.iter().find(|r| r.name == "total").unwrap();
    assert_eq!(total.interventions_per_min.verdict, Verdict::Regressed);
    assert!(total.interventions_per_min.fails && total.autonomous_pct.fails, "{total:?}");
    assert!(!checks.passed());
    assert_eq!(checks.changed.len(), 3, "every episode rose by one");
    let xml = junit(&worse, Some(&checks));
    assert!(xml.contains("<failure message=\"total interventions_per_min"), "{xml}");
    assert!(xml.contains("classname=\"episode.static\" name=\"room/seed0/repeat0\""));
    let md = markdown(&worse, Some((&checks, &MapLinks::default())), &[]);
    assert!(md.contains("**regressed** (fails)") && md.contains("| Interventions/min |"), "{md}");
    assert!(md.contains("| room/seed0/repeat0 | static |"), "{md}");
}

/// Repeats of one layout draw their sensor noise, locomotion, pedestrians and latency anew (every
/// stream's seed names the repeat), so the report can split the spread between layouts and
/// repeats; repeat 0 is the episode a run without repeats has.
#[test]
fn repeats_draw_anew_and_the_report_splits_the_spread() {
    let dir = suite_dir();
    let short = [("duration_s".to_string(), "1.5".to_string())];
    let mut suite = load(&dir.path().join("suite.toml"), &short).unwrap();
    let single = run(&suite, None, 2);
    suite.repeats = 2;
    let report = run(&suite, None, 2);
    assert_eq!(report.episodes.len(), 6);
    for (pair, alone) in report.episodes.chunks(2).zip(&single.episodes) {
        assert_eq!((pair[0].id.repeat, pair[1].id.repeat), (0, 1));
        assert_ne!(pair[0].path, pair[1].path, "{}: the repeats walked the same path", pair[0].id.label());
        assert_eq!(pair[0].score, alone.score, "{}", alone.id.label());
        assert_eq!(pair[0].path, alone.path, "{}", alone.id.label());
    }
    assert!(single.spread.is_empty() && !single.to_json().contains("\"spread\""));
    // Two room layouts (static) and three in all; the corridor with people has one.
    let names: Vec<&str> = report.spread.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(names, ["static", "total"]);
    assert!(markdown(&report, None, &[]).contains("## Spread: between layouts and between repeats"));
}

#[test]
fn params_override_every_scenario_and_bad_ones_name_the_key() {
    let dir = suite_dir();
    let path = dir.path().join("suite.toml");
    let p = [("duration_s".to_string(), "2.0".to_string())];
    let suite = load(&path, &p).unwrap();
    assert!(suite.entries.iter().all(|e| (e.scenario.duration_s - 2.0).abs() < 1e-12));
    assert_ne!(suite.identity(), load(&path, &[]).unwrap().identity());
    let bad = [("stack.rhc.momentum_wait".to_string(), "1".to_string())];
    let err = load(&path, &bad).unwrap_err().to_string();
    assert!(err.contains("stack.rhc.momentum_wait"), "{err}");
}

#[test]
fn shards_come_from_the_arguments_or_the_batch_scheduler() {
    let none = |_: &str| None;
    assert_eq!(Shard::parse("1/3", &none).unwrap(), Shard { index: 1, count: 3 });
    assert!(Shard::parse("3/3", &none).is_err());
    assert!(Shard::parse("4", &none).unwrap_err().contains("JOB_COMPLETION_INDEX"));
    let k8s = |k: &str| (k == "JOB_COMPLETION_INDEX").then(|| "2".to_string());
    assert_eq!(Shard::parse("4", &k8s).unwrap(), Shard { index: 2, count: 4 });
    let slurm = |k: &str| match k {
        "SLURM_ARRAY_TASK_ID" => Some("7".to_string()),
        "SLURM_ARRAY_TASK_MIN" => Some("5".to_string()),
        "SLURM_ARRAY_TASK_COUNT" => Some("3".to_string()),
        _ => None,
    };
    assert_eq!(Shard::parse("auto", &slurm).unwrap(), Shard { index: 2, count: 3 });
}

#[test]
fn the_soak_suite_walks_fifty_pedestrians_for_ten_minutes() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/soak.toml");
    let suite = Suite::load(&path, &[]).unwrap();
    assert_eq!(suite.episodes().len(), 4);
    for entry in &suite.entries {
        assert_eq!(entry.scenario.duration_s, 600.0);
        for &seed in &entry.seeds {
            // Streams and people walking alone spawn one after another (all 50 out within 20 s).
            let people: u32 = entry.scenario.scene(seed).unwrap().pedestrians.iter().map(|p| p.count).sum();
            assert_eq!(people, 50, "seed {seed}");
        }
    }
}

/// The (scenario, seed, duration in ms) of every episode of a shipped suite whose scenario
/// passes `keep`, sorted.
fn shipped(name: &str, keep: impl Fn(&egonav_bench::Scenario) -> bool) -> Vec<(String, u64, u64)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios").join(name);
    let suite = Suite::load(&path, &[]).unwrap();
    let mut out: Vec<(String, u64, u64)> = suite
        .entries
        .iter()
        .filter(|e| keep(&e.scenario))
        .flat_map(|e| {
            e.seeds.iter().map(|s| (e.scenario.name.clone(), *s, (e.scenario.duration_s * 1e3) as u64))
        })
        .collect();
    out.sort();
    out
}

#[test]
fn the_field_trial_subsets_are_the_field_trials_episodes_of_their_category() {
    let all = shipped("field-trials.toml", |_| true);
    assert_eq!(all.len(), 39);
    let minutes = all.iter().map(|e| e.2).sum::<u64>() as f64 / 60e3;
    assert!((minutes - 37.5).abs() < 1e-9, "{minutes} min");
    for (subset, category, count) in [
        ("field-trials-static.toml", egonav_score::Category::Static, 12),
        ("field-trials-corridor.toml", egonav_score::Category::Corridor, 12),
        ("field-trials-glass.toml", egonav_score::Category::Glass, 6),
        ("field-trials-dynamic.toml", egonav_score::Category::Dynamic, 9),
    ] {
        let expected = shipped("field-trials.toml", |s| s.category == category);
        assert_eq!(expected.len(), count, "{subset}");
        assert_eq!(shipped(subset, |_| true), expected, "{subset}");
    }
    let junctions =
        shipped("field-trials.toml", |s| ["corridor_t", "corridor_loop"].contains(&s.name.as_str()));
    assert_eq!(junctions.len(), 6);
    assert_eq!(shipped("field-trials-junctions.toml", |_| true), junctions);
}

/// Every scenario of the shipped suite `name` generates its scene at each of its seeds.
fn every_layout_generates(name: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios").join(name);
    for entry in &Suite::load(&path, &[]).unwrap().entries {
        for &seed in &entry.seeds {
            entry
                .scenario
                .scene(seed)
                .unwrap_or_else(|e| panic!("{name}: {} seed {seed}: {e}", entry.scenario.name));
        }
    }
}

/// The new-seed suites are the field trials' mix (the same scenarios and durations, episode for
/// episode) on layouts that no training walk (seeds 0–8, `ci/train-default`) and no field-trial
/// episode used, the second set (2000 and up) none of the first's (1000 and up), and every one of
/// them generates.
#[test]
fn the_new_seed_suites_are_the_field_trials_on_unseen_layouts() {
    let old = shipped("field-trials.toml", |_| true);
    let shape = |v: &[(String, u64, u64)]| v.iter().map(|e| (e.0.clone(), e.2)).collect::<Vec<_>>();
    for (name, seeds) in
        [("field-trials-new-seeds.toml", 1000..2000), ("field-trials-seeds-2000.toml", 2000..3000)]
    {
        let new = shipped(name, |_| true);
        assert_eq!(shape(&old), shape(&new), "{name}");
        assert!(new.iter().all(|e| seeds.contains(&e.1)), "{name}: {new:?}");
        every_layout_generates(name);
    }
}

/// The tuning suites use layouts no training walk (seeds 0–8), no field-trial episode (0–3) and
/// no new-seed episode (1000 and up) used, every one generates, and the momentum suite's panel
/// hall has its three panels across the centre line.
#[test]
fn the_tuning_suites_use_their_own_layouts_and_load() {
    for (name, episodes) in
        [("tune-momentum.toml", 30), ("tune-latency.toml", 6), ("tune-latency-normal.toml", 6)]
    {
        let all = shipped(name, |_| true);
        assert_eq!(all.len(), episodes, "{name}");
        assert!(all.iter().all(|e| (100..1000).contains(&e.1) && e.2 == 30_000), "{name}: {all:?}");
        every_layout_generates(name);
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/tune-momentum.toml");
    let suite = Suite::load(&path, &[]).unwrap();
    let panels = suite.entries.iter().find(|e| e.scenario.name == "tune_panels").unwrap();
    let across: Vec<f32> = panels
        .scenario
        .scene_spec
        .walls
        .iter()
        .filter(|w| w.from[0] == w.to[0] && w.from[1] == -w.to[1])
        .map(|w| w.from[0])
        .collect();
    assert_eq!(across, [6.0, 12.0, 18.0]);
}
