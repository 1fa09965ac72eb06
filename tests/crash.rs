//! Crash safety, as a user meets it: `egonav record` and `egonav train` killed with SIGKILL at
//! seeded random moments, again and again on the same folder. After every kill, everything the
//! command had reported as written (the walks in `splits.json`; the checkpoints with a manifest)
//! reads back whole and equals the uninterrupted run's, nothing half-written is accepted (an
//! unfinished walk is refused by `recording verify`), and the resumed run finishes with the same
//! bytes as an uninterrupted one.

#![allow(clippy::unwrap_used, reason = "tests")]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use egonav_model::checkpoint;
use egonav_model::external::candle_core::Device;

mod common;

use common::{assert_same_tree, egonav, ok};

/// Seeded moments in `[lo, hi)` (SplitMix64), so a failing kill can be replayed.
struct Moments(u64);

impl Moments {
    fn next(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Runs `egonav args` and kills it with SIGKILL after `after`; whether it was still running.
fn kill_after(args: &[&str], after: Duration) -> bool {
    let deadline = Instant::now() + after;
    kill_when(args, &|| Instant::now() >= deadline, Duration::ZERO)
}

/// Runs `egonav args`, waits until `ready()` holds, then `then` longer, and kills it with
/// SIGKILL; whether it was still running.
fn kill_when(args: &[&str], ready: &dyn Fn() -> bool, then: Duration) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_egonav"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut deadline: Option<Instant> = None;
    loop {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        if deadline.is_none() && ready() {
            deadline = Some(Instant::now() + then);
        }
        if deadline.is_some_and(|d| Instant::now() >= d) {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    true
}

/// Walks of the recording: 0.6 min of 12 s walks.
const WALKS: usize = 3;
/// Training steps of the killed runs, and their checkpoint period: 6 checkpoints, so a kill can
/// land after the first and before the last twice over.
const STEPS: u64 = 12;
const EVERY: u64 = 2;

fn record_args(out: &Path) -> Vec<String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let scenes = ["office", "corridor_t", "glass_corridor"]
        .map(|s| dir.join(format!("{s}.toml")).display().to_string())
        .join(",");
    ["record", "--scenes", &scenes, "--minutes", "0.6", "--walk-seconds", "12", "--out"]
        .iter()
        .map(|s| s.to_string())
        .chain([out.display().to_string(), "--quiet".into()])
        .collect()
}

/// What a killed `record` left: the walks its index lists are whole and equal the reference's;
/// any other walk folder is either whole and equal too (finished just before the index was
/// rewritten) or refused as unfinished.
fn check_killed_recording(crash: &Path, reference: &Path) -> usize {
    let mut listed = Vec::new();
    if crash.join("splits.json").exists() {
        let text = std::fs::read_to_string(crash.join("splits.json")).unwrap();
        let index: serde_json::Value = serde_json::from_str(&text).expect("splits.json is whole");
        for w in index["walks"].as_array().unwrap() {
            listed.push(w["dir"].as_str().unwrap().to_string());
        }
    }
    for split in ["train", "val", "test"] {
        let Ok(entries) = std::fs::read_dir(crash.join(split)) else { continue };
        for e in entries {
            let rel = format!("{split}/{}", e.unwrap().file_name().to_string_lossy());
            let dir = crash.join(&rel);
            let verified = egonav(&["recording", "verify", dir.to_str().unwrap()]);
            if listed.contains(&rel) || verified.status.success() {
                assert!(verified.status.success(), "{rel} is listed but does not verify");
                assert_same_tree(&reference.join(&rel), &dir);
            } else {
                let err = String::from_utf8_lossy(&verified.stderr);
                assert!(!err.is_empty(), "{rel}: refused with a message");
            }
        }
    }
    listed.len()
}

#[test]
fn record_killed_at_random_moments_loses_nothing_and_resumes_to_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let (reference, crash) = (tmp.path().join("reference"), tmp.path().join("crash"));
    let start = Instant::now();
    let r = record_args(&reference);
    ok(&r.iter().map(String::as_str).collect::<Vec<_>>());
    let full = start.elapsed().as_secs_f64();
    let c = record_args(&crash);
    let c: Vec<&str> = c.iter().map(String::as_str).collect();
    let mut moments = Moments(0x5eed_0001);
    let mut kills = 0;
    for _ in 0..4 {
        // A moment within the work still to do (finished walks are skipped on resume), so the
        // kill lands mid-run however far earlier runs got and however loaded the machine is.
        let listed = check_killed_recording(&crash, &reference);
        let left = 1.0 - listed as f64 / WALKS as f64;
        if left <= 0.0 {
            break;
        }
        let at = moments.next(0.15, 0.5) * full * left;
        let killed = kill_after(&c, Duration::from_secs_f64(at));
        kills += usize::from(killed);
        let whole = check_killed_recording(&crash, &reference);
        eprintln!("record killed at {at:.2} s of {full:.2} s: {killed}, {whole} walks listed whole");
    }
    assert!(kills >= 2, "at least two kills landed mid-run ({kills}; run takes {full:.1} s)");
    ok(&c);
    assert_same_tree(&reference, &crash);
}

fn train_args(out: &Path, rec: &Path, resume: bool) -> Vec<String> {
    let mut a: Vec<String> = [
        "train",
        "vae",
        "--steps",
        &STEPS.to_string(),
        "--batch",
        "2",
        "--checkpoint-every",
        &EVERY.to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.push("--quiet".into());
    a.extend(["--out".into(), out.display().to_string(), "--recordings".into(), rec.display().to_string()]);
    if resume {
        a.push("--resume".into());
    }
    a
}

/// The loss log without its wall-clock column (samples/s).
fn losses(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("loss.csv")).unwrap();
    text.lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect()
}

#[test]
fn train_killed_at_random_moments_keeps_whole_checkpoints_and_resumes_to_the_same_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("office");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/office.toml");
    // 11 s of walking: 5 windows of 5 s past + 5 s future.
    ok(&["sim", "frames", scene, "--seed", "3", "--frames", "220", "--out", rec.to_str().unwrap()]);
    let (reference, crash) = (tmp.path().join("reference"), tmp.path().join("crash"));
    let start = Instant::now();
    let r = train_args(&reference, &rec, false);
    ok(&r.iter().map(String::as_str).collect::<Vec<_>>());
    let full = start.elapsed().as_secs_f64();
    let mut moments = Moments(0x5eed_0002);
    let mut kills = 0;
    for i in 0..3 {
        let a = train_args(&crash, &rec, i > 0);
        // Progress, not wall time, picks the moment (the machine's load varies): the kill comes
        // a seeded 0–400 ms after the checkpoint of a seeded later step appears, so it falls
        // inside the following steps or while a checkpoint is being written.
        let done = checkpoint::list(&crash, "vae").last().map_or(0, |(step, _)| *step);
        if done + 2 * EVERY > STEPS {
            break;
        }
        let ahead = 1 + (moments.next(0.0, 2.0) as u64).min((STEPS - done) / EVERY - 2);
        let target = done + EVERY * ahead;
        let wait = Duration::from_secs_f64(moments.next(0.0, 0.4));
        let marker = crash.join(format!("vae-{target:08}.json"));
        let args: Vec<&str> = a.iter().map(String::as_str).collect();
        let killed = kill_when(&args, &|| marker.exists(), wait);
        kills += usize::from(killed);
        let at = wait.as_secs_f64();
        eprintln!(
            "train killed {at:.2} s after the checkpoint of step {target} (run takes {full:.2} s): {killed}, {} checkpoints",
            checkpoint::list(&crash, "vae").len()
        );
        // Every checkpoint with a manifest loads whole (size and checksum) and equals the
        // reference's at that step.
        for (step, name) in checkpoint::list(&crash, "vae") {
            let (manifest, _) = checkpoint::load(&crash, &name, &Device::Cpu)
                .unwrap_or_else(|e| panic!("checkpoint {name} after kill {i}: {e}"));
            assert_eq!(manifest.step, step);
            for ext in ["safetensors", "json"] {
                let f = format!("{name}.{ext}");
                assert!(
                    std::fs::read(crash.join(&f)).unwrap() == std::fs::read(reference.join(&f)).unwrap(),
                    "{f}"
                );
            }
        }
    }
    assert!(kills >= 2, "at least two kills landed mid-run ({kills}; run takes {full:.1} s)");
    let a = train_args(&crash, &rec, true);
    ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    for f in [format!("vae-{STEPS:08}.safetensors"), format!("vae-{STEPS:08}.json")] {
        assert!(std::fs::read(crash.join(&f)).unwrap() == std::fs::read(reference.join(&f)).unwrap(), "{f}");
    }
    assert_eq!(losses(&crash), losses(&reference), "the loss log, step by step");
}
