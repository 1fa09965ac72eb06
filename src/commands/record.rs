//! `egonav record`: the human-like walker through generated scenes, written as recordings (one
//! per walk) with a train/val/test split by (scene, seed) and an index, `splits.json`; the
//! pipeline is `egonav_sim::record` (walk plan, split rule, resume), this module its flags, the
//! progress bar and the optional rerun recording of each walk.

#![allow(clippy::print_stdout, reason = "a command's output is its job")]

use std::path::PathBuf;

use egonav_core::RgbdFrame;
use egonav_core::math::{Isometry3, Real};
use egonav_robot::SensorRig;
use egonav_sim::record::{PlannedWalk, Progress, RecordOptions, Summary, WalkObserver, record};
use egonav_sim::walker::WalkConfig;
use egonav_sim::world::World;

use super::vm::Resolution;

/// Record human-like walks through generated scenes as training recordings.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scene files and/or folders of them (every `*.toml` inside), space- or comma-separated.
    #[arg(long, required = true, num_args = 1.., value_delimiter = ',')]
    scenes: Vec<PathBuf>,
    /// Minutes of walking in all (rounded up to whole walks; at least one walk per scene).
    #[arg(long)]
    minutes: f64,
    /// Output folder: DIR/<split>/<scene>-s<seed>/ per walk, DIR/splits.json the index.
    #[arg(long)]
    out: PathBuf,
    /// Length of one walk, s (a sample window needs 10 s; with 30 s, an hour is 120 walks, so
    /// 120 generated scenes).
    #[arg(long, default_value_t = 30.0)]
    walk_seconds: f64,
    /// Camera frame rate, Hz: a divisor of the 20 Hz pose rate (1, 2, 4, 5, 10, 20).
    #[arg(long, default_value_t = 5)]
    frame_hz: u32,
    /// Seed of the first walk of each scene.
    #[arg(long, default_value_t = 0)]
    seed_base: u64,
    /// Camera resolution, WIDTHxHEIGHT (the rig's D455-like field of view).
    #[arg(long, default_value = "424x240")]
    resolution: Resolution,
    /// Turn every sensor and tracking noise off.
    #[arg(long)]
    no_noise: bool,
    /// Write ground-truth rig poses instead of the drifting T265-like odometry.
    #[arg(long)]
    ground_truth_poses: bool,
    /// Skip the fsync after every image and row (several times faster on slow disks): a crash of
    /// the process is still recovered exactly, a power cut may leave damaged last frames, which
    /// `egonav recording verify` reports.
    #[arg(long)]
    no_sync: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Write a rerun recording of every walk recorded by this run into this folder
    /// (`<split>-<scene>-s<seed>.rrd`: the scene, the people and doors, the walker's path and
    /// camera, and the frames this run rendered; walks already complete are skipped).
    #[arg(long = "rrd", alias = "record", value_name = "DIR")]
    record: Option<PathBuf>,
}

/// `--rrd DIR`: a rerun recording of every walk this run records (`<split>-<scene>-s<seed>.rrd`).
struct RerunWalks {
    dir: PathBuf,
    current: Option<egonav_viz::episode::Recorder>,
}

impl WalkObserver for RerunWalks {
    fn walk_started(
        &mut self,
        walk: &PlannedWalk,
        world: &World,
        bounds: [Real; 4],
        camera_hz: f64,
    ) -> Result<(), String> {
        let file = self.dir.join(format!("{}.rrd", walk.rel.replace(['/', '\\'], "-")));
        // Every frame the walk renders (they are what the recording holds).
        let mut r = egonav_viz::episode::Recorder::create(&file, &walk.rel)
            .map_err(|e| e.to_string())?
            .with_camera_hz(camera_hz);
        r.scene(world, bounds);
        self.current = Some(r);
        Ok(())
    }

    fn tick(&mut self, world: &World, world_from_rig: &Isometry3, frame: Option<&RgbdFrame>) {
        if let Some(r) = &mut self.current {
            r.walker(world, world_from_rig);
            if let Some(frame) = frame {
                r.frame(frame);
            }
        }
    }

    fn walk_finished(&mut self) -> Result<(), String> {
        self.current.take().map_or(Ok(()), |mut r| r.finish())
    }
}

/// Runs `egonav record`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut walk = WalkConfig::default();
    let rig = SensorRig::g1()?.with_resolution(args.resolution.width, args.resolution.height);
    walk.sequence.camera.intrinsics = rig.intrinsics;
    walk.sequence.override_intrinsics = true;
    if args.no_noise {
        walk = walk.noiseless();
    }
    let options = RecordOptions {
        scenes: args.scenes,
        minutes: args.minutes,
        out: args.out,
        walk_seconds: args.walk_seconds,
        frame_hz: args.frame_hz,
        seed_base: args.seed_base,
        walk,
        noise: !args.no_noise,
        ground_truth_poses: args.ground_truth_poses,
        sync: !args.no_sync,
    };
    let bar = super::progress::bar(0, args.quiet, "ticks", "record");
    let mut progress = |p: Progress<'_>| match p {
        Progress::Planned { ticks } => bar.set_length(ticks),
        Progress::Walk(rel) => bar.set_message(rel.to_string()),
        Progress::Tick => bar.inc(1),
    };
    let summary = match args.record {
        Some(dir) => record(&options, &mut RerunWalks { dir, current: None }, &mut progress)?,
        None => record(&options, &mut egonav_sim::record::Unobserved, &mut progress)?,
    };
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print_summary(&summary);
    }
    Ok(())
}

fn print_summary(s: &Summary) {
    println!(
        "{}: {} walks ({:.1} min) over {} scenes; recorded {} ({} resumed, {} restarted), {} already done",
        s.out,
        s.walks,
        s.minutes,
        s.scenes,
        s.recorded + s.resumed + s.restarted,
        s.resumed,
        s.restarted,
        s.skipped
    );
    let cats: Vec<String> = s.categories.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!("categories  {}", cats.join(", "));
    for (name, t) in &s.splits {
        println!(
            "{name:<6} {:>4} walks {:>7.1} min {:>7} frames {:>8} samples",
            t.walks, t.minutes, t.frames, t.samples
        );
    }
    println!("samples     {} ({:.0} per minute of walking)", s.samples, s.samples_per_minute);
    println!("disk        {:.1} MB ({:.1} MB per minute of walking)", s.disk_mb, s.mb_per_minute);
    if let Some(r) = s.sim_minutes_per_wall_minute {
        println!("throughput  {:.2} simulated minutes per wall minute ({:.1} s)", r, s.wall_s);
    }
}
