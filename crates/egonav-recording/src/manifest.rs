//! The manifest: what a reader must know to interpret the tables and images.

use std::path::Path;

use egonav_core::math::{Isometry3, Translation3};
use egonav_core::{CameraMount, PinholeIntrinsics};
use serde::{Deserialize, Serialize};

use crate::{RecordingError, Result};

/// The `format` field every manifest carries.
pub const FORMAT_NAME: &str = "egonav-recording";
/// The one version this code reads and writes. A change to the layout or the meaning of a field
/// bumps it; the reader refuses other versions rather than guess.
pub const FORMAT_VERSION: u32 = 1;

/// Where a recording comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    /// A person or robot wearing the real chest rig.
    Real,
    /// The bench's synthetic walker, or a generated test scene.
    Synthetic,
}

/// What a writer is told about the recording it starts: plain core types, no serde.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingInfo {
    /// Real or synthetic.
    pub source_kind: SourceKind,
    /// Free text: rig serial, scene and seed, walker, …
    pub description: String,
    /// The camera's intrinsics (RGB, depth and semantics are aligned to it).
    pub intrinsics: PinholeIntrinsics,
    /// Where the camera sits on the rig.
    pub camera_mount: CameraMount,
    /// Where the odometry sensor sits on the rig (the pose table is of the rig frame).
    pub rig_from_odometry: Isometry3,
    /// Nominal pose rate, Hz (20).
    pub pose_hz: f64,
    /// Nominal frame rate, Hz.
    pub frame_hz: f64,
}

/// The manifest as stored in `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Always [`FORMAT_VERSION`] for files this code writes.
    pub version: u32,
    /// Provenance.
    pub source: SourceFile,
    /// Units of every quantity, fixed by the format and checked on read.
    pub units: Units,
    /// Nominal rates.
    pub rates: Rates,
    /// Pinhole intrinsics shared by the three image streams.
    pub camera: CameraFile,
    /// Camera optical frame (x right, y down, z forward) to rig frame (x forward, y left, z up).
    pub rig_from_camera: TransformFile,
    /// Odometry sensor frame to rig frame.
    pub rig_from_odometry: TransformFile,
    /// Whether the writer finished; an unfinished recording may end in a partial row.
    pub complete: bool,
    /// Number of frames, once finished.
    pub frame_count: Option<u64>,
    /// Number of poses, once finished.
    pub pose_count: Option<u64>,
}

/// Provenance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceFile {
    /// Real or synthetic.
    pub kind: SourceKind,
    /// Free text.
    pub description: String,
}

/// Units, fixed by the format.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Units {
    /// `"m"`.
    pub length: String,
    /// `"s"`.
    pub time: String,
    /// `"rad"`.
    pub angle: String,
    /// `"mm"`: depth image values.
    pub depth_image: String,
}

impl Default for Units {
    fn default() -> Self {
        Self { length: "m".into(), time: "s".into(), angle: "rad".into(), depth_image: "mm".into() }
    }
}

/// Nominal rates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rates {
    /// Pose table rate, Hz.
    pub pose_hz: f64,
    /// Frame rate, Hz.
    pub frame_hz: f64,
}

/// Pinhole intrinsics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// `"pinhole"`: rectified, undistorted images.
    pub model: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
}

/// A rigid transform: translation in metres, rotation as a unit quaternion (x, y, z, w).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformFile {
    /// Metres.
    pub translation: [f32; 3],
    /// Unit quaternion, x y z w.
    pub rotation_xyzw: [f32; 4],
}

impl TransformFile {
    fn from_isometry(iso: &Isometry3) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        Self { translation: [t.x, t.y, t.z], rotation_xyzw: [q.i, q.j, q.k, q.w] }
    }

    fn to_isometry(&self, path: &Path, field: &str) -> Result<Isometry3> {
        let [x, y, z, w] = self.rotation_xyzw;
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        let finite = self.translation.iter().chain(&self.rotation_xyzw).all(|v| v.is_finite());
        if !finite || (norm - 1.0).abs() > 1e-3 {
            return Err(RecordingError::Manifest {
                path: path.to_owned(),
                field: format!("{field}.rotation_xyzw"),
                value: format!("{:?}", self.rotation_xyzw),
                reason: "must be a finite unit quaternion".into(),
            });
        }
        let q = crate::tables::unit_quaternion([x, y, z, w]);
        let [tx, ty, tz] = self.translation;
        Ok(Isometry3::from_parts(Translation3::new(tx, ty, tz), q))
    }
}

impl Manifest {
    /// A new, unfinished manifest for `info`.
    pub fn new(info: &RecordingInfo) -> Self {
        let k = &info.intrinsics;
        Self {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            source: SourceFile { kind: info.source_kind, description: info.description.clone() },
            units: Units::default(),
            rates: Rates { pose_hz: info.pose_hz, frame_hz: info.frame_hz },
            camera: CameraFile {
                model: "pinhole".into(),
                width: k.width,
                height: k.height,
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
            },
            rig_from_camera: TransformFile::from_isometry(&info.camera_mount.rig_from_optical),
            rig_from_odometry: TransformFile::from_isometry(&info.rig_from_odometry),
            complete: false,
            frame_count: None,
            pose_count: None,
        }
    }

    /// Parses and validates a manifest; `path` names it in errors. The format and version are
    /// checked before anything else, so a file of another version is refused as such.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let bad = |field: &str, value: String, reason: &str| RecordingError::Manifest {
            path: path.to_owned(),
            field: field.into(),
            value,
            reason: reason.into(),
        };
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| bad("(document)", "-".into(), &format!("not valid JSON: {e}")))?;
        let format = value.get("format");
        if format.and_then(|f| f.as_str()) != Some(FORMAT_NAME) {
            return Err(bad("format", format!("{format:?}"), &format!("expected \"{FORMAT_NAME}\"")));
        }
        let version = value.get("version");
        if version.and_then(serde_json::Value::as_u64) != Some(u64::from(FORMAT_VERSION)) {
            return Err(bad(
                "version",
                version.map_or("missing".into(), ToString::to_string),
                &format!("this build reads version {FORMAT_VERSION} only"),
            ));
        }
        let manifest: Self =
            serde_json::from_value(value).map_err(|e| bad("(schema)", "-".into(), &e.to_string()))?;
        manifest.validate(path)?;
        Ok(manifest)
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let bad = |field: &str, value: String, reason: &str| RecordingError::Manifest {
            path: path.to_owned(),
            field: field.into(),
            value,
            reason: reason.into(),
        };
        let units = Units::default();
        for (field, got, want) in [
            ("units.length", &self.units.length, &units.length),
            ("units.time", &self.units.time, &units.time),
            ("units.angle", &self.units.angle, &units.angle),
            ("units.depth_image", &self.units.depth_image, &units.depth_image),
        ] {
            if got != want {
                return Err(bad(field, format!("{got:?}"), &format!("the format fixes it to {want:?}")));
            }
        }
        if self.camera.model != "pinhole" {
            return Err(bad(
                "camera.model",
                format!("{:?}", self.camera.model),
                "only \"pinhole\" is supported",
            ));
        }
        for (field, hz) in [("rates.pose_hz", self.rates.pose_hz), ("rates.frame_hz", self.rates.frame_hz)] {
            if !(hz.is_finite() && hz > 0.0) {
                return Err(bad(field, hz.to_string(), "positive and finite"));
            }
        }
        self.intrinsics(path)?;
        self.camera_mount(path)?;
        self.rig_from_odometry.to_isometry(path, "rig_from_odometry")?;
        if self.complete && (self.frame_count.is_none() || self.pose_count.is_none()) {
            return Err(bad("frame_count", "null".into(), "a complete recording states its counts"));
        }
        Ok(())
    }

    /// The camera intrinsics.
    pub fn intrinsics(&self, path: &Path) -> Result<PinholeIntrinsics> {
        let c = &self.camera;
        PinholeIntrinsics::new(c.width, c.height, c.fx, c.fy, c.cx, c.cy).map_err(|e| {
            RecordingError::Manifest {
                path: path.to_owned(),
                field: "camera".into(),
                value: format!("{}x{} fx {} fy {} cx {} cy {}", c.width, c.height, c.fx, c.fy, c.cx, c.cy),
                reason: e.to_string(),
            }
        })
    }

    /// The camera mount.
    pub fn camera_mount(&self, path: &Path) -> Result<CameraMount> {
        Ok(CameraMount { rig_from_optical: self.rig_from_camera.to_isometry(path, "rig_from_camera")? })
    }

    /// The whole info, as a writer was given it.
    pub fn info(&self, path: &Path) -> Result<RecordingInfo> {
        Ok(RecordingInfo {
            source_kind: self.source.kind,
            description: self.source.description.clone(),
            intrinsics: self.intrinsics(path)?,
            camera_mount: self.camera_mount(path)?,
            rig_from_odometry: self.rig_from_odometry.to_isometry(path, "rig_from_odometry")?,
            pose_hz: self.rates.pose_hz,
            frame_hz: self.rates.frame_hz,
        })
    }
}
