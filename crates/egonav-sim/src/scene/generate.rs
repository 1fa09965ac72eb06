//! The generators.

use egonav_core::SemanticClass;
use egonav_core::math::Real;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use super::spec::{AtriumSpec, CorridorShape, CorridorSpec, HallSpec, RoomSpec, RoomStyle, SceneSpec};
use super::{DOOR_HEIGHT, Door, Scene};
use crate::Result;
use crate::geometry::{Material, Pattern, Solid};
use crate::rng::rng_for;

const WALL_T: Real = 0.12;
const FLOOR: Material =
    Material { color: [178, 170, 160], pattern: Pattern::Checker { size: 0.6 }, glass: false };
const WALL: Material = Material { color: [222, 218, 208], pattern: Pattern::Plain, glass: false };
const FRAME: Material = Material::plain([70, 72, 78]);
const CEILING: Material = Material::plain([238, 238, 236]);

/// A wall line with the side its free space is on.
#[derive(Clone, Copy, Debug)]
struct WallLine {
    a: [Real; 2],
    b: [Real; 2],
    /// Unit normal pointing away from the free side (the wall is built on this side of the line).
    out: [Real; 2],
    glass: bool,
}

/// Generates the scene of `spec` with `seed`.
pub fn generate(spec: &SceneSpec, seed: u64) -> Result<Scene> {
    let glass_class = spec.glass_class()?;
    let mut b = Builder { solids: Vec::new(), lines: Vec::new(), height: 2.8, name: spec.name.clone(), seed };
    let start = [spec.start[0], spec.start[1]];
    let bounds = if let Some(r) = &spec.room {
        room(&mut b, r, start)
    } else if let Some(c) = &spec.corridor {
        corridor(&mut b, c, start, spec)?
    } else if let Some(a) = &spec.atrium {
        atrium(&mut b, a, start)
    } else if let Some(h) = &spec.hall {
        hall(&mut b, h, start)
    } else {
        // `validate` guarantees one generator; an empty scene is the honest fallback.
        [0.0, 0.0, 1.0, 1.0]
    };
    for g in &spec.glass {
        b.glass_pane(g.from, g.to, g.height, 1.5);
    }
    for w in &spec.walls {
        let (dx, dy) = (w.to[0] - w.from[0], w.to[1] - w.from[1]);
        let len = dx.hypot(dy).max(1e-6);
        b.lines.push(WallLine { a: w.from, b: w.to, out: [dy / len, -dx / len], glass: false });
    }
    let doors: Vec<Door> = spec.doors.iter().map(|d| Door { spec: d.clone() }).collect();
    b.build_walls(&doors);
    // Floor slab under everything, with margin.
    let [x0, y0, x1, y1] = bounds;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (w, d) = (x1 - x0 + 4.0, y1 - y0 + 4.0);
    b.solids.insert(0, Solid::box_on(cx, cy, -0.1, [w, d, 0.1], 0.0, SemanticClass::Ground, FLOOR));
    let ceiling = true;
    let h = b.height;
    b.solids.push(Solid::box_on(cx, cy, h, [w, d, 0.1], 0.0, SemanticClass::Unlabeled, CEILING));
    Ok(Scene {
        name: spec.name.clone(),
        category: spec.category,
        seed,
        solids: b.solids,
        doors,
        pedestrians: spec.pedestrians.clone(),
        carts: spec.carts.clone(),
        start: [spec.start[0], spec.start[1], spec.start[2].to_radians()],
        goal: spec.goal,
        bounds,
        glass_class,
        ceiling,
    })
}

struct Builder {
    solids: Vec<Solid>,
    lines: Vec<WallLine>,
    height: Real,
    name: String,
    seed: u64,
}

impl Builder {
    fn rng(&self, stream: &str) -> ChaCha8Rng {
        rng_for(&self.name, self.seed, stream)
    }

    /// The four walls of the rectangle `[0, w] × [0, d]`.
    fn rectangle(&mut self, w: Real, d: Real) {
        self.lines.push(WallLine { a: [0.0, 0.0], b: [w, 0.0], out: [0.0, -1.0], glass: false });
        self.lines.push(WallLine { a: [w, 0.0], b: [w, d], out: [1.0, 0.0], glass: false });
        self.lines.push(WallLine { a: [w, d], b: [0.0, d], out: [0.0, 1.0], glass: false });
        self.lines.push(WallLine { a: [0.0, d], b: [0.0, 0.0], out: [-1.0, 0.0], glass: false });
    }

    /// A framed glass pane from `a` to `b`: posts every `spacing`, a bottom rail and a head rail.
    fn glass_pane(&mut self, a: [Real; 2], b: [Real; 2], height: Real, spacing: Real) {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        if len < 1e-3 {
            return;
        }
        let yaw = dy.atan2(dx);
        let (mx, my) = ((a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0);
        self.solids.push(Solid::box_on(
            mx,
            my,
            0.1,
            [len, 0.012, height - 0.15],
            yaw,
            SemanticClass::Wall,
            Material::GLASS,
        ));
        self.solids.push(Solid::box_on(mx, my, 0.0, [len, 0.06, 0.1], yaw, SemanticClass::Wall, FRAME));
        self.solids.push(Solid::box_on(
            mx,
            my,
            height - 0.05,
            [len, 0.06, 0.05],
            yaw,
            SemanticClass::Wall,
            FRAME,
        ));
        let posts = (len / spacing).ceil().max(1.0) as usize;
        for k in 0..=posts {
            let t = k as Real / posts as Real;
            let (px, py) = (a[0] + dx * t, a[1] + dy * t);
            self.solids.push(Solid::box_on(
                px,
                py,
                0.0,
                [0.05, 0.06, height],
                yaw,
                SemanticClass::Wall,
                FRAME,
            ));
        }
    }

    /// Turns wall lines into boxes, cutting an opening (with a lintel) wherever a door sits.
    fn build_walls(&mut self, doors: &[Door]) {
        let lines = std::mem::take(&mut self.lines);
        for line in lines {
            let (dx, dy) = (line.b[0] - line.a[0], line.b[1] - line.a[1]);
            let len = dx.hypot(dy);
            if len < 1e-4 {
                continue;
            }
            let u = [dx / len, dy / len];
            // Openings as intervals along the line.
            let mut cuts: Vec<(Real, Real)> = Vec::new();
            for door in doors {
                let s = &door.spec;
                let (px, py) = (s.at[0] - line.a[0], s.at[1] - line.a[1]);
                let along = px * u[0] + py * u[1];
                let across = (px * u[1] - py * u[0]).abs();
                let wu = [s.wall_deg.to_radians().cos(), s.wall_deg.to_radians().sin()];
                let parallel = (wu[0] * u[1] - wu[1] * u[0]).abs() < 0.05;
                if parallel && across < 0.3 && along > -s.width / 2.0 && along < len + s.width / 2.0 {
                    cuts.push((along - s.width / 2.0, along + s.width / 2.0));
                }
            }
            cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut t = 0.0;
            let mut pieces = Vec::new();
            for (c0, c1) in &cuts {
                if *c0 > t {
                    pieces.push((t, c0.min(len)));
                }
                // Lintel above the opening.
                let (l0, l1) = (c0.max(0.0), c1.min(len));
                if l1 > l0 && self.height > DOOR_HEIGHT + 0.05 {
                    self.wall_box(&line, u, l0, l1, DOOR_HEIGHT, self.height - DOOR_HEIGHT);
                }
                t = t.max(*c1);
            }
            if t < len {
                pieces.push((t, len));
            }
            for (t0, t1) in pieces {
                if t1 - t0 < 0.02 {
                    continue;
                }
                if line.glass {
                    let a = [line.a[0] + u[0] * t0, line.a[1] + u[1] * t0];
                    let b = [line.a[0] + u[0] * t1, line.a[1] + u[1] * t1];
                    let h = self.height;
                    self.glass_pane(a, b, h, 1.5);
                } else {
                    let h = self.height;
                    self.wall_box(&line, u, t0, t1, 0.0, h);
                }
            }
        }
    }

    fn wall_box(&mut self, line: &WallLine, u: [Real; 2], t0: Real, t1: Real, z0: Real, h: Real) {
        // Extend by the thickness at both ends so corners close.
        let (t0, t1) = (t0 - WALL_T / 2.0, t1 + WALL_T / 2.0);
        let mid = (t0 + t1) / 2.0;
        let x = line.a[0] + u[0] * mid + line.out[0] * WALL_T / 2.0;
        let y = line.a[1] + u[1] * mid + line.out[1] * WALL_T / 2.0;
        let yaw = u[1].atan2(u[0]);
        self.solids.push(Solid::box_on(x, y, z0, [t1 - t0, WALL_T, h], yaw, SemanticClass::Wall, WALL));
    }
}

/// Axis-aligned footprint `[x0, y0, x1, y1]` of a rotated rectangle.
fn aabb(x: Real, y: Real, l: Real, w: Real, yaw: Real) -> [Real; 4] {
    let (s, c) = yaw.sin_cos();
    let hx = (c.abs() * l + s.abs() * w) / 2.0;
    let hy = (s.abs() * l + c.abs() * w) / 2.0;
    [x - hx, y - hy, x + hx, y + hy]
}

fn overlaps(a: &[Real; 4], b: &[Real; 4], margin: Real) -> bool {
    a[0] - margin < b[2] && b[0] - margin < a[2] && a[1] - margin < b[3] && b[1] - margin < a[3]
}

fn jitter(rng: &mut ChaCha8Rng, c: [u8; 3], amount: i16) -> [u8; 3] {
    c.map(|v| (i16::from(v) + rng.random_range(-amount..=amount)).clamp(0, 255) as u8)
}

/// Furniture pieces, each a few boxes.
#[allow(clippy::too_many_arguments, reason = "a plain geometric constructor")]
fn table(out: &mut Vec<Solid>, x: Real, y: Real, l: Real, w: Real, h: Real, yaw: Real, color: [u8; 3]) {
    let top = Material::plain(color);
    let leg = Material::plain([60, 60, 64]);
    out.push(Solid::box_on(x, y, h - 0.04, [l, w, 0.04], yaw, SemanticClass::Obstacle, top));
    let (s, c) = yaw.sin_cos();
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        let (lx, ly) = (sx * (l / 2.0 - 0.05), sy * (w / 2.0 - 0.05));
        out.push(Solid::box_on(
            x + c * lx - s * ly,
            y + s * lx + c * ly,
            0.0,
            [0.05, 0.05, h - 0.04],
            yaw,
            SemanticClass::Obstacle,
            leg,
        ));
    }
}

fn chair(out: &mut Vec<Solid>, x: Real, y: Real, yaw: Real, color: [u8; 3]) {
    let m = Material::plain(color);
    out.push(Solid::box_on(x, y, 0.0, [0.42, 0.42, 0.46], yaw, SemanticClass::Obstacle, m));
    let (s, c) = yaw.sin_cos();
    out.push(Solid::box_on(
        x - c * 0.19,
        y - s * 0.19,
        0.46,
        [0.05, 0.42, 0.45],
        yaw,
        SemanticClass::Obstacle,
        m,
    ));
}

fn block(out: &mut Vec<Solid>, x: Real, y: Real, size: [Real; 3], yaw: Real, color: [u8; 3]) {
    out.push(Solid::box_on(x, y, 0.0, size, yaw, SemanticClass::Obstacle, Material::plain(color)));
}

fn plant(out: &mut Vec<Solid>, x: Real, y: Real) {
    out.push(Solid::cylinder_on(
        x,
        y,
        0.0,
        0.2,
        0.4,
        SemanticClass::Obstacle,
        Material::plain([150, 90, 60]),
    ));
    out.push(Solid::cylinder_on(
        x,
        y,
        0.4,
        0.35,
        0.7,
        SemanticClass::Obstacle,
        Material::plain([60, 130, 60]),
    ));
}

/// One placed furniture item: footprint (l, w) and how to build it.
#[derive(Clone, Copy)]
enum Item {
    Counter,
    Island,
    Fridge,
    Table,
    Bench,
    Shelf,
    Stool,
    Desk,
    Filing,
    Plant,
    Cabinet,
}

impl Item {
    fn footprint(self, rng: &mut ChaCha8Rng) -> (Real, Real) {
        match self {
            Self::Counter => (rng.random_range(1.8..3.0), 0.62),
            Self::Island => (rng.random_range(1.4..2.0), 0.9),
            Self::Fridge => (0.75, 0.72),
            Self::Table => (rng.random_range(1.2..1.8), 0.85),
            Self::Bench => (rng.random_range(1.6..2.4), 0.75),
            Self::Shelf => (rng.random_range(0.8..1.4), 0.4),
            Self::Stool => (0.36, 0.36),
            Self::Desk => (rng.random_range(1.2..1.6), 0.7),
            Self::Filing => (0.45, 0.6),
            Self::Plant => (0.7, 0.7),
            Self::Cabinet => (0.55, 0.6),
        }
    }

    fn against_wall(self) -> bool {
        matches!(self, Self::Counter | Self::Fridge | Self::Shelf | Self::Filing)
    }

    #[allow(clippy::too_many_arguments, reason = "a plain geometric constructor")]
    fn build(
        self,
        out: &mut Vec<Solid>,
        rng: &mut ChaCha8Rng,
        x: Real,
        y: Real,
        l: Real,
        w: Real,
        yaw: Real,
    ) {
        let wood = jitter(rng, [160, 120, 80], 25);
        let grey = jitter(rng, [120, 125, 135], 20);
        match self {
            Self::Counter => block(out, x, y, [l, w, 0.9], yaw, jitter(rng, [200, 200, 195], 15)),
            Self::Island => block(out, x, y, [l, w, 0.92], yaw, jitter(rng, [180, 160, 140], 20)),
            Self::Fridge => block(out, x, y, [l, w, 1.8], yaw, [225, 228, 232]),
            Self::Table => {
                table(out, x, y, l, w, 0.75, yaw, wood);
                let (s, c) = yaw.sin_cos();
                let chair_color = jitter(rng, [90, 90, 140], 30);
                for side in [-1.0, 1.0] {
                    let d = w / 2.0 + 0.3;
                    chair(
                        out,
                        x - s * d * side,
                        y + c * d * side,
                        yaw + side * std::f32::consts::FRAC_PI_2,
                        chair_color,
                    );
                }
            }
            Self::Bench => block(out, x, y, [l, w, 0.9], yaw, jitter(rng, [90, 110, 120], 20)),
            Self::Shelf => block(out, x, y, [l, w, 1.8], yaw, wood),
            Self::Stool => out.push(Solid::cylinder_on(
                x,
                y,
                0.0,
                0.18,
                0.65,
                SemanticClass::Obstacle,
                Material::plain(grey),
            )),
            Self::Desk => {
                table(out, x, y, l, w, 0.74, yaw, wood);
                let (s, c) = yaw.sin_cos();
                chair(
                    out,
                    x - s * (w / 2.0 + 0.35),
                    y + c * (w / 2.0 + 0.35),
                    yaw - std::f32::consts::FRAC_PI_2,
                    jitter(rng, [50, 50, 60], 15),
                );
            }
            Self::Filing => block(out, x, y, [l, w, 1.0], yaw, grey),
            Self::Plant => plant(out, x, y),
            Self::Cabinet => block(out, x, y, [l, w, 0.9], yaw, jitter(rng, [200, 190, 150], 25)),
        }
    }
}

/// Places items in `[0, w] × [0, d]` without overlaps, keeping the start area free.
fn place_items(
    b: &mut Builder,
    rng: &mut ChaCha8Rng,
    items: &[Item],
    w: Real,
    d: Real,
    start: [Real; 2],
    pulled_out: bool,
) {
    let mut taken: Vec<[Real; 4]> = vec![[start[0] - 0.9, start[1] - 0.9, start[0] + 0.9, start[1] + 0.9]];
    for &item in items {
        let (l, fw) = item.footprint(rng);
        for _ in 0..200 {
            let (x, y, yaw) = if item.against_wall() && !pulled_out {
                // Pick a wall and slide along it.
                match rng.random_range(0..4) {
                    0 => (rng.random_range(l / 2.0..(w - l / 2.0).max(l / 2.0 + 0.01)), fw / 2.0 + 0.02, 0.0),
                    1 => (
                        w - fw / 2.0 - 0.02,
                        rng.random_range(l / 2.0..(d - l / 2.0).max(l / 2.0 + 0.01)),
                        std::f32::consts::FRAC_PI_2,
                    ),
                    2 => (
                        rng.random_range(l / 2.0..(w - l / 2.0).max(l / 2.0 + 0.01)),
                        d - fw / 2.0 - 0.02,
                        std::f32::consts::PI,
                    ),
                    _ => (
                        fw / 2.0 + 0.02,
                        rng.random_range(l / 2.0..(d - l / 2.0).max(l / 2.0 + 0.01)),
                        -std::f32::consts::FRAC_PI_2,
                    ),
                }
            } else if pulled_out {
                // Out from a wall by 0.4–1.2 m at an odd angle.
                let off = rng.random_range(0.4..1.2);
                let yaw = rng.random_range(0.15..0.6) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                match rng.random_range(0..4) {
                    0 => (rng.random_range(1.0..w - 1.0), off, yaw),
                    1 => (w - off, rng.random_range(1.0..d - 1.0), yaw + 1.57),
                    2 => (rng.random_range(1.0..w - 1.0), d - off, yaw),
                    _ => (off, rng.random_range(1.0..d - 1.0), yaw + 1.57),
                }
            } else {
                let yaw = if rng.random_bool(0.5) { 0.0 } else { std::f32::consts::FRAC_PI_2 };
                (rng.random_range(1.0..(w - 1.0).max(1.01)), rng.random_range(1.0..(d - 1.0).max(1.01)), yaw)
            };
            // Chairs around tables and desks widen the footprint.
            let extra = if matches!(item, Item::Table | Item::Desk) { 1.2 } else { 0.0 };
            let fp = aabb(x, y, l, fw + extra, yaw);
            let inside = fp[0] > -0.01 && fp[1] > -0.01 && fp[2] < w + 0.01 && fp[3] < d + 0.01;
            // Free-standing items keep a passage of 0.9 m around them.
            let margin = if item.against_wall() {
                0.05
            } else if pulled_out {
                0.3
            } else {
                0.9
            };
            if inside && !taken.iter().any(|t| overlaps(t, &fp, margin)) {
                taken.push(fp);
                item.build(&mut b.solids, rng, x, y, l, fw, yaw);
                break;
            }
        }
    }
}

fn room(b: &mut Builder, r: &RoomSpec, start: [Real; 2]) -> [Real; 4] {
    b.height = r.height;
    b.rectangle(r.width, r.depth);
    let mut rng = b.rng("furniture");
    let along: &[Item] = match r.style {
        RoomStyle::Kitchen => &[Item::Counter, Item::Counter, Item::Fridge, Item::Shelf],
        RoomStyle::Lab => &[Item::Shelf, Item::Shelf, Item::Shelf, Item::Counter],
        RoomStyle::Office => &[Item::Filing, Item::Filing, Item::Shelf, Item::Filing],
    };
    let free: &[Item] = match r.style {
        RoomStyle::Kitchen => &[Item::Island, Item::Table, Item::Plant, Item::Stool],
        RoomStyle::Lab => &[Item::Bench, Item::Bench, Item::Stool, Item::Table],
        RoomStyle::Office => &[Item::Desk, Item::Desk, Item::Plant, Item::Table],
    };
    let mut items: Vec<Item> = along.to_vec();
    for k in 0..r.furniture as usize {
        items.push(free[(k + rng.random_range(0..free.len())) % free.len()]);
    }
    place_items(b, &mut rng, &items, r.width, r.depth, start, false);
    let cabinets = vec![Item::Cabinet; r.cabinets_pulled_out as usize];
    let mut rng = b.rng("cabinets");
    place_items(b, &mut rng, &cabinets, r.width, r.depth, start, true);
    [0.0, 0.0, r.width, r.depth]
}

fn corridor(b: &mut Builder, c: &CorridorSpec, start: [Real; 2], spec: &SceneSpec) -> Result<[Real; 4]> {
    b.height = c.height;
    let s = c.width;
    let n = ((c.length / s).round() as i32).max(2);
    let m = ((c.branch_length / s).round() as i32).max(2);
    let mut cells: Vec<(i32, i32)> = Vec::new();
    match c.shape {
        CorridorShape::Straight => cells.extend((0..n).map(|i| (i, 0))),
        CorridorShape::L => {
            cells.extend((0..n).map(|i| (i, 0)));
            cells.extend((1..m).map(|j| (n - 1, j)));
        }
        CorridorShape::T => {
            cells.extend((0..n).map(|i| (i, 0)));
            cells.extend((1..m).map(|j| (n / 2, j)));
        }
        CorridorShape::Loop => {
            for i in 0..n {
                cells.push((i, 0));
                cells.push((i, m - 1));
            }
            for j in 1..m - 1 {
                cells.push((0, j));
                cells.push((n - 1, j));
            }
        }
    }
    if c.glass_wall && c.shape != CorridorShape::Straight {
        return Err(crate::SimError::Invalid {
            path: spec.path.clone(),
            field: "corridor.glass_wall".into(),
            value: "true".into(),
            reason: "a glass wall is only generated for straight corridors".into(),
        });
    }
    cells.sort_unstable();
    cells.dedup();
    let has = |i: i32, j: i32| cells.binary_search(&(i, j)).is_ok();
    // Cell (i, j) covers x in [i s, (i+1) s], y in [(j - 1/2) s, (j + 1/2) s].
    let x = |i: i32| i as Real * s;
    let y = |j: i32| (j as Real - 0.5) * s;
    for &(i, j) in &cells {
        if !has(i, j - 1) {
            b.lines.push(WallLine { a: [x(i), y(j)], b: [x(i + 1), y(j)], out: [0.0, -1.0], glass: false });
        }
        if !has(i, j + 1) {
            let glass = c.glass_wall && j == 0;
            b.lines.push(WallLine { a: [x(i), y(j + 1)], b: [x(i + 1), y(j + 1)], out: [0.0, 1.0], glass });
        }
        if !has(i - 1, j) {
            b.lines.push(WallLine { a: [x(i), y(j)], b: [x(i), y(j + 1)], out: [-1.0, 0.0], glass: false });
        }
        if !has(i + 1, j) {
            b.lines.push(WallLine {
                a: [x(i + 1), y(j)],
                b: [x(i + 1), y(j + 1)],
                out: [1.0, 0.0],
                glass: false,
            });
        }
    }
    merge_lines(&mut b.lines);
    if c.glass_wall {
        // A room behind the glass, 3 m deep, with a few things in it to see through the glass.
        let (y0, y1, x1) = (s / 2.0 + WALL_T, s / 2.0 + 3.0, x(n));
        b.lines.push(WallLine { a: [0.0, y1], b: [x1, y1], out: [0.0, 1.0], glass: false });
        b.lines.push(WallLine { a: [0.0, y0], b: [0.0, y1], out: [-1.0, 0.0], glass: false });
        b.lines.push(WallLine { a: [x1, y0], b: [x1, y1], out: [1.0, 0.0], glass: false });
        let mut rng = b.rng("behind_glass");
        let mut k = 1.5;
        while k < x1 - 1.0 {
            let (l, w) = (rng.random_range(0.8..1.6), 0.7);
            let yy = rng.random_range(y0 + 0.8..y1 - 0.5);
            Item::Table.build(&mut b.solids, &mut rng, k, yy, l, w, 0.0);
            k += rng.random_range(3.0..5.0);
        }
    }
    // Obstacles along the walls of random cells, never in the start cell.
    let mut rng = b.rng("obstacles");
    let mut placed = 0;
    let mut tries = 0;
    while placed < c.obstacles && tries < 500 {
        tries += 1;
        let Some(&(i, j)) = cells.get(rng.random_range(0..cells.len())) else { break };
        let (cx, cy) = (x(i) + s / 2.0, j as Real * s);
        if (cx - start[0]).hypot(cy - start[1]) < s * 1.2 {
            continue;
        }
        let sides: Vec<(Real, Real, Real)> = [
            (!has(i, j - 1)).then_some((cx + rng.random_range(-0.3..0.3) * s, y(j) + 0.3, 0.0)),
            (!has(i, j + 1) && !c.glass_wall).then_some((
                cx + rng.random_range(-0.3..0.3) * s,
                y(j + 1) - 0.3,
                0.0,
            )),
            (!has(i - 1, j)).then_some((x(i) + 0.3, cy + rng.random_range(-0.3..0.3) * s, 1.57)),
            (!has(i + 1, j)).then_some((x(i + 1) - 0.3, cy + rng.random_range(-0.3..0.3) * s, 1.57)),
        ]
        .into_iter()
        .flatten()
        .collect();
        let Some(&(ox, oy, yaw)) = sides.get(rng.random_range(0..sides.len().max(1))) else { continue };
        let too_close =
            b.solids.iter().any(|so| so.class == SemanticClass::Obstacle && so.distance_2d([ox, oy]) < 1.0);
        if too_close {
            continue;
        }
        match rng.random_range(0..3) {
            0 => plant(&mut b.solids, ox, oy),
            1 => b.solids.push(Solid::cylinder_on(
                ox,
                oy,
                0.0,
                0.2,
                0.6,
                SemanticClass::Obstacle,
                Material::plain(jitter(&mut rng, [60, 110, 170], 30)),
            )),
            _ => block(&mut b.solids, ox, oy, [1.1, 0.4, 0.45], yaw, jitter(&mut rng, [140, 100, 70], 20)),
        }
        placed += 1;
    }
    let xs = cells.iter().map(|c| c.0);
    let ys = cells.iter().map(|c| c.1);
    let (i0, i1) = (xs.clone().min().unwrap_or(0), xs.max().unwrap_or(0));
    let (j0, j1) = (ys.clone().min().unwrap_or(0), ys.max().unwrap_or(0));
    let top = if c.glass_wall { s / 2.0 + 3.2 } else { y(j1 + 1) };
    Ok([x(i0), y(j0), x(i1 + 1), top])
}

/// Merges collinear, touching wall lines with the same outward side.
fn merge_lines(lines: &mut Vec<WallLine>) {
    let key = |l: &WallLine| {
        let horizontal = (l.a[1] - l.b[1]).abs() < 1e-4;
        let fixed = if horizontal { l.a[1] } else { l.a[0] };
        (
            horizontal,
            (fixed * 1000.0).round() as i64,
            (l.out[0] * 2.0) as i64,
            (l.out[1] * 2.0) as i64,
            l.glass,
        )
    };
    let lo = |l: &WallLine, h: bool| if h { l.a[0].min(l.b[0]) } else { l.a[1].min(l.b[1]) };
    let hi = |l: &WallLine, h: bool| if h { l.a[0].max(l.b[0]) } else { l.a[1].max(l.b[1]) };
    let mut sorted = std::mem::take(lines);
    sorted.sort_by(|a, b| key(a).cmp(&key(b)).then(lo(a, key(a).0).total_cmp(&lo(b, key(b).0))));
    for l in sorted {
        let h = key(&l).0;
        if let Some(last) = lines.last_mut()
            && key(last) == key(&l)
            && (hi(last, h) - lo(&l, h)).abs() < 1e-4
        {
            let end = hi(&l, h);
            if h {
                last.a[0] = lo(last, h);
                last.b[0] = end;
            } else {
                last.a[1] = lo(last, h);
                last.b[1] = end;
            }
            continue;
        }
        lines.push(l);
    }
}

fn atrium(b: &mut Builder, a: &AtriumSpec, start: [Real; 2]) -> [Real; 4] {
    b.height = a.height;
    b.rectangle(a.width, a.depth);
    let mut rng = b.rng("partitions");
    for k in 0..a.partitions {
        let px = a.width * (k + 1) as Real / (a.partitions + 1) as Real;
        // A gap of 1.4 m somewhere along the partition (a door may sit in it).
        let gap = rng.random_range(1.2..(a.depth - 1.2).max(1.21));
        b.glass_pane([px, 0.0], [px, gap - 0.7], 2.4_f32.min(a.height), a.frame_spacing);
        b.glass_pane([px, gap + 0.7], [px, a.depth], 2.4_f32.min(a.height), a.frame_spacing);
    }
    pillars(b, a.pillars, a.width, a.depth, start);
    [0.0, 0.0, a.width, a.depth]
}

fn pillars(b: &mut Builder, count: u32, w: Real, d: Real, start: [Real; 2]) {
    let mut rng = b.rng("pillars");
    let mut placed = 0;
    for _ in 0..count * 30 {
        if placed == count {
            break;
        }
        let (x, y) = (rng.random_range(1.0..w - 1.0), rng.random_range(1.0..d - 1.0));
        let clear =
            b.solids.iter().all(|s| s.distance_2d([x, y]) > 1.4) && (x - start[0]).hypot(y - start[1]) > 1.5;
        if clear {
            b.solids.push(Solid::cylinder_on(x, y, 0.0, 0.25, b.height, SemanticClass::Wall, WALL));
            placed += 1;
        }
    }
}

fn hall(b: &mut Builder, h: &HallSpec, start: [Real; 2]) -> [Real; 4] {
    b.height = h.height;
    b.rectangle(h.width, h.depth);
    if h.stair_steps > 0 {
        let tread = 0.3;
        let x_end = h.width - 0.2;
        let x_start = x_end - tread * h.stair_steps as Real;
        let yc = h.depth / 2.0;
        for k in 0..h.stair_steps {
            let x0 = x_start + tread * k as Real;
            let rise = h.stair_riser * (k + 1) as Real;
            let len = x_end - x0;
            let shade = (200 - 6 * k.min(20)) as u8;
            b.solids.push(Solid::box_on(
                x0 + len / 2.0,
                yc,
                0.0,
                [len, 2.0, rise],
                0.0,
                SemanticClass::Stair,
                Material {
                    color: [shade, shade - 20, shade - 40],
                    pattern: Pattern::Stripes { width: tread / 2.0 },
                    glass: false,
                },
            ));
        }
    }
    let mut rng = b.rng("rough");
    let mut placed = 0;
    for _ in 0..h.rough_patches * 30 {
        if placed == h.rough_patches {
            break;
        }
        let (pw, pd) = (rng.random_range(1.2..2.8), rng.random_range(1.2..2.8));
        let (x, y) = (
            rng.random_range(pw / 2.0 + 0.3..h.width - pw / 2.0 - 0.3),
            rng.random_range(pd / 2.0 + 0.3..h.depth - pd / 2.0 - 0.3),
        );
        let fp = [x - pw / 2.0, y - pd / 2.0, x + pw / 2.0, y + pd / 2.0];
        let blocked = b.solids.iter().any(|s| s.distance_2d([x, y]) < pw.max(pd))
            || overlaps(&fp, &[start[0], start[1], start[0], start[1]], 0.8);
        if blocked {
            continue;
        }
        let m = Material {
            color: jitter(&mut rng, [110, 120, 80], 20),
            pattern: Pattern::Checker { size: 0.15 },
            glass: false,
        };
        b.solids.push(Solid::box_on(x, y, 0.0, [pw, pd, 0.01], 0.0, SemanticClass::RoughGround, m));
        for _ in 0..8 {
            let (bx, by) = (
                x + rng.random_range(-pw / 2.0 + 0.1..pw / 2.0 - 0.1),
                y + rng.random_range(-pd / 2.0 + 0.1..pd / 2.0 - 0.1),
            );
            let size =
                [rng.random_range(0.1..0.3), rng.random_range(0.1..0.3), rng.random_range(0.015..0.04)];
            b.solids.push(Solid::box_on(
                bx,
                by,
                0.0,
                size,
                rng.random_range(0.0..3.0),
                SemanticClass::RoughGround,
                m,
            ));
        }
        placed += 1;
    }
    pillars(b, h.pillars, h.width, h.depth, start);
    [0.0, 0.0, h.width, h.depth]
}
