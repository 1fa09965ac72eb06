//! Goals and routes: picking the next goal, A* on the grid with comfort, pedestrian and random
//! route-preference costs, and where the walker is along its smoothed route.

use std::collections::VecDeque;

use egonav_core::math::{Real, wrap_angle};
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use super::grid::Grid;
use super::{Walker, dot, norm, sub};
use crate::world::World;

/// A smooth random field over the grid (bilinear over coarse cells), drawn per goal.
#[derive(Clone, Debug, Default)]
pub(super) struct RouteNoise {
    cell: Real,
    w: usize,
    values: Vec<Real>,
}

impl RouteNoise {
    fn draw(grid: &Grid, cell: Real, amplitude: Real, rng: &mut ChaCha8Rng) -> Self {
        let w = ((grid.w as Real * grid.res / cell).ceil() as usize) + 2;
        let h = ((grid.h as Real * grid.res / cell).ceil() as usize) + 2;
        let values = (0..w * h).map(|_| amplitude * rng.random::<Real>()).collect();
        Self { cell, w, values }
    }

    fn at(&self, grid: &Grid, p: [Real; 2]) -> Real {
        if self.values.is_empty() {
            return 0.0;
        }
        let (u, v) = (((p[0] - grid.x0) / self.cell).max(0.0), ((p[1] - grid.y0) / self.cell).max(0.0));
        let (i, j) = (u.floor() as usize, v.floor() as usize);
        let (fu, fv) = (u - i as Real, v - j as Real);
        let get = |a: usize, b: usize| self.values.get(b * self.w + a).copied().unwrap_or(0.0);
        let top = get(i, j) * (1.0 - fu) + get(i + 1, j) * fu;
        let bottom = get(i, j + 1) * (1.0 - fu) + get(i + 1, j + 1) * fu;
        top * (1.0 - fv) + bottom * fv
    }
}

impl Walker {
    /// Arc length of the route point nearest to `p`, searching on from the last progress.
    pub(super) fn walker_arc(&self, p: [Real; 2]) -> Real {
        let end = (self.progress + 40).min(self.path.len());
        let mut best = (Real::MAX, 0.0);
        for k in self.progress..end.saturating_sub(1) {
            let (a, b) = (self.path[k], self.path[k + 1]);
            let ab = sub(b, a);
            let len2 = dot(ab, ab).max(1e-9);
            let u = (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0);
            let q = [a[0] + ab[0] * u, a[1] + ab[1] * u];
            let d = norm(sub(p, q));
            if d < best.0 {
                best = (d, self.arc[k] + u * len2.sqrt());
            }
        }
        best.1
    }

    pub(super) fn update_progress(&mut self, p: [Real; 2]) {
        let end = (self.progress + 40).min(self.path.len());
        let mut best = (Real::MAX, self.progress);
        for k in self.progress..end {
            let d = norm(sub(p, self.path[k]));
            if d < best.0 {
                best = (d, k);
            }
        }
        self.progress = best.1.saturating_sub(1);
    }

    pub(super) fn point_at(&self, s: Real) -> Option<[Real; 2]> {
        let last = *self.path.last()?;
        let k = self.arc.partition_point(|&a| a <= s);
        if k == 0 {
            return self.path.first().copied();
        }
        if k >= self.path.len() {
            return Some(last);
        }
        let (a, b) = (self.path[k - 1], self.path[k]);
        let span = (self.arc[k] - self.arc[k - 1]).max(1e-6);
        let u = (s - self.arc[k - 1]) / span;
        Some([a[0] + (b[0] - a[0]) * u, a[1] + (b[1] - a[1]) * u])
    }

    /// Picks the next goal (itinerary first, else at random among reachable comfortable cells,
    /// preferring those ahead) and plans to it. False when there is nowhere to go.
    pub(super) fn new_goal(&mut self, p: [Real; 2], yaw: Real) -> bool {
        let goal = self.pick_goal(p, yaw);
        self.set_goal(goal)
    }

    /// The next goal: the itinerary's, else one drawn among reachable comfortable cells at least
    /// `min_goal_distance` away, weighted towards the heading `yaw` and towards far ones.
    pub(super) fn pick_goal(&mut self, p: [Real; 2], yaw: Real) -> Option<[Real; 2]> {
        self.rebuild_grid();
        if let Some(g) = self.itinerary.pop_front() {
            return Some(g);
        }
        let reach = self.reachable(p);
        let comfy: Vec<usize> =
            reach.into_iter().filter(|&i| self.grid.dist[i] >= self.radius + 0.35).collect();
        if comfy.is_empty() {
            return None;
        }
        let mut cands: Vec<([Real; 2], Real)> = Vec::new();
        let sigma = self.params.heading_sigma_deg.to_radians();
        let mut far = (0.0, None);
        for _ in 0..24 {
            let c = self.grid.center(comfy[self.rng.random_range(0..comfy.len())]);
            let d = norm(sub(c, p));
            if d > far.0 {
                far = (d, Some(c));
            }
            if d < self.params.min_goal_distance {
                continue;
            }
            let turn = wrap_angle((c[1] - p[1]).atan2(c[0] - p[0]) - yaw);
            let w = ((-0.5 * (turn / sigma).powi(2)).exp() + 0.02)
                * (d.min(self.params.max_goal_distance) / self.params.max_goal_distance).sqrt();
            cands.push((c, w));
        }
        let total: Real = cands.iter().map(|c| c.1).sum();
        if total <= 0.0 {
            return far.1;
        }
        let mut r = self.rng.random::<Real>() * total;
        for (c, w) in &cands {
            if r < *w {
                return Some(*c);
            }
            r -= w;
        }
        cands.last().map(|c| c.0)
    }

    /// Makes `goal` the current one (planned at the next decision, with the pedestrians then);
    /// draws whether to pause there and the goal's route-preference field.
    pub(super) fn set_goal(&mut self, goal: Option<[Real; 2]>) -> bool {
        self.pause_at_goal = (self.rng.random::<Real>() < self.params.pause_probability)
            .then(|| f64::from(self.rng.random_range(0.5..self.params.pause_max_s.max(0.51))));
        self.noise = RouteNoise::draw(
            &self.grid,
            self.params.route_noise_cell,
            self.params.route_noise,
            &mut self.rng,
        );
        self.goal = goal;
        self.path.clear();
        if goal.is_none() {
            return false;
        }
        self.stats.goals += 1;
        true
    }

    /// The planning grid: static geometry plus the closed leaves of doors given up on.
    fn rebuild_grid(&mut self) {
        self.grid = self.static_grid.clone();
        for (door, blocked) in self.doors.iter().zip(&self.blocked_doors) {
            if *blocked {
                self.grid.stamp(&door.closed_leaf);
            }
        }
    }

    fn free_cell_near(&self, p: [Real; 2]) -> Option<usize> {
        let hard = self.hard();
        let idx = self.grid.index(p)?;
        if self.grid.dist[idx] >= hard {
            return Some(idx);
        }
        // Nearest free cell within 0.6 m.
        let r = (0.6 / self.grid.res).ceil() as i64;
        let (ci, cj) = ((idx % self.grid.w) as i64, (idx / self.grid.w) as i64);
        let mut best: Option<(i64, usize)> = None;
        for dj in -r..=r {
            for di in -r..=r {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i as usize >= self.grid.w || j as usize >= self.grid.h {
                    continue;
                }
                let k = j as usize * self.grid.w + i as usize;
                let d2 = di * di + dj * dj;
                if self.grid.dist[k] >= hard && best.is_none_or(|b| d2 < b.0) {
                    best = Some((d2, k));
                }
            }
        }
        best.map(|b| b.1)
    }

    fn reachable(&self, p: [Real; 2]) -> Vec<usize> {
        let Some(start) = self.free_cell_near(p) else { return Vec::new() };
        let hard = self.hard();
        let mut seen = vec![false; self.grid.dist.len()];
        let mut queue = VecDeque::from([start]);
        seen[start] = true;
        let mut out = Vec::new();
        while let Some(c) = queue.pop_front() {
            out.push(c);
            for (n, _) in self.grid.neighbours(c) {
                if !seen[n] && self.grid.dist[n] >= hard {
                    seen[n] = true;
                    queue.push_back(n);
                }
            }
        }
        out
    }

    /// A* from `p` to the goal; false when there is no route.
    pub(super) fn plan(&mut self, world: &World, p: [Real; 2], t: f64) -> bool {
        let Some(goal) = self.goal else { return false };
        self.last_plan = t;
        self.stats.plans += 1;
        let (Some(start), Some(end)) = (self.free_cell_near(p), self.free_cell_near(goal)) else {
            return false;
        };
        let grid = &self.grid;
        let hard = self.hard();
        let comfort = self.radius + self.params.comfort_distance;
        // Pedestrians (seen now) make their surroundings expensive.
        let peds: Vec<[Real; 2]> = world
            .crowd()
            .pedestrians
            .iter()
            .filter(|q| q.active && norm(sub(q.pos, p)) < 12.0)
            .map(|q| q.pos)
            .collect();
        let params = self.params;
        let noise = &self.noise;
        let cell_cost: Vec<u32> = (0..grid.dist.len())
            .map(|i| {
                let d = grid.dist[i];
                if d < hard {
                    return 0;
                }
                let c = grid.center(i);
                let comfort_pen =
                    ((comfort - d) / (comfort - hard)).clamp(0.0, 1.0).powi(2) * params.comfort_weight;
                let ped_pen: Real = peds
                    .iter()
                    .map(|q| {
                        let dq = norm(sub(*q, c));
                        if dq < 1.0 { params.pedestrian_cost * (1.0 - dq) } else { 0.0 }
                    })
                    .sum();
                (1000.0 * (1.0 + comfort_pen + noise.at(grid, c) + ped_pen)) as u32
            })
            .collect();
        let (gi, gj) = ((end % grid.w) as i64, (end / grid.w) as i64);
        let heuristic = |n: &usize| {
            let (di, dj) = (((n % grid.w) as i64 - gi).abs(), ((n / grid.w) as i64 - gj).abs());
            let (lo, hi) = (di.min(dj), di.max(dj));
            (1000 * (hi - lo) + 1414 * lo) as u32
        };
        let successors = |n: &usize| {
            let here = cell_cost[*n];
            grid.neighbours(*n)
                .filter(|(m, _)| cell_cost[*m] > 0)
                .map(|(m, diag)| {
                    let step: u64 = if diag { 1414 } else { 1000 };
                    (m, (step * u64::from(here + cell_cost[m]) / 2000) as u32)
                })
                .collect::<Vec<_>>()
        };
        let Some((cells, _)) = pathfinding::prelude::astar(&start, successors, heuristic, |n| *n == end)
        else {
            return false;
        };
        let raw: Vec<[Real; 2]> = std::iter::once(p).chain(cells.iter().map(|&c| grid.center(c))).collect();
        // Moving average over ±5 cells, keeping points that would leave free space where they were.
        let k = 5usize;
        let mut path = Vec::with_capacity(raw.len());
        for i in 0..raw.len() {
            if i == 0 || i + 1 == raw.len() {
                path.push(raw[i]);
                continue;
            }
            let (lo, hi) = (i.saturating_sub(k), (i + k).min(raw.len() - 1));
            let n = (hi - lo + 1) as Real;
            let m = raw[lo..=hi].iter().fold([0.0, 0.0], |a, q| [a[0] + q[0] / n, a[1] + q[1] / n]);
            path.push(if grid.at(m) >= hard { m } else { raw[i] });
        }
        let mut arc = Vec::with_capacity(path.len());
        let mut s = 0.0;
        for (i, q) in path.iter().enumerate() {
            if i > 0 {
                s += norm(sub(*q, path[i - 1]));
            }
            arc.push(s);
        }
        self.path = path;
        self.arc = arc;
        self.progress = 0;
        self.update_progress(p);
        true
    }
}
