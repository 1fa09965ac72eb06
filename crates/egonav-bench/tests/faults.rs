//! Fault injection end to end with the constant-velocity baseline: a short suite with every fault
//! kind runs without a panic, every safe stop due comes within 0.2 s of the data going stale or
//! invalid and the robot walks on by itself; a faulted suite gives the same report bit for bit
//! across `--jobs` and merged shards.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use egonav_bench::faults::{FaultKind, SAFE_STOP_DEADLINE_S};
use egonav_bench::paths::AllowedRoots;
use egonav_bench::suite::{junit, markdown};
use egonav_bench::{BaselineFactory, Shard, Suite, SuiteReport, run_suite};

fn kind(name: &str) -> FaultKind {
    FaultKind::named(name).unwrap()
}

/// Loads a suite from a temp dir whose scenarios name the repository's scenes (outside the temp
/// dir's own bench folder, so they are allowed explicitly).
fn load(path: &Path, params: &egonav_bench::suite::Params) -> egonav_bench::Result<Suite> {
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
    Suite::load_in(path, params, &AllowedRoots::for_file(path).allow(&scenes)?)
}

fn scene(name: &str) -> String {
    let p: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes").join(format!("{name}.toml"));
    p.canonicalize().unwrap().display().to_string()
}

/// Short scenarios covering every fault kind, and a suite of them (all, or the first `n`).
fn suite_dir(n: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let corridor = scene("corridor_straight");
    let scenarios: [(&str, String, f64, &str); 6] = [
        (
            "camera",
            corridor.clone(),
            8.0,
            "[faults.sensor_stall]\nat_s = [2.5]\nduration_s = 1.2\n\
             [faults.frame_repeat]\nat_s = [4.3]\nduration_s = 0.8\n\
             [faults.drop_burst]\nat_s = [5.9]\nduration_s = 0.8\n",
        ),
        (
            "odometry",
            corridor.clone(),
            8.0,
            "[faults.sensor_stall]\nat_s = [2.5]\nduration_s = 1.0\ncamera = false\nodometry = true\n\
             [faults.odometry_jump]\nat_s = [5.5]\ntranslation_m = 0.5\nyaw_deg = 15.0\n",
        ),
        (
            "predictor",
            scene("dynamic_pedestrians"),
            10.5,
            "[pedestrians]\nenabled = false\n[faults.latency_spike]\nat_s = [2.0]\nseconds = 2.0\n\
             [faults.non_finite_prediction]\nat_s = [6.0]\nduration_s = 0.8\n\
             [faults.predictor_error]\nat_s = [8.0]\nduration_s = 0.8\n",
        ),
        (
            "depth",
            corridor.clone(),
            8.0,
            "[faults.depth_holes]\nat_s = [2.5]\nduration_s = 1.0\nfraction = 1.0\n\
             [faults.frame_delay]\nat_s = [5.0]\nduration_s = 1.5\ndelay_s = 0.7\njitter_s = 0.05\n\
             [faults.frame_drops]\nrate = 0.2\nfrom_s = 0.5\nuntil_s = 2.0\n",
        ),
        (
            "person",
            scene("dynamic_pedestrians"),
            8.0,
            "[pedestrians]\nenabled = false\n[faults.step_out]\nat_s = [3.0]\nahead_m = 1.5\nside = \"left\"\n",
        ),
        (
            "door",
            corridor,
            10.0,
            // The recovery's old 3 m probe: with the shipped 6 m one the baseline, which finds
            // nothing free at the corridor's start with the door 4 m ahead, turns off to the side
            // (measured: it ends 0.6 m off the axis at x = 1.8, never within 2.5 m of the door);
            // this test is about the fault, not the recovery (issue 18's note has it). Likewise
            // the paper's every-frame buffer: with keyframes by place the baseline never came
            // within 2.5 m of the door here, so the fault was never injected.
            "keyframes = \"every\"\n[stack.rhc]\nrecovery_probe_m = 3.0\n\
             [[doors.add]]\nat = [5.0, 0.0]\nwall_deg = 90.0\nwidth = 2.2\nmode = \"open\"\n\
             [faults.door_close]\ndoor = 0\nwithin_m = 2.5\nduration_s = 3.0\n",
        ),
    ];
    let mut suite = String::from("name = \"faults-test\"\n");
    for (name, scene, seconds, faults) in scenarios.iter().take(n) {
        let text = format!(
            "name = \"{name}\"\nscene = \"{scene}\"\nduration_s = {seconds}\n\
             [stack]\npredictor = \"constant-velocity\"\nsamples = 24\n{faults}"
        );
        std::fs::write(dir.path().join(format!("{name}.toml")), text).unwrap();
        suite += &format!("[[episodes]]\nscenario = \"{name}.toml\"\n");
    }
    std::fs::write(dir.path().join("suite.toml"), suite).unwrap();
    dir
}

fn run(suite: &Suite, shard: Option<Shard>, jobs: usize) -> SuiteReport {
    run_suite(suite, shard, jobs, &BaselineFactory, &|_, _| {}).unwrap().0
}

#[test]
fn every_fault_kind_is_injected_and_each_safe_stop_comes_in_time_and_ends_by_itself() {
    let dir = suite_dir(6);
    let suite = load(&dir.path().join("suite.toml"), &[]).unwrap();
    let report = run(&suite, None, 2);
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    assert_eq!(report.panics(), 0);
    let kinds: Vec<FaultKind> = report.faults.iter().map(|r| r.kind).collect();
    for kind in FaultKind::all() {
        if kind != self::kind("odometry_drift") {
            assert!(kinds.contains(&kind), "{kind:?} injected: {kinds:?}");
        }
    }
    // Each of these makes the data stale or invalid at least once: a stop was due.
    for kind in [
        kind("drop_burst"),
        kind("frame_repeat"),
        kind("frame_delay"),
        kind("sensor_stall"),
        kind("odometry_jump"),
        kind("depth_holes"),
        kind("latency_spike"),
        kind("non_finite_prediction"),
        kind("predictor_error"),
    ] {
        let row = report.faults.iter().find(|r| r.kind == kind).unwrap();
        assert!(row.went_bad >= 1, "{row:?}");
        assert_eq!(row.stopped_in_time, row.went_bad, "{row:?}");
        assert!(row.stop_max_s.unwrap() <= SAFE_STOP_DEADLINE_S + 1e-9, "{row:?}");
    }
    assert!(report.safe_stops_in_time());
    for e in &report.episodes {
        for f in &e.faults {
            if f.bad_s.is_some() {
                assert_eq!(f.met_deadline(), Some(true), "{}: {f:?}", e.id.label());
                assert_eq!(f.moving_while_bad_ticks, 0, "{f:?}");
                let recovery = f.recovery_s().unwrap_or(f64::INFINITY);
                assert!(recovery < 2.0, "{}: resumes by itself: {f:?}", e.id.label());
            }
        }
        assert!(e.score.distance_m > 1.0, "{} walks: {:?}", e.id.label(), e.score);
    }
    let event = |scenario: &str, kind: FaultKind| {
        let e = report.episodes.iter().find(|e| e.id.scenario == scenario).unwrap();
        e.faults.iter().find(|f| f.kind == kind).unwrap().clone()
    };
    // Stale from the threshold on: the stall's last frame came at 2.45 s, stale 0.5 s later.
    let stall = event("camera", kind("sensor_stall"));
    assert!((stall.bad_s.unwrap() - 2.95).abs() < 1e-6, "{stall:?}");
    assert_eq!(stall.stop_cause.as_deref(), Some("stale_sensors"));
    // The same frame again, its stamp unchanged: the stack sees nothing newer, so it stops.
    let repeat = event("camera", kind("frame_repeat"));
    assert_eq!(repeat.stop_cause.as_deref(), Some("stale_sensors"), "{repeat:?}");
    assert!(
        repeat.bad_s.unwrap() > 4.3 + 0.5 - 1e-9 && repeat.detail.contains("frames repeated"),
        "{repeat:?}"
    );
    // A burst shorter than the threshold plus a frame would not count; this one does.
    assert_eq!(event("odometry", kind("sensor_stall")).stop_cause.as_deref(), Some("stale_pose"));
    let jump = event("odometry", kind("odometry_jump"));
    assert_eq!(
        (jump.bad_s, jump.stop_s, jump.stop_cause.as_deref()),
        (Some(5.5), Some(5.5), Some("pose_jump"))
    );
    assert_eq!(event("predictor", kind("latency_spike")).stop_cause.as_deref(), Some("stale_plan"));
    assert_eq!(event("predictor", kind("predictor_error")).stop_cause.as_deref(), Some("predictor_failed"));
    assert_eq!(event("depth", kind("depth_holes")).stop_cause.as_deref(), Some("stale_sensors"));
    // 20% random losses over 1.5 s never leave the stack without a fresh frame for 0.5 s.
    assert_eq!(event("depth", kind("frame_drops")).bad_s, None);
    // The hazards happened where they should: a person came, the door closed near the robot.
    let person = event("person", kind("step_out"));
    assert!(person.start_s >= 3.0 && person.end_s > person.start_s, "{person:?}");
    let door = event("door", kind("door_close"));
    assert!(door.start_s.is_finite() && (door.end_s - door.start_s - 3.0).abs() < 1e-9, "{door:?}");
    let path = &report.episodes.iter().find(|e| e.id.scenario == "door").unwrap().path;
    let x_at_close = path.iter().rev().find(|p| p[0] <= door.start_s).unwrap()[1];
    assert!(x_at_close > 5.0 - 2.5 - 1.0 && x_at_close < 5.0, "the robot was near the door: {x_at_close}");
    // The reports say so.
    let md = markdown(&report, None, &[]);
    assert!(
        md.contains("## Faults") && md.contains("| sensor_stall |") && md.contains("all in time"),
        "{md}"
    );
    let xml = junit(&report, None);
    assert!(xml.contains("classname=\"fault.latency_spike\" name=\"safe_stop\"></testcase>"), "{xml}");
}

#[test]
fn a_faulted_suite_gives_byte_identical_reports_across_jobs_and_merged_shards() {
    let dir = suite_dir(3);
    let suite = load(&dir.path().join("suite.toml"), &[]).unwrap();
    let one = run(&suite, None, 1).to_json();
    assert!(one.contains("\"faults\""), "the fault table and events are in the report");
    assert_eq!(one, run(&suite, None, 2).to_json(), "--jobs 1 and --jobs 2");
    let parts: Vec<(PathBuf, SuiteReport)> = (0..2)
        .map(|i| (PathBuf::from(format!("shard{i}")), run(&suite, Some(Shard { index: i, count: 2 }), 1)))
        .collect();
    assert_eq!(SuiteReport::merge(parts).unwrap().to_json(), one, "shards merged");
    let path = dir.path().join("report.json");
    std::fs::write(&path, &one).unwrap();
    assert_eq!(SuiteReport::read(&path).unwrap().to_json(), one, "read back exactly");
}

#[test]
fn a_panicking_episode_is_a_failure_of_its_own_not_the_suite_s() {
    struct Panics;
    impl egonav_bench::PredictorFactory for Panics {
        fn predictor(
            &self,
            _: &egonav_bench::Scenario,
            _: u64,
        ) -> Result<Box<dyn egonav_stack::Predictor>, String> {
            panic!("a bug in the predictor factory")
        }
    }
    let dir = suite_dir(1);
    let suite = load(&dir.path().join("suite.toml"), &[]).unwrap();
    let (report, _) = run_suite(&suite, None, 1, &Panics, &|_, _| {}).unwrap();
    assert_eq!(report.panics(), 1);
    assert!(report.failures[0].error.contains("a bug in the predictor factory"), "{:?}", report.failures);
}
