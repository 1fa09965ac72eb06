//! The path follower: from the plan's waypoint a little ahead to a velocity command.

use egonav_core::VelocityCommand;
use egonav_core::math::{Isometry3, wrap_angle, yaw_of};

use crate::{FollowerParams, PlanPoint};

/// The command that brings the robot at `world_from_rig` to `target`, `lead_s` seconds ahead, in
/// the robot's heading frame: translation at the speed that covers the offset in `lead_s`, yaw rate
/// proportional to the heading error, each clamped to the limits.
pub fn follow(
    target: &PlanPoint,
    lead_s: f64,
    world_from_rig: &Isometry3,
    params: &FollowerParams,
) -> VelocityCommand {
    let yaw = yaw_of(&world_from_rig.rotation);
    let (s, c) = yaw.sin_cos();
    let dx_w = target.x - world_from_rig.translation.x;
    let dy_w = target.y - world_from_rig.translation.y;
    let (dx, dy) = (c * dx_w + s * dy_w, -s * dx_w + c * dy_w);
    let lead = lead_s.max(0.05) as f32;
    let vx = (dx / lead).clamp(-params.max_backward, params.max_forward);
    let vy = (dy / lead).clamp(-params.max_lateral, params.max_lateral);
    let wz =
        (params.heading_gain * wrap_angle(target.yaw - yaw)).clamp(-params.max_yaw_rate, params.max_yaw_rate);
    VelocityCommand::new(vx, vy, wz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use egonav_core::math::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn drives_toward_the_target_within_limits() {
        let params = FollowerParams::default();
        let robot = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.3),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f32::consts::FRAC_PI_2),
        );
        // 0.5 m ahead of a robot facing world +y, turned 0.2 rad left.
        let target = PlanPoint { t: 1.0, x: 0.0, y: 0.5, yaw: std::f32::consts::FRAC_PI_2 + 0.2 };
        let cmd = follow(&target, 0.6, &robot, &params);
        assert!((cmd.vx - 0.5 / 0.6).abs() < 1e-5 && cmd.vy.abs() < 1e-5, "{cmd:?}");
        assert!((cmd.wz - 0.3).abs() < 1e-5);
        // Far ahead and far to the side: clamped.
        let far = PlanPoint { t: 1.0, x: -5.0, y: 5.0, yaw: 0.0 };
        let cmd = follow(&far, 0.6, &robot, &params);
        assert_eq!((cmd.vx, cmd.vy), (params.max_forward, params.max_lateral));
        assert_eq!(cmd.wz, -params.max_yaw_rate);
    }
}
