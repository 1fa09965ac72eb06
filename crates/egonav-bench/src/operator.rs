//! The virtual safety operator (DESIGN.md §6): watches the world at every physics step, takes over
//! on contact or imminent contact, on being stuck without a legitimate reason, on leaving the
//! allowed area and at stairs; holds the robot for `takeover_s`, puts it back in a safe pose, and
//! hands back.
//!
//! What it sees is the ground truth of the world, as a person walking behind the robot does; the
//! stack never sees the operator except as the `OperatorOverride` event.

use std::collections::VecDeque;
use std::path::Path;

use egonav_core::math::{Point3, Real, Vector3};
use egonav_core::{SemanticClass, VelocityCommand};
use egonav_score::Takeover;
use egonav_sim::world::{Body, World};
use serde::{Deserialize, Serialize};

use crate::{BenchError, Result};

/// `[operator]`: when the operator intervenes and how long a takeover lasts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorParams {
    /// How long each takeover holds the robot, s (`3.0`, the figure Table II's arithmetic implies).
    pub takeover_s: f64,
    /// Look-ahead of the imminent-contact check: the robot's disc, moved by its walking velocity
    /// for this long (people by theirs), must not overlap anything, s (`0.3`). The walking
    /// velocity is the kinematic body's own, and the MuJoCo body's mean over its last gait period
    /// (`World::robot_walking_velocity`: its pelvis sways from step to step).
    pub imminent_horizon_s: f64,
    /// Speed below which no contact is called imminent, m/s (`0.05`).
    pub imminent_min_speed: f64,
    /// Stuck: moving less than `stuck_distance_m` for this long without a reason, s (`10`).
    pub stuck_after_s: f64,
    /// Stuck: the displacement that counts as progress, m (`0.3`).
    pub stuck_distance_m: f64,
    /// Waiting at a closed door or for a person within `wait_radius_m` is legitimate up to
    /// this long, s (`30`).
    pub legit_wait_s: f64,
    /// How near a closed door or a person must be for waiting to be legitimate, m (`2.5`).
    pub wait_radius_m: f64,
    /// The safe pose the robot is put back to is at least this old, s (`2.0`).
    pub reset_back_s: f64,
    /// Clearance a pose needs to count as safe, m beyond the robot's radius (`0.3`).
    pub safe_clearance_m: f64,
}

impl Default for OperatorParams {
    fn default() -> Self {
        Self {
            takeover_s: 3.0,
            imminent_horizon_s: 0.3,
            imminent_min_speed: 0.05,
            stuck_after_s: 10.0,
            stuck_distance_m: 0.3,
            legit_wait_s: 30.0,
            wait_radius_m: 2.5,
            reset_back_s: 2.0,
            safe_clearance_m: 0.3,
        }
    }
}

impl OperatorParams {
    /// Checks every value; errors name `file` and the key.
    pub fn validate(&self, file: &Path) -> Result<()> {
        let checks: [(&str, f64, bool); 9] = [
            ("takeover_s", self.takeover_s, self.takeover_s > 0.0),
            ("imminent_horizon_s", self.imminent_horizon_s, self.imminent_horizon_s >= 0.0),
            ("imminent_min_speed", self.imminent_min_speed, self.imminent_min_speed >= 0.0),
            ("stuck_after_s", self.stuck_after_s, self.stuck_after_s > 0.0),
            ("stuck_distance_m", self.stuck_distance_m, self.stuck_distance_m > 0.0),
            ("legit_wait_s", self.legit_wait_s, self.legit_wait_s >= 0.0),
            ("wait_radius_m", self.wait_radius_m, self.wait_radius_m >= 0.0),
            ("reset_back_s", self.reset_back_s, self.reset_back_s >= 0.0),
            ("safe_clearance_m", self.safe_clearance_m, self.safe_clearance_m >= 0.0),
        ];
        for (key, value, ok) in checks {
            if !(value.is_finite() && ok) {
                return Err(BenchError::invalid(
                    file,
                    &format!("operator.{key}"),
                    value.to_string(),
                    "a finite value in range (see the docs of OperatorParams)",
                ));
            }
        }
        Ok(())
    }
}

/// A change the runner must carry out after the physics steps of a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OperatorAction {
    /// A takeover began: move the robot to `(x, y, yaw)` and tell the stack.
    TakeOver {
        /// The safe pose.
        reset: [Real; 3],
        /// What was (nearly) hit, if a body.
        hit: Option<Body>,
    },
    /// The takeover ended: tell the stack it has the robot again.
    HandBack,
}

#[derive(Clone, Debug)]
struct Active {
    until: f64,
}

/// The operator's state over one episode.
#[derive(Clone, Debug)]
pub struct SafetyOperator {
    params: OperatorParams,
    area: [Real; 4],
    start: [Real; 3],
    active: Option<Active>,
    takeovers: Vec<Takeover>,
    actions: Vec<OperatorAction>,
    safe: VecDeque<(f64, [Real; 3])>,
    anchor: (f64, [Real; 2]),
    waiting_since: Option<f64>,
    last_safe_check: f64,
}

/// What a body is called in reports.
pub fn body_name(world: &World, body: Body) -> String {
    match body {
        Body::Pedestrian(_) => "person".into(),
        Body::Cart(_) => "cart".into(),
        Body::Door(i) => {
            if world.scene().doors.get(i).is_some_and(|d| d.spec.glass) {
                "glass_door".into()
            } else {
                "door".into()
            }
        }
        Body::Static(i) => match world.scene().solids.get(i) {
            Some(s) if s.material.glass => "glass".into(),
            Some(s) => s.class.name().to_string(),
            None => "unknown".into(),
        },
    }
}

impl SafetyOperator {
    /// An operator for an episode whose robot starts at `start` and must stay inside `area`
    /// (`[min_x, min_y, max_x, max_y]`).
    pub fn new(params: OperatorParams, area: [Real; 4], start: [Real; 3]) -> Self {
        Self {
            params,
            area,
            start,
            active: None,
            takeovers: Vec::new(),
            actions: Vec::new(),
            safe: VecDeque::new(),
            anchor: (0.0, [start[0], start[1]]),
            waiting_since: None,
            last_safe_check: f64::NEG_INFINITY,
        }
    }

    /// The takeovers so far.
    pub fn takeovers(&self) -> &[Takeover] {
        &self.takeovers
    }

    /// Puts the latest takeover down to a pipeline stage.
    pub fn attribute_latest(&mut self, stage: egonav_score::Stage) {
        if let Some(t) = self.takeovers.last_mut() {
            t.stage = Some(stage);
        }
    }

    /// Whether the operator holds the robot now.
    pub fn holding(&self) -> bool {
        self.active.is_some()
    }

    /// What the runner must do now (drained).
    pub fn take_actions(&mut self) -> Vec<OperatorAction> {
        std::mem::take(&mut self.actions)
    }

    /// Called before every physics step with the stack's command; returns the command the robot
    /// gets (the stack's, or a stop while the operator holds it).
    pub fn on_step(&mut self, world: &World, stack_command: VelocityCommand) -> VelocityCommand {
        let t = world.time();
        if let Some(active) = &self.active {
            if t + 1e-9 >= active.until {
                self.active = None;
                self.actions.push(OperatorAction::HandBack);
                let [x, y, _] = world.robot_planar();
                self.anchor = (t, [x, y]);
                self.waiting_since = None;
            } else {
                return VelocityCommand::STOP;
            }
        }
        if let Some((cause, body, hit)) = self.check(world, t) {
            let [x, y, _] = world.robot_planar();
            tracing::info!(t, cause = %cause, hit = hit.as_deref().unwrap_or(""), x, y, "intervention");
            self.takeovers.push(Takeover {
                t,
                duration_s: self.params.takeover_s,
                cause: cause.to_string(),
                hit,
                position: Some([f64::from(x), f64::from(y)]),
                stage: None,
            });
            let reset = self.reset_pose(world, t);
            self.active = Some(Active { until: t + self.params.takeover_s });
            self.actions.push(OperatorAction::TakeOver { reset, hit: body });
            self.safe.clear();
            return VelocityCommand::STOP;
        }
        stack_command
    }

    /// Why the operator must take over now, and what was (nearly) hit: the body, if one, and its
    /// name in reports.
    fn check(&mut self, world: &World, t: f64) -> Option<(&'static str, Option<Body>, Option<String>)> {
        let [x, y, yaw] = world.robot_planar();
        let p = [x, y];
        let r = world.config().robot_radius;
        if world.robot_fallen() {
            return Some(("fall", None, None));
        }
        let contacts = world.contacts();
        if let Some(c) = contacts.iter().find(|c| c.glass).or_else(|| contacts.first()) {
            let cause = if c.class == SemanticClass::Stair { "stairs" } else { "contact" };
            // The MuJoCo body says which of its links touched.
            let name = match c.link {
                Some(link) => format!("{} (by the {link})", body_name(world, c.body)),
                None => body_name(world, c.body),
            };
            return Some((cause, Some(c.body), Some(name)));
        }
        let [ax0, ay0, ax1, ay1] = self.area;
        if !(ax0..=ax1).contains(&x) || !(ay0..=ay1).contains(&y) {
            return Some(("left_area", None, None));
        }
        if let Some(i) =
            world.scene().solids.iter().position(|s| s.class == SemanticClass::Stair && s.distance_2d(p) < r)
        {
            return Some(("stairs", Some(Body::Static(i)), Some("stair".into())));
        }
        // Imminent contact: the disc moved by the walking velocity for the horizon (a legged body's
        // mean over its gait period: `World::robot_walking_velocity`).
        let [vx, vy, _] = world.robot_walking_velocity();
        let (s, c) = yaw.sin_cos();
        let v = [c * vx - s * vy, s * vx + c * vy];
        let speed = f64::from(v[0].hypot(v[1]));
        let h = self.params.imminent_horizon_s as Real;
        if speed > self.params.imminent_min_speed && h > 0.0 {
            let q = [x + v[0] * h, y + v[1] * h];
            if let Some(body) = self.overlap(world, q, r, h) {
                return Some(("imminent_contact", Some(body), Some(body_name(world, body))));
            }
        }
        // Stuck.
        let moved = f64::from((x - self.anchor.1[0]).hypot(y - self.anchor.1[1]));
        if moved > self.params.stuck_distance_m {
            self.anchor = (t, p);
        }
        // Waiting for a reason counts against `legit_wait_s` only; when the reason goes (the door
        // opened, the person passed) the robot gets `stuck_after_s` afresh to move on.
        let reason = self.waiting_reason(world, p);
        match (&reason, self.waiting_since) {
            (Some(_), None) => self.waiting_since = Some(t),
            (None, Some(_)) => {
                self.waiting_since = None;
                self.anchor.0 = t;
            }
            _ => {}
        }
        let stuck = match self.waiting_since {
            Some(since) => t - since.max(self.anchor.0) > self.params.legit_wait_s,
            None => t - self.anchor.0 > self.params.stuck_after_s,
        };
        if stuck {
            return Some(("stuck", None, reason));
        }
        // Remember safe poses every 0.25 s.
        if t - self.last_safe_check >= 0.25 {
            self.last_safe_check = t;
            if self.clearance(world, p) > r + self.params.safe_clearance_m as Real {
                self.safe.push_back((t, [x, y, yaw]));
                while self.safe.len() > 400 {
                    self.safe.pop_front();
                }
            }
        }
        None
    }

    /// What a disc of radius `r` at `q` overlaps, with people moved by their velocity for `h`
    /// seconds.
    fn overlap(&self, world: &World, q: [Real; 2], r: Real, h: Real) -> Option<Body> {
        for (i, s) in world.robot_blocking_solids() {
            if s.distance_2d(q) < r {
                return Some(Body::Static(i));
            }
        }
        let openness = world.door_openness();
        for (i, door) in world.scene().doors.iter().enumerate() {
            if door.leaf(openness.get(i).copied().unwrap_or(0.0)).distance_2d(q) < r {
                return Some(Body::Door(i));
            }
        }
        let pr = world.config().pedestrians.radius;
        for (i, p) in world.crowd().pedestrians.iter().enumerate().filter(|(_, p)| p.active) {
            let pq = [p.pos[0] + p.vel[0] * h, p.pos[1] + p.vel[1] * h];
            if (pq[0] - q[0]).hypot(pq[1] - q[1]) < r + pr {
                return Some(Body::Pedestrian(i));
            }
        }
        world
            .dynamic_bodies()
            .into_iter()
            .find(|(b, cart)| matches!(b, Body::Cart(_)) && cart.distance_2d(q) < r)
            .map(|(b, _)| b)
    }

    /// Distance from `q` to the nearest blocking thing (static solids, door leaves, people, carts).
    fn clearance(&self, world: &World, q: [Real; 2]) -> Real {
        let statics = world.robot_blocking_solids().map(|(_, s)| s.distance_2d(q));
        let dynamic = world.dynamic_solids().into_iter().map(|s| s.distance_2d(q)).collect::<Vec<_>>();
        statics.chain(dynamic).fold(Real::INFINITY, Real::min)
    }

    /// A legitimate reason to stand: a door within reach that is not fully open, or a person near.
    fn waiting_reason(&self, world: &World, p: [Real; 2]) -> Option<String> {
        let reach = self.params.wait_radius_m as Real;
        let openness = world.door_openness();
        let door_waiting = world.scene().doors.iter().enumerate().any(|(i, d)| {
            openness.get(i).is_some_and(|o| *o < 0.99)
                && (d.spec.at[0] - p[0]).hypot(d.spec.at[1] - p[1]) < reach
        });
        if door_waiting {
            return Some("door".into());
        }
        let person_near = world
            .crowd()
            .pedestrians
            .iter()
            .any(|q| q.active && (q.pos[0] - p[0]).hypot(q.pos[1] - p[1]) < reach);
        person_near.then(|| "person".into())
    }

    /// Where the operator puts the robot: the newest remembered safe pose at least
    /// `reset_back_s` old that is still clear, turned towards the open side; the start otherwise.
    fn reset_pose(&self, world: &World, t: f64) -> [Real; 3] {
        let r = world.config().robot_radius;
        let need = r + self.params.safe_clearance_m as Real;
        let candidate = self
            .safe
            .iter()
            .rev()
            .filter(|(ts, _)| *ts <= t - self.params.reset_back_s)
            .chain(self.safe.iter().rev())
            .map(|(_, pose)| *pose)
            .find(|pose| self.clearance(world, [pose[0], pose[1]]) > need);
        let [x, y, yaw] = candidate.unwrap_or(self.start);
        [x, y, open_heading(world, [x, y], yaw)]
    }
}

/// The heading the operator sets the robot down with: of `yaw` and its turns by ±45°, ±90°,
/// ±135° and 180°, the one with the most free space ahead at chest height (5 m at most), the
/// smaller turn on a tie within 0.25 m. A person putting a robot back turns it to open space,
/// away from what it nearly hit.
fn open_heading(world: &World, p: [Real; 2], yaw: Real) -> Real {
    let origin = Point3::new(p[0], p[1], 1.0);
    let free = |a: Real| {
        let dir = Vector3::new(a.cos(), a.sin(), 0.0);
        world.cast_ray(&origin, &dir, 5.0, false).map_or(5.0, |h| h.distance)
    };
    let offsets = [0.0f32, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0];
    let mut best = (yaw, Real::NEG_INFINITY);
    for off in offsets {
        let a = yaw + off.to_radians();
        let d = free(a);
        if d > best.1 + 0.25 {
            best = (a, d);
        }
    }
    best.0
}
