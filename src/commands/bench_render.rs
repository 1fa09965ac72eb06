//! `egonav bench render`: how fast the simulated camera renders.

#![allow(clippy::print_stdout, reason = "a command's output is its job")]

use std::path::PathBuf;
use std::time::Instant;

use egonav_robot::SensorRig;
use egonav_sim::render::{CameraConfig, DepthNoise, Renderer};
use egonav_sim::scene::Scene;
use egonav_sim::world::{World, WorldConfig};

/// Measure sensor rendering speed (RGB + depth + semantic) on a walk through a scene.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scene to render.
    #[arg(long, default_value = "scenes/office.toml")]
    scene: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames to time (after 10 warm-up frames).
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Image width.
    #[arg(long, default_value_t = 424)]
    width: u32,
    /// Image height.
    #[arg(long, default_value_t = 240)]
    height: u32,
    /// Render without depth noise.
    #[arg(long)]
    no_noise: bool,
    /// Also time the reference renderer: one parry ray cast per pixel (depth only).
    #[arg(long)]
    raycast: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `egonav bench render`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let scene = Scene::load(&args.scene, args.seed)?;
    let rig = SensorRig::g1()?.with_resolution(args.width, args.height);
    let noise = if args.no_noise { DepthNoise::OFF } else { DepthNoise::default() };
    let camera = CameraConfig {
        intrinsics: rig.intrinsics,
        glass_class: scene.glass_class,
        noise,
        ..CameraConfig::default()
    };
    let renderer = Renderer::new(&scene, camera);
    let world = World::new(scene.clone(), WorldConfig::default(), args.seed)?;
    // Poses: the camera turning on the spot at the start, so every frame differs.
    let base = world.camera_pose();
    let pose = |k: usize| {
        let yaw = k as f32 * 0.02;
        let [x, y, _] = world.robot_planar();
        let about = egonav_core::math::Isometry3::from_parts(
            egonav_core::math::Translation3::new(x, y, 0.0),
            egonav_core::math::yaw_rotation(yaw),
        ) * egonav_core::math::Isometry3::translation(-x, -y, 0.0);
        about * base
    };
    let dynamic = world.dynamic_solids();
    for k in 0..10 {
        renderer.render(&pose(k), &dynamic, 0.0, k as u64)?;
    }
    let t0 = Instant::now();
    let mut valid = 0usize;
    for k in 0..args.frames {
        let f = renderer.render(&pose(k), &dynamic, k as f64 / 20.0, k as u64)?;
        valid += f.depth().iter().filter(|d| **d > 0.0).count();
    }
    let secs = t0.elapsed().as_secs_f64();
    let fps = args.frames as f64 / secs;
    let mut raycast_fps = None;
    if args.raycast {
        let k = rig.intrinsics;
        let n = 5.min(args.frames).max(1);
        let t0 = Instant::now();
        for f in 0..n {
            let cam = pose(f);
            let rows: Vec<f32> = {
                use rayon::prelude::{IntoParallelIterator as _, ParallelIterator as _};
                (0..k.pixel_count())
                    .into_par_iter()
                    .map(|i| {
                        let (u, v) = (i as u32 % k.width, i as u32 / k.width);
                        let ray = k.unproject(u, v, 1.0).coords;
                        let dir = cam.rotation * ray;
                        let len = dir.norm();
                        let origin = egonav_core::math::Point3::from(cam.translation.vector);
                        world
                            .cast_ray(&origin, &(dir / len), 10.0 * len, true)
                            .map_or(0.0, |h| h.distance / len)
                    })
                    .collect()
            };
            std::hint::black_box(rows);
        }
        raycast_fps = Some(n as f64 / t0.elapsed().as_secs_f64());
    }
    let threads = rayon::current_num_threads();
    if args.json {
        let out = serde_json::json!({
            "scene": scene.name,
            "width": args.width,
            "height": args.height,
            "frames": args.frames,
            "noise": !args.no_noise,
            "threads": threads,
            "static_triangles": renderer.static_triangles(),
            "seconds": secs,
            "frames_per_second": fps,
            "ms_per_frame": 1000.0 / fps,
            "valid_depth_fraction": valid as f64 / (args.frames as f64 * f64::from(args.width * args.height)),
            "raycast_reference_frames_per_second": raycast_fps,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "{}: {}x{} RGB+depth+semantic{}, {} static triangles, {} threads: {:.1} frames/s ({:.2} ms/frame)",
            scene.name,
            args.width,
            args.height,
            if args.no_noise { "" } else { " + depth noise" },
            renderer.static_triangles(),
            threads,
            fps,
            1000.0 / fps
        );
        if let Some(r) = raycast_fps {
            println!("reference (one parry ray per pixel, depth only): {r:.1} frames/s");
        }
    }
    Ok(())
}
