//! k-means on 2-D points, deterministic: maximin initialisation (the point nearest the mean, then
//! repeatedly the point farthest from the chosen centres), then Lloyd iterations until no point
//! changes cluster. Ties go to the lower index, so the same input always gives the same clusters.

/// The result of [`kmeans`].
#[derive(Clone, Debug, PartialEq)]
pub struct Clustering {
    /// Cluster of each point.
    pub assignment: Vec<usize>,
    /// Centre of each cluster (mean of its points). Clusters that ended empty are removed, so
    /// there may be fewer than asked for (never more than the number of distinct points).
    pub centres: Vec<[f32; 2]>,
}

impl Clustering {
    /// Number of points in each cluster.
    pub fn sizes(&self) -> Vec<usize> {
        let mut sizes = vec![0; self.centres.len()];
        for &a in &self.assignment {
            sizes[a] += 1;
        }
        sizes
    }
}

fn dist2(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn nearest(p: [f32; 2], centres: &[[f32; 2]]) -> usize {
    let mut best = (0, f32::INFINITY);
    for (i, c) in centres.iter().enumerate() {
        let d = dist2(p, *c);
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

/// Clusters `points` into at most `k` groups.
pub fn kmeans(points: &[[f32; 2]], k: usize, iterations: usize) -> Clustering {
    if points.is_empty() || k == 0 {
        return Clustering { assignment: vec![0; points.len()], centres: Vec::new() };
    }
    let n = points.len() as f32;
    let mean = points.iter().fold([0.0, 0.0], |acc, p| [acc[0] + p[0] / n, acc[1] + p[1] / n]);
    let mut centres = vec![points[nearest(mean, points)]];
    while centres.len() < k {
        let mut far = (0, 0.0f32);
        for (i, p) in points.iter().enumerate() {
            let d = centres.iter().map(|c| dist2(*p, *c)).fold(f32::INFINITY, f32::min);
            if d > far.1 {
                far = (i, d);
            }
        }
        if far.1 == 0.0 {
            break; // fewer distinct points than clusters
        }
        centres.push(points[far.0]);
    }
    let mut assignment: Vec<usize> = points.iter().map(|p| nearest(*p, &centres)).collect();
    for _ in 0..iterations {
        let mut sums = vec![[0.0f32, 0.0, 0.0]; centres.len()];
        for (p, &a) in points.iter().zip(&assignment) {
            sums[a][0] += p[0];
            sums[a][1] += p[1];
            sums[a][2] += 1.0;
        }
        for (c, s) in centres.iter_mut().zip(&sums) {
            if s[2] > 0.0 {
                *c = [s[0] / s[2], s[1] / s[2]];
            }
        }
        let next: Vec<usize> = points.iter().map(|p| nearest(*p, &centres)).collect();
        if next == assignment {
            break;
        }
        assignment = next;
    }
    // Remove empty clusters, renumbering in order.
    let mut sizes = vec![0usize; centres.len()];
    assignment.iter().for_each(|&a| sizes[a] += 1);
    let mut renumber = vec![usize::MAX; centres.len()];
    let mut kept = Vec::new();
    for (i, c) in centres.iter().enumerate() {
        if sizes[i] > 0 {
            renumber[i] = kept.len();
            kept.push(*c);
        }
    }
    Clustering { assignment: assignment.iter().map(|&a| renumber[a]).collect(), centres: kept }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_three_separated_groups() {
        let mut points = Vec::new();
        for (cx, cy, n) in [(2.0, 0.0, 30), (1.0, 1.5, 20), (1.0, -1.5, 10)] {
            for i in 0..n {
                let j = i as f32 * 0.01;
                points.push([cx + j, cy - j]);
            }
        }
        let c = kmeans(&points, 3, 25);
        let mut sizes = c.sizes();
        sizes.sort_unstable();
        assert_eq!(sizes, [10, 20, 30]);
        // Points of one group share a cluster.
        assert!(c.assignment[..30].iter().all(|&a| a == c.assignment[0]));
        assert!(c.assignment[30..50].iter().all(|&a| a == c.assignment[30]));
        assert_eq!(c, kmeans(&points, 3, 25), "deterministic");
    }

    #[test]
    fn fewer_points_than_clusters() {
        let c = kmeans(&[[1.0, 1.0], [1.0, 1.0]], 3, 10);
        assert_eq!(c.centres.len(), 1);
        assert_eq!(kmeans(&[], 3, 10).centres.len(), 0);
    }
}
