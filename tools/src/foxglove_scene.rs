//! The robot in Foxglove's 3D panel: the logger's Foxglove channels beside the JSON streams of
//! [`crate::log_schema`] (docs/logs.md).
//!
//! * `/robot_description` (`std_msgs/String`, JSON): the model's URDF, once at the start; the 3D
//!   panel draws it (primitive geometry, as the model has it) on the link frames below;
//! * `/tf/ground_truth` (`foxglove.FrameTransforms`): every link of the simulated robot, from the
//!   simulation's true base pose and joint positions, under the root frame `world`;
//! * `/tf/estimate`: every link as the rt-loop sees it (its floating-base estimate and the joint
//!   positions of the sensor frame it used), named `estimate/<link>` under the root frame
//!   `estimate` (the initial-stance frame the estimate lives in); one transform `world` ->
//!   `estimate` (identity: the simulation places the robot so that the two coincide at the
//!   start) lets the two robots be shown together, the difference being the estimate's drift;
//! * `/scene` (`foxglove.SceneUpdate`, once): the stairs and boxes of the scene and the planned
//!   footsteps;
//! * `/markers` (`foxglove.SceneUpdate`, every cycle): the ZMP, DCM and CoM (measured solid,
//!   desired or reference translucent and smaller), the true CoM, the support polygon and the
//!   measured contact forces as arrows.
//!
//! The Foxglove messages are the SDK's types (`foxglove::messages`), protobuf-encoded, with the
//! SDK's schemas: nothing here is written by hand but the values.

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose, Quaternion,
    SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::Encode;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2};
use robot_model::convex_polygon::ConvexPolygon;
use robot_model::footstep_plan::{Foot, Plan};
use robot_model::scenario::{Scenario, Scene};
use robot_model::{kinematics, stance, Data, Model, RobotConfig};
use shm_types::{GroundTruth, Telemetry, LEFT, RIGHT};

/// Topic of the robot description.
pub const DESCRIPTION_TOPIC: &str = "/robot_description";
/// Topic of the simulated robot's link frames.
pub const TF_TRUTH_TOPIC: &str = "/tf/ground_truth";
/// Topic of the estimated robot's link frames.
pub const TF_ESTIMATE_TOPIC: &str = "/tf/estimate";
/// Topic of the static scene (stairs, boxes, planned footsteps).
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the per-cycle markers.
pub const MARKERS_TOPIC: &str = "/markers";
/// Root frame of the simulation (the world).
pub const WORLD_FRAME: &str = "world";
/// Root frame of the estimate.
pub const ESTIMATE_FRAME: &str = "estimate";
/// Prefix of the estimated robot's link frames.
pub const ESTIMATE_PREFIX: &str = "estimate/";
/// Schema name of the robot description (what the 3D panel's URDF layer subscribes to).
pub const DESCRIPTION_SCHEMA: &str = "std_msgs/String";

/// Length of a contact-force arrow per newton [m/N].
pub const FORCE_ARROW_M_PER_N: f64 = 0.0005;

/// What a Foxglove channel is declared with: schema name, schema encoding, schema data and
/// message encoding.
#[derive(Debug, Clone)]
pub struct ChannelSchema {
    /// Schema name (`foxglove.FrameTransforms`, ...).
    pub name: String,
    /// Schema encoding (`protobuf`, `jsonschema`).
    pub encoding: String,
    /// Schema data.
    pub data: Vec<u8>,
    /// Message encoding (`protobuf`, `json`).
    pub message_encoding: String,
}

/// The schema of an SDK message type.
pub fn schema_of<T: Encode>() -> ChannelSchema {
    let schema = T::get_schema().expect("the SDK's message types have schemas");
    ChannelSchema {
        name: schema.name,
        encoding: schema.encoding,
        data: schema.data.into_owned(),
        message_encoding: T::get_message_encoding(),
    }
}

/// The robot description's schema (`std_msgs/String` as JSON).
pub fn description_schema() -> ChannelSchema {
    let data = serde_json::json!({
        "title": DESCRIPTION_SCHEMA,
        "type": "object",
        "properties": {"data": {"type": "string"}},
    });
    ChannelSchema {
        name: DESCRIPTION_SCHEMA.to_string(),
        encoding: "jsonschema".to_string(),
        data: serde_json::to_vec(&data).expect("a JSON value serialises"),
        message_encoding: "json".to_string(),
    }
}

/// Encodes an SDK message.
pub fn encode<T: Encode>(message: &T) -> Vec<u8> {
    let mut buf = Vec::with_capacity(message.encoded_len().unwrap_or(256));
    // Encoding into a growable buffer cannot run out of space.
    message.encode(&mut buf).expect("a Vec grows as needed");
    buf
}

fn p_finite(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

fn timestamp(stamp_ns: u64) -> Timestamp {
    Timestamp::new((stamp_ns / 1_000_000_000) as u32, (stamp_ns % 1_000_000_000) as u32)
}

fn vector(v: &nalgebra::Vector3<f64>) -> Vector3 {
    Vector3 { x: v.x, y: v.y, z: v.z }
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

/// The pose of a Foxglove translation and rotation (absent ones: zero, identity).
pub fn isometry(t: &Option<Vector3>, q: &Option<Quaternion>) -> Isometry3<f64> {
    let t = t.unwrap_or_default();
    let q = q.unwrap_or(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 });
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

fn pose(p: &Isometry3<f64>) -> Pose {
    Pose { position: Some(vector(&p.translation.vector)), orientation: Some(quaternion(&p.rotation)) }
}

fn at(p: [f64; 3]) -> Pose {
    pose(&Isometry3::translation(p[0], p[1], p[2]))
}

/// Colour from RGB bytes and opacity.
fn rgba(rgb: u32, a: f64) -> Color {
    let c = |shift: u32| f64::from((rgb >> shift) & 0xff) / 255.0;
    Color { r: c(16), g: c(8), b: c(0), a }
}

const LEFT_COLOR: u32 = 0x1f77b4;
const RIGHT_COLOR: u32 = 0xd62728;
const ZMP_COLOR: u32 = 0xe6550d;
const DCM_COLOR: u32 = 0x3182bd;
const COM_COLOR: u32 = 0x31a354;
const TRUTH_COLOR: u32 = 0x222222;
const SCENE_COLOR: u32 = 0x9e9e9e;
const SUPPORT_COLOR: u32 = 0x756bb1;
const FORCE_COLOR: u32 = 0xfdae6b;

fn sphere(p: [f64; 3], diameter: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(at(p)),
        size: Some(Vector3 { x: diameter, y: diameter, z: diameter }),
        color: Some(color),
    }
}

fn entity(stamp_ns: u64, frame: &str, id: &str) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: frame.to_string(),
        id: id.to_string(),
        frame_locked: true,
        ..Default::default()
    }
}

fn line_loop(points: &[[f64; 3]], thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: foxglove::messages::line_primitive::Type::LineLoop as i32,
        pose: Some(at([0.0; 3])),
        thickness,
        scale_invariant: false,
        points: points.iter().map(|p| Point3 { x: p[0], y: p[1], z: p[2] }).collect(),
        color: Some(color),
        ..Default::default()
    }
}

/// The robot and scene of one run, and the workspaces to draw them each cycle.
#[derive(Debug, Clone)]
pub struct RobotScene {
    model: Model,
    urdf: String,
    truth: Data,
    estimate: Data,
    sole_x: [f64; 2],
    sole_y: [[f64; 2]; 2],
    force_sensors: [usize; 2],
    estimate_names: Vec<String>,
    scene: Option<Scene>,
    plan: Option<Plan>,
}

impl RobotScene {
    /// The robot, scene and plan of a scenario file.
    pub fn from_scenario(path: &std::path::Path) -> Result<Self, String> {
        let scenario = Scenario::from_file(path).map_err(|e| e.to_string())?;
        let config = scenario.robot_config().map_err(|e| e.to_string())?;
        let model = config.load_model().map_err(|e| e.to_string())?;
        let (urdf, _) = config.model_urdf().map_err(|e| e.to_string())?;
        let plan = scenario.footstep_plan(&config, &model).map_err(|e| e.to_string())?;
        Self::new(model, &config, urdf, scenario.scene.clone(), plan)
    }

    /// The scene of `model` described by `urdf`, with an optional scene and plan.
    pub fn new(
        model: Model,
        config: &RobotConfig,
        urdf: String,
        scene: Option<Scene>,
        plan: Option<Plan>,
    ) -> Result<Self, String> {
        let link = |name: &str| model.link(name).ok_or_else(|| format!("no link {name:?} in the model"));
        let force_sensors = [link(&config.sensors.left_force_sensor)?, link(&config.sensors.right_force_sensor)?];
        let estimate_names = model.links.iter().map(|l| format!("{ESTIMATE_PREFIX}{}", l.name)).collect();
        Ok(Self {
            truth: Data::new(&model),
            estimate: Data::new(&model),
            sole_x: config.feet.sole_x,
            sole_y: [config.feet.left_sole_y, config.feet.right_sole_y],
            force_sensors,
            estimate_names,
            model,
            urdf,
            scene,
            plan,
        })
    }

    /// The robot description message (`std_msgs/String` as JSON).
    pub fn description(&self) -> Vec<u8> {
        serde_json::to_vec(&serde_json::json!({ "data": self.urdf })).expect("a JSON value serialises")
    }

    /// Every link's transform from its parent (the root's from `root`), from the link poses of
    /// `data`, framed by `names`.
    fn transforms(
        model: &Model,
        data: &Data,
        stamp_ns: u64,
        root: &str,
        names: &dyn Fn(usize) -> String,
    ) -> FrameTransforms {
        let stamp = timestamp(stamp_ns);
        let transforms = model
            .links
            .iter()
            .enumerate()
            .map(|(i, link)| {
                let (parent, local) = match link.parent {
                    None => (root.to_string(), data.link_poses[i]),
                    Some(p) => (names(p), data.link_poses[p].inverse() * data.link_poses[i]),
                };
                FrameTransform {
                    timestamp: Some(stamp),
                    parent_frame_id: parent,
                    child_frame_id: names(i),
                    translation: Some(vector(&local.translation.vector)),
                    rotation: Some(quaternion(&local.rotation)),
                }
            })
            .collect();
        FrameTransforms { transforms }
    }

    /// The simulated robot's link frames, from a ground-truth sample; `None` when the sample
    /// has not the model's joints.
    pub fn truth_transforms(&mut self, g: &GroundTruth) -> Option<FrameTransforms> {
        let q = g.joints();
        if q.len() != self.model.joint_count() {
            return None;
        }
        let [w, x, y, z] = g.base_orientation;
        let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let p = g.base_position;
        let base = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation);
        kinematics::forward_kinematics(&self.model, &mut self.truth, &base, q);
        let model = &self.model;
        Some(Self::transforms(model, &self.truth, g.header.stamp_ns, WORLD_FRAME, &|i| model.links[i].name.clone()))
    }

    /// The estimated robot's link frames: the rt-loop's base estimate of `t` and the joint
    /// positions `q` of the sensor frame it used; `None` when `q` has not the model's joints or
    /// the estimate is not a pose.
    pub fn estimate_transforms(&mut self, t: &Telemetry, q: &[f64]) -> Option<FrameTransforms> {
        let [w, x, y, z] = t.base_orientation;
        let quat = nalgebra::Quaternion::new(w, x, y, z);
        let pose_valid = quat.norm().is_finite() && quat.norm() > 0.5 && p_finite(&t.base_position);
        if q.len() != self.model.joint_count() || !pose_valid || q.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let p = t.base_position;
        let base = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), UnitQuaternion::from_quaternion(quat));
        kinematics::forward_kinematics(&self.model, &mut self.estimate, &base, q);
        let names = &self.estimate_names;
        Some(Self::transforms(&self.model, &self.estimate, t.header.stamp_ns, ESTIMATE_FRAME, &|i| names[i].clone()))
    }

    /// The transform that places the estimate's root frame in the world (identity).
    pub fn estimate_root(stamp_ns: u64) -> FrameTransforms {
        FrameTransforms {
            transforms: vec![FrameTransform {
                timestamp: Some(timestamp(stamp_ns)),
                parent_frame_id: WORLD_FRAME.to_string(),
                child_frame_id: ESTIMATE_FRAME.to_string(),
                translation: Some(Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
                rotation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
            }],
        }
    }

    fn sole_outline(&self, foot: usize, pose: &Isometry3<f64>, lift: f64) -> Vec<[f64; 3]> {
        let z = pose.translation.z + lift;
        stance::corners(pose, self.sole_x, self.sole_y[foot]).iter().map(|c| [c.x, c.y, z]).collect()
    }

    /// The static scene: the stairs and boxes, and the planned footsteps.
    pub fn static_scene(&self, stamp_ns: u64) -> SceneUpdate {
        let mut entities = Vec::new();
        if let Some(scene) = &self.scene {
            let mut solids = entity(stamp_ns, WORLD_FRAME, "scene");
            solids.cubes = scene
                .solid_boxes()
                .iter()
                .map(|b| CubePrimitive {
                    pose: Some(pose(&Isometry3::from_parts(
                        Translation3::new(b.center[0], b.center[1], b.center[2]),
                        UnitQuaternion::from_euler_angles(0.0, 0.0, b.yaw),
                    ))),
                    size: Some(Vector3 { x: b.size[0], y: b.size[1], z: b.size[2] }),
                    color: Some(rgba(SCENE_COLOR, 0.6)),
                })
                .collect();
            entities.push(solids);
        }
        if let Some(plan) = &self.plan {
            let mut steps = entity(stamp_ns, WORLD_FRAME, "planned_footsteps");
            steps.lines = plan
                .contacts
                .iter()
                .map(|c| {
                    let foot = if c.foot == Foot::Left { LEFT } else { RIGHT };
                    let color = rgba(if foot == LEFT { LEFT_COLOR } else { RIGHT_COLOR }, 0.9);
                    line_loop(&self.sole_outline(foot, &c.pose(), 0.002), 0.006, color)
                })
                .collect();
            entities.push(steps);
        }
        SceneUpdate { entities, ..Default::default() }
    }

    /// The markers of one cycle, from its telemetry (estimate frame). Uses the link poses of the
    /// last [`RobotScene::estimate_transforms`] for the force sensors' orientation.
    pub fn markers(&self, t: &Telemetry) -> SceneUpdate {
        let stamp = t.header.stamp_ns;
        let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
        let mut points = entity(stamp, ESTIMATE_FRAME, "zmp_dcm_com");
        let measured = [(t.zmp, ZMP_COLOR), (t.dcm, DCM_COLOR), (t.com, COM_COLOR)];
        let desired = [(t.zmp_desired, ZMP_COLOR), (t.dcm_ref, DCM_COLOR), (t.com_ref, COM_COLOR)];
        for (p, c) in measured {
            if finite(&p) {
                points.spheres.push(sphere(p, 0.03, rgba(c, 1.0)));
            }
        }
        for (p, c) in desired {
            if finite(&p) && p != [0.0; 3] {
                points.spheres.push(sphere(p, 0.02, rgba(c, 0.45)));
            }
        }
        let mut entities = vec![points];

        // Support polygon of the soles in contact, at their height.
        let mut corners = Vec::new();
        let mut height = 0.0;
        let mut count = 0.0;
        for f in [LEFT, RIGHT] {
            if t.foot_contact[f] != 0 {
                let p = t.sole_position[f];
                let sole = stance::flat_pose(nalgebra::Vector3::new(p[0], p[1], p[2]), t.sole_yaw[f]);
                corners.extend(stance::corners(&sole, self.sole_x, self.sole_y[f]));
                height += p[2];
                count += 1.0;
            }
        }
        let mut support = entity(stamp, ESTIMATE_FRAME, "support_polygon");
        if count > 0.0 && corners.iter().all(|c: &Vector2<f64>| c.x.is_finite() && c.y.is_finite()) {
            let z = height / count + 0.004;
            let hull = ConvexPolygon::hull(&mut corners);
            let points: Vec<[f64; 3]> = hull.vertices().iter().map(|v| [v.x, v.y, z]).collect();
            support.lines.push(line_loop(&points, 0.008, rgba(SUPPORT_COLOR, 0.9)));
        }
        entities.push(support);

        // Measured contact forces at the sole centres, in the world (sensor frames rotated by the
        // estimate's link poses).
        let mut forces = entity(stamp, ESTIMATE_FRAME, "contact_forces");
        for f in [LEFT, RIGHT] {
            let force = nalgebra::Vector3::from(t.foot_wrench[f].force);
            let world = self.estimate.link_poses[self.force_sensors[f]].rotation * force;
            let length = world.norm() * FORCE_ARROW_M_PER_N;
            if t.foot_contact[f] == 0 || !length.is_finite() || length < 1e-3 {
                continue;
            }
            let direction = UnitQuaternion::rotation_between(&nalgebra::Vector3::x(), &world)
                .unwrap_or_else(|| UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0));
            let p = t.sole_position[f];
            let origin = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), direction);
            forces.arrows.push(ArrowPrimitive {
                pose: Some(pose(&origin)),
                shaft_length: (length - 0.04).max(0.0),
                shaft_diameter: 0.015,
                head_length: 0.04f64.min(length),
                head_diameter: 0.035,
                color: Some(rgba(FORCE_COLOR, 0.9)),
            });
        }
        entities.push(forces);

        SceneUpdate { entities, ..Default::default() }
    }

    /// The simulation's markers of one period: the true CoM (world frame).
    pub fn truth_markers(g: &GroundTruth) -> SceneUpdate {
        let mut com = entity(g.header.stamp_ns, WORLD_FRAME, "com_truth");
        if g.com.iter().all(|v| v.is_finite()) {
            com.spheres.push(sphere(g.com, 0.025, rgba(TRUTH_COLOR, 0.8)));
        }
        SceneUpdate { entities: vec![com], ..Default::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Decode;

    fn scene() -> RobotScene {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let (urdf, _) = config.model_urdf().unwrap();
        RobotScene::new(model, &config, urdf, None, None).unwrap()
    }

    /// The transforms compose back to the forward kinematics: walking each link's chain of
    /// parent transforms from the root gives the link's world pose.
    #[test]
    fn transforms_compose_to_the_link_poses() {
        let mut s = scene();
        let n = s.model.joint_count();
        let mut g = GroundTruth::zeroed();
        g.joint_count = n as u32;
        for (k, q) in g.q[..n].iter_mut().enumerate() {
            *q = 0.05 * ((k as f64) * 0.7).sin();
        }
        g.base_position = [0.3, -0.2, 0.75];
        let r = UnitQuaternion::from_euler_angles(0.05, -0.1, 0.8);
        g.base_orientation = [r.w, r.i, r.j, r.k];
        let tf = s.truth_transforms(&g).unwrap();
        let decoded = FrameTransforms::decode(&encode(&tf)[..]).unwrap();
        assert_eq!(decoded.transforms.len(), s.model.links.len());
        let local = |t: &FrameTransform| {
            assert!(t.translation.is_some() && t.rotation.is_some(), "{}: a full transform", t.child_frame_id);
            isometry(&t.translation, &t.rotation)
        };
        let mut world = std::collections::HashMap::new();
        world.insert(WORLD_FRAME.to_string(), Isometry3::identity());
        for t in &decoded.transforms {
            let parent = world[&t.parent_frame_id];
            world.insert(t.child_frame_id.clone(), parent * local(t));
        }
        for (i, link) in s.model.links.iter().enumerate() {
            let got = world[&link.name];
            let want = s.truth.link_poses[i];
            assert!((got.translation.vector - want.translation.vector).norm() < 1e-9, "{}", link.name);
            assert!(got.rotation.angle_to(&want.rotation) < 1e-9, "{}", link.name);
        }
        // A different joint count is no pose of this model.
        g.joint_count = 3;
        assert!(s.truth_transforms(&g).is_none());
    }

    /// Every link frame the description names has a transform, in both trees.
    #[test]
    fn every_urdf_link_has_a_frame() {
        let mut s = scene();
        let robot = urdf_rs::read_from_string(&s.urdf).unwrap();
        let mut t = Telemetry::zeroed();
        t.base_position = [0.0, 0.0, 0.75];
        let q = vec![0.0; s.model.joint_count()];
        let tf = s.estimate_transforms(&t, &q).unwrap();
        let children: std::collections::HashSet<_> = tf.transforms.iter().map(|t| t.child_frame_id.clone()).collect();
        for link in &robot.links {
            assert!(children.contains(&format!("{ESTIMATE_PREFIX}{}", link.name)), "{}", link.name);
        }
        assert_eq!(tf.transforms[0].parent_frame_id, ESTIMATE_FRAME);
        t.base_orientation = [0.0; 4];
        assert!(s.estimate_transforms(&t, &q).is_none(), "a zero quaternion is no orientation");
    }

    /// Markers: a sphere per measured point, translucent ones for the desired, a support
    /// polygon of the loaded soles (the hull of both soles standing), and an arrow per loaded
    /// foot pointing up with its length proportional to the force.
    #[test]
    fn markers_of_a_standing_cycle() {
        let mut s = scene();
        let mut t = Telemetry::zeroed();
        t.base_position = [0.0, 0.0, 0.75];
        let q = vec![0.0; s.model.joint_count()];
        s.estimate_transforms(&t, &q).unwrap();
        t.zmp = [0.01, 0.0, 0.0];
        t.dcm = [0.02, 0.0, 0.0];
        t.com = [0.0, 0.0, 0.78];
        t.zmp_desired = [0.015, 0.0, 0.0];
        t.foot_contact = [1, 1];
        t.sole_position = [[0.0, 0.09, 0.0], [0.0, -0.09, 0.0]];
        // Force along the sensor's own z: the sensor frames of the zero posture are level.
        t.foot_wrench[0].force = [0.0, 0.0, 300.0];
        t.foot_wrench[1].force = [0.0, 0.0, 400.0];
        let update = s.markers(&t);
        let points = &update.entities[0];
        assert_eq!(points.spheres.len(), 4, "three measured points and one desired (the others are zero)");
        assert!(points.spheres[3].color.unwrap().a < points.spheres[0].color.unwrap().a);
        let support = &update.entities[1].lines[0];
        assert_eq!(support.points.len(), 4);
        let ys: Vec<f64> = support.points.iter().map(|p| p.y).collect();
        let span = ys.iter().cloned().fold(f64::MIN, f64::max) - ys.iter().cloned().fold(f64::MAX, f64::min);
        let [l, r] = [s.sole_y[LEFT], s.sole_y[RIGHT]];
        assert!((span - (0.18 + l[1] - r[0])).abs() < 1e-9, "the hull spans both soles: {span}");
        let arrows = &update.entities[2].arrows;
        assert_eq!(arrows.len(), 2);
        for (foot, (a, f)) in arrows.iter().zip([300.0, 400.0]).enumerate() {
            let length = a.shaft_length + a.head_length;
            assert!((length - f * FORCE_ARROW_M_PER_N).abs() < 1e-9);
            let o = a.pose.unwrap().orientation.unwrap();
            let dir =
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z)) * nalgebra::Vector3::x();
            let sensor = s.estimate.link_poses[s.force_sensors[foot]].rotation * nalgebra::Vector3::z();
            assert!((dir - sensor).norm() < 1e-9, "the arrow points along the force: {dir:?}");
        }
        // A foot out of contact has neither arrow nor share of the polygon.
        t.foot_contact = [1, 0];
        let update = s.markers(&t);
        assert_eq!(update.entities[2].arrows.len(), 1);
        assert_eq!(update.entities[1].lines[0].points.len(), 4);
    }
}
