//! The simulated G1: a MuJoCo model and data, walked by Unitree's policy at the command the
//! stack sends, as the real robot's locomotion service walks it.

use std::sync::Arc;

use egonav_core::VelocityCommand;
use egonav_g1_locomotion::{BaseState, JOINT_NAMES, JOINTS, JointState, PolicyWeights, WalkController};
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};

use crate::MujocoError;
use crate::heading::{HeadingHold, HeadingLoop};
use crate::world::{FLOOR, RobotMjcf, TIMESTEP_S, WorldSpec, world_mjcf, yaw_quat};

/// The pelvis below this height is a fall, m (standing 0.79 m; walking, Unitree's policy keeps it
/// above 0.74 m).
pub const FALL_HEIGHT_M: f64 = 0.5;
/// The pelvis tilted more than this from upright is a fall, rad (walking stays within about 5°).
pub const FALL_TILT_RAD: f64 = 0.8;

/// The body the policy's floating base is.
pub const PELVIS: &str = "pelvis";
/// The bodies whose geoms are the feet: their contacts with the floor are walking, not contacts.
pub const FEET: [&str; 2] = ["left_ankle_roll_link", "right_ankle_roll_link"];

/// The G1's bodies (links) in the bench's MJCF and Unitree's: the pelvis (with the rigid upper
/// body) and the twelve leg links.
pub const G1_BODIES: [&str; 13] = [
    "pelvis",
    "left_hip_pitch_link",
    "left_hip_roll_link",
    "left_hip_yaw_link",
    "left_knee_link",
    "left_ankle_pitch_link",
    "left_ankle_roll_link",
    "right_hip_pitch_link",
    "right_hip_roll_link",
    "right_hip_yaw_link",
    "right_knee_link",
    "right_ankle_pitch_link",
    "right_ankle_roll_link",
];

/// A contact of the robot with something other than the floor under its feet.
#[derive(Clone, Debug, PartialEq)]
pub struct Contact {
    /// The robot's body (link) that touched.
    pub robot_body: String,
    /// The geom it touched (a scene box, a mover, or the floor under another link than a foot).
    pub other: String,
    /// Normal force, N.
    pub normal_force_n: f64,
}

/// Why the robot is down.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fall {
    /// The pelvis is below [`FALL_HEIGHT_M`]; the height, m.
    Low(f64),
    /// The pelvis tilts more than [`FALL_TILT_RAD`]; the tilt, rad.
    Tilted(f64),
}

impl Fall {
    /// A fall, if the pelvis at `height` (m) with orientation `quat` (w, x, y, z) is down.
    pub fn of(height: f64, quat: [f64; 4]) -> Option<Self> {
        let g = egonav_g1_locomotion::gravity_in_body(quat);
        let tilt = (-g[2]).clamp(-1.0, 1.0).acos();
        if height < FALL_HEIGHT_M {
            Some(Self::Low(height))
        } else if tilt > FALL_TILT_RAD {
            Some(Self::Tilted(tilt))
        } else {
            None
        }
    }
}

struct Addresses {
    qpos: [usize; JOINTS],
    dof: [usize; JOINTS],
    actuator: [usize; JOINTS],
    pelvis: usize,
    pelvis_root: i32,
    feet: [usize; 2],
    floor: usize,
    movers: Vec<usize>,
}

/// The G1 in a MuJoCo world.
pub struct MujocoG1 {
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    at: Addresses,
    controller: WalkController,
    command: VelocityCommand,
    heading: Option<HeadingHold>,
}

impl std::fmt::Debug for MujocoG1 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MujocoG1").field("time", &self.data.time()).field("command", &self.command).finish()
    }
}

fn lookup(
    model: &MjModel,
    kind: MjtObjBase,
    what: &str,
    name: &str,
    robot: &RobotMjcf,
) -> Result<usize, MujocoError> {
    model.name_to_id(kind, name).ok_or_else(|| MujocoError::Mjcf {
        path: robot.origin().to_path_buf(),
        reason: format!("no {what} named {name:?}"),
    })
}

fn yaw_of(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

impl MujocoG1 {
    /// The robot standing at `start` (x, y, m; yaw, rad) in a world of `world`'s static solids and movers.
    pub fn new(
        robot: &RobotMjcf,
        world: &WorldSpec,
        weights: Arc<PolicyWeights>,
        start: [f64; 3],
    ) -> Result<Self, MujocoError> {
        let xml = world_mjcf(robot, world)?;
        let model = MjModel::from_xml_string(&xml).map_err(|e| MujocoError::Mjcf {
            path: robot.origin().to_path_buf(),
            reason: format!("MuJoCo refused the world: {e}"),
        })?;
        let mut joints = (Vec::new(), Vec::new(), Vec::new());
        for name in JOINT_NAMES {
            let j = lookup(&model, MjtObjBase::mjOBJ_JOINT, "joint", name, robot)?;
            joints.0.push(model.jnt_qposadr()[j] as usize);
            joints.1.push(model.jnt_dofadr()[j] as usize);
            joints.2.push(lookup(&model, MjtObjBase::mjOBJ_ACTUATOR, "actuator", name, robot)?);
        }
        let pelvis = lookup(&model, MjtObjBase::mjOBJ_BODY, "body", PELVIS, robot)?;
        let feet = [
            lookup(&model, MjtObjBase::mjOBJ_BODY, "body", FEET[0], robot)?,
            lookup(&model, MjtObjBase::mjOBJ_BODY, "body", FEET[1], robot)?,
        ];
        let floor = lookup(&model, MjtObjBase::mjOBJ_GEOM, "geom", FLOOR, robot)?;
        let mut movers = Vec::with_capacity(world.movers.len());
        for m in &world.movers {
            let body = lookup(&model, MjtObjBase::mjOBJ_BODY, "body", &m.name, robot)?;
            movers.push(model.body_mocapid()[body] as usize);
        }
        let to_array = |v: Vec<usize>| -> [usize; JOINTS] { std::array::from_fn(|k| v[k]) };
        let at = Addresses {
            qpos: to_array(joints.0),
            dof: to_array(joints.1),
            actuator: to_array(joints.2),
            pelvis,
            pelvis_root: model.body_rootid()[pelvis],
            feet,
            floor,
            movers,
        };
        let model = Arc::new(model);
        let data = MjData::new(Arc::clone(&model));
        let mut g1 = Self {
            model,
            data,
            at,
            controller: WalkController::new(weights),
            command: VelocityCommand::STOP,
            heading: None,
        };
        g1.reset_standing(start);
        Ok(g1)
    }

    /// Puts the robot back standing at `pose` (x, y, m; yaw, rad), as Unitree's deploy loop
    /// starts it (joints at zero, the policy's state zeroed, the gait clock at 0), movers where
    /// they are, the simulation clock running on.
    pub fn reset_standing(&mut self, pose: [f64; 3]) {
        let time = self.data.time();
        let movers: Vec<([f64; 3], [f64; 4])> =
            self.at.movers.iter().map(|&m| (self.data.mocap_pos()[m], self.data.mocap_quat()[m])).collect();
        self.data.reset();
        for (&m, (pos, quat)) in self.at.movers.iter().zip(movers) {
            self.data.mocap_pos_mut()[m] = pos;
            self.data.mocap_quat_mut()[m] = quat;
        }
        let [x, y, yaw] = pose;
        let qpos = self.data.qpos_mut();
        qpos[0] = x;
        qpos[1] = y;
        qpos[3..7].copy_from_slice(&yaw_quat(yaw));
        self.data.set_time(time);
        self.data.forward();
        self.controller.reset();
        if let Some(h) = &mut self.heading {
            h.reset(yaw);
        }
    }

    /// Puts the locomotion service's outer heading loop between the command and the policy
    /// ([`HeadingLoop`]), holding the heading the robot has now; `None` (as made): the policy
    /// follows the command open loop, as Unitree's deploy script runs it.
    pub fn set_heading_loop(&mut self, heading_loop: Option<HeadingLoop>) {
        let yaw = self.planar_pose()[2];
        self.heading = heading_loop.map(|settings| HeadingHold::new(settings, yaw));
    }

    /// The velocity command the policy follows from now on (clamped to its trained range).
    pub fn set_command(&mut self, command: VelocityCommand) {
        self.command = command;
    }

    /// One physics step of [`TIMESTEP_S`]: PD torques, MuJoCo's step, the heading loop if set, and
    /// every tenth step the policy.
    pub fn step(&mut self) {
        let tau = self.controller.pd_torques(&self.joints());
        let ctrl = self.data.ctrl_mut();
        for (j, &a) in self.at.actuator.iter().enumerate() {
            ctrl[a] = tau[j];
        }
        self.data.step();
        let (base, joints) = (self.base(), self.joints());
        let command = match &mut self.heading {
            Some(h) => {
                let wz = h.rate(f64::from(self.command.wz), yaw_of(base.quat_wxyz), TIMESTEP_S);
                VelocityCommand::new(self.command.vx, self.command.vy, wz as f32)
            }
            None => self.command,
        };
        self.controller.after_physics_step(&base, &joints, command);
    }

    /// Physics steps covering `seconds` (rounded to whole steps).
    pub fn advance(&mut self, seconds: f64) {
        let steps = (seconds / TIMESTEP_S).round().max(0.0) as u64;
        for _ in 0..steps {
            self.step();
        }
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    fn joints(&self) -> JointState {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        JointState {
            q: std::array::from_fn(|j| qpos[self.at.qpos[j]]),
            qd: std::array::from_fn(|j| qvel[self.at.dof[j]]),
        }
    }

    fn base(&self) -> BaseState {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        BaseState {
            quat_wxyz: [qpos[3], qpos[4], qpos[5], qpos[6]],
            ang_vel_body: [qvel[3], qvel[4], qvel[5]],
        }
    }

    /// The pelvis: position, m, and orientation (w, x, y, z) in the world.
    pub fn pelvis_pose(&self) -> ([f64; 3], [f64; 4]) {
        (self.data.xpos()[self.at.pelvis], self.data.xquat()[self.at.pelvis])
    }

    /// A body's position and orientation (w, x, y, z) in the world, by name.
    pub fn body_pose(&self, name: &str) -> Option<([f64; 3], [f64; 4])> {
        let id = self.model.name_to_id(MjtObjBase::mjOBJ_BODY, name)?;
        Some((self.data.xpos()[id], self.data.xquat()[id]))
    }

    /// The leg joints' positions, rad, in `egonav_g1_locomotion::JOINT_NAMES` order.
    pub fn joint_positions(&self) -> [f64; JOINTS] {
        self.joints().q
    }

    /// The pelvis's heading: x, y, m, and yaw, rad.
    pub fn planar_pose(&self) -> [f64; 3] {
        let (p, q) = self.pelvis_pose();
        [p[0], p[1], yaw_of(q)]
    }

    /// Velocity in the heading frame: forward and leftward, m/s, and yaw rate, rad/s.
    pub fn heading_velocity(&self) -> [f64; 3] {
        let qvel = self.data.qvel();
        let (_, q) = self.pelvis_pose();
        let (s, c) = yaw_of(q).sin_cos();
        // The free joint's angular velocity is in the body frame: its world z is R·ω's z.
        let [w, x, y, z] = q;
        let r20 = 2.0 * (x * z - w * y);
        let r21 = 2.0 * (y * z + w * x);
        let r22 = 1.0 - 2.0 * (x * x + y * y);
        let wz = r20 * qvel[3] + r21 * qvel[4] + r22 * qvel[5];
        [c * qvel[0] + s * qvel[1], -s * qvel[0] + c * qvel[1], wz]
    }

    /// Whether the robot is down, and why.
    pub fn fall(&self) -> Option<Fall> {
        let (p, q) = self.pelvis_pose();
        Fall::of(p[2], q)
    }

    /// The robot's contacts now with anything but the floor under its feet.
    pub fn contacts(&self) -> Vec<Contact> {
        let bodies = self.model.geom_bodyid();
        let roots = self.model.body_rootid();
        let mut out = Vec::new();
        for (i, c) in self.data.contact().iter().enumerate() {
            let [g1, g2] = [c.geom[0] as usize, c.geom[1] as usize];
            let is_robot = |g: usize| roots[bodies[g] as usize] == self.at.pelvis_root;
            let (robot, other) = match (is_robot(g1), is_robot(g2)) {
                (true, false) => (g1, g2),
                (false, true) => (g2, g1),
                _ => continue,
            };
            let robot_body = bodies[robot] as usize;
            if other == self.at.floor && self.at.feet.contains(&robot_body) {
                continue;
            }
            let name = |kind, id| self.model.id_to_name(kind, id).unwrap_or("?").to_string();
            out.push(Contact {
                robot_body: name(MjtObjBase::mjOBJ_BODY, robot_body),
                other: name(MjtObjBase::mjOBJ_GEOM, other),
                normal_force_n: self.data.contact_force(i)[0],
            });
        }
        out
    }

    /// Moves a mover (by its index in the world's list) to `centre`, m, turned by `yaw`, rad;
    /// MuJoCo moves mocap bodies at the next step.
    pub fn set_mover(&mut self, index: usize, centre: [f64; 3], yaw: f64) {
        let m = self.at.movers[index];
        self.data.mocap_pos_mut()[m] = centre;
        self.data.mocap_quat_mut()[m] = yaw_quat(yaw);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fall_is_a_low_or_tilted_pelvis() {
        let upright = [1.0, 0.0, 0.0, 0.0];
        assert_eq!(Fall::of(0.79, upright), None);
        assert_eq!(Fall::of(0.3, upright), Some(Fall::Low(0.3)));
        // Yawed: still upright.
        assert_eq!(Fall::of(0.79, [0.0, 0.0, 0.0, 1.0]), None);
        // Pitched 30° (0.52 rad): still walking; 60°: down.
        let pitched = |a: f64| [(a / 2.0).cos(), 0.0, (a / 2.0).sin(), 0.0];
        assert_eq!(Fall::of(0.79, pitched(0.52)), None);
        let Some(Fall::Tilted(t)) = Fall::of(0.79, pitched(1.05)) else { panic!("not a fall") };
        assert!((t - 1.05).abs() < 1e-9);
    }
}
