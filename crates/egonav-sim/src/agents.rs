//! Pedestrians: Helbing's social force model (Helbing & Molnár 1995, with the anisotropic
//! exponential repulsion of Helbing, Farkas & Vicsek 2000), walking to goals, avoiding walls, each
//! other and the robot (which they see unless `oblivious`), plus hard non-penetration constraints
//! so that nobody ever passes through a wall, a closed door, another person or the robot.
//!
//! Units are accelerations (forces per unit mass). Everything is in the plane; bodies are discs.

use egonav_core::SemanticClass;
use egonav_core::math::Real;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use crate::geometry::{Material, Solid};
use crate::scene::{PedestrianMode, Scene};

/// Parameters of the social force model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SocialForceParams {
    /// Body radius, m (0.25).
    pub radius: Real,
    /// Relaxation time towards the desired velocity, s (0.5).
    pub tau: Real,
    /// Person–person repulsion strength, m/s² (3.0).
    pub a_ped: Real,
    /// Person–person repulsion range, m (0.35).
    pub b_ped: Real,
    /// Anisotropy: weight of interactions behind the walker, 0–1 (0.35).
    pub lambda: Real,
    /// Wall repulsion strength, m/s² (5.0).
    pub a_wall: Real,
    /// Wall repulsion range, m (0.2).
    pub b_wall: Real,
    /// Robot repulsion strength, m/s² (5.0).
    pub a_robot: Real,
    /// Robot repulsion range, m (0.5).
    pub b_robot: Real,
    /// Interactions beyond this distance are ignored, m (4.0).
    pub cutoff: Real,
    /// Speed cap as a multiple of the preferred speed (1.3).
    pub max_speed_factor: Real,
    /// Walking height (for rendering), m (1.7).
    pub height: Real,
}

impl Default for SocialForceParams {
    fn default() -> Self {
        Self {
            radius: 0.25,
            tau: 0.5,
            a_ped: 3.0,
            b_ped: 0.35,
            lambda: 0.35,
            a_wall: 5.0,
            b_wall: 0.2,
            a_robot: 5.0,
            b_robot: 0.5,
            cutoff: 4.0,
            max_speed_factor: 1.3,
            height: 1.7,
        }
    }
}

/// One person.
#[derive(Clone, Debug, PartialEq)]
pub struct Pedestrian {
    /// Position, m.
    pub pos: [Real; 2],
    /// Velocity, m/s.
    pub vel: [Real; 2],
    /// Preferred speed, m/s.
    pub speed: Real,
    /// Current goal.
    pub goal: [Real; 2],
    /// Ignores the robot.
    pub oblivious: bool,
    /// Whether the person is in the world (streams spawn over time).
    pub active: bool,
    /// Clothing colour.
    pub color: [u8; 3],
    route: Route,
}

#[derive(Clone, Debug, PartialEq)]
enum Route {
    /// Back and forth between two points (with this person's offset).
    PingPong { a: [Real; 2], b: [Real; 2], spawn_at: Real },
    /// Spawn at `a`, walk to `b`, respawn at `a`.
    Stream { a: [Real; 2], b: [Real; 2], spawn_at: Real },
    /// Walk to the goal and stay.
    Gather,
    /// Walk to the goal and leave the world there (a person passing through, added while the
    /// world runs: [`Crowd::add_passer`]).
    Pass,
}

/// All pedestrians of a world.
#[derive(Clone, Debug)]
pub struct Crowd {
    /// Parameters.
    pub params: SocialForceParams,
    /// The people.
    pub pedestrians: Vec<Pedestrian>,
    rng: ChaCha8Rng,
}

fn sub(a: [Real; 2], b: [Real; 2]) -> [Real; 2] {
    [a[0] - b[0], a[1] - b[1]]
}
fn norm(a: [Real; 2]) -> Real {
    a[0].hypot(a[1])
}

impl Crowd {
    /// Creates the pedestrians of `scene`, placing them where they do not overlap walls or each
    /// other (`walls` are the solids they must avoid).
    pub fn from_scene(
        scene: &Scene,
        params: SocialForceParams,
        walls: &[Solid],
        mut rng: ChaCha8Rng,
    ) -> Self {
        let mut peds: Vec<Pedestrian> = Vec::new();
        for spec in &scene.pedestrians {
            let dir = sub(spec.to, spec.from);
            let len = norm(dir).max(1e-3);
            let side = [-dir[1] / len, dir[0] / len];
            for k in 0..spec.count {
                let speed = spec.speed * rng.random_range(0.85..1.15);
                let color = [rng.random_range(30..230), rng.random_range(30..200), rng.random_range(30..230)];
                let (start, goal, route, active) = match spec.mode {
                    PedestrianMode::Alone => {
                        let off = rng.random_range(-0.5..0.5) * spec.spread;
                        let a = [spec.from[0] + side[0] * off, spec.from[1] + side[1] * off];
                        let b = [spec.to[0] + side[0] * off, spec.to[1] + side[1] * off];
                        let spawn_at = k as Real * spec.interval_s;
                        (a, b, Route::PingPong { a, b, spawn_at }, spawn_at <= 0.0)
                    }
                    PedestrianMode::Stream => {
                        let off = rng.random_range(-0.5..0.5) * spec.spread;
                        let a = [spec.from[0] + side[0] * off, spec.from[1] + side[1] * off];
                        let b = [spec.to[0] + side[0] * off, spec.to[1] + side[1] * off];
                        let spawn_at = k as Real * spec.interval_s;
                        (a, b, Route::Stream { a, b, spawn_at }, spawn_at <= 0.0)
                    }
                    PedestrianMode::Group => {
                        // Rows of three, 0.7 m apart side by side, 0.8 m between rows.
                        let (row, col) = ((k / 3) as Real, (k % 3) as Real - 1.0);
                        let back = [-dir[0] / len * 0.8 * row, -dir[1] / len * 0.8 * row];
                        let off = [side[0] * 0.7 * col + back[0], side[1] * 0.7 * col + back[1]];
                        let a = [spec.from[0] + off[0], spec.from[1] + off[1]];
                        let b = [spec.to[0] + off[0] - back[0] * 2.0, spec.to[1] + off[1] - back[1] * 2.0];
                        (a, b, Route::PingPong { a, b, spawn_at: 0.0 }, true)
                    }
                    PedestrianMode::Gather => {
                        let mut p = spec.from;
                        for _ in 0..200 {
                            let r = spec.spread * rng.random::<Real>().sqrt();
                            let a = rng.random_range(0.0..std::f32::consts::TAU);
                            let cand = [spec.from[0] + r * a.cos(), spec.from[1] + r * a.sin()];
                            let free_walls = walls.iter().all(|w| w.distance_2d(cand) > params.radius + 0.05);
                            let free_peds =
                                peds.iter().all(|o| norm(sub(o.pos, cand)) > 2.0 * params.radius + 0.1);
                            if free_walls && free_peds {
                                p = cand;
                                break;
                            }
                        }
                        let g = [
                            spec.to[0] + rng.random_range(-0.3..0.3),
                            spec.to[1] + rng.random_range(-0.3..0.3),
                        ];
                        (p, g, Route::Gather, true)
                    }
                };
                peds.push(Pedestrian {
                    pos: start,
                    vel: [0.0, 0.0],
                    speed,
                    goal,
                    oblivious: spec.oblivious,
                    active,
                    color,
                    route,
                });
            }
        }
        Self { params, pedestrians: peds, rng }
    }

    /// Adds a person at `from` already walking to `to` at `speed` (m/s, not varied) who leaves
    /// the world on arrival; returns their index. Draws nothing from the crowd's random stream,
    /// so the rest of the crowd moves as it would have.
    pub fn add_passer(&mut self, from: [Real; 2], to: [Real; 2], speed: Real, oblivious: bool) -> usize {
        let d = sub(to, from);
        let len = norm(d).max(1e-6);
        self.pedestrians.push(Pedestrian {
            pos: from,
            vel: [d[0] / len * speed, d[1] / len * speed],
            speed,
            goal: to,
            oblivious,
            active: true,
            color: [200, 40, 40],
            route: Route::Pass,
        });
        self.pedestrians.len() - 1
    }

    /// Advances by `dt` at time `t`. `walls` are the solids to avoid (static ones plus closed door
    /// leaves and carts); `robot` is the robot's disc `(centre, radius)`.
    pub fn step(&mut self, dt: Real, t: Real, walls: &[Solid], robot: Option<([Real; 2], Real)>) {
        let p = self.params;
        let n = self.pedestrians.len();
        // Spawning and goal switching.
        for i in 0..n {
            let blocked_spawn = |pos: [Real; 2], peds: &[Pedestrian]| {
                peds.iter()
                    .enumerate()
                    .any(|(j, o)| j != i && o.active && norm(sub(o.pos, pos)) < 2.0 * p.radius + 0.1)
                    || robot.is_some_and(|(rp, rr)| norm(sub(rp, pos)) < rr + p.radius + 0.1)
            };
            let ped = &self.pedestrians[i];
            let route = ped.route.clone();
            match route {
                Route::PingPong { a, b, spawn_at } | Route::Stream { a, b, spawn_at } => {
                    if !ped.active {
                        if t >= spawn_at && !blocked_spawn(a, &self.pedestrians) {
                            let ped = &mut self.pedestrians[i];
                            ped.active = true;
                            ped.pos = a;
                            ped.goal = b;
                        }
                        continue;
                    }
                    if norm(sub(ped.goal, ped.pos)) < 0.5 {
                        let is_stream = matches!(ped.route, Route::Stream { .. });
                        if is_stream {
                            if !blocked_spawn(a, &self.pedestrians) {
                                let jitter = self.rng.random_range(-0.2..0.2);
                                let ped = &mut self.pedestrians[i];
                                ped.pos = [a[0] + jitter, a[1] - jitter];
                                ped.vel = [0.0, 0.0];
                            }
                        } else {
                            let ped = &mut self.pedestrians[i];
                            ped.goal = if norm(sub(ped.goal, b)) < 1e-3 { a } else { b };
                        }
                    }
                }
                Route::Gather => {}
                Route::Pass => {
                    if ped.active && norm(sub(ped.goal, ped.pos)) < 0.3 {
                        let ped = &mut self.pedestrians[i];
                        ped.active = false;
                        ped.vel = [0.0, 0.0];
                    }
                }
            }
        }
        // Forces.
        let mut acc = vec![[0.0 as Real; 2]; n];
        #[allow(clippy::needless_range_loop, reason = "i indexes the crowd and the forces alike")]
        for i in 0..n {
            let me = &self.pedestrians[i];
            if !me.active {
                continue;
            }
            let to_goal = sub(me.goal, me.pos);
            let dist = norm(to_goal);
            // Slow down when arriving (a gathering crowd comes to rest); a passer walks on through.
            let want = if me.route == Route::Pass { me.speed } else { me.speed * (dist / 1.0).min(1.0) };
            let e = if dist > 1e-4 { [to_goal[0] / dist, to_goal[1] / dist] } else { [0.0, 0.0] };
            let mut f = [(want * e[0] - me.vel[0]) / p.tau, (want * e[1] - me.vel[1]) / p.tau];
            let heading = {
                let s = norm(me.vel);
                if s > 0.05 { [me.vel[0] / s, me.vel[1] / s] } else { e }
            };
            let repel = |other: [Real; 2], reach: Real, a: Real, b: Real, f: &mut [Real; 2]| {
                let d = sub(me.pos, other);
                let dn = norm(d);
                if dn > p.cutoff || dn < 1e-6 {
                    return;
                }
                let nvec = [d[0] / dn, d[1] / dn];
                let cos_phi = -(nvec[0] * heading[0] + nvec[1] * heading[1]);
                let w = p.lambda + (1.0 - p.lambda) * (1.0 + cos_phi) / 2.0;
                let mag = a * ((reach - dn) / b).exp() * w;
                f[0] += mag * nvec[0];
                f[1] += mag * nvec[1];
            };
            for (j, other) in self.pedestrians.iter().enumerate() {
                if j != i && other.active {
                    repel(other.pos, 2.0 * p.radius, p.a_ped, p.b_ped, &mut f);
                }
            }
            for w in walls {
                if w.distance_2d(me.pos) < p.cutoff {
                    let c = w.closest_point_2d(me.pos);
                    repel(c, p.radius, p.a_wall, p.b_wall, &mut f);
                }
            }
            if let Some((rp, rr)) = robot
                && !me.oblivious
            {
                repel(rp, rr + p.radius, p.a_robot, p.b_robot, &mut f);
            }
            acc[i] = f;
        }
        for (ped, a) in self.pedestrians.iter_mut().zip(&acc) {
            if !ped.active {
                continue;
            }
            ped.vel[0] += a[0] * dt;
            ped.vel[1] += a[1] * dt;
            let s = norm(ped.vel);
            let cap = ped.speed * p.max_speed_factor;
            if s > cap {
                ped.vel = [ped.vel[0] / s * cap, ped.vel[1] / s * cap];
            }
            ped.pos[0] += ped.vel[0] * dt;
            ped.pos[1] += ped.vel[1] * dt;
        }
        self.resolve_contacts(walls, robot);
    }

    /// Hard constraints: push discs out of each other, the robot and the walls (walls last, so they
    /// always win).
    fn resolve_contacts(&mut self, walls: &[Solid], robot: Option<([Real; 2], Real)>) {
        let r = self.params.radius;
        let n = self.pedestrians.len();
        for _ in 0..3 {
            for i in 0..n {
                for j in i + 1..n {
                    let (a, b) = (&self.pedestrians[i], &self.pedestrians[j]);
                    if !(a.active && b.active) {
                        continue;
                    }
                    let d = sub(b.pos, a.pos);
                    let dn = norm(d);
                    if dn < 2.0 * r {
                        let nvec = if dn > 1e-6 { [d[0] / dn, d[1] / dn] } else { [1.0, 0.0] };
                        let push = (2.0 * r - dn) / 2.0 + 1e-4;
                        self.pedestrians[i].pos[0] -= nvec[0] * push;
                        self.pedestrians[i].pos[1] -= nvec[1] * push;
                        self.pedestrians[j].pos[0] += nvec[0] * push;
                        self.pedestrians[j].pos[1] += nvec[1] * push;
                    }
                }
            }
            for ped in self.pedestrians.iter_mut().filter(|p| p.active) {
                if let Some((rp, rr)) = robot {
                    let d = sub(ped.pos, rp);
                    let dn = norm(d);
                    if dn < rr + r {
                        let nvec = if dn > 1e-6 { [d[0] / dn, d[1] / dn] } else { [1.0, 0.0] };
                        ped.pos = [rp[0] + nvec[0] * (rr + r + 1e-4), rp[1] + nvec[1] * (rr + r + 1e-4)];
                    }
                }
                for w in walls {
                    let dist = w.distance_2d(ped.pos);
                    if dist < r {
                        let c = w.closest_point_2d(ped.pos);
                        let d = sub(ped.pos, c);
                        let dn = norm(d);
                        // Inside the footprint the way out is towards the nearest boundary point.
                        let out = if dn < 1e-6 {
                            let o = sub(c, [w.center.x, w.center.y]);
                            let on = norm(o).max(1e-6);
                            [o[0] / on, o[1] / on]
                        } else if dist < 0.0 {
                            [-d[0] / dn, -d[1] / dn]
                        } else {
                            [d[0] / dn, d[1] / dn]
                        };
                        ped.pos = [c[0] + out[0] * (r + 1e-4), c[1] + out[1] * (r + 1e-4)];
                        // Lose the velocity component into the wall.
                        let vn = ped.vel[0] * out[0] + ped.vel[1] * out[1];
                        if vn < 0.0 {
                            ped.vel[0] -= vn * out[0];
                            ped.vel[1] -= vn * out[1];
                        }
                    }
                }
            }
        }
    }

    /// The active pedestrians as solids (upright cylinders, class movable).
    pub fn solids(&self) -> Vec<Solid> {
        self.pedestrians
            .iter()
            .filter(|p| p.active)
            .map(|p| {
                Solid::cylinder_on(
                    p.pos[0],
                    p.pos[1],
                    0.0,
                    self.params.radius,
                    self.params.height,
                    SemanticClass::Movable,
                    Material::plain(p.color),
                )
            })
            .collect()
    }
}
