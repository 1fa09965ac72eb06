//! The wire, end to end, on loopback only (every participant is limited to 127.0.0.1; Linux's
//! `lo` has no multicast, so discovery is unicast): `egonav drive` against `egonav sim serve` in
//! two processes, compared with the in-process `egonav run`; the served robot stopping within
//! 0.2 s of the stack being killed; and a DDS we did not write (cyclonedds) as the peer.
//!
//! The tests share the bench's DDS domain (the only one `egonav drive` commands without the
//! real-robot flag), so they run one at a time.

#![allow(clippy::unwrap_used)]

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

mod common;

static DDS: Mutex<()> = Mutex::new(());
const DOMAIN: &str = "42";

fn scenario_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.toml"))
}

fn scenario() -> PathBuf {
    scenario_file("corridor_straight")
}

fn spawn(args: &[&str]) -> Child {
    let mut command = Command::new(env!("CARGO_BIN_EXE_egonav"));
    command.args(args);
    drained(command)
}

/// The output of running children, read as it comes: a child that writes more than a pipe holds
/// (DDS warnings, say) would otherwise block on its stderr until the test reads it, and stall.
static OUTPUT: Mutex<Vec<Drain>> = Mutex::new(Vec::new());

/// A child's id and the threads reading its stdout and stderr.
type Drain = (u32, std::thread::JoinHandle<String>, std::thread::JoinHandle<String>);

/// Spawns `command` with its stdout and stderr read by threads from the start (see [`OUTPUT`]).
fn drained(mut command: Command) -> Child {
    let mut child = command.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let reader = |mut pipe: Box<dyn Read + Send>| {
        std::thread::Builder::new()
            .name("drain".into())
            .spawn(move || {
                let mut text = String::new();
                let mut bytes = Vec::new();
                pipe.read_to_end(&mut bytes).ok();
                text.push_str(&String::from_utf8_lossy(&bytes));
                text
            })
            .unwrap()
    };
    let out = reader(Box::new(child.stdout.take().unwrap()));
    let err = reader(Box::new(child.stderr.take().unwrap()));
    OUTPUT.lock().unwrap_or_else(|e| e.into_inner()).push((child.id(), out, err));
    child
}

/// What `child` (spawned by [`drained`]) wrote, once it has exited: (stdout, stderr).
fn output_of(child: &Child) -> (String, String) {
    let mut all = OUTPUT.lock().unwrap_or_else(|e| e.into_inner());
    let i = all.iter().position(|(id, _, _)| *id == child.id()).unwrap();
    let (_, out, err) = all.remove(i);
    (out.join().unwrap(), err.join().unwrap())
}

/// Waits for `child` up to `limit`; kills it and fails past it. Its (status, stdout, stderr).
fn wait(mut child: Child, limit: Duration, what: &str) -> (std::process::ExitStatus, String, String) {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let (out, err) = output_of(&child);
            return (status, out, err);
        }
        if start.elapsed() > limit {
            child.kill().ok();
            child.wait().ok();
            let (_, err) = output_of(&child);
            panic!("{what} ran past {limit:?}:\n{err}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn signal(child: &Child, sig: &str) {
    let status = Command::new("kill").args([sig, &child.id().to_string()]).status().unwrap();
    assert!(status.success(), "kill {sig}");
}

/// A drive config: the constant-velocity baseline with `egonav run`'s seed for the episode and
/// the scenario's default fixed latency (0.5 s), so both runs make the same decisions from the
/// same inputs.
fn drive_config(dir: &Path) -> PathBuf {
    drive_config_for(dir, "corridor_straight")
}

fn drive_config_for(dir: &Path, scenario: &str) -> PathBuf {
    drive_config_with(dir, scenario, "")
}

/// The same with `rhc` as the `[stack.rhc]` table's body.
fn drive_config_with(dir: &Path, scenario: &str, rhc: &str) -> PathBuf {
    let seed = egonav_core::hash::fnv1a(format!("{scenario}/seed0/repeat0/predictor").as_bytes());
    let path = dir.join("drive.toml");
    std::fs::write(
        &path,
        format!(
            "[stack]\npredictor = \"constant-velocity\"\nseed = {seed}\nlatency_s = 0.5\n[stack.rhc]\n{rhc}"
        ),
    )
    .unwrap();
    path
}

fn drive(config: &Path, extra: &[&str]) -> Child {
    let mut args = vec![
        "drive",
        "--robot",
        "g1",
        "--domain",
        DOMAIN,
        "--interface",
        "127.0.0.1",
        "--config",
        config.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    spawn(&args)
}

fn serve(duration_s: &str, log: &Path) -> Child {
    serve_scenario(&scenario(), duration_s, log)
}

fn serve_scenario(scenario: &Path, duration_s: &str, log: &Path) -> Child {
    serve_with(scenario, duration_s, log, &[])
}

/// `egonav sim serve` with more `--param KEY=VALUE`s.
fn serve_with(scenario: &Path, duration_s: &str, log: &Path, params: &[&str]) -> Child {
    let duration = format!("duration_s={duration_s}");
    let mut args = vec![
        "sim",
        "serve",
        scenario.to_str().unwrap(),
        "--param",
        &duration,
        "--param",
        "stack.predictor=constant-velocity",
        "--domain",
        DOMAIN,
        "--log",
        log.to_str().unwrap(),
        "--json",
    ];
    for p in params {
        args.extend(["--param", p]);
    }
    spawn(&args)
}

fn log_lines(log: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn drive_refuses_the_robot_domain_without_the_supervision_flag() {
    let out = common::egonav(&["drive", "--robot", "g1", "--duration-s", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--i-am-supervising-a-real-robot") && err.contains("domain 0"), "{err}");
    let out = common::egonav(&["sim", "serve", scenario().to_str().unwrap(), "--domain", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("real robot"));
}

/// `egonav drive` against `egonav sim serve`, 15 s of the straight corridor, matches `egonav run`.
///
/// What differs, and so the tolerance: the in-process run is lockstep (the stack's tick at t sees
/// exactly the world at t); the served run is paced to the wall clock in two processes, so the
/// stack's ticks fall anywhere between the world's 20 Hz ticks, a command reaches the world up to
/// one tick (plus DDS latency, ≈1 ms on loopback) later, and the stack's 0.5 s plan latency is
/// counted in wall time. The same frames, poses (bit-exact through the wire) and predictor seed
/// go in, so the runs agree in duration exactly and in what the operator did (interventions
/// ±1), and the distance walked within 25%. Measured (constant velocity, 15 s of the straight
/// corridor, in process 12.22 m): served 11.58, 11.60 and 11.84 m on an idle machine, and once
/// 9.86 m (−19%) in a CI run (why is not known; the in-process run is the same with the
/// recovery's 3 m and 6 m probes, so the controller's change is not it).
#[test]
fn drive_against_serve_matches_the_in_process_run() {
    drive_against_serve_matches_the_in_process_run_with(&[]);
}

/// The same on the G1's MuJoCo body: Unitree's loco API over a physically simulated G1 (stop 32,
/// by hand: served 10.92 m, in process 11.21 m, no takeover on either).
#[test]
fn drive_against_serve_matches_the_in_process_run_on_the_mujoco_body() {
    drive_against_serve_matches_the_in_process_run_with(&["robot.backend=mujoco"]);
}

/// `egonav drive` against `egonav sim serve` for 15 s of the corridor walks within 25% of the
/// distance and ±1 intervention of the same episode run in process, with `params` on both.
fn drive_against_serve_matches_the_in_process_run_with(params: &[&str]) {
    let _one = DDS.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let file = scenario();
    let mut args = vec![
        "run",
        file.to_str().unwrap(),
        "--param",
        "duration_s=15",
        "--param",
        "stack.predictor=constant-velocity",
    ];
    for p in params {
        args.extend(["--param", p]);
    }
    args.push("--json");
    let local: serde_json::Value = serde_json::from_str(&common::ok(&args)).unwrap();
    if let Some(backend) = params.iter().find_map(|p| p.strip_prefix("robot.backend=")) {
        assert_eq!(local["backend"], backend);
    }

    let log = tmp.path().join("serve.jsonl");
    let served = serve_with(&file, "15", &log, params);
    let driver = drive(&drive_config(tmp.path()), &["--duration-s", "120"]);
    let (status, out, err) = wait(served, Duration::from_secs(240), "egonav sim serve");
    assert!(status.success(), "serve failed:\n{err}");
    assert!(err.contains("THE BENCH IS PLAYING A G1"), "the banner: {err}");
    // The DDS library's per-proxy warnings (30 a second, 1.3 KB each) stay out of the log.
    assert!(!err.contains("WARN rustdds") && err.len() < 64 * 1024, "{} bytes of stderr", err.len());
    signal(&driver, "-TERM");
    let (dstatus, _, derr) = wait(driver, Duration::from_secs(30), "egonav drive");
    assert!(dstatus.success(), "drive failed:\n{derr}");
    assert!(derr.contains("zero velocity sent"), "{derr}");
    let remote: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(remote["backend"], local["backend"], "the served body is the in-process one");

    let d = |v: &serde_json::Value| v["score"]["distance_m"].as_f64().unwrap();
    let n = |v: &serde_json::Value| v["score"]["takeovers"].as_array().unwrap().len() as i64;
    let t = |v: &serde_json::Value| v["score"]["duration_s"].as_f64().unwrap();
    let commands = log_lines(&log).iter().filter(|l| l["event"] == "command").count();
    eprintln!(
        "in-process: {:.2} m, {} interventions; served: {:.2} m, {} interventions, {commands} commands \
         received in {:.1} s\nserve: {err}\ndrive: {derr}",
        d(&local),
        n(&local),
        d(&remote),
        n(&remote),
        t(&remote)
    );
    assert!((t(&local) - t(&remote)).abs() < 1e-6, "same duration");
    assert!((n(&local) - n(&remote)).abs() <= 1, "interventions within ±1");
    let rel = (d(&local) - d(&remote)).abs() / d(&local).max(1e-9);
    assert!(rel <= 0.25, "distance within 25%: {} vs {}", d(&local), d(&remote));
    assert!(d(&remote) > 3.0, "the served robot walked");
    assert!(commands as f64 > 15.0 * 20.0 * 0.8, "commands came at about the control rate: {commands}");
}

/// The glass corridor, 15 s: the baseline does not see the glass and the safety operator takes
/// over (in process at 3.3 s and 10.8 s). On the wire the takeover reaches the stack as the
/// remote's key in `LowState`, and the stack stops for the operator there too. This scene is
/// chaotic: a tick's delay can decide whether the robot grazes a pane, and after a takeover the
/// operator has moved the robot at a different moment, so the paths part. Measured, six served
/// runs: takeovers at [2.96], [2.96, 11.65], [3.28, 9.49], [6.68] s, 5.4–8.7 m (in process
/// 5.54 m). So the count is compared (±1, at least one), not the distance or the times. Both
/// sides drive the paper's controller, whose ball query does not see the panes' frames (the
/// shipped footprint query does, and keeps the robot off the glass here).
#[test]
fn the_operator_takeover_crosses_the_wire() {
    let _one = DDS.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let file = scenario_file("glass_corridor");
    let params = [
        "--param",
        "duration_s=15",
        "--param",
        "stack.predictor=constant-velocity",
        "--param",
        "stack.rhc.paper=true",
        "--json",
    ];
    let mut args = vec!["run", file.to_str().unwrap()];
    args.extend_from_slice(&params);
    let local: serde_json::Value = serde_json::from_str(&common::ok(&args)).unwrap();
    let log = tmp.path().join("serve.jsonl");
    let served = serve_scenario(&file, "15", &log);
    let driver =
        drive(&drive_config_with(tmp.path(), "glass_corridor", "paper = true\n"), &["--duration-s", "120"]);
    let (status, out, err) = wait(served, Duration::from_secs(240), "egonav sim serve");
    assert!(status.success(), "serve failed:\n{err}");
    signal(&driver, "-TERM");
    let (dstatus, _, derr) = wait(driver, Duration::from_secs(30), "egonav drive");
    assert!(dstatus.success(), "drive failed:\n{derr}");
    let remote: serde_json::Value = serde_json::from_str(&out).unwrap();
    let takeovers = |v: &serde_json::Value| -> Vec<f64> {
        v["score"]["takeovers"].as_array().unwrap().iter().map(|t| t["t"].as_f64().unwrap()).collect()
    };
    let (tl, tr) = (takeovers(&local), takeovers(&remote));
    eprintln!(
        "in-process: {:.2} m, takeovers at {tl:?}; served: {:.2} m, takeovers at {tr:?}\ndrive: {derr}",
        local["score"]["distance_m"].as_f64().unwrap(),
        remote["score"]["distance_m"].as_f64().unwrap(),
    );
    assert!(!tl.is_empty() && !tr.is_empty(), "a takeover in both runs");
    assert!((tl.len() as i64 - tr.len() as i64).abs() <= 1, "interventions within ±1");
    assert!(derr.contains("operator_override"), "the stack saw the operator's key: {derr}");
}

/// SIGKILL leaves the watchdog no chance: the robot must stop because the last command's
/// duration (0.15 s) expires. Measured on the served side in simulated time (paced 1:1 to the
/// wall clock, whose epoch it logs): the world's first stopped tick after the last command,
/// minus the moment that command was sent (its DDS source timestamp), is at most 0.2 s (0.15 s
/// plus at most one 50 ms tick). The kill came after that send, so the robot stopped within
/// 0.2 s of the kill.
#[test]
fn a_killed_stack_stops_the_served_robot_within_0_2_s() {
    let _one = DDS.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("serve.jsonl");
    let served = serve("12", &log);
    let driver = drive(&drive_config(tmp.path()), &["--duration-s", "120"]);
    // Kill while the robot walks: after 2 s of moving commands.
    let start = Instant::now();
    loop {
        let moving = log_lines(&log)
            .iter()
            .filter(|l| l["event"] == "command" && l["vx"].as_f64().unwrap_or(0.0) > 0.2)
            .count();
        if moving >= 40 {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "the robot never walked");
        std::thread::sleep(Duration::from_millis(20));
    }
    signal(&driver, "-KILL");
    let killed_at = egonav_dds::epoch_now();
    wait(driver, Duration::from_secs(10), "killed drive");
    let (status, _, err) = wait(served, Duration::from_secs(240), "egonav sim serve");
    assert!(status.success(), "serve failed:\n{err}");
    let lines = log_lines(&log);
    let last = lines.iter().rposition(|l| l["event"] == "command").unwrap();
    let cmd = &lines[last];
    assert!(cmd["vx"].as_f64().unwrap() > 0.0, "the last command moved the robot: {cmd}");
    assert!(cmd["wall_s"].as_f64().unwrap() <= killed_at + 0.05, "no command after the kill: {cmd}");
    let stop = lines[last..].iter().find(|l| l["event"] == "stop").expect("the robot stopped");
    let dt = stop["sim_s"].as_f64().unwrap() - cmd["sent_s"].as_f64().unwrap();
    eprintln!(
        "last command sent at {} s, taken at {} s (sim), stopped at {} s: {dt:.3} s after the send; \
         on the wall clock the stop was logged {:.3} s after the kill",
        cmd["sent_s"],
        cmd["sim_s"],
        stop["sim_s"],
        stop["wall_s"].as_f64().unwrap() - killed_at
    );
    assert!((0.0..=0.2 + 1e-9).contains(&dt), "stopped {dt} s after the last command was sent");
    assert!((cmd["duration_s"].as_f64().unwrap() - 0.15).abs() < 1e-6, "commands hold 0.15 s");
}

/// cyclonedds (Python) as the peer: SET_VELOCITY requests to `egonav sim serve`, answers, state
/// and odometry back (`tests/dds/interop.py`). Skipped, saying so, when cyclonedds is missing.
#[test]
fn cyclonedds_drives_the_served_robot() {
    let _one = DDS.lock().unwrap_or_else(|e| e.into_inner());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/dds/interop.py");
    let probe = Command::new("python3").args(["-c", "import cyclonedds"]).output();
    if !probe.is_ok_and(|o| o.status.success()) {
        eprintln!(
            "SKIPPED cyclonedds_drives_the_served_robot: python3 with cyclonedds is not available \
             (python3 -m pip install cyclonedds==11.0.1; ci/test installs it)"
        );
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("serve.jsonl");
    let served = serve("8", &log);
    let mut peer = Command::new("python3");
    peer.arg(&script).arg(DOMAIN);
    let peer = drained(peer);
    let (pstatus, pout, perr) = wait(peer, Duration::from_secs(120), "interop.py");
    let (status, _, err) = wait(served, Duration::from_secs(120), "egonav sim serve");
    eprintln!("interop.py: {pout}{perr}\nserve: {err}");
    assert!(pstatus.success(), "the cyclonedds peer failed:\n{pout}{perr}");
    assert!(pout.contains("OK: the served robot walked"), "{pout}");
    assert!(status.success(), "serve failed:\n{err}");
}
