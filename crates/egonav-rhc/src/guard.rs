//! The guard: a check at the control rate of the motion the follower commands, against the
//! newest obstacle index.
//!
//! The collision filter checks each plan once, when its batch arrives; between batches the robot
//! follows the plan with a lag (latency, the follower's lookahead, the locomotion's own lag and
//! noise), and a robot a few tenths of a metre off a plan that kept 0.3 m clear of a desk meets
//! the desk. The guard rolls the command out over `horizon_s` from where the robot is now (held
//! constant, integrated in the heading frame), and when that motion would take the body closer to
//! something than the footprint's radius allows, and closer than it is now, it cuts the translation
//! to the largest of `scales` whose roll-out keeps clear; the turn is kept, since a body turning in
//! place sweeps no new ground. Moving away from or along an obstacle already within the radius
//! stays allowed, so the guard never pins the robot where it stands.

use egonav_core::VelocityCommand;
use egonav_core::math::{Isometry3, Point3, yaw_of};
use egonav_vm::ObstacleIndex;

use crate::GuardParams;

/// What the guard did to one command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Guarded {
    /// The command to send.
    pub command: VelocityCommand,
    /// The factor the translation was cut by (`1` when the command passed unchanged).
    pub scale: f32,
}

/// Roll-out step of the guard, s.
const STEP_S: f32 = 0.05;
/// The clearance must drop by more than this to count as approaching, m.
const APPROACH_M: f32 = 0.01;

/// Whether `p` brings the body within `index`'s radius of something *and* nearer than a clearance
/// of `from` (the robot's where it is now): the rule by which a robot already within the radius
/// may still move away from or along what is near. The guard's test of each roll-out step, and
/// the filter's while escaping ([`crate::RecoveryParams::escape`]).
pub(crate) fn approaches(index: &ObstacleIndex, p: &Point3, from: f32) -> bool {
    let d = index.clearance(p);
    d <= index.query().radius && d < from - APPROACH_M
}

/// Guards `command` for a robot at `world_from_rig` against `index`, whose points are in the
/// egocentric frame `world_from_ego`.
pub fn guard(
    command: VelocityCommand,
    world_from_rig: &Isometry3,
    index: &ObstacleIndex,
    world_from_ego: &Isometry3,
    params: &GuardParams,
) -> Guarded {
    let unchanged = Guarded { command, scale: 1.0 };
    if index.is_empty() || (command.vx == 0.0 && command.vy == 0.0) {
        return unchanged;
    }
    // The robot's planar pose in the index's frame.
    let ego_from_rig = world_from_ego.inverse() * world_from_rig;
    let start = Point3::new(ego_from_rig.translation.x, ego_from_rig.translation.y, 0.0);
    let yaw0 = yaw_of(&ego_from_rig.rotation);
    let c0 = index.clearance(&start);
    let steps = (params.horizon_s / STEP_S).ceil().max(1.0) as usize;
    let clear = |scale: f32| {
        let (vx, vy) = (command.vx * scale, command.vy * scale);
        let (mut x, mut y, mut yaw) = (start.x, start.y, yaw0);
        (0..steps).all(|_| {
            let (s, c) = yaw.sin_cos();
            x += (c * vx - s * vy) * STEP_S;
            y += (s * vx + c * vy) * STEP_S;
            yaw += command.wz * STEP_S;
            !approaches(index, &Point3::new(x, y, 0.0), c0)
        })
    };
    if clear(1.0) {
        return unchanged;
    }
    let scale = params.scales.iter().copied().find(|&s| clear(s)).unwrap_or(0.0);
    Guarded { command: VelocityCommand::new(command.vx * scale, command.vy * scale, command.wz), scale }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egonav_core::ClassSet;
    use egonav_core::SemanticClass;
    use egonav_core::math::{Translation3, UnitQuaternion, Vector3};
    use egonav_vm::VmPointCloud;

    /// A wall across the path at x = `at` (egocentric frame), dense, at the body's heights.
    fn wall_at(at: f32) -> ObstacleIndex {
        let mut cloud = VmPointCloud::default();
        for i in -30..=30 {
            for j in 0..5 {
                cloud.points.push([at, i as f32 * 0.05, -0.8 + 0.2 * j as f32]);
                cloud.classes.push(SemanticClass::Wall.index());
            }
        }
        ObstacleIndex::new(&cloud, ClassSet::OBSTACLES, crate::RhcParams::FOOTPRINT_QUERY).unwrap()
    }

    fn at(x: f32, yaw: f32) -> Isometry3 {
        Isometry3::from_parts(
            Translation3::new(x, 0.0, 1.2),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }

    /// By hand: walking at 1 m/s toward a wall 1 m ahead, the 0.6 s roll-out ends 0.4 m short of
    /// it, clear of the 0.3 m radius; from 0.8 m it would end 0.2 m short, so the translation is
    /// cut to the largest scale that stops 0.3 m short (0.5: 0.3 m of travel leaves 0.5 m).
    #[test]
    fn cuts_the_translation_toward_a_wall_and_keeps_the_turn() {
        let params = GuardParams { enabled: true, ..GuardParams::default() };
        let index = wall_at(2.0);
        let ego = Isometry3::identity();
        let cmd = VelocityCommand::new(1.0, 0.0, 0.2);
        assert_eq!(guard(cmd, &at(1.0, 0.0), &index, &ego, &params).scale, 1.0);
        let g = guard(VelocityCommand::new(1.0, 0.0, 0.0), &at(1.2, 0.0), &index, &ego, &params);
        assert_eq!(g.scale, 0.5, "{g:?}");
        assert!((g.command.vx - 0.5).abs() < 1e-6);
        // Too close for any forward motion: translation stops, the turn stays.
        let g = guard(cmd, &at(1.6, 0.0), &index, &ego, &params);
        assert_eq!((g.scale, g.command.vx, g.command.wz), (0.0, 0.0, 0.2));
    }

    /// Inside the radius, backing away and walking along the wall stay allowed.
    #[test]
    fn never_pins_the_robot_where_it_stands() {
        let params = GuardParams { enabled: true, ..GuardParams::default() };
        let index = wall_at(2.0);
        let ego = Isometry3::identity();
        let robot = at(1.8, 0.0);
        let back = VelocityCommand::new(-0.3, 0.0, 0.0);
        assert_eq!(guard(back, &robot, &index, &ego, &params).scale, 1.0);
        let along = VelocityCommand::new(0.0, 0.3, 0.0);
        assert_eq!(guard(along, &robot, &index, &ego, &params).scale, 1.0);
        // Facing away from the wall (yaw π), forward motion is motion away from it.
        let away = VelocityCommand::new(1.0, 0.0, 0.0);
        assert_eq!(guard(away, &at(1.8, std::f32::consts::PI), &index, &ego, &params).scale, 1.0);
    }

    /// The index's frame is honoured: the same wall seen from an egocentric frame 1 m further on
    /// lies 1 m nearer in the world.
    #[test]
    fn reads_the_index_in_its_own_frame() {
        let params = GuardParams { enabled: true, ..GuardParams::default() };
        let index = wall_at(2.0);
        let ego = at(-1.0, 0.0);
        let cmd = VelocityCommand::new(1.0, 0.0, 0.0);
        assert_eq!(guard(cmd, &at(0.0, 0.0), &index, &ego, &params).scale, 1.0);
        assert!(guard(cmd, &at(0.2, 0.0), &index, &ego, &params).scale < 1.0);
    }
}
