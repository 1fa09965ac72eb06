//! Glass panes that ground contact found, remembered in the world frame beyond the keyframes.
//!
//! Ground contact ([`GroundContact`]) places a pane where the floor seen in a panorama column
//! ends. That needs the floor up to the pane in the visual memory, and the chest camera, pitched
//! down 12°, sees the floor only from about 1.3 m out: close to a pane, the floor before it is in
//! the memory only while a keyframe from farther back holds it. The buffer keeps its 32 keyframes
//! by place, and a robot that walks to and fro along a pane replaces them with views from where
//! it stands; then the pane is gone from the collision query, and the robot walks into it
//! (`docs/attribution.md`, thirteenth round: every glass takeover of the shipped model over the
//! three field-trial suites).
//!
//! The memory keeps the points ground contact moved to a pane (wall-labelled points, in a column
//! whose floor ends at a wall-labelled pixel: a door, a person or a piece of furniture at the
//! floor's end is not remembered, since it may move) within [`PANE_MEMORY_REACH_M`] of the robot,
//! one per 5 cm cell, in the world (odometry) frame. Each panorama then adds the remembered
//! points to the collision query's cloud, and the memory forgets a point once a panorama sees
//! floor beyond it in its column (by more than the ground contact margin: the pane was not
//! there, or a door in it opened) or once it lies beyond the panorama's range. Only the collision query sees the memory: the panorama the model is
//! conditioned on is the paper's.

use std::collections::{BTreeMap, BTreeSet};

use egonav_core::SemanticClass;
use egonav_core::math::{Isometry3, Point3};

use crate::cloud::Contacted;
use crate::panorama::{VisualMemory, column_of};
use crate::{GroundContact, VmPointCloud};

/// Remembered pane points in the world frame (see the module's documentation).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PaneMemory {
    /// One point per cell, keyed by the cell (ordered, so the cloud's order is deterministic).
    cells: BTreeMap<[i32; 3], [f32; 3]>,
}

/// A remembered point's cell, horizontally, m.
const CELL_M: f32 = 0.05;
/// Vertically, m.
const CELL_HEIGHT_M: f32 = 0.1;
/// How far from the robot (horizontally) a point moved to a pane may be to be remembered, m. The
/// floor's end is known to a row of the panorama (1°), whose footprint on the floor grows with
/// the square of the distance: 0.16 m at 3 m from a rig 1.17 m up, 0.56 m at 6 m. Points placed
/// from farther would be remembered as streaks along the rays they were seen on, where no pane
/// stands; and the memory is needed only close to a pane, where the floor before it is out of
/// view (within about 1.3 m), and the panorama's own ground contact places it from farther.
pub const PANE_MEMORY_REACH_M: f32 = 3.0;
/// The most points remembered (the farthest from the robot go first): a 20 m pane 2.5 m high
/// fills 10,000 cells.
pub const PANE_MEMORY_CAPACITY: usize = 20_000;

fn cell(p: &[f32; 3]) -> [i32; 3] {
    [(p[0] / CELL_M).floor() as i32, (p[1] / CELL_M).floor() as i32, (p[2] / CELL_HEIGHT_M).floor() as i32]
}

impl PaneMemory {
    /// An empty memory.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of remembered points.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// Whether nothing is remembered.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Forgets everything (the odometry jumped: the points are in a frame that is gone).
    pub fn clear(&mut self) {
        self.cells.clear();
    }

    /// The remembered points, world frame.
    pub fn points(&self) -> impl Iterator<Item = &[f32; 3]> {
        self.cells.values()
    }

    /// The remembered points from above (world frame), one per horizontal cell, at its centre.
    pub fn from_above(&self) -> Vec<[f32; 2]> {
        let cells: BTreeSet<[i32; 2]> = self.cells.keys().map(|k| [k[0], k[1]]).collect();
        cells.into_iter().map(|[i, j]| [(i as f32 + 0.5) * CELL_M, (j as f32 + 0.5) * CELL_M]).collect()
    }

    /// The collision query's cloud for `vm`, the panorama built at `world_from_ego` (points in its
    /// egocentric frame): `vm`'s cloud with ground contact `contact`, and the remembered points
    /// `vm` does not contradict, labelled wall. The memory then forgets what `vm` contradicts
    /// (floor seen beyond a point in its column, by more than `contact`'s margin) and what lies
    /// farther than `range_m` (horizontally), and remembers the points `vm` moved to a pane within
    /// [`PANE_MEMORY_REACH_M`].
    pub fn cloud(
        &mut self,
        vm: &VisualMemory,
        contact: GroundContact,
        world_from_ego: &Isometry3,
        range_m: f32,
    ) -> VmPointCloud {
        let Contacted { mut cloud, at_pane, floor_seen } = Contacted::of(vm, Some(contact));
        let ego_from_world = world_from_ego.inverse();
        let to_ego = |p: &[f32; 3]| ego_from_world * Point3::new(p[0], p[1], p[2]);
        self.cells.retain(|_, p| {
            let e = to_ego(p);
            let h = e.x.hypot(e.y);
            h <= range_m && floor_seen[column_of(&e)] <= h + contact.margin_m
        });
        let seen: Vec<[f32; 3]> = cloud
            .points
            .iter()
            .zip(&at_pane)
            .filter(|(p, pane)| **pane && p[0].hypot(p[1]) <= PANE_MEMORY_REACH_M)
            .map(|(p, _)| {
                let w = world_from_ego * Point3::new(p[0], p[1], p[2]);
                [w.x, w.y, w.z]
            })
            .collect();
        let fresh: BTreeSet<[i32; 3]> = seen.iter().map(cell).collect();
        let wall = SemanticClass::Wall.index();
        for (key, p) in &self.cells {
            if !fresh.contains(key) {
                let e = to_ego(p);
                cloud.push([e.x, e.y, e.z], wall);
            }
        }
        for p in seen {
            self.cells.insert(cell(&p), p);
        }
        if self.cells.len() > PANE_MEMORY_CAPACITY {
            let origin = world_from_ego.translation.vector;
            let mut by_distance: Vec<([i32; 3], f32)> =
                self.cells.iter().map(|(key, p)| (*key, (p[0] - origin.x).hypot(p[1] - origin.y))).collect();
            by_distance.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            for (key, _) in &by_distance[PANE_MEMORY_CAPACITY..] {
                self.cells.remove(key);
            }
        }
        cloud
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::tests::cast;
    use crate::panorama::{CHANNEL_RANGE, COLS, ROWS};
    use crate::{CollisionQuery, Footprint, ObstacleIndex};
    use egonav_core::ClassSet;
    use egonav_core::math::{Translation3, UnitQuaternion};

    const QUERY: CollisionQuery =
        CollisionQuery { neighbours: 20, radius: 0.3, max_within: 10, footprint: Some(Footprint::DEFAULT) };

    fn index(cloud: &VmPointCloud) -> ObstacleIndex {
        ObstacleIndex::new(cloud, ClassSet::OBSTACLES, QUERY).unwrap()
    }

    /// `vm` with every floor pixel farther than `near_m` (horizontally) emptied: the view from
    /// close to a pane, once the keyframes that saw the floor up to it are gone.
    fn floor_only_within(vm: &VisualMemory, near_m: f32) -> VisualMemory {
        let mut data = vm.as_tensor().to_vec();
        let cloud = VmPointCloud::from_vm(vm);
        let mut i = 0;
        for row in 0..ROWS {
            for col in 0..COLS {
                let pixel = row * COLS + col;
                if vm.range(row, col) <= 0.0 {
                    continue;
                }
                let p = cloud.points[i];
                i += 1;
                if vm.class(row, col) == SemanticClass::Ground.index() && p[0].hypot(p[1]) > near_m {
                    data[CHANNEL_RANGE * ROWS * COLS + pixel] = 0.0;
                }
            }
        }
        VisualMemory::from_tensor(data, Isometry3::identity()).unwrap()
    }

    fn at(x: f32) -> Isometry3 {
        Isometry3::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity())
    }

    #[test]
    fn a_pane_seen_from_afar_stays_in_the_query_once_its_floor_is_out_of_view() {
        let contact = GroundContact::default();
        // From the origin: glass at 3 m (x = 3 in the world) before a wall at 6 m.
        let far = cast(6.0, Some(3.0));
        let mut memory = PaneMemory::new();
        let first = memory.cloud(&far, contact, &at(0.0), 10.0);
        assert!(index(&first).collides(&Point3::new(2.8, 0.0, 0.0)), "ground contact sees the pane");
        assert!(!memory.is_empty());
        assert!(memory.points().all(|p| (p[0] - 3.0).abs() < 0.3), "only the pane is remembered");
        // 2 m on, 1 m before the pane: the buffer holds the floor within 0.9 m alone, and the
        // panorama alone has no pane (its floor ends nowhere near it).
        let near = floor_only_within(&cast(4.0, Some(1.0)), 0.9);
        let alone = VmPointCloud::from_vm_with(&near, Some(contact));
        assert!(!index(&alone).collides(&Point3::new(0.9, 0.0, 0.0)), "the pane is lost without memory");
        let remembered = memory.clone().cloud(&near, contact, &at(2.0), 10.0);
        assert!(index(&remembered).collides(&Point3::new(0.9, 0.0, 0.0)), "the memory keeps it");
        assert!(!index(&remembered).collides(&Point3::new(0.4, 0.0, 0.0)));
        // The same place with the floor seen 2 m past the pane (its door opened): forgotten.
        let open = cast(4.0, None);
        let seen_through = memory.cloud(&open, contact, &at(2.0), 10.0);
        assert!(!index(&seen_through).collides(&Point3::new(0.9, 0.0, 0.0)));
        assert!(memory.points().all(|p| p[1].abs() > 3.0), "the columns ahead are forgotten");
    }

    #[test]
    fn a_wall_where_the_floor_ends_a_pane_beyond_reach_and_one_left_behind_are_not_remembered() {
        let contact = GroundContact::default();
        let mut memory = PaneMemory::new();
        // A wall at 2 m: nothing moves, nothing is remembered, and the cloud is ground contact's.
        let wall = cast(2.0, None);
        assert_eq!(
            memory.cloud(&wall, contact, &at(0.0), 10.0),
            VmPointCloud::from_vm_with(&wall, Some(contact))
        );
        assert!(memory.is_empty());
        // A pane 4 m away is placed by ground contact but not remembered: from that far the
        // floor's end is known to 0.3 m.
        let far = cast(6.0, Some(4.0));
        let placed = memory.cloud(&far, contact, &at(0.0), 10.0);
        assert!(
            ObstacleIndex::new(&placed, ClassSet::OBSTACLES, QUERY)
                .unwrap()
                .collides(&Point3::new(3.9, 0.0, 0.0))
        );
        assert!(memory.is_empty());
        // A pane remembered at x = 3 is forgotten once the robot is more than the range away.
        memory.cloud(&cast(6.0, Some(3.0)), contact, &at(0.0), 10.0);
        assert!(!memory.is_empty());
        memory.cloud(&wall, contact, &at(-20.0), 10.0);
        assert!(memory.is_empty());
    }
}
