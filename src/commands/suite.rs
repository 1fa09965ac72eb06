//! `egonav suite`, `egonav report merge`, `egonav report compare` and `egonav sweep`: scenario
//! suites on the bench, their reports (`report.json`, `report.md`, `junit.xml`), shards, the paired
//! comparison of two reports and parameter grids.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use egonav_bench::suite::{Comparison, MapLinks, Side, compare, compare_files, junit, markdown};
use egonav_bench::sweep::{Axis, Objective, SweepReport, describe, grid, label};
use egonav_bench::{ObserverFactory, Shard, Suite, SuiteReport, Unobserved, run_suite_observed};
use egonav_fsio::write_atomic;
use indicatif::ProgressBar;

use super::predictors::Factory;
use super::run::{PathArgs, key_values};

#[derive(Debug, clap::Args)]
pub struct SuiteArgs {
    /// The suite file (scenarios/ci.toml, scenarios/field-trials.toml, …).
    suite: PathBuf,
    /// Output folder for report.json, report.md, junit.xml and timing.json.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    run: RunArgs,
    /// Run one shard: `I/N` (0-based), `N` with the index from JOB_COMPLETION_INDEX (Kubernetes
    /// Indexed Jobs) or SLURM_ARRAY_TASK_ID (Slurm arrays), or `auto` for both from the
    /// environment (count: EGONAV_SHARD_COUNT or SLURM_ARRAY_TASK_COUNT).
    #[arg(long)]
    shard: Option<String>,
    /// A baseline report.json of the same suite: compare episode by episode (compare.md,
    /// compare.json) and exit non-zero on a significant regression larger than the suite's
    /// tolerance.
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// Override a scenario key in every scenario, e.g. `--param stack.samples=32` (repeatable).
    #[arg(long = "param", value_name = "KEY=VALUE")]
    params: Vec<String>,
    #[command(flatten)]
    paths: PathArgs,
    /// Write a rerun recording of every episode into this folder
    /// (`NNN-SCENARIO-seedS-rR.rrd`; see `egonav run --rrd`).
    #[arg(long = "rrd", alias = "record", value_name = "DIR")]
    record: Option<PathBuf>,
}

/// How episodes run, shared by `suite` and `sweep`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct RunArgs {
    /// Episodes run at once (each on its own thread; the stack's own work shares the pool).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=256))]
    jobs: u32,
    /// Repeats of every (scenario, seed), overriding the suite's.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1000))]
    repeat: Option<u32>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Debug, clap::Subcommand)]
pub enum ReportCommand {
    /// Join the report.json files of a suite's shards into the whole suite's report.
    Merge(MergeArgs),
    /// Compare two reports of one suite episode by episode: per category and in total, the change
    /// with its paired 95% interval and a verdict; exits non-zero on a significant regression
    /// larger than the new report's tolerance.
    Compare(CompareArgs),
}

#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    /// The base report.json.
    base: PathBuf,
    /// The new report.json.
    new: PathBuf,
    /// Write compare.md and compare.json into this folder.
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The shards' report.json files.
    #[arg(required = true, num_args = 1..)]
    reports: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// A baseline report.json to compare with (as `egonav suite --baseline`).
    #[arg(long)]
    baseline: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// The suite file.
    suite: PathBuf,
    /// An axis of the grid: `KEY=V1,V2,…` (repeatable), e.g.
    /// `--param stack.rhc.momentum_weight=0,0.5,1,2 --param stack.rhc.latency_compensation=true,false`.
    #[arg(long = "param", value_name = "KEY=V1,V2,…", required = true)]
    params: Vec<String>,
    /// Output folder: one report folder per point, sweep.json, sweep.md, a PNG per metric.
    #[arg(long)]
    out: PathBuf,
    /// What the best point is chosen by (lowest wins): interventions_per_min,
    /// cluster_switches_per_min or yaw_reversals_per_min (momentum), path_off_m or path_off_1s_m
    /// (latency compensation: off the plan's path), tracking_m or tracking_1s_m (off the plan's
    /// timed point), latency_error_ms, command_jerk_m_s3.
    #[arg(long, default_value = "interventions_per_min", value_parser = Objective::parse)]
    objective: Objective,
    /// Keep the points already run: a point whose folder holds a report.json of this suite's
    /// episodes is read instead of run again (an interrupted sweep goes on where it stopped).
    #[arg(long)]
    resume: bool,
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    paths: PathArgs,
}

fn progress(total: usize, quiet: bool, what: &str) -> ProgressBar {
    super::progress::bar(total as u64, quiet, "episodes", what)
}

/// Writes report.json, report.md and junit.xml of `report`, and with a baseline compare.md and
/// compare.json.
fn write_report(
    out: &Path,
    report: &SuiteReport,
    baseline: Option<&(Comparison, MapLinks)>,
    figures: &[(String, String)],
) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    write_atomic(&out.join("report.json"), &report.to_json())?;
    let against = baseline.map(|(c, l)| (c, l));
    write_atomic(&out.join("report.md"), &markdown(report, against, figures))?;
    write_atomic(&out.join("junit.xml"), &junit(report, baseline.map(|b| &b.0)))?;
    if let Some((comparison, links)) = baseline {
        write_compare(out, comparison, links)?;
    }
    Ok(())
}

/// compare.md and compare.json.
fn write_compare(out: &Path, comparison: &Comparison, links: &MapLinks) -> anyhow::Result<()> {
    let md = format!("# Comparison of `{}` reports\n\n{}", comparison.suite, comparison.markdown(links, "#"));
    write_atomic(&out.join("compare.md"), &md)?;
    write_atomic(&out.join("compare.json"), &comparison.to_json())?;
    Ok(())
}

/// Draws each episode's map (`egonav_viz::maps::episode_map`) into `out/maps/`; the captions and
/// paths (relative to `out`) for `report.md`.
fn write_maps(out: &Path, suite: &Suite, report: &SuiteReport) -> anyhow::Result<Vec<(String, String)>> {
    let entry_of: std::collections::BTreeMap<usize, usize> =
        suite.episodes().into_iter().map(|(e, id)| (id.index, e)).collect();
    let dir = out.join("maps");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut figures = Vec::new();
    for episode in &report.episodes {
        let Some(entry) = entry_of.get(&episode.id.index).and_then(|&e| suite.entries.get(e)) else {
            continue;
        };
        let scene = entry.scenario.scene(episode.id.seed)?;
        let img = egonav_viz::maps::episode_map(&scene, episode);
        let file = episode.id.map_file();
        egonav_viz::figures::save_png_atomic(&img, &out.join(&file))?;
        figures.push((episode.id.label(), file));
    }
    Ok(figures)
}

/// Prints the table and the verdict; an error when episodes failed or metrics regressed.
fn verdict(out: &Path, report: &SuiteReport, baseline: Option<&Comparison>) -> anyhow::Result<()> {
    println!("{}", report.table.to_markdown());
    if !report.faults.is_empty() {
        println!("{}", egonav_bench::faults::measure::fault_markdown(&report.faults, report.panics()));
    }
    if let Some(c) = baseline {
        println!(
            "{}",
            c.markdown(
                &MapLinks::from_dir(Path::new("."), Path::new(&c.base_report), Path::new(&c.new_report)),
                "##"
            )
        );
    }
    println!("report: {}", out.join("report.md").display());
    for f in &report.failures {
        eprintln!("episode {} failed: {}", f.id.label(), f.error);
    }
    let regressed = baseline.map(Comparison::failure_lines).unwrap_or_default();
    for line in &regressed {
        eprintln!("{line}");
    }
    anyhow::ensure!(report.failures.is_empty(), "{} episode(s) failed to run", report.failures.len());
    anyhow::ensure!(
        report.safe_stops_in_time(),
        "a safe stop after a fault came late or not at all (see the fault table)"
    );
    anyhow::ensure!(
        regressed.is_empty(),
        "{} metric(s) regressed significantly against the baseline, beyond the tolerance",
        regressed.len()
    );
    Ok(())
}

/// Writes the report of a run (`report.json` into `out`), compared with `baseline` when given;
/// a baseline the run cannot be compared with is an error after the report is written.
fn write_with_baseline(
    out: &Path,
    report: &SuiteReport,
    baseline: Option<&Path>,
    figures: &[(String, String)],
) -> anyhow::Result<Option<Comparison>> {
    let Some(path) = baseline else {
        write_report(out, report, None, figures)?;
        return Ok(None);
    };
    // The links to the maps are relative to `out`, which must exist to resolve them.
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let new_path = out.join("report.json");
    let compared = SuiteReport::read(path).and_then(|base| {
        compare(Side { path, report: &base }, Side { path: &new_path, report }, &report.tolerance)
    });
    match compared {
        Ok(comparison) => {
            let links = MapLinks::from_dir(out, path, &new_path);
            let both = (comparison, links);
            write_report(out, report, Some(&both), figures)?;
            Ok(Some(both.0))
        }
        Err(e) => {
            write_report(out, report, None, figures)?;
            Err(anyhow::Error::new(e).context(format!("--baseline {}", path.display())))
        }
    }
}

fn load_suite(
    path: &Path,
    params: &[(String, String)],
    repeat: Option<u32>,
    paths: &PathArgs,
) -> anyhow::Result<Suite> {
    let mut suite = Suite::load_in(path, params, &paths.roots(path)?)?;
    if let Some(r) = repeat {
        suite.repeats = r;
    }
    Ok(suite)
}

fn run_with_progress(
    suite: &Suite,
    shard: Option<Shard>,
    jobs: u32,
    quiet: bool,
    what: &str,
    observers: &dyn ObserverFactory,
) -> anyhow::Result<(SuiteReport, serde_json::Value)> {
    let total = suite.episodes().iter().filter(|(_, id)| shard.is_none_or(|s| s.contains(id.index))).count();
    let bar = progress(total, quiet, what);
    let wall = Instant::now();
    let factory = Factory::default();
    let (report, timings) =
        run_suite_observed(suite, shard, jobs as usize, &factory, observers, &|id, outcome| {
            if let Err(e) = outcome {
                bar.println(format!("episode {} failed: {e}", id.label()));
            }
            bar.inc(1);
        })?;
    bar.finish_and_clear();
    let sim_s: f64 = timings.iter().map(|(_, t)| t.sim_s).sum();
    let wall_s = wall.elapsed().as_secs_f64();
    let timing = serde_json::json!({
        "jobs": jobs,
        "wall_s": wall_s,
        "sim_s": sim_s,
        "realtime_factor": if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        "episodes": timings.iter().map(|(id, t)| serde_json::json!({
            "episode": id.label(), "wall_s": t.wall_s, "predictor_s": t.predictor_s,
            "sim_s": t.sim_s, "predictions": t.predictions, "realtime_factor": t.realtime_factor(),
        })).collect::<Vec<_>>(),
    });
    Ok((report, timing))
}

pub fn suite(args: SuiteArgs) -> anyhow::Result<()> {
    let params = key_values(&args.params)?;
    let suite = load_suite(&args.suite, &params, args.run.repeat, &args.paths)?;
    let shard = args
        .shard
        .as_deref()
        .map(|s| Shard::parse(s, &|name| std::env::var(name).ok()))
        .transpose()
        .map_err(|e| anyhow::anyhow!("--shard: {e}"))?;
    let recordings = args.record.as_deref().map(egonav_viz::episode::EpisodeRecordings::new);
    let observers: &dyn ObserverFactory = match &recordings {
        Some(r) => r,
        None => &Unobserved,
    };
    let (report, timing) =
        run_with_progress(&suite, shard, args.run.jobs, args.run.quiet, &suite.name, observers)?;
    let maps = write_maps(&args.out, &suite, &report)?;
    let comparison = write_with_baseline(&args.out, &report, args.baseline.as_deref(), &maps)?;
    write_atomic(&args.out.join("timing.json"), &format!("{timing:#}\n"))?;
    if let Some(s) = shard {
        println!(
            "shard {}/{}: {} of {} episodes",
            s.index,
            s.count,
            report.episodes.len(),
            report.episodes_total
        );
    }
    println!(
        "{} episodes, {:.1} simulated min in {:.1} s wall (real-time factor {:.2}, --jobs {})",
        report.episodes.len(),
        timing["sim_s"].as_f64().unwrap_or(0.0) / 60.0,
        timing["wall_s"].as_f64().unwrap_or(0.0),
        timing["realtime_factor"].as_f64().unwrap_or(0.0),
        args.run.jobs
    );
    verdict(&args.out, &report, comparison.as_ref())
}

pub fn report(cmd: ReportCommand) -> anyhow::Result<()> {
    match cmd {
        ReportCommand::Merge(args) => {
            let parts = args
                .reports
                .iter()
                .map(|p| SuiteReport::read(p).map(|r| (p.clone(), r)))
                .collect::<Result<Vec<_>, _>>()?;
            let report = SuiteReport::merge(parts)?;
            let comparison = write_with_baseline(&args.out, &report, args.baseline.as_deref(), &[])?;
            verdict(&args.out, &report, comparison.as_ref())
        }
        ReportCommand::Compare(args) => {
            let comparison = compare_files(&args.base, &args.new)?;
            if let Some(out) = &args.out {
                std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            }
            let here = args.out.as_deref().unwrap_or(Path::new("."));
            let links = MapLinks::from_dir(here, &args.base, &args.new);
            println!(
                "# Comparison of `{}` reports\n\n{}",
                comparison.suite,
                comparison.markdown(&links, "#")
            );
            if let Some(out) = &args.out {
                write_compare(out, &comparison, &links)?;
            }
            let regressed = comparison.failure_lines();
            for line in &regressed {
                eprintln!("{line}");
            }
            anyhow::ensure!(
                regressed.is_empty(),
                "{} metric(s) regressed significantly, beyond the tolerance",
                regressed.len()
            );
            Ok(())
        }
    }
}

pub fn sweep(args: SweepArgs) -> anyhow::Result<()> {
    let axes = args
        .params
        .iter()
        .map(|p| Axis::parse(p))
        .collect::<Result<Vec<_>, _>>()
        .map_err(anyhow::Error::msg)?;
    let points = grid(&axes);
    // Validate every point before running any.
    let suites = points
        .iter()
        .map(|p| load_suite(&args.suite, p, args.run.repeat, &args.paths))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut runs = Vec::with_capacity(points.len());
    for (i, (point, suite)) in points.iter().zip(&suites).enumerate() {
        let folder = label(point);
        let dir = args.out.join(&folder);
        if args.resume
            && let Some(report) = resumed(&dir, suite)?
        {
            if !args.run.quiet {
                eprintln!("point {}/{} {folder}: kept from {}", i + 1, points.len(), dir.display());
            }
            runs.push((point.clone(), report));
            continue;
        }
        let what = format!("point {}/{} {folder}", i + 1, points.len());
        let (report, timing) =
            run_with_progress(suite, None, args.run.jobs, args.run.quiet, &what, &Unobserved)?;
        let maps = write_maps(&dir, suite, &report)?;
        write_report(&dir, &report, None, &maps)?;
        write_atomic(&dir.join("timing.json"), &format!("{timing:#}\n"))?;
        runs.push((point.clone(), report));
    }
    let runs: Vec<_> = runs.iter().map(|(p, r)| (p.clone(), r)).collect();
    let sweep = SweepReport::new(&args.suite.display().to_string(), &axes, args.objective, &runs)?;
    write_atomic(&args.out.join("sweep.json"), &format!("{}\n", serde_json::to_string_pretty(&sweep)?))?;
    let mut figures = Vec::new();
    let mut metrics = vec![
        ("interventions_per_min", "Interventions/min (95% intervals)".to_string()),
        ("autonomous_pct", "Autonomous time % (95% intervals)".to_string()),
        ("distance_m", "Distance (m)".to_string()),
    ];
    if args.objective != Objective::InterventionsPerMin {
        metrics.push((args.objective.name(), format!("{}, 95%", args.objective.title())));
    }
    for (metric, title) in metrics {
        let file = format!("sweep-{metric}.png");
        let img = egonav_viz::figures::line_plot(&title, &axes[0].key, &sweep_series(&sweep, metric));
        egonav_viz::figures::save_png_atomic(&img, &args.out.join(&file))?;
        figures.push(file);
    }
    let md = sweep.markdown(&figures);
    write_atomic(&args.out.join("sweep.md"), &md)?;
    print!("{md}");
    println!("sweep: {}", args.out.join("sweep.md").display());
    Ok(())
}

/// The report of a point run before, when `dir` holds a whole run of `suite` with this point's
/// settings (the same suite identity: its scenarios after every override, and seeds;
/// `--resume`); `None` when there is none or some of its episodes failed (the point runs again);
/// an error when it is of anything else.
fn resumed(dir: &Path, suite: &Suite) -> anyhow::Result<Option<SuiteReport>> {
    let path = dir.join("report.json");
    if !path.is_file() {
        return Ok(None);
    }
    let report = SuiteReport::read(&path)?;
    if !report.failures.is_empty() {
        return Ok(None);
    }
    anyhow::ensure!(
        report.suite_identity == suite.identity() && report.shard.is_none(),
        "{}: --resume: this report is of another suite or other settings (identity {}, this point's {}{}); \
         remove its folder to run the point again",
        path.display(),
        report.suite_identity,
        suite.identity(),
        if report.shard.is_some() { ", and it is one shard" } else { "" }
    );
    Ok(Some(report))
}

/// One line per combination of the other axes, x = the first axis's value (its position when
/// not a number), y = the metric of the total row with its interval as an error bar.
fn sweep_series(sweep: &SweepReport, metric: &str) -> Vec<egonav_viz::figures::Series> {
    let mut series: Vec<egonav_viz::figures::Series> = Vec::new();
    for (p, (y, interval)) in sweep.points.iter().zip(sweep.metric(metric)) {
        let name = describe(&p.point[1..], " ");
        let first = &p.point[0].1;
        let x = first
            .parse::<f64>()
            .unwrap_or_else(|_| sweep.axes[0].values.iter().position(|v| v == first).unwrap_or(0) as f64);
        match series.iter_mut().find(|s| s.name == name) {
            Some(s) => {
                s.points.push((x, y));
                s.intervals.push(interval);
            }
            None => series.push(egonav_viz::figures::Series {
                name,
                points: vec![(x, y)],
                intervals: vec![interval],
            }),
        }
    }
    series
}
