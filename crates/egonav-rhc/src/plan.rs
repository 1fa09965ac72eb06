//! A plan: the chosen future as time-stamped planar waypoints in the world frame, so it stays valid
//! while the robot moves and the next batch is being computed.

use egonav_core::Trajectory;
use egonav_core::math::{Isometry3, Point3, wrap_angle, yaw_of};

/// One waypoint of a plan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanPoint {
    /// Time, s.
    pub t: f64,
    /// World x, m.
    pub x: f32,
    /// World y, m.
    pub y: f32,
    /// Heading, rad.
    pub yaw: f32,
}

/// Time-ordered waypoints.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plan {
    /// The waypoints, strictly increasing in time.
    pub points: Vec<PlanPoint>,
}

impl PlanPoint {
    /// The point a fraction `s` of the way from `self` to `other` (time, position, shortest-way
    /// heading).
    pub fn lerp(&self, other: &Self, s: f32) -> Self {
        Self {
            t: self.t + (other.t - self.t) * f64::from(s),
            x: self.x + (other.x - self.x) * s,
            y: self.y + (other.y - self.y) * s,
            yaw: wrap_angle(self.yaw + wrap_angle(other.yaw - self.yaw) * s),
        }
    }
}

impl Plan {
    /// A future (egocentric `[steps, 9]`, step `i` at `observed_at + (i + 1)·dt`) placed in the
    /// world through the egocentric frame it was predicted in. Headings come from the predicted
    /// rotations, or from the path's direction where a rotation does not decode.
    pub fn from_trajectory(
        trajectory: &Trajectory,
        world_from_ego: &Isometry3,
        observed_at: f64,
        dt: f64,
    ) -> Self {
        let mut points: Vec<PlanPoint> = Vec::with_capacity(trajectory.steps());
        let mut previous = Point3::from(world_from_ego.translation.vector);
        for (i, p) in trajectory.positions().enumerate() {
            let p_in_world = world_from_ego * p;
            let yaw = match trajectory.pose(i) {
                Some(pose) => yaw_of(&(world_from_ego.rotation * pose.rotation)),
                None => (p_in_world.y - previous.y).atan2(p_in_world.x - previous.x),
            };
            previous = p_in_world;
            points.push(PlanPoint {
                t: observed_at + (i as f64 + 1.0) * dt,
                x: p_in_world.x,
                y: p_in_world.y,
                yaw,
            });
        }
        Self { points }
    }

    /// The plan without its waypoints at or before `t`.
    #[must_use]
    pub fn after(mut self, t: f64) -> Self {
        self.points.retain(|p| p.t > t);
        self
    }

    /// The interpolated waypoint at `t`; `None` outside the plan's span.
    pub fn at(&self, t: f64) -> Option<PlanPoint> {
        let first = self.points.first()?;
        let last = self.points.last()?;
        if t < first.t || t > last.t {
            return None;
        }
        let i = self.points.partition_point(|p| p.t < t);
        let b = self.points.get(i)?;
        if i == 0 || b.t == t {
            return Some(*b);
        }
        let a = self.points.get(i - 1)?;
        Some(a.lerp(b, ((t - a.t) / (b.t - a.t)) as f32))
    }

    /// Time of the last waypoint.
    pub fn end(&self) -> Option<f64> {
        self.points.last().map(|p| p.t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egonav_core::math::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn placed_in_the_world_and_interpolated() {
        // Straight ahead at 1 m/s in the egocentric frame; the ego frame faces world +y.
        let poses: Vec<Isometry3> =
            (1..=100).map(|i| Isometry3::translation(0.05 * i as f32, 0.0, 0.0)).collect();
        let traj = Trajectory::from_poses(&poses);
        let world_from_ego = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 1.3),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f32::consts::FRAC_PI_2),
        );
        let plan = Plan::from_trajectory(&traj, &world_from_ego, 10.0, 0.05);
        let p = plan.at(11.0).unwrap();
        assert!((p.x - 1.0).abs() < 1e-5 && (p.y - 3.0).abs() < 1e-5, "{p:?}");
        assert!((p.yaw - std::f32::consts::FRAC_PI_2).abs() < 1e-5);
        assert!(plan.at(10.0).is_none() && plan.at(15.01).is_none());
        let mid = plan.at(10.075).unwrap();
        assert!((mid.y - 2.075).abs() < 1e-5);
        assert_eq!(plan.clone().after(12.0).points.len(), 60);
    }

    #[test]
    fn headings_interpolate_the_short_way() {
        let a = PlanPoint { t: 0.0, x: 0.0, y: 0.0, yaw: 3.0 };
        let b = PlanPoint { t: 1.0, x: 0.0, y: 0.0, yaw: -3.0 };
        let m = a.lerp(&b, 0.5);
        assert!((m.yaw.abs() - std::f32::consts::PI).abs() < 1e-5, "{}", m.yaw);
    }
}
