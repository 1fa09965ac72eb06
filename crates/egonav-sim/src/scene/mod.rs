//! Scenes: parameters from `scenes/*.toml` plus a seed give the static solids, the doors and the
//! moving agents of one bench world. One generator per field-trial category of the paper: rooms
//! (static), corridors, glass atriums, halls for crowds and terrain.

mod generate;
mod map;
mod spec;

use egonav_core::SemanticClass;
use egonav_core::math::Real;

pub use self::generate::generate;
pub use self::map::{MapStyle, render_map};
pub use self::spec::{
    AtriumSpec, CartSpec, Category, CorridorShape, CorridorSpec, DoorKind, DoorMode, DoorSpec, GlassSpec,
    HallSpec, PedestrianMode, PedestrianSpec, RoomSpec, RoomStyle, SceneSpec, WallSpec,
};
use crate::geometry::{Material, Solid};

/// Height of door leaves, metres.
pub const DOOR_HEIGHT: Real = 2.1;
/// Thickness of door leaves, metres.
pub const DOOR_THICKNESS: Real = 0.05;

/// A door placed in the world: its spec and how it moves.
#[derive(Clone, Debug, PartialEq)]
pub struct Door {
    /// The spec it came from.
    pub spec: DoorSpec,
}

impl Door {
    /// The leaf as a solid at `openness` in [0, 1] (0 = closed).
    pub fn leaf(&self, openness: Real) -> Solid {
        let s = &self.spec;
        let w = s.wall_deg.to_radians();
        let (uy, ux) = w.sin_cos();
        let material = if s.glass { Material::GLASS } else { Material::plain([150, 105, 70]) };
        let size = [s.width, DOOR_THICKNESS, DOOR_HEIGHT];
        let o = openness.clamp(0.0, 1.0);
        let (x, y, yaw) = match s.kind {
            DoorKind::Sliding => (s.at[0] + ux * o * s.width * 0.95, s.at[1] + uy * o * s.width * 0.95, w),
            DoorKind::Hinged => {
                let (hx, hy) = (s.at[0] - ux * s.width / 2.0, s.at[1] - uy * s.width / 2.0);
                let a = w + o * std::f32::consts::FRAC_PI_2;
                (hx + a.cos() * s.width / 2.0, hy + a.sin() * s.width / 2.0, a)
            }
        };
        Solid::box_on(x, y, 0.0, size, yaw, SemanticClass::Door, material)
    }
}

/// A generated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Scene name.
    pub name: String,
    /// Category.
    pub category: Category,
    /// The seed it was generated with.
    pub seed: u64,
    /// Static solids (floor, walls, furniture, glass, stairs, rough patches).
    pub solids: Vec<Solid>,
    /// Doors.
    pub doors: Vec<Door>,
    /// Pedestrian entries.
    pub pedestrians: Vec<PedestrianSpec>,
    /// Carts.
    pub carts: Vec<CartSpec>,
    /// Robot start `(x, y, yaw)` (yaw in radians).
    pub start: [Real; 3],
    /// Robot goal, if any.
    pub goal: Option<[Real; 2]>,
    /// Area of interest in the plane, `[min_x, min_y, max_x, max_y]`.
    pub bounds: [Real; 4],
    /// Label the camera gives glass (`None`: label what is behind it).
    pub glass_class: Option<SemanticClass>,
    /// Whether the scene has a ceiling (indoor).
    pub ceiling: bool,
}

impl Scene {
    /// Loads a scene file and generates it with `seed`.
    pub fn load(path: &std::path::Path, seed: u64) -> crate::Result<Self> {
        generate(&SceneSpec::load(path)?, seed)
    }
}
