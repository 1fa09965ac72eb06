//! The drive side against the served side over real DDS, loopback only, in one process: what
//! arrives, what is refused and counted (stale, out of order), the operator's key, a lost and
//! regained connection, and the watchdog's zero on a stall and on a panic.
//!
//! Each test uses its own DDS domain, so they may run in parallel.

#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use egonav_core::math::Isometry3;
use egonav_core::{CameraMount, PinholeIntrinsics, RgbdFrame, StampedPose, VelocityCommand};
use egonav_dds::codec::OverrideKey;
use egonav_dds::topics::Topics;
use egonav_dds::{DdsRobot, DriveConfig, Network, ReceivedCommand, ServedRobot, TimeBase};
use egonav_stack::{Robot, SensorEvent};

fn pair(domain: u16, config: DriveConfig) -> (DdsRobot, ServedRobot, TimeBase) {
    let net = Network::loopback(domain);
    let served = ServedRobot::start(&net, Topics::default(), OverrideKey::default()).unwrap();
    let time = TimeBase::now();
    let robot =
        DdsRobot::connect(&net, config, CameraMount { rig_from_optical: Isometry3::identity() }, time)
            .unwrap();
    (robot, served, time)
}

fn frame(t: f64) -> RgbdFrame {
    let k = PinholeIntrinsics::d455(16, 8);
    RgbdFrame::new(t, k, vec![[10, 20, 30]; 128], vec![2.0; 128], vec![1; 128]).unwrap()
}

fn pose(t: f64) -> StampedPose {
    StampedPose { t, world_from_rig: Isometry3::translation(t as f32 * 0.1, 0.0, 1.0) }
}

/// Polls until `done` says so (up to 10 s, discovery included), collecting events.
fn poll_until(robot: &mut DdsRobot, mut done: impl FnMut(&[SensorEvent]) -> bool) -> Vec<SensorEvent> {
    let start = Instant::now();
    let mut all = Vec::new();
    while start.elapsed() < Duration::from_secs(10) {
        all.extend(robot.poll().unwrap());
        if done(&all) {
            return all;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("timed out; got {} events, stats {:?}", all.len(), robot.stats());
}

fn frames(events: &[SensorEvent]) -> Vec<f64> {
    events.iter().filter_map(|e| if let SensorEvent::Frame(f) = e { Some(f.stamp()) } else { None }).collect()
}

#[test]
fn frames_and_poses_arrive_and_stale_or_out_of_order_ones_are_refused() {
    let (mut robot, mut served, time) = pair(71, DriveConfig::default());
    // Discovery: publish until the first frame and pose come through.
    let start = Instant::now();
    let mut events = Vec::new();
    while frames(&events).is_empty() || !events.iter().any(|e| matches!(e, SensorEvent::Pose(_))) {
        assert!(start.elapsed() < Duration::from_secs(10), "nothing arrived: {:?}", robot.stats());
        let now = time.now_local();
        served.publish_state(0, false).unwrap();
        served.publish_pose(&pose(now), time.origin + now).unwrap();
        served.publish_frame(&frame(now), time.origin + now).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        events.extend(robot.poll().unwrap());
    }
    let last = *frames(&events).last().unwrap();
    let got = events.iter().find_map(|e| if let SensorEvent::Frame(f) = e { Some(f.clone()) } else { None });
    let got = got.unwrap();
    assert_eq!(got.rgb()[0], [10, 20, 30]);
    assert_eq!(got.depth()[5], 2.0);
    assert_eq!(got.semantic()[7], 1);
    let before = robot.stats();

    // Stale: 2 s old on arrival. (A pause after each: the writer keeps only the newest two.)
    let pause = || std::thread::sleep(Duration::from_millis(100));
    let now = time.now_local();
    served.publish_frame(&frame(now - 2.0), time.origin + now - 2.0).unwrap();
    served.publish_pose(&pose(now - 2.0), time.origin + now - 2.0).unwrap();
    pause();
    // Out of order: fresh but older than the last accepted.
    served.publish_frame(&frame(last - 0.01), time.origin + last - 0.01).unwrap();
    pause();
    // And a good one after them.
    let now = time.now_local();
    served.publish_frame(&frame(now), time.origin + now).unwrap();
    let events =
        poll_until(&mut robot, |e| frames(e).contains(&now) || frames(e).iter().any(|t| *t > now - 1e-6));
    let s = robot.stats();
    assert!(frames(&events).iter().all(|t| *t > last), "only newer frames pass: {:?}", frames(&events));
    assert_eq!(s.poses_stale - before.poses_stale, 1, "{s:?}");
    assert_eq!(s.frames_stale - before.frames_stale, 1, "{s:?}");
    assert_eq!(s.frames_out_of_order - before.frames_out_of_order, 1, "{s:?}");
}

#[test]
fn the_remote_key_is_the_operator_override() {
    let (mut robot, mut served, _) = pair(72, DriveConfig::default());
    let start = Instant::now();
    let mut events = Vec::new();
    while !events.iter().any(|e| matches!(e, SensorEvent::OperatorOverride { active: true })) {
        assert!(start.elapsed() < Duration::from_secs(10), "no override");
        served.publish_state(0, true).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        events.extend(robot.poll().unwrap());
    }
    served.publish_state(50, false).unwrap();
    let events =
        poll_until(&mut robot, |e| e.iter().any(|e| matches!(e, SensorEvent::OperatorOverride { .. })));
    assert!(events.contains(&SensorEvent::OperatorOverride { active: false }), "{events:?}");
}

#[test]
fn a_lost_connection_is_reported_and_comes_back() {
    let config = DriveConfig { lost_after_s: 0.3, retry_every_s: 0.2, ..DriveConfig::default() };
    let (mut robot, mut served, _) = pair(73, config);
    let start = Instant::now();
    while robot.stats().states == 0 {
        assert!(start.elapsed() < Duration::from_secs(10), "no state");
        served.publish_state(0, false).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        robot.poll().unwrap();
    }
    assert!(robot.connected());
    std::thread::sleep(Duration::from_millis(500));
    robot.poll().unwrap();
    assert!(!robot.connected());
    assert_eq!(robot.stats().connection_losses, 1);
    // Still lost after a retry period: the state subscription is made anew.
    std::thread::sleep(Duration::from_millis(300));
    robot.poll().unwrap();
    assert!(robot.stats().retries >= 1, "{:?}", robot.stats());
    let start = Instant::now();
    while !robot.connected() {
        assert!(start.elapsed() < Duration::from_secs(10), "never came back");
        served.publish_state(1, false).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        robot.poll().unwrap();
    }
    assert_eq!(robot.stats().reconnections, 1, "the new subscription hears the robot again");
}

/// Waits for commands on the served side until `done`.
fn commands_until(
    served: &mut ServedRobot,
    mut done: impl FnMut(&[ReceivedCommand]) -> bool,
) -> Vec<ReceivedCommand> {
    let start = Instant::now();
    let mut all = Vec::new();
    while start.elapsed() < Duration::from_secs(10) {
        all.extend(served.take_commands().unwrap());
        if done(&all) {
            return all;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("timed out waiting for commands: {all:?}");
}

const WALK: VelocityCommand = VelocityCommand::new(0.5, 0.0, 0.1);

#[test]
fn the_watchdog_commands_zero_when_the_loop_stalls() {
    let (mut robot, mut served, _) = pair(74, DriveConfig::default());
    // Keep sending until the served side hears a walking command (discovery).
    let start = Instant::now();
    loop {
        robot.send(WALK).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        if served.take_commands().unwrap().iter().any(|c| c.command == WALK) {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "no command arrived");
    }
    robot.send(WALK).unwrap();
    // Then the loop goes silent: the next command the robot hears is zero, from the watchdog.
    let got = commands_until(&mut served, |c| c.iter().any(|c| c.command == VelocityCommand::STOP));
    let first_stop = got.iter().position(|c| c.command == VelocityCommand::STOP).unwrap();
    assert!(got[..first_stop].iter().all(|c| c.command == WALK));
    assert!(got.iter().all(|c| (c.duration_s - 0.15).abs() < 1e-12), "every command holds 0.15 s");
    let (report, _) = robot.shutdown();
    assert!(report.stalls >= 1, "{report:?}");
    assert!(report.stops >= 2, "stall zero and the final zero: {report:?}");
}

#[test]
fn a_panic_in_the_loop_ends_with_a_zero_command() {
    let net = Network::loopback(75);
    let mut served = ServedRobot::start(&net, Topics::default(), OverrideKey::default()).unwrap();
    let config = DriveConfig {
        watchdog: egonav_dds::WatchdogConfig { stall_after_s: 1.0, ..egonav_dds::WatchdogConfig::default() },
        ..DriveConfig::default()
    };
    let handle = std::thread::Builder::new()
        .name("loop".into())
        .spawn(move || {
            let mount = CameraMount { rig_from_optical: Isometry3::identity() };
            let mut robot = DdsRobot::connect(&net, config, mount, TimeBase::now()).unwrap();
            // Walk for a while (discovery), then the loop panics with the robot in scope.
            for _ in 0..60 {
                robot.send(WALK).unwrap();
                std::thread::sleep(Duration::from_millis(50));
            }
            panic!("the loop crashed");
        })
        .unwrap();
    let got = commands_until(&mut served, |c| {
        c.iter().any(|c| c.command == WALK) && c.last().is_some_and(|c| c.command == VelocityCommand::STOP)
    });
    assert!(handle.join().is_err(), "the loop panicked");
    let walks = got.iter().filter(|c| c.command == WALK).count();
    assert!(walks > 0 && got.last().unwrap().command == VelocityCommand::STOP, "{got:?}");
}
