//! The simulated camera: exact depth in a box room, agreement with parry ray casts, glass that
//! depth sees through, and D455-like noise statistics.

#![allow(clippy::unwrap_used, reason = "test helpers may panic")]

use std::path::{Path, PathBuf};

use egonav_core::SemanticClass;
use egonav_core::math::{Isometry3, Point3, Real, Translation3, UnitQuaternion};
use egonav_sim::render::{CameraConfig, DepthNoise, Renderer};
use egonav_sim::scene::{Scene, SceneSpec, generate};
use egonav_sim::world::{World, WorldConfig};

fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes")
}

const BOX_ROOM: &str = r#"
name = "box_room"
category = "static"
start = [2.0, 1.5, 0.0]
[hall]
width = 6.0
depth = 4.0
height = 2.8
"#;

/// `world_from_optical` of a camera at `p` with heading `yaw` and downward `pitch`.
fn camera(p: [Real; 3], yaw: Real, pitch: Real) -> Isometry3 {
    let body = UnitQuaternion::from_euler_angles(0.0, pitch, yaw);
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), body * egonav_core::body_from_optical())
}

fn noiseless() -> CameraConfig {
    CameraConfig { noise: DepthNoise::OFF, max_range: 50.0, ..CameraConfig::default() }
}

#[test]
fn depth_is_exact_in_a_box_room() {
    let scene = generate(&SceneSpec::from_toml_str(BOX_ROOM, Path::new("box.toml")).unwrap(), 0).unwrap();
    let renderer = Renderer::new(&scene, noiseless());
    let k = renderer.config().intrinsics;
    let (w, d, h) = (6.0f32, 4.0f32, 2.8f32);
    for (pos, yaw, pitch) in [
        ([2.0, 1.5, 1.15], 0.0, 0.2),
        ([5.0, 3.0, 1.3], 2.5, -0.1),
        ([0.7, 0.6, 0.4], -2.2, 0.5),
        ([3.0, 2.0, 2.2], 1.0, 1.2),
    ] {
        let pose = camera(pos, yaw, pitch);
        let frame = renderer.render(&pose, &[], 0.0, 0).unwrap();
        let mut worst = 0.0f32;
        for v in 0..k.height {
            for u in 0..k.width {
                let ray_c = k.unproject(u, v, 1.0).coords;
                let dir = pose.rotation * ray_c;
                // Distance (in optical z units) to the inside of the box [0,w]x[0,d]x[0,h].
                let mut t = f32::INFINITY;
                for (o, dd, lo, hi) in
                    [(pos[0], dir.x, 0.0, w), (pos[1], dir.y, 0.0, d), (pos[2], dir.z, 0.0, h)]
                {
                    if dd > 1e-9 {
                        t = t.min((hi - o) / dd);
                    } else if dd < -1e-9 {
                        t = t.min((lo - o) / dd);
                    }
                }
                let got = frame.depth()[(v * k.width + u) as usize];
                worst = worst.max((got - t).abs() / t.max(1.0));
            }
        }
        assert!(worst < 2e-3, "worst depth error {worst} (relative) at {pos:?}");
    }
}

#[test]
fn raster_agrees_with_parry_ray_casts() {
    for (file, seed) in [("office.toml", 1), ("glass_atrium.toml", 2), ("dynamic_doors.toml", 0)] {
        let scene = Scene::load(&scenes_dir().join(file), seed).unwrap();
        let world = World::new(scene.clone(), WorldConfig::default(), seed).unwrap();
        let renderer = Renderer::new(&scene, CameraConfig { glass_class: None, ..noiseless() });
        let pose = world.camera_pose();
        let frame = renderer.render(&pose, &world.dynamic_solids(), 0.0, 0).unwrap();
        let k = renderer.config().intrinsics;
        let (mut agree_depth, mut agree_class, mut n) = (0, 0, 0);
        for v in (0..k.height).step_by(3) {
            for u in (0..k.width).step_by(3) {
                let ray_c = k.unproject(u, v, 1.0).coords;
                let dir = pose.rotation * ray_c;
                let len = dir.norm();
                let origin = Point3::from(pose.translation.vector);
                let Some(hit) = world.cast_ray(&origin, &(dir / len), 50.0, true) else { continue };
                let want = hit.distance / len;
                let i = (v * k.width + u) as usize;
                n += 1;
                if (frame.depth()[i] - want).abs() < 0.01 {
                    agree_depth += 1;
                }
                if frame.semantic()[i] == hit.class.index() {
                    agree_class += 1;
                }
            }
        }
        assert!(n > 10_000 / 9, "{file}: {n} rays hit");
        let (fd, fc) = (agree_depth as f64 / n as f64, agree_class as f64 / n as f64);
        assert!(fd > 0.98 && fc > 0.98, "{file}: depth agrees on {fd:.4}, class on {fc:.4}");
    }
}

#[test]
fn glass_is_seen_in_rgb_and_labelled_but_depth_sees_through() {
    let scene = Scene::load(&scenes_dir().join("glass_corridor.toml"), 0).unwrap();
    let world = World::new(scene.clone(), WorldConfig::default(), 0).unwrap();
    // Looking left (+y) at the glass wall at y = 1.2 from the corridor's middle.
    let pose = camera([4.0, 0.0, 1.15], std::f32::consts::FRAC_PI_2, 0.15);
    let labelled =
        Renderer::new(&scene, CameraConfig { glass_class: Some(SemanticClass::Wall), ..noiseless() });
    let see_through = Renderer::new(&scene, CameraConfig { glass_class: None, ..noiseless() });
    let mut no_glass_scene = scene.clone();
    no_glass_scene.solids.retain(|s| !s.material.glass);
    let bare = Renderer::new(&no_glass_scene, CameraConfig { glass_class: None, ..noiseless() });
    let (a, b, c) = (
        labelled.render(&pose, &[], 0.0, 0).unwrap(),
        see_through.render(&pose, &[], 0.0, 0).unwrap(),
        bare.render(&pose, &[], 0.0, 0).unwrap(),
    );
    let k = labelled.config().intrinsics;
    let (mut glass_pixels, mut tinted, mut far_behind) = (0, 0, 0);
    for v in 0..k.height {
        for u in 0..k.width {
            let i = (v * k.width + u) as usize;
            let ray_c = k.unproject(u, v, 1.0).coords;
            let dir = pose.rotation * ray_c;
            let len = dir.norm();
            let origin = Point3::from(pose.translation.vector);
            let first = world.cast_ray(&origin, &(dir / len), 50.0, false).unwrap();
            if first.body != world.cast_ray(&origin, &(dir / len), 50.0, true).unwrap().body {
                // The ray meets glass first.
                let behind = world.cast_ray(&origin, &(dir / len), 50.0, true).unwrap();
                glass_pixels += 1;
                // Depth: the surface behind the glass, not the glass.
                assert!((a.depth()[i] - behind.distance / len).abs() < 0.01, "pixel ({u},{v})");
                far_behind += usize::from(a.depth()[i] > first.distance / len + 0.5);
                assert_eq!(a.depth()[i], c.depth()[i]);
                // Semantics: the configured label, or what is behind.
                assert_eq!(a.semantic()[i], SemanticClass::Wall.index());
                assert_eq!(b.semantic()[i], c.semantic()[i]);
                // RGB: tinted and reflective, not the bare view.
                let diff: i32 =
                    (0..3).map(|ch| (i32::from(a.rgb()[i][ch]) - i32::from(c.rgb()[i][ch])).abs()).sum();
                if diff >= 6 {
                    tinted += 1;
                }
            }
        }
    }
    assert!(glass_pixels > 5000, "{glass_pixels} pixels look through glass");
    assert!(
        far_behind as f64 > 0.9 * glass_pixels as f64,
        "{far_behind} of {glass_pixels} see well past the glass"
    );
    assert!(
        tinted as f64 > 0.9 * glass_pixels as f64,
        "{tinted} of {glass_pixels} glass pixels visibly tinted"
    );
    // Behind the glass there is furniture: the see-through labels show obstacles.
    assert!(b.semantic().contains(&SemanticClass::Obstacle.index()));
}

#[test]
fn depth_noise_grows_with_range_squared_and_is_seeded() {
    let scene = generate(
        &SceneSpec::from_toml_str(
            BOX_ROOM.replace("width = 6.0", "width = 12.0").as_str(),
            Path::new("box.toml"),
        )
        .unwrap(),
        0,
    )
    .unwrap();
    let noisy = Renderer::new(&scene, CameraConfig { max_range: 20.0, ..CameraConfig::default() });
    let clean = Renderer::new(
        &scene,
        CameraConfig { max_range: 20.0, noise: DepthNoise::OFF, ..CameraConfig::default() },
    );
    let k = noisy.config().intrinsics;
    let noise = noisy.config().noise;
    for range in [2.0f32, 4.0, 8.0] {
        // Facing the +x wall squarely from `range` metres.
        let pose = camera([12.0 - range, 2.0, 1.4], 0.0, 0.0);
        let (n, c) = (noisy.render(&pose, &[], 0.0, 7).unwrap(), clean.render(&pose, &[], 0.0, 7).unwrap());
        let mut sq = 0.0f64;
        let mut count = 0;
        // A central window that sees only the wall.
        for v in k.height / 2 - 10..k.height / 2 + 10 {
            for u in k.width / 2 - 20..k.width / 2 + 20 {
                let i = (v * k.width + u) as usize;
                if n.depth()[i] > 0.0 {
                    let e = f64::from(n.depth()[i] - c.depth()[i]);
                    sq += e * e;
                    count += 1;
                }
            }
        }
        let rms = (sq / count as f64).sqrt() as f32;
        let want = noise.rms_at(range, k.fx);
        assert!((rms / want - 1.0).abs() < 0.2, "at {range} m: RMS {rms}, model {want}");
        assert!(count > 700, "few valid pixels: {count}");
    }
    let pose = camera([6.0, 2.0, 1.4], 0.3, 0.1);
    let a = noisy.render(&pose, &[], 0.0, 1).unwrap();
    assert_eq!(a, noisy.render(&pose, &[], 0.0, 1).unwrap(), "same seed, same noise");
    assert_ne!(a.depth(), noisy.render(&pose, &[], 0.0, 2).unwrap().depth(), "another seed, other noise");
    // Range limit: nothing beyond max_range.
    let short = Renderer::new(&scene, CameraConfig { max_range: 3.0, ..CameraConfig::default() });
    assert!(short.render(&pose, &[], 0.0, 1).unwrap().depth().iter().all(|d| *d <= 3.0));
}

#[test]
fn holes_and_flying_pixels_sit_at_depth_edges() {
    let scene = Scene::load(&scenes_dir().join("office.toml"), 1).unwrap();
    let world = World::new(scene.clone(), WorldConfig::default(), 1).unwrap();
    let pose = world.camera_pose();
    let noisy = Renderer::new(
        &scene,
        CameraConfig {
            noise: DepthNoise { dropout_prob: 0.0, stereo_shadow: false, ..DepthNoise::default() },
            ..CameraConfig::default()
        },
    );
    let clean = Renderer::new(&scene, noiseless());
    let (n, c) = (noisy.render(&pose, &[], 0.0, 3).unwrap(), clean.render(&pose, &[], 0.0, 3).unwrap());
    let k = noisy.config().intrinsics;
    let w = k.width as usize;
    let (mut edge, mut edge_bad, mut flat, mut flat_bad) = (0, 0, 0, 0);
    for v in 1..k.height as usize - 1 {
        for u in 1..w - 1 {
            let i = v * w + u;
            let z = c.depth()[i];
            let jump =
                [i - 1, i + 1, i - w, i + w].iter().map(|j| (c.depth()[*j] - z).abs()).fold(0.0, f32::max);
            let bad = n.depth()[i] == 0.0
                || (n.depth()[i] - z).abs() > 5.0 * noisy.config().noise.rms_at(z, k.fx) + 0.02;
            // Far from any edge: 3-pixel neighbourhood is smooth.
            let smooth = (v >= 3 && u >= 3 && v + 3 < k.height as usize && u + 3 < w)
                && (0..7).all(|dv| {
                    (0..7).all(|du| (c.depth()[(v + dv - 3) * w + u + du - 3] - z).abs() < 0.05 + 0.02 * z)
                });
            if z > 9.5 {
                // Beyond the range limit: no return by design.
                continue;
            }
            if jump > 0.3 {
                edge += 1;
                edge_bad += usize::from(bad);
            } else if smooth {
                flat += 1;
                flat_bad += usize::from(bad);
            }
        }
    }
    let (fe, ff) = (edge_bad as f64 / edge as f64, flat_bad as f64 / flat as f64);
    assert!(edge > 300 && fe > 0.4, "edges: {edge_bad} of {edge} corrupted");
    assert!(ff < 0.005, "smooth areas: {flat_bad} of {flat} corrupted");
    // The stereo shadow blanks background beside foreground objects: more holes with it on.
    let shadowed = Renderer::new(
        &scene,
        CameraConfig {
            noise: DepthNoise { dropout_prob: 0.0, ..DepthNoise::default() },
            ..CameraConfig::default()
        },
    );
    let s = shadowed.render(&pose, &[], 0.0, 3).unwrap();
    let zeros = |f: &egonav_core::RgbdFrame| f.depth().iter().filter(|d| **d == 0.0).count();
    assert!(zeros(&s) > zeros(&n) + 200, "shadow holes: {} vs {}", zeros(&s), zeros(&n));
}

#[test]
fn frames_do_not_depend_on_the_thread_count() {
    let scene = Scene::load(&scenes_dir().join("dynamic_pedestrians.toml"), 5).unwrap();
    let world = World::new(scene.clone(), WorldConfig::default(), 5).unwrap();
    let renderer = Renderer::new(&scene, CameraConfig::default());
    let pose = world.camera_pose();
    let dynamic = world.dynamic_solids();
    let with = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| renderer.render(&pose, &dynamic, 0.0, 11).unwrap())
    };
    let one = with(1);
    assert_eq!(one, with(2));
    assert_eq!(one, with(3));
}
