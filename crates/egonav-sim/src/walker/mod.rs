//! A human-like walker: the person who wears the chest rig in the bench's generated worlds, so
//! that `egonav record` can make training data like the paper's human walks.
//!
//! Three layers, each seeded from (scene, episode, seed):
//!
//! - **Goals and routes.** An occupancy grid of the scene's static geometry (every solid the body
//!   collides with, plus the leaves of hinged doors where they rest when open; a door the walker
//!   gave up on is blocked by its closed leaf) holds the distance to the nearest obstacle. The
//!   walker picks goals at random among reachable, comfortable cells, preferring those ahead of
//!   it, and plans to each with A* (the `pathfinding` crate) on costs that add a comfort penalty
//!   near obstacles, a penalty around pedestrians, and a smooth random field drawn once per goal:
//!   so walkers of different seeds take different branches at junctions and different sides around
//!   islands, and the futures in the data are multi-modal.
//! - **Local steering.** At 20 Hz a pursuit point on the smoothed route gives the desired
//!   velocity; candidate velocities (headings ±90° around it, four speeds, and standing) are scored
//!   by their distance to the desired one and their time to collision with pedestrians (constant
//!   velocity), carts, door leaves and static geometry, in the spirit of velocity obstacles. The
//!   walker slows in turns, decelerates before a door that is not open and waits at a distance
//!   outside its swing until it opens, and sometimes pauses at a goal.
//! - **Body and rig.** The chosen velocity drives the world's kinematic character (the same body
//!   collisions as the robot's, with human speed, acceleration and turn-rate limits from
//!   [`human_world_config`]), so the walker can never pass through walls, glass, closed doors or
//!   people whatever it decides. The chest rig rides on it at the person's chest height and tilt
//!   and moves with a human gait: vertical bob at the step frequency, lateral sway and thorax yaw
//!   at the stride frequency, cadence rising with speed.
//!
//! [`Walk`] bundles a [`Simulation`] with a [`Walker`] and gives 20 Hz observations (rig pose,
//! odometry, and a rendered frame when asked).
//!
//! This module's files: `route` (goals, the A* route and following it), `steer` (the velocity
//! chosen among candidates and the body command that follows it), `doors` (the doors on the way
//! and where to wait for them), `gait` (step timing and the chest rig's bob, sway and yaw) and
//! `grid` (the occupancy grid the routes are planned on). The public types, [`Walker::new`],
//! [`Walker::command`] and its 20 Hz decision live in this file.

mod doors;
mod gait;
mod grid;
mod route;
mod steer;

use std::collections::VecDeque;

use egonav_core::hash::fnv1a;
use egonav_core::math::{Real, wrap_angle};
use egonav_core::{RgbdFrame, StampedPose};
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use self::doors::DoorInfo;
use self::grid::{Grid, blocks_body};
use self::route::RouteNoise;
use crate::Result;
use crate::locomotion::{LocomotionParams, VelocityCommand};
use crate::rng::{normal, rng_for};
use crate::scene::{DoorKind, DoorMode, Scene};
use crate::sequence::{FRAME_RATE_HZ, SequenceConfig, Simulation};
use crate::world::{World, WorldConfig};

/// Everything that shapes a walker, with human defaults (walking-speed and gait figures from the
/// gait literature: preferred speed 1.2–1.4 m/s, cadence ≈ 1.9 steps/s at 1.3 m/s, vertical
/// excursion of the upper body ≈ 4 cm peak to peak, lateral ≈ 4 cm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WalkerParams {
    /// Mean preferred (free, straight-line) walking speed over people, m/s (1.38).
    pub speed_mean: Real,
    /// Spread of the preferred speed between people, m/s (0.09).
    pub speed_sd: Real,
    /// Preferred speeds are clamped to `[speed_min, speed_max]`, m/s (1.05, 1.7).
    pub speed_min: Real,
    /// See `speed_min`.
    pub speed_max: Real,
    /// Slow fluctuation of one person's preferred speed (Ornstein–Uhlenbeck), m/s (0.04).
    pub speed_wander: Real,
    /// Correlation time of that fluctuation, s (6.0).
    pub speed_wander_tau: Real,
    /// Mean height of the rig (odometry sensor) above the floor, m (1.33: a chest strap on a
    /// 1.75 m person).
    pub chest_height_mean: Real,
    /// Spread of the chest height between people, m (0.04).
    pub chest_height_sd: Real,
    /// Rig ahead of the body's vertical axis, m (0.12).
    pub chest_forward: Real,
    /// Mean downward tilt of the rig on the chest, degrees (4.0; the camera adds its bracket's).
    pub tilt_deg_mean: Real,
    /// Spread of the tilt between people, degrees (2.5).
    pub tilt_deg_sd: Real,
    /// Step frequency at rest speed, steps/s (0.95); cadence = base + per_speed · speed.
    pub cadence_base: Real,
    /// Step frequency gain with speed, steps/s per m/s (0.72).
    pub cadence_per_speed: Real,
    /// Vertical bob amplitude at 1.3 m/s, m (0.02: twice per stride).
    pub bob_amplitude: Real,
    /// Lateral sway amplitude, m (0.02: once per stride, towards the stance foot).
    pub sway_amplitude: Real,
    /// Thorax yaw oscillation amplitude, rad (0.05).
    pub chest_yaw_amplitude: Real,
    /// Whether the chest moves with the gait (true).
    pub gait_motion: bool,
    /// Occupancy grid resolution, m (0.1).
    pub grid_resolution: Real,
    /// Hard margin kept beyond the body radius on the grid and while steering, m (0.08).
    pub hard_margin: Real,
    /// Distance beyond the body radius below which routes pay a comfort penalty, m (0.6).
    pub comfort_distance: Real,
    /// Weight of the comfort penalty (3.0).
    pub comfort_weight: Real,
    /// Amplitude of the random route-preference field, as a cost multiplier (0.8).
    pub route_noise: Real,
    /// Cell size of that field, m (1.5).
    pub route_noise_cell: Real,
    /// Route cost around pedestrians, as a multiplier at their centre (4.0, fading over 1 m).
    pub pedestrian_cost: Real,
    /// Goals nearer than this are not chosen, m (3.0).
    pub min_goal_distance: Real,
    /// Goals farther than this weigh no more than at it, m (14.0).
    pub max_goal_distance: Real,
    /// Spread of the preference for goals ahead, degrees (70).
    pub heading_sigma_deg: Real,
    /// Chance of a pause at a goal (0.25).
    pub pause_probability: Real,
    /// Longest pause, s (2.5).
    pub pause_max_s: Real,
    /// Pursuit lookahead at rest, m (0.9), growing by `lookahead_per_speed` · speed.
    pub lookahead: Real,
    /// Lookahead gain, s (0.4).
    pub lookahead_per_speed: Real,
    /// Replanning period, s (1.0).
    pub replan_s: f64,
    /// Comfortable deceleration before doors and pauses, m/s² (0.8).
    pub decel: Real,
    /// Speed kept in a 90° turn, as a fraction of the preferred speed (0.65).
    pub turn_speed_factor: Real,
    /// After waiting this long at a door that stays closed, the walker turns away, s (40).
    pub max_door_wait_s: f64,
    /// Time horizon of the local collision checks, s (2.5).
    pub horizon_s: Real,
    /// Extra space kept from pedestrians, beyond both radii, m (0.25).
    pub personal_space: Real,
    /// Weight of the inverse time to collision in the steering cost, m (1.2).
    pub ttc_weight: Real,
}

impl Default for WalkerParams {
    fn default() -> Self {
        Self {
            speed_mean: 1.38,
            speed_sd: 0.09,
            speed_min: 1.05,
            speed_max: 1.7,
            speed_wander: 0.04,
            speed_wander_tau: 6.0,
            chest_height_mean: 1.33,
            chest_height_sd: 0.04,
            chest_forward: 0.12,
            tilt_deg_mean: 4.0,
            tilt_deg_sd: 2.5,
            cadence_base: 0.95,
            cadence_per_speed: 0.72,
            bob_amplitude: 0.02,
            sway_amplitude: 0.02,
            chest_yaw_amplitude: 0.05,
            gait_motion: true,
            grid_resolution: 0.1,
            hard_margin: 0.08,
            comfort_distance: 0.6,
            comfort_weight: 3.0,
            route_noise: 0.8,
            route_noise_cell: 1.5,
            pedestrian_cost: 4.0,
            min_goal_distance: 3.0,
            max_goal_distance: 14.0,
            heading_sigma_deg: 70.0,
            pause_probability: 0.25,
            pause_max_s: 2.5,
            lookahead: 0.9,
            lookahead_per_speed: 0.4,
            replan_s: 1.0,
            decel: 0.8,
            turn_speed_factor: 0.65,
            max_door_wait_s: 40.0,
            horizon_s: 2.5,
            personal_space: 0.25,
            ttc_weight: 1.2,
        }
    }
}

/// The world settings for a person instead of the G1: human speed, acceleration and turn-rate
/// limits and a small tracking wobble; the G1's gait motion is off (the walker moves its own
/// chest). The body stays the world's collision cylinder (r = 0.25 m, 0.1–1.4 m).
pub fn human_world_config(base: WorldConfig) -> WorldConfig {
    WorldConfig {
        locomotion: LocomotionParams {
            max_forward: 2.0,
            max_backward: 0.6,
            max_lateral: 0.5,
            max_yaw_rate: 2.5,
            max_accel: 1.2,
            max_yaw_accel: 8.0,
            lag_tau: 0.15,
            noise_linear: 0.015,
            noise_yaw: 0.02,
            gait_motion: false,
            ..base.locomotion
        },
        ..base
    }
}

/// One person, drawn per walk.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Person {
    /// Preferred walking speed, m/s.
    pub preferred_speed: Real,
    /// Rig height above the floor, m.
    pub chest_height: Real,
    /// Downward tilt of the rig, rad.
    pub rig_pitch: Real,
    /// This person's cadence relative to the mean (≈ 1 ± 0.04).
    pub cadence_scale: Real,
    /// This person's sway relative to the mean (≈ 1 ± 0.2).
    pub sway_scale: Real,
}

impl Person {
    /// Draws a person.
    pub fn draw(p: &WalkerParams, rng: &mut ChaCha8Rng) -> Self {
        let speed = (p.speed_mean + p.speed_sd * normal(rng)).clamp(p.speed_min, p.speed_max);
        let chest = p.chest_height_mean + p.chest_height_sd * normal(rng).clamp(-2.5, 2.5);
        let tilt = (p.tilt_deg_mean + p.tilt_deg_sd * normal(rng).clamp(-2.5, 2.5)).to_radians();
        let cadence = 1.0 + 0.04 * normal(rng).clamp(-2.5, 2.5);
        let sway = (1.0 + 0.2 * normal(rng)).clamp(0.6, 1.4);
        Self {
            preferred_speed: speed,
            chest_height: chest,
            rig_pitch: tilt,
            cadence_scale: cadence,
            sway_scale: sway,
        }
    }
}

/// What a walker did so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WalkerStats {
    /// Goals chosen.
    pub goals: u32,
    /// Goals reached.
    pub goals_reached: u32,
    /// A* plans made.
    pub plans: u32,
    /// Times it stopped to wait at a door.
    pub door_waits: u32,
    /// Doors it gave up on.
    pub doors_given_up: u32,
    /// Times it made no progress for 4 s and chose another goal.
    pub stuck: u32,
}

fn sub(a: [Real; 2], b: [Real; 2]) -> [Real; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn norm(a: [Real; 2]) -> Real {
    a[0].hypot(a[1])
}

fn dot(a: [Real; 2], b: [Real; 2]) -> Real {
    a[0] * b[0] + a[1] * b[1]
}

/// The person walking with the chest rig: goals, routes, local steering and gait.
#[derive(Clone, Debug)]
pub struct Walker {
    params: WalkerParams,
    person: Person,
    rng: ChaCha8Rng,
    radius: Real,
    static_grid: Grid,
    grid: Grid,
    doors: Vec<DoorInfo>,
    blocked_doors: Vec<bool>,
    itinerary: VecDeque<[Real; 2]>,
    goal: Option<[Real; 2]>,
    pause_at_goal: Option<f64>,
    pause_until: Option<f64>,
    noise: RouteNoise,
    path: Vec<[Real; 2]>,
    arc: Vec<Real>,
    progress: usize,
    last_plan: f64,
    velocity: [Real; 2],
    speed_offset: Real,
    gait_phase: Real,
    gait_amp: Real,
    door_wait: Option<(usize, f64)>,
    progress_mark: ([Real; 2], f64),
    stats: WalkerStats,
}

impl Walker {
    /// A walker standing at the world's start pose; `rng` drives the person, goals, routes and
    /// pauses (derive it from scene, episode and seed, as [`Walk`] does).
    pub fn new(world: &World, params: WalkerParams, mut rng: ChaCha8Rng) -> Self {
        let config = world.config();
        let scene = world.scene();
        let person = Person::draw(&params, &mut rng);
        let mut static_grid = Grid::new(scene.bounds, params.grid_resolution);
        for s in scene.solids.iter().filter(|s| blocks_body(s, config)) {
            static_grid.stamp(s);
        }
        let radius = config.robot_radius;
        let mut doors = Vec::new();
        for d in &scene.doors {
            let s = &d.spec;
            let (uy, ux) = s.wall_deg.to_radians().sin_cos();
            let half = s.width / 2.0;
            let a = [s.at[0] - ux * half, s.at[1] - uy * half];
            let b = [s.at[0] + ux * half, s.at[1] + uy * half];
            let mut stop = match s.kind {
                // Outside the leaf's swing.
                DoorKind::Hinged => s.width + radius + 0.15,
                DoorKind::Sliding => radius + 0.45,
            };
            if s.mode == DoorMode::Approach {
                // Close enough to be seen by the door's sensor.
                stop = stop.min(s.radius - 0.15).max(radius + 0.1);
            }
            if s.kind == DoorKind::Hinged {
                static_grid.stamp(&d.leaf(1.0));
            }
            doors.push(DoorInfo { a, b, stop, closed_leaf: d.leaf(0.0) });
        }
        let start = [scene.start[0], scene.start[1]];
        let blocked_doors = vec![false; doors.len()];
        Self {
            params,
            person,
            rng,
            radius,
            grid: static_grid.clone(),
            static_grid,
            doors,
            blocked_doors,
            itinerary: VecDeque::new(),
            goal: None,
            pause_at_goal: None,
            pause_until: None,
            noise: RouteNoise::default(),
            path: Vec::new(),
            arc: Vec::new(),
            progress: 0,
            last_plan: f64::NEG_INFINITY,
            velocity: [0.0, 0.0],
            speed_offset: 0.0,
            gait_phase: 0.0,
            gait_amp: 0.0,
            door_wait: None,
            progress_mark: (start, 0.0),
            stats: WalkerStats::default(),
        }
    }

    /// The same walker visiting `goals` in order first (then wandering as usual).
    #[must_use]
    pub fn with_itinerary(mut self, goals: impl IntoIterator<Item = [Real; 2]>) -> Self {
        self.itinerary = goals.into_iter().collect();
        self
    }

    /// The person.
    pub fn person(&self) -> &Person {
        &self.person
    }

    /// The current goal.
    pub fn goal(&self) -> Option<[Real; 2]> {
        self.goal
    }

    /// The current route (smoothed grid path, world frame).
    pub fn route(&self) -> &[[Real; 2]] {
        &self.path
    }

    /// What it did so far.
    pub fn stats(&self) -> WalkerStats {
        self.stats
    }

    /// Whether it is standing at a door that is not open.
    pub fn waiting_at_door(&self) -> bool {
        self.door_wait.is_some()
    }

    fn hard(&self) -> Real {
        self.radius + self.params.hard_margin
    }

    /// The command for the next physics step (call before every `World::step`): decisions at
    /// 20 Hz, heading control and gait every step.
    pub fn command(&mut self, world: &World) -> VelocityCommand {
        let dt = world.config().dt;
        self.update_gait(world, dt);
        let substeps = (world.steps_per_second() / FRAME_RATE_HZ).round().max(1.0) as u64;
        if world.steps().is_multiple_of(substeps) {
            self.decide(world, 1.0 / FRAME_RATE_HZ as Real);
        }
        self.body_command(world)
    }

    fn decide(&mut self, world: &World, dt: Real) {
        let t = world.time();
        let [x, y, yaw] = world.robot_planar();
        let p = [x, y];
        // Preferred speed drifts slowly.
        let tau = self.params.speed_wander_tau.max(dt);
        self.speed_offset += -self.speed_offset * dt / tau
            + self.params.speed_wander * (2.0 * dt / tau).sqrt() * normal(&mut self.rng);
        if let Some(until) = self.pause_until {
            if t < until {
                self.velocity = [0.0, 0.0];
                return;
            }
            self.pause_until = None;
            self.progress_mark = (p, t);
        }
        if self.goal.is_none() && !self.new_goal(p, yaw) {
            self.velocity = [0.0, 0.0];
            return;
        }
        let Some(goal) = self.goal else { return };
        if self.path.is_empty() && !self.plan(world, p, t) {
            self.goal = None;
            self.velocity = [0.0, 0.0];
            return;
        }
        let remaining = self.arc.last().copied().unwrap_or(0.0) - self.walker_arc(p);
        let arrived = norm(sub(goal, p)) < 0.5 || (remaining < 0.4 && !self.path.is_empty());
        if arrived {
            self.stats.goals_reached += 1;
            if let Some(pause) = self.pause_at_goal.take() {
                self.pause_until = Some(t + pause);
                self.goal = None;
                self.velocity = [0.0, 0.0];
                return;
            }
            if !self.new_goal(p, yaw) {
                self.velocity = [0.0, 0.0];
                return;
            }
        } else if remaining < 1.5 && self.pause_at_goal.is_none() && self.itinerary.is_empty() {
            // Walking on: pick the next goal before arriving, as people do, if it lies roughly
            // ahead; for one behind, stop at this goal first and turn there.
            let heading =
                if norm(self.velocity) > 0.3 { self.velocity[1].atan2(self.velocity[0]) } else { yaw };
            let next = self.pick_goal(p, heading);
            let ahead =
                next.is_some_and(|g| wrap_angle((g[1] - p[1]).atan2(g[0] - p[0]) - heading).abs() < 1.75);
            if ahead {
                self.stats.goals_reached += 1;
                if !self.set_goal(next) {
                    self.velocity = [0.0, 0.0];
                    return;
                }
            } else {
                self.pause_at_goal = Some(self.rng.random_range(0.2..0.8));
            }
        } else if t - self.last_plan >= self.params.replan_s && !self.plan(world, p, t) {
            self.goal = None;
            self.velocity = [0.0, 0.0];
            return;
        }
        if self.path.is_empty() && !self.plan(world, p, t) {
            self.goal = None;
            self.velocity = [0.0, 0.0];
            return;
        }
        self.update_progress(p);
        // Stuck: no progress for 4 s without a reason.
        if self.door_wait.is_some() {
            self.progress_mark = (p, t);
        } else if t - self.progress_mark.1 > 4.0 {
            if norm(sub(p, self.progress_mark.0)) < 0.4 {
                self.stats.stuck += 1;
                self.goal = None;
                self.path.clear();
            }
            self.progress_mark = (p, t);
        }
        let speed_now = {
            let v = world.locomotion().velocity();
            v[0].hypot(v[1])
        };
        let s = self.walker_arc(p);
        let look = self.params.lookahead + self.params.lookahead_per_speed * speed_now;
        let Some(target) = self.point_at(s + look) else {
            self.velocity = [0.0, 0.0];
            return;
        };
        let to = sub(target, p);
        let dist = norm(to);
        if dist < 1e-3 {
            self.velocity = [0.0, 0.0];
            return;
        }
        let dir = [to[0] / dist, to[1] / dist];
        let mut v = self.person.preferred_speed + self.speed_offset;
        // Slow in turns: the route's heading change over the next metres.
        if let (Some(a), Some(b), Some(c)) =
            (self.point_at(s + 1.0), self.point_at(s + 1.5), self.point_at(s + 3.0))
        {
            let h0 = dir[1].atan2(dir[0]);
            let h1 = (c[1] - b[1]).atan2(c[0] - b[0]);
            let h_near = (a[1] - p[1]).atan2(a[0] - p[0]);
            let turn = wrap_angle(h1 - h0).abs().max(wrap_angle(h_near - yaw).abs());
            v *= 1.0
                - (1.0 - self.params.turn_speed_factor)
                    * (turn / std::f32::consts::FRAC_PI_2).min(1.0).powi(2);
        }
        if self.pause_at_goal.is_some() {
            v = v.min((2.0 * self.params.decel * remaining.max(0.0)).sqrt());
        }
        // Doors that are not open on the way.
        match self.door_ahead(world, s) {
            Some((door, d)) => {
                let stop = self.doors[door].stop;
                v = v.min((2.0 * self.params.decel * (d - stop).max(0.0)).sqrt());
                if d - stop < 0.15 {
                    let since = match self.door_wait {
                        Some((k, since)) if k == door => since,
                        _ => {
                            self.stats.door_waits += 1;
                            t
                        }
                    };
                    self.door_wait = Some((door, since));
                    if t - since > self.params.max_door_wait_s {
                        self.stats.doors_given_up += 1;
                        self.blocked_doors[door] = true;
                        self.door_wait = None;
                        self.goal = None;
                        self.path.clear();
                    }
                    self.velocity = [0.0, 0.0];
                    return;
                }
            }
            None => self.door_wait = None,
        }
        self.velocity = self.steer(world, p, dir, v.max(0.0));
    }
}

/// Settings of a walk: the world, camera and odometry (as for any sequence) and the walker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WalkConfig {
    /// World (use [`human_world_config`]), camera and odometry; `frames` is unused.
    pub sequence: SequenceConfig,
    /// The walker.
    pub walker: WalkerParams,
}

impl Default for WalkConfig {
    fn default() -> Self {
        let mut sequence = SequenceConfig::default();
        sequence.world = human_world_config(sequence.world);
        Self { sequence, walker: WalkerParams::default() }
    }
}

impl WalkConfig {
    /// The same settings with every sensor and tracking noise off (the gait's chest motion stays:
    /// it is the person's, not the sensors').
    #[must_use]
    pub fn noiseless(mut self) -> Self {
        self.sequence = self.sequence.noiseless();
        self
    }
}

/// What the rig records at one 20 Hz tick of a walk.
#[derive(Clone, Debug, PartialEq)]
pub struct WalkObservation {
    /// The RGB-D + semantic frame, when one was rendered.
    pub frame: Option<RgbdFrame>,
    /// Ground-truth `world_from_rig`.
    pub pose: StampedPose,
    /// T265-like `odom_from_rig`.
    pub odometry: StampedPose,
}

/// A person walking through a simulated world with the chest rig, in 20 Hz ticks.
pub struct Walk {
    /// The world, camera and odometry.
    pub sim: Simulation,
    /// The person.
    pub walker: Walker,
    ticks: u64,
    noise_base: u64,
}

impl Walk {
    /// Builds the world of `scene` with `seed` and a walker at its start; every random stream is
    /// derived from the scene name, the episode and `seed`.
    pub fn new(scene: Scene, seed: u64, config: &WalkConfig) -> Result<Self> {
        let scope = format!("{}/episode{}", scene.name, config.sequence.world.episode);
        let sim = Simulation::new(scene, seed, &config.sequence)?;
        let walker = Walker::new(&sim.world, config.walker, rng_for(&scope, seed, "walker"));
        let noise_base = fnv1a(format!("{scope}/walker_depth").as_bytes()) ^ seed;
        Ok(Self { sim, walker, ticks: 0, noise_base })
    }

    /// Ticks advanced so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.sim.world.time()
    }

    /// Reads the rig at the current tick (call once per tick: the odometry integrates between
    /// calls) and renders the camera if `render`.
    pub fn observe(&mut self, render: bool) -> Result<WalkObservation> {
        let world = &self.sim.world;
        let t = world.time();
        let rig = self.walker.world_from_rig(world);
        let odometry = self.sim.odometry.update(t, &rig);
        let frame = if render {
            let camera = rig * world.rig().camera_mount.rig_from_optical;
            let seed = self.noise_base.wrapping_add(self.ticks.wrapping_mul(0x9e37_79b9));
            Some(self.sim.renderer.render(&camera, &world.dynamic_solids(), t, seed)?)
        } else {
            None
        };
        Ok(WalkObservation { frame, pose: StampedPose { t, world_from_rig: rig }, odometry })
    }

    /// Advances one 20 Hz tick with the walker deciding.
    pub fn advance(&mut self) {
        let walker = &mut self.walker;
        self.sim.advance(|w| walker.command(w));
        self.ticks += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn people_differ_within_human_ranges() {
        let p = WalkerParams::default();
        let mut rng = rng_for("t", 0, "walker");
        let people: Vec<Person> = (0..200).map(|_| Person::draw(&p, &mut rng)).collect();
        let mean = people.iter().map(|q| q.preferred_speed).sum::<Real>() / 200.0;
        let sd = (people.iter().map(|q| (q.preferred_speed - mean).powi(2)).sum::<Real>() / 199.0).sqrt();
        assert!((1.3..1.45).contains(&mean) && (0.05..0.12).contains(&sd), "{mean} {sd}");
        assert!(people.iter().all(|q| (1.2..1.46).contains(&q.chest_height)));
    }
}
