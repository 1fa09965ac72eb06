//! Our types to and from the wire's: a velocity command as a loco API request, a frame as three
//! `sensor_msgs/Image`s and a `CameraInfo`, a pose as `nav_msgs/Odometry`, the operator's
//! override as a key of the wireless remote in `LowState`.
//!
//! Image conventions (REP 118 for depth): colour `rgb8`; depth `32FC1` in metres, non-finite
//! where there is no return (we write NaN), or `16UC1` in millimetres with 0 for no return (what
//! RealSense drivers publish; read only); labels `mono8`, one class index per pixel. All three
//! share the colour camera's optical frame and the stamp of the capture; the drive side pairs
//! them by stamp.

use egonav_core::math::{Isometry3, Translation3, UnitQuaternion};
use egonav_core::{PinholeIntrinsics, RgbdFrame, StampedPose, VelocityCommand};
use serde::{Deserialize, Serialize};

use crate::idl::ros2::{
    CameraInfo, Header, Image, Odometry, Point, Pose, PoseWithCovariance, Quaternion, RegionOfInterest, Time,
    Twist, TwistWithCovariance,
};
use crate::idl::unitree_api::{Request, RequestHeader, RequestIdentity, RequestLease, RequestPolicy};
use crate::idl::unitree_hg::LowState;
use crate::topics::API_SET_VELOCITY;
use crate::{DdsError, Result};

/// The optical frame all three images are in.
pub const OPTICAL_FRAME: &str = "camera_color_optical_frame";
/// The odometry's fixed frame.
pub const ODOM_FRAME: &str = "odom";
/// The frame the odometry tracks: the chest rig.
pub const RIG_FRAME: &str = "rig";

/// `SET_VELOCITY`'s JSON parameter, as `LocoClient::SetVelocity` writes it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetVelocity {
    /// `[vx, vy, omega]`: forward m/s, left m/s, counter-clockwise rad/s.
    pub velocity: [f32; 3],
    /// How long the robot keeps the velocity before stopping by itself, s.
    pub duration: f64,
}

/// A `SET_VELOCITY` request with identity `id`.
pub fn velocity_request(id: i64, command: VelocityCommand, duration_s: f64) -> Result<Request> {
    let parameter = serde_json::to_string(&SetVelocity {
        velocity: [command.vx, command.vy, command.wz],
        duration: duration_s,
    })
    .map_err(|e| DdsError::Encode(e.to_string()))?;
    Ok(Request {
        header: RequestHeader {
            identity: RequestIdentity { id, api_id: API_SET_VELOCITY },
            lease: RequestLease { id: 0 },
            policy: RequestPolicy { priority: 0, noreply: false },
        },
        parameter,
        binary: Vec::new(),
    })
}

/// Reads a `SET_VELOCITY` parameter: the command and its duration, refused unless finite and the
/// duration non-negative.
pub fn parse_set_velocity(parameter: &str) -> Result<(VelocityCommand, f64)> {
    let p: SetVelocity = serde_json::from_str(parameter)
        .map_err(|e| DdsError::Decode(format!("SET_VELOCITY parameter {parameter:?}: {e}")))?;
    let [vx, vy, wz] = p.velocity;
    let command = VelocityCommand::new(vx, vy, wz);
    if !(command.is_finite() && p.duration.is_finite() && p.duration >= 0.0) {
        return Err(DdsError::Decode(format!("SET_VELOCITY parameter {parameter:?}: not finite")));
    }
    Ok((command, p.duration))
}

fn header(stamp: f64, frame_id: &str) -> Header {
    Header { stamp: Time::from_secs(stamp), frame_id: frame_id.to_string() }
}

/// A pose as odometry stamped `stamp` (the wire's time: seconds since the epoch).
pub fn odometry(pose: &StampedPose, stamp: f64) -> Odometry {
    let t = pose.world_from_rig.translation.vector;
    let q = pose.world_from_rig.rotation;
    Odometry {
        header: header(stamp, ODOM_FRAME),
        child_frame_id: RIG_FRAME.into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point { x: f64::from(t.x), y: f64::from(t.y), z: f64::from(t.z) },
                orientation: Quaternion {
                    x: f64::from(q.i),
                    y: f64::from(q.j),
                    z: f64::from(q.k),
                    w: f64::from(q.w),
                },
            },
            covariance: [0.0; 36],
        },
        twist: TwistWithCovariance { twist: Twist::default(), covariance: [0.0; 36] },
    }
}

/// Odometry back to a pose at `t` (the caller's time base), refused when not finite or the
/// quaternion is degenerate.
pub fn pose_from_odometry(odom: &Odometry, t: f64) -> Result<StampedPose> {
    let p = odom.pose.pose.position;
    let o = odom.pose.pose.orientation;
    let q = nalgebra::Quaternion::new(o.w as f32, o.x as f32, o.y as f32, o.z as f32);
    let rotation = UnitQuaternion::try_new(q, 1e-6)
        .ok_or_else(|| DdsError::Decode(format!("odometry orientation {o:?} is not a rotation")))?;
    let v = [p.x, p.y, p.z];
    if !v.iter().all(|c| c.is_finite()) || !t.is_finite() {
        return Err(DdsError::Decode(format!("odometry position {p:?} at {t} is not finite")));
    }
    let world_from_rig =
        Isometry3::from_parts(Translation3::new(p.x as f32, p.y as f32, p.z as f32), rotation);
    Ok(StampedPose { t, world_from_rig })
}

/// The three images of a frame, stamped `stamp`: colour, depth (32FC1, metres) and labels.
pub fn frame_images(frame: &RgbdFrame, stamp: f64) -> [Image; 3] {
    let k = frame.intrinsics();
    let (w, h) = (k.width, k.height);
    let color = Image {
        header: header(stamp, OPTICAL_FRAME),
        height: h,
        width: w,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: w * 3,
        data: frame.rgb().iter().flatten().copied().collect(),
    };
    let mut depth_bytes = Vec::with_capacity(frame.depth().len() * 4);
    for d in frame.depth() {
        let v = if *d > 0.0 { *d } else { f32::NAN };
        depth_bytes.extend_from_slice(&v.to_le_bytes());
    }
    let depth = Image {
        header: header(stamp, OPTICAL_FRAME),
        height: h,
        width: w,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: w * 4,
        data: depth_bytes,
    };
    let labels = Image {
        header: header(stamp, OPTICAL_FRAME),
        height: h,
        width: w,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: w,
        data: frame.semantic().to_vec(),
    };
    [color, depth, labels]
}

/// The colour camera's intrinsics as `CameraInfo` (no distortion: the images are rectified).
pub fn camera_info(k: &PinholeIntrinsics, stamp: f64) -> CameraInfo {
    let (fx, fy, cx, cy) = (f64::from(k.fx), f64::from(k.fy), f64::from(k.cx), f64::from(k.cy));
    CameraInfo {
        header: header(stamp, OPTICAL_FRAME),
        height: k.height,
        width: k.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

/// Intrinsics from `CameraInfo`'s `k`.
pub fn intrinsics_from_camera_info(info: &CameraInfo) -> Result<PinholeIntrinsics> {
    let k = info.k;
    PinholeIntrinsics::new(info.width, info.height, k[0] as f32, k[4] as f32, k[2] as f32, k[5] as f32)
        .map_err(|e| DdsError::Decode(format!("camera_info: {e}")))
}

fn check_image(image: &Image, role: &str, encodings: &[&str], k: &PinholeIntrinsics) -> Result<()> {
    if !encodings.contains(&image.encoding.as_str()) {
        return Err(DdsError::Decode(format!(
            "{role} image encoding {:?}: expected one of {encodings:?}",
            image.encoding
        )));
    }
    if image.width != k.width || image.height != k.height {
        return Err(DdsError::Decode(format!(
            "{role} image is {}×{}, the camera info says {}×{}",
            image.width, image.height, k.width, k.height
        )));
    }
    let bpp = match image.encoding.as_str() {
        "rgb8" => 3,
        "32FC1" => 4,
        "16UC1" => 2,
        _ => 1,
    };
    let row = image.width as usize * bpp;
    if (image.step as usize) < row || image.data.len() < image.step as usize * image.height as usize {
        return Err(DdsError::Decode(format!(
            "{role} image: step {} and {} bytes do not hold {}×{} {}",
            image.step,
            image.data.len(),
            image.width,
            image.height,
            image.encoding
        )));
    }
    if bpp > 1 && image.is_bigendian != 0 {
        return Err(DdsError::Decode(format!("{role} image is big-endian")));
    }
    Ok(())
}

fn rows(image: &Image, bpp: usize) -> impl Iterator<Item = &[u8]> {
    let row = image.width as usize * bpp;
    image.data.chunks(image.step as usize).take(image.height as usize).map(move |r| &r[..row])
}

/// Reassembles a frame at `t` (the caller's time base) from its three images and the camera's
/// intrinsics, refusing images that disagree with them or with each other.
pub fn frame_from_images(
    color: &Image,
    depth: &Image,
    labels: &Image,
    k: &PinholeIntrinsics,
    t: f64,
) -> Result<RgbdFrame> {
    check_image(color, "colour", &["rgb8"], k)?;
    check_image(depth, "depth", &["32FC1", "16UC1"], k)?;
    check_image(labels, "labels", &["mono8", "8UC1"], k)?;
    let rgb: Vec<[u8; 3]> =
        rows(color, 3).flat_map(|r| r.chunks_exact(3).map(|p| [p[0], p[1], p[2]])).collect();
    let depth_m: Vec<f32> = if depth.encoding == "32FC1" {
        rows(depth, 4)
            .flat_map(|r| {
                r.chunks_exact(4).map(|b| {
                    let d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                    if d.is_finite() && d > 0.0 { d } else { 0.0 }
                })
            })
            .collect()
    } else {
        rows(depth, 2)
            .flat_map(|r| r.chunks_exact(2).map(|b| f32::from(u16::from_le_bytes([b[0], b[1]])) * 1e-3))
            .collect()
    };
    let semantic: Vec<u8> = rows(labels, 1).flatten().copied().collect();
    RgbdFrame::new(t, *k, rgb, depth_m, semantic).map_err(|e| DdsError::Decode(format!("frame at {t}: {e}")))
}

/// The key of the wireless remote that signals the operator's override: a bit of the 16-bit key
/// field in octets 2–3 of `LowState::wireless_remote` (Unitree's remote frame: two header
/// octets, then the keys R1, L1, start, select, R2, L2, F1, F2, A, B, X, Y, up, right, down, left
/// from bit 0). Our convention, not Unitree's: the bench holds this key while its safety operator
/// holds the robot, and a drive config names the key the real operator holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OverrideKey {
    /// Bit in the key field (`6`: F1).
    pub bit: u8,
}

impl Default for OverrideKey {
    fn default() -> Self {
        Self { bit: 6 }
    }
}

impl OverrideKey {
    /// Whether the key is held in `state`.
    pub fn held(&self, state: &LowState) -> bool {
        let keys = u16::from_le_bytes([state.wireless_remote[2], state.wireless_remote[3]]);
        self.bit < 16 && keys & (1 << self.bit) != 0
    }

    /// Sets or clears the key in `state`.
    pub fn set(&self, state: &mut LowState, held: bool) {
        let mut keys = u16::from_le_bytes([state.wireless_remote[2], state.wireless_remote[3]]);
        if self.bit < 16 {
            if held {
                keys |= 1 << self.bit;
            } else {
                keys &= !(1 << self.bit);
            }
        }
        let [a, b] = keys.to_le_bytes();
        state.wireless_remote[2] = a;
        state.wireless_remote[3] = b;
    }
}
