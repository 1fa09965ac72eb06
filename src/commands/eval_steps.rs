//! `egonav eval steps --data DIR... --model DIR --out DIR`: the hybrid-step sweep of the paper's
//! hybrid-steps figure. Every combination of k DDIM skip steps and m consecutive DDPM steps
//! (0…`--max-ddim` × 0…`--max-ddpm`, 0 + 0 left out) samples the same windows with the same
//! noise seeds, and is scored with the offline metrics of `egonav eval offline`
//! (`egonav_policy::metrics`). Each window's conditions (VM latent, video tokens) and obstacle
//! index are computed once and reused by every combination.
//!
//! Writes `steps.csv` and `steps.json` (one row per combination: metrics and ms per window),
//! `steps.md` (a table per metric, rows = DDPM steps, columns = DDIM steps) and one heatmap PNG
//! per metric (`collision.png`, `smoothness.png`, `best_of_1.png`, `best_of_k.png`).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use egonav_data::windows::{for_each_window, window_plan};
use egonav_fsio::write_atomic;
use egonav_policy::metrics::{RowAccumulator, TableRow};
use egonav_policy::{PredictorOverrides, load_predictor};
use egonav_vm::ObstacleIndex;

use egonav_viz::figures;

/// Hybrid-step sweep options.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Recording directories to evaluate on (held out from training).
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Model directory (`egonav model pack`).
    #[arg(long)]
    model: PathBuf,
    /// Output folder for the table and the heatmaps.
    #[arg(long)]
    out: PathBuf,
    /// Largest number of DDIM skip steps (the sweep runs 0 ..= this).
    #[arg(long, default_value_t = 10)]
    max_ddim: usize,
    /// Largest number of DDPM steps (the sweep runs 0 ..= this).
    #[arg(long, default_value_t = 10)]
    max_ddpm: usize,
    /// Futures drawn per window and combination (Best of K uses them all).
    #[arg(long, default_value_t = 15)]
    samples: usize,
    /// Evaluate every n-th window only (default: a stride that spreads `--max-windows` windows
    /// over all the recordings).
    #[arg(long)]
    every: Option<usize>,
    /// Stop after this many windows.
    #[arg(long, default_value_t = 24)]
    max_windows: usize,
    /// Seed of the samplers (window w uses cycle w in every combination).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// No progress bar or progress lines.
    #[arg(long)]
    quiet: bool,
}

/// One window, prepared once.
struct Window {
    obstacles: ObstacleIndex,
    conditions: egonav_model::Conditions,
    truth: egonav_core::Trajectory,
    cycle: u64,
}

/// One combination's result.
struct Cell {
    ddim: usize,
    ddpm: usize,
    row: TableRow,
    ms_per_window: f64,
}

/// One metric of Table I: file stem, title, lower is better, value.
type Metric = (&'static str, String, bool, fn(&TableRow) -> f64);

/// The metrics of Table I.
fn metrics(k: usize) -> [Metric; 4] {
    [
        ("collision", "Collision-free score (higher is better)".into(), false, |r| r.collision),
        ("smoothness", "Smoothness (higher is better)".into(), false, |r| r.smoothness),
        ("best_of_1", "Best of 1, m (lower is better)".into(), true, |r| r.best_of_1),
        ("best_of_k", format!("Best of {k}, m (lower is better)"), true, |r| r.best_of_k.unwrap_or(f64::NAN)),
    ]
}

/// Runs the sweep.
#[expect(clippy::print_stderr, reason = "progress lines")]
pub fn run(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.samples > 0, "--samples must be at least 1");
    let plan = window_plan(&args.data, args.every, Some(args.max_windows))?;
    anyhow::ensure!(
        args.max_ddim + args.max_ddpm > 0,
        "--max-ddim and --max-ddpm are both 0: nothing to sweep"
    );
    let k = args.samples;
    let predictor = load_predictor(
        &args.model,
        &PredictorOverrides { samples: Some(k), ..Default::default() },
        args.seed,
    )?;
    let base = predictor.options().hybrid;
    // Refuse what the model's schedule cannot run before spending time on windows.
    for (ddim, ddpm) in [(args.max_ddim, args.max_ddpm), (0, args.max_ddpm), (args.max_ddim, 0)] {
        if ddim + ddpm > 0 {
            predictor
                .bundle()
                .model
                .sampler(egonav_model::HybridConfig { ddim_steps: ddim, ddpm_steps: ddpm, ..base })
                .with_context(|| format!("{ddim} DDIM + {ddpm} DDPM steps"))?;
        }
    }

    let mut windows = Vec::new();
    let bar = super::progress::bar(plan.count as u64, args.quiet, "windows", "encoding");
    for_each_window(&args.data, plan.stride, args.max_windows, |w| -> anyhow::Result<()> {
        let (cycle, s, obstacles) = (w.index, w.sample, w.obstacles);
        let conditions = predictor
            .encode(&s.past, &s.vm, Some(&s.rgb))
            .with_context(|| format!("window {cycle} of {}", w.recording.display()))?;
        windows.push(Window { obstacles, conditions, truth: s.future.clone(), cycle });
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    anyhow::ensure!(!windows.is_empty(), "the recordings hold no complete 10 s window to evaluate");

    let combos: Vec<(usize, usize)> = (0..=args.max_ddpm)
        .flat_map(|m| (0..=args.max_ddim).map(move |d| (d, m)))
        .filter(|&(d, m)| d + m > 0)
        .collect();
    let mut cells = Vec::with_capacity(combos.len());
    let bar = super::progress::bar(combos.len() as u64, args.quiet, "step combinations", "sampling");
    for &(ddim, ddpm) in &combos {
        let hybrid = egonav_model::HybridConfig { ddim_steps: ddim, ddpm_steps: ddpm, ..base };
        let mut acc = RowAccumulator::new(k);
        let start = std::time::Instant::now();
        for win in &windows {
            let futures = predictor.sample_encoded(&win.conditions, hybrid, win.cycle)?;
            acc.add(&win.obstacles, &futures, &win.truth).map_err(anyhow::Error::msg)?;
        }
        let ms_per_window = 1e3 * start.elapsed().as_secs_f64() / windows.len() as f64;
        let row = acc.finish().context("no window was scored")?;
        if !args.quiet {
            // A line per combination in logs too (a bar is drawn only on a terminal).
            bar.suspend(|| {
                eprintln!(
                    "{ddim} DDIM + {ddpm} DDPM: collision-free {:.1}, B1 {:.2} m, {ms_per_window:.0} ms/window",
                    row.collision, row.best_of_1
                );
            });
        }
        bar.inc(1);
        cells.push(Cell { ddim, ddpm, row, ms_per_window });
    }
    bar.finish_and_clear();
    write_outputs(args, k, windows.len(), &cells)
}

#[expect(clippy::print_stdout, reason = "CLI output")]
fn write_outputs(args: &Args, k: usize, windows: usize, cells: &[Cell]) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let finite = |v: f64| if v.is_finite() { serde_json::json!(v) } else { serde_json::json!(null) };
    let mut csv =
        String::from("ddim_steps,ddpm_steps,collision_free,smoothness,best_of_1,best_of_k,ms_per_window\n");
    let mut rows = Vec::new();
    for c in cells {
        let r = &c.row;
        let bok = r.best_of_k.map_or(String::new(), |v| format!("{v:.6}"));
        let _ = writeln!(
            csv,
            "{},{},{:.6},{:.6},{:.6},{bok},{:.3}",
            c.ddim, c.ddpm, r.collision, r.smoothness, r.best_of_1, c.ms_per_window
        );
        rows.push(serde_json::json!({
            "ddim_steps": c.ddim,
            "ddpm_steps": c.ddpm,
            "collision_free": finite(r.collision),
            "smoothness": finite(r.smoothness),
            "best_of_1": finite(r.best_of_1),
            "best_of_k": r.best_of_k.map(finite),
            "ms_per_window": c.ms_per_window,
        }));
    }
    let json = serde_json::json!({
        "model": args.model.display().to_string(),
        "k": k,
        "windows": windows,
        "seed": args.seed,
        "rows": rows,
    });
    write_atomic(&args.out.join("steps.csv"), &csv)?;
    write_atomic(&args.out.join("steps.json"), &serde_json::to_string_pretty(&json)?)?;

    let mut md = format!(
        "# Hybrid-step sweep of {}\n\n{windows} windows, {k} futures each; rows: DDPM steps, columns: DDIM steps.\n",
        args.model.display()
    );
    for (stem, title, lower, value) in metrics(k) {
        let grid: Vec<Vec<Option<f64>>> = (0..=args.max_ddpm)
            .map(|m| {
                (0..=args.max_ddim)
                    .map(|d| cells.iter().find(|c| c.ddim == d && c.ddpm == m).map(|c| value(&c.row)))
                    .collect()
            })
            .collect();
        let img = figures::heatmap_png(&title, "DDIM steps", "DDPM steps", &grid, lower);
        figures::save_png_atomic(&img, &args.out.join(format!("{stem}.png")))?;
        let _ = write!(md, "\n## {title}\n\n![{stem}]({stem}.png)\n\n| DDPM \\ DDIM |");
        for d in 0..=args.max_ddim {
            let _ = write!(md, " {d} |");
        }
        md.push_str("\n|---|");
        md.push_str(&"---|".repeat(args.max_ddim + 1));
        md.push('\n');
        for (m, row) in grid.iter().enumerate() {
            let _ = write!(md, "| {m} |");
            for v in row {
                let _ = match v {
                    Some(v) if v.is_finite() => write!(md, " {v:.2} |"),
                    _ => write!(md, " |"),
                };
            }
            md.push('\n');
        }
    }
    write_atomic(&args.out.join("steps.md"), &md)?;
    println!(
        "hybrid-step sweep: {} combinations on {windows} windows → {}",
        cells.len(),
        args.out.join("steps.md").display()
    );
    Ok(())
}
