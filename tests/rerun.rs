//! Rerun recordings read back by rerun's own command-line tool (`rerun rrd verify` and
//! `rerun rrd print` from the `rerun-sdk` Python package of the crate's version, which `ci/test`
//! installs): a glass and a dynamic episode of `egonav run --rrd`, one on the G1's MuJoCo body, a
//! suite's recordings, a
//! training walk of `egonav record --rrd` and an offline evaluation. Each is checked for its
//! entity paths and its number of frames. Skipped, with a message, where the tool is absent.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use common::ok;

/// The rerun crate version the recordings are written with (`re_sdk` in Cargo.toml).
const RERUN_VERSION: &str = "0.36.3";

/// The `rerun` tool, when it is installed at our version: `$EGONAV_RERUN`, `rerun` on the PATH,
/// or the package's module run by `python3`.
fn rerun_tool() -> Option<Tool> {
    let candidates: Vec<Vec<String>> = match std::env::var("EGONAV_RERUN") {
        Ok(t) => vec![vec![t]],
        Err(_) => vec![vec!["rerun".into()], vec!["python3".into(), "-m".into(), "rerun_cli".into()]],
    };
    let mut seen = Vec::new();
    for c in candidates {
        let tool = Tool(c);
        match tool.command().arg("--version").output() {
            Ok(out)
                if out.status.success() && String::from_utf8_lossy(&out.stdout).contains(RERUN_VERSION) =>
            {
                return Some(tool);
            }
            Ok(out) => seen.push(format!("{:?}: {}", tool.0, String::from_utf8_lossy(&out.stdout).trim())),
            Err(e) => seen.push(format!("{:?}: {e}", tool.0)),
        }
    }
    eprintln!(
        "skipped: no rerun tool at version {RERUN_VERSION} (pip install rerun-sdk=={RERUN_VERSION}): {seen:?}"
    );
    None
}

/// A command prefix that runs rerun's command-line tool.
struct Tool(Vec<String>);

impl Tool {
    fn command(&self) -> Command {
        let mut c = Command::new(&self.0[0]);
        c.args(&self.0[1..]);
        c
    }

    /// `rerun rrd SUBCOMMAND [ARGS…] FILE`, which must succeed; its stdout.
    fn rrd(&self, subcommand: &str, file: &Path) -> String {
        self.rrd_with(&[subcommand], file)
    }

    fn rrd_with(&self, args: &[&str], file: &Path) -> String {
        let out = self.command().arg("rrd").args(args).arg(file).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "rerun rrd {args:?} {}:\n{stderr}", file.display());
        String::from_utf8_lossy(&out.stdout).into_owned()
    }
}

/// Rows per (entity, archetype) of a recording, as `rerun rrd print` lists its chunks, after
/// `rerun rrd verify` accepted the file.
fn contents(tool: &Tool, file: &Path) -> BTreeMap<(String, String), u64> {
    tool.rrd("verify", file);
    let printed = tool.rrd("print", file);
    let mut rows = BTreeMap::new();
    // `Chunk(…) with 3 rows (949 B) - /world/camera/rgb - data columns: [Image:buffer, Image:format]`
    for line in printed.lines().filter(|l| l.starts_with("Chunk(")) {
        let n: u64 = line.split(" with ").nth(1).and_then(|s| s.split(' ').next()).unwrap().parse().unwrap();
        let mut parts = line.split(" - ");
        let entity = parts.nth(1).unwrap().to_string();
        let columns = parts.next().unwrap().trim_start_matches("data columns: [").trim_end_matches(']');
        let archetypes: std::collections::BTreeSet<&str> =
            columns.split(", ").filter_map(|c| c.split(':').next()).collect();
        for a in archetypes {
            *rows.entry((entity.clone(), a.to_string())).or_default() += n;
        }
    }
    assert!(!rows.is_empty(), "no chunks in {}", file.display());
    rows
}

fn count(rows: &BTreeMap<(String, String), u64>, entity: &str, archetype: &str) -> u64 {
    rows.get(&(format!("/{entity}"), archetype.to_string())).copied().unwrap_or(0)
}

/// A recorded episode has every entity of the world and the stack, a camera frame per frame
/// sent to the stack, a command per tick and an intervention event per intervention.
fn check_episode(tool: &Tool, file: &Path, result: &serde_json::Value, seconds: f64) {
    use egonav_viz::entity as e;
    let rows = contents(tool, file);
    for (entity, archetype) in [
        (e::WORLD, "AnnotationContext"),
        (e::SCENE_BOXES, "Boxes3D"),
        (e::ALLOWED_AREA, "LineStrips3D"),
        (e::DYNAMIC_BOXES, "Boxes3D"),
        (e::ROBOT_LINKS, "Points3D"),
        (e::ROBOT_SKELETON, "LineStrips3D"),
        (e::ROBOT_TRAIL, "LineStrips3D"),
        (e::CAMERA, "Transform3D"),
        (e::CAMERA, "Pinhole"),
        (e::VM_RGB, "Image"),
        (e::VM_RANGE, "DepthImage"),
        (e::VM_SEMANTIC, "SegmentationImage"),
        (e::FUTURES, "LineStrips3D"),
        (e::CHOSEN, "LineStrips3D"),
        (e::INTENTION, "Points3D"),
        (e::STACK_LOG, "TextLog"),
    ] {
        assert!(
            count(&rows, entity, archetype) > 0,
            "{}: no {archetype} at {entity}: {rows:?}",
            file.display()
        );
    }
    let ticks = result["ticks"].as_u64().unwrap();
    assert_eq!(count(&rows, e::COMMAND_VX, "Scalars"), ticks, "a command per tick");
    // The bench renders at 20 Hz; the recording keeps a frame every 0.5 s, as three images.
    let frames = count(&rows, e::CAMERA_RGB, "Image");
    let expected = egonav_viz::episode::CAMERA_HZ * seconds;
    assert!(frames as f64 >= expected && frames as f64 <= expected + 1.0, "{frames} frames in {seconds} s");
    assert_eq!(count(&rows, e::CAMERA_DEPTH, "DepthImage"), frames);
    assert_eq!(count(&rows, e::CAMERA_SEMANTIC, "SegmentationImage"), frames);
    // The world steps at the control rate.
    assert_eq!(count(&rows, e::CAMERA, "Transform3D"), ticks + 1, "the camera pose every world step");
    let batches = result["batches"].as_u64().unwrap();
    assert!(count(&rows, e::FUTURES, "LineStrips3D") >= batches, "every delivered batch's futures");
    let interventions = result["score"]["takeovers"].as_array().unwrap().len() as u64;
    assert_eq!(count(&rows, e::INTERVENTIONS, "TextLog"), interventions);
}

#[test]
fn episodes_walks_and_evaluations_open_in_rerun() {
    let Some(tool) = rerun_tool() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");

    // A glass and a dynamic episode (with pedestrians), 8 s each, constant-velocity predictor.
    for (scenario, seconds) in [("glass_corridor", 8.0), ("dynamic_pedestrians", 8.0)] {
        let file = tmp.path().join(format!("{scenario}.rrd"));
        let json = ok(&[
            "run",
            &format!("{root}/scenarios/{scenario}.toml"),
            "--param",
            &format!("duration_s={seconds}"),
            "--param",
            "stack.predictor=constant-velocity",
            "--rrd",
            file.to_str().unwrap(),
            "--json",
        ]);
        let result: serde_json::Value = serde_json::from_str(&json).unwrap();
        if scenario.starts_with("glass") {
            // Recording only watches: the same episode without it gives the same result.
            let plain = ok(&[
                "run",
                &format!("{root}/scenarios/{scenario}.toml"),
                "--param",
                &format!("duration_s={seconds}"),
                "--param",
                "stack.predictor=constant-velocity",
                "--json",
            ]);
            assert_eq!(plain, json, "the same result with and without --rrd");
        }
        assert!(!Path::new(&format!("{}.partial", file.display())).exists(), "written whole");
        check_episode(&tool, &file, &result, seconds);
        if scenario.starts_with("dynamic") {
            let rows = contents(&tool, &file);
            assert!(count(&rows, egonav_viz::entity::DYNAMIC_CYLINDERS, "Cylinders3D") > 0, "pedestrians");
        }
        if scenario.starts_with("glass") {
            let text = tool.rrd_with(&["print", "-vvv"], &file);
            assert!(text.contains("/world/scene/boxes"), "the scene");
        }
    }

    // The G1's MuJoCo body (`[robot] backend = "mujoco"`): its links are MuJoCo's, walking.
    let file = tmp.path().join("office-mujoco.rrd");
    let seconds = 6.0;
    let json = ok(&[
        "run",
        &format!("{root}/scenarios/office.toml"),
        "--param",
        &format!("duration_s={seconds}"),
        "--param",
        "stack.predictor=constant-velocity",
        "--param",
        "robot.backend=mujoco",
        "--rrd",
        file.to_str().unwrap(),
        "--json",
    ]);
    let result: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(result["backend"], "mujoco");
    check_episode(&tool, &file, &result, seconds);

    // A suite: one recording per episode, named by index, scenario, seed and repeat.
    let rrd = tmp.path().join("suite-rrd");
    ok(&[
        "suite",
        &format!("{root}/scenarios/ci.toml"),
        "--param",
        "duration_s=2",
        "--param",
        "stack.predictor=constant-velocity",
        "--out",
        tmp.path().join("suite").to_str().unwrap(),
        "--rrd",
        rrd.to_str().unwrap(),
        "--jobs",
        "2",
        "--quiet",
    ]);
    let mut names: Vec<String> = std::fs::read_dir(&rrd)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let expected = ["office", "corridor_t", "glass_corridor", "dynamic_pedestrians", "dynamic_doors"]
        .iter()
        .enumerate()
        .map(|(i, s)| format!("{i:03}-{s}-seed0-r0.rrd"))
        .collect::<Vec<_>>();
    assert_eq!(names, expected);
    for name in &names {
        let rows = contents(&tool, &rrd.join(name));
        assert!(count(&rows, egonav_viz::entity::CAMERA_RGB, "Image") >= 4, "{name}: 2 s at 2 Hz");
    }

    // A training walk: the scene, the walker's trail and camera, a frame per rendered frame.
    let data = tmp.path().join("walks");
    let rrd = tmp.path().join("walk-rrd");
    ok(&[
        "record",
        "--scenes",
        &format!("{root}/scenes/office.toml"),
        "--minutes",
        "0.05",
        "--walk-seconds",
        "3",
        "--out",
        data.to_str().unwrap(),
        "--no-sync",
        "--quiet",
        "--json",
        "--rrd",
        rrd.to_str().unwrap(),
    ]);
    let walks: Vec<_> = std::fs::read_dir(&rrd).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(walks.len(), 1, "{walks:?}");
    let rows = contents(&tool, &walks[0]);
    use egonav_viz::entity as e;
    assert!(count(&rows, e::SCENE_BOXES, "Boxes3D") > 0);
    assert!(count(&rows, e::ROBOT_TRAIL, "LineStrips3D") >= 3, "a trail point a second");
    assert_eq!(count(&rows, e::ROBOT_LINKS, "Points3D"), 0, "no robot in a walk");
    assert_eq!(count(&rows, e::CAMERA_RGB, "Image"), 15, "3 s at 5 Hz");
    assert_eq!(count(&rows, e::CAMERA, "Transform3D"), 60, "3 s at 20 Hz");

    // An offline evaluation of the shipped model: a window timeline step per window, with the
    // VM, the past, the truth and every predicting row's futures.
    let rec = tmp.path().join("office");
    let scene = format!("{root}/scenes/office.toml");
    ok(&["sim", "frames", &scene, "--seed", "3", "--frames", "220", "--out", rec.to_str().unwrap()]);
    let file = tmp.path().join("eval.rrd");
    let model = format!("{root}/models/default");
    let args = ["eval", "offline", "--data", rec.to_str().unwrap(), "--model", &model, "--samples", "3"];
    let json = ok(&[
        &args[..],
        &["--max-windows", "2", "--every", "5", "--quiet", "--json", "--rrd", file.to_str().unwrap()],
    ]
    .concat());
    let table: serde_json::Value = serde_json::from_str(&json).unwrap();
    let windows = table["windows"].as_u64().unwrap();
    assert!(windows >= 1);
    let rows = contents(&tool, &file);
    assert_eq!(count(&rows, e::VM_RGB, "Image"), windows);
    assert_eq!(count(&rows, e::PAST, "LineStrips3D"), windows);
    assert_eq!(count(&rows, e::TRUTH, "LineStrips3D"), windows);
    for row in ["Ours", "w/o video features", "Constant velocity"] {
        let entity = egonav_viz::eval::row_entity(row);
        assert_eq!(count(&rows, &entity, "LineStrips3D"), windows, "{entity}: {rows:?}");
    }
}
