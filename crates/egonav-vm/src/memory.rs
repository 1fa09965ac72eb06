//! What the collision query needs of the scene close by that the keyframes may no longer hold,
//! remembered in the world frame.
//!
//! The chest camera, pitched down 12° with a 58° vertical field, sees the floor only from about
//! 1.3 m out and, within about half a metre, not even the top of a kitchen counter; sideways its
//! field is 86°. The buffer keeps its 32 keyframes by place, and a robot that walks to and fro
//! beside a glass pane or along a counter replaces them with views from where it stands; then
//! what it walked past is gone from the collision query, and the robot walks into it when it
//! turns (`docs/attribution.md`: every glass takeover of the shipped model over the three
//! field-trial suites in the thirteenth round; the furniture it met out of view in the
//! fourteenth).
//!
//! Two kinds of points are kept, one per 5 cm cell, within [`OBSTACLE_MEMORY_REACH_M`] of the
//! robot, and added to every later panorama's collision cloud:
//! - **panes**: the points ground contact ([`GroundContact`]) moved to a pane (wall-labelled
//!   points, in a column whose floor ends at a wall-labelled pixel: a door, a person or a piece
//!   of furniture at the floor's end is not remembered, since it may move). One is forgotten once
//!   a panorama sees floor beyond it in its column (by more than the ground contact margin: the
//!   pane was not there, or a door in it opened);
//! - **surfaces** (with ground contact's `obstacle_memory`): walls and static obstacles where
//!   depth placed them (not people nor doors, which move). One is forgotten once the newest frame
//!   sees past it along its ray ([`VisualMemory::newest_ranges`]): what moved away and comes back
//!   into view is dropped.
//!
//! Both are forgotten once they lie beyond the panorama's range. Only the collision query sees the
//! memory: the panorama the model is conditioned on is the paper's.

use std::collections::{BTreeMap, BTreeSet};

use egonav_core::SemanticClass;
use egonav_core::math::{Isometry3, Point3};

use crate::cloud::{Contacted, Seen};
use crate::panorama::{COLS, VisualMemory, column_of, row_of};
use crate::{GroundContact, VmPointCloud};

/// Remembered pane and surface points in the world frame (see the module's documentation).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObstacleMemory {
    /// Pane points, one per cell, keyed by the cell (ordered, so the cloud's order is
    /// deterministic).
    panes: BTreeMap<[i32; 3], [f32; 3]>,
    /// With ground contact's `obstacle_memory`: the walls and static obstacles seen where depth
    /// placed them, one point per cell with its class.
    surfaces: BTreeMap<[i32; 3], ([f32; 3], u8)>,
}

/// A remembered point's cell, horizontally, m.
const CELL_M: f32 = 0.05;
/// Vertically, m.
const CELL_HEIGHT_M: f32 = 0.1;
/// How far from the robot (horizontally) a point may be to be remembered, m. For panes: the
/// floor's end is known to a row of the panorama (1°), whose footprint on the floor grows with
/// the square of the distance: 0.16 m at 3 m from a rig 1.17 m up, 0.56 m at 6 m. Points placed
/// from farther would be remembered as streaks along the rays they were seen on, where no pane
/// stands; and the memory is needed only close to a pane, where the floor before it is out of
/// view (within about 1.3 m), and the panorama's own ground contact places it from farther. For
/// surfaces, the same reach: what the robot may walk into before the keyframes see it again.
pub const OBSTACLE_MEMORY_REACH_M: f32 = 3.0;
/// The most points remembered (the farthest from the robot go first): a 20 m pane 2.5 m high
/// fills 10,000 cells. Panes and surfaces each have this many.
pub const OBSTACLE_MEMORY_CAPACITY: usize = 20_000;
/// How much farther than a remembered surface point the newest frame must see, along the ray
/// through it, to forget it, m (depth noise at 3 m is a few centimetres; a panorama pixel is 1°,
/// 5 cm at 3 m, so an edge seen past within a pixel is not forgotten for that alone).
const SEEN_PAST_MARGIN_M: f32 = 0.25;

fn cell(p: &[f32; 3]) -> [i32; 3] {
    [(p[0] / CELL_M).floor() as i32, (p[1] / CELL_M).floor() as i32, (p[2] / CELL_HEIGHT_M).floor() as i32]
}

impl ObstacleMemory {
    /// An empty memory.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of remembered points.
    pub fn len(&self) -> usize {
        self.panes.len() + self.surfaces.len()
    }

    /// Whether nothing is remembered.
    pub fn is_empty(&self) -> bool {
        self.panes.is_empty() && self.surfaces.is_empty()
    }

    /// Forgets everything (the odometry jumped: the points are in a frame that is gone).
    pub fn clear(&mut self) {
        self.panes.clear();
        self.surfaces.clear();
    }

    /// The remembered pane points, world frame.
    pub fn pane_points(&self) -> impl Iterator<Item = &[f32; 3]> {
        self.panes.values()
    }

    /// The remembered surface points (with ground contact's `obstacle_memory`), world frame.
    pub fn surface_points(&self) -> impl Iterator<Item = &[f32; 3]> {
        self.surfaces.values().map(|(p, _)| p)
    }

    /// The remembered pane points from above (world frame), one per horizontal cell, at its
    /// centre.
    pub fn from_above(&self) -> Vec<[f32; 2]> {
        let cells: BTreeSet<[i32; 2]> = self.panes.keys().map(|k| [k[0], k[1]]).collect();
        cells.into_iter().map(|[i, j]| [(i as f32 + 0.5) * CELL_M, (j as f32 + 0.5) * CELL_M]).collect()
    }

    /// The collision query's cloud for `vm`, the panorama built at `world_from_ego` (points in its
    /// egocentric frame): `vm`'s cloud with ground contact `contact`, and the remembered points
    /// `vm` does not contradict (panes labelled wall, surfaces with their class). The memory then
    /// forgets the panes `vm` contradicts (floor seen beyond a point in its column, by more than
    /// `contact`'s margin) and what lies farther than `range_m` (horizontally), and remembers the
    /// points `vm` moved to a pane within [`OBSTACLE_MEMORY_REACH_M`].
    ///
    /// With `contact.obstacle_memory` it also remembers the walls and static obstacles `vm` holds
    /// where depth placed them within the reach, and forgets one once `newest` (the newest frame's
    /// view, [`VisualMemory::newest_ranges`]) sees past it along its ray by more than 0.25 m, or
    /// once it lies beyond `range_m`: a view from close by that no longer holds a table's corner
    /// (below the camera's field of view) keeps it in the query. Only the newest frame may forget:
    /// the panorama's pixel is the nearest of every keyframe's points, seen from elsewhere, so
    /// what lies beyond a point there was not necessarily seen past it.
    pub fn cloud(
        &mut self,
        vm: &VisualMemory,
        newest: Option<&[f32]>,
        contact: GroundContact,
        world_from_ego: &Isometry3,
        range_m: f32,
    ) -> VmPointCloud {
        let Contacted { mut cloud, seen, floor_seen } = Contacted::of(vm, Some(contact));
        let ego_from_world = world_from_ego.inverse();
        let to_ego = |p: &[f32; 3]| ego_from_world * Point3::new(p[0], p[1], p[2]);
        self.panes.retain(|_, p| {
            let e = to_ego(p);
            let h = e.x.hypot(e.y);
            h <= range_m && floor_seen[column_of(&e)] <= h + contact.margin_m
        });
        let to_world = |p: &[f32; 3]| {
            let w = world_from_ego * Point3::new(p[0], p[1], p[2]);
            [w.x, w.y, w.z]
        };
        let within_reach = |p: &[f32; 3]| p[0].hypot(p[1]) <= OBSTACLE_MEMORY_REACH_M;
        let panes: Vec<[f32; 3]> = cloud
            .points
            .iter()
            .zip(&seen)
            .filter(|(p, kind)| **kind == Seen::Pane && within_reach(p))
            .map(|(p, _)| to_world(p))
            .collect();
        let surfaces: Vec<([f32; 3], u8)> = if contact.obstacle_memory {
            self.surfaces.retain(|_, (p, _)| {
                let e = to_ego(p);
                let seen_past = newest.is_some_and(|ranges| {
                    let r = ranges[row_of(&e) * COLS + column_of(&e)];
                    r > e.coords.norm() + SEEN_PAST_MARGIN_M
                });
                e.x.hypot(e.y) <= range_m && !seen_past
            });
            cloud
                .points
                .iter()
                .zip(&cloud.classes)
                .zip(&seen)
                .filter(|((p, _), kind)| **kind == Seen::Surface && within_reach(p))
                .map(|((p, class), _)| (to_world(p), *class))
                .collect()
        } else {
            self.surfaces.clear();
            Vec::new()
        };
        let fresh: BTreeSet<[i32; 3]> =
            panes.iter().chain(surfaces.iter().map(|(p, _)| p)).map(cell).collect();
        let wall = SemanticClass::Wall.index();
        for (key, p) in &self.panes {
            if !fresh.contains(key) {
                let e = to_ego(p);
                cloud.push([e.x, e.y, e.z], wall);
            }
        }
        for (key, (p, class)) in &self.surfaces {
            if !fresh.contains(key) && !self.panes.contains_key(key) {
                let e = to_ego(p);
                cloud.push([e.x, e.y, e.z], *class);
            }
        }
        for p in panes {
            self.panes.insert(cell(&p), p);
        }
        for (p, class) in surfaces {
            self.surfaces.insert(cell(&p), (p, class));
        }
        let origin = world_from_ego.translation.vector;
        keep_nearest(&mut self.panes, |p| (p[0] - origin.x).hypot(p[1] - origin.y));
        keep_nearest(&mut self.surfaces, |(p, _)| (p[0] - origin.x).hypot(p[1] - origin.y));
        cloud
    }
}

/// Drops the farthest of `cells` (by `distance`) beyond [`OBSTACLE_MEMORY_CAPACITY`].
fn keep_nearest<T>(cells: &mut BTreeMap<[i32; 3], T>, distance: impl Fn(&T) -> f32) {
    if cells.len() <= OBSTACLE_MEMORY_CAPACITY {
        return;
    }
    let mut by_distance: Vec<([i32; 3], f32)> = cells.iter().map(|(key, p)| (*key, distance(p))).collect();
    by_distance.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    for (key, _) in &by_distance[OBSTACLE_MEMORY_CAPACITY..] {
        cells.remove(key);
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

    const PANES_ONLY: GroundContact = GroundContact { obstacle_memory: false, ..GroundContact::DEFAULT };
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
        let contact = PANES_ONLY;
        // From the origin: glass at 3 m (x = 3 in the world) before a wall at 6 m.
        let far = cast(6.0, Some(3.0));
        let mut memory = ObstacleMemory::new();
        let first = memory.cloud(&far, None, contact, &at(0.0), 10.0);
        assert!(index(&first).collides(&Point3::new(2.8, 0.0, 0.0)), "ground contact sees the pane");
        assert!(!memory.is_empty());
        assert!(memory.pane_points().all(|p| (p[0] - 3.0).abs() < 0.3), "only the pane is remembered");
        // 2 m on, 1 m before the pane: the buffer holds the floor within 0.9 m alone, and the
        // panorama alone has no pane (its floor ends nowhere near it).
        let near = floor_only_within(&cast(4.0, Some(1.0)), 0.9);
        let alone = VmPointCloud::from_vm_with(&near, Some(contact));
        assert!(!index(&alone).collides(&Point3::new(0.9, 0.0, 0.0)), "the pane is lost without memory");
        let remembered = memory.clone().cloud(&near, None, contact, &at(2.0), 10.0);
        assert!(index(&remembered).collides(&Point3::new(0.9, 0.0, 0.0)), "the memory keeps it");
        assert!(!index(&remembered).collides(&Point3::new(0.4, 0.0, 0.0)));
        // The same place with the floor seen 2 m past the pane (its door opened): forgotten.
        let open = cast(4.0, None);
        let seen_through = memory.cloud(&open, None, contact, &at(2.0), 10.0);
        assert!(!index(&seen_through).collides(&Point3::new(0.9, 0.0, 0.0)));
        assert!(memory.pane_points().all(|p| p[1].abs() > 3.0), "the columns ahead are forgotten");
    }

    #[test]
    fn a_wall_where_the_floor_ends_a_pane_beyond_reach_and_one_left_behind_are_not_remembered() {
        let contact = PANES_ONLY;
        let mut memory = ObstacleMemory::new();
        // A wall at 2 m: nothing moves, nothing is remembered, and the cloud is ground contact's.
        let wall = cast(2.0, None);
        assert_eq!(
            memory.cloud(&wall, None, contact, &at(0.0), 10.0),
            VmPointCloud::from_vm_with(&wall, Some(contact))
        );
        assert!(memory.is_empty());
        // A pane 4 m away is placed by ground contact but not remembered: from that far the
        // floor's end is known to 0.3 m.
        let far = cast(6.0, Some(4.0));
        let placed = memory.cloud(&far, None, contact, &at(0.0), 10.0);
        assert!(
            ObstacleIndex::new(&placed, ClassSet::OBSTACLES, QUERY)
                .unwrap()
                .collides(&Point3::new(3.9, 0.0, 0.0))
        );
        assert!(memory.is_empty());
        // A pane remembered at x = 3 is forgotten once the robot is more than the range away.
        memory.cloud(&cast(6.0, Some(3.0)), None, contact, &at(0.0), 10.0);
        assert!(!memory.is_empty());
        memory.cloud(&wall, None, contact, &at(-20.0), 10.0);
        assert!(memory.is_empty());
    }

    /// A panorama cast by hand from a rig 1.19 m above the floor, `x` along a room: a wall at
    /// x = 6 and, if given, a block labelled obstacle (an island 0.92 m high: its top 0.27 m below
    /// the rig) from x = `block` to `block` + 0.9, 1.5 m wide across; only rays with elevation
    /// above `lowest_deg` (the camera's field of view from close by: the buffer lost the views
    /// from farther back) and with x > 0 are seen.
    fn room(x: f32, block: Option<f32>, lowest_deg: f32) -> VisualMemory {
        use crate::panorama::{CHANNEL_SEMANTIC, CHANNELS, pixel_direction, row_elevation};
        let n = ROWS * COLS;
        let mut data = vec![0f32; CHANNELS * n];
        for row in 0..ROWS {
            if row_elevation(row).to_degrees() < lowest_deg {
                continue;
            }
            for col in 0..COLS {
                let d = pixel_direction(row, col);
                if d.x <= 0.05 {
                    continue;
                }
                let mut hit = ((6.0 - x) / d.x, SemanticClass::Wall);
                if d.z < 0.0 && -1.19 / d.z < hit.0 {
                    hit = (-1.19 / d.z, SemanticClass::Ground);
                }
                if let Some(b) = block {
                    // Slabs: x in [b, b + 0.9], |y| <= 0.75, z in [-1.19, -0.27] (rig frame).
                    let (mut near, mut far) = (0f32, f32::INFINITY);
                    for (o, dir, lo, hi) in
                        [(x, d.x, b, b + 0.9), (0.0, d.y, -0.75, 0.75), (0.0, d.z, -1.19, -0.27)]
                    {
                        let (t0, t1) = ((lo - o) / dir, (hi - o) / dir);
                        near = near.max(t0.min(t1));
                        far = far.min(t0.max(t1));
                    }
                    if near <= far && near > 0.0 && near < hit.0 {
                        hit = (near, SemanticClass::Obstacle);
                    }
                }
                data[CHANNEL_RANGE * n + row * COLS + col] = hit.0;
                data[CHANNEL_SEMANTIC * n + row * COLS + col] = f32::from(hit.1.index());
            }
        }
        VisualMemory::from_tensor(data, at(x)).unwrap()
    }

    fn ranges(vm: &VisualMemory) -> &[f32] {
        &vm.as_tensor()[CHANNEL_RANGE * ROWS * COLS..][..ROWS * COLS]
    }

    #[test]
    fn an_obstacle_below_the_view_from_close_by_stays_in_the_query_until_the_newest_frame_sees_past_it() {
        let contact = GroundContact::DEFAULT;
        let corner = Point3::new(0.35, 0.0, 0.0);
        // From 2 m before the island, everything in view: the island is in the query.
        let far = room(0.0, Some(2.0), -90.0);
        let mut memory = ObstacleMemory::new();
        let first = memory.cloud(&far, Some(ranges(&far)), contact, &at(0.0), 10.0);
        assert!(index(&first).collides(&Point3::new(1.85, 0.0, 0.0)));
        assert!(memory.pane_points().next().is_none(), "no pane");
        assert!(memory.surface_points().any(|p| (p[0] - 2.0).abs() < 0.05), "the island's face");
        // 0.4 m before it, the buffer holds only what lies above 20 degrees down: not the
        // island's top (34 degrees down at its edge), so the view alone has nothing there.
        let near = room(1.6, Some(2.0), -20.0);
        let alone = VmPointCloud::from_vm_with(&near, Some(contact));
        assert!(!index(&alone).collides(&corner), "the island is out of view");
        let remembered = memory.clone().cloud(&near, Some(ranges(&near)), contact, &at(1.6), 10.0);
        assert!(index(&remembered).collides(&corner), "the memory keeps it");
        // Without obstacle memory the surfaces are neither kept nor used.
        let panes_only = memory.clone().cloud(&near, Some(ranges(&near)), PANES_ONLY, &at(1.6), 10.0);
        assert!(!index(&panes_only).collides(&corner));
        // The island taken away: the newest frame, seeing the floor past where its face was,
        // forgets it.
        let moved = room(0.4, None, -90.0);
        let gone = memory.cloud(&moved, Some(ranges(&moved)), contact, &at(0.4), 10.0);
        for x in [1.45, 1.6, 1.75] {
            assert!(!index(&gone).collides(&Point3::new(x, 0.0, 0.0)), "at {x} m");
        }
        // What is left of it lies within 0.15 m of the floor, where the floor behind a point is
        // as near as the point itself (below the body's footprint band, 1.05 m under the rig).
        let left: Vec<_> = memory.surface_points().filter(|p| p[2] > -1.04).collect();
        assert!(left.is_empty(), "{} left: {:?}", left.len(), &left[..left.len().min(8)]);
        // Seen from 20 m away, nothing is left.
        memory.cloud(&moved, None, contact, &at(-20.0), 10.0);
        assert!(memory.is_empty());
    }
}
