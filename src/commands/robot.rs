//! `egonav robot`: inspect robot descriptions.

#![allow(clippy::print_stdout, reason = "a command's output is its job")]

use std::path::PathBuf;

use anyhow::Context as _;
use egonav_robot::{JointKind, LinkShape, RobotModel};

/// Inspect a robot description.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: RobotCommand,
}

#[derive(Debug, clap::Subcommand)]
enum RobotCommand {
    /// Print a URDF's links, joints, revolute joints and total mass (reads our robots/g1 model
    /// and Unitree's official files with their STL meshes).
    Info(InfoArgs),
}

#[derive(Debug, clap::Args)]
struct InfoArgs {
    /// The URDF file, for example robots/g1/g1_29dof.urdf.
    path: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Also load every referenced mesh and count its triangles.
    #[arg(long)]
    meshes: bool,
}

/// Runs `egonav robot`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        RobotCommand::Info(a) => info(a),
    }
}

fn info(args: InfoArgs) -> anyhow::Result<()> {
    let model = RobotModel::load(&args.path)?;
    let revolute: Vec<_> = model.revolute_joints().collect();
    let meshes = if args.meshes { Some(model.load_meshes().context("loading meshes")?) } else { None };
    let mesh_files = model
        .links
        .iter()
        .flat_map(|l| l.visuals.iter().chain(&l.collisions))
        .filter(|s| matches!(s.shape, LinkShape::Mesh { .. }))
        .count();
    if args.json {
        let joints: Vec<_> = model
            .joints
            .iter()
            .map(|j| {
                serde_json::json!({
                    "name": j.name,
                    "type": j.kind.name(),
                    "parent": model.links[j.parent].name,
                    "child": model.links[j.child].name,
                    "axis": [j.axis.x, j.axis.y, j.axis.z],
                    "lower": j.lower,
                    "upper": j.upper,
                })
            })
            .collect();
        let links: Vec<_> =
            model.links.iter().map(|l| serde_json::json!({"name": l.name, "mass": l.mass})).collect();
        let mut out = serde_json::json!({
            "name": model.name,
            "root": model.links[model.root].name,
            "links": model.links.len(),
            "joints": model.joints.len(),
            "revolute_joints": revolute.len(),
            "total_mass_kg": (model.total_mass() * 1000.0).round() / 1000.0,
            "mesh_references": mesh_files,
            "link_list": links,
            "joint_list": joints,
        });
        if let Some(m) = &meshes {
            out["mesh_files_loaded"] = m.len().into();
            out["mesh_triangles"] = m.values().map(|m| m.triangles.len()).sum::<usize>().into();
        }
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("robot {} (root link {})", model.name, model.links[model.root].name);
    println!("links: {}", model.links.len());
    println!("joints: {}", model.joints.len());
    println!("revolute joints: {}", revolute.len());
    println!("total mass: {:.2} kg", model.total_mass());
    println!("mesh references: {mesh_files}");
    if let Some(m) = &meshes {
        println!(
            "meshes loaded: {} files, {} triangles",
            m.len(),
            m.values().map(|m| m.triangles.len()).sum::<usize>()
        );
    }
    println!();
    for j in &model.joints {
        let range = if j.kind == JointKind::Revolute {
            format!(" [{:+.3}, {:+.3}]", j.lower, j.upper)
        } else {
            String::new()
        };
        println!(
            "  {:<32} {:<9} {} -> {}{range}",
            j.name,
            j.kind.name(),
            model.links[j.parent].name,
            model.links[j.child].name
        );
    }
    Ok(())
}
