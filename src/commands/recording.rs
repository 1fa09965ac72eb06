//! `egonav recording …`: write a demo recording, show a recording's summary, verify one.

use std::path::PathBuf;

use anyhow::Context as _;
use egonav_core::math::{Isometry3, yaw_of};
use egonav_core::{PinholeIntrinsics, StampedPose};
use egonav_recording::{RecordingInfo, RecordingReader, RecordingWriter, SourceKind, WriterOptions};
use egonav_vm::synthetic::{BoxRoom, demo_mount, demo_walk};

use super::vm::Resolution;

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Write a synthetic walk through an analytic box room (the demo scene until the bench's
    /// generated worlds are wired in): exact depth, 20 Hz poses and frames.
    Demo(DemoArgs),
    /// Print a recording's manifest summary: camera, rates, counts, time span, path length.
    Info(InfoArgs),
    /// Decode every frame of a recording and report the first problem, if any.
    Verify(VerifyArgs),
}

#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Directory to create (must not exist or be empty).
    #[arg(long)]
    out: PathBuf,
    /// Length of the walk, seconds.
    #[arg(long, default_value_t = 8.0)]
    seconds: f64,
    /// Camera resolution, WIDTHxHEIGHT (D455-like field of view).
    #[arg(long, default_value = "424x240")]
    resolution: Resolution,
}

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// The recording directory.
    dir: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub struct VerifyArgs {
    /// The recording directory.
    dir: PathBuf,
    /// Accept an unfinished recording (read its complete rows).
    #[arg(long)]
    unfinished: bool,
}

pub fn run(cmd: Command) -> anyhow::Result<()> {
    match cmd {
        Command::Demo(args) => demo(args),
        Command::Info(args) => info(args),
        Command::Verify(args) => verify(args),
    }
}

fn demo(args: DemoArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 600.0,
        "--seconds {} must be in (0, 600]",
        args.seconds
    );
    let k = PinholeIntrinsics::d455(args.resolution.width, args.resolution.height);
    let info = RecordingInfo {
        source_kind: SourceKind::Synthetic,
        description: "egonav recording demo: analytic box room, circular walk (egonav_vm::synthetic)".into(),
        intrinsics: k,
        camera_mount: demo_mount(),
        rig_from_odometry: Isometry3::identity(),
        pose_hz: 20.0,
        frame_hz: 20.0,
    };
    let room = BoxRoom::demo();
    let mut writer = RecordingWriter::create(&args.out, &info, WriterOptions::default())?;
    let steps = (args.seconds * 20.0).round() as u64;
    for i in 0..=steps {
        let t = i as f64 / 20.0;
        let world_from_rig = demo_walk(t);
        writer.write_pose(&StampedPose { t, world_from_rig })?;
        let frame = room.render(t, &k, &info.camera_mount, &world_from_rig)?;
        writer.write_frame(&frame)?;
    }
    let manifest = writer.finish()?;
    eprintln!(
        "wrote {} frames and {} poses to {}",
        manifest.frame_count.unwrap_or(0),
        manifest.pose_count.unwrap_or(0),
        args.out.display()
    );
    Ok(())
}

#[derive(Debug, serde::Serialize)]
struct Summary {
    dir: String,
    source: String,
    description: String,
    complete: bool,
    width: u32,
    height: u32,
    hfov_deg: f32,
    pose_hz: f64,
    frame_hz: f64,
    frames: usize,
    poses: usize,
    start_s: Option<f64>,
    end_s: Option<f64>,
    path_length_m: f32,
    start_yaw_deg: Option<f32>,
}

fn info(args: InfoArgs) -> anyhow::Result<()> {
    let rec = RecordingReader::open_unfinished(&args.dir)?;
    let poses = rec.poses().poses();
    let path_length_m = poses
        .windows(2)
        .map(|w| (w[1].world_from_rig.translation.vector - w[0].world_from_rig.translation.vector).norm())
        .sum();
    let k = rec.intrinsics();
    let summary = Summary {
        dir: args.dir.display().to_string(),
        source: format!("{:?}", rec.info().source_kind).to_lowercase(),
        description: rec.info().description.clone(),
        complete: rec.manifest().complete,
        width: k.width,
        height: k.height,
        hfov_deg: k.hfov().to_degrees(),
        pose_hz: rec.info().pose_hz,
        frame_hz: rec.info().frame_hz,
        frames: rec.frame_count(),
        poses: poses.len(),
        start_s: rec.poses().span().map(|s| s.0),
        end_s: rec.poses().span().map(|s| s.1),
        path_length_m,
        start_yaw_deg: poses.first().map(|p| yaw_of(&p.world_from_rig.rotation).to_degrees()),
    };
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!("recording   {}", summary.dir);
        println!("source      {} ({})", summary.source, summary.description);
        println!("complete    {}", summary.complete);
        println!(
            "camera      {}x{} pinhole, {:.1}° horizontal",
            summary.width, summary.height, summary.hfov_deg
        );
        println!("rates       poses {} Hz, frames {} Hz", summary.pose_hz, summary.frame_hz);
        println!("counts      {} frames, {} poses", summary.frames, summary.poses);
        if let (Some(a), Some(b)) = (summary.start_s, summary.end_s) {
            println!("time        {a:.3} s .. {b:.3} s ({:.1} s)", b - a);
        }
        println!("path        {:.2} m", summary.path_length_m);
    }
    Ok(())
}

fn verify(args: VerifyArgs) -> anyhow::Result<()> {
    let rec = if args.unfinished {
        RecordingReader::open_unfinished(&args.dir)?
    } else {
        RecordingReader::open(&args.dir)?
    };
    rec.verify().with_context(|| format!("verifying {}", args.dir.display()))?;
    println!("ok: {} frames, {} poses, every image decodes", rec.frame_count(), rec.poses().len());
    Ok(())
}
