//! `egonav train vae|video|diffusion`: training runs with checkpoints, resume and a loss log.
//!
//! Data: `train vae` and `train video` take recordings (`--recordings DIR...`: every window of
//! `egonav-data` with its VM and video frame); otherwise, and for `train diffusion` until the
//! frozen encoders are loaded from their checkpoints here, runs use generated data (`--toy N`:
//! the T-junction toy with a matching synthetic VM per case).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use egonav_model::external::candle_core::{Device, Tensor};
use egonav_model::train::{DiffusionCache, DiffusionTrainer, TrainConfig, VaeTrainer, VideoTrainer};
use egonav_model::vae::VaeConfig;
use egonav_model::video::ConvBackboneConfig;

/// Train a model.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: TrainCommand,
}

#[derive(Debug, clap::Subcommand)]
enum TrainCommand {
    /// The VM VAE (L1 RGB-D, cross-entropy semantics, MMD).
    Vae(CommonArgs),
    /// The small conv video backbone (forward-view depth + semantics from the VM).
    Video(CommonArgs),
    /// The diffusion model (UNet + condition adapters) on cached latents.
    Diffusion(DiffusionArgs),
}

#[derive(Debug, Clone, clap::Args)]
struct CommonArgs {
    /// Output folder: checkpoints, loss.csv, dataset cache.
    #[arg(long)]
    out: PathBuf,
    /// Generated T-junction toy data with this many samples (used when no `--recordings`).
    #[arg(long, default_value_t = 600)]
    toy: usize,
    /// Recording directories to train on (vae and video): every sample window of each.
    #[arg(long, num_args = 1..)]
    recordings: Vec<PathBuf>,
    /// Optimiser steps.
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    /// Batch size.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Seed (data order, noise, initial weights).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Checkpoint every N steps (and at the end).
    #[arg(long, default_value_t = 500)]
    checkpoint_every: u64,
    /// Continue from the latest checkpoint in `--out`.
    #[arg(long)]
    resume: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, clap::Args)]
struct DiffusionArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Model preset or JSON config.
    #[arg(long, default_value = "bench")]
    config: String,
    /// Trajectory-only model (no VM, no video).
    #[arg(long)]
    trajectory_only: bool,
}

/// Runs `egonav train …`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        TrainCommand::Vae(a) => train_vae(&a),
        TrainCommand::Video(a) => train_video(&a),
        TrainCommand::Diffusion(a) => train_diffusion(&a),
    }
}

fn train_config(a: &CommonArgs) -> TrainConfig {
    TrainConfig {
        steps: a.steps,
        batch_size: a.batch,
        lr: a.lr,
        seed: a.seed,
        checkpoint_every: a.checkpoint_every,
        ..TrainConfig::default()
    }
}

/// Loss log: `loss.csv` (rows past a resumed step are dropped) and the progress bar.
struct Log {
    file: std::fs::File,
    bar: indicatif::ProgressBar,
    start: Instant,
    start_step: u64,
    batch: usize,
}

impl Log {
    fn open(dir: &Path, resumed_at: u64, total: u64, batch: usize, quiet: bool) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join("loss.csv");
        let kept: Vec<String> = std::fs::read_to_string(&path)
            .unwrap_or_default()
            .lines()
            .skip(1)
            .filter(|l| {
                l.split(',').next().and_then(|s| s.parse::<u64>().ok()).is_some_and(|s| s <= resumed_at)
            })
            .map(str::to_string)
            .collect();
        let mut file = std::fs::File::create(&path).with_context(|| format!("writing {}", path.display()))?;
        writeln!(file, "step,loss,lr,samples_per_s")?;
        for l in kept {
            writeln!(file, "{l}")?;
        }
        let bar = if quiet { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new(total) };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_position(resumed_at);
        Ok(Self { file, bar, start: Instant::now(), start_step: resumed_at, batch })
    }

    fn step(&mut self, stats: &egonav_model::train::StepStats) -> anyhow::Result<()> {
        let done = (stats.step - self.start_step) as f64;
        let rate = done * self.batch as f64 / self.start.elapsed().as_secs_f64().max(1e-9);
        writeln!(self.file, "{},{},{},{:.1}", stats.step, stats.loss, stats.lr, rate)?;
        self.bar.set_position(stats.step);
        self.bar.set_message(format!("loss {:.4}  {:.0} samples/s", stats.loss, rate));
        Ok(())
    }

    fn finish(self) {
        self.bar.finish();
    }
}

/// Every sample window of the recordings, as the trainers take them.
fn recording_samples(dirs: &[PathBuf]) -> anyhow::Result<Vec<egonav_model::train::Sample>> {
    let mut samples = Vec::new();
    for dir in dirs {
        let rec = egonav_recording::RecordingReader::open(dir)?;
        let index = egonav_data::SampleIndex::new(&rec, egonav_data::SampleConfig::default())?;
        index.for_each(|s| {
            samples.push(egonav_model::train::Sample {
                past: s.past.into_tensor(),
                future: s.future.into_tensor(),
                vm: Some(s.vm.as_tensor().to_vec()),
                rgb: Some(s.rgb),
            });
            Ok(())
        })?;
    }
    anyhow::ensure!(!samples.is_empty(), "the recordings hold no complete 10 s window");
    eprintln!("{} samples from {} recordings", samples.len(), dirs.len());
    Ok(samples)
}

/// VMs and RGB frames of the recordings, stacked.
fn recording_images(dirs: &[PathBuf]) -> anyhow::Result<(Tensor, Tensor)> {
    let samples = recording_samples(dirs)?;
    let (vms, rgb) = egonav_model::train::stack_images(&samples, &Device::Cpu)?;
    Ok((vms.context("no VM in the samples")?, rgb.context("no RGB in the samples")?))
}

fn toy_vms(
    n: usize,
    seed: u64,
) -> anyhow::Result<(Vec<egonav_model::toy::ToyCase>, egonav_model::external::candle_core::Tensor)> {
    let cases = egonav_model::toy::tjunction_cases(n, 0.7, seed);
    let vms = egonav_model::toy::junction_vms(&cases, &Device::Cpu)?;
    Ok((cases, vms))
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn train_vae(a: &CommonArgs) -> anyhow::Result<()> {
    let cfg = train_config(a);
    let mut t = VaeTrainer::new(&VaeConfig::bench(), &cfg)?;
    if a.resume {
        t.resume(&a.out)?;
    }
    let vms =
        if a.recordings.is_empty() { toy_vms(a.toy, a.seed)?.1 } else { recording_images(&a.recordings)?.0 };
    let mut log = Log::open(&a.out, t.state.step, cfg.steps, cfg.batch_size, a.quiet)?;
    while t.state.step < cfg.steps {
        let (stats, _) = t.step(&vms)?;
        log.step(&stats)?;
        if cfg.checkpoint_every > 0 && stats.step % cfg.checkpoint_every == 0 {
            t.save(&a.out)?;
        }
    }
    log.finish();
    let m = t.save(&a.out)?;
    println!("vae: {} steps, checkpoint {}", m.step, a.out.display());
    Ok(())
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn train_video(a: &CommonArgs) -> anyhow::Result<()> {
    let cfg = train_config(a);
    let mut t = VideoTrainer::new(&ConvBackboneConfig::bench(), &cfg)?;
    if a.resume {
        t.resume(&a.out)?;
    }
    let (rgb, vms) = if a.recordings.is_empty() {
        let (cases, vms) = toy_vms(a.toy, a.seed)?;
        (egonav_model::toy::junction_images(&cases, &Device::Cpu)?, vms)
    } else {
        let (vms, rgb) = recording_images(&a.recordings)?;
        (rgb, vms)
    };
    let mut log = Log::open(&a.out, t.state.step, cfg.steps, cfg.batch_size, a.quiet)?;
    while t.state.step < cfg.steps {
        let stats = t.step(&rgb, &vms)?;
        log.step(&stats)?;
        if cfg.checkpoint_every > 0 && stats.step % cfg.checkpoint_every == 0 {
            t.save(&a.out)?;
        }
    }
    log.finish();
    let m = t.save(&a.out)?;
    println!("video backbone: {} steps, checkpoint {}", m.step, a.out.display());
    Ok(())
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn train_diffusion(a: &DiffusionArgs) -> anyhow::Result<()> {
    let c = &a.common;
    anyhow::ensure!(
        c.recordings.is_empty(),
        "train diffusion --recordings is not wired yet: it needs the frozen VAE and video backbone loaded \
         from their checkpoints; train on --toy data for now"
    );
    let mut model_cfg = super::model::resolve_config(&a.config)?;
    // Toy data carries the junction in the VM-latent slot and no images.
    model_cfg.video_adapter = None;
    if a.trajectory_only {
        model_cfg = model_cfg.trajectory_only();
    }
    let cfg = train_config(c);
    let mut t = DiffusionTrainer::new(&model_cfg, &cfg)?;
    if c.resume {
        t.resume(&c.out)?;
    }
    let key = serde_json::json!({ "source": "toy-tjunction", "n": c.toy, "seed": c.seed });
    let cache = match DiffusionCache::load(&c.out, "dataset-cache", &key, &Device::Cpu)? {
        Some(cache) => cache,
        None => {
            let cases = egonav_model::toy::tjunction_cases(c.toy, 0.7, c.seed);
            let cache = egonav_model::toy::cache_of(&cases, &Device::Cpu)?;
            cache.save(&c.out, "dataset-cache", key)?;
            cache
        }
    };
    let mut log = Log::open(&c.out, t.state.step, cfg.steps, cfg.batch_size, c.quiet)?;
    while t.state.step < cfg.steps {
        let stats = t.step(&cache)?;
        log.step(&stats)?;
        if cfg.checkpoint_every > 0 && stats.step % cfg.checkpoint_every == 0 {
            t.save(&c.out)?;
        }
    }
    log.finish();
    let m = t.save(&c.out)?;
    println!("diffusion: {} steps, checkpoint {}", m.step, c.out.display());
    if !a.trajectory_only {
        let test = egonav_model::toy::tjunction_cases(12, 0.7, c.seed.wrapping_add(1000));
        let r = egonav_model::toy::evaluate(&t.inference_model()?, &test, 40, Some(1.0), 7)?;
        println!("toy check: {}", serde_json::to_string(&r)?);
    }
    Ok(())
}
