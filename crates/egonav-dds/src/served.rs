//! The bench's side of the wire: [`ServedRobot`] answers loco requests and publishes the state,
//! odometry and frames a G1 with its chest rig would, on the same topics and types. What is
//! published comes from whoever drives it (the bench, in `egonav sim serve`); this module knows
//! no simulator.

use std::time::Instant;

use egonav_core::{RgbdFrame, StampedPose, VelocityCommand};
use rustdds::DomainParticipant;

use crate::Result;
use crate::codec::{OverrideKey, camera_info, frame_images, odometry, parse_set_velocity};
use crate::idl::ros2::{CameraInfo, Image, Odometry};
use crate::idl::unitree_api::{Request, Response, ResponseHeader, ResponseStatus};
use crate::idl::unitree_hg::LowState;
use crate::topics::{
    API_GET_FSM_ID, API_SET_VELOCITY, CODE_NOT_IMPLEMENTED, FSM_WALK, Topics, command_qos, sensor_writer_qos,
};
use crate::transport::{Network, Reader, Writer, drain_stamped, reader, write, writer};

/// A `SET_VELOCITY` the served robot received.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReceivedCommand {
    /// The request's identity id.
    pub id: i64,
    /// The velocity.
    pub command: VelocityCommand,
    /// How long to hold it before stopping, s.
    pub duration_s: f64,
    /// When it was taken from the wire.
    pub received: Instant,
    /// When its writer wrote it (the DDS source timestamp), seconds since the epoch.
    pub sent: Option<f64>,
}

/// What the served robot answered and refused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServedStats {
    /// `SET_VELOCITY` requests accepted.
    pub commands: u64,
    /// Requests refused (bad parameter, unknown API).
    pub refused: u64,
    /// Samples that did not decode.
    pub undecodable: u64,
    /// Frames published.
    pub frames: u64,
    /// Poses published.
    pub poses: u64,
    /// States published.
    pub states: u64,
}

/// The robot's endpoints on the bench's side.
pub struct ServedRobot {
    topics: Topics,
    override_key: OverrideKey,
    requests: Reader<Request>,
    responses: Writer<Response>,
    low_state: Writer<LowState>,
    odometry: Writer<Odometry>,
    color: Writer<Image>,
    depth: Writer<Image>,
    labels: Writer<Image>,
    camera_info: Writer<CameraInfo>,
    stats: ServedStats,
    _participant: DomainParticipant,
}

impl ServedRobot {
    /// Joins `network` and creates the robot's endpoints.
    pub fn start(network: &Network, topics: Topics, override_key: OverrideKey) -> Result<Self> {
        let participant = network.participant()?;
        let (c, s_writer) = (command_qos(), sensor_writer_qos());
        Ok(Self {
            requests: reader(&participant, &topics.loco_request, Request::TYPE_NAME, &c)?,
            responses: writer(&participant, &topics.loco_response, Response::TYPE_NAME, &c)?,
            low_state: writer(&participant, &topics.low_state, LowState::TYPE_NAME, &s_writer)?,
            odometry: writer(&participant, &topics.odometry, Odometry::TYPE_NAME, &s_writer)?,
            color: writer(&participant, &topics.color, Image::TYPE_NAME, &s_writer)?,
            depth: writer(&participant, &topics.depth, Image::TYPE_NAME, &s_writer)?,
            labels: writer(&participant, &topics.labels, Image::TYPE_NAME, &s_writer)?,
            camera_info: writer(&participant, &topics.camera_info, CameraInfo::TYPE_NAME, &s_writer)?,
            topics,
            override_key,
            stats: ServedStats::default(),
            _participant: participant,
        })
    }

    /// What was answered and published so far.
    pub fn stats(&self) -> ServedStats {
        self.stats
    }

    fn answer(&mut self, request: &Request, code: i32, data: String) -> Result<()> {
        if request.header.policy.noreply {
            return Ok(());
        }
        let response = Response {
            header: ResponseHeader { identity: request.header.identity, status: ResponseStatus { code } },
            data,
            binary: Vec::new(),
        };
        write(&self.responses, response, &self.topics.loco_response)
    }

    /// The `SET_VELOCITY` requests that arrived since the last call, oldest first; every request
    /// is answered (code 0; `GET_FSM_ID` answers walking; anything else
    /// [`CODE_NOT_IMPLEMENTED`]), a bad parameter is refused with code `-1`.
    pub fn take_commands(&mut self) -> Result<Vec<ReceivedCommand>> {
        let mut undecodable = 0;
        let requests = drain_stamped(&mut self.requests, &mut undecodable);
        self.stats.undecodable += undecodable;
        let received = Instant::now();
        let mut out = Vec::new();
        for (request, sent) in requests {
            let identity = request.header.identity;
            match identity.api_id {
                API_SET_VELOCITY => match parse_set_velocity(&request.parameter) {
                    Ok((command, duration_s)) => {
                        self.stats.commands += 1;
                        out.push(ReceivedCommand { id: identity.id, command, duration_s, received, sent });
                        self.answer(&request, 0, String::new())?;
                    }
                    Err(e) => {
                        self.stats.refused += 1;
                        tracing::warn!(error = %e, "loco request refused");
                        self.answer(&request, -1, String::new())?;
                    }
                },
                API_GET_FSM_ID => self.answer(&request, 0, format!("{{\"data\":{FSM_WALK}}}"))?,
                other => {
                    self.stats.refused += 1;
                    tracing::warn!(api_id = other, "loco API not served by the bench");
                    self.answer(&request, CODE_NOT_IMPLEMENTED, String::new())?;
                }
            }
        }
        Ok(out)
    }

    /// Publishes `LowState` at `tick_ms` with the override key held while `operator_holding`.
    pub fn publish_state(&mut self, tick_ms: u32, operator_holding: bool) -> Result<()> {
        let mut state = LowState { mode_machine: 5, tick: tick_ms, ..LowState::default() };
        state.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
        self.override_key.set(&mut state, operator_holding);
        self.stats.states += 1;
        write(&self.low_state, state, &self.topics.low_state)
    }

    /// Publishes a pose as odometry stamped `stamp` (seconds since the epoch).
    pub fn publish_pose(&mut self, pose: &StampedPose, stamp: f64) -> Result<()> {
        self.stats.poses += 1;
        write(&self.odometry, odometry(pose, stamp), &self.topics.odometry)
    }

    /// Publishes a frame's camera info and three images stamped `stamp`.
    pub fn publish_frame(&mut self, frame: &RgbdFrame, stamp: f64) -> Result<()> {
        write(&self.camera_info, camera_info(frame.intrinsics(), stamp), &self.topics.camera_info)?;
        let [color, depth, labels] = frame_images(frame, stamp);
        write(&self.color, color, &self.topics.color)?;
        write(&self.depth, depth, &self.topics.depth)?;
        write(&self.labels, labels, &self.topics.labels)?;
        self.stats.frames += 1;
        Ok(())
    }
}

impl std::fmt::Debug for ServedRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServedRobot").field("topics", &self.topics).field("stats", &self.stats).finish()
    }
}
