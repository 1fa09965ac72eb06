//! The trajectory tensor `[steps, 9]`: position x, y, z, then the rotation in ortho6d form (the first
//! two columns of the rotation matrix, Zhou et al. 2019), recovered by Gram-Schmidt.

use crate::math::{Isometry3, Point3, Real, Rotation3, Translation3, UnitQuaternion, Vector3};
use crate::{CoreError, Result};

/// Values per trajectory step.
pub const STEP_WIDTH: usize = 9;

/// Steps of the past and of the future trajectory the predictor sees and draws: 5 s at 20 Hz, so a
/// past or a future is `TRAJECTORY_STEPS × STEP_WIDTH` (100 × 9). Declared once here.
pub const TRAJECTORY_STEPS: usize = 100;

/// The ortho6d encoding of a rotation: its first column, then its second column.
pub fn ortho6d_from_rotation(rotation: &UnitQuaternion) -> [Real; 6] {
    let m = rotation.to_rotation_matrix();
    let m = m.matrix();
    [m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(0, 1)], m[(1, 1)], m[(2, 1)]]
}

/// The rotation closest in the Gram-Schmidt sense to an ortho6d vector; `None` when the two
/// columns are degenerate (zero, parallel or non-finite), as a network output may be.
pub fn rotation_from_ortho6d(v: &[Real; 6]) -> Option<UnitQuaternion> {
    let a = Vector3::new(v[0], v[1], v[2]);
    let b = Vector3::new(v[3], v[4], v[5]);
    let c1 = a.try_normalize(1e-6)?;
    let c2 = (b - c1 * c1.dot(&b)).try_normalize(1e-6)?;
    let c3 = c1.cross(&c2);
    let m = nalgebra::Matrix3::from_columns(&[c1, c2, c3]);
    m.iter()
        .all(|x| x.is_finite())
        .then(|| UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)))
}

/// A sequence of poses as a row-major `[steps, 9]` tensor, in whatever frame its producer says
/// (the stack uses the egocentric frame at the present).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Trajectory {
    data: Vec<Real>,
}

impl Trajectory {
    /// Wraps a row-major `[steps, 9]` buffer.
    pub fn from_tensor(data: Vec<Real>) -> Result<Self> {
        if !data.len().is_multiple_of(STEP_WIDTH) {
            return Err(CoreError::TrajectoryShape { len: data.len() });
        }
        Ok(Self { data })
    }

    /// Encodes poses.
    pub fn from_poses<'a>(poses: impl IntoIterator<Item = &'a Isometry3>) -> Self {
        let mut data = Vec::new();
        for pose in poses {
            let t = pose.translation.vector;
            data.extend_from_slice(&[t.x, t.y, t.z]);
            data.extend_from_slice(&ortho6d_from_rotation(&pose.rotation));
        }
        Self { data }
    }

    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.data.len() / STEP_WIDTH
    }

    /// The row-major tensor.
    pub fn as_tensor(&self) -> &[Real] {
        &self.data
    }

    /// Consumes the trajectory into its tensor.
    pub fn into_tensor(self) -> Vec<Real> {
        self.data
    }

    /// One step's nine values.
    pub fn step(&self, i: usize) -> Option<&[Real; STEP_WIDTH]> {
        self.data.get(i * STEP_WIDTH..(i + 1) * STEP_WIDTH)?.try_into().ok()
    }

    /// The position at step `i`.
    pub fn position(&self, i: usize) -> Option<Point3> {
        let s = self.step(i)?;
        Some(Point3::new(s[0], s[1], s[2]))
    }

    /// The pose at step `i`, decoding the rotation by Gram-Schmidt; `None` if out of range or
    /// degenerate.
    pub fn pose(&self, i: usize) -> Option<Isometry3> {
        let s = self.step(i)?;
        let r = rotation_from_ortho6d(&[s[3], s[4], s[5], s[6], s[7], s[8]])?;
        Some(Isometry3::from_parts(Translation3::new(s[0], s[1], s[2]), r))
    }

    /// All positions.
    pub fn positions(&self) -> impl Iterator<Item = Point3> + '_ {
        self.data.chunks_exact(STEP_WIDTH).map(|s| Point3::new(s[0], s[1], s[2]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn ortho6d_round_trips_random_rotations() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..1000 {
            let axis = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let Some(axis) = nalgebra::Unit::try_new(axis, 1e-3) else { continue };
            let q = UnitQuaternion::from_axis_angle(
                &axis,
                rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
            );
            let back = rotation_from_ortho6d(&ortho6d_from_rotation(&q)).unwrap();
            assert!(q.angle_to(&back) < 1e-3, "{q:?} vs {back:?}");
        }
    }

    #[test]
    fn gram_schmidt_repairs_a_noisy_encoding() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let mut v = ortho6d_from_rotation(&q);
        for i in 0..3 {
            v[3 + i] += 0.3 * v[i]; // second column leans onto the first
        }
        v.iter_mut().take(3).for_each(|x| *x *= 2.0); // first column scaled
        let back = rotation_from_ortho6d(&v).unwrap();
        assert!(q.angle_to(&back) < 1e-4);
        assert!(rotation_from_ortho6d(&[0.0; 6]).is_none());
        assert!(rotation_from_ortho6d(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]).is_none());
        assert!(rotation_from_ortho6d(&[f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]).is_none());
    }

    #[test]
    fn tensor_layout() {
        let poses = [Isometry3::translation(1.0, 2.0, 3.0), Isometry3::rotation(Vector3::z() * 0.5)];
        let traj = Trajectory::from_poses(&poses);
        assert_eq!(traj.steps(), 2);
        assert_eq!(traj.step(0).unwrap(), &[1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        assert!(traj.pose(1).unwrap().rotation.angle_to(&poses[1].rotation) < 1e-5);
        assert!(Trajectory::from_tensor(vec![0.0; 10]).is_err());
        assert!(traj.step(2).is_none());
    }
}
