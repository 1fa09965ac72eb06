//! Topic names, API ids, DDS domains and the QoS of each topic.

use rustdds::{QosPolicies, QosPolicyBuilder, policy};
use serde::Deserialize;

/// Unitree's loco service name for the G1 (`LOCO_SERVICE_NAME = "sport"`, unitree_sdk2_python
/// `unitree_sdk2py/g1/loco/g1_loco_api.py`; the C++ SDK's `g1_loco_api.hpp` agrees). A client's
/// topics are `rt/api/<service>/request` and `rt/api/<service>/response`.
pub const LOCO_SERVICE: &str = "sport";
/// The loco API's version string (`LOCO_API_VERSION`, same file).
pub const LOCO_API_VERSION: &str = "1.0.0.0";
/// `ROBOT_API_ID_LOCO_SET_VELOCITY` (same file): parameter `{"velocity":[vx,vy,omega],"duration":s}`,
/// the SDK's `LocoClient::SetVelocity` (`g1_loco_client.py`).
pub const API_SET_VELOCITY: i64 = 7105;
/// `ROBOT_API_ID_LOCO_GET_FSM_ID` (same file): answered by the bench with `{"data": 500}`.
pub const API_GET_FSM_ID: i64 = 7001;
/// The FSM id of walking (`LocoClient::Start` sets 500).
pub const FSM_WALK: i64 = 500;
/// Response code for an API the served robot does not implement (ours: Unitree's SDK answers an
/// unknown API on the client side, `UT_ROBOT_TASK_UNKNOWN_ERROR`-style codes are not documented
/// for the loco service).
pub const CODE_NOT_IMPLEMENTED: i32 = 3104;

/// The real robot's DDS domain (Unitree's SDK default, `ChannelFactoryInitialize(0, …)`).
pub const ROBOT_DOMAIN: u16 = 0;
/// The bench's default DDS domain: neither the robot's 0 nor Unitree's simulator's 1
/// (unitree_mujoco), so `egonav sim serve` never shares a domain with either by default.
pub const BENCH_DOMAIN: u16 = 42;

/// Where each stream is published. Plain data with documented defaults; a drive config file
/// may change any of them (`[topics]`).
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Topics {
    /// Loco API requests (`rt/api/sport/request`).
    pub loco_request: String,
    /// Loco API responses (`rt/api/sport/response`).
    pub loco_response: String,
    /// The G1's low-level state, `unitree_hg` LowState (`rt/lowstate`).
    pub low_state: String,
    /// Colour, `sensor_msgs/Image` rgb8 (`rt/camera/color/image_raw`, the RealSense ROS 2
    /// wrapper's name).
    pub color: String,
    /// Depth aligned to colour, `sensor_msgs/Image` 32FC1 metres or 16UC1 millimetres
    /// (`rt/camera/aligned_depth_to_color/image_raw`).
    pub depth: String,
    /// Semantic class indices aligned to colour, `sensor_msgs/Image` mono8
    /// (`rt/camera/color/labels`; whichever segmenter the robot runs publishes here).
    pub labels: String,
    /// Colour intrinsics, `sensor_msgs/CameraInfo` (`rt/camera/color/camera_info`).
    pub camera_info: String,
    /// Rig odometry, `nav_msgs/Odometry` (`rt/odom`).
    pub odometry: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            loco_request: format!("rt/api/{LOCO_SERVICE}/request"),
            loco_response: format!("rt/api/{LOCO_SERVICE}/response"),
            low_state: "rt/lowstate".into(),
            color: "rt/camera/color/image_raw".into(),
            depth: "rt/camera/aligned_depth_to_color/image_raw".into(),
            labels: "rt/camera/color/labels".into(),
            camera_info: "rt/camera/color/camera_info".into(),
            odometry: "rt/odom".into(),
        }
    }
}

/// Commands and their answers: reliable, the last few kept (a lost stop must be resent, not
/// dropped).
pub fn command_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(policy::Reliability::Reliable { max_blocking_time: rustdds::Duration::from_millis(20) })
        .durability(policy::Durability::Volatile)
        .history(policy::History::KeepLast { depth: 8 })
        .build()
}

/// Sensor streams: best effort, newest only (a late frame is worth less than the next one; the
/// drive side refuses stale and out-of-order samples anyway). ROS 2's sensor-data profile.
pub fn sensor_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(policy::Reliability::BestEffort)
        .durability(policy::Durability::Volatile)
        .history(policy::History::KeepLast { depth: 4 })
        .build()
}

/// What the served robot writes sensors with: reliable, newest two kept. A best-effort reader
/// (the drive side's) still matches, and one that asks for reliability gets it; on loopback this
/// keeps frames from being lost to a full socket buffer.
pub fn sensor_writer_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(policy::Reliability::Reliable { max_blocking_time: rustdds::Duration::from_millis(20) })
        .durability(policy::Durability::Volatile)
        .history(policy::History::KeepLast { depth: 2 })
        .build()
}
