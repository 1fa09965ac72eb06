//! Scenario and suite files (egonav-bench): the input as the text of a scenario file in the
//! repository's `scenarios/` (so `scene = "../scenes/office.toml"` resolves to the real scenes),
//! read as `scenario::read_toml` reads a file and validated by `Scenario::from_value` (which also
//! generates the scene once); the same text as a suite file, through `Suite::load` (a file: the
//! suite parser has no text API) in a scratch copy of `scenarios/` and `scenes/`; and JSON input
//! as a suite report (`SuiteReport::read`, the `--baseline` and shard files).
#![no_main]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use egonav_bench::scenario::Scenario;
use egonav_bench::suite::{Suite, SuiteReport};
use libfuzzer_sys::fuzz_target;

/// Where the input "is": a file inside the repository's `scenarios/`.
const SCENARIO_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/fuzz.toml");
const REPO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

/// A scratch copy of `scenarios/` and `scenes/` (so relative paths resolve as in the repository),
/// and the suite and report files the input is written to.
struct Scratch {
    suite: PathBuf,
    report: PathBuf,
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("scratch dir");
    for entry in std::fs::read_dir(from).expect("read dir").flatten() {
        let path = entry.path();
        if path.is_dir() {
            copy_dir(&path, &to.join(entry.file_name()));
        } else {
            std::fs::copy(&path, to.join(entry.file_name())).expect("copy");
        }
    }
}

fn scratch() -> &'static Scratch {
    static SCRATCH: OnceLock<Scratch> = OnceLock::new();
    SCRATCH.get_or_init(|| {
        // Kept for the process's life; `ci/fuzz` points TMPDIR at a folder it removes afterwards.
        let dir = tempfile::Builder::new().prefix("egonav-fuzz-scenario").tempdir().expect("tempdir").keep();
        for sub in ["scenarios", "scenes"] {
            copy_dir(&Path::new(REPO).join(sub), &dir.join(sub));
        }
        Scratch { suite: dir.join("scenarios/fuzz-suite.toml"), report: dir.join("report.json") }
    })
}

/// `EGONAV_FUZZ_DEBUG=1`: print what each parser made of an input (to check that seeds parse).
fn debug() -> bool {
    static DEBUG: OnceLock<bool> = OnceLock::new();
    *DEBUG.get_or_init(|| std::env::var_os("EGONAV_FUZZ_DEBUG").is_some())
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let file = Path::new(SCENARIO_FILE);
    // What `scenario::read_toml` does with a file's text.
    if let Ok(table) = toml::from_str::<toml::Table>(text) {
        let scenario = Scenario::from_value(toml::Value::Table(table.clone()), file);
        if debug() {
            eprintln!("scenario: {:?}", scenario.map(|s| s.name));
        }
        if table.contains_key("episodes") {
            let s = scratch();
            std::fs::write(&s.suite, data).expect("write suite");
            let suite = Suite::load(&s.suite, &[]);
            if debug() {
                eprintln!("suite: {:?}", suite.map(|s| s.entries.len()));
            }
        }
    }
    if text.trim_start().starts_with('{') {
        let s = scratch();
        std::fs::write(&s.report, data).expect("write report");
        let _ = SuiteReport::read(&s.report);
    }
});
