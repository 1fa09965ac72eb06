//! Scene files (egonav-sim): the input as the text of a file in the repository's `scenes/`,
//! parsed and validated by `SceneSpec::from_toml_str` (what `SceneSpec::load` calls), then
//! generated with a seed (`scene::generate`), which must stay cheap and bounded for any valid spec.
#![no_main]

use std::path::Path;

use egonav_sim::scene::{SceneSpec, generate};
use libfuzzer_sys::fuzz_target;

const SCENE_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenes/fuzz.toml");

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(spec) = SceneSpec::from_toml_str(text, Path::new(SCENE_FILE)) {
        let seed = egonav_core::hash::fnv1a(data);
        let _ = generate(&spec, seed);
    }
});
