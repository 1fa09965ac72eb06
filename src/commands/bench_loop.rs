//! `egonav bench loop`: the closed loop's real-time factor (simulated seconds per wall second) on
//! this machine, with the shipped default model and the paper's sampling unless told otherwise.

use std::path::PathBuf;

use egonav_bench::{EpisodeId, run_episode, run_episode_observed};

use super::predictors::Factory;
use super::run::{PathArgs, key_values, load_scenario};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scenario to run.
    #[arg(long, default_value = "scenarios/office.toml")]
    scenario: PathBuf,
    /// Simulated seconds.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Override a scenario key (repeatable), e.g. `--param stack.predictor=constant-velocity`.
    #[arg(long = "param", value_name = "KEY=VALUE")]
    params: Vec<String>,
    #[command(flatten)]
    paths: PathArgs,
    /// Also measure the cost of a rerun recording: run the episode a second time recording it to
    /// this file, and print both wall times and the recording's share.
    #[arg(long = "rrd", alias = "record", value_name = "FILE.rrd")]
    record: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds > 0.0,
        "--seconds {} must be positive",
        args.seconds
    );
    let mut params = key_values(&args.params)?;
    params.insert(0, ("duration_s".into(), args.seconds.to_string()));
    let scenario = load_scenario(&args.scenario, &params, &args.paths)?;
    let id = EpisodeId { index: 0, scenario: scenario.name.clone(), seed: scenario.seed, repeat: 0 };
    let (result, timing) = run_episode(&scenario, id.clone(), &Factory::default())?;
    let recording = match &args.record {
        Some(file) => {
            let mut recorder = egonav_viz::episode::Recorder::create(file, &id.label())?;
            let (recorded, with) = run_episode_observed(&scenario, id, &Factory::default(), &mut recorder)?;
            anyhow::ensure!(recorded == result, "the recorded episode differs from the plain one");
            let bytes = std::fs::metadata(file)?.len();
            Some(serde_json::json!({
                "file": file.display().to_string(),
                "wall_s": with.wall_s,
                "overhead_pct": 100.0 * (with.wall_s - timing.wall_s) / timing.wall_s,
                "megabytes": bytes as f64 / 1e6,
                "megabytes_per_sim_min": bytes as f64 / 1e6 / (timing.sim_s / 60.0),
            }))
        }
        None => None,
    };
    let per_prediction_ms =
        if timing.predictions > 0 { 1e3 * timing.predictor_s / timing.predictions as f64 } else { 0.0 };
    let rest_s = timing.wall_s - timing.predictor_s;
    let per = |s: f64| if timing.predictions > 0 { 1e3 * s / timing.predictions as f64 } else { 0.0 };
    let out = serde_json::json!({
        "scenario": scenario.name,
        "predictor": result.predictor,
        "threads": rayon::current_num_threads(),
        "sim_s": timing.sim_s,
        "wall_s": timing.wall_s,
        "realtime_factor": timing.realtime_factor(),
        "predictions": timing.predictions,
        "predictor_s": timing.predictor_s,
        "per_prediction_ms": per_prediction_ms,
        "vm_s": timing.vm_s,
        "encoders_s": timing.encoders_s,
        "sampler_s": timing.sampler_s,
        "assess_s": timing.assess_s,
        "per_prediction": {
            "vm_ms": per(timing.vm_s),
            "encoders_ms": per(timing.encoders_s),
            "sampler_ms": per(timing.sampler_s),
            "assess_ms": per(timing.assess_s),
        },
        "world_and_stack_s": rest_s,
        "world_and_stack_per_sim_s": if timing.sim_s > 0.0 { rest_s / timing.sim_s } else { 0.0 },
        "recording": recording,
    });
    if args.json {
        println!("{out}");
    } else {
        println!(
            "closed loop  {} with {}: {:.1} s simulated in {:.1} s wall, real-time factor {:.2} ({} threads)",
            scenario.name,
            result.predictor,
            timing.sim_s,
            timing.wall_s,
            timing.realtime_factor(),
            rayon::current_num_threads()
        );
        println!(
            "predictor    {} predictions, {:.0} ms each ({:.1} s in all)",
            timing.predictions, per_prediction_ms, timing.predictor_s
        );
        println!(
            "per prediction: VM + obstacle index {:.0} ms, encoders {:.0} ms, sampler {:.0} ms, \
             assessment (filter, clusters) {:.0} ms",
            per(timing.vm_s),
            per(timing.encoders_s),
            per(timing.sampler_s),
            per(timing.assess_s)
        );
        println!("world+stack  {:.1} s (rendering, physics, operator, VM, controller)", rest_s);
        if let Some(r) = &recording {
            println!(
                "recording    {:.1} s wall with it, {:+.1}% ({:.1} MB, {:.1} MB per simulated min) to {}",
                r["wall_s"].as_f64().unwrap_or(0.0),
                r["overhead_pct"].as_f64().unwrap_or(0.0),
                r["megabytes"].as_f64().unwrap_or(0.0),
                r["megabytes_per_sim_min"].as_f64().unwrap_or(0.0),
                r["file"].as_str().unwrap_or("")
            );
        }
    }
    Ok(())
}
