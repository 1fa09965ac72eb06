//! `egonav bench …`: benchmarks that print their figures (never thresholds in tests).

use std::time::Instant;

use egonav_core::PinholeIntrinsics;
use egonav_vm::synthetic::{BoxRoom, demo_mount, demo_walk};
use egonav_vm::{DepthCleaning, FrameBuffer, KeyframePolicy, PreparedFrame, VisualMemory, VmConfig};

use super::vm::Resolution;

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// VM build time: 32 keyframes of the demo room reprojected and rasterised into the
    /// 180×360×5 panorama, at 424×240 and 848×480, on one thread and on all cores; the same with
    /// free-space carving by a newest frame that is no keyframe (`carve_free_space`, preparing
    /// that frame included); plus the per-frame cost of depth cleaning and lifting as frames
    /// arrive.
    Vm(VmArgs),
    /// Simulated camera rendering speed (frames/s at 424x240 by default).
    Render(super::bench_render::Args),
    /// Diffusion sampler throughput (64 samples, 5 DDIM + 5 DDPM steps, batched CFG).
    Sampler(super::bench_sampler::Args),
    /// Real-time factor of the closed loop (bench world + stack + predictor) in lockstep.
    Loop(super::bench_loop::Args),
}

#[derive(Debug, clap::Args)]
pub struct VmArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Timed VM builds per case.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..))]
    iterations: u32,
    /// The headline case's resolution.
    #[arg(long, default_value = "424x240")]
    resolution: Resolution,
    /// The headline case's thread count (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// The headline case's pixel stride (1: every pixel enters the buffer, as the paper).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=16))]
    pixel_stride: u32,
}

pub fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Vm(args) => vm(args),
        Command::Render(args) => super::bench_render::run(args),
        Command::Sampler(args) => super::bench_sampler::run(args),
        Command::Loop(args) => super::bench_loop::run(args),
    }
}

#[derive(Debug, Clone, serde::Serialize)]
struct VmCase {
    width: u32,
    height: u32,
    threads: usize,
    pixel_stride: u32,
    frames: usize,
    points: usize,
    iterations: u32,
    median_ms: f64,
    p90_ms: f64,
    min_ms: f64,
    /// The same build with free-space carving by a 33rd frame that is no keyframe
    /// (`carve_free_space = true`), preparing that frame included, median.
    carved_median_ms: f64,
    /// Depth cleaning (Canny) and lifting of one frame into the buffer, median over the frames.
    prepare_median_ms_per_frame: f64,
}

#[derive(Debug, serde::Serialize)]
struct VmReport {
    bench: &'static str,
    #[serde(flatten)]
    headline: VmCase,
    cores: usize,
    /// The CPU's model name.
    cpu: String,
    /// The rasteriser's clone taken on this CPU ([`egonav_vm::rasteriser_path`]).
    rasteriser: &'static str,
    cases: Vec<VmCase>,
}

/// The CPU's model name (`/proc/cpuinfo`), for figures that must name their machine; `unknown`
/// where it cannot be read.
pub(super) fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines().find_map(|l| {
                l.strip_prefix("model name")
                    .and_then(|r| r.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
        })
        .unwrap_or_else(|| "unknown".into())
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn time_case(res: Resolution, threads: usize, pixel_stride: u32, iterations: u32) -> anyhow::Result<VmCase> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let room = BoxRoom::demo();
        let k = PinholeIntrinsics::d455(res.width, res.height);
        let mount = demo_mount();
        let cleaning = DepthCleaning { pixel_stride, ..Default::default() };
        // Keyframes by place, so that a last frame from where the 32nd was seen is no keyframe:
        // the one the carving case's panorama prepares and carves with.
        let by_place = KeyframePolicy::Travel {
            metres: egonav_stack::KEYFRAME_TRAVEL_M,
            radians: egonav_stack::KEYFRAME_TURN_RAD,
        };
        let mut buffer = FrameBuffer::new(FrameBuffer::PAPER_CAPACITY, by_place, cleaning)?;
        let mut prepare_ms = Vec::new();
        for i in 0..FrameBuffer::PAPER_CAPACITY {
            let t = i as f64 * 0.05;
            let pose = demo_walk(t);
            let frame = room.render(t, &k, &mount, &pose)?;
            let start = Instant::now();
            let prepared = PreparedFrame::new(&frame, &pose, &mount, &cleaning)?;
            prepare_ms.push(start.elapsed().as_secs_f64() * 1e3);
            buffer.push_prepared(prepared);
        }
        let last_t = (FrameBuffer::PAPER_CAPACITY - 1) as f64 * 0.05;
        let present = demo_walk(last_t);
        let paper = VmConfig::default();
        let carving = VmConfig { carving: Some(egonav_vm::Carving::DEFAULT), ..paper };
        let mut vm = VisualMemory::build(&buffer, &present, &paper)?; // warm-up
        let mut time_builds = |buffer: &FrameBuffer, config: &VmConfig| -> anyhow::Result<Vec<f64>> {
            let mut ms = Vec::with_capacity(iterations as usize);
            for _ in 0..iterations {
                let start = Instant::now();
                vm.rebuild(buffer, &present, config)?;
                ms.push(start.elapsed().as_secs_f64() * 1e3);
            }
            std::hint::black_box(&vm);
            ms.sort_by(f64::total_cmp);
            Ok(ms)
        };
        let ms = time_builds(&buffer, &paper)?;
        let mut with_newest = buffer.clone();
        let newest = room.render(last_t + 0.05, &k, &mount, &present)?;
        anyhow::ensure!(
            !with_newest.push(newest, &present, &mount)?,
            "the carving case's last frame became a keyframe"
        );
        let carved_ms = time_builds(&with_newest, &carving)?;
        prepare_ms.sort_by(f64::total_cmp);
        Ok(VmCase {
            width: res.width,
            height: res.height,
            threads,
            pixel_stride,
            frames: buffer.len(),
            points: buffer.point_count(),
            iterations,
            median_ms: percentile(&ms, 0.5),
            p90_ms: percentile(&ms, 0.9),
            min_ms: ms[0],
            carved_median_ms: percentile(&carved_ms, 0.5),
            prepare_median_ms_per_frame: percentile(&prepare_ms, 0.5),
        })
    })
}

fn vm(args: VmArgs) -> anyhow::Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let headline_threads = args.threads.unwrap_or(cores).max(1);
    let mut cases: Vec<VmCase> = Vec::new();
    let key = |c: &VmCase| (c.width, c.height, c.threads, c.pixel_stride);
    let mut wanted = Vec::new();
    for res in [Resolution { width: 424, height: 240 }, Resolution { width: 848, height: 480 }] {
        for threads in [1, cores] {
            for stride in [1, 2] {
                wanted.push((res, threads, stride));
            }
        }
    }
    wanted.push((args.resolution, headline_threads, args.pixel_stride));
    for (res, threads, stride) in wanted {
        if !cases.iter().any(|c| key(c) == (res.width, res.height, threads, stride)) {
            cases.push(time_case(res, threads, stride, args.iterations)?);
        }
    }
    let headline_key = (args.resolution.width, args.resolution.height, headline_threads, args.pixel_stride);
    let headline = cases
        .iter()
        .find(|c| key(c) == headline_key)
        .cloned()
        .ok_or_else(|| anyhow::anyhow!("headline case missing"))?;
    let report = VmReport {
        bench: "vm",
        headline,
        cores,
        cpu: cpu_model(),
        rasteriser: egonav_vm::rasteriser_path(),
        cases,
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "VM build, {} keyframes of the demo room ({} cores on this machine: {}; rasteriser path {})",
            FrameBuffer::PAPER_CAPACITY,
            cores,
            report.cpu,
            report.rasteriser
        );
        println!(
            "{:>9} {:>7} {:>6} {:>9} {:>10} {:>8} {:>8} {:>11} {:>14}",
            "size",
            "threads",
            "stride",
            "points",
            "median ms",
            "p90 ms",
            "min ms",
            "carved ms",
            "prepare ms/f"
        );
        for c in &report.cases {
            println!(
                "{:>9} {:>7} {:>6} {:>9} {:>10.2} {:>8.2} {:>8.2} {:>11.2} {:>14.2}",
                format!("{}x{}", c.width, c.height),
                c.threads,
                c.pixel_stride,
                c.points,
                c.median_ms,
                c.p90_ms,
                c.min_ms,
                c.carved_median_ms,
                c.prepare_median_ms_per_frame
            );
        }
    }
    Ok(())
}
