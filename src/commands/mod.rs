//! Subcommands. To add one: a module here with an `Args` struct (clap) and a `run(args)`, a
//! variant in [`Command`], and its arm in [`Cli::run`].

/// EgoNav: learned humanoid navigation from human data, and the bench that tests it.
#[derive(Debug, clap::Parser)]
#[command(name = "egonav", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {}
    }
}
