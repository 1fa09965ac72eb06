//! The MuJoCo G1's response to velocity steps, as a controller designer reads it: for each step
//! command from standing (or from walking, for the turn), the steady speed, the effective lag
//! (the intercept of a line fitted to the position over the steady part: a first-order lag of
//! time constant τ lags a ramp by τ), and the drift across the command (heading and sideways)
//! over 10 s; once with the policy alone (as Unitree's deploy script runs it) and once with the
//! locomotion service's heading loop (`HeadingLoop`, `[robot] heading_loop = true`). The bench's kinematic
//! body is a first-order lag of 0.25 s (`egonav_sim::locomotion`); the follower and the latency
//! compensation were tuned on it. Also: how far ahead of the pelvis the body first touches a wall
//! it walks into (the forearms, held at the policy's zero pose), how fast the pelvis moves while
//! the robot stands, turns in place and walks, against its mean, and how far it coasts when
//! told to stop. Figures in `docs/mujoco.md`.
//!
//! `cargo run --release -p egonav-mujoco --example step_response`

#![allow(clippy::print_stdout, reason = "a measuring tool prints its figures")]

use std::sync::Arc;

use egonav_core::VelocityCommand;
use egonav_core::math::wrap_angle;
use egonav_g1_locomotion::PolicyWeights;
use egonav_mujoco::{HeadingLoop, MujocoG1, RobotMjcf, Shape, WorldSolid, WorldSpec};

const DT: f64 = 0.02;

/// Samples every 20 ms of (t, x, y, unwrapped yaw) in the frame the robot stood in at t = 0.
fn rollout(g1: &mut MujocoG1, command: VelocityCommand, seconds: f64) -> Vec<[f64; 4]> {
    let [x0, y0, yaw0] = g1.planar_pose();
    let (s, c) = yaw0.sin_cos();
    let t0 = g1.time();
    let mut yaw_prev = yaw0;
    let mut yaw_unwrapped = 0.0;
    g1.set_command(command);
    let mut out = Vec::new();
    for _ in 0..(seconds / DT).round() as usize {
        g1.advance(DT);
        let [x, y, yaw] = g1.planar_pose();
        yaw_unwrapped += f64::from(wrap_angle((yaw - yaw_prev) as f32));
        yaw_prev = yaw;
        let (dx, dy) = (x - x0, y - y0);
        out.push([g1.time() - t0, c * dx + s * dy, -s * dx + c * dy, yaw_unwrapped]);
    }
    out
}

/// Least-squares line through (t, v) for t in [from, to]: (slope, time at which it crosses 0).
fn fit(samples: &[[f64; 4]], axis: usize, from: f64, to: f64) -> (f64, f64) {
    let pts: Vec<(f64, f64)> =
        samples.iter().filter(|s| s[0] >= from && s[0] <= to).map(|s| (s[0], s[axis])).collect();
    let n = pts.len() as f64;
    let (mt, mv) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let slope = pts.iter().map(|p| (p.0 - mt) * (p.1 - mv)).sum::<f64>()
        / pts.iter().map(|p| (p.0 - mt).powi(2)).sum::<f64>();
    (slope, mt - mv / slope)
}

fn fresh(heading_loop: Option<HeadingLoop>) -> MujocoG1 {
    let weights = Arc::new(PolicyWeights::shipped().expect("shipped policy weights"));
    let mut g1 =
        MujocoG1::new(&RobotMjcf::shipped().expect("shipped MJCF"), &WorldSpec::default(), weights, [0.0; 3])
            .expect("an empty world");
    g1.set_heading_loop(heading_loop);
    g1
}

/// How far ahead of the pelvis the body first touches a wall it walks into at 0.3 m/s (the
/// wall's face at x = 1.5 m; its height from 0 to 2 m), and with which link.
fn reach_ahead() {
    let wall = WorldSolid {
        name: "wall".into(),
        shape: Shape::Box { half_extents: [0.05, 3.0, 1.0] },
        centre: [1.55, 0.0, 1.0],
        yaw: 0.0,
    };
    let weights = Arc::new(PolicyWeights::shipped().expect("shipped policy weights"));
    let world = WorldSpec { statics: vec![wall], movers: Vec::new() };
    let mut g1 = MujocoG1::new(&RobotMjcf::shipped().expect("shipped MJCF"), &world, weights, [0.0; 3])
        .expect("a world with a wall");
    g1.set_command(VelocityCommand::new(0.3, 0.0, 0.0));
    for _ in 0..1000 {
        g1.advance(DT);
        if let Some(c) = g1.contacts().into_iter().find(|c| c.other == "wall") {
            println!(
                "walking into a wall: first touched by the {} with the pelvis {:.3} m from the wall's face",
                c.robot_body,
                1.5 - g1.planar_pose()[0]
            );
            return;
        }
    }
    println!("walking into a wall: no contact in 20 s");
}

fn main() {
    reach_ahead();
    for (title, heading_loop) in
        [("the policy alone", None), ("with the heading loop", Some(HeadingLoop::default()))]
    {
        println!("== {title}");
        table(heading_loop);
    }
}

fn table(heading_loop: Option<HeadingLoop>) {
    println!("step from standing       steady       lag (s)   across, over the 10 s");
    for (name, cmd, axis, unit) in [
        ("vx 0.3", VelocityCommand::new(0.3, 0.0, 0.0), 1, "m/s"),
        ("vx 0.5", VelocityCommand::new(0.5, 0.0, 0.0), 1, "m/s"),
        ("vx 1.0", VelocityCommand::new(1.0, 0.0, 0.0), 1, "m/s"),
        ("vy 0.3", VelocityCommand::new(0.0, 0.3, 0.0), 2, "m/s"),
        ("wz 0.6", VelocityCommand::new(0.0, 0.0, 0.6), 3, "rad/s"),
    ] {
        let mut g1 = fresh(heading_loop);
        let s = rollout(&mut g1, cmd, 10.0);
        let (steady, lag) = fit(&s, axis, 4.0, 10.0);
        let last = s.last().copied().unwrap_or_default();
        let across = match axis {
            1 => format!("sideways {:+.2} m, heading {:+.2} rad", last[2], last[3]),
            2 => format!("forward {:+.2} m, heading {:+.2} rad", last[1], last[3]),
            _ => format!("moved {:.2} m", last[1].hypot(last[2])),
        };
        println!("{name:<24} {steady:6.3} {unit:<5} {lag:6.2}    {across}");
    }
    // A turn met while walking: 5 s at (0.5, 0, 0), then (0.5, 0, 0.6) for 5 s.
    let mut g1 = fresh(heading_loop);
    rollout(&mut g1, VelocityCommand::new(0.5, 0.0, 0.0), 5.0);
    let s = rollout(&mut g1, VelocityCommand::new(0.5, 0.0, 0.6), 5.0);
    let (steady, lag) = fit(&s, 3, 2.0, 5.0);
    println!("wz 0.6 while at vx 0.5   {steady:6.3} rad/s {lag:6.2}");
    // And stopping: from 5 s at (0.5, 0, 0) to (0, 0, 0); how far it coasts.
    let mut g1 = fresh(heading_loop);
    rollout(&mut g1, VelocityCommand::new(0.5, 0.0, 0.0), 5.0);
    let s = rollout(&mut g1, VelocityCommand::STOP, 3.0);
    let coast = s.last().map_or(0.0, |l| l[1]);
    let settle = s.iter().position(|p| (p[1] - coast).abs() < 0.02).map_or(f64::NAN, |i| s[i][0]);
    // The pelvis's instantaneous planar velocity (what a 0.3 s look-ahead moves the body by)
    // against the mean over the gait, in the steady part of each command.
    for (name, cmd) in [
        ("standing", VelocityCommand::STOP),
        ("turning in place at 0.6", VelocityCommand::new(0.0, 0.0, 0.6)),
        ("walking at 0.5", VelocityCommand::new(0.5, 0.0, 0.0)),
    ] {
        let mut g1 = fresh(heading_loop);
        g1.set_command(cmd);
        g1.advance(4.0);
        let (mut peak, mut sum, mut n) = (0.0f64, [0.0; 2], 0.0);
        for _ in 0..200 {
            g1.advance(DT);
            let v = g1.heading_velocity();
            peak = peak.max(v[0].hypot(v[1]));
            sum[0] += v[0];
            sum[1] += v[1];
            n += 1.0;
        }
        println!(
            "{name:<24} planar speed of the pelvis: peak {peak:.3} m/s, mean velocity ({:+.3}, {:+.3}) m/s",
            sum[0] / n,
            sum[1] / n
        );
    }
    println!(
        "stop from vx 0.5         coasts {coast:.2} m, within 2 cm of where it stops after {settle:.2} s (a first-order lag of 0.25 s: 0.125 m)"
    );
}
