//! Gait: step timing with speed, and the chest rig's pose with its bob, sway and thorax yaw.

use egonav_core::math::{Isometry3, Real, Translation3, UnitQuaternion, yaw_rotation};

use super::Walker;
use crate::world::World;

impl Walker {
    pub(super) fn update_gait(&mut self, world: &World, dt: Real) {
        let v = world.locomotion().velocity();
        let speed = v[0].hypot(v[1]);
        let target = (speed / 1.3).min(1.3);
        self.gait_amp += (target - self.gait_amp) * (dt / 0.3).min(1.0);
        if speed > 0.05 {
            let cadence = self.person.cadence_scale
                * (self.params.cadence_base + self.params.cadence_per_speed * speed);
            self.gait_phase = (self.gait_phase + dt * cadence / 2.0).rem_euclid(1.0);
        }
    }

    /// `world_from_rig` of the chest rig now: the body's planar pose, the chest's height, lean
    /// and tilt, and the gait's bob, sway and thorax yaw.
    pub fn world_from_rig(&self, world: &World) -> Isometry3 {
        let [x, y, yaw] = world.robot_planar();
        let p = &self.params;
        let a = if p.gait_motion { self.gait_amp } else { 0.0 };
        let phase = std::f32::consts::TAU * self.gait_phase;
        let (s1, c2) = (phase.sin(), (2.0 * phase).cos());
        let bob = -p.bob_amplitude * a * c2;
        let sway = p.sway_amplitude * a.sqrt() * s1 * self.person.sway_scale;
        let chest_yaw = p.chest_yaw_amplitude * a * s1;
        let roll = -0.025 * a.sqrt() * s1;
        let pitch = self.person.rig_pitch + 0.03 * a + 0.01 * a * c2;
        Isometry3::from_parts(Translation3::new(x, y, 0.0), yaw_rotation(yaw + chest_yaw))
            * Isometry3::from_parts(
                Translation3::new(p.chest_forward, sway, self.person.chest_height + bob),
                UnitQuaternion::from_euler_angles(roll, pitch, 0.0),
            )
    }
}
