//! Generation of the MuJoCo model (MJCF) of the simulated robot and its scene, from the project's
//! robot model, so that the simulation and the controller share one description (docs/design.md §7, §8).
//!
//! * A free joint on the root link, a hinge (or slide) per actuated joint with armature (the
//!   reflected rotor inertia) and damping, and a position servo per joint with its torque limit:
//!   HRP-4's joints are high-gain position-controlled.
//! * Fixed joints become welded bodies; massless frames (soles, sensors, IMU) carry a site.
//! * The robot collides with the scene only, never with itself (contype/conaffinity); the feet's
//!   contact is compliant (solref/solimp) with friction.
//! * The scene: a floor plane, optional stairs (docs/design.md §9 geometry) and extra boxes.
//! * The model error of the scenario (mass scale, CoM offset, servo stiffness and damping) and its
//!   ground (friction, floor tilt) are applied here, to the simulated robot only.

use std::fmt::Write as _;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use robot_model::model::{JointKind, ShapeKind};
use robot_model::scenario::{Scene, SceneKind};
use robot_model::{Model, RobotConfig};

/// Collision bits: the robot collides with the scene, not with itself.
const FOOT_CONTYPE: u32 = 2;
const FOOT_CONAFFINITY: u32 = 1;
const SCENE_CONTYPE: u32 = 1;
const SCENE_CONAFFINITY: u32 = 2;

pub use robot_model::scenario::ModelError;

/// Everything the MJCF is generated from.
#[derive(Debug, Clone)]
pub struct SimSpec<'a> {
    /// The robot model.
    pub model: &'a Model,
    /// Its configuration (feet, sensors, simulation parameters).
    pub config: &'a RobotConfig,
    /// The scene; `None`: flat floor.
    pub scene: Option<&'a Scene>,
    /// Model error.
    pub model_error: ModelError,
    /// Gravity on (off only for tests of free-body dynamics).
    pub gravity: bool,
    /// Floor present.
    pub floor: bool,
}

fn v3(v: &Vector3<f64>) -> String {
    format!("{:.9} {:.9} {:.9}", v.x, v.y, v.z)
}

fn quat(q: &UnitQuaternion<f64>) -> String {
    format!("{:.12} {:.12} {:.12} {:.12}", q.w, q.i, q.j, q.k)
}

fn pose_attrs(p: &Isometry3<f64>) -> String {
    format!("pos=\"{}\" quat=\"{}\"", v3(&p.translation.vector), quat(&p.rotation))
}

/// Name of the MuJoCo site of frame `link`.
pub fn site_name(link: &str) -> String {
    format!("site_{link}")
}

/// Name of the MuJoCo position actuator of joint `joint`.
pub fn actuator_name(joint: &str) -> String {
    format!("servo_{joint}")
}

impl SimSpec<'_> {
    /// Friction coefficient of the ground and the soles: the scene's, else the configuration's.
    pub fn friction(&self) -> f64 {
        self.scene.and_then(|s| s.friction).unwrap_or(self.config.simulation.friction)
    }
}

/// The links whose shapes are the feet: the links of the sole frames, or their parents when the
/// sole frames are massless frames without shapes.
pub fn foot_links(model: &Model, config: &RobotConfig) -> [usize; 2] {
    let foot = |sole: &str| {
        let mut link = model.link(sole).expect("the robot configuration was checked against the model");
        while model.links[link].shapes.is_empty() {
            match model.links[link].parent {
                Some(p) if model.links[link].joint == JointKind::Fixed => link = p,
                _ => break,
            }
        }
        link
    };
    [foot(&config.feet.left_sole), foot(&config.feet.right_sole)]
}

/// The MJCF text of the robot standing with its root at `root_pose`.
pub fn generate(spec: &SimSpec<'_>, root_pose: &Isometry3<f64>) -> String {
    let sim = &spec.config.simulation;
    let model = spec.model;
    let feet = foot_links(model, spec.config);
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); model.links.len()];
    for (i, l) in model.links.iter().enumerate() {
        if let Some(p) = l.parent {
            children[p].push(i);
        }
    }
    let friction = spec.friction();
    let mut xml = String::new();
    let gravity = if spec.gravity { "0 0 -9.81" } else { "0 0 0" };
    let _ = writeln!(xml, "<mujoco model=\"{}\">", model.name);
    let _ = writeln!(xml, "  <compiler angle=\"radian\" autolimits=\"true\" inertiafromgeom=\"false\" boundmass=\"1e-6\" boundinertia=\"1e-9\"/>");
    let _ = writeln!(
        xml,
        "  <option timestep=\"{}\" gravity=\"{gravity}\" integrator=\"implicitfast\" cone=\"{}\" impratio=\"{}\" iterations=\"{}\"/>",
        sim.timestep,
        sim.friction_cone.mjcf_name(),
        sim.impratio,
        sim.solver_iterations
    );
    let _ = writeln!(xml, "  <worldbody>");
    if spec.floor {
        let tilt = floor_rotation(spec.scene);
        let _ = writeln!(
            xml,
            "    <geom name=\"floor\" type=\"plane\" size=\"0 0 1\" quat=\"{}\" contype=\"{SCENE_CONTYPE}\" conaffinity=\"{SCENE_CONAFFINITY}\" friction=\"{friction} 0.005 0.0001\"/>",
            quat(&tilt)
        );
    }
    if let Some(scene) = spec.scene {
        write_scene(&mut xml, scene, friction);
    }
    write_body(&mut xml, spec, &children, &feet, 0, root_pose, 2);
    let _ = writeln!(xml, "  </worldbody>");
    let _ = writeln!(xml, "  <actuator>");
    for joint in &model.joints {
        let (kp, kv) = sim.servo_gains(&joint.name);
        let scale = spec.model_error.servo_stiffness_scale;
        let (kp, kv) = (kp * scale, kv * scale.sqrt() * spec.model_error.servo_damping_scale);
        let effort = if joint.effort.is_finite() { joint.effort } else { sim.default_torque_limit };
        let _ = writeln!(
            xml,
            "    <position name=\"{}\" joint=\"{}\" kp=\"{kp}\" kv=\"{kv}\" forcerange=\"{} {effort}\"/>",
            actuator_name(&joint.name),
            joint.name,
            -effort
        );
    }
    let _ = writeln!(xml, "  </actuator>");
    let imu = site_name(&spec.config.sensors.imu);
    let _ = writeln!(xml, "  <sensor>");
    let _ = writeln!(xml, "    <gyro name=\"imu_gyro\" site=\"{imu}\"/>");
    let _ = writeln!(xml, "    <accelerometer name=\"imu_acc\" site=\"{imu}\"/>");
    let root = &model.links[0].name;
    let _ = writeln!(xml, "    <subtreecom name=\"com\" body=\"{root}\"/>");
    let _ = writeln!(xml, "    <subtreelinvel name=\"com_vel\" body=\"{root}\"/>");
    let _ = writeln!(xml, "  </sensor>");
    let _ = writeln!(xml, "</mujoco>");
    xml
}

/// Rotation of the floor plane about the world origin: the scene's `ground_tilt` (roll, then
/// pitch); identity without a scene.
pub fn floor_rotation(scene: Option<&Scene>) -> UnitQuaternion<f64> {
    let [roll, pitch] = scene.map_or([0.0; 2], |s| s.ground_tilt);
    UnitQuaternion::from_euler_angles(roll, pitch, 0.0)
}

fn write_scene(xml: &mut String, scene: &Scene, friction: f64) {
    let steps = if scene.kind == SceneKind::Stairs { scene.steps as usize } else { 0 };
    for (i, b) in scene.solid_boxes().iter().enumerate() {
        let [x, y, z] = b.center;
        let [hx, hy, hz] = b.size.map(|v| v / 2.0);
        let contact = format!(
            "contype=\"{SCENE_CONTYPE}\" conaffinity=\"{SCENE_CONAFFINITY}\" friction=\"{friction} 0.005 0.0001\""
        );
        if i < steps {
            let k = i + 1;
            let _ = writeln!(
                xml,
                "    <geom name=\"step_{k}\" type=\"box\" pos=\"{x:.6} 0 {z:.6}\" size=\"{hx:.6} {hy:.6} {hz:.6}\" {contact}/>"
            );
        } else {
            let q = quat(&UnitQuaternion::from_euler_angles(0.0, 0.0, b.yaw));
            let _ = writeln!(
                xml,
                "    <geom name=\"box_{}\" type=\"box\" pos=\"{x} {y} {z}\" quat=\"{q}\" size=\"{hx} {hy} {hz}\" {contact}/>",
                i - steps
            );
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn write_body(
    xml: &mut String,
    spec: &SimSpec<'_>,
    children: &[Vec<usize>],
    feet: &[usize; 2],
    index: usize,
    pose: &Isometry3<f64>,
    indent: usize,
) {
    let model = spec.model;
    let sim = &spec.config.simulation;
    let link = &model.links[index];
    let pad = " ".repeat(indent * 2);
    let _ = writeln!(xml, "{pad}<body name=\"{}\" {}>", link.name, pose_attrs(pose));
    match link.joint {
        _ if link.parent.is_none() => {
            let _ = writeln!(xml, "{pad}  <freejoint name=\"root\"/>");
        }
        JointKind::Fixed => {}
        JointKind::Revolute { index: j, axis } | JointKind::Prismatic { index: j, axis } => {
            let joint = &model.joints[j];
            let kind = if matches!(link.joint, JointKind::Prismatic { .. }) { "slide" } else { "hinge" };
            let range = if joint.lower.is_finite() && joint.upper.is_finite() {
                format!(" range=\"{} {}\"", joint.lower, joint.upper)
            } else {
                String::new()
            };
            let _ = writeln!(
                xml,
                "{pad}  <joint name=\"{}\" type=\"{kind}\" axis=\"{}\"{range} armature=\"{}\" damping=\"{}\"/>",
                joint.name,
                v3(&axis),
                sim.armature(&joint.name),
                sim.joint_damping
            );
        }
    }
    if link.mass > 0.0 {
        let scale = spec.model_error.mass_scale;
        let mut com = link.com;
        if link.parent.is_none() {
            // Move the root link's CoM so that the whole-body CoM moves by the offset.
            com += Vector3::from(spec.model_error.com_offset) * (model.total_mass / link.mass);
        }
        let i = link.inertia * scale;
        let _ = writeln!(
            xml,
            "{pad}  <inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{} {} {} {} {} {}\"/>",
            v3(&com),
            link.mass * scale,
            i[(0, 0)],
            i[(1, 1)],
            i[(2, 2)],
            i[(0, 1)],
            i[(0, 2)],
            i[(1, 2)]
        );
    } else {
        let _ = writeln!(xml, "{pad}  <site name=\"{}\" size=\"0.005\"/>", site_name(&link.name));
    }
    let is_foot = feet.contains(&index);
    for (k, shape) in link.shapes.iter().enumerate() {
        let (kind, size) = match shape.kind {
            ShapeKind::Box([x, y, z]) => ("box", format!("{} {} {}", x / 2.0, y / 2.0, z / 2.0)),
            ShapeKind::Cylinder { radius, length } => ("cylinder", format!("{radius} {}", length / 2.0)),
            ShapeKind::Capsule { radius, length } => ("capsule", format!("{radius} {}", length / 2.0)),
            ShapeKind::Sphere(r) => ("sphere", format!("{r}")),
        };
        let contact = if is_foot {
            format!(
                "contype=\"{FOOT_CONTYPE}\" conaffinity=\"{FOOT_CONAFFINITY}\" condim=\"3\" friction=\"{} 0.005 0.0001\" solref=\"{} {}\" solimp=\"{} {} {}\"",
                spec.friction(),
                sim.foot_solref[0],
                sim.foot_solref[1],
                sim.foot_solimp[0],
                sim.foot_solimp[1],
                sim.foot_solimp[2]
            )
        } else {
            // The rest of the body collides with the scene (a fallen robot lies on the floor)
            // but not with itself.
            format!("contype=\"{FOOT_CONTYPE}\" conaffinity=\"{FOOT_CONAFFINITY}\" condim=\"3\"")
        };
        let _ = writeln!(
            xml,
            "{pad}  <geom name=\"{}_geom{k}\" type=\"{kind}\" size=\"{size}\" {} {contact} mass=\"0\"/>",
            link.name,
            pose_attrs(&shape.origin)
        );
    }
    for &child in &children[index] {
        write_body(xml, spec, children, feet, child, &model.links[child].joint_origin, indent + 1);
    }
    let _ = writeln!(xml, "{pad}</body>");
}
