//! `egonav eval pedestrians --train DIR --test DIR`: trajectory-only model on the pedestrian
//! benchmark text format (`frame ped x y`), scored by minADE / minFDE over 20 samples.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use egonav_model::pedestrians;
use egonav_model::train::TrainConfig;

/// Evaluations.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: EvalCommand,
}

#[derive(Debug, clap::Subcommand)]
enum EvalCommand {
    /// Train on one folder of pedestrian files, report minADE/minFDE on another.
    Pedestrians(PedArgs),
    /// The paper's Table I on recordings: collision-free score, smoothness, Best of 1 / of K
    /// for ground truth, the model, the model with video zeroed, a trajectory-only model and
    /// constant velocity.
    Offline(super::eval_offline::Args),
    /// The hybrid-step sweep: every DDIM × DDPM step count (0…10 each, 0 + 0 left out) scored
    /// with Table I's metrics; a table and a heatmap PNG per metric.
    Steps(super::eval_steps::Args),
}

#[derive(Debug, clap::Args)]
struct PedArgs {
    /// Folder of training files (`*.txt`, `frame ped x y`).
    #[arg(long)]
    train: PathBuf,
    /// Folder of test files.
    #[arg(long)]
    test: PathBuf,
    /// Optimiser steps.
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    /// Samples per test window.
    #[arg(long, default_value_t = 20)]
    samples: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `egonav eval …`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        EvalCommand::Pedestrians(a) => eval(&a),
        EvalCommand::Offline(a) => super::eval_offline::run(&a),
        EvalCommand::Steps(a) => super::eval_steps::run(&a),
    }
}

fn load_windows(dir: &Path, stride: usize) -> anyhow::Result<Vec<pedestrians::Window>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    let mut out = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).with_context(|| format!("reading {}", f.display()))?;
        let tracks = pedestrians::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?;
        out.extend(pedestrians::windows(&tracks, stride));
    }
    Ok(out)
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn eval(a: &PedArgs) -> anyhow::Result<()> {
    let train = load_windows(&a.train, 1)?;
    let test = load_windows(&a.test, 1)?;
    anyhow::ensure!(!train.is_empty(), "no 20-frame windows in {}", a.train.display());
    anyhow::ensure!(!test.is_empty(), "no 20-frame windows in {}", a.test.display());
    let cfg = TrainConfig { steps: a.steps, seed: a.seed, checkpoint_every: 0, ..TrainConfig::default() };
    let s = pedestrians::train_and_evaluate(&train, &test, &cfg, a.samples)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "min_ade {:.3} m  min_fde {:.3} m  (best of {}; constant velocity {:.3} / {:.3} m; {} train / {} test windows)",
            s.min_ade, s.min_fde, s.samples, s.cv_ade, s.cv_fde, s.train_windows, s.test_windows
        );
    }
    Ok(())
}
