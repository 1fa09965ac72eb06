//! The EgoNav loop: frames and poses in, velocity commands out, against any [`Robot`] and
//! [`Clock`] — the real G1 or the bench.
//!
//! One [`Stack::tick`] ingests what the robot sensed (frames into the frame buffer, poses into the
//! history), delivers a prediction whose (modelled or measured) latency has elapsed to the
//! receding-horizon controller, starts the next prediction when none is in flight (VM at the
//! present, obstacle index, 5 s of past trajectory, the latest frame → a [`Predictor`]), and
//! returns the command to send, or a safe stop and why ([`StopCause`]): on stale frames or poses,
//! an odometry jump, a stale plan, a refused batch or a failed prediction, each on the tick it
//! arises. [`run`] drives ticks at the control rate until a deadline.
//!
//! Where the predictor runs is the stack's [`Execution`]: inside the tick in lockstep (the bench,
//! whose clock stands still meanwhile), or on a worker thread while the loop keeps commanding at
//! the control rate (the robot, [`Stack::concurrent`]).
//!
//! When a plan becomes available is decided by a [`PlanTiming`]: a [`LatencyModel`] (fixed, seeded
//! distribution, or replayed timings, so bench results do not depend on the machine), or the
//! measured compute time (budgeted mode, and the real robot).
//!
//! Architecture invariant: nothing here knows the bench exists; no rapier, no rerun, no I/O.
//! API boundary: the public types are plain data.

#![forbid(unsafe_code)]

mod predictor;
mod robot;
mod runner;
mod stack;
mod timing;

pub use self::predictor::{ConstantVelocity, PredictionInput, Predictor, PredictorError, PredictorKind};
pub use self::robot::{Clock, Robot, RobotError, SensorEvent};
pub use self::runner::{Execution, JobTimes, PREDICTION_NICE_INCREMENT};
pub use self::stack::{
    DeliveredBatch, KEYFRAME_TRAVEL_M, KEYFRAME_TURN_RAD, KeyframeChoice, MAX_BUFFER_CAPACITY,
    POSE_JUMP_MARGIN_M, POSE_JUMP_MARGIN_RAD, Stack, StackConfig, StackError, StopCause, Tick,
    depth_coverage, free_space_carving, keyframe_policy, run,
};
pub use self::timing::{LatencyModel, PlanTiming};
