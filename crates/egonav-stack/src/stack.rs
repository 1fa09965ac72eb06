//! The loop's state machine and the driver that runs it against a robot and a clock.
//!
//! Safety invariants of [`Stack::tick`] (each tested in `tests/closed_loop.rs`): the command is a
//! stop, with its [`StopCause`], on every tick where
//! - no usable frame (one with at least `min_depth_fraction` valid depth) arrived for more than
//!   `stale_after_s` ([`StopCause::StaleSensors`]), or no pose for that long
//!   ([`StopCause::StalePose`]);
//! - the newest pose jumped further from the one before than the robot can move
//!   ([`StopCause::PoseJump`], a relocalisation: history, keyframes and plan are dropped, since
//!   they live in the old odometry frame);
//! - the plan in use was predicted from an observation older than `plan_stale_after_s`
//!   ([`StopCause::StalePlan`]; the prediction in flight is kept);
//! - a batch arrives that the controller refuses (empty, non-finite, nothing collision-free) or
//!   the predictor failed.
//!
//! Each condition is checked on the tick it arises, so at the control rate a stop follows within
//! one period; the stack resumes by itself once good data returns (a fresh prediction, then a plan).

use std::collections::VecDeque;
use std::sync::Arc;

use egonav_core::math::{Isometry3, wrap_angle, yaw_of};
use egonav_core::{
    CameraMount, EgocentricFrame, PoseTrack, RgbdFrame, StampedPose, Trajectory, VelocityCommand,
};
use egonav_rhc::{PredictionBatch, RecedingHorizonController, RhcParams, Selection, StopReason, guard};
use egonav_vm::{
    Carving, DepthCleaning, FrameBuffer, KeyframePolicy, ObstacleIndex, ObstacleMemory, VisualMemory,
    VmConfig,
};

use crate::runner::{Done, Job, JobTimes, Predicted, Runner, Worker, run_job};
use crate::{Clock, Execution, PlanTiming, Predictor, PredictorError, Robot, RobotError, SensorEvent};

/// Configuration of the loop. Plain data; one `Default`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StackConfig {
    /// The controller.
    pub rhc: RhcParams,
    /// The panorama: the paper's (no free-space carving). Carving by the newest frame
    /// ([`egonav_vm::Carving`], `carve_free_space = true`) takes the constant-velocity baseline
    /// on `field-trials.toml` from 0.51 to 0.05 interventions/min, but the shipped model, whose
    /// training panoramas are not carved, gets worse at glass with it (0.31 → 1.08/min, paired
    /// +0.77 [+0.15, +1.69]) for little in the dynamic scenes (2.00 → 1.33, not significant), so it
    /// stays off until a model is trained on carved panoramas (`docs/attribution.md`, seventh
    /// round).
    pub vm: VmConfig,
    /// Depth cleaning.
    pub cleaning: DepthCleaning,
    /// Keyframes in the buffer (`32`, the paper's; at most [`MAX_BUFFER_CAPACITY`]).
    pub buffer_capacity: usize,
    /// Which frames become keyframes: by place ([`KEYFRAME_TRAVEL_M`], [`KEYFRAME_TURN_RAD`]).
    /// The paper's rolling buffer keeps every frame; its training walks were recorded at 5 Hz,
    /// so their 32 keyframes span 6.4 s and about 9 m of a person's path, while a robot whose
    /// camera delivers 20 Hz would keep 1.6 s of it (under a metre at its pace). Keyframes by
    /// place give the robot's memory the extent the model was trained on, whatever the frame
    /// rate and the pace (`docs/attribution.md`, fifth round).
    pub keyframes: KeyframePolicy,
    /// Sensors are stale when no usable frame (or no pose) arrived for this long, s (`0.5`).
    pub stale_after_s: f64,
    /// The plan in use is stale when its observation is older than this, s (`1.5`: the paper's
    /// 0.5 s latency replaces plans at about 1.05 s of age; raise it for slower predictors).
    pub plan_stale_after_s: f64,
    /// A frame with valid depth in fewer than this fraction of its pixels is unusable: dropped,
    /// as if it never came (`0.05`).
    pub min_depth_fraction: f32,
    /// Odometry faster than this between two poses is a jump (a relocalisation), m/s (`2.5`;
    /// the G1 walks at most 1 m/s). A margin of [`POSE_JUMP_MARGIN_M`] absorbs noise.
    pub max_pose_speed: f64,
    /// Likewise for the heading, rad/s (`3.0`; the G1 turns at most 1.2 rad/s), with a margin of
    /// [`POSE_JUMP_MARGIN_RAD`].
    pub max_pose_yaw_rate: f64,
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
            keyframes: KeyframePolicy::Travel { metres: KEYFRAME_TRAVEL_M, radians: KEYFRAME_TURN_RAD },
            stale_after_s: 0.5,
            plan_stale_after_s: 1.5,
            min_depth_fraction: 0.05,
            max_pose_speed: 2.5,
            max_pose_yaw_rate: 3.0,
            control_hz: 20.0,
            past_steps: egonav_core::TRAJECTORY_STEPS,
        }
    }
}

/// Keyframes by place: a frame becomes a keyframe once the rig moved this far since the last one,
/// m. A person walking at 1.4 m/s, as the training walks do, spaces the paper's every-frame
/// keyframes at 5 Hz about 0.28 m apart; the robot walks at about 0.45 m/s with frames at 20 Hz,
/// so every frame would crowd its 32 keyframes into 0.7 m of its own path.
pub const KEYFRAME_TRAVEL_M: f32 = 0.3;
/// Or once it turned this far, rad (20°: a D455's 87° field of view overlaps by three quarters).
pub const KEYFRAME_TURN_RAD: f32 = 0.35;

/// The most keyframes a buffer may hold (each holds up to a frame's points, about 1 MB at the
/// D455's 424 × 240; the paper's buffer holds 32).
pub const MAX_BUFFER_CAPACITY: usize = 128;
/// [`MAX_BUFFER_CAPACITY`] as an error message's range (a `&'static str`, checked against it in a test).
const BUFFER_CAPACITY_RANGE: &str = "1 to 128 keyframes";

/// The oldest plan a configuration may let the robot follow, s: a plan's 5 s horizon, less the
/// time to stop.
pub const MAX_PLAN_STALE_S: f64 = 4.0;

/// A config file's `keyframes` key (a scenario's `[stack]`, `egonav drive`'s `[stack]`): which
/// frames the visual memory keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KeyframeChoice {
    /// Every frame, the paper's rolling buffer.
    Every,
    /// A frame once the rig moved or turned far enough since the last keyframe.
    ByPlace,
}

/// The keyframe policy a config file's `keyframes`, `keyframe_travel_m` and `keyframe_turn_rad`
/// ask for, over `base` (what the configuration had): by place, a distance not given is the
/// base's where it keeps keyframes by place, else the default's ([`KEYFRAME_TRAVEL_M`],
/// [`KEYFRAME_TURN_RAD`]); a distance alone asks for keyframes by place; none of the three keeps
/// `base`. A distance with `every` is refused, since it would be ignored. The one place that
/// turns these keys into a policy; [`StackConfig::validate`] checks the distances.
pub fn keyframe_policy(
    base: KeyframePolicy,
    choice: Option<KeyframeChoice>,
    travel_m: Option<f32>,
    turn_rad: Option<f32>,
) -> Result<KeyframePolicy, StackError> {
    let by_place = || {
        let (metres, radians) = match base {
            KeyframePolicy::Travel { metres, radians } => (metres, radians),
            _ => (KEYFRAME_TRAVEL_M, KEYFRAME_TURN_RAD),
        };
        KeyframePolicy::Travel { metres: travel_m.unwrap_or(metres), radians: turn_rad.unwrap_or(radians) }
    };
    Ok(match choice {
        Some(KeyframeChoice::Every) => {
            for (field, value) in
                [("stack.keyframe_travel_m", travel_m), ("stack.keyframe_turn_rad", turn_rad)]
            {
                if let Some(v) = value {
                    return Err(StackError::Config {
                        field,
                        value: v.to_string(),
                        expected: "only with keyframes = \"by-place\" (every frame is a keyframe with \"every\")",
                    });
                }
            }
            KeyframePolicy::EveryFrame
        }
        Some(KeyframeChoice::ByPlace) => by_place(),
        None if travel_m.is_some() || turn_rad.is_some() => by_place(),
        None => base,
    })
}

/// The panorama a config file's `carve_free_space` asks for, over `base`: `true` carves with
/// `base`'s margins where it carves, else [`Carving::DEFAULT`]'s; `false` is the paper's panorama
/// (no carving); unset keeps `base`. The one place that turns the key into a [`VmConfig`].
pub fn free_space_carving(base: VmConfig, carve: Option<bool>) -> VmConfig {
    let carving = match carve {
        Some(true) => Some(base.carving.unwrap_or(Carving::DEFAULT)),
        Some(false) => None,
        None => base.carving,
    };
    VmConfig { carving, ..base }
}

impl StackConfig {
    /// Checks every value, with the one set of limits the stack runs with wherever it is
    /// configured (a scenario's `[stack]`, `egonav drive`'s file): the error names the field, the
    /// value and what is allowed.
    pub fn validate(&self) -> Result<(), StackError> {
        self.vm.validate()?;
        self.rhc.validate()?;
        let bad = |field: &'static str, value: String, expected: &'static str| {
            Err(StackError::Config { field, value, expected })
        };
        for (field, value, ok, expected) in [
            ("stack.stale_after_s", self.stale_after_s, self.stale_after_s > 0.0, "seconds > 0"),
            (
                "stack.plan_stale_after_s",
                self.plan_stale_after_s,
                self.plan_stale_after_s > 0.0 && self.plan_stale_after_s <= MAX_PLAN_STALE_S,
                "seconds in (0, 4]",
            ),
            ("stack.max_pose_speed", self.max_pose_speed, self.max_pose_speed > 0.0, "m/s > 0"),
            ("stack.max_pose_yaw_rate", self.max_pose_yaw_rate, self.max_pose_yaw_rate > 0.0, "rad/s > 0"),
            (
                "stack.min_depth_fraction",
                f64::from(self.min_depth_fraction),
                (0.0..=1.0).contains(&self.min_depth_fraction),
                "a share in [0, 1]",
            ),
            ("stack.control_hz", self.control_hz, self.control_hz > 0.0, "Hz > 0"),
        ] {
            if !(value.is_finite() && ok) {
                return bad(field, value.to_string(), expected);
            }
        }
        if self.past_steps < 11 {
            return bad("stack.past_steps", self.past_steps.to_string(), "at least 11 steps");
        }
        if !(1..=MAX_BUFFER_CAPACITY).contains(&self.buffer_capacity) {
            return bad("stack.buffer_capacity", self.buffer_capacity.to_string(), BUFFER_CAPACITY_RANGE);
        }
        if self.keyframes.validate().is_err() {
            return bad(
                "stack.keyframes",
                format!("{:?}", self.keyframes),
                "finite, non-negative thresholds",
            );
        }
        // The collision horizon covers every step a plan can be followed to: up to
        // `plan_stale_after_s` after its observation, looking the follower's lookahead ahead.
        let horizon_s = self.rhc.collision_steps as f64 * self.rhc.step_dt;
        if horizon_s + 1e-9 < self.plan_stale_after_s + self.rhc.follower.lookahead_s {
            return bad(
                "stack.rhc.collision_steps",
                format!(
                    "{} ({horizon_s:.2} s, with plan_stale_after_s = {} and follower.lookahead_s = {})",
                    self.rhc.collision_steps, self.plan_stale_after_s, self.rhc.follower.lookahead_s
                ),
                "a collision horizon at least plan_stale_after_s + follower.lookahead_s long",
            );
        }
        Ok(())
    }
}

/// Translation between two poses beyond `max_pose_speed × Δt` that still passes as noise, m.
pub const POSE_JUMP_MARGIN_M: f64 = 0.05;
/// Heading change beyond `max_pose_yaw_rate × Δt` that still passes as noise, rad.
pub const POSE_JUMP_MARGIN_RAD: f64 = 0.05;

/// The fraction of a frame's pixels with a depth return (`> 0`), in `[0, 1]`.
pub fn depth_coverage(frame: &RgbdFrame) -> f32 {
    let depth = frame.depth();
    if depth.is_empty() {
        return 0.0;
    }
    let valid = depth.iter().filter(|d| **d > 0.0).count();
    (valid as f64 / depth.len() as f64) as f32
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
    #[error("{field} = {value}: expected {expected}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        expected: &'static str,
    },
    /// From the robot or the clock.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// The prediction thread could not be started.
    #[error("starting the prediction thread: {0}")]
    Thread(#[source] std::io::Error),
}

/// Why the stack commands a safe stop.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StopCause {
    /// No frame for longer than `stale_after_s`.
    #[error("sensors stale: {}", last_frame.map_or_else(|| "no frame yet".to_string(), |t| format!("last frame at {t} s")))]
    StaleSensors {
        /// Stamp of the last frame, if any.
        last_frame: Option<f64>,
    },
    /// No pose for longer than `stale_after_s`.
    #[error("odometry stale: last pose at {last_pose} s")]
    StalePose {
        /// Stamp of the last pose.
        last_pose: f64,
    },
    /// The odometry jumped (a relocalisation, or a bad pose): the history, the keyframes and the
    /// plan were dropped.
    #[error("odometry jumped by {translation_m:.3} m and {yaw_rad:.3} rad in {dt_s:.3} s")]
    PoseJump {
        /// Planar translation between the two poses, m.
        translation_m: f64,
        /// Heading change, rad.
        yaw_rad: f64,
        /// Time between them, s.
        dt_s: f64,
    },
    /// The plan in use came from an observation older than `plan_stale_after_s`.
    #[error("plan stale: observed at {observed_at} s")]
    StalePlan {
        /// When the plan's observation was made.
        observed_at: f64,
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

impl StopCause {
    /// A stable snake_case name of the cause (reports count stops by it; logs carry it).
    pub fn name(&self) -> &'static str {
        match self {
            Self::StaleSensors { .. } => "stale_sensors",
            Self::StalePose { .. } => "stale_pose",
            Self::PoseJump { .. } => "pose_jump",
            Self::StalePlan { .. } => "stale_plan",
            Self::NoPose => "no_pose",
            Self::Controller(reason) => match reason {
                StopReason::EmptyBatch => "empty_batch",
                StopReason::NonFinitePrediction { .. } => "non_finite_prediction",
                StopReason::NoCollisionFreeCandidate { .. } => "no_collision_free_candidate",
                StopReason::NoPlan => "no_plan",
                StopReason::PlanExhausted { .. } => "plan_exhausted",
            },
            Self::Predictor(_) => "predictor_failed",
            Self::Vm(_) => "vm_failed",
            Self::OperatorOverride => "operator_override",
        }
    }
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
    /// The observation time of the batch delivered to the controller this tick, whatever the
    /// controller made of it (for the bench's measurements).
    pub delivered_batch: Option<f64>,
    /// The candidates of that batch, when the predictor returned some (for figures and
    /// recordings; shared, not copied).
    pub batch: Option<Arc<DeliveredBatch>>,
    /// The factor the guard cut the command's translation by, when it cut it.
    pub guard_scale: Option<f32>,
}

/// A batch of candidate futures as the controller received it.
#[derive(Clone, Debug, PartialEq)]
pub struct DeliveredBatch {
    /// Time of the observation it was predicted from, s.
    pub observed_at: f64,
    /// The egocentric frame of that observation (the candidates are expressed in it).
    pub world_from_ego: Isometry3,
    /// The candidates, `[steps, 9]` each.
    pub candidates: Vec<Trajectory>,
}

/// The prediction started last, until the controller receives it.
struct Pending {
    /// Its job id (a result with another id is one the stack forgot).
    id: u64,
    observed_at: f64,
    world_from_ego: Isometry3,
    /// Once the job is done: when the batch reaches the controller, and what it is.
    arrived: Option<(f64, Result<Predicted, StopCause>)>,
}

/// The EgoNav loop's state.
pub struct Stack {
    config: StackConfig,
    mount: CameraMount,
    buffer: FrameBuffer,
    poses: VecDeque<StampedPose>,
    waiting_frames: VecDeque<RgbdFrame>,
    /// The newest frame, shared with the buffer when it is no keyframe.
    latest_frame: Option<Arc<RgbdFrame>>,
    last_frame_at: Option<f64>,
    started_at: Option<f64>,
    rhc: RecedingHorizonController,
    runner: Runner,
    timing: Box<dyn PlanTiming>,
    pending: Option<Pending>,
    /// Where the prediction jobs' time went so far.
    job_times: JobTimes,
    next_job: u64,
    /// Observation time of the batch behind the controller's plan.
    plan_observed_at: Option<f64>,
    /// With the guard on: the newest delivered batch's guard index and its egocentric frame.
    guard_index: Option<(Isometry3, Arc<ObstacleIndex>)>,
    vm: VisualMemory,
    /// The panes ground contact found and, with its `obstacle_memory`, the walls and obstacles
    /// seen close by, in the world frame (with its `pane_memory` on).
    memory: ObstacleMemory,
    overridden: bool,
    /// While overridden: the newest pose's time when the takeover began. At hand-back the poses
    /// up to it are dropped, so the past starts at the takeover (the bench teleports the robot
    /// to a safe pose; a real operator carries or steers it).
    overridden_after: Option<f64>,
    /// The current safe stop's cause and start, for the log (one line per change, not per tick).
    stopped: Option<(&'static str, f64)>,
}

impl std::fmt::Debug for Stack {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stack")
            .field("predictor", &self.runner.name())
            .field("execution", &self.runner.execution())
            .field("keyframes", &self.buffer.len())
            .field("poses", &self.poses.len())
            .field(
                "pending",
                &self.pending.as_ref().map(|p| (p.observed_at, p.arrived.as_ref().map(|a| a.0))),
            )
            .finish_non_exhaustive()
    }
}

/// Poses kept in the history: the past trajectory plus margin, at 20 Hz or more.
const HISTORY_S: f64 = 6.0;

impl Stack {
    /// A stack with no data yet whose predictions run in lockstep ([`Execution::Lockstep`]: inside
    /// the tick that starts them; the bench).
    pub fn new(
        config: StackConfig,
        mount: CameraMount,
        predictor: Box<dyn Predictor>,
        timing: Box<dyn PlanTiming>,
    ) -> Result<Self, StackError> {
        Self::with_runner(config, mount, Runner::Inline(predictor), timing)
    }

    /// A stack with no data yet whose predictions run on a worker thread while the loop keeps
    /// ticking ([`Execution::Concurrent`]; the real robot).
    pub fn concurrent(
        config: StackConfig,
        mount: CameraMount,
        predictor: Box<dyn Predictor + Send>,
        timing: Box<dyn PlanTiming>,
    ) -> Result<Self, StackError> {
        let worker = Worker::spawn(predictor).map_err(StackError::Thread)?;
        Self::with_runner(config, mount, Runner::Worker(worker), timing)
    }

    fn with_runner(
        config: StackConfig,
        mount: CameraMount,
        runner: Runner,
        timing: Box<dyn PlanTiming>,
    ) -> Result<Self, StackError> {
        config.validate()?;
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
            runner,
            timing,
            pending: None,
            job_times: JobTimes::default(),
            next_job: 0,
            plan_observed_at: None,
            guard_index: None,
            vm: VisualMemory::new(),
            memory: ObstacleMemory::new(),
            overridden: false,
            overridden_after: None,
            stopped: None,
        })
    }

    /// Where the predictions run.
    pub fn execution(&self) -> Execution {
        self.runner.execution()
    }

    /// The controller (for its plan, latency estimate, parameters).
    pub fn controller(&self) -> &RecedingHorizonController {
        &self.rhc
    }

    /// Where the prediction jobs' time went so far (wall clock, summed), and the predictor's
    /// own stages when it runs in the tick ([`Execution::Lockstep`]).
    pub fn job_times(&self) -> (JobTimes, Vec<(&'static str, f64)>) {
        (self.job_times, self.runner.predictor_stages())
    }

    /// The last visual memory built.
    pub fn visual_memory(&self) -> &VisualMemory {
        &self.vm
    }

    /// The panes ground contact found and, with its `obstacle_memory`, the walls and obstacles
    /// seen close by, remembered in the world frame (empty unless its `pane_memory` is on): as the
    /// last delivered prediction left them.
    pub fn obstacle_memory(&self) -> &ObstacleMemory {
        &self.memory
    }

    /// The newest pose.
    pub fn latest_pose(&self) -> Option<&StampedPose> {
        self.poses.back()
    }

    /// Forgets the plan (after a takeover): the controller starts afresh from the next batch.
    pub fn reset_plan(&mut self) {
        self.rhc.reset();
        self.pending = None;
        self.guard_index = None;
    }

    fn track(&self) -> Option<PoseTrack> {
        PoseTrack::new(self.poses.iter().copied().collect()).ok()
    }

    /// The jump from `last` to `next`, if the odometry moved further than the robot can.
    fn jump(&self, last: &StampedPose, next: &StampedPose) -> Option<StopCause> {
        let dt = next.t - last.t;
        let (a, b) = (&last.world_from_rig, &next.world_from_rig);
        let translation_m = f64::from((b.translation.vector - a.translation.vector).xy().norm());
        let yaw_rad = f64::from(wrap_angle(yaw_of(&b.rotation) - yaw_of(&a.rotation))).abs();
        let too_far = translation_m > self.config.max_pose_speed * dt + POSE_JUMP_MARGIN_M;
        let too_fast = yaw_rad > self.config.max_pose_yaw_rate * dt + POSE_JUMP_MARGIN_RAD;
        (too_far || too_fast).then_some(StopCause::PoseJump { translation_m, yaw_rad, dt_s: dt })
    }

    /// After an odometry jump: everything placed in the old odometry frame goes.
    fn relocalise(&mut self) {
        self.poses.clear();
        self.waiting_frames.clear();
        self.buffer.clear();
        self.memory.clear();
        self.reset_plan();
    }

    /// Takes the events in; returns the jump the odometry made, if it made one.
    fn ingest(&mut self, now: f64, events: Vec<SensorEvent>) -> Option<StopCause> {
        let mut jumped = None;
        for event in events {
            match event {
                SensorEvent::Pose(p) => {
                    let iso = &p.world_from_rig;
                    let finite = p.t.is_finite()
                        && iso
                            .translation
                            .vector
                            .iter()
                            .chain(iso.rotation.coords.iter())
                            .all(|v| v.is_finite());
                    // A non-finite pose is dropped; the stale check notices if nothing good follows.
                    if !finite || self.poses.back().is_some_and(|last| p.t <= last.t) {
                        continue;
                    }
                    // The operator may move the robot (a reset after a takeover): that is motion
                    // the odometry really saw, not a jump.
                    let jump =
                        if self.overridden { None } else { self.poses.back().and_then(|l| self.jump(l, &p)) };
                    if let Some(cause) = jump {
                        self.relocalise();
                        jumped = Some(cause);
                    }
                    self.poses.push_back(p);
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
                    if depth_coverage(&f) < self.config.min_depth_fraction {
                        continue;
                    }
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
        // with the newest pose once it is 0.1 s old and that pose is at most 0.1 s older than it
        // (a frame seen while the odometry stalls would be misplaced: it only updates the latest
        // frame).
        let Some(track) = self.track() else { return jumped };
        let newest = track.span().map_or(f64::NEG_INFINITY, |s| s.1);
        while let Some(frame) = self.waiting_frames.front() {
            let pose = if frame.stamp() <= newest {
                track.at(frame.stamp()).or_else(|| track.poses().first().map(|p| p.world_from_rig))
            } else if frame.stamp() < now - 0.1 {
                track.poses().last().filter(|p| frame.stamp() - p.t <= 0.1 + 1e-9).map(|p| p.world_from_rig)
            } else {
                break;
            };
            let Some(frame) = self.waiting_frames.pop_front() else { break };
            let frame = Arc::new(frame);
            if let Some(pose) = pose {
                // A frame the buffer refuses (a non-finite pose) is dropped; the stale check
                // notices if nothing good follows.
                self.buffer.push(Arc::clone(&frame), &pose, &self.mount).ok();
            }
            self.latest_frame = Some(frame);
        }
        jumped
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

    /// A prediction's outcome: it reaches the controller at the time the plan timing gives, or
    /// on this tick when that time has passed (the worker came back later). One the stack no
    /// longer waits for is dropped.
    fn receive(&mut self, done: Done) {
        self.job_times.add(&done.stages);
        if let Some(pending) = self.pending.as_mut().filter(|p| p.id == done.id && p.arrived.is_none()) {
            if let Some(vm) = done.vm {
                self.vm = vm;
            }
            if let Some(memory) = done.memory {
                self.memory = memory;
            }
            let arrival = self.timing.arrival(pending.observed_at, done.compute_s);
            pending.arrived = Some((arrival, done.outcome));
        }
    }

    /// Starts a prediction at `now` unless the worker is still busy (then `Ok(false)`).
    fn start_prediction(&mut self, now: f64, world_from_rig: &Isometry3) -> Result<bool, StopCause> {
        if !self.runner.ready() {
            return Ok(false);
        }
        let track = self.track().ok_or(StopCause::NoPose)?;
        let world_from_ego = EgocentricFrame::of_rig(world_from_rig).world_from_ego;
        let id = self.next_job;
        self.next_job += 1;
        self.pending = Some(Pending { id, observed_at: now, world_from_ego, arrived: None });
        let job = Job {
            id,
            observed_at: now,
            world_from_rig: *world_from_rig,
            world_from_ego,
            past: self.past(&track, now, world_from_rig),
            keyframes: self.buffer.clone(),
            latest_frame: self.latest_frame.clone(),
            vm_config: self.config.vm,
            rhc: self.config.rhc,
            memory: self.config.rhc.ground_contact.filter(|g| g.pane_memory).map(|_| self.memory.clone()),
        };
        let done = match &mut self.runner {
            Runner::Inline(predictor) => Some(run_job(predictor.as_mut(), job)),
            Runner::Worker(worker) => worker.start(job),
        };
        if let Some(done) = done {
            self.receive(done);
        }
        Ok(true)
    }

    /// One control step at `now` with what the robot sensed since the last one. Each safe stop
    /// is logged (`tracing` at `info`, target `egonav_stack`) when it begins or its cause
    /// changes, with the cause, and so is the resumption, with how long the robot stood.
    pub fn tick(&mut self, now: f64, events: Vec<SensorEvent>) -> Tick {
        let tick = self.decide(now, events);
        match (&tick.stop, self.stopped) {
            (Some(cause), None) => {
                tracing::info!(t = now, cause = cause.name(), "safe stop: {cause}");
                self.stopped = Some((cause.name(), now));
            }
            (Some(cause), Some((name, since))) if cause.name() != name => {
                tracing::info!(
                    t = now,
                    cause = cause.name(),
                    stopped_for_s = now - since,
                    "safe stop: {cause}"
                );
                self.stopped = Some((cause.name(), since));
            }
            (None, Some((name, since))) => {
                tracing::info!(t = now, after = name, stopped_for_s = now - since, "moving again");
                self.stopped = None;
            }
            _ => {}
        }
        tick
    }

    fn decide(&mut self, now: f64, events: Vec<SensorEvent>) -> Tick {
        self.started_at.get_or_insert(now);
        let jumped = self.ingest(now, events);
        for done in self.runner.collect() {
            self.receive(done);
        }
        let mut tick = Tick {
            command: VelocityCommand::STOP,
            stop: None,
            selection: None,
            started_prediction: false,
            delivered_batch: None,
            batch: None,
            guard_scale: None,
        };
        let stop = |mut tick: Tick, cause: StopCause| {
            tick.stop = Some(cause);
            tick.command = VelocityCommand::STOP;
            tick
        };
        if self.overridden {
            return stop(tick, StopCause::OperatorOverride);
        }
        if let Some(cause) = jumped {
            return stop(tick, cause);
        }
        let Some(newest_pose) = self.poses.back().copied() else {
            return stop(tick, StopCause::NoPose);
        };
        let world_from_rig = newest_pose.world_from_rig;
        let since = self.last_frame_at.or(self.started_at).unwrap_or(now);
        if now - since > self.config.stale_after_s {
            self.reset_plan();
            return stop(tick, StopCause::StaleSensors { last_frame: self.last_frame_at });
        }
        if self.last_frame_at.is_none() {
            return stop(tick, StopCause::StaleSensors { last_frame: None });
        }
        if now - newest_pose.t > self.config.stale_after_s {
            self.reset_plan();
            return stop(tick, StopCause::StalePose { last_pose: newest_pose.t });
        }
        if self.pending.is_none() {
            match self.start_prediction(now, &world_from_rig) {
                Ok(started) => tick.started_prediction = started,
                Err(cause) => return stop(tick, cause),
            }
        }
        if let Some(pending) = self.pending.take_if(|p| p.arrived.as_ref().is_some_and(|(at, _)| *at <= now))
            && let Some((_, outcome)) = pending.arrived
        {
            tick.delivered_batch = Some(pending.observed_at);
            self.plan_observed_at = Some(pending.observed_at);
            match outcome {
                Ok(Predicted { candidates, assessment, guard_index }) => {
                    if let Some(index) = guard_index {
                        self.guard_index = Some((pending.world_from_ego, index));
                    }
                    let batch = PredictionBatch {
                        observed_at: pending.observed_at,
                        world_from_ego: pending.world_from_ego,
                        candidates: &candidates,
                    };
                    let decided = self.rhc.on_assessed(&batch, assessment, now);
                    tick.batch = Some(Arc::new(DeliveredBatch {
                        observed_at: pending.observed_at,
                        world_from_ego: pending.world_from_ego,
                        candidates,
                    }));
                    match decided {
                        Ok(selection) => tick.selection = Some(selection),
                        Err(reason) => return stop(tick, StopCause::Controller(reason)),
                    }
                }
                Err(cause) => {
                    self.rhc.reset();
                    return stop(tick, cause);
                }
            }
        }
        if let Some(observed_at) = self.plan_observed_at
            && self.rhc.plan().is_some()
            && now - observed_at > self.config.plan_stale_after_s
        {
            // The prediction in flight stays: it is what the robot waits for.
            self.rhc.reset();
            return stop(tick, StopCause::StalePlan { observed_at });
        }
        match self.rhc.command(now, &world_from_rig) {
            Ok(command) => tick.command = command,
            Err(reason) => return stop(tick, StopCause::Controller(reason)),
        }
        if let Some((world_from_ego, index)) = &self.guard_index {
            let g = guard(tick.command, &world_from_rig, index, world_from_ego, &self.config.rhc.guard);
            if g.scale < 1.0 {
                tick.command = g.command;
                tick.guard_scale = Some(g.scale);
            }
        }
        tick
    }
}

/// Runs the stack against `robot` and `clock` at the control rate until `until` (clock time),
/// calling `observe` after every tick with the stack as it left the tick (its visual memory, for
/// recordings); returns the number of ticks.
pub fn run(
    stack: &mut Stack,
    robot: &mut dyn Robot,
    clock: &mut dyn Clock,
    until: f64,
    observe: &mut dyn FnMut(f64, &Tick, &Stack),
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
        observe(now, &tick, stack);
        ticks += 1;
        clock.wait_until(start + ticks as f64 * period)?;
    }
    Ok(ticks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_capacity_message_names_the_limit() {
        assert_eq!(BUFFER_CAPACITY_RANGE, format!("1 to {MAX_BUFFER_CAPACITY} keyframes"));
        let c = StackConfig { buffer_capacity: MAX_BUFFER_CAPACITY + 1, ..StackConfig::default() };
        let e = c.validate().unwrap_err().to_string();
        assert_eq!(e, "stack.buffer_capacity = 129: expected 1 to 128 keyframes");
        let c = StackConfig { buffer_capacity: MAX_BUFFER_CAPACITY, ..StackConfig::default() };
        c.validate().unwrap();
    }

    /// The collision horizon must reach as far as a plan is followed: 2.1 s with the defaults
    /// (a plan 1.5 s old, looked 0.6 s ahead into); the shipped 3 s and the paper's 5 s pass.
    #[test]
    fn a_collision_horizon_shorter_than_a_followed_plan_is_refused() {
        let with = |collision_steps, plan_stale_after_s| StackConfig {
            rhc: RhcParams { collision_steps, ..RhcParams::default() },
            plan_stale_after_s,
            ..StackConfig::default()
        };
        StackConfig::default().validate().unwrap();
        StackConfig { rhc: RhcParams::paper(), ..StackConfig::default() }.validate().unwrap();
        with(42, 1.5).validate().unwrap();
        let e = with(41, 1.5).validate().unwrap_err().to_string();
        assert!(
            e.starts_with("stack.rhc.collision_steps = 41 (2.05 s, with plan_stale_after_s = 1.5"),
            "{e}"
        );
        assert!(with(60, 3.0).validate().is_err(), "a 3 s horizon for a plan followed 3.6 s");
        with(100, 3.0).validate().unwrap();
        let e = with(0, 1.5).validate().unwrap_err().to_string();
        assert!(e.contains("rhc.collision_steps = 0"), "{e}");
    }

    /// The clustered step must be one of the 100 future steps.
    #[test]
    fn a_cluster_step_past_the_horizon_is_refused() {
        let with = |cluster_step| StackConfig {
            rhc: RhcParams { cluster_step, ..RhcParams::default() },
            ..StackConfig::default()
        };
        with(99).validate().unwrap();
        let e = with(100).validate().unwrap_err().to_string();
        assert!(e.contains("rhc.cluster_step = 100") && e.contains("0 to 99"), "{e}");
    }

    /// `carve_free_space` over a base that carves and one that does not; the margins checked.
    #[test]
    fn the_carving_key_maps_to_one_panorama() {
        let paper = StackConfig::default().vm;
        assert_eq!(paper.carving, None, "the shipped stack's panorama is the paper's");
        let ours = VmConfig { carving: Some(Carving::DEFAULT), ..paper };
        assert_eq!(free_space_carving(paper, None), paper);
        assert_eq!(free_space_carving(ours, None), ours);
        assert_eq!(free_space_carving(ours, Some(false)), paper);
        assert_eq!(free_space_carving(paper, Some(true)), ours);
        let wider = VmConfig { carving: Some(Carving { margin_m: 0.3, margin_fraction: 0.1 }), ..ours };
        assert_eq!(free_space_carving(wider, Some(true)), wider, "true keeps the base's margins");
        let bad = StackConfig {
            vm: VmConfig { carving: Some(Carving { margin_m: -1.0, margin_fraction: 0.0 }), ..ours },
            ..StackConfig::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("vm.carving"));
    }

    /// Each combination of the three keys, over each kind of base.
    #[test]
    fn the_keyframe_keys_map_to_one_policy() {
        let every = KeyframePolicy::EveryFrame;
        let default = KeyframePolicy::Travel { metres: KEYFRAME_TRAVEL_M, radians: KEYFRAME_TURN_RAD };
        let tuned = KeyframePolicy::Travel { metres: 0.5, radians: 0.2 };
        let by_place = Some(KeyframeChoice::ByPlace);
        let policy = |base, choice, m, r| keyframe_policy(base, choice, m, r).unwrap();
        // Nothing given keeps the base.
        assert_eq!(policy(every, None, None, None), every);
        assert_eq!(policy(tuned, None, None, None), tuned);
        // "every" over anything.
        assert_eq!(policy(tuned, Some(KeyframeChoice::Every), None, None), every);
        // "by-place" over every frame takes the default's distances, over a policy by place its own.
        assert_eq!(policy(every, by_place, None, None), default);
        assert_eq!(policy(tuned, by_place, None, None), tuned);
        assert_eq!(
            policy(tuned, by_place, None, Some(0.4)),
            KeyframePolicy::Travel { metres: 0.5, radians: 0.4 }
        );
        // A distance alone asks for keyframes by place.
        assert_eq!(
            policy(every, None, Some(0.6), None),
            KeyframePolicy::Travel { metres: 0.6, radians: KEYFRAME_TURN_RAD }
        );
        // A distance with "every" would be ignored: refused, naming the key.
        let e = keyframe_policy(default, Some(KeyframeChoice::Every), None, Some(0.2)).unwrap_err();
        assert!(
            matches!(e, StackError::Config { field: "stack.keyframe_turn_rad", ref value, .. } if value == "0.2"),
            "{e}"
        );
    }
}
