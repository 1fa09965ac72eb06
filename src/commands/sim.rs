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
