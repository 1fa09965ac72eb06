//! Subcommands. To add one: a module here with an `Args` struct (clap) and a `run(args)`, a
//! variant in [`Command`], and its arm in [`Cli::run`].

pub mod bench_render;
pub mod robot;
pub mod scene;
pub mod sim;

/// EgoNav: learned humanoid navigation from human data, and the bench that tests it.
#[derive(Debug, clap::Parser)]
#[command(name = "egonav", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Inspect robot descriptions (URDF): links, joints, mass.
    Robot(robot::Args),
    /// Generate bench scenes from scenes/*.toml and draw top-down maps.
    Scene(scene::Args),
    /// Run the bench world with a simple pilot and look at the camera.
    Sim(sim::Args),
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: Bench,
    },
}

#[derive(Debug, clap::Subcommand)]
enum Bench {
    /// Simulated camera rendering speed (frames/s at 424x240 by default).
    Render(bench_render::Args),
}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Robot(args) => robot::run(args),
            Command::Scene(args) => scene::run(args),
            Command::Sim(args) => sim::run(args),
            Command::Bench { which: Bench::Render(args) } => bench_render::run(args),
        }
    }
}
