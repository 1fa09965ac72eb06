//! Episode maps: a bench episode drawn over its scene from above (the candidate futures, the
//! robot's path, the interventions and the stage each was put down to). Behind the `bench`
//! feature, with the bench and the simulator: the plots of [`crate::figures`] need neither.

use egonav_bench::EpisodeResult;
use egonav_sim::scene::{MapStyle, Scene, render_map};
use image::{Rgb, RgbImage};

use crate::figures::{SERIES_COLORS, draw_text};

/// Colour of the pane memory's points on the episode maps.
pub const PANE_MEMORY_COLOR: [u8; 3] = [0, 110, 120];

/// Pixels per metre of the episode maps.
pub const MAP_PIXELS_PER_METRE: f32 = 30.0;

/// The episode map: the scene from above (doors as at the start), the candidate futures the
/// controller took every few seconds and every batch it could not use (grey when dropped as
/// colliding, one colour per cluster otherwise, the executed one in black), the robot's path (blue, one dot a second), the
/// interventions (red rings, numbered in order, each with the pipeline stage it was put down to),
/// the stack's pane memory at the end (dark teal dots, one per 5 cm cell) and a title line.
pub fn episode_map(scene: &Scene, result: &EpisodeResult) -> RgbImage {
    let style = MapStyle { pixels_per_metre: MAP_PIXELS_PER_METRE, ..MapStyle::default() };
    let mut img = render_map(scene, &style, &[], &[], &[]);
    let [x0, _, _, y1] = scene.bounds;
    let (x0, y1) = (x0 - style.margin, y1 + style.margin);
    let ppm = style.pixels_per_metre;
    let px = |x: f32, y: f32| ((x - x0) * ppm, (y1 - y) * ppm);
    let polyline = |img: &mut RgbImage, pts: &[[f32; 2]], color: [u8; 3], alpha: f32, width: i64| {
        for w in pts.windows(2) {
            let (a, b) = (px(w[0][0], w[0][1]), px(w[1][0], w[1][1]));
            for oy in 0..width {
                for ox in 0..width {
                    let d = ((ox - width / 2) as f32, (oy - width / 2) as f32);
                    blend_line(img, (a.0 + d.0, a.1 + d.1), (b.0 + d.0, b.1 + d.1), color, alpha);
                }
            }
        }
    };
    for ribbon in &result.ribbons {
        for (pts, cluster) in ribbon.candidates.iter().zip(&ribbon.cluster) {
            match cluster {
                None => polyline(&mut img, pts, [150, 150, 150], 0.25, 1),
                Some(c) => polyline(&mut img, pts, SERIES_COLORS[c % SERIES_COLORS.len()], 0.45, 1),
            }
        }
        if let Some(pts) = ribbon.chosen.and_then(|c| ribbon.candidates.get(c)) {
            polyline(&mut img, pts, [0, 0, 0], 0.9, 2);
        }
    }
    for p in &result.panes {
        let (u, v) = px(p[0], p[1]);
        blend(&mut img, u.round() as i64, v.round() as i64, PANE_MEMORY_COLOR, 1.0);
    }
    let path: Vec<[f32; 2]> = result.path.iter().map(|p| [p[1] as f32, p[2] as f32]).collect();
    polyline(&mut img, &path, [20, 60, 220], 1.0, 3);
    for p in &path {
        let (u, v) = px(p[0], p[1]);
        for (dx, dy) in [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)] {
            blend(&mut img, u.round() as i64 + dx, v.round() as i64 + dy, [255, 255, 255], 1.0);
        }
    }
    let mut placed: Vec<(f32, f32, f32)> = Vec::new();
    for (i, t) in result.score.takeovers.iter().enumerate() {
        let Some([x, y]) = t.position else { continue };
        let (u, v) = px(x as f32, y as f32);
        for k in 0..64 {
            let a = k as f32 / 64.0 * std::f32::consts::TAU;
            for r in [7.0, 8.0] {
                blend(
                    &mut img,
                    (u + r * a.cos()).round() as i64,
                    (v + r * a.sin()).round() as i64,
                    [220, 0, 0],
                    1.0,
                );
            }
        }
        // The number, and the pipeline stage the bench put the intervention down to; left of the
        // ring where the right edge would cut it.
        let label = match t.stage {
            Some(stage) => format!("{} {}", i + 1, stage_code(stage)),
            None => (i + 1).to_string(),
        };
        let w = label.chars().count() as f32 * 8.0;
        let x = if u + 9.0 + w > img.width() as f32 { u - 9.0 - w } else { u + 9.0 };
        // Below the labels already drawn where they would overlap (the same spot met again).
        let mut y = (v - 4.0).max(0.0);
        while placed
            .iter()
            .any(|&(px, py, pw): &(f32, f32, f32)| x < px + pw && px < x + w && (y - py).abs() < 9.0)
        {
            y += 9.0;
        }
        placed.push((x, y, w));
        draw_text(&mut img, x.max(0.0) as u32, y as u32, &label, 1, Rgb([200, 0, 0]));
    }
    let mut by_stage = std::collections::BTreeMap::<egonav_score::Stage, usize>::new();
    for stage in result.score.takeovers.iter().filter_map(|t| t.stage) {
        *by_stage.entry(stage).or_default() += 1;
    }
    let stages: Vec<String> = by_stage.iter().map(|(s, n)| format!("{} {n}", stage_code(*s))).collect();
    let stages = if stages.is_empty() { String::new() } else { format!(" ({})", stages.join(", ")) };
    let s = &result.score;
    let lines = [
        result.id.label(),
        format!(
            "{:.0} s, {:.1} m, {} interventions{stages}, {}",
            s.duration_s,
            s.distance_m,
            s.takeovers.len(),
            result.predictor
        ),
    ];
    titled(&img, &lines)
}

/// The short name of a stage on the episode map.
fn stage_code(stage: egonav_score::Stage) -> &'static str {
    use egonav_score::Stage;
    match stage {
        Stage::Perception => "perc",
        Stage::Prediction => "pred",
        Stage::Selection => "sel",
        Stage::Tracking => "track",
        Stage::Dynamic => "dyn",
        Stage::Other => "other",
    }
}

/// Height of the title band above an episode map, px.
pub const MAP_TITLE_BAND: u32 = 24;

/// `map` below a white band with `lines` (8 px per character, 10 px per line), widened with
/// background to the right when the text is wider than the map (a corridor seen from above).
fn titled(map: &RgbImage, lines: &[String]) -> RgbImage {
    let text_w = lines.iter().map(|l| l.chars().count()).max().unwrap_or(0) as u32 * 8 + 8;
    let mut img =
        RgbImage::from_pixel(map.width().max(text_w), map.height() + MAP_TITLE_BAND, Rgb([255, 255, 255]));
    image::imageops::replace(&mut img, map, 0, i64::from(MAP_TITLE_BAND));
    for (i, line) in lines.iter().enumerate() {
        draw_text(&mut img, 4, 2 + 10 * i as u32, line, 1, Rgb([20, 20, 20]));
    }
    img
}

/// Blends `color` into pixel (`x`, `y`) with weight `alpha`.
fn blend(img: &mut RgbImage, x: i64, y: i64, color: [u8; 3], alpha: f32) {
    if x < 0 || y < 0 || x >= i64::from(img.width()) || y >= i64::from(img.height()) {
        return;
    }
    let p = img.get_pixel_mut(x as u32, y as u32);
    for (c, &n) in p.0.iter_mut().zip(&color) {
        *c = (f32::from(*c) * (1.0 - alpha) + f32::from(n) * alpha).round() as u8;
    }
}

/// A one-pixel line from `a` to `b`, blended with weight `alpha` (each pixel once).
fn blend_line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), color: [u8; 3], alpha: f32) {
    let n = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
    let mut last = None;
    for k in 0..=n {
        let s = k as f32 / n as f32;
        let p = ((a.0 + (b.0 - a.0) * s).round() as i64, (a.1 + (b.1 - a.1) * s).round() as i64);
        if last != Some(p) {
            blend(img, p.0, p.1, color, alpha);
            last = Some(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_episode_map_puts_path_ribbons_and_interventions_where_they_were() {
        let scene = egonav_sim::scene::Scene::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/corridor_straight.toml"),
            0,
        )
        .unwrap();
        let id = egonav_bench::EpisodeId { index: 0, scenario: "c".into(), seed: 0, repeat: 0 };
        let [x0, _, _, y1] = scene.bounds;
        // World (x, y) to pixel: 0.5 m margin, 30 px/m, image y down, below the title band.
        let px = |x: f32, y: f32| {
            (((x - x0 + 0.5) * 30.0) as u32, ((y1 + 0.5 - y) * 30.0) as u32 + MAP_TITLE_BAND)
        };
        let (sx, sy) = (scene.start[0], scene.start[1]);
        let ribbon = egonav_bench::episode::Ribbon {
            t: 0.0,
            candidates: vec![vec![[sx, sy], [sx + 1.0, sy + 1.0]], vec![[sx, sy], [sx + 2.0, sy - 0.5]]],
            cluster: vec![None, Some(1)],
            chosen: Some(1),
        };
        let score = egonav_score::EpisodeScore {
            category: egonav_score::Category::Corridor,
            duration_s: 2.0,
            distance_m: 2.0,
            takeovers: vec![egonav_score::Takeover {
                t: 1.0,
                duration_s: 3.0,
                cause: "contact".into(),
                hit: None,
                position: Some([f64::from(sx) + 3.0, f64::from(sy)]),
                stage: Some(egonav_score::Stage::Selection),
            }],
        };
        let result = egonav_bench::EpisodeResult {
            ticks: 40,
            batches: 1,
            path: vec![[0.0, f64::from(sx), f64::from(sy)], [2.0, f64::from(sx) + 2.0, f64::from(sy)]],
            ribbons: vec![ribbon],
            panes: vec![[sx + 1.0, sy + 0.6]],
            ..egonav_bench::EpisodeResult::scored(id, "p", score)
        };
        let img = episode_map(&scene, &result);
        let at = |x: f32, y: f32| img.get_pixel(px(x, y).0, px(x, y).1).0;
        // The path, blue, half way along; the executed candidate, near black, on its way.
        assert_eq!(at(sx + 1.0, sy), [20, 60, 220]);
        let c = at(sx + 1.0, sy - 0.25);
        assert!(c.iter().all(|&v| v < 60), "{c:?}");
        // The colliding candidate is a faint grey over the floor (235, 235, 230) at 25%; a red
        // ring 7–8 px round the intervention.
        assert_eq!(at(sx + 0.5, sy + 0.5), [214, 214, 210]);
        // A remembered pane point.
        assert_eq!(at(sx + 1.0, sy + 0.6), PANE_MEMORY_COLOR);
        let (u, v) = px(sx + 3.0, sy);
        assert_eq!(img.get_pixel(u + 8, v).0, [220, 0, 0]);
        // The title sits above the map, which is widened to hold it where it is narrower.
        let map = render_map(
            &scene,
            &MapStyle { pixels_per_metre: MAP_PIXELS_PER_METRE, ..Default::default() },
            &[],
            &[],
            &[],
        );
        assert_eq!(img.height(), map.height() + MAP_TITLE_BAND);
        let second = "2 s, 2.0 m, 1 interventions (sel 1), p";
        let title = result.id.label().len().max(second.len()) as u32 * 8 + 8;
        assert_eq!(img.width(), map.width().max(title));
        let ink = (4..12).any(|x| (0..MAP_TITLE_BAND).any(|y| img.get_pixel(x, y).0 == [20, 20, 20]));
        assert!(ink, "the title is drawn in the band");
    }

    #[test]
    fn a_narrow_map_is_widened_to_hold_its_title() {
        let map = RgbImage::from_pixel(40, 300, Rgb([235, 235, 230]));
        let lines = ["a title of forty characters, give or take".to_string(), "short".to_string()];
        let img = titled(&map, &lines);
        assert_eq!((img.width(), img.height()), (lines[0].len() as u32 * 8 + 8, 300 + MAP_TITLE_BAND));
        assert_eq!(img.get_pixel(20, MAP_TITLE_BAND + 10).0, [235, 235, 230], "the map, below the band");
        assert_eq!(img.get_pixel(200, MAP_TITLE_BAND + 10).0, [255, 255, 255], "background beside it");
        // The last characters of the long line are drawn.
        let end = lines[0].len() as u32 * 8;
        assert!((end - 16..end).any(|x| (0..10).any(|y| img.get_pixel(x, y).0 == [20, 20, 20])));
    }
}
