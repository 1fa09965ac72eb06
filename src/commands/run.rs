//! `egonav run`: one closed-loop bench episode — the stack driving the simulated G1 through a
//! scene in lockstep. Until the shipped model and the safety operator land, the predictor is the
//! constant-velocity baseline and the run reports contacts instead of scored interventions.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::rc::Rc;

use egonav_core::VelocityCommand;
use egonav_sim::scene::Scene;
use egonav_sim::sequence::{SequenceConfig, Simulation};
use egonav_stack::{
    Clock, ConstantVelocity, LatencyModel, Robot, RobotError, SensorEvent, Stack, StackConfig, StopCause, run,
};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scene file.
    scene: PathBuf,
    /// Seed (scene, sensor noise, predictor).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episode length, simulated seconds.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Modelled prediction latency (lockstep: plans arrive this long after their observation), s.
    #[arg(long, default_value_t = 0.5)]
    latency: f64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// The bench side of the seam: the simulation, the last command, and what the sensors produced
/// since the stack last polled.
struct Bench {
    sim: Simulation,
    command: VelocityCommand,
    outbox: Vec<SensorEvent>,
    distance_m: f64,
    last_xy: [f32; 2],
    contact_ticks: u64,
    contacts: BTreeMap<String, u64>,
}

impl Bench {
    fn sense(&mut self) -> Result<(), RobotError> {
        let obs = self.sim.observe().map_err(|e| RobotError(e.to_string()))?;
        let p = obs.pose.world_from_rig.translation;
        self.distance_m +=
            f64::from(((p.x - self.last_xy[0]).powi(2) + (p.y - self.last_xy[1]).powi(2)).sqrt());
        self.last_xy = [p.x, p.y];
        // The stack sees what a real robot has: T265-like odometry, not the ground truth.
        self.outbox.push(SensorEvent::Pose(obs.odometry));
        self.outbox.push(SensorEvent::Frame(obs.frame));
        Ok(())
    }
}

struct BenchRobot(Rc<RefCell<Bench>>);
struct BenchClock(Rc<RefCell<Bench>>);

impl Robot for BenchRobot {
    fn poll(&mut self) -> Result<Vec<SensorEvent>, RobotError> {
        Ok(std::mem::take(&mut self.0.borrow_mut().outbox))
    }
    fn send(&mut self, command: VelocityCommand) -> Result<(), RobotError> {
        self.0.borrow_mut().command = command;
        Ok(())
    }
    fn camera_mount(&self) -> egonav_core::CameraMount {
        self.0.borrow().sim.mount()
    }
}

impl Clock for BenchClock {
    fn now(&self) -> f64 {
        self.0.borrow().sim.world.time()
    }
    fn wait_until(&mut self, t: f64) -> Result<(), RobotError> {
        let mut bench = self.0.borrow_mut();
        while bench.sim.world.time() < t - 1e-9 {
            let command = bench.command;
            bench.sim.advance(|_| command);
            let touching = bench.sim.world.contacts().to_vec();
            if !touching.is_empty() {
                bench.contact_ticks += 1;
                for c in touching {
                    let what = if c.glass { "glass".to_string() } else { c.class.name().to_string() };
                    *bench.contacts.entry(what).or_default() += 1;
                }
            }
            bench.sense()?;
        }
        Ok(())
    }
}

#[derive(Debug, serde::Serialize)]
struct Summary {
    scene: String,
    seed: u64,
    predictor: &'static str,
    seconds: f64,
    distance_m: f64,
    ticks: u64,
    moving_ticks: u64,
    batches: u64,
    stops: BTreeMap<String, u64>,
    contact_ticks: u64,
    contacts: BTreeMap<String, u64>,
}

fn cause_name(cause: &StopCause) -> String {
    match cause {
        StopCause::StaleSensors { .. } => "stale_sensors".into(),
        StopCause::NoPose => "no_pose".into(),
        StopCause::Controller(reason) => match reason {
            egonav_rhc::StopReason::EmptyBatch => "empty_batch".into(),
            egonav_rhc::StopReason::NonFinitePrediction { .. } => "non_finite_prediction".into(),
            egonav_rhc::StopReason::NoCollisionFreeCandidate { .. } => "no_collision_free_candidate".into(),
            egonav_rhc::StopReason::NoPlan => "no_plan".into(),
            egonav_rhc::StopReason::PlanExhausted { .. } => "plan_exhausted".into(),
        },
        StopCause::Predictor(_) => "predictor_failed".into(),
        StopCause::Vm(_) => "vm_failed".into(),
    }
}

pub fn run_episode(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds > 0.0,
        "--seconds {} must be positive",
        args.seconds
    );
    anyhow::ensure!(
        args.latency.is_finite() && args.latency >= 0.0,
        "--latency {} must be >= 0",
        args.latency
    );
    let scene = Scene::load(&args.scene, args.seed)?;
    let name = scene.name.clone();
    let sim = Simulation::new(scene, args.seed, &SequenceConfig::default())?;
    let mount = sim.mount();
    let start = sim.world.robot_planar();
    let bench = Rc::new(RefCell::new(Bench {
        sim,
        command: VelocityCommand::STOP,
        outbox: Vec::new(),
        distance_m: 0.0,
        last_xy: [start[0], start[1]],
        contact_ticks: 0,
        contacts: BTreeMap::new(),
    }));
    bench.borrow_mut().sense().map_err(|e| anyhow::anyhow!("{e}"))?;
    let predictor = ConstantVelocity::new(args.seed);
    let mut stack = Stack::new(
        StackConfig::default(),
        mount,
        Box::new(predictor),
        Box::new(LatencyModel::Fixed { seconds: args.latency }),
    )?;
    let (mut moving, mut batches) = (0u64, 0u64);
    let mut stops: BTreeMap<String, u64> = BTreeMap::new();
    let ticks = run(
        &mut stack,
        &mut BenchRobot(bench.clone()),
        &mut BenchClock(bench.clone()),
        args.seconds,
        &mut |_, tick| {
            moving += u64::from(tick.stop.is_none());
            batches += u64::from(tick.selection.is_some());
            if let Some(cause) = &tick.stop {
                *stops.entry(cause_name(cause)).or_default() += 1;
            }
        },
    )?;
    let b = bench.borrow();
    let summary = Summary {
        scene: name,
        seed: args.seed,
        predictor: "constant-velocity",
        seconds: b.sim.world.time(),
        distance_m: b.distance_m,
        ticks,
        moving_ticks: moving,
        batches,
        stops,
        contact_ticks: b.contact_ticks,
        contacts: b.contacts.clone(),
    };
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!(
            "episode     {} (seed {}), {:.1} s, predictor {}",
            summary.scene, summary.seed, summary.seconds, summary.predictor
        );
        println!(
            "walked      {:.2} m; moving {} of {} ticks; {} batches",
            summary.distance_m, moving, ticks, batches
        );
        println!("stops       {:?}", summary.stops);
        println!("contacts    {} ticks {:?}", summary.contact_ticks, summary.contacts);
    }
    Ok(())
}
