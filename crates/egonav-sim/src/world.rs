//! The bench world on rapier3d: static colliders for the scene, kinematic bodies for doors,
//! pedestrians and carts, and the robot as a kinematic character (rapier's
//! `KinematicCharacterController`) that follows the locomotion model and collides with walls,
//! glass, closed doors, carts and people. Fixed time step, no gravity (nothing is dynamic),
//! rapier's `enhanced-determinism` feature.
//!
//! rapier uses glam; this module converts at its boundary, the rest of the crate and its API use
//! egonav-core's nalgebra types.

use egonav_core::SemanticClass;
use egonav_core::math::{Isometry3, Point3, Real, Translation3, Vector3, yaw_rotation};
use parry3d::query::Ray;
use parry3d::shape::Cylinder;
use rapier3d::control::{CharacterLength, KinematicCharacterController};
use rapier3d::geometry::{ColliderBuilder, ColliderHandle};
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::pipeline::{PhysicsWorld, QueryFilter};

use crate::Result;
use crate::agents::{Crowd, SocialForceParams};
use crate::geometry::{Material, ShapeKind, Solid};
use crate::locomotion::{Locomotion, LocomotionParams, VelocityCommand};
use crate::mujoco::{MoverPlace, MujocoBody, PARKED_Z};
use crate::rng::rng_for;
use crate::scene::{DoorMode, Scene};
use egonav_robot::{JointPositions, RobotModel, RobotModelError, SensorRig, gait_joint_positions};

/// What moves the robot's body (`[robot] backend` in scenario files).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RobotBackend {
    /// The kinematic disc of [`crate::locomotion`]: a first-order lag with tracking noise and a
    /// scripted gait (the baseline).
    #[default]
    Kinematic,
    /// The G1's MJCF in MuJoCo, walked by Unitree's locomotion policy (`egonav-mujoco`): real
    /// tracking lag, steps, sway, contacts by link and falls.
    Mujoco,
}

impl RobotBackend {
    /// Whether it is the kinematic baseline body.
    pub fn is_kinematic(&self) -> bool {
        *self == Self::Kinematic
    }

    /// Its name in scenario files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Kinematic => "kinematic",
            Self::Mujoco => "mujoco",
        }
    }
}

/// World settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldConfig {
    /// Physics step, s (0.01).
    pub dt: Real,
    /// Robot collision cylinder radius, m (0.25: the G1's shoulder half-width with arms in).
    pub robot_radius: Real,
    /// Half height of the robot's collision cylinder less its radius, m (0.4: with the clearance,
    /// the cylinder spans 0.1–1.4 m).
    pub robot_half_height: Real,
    /// Gap between the floor and the cylinder's bottom, m (0.1): lower things (rough ground,
    /// cables) are walked over, higher ones (a 15 cm stair riser) block.
    pub robot_clearance: Real,
    /// Standing pelvis height, m (0.78: the G1's 0.793 m with knees slightly bent).
    pub pelvis_height: Real,
    /// Locomotion model.
    pub locomotion: LocomotionParams,
    /// Pedestrian model.
    pub pedestrians: SocialForceParams,
    /// Episode number (feeds the RNG streams with the seed).
    pub episode: u64,
    /// What moves the robot's body (kinematic).
    pub backend: RobotBackend,
    /// Whether the MuJoCo body's locomotion service holds the commanded heading
    /// (`egonav_mujoco::HeadingLoop`); `false` (the default): Unitree's policy follows the yaw rate
    /// open loop and drifts, and the stack's follower, which closes the heading at 20 Hz, corrects
    /// it (with both loops closed the commanded yaw rate reversed more often and no intervention
    /// rate improved: `docs/mujoco.md`). The kinematic body has no drift to hold.
    pub heading_loop: bool,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            dt: 0.01,
            robot_radius: 0.25,
            robot_half_height: 0.4,
            robot_clearance: 0.1,
            pelvis_height: 0.78,
            locomotion: LocomotionParams::default(),
            pedestrians: SocialForceParams::default(),
            episode: 0,
            backend: RobotBackend::Kinematic,
            heading_loop: false,
        }
    }
}

/// What a collider stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Body {
    /// Static solid `i` of the scene.
    Static(usize),
    /// Door `i`.
    Door(usize),
    /// Pedestrian `i`.
    Pedestrian(usize),
    /// Cart `i`.
    Cart(usize),
}

impl Body {
    fn encode(self) -> u128 {
        let (kind, i) = match self {
            Self::Static(i) => (0u128, i),
            Self::Door(i) => (1, i),
            Self::Pedestrian(i) => (2, i),
            Self::Cart(i) => (3, i),
        };
        (kind << 64) | i as u128
    }

    fn decode(data: u128) -> Option<Self> {
        let i = (data & u128::from(u64::MAX)) as usize;
        match data >> 64 {
            0 => Some(Self::Static(i)),
            1 => Some(Self::Door(i)),
            2 => Some(Self::Pedestrian(i)),
            3 => Some(Self::Cart(i)),
            _ => None,
        }
    }
}

/// A contact of the robot during the last step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// What was touched.
    pub body: Body,
    /// Its semantic class.
    pub class: SemanticClass,
    /// Whether it is glass.
    pub glass: bool,
    /// The robot's link that touched it first (MuJoCo's body only; the kinematic body is one
    /// cylinder).
    pub link: Option<&'static str>,
}

/// A ray hit from [`World::cast_ray`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Distance along the (unit) direction, m.
    pub distance: Real,
    /// What was hit.
    pub body: Body,
    /// Its class.
    pub class: SemanticClass,
}

#[derive(Clone, Debug)]
struct DoorState {
    openness: Real,
    last_trigger: Option<Real>,
    collider: ColliderHandle,
}

#[derive(Clone, Debug)]
struct CartState {
    along: Real,
    forward: bool,
    collider: ColliderHandle,
}

/// Converts a nalgebra isometry to a rapier pose.
pub fn pose_to_rapier(iso: &Isometry3) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.into_inner();
    Pose::from_parts(Vector::new(t.x, t.y, t.z), Rotation::from_xyzw(q.i, q.j, q.k, q.w))
}

fn solid_pose(s: &Solid) -> Pose {
    let base = pose_to_rapier(&s.pose());
    match s.shape {
        // rapier's cylinders stand along y: turn them to z.
        ShapeKind::Cylinder { .. } => {
            base * Pose::from_parts(Vector::ZERO, Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2))
        }
        ShapeKind::Box { .. } => base,
    }
}

fn collider_for(s: &Solid, body: Body) -> ColliderBuilder {
    let b = match s.shape {
        ShapeKind::Box { half } => ColliderBuilder::cuboid(half.x, half.y, half.z),
        ShapeKind::Cylinder { radius, half_height } => ColliderBuilder::cylinder(half_height, radius),
    };
    b.user_data(body.encode())
}

/// The bench world.
pub struct World {
    physics: PhysicsWorld,
    scene: Scene,
    config: WorldConfig,
    steps: u64,
    robot_xy_yaw: [Real; 3],
    locomotion: Locomotion,
    controller: KinematicCharacterController,
    robot_shape: Cylinder,
    doors: Vec<DoorState>,
    crowd: Crowd,
    ped_colliders: Vec<ColliderHandle>,
    carts: Vec<CartState>,
    /// Static solids the robot collides with (not floor, ceiling or rough ground).
    robot_blocking: Vec<bool>,
    /// Static solids pedestrians avoid.
    ped_walls: Vec<Solid>,
    contacts: Vec<Contact>,
    model: RobotModel,
    rig: SensorRig,
    pelvis_from_rig: Isometry3,
    on_rough: bool,
    /// The robot's body in MuJoCo, with [`RobotBackend::Mujoco`].
    mujoco: Option<MujocoBody>,
}

impl World {
    /// Builds the world of `scene`; `seed` drives every random stream of the episode.
    pub fn new(scene: Scene, config: WorldConfig, seed: u64) -> Result<Self> {
        let model = RobotModel::g1()?;
        let rig = SensorRig::g1()?;
        Self::with_robot(scene, config, seed, model, rig)
    }

    /// Builds the world with a given robot model and rig.
    pub fn with_robot(
        scene: Scene,
        config: WorldConfig,
        seed: u64,
        model: RobotModel,
        rig: SensorRig,
    ) -> Result<Self> {
        let rate = 1.0 / f64::from(config.dt);
        if !(config.dt > 0.0
            && (rate - rate.round()).abs() < 1e-3
            && (rate.round() as u64).is_multiple_of(20))
        {
            return Err(crate::SimError::Invalid {
                path: "<world config>".into(),
                field: "dt".into(),
                value: config.dt.to_string(),
                reason: "must be 1/N s with N a multiple of 20 (frames and poses run at 20 Hz)".into(),
            });
        }
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::ZERO;
        physics.integration_parameters.dt = config.dt;
        let mut robot_blocking = Vec::with_capacity(scene.solids.len());
        let mut ped_walls = Vec::new();
        for (i, s) in scene.solids.iter().enumerate() {
            physics.insert_collider(collider_for(s, Body::Static(i)).position(solid_pose(s)), None);
            let (z0, z1) = s.z_range();
            let walkable = matches!(s.class, SemanticClass::Ground | SemanticClass::RoughGround);
            let overhead =
                z0 >= config.robot_clearance + 2.0 * (config.robot_half_height + config.robot_radius);
            robot_blocking.push(!walkable && !overhead && z1 > config.robot_clearance);
            if !walkable && z0 < 1.8 && z1 > 0.05 {
                ped_walls.push(*s);
            }
        }
        // Moving things are parentless colliders moved by hand: a kinematic parent body would drag
        // the character along (rapier's moving-platform friction).
        let mut doors = Vec::new();
        for (i, d) in scene.doors.iter().enumerate() {
            let leaf = d.leaf(0.0);
            let collider =
                physics.insert_collider(collider_for(&leaf, Body::Door(i)).position(solid_pose(&leaf)), None);
            doors.push(DoorState { openness: 0.0, last_trigger: None, collider });
        }
        let scope = format!("{}/episode{}", scene.name, config.episode);
        let crowd =
            Crowd::from_scene(&scene, config.pedestrians, &ped_walls, rng_for(&scope, seed, "pedestrians"));
        let mut ped_colliders = Vec::new();
        let pr = config.pedestrians.radius;
        let half = (config.pedestrians.height / 2.0 - pr).max(0.01);
        for (i, p) in crowd.pedestrians.iter().enumerate() {
            let z = if p.active { config.pedestrians.height / 2.0 } else { -100.0 };
            let builder = ColliderBuilder::capsule_z(half, pr)
                .user_data(Body::Pedestrian(i).encode())
                .position(Pose::from_translation(Vector::new(p.pos[0], p.pos[1], z)));
            ped_colliders.push(physics.insert_collider(builder, None));
        }
        let mut carts = Vec::new();
        for (i, c) in scene.carts.iter().enumerate() {
            let solid = cart_solid(c, 0.0);
            let collider = physics
                .insert_collider(collider_for(&solid, Body::Cart(i)).position(solid_pose(&solid)), None);
            carts.push(CartState { along: 0.0, forward: true, collider });
        }
        // One step to build the broad phase.
        physics.step();
        let controller = KinematicCharacterController {
            up: Vector::Z,
            offset: CharacterLength::Absolute(0.01),
            slide: true,
            autostep: None,
            snap_to_ground: None,
            ..KinematicCharacterController::default()
        };
        let robot_shape = Cylinder::new(config.robot_half_height + config.robot_radius, config.robot_radius);
        let torso = model.link_pose(&JointPositions::new(), &rig.parent_link).ok_or_else(|| {
            crate::SimError::RobotModel(RobotModelError::Robot {
                path: model.source().to_owned(),
                message: format!("rig parent link {} not in the model", rig.parent_link),
            })
        })?;
        let pelvis_from_rig = torso * rig.link_from_rig;
        let locomotion = Locomotion::new(config.locomotion, rng_for(&scope, seed, "locomotion"));
        let mujoco = match config.backend {
            RobotBackend::Kinematic => None,
            RobotBackend::Mujoco => {
                let statics =
                    scene.solids.iter().enumerate().filter(|(i, _)| robot_blocking[*i]).map(|(i, s)| (i, *s));
                let movers = mover_places(&scene, &doors, &crowd, &carts, config.pedestrians.height);
                Some(MujocoBody::new(
                    statics,
                    movers,
                    config.pedestrians.radius,
                    config.pedestrians.height,
                    scene.start,
                    config.heading_loop,
                )?)
            }
        };
        Ok(Self {
            physics,
            robot_xy_yaw: scene.start,
            scene,
            config,
            steps: 0,
            locomotion,
            controller,
            robot_shape,
            doors,
            crowd,
            ped_colliders,
            carts,
            robot_blocking,
            ped_walls,
            contacts: Vec::new(),
            model,
            rig,
            pelvis_from_rig,
            on_rough: false,
            mujoco,
        })
    }

    /// Simulated time, s: steps over the step rate, so 20 Hz ticks land on exact multiples.
    pub fn time(&self) -> f64 {
        self.steps as f64 / self.steps_per_second()
    }

    /// Physics steps per second (`1 / dt`, a whole number).
    pub fn steps_per_second(&self) -> f64 {
        (1.0 / f64::from(self.config.dt)).round()
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The settings.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The pedestrians.
    pub fn crowd(&self) -> &Crowd {
        &self.crowd
    }

    /// The robot model.
    pub fn robot_model(&self) -> &RobotModel {
        &self.model
    }

    /// The sensor rig.
    pub fn rig(&self) -> &SensorRig {
        &self.rig
    }

    /// Robot position and heading in the plane `(x, y, yaw)`.
    pub fn robot_planar(&self) -> [Real; 3] {
        self.robot_xy_yaw
    }

    /// The locomotion state of the kinematic body (at rest with [`RobotBackend::Mujoco`]: use
    /// [`Self::robot_velocity`]).
    pub fn locomotion(&self) -> &Locomotion {
        &self.locomotion
    }

    /// The robot's velocity in its heading frame `(vx, vy, wz)` after the last step, from
    /// whichever body moves it.
    pub fn robot_velocity(&self) -> [Real; 3] {
        match &self.mujoco {
            Some(body) => body.velocity(),
            None => self.locomotion.velocity(),
        }
    }

    /// The robot's walking velocity in its heading frame `(vx, vy, wz)`: the MuJoCo body's mean over
    /// its last gait period (its pelvis sways from step to step, and stepping in place goes
    /// nowhere), the kinematic body's own (it has no sway in its velocity). What the safety
    /// operator predicts the robot's motion with.
    pub fn robot_walking_velocity(&self) -> [Real; 3] {
        match &self.mujoco {
            Some(body) => body.walking_velocity(),
            None => self.locomotion.velocity(),
        }
    }

    /// Whether the robot is down (only MuJoCo's body can fall).
    pub fn robot_fallen(&self) -> bool {
        self.mujoco.as_ref().is_some_and(MujocoBody::fallen)
    }

    /// What moves the robot's body.
    pub fn backend(&self) -> RobotBackend {
        self.config.backend
    }

    /// What the robot touched during the last step (sorted, deduplicated).
    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }

    /// The static solids the robot collides with (walls, furniture, glass, risers), with their
    /// index in `scene().solids`: not the floor, ceilings or rough ground it walks over.
    pub fn robot_blocking_solids(&self) -> impl Iterator<Item = (usize, &Solid)> {
        self.scene
            .solids
            .iter()
            .enumerate()
            .filter(|(i, _)| self.robot_blocking.get(*i).copied().unwrap_or(true))
    }

    /// Door openness in [0, 1], one per door.
    pub fn door_openness(&self) -> Vec<Real> {
        self.doors.iter().map(|d| d.openness).collect()
    }

    /// Changes door `door`'s schedule from now on (a door closing in the robot's path, on the
    /// bench); its leaf travels as usual, and never into anyone. Returns `false` when there is no
    /// such door.
    pub fn set_door_mode(&mut self, door: usize, mode: DoorMode) -> bool {
        match self.scene.doors.get_mut(door) {
            Some(d) => {
                d.spec.mode = mode;
                true
            }
            None => false,
        }
    }

    /// Adds a person at `from` who walks to `to` at `speed` and leaves the world there (someone
    /// stepping out in front of the robot, on the bench); returns their index in the crowd.
    pub fn add_pedestrian(&mut self, from: [Real; 2], to: [Real; 2], speed: Real, oblivious: bool) -> usize {
        let i = self.crowd.add_passer(from, to, speed, oblivious);
        let p = self.config.pedestrians;
        let half = (p.height / 2.0 - p.radius).max(0.01);
        let builder = ColliderBuilder::capsule_z(half, p.radius)
            .user_data(Body::Pedestrian(i).encode())
            .position(Pose::from_translation(Vector::new(from[0], from[1], p.height / 2.0)));
        self.ped_colliders.push(self.physics.insert_collider(builder, None));
        i
    }

    /// Puts the robot at `(x, y, yaw)` at rest (the safety operator's reset). The caller must pick a
    /// free spot.
    pub fn teleport_robot(&mut self, x: Real, y: Real, yaw: Real) {
        self.robot_xy_yaw = [x, y, yaw];
        if let Some(body) = &mut self.mujoco {
            body.reset_standing([x, y, yaw]);
            self.robot_xy_yaw = body.planar();
        }
        let params = self.locomotion.params;
        let scope = format!("{}/episode{}/reset{}", self.scene.name, self.config.episode, self.steps);
        self.locomotion = Locomotion::new(params, rng_for(&scope, self.scene.seed, "locomotion"));
    }

    /// `world_from_pelvis`, with the gait's bob and sway (MuJoCo's pelvis with that backend).
    pub fn pelvis_pose(&self) -> Isometry3 {
        if let Some(body) = &self.mujoco {
            return body.pelvis_pose();
        }
        let [x, y, yaw] = self.robot_xy_yaw;
        Isometry3::from_parts(Translation3::new(x, y, self.config.pelvis_height), yaw_rotation(yaw))
            * self.locomotion.gait_offset()
    }

    /// `world_from_rig`: the odometry sensor frame (the stack's rig frame), ground truth.
    pub fn rig_pose(&self) -> Isometry3 {
        self.pelvis_pose() * self.pelvis_from_rig
    }

    /// `world_from_optical` of the chest camera.
    pub fn camera_pose(&self) -> Isometry3 {
        self.rig_pose() * self.rig.camera_mount.rig_from_optical
    }

    /// `world_from_link` of every robot link, with the legs in the procedural gait pose (in
    /// MuJoCo's joint angles with that backend).
    pub fn link_poses(&self) -> Vec<Isometry3> {
        let q = match &self.mujoco {
            Some(body) => body.joint_positions(),
            None => gait_joint_positions(&self.locomotion.gait()),
        };
        let pelvis = self.pelvis_pose();
        self.model.forward_kinematics(&q).into_iter().map(|p| pelvis * p).collect()
    }

    /// The moving solids now: door leaves, active pedestrians and carts.
    pub fn dynamic_solids(&self) -> Vec<Solid> {
        self.dynamic_bodies().into_iter().map(|(_, s)| s).collect()
    }

    /// [`Self::dynamic_solids`] with the body each one is: door leaves, active pedestrians (by
    /// their index in the crowd) and carts, in that order.
    pub fn dynamic_bodies(&self) -> Vec<(Body, Solid)> {
        let doors = self.scene.doors.iter().zip(&self.doors).map(|(d, s)| d.leaf(s.openness));
        let mut out: Vec<(Body, Solid)> = doors.enumerate().map(|(i, s)| (Body::Door(i), s)).collect();
        let active = self.crowd.pedestrians.iter().enumerate().filter(|(_, p)| p.active).map(|(i, _)| i);
        out.extend(active.zip(self.crowd.solids()).map(|(i, s)| (Body::Pedestrian(i), s)));
        let carts = self.scene.carts.iter().zip(&self.carts).map(|(c, s)| cart_solid(c, s.along));
        out.extend(carts.enumerate().map(|(i, s)| (Body::Cart(i), s)));
        out
    }

    fn class_of(&self, body: Body) -> (SemanticClass, bool) {
        match body {
            Body::Static(i) => self
                .scene
                .solids
                .get(i)
                .map_or((SemanticClass::Unlabeled, false), |s| (s.class, s.material.glass)),
            Body::Door(i) => (SemanticClass::Door, self.scene.doors.get(i).is_some_and(|d| d.spec.glass)),
            Body::Pedestrian(_) | Body::Cart(_) => (SemanticClass::Movable, false),
        }
    }

    /// Casts a ray through the physics world (parry via rapier's query pipeline); `through_glass`
    /// skips glass as a depth sensor does. The reference the renderer is checked against.
    pub fn cast_ray(&self, origin: &Point3, dir: &Vector3, max: Real, through_glass: bool) -> Option<RayHit> {
        let skip = |_h: ColliderHandle, c: &rapier3d::geometry::Collider| {
            let Some(body) = Body::decode(c.user_data) else { return false };
            !(through_glass && self.class_of(body).1)
        };
        let qp = self.physics.query_pipeline_with_filter(QueryFilter::default().predicate(&skip));
        let ray = Ray::new(Vector::new(origin.x, origin.y, origin.z), Vector::new(dir.x, dir.y, dir.z));
        let (handle, toi) = qp.cast_ray(&ray, max, true)?;
        let body = Body::decode(self.physics.colliders.get(handle)?.user_data)?;
        Some(RayHit { distance: toi, body, class: self.class_of(body).0 })
    }

    fn robot_disc(&self) -> ([Real; 2], Real) {
        ([self.robot_xy_yaw[0], self.robot_xy_yaw[1]], self.config.robot_radius)
    }

    /// Advances the world by one physics step with the robot following `cmd`.
    pub fn step(&mut self, cmd: VelocityCommand) {
        let dt = self.config.dt;
        let t = ((self.steps + 1) as f64 / self.steps_per_second()) as Real;
        let (robot_xy, robot_r) = self.robot_disc();
        let ped_r = self.config.pedestrians.radius;
        // Doors.
        for (door, state) in self.scene.doors.iter().zip(self.doors.iter_mut()) {
            let s = &door.spec;
            let near = |p: [Real; 2]| (p[0] - s.at[0]).hypot(p[1] - s.at[1]) < s.radius;
            let triggered = near(robot_xy) || self.crowd.pedestrians.iter().any(|p| p.active && near(p.pos));
            if triggered {
                state.last_trigger = Some(t);
            }
            let target: Real = match s.mode {
                DoorMode::Open => 1.0,
                DoorMode::Closed => 0.0,
                DoorMode::Timer => {
                    let phase = (t - s.offset_s).rem_euclid(s.open_s + s.closed_s);
                    if t >= s.offset_s && phase < s.open_s { 1.0 } else { 0.0 }
                }
                DoorMode::Approach => {
                    if state.last_trigger.is_some_and(|lt| t - lt < 2.0) {
                        1.0
                    } else {
                        0.0
                    }
                }
                DoorMode::ClosedFor => {
                    if t >= s.closed_until_s {
                        1.0
                    } else {
                        0.0
                    }
                }
            };
            // Leaves travel fully in 1 s; open/closed doors start where they rest.
            let rate = if self.steps == 0 && matches!(s.mode, DoorMode::Open) { 1.0 } else { dt };
            let next = state.openness + (target - state.openness).clamp(-rate, rate);
            let leaf = door.leaf(next);
            let hits_robot = leaf.distance_2d(robot_xy) < robot_r + 0.02;
            let hits_ped =
                self.crowd.pedestrians.iter().any(|p| p.active && leaf.distance_2d(p.pos) < ped_r + 0.02);
            // A leaf never moves into someone (real doors have safety sensors).
            if !(hits_robot || hits_ped) || next > state.openness {
                state.openness = next;
            }
            if let Some(c) = self.physics.colliders.get_mut(state.collider) {
                c.set_position(solid_pose(&door.leaf(state.openness)));
            }
        }
        // Carts.
        for (spec, state) in self.scene.carts.iter().zip(self.carts.iter_mut()) {
            let len = (spec.to[0] - spec.from[0]).hypot(spec.to[1] - spec.from[1]).max(1e-3);
            let mut along = state.along + if state.forward { spec.speed * dt } else { -spec.speed * dt };
            if along >= len {
                along = len;
                state.forward = false;
            } else if along <= 0.0 {
                along = 0.0;
                state.forward = true;
            }
            let next = cart_solid(spec, along);
            let blocked = next.distance_2d(robot_xy) < robot_r + 0.05
                || self.crowd.pedestrians.iter().any(|p| p.active && next.distance_2d(p.pos) < ped_r + 0.05);
            if !blocked {
                state.along = along;
            }
            if let Some(c) = self.physics.colliders.get_mut(state.collider) {
                c.set_position(solid_pose(&cart_solid(spec, state.along)));
            }
        }
        // Pedestrians.
        let mut walls = self.ped_walls.clone();
        walls.extend(self.scene.doors.iter().zip(&self.doors).map(|(d, s)| d.leaf(s.openness)));
        walls.extend(self.scene.carts.iter().zip(&self.carts).map(|(c, s)| cart_solid(c, s.along)));
        self.crowd.step(dt, t, &walls, Some((robot_xy, robot_r)));
        let h = self.config.pedestrians.height / 2.0;
        for (p, handle) in self.crowd.pedestrians.iter().zip(&self.ped_colliders) {
            if let Some(c) = self.physics.colliders.get_mut(*handle) {
                let z = if p.active { h } else { -100.0 };
                c.set_position(Pose::from_translation(Vector::new(p.pos[0], p.pos[1], z)));
            }
        }
        self.physics.step();
        if self.mujoco.is_some() {
            self.step_mujoco(cmd);
            self.steps += 1;
            return;
        }
        // Robot.
        let v = self.locomotion.step(cmd, dt, self.on_rough);
        let [x, y, yaw] = self.robot_xy_yaw;
        let yaw_next = yaw + v[2] * dt;
        let mid = yaw + 0.5 * v[2] * dt;
        let (s, c) = mid.sin_cos();
        let desired = Vector::new((c * v[0] - s * v[1]) * dt, (s * v[0] + c * v[1]) * dt, 0.0);
        let z = self.config.robot_clearance + self.config.robot_radius + self.config.robot_half_height;
        // rapier's cylinders stand along y: turn the robot's to z.
        let pose =
            Pose::from_parts(Vector::new(x, y, z), Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2));
        let blocking = &self.robot_blocking;
        let filter =
            |_h: ColliderHandle, col: &rapier3d::geometry::Collider| match Body::decode(col.user_data) {
                Some(Body::Static(i)) => blocking.get(i).copied().unwrap_or(true),
                Some(_) => true,
                None => true,
            };
        let qp = self.physics.query_pipeline_with_filter(QueryFilter::default().predicate(&filter));
        let mut touched: Vec<ColliderHandle> = Vec::new();
        let moved = self
            .controller
            .move_shape(dt, &qp, &self.robot_shape, &pose, desired, |hit| touched.push(hit.handle));
        self.robot_xy_yaw = [x + moved.translation.x, y + moved.translation.y, yaw_next];
        let mut contacts: Vec<Contact> = touched
            .iter()
            .filter_map(|h| self.physics.colliders.get(*h).and_then(|c| Body::decode(c.user_data)))
            .map(|body| {
                let (class, glass) = self.class_of(body);
                Contact { body, class, glass, link: None }
            })
            .collect();
        contacts.sort_by_key(|c| c.body.encode());
        contacts.dedup_by_key(|c| c.body);
        self.contacts = contacts;
        let p = [self.robot_xy_yaw[0], self.robot_xy_yaw[1]];
        self.on_rough =
            self.scene.solids.iter().any(|s| s.class == SemanticClass::RoughGround && s.distance_2d(p) < 0.0);
        self.steps += 1;
    }
}

impl World {
    /// The robot's step in MuJoCo: the movers to where the rapier world has them, then the
    /// walking policy for `dt`; contacts are what MuJoCo's links touched.
    fn step_mujoco(&mut self, cmd: VelocityCommand) {
        let places =
            mover_places(&self.scene, &self.doors, &self.crowd, &self.carts, self.config.pedestrians.height);
        let Some(body) = &mut self.mujoco else { return };
        body.place_movers(places.into_iter().map(|(_, p)| p));
        let touched = body.step(cmd, self.config.dt);
        self.robot_xy_yaw = body.planar();
        let mut contacts: Vec<Contact> = touched
            .into_iter()
            .map(|(b, link)| {
                let (class, glass) = self.class_of(b);
                Contact { body: b, class, glass, link }
            })
            .collect();
        contacts.sort_by_key(|c| c.body.encode());
        self.contacts = contacts;
    }
}

/// The movers of the MuJoCo world and where they are now: door leaves, carts, then people
/// (parked below the floor while not in the world; last, so people added later take the next
/// spare slots), each with the body it is.
fn mover_places(
    scene: &Scene,
    doors: &[DoorState],
    crowd: &Crowd,
    carts: &[CartState],
    person_height: Real,
) -> Vec<(Body, MoverPlace)> {
    let mut out: Vec<(Body, MoverPlace)> = scene
        .doors
        .iter()
        .zip(doors)
        .enumerate()
        .map(|(i, (d, s))| (Body::Door(i), MoverPlace::Solid(d.leaf(s.openness))))
        .collect();
    for (i, (c, s)) in scene.carts.iter().zip(carts).enumerate() {
        out.push((Body::Cart(i), MoverPlace::Solid(cart_solid(c, s.along))));
    }
    for (i, p) in crowd.pedestrians.iter().enumerate() {
        let z = if p.active { person_height / 2.0 } else { PARKED_Z };
        out.push((Body::Pedestrian(i), MoverPlace::Person([p.pos[0], p.pos[1], z])));
    }
    out
}

/// A cart's solid at `along` metres from its start.
pub fn cart_solid(spec: &crate::scene::CartSpec, along: Real) -> Solid {
    let (dx, dy) = (spec.to[0] - spec.from[0], spec.to[1] - spec.from[1]);
    let len = dx.hypot(dy).max(1e-3);
    let (x, y) = (spec.from[0] + dx / len * along, spec.from[1] + dy / len * along);
    Solid::box_on(x, y, 0.0, spec.size, dy.atan2(dx), SemanticClass::Movable, Material::plain([200, 170, 40]))
}
