//! Unitree's deploy loop around the policy: the observation, the 50 Hz policy call and the PD
//! torques at every physics step.

use std::f64::consts::TAU;
use std::sync::Arc;

use egonav_core::VelocityCommand;

use crate::{
    ACTION_SCALE, ANG_VEL_SCALE, COMMAND_LIMIT, COMMAND_SCALE, DECIMATION, DEFAULT_ANGLES, DOF_VEL_SCALE,
    GAIT_PERIOD_S, JOINTS, KD, KP, Observation, PHYSICS_DT, PolicyWeights, RawAction, WalkingPolicy,
};

/// The floating base as the policy sees it (MuJoCo's free joint: `qpos[3..7]`, `qvel[3..6]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseState {
    /// Orientation of the pelvis in the world, unit quaternion (w, x, y, z).
    pub quat_wxyz: [f64; 4],
    /// Angular velocity of the pelvis in its own frame, rad/s.
    pub ang_vel_body: [f64; 3],
}

/// The twelve leg joints, in [`crate::JOINT_NAMES`] order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointState {
    /// Positions, rad.
    pub q: [f64; JOINTS],
    /// Velocities, rad/s.
    pub qd: [f64; JOINTS],
}

/// The unit gravity vector (0, 0, −1) of the world seen in the body frame of orientation `q`
/// (w, x, y, z): Rᵀ (0, 0, −1), Unitree's `get_gravity_orientation`.
pub fn gravity_in_body(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    [2.0 * (w * y - x * z), -2.0 * (y * z + w * x), 1.0 - 2.0 * (w * w + z * z)]
}

/// A command clamped to the range the policy was trained for.
fn clamped(command: VelocityCommand) -> [f64; 3] {
    let c = [f64::from(command.vx), f64::from(command.vy), f64::from(command.wz)];
    std::array::from_fn(
        |k| if c[k].is_finite() { c[k].clamp(-COMMAND_LIMIT[k], COMMAND_LIMIT[k]) } else { 0.0 },
    )
}

/// The policy's observation at time `time_s` since the controller started (the gait clock).
pub fn observation(
    base: &BaseState,
    joints: &JointState,
    command: VelocityCommand,
    last_action: &RawAction,
    time_s: f64,
) -> Observation {
    let mut obs = [0.0f32; crate::OBSERVATION_DIM];
    let gravity = gravity_in_body(base.quat_wxyz);
    let command = clamped(command);
    for k in 0..3 {
        obs[k] = (base.ang_vel_body[k] * ANG_VEL_SCALE) as f32;
        obs[3 + k] = gravity[k] as f32;
        obs[6 + k] = (command[k] * COMMAND_SCALE[k]) as f32;
    }
    for j in 0..JOINTS {
        obs[9 + j] = (joints.q[j] - DEFAULT_ANGLES[j]) as f32;
        obs[21 + j] = (joints.qd[j] * DOF_VEL_SCALE) as f32;
        obs[33 + j] = last_action[j];
    }
    let phase = (time_s % GAIT_PERIOD_S) / GAIT_PERIOD_S;
    obs[45] = (TAU * phase).sin() as f32;
    obs[46] = (TAU * phase).cos() as f32;
    obs
}

/// The walking controller of one robot: call [`WalkController::pd_torques`] before each physics
/// step and [`WalkController::after_physics_step`] after it, as Unitree's deploy loop does (the
/// first policy call comes after ten physics steps; until then the targets are the default pose).
#[derive(Clone, Debug)]
pub struct WalkController {
    policy: WalkingPolicy,
    last_action: RawAction,
    targets: [f64; JOINTS],
    physics_steps: u64,
}

impl WalkController {
    /// A controller at rest, holding the default pose.
    pub fn new(weights: Arc<PolicyWeights>) -> Self {
        Self {
            policy: WalkingPolicy::new(weights),
            last_action: [0.0; JOINTS],
            targets: DEFAULT_ANGLES,
            physics_steps: 0,
        }
    }

    /// Back to the start: zero state, default targets, gait clock at 0.
    pub fn reset(&mut self) {
        self.policy.reset();
        self.last_action = [0.0; JOINTS];
        self.targets = DEFAULT_ANGLES;
        self.physics_steps = 0;
    }

    /// Joint torques for the next physics step: kp (target − q) − kd q̇, N·m.
    pub fn pd_torques(&self, joints: &JointState) -> [f64; JOINTS] {
        std::array::from_fn(|j| KP[j] * (self.targets[j] - joints.q[j]) - KD[j] * joints.qd[j])
    }

    /// After a physics step, with the state it left: every [`DECIMATION`]th step the policy runs
    /// on the command (clamped to its range) and the new targets hold until the next call. Returns
    /// the raw action when the policy ran.
    pub fn after_physics_step(
        &mut self,
        base: &BaseState,
        joints: &JointState,
        command: VelocityCommand,
    ) -> Option<RawAction> {
        self.physics_steps += 1;
        if !self.physics_steps.is_multiple_of(DECIMATION) {
            return None;
        }
        let time_s = self.physics_steps as f64 * PHYSICS_DT;
        let obs = observation(base, joints, command, &self.last_action, time_s);
        let action = self.policy.act(&obs);
        self.last_action = action;
        self.targets = std::array::from_fn(|j| f64::from(action[j]) * ACTION_SCALE + DEFAULT_ANGLES[j]);
        Some(action)
    }

    /// The joint targets now held, rad.
    pub fn targets(&self) -> &[f64; JOINTS] {
        &self.targets
    }

    /// The policy and its recurrent state.
    pub fn policy(&self) -> &WalkingPolicy {
        &self.policy
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests may panic")]

    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn gravity_points_down_upright_and_forward_when_pitched_nose_down() {
        assert!(close(gravity_in_body([1.0, 0.0, 0.0, 0.0]), [0.0, 0.0, -1.0]));
        // Yaw does not change where gravity points in the body.
        let (s, c) = (0.7f64.sin(), 0.7f64.cos());
        assert!(close(gravity_in_body([c, 0.0, 0.0, s]), [0.0, 0.0, -1.0]));
        // Pitched 90° nose down (about +y): the world's down is the body's +x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(close(gravity_in_body([h, 0.0, h, 0.0]), [1.0, 0.0, 0.0]));
        // Rolled 90° about +x (left side up): down is the body's −y, its right side.
        assert!(close(gravity_in_body([h, h, 0.0, 0.0]), [0.0, -1.0, 0.0]));
    }

    #[test]
    fn pd_torques_by_hand_and_the_default_pose_holds_still() {
        let weights = Arc::new(PolicyWeights::shipped().unwrap());
        let controller = WalkController::new(weights);
        let rest = JointState { q: DEFAULT_ANGLES, qd: [0.0; JOINTS] };
        assert_eq!(controller.pd_torques(&rest), [0.0; JOINTS]);
        let mut bent = rest;
        bent.q[3] += 0.1; // left knee 0.1 rad past its target
        bent.qd[4] = 2.0; // left ankle pitch moving at 2 rad/s
        let tau = controller.pd_torques(&bent);
        assert!((tau[3] - (-150.0 * 0.1)).abs() < 1e-9);
        assert!((tau[4] - (-2.0 * 2.0)).abs() < 1e-12);
    }

    #[test]
    fn the_policy_runs_every_tenth_physics_step_and_commands_are_clamped() {
        let weights = Arc::new(PolicyWeights::shipped().unwrap());
        let mut controller = WalkController::new(weights);
        let base = BaseState { quat_wxyz: [1.0, 0.0, 0.0, 0.0], ang_vel_body: [0.0; 3] };
        let joints = JointState { q: DEFAULT_ANGLES, qd: [0.0; JOINTS] };
        let fast = VelocityCommand::new(3.0, -2.0, f32::NAN);
        for step in 1..=30u64 {
            let ran = controller.after_physics_step(&base, &joints, fast).is_some();
            assert_eq!(ran, step % 10 == 0, "step {step}");
        }
        let obs = observation(&base, &joints, fast, &[0.0; JOINTS], 0.2);
        assert_eq!(&obs[6..9], &[2.0, -2.0, 0.0]);
        // Phase 0.25 of the 0.8 s gait at 0.2 s.
        assert!((obs[45] - 1.0).abs() < 1e-6 && obs[46].abs() < 1e-6);
        assert_ne!(*controller.targets(), DEFAULT_ANGLES);
        controller.reset();
        assert_eq!(*controller.targets(), DEFAULT_ANGLES);
    }
}
