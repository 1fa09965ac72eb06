//! The MuJoCo G1 walked by Unitree's policy: tracking at the commands of Unitree's own probe
//! (`../shared/assets/unitree_g1_locomotion/SOURCE.md`: (0.5, 0, 0) → vx 0.477 m/s, (0, 0, 0.6) →
//! wz 0.561 rad/s, means over the last 10 of 20 s), a command sequence without a fall, the bench's
//! MJCF against Unitree's own, contacts with walls and movers, and bad worlds refused.

#![allow(clippy::unwrap_used, reason = "test helpers may panic")]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use egonav_core::VelocityCommand;
use egonav_g1_locomotion::PolicyWeights;
use egonav_mujoco::{HeadingLoop, MujocoError, MujocoG1, RobotMjcf, Shape, WorldSolid, WorldSpec};

fn weights() -> Arc<PolicyWeights> {
    Arc::new(PolicyWeights::shipped().unwrap())
}

/// Means of the heading-frame velocity over the last `measure_s` of `total_s` at `command`, and
/// the lowest pelvis height seen.
fn track(g1: &mut MujocoG1, command: VelocityCommand, total_s: f64, measure_s: f64) -> ([f64; 3], f64) {
    g1.set_command(command);
    let steps = (total_s / 0.002).round() as usize;
    let from = steps - (measure_s / 0.002).round() as usize;
    let (mut sum, mut n, mut lowest) = ([0.0; 3], 0.0, f64::INFINITY);
    for k in 0..steps {
        g1.step();
        lowest = lowest.min(g1.pelvis_pose().0[2]);
        if k >= from {
            let v = g1.heading_velocity();
            (0..3).for_each(|i| sum[i] += v[i]);
            n += 1.0;
        }
    }
    (sum.map(|s| s / n), lowest)
}

fn bench_g1(world: &WorldSpec) -> MujocoG1 {
    MujocoG1::new(&RobotMjcf::shipped().unwrap(), world, weights(), [0.0, 0.0, 0.0]).unwrap()
}

fn within(value: f64, reference: f64, fraction: f64) -> bool {
    (value - reference).abs() <= fraction * reference.abs()
}

#[test]
fn the_bench_g1_tracks_commands_within_ten_percent_of_unitrees_probe() {
    let (v, lowest) =
        track(&mut bench_g1(&WorldSpec::default()), VelocityCommand::new(0.5, 0.0, 0.0), 20.0, 10.0);
    eprintln!("(0.5, 0, 0): vx {:.3} vy {:.3} wz {:.3}, lowest pelvis {lowest:.3} m", v[0], v[1], v[2]);
    assert!(within(v[0], 0.477, 0.1), "vx {}", v[0]);
    assert!(lowest > 0.7, "pelvis down to {lowest}");

    let (v, lowest) =
        track(&mut bench_g1(&WorldSpec::default()), VelocityCommand::new(0.0, 0.0, 0.6), 20.0, 10.0);
    eprintln!("(0, 0, 0.6): vx {:.3} vy {:.3} wz {:.3}, lowest pelvis {lowest:.3} m", v[0], v[1], v[2]);
    assert!(within(v[2], 0.561, 0.1), "wz {}", v[2]);
    assert!(v[0].abs() < 0.1, "turning in place walked at {} m/s", v[0]);
    assert!(lowest > 0.7, "pelvis down to {lowest}");
}

#[test]
fn the_reference_rollouts_command_sequence_walks_without_a_fall_and_replays_exactly() {
    let schedule = [
        VelocityCommand::new(0.5, 0.0, 0.0),
        VelocityCommand::new(0.0, 0.0, 0.6),
        VelocityCommand::new(0.8, 0.0, -0.5),
        VelocityCommand::STOP,
    ];
    let run = || {
        let mut g1 = bench_g1(&WorldSpec::default());
        let mut path = Vec::new();
        for _ in 0..2 {
            for &command in &schedule {
                g1.set_command(command);
                for _ in 0..100 {
                    g1.advance(0.02);
                    assert_eq!(g1.fall(), None, "fell at {:.2} s under {command:?}", g1.time());
                }
                path.push(g1.planar_pose());
            }
        }
        (path, g1.heading_velocity())
    };
    let (path, v_end) = run();
    // Forward first, then a left turn in place of about 0.6 rad/s x 2 s.
    assert!(path[0][0] > 0.6, "walked {} m in 2 s at 0.5 m/s", path[0][0]);
    assert!(path[1][2] - path[0][2] > 0.8, "turned {} rad", path[1][2] - path[0][2]);
    // Standing still at the end.
    assert!(v_end[0].abs() < 0.2 && v_end[2].abs() < 0.3, "still moving: {v_end:?}");
    // The same commands give the same motion, bit for bit.
    assert_eq!(run().0, path);
}

/// Heading and sideways offset after 10 s at (0.5, 0, 0) from standing, and the mean yaw rate
/// over the last 6 of 12 s at (0, 0, 0.6).
fn drift_and_turn(heading_loop: Option<HeadingLoop>) -> (f64, f64, f64) {
    let mut g1 = bench_g1(&WorldSpec::default());
    g1.set_heading_loop(heading_loop);
    g1.set_command(VelocityCommand::new(0.5, 0.0, 0.0));
    g1.advance(10.0);
    let [_, y, yaw] = g1.planar_pose();
    let mut g1 = bench_g1(&WorldSpec::default());
    g1.set_heading_loop(heading_loop);
    let (v, _) = track(&mut g1, VelocityCommand::new(0.0, 0.0, 0.6), 12.0, 6.0);
    (yaw, y, v[2])
}

#[test]
fn the_heading_loop_holds_the_commanded_heading_that_the_policy_alone_drifts_from() {
    let (yaw, y, wz) = drift_and_turn(None);
    eprintln!(
        "the policy alone: heading {yaw:+.3} rad, sideways {y:+.3} m after 10 s; turning {wz:.3} rad/s"
    );
    // Unitree's policy drifts to its right walking straight (its probe: 3.6 m over 17.5 m at
    // 1 m/s) and turns a little under the commanded rate.
    assert!(yaw < -0.1 && y < -0.2, "no drift to hold: heading {yaw}, sideways {y}");
    let (yaw, y, wz) = drift_and_turn(Some(HeadingLoop::default()));
    eprintln!(
        "with the heading loop: heading {yaw:+.3} rad, sideways {y:+.3} m after 10 s; turning {wz:.3} rad/s"
    );
    assert!(yaw.abs() < 0.05 && y.abs() < 0.15, "heading {yaw}, sideways {y}");
    assert!((wz - 0.6).abs() < 0.02, "turning at {wz} rad/s");
}

/// Unitree's own `g1_12dof.xml`, with the mesh folder made absolute and the torso mesh that is
/// missing upstream replaced as in `robots/g1/mjcf.py`; None where `../shared` is absent.
fn unitrees_mjcf() -> Option<RobotMjcf> {
    let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/assets");
    let file = shared.join("unitree_g1_locomotion/g1_12dof.xml");
    let Ok(xml) = std::fs::read_to_string(&file) else {
        eprintln!("SKIPPED: Unitree's MJCF is not at {} (../shared/assets absent)", file.display());
        return None;
    };
    let meshes = shared.join("unitree_g1/meshes").canonicalize().unwrap();
    let xml = xml.replace("meshdir=\"meshes/\"", &format!("meshdir=\"{}/\"", meshes.display())).replace(
        "file=\"torso_link_23dof_rev_1_0.STL\"",
        "file=\"torso_link_rev_1_0.STL\" refpos=\"0.0039635 0 -0.044\"",
    );
    Some(RobotMjcf::from_xml(xml, &file).unwrap())
}

#[test]
fn the_bench_mjcf_walks_as_unitrees_own_within_ten_percent() {
    let Some(official) = unitrees_mjcf() else { return };
    for command in [
        VelocityCommand::new(0.5, 0.0, 0.0),
        VelocityCommand::new(1.0, 0.0, 0.0),
        VelocityCommand::new(0.0, 0.0, 0.6),
    ] {
        let mut theirs = MujocoG1::new(&official, &WorldSpec::default(), weights(), [0.0; 3]).unwrap();
        let (a, _) = track(&mut theirs, command, 12.0, 6.0);
        let (b, _) = track(&mut bench_g1(&WorldSpec::default()), command, 12.0, 6.0);
        eprintln!("{command:?}: Unitree's MJCF {a:.3?}, the bench's {b:.3?}");
        let k = if command.wz != 0.0 { 2 } else { 0 };
        assert!(within(b[k], a[k], 0.1), "{command:?}: {} against {}", b[k], a[k]);
    }
}

#[test]
fn walking_into_a_wall_is_a_contact_of_a_link_with_the_wall_and_no_fall() {
    let wall = WorldSolid {
        name: "wall".into(),
        shape: Shape::Box { half_extents: [0.05, 2.0, 1.0] },
        centre: [1.2, 0.0, 1.0],
        yaw: 0.0,
    };
    let mut g1 = bench_g1(&WorldSpec { statics: vec![wall], movers: Vec::new() });
    g1.set_command(VelocityCommand::new(0.6, 0.0, 0.0));
    let mut touched = Vec::new();
    for _ in 0..300 {
        g1.advance(0.02);
        assert_eq!(g1.fall(), None, "fell at {:.2} s", g1.time());
        touched.extend(g1.contacts().into_iter().filter(|c| c.other == "wall"));
    }
    let first = touched.first().expect("never touched the wall");
    eprintln!("first contact: {first:?}; {} contact-steps in all", touched.len());
    assert!(g1.planar_pose()[0] < 1.15, "walked through the wall to x = {}", g1.planar_pose()[0]);
    assert!(touched.iter().any(|c| c.normal_force_n > 1.0));
}

#[test]
fn a_mover_walking_into_the_robot_is_reported_by_name() {
    let person = WorldSolid {
        name: "person_0".into(),
        shape: Shape::Capsule { radius: 0.25, half_length: 0.6 },
        centre: [3.0, 0.0, 0.85],
        yaw: 0.0,
    };
    let mut g1 = bench_g1(&WorldSpec { statics: Vec::new(), movers: vec![person] });
    let mut hit = false;
    for k in 0..150 {
        // 1 m/s toward the standing robot.
        g1.set_mover(0, [3.0 - 0.02 * f64::from(k), 0.0, 0.85], 0.0);
        g1.advance(0.02);
        hit |= g1.contacts().iter().any(|c| c.other == "person_0");
    }
    assert!(hit, "the person passed through the robot");
}

#[test]
fn put_back_standing_keeps_the_clock_and_stands() {
    let mut g1 = bench_g1(&WorldSpec::default());
    g1.set_command(VelocityCommand::new(0.8, 0.0, 0.3));
    g1.advance(3.0);
    g1.reset_standing([2.0, -1.0, 1.0]);
    assert!((g1.time() - 3.0).abs() < 1e-9);
    let [x, y, yaw] = g1.planar_pose();
    assert!((x - 2.0).abs() < 1e-9 && (y + 1.0).abs() < 1e-9 && (yaw - 1.0).abs() < 1e-9);
    g1.set_command(VelocityCommand::STOP);
    g1.advance(3.0);
    assert_eq!(g1.fall(), None);
    let [x, y, _] = g1.planar_pose();
    assert!(((x - 2.0).powi(2) + (y + 1.0).powi(2)).sqrt() < 0.3, "drifted to {x}, {y}");
}

#[test]
fn bad_worlds_are_refused_naming_the_file_and_the_value() {
    let robot = RobotMjcf::shipped().unwrap();
    let solid = |name: &str, half_extents| WorldSolid {
        name: name.into(),
        shape: Shape::Box { half_extents },
        centre: [1.0, 0.0, 1.0],
        yaw: 0.0,
    };
    let bad_name = WorldSpec { statics: vec![solid("a wall", [0.1, 1.0, 1.0])], movers: Vec::new() };
    let err = MujocoG1::new(&robot, &bad_name, weights(), [0.0; 3]).unwrap_err().to_string();
    assert!(err.contains("g1_12dof.xml") && err.contains("\"a wall\""), "{err}");

    let flat = WorldSpec { statics: Vec::new(), movers: vec![solid("slab", [0.1, 0.0, 1.0])] };
    let err = MujocoG1::new(&robot, &flat, weights(), [0.0; 3]).unwrap_err().to_string();
    assert!(err.contains("mover \"slab\"") && err.contains("positive"), "{err}");

    let err = RobotMjcf::from_xml("<mujoco/>".into(), Path::new("empty.xml")).unwrap_err().to_string();
    assert_eq!(err, "empty.xml: the robot's MJCF needs exactly one <worldbody> element");

    let broken = RobotMjcf::from_xml(
        "<mujoco><worldbody><body name=\"pelvis\"></worldbody></mujoco>".into(),
        Path::new("broken.xml"),
    )
    .unwrap();
    let err = MujocoG1::new(&broken, &WorldSpec::default(), weights(), [0.0; 3]).unwrap_err();
    assert!(matches!(err, MujocoError::Mjcf { .. }));
    assert!(err.to_string().starts_with("broken.xml: MuJoCo refused the world"), "{err}");

    let legless = RobotMjcf::from_xml("<mujoco><worldbody><body name=\"pelvis\"><freejoint/><geom size=\"0.1\"/></body></worldbody></mujoco>".into(), Path::new("legless.xml")).unwrap();
    let err = MujocoG1::new(&legless, &WorldSpec::default(), weights(), [0.0; 3]).unwrap_err().to_string();
    assert_eq!(err, "legless.xml: no joint named \"left_hip_pitch_joint\"");
}
