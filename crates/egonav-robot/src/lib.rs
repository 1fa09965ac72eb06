//! `egonav-robot`: the robot's description, shared by the robot path (`egonav drive`) and the
//! bench world: a URDF loader on `urdf-rs` that reads both our simplified `robots/g1` model and
//! Unitree's official files (with their STL meshes), forward kinematics, the sensor rig
//! (`robots/g1/rig.toml`: where the camera sits and what it sees), and a procedural gait for the
//! legs.
//!
//! Invariant: depends on `egonav-core` only among our crates, and on no physics engine (no rapier,
//! no parry): the robot build takes its camera mount from here without pulling in the simulator.

#![forbid(unsafe_code)]

mod error;
mod gait;
mod rig;
mod stl;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use egonav_core::math::{Isometry3, Real, Translation3, UnitQuaternion, Vector3};

pub use self::error::{Result, RobotModelError};
pub use self::gait::{GaitPhase, gait_joint_positions};
pub use self::rig::{CameraSection, G1_RIG_TEXT, RigFile, RigMount, SensorRig};
pub use self::stl::{StlMesh, parse_stl, read_stl};

/// The kind of a joint, as URDF names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis within limits.
    Revolute,
    /// Unlimited rotation about the axis.
    Continuous,
    /// Translation along the axis.
    Prismatic,
    /// No motion.
    Fixed,
    /// Any other URDF type (floating, planar, spherical): treated as fixed by the kinematics.
    Other,
}

impl JointKind {
    /// The URDF spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::Revolute => "revolute",
            Self::Continuous => "continuous",
            Self::Prismatic => "prismatic",
            Self::Fixed => "fixed",
            Self::Other => "other",
        }
    }
}

/// A geometric shape of a link (visual or collision), in the link frame.
#[derive(Clone, Debug, PartialEq)]
pub enum LinkShape {
    /// A box with full side lengths.
    Box {
        /// Full sizes along x, y, z.
        size: Vector3,
    },
    /// A cylinder along the local z axis.
    Cylinder {
        /// Radius.
        radius: Real,
        /// Full length.
        length: Real,
    },
    /// A sphere.
    Sphere {
        /// Radius.
        radius: Real,
    },
    /// A capsule along the local z axis.
    Capsule {
        /// Radius.
        radius: Real,
        /// Length of the cylindrical part.
        length: Real,
    },
    /// A mesh file, resolved against the URDF's folder.
    Mesh {
        /// Resolved path.
        path: PathBuf,
        /// Scale per axis.
        scale: Vector3,
    },
}

/// A shape placed in its link.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedShape {
    /// Shape pose in the link frame.
    pub link_from_shape: Isometry3,
    /// The shape.
    pub shape: LinkShape,
}

/// One link.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// URDF name.
    pub name: String,
    /// Mass in kg (0 for frame-only links without `<inertial>`).
    pub mass: f64,
    /// Visual shapes.
    pub visuals: Vec<PlacedShape>,
    /// Collision shapes.
    pub collisions: Vec<PlacedShape>,
}

/// One joint between two links.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// Kind.
    pub kind: JointKind,
    /// Index of the parent link.
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// Joint frame in the parent link frame (URDF `<origin>`, identity when absent).
    pub parent_from_joint: Isometry3,
    /// Unit axis in the joint frame (x when absent, as URDF says).
    pub axis: Vector3,
    /// Lower limit (rad or m).
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
    /// Velocity limit.
    pub velocity: f64,
    /// Effort limit.
    pub effort: f64,
}

/// A loaded kinematic tree.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    /// Robot name.
    pub name: String,
    /// Links, in file order.
    pub links: Vec<Link>,
    /// Joints, in file order.
    pub joints: Vec<Joint>,
    /// Index of the root link (the one that is no joint's child).
    pub root: usize,
    /// Joint indices in an order where every parent link is posed before its children.
    order: Vec<usize>,
    source: PathBuf,
}

/// Joint positions by joint name (rad for revolute joints); missing joints are at zero.
pub type JointPositions = BTreeMap<String, Real>;

fn iso_from_urdf(pose: &urdf_rs::Pose) -> Isometry3 {
    let [x, y, z] = pose.xyz.0;
    let [r, p, yw] = pose.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x as Real, y as Real, z as Real),
        UnitQuaternion::from_euler_angles(r as Real, p as Real, yw as Real),
    )
}

fn shape_from_urdf(geometry: &urdf_rs::Geometry, base: &Path) -> LinkShape {
    match geometry {
        urdf_rs::Geometry::Box { size } => {
            LinkShape::Box { size: Vector3::new(size.0[0] as Real, size.0[1] as Real, size.0[2] as Real) }
        }
        urdf_rs::Geometry::Cylinder { radius, length } => {
            LinkShape::Cylinder { radius: *radius as Real, length: *length as Real }
        }
        urdf_rs::Geometry::Capsule { radius, length } => {
            LinkShape::Capsule { radius: *radius as Real, length: *length as Real }
        }
        urdf_rs::Geometry::Sphere { radius } => LinkShape::Sphere { radius: *radius as Real },
        urdf_rs::Geometry::Mesh { filename, scale } => {
            // `package://pkg/rel` and `file://abs` are resolved as paths relative to the URDF.
            let rel = filename
                .strip_prefix("file://")
                .or_else(|| {
                    filename.strip_prefix("package://").and_then(|s| s.split_once('/').map(|(_, r)| r))
                })
                .unwrap_or(filename);
            let scale = scale.as_ref().map_or(Vector3::new(1.0, 1.0, 1.0), |s| {
                Vector3::new(s.0[0] as Real, s.0[1] as Real, s.0[2] as Real)
            });
            LinkShape::Mesh { path: base.join(rel), scale }
        }
    }
}

impl RobotModel {
    /// Loads a URDF file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| RobotModelError::Io { path: path.to_owned(), source })?;
        Self::from_urdf_str(&text, path)
    }

    /// Parses URDF text; `path` names the file in errors and is the base for mesh paths.
    ///
    /// Handles what Unitree's files contain: non-URDF elements (`<mujoco>`), unknown attributes,
    /// materials referenced by name, links without `<inertial>`, joints without `<origin>`, fixed
    /// joints without `<axis>`, and no floating base joint.
    pub fn from_urdf_str(text: &str, path: &Path) -> Result<Self> {
        let urdf = urdf_rs::read_from_string(text)
            .map_err(|e| RobotModelError::Urdf { path: path.to_owned(), message: e.to_string() })?;
        let base = path.parent().unwrap_or(Path::new(".")).to_owned();
        let robot_err = |message: String| RobotModelError::Robot { path: path.to_owned(), message };
        let links: Vec<Link> = urdf
            .links
            .iter()
            .map(|l| Link {
                name: l.name.clone(),
                mass: l.inertial.mass.value,
                visuals: l
                    .visual
                    .iter()
                    .map(|v| PlacedShape {
                        link_from_shape: iso_from_urdf(&v.origin),
                        shape: shape_from_urdf(&v.geometry, &base),
                    })
                    .collect(),
                collisions: l
                    .collision
                    .iter()
                    .map(|c| PlacedShape {
                        link_from_shape: iso_from_urdf(&c.origin),
                        shape: shape_from_urdf(&c.geometry, &base),
                    })
                    .collect(),
            })
            .collect();
        let index: BTreeMap<&str, usize> =
            links.iter().enumerate().map(|(i, l)| (l.name.as_str(), i)).collect();
        if index.len() != links.len() {
            return Err(robot_err("duplicate link names".into()));
        }
        let mut joints = Vec::with_capacity(urdf.joints.len());
        for j in &urdf.joints {
            let find = |name: &str| {
                index
                    .get(name)
                    .copied()
                    .ok_or_else(|| robot_err(format!("joint {} names unknown link {name:?}", j.name)))
            };
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                _ => JointKind::Other,
            };
            let [ax, ay, az] = j.axis.xyz.0;
            let axis = Vector3::new(ax as Real, ay as Real, az as Real)
                .try_normalize(1e-9)
                .unwrap_or_else(Vector3::x);
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                parent: find(&j.parent.link)?,
                child: find(&j.child.link)?,
                parent_from_joint: iso_from_urdf(&j.origin),
                axis,
                lower: j.limit.lower,
                upper: j.limit.upper,
                velocity: j.limit.velocity,
                effort: j.limit.effort,
            });
        }
        let mut is_child = vec![false; links.len()];
        for j in &joints {
            if is_child[j.child] {
                return Err(robot_err(format!("link {} has two parents", links[j.child].name)));
            }
            is_child[j.child] = true;
        }
        let roots: Vec<usize> = (0..links.len()).filter(|i| !is_child[*i]).collect();
        let [root] = roots[..] else {
            return Err(robot_err(format!("expected one root link, found {}", roots.len())));
        };
        // Breadth-first order from the root.
        let mut order = Vec::with_capacity(joints.len());
        let mut frontier = vec![root];
        while let Some(link) = frontier.pop() {
            for (ji, j) in joints.iter().enumerate() {
                if j.parent == link {
                    order.push(ji);
                    frontier.push(j.child);
                }
            }
        }
        if order.len() != joints.len() {
            return Err(robot_err("the joints do not form a tree".into()));
        }
        Ok(Self { name: urdf.name, links, joints, root, order, source: path.to_owned() })
    }

    /// The file this model was read from.
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// Index of the link with this name.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Sum of link masses, kg.
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum()
    }

    /// Joints that move by rotation within limits.
    pub fn revolute_joints(&self) -> impl Iterator<Item = &Joint> {
        self.joints.iter().filter(|j| j.kind == JointKind::Revolute)
    }

    /// Forward kinematics: `root_from_link` for every link (indexed like [`Self::links`]).
    /// Joint positions are clamped to the joint limits of revolute and prismatic joints.
    pub fn forward_kinematics(&self, q: &JointPositions) -> Vec<Isometry3> {
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        for &ji in &self.order {
            let j = &self.joints[ji];
            let value = q.get(&j.name).copied().unwrap_or(0.0);
            let motion = match j.kind {
                JointKind::Revolute => {
                    let v = value.clamp(j.lower as Real, j.upper as Real);
                    Isometry3::rotation(j.axis * v)
                }
                JointKind::Continuous => Isometry3::rotation(j.axis * value),
                JointKind::Prismatic => {
                    let v = value.clamp(j.lower as Real, j.upper as Real);
                    Isometry3::translation(j.axis.x * v, j.axis.y * v, j.axis.z * v)
                }
                JointKind::Fixed | JointKind::Other => Isometry3::identity(),
            };
            poses[j.child] = poses[j.parent] * j.parent_from_joint * motion;
        }
        poses
    }

    /// `root_from_link` of one link by name.
    pub fn link_pose(&self, q: &JointPositions, link: &str) -> Option<Isometry3> {
        let i = self.link_index(link)?;
        self.forward_kinematics(q).get(i).copied()
    }

    /// Loads every mesh the model references (visual and collision), once per file, in path order.
    pub fn load_meshes(&self) -> Result<BTreeMap<PathBuf, StlMesh>> {
        let mut out = BTreeMap::new();
        for link in &self.links {
            for placed in link.visuals.iter().chain(&link.collisions) {
                if let LinkShape::Mesh { path, .. } = &placed.shape
                    && !out.contains_key(path)
                {
                    let mesh = read_stl(&resolve_case(path))?;
                    out.insert(path.clone(), mesh);
                }
            }
        }
        Ok(out)
    }
}

/// Returns `path` if it exists, else a sibling whose name matches ignoring case (`.STL` vs `.stl`).
fn resolve_case(path: &Path) -> PathBuf {
    if path.exists() {
        return path.to_owned();
    }
    let (Some(dir), Some(name)) = (path.parent(), path.file_name().and_then(|n| n.to_str())) else {
        return path.to_owned();
    };
    let found = std::fs::read_dir(dir).ok().and_then(|entries| {
        entries
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.eq_ignore_ascii_case(name)))
            .min()
    });
    found.unwrap_or_else(|| path.to_owned())
}

/// Repository-relative folder of our G1 model.
pub const G1_DIR: &str = "robots/g1";
/// Our simplified G1 URDF, relative to the repository root.
pub const G1_URDF: &str = "robots/g1/g1_29dof.urdf";
/// The rig file, relative to the repository root.
pub const G1_RIG: &str = "robots/g1/rig.toml";

/// Our G1 URDF, compiled in so the bench does not depend on the working directory.
pub const G1_URDF_TEXT: &str = include_str!("../../../robots/g1/g1_29dof.urdf");

impl RobotModel {
    /// Our simplified G1 (`robots/g1/g1_29dof.urdf`).
    pub fn g1() -> Result<Self> {
        Self::from_urdf_str(G1_URDF_TEXT, Path::new(G1_URDF))
    }
}
