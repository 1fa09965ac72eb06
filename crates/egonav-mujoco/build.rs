//! Makes MuJoCo's C library findable when cargo runs what links it (`cargo test`, `cargo run`,
//! nextest): a copy in this package's OUT_DIR, named as a link-search path inside the target
//! directory, which cargo puts on the dynamic library path of every program it runs that depends
//! on this crate. mujoco-rs's own build script has already checked MUJOCO_DYNAMIC_LINK_DIR (set by
//! `.cargo/config.toml`, filled by `ci/mujoco-install`) and linked the library from there.

use std::path::PathBuf;

const LIBRARY: &str = "libmujoco.so.3.17.0";

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") else {
        panic!("MUJOCO_DYNAMIC_LINK_DIR is not set: run ci/mujoco-install (see .cargo/config.toml)");
    };
    let source = PathBuf::from(&dir).join(LIBRARY);
    println!("cargo::rerun-if-changed={}", source.display());
    let Some(out) = std::env::var_os("OUT_DIR").map(PathBuf::from) else {
        panic!("cargo did not set OUT_DIR");
    };
    if let Err(e) = std::fs::copy(&source, out.join(LIBRARY)) {
        panic!("{}: {e}; run ci/mujoco-install", source.display());
    }
    println!("cargo::rustc-link-search=native={}", out.display());
}
