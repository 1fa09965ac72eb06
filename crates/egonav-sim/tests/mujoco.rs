//! The bench world with the robot's body in MuJoCo (`RobotBackend::Mujoco`): the same scenes,
//! the same seam (`World::step` with a velocity command), the G1 walked by Unitree's policy.

#![allow(clippy::unwrap_used, reason = "test helpers may panic")]

use std::path::{Path, PathBuf};

use egonav_core::SemanticClass;
use egonav_sim::locomotion::VelocityCommand;
use egonav_sim::scene::{Scene, SceneSpec, generate};
use egonav_sim::world::{Body, RobotBackend, World, WorldConfig};

fn mujoco() -> WorldConfig {
    WorldConfig { backend: RobotBackend::Mujoco, ..WorldConfig::default() }
}

fn hall(start: [f32; 3]) -> Scene {
    let text = format!(
        "name = \"mujoco_hall\"\ncategory = \"static\"\nstart = [{}, {}, {}]\n[hall]\nwidth = 8.0\ndepth = 6.0\n",
        start[0], start[1], start[2]
    );
    generate(&SceneSpec::from_toml_str(&text, Path::new("inline.toml")).unwrap(), 0).unwrap()
}

fn drive(world: &mut World, cmd: VelocityCommand, seconds: f32) {
    for _ in 0..(seconds / world.config().dt).round() as usize {
        world.step(cmd);
    }
}

#[test]
fn stepping_in_place_sways_the_pelvis_but_is_no_walking_velocity() {
    let mut world = World::new(hall([2.0, 3.0, 0.0]), mujoco(), 0).unwrap();
    drive(&mut world, VelocityCommand::STOP, 3.0);
    let planar = |v: [f32; 3]| v[0].hypot(v[1]);
    let (mut sway, mut walking) = (0.0f32, 0.0f32);
    for _ in 0..200 {
        world.step(VelocityCommand::STOP);
        sway = sway.max(planar(world.robot_velocity()));
        walking = walking.max(planar(world.robot_walking_velocity()));
    }
    eprintln!("standing: pelvis up to {sway:.3} m/s, walking velocity up to {walking:.3} m/s");
    // Unitree's policy steps in place: the pelvis moves faster than the operator's 0.05 m/s
    // threshold for an imminent contact while the robot goes nowhere.
    assert!(sway > 0.08, "pelvis at most {sway} m/s");
    assert!(walking < 0.05, "walking velocity {walking} m/s standing");
    drive(&mut world, VelocityCommand::new(0.5, 0.0, 0.0), 3.0);
    let v = world.robot_walking_velocity();
    assert!((v[0] - 0.476).abs() < 0.04 && v[1].abs() < 0.05, "walking velocity {v:?} at 0.5 m/s");
    // Put back standing, it has not walked since.
    world.teleport_robot(2.0, 3.0, 0.0);
    assert_eq!(world.robot_walking_velocity(), [0.0; 3]);
}

#[test]
fn the_mujoco_g1_walks_where_it_is_told_and_its_chest_sways_with_its_steps() {
    let mut world = World::new(hall([2.0, 3.0, 0.0]), mujoco(), 0).unwrap();
    assert_eq!(world.backend(), RobotBackend::Mujoco);
    drive(&mut world, VelocityCommand::new(0.5, 0.0, 0.0), 1.0);
    let (mut low, mut high) = (f32::INFINITY, f32::NEG_INFINITY);
    let mut across = Vec::new();
    let mut speed = 0.0;
    for _ in 0..300 {
        world.step(VelocityCommand::new(0.5, 0.0, 0.0));
        let rig = world.rig_pose().translation.vector;
        let pelvis = world.pelvis_pose();
        // Across the heading (+x, held within a few centimetres by the policy).
        across.push(rig.y);
        low = low.min(pelvis.translation.z);
        high = high.max(pelvis.translation.z);
        speed += world.robot_velocity()[0] / 300.0;
        assert!(!world.robot_fallen());
    }
    // Sway: what is left of the chest's sideways position after the straight line through it.
    let n = across.len() as f32;
    let (mt, my) = ((n - 1.0) / 2.0, across.iter().sum::<f32>() / n);
    let slope = across.iter().enumerate().map(|(t, y)| (t as f32 - mt) * (y - my)).sum::<f32>()
        / across.iter().enumerate().map(|(t, _)| (t as f32 - mt).powi(2)).sum::<f32>();
    let residual = |(t, y): (usize, &f32)| y - my - slope * (t as f32 - mt);
    let left = across.iter().enumerate().map(residual).fold(f32::INFINITY, f32::min);
    let right = across.iter().enumerate().map(residual).fold(f32::NEG_INFINITY, f32::max);
    let [x, _, _] = world.robot_planar();
    eprintln!(
        "x {x:.2} m, mean speed {speed:.3} m/s, pelvis bob {:.1} mm, chest sway {:.1} mm",
        (high - low) * 1000.0,
        (right - left) * 1000.0
    );
    assert!(x > 3.3 && x < 4.3, "walked to x = {x} in 4 s at 0.5 m/s");
    assert!((speed - 0.477).abs() < 0.06, "mean speed {speed}");
    // Unitree's probe: bob 8–15 mm at the pelvis, sway 56–74 mm 0.3 m above it (the rig is
    // 0.4 m above it; the kinematic body's scripted sway is 18 mm at 1 m/s).
    assert!((high - low) > 0.004 && (high - low) < 0.03, "bob {}", high - low);
    assert!((right - left) > 0.04 && (right - left) < 0.12, "sway {}", right - left);
    // The legs in the rerun body are MuJoCo's: the knees bend as it walks.
    assert_eq!(world.link_poses().len(), world.robot_model().links.len());
}

#[test]
fn a_wall_is_a_contact_of_the_scene_solid_and_the_operator_puts_the_robot_back_standing() {
    let mut world = World::new(hall([6.0, 3.0, 0.0]), mujoco(), 0).unwrap();
    let mut touched = Vec::new();
    for _ in 0..500 {
        world.step(VelocityCommand::new(0.6, 0.0, 0.0));
        touched.extend(world.contacts().iter().copied());
    }
    let wall = touched.iter().find(|c| matches!(c.body, Body::Static(_))).expect("never touched the wall");
    assert_eq!(wall.class, SemanticClass::Wall, "{wall:?}");
    // Which of its links met the wall: one of the G1's, by name.
    assert!(wall.link.is_some_and(|l| egonav_mujoco::G1_BODIES.contains(&l)), "{wall:?}");
    assert!(world.robot_planar()[0] < 8.0, "through the wall: {:?}", world.robot_planar());
    world.teleport_robot(4.0, 3.0, 3.1);
    let [x, y, yaw] = world.robot_planar();
    assert!((x - 4.0).abs() < 1e-4 && (y - 3.0).abs() < 1e-4 && (yaw - 3.1).abs() < 1e-4);
    drive(&mut world, VelocityCommand::STOP, 2.0);
    assert!(!world.robot_fallen());
    assert!(world.contacts().is_empty(), "{:?}", world.contacts());
}

#[test]
fn the_mujoco_world_replays_exactly_with_people_in_it() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/dynamic_pedestrians.toml");
    let run = || {
        let mut world = World::new(Scene::load(&path, 3).unwrap(), mujoco(), 3).unwrap();
        drive(&mut world, VelocityCommand::new(0.4, 0.0, 0.2), 3.0);
        let i = world.add_pedestrian([1.0, 1.0], [4.0, 1.0], 1.0, true);
        drive(&mut world, VelocityCommand::new(0.4, 0.0, -0.2), 2.0);
        (world.robot_planar(), world.pelvis_pose(), i)
    };
    assert_eq!(run(), run());
}

/// What the kinematic body cannot do: trip. Blind into a 15 cm stair riser at 1 m/s, the G1's
/// foot meets it (a stair contact) and it falls (on the kinematic body the riser only stops it).
#[test]
fn walking_blind_into_a_stair_riser_trips_the_g1() {
    let text = "name = \"stairs_test\"\ncategory = \"terrain\"\nstart = [5.0, 3.0, 0.0]\n\
                [hall]\nwidth = 10.0\ndepth = 6.0\nstair_steps = 6\n";
    let scene = generate(&SceneSpec::from_toml_str(text, Path::new("inline.toml")).unwrap(), 0).unwrap();
    let mut world = World::new(scene, mujoco(), 0).unwrap();
    let (mut stair_at, mut fell_at) = (None, None);
    for k in 0..800 {
        world.step(VelocityCommand::new(1.0, 0.0, 0.0));
        if stair_at.is_none() && world.contacts().iter().any(|c| c.class == SemanticClass::Stair) {
            stair_at = Some(k);
        }
        if fell_at.is_none() && world.robot_fallen() {
            fell_at = Some(k);
        }
    }
    let (Some(stair), Some(fell)) = (stair_at, fell_at) else {
        panic!("stair contact at {stair_at:?}, fall at {fell_at:?}")
    };
    assert!(stair < fell, "the fall ({fell}) came before the stair contact ({stair})");
    assert!(world.pelvis_pose().translation.z < 0.5);
}
