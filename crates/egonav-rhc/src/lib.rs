//! The receding-horizon controller (RHC) of EgoNav's deployment (paper §III-D): from a batch of
//! predicted futures to velocity commands.
//!
//! Per prediction batch ([`RecedingHorizonController::on_prediction`]; steps 1 and 2 need no
//! controller state and are also a function of their own, [`assess`], which the stack runs on its
//! prediction thread so that the control loop's tick stays short):
//! 1. drop candidates that collide with the VM point cloud ([`egonav_vm::ObstacleIndex`]) within
//!    the collision horizon (their first 3 s; the paper's whole 5 s in [`RhcParams::paper`]);
//! 2. cluster the rest by k-means (k = 3) on their positions at the 2 s horizon ([`kmeans`]);
//! 3. score each cluster: popularity (its share of the kept candidates) minus the momentum weight
//!    times the distance of its centre to the previously chosen intention point;
//! 4. take the best cluster's medoid, discard the initial segment the system latency already ate
//!    (latency estimated online, [`LatencyEstimator`]) and blend it in over the previous plan.
//!
//! Between batches, [`RecedingHorizonController::command`] follows the blended plan with a
//! pursuit-style path follower within the robot's limits ([`FollowerParams`]); with the
//! [`guard`] on ([`GuardParams`]), each command is checked against the newest obstacle index
//! before it goes out.
//!
//! When nothing is collision-free, the prediction is not finite, or no plan covers the present,
//! the controller answers with a [`StopReason`] and the caller commands a safe stop; it resumes
//! by itself with the next good batch.
//!
//! Like rapier's `control`, this crate is a pure function of [`RhcParams`], its state and its
//! inputs: no clock (times are arguments), no globals, no I/O.
//!
//! Invariant: depends on `egonav-core`, and on `egonav-vm` for the obstacle index only.

#![forbid(unsafe_code)]

mod cluster;
mod controller;
mod follower;
mod guard;
mod latency;
mod params;
mod plan;

pub use self::cluster::{Clustering, kmeans};
pub use self::controller::{
    Assessment, CLUSTER_SWITCH_M, ClusterScore, PredictionBatch, RecedingHorizonController, Selection,
    StopReason, assess, open_bearing,
};
pub use self::follower::follow;
pub use self::guard::{Guarded, guard};
pub use self::latency::LatencyEstimator;
pub use self::params::{FollowerParams, GuardParams, LatencyParams, RecoveryParams, RhcParams};
pub use self::plan::{Plan, PlanPoint};

/// An invalid parameter.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("invalid RHC parameter {field} = {value}: {reason}")]
pub struct ParamError {
    /// The field, dotted.
    pub field: &'static str,
    /// Its value.
    pub value: String,
    /// The valid range.
    pub reason: &'static str,
}
