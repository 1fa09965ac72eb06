//! `egonav`: the command line of the EgoNav navigation stack and its test bench.
//!
//! This binary is the only place that wires the crates together, reads the environment and
//! touches the filesystem on the user's behalf. Each subcommand lives in its own module under
//! `commands/`, with its clap arguments beside its code.

// Printing results is this binary's job.
#![allow(clippy::print_stdout)]

mod commands;
mod figures;

use clap::Parser as _;

fn main() -> std::process::ExitCode {
    let cli = commands::Cli::parse();
    match cli.run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
