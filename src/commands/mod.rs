//! Subcommands. To add one: a module here with an `Args` struct (clap) and a `run(args)`, a
//! variant in [`Command`], and its arm in [`Cli::run`].

mod bench;
mod bench_sampler;
mod model;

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
    /// Model configurations.
    Model(model::Args),
}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Bench(a) => bench::run(a),
            Command::Model(a) => model::run(a),
        }
    }
}
