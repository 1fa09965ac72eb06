"""The IDL of egonav-dds's messages as cyclonedds Python dataclasses, written from the same
published sources (crates/egonav-dds/src/idl.rs names them): Unitree's unitree_api and unitree_hg,
ROS 2's sensor_msgs/Image and nav_msgs/Odometry. The tests use them as a DDS peer we did not
write, and to produce golden CDR bytes for the Rust round-trip tests.

No `from __future__ import annotations`: cyclonedds reads field annotations as live types.
"""
from dataclasses import dataclass, field

import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types


# unitree_api::msg::dds_ (unitree_sdk2_python unitree_sdk2py/idl/unitree_api/msg/dds_/)
@dataclass
@annotate.final
@annotate.autoid("sequential")
class RequestIdentity_(idl.IdlStruct, typename="unitree_api.msg.dds_.RequestIdentity_"):
    id: types.int64
    api_id: types.int64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class RequestLease_(idl.IdlStruct, typename="unitree_api.msg.dds_.RequestLease_"):
    id: types.int64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class RequestPolicy_(idl.IdlStruct, typename="unitree_api.msg.dds_.RequestPolicy_"):
    priority: types.int32
    noreply: bool


@dataclass
@annotate.final
@annotate.autoid("sequential")
class RequestHeader_(idl.IdlStruct, typename="unitree_api.msg.dds_.RequestHeader_"):
    identity: RequestIdentity_
    lease: RequestLease_
    policy: RequestPolicy_


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Request_(idl.IdlStruct, typename="unitree_api.msg.dds_.Request_"):
    header: RequestHeader_
    parameter: str
    binary: types.sequence[types.uint8]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class ResponseStatus_(idl.IdlStruct, typename="unitree_api.msg.dds_.ResponseStatus_"):
    code: types.int32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class ResponseHeader_(idl.IdlStruct, typename="unitree_api.msg.dds_.ResponseHeader_"):
    identity: RequestIdentity_
    status: ResponseStatus_


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Response_(idl.IdlStruct, typename="unitree_api.msg.dds_.Response_"):
    header: ResponseHeader_
    data: str
    binary: types.sequence[types.uint8]


# unitree_hg::msg::dds_ (unitree_sdk2py/idl/unitree_hg/msg/dds_/)
@dataclass
@annotate.final
@annotate.autoid("sequential")
class IMUState_(idl.IdlStruct, typename="unitree_hg.msg.dds_.IMUState_"):
    quaternion: types.array[types.float32, 4]
    gyroscope: types.array[types.float32, 3]
    accelerometer: types.array[types.float32, 3]
    rpy: types.array[types.float32, 3]
    temperature: types.int16


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorState_(idl.IdlStruct, typename="unitree_hg.msg.dds_.MotorState_"):
    mode: types.uint8
    q: types.float32
    dq: types.float32
    ddq: types.float32
    tau_est: types.float32
    temperature: types.array[types.int16, 2]
    vol: types.float32
    sensor: types.array[types.uint32, 2]
    motorstate: types.uint32
    reserve: types.array[types.uint32, 4]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowState_(idl.IdlStruct, typename="unitree_hg.msg.dds_.LowState_"):
    version: types.array[types.uint32, 2]
    mode_pr: types.uint8
    mode_machine: types.uint8
    tick: types.uint32
    imu_state: IMUState_
    motor_state: types.array[MotorState_, 35]
    wireless_remote: types.array[types.uint8, 40]
    reserve: types.array[types.uint32, 4]
    crc: types.uint32


# ROS 2 (ros2/common_interfaces), as ROS 2 names them on DDS.
@dataclass
@annotate.final
@annotate.autoid("sequential")
class Time_(idl.IdlStruct, typename="builtin_interfaces.msg.dds_.Time_"):
    sec: types.int32
    nanosec: types.uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Header_(idl.IdlStruct, typename="std_msgs.msg.dds_.Header_"):
    stamp: Time_
    frame_id: str


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Image_(idl.IdlStruct, typename="sensor_msgs.msg.dds_.Image_"):
    header: Header_
    height: types.uint32
    width: types.uint32
    encoding: str
    is_bigendian: types.uint8
    step: types.uint32
    data: types.sequence[types.uint8]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Point_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Point_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Quaternion_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Quaternion_"):
    x: types.float64
    y: types.float64
    z: types.float64
    w: types.float64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Pose_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Pose_"):
    position: Point_
    orientation: Quaternion_


@dataclass
@annotate.final
@annotate.autoid("sequential")
class PoseWithCovariance_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.PoseWithCovariance_"):
    pose: Pose_
    covariance: types.array[types.float64, 36]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Vector3_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Vector3_"):
    x: types.float64
    y: types.float64
    z: types.float64


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Twist_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.Twist_"):
    linear: Vector3_
    angular: Vector3_


@dataclass
@annotate.final
@annotate.autoid("sequential")
class TwistWithCovariance_(idl.IdlStruct, typename="geometry_msgs.msg.dds_.TwistWithCovariance_"):
    twist: Twist_
    covariance: types.array[types.float64, 36]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Odometry_(idl.IdlStruct, typename="nav_msgs.msg.dds_.Odometry_"):
    header: Header_
    child_frame_id: str
    pose: PoseWithCovariance_
    twist: TwistWithCovariance_


def sample_request():
    return Request_(
        header=RequestHeader_(
            identity=RequestIdentity_(id=1234567890123, api_id=7105),
            lease=RequestLease_(id=0),
            policy=RequestPolicy_(priority=3, noreply=False),
        ),
        parameter='{"velocity":[0.5,0.0,0.25],"duration":0.15}',
        binary=[1, 2, 3],
    )


def sample_low_state():
    motors = [
        MotorState_(mode=i % 3, q=0.5 * i, dq=-0.25 * i, ddq=0.0, tau_est=1.5, temperature=[30, 31],
                    vol=24.0, sensor=[i, 2 * i], motorstate=7, reserve=[0, 1, 2, 3])
        for i in range(35)
    ]
    remote = [0] * 40
    remote[2] = 0x40  # F1
    return LowState_(
        version=[1, 2], mode_pr=0, mode_machine=5, tick=123456,
        imu_state=IMUState_(quaternion=[1.0, 0.0, 0.0, 0.0], gyroscope=[0.1, 0.2, 0.3],
                            accelerometer=[0.0, 0.0, 9.81], rpy=[0.0, 0.0, 1.5], temperature=40),
        motor_state=motors, wireless_remote=remote, reserve=[9, 8, 7, 6], crc=0xDEADBEEF,
    )


def sample_odometry():
    return Odometry_(
        header=Header_(stamp=Time_(sec=1765000000, nanosec=250000000), frame_id="odom"),
        child_frame_id="rig",
        pose=PoseWithCovariance_(
            pose=Pose_(position=Point_(x=1.5, y=-2.25, z=1.25),
                       orientation=Quaternion_(x=0.0, y=0.0, z=0.5, w=0.8660254037844386)),
            covariance=[float(i) for i in range(36)]),
        twist=TwistWithCovariance_(
            twist=Twist_(linear=Vector3_(x=0.5, y=0.0, z=0.0), angular=Vector3_(x=0.0, y=0.0, z=0.1)),
            covariance=[0.0] * 36),
    )


def sample_image():
    return Image_(
        header=Header_(stamp=Time_(sec=1765000000, nanosec=50000000), frame_id="camera_color_optical_frame"),
        height=2, width=3, encoding="rgb8", is_bigendian=0, step=9, data=list(range(18)),
    )
