//! Camera sequences: run a world at its physics rate and take an RGB-D frame plus the rig pose at
//! 20 Hz, as the recording format and the VM expect. This is the API the recording writer wires
//! to (`egonav sim frames`).

use std::path::Path;

use egonav_core::hash::{Fnv1a, fnv1a};
use egonav_core::math::Real;
use egonav_core::{CameraMount, PinholeIntrinsics, RgbdFrame, StampedPose};

use crate::locomotion::VelocityCommand;
use crate::odometry::{Odometry, OdometryDrift};
use crate::render::{CameraConfig, DepthNoise, Renderer};
use crate::rng::rng_for;
use crate::scene::Scene;
use crate::world::{World, WorldConfig};
use crate::{Result, SimError};

/// Camera and pose rate of sequences, Hz (DESIGN.md §4).
pub const FRAME_RATE_HZ: f64 = 20.0;

/// A recorded camera sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSequence {
    /// RGB + depth + semantic frames at 20 Hz, stamped in sim time.
    pub frames: Vec<RgbdFrame>,
    /// Ground-truth `world_from_rig` at each frame's stamp.
    pub poses: Vec<StampedPose>,
    /// T265-like odometry `odom_from_rig` at each frame's stamp (drifting).
    pub odometry: Vec<StampedPose>,
    /// Where the camera is on the rig.
    pub mount: CameraMount,
    /// The camera's intrinsics.
    pub intrinsics: PinholeIntrinsics,
}

impl CameraSequence {
    /// A hash of every frame's pixels and every pose's bits: equal hashes mean bit-identical runs.
    pub fn content_hash(&self) -> u64 {
        let mut h = Fnv1a::default();
        for f in &self.frames {
            h.update(&f.stamp().to_le_bytes());
            h.update(f.rgb().as_flattened());
            for d in f.depth() {
                h.update(&d.to_le_bytes());
            }
            h.update(f.semantic());
        }
        for p in self.poses.iter().chain(&self.odometry) {
            h.update(&p.t.to_le_bytes());
            let iso = &p.world_from_rig;
            for v in iso.translation.vector.iter().chain(iso.rotation.coords.iter()) {
                h.update(&v.to_le_bytes());
            }
        }
        h.finish()
    }
}

/// A simple deterministic pilot for sequences without the stack: walk forward, turn towards the
/// freer side when something is close ahead (probing with the world's ray casts).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WanderPilot {
    /// Cruise speed, m/s (0.6).
    pub speed: Real,
    /// Clearance below which it turns, m (1.2).
    pub clearance: Real,
}

impl Default for WanderPilot {
    fn default() -> Self {
        Self { speed: 0.6, clearance: 1.2 }
    }
}

impl WanderPilot {
    /// The command for the world's current state.
    pub fn command(&self, world: &World) -> VelocityCommand {
        let [x, y, yaw] = world.robot_planar();
        let probe = |a: Real| {
            let dir = nalgebra::Vector3::new((yaw + a).cos(), (yaw + a).sin(), 0.0);
            world.cast_ray(&nalgebra::Point3::new(x, y, 0.6), &dir, 6.0, false).map_or(6.0, |h| h.distance)
        };
        let (ahead, left, right) = (probe(0.0).min(probe(0.25)).min(probe(-0.25)), probe(0.8), probe(-0.8));
        if ahead > self.clearance + 0.3 {
            let steer = ((left - right) * 0.15).clamp(-0.4, 0.4);
            VelocityCommand::new(self.speed, 0.0, steer)
        } else {
            let turn = if left >= right { 0.9 } else { -0.9 };
            VelocityCommand::new(0.0, 0.0, turn)
        }
    }
}

/// Everything a sequence run needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SequenceConfig {
    /// Number of frames (at 20 Hz).
    pub frames: usize,
    /// World settings.
    pub world: WorldConfig,
    /// Camera settings (intrinsics are taken from the rig unless `override_intrinsics`).
    pub camera: CameraConfig,
    /// Use `camera.intrinsics` instead of the rig's (false).
    pub override_intrinsics: bool,
    /// Odometry drift.
    pub odometry: OdometryDrift,
}

impl Default for SequenceConfig {
    fn default() -> Self {
        Self {
            frames: 100,
            world: WorldConfig::default(),
            camera: CameraConfig::default(),
            override_intrinsics: false,
            odometry: OdometryDrift::default(),
        }
    }
}

impl SequenceConfig {
    /// The same settings with every noise source off (depth, tracking, odometry, gait motion).
    #[must_use]
    pub fn noiseless(mut self) -> Self {
        self.camera.noise = DepthNoise::OFF;
        self.world.locomotion.noise = false;
        self.world.locomotion.gait_motion = false;
        self.odometry.enabled = false;
        self
    }
}

/// What the robot's sensors give at one 20 Hz tick.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// The RGB-D + semantic frame.
    pub frame: RgbdFrame,
    /// Ground-truth `world_from_rig`.
    pub pose: StampedPose,
    /// T265-like `odom_from_rig`.
    pub odometry: StampedPose,
}

/// A world with its camera and odometry, stepped in 20 Hz ticks: the closed-loop interface
/// (observe, decide, advance) that [`record`] and the scenario runner build on.
pub struct Simulation {
    /// The world.
    pub world: World,
    /// The camera.
    pub renderer: Renderer,
    /// The odometry sensor.
    pub odometry: Odometry,
    ticks: u64,
    noise_base: u64,
}

impl Simulation {
    /// Builds the world of `scene` with `seed`; the camera takes the rig's intrinsics unless
    /// `config.override_intrinsics`, and the scene's glass label.
    pub fn new(scene: Scene, seed: u64, config: &SequenceConfig) -> Result<Self> {
        let mut camera = config.camera;
        camera.glass_class = scene.glass_class;
        let scope = format!("{}/episode{}", scene.name, config.world.episode);
        let world = World::new(scene, config.world, seed)?;
        if !config.override_intrinsics {
            camera.intrinsics = world.rig().intrinsics;
        }
        let renderer = Renderer::new(world.scene(), camera);
        let odometry = Odometry::new(config.odometry, rng_for(&scope, seed, "odometry"));
        Ok(Self::from_parts(world, renderer, odometry))
    }

    /// Bundles parts built by hand.
    pub fn from_parts(world: World, renderer: Renderer, odometry: Odometry) -> Self {
        let noise_base =
            fnv1a(format!("{}/episode{}/depth", world.scene().name, world.config().episode).as_bytes())
                ^ world.scene().seed;
        Self { world, renderer, odometry, ticks: 0, noise_base }
    }

    /// The camera's mount on the rig.
    pub fn mount(&self) -> CameraMount {
        self.world.rig().camera_mount
    }

    /// The camera's intrinsics.
    pub fn intrinsics(&self) -> PinholeIntrinsics {
        self.renderer.config().intrinsics
    }

    /// Renders the camera and reads the rig pose and odometry at the current time. Call once per
    /// tick (the odometry integrates between calls).
    pub fn observe(&mut self) -> Result<Observation> {
        let t = self.world.time();
        let rig = self.world.rig_pose();
        let camera = rig * self.world.rig().camera_mount.rig_from_optical;
        let seed = self.noise_base.wrapping_add(self.ticks.wrapping_mul(0x9e37_79b9));
        let frame = self.renderer.render(&camera, &self.world.dynamic_solids(), t, seed)?;
        let odometry = self.odometry.update(t, &rig);
        Ok(Observation { frame, pose: StampedPose { t, world_from_rig: rig }, odometry })
    }

    /// Advances one 20 Hz tick, asking `commands` before every physics step.
    pub fn advance(&mut self, mut commands: impl FnMut(&World) -> VelocityCommand) {
        let substeps = (self.world.steps_per_second() / FRAME_RATE_HZ).round().max(1.0) as usize;
        for _ in 0..substeps {
            let cmd = commands(&self.world);
            self.world.step(cmd);
        }
        self.ticks += 1;
    }
}

/// Runs `sim` for `frames` frames at 20 Hz, asking `commands` for a velocity command before every
/// physics step; the first frame is taken at the world's current time.
pub fn record(
    sim: &mut Simulation,
    frames: usize,
    mut commands: impl FnMut(&World) -> VelocityCommand,
) -> Result<CameraSequence> {
    let mut out = CameraSequence {
        frames: Vec::with_capacity(frames),
        poses: Vec::with_capacity(frames),
        odometry: Vec::with_capacity(frames),
        mount: sim.mount(),
        intrinsics: sim.intrinsics(),
    };
    for k in 0..frames {
        let obs = sim.observe()?;
        out.frames.push(obs.frame);
        out.poses.push(obs.pose);
        out.odometry.push(obs.odometry);
        if k + 1 < frames {
            sim.advance(&mut commands);
        }
    }
    Ok(out)
}

/// Generates `scene_file` with `seed`, builds its world and records `config.frames` frames with
/// the [`WanderPilot`]: the one call behind `egonav sim frames SCENE --seed N`.
pub fn simulate_scene_file(scene_file: &Path, seed: u64, config: &SequenceConfig) -> Result<CameraSequence> {
    let scene = Scene::load(scene_file, seed)?;
    simulate_scene(scene, seed, config, WanderPilot::default())
}

/// As [`simulate_scene_file`] for a generated scene and a given pilot.
pub fn simulate_scene(
    scene: Scene,
    seed: u64,
    config: &SequenceConfig,
    pilot: WanderPilot,
) -> Result<CameraSequence> {
    if config.frames == 0 {
        return Err(SimError::Invalid {
            path: "<sequence>".into(),
            field: "frames".into(),
            value: "0".into(),
            reason: "at least one frame".into(),
        });
    }
    let mut sim = Simulation::new(scene, seed, config)?;
    record(&mut sim, config.frames, |w| pilot.command(w))
}
