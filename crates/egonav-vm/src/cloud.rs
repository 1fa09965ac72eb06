//! The VM as a point cloud, and the obstacle index with the paper's collision query.

use std::num::NonZeroUsize;

use egonav_core::math::Point3;
use egonav_core::{ClassSet, SemanticClass};
use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::panorama::{
    CHANNEL_RANGE, CHANNEL_SEMANTIC, COLS, ROWS, VisualMemory, pixel_direction, row_elevation,
};
use crate::{Result, VmError};

/// The observed pixels of a panorama re-projected to points (along each pixel's centre direction,
/// at its range) in the panorama's egocentric frame, with their classes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VmPointCloud {
    /// Points in the egocentric frame.
    pub points: Vec<[f32; 3]>,
    /// Semantic class index of each point.
    pub classes: Vec<u8>,
}

impl VmPointCloud {
    /// The cloud of every observed pixel of `vm`.
    pub fn from_vm(vm: &VisualMemory) -> Self {
        Self::from_vm_with(vm, None)
    }

    /// The cloud of every observed pixel of `vm`, with what stands beyond the end of the floor
    /// moved onto it where `contact` says so (see [`GroundContact`]; `None`: [`Self::from_vm`]).
    pub fn from_vm_with(vm: &VisualMemory, contact: Option<GroundContact>) -> Self {
        Contacted::of(vm, contact).cloud
    }

    /// Adds a point.
    pub(crate) fn push(&mut self, p: [f32; 3], class: u8) {
        self.points.push(p);
        self.classes.push(class);
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud is empty.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// What a point of a panorama's cloud is to the [`ObstacleMemory`](crate::ObstacleMemory).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Seen {
    /// Moved to the floor's end at a pane: a wall-labelled point, in a column whose floor ends at
    /// a wall-labelled pixel.
    Pane,
    /// A wall or a static obstacle where depth placed it (not moved).
    Surface,
    /// Anything else: the floor, people, doors, what was moved to a door or an obstacle.
    Other,
}

/// A panorama's cloud with ground contact, and what the
/// [`ObstacleMemory`](crate::ObstacleMemory) needs of it.
pub(crate) struct Contacted {
    pub cloud: VmPointCloud,
    /// Per point of the cloud: what the memory may keep of it.
    pub seen: Vec<Seen>,
    /// Per column: the horizontal distance of its farthest floor pixel, m (`0` without floor).
    pub floor_seen: [f32; COLS],
}

impl Contacted {
    pub fn of(vm: &VisualMemory, contact: Option<GroundContact>) -> Self {
        let range = vm.channel(CHANNEL_RANGE);
        let semantic = vm.channel(CHANNEL_SEMANTIC);
        let wall = SemanticClass::Wall.index();
        let obstacle = SemanticClass::Obstacle.index();
        // Each row is one elevation.
        let cos_el: Vec<f32> = (0..ROWS).map(|row| row_elevation(row).cos()).collect();
        // Per column: the floor's farthest pixel (horizontal distance), how far the floor could
        // go on unseen before the next row up, whose ray met something else (a standing surface
        // beyond that bound was seen through what stands at the floor's end), and whether that
        // is labelled wall. Where the next row up holds nothing, the memory has no view of where
        // the floor stops (a lone floor pixel below the camera's field of view, kept from another
        // keyframe), and the column has no floor end.
        let mut floor_end = [(f32::INFINITY, f32::INFINITY, false); COLS];
        let mut floor_seen = [0f32; COLS];
        if contact.is_some() {
            for (col, end) in floor_end.iter_mut().enumerate() {
                let farthest = (ROWS / 2..ROWS)
                    .filter(|&row| {
                        let i = row * COLS + col;
                        range[i] > 0.0 && GroundContact::is_floor(semantic[i] as u8)
                    })
                    .map(|row| (range[row * COLS + col] * cos_el[row], row))
                    .max_by(|a, b| a.0.total_cmp(&b.0));
                floor_seen[col] = farthest.map_or(0.0, |f| f.0);
                if let Some((h, row)) =
                    farthest.filter(|&(_, row)| row > 0 && range[(row - 1) * COLS + col] > 0.0)
                {
                    let floor_z = range[row * COLS + col] * row_elevation(row).sin();
                    let above = row_elevation(row - 1);
                    let bound = if above < 0.0 { floor_z / above.tan() } else { f32::INFINITY };
                    *end = (h, bound, semantic[(row - 1) * COLS + col] as u8 == wall);
                }
            }
        }
        let margin = contact.map_or(f32::INFINITY, |c| c.margin_m);
        let mut cloud = VmPointCloud::default();
        let mut seen = Vec::new();
        for (row, &cos) in cos_el.iter().enumerate() {
            for (col, &(end, bound, pane)) in floor_end.iter().enumerate() {
                let i = row * COLS + col;
                if range[i] <= 0.0 {
                    continue;
                }
                let class = semantic[i] as u8;
                let moved = GroundContact::stands(class) && range[i] * cos > bound + margin;
                let r = if moved { end / cos } else { range[i] };
                let p = pixel_direction(row, col) * r;
                cloud.push([p.x, p.y, p.z], class);
                seen.push(if moved {
                    if pane && class == wall { Seen::Pane } else { Seen::Other }
                } else if class == wall || class == obstacle {
                    Seen::Surface
                } else {
                    Seen::Other
                });
            }
        }
        Self { cloud, seen, floor_seen }
    }
}

/// Ground contact, for the collision test's view of the VM: a wall, a door or an obstacle stands
/// on the floor, so none is farther than where the floor seen in its panorama column ends. A
/// standing surface seen beyond that (by more than `margin_m`, horizontally) was seen through
/// something standing there that depth does not return: a glass pane (depth sees the room
/// behind it, the segmenter labels the pane), and its point is moved back along its ray to the
/// floor's end, where the pane meets the floor. Where the floor goes on, through a doorway or
/// under a table, nothing moves; nor where no floor is seen in the column, nor where its end is
/// not seen (the row above the floor's farthest pixel holds nothing: a lone floor pixel at the
/// bottom of the panorama, kept from another keyframe, with the floor beyond it outside every
/// view), nor where the segmenter labels the pane as what lies behind it (the floor behind is
/// then floor). Only the obstacle index sees the moved points: the panorama the model is
/// conditioned on is the paper's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundContact {
    /// How far beyond the floor's end a standing surface must lie to be moved, m (`0.5`: depth
    /// noise at the far end of the floor, and a skirting board).
    pub margin_m: f32,
    /// Whether the panes found are remembered in the world frame beyond the keyframes
    /// ([`ObstacleMemory`](crate::ObstacleMemory); `true`, since the thirteenth round of
    /// `docs/attribution.md`; `false`: each panorama on its own).
    pub pane_memory: bool,
    /// Whether the memory also keeps the walls and static obstacles seen where depth placed them
    /// close by, forgotten once the newest frame sees past one
    /// ([`ObstacleMemory`](crate::ObstacleMemory); needs `pane_memory`; `true`, since the
    /// fourteenth round of `docs/attribution.md`).
    pub obstacle_memory: bool,
}

impl GroundContact {
    /// The stack's (see the fields).
    pub const DEFAULT: Self = Self { margin_m: 0.5, pane_memory: true, obstacle_memory: true };
}

impl Default for GroundContact {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl GroundContact {
    /// Floor: ground and rough ground.
    fn is_floor(class: u8) -> bool {
        class == SemanticClass::Ground.index() || class == SemanticClass::RoughGround.index()
    }

    /// What stands on the floor and is moved: walls, doors and static obstacles (not people,
    /// who move, nor stairs or what the segmenter could not label).
    fn stands(class: u8) -> bool {
        [SemanticClass::Wall, SemanticClass::Door, SemanticClass::Obstacle].iter().any(|c| c.index() == class)
    }

    /// Checks the margin.
    pub fn validate(&self) -> Result<()> {
        if !(self.margin_m.is_finite() && self.margin_m >= 0.0) {
            return Err(VmError::Config {
                field: "ground_contact.margin_m",
                value: self.margin_m.to_string(),
                reason: "finite, >= 0",
            });
        }
        Ok(())
    }
}

/// The paper's collision test at a point: query the `neighbours` nearest cloud points; a collision
/// when more than `max_within` of them lie within `radius`. With a [`Footprint`] the same test
/// runs in the plane, over the points at the heights the robot's body spans: a disc of `radius`
/// around the path instead of a ball at the rig's height (which a desk top 0.6 m below never
/// meets).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionQuery {
    /// Nearest points queried (`20`).
    pub neighbours: usize,
    /// Radius, metres (`0.16`).
    pub radius: f32,
    /// A collision needs strictly more than this many points within the radius (`10`).
    pub max_within: usize,
    /// The body's height band for the planar test (`None`: the paper's test in 3D).
    pub footprint: Option<Footprint>,
}

impl Default for CollisionQuery {
    fn default() -> Self {
        Self { neighbours: 20, radius: 0.16, max_within: 10, footprint: None }
    }
}

/// The heights the robot's body spans, relative to the rig (the egocentric frame's z = 0), m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    /// Lowest, m (`-1.05`: the bench G1's rig is about 1.19 m above the floor, and what lies lower
    /// than about 0.14 m, a rail or a threshold, the legs step over).
    pub bottom: f32,
    /// Highest, m (`0.21`: the top of the G1 at about 1.4 m).
    pub top: f32,
}

impl Footprint {
    /// The bench G1's band (see the fields).
    pub const DEFAULT: Self = Self { bottom: -1.05, top: 0.21 };
}

impl Default for Footprint {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl CollisionQuery {
    /// Checks the ranges of every field.
    pub fn validate(&self) -> Result<()> {
        if self.neighbours == 0 || self.max_within >= self.neighbours {
            return Err(VmError::Config {
                field: "collision.neighbours/max_within",
                value: format!("{}/{}", self.neighbours, self.max_within),
                reason: "need 0 <= max_within < neighbours",
            });
        }
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(VmError::Config {
                field: "collision.radius",
                value: self.radius.to_string(),
                reason: "positive and finite",
            });
        }
        if let Some(f) = self.footprint
            && !(f.bottom.is_finite() && f.top.is_finite() && f.bottom < f.top)
        {
            return Err(VmError::Config {
                field: "collision.footprint",
                value: format!("{}..{}", f.bottom, f.top),
                reason: "finite, bottom below top",
            });
        }
        Ok(())
    }
}

/// A KD-tree over the cloud points of the chosen classes (in the plane, within the body's heights,
/// for a footprint query).
#[derive(Debug)]
pub struct ObstacleIndex {
    tree: Option<ImmutableKdTree<f32, 3>>,
    plane: Option<ImmutableKdTree<f32, 2>>,
    len: usize,
    query: CollisionQuery,
    neighbours: NonZeroUsize,
}

impl ObstacleIndex {
    /// Indexes the points of `cloud` whose class is in `classes`.
    pub fn new(cloud: &VmPointCloud, classes: ClassSet, query: CollisionQuery) -> Result<Self> {
        query.validate()?;
        let points = cloud.points.iter().zip(&cloud.classes).filter(|(_, c)| classes.contains_index(**c));
        let neighbours = NonZeroUsize::new(query.neighbours).unwrap_or(NonZeroUsize::MIN);
        if let Some(f) = query.footprint {
            let flat: Vec<[f32; 2]> = points
                .filter(|(p, _)| (f.bottom..=f.top).contains(&p[2]))
                .map(|(p, _)| [p[0], p[1]])
                .collect();
            let plane = if flat.is_empty() { None } else { ImmutableKdTree::new_from_slice(&flat).ok() };
            return Ok(Self { tree: None, plane, len: flat.len(), query, neighbours });
        }
        let points: Vec<[f32; 3]> = points.map(|(p, _)| *p).collect();
        let tree = if points.is_empty() { None } else { ImmutableKdTree::new_from_slice(&points).ok() };
        Ok(Self { tree, plane: None, len: points.len(), query, neighbours })
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no point is indexed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Squared distances of the nearest `neighbours` points to `p`, in no particular order
    /// (egocentric frame; in the plane for a footprint query, whatever `p`'s height).
    fn nearest_squared(&self, p: &Point3) -> Vec<f32> {
        if let Some(plane) = &self.plane {
            plane
                .query(&[p.x, p.y])
                .nearest_n::<SquaredEuclidean<f32>>(self.neighbours)
                .execute()
                .iter()
                .map(|n| n.distance)
                .collect()
        } else if let Some(tree) = &self.tree {
            tree.query(&[p.x, p.y, p.z])
                .nearest_n::<SquaredEuclidean<f32>>(self.neighbours)
                .execute()
                .iter()
                .map(|n| n.distance)
                .collect()
        } else {
            Vec::new()
        }
    }

    /// Number of the nearest `neighbours` points within the radius of `p` (egocentric frame; in
    /// the plane for a footprint query, whatever `p`'s height).
    pub fn count_within(&self, p: &Point3) -> usize {
        let r2 = self.query.radius * self.query.radius;
        self.nearest_squared(p).iter().filter(|d| **d <= r2).count()
    }

    /// The query's clearance at `p`, m: the distance to the `max_within + 1`-th nearest point, so
    /// that `p` [collides](Self::collides) exactly when its clearance is within the radius
    /// (infinite with fewer points than that).
    pub fn clearance(&self, p: &Point3) -> f32 {
        let mut d = self.nearest_squared(p);
        if d.len() <= self.query.max_within {
            return f32::INFINITY;
        }
        // Only here is the ordering paid: count_within, on the collision filter's hot path,
        // needs none.
        d.select_nth_unstable_by(self.query.max_within, f32::total_cmp).1.sqrt()
    }

    /// The query this index answers.
    pub fn query(&self) -> &CollisionQuery {
        &self.query
    }

    /// Whether `p` collides.
    pub fn collides(&self, p: &Point3) -> bool {
        self.count_within(p) > self.query.max_within
    }

    /// Index of the first colliding point of a path; every later step counts as collided too.
    pub fn first_collision(&self, path: impl IntoIterator<Item = Point3>) -> Option<usize> {
        path.into_iter().position(|p| self.collides(&p))
    }

    /// Number of leading collision-free steps of a path (the paper's collision-free score counts
    /// these).
    pub fn collision_free_steps(&self, path: impl IntoIterator<Item = Point3>) -> usize {
        let mut steps = 0;
        for p in path {
            if self.collides(&p) {
                break;
            }
            steps += 1;
        }
        steps
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use egonav_core::SemanticClass;

    /// A wall of points in the plane x = 2, 5 mm apart, labelled `class`.
    fn wall(class: SemanticClass) -> VmPointCloud {
        let mut cloud = VmPointCloud::default();
        for i in -40..=40 {
            for j in -40..=40 {
                cloud.points.push([2.0, i as f32 * 0.005, j as f32 * 0.005]);
                cloud.classes.push(class.index());
            }
        }
        cloud
    }

    #[test]
    fn twenty_nearest_more_than_ten_within_16_cm() {
        let index =
            ObstacleIndex::new(&wall(SemanticClass::Wall), ClassSet::ALL, CollisionQuery::default()).unwrap();
        assert!(index.collides(&Point3::new(1.9, 0.0, 0.0)), "10 cm from a dense wall");
        assert!(!index.collides(&Point3::new(1.8, 0.0, 0.0)), "20 cm from it");
        let path = (0..10).map(|k| Point3::new(1.0 + 0.1 * k as f32, 0.0, 0.0));
        assert_eq!(index.first_collision(path.clone()), Some(9));
        assert_eq!(index.collision_free_steps(path), 9);
    }

    /// The clearance is the distance at which the density test starts to collide: 11 points in
    /// a column 0.5 m away, so the 11th nearest is at 0.5 m in the plane.
    #[test]
    fn clearance_is_where_the_density_test_turns() {
        let mut cloud = VmPointCloud::default();
        for k in 0..11 {
            cloud.points.push([0.5, 0.0, -0.5 + 0.05 * k as f32]);
            cloud.classes.push(SemanticClass::Obstacle.index());
        }
        let query = CollisionQuery {
            radius: 0.3,
            footprint: Some(Footprint::default()),
            ..CollisionQuery::default()
        };
        let index = ObstacleIndex::new(&cloud, ClassSet::ALL, query).unwrap();
        assert!((index.clearance(&Point3::origin()) - 0.5).abs() < 1e-6);
        assert!((index.clearance(&Point3::new(0.25, 0.0, 0.0)) - 0.25).abs() < 1e-6);
        assert!(
            index.collides(&Point3::new(0.25, 0.0, 0.0)) && !index.collides(&Point3::new(0.15, 0.0, 0.0))
        );
        cloud.points.pop();
        cloud.classes.pop();
        let ten = ObstacleIndex::new(&cloud, ClassSet::ALL, query).unwrap();
        assert_eq!(ten.clearance(&Point3::new(0.5, 0.0, 0.0)), f32::INFINITY, "ten points never collide");
    }

    #[test]
    fn ten_points_are_not_a_collision_eleven_are() {
        let mut cloud = VmPointCloud::default();
        for k in 0..11 {
            cloud.points.push([0.0, 0.0, 0.01 * k as f32]);
            cloud.classes.push(SemanticClass::Obstacle.index());
        }
        let origin = Point3::origin();
        let eleven = ObstacleIndex::new(&cloud, ClassSet::ALL, CollisionQuery::default()).unwrap();
        assert!(eleven.collides(&origin));
        cloud.points.pop();
        cloud.classes.pop();
        let ten = ObstacleIndex::new(&cloud, ClassSet::ALL, CollisionQuery::default()).unwrap();
        assert!(!ten.collides(&origin));
    }

    /// A desk top 0.6 m below the rig: the paper's ball at the rig's height passes over it, the
    /// footprint's disc does not; a rail below the body's band is stepped over.
    #[test]
    fn the_footprint_meets_what_lies_below_the_rig() {
        let mut desk = VmPointCloud::default();
        for i in -20..=20 {
            for j in -20..=20 {
                desk.points.push([2.0 + i as f32 * 0.01, j as f32 * 0.01, -0.6]);
                desk.classes.push(SemanticClass::Obstacle.index());
            }
        }
        let over = Point3::new(2.0, 0.0, 0.0);
        let paper = ObstacleIndex::new(&desk, ClassSet::ALL, CollisionQuery::default()).unwrap();
        assert!(!paper.collides(&over));
        let query =
            CollisionQuery { radius: 0.3, footprint: Some(Footprint::default()), ..Default::default() };
        let body = ObstacleIndex::new(&desk, ClassSet::ALL, query).unwrap();
        assert!(body.collides(&over));
        assert!(body.collides(&Point3::new(1.55, 0.0, 0.0)), "25 cm short of its edge: the disc reaches it");
        assert!(!body.collides(&Point3::new(1.4, 0.0, 0.0)), "40 cm short of its edge");
        let rail = VmPointCloud {
            points: desk.points.iter().map(|p| [p[0], p[1], -1.12]).collect(),
            classes: desk.classes.clone(),
        };
        assert!(!ObstacleIndex::new(&rail, ClassSet::ALL, query).unwrap().collides(&over));
        let upside_down = CollisionQuery { footprint: Some(Footprint { bottom: 0.2, top: -0.2 }), ..query };
        assert!(ObstacleIndex::new(&desk, ClassSet::ALL, upside_down).is_err());
    }

    #[test]
    fn class_filter_excludes_doors() {
        let doors =
            ObstacleIndex::new(&wall(SemanticClass::Door), ClassSet::STATIC, CollisionQuery::default())
                .unwrap();
        assert!(doors.is_empty());
        assert!(!doors.collides(&Point3::new(2.0, 0.0, 0.0)));
        let all =
            ObstacleIndex::new(&wall(SemanticClass::Door), ClassSet::OBSTACLES, CollisionQuery::default())
                .unwrap();
        assert!(all.collides(&Point3::new(2.0, 0.0, 0.0)));
        let bad = CollisionQuery { max_within: 20, ..Default::default() };
        assert!(ObstacleIndex::new(&VmPointCloud::default(), ClassSet::ALL, bad).is_err());
    }
    /// A panorama cast by hand: a floor 1.19 m below the rig, a wall `wall_x` ahead (the plane
    /// x = `wall_x`, labelled wall), and, if given, a glass pane at x = `glass_x` that depth sees
    /// through and the segmenter labels wall; every ray with x > 0 that meets one of them.
    pub(crate) fn cast(wall_x: f32, glass_x: Option<f32>) -> VisualMemory {
        use crate::panorama::{CHANNEL_RANGE, CHANNEL_SEMANTIC, CHANNELS};
        let n = ROWS * COLS;
        let mut data = vec![0f32; CHANNELS * n];
        for row in 0..ROWS {
            for col in 0..COLS {
                let d = pixel_direction(row, col);
                if d.x <= 0.05 {
                    continue;
                }
                let t_wall = wall_x / d.x;
                let t_floor = if d.z < 0.0 { -1.19 / d.z } else { f32::INFINITY };
                let (t, mut class) = if t_floor < t_wall {
                    (t_floor, SemanticClass::Ground)
                } else {
                    (t_wall, SemanticClass::Wall)
                };
                if let Some(g) = glass_x
                    && g / d.x < t
                {
                    class = SemanticClass::Wall;
                }
                if t < 10.0 {
                    data[CHANNEL_RANGE * n + row * COLS + col] = t;
                    data[CHANNEL_SEMANTIC * n + row * COLS + col] = f32::from(class.index());
                }
            }
        }
        VisualMemory::from_tensor(data, egonav_core::math::Isometry3::identity()).unwrap()
    }

    /// Points of `vm` that ground contact with `margin_m` moves, among those `keep` picks.
    fn moved_cloud_count(vm: &VisualMemory, margin_m: f32, keep: impl Fn(&[f32; 3]) -> bool) -> usize {
        let moved =
            VmPointCloud::from_vm_with(vm, Some(GroundContact { margin_m, ..GroundContact::DEFAULT }));
        let plain = VmPointCloud::from_vm(vm);
        moved.points.iter().zip(&plain.points).filter(|(p, q)| keep(q) && p != q).count()
    }

    #[test]
    fn ground_contact_puts_a_glass_pane_where_the_floor_ends() {
        let query = CollisionQuery {
            radius: 0.3,
            footprint: Some(Footprint::default()),
            ..CollisionQuery::default()
        };
        let index = |vm: &VisualMemory, contact| {
            ObstacleIndex::new(&VmPointCloud::from_vm_with(vm, contact), ClassSet::OBSTACLES, query).unwrap()
        };
        let on = Some(GroundContact::default());
        // Glass at 2 m before a wall at 5 m: the paper's cloud holds the wall alone, 0.2 m before
        // the pane is free; with ground contact the pane is there, and 0.5 m before it is free.
        let glass = cast(5.0, Some(2.0));
        assert!(!index(&glass, None).collides(&Point3::new(1.8, 0.0, 0.0)));
        assert!(index(&glass, None).collides(&Point3::new(4.8, 0.0, 0.0)));
        assert!(index(&glass, on).collides(&Point3::new(1.8, 0.0, 0.0)));
        assert!(!index(&glass, on).collides(&Point3::new(1.5, 0.0, 0.0)));
        let moved = VmPointCloud::from_vm_with(&glass, on);
        let nearest = moved
            .points
            .iter()
            .zip(&moved.classes)
            .filter(|(p, c)| **c == SemanticClass::Wall.index() && p[1].abs() < 0.05 && p[2] > -1.0)
            .map(|(p, _)| p[0])
            .fold(f32::INFINITY, f32::min);
        assert!((nearest - 2.0).abs() < 0.1, "the pane's points at x = {nearest}");
        // A wall where the floor ends moves nowhere: the same cloud either way.
        let wall = cast(2.0, None);
        let (a, b) = (VmPointCloud::from_vm_with(&wall, on), VmPointCloud::from_vm(&wall));
        assert!(a == b, "{} points moved", a.points.iter().zip(&b.points).filter(|(p, q)| p != q).count());
        // Nor does anything in the columns ahead (within 10°, where pane and wall lie 3.0 to 3.05 m
        // apart) with a margin wider than that.
        let ahead = |p: &[f32; 3]| p[1].abs() < p[0] * 10f32.to_radians().tan();
        assert_eq!(moved_cloud_count(&glass, 3.5, ahead), 0);
        let moved = moved_cloud_count(&glass, 0.5, ahead);
        assert!(moved > 100, "{moved} points moved ahead with the default margin");
        // Where the floor's end is not seen, nothing moves: the same wall with the floor's rows
        // empty but the lowest 15 (floor within 0.3 m of the robot, the rest outside every
        // view) once moved the wall onto the robot, where those pixels' floor "ended".
        let wall = cast(5.0, None);
        let mut data = wall.as_tensor().to_vec();
        for row in ROWS / 2..ROWS - 15 {
            for col in 0..COLS {
                if wall.class(row, col) == SemanticClass::Ground.index() {
                    data[CHANNEL_RANGE * ROWS * COLS + row * COLS + col] = 0.0;
                }
            }
        }
        let lone = VisualMemory::from_tensor(data, egonav_core::math::Isometry3::identity()).unwrap();
        assert_eq!(moved_cloud_count(&lone, 0.5, |_| true), 0);
        assert!(!index(&lone, on).collides(&Point3::new(0.3, 0.0, 0.0)));
        assert!(GroundContact { margin_m: f32::NAN, ..GroundContact::DEFAULT }.validate().is_err());
        assert!(GroundContact { margin_m: -0.1, ..GroundContact::DEFAULT }.validate().is_err());
    }
}
