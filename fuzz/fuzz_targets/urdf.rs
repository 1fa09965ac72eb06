//! Robot files (egonav-sim): the input as URDF text (`RobotModel::from_urdf_str`, what
//! `RobotModel::load` calls, then total mass and forward kinematics at zero joint positions), as
//! a rig file (`SensorRig::from_toml_str`), and as STL bytes (`parse_stl`, binary or ASCII).
#![no_main]

use std::path::Path;

use egonav_robot::{JointPositions, RobotModel, SensorRig, parse_stl};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(robot) = RobotModel::from_urdf_str(text, Path::new("robots/fuzz/robot.urdf")) {
            let _ = robot.total_mass();
            let _ = robot.forward_kinematics(&JointPositions::new());
        }
        let _ = SensorRig::from_toml_str(text, Path::new("robots/fuzz/rig.toml"));
    }
    if let Ok(mesh) = parse_stl(data) {
        let _ = mesh.bounds();
    }
});
