//! The loop's state machine and the driver that runs it against a robot and a clock.

use std::collections::VecDeque;
use std::time::Instant;

use egonav_core::math::Isometry3;
use egonav_core::{
    CameraMount, EgocentricFrame, PoseTrack, RgbdFrame, StampedPose, Trajectory, VelocityCommand,
};
use egonav_rhc::{PredictionBatch, RecedingHorizonController, RhcParams, Selection, StopReason};
use egonav_vm::{
    DepthCleaning, FrameBuffer, KeyframePolicy, ObstacleIndex, VisualMemory, VmConfig, VmPointCloud,
};

use crate::{Clock, PlanTiming, PredictionInput, Predictor, PredictorError, Robot, RobotError, SensorEvent};

/// Configuration of the loop. Plain data; one `Default`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StackConfig {
    /// The controller.
    pub rhc: RhcParams,
    /// The panorama.
    pub vm: VmConfig,
    /// Depth cleaning.
    pub cleaning: DepthCleaning,
    /// Keyframes in the buffer (`32`).
    pub buffer_capacity: usize,
    /// Keyframe policy (every frame).
    pub keyframes: KeyframePolicy,
    /// Sensors are stale when no frame arrived for this long, s (`0.5`).
    pub stale_after_s: f64,
    /// Control rate of [`run`], Hz (`20`).
    pub control_hz: f64,
    /// Past trajectory length given to the predictor, steps at 20 Hz (`100`).
    pub past_steps: usize,
}

impl Default for StackConfig {
    fn default() -> Self {
        Self {
            rhc: RhcParams::default(),
            vm: VmConfig::default(),
            cleaning: DepthCleaning::default(),
            buffer_capacity: FrameBuffer::PAPER_CAPACITY,
            keyframes: KeyframePolicy::EveryFrame,
            stale_after_s: 0.5,
            control_hz: 20.0,
            past_steps: 100,
        }
    }
}

/// A configuration error.
#[derive(Debug, thiserror::Error)]
pub enum StackError {
    /// From the controller's parameters.
    #[error(transparent)]
    Rhc(#[from] egonav_rhc::ParamError),
    /// From the VM's.
    #[error(transparent)]
    Vm(#[from] egonav_vm::VmError),
    /// From the stack's own.
    #[error("invalid stack parameter {field} = {value}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
    },
    /// From the robot or the clock.
    #[error(transparent)]
    Robot(#[from] RobotError),
}

/// Why the stack commands a safe stop.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StopCause {
    /// No frame for longer than `stale_after_s`.
    #[error("sensors stale: last frame at {last_frame:?} s")]
    StaleSensors {
        /// Stamp of the last frame, if any.
        last_frame: Option<f64>,
    },
    /// No pose yet.
    #[error("no pose yet")]
    NoPose,
    /// The controller has no command.
    #[error(transparent)]
    Controller(#[from] StopReason),
    /// The predictor failed.
    #[error(transparent)]
    Predictor(#[from] PredictorError),
    /// The visual memory could not be built.
    #[error("visual memory: {0}")]
    Vm(String),
    /// A human operator holds the robot.
    #[error("operator override")]
    OperatorOverride,
}

/// What one tick decided.
#[derive(Clone, Debug, PartialEq)]
pub struct Tick {
    /// The command to send (zero on a stop).
    pub command: VelocityCommand,
    /// Why it is a stop, if it is.
    pub stop: Option<StopCause>,
    /// The controller's selection, when a batch arrived this tick.
    pub selection: Option<Selection>,
    /// Whether a new prediction started this tick.
    pub started_prediction: bool,
}

struct Pending {
    arrival: f64,
    observed_at: f64,
    world_from_ego: Isometry3,
    candidates: Result<Vec<Trajectory>, PredictorError>,
    index: ObstacleIndex,
}

/// The EgoNav loop's state.
pub struct Stack {
    config: StackConfig,
    mount: CameraMount,
    buffer: FrameBuffer,
    poses: VecDeque<StampedPose>,
    waiting_frames: VecDeque<RgbdFrame>,
    latest_frame: Option<RgbdFrame>,
    last_frame_at: Option<f64>,
    started_at: Option<f64>,
    rhc: RecedingHorizonController,
    predictor: Box<dyn Predictor>,
    timing: Box<dyn PlanTiming>,
    pending: Option<Pending>,
    vm: VisualMemory,
    overridden: bool,
    /// While overridden: the newest pose's time when the takeover began. At hand-back the poses
    /// up to it are dropped, so the past starts at the takeover (the bench teleports the robot
    /// to a safe pose; a real operator carries or steers it).
    overridden_after: Option<f64>,
}

impl std::fmt::Debug for Stack {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stack")
            .field("predictor", &self.predictor.name())
            .field("keyframes", &self.buffer.len())
            .field("poses", &self.poses.len())
            .field("pending", &self.pending.as_ref().map(|p| p.arrival))
            .finish_non_exhaustive()
    }
}

/// Poses kept in the history: the past trajectory plus margin, at 20 Hz or more.
const HISTORY_S: f64 = 6.0;

impl Stack {
    /// A stack with no data yet.
    pub fn new(
        config: StackConfig,
        mount: CameraMount,
        predictor: Box<dyn Predictor>,
        timing: Box<dyn PlanTiming>,
    ) -> Result<Self, StackError> {
        config.vm.validate()?;
        if !(config.stale_after_s.is_finite() && config.stale_after_s > 0.0) {
            return Err(StackError::Config {
                field: "stack.stale_after_s",
                value: config.stale_after_s.to_string(),
            });
        }
        if !(config.control_hz.is_finite() && config.control_hz > 0.0) {
            return Err(StackError::Config {
                field: "stack.control_hz",
                value: config.control_hz.to_string(),
            });
        }
        if config.past_steps < 11 {
            return Err(StackError::Config {
                field: "stack.past_steps",
                value: config.past_steps.to_string(),
            });
        }
        Ok(Self {
            buffer: FrameBuffer::new(config.buffer_capacity, config.keyframes, config.cleaning)?,
            rhc: RecedingHorizonController::new(config.rhc)?,
            config,
            mount,
            poses: VecDeque::new(),
            waiting_frames: VecDeque::new(),
            latest_frame: None,
            last_frame_at: None,
            started_at: None,
            predictor,
            timing,
            pending: None,
            vm: VisualMemory::new(),
            overridden: false,
            overridden_after: None,
        })
    }

    /// The controller (for its plan, latency estimate, parameters).
    pub fn controller(&self) -> &RecedingHorizonController {
        &self.rhc
    }

    /// The last visual memory built.
    pub fn visual_memory(&self) -> &VisualMemory {
        &self.vm
    }

    /// The newest pose.
    pub fn latest_pose(&self) -> Option<&StampedPose> {
        self.poses.back()
    }

    /// Forgets the plan (after a takeover): the controller starts afresh from the next batch.
    pub fn reset_plan(&mut self) {
        self.rhc.reset();
        self.pending = None;
    }

    fn track(&self) -> Option<PoseTrack> {
        PoseTrack::new(self.poses.iter().copied().collect()).ok()
    }

    fn ingest(&mut self, now: f64, events: Vec<SensorEvent>) {
        for event in events {
            match event {
                SensorEvent::Pose(p) => {
                    if self.poses.back().is_none_or(|last| p.t > last.t) {
                        self.poses.push_back(p);
                    }
                }
                SensorEvent::OperatorOverride { active } => {
                    if active != self.overridden {
                        self.overridden = active;
                        self.reset_plan();
                        if active {
                            self.overridden_after = self.poses.back().map(|p| p.t);
                        } else if let Some(since) = self.overridden_after.take() {
                            // The past restarts at the takeover: what the robot walked before
                            // it was moved or put back by the operator is not where it is now.
                            let keep = self.poses.iter().filter(|p| p.t > since).count().max(1);
                            while self.poses.len() > keep {
                                self.poses.pop_front();
                            }
                        }
                    }
                }
                SensorEvent::Frame(f) => {
                    if self.last_frame_at.is_none_or(|t| f.stamp() > t) {
                        self.last_frame_at = Some(f.stamp());
                        self.waiting_frames.push_back(f);
                    }
                }
            }
        }
        while self.poses.front().is_some_and(|p| p.t < now - HISTORY_S) && self.poses.len() > 2 {
            self.poses.pop_front();
        }
        // A frame enters the buffer once a pose at or after its stamp exists (interpolated), or
        // with the newest pose once it is 0.1 s old.
        let Some(track) = self.track() else { return };
        let newest = track.span().map_or(f64::NEG_INFINITY, |s| s.1);
        while let Some(frame) = self.waiting_frames.front() {
            let pose = if frame.stamp() <= newest {
                track.at(frame.stamp()).or_else(|| track.poses().first().map(|p| p.world_from_rig))
            } else if frame.stamp() < now - 0.1 {
                track.poses().last().map(|p| p.world_from_rig)
            } else {
                break;
            };
            let Some(frame) = self.waiting_frames.pop_front() else { break };
            if let Some(pose) = pose {
                // A frame the buffer refuses (a non-finite pose) is dropped; the stale check
                // notices if nothing good follows.
                self.buffer.push(&frame, &pose, &self.mount).ok();
            }
            self.latest_frame = Some(frame);
        }
    }

    /// The past trajectory at `now` in the egocentric frame of `world_from_rig`.
    fn past(&self, track: &PoseTrack, now: f64, world_from_rig: &Isometry3) -> Trajectory {
        let ego_from_world = EgocentricFrame::of_rig(world_from_rig).ego_from_world();
        let (first, last) = track.span().unwrap_or((now, now));
        let n = self.config.past_steps;
        let poses: Vec<Isometry3> = (0..n)
            .map(|i| {
                let t = (now - (n - 1 - i) as f64 * 0.05).clamp(first, last);
                ego_from_world * track.at(t).unwrap_or(*world_from_rig)
            })
            .collect();
        Trajectory::from_poses(&poses)
    }

    fn start_prediction(&mut self, now: f64, world_from_rig: &Isometry3) -> Result<(), StopCause> {
        let track = self.track().ok_or(StopCause::NoPose)?;
        self.vm
            .rebuild(&self.buffer, world_from_rig, &self.config.vm)
            .map_err(|e| StopCause::Vm(e.to_string()))?;
        let cloud = VmPointCloud::from_vm(&self.vm);
        let index = ObstacleIndex::new(&cloud, self.config.rhc.collision_classes, self.config.rhc.collision)
            .map_err(|e| StopCause::Vm(e.to_string()))?;
        let past = self.past(&track, now, world_from_rig);
        let world_from_ego = EgocentricFrame::of_rig(world_from_rig).world_from_ego;
        let input = PredictionInput {
            observed_at: now,
            world_from_ego,
            past: &past,
            vm: &self.vm,
            latest_frame: self.latest_frame.as_ref(),
        };
        let clock = Instant::now();
        let candidates = self.predictor.predict(&input);
        let compute_s = clock.elapsed().as_secs_f64();
        let arrival = self.timing.arrival(now, compute_s);
        self.pending = Some(Pending { arrival, observed_at: now, world_from_ego, candidates, index });
        Ok(())
    }

    /// One control step at `now` with what the robot sensed since the last one.
    pub fn tick(&mut self, now: f64, events: Vec<SensorEvent>) -> Tick {
        self.started_at.get_or_insert(now);
        self.ingest(now, events);
        let mut tick =
            Tick { command: VelocityCommand::STOP, stop: None, selection: None, started_prediction: false };
        let stop = |mut tick: Tick, cause: StopCause| {
            tick.stop = Some(cause);
            tick.command = VelocityCommand::STOP;
            tick
        };
        if self.overridden {
            return stop(tick, StopCause::OperatorOverride);
        }
        let Some(world_from_rig) = self.poses.back().map(|p| p.world_from_rig) else {
            return stop(tick, StopCause::NoPose);
        };
        let since = self.last_frame_at.or(self.started_at).unwrap_or(now);
        if now - since > self.config.stale_after_s {
            self.reset_plan();
            return stop(tick, StopCause::StaleSensors { last_frame: self.last_frame_at });
        }
        if self.last_frame_at.is_none() {
            return stop(tick, StopCause::StaleSensors { last_frame: None });
        }
        if self.pending.is_none() {
            match self.start_prediction(now, &world_from_rig) {
                Ok(()) => tick.started_prediction = true,
                Err(cause) => return stop(tick, cause),
            }
        }
        if let Some(pending) = self.pending.take_if(|p| p.arrival <= now) {
            match pending.candidates {
                Ok(candidates) => {
                    let batch = PredictionBatch {
                        observed_at: pending.observed_at,
                        world_from_ego: pending.world_from_ego,
                        candidates: &candidates,
                    };
                    match self.rhc.on_prediction(&batch, &pending.index, now) {
                        Ok(selection) => tick.selection = Some(selection),
                        Err(reason) => return stop(tick, StopCause::Controller(reason)),
                    }
                }
                Err(e) => {
                    self.rhc.reset();
                    return stop(tick, StopCause::Predictor(e));
                }
            }
        }
        match self.rhc.command(now, &world_from_rig) {
            Ok(command) => tick.command = command,
            Err(reason) => return stop(tick, StopCause::Controller(reason)),
        }
        tick
    }
}

/// Runs the stack against `robot` and `clock` at the control rate until `until` (clock time),
/// calling `observe` after every tick; returns the number of ticks.
pub fn run(
    stack: &mut Stack,
    robot: &mut dyn Robot,
    clock: &mut dyn Clock,
    until: f64,
    observe: &mut dyn FnMut(f64, &Tick),
) -> Result<u64, StackError> {
    let period = 1.0 / stack.config.control_hz;
    let start = clock.now();
    let mut ticks = 0u64;
    loop {
        let now = clock.now();
        if now >= until {
            break;
        }
        let events = robot.poll()?;
        let tick = stack.tick(now, events);
        robot.send(tick.command)?;
        observe(now, &tick);
        ticks += 1;
        clock.wait_until(start + ticks as f64 * period)?;
    }
    Ok(ticks)
}
