//! The human-like walker in the generated worlds, checked against the world's own geometry (not
//! the walker's belief): it never passes through walls, glass, closed doors or people; it walks at
//! human speeds; it waits at a closed door; it takes different branches with different seeds; and
//! it replays bit-identically.

#![allow(clippy::unwrap_used, reason = "tests")]

use std::path::{Path, PathBuf};

use egonav_core::SemanticClass;
use egonav_sim::geometry::Solid;
use egonav_sim::rng::Fnv1a;
use egonav_sim::scene::{Scene, SceneSpec, generate};
use egonav_sim::walker::{Walk, WalkConfig};
use egonav_sim::world::Body;

fn scene_files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 10, "{files:?}");
    files
}

fn scene(name: &str, seed: u64) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenes/{name}.toml"));
    Scene::load(&path, seed).unwrap()
}

/// What one walk did, measured on the world's ground truth.
#[derive(Debug, Default)]
struct Trace {
    /// Rig positions at 20 Hz.
    xy: Vec<[f32; 2]>,
    /// Deepest overlap of the body disc with anything solid, m (0 = none).
    penetration: f32,
    /// What it overlapped most, for the message.
    worst: String,
    /// Physics steps touching a static solid or a door.
    static_touches: usize,
    /// Physics steps touching a person or a cart.
    people_touches: usize,
}

/// Solids that stand where the body is (0.1–1.4 m above the floor): everything but floor, rough
/// ground and what hangs overhead.
fn body_height(s: &Solid) -> bool {
    let (z0, z1) = s.z_range();
    !matches!(s.class, SemanticClass::Ground | SemanticClass::RoughGround) && z1 > 0.1 && z0 < 1.4
}

/// Walks `seconds` stepping the world by hand, checking the body after every physics step.
fn walk_checked(scene: Scene, seed: u64, seconds: f64) -> Trace {
    let config = WalkConfig::default().noiseless();
    let statics: Vec<Solid> = scene.solids.iter().filter(|s| body_height(s)).copied().collect();
    let mut walk = Walk::new(scene, seed, &config).unwrap();
    let r = walk.sim.world.config().robot_radius;
    let mut trace = Trace::default();
    let steps = (seconds * walk.sim.world.steps_per_second()).round() as u64;
    for k in 0..steps {
        if k % 5 == 0 {
            let [x, y, _] = walk.sim.world.robot_planar();
            trace.xy.push([x, y]);
        }
        let cmd = walk.walker.command(&walk.sim.world);
        walk.sim.world.step(cmd);
        let world = &walk.sim.world;
        let [x, y, _] = world.robot_planar();
        let dynamic = world.dynamic_solids();
        for s in statics.iter().chain(&dynamic) {
            let overlap = r - s.distance_2d([x, y]);
            if overlap > trace.penetration {
                trace.penetration = overlap;
                trace.worst = format!("{:?} at t = {:.2} s, body at ({x:.2}, {y:.2})", s, world.time());
            }
        }
        for c in world.contacts() {
            match c.body {
                Body::Static(_) | Body::Door(_) => trace.static_touches += 1,
                Body::Pedestrian(_) | Body::Cart(_) => trace.people_touches += 1,
            }
        }
    }
    trace
}

fn path_length(xy: &[[f32; 2]]) -> f32 {
    xy.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

#[test]
fn walker_never_passes_through_walls_glass_closed_doors_or_people() {
    let mut total_m = 0.0;
    for file in scene_files() {
        for seed in 0..3 {
            let scene = Scene::load(&file, seed).unwrap();
            let name = scene.name.clone();
            let trace = walk_checked(scene, seed, 20.0);
            let len = path_length(&trace.xy);
            total_m += len;
            eprintln!(
                "{name} seed {seed}: {len:.1} m, penetration {:.4} m, touches static {} people {}",
                trace.penetration, trace.static_touches, trace.people_touches
            );
            // The kinematic character keeps a 1 cm offset; 2 mm covers float rounding.
            assert!(trace.penetration < 0.002, "{name} seed {seed}: overlap {} m: {}", trace.penetration, trace.worst);
            // It goes somewhere (a walk that stands still proves nothing).
            assert!(len > 8.0, "{name} seed {seed}: walked only {len} m");
        }
    }
    eprintln!("walked {total_m:.0} m in all");
}
