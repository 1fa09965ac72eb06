//! `egonav bench sampler`: trajectories per second of the hybrid sampler.

use egonav_model::HybridConfig;

/// Sampler benchmark options.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configurations to time (presets or JSON files).
    #[arg(long, value_delimiter = ',', default_value = "bench,paper")]
    configs: Vec<String>,
    /// Trajectories per sampler call.
    #[arg(long, default_value_t = 64)]
    samples: usize,
    /// DDIM skip steps.
    #[arg(long, default_value_t = 5)]
    ddim: usize,
    /// Consecutive DDPM steps.
    #[arg(long, default_value_t = 5)]
    ddpm: usize,
    /// Guidance scale (batched classifier-free guidance); `--no-cfg` to run conditioned only.
    #[arg(long, default_value_t = 2.0)]
    guidance: f64,
    /// Run the conditioned model alone (batch = samples).
    #[arg(long)]
    no_cfg: bool,
    /// Timed calls per configuration (after one warm-up; the paper config gets 1).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Runs the benchmark.
#[expect(clippy::print_stdout, reason = "CLI output")]
pub fn run(args: Args) -> anyhow::Result<()> {
    let hybrid = HybridConfig::steps(args.ddim, args.ddpm);
    let guidance = (!args.no_cfg).then_some(args.guidance);
    let kernels = egonav_model::measure::kernel_path();
    let cpu = super::bench::cpu_model();
    if !args.json {
        println!(
            "{cpu}: AVX2 {}, AVX-512 {}; GEMM path {}, element-wise kernels {} (chosen at run time)",
            yes_no(kernels.avx2),
            yes_no(kernels.avx512f),
            kernels.gemm,
            kernels.elementwise
        );
    }
    let mut results = Vec::new();
    for name in &args.configs {
        let cfg = super::model::resolve_config(name)?;
        let repeats = if cfg.unet.down_dims.iter().max().copied().unwrap_or(0) >= 512 {
            args.repeats.min(1)
        } else {
            args.repeats
        };
        let r = egonav_model::measure::bench_sampler(&cfg, args.samples, hybrid, guidance, repeats)?;
        if !args.json {
            println!(
                "{:<8} unet {:>6.2}M  {} samples, {}+{} steps, batch {}/step: {:>8.1} ms/call (best {:.1}), {:>7.1} trajectories/s, {:>6.1} GFLOP/s",
                r.config,
                r.unet_params as f64 / 1e6,
                r.samples,
                r.ddim_steps,
                r.ddpm_steps,
                r.batch_per_step,
                r.ms_per_call,
                r.ms_best,
                r.trajectories_per_s,
                r.gflop_per_s
            );
        }
        results.push(r);
    }
    if args.json {
        let threads = rayon::current_num_threads();
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "cpu": cpu, "kernels": kernels, "threads": threads, "results": results })
            )?
        );
    }
    Ok(())
}

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}
