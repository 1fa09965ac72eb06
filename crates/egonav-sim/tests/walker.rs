//! The human-like walker in the generated worlds, checked against the world's own geometry (not
//! the walker's belief): it never passes through walls, glass, closed doors or people; it walks at
//! human speeds; it waits at a closed door; it takes different branches with different seeds; and
//! it replays bit-identically.

#![allow(clippy::unwrap_used, reason = "tests")]

use std::path::{Path, PathBuf};

use egonav_core::SemanticClass;
use egonav_core::hash::Fnv1a;
use egonav_sim::geometry::Solid;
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
            assert!(
                trace.penetration < 0.002,
                "{name} seed {seed}: overlap {} m: {}",
                trace.penetration,
                trace.worst
            );
            // A person does not brush past furniture: touching anything is rare (< 2% of steps).
            assert!(
                trace.static_touches < 40,
                "{name} seed {seed}: touched walls or furniture in {} steps",
                trace.static_touches
            );
            // It goes somewhere (a walk that stands still proves nothing).
            assert!(len > 8.0, "{name} seed {seed}: walked only {len} m");
        }
    }
    eprintln!("walked {total_m:.0} m in all");
}

/// Planar speeds at 20 Hz of a walk's ground-truth positions.
fn speeds(xy: &[[f32; 2]]) -> Vec<f32> {
    xy.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) * 20.0).collect()
}

#[test]
fn walker_walks_at_human_speeds_with_variation_between_people() {
    let mut all = Vec::new();
    let mut walk_means = Vec::new();
    let mut within_sd = Vec::new();
    for name in
        ["corridor_straight", "corridor_loop", "corridor_l", "glass_atrium", "terrain", "dynamic_pedestrians"]
    {
        for seed in 0..3 {
            let trace = walk_checked(scene(name, seed), seed, 30.0);
            let moving: Vec<f32> = speeds(&trace.xy).into_iter().filter(|v| *v > 0.5).collect();
            assert!(moving.len() > 200, "{name} seed {seed}: moving only {} ticks", moving.len());
            let mean = moving.iter().sum::<f32>() / moving.len() as f32;
            let sd = (moving.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / moving.len() as f32).sqrt();
            eprintln!("{name} seed {seed}: {mean:.3} ± {sd:.3} m/s over {} ticks", moving.len());
            walk_means.push(mean);
            within_sd.push(sd);
            all.extend(moving);
        }
    }
    let n = all.len() as f32;
    let mean = all.iter().sum::<f32>() / n;
    all.sort_by(f32::total_cmp);
    let p95 = all[(0.95 * n) as usize];
    let m = walk_means.len() as f32;
    let mm = walk_means.iter().sum::<f32>() / m;
    let between = (walk_means.iter().map(|v| (v - mm).powi(2)).sum::<f32>() / (m - 1.0)).sqrt();
    eprintln!("all: mean {mean:.3} m/s, p95 {p95:.3}, sd between walkers {between:.3}");
    assert!((1.2..=1.4).contains(&mean), "mean walking speed {mean} m/s");
    assert!(p95 < 1.8, "p95 {p95} m/s");
    assert!(between > 0.03, "people differ: sd of their mean speeds {between} m/s");
    assert!(
        within_sd.iter().all(|sd| *sd > 0.02),
        "speed varies within a walk (turns, people): {within_sd:?}"
    );
}

const DOOR_SCENE: &str = r#"
name = "door_wait"
category = "dynamic"
start = [1.0, 0.0, 0.0]

[corridor]
shape = "straight"
width = 2.4
length = 14.0

[[walls]]
from = [7.0, -1.2]
to = [7.0, 1.2]

[[doors]]
at = [7.0, 0.0]
wall_deg = 90.0
width = 1.2
mode = "closed_for"
closed_until_s = 9.0
"#;

#[test]
fn walker_waits_at_a_closed_door_and_goes_through_when_it_opens() {
    let spec = SceneSpec::from_toml_str(DOOR_SCENE, Path::new("<door test>")).unwrap();
    let scene = generate(&spec, 0).unwrap();
    let config = WalkConfig::default().noiseless();
    let mut walk = Walk::new(scene, 0, &config).unwrap();
    walk.walker = walk.walker.clone().with_itinerary([[12.5, 0.0]]);
    let mut xs = Vec::new();
    let mut waiting_at = Vec::new();
    for _ in 0..(18 * 20) {
        let [x, _, _] = walk.sim.world.robot_planar();
        xs.push(x);
        waiting_at.push(walk.walker.waiting_at_door());
        walk.advance();
    }
    let at = |t: f32| xs[(t * 20.0) as usize];
    eprintln!("x at 4, 6, 8.5, 9.5, 12, 17 s: {:?}", [4.0, 6.0, 8.5, 9.5, 12.0, 17.0].map(at));
    // Walked up to the door (a sliding door: it stops about 0.7 m before it) …
    assert!(at(6.0) > 5.6, "reached the door: x = {}", at(6.0));
    // … stood there while it was closed …
    let closed: Vec<f32> = xs[(6.5 * 20.0) as usize..(9.0 * 20.0) as usize].to_vec();
    let spread = closed.iter().fold(0.0f32, |m, x| m.max((x - closed[0]).abs()));
    assert!(spread < 0.05, "stood still in front of the closed door: moved {spread} m");
    assert!(closed.iter().all(|x| *x < 7.0 - 0.25), "never in the doorway while closed");
    assert!(waiting_at[(8.5 * 20.0) as usize], "says it is waiting at a door");
    // … and went through once it opened (it opens from 9 s, fully at 10 s).
    assert!(at(12.0) > 8.0, "through the door: x = {}", at(12.0));
    let furthest = xs.iter().fold(0.0f32, |m, x| m.max(*x));
    assert!(furthest > 11.5, "reached the goal: x = {furthest}");
    assert_eq!(walk.walker.stats().door_waits, 1);
}

#[test]
fn walker_takes_different_branches_at_a_t_junction_with_different_seeds() {
    // corridor_t: main run along x (0–20 m, |y| < 1), branch up the y axis from x = 10–12.
    let (mut branch, mut main, mut neither) = (0, 0, 0);
    for seed in 0..16 {
        let trace = walk_checked(scene("corridor_t", seed), seed, 18.0);
        let first = trace.xy.iter().find_map(|p| {
            if p[1] > 2.5 {
                Some("branch")
            } else if p[0] > 14.0 {
                Some("main")
            } else {
                None
            }
        });
        match first {
            Some("branch") => branch += 1,
            Some(_) => main += 1,
            None => neither += 1,
        }
    }
    eprintln!("branch {branch}, straight on {main}, neither {neither}");
    assert!(
        branch >= 3 && main >= 3,
        "both ways taken: branch {branch}, straight on {main}, neither {neither}"
    );
}

fn walk_hash(name: &str, seed: u64, ticks: u64) -> u64 {
    let mut walk = Walk::new(scene(name, seed), seed, &WalkConfig::default()).unwrap();
    let mut h = Fnv1a::default();
    for k in 0..ticks {
        let obs = walk.observe(k % 4 == 0).unwrap();
        if let Some(f) = &obs.frame {
            h.update(f.rgb().as_flattened());
            for d in f.depth() {
                h.update(&d.to_le_bytes());
            }
            h.update(f.semantic());
        }
        for p in [&obs.pose, &obs.odometry] {
            h.update(&p.t.to_le_bytes());
            let iso = &p.world_from_rig;
            for v in iso.translation.vector.iter().chain(iso.rotation.coords.iter()) {
                h.update(&v.to_le_bytes());
            }
        }
        walk.advance();
    }
    h.finish()
}

#[test]
fn walker_same_seed_gives_a_bit_identical_walk() {
    let a = walk_hash("dynamic_pedestrians", 3, 60);
    assert_eq!(a, walk_hash("dynamic_pedestrians", 3, 60), "same seed, same frames and poses");
    assert_ne!(a, walk_hash("dynamic_pedestrians", 4, 60), "another seed walks elsewhere");
}

#[test]
fn walker_chest_bobs_at_the_step_frequency_at_chest_height() {
    let mut walk = Walk::new(scene("corridor_straight", 1), 1, &WalkConfig::default().noiseless()).unwrap();
    let mut z = Vec::new();
    for k in 0..(14 * 20) {
        let obs = walk.observe(false).unwrap();
        if k >= 3 * 20 {
            z.push(obs.pose.world_from_rig.translation.z);
        }
        walk.advance();
    }
    let person = *walk.walker.person();
    let mean = z.iter().sum::<f32>() / z.len() as f32;
    let (lo, hi) = z.iter().fold((f32::MAX, f32::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let crossings = z.windows(2).filter(|w| (w[0] - mean) * (w[1] - mean) < 0.0).count();
    let bob_hz = crossings as f32 / 2.0 / (z.len() as f32 / 20.0);
    eprintln!(
        "chest {:.3} m (person {:.3}), bob {:.3} m p-p at {bob_hz:.2} Hz",
        mean,
        person.chest_height,
        hi - lo
    );
    assert!(
        (mean - person.chest_height).abs() < 0.01,
        "rig at chest height: {mean} vs {}",
        person.chest_height
    );
    assert!((0.02..0.07).contains(&(hi - lo)), "bob peak to peak {} m", hi - lo);
    // Two bobs per stride: the step frequency, ≈ 1.9 steps/s at 1.3 m/s.
    assert!((1.6..2.3).contains(&bob_hz), "bob at {bob_hz} Hz");
}
