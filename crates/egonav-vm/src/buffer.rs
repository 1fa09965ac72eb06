//! The rolling buffer of keyframes the visual memory is built from.

use std::collections::VecDeque;
use std::sync::Arc;

use egonav_core::math::{Isometry3, Point3};
use egonav_core::{CameraMount, RgbdFrame};

use crate::{DepthCleaning, Result, VmError};

/// Which incoming frames become keyframes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KeyframePolicy {
    /// Every frame is kept (the buffer then spans 32 / frame rate seconds).
    EveryFrame,
    /// A frame is kept when at least this many seconds passed since the last keyframe.
    Interval {
        /// Minimum time between keyframes, seconds.
        seconds: f64,
    },
    /// A frame is kept when the rig moved at least this far since the last keyframe (or turned by
    /// at least `radians`), so a standing robot does not flush its memory of what is behind it.
    Travel {
        /// Minimum travelled distance, metres.
        metres: f32,
        /// Minimum change of heading, radians.
        radians: f32,
    },
}

impl KeyframePolicy {
    /// Checks the thresholds: finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        let ok = match *self {
            Self::EveryFrame => true,
            Self::Interval { seconds } => seconds.is_finite() && seconds >= 0.0,
            Self::Travel { metres, radians } => {
                metres.is_finite() && metres >= 0.0 && radians.is_finite() && radians >= 0.0
            }
        };
        if ok {
            Ok(())
        } else {
            Err(VmError::Config {
                field: "frame_buffer.keyframe_policy",
                value: format!("{self:?}"),
                reason: "thresholds must be finite and non-negative",
            })
        }
    }

    /// Whether a frame at `stamp` seen from `world_from_rig` is a keyframe, given the last
    /// keyframe's stamp and pose (`None`: there is none yet). Needs no pixels, so a reader can
    /// decide before decoding.
    pub fn selects(&self, last: Option<(f64, &Isometry3)>, stamp: f64, world_from_rig: &Isometry3) -> bool {
        let Some((last_stamp, last_pose)) = last else { return true };
        match *self {
            Self::EveryFrame => true,
            Self::Interval { seconds } => stamp - last_stamp >= seconds,
            Self::Travel { metres, radians } => {
                let moved = (Point3::from(world_from_rig.translation.vector)
                    - Point3::from(last_pose.translation.vector))
                .norm();
                let turned = last_pose.rotation.angle_to(&world_from_rig.rotation);
                moved >= metres || turned >= radians
            }
        }
    }
}

impl Default for KeyframePolicy {
    /// Every frame, as the paper's rolling buffer.
    fn default() -> Self {
        Self::EveryFrame
    }
}

/// A keyframe, ready to reproject: its valid (cleaned) depth pixels as points in the rig frame,
/// with their colour and class, and the world pose of the rig when it was captured.
#[derive(Clone, Debug)]
pub struct PreparedFrame {
    /// Capture time, seconds.
    pub stamp: f64,
    /// Rig pose at capture.
    pub world_from_rig: Isometry3,
    /// x of each point in the rig frame (structure of arrays, for vectorised reprojection).
    pub x: Vec<f32>,
    /// y of each point in the rig frame.
    pub y: Vec<f32>,
    /// z of each point in the rig frame.
    pub z: Vec<f32>,
    /// Colour of each point.
    pub rgb: Vec<[u8; 3]>,
    /// Semantic class index of each point.
    pub class: Vec<u8>,
}

impl PreparedFrame {
    /// Cleans `frame`'s depth and lifts its valid pixels into the rig frame through `mount`.
    pub fn new(
        frame: &RgbdFrame,
        world_from_rig: &Isometry3,
        mount: &CameraMount,
        cleaning: &DepthCleaning,
    ) -> Result<Self> {
        if !world_from_rig.to_homogeneous().iter().all(|v| v.is_finite()) {
            return Err(VmError::NonFinite { what: "rig pose" });
        }
        cleaning.validate()?;
        let k = frame.intrinsics();
        let depth = cleaning.clean(frame);
        let valid = depth.iter().filter(|d| **d > 0.0).count();
        let mut out = Self {
            stamp: frame.stamp(),
            world_from_rig: *world_from_rig,
            x: Vec::with_capacity(valid),
            y: Vec::with_capacity(valid),
            z: Vec::with_capacity(valid),
            rgb: Vec::with_capacity(valid),
            class: Vec::with_capacity(valid),
        };
        let r = mount.rig_from_optical.rotation.to_rotation_matrix().into_inner();
        let t = mount.rig_from_optical.translation.vector;
        let rays_u: Vec<f32> = (0..k.width).map(|u| (u as f32 + 0.5 - k.cx) / k.fx).collect();
        let w = k.width as usize;
        let stride = cleaning.pixel_stride.max(1) as usize;
        for (i, &d) in depth.iter().enumerate() {
            let (u, v) = (i % w, i / w);
            if d <= 0.0 || u % stride != 0 || v % stride != 0 {
                continue;
            }
            let ray_v = (v as f32 + 0.5 - k.cy) / k.fy;
            let p = r * nalgebra::Vector3::new(rays_u[u] * d, ray_v * d, d) + t;
            out.x.push(p.x);
            out.y.push(p.y);
            out.z.push(p.z);
            out.rgb.push(frame.rgb()[i]);
            out.class.push(frame.semantic()[i]);
        }
        Ok(out)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the frame has no valid point.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// The last `capacity` keyframes (32 in the paper), oldest first, and the newest frame offered
/// when it did not become a keyframe (kept as it came, prepared only when a panorama that carves
/// free space asks for it: [`crate::Carving`]).
///
/// Keyframes are immutable once prepared and shared between clones, so a clone (a snapshot the
/// stack hands to its prediction thread) costs a pointer per keyframe, not their points (32
/// keyframes hold tens of megabytes).
#[derive(Clone, Debug)]
pub struct FrameBuffer {
    capacity: usize,
    policy: KeyframePolicy,
    cleaning: DepthCleaning,
    frames: VecDeque<Arc<PreparedFrame>>,
    newest: Option<Arc<NewestFrame>>,
}

/// The newest frame offered to a buffer that did not become a keyframe, with what preparing it
/// needs.
#[derive(Debug)]
struct NewestFrame {
    frame: Arc<RgbdFrame>,
    world_from_rig: Isometry3,
    mount: CameraMount,
}

impl FrameBuffer {
    /// The paper's buffer size.
    pub const PAPER_CAPACITY: usize = 32;

    /// An empty buffer.
    pub fn new(capacity: usize, policy: KeyframePolicy, cleaning: DepthCleaning) -> Result<Self> {
        if capacity == 0 {
            return Err(VmError::Config {
                field: "frame_buffer.capacity",
                value: capacity.to_string(),
                reason: "at least 1",
            });
        }
        policy.validate()?;
        cleaning.validate()?;
        Ok(Self { capacity, policy, cleaning, frames: VecDeque::with_capacity(capacity), newest: None })
    }

    /// Offers a frame captured with the rig at `world_from_rig`; returns whether it became a
    /// keyframe. The oldest keyframe is evicted once the buffer is full. A frame that does not
    /// become a keyframe is kept as the newest frame until the next one is offered: shared, not
    /// copied, when it comes as an `Arc` the caller also keeps (the stack's latest frame).
    pub fn push(
        &mut self,
        frame: impl Into<Arc<RgbdFrame>>,
        world_from_rig: &Isometry3,
        mount: &CameraMount,
    ) -> Result<bool> {
        if !world_from_rig.to_homogeneous().iter().all(|v| v.is_finite()) {
            return Err(VmError::NonFinite { what: "rig pose" });
        }
        let frame = frame.into();
        if !self.is_keyframe(frame.stamp(), world_from_rig) {
            self.newest =
                Some(Arc::new(NewestFrame { frame, world_from_rig: *world_from_rig, mount: *mount }));
            return Ok(false);
        }
        let prepared = PreparedFrame::new(&frame, world_from_rig, mount, &self.cleaning)?;
        self.push_prepared(prepared);
        Ok(true)
    }

    /// Adds an already prepared keyframe, bypassing the policy; it is the newest frame.
    pub fn push_prepared(&mut self, prepared: PreparedFrame) {
        if self.frames.len() == self.capacity {
            self.frames.pop_front();
        }
        self.frames.push_back(Arc::new(prepared));
        self.newest = None;
    }

    /// The newest frame offered that did not become a keyframe, prepared now (cleaned and
    /// lifted, as a keyframe is); `None` when the newest frame is the last keyframe (or the
    /// buffer is empty).
    pub fn newest_non_keyframe(&self) -> Result<Option<PreparedFrame>> {
        self.newest
            .as_ref()
            .map(|n| PreparedFrame::new(&n.frame, &n.world_from_rig, &n.mount, &self.cleaning))
            .transpose()
    }

    /// Whether a frame at `stamp` seen from `world_from_rig` would become a keyframe.
    pub fn is_keyframe(&self, stamp: f64, world_from_rig: &Isometry3) -> bool {
        let last = self.frames.back().map(|f| (f.stamp, &f.world_from_rig));
        self.policy.selects(last, stamp, world_from_rig)
    }

    /// Forgets every keyframe and the newest frame (after a relocalisation, say).
    pub fn clear(&mut self) {
        self.frames.clear();
        self.newest = None;
    }

    /// The keyframes, oldest first.
    pub fn frames(&self) -> impl ExactSizeIterator<Item = &PreparedFrame> + Clone {
        self.frames.iter().map(|f| &**f)
    }

    /// Number of keyframes held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no keyframe is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Maximum number of keyframes.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Total number of buffered points.
    pub fn point_count(&self) -> usize {
        self.frames.iter().map(|f| f.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egonav_core::PinholeIntrinsics;
    use egonav_core::math::{Translation3, UnitQuaternion};

    fn tiny_frame(stamp: f64) -> RgbdFrame {
        let k = PinholeIntrinsics::from_hfov(4, 3, 1.5).unwrap();
        RgbdFrame::new(stamp, k, vec![[1; 3]; 12], vec![2.0; 12], vec![3; 12]).unwrap()
    }

    fn at(x: f32) -> Isometry3 {
        Isometry3::from_parts(Translation3::new(x, 0.0, 1.2), UnitQuaternion::identity())
    }

    fn no_edges() -> DepthCleaning {
        DepthCleaning { edge_filter: false, ..Default::default() }
    }

    #[test]
    fn keeps_the_last_n_frames() {
        let mount = CameraMount::forward_looking(nalgebra::Vector3::zeros(), 0.0);
        let mut buf = FrameBuffer::new(3, KeyframePolicy::EveryFrame, no_edges()).unwrap();
        for i in 0..5 {
            assert!(buf.push(tiny_frame(i as f64), &at(0.0), &mount).unwrap());
        }
        let stamps: Vec<_> = buf.frames().map(|f| f.stamp).collect();
        assert_eq!(stamps, [2.0, 3.0, 4.0]);
        assert_eq!(buf.point_count(), 36);
        // A point 2 m ahead of a level camera at the rig origin is 2 m ahead of the rig.
        let f = buf.frames().next().unwrap();
        assert!(f.x.iter().all(|x| (*x - 2.0).abs() < 1e-6));
    }

    #[test]
    fn interval_and_travel_policies() {
        let mount = CameraMount::forward_looking(nalgebra::Vector3::zeros(), 0.0);
        let mut by_time =
            FrameBuffer::new(32, KeyframePolicy::Interval { seconds: 0.2 }, no_edges()).unwrap();
        let kept: Vec<bool> =
            (0..6).map(|i| by_time.push(tiny_frame(i as f64 * 0.1), &at(0.0), &mount).unwrap()).collect();
        assert_eq!(kept, [true, false, true, false, true, false]);

        let policy = KeyframePolicy::Travel { metres: 0.5, radians: 0.5 };
        let mut by_travel = FrameBuffer::new(32, policy, no_edges()).unwrap();
        let xs = [0.0, 0.2, 0.4, 0.6, 0.7, 1.2];
        let kept: Vec<bool> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| by_travel.push(tiny_frame(i as f64), &at(*x), &mount).unwrap())
            .collect();
        assert_eq!(kept, [true, false, false, true, false, true]);
        let turned = Isometry3::from_parts(
            Translation3::new(1.2, 0.0, 1.2),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.6),
        );
        assert!(by_travel.push(tiny_frame(9.0), &turned, &mount).unwrap(), "a turn in place is a keyframe");
    }

    #[test]
    fn the_newest_frame_is_kept_until_a_keyframe_or_a_clear() {
        let mount = CameraMount::forward_looking(nalgebra::Vector3::zeros(), 0.0);
        let policy = KeyframePolicy::Travel { metres: 0.5, radians: 0.5 };
        let mut buf = FrameBuffer::new(32, policy, no_edges()).unwrap();
        assert!(buf.newest_non_keyframe().unwrap().is_none());
        assert!(buf.push(tiny_frame(0.0), &at(0.0), &mount).unwrap());
        assert!(buf.newest_non_keyframe().unwrap().is_none(), "the keyframe is the newest");
        for (t, x) in [(1.0, 0.1), (2.0, 0.2)] {
            assert!(!buf.push(tiny_frame(t), &at(x), &mount).unwrap());
            let newest = buf.newest_non_keyframe().unwrap().unwrap();
            assert_eq!((newest.stamp, newest.world_from_rig.translation.x, newest.len()), (t, x, 12));
        }
        assert_eq!(buf.len(), 1);
        assert!(buf.push(tiny_frame(3.0), &at(0.6), &mount).unwrap());
        assert!(buf.newest_non_keyframe().unwrap().is_none());
        assert!(!buf.push(tiny_frame(4.0), &at(0.7), &mount).unwrap());
        buf.clear();
        assert!(buf.is_empty() && buf.newest_non_keyframe().unwrap().is_none());
        let nan = Isometry3::from_parts(Translation3::new(f32::NAN, 0.0, 0.0), UnitQuaternion::identity());
        assert!(buf.push(tiny_frame(5.0), &nan, &mount).is_err(), "a non-finite pose is refused");
    }

    #[test]
    fn refuses_bad_config() {
        assert!(FrameBuffer::new(0, KeyframePolicy::EveryFrame, no_edges()).is_err());
        assert!(FrameBuffer::new(4, KeyframePolicy::Interval { seconds: f64::NAN }, no_edges()).is_err());
    }
}
