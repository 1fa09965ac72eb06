//! Scene files: every file in `scenes/` generates, seeds rearrange, categories contain what they
//! promise, and bad files are refused with messages that name the file, the field and the value.

#![allow(clippy::unwrap_used, reason = "test helpers may panic")]

use std::path::{Path, PathBuf};

use egonav_core::SemanticClass;
use egonav_sim::scene::{Category, Scene, SceneSpec};

fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes")
}

fn all_scene_files() -> Vec<PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(scenes_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_scene_file_generates_and_each_category_is_covered() {
    let mut categories = Vec::new();
    for path in all_scene_files() {
        for seed in 0..3 {
            let s = Scene::load(&path, seed).unwrap();
            assert!(
                s.solids.iter().any(|x| x.class == SemanticClass::Ground),
                "{}: no floor",
                path.display()
            );
            assert!(s.solids.iter().any(|x| x.class == SemanticClass::Wall), "{}: no walls", path.display());
            let has = |c: SemanticClass| s.solids.iter().any(|x| x.class == c);
            match s.category {
                Category::Static => assert!(has(SemanticClass::Obstacle), "{}", path.display()),
                Category::Glass => assert!(s.solids.iter().any(|x| x.material.glass), "{}", path.display()),
                Category::Dynamic => {
                    assert!(!s.pedestrians.is_empty() || !s.doors.is_empty() || !s.carts.is_empty())
                }
                Category::Terrain => assert!(has(SemanticClass::Stair) && has(SemanticClass::RoughGround)),
                Category::Corridor => {}
            }
            // The start is free.
            for x in &s.solids {
                let (z0, z1) = x.z_range();
                if z1 > 0.1
                    && z0 < 1.5
                    && !matches!(x.class, SemanticClass::Ground | SemanticClass::RoughGround)
                {
                    assert!(
                        x.distance_2d([s.start[0], s.start[1]]) > 0.3,
                        "{}: start blocked by {:?}",
                        path.display(),
                        x.center
                    );
                }
            }
            categories.push(s.category);
        }
    }
    categories.sort();
    categories.dedup();
    assert_eq!(
        categories,
        [Category::Static, Category::Corridor, Category::Glass, Category::Dynamic, Category::Terrain]
    );
}

#[test]
fn seeds_rearrange_furniture() {
    for file in ["kitchen.toml", "lab.toml", "office.toml"] {
        let a = Scene::load(&scenes_dir().join(file), 0).unwrap();
        let b = Scene::load(&scenes_dir().join(file), 1).unwrap();
        assert_eq!(a, Scene::load(&scenes_dir().join(file), 0).unwrap(), "{file}: same seed, same scene");
        let obstacles = |s: &Scene| {
            s.solids
                .iter()
                .filter(|x| x.class == SemanticClass::Obstacle)
                .map(|x| (x.center.x, x.center.y))
                .collect::<Vec<_>>()
        };
        assert_ne!(obstacles(&a), obstacles(&b), "{file}: seed 1 rearranges");
        assert!(obstacles(&a).len() >= 4, "{file}: furnished");
        // Some cabinets stand out from the walls at an angle.
        let pulled = a.solids.iter().filter(|x| {
            let r = x.yaw.rem_euclid(std::f32::consts::FRAC_PI_2);
            x.class == SemanticClass::Obstacle && r > 0.05 && r < std::f32::consts::FRAC_PI_2 - 0.05
        });
        assert!(pulled.count() >= 1, "{file}: pulled-out cabinets");
    }
}

fn parse_err(text: &str) -> String {
    SceneSpec::from_toml_str(text, Path::new("scenes/bad.toml")).unwrap_err().to_string()
}

#[test]
fn bad_scene_files_name_file_field_and_value() {
    let good = std::fs::read_to_string(scenes_dir().join("kitchen.toml")).unwrap();
    let msg = parse_err(&good.replace("width = 8.0", "width = -3.0"));
    assert!(msg.contains("scenes/bad.toml") && msg.contains("room.width") && msg.contains("-3"), "{msg}");
    let msg = parse_err(&good.replace("furniture = 4", "furnitur = 4"));
    assert!(msg.contains("scenes/bad.toml") && msg.contains("furnitur"), "{msg}");
    let msg = parse_err(&good.replace("style = \"kitchen\"", "style = \"garage\""));
    assert!(msg.contains("garage") && msg.contains("style"), "{msg}");
    let msg = parse_err(
        &format!("{good}\nglass_label = \"window\"\n")
            .replace("category = \"static\"\n", "category = \"static\"\n"),
    );
    assert!(msg.contains("window") || msg.contains("glass_label"), "{msg}");
    let msg = parse_err(&format!("{good}\n[hall]\nwidth = 5.0\ndepth = 5.0\n"));
    assert!(msg.contains("exactly one generator"), "{msg}");
    let doors = std::fs::read_to_string(scenes_dir().join("dynamic_doors.toml")).unwrap();
    let msg = parse_err(&doors.replace("width = 1.2\nmode = \"timer\"", "width = 9.0\nmode = \"timer\""));
    assert!(msg.contains("doors[0].width") && msg.contains('9'), "{msg}");
    let msg = parse_err(&doors.replace("mode = \"timer\"", "mode = \"sometimes\""));
    assert!(msg.contains("sometimes"), "{msg}");
}

#[test]
fn maps_show_what_the_scene_holds() {
    use egonav_sim::scene::{MapStyle, render_map};
    use egonav_sim::world::{World, WorldConfig};
    let count = |img: &image::RgbImage, c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
    let glass = Scene::load(&scenes_dir().join("glass_atrium.toml"), 0).unwrap();
    let img = render_map(&glass, &MapStyle::default(), &[], &[], &[]);
    let [x0, y0, x1, y1] = glass.bounds;
    assert_eq!(
        (img.width(), img.height()),
        (((x1 - x0 + 1.0) * 25.0).ceil() as u32, ((y1 - y0 + 1.0) * 25.0).ceil() as u32)
    );
    assert!(count(&img, [60, 200, 230]) > 500, "glass drawn in cyan");
    assert!(count(&img, SemanticClass::Wall.color()) > 1000, "walls drawn");
    let crowd = Scene::load(&scenes_dir().join("dynamic_crowd.toml"), 0).unwrap();
    let world = World::new(crowd.clone(), WorldConfig::default(), 0).unwrap();
    let people = world.dynamic_solids();
    let with = render_map(&crowd, &MapStyle::default(), &[], &people, &[]);
    let without = render_map(&crowd, &MapStyle::default(), &[], &[], &[]);
    let red = SemanticClass::Movable.color();
    assert!(count(&with, red) > 40 * 100 && count(&without, red) == 0, "40 people drawn");
}
