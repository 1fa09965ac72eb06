//! Pinhole intrinsics and the camera's mount on the rig.

use crate::math::{Isometry3, Point3, Real, Rotation3, UnitQuaternion};
use crate::{CoreError, Result};

/// Rotation `body_from_optical`: camera optical frame (x right, y down, z forward) to the body
/// frame (x forward, y left, z up): `x_b = z_c`, `y_b = −x_c`, `z_b = −y_c`.
pub fn body_from_optical() -> UnitQuaternion {
    let m = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// Pinhole intrinsics of an undistorted (rectified) image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeIntrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: Real,
    /// Focal length along y, pixels.
    pub fy: Real,
    /// Principal point x, pixels (pixel centres at integer + 0.5).
    pub cx: Real,
    /// Principal point y, pixels.
    pub cy: Real,
}

impl PinholeIntrinsics {
    /// Checked constructor: positive size and focal lengths, finite principal point.
    pub fn new(width: u32, height: u32, fx: Real, fy: Real, cx: Real, cy: Real) -> Result<Self> {
        let this = Self { width, height, fx, fy, cx, cy };
        this.validate()?;
        Ok(this)
    }

    /// Intrinsics of a centred camera with the given horizontal field of view (radians).
    pub fn from_hfov(width: u32, height: u32, hfov: Real) -> Result<Self> {
        let fx = width as Real / 2.0 / (hfov / 2.0).tan();
        Self::new(width, height, fx, fx, width as Real / 2.0, height as Real / 2.0)
    }

    /// A D455-like depth stream (≈ 87° × 58°) at `width` × `height` (424×240 or 848×480).
    pub fn d455(width: u32, height: u32) -> Self {
        let fx = width as Real / 2.0 / (87.0_f32.to_radians() / 2.0).tan();
        let fy = height as Real / 2.0 / (58.0_f32.to_radians() / 2.0).tan();
        Self { width, height, fx, fy, cx: width as Real / 2.0, cy: height as Real / 2.0 }
    }

    /// Checks the invariants.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(CoreError::InvalidValue {
                what: "image size",
                value: format!("{}x{}", self.width, self.height),
            });
        }
        for (what, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(CoreError::InvalidValue { what, value: v.to_string() });
            }
        }
        for (what, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(CoreError::InvalidValue { what, value: v.to_string() });
            }
        }
        Ok(())
    }

    /// Number of pixels.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Horizontal field of view, radians.
    pub fn hfov(&self) -> Real {
        2.0 * (self.width as Real / 2.0 / self.fx).atan()
    }

    /// The point in the optical frame seen at pixel centre (`u`, `v`) at z-depth `depth`.
    pub fn unproject(&self, u: u32, v: u32, depth: Real) -> Point3 {
        let x = (u as Real + 0.5 - self.cx) / self.fx * depth;
        let y = (v as Real + 0.5 - self.cy) / self.fy * depth;
        Point3::new(x, y, depth)
    }

    /// The pixel (continuous coordinates) where a point in the optical frame projects, or `None`
    /// behind the camera.
    pub fn project(&self, p_in_optical: &Point3) -> Option<(Real, Real)> {
        (p_in_optical.z > 0.0).then(|| {
            (
                self.fx * p_in_optical.x / p_in_optical.z + self.cx,
                self.fy * p_in_optical.y / p_in_optical.z + self.cy,
            )
        })
    }

    /// The same camera with the image scaled by `factor` (for example 0.5 for 848×480 → 424×240).
    pub fn scaled(&self, factor: Real) -> Self {
        Self {
            width: (self.width as Real * factor).round() as u32,
            height: (self.height as Real * factor).round() as u32,
            fx: self.fx * factor,
            fy: self.fy * factor,
            cx: self.cx * factor,
            cy: self.cy * factor,
        }
    }
}

/// Where a camera sits on the rig: `rig_from_optical` maps points in the camera's optical frame
/// into the rig (body) frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraMount {
    /// Transform from the camera optical frame to the rig frame.
    pub rig_from_optical: Isometry3,
}

impl CameraMount {
    /// A camera at `position_in_rig`, looking along the rig's forward axis, pitched down by
    /// `pitch_down` radians (positive tilts the view toward the floor).
    pub fn forward_looking(position_in_rig: nalgebra::Vector3<Real>, pitch_down: Real) -> Self {
        let tilt = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), pitch_down);
        Self { rig_from_optical: Isometry3::from_parts(position_in_rig.into(), tilt * body_from_optical()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vector3;

    #[test]
    fn optical_axes_map_to_body_axes() {
        let r = body_from_optical();
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-6, "optical forward is body forward");
        assert!((r * Vector3::x() + Vector3::y()).norm() < 1e-6, "optical right is body -y");
        assert!((r * Vector3::y() + Vector3::z()).norm() < 1e-6, "optical down is body -z");
    }

    #[test]
    fn project_inverts_unproject() {
        let k = PinholeIntrinsics::d455(424, 240);
        let p = k.unproject(100, 30, 2.5);
        let (u, v) = k.project(&p).unwrap();
        assert!((u - 100.5).abs() < 1e-3 && (v - 30.5).abs() < 1e-3);
        assert!((k.hfov().to_degrees() - 87.0).abs() < 1e-3);
        assert!(PinholeIntrinsics::new(0, 10, 1.0, 1.0, 0.0, 0.0).is_err());
        assert!(PinholeIntrinsics::new(10, 10, f32::NAN, 1.0, 0.0, 0.0).is_err());
    }

    #[test]
    fn pitched_mount_looks_down() {
        let mount = CameraMount::forward_looking(Vector3::new(0.1, 0.0, 0.0), 0.3);
        let forward_in_rig = mount.rig_from_optical.rotation * Vector3::z();
        assert!(forward_in_rig.z < -0.29 && forward_in_rig.x > 0.9, "{forward_in_rig:?}");
    }
}
