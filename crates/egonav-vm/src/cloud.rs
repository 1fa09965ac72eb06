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
/// when more than `max_within` of them lie within `radius`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionQuery {
    /// Nearest points queried (`20`).
    pub neighbours: usize,
    /// Radius, metres (`0.16`).
    pub radius: f32,
    /// A collision needs strictly more than this many points within the radius (`10`).
    pub max_within: usize,
}

impl Default for CollisionQuery {
    fn default() -> Self {
        Self { neighbours: 20, radius: 0.16, max_within: 10 }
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
        Ok(())
    }
}

/// A KD-tree over the cloud points of the chosen classes.
#[derive(Debug)]
pub struct ObstacleIndex {
    tree: Option<ImmutableKdTree<f32, 3>>,
    len: usize,
    query: CollisionQuery,
    neighbours: NonZeroUsize,
}

impl ObstacleIndex {
    /// Indexes the points of `cloud` whose class is in `classes`.
    pub fn new(cloud: &VmPointCloud, classes: ClassSet, query: CollisionQuery) -> Result<Self> {
        query.validate()?;
        let points: Vec<[f32; 3]> = cloud
            .points
            .iter()
            .zip(&cloud.classes)
            .filter(|(_, c)| classes.contains_index(**c))
            .map(|(p, _)| *p)
            .collect();
        let tree = if points.is_empty() { None } else { ImmutableKdTree::new_from_slice(&points).ok() };
        let neighbours = NonZeroUsize::new(query.neighbours).unwrap_or(NonZeroUsize::MIN);
        Ok(Self { tree, len: points.len(), query, neighbours })
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no point is indexed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Number of the nearest `neighbours` points within the radius of `p` (egocentric frame).
    pub fn count_within(&self, p: &Point3) -> usize {
        let Some(tree) = &self.tree else { return 0 };
        let r2 = self.query.radius * self.query.radius;
        tree.query(&[p.x, p.y, p.z])
            .nearest_n::<SquaredEuclidean<f32>>(self.neighbours)
            .execute()
            .iter()
            .filter(|n| n.distance <= r2)
            .count()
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
