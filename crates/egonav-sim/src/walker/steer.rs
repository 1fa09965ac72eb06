//! Local steering: the velocity chosen among candidates by time to collision, and the body
//! command that turns the walker towards it.

use egonav_core::SemanticClass;
use egonav_core::math::{Real, wrap_angle};

use super::{Walker, dot, norm, sub};
use crate::geometry::{ShapeKind, Solid};
use crate::locomotion::VelocityCommand;
use crate::world::World;

impl Walker {
    pub(super) fn body_command(&self, world: &World) -> VelocityCommand {
        let [_, _, yaw] = world.robot_planar();
        let u = self.velocity;
        let s = norm(u);
        if s < 0.05 {
            // Standing: face the way on (a door, the route), slowly.
            let face = self.direction_on(world).map_or(0.0, |d| wrap_angle(d[1].atan2(d[0]) - yaw));
            return VelocityCommand::new(0.0, 0.0, (1.5 * face).clamp(-1.0, 1.0));
        }
        let e = wrap_angle(u[1].atan2(u[0]) - yaw);
        VelocityCommand::new(
            s * e.cos().max(0.0),
            (s * e.sin()).clamp(-0.25, 0.25),
            (3.0 * e).clamp(-2.5, 2.5),
        )
    }

    fn direction_on(&self, world: &World) -> Option<[Real; 2]> {
        let [x, y, _] = world.robot_planar();
        let target = self.point_at(self.walker_arc([x, y]) + 1.0)?;
        let d = sub(target, [x, y]);
        let n = norm(d);
        (n > 1e-3).then(|| [d[0] / n, d[1] / n])
    }

    /// Velocity-space steering: the candidate closest to the desired velocity that keeps a safe
    /// time to collision, or standing.
    pub(super) fn steer(&mut self, world: &World, p: [Real; 2], dir: [Real; 2], speed: Real) -> [Real; 2] {
        self.update_progress(p);
        let prm = self.params;
        let desired = [dir[0] * speed, dir[1] * speed];
        let base = dir[1].atan2(dir[0]);
        let ped_r = world.crowd().params.radius;
        let peds: Vec<([Real; 2], [Real; 2])> = world
            .crowd()
            .pedestrians
            .iter()
            .filter(|q| q.active && norm(sub(q.pos, p)) < 8.0)
            .map(|q| (q.pos, q.vel))
            .collect();
        let solids: Vec<Solid> = world
            .dynamic_solids()
            .into_iter()
            // Carts. Door leaves are the door logic's: it stops before a door that is not open.
            .filter(|s| s.class != SemanticClass::Door && matches!(s.shape, ShapeKind::Box { .. }))
            .filter(|s| s.distance_2d(p) < 6.0)
            .collect();
        let here_static = self.grid.at(p);
        let here_solid: Vec<Real> = solids.iter().map(|s| s.distance_2d(p)).collect();
        let reach = self.radius + ped_r + prm.personal_space;
        let ttc = |u: [Real; 2]| -> Real {
            let mut best = Real::INFINITY;
            for (q, w) in &peds {
                let d = sub(*q, p);
                let rel = sub(*w, u);
                let (a, b, c) = (dot(rel, rel), 2.0 * dot(d, rel), dot(d, d) - reach * reach);
                if c < 0.0 {
                    // Already close: only closing in counts.
                    if b < 0.0 {
                        best = best.min(0.0);
                    }
                    continue;
                }
                let disc = b * b - 4.0 * a * c;
                if a > 1e-9 && disc >= 0.0 && b < 0.0 {
                    let tau = (-b - disc.sqrt()) / (2.0 * a);
                    if tau >= 0.0 {
                        best = best.min(tau);
                    }
                }
            }
            let steps = (prm.horizon_s / 0.1).ceil() as usize;
            for k in 1..=steps {
                let tau = k as Real * 0.1;
                if tau >= best {
                    break;
                }
                let q = [p[0] + u[0] * tau, p[1] + u[1] * tau];
                let d = self.grid.at(q);
                if d < self.hard() && d < here_static - 0.005 {
                    best = tau;
                    break;
                }
                if solids.iter().zip(&here_solid).any(|(s, h)| {
                    let d = s.distance_2d(q);
                    d < self.radius + 0.08 && d < h - 0.005
                }) {
                    best = tau;
                    break;
                }
            }
            best
        };
        let prev = self.velocity;
        let mut best = ([0.0, 0.0], norm(desired) + 0.3 * norm(prev));
        for k in -9i32..=9 {
            let h = base + (k as Real * 10.0).to_radians();
            for f in [1.0, 0.75, 0.5, 0.25] {
                let s = speed * f;
                if s < 0.05 {
                    continue;
                }
                let u = [s * h.cos(), s * h.sin()];
                let t = ttc(u);
                if t < 0.6 {
                    continue;
                }
                let pen = if t.is_finite() && t < prm.horizon_s { prm.ttc_weight / t } else { 0.0 };
                let cost = norm(sub(u, desired)) + pen + 0.3 * norm(sub(u, prev));
                if cost < best.1 {
                    best = (u, cost);
                }
            }
        }
        best.0
    }
}
