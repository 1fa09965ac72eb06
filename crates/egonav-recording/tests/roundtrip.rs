//! Write, read, compare; and every refusal the reader promises.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use egonav_core::math::{Isometry3, Translation3, UnitQuaternion, Vector3};
use egonav_core::{CameraMount, PinholeIntrinsics, RgbdFrame, StampedPose};
use egonav_recording::{
    RecordingError, RecordingInfo, RecordingReader, RecordingWriter, SourceKind, WriterOptions,
};

fn info() -> RecordingInfo {
    RecordingInfo {
        source_kind: SourceKind::Synthetic,
        description: "unit test".into(),
        intrinsics: PinholeIntrinsics::d455(32, 24),
        camera_mount: CameraMount::forward_looking(Vector3::new(0.1, 0.0, 0.05), 0.2),
        rig_from_odometry: Isometry3::translation(0.0, 0.0, -0.03),
        pose_hz: 20.0,
        frame_hz: 10.0,
    }
}

fn frame(i: u64) -> RgbdFrame {
    let k = info().intrinsics;
    let n = k.pixel_count();
    let rgb = (0..n).map(|p| [(p % 256) as u8, (i * 17 % 256) as u8, 200]).collect();
    // Whole millimetres, some pixels without a return.
    let depth = (0..n)
        .map(|p| if p % 7 == 0 { 0.0 } else { (300 + p as u32 * 3 + i as u32) as f32 / 1000.0 })
        .collect();
    let semantic = (0..n).map(|p| ((p + i as usize) % 8) as u8).collect();
    RgbdFrame::new(i as f64 * 0.1, k, rgb, depth, semantic).unwrap()
}

fn pose(i: u64) -> StampedPose {
    StampedPose {
        t: i as f64 * 0.05,
        world_from_rig: Isometry3::from_parts(
            Translation3::new(0.06 * i as f32, 0.01, 1.3),
            UnitQuaternion::from_euler_angles(0.01, -0.02, 0.03 * i as f32),
        ),
    }
}

/// Writes `frames` frames and twice as many poses; finishes when asked.
fn write(dir: &Path, frames: u64, finish: bool) {
    let mut w = RecordingWriter::create(dir, &info(), WriterOptions::default()).unwrap();
    for i in 0..frames {
        w.write_pose(&pose(2 * i)).unwrap();
        w.write_pose(&pose(2 * i + 1)).unwrap();
        assert_eq!(w.write_frame(&frame(i)).unwrap(), i);
    }
    if finish {
        let manifest = w.finish().unwrap();
        assert_eq!(manifest.frame_count, Some(frames));
    }
}

fn err(dir: &Path) -> String {
    RecordingReader::open(dir).unwrap_err().to_string()
}

#[test]
fn round_trip_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("walk");
    write(&dir, 5, true);
    let rec = RecordingReader::open(&dir).unwrap();
    assert_eq!(rec.info(), &info());
    assert_eq!(rec.frame_count(), 5);
    assert_eq!(rec.poses().len(), 10);
    for i in 0..5 {
        assert_eq!(rec.frame(i).unwrap(), frame(i as u64), "frame {i}");
    }
    for (i, p) in rec.poses().poses().iter().enumerate() {
        assert_eq!(p, &pose(i as u64), "pose {i}");
    }
    assert_eq!(rec.frame_index_at(0.25), Some(2));
    assert_eq!(rec.frame_index_at(-1.0), None);
    rec.verify().unwrap();
}

#[test]
fn refuses_another_manifest_version() {
    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 1, true);
    let path = tmp.path().join("manifest.json");
    let text = std::fs::read_to_string(&path).unwrap().replace("\"version\": 1", "\"version\": 2");
    std::fs::write(&path, text).unwrap();
    let e = err(tmp.path());
    assert!(e.contains("manifest.json") && e.contains("`version` = 2"), "{e}");
}

#[test]
fn refuses_wrong_units_and_unknown_fields() {
    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 1, true);
    let path = tmp.path().join("manifest.json");
    let original = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, original.replace("\"depth_image\": \"mm\"", "\"depth_image\": \"m\"")).unwrap();
    let e = err(tmp.path());
    assert!(e.contains("units.depth_image") && e.contains("\"m\""), "{e}");
    std::fs::write(&path, original.replace("\"complete\"", "\"colour\": 1, \"complete\"")).unwrap();
    assert!(err(tmp.path()).contains("colour"));
}

#[test]
fn refuses_missing_and_truncated_images() {
    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 3, true);
    let depth = tmp.path().join("depth/000001.png");
    let bytes = std::fs::read(&depth).unwrap();
    // Cut in half: the reader opens (the file is there) but refuses the frame.
    std::fs::write(&depth, &bytes[..bytes.len() / 2]).unwrap();
    let rec = RecordingReader::open(tmp.path()).unwrap();
    let e = rec.frame(1).unwrap_err().to_string();
    assert!(e.contains("depth/000001.png") && e.contains("truncated"), "{e}");
    assert!(rec.verify().is_err());
    assert!(rec.frame(0).is_ok());
    // Gone altogether: refused at open.
    std::fs::remove_file(&depth).unwrap();
    let e = err(tmp.path());
    assert!(e.contains("depth/000001.png"), "{e}");
}

#[test]
fn refuses_a_corrupt_image() {
    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 1, true);
    let rgb = tmp.path().join("rgb/000000.png");
    let mut bytes = std::fs::read(&rgb).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid..mid + 8].iter_mut().for_each(|b| *b ^= 0x5a);
    std::fs::write(&rgb, &bytes).unwrap();
    let e = RecordingReader::open(tmp.path()).unwrap().frame(0).unwrap_err().to_string();
    assert!(e.contains("rgb/000000.png") && e.contains("corrupt"), "{e}");
}

#[test]
fn refuses_non_monotonic_time() {
    let tmp = tempfile::tempdir().unwrap();
    let mut w = RecordingWriter::create(tmp.path(), &info(), WriterOptions::default()).unwrap();
    w.write_pose(&pose(3)).unwrap();
    let e = w.write_pose(&pose(2)).unwrap_err();
    assert!(
        matches!(e, RecordingError::NonMonotonic { t, previous, .. } if t == pose(2).t && previous == pose(3).t)
    );
    w.write_frame(&frame(1)).unwrap();
    assert!(w.write_frame(&frame(1)).is_err(), "equal stamps are refused too");
    w.finish().unwrap();

    // A hand-edited table is refused with its file, line and value.
    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 2, true);
    let path = tmp.path().join("poses.csv");
    let mut lines: Vec<String> = std::fs::read_to_string(&path).unwrap().lines().map(String::from).collect();
    lines.swap(2, 3);
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let e = err(tmp.path());
    assert!(e.contains("poses.csv:4") && e.contains("t = 0.05"), "{e}");
}

#[test]
fn refuses_a_truncated_table_of_a_finished_recording() {
    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 3, true);
    let path = tmp.path().join("frames.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    // Half a line cut off.
    std::fs::write(&path, &text[..text.len() - 10]).unwrap();
    let e = err(tmp.path());
    assert!(e.contains("frames.csv:4") && e.contains("truncated"), "{e}");
    // A whole line cut off: the count disagrees with the manifest.
    let keep: Vec<&str> = text.lines().take(3).collect();
    std::fs::write(&path, keep.join("\n") + "\n").unwrap();
    let e = err(tmp.path());
    assert!(e.contains("frames.csv") && e.contains("`frame_count` is 3"), "{e}");
}

#[test]
fn refuses_rows_pointing_elsewhere_and_bad_classes() {
    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 1, true);
    let path = tmp.path().join("frames.csv");
    let text = std::fs::read_to_string(&path).unwrap().replace("rgb/000000.png", "../../etc/passwd");
    std::fs::write(&path, text).unwrap();
    assert!(err(tmp.path()).contains("../../etc/passwd"));

    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 1, true);
    let k = info().intrinsics;
    image::GrayImage::from_pixel(k.width, k.height, image::Luma([9]))
        .save(tmp.path().join("semantic/000000.png"))
        .unwrap();
    let e = RecordingReader::open(tmp.path()).unwrap().frame(0).unwrap_err().to_string();
    assert!(e.contains("semantic/000000.png") && e.contains("class 9"), "{e}");
}

#[test]
fn an_interrupted_recording_is_refused_read_partially_and_resumed() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    write(dir, 3, false); // the writer "crashed": no finish
    assert!(matches!(RecordingReader::open(dir), Err(RecordingError::Unfinished { .. })));
    // What a crash mid-write leaves: half a pose row, and a frame whose images (one still a temp
    // file) were written but whose row never was.
    std::fs::OpenOptions::new()
        .append(true)
        .open(dir.join("poses.csv"))
        .and_then(|mut f| {
            use std::io::Write as _;
            f.write_all(b"0.3,0.1,0.0")
        })
        .unwrap();
    std::fs::copy(dir.join("rgb/000000.png"), dir.join("rgb/000003.png")).unwrap();
    std::fs::write(dir.join("depth/000003.png.tmp"), b"half").unwrap();

    let partial = RecordingReader::open_unfinished(dir).unwrap();
    assert_eq!((partial.frame_count(), partial.poses().len()), (3, 6));
    assert!(partial.had_partial_tail());
    partial.verify().unwrap();

    let mut w = RecordingWriter::resume(dir, WriterOptions::default()).unwrap();
    assert!(!dir.join("rgb/000003.png").exists() && !dir.join("depth/000003.png.tmp").exists());
    for i in 3..5 {
        w.write_pose(&pose(2 * i)).unwrap();
        w.write_pose(&pose(2 * i + 1)).unwrap();
        assert_eq!(w.write_frame(&frame(i)).unwrap(), i);
    }
    w.finish().unwrap();

    // The resumed recording equals one written in one go.
    let whole = tmp.path().join("whole");
    write(&whole, 5, true);
    let (a, b) = (RecordingReader::open(dir).unwrap(), RecordingReader::open(&whole).unwrap());
    assert_eq!(a.poses(), b.poses());
    for i in 0..5 {
        assert_eq!(a.frame(i).unwrap(), b.frame(i).unwrap());
    }
    for name in ["poses.csv", "frames.csv", "manifest.json", "rgb/000004.png", "depth/000002.png"] {
        assert_eq!(
            std::fs::read(dir.join(name)).unwrap(),
            std::fs::read(whole.join(name)).unwrap(),
            "{name}"
        );
    }
    assert!(RecordingWriter::resume(dir, WriterOptions::default()).is_err(), "finished: nothing to resume");
}

#[test]
fn refuses_to_overwrite() {
    let tmp = tempfile::tempdir().unwrap();
    write(tmp.path(), 1, true);
    let e = RecordingWriter::create(tmp.path(), &info(), WriterOptions::default()).unwrap_err().to_string();
    assert!(e.contains("not empty"), "{e}");
    let e = RecordingReader::open(tmp.path().join("nope")).unwrap_err().to_string();
    assert!(e.contains("nope/manifest.json"), "{e}");
}
