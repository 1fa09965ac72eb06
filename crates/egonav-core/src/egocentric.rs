//! The egocentric frame: gravity-aligned ("horizon-locked"), at the rig, turned by its yaw only.

use crate::math::{Isometry3, Point3, Translation3, yaw_of, yaw_rotation};

/// The egocentric frame at one instant: origin at the rig position, x along the rig's heading
/// projected onto the horizontal plane, z up. Roll and pitch of the rig do not affect it, so a VM
/// or a trajectory expressed in it stays level however the chest sways.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EgocentricFrame {
    /// Transform from the egocentric frame to the world frame.
    pub world_from_ego: Isometry3,
}

impl EgocentricFrame {
    /// The egocentric frame of a rig at `world_from_rig`.
    pub fn of_rig(world_from_rig: &Isometry3) -> Self {
        let yaw = yaw_of(&world_from_rig.rotation);
        Self {
            world_from_ego: Isometry3::from_parts(
                Translation3::from(world_from_rig.translation.vector),
                yaw_rotation(yaw),
            ),
        }
    }

    /// Transform from the world frame to this egocentric frame.
    pub fn ego_from_world(&self) -> Isometry3 {
        self.world_from_ego.inverse()
    }

    /// A world point expressed in this frame.
    pub fn to_ego(&self, p_in_world: &Point3) -> Point3 {
        self.world_from_ego.inverse_transform_point(p_in_world)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{UnitQuaternion, Vector3};

    #[test]
    fn keeps_yaw_drops_roll_and_pitch() {
        let rig = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 1.3),
            yaw_rotation(0.5) * UnitQuaternion::from_euler_angles(0.2, 0.3, 0.0),
        );
        let ego = EgocentricFrame::of_rig(&rig);
        let up = ego.world_from_ego.rotation * Vector3::z();
        assert!((up - Vector3::z()).norm() < 1e-6);
        assert!((ego.world_from_ego.rotation.angle() - 0.5).abs() < 1e-5);
        // A point one metre ahead along the heading, at rig height, is at ego (1, 0, 0).
        let ahead = Point3::new(1.0 + 0.5f32.cos(), 2.0 + 0.5f32.sin(), 1.3);
        assert!((ego.to_ego(&ahead) - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-5);
    }
}
