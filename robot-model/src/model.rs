//! The immutable kinematic tree of a robot, loaded from URDF.
//!
//! Links are stored in topological order (every parent before its children, index 0 is the root,
//! the floating base). Each link is attached to its parent by one joint; fixed joints carry no
//! degree of freedom. Actuated joints (revolute, continuous, prismatic) are numbered in URDF order:
//! that number is the joint's index in every joint vector of the stack (`q`, commands, messages).
//!
//! Mesh geometry is ignored: only primitive collision shapes are kept, so a model whose mesh
//! files are absent loads (and simulates) all the same.

use std::collections::HashMap;
use std::fmt;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

/// How a link moves relative to its parent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    /// Rigidly attached.
    Fixed,
    /// Rotation about `axis` (unit, in the joint frame) by `q[index]` [rad].
    Revolute {
        /// Actuated-joint index.
        index: usize,
        /// Rotation axis in the joint frame.
        axis: Unit<Vector3<f64>>,
    },
    /// Translation along `axis` (unit, in the joint frame) by `q[index]` [m].
    Prismatic {
        /// Actuated-joint index.
        index: usize,
        /// Translation axis in the joint frame.
        axis: Unit<Vector3<f64>>,
    },
}

impl JointKind {
    /// The actuated-joint index, `None` for a fixed joint.
    pub fn index(&self) -> Option<usize> {
        match self {
            Self::Fixed => None,
            Self::Revolute { index, .. } | Self::Prismatic { index, .. } => Some(*index),
        }
    }
}

/// A primitive collision shape, placed in its link's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ShapeKind {
    /// Box of full extents `[x, y, z]` [m].
    Box([f64; 3]),
    /// Cylinder along z of `radius` and `length` [m].
    Cylinder {
        /// Radius [m].
        radius: f64,
        /// Length [m].
        length: f64,
    },
    /// Capsule along z of `radius` and cylinder `length` [m].
    Capsule {
        /// Radius [m].
        radius: f64,
        /// Length of the cylindrical part [m].
        length: f64,
    },
    /// Sphere of `radius` [m].
    Sphere(f64),
}

/// A collision shape and its placement in the link frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// Geometry.
    pub kind: ShapeKind,
    /// Pose of the shape in the link frame.
    pub origin: Isometry3<f64>,
}

/// One rigid body of the tree.
#[derive(Debug, Clone)]
pub struct Link {
    /// Name as in the URDF.
    pub name: String,
    /// Parent link, `None` for the root.
    pub parent: Option<usize>,
    /// Pose of the joint frame in the parent link frame (the link frame at `q = 0`).
    pub joint_origin: Isometry3<f64>,
    /// Name of the joint that attaches the link to its parent (empty for the root).
    pub joint_name: String,
    /// Joint that attaches the link to its parent.
    pub joint: JointKind,
    /// Mass [kg].
    pub mass: f64,
    /// Centre of mass in the link frame [m].
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, in the link frame [kg m^2].
    pub inertia: Matrix3<f64>,
    /// Primitive collision shapes (meshes are skipped).
    pub shapes: Vec<Shape>,
}

/// An actuated joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Name as in the URDF.
    pub name: String,
    /// The link it moves.
    pub link: usize,
    /// Lower position limit [rad or m].
    pub lower: f64,
    /// Upper position limit [rad or m].
    pub upper: f64,
    /// Velocity limit [rad/s or m/s].
    pub velocity: f64,
    /// Effort limit [N m or N].
    pub effort: f64,
}

/// Errors when loading a model.
#[derive(Debug)]
pub enum ModelError {
    /// The URDF file could not be read or parsed.
    Urdf(String, String),
    /// The URDF has no link.
    Empty(String),
    /// The links do not form one tree (two roots, a loop, or a joint naming an unknown link).
    NotATree(String, String),
    /// A joint type the stack does not support (floating, planar, spherical).
    UnsupportedJoint(String, String),
    /// A number is not finite, a mass is negative, or an axis is zero.
    InvalidValue(String, String),
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Urdf(file, e) => write!(f, "{file}: cannot load URDF: {e}"),
            Self::Empty(file) => write!(f, "{file}: the URDF has no link"),
            Self::NotATree(file, e) => write!(f, "{file}: the links do not form a tree: {e}"),
            Self::UnsupportedJoint(file, j) => {
                write!(f, "{file}: joint {j}: only revolute, continuous, prismatic and fixed joints are supported")
            }
            Self::InvalidValue(file, e) => write!(f, "{file}: {e}"),
        }
    }
}

impl std::error::Error for ModelError {}

/// The kinematic and inertial model of a robot with a floating base.
#[derive(Debug, Clone)]
pub struct Model {
    /// Robot name from the URDF.
    pub name: String,
    /// Links in topological order; `links[0]` is the floating base.
    pub links: Vec<Link>,
    /// Actuated joints; `joints[i]` is driven by `q[i]`.
    pub joints: Vec<Joint>,
    /// Total mass [kg].
    pub total_mass: f64,
    link_index: HashMap<String, usize>,
    joint_index: HashMap<String, usize>,
}

fn pose_to_isometry(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [r, p, yaw] = pose.rpy.0;
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, p, yaw))
}

impl Model {
    /// Loads a URDF file. Meshes are not opened.
    pub fn from_urdf_file(path: &Path) -> Result<Self, ModelError> {
        let label = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Urdf(label.clone(), e.to_string()))?;
        Self::from_urdf_str(&text, &label)
    }

    /// Parses URDF text; `label` names the source in error messages.
    pub fn from_urdf_str(text: &str, label: &str) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Urdf(label.to_string(), e.to_string()))?;
        Self::from_urdf(&robot, label)
    }

    fn from_urdf(robot: &urdf_rs::Robot, label: &str) -> Result<Self, ModelError> {
        let file = || label.to_string();
        if robot.links.is_empty() {
            return Err(ModelError::Empty(file()));
        }
        let urdf_link: HashMap<&str, &urdf_rs::Link> = robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
        let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
        for j in &robot.joints {
            for name in [&j.parent.link, &j.child.link] {
                if !urdf_link.contains_key(name.as_str()) {
                    return Err(ModelError::NotATree(file(), format!("joint {} names unknown link {name}", j.name)));
                }
            }
            if parent_joint.insert(j.child.link.as_str(), j).is_some() {
                return Err(ModelError::NotATree(file(), format!("link {} has two parents", j.child.link)));
            }
        }
        let roots: Vec<&str> =
            robot.links.iter().map(|l| l.name.as_str()).filter(|n| !parent_joint.contains_key(n)).collect();
        if roots.len() != 1 {
            return Err(ModelError::NotATree(file(), format!("expected one root link, found {roots:?}")));
        }
        let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        for j in &robot.joints {
            children.entry(j.parent.link.as_str()).or_default().push(j);
        }

        // Actuated joints keep their URDF order.
        let mut joint_index = HashMap::new();
        for j in &robot.joints {
            match j.joint_type {
                urdf_rs::JointType::Fixed => {}
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous | urdf_rs::JointType::Prismatic => {
                    let next = joint_index.len();
                    joint_index.insert(j.name.clone(), next);
                }
                _ => return Err(ModelError::UnsupportedJoint(file(), j.name.clone())),
            }
        }

        let mut links: Vec<Link> = Vec::with_capacity(robot.links.len());
        let mut joints: Vec<Option<Joint>> = vec![None; joint_index.len()];
        let mut link_index = HashMap::new();
        // Breadth-first from the root gives a topological order.
        let mut queue = std::collections::VecDeque::from([(roots[0], None::<usize>, None::<&urdf_rs::Joint>)]);
        while let Some((name, parent, joint)) = queue.pop_front() {
            let index = links.len();
            if link_index.insert(name.to_string(), index).is_some() {
                return Err(ModelError::NotATree(file(), format!("link {name} reached twice")));
            }
            let ul = urdf_link[name];
            let (joint_origin, kind, joint_name) = match joint {
                None => (Isometry3::identity(), JointKind::Fixed, String::new()),
                Some(j) => {
                    let origin = pose_to_isometry(&j.origin);
                    let kind = match joint_index.get(&j.name) {
                        None => JointKind::Fixed,
                        Some(&qi) => {
                            let axis = Vector3::from(j.axis.xyz.0);
                            let axis = Unit::try_new(axis, 1e-9).ok_or_else(|| {
                                ModelError::InvalidValue(file(), format!("joint {}: zero axis", j.name))
                            })?;
                            let (lower, upper) = if j.joint_type == urdf_rs::JointType::Continuous {
                                (f64::NEG_INFINITY, f64::INFINITY)
                            } else {
                                (j.limit.lower, j.limit.upper)
                            };
                            if lower.is_nan() || upper.is_nan() || lower > upper {
                                return Err(ModelError::InvalidValue(
                                    file(),
                                    format!("joint {}: limits [{lower}, {upper}] are not an interval", j.name),
                                ));
                            }
                            let velocity = if j.limit.velocity > 0.0 { j.limit.velocity } else { f64::INFINITY };
                            let effort = if j.limit.effort > 0.0 { j.limit.effort } else { f64::INFINITY };
                            joints[qi] =
                                Some(Joint { name: j.name.clone(), link: index, lower, upper, velocity, effort });
                            if j.joint_type == urdf_rs::JointType::Prismatic {
                                JointKind::Prismatic { index: qi, axis }
                            } else {
                                JointKind::Revolute { index: qi, axis }
                            }
                        }
                    };
                    (origin, kind, j.name.clone())
                }
            };
            let inertial = &ul.inertial;
            let mass = inertial.mass.value;
            if !(mass.is_finite() && mass >= 0.0) {
                return Err(ModelError::InvalidValue(
                    file(),
                    format!("link {name}: mass {mass} must be finite and >= 0"),
                ));
            }
            let i = &inertial.inertia;
            let rot = pose_to_isometry(&inertial.origin).rotation.to_rotation_matrix();
            let local = Matrix3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
            let inertia = rot.matrix() * local * rot.matrix().transpose();
            let shapes = ul
                .collision
                .iter()
                .filter_map(|c| {
                    let kind = match &c.geometry {
                        urdf_rs::Geometry::Box { size } => ShapeKind::Box(size.0),
                        urdf_rs::Geometry::Cylinder { radius, length } => {
                            ShapeKind::Cylinder { radius: *radius, length: *length }
                        }
                        urdf_rs::Geometry::Capsule { radius, length } => {
                            ShapeKind::Capsule { radius: *radius, length: *length }
                        }
                        urdf_rs::Geometry::Sphere { radius } => ShapeKind::Sphere(*radius),
                        urdf_rs::Geometry::Mesh { .. } => return None,
                    };
                    Some(Shape { kind, origin: pose_to_isometry(&c.origin) })
                })
                .collect();
            links.push(Link {
                name: name.to_string(),
                parent,
                joint_origin,
                joint_name,
                joint: kind,
                mass,
                com: Vector3::from(inertial.origin.xyz.0),
                inertia,
                shapes,
            });
            for j in children.get(name).map(Vec::as_slice).unwrap_or(&[]) {
                queue.push_back((j.child.link.as_str(), Some(index), Some(*j)));
            }
        }
        if links.len() != robot.links.len() {
            return Err(ModelError::NotATree(file(), "some links are not connected to the root".into()));
        }
        let joints: Vec<Joint> = joints.into_iter().map(|j| j.expect("every actuated joint has a link")).collect();
        let joint_index = joints.iter().enumerate().map(|(i, j)| (j.name.clone(), i)).collect();
        let total_mass = links.iter().map(|l| l.mass).sum();
        Ok(Self { name: robot.name.clone(), links, joints, total_mass, link_index, joint_index })
    }

    /// Number of actuated joints.
    pub fn joint_count(&self) -> usize {
        self.joints.len()
    }

    /// Number of velocity coordinates: 6 for the floating base plus one per actuated joint.
    pub fn dof(&self) -> usize {
        6 + self.joints.len()
    }

    /// Index of the link named `name`.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.link_index.get(name).copied()
    }

    /// Actuated-joint index of the joint named `name`.
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joint_index.get(name).copied()
    }

    /// Whether link `ancestor` is `link` or one of its ancestors.
    pub fn is_ancestor(&self, ancestor: usize, mut link: usize) -> bool {
        loop {
            if link == ancestor {
                return true;
            }
            match self.links[link].parent {
                Some(p) => link = p,
                None => return false,
            }
        }
    }

    /// Joint positions clamped into their limits.
    pub fn clamp_to_limits(&self, q: &mut [f64]) {
        for (qi, j) in q.iter_mut().zip(&self.joints) {
            *qi = qi.clamp(j.lower, j.upper);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MESHY: &str = r#"<robot name="meshy">
      <link name="base">
        <inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
        <collision><geometry><mesh filename="package://absent/meshes/base.dae"/></geometry></collision>
        <collision><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.2 0.3"/></geometry></collision>
      </link>
      <link name="arm"/>
      <joint name="shoulder" type="continuous"><parent link="base"/><child link="arm"/><axis xyz="0 0 2"/></joint>
    </robot>"#;

    #[test]
    fn a_model_whose_meshes_are_absent_loads_with_its_primitive_shapes() {
        let model = Model::from_urdf_str(MESHY, "meshy.urdf").unwrap();
        let base = &model.links[model.link("base").unwrap()];
        assert_eq!(base.shapes.len(), 1);
        assert_eq!(base.shapes[0].kind, ShapeKind::Box([0.1, 0.2, 0.3]));
        let j = &model.joints[model.joint("shoulder").unwrap()];
        assert!(j.lower.is_infinite() && j.upper.is_infinite());
        match model.links[j.link].joint {
            JointKind::Revolute { axis, .. } => assert!((axis.norm() - 1.0).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_published_hrp4c_description_loads_without_its_meshes_when_present() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/hrp4c_description/urdf/HRP4Cmain.urdf");
        if !path.exists() {
            eprintln!("skipped: {} is absent (fresh clone)", path.display());
            return;
        }
        let model = Model::from_urdf_file(&path).unwrap();
        assert_eq!(model.joint_count(), 42);
        assert!((model.total_mass - 42.772).abs() < 1e-3);
    }

    #[test]
    fn a_link_with_two_parents_is_refused() {
        let urdf = r#"<robot name="bad"><link name="a"/><link name="b"/><link name="c"/>
          <joint name="j1" type="fixed"><parent link="a"/><child link="c"/></joint>
          <joint name="j2" type="fixed"><parent link="b"/><child link="c"/></joint></robot>"#;
        let err = Model::from_urdf_str(urdf, "bad.urdf").unwrap_err();
        assert!(err.to_string().contains("two parents"), "{err}");
    }
}
