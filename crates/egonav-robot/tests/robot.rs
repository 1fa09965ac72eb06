//! The G1 models: Unitree's official description loads with its known facts, and our simplified
//! `robots/g1` model agrees with it in forward kinematics and shape.

#![allow(clippy::unwrap_used, reason = "test helpers may panic")]

use std::path::PathBuf;

use egonav_robot::{JointKind, JointPositions, LinkShape, RobotModel, SensorRig};

fn official_urdf() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/assets/unitree_g1/g1_29dof_rev_1_0.urdf");
    if p.exists() {
        Some(p)
    } else {
        eprintln!(
            "SKIPPED: Unitree's official G1 files are not at {} (../shared/assets absent)",
            p.display()
        );
        None
    }
}

const CHECKED_LINKS: [&str; 7] = [
    "left_ankle_roll_link",
    "right_ankle_roll_link",
    "left_rubber_hand",
    "right_rubber_hand",
    "left_wrist_yaw_link",
    "head_link",
    "torso_link",
];

fn poses() -> Vec<JointPositions> {
    let mk =
        |pairs: &[(&str, f32)]| pairs.iter().map(|(n, v)| (n.to_string(), *v)).collect::<JointPositions>();
    vec![
        JointPositions::new(),
        // Mid-stride with swinging arms.
        mk(&[
            ("left_hip_pitch_joint", -0.5),
            ("left_knee_joint", 0.9),
            ("left_ankle_pitch_joint", -0.3),
            ("right_hip_pitch_joint", 0.3),
            ("right_knee_joint", 0.2),
            ("left_shoulder_pitch_joint", 0.6),
            ("right_shoulder_pitch_joint", -0.6),
            ("left_elbow_joint", 0.8),
        ]),
        // Twisted waist, raised arm, rolled hips.
        mk(&[
            ("waist_yaw_joint", 0.6),
            ("waist_roll_joint", 0.2),
            ("waist_pitch_joint", 0.3),
            ("right_shoulder_roll_joint", -1.2),
            ("right_elbow_joint", 1.0),
            ("right_wrist_yaw_joint", 0.7),
            ("left_hip_roll_joint", 0.3),
            ("right_hip_yaw_joint", -0.4),
        ]),
        // Crouch.
        mk(&[
            ("left_hip_pitch_joint", -1.2),
            ("right_hip_pitch_joint", -1.2),
            ("left_knee_joint", 2.0),
            ("right_knee_joint", 2.0),
            ("left_ankle_pitch_joint", -0.8),
            ("right_ankle_pitch_joint", -0.8),
            ("left_wrist_pitch_joint", 1.0),
            ("left_wrist_roll_joint", -1.0),
        ]),
    ]
}

#[test]
fn official_g1_facts() {
    let Some(path) = official_urdf() else { return };
    let model = RobotModel::load(&path).unwrap();
    assert_eq!(model.links.len(), 39);
    assert_eq!(model.joints.len(), 38);
    assert_eq!(model.revolute_joints().count(), 29);
    assert!((model.total_mass() - 33.34).abs() < 0.005, "total mass {}", model.total_mass());
    assert_eq!(model.links[model.root].name, "pelvis");
    let d435 = model.joints.iter().find(|j| model.links[j.child].name == "d435_link").unwrap();
    assert_eq!(model.links[d435.parent].name, "torso_link");
    assert!(
        model.joints.iter().filter(|j| j.kind == JointKind::Fixed).all(|j| j.axis == nalgebra::Vector3::x())
    );
    // Meshes: relative `meshes/*.STL` paths, binary files with a "solid" header.
    let meshes = model.load_meshes().unwrap();
    assert!(meshes.len() >= 30, "{} mesh files", meshes.len());
    assert!(meshes.values().all(|m| m.triangles.len() > 10));
    // Straight legs: the soles are 0.793 m below the pelvis; the head tops out near 1.32 m.
    let fk = model.forward_kinematics(&JointPositions::new());
    let mut zmin = f32::MAX;
    let mut zmax = f32::MIN;
    for (i, link) in model.links.iter().enumerate() {
        for v in &link.visuals {
            if let LinkShape::Mesh { path, .. } = &v.shape {
                let Some(mesh) = meshes.get(path) else { continue };
                for p in mesh.triangles.iter().flatten() {
                    let w = fk[i] * v.link_from_shape * nalgebra::Point3::new(p[0], p[1], p[2]);
                    zmin = zmin.min(w.z);
                    zmax = zmax.max(w.z);
                }
            }
        }
    }
    assert!((zmin + 0.793).abs() < 0.01, "sole {zmin} below pelvis");
    assert!((zmax - zmin - 1.32).abs() < 0.03, "height {}", zmax - zmin);
}

#[test]
fn our_g1_matches_the_official_kinematics() {
    let ours = RobotModel::g1().unwrap();
    assert_eq!((ours.links.len(), ours.joints.len(), ours.revolute_joints().count()), (39, 38, 29));
    assert!((ours.total_mass() - 33.34).abs() < 0.005);
    assert!(
        ours.links
            .iter()
            .flat_map(|l| l.visuals.iter().chain(&l.collisions))
            .all(|s| !matches!(s.shape, LinkShape::Mesh { .. })),
        "our model needs no meshes"
    );
    let rig = SensorRig::g1().unwrap();
    let Some(path) = official_urdf() else { return };
    let official = RobotModel::load(&path).unwrap();
    for q in poses() {
        let a = ours.forward_kinematics(&q);
        let b = official.forward_kinematics(&q);
        for name in CHECKED_LINKS {
            let (ia, ib) = (ours.link_index(name).unwrap(), official.link_index(name).unwrap());
            let d = (a[ia].translation.vector - b[ib].translation.vector).norm();
            assert!(d < 0.02, "{name}: {d} m apart at {q:?}");
            let angle = a[ia].rotation.angle_to(&b[ib].rotation);
            assert!(angle < 0.02, "{name}: {angle} rad apart");
        }
        // The chest camera, mounted on the torso in both.
        let (ta, tb) = (ours.link_index("torso_link").unwrap(), official.link_index("torso_link").unwrap());
        let mount = rig.link_from_rig * rig.camera_mount.rig_from_optical;
        let d = ((a[ta] * mount).translation.vector - (b[tb] * mount).translation.vector).norm();
        assert!(d < 0.02, "camera mount {d} m apart");
    }
}

#[test]
fn our_boxes_cover_the_official_meshes() {
    let Some(path) = official_urdf() else { return };
    let ours = RobotModel::g1().unwrap();
    let official = RobotModel::load(&path).unwrap();
    let meshes = official.load_meshes().unwrap();
    // The box stand-ins sit where the meshes are: centres of our visual boxes vs mesh bounding-box
    // centres, world frame, at every test pose.
    for q in poses() {
        let fa = ours.forward_kinematics(&q);
        let fb = official.forward_kinematics(&q);
        for (ib, link) in official.links.iter().enumerate() {
            let Some(v) = link.visuals.first() else { continue };
            let LinkShape::Mesh { path, .. } = &v.shape else { continue };
            let (lo, hi) = meshes[path].bounds().unwrap();
            let c =
                nalgebra::Point3::new((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0);
            let want = fb[ib] * v.link_from_shape * c;
            let ia = ours.link_index(&link.name).unwrap();
            let ov = &ours.links[ia].visuals[0];
            assert!(matches!(ov.shape, LinkShape::Box { .. }));
            let got = fa[ia] * ov.link_from_shape * nalgebra::Point3::origin();
            assert!((got - want).norm() < 0.02, "{}: box centre {} m off", link.name, (got - want).norm());
        }
    }
}

#[test]
fn rig_puts_the_camera_on_the_chest() {
    let ours = RobotModel::g1().unwrap();
    let rig = SensorRig::g1().unwrap();
    let torso = ours.link_pose(&JointPositions::new(), "torso_link").unwrap();
    let pelvis_height = 0.793;
    let cam = torso * rig.link_from_rig * rig.camera_mount.rig_from_optical;
    let z = cam.translation.z + pelvis_height;
    assert!((1.05..1.25).contains(&z), "camera {z} m above the floor");
    assert!(cam.translation.x > 0.05, "in front of the torso: {}", cam.translation.x);
    // Looking forward and slightly down.
    let forward = cam.rotation * nalgebra::Vector3::z();
    assert!(forward.x > 0.95 && forward.z < -0.1 && forward.z > -0.35, "{forward:?}");
    assert_eq!((rig.intrinsics.width, rig.intrinsics.height), (424, 240));
    assert!((rig.intrinsics.hfov().to_degrees() - 87.0).abs() < 0.01);
    let text = egonav_robot::G1_RIG_TEXT.replace("hfov_deg = 87.0", "hfov_deg = 200.0");
    let bad = SensorRig::from_toml_str(&text, std::path::Path::new("rig.toml"));
    let msg = bad.unwrap_err().to_string();
    assert!(msg.contains("rig.toml") && msg.contains("camera.hfov_deg") && msg.contains("200"), "{msg}");
}
