//! `egonav model info`: parameter counts of a model configuration or model directory, per part
//! (and which video backbone it runs); `egonav model pack`: a model directory (`models/<name>/`,
//! layout in `egonav_model::bundle`) from the training folders of the diffusion model, the VAE and
//! the conv video backbone, or with DINOv3 weights (referenced, or copied with `--copy-weights`).

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use egonav_model::ModelConfig;
use egonav_model::bundle::VideoSource;
use egonav_model::model::ModelFileConfig;
use egonav_model::vit::{DinoConfig, DinoFileConfig};

/// Inspect model configurations.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(Debug, clap::Subcommand)]
enum ModelCommand {
    /// Parameter count per part (UNet, adapters, VAE, video backbone and its kind).
    Info(InfoArgs),
    /// Build a model directory from training folders (inference weights only) and, for a model
    /// trained on DINOv3 tokens, the DINOv3 weights (referenced from model.json, not copied,
    /// unless --copy-weights).
    Pack(PackArgs),
}

#[derive(Debug, clap::Args)]
struct PackArgs {
    /// Training folder of the diffusion model (`egonav train diffusion --out`).
    #[arg(long)]
    diffusion: PathBuf,
    /// Training folder of the VAE (needed when the model uses the VM).
    #[arg(long)]
    vae: Option<PathBuf>,
    /// Training folder of the conv video backbone (`egonav train video --out`), for a model
    /// with a video branch trained on its tokens.
    #[arg(long, conflicts_with = "dinov3")]
    video: Option<PathBuf>,
    /// DINOv3 weights instead of --video, for a model trained on DINOv3 tokens (`egonav train
    /// diffusion --dinov3`): a safetensors file with Hugging Face or original names, the
    /// official ViT-S/16 unless --dinov3-config. model.json references the file (a relative
    /// path is recorded relative to --out, an absolute one as given) with its size and checksum,
    /// checked at every load; it is not copied unless --copy-weights.
    #[arg(long, value_name = "WEIGHTS.safetensors")]
    dinov3: Option<PathBuf>,
    /// The DINOv3 ViT's `config.json` (transformers) when the weights are not ViT-S/16.
    #[arg(long, requires = "dinov3", value_name = "CONFIG.json")]
    dinov3_config: Option<PathBuf>,
    /// Copy the DINOv3 weights into the model directory (video/dinov3.safetensors; 86 MB for
    /// ViT-S/16) instead of referencing them.
    #[arg(long, requires = "dinov3")]
    copy_weights: bool,
    /// The model directory to write (e.g. `models/bench-office`).
    #[arg(long)]
    out: PathBuf,
    /// Model name (default: the output folder's name).
    #[arg(long)]
    name: Option<String>,
    /// Default futures per cycle.
    #[arg(long, default_value_t = 64)]
    samples: usize,
    /// Default DDIM skip steps.
    #[arg(long, default_value_t = 5)]
    ddim: usize,
    /// Default DDPM steps.
    #[arg(long, default_value_t = 5)]
    ddpm: usize,
    /// Default guidance scale.
    #[arg(long, default_value_t = 2.0)]
    guidance: f64,
    /// Default: the conditioned model alone (no guidance).
    #[arg(long)]
    no_cfg: bool,
}

#[derive(Debug, clap::Args)]
struct InfoArgs {
    /// A preset name (`paper`, `bench`) or a JSON model config file.
    #[arg(long, default_value = "bench")]
    config: String,
    /// A model directory instead: its parts, their checkpoints and parameter counts.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Resolves `--config`: a preset name, else a JSON file.
pub fn resolve_config(name: &str) -> anyhow::Result<ModelConfig> {
    if let Some(cfg) = ModelConfig::preset(name) {
        return Ok(cfg);
    }
    let text = std::fs::read_to_string(name)
        .with_context(|| format!("{name} is neither a preset (paper, bench) nor a readable file"))?;
    let file: ModelFileConfig = serde_json::from_str(&text).with_context(|| format!("parsing {name}"))?;
    file.into_config().map_err(anyhow::Error::msg)
}

/// The DINOv3 configuration of `--dinov3-config FILE` (a transformers `config.json`), or
/// ViT-S/16 without one.
pub fn dinov3_config(file: Option<&Path>) -> anyhow::Result<DinoConfig> {
    let Some(path) = file else {
        return Ok(DinoConfig::vit_small_patch16());
    };
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let cfg: DinoFileConfig = serde_json::from_str(&text)
        .with_context(|| format!("parsing {} (a transformers DINOv3 config.json)", path.display()))?;
    let cfg = cfg.into_config().with_context(|| format!("DINOv3 config {}", path.display()))?;
    cfg.validate()
        .map_err(|(field, reason)| anyhow::anyhow!("DINOv3 config {}: {field}: {reason}", path.display()))?;
    Ok(cfg)
}

/// Runs `egonav model …`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        ModelCommand::Info(a) => match a.model.clone() {
            Some(dir) => info_dir(&dir, a.json),
            None => info(a),
        },
        ModelCommand::Pack(a) => pack(&a),
    }
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn pack(a: &PackArgs) -> anyhow::Result<()> {
    let name = a.name.clone().unwrap_or_else(|| {
        a.out.file_name().map_or_else(|| "model".into(), |n| n.to_string_lossy().to_string())
    });
    let sampler = egonav_model::SamplerDefaults {
        samples: a.samples,
        ddim_steps: a.ddim,
        ddpm_steps: a.ddpm,
        guidance: (!a.no_cfg).then_some(a.guidance),
        ..Default::default()
    };
    let dino = a.dinov3.as_ref().map(|_| dinov3_config(a.dinov3_config.as_deref())).transpose()?;
    let video = match (&a.video, &a.dinov3, &dino) {
        (Some(dir), _, _) => Some(VideoSource::Conv(dir)),
        (None, Some(weights), Some(config)) => {
            Some(VideoSource::DinoV3 { weights, config, copy: a.copy_weights })
        }
        _ => None,
    };
    let b =
        egonav_model::ModelBundle::assemble(&a.out, &name, &a.diffusion, a.vae.as_deref(), video, sampler)?;
    let backbone = b.video_backbone().map_or(String::new(), |k| format!(", video backbone {k}"));
    println!("model {name} written to {} ({} parts{backbone})", a.out.display(), b.parts.len());
    if let Some(egonav_model::bundle::VideoPart::DinoV3(d)) = &b.manifest.parts.video
        && !a.copy_weights
    {
        println!("  the DINOv3 weights are referenced, not copied: {} (keep them there)", d.weights);
    }
    Ok(())
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn info_dir(dir: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let b = egonav_model::ModelBundle::load(dir)?;
    if json {
        let parts: Vec<serde_json::Value> = b
            .parts
            .iter()
            .map(|(n, p)| {
                let mut part = serde_json::json!({
                    "part": n,
                    "checkpoint": p.file.display().to_string(),
                    "step": p.step(),
                    "params": p.params,
                    "tensor_fnv1a": p.tensor_fnv1a,
                });
                if n == "video" {
                    part["backbone"] = b.video_backbone().map(|k| k.as_str()).into();
                }
                part
            })
            .collect();
        let out = serde_json::json!({
            "manifest": b.manifest,
            "model": b.model.config(),
            "video_backbone": b.video_backbone().map(|k| k.as_str()),
            "parts": parts,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        let s = &b.manifest.sampler;
        println!("model {} ({}), config {}", b.manifest.name, dir.display(), b.model.config().name);
        println!(
            "  sampler: {} samples, {} DDIM + {} DDPM steps, guidance {}",
            s.samples,
            s.ddim_steps,
            s.ddpm_steps,
            s.guidance.map_or("off".to_string(), |g| g.to_string())
        );
        match (&b.manifest.parts.video, b.video_backbone()) {
            (Some(egonav_model::bundle::VideoPart::DinoV3(d)), Some(k)) => println!(
                "  video backbone: {k} ({} wide, {} blocks), weights {}",
                d.config.hidden_size, d.config.num_layers, d.weights
            ),
            (_, Some(k)) => println!("  video backbone: {k}"),
            (_, None) => println!("  video backbone: none"),
        }
        for (n, p) in &b.parts {
            let step = p.step().map_or_else(|| "-".to_string(), |s| s.to_string());
            println!("  {n:<10} {:>10} params  step {step:>7}  {}", p.params, p.file.display());
        }
    }
    Ok(())
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn info(args: InfoArgs) -> anyhow::Result<()> {
    let cfg = resolve_config(&args.config)?;
    let parts = egonav_model::measure::param_counts(&cfg)?;
    let total: usize = parts.iter().map(|p| p.params).sum();
    if args.json {
        let mut map = serde_json::Map::new();
        for p in &parts {
            map.insert(p.part.clone(), p.params.into());
        }
        let out = serde_json::json!({
            "config": cfg.name,
            "params": map,
            "total": total,
            "unet_millions": parts.iter().find(|p| p.part == "unet").map_or(0.0, |p| p.params as f64 / 1e6),
            "model": cfg,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("model config {}", cfg.name);
        for p in &parts {
            println!("  {:<20} {:>12}  ({:.2}M)", p.part, p.params, p.params as f64 / 1e6);
        }
        println!("  {:<20} {:>12}  ({:.2}M)", "total", total, total as f64 / 1e6);
    }
    Ok(())
}
