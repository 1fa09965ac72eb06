//! `egonav record`, run as a user runs it: a tiny recording over two scenes, the split index, a
//! bit-identical second run, and recovery from interruptions (a walk cut mid-row is resumed, one
//! without a manifest is restarted), each ending in the same bytes as an uninterrupted run.

#![allow(clippy::unwrap_used, reason = "tests")]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

mod common;

use common::{assert_same_tree, egonav, ok};

fn scenes() -> String {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    format!("{},{}", dir.join("office.toml").display(), dir.join("corridor_t.toml").display())
}

fn record(out: &Path) -> serde_json::Value {
    let text = ok(&[
        "record",
        "--scenes",
        &scenes(),
        "--minutes",
        "0.4",
        "--walk-seconds",
        "12",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--json",
    ]);
    serde_json::from_str(&text).unwrap()
}

fn truncate_at(path: &Path, fraction: f64) {
    let len = std::fs::metadata(path).unwrap().len();
    let f = std::fs::OpenOptions::new().write(true).open(path).unwrap();
    f.set_len((len as f64 * fraction) as u64).unwrap();
}

#[test]
fn record_writes_split_walks_repeats_exactly_and_recovers_from_interruptions() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));

    let summary = record(&a);
    assert_eq!(summary["walks"], 2, "{summary}");
    assert_eq!(summary["recorded"], 2, "{summary}");
    assert_eq!(summary["categories"]["static"], 1);
    assert_eq!(summary["categories"]["corridor"], 1);

    // The index: each walk once, its split named by its directory, counts that add up.
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("splits.json")).unwrap()).unwrap();
    let walks = index["walks"].as_array().unwrap();
    assert_eq!(walks.len(), 2);
    let mut samples_by_split: BTreeMap<String, u64> = BTreeMap::new();
    for w in walks {
        let dir = w["dir"].as_str().unwrap();
        let split = w["split"].as_str().unwrap();
        assert!(["train", "val", "test"].contains(&split), "{w}");
        assert_eq!(dir, format!("{split}/{}-s{}", w["scene"].as_str().unwrap(), w["seed"]), "{w}");
        assert!((w["duration_s"].as_f64().unwrap() - 11.95).abs() < 1e-6, "{w}");
        assert_eq!(w["poses"], 240, "12 s at 20 Hz: {w}");
        assert_eq!(w["frames"], 60, "12 s at 5 Hz: {w}");
        // 100 past + 100 future poses need 9.95 s: presents from 4.95 s to 6.95 s every 0.25 s.
        assert_eq!(w["samples"], 9, "{w}");
        assert!(w["distance_m"].as_f64().unwrap() > 5.0, "the walker walked: {w}");
        *samples_by_split.entry(split.to_string()).or_default() += w["samples"].as_u64().unwrap();
        let verified = ok(&["recording", "verify", a.join(dir).to_str().unwrap()]);
        assert!(verified.starts_with("ok: 60 frames, 240 poses"), "{verified}");
    }
    for (split, n) in &samples_by_split {
        assert_eq!(index["splits"][split]["samples"].as_u64().unwrap(), *n, "{split}");
        assert_eq!(summary["splits"][split]["samples"].as_u64().unwrap(), *n, "{split}");
    }

    // Same arguments, another folder: the same bytes.
    record(&b);
    assert_same_tree(&a, &b);

    // A second run skips what is finished.
    let again = record(&a);
    assert_eq!((again["skipped"].as_u64(), again["recorded"].as_u64()), (Some(2), Some(0)), "{again}");

    // Interrupted mid-walk: the manifest says unfinished and both tables end in a cut row, with
    // images beyond the last complete row left over. The walk is resumed, not redone.
    let cut = a.join(walks[1]["dir"].as_str().unwrap());
    let manifest_path = cut.join("manifest.json");
    let mut manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    manifest["complete"] = false.into();
    manifest["frame_count"] = serde_json::Value::Null;
    manifest["pose_count"] = serde_json::Value::Null;
    std::fs::write(&manifest_path, serde_json::to_string_pretty(&manifest).unwrap()).unwrap();
    truncate_at(&cut.join("poses.csv"), 0.55);
    truncate_at(&cut.join("frames.csv"), 0.45);
    let unfinished = egonav(&["recording", "verify", cut.to_str().unwrap()]);
    assert!(!unfinished.status.success(), "an unfinished walk is refused as such");
    let resumed = record(&a);
    assert_eq!((resumed["resumed"].as_u64(), resumed["skipped"].as_u64()), (Some(1), Some(1)), "{resumed}");
    assert_same_tree(&a, &b);

    // Interrupted before the manifest was written: restarted from scratch.
    let gone = a.join(walks[0]["dir"].as_str().unwrap());
    std::fs::remove_file(gone.join("manifest.json")).unwrap();
    let restarted = record(&a);
    assert_eq!(restarted["restarted"].as_u64(), Some(1), "{restarted}");
    assert_same_tree(&a, &b);

    // A folder is only extended with the settings it was recorded with.
    let out = egonav(&[
        "record",
        "--scenes",
        &scenes(),
        "--minutes",
        "0.4",
        "--walk-seconds",
        "12",
        "--frame-hz",
        "10",
        "--out",
        a.to_str().unwrap(),
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("splits.json") && err.contains("frame_hz: 10"), "{err}");
}

#[test]
fn record_refuses_bad_arguments_naming_them() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    for (args, needle) in [
        (vec!["--minutes", "1", "--frame-hz", "3"], "--frame-hz 3"),
        (vec!["--minutes", "0"], "--minutes 0"),
        (vec!["--minutes", "1", "--walk-seconds", "0.5"], "--walk-seconds 0.5"),
    ] {
        let mut full = vec!["record", "--scenes", "scenes", "--out", out.to_str().unwrap()];
        full.extend(args);
        let o = Command::new(env!("CARGO_BIN_EXE_egonav"))
            .args(&full)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{full:?}: {err}");
    }
    let o = egonav(&["record", "--scenes", "no/such/dir", "--minutes", "1", "--out", out.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such/dir"));
}
