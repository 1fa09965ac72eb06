//! The VM as a point cloud, and the obstacle index with the paper's collision query.

use std::num::NonZeroUsize;

use egonav_core::ClassSet;
use egonav_core::math::Point3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::panorama::{CHANNEL_RANGE, CHANNEL_SEMANTIC, COLS, ROWS, VisualMemory, pixel_direction};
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
        let range = vm.channel(CHANNEL_RANGE);
        let semantic = vm.channel(CHANNEL_SEMANTIC);
        let mut cloud = Self::default();
        for row in 0..ROWS {
            for col in 0..COLS {
                let i = row * COLS + col;
                if range[i] > 0.0 {
                    let p = pixel_direction(row, col) * range[i];
                    cloud.points.push([p.x, p.y, p.z]);
                    cloud.classes.push(semantic[i] as u8);
                }
            }
        }
        cloud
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
mod tests {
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
}
