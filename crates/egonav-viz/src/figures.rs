//! PNG figures drawn with the `image` crate and an 8×8 bitmap font (no system fonts needed): the
//! VM panels, the training loss curve (lines by `plotters`' bitmap backend, labels by the bitmap
//! font), sweep line plots and the hybrid-step heatmaps. They need no world: the episode maps,
//! which draw a bench episode over its scene, are [`crate::maps`] (the `bench` feature).

use std::path::Path;

use crate::{Result, VizError};

use egonav_core::SemanticClass;
use egonav_vm::VisualMemory;
use egonav_vm::panorama::{COLS, ROWS};
use image::{Rgb, RgbImage};

/// Google's Turbo colour map (polynomial fit), `x` in [0, 1].
pub fn turbo(x: f32) -> [u8; 3] {
    let x = x.clamp(0.0, 1.0);
    let poly = |c: [f32; 6]| c.iter().rev().fold(0.0, |acc, k| acc * x + k);
    let r = poly([0.135_721_38, 4.615_392_6, -42.660_324, 132.131_08, -152.942_39, 59.286_38]);
    let g = poly([0.091_402_61, 2.194_188_4, 4.842_966_6, -14.185_033, 4.277_298_6, 2.829_566]);
    let b = poly([0.106_673_3, 12.641_946, -60.582_05, 110.362_77, -89.903_11, 27.348_25]);
    [r, g, b].map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)
}

const BACKGROUND: Rgb<u8> = Rgb([24, 24, 28]);
const INK: Rgb<u8> = Rgb([235, 235, 235]);
const MARGIN: u32 = 10;
const TITLE: u32 = 14;

/// Draws `text` with the 8×8 font at (`x`, `y`), `scale` pixels per font pixel.
pub fn draw_text(img: &mut RgbImage, x: u32, y: u32, text: &str, scale: u32, color: Rgb<u8>) {
    for (i, ch) in text.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY.get(ch as usize).copied().unwrap_or([0; 8]);
        for (gy, bits) in glyph.iter().enumerate() {
            for gx in 0..8 {
                if bits & (1 << gx) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let px = x + (i as u32 * 8 + gx) * scale + dx;
                        let py = y + gy as u32 * scale + dy;
                        if px < img.width() && py < img.height() {
                            img.put_pixel(px, py, color);
                        }
                    }
                }
            }
        }
    }
}

fn fill_rect(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, color: Rgb<u8>) {
    for py in y..(y + h).min(img.height()) {
        for px in x..(x + w).min(img.width()) {
            img.put_pixel(px, py, color);
        }
    }
}

/// The colour of panorama pixel (row, column) in one panel.
type PixelColor<'a> = dyn Fn(usize, usize) -> [u8; 3] + 'a;

/// The VM as one image: three panels (RGB; range colour-mapped 0–10 m; semantic classes), each
/// 360×180 scaled by `scale`, with bearing labels (behind / left / forward / right) above each
/// panel, black where nothing was observed, and a legend for the range colours and the classes.
pub fn vm_png(vm: &VisualMemory, scale: u32) -> RgbImage {
    let (pw, ph) = (COLS as u32 * scale, ROWS as u32 * scale);
    let legend_h = 16 + 2 * 14 + 8;
    let width = pw + 2 * MARGIN;
    let height = MARGIN + 3 * (TITLE + 10 + ph + MARGIN) + legend_h;
    let mut img = RgbImage::from_pixel(width, height, BACKGROUND);
    let panels: [(&str, &PixelColor<'_>); 3] = [
        ("RGB", &|r, c| vm.rgb(r, c).map(|v| (v * 255.0).round() as u8)),
        ("range, 0-10 m", &|r, c| turbo(vm.range(r, c) / 10.0)),
        ("semantic class", &|r, c| {
            SemanticClass::from_index(vm.class(r, c)).unwrap_or(SemanticClass::Unlabeled).color()
        }),
    ];
    let mut y = MARGIN;
    for (title, color_of) in panels {
        draw_text(&mut img, MARGIN, y, title, 1, INK);
        y += TITLE;
        for (col, label) in [(0, "B"), (90, "L"), (180, "F"), (270, "R"), (359, "B")] {
            let x = MARGIN + col * scale + scale / 2;
            draw_text(&mut img, x.saturating_sub(4).min(MARGIN + pw - 8), y, label, 1, INK);
        }
        y += 10;
        for row in 0..ROWS {
            for col in 0..COLS {
                let c = if vm.observed(row, col) { color_of(row, col) } else { [0, 0, 0] };
                fill_rect(
                    &mut img,
                    MARGIN + col as u32 * scale,
                    y + row as u32 * scale,
                    scale,
                    scale,
                    Rgb(c),
                );
            }
        }
        y += ph + MARGIN;
    }
    // Legend: range colour bar with ticks, then the classes in two rows.
    let bar_w = pw / 2;
    for x in 0..bar_w {
        fill_rect(&mut img, MARGIN + x, y, 1, 8, Rgb(turbo(x as f32 / bar_w as f32)));
    }
    for m in [0, 5, 10] {
        let x = MARGIN + bar_w * m / 10;
        draw_text(&mut img, x.saturating_sub(4), y + 9, &format!("{m}"), 1, INK);
    }
    draw_text(&mut img, MARGIN + bar_w + 12, y, "range (m); black: unobserved", 1, INK);
    y += 22;
    let slot = pw / 4;
    for (i, class) in SemanticClass::ALL.iter().enumerate() {
        let (x, yy) = (MARGIN + (i as u32 % 4) * slot, y + (i as u32 / 4) * 14);
        fill_rect(&mut img, x, yy, 10, 10, Rgb(class.color()));
        draw_text(&mut img, x + 14, yy + 1, class.name(), 1, INK);
    }
    img
}

/// A "nice" tick step (1, 2 or 5 × 10ⁿ) giving about `n` ticks over `span`.
fn nice_step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(f64::MIN_POSITIVE);
    let mag = 10f64.powf(raw.log10().floor());
    let r = raw / mag;
    mag * if r < 1.5 {
        1.0
    } else if r < 3.5 {
        2.0
    } else if r < 7.5 {
        5.0
    } else {
        10.0
    }
}

/// The training loss curve: loss per step on a log axis (each step dim, a moving average bright),
/// step on x, with tick labels; `title` above. `points` are (step, loss); non-finite or
/// non-positive losses are left out. An empty curve gives the axes alone.
pub fn loss_png(points: &[(u64, f32)], title: &str) -> Result<RgbImage> {
    use plotters::prelude::{BitMapBackend, ChartBuilder, IntoDrawingArea as _, LineSeries, RGBColor};
    let (w, h) = (800u32, 450u32);
    let (left, right, top, bottom) = (70u32, 20u32, 30u32, 40u32);
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(_, l)| l.is_finite() && *l > 0.0)
        .map(|&(s, l)| (s as f64, f64::from(l).log10()))
        .collect();
    let x_max = pts.last().map_or(1.0, |p| p.0).max(1.0);
    let x_min = pts.first().map_or(0.0, |p| p.0).min(x_max - 1.0);
    let (mut y_min, mut y_max) =
        pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if !y_min.is_finite() {
        (y_min, y_max) = (-1.0, 0.0);
    }
    if y_max - y_min < 0.3 {
        let mid = 0.5 * (y_max + y_min);
        (y_min, y_max) = (mid - 0.15, mid + 0.15);
    }
    let pad = 0.05 * (y_max - y_min);
    let (y_min, y_max) = (y_min - pad, y_max + pad);
    // Moving average over ~2% of the run.
    let window = (pts.len() / 50).max(1);
    let mut smooth = Vec::with_capacity(pts.len());
    let mut sum = 0.0;
    for (i, p) in pts.iter().enumerate() {
        sum += p.1;
        if i >= window {
            sum -= pts[i - window].1;
        }
        smooth.push((p.0, sum / (i + 1).min(window) as f64));
    }
    let mut buf = vec![0u8; (w * h * 3) as usize];
    let mut x_ticks = Vec::new();
    let mut y_ticks = Vec::new();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let err = |e: &dyn std::fmt::Display| VizError::Figure(format!("drawing the loss curve: {e}"));
        root.fill(&RGBColor(BACKGROUND.0[0], BACKGROUND.0[1], BACKGROUND.0[2])).map_err(|e| err(&e))?;
        let area = root.margin(top, bottom, left, right);
        let mut chart =
            ChartBuilder::on(&area).build_cartesian_2d(x_min..x_max, y_min..y_max).map_err(|e| err(&e))?;
        let grid = RGBColor(60, 60, 68);
        let xs = nice_step(x_max - x_min, 6.0);
        let mut x = (x_min / xs).ceil() * xs;
        while x <= x_max {
            chart.draw_series(LineSeries::new([(x, y_min), (x, y_max)], grid)).map_err(|e| err(&e))?;
            x_ticks.push((x, chart.backend_coord(&(x, y_min))));
            x += xs;
        }
        // Decades, and 2× / 5× when the range spans little more than one.
        let few = y_max - y_min < 1.5;
        for k in (y_min.floor() as i32)..=(y_max.ceil() as i32) {
            for m in if few { &[1.0, 2.0, 3.0, 5.0, 7.0][..] } else { &[1.0][..] } {
                let y = f64::from(k) + f64::log10(*m);
                if y >= y_min && y <= y_max {
                    chart
                        .draw_series(LineSeries::new([(x_min, y), (x_max, y)], grid))
                        .map_err(|e| err(&e))?;
                    y_ticks.push((10f64.powf(y), chart.backend_coord(&(x_min, y))));
                }
            }
        }
        let axis = RGBColor(INK.0[0], INK.0[1], INK.0[2]);
        chart
            .draw_series(LineSeries::new([(x_min, y_max), (x_min, y_min), (x_max, y_min)], axis))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), RGBColor(70, 110, 150)))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(smooth.iter().copied(), RGBColor(255, 170, 40)))
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    let mut img = RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| VizError::Figure("the loss curve's buffer has the wrong size".into()))?;
    for (x, (px, py)) in x_ticks {
        let label = format!("{x:.0}");
        let half = 4 * label.len() as i32;
        draw_text(&mut img, (px - half).max(0) as u32, (py + 6).max(0) as u32, &label, 1, INK);
    }
    for (y, (px, py)) in y_ticks {
        let label = if (1e-3..1e4).contains(&y) {
            format!("{y:.3}").trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            format!("{y:.0e}")
        };
        let x = (px - 6 - 8 * label.len() as i32).max(0) as u32;
        draw_text(&mut img, x, (py - 4).max(0) as u32, &label, 1, INK);
    }
    draw_text(&mut img, left, 10, title, 1, INK);
    draw_text(&mut img, w / 2 - 16, h - 14, "step", 1, INK);
    draw_text(&mut img, 4, 10, "loss", 1, INK);
    Ok(img)
}

/// Saves a PNG atomically (`egonav_fsio::write_atomic`), so a reader never sees half an image.
pub fn save_png_atomic(img: &RgbImage, path: &Path) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| VizError::Io { path: path.to_path_buf(), message: e.to_string() })?;
    egonav_fsio::write_atomic(path, &bytes)
        .map_err(|e| VizError::Io { path: e.path, message: e.source.to_string() })
}

/// A named line of a plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// `(x, y)` points, drawn in x order.
    pub points: Vec<(f64, f64)>,
    /// Each point's interval `[low, high]` of y, drawn as an error bar: empty, or one entry per
    /// point (`None` where it has none).
    pub intervals: Vec<Option<[f64; 2]>>,
}

const PLOT_INK: Rgb<u8> = Rgb([30, 30, 30]);

pub(crate) const SERIES_COLORS: [[u8; 3]; 6] =
    [[31, 119, 180], [214, 39, 40], [44, 160, 44], [148, 103, 189], [255, 127, 14], [23, 190, 207]];

fn draw_line(img: &mut RgbImage, a: (i64, i64), b: (i64, i64), color: Rgb<u8>) {
    let (dx, dy) = ((b.0 - a.0).abs(), -(b.1 - a.1).abs());
    let (sx, sy) = (if a.0 < b.0 { 1 } else { -1 }, if a.1 < b.1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (a.0, a.1, dx + dy);
    loop {
        for (ox, oy) in [(0, 0), (1, 0), (0, 1)] {
            let (px, py) = (x + ox, y + oy);
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                img.put_pixel(px as u32, py as u32, color);
            }
        }
        if x == b.0 && y == b.1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

fn tick_label(v: f64) -> String {
    if v.abs() >= 100.0 || v == v.round() { format!("{v:.0}") } else { format!("{v:.2}") }
}

/// A line plot (title, x-axis label, one line per series with a legend line each), 640 wide, with ticks at
/// the x values of the data and five on y. Non-finite points are skipped.
pub fn line_plot(title: &str, x_label: &str, series: &[Series]) -> RgbImage {
    let (w, h) = (640u32, 380u32 + 12 * series.len() as u32);
    let (left, right, top) = (70i64, 20i64, 40i64);
    let bottom = 44 + 12 * series.len() as i64;
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    // The title at double size where it fits, from the plot's left edge or the image's; else at
    // single size: never cut off at the right.
    let fits = |x: u32, scale: u32| x + title.chars().count() as u32 * 8 * scale + 8 <= w;
    let (tx, ty, scale) = if fits(left as u32, 2) {
        (left as u32, 12, 2)
    } else if fits(8, 2) {
        (8, 12, 2)
    } else {
        (8, 16, 1)
    };
    draw_text(&mut img, tx, ty, title, scale, PLOT_INK);
    // The bars' ends count toward the y range.
    let bar_ends = series.iter().flat_map(|s| {
        s.points.iter().zip(&s.intervals).filter_map(|(p, i)| i.map(|[a, b]| [(p.0, a), (p.0, b)])).flatten()
    });
    let finite: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .chain(bar_ends)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let (mut x0, mut x1) =
        finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (mut y0, mut y1) =
        finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if finite.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-12 {
        (x0, x1) = (x0 - 0.5, x1 + 0.5);
    }
    let pad = ((y1 - y0) * 0.1).max(1e-3 * y1.abs().max(1.0));
    (y0, y1) = (y0 - pad, y1 + pad);
    let (pw, ph) = ((i64::from(w) - left - right) as f64, (i64::from(h) - top - bottom) as f64);
    let px = |x: f64| left + ((x - x0) / (x1 - x0) * pw).round() as i64;
    let py = |y: f64| top + ((y1 - y) / (y1 - y0) * ph).round() as i64;
    let axis = Rgb([90, 90, 90]);
    let grid = Rgb([225, 225, 225]);
    for k in 0..=4 {
        let y = y0 + (y1 - y0) * f64::from(k) / 4.0;
        draw_line(&mut img, (left, py(y)), (i64::from(w) - right, py(y)), grid);
        draw_text(&mut img, 4, (py(y) - 4).max(0) as u32, &tick_label(y), 1, PLOT_INK);
    }
    let mut xs: Vec<f64> = finite.iter().map(|p| p.0).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    for x in &xs {
        draw_line(&mut img, (px(*x), top), (px(*x), i64::from(h) - bottom), grid);
        let text = tick_label(*x);
        draw_text(
            &mut img,
            (px(*x) - 4 * text.len() as i64).max(0) as u32,
            (i64::from(h) - bottom + 6) as u32,
            &text,
            1,
            PLOT_INK,
        );
    }
    draw_line(&mut img, (left, i64::from(h) - bottom), (i64::from(w) - right, i64::from(h) - bottom), axis);
    draw_line(&mut img, (left, top), (left, i64::from(h) - bottom), axis);
    draw_text(&mut img, left as u32, (i64::from(h) - bottom + 22) as u32, x_label, 1, PLOT_INK);
    for (i, s) in series.iter().enumerate() {
        let color = Rgb(SERIES_COLORS[i % SERIES_COLORS.len()]);
        for ((x, _), [lo, hi]) in s.points.iter().zip(&s.intervals).filter_map(|(p, i)| i.map(|i| (p, i))) {
            if [*x, lo, hi].iter().all(|v| v.is_finite()) {
                let (x, lo, hi) = (px(*x), py(lo), py(hi));
                draw_line(&mut img, (x, lo), (x, hi), color);
                draw_line(&mut img, (x - 4, lo), (x + 4, lo), color);
                draw_line(&mut img, (x - 4, hi), (x + 4, hi), color);
            }
        }
        let mut pts: Vec<(f64, f64)> =
            s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        for pair in pts.windows(2) {
            draw_line(&mut img, (px(pair[0].0), py(pair[0].1)), (px(pair[1].0), py(pair[1].1)), color);
        }
        for (x, y) in &pts {
            fill_rect(&mut img, (px(*x) - 3).max(0) as u32, (py(*y) - 3).max(0) as u32, 7, 7, color);
        }
        let ly = (i64::from(h) - bottom + 36) as u32 + 12 * i as u32;
        let lx = left as u32;
        fill_rect(&mut img, lx, ly, 10, 8, color);
        let name = if s.name.is_empty() { "total" } else { s.name.as_str() };
        draw_text(&mut img, lx + 14, ly, name, 1, PLOT_INK);
    }
    img
}

/// A heatmap of `values[row][col]` (row 0 drawn at the bottom), each cell coloured by the Turbo
/// map over the finite values (blue = low, red = high) and labelled with its value; the best
/// cell (highest, or lowest when `lower_is_better`) is outlined; `None` cells stay blank.
pub fn heatmap_png(
    title: &str,
    x_label: &str,
    y_label: &str,
    values: &[Vec<Option<f64>>],
    lower_is_better: bool,
) -> RgbImage {
    let rows = values.len() as u32;
    let cols = values.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let (cw, ch) = (52u32, 30u32);
    let (left, top, bottom, right) = (64u32, 40u32, 44u32, 16u32);
    let w = (left + cols * cw + right).max(8 * title.len() as u32 + 2 * MARGIN);
    let h = top + rows * ch + bottom;
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    draw_text(&mut img, MARGIN, 10, title, 1, PLOT_INK);
    let finite = values.iter().flatten().flatten().copied().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let best = values
        .iter()
        .enumerate()
        .flat_map(|(r, row)| row.iter().enumerate().map(move |(c, v)| (r, c, *v)))
        .filter_map(|(r, c, v)| v.filter(|v| v.is_finite()).map(|v| (r, c, v)))
        .min_by(|a, b| {
            let (x, y) = if lower_is_better { (a.2, b.2) } else { (b.2, a.2) };
            x.total_cmp(&y)
        });
    for (r, row) in values.iter().enumerate() {
        let y = top + (rows - 1 - r as u32) * ch;
        for (c, v) in row.iter().enumerate() {
            let x = left + c as u32 * cw;
            let Some(v) = v.filter(|v| v.is_finite()) else { continue };
            let f = if hi > lo { ((v - lo) / (hi - lo)) as f32 } else { 0.5 };
            let [cr, cg, cb] = turbo(0.1 + 0.8 * f);
            fill_rect(&mut img, x + 1, y + 1, cw - 2, ch - 2, Rgb([cr, cg, cb]));
            let label = tick_label(v);
            let lx = x + cw.saturating_sub(8 * label.len() as u32) / 2;
            let ink = if (0.25..0.75).contains(&f) { Rgb([0, 0, 0]) } else { Rgb([255, 255, 255]) };
            draw_text(&mut img, lx, y + ch / 2 - 4, &label, 1, ink);
        }
        draw_text(&mut img, left - 20, y + ch / 2 - 4, &r.to_string(), 1, PLOT_INK);
    }
    for c in 0..cols {
        let label = c.to_string();
        draw_text(
            &mut img,
            left + c * cw + cw / 2 - 4 * label.len() as u32,
            top + rows * ch + 6,
            &label,
            1,
            PLOT_INK,
        );
    }
    if let Some((r, c, _)) = best {
        let (x, y) = (left + c as u32 * cw, top + (rows - 1 - r as u32) * ch);
        for (a, b) in [((x, y), (x + cw - 1, y)), ((x, y + ch - 1), (x + cw - 1, y + ch - 1))] {
            fill_rect(&mut img, a.0, a.1, b.0 - a.0 + 1, 2, PLOT_INK);
        }
        fill_rect(&mut img, x, y, 2, ch, PLOT_INK);
        fill_rect(&mut img, x + cw - 2, y, 2, ch, PLOT_INK);
    }
    draw_text(&mut img, left + (cols * cw) / 2 - 4 * x_label.len() as u32, h - 18, x_label, 1, PLOT_INK);
    draw_text(&mut img, 4, top - 12, y_label, 1, PLOT_INK);
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_plot_draws_each_series_in_its_colour() {
        let series = vec![
            Series {
                name: "a".into(),
                points: vec![(0.0, 1.0), (1.0, 2.0), (2.0, f64::NAN)],
                intervals: Vec::new(),
            },
            Series { name: "b".into(), points: vec![(0.0, 2.0), (1.0, 1.0)], intervals: Vec::new() },
        ];
        let img = line_plot("t", "x", &series);
        assert_eq!((img.width(), img.height()), (640, 380 + 24));
        for c in &SERIES_COLORS[..2] {
            assert!(img.pixels().filter(|p| p.0 == *c).count() > 100, "{c:?} drawn");
        }
        assert!(!img.pixels().any(|p| p.0 == SERIES_COLORS[2]));
        // Error bars: the column through x = 1 (the right edge: the finite x run 0–1) holds b's
        // colour over the interval's span, well beyond the point's 7-pixel marker.
        let count_at_x1 = |img: &RgbImage, c: [u8; 3]| {
            let x = 640 - 20;
            (0..img.height()).filter(|y| img.get_pixel(x, *y).0 == c).count()
        };
        let bare = count_at_x1(&img, SERIES_COLORS[1]);
        let mut with_bars = series.clone();
        with_bars[1].intervals = vec![None, Some([0.0, 3.0])];
        let barred = line_plot("t", "x", &with_bars);
        assert!(count_at_x1(&barred, SERIES_COLORS[1]) > bare + 50, "{bare} px without the bar");
    }

    #[test]
    fn a_long_title_is_drawn_whole() {
        let ink = |img: &RgbImage, rows: std::ops::Range<u32>| {
            rows.flat_map(|y| (0..img.width()).map(move |x| (x, y)))
                .filter(|&(x, y)| img.get_pixel(x, y).0 == PLOT_INK.0)
                .count()
        };
        let series =
            [Series { name: "a".into(), points: vec![(0.0, 1.0), (1.0, 2.0)], intervals: Vec::new() }];
        for title in [
            "Off the plan's path at 0.5 s (m), 95%",
            "Off the plan's path at 0.5 s (m), 95% intervals, paired",
        ] {
            let img = line_plot(title, "x", &series);
            let mut alone = RgbImage::from_pixel(2000, 40, Rgb([255, 255, 255]));
            let scale = if title.len() * 16 + 16 <= 640 { 2 } else { 1 };
            draw_text(&mut alone, 8, 12, title, scale, PLOT_INK);
            assert_eq!(ink(&img, 0..36), ink(&alone, 0..40), "{title}: every glyph inside the image");
        }
    }

    #[test]
    fn turbo_runs_from_blue_to_red() {
        let [r0, _, b0] = turbo(0.15);
        let [r1, _, b1] = turbo(0.9);
        assert!(b0 > r0 && r1 > b1);
        assert_eq!(turbo(-1.0), turbo(0.0));
    }

    #[test]
    fn loss_png_draws_the_curve_and_survives_bad_values() {
        let pts: Vec<(u64, f32)> = (1..=300).map(|s| (s, 2.0 / (1.0 + s as f32 * 0.05))).collect();
        let img = loss_png(&pts, "test").unwrap();
        assert_eq!((img.width(), img.height()), (800, 450));
        // The moving-average colour is present; an empty curve has none of it.
        let orange = |img: &RgbImage| img.pixels().filter(|p| p.0 == [255, 170, 40]).count();
        assert!(orange(&img) > 300, "{}", orange(&img));
        let empty = loss_png(&[(1, f32::NAN), (2, 0.0)], "empty").unwrap();
        assert_eq!(orange(&empty), 0);
        assert_eq!(nice_step(1000.0, 6.0), 200.0);
    }

    #[test]
    fn vm_png_has_the_documented_size() {
        let img = vm_png(&VisualMemory::new(), 2);
        assert_eq!(img.width(), 720 + 20);
        assert!(img.height() > 3 * 360);
    }
}
