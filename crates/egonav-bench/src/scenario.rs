//! Scenario files (`scenarios/*.toml`): one episode's world, sensors, latency, operator and stack
//! overrides. Loading goes through a `toml::Value` so that overrides (a suite's, a sweep's
//! `--param KEY=V`) apply to the same tree before it is checked; every error names the file, the
//! key path and the value.
//!
//! ```toml
//! name = "office"                 # also feeds the RNG streams
//! scene = "../scenes/office.toml" # relative to this file
//! seed = 0                        # scene layout seed (a suite may give several)
//! duration_s = 60.0
//! # category = "static"           # Table II column; the scene's by default
//! # start = [1.0, 2.0, 90.0]      # x, y, yaw (degrees); the scene's by default
//! # allowed_area = [x0, y0, x1, y1]  # leaving it is an intervention; the scene's bounds by default
//! [pedestrians]  # enabled, speed_scale, oblivious, [[pedestrians.add]] (scene-file syntax)
//! [doors]        # mode = "open" | "closed" | …, closed_until_s, [[doors.add]] (scene-file syntax)
//! [robot]        # backend = "kinematic" (the lag-and-noise disc, default) | "mujoco" (the G1 in MuJoCo)
//! [sensors]      # depth_noise, odometry_drift, tracking_noise, gait_motion, glass_label
//! [latency]      # model = "fixed" (seconds) | "normal" (mean, std, min, max) | "replay" (file) | "budgeted"
//! [operator]     # see `OperatorParams`
//! [stack]        # predictor, model, samples, ddim_steps, ddpm_steps, guidance, video, stale_after_s,
//!                # plan_stale_after_s, min_depth_fraction, max_pose_speed, max_pose_yaw_rate, [stack.rhc]
//! [faults]       # fault injection: see `crate::faults`
//! ```

use std::path::{Path, PathBuf};

use egonav_core::math::Real;
use egonav_rhc::RhcParams;
use egonav_sim::scene::{Category as SceneCategory, DoorMode, DoorSpec, PedestrianSpec, Scene, SceneSpec};
use egonav_sim::world::RobotBackend;
use egonav_stack::{
    KeyframeChoice, LatencyModel, StackConfig, StackError, free_space_carving, keyframe_policy,
};
use serde::Deserialize;

use crate::faults::FaultSettings;
use crate::operator::OperatorParams;
use crate::paths::AllowedRoots;
use crate::{BenchError, Result};

pub use egonav_stack::PredictorKind;

/// `[pedestrians]`: changes to the scene's pedestrians.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PedestrianOverrides {
    /// Keep the scene's pedestrians (`true`).
    pub enabled: bool,
    /// Multiplies every preferred speed (`1.0`).
    pub speed_scale: Real,
    /// Make every pedestrian ignore (or notice) the robot; the scene's choice when unset.
    pub oblivious: Option<bool>,
    /// Extra pedestrian entries, in the scene file's syntax.
    pub add: Vec<PedestrianSpec>,
}

impl Default for PedestrianOverrides {
    fn default() -> Self {
        Self { enabled: true, speed_scale: 1.0, oblivious: None, add: Vec::new() }
    }
}

/// `[doors]`: changes to the scene's doors.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DoorOverrides {
    /// Every door's mode; the scene's when unset.
    pub mode: Option<DoorMode>,
    /// Every door's `closed_until_s` (mode `closed_for`).
    pub closed_until_s: Option<Real>,
    /// Extra doors, in the scene file's syntax.
    pub add: Vec<DoorSpec>,
}

/// `[robot]`: what moves the robot's body.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSettings {
    /// The kinematic baseline body, or the G1's MJCF in MuJoCo walked by Unitree's policy.
    pub backend: RobotBackend,
    /// Whether the MuJoCo body's locomotion service holds the commanded heading
    /// (`egonav_mujoco::HeadingLoop`; `false`: the policy alone, which drifts to its right walking
    /// straight, as the stack's follower corrects). `docs/mujoco.md` has both measured.
    pub heading_loop: bool,
}

/// `[sensors]`: which noise sources are on (all by default) and how glass is labelled.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSettings {
    /// D455-like depth noise, holes and flying pixels.
    pub depth_noise: bool,
    /// T265-like odometry drift.
    pub odometry_drift: bool,
    /// Locomotion tracking noise.
    pub tracking_noise: bool,
    /// Gait bob and sway of the camera.
    pub gait_motion: bool,
    /// The label the segmenter gives glass (a class name or "none"); the scene's when unset.
    pub glass_label: Option<String>,
}

impl Default for SensorSettings {
    fn default() -> Self {
        Self {
            depth_noise: true,
            odometry_drift: true,
            tracking_noise: true,
            gait_motion: true,
            glass_label: None,
        }
    }
}

/// `[latency]`: when a prediction's plan reaches the controller.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum LatencySpec {
    /// Lockstep, every plan `seconds` after its observation (`0.5`: the paper's 2 Hz loop).
    Fixed {
        /// Seconds.
        seconds: f64,
    },
    /// Lockstep, drawn per plan from a normal distribution clamped to `[min, max]`.
    Normal {
        /// Mean, s.
        mean: f64,
        /// Standard deviation, s.
        std: f64,
        /// Lower clamp, s (`0`).
        #[serde(default)]
        min: Option<f64>,
        /// Upper clamp, s (mean + 6 std).
        #[serde(default)]
        max: Option<f64>,
    },
    /// Lockstep, replaying measured latencies (one number per line, seconds), cycling.
    Replay {
        /// The timings file, relative to the scenario file.
        file: PathBuf,
    },
    /// Budgeted: the measured compute time of each prediction advances sim time.
    Budgeted,
}

impl Default for LatencySpec {
    fn default() -> Self {
        Self::Fixed { seconds: 0.5 }
    }
}

/// `[stack.rhc]`: controller knobs; the shipped defaults (`RhcParams::default`) when unset.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RhcOverrides {
    /// Start from the paper's controller ([`RhcParams::paper`]: the 16 cm ball query, standing
    /// when nothing is free, no guard) instead of the shipped defaults; the other keys apply on
    /// top.
    pub paper: Option<bool>,
    /// Momentum weight per metre.
    pub momentum_weight: Option<f32>,
    /// Whether the estimated latency's segment of each plan is discarded.
    pub latency_compensation: Option<bool>,
    /// Initial latency estimate, s.
    pub latency_initial_s: Option<f64>,
    /// Blend time between plans, s.
    pub blend_s: Option<f64>,
    /// k of k-means.
    pub clusters: Option<usize>,
    /// The clustered future step (39 = 2 s).
    pub cluster_step: Option<usize>,
    /// Future steps checked for collisions.
    pub collision_steps: Option<usize>,
    /// Radius of the collision query around each future position, m (the paper's 0.16; the
    /// bench's G1 collision cylinder is 0.25 in radius).
    pub collision_radius_m: Option<f32>,
    /// Whether the collision query runs in the plane over the heights of the robot's body (a disc
    /// of `collision_radius_m` around the path) instead of the paper's ball at the rig's height.
    pub collision_footprint: Option<bool>,
    /// With `collision_footprint`: the lowest height of the body relative to the rig, m (`-1.05`).
    pub footprint_bottom_m: Option<f32>,
    /// Highest, m (`0.21`).
    pub footprint_top_m: Option<f32>,
    /// Whether the collision query's cloud moves what stands beyond the end of the floor (seen
    /// through glass) to where the floor ends (`egonav_vm::GroundContact`; `true`, the stack's
    /// default, but `false` under `paper = true`; `false`: the paper's cloud).
    pub ground_contact: Option<bool>,
    /// With ground contact on: how far beyond the floor's end a surface must be to move, m (`0.5`).
    pub ground_contact_margin_m: Option<f32>,
    /// With ground contact on: whether the panes it finds are remembered in the world frame
    /// beyond the keyframes (`egonav_vm::ObstacleMemory`; `true`, the stack's default).
    pub pane_memory: Option<bool>,
    /// With the pane memory on: whether it also keeps the walls and static obstacles seen within
    /// its reach, forgotten once the newest frame sees past them (`egonav_vm::ObstacleMemory`;
    /// `true`, the stack's default).
    pub obstacle_memory: Option<bool>,
    /// Whether the robot turns in place toward the most open bearing when no candidate is free
    /// (`false`: it stands, as the paper's stack does).
    pub recovery_turn: Option<bool>,
    /// Whether a robot already within the collision radius of something keeps the futures that
    /// leave it (`true`; `false`: every future starting inside the radius is dropped, as in the
    /// paper's filter; `RecoveryParams::escape`).
    pub recovery_escape: Option<bool>,
    /// How far along each bearing the recovery probes free space, m (`RecoveryParams::probe_m`).
    pub recovery_probe_m: Option<f32>,
    /// Whether each command is checked against the newest obstacle index at the control rate,
    /// its translation cut when it would take the body into an obstacle (`true`; `false`: the
    /// plan followed as it is, as in the paper's stack).
    pub guard: Option<bool>,
    /// How far ahead the guard rolls a command out, s (`0.6`).
    pub guard_horizon_s: Option<f32>,
    /// Path follower lookahead, s.
    pub lookahead_s: Option<f64>,
    /// Forward speed limit of the follower, m/s.
    pub max_forward: Option<f32>,
    /// Yaw-rate limit of the follower, rad/s.
    pub max_yaw_rate: Option<f32>,
}

impl RhcOverrides {
    /// `p` with these overrides applied (on the paper's controller instead with `paper = true`).
    pub fn apply(&self, mut p: RhcParams) -> RhcParams {
        if self.paper == Some(true) {
            p = RhcParams::paper();
        }
        macro_rules! set {
            ($($field:ident => $target:expr),* $(,)?) => {$( if let Some(v) = self.$field { $target = v; } )*};
        }
        set!(
            momentum_weight => p.momentum_weight,
            latency_compensation => p.latency.compensate,
            latency_initial_s => p.latency.initial_s,
            blend_s => p.blend_s,
            clusters => p.clusters,
            cluster_step => p.cluster_step,
            collision_steps => p.collision_steps,
            collision_radius_m => p.collision.radius,
            lookahead_s => p.follower.lookahead_s,
            max_forward => p.follower.max_forward,
            max_yaw_rate => p.follower.max_yaw_rate,
            recovery_turn => p.recovery.turn,
            recovery_escape => p.recovery.escape,
            recovery_probe_m => p.recovery.probe_m,
            guard => p.guard.enabled,
            guard_horizon_s => p.guard.horizon_s,
        );
        match self.collision_footprint {
            Some(true) => {
                let mut f = p.collision.footprint.unwrap_or_default();
                set!(footprint_bottom_m => f.bottom, footprint_top_m => f.top);
                p.collision.footprint = Some(f);
            }
            Some(false) => p.collision.footprint = None,
            None => {}
        }
        match self.ground_contact {
            Some(true) => p.ground_contact = Some(p.ground_contact.unwrap_or_default()),
            Some(false) => p.ground_contact = None,
            None => {}
        }
        if let Some(g) = p.ground_contact.as_mut() {
            set!(
                ground_contact_margin_m => g.margin_m,
                pane_memory => g.pane_memory,
                obstacle_memory => g.obstacle_memory
            );
        }
        p
    }
}

/// `[stack]`: what drives the robot.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StackOverrides {
    /// The predictor (`model`).
    pub predictor: PredictorKind,
    /// The model directory (relative to the scenario file); the shipped default when unset.
    pub model: Option<PathBuf>,
    /// Candidates per cycle (the model's default, 64, when unset).
    pub samples: Option<usize>,
    /// DDIM skip steps of the hybrid sampler.
    pub ddim_steps: Option<usize>,
    /// DDPM tail steps of the hybrid sampler.
    pub ddpm_steps: Option<usize>,
    /// Classifier-free guidance scale.
    pub guidance: Option<f64>,
    /// Whether the video branch is used (`true`; `false` is the paper's "w/o DINOv3").
    pub video: Option<bool>,
    /// Sensors are stale after this long without a usable frame or a pose, s (`0.5`).
    pub stale_after_s: Option<f64>,
    /// The plan is stale when its observation is older than this, s (`1.5`).
    pub plan_stale_after_s: Option<f64>,
    /// Frames with valid depth in fewer than this fraction of pixels are unusable (`0.05`).
    pub min_depth_fraction: Option<f32>,
    /// Odometry faster than this is a jump, m/s (`2.5`).
    pub max_pose_speed: Option<f64>,
    /// Odometry turning faster than this is a jump, rad/s (`3.0`).
    pub max_pose_yaw_rate: Option<f64>,
    /// Keyframes the visual memory is built from (`32`, the paper's rolling buffer).
    pub buffer_capacity: Option<usize>,
    /// Which frames become keyframes: `every` (each frame, the paper's rolling buffer: 32 of the
    /// bench's 20 Hz frames remember 1.6 s) or `by-place` (a frame once the rig moved
    /// `keyframe_travel_m` or turned `keyframe_turn_rad` since the last keyframe). Unset: the
    /// stack's default, by place.
    pub keyframes: Option<KeyframeChoice>,
    /// With `by-place`: the travel that makes a keyframe, m (the stack's default: 0.3).
    pub keyframe_travel_m: Option<f32>,
    /// With `by-place`: the turn that makes a keyframe, rad (0.35).
    pub keyframe_turn_rad: Option<f32>,
    /// Whether the newest frame carves free space in the visual memory (`false`, the stack's
    /// default: the paper's panorama of the keyframes alone; see `StackConfig::vm`).
    pub carve_free_space: Option<bool>,
    /// Controller knobs.
    pub rhc: RhcOverrides,
}

impl StackOverrides {
    /// `c` with these overrides applied (the stack's own settings; the sampler's and the
    /// predictor's go to the predictor factory). Refused: keyframe distances with
    /// `keyframes = "every"` ([`egonav_stack::keyframe_policy`]).
    pub fn apply(&self, mut c: StackConfig) -> std::result::Result<StackConfig, StackError> {
        c.rhc = self.rhc.apply(c.rhc);
        macro_rules! set {
            ($($field:ident),* $(,)?) => {$( if let Some(v) = self.$field { c.$field = v; } )*};
        }
        set!(
            stale_after_s,
            plan_stale_after_s,
            min_depth_fraction,
            max_pose_speed,
            max_pose_yaw_rate,
            buffer_capacity
        );
        c.keyframes =
            keyframe_policy(c.keyframes, self.keyframes, self.keyframe_travel_m, self.keyframe_turn_rad)?;
        c.vm = free_space_carving(c.vm, self.carve_free_space);
        Ok(c)
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    scene: PathBuf,
    #[serde(default)]
    seed: u64,
    duration_s: f64,
    #[serde(default)]
    category: Option<String>,
    #[serde(default)]
    start: Option<[Real; 3]>,
    #[serde(default)]
    allowed_area: Option<[Real; 4]>,
    #[serde(default)]
    pedestrians: PedestrianOverrides,
    #[serde(default)]
    doors: DoorOverrides,
    #[serde(default)]
    robot: RobotSettings,
    #[serde(default)]
    sensors: SensorSettings,
    #[serde(default)]
    latency: LatencySpec,
    #[serde(default)]
    operator: OperatorParams,
    #[serde(default)]
    stack: StackOverrides,
    #[serde(default)]
    faults: FaultSettings,
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The file it came from (for errors and reports).
    pub file: PathBuf,
    /// Its name.
    pub name: String,
    /// The scene file, resolved.
    pub scene_file: PathBuf,
    /// The scene spec with the scenario's changes applied.
    pub scene_spec: SceneSpec,
    /// Scene layout seed.
    pub seed: u64,
    /// Episode length, simulated seconds.
    pub duration_s: f64,
    /// Table II column.
    pub category: egonav_score::Category,
    /// Start override `(x, y, yaw_deg)`.
    pub start: Option<[Real; 3]>,
    /// Allowed area override.
    pub allowed_area: Option<[Real; 4]>,
    /// What moves the robot's body.
    pub robot: RobotSettings,
    /// Sensor settings.
    pub sensors: SensorSettings,
    /// Latency.
    pub latency: LatencySpec,
    /// Replayed timings when `latency` is `replay`.
    pub replay_timings: Vec<f64>,
    /// The safety operator.
    pub operator: OperatorParams,
    /// Stack overrides (paths resolved against the scenario file).
    pub stack: StackOverrides,
    /// Fault injection (none by default).
    pub faults: FaultSettings,
}

/// Reads a TOML file into a value tree.
pub fn read_toml(path: &Path) -> Result<toml::Value> {
    let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, e))?;
    let table: toml::Table = toml::from_str(&text)
        .map_err(|e| BenchError::Parse { file: path.to_path_buf(), message: e.to_string() })?;
    Ok(toml::Value::Table(table))
}

/// Sets `key` (dotted path) in `tree` to `value`, creating tables on the way.
pub fn set_key(tree: &mut toml::Value, key: &str, value: toml::Value, file: &Path) -> Result<()> {
    let mut node = tree;
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(BenchError::invalid(file, key, value.to_string(), "an empty part in a dotted key"));
    }
    for (i, part) in parts.iter().enumerate() {
        let toml::Value::Table(table) = node else {
            return Err(BenchError::invalid(file, key, value.to_string(), "a parent key is not a table"));
        };
        if i + 1 == parts.len() {
            table.insert((*part).to_string(), value);
            return Ok(());
        }
        node = table.entry((*part).to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    Ok(())
}

/// Merges `over` into `base` recursively (tables merge, everything else replaces).
pub fn merge(base: &mut toml::Value, over: &toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(k) {
                    Some(existing) => merge(existing, v),
                    None => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, o) => *b = o.clone(),
    }
}

/// Parses a command-line value: TOML syntax (`0.5`, `true`, `"fixed"`, `[1, 2]`), or a bare
/// string when it is not valid TOML (`fixed`).
pub fn parse_value(text: &str) -> toml::Value {
    let doc = format!("v = {text}");
    toml::from_str::<toml::Table>(&doc)
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

impl Scenario {
    /// Loads and validates a scenario file.
    /// Paths inside it may reach its bench folder only ([`AllowedRoots::for_file`]).
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_in(path, &AllowedRoots::for_file(path))
    }

    /// Loads a scenario file whose paths may reach `roots`.
    pub fn load_in(path: &Path, roots: &AllowedRoots) -> Result<Self> {
        Self::from_value_in(read_toml(path)?, path, roots)
    }

    /// Validates a value tree read from `file` (with any overrides already applied); its paths
    /// may reach `file`'s bench folder only.
    pub fn from_value(tree: toml::Value, file: &Path) -> Result<Self> {
        Self::from_value_in(tree, file, &AllowedRoots::for_file(file))
    }

    /// Validates a value tree read from `file` whose paths may reach `roots`.
    pub fn from_value_in(tree: toml::Value, file: &Path, roots: &AllowedRoots) -> Result<Self> {
        let raw: ScenarioFile = serde_path_to_error::deserialize(tree).map_err(|e| {
            let path = e.path().to_string();
            BenchError::Schema { file: file.to_path_buf(), key: path, message: e.into_inner().to_string() }
        })?;
        let invalid = |key: &str, value: String, reason: &str| BenchError::invalid(file, key, value, reason);
        if raw.name.trim().is_empty() {
            return Err(invalid("name", raw.name.clone(), "a non-empty name"));
        }
        if !(raw.duration_s.is_finite() && raw.duration_s > 0.0 && raw.duration_s <= 86_400.0) {
            return Err(invalid("duration_s", raw.duration_s.to_string(), "seconds in (0, 86400]"));
        }
        let scene_file = roots.resolve(file, "scene", &raw.scene)?;
        if !scene_file.is_file() {
            return Err(invalid("scene", raw.scene.display().to_string(), "an existing scene file"));
        }
        let mut spec = SceneSpec::load(&scene_file)
            .map_err(|e| BenchError::Scene { file: file.to_path_buf(), message: e.to_string() })?;
        apply_scene_overrides(&mut spec, &raw, file)?;
        let category = match &raw.category {
            Some(name) => egonav_score::Category::from_name(name).ok_or_else(|| {
                invalid("category", name.clone(), "one of static, corridor, glass, dynamic")
            })?,
            None => table_category(spec.category),
        };
        if let Some(start) = raw.start
            && start.iter().any(|v| !v.is_finite())
        {
            return Err(invalid("start", format!("{start:?}"), "finite [x, y, yaw_deg]"));
        }
        if let Some(a) = raw.allowed_area
            && !(a.iter().all(|v| v.is_finite()) && a[0] < a[2] && a[1] < a[3])
        {
            return Err(invalid(
                "allowed_area",
                format!("{a:?}"),
                "[min_x, min_y, max_x, max_y] with min < max",
            ));
        }
        if !(raw.pedestrians.speed_scale.is_finite() && raw.pedestrians.speed_scale > 0.0) {
            return Err(invalid(
                "pedestrians.speed_scale",
                raw.pedestrians.speed_scale.to_string(),
                "a positive factor",
            ));
        }
        let replay_timings = validate_latency(&raw.latency, roots, file)?;
        raw.operator.validate(file)?;
        let mut stack = raw.stack.clone();
        validate_stack(&stack, file)?;
        raw.faults.validate(file, spec.doors.len())?;
        stack.model = stack.model.map(|m| roots.resolve(file, "stack.model", &m)).transpose()?;
        let scenario = Self {
            file: file.to_path_buf(),
            name: raw.name,
            scene_file,
            scene_spec: spec,
            seed: raw.seed,
            duration_s: raw.duration_s,
            category,
            start: raw.start,
            allowed_area: raw.allowed_area,
            robot: raw.robot,
            sensors: raw.sensors,
            latency: raw.latency,
            replay_timings,
            operator: raw.operator,
            stack,
            faults: raw.faults,
        };
        // Generate once: a scene that does not build is this file's error, not a run's.
        scenario.scene(scenario.seed)?;
        Ok(scenario)
    }

    /// The scene generated with `seed`, start override applied.
    pub fn scene(&self, seed: u64) -> Result<Scene> {
        let mut scene = egonav_sim::scene::generate(&self.scene_spec, seed)
            .map_err(|e| BenchError::Scene { file: self.file.clone(), message: e.to_string() })?;
        if let Some([x, y, yaw_deg]) = self.start {
            scene.start = [x, y, yaw_deg.to_radians()];
        }
        Ok(scene)
    }

    /// The latency model of one episode, seeded with `seed`.
    pub fn latency_model(&self, seed: u64) -> LatencyModel {
        match &self.latency {
            LatencySpec::Fixed { seconds } => LatencyModel::Fixed { seconds: *seconds },
            LatencySpec::Normal { mean, std, min, max } => {
                let mut m = LatencyModel::normal(*mean, *std, seed);
                if let LatencyModel::Normal { min: lo, max: hi, .. } = &mut m {
                    *lo = min.unwrap_or(*lo);
                    *hi = max.unwrap_or(*hi);
                }
                m
            }
            LatencySpec::Replay { .. } => {
                LatencyModel::Replay { timings: self.replay_timings.clone(), next: 0 }
            }
            LatencySpec::Budgeted => LatencyModel::Measured,
        }
    }
}

/// The Table II column of a scene category (terrain scenes count as static).
pub fn table_category(c: SceneCategory) -> egonav_score::Category {
    match c {
        SceneCategory::Static | SceneCategory::Terrain => egonav_score::Category::Static,
        SceneCategory::Corridor => egonav_score::Category::Corridor,
        SceneCategory::Glass => egonav_score::Category::Glass,
        SceneCategory::Dynamic => egonav_score::Category::Dynamic,
    }
}

fn apply_scene_overrides(spec: &mut SceneSpec, raw: &ScenarioFile, file: &Path) -> Result<()> {
    let p = &raw.pedestrians;
    if !p.enabled {
        spec.pedestrians.clear();
    }
    spec.pedestrians.extend(p.add.iter().cloned());
    for ped in &mut spec.pedestrians {
        ped.speed *= p.speed_scale;
        if let Some(o) = p.oblivious {
            ped.oblivious = o;
        }
    }
    let d = &raw.doors;
    spec.doors.extend(d.add.iter().cloned());
    for door in &mut spec.doors {
        if let Some(mode) = d.mode {
            door.mode = mode;
        }
        if let Some(t) = d.closed_until_s {
            door.closed_until_s = t;
        }
    }
    if let Some(label) = &raw.sensors.glass_label {
        spec.glass_label = label.clone();
    }
    spec.validate().map_err(|e| BenchError::Scene { file: file.to_path_buf(), message: e.to_string() })
}

fn validate_latency(latency: &LatencySpec, roots: &AllowedRoots, file: &Path) -> Result<Vec<f64>> {
    let bad = |key: &str, v: f64| {
        BenchError::invalid(file, &format!("latency.{key}"), v.to_string(), "finite seconds >= 0")
    };
    let ok = |v: f64| v.is_finite() && v >= 0.0;
    match latency {
        LatencySpec::Fixed { seconds } if !ok(*seconds) => Err(bad("seconds", *seconds)),
        LatencySpec::Normal { mean, std, min, max } => {
            for (k, v) in [("mean", Some(*mean)), ("std", Some(*std)), ("min", *min), ("max", *max)] {
                if let Some(v) = v
                    && !ok(v)
                {
                    return Err(bad(k, v));
                }
            }
            Ok(Vec::new())
        }
        LatencySpec::Replay { file: timings } => {
            let path = roots.resolve(file, "latency.file", timings)?;
            let text = std::fs::read_to_string(&path).map_err(|e| {
                BenchError::invalid(
                    file,
                    "latency.file",
                    path.display().to_string(),
                    &format!("a readable timings file ({e})"),
                )
            })?;
            let mut out = Vec::new();
            for (i, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() || line.starts_with('#') {
                    continue;
                }
                let v: f64 = line.parse().ok().filter(|v: &f64| ok(*v)).ok_or_else(|| {
                    BenchError::invalid(&path, &format!("line {}", i + 1), line.to_string(), "seconds >= 0")
                })?;
                out.push(v);
            }
            if out.is_empty() {
                return Err(BenchError::invalid(&path, "timings", "none".into(), "at least one timing"));
            }
            Ok(out)
        }
        _ => Ok(Vec::new()),
    }
}

/// A `[stack]` the stack refused, as the bench's error naming the file, the key and the value.
pub(crate) fn stack_error(file: &Path, s: &StackOverrides, e: StackError) -> BenchError {
    match e {
        StackError::Config { field, value, expected } => BenchError::invalid(file, field, value, expected),
        // The controller's own check names its field (`rhc.…`), its value and its range.
        StackError::Rhc(p) => BenchError::invalid(file, &format!("stack.{}", p.field), p.value, p.reason),
        other => BenchError::invalid(file, "stack.rhc", format!("{:?}", s.rhc), &other.to_string()),
    }
}

fn validate_stack(s: &StackOverrides, file: &Path) -> Result<()> {
    let bad = |key: &str, value: String, reason: &str| BenchError::invalid(file, key, value, reason);
    // The sampler's settings as given, with the limits every configuration of them has.
    egonav_core::sampling::check(s.samples, s.ddim_steps, s.ddpm_steps, s.guidance)
        .map_err(|e| bad(&format!("stack.{}", e.field), e.value, e.expected))?;
    // The stack's own settings are checked where the stack defines them, with its limits.
    s.apply(StackConfig::default()).and_then(|c| c.validate()).map_err(|e| stack_error(file, s, e))?;
    if s.predictor == PredictorKind::ConstantVelocity
        && (s.model.is_some() || s.ddim_steps.is_some() || s.ddpm_steps.is_some() || s.guidance.is_some())
    {
        return Err(bad(
            "stack.predictor",
            "constant-velocity".into(),
            "no model, sampler steps or guidance with the constant-velocity baseline",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use egonav_stack::{KEYFRAME_TRAVEL_M, KEYFRAME_TURN_RAD};
    use egonav_vm::KeyframePolicy;

    use super::*;

    fn scenes() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes")
    }

    fn write(dir: &Path, text: &str) -> PathBuf {
        let path = dir.join("s.toml");
        std::fs::write(&path, text).unwrap();
        path
    }

    /// The scenario's bench folder plus the repository's scenes (the files live in a temp dir).
    fn roots(path: &Path) -> AllowedRoots {
        AllowedRoots::for_file(path).allow(&scenes()).unwrap()
    }

    fn load(path: &Path) -> Result<Scenario> {
        Scenario::load_in(path, &roots(path))
    }

    fn base() -> String {
        format!("name = \"t\"\nscene = \"{}\"\nduration_s = 10.0\n", scenes().join("office.toml").display())
    }

    #[test]
    fn a_minimal_scenario_takes_the_scene_category_and_defaults() {
        let dir = tempfile::tempdir().unwrap();
        let s = load(&write(dir.path(), &base())).unwrap();
        assert_eq!(s.category, egonav_score::Category::Static);
        assert_eq!(s.latency, LatencySpec::Fixed { seconds: 0.5 });
        assert_eq!(s.operator, OperatorParams::default());
        assert_eq!(s.stack.predictor, PredictorKind::Model);
    }

    #[test]
    fn a_misspelt_key_is_named_with_its_path() {
        let dir = tempfile::tempdir().unwrap();
        let text = format!("{}[stack.rhc]\nmomentum_wieght = 0.3\n", base());
        let err = load(&write(dir.path(), &text)).unwrap_err().to_string();
        assert!(err.contains("s.toml"), "{err}");
        assert!(err.contains("stack.rhc"), "{err}");
        assert!(err.contains("momentum_wieght"), "{err}");
    }

    #[test]
    fn bad_values_and_missing_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            (base().replace("10.0", "-1.0"), "duration_s"),
            (format!("{}category = \"hallway\"\n", base()), "hallway"),
            (format!("{}[latency]\nmodel = \"fixed\"\nseconds = -0.1\n", base()), "latency.seconds"),
            (format!("{}[latency]\nmodel = \"replay\"\nfile = \"nope.txt\"\n", base()), "nope.txt"),
            (format!("{}[operator]\ntakeover_s = 0.0\n", base()), "operator.takeover_s"),
            (format!("{}[stack]\nsamples = 0\n", base()), "stack.samples"),
            (format!("{}[stack.rhc]\nclusters = 0\n", base()), "stack.rhc"),
            ("name = \"t\"\nscene = \"missing.toml\"\nduration_s = 5.0\n".to_string(), "missing.toml"),
            (format!("{}[doors]\nmode = \"ajar\"\n", base()), "doors.mode"),
            (format!("{}[stack]\nplan_stale_after_s = 0.0\n", base()), "stack.plan_stale_after_s"),
            (format!("{}[stack]\nbuffer_capacity = 0\n", base()), "stack.buffer_capacity"),
            (format!("{}[stack]\nbuffer_capacity = 129\n", base()), "stack.buffer_capacity"),
            (format!("{}[stack]\nkeyframe_travel_m = -0.1\n", base()), "stack.keyframes"),
            (
                format!("{}[stack]\nkeyframes = \"every\"\nkeyframe_turn_rad = 0.2\n", base()),
                "stack.keyframe_turn_rad",
            ),
            (format!("{}[stack]\nkeyframes = \"sometimes\"\n", base()), "sometimes"),
            (
                format!("{}[faults.drop_burst]\nat_s = [1.0]\nduration_s = -1.0\n", base()),
                "faults.drop_burst.duration_s",
            ),
            (format!("{}[faults.door_close]\nat_s = [1.0]\n", base()), "faults.door_close.door"),
            (format!("{}[faults.frame_drop]\nrate = 0.1\n", base()), "frame_drop"),
        ];
        for (text, needle) in cases {
            let err = load(&write(dir.path(), &text)).unwrap_err().to_string();
            assert!(err.contains(needle) && err.contains("s.toml"), "{needle}: {err}");
        }
    }

    #[test]
    fn overrides_apply_before_validation() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(dir.path(), &base());
        let mut tree = read_toml(&path).unwrap();
        set_key(&mut tree, "stack.rhc.momentum_weight", parse_value("1.5"), &path).unwrap();
        set_key(&mut tree, "latency.model", parse_value("budgeted"), &path).unwrap();
        let s = Scenario::from_value_in(tree.clone(), &path, &roots(&path)).unwrap();
        assert_eq!(s.stack.rhc.momentum_weight, Some(1.5));
        assert_eq!(s.latency, LatencySpec::Budgeted);
        set_key(&mut tree, "stack.rhc.momentum", parse_value("1.5"), &path).unwrap();
        let err = Scenario::from_value_in(tree, &path, &roots(&path)).unwrap_err().to_string();
        assert!(err.contains("stack.rhc.momentum"), "{err}");
    }

    /// `paper = true` starts from the paper's controller; keys set beside it still apply.
    #[test]
    fn the_papers_controller_is_one_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(dir.path(), &base());
        let mut tree = read_toml(&path).unwrap();
        set_key(&mut tree, "stack.rhc.paper", parse_value("true"), &path).unwrap();
        let s = Scenario::from_value_in(tree.clone(), &path, &roots(&path)).unwrap();
        assert_eq!(crate::episode::stack_config(&s).unwrap().rhc, RhcParams::paper());
        set_key(&mut tree, "stack.rhc.guard", parse_value("true"), &path).unwrap();
        let s = Scenario::from_value_in(tree, &path, &roots(&path)).unwrap();
        let rhc = crate::episode::stack_config(&s).unwrap().rhc;
        assert!(rhc.guard.enabled && rhc.collision.footprint.is_none() && !rhc.recovery.turn);
    }

    /// `collision_footprint` turns the planar footprint query on with its bands, and off again.
    #[test]
    fn the_footprint_query_is_a_choice_of_the_scenario() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(dir.path(), &base());
        let mut tree = read_toml(&path).unwrap();
        let s = Scenario::from_value_in(tree.clone(), &path, &roots(&path)).unwrap();
        assert_eq!(
            crate::episode::stack_config(&s).unwrap().rhc.collision,
            RhcParams::FOOTPRINT_QUERY,
            "the shipped default"
        );
        set_key(&mut tree, "stack.rhc.collision_footprint", parse_value("false"), &path).unwrap();
        let s = Scenario::from_value_in(tree.clone(), &path, &roots(&path)).unwrap();
        assert_eq!(
            crate::episode::stack_config(&s).unwrap().rhc.collision.footprint,
            None,
            "the paper's ball"
        );
        set_key(&mut tree, "stack.rhc.collision_footprint", parse_value("true"), &path).unwrap();
        set_key(&mut tree, "stack.rhc.footprint_top_m", parse_value("0.3"), &path).unwrap();
        let s = Scenario::from_value_in(tree.clone(), &path, &roots(&path)).unwrap();
        let f = crate::episode::stack_config(&s).unwrap().rhc.collision.footprint.unwrap();
        assert_eq!((f.bottom, f.top), (egonav_vm::Footprint::default().bottom, 0.3));
        set_key(&mut tree, "stack.rhc.collision_footprint", parse_value("false"), &path).unwrap();
        let s = Scenario::from_value_in(tree, &path, &roots(&path)).unwrap();
        assert_eq!(crate::episode::stack_config(&s).unwrap().rhc.collision.footprint, None);
    }

    #[test]
    fn ground_contact_is_a_choice_of_the_scenario_checked_by_the_stack() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(dir.path(), &base());
        let mut tree = read_toml(&path).unwrap();
        let rhc = |tree: &toml::Value| {
            let s = Scenario::from_value_in(tree.clone(), &path, &roots(&path))?;
            crate::episode::stack_config(&s).map(|c| c.rhc.ground_contact)
        };
        assert_eq!(rhc(&tree).unwrap(), Some(egonav_vm::GroundContact::DEFAULT), "on by default");
        set_key(&mut tree, "stack.rhc.paper", parse_value("true"), &path).unwrap();
        assert_eq!(rhc(&tree).unwrap(), None, "the paper's cloud under the paper's controller");
        set_key(&mut tree, "stack.rhc.ground_contact_margin_m", parse_value("0.8"), &path).unwrap();
        assert_eq!(rhc(&tree).unwrap(), None, "a margin alone turns nothing on");
        set_key(&mut tree, "stack.rhc.paper", parse_value("false"), &path).unwrap();
        assert_eq!(
            rhc(&tree).unwrap(),
            Some(egonav_vm::GroundContact { margin_m: 0.8, ..egonav_vm::GroundContact::DEFAULT }),
            "the margin of the default"
        );
        set_key(&mut tree, "stack.rhc.ground_contact_margin_m", parse_value("0.5"), &path).unwrap();
        set_key(&mut tree, "stack.rhc.ground_contact", parse_value("true"), &path).unwrap();
        assert_eq!(rhc(&tree).unwrap(), Some(egonav_vm::GroundContact::default()));
        set_key(&mut tree, "stack.rhc.ground_contact_margin_m", parse_value("0.8"), &path).unwrap();
        assert_eq!(
            rhc(&tree).unwrap(),
            Some(egonav_vm::GroundContact { margin_m: 0.8, ..egonav_vm::GroundContact::DEFAULT })
        );
        set_key(&mut tree, "stack.rhc.pane_memory", parse_value("false"), &path).unwrap();
        let forgetting = egonav_vm::GroundContact {
            margin_m: 0.8,
            pane_memory: false,
            ..egonav_vm::GroundContact::DEFAULT
        };
        assert_eq!(rhc(&tree).unwrap(), Some(forgetting));
        set_key(&mut tree, "stack.rhc.pane_memory", parse_value("true"), &path).unwrap();
        set_key(&mut tree, "stack.rhc.obstacle_memory", parse_value("false"), &path).unwrap();
        let panes_only =
            egonav_vm::GroundContact { margin_m: 0.8, pane_memory: true, obstacle_memory: false };
        assert_eq!(rhc(&tree).unwrap(), Some(panes_only));
        set_key(&mut tree, "stack.rhc.obstacle_memory", parse_value("true"), &path).unwrap();
        set_key(&mut tree, "stack.rhc.ground_contact_margin_m", parse_value("-1.0"), &path).unwrap();
        let err = rhc(&tree).unwrap_err().to_string();
        assert!(
            err.contains("stack.rhc.ground_contact.margin_m = -1") && !err.contains("RhcOverrides"),
            "{err}"
        );
        set_key(&mut tree, "stack.rhc.ground_contact", parse_value("false"), &path).unwrap();
        assert_eq!(rhc(&tree).unwrap(), None);
    }

    /// `keyframes` picks every frame or keyframes by place; the distances tune the latter.
    #[test]
    fn the_keyframes_are_a_choice_of_the_scenario() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(dir.path(), &base());
        let tree = read_toml(&path).unwrap();
        let config = |keys: &[(&str, &str)]| {
            let mut tree = tree.clone();
            for (key, value) in keys {
                set_key(&mut tree, key, parse_value(value), &path).unwrap();
            }
            crate::episode::stack_config(&Scenario::from_value_in(tree, &path, &roots(&path)).unwrap())
                .unwrap()
        };
        let default = config(&[]);
        assert_eq!((default.buffer_capacity, default.keyframes), (32, StackConfig::default().keyframes));
        let by_place = KeyframePolicy::Travel { metres: KEYFRAME_TRAVEL_M, radians: KEYFRAME_TURN_RAD };
        assert_eq!(config(&[("stack.keyframes", "every")]).keyframes, KeyframePolicy::EveryFrame);
        assert_eq!(config(&[("stack.keyframes", "by-place")]).keyframes, by_place);
        let c = config(&[("stack.keyframe_travel_m", "0.5"), ("stack.buffer_capacity", "48")]);
        assert_eq!(
            (c.buffer_capacity, c.keyframes),
            (48, KeyframePolicy::Travel { metres: 0.5, radians: KEYFRAME_TURN_RAD })
        );
        let c = config(&[("stack.keyframes", "by-place"), ("stack.keyframe_turn_rad", "0.5")]);
        assert_eq!(c.keyframes, KeyframePolicy::Travel { metres: KEYFRAME_TRAVEL_M, radians: 0.5 });
        // Free-space carving is off by default (the paper's panorama); `carve_free_space` asks.
        assert_eq!(default.vm.carving, None);
        assert_eq!(
            config(&[("stack.carve_free_space", "true")]).vm.carving,
            Some(egonav_vm::Carving::DEFAULT)
        );
        assert_eq!(config(&[("stack.carve_free_space", "false")]).vm, default.vm);
    }

    #[test]
    fn scene_overrides_reach_the_generated_scene() {
        let dir = tempfile::tempdir().unwrap();
        let text = format!(
            "name = \"t\"\nscene = \"{}\"\nduration_s = 10.0\nstart = [2.0, 0.5, 90.0]\n\
             [pedestrians]\nenabled = false\n[doors]\nmode = \"open\"\n",
            scenes().join("dynamic_doors.toml").display()
        );
        let s = load(&write(dir.path(), &text)).unwrap();
        let scene = s.scene(3).unwrap();
        assert!(scene.pedestrians.is_empty());
        assert!(scene.doors.iter().all(|d| d.spec.mode == DoorMode::Open));
        assert!((scene.start[2] - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(s.category, egonav_score::Category::Dynamic);
    }

    #[test]
    fn paths_outside_the_bench_folder_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        // By default a scenario in a temp dir reaches only that dir, not the repository's scenes.
        let err = Scenario::load(&write(dir.path(), &base())).unwrap_err().to_string();
        assert!(err.contains("s.toml") && err.contains("scene") && err.contains("confined"), "{err}");
        // Nor a timings file or a model outside the allowed folders, by `..` or absolutely.
        let outside = tempfile::tempdir().unwrap();
        std::fs::write(outside.path().join("t.txt"), "0.5\n").unwrap();
        let timings = outside.path().join("t.txt");
        for (text, key) in [
            (
                format!("{}[latency]\nmodel = \"replay\"\nfile = \"{}\"\n", base(), timings.display()),
                "latency.file",
            ),
            (format!("{}[stack]\nmodel = \"{}\"\n", base(), outside.path().display()), "stack.model"),
        ] {
            let err = load(&write(dir.path(), &text)).unwrap_err().to_string();
            assert!(err.contains(key) && err.contains("confined"), "{key}: {err}");
        }
        // Inside them they resolve against the scenario file.
        std::fs::write(dir.path().join("t.txt"), "0.25\n").unwrap();
        let text = format!("{}[latency]\nmodel = \"replay\"\nfile = \"t.txt\"\n", base());
        assert_eq!(load(&write(dir.path(), &text)).unwrap().replay_timings, vec![0.25]);
    }

    #[test]
    fn command_line_values_parse_as_toml_or_strings() {
        assert_eq!(parse_value("0.5"), toml::Value::Float(0.5));
        assert_eq!(parse_value("3"), toml::Value::Integer(3));
        assert_eq!(parse_value("true"), toml::Value::Boolean(true));
        assert_eq!(parse_value("fixed"), toml::Value::String("fixed".into()));
    }
}
