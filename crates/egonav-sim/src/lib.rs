//! `egonav-sim`: the bench world the EgoNav stack is tested in. It moves the G1 robot model and
//! its sensor rig (`egonav-robot`) with a G1-like locomotion model ([`locomotion`]), scene generators driven
//! by `scenes/*.toml` ([`scene`]), a deterministic rapier3d world with doors, carts and
//! social-force pedestrians ([`world`], [`agents`]), and simulated D455/T265-like sensors
//! ([`render`], [`odometry`]). [`sequence`] yields camera sequences for the recording writer;
//! [`walker`] is the human-like walker that wears the chest rig for training data.
//!
//! Invariant: this crate depends on `egonav-core` and `egonav-robot` and on no other egonav crate: it knows nothing of
//! the stack (VM, model, controller), the recording format or the CLI. Every random draw comes from
//! a seeded stream ([`rng`]); the same scene, seed and commands give bit-identical results.
//! rapier/parry use glam; conversion to egonav-core's nalgebra types happens only in [`world`].
//!
//! Closed loop: [`sequence::Simulation`] (`observe()` a frame + rig pose + odometry, then
//! `advance(|world| command)` one 20 Hz tick). A whole camera sequence for the recording writer
//! (20 Hz RGB-D frames, rig poses, odometry, mount and intrinsics, all in memory, about 0.8 MB per
//! 424×240 frame):
//!
//! ```
//! use egonav_sim::scene::Scene;
//! use egonav_sim::sequence::{SequenceConfig, WanderPilot, simulate_scene};
//!
//! let scene_file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenes/office.toml");
//! let scene = Scene::load(std::path::Path::new(scene_file), 7)?;
//! let config = SequenceConfig { frames: 3, ..SequenceConfig::default() };
//! let seq = simulate_scene(scene, 7, &config, WanderPilot::default())?;
//! assert_eq!((seq.frames.len(), seq.poses.len()), (3, 3));
//! assert_eq!(seq.intrinsics.width, 424);
//! # Ok::<(), egonav_sim::SimError>(())
//! ```

#![forbid(unsafe_code)]

pub mod agents;
pub mod geometry;
pub mod locomotion;
mod mujoco;
pub mod odometry;
pub mod record;
pub mod render;
pub mod rng;
pub mod scene;
pub mod sequence;
pub mod walker;
pub mod world;

mod error;

pub use self::error::{Result, SimError};

/// Third-party crates whose types appear in this crate's API.
pub mod external {
    pub use image;
    pub use rapier3d;
}
