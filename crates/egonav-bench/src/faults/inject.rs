//! The injectors, all in one [`FaultRuntime`] per episode, shared (`Rc<RefCell<…>>`) by the
//! bench's robot adapter (frames, odometry, the world's people and doors), the predictor wrapper
//! ([`FaultyPredictor`]: non-finite values, errors) and the plan timing wrapper ([`FaultyTiming`]:
//! latency spikes in sim time, so they work in lockstep mode), and the tick observer that records
//! what the measurement needs ([`super::measure`]). At each seam the runtime calls every event's
//! hook in onset order (see [`super::Event`]); it knows no kind by name.
//!
//! Invariants: with no events the runtime touches nothing and draws nothing, so an episode
//! without faults runs exactly as before; every random draw comes from a stream seeded from the
//! episode ([`Streams`]), drawn in a fixed order per frame or prediction, so faulted episodes are
//! deterministic.

use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};
use std::rc::Rc;

use egonav_core::math::{Isometry3, Real, Translation3, UnitQuaternion, Vector3};
use egonav_core::{RgbdFrame, StampedPose, Trajectory};
use egonav_sim::world::World;
use egonav_stack::{PlanTiming, PredictionInput, Predictor, PredictorError, StopCause, Tick, depth_coverage};
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

use super::PlannedEvent;
use super::measure::{Monitor, TickRecord};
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
pub struct Counters {
    /// Frames, poses or predictions seen while it was under way.
    pub seen: u64,
    /// Of which it lost, delayed, holed, corrupted.
    pub hit: u64,
}

/// The episode's named random streams (`faults/<kind>/frames`, …), each seeded from the episode
/// when first drawn from, so an event draws the same values whatever else is configured.
#[derive(Debug)]
pub struct Streams {
    id: EpisodeId,
    streams: BTreeMap<&'static str, ChaCha8Rng>,
}

impl Streams {
    /// The stream `name`.
    pub fn get(&mut self, name: &'static str) -> &mut ChaCha8Rng {
        let id = &self.id;
        self.streams.entry(name).or_insert_with(|| ChaCha8Rng::seed_from_u64(id.stream_seed(name)))
    }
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
    /// Applied to every odometry pose (jumps and drift so far).
    odom_offset: Isometry3,
    last_sense: Option<f64>,
    /// Jump events applied whose first pose has not been delivered yet.
    jumps_to_mark: Vec<usize>,
    /// Frames waiting to be delivered: (delivery time, frame).
    delayed: VecDeque<(f64, RgbdFrame)>,
    streams: Streams,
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
pub fn planar_shift(about: &Isometry3, dx: f64, dy: f64, dyaw: f64) -> Isometry3 {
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
        Self {
            events,
            odom_offset: Isometry3::identity(),
            last_sense: None,
            jumps_to_mark: Vec::new(),
            delayed: VecDeque::new(),
            streams: Streams { id: id.clone(), streams: BTreeMap::new() },
            predictions: Vec::new(),
            monitor: Monitor::new(thresholds),
        }
    }

    /// Whether there is anything to inject.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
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
        let mut stalled = false;
        for (i, e) in self.events.iter_mut().enumerate() {
            let reported = self.odom_offset * odometry.world_from_rig;
            let effect = e.event.odometry(&mut e.span, t, dt, &reported);
            if let Some(shift) = effect.shift {
                self.odom_offset = shift * self.odom_offset;
            }
            if effect.jumped {
                self.jumps_to_mark.push(i);
            }
            stalled |= effect.stalled;
        }
        let pose = StampedPose { t: odometry.t, world_from_rig: self.odom_offset * odometry.world_from_rig };
        (!stalled).then_some(pose)
    }

    /// What the events do to the frame; `None` when it is lost.
    fn frame(&mut self, t: f64, frame: RgbdFrame) -> Option<RgbdFrame> {
        let mut frame = frame;
        let mut lost = false;
        for e in &mut self.events {
            lost |= e.event.frame(&mut e.span, t, &mut frame, &mut self.streams);
        }
        (!lost).then_some(frame)
    }

    /// When a frame sensed at `t` reaches the stack.
    fn delivery(&mut self, t: f64) -> f64 {
        let mut delivery = t;
        for e in &mut self.events {
            if let Some(d) = e.event.delivery(&mut e.span, t, &mut self.streams) {
                delivery = delivery.max(d);
            }
        }
        delivery
    }

    /// People and doors, before the world steps on from `t`.
    pub fn on_world(&mut self, world: &mut World) {
        for e in &mut self.events {
            e.event.world(&mut e.span, world);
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
        for (i, e) in self.events.iter_mut().enumerate() {
            if e.event.predict(&mut e.span, observed_at, &mut out, &mut self.streams) {
                corrupted_by = Some(i);
            }
        }
        self.predictions.push(PredictionRecord { observed_at, arrival: None, corrupted_by });
        out
    }

    /// The arrival of the prediction started at `started_at`, moved by the first event due.
    fn on_arrival(&mut self, started_at: f64, arrival: f64) -> f64 {
        let mut arrival = arrival;
        for e in &mut self.events {
            if let Some(a) = e.event.arrival(&mut e.span, started_at, arrival) {
                arrival = a;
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

    fn stage_seconds(&self) -> Vec<(&'static str, f64)> {
        self.inner.stage_seconds()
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
        assert_eq!(rt.events.iter().map(|e| e.span.counters.hit).collect::<Vec<_>>(), [10, 20]);
    }

    #[test]
    fn a_repeated_frame_keeps_its_stamp_or_takes_the_delivery_time_and_keeps_its_pixels() {
        for restamp in [false, true] {
            let text = format!("[frame_repeat]\nat_s = [1.0]\nduration_s = 0.5\nrestamp = {restamp}\n");
            let mut rt = runtime(&text, 10.0);
            for k in 0..40 {
                let t = f64::from(k) * 0.05;
                let k = PinholeIntrinsics::from_hfov(40, 20, 1.5).unwrap();
                let sensed =
                    RgbdFrame::new(t, k, vec![[0; 3]; 800], vec![1.0 + t as f32; 800], vec![0; 800]).unwrap();
                let (_, frames) = rt.on_sense(t, pose(t, 0.0), sensed);
                let [f] = frames.as_slice() else { panic!("one frame at {t}") };
                let repeating = (1.0 + 1e-6..1.5 - 1e-6).contains(&t);
                let held = 1.0 + 1.0f32;
                if repeating {
                    assert_eq!(f.stamp(), if restamp { t } else { 1.0 }, "{restamp} at {t}");
                    assert_eq!(f.depth()[0], held, "{restamp} at {t}");
                } else {
                    assert_eq!((f.stamp(), f.depth()[0]), (t, 1.0 + t as f32), "{restamp} at {t}");
                }
            }
            assert_eq!(rt.events[0].span.counters, Counters { seen: 10, hit: 9 });
        }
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
    fn a_full_hole_blanks_every_frame_while_it_lasts() {
        let mut rt = runtime("[depth_holes]\nat_s = [0.5]\nduration_s = 0.5\nfraction = 1.0\n", 10.0);
        let _ = sense(&mut rt, 2.0);
        assert_eq!(rt.events[0].span.counters.hit, 10);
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
        let spike = rt.events.iter().find(|e| e.kind.name() == "latency_spike").unwrap();
        assert_eq!((spike.span.start_s, spike.span.end_s), (5.05, 7.55));
        let by: Vec<Option<usize>> = rt.predictions.iter().map(|p| p.corrupted_by).collect();
        assert_eq!(by, [None, Some(0), Some(1), None]);
    }
}
