//! `egonav sim`: run the bench world without the stack and look at what the camera sees.

#![allow(clippy::print_stdout, reason = "a command's output is its job")]

use std::path::PathBuf;

use anyhow::Context as _;
use egonav_sim::render::images::{depth_image, rgb_image, semantic_image, triple_image};
use egonav_sim::scene::{MapStyle, Scene, render_map};
use egonav_sim::sequence::{SequenceConfig, WanderPilot, simulate_scene};

/// Run the bench world with a simple wandering pilot.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: SimCommand,
}

#[derive(Debug, clap::Subcommand)]
enum SimCommand {
    /// Walk the robot through a scene and write the camera's last RGB, depth and semantic images
    /// plus a top-down map with the path (DIR/rgb.png, depth.png, semantic.png, triple.png with
    /// the three side by side, map.png).
    Snapshot(SnapshotArgs),
    /// Walk the robot through a scene and write the camera sequence as a recording (the format a
    /// real chest rig writes), so `egonav vm` and training run on it.
    Frames(FramesArgs),
    /// Walk the robot through a scene and print the content hash of frames and poses (equal
    /// hashes: bit-identical runs).
    Hash(HashArgs),
    /// Play the robot of a scenario over DDS for `egonav drive` (the G1's loco API, LowState,
    /// ROS 2 camera and odometry topics; domain 42 by default, loopback only), in simulated time
    /// paced to the wall clock, and score the run as `egonav run` does.
    Serve(super::serve::ServeArgs),
    /// Walk the human-like walker (the one `egonav record` uses) through one generated scene with
    /// several walker seeds, without the camera; print speed statistics and optionally draw the
    /// paths over the top-down map.
    Walk(WalkArgs),
}

#[derive(Debug, clap::Args)]
struct WalkArgs {
    /// The scene file.
    scene: PathBuf,
    /// Scene generator seed: the one layout every walker walks through.
    #[arg(long, default_value_t = 0)]
    scene_seed: u64,
    /// Number of walkers (walker seeds 0..N).
    #[arg(long, default_value_t = 6)]
    walkers: u64,
    /// Seconds per walk.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Draw the paths (one colour per walker, start dots) over the map into this PNG.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Map resolution, pixels per metre.
    #[arg(long, default_value_t = 20.0)]
    ppm: f32,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
struct SnapshotArgs {
    /// The scene file.
    scene: PathBuf,
    /// Seed (scene generation and every noise stream).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Seconds to walk before the snapshot (frames at 20 Hz).
    #[arg(long, default_value_t = 2.0)]
    time: f32,
    /// Output folder.
    #[arg(long)]
    out_dir: PathBuf,
    /// Turn every noise source off.
    #[arg(long)]
    no_noise: bool,
    /// Also write triple_small.png, the triple at half size (for docs).
    #[arg(long)]
    small: bool,
}

#[derive(Debug, clap::Args)]
struct HashArgs {
    /// The scene file.
    scene: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of 20 Hz frames.
    #[arg(long, default_value_t = 40)]
    frames: usize,
}

#[derive(Debug, clap::Args)]
struct FramesArgs {
    /// The scene file.
    scene: PathBuf,
    /// Seed (scene generation and every noise stream).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of 20 Hz frames.
    #[arg(long, default_value_t = 200)]
    frames: usize,
    /// Turn every noise source off.
    #[arg(long)]
    no_noise: bool,
    /// Write the ground-truth rig poses instead of the drifting T265-like odometry a real rig
    /// would record.
    #[arg(long)]
    ground_truth_poses: bool,
    /// The recording directory to create.
    #[arg(long)]
    out: PathBuf,
}

fn frames(args: FramesArgs) -> anyhow::Result<()> {
    use egonav_recording::{RecordingInfo, RecordingWriter, SourceKind, WriterOptions};
    anyhow::ensure!(args.frames > 0, "--frames must be at least 1");
    let scene = Scene::load(&args.scene, args.seed)?;
    let name = scene.name.clone();
    let mut config = SequenceConfig { frames: args.frames, ..SequenceConfig::default() };
    if args.no_noise {
        config = config.noiseless();
    }
    let seq = simulate_scene(scene, args.seed, &config, WanderPilot::default())?;
    let info = RecordingInfo {
        source_kind: SourceKind::Synthetic,
        description: format!(
            "egonav sim frames: scene {name} ({}), seed {}, {}{}",
            args.scene.display(),
            args.seed,
            if args.ground_truth_poses { "ground-truth poses" } else { "T265-like odometry" },
            if args.no_noise { ", noise off" } else { "" }
        ),
        intrinsics: seq.intrinsics,
        camera_mount: seq.mount,
        rig_from_odometry: egonav_core::math::Isometry3::identity(),
        pose_hz: 20.0,
        frame_hz: 20.0,
    };
    let mut writer = RecordingWriter::create(&args.out, &info, WriterOptions::default())?;
    let poses = if args.ground_truth_poses { &seq.poses } else { &seq.odometry };
    for (frame, pose) in seq.frames.iter().zip(poses) {
        writer.write_pose(pose)?;
        writer.write_frame(frame)?;
    }
    let manifest = writer.finish()?;
    eprintln!(
        "wrote {} frames of {name} (seed {}) to {}",
        manifest.frame_count.unwrap_or(0),
        args.seed,
        args.out.display()
    );
    Ok(())
}

/// Runs `egonav sim`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        SimCommand::Snapshot(a) => snapshot(a),
        SimCommand::Frames(a) => frames(a),
        SimCommand::Hash(a) => hash(a),
        SimCommand::Walk(a) => walk(a),
        SimCommand::Serve(a) => super::serve::run(a),
    }
}

fn snapshot(args: SnapshotArgs) -> anyhow::Result<()> {
    let scene = Scene::load(&args.scene, args.seed)?;
    let mut config =
        SequenceConfig { frames: ((args.time * 20.0).round() as usize).max(1), ..SequenceConfig::default() };
    if args.no_noise {
        config = config.noiseless();
    }
    let seq = simulate_scene(scene.clone(), args.seed, &config, WanderPilot::default())?;
    let last = seq.frames.last().context("no frames")?;
    std::fs::create_dir_all(&args.out_dir).with_context(|| format!("creating {}", args.out_dir.display()))?;
    let save = |img: image::RgbImage, name: &str| -> anyhow::Result<()> {
        let p = args.out_dir.join(name);
        img.save(&p).with_context(|| format!("writing {}", p.display()))
    };
    save(rgb_image(last), "rgb.png")?;
    save(depth_image(last, config.camera.max_range), "depth.png")?;
    save(semantic_image(last), "semantic.png")?;
    let triple = triple_image(last, config.camera.max_range);
    if args.small {
        let (w, h) = (triple.width() / 2, triple.height() / 2);
        save(
            image::imageops::resize(&triple, w, h, image::imageops::FilterType::Triangle),
            "triple_small.png",
        )?;
    }
    save(triple, "triple.png")?;
    let path: Vec<[f32; 2]> =
        seq.poses.iter().map(|p| [p.world_from_rig.translation.x, p.world_from_rig.translation.y]).collect();
    save(render_map(&scene, &MapStyle::default(), &[], &[], &path), "map.png")?;
    let valid = last.depth().iter().filter(|d| **d > 0.0).count();
    println!(
        "{}: {} frames, last at t = {:.2} s, {:.1}% pixels with depth -> {}",
        scene.name,
        seq.frames.len(),
        last.stamp(),
        100.0 * valid as f64 / last.depth().len() as f64,
        args.out_dir.display()
    );
    Ok(())
}

fn hash(args: HashArgs) -> anyhow::Result<()> {
    let scene = Scene::load(&args.scene, args.seed)?;
    let config = SequenceConfig { frames: args.frames.max(1), ..SequenceConfig::default() };
    let seq = simulate_scene(scene, args.seed, &config, WanderPilot::default())?;
    let end = seq.poses.last().context("no poses")?.world_from_rig.translation;
    println!(
        "{:016x}  ({} frames, rig ends at x={:.3} y={:.3})",
        seq.content_hash(),
        seq.frames.len(),
        end.x,
        end.y
    );
    Ok(())
}

#[derive(Debug, serde::Serialize)]
struct WalkerSummary {
    seed: u64,
    preferred_speed: f32,
    distance_m: f32,
    walking_speed: f32,
    slow_fraction: f32,
    door_waits: u32,
    stuck: u32,
}

#[derive(Debug, serde::Serialize)]
struct WalkSummary {
    scene: String,
    seconds: f64,
    walkers: Vec<WalkerSummary>,
    /// Over every 20 Hz step faster than 0.5 m/s (walking, not turning on the spot), all walkers.
    walking_speed_mean: f32,
    walking_speed_sd: f32,
    walking_speed_p5: f32,
    walking_speed_p95: f32,
}

fn walk(args: WalkArgs) -> anyhow::Result<()> {
    use egonav_sim::walker::{Walk, WalkConfig};
    anyhow::ensure!(args.walkers > 0, "--walkers must be at least 1");
    anyhow::ensure!(
        args.seconds > 0.0 && args.seconds <= 3600.0,
        "--seconds {} must be in (0, 3600]",
        args.seconds
    );
    let scene = Scene::load(&args.scene, args.scene_seed)?;
    let config = WalkConfig::default().noiseless();
    let ticks = (args.seconds * 20.0).round() as usize;
    let mut paths = Vec::new();
    let mut walkers = Vec::new();
    let mut moving = Vec::new();
    for seed in 0..args.walkers {
        let mut walk = Walk::new(scene.clone(), seed, &config)?;
        let mut xy = Vec::with_capacity(ticks);
        for _ in 0..ticks {
            let [x, y, _] = walk.sim.world.robot_planar();
            xy.push([x, y]);
            walk.advance();
        }
        let speeds: Vec<f32> =
            xy.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) * 20.0).collect();
        let mine: Vec<f32> = speeds.iter().copied().filter(|s| *s > 0.5).collect();
        let stats = walk.walker.stats();
        walkers.push(WalkerSummary {
            seed,
            preferred_speed: walk.walker.person().preferred_speed,
            distance_m: speeds.iter().sum::<f32>() / 20.0,
            walking_speed: mine.iter().sum::<f32>() / mine.len().max(1) as f32,
            slow_fraction: 1.0 - mine.len() as f32 / speeds.len().max(1) as f32,
            door_waits: stats.door_waits,
            stuck: stats.stuck,
        });
        moving.extend(mine);
        paths.push(xy);
    }
    moving.sort_by(f32::total_cmp);
    let n = moving.len().max(1) as f32;
    let mean = moving.iter().sum::<f32>() / n;
    let sd = (moving.iter().map(|s| (s - mean).powi(2)).sum::<f32>() / n).sqrt();
    let pct = |q: f32| moving.get(((moving.len() as f32 - 1.0) * q).round() as usize).copied().unwrap_or(0.0);
    let summary = WalkSummary {
        scene: scene.name.clone(),
        seconds: args.seconds,
        walkers,
        walking_speed_mean: mean,
        walking_speed_sd: sd,
        walking_speed_p5: pct(0.05),
        walking_speed_p95: pct(0.95),
    };
    if let Some(out) = &args.map {
        let style = MapStyle { pixels_per_metre: args.ppm, ..MapStyle::default() };
        let mut img = render_map(&scene, &style, &[], &[], &[]);
        let (x0, y1) = (scene.bounds[0] - style.margin, scene.bounds[3] + style.margin);
        const COLORS: [[u8; 3]; 8] = [
            [230, 25, 75],
            [60, 180, 75],
            [0, 130, 200],
            [245, 130, 48],
            [145, 30, 180],
            [70, 200, 200],
            [240, 50, 230],
            [128, 128, 0],
        ];
        for (k, path) in paths.iter().enumerate() {
            let color = image::Rgb(COLORS[k % COLORS.len()]);
            for p in path {
                let (u, v) = ((p[0] - x0) * args.ppm, (y1 - p[1]) * args.ppm);
                if u >= 0.0 && v >= 0.0 && (u as u32) < img.width() && (v as u32) < img.height() {
                    img.put_pixel(u as u32, v as u32, color);
                }
            }
        }
        img.save(out).with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        for w in &summary.walkers {
            println!(
                "walker {:>2}: preferred {:.2} m/s, walked {:>5.1} m at {:.2} m/s, below 0.5 m/s {:>4.1}%, {} door waits, {} stuck",
                w.seed,
                w.preferred_speed,
                w.distance_m,
                w.walking_speed,
                100.0 * w.slow_fraction,
                w.door_waits,
                w.stuck
            );
        }
        println!(
            "{}: walking speed (steps above 0.5 m/s) {:.2} ± {:.2} m/s (p5 {:.2}, p95 {:.2})",
            summary.scene,
            summary.walking_speed_mean,
            summary.walking_speed_sd,
            summary.walking_speed_p5,
            summary.walking_speed_p95
        );
    }
    Ok(())
}
