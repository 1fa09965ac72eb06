//! The optimiser loop every trainer shares (`egonav train vae|video|diffusion`): step until the
//! configured count from wherever a resumed trainer stands, one `loss.csv` row per step, a
//! checkpoint every `checkpoint_every` steps and at the end.
//!
//! `loss.csv` survives kills: each row is one write, so a kill cuts at most the last; on resume
//! the rows up to the checkpoint resumed from (whole ones only) are rewritten atomically and the
//! run appends after them, so the log of a run killed and resumed any number of times equals an
//! uninterrupted run's except for its wall-clock column (`tests/crash.rs`).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::checkpoint::{CheckpointError, Manifest};
use crate::train::{DiffusionTrainer, StepStats, TrainConfig, VaeTrainer, VideoTrainer};

/// The loss log's file name in a training folder.
pub const LOSS_CSV: &str = "loss.csv";
const HEADER: &str = "step,loss,lr,samples_per_s";

/// Why the loop's bookkeeping failed (the trainer's own step errors are the caller's).
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// Writing the loss log failed.
    #[error("loss log {path}: {source}")]
    Log {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint could not be written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

/// A trainer as the loop sees it: where it is and how it checkpoints.
pub trait Checkpointed {
    /// The steps taken (0 for a new trainer, the checkpoint's for a resumed one).
    fn at_step(&self) -> u64;
    /// Writes a checkpoint of the present step into `dir`.
    fn save_to(&self, dir: &Path) -> Result<Manifest, CheckpointError>;
}

macro_rules! checkpointed {
    ($($t:ty),*) => {$(
        impl Checkpointed for $t {
            fn at_step(&self) -> u64 {
                self.state.step
            }
            fn save_to(&self, dir: &Path) -> Result<Manifest, CheckpointError> {
                self.save(dir)
            }
        }
    )*};
}
checkpointed!(VaeTrainer, VideoTrainer, DiffusionTrainer);

/// `loss.csv` of a training folder, open for appending.
#[derive(Debug)]
pub struct LossLog {
    path: PathBuf,
    file: std::fs::File,
    points: Vec<(u64, f32)>,
    start: Instant,
    start_step: u64,
    batch: usize,
}

impl LossLog {
    /// Opens `dir/loss.csv` for a run resumed at step `resumed_at` (0: a new run) with batches of
    /// `batch`: the whole rows up to that step are kept (rewritten atomically), the others
    /// dropped. The folder is created if missing.
    pub fn open(dir: &Path, resumed_at: u64, batch: usize) -> Result<Self, LoopError> {
        let path = dir.join(LOSS_CSV);
        let io = |source| LoopError::Log { path: path.clone(), source };
        std::fs::create_dir_all(dir).map_err(io)?;
        let whole = |l: &&str| {
            let cols: Vec<&str> = l.split(',').collect();
            cols.len() == 4
                && cols[0].parse::<u64>().is_ok_and(|s| s <= resumed_at)
                && cols[1..].iter().all(|c| c.parse::<f64>().is_ok())
        };
        let old = std::fs::read_to_string(&path).unwrap_or_default();
        let mut text = format!("{HEADER}\n");
        let mut points = Vec::new();
        for l in old.lines().skip(1).filter(whole) {
            text += l;
            text.push('\n');
            let mut cols = l.split(',');
            if let (Some(Ok(step)), Some(Ok(loss))) =
                (cols.next().map(str::parse::<u64>), cols.next().map(str::parse::<f32>))
            {
                points.push((step, loss));
            }
        }
        egonav_fsio::write_atomic(&path, &text)
            .map_err(|e| LoopError::Log { path: e.path, source: e.source })?;
        let file = std::fs::OpenOptions::new().append(true).open(&path).map_err(io)?;
        Ok(Self { path, file, points, start: Instant::now(), start_step: resumed_at, batch })
    }

    /// Appends a step's row; returns the run's samples per second since it (re)started.
    pub fn append(&mut self, stats: &StepStats) -> Result<f64, LoopError> {
        let done = stats.step.saturating_sub(self.start_step) as f64;
        let rate = done * self.batch as f64 / self.start.elapsed().as_secs_f64().max(1e-9);
        let row = format!("{},{},{},{:.1}\n", stats.step, stats.loss, stats.lr, rate);
        self.file
            .write_all(row.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(|source| LoopError::Log { path: self.path.clone(), source })?;
        self.points.push((stats.step, stats.loss));
        Ok(rate)
    }

    /// Every `(step, loss)` logged, the kept rows of earlier runs included.
    pub fn points(&self) -> &[(u64, f32)] {
        &self.points
    }
}

/// What the loop tells its caller as it goes (a progress bar, a loss plot).
#[derive(Debug)]
pub enum LoopEvent<'a> {
    /// A step was taken and logged.
    Step {
        /// Its figures.
        stats: &'a StepStats,
        /// Samples per second since the run (re)started.
        samples_per_s: f64,
    },
    /// A checkpoint was written (also the final one); the loss so far.
    Checkpoint {
        /// Every `(step, loss)` logged.
        points: &'a [(u64, f32)],
    },
}

/// Runs `step` on `trainer` until `cfg.steps`, logging each step to `out/loss.csv` and writing a
/// checkpoint into `out` every `cfg.checkpoint_every` steps (0: none) and at the end, whose
/// manifest it returns. `on` hears of each step and checkpoint; its error, or `step`'s, stops the
/// loop (a checkpoint already written stays).
pub fn run_steps<T: Checkpointed, E: From<LoopError>>(
    trainer: &mut T,
    out: &Path,
    cfg: &TrainConfig,
    mut step: impl FnMut(&mut T) -> Result<StepStats, E>,
    mut on: impl FnMut(LoopEvent<'_>) -> Result<(), E>,
) -> Result<Manifest, E> {
    let mut log = LossLog::open(out, trainer.at_step(), cfg.batch_size)?;
    while trainer.at_step() < cfg.steps {
        let stats = step(trainer)?;
        let samples_per_s = log.append(&stats)?;
        on(LoopEvent::Step { stats: &stats, samples_per_s })?;
        if cfg.checkpoint_every > 0 && stats.step.is_multiple_of(cfg.checkpoint_every) {
            trainer.save_to(out).map_err(LoopError::from)?;
            on(LoopEvent::Checkpoint { points: log.points() })?;
        }
    }
    let manifest = trainer.save_to(out).map_err(LoopError::from)?;
    on(LoopEvent::Checkpoint { points: log.points() })?;
    Ok(manifest)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn stats(step: u64) -> StepStats {
        StepStats { step, loss: 1.0 / step as f32, lr: 1e-3 }
    }

    /// A log resumed at step 2 keeps rows 1 and 2, drops row 3 and a row a kill cut short, and
    /// appends after them.
    #[test]
    fn a_resumed_log_keeps_whole_rows_up_to_its_step() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = LossLog::open(dir.path(), 0, 4).unwrap();
        for s in 1..=3 {
            log.append(&stats(s)).unwrap();
        }
        let path = dir.path().join(LOSS_CSV);
        let mut text = std::fs::read_to_string(&path).unwrap();
        text += "4,0.2";
        std::fs::write(&path, &text).unwrap();
        let mut log = LossLog::open(dir.path(), 2, 4).unwrap();
        assert_eq!(log.points().iter().map(|p| p.0).collect::<Vec<_>>(), [1, 2]);
        log.append(&stats(3)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let steps: Vec<&str> = text.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
        assert_eq!(steps, ["1", "2", "3"]);
        assert!(text.starts_with("step,loss,lr,samples_per_s\n"));
    }

    struct Counter {
        step: u64,
        saved: Vec<u64>,
    }

    impl Checkpointed for Counter {
        fn at_step(&self) -> u64 {
            self.step
        }
        fn save_to(&self, _: &Path) -> Result<Manifest, CheckpointError> {
            Err(CheckpointError::Corrupted { path: PathBuf::from("none"), reason: format!("{}", self.step) })
        }
    }

    /// The loop steps to the end, checkpointing on its period; a failing checkpoint stops it.
    #[test]
    fn the_loop_steps_to_the_count_and_stops_on_a_failed_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = TrainConfig { steps: 5, checkpoint_every: 2, batch_size: 1, ..TrainConfig::default() };
        let mut t = Counter { step: 0, saved: Vec::new() };
        let mut events = 0;
        let r: Result<Manifest, LoopError> = run_steps(
            &mut t,
            dir.path(),
            &cfg,
            |t| {
                t.step += 1;
                t.saved.push(t.step);
                Ok(stats(t.step))
            },
            |_| {
                events += 1;
                Ok(())
            },
        );
        // The first checkpoint, at step 2, fails: two steps were taken and logged.
        assert!(matches!(r, Err(LoopError::Checkpoint(_))), "{r:?}");
        assert_eq!((t.step, events), (2, 2));
        let text = std::fs::read_to_string(dir.path().join(LOSS_CSV)).unwrap();
        assert_eq!(text.lines().count(), 3, "{text}");
    }
}
