//! Kinematic loopback backend: commanded angles become measured angles through a first-order
//! servo lag; the robot stands still, so force/torque and IMU are those of a static robot.
//!
//! This is the first plant of the stack, for the process plumbing. It cannot fall and has no
//! dynamics: the physics simulation replaces it behind the same [`Backend`] interface for every
//! balance test.
//!
//! Static wrenches: the weight `m g` is shared between the feet by the lever rule, projecting the
//! CoM onto the segment between the sole centres; the remainder of the CoM offset (across that
//! segment) moves both centres of pressure, so that the net ZMP is the CoM's ground projection.
//! The centres of pressure are clamped to the soles (a real robot would tip over there).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_model::{kinematics, Data, Model, RobotConfig};
use shm_types::{SensorFrame, Wrench, LEFT, RIGHT};

use crate::backend::{Backend, GroundTruth};
use robot_model::pendulum::GRAVITY;

/// Parameters of the kinematic loopback.
#[derive(Debug, Clone, Copy)]
pub struct Params {
    /// Time constant of the first-order servo lag [s].
    pub servo_time_constant: f64,
    /// Control period [s].
    pub period: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self { servo_time_constant: 0.01, period: robot_model::scenario::CONTROL_PERIOD_S }
    }
}

#[derive(Debug, Clone, Copy)]
struct Foot {
    sole: usize,
    sensor: usize,
    x: [f64; 2],
    y: [f64; 2],
}

/// The kinematic loopback plant.
#[derive(Debug, Clone)]
pub struct KinematicLoopback {
    model: Model,
    data: Data,
    params: Params,
    feet: [Foot; 2],
    imu: usize,
    q: Vec<f64>,
    dq: Vec<f64>,
    q_target: Vec<f64>,
    base: Isometry3<f64>,
    time_ns: u64,
}

impl KinematicLoopback {
    /// A robot standing in the configuration's half-sitting posture, soles on the ground, the
    /// midpoint of the sole centres at the world origin.
    pub fn new(model: Model, config: &RobotConfig, params: Params) -> Self {
        let link = |name: &str| model.link(name).expect("the robot configuration was checked against the model");
        let feet = [
            Foot {
                sole: link(&config.feet.left_sole),
                sensor: link(&config.sensors.left_force_sensor),
                x: config.feet.sole_x,
                y: config.feet.left_sole_y,
            },
            Foot {
                sole: link(&config.feet.right_sole),
                sensor: link(&config.sensors.right_force_sensor),
                x: config.feet.sole_x,
                y: config.feet.right_sole_y,
            },
        ];
        let imu = link(&config.sensors.imu);
        let q = config.half_sitting_posture(&model);
        let data = Data::new(&model);
        let n = model.joint_count();
        let mut plant = Self {
            model,
            data,
            params,
            feet,
            imu,
            dq: vec![0.0; n],
            q_target: q.clone(),
            q,
            base: Isometry3::identity(),
            time_ns: 0,
        };
        plant.place_on_ground();
        plant
    }

    /// Places the upright base so that the lower sole touches z = 0 and the sole centres' midpoint
    /// is above the origin.
    fn place_on_ground(&mut self) {
        kinematics::forward_kinematics(&self.model, &mut self.data, &Isometry3::identity(), &self.q);
        let l = self.data.link_poses[self.feet[LEFT].sole].translation.vector;
        let r = self.data.link_poses[self.feet[RIGHT].sole].translation.vector;
        let mid = (l + r) / 2.0;
        self.base = Isometry3::from_parts(Translation3::new(-mid.x, -mid.y, -l.z.min(r.z)), UnitQuaternion::identity());
        kinematics::forward_kinematics(&self.model, &mut self.data, &self.base, &self.q);
    }

    /// The model of the plant.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Static foot wrenches in the world frame, at the sole centres: `(force z [N], CoP [m])`.
    fn static_support(&self) -> [(f64, Vector3<f64>); 2] {
        let weight = self.model.total_mass * GRAVITY;
        let c = Vector3::new(self.data.com.x, self.data.com.y, 0.0);
        let sole = |f: usize| {
            let p = self.data.link_poses[self.feet[f].sole].translation.vector;
            Vector3::new(p.x, p.y, 0.0)
        };
        let (sl, sr) = (sole(LEFT), sole(RIGHT));
        let axis = sl - sr;
        let t =
            if axis.norm_squared() > 1e-12 { ((c - sr).dot(&axis) / axis.norm_squared()).clamp(0.0, 1.0) } else { 0.5 };
        let offset = c - (sr + axis * t);
        let mut out = [(t * weight, Vector3::zeros()), ((1.0 - t) * weight, Vector3::zeros())];
        for (f, centre) in [(LEFT, sl), (RIGHT, sr)] {
            // CoP in the sole frame, clamped to the sole rectangle.
            let rot = self.data.link_poses[self.feet[f].sole].rotation;
            let local = rot.inverse() * offset;
            let foot = &self.feet[f];
            let clamped = Vector3::new(local.x.clamp(foot.x[0], foot.x[1]), local.y.clamp(foot.y[0], foot.y[1]), 0.0);
            out[f].1 = centre + rot * clamped;
        }
        out
    }
}

impl Backend for KinematicLoopback {
    fn joint_count(&self) -> usize {
        self.model.joint_count()
    }

    fn read_sensors(&mut self, frame: &mut SensorFrame) {
        let n = self.model.joint_count();
        frame.joint_count = n as u32;
        frame.q[..n].copy_from_slice(&self.q);
        frame.dq[..n].copy_from_slice(&self.dq);
        for (f, (fz, cop)) in self.static_support().into_iter().enumerate() {
            let sensor = &self.data.link_poses[self.feet[f].sensor];
            let force = Vector3::new(0.0, 0.0, fz);
            let torque = (cop - sensor.translation.vector).cross(&force);
            let inv = sensor.rotation.inverse();
            frame.foot_wrench[f] = Wrench { force: (inv * force).into(), torque: (inv * torque).into() };
        }
        let imu = &self.data.link_poses[self.imu];
        let q = imu.rotation.quaternion();
        frame.imu.orientation = [q.w, q.i, q.j, q.k];
        frame.imu.angular_velocity = [0.0; 3];
        frame.imu.linear_acceleration = (imu.rotation.inverse() * Vector3::new(0.0, 0.0, GRAVITY)).into();
    }

    fn write_command(&mut self, q: &[f64]) {
        let n = self.q_target.len().min(q.len());
        self.q_target[..n].copy_from_slice(&q[..n]);
    }

    fn step(&mut self) {
        let alpha = 1.0 - (-self.params.period / self.params.servo_time_constant).exp();
        for ((q, dq), target) in self.q.iter_mut().zip(self.dq.iter_mut()).zip(&self.q_target) {
            let next = *q + alpha * (target - *q);
            *dq = (next - *q) / self.params.period;
            *q = next;
        }
        self.model.clamp_to_limits(&mut self.q);
        self.place_on_ground();
        self.time_ns += (self.params.period * 1e9).round() as u64;
    }

    fn time_ns(&self) -> u64 {
        self.time_ns
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(GroundTruth { base: self.base, com: self.data.com, fell: false })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant() -> KinematicLoopback {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        KinematicLoopback::new(model, &config, Params::default())
    }

    #[test]
    fn the_force_sensors_carry_the_weight_and_put_the_zmp_under_the_com() {
        let mut p = plant();
        let mut frame = SensorFrame::zeroed();
        p.read_sensors(&mut frame);
        let weight = p.model.total_mass * GRAVITY;
        let mut fz = 0.0;
        let mut moment = Vector3::zeros();
        for f in [LEFT, RIGHT] {
            let sensor = p.data.link_poses[p.feet[f].sensor];
            let w = &frame.foot_wrench[f];
            let force = sensor.rotation * Vector3::from(w.force);
            let torque = sensor.rotation * Vector3::from(w.torque);
            fz += force.z;
            // Moment about the world origin.
            moment += torque + sensor.translation.vector.cross(&force);
        }
        assert!((fz - weight).abs() < 1e-9 * weight);
        // ZMP on the ground: x = -My / Fz, y = Mx / Fz.
        let zmp = Vector3::new(-moment.y / fz, moment.x / fz, 0.0);
        assert!(
            (zmp.x - p.data.com.x).abs() < 1e-9 && (zmp.y - p.data.com.y).abs() < 1e-9,
            "zmp {zmp:?} com {:?}",
            p.data.com
        );
    }

    #[test]
    fn a_commanded_angle_is_reached_through_the_servo_lag() {
        let mut p = plant();
        let mut target = p.q.clone();
        let j = p.model.joint("NECK_Y").unwrap();
        target[j] = 0.3;
        p.write_command(&target);
        p.step();
        let after_one = p.q[j];
        let alpha = 1.0 - (-0.005f64 / 0.01).exp();
        assert!((after_one - 0.3 * alpha).abs() < 1e-12);
        for _ in 0..200 {
            p.step();
        }
        assert!((p.q[j] - 0.3).abs() < 1e-6);
        assert!(p.dq[j].abs() < 1e-3);
    }

    #[test]
    fn the_soles_stay_on_the_ground_and_the_imu_reads_gravity() {
        let mut p = plant();
        let mut frame = SensorFrame::zeroed();
        p.read_sensors(&mut frame);
        for f in [LEFT, RIGHT] {
            assert!(p.data.link_poses[p.feet[f].sole].translation.vector.z.abs() < 1e-12);
        }
        assert!((frame.imu.linear_acceleration[2] - GRAVITY).abs() < 1e-12);
        let base_height = p.ground_truth().unwrap().base.translation.vector.z;
        assert!(base_height > 0.6 && base_height < 0.8, "base height {base_height}");
    }
}
