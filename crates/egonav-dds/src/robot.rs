//! The drive side: [`DdsRobot`], the stack's [`Robot`] over the G1's DDS interfaces, and
//! [`WallClock`], its [`Clock`].
//!
//! Time: the wire carries seconds since the epoch (ROS 2 stamps); the stack works in seconds
//! since a [`TimeBase`] origin (a whole second near start), so its numbers stay small.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use egonav_core::{CameraMount, PinholeIntrinsics, VelocityCommand};
use egonav_stack::{Clock, Robot, RobotError, SensorEvent};
use rustdds::DomainParticipant;

use crate::codec::{OverrideKey, frame_from_images, intrinsics_from_camera_info, pose_from_odometry};
use crate::idl::ros2::{CameraInfo, Image, Odometry, Time};
use crate::idl::unitree_api::Response;
use crate::idl::unitree_hg::LowState;
use crate::topics::{Topics, command_qos, sensor_qos};
use crate::transport::{Network, Reader, drain, reader};
use crate::watchdog::{Watchdog, WatchdogConfig, WatchdogReport};
use crate::{DdsError, Result};

/// Seconds since the epoch, now.
pub fn epoch_now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// The stack's time: seconds since `origin` (seconds since the epoch).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeBase {
    /// The epoch second the stack's time counts from.
    pub origin: f64,
}

impl TimeBase {
    /// A base at the last whole second.
    pub fn now() -> Self {
        Self { origin: epoch_now().floor() }
    }
    /// The stack's present.
    pub fn now_local(&self) -> f64 {
        epoch_now() - self.origin
    }
    /// A wire stamp in the stack's time.
    pub fn local(&self, stamp: &Time) -> f64 {
        // Subtract whole seconds first so no precision is lost.
        (f64::from(stamp.sec) - self.origin) + f64::from(stamp.nanosec) * 1e-9
    }
}

/// What the drive side checks, and how. Plain data; one `Default`.
#[derive(Clone, Debug, PartialEq)]
pub struct DriveConfig {
    /// Topic names.
    pub topics: Topics,
    /// The watchdog and the commands' duration.
    pub watchdog: WatchdogConfig,
    /// A frame or pose whose stamp is older than this on arrival is refused as stale, s (`0.5`,
    /// the stack's own `stale_after_s`).
    pub max_age_s: f64,
    /// A stamp this far in the future is refused too (clocks out of step), s (`0.5`).
    pub max_future_s: f64,
    /// The connection is lost when no `LowState` came for this long, s (`1.0`).
    pub lost_after_s: f64,
    /// While lost, the state subscription is made anew this often (a fresh reader is matched
    /// again with whatever writer is there now, e.g. a robot that rebooted; DDS discovery keeps
    /// announcing meanwhile), and the loss is logged again, s (`2.0`).
    pub retry_every_s: f64,
    /// Give up (the loop ends with an error) after this long lost, s (`None`: never).
    pub give_up_after_s: Option<f64>,
    /// The remote's key that means the operator holds the robot.
    pub override_key: OverrideKey,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            topics: Topics::default(),
            watchdog: WatchdogConfig::default(),
            max_age_s: 0.5,
            max_future_s: 0.5,
            lost_after_s: 1.0,
            retry_every_s: 2.0,
            give_up_after_s: None,
            override_key: OverrideKey::default(),
        }
    }
}

/// What the drive side refused and saw, for the end-of-run summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriveStats {
    /// Frames handed to the stack.
    pub frames: u64,
    /// Frames refused as older than `max_age_s` (or from the future).
    pub frames_stale: u64,
    /// Frames refused as not newer than the last one.
    pub frames_out_of_order: u64,
    /// Frames whose images did not make a frame (encoding, size, no camera info yet).
    pub frames_bad: u64,
    /// Image triples never completed (one image lost), dropped when a newer frame completed.
    pub frames_incomplete: u64,
    /// Poses handed to the stack.
    pub poses: u64,
    /// Poses refused as stale (or from the future).
    pub poses_stale: u64,
    /// Poses refused as not newer than the last one.
    pub poses_out_of_order: u64,
    /// Poses that did not decode (non-finite, degenerate rotation).
    pub poses_bad: u64,
    /// Samples rustdds could not decode.
    pub undecodable: u64,
    /// `LowState`s received.
    pub states: u64,
    /// Loco responses with a non-zero code.
    pub command_errors: u64,
    /// Times the connection was lost.
    pub connection_losses: u64,
    /// Times it came back.
    pub reconnections: u64,
    /// State subscriptions made anew while lost.
    pub retries: u64,
}

#[derive(Default)]
struct Pending {
    color: Option<Image>,
    depth: Option<Image>,
    labels: Option<Image>,
}

/// The stack's robot over DDS: poses from odometry, frames from three images, the operator's
/// override from the remote's key in `LowState`, commands through the [`Watchdog`].
pub struct DdsRobot {
    config: DriveConfig,
    mount: CameraMount,
    time: TimeBase,
    watchdog: Option<Watchdog>,
    low_state: Reader<LowState>,
    odometry: Reader<Odometry>,
    color: Reader<Image>,
    depth: Reader<Image>,
    labels: Reader<Image>,
    camera_info: Reader<CameraInfo>,
    responses: Reader<Response>,
    intrinsics: Option<PinholeIntrinsics>,
    pending: BTreeMap<(i32, u32), Pending>,
    last_frame: Option<f64>,
    last_pose: Option<f64>,
    override_held: bool,
    last_state: Option<Instant>,
    started: Instant,
    lost_since: Option<Instant>,
    last_retry_log: Option<Instant>,
    stats: DriveStats,
    // Kept last: the endpoints above belong to it.
    participant: DomainParticipant,
}

impl DdsRobot {
    /// Joins `network`, subscribes to the robot's topics and starts the watchdog.
    pub fn connect(
        network: &Network,
        config: DriveConfig,
        mount: CameraMount,
        time: TimeBase,
    ) -> Result<Self> {
        let participant = network.participant()?;
        let t = &config.topics;
        let s = sensor_qos();
        let watchdog = Watchdog::start(&participant, &t.loco_request, config.watchdog)?;
        Ok(Self {
            low_state: reader(&participant, &t.low_state, LowState::TYPE_NAME, &s)?,
            odometry: reader(&participant, &t.odometry, Odometry::TYPE_NAME, &s)?,
            color: reader(&participant, &t.color, Image::TYPE_NAME, &s)?,
            depth: reader(&participant, &t.depth, Image::TYPE_NAME, &s)?,
            labels: reader(&participant, &t.labels, Image::TYPE_NAME, &s)?,
            camera_info: reader(&participant, &t.camera_info, CameraInfo::TYPE_NAME, &s)?,
            responses: reader(&participant, &t.loco_response, Response::TYPE_NAME, &command_qos())?,
            watchdog: Some(watchdog),
            config,
            mount,
            time,
            intrinsics: None,
            pending: BTreeMap::new(),
            last_frame: None,
            last_pose: None,
            override_held: false,
            last_state: None,
            started: Instant::now(),
            lost_since: None,
            last_retry_log: None,
            stats: DriveStats::default(),
            participant,
        })
    }

    /// What was refused and seen so far.
    pub fn stats(&self) -> DriveStats {
        self.stats
    }

    /// Whether `LowState` has arrived within `lost_after_s`.
    pub fn connected(&self) -> bool {
        self.last_state.is_some() && self.lost_since.is_none()
    }

    /// Commands zero, stops the watchdog and returns its report and the stats.
    pub fn shutdown(mut self) -> (WatchdogReport, DriveStats) {
        let report = self.watchdog.take().map(Watchdog::stop).unwrap_or_default();
        (report, self.stats)
    }

    /// Whether a stamp at `t` (stack time) is fresh now.
    fn fresh(&self, t: f64, now: f64) -> bool {
        t >= now - self.config.max_age_s && t <= now + self.config.max_future_s
    }

    fn check_connection(&mut self) -> std::result::Result<(), RobotError> {
        let silent = self.last_state.map_or_else(|| self.started.elapsed(), |t| t.elapsed()).as_secs_f64();
        if silent < self.config.lost_after_s {
            return Ok(());
        }
        let now = Instant::now();
        if self.lost_since.is_none() {
            self.stats.connection_losses += 1;
            self.lost_since = Some(now);
            self.last_retry_log = Some(now);
            tracing::error!(
                topic = %self.config.topics.low_state,
                silent_s = silent,
                "connection to the robot lost: no state; commanding zero and waiting for it to come back"
            );
        } else if self.last_retry_log.is_some_and(|t| t.elapsed().as_secs_f64() >= self.config.retry_every_s)
        {
            self.last_retry_log = Some(now);
            self.stats.retries += 1;
            let topic = &self.config.topics.low_state;
            match reader(&self.participant, topic, LowState::TYPE_NAME, &sensor_qos()) {
                Ok(r) => self.low_state = r,
                Err(e) => tracing::warn!(error = %e, "resubscribing to the state failed"),
            }
            tracing::warn!(
                silent_s = silent,
                retry = self.stats.retries,
                "still no state from the robot; resubscribed"
            );
        }
        if let (Some(limit), Some(since)) = (self.config.give_up_after_s, self.lost_since)
            && since.elapsed().as_secs_f64() >= limit
        {
            return Err(RobotError::ConnectionLost(format!(
                "no state on {} for {silent:.1} s: giving up",
                self.config.topics.low_state
            )));
        }
        Ok(())
    }

    fn take_frames(&mut self, now: f64, events: &mut Vec<(f64, SensorEvent)>) {
        let key = |i: &Image| (i.header.stamp.sec, i.header.stamp.nanosec);
        let (mut bad, mut undecodable) = (0, 0);
        for info in drain(&mut self.camera_info, &mut undecodable) {
            match intrinsics_from_camera_info(&info) {
                Ok(k) => self.intrinsics = Some(k),
                Err(e) => {
                    bad += 1;
                    tracing::warn!(error = %e, "camera info refused");
                }
            }
        }
        for image in drain(&mut self.color, &mut undecodable) {
            let k = key(&image);
            self.pending.entry(k).or_default().color = Some(image);
        }
        for image in drain(&mut self.depth, &mut undecodable) {
            let k = key(&image);
            self.pending.entry(k).or_default().depth = Some(image);
        }
        for image in drain(&mut self.labels, &mut undecodable) {
            let k = key(&image);
            self.pending.entry(k).or_default().labels = Some(image);
        }
        self.stats.undecodable += undecodable;
        self.stats.frames_bad += bad;
        let complete: Vec<(i32, u32)> = self
            .pending
            .iter()
            .filter(|(_, p)| p.color.is_some() && p.depth.is_some() && p.labels.is_some())
            .map(|(k, _)| *k)
            .collect();
        for stamp in complete {
            // Everything older than a complete frame will never be used: drop it.
            let older: Vec<(i32, u32)> = self.pending.range(..stamp).map(|(k, _)| *k).collect();
            for k in older {
                self.pending.remove(&k);
                self.stats.frames_incomplete += 1;
            }
            let Some(Pending { color: Some(c), depth: Some(d), labels: Some(l) }) =
                self.pending.remove(&stamp)
            else {
                continue;
            };
            let t = self.time.local(&c.header.stamp);
            if !self.fresh(t, now) {
                self.stats.frames_stale += 1;
                tracing::debug!(t, now, "stale frame refused");
                continue;
            }
            if self.last_frame.is_some_and(|last| t <= last) {
                self.stats.frames_out_of_order += 1;
                tracing::debug!(t, "frame out of order refused");
                continue;
            }
            let Some(k) = self.intrinsics else {
                self.stats.frames_bad += 1;
                continue;
            };
            match frame_from_images(&c, &d, &l, &k, t) {
                Ok(frame) => {
                    self.last_frame = Some(t);
                    self.stats.frames += 1;
                    events.push((t, SensorEvent::Frame(frame)));
                }
                Err(e) => {
                    self.stats.frames_bad += 1;
                    tracing::warn!(error = %e, "frame refused");
                }
            }
        }
        // A stream that stopped completing frames must not grow without bound.
        while self.pending.len() > 16 {
            self.pending.pop_first();
            self.stats.frames_incomplete += 1;
        }
    }
}

impl Robot for DdsRobot {
    fn poll(&mut self) -> std::result::Result<Vec<SensorEvent>, RobotError> {
        let now = self.time.now_local();
        let mut undecodable = 0;
        let mut events: Vec<(f64, SensorEvent)> = Vec::new();
        let mut overrides = Vec::new();
        let states = drain(&mut self.low_state, &mut undecodable);
        if !states.is_empty() {
            self.stats.states += states.len() as u64;
            self.last_state = Some(Instant::now());
            if let Some(since) = self.lost_since.take() {
                self.stats.reconnections += 1;
                tracing::info!(lost_s = since.elapsed().as_secs_f64(), "connection to the robot is back");
            }
        }
        for state in &states {
            let held = self.config.override_key.held(state);
            if held != self.override_held {
                self.override_held = held;
                overrides.push(SensorEvent::OperatorOverride { active: held });
            }
        }
        for odom in drain(&mut self.odometry, &mut undecodable) {
            let t = self.time.local(&odom.header.stamp);
            if !self.fresh(t, now) {
                self.stats.poses_stale += 1;
                continue;
            }
            if self.last_pose.is_some_and(|last| t <= last) {
                self.stats.poses_out_of_order += 1;
                continue;
            }
            match pose_from_odometry(&odom, t) {
                Ok(pose) => {
                    self.last_pose = Some(t);
                    self.stats.poses += 1;
                    events.push((t, SensorEvent::Pose(pose)));
                }
                Err(e) => {
                    self.stats.poses_bad += 1;
                    tracing::warn!(error = %e, "pose refused");
                }
            }
        }
        self.take_frames(now, &mut events);
        for response in drain(&mut self.responses, &mut undecodable) {
            if response.header.status.code != 0 {
                self.stats.command_errors += 1;
                tracing::warn!(
                    code = response.header.status.code,
                    api_id = response.header.identity.api_id,
                    "the robot refused a command"
                );
            }
        }
        self.stats.undecodable += undecodable;
        self.check_connection()?;
        // The operator's edges first (as the bench delivers them), then sensors in time order.
        events.sort_by(|a, b| a.0.total_cmp(&b.0));
        overrides.extend(events.into_iter().map(|(_, e)| e));
        Ok(overrides)
    }

    fn send(&mut self, command: VelocityCommand) -> std::result::Result<(), RobotError> {
        // While the robot is unreachable the stack's data goes stale and it sends stops anyway;
        // sending them keeps the watchdog from reporting a stall.
        let watchdog = self.watchdog.as_ref().ok_or(RobotError::ShutDown)?;
        watchdog.send(command).map_err(|e| RobotError::Failed(e.to_string()))
    }

    fn camera_mount(&self) -> CameraMount {
        self.mount
    }
}

/// Wall-clock time in the stack's [`TimeBase`], with a stop flag (set by a signal handler) that
/// ends the loop at its next wait.
#[derive(Clone, Debug)]
pub struct WallClock {
    time: TimeBase,
    stop: Arc<AtomicBool>,
}

impl WallClock {
    /// A clock on `time` that ends the loop once `stop` is set.
    pub fn new(time: TimeBase, stop: Arc<AtomicBool>) -> Self {
        Self { time, stop }
    }
}

impl Clock for WallClock {
    fn now(&self) -> f64 {
        self.time.now_local()
    }

    fn wait_until(&mut self, t: f64) -> std::result::Result<(), RobotError> {
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return Err(RobotError::Stopped);
            }
            let left = t - self.now();
            if left <= 0.0 {
                return Ok(());
            }
            std::thread::sleep(Duration::from_secs_f64(left.min(0.02)));
        }
    }
}

impl From<DdsError> for RobotError {
    fn from(e: DdsError) -> Self {
        RobotError::Failed(e.to_string())
    }
}
