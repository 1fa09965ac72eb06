//! The MuJoCo world as data: the robot's MJCF, the floor, the scene's static boxes and the
//! kinematic movers (people, doors, carts), assembled into one MJCF document.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::MujocoError;

/// Physics step, s: Unitree's deploy loop's (`egonav_g1_locomotion::PHYSICS_DT`).
pub const TIMESTEP_S: f64 = egonav_g1_locomotion::PHYSICS_DT;

/// A static box of the scene (wall, furniture, glass pane), standing in the world frame.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticBox {
    /// Its name in the MuJoCo model, reported with a contact (letters, digits, `_`, `-`, `.`).
    pub name: String,
    /// Centre, m.
    pub centre: [f64; 3],
    /// Half extents along the box's own axes, m.
    pub half_extents: [f64; 3],
    /// Rotation about the vertical, rad.
    pub yaw: f64,
}

/// The shape of a mover.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MoverShape {
    /// An upright capsule standing on the floor (a person): radius and total height, m.
    Capsule {
        /// Radius, m.
        radius: f64,
        /// Height from the floor to the top, m.
        height: f64,
    },
    /// A box (a door leaf, a cart): half extents, m; its pose's z is the centre's height.
    Box {
        /// Half extents, m.
        half_extents: [f64; 3],
    },
}

/// A kinematic body moved by the bench (a MuJoCo mocap body): it pushes the robot and is not
/// pushed back, and passes through static boxes.
#[derive(Clone, Debug, PartialEq)]
pub struct Mover {
    /// Its name in the MuJoCo model.
    pub name: String,
    /// Its shape.
    pub shape: MoverShape,
    /// Where it starts: x, y, m, and yaw, rad.
    pub start: [f64; 3],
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

impl RobotMjcf {
    /// Reads an MJCF file. Its mesh and include paths resolve as MuJoCo resolves those of an
    /// in-memory document: make them absolute.
    pub fn load(path: &Path) -> Result<Self, MujocoError> {
        let xml = std::fs::read_to_string(path)
            .map_err(|source| MujocoError::Read { path: path.to_path_buf(), source })?;
        Self::from_xml(xml, path)
    }

    /// The bench's G1 (`robots/g1/g1_12dof.xml`, found from this crate's source folder).
    pub fn shipped() -> Result<Self, MujocoError> {
        Self::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(SHIPPED_ROBOT))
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
    /// Static boxes.
    pub boxes: Vec<StaticBox>,
    /// Kinematic movers.
    pub movers: Vec<Mover>,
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

fn check_finite(
    values: &[f64],
    positive: usize,
    what: &str,
    name: &str,
    origin: &Path,
) -> Result<(), MujocoError> {
    let bad = values.iter().any(|v| !v.is_finite()) || values[..positive].iter().any(|&v| v <= 0.0);
    if bad {
        return Err(MujocoError::Mjcf {
            path: origin.to_path_buf(),
            reason: format!("{what} {name:?}: sizes must be positive and every value finite, got {values:?}"),
        });
    }
    Ok(())
}

/// A rotation about the vertical as MJCF's `quat` (w x y z), whatever the file's angle unit.
fn yaw_quat(yaw: f64) -> String {
    format!("{} 0 0 {}", (yaw / 2.0).cos(), (yaw / 2.0).sin())
}

/// The whole world as one MJCF document: the robot's, with the physics step, the floor, the
/// boxes (each in a static body of its own, which MuJoCo collides faster than boxes of the world
/// body) and the movers (mocap bodies) added to its world body.
pub fn world_mjcf(robot: &RobotMjcf, world: &WorldSpec) -> Result<String, MujocoError> {
    let origin = robot.origin();
    let mut bodies = String::new();
    let _ = writeln!(
        bodies,
        "    <geom name=\"{FLOOR}\" type=\"plane\" size=\"0 0 0.05\" rgba=\"0.5 0.5 0.5 1\"/>"
    );
    for b in &world.boxes {
        check_name(&b.name, "box", origin)?;
        let values = [
            b.half_extents[0],
            b.half_extents[1],
            b.half_extents[2],
            b.centre[0],
            b.centre[1],
            b.centre[2],
            b.yaw,
        ];
        check_finite(&values, 3, "box", &b.name, origin)?;
        let [cx, cy, cz] = b.centre;
        let [hx, hy, hz] = b.half_extents;
        let _ = writeln!(
            bodies,
            "    <body name=\"{n}\" pos=\"{cx} {cy} {cz}\" quat=\"{q}\"><geom name=\"{n}\" type=\"box\" size=\"{hx} {hy} {hz}\"/></body>",
            n = b.name,
            q = yaw_quat(b.yaw)
        );
    }
    for m in &world.movers {
        check_name(&m.name, "mover", origin)?;
        let [x, y, yaw] = m.start;
        let geom = match m.shape {
            MoverShape::Capsule { radius, height } => {
                check_finite(&[radius, height - 2.0 * radius, x, y, yaw], 2, "mover", &m.name, origin)?;
                // From the floor to `height`, hemispherical ends included.
                format!(
                    "<geom name=\"{n}\" type=\"capsule\" fromto=\"0 0 {z0} 0 0 {z1}\" size=\"{radius}\"/>",
                    n = m.name,
                    z0 = radius,
                    z1 = height - radius
                )
            }
            MoverShape::Box { half_extents: [hx, hy, hz] } => {
                check_finite(&[hx, hy, hz, x, y, yaw], 3, "mover", &m.name, origin)?;
                format!(
                    "<geom name=\"{n}\" type=\"box\" pos=\"0 0 {hz}\" size=\"{hx} {hy} {hz}\"/>",
                    n = m.name
                )
            }
        };
        let _ = writeln!(
            bodies,
            "    <body name=\"{n}\" mocap=\"true\" pos=\"{x} {y} 0\" quat=\"{q}\">{geom}</body>",
            n = m.name,
            q = yaw_quat(yaw)
        );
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
