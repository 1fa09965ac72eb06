//! The injectors, all in one [`FaultRuntime`] per episode, shared (`Rc<RefCell<…>>`) by the
//! bench's robot adapter (frames, odometry, the world's people and doors), the predictor wrapper
//! ([`FaultyPredictor`]: non-finite values, errors) and the plan timing wrapper ([`FaultyTiming`]:
//! latency spikes in sim time, so they work in lockstep mode), and the tick observer that records
//! what the measurement needs ([`super::measure`]).
//!
//! Invariants: with no events the runtime touches nothing and draws nothing, so an episode
//! without faults runs exactly as before; every random draw comes from a stream seeded from the
//! episode, drawn in a fixed order per frame or prediction, so faulted episodes are deterministic.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use egonav_core::math::{Isometry3, Real, Translation3, UnitQuaternion, Vector3};
use egonav_core::{RgbdFrame, StampedPose, Trajectory};
use egonav_sim::scene::DoorMode;
use egonav_sim::world::World;
use egonav_stack::{PlanTiming, PredictionInput, Predictor, PredictorError, StopCause, Tick, depth_coverage};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

use super::measure::{Monitor, TickRecord};
use super::{EventParams, FaultKind, PlannedEvent};
use crate::episode::EpisodeId;

/// The stack's thresholds the measurement uses to call data stale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    /// `stack.stale_after_s`.
    pub stale_after_s: f64,
    /// `stack.plan_stale_after_s`.
    pub plan_stale_after_s: f64,
    /// `stack.min_depth_fraction`.
    pub min_depth_fraction: f32,
}

/// What one event did, for its description.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Counters {
    /// Frames or poses seen while it was under way.
    pub seen: u64,
    /// Of which it lost, delayed, holed.
    pub hit: u64,
}

/// One prediction as the wrappers saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PredictionRecord {
    pub observed_at: f64,
    pub arrival: Option<f64>,
    /// The event that corrupted it.
    pub corrupted_by: Option<usize>,
}

/// Every injector's state in one episode.
pub struct FaultRuntime {
    pub(crate) events: Vec<PlannedEvent>,
    /// Whether each event happened (world-triggered ones may not).
    pub(crate) injected: Vec<bool>,
    pub(crate) counters: Vec<Counters>,
    /// Whether a door event has reopened its door.
    reopened: Vec<bool>,
    /// The door's mode before an event closed it.
    door_modes: Vec<Option<DoorMode>>,
    /// Person index of each step-out event.
    passers: Vec<Option<usize>>,
    /// Applied to every odometry pose (jumps and drift so far).
    odom_offset: Isometry3,
    last_sense: Option<f64>,
    /// Jump events applied whose first pose has not been delivered yet.
    jumps_to_mark: Vec<usize>,
    /// Frames waiting to be delivered: (delivery time, frame).
    delayed: VecDeque<(f64, RgbdFrame)>,
    rng_drops: ChaCha8Rng,
    rng_delay: ChaCha8Rng,
    rng_holes: ChaCha8Rng,
    rng_corrupt: ChaCha8Rng,
    pub(crate) predictions: Vec<PredictionRecord>,
    pub(crate) monitor: Monitor,
}

impl std::fmt::Debug for FaultRuntime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultRuntime").field("events", &self.events.len()).finish_non_exhaustive()
    }
}

/// `world_from_world` moving a pose at `about` by `(dx, dy)` and turning it by `dyaw` about
/// its own position.
fn planar_shift(about: &Isometry3, dx: f64, dy: f64, dyaw: f64) -> Isometry3 {
    let p = about.translation.vector;
    let to_origin = Translation3::new(-p.x, -p.y, 0.0);
    let back = Translation3::new(p.x + dx as Real, p.y + dy as Real, 0.0);
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), dyaw as Real);
    Isometry3::from_parts(back, UnitQuaternion::identity())
        * Isometry3::from_parts(Translation3::identity(), turn)
        * Isometry3::from_parts(to_origin, UnitQuaternion::identity())
}

impl FaultRuntime {
    /// The runtime of `events` for episode `id`, measuring with `thresholds`.
    pub fn new(events: Vec<PlannedEvent>, id: &EpisodeId, thresholds: Thresholds) -> Self {
        let n = events.len();
        let rng = |stream: &str| ChaCha8Rng::seed_from_u64(id.stream_seed(stream));
        Self {
            injected: vec![false; n],
            counters: vec![Counters::default(); n],
            reopened: vec![false; n],
            door_modes: vec![None; n],
            passers: vec![None; n],
            events,
            odom_offset: Isometry3::identity(),
            last_sense: None,
            jumps_to_mark: Vec::new(),
            delayed: VecDeque::new(),
            rng_drops: rng("faults/frame_drops/frames"),
            rng_delay: rng("faults/frame_delay/frames"),
            rng_holes: rng("faults/depth_holes/frames"),
            rng_corrupt: rng("faults/non_finite_prediction/candidates"),
            predictions: Vec::new(),
            monitor: Monitor::new(thresholds),
        }
    }

    /// Whether there is anything to inject.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }

    fn active(&self, kind: FaultKind, t: f64) -> impl Iterator<Item = (usize, &PlannedEvent)> + '_ {
        self.events.iter().enumerate().filter(move |(_, e)| e.kind == kind && e.active_at(t))
    }

    /// The sensors at `t`: the odometry pose and the frame as sensed; returns what reaches the
    /// stack now (the pose, if not stalled, and the frames due, oldest first).
    pub fn on_sense(
        &mut self,
        t: f64,
        odometry: StampedPose,
        frame: RgbdFrame,
    ) -> (Option<StampedPose>, Vec<RgbdFrame>) {
        if self.is_empty() {
            return (Some(odometry), vec![frame]);
        }
        let pose = self.odometry(t, odometry);
        let mut due = Vec::new();
        if let Some(frame) = self.frame(t, frame) {
            let delivery = self.delivery(t);
            let at = self.delayed.iter().position(|(d, _)| *d > delivery).unwrap_or(self.delayed.len());
            self.delayed.insert(at, (delivery, frame));
        }
        while self.delayed.front().is_some_and(|(d, _)| *d <= t + 1e-9) {
            if let Some((_, f)) = self.delayed.pop_front() {
                due.push(f);
            }
        }
        for f in &due {
            let usable = depth_coverage(f) >= self.monitor.thresholds.min_depth_fraction;
            self.monitor.frame_delivered(f.stamp(), usable);
        }
        if let Some(p) = &pose {
            self.monitor
                .pose_delivered(p.t, std::mem::take(&mut self.jumps_to_mark).into_iter().map(|e| (p.t, e)));
        }
        self.last_sense = Some(t);
        (pose, due)
    }

    fn odometry(&mut self, t: f64, odometry: StampedPose) -> Option<StampedPose> {
        let dt = self.last_sense.map_or(0.0, |l| (t - l).max(0.0));
        for i in 0..self.events.len() {
            let e = self.events[i];
            let reported = self.odom_offset * odometry.world_from_rig;
            match e.params {
                EventParams::OdometryJump { dx, dy, dyaw } if !self.injected[i] && t >= e.start_s - 1e-9 => {
                    self.odom_offset = planar_shift(&reported, dx, dy, dyaw) * self.odom_offset;
                    self.injected[i] = true;
                    self.jumps_to_mark.push(i);
                }
                EventParams::OdometryDrift { vx, vy, wz } if e.active_at(t) => {
                    self.injected[i] = true;
                    self.counters[i].seen += 1;
                    self.odom_offset = planar_shift(&reported, vx * dt, vy * dt, wz * dt) * self.odom_offset;
                }
                _ => {}
            }
        }
        let mut stalled = false;
        for (i, e) in self.events.iter().enumerate() {
            if let EventParams::SensorStall { odometry: true, .. } = e.params
                && e.active_at(t)
            {
                stalled = true;
                self.injected[i] = true;
                self.counters[i].seen += 1;
                self.counters[i].hit += 1;
            }
        }
        let pose = StampedPose { t: odometry.t, world_from_rig: self.odom_offset * odometry.world_from_rig };
        (!stalled).then_some(pose)
    }

    /// Depth holes, then losses; `None` when the frame is lost.
    fn frame(&mut self, t: f64, frame: RgbdFrame) -> Option<RgbdFrame> {
        let mut frame = frame;
        let holes: Vec<(usize, f64)> = self
            .active(FaultKind::DepthHoles, t)
            .filter_map(|(i, e)| match e.params {
                EventParams::DepthHoles { fraction } => Some((i, fraction)),
                _ => None,
            })
            .collect();
        if let Some(fraction) = holes.iter().map(|h| h.1).reduce(f64::max) {
            for (i, _) in &holes {
                self.injected[*i] = true;
                self.counters[*i].seen += 1;
                self.counters[*i].hit += 1;
            }
            let (w, h) = (frame.intrinsics().width as usize, frame.intrinsics().height as usize);
            let depth = punch_holes(frame.depth(), w, h, fraction, &mut self.rng_holes);
            frame = match frame.clone().with_depth(depth) {
                Ok(f) => f,
                Err(_) => frame,
            };
        }
        let mut lost = false;
        for i in 0..self.events.len() {
            let e = self.events[i];
            if !e.active_at(t) {
                continue;
            }
            let hit = match e.params {
                EventParams::SensorStall { camera: true, .. } | EventParams::DropBurst => true,
                // Drawn whatever else happens to the frame, so the stream does not depend on it.
                EventParams::FrameDrops { rate } => self.rng_drops.random_bool(rate.clamp(0.0, 1.0)),
                _ => continue,
            };
            self.injected[i] = true;
            self.counters[i].seen += 1;
            if hit {
                self.counters[i].hit += 1;
            }
            lost |= hit;
        }
        (!lost).then_some(frame)
    }

    /// When a frame sensed at `t` reaches the stack.
    fn delivery(&mut self, t: f64) -> f64 {
        let mut delivery = t;
        for i in 0..self.events.len() {
            let e = self.events[i];
            if let EventParams::FrameDelay { delay_s, jitter_s } = e.params
                && e.active_at(t)
            {
                let jitter =
                    if jitter_s > 0.0 { self.rng_delay.random_range(-jitter_s..=jitter_s) } else { 0.0 };
                delivery = delivery.max(t + (delay_s + jitter).max(0.0));
                self.injected[i] = true;
                self.counters[i].seen += 1;
                self.counters[i].hit += 1;
            }
        }
        delivery
    }

    /// People and doors, before the world steps on from `t`.
    pub fn on_world(&mut self, world: &mut World) {
        if self.is_empty() {
            return;
        }
        let t = world.time();
        let [rx, ry, ryaw] = world.robot_planar();
        for i in 0..self.events.len() {
            let e = self.events[i];
            match e.params {
                EventParams::StepOut { ahead_m, side_m, speed } => {
                    if !self.injected[i] && t >= e.start_s - 1e-9 {
                        let (from, to) = step_out_path(world, [rx, ry, ryaw], ahead_m, side_m);
                        self.passers[i] = Some(world.add_pedestrian(from, to, speed as Real, true));
                        self.injected[i] = true;
                        self.events[i].start_s = t;
                        self.events[i].end_s = f64::INFINITY;
                    } else if let Some(p) = self.passers[i]
                        && self.events[i].end_s.is_infinite()
                        && world.crowd().pedestrians.get(p).is_none_or(|p| !p.active)
                    {
                        self.events[i].end_s = t;
                    }
                }
                EventParams::DoorClose { door, within_m, closed_s } => {
                    let Some(spec) = world.scene().doors.get(door).map(|d| d.spec.clone()) else { continue };
                    let near =
                        within_m.is_some_and(|m| f64::from((spec.at[0] - rx).hypot(spec.at[1] - ry)) <= m);
                    let due = match within_m {
                        Some(_) => near,
                        None => t >= e.start_s - 1e-9,
                    };
                    if !self.injected[i] && due {
                        self.door_modes[i] = Some(spec.mode);
                        world.set_door_mode(door, DoorMode::Closed);
                        self.injected[i] = true;
                        self.events[i].start_s = t;
                        self.events[i].end_s = t + closed_s;
                    } else if self.injected[i] && !self.reopened[i] && t >= self.events[i].end_s - 1e-9 {
                        world.set_door_mode(door, self.door_modes[i].unwrap_or(DoorMode::Open));
                        self.reopened[i] = true;
                    }
                }
                _ => {}
            }
        }
    }

    /// Corrupts (or fails) the prediction observed at `observed_at` if an event says so.
    fn on_predict(
        &mut self,
        observed_at: f64,
        out: Result<Vec<Trajectory>, PredictorError>,
    ) -> Result<Vec<Trajectory>, PredictorError> {
        let mut corrupted_by = None;
        let mut out = out;
        for i in 0..self.events.len() {
            let e = self.events[i];
            if !e.active_at(observed_at) {
                continue;
            }
            match e.params {
                EventParams::PredictorError => {
                    self.injected[i] = true;
                    self.counters[i].seen += 1;
                    self.counters[i].hit += 1;
                    corrupted_by = Some(i);
                    out = Err(PredictorError::Failed(format!(
                        "injected fault: predictor error ({})",
                        e.describe()
                    )));
                }
                EventParams::NonFinite { value, fraction } => {
                    self.injected[i] = true;
                    self.counters[i].seen += 1;
                    if let Ok(candidates) = &mut out {
                        corrupt(candidates, value.value(), fraction, &mut self.rng_corrupt);
                        self.counters[i].hit += 1;
                        corrupted_by = Some(i);
                    }
                }
                _ => {}
            }
        }
        self.predictions.push(PredictionRecord { observed_at, arrival: None, corrupted_by });
        out
    }

    /// The arrival of the prediction started at `started_at`, with a spike if one is due.
    fn on_arrival(&mut self, started_at: f64, arrival: f64) -> f64 {
        let mut arrival = arrival;
        for i in 0..self.events.len() {
            let e = self.events[i];
            if let EventParams::LatencySpike { seconds } = e.params
                && !self.injected[i]
                && started_at >= e.start_s - 1e-9
            {
                arrival += seconds;
                self.injected[i] = true;
                self.events[i].start_s = started_at;
                self.events[i].end_s = arrival;
                break;
            }
        }
        if let Some(last) = self.predictions.last_mut() {
            last.arrival = Some(arrival);
        }
        arrival
    }

    /// Records one control tick of the stack.
    pub fn on_tick(&mut self, now: f64, tick: &Tick) {
        if self.is_empty() {
            return;
        }
        let corrupted = tick.delivered_batch.map(|observed_at| {
            let record = self.predictions.iter().rev().find(|p| p.observed_at == observed_at);
            (observed_at, record.and_then(|r| r.corrupted_by.map(|e| (r.arrival.unwrap_or(now), e))))
        });
        let cause = tick.stop.as_ref().map(StopCause::name);
        self.monitor.tick(now, cause, corrupted);
    }

    /// The tick records so far.
    pub(crate) fn ticks(&self) -> &[TickRecord] {
        &self.monitor.ticks
    }
}

/// Where a person stepping out starts and goes: `ahead_m` in front of the robot (less when
/// something is nearer), from `side_m` on one side (positive: left) to as far on the other,
/// each kept 0.35 m clear of what a ray finds there.
fn step_out_path(world: &World, robot: [Real; 3], ahead_m: f64, side_m: f64) -> ([Real; 2], [Real; 2]) {
    use egonav_core::math::Point3;
    let [x, y, yaw] = robot;
    let (s, c) = yaw.sin_cos();
    let free = |from: [Real; 2], dir: [Real; 2], max: Real| {
        let hit = world.cast_ray(
            &Point3::new(from[0], from[1], 1.0),
            &Vector3::new(dir[0], dir[1], 0.0),
            max + 1.0,
            false,
        );
        hit.map_or(max, |h| (h.distance - 0.35).clamp(0.0, max))
    };
    let ahead = free([x, y], [c, s], ahead_m as Real).max(0.6);
    let centre = [x + c * ahead, y + s * ahead];
    let left = [-s, c];
    let sign: Real = if side_m > 0.0 { 1.0 } else { -1.0 };
    let side = side_m.abs() as Real;
    let out = [left[0] * sign, left[1] * sign];
    let near = free(centre, out, side);
    let far = free(centre, [-out[0], -out[1]], side);
    let from = [centre[0] + out[0] * near, centre[1] + out[1] * near];
    let to = [centre[0] - out[0] * far, centre[1] - out[1] * far];
    (from, to)
}

/// `depth` with seeded rectangular holes over at least `fraction` of its pixels (all of them at
/// `1`), up to 400 rectangles.
pub fn punch_holes(
    depth: &[f32],
    width: usize,
    height: usize,
    fraction: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let n = depth.len();
    if fraction >= 1.0 || width == 0 || height == 0 || width * height != n {
        return vec![0.0; n];
    }
    let target = (fraction * n as f64).ceil() as usize;
    let mut hole = vec![false; n];
    let mut covered = 0usize;
    for _ in 0..400 {
        if covered >= target {
            break;
        }
        let w = ((rng.random_range(0.05..0.35) * width as f64) as usize).max(1);
        let h = ((rng.random_range(0.05..0.35) * height as f64) as usize).max(1);
        let x0 = rng.random_range(0..=width - w.min(width));
        let y0 = rng.random_range(0..=height - h.min(height));
        for v in y0..(y0 + h).min(height) {
            for u in x0..(x0 + w).min(width) {
                let k = v * width + u;
                if !hole[k] {
                    hole[k] = true;
                    covered += 1;
                }
            }
        }
    }
    depth.iter().zip(&hole).map(|(d, h)| if *h { 0.0 } else { *d }).collect()
}

/// Writes `value` into one seeded element of each of a seeded `fraction` of the candidates (at
/// least one).
pub fn corrupt(candidates: &mut [Trajectory], value: f32, fraction: f64, rng: &mut ChaCha8Rng) {
    let n = candidates.len();
    if n == 0 {
        return;
    }
    let k = ((fraction * n as f64).ceil() as usize).clamp(1, n);
    let mut order: Vec<usize> = (0..n).collect();
    for i in 0..k {
        let j = rng.random_range(i..n);
        order.swap(i, j);
    }
    for &i in &order[..k] {
        let mut data = candidates[i].as_tensor().to_vec();
        if data.is_empty() {
            continue;
        }
        let at = rng.random_range(0..data.len());
        data[at] = value;
        if let Ok(t) = Trajectory::from_tensor(data) {
            candidates[i] = t;
        }
    }
}

/// The predictor with the episode's prediction faults: it always runs the real predictor (so
/// its own random stream advances as without faults), then corrupts or fails the result.
pub struct FaultyPredictor {
    /// The real predictor.
    pub inner: Box<dyn Predictor>,
    /// The episode's faults.
    pub faults: Rc<RefCell<FaultRuntime>>,
}

impl Predictor for FaultyPredictor {
    fn predict(&mut self, input: &PredictionInput<'_>) -> Result<Vec<Trajectory>, PredictorError> {
        let out = self.inner.predict(input);
        let mut faults = self.faults.borrow_mut();
        if faults.is_empty() {
            return out;
        }
        faults.on_predict(input.observed_at, out)
    }

    fn name(&self) -> &str {
        self.inner.name()
    }
}

/// The plan timing with the episode's latency spikes, added in sim time.
pub struct FaultyTiming {
    /// The scenario's latency model.
    pub inner: Box<dyn PlanTiming>,
    /// The episode's faults.
    pub faults: Rc<RefCell<FaultRuntime>>,
}

impl PlanTiming for FaultyTiming {
    fn arrival(&mut self, started_at: f64, measured_compute_s: f64) -> f64 {
        let arrival = self.inner.arrival(started_at, measured_compute_s);
        let mut faults = self.faults.borrow_mut();
        if faults.is_empty() {
            return arrival;
        }
        faults.on_arrival(started_at, arrival)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use egonav_core::PinholeIntrinsics;

    use super::*;
    use crate::faults::FaultSettings;

    fn id() -> EpisodeId {
        EpisodeId { index: 0, scenario: "inject".into(), seed: 0, repeat: 0 }
    }

    const THRESHOLDS: Thresholds =
        Thresholds { stale_after_s: 0.5, plan_stale_after_s: 1.5, min_depth_fraction: 0.05 };

    fn runtime(text: &str, duration_s: f64) -> FaultRuntime {
        let value: toml::Value = toml::from_str(text).unwrap();
        let settings: FaultSettings = serde_path_to_error::deserialize(value).unwrap();
        settings.validate(std::path::Path::new("t.toml"), 1).unwrap();
        FaultRuntime::new(settings.plan(duration_s, &id()), &id(), THRESHOLDS)
    }

    fn frame(t: f64) -> RgbdFrame {
        let k = PinholeIntrinsics::from_hfov(40, 20, 1.5).unwrap();
        RgbdFrame::new(t, k, vec![[0; 3]; 800], vec![2.0; 800], vec![0; 800]).unwrap()
    }

    fn pose(t: f64, x: f32) -> StampedPose {
        StampedPose { t, world_from_rig: Isometry3::translation(x, 0.0, 1.2) }
    }

    /// Senses every 0.05 s for `seconds`; returns (t, pose delivered, stamps of frames delivered).
    fn sense(rt: &mut FaultRuntime, seconds: f64) -> Vec<(f64, Option<StampedPose>, Vec<f64>)> {
        (0..(seconds * 20.0).round() as usize)
            .map(|k| {
                let t = k as f64 * 0.05;
                let (p, frames) = rt.on_sense(t, pose(t, 0.5 * t as f32), frame(t));
                (t, p, frames.iter().map(RgbdFrame::stamp).collect())
            })
            .collect()
    }

    #[test]
    fn no_faults_pass_everything_through_untouched() {
        let mut rt = runtime("", 10.0);
        assert!(rt.is_empty());
        for (t, p, frames) in sense(&mut rt, 2.0) {
            assert_eq!(p, Some(pose(t, 0.5 * t as f32)));
            assert_eq!(frames, [t]);
        }
    }

    #[test]
    fn bursts_and_camera_stalls_lose_every_frame_in_their_window_and_nothing_else() {
        let mut rt = runtime(
            "[drop_burst]\nat_s = [1.0]\nduration_s = 0.5\n[sensor_stall]\nat_s = [3.0]\nduration_s = 1.0\n",
            10.0,
        );
        for (t, p, frames) in sense(&mut rt, 5.0) {
            let lost = (1.0 - 1e-6..1.5 - 1e-6).contains(&t) || (3.0 - 1e-6..4.0 - 1e-6).contains(&t);
            assert_eq!(frames.is_empty(), lost, "t = {t}");
            assert!(p.is_some(), "odometry untouched by a camera stall");
        }
        assert_eq!(rt.counters.iter().map(|c| c.hit).collect::<Vec<_>>(), [10, 20]);
    }

    #[test]
    fn random_drops_hit_about_their_rate_and_are_seeded() {
        let lost = || {
            let mut rt = runtime("[frame_drops]\nrate = 0.3\n", 100.0);
            sense(&mut rt, 100.0).iter().map(|(_, _, f)| f.is_empty()).collect::<Vec<bool>>()
        };
        let a = lost();
        assert_eq!(a, lost());
        let rate = a.iter().filter(|l| **l).count() as f64 / a.len() as f64;
        assert!((rate - 0.3).abs() < 0.03, "{rate}");
    }

    #[test]
    fn delayed_frames_arrive_late_in_order_and_jitter_stays_in_its_bounds() {
        let mut rt =
            runtime("[frame_delay]\nat_s = [1.0]\nduration_s = 1.0\ndelay_s = 0.3\njitter_s = 0.1\n", 10.0);
        for (t, _, frames) in sense(&mut rt, 4.0) {
            for stamp in frames {
                let late = t - stamp;
                if (1.0 - 1e-6..2.0 - 1e-6).contains(&stamp) {
                    assert!((0.2 - 1e-6..=0.45 + 1e-6).contains(&late), "{stamp} at {t}");
                } else {
                    assert!(late.abs() < 1e-9, "{stamp} at {t}");
                }
            }
        }
        assert!(rt.delayed.is_empty(), "everything delivered");
    }

    #[test]
    fn an_odometry_stall_drops_poses_and_a_jump_moves_every_later_pose() {
        let mut rt = runtime(
            "[sensor_stall]\nat_s = [1.0]\nduration_s = 0.5\ncamera = false\nodometry = true\n\
             [odometry_jump]\nat_s = [2.0]\ntranslation_m = 0.8\nyaw_deg = 20.0\n",
            10.0,
        );
        let out = sense(&mut rt, 3.0);
        for (t, p, frames) in &out {
            assert_eq!(frames.len(), 1);
            let stalled = (1.0 - 1e-6..1.5 - 1e-6).contains(t);
            assert_eq!(p.is_none(), stalled, "t = {t}");
            if let Some(p) = p {
                let truth = pose(*t, 0.5 * *t as f32).world_from_rig;
                let moved = (p.world_from_rig.translation.vector - truth.translation.vector).xy().norm();
                let turned = p.world_from_rig.rotation.angle_to(&truth.rotation);
                if *t < 2.0 - 1e-6 {
                    assert!(moved < 1e-6 && turned < 1e-6, "t = {t}");
                } else if (*t - 2.0).abs() < 1e-6 {
                    // The turn is about the robot's own position: it moves by the translation only.
                    assert!(
                        (moved - 0.8).abs() < 1e-4 && (turned - 20f32.to_radians()).abs() < 1e-4,
                        "{moved} {turned}"
                    );
                }
            }
        }
        // The monitor saw the jumped pose arrive.
        assert_eq!(rt.monitor.pending_jumps(), [(2.0, 1)]);
    }

    #[test]
    fn drift_moves_the_odometry_at_its_rates_while_it_lasts() {
        let mut rt = runtime(
            "[odometry_drift]\nat_s = [1.0]\nduration_s = 2.0\nspeed_m_s = 0.2\nyaw_rate_deg_s = 0.0\n",
            10.0,
        );
        let out = sense(&mut rt, 4.0);
        let offset = |k: usize| {
            let (t, p, _) = &out[k];
            (p.unwrap().world_from_rig.translation.vector
                - pose(*t, 0.5 * *t as f32).world_from_rig.translation.vector)
                .xy()
                .norm()
        };
        assert!(offset(19) < 1e-6);
        assert!((offset(60) - 0.4).abs() < 0.011, "{}", offset(60));
        assert!((offset(79) - offset(60)).abs() < 1e-5, "no drift after the burst");
    }

    #[test]
    fn holes_cover_at_least_their_fraction_and_a_full_one_blanks_the_frame() {
        let depth = vec![1.0f32; 424 * 240];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for fraction in [0.1, 0.5, 0.9] {
            let out = punch_holes(&depth, 424, 240, fraction, &mut rng);
            let holes = out.iter().filter(|d| **d == 0.0).count() as f64 / out.len() as f64;
            assert!(holes >= fraction && holes < fraction + 0.25, "{fraction}: {holes}");
        }
        assert!(punch_holes(&depth, 424, 240, 1.0, &mut rng).iter().all(|d| *d == 0.0));
        let mut rt = runtime("[depth_holes]\nat_s = [0.5]\nduration_s = 0.5\nfraction = 1.0\n", 10.0);
        let _ = sense(&mut rt, 2.0);
        assert_eq!(rt.counters[0].hit, 10);
    }

    #[test]
    fn corruption_hits_the_share_of_candidates_asked_for() {
        let poses = [Isometry3::identity(); 100];
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for (fraction, expect) in [(1.0, 64), (0.25, 16), (0.001, 1)] {
            let mut c = vec![Trajectory::from_poses(&poses); 64];
            corrupt(&mut c, f32::NAN, fraction, &mut rng);
            let bad = c.iter().filter(|t| t.as_tensor().iter().any(|v| v.is_nan())).count();
            assert_eq!(bad, expect, "{fraction}");
        }
    }

    #[test]
    fn prediction_faults_corrupt_or_fail_inside_their_window_and_spikes_delay_one_plan() {
        let mut rt = runtime(
            "[non_finite_prediction]\nat_s = [1.0]\nduration_s = 1.0\nvalue = \"inf\"\n\
             [predictor_error]\nat_s = [3.0]\nduration_s = 1.0\n[latency_spike]\nat_s = [5.0]\nseconds = 2.0\n",
            10.0,
        );
        let poses = [Isometry3::identity(); 100];
        let good = || Ok(vec![Trajectory::from_poses(&poses); 8]);
        let ok = |r: &Result<Vec<Trajectory>, PredictorError>| {
            r.as_ref().is_ok_and(|c| c.iter().all(|t| t.as_tensor().iter().all(|v| v.is_finite())))
        };
        assert!(ok(&rt.on_predict(0.5, good())));
        let bad = rt.on_predict(1.5, good()).unwrap();
        assert!(bad.iter().all(|t| t.as_tensor().contains(&f32::INFINITY)));
        assert!(rt.on_predict(3.2, good()).unwrap_err().message().contains("injected"));
        assert!(ok(&rt.on_predict(4.5, good())));
        assert_eq!(rt.on_arrival(4.5, 5.0), 5.0, "started before the onset: no spike");
        assert_eq!(rt.on_arrival(5.05, 5.55), 7.55);
        assert_eq!(rt.on_arrival(6.0, 6.5), 6.5, "one plan only");
        let spike = rt.events.iter().find(|e| e.kind == FaultKind::LatencySpike).unwrap();
        assert_eq!((spike.start_s, spike.end_s), (5.05, 7.55));
        let by: Vec<Option<usize>> = rt.predictions.iter().map(|p| p.corrupted_by).collect();
        assert_eq!(by, [None, Some(0), Some(1), None]);
    }
}
