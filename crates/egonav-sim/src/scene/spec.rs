//! Scene files (`scenes/*.toml`): the parameters of one generator plus the dynamic elements, and
//! their validation with errors that name the file, the field and the value.

use std::path::{Path, PathBuf};

use egonav_core::SemanticClass;
use egonav_core::math::Real;
use serde::Deserialize;

use crate::{Result, SimError};

/// What kind of place a scene is: the paper's field-trial categories (Table II), plus stairs and
/// rough ground. The recording's vocabulary (a walk's metadata and `splits.json` name it), which is
/// why it is not `egonav_score::Category`, Table II's four columns: the bench maps one onto the
/// other in one function (`egonav_bench::scenario::table_category`; terrain is scored as static).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Rooms with furniture.
    Static,
    /// Corridors and junctions.
    Corridor,
    /// Glass walls, partitions and doors.
    Glass,
    /// Pedestrians, carts and moving doors.
    Dynamic,
    /// Stairs and rough ground.
    Terrain,
}

impl Category {
    /// The snake_case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Static => "static",
            Self::Corridor => "corridor",
            Self::Glass => "glass",
            Self::Dynamic => "dynamic",
            Self::Terrain => "terrain",
        }
    }
}

/// Room styles.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RoomStyle {
    /// Counters along the walls, an island, a fridge, a table with chairs.
    Kitchen,
    /// Benches in rows, shelves, stools.
    Lab,
    /// Desks with chairs, filing cabinets, plants.
    Office,
}

/// `[room]`: one rectangular room with furniture rearranged by seed.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RoomSpec {
    /// Furniture style.
    pub style: RoomStyle,
    /// Inner size along x, metres.
    pub width: Real,
    /// Inner size along y, metres.
    pub depth: Real,
    /// Wall height (2.8 by default).
    #[serde(default = "default_height")]
    pub height: Real,
    /// Number of free-standing furniture items to place.
    pub furniture: u32,
    /// Cabinets pulled out from the walls into the room, at odd angles.
    #[serde(default)]
    pub cabinets_pulled_out: u32,
}

/// Corridor shapes.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CorridorShape {
    /// One straight run along x.
    Straight,
    /// Along x, then turning left along y.
    L,
    /// Along x, with a branch along y from the middle.
    T,
    /// A rectangular ring around a central block.
    Loop,
}

/// `[corridor]`: corridors built from square cells of the corridor's width.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CorridorSpec {
    /// Shape.
    pub shape: CorridorShape,
    /// Clear width, metres (also the cell size).
    pub width: Real,
    /// Length of the main run, metres (rounded to whole cells).
    pub length: Real,
    /// Length of the branch (L, T) or the ring's other side (loop), metres.
    #[serde(default)]
    pub branch_length: Real,
    /// Wall height.
    #[serde(default = "default_height")]
    pub height: Real,
    /// Small obstacles along the walls (bins, plants, benches), placed by seed.
    #[serde(default)]
    pub obstacles: u32,
    /// Make the main run's left wall (+y side) a framed glass wall.
    #[serde(default)]
    pub glass_wall: bool,
}

/// `[atrium]`: a large hall crossed by framed glass partitions, with glass doors in them.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AtriumSpec {
    /// Inner size along x.
    pub width: Real,
    /// Inner size along y.
    pub depth: Real,
    /// Wall height.
    #[serde(default = "default_height")]
    pub height: Real,
    /// Glass partitions across the hall (along y), evenly spaced in x, each with a gap or door.
    pub partitions: u32,
    /// Spacing of the frame posts along glass, metres.
    #[serde(default = "default_frame_spacing")]
    pub frame_spacing: Real,
    /// Pillars placed by seed.
    #[serde(default)]
    pub pillars: u32,
}

/// `[hall]`: an open hall for terrain and crowds: optional stairs, rough patches, pillars.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HallSpec {
    /// Inner size along x.
    pub width: Real,
    /// Inner size along y.
    pub depth: Real,
    /// Wall height.
    #[serde(default = "default_height")]
    pub height: Real,
    /// Number of stair steps (0 = no stairs); the flight rises along +x at the far end.
    #[serde(default)]
    pub stair_steps: u32,
    /// Riser height, metres.
    #[serde(default = "default_riser")]
    pub stair_riser: Real,
    /// Rough ground patches placed by seed.
    #[serde(default)]
    pub rough_patches: u32,
    /// Pillars placed by seed.
    #[serde(default)]
    pub pillars: u32,
}

/// Door mechanisms.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum DoorKind {
    /// A leaf sliding along the wall.
    Sliding,
    /// A leaf swinging 90° about its hinge.
    Hinged,
}

/// When a door is open.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum DoorMode {
    /// Always open.
    Open,
    /// Always closed.
    Closed,
    /// Open for `open_s`, closed for `closed_s`, repeating, starting open after `offset_s`.
    Timer,
    /// Opens when the robot or a pedestrian comes within `radius`; closes 2 s after they left.
    Approach,
    /// Closed until `closed_until_s`, then open.
    ClosedFor,
}

/// `[[doors]]`: a door in a wall (the wall gets an opening of the door's width there).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DoorSpec {
    /// Centre of the opening, metres.
    pub at: [Real; 2],
    /// Direction of the wall through the opening, degrees (0 = wall along x).
    pub wall_deg: Real,
    /// Clear width.
    #[serde(default = "default_door_width")]
    pub width: Real,
    /// Mechanism.
    #[serde(default = "default_door_kind")]
    pub kind: DoorKind,
    /// Schedule.
    pub mode: DoorMode,
    /// Timer: seconds open per cycle.
    #[serde(default = "default_door_period")]
    pub open_s: Real,
    /// Timer: seconds closed per cycle.
    #[serde(default = "default_door_period")]
    pub closed_s: Real,
    /// Timer: start of the first open phase.
    #[serde(default)]
    pub offset_s: Real,
    /// Approach: trigger radius.
    #[serde(default = "default_door_radius")]
    pub radius: Real,
    /// ClosedFor: when it opens.
    #[serde(default)]
    pub closed_until_s: Real,
    /// A glass leaf.
    #[serde(default)]
    pub glass: bool,
}

/// How pedestrians of one entry behave.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PedestrianMode {
    /// `count` people walking back and forth between `from` and `to`, one after the other.
    Alone,
    /// A stream: people spawn at `from` every `interval_s` (up to `count` alive), walk to `to`,
    /// and are recycled to `from`.
    Stream,
    /// A group of `count` walking together from `from` to `to` and back.
    Group,
    /// A crowd gathering: `count` people start scattered within `spread` of `from` and all walk
    /// to `to`.
    Gather,
}

/// `[[pedestrians]]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PedestrianSpec {
    /// Behaviour.
    pub mode: PedestrianMode,
    /// How many.
    pub count: u32,
    /// Start (or spawn) point.
    pub from: [Real; 2],
    /// Goal point.
    pub to: [Real; 2],
    /// Preferred walking speed, m/s (1.3 by default), varied ±15% per person by seed.
    #[serde(default = "default_ped_speed")]
    pub speed: Real,
    /// Lateral spread around `from`/`to`, metres.
    #[serde(default = "default_spread")]
    pub spread: Real,
    /// Stream: seconds between spawns.
    #[serde(default = "default_interval")]
    pub interval_s: Real,
    /// Pay no attention to the robot.
    #[serde(default)]
    pub oblivious: bool,
}

/// `[[carts]]`: a pushed cart going back and forth.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CartSpec {
    /// One end.
    pub from: [Real; 2],
    /// The other end.
    pub to: [Real; 2],
    /// Speed, m/s.
    #[serde(default = "default_cart_speed")]
    pub speed: Real,
    /// Size (length, width, height).
    #[serde(default = "default_cart_size")]
    pub size: [Real; 3],
}

/// `[[glass]]`: an extra free-standing framed glass pane from `from` to `to`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GlassSpec {
    /// One end.
    pub from: [Real; 2],
    /// Other end.
    pub to: [Real; 2],
    /// Height (2.2 by default).
    #[serde(default = "default_glass_height")]
    pub height: Real,
}

/// `[[walls]]`: an extra opaque wall from `from` to `to` (doors on it cut openings).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// One end.
    pub from: [Real; 2],
    /// Other end.
    pub to: [Real; 2],
}

/// A whole scene file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    /// Scene name (also feeds the RNG streams).
    pub name: String,
    /// Field-trial category.
    pub category: Category,
    /// Robot start `[x, y, yaw_deg]`.
    pub start: [Real; 3],
    /// Robot goal `[x, y]`, for scenarios.
    #[serde(default)]
    pub goal: Option<[Real; 2]>,
    /// Semantic label the camera gives glass: a class name, or "none" to label what is behind it
    /// (a segmenter that does not see glass). "wall" by default.
    #[serde(default = "default_glass_label")]
    pub glass_label: String,
    /// Room generator.
    #[serde(default)]
    pub room: Option<RoomSpec>,
    /// Corridor generator.
    #[serde(default)]
    pub corridor: Option<CorridorSpec>,
    /// Atrium generator.
    #[serde(default)]
    pub atrium: Option<AtriumSpec>,
    /// Hall generator.
    #[serde(default)]
    pub hall: Option<HallSpec>,
    /// Doors.
    #[serde(default)]
    pub doors: Vec<DoorSpec>,
    /// Pedestrians.
    #[serde(default)]
    pub pedestrians: Vec<PedestrianSpec>,
    /// Carts.
    #[serde(default)]
    pub carts: Vec<CartSpec>,
    /// Extra glass panes.
    #[serde(default)]
    pub glass: Vec<GlassSpec>,
    /// Extra walls.
    #[serde(default)]
    pub walls: Vec<WallSpec>,
    /// Where the spec came from, for messages.
    #[serde(skip)]
    pub path: PathBuf,
}

fn default_height() -> Real {
    2.8
}
fn default_frame_spacing() -> Real {
    1.5
}
fn default_riser() -> Real {
    0.15
}
fn default_door_width() -> Real {
    1.0
}
fn default_door_kind() -> DoorKind {
    DoorKind::Sliding
}
fn default_door_period() -> Real {
    6.0
}
fn default_door_radius() -> Real {
    2.0
}
fn default_ped_speed() -> Real {
    1.3
}
fn default_spread() -> Real {
    1.0
}
fn default_interval() -> Real {
    2.0
}
fn default_cart_speed() -> Real {
    0.8
}
fn default_cart_size() -> [Real; 3] {
    [1.0, 0.6, 1.0]
}
fn default_glass_height() -> Real {
    2.2
}
fn default_glass_label() -> String {
    "wall".into()
}

impl SceneSpec {
    /// Reads and validates a scene file.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|source| SimError::Io { path: path.to_owned(), source })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates scene TOML; `path` names the file in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let mut spec: Self = toml::from_str(text)
            .map_err(|e| SimError::Toml { path: path.to_owned(), message: e.to_string() })?;
        spec.path = path.to_owned();
        spec.validate()?;
        Ok(spec)
    }

    fn invalid(&self, field: impl Into<String>, value: impl ToString, reason: &str) -> SimError {
        SimError::Invalid {
            path: self.path.clone(),
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    /// The glass label as a class (`None` = label what is behind).
    pub fn glass_class(&self) -> Result<Option<SemanticClass>> {
        if self.glass_label == "none" {
            return Ok(None);
        }
        SemanticClass::from_name(&self.glass_label).map(Some).ok_or_else(|| {
            self.invalid("glass_label", format!("{:?}", self.glass_label), "not a class name or \"none\"")
        })
    }

    /// Checks every field; errors name the file, the field and the value.
    pub fn validate(&self) -> Result<()> {
        let generators =
            [self.room.is_some(), self.corridor.is_some(), self.atrium.is_some(), self.hall.is_some()];
        let n = generators.iter().filter(|g| **g).count();
        if n != 1 {
            return Err(self.invalid(
                "room|corridor|atrium|hall",
                n,
                "exactly one generator table is required",
            ));
        }
        self.glass_class()?;
        let positive = |field: &str, v: Real, min: Real, max: Real| -> Result<()> {
            if v.is_finite() && v >= min && v <= max {
                Ok(())
            } else {
                Err(self.invalid(field, v, &format!("must be within [{min}, {max}]")))
            }
        };
        for (i, v) in self.start.iter().enumerate() {
            if !v.is_finite() {
                return Err(self.invalid(format!("start[{i}]"), v, "must be finite"));
            }
        }
        if let Some(r) = &self.room {
            positive("room.width", r.width, 3.0, 40.0)?;
            positive("room.depth", r.depth, 3.0, 40.0)?;
            positive("room.height", r.height, 2.0, 10.0)?;
            if r.furniture > 60 {
                return Err(self.invalid("room.furniture", r.furniture, "at most 60"));
            }
            if r.cabinets_pulled_out > 10 {
                return Err(self.invalid("room.cabinets_pulled_out", r.cabinets_pulled_out, "at most 10"));
            }
        }
        if let Some(c) = &self.corridor {
            positive("corridor.width", c.width, 1.0, 6.0)?;
            positive("corridor.length", c.length, c.width * 2.0, 200.0)?;
            positive("corridor.height", c.height, 2.0, 10.0)?;
            let needs_branch = matches!(c.shape, CorridorShape::L | CorridorShape::T | CorridorShape::Loop);
            if needs_branch {
                positive("corridor.branch_length", c.branch_length, c.width * 2.0, 200.0)?;
            }
            if c.obstacles > 50 {
                return Err(self.invalid("corridor.obstacles", c.obstacles, "at most 50"));
            }
        }
        if let Some(a) = &self.atrium {
            positive("atrium.width", a.width, 4.0, 60.0)?;
            positive("atrium.depth", a.depth, 4.0, 60.0)?;
            positive("atrium.height", a.height, 2.0, 20.0)?;
            positive("atrium.frame_spacing", a.frame_spacing, 0.5, 10.0)?;
            if a.partitions > 8 {
                return Err(self.invalid("atrium.partitions", a.partitions, "at most 8"));
            }
        }
        if let Some(h) = &self.hall {
            positive("hall.width", h.width, 4.0, 80.0)?;
            positive("hall.depth", h.depth, 4.0, 80.0)?;
            positive("hall.height", h.height, 2.0, 20.0)?;
            positive("hall.stair_riser", h.stair_riser, 0.05, 0.3)?;
            if h.stair_steps > 20 {
                return Err(self.invalid("hall.stair_steps", h.stair_steps, "at most 20"));
            }
        }
        for (i, d) in self.doors.iter().enumerate() {
            positive(&format!("doors[{i}].width"), d.width, 0.6, 4.0)?;
            positive(&format!("doors[{i}].radius"), d.radius, 0.1, 20.0)?;
            positive(&format!("doors[{i}].open_s"), d.open_s, 0.5, 1e4)?;
            positive(&format!("doors[{i}].closed_s"), d.closed_s, 0.5, 1e4)?;
            positive(&format!("doors[{i}].closed_until_s"), d.closed_until_s, 0.0, 1e6)?;
        }
        for (i, p) in self.pedestrians.iter().enumerate() {
            positive(&format!("pedestrians[{i}].speed"), p.speed, 0.1, 3.0)?;
            positive(&format!("pedestrians[{i}].spread"), p.spread, 0.0, 20.0)?;
            positive(&format!("pedestrians[{i}].interval_s"), p.interval_s, 0.2, 1e3)?;
            if p.count == 0 || p.count > 200 {
                return Err(self.invalid(
                    format!("pedestrians[{i}].count"),
                    p.count,
                    "must be within [1, 200]",
                ));
            }
        }
        for (i, c) in self.carts.iter().enumerate() {
            positive(&format!("carts[{i}].speed"), c.speed, 0.05, 3.0)?;
            for (k, s) in c.size.iter().enumerate() {
                positive(&format!("carts[{i}].size[{k}]"), *s, 0.2, 3.0)?;
            }
        }
        for (i, g) in self.glass.iter().enumerate() {
            positive(&format!("glass[{i}].height"), g.height, 0.5, 10.0)?;
            let len = (g.to[0] - g.from[0]).hypot(g.to[1] - g.from[1]);
            positive(&format!("glass[{i}] length"), len, 0.2, 100.0)?;
        }
        for (i, w) in self.walls.iter().enumerate() {
            let len = (w.to[0] - w.from[0]).hypot(w.to[1] - w.from[1]);
            positive(&format!("walls[{i}] length"), len, 0.1, 200.0)?;
        }
        Ok(())
    }
}
