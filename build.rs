//! The `egonav` binary links MuJoCo's C library (through egonav-sim's MuJoCo body): an rpath to
//! where `ci/mujoco-install` put it (`.mujoco/lib`, from `.cargo/config.toml`), so the binary runs
//! straight from the target directory, as `ci/demo` runs it.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg-bins=-Wl,-rpath,{dir}");
    }
}
