//! The occupancy grid that routes are planned on: the distance to the nearest obstacle per cell,
//! and which solids the walker's body collides with.

use egonav_core::SemanticClass;
use egonav_core::math::Real;

use crate::geometry::{ShapeKind, Solid};
use crate::world::WorldConfig;

/// Distance to the nearest obstacle per cell, capped.
#[derive(Clone, Debug)]
pub(super) struct Grid {
    pub(super) x0: Real,
    pub(super) y0: Real,
    pub(super) res: Real,
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) dist: Vec<Real>,
}

const DIST_CAP: Real = 1.5;

impl Grid {
    pub(super) fn new(bounds: [Real; 4], res: Real) -> Self {
        let (x0, y0) = (bounds[0] - 0.5, bounds[1] - 0.5);
        let w = (((bounds[2] + 0.5 - x0) / res).ceil() as usize).max(1);
        let h = (((bounds[3] + 0.5 - y0) / res).ceil() as usize).max(1);
        Self { x0, y0, res, w, h, dist: vec![DIST_CAP; w * h] }
    }

    pub(super) fn index(&self, p: [Real; 2]) -> Option<usize> {
        let (i, j) = (((p[0] - self.x0) / self.res).floor(), ((p[1] - self.y0) / self.res).floor());
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.w && (j as usize) < self.h)
            .then(|| j as usize * self.w + i as usize)
    }

    pub(super) fn center(&self, idx: usize) -> [Real; 2] {
        let (i, j) = (idx % self.w, idx / self.w);
        [self.x0 + (i as Real + 0.5) * self.res, self.y0 + (j as Real + 0.5) * self.res]
    }

    /// Clearance at `p` (nearest cell); outside the grid there is none.
    pub(super) fn at(&self, p: [Real; 2]) -> Real {
        self.index(p).map_or(-1.0, |i| self.dist[i])
    }

    pub(super) fn stamp(&mut self, s: &Solid) {
        let reach = match s.shape {
            ShapeKind::Box { half } => half.x.hypot(half.y),
            ShapeKind::Cylinder { radius, .. } => radius,
        } + DIST_CAP;
        let cell = |v: Real, v0: Real, n: usize| (((v - v0) / self.res).floor().max(0.0) as usize).min(n);
        let (i0, i1) = (cell(s.center.x - reach, self.x0, self.w), cell(s.center.x + reach, self.x0, self.w));
        let (j0, j1) = (cell(s.center.y - reach, self.y0, self.h), cell(s.center.y + reach, self.y0, self.h));
        for j in j0..(j1 + 1).min(self.h) {
            for i in i0..(i1 + 1).min(self.w) {
                let idx = j * self.w + i;
                let d = s.distance_2d(self.center(idx));
                if d < self.dist[idx] {
                    self.dist[idx] = d;
                }
            }
        }
    }

    pub(super) fn neighbours(&self, idx: usize) -> impl Iterator<Item = (usize, bool)> + '_ {
        let (i, j) = ((idx % self.w) as i64, (idx / self.w) as i64);
        [
            (-1, 0, false),
            (1, 0, false),
            (0, -1, false),
            (0, 1, false),
            (-1, -1, true),
            (1, -1, true),
            (-1, 1, true),
            (1, 1, true),
        ]
        .into_iter()
        .filter_map(move |(di, dj, diag)| {
            let (a, b) = (i + di, j + dj);
            (a >= 0 && b >= 0 && (a as usize) < self.w && (b as usize) < self.h)
                .then(|| (b as usize * self.w + a as usize, diag))
        })
    }
}

/// Whether the walker's body (the world's collision cylinder) collides with `s`, as the world
/// decides it: not floor or rough ground, not overhead, higher than the clearance.
pub(super) fn blocks_body(s: &Solid, config: &WorldConfig) -> bool {
    let (z0, z1) = s.z_range();
    let walkable = matches!(s.class, SemanticClass::Ground | SemanticClass::RoughGround);
    let overhead = z0 >= config.robot_clearance + 2.0 * (config.robot_half_height + config.robot_radius);
    !walkable && !overhead && z1 > config.robot_clearance
}
