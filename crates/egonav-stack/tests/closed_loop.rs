//! The loop closed around a stand-in robot: a unicycle that follows commands exactly in an analytic
//! box room, seeing it through an exact RGB-D camera (no physics: the bench's world replaces it).

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::mpsc;
use std::time::Duration;

use egonav_core::math::{Isometry3, Translation3, UnitQuaternion, Vector3};
use egonav_core::{CameraMount, PinholeIntrinsics, StampedPose, VelocityCommand};
use egonav_stack::{
    Clock, ConstantVelocity, Execution, LatencyModel, PlanTiming, PredictionInput, Predictor, PredictorError,
    Robot, RobotError, SensorEvent, Stack, StackConfig, StackError, StopCause, Tick, run,
};
use egonav_vm::VisualMemory;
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
    /// Sensor faults.
    faults: Faults,
    closest_wall: f32,
}

/// Sensor faults of the stand-in robot, each a window `[from, to)` of stamps.
#[derive(Clone, Copy, Debug, Default)]
struct Faults {
    /// No frames (a camera stall).
    stall: Option<(f64, f64)>,
    /// No poses (an odometry stall).
    pose_stall: Option<(f64, f64)>,
    /// Frames without any depth.
    blank: Option<(f64, f64)>,
    /// From this time on, odometry is shifted by `(dx, dyaw)` (a relocalisation).
    jump: Option<(f64, f32, f32)>,
}

fn inside(window: Option<(f64, f64)>, t: f64) -> bool {
    window.is_some_and(|(a, b)| t >= a - 1e-9 && t < b - 1e-9)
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
        let f = self.faults;
        let reported = match f.jump {
            Some((at, dx, dyaw)) if self.t >= at - 1e-9 => {
                Isometry3::from_parts(
                    Translation3::new(dx, 0.0, 0.0),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), dyaw),
                ) * pose
            }
            _ => pose,
        };
        if !inside(f.pose_stall, self.t) {
            self.outbox.push(SensorEvent::Pose(StampedPose { t: self.t, world_from_rig: reported }));
        }
        if !inside(f.stall, self.t) {
            let frame = self.room.render(self.t, &self.camera, &self.mount, &pose).unwrap();
            let frame = if inside(f.blank, self.t) {
                let n = frame.depth().len();
                frame.with_depth(vec![0.0; n]).unwrap()
            } else {
                frame
            };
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

fn world(faults: Faults) -> Rc<RefCell<World>> {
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
        faults,
        closest_wall: f32::INFINITY,
    };
    w.sense();
    Rc::new(RefCell::new(w))
}

fn drive(
    predictor: Box<dyn Predictor>,
    faults: Faults,
    seconds: f64,
) -> (Vec<(f64, Tick)>, Rc<RefCell<World>>) {
    drive_with(predictor, faults, Box::new(LatencyModel::Fixed { seconds: 0.4 }), seconds)
}

fn drive_with(
    predictor: Box<dyn Predictor>,
    faults: Faults,
    timing: Box<dyn PlanTiming>,
    seconds: f64,
) -> (Vec<(f64, Tick)>, Rc<RefCell<World>>) {
    let w = world(faults);
    let mount = w.borrow().mount;
    let mut stack = Stack::new(StackConfig::default(), mount, predictor, timing).unwrap();
    let mut log = Vec::new();
    run(&mut stack, &mut RobotHandle(w.clone()), &mut ClockHandle(w.clone()), seconds, &mut |t, tick, _| {
        log.push((t, tick.clone()))
    })
    .unwrap();
    (log, w)
}

#[test]
fn walks_the_room_without_touching_walls_or_the_obstacle() {
    let (log, w) = drive(Box::new(ConstantVelocity::new(7)), Faults::default(), 15.0);
    let w = w.borrow();
    let travelled = log.iter().map(|(_, t)| t.command.vx.abs() * 0.05).sum::<f32>();
    assert!(travelled > 3.0, "it walks: {travelled} m");
    assert!(w.closest_wall > 0.2, "closest approach to any surface: {} m", w.closest_wall);
    let selections = log.iter().filter(|(_, t)| t.selection.is_some()).count();
    assert!(selections >= 20, "about 2 batches per second arrive: {selections}");
    // Walking and turning is no odometry jump, and no plan goes stale at 0.4 s latency.
    let causes: Vec<&StopCause> = log.iter().filter_map(|(_, t)| t.stop.as_ref()).collect();
    assert!(
        causes.iter().all(|c| !matches!(
            c,
            StopCause::PoseJump { .. } | StopCause::StalePlan { .. } | StopCause::StalePose { .. }
        )),
        "{causes:?}"
    );
    // Every selection came with the batch it was made from.
    assert!(log.iter().all(|(_, t)| t.selection.is_none() || t.delivered_batch.is_some()));
}

#[test]
fn a_sensor_stall_stops_the_robot_within_the_limit_and_it_resumes() {
    let (log, _) = drive(
        Box::new(ConstantVelocity::new(7)),
        Faults { stall: Some((3.0, 5.0)), ..Faults::default() },
        8.0,
    );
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
    let (a, _) = drive(Box::new(ConstantVelocity::new(11)), Faults::default(), 4.0);
    let (b, _) = drive(Box::new(ConstantVelocity::new(11)), Faults::default(), 4.0);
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
        if self.1 == 2 { Err(PredictorError::Failed("out of memory".into())) } else { self.0.predict(input) }
    }
    fn name(&self) -> &str {
        "flaky"
    }
}

#[test]
fn a_failing_predictor_stops_the_robot_once_and_the_loop_recovers() {
    let (log, _) = drive(Box::new(Flaky(ConstantVelocity::new(3), 0)), Faults::default(), 4.0);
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
    let w = world(Faults::default());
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

/// Ticks in `(from, to)` (exclusive, with a hair of slack for float stamps).
fn between(log: &[(f64, Tick)], from: f64, to: f64) -> impl Iterator<Item = &(f64, Tick)> {
    log.iter().filter(move |(t, _)| *t > from + 1e-6 && *t < to - 1e-6)
}

#[test]
fn an_odometry_stall_stops_the_robot_once_poses_are_stale_and_it_resumes() {
    let faults = Faults { pose_stall: Some((3.0, 4.5)), ..Faults::default() };
    let (log, _) = drive(Box::new(ConstantVelocity::new(7)), faults, 8.0);
    // The last pose is at 2.95 s: stale from 3.45 s on, the first tick after is 3.5 s.
    for (t, tick) in between(&log, 3.46, 4.5) {
        assert_eq!(tick.command, VelocityCommand::STOP, "t = {t}");
        assert!(matches!(tick.stop, Some(StopCause::StalePose { .. })), "t = {t}: {:?}", tick.stop);
    }
    assert!(between(&log, 2.0, 3.44).any(|(_, tick)| tick.command.vx > 0.1), "walking before");
    assert!(between(&log, 4.5, 8.0).any(|(_, tick)| tick.command.vx > 0.1), "resumes by itself");
}

#[test]
fn an_odometry_jump_stops_on_the_tick_it_arrives_and_the_stack_starts_afresh() {
    for (dx, dyaw) in [(0.5, 0.0), (0.0, 0.35), (-0.3, -0.3)] {
        let faults = Faults { jump: Some((3.0, dx, dyaw)), ..Faults::default() };
        let (log, _) = drive(Box::new(ConstantVelocity::new(7)), faults, 6.0);
        let jumps: Vec<f64> = log
            .iter()
            .filter(|(_, t)| matches!(t.stop, Some(StopCause::PoseJump { .. })))
            .map(|(t, _)| *t)
            .collect();
        assert_eq!(jumps.len(), 1, "({dx}, {dyaw}): {jumps:?}");
        assert!((jumps[0] - 3.0).abs() < 1e-6, "stopped on the tick the jumped pose came: {jumps:?}");
        // The plan is gone: stopped until a fresh prediction (0.4 s) arrives, then walking again.
        for (t, tick) in between(&log, 3.0, 3.4) {
            assert_eq!(tick.command, VelocityCommand::STOP, "t = {t}: {:?}", tick.stop);
        }
        assert!(between(&log, 3.4, 6.0).any(|(_, tick)| tick.command.vx > 0.1), "({dx}, {dyaw}) resumes");
    }
}

#[test]
fn frames_without_depth_count_as_no_frames() {
    let faults = Faults { blank: Some((3.0, 4.5)), ..Faults::default() };
    let (log, _) = drive(Box::new(ConstantVelocity::new(7)), faults, 8.0);
    for (t, tick) in between(&log, 3.46, 4.5) {
        assert!(matches!(tick.stop, Some(StopCause::StaleSensors { .. })), "t = {t}: {:?}", tick.stop);
    }
    assert!(between(&log, 4.5, 8.0).any(|(_, tick)| tick.command.vx > 0.1), "resumes by itself");
}

/// 0.4 s per plan, and `spike` s more for the plan started as prediction number `which`.
struct Spike {
    which: usize,
    spike: f64,
    calls: usize,
}

impl PlanTiming for Spike {
    fn arrival(&mut self, started_at: f64, _: f64) -> f64 {
        self.calls += 1;
        started_at + 0.4 + if self.calls == self.which { self.spike } else { 0.0 }
    }
}

#[test]
fn a_latency_spike_stops_the_robot_when_its_plan_goes_stale_and_the_late_plan_is_not_followed() {
    let timing = Box::new(Spike { which: 6, spike: 2.0, calls: 0 });
    let (log, _) = drive_with(Box::new(ConstantVelocity::new(7)), Faults::default(), timing, 8.0);
    let started: Vec<f64> = log.iter().filter(|(_, t)| t.started_prediction).map(|(t, _)| *t).collect();
    let delivered: Vec<f64> = log.iter().filter_map(|(_, t)| t.delivered_batch).collect();
    let slow = started[5];
    // The plan in use is the one observed at the start before; stale 1.5 s after it.
    let stale_at = started[4] + 1.5;
    let first_stale = log
        .iter()
        .find(|(_, t)| matches!(t.stop, Some(StopCause::StalePlan { .. })))
        .map(|(t, _)| *t)
        .unwrap();
    assert!(first_stale > stale_at && first_stale <= stale_at + 0.05 + 1e-6, "{first_stale} vs {stale_at}");
    // Stopped from then on until a fresh plan follows the late one.
    let late = slow + 2.4;
    assert!(delivered.iter().any(|d| (d - slow).abs() < 1e-9), "the late batch is delivered");
    for (t, tick) in between(&log, first_stale - 1e-3, late + 0.05) {
        assert_eq!(tick.command, VelocityCommand::STOP, "t = {t}: {:?}", tick.stop);
    }
    assert!(between(&log, late, 8.0).any(|(_, tick)| tick.command.vx > 0.1), "resumes by itself");
}

#[test]
fn bad_safety_settings_are_refused_naming_the_field() {
    let w = world(Faults::default());
    let mount = w.borrow().mount;
    for (config, field) in [
        (StackConfig { plan_stale_after_s: 0.0, ..StackConfig::default() }, "plan_stale_after_s"),
        // A plan older than 4 s is never followed, wherever the stack is configured.
        (StackConfig { plan_stale_after_s: 6.0, ..StackConfig::default() }, "plan_stale_after_s"),
        (StackConfig { max_pose_speed: f64::NAN, ..StackConfig::default() }, "max_pose_speed"),
        (StackConfig { max_pose_yaw_rate: -1.0, ..StackConfig::default() }, "max_pose_yaw_rate"),
        (StackConfig { min_depth_fraction: 1.5, ..StackConfig::default() }, "min_depth_fraction"),
    ] {
        let err = Stack::new(
            config,
            mount,
            Box::new(ConstantVelocity::new(1)),
            Box::new(LatencyModel::Fixed { seconds: 0.4 }),
        )
        .unwrap_err();
        assert!(matches!(&err, StackError::Config { field: f, .. } if f.ends_with(field)), "{err}");
    }
}

/// The constant-velocity baseline behind a gate: each prediction says when it starts and when it
/// is done, and waits for a token from the test in between. Without a token for 10 s it fails, so
/// a loop that waits for its predictor fails the test instead of hanging it.
struct Gated {
    inner: ConstantVelocity,
    entered: mpsc::Sender<f64>,
    tokens: mpsc::Receiver<()>,
    left: mpsc::Sender<f64>,
}

struct Gate {
    entered: mpsc::Receiver<f64>,
    tokens: mpsc::Sender<()>,
    left: mpsc::Receiver<f64>,
}

fn gated(seed: u64) -> (Gated, Gate) {
    let (entered_tx, entered) = mpsc::channel();
    let (tokens, tokens_rx) = mpsc::channel();
    let (left_tx, left) = mpsc::channel();
    let predictor =
        Gated { inner: ConstantVelocity::new(seed), entered: entered_tx, tokens: tokens_rx, left: left_tx };
    (predictor, Gate { entered, tokens, left })
}

const PATIENCE: Duration = Duration::from_secs(10);

impl Predictor for Gated {
    fn predict(
        &mut self,
        input: &PredictionInput<'_>,
    ) -> Result<Vec<egonav_core::Trajectory>, PredictorError> {
        self.entered.send(input.observed_at).ok();
        let out = match self.tokens.recv_timeout(PATIENCE) {
            Ok(()) => self.inner.predict(input),
            Err(_) => Err(PredictorError::Failed("the test never opened the gate: the loop waited".into())),
        };
        self.left.send(input.observed_at).ok();
        out
    }
    fn name(&self) -> &str {
        "gated"
    }
}

/// A concurrent stack's loop, ticked by hand at 20 Hz of sim time.
struct Loop {
    stack: Stack,
    robot: RobotHandle,
    clock: ClockHandle,
    log: Vec<(f64, Tick)>,
}

impl Loop {
    fn concurrent(predictor: Box<dyn Predictor + Send>, timing: Box<dyn PlanTiming>) -> Self {
        let w = world(Faults::default());
        let mount = w.borrow().mount;
        let stack = Stack::concurrent(StackConfig::default(), mount, predictor, timing).unwrap();
        assert_eq!(stack.execution(), Execution::Concurrent);
        Self { stack, robot: RobotHandle(w.clone()), clock: ClockHandle(w), log: Vec::new() }
    }

    fn tick(&mut self, events: Vec<SensorEvent>) -> &(f64, Tick) {
        let now = self.clock.now();
        let mut sensed = self.robot.poll().unwrap();
        sensed.extend(events);
        let tick = self.stack.tick(now, sensed);
        self.robot.send(tick.command).unwrap();
        self.clock.wait_until(now + 0.05).unwrap();
        self.log.push((now, tick));
        self.log.last().unwrap()
    }

    /// Ticks at the control rate of real time (as on the robot: the worker, whose priority is
    /// lower, computes while the loop sleeps, and on a busy machine it has the real seconds the
    /// stack's timeouts give it) until `done` holds for a tick, for at most [`PATIENCE`].
    fn tick_until(&mut self, done: impl Fn(&Tick) -> bool) -> (f64, Tick) {
        let start = std::time::Instant::now();
        while start.elapsed() < PATIENCE {
            let (t, tick) = self.tick(Vec::new()).clone();
            if done(&tick) {
                return (t, tick);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let last: Vec<_> =
            self.log.iter().rev().take(3).map(|(t, tick)| (*t, &tick.stop, tick.command)).collect();
        panic!("never happened; the last ticks (t, stop, command): {last:?}");
    }
}

#[test]
fn a_concurrent_stack_keeps_commanding_while_its_predictor_computes() {
    let (predictor, gate) = gated(7);
    let mut lp = Loop::concurrent(Box::new(predictor), Box::new(LatencyModel::Measured));
    assert!(lp.tick(Vec::new()).1.started_prediction);
    assert_eq!(gate.entered.recv_timeout(PATIENCE).unwrap(), 0.0);
    // While the first prediction computes, every tick returns: a stop, for want of a plan.
    for _ in 0..5 {
        let (t, tick) = lp.tick(Vec::new());
        assert_eq!(tick.stop, Some(StopCause::Controller(egonav_rhc::StopReason::NoPlan)), "t = {t}");
        assert!(!tick.started_prediction && tick.delivered_batch.is_none(), "t = {t}");
    }
    gate.tokens.send(()).unwrap();
    let (_, first) = lp.tick_until(|tick| tick.delivered_batch.is_some());
    assert_eq!(first.delivered_batch, Some(0.0), "the batch observed when it started");
    assert!(first.selection.is_some() && first.command.vx > 0.1, "{:?} {:?}", first.stop, first.command);
    // The next prediction starts as soon as the worker is free, and while it computes the robot
    // follows the plan it has, until that plan (observed at 0 s) is 1.5 s old. The loop goes on
    // until the prediction in flight is too old to follow as well.
    let (second_at, _) = lp.tick_until(|tick| tick.started_prediction);
    assert_eq!(gate.entered.recv_timeout(PATIENCE).unwrap(), second_at);
    let held_from = lp.log.len();
    let hold_until = (second_at + 1.6).max(2.0);
    while lp.clock.now() < hold_until {
        lp.tick(Vec::new());
    }
    let held = &lp.log[held_from..];
    assert!(held.iter().all(|(_, tick)| !tick.started_prediction && tick.delivered_batch.is_none()));
    let moving: Vec<f64> = held.iter().filter(|(_, tick)| tick.command.vx > 0.1).map(|(t, _)| *t).collect();
    assert!(moving.len() >= 5 && moving.iter().all(|t| *t <= 1.5 + 1e-6), "moving at {moving:?}");
    // Then it stops, saying why once; the stack has no plan until the prediction is back.
    let mut late = held.iter().filter(|(t, _)| *t > 1.5 + 1e-6);
    let (t, first) = late.next().unwrap();
    let stale = matches!(first.stop, Some(StopCause::StalePlan { observed_at }) if observed_at == 0.0);
    assert!(stale, "t = {t}: {:?}", first.stop);
    for (t, tick) in late {
        assert_eq!(tick.stop, Some(StopCause::Controller(egonav_rhc::StopReason::NoPlan)), "t = {t}");
    }
    // The batch that comes back now is itself too old to follow; the next one is fresh.
    gate.tokens.send(()).unwrap();
    let (_, late_batch) = lp.tick_until(|tick| tick.delivered_batch.is_some());
    assert_eq!(late_batch.delivered_batch, Some(second_at));
    assert!(matches!(late_batch.stop, Some(StopCause::StalePlan { .. })), "{:?}", late_batch.stop);
    gate.tokens.send(()).unwrap();
    let (t, walking) = lp.tick_until(|tick| tick.command.vx > 0.1);
    assert!(walking.stop.is_none() && t > hold_until, "t = {t}: {:?}", walking.stop);
}

/// The visual memory, the obstacle index and the controller's assessment of the batch (collision
/// filter, clustering) are part of the job on the worker, not of the tick that starts it: while
/// the predictor is held the stack's memory is still the empty one, and what comes back is what
/// the lockstep stack builds and keeps from the same observation.
#[test]
fn a_concurrent_stack_builds_the_memory_and_assesses_the_batch_off_the_loop_as_lockstep_does() {
    let (predictor, gate) = gated(7);
    let mut lp = Loop::concurrent(Box::new(predictor), Box::new(LatencyModel::Fixed { seconds: 0.5 }));
    assert!(lp.tick(Vec::new()).1.started_prediction);
    assert_eq!(gate.entered.recv_timeout(PATIENCE).unwrap(), 0.0);
    for _ in 0..3 {
        lp.tick(Vec::new());
        assert_eq!(lp.stack.visual_memory(), &VisualMemory::new(), "the loop built no memory");
    }
    gate.tokens.send(()).unwrap();
    let (_, delivered) = lp.tick_until(|tick| tick.delivered_batch.is_some());
    let concurrent = delivered.selection.unwrap();

    let w = world(Faults::default());
    let mount = w.borrow().mount;
    let timing = Box::new(LatencyModel::Fixed { seconds: 0.5 });
    let mut stack =
        Stack::new(StackConfig::default(), mount, Box::new(ConstantVelocity::new(7)), timing).unwrap();
    let (mut robot, mut clock) = (RobotHandle(w.clone()), ClockHandle(w));
    let mut lockstep = None;
    for _ in 0..20 {
        let now = clock.now();
        let tick = stack.tick(now, robot.poll().unwrap());
        robot.send(tick.command).unwrap();
        if now == 0.0 {
            assert_ne!(stack.visual_memory(), &VisualMemory::new());
            assert_eq!(stack.visual_memory(), lp.stack.visual_memory(), "the same memory of t = 0");
        }
        if let Some(selection) = tick.selection {
            lockstep = Some(selection);
            break;
        }
        clock.wait_until(now + 0.05).unwrap();
    }
    let lockstep = lockstep.unwrap();
    assert_eq!((&concurrent.kept, &concurrent.clustering), (&lockstep.kept, &lockstep.clustering));
    assert_eq!(concurrent.chosen_candidate, lockstep.chosen_candidate);
}

/// The nice value of the calling thread (Linux: field 19 of `/proc/thread-self/stat`).
#[cfg(target_os = "linux")]
fn nice() -> i32 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
    // Fields from the 3rd (the state) on follow the command name's closing parenthesis.
    let fields = &stat[stat.rfind(')').unwrap() + 2..];
    fields.split_whitespace().nth(19 - 3).unwrap().parse().unwrap()
}

/// The baseline, reporting the nice value of the thread it runs on and of every thread of the
/// rayon pool it runs in.
#[cfg(target_os = "linux")]
struct Niceness(ConstantVelocity, mpsc::Sender<(i32, Vec<i32>)>);

#[cfg(target_os = "linux")]
impl Predictor for Niceness {
    fn predict(
        &mut self,
        input: &PredictionInput<'_>,
    ) -> Result<Vec<egonav_core::Trajectory>, PredictorError> {
        self.1.send((nice(), rayon::broadcast(|_| nice()))).ok();
        self.0.predict(input)
    }
    fn name(&self) -> &str {
        "niceness"
    }
}

/// On a loaded computer the loop must come first: the worker and its pool run with a nice value
/// `PREDICTION_NICE_INCREMENT` above the loop's, whose own is untouched.
#[cfg(target_os = "linux")]
#[test]
fn the_prediction_threads_run_below_the_loops_priority() {
    let loop_nice = nice();
    let (tx, rx) = mpsc::channel();
    let predictor = Niceness(ConstantVelocity::new(3), tx);
    let mut lp = Loop::concurrent(Box::new(predictor), Box::new(LatencyModel::Measured));
    assert!(lp.tick(Vec::new()).1.started_prediction);
    let (worker, pool) = rx.recv_timeout(PATIENCE).unwrap();
    let lowered = (loop_nice + egonav_stack::PREDICTION_NICE_INCREMENT).min(19);
    assert_eq!(worker, lowered, "the worker (the loop's is {loop_nice})");
    assert!(!pool.is_empty() && pool.iter().all(|n| *n == lowered), "its pool: {pool:?}");
    assert_eq!(nice(), loop_nice, "the loop's own priority");
}

#[test]
fn a_prediction_the_stack_forgot_is_dropped_when_it_comes_back() {
    let (predictor, gate) = gated(5);
    let mut lp = Loop::concurrent(Box::new(predictor), Box::new(LatencyModel::Measured));
    assert!(lp.tick(Vec::new()).1.started_prediction);
    gate.entered.recv_timeout(PATIENCE).unwrap();
    // The operator takes over while the prediction computes: the stack forgets it.
    lp.tick(vec![SensorEvent::OperatorOverride { active: true }]);
    gate.tokens.send(()).unwrap();
    assert_eq!(gate.left.recv_timeout(PATIENCE).unwrap(), 0.0);
    for _ in 0..3 {
        let (t, tick) = lp.tick(Vec::new());
        assert_eq!(tick.stop, Some(StopCause::OperatorOverride), "t = {t}");
        assert!(tick.delivered_batch.is_none(), "t = {t}: the forgotten batch is not delivered");
    }
    // A new prediction starts at the hand-back, or as soon as the worker has handed in the
    // forgotten one (it assesses the batch after the predictor returns).
    let handed_back = lp.clock.now();
    let (t, tick) = lp.tick(vec![SensorEvent::OperatorOverride { active: false }]).clone();
    let started_at =
        if tick.started_prediction { t } else { lp.tick_until(|tick| tick.started_prediction).0 };
    assert!(started_at >= handed_back && started_at < handed_back + 1.0, "{started_at}");
    assert_eq!(gate.entered.recv_timeout(PATIENCE).unwrap(), started_at);
    gate.tokens.send(()).unwrap();
    let (_, tick) = lp.tick_until(|tick| tick.delivered_batch.is_some());
    assert_eq!(tick.delivered_batch, Some(started_at));
    assert!(lp.log.iter().filter_map(|(_, tick)| tick.delivered_batch).all(|t| t == started_at));
}

/// Predicts once, then panics.
struct PanicsSecond(ConstantVelocity, u32);

impl Predictor for PanicsSecond {
    fn predict(
        &mut self,
        input: &PredictionInput<'_>,
    ) -> Result<Vec<egonav_core::Trajectory>, PredictorError> {
        self.1 += 1;
        assert!(self.1 < 2, "weights went missing");
        self.0.predict(input)
    }
    fn name(&self) -> &str {
        "panics-second"
    }
}

#[test]
fn a_predictor_that_panics_on_the_worker_stops_the_robot_for_good_saying_why() {
    let mut lp = Loop::concurrent(
        Box::new(PanicsSecond(ConstantVelocity::new(3), 0)),
        Box::new(LatencyModel::Fixed { seconds: 0.2 }),
    );
    let (_, moving) = lp.tick_until(|tick| tick.command.vx > 0.1);
    assert!(moving.stop.is_none());
    let (_, failed) = lp.tick_until(|tick| matches!(tick.stop, Some(StopCause::Predictor(_))));
    let Some(StopCause::Predictor(PredictorError::WorkerLost(e))) = failed.stop else { unreachable!() };
    assert!(e.contains("the predictor panicked: weights went missing"), "{e}");
    // The predictor is not called again: every later prediction fails, naming the panic.
    let gone = |tick: &Tick| matches!(&tick.stop, Some(StopCause::Predictor(PredictorError::WorkerLost(e))) if e.contains("worker is gone"));
    let (_, again) = lp.tick_until(gone);
    let Some(StopCause::Predictor(PredictorError::WorkerLost(e))) = again.stop else { unreachable!() };
    assert!(e.contains("weights went missing"), "{e}");
    let after = lp.log.len();
    for _ in 0..40 {
        lp.tick(Vec::new());
    }
    assert!(lp.log[after..].iter().all(|(_, tick)| tick.command == VelocityCommand::STOP));
}

/// Walks the rig by script at 0.5 m/s along +x, from x = 3.5 m to `stop_x` and stands there, for
/// `steps` ticks of 50 ms, through `room` (12 × 4 m, the rig 1.3 m up), with a one-keyframe buffer, so that the panorama holds only
/// the newest views; returns, per delivered batch, where the rig was and whether every candidate
/// was refused, and the stack.
fn approach(
    room: &BoxRoom,
    stop_x: f32,
    steps: u32,
    contact: egonav_vm::GroundContact,
) -> (Vec<(f32, bool)>, Stack) {
    use egonav_rhc::StopReason;
    let camera = PinholeIntrinsics::d455(212, 120);
    let mount = CameraMount::forward_looking(Vector3::new(0.08, 0.0, 0.0), 15f32.to_radians());
    let mut config = StackConfig { buffer_capacity: 1, ..StackConfig::default() };
    config.keyframes = egonav_vm::KeyframePolicy::EveryFrame;
    config.rhc.recovery.turn = false;
    config.rhc.ground_contact = Some(contact);
    let timing = Box::new(LatencyModel::Fixed { seconds: 0.0 });
    let mut stack = Stack::new(config, mount, Box::new(ConstantVelocity::new(3)), timing).unwrap();
    let mut batches = Vec::new();
    for step in 0..=steps {
        let t = f64::from(step) * 0.05;
        let x = (3.5 + 0.5 * t as f32).min(stop_x);
        let pose = Isometry3::from_parts(Translation3::new(x, 2.0, 1.3), UnitQuaternion::identity());
        let frame = room.render(t, &camera, &mount, &pose).unwrap();
        let events =
            vec![SensorEvent::Pose(StampedPose { t, world_from_rig: pose }), SensorEvent::Frame(frame)];
        let tick = stack.tick(t, events);
        if tick.delivered_batch.is_some() {
            let refused =
                matches!(tick.stop, Some(StopCause::Controller(StopReason::NoCollisionFreeCandidate { .. })));
            batches.push((x, refused));
        }
    }
    (batches, stack)
}

/// [`approach`] toward a glass pane across the room at x = 6 m, to x = 5.2 m.
fn approach_a_pane(pane_memory: bool) -> (Vec<(f32, bool)>, Stack) {
    use egonav_core::SemanticClass;
    use egonav_core::math::Point3;
    let room = BoxRoom::new(12.0, 4.0, 3.0).with_pane(SolidBox {
        min: Point3::new(6.0, 0.0, 0.0),
        max: Point3::new(6.02, 4.0, 2.5),
        class: SemanticClass::Wall,
        color: [200, 230, 240],
    });
    approach(&room, 5.2, 68, egonav_vm::GroundContact { pane_memory, ..Default::default() })
}

#[test]
fn a_pane_seen_from_afar_still_blocks_once_the_views_of_its_floor_are_gone() {
    // From 1.4 m before the pane the camera (pitched 15° down, 58° vertical field, 1.3 m up) sees
    // no floor before it, and the panorama alone cannot tell where the pane stands.
    let near =
        |batches: &[(f32, bool)]| batches.iter().filter(|(x, _)| *x >= 4.9).map(|b| b.1).collect::<Vec<_>>();
    let (alone, stack) = approach_a_pane(false);
    assert!(stack.obstacle_memory().is_empty());
    assert!(
        alone.iter().any(|(x, refused)| *x < 4.6 && *refused),
        "ground contact sees it from afar: {alone:?}"
    );
    assert!(near(&alone).iter().all(|refused| !refused), "without memory the pane is gone: {alone:?}");
    let (remembered, stack) = approach_a_pane(true);
    assert!(!stack.obstacle_memory().is_empty());
    assert!(
        stack.obstacle_memory().pane_points().all(|p| (5.5..=6.1).contains(&p[0])),
        "only the pane is remembered"
    );
    let near = near(&remembered);
    assert!(near.len() >= 3 && near.iter().all(|refused| *refused), "with memory it stays: {remembered:?}");
}

#[test]
fn a_low_counter_below_the_view_from_close_by_still_blocks_with_the_obstacle_memory() {
    use egonav_core::SemanticClass;
    use egonav_core::math::Point3;
    // A counter 0.92 m high and 0.2 m deep across the room at x = 6.2 m. The camera (15° down,
    // 58° vertical field, 1.3 m up, 8 cm ahead of the rig) sees its top's far edge from 0.39 m
    // and farther; the rig stops at 5.95 m and stands, 0.37 m from that edge, with the counter
    // inside its collision radius (0.3 m) and out of view.
    let room = BoxRoom::new(12.0, 4.0, 3.0).with_box(SolidBox {
        min: Point3::new(6.2, 0.5, 0.0),
        max: Point3::new(6.4, 3.5, 0.92),
        class: SemanticClass::Obstacle,
        color: [180, 160, 140],
    });
    let near =
        |batches: &[(f32, bool)]| batches.iter().filter(|(x, _)| *x >= 5.95).map(|b| b.1).collect::<Vec<_>>();
    let panes_only = egonav_vm::GroundContact { obstacle_memory: false, ..Default::default() };
    let (alone, stack) = approach(&room, 5.95, 120, panes_only);
    assert_eq!(stack.obstacle_memory().surface_points().count(), 0);
    assert!(alone.iter().any(|(x, refused)| *x < 5.5 && *refused), "seen from afar: {alone:?}");
    assert!(near(&alone).iter().all(|refused| !refused), "without the memory it is gone: {alone:?}");
    let (remembered, stack) = approach(&room, 5.95, 120, egonav_vm::GroundContact::default());
    assert!(stack.obstacle_memory().surface_points().any(|p| (6.15..=6.45).contains(&p[0])));
    let near = near(&remembered);
    assert!(
        near.len() >= 3 && near.iter().all(|refused| *refused),
        "with the memory it stays: {remembered:?}"
    );
}
