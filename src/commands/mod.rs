//! Subcommands. To add one: a module here with an `Args` struct (clap) and a `run(args)`, a
//! variant in [`Command`], and its arm in [`Cli::run`].

mod bench;
mod bench_sampler;
mod eval_pedestrians;
mod model;
mod train;

/// EgoNav: learned humanoid navigation from human data, and the bench that tests it.
#[derive(Debug, clap::Parser)]
#[command(name = "egonav", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Benchmarks (print figures).
    Bench(bench::Args),
    /// Evaluations (pedestrian benchmark).
    Eval(eval_pedestrians::Args),
    /// Model configurations.
    Model(model::Args),
    /// Train the VAE, the video backbone or the diffusion model.
    Train(train::Args),
}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Bench(a) => bench::run(a),
            Command::Eval(a) => eval_pedestrians::run(a),
            Command::Model(a) => model::run(a),
            Command::Train(a) => train::run(a),
        }
    }
}
