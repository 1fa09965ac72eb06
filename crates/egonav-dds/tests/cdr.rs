//! The message types' CDR is the IDL's: golden bytes written by cyclonedds' Python IDL
//! (`tests/dds/golden.py` over `tests/dds/egonav_idl.py`) decode to the values the script set and
//! encode back to the same bytes; and our codec round-trips through them.

#![allow(clippy::unwrap_used)]

use byteorder::LittleEndian;
use egonav_core::math::{Isometry3, Translation3, UnitQuaternion};
use egonav_core::{PinholeIntrinsics, RgbdFrame, StampedPose, VelocityCommand};
use egonav_dds::codec::{
    OverrideKey, camera_info, frame_from_images, frame_images, intrinsics_from_camera_info, odometry,
    parse_set_velocity, pose_from_odometry, velocity_request,
};
use egonav_dds::idl::ros2::{Image, Odometry, Time};
use egonav_dds::idl::unitree_api::Request;
use egonav_dds::idl::unitree_hg::LowState;
use rustdds::serialization::{from_bytes, to_vec};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// The golden file's payload after the 4-byte encapsulation header (CDR_LE, no options).
fn golden(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/golden/{name}.cdr", env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    assert_eq!(&bytes[..4], &[0, 1, 0, 0], "{path}: expected the CDR_LE encapsulation header");
    bytes[4..].to_vec()
}

fn roundtrip<T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug>(name: &str) -> T {
    let bytes = golden(name);
    let (value, used) = from_bytes::<T, LittleEndian>(&bytes).unwrap();
    assert_eq!(used, bytes.len(), "{name}: all bytes read");
    let again = to_vec::<T, LittleEndian>(&value).unwrap();
    assert_eq!(again, bytes, "{name}: re-encoded bytes differ from cyclonedds'");
    value
}

#[test]
fn request_matches_cyclonedds() {
    let r: Request = roundtrip("request");
    assert_eq!(r.header.identity.id, 1_234_567_890_123);
    assert_eq!(r.header.identity.api_id, 7105);
    assert_eq!(r.header.policy.priority, 3);
    assert!(!r.header.policy.noreply);
    assert_eq!(r.binary, vec![1, 2, 3]);
    let (cmd, duration) = parse_set_velocity(&r.parameter).unwrap();
    assert_eq!(cmd, VelocityCommand::new(0.5, 0.0, 0.25));
    assert!((duration - 0.15).abs() < 1e-6);
}

#[test]
fn low_state_matches_cyclonedds() {
    let s: LowState = roundtrip("low_state");
    assert_eq!(s.mode_machine, 5);
    assert_eq!(s.tick, 123_456);
    assert_eq!(s.imu_state.temperature, 40);
    assert_eq!(s.motor_state[34].sensor, [34, 68]);
    assert_eq!(s.motor_state[10].q, 5.0);
    assert_eq!(s.crc, 0xDEAD_BEEF);
    assert!(OverrideKey::default().held(&s), "the script holds F1");
}

#[test]
fn odometry_matches_cyclonedds() {
    let o: Odometry = roundtrip("odometry");
    assert_eq!(o.header.stamp, Time { sec: 1_765_000_000, nanosec: 250_000_000 });
    assert_eq!(o.child_frame_id, "rig");
    assert_eq!(o.pose.covariance[35], 35.0);
    assert_eq!(o.twist.twist.angular.z, 0.1);
}

#[test]
fn image_matches_cyclonedds() {
    let i: Image = roundtrip("image");
    assert_eq!((i.width, i.height, i.step), (3, 2, 9));
    assert_eq!(i.encoding, "rgb8");
    assert_eq!(i.data, (0..18).collect::<Vec<u8>>());
}

#[test]
fn velocity_request_says_what_the_sdk_says() {
    let r = velocity_request(7, VelocityCommand::new(0.4, -0.1, 0.3), 0.15).unwrap();
    assert_eq!(r.header.identity.api_id, 7105);
    let json: serde_json::Value = serde_json::from_str(&r.parameter).unwrap();
    assert_eq!(json["velocity"].as_array().map(Vec::len), Some(3));
    assert!((json["duration"].as_f64().unwrap() - 0.15).abs() < 1e-6);
    assert!(parse_set_velocity(r#"{"velocity":[1,2],"duration":1}"#).is_err());
    assert!(parse_set_velocity(r#"{"velocity":[0,0,0],"duration":-1}"#).is_err());
}

fn frame() -> RgbdFrame {
    let k = PinholeIntrinsics::d455(8, 4);
    let n = 32;
    let rgb = (0..n).map(|i| [i as u8, (2 * i) as u8, 255 - i as u8]).collect();
    let depth = (0..n).map(|i| if i % 5 == 0 { 0.0 } else { 0.3 + i as f32 * 0.1 }).collect();
    let semantic = (0..n).map(|i| (i % 8) as u8).collect();
    RgbdFrame::new(12.5, k, rgb, depth, semantic).unwrap()
}

#[test]
fn frames_round_trip_exactly_through_three_images() {
    let f = frame();
    let [c, d, l] = frame_images(&f, 1_765_000_012.5);
    assert_eq!((c.encoding.as_str(), d.encoding.as_str(), l.encoding.as_str()), ("rgb8", "32FC1", "mono8"));
    assert_eq!(c.header, d.header);
    // Through CDR, as on the wire.
    let wire =
        |i: &Image| from_bytes::<Image, LittleEndian>(&to_vec::<Image, LittleEndian>(i).unwrap()).unwrap().0;
    let (c, d, l) = (wire(&c), wire(&d), wire(&l));
    let k = intrinsics_from_camera_info(&camera_info(f.intrinsics(), 0.0)).unwrap();
    assert_eq!(k, *f.intrinsics());
    let back = frame_from_images(&c, &d, &l, &k, 12.5).unwrap();
    assert_eq!(back, f, "rgb, depth (no return stays 0) and labels are exact");
    // 16UC1 millimetres, as RealSense publishes.
    let mut mm = d.clone();
    mm.encoding = "16UC1".into();
    mm.step = 16;
    mm.data = f.depth().iter().flat_map(|m| ((m * 1000.0).round() as u16).to_le_bytes()).collect();
    let back = frame_from_images(&c, &mm, &l, &k, 12.5).unwrap();
    assert!(back.depth().iter().zip(f.depth()).all(|(a, b)| (a - b).abs() <= 0.0006));
    // Disagreements are refused, naming what.
    let mut small = c.clone();
    small.width = 4;
    let err = frame_from_images(&small, &d, &l, &k, 12.5).unwrap_err().to_string();
    assert!(err.contains("colour image is 4×4"), "{err}");
    let mut odd = l.clone();
    odd.encoding = "bgr8".into();
    assert!(frame_from_images(&c, &d, &odd, &k, 12.5).unwrap_err().to_string().contains("bgr8"));
}

#[test]
fn poses_round_trip_exactly_through_odometry() {
    let pose = StampedPose {
        t: 3.25,
        world_from_rig: Isometry3::from_parts(
            Translation3::new(1.25, -3.5, 1.1),
            UnitQuaternion::from_euler_angles(0.01, -0.02, 2.5),
        ),
    };
    let o = odometry(&pose, 1_765_000_003.25);
    let o = from_bytes::<Odometry, LittleEndian>(&to_vec::<Odometry, LittleEndian>(&o).unwrap()).unwrap().0;
    let back = pose_from_odometry(&o, 3.25).unwrap();
    assert_eq!(back.world_from_rig.translation, pose.world_from_rig.translation);
    assert!(back.world_from_rig.rotation.angle_to(&pose.world_from_rig.rotation) < 1e-6);
    let mut bad = o.clone();
    bad.pose.pose.orientation = egonav_dds::idl::ros2::Quaternion::default();
    assert!(pose_from_odometry(&bad, 3.25).is_err());
}

#[test]
fn override_key_sets_and_reads_one_bit() {
    let mut s = LowState::default();
    let key = OverrideKey::default();
    assert!(!key.held(&s));
    key.set(&mut s, true);
    assert_eq!(s.wireless_remote[2], 0x40);
    assert!(key.held(&s));
    key.set(&mut s, false);
    assert!(!key.held(&s));
}

#[test]
fn time_stamps_split_into_seconds_and_nanoseconds() {
    let t = Time::from_secs(1_765_000_000.05);
    assert_eq!(t.sec, 1_765_000_000);
    assert!((i64::from(t.nanosec) - 50_000_000).abs() < 1000);
}
