//! The MuJoCo world as data: the robot's MJCF, the floor, the scene's static solids and the
//! kinematic movers (people, doors, carts), assembled into one MJCF document.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::MujocoError;

/// Physics step, s: Unitree's deploy loop's (`egonav_g1_locomotion::PHYSICS_DT`).
pub const TIMESTEP_S: f64 = egonav_g1_locomotion::PHYSICS_DT;

/// A shape, centred on its body's origin, upright (its axis along the world's z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box: half extents along its own axes, m.
    Box {
        /// Half extents, m.
        half_extents: [f64; 3],
    },
    /// An upright cylinder.
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Half height, m.
        half_height: f64,
    },
    /// An upright capsule (a person): its cylinder part's half length, and the radius of it and
    /// of its hemispherical ends.
    Capsule {
        /// Radius, m.
        radius: f64,
        /// Half length of the cylinder between the ends, m.
        half_length: f64,
    },
}

/// A solid of the world: a static one of the scene (wall, furniture, glass pane), or a mover
/// the bench moves (a MuJoCo mocap body: a person, a door leaf, a cart), which pushes the robot,
/// is not pushed back and passes through static solids.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldSolid {
    /// Its name in the MuJoCo model, reported with a contact (letters, digits, `_`, `-`, `.`).
    pub name: String,
    /// Its shape.
    pub shape: Shape,
    /// Centre in the world, m (a mover's starting place).
    pub centre: [f64; 3],
    /// Rotation about the vertical, rad.
    pub yaw: f64,
}

/// The robot's MJCF document.
#[derive(Clone, Debug)]
pub struct RobotMjcf {
    xml: String,
    origin: PathBuf,
}

/// The bench's own G1, relative to the repository root: Unitree's 12-DoF model with boxes for
/// meshes (`robots/g1/mjcf.py`).
pub const SHIPPED_ROBOT: &str = "robots/g1/g1_12dof.xml";
const SHIPPED_ROBOT_XML: &str = include_str!("../../../robots/g1/g1_12dof.xml");

impl RobotMjcf {
    /// Reads an MJCF file. Its mesh and include paths resolve as MuJoCo resolves those of an
    /// in-memory document: make them absolute.
    pub fn load(path: &Path) -> Result<Self, MujocoError> {
        let xml = std::fs::read_to_string(path)
            .map_err(|source| MujocoError::Read { path: path.to_path_buf(), source })?;
        Self::from_xml(xml, path)
    }

    /// The bench's G1 (`robots/g1/g1_12dof.xml`, built into the binary).
    pub fn shipped() -> Result<Self, MujocoError> {
        Self::from_xml(SHIPPED_ROBOT_XML.to_owned(), Path::new(SHIPPED_ROBOT))
    }

    /// A document already in memory; `origin` names it in errors.
    pub fn from_xml(xml: String, origin: &Path) -> Result<Self, MujocoError> {
        if xml.matches("<worldbody>").count() != 1 || !xml.contains("</worldbody>") {
            return Err(MujocoError::Mjcf {
                path: origin.to_path_buf(),
                reason: "the robot's MJCF needs exactly one <worldbody> element".into(),
            });
        }
        Ok(Self { xml, origin: origin.to_path_buf() })
    }

    /// Where the document came from.
    pub fn origin(&self) -> &Path {
        &self.origin
    }
}

/// Everything the world holds besides the robot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldSpec {
    /// Static solids.
    pub statics: Vec<WorldSolid>,
    /// Movers, in the order [`crate::MujocoG1::set_mover`] indexes them.
    pub movers: Vec<WorldSolid>,
}

/// The name of the floor's geom.
pub const FLOOR: &str = "floor";

fn check_name(name: &str, what: &str, origin: &Path) -> Result<(), MujocoError> {
    let ok = !name.is_empty()
        && name != FLOOR
        && name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(MujocoError::Mjcf {
            path: origin.to_path_buf(),
            reason: format!("{what} name {name:?}: use letters, digits, '_', '-' or '.', and not {FLOOR:?}"),
        })
    }
}

/// The solid's `<geom>` element, after checking its name and numbers.
fn geom(solid: &WorldSolid, what: &str, origin: &Path) -> Result<String, MujocoError> {
    check_name(&solid.name, what, origin)?;
    let (kind, size) = match solid.shape {
        Shape::Box { half_extents: [x, y, z] } => ("box", vec![x, y, z]),
        Shape::Cylinder { radius, half_height } => ("cylinder", vec![radius, half_height]),
        Shape::Capsule { radius, half_length } => ("capsule", vec![radius, half_length]),
    };
    let numbers = size.iter().chain(&solid.centre).chain([&solid.yaw]);
    if numbers.clone().any(|v| !v.is_finite()) || size.iter().any(|&v| v <= 0.0) {
        return Err(MujocoError::Mjcf {
            path: origin.to_path_buf(),
            reason: format!(
                "{what} {:?}: sizes must be positive and every value finite, got {:?} at {:?} yaw {}",
                solid.name, solid.shape, solid.centre, solid.yaw
            ),
        });
    }
    let size = size.iter().map(f64::to_string).collect::<Vec<_>>().join(" ");
    Ok(format!("<geom name=\"{}\" type=\"{kind}\" size=\"{size}\"/>", solid.name))
}

fn body(solid: &WorldSolid, geom: &str, mocap: bool) -> String {
    let [x, y, z] = solid.centre;
    // MJCF's `quat` rather than `euler`: right whatever the file's angle unit.
    let [qw, qx, qy, qz] = yaw_quat(solid.yaw);
    let mocap = if mocap { " mocap=\"true\"" } else { "" };
    format!(
        "    <body name=\"{}\"{mocap} pos=\"{x} {y} {z}\" quat=\"{qw} {qx} {qy} {qz}\">{geom}</body>\n",
        solid.name
    )
}

/// A rotation about the vertical as a unit quaternion (w, x, y, z), MuJoCo's order.
pub(crate) fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

/// The whole world as one MJCF document: the robot's, with the physics step, the floor, the
/// static solids (each in a static body of its own, which MuJoCo collides faster than geoms of
/// the world body) and the movers (mocap bodies) added to its world body.
pub fn world_mjcf(robot: &RobotMjcf, world: &WorldSpec) -> Result<String, MujocoError> {
    let origin = robot.origin();
    let mut bodies = String::new();
    let _ = writeln!(
        bodies,
        "    <geom name=\"{FLOOR}\" type=\"plane\" size=\"0 0 0.05\" rgba=\"0.5 0.5 0.5 1\"/>"
    );
    for solid in &world.statics {
        bodies.push_str(&body(solid, &geom(solid, "static solid", origin)?, false));
    }
    for solid in &world.movers {
        bodies.push_str(&body(solid, &geom(solid, "mover", origin)?, true));
    }
    let option = format!("  <option timestep=\"{TIMESTEP_S}\"/>\n");
    let xml = robot.xml.replacen("<worldbody>", &format!("<worldbody>\n{bodies}"), 1);
    // The option goes right after the root element's opening tag.
    let root = xml.find("<mujoco").and_then(|at| xml[at..].find('>').map(|end| at + end + 1));
    let Some(root_end) = root else {
        return Err(MujocoError::Mjcf {
            path: origin.to_path_buf(),
            reason: "no <mujoco> root element".into(),
        });
    };
    Ok(format!("{}\n{option}{}", &xml[..root_end], &xml[root_end..]))
}
