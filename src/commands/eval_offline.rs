//! `egonav eval offline --data DIR... --model DIR`: the paper's Table I (offline evaluation) on
//! held-out recordings. Every sample window of the recordings (every `--every`-th) is predicted
//! by each row's predictor; the metrics are `egonav_policy::metrics` (definitions there): the
//! collision-free score against the window's own VM (static classes, the paper's KD-tree query),
//! smoothness against the ground-truth future, Best of 1 (the first draw) and Best of K (the
//! first `--samples` draws).
//!
//! Rows: ground truth; the model; the model with its video branch off (null embedding: the
//! paper's "w/o DINOv3", same checkpoint); a trajectory-only model (`--trajectory-only-model`);
//! constant velocity (`egonav_stack::ConstantVelocity`).

use std::path::PathBuf;

use anyhow::Context as _;

use egonav_data::windows::{Window, for_each_window, window_plan};
use egonav_policy::metrics::{RowAccumulator, TableRow};
use egonav_policy::{LearnedPredictor, PredictorOverrides, load_predictor};
use egonav_stack::{ConstantVelocity, PredictionInput, Predictor as _};

/// Offline evaluation options.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Recording directories to evaluate on (held out from training).
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Model directory (`egonav model pack`).
    #[arg(long)]
    model: PathBuf,
    /// A trajectory-only model directory, for the "w/o VM or DINO" row.
    #[arg(long)]
    trajectory_only_model: Option<PathBuf>,
    /// Futures drawn per window and row (Best of K uses them all; the paper's K = 15).
    #[arg(long, default_value_t = 15)]
    samples: usize,
    /// Evaluate every n-th window only (default: 1, or with `--max-windows` a stride that
    /// spreads the windows over all the recordings).
    #[arg(long)]
    every: Option<usize>,
    /// Stop after this many windows.
    #[arg(long)]
    max_windows: Option<usize>,
    /// Seed of the samplers (window w uses cycle w).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Write a rerun recording of the evaluated windows (VM, past, true future, each row's
    /// futures) to this file, a step of the `window` timeline per window.
    #[arg(long = "rrd", alias = "record", value_name = "FILE.rrd")]
    record: Option<PathBuf>,
}

/// One row's predictor.
enum RowPredictor {
    Truth,
    Learned(LearnedPredictor),
    ConstantVelocity(ConstantVelocity),
}

/// Runs the evaluation.
#[expect(clippy::print_stdout, reason = "CLI output")]
pub fn run(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.samples > 0, "--samples must be at least 1");
    let plan = window_plan(&args.data, args.every, args.max_windows)?;
    let k = args.samples;
    let ov = PredictorOverrides { samples: Some(k), ..Default::default() };
    let full = load_predictor(&args.model, &ov, args.seed)?;
    let mut rows: Vec<(String, RowPredictor, RowAccumulator)> = vec![
        ("GT".into(), RowPredictor::Truth, RowAccumulator::new(1)),
        ("Ours".into(), RowPredictor::Learned(full.clone()), RowAccumulator::new(k)),
    ];
    // Wall time of each row's predictor calls, s.
    if full.bundle().has_video() {
        let off = LearnedPredictor::new(
            full.bundle().clone(),
            &PredictorOverrides { video: Some(false), ..ov },
            args.seed,
        )?;
        rows.push(("w/o video features".into(), RowPredictor::Learned(off), RowAccumulator::new(k)));
    }
    if let Some(dir) = &args.trajectory_only_model {
        let p = load_predictor(dir, &ov, args.seed)?;
        anyhow::ensure!(
            !p.bundle().has_vm() && !p.bundle().has_video(),
            "{} is not a trajectory-only model (it uses the VM or video)",
            dir.display()
        );
        rows.push(("w/o VM or video (traj only)".into(), RowPredictor::Learned(p), RowAccumulator::new(k)));
    }
    let mut cv = ConstantVelocity::new(args.seed);
    cv.samples = k;
    rows.push(("Constant velocity".into(), RowPredictor::ConstantVelocity(cv), RowAccumulator::new(k)));

    let mut seconds = vec![0f64; rows.len()];
    let limit = args.max_windows.unwrap_or(usize::MAX);
    let bar = super::progress::bar(plan.count as u64, args.quiet, "windows", "eval offline");
    let mut recorder = args.record.as_deref().map(egonav_viz::eval::EvalRecorder::create).transpose()?;
    let evaluated = for_each_window(&args.data, plan.stride, limit, |window| -> anyhow::Result<()> {
        let Window { index: w, recording, sample: s, obstacles } = window;
        let mut visit = || -> anyhow::Result<()> {
            bar.inc(1);
            let input = PredictionInput {
                observed_at: s.t,
                world_from_ego: *s.vm.world_from_ego(),
                past: &s.past,
                vm: &s.vm,
                latest_frame: None,
            };
            let mut drawn: Vec<(&str, Vec<egonav_core::Trajectory>)> = Vec::new();
            for ((name, pred, acc), secs) in rows.iter_mut().zip(seconds.iter_mut()) {
                let start = std::time::Instant::now();
                let futures = match pred {
                    RowPredictor::Truth => Ok(vec![s.future.clone()]),
                    RowPredictor::Learned(p) => p.predict_buffers(&s.past, &s.vm, Some(&s.rgb), w),
                    RowPredictor::ConstantVelocity(p) => p.predict(&input),
                };
                *secs += start.elapsed().as_secs_f64();
                let futures = futures.map_err(anyhow::Error::from).with_context(|| format!("row {name}"))?;
                acc.add(&obstacles, &futures, &s.future)
                    .map_err(anyhow::Error::msg)
                    .with_context(|| format!("row {name}"))?;
                if recorder.is_some() && !matches!(pred, RowPredictor::Truth) {
                    drawn.push((name.as_str(), futures));
                }
            }
            if let Some(r) = &mut recorder {
                let rows: Vec<(&str, &[egonav_core::Trajectory])> =
                    drawn.iter().map(|(n, f)| (*n, f.as_slice())).collect();
                r.window(w, s.t, &s.vm, &s.past, &s.future, &rows)?;
            }
            Ok(())
        };
        visit().with_context(|| format!("window {w} of {}", recording.display()))
    })?;
    bar.finish_and_clear();
    anyhow::ensure!(evaluated > 0, "the recordings hold no complete 10 s window to evaluate");
    if let Some(r) = recorder {
        r.finish()?;
    }
    let table: Vec<(String, TableRow, f64)> = rows
        .iter()
        .zip(&seconds)
        .filter_map(|((n, _, acc), s)| acc.finish().map(|r| (n.clone(), r, 1e3 * s / evaluated as f64)))
        .collect();
    if args.json {
        let json_f = |v: f64| if v.is_finite() { serde_json::json!(v) } else { serde_json::json!("inf") };
        let rows: Vec<serde_json::Value> = table
            .iter()
            .map(|(n, r, ms)| {
                serde_json::json!({
                    "ms_per_window": ms,
                    "row": n,
                    "collision_free": r.collision,
                    "smoothness": json_f(r.smoothness),
                    "best_of_1": r.best_of_1,
                    "best_of_k": r.best_of_k,
                    "windows": r.windows,
                })
            })
            .collect();
        let out = serde_json::json!({
            "model": full.bundle().manifest.name,
            "k": k,
            "sampler": {
                "ddim_steps": full.options().hybrid.ddim_steps,
                "ddpm_steps": full.options().hybrid.ddpm_steps,
                "guidance": full.options().guidance,
            },
            "windows": evaluated,
            "rows": rows,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "offline evaluation of {} on {evaluated} windows ({} recordings), K = {k}",
            full.bundle().manifest.name,
            args.data.len()
        );
        println!("| {:<28} | Collision ↑ | Smoothness ↑ | Best of 1 ↓ | Best of {k} ↓ | ms/window |", "");
        println!("|{:-<30}|{:-<13}|{:-<14}|{:-<13}|{:-<14}|{:-<11}|", "", "", "", "", "", "");
        for (n, r, ms) in &table {
            let smooth = if r.smoothness.is_finite() { format!("{:.2}", r.smoothness) } else { "∞".into() };
            let bok = r.best_of_k.map_or("N/A".to_string(), |v| format!("{v:.2}"));
            println!(
                "| {n:<28} | {:>11.1} | {smooth:>12} | {:>11.2} | {bok:>12} | {ms:>9.1} |",
                r.collision, r.best_of_1
            );
        }
    }
    Ok(())
}
