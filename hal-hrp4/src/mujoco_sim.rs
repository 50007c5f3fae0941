//! The loopback backend: a rigid-body simulation of the robot in MuJoCo (docs/design.md §7).
//!
//! Each 5 ms control period runs `0.005 / timestep` physics steps (1 ms by default). Joint
//! commands reach the position servos after the configured servo delay. The ankle force/torque
//! sensors are computed from the contact forces on each foot, expressed at and in the sensor
//! frame; the IMU comes from MuJoCo's gyro, accelerometer and frame-orientation sensors at the IMU
//! site; the encoders are the joint positions and velocities. Pushes of the scenario are applied
//! as external forces at the pushed link's centre of mass.
//!
//! Single-threaded and deterministic: the same scenario gives the same trajectory bit for bit.

use std::collections::VecDeque;
use std::fmt;

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_data::MjData;
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use robot_model::config::CommandInterpolation;
use robot_model::scenario::{Push, Scene, CONTROL_PERIOD_NS};
use robot_model::stance::StandingPosture;
use robot_model::{kinematics, Data, Model, RobotConfig};
use shm_types::{SensorFrame, Wrench, LEFT, MAX_JOINTS, RIGHT};

use crate::backend::{Backend, BackendError, BodyContacts, SimulationProbe};
use crate::command_hold::Segment;
use crate::fault::HalFault;
use crate::mjcf::{self, ModelError, SimSpec};

/// Fall criteria of docs/design.md §9.
const FALL_HEIGHT_RATIO: f64 = 0.6;
const FALL_TILT_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// Height of the soles above the scene at start [m]: they settle onto it in the first steps.
const START_CLEARANCE: f64 = 0.0005;

/// Errors when building the simulation.
#[derive(Debug, Clone, PartialEq)]
pub enum SimError {
    /// MuJoCo refused the generated model (MuJoCo's own error).
    Model(mujoco_rs::error::MjModelError),
    /// An element the backend needs is missing from the compiled model.
    Missing(String),
    /// A pushed link does not exist.
    UnknownLink(String),
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Model(e) => write!(f, "MuJoCo refused the generated model: {e}"),
            Self::Missing(e) => write!(f, "the generated model has no {e}"),
            Self::UnknownLink(l) => write!(f, "push: no link {l:?} in the model"),
        }
    }
}

impl std::error::Error for SimError {}

/// Options of the simulation beyond the robot configuration.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// Midpoint of the sole centres at start, on the support surface [m] (the half-sitting
    /// posture facing x; ignored when `posture` is given).
    pub stance: Vector3<f64>,
    /// The posture standing on a plan's initial stance ([`robot_model::stance::standing_posture`]):
    /// base pose and joint angles; `None`: the half-sitting posture at `stance`.
    pub posture: Option<StandingPosture>,
    /// Scene; `None`: flat floor.
    pub scene: Option<Scene>,
    /// Model error of the simulated robot.
    pub model_error: ModelError,
    /// Pushes.
    pub pushes: Vec<Push>,
    /// Time from which the simulated servos report an alarm [s] (`[faults] servo_alarm_at`): a
    /// hardware fault as the robot's backend reports one; the servos keep working.
    pub servo_alarm_at: Option<f64>,
    /// Gravity (off only for free-body tests).
    pub gravity: bool,
    /// Floor present (absent only for free-body tests).
    pub floor: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            stance: Vector3::zeros(),
            posture: None,
            scene: None,
            model_error: ModelError::default(),
            pushes: Vec::new(),
            servo_alarm_at: None,
            gravity: true,
            floor: true,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct ScheduledPush {
    start_ns: u64,
    end_ns: u64,
    body: usize,
    force: [f64; 3],
}

/// The MuJoCo simulation of the robot.
pub struct MujocoSim {
    data: MjData<Box<MjModel>>,
    joint_qpos: Vec<usize>,
    joint_dof: Vec<usize>,
    actuators: Vec<usize>,
    foot_bodies: [usize; 2],
    ft_sites: [usize; 2],
    /// The sole frames' sites, `[LEFT, RIGHT]` (ground truth of the feet).
    sole_sites: [usize; 2],
    gyro_adr: usize,
    acc_adr: usize,
    com_adr: usize,
    com_vel_adr: usize,
    substeps: u32,
    servo_delay_ns: u64,
    pending: VecDeque<(u64, [f64; MAX_JOINTS])>,
    /// How the servo drivers follow the reference between periods.
    interpolation: CommandInterpolation,
    /// The reference in force over the current period, from its start [ns].
    segment: Option<(u64, Segment)>,
    pushes: Vec<ScheduledPush>,
    nominal_base_height: f64,
    base_reference_height: f64,
    fall_time_ns: Option<u64>,
    body_contacts: BodyContacts,
    /// Time of the scenario's servo alarm [ns], and whether it has been reported.
    servo_alarm: Option<(u64, bool)>,
    time_ns: u64,
    total_mass: f64,
    /// Means over the last period's substeps of each foot's contact wrench (force, moment about
    /// the world origin) and of the gyro and accelerometer: the sensors' anti-aliasing filter.
    period_mean: Option<PeriodMean>,
}

/// Sensor readings averaged over one control period's substeps.
#[derive(Debug, Clone, Copy, Default)]
struct PeriodMean {
    wrench: [(Vector3<f64>, Vector3<f64>); 2],
    gyro: Vector3<f64>,
    acc: Vector3<f64>,
}

impl fmt::Debug for MujocoSim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("MujocoSim").field("time_ns", &self.time_ns).field("substeps", &self.substeps).finish()
    }
}

/// The root pose that puts the soles of `q` on the support at `stance`, upright.
pub fn standing_root_pose(model: &Model, config: &RobotConfig, q: &[f64], stance: &Vector3<f64>) -> Isometry3<f64> {
    let mut data = Data::new(model);
    kinematics::forward_kinematics(model, &mut data, &Isometry3::identity(), q);
    let sole = |name: &str| data.link_poses[model.link(name).expect("checked")].translation.vector;
    let (l, r) = (sole(&config.feet.left_sole), sole(&config.feet.right_sole));
    let mid = (l + r) / 2.0;
    let t = Vector3::new(stance.x - mid.x, stance.y - mid.y, stance.z - l.z.min(r.z) + START_CLEARANCE);
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::identity())
}

impl MujocoSim {
    /// Builds the simulation of `model` with `config` and `options`.
    pub fn new(model: &Model, config: &RobotConfig, options: &SimOptions) -> Result<Self, SimError> {
        let (q0, root_pose, ground) = match &options.posture {
            Some(p) => {
                let lift = Translation3::new(0.0, 0.0, START_CLEARANCE);
                (p.q.clone(), lift * p.base, p.ground)
            }
            None => {
                let q0 = config.half_sitting_posture(model);
                let root_pose = standing_root_pose(model, config, &q0, &options.stance);
                (q0, root_pose, options.stance.z)
            }
        };
        // On a tilted floor the robot starts standing on it: its standing pose turned with the
        // floor about the point of the floor below the base.
        let tilt = mjcf::floor_rotation(options.scene.as_ref());
        let root_pose = if tilt.angle() > 0.0 {
            let normal = tilt * Vector3::z();
            let t = root_pose.translation.vector;
            let below = Vector3::new(t.x, t.y, ground - (normal.x * t.x + normal.y * t.y) / normal.z);
            Translation3::from(below) * tilt * Translation3::from(-Vector3::new(t.x, t.y, ground)) * root_pose
        } else {
            root_pose
        };
        let spec = SimSpec {
            model,
            config,
            scene: options.scene.as_ref(),
            model_error: options.model_error,
            gravity: options.gravity,
            floor: options.floor,
        };
        let xml = mjcf::generate(&spec, &root_pose);
        let mj = MjModel::from_xml_string(&xml).map_err(SimError::Model)?;
        let id = |kind: MjtObjBase, name: &str, what: &str| {
            mj.name_to_id(kind, name).ok_or_else(|| SimError::Missing(format!("{what} {name:?}")))
        };
        let mut joint_qpos = Vec::with_capacity(model.joint_count());
        let mut joint_dof = Vec::with_capacity(model.joint_count());
        let mut actuators = Vec::with_capacity(model.joint_count());
        for j in &model.joints {
            let jid = id(MjtObjBase::mjOBJ_JOINT, &j.name, "joint")?;
            joint_qpos.push(mj.jnt_qposadr()[jid] as usize);
            joint_dof.push(mj.jnt_dofadr()[jid] as usize);
            actuators.push(id(MjtObjBase::mjOBJ_ACTUATOR, &mjcf::actuator_name(&j.name), "actuator")?);
        }
        let feet = mjcf::foot_links(model, config);
        let foot_bodies = [
            id(MjtObjBase::mjOBJ_BODY, &model.links[feet[LEFT]].name, "body")?,
            id(MjtObjBase::mjOBJ_BODY, &model.links[feet[RIGHT]].name, "body")?,
        ];
        let ft_sites = [
            id(MjtObjBase::mjOBJ_SITE, &mjcf::site_name(&config.sensors.left_force_sensor), "site")?,
            id(MjtObjBase::mjOBJ_SITE, &mjcf::site_name(&config.sensors.right_force_sensor), "site")?,
        ];
        let sole_sites = [
            id(MjtObjBase::mjOBJ_SITE, &mjcf::site_name(&config.feet.left_sole), "site")?,
            id(MjtObjBase::mjOBJ_SITE, &mjcf::site_name(&config.feet.right_sole), "site")?,
        ];
        let root_body = id(MjtObjBase::mjOBJ_BODY, &model.links[0].name, "body")?;
        let sensor = |name: &str| -> Result<usize, SimError> {
            Ok(mj.sensor_adr()[id(MjtObjBase::mjOBJ_SENSOR, name, "sensor")?] as usize)
        };
        let (gyro_adr, acc_adr, com_adr, com_vel_adr) =
            (sensor("imu_gyro")?, sensor("imu_acc")?, sensor("com")?, sensor("com_vel")?);
        let mut pushes = Vec::with_capacity(options.pushes.len());
        for p in &options.pushes {
            let link = model.link(&p.link).ok_or_else(|| SimError::UnknownLink(p.link.clone()))?;
            let body = id(MjtObjBase::mjOBJ_BODY, &model.links[link].name, "body")?;
            let start_ns = (p.t * 1e9).round() as u64;
            pushes.push(ScheduledPush {
                start_ns,
                end_ns: start_ns + (p.duration * 1e9).round() as u64,
                body,
                force: p.force,
            });
        }
        let substeps = (0.005 / config.simulation.timestep).round() as u32;
        let mut data = MjData::new(Box::new(mj));
        {
            let qpos = data.qpos_mut();
            let t = root_pose.translation.vector;
            let r = root_pose.rotation;
            qpos[..7].copy_from_slice(&[t.x, t.y, t.z, r.w, r.i, r.j, r.k]);
            for (k, &adr) in joint_qpos.iter().enumerate() {
                qpos[adr] = q0[k];
            }
        }
        {
            let ctrl = data.ctrl_mut();
            for (k, &a) in actuators.iter().enumerate() {
                ctrl[a] = q0[k];
            }
        }
        data.forward();
        let total_mass = data.model().body_subtreemass()[root_body];
        let nominal_base_height = root_pose.translation.vector.z - ground;
        Ok(Self {
            data,
            joint_qpos,
            joint_dof,
            actuators,
            foot_bodies,
            ft_sites,
            sole_sites,
            gyro_adr,
            acc_adr,
            com_adr,
            com_vel_adr,
            substeps,
            servo_delay_ns: (config.simulation.servo_delay * 1e9).round() as u64,
            pending: VecDeque::with_capacity(64),
            interpolation: config.simulation.command_interpolation,
            segment: None,
            pushes,
            nominal_base_height,
            base_reference_height: ground,
            fall_time_ns: None,
            period_mean: None,
            body_contacts: BodyContacts::default(),
            servo_alarm: options.servo_alarm_at.map(|t| ((t * 1e9).round() as u64, false)),
            time_ns: 0,
            total_mass,
        })
    }

    /// Total simulated mass [kg] (with the model error).
    pub fn total_mass(&self) -> f64 {
        self.total_mass
    }

    /// Net contact wrench on foot `f`, in the world frame, about the world origin:
    /// `(force [N], moment [N m])`, and whether the foot touches anything.
    pub fn foot_contact_wrench(&self, f: usize) -> (Vector3<f64>, Vector3<f64>, bool) {
        let model = self.data.model();
        let geom_body = model.geom_bodyid();
        let mut force = Vector3::zeros();
        let mut moment = Vector3::zeros();
        let mut touching = false;
        for (i, c) in self.data.contact().iter().enumerate() {
            let b1 = geom_body[c.geom[0] as usize] as usize;
            let b2 = geom_body[c.geom[1] as usize] as usize;
            let sign = if b2 == self.foot_bodies[f] {
                1.0
            } else if b1 == self.foot_bodies[f] {
                -1.0
            } else {
                continue;
            };
            touching = true;
            let local = self.data.contact_force(i);
            let frame = Matrix3::from_row_slice(&c.frame);
            // Rows of `frame` are the contact axes (normal first) in the world frame; the force
            // returned acts on the second geom.
            let world = frame.transpose() * Vector3::new(local[0], local[1], local[2]) * sign;
            let point = Vector3::from(c.pos);
            force += world;
            moment += point.cross(&world);
        }
        (force, moment, touching)
    }

    fn site_pose(&self, site: usize) -> Isometry3<f64> {
        let p = self.data.site_xpos()[site];
        let m = Matrix3::from_row_slice(&self.data.site_xmat()[site]);
        let rot = UnitQuaternion::from_matrix(&m);
        Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot)
    }

    fn base_pose(&self) -> Isometry3<f64> {
        let q = self.data.qpos();
        Isometry3::from_parts(
            Translation3::new(q[0], q[1], q[2]),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[4], q[5], q[6])),
        )
    }

    fn apply_pushes(&mut self, t_ns: u64) {
        // Clear every pushed body, then add the active pushes (overlapping pushes sum).
        for k in 0..self.pushes.len() {
            let body = self.pushes[k].body;
            self.data.xfrc_applied_mut()[body][..3].fill(0.0);
        }
        for k in 0..self.pushes.len() {
            let p = self.pushes[k];
            if t_ns >= p.start_ns && t_ns < p.end_ns {
                let xfrc = &mut self.data.xfrc_applied_mut()[p.body];
                for (x, f) in xfrc.iter_mut().zip(p.force) {
                    *x += f;
                }
            }
        }
    }

    fn update_fall(&mut self) {
        if self.fall_time_ns.is_some() {
            return;
        }
        let base = self.base_pose();
        let height = base.translation.vector.z - self.base_reference_height;
        let up = base.rotation * Vector3::z();
        let tilt = up.z.clamp(-1.0, 1.0).acos();
        if height < FALL_HEIGHT_RATIO * self.nominal_base_height || tilt > FALL_TILT_RAD {
            self.fall_time_ns = Some(self.time_ns);
        }
    }

    /// Counts the periods in which a link other than the feet touches the scene (world geoms),
    /// up to a fall.
    fn update_body_contacts(&mut self) {
        if self.fall_time_ns.is_some() {
            return;
        }
        let model = self.data.model();
        let geom_body = model.geom_bodyid();
        let touching = self.data.contact().iter().find_map(|c| {
            let (b1, b2) = (geom_body[c.geom[0] as usize] as usize, geom_body[c.geom[1] as usize] as usize);
            // The scene's geoms belong to the world body (0).
            let robot = match (b1, b2) {
                (0, b) | (b, 0) => b,
                _ => return None,
            };
            (robot != 0 && !self.foot_bodies.contains(&robot)).then_some(robot)
        });
        if let Some(body) = touching {
            self.body_contacts.periods += 1;
            if self.body_contacts.first.is_none() {
                let name = model.id_to_name(MjtObjBase::mjOBJ_BODY, body).unwrap_or("?").to_string();
                self.body_contacts.first = Some((self.time_ns, name));
            }
        }
    }

    fn fill_ground_truth(&self, out: &mut shm_types::GroundTruth) {
        let q = self.data.qpos();
        let v = self.data.qvel();
        let s = self.data.sensordata();
        out.base_position = [q[0], q[1], q[2]];
        out.base_orientation = [q[3], q[4], q[5], q[6]];
        out.base_linear_velocity = [v[0], v[1], v[2]];
        // MuJoCo's free-joint angular velocity is in the body frame.
        let w = self.base_pose().rotation * Vector3::new(v[3], v[4], v[5]);
        out.base_angular_velocity = w.into();
        out.com = [s[self.com_adr], s[self.com_adr + 1], s[self.com_adr + 2]];
        out.com_velocity = [s[self.com_vel_adr], s[self.com_vel_adr + 1], s[self.com_vel_adr + 2]];
        for f in [LEFT, RIGHT] {
            out.foot_contact[f] = u32::from(self.foot_contact_wrench(f).2);
            // Position and yaw straight from the site's frame (row-major rotation: the yaw of
            // its x axis), every period, without a rotation matrix to quaternion conversion.
            let site = self.sole_sites[f];
            out.sole_position[f] = self.data.site_xpos()[site];
            let m = self.data.site_xmat()[site];
            out.sole_yaw[f] = m[3].atan2(m[0]);
        }
        out.fell = u32::from(self.fall_time_ns.is_some());
        out.joint_count = self.joint_qpos.len() as u32;
        for (k, &adr) in self.joint_qpos.iter().enumerate() {
            out.q[k] = q[adr];
        }
    }

    /// Linear momentum of the whole robot [kg m/s].
    pub fn linear_momentum(&self) -> Vector3<f64> {
        let s = self.data.sensordata();
        Vector3::new(s[self.com_vel_adr], s[self.com_vel_adr + 1], s[self.com_vel_adr + 2]) * self.total_mass
    }
}

impl Backend for MujocoSim {
    fn joint_count(&self) -> usize {
        self.joint_qpos.len()
    }

    fn read_sensors(&mut self, frame: &mut SensorFrame) {
        let n = self.joint_qpos.len();
        frame.joint_count = n as u32;
        {
            let qpos = self.data.qpos();
            let qvel = self.data.qvel();
            for k in 0..n {
                frame.q[k] = qpos[self.joint_qpos[k]];
                frame.dq[k] = qvel[self.joint_dof[k]];
            }
        }
        for f in [LEFT, RIGHT] {
            let (force, moment) = match &self.period_mean {
                Some(mean) => mean.wrench[f],
                None => {
                    let (force, moment, _) = self.foot_contact_wrench(f);
                    (force, moment)
                }
            };
            let sensor = self.site_pose(self.ft_sites[f]);
            let o = sensor.translation.vector;
            // Moment about the sensor origin, then both in the sensor frame.
            let torque = moment - o.cross(&force);
            let inv = sensor.rotation.inverse();
            frame.foot_wrench[f] = Wrench { force: (inv * force).into(), torque: (inv * torque).into() };
        }
        let s = self.data.sensordata();
        frame.imu.angular_velocity = [s[self.gyro_adr], s[self.gyro_adr + 1], s[self.gyro_adr + 2]];
        frame.imu.linear_acceleration = [s[self.acc_adr], s[self.acc_adr + 1], s[self.acc_adr + 2]];
        if let Some(mean) = &self.period_mean {
            frame.imu.angular_velocity = mean.gyro.into();
            frame.imu.linear_acceleration = mean.acc.into();
        }
        // No attitude sensor, as on hrpsys-based robots: the rt-loop estimates the attitude from
        // the gyro and accelerometer, and the simulation's orientation is only in the ground truth.
        frame.imu.orientation = [0.0; 4];
    }

    fn write_command(&mut self, q: &[f64]) {
        let mut target = [0.0; MAX_JOINTS];
        let n = q.len().min(self.actuators.len());
        target[..n].copy_from_slice(&q[..n]);
        if self.pending.len() == self.pending.capacity() {
            self.pending.pop_front();
        }
        self.pending.push_back((self.time_ns + self.servo_delay_ns, target));
    }

    fn step(&mut self) {
        let dt_ns = CONTROL_PERIOD_NS / u64::from(self.substeps);
        // The force/torque sensors and the IMU report the mean of the period (a real sensor's
        // anti-aliasing filter): the instantaneous value at the period's end aliases the
        // chatter of stiff servos on a stiff contact into a steady error.
        let mut mean = PeriodMean::default();
        let weight = 1.0 / f64::from(self.substeps);
        for _ in 0..self.substeps {
            while let Some(&(apply_ns, target)) = self.pending.front() {
                if apply_ns > self.time_ns {
                    break;
                }
                self.pending.pop_front();
                let n = self.actuators.len();
                let mut in_force = [0.0; MAX_JOINTS];
                let ctrl = self.data.ctrl();
                for (k, &a) in self.actuators.iter().enumerate() {
                    in_force[k] = ctrl[a];
                }
                let previous = self.segment.as_ref().map(|(_, s)| (s, &in_force));
                self.segment = Some((self.time_ns, Segment::new(self.interpolation, previous, &target, n)));
            }
            if let Some((start_ns, segment)) = &self.segment {
                // The reference during this physics step (docs/simulation.md).
                let i = ((self.time_ns - start_ns) / dt_ns) as u32;
                let s = Segment::fraction(self.interpolation, i, self.substeps);
                let ctrl = self.data.ctrl_mut();
                for (k, &a) in self.actuators.iter().enumerate() {
                    ctrl[a] = segment.at(k, s);
                }
            }
            self.apply_pushes(self.time_ns);
            self.data.step();
            self.time_ns += dt_ns;
            // The step's contacts, forces and sensors are those of the state it started from.
            for f in [LEFT, RIGHT] {
                let (force, moment, _) = self.foot_contact_wrench(f);
                mean.wrench[f].0 += force * weight;
                mean.wrench[f].1 += moment * weight;
            }
            let s = self.data.sensordata();
            mean.gyro += Vector3::new(s[self.gyro_adr], s[self.gyro_adr + 1], s[self.gyro_adr + 2]) * weight;
            mean.acc += Vector3::new(s[self.acc_adr], s[self.acc_adr + 1], s[self.acc_adr + 2]) * weight;
        }
        self.period_mean = Some(mean);
        // Sensors, sites and contacts of the state reached.
        self.data.forward();
        self.update_fall();
        self.update_body_contacts();
    }

    fn time_ns(&self) -> u64 {
        self.time_ns
    }

    fn take_fault(&mut self) -> Option<HalFault> {
        match self.servo_alarm.as_mut() {
            Some((at, reported)) if !*reported && self.time_ns >= *at => {
                *reported = true;
                Some(HalFault::ServoAlarmInjected { t: self.time_ns as f64 * 1e-9 })
            }
            _ => None,
        }
    }

    fn hardware_fault(&self) -> bool {
        self.servo_alarm.is_some_and(|(_, reported)| reported)
    }

    fn simulation(&self) -> Option<&dyn SimulationProbe> {
        Some(self)
    }

    fn stop(&mut self) -> Result<(), BackendError> {
        // A simulation holds no hardware: its memory goes with it.
        Ok(())
    }
}

impl SimulationProbe for MujocoSim {
    fn ground_truth(&self, out: &mut shm_types::GroundTruth) {
        self.fill_ground_truth(out);
    }

    fn fall_time_ns(&self) -> Option<u64> {
        self.fall_time_ns
    }

    fn body_contacts(&self) -> &BodyContacts {
        &self.body_contacts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::pendulum::GRAVITY;
    use robot_model::scenario::{SceneBox, SceneKind};

    /// Flat ground with the scenario format's defaults (landing 0.6 m, width 1 m).
    fn flat_scene() -> Scene {
        Scene {
            kind: SceneKind::Flat,
            rise: 0.0,
            tread: 0.0,
            steps: 0,
            start_x: 0.0,
            landing: 0.6,
            width: 1.0,
            boxes: Vec::new(),
            friction: None,
            ground_tilt: [0.0; 2],
        }
    }

    fn robot() -> (Model, RobotConfig) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        (model, config)
    }

    /// Holds the initial posture for `seconds`.
    fn hold(sim: &mut MujocoSim, q: &[f64], seconds: f64) {
        for _ in 0..(seconds / 0.005).round() as usize {
            sim.write_command(q);
            sim.step();
        }
    }

    fn sole_height(sim: &MujocoSim, config: &RobotConfig, f: usize) -> f64 {
        let name = if f == LEFT { &config.feet.left_sole } else { &config.feet.right_sole };
        let site = sim.data.model().name_to_id(MjtObjBase::mjOBJ_SITE, &mjcf::site_name(name)).unwrap();
        sim.data.site_xpos()[site][2]
    }

    #[test]
    fn standing_still_the_force_sensors_carry_the_total_weight() {
        let (model, config) = robot();
        let mut sim = MujocoSim::new(&model, &config, &SimOptions::default()).unwrap();
        let q0 = config.half_sitting_posture(&model);
        hold(&mut sim, &q0, 1.5);
        let mut frame = SensorFrame::zeroed();
        let (mut sum, mut n) = (0.0, 0);
        for _ in 0..100 {
            hold(&mut sim, &q0, 0.005);
            sim.read_sensors(&mut frame);
            for f in [LEFT, RIGHT] {
                let sensor = sim.site_pose(sim.ft_sites[f]);
                sum += (sensor.rotation * Vector3::from(frame.foot_wrench[f].force)).z;
            }
            n += 1;
        }
        let weight = sim.total_mass() * GRAVITY;
        let measured = sum / n as f64;
        assert!((measured - weight).abs() < 0.01 * weight, "vertical force {measured} N, weight {weight} N");
        // Massless frames get MuJoCo's bound mass (1e-6 kg each).
        assert!((sim.total_mass() - model.total_mass).abs() < 1e-4, "{} vs {}", sim.total_mass(), model.total_mass);
        // Static sole deflection under full body weight (documented in the README).
        let deflection = -(sole_height(&sim, &config, LEFT) + sole_height(&sim, &config, RIGHT)) / 2.0;
        eprintln!("static sole deflection under the full weight: {:.2} mm", deflection * 1e3);
        assert!(deflection > 0.0 && deflection < 0.005, "deflection {deflection} m");
        assert!(sim.fall_time_ns().is_none());
    }

    #[test]
    fn the_servo_drivers_follow_a_moving_reference_as_their_interpolation_says() {
        // A joint reference moving at a constant rate, one new value per control period: the
        // drivers' reference at the period's end is that value (step, linear ramp) or ahead of
        // it by the motion of the elapsed period (velocity); during the period a linear ramp trails the
        // step, the velocity mode leads it, so the joint lags most with the ramp and least with
        // the velocity mode.
        let (model, mut config) = robot();
        let q0 = config.half_sitting_posture(&model);
        let joint = model.joints.iter().position(|j| j.name == "L_SHOULDER_P").unwrap();
        let rate = 0.002; // rad per period
        let mut end = Vec::new();
        for mode in [CommandInterpolation::Step, CommandInterpolation::Linear, CommandInterpolation::Velocity] {
            config.simulation.command_interpolation = mode;
            config.simulation.servo_delay = 0.0;
            let mut sim = MujocoSim::new(&model, &config, &SimOptions::default()).unwrap();
            hold(&mut sim, &q0, 0.5);
            let mut q = q0.clone();
            for _ in 0..40 {
                q[joint] -= rate;
                sim.write_command(&q);
                sim.step();
            }
            // The reference of the period's last physics step.
            let reference = sim.data.ctrl()[sim.actuators[joint]];
            let last_step = 1.0 - 1.0 / f64::from(sim.substeps);
            let mut frame = SensorFrame::zeroed();
            sim.read_sensors(&mut frame);
            end.push((reference - q[joint], frame.q[joint] - q[joint], last_step));
        }
        let [(step_ref, step_lag, _), (lin_ref, lin_lag, _), (vel_ref, vel_lag, last_step)] = [end[0], end[1], end[2]];
        assert!(step_ref.abs() < 1e-12 && lin_ref.abs() < 1e-12, "on the last reference: {step_ref}, {lin_ref}");
        // Advanced by the motion of the period's elapsed part (the joint moves negative).
        assert!((vel_ref + rate * last_step).abs() < 1e-12, "ahead of the last reference: {vel_ref}");
        // The joint follows a decreasing reference: it is above it, by most with the ramp.
        assert!(
            lin_lag > step_lag && step_lag > vel_lag,
            "lags: linear {lin_lag}, step {step_lag}, velocity {vel_lag}"
        );
    }

    #[test]
    fn the_soles_rotate_about_their_pitch_axis_under_a_quasi_static_moment() {
        // A steady forward force on the waist shifts the CoP forward; the contact's rotational
        // compliance lets the soles pitch by M / k. The figure is documented in the README.
        let (model, config) = robot();
        let push = Push { t: 1.0, force: [20.0, 0.0, 0.0], duration: 2.0, link: "BODY".into() };
        let mut sim =
            MujocoSim::new(&model, &config, &SimOptions { pushes: vec![push], ..Default::default() }).unwrap();
        let q0 = config.half_sitting_posture(&model);
        let sole =
            sim.data.model().name_to_id(MjtObjBase::mjOBJ_SITE, &mjcf::site_name(&config.feet.left_sole)).unwrap();
        let pitch = |sim: &MujocoSim| {
            let m = sim.data.site_xmat()[sole];
            // x axis of the sole frame: its z component is -sin(pitch).
            (-m[6]).asin()
        };
        let moment_y = |sim: &MujocoSim| {
            let (mut m, mut fz) = (0.0, 0.0);
            for f in [LEFT, RIGHT] {
                let (force, moment, _) = sim.foot_contact_wrench(f);
                m += moment.y;
                fz += force.z;
            }
            (m, fz)
        };
        hold(&mut sim, &q0, 0.9);
        let (p0, (m0, _)) = (pitch(&sim), moment_y(&sim));
        hold(&mut sim, &q0, 1.5);
        let (p1, (m1, fz)) = (pitch(&sim), moment_y(&sim));
        let stiffness = (m1 - m0).abs() / (p1 - p0).abs().max(1e-12);
        eprintln!(
            "sole pitch {:.3} mrad under a ground-moment change of {:.1} N m (CoP shift {:.1} mm): rotational stiffness {:.0} N m/rad (both feet)",
            (p1 - p0) * 1e3,
            m1 - m0,
            (m1 - m0).abs() / fz * 1e3,
            stiffness
        );
        assert!(p1 - p0 > 0.0, "the soles pitch forward (toes down) under a forward push");
        assert!(sim.fall_time_ns().is_none());
    }

    #[test]
    fn a_push_of_known_impulse_changes_the_momentum_of_the_free_robot_by_that_impulse() {
        let (model, config) = robot();
        let push = Push { t: 0.05, force: [120.0, -40.0, 30.0], duration: 0.1, link: "BODY".into() };
        let options = SimOptions { gravity: false, floor: false, pushes: vec![push.clone()], ..Default::default() };
        let mut sim = MujocoSim::new(&model, &config, &options).unwrap();
        let q0 = config.half_sitting_posture(&model);
        hold(&mut sim, &q0, 0.04);
        let before = sim.linear_momentum();
        hold(&mut sim, &q0, 0.2);
        let after = sim.linear_momentum();
        let expected = Vector3::from(push.force) * push.duration;
        let change = after - before;
        assert!(
            (change - expected).norm() < 0.02 * expected.norm(),
            "momentum change {change:?}, impulse {expected:?}"
        );
    }

    #[test]
    fn a_foot_placed_on_tread_k_is_in_contact_at_height_k_times_rise() {
        let (model, config) = robot();
        let scene = Scene { kind: SceneKind::Stairs, rise: 0.185, tread: 0.24, steps: 3, start_x: 0.3, ..flat_scene() };
        for k in 1..=3u32 {
            let stance =
                Vector3::new(scene.start_x + (f64::from(k) - 0.5) * scene.tread, 0.0, f64::from(k) * scene.rise);
            let options = SimOptions { scene: Some(scene.clone()), stance, ..Default::default() };
            let mut sim = MujocoSim::new(&model, &config, &options).unwrap();
            let q0 = config.half_sitting_posture(&model);
            hold(&mut sim, &q0, 0.5);
            for f in [LEFT, RIGHT] {
                let (force, _, touching) = sim.foot_contact_wrench(f);
                assert!(touching && force.z > 50.0, "step {k}: foot {f} carries {force:?}");
                let z = sole_height(&sim, &config, f);
                assert!((z - f64::from(k) * scene.rise).abs() < 0.003, "step {k}: sole at {z} m");
            }
            assert!(sim.fall_time_ns().is_none());
        }
    }

    #[test]
    fn a_shin_touching_a_box_is_a_body_contact_and_standing_on_the_soles_is_none() {
        let (model, config) = robot();
        let q0 = config.half_sitting_posture(&model);
        let mut clear = MujocoSim::new(&model, &config, &SimOptions::default()).unwrap();
        hold(&mut clear, &q0, 1.0);
        assert_eq!(clear.body_contacts(), &BodyContacts::default());
        // A box against the front of the left shin (half-sitting: knee at x = 0.10, z = 0.41,
        // ankle at x = -0.02, z = 0.09; the shin's 4.5 cm cylinder reaches x = 0.106 at z = 0.3).
        let obstacle = SceneBox { center: [0.11, 0.0685, 0.30], size: [0.04, 0.04, 0.04], yaw: 0.0 };
        let scene = Scene { boxes: vec![obstacle], ..flat_scene() };
        let mut sim =
            MujocoSim::new(&model, &config, &SimOptions { scene: Some(scene), ..Default::default() }).unwrap();
        hold(&mut sim, &q0, 1.0);
        let contacts = sim.body_contacts();
        assert!(contacts.periods > 0, "{contacts:?}");
        let (t, link) = contacts.first.as_ref().unwrap();
        assert_eq!(link, "L_KNEE_P_LINK");
        assert!(*t < 100_000_000, "from the start: {t} ns");
        assert!(sim.fall_time_ns().is_none());
    }

    #[test]
    fn the_same_commands_give_the_same_trajectory_bit_for_bit() {
        let (model, config) = robot();
        let run = || {
            let push = Push { t: 0.2, force: [0.0, 60.0, 0.0], duration: 0.1, link: "BODY".into() };
            let mut sim =
                MujocoSim::new(&model, &config, &SimOptions { pushes: vec![push], ..Default::default() }).unwrap();
            let q0 = config.half_sitting_posture(&model);
            hold(&mut sim, &q0, 1.0);
            sim.data.qpos().to_vec()
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn on_a_tilted_floor_the_robot_starts_standing_on_it() {
        let (model, config) = robot();
        let pitch = 2f64.to_radians();
        let scene = Scene { ground_tilt: [0.0, pitch], ..flat_scene() };
        let stance = Vector3::new(0.3, 0.0, 0.0);
        let mut sim =
            MujocoSim::new(&model, &config, &SimOptions { scene: Some(scene), stance, ..Default::default() }).unwrap();
        let q0 = config.half_sitting_posture(&model);
        hold(&mut sim, &q0, 0.5);
        for f in [LEFT, RIGHT] {
            let (force, _, touching) = sim.foot_contact_wrench(f);
            assert!(touching && force.norm() > 100.0, "foot {f} carries {force:?}");
            // The plane pitched by `pitch` about y: z = -x tan(pitch).
            let name = if f == LEFT { &config.feet.left_sole } else { &config.feet.right_sole };
            let site = sim.data.model().name_to_id(MjtObjBase::mjOBJ_SITE, &mjcf::site_name(name)).unwrap();
            let p = sim.data.site_xpos()[site];
            assert!((p[2] + p[0] * pitch.tan()).abs() < 0.003, "foot {f} at {p:?}, off the plane");
        }
        let base = sim.base_pose();
        let (_, measured_pitch, _) = base.rotation.euler_angles();
        assert!((measured_pitch - pitch).abs() < 0.01, "base pitch {measured_pitch}");
        assert!(sim.fall_time_ns().is_none());
    }

    #[test]
    fn a_sole_loaded_well_below_its_friction_limit_holds_on_the_ground() {
        // A steady sideways force on the waist, a tenth of what the soles' friction holds: the
        // soles must hold. MuJoCo's soft contact lets them slip slowly unless friction is
        // stiffened (`friction_cone`, `impratio`): with MuJoCo's defaults they move about 6 mm
        // in these 3 s, at a steady rate, and the 30-minute soak crept 0.9 m; with the shipped
        // contact 0.04 mm (docs/simulation.md, "Contacts"). The bound, 0.1 mm in 3 s, would be
        // 6 cm over the soak's 1800 one-second steps.
        let (model, mut config) = robot();
        let q0 = config.half_sitting_posture(&model);
        let weight = model.total_mass * GRAVITY;
        let lateral = 0.1 * config.simulation.friction * weight;
        let creep = |config: &RobotConfig| {
            let push = Push { t: 0.5, force: [0.0, lateral, 0.0], duration: 10.0, link: "BODY".into() };
            let mut sim =
                MujocoSim::new(&model, config, &SimOptions { pushes: vec![push], ..Default::default() }).unwrap();
            hold(&mut sim, &q0, 1.5);
            let at = |sim: &MujocoSim| sim.sole_sites.map(|s| sim.site_pose(s).translation.vector);
            let before = at(&sim);
            hold(&mut sim, &q0, 3.0);
            let after = at(&sim);
            assert!(sim.fall_time_ns().is_none());
            (0..2).map(|f| (after[f] - before[f]).xy().norm()).fold(0.0, f64::max)
        };
        let shipped = creep(&config);
        config.simulation.friction_cone = robot_model::config::FrictionCone::Pyramidal;
        config.simulation.impratio = 1.0;
        let mujoco_defaults = creep(&config);
        eprintln!(
            "sole creep in 3 s under a {lateral:.0} N sideways force: {:.3} mm (shipped), {:.3} mm (MuJoCo's defaults)",
            shipped * 1e3,
            mujoco_defaults * 1e3
        );
        assert!(shipped < 0.1e-3, "the soles crept {shipped} m");
        assert!(
            mujoco_defaults > 20.0 * shipped,
            "MuJoCo's defaults creep {mujoco_defaults} m, the shipped {shipped} m"
        );
    }

    #[test]
    fn stiffer_servos_deflect_less_under_the_same_load() {
        let (model, config) = robot();
        let q0 = config.half_sitting_posture(&model);
        let knee = model.joints.iter().position(|j| j.name == "L_KNEE_P").unwrap();
        let deflection = |scale: f64| {
            let model_error = ModelError { servo_stiffness_scale: scale, ..Default::default() };
            let mut sim = MujocoSim::new(&model, &config, &SimOptions { model_error, ..Default::default() }).unwrap();
            hold(&mut sim, &q0, 1.0);
            (sim.data.qpos()[sim.joint_qpos[knee]] - q0[knee]).abs()
        };
        let (soft, stiff) = (deflection(1.0), deflection(10.0));
        assert!(soft > 1e-4, "the knee carries load: {soft} rad");
        let ratio = soft / stiff;
        assert!((7.0..13.0).contains(&ratio), "deflection {soft} vs {stiff}: ratio {ratio}");
    }

    #[test]
    fn the_force_sensors_report_the_periods_mean_contact_force() {
        // Over one period the robot's momentum changes by the impulse of gravity, the push and the
        // contact forces: a sensor reporting the period's mean contact force satisfies that
        // balance frame by frame, also while a push makes the contact forces change within the
        // period (a sample at the period's end does not).
        let (model, config) = robot();
        let push = Push { t: 1.0, force: [0.0, 150.0, 0.0], duration: 0.2, link: "BODY".into() };
        let model_error = ModelError { servo_stiffness_scale: 20.0, ..Default::default() };
        let options = SimOptions { model_error, pushes: vec![push.clone()], ..Default::default() };
        let mut sim = MujocoSim::new(&model, &config, &options).unwrap();
        let q0 = config.half_sitting_posture(&model);
        hold(&mut sim, &q0, 0.9);
        let mut frame = SensorFrame::zeroed();
        let mut worst = 0.0f64;
        for _ in 0..80 {
            let before = sim.linear_momentum();
            let t0 = sim.time_ns() as f64 * 1e-9;
            hold(&mut sim, &q0, 0.005);
            let rate = (sim.linear_momentum() - before) / 0.005;
            let pushing = t0 >= push.t - 1e-9 && t0 < push.t + push.duration - 1e-9;
            let external = Vector3::new(0.0, if pushing { push.force[1] } else { 0.0 }, 0.0);
            sim.read_sensors(&mut frame);
            let mut contact = Vector3::zeros();
            for f in [LEFT, RIGHT] {
                let sensor = sim.site_pose(sim.ft_sites[f]);
                contact += sensor.rotation * Vector3::from(frame.foot_wrench[f].force);
            }
            // Horizontal balance (the vertical one carries the feet's own weight below the sensors).
            worst = worst.max((contact.y - (rate.y - external.y)).abs());
        }
        assert!(worst < 0.5, "lateral contact force off the momentum balance by {worst:.3} N");
    }
}
