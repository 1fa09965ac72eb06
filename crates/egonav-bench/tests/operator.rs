//! The safety operator against the real bench world: scripted robots (no stack) walking into
//! glass and walls, and waiting at doors.

#![allow(clippy::unwrap_used)]

use std::path::Path;

use egonav_bench::operator::{OperatorAction, OperatorParams, SafetyOperator};
use egonav_core::VelocityCommand;
use egonav_sim::scene::{Scene, SceneSpec, generate};
use egonav_sim::world::{World, WorldConfig};

fn scene(text: &str) -> Scene {
    let spec = SceneSpec::from_toml_str(text, Path::new("test-scene.toml")).unwrap();
    generate(&spec, 0).unwrap()
}

const CORRIDOR: &str = "name = \"t\"\ncategory = \"corridor\"\nstart = [1.0, 0.0, 0.0]\n\
    [corridor]\nshape = \"straight\"\nwidth = 2.4\nlength = 10.0\n";

fn noiseless() -> WorldConfig {
    let mut c = WorldConfig::default();
    c.locomotion.noise = false;
    c.locomotion.gait_motion = false;
    c
}

/// Steps the world for `seconds` with `script(t)` as the robot's wish, the operator in the loop;
/// carries out takeovers like the episode runner. Returns the operator and the furthest x reached.
fn drive(
    scene: Scene,
    params: OperatorParams,
    seconds: f64,
    script: impl Fn(f64) -> VelocityCommand,
) -> (SafetyOperator, f32) {
    let mut world = World::new(scene, noiseless(), 0).unwrap();
    let area = world.scene().bounds;
    let mut op = SafetyOperator::new(params, area, world.scene().start);
    let mut max_x = f32::NEG_INFINITY;
    while world.time() < seconds {
        let cmd = op.on_step(&world, script(world.time()));
        world.step(cmd);
        for action in op.take_actions() {
            if let OperatorAction::TakeOver { reset: [x, y, yaw], .. } = action {
                world.teleport_robot(x, y, yaw);
            }
        }
        max_x = max_x.max(world.robot_planar()[0]);
    }
    (op, max_x)
}

fn forward(_: f64) -> VelocityCommand {
    VelocityCommand { vx: 1.0, vy: 0.0, wz: 0.0 }
}

#[test]
fn contact_with_a_glass_pane_is_an_intervention() {
    // Between the pane's posts (at y = -1.2, 0 and 1.2).
    let text = format!("{CORRIDOR}[[glass]]\nfrom = [4.0, -1.2]\nto = [4.0, 1.2]\n")
        .replace("[1.0, 0.0, 0.0]", "[1.0, 0.6, 0.0]");
    // Contact only (no look-ahead): the pane stops the robot and the operator counts it.
    let params = OperatorParams { imminent_horizon_s: 0.0, ..OperatorParams::default() };
    let (op, max_x) = drive(scene(&text), params, 6.0, forward);
    let first = op.takeovers().first().expect("a takeover");
    assert_eq!(first.cause, "contact");
    assert_eq!(first.hit.as_deref(), Some("glass"));
    assert!(max_x < 4.0 - 0.2, "the world keeps the robot out of the pane: x reached {max_x}");
    assert!((first.duration_s - 3.0).abs() < 1e-12);
    // With the default look-ahead the operator steps in before the touch, naming the pane.
    let (op, _) = drive(scene(&text), OperatorParams::default(), 6.0, forward);
    let first = op.takeovers().first().expect("a takeover");
    assert_eq!((first.cause.as_str(), first.hit.as_deref()), ("imminent_contact", Some("glass")));
    let x = first.position.unwrap()[0];
    assert!(x < 3.75 && x > 3.2, "caught about 0.3 s before the pane: x = {x}");
}

#[test]
fn a_robot_commanded_into_a_wall_is_stopped_by_the_world_and_counted() {
    // The corridor's end wall at x = 10 (no look-ahead: only the physical contact counts).
    let params = OperatorParams { imminent_horizon_s: 0.0, ..OperatorParams::default() };
    let (op, max_x) = drive(scene(CORRIDOR), params, 12.0, forward);
    let first = op.takeovers().first().expect("a takeover");
    assert_eq!((first.cause.as_str(), first.hit.as_deref()), ("contact", Some("wall")));
    assert!(max_x <= 10.0 - 0.25 + 0.01, "the wall stops the disc: x reached {max_x}");
    // Put back at a safe pose at least 2 s older, turned to open space: the next takeover (if
    // any) comes after the 3 s hold.
    if let Some(second) = op.takeovers().get(1) {
        assert!(second.t >= first.t + 3.0 - 1e-9);
    }
}

fn door_scene(closed_until_s: f64) -> Scene {
    scene(&format!(
        "{CORRIDOR}[[walls]]\nfrom = [5.0, -1.2]\nto = [5.0, 1.2]\n\
         [[doors]]\nat = [5.0, 0.0]\nwall_deg = 90.0\nwidth = 1.2\nmode = \"closed_for\"\nclosed_until_s = {closed_until_s}\n"
    ))
}

/// Walks to 1 m before the door, waits while it is closed (the script knows when), goes on.
fn door_walker(opens_at: f64) -> impl Fn(f64) -> VelocityCommand {
    move |t| {
        // 1 m/s for the first 3 s brings the robot from x = 1 to about 3.7 (with its lag).
        if t < 3.0 || t > opens_at + 1.5 { forward(t) } else { VelocityCommand::STOP }
    }
}

#[test]
fn waiting_at_a_closed_door_that_opens_within_the_limit_is_not_an_intervention() {
    let (op, max_x) = drive(door_scene(16.0), OperatorParams::default(), 22.0, door_walker(16.0));
    assert!(op.takeovers().is_empty(), "{:?}", op.takeovers());
    assert!(max_x > 6.0, "went through the door: x reached {max_x}");
}

#[test]
fn standing_without_a_reason_or_waiting_past_the_limit_is_stuck() {
    // The same 13 s stand with no door: stuck after 10 s.
    let (op, _) = drive(scene(CORRIDOR), OperatorParams::default(), 18.0, door_walker(16.0));
    let first = op.takeovers().first().expect("stuck");
    assert_eq!((first.cause.as_str(), first.hit.as_deref()), ("stuck", None));
    assert!((first.t - 13.0).abs() < 1.0, "10 s after it stopped at about 3 s: {}", first.t);
    // A door that stays closed past the legitimate 30 s.
    let params = OperatorParams { legit_wait_s: 8.0, ..OperatorParams::default() };
    let (op, _) = drive(door_scene(60.0), params, 16.0, door_walker(60.0));
    let first = op.takeovers().first().expect("stuck at the door");
    assert_eq!((first.cause.as_str(), first.hit.as_deref()), ("stuck", Some("door")));
}

#[test]
fn leaving_the_allowed_area_is_an_intervention() {
    let mut world = World::new(scene(CORRIDOR), noiseless(), 0).unwrap();
    let mut op = SafetyOperator::new(OperatorParams::default(), [0.0, -1.2, 3.0, 1.2], world.scene().start);
    while world.time() < 5.0 && op.takeovers().is_empty() {
        let cmd = op.on_step(&world, forward(0.0));
        world.step(cmd);
    }
    let first = op.takeovers().first().expect("left the area");
    assert_eq!(first.cause, "left_area");
    assert!(first.position.unwrap()[0] > 3.0);
}
