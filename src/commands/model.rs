//! `egonav model info`: parameter counts of a model configuration, per part.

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
}

#[derive(Debug, clap::Args)]
struct InfoArgs {
    /// A preset name (`paper`, `bench`) or a JSON model config file.
    #[arg(long, default_value = "bench")]
    config: String,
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
        ModelCommand::Info(a) => info(a),
    }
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
