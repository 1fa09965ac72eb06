//! DDS samples (egonav-dds): the input as the CDR payload of every message type the stack or the
//! served robot reads — Unitree's `Request_` and `Response_`, `LowState_`, ROS 2's `Image`,
//! `CameraInfo` and `Odometry` — in both byte orders (rustdds' `from_bytes`, what the readers'
//! CDR adapter calls), and each decoded message through the codec that turns it into the stack's
//! types: `parse_set_velocity` on a request's JSON parameter (and on the input as text),
//! `pose_from_odometry`, `intrinsics_from_camera_info`, the override key of a state, and
//! `frame_from_images` with a decoded image in each role, against intrinsics of its own size (so
//! the size checks pass and the pixel decoding is reached) with each encoding we accept.
#![no_main]

use byteorder::{BigEndian, ByteOrder, LittleEndian};
use egonav_core::PinholeIntrinsics;
use egonav_dds::codec::{
    OverrideKey, frame_from_images, intrinsics_from_camera_info, parse_set_velocity, pose_from_odometry,
};
use egonav_dds::idl::ros2::{CameraInfo, Image, Odometry};
use egonav_dds::idl::unitree_api::{Request, Response};
use egonav_dds::idl::unitree_hg::LowState;
use libfuzzer_sys::fuzz_target;
use rustdds::serialization::from_bytes;

fn with_encoding(image: &Image, encoding: &str) -> Image {
    Image { encoding: encoding.to_string(), ..image.clone() }
}

fn decode<BO: ByteOrder>(data: &[u8]) {
    if let Ok((request, _)) = from_bytes::<Request, BO>(data) {
        let _ = parse_set_velocity(&request.parameter);
    }
    let _ = from_bytes::<Response, BO>(data);
    if let Ok((state, _)) = from_bytes::<LowState, BO>(data) {
        for bit in [0, 6, 15, 16, 255] {
            let _ = OverrideKey { bit }.held(&state);
        }
    }
    if let Ok((odometry, _)) = from_bytes::<Odometry, BO>(data) {
        let _ = pose_from_odometry(&odometry, 1.0);
    }
    if let Ok((info, _)) = from_bytes::<CameraInfo, BO>(data) {
        let _ = intrinsics_from_camera_info(&info);
    }
    if let Ok((image, _)) = from_bytes::<Image, BO>(data)
        && let Ok(k) = PinholeIntrinsics::from_hfov(image.width, image.height, 1.5)
    {
        let _ = frame_from_images(&image, &image, &image, &k, 0.0);
        let color = with_encoding(&image, "rgb8");
        let labels = with_encoding(&image, "mono8");
        for depth in ["32FC1", "16UC1"] {
            let _ = frame_from_images(&color, &with_encoding(&image, depth), &labels, &k, 0.0);
        }
    }
}

fuzz_target!(|data: &[u8]| {
    decode::<LittleEndian>(data);
    decode::<BigEndian>(data);
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = parse_set_velocity(text);
    }
});
