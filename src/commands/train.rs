//! `egonav train vae|video|diffusion`: training runs with checkpoints, resume and a loss log.
//!
//! Data: every trainer takes recordings (`--recordings DIR...`: every window of `egonav-data`
//! with its VM and video frame); without them runs use generated data (`--toy N`: the T-junction
//! toy with a matching synthetic VM per case). `train diffusion --recordings` loads the frozen VAE
//! (`--vae DIR`) and video backbone (the conv one with `--video DIR`, from the folders `train vae`
//! / `train video` wrote, or DINOv3 with `--dinov3 WEIGHTS.safetensors`), encodes every window
//! once into the dataset cache (windows built on one thread, encoded on another as they come;
//! `dataset-cache.*` in `--out`, reused by a resumed run when the
//! recordings and encoders are the same: the key holds the encoders' checkpoints or the DINOv3
//! file's size, checksum and configuration) and trains on the cache. DINOv3 ViT-S/16 tokens are
//! 384-d, six times the conv backbone's: ≈0.6 MB per window in the cache (≈9 GB for the ≈14k
//! windows of an hour of walking, twice that with `--mirror`), and encoding runs the ViT on the
//! CPU once per window (≈20 GFLOP per 240 × 432 frame for ViT-S/16).
//!
//! Every run writes `loss.csv` (one row per step) and, at each checkpoint, `loss.png`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use egonav_model::checkpoint::Manifest;
use egonav_model::external::candle_core::{Device, Tensor};
use egonav_model::train::{
    DiffusionCache, DiffusionTrainer, StepStats, TrainConfig, VaeTrainer, VideoTrainer,
};
use egonav_model::train_loop::{self, Checkpointed, LoopEvent};
use egonav_model::vae::VaeConfig;
use egonav_model::video::{Backbone, ConvBackboneConfig};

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
    /// Trajectory-only model (no VM, no video): the paper's "w/o VM or DINO".
    #[arg(long)]
    trajectory_only: bool,
    /// No video branch (the video condition is always its null embedding): "w/o DINOv3".
    #[arg(long)]
    no_video: bool,
    /// Training folder of the VM VAE (`egonav train vae --out`), needed with `--recordings`
    /// unless `--trajectory-only`.
    #[arg(long)]
    vae: Option<PathBuf>,
    /// Training folder of the conv video backbone (`egonav train video --out`); with
    /// `--recordings`, this or `--dinov3` is needed unless `--no-video` or `--trajectory-only`.
    #[arg(long, conflicts_with = "dinov3")]
    video: Option<PathBuf>,
    /// DINOv3 weights instead of `--video`: the windows' video tokens come from DINOv3 (a
    /// safetensors file with Hugging Face or original names; the official ViT-S/16 unless
    /// `--dinov3-config`). The model's video adapter must take its tokens (384-d for ViT-S/16):
    /// `--config paper`, or a JSON config such as `{"preset": "bench", "video_in_dim": 384}`.
    /// Pack the result with `egonav model pack --dinov3` and the same file.
    #[arg(long, value_name = "WEIGHTS.safetensors")]
    dinov3: Option<PathBuf>,
    /// The DINOv3 ViT's `config.json` (transformers) when the weights are not ViT-S/16.
    #[arg(long, requires = "dinov3", value_name = "CONFIG.json")]
    dinov3_config: Option<PathBuf>,
    /// Add the left-right mirror of every window (doubles the data).
    #[arg(long)]
    mirror: bool,
    /// Also cut windows from each walk's first 5 s, their past padded with the starting pose
    /// (standing starts: the robot's first seconds and every hand-back after a takeover).
    #[arg(long)]
    start_windows: bool,
}

impl DiffusionArgs {
    /// How windows are cut from the recordings.
    fn sample_config(&self) -> egonav_data::SampleConfig {
        let mut cfg = egonav_data::SampleConfig::default();
        if self.start_windows {
            cfg.min_history_steps = 0;
        }
        cfg
    }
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

/// [`egonav_model::train_loop::run_steps`] with a progress bar and `loss.png` (titled `title`,
/// redrawn atomically at every checkpoint).
fn run_steps<T: Checkpointed>(
    t: &mut T,
    out: &Path,
    title: &str,
    cfg: &TrainConfig,
    quiet: bool,
    step: impl FnMut(&mut T) -> anyhow::Result<StepStats>,
) -> anyhow::Result<Manifest> {
    let bar = super::progress::bar(cfg.steps, quiet, "steps", title);
    bar.set_position(t.at_step());
    let manifest = train_loop::run_steps(t, out, cfg, step, |event| -> anyhow::Result<()> {
        match event {
            LoopEvent::Step { stats, samples_per_s } => {
                bar.set_position(stats.step);
                bar.set_message(format!("{title}: loss {:.4}, {samples_per_s:.0} samples/s", stats.loss));
            }
            LoopEvent::Checkpoint { points } => {
                let img = egonav_viz::figures::loss_png(points, title)?;
                egonav_viz::figures::save_png_atomic(&img, &out.join("loss.png"))?;
            }
        }
        Ok(())
    })?;
    bar.finish();
    Ok(manifest)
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
    let m = run_steps(&mut t, &a.out, "vae loss", &cfg, a.quiet, |t| Ok(t.step(&vms)?.0))?;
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
    let m = run_steps(&mut t, &a.out, "video backbone loss", &cfg, a.quiet, |t| Ok(t.step(&rgb, &vms)?))?;
    println!("video backbone: {} steps, checkpoint {}", m.step, a.out.display());
    Ok(())
}

/// The frozen encoders a diffusion run needs, loaded from their training folders (or, for
/// DINOv3, its weights file).
struct Encoders {
    vae: Option<(egonav_model::vae::VmVae, egonav_model::bundle::PartInfo)>,
    video: Option<(Backbone, egonav_model::bundle::PartInfo)>,
}

fn load_encoders(a: &DiffusionArgs, cfg: &egonav_model::ModelConfig) -> anyhow::Result<Encoders> {
    use egonav_model::bundle;
    let vae = match (&cfg.vm_adapter, &a.vae) {
        (Some(_), Some(dir)) => Some(bundle::load_vae(dir)?),
        (Some(_), None) => {
            anyhow::bail!("--vae DIR is needed (the model has a VM branch; or --trajectory-only)")
        }
        (None, _) => None,
    };
    let fit = |tokens: usize, hint: &str| {
        bundle::check_encoders(cfg, vae.as_ref().map(|v| v.0.config()), Some(tokens))
            .map_err(|e| anyhow::anyhow!("the encoders do not fit model config {}: {e}{hint}", cfg.name))
    };
    let video = match (&cfg.video_adapter, &a.video, &a.dinov3) {
        (Some(_), Some(dir), _) => {
            let (bb, info) = bundle::load_video_backbone(dir)?;
            fit(bb.config().out_dim, "")?;
            Some((Backbone::Conv(bb), info))
        }
        (Some(_), None, Some(weights)) => {
            let dino = super::model::dinov3_config(a.dinov3_config.as_deref())?;
            // The width is known before the weights are read.
            let d = dino.hidden_size;
            let paper = egonav_model::ModelConfig::paper().video_adapter.is_some_and(|v| v.in_dim == d);
            let or_paper = if paper { "--config paper, or " } else { "" };
            let hint =
                format!(" (DINOv3 tokens are {d}-d: use {or_paper}a JSON config with \"video_in_dim\": {d})");
            fit(dino.hidden_size, &hint)?;
            let (bb, info) = bundle::load_dinov3(weights, &dino)?;
            Some((Backbone::DinoV3(bb), info))
        }
        (Some(_), None, None) => anyhow::bail!(
            "--video DIR or --dinov3 WEIGHTS is needed (the model has a video branch; or --no-video)"
        ),
        (None, ..) => None,
    };
    if video.is_none() {
        bundle::check_encoders(cfg, vae.as_ref().map(|v| v.0.config()), None)
            .map_err(|e| anyhow::anyhow!("the encoders do not fit model config {}: {e}", cfg.name))?;
    }
    Ok(Encoders { vae, video })
}

/// What a recordings cache depends on: the recordings, the encoders' checkpoints, mirroring.
fn recordings_cache_key(a: &DiffusionArgs, enc: &Encoders) -> anyhow::Result<serde_json::Value> {
    let mut recs = Vec::new();
    for dir in &a.common.recordings {
        let rec = egonav_recording::RecordingReader::open(dir)?;
        let abs = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.clone());
        recs.push(serde_json::json!({
            "path": abs.display().to_string(),
            "frames": rec.frame_count(),
            "poses": rec.poses().len(),
        }));
    }
    let part = |p: Option<&egonav_model::bundle::PartInfo>| {
        p.map(|i| serde_json::json!({ "file": i.file.display().to_string(), "fnv1a": i.tensor_fnv1a }))
    };
    // A conv backbone is its checkpoint (the key as before DINOv3 existed, so old caches stay
    // valid); DINOv3 is its weights file's content and the ViT configuration, wherever it lies.
    let video = match &enc.video {
        Some((Backbone::DinoV3(bb), info)) => serde_json::json!({
            "kind": "dinov3",
            "bytes": info.tensor_bytes,
            "fnv1a": info.tensor_fnv1a,
            "config": bb.config(),
        }),
        Some((Backbone::Conv(_), info)) => part(Some(info)).unwrap_or_default(),
        None => serde_json::Value::Null,
    };
    Ok(serde_json::json!({
        "source": "recordings",
        "recordings": recs,
        "window_stride": a.sample_config().window_stride,
        "min_history_steps": a.sample_config().min_history_steps,
        "mirror": a.mirror,
        "vae": part(enc.vae.as_ref().map(|v| &v.1)),
        "video": video,
    }))
}

/// Encodes every window of the recordings (and its mirror with `--mirror`) with the frozen
/// encoders, streaming: only one encoder batch of VMs and frames is held at a time.
fn recordings_cache(a: &DiffusionArgs, enc: &Encoders) -> anyhow::Result<DiffusionCache> {
    use egonav_model::video::VideoBackbone;
    let data_cfg = a.sample_config();
    let backbone = enc.video.as_ref().map(|v| &v.0 as &dyn VideoBackbone);
    if let Some((Backbone::DinoV3(bb), info)) = &enc.video {
        eprintln!(
            "video tokens from DINOv3 ({} wide, {} blocks) of {}",
            bb.config().hidden_size,
            bb.config().num_layers,
            info.file.display()
        );
    }
    let mut builder = egonav_model::train::DiffusionCacheBuilder::new(
        enc.vae.as_ref().map(|v| &v.0),
        backbone,
        8,
        &Device::Cpu,
    );
    let start = Instant::now();
    // Two stages on two threads: one builds the windows (decoding, cleaning, the panorama) and
    // their mirrors in order, the other runs the encoders over them as they come. The encoders
    // see the same windows in the same order and batches as in one loop, so the cache is the
    // same to the bit.
    // Each window goes with the index of its recording, which an encoding error names.
    type Window = (usize, egonav_model::train::Sample);
    let (send, receive) = std::sync::mpsc::sync_channel::<Window>(64);
    let windows = |send: std::sync::mpsc::SyncSender<Window>| -> anyhow::Result<()> {
        for (k, dir) in a.common.recordings.iter().enumerate() {
            let rec = egonav_recording::RecordingReader::open(dir)?;
            let index = egonav_data::SampleIndex::new(&rec, data_cfg)?;
            let mut stopped = false;
            index
                .walk(
                    |_| egonav_data::Visit::Take,
                    |_, s| {
                        let mirrored = a.mirror.then(|| {
                            egonav_data::mirror_sample(&s, data_cfg.video_width, data_cfg.video_height)
                        });
                        for s in std::iter::once(s).chain(mirrored) {
                            let sample = egonav_model::train::Sample {
                                past: s.past.into_tensor(),
                                future: s.future.into_tensor(),
                                vm: Some(s.vm.as_tensor().to_vec()),
                                rgb: Some(s.rgb),
                            };
                            // The encoding side stopped on an error of its own, which it reports:
                            // stop building at once.
                            if send.send((k, sample)).is_err() {
                                stopped = true;
                                return Ok(std::ops::ControlFlow::Break(()));
                            }
                        }
                        Ok(std::ops::ControlFlow::Continue(()))
                    },
                )
                .with_context(|| format!("reading the windows of {}", dir.display()))?;
            if stopped {
                break;
            }
        }
        Ok(())
    };
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let producer = scope.spawn(move || windows(send));
        let mut encoded = Ok(());
        for (k, sample) in receive.iter() {
            if let Err(e) = builder.push(&sample) {
                let dir = a.common.recordings[k].display();
                encoded = Err(anyhow::Error::from(e).context(format!("encoding the windows of {dir}")));
                break;
            }
        }
        drop(receive);
        let read = producer.join().map_err(|_| anyhow::anyhow!("the thread reading the windows panicked"))?;
        encoded.and(read)
    })?;
    anyhow::ensure!(!builder.is_empty(), "the recordings hold no complete 10 s window");
    let n = builder.len();
    let cache = builder.finish()?;
    eprintln!(
        "encoded {n} windows of {} recordings in {:.1} s",
        a.common.recordings.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(cache)
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn train_diffusion(a: &DiffusionArgs) -> anyhow::Result<()> {
    let c = &a.common;
    let from_recordings = !c.recordings.is_empty();
    let mut model_cfg = super::model::resolve_config(&a.config)?;
    if !from_recordings || a.no_video {
        // Toy data carries the junction in the VM-latent slot and no images.
        model_cfg.video_adapter = None;
    }
    if a.trajectory_only {
        model_cfg = model_cfg.trajectory_only();
    }
    let cfg = train_config(c);
    let mut t = DiffusionTrainer::new(&model_cfg, &cfg)?;
    if c.resume {
        t.resume(&c.out)?;
    }
    let cache = if from_recordings {
        let enc = load_encoders(a, &model_cfg)?;
        let key = recordings_cache_key(a, &enc)?;
        match DiffusionCache::load(&c.out, "dataset-cache", &key, &Device::Cpu)? {
            Some(cache) => {
                eprintln!(
                    "{} cached windows from {}",
                    cache.len(),
                    c.out.join("dataset-cache.json").display()
                );
                cache
            }
            None => {
                let cache = recordings_cache(a, &enc)?;
                cache.save(&c.out, "dataset-cache", key)?;
                cache
            }
        }
    } else {
        let key = serde_json::json!({ "source": "toy-tjunction", "n": c.toy, "seed": c.seed });
        match DiffusionCache::load(&c.out, "dataset-cache", &key, &Device::Cpu)? {
            Some(cache) => cache,
            None => {
                let cases = egonav_model::toy::tjunction_cases(c.toy, 0.7, c.seed);
                let cache = egonav_model::toy::cache_of(&cases, &Device::Cpu)?;
                cache.save(&c.out, "dataset-cache", key)?;
                cache
            }
        }
    };
    let m = run_steps(&mut t, &c.out, "diffusion loss", &cfg, c.quiet, |t| Ok(t.step(&cache)?))?;
    println!("diffusion: {} steps, checkpoint {}", m.step, c.out.display());
    if !from_recordings && !a.trajectory_only {
        let test = egonav_model::toy::tjunction_cases(12, 0.7, c.seed.wrapping_add(1000));
        let r = egonav_model::toy::evaluate(&t.inference_model()?, &test, 40, Some(1.0), 7)?;
        println!("toy check: {}", serde_json::to_string(&r)?);
    }
    Ok(())
}
