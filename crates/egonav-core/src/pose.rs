//! Time-stamped rig poses and a track of them with interpolation.

use crate::math::{Isometry3, Real, Translation3};
use crate::{CoreError, Result};

/// The rig's pose in the world (or odometry) frame at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StampedPose {
    /// Time, seconds.
    pub t: f64,
    /// Transform from the rig (body) frame to the world frame.
    pub world_from_rig: Isometry3,
}

/// A sequence of poses with strictly increasing time stamps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseTrack {
    poses: Vec<StampedPose>,
}

impl PoseTrack {
    /// Builds a track, refusing non-finite or non-increasing time stamps.
    pub fn new(poses: Vec<StampedPose>) -> Result<Self> {
        if let Some(p) = poses.iter().find(|p| !p.t.is_finite()) {
            return Err(CoreError::InvalidValue { what: "pose time stamp", value: p.t.to_string() });
        }
        for (i, pair) in poses.windows(2).enumerate() {
            if let [a, b] = pair
                && b.t <= a.t
            {
                return Err(CoreError::NonMonotonicTime { index: i + 1, t: b.t, previous: a.t });
            }
        }
        Ok(Self { poses })
    }

    /// The poses in time order.
    pub fn poses(&self) -> &[StampedPose] {
        &self.poses
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether the track is empty.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Time span `(first, last)`, if any pose.
    pub fn span(&self) -> Option<(f64, f64)> {
        Some((self.poses.first()?.t, self.poses.last()?.t))
    }

    /// The pose at time `t`: linear in position, spherical-linear in rotation between the two
    /// neighbouring samples; `None` outside the track's span.
    pub fn at(&self, t: f64) -> Option<Isometry3> {
        let (first, last) = self.span()?;
        if !(first..=last).contains(&t) {
            return None;
        }
        let after = self.poses.partition_point(|p| p.t < t);
        let b = self.poses.get(after)?;
        if b.t == t || after == 0 {
            return Some(b.world_from_rig);
        }
        let a = self.poses.get(after - 1)?;
        let s = ((t - a.t) / (b.t - a.t)) as Real;
        let pa = a.world_from_rig.translation.vector;
        let pb = b.world_from_rig.translation.vector;
        let rotation = a.world_from_rig.rotation.slerp(&b.world_from_rig.rotation, s);
        Some(Isometry3::from_parts(Translation3::from(pa.lerp(&pb, s)), rotation))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{UnitQuaternion, Vector3};

    fn pose(t: f64, x: Real, yaw: Real) -> StampedPose {
        StampedPose {
            t,
            world_from_rig: Isometry3::from_parts(
                Translation3::new(x, 0.0, 1.2),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            ),
        }
    }

    #[test]
    fn interpolates_between_samples() {
        let track = PoseTrack::new(vec![pose(0.0, 0.0, 0.0), pose(1.0, 2.0, 1.0)]).unwrap();
        let mid = track.at(0.25).unwrap();
        assert!((mid.translation.x - 0.5).abs() < 1e-6);
        assert!((mid.rotation.angle() - 0.25).abs() < 1e-5);
        assert_eq!(track.at(1.0).unwrap(), pose(1.0, 2.0, 1.0).world_from_rig);
        assert_eq!(track.at(0.0).unwrap(), pose(0.0, 0.0, 0.0).world_from_rig);
        assert!(track.at(1.01).is_none() && track.at(-0.1).is_none());
    }

    #[test]
    fn refuses_time_going_backwards() {
        let err = PoseTrack::new(vec![pose(0.0, 0.0, 0.0), pose(0.5, 0.0, 0.0), pose(0.5, 0.0, 0.0)]);
        assert_eq!(err, Err(CoreError::NonMonotonicTime { index: 2, t: 0.5, previous: 0.5 }));
    }
}
