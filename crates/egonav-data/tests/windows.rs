//! Samples from a recorded demo walk, checked against the walk itself.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use egonav_core::math::Isometry3;
use egonav_core::{EgocentricFrame, PinholeIntrinsics, StampedPose};
use egonav_data::{Sample, SampleConfig, SampleIndex, mirror_sample};
use egonav_recording::{RecordingInfo, RecordingReader, RecordingWriter, SourceKind, WriterOptions};
use egonav_vm::synthetic::{BoxRoom, demo_mount, demo_walk};

fn record(dir: &std::path::Path, seconds: f64) -> RecordingReader {
    let k = PinholeIntrinsics::d455(106, 60);
    let info = RecordingInfo {
        source_kind: SourceKind::Synthetic,
        description: "demo walk".into(),
        intrinsics: k,
        camera_mount: demo_mount(),
        rig_from_odometry: Isometry3::identity(),
        pose_hz: 20.0,
        frame_hz: 20.0,
    };
    let room = BoxRoom::demo();
    let mut w = RecordingWriter::create(dir, &info, WriterOptions { sync: false }).unwrap();
    for i in 0..=(seconds * 20.0) as u64 {
        let t = i as f64 / 20.0;
        w.write_pose(&StampedPose { t, world_from_rig: demo_walk(t) }).unwrap();
        w.write_frame(&room.render(t, &k, &info.camera_mount, &demo_walk(t)).unwrap()).unwrap();
    }
    w.finish().unwrap();
    RecordingReader::open(dir).unwrap()
}

/// A walk that skips windows hands on the very windows the full stream has at those indices,
/// and `Visit::Stop` or the callback's `Break` end it there.
#[test]
fn a_walk_builds_only_the_windows_it_takes_and_stops_when_told() {
    use egonav_data::Visit;
    use std::ops::ControlFlow;
    let tmp = tempfile::tempdir().unwrap();
    let rec = record(tmp.path(), 12.0);
    let index = SampleIndex::new(&rec, SampleConfig::default()).unwrap();
    let mut every = Vec::new();
    index
        .for_each(|s| {
            every.push(s);
            Ok(())
        })
        .unwrap();
    let mut taken = Vec::new();
    let n = index
        .walk(
            |i| if i % 3 == 0 { Visit::Take } else { Visit::Skip },
            |i, s| {
                taken.push((i, s));
                Ok(ControlFlow::Continue(()))
            },
        )
        .unwrap();
    assert_eq!(n, 3);
    for (i, s) in &taken {
        assert_eq!(s, &every[*i], "window {i}: the skipping walk and the stream differ");
    }
    assert_eq!(taken.iter().map(|(i, _)| *i).collect::<Vec<_>>(), [0, 3, 6]);
    let stopped =
        index.walk(|i| if i < 4 { Visit::Take } else { Visit::Stop }, |_, _| Ok(ControlFlow::Continue(())));
    assert_eq!(stopped.unwrap(), 4);
    let mut calls = 0;
    let broken = index.walk(
        |_| Visit::Take,
        |_, _| {
            calls += 1;
            Ok(if calls == 2 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) })
        },
    );
    assert_eq!((broken.unwrap(), calls), (2, 2));
}

#[test]
fn windows_match_the_walk_and_stream_equals_random_access() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = record(tmp.path(), 12.0);
    let config = SampleConfig::default();
    let index = SampleIndex::new(&rec, config).unwrap();
    // Presents from 4.95 s (99 past steps) to 7.0 s (100 future steps), every 0.25 s.
    assert_eq!(index.len(), 9);
    assert!((index.present(0).unwrap() - 4.95).abs() < 1e-9);
    assert!((index.present(8).unwrap() - 6.95).abs() < 1e-9);

    let mut streamed: Vec<Sample> = Vec::new();
    let n = index
        .for_each(|s| {
            streamed.push(s);
            Ok(())
        })
        .unwrap();
    assert_eq!(n, 9);
    for (i, s) in streamed.iter().enumerate() {
        assert_eq!(s, &index.sample(i).unwrap(), "window {i}: streamed and random access differ");
        // The past ends at the egocentric origin; the future is the walk seen from the present.
        let last = s.past.position(99).unwrap();
        assert!(last.coords.xy().norm() < 1e-5 && last.z.abs() < 1e-5, "{last:?}");
        let ego = EgocentricFrame::of_rig(&demo_walk(s.t));
        for step in [0usize, 39, 99] {
            let expected = ego
                .to_ego(&(demo_walk(s.t + (step + 1) as f64 * 0.05) * egonav_core::math::Point3::origin()));
            assert!((s.future.position(step).unwrap() - expected).norm() < 1e-4, "step {step}");
        }
        // 5 s at 1.1 m/s on a 2.8 m circle turns 112° left: 2.6 m ahead, 3.9 m to the left.
        let end = s.future.position(99).unwrap();
        assert!((end.x - 2.6).abs() < 0.1 && (end.y - 3.86).abs() < 0.1, "{end:?}");
        assert!(s.vm.observed_count() > 1000);
        assert_eq!(s.rgb.len(), 3 * 240 * 432);
        assert!(s.rgb.iter().all(|v| (0.0..=1.0).contains(v)));
    }
}

#[test]
fn mirroring_reflects_trajectories_panorama_and_image() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = record(tmp.path(), 10.5);
    let index = SampleIndex::new(&rec, SampleConfig::default()).unwrap();
    let s = index.sample(0).unwrap();
    let m = mirror_sample(&s, 432, 240);
    assert!(m.mirrored);
    // The walk turns left (counter-clockwise); its mirror turns right.
    let (a, b) = (s.future.position(99).unwrap(), m.future.position(99).unwrap());
    assert!(a.y > 1.0 && (b.y + a.y).abs() < 1e-5 && (b.x - a.x).abs() < 1e-6);
    let (qa, qb) = (s.future.pose(50).unwrap().rotation, m.future.pose(50).unwrap().rotation);
    let yaw = |q: &egonav_core::math::UnitQuaternion| egonav_core::math::yaw_of(q);
    assert!((yaw(&qa) + yaw(&qb)).abs() < 1e-4, "heading mirrored: {} vs {}", yaw(&qa), yaw(&qb));
    // Column 90 (left) of the mirror is column 270 (right) of the original; forward stays.
    for row in [60, 89, 120] {
        assert_eq!(m.vm.range(row, 90), s.vm.range(row, 270));
        assert_eq!(m.vm.range(row, 180), s.vm.range(row, 180));
        assert_eq!(m.vm.range(row, 0), s.vm.range(row, 0));
    }
    assert_eq!(m.rgb[0], s.rgb[431]);
    let back = mirror_sample(&m, 432, 240);
    assert_eq!(back.vm, s.vm);
    assert_eq!(back.rgb, s.rgb);
    assert!((back.future.position(99).unwrap() - a).norm() < 1e-6);
}

#[test]
fn a_recording_too_short_for_a_window_has_no_samples() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = record(tmp.path(), 6.0);
    let index = SampleIndex::new(&rec, SampleConfig::default()).unwrap();
    assert!(index.is_empty());
    assert!(SampleIndex::new(&rec, SampleConfig { window_stride: 0, ..Default::default() }).is_err());
}

#[test]
fn start_windows_pad_the_past_with_the_first_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = record(tmp.path(), 12.0);
    let config = SampleConfig { min_history_steps: 0, ..Default::default() };
    let index = SampleIndex::new(&rec, config).unwrap();
    // Presents from 0 s (the first pose) to 7.0 s, every 0.25 s.
    assert_eq!(index.len(), 29);
    assert!(index.present(0).unwrap().abs() < 1e-9);
    assert!((index.present(20).unwrap() - 5.0).abs() < 1e-9);
    // At the first pose the whole past is that pose: standing at the egocentric origin.
    let s = index.sample(0).unwrap();
    for step in [0usize, 50, 99] {
        let p = s.past.position(step).unwrap();
        assert!(p.coords.norm() < 1e-5, "step {step}: {p:?}");
    }
    // At 2 s the first 60 steps are padding (the pose at 0 s) and the rest is the walk.
    let s = index.sample(8).unwrap();
    assert!((s.t - 2.0).abs() < 1e-9);
    let ego = EgocentricFrame::of_rig(&demo_walk(2.0));
    let start = ego.to_ego(&(demo_walk(0.0) * egonav_core::math::Point3::origin()));
    for step in [0usize, 30, 59] {
        assert!((s.past.position(step).unwrap() - start).norm() < 1e-4, "step {step}");
    }
    let walked = ego.to_ego(&(demo_walk(1.0) * egonav_core::math::Point3::origin()));
    assert!((s.past.position(79).unwrap() - walked).norm() < 1e-4);
    // The future still has to be recorded: the last present is 7.0 s, as by default.
    assert!((index.present(28).unwrap() - 7.0).abs() < 1e-9);
}

/// Two recordings of 9 windows each: at most 5 windows spread over both take every 4th (0, 4, 8
/// in the first, 12 and 16 in the second), each with its own VM indexed; an error of the caller's
/// stops the walk at once, and a stride of 0 is refused.
#[test]
fn a_window_plan_spreads_over_every_recording_and_the_walk_follows_it() {
    use egonav_data::windows::{for_each_window, window_plan};
    let tmp = tempfile::tempdir().unwrap();
    let dirs: Vec<std::path::PathBuf> = ["a", "b"].iter().map(|n| tmp.path().join(n)).collect();
    for d in &dirs {
        record(d, 12.0);
    }
    let plan = window_plan(&dirs, None, Some(5)).unwrap();
    assert_eq!((plan.stride, plan.count), (4, 5));
    assert_eq!(window_plan(&dirs, Some(2), None).unwrap().count, 9);
    assert!(window_plan(&dirs, Some(0), None).is_err());
    let mut seen = Vec::new();
    let n = for_each_window(&dirs, plan.stride, 5, |w| -> Result<(), egonav_data::DataError> {
        assert!(!w.obstacles.is_empty(), "window {} has its VM indexed", w.index);
        seen.push((w.index, w.recording.file_name().unwrap().to_string_lossy().into_owned()));
        Ok(())
    })
    .unwrap();
    assert_eq!(n, 5);
    let expected: Vec<(u64, String)> = [(0, "a"), (4, "a"), (8, "a"), (12, "b"), (16, "b")]
        .iter()
        .map(|(i, r)| (*i, r.to_string()))
        .collect();
    assert_eq!(seen, expected);
    let mut calls = 0;
    let stopped = for_each_window(&dirs, 1, usize::MAX, |_| {
        calls += 1;
        Err(egonav_data::DataError::Config { field: "test", value: "stop".into() })
    });
    assert!(stopped.is_err() && calls == 1, "{calls} calls");
}
