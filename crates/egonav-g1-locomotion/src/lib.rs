//! Unitree's G1 walking policy in plain Rust: the velocity-tracking controller a physically
//! simulated G1 walks with, the way the real robot's own locomotion service walks it.
//!
//! The policy is Unitree's pre-trained `motion.pt` from `unitree_rl_gym` (BSD-3-Clause; its
//! parameters ship as `robots/g1/locomotion/motion.safetensors` with Unitree's licence beside
//! them). Its facts, read from the TorchScript module and Unitree's MuJoCo deploy settings:
//!
//! - [`WalkingPolicy`]: observation (47) → LSTM (hidden 64, one layer, PyTorch's gate order
//!   i, f, g, o, both biases) → Linear (64 → 32) → ELU → Linear (32 → 12). The LSTM state is
//!   carried from call to call and zeroed at a reset.
//! - [`Observation`]: body angular velocity × 0.25, gravity in the body frame, the command ×
//!   (2, 2, 0.25), joint positions less the default pose, joint velocities × 0.05, the previous
//!   raw action, and the sine and cosine of the gait phase (period 0.8 s).
//! - [`WalkController`]: Unitree's deploy loop: PD torques `kp (target − q) − kd q̇` at every
//!   2 ms physics step, the policy every tenth step (50 Hz), target = action × 0.25 + default.
//!
//! Twelve joints, legs only, left leg then right, each hip pitch, hip roll, hip yaw, knee, ankle
//! pitch, ankle roll ([`JOINT_NAMES`]); the upper body is rigid in the model the policy was trained
//! on. Commands are clamped to the range it was trained for ([`COMMAND_LIMIT`]).
//!
//! Invariant: no physics engine and no I/O but reading the weights file: the caller steps its
//! world and hands the state in; the same weights and states give the same torques, bit for bit.

#![forbid(unsafe_code)]

mod controller;
mod policy;
mod weights;

pub use controller::{BaseState, JointState, WalkController, gravity_in_body, observation};
pub use policy::{LstmState, Observation, RawAction, WalkingPolicy};
pub use weights::{PolicyWeights, WeightsError};

/// Joints the policy drives, in its order.
pub const JOINTS: usize = 12;
/// Observation width.
pub const OBSERVATION_DIM: usize = 47;
/// LSTM hidden width.
pub const HIDDEN_DIM: usize = 64;
/// Width of the actor's hidden layer.
pub const ACTOR_HIDDEN_DIM: usize = 32;

/// The joints, in the policy's order (the names of Unitree's G1 description).
pub const JOINT_NAMES: [&str; JOINTS] = [
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
];

/// The standing pose the actions are offsets from, rad.
pub const DEFAULT_ANGLES: [f64; JOINTS] = [-0.1, 0.0, 0.0, 0.3, -0.2, 0.0, -0.1, 0.0, 0.0, 0.3, -0.2, 0.0];
/// Proportional gains, N·m/rad.
pub const KP: [f64; JOINTS] =
    [100.0, 100.0, 100.0, 150.0, 40.0, 40.0, 100.0, 100.0, 100.0, 150.0, 40.0, 40.0];
/// Derivative gains, N·m·s/rad.
pub const KD: [f64; JOINTS] = [2.0, 2.0, 2.0, 4.0, 2.0, 2.0, 2.0, 2.0, 2.0, 4.0, 2.0, 2.0];

/// Physics step of Unitree's deploy loop, s.
pub const PHYSICS_DT: f64 = 0.002;
/// Physics steps per policy call.
pub const DECIMATION: u64 = 10;
/// Time between policy calls, s (50 Hz).
pub const POLICY_DT: f64 = PHYSICS_DT * DECIMATION as f64;
/// Period of the gait phase clock, s.
pub const GAIT_PERIOD_S: f64 = 0.8;

/// Scale from raw action to joint offset, rad.
pub const ACTION_SCALE: f64 = 0.25;
/// Scale of the body angular velocity in the observation.
pub const ANG_VEL_SCALE: f64 = 0.25;
/// Scale of the joint velocities in the observation.
pub const DOF_VEL_SCALE: f64 = 0.05;
/// Scale of (vx, vy, wz) in the observation.
pub const COMMAND_SCALE: [f64; 3] = [2.0, 2.0, 0.25];
/// The policy was trained for |vx|, |vy| ≤ 1 m/s and |wz| ≤ 1 rad/s; commands are clamped there.
pub const COMMAND_LIMIT: [f64; 3] = [1.0, 1.0, 1.0];
