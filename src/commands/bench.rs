//! `egonav bench …`: benchmarks that print figures (never pass/fail on time).

/// Benchmarks.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: BenchCommand,
}

#[derive(Debug, clap::Subcommand)]
enum BenchCommand {
    /// Diffusion sampler throughput (64 samples, 5 DDIM + 5 DDPM steps, batched CFG).
    Sampler(super::bench_sampler::Args),
}

/// Runs `egonav bench …`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        BenchCommand::Sampler(a) => super::bench_sampler::run(a),
    }
}
