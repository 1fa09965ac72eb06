//! `egonav record`: the human-like walker through generated scenes, written as recordings (one
//! per walk) with a train/val/test split by (scene, seed) and an index, `splits.json`.
//!
//! Walks are enumerated round-robin over the scene files, seed by seed (walk `j` is scene
//! `j mod S` with seed `seed_base + j / S`), so M minutes spread over many generated scenes. The
//! split of a walk is a fixed function of its scene name and seed, never of time inside a walk.
//! Resumable: finished walks are skipped; an unfinished one is re-simulated without rendering up
//! to its last complete row (the world is deterministic), checked against what is on disk, and
//! continued with `RecordingWriter::resume`; if anything disagrees it is restarted from scratch.

#![allow(clippy::print_stdout, reason = "a command's output is its job")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use egonav_core::StampedPose;
use egonav_core::math::Isometry3;
use egonav_recording::{RecordingInfo, RecordingReader, RecordingWriter, SourceKind, WriterOptions, layout};
use egonav_robot::SensorRig;
use egonav_sim::scene::{Scene, SceneSpec};
use egonav_sim::walker::{Walk, WalkConfig};
use serde::{Deserialize, Serialize};

use super::vm::Resolution;

/// Pose rate of every recording, Hz.
const POSE_HZ: u32 = 20;
/// Name and version of the index file.
const INDEX_FILE: &str = "splits.json";
const INDEX_FORMAT: &str = "egonav-record-splits";
const INDEX_VERSION: u32 = 1;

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
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
}

/// What fixes the content of every walk; a folder is only ever extended with the same settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunConfig {
    walk_seconds: f64,
    frame_hz: u32,
    pose_hz: u32,
    width: u32,
    height: u32,
    noise: bool,
    poses: String,
    split_rule: String,
}

/// One walk in the index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WalkEntry {
    /// Recording directory, relative to the index.
    dir: String,
    scene: String,
    scene_file: String,
    category: String,
    seed: u64,
    split: String,
    duration_s: f64,
    frames: u64,
    poses: u64,
    distance_m: f64,
    samples: usize,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct SplitTotals {
    walks: usize,
    minutes: f64,
    frames: u64,
    samples: usize,
    scenes: usize,
}

/// `splits.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Index {
    format: String,
    version: u32,
    config: RunConfig,
    splits: BTreeMap<String, SplitTotals>,
    walks: Vec<WalkEntry>,
}

#[derive(Clone, Debug)]
struct PlannedWalk {
    file: PathBuf,
    name: String,
    category: String,
    seed: u64,
    split: &'static str,
    rel: String,
}

/// The split of a generated scene: a fixed function of the scene's name and seed, so 10
/// consecutive seeds of a scene give 8 train, 1 val and 1 test walk, at offsets that differ
/// between scenes.
pub fn split_of(scene: &str, seed: u64) -> &'static str {
    match seed.wrapping_add(egonav_core::hash::fnv1a(scene.as_bytes())) % 10 {
        0 => "val",
        1 => "test",
        _ => "train",
    }
}

const SPLIT_RULE: &str = "(seed + fnv1a(scene name)) mod 10: 0 val, 1 test, else train";

fn scene_files(args: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for a in args {
        if a.is_dir() {
            let mut inside: Vec<PathBuf> = std::fs::read_dir(a)
                .with_context(|| format!("reading --scenes folder {}", a.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "toml"))
                .collect();
            inside.sort();
            anyhow::ensure!(!inside.is_empty(), "--scenes folder {} holds no *.toml scene file", a.display());
            files.extend(inside);
        } else {
            anyhow::ensure!(a.is_file(), "--scenes {}: no such file or folder", a.display());
            files.push(a.clone());
        }
    }
    let mut seen = std::collections::BTreeSet::new();
    files.retain(|f| seen.insert(f.canonicalize().unwrap_or_else(|_| f.clone())));
    Ok(files)
}

fn plan(args: &Args) -> anyhow::Result<Vec<PlannedWalk>> {
    let files = scene_files(&args.scenes)?;
    let mut specs = Vec::new();
    let mut names: BTreeMap<String, PathBuf> = BTreeMap::new();
    for f in &files {
        let spec = SceneSpec::load(f)?;
        if let Some(other) = names.insert(spec.name.clone(), f.clone()) {
            anyhow::bail!(
                "{} and {} both name their scene {:?}: walk directories are named by scene",
                other.display(),
                f.display(),
                spec.name
            );
        }
        specs.push((f.clone(), spec));
    }
    let total_s = args.minutes * 60.0;
    let n = ((total_s / args.walk_seconds - 1e-9).ceil() as usize).max(specs.len());
    let s = specs.len();
    Ok((0..n)
        .filter_map(|j| {
            let (file, spec) = specs.get(j % s)?;
            let seed = args.seed_base + (j / s) as u64;
            let split = split_of(&spec.name, seed);
            Some(PlannedWalk {
                file: file.clone(),
                name: spec.name.clone(),
                category: spec.category.name().to_string(),
                seed,
                split,
                rel: format!("{split}/{}-s{seed}", spec.name),
            })
        })
        .collect())
}

fn write_index(out: &Path, config: &RunConfig, walks: &[WalkEntry]) -> anyhow::Result<Index> {
    let mut splits: BTreeMap<String, SplitTotals> =
        ["train", "val", "test"].iter().map(|s| ((*s).to_string(), SplitTotals::default())).collect();
    let mut scenes: BTreeMap<&str, std::collections::BTreeSet<&str>> = BTreeMap::new();
    for w in walks {
        let t = splits.entry(w.split.clone()).or_default();
        t.walks += 1;
        t.minutes += w.duration_s / 60.0;
        t.frames += w.frames;
        t.samples += w.samples;
        scenes.entry(&w.split).or_default().insert(&w.scene);
    }
    for (split, t) in &mut splits {
        t.scenes = scenes.get(split.as_str()).map_or(0, std::collections::BTreeSet::len);
    }
    let index = Index {
        format: INDEX_FORMAT.into(),
        version: INDEX_VERSION,
        config: config.clone(),
        splits,
        walks: walks.to_vec(),
    };
    let mut text = serde_json::to_string_pretty(&index)?;
    text.push('\n');
    egonav_fsio::write_atomic(&out.join(INDEX_FILE), &text)?;
    Ok(index)
}

fn read_index(path: &Path) -> anyhow::Result<Option<Index>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let index: Index =
        serde_json::from_str(&text).with_context(|| format!("{}: not a record index", path.display()))?;
    anyhow::ensure!(
        index.format == INDEX_FORMAT && index.version == INDEX_VERSION,
        "{}: field `format`/`version` = {:?}/{}: this build reads {INDEX_FORMAT:?} version {INDEX_VERSION}",
        path.display(),
        index.format,
        index.version
    );
    Ok(Some(index))
}

/// How a walk came to be finished in this run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Outcome {
    Skipped,
    Recorded,
    Resumed,
    Restarted,
}

struct WalkSetup {
    config: WalkConfig,
    writer: WriterOptions,
    ticks: u64,
    every: u64,
    ground_truth: bool,
}

/// Where an unfinished recording stands, if it can be continued.
struct ResumePoint {
    poses: u64,
    frames: u64,
    last_pose: Option<StampedPose>,
    frame_stamps: Vec<f64>,
}

fn resume_point(dir: &Path, info: &RecordingInfo, setup: &WalkSetup) -> Option<ResumePoint> {
    let rec = RecordingReader::open_unfinished(dir).ok()?;
    let mut on_disk = rec.manifest().clone();
    if on_disk.complete {
        return None;
    }
    (on_disk.frame_count, on_disk.pose_count) = (None, None);
    if on_disk != egonav_recording::Manifest::new(info) {
        return None;
    }
    let poses = rec.poses().poses();
    let (p, f) = (poses.len() as u64, rec.frame_count() as u64);
    // The tables are continued independently: poses from row p, frames from frame f.
    if p > setup.ticks || f > setup.ticks.div_ceil(setup.every) {
        return None;
    }
    let frame_stamps = (0..rec.frame_count()).filter_map(|i| rec.frame_stamp(i)).collect();
    Some(ResumePoint { poses: p, frames: f, last_pose: poses.last().copied(), frame_stamps })
}

fn same_pose(a: &StampedPose, b: &StampedPose) -> bool {
    let (ta, tb) = (a.world_from_rig.translation.vector, b.world_from_rig.translation.vector);
    let (qa, qb) = (a.world_from_rig.rotation.coords, b.world_from_rig.rotation.coords);
    (a.t - b.t).abs() < 1e-9 && (ta - tb).norm() < 1e-5 && (qa - qb).norm() < 1e-5
}

/// Records (or resumes) one walk; `Ok(false)` when what was on disk disagrees with the
/// re-simulation, so the caller restarts it.
fn record_walk(
    walk_plan: &PlannedWalk,
    dir: &Path,
    setup: &WalkSetup,
    allow_resume: bool,
    bar: &indicatif::ProgressBar,
    record: Option<&Path>,
) -> anyhow::Result<Option<bool>> {
    let scene = Scene::load(&walk_plan.file, walk_plan.seed)?;
    let bounds = scene.bounds;
    let mut walk = Walk::new(scene, walk_plan.seed, &setup.config)?;
    let mut recorder = match record {
        Some(dir) => {
            let file = dir.join(format!("{}.rrd", walk_plan.rel.replace(['/', '\\'], "-")));
            // Every frame the walk renders (they are what the recording holds).
            let mut r = egonav_viz::episode::Recorder::create(&file, &walk_plan.rel)?
                .with_camera_hz(f64::from(POSE_HZ) / setup.every as f64);
            r.scene(&walk.sim.world, bounds);
            Some(r)
        }
        None => None,
    };
    let info = RecordingInfo {
        source_kind: SourceKind::Synthetic,
        description: format!(
            "egonav record: human-like walker, scene {} ({}), seed {}, split {}, {}{}",
            walk_plan.name,
            walk_plan.file.display(),
            walk_plan.seed,
            walk_plan.split,
            if setup.ground_truth { "ground-truth poses" } else { "T265-like odometry" },
            if setup.config.sequence.odometry.enabled { "" } else { ", noise off" }
        ),
        intrinsics: walk.sim.intrinsics(),
        camera_mount: walk.sim.mount(),
        rig_from_odometry: Isometry3::identity(),
        pose_hz: f64::from(POSE_HZ),
        frame_hz: f64::from(POSE_HZ) / setup.every as f64,
    };
    let point = if allow_resume { resume_point(dir, &info, setup) } else { None };
    let resumed = point.is_some();
    let (mut writer, point) = match point {
        Some(point) => (RecordingWriter::resume(dir, setup.writer)?, point),
        None => {
            if dir.exists() {
                std::fs::remove_dir_all(dir)
                    .with_context(|| format!("removing unfinished {}", dir.display()))?;
            }
            let writer = RecordingWriter::create(dir, &info, setup.writer)?;
            (writer, ResumePoint { poses: 0, frames: 0, last_pose: None, frame_stamps: Vec::new() })
        }
    };
    for tick in 0..setup.ticks {
        let frame_tick = tick.is_multiple_of(setup.every);
        let frame_index = tick / setup.every;
        let render = frame_tick && frame_index >= point.frames;
        let obs = walk.observe(render)?;
        let pose = if setup.ground_truth { obs.pose } else { obs.odometry };
        if frame_tick
            && let Some(&stamp) = point.frame_stamps.get(frame_index as usize)
            && (stamp - pose.t).abs() > 1e-9
        {
            return Ok(None);
        }
        if tick + 1 == point.poses && point.last_pose.as_ref().is_some_and(|last| !same_pose(last, &pose)) {
            return Ok(None);
        }
        if let Some(r) = &mut recorder {
            r.walker(&walk.sim.world, &obs.pose.world_from_rig);
            if let Some(frame) = &obs.frame {
                r.frame(frame);
            }
        }
        if let Some(frame) = &obs.frame {
            writer.write_frame(frame)?;
        }
        if tick >= point.poses {
            writer.write_pose(&pose)?;
        }
        if tick + 1 < setup.ticks {
            walk.advance();
        }
        bar.inc(1);
    }
    writer.finish()?;
    if let Some(mut r) = recorder {
        r.finish().map_err(anyhow::Error::msg)?;
    }
    Ok(Some(resumed))
}

/// Index entry of a finished recording (counts, duration, distance, sample windows).
fn entry(walk_plan: &PlannedWalk, out: &Path) -> anyhow::Result<WalkEntry> {
    let dir = out.join(&walk_plan.rel);
    let rec = RecordingReader::open(&dir)?;
    let samples = egonav_data::SampleIndex::new(&rec, egonav_data::SampleConfig::default())?.len();
    let poses = rec.poses().poses();
    let distance_m: f32 = poses
        .windows(2)
        .map(|w| {
            (w[1].world_from_rig.translation.vector - w[0].world_from_rig.translation.vector).xy().norm()
        })
        .sum();
    Ok(WalkEntry {
        dir: walk_plan.rel.clone(),
        scene: walk_plan.name.clone(),
        scene_file: walk_plan.file.display().to_string(),
        category: walk_plan.category.clone(),
        seed: walk_plan.seed,
        split: walk_plan.split.to_string(),
        duration_s: rec.poses().span().map_or(0.0, |(a, b)| b - a),
        frames: rec.frame_count() as u64,
        poses: poses.len() as u64,
        distance_m: f64::from(distance_m),
        samples,
    })
}

fn complete(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join(layout::MANIFEST))
        .ok()
        .and_then(|t| egonav_recording::Manifest::parse(&t, &dir.join(layout::MANIFEST)).ok())
        .is_some_and(|m| m.complete)
}

fn dir_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .filter_map(Result::ok)
        .map(|e| {
            let p = e.path();
            if p.is_dir() { dir_bytes(&p) } else { e.metadata().map_or(0, |m| m.len()) }
        })
        .sum()
}

#[derive(Debug, Serialize)]
struct Summary {
    out: String,
    walks: usize,
    scenes: usize,
    categories: BTreeMap<String, usize>,
    skipped: usize,
    recorded: usize,
    resumed: usize,
    restarted: usize,
    minutes: f64,
    recorded_minutes: f64,
    wall_s: f64,
    sim_minutes_per_wall_minute: Option<f64>,
    disk_mb: f64,
    mb_per_minute: f64,
    samples: usize,
    samples_per_minute: f64,
    splits: BTreeMap<String, SplitTotals>,
}

/// Runs `egonav record`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.minutes.is_finite() && args.minutes > 0.0 && args.minutes <= 100_000.0,
        "--minutes {} must be in (0, 100000]",
        args.minutes
    );
    anyhow::ensure!(
        args.walk_seconds.is_finite() && (1.0..=3600.0).contains(&args.walk_seconds),
        "--walk-seconds {} must be in [1, 3600]",
        args.walk_seconds
    );
    anyhow::ensure!(
        args.frame_hz > 0 && POSE_HZ.is_multiple_of(args.frame_hz),
        "--frame-hz {} must divide the {POSE_HZ} Hz pose rate (1, 2, 4, 5, 10 or 20)",
        args.frame_hz
    );
    let walks = plan(&args)?;
    let mut config = WalkConfig::default();
    let rig = SensorRig::g1()?.with_resolution(args.resolution.width, args.resolution.height);
    config.sequence.camera.intrinsics = rig.intrinsics;
    config.sequence.override_intrinsics = true;
    if args.no_noise {
        config = config.noiseless();
    }
    let run_config = RunConfig {
        walk_seconds: args.walk_seconds,
        frame_hz: args.frame_hz,
        pose_hz: POSE_HZ,
        width: args.resolution.width,
        height: args.resolution.height,
        noise: !args.no_noise,
        poses: if args.ground_truth_poses { "ground_truth" } else { "odometry" }.into(),
        split_rule: SPLIT_RULE.into(),
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let index_path = args.out.join(INDEX_FILE);
    if let Some(old) = read_index(&index_path)? {
        anyhow::ensure!(
            old.config == run_config,
            "{} was recorded with other settings ({:?}); these are {:?}: record into another --out",
            index_path.display(),
            old.config,
            run_config
        );
    }
    let setup = WalkSetup {
        config,
        writer: WriterOptions { sync: !args.no_sync },
        ticks: (args.walk_seconds * f64::from(POSE_HZ)).round() as u64,
        every: u64::from(POSE_HZ / args.frame_hz),
        ground_truth: args.ground_truth_poses,
    };
    let todo: u64 = walks.iter().filter(|w| !complete(&args.out.join(&w.rel))).map(|_| setup.ticks).sum();
    let bar = if args.quiet { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new(todo) };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} ticks [{elapsed_precise}<{eta_precise}] {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let mut entries: Vec<WalkEntry> = Vec::new();
    let mut outcomes = Vec::new();
    write_index(&args.out, &run_config, &entries)?;
    for w in &walks {
        let dir = args.out.join(&w.rel);
        let outcome = if complete(&dir) {
            Outcome::Skipped
        } else {
            bar.set_message(w.rel.clone());
            let had_something = dir.exists();
            let record = args.record.as_deref();
            match record_walk(w, &dir, &setup, true, &bar, record)? {
                Some(true) => Outcome::Resumed,
                Some(false) if had_something => Outcome::Restarted,
                Some(false) => Outcome::Recorded,
                None => {
                    record_walk(w, &dir, &setup, false, &bar, record)?;
                    Outcome::Restarted
                }
            }
        };
        outcomes.push(outcome);
        entries.push(entry(w, &args.out)?);
        write_index(&args.out, &run_config, &entries)?;
    }
    bar.finish_and_clear();
    let wall_s = start.elapsed().as_secs_f64();
    let index = write_index(&args.out, &run_config, &entries)?;
    let count = |o: Outcome| outcomes.iter().filter(|x| **x == o).count();
    let minutes: f64 = entries.iter().map(|e| e.duration_s / 60.0).sum();
    let recorded_minutes: f64 = entries
        .iter()
        .zip(&outcomes)
        .filter(|(_, o)| **o != Outcome::Skipped)
        .map(|(e, _)| e.duration_s / 60.0)
        .sum();
    let disk_mb = entries.iter().map(|e| dir_bytes(&args.out.join(&e.dir))).sum::<u64>() as f64 / 1e6;
    let samples: usize = entries.iter().map(|e| e.samples).sum();
    let mut categories = BTreeMap::new();
    for e in &entries {
        *categories.entry(e.category.clone()).or_insert(0) += 1;
    }
    let summary = Summary {
        out: args.out.display().to_string(),
        walks: entries.len(),
        scenes: walks.iter().map(|w| &w.name).collect::<std::collections::BTreeSet<_>>().len(),
        categories,
        skipped: count(Outcome::Skipped),
        recorded: count(Outcome::Recorded),
        resumed: count(Outcome::Resumed),
        restarted: count(Outcome::Restarted),
        minutes,
        recorded_minutes,
        wall_s,
        sim_minutes_per_wall_minute: (recorded_minutes > 0.0).then(|| recorded_minutes / (wall_s / 60.0)),
        disk_mb,
        mb_per_minute: disk_mb / minutes.max(1e-9),
        samples,
        samples_per_minute: samples as f64 / minutes.max(1e-9),
        splits: index.splits,
    };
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
