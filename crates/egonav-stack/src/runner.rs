//! Where predictions run: inside the tick that starts them (lockstep, the bench), or on a worker
//! thread while the loop keeps ticking (concurrent, the robot).
//!
//! A prediction of the learned model takes 0.45–0.6 s on two cores. Run inside the tick, it holds
//! the loop that long: on the robot no command goes out, the watchdog commands zero, and the robot
//! stops every cycle. On the worker the loop goes on at the control rate, following the plan it
//! has, and takes the new batch on the first tick after it is back (or at its modelled arrival,
//! whichever is later).
//!
//! Invariants: at most one prediction is in flight on the worker; a result is matched to its job
//! by id, so one that comes back after the stack forgot its prediction (a takeover, a jump) is
//! dropped; a predictor that panics ends the worker and every later prediction fails with that
//! message, so the stack stops safely and says why.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::time::Instant;

use egonav_core::math::Isometry3;
use egonav_core::{RgbdFrame, Trajectory};
use egonav_vm::VisualMemory;

use crate::{PredictionInput, Predictor, PredictorError};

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
    pub world_from_ego: Isometry3,
    pub past: Trajectory,
    pub vm: VisualMemory,
    pub latest_frame: Option<RgbdFrame>,
}

impl Job {
    fn input(&self) -> PredictionInput<'_> {
        PredictionInput {
            observed_at: self.observed_at,
            world_from_ego: self.world_from_ego,
            past: &self.past,
            vm: &self.vm,
            latest_frame: self.latest_frame.as_ref(),
        }
    }
}

/// One prediction's outcome.
pub(crate) struct Done {
    pub id: u64,
    pub candidates: Result<Vec<Trajectory>, PredictorError>,
    /// Real time the predictor took, s.
    pub compute_s: f64,
    /// The predictor panicked: the worker predicts nothing more.
    pub fatal: bool,
}

fn gone(id: u64, why: &str) -> Done {
    let failed = PredictorError(format!("the prediction worker is gone ({why})"));
    Done { id, candidates: Err(failed), compute_s: 0.0, fatal: true }
}

/// Runs `predictor` on `input` and times it.
pub(crate) fn run_job(predictor: &mut dyn Predictor, id: u64, input: &PredictionInput<'_>) -> Done {
    let clock = Instant::now();
    let candidates = predictor.predict(input);
    Done { id, candidates, compute_s: clock.elapsed().as_secs_f64(), fatal: false }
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

impl Worker {
    pub fn spawn(mut predictor: Box<dyn Predictor + Send>) -> std::io::Result<Self> {
        let name = predictor.name().to_string();
        let (jobs, inbox) = mpsc::channel::<Job>();
        let (outbox, done) = mpsc::channel::<Done>();
        std::thread::Builder::new().name("egonav-predict".into()).spawn(move || {
            while let Ok(job) = inbox.recv() {
                let id = job.id;
                let done = match catch_unwind(AssertUnwindSafe(|| {
                    run_job(predictor.as_mut(), id, &job.input())
                })) {
                    Ok(done) => done,
                    Err(panic) => {
                        let what = panic
                            .downcast_ref::<&str>()
                            .map(|s| (*s).to_string())
                            .or_else(|| panic.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "no message".into());
                        // The predictor may be half-updated: it predicts nothing more.
                        let failed = PredictorError(format!("the predictor panicked: {what}"));
                        outbox.send(Done { id, candidates: Err(failed), compute_s: 0.0, fatal: true }).ok();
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
                    if let (true, Err(e)) = (done.fatal, &done.candidates) {
                        self.gone.get_or_insert_with(|| e.0.clone());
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
