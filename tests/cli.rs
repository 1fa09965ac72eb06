//! The `egonav` binary, run as a user runs it.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::Command;

mod common;

use common::{egonav, fails, ok};

#[test]
fn every_subcommand_has_help() {
    for args in [
        &["--help"][..],
        &["recording", "--help"],
        &["recording", "demo", "--help"],
        &["recording", "info", "--help"],
        &["recording", "verify", "--help"],
        &["vm", "--help"],
        &["bench", "--help"],
        &["bench", "vm", "--help"],
        &["score", "--help"],
        &["sim", "frames", "--help"],
        &["sim", "walk", "--help"],
        &["sim", "serve", "--help"],
        &["drive", "--help"],
        &["record", "--help"],
        &["run", "--help"],
        &["suite", "--help"],
        &["report", "merge", "--help"],
        &["report", "compare", "--help"],
        &["sweep", "--help"],
        &["bench", "loop", "--help"],
        &["robot", "info", "--help"],
        &["scene", "render", "--help"],
        &["bench", "render", "--help"],
        &["eval", "offline", "--help"],
        &["eval", "steps", "--help"],
        &["model", "info", "--help"],
        &["model", "pack", "--help"],
        &["train", "diffusion", "--help"],
    ] {
        let text = ok(args);
        assert!(text.contains("Usage:"), "{args:?}: {text}");
    }
    for args in [&["model", "pack", "--help"], &["train", "diffusion", "--help"]] {
        let text = ok(args);
        assert!(text.contains("--dinov3 <WEIGHTS.safetensors>"), "{args:?}: {text}");
    }
    assert!(ok(&["model", "pack", "--help"]).contains("--copy-weights"));
}

/// `egonav … | head`: a reader that has gone away ends the output quietly (the status of a
/// process killed by SIGPIPE, no panic message), as other command-line tools end.
#[test]
fn a_closed_pipe_ends_the_output_quietly() {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    // (clap's own --help output ignores a closed pipe; our printing did not.)
    let urdf = format!("{}/robots/g1/g1_29dof.urdf", env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_egonav"))
        .args(["robot", "info", &urdf])
        .stdout(writer)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(141), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn demo_recording_to_vm_png() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("walk");
    let rec_s = rec.to_str().unwrap();
    ok(&["recording", "demo", "--out", rec_s, "--seconds", "2"]);
    let info: serde_json::Value = serde_json::from_str(&ok(&["recording", "info", rec_s, "--json"])).unwrap();
    assert_eq!(info["frames"], 41);
    assert_eq!(info["poses"], 41);
    assert_eq!(info["complete"], true);
    assert!(ok(&["recording", "verify", rec_s]).starts_with("ok: 41 frames"));

    let png = tmp.path().join("vm.png");
    ok(&["vm", "--recording", rec_s, "--at", "1.6", "--out", png.to_str().unwrap(), "--scale", "1"]);
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.width(), 360 + 20, "one 360-column panel wide plus margins");
    // Forward, 10° below the horizon, the range panel shows something (unobserved is black): the
    // panel starts at y = 248 with --scale 1 (margins and titles of figures::vm_png).
    assert_ne!(img.get_pixel(10 + 180, 248 + 100).0, [0, 0, 0]);
    assert!(!Path::new(&format!("{}.tmp", png.display())).exists());

    // Refusals name what is wrong.
    let e = fails(&["vm", "--recording", rec_s, "--at", "99", "--out", png.to_str().unwrap()]);
    assert!(e.contains("--at 99") && e.contains("outside"), "{e}");
    let e = fails(&["vm", "--recording", rec_s, "--at", "1", "--out", "x.png", "--keyframes", "sometimes"]);
    assert!(e.contains("sometimes"), "{e}");
    let e = fails(&["recording", "demo", "--out", rec_s]);
    assert!(e.contains("not empty"), "{e}");
    std::fs::remove_file(rec.join("depth/000003.png")).unwrap();
    let e = fails(&["recording", "verify", rec_s]);
    assert!(e.contains("depth/000003.png"), "{e}");
}

/// `bench sampler --json` names the machine: its CPU, the instruction sets and the paths the
/// model's GEMMs and element-wise kernels take on it, with the figures.
#[test]
fn bench_sampler_names_the_cpu_and_the_kernel_path() {
    let out = ok(&["bench", "sampler", "--configs", "bench", "--samples", "2", "--repeats", "1", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(!v["cpu"].as_str().unwrap().is_empty(), "{v}");
    let k = &v["kernels"];
    let gemm = k["gemm"].as_str().unwrap();
    assert!(["avx512f", "fma", "scalar", "other"].contains(&gemm), "{k}");
    assert_eq!(gemm == "avx512f", k["avx512f"] == true, "{k}");
    let elementwise = k["elementwise"].as_str().unwrap();
    assert!(["avx512", "avx2+fma", "baseline", "other"].contains(&elementwise), "{k}");
    // The test binary is built with the default `avx512` feature: both take AVX-512 or neither
    // (the element-wise clone also needs AVX-512 BW and VL, which every AVX-512 x86 CPU since
    // Skylake-SP has).
    assert_eq!(elementwise == "avx512", gemm == "avx512f", "{k}");
    assert_eq!(elementwise == "avx2+fma", gemm == "fma" && k["avx2"] == true, "{k}");
    let r = &v["results"][0];
    assert_eq!((r["config"].as_str(), r["samples"].as_u64()), (Some("bench"), Some(2)), "{r}");
    assert!(r["ms_per_call"].as_f64().unwrap() > 0.0);
}

#[test]
fn bench_vm_prints_one_json_object() {
    let out = ok(&["bench", "vm", "--json", "--iterations", "2"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["bench"], "vm");
    assert!(!v["cpu"].as_str().unwrap().is_empty(), "{v}");
    let rasteriser = v["rasteriser"].as_str().unwrap();
    assert!(["avx512", "avx2+fma", "sse4.1", "baseline", "other"].contains(&rasteriser), "{v}");
    assert_eq!(
        (v["width"].as_u64(), v["height"].as_u64(), v["frames"].as_u64()),
        (Some(424), Some(240), Some(32))
    );
    assert!(v["median_ms"].as_f64().unwrap() > 0.0);
    let cases = v["cases"].as_array().unwrap();
    for (w, threads) in [(424, 1), (848, 1)] {
        assert!(
            cases.iter().any(|c| c["width"] == w && c["threads"] == threads),
            "case {w} x {threads} threads"
        );
    }
}

/// Writes a trial log of `minutes` walking `metres` in a straight line with `n` 3 s takeovers.
fn trial(dir: &Path, category: &str, minutes: f64, metres: f64, n: usize) -> String {
    let path = dir.join(format!("{category}.jsonl"));
    let mut lines = vec![format!(
        r#"{{"kind":"header","format":"egonav-trial-log","version":1,"category":"{category}","trial":"{category}-1","takeover_s":3.0}}"#
    )];
    let steps = 100;
    for i in 0..=steps {
        let f = i as f64 / steps as f64;
        lines.push(format!(r#"{{"kind":"odometry","t":{},"x":{},"y":0.0}}"#, f * minutes * 60.0, f * metres));
    }
    for k in 0..n {
        lines
            .push(format!(r#"{{"kind":"takeover","t":{},"cause":"contact","hit":"wall"}}"#, 10.0 + k as f64));
    }
    lines.push(format!(r#"{{"kind":"end","t":{}}}"#, minutes * 60.0));
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    path.to_str().unwrap().to_owned()
}

#[test]
fn score_reproduces_table_ii_from_trial_logs() {
    let tmp = tempfile::tempdir().unwrap();
    let logs = [
        trial(tmp.path(), "static", 16.0, 471.0, 9),
        trial(tmp.path(), "corridor", 7.5, 240.0, 1),
        trial(tmp.path(), "glass", 6.5, 225.0, 5),
        trial(tmp.path(), "dynamic", 7.5, 201.0, 6),
    ];
    let mut args = vec!["score"];
    args.extend(logs.iter().map(String::as_str));
    let table = ok(&args);
    assert!(table.contains("| Interventions/min | 0.56 | 0.13 | 0.77 | 0.80 | 0.56 |"), "{table}");
    assert!(table.contains("| Autonomous time % | 97.2 | 99.3 | 96.2 | 96.0 | 97.2 |"), "{table}");
    assert!(table.contains("| Distance (m) | 471 | 240 | 225 | 201 | 1137 |"), "{table}");
    args.push("--json");
    let v: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
    assert_eq!(v["rows"][4]["name"], "total");
    assert_eq!(v["rows"][4]["interventions"], 21);
    // A log cut short is refused with its file and line.
    let text = std::fs::read_to_string(&logs[0]).unwrap();
    let cut: Vec<&str> = text.lines().take(50).collect();
    std::fs::write(&logs[0], cut.join("\n") + "\n").unwrap();
    let e = fails(&["score", &logs[0]]);
    assert!(e.contains("static.jsonl:51") && e.contains("cut short"), "{e}");
}

#[test]
fn a_bench_walk_becomes_a_recording_and_a_vm() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("office");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/office.toml");
    ok(&["sim", "frames", scene, "--seed", "3", "--frames", "60", "--out", rec.to_str().unwrap()]);
    let info: serde_json::Value =
        serde_json::from_str(&ok(&["recording", "info", rec.to_str().unwrap(), "--json"])).unwrap();
    assert_eq!((info["frames"].as_u64(), info["poses"].as_u64()), (Some(60), Some(60)));
    assert!(info["description"].as_str().unwrap().contains("office"));
    assert!(ok(&["recording", "verify", rec.to_str().unwrap()]).starts_with("ok: 60 frames"));
    let png = tmp.path().join("vm.png");
    ok(&[
        "vm",
        "--recording",
        rec.to_str().unwrap(),
        "--at",
        "2.9",
        "--out",
        png.to_str().unwrap(),
        "--scale",
        "1",
    ]);
    let img = image::open(&png).unwrap().to_rgb8();
    // Straight ahead, 10° below the horizon, the range panel sees the office floor or furniture.
    assert_ne!(img.get_pixel(10 + 180, 248 + 100).0, [0, 0, 0]);
    // The same scene and seed give the same recording, byte for byte.
    let again = tmp.path().join("again");
    ok(&["sim", "frames", scene, "--seed", "3", "--frames", "60", "--out", again.to_str().unwrap()]);
    for name in ["poses.csv", "frames.csv", "manifest.json", "depth/000059.png", "rgb/000030.png"] {
        assert_eq!(
            std::fs::read(rec.join(name)).unwrap(),
            std::fs::read(again.join(name)).unwrap(),
            "{name}"
        );
    }
}

/// A scenario file in `dir` on `scene` with the constant-velocity baseline (no model needed).
/// `dir` becomes a bench folder: the scene file is copied into `dir/scenes/`, which the
/// scenario's paths may reach.
fn baseline_scenario(dir: &Path, name: &str, scene: &str, seconds: f64) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::create_dir_all(dir.join("scenes")).unwrap();
    let file = format!("{scene}.toml");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(&file),
        dir.join("scenes").join(&file),
    )
    .unwrap();
    let text = format!(
        "name = \"{name}\"\nscene = \"scenes/{file}\"\nduration_s = {seconds}\n[stack]\npredictor = \"constant-velocity\"\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn paths_inside_a_scenario_stay_in_its_bench_folder_unless_allowed() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = tmp.path().join("bench");
    let scenario = baseline_scenario(&bench, "office", "office", 1.0);
    let outside = tmp.path().join("elsewhere");
    std::fs::create_dir_all(&outside).unwrap();
    std::fs::write(outside.join("timings.txt"), "0.5\n").unwrap();
    let text = std::fs::read_to_string(&scenario).unwrap()
        + "[latency]\nmodel = \"replay\"\nfile = \"../elsewhere/timings.txt\"\n";
    std::fs::write(&scenario, text).unwrap();
    let scenario = scenario.to_str().unwrap();
    let e = fails(&["run", scenario]);
    assert!(
        e.contains("office.toml") && e.contains("latency.file") && e.contains("../elsewhere/timings.txt"),
        "{e}"
    );
    assert!(e.contains("confined") && e.contains("--allow-dir"), "{e}");
    let v: serde_json::Value = serde_json::from_str(
        ok(&["run", scenario, "--allow-dir", outside.to_str().unwrap(), "--json"]).trim(),
    )
    .unwrap();
    assert_eq!(v["ticks"], 20, "{v}");
    // An absolute path out of the folder is refused the same way, in a suite too.
    let suite = bench.join("suite.toml");
    std::fs::write(
        &suite,
        format!("name = \"s\"\n[[episodes]]\nscenario = \"{}\"\n", outside.join("x.toml").display()),
    )
    .unwrap();
    std::fs::write(outside.join("x.toml"), "").unwrap();
    let e = fails(&["suite", suite.to_str().unwrap(), "--out", tmp.path().join("out").to_str().unwrap()]);
    assert!(e.contains("episodes[0].scenario") && e.contains("confined"), "{e}");
}

#[test]
fn a_closed_loop_episode_runs_on_the_bench_and_repeats_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = baseline_scenario(tmp.path(), "office", "office", 4.0);
    let scenario = scenario.to_str().unwrap();
    let args = ["run", scenario, "--seed", "3", "--json"];
    let first = ok(&args);
    let v: serde_json::Value = serde_json::from_str(first.trim()).unwrap();
    assert_eq!(v["ticks"], 80, "20 Hz for 4 s");
    assert!((v["score"]["duration_s"].as_f64().unwrap() - 4.0).abs() < 1e-6);
    assert!(v["batches"].as_u64().unwrap() >= 1, "{v}");
    assert_eq!(v["predictor"], "constant-velocity");
    assert_eq!(ok(&args), first, "same scenario and seed, same episode");
    let text = ok(&["run", scenario, "--seed", "3"]);
    assert!(text.contains("| Autonomous time % |") && text.contains("interventions"), "{text}");
    // Bad input names the key and the value.
    let e = fails(&["run", scenario, "--param", "duration_s=-1"]);
    assert!(e.contains("duration_s = -1"), "{e}");
    let e = fails(&["run", scenario, "--param", "stack.rhc.momentum_wieght=1"]);
    assert!(e.contains("stack.rhc.momentum_wieght"), "{e}");
    // The model predictor without a model directory says where it looked.
    let e =
        fails(&["run", scenario, "--param", "stack.predictor=model", "--param", "stack.model=missing-model"]);
    assert!(e.contains("missing-model"), "{e}");
}

#[test]
fn a_suite_writes_its_reports_and_checks_the_baseline() {
    let tmp = tempfile::tempdir().unwrap();
    baseline_scenario(tmp.path(), "room", "office", 3.0);
    baseline_scenario(tmp.path(), "glass", "glass_corridor", 3.0);
    let suite = tmp.path().join("suite.toml");
    std::fs::write(
        &suite,
        "name = \"t\"\n[[episodes]]\nscenario = \"room.toml\"\nseeds = [0, 1]\n\
         [[episodes]]\nscenario = \"glass.toml\"\n[tolerance]\ninterventions_per_min = 0.0\nautonomous_pct = 0.0\n",
    )
    .unwrap();
    let (suite, out) = (suite.to_str().unwrap(), tmp.path().join("out"));
    let text = ok(&["suite", suite, "--out", out.to_str().unwrap(), "--jobs", "2", "--quiet"]);
    assert!(text.contains("| Interventions/min |") && text.contains("Glass"), "{text}");
    for f in ["report.json", "report.md", "junit.xml", "timing.json"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let junit = std::fs::read_to_string(out.join("junit.xml")).unwrap();
    assert!(junit.contains("name=\"room/seed1/repeat0\""), "{junit}");
    // Every episode's map, embedded in report.md.
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for label in ["room-seed0-repeat0", "room-seed1-repeat0", "glass-seed0-repeat0"] {
        let map = image::open(out.join(format!("maps/{label}.png"))).unwrap();
        assert!(map.width() > 100 && map.height() > 100, "{label}");
        assert!(md.contains(&format!("](maps/{label}.png)")), "{md}");
    }
    // Two shards merged give the same report.json, byte for byte.
    let mut shards = Vec::new();
    for i in 0..2 {
        let dir = tmp.path().join(format!("shard{i}"));
        ok(&["suite", suite, "--out", dir.to_str().unwrap(), "--shard", &format!("{i}/2"), "--quiet"]);
        shards.push(dir.join("report.json"));
    }
    let merged = tmp.path().join("merged");
    let mut args = vec!["report", "merge"];
    args.extend(shards.iter().map(|p| p.to_str().unwrap()));
    args.extend(["--out", merged.to_str().unwrap()]);
    ok(&args);
    assert_eq!(
        std::fs::read(merged.join("report.json")).unwrap(),
        std::fs::read(out.join("report.json")).unwrap()
    );
    // The same run against itself as the baseline passes even with zero tolerance.
    let base = out.join("report.json");
    ok(&[
        "suite",
        suite,
        "--out",
        tmp.path().join("again").to_str().unwrap(),
        "--baseline",
        base.to_str().unwrap(),
        "--quiet",
    ]);
    // A shorter episode changes the suite: still comparable row by row, and a bad shard is refused.
    let e = fails(&["suite", suite, "--out", tmp.path().join("x").to_str().unwrap(), "--shard", "2/2"]);
    assert!(e.contains("shard 2/2"), "{e}");
}

/// `scenarios/ci-mujoco.toml`, short and with the constant-velocity baseline: ci.toml's five
/// episodes on the G1's MuJoCo body, walked by Unitree's policy; every episode says so in
/// report.json and report.md, and walks.
#[test]
fn the_ci_suite_runs_on_the_mujoco_body() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ci-mujoco");
    let suite = format!("{}/scenarios/ci-mujoco.toml", env!("CARGO_MANIFEST_DIR"));
    ok(&[
        "suite",
        &suite,
        "--param",
        "duration_s=6",
        "--param",
        "stack.predictor=constant-velocity",
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
        "--quiet",
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let episodes = report["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 5);
    for e in episodes {
        assert_eq!(e["backend"], "mujoco", "{}", e["id"]);
        let walked = e["score"]["distance_m"].as_f64().unwrap();
        assert!(walked > 0.5, "{}: walked {walked} m in 6 s", e["id"]);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Robot body: mujoco"), "{md}");
}

/// A report of one-minute episodes of `suite` with these intervention counts: `room` (static)
/// and `hall` (corridor) layouts, seeds 0, 1, …, written to `dir/report.json`.
fn synthetic_report(dir: &Path, suite: &str, rooms: &[usize], halls: &[usize]) -> String {
    use egonav_bench::{EpisodeId, EpisodeResult, SuiteReport};
    use egonav_score::{Category, EpisodeScore, Takeover};
    let mut episodes = Vec::new();
    for (scenario, category, counts) in
        [("room", Category::Static, rooms), ("hall", Category::Corridor, halls)]
    {
        for (seed, &n) in counts.iter().enumerate() {
            let takeover = |i: usize| Takeover {
                t: 5.0 + 4.0 * i as f64,
                duration_s: 3.0,
                cause: "contact".into(),
                hit: Some("wall".into()),
                position: None,
                stage: None,
            };
            let id =
                EpisodeId { index: episodes.len(), scenario: scenario.into(), seed: seed as u64, repeat: 0 };
            let score = EpisodeScore {
                category,
                duration_s: 60.0,
                distance_m: 25.0,
                takeovers: (0..n).map(takeover).collect(),
            };
            episodes.push(EpisodeResult {
                ticks: 1200,
                batches: 60,
                ..EpisodeResult::scored(id, "constant-velocity", score)
            });
        }
    }
    let report = SuiteReport::of_episodes(suite, "00000000000000aa", 1, Default::default(), episodes);
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("report.json");
    std::fs::write(&path, report.to_json()).unwrap();
    path.to_str().unwrap().to_owned()
}

#[test]
fn report_compare_tells_noise_from_a_regression() {
    let tmp = tempfile::tempdir().unwrap();
    let rooms = [1, 2, 0, 1, 3, 1, 2, 1];
    let halls = [0, 1, 0, 0, 2, 1, 0, 1];
    let base = synthetic_report(&tmp.path().join("base"), "s", &rooms, &halls);
    // The same stack, other draws: one more here, one fewer there.
    let noise = synthetic_report(
        &tmp.path().join("noise"),
        "s",
        &[2, 1, 0, 2, 2, 1, 3, 0],
        &[1, 0, 0, 1, 1, 1, 0, 1],
    );
    // Two more interventions a minute in every episode.
    let plus_two = |v: &[usize]| v.iter().map(|n| n + 2).collect::<Vec<_>>();
    let worse_dir = tmp.path().join("worse");
    let worse = synthetic_report(&worse_dir, "s", &plus_two(&rooms), &plus_two(&halls));
    std::fs::create_dir_all(worse_dir.join("maps")).unwrap();
    std::fs::write(worse_dir.join("maps/room-seed0-repeat0.png"), b"map").unwrap();

    let out = tmp.path().join("cmp-noise");
    let text = ok(&["report", "compare", &base, &noise, "--out", out.to_str().unwrap()]);
    assert!(text.contains("| total | 16 |") && text.contains("no significant change"), "{text}");
    assert!(!text.contains("regressed"), "{text}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
    assert_eq!(json["rows"][2]["interventions_per_min"]["verdict"], "no_significant_change", "{json}");

    let out = tmp.path().join("cmp-worse");
    let run = egonav(&["report", "compare", &base, &worse, "--out", out.to_str().unwrap()]);
    assert!(!run.status.success(), "a regression beyond the tolerance exits non-zero");
    let (stdout, stderr) = (String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("**regressed** (fails)"), "{stdout}");
    assert!(stderr.contains("regression: total interventions_per_min 1.000 → 3.000"), "{stderr}");
    let md = std::fs::read_to_string(out.join("compare.md")).unwrap();
    assert!(
        md.contains(
            "| room/seed0/repeat0 | static | 1 → 3 (+2) | [new](../worse/maps/room-seed0-repeat0.png) |"
        ),
        "{md}"
    );
    // Reports of another suite are refused, naming the file and both names.
    let other = synthetic_report(&tmp.path().join("other"), "t", &rooms, &halls);
    let e = fails(&["report", "compare", &base, &other]);
    assert!(e.contains("other/report.json") && e.contains("suite = \"t\"") && e.contains("\"s\""), "{e}");
}

/// `suite --baseline` on a real (tiny) suite: a run whose robot leaves a shrunken allowed area
/// within 1.5 s of every 2 s episode regresses significantly against the run that did not, and
/// fails with a JUnit failure; the same run against itself passes.
#[test]
fn suite_baseline_fails_on_a_significant_regression() {
    let tmp = tempfile::tempdir().unwrap();
    baseline_scenario(tmp.path(), "room", "office", 2.0);
    let suite = tmp.path().join("suite.toml");
    std::fs::write(&suite, "name = \"b\"\n[[episodes]]\nscenario = \"room.toml\"\nseeds = [0, 1, 2]\n")
        .unwrap();
    let (suite, base) = (suite.to_str().unwrap(), tmp.path().join("base"));
    ok(&["suite", suite, "--out", base.to_str().unwrap(), "--jobs", "2", "--quiet"]);
    let base_report = base.join("report.json");
    let out = tmp.path().join("fenced");
    let run = egonav(&[
        "suite",
        suite,
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
        "--quiet",
        "--param",
        "allowed_area=[0.0, 0.0, 1.5, 1.5]",
        "--baseline",
        base_report.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "{stderr}");
    assert!(stderr.contains("regression: total interventions_per_min 0.000 → 30.000"), "{stderr}");
    let junit = std::fs::read_to_string(out.join("junit.xml")).unwrap();
    assert!(junit.contains("<failure message=\"total interventions_per_min"), "{junit}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Against the baseline") && md.contains("**regressed** (fails)"), "{md}");
    assert!(out.join("compare.md").is_file() && out.join("compare.json").is_file());
}

/// A sweep runs every point on the same episodes and settles a value: the best point, and each
/// other one paired against it. A robot fenced into 1.5 m leaves its area within 2 s at 1 m/s
/// (30/min) and not at 0.05 or 0.1 m/s, on every seed: 1.0 is worse, 0.1 not significantly so.
#[test]
fn a_sweep_names_the_best_value_and_those_not_significantly_worse() {
    let tmp = tempfile::tempdir().unwrap();
    let room = baseline_scenario(tmp.path(), "room", "office", 2.0);
    let text = std::fs::read_to_string(&room)
        .unwrap()
        .replace("duration_s = 2\n", "duration_s = 2\nallowed_area = [0.0, 0.0, 1.5, 1.5]\n");
    assert!(text.contains("allowed_area"), "{text}");
    std::fs::write(&room, text).unwrap();
    let suite = tmp.path().join("suite.toml");
    std::fs::write(&suite, "name = \"fenced\"\n[[episodes]]\nscenario = \"room.toml\"\nseeds = [0, 1, 2]\n")
        .unwrap();
    let out = tmp.path().join("sweep");
    let (suite, out_s) = (suite.to_str().unwrap(), out.to_str().unwrap());
    let md = ok(&[
        "sweep",
        suite,
        "--param",
        "stack.rhc.max_forward=0.05,0.1,1.0",
        "--out",
        out_s,
        "--jobs",
        "2",
        "--quiet",
    ]);
    assert!(md.contains("Best: **max_forward=0.05**"), "{md}");
    assert!(md.contains("holding 0 or below): max_forward=0.1."), "{md}");
    let sweep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(sweep["format"], "egonav-sweep");
    assert_eq!(sweep["best"], 0);
    let points = sweep["points"].as_array().unwrap();
    assert_eq!(points.len(), 3);
    assert!(points[0]["against_best"].is_null());
    assert_eq!(points[1]["against_best"]["verdict"], "no_significant_change");
    let worse = &points[2]["against_best"];
    assert_eq!(worse["verdict"], "regressed", "{worse}");
    assert!((worse["change"].as_f64().unwrap() - 30.0).abs() < 1e-9, "{worse}");
    // The tuning figures: a robot held to 0.05 m/s falls far behind plans walking at ≈ 1 m/s.
    let off = |i: usize| points[i]["tuning"]["tracking_m"]["value"].as_f64().unwrap();
    assert!(off(0) > off(2), "{} vs {}", off(0), off(2));
    for metric in ["interventions_per_min", "autonomous_pct", "distance_m"] {
        let png = image::open(out.join(format!("sweep-{metric}.png"))).unwrap();
        assert!(png.width() >= 640, "{metric}");
        assert!(md.contains(&format!("](sweep-{metric}.png)")), "{md}");
    }
    for folder in ["max_forward=0.05", "max_forward=0.1", "max_forward=1.0"] {
        assert!(out.join(folder).join("report.json").is_file(), "{folder}");
    }
    // The same points settled on tracking instead, from the reports already there (--resume
    // runs nothing: the folders' reports are of these settings); the robot that keeps up best
    // wins, and the tuning metric gets its own figure.
    let before =
        std::fs::metadata(out.join("max_forward=0.1").join("report.json")).unwrap().modified().unwrap();
    let sweep_args = |extra: &[&str]| {
        let mut a =
            vec!["sweep", suite, "--param", "stack.rhc.max_forward=0.05,0.1,1.0", "--out", out_s, "--quiet"];
        a.extend_from_slice(extra);
        a.iter().map(|s| s.to_string()).collect::<Vec<String>>()
    };
    let args = sweep_args(&["--resume", "--objective", "tracking_m"]);
    let md = ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(md.contains("Best: **max_forward=1.0** (the lowest off the plan at 0.5 s (m))"), "{md}");
    assert!(md.contains("worse (needs "), "{md}");
    let after =
        std::fs::metadata(out.join("max_forward=0.1").join("report.json")).unwrap().modified().unwrap();
    assert_eq!(before, after, "kept, not run again");
    assert!(out.join("sweep-tracking_m.png").is_file());
    // A folder whose report is of other settings is refused, not mixed in.
    let args = sweep_args(&["--resume", "--repeat", "2"]);
    let err = fails(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(err.contains("--resume") && err.contains("max_forward=0.05"), "{err}");
}

/// A sweep whose episodes fail names no best value: it fails naming the point, the episode and
/// the cause, writes no sweep.json, and `--resume` runs the failed point again instead of keeping
/// it. (Here the learned predictor is given a model folder without a model.)
#[test]
fn a_sweep_with_failed_episodes_settles_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let room = baseline_scenario(tmp.path(), "room", "office", 1.0);
    std::fs::create_dir_all(tmp.path().join("no-model")).unwrap();
    let text = std::fs::read_to_string(&room)
        .unwrap()
        .replace("predictor = \"constant-velocity\"", "predictor = \"model\"\nmodel = \"no-model\"");
    assert!(text.contains("no-model"), "{text}");
    std::fs::write(&room, text).unwrap();
    let suite = tmp.path().join("suite.toml");
    std::fs::write(&suite, "name = \"broken\"\n[[episodes]]\nscenario = \"room.toml\"\nseeds = [0]\n")
        .unwrap();
    let out = tmp.path().join("sweep");
    let (suite, out_s) = (suite.to_str().unwrap(), out.to_str().unwrap());
    let args = ["sweep", suite, "--param", "stack.rhc.max_forward=0.1,0.5", "--out", out_s, "--quiet"];
    let err = fails(&args);
    assert!(
        err.contains("episode room/seed0/repeat0")
            && err.contains("sweep point max_forward=0.1: 1 of its 1 episodes failed")
            && err.contains("model.json")
            && err.contains("settles nothing"),
        "{err}"
    );
    assert!(!out.join("sweep.json").exists() && !out.join("sweep.md").exists());
    let report = out.join("max_forward=0.1").join("report.json");
    let before = std::fs::read_to_string(&report).unwrap();
    std::fs::write(&report, before.replace("\"failures\"", "\"failures\" ")).unwrap();
    let err = fails(&[&args[..], &["--resume"]].concat());
    assert!(err.contains("sweep point max_forward=0.1"), "{err}");
    assert_eq!(std::fs::read_to_string(&report).unwrap(), before, "the failed point ran again");
}

#[test]
fn a_fault_suite_prints_its_fault_table_and_run_lists_the_events() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = baseline_scenario(tmp.path(), "stall", "corridor_straight", 6.0);
    let mut text = std::fs::read_to_string(&scenario).unwrap();
    text += "[faults.sensor_stall]\nat_s = [2.0]\nduration_s = 1.0\n[faults.predictor_error]\nat_s = [4.0]\nduration_s = 0.5\n";
    std::fs::write(&scenario, text).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(ok(&["run", scenario.to_str().unwrap(), "--json"]).trim()).unwrap();
    let kinds: Vec<&str> =
        v["faults"].as_array().unwrap().iter().map(|f| f["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["sensor_stall", "predictor_error"], "{v}");
    let suite = tmp.path().join("suite.toml");
    std::fs::write(&suite, "name = \"f\"\n[[episodes]]\nscenario = \"stall.toml\"\n").unwrap();
    let out = tmp.path().join("out");
    let text = ok(&["suite", suite.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(text.contains("| sensor_stall | 1 | 1 | 1/1 |") && text.contains("all in time"), "{text}");
    assert!(std::fs::read_to_string(out.join("report.md")).unwrap().contains("## Faults"));
    // The stack logs each safe stop and resumption with RUST_LOG, naming the episode; by default
    // nothing is logged.
    let logged = |filter: Option<&str>| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_egonav"));
        cmd.args(["run", scenario.to_str().unwrap()]).env_remove("RUST_LOG");
        if let Some(f) = filter {
            cmd.env("RUST_LOG", f);
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success());
        String::from_utf8(out.stderr).unwrap()
    };
    let log = logged(Some("egonav_stack=info,egonav_bench=info"));
    assert!(log.contains("episode{id=stall/seed0/repeat0}"), "{log}");
    assert!(log.contains("safe stop: sensors stale") && log.contains("moving again"), "{log}");
    assert!(log.contains("cause=\"predictor_failed\""), "{log}");
    assert_eq!(logged(None), "");
}

#[test]
fn the_learned_stack_trains_packs_and_evaluates_on_a_bench_recording() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("office");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/office.toml");
    // 11 s of walking: 5 windows of 5 s past + 5 s future.
    ok(&["sim", "frames", scene, "--seed", "3", "--frames", "220", "--out", rec.to_str().unwrap()]);
    let out = tmp.path().join("vae");
    let args = ["train", "vae", "--out", out.to_str().unwrap(), "--recordings", rec.to_str().unwrap()];
    let mut run = args.to_vec();
    run.extend(["--steps", "2", "--batch", "2", "--checkpoint-every", "0", "--quiet"]);
    assert!(ok(&run).contains("vae: 2 steps"));
    assert!(out.join("vae-00000002.safetensors").exists() && out.join("loss.csv").exists());
    let log = std::fs::read_to_string(out.join("loss.csv")).unwrap();
    assert_eq!(log.lines().count(), 3, "header and two steps:\n{log}");
    assert!(out.join("loss.png").exists());
    // Diffusion training from recordings needs the frozen encoders' folders.
    let d = tmp.path().join("diffusion");
    let (d_s, rec_s) = (d.to_str().unwrap(), rec.to_str().unwrap());
    let e = fails(&["train", "diffusion", "--out", d_s, "--recordings", rec_s]);
    assert!(e.contains("--vae DIR is needed"), "{e}");
    let video = tmp.path().join("video");
    let quick = ["--steps", "1", "--batch", "2", "--checkpoint-every", "0", "--quiet"];
    let mut v = vec!["train", "video", "--out", video.to_str().unwrap(), "--recordings", rec_s];
    v.extend(quick);
    ok(&v);
    let mut t =
        vec!["train", "diffusion", "--out", d_s, "--recordings", rec_s, "--vae", out.to_str().unwrap()];
    t.extend(["--video", video.to_str().unwrap()]);
    t.extend(quick);
    assert!(ok(&t).contains("diffusion: 1 steps"));
    assert!(d.join("dataset-cache.safetensors").exists() && d.join("loss.png").exists());
    // A model directory from the three folders, inspected and evaluated offline.
    let model = tmp.path().join("models/office");
    let m_s = model.to_str().unwrap();
    ok(&[
        "model",
        "pack",
        "--diffusion",
        d_s,
        "--vae",
        out.to_str().unwrap(),
        "--video",
        video.to_str().unwrap(),
        "--out",
        m_s,
    ]);
    let info = ok(&["model", "info", "--model", m_s, "--json"]);
    let info: serde_json::Value = serde_json::from_str(&info).unwrap();
    assert_eq!(info["manifest"]["sampler"]["samples"], 64);
    assert_eq!(info["parts"].as_array().unwrap().len(), 3);
    let eval = eval_one_window(rec_s, m_s);
    let rows: Vec<&str> =
        eval["rows"].as_array().unwrap().iter().map(|r| r["row"].as_str().unwrap()).collect();
    assert_eq!(rows, ["GT", "Ours", "w/o video features", "Constant velocity"]);
    dinov3_model_from_the_same_recording(tmp.path(), &rec, &out, &d);
    assert_eq!(eval["rows"][0]["best_of_1"], 0.0);
    assert_eq!(eval["rows"][0]["smoothness"], "inf");
    // The hybrid-step sweep: every combination but 0 + 0, a table and a heatmap per metric.
    let steps = tmp.path().join("steps");
    ok(&[
        "eval",
        "steps",
        "--data",
        rec_s,
        "--model",
        m_s,
        "--out",
        steps.to_str().unwrap(),
        "--max-ddim",
        "2",
        "--max-ddpm",
        "1",
        "--samples",
        "2",
        "--every",
        "1",
        "--max-windows",
        "1",
        "--quiet",
    ]);
    let csv = std::fs::read_to_string(steps.join("steps.csv")).unwrap();
    let combos: Vec<String> =
        csv.lines().skip(1).map(|l| l.split(',').take(2).collect::<Vec<_>>().join("+")).collect();
    assert_eq!(combos, ["1+0", "2+0", "0+1", "1+1", "2+1"], "{csv}");
    for png in ["collision", "smoothness", "best_of_1", "best_of_k"] {
        let img = image::open(steps.join(format!("{png}.png"))).unwrap();
        assert!(img.width() > 100 && img.height() > 60, "{png}");
    }
    let md = std::fs::read_to_string(steps.join("steps.md")).unwrap();
    assert_eq!(md.matches("| DDPM \\ DDIM | 0 | 1 | 2 |").count(), 4, "{md}");
    // Settings the schedule cannot run are refused before any window is sampled.
    let e = fails(&[
        "eval",
        "steps",
        "--data",
        rec_s,
        "--model",
        m_s,
        "--out",
        steps.to_str().unwrap(),
        "--max-ddpm",
        "5000",
    ]);
    assert!(e.contains("5000 DDPM"), "{e}");
    // A truncated frame: the diffusion trainer refuses the recording, naming it and the file,
    // and writes no cache.
    let frame = rec.join("rgb/000030.png");
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::write(&frame, &bytes[..bytes.len() / 2]).unwrap();
    let damaged = tmp.path().join("diffusion-damaged");
    let mut t = vec!["train", "diffusion", "--out", damaged.to_str().unwrap(), "--recordings", rec_s];
    t.extend(["--vae", out.to_str().unwrap(), "--video", video.to_str().unwrap()]);
    t.extend(quick);
    let e = fails(&t);
    assert!(e.contains(&format!("reading the windows of {rec_s}")) && e.contains("000030.png"), "{e}");
    assert!(!damaged.join("dataset-cache.safetensors").exists());
}

/// The DINOv3 path of the learned stack on the recording and VAE of the test above: train on the
/// tiny reference DINOv3's tokens (not on a cache of the conv backbone's), pack with the weights
/// referenced and copied, inspect, evaluate, and refuse a model whose weights went missing.
fn dinov3_model_from_the_same_recording(tmp: &Path, rec: &Path, vae: &Path, conv_run: &Path) {
    // Relative to the working directory (the package root), as a user types it.
    let weights = "crates/egonav-model/tests/fixtures/dinov3_tiny.safetensors";
    let config = "crates/egonav-model/tests/fixtures/dinov3_tiny_config.json";
    let (rec_s, vae_s) = (rec.to_str().unwrap(), vae.to_str().unwrap());
    let d = tmp.join("diffusion-dino");
    let d_s = d.to_str().unwrap();
    // A cache of the conv backbone's tokens in the run folder must not be reused.
    std::fs::create_dir_all(&d).unwrap();
    for f in ["dataset-cache.json", "dataset-cache.safetensors"] {
        std::fs::copy(conv_run.join(f), d.join(f)).unwrap();
    }
    let quick = ["--steps", "1", "--batch", "2", "--checkpoint-every", "0", "--quiet"];
    let mut t = vec!["train", "diffusion", "--out", d_s, "--recordings", rec_s, "--vae", vae_s];
    t.extend(["--dinov3", weights, "--dinov3-config", config]);
    t.extend(quick);
    // The bench preset's adapter takes the conv backbone's 64-d tokens, not the tiny ViT's 32.
    let e = fails(&t);
    assert!(e.contains("32-d") && e.contains("video_in_dim"), "{e}");
    let cfg = tmp.join("bench-dino.json");
    std::fs::write(&cfg, r#"{"preset": "bench", "video_in_dim": 32}"#).unwrap();
    t.extend(["--config", cfg.to_str().unwrap()]);
    let out = egonav(&t);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("video tokens from DINOv3") && err.contains("encoded"), "{err}");
    let key: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("dataset-cache.json")).unwrap()).unwrap();
    assert_eq!(key["config"]["video"]["kind"], "dinov3", "{key}");
    assert_eq!(key["config"]["video"]["bytes"], std::fs::metadata(weights).unwrap().len());
    // The same backbone again: the cache is reused.
    let mut again = t.clone();
    again.push("--resume");
    let err = String::from_utf8(egonav(&again).stderr).unwrap();
    assert!(err.contains("cached windows"), "{err}");
    // --video and --dinov3 exclude each other.
    let mut both = t.clone();
    both.extend(["--video", conv_run.to_str().unwrap()]);
    assert!(fails(&both).contains("cannot be used with"));

    // Packed with the weights referenced: model.json names them relative to the model directory.
    let model = tmp.join("models/office-dino");
    let m_s = model.to_str().unwrap();
    let pack = ["model", "pack", "--diffusion", d_s, "--vae", vae_s, "--dinov3", weights];
    let mut p = pack.to_vec();
    p.extend(["--dinov3-config", config, "--out", m_s]);
    assert!(ok(&p).contains("video backbone dinov3"));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("model.json")).unwrap()).unwrap();
    let recorded = manifest["parts"]["video"]["weights"].as_str().unwrap();
    assert!(recorded.starts_with("..") && recorded.ends_with("dinov3_tiny.safetensors"), "{recorded}");
    assert!(!model.join("video").exists(), "the weights are referenced, not copied");
    let info: serde_json::Value =
        serde_json::from_str(&ok(&["model", "info", "--model", m_s, "--json"])).unwrap();
    assert_eq!(info["video_backbone"], "dinov3");
    assert!(ok(&["model", "info", "--model", m_s]).contains("video backbone: dinov3"));
    let eval = eval_one_window(rec_s, m_s);
    assert_eq!(eval["rows"][1]["row"], "Ours");

    // Packed with a copy: the model directory carries the weights and outlives the original.
    let own = tmp.join("weights/dino.safetensors");
    std::fs::create_dir_all(own.parent().unwrap()).unwrap();
    std::fs::copy(weights, &own).unwrap();
    let (copied, referenced) = (tmp.join("models/dino-copy"), tmp.join("models/dino-ref"));
    for (dir, copy) in [(&copied, true), (&referenced, false)] {
        let mut p =
            vec!["model", "pack", "--diffusion", d_s, "--vae", vae_s, "--dinov3", own.to_str().unwrap()];
        p.extend(["--dinov3-config", config, "--out", dir.to_str().unwrap()]);
        if copy {
            p.push("--copy-weights");
        }
        ok(&p);
    }
    assert!(copied.join("video/dinov3.safetensors").exists());
    std::fs::remove_file(&own).unwrap();
    ok(&["model", "info", "--model", copied.to_str().unwrap()]);
    let e = fails(&["model", "info", "--model", referenced.to_str().unwrap()]);
    assert!(e.contains("parts.video.weights") && e.contains("dino.safetensors"), "{e}");
}

/// `egonav eval offline --json` of `model` on the first window of `recording`, two samples a row.
fn eval_one_window(recording: &str, model: &str) -> serde_json::Value {
    let args = [
        "eval",
        "offline",
        "--data",
        recording,
        "--model",
        model,
        "--samples",
        "2",
        "--max-windows",
        "1",
        "--json",
    ];
    serde_json::from_str(&ok(&args)).unwrap()
}

/// `bench loop` says where a prediction's time goes: the VM and its obstacle index, the
/// learned model's encoders and sampler, the controller's assessment; the model's two stages
/// are parts of the predictor's time, the VM and the assessment parts of the rest.
#[test]
fn bench_loop_breaks_a_prediction_down_into_its_stages() {
    let out = ok(&["bench", "loop", "--seconds", "2", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
    assert!(v["predictions"].as_u64().unwrap() >= 2, "{v}");
    for k in ["vm_ms", "encoders_ms", "sampler_ms", "assess_ms"] {
        assert!(v["per_prediction"][k].as_f64().unwrap() > 0.0, "{k}: {v}");
    }
    assert!(f("encoders_s") + f("sampler_s") <= f("predictor_s") + 1e-6, "{v}");
    assert!(f("vm_s") + f("assess_s") <= f("world_and_stack_s") + 1e-6, "{v}");
}
