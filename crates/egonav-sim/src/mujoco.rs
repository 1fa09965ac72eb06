//! The robot's body in MuJoCo (`WorldConfig::backend = RobotBackend::Mujoco`): the scene's solids
//! the robot collides with become MuJoCo's static solids, doors, carts and people its mocap
//! movers, moved each step to where the rapier world has them; the G1 walks in it with Unitree's
//! policy (`egonav-mujoco`). One source of truth for the geometry: the same `Solid`s feed
//! rapier's colliders, the renderer, the operator and MuJoCo.

use std::collections::VecDeque;
use std::sync::Arc;

use egonav_core::VelocityCommand;
use egonav_core::math::{Isometry3, Real, Translation3, UnitQuaternion, wrap_angle};
use egonav_g1_locomotion::{GAIT_PERIOD_S, JOINT_NAMES, PolicyWeights};
use egonav_mujoco::{G1_BODIES, HeadingLoop, MujocoG1, RobotMjcf, Shape, WorldSolid, WorldSpec};
use egonav_robot::JointPositions;

use crate::geometry::{ShapeKind, Solid};
use crate::world::Body;

/// The name of `body`'s geom in the MuJoCo model: `static-3`, `door-0`, `pedestrian-2`, `cart-1`.
pub(crate) fn geom_name(body: Body) -> String {
    match body {
        Body::Static(i) => format!("static-{i}"),
        Body::Door(i) => format!("door-{i}"),
        Body::Pedestrian(i) => format!("pedestrian-{i}"),
        Body::Cart(i) => format!("cart-{i}"),
    }
}

/// The body a geom name of [`geom_name`] stands for.
pub(crate) fn body_of(name: &str) -> Option<Body> {
    let (kind, index) = name.split_once('-')?;
    let i = index.parse().ok()?;
    match kind {
        "static" => Some(Body::Static(i)),
        "door" => Some(Body::Door(i)),
        "pedestrian" => Some(Body::Pedestrian(i)),
        "cart" => Some(Body::Cart(i)),
        _ => None,
    }
}

/// A solid's centre and yaw in MuJoCo's f64.
fn solid_pose(s: &Solid) -> ([f64; 3], f64) {
    ([f64::from(s.center.x), f64::from(s.center.y), f64::from(s.center.z)], f64::from(s.yaw))
}

fn world_solid(body: Body, s: &Solid) -> WorldSolid {
    let shape = match s.shape {
        ShapeKind::Box { half } => {
            Shape::Box { half_extents: [f64::from(half.x), f64::from(half.y), f64::from(half.z)] }
        }
        ShapeKind::Cylinder { radius, half_height } => {
            Shape::Cylinder { radius: f64::from(radius), half_height: f64::from(half_height) }
        }
    };
    let (centre, yaw) = solid_pose(s);
    WorldSolid { name: geom_name(body), shape, centre, yaw }
}

/// Where a mover is now: a solid, or a person's capsule (centre), or nowhere (a person not yet
/// in, or gone: parked far below the floor).
pub(crate) enum MoverPlace {
    /// A door leaf or a cart.
    Solid(Solid),
    /// A person's capsule centre (x, y, z).
    Person([Real; 3]),
}

/// Far below the floor: where people who are not in the world wait.
pub(crate) const PARKED_Z: Real = -100.0;

/// People a running world can add (`World::add_pedestrian`: someone stepping out, on the bench):
/// MuJoCo's model is compiled once, so their capsules wait parked from the start. A person
/// beyond these walks in the rapier world and the renderer, but the MuJoCo body does not feel
/// them (said once in the log).
pub(crate) const SPARE_PEOPLE: usize = 8;

/// The MuJoCo G1 and how many movers it has.
pub(crate) struct MujocoBody {
    g1: MujocoG1,
    movers: usize,
    warned_full: bool,
    /// `(t, x, y, yaw)` of the pelvis after each step over the last gait period, oldest first
    /// (emptied when the robot is put back).
    recent: VecDeque<[f64; 4]>,
}

impl std::fmt::Debug for MujocoBody {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MujocoBody").field("g1", &self.g1).field("movers", &self.movers).finish()
    }
}

impl MujocoBody {
    /// The G1 standing at `start` among `statics` (the solids the robot collides with, by their
    /// index in the scene) and `movers` (each body with its place now, people last), with
    /// [`SPARE_PEOPLE`] more people parked; people are capsules of `person_radius` and
    /// `person_height`. With `heading_loop` the locomotion service holds the commanded heading
    /// ([`HeadingLoop`]'s defaults).
    pub(crate) fn new(
        statics: impl Iterator<Item = (usize, Solid)>,
        movers: Vec<(Body, MoverPlace)>,
        person_radius: Real,
        person_height: Real,
        start: [Real; 3],
        heading_loop: bool,
    ) -> crate::Result<Self> {
        let statics = statics.map(|(i, s)| world_solid(Body::Static(i), &s)).collect();
        let capsule = Shape::Capsule {
            radius: f64::from(person_radius),
            half_length: f64::from((person_height / 2.0 - person_radius).max(0.01)),
        };
        let person = |body: Body, centre: [Real; 3]| WorldSolid {
            name: geom_name(body),
            shape: capsule,
            centre: centre.map(f64::from),
            yaw: 0.0,
        };
        let mut mover_solids: Vec<WorldSolid> = movers
            .iter()
            .map(|(body, place)| match place {
                MoverPlace::Solid(s) => world_solid(*body, s),
                MoverPlace::Person(c) => person(*body, *c),
            })
            .collect();
        let people = movers.iter().filter(|(b, _)| matches!(b, Body::Pedestrian(_))).count();
        for k in 0..SPARE_PEOPLE {
            mover_solids.push(person(Body::Pedestrian(people + k), [0.0, 0.0, PARKED_Z]));
        }
        let count = mover_solids.len();
        let spec = WorldSpec { statics, movers: mover_solids };
        let weights = Arc::new(PolicyWeights::shipped()?);
        let mut g1 = MujocoG1::new(&RobotMjcf::shipped()?, &spec, weights, start.map(f64::from))?;
        g1.set_heading_loop(heading_loop.then(HeadingLoop::default));
        Ok(Self { g1, movers: count, warned_full: false, recent: VecDeque::new() })
    }

    /// Moves the movers to their places now (in the order given at [`MujocoBody::new`], people
    /// added since taking the spare slots).
    pub(crate) fn place_movers(&mut self, places: impl Iterator<Item = MoverPlace>) {
        for (i, place) in places.enumerate() {
            if i >= self.movers {
                if !self.warned_full {
                    tracing::warn!(
                        spare = SPARE_PEOPLE,
                        "more people added than the MuJoCo world has spare: the robot's body does not feel the rest"
                    );
                    self.warned_full = true;
                }
                break;
            }
            let (centre, yaw) = match place {
                MoverPlace::Solid(s) => solid_pose(&s),
                MoverPlace::Person(c) => (c.map(f64::from), 0.0),
            };
            self.g1.set_mover(i, centre, yaw);
        }
    }

    /// Walks for `dt` under `cmd`; returns the bodies the robot touched (not the floor under its
    /// feet), each once, with the robot's link that touched it first, in the order first touched
    /// (the world sorts them as it sorts the kinematic body's).
    pub(crate) fn step(&mut self, cmd: VelocityCommand, dt: Real) -> Vec<(Body, Option<&'static str>)> {
        self.g1.set_command(cmd);
        let steps = (f64::from(dt) / egonav_mujoco::world::TIMESTEP_S).round() as u32;
        let mut touched: Vec<(Body, Option<&'static str>)> = Vec::new();
        for _ in 0..steps {
            self.g1.step();
            for c in self.g1.contacts() {
                let Some(body) = body_of(&c.other) else { continue };
                if touched.iter().all(|(b, _)| *b != body) {
                    touched.push((body, G1_BODIES.iter().copied().find(|l| *l == c.robot_body)));
                }
            }
        }
        let [x, y, yaw] = self.g1.planar_pose();
        self.recent.push_back([self.g1.time(), x, y, yaw]);
        while self.recent.front().is_some_and(|p| self.g1.time() - p[0] > GAIT_PERIOD_S + 1e-9) {
            self.recent.pop_front();
        }
        touched
    }

    /// Puts the robot back standing at `(x, y, yaw)`.
    pub(crate) fn reset_standing(&mut self, pose: [Real; 3]) {
        self.g1.reset_standing(pose.map(f64::from));
        self.recent.clear();
    }

    /// `(x, y, yaw)` of the pelvis.
    pub(crate) fn planar(&self) -> [Real; 3] {
        self.g1.planar_pose().map(|v| v as Real)
    }

    /// Heading-frame velocity `(vx, vy, wz)`.
    pub(crate) fn velocity(&self) -> [Real; 3] {
        self.g1.heading_velocity().map(|v| v as Real)
    }

    /// The walking velocity: the pelvis's displacement over the last gait period (0.8 s; less
    /// since the robot was put back) per second, in the heading frame now `(vx, vy, wz)`. A
    /// legged body's pelvis sways from step to step (standing, Unitree's policy steps in place and
    /// its pelvis peaks at 0.15 m/s while going nowhere): a whole gait period's mean holds the
    /// walk and not the sway.
    pub(crate) fn walking_velocity(&self) -> [Real; 3] {
        let (Some(a), Some(b)) = (self.recent.front(), self.recent.back()) else { return [0.0; 3] };
        let span = b[0] - a[0];
        if span <= 0.0 {
            return [0.0; 3];
        }
        let (vx, vy) = ((b[1] - a[1]) / span, (b[2] - a[2]) / span);
        let turned = wrap_angle((b[3] - a[3]) as Real);
        let (s, c) = b[3].sin_cos();
        [(c * vx + s * vy) as Real, (-s * vx + c * vy) as Real, turned / span as Real]
    }

    /// `world_from_pelvis`, as MuJoCo has it (the real step's bob, sway and tilt).
    pub(crate) fn pelvis_pose(&self) -> Isometry3 {
        let (p, [w, x, y, z]) = self.g1.pelvis_pose();
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            w as Real, x as Real, y as Real, z as Real,
        ));
        Isometry3::from_parts(Translation3::new(p[0] as Real, p[1] as Real, p[2] as Real), q)
    }

    /// The leg joints as MuJoCo has them, by the URDF's joint names (the upper body at zero).
    pub(crate) fn joint_positions(&self) -> JointPositions {
        let q = self.g1.joint_positions();
        JOINT_NAMES.iter().zip(q).map(|(n, v)| ((*n).to_string(), v as Real)).collect()
    }

    /// Whether the robot is down.
    pub(crate) fn fallen(&self) -> bool {
        self.g1.fall().is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geom_names_round_trip() {
        for body in [Body::Static(12), Body::Door(0), Body::Pedestrian(3), Body::Cart(1)] {
            assert_eq!(body_of(&geom_name(body)), Some(body));
        }
        assert_eq!(body_of("floor"), None);
        assert_eq!(body_of("wall-x"), None);
    }
}
