use std::ops::ControlFlow;

use egonav_core::math::{Isometry3, Point3, UnitQuaternion};
use egonav_core::{EgocentricFrame, RgbdFrame, Trajectory};
use egonav_recording::{RecordingError, RecordingReader};
use egonav_vm::panorama::{CHANNELS, COLS, ROWS};
use egonav_vm::{DepthCleaning, FrameBuffer, KeyframePolicy, PreparedFrame, VisualMemory, VmConfig, VmError};

/// How windows are cut and what each sample carries.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleConfig {
    /// Past steps, ending at the present (`100`).
    pub past_steps: usize,
    /// Future steps, t+1 … (`100`).
    pub future_steps: usize,
    /// Step period, s (`0.05`, 20 Hz).
    pub dt: f64,
    /// Steps between consecutive windows' presents (`5`: a new window every 0.25 s, overlapping).
    pub window_stride: usize,
    /// Steps of recorded history a window needs before its present (`past_steps − 1` = 99: the
    /// whole past is recorded). Fewer lets windows start earlier, their past padded with the
    /// first pose: the walker stood there before it set off, so these are standing starts, as
    /// the robot's own first seconds and every hand-back after a takeover are.
    pub min_history_steps: usize,
    /// Keyframes in the VM's buffer (`32`).
    pub buffer_capacity: usize,
    /// Keyframe policy (every frame).
    pub keyframes: KeyframePolicy,
    /// Depth cleaning.
    pub cleaning: DepthCleaning,
    /// Panorama settings.
    pub vm: VmConfig,
    /// Width of the video-branch image (`432`).
    pub video_width: u32,
    /// Height of the video-branch image (`240`).
    pub video_height: u32,
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            past_steps: egonav_core::TRAJECTORY_STEPS,
            future_steps: egonav_core::TRAJECTORY_STEPS,
            dt: 0.05,
            window_stride: 5,
            min_history_steps: 99,
            buffer_capacity: FrameBuffer::PAPER_CAPACITY,
            keyframes: KeyframePolicy::EveryFrame,
            cleaning: DepthCleaning::default(),
            vm: VmConfig::default(),
            video_width: egonav_core::VIDEO_FRAME_WIDTH as u32,
            video_height: egonav_core::VIDEO_FRAME_HEIGHT as u32,
        }
    }
}

/// What [`SampleIndex::walk`] does with a window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Visit {
    /// Build it and hand it on.
    Take,
    /// Pass it by (its keyframes still enter the buffer).
    Skip,
    /// End the walk before it.
    Stop,
}

/// One training sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// The present, s (recording clock).
    pub t: f64,
    /// Past trajectory, `past_steps` × 9, ending at the present, egocentric.
    pub past: Trajectory,
    /// Future trajectory, `future_steps` × 9, egocentric.
    pub future: Trajectory,
    /// The visual memory at the present.
    pub vm: VisualMemory,
    /// The latest frame's colour resized to `video_height` × `video_width`, channels first,
    /// in [0, 1].
    pub rgb: Vec<f32>,
    /// Whether this is the left-right mirror of a recorded window.
    pub mirrored: bool,
}

/// Why samples could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// From the recording.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// From the VM.
    #[error(transparent)]
    Vm(#[from] VmError),
    /// A configuration value out of range.
    #[error("invalid sample config {field} = {value}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
    },
    /// A window index out of range.
    #[error("sample {index} out of range ({len} samples)")]
    OutOfRange {
        /// Asked for.
        index: usize,
        /// Available.
        len: usize,
    },
}

/// The windows of one recording.
#[derive(Debug)]
pub struct SampleIndex<'a> {
    recording: &'a RecordingReader,
    config: SampleConfig,
    /// Present times of the windows, increasing.
    presents: Vec<f64>,
}

impl<'a> SampleIndex<'a> {
    /// Lists the windows of `recording`.
    pub fn new(recording: &'a RecordingReader, config: SampleConfig) -> Result<Self, DataError> {
        let bad = |field, value: String| Err(DataError::Config { field, value });
        if config.past_steps < 2 || config.future_steps < 1 {
            return bad("past_steps/future_steps", format!("{}/{}", config.past_steps, config.future_steps));
        }
        if config.window_stride == 0 {
            return bad("window_stride", "0".into());
        }
        if !(config.dt.is_finite() && config.dt > 0.0) {
            return bad("dt", config.dt.to_string());
        }
        if config.video_width == 0 || config.video_height == 0 {
            return bad("video size", format!("{}x{}", config.video_width, config.video_height));
        }
        config.vm.validate()?;
        config.cleaning.validate()?;
        let mut presents = Vec::new();
        if let (Some((first, last)), Some(first_frame)) = (recording.poses().span(), recording.frame_stamp(0))
        {
            let history = config.min_history_steps.min(config.past_steps - 1);
            let earliest = (first + history as f64 * config.dt).max(first_frame);
            let latest = last - config.future_steps as f64 * config.dt;
            // Presents on the grid of the first pose, so windows sample the table at its own stamps.
            let mut k = ((earliest - first) / config.dt - 1e-9).ceil().max(0.0) as u64;
            loop {
                let t = first + k as f64 * config.dt;
                if t > latest + 1e-9 {
                    break;
                }
                presents.push(t);
                k += config.window_stride as u64;
            }
        }
        Ok(Self { recording, config, presents })
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.presents.len()
    }

    /// Whether there is none.
    pub fn is_empty(&self) -> bool {
        self.presents.is_empty()
    }

    /// Present time of window `index`.
    pub fn present(&self, index: usize) -> Option<f64> {
        self.presents.get(index).copied()
    }

    fn trajectory(
        &self,
        ego_from_world: &Isometry3,
        t: f64,
        steps: std::ops::RangeInclusive<i64>,
    ) -> Trajectory {
        let poses: Vec<Isometry3> = steps
            .map(|k| {
                let at = t + k as f64 * self.config.dt;
                let pose = self.recording.pose_at(at).unwrap_or_else(|| self.clamped_pose(at));
                ego_from_world * pose
            })
            .collect();
        Trajectory::from_poses(&poses)
    }

    fn clamped_pose(&self, t: f64) -> Isometry3 {
        let (first, last) = self.recording.poses().span().unwrap_or((t, t));
        self.recording.pose_at(t.clamp(first, last)).unwrap_or_else(Isometry3::identity)
    }

    fn make(&self, t: f64, buffer: &FrameBuffer, latest: &RgbdFrame) -> Result<Sample, DataError> {
        let world_from_rig = self.clamped_pose(t);
        let ego_from_world = EgocentricFrame::of_rig(&world_from_rig).ego_from_world();
        let past = self.trajectory(&ego_from_world, t, -(self.config.past_steps as i64 - 1)..=0);
        let future = self.trajectory(&ego_from_world, t, 1..=self.config.future_steps as i64);
        let vm = VisualMemory::build(buffer, &world_from_rig, &self.config.vm)?;
        let rgb = resize_rgb(latest, self.config.video_width, self.config.video_height);
        Ok(Sample { t, past, future, vm, rgb, mirrored: false })
    }

    /// Streams every window in time order, decoding each keyframe once; returns how many were
    /// handed to `f`. An error from `f` stops the stream and is returned.
    pub fn for_each(&self, mut f: impl FnMut(Sample) -> Result<(), DataError>) -> Result<usize, DataError> {
        self.walk(|_| Visit::Take, |_, s| f(s).map(|()| ControlFlow::Continue(())))
    }

    /// Streams the windows `select` takes, in time order, decoding each keyframe once, and
    /// returns how many were handed to `f` (with their indices). `select` sees each window's
    /// index first: a window it skips costs only its keyframes (no panorama, no image), and
    /// [`Visit::Stop`] or `f`'s [`ControlFlow::Break`] end the walk at once. An error from `f`
    /// stops it and is returned.
    pub fn walk(
        &self,
        mut select: impl FnMut(usize) -> Visit,
        mut f: impl FnMut(usize, Sample) -> Result<ControlFlow<()>, DataError>,
    ) -> Result<usize, DataError> {
        let c = &self.config;
        let mut buffer = FrameBuffer::new(c.buffer_capacity, c.keyframes, c.cleaning)?;
        let mut next = 0;
        let mut latest: Option<(usize, RgbdFrame)> = None;
        let mut count = 0;
        for (index, &t) in self.presents.iter().enumerate() {
            let visit = select(index);
            if visit == Visit::Stop {
                break;
            }
            while let Some(stamp) = self.recording.frame_stamp(next)
                && stamp <= t + 1e-9
            {
                if let Some(pose) = self.recording.pose_at(stamp)
                    && buffer.is_keyframe(stamp, &pose)
                {
                    let frame = self.recording.frame(next)?;
                    buffer.push_prepared(PreparedFrame::new(
                        &frame,
                        &pose,
                        self.recording.camera_mount(),
                        &c.cleaning,
                    )?);
                    latest = Some((next, frame));
                }
                next += 1;
            }
            if visit == Visit::Skip {
                continue;
            }
            let Some(last) = next.checked_sub(1) else { continue };
            let frame = match latest.take() {
                Some((i, frame)) if i == last => frame,
                _ => self.recording.frame(last)?,
            };
            let flow = f(index, self.make(t, &buffer, &frame)?)?;
            latest = Some((last, frame));
            count += 1;
            if flow.is_break() {
                break;
            }
        }
        Ok(count)
    }

    /// Window `index` on its own (decodes the keyframes it needs).
    pub fn sample(&self, index: usize) -> Result<Sample, DataError> {
        let t = self.present(index).ok_or(DataError::OutOfRange { index, len: self.len() })?;
        let c = &self.config;
        let last = self
            .recording
            .frame_index_at(t + 1e-9)
            .ok_or(DataError::OutOfRange { index, len: self.len() })?;
        let buffer = buffer_up_to(self.recording, last, c.buffer_capacity, c.keyframes, c.cleaning)?;
        let latest = self.recording.frame(last)?;
        self.make(t, &buffer, &latest)
    }
}

/// The frame buffer as it stands after frame `last` of `recording`: which frames the policy keeps
/// is decided from stamps and poses alone, and only the last `capacity` keyframes are decoded,
/// cleaned and lifted. Frames outside the pose table are skipped.
pub fn buffer_up_to(
    recording: &RecordingReader,
    last: usize,
    capacity: usize,
    policy: KeyframePolicy,
    cleaning: DepthCleaning,
) -> Result<FrameBuffer, DataError> {
    let mut keys: Vec<(usize, f64, Isometry3)> = Vec::new();
    for i in 0..=last {
        let Some(stamp) = recording.frame_stamp(i) else { continue };
        let Some(pose) = recording.pose_at(stamp) else { continue };
        if policy.selects(keys.last().map(|(_, s, p)| (*s, p)), stamp, &pose) {
            keys.push((i, stamp, pose));
        }
    }
    let mut buffer = FrameBuffer::new(capacity, policy, cleaning)?;
    for (i, _, pose) in &keys[keys.len().saturating_sub(capacity)..] {
        let frame = recording.frame(*i)?;
        buffer.push_prepared(PreparedFrame::new(&frame, pose, recording.camera_mount(), &cleaning)?);
    }
    Ok(buffer)
}

/// Bilinear resize of a frame's colour to `height` × `width`, channels first, in [0, 1].
pub fn resize_rgb(frame: &RgbdFrame, width: u32, height: u32) -> Vec<f32> {
    let k = frame.intrinsics();
    let (sw, sh) = (k.width as usize, k.height as usize);
    let (w, h) = (width as usize, height as usize);
    let rgb = frame.rgb();
    let mut out = vec![0.0f32; 3 * w * h];
    for y in 0..h {
        let fy = ((y as f32 + 0.5) * sh as f32 / h as f32 - 0.5).clamp(0.0, (sh - 1) as f32);
        let (y0, ay) = (fy.floor() as usize, fy - fy.floor());
        let y1 = (y0 + 1).min(sh - 1);
        for x in 0..w {
            let fx = ((x as f32 + 0.5) * sw as f32 / w as f32 - 0.5).clamp(0.0, (sw - 1) as f32);
            let (x0, ax) = (fx.floor() as usize, fx - fx.floor());
            let x1 = (x0 + 1).min(sw - 1);
            for c in 0..3 {
                let p = |yy: usize, xx: usize| f32::from(rgb[yy * sw + xx][c]);
                let top = p(y0, x0) * (1.0 - ax) + p(y0, x1) * ax;
                let bottom = p(y1, x0) * (1.0 - ax) + p(y1, x1) * ax;
                out[c * w * h + y * w + x] = (top * (1.0 - ay) + bottom * ay) / 255.0;
            }
        }
    }
    out
}

/// The left-right mirror of a sample about its heading: trajectories reflected in the egocentric
/// x–z plane (y → −y, rotations conjugated), panorama columns reflected about forward (column c
/// ↔ 360 − c), and the image flipped horizontally.
pub fn mirror_sample(sample: &Sample, video_width: u32, video_height: u32) -> Sample {
    let mirror_traj = |t: &Trajectory| {
        let poses: Vec<Isometry3> = (0..t.steps())
            .map(|i| {
                let pose = t.pose(i).unwrap_or_else(Isometry3::identity);
                let p = pose.translation.vector;
                // Reflection S = diag(1, −1, 1): R' = S R S, which for a unit quaternion flips the
                // x and z parts of its vector.
                let q = pose.rotation.quaternion();
                let r = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(q.w, -q.i, q.j, -q.k));
                Isometry3::from_parts(Point3::new(p.x, -p.y, p.z).coords.into(), r)
            })
            .collect();
        Trajectory::from_poses(&poses)
    };
    let src = sample.vm.as_tensor();
    let mut data = vec![0.0f32; src.len()];
    for ch in 0..CHANNELS {
        for row in 0..ROWS {
            for col in 0..COLS {
                let from = (COLS - col) % COLS;
                data[(ch * ROWS + row) * COLS + col] = src[(ch * ROWS + row) * COLS + from];
            }
        }
    }
    let (w, h) = (video_width as usize, video_height as usize);
    let mut rgb = vec![0.0f32; sample.rgb.len()];
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                rgb[c * w * h + y * w + x] = sample.rgb[c * w * h + y * w + (w - 1 - x)];
            }
        }
    }
    Sample {
        t: sample.t,
        past: mirror_traj(&sample.past),
        future: mirror_traj(&sample.future),
        vm: VisualMemory::from_tensor(data, *sample.vm.world_from_ego()).unwrap_or_else(|| sample.vm.clone()),
        rgb,
        mirrored: !sample.mirrored,
    }
}
