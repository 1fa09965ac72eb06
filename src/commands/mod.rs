//! Subcommands. To add one: a module here with an `Args` struct (clap) and a `run(args)`, a
//! variant in [`Command`], and its arm in [`Cli::run`].

mod bench;
mod bench_loop;
mod bench_render;
mod bench_sampler;
mod drive;
mod eval_offline;
mod eval_pedestrians;
mod eval_steps;
mod model;
mod predictors;
mod progress;
mod record;
mod recording;
mod robot;
mod run;
mod scene;
mod score;
mod serve;
mod sim;
mod suite;
mod train;
mod vm;

/// EgoNav: learned humanoid navigation from human data, and the bench that tests it.
#[derive(Debug, clap::Parser)]
#[command(name = "egonav", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Write, inspect and check recordings (the on-disk format of a walk with a chest rig).
    #[command(subcommand)]
    Recording(recording::Command),
    /// Record human-like walks through generated scenes as training recordings, split
    /// train/val/test by scene and seed (DIR/splits.json), resumable.
    Record(record::Args),
    /// Build the 360° visual memory of a recording at one instant and write it as a PNG.
    Vm(vm::Args),
    /// Score field-trial logs as the paper's Table II (the same code scores bench runs).
    Score(score::Args),
    /// One closed-loop bench episode of a scenario, scored by the safety operator (Table II).
    Run(run::Args),
    /// Run a scenario suite on the bench: report.json, report.md (Table II), junit.xml.
    Suite(suite::SuiteArgs),
    /// Suite reports: merge shards.
    #[command(subcommand)]
    Report(suite::ReportCommand),
    /// Run a suite over a grid of parameters (tuning): a table and a PNG plot per metric.
    Sweep(suite::SweepArgs),
    /// Inspect robot descriptions (URDF): links, joints, mass.
    Robot(robot::Args),
    /// Generate bench scenes from scenes/*.toml and draw top-down maps.
    Scene(scene::Args),
    /// Run the bench world with a simple pilot and look at the camera; serve it over DDS.
    Sim(sim::Args),
    /// Drive a robot over DDS with the stack (the G1: loco API, LowState, ROS 2 camera and
    /// odometry topics), with a watchdog. A real robot's domain needs
    /// --i-am-supervising-a-real-robot.
    Drive(drive::Args),
    /// Model configurations: parameter counts per part.
    Model(model::Args),
    /// Train the VAE, the video backbone or the diffusion model.
    Train(train::Args),
    /// Evaluations (offline Table I on recordings, pedestrian benchmark).
    Eval(eval_pedestrians::Args),
    /// Benchmarks that print their figures.
    #[command(subcommand)]
    Bench(bench::Command),
}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Recording(cmd) => recording::run(cmd),
            Command::Record(args) => record::run(args),
            Command::Vm(args) => vm::run(args),
            Command::Score(args) => score::run(args),
            Command::Run(args) => run::run(args),
            Command::Suite(args) => suite::suite(args),
            Command::Report(cmd) => suite::report(cmd),
            Command::Sweep(args) => suite::sweep(args),
            Command::Robot(args) => robot::run(args),
            Command::Scene(args) => scene::run(args),
            Command::Sim(args) => sim::run(args),
            Command::Drive(args) => drive::run(args),
            Command::Model(a) => model::run(a),
            Command::Train(a) => train::run(a),
            Command::Eval(a) => eval_pedestrians::run(a),
            Command::Bench(cmd) => bench::run(cmd),
        }
    }
}
