//! `egonav scene`: generate scenes from `scenes/*.toml` and draw them.

#![allow(clippy::print_stdout, reason = "a command's output is its job")]

use std::path::PathBuf;

use anyhow::Context as _;
use egonav_sim::locomotion::VelocityCommand;
use egonav_sim::scene::{MapStyle, Scene, render_map};
use egonav_sim::world::{World, WorldConfig};

/// Generate scenes and draw them.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: SceneCommand,
}

#[derive(Debug, clap::Subcommand)]
enum SceneCommand {
    /// Draw a top-down map of a generated scene (walls, furniture, glass in cyan, doors, people,
    /// start in green, goal in magenta).
    Render(RenderArgs),
    /// Validate scene files and print what each generates.
    Check(CheckArgs),
}

#[derive(Debug, clap::Args)]
struct RenderArgs {
    /// The scene file (scenes/*.toml).
    scene: PathBuf,
    /// Generator seed (furniture layout, obstacles, pedestrians).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Simulate this many seconds first (robot standing) so doors and people have moved.
    #[arg(long, default_value_t = 0.0)]
    time: f32,
    /// Pixels per metre.
    #[arg(long, default_value_t = 25.0)]
    ppm: f32,
}

#[derive(Debug, clap::Args)]
struct CheckArgs {
    /// Scene files.
    #[arg(required = true)]
    scenes: Vec<PathBuf>,
    /// Generator seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Runs `egonav scene`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        SceneCommand::Render(a) => render(a),
        SceneCommand::Check(a) => check(a),
    }
}

fn render(args: RenderArgs) -> anyhow::Result<()> {
    let scene = Scene::load(&args.scene, args.seed)?;
    let mut world = World::new(scene.clone(), WorldConfig::default(), args.seed)?;
    let steps = (args.time / world.config().dt).round() as u64;
    for _ in 0..steps {
        world.step(VelocityCommand::default());
    }
    let style = MapStyle { pixels_per_metre: args.ppm, ..MapStyle::default() };
    let people: Vec<_> =
        world.dynamic_solids().into_iter().filter(|s| s.class != egonav_core::SemanticClass::Door).collect();
    let img = render_map(&scene, &style, &world.door_openness(), &people, &[]);
    img.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "{}: {} solids, {} doors, {} pedestrians -> {} ({}x{})",
        scene.name,
        scene.solids.len(),
        scene.doors.len(),
        world.crowd().pedestrians.len(),
        args.out.display(),
        img.width(),
        img.height()
    );
    Ok(())
}

fn check(args: CheckArgs) -> anyhow::Result<()> {
    let mut failed = 0;
    for path in &args.scenes {
        match Scene::load(path, args.seed) {
            Ok(s) => println!(
                "ok  {}: {} ({}), {} solids, {} doors, {} pedestrian entries, {} carts",
                path.display(),
                s.name,
                s.category.name(),
                s.solids.len(),
                s.doors.len(),
                s.pedestrians.len(),
                s.carts.len()
            ),
            Err(e) => {
                failed += 1;
                eprintln!("bad {e}");
            }
        }
    }
    anyhow::ensure!(failed == 0, "{failed} of {} scene files failed", args.scenes.len());
    Ok(())
}
