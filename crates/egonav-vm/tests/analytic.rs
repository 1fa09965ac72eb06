//! The visual memory against scenes whose panorama can be computed by hand.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use egonav_core::math::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, yaw_rotation};
use egonav_core::{CameraMount, PinholeIntrinsics, SemanticClass};
use egonav_vm::panorama::{COLS, ROWS, column_of, pixel_direction};
use egonav_vm::synthetic::{BoxRoom, SolidBox};
use egonav_vm::{Carving, DepthCleaning, FrameBuffer, KeyframePolicy, PreparedFrame, VisualMemory, VmConfig};

const RIG: [f32; 3] = [4.0, 3.0, 1.3];

fn rig_pose(position: [f32; 3], yaw_deg: f32, roll_deg: f32, pitch_deg: f32) -> Isometry3 {
    Isometry3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        yaw_rotation(yaw_deg.to_radians())
            * UnitQuaternion::from_euler_angles(roll_deg.to_radians(), pitch_deg.to_radians(), 0.0),
    )
}

/// An 8 × 6 × 3 m room.
fn room() -> BoxRoom {
    BoxRoom::new(8.0, 6.0, 3.0)
}

fn marker(center: [f32; 2], class: SemanticClass) -> SolidBox {
    SolidBox {
        min: Point3::new(center[0] - 0.1, center[1] - 0.1, 0.0),
        max: Point3::new(center[0] + 0.1, center[1] + 0.1, 2.0),
        class,
        color: [250, 0, 250],
    }
}

/// A chest camera 10 cm ahead of the rig origin, pitched down 10°.
fn mount() -> CameraMount {
    CameraMount::forward_looking(Vector3::new(0.1, 0.0, 0.0), 10f32.to_radians())
}

/// Frames from a rig turning in place through eight headings at `position`, tilted by roll and
/// pitch, without edge filtering (the scenes have exact depth).
fn sweep(room: &BoxRoom, position: [f32; 3], roll_deg: f32, pitch_deg: f32) -> FrameBuffer {
    let k = PinholeIntrinsics::d455(424, 240);
    let cleaning = DepthCleaning { edge_filter: false, ..Default::default() };
    let mut buffer = FrameBuffer::new(32, KeyframePolicy::EveryFrame, cleaning).unwrap();
    for i in 0..8 {
        let pose = rig_pose(position, i as f32 * 45.0, roll_deg, pitch_deg);
        let frame = room.render(i as f64 * 0.05, &k, &mount(), &pose).unwrap();
        assert!(buffer.push(frame, &pose, &mount()).unwrap());
    }
    buffer
}

fn vm_at(buffer: &FrameBuffer, position: [f32; 3], yaw_deg: f32) -> VisualMemory {
    VisualMemory::build(buffer, &rig_pose(position, yaw_deg, 0.0, 0.0), &VmConfig::default()).unwrap()
}

#[test]
fn box_room_gives_known_ranges_at_known_pixels() {
    let vm = vm_at(&sweep(&room(), RIG, 0.0, 0.0), RIG, 0.0);
    // Just above the horizon: forward wall 4 m, left and right walls 3 m, back wall 4 m.
    for (col, expected) in [(180, 4.0), (90, 3.0), (270, 3.0), (0, 4.0), (359, 4.0)] {
        let r = vm.range(89, col);
        assert!((r - expected).abs() < 0.01, "column {col}: range {r}, expected {expected}");
        assert_eq!(vm.class(89, col), SemanticClass::Wall.index());
    }
    // Row 110 looks 20-21° down at the floor 1.3 m below; the nearest point of that cell lies on
    // its lower edge, at 1.3 / sin(21°) ≈ 3.63 m.
    let r = vm.range(110, 180);
    let expected = 1.3 / 21f32.to_radians().sin();
    assert!((r - expected).abs() < 0.003 * expected, "floor: range {r}, expected {expected}");
    assert_eq!(vm.class(110, 180), SemanticClass::Ground.index());
    // Far above the camera's view nothing was seen.
    assert!(!vm.observed(5, 180));

    // Every observed pixel agrees with the exact range along its centre direction, within the
    // spread of ranges inside one 1° cell.
    let origin = Point3::from(RIG);
    let mut checked = 0;
    for row in 0..ROWS {
        for col in 0..COLS {
            if vm.observed(row, col) {
                let exact = room().range_along(&origin, &pixel_direction(row, col)).unwrap();
                let r = vm.range(row, col);
                assert!((r - exact).abs() <= 0.03 * exact + 0.01, "({row}, {col}): {r} vs exact {exact}");
                checked += 1;
            }
        }
    }
    assert!(checked > 20_000, "the sweep covers most of the view band: {checked} pixels");
}

#[test]
fn pure_yaw_shifts_the_panorama_by_that_many_columns() {
    let buffer = sweep(&room(), RIG, 0.0, 0.0);
    let vm0 = vm_at(&buffer, RIG, 0.0);
    for yaw in [30i32, -75, 180] {
        let vm = vm_at(&buffer, RIG, yaw as f32);
        let (mut same, mut total) = (0, 0);
        for row in 0..ROWS {
            for col in 0..COLS {
                let shifted = (col as i32 + yaw).rem_euclid(COLS as i32) as usize;
                if vm0.observed(row, col) || vm.observed(row, shifted) {
                    total += 1;
                    let (a, b) = (vm0.range(row, col), vm.range(row, shifted));
                    if (a - b).abs() < 0.01 && vm0.class(row, col) == vm.class(row, shifted) {
                        same += 1;
                    }
                }
            }
        }
        // Only points lying within float rounding of a bin boundary may change bins.
        assert!(same as f32 > 0.995 * total as f32, "yaw {yaw}: {same} of {total} pixels shifted");
    }
}

#[test]
fn roll_and_pitch_of_the_rig_do_not_tilt_the_panorama() {
    // The same room seen by a level rig and by one rolled 8° and pitched 6°.
    let level = vm_at(&sweep(&room(), RIG, 0.0, 0.0), RIG, 0.0);
    let tilted_buffer = sweep(&room(), RIG, 8.0, 6.0);
    let tilted = vm_at(&tilted_buffer, RIG, 0.0);
    let mut diffs = Vec::new();
    for row in 0..ROWS {
        for col in 0..COLS {
            if level.observed(row, col) && tilted.observed(row, col) {
                diffs.push((level.range(row, col) - tilted.range(row, col)).abs());
            }
        }
    }
    diffs.sort_by(f32::total_cmp);
    let median = diffs[diffs.len() / 2];
    let p99 = diffs[diffs.len() * 99 / 100];
    assert!(
        diffs.len() > 15_000 && median < 0.005 && p99 < 0.05,
        "n {} median {median} p99 {p99}",
        diffs.len()
    );
    // The panorama's frame is the rig's yaw only: asking at a tilted pose changes nothing.
    let at_tilted_pose =
        VisualMemory::build(&tilted_buffer, &rig_pose(RIG, 0.0, 8.0, 6.0), &VmConfig::default()).unwrap();
    let same = (0..ROWS * COLS)
        .filter(|i| (at_tilted_pose.channel(3)[*i] - tilted.channel(3)[*i]).abs() < 1e-4)
        .count();
    assert!(same as f32 > 0.999 * (ROWS * COLS) as f32, "{same}");
}

#[test]
fn forward_is_column_180_left_column_90_and_the_seam_wraps_behind() {
    let room = room()
        .with_box(marker([6.0, 3.0], SemanticClass::Obstacle)) // 2 m ahead
        .with_box(marker([4.0, 5.0], SemanticClass::Door)) // 2 m left
        .with_box(marker([2.0, 3.0], SemanticClass::Movable)); // 2 m behind
    let vm = vm_at(&sweep(&room, RIG, 0.0, 0.0), RIG, 0.0);
    assert_eq!(vm.class(89, 180), SemanticClass::Obstacle.index());
    assert_eq!(vm.class(89, 179), SemanticClass::Obstacle.index());
    assert_eq!(vm.class(89, 90), SemanticClass::Door.index());
    assert_eq!(vm.class(89, 270), SemanticClass::Wall.index());
    assert_eq!(vm.class(89, 0), SemanticClass::Movable.index());
    assert_eq!(vm.class(89, 359), SemanticClass::Movable.index());
    // The marker's front face is 1.9 m away, straight ahead.
    assert!((vm.range(89, 180) - 1.9).abs() < 0.01, "{}", vm.range(89, 180));
    // The box behind spans ±2.9° around the seam: columns 357..=359 and 0..=2, contiguous.
    let behind: Vec<usize> =
        (0..COLS).filter(|c| vm.class(89, *c) == SemanticClass::Movable.index()).collect();
    assert_eq!(behind, [0, 1, 2, 357, 358, 359]);
}

/// One keyframe of explicit points in the rig frame, seen from the rig at `pose`.
fn points_frame(pose: Isometry3, points: &[([f32; 3], SemanticClass)]) -> PreparedFrame {
    PreparedFrame {
        stamp: 0.0,
        world_from_rig: pose,
        x: points.iter().map(|p| p.0[0]).collect(),
        y: points.iter().map(|p| p.0[1]).collect(),
        z: points.iter().map(|p| p.0[2]).collect(),
        rgb: points.iter().map(|_| [9, 9, 9]).collect(),
        class: points.iter().map(|p| p.1.index()).collect(),
    }
}

#[test]
fn the_nearest_surface_wins_whatever_the_order() {
    let far = ([5.0, 0.0, 0.01], SemanticClass::Wall);
    let near = ([2.0, 0.0, 0.004], SemanticClass::Movable);
    let pose = rig_pose([0.0; 3], 0.0, 0.0, 0.0);
    for order in [[far, near], [near, far]] {
        let mut buffer = FrameBuffer::new(4, KeyframePolicy::EveryFrame, DepthCleaning::default()).unwrap();
        // The two points in separate keyframes, so both the within-frame and the cross-frame
        // (and cross-thread) merge are exercised.
        buffer.push_prepared(points_frame(pose, &order[..1]));
        buffer.push_prepared(points_frame(pose, &order[1..]));
        let vm = VisualMemory::build(&buffer, &pose, &VmConfig::default()).unwrap();
        assert_eq!(vm.observed_count(), 1);
        assert!((vm.range(89, 180) - 2.0).abs() < 1e-5);
        assert_eq!(vm.class(89, 180), SemanticClass::Movable.index());
        assert_eq!(vm.rgb(89, 180), [9.0 / 255.0; 3]);
    }
}

#[test]
fn points_out_of_range_are_dropped() {
    // A 24 m hall; the back wall is 9 m behind a rig at x = 10, seen there and kept, and 12 m
    // behind once the rig walked to x = 13: dropped (the range channel stops at 10 m).
    let hall = BoxRoom::new(24.0, 6.0, 3.0);
    let hall = BoxRoom { min: Point3::new(1.0, 0.0, 0.0), ..hall };
    let buffer = sweep(&hall, [10.0, 3.0, 1.3], 0.0, 0.0);
    let here = vm_at(&buffer, [10.0, 3.0, 1.3], 0.0);
    assert!((here.range(89, 0) - 9.0).abs() < 0.01, "{}", here.range(89, 0));
    let later = vm_at(&buffer, [13.0, 3.0, 1.3], 0.0);
    assert!(!later.observed(89, 0), "12 m behind: {}", later.range(89, 0));
    assert!(later.observed(89, 90), "the side wall 3 m away stays");
    // The front wall at x = 24 is 14 m from x = 10: the depth cleaning never let it in.
    assert!(!here.observed(89, 180));
    // And the limit is a config value.
    let near_only = VisualMemory::build(
        &buffer,
        &rig_pose([10.0, 3.0, 1.3], 0.0, 0.0, 0.0),
        &VmConfig { max_range: 5.0, ..Default::default() },
    )
    .unwrap();
    assert!(!near_only.observed(89, 0) && near_only.observed(89, 90));
}

#[test]
fn the_same_input_gives_the_same_panorama_on_any_thread_count() {
    let buffer = sweep(&room().with_box(marker([6.0, 3.0], SemanticClass::Obstacle)), RIG, 3.0, -2.0);
    let build = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| vm_at(&buffer, RIG, 12.0))
    };
    let one = build(1);
    assert_eq!(one, build(2));
    assert_eq!(one, build(5));
}

#[test]
fn a_pixel_stride_of_two_keeps_the_panorama() {
    let room = room().with_box(marker([6.0, 3.0], SemanticClass::Obstacle));
    let k = PinholeIntrinsics::d455(424, 240);
    let build = |pixel_stride| {
        let cleaning = DepthCleaning { edge_filter: false, pixel_stride, ..Default::default() };
        let mut buffer = FrameBuffer::new(32, KeyframePolicy::EveryFrame, cleaning).unwrap();
        for i in 0..8 {
            let pose = rig_pose(RIG, i as f32 * 45.0, 0.0, 0.0);
            buffer.push(room.render(0.0, &k, &mount(), &pose).unwrap(), &pose, &mount()).unwrap();
        }
        (buffer.point_count(), vm_at(&buffer, RIG, 0.0))
    };
    let ((all_points, all), (some_points, strided)) = (build(1), build(2));
    assert_eq!(some_points * 4, all_points);
    // Every pixel the full buffer sees, the strided one sees too (up to the coverage's rim), with
    // the same class; ranges differ by where the nearest sample falls inside the 1° cell.
    let mut both = 0;
    let mut same_class = 0;
    let mut rel = Vec::new();
    for r in 0..ROWS {
        for c in 0..COLS {
            if all.observed(r, c) && strided.observed(r, c) {
                both += 1;
                same_class += usize::from(all.class(r, c) == strided.class(r, c));
                rel.push((all.range(r, c) - strided.range(r, c)).abs() / all.range(r, c));
            }
        }
    }
    rel.sort_by(f32::total_cmp);
    let (median, p95) = (rel[rel.len() / 2], rel[rel.len() * 95 / 100]);
    eprintln!("both {both} of {}, same class {same_class}, median {median}, p95 {p95}", all.observed_count());
    assert!(both as f32 > 0.99 * all.observed_count() as f32);
    assert!(same_class as f32 > 0.995 * both as f32);
    assert!(median < 0.002 && p95 < 0.02, "relative range differences: median {median}, p95 {p95}");
    assert!(DepthCleaning { pixel_stride: 0, ..Default::default() }.validate().is_err());
}

/// A rig that looked back, then ahead at a closed door 1.5 m away (two keyframes by place), then,
/// standing, ahead again once the door opened: the third frame is no keyframe.
fn door_buffer(ahead_after: &BoxRoom) -> FrameBuffer {
    let k = PinholeIntrinsics::d455(424, 240);
    let cleaning = DepthCleaning { edge_filter: false, ..Default::default() };
    let policy = KeyframePolicy::Travel { metres: 0.3, radians: 0.35 };
    let mut buffer = FrameBuffer::new(32, policy, cleaning).unwrap();
    let (back, ahead) = (rig_pose(RIG, 180.0, 0.0, 0.0), rig_pose(RIG, 0.0, 0.0, 0.0));
    let closed = door_room(true);
    for (i, (room, pose)) in [(&closed, back), (&closed, ahead), (ahead_after, ahead)].into_iter().enumerate()
    {
        let frame = room.render(i as f64 * 0.05, &k, &mount(), &pose).unwrap();
        assert_eq!(buffer.push(frame, &pose, &mount()).unwrap(), i < 2, "frame {i}");
    }
    buffer
}

/// The room with a post 1.1 m ahead and to the left, and a door leaf across the way 1.5 m ahead
/// when `closed`.
fn door_room(closed: bool) -> BoxRoom {
    let post = SolidBox {
        min: Point3::new(5.0, 3.4, 0.0),
        max: Point3::new(5.2, 3.6, 2.0),
        class: SemanticClass::Obstacle,
        color: [0, 200, 0],
    };
    let leaf = SolidBox {
        min: Point3::new(5.5, 1.0, 0.0),
        max: Point3::new(5.6, 3.3, 2.5),
        class: SemanticClass::Door,
        color: [120, 80, 40],
    };
    let room = room().with_box(post);
    if closed { room.with_box(leaf) } else { room }
}

#[test]
fn the_newest_frame_carves_what_it_sees_past() {
    let carving = VmConfig { carving: Some(Carving::DEFAULT), ..VmConfig::default() };
    let here = rig_pose(RIG, 0.0, 0.0, 0.0);
    let opened = door_buffer(&door_room(false));
    let paper = VisualMemory::build(&opened, &here, &VmConfig::default()).unwrap();
    let carved = VisualMemory::build(&opened, &here, &carving).unwrap();
    // Straight ahead, just above the horizon: the paper's panorama keeps the closed leaf 1.5 m
    // away (the frame that saw it open is no keyframe); carving sees through to the wall 4 m away.
    assert!((paper.range(89, 180) - 1.5).abs() < 0.01, "{}", paper.range(89, 180));
    assert_eq!(paper.class(89, 180), SemanticClass::Door.index());
    assert!((carved.range(89, 180) - 4.0).abs() < 0.01, "{}", carved.range(89, 180));
    assert_eq!(carved.class(89, 180), SemanticClass::Wall.index());
    // The post that is still there stays: toward its near face's middle (1.0 m ahead, 0.5 m left).
    let col = column_of(&Point3::new(1.0, 0.5, 0.0));
    for vm in [&paper, &carved] {
        assert_eq!(vm.class(89, col), SemanticClass::Obstacle.index(), "column {col}");
        assert!(vm.range(89, col) < 1.2, "{}", vm.range(89, col));
    }
    // Behind, where the newest frame did not look, the older keyframe stands.
    assert!((carved.range(89, 0) - 4.0).abs() < 0.01 && carved.class(89, 0) == SemanticClass::Wall.index());
    assert_eq!(carved.range(89, 0), paper.range(89, 0));

    // A door that stayed closed is not carved anywhere: where the paper's panorama saw a surface,
    // the carved one sees it at the same range or nearer (the newest frame enters it too).
    let still_closed = door_buffer(&door_room(true));
    let paper = VisualMemory::build(&still_closed, &here, &VmConfig::default()).unwrap();
    let carved = VisualMemory::build(&still_closed, &here, &carving).unwrap();
    let mut lost = 0;
    for row in 0..ROWS {
        for col in 0..COLS {
            if paper.observed(row, col)
                && !(carved.observed(row, col) && carved.range(row, col) <= paper.range(row, col) + 1e-4)
            {
                lost += 1;
            }
        }
    }
    assert_eq!(lost, 0, "pixels carving moved away, of {} observed", paper.observed_count());
    assert!((carved.range(89, 180) - 1.5).abs() < 0.01);
}

#[test]
fn carving_is_checked_and_off_by_default() {
    assert_eq!(VmConfig::default().carving, None, "the paper's panorama");
    let bad =
        VmConfig { carving: Some(Carving { margin_m: -0.1, margin_fraction: 0.05 }), ..VmConfig::default() };
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("vm.carving") && e.contains("-0.1"), "{e}");
    let nan = VmConfig {
        carving: Some(Carving { margin_m: 0.1, margin_fraction: f32::NAN }),
        ..VmConfig::default()
    };
    assert!(nan.validate().is_err());
}
