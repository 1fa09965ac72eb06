//! The fault kinds, one file each: its `[faults.<kind>]` settings, their checks, how they become
//! events and what an event does (the [`super::Event`] hooks). A new kind is a new file here and
//! one line in the registry below, whose order is the fault table's.

use super::{Entry, Kind};

/// Declares each kind's module and registers its settings type, in table order.
macro_rules! registry {
    ($($module:ident :: $settings:ident),* $(,)?) => {
        $(pub mod $module;)*

        /// Every kind, in table order.
        pub(super) const KINDS: &[&dyn Kind] =
            &[$(&Entry::<$module::$settings>(std::marker::PhantomData)),*];
    };
}

registry!(
    frame_drops::FrameDrops,
    drop_burst::DropBurst,
    frame_delay::FrameDelay,
    sensor_stall::SensorStall,
    odometry_jump::OdometryJump,
    odometry_drift::OdometryDrift,
    depth_holes::DepthHoles,
    latency_spike::LatencySpike,
    non_finite_prediction::NonFinitePrediction,
    predictor_error::PredictorFailure,
    step_out::StepOut,
    door_close::DoorClose,
    frame_repeat::FrameRepeat,
);
