//! The sensor rig on the torso: where the chest camera (D455-like) and the odometry sensor
//! (T265-like) sit, read from `robots/g1/rig.toml`.
//!
//! The *rig frame* of the stack (poses, trajectories) is the odometry sensor's frame in body axes
//! (x forward, y left, z up), as in the human data set where the T265 gives the pose and the D455
//! is calibrated against it.

use std::path::Path;

use egonav_core::math::{Isometry3, Real, Translation3, UnitQuaternion};
use egonav_core::{CameraMount, PinholeIntrinsics, body_from_optical};
use serde::Deserialize;

use crate::{Result, RobotModelError};

/// One sensor's mount as written in the rig file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RigMount {
    /// Sensor name, for reports.
    pub name: String,
    /// Link the sensor is bolted to.
    pub parent_link: String,
    /// Position in the parent link, metres.
    pub xyz: [Real; 3],
    /// Roll, pitch, yaw in degrees of the sensor's body-axes frame in the parent link (positive
    /// pitch tilts the view down).
    pub rpy_deg: [Real; 3],
}

impl RigMount {
    /// `link_from_sensor` with the sensor in body axes.
    pub fn link_from_sensor(&self) -> Isometry3 {
        let [r, p, y] = self.rpy_deg.map(Real::to_radians);
        Isometry3::from_parts(
            Translation3::new(self.xyz[0], self.xyz[1], self.xyz[2]),
            UnitQuaternion::from_euler_angles(r, p, y),
        )
    }
}

/// The camera section: mount plus image geometry.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// Where it is.
    #[serde(flatten)]
    pub mount: RigMount,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: Real,
    /// Vertical field of view, degrees.
    pub vfov_deg: Real,
}

/// The rig file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RigFile {
    /// The chest RGB-D camera.
    pub camera: CameraSection,
    /// The odometry sensor.
    pub odometry: RigMount,
}

/// The rig resolved for the simulator.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorRig {
    /// Link both sensors are mounted on (both must share it).
    pub parent_link: String,
    /// `link_from_rig`: the odometry sensor frame (= rig frame) in the parent link.
    pub link_from_rig: Isometry3,
    /// The camera's mount in the rig frame.
    pub camera_mount: CameraMount,
    /// The camera's intrinsics.
    pub intrinsics: PinholeIntrinsics,
    /// The parsed file.
    pub file: RigFile,
}

/// Our G1 rig file, compiled in so the bench does not depend on the working directory.
pub const G1_RIG_TEXT: &str = include_str!("../../../robots/g1/rig.toml");

impl SensorRig {
    /// Loads a rig file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| RobotModelError::Io { path: path.to_owned(), source })?;
        Self::from_toml_str(&text, path)
    }

    /// The rig of our G1 model (`robots/g1/rig.toml`).
    pub fn g1() -> Result<Self> {
        Self::from_toml_str(G1_RIG_TEXT, Path::new(crate::G1_RIG))
    }

    /// Parses rig TOML; `path` names the file in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let file: RigFile = toml::from_str(text)
            .map_err(|e| RobotModelError::Toml { path: path.to_owned(), message: e.to_string() })?;
        let invalid = |field: &str, value: String, reason: &str| RobotModelError::Invalid {
            path: path.to_owned(),
            field: field.into(),
            value,
            reason: reason.into(),
        };
        if file.camera.mount.parent_link != file.odometry.parent_link {
            return Err(invalid(
                "camera.parent_link",
                file.camera.mount.parent_link.clone(),
                "camera and odometry must share one parent link",
            ));
        }
        for (field, v) in
            [("camera.hfov_deg", file.camera.hfov_deg), ("camera.vfov_deg", file.camera.vfov_deg)]
        {
            if !(v > 1.0 && v < 179.0) {
                return Err(invalid(field, v.to_string(), "must be within (1, 179) degrees"));
            }
        }
        let (w, h) = (file.camera.width, file.camera.height);
        let fx = w as Real / 2.0 / (file.camera.hfov_deg.to_radians() / 2.0).tan();
        let fy = h as Real / 2.0 / (file.camera.vfov_deg.to_radians() / 2.0).tan();
        let intrinsics = PinholeIntrinsics::new(w, h, fx, fy, w as Real / 2.0, h as Real / 2.0)
            .map_err(|e| invalid("camera.width", format!("{w}x{h}"), &e.to_string()))?;
        let link_from_rig = file.odometry.link_from_sensor();
        let link_from_camera_body = file.camera.mount.link_from_sensor();
        let rig_from_optical = link_from_rig.inverse()
            * link_from_camera_body
            * Isometry3::from_parts(Translation3::identity(), body_from_optical());
        Ok(Self {
            parent_link: file.odometry.parent_link.clone(),
            link_from_rig,
            camera_mount: CameraMount { rig_from_optical },
            intrinsics,
            file,
        })
    }

    /// The same rig with a different image size (the field of view is kept).
    #[must_use]
    pub fn with_resolution(mut self, width: u32, height: u32) -> Self {
        let k = &mut self.intrinsics;
        let (sx, sy) = (width as Real / k.width as Real, height as Real / k.height as Real);
        *k = PinholeIntrinsics { width, height, fx: k.fx * sx, fy: k.fy * sy, cx: k.cx * sx, cy: k.cy * sy };
        self
    }
}
