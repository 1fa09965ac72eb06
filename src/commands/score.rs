//! `egonav score`: Table II of field-trial logs, computed by the code that scores bench runs.

use std::path::PathBuf;

use egonav_score::{TableII, trial_log};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Trial logs (JSON Lines; the format is documented in `egonav_score::trial_log` and
    /// ARCHITECTURE.md): a header line, odometry lines, takeover lines, an end line.
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// Print one JSON object (the table's rows) instead of Markdown.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut episodes = Vec::new();
    for path in &args.logs {
        episodes.push(trial_log::read(path)?.score);
    }
    let table = TableII::from_episodes(&episodes);
    if args.json {
        println!("{}", serde_json::to_string(&table)?);
    } else {
        print!("{}", table.to_markdown());
    }
    Ok(())
}
