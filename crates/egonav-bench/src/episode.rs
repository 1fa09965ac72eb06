//! One episode: a scenario's world, the stack driving the simulated G1 through the `Robot` and
//! `Clock` seam, the safety operator watching every physics step, and the episode's score.
//!
//! The scenario's faults are injected at the seams: the robot adapter (frames, odometry, people
//! and doors of the world), the predictor (wrapped by `FaultyPredictor`) and the plan timing
//! (`FaultyTiming`); every tick is recorded for the fault measurement. Without faults nothing is
//! touched, so such episodes run as they always did.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;
use std::time::{Duration, Instant};

use egonav_core::math::Real;
use egonav_core::{CameraMount, RgbdFrame, Trajectory, VelocityCommand};
use egonav_score::{Category, EpisodeScore, Takeover};
use egonav_sim::sequence::{SequenceConfig, Simulation};
use egonav_sim::world::RobotBackend;
use egonav_sim::world::World;
use egonav_stack::{
    Clock, PredictionInput, Predictor, PredictorError, Robot, RobotError, SensorEvent, Stack, StackConfig,
    Tick,
};
use serde::{Deserialize, Serialize};

use crate::attribution::{Analyst, Attribution, PlanStats};
use crate::faults::inject::{FaultRuntime, FaultyPredictor, FaultyTiming, Thresholds};
use crate::faults::{FaultEvent, measure};
use crate::operator::{OperatorAction, SafetyOperator};
use crate::scenario::Scenario;
use crate::{BenchError, Result};

/// Makes the predictor of an episode. The bench knows no model: the binary supplies this.
pub trait PredictorFactory: Sync {
    /// A predictor for `scenario`'s stack settings, seeded with `seed`.
    fn predictor(&self, scenario: &Scenario, seed: u64) -> std::result::Result<Box<dyn Predictor>, String>;
}

/// A factory that builds only the constant-velocity baseline (tests, and builds without a model).
#[derive(Clone, Copy, Debug, Default)]
pub struct BaselineFactory;

impl PredictorFactory for BaselineFactory {
    fn predictor(&self, scenario: &Scenario, seed: u64) -> std::result::Result<Box<dyn Predictor>, String> {
        match scenario.stack.predictor {
            crate::PredictorKind::ConstantVelocity => {
                let mut p = egonav_stack::ConstantVelocity::new(seed);
                if let Some(n) = scenario.stack.samples {
                    p.samples = n;
                }
                Ok(Box::new(p))
            }
            crate::PredictorKind::Model => Err("this build has no learned predictor".into()),
        }
    }
}

/// Watches an episode as it runs (recordings, viewers): it sees everything and changes nothing.
/// The bench calls it in simulated-time order; every method but [`EpisodeObserver::finish`]
/// defaults to doing nothing.
pub trait EpisodeObserver {
    /// Once, before the first tick: the scenario and its world as generated.
    fn start(&mut self, _scenario: &Scenario, _world: &World) {}
    /// After every 20 Hz step of the world (the physics with the operator in the loop).
    fn world(&mut self, _world: &World) {}
    /// Every camera frame sent to the stack (after the faults did their part).
    fn frame(&mut self, _frame: &RgbdFrame) {}
    /// After every control tick: the stack's decision, and the stack as it left the tick.
    fn tick(&mut self, _now: f64, _tick: &Tick, _stack: &Stack) {}
    /// A takeover by the safety operator, as it begins.
    fn takeover(&mut self, _takeover: &Takeover) {}
    /// After the last tick, with the episode's result. An error (a recording that could not be
    /// written) fails the episode.
    fn finish(&mut self, result: &EpisodeResult) -> std::result::Result<(), String>;
}

impl<O: EpisodeObserver + ?Sized> EpisodeObserver for &mut O {
    fn start(&mut self, scenario: &Scenario, world: &World) {
        (**self).start(scenario, world);
    }
    fn world(&mut self, world: &World) {
        (**self).world(world);
    }
    fn frame(&mut self, frame: &RgbdFrame) {
        (**self).frame(frame);
    }
    fn tick(&mut self, now: f64, tick: &Tick, stack: &Stack) {
        (**self).tick(now, tick, stack);
    }
    fn takeover(&mut self, takeover: &Takeover) {
        (**self).takeover(takeover);
    }
    fn finish(&mut self, result: &EpisodeResult) -> std::result::Result<(), String> {
        (**self).finish(result)
    }
}

/// The observer of an episode that nobody watches.
#[derive(Clone, Copy, Debug, Default)]
pub struct Unobserved;

impl EpisodeObserver for Unobserved {
    fn finish(&mut self, _result: &EpisodeResult) -> std::result::Result<(), String> {
        Ok(())
    }
}

/// Makes the observer of each episode of a suite (one recording per episode).
pub trait ObserverFactory: Sync {
    /// The observer of episode `id`.
    fn observer(&self, id: &EpisodeId) -> std::result::Result<Box<dyn EpisodeObserver>, String>;
}

impl ObserverFactory for Unobserved {
    fn observer(&self, _id: &EpisodeId) -> std::result::Result<Box<dyn EpisodeObserver>, String> {
        Ok(Box::new(Unobserved))
    }
}

/// Which episode of a suite: the scenario, its seed and the repeat.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeId {
    /// Position in the suite's episode list.
    pub index: usize,
    /// Scenario name.
    pub scenario: String,
    /// Scene layout seed.
    pub seed: u64,
    /// Repeat number (feeds sensor, pedestrian, latency and predictor streams).
    pub repeat: u32,
}

impl EpisodeId {
    /// The seed of one of the episode's own streams.
    pub fn stream_seed(&self, stream: &str) -> u64 {
        egonav_core::hash::fnv1a(
            format!("{}/seed{}/repeat{}/{stream}", self.scenario, self.seed, self.repeat).as_bytes(),
        )
    }

    /// `name/seed/repeat`, for logs and test names.
    pub fn label(&self) -> String {
        format!("{}/seed{}/repeat{}", self.scenario, self.seed, self.repeat)
    }

    /// Its map's file relative to the report's folder: `maps/NAME-seedS-repeatR.png`.
    pub fn map_file(&self) -> String {
        format!("maps/{}.png", self.label().replace('/', "-"))
    }
}

/// What happened in one episode. Contains nothing machine-dependent: the same scenario, seed and
/// repeat give the same result bit for bit (in lockstep mode).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeResult {
    /// Which episode.
    pub id: EpisodeId,
    /// The predictor's name.
    pub predictor: String,
    /// What moved the robot's body (absent for the kinematic baseline, so older reports and
    /// theirs read alike).
    #[serde(default, skip_serializing_if = "RobotBackend::is_kinematic")]
    pub backend: RobotBackend,
    /// Duration, distance and takeovers (with time, cause, what was hit, where).
    pub score: EpisodeScore,
    /// Control ticks.
    pub ticks: u64,
    /// Prediction batches delivered to the controller.
    pub batches: u64,
    /// Ticks the stack itself commanded a stop, by cause.
    pub stops: BTreeMap<String, u64>,
    /// Ticks the guard cut the command's translation: `held` to none, `slowed` to part of it
    /// (absent with the guard off).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub guarded: BTreeMap<String, u64>,
    /// The robot's ground-truth path, `(t, x, y)` every second.
    pub path: Vec<[f64; 3]>,
    /// The injected faults and how the stack took them (absent without faults, so reports of
    /// suites without faults keep their old form).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultEvent>,
    /// Why each takeover happened, in the order of `score.takeovers` (absent for served episodes,
    /// whose stack the bench does not see).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub attributions: Vec<Attribution>,
    /// The delivered batches and the executed plans by ground truth.
    #[serde(default)]
    pub plans: PlanStats,
    /// The controller's choice every [`RIBBON_EVERY_S`], for the episode map (kept out of
    /// `report.json`: figures only).
    #[serde(skip)]
    pub ribbons: Vec<Ribbon>,
    /// The panes of the stack's obstacle memory at the end, from above
    /// (`egonav_vm::ObstacleMemory`, one point per 5 cm cell, in the stack's odometry frame, which
    /// drifts from the scene's), for the episode map (kept out of `report.json`).
    #[serde(skip)]
    pub panes: Vec<[f32; 2]>,
}

impl EpisodeResult {
    /// An episode of this id, predictor and score with nothing else recorded (no ticks, stops,
    /// path, faults, attributions or plans): for results scored elsewhere, and for tests, which
    /// fill in what they need with `..EpisodeResult::scored(…)`.
    pub fn scored(id: EpisodeId, predictor: impl Into<String>, score: EpisodeScore) -> Self {
        Self {
            id,
            predictor: predictor.into(),
            backend: RobotBackend::Kinematic,
            score,
            ticks: 0,
            batches: 0,
            stops: BTreeMap::new(),
            guarded: BTreeMap::new(),
            path: Vec::new(),
            faults: Vec::new(),
            attributions: Vec::new(),
            plans: PlanStats::default(),
            ribbons: Vec::new(),
            panes: Vec::new(),
        }
    }
}

/// How often the episode keeps a [`Ribbon`], simulated s.
pub const RIBBON_EVERY_S: f64 = 5.0;
/// Every how many future steps a ribbon keeps a point (100 steps at 20 Hz: every 0.5 s).
pub const RIBBON_STRIDE: usize = 10;

/// One batch of candidate futures as the controller took it: each candidate's ground-plane path
/// in the world (its first point, then every [`RIBBON_STRIDE`] steps), its cluster when it was
/// collision-free (`None`: dropped as colliding) and the candidate executed (none when the
/// controller had no command from the batch, e.g. every candidate collided).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Ribbon {
    /// Observation time of the batch, s.
    pub t: f64,
    /// World `(x, y)` points of each candidate.
    pub candidates: Vec<Vec<[f32; 2]>>,
    /// Cluster of each candidate, `None` when it collided.
    pub cluster: Vec<Option<usize>>,
    /// The executed candidate (the winning cluster's medoid).
    pub chosen: Option<usize>,
}

impl Ribbon {
    /// The ribbon of a delivered batch and the controller's selection of it, if it made one.
    pub fn new(batch: &egonav_stack::DeliveredBatch, selection: Option<&egonav_rhc::Selection>) -> Self {
        let candidates = batch
            .candidates
            .iter()
            .map(|c| {
                c.positions()
                    .enumerate()
                    .filter(|(i, _)| i % RIBBON_STRIDE == 0 || *i + 1 == c.steps())
                    .map(|(_, p)| {
                        let w = batch.world_from_ego.transform_point(&p);
                        [w.x, w.y]
                    })
                    .collect()
            })
            .collect();
        let n = batch.candidates.len();
        let cluster = selection.map_or_else(|| vec![None; n], |s| s.candidate_clusters(n));
        Self { t: batch.observed_at, candidates, cluster, chosen: selection.map(|s| s.chosen_candidate) }
    }
}

/// Wall-clock figures of one episode (kept out of reports: they depend on the machine).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeTiming {
    /// Wall time of the whole episode, s.
    pub wall_s: f64,
    /// Of which in the predictor, s.
    pub predictor_s: f64,
    /// Simulated seconds.
    pub sim_s: f64,
    /// Predictions made.
    pub predictions: u64,
    /// Of the prediction jobs (summed): building the visual memory and its obstacle index, s.
    #[serde(default)]
    pub vm_s: f64,
    /// The controller's assessment of the candidates (collision filter, clusters), s.
    #[serde(default)]
    pub assess_s: f64,
    /// Of the predictor's time, its encoders' (a learned model's VM VAE and video backbone), s.
    #[serde(default)]
    pub encoders_s: f64,
    /// And its sampler's (the UNet's denoising steps), s.
    #[serde(default)]
    pub sampler_s: f64,
}

impl EpisodeTiming {
    /// Simulated seconds per wall second.
    pub fn realtime_factor(&self) -> f64 {
        if self.wall_s > 0.0 { self.sim_s / self.wall_s } else { 0.0 }
    }
}

struct Bench<'o> {
    sim: Simulation,
    operator: SafetyOperator,
    command: VelocityCommand,
    outbox: Vec<SensorEvent>,
    distance_m: f64,
    last_xy: [Real; 2],
    path: Vec<[f64; 3]>,
    faults: Rc<RefCell<FaultRuntime>>,
    observer: Box<dyn EpisodeObserver + 'o>,
    /// Attributes every takeover (episodes whose stack runs here).
    analyst: Option<Analyst>,
}

impl Bench<'_> {
    fn sense(&mut self) -> std::result::Result<(), RobotError> {
        let obs = self.sim.observe().map_err(|e| RobotError::Failed(e.to_string()))?;
        // The stack sees what a real robot has: T265-like odometry, not the ground truth, after
        // whatever the faults do to it.
        let t = self.sim.world.time();
        let (pose, frames) = self.faults.borrow_mut().on_sense(t, obs.odometry, obs.frame);
        for frame in &frames {
            self.observer.frame(frame);
        }
        self.outbox.extend(pose.map(SensorEvent::Pose));
        self.outbox.extend(frames.into_iter().map(SensorEvent::Frame));
        Ok(())
    }

    /// One 20 Hz tick of the world: physics steps with the operator in the loop, then what the
    /// operator decided, then the sensors.
    fn advance(&mut self) -> std::result::Result<(), RobotError> {
        self.faults.borrow_mut().on_world(&mut self.sim.world);
        let Self { sim, operator, command, .. } = self;
        let stack_command = *command;
        sim.advance(|world| operator.on_step(world, stack_command));
        let mut moved_by_operator = false;
        for action in self.operator.take_actions() {
            match action {
                OperatorAction::TakeOver { reset: [x, y, yaw], hit } => {
                    if let Some(analyst) = &mut self.analyst
                        && let Some(takeover) = self.operator.takeovers().last()
                    {
                        let (t, cause) = (takeover.t, takeover.cause.clone());
                        let stage = analyst.on_takeover(&self.sim.world, t, &cause, hit);
                        self.operator.attribute_latest(stage);
                    }
                    if let Some(takeover) = self.operator.takeovers().last() {
                        self.observer.takeover(takeover);
                    }
                    self.sim.world.teleport_robot(x, y, yaw);
                    self.outbox.push(SensorEvent::OperatorOverride { active: true });
                    moved_by_operator = true;
                }
                OperatorAction::HandBack => self.outbox.push(SensorEvent::OperatorOverride { active: false }),
            }
        }
        let [x, y, _] = self.sim.world.robot_planar();
        if !moved_by_operator && !self.operator.holding() {
            self.distance_m += f64::from((x - self.last_xy[0]).hypot(y - self.last_xy[1]));
        }
        self.last_xy = [x, y];
        let t = self.sim.world.time();
        if self.path.last().is_none_or(|p| t - p[0] >= 1.0 - 1e-9) {
            self.path.push([t, f64::from(x), f64::from(y)]);
        }
        self.observer.world(&self.sim.world);
        self.sense()
    }
}

struct BenchRobot<'o>(Rc<RefCell<Bench<'o>>>);
struct BenchClock<'o>(Rc<RefCell<Bench<'o>>>);

impl Robot for BenchRobot<'_> {
    fn poll(&mut self) -> std::result::Result<Vec<SensorEvent>, RobotError> {
        Ok(std::mem::take(&mut self.0.borrow_mut().outbox))
    }
    fn send(&mut self, command: VelocityCommand) -> std::result::Result<(), RobotError> {
        self.0.borrow_mut().command = command;
        Ok(())
    }
    fn camera_mount(&self) -> CameraMount {
        self.0.borrow().sim.mount()
    }
}

impl Clock for BenchClock<'_> {
    fn now(&self) -> f64 {
        self.0.borrow().sim.world.time()
    }
    fn wait_until(&mut self, t: f64) -> std::result::Result<(), RobotError> {
        let mut bench = self.0.borrow_mut();
        while bench.sim.world.time() < t - 1e-9 {
            bench.advance()?;
        }
        Ok(())
    }
}

/// Counts the time spent in the wrapped predictor.
struct Timed {
    inner: Box<dyn Predictor>,
    spent: Rc<RefCell<(Duration, u64)>>,
}

impl Predictor for Timed {
    fn predict(
        &mut self,
        input: &PredictionInput<'_>,
    ) -> std::result::Result<Vec<Trajectory>, PredictorError> {
        let start = Instant::now();
        let out = self.inner.predict(input);
        let mut spent = self.spent.borrow_mut();
        spent.0 += start.elapsed();
        spent.1 += 1;
        out
    }
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn stage_seconds(&self) -> Vec<(&'static str, f64)> {
        self.inner.stage_seconds()
    }
}

/// The world's settings for a scenario's sensor switches and repeat.
pub fn sequence_config(scenario: &Scenario, repeat: u32) -> SequenceConfig {
    let mut cfg = SequenceConfig::default();
    cfg.world.episode = u64::from(repeat);
    cfg.camera.noise.enabled = scenario.sensors.depth_noise;
    cfg.odometry.enabled = scenario.sensors.odometry_drift;
    cfg.world.locomotion.noise = scenario.sensors.tracking_noise;
    cfg.world.locomotion.gait_motion = scenario.sensors.gait_motion;
    cfg.world.backend = scenario.robot.backend;
    cfg.world.heading_loop = scenario.robot.heading_loop;
    cfg
}

/// The stack's configuration with a scenario's overrides (checked when the scenario was read:
/// [`Scenario::from_value_in`]).
pub fn stack_config(scenario: &Scenario) -> Result<StackConfig> {
    scenario
        .stack
        .apply(StackConfig::default())
        .map_err(|e| crate::scenario::stack_error(&scenario.file, &scenario.stack, e))
}

/// The world, operator and fault runtime of an episode with `observer` watching (started), sensed
/// once at time 0; with `analyse`, the takeovers are attributed (the stack runs here).
fn new_bench<'o>(
    scenario: &Scenario,
    id: &EpisodeId,
    mut observer: Box<dyn EpisodeObserver + 'o>,
    analyse: bool,
) -> Result<(Bench<'o>, Rc<RefCell<FaultRuntime>>, StackConfig, CameraMount)> {
    let scene = scenario.scene(id.seed)?;
    let area = scenario.allowed_area.unwrap_or(scene.bounds);
    let start = scene.start;
    let sim = Simulation::new(scene, id.seed, &sequence_config(scenario, id.repeat))
        .map_err(|e| BenchError::Episode { episode: id.label(), message: e.to_string() })?;
    let mount = sim.mount();
    observer.start(scenario, &sim.world);
    let config = stack_config(scenario)?;
    let thresholds = Thresholds {
        stale_after_s: config.stale_after_s,
        plan_stale_after_s: config.plan_stale_after_s,
        min_depth_fraction: config.min_depth_fraction,
    };
    let faults = Rc::new(RefCell::new(FaultRuntime::new(
        scenario.faults.plan(scenario.duration_s, id),
        id,
        thresholds,
    )));
    let analyst = analyse.then(|| Analyst::new(&sim.world, &config.rhc));
    let mut bench = Bench {
        sim,
        operator: SafetyOperator::new(scenario.operator, area, start),
        command: VelocityCommand::STOP,
        outbox: Vec::new(),
        distance_m: 0.0,
        last_xy: [start[0], start[1]],
        path: vec![[0.0, f64::from(start[0]), f64::from(start[1])]],
        faults: faults.clone(),
        observer,
        analyst,
    };
    bench.sense().map_err(|e| BenchError::Episode { episode: id.label(), message: e.to_string() })?;
    Ok((bench, faults, config, mount))
}

/// What the stack's side of an episode reported, for its result.
struct StackSide {
    predictor: String,
    ticks: u64,
    batches: u64,
    stops: BTreeMap<String, u64>,
    guarded: BTreeMap<String, u64>,
    ribbons: Vec<Ribbon>,
    panes: Vec<[f32; 2]>,
}

/// The episode's result from the bench at its end.
fn episode_result(
    bench: Bench<'_>,
    faults: &RefCell<FaultRuntime>,
    scenario: &Scenario,
    id: EpisodeId,
    stack: StackSide,
) -> EpisodeResult {
    let duration_s = bench.sim.world.time();
    let mut takeovers = bench.operator.takeovers().to_vec();
    // A takeover still running at the end counts only up to the end.
    for t in &mut takeovers {
        t.duration_s = t.duration_s.min(duration_s - t.t).max(0.0);
    }
    let fault_events = measure::events(&faults.borrow(), &takeovers, duration_s);
    let (attributions, plans) = bench.analyst.map(Analyst::finish).unwrap_or_default();
    let category: Category = scenario.category;
    EpisodeResult {
        predictor: stack.predictor,
        backend: scenario.robot.backend,
        score: EpisodeScore { category, duration_s, distance_m: bench.distance_m, takeovers },
        ticks: stack.ticks,
        batches: stack.batches,
        stops: stack.stops,
        guarded: stack.guarded,
        path: bench.path,
        faults: fault_events,
        attributions,
        plans,
        ribbons: stack.ribbons,
        panes: stack.panes,
        id,
    }
}

/// An episode whose stack runs elsewhere (`egonav sim serve`: in another process, over DDS). The
/// caller steps the world one 20 Hz tick at a time with the command in force and forwards what
/// the robot sensed; the result is scored exactly as [`run_episode`] scores, but carries only the
/// bench's side: `ticks` counts world ticks, `batches` and `stops` are empty (the stack's own
/// counts stay with it) and there are no ribbons.
///
/// Scenarios with faults are refused: their measurement watches the stack's ticks, which a
/// served episode does not see.
pub struct ServedEpisode {
    bench: Bench<'static>,
    faults: Rc<RefCell<FaultRuntime>>,
    scenario: Scenario,
    id: EpisodeId,
    ticks: u64,
}

impl ServedEpisode {
    /// The world of `scenario`'s episode `id` at time 0, sensed once.
    pub fn new(scenario: &Scenario, id: EpisodeId) -> Result<Self> {
        if !scenario.faults.is_empty() {
            return Err(BenchError::Episode {
                episode: id.label(),
                message: "a served episode cannot measure faults (they watch the stack's ticks); \
                          remove the scenario's [faults] table"
                    .into(),
            });
        }
        let (bench, faults, _, _) = new_bench(scenario, &id, Box::new(Unobserved), false)?;
        Ok(Self { bench, faults, scenario: scenario.clone(), id, ticks: 0 })
    }

    /// Where the camera sits on the rig.
    pub fn mount(&self) -> CameraMount {
        self.bench.sim.mount()
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.bench.sim.world.time()
    }

    /// Whether the safety operator holds the robot now.
    pub fn operator_holding(&self) -> bool {
        self.bench.operator.holding()
    }

    /// What the robot sensed since the last call (odometry, frames, the operator's edges), in
    /// time order.
    pub fn take_events(&mut self) -> Vec<SensorEvent> {
        std::mem::take(&mut self.bench.outbox)
    }

    /// One 20 Hz tick of the world with `command` in force.
    pub fn step(&mut self, command: VelocityCommand) -> Result<()> {
        self.bench.command = command;
        self.ticks += 1;
        self.bench
            .advance()
            .map_err(|e| BenchError::Episode { episode: self.id.label(), message: e.to_string() })
    }

    /// The episode's result; `predictor` names what drove it.
    pub fn finish(self, predictor: &str) -> EpisodeResult {
        let stack = StackSide {
            predictor: predictor.to_string(),
            ticks: self.ticks,
            batches: 0,
            stops: BTreeMap::new(),
            guarded: BTreeMap::new(),
            ribbons: Vec::new(),
            panes: Vec::new(),
        };
        episode_result(self.bench, &self.faults, &self.scenario, self.id, stack)
    }
}

/// Runs one episode of `scenario` with layout seed `id.seed` and repeat `id.repeat`.
pub fn run_episode(
    scenario: &Scenario,
    id: EpisodeId,
    factory: &dyn PredictorFactory,
) -> Result<(EpisodeResult, EpisodeTiming)> {
    run_episode_observed(scenario, id, factory, &mut Unobserved)
}

/// [`run_episode`] with `observer` watching. The result does not depend on the observer.
pub fn run_episode_observed(
    scenario: &Scenario,
    id: EpisodeId,
    factory: &dyn PredictorFactory,
    observer: &mut dyn EpisodeObserver,
) -> Result<(EpisodeResult, EpisodeTiming)> {
    let wall = Instant::now();
    // Everything logged inside (the stack's stops, the operator's interventions) names the episode.
    let _span = tracing::info_span!("episode", id = %id.label()).entered();
    tracing::info!(duration_s = scenario.duration_s, "episode starts");
    let (bench, faults, config, mount) = new_bench(scenario, &id, Box::new(observer), true)?;
    let bench = Rc::new(RefCell::new(bench));
    let episode_error = |message: String| BenchError::Episode { episode: id.label(), message };
    let inner = factory.predictor(scenario, id.stream_seed("predictor")).map_err(episode_error)?;
    let predictor_name = inner.name().to_string();
    let spent = Rc::new(RefCell::new((Duration::ZERO, 0u64)));
    let predictor = Box::new(FaultyPredictor {
        inner: Box::new(Timed { inner, spent: spent.clone() }),
        faults: faults.clone(),
    });
    let timing = Box::new(FaultyTiming {
        inner: Box::new(scenario.latency_model(id.stream_seed("latency"))),
        faults: faults.clone(),
    });
    let mut stack = Stack::new(config, mount, predictor, timing).map_err(|e| episode_error(e.to_string()))?;
    let (mut batches, mut stops) = (0u64, BTreeMap::<String, u64>::new());
    let mut guarded = BTreeMap::<String, u64>::new();
    let (mut ribbons, mut next_ribbon) = (Vec::new(), 0.0);
    let ticks = egonav_stack::run(
        &mut stack,
        &mut BenchRobot(bench.clone()),
        &mut BenchClock(bench.clone()),
        scenario.duration_s,
        &mut |now, tick, stack| {
            {
                let mut b = bench.borrow_mut();
                let b = &mut *b;
                b.observer.tick(now, tick, stack);
                if let Some(analyst) = &mut b.analyst {
                    analyst.on_tick(now, tick, stack, &b.sim.world);
                }
            }
            batches += u64::from(tick.selection.is_some());
            // Every 5 s, and every batch the controller could not use (the map shows why).
            if let Some(batch) = &tick.batch
                && (now >= next_ribbon || tick.selection.is_none())
            {
                ribbons.push(Ribbon::new(batch, tick.selection.as_ref()));
                next_ribbon = now + RIBBON_EVERY_S;
            }
            if let Some(cause) = &tick.stop {
                *stops.entry(cause.name().to_string()).or_default() += 1;
            }
            if let Some(scale) = tick.guard_scale {
                *guarded.entry(if scale > 0.0 { "slowed" } else { "held" }.to_string()).or_default() += 1;
            }
            faults.borrow_mut().on_tick(now, tick);
        },
    )
    .map_err(|e| episode_error(e.to_string()))?;
    let (jobs, stages) = stack.job_times();
    let panes = stack.obstacle_memory().from_above();
    drop(stack);
    let mut bench =
        Rc::try_unwrap(bench).map_err(|_| episode_error("the bench is still borrowed".into()))?.into_inner();
    let duration_s = bench.sim.world.time();
    let mut observer = std::mem::replace(&mut bench.observer, Box::new(Unobserved));
    let stack_side = StackSide { predictor: predictor_name, ticks, batches, stops, guarded, ribbons, panes };
    let result = episode_result(bench, &faults, scenario, id, stack_side);
    observer
        .finish(&result)
        .map_err(|message| BenchError::Episode { episode: result.id.label(), message })?;
    tracing::info!(
        distance_m = result.score.distance_m,
        interventions = result.score.takeovers.len(),
        batches = result.batches,
        "episode ends"
    );
    let (spent, predictions) = *spent.borrow();
    let timing = EpisodeTiming {
        wall_s: wall.elapsed().as_secs_f64(),
        predictor_s: spent.as_secs_f64(),
        sim_s: duration_s,
        predictions,
        vm_s: jobs.vm_s,
        assess_s: jobs.assess_s,
        encoders_s: stages.iter().find(|(n, _)| *n == "encoders").map_or(0.0, |s| s.1),
        sampler_s: stages.iter().find(|(n, _)| *n == "sampler").map_or(0.0, |s| s.1),
    };
    Ok((result, timing))
}
