//! Doors on the way: each door's opening and waiting distance, and the first door on the route
//! ahead that is not open.

use egonav_core::math::Real;

use super::{Walker, sub};
use crate::geometry::Solid;
use crate::world::World;

#[derive(Clone, Debug)]
pub(super) struct DoorInfo {
    /// Ends of the opening.
    pub(super) a: [Real; 2],
    pub(super) b: [Real; 2],
    /// Where to wait, as a distance before the opening along the route.
    pub(super) stop: Real,
    pub(super) closed_leaf: Solid,
}

/// Parameter along `p0 → p1` where it crosses the segment `a → b`, if it does.
fn segment_crossing(p0: [Real; 2], p1: [Real; 2], a: [Real; 2], b: [Real; 2]) -> Option<Real> {
    let r = sub(p1, p0);
    let s = sub(b, a);
    let denom = r[0] * s[1] - r[1] * s[0];
    if denom.abs() < 1e-9 {
        return None;
    }
    let q = sub(a, p0);
    let t = (q[0] * s[1] - q[1] * s[0]) / denom;
    let u = (q[0] * r[1] - q[1] * r[0]) / denom;
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)).then_some(t)
}

impl Walker {
    /// The first door on the route ahead (within 5 m) that is not open, with the route distance
    /// to its opening.
    pub(super) fn door_ahead(&self, world: &World, s: Real) -> Option<(usize, Real)> {
        let openness = world.door_openness();
        let mut best: Option<(usize, Real)> = None;
        for k in self.progress..self.path.len().saturating_sub(1) {
            if self.arc[k] > s + 5.0 {
                break;
            }
            let (p0, p1) = (self.path[k], self.path[k + 1]);
            for (i, door) in self.doors.iter().enumerate() {
                if openness.get(i).copied().unwrap_or(1.0) >= 0.97 {
                    continue;
                }
                if let Some(u) = segment_crossing(p0, p1, door.a, door.b) {
                    let d = self.arc[k] + u * (self.arc[k + 1] - self.arc[k]) - s;
                    if d > -0.05 && best.is_none_or(|b| d < b.1) {
                        best = Some((i, d.max(0.0)));
                    }
                }
            }
            if best.is_some() {
                break;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_crossing_finds_the_parameter() {
        let t = segment_crossing([0.0, 0.0], [2.0, 0.0], [1.5, -1.0], [1.5, 1.0]);
        assert!(t.is_some_and(|t| (t - 0.75).abs() < 1e-6), "{t:?}");
        assert_eq!(segment_crossing([0.0, 0.0], [1.0, 0.0], [1.5, -1.0], [1.5, 1.0]), None);
    }
}
