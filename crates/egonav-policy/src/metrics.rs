//! The offline metrics of the paper's Table I, as pure functions of trajectories.
//!
//! All trajectories are `[steps, 9]` in the egocentric frame at the present (origin = where the
//! walker is now), steps 0.05 s apart; positions are compared in 3D, in metres.
//!
//! - **Collision-free score** (CFS): the VM is re-projected to a point cloud, the points of the
//!   static classes (ground, stairs, walls, rough ground; not doors or movable objects) indexed
//!   in a KD-tree; a step collides when more than 10 of its 20 nearest points lie within 16 cm;
//!   the first collision marks every later step as collided. The score of a trajectory is
//!   100 × (leading collision-free steps) / steps; a row's score is the mean over all its
//!   trajectories (every drawn sample of every window).
//! - **Smoothness**: speeds `V_i = |p_i − p_{i−1}| / dt` for i = 1…N (p_0 = the origin, the
//!   present) and accelerations `a_i = (V_i − V_{i−1}) / dt` for i = 2…N, of the prediction and
//!   of the ground truth; the error is `Σ_{i=2…N} (|V_i − V̂_i| + |a_i − â_i|) / (N − 1)`; a row's
//!   smoothness is 1 / (mean error over all its trajectories): ∞ for the ground truth itself.
//! - **Best of 1** (ADE): mean over steps of the distance between the first drawn sample and the
//!   ground truth; **Best of K** (minADE-K): the smallest ADE among the first K samples. Both are
//!   averaged over windows.

use egonav_core::Trajectory;
use egonav_core::math::Point3;
use egonav_vm::ObstacleIndex;

/// The step period of every trajectory, s (20 Hz).
pub const DT: f64 = 0.05;

fn points(t: &Trajectory) -> Vec<Point3> {
    t.positions().collect()
}

/// 100 × (leading collision-free steps) / steps, for a path whose first collision is at step
/// `first_collision` (`None`: none). An empty path scores 100.
pub fn collision_free_fraction(first_collision: Option<usize>, steps: usize) -> f64 {
    if steps == 0 {
        return 100.0;
    }
    100.0 * first_collision.unwrap_or(steps).min(steps) as f64 / steps as f64
}

/// The collision-free score of one trajectory against an obstacle index (build it over the
/// static classes, `ClassSet::STATIC`, with the paper's query, the default `CollisionQuery`).
pub fn collision_free_score(index: &ObstacleIndex, trajectory: &Trajectory) -> f64 {
    collision_free_fraction(index.first_collision(trajectory.positions()), trajectory.steps())
}

/// Average displacement error between two trajectories of the same length (`None` otherwise or
/// when empty).
pub fn ade(prediction: &Trajectory, truth: &Trajectory) -> Option<f64> {
    let (p, t) = (points(prediction), points(truth));
    if p.len() != t.len() || p.is_empty() {
        return None;
    }
    Some(p.iter().zip(&t).map(|(a, b)| f64::from((a - b).norm())).sum::<f64>() / p.len() as f64)
}

/// minADE-K: the smallest ADE among the first `k` predictions (`None` if there are none or the
/// lengths differ).
pub fn min_ade(predictions: &[Trajectory], truth: &Trajectory, k: usize) -> Option<f64> {
    predictions
        .iter()
        .take(k)
        .map(|p| ade(p, truth))
        .try_fold(None, |best: Option<f64>, a| a.map(|a| Some(best.map_or(a, |b| b.min(a)))))?
}

/// Speeds `|p_i − p_{i−1}| / dt` for i = 1…N, starting from the origin (the present).
pub fn speeds(trajectory: &Trajectory, dt: f64) -> Vec<f64> {
    let mut prev = Point3::origin();
    points(trajectory)
        .into_iter()
        .map(|p| {
            let v = f64::from((p - prev).norm()) / dt;
            prev = p;
            v
        })
        .collect()
}

/// The smoothness error of a prediction against the ground truth (see the module doc); `None`
/// when the lengths differ or there are fewer than 2 steps.
pub fn smoothness_error(prediction: &Trajectory, truth: &Trajectory, dt: f64) -> Option<f64> {
    let (v, w) = (speeds(prediction, dt), speeds(truth, dt));
    if v.len() != w.len() || v.len() < 2 {
        return None;
    }
    let sum: f64 = (1..v.len())
        .map(|i| {
            let (a, b) = ((v[i] - v[i - 1]) / dt, (w[i] - w[i - 1]) / dt);
            (v[i] - w[i]).abs() + (a - b).abs()
        })
        .sum();
    Some(sum / (v.len() - 1) as f64)
}

/// One row of Table I.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableRow {
    /// Collision-free score, % (higher is better).
    pub collision: f64,
    /// Smoothness (higher is better; ∞ = identical to the ground truth).
    pub smoothness: f64,
    /// Best of 1 (ADE), m.
    pub best_of_1: f64,
    /// Best of K (minADE-K), m; `None` for a row with fewer than K samples per window.
    pub best_of_k: Option<f64>,
    /// Windows evaluated.
    pub windows: usize,
}

/// Accumulates a row over windows.
#[derive(Debug, Clone, Default)]
pub struct RowAccumulator {
    k: usize,
    cfs_sum: f64,
    trajectories: usize,
    smooth_sum: f64,
    smooth_n: usize,
    ade1_sum: f64,
    min_ade_sum: f64,
    min_ade_windows: usize,
    windows: usize,
}

impl RowAccumulator {
    /// A row whose Best of K uses the first `k` samples of each window.
    pub fn new(k: usize) -> Self {
        Self { k, ..Self::default() }
    }

    /// Adds one window: its predictions (at least one; the first is the Best-of-1 draw), the
    /// ground-truth future and the window's static obstacle index. Predictions whose length
    /// differs from the truth's are an error naming their index.
    pub fn add(
        &mut self,
        index: &ObstacleIndex,
        predictions: &[Trajectory],
        truth: &Trajectory,
    ) -> Result<(), String> {
        let first = predictions.first().ok_or("a window without predictions")?;
        for (i, p) in predictions.iter().enumerate() {
            if p.steps() != truth.steps() {
                return Err(format!(
                    "prediction {i} has {} steps, the ground truth {}",
                    p.steps(),
                    truth.steps()
                ));
            }
            self.cfs_sum += collision_free_score(index, p);
            self.trajectories += 1;
            if let Some(e) = smoothness_error(p, truth, DT) {
                self.smooth_sum += e;
                self.smooth_n += 1;
            }
        }
        self.ade1_sum += ade(first, truth).ok_or("empty trajectories")?;
        if predictions.len() >= self.k
            && let Some(m) = min_ade(predictions, truth, self.k)
        {
            self.min_ade_sum += m;
            self.min_ade_windows += 1;
        }
        self.windows += 1;
        Ok(())
    }

    /// The row (`None` before any window).
    pub fn finish(&self) -> Option<TableRow> {
        if self.windows == 0 {
            return None;
        }
        let mean_err = self.smooth_sum / self.smooth_n.max(1) as f64;
        Some(TableRow {
            collision: self.cfs_sum / self.trajectories as f64,
            smoothness: if mean_err > 0.0 { 1.0 / mean_err } else { f64::INFINITY },
            best_of_1: self.ade1_sum / self.windows as f64,
            best_of_k: (self.min_ade_windows == self.windows).then(|| self.min_ade_sum / self.windows as f64),
            windows: self.windows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egonav_core::ClassSet;
    use egonav_core::math::{Isometry3, Translation3, UnitQuaternion};
    use egonav_vm::{CollisionQuery, VmPointCloud};

    /// A straight walk along x: position of step i (1-based) at `f(i)`.
    fn walk(f: impl Fn(usize) -> f32, steps: usize) -> Trajectory {
        let poses: Vec<Isometry3> = (1..=steps)
            .map(|i| Isometry3::from_parts(Translation3::new(f(i), 0.0, 0.0), UnitQuaternion::identity()))
            .collect();
        Trajectory::from_poses(&poses)
    }

    /// An index with a dense blob of 30 static points at x = 0.5 m (steps ≥ ~2 of a 5 cm walk
    /// reach it only near 0.5 m).
    fn wall_at_half_metre() -> ObstacleIndex {
        let mut cloud = VmPointCloud::default();
        for i in 0..30 {
            cloud.points.push([0.5, 0.001 * i as f32, 0.0]);
            cloud.classes.push(3);
        }
        // Movable points nearer the walk are ignored by the static index.
        for i in 0..30 {
            cloud.points.push([0.1, 0.001 * i as f32, 0.0]);
            cloud.classes.push(5);
        }
        ObstacleIndex::new(&cloud, ClassSet::STATIC, CollisionQuery::default()).unwrap()
    }

    #[test]
    fn collision_free_score_counts_leading_free_steps() {
        assert_eq!(collision_free_fraction(None, 10), 100.0);
        assert_eq!(collision_free_fraction(Some(3), 10), 30.0);
        assert_eq!(collision_free_fraction(Some(0), 4), 0.0);
        let index = wall_at_half_metre();
        // 10 steps of 0.1 m: x = 0.1 … 1.0; within 16 cm of 0.5 m are x = 0.4, 0.5, 0.6 (steps
        // 4, 5, 6 → indices 3, 4, 5): first collision at index 3, later steps all collided.
        let t = walk(|i| 0.1 * i as f32, 10);
        assert_eq!(collision_free_score(&index, &t), 30.0);
        // Walking away never collides.
        let away = walk(|i| -0.1 * i as f32, 10);
        assert_eq!(collision_free_score(&index, &away), 100.0);
    }

    #[test]
    fn ade_and_min_ade_by_hand() {
        let truth = walk(|i| i as f32, 4);
        let off = walk(|i| i as f32 + 0.5, 4);
        let far = walk(|i| 2.0 * i as f32, 4); // errors 1, 2, 3, 4 → 2.5
        assert!((ade(&off, &truth).unwrap() - 0.5).abs() < 1e-9);
        assert!((ade(&far, &truth).unwrap() - 2.5).abs() < 1e-9);
        let preds = vec![far.clone(), off.clone()];
        assert!((min_ade(&preds, &truth, 2).unwrap() - 0.5).abs() < 1e-9);
        assert!((min_ade(&preds, &truth, 1).unwrap() - 2.5).abs() < 1e-9);
        assert!(ade(&walk(|i| i as f32, 3), &truth).is_none());
    }

    #[test]
    fn smoothness_by_hand() {
        // Truth: 1 m/s constant (0.05 m per step). Prediction: 2 m/s constant.
        let truth = walk(|i| 0.05 * i as f32, 5);
        let fast = walk(|i| 0.1 * i as f32, 5);
        let v = speeds(&fast, DT);
        assert!(v.iter().all(|s| (s - 2.0).abs() < 1e-5), "{v:?}");
        // Speed error 1 at every step, no acceleration error → 1.
        assert!((smoothness_error(&fast, &truth, DT).unwrap() - 1.0).abs() < 1e-4);
        // A prediction that stops after step 2: speeds 1, 1, 0, 0, 0 vs 1 ×5.
        // i = 2…5: |V| errors 0, 1, 1, 1; |a| errors 0, 20, 0, 0 → 23 / 4.
        let stop = walk(|i| 0.05 * i.min(2) as f32, 5);
        assert!((smoothness_error(&stop, &truth, DT).unwrap() - 23.0 / 4.0).abs() < 1e-3);
        assert_eq!(smoothness_error(&truth, &truth, DT), Some(0.0));
    }

    #[test]
    fn row_accumulates_windows() {
        let index = wall_at_half_metre();
        let truth = walk(|i| -0.05 * i as f32, 10);
        let mut gt = RowAccumulator::new(1);
        gt.add(&index, std::slice::from_ref(&truth), &truth).unwrap();
        let r = gt.finish().unwrap();
        assert_eq!((r.collision, r.best_of_1, r.best_of_k, r.windows), (100.0, 0.0, Some(0.0), 1));
        assert!(r.smoothness.is_infinite());

        let hit = walk(|i| 0.1 * i as f32, 10); // CFS 30
        let mut row = RowAccumulator::new(2);
        row.add(&index, &[hit.clone(), truth.clone()], &truth).unwrap();
        let r = row.finish().unwrap();
        assert!((r.collision - 65.0).abs() < 1e-9);
        assert!(r.best_of_1 > 0.0 && r.best_of_k == Some(0.0));
        // Too few samples for K: no Best of K; a length mismatch is refused.
        let mut few = RowAccumulator::new(15);
        few.add(&index, std::slice::from_ref(&hit), &truth).unwrap();
        assert_eq!(few.finish().unwrap().best_of_k, None);
        assert!(few.add(&index, &[walk(|i| i as f32, 3)], &truth).is_err());
        assert!(RowAccumulator::new(1).finish().is_none());
    }
}
