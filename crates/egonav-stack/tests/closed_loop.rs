//! The loop closed around a stand-in robot: a unicycle that follows commands exactly in an analytic
//! box room, seeing it through an exact RGB-D camera (no physics: the bench's world replaces it).

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use std::cell::RefCell;
use std::rc::Rc;

use egonav_core::math::{Isometry3, Translation3, UnitQuaternion, Vector3};
use egonav_core::{CameraMount, PinholeIntrinsics, StampedPose, VelocityCommand};
use egonav_stack::{
    Clock, ConstantVelocity, LatencyModel, PredictionInput, Predictor, PredictorError, Robot, RobotError,
    SensorEvent, Stack, StackConfig, StopCause, Tick, run,
};
use egonav_vm::synthetic::{BoxRoom, SolidBox};

struct World {
    room: BoxRoom,
    camera: PinholeIntrinsics,
    mount: CameraMount,
    t: f64,
    steps: u64,
    x: f32,
    y: f32,
    yaw: f32,
    command: VelocityCommand,
    outbox: Vec<SensorEvent>,
    /// No frames are delivered inside this window (a sensor stall).
    stall: Option<(f64, f64)>,
    closest_wall: f32,
}

impl World {
    fn pose(&self) -> Isometry3 {
        Isometry3::from_parts(
            Translation3::new(self.x, self.y, 1.3),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw),
        )
    }

    fn sense(&mut self) {
        let pose = self.pose();
        self.outbox.push(SensorEvent::Pose(StampedPose { t: self.t, world_from_rig: pose }));
        if !self.stall.is_some_and(|(a, b)| self.t >= a && self.t < b) {
            let frame = self.room.render(self.t, &self.camera, &self.mount, &pose).unwrap();
            self.outbox.push(SensorEvent::Frame(frame));
        }
    }

    fn step(&mut self, dt: f64) {
        let c = self.command;
        let (s, co) = self.yaw.sin_cos();
        let dt32 = dt as f32;
        self.x += (co * c.vx - s * c.vy) * dt32;
        self.y += (s * c.vx + co * c.vy) * dt32;
        self.yaw += c.wz * dt32;
        // Time from a step counter, so stamps are exact multiples of the period.
        self.steps += 1;
        self.t = self.steps as f64 * dt;
        let (lo, hi) = (self.room.min, self.room.max);
        let wall = (self.x - lo.x).min(hi.x - self.x).min(self.y - lo.y).min(hi.y - self.y);
        let boxes = self.room.boxes.iter().map(|b| {
            let dx = (b.min.x - self.x).max(self.x - b.max.x).max(0.0);
            let dy = (b.min.y - self.y).max(self.y - b.max.y).max(0.0);
            (dx * dx + dy * dy).sqrt()
        });
        self.closest_wall = boxes.fold(self.closest_wall.min(wall), f32::min);
        self.sense();
    }
}

struct RobotHandle(Rc<RefCell<World>>);
struct ClockHandle(Rc<RefCell<World>>);

impl Robot for RobotHandle {
    fn poll(&mut self) -> Result<Vec<SensorEvent>, RobotError> {
        Ok(std::mem::take(&mut self.0.borrow_mut().outbox))
    }
    fn send(&mut self, command: VelocityCommand) -> Result<(), RobotError> {
        self.0.borrow_mut().command = command;
        Ok(())
    }
    fn camera_mount(&self) -> CameraMount {
        self.0.borrow().mount
    }
}

impl Clock for ClockHandle {
    fn now(&self) -> f64 {
        self.0.borrow().t
    }
    fn wait_until(&mut self, t: f64) -> Result<(), RobotError> {
        let mut w = self.0.borrow_mut();
        while w.t < t - 1e-9 {
            w.step(0.05);
        }
        Ok(())
    }
}

fn world(stall: Option<(f64, f64)>) -> Rc<RefCell<World>> {
    let room = BoxRoom::new(10.0, 8.0, 3.0).with_box(SolidBox {
        min: egonav_core::math::Point3::new(5.5, 3.0, 0.0),
        max: egonav_core::math::Point3::new(6.5, 5.0, 1.2),
        class: egonav_core::SemanticClass::Obstacle,
        color: [200, 100, 50],
    });
    let mut w = World {
        room,
        camera: PinholeIntrinsics::d455(212, 120),
        mount: CameraMount::forward_looking(Vector3::new(0.08, 0.0, 0.0), 15f32.to_radians()),
        t: 0.0,
        steps: 0,
        x: 2.0,
        y: 4.0,
        yaw: 0.0,
        command: VelocityCommand::STOP,
        outbox: Vec::new(),
        stall,
        closest_wall: f32::INFINITY,
    };
    w.sense();
    Rc::new(RefCell::new(w))
}

fn drive(
    predictor: Box<dyn Predictor>,
    stall: Option<(f64, f64)>,
    seconds: f64,
) -> (Vec<(f64, Tick)>, Rc<RefCell<World>>) {
    let w = world(stall);
    let mount = w.borrow().mount;
    let mut stack =
        Stack::new(StackConfig::default(), mount, predictor, Box::new(LatencyModel::Fixed { seconds: 0.4 }))
            .unwrap();
    let mut log = Vec::new();
    run(&mut stack, &mut RobotHandle(w.clone()), &mut ClockHandle(w.clone()), seconds, &mut |t, tick| {
        log.push((t, tick.clone()))
    })
    .unwrap();
    (log, w)
}

#[test]
fn walks_the_room_without_touching_walls_or_the_obstacle() {
    let (log, w) = drive(Box::new(ConstantVelocity::new(7)), None, 15.0);
    let w = w.borrow();
    let travelled = log.iter().map(|(_, t)| t.command.vx.abs() * 0.05).sum::<f32>();
    assert!(travelled > 3.0, "it walks: {travelled} m");
    assert!(w.closest_wall > 0.2, "closest approach to any surface: {} m", w.closest_wall);
    let selections = log.iter().filter(|(_, t)| t.selection.is_some()).count();
    assert!(selections >= 20, "about 2 batches per second arrive: {selections}");
}

#[test]
fn a_sensor_stall_stops_the_robot_within_the_limit_and_it_resumes() {
    let (log, _) = drive(Box::new(ConstantVelocity::new(7)), Some((3.0, 5.0)), 8.0);
    let moving_before = log.iter().any(|(t, tick)| *t < 3.0 && tick.command.vx > 0.1);
    assert!(moving_before);
    // The last frame is at 2.95 s; from 3.5 s on the stack must stop, until frames return at 5 s.
    for (t, tick) in &log {
        if *t > 3.46 && *t < 5.0 {
            assert_eq!(tick.command, VelocityCommand::STOP, "t = {t}");
            assert!(matches!(tick.stop, Some(StopCause::StaleSensors { .. })), "t = {t}: {:?}", tick.stop);
        }
    }
    assert!(log.iter().any(|(t, tick)| *t > 5.6 && tick.command.vx > 0.1), "resumes by itself");
}

#[test]
fn the_same_run_twice_gives_the_same_commands() {
    let (a, _) = drive(Box::new(ConstantVelocity::new(11)), None, 4.0);
    let (b, _) = drive(Box::new(ConstantVelocity::new(11)), None, 4.0);
    let commands = |log: &[(f64, Tick)]| log.iter().map(|(t, tick)| (*t, tick.command)).collect::<Vec<_>>();
    assert_eq!(commands(&a), commands(&b));
}

/// Fails on its second call.
struct Flaky(ConstantVelocity, u32);

impl Predictor for Flaky {
    fn predict(
        &mut self,
        input: &PredictionInput<'_>,
    ) -> Result<Vec<egonav_core::Trajectory>, PredictorError> {
        self.1 += 1;
        if self.1 == 2 { Err(PredictorError("out of memory".into())) } else { self.0.predict(input) }
    }
    fn name(&self) -> &str {
        "flaky"
    }
}

#[test]
fn a_failing_predictor_stops_the_robot_once_and_the_loop_recovers() {
    let (log, _) = drive(Box::new(Flaky(ConstantVelocity::new(3), 0)), None, 4.0);
    let failures: Vec<f64> = log
        .iter()
        .filter(|(_, t)| matches!(t.stop, Some(StopCause::Predictor(_))))
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(failures.len(), 1, "{failures:?}");
    assert!(log.iter().any(|(t, tick)| *t > failures[0] + 1.0 && tick.stop.is_none()));
}

/// The constant-velocity baseline that keeps the span of every past it is given (first to last
/// position, m) with the observation time.
struct PastSpans(ConstantVelocity, Rc<RefCell<Vec<(f64, f32)>>>);

impl Predictor for PastSpans {
    fn predict(
        &mut self,
        input: &PredictionInput<'_>,
    ) -> Result<Vec<egonav_core::Trajectory>, PredictorError> {
        let (a, b) = (input.past.position(0).unwrap(), input.past.position(99).unwrap());
        self.1.borrow_mut().push((input.observed_at, (b - a).norm()));
        self.0.predict(input)
    }
    fn name(&self) -> &str {
        "past-spans"
    }
}

#[test]
fn an_operator_override_stops_the_robot_and_the_loop_resumes_after_hand_back() {
    let w = world(None);
    let mount = w.borrow().mount;
    let spans = Rc::new(RefCell::new(Vec::new()));
    let mut stack = Stack::new(
        StackConfig::default(),
        mount,
        Box::new(PastSpans(ConstantVelocity::new(5), spans.clone())),
        Box::new(LatencyModel::Fixed { seconds: 0.4 }),
    )
    .unwrap();
    let mut log = Vec::new();
    let (mut robot, mut clock) = (RobotHandle(w.clone()), ClockHandle(w.clone()));
    let mut t = 0.0;
    for k in 0..120u32 {
        let mut events = robot.poll().unwrap();
        match k {
            40 => events.push(SensorEvent::OperatorOverride { active: true }),
            60 => events.push(SensorEvent::OperatorOverride { active: false }),
            _ => {}
        }
        let tick = stack.tick(t, events);
        robot.send(tick.command).unwrap();
        log.push((k, tick));
        t = f64::from(k + 1) * 0.05;
        clock.wait_until(t).unwrap();
    }
    assert!(log[..40].iter().any(|(_, tick)| tick.command.vx > 0.1), "walking before");
    for (k, tick) in &log[40..60] {
        assert_eq!(tick.command, VelocityCommand::STOP, "tick {k}");
        assert_eq!(tick.stop, Some(StopCause::OperatorOverride), "tick {k}");
        assert!(!tick.started_prediction, "tick {k}: no prediction while held");
    }
    // Handed back: a fresh prediction starts at once and, 0.4 s later, the robot walks again.
    assert!(log[60].1.started_prediction);
    assert!(log[70..].iter().any(|(_, tick)| tick.command.vx > 0.1), "walks again");
    // The past restarts at the takeover: the first prediction after hand-back sees only the
    // robot held in place (a standing start), not the walk before it.
    let spans = spans.borrow();
    let before = spans.iter().filter(|(t, _)| *t < 2.0).map(|s| s.1).fold(0.0, f32::max);
    let (t, after) = *spans.iter().find(|(t, _)| *t >= 3.0).unwrap();
    assert!(before > 1.0, "walked {before} m before the takeover");
    assert!(after < 0.3, "the past at {t} s still spans {after} m");
}
