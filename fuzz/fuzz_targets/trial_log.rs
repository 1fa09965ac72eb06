//! Field data (egonav-score, egonav-model): the input as a field trial's JSON Lines log
//! (`trial_log::parse`, what `trial_log::read` calls, which scores it), and as a pedestrian
//! benchmark file of `frame ped x y` lines (`pedestrians::parse`, then its 20-frame `windows`).
#![no_main]

use std::path::Path;

use egonav_model::pedestrians;
use egonav_score::trial_log;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let _ = trial_log::parse(text, Path::new("trials/fuzz.jsonl"));
    if let Ok(tracks) = pedestrians::parse(text) {
        let _ = pedestrians::windows(&tracks, 1);
    }
});
