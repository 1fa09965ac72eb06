//! `egonav model info`: parameter counts of a model configuration or model directory, per part;
//! `egonav model pack`: a model directory (`models/<name>/`, layout in `egonav_model::bundle`)
//! from the training folders of the diffusion model, the VAE and the video backbone.

use std::path::PathBuf;

use anyhow::Context as _;
use egonav_model::ModelConfig;
use egonav_model::model::ModelFileConfig;

/// Inspect model configurations.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: ModelCommand,
}

#[derive(Debug, clap::Subcommand)]
enum ModelCommand {
    /// Parameter count per part (UNet, adapters, VAE, video backbone).
    Info(InfoArgs),
    /// Build a model directory from training folders (inference weights only).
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
    /// Training folder of the video backbone (needed when the model uses video).
    #[arg(long)]
    video: Option<PathBuf>,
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
    let b = egonav_model::ModelBundle::assemble(
        &a.out,
        &name,
        &a.diffusion,
        a.vae.as_deref(),
        a.video.as_deref(),
        sampler,
    )?;
    println!("model {name} written to {} ({} parts)", a.out.display(), b.parts.len());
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
                serde_json::json!({
                    "part": n,
                    "checkpoint": p.manifest_path.display().to_string(),
                    "step": p.manifest.step,
                    "params": p.params,
                })
            })
            .collect();
        let out = serde_json::json!({ "manifest": b.manifest, "model": b.model.config(), "parts": parts });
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
        for (n, p) in &b.parts {
            println!(
                "  {n:<10} {:>10} params  step {:>7}  {}",
                p.params,
                p.manifest.step,
                p.manifest_path.display()
            );
        }
    }
    Ok(())
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn info(args: InfoArgs) -> anyhow::Result<()> {
    let cfg = resolve_config(&args.config)?;
    let parts = egonav_model::bench::param_counts(&cfg)?;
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
