//! Where predictions run: inside the tick that starts them (lockstep, the bench), or on a worker
//! thread while the loop keeps ticking (concurrent, the robot).
//!
//! A prediction of the learned model takes 0.45–0.6 s on two cores. Run inside the tick, it holds
//! the loop that long: on the robot no command goes out, the watchdog commands zero, and the robot
//! stops every cycle. On the worker the loop goes on at the control rate, following the plan it
//! has, and takes the new batch on the first tick after it is back (or at its modelled arrival,
//! whichever is later).
//!
//! A job is everything between the observation and the controller's state: the visual memory
//! built from a snapshot of the keyframes, the obstacle index over it, the prediction, and the
//! controller's state-free assessment of the batch ([`egonav_rhc::assess`]: collision filter
//! and clustering). On the worker none of it holds the loop, whose tick is then only the
//! sensors' intake, the choice among the assessed clusters and the path follower.
//!
//! Invariants: at most one prediction is in flight on the worker; a result is matched to its job
//! by id, so one that comes back after the stack forgot its prediction (a takeover, a jump) is
//! dropped; a job that panics ends the worker and every later prediction fails with that
//! message, so the stack stops safely and says why.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::time::Instant;

use egonav_core::math::Isometry3;
use egonav_core::{RgbdFrame, Trajectory};
use egonav_rhc::{Assessment, RhcParams, StopReason, assess};
use egonav_vm::{FrameBuffer, ObstacleIndex, ObstacleMemory, VisualMemory, VmConfig, VmPointCloud};

use crate::{PredictionInput, Predictor, PredictorError, StopCause};

/// How a stack runs its predictions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Execution {
    /// On the loop's thread, inside the tick that starts it: the clock does not move while the
    /// predictor computes, so when a plan arrives is the [`PlanTiming`](crate::PlanTiming)'s
    /// decision alone and results do not depend on the machine. The bench's lockstep mode.
    Lockstep,
    /// On a worker thread while the loop keeps ticking: a plan arrives at its modelled arrival or
    /// on the first tick after the worker is done, whichever is later. The real robot.
    Concurrent,
}

/// One prediction's inputs, owned (they travel to the worker).
pub(crate) struct Job {
    pub id: u64,
    pub observed_at: f64,
    /// The rig's pose at the observation: the visual memory is built around it.
    pub world_from_rig: Isometry3,
    pub world_from_ego: Isometry3,
    pub past: Trajectory,
    /// A snapshot of the keyframe buffer (it shares the keyframes' points with the stack's).
    pub keyframes: FrameBuffer,
    pub latest_frame: Option<Arc<RgbdFrame>>,
    pub vm_config: VmConfig,
    /// The controller's parameters: the obstacle index's and the assessment's.
    pub rhc: RhcParams,
    /// The stack's obstacle memory, with ground contact's `pane_memory` on: the job's obstacle
    /// index holds its points, and the job hands it back updated.
    pub memory: Option<ObstacleMemory>,
}

/// A batch the predictor returned, with the controller's assessment of it.
pub(crate) struct Predicted {
    pub candidates: Vec<Trajectory>,
    pub assessment: Result<Assessment, StopReason>,
    /// With the guard on: the index it checks commands against until the next batch (points in
    /// the job's egocentric frame).
    pub guard_index: Option<Arc<ObstacleIndex>>,
}

/// One prediction's outcome.
pub(crate) struct Done {
    pub id: u64,
    /// The visual memory built for the job, unless building it failed (or the worker is gone).
    pub vm: Option<VisualMemory>,
    /// The job's obstacle memory, updated with its visual memory (as it came, when building
    /// failed).
    pub memory: Option<ObstacleMemory>,
    /// The batch, or why there is none (the visual memory, the predictor, the worker).
    pub outcome: Result<Predicted, StopCause>,
    /// Real time the whole job took, s.
    pub compute_s: f64,
    /// Where that time went.
    pub stages: JobTimes,
    /// The job panicked: the worker predicts nothing more.
    pub fatal: bool,
}

/// Where prediction jobs' time went, summed over jobs, s (wall clock, for `egonav bench loop`;
/// nothing the stack decides depends on it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JobTimes {
    /// Jobs.
    pub jobs: u64,
    /// Building the visual memory from the keyframes and the obstacle index over it.
    pub vm_s: f64,
    /// The predictor.
    pub predict_s: f64,
    /// The controller's assessment of the candidates (the collision filter, the clusters).
    pub assess_s: f64,
}

impl JobTimes {
    /// Adds another's.
    pub fn add(&mut self, other: &Self) {
        self.jobs += other.jobs;
        self.vm_s += other.vm_s;
        self.predict_s += other.predict_s;
        self.assess_s += other.assess_s;
    }
}

fn gone(id: u64, why: &str) -> Done {
    let failed = PredictorError::WorkerLost(format!("the prediction worker is gone ({why})"));
    Done {
        id,
        vm: None,
        memory: None,
        outcome: Err(StopCause::Predictor(failed)),
        compute_s: 0.0,
        stages: JobTimes::default(),
        fatal: true,
    }
}

/// Runs `job` with `predictor` and times it: the visual memory, the obstacle index, the
/// prediction and its assessment.
pub(crate) fn run_job(predictor: &mut dyn Predictor, mut job: Job) -> Done {
    let clock = Instant::now();
    let mut memory = job.memory.take();
    let built = VisualMemory::build(&job.keyframes, &job.world_from_rig, &job.vm_config).and_then(|vm| {
        let cloud = match (memory.as_mut(), job.rhc.ground_contact) {
            (Some(memory), Some(contact)) if contact.pane_memory => {
                let newest = if contact.obstacle_memory {
                    VisualMemory::newest_ranges(&job.keyframes, &job.world_from_rig, &job.vm_config)?
                } else {
                    None
                };
                memory.cloud(&vm, newest.as_deref(), contact, &job.world_from_ego, job.vm_config.max_range)
            }
            _ => VmPointCloud::from_vm_with(&vm, job.rhc.ground_contact),
        };
        let index = Arc::new(ObstacleIndex::new(&cloud, job.rhc.collision_classes, job.rhc.collision)?);
        let guard = &job.rhc.guard;
        let guard_index = match (guard.enabled, guard.query == job.rhc.collision) {
            (false, _) => None,
            (true, true) => Some(Arc::clone(&index)),
            (true, false) => {
                Some(Arc::new(ObstacleIndex::new(&cloud, job.rhc.collision_classes, guard.query)?))
            }
        };
        Ok((vm, index, guard_index))
    });
    let mut stages = JobTimes { jobs: 1, vm_s: clock.elapsed().as_secs_f64(), ..JobTimes::default() };
    let (vm, outcome) = match built {
        Err(e) => (None, Err(StopCause::Vm(e.to_string()))),
        Ok((vm, index, guard_index)) => {
            let input = PredictionInput {
                observed_at: job.observed_at,
                world_from_ego: job.world_from_ego,
                past: &job.past,
                vm: &vm,
                latest_frame: job.latest_frame.as_deref(),
            };
            let predicting = Instant::now();
            let predicted = predictor.predict(&input);
            stages.predict_s = predicting.elapsed().as_secs_f64();
            let assessing = Instant::now();
            let outcome = predicted.map_err(StopCause::Predictor).map(|candidates| {
                let assessment = assess(&job.rhc, &candidates, &index);
                Predicted { candidates, assessment, guard_index }
            });
            stages.assess_s = assessing.elapsed().as_secs_f64();
            (Some(vm), outcome)
        }
    };
    Done { id: job.id, vm, memory, outcome, compute_s: clock.elapsed().as_secs_f64(), stages, fatal: false }
}

/// The predictor and where it runs.
pub(crate) enum Runner {
    Inline(Box<dyn Predictor>),
    Worker(Worker),
}

impl Runner {
    pub fn name(&self) -> &str {
        match self {
            Self::Inline(p) => p.name(),
            Self::Worker(w) => &w.name,
        }
    }

    /// The predictor's own stage times, when it runs inline (a worker's are on its thread).
    pub fn predictor_stages(&self) -> Vec<(&'static str, f64)> {
        match self {
            Self::Inline(p) => p.stage_seconds(),
            Self::Worker(_) => Vec::new(),
        }
    }

    pub fn execution(&self) -> Execution {
        match self {
            Self::Inline(_) => Execution::Lockstep,
            Self::Worker(_) => Execution::Concurrent,
        }
    }

    /// Whether a prediction can start now (the worker may still be busy with one the stack no
    /// longer wants).
    pub fn ready(&self) -> bool {
        match self {
            Self::Inline(_) => true,
            Self::Worker(w) => w.busy.is_none(),
        }
    }

    /// The results that came back since the last call (none inline: they come back at once).
    pub fn collect(&mut self) -> Vec<Done> {
        match self {
            Self::Inline(_) => Vec::new(),
            Self::Worker(w) => w.collect(),
        }
    }
}

const THREAD_ENDED: &str = "its thread ended";

/// The worker thread that owns a concurrent stack's predictor. Dropping it closes the job
/// channel; the thread ends after the prediction it is computing and is not joined, so dropping a
/// stack (on the robot: at shutdown, before the watchdog's last zero) never waits for a prediction.
pub(crate) struct Worker {
    name: String,
    jobs: Sender<Job>,
    done: Receiver<Done>,
    /// The job the worker is computing, if any.
    busy: Option<u64>,
    /// Why the worker is gone, once it is.
    gone: Option<String>,
}

/// How much lower than the loop's the prediction threads' priority is: their nice value is the
/// loop's plus this (at most 19, the lowest). On a loaded computer the scheduler then serves the
/// control loop (and the watchdog, and the DDS threads) first, and the prediction, whose latency
/// the controller measures and compensates, waits.
pub const PREDICTION_NICE_INCREMENT: i32 = 10;

/// Lowers the calling thread's priority by [`PREDICTION_NICE_INCREMENT`] (Linux: the nice value
/// is per thread). Where that fails, the thread keeps the loop's priority, with a warning.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    {
        use rustix::process::{getpriority_process, setpriority_process};
        let me = Some(rustix::thread::gettid());
        let lowered = getpriority_process(me)
            .and_then(|nice| setpriority_process(me, (nice + PREDICTION_NICE_INCREMENT).min(19)));
        if let Err(e) = lowered {
            tracing::warn!(error = %e, "the prediction thread keeps the loop's priority");
        }
    }
}

impl Worker {
    /// Starts the worker thread, with its own rayon pool (one thread per core) for the visual
    /// memory and the predictor's kernels, all at a priority below the loop's.
    pub fn spawn(mut predictor: Box<dyn Predictor + Send>) -> std::io::Result<Self> {
        let name = predictor.name().to_string();
        let threads = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("egonav-predict-{i}"))
            .start_handler(|_| lower_priority())
            .build()
            .map_err(std::io::Error::other)?;
        let (jobs, inbox) = mpsc::channel::<Job>();
        let (outbox, done) = mpsc::channel::<Done>();
        std::thread::Builder::new().name("egonav-predict".into()).spawn(move || {
            lower_priority();
            while let Ok(job) = inbox.recv() {
                let id = job.id;
                let run = || catch_unwind(AssertUnwindSafe(|| run_job(predictor.as_mut(), job)));
                let done = match pool.install(run) {
                    Ok(done) => done,
                    Err(panic) => {
                        let what = panic
                            .downcast_ref::<&str>()
                            .map(|s| (*s).to_string())
                            .or_else(|| panic.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "no message".into());
                        // The predictor may be half-updated: it predicts nothing more.
                        let failed = PredictorError::WorkerLost(format!("the predictor panicked: {what}"));
                        let outcome = Err(StopCause::Predictor(failed));
                        let stages = JobTimes::default();
                        let done =
                            Done { id, vm: None, memory: None, outcome, compute_s: 0.0, stages, fatal: true };
                        outbox.send(done).ok();
                        return;
                    }
                };
                if outbox.send(done).is_err() {
                    return;
                }
            }
        })?;
        Ok(Self { name, jobs, done, busy: None, gone: None })
    }

    /// Hands `job` to the worker (call only when [`Runner::ready`]); its outcome at once when
    /// the worker is gone.
    pub fn start(&mut self, job: Job) -> Option<Done> {
        let id = job.id;
        if let Some(why) = &self.gone {
            return Some(gone(id, why));
        }
        match self.jobs.send(job) {
            Ok(()) => {
                self.busy = Some(id);
                None
            }
            Err(_) => Some(gone(id, self.gone.insert(THREAD_ENDED.into()))),
        }
    }

    fn collect(&mut self) -> Vec<Done> {
        let mut out = Vec::new();
        loop {
            match self.done.try_recv() {
                Ok(done) => {
                    if self.busy == Some(done.id) {
                        self.busy = None;
                    }
                    if let (true, Err(cause)) = (done.fatal, &done.outcome) {
                        let why = match cause {
                            StopCause::Predictor(e) => e.message().to_string(),
                            other => other.to_string(),
                        };
                        self.gone.get_or_insert(why);
                    }
                    out.push(done);
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    let why = self.gone.get_or_insert_with(|| THREAD_ENDED.into());
                    if let Some(id) = self.busy.take() {
                        out.push(gone(id, why));
                    }
                    break;
                }
            }
        }
        out
    }
}
