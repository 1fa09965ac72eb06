//! T265-like odometry: the pose the tracking camera reports, drifting slowly.
//!
//! Simplified model of visual-inertial odometry: the estimate integrates the true relative motion
//! between updates with a seeded error whose spread grows with the square root of the distance
//! travelled (random walk in position and yaw), plus a small scale bias. Drift is about 1% of the
//! distance walked, like the T265's specification. Stationary, it does not drift.

use egonav_core::StampedPose;
use egonav_core::math::{Isometry3, Real, Translation3, UnitQuaternion};
use rand_chacha::ChaCha8Rng;

use crate::rng::normal;

/// Drift parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdometryDrift {
    /// Master switch (true).
    pub enabled: bool,
    /// Position random walk, m per √m travelled (0.01).
    pub position_walk: Real,
    /// Yaw random walk, rad per √m travelled (0.004).
    pub yaw_walk: Real,
    /// Scale error of translations (0.005 = 0.5% too long).
    pub scale_bias: Real,
    /// Vertical random walk, m per √m (0.003).
    pub vertical_walk: Real,
}

impl Default for OdometryDrift {
    fn default() -> Self {
        Self { enabled: true, position_walk: 0.01, yaw_walk: 0.004, scale_bias: 0.005, vertical_walk: 0.003 }
    }
}

/// The odometry sensor state.
#[derive(Clone, Debug)]
pub struct Odometry {
    /// Parameters.
    pub drift: OdometryDrift,
    last_true: Option<Isometry3>,
    estimate: Isometry3,
    rng: ChaCha8Rng,
}

impl Odometry {
    /// A sensor whose odometry frame starts at the first pose it sees.
    pub fn new(drift: OdometryDrift, rng: ChaCha8Rng) -> Self {
        Self { drift, last_true: None, estimate: Isometry3::identity(), rng }
    }

    /// Feeds the true `world_from_rig` at time `t`; returns the reported `odom_from_rig`.
    pub fn update(&mut self, t: f64, world_from_rig: &Isometry3) -> StampedPose {
        let Some(last) = self.last_true else {
            self.last_true = Some(*world_from_rig);
            self.estimate = *world_from_rig;
            return StampedPose { t, world_from_rig: self.estimate };
        };
        let delta = last.inverse() * world_from_rig;
        self.last_true = Some(*world_from_rig);
        let mut step = delta;
        if self.drift.enabled {
            let d = delta.translation.vector.norm();
            let sd = d.sqrt();
            let dr = &self.drift;
            let tx = delta.translation.vector * dr.scale_bias
                + nalgebra::Vector3::new(
                    dr.position_walk * sd * normal(&mut self.rng),
                    dr.position_walk * sd * normal(&mut self.rng),
                    dr.vertical_walk * sd * normal(&mut self.rng),
                );
            let yaw = dr.yaw_walk * sd * normal(&mut self.rng);
            step = delta
                * Isometry3::from_parts(
                    Translation3::from(tx),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                );
        }
        self.estimate *= step;
        StampedPose { t, world_from_rig: self.estimate }
    }
}
