//! `egonav run SCENARIO`: one closed-loop bench episode, scored by the safety operator.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use egonav_bench::paths::AllowedRoots;
use egonav_bench::{
    EpisodeId, EpisodeObserver, EpisodeResult, EpisodeTiming, Scenario, Unobserved, run_episode_observed,
};
use egonav_score::TableII;

use super::predictors::Factory;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    episode: EpisodeArgs,
    /// Draw the episode's map (scene, path, the futures taken every 5 s, interventions) to this PNG.
    #[arg(long, value_name = "FILE.png")]
    map: Option<PathBuf>,
    /// Write a rerun recording of the episode (scene, robot, camera images, visual memory, the
    /// 64 futures by cluster, commands, interventions) to this file, for `rerun FILE.rrd`.
    #[arg(long = "rrd", alias = "record", value_name = "FILE.rrd")]
    record: Option<PathBuf>,
    /// Print one JSON object (the episode's result) instead of text.
    #[arg(long)]
    json: bool,
}

/// Which episode: a scenario with its overrides, seed and repeat; shared by `run` and `sim serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct EpisodeArgs {
    /// The scenario file (scenarios/*.toml).
    scenario: PathBuf,
    /// Scene layout seed (the scenario's own by default).
    #[arg(long)]
    seed: Option<u64>,
    /// Repeat number (feeds the sensor, pedestrian, latency and predictor streams).
    #[arg(long, default_value_t = 0)]
    repeat: u32,
    /// Override a scenario key, e.g. `--param stack.rhc.momentum_weight=0.8` (repeatable).
    #[arg(long = "param", value_name = "KEY=VALUE")]
    params: Vec<String>,
    #[command(flatten)]
    paths: PathArgs,
}

impl EpisodeArgs {
    /// The scenario, checked with its overrides, and the episode's id.
    pub fn load(&self) -> anyhow::Result<(Scenario, EpisodeId)> {
        let scenario = load_scenario(&self.scenario, &key_values(&self.params)?, &self.paths)?;
        let id = EpisodeId {
            index: 0,
            scenario: scenario.name.clone(),
            seed: self.seed.unwrap_or(scenario.seed),
            repeat: self.repeat,
        };
        Ok((scenario, id))
    }
}

/// Where paths inside scenario and suite files may reach, shared by `run`, `suite`, `sweep` and
/// `bench loop` (see `egonav_bench::paths`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PathArgs {
    /// Let paths inside scenario and suite files (scene, latency.file, stack.model, a suite's
    /// scenarios) reach this folder too (repeatable). Without it they are confined to the bench
    /// folder of the file named: the nearest folder above it holding scenes/.
    #[arg(long = "allow-dir", value_name = "DIR")]
    allow_dirs: Vec<PathBuf>,
}

impl PathArgs {
    /// The folders paths inside `file` may reach.
    pub fn roots(&self, file: &Path) -> anyhow::Result<AllowedRoots> {
        let mut roots = AllowedRoots::for_file(file);
        for dir in &self.allow_dirs {
            roots = roots.allow(dir)?;
        }
        Ok(roots)
    }
}

/// Parses `KEY=VALUE` pairs.
pub fn key_values(params: &[String]) -> anyhow::Result<Vec<(String, String)>> {
    params
        .iter()
        .map(|p| {
            p.split_once('=')
                .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
                .filter(|(k, _)| !k.is_empty())
                .with_context(|| format!("--param {p:?}: expected KEY=VALUE"))
        })
        .collect()
}

/// Loads a scenario file with `KEY=VALUE` overrides applied before it is checked.
pub fn load_scenario(path: &Path, params: &[(String, String)], paths: &PathArgs) -> anyhow::Result<Scenario> {
    let mut tree = egonav_bench::scenario::read_toml(path)?;
    for (k, v) in params {
        let value = egonav_bench::scenario::parse_value(v);
        egonav_bench::scenario::set_key(&mut tree, k, value, "--param".as_ref())?;
    }
    Ok(Scenario::from_value_in(tree, path, &paths.roots(path)?)?)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (scenario, id) = args.episode.load()?;
    let mut observer: Box<dyn EpisodeObserver> = match &args.record {
        Some(file) => Box::new(egonav_viz::episode::Recorder::create(file, &id.label())?),
        None => Box::new(Unobserved),
    };
    let (result, timing) = run_episode_observed(&scenario, id, &Factory::default(), observer.as_mut())?;
    if let Some(file) = &args.map {
        let img = egonav_viz::maps::episode_map(&scenario.scene(result.id.seed)?, &result);
        egonav_viz::figures::save_png_atomic(&img, file)?;
    }
    print_episode(&result, &timing, args.json)
}

/// Prints an episode's result as `egonav run` does: one JSON object with `json`, else text and
/// its Table II.
pub fn print_episode(result: &EpisodeResult, timing: &EpisodeTiming, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string(result)?);
        return Ok(());
    }
    let body = if result.backend.is_kinematic() {
        String::new()
    } else {
        format!(", robot body {}", result.backend.name())
    };
    println!(
        "episode     {} ({}), predictor {}{body}, {:.1} s simulated in {:.1} s (real-time factor {:.2})",
        result.id.label(),
        result.score.category.name(),
        result.predictor,
        timing.sim_s,
        timing.wall_s,
        timing.realtime_factor()
    );
    println!(
        "walked      {:.2} m; {} batches over {} ticks",
        result.score.distance_m, result.batches, result.ticks
    );
    let stops: Vec<String> = result.stops.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!("stack stops {}", if stops.is_empty() { "none".to_string() } else { stops.join(", ") });
    for f in &result.faults {
        let at = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.2}"));
        println!(
            "fault       {:7.2} s  {}: {}; bad data {}, stop {} ({}), moving again {}{}",
            f.start_s,
            f.kind.name(),
            f.detail,
            at(f.bad_s),
            at(f.stop_s),
            f.stop_cause.as_deref().unwrap_or("-"),
            at(f.resumed_s),
            if f.intervention { ", intervention" } else { "" }
        );
    }
    println!("interventions {}", result.score.takeovers.len());
    for (i, t) in result.score.takeovers.iter().enumerate() {
        let pos = t.position.map_or(String::new(), |[x, y]| format!(" at ({x:.2}, {y:.2})"));
        let why = result.attributions.get(i).map_or(String::new(), |a| format!(" [{}: {}]", a.stage, a.why));
        println!(
            "  {:7.2} s  {}{}{}{why}",
            t.t,
            t.cause,
            t.hit.as_ref().map_or(String::new(), |h| format!(" ({h})")),
            pos
        );
    }
    let p = &result.plans;
    if p.batches > 0 {
        println!(
            "plans       {} batches, {} with no candidate free by ground truth, {} with none kept by the filter; \
             {} executed, {} overlapping by ground truth, {} switching cluster",
            p.batches, p.none_free_gt, p.none_free_vm, p.executed, p.executed_margin[0], p.cluster_switches
        );
        let [half, one] = p.tracking_m().map(|m| m.map_or("-".into(), |m| format!("{m:.3} m")));
        let [a, b] = egonav_bench::attribution::TRACKING_AFTER_S;
        println!("tracking    off the plan {a} s after it arrived {half}, {b} s after {one} (means)");
        let minutes = result.score.duration_s / 60.0;
        println!(
            "commands    forward jerk {} (mean absolute), {} yaw-rate reversals ({}/min)",
            p.command_jerk_m_s3().map_or("-".into(), |j| format!("{j:.2} m/s³")),
            p.yaw_reversals,
            p.yaw_reversals_per_min(minutes).map_or("-".into(), |r| format!("{r:.2}"))
        );
    }
    println!();
    print!("{}", TableII::from_episodes(std::slice::from_ref(&result.score)).to_markdown());
    Ok(())
}
