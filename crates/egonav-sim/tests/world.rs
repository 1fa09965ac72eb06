//! The bench world: determinism, and what stops the robot (walls, glass, closed doors, people,
//! stairs) and what does not (open doors, rough ground).

#![allow(clippy::unwrap_used, reason = "test helpers may panic")]

use std::path::{Path, PathBuf};

use egonav_core::SemanticClass;
use egonav_sim::locomotion::VelocityCommand;
use egonav_sim::odometry::{Odometry, OdometryDrift};
use egonav_sim::render::{CameraConfig, Renderer};
use egonav_sim::rng::rng_for;
use egonav_sim::scene::{Scene, SceneSpec, generate};
use egonav_sim::sequence::{SequenceConfig, Simulation, WanderPilot, record, simulate_scene};
use egonav_sim::world::{World, WorldConfig};

fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes")
}

fn scene(text: &str, seed: u64) -> Scene {
    generate(&SceneSpec::from_toml_str(text, Path::new("inline.toml")).unwrap(), seed).unwrap()
}

fn drive(world: &mut World, cmd: VelocityCommand, seconds: f32) {
    let steps = (seconds / world.config().dt).round() as usize;
    for _ in 0..steps {
        world.step(cmd);
    }
}

/// The robot's disc never overlaps a solid that blocks it.
fn assert_clear_of_walls(world: &World) {
    let [x, y, _] = world.robot_planar();
    let r = world.config().robot_radius;
    for s in &world.scene().solids {
        let (z0, z1) = s.z_range();
        let blocks =
            !matches!(s.class, SemanticClass::Ground | SemanticClass::RoughGround) && z1 > 0.1 && z0 < 1.5;
        if blocks {
            let d = s.distance_2d([x, y]);
            assert!(d > r - 0.02, "robot at ({x:.3}, {y:.3}) is {d:.3} m from {:?} {:?}", s.class, s.center);
        }
    }
}

#[test]
fn same_scene_seed_and_commands_are_bit_identical() {
    let path = scenes_dir().join("dynamic_pedestrians.toml");
    let run = |seed: u64| {
        let scene = Scene::load(&path, seed).unwrap();
        let config = SequenceConfig { frames: 30, ..SequenceConfig::default() };
        simulate_scene(scene, seed, &config, WanderPilot::default()).unwrap()
    };
    let (a, b, c) = (run(3), run(3), run(4));
    assert_eq!(a.frames.len(), 30);
    assert_eq!(a.content_hash(), b.content_hash());
    assert_eq!(a, b, "frames and poses bit-identical");
    assert_ne!(a.content_hash(), c.content_hash(), "another seed gives another run");
    // The run really moved and saw people: it is not trivially constant.
    let (p0, p1) = (a.poses[0].world_from_rig.translation, a.poses[29].world_from_rig.translation);
    assert!((p1.vector - p0.vector).norm() > 0.5, "robot walked {}", (p1.vector - p0.vector).norm());
    assert!(a.frames.iter().any(|f| f.semantic().contains(&SemanticClass::Movable.index())));
    // 20 Hz stamps.
    for (k, p) in a.poses.iter().enumerate() {
        assert!((p.t - k as f64 * 0.05).abs() < 1e-9);
    }
}

#[test]
fn determinism_does_not_depend_on_what_ran_before() {
    let path = scenes_dir().join("dynamic_crowd.toml");
    let one = |warmup: bool| {
        if warmup {
            // Unrelated work first: another world, other RNG streams.
            let other = Scene::load(&scenes_dir().join("kitchen.toml"), 9).unwrap();
            let mut w = World::new(other, WorldConfig::default(), 9).unwrap();
            drive(&mut w, VelocityCommand::new(0.5, 0.0, 0.3), 1.0);
        }
        let scene = Scene::load(&path, 1).unwrap();
        let world = World::new(scene, WorldConfig::default(), 1).unwrap();
        let renderer = Renderer::new(world.scene(), CameraConfig::default());
        let odo = Odometry::new(OdometryDrift::default(), rng_for("crowd", 1, "odometry"));
        let mut sim = Simulation::from_parts(world, renderer, odo);
        let seq = record(&mut sim, 10, |_| VelocityCommand::new(0.8, 0.0, 0.1)).unwrap();
        seq.content_hash()
    };
    assert_eq!(one(false), one(true));
}

#[test]
fn the_robot_cannot_pass_any_wall() {
    let mut files: Vec<PathBuf> =
        std::fs::read_dir(scenes_dir()).unwrap().map(|e| e.unwrap().path()).collect();
    files.retain(|p| p.extension().is_some_and(|e| e == "toml"));
    files.sort();
    assert!(files.len() >= 10, "{} scene files", files.len());
    for path in files {
        let mut world = World::new(Scene::load(&path, 0).unwrap(), WorldConfig::default(), 0).unwrap();
        let [x0, y0, x1, y1] = world.scene().bounds;
        // Full speed in eight headings, 12 s each, turning on the spot in between.
        for k in 0..8 {
            drive(
                &mut world,
                VelocityCommand::new(0.0, 0.0, 1.0),
                std::f32::consts::FRAC_PI_4 / 1.0 * (k as f32 / 8.0 + 0.5),
            );
            let steps = (12.0 / world.config().dt) as usize;
            for _ in 0..steps {
                world.step(VelocityCommand::new(1.0, 0.0, 0.0));
                let [x, y, _] = world.robot_planar();
                assert!(
                    x > x0 && x < x1 && y > y0 && y < y1,
                    "{}: robot left the scene at ({x}, {y})",
                    path.display()
                );
            }
            assert_clear_of_walls(&world);
        }
    }
}

#[test]
fn glass_stops_the_robot() {
    // Corridor along x, the +y wall is glass at y = 1.2 (free space below it).
    let mut world = World::new(
        Scene::load(&scenes_dir().join("glass_corridor.toml"), 0).unwrap(),
        WorldConfig::default(),
        0,
    )
    .unwrap();
    drive(&mut world, VelocityCommand::new(0.0, 0.0, 1.0), std::f32::consts::FRAC_PI_2 / 1.0 + 0.3);
    drive(&mut world, VelocityCommand::new(1.0, 0.0, 0.0), 6.0);
    let [_, y, yaw] = world.robot_planar();
    assert!(yaw.sin() > 0.9, "facing the glass: yaw {yaw}");
    assert!(y < 1.2 - 0.24 && y > 0.8, "stopped at the glass, y = {y}");
    assert!(world.contacts().iter().any(|c| c.glass), "touching glass: {:?}", world.contacts());
}

const DOOR_SCENE: &str = r#"
name = "door_test"
category = "dynamic"
start = [1.0, 0.0, 0.0]
[corridor]
shape = "straight"
width = 2.0
length = 12.0
[[walls]]
from = [5.0, -1.0]
to = [5.0, 1.0]
[[doors]]
at = [5.0, 0.0]
wall_deg = 90.0
width = 1.0
mode = "MODE"
closed_until_s = 8.0
"#;

#[test]
fn a_closed_door_stops_the_robot_and_an_open_one_does_not() {
    let run = |mode: &str, seconds: f32| {
        let mut world =
            World::new(scene(&DOOR_SCENE.replace("MODE", mode), 0), WorldConfig::default(), 0).unwrap();
        drive(&mut world, VelocityCommand::new(0.8, 0.0, 0.0), seconds);
        (world.robot_planar()[0], world.contacts().to_vec())
    };
    let (x, contacts) = run("closed", 8.0);
    assert!(x < 5.0 - 0.24 && x > 4.0, "closed door: x = {x}");
    assert!(contacts.iter().any(|c| c.class == SemanticClass::Door), "{contacts:?}");
    let (x, _) = run("open", 8.0);
    assert!(x > 6.0, "open door: x = {x}");
    // Closed for the first 8 s, then it opens and the waiting robot walks through.
    let (x, _) = run("closed_for", 7.5);
    assert!(x < 5.0, "still closed at 7.5 s: x = {x}");
    let (x, _) = run("closed_for", 14.0);
    assert!(x > 6.0, "open after 8 s: x = {x}");
    // On approach: it opens as the robot comes near.
    let (x, _) = run("approach", 10.0);
    assert!(x > 6.0, "approach door let the robot through: x = {x}");
}

#[test]
fn a_door_told_to_close_closes_in_about_a_second_blocks_and_reopens_when_told() {
    use egonav_sim::scene::DoorMode;
    let mut world =
        World::new(scene(&DOOR_SCENE.replace("MODE", "open"), 0), WorldConfig::default(), 0).unwrap();
    drive(&mut world, VelocityCommand::STOP, 0.5);
    assert!(world.door_openness()[0] > 0.99);
    assert!(!world.set_door_mode(1, DoorMode::Closed), "no door 1");
    assert!(world.set_door_mode(0, DoorMode::Closed));
    drive(&mut world, VelocityCommand::STOP, 1.05);
    assert!(world.door_openness()[0] < 1e-3, "closed: {:?}", world.door_openness());
    drive(&mut world, VelocityCommand::new(0.8, 0.0, 0.0), 6.0);
    let x = world.robot_planar()[0];
    assert!(x < 5.0 - 0.24, "the closed door stops the robot: x = {x}");
    world.set_door_mode(0, DoorMode::Open);
    drive(&mut world, VelocityCommand::new(0.8, 0.0, 0.0), 4.0);
    assert!(world.robot_planar()[0] > 6.0, "through once it reopened: {:?}", world.robot_planar());
}

#[test]
fn a_person_added_while_the_world_runs_walks_across_blocks_and_leaves() {
    let text = r#"
name = "passer_test"
category = "dynamic"
start = [1.0, 3.0, 0.0]
[hall]
width = 10.0
depth = 6.0
"#;
    let mut world = World::new(scene(text, 0), WorldConfig::default(), 0).unwrap();
    drive(&mut world, VelocityCommand::STOP, 0.5);
    let i = world.add_pedestrian([3.0, 1.5], [3.0, 4.5], 1.2, true);
    assert_eq!(i, 0);
    assert_eq!(world.dynamic_solids().len(), 1, "rendered as a solid");
    // Already walking: half way across after 1.25 s, in the robot's way (a ray hits them).
    drive(&mut world, VelocityCommand::STOP, 1.25);
    let p = world.crowd().pedestrians[0].pos;
    assert!((p[1] - 3.0).abs() < 0.3, "crossing: {p:?}");
    let hit = world.cast_ray(
        &egonav_core::math::Point3::new(1.0, 3.0, 1.0),
        &egonav_core::math::Vector3::x(),
        5.0,
        false,
    );
    assert!(matches!(hit.map(|h| h.class), Some(SemanticClass::Movable)), "{hit:?}");
    drive(&mut world, VelocityCommand::STOP, 2.0);
    assert!(!world.crowd().pedestrians[0].active, "left on arrival");
    assert!(world.dynamic_solids().is_empty());
}

#[test]
fn stairs_block_and_rough_ground_does_not() {
    let text = r#"
name = "terrain_test"
category = "terrain"
start = [1.0, 3.0, 0.0]
[hall]
width = 10.0
depth = 6.0
stair_steps = 6
"#;
    let mut world = World::new(scene(text, 0), WorldConfig::default(), 0).unwrap();
    drive(&mut world, VelocityCommand::new(1.0, 0.0, 0.0), 12.0);
    let first_step = 10.0 - 0.2 - 6.0 * 0.3;
    let x = world.robot_planar()[0];
    assert!(
        x < first_step - 0.24 && x > first_step - 0.4,
        "stopped at the first riser: x = {x}, step at {first_step}"
    );
    assert!(world.contacts().iter().any(|c| c.class == SemanticClass::Stair));
    // Rough ground patches are walked over.
    let rough = Scene::load(&scenes_dir().join("terrain.toml"), 0).unwrap();
    let patch = rough.solids.iter().find(|s| s.class == SemanticClass::RoughGround).unwrap().center;
    let [sx, sy, _] = rough.start;
    let mut world = World::new(rough, WorldConfig::default(), 0).unwrap();
    let heading = (patch.y - sy).atan2(patch.x - sx);
    world.teleport_robot(sx, sy, heading);
    let dist = (patch.x - sx).hypot(patch.y - sy);
    drive(&mut world, VelocityCommand::new(0.8, 0.0, 0.0), dist / 0.8 + 1.0);
    let [x, y, _] = world.robot_planar();
    assert!((x - sx).hypot(y - sy) > dist - 0.3, "walked onto the rough patch: ({x}, {y}) towards {patch:?}");
}

#[test]
fn people_block_the_robot() {
    let text = r#"
name = "person_test"
category = "dynamic"
start = [1.0, 3.0, 0.0]
[hall]
width = 10.0
depth = 6.0
[[pedestrians]]
mode = "gather"
count = 1
from = [4.0, 3.0]
to = [4.0, 3.0]
spread = 0.0
oblivious = true
"#;
    let mut world = World::new(scene(text, 0), WorldConfig::default(), 0).unwrap();
    let mut closest = f32::MAX;
    let mut touched = false;
    for _ in 0..600 {
        world.step(VelocityCommand::new(1.0, 0.0, 0.0));
        let [x, y, _] = world.robot_planar();
        let p = world.crowd().pedestrians[0].pos;
        closest = closest.min((p[0] - x).hypot(p[1] - y));
        touched |= world.contacts().iter().any(|c| c.class == SemanticClass::Movable);
    }
    // The robot bumps into the person and slides around them, never through.
    assert!(touched, "the robot reached the person");
    assert!(closest > 0.5 - 0.02, "bodies overlapped: {closest} m between centres");
    assert!(world.robot_planar()[0] > 5.0, "slid past: {:?}", world.robot_planar());
}

#[test]
fn pedestrians_keep_out_of_walls_and_apart_in_a_crowd() {
    let mut world = World::new(
        Scene::load(&scenes_dir().join("dynamic_crowd.toml"), 2).unwrap(),
        WorldConfig::default(),
        2,
    )
    .unwrap();
    let r = world.crowd().params.radius;
    let walls: Vec<_> =
        world.scene().solids.iter().filter(|s| s.class == SemanticClass::Wall).copied().collect();
    assert!(!walls.is_empty());
    let goal = [8.0f32, 6.0];
    let mean_goal_dist = |w: &World| {
        let p = &w.crowd().pedestrians;
        p.iter().map(|p| (p.pos[0] - goal[0]).hypot(p.pos[1] - goal[1])).sum::<f32>() / p.len() as f32
    };
    let start = mean_goal_dist(&world);
    let mut min_pair = f32::MAX;
    for step in 0..2000 {
        // The robot walks into the crowd too.
        world.step(VelocityCommand::new(0.6, 0.0, 0.0));
        if step % 5 != 0 {
            continue;
        }
        let peds = &world.crowd().pedestrians;
        for (i, a) in peds.iter().enumerate() {
            for w in &walls {
                assert!(w.distance_2d(a.pos) > r - 0.01, "person {i} in a wall at {:?}", a.pos);
            }
            for b in &peds[i + 1..] {
                min_pair = min_pair.min((a.pos[0] - b.pos[0]).hypot(a.pos[1] - b.pos[1]));
            }
        }
    }
    let end = mean_goal_dist(&world);
    assert!(end < start * 0.6, "the crowd gathered: mean distance to the goal {start} -> {end}");
    assert!(min_pair > 2.0 * r - 0.02, "closest pair {min_pair} m apart (bodies {} m wide)", 2.0 * r);
    let [x, y, _] = world.robot_planar();
    for p in &world.crowd().pedestrians {
        assert!((p.pos[0] - x).hypot(p.pos[1] - y) > r + world.config().robot_radius - 0.02);
    }
}

#[test]
fn pedestrians_avoid_the_robot_unless_oblivious() {
    let text = |oblivious: bool| {
        format!(
            r#"
name = "avoid_test"
category = "dynamic"
start = [5.0, 3.0, 180.0]
[hall]
width = 12.0
depth = 6.0
[[pedestrians]]
mode = "alone"
count = 1
from = [1.0, 3.0]
to = [11.0, 3.0]
spread = 0.0
oblivious = {oblivious}
"#
        )
    };
    let closest = |oblivious: bool| {
        let mut world = World::new(scene(&text(oblivious), 0), WorldConfig::default(), 0).unwrap();
        let mut closest = f32::MAX;
        for _ in 0..600 {
            world.step(VelocityCommand::default());
            let p = world.crowd().pedestrians[0].pos;
            closest = closest.min((p[0] - 5.0).hypot(p[1] - 3.0));
        }
        closest
    };
    let (seeing, blind) = (closest(false), closest(true));
    assert!(seeing > blind + 0.1, "a person who sees the robot keeps more distance: {seeing} vs {blind}");
    assert!(blind >= 0.5 - 0.02, "nobody walks through the robot: {blind}");
}

#[test]
fn odometry_drifts_slowly_and_only_when_switched_on() {
    let scene = Scene::load(&scenes_dir().join("corridor_straight.toml"), 0).unwrap();
    let mut config = SequenceConfig { frames: 400, ..SequenceConfig::default() };
    config.world.locomotion.noise = false;
    let seq = simulate_scene(scene.clone(), 0, &config, WanderPilot { speed: 1.0, clearance: 1.0 }).unwrap();
    let travelled: f32 = seq
        .poses
        .windows(2)
        .map(|w| (w[1].world_from_rig.translation.vector - w[0].world_from_rig.translation.vector).norm())
        .sum();
    let last = seq.poses.len() - 1;
    let err = (seq.odometry[last].world_from_rig.translation.vector
        - seq.poses[last].world_from_rig.translation.vector)
        .norm();
    assert!(travelled > 15.0, "walked {travelled} m");
    assert!(err > 0.001 && err < 0.03 * travelled, "drift {err} m over {travelled} m");
    config.odometry.enabled = false;
    let exact = simulate_scene(scene, 0, &config, WanderPilot { speed: 1.0, clearance: 1.0 }).unwrap();
    let err = (exact.odometry[last].world_from_rig.translation.vector
        - exact.poses[last].world_from_rig.translation.vector)
        .norm();
    assert!(err < 1e-3, "no drift when off: {err}");
}

#[test]
fn walking_bobs_the_camera_and_swings_the_legs() {
    let path = scenes_dir().join("corridor_straight.toml");
    let heights = |gait_motion: bool| {
        let mut config = WorldConfig::default();
        config.locomotion.gait_motion = gait_motion;
        config.locomotion.noise = false;
        let mut world = World::new(Scene::load(&path, 0).unwrap(), config, 0).unwrap();
        drive(&mut world, VelocityCommand::new(0.8, 0.0, 0.0), 2.0);
        let mut z = Vec::new();
        let mut feet_dx = Vec::new();
        let model = world.robot_model().clone();
        let (l, r) = (
            model.link_index("left_ankle_roll_link").unwrap(),
            model.link_index("right_ankle_roll_link").unwrap(),
        );
        for _ in 0..200 {
            world.step(VelocityCommand::new(0.8, 0.0, 0.0));
            z.push(world.camera_pose().translation.z);
            let links = world.link_poses();
            let pelvis = world.pelvis_pose();
            let local = |i: usize| (pelvis.inverse() * links[i]).translation.x;
            feet_dx.push(local(l) - local(r));
        }
        let (lo, hi) = z.iter().fold((f32::MAX, f32::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
        let (flo, fhi) = feet_dx.iter().fold((f32::MAX, f32::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
        (hi - lo, flo, fhi)
    };
    let (bob, flo, fhi) = heights(true);
    assert!(bob > 0.01 && bob < 0.06, "camera bob {bob} m peak to peak");
    // The feet alternate: each is in front of the other during the stride.
    assert!(flo < -0.15 && fhi > 0.15, "feet fore-aft difference ranges {flo}..{fhi}");
    let (bob, _, _) = heights(false);
    assert!(bob < 1e-4, "no bob when gait motion is off: {bob}");
}

#[test]
fn timer_doors_follow_their_schedule_and_carts_never_push_the_robot() {
    let mut world = World::new(
        Scene::load(&scenes_dir().join("dynamic_doors.toml"), 0).unwrap(),
        WorldConfig::default(),
        0,
    )
    .unwrap();
    // Door 0: open 5 s, closed 5 s from t = 0; leaves travel in 1 s.
    let mut samples = Vec::new();
    for _ in 0..1950 {
        world.step(VelocityCommand::default());
        samples.push((world.time(), world.door_openness()[0]));
    }
    let at = |t: f64| samples.iter().find(|(s, _)| (*s - t).abs() < 1e-6).map(|(_, o)| *o).unwrap();
    assert!(at(1.5) > 0.99 && at(4.9) > 0.99, "open in the first phase");
    assert!(at(6.5) < 0.01 && at(9.9) < 0.01, "closed in the second");
    assert!(at(11.5) > 0.99, "open again");
    // Door 2 stays closed for the first 20 s (now t = 19.5 s).
    assert!(world.door_openness()[2] < 0.01);
    // A robot standing on the cart's track stops the cart.
    let text = r#"
name = "cart_test"
category = "dynamic"
start = [5.0, 2.0, 0.0]
[hall]
width = 10.0
depth = 4.0
[[carts]]
from = [1.0, 2.0]
to = [9.0, 2.0]
speed = 1.0
"#;
    let mut world = World::new(scene(text, 0), WorldConfig::default(), 0).unwrap();
    drive(&mut world, VelocityCommand::default(), 8.0);
    let cart = world.dynamic_solids().into_iter().find(|s| s.class == SemanticClass::Movable).unwrap();
    let gap = cart.distance_2d([5.0, 2.0]);
    assert!(gap > 0.25 && gap < 0.4, "cart waits in front of the robot: gap {gap}");
    let [x, y, _] = world.robot_planar();
    assert!((x - 5.0).abs() < 1e-3 && (y - 2.0).abs() < 1e-3, "the robot was not pushed");
}
