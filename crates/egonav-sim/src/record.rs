//! Training data from the human-like walker (`egonav record`): walks through generated scenes,
//! written as recordings (one per walk) in the format a real chest rig writes, with a
//! train/val/test split by (scene, seed) and an index, `splits.json`.
//!
//! Walks are enumerated round-robin over the scene files, seed by seed (walk `j` is scene
//! `j mod S` with seed `seed_base + j / S`), so M minutes spread over many generated scenes. The
//! split of a walk is a fixed function of its scene name and seed ([`split_of`]), never of time
//! inside a walk. Resumable: finished walks are skipped; an unfinished one is re-simulated without
//! rendering up to its last complete row (the world is deterministic), checked against what is on
//! disk, and continued with `RecordingWriter::resume`; if anything disagrees it is restarted from
//! scratch. The index is rewritten atomically after every walk, so a kill leaves it listing only
//! whole walks (`tests/crash.rs`).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use egonav_core::RgbdFrame;
use egonav_core::StampedPose;
use egonav_core::math::{Isometry3, Real};
use egonav_recording::{RecordingInfo, RecordingReader, RecordingWriter, SourceKind, WriterOptions, layout};
use serde::{Deserialize, Serialize};

use crate::scene::{Scene, SceneSpec};
use crate::walker::{Walk, WalkConfig};
use crate::world::World;

/// Pose rate of every recording, Hz.
pub const POSE_HZ: u32 = 20;
/// The index's file name in the output folder.
pub const INDEX_FILE: &str = "splits.json";
/// [`Index::format`].
pub const INDEX_FORMAT: &str = "egonav-record-splits";
/// [`Index::version`].
pub const INDEX_VERSION: u32 = 1;
/// [`split_of`] in words, as the index states it.
pub const SPLIT_RULE: &str = "(seed + fnv1a(scene name)) mod 10: 0 val, 1 test, else train";

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A setting out of range (the message names it and its value).
    #[error("{0}")]
    Setting(String),
    /// A scene, the world or the walker.
    #[error(transparent)]
    Sim(#[from] crate::SimError),
    /// Reading or writing a recording.
    #[error(transparent)]
    Recording(#[from] egonav_recording::RecordingError),
    /// Counting a recording's sample windows.
    #[error(transparent)]
    Data(#[from] egonav_data::DataError),
    /// A file or folder.
    #[error("{path}: {message}")]
    File {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The walk observer (a rerun recording, say).
    #[error("{0}")]
    Observer(String),
}

fn file_error(path: &Path, e: impl std::fmt::Display) -> RecordError {
    RecordError::File { path: path.to_path_buf(), message: e.to_string() }
}

/// What to record.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    /// Scene files and/or folders of them (every `*.toml` inside).
    pub scenes: Vec<PathBuf>,
    /// Minutes of walking in all (rounded up to whole walks; at least one walk per scene).
    pub minutes: f64,
    /// Output folder: `<split>/<scene>-s<seed>/` per walk and [`INDEX_FILE`].
    pub out: PathBuf,
    /// Length of one walk, s.
    pub walk_seconds: f64,
    /// Camera frame rate, Hz: a divisor of [`POSE_HZ`].
    pub frame_hz: u32,
    /// Seed of the first walk of each scene.
    pub seed_base: u64,
    /// The walker, world, camera and odometry (intrinsics included).
    pub walk: WalkConfig,
    /// Whether the sensors and tracking are noisy (as the index records it).
    pub noise: bool,
    /// Ground-truth rig poses instead of the drifting odometry.
    pub ground_truth_poses: bool,
    /// fsync after every image and row.
    pub sync: bool,
}

/// What fixes the content of every walk; a folder is only ever extended with the same settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// s.
    pub walk_seconds: f64,
    /// Hz.
    pub frame_hz: u32,
    /// Hz.
    pub pose_hz: u32,
    /// Camera width, px.
    pub width: u32,
    /// Camera height, px.
    pub height: u32,
    /// Sensor and tracking noise on.
    pub noise: bool,
    /// `odometry` or `ground_truth`.
    pub poses: String,
    /// [`SPLIT_RULE`].
    pub split_rule: String,
}

/// One walk in the index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkEntry {
    /// Recording directory, relative to the index.
    pub dir: String,
    /// Scene name.
    pub scene: String,
    /// Scene file, as given.
    pub scene_file: String,
    /// Scene category.
    pub category: String,
    /// Layout seed.
    pub seed: u64,
    /// `train`, `val` or `test`.
    pub split: String,
    /// s.
    pub duration_s: f64,
    /// Frames written.
    pub frames: u64,
    /// Poses written.
    pub poses: u64,
    /// Ground walked by the rig, m.
    pub distance_m: f64,
    /// Sample windows (`egonav_data::SampleConfig::default`).
    pub samples: usize,
}

/// Totals of one split.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SplitTotals {
    /// Walks.
    pub walks: usize,
    /// Minutes.
    pub minutes: f64,
    /// Frames.
    pub frames: u64,
    /// Sample windows.
    pub samples: usize,
    /// Distinct scenes.
    pub scenes: usize,
}

/// `splits.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Index {
    /// [`INDEX_FORMAT`].
    pub format: String,
    /// [`INDEX_VERSION`].
    pub version: u32,
    /// The settings every walk was recorded with.
    pub config: RunConfig,
    /// Totals per split.
    pub splits: BTreeMap<String, SplitTotals>,
    /// The walks finished, in plan order.
    pub walks: Vec<WalkEntry>,
}

impl Index {
    /// Reads `path`; `None` when it does not exist; a damaged file or another format or version
    /// is refused, naming the file.
    pub fn read(path: &Path) -> Result<Option<Self>, RecordError> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(file_error(path, e)),
        };
        let index: Self =
            serde_json::from_str(&text).map_err(|e| file_error(path, format!("not a record index: {e}")))?;
        if index.format != INDEX_FORMAT || index.version != INDEX_VERSION {
            return Err(file_error(
                path,
                format!(
                    "field `format`/`version` = {:?}/{}: this build reads {INDEX_FORMAT:?} version {INDEX_VERSION}",
                    index.format, index.version
                ),
            ));
        }
        Ok(Some(index))
    }

    /// The index of `walks` recorded with `config`, its split totals summed.
    pub fn of(config: &RunConfig, walks: &[WalkEntry]) -> Self {
        let mut splits: BTreeMap<String, SplitTotals> =
            ["train", "val", "test"].iter().map(|s| ((*s).to_string(), SplitTotals::default())).collect();
        let mut scenes: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
        for w in walks {
            let t = splits.entry(w.split.clone()).or_default();
            t.walks += 1;
            t.minutes += w.duration_s / 60.0;
            t.frames += w.frames;
            t.samples += w.samples;
            scenes.entry(&w.split).or_default().insert(&w.scene);
        }
        for (split, t) in &mut splits {
            t.scenes = scenes.get(split.as_str()).map_or(0, BTreeSet::len);
        }
        Self {
            format: INDEX_FORMAT.into(),
            version: INDEX_VERSION,
            config: config.clone(),
            splits,
            walks: walks.to_vec(),
        }
    }

    /// Writes it into `out` atomically.
    pub fn write(&self, out: &Path) -> Result<(), RecordError> {
        let path = out.join(INDEX_FILE);
        let mut text = serde_json::to_string_pretty(self).map_err(|e| file_error(&path, e))?;
        text.push('\n');
        egonav_fsio::write_atomic(&path, &text).map_err(|e| file_error(&e.path, e.source))
    }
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

/// One walk of the plan.
#[derive(Clone, Debug)]
pub struct PlannedWalk {
    /// Scene file.
    pub file: PathBuf,
    /// Scene name.
    pub name: String,
    /// Scene category.
    pub category: String,
    /// Layout seed.
    pub seed: u64,
    /// [`split_of`].
    pub split: &'static str,
    /// Its folder relative to the output: `<split>/<scene>-s<seed>`.
    pub rel: String,
}

fn scene_files(args: &[PathBuf]) -> Result<Vec<PathBuf>, RecordError> {
    let mut files = Vec::new();
    for a in args {
        if a.is_dir() {
            let mut inside: Vec<PathBuf> = std::fs::read_dir(a)
                .map_err(|e| file_error(a, format!("reading the scenes folder: {e}")))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "toml"))
                .collect();
            inside.sort();
            if inside.is_empty() {
                return Err(file_error(a, "the scenes folder holds no *.toml scene file"));
            }
            files.extend(inside);
        } else if a.is_file() {
            files.push(a.clone());
        } else {
            return Err(file_error(a, "no such scene file or folder"));
        }
    }
    let mut seen = BTreeSet::new();
    files.retain(|f| seen.insert(f.canonicalize().unwrap_or_else(|_| f.clone())));
    Ok(files)
}

/// The walks `options` ask for, in order.
pub fn plan(options: &RecordOptions) -> Result<Vec<PlannedWalk>, RecordError> {
    let files = scene_files(&options.scenes)?;
    let mut specs = Vec::new();
    let mut names: BTreeMap<String, PathBuf> = BTreeMap::new();
    for f in &files {
        let spec = SceneSpec::load(f)?;
        if let Some(other) = names.insert(spec.name.clone(), f.clone()) {
            return Err(file_error(
                f,
                format!(
                    "names its scene {:?} as {} does: walk directories are named by scene",
                    spec.name,
                    other.display()
                ),
            ));
        }
        specs.push((f.clone(), spec));
    }
    let total_s = options.minutes * 60.0;
    let n = ((total_s / options.walk_seconds - 1e-9).ceil() as usize).max(specs.len());
    let s = specs.len();
    Ok((0..n)
        .filter_map(|j| {
            let (file, spec) = specs.get(j % s)?;
            let seed = options.seed_base + (j / s) as u64;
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

/// Sees each walk as it is recorded (a rerun recording of it, say); it changes nothing.
pub trait WalkObserver {
    /// A walk begins: its folder relative to the output, the world and its bounds, the camera
    /// rate.
    fn walk_started(
        &mut self,
        walk: &PlannedWalk,
        world: &World,
        bounds: [Real; 4],
        camera_hz: f64,
    ) -> Result<(), String>;
    /// One 20 Hz tick: the world, the walker's true rig pose and the frame rendered, if any.
    fn tick(&mut self, world: &World, world_from_rig: &Isometry3, frame: Option<&RgbdFrame>);
    /// The walk is written.
    fn walk_finished(&mut self) -> Result<(), String>;
}

/// Observes nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Unobserved;

impl WalkObserver for Unobserved {
    fn walk_started(&mut self, _: &PlannedWalk, _: &World, _: [Real; 4], _: f64) -> Result<(), String> {
        Ok(())
    }
    fn tick(&mut self, _: &World, _: &Isometry3, _: Option<&RgbdFrame>) {}
    fn walk_finished(&mut self) -> Result<(), String> {
        Ok(())
    }
}

/// How a walk came to be finished in this run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Complete on disk already.
    Skipped,
    /// Recorded from nothing.
    Recorded,
    /// An unfinished one continued.
    Resumed,
    /// An unfinished one that disagreed with the re-simulation, recorded again.
    Restarted,
}

struct WalkSetup<'a> {
    config: &'a WalkConfig,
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

fn resume_point(dir: &Path, info: &RecordingInfo, setup: &WalkSetup<'_>) -> Option<ResumePoint> {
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

/// Records (or resumes) one walk; `Ok(None)` when what was on disk disagrees with the
/// re-simulation (the caller restarts it), `Ok(Some(resumed))` otherwise.
fn record_walk(
    walk_plan: &PlannedWalk,
    dir: &Path,
    setup: &WalkSetup<'_>,
    allow_resume: bool,
    on_tick: &mut dyn FnMut(),
    observer: &mut dyn WalkObserver,
) -> Result<Option<bool>, RecordError> {
    let scene = Scene::load(&walk_plan.file, walk_plan.seed)?;
    let bounds = scene.bounds;
    let mut walk = Walk::new(scene, walk_plan.seed, setup.config)?;
    let camera_hz = f64::from(POSE_HZ) / setup.every as f64;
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
        frame_hz: camera_hz,
    };
    let point = if allow_resume { resume_point(dir, &info, setup) } else { None };
    let resumed = point.is_some();
    let (mut writer, point) = match point {
        Some(point) => (RecordingWriter::resume(dir, setup.writer)?, point),
        None => {
            if dir.exists() {
                std::fs::remove_dir_all(dir)
                    .map_err(|e| file_error(dir, format!("removing unfinished: {e}")))?;
            }
            let writer = RecordingWriter::create(dir, &info, setup.writer)?;
            (writer, ResumePoint { poses: 0, frames: 0, last_pose: None, frame_stamps: Vec::new() })
        }
    };
    observer.walk_started(walk_plan, &walk.sim.world, bounds, camera_hz).map_err(RecordError::Observer)?;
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
        observer.tick(&walk.sim.world, &obs.pose.world_from_rig, obs.frame.as_ref());
        if let Some(frame) = &obs.frame {
            writer.write_frame(frame)?;
        }
        if tick >= point.poses {
            writer.write_pose(&pose)?;
        }
        if tick + 1 < setup.ticks {
            walk.advance();
        }
        on_tick();
    }
    writer.finish()?;
    observer.walk_finished().map_err(RecordError::Observer)?;
    Ok(Some(resumed))
}

/// Index entry of a finished recording (counts, duration, distance, sample windows).
fn entry(walk_plan: &PlannedWalk, out: &Path) -> Result<WalkEntry, RecordError> {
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

/// Whether `dir` holds a finished recording.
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

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The output folder.
    pub out: String,
    /// Walks in the index.
    pub walks: usize,
    /// Distinct scenes.
    pub scenes: usize,
    /// Walks per category.
    pub categories: BTreeMap<String, usize>,
    /// Walks complete already.
    pub skipped: usize,
    /// Recorded from nothing.
    pub recorded: usize,
    /// Continued.
    pub resumed: usize,
    /// Recorded again.
    pub restarted: usize,
    /// Minutes in the index.
    pub minutes: f64,
    /// Minutes this run recorded.
    pub recorded_minutes: f64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Simulated minutes per wall minute, when it recorded anything.
    pub sim_minutes_per_wall_minute: Option<f64>,
    /// Size on disk, MB.
    pub disk_mb: f64,
    /// MB per minute of walking.
    pub mb_per_minute: f64,
    /// Sample windows.
    pub samples: usize,
    /// Sample windows per minute of walking.
    pub samples_per_minute: f64,
    /// Totals per split.
    pub splits: BTreeMap<String, SplitTotals>,
}

/// How far a run is.
#[derive(Clone, Copy, Debug)]
pub enum Progress<'a> {
    /// The ticks to simulate in all (walks not yet complete).
    Planned {
        /// Ticks.
        ticks: u64,
    },
    /// A walk begins (its folder relative to the output).
    Walk(&'a str),
    /// One tick simulated.
    Tick,
}

/// Records what `options` ask for into `options.out`, resuming what an earlier run of the same
/// settings left; `observer` sees every walk recorded, `progress` hears how far it is.
pub fn record(
    options: &RecordOptions,
    observer: &mut dyn WalkObserver,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Summary, RecordError> {
    let o = options;
    if !(o.minutes.is_finite() && o.minutes > 0.0 && o.minutes <= 100_000.0) {
        return Err(RecordError::Setting(format!("--minutes {} must be in (0, 100000]", o.minutes)));
    }
    if !(o.walk_seconds.is_finite() && (1.0..=3600.0).contains(&o.walk_seconds)) {
        return Err(RecordError::Setting(format!("--walk-seconds {} must be in [1, 3600]", o.walk_seconds)));
    }
    if o.frame_hz == 0 || !POSE_HZ.is_multiple_of(o.frame_hz) {
        return Err(RecordError::Setting(format!(
            "--frame-hz {} must divide the {POSE_HZ} Hz pose rate (1, 2, 4, 5, 10 or 20)",
            o.frame_hz
        )));
    }
    let walks = plan(o)?;
    let intrinsics = &o.walk.sequence.camera.intrinsics;
    let run_config = RunConfig {
        walk_seconds: o.walk_seconds,
        frame_hz: o.frame_hz,
        pose_hz: POSE_HZ,
        width: intrinsics.width,
        height: intrinsics.height,
        noise: o.noise,
        poses: if o.ground_truth_poses { "ground_truth" } else { "odometry" }.into(),
        split_rule: SPLIT_RULE.into(),
    };
    std::fs::create_dir_all(&o.out).map_err(|e| file_error(&o.out, format!("creating: {e}")))?;
    let index_path = o.out.join(INDEX_FILE);
    if let Some(old) = Index::read(&index_path)?
        && old.config != run_config
    {
        return Err(file_error(
            &index_path,
            format!(
                "was recorded with other settings ({:?}); these are {run_config:?}: record into another --out",
                old.config
            ),
        ));
    }
    let setup = WalkSetup {
        config: &o.walk,
        writer: WriterOptions { sync: o.sync },
        ticks: (o.walk_seconds * f64::from(POSE_HZ)).round() as u64,
        every: u64::from(POSE_HZ / o.frame_hz),
        ground_truth: o.ground_truth_poses,
    };
    let todo: u64 = walks.iter().filter(|w| !complete(&o.out.join(&w.rel))).map(|_| setup.ticks).sum();
    progress(Progress::Planned { ticks: todo });
    let start = Instant::now();
    let mut entries: Vec<WalkEntry> = Vec::new();
    let mut outcomes = Vec::new();
    Index::of(&run_config, &entries).write(&o.out)?;
    for w in &walks {
        let dir = o.out.join(&w.rel);
        let outcome = if complete(&dir) {
            Outcome::Skipped
        } else {
            progress(Progress::Walk(&w.rel));
            let had_something = dir.exists();
            let mut tick = || progress(Progress::Tick);
            match record_walk(w, &dir, &setup, true, &mut tick, observer)? {
                Some(true) => Outcome::Resumed,
                Some(false) if had_something => Outcome::Restarted,
                Some(false) => Outcome::Recorded,
                None => {
                    record_walk(w, &dir, &setup, false, &mut tick, observer)?;
                    Outcome::Restarted
                }
            }
        };
        outcomes.push(outcome);
        entries.push(entry(w, &o.out)?);
        Index::of(&run_config, &entries).write(&o.out)?;
    }
    let wall_s = start.elapsed().as_secs_f64();
    let index = Index::of(&run_config, &entries);
    index.write(&o.out)?;
    let count = |x: Outcome| outcomes.iter().filter(|y| **y == x).count();
    let minutes: f64 = entries.iter().map(|e| e.duration_s / 60.0).sum();
    let recorded_minutes: f64 = entries
        .iter()
        .zip(&outcomes)
        .filter(|(_, x)| **x != Outcome::Skipped)
        .map(|(e, _)| e.duration_s / 60.0)
        .sum();
    let disk_mb = entries.iter().map(|e| dir_bytes(&o.out.join(&e.dir))).sum::<u64>() as f64 / 1e6;
    let samples: usize = entries.iter().map(|e| e.samples).sum();
    let mut categories = BTreeMap::new();
    for e in &entries {
        *categories.entry(e.category.clone()).or_insert(0) += 1;
    }
    Ok(Summary {
        out: o.out.display().to_string(),
        walks: entries.len(),
        scenes: walks.iter().map(|w| &w.name).collect::<BTreeSet<_>>().len(),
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
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ten consecutive seeds of a scene: 8 train, 1 val, 1 test.
    #[test]
    fn ten_seeds_of_a_scene_split_eight_one_one() {
        for scene in ["office", "corridor_t", "glass_atrium"] {
            let splits: Vec<&str> = (0..10).map(|s| split_of(scene, s)).collect();
            let n = |x: &str| splits.iter().filter(|s| **s == x).count();
            assert_eq!((n("train"), n("val"), n("test")), (8, 1, 1), "{scene}: {splits:?}");
        }
    }
}
