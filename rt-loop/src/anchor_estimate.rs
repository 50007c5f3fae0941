//! Floating-base estimate for a robot standing on flat ground: base roll and pitch from the IMU's
//! attitude output where the HAL gives one, else estimated from its gyro and accelerometer
//! ([`crate::attitude_estimator`], which always runs: [`AnchorEstimate::tilt`]), the yaw from the
//! heading observer (below), and the base placed so that the midpoint of the sole centres is at
//! the origin of the initial-stance frame on the ground (docs/design.md §9).
//!
//! Heading observer: the base's yaw follows the IMU's yaw increments (the attitude sensor's
//! where there is one, else the gyro's integral) and is pulled towards the yaw that puts the
//! anchored soles at their anchored yaw with the time constant [`HEADING_TIME_CONSTANT_S`]. A
//! turn the joints do not explain (a support foot slipping in yaw) is therefore seen at once and
//! carried into the next landing's anchor (the follower anchors a landed foot at its observed
//! yaw), while the gyro's slow drift is removed by the soles. From it: the CoM by forward kinematics,
//! its velocity by filtered differentiation, the DCM, the sole poses, and the measured ZMP from the
//! two ankle force/torque sensors (a foot counts when it carries more than
//! [`CONTACT_FORCE_THRESHOLD`]). The stabilizer's observer extends it with the support-foot anchor
//! of walking (docs/design.md §5 step 2).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_model::pendulum::lipm_omega;
use robot_model::scenario::CONTROL_PERIOD_S;
use robot_model::stance::wrap_angle as wrap;
use robot_model::{kinematics, Data, Model, RobotConfig};
use shm_types::{SensorFrame, LEFT, RIGHT};

use crate::attitude_estimator::{AttitudeEstimator, AttitudeParams};
use crate::com_calibration::{CalibrationState, ComCalibration, Params as ComCalibrationParams};
use crate::support_area::{self, SupportArea};
use crate::wrench_distribution::{zmp_of, Foot, WorldWrench};

/// Vertical force above which a foot counts as in contact [N] (docs/design.md §5).
pub const CONTACT_FORCE_THRESHOLD: f64 = 15.0;
/// Cut-off frequency of the CoM velocity filter [Hz].
pub const COM_VELOCITY_CUTOFF_HZ: f64 = 15.0;

/// Workspace and frames of the estimate, allocated once.
#[derive(Debug, Clone)]
pub struct AnchorEstimate {
    data: Data,
    soles: [usize; 2],
    sensors: [usize; 2],
    initialised: bool,
    /// Estimated base pose.
    pub base: Isometry3<f64>,
    /// Estimated CoM [m]: the control model's, moved by the CoM calibration's offset once found
    /// ([`AnchorEstimate::com_offset`]).
    pub com: Vector3<f64>,
    /// The control model's CoM [m].
    model_com: Vector3<f64>,
    /// Start-up calibration of the real CoM's offset from the model's.
    com_calibration: ComCalibration,
    /// Estimated CoM velocity (first-order low-pass of the finite difference) [m/s].
    pub com_velocity: Vector3<f64>,
    /// DCM `c + cdot / omega` with `omega = sqrt(g / (c_z - z_support))` [m].
    pub dcm: Vector3<f64>,
    /// The soles, `[LEFT, RIGHT]`: pose of each sole frame and its rectangle.
    pub feet: [Foot; 2],
    /// Mean height of the soles in contact (of both when none is) [m].
    pub support_height: f64,
    /// The support area: hull of the soles in contact, `None` when no foot is.
    pub support: Option<SupportArea>,
    /// Vertical ground reaction force on each foot, world frame [N].
    pub foot_force_z: [f64; 2],
    /// Measured ground reaction wrench of each foot about its sole centre, in the sole frame:
    /// `(force [N], torque [N m])`.
    pub sole_wrench: [(Vector3<f64>, Vector3<f64>); 2],
    /// Whether each foot carries more than [`CONTACT_FORCE_THRESHOLD`].
    pub contact: [bool; 2],
    /// Measured ZMP on the support plane [m]; the last one when no foot is in contact.
    pub zmp: Vector3<f64>,
    /// Walking anchor: world poses of the soles on the ground and the left foot's weight
    /// ([`AnchorEstimate::set_anchor`]); `None`: the standing frame.
    anchor: Option<([Isometry3<f64>; 2], f64)>,
    /// Frame of the initial stance ([`AnchorEstimate::set_standing_frame`]).
    standing_frame: Isometry3<f64>,
    /// Attitude of the IMU (taken as the base's) from its gyro and accelerometer.
    attitude: AttitudeEstimator,
    /// Its parameters.
    pub attitude_params: AttitudeParams,
    /// Estimated base roll and pitch [rad].
    pub tilt: [f64; 2],
    /// Robot time of the last frame used [ns].
    last_stamp_ns: Option<u64>,
    /// The CoM acceleration the reference expects, world [m/s^2]
    /// ([`AnchorEstimate::set_expected_acceleration`]).
    expected_acceleration: Vector3<f64>,
    /// Heading observer: the base's yaw in the world [rad] (the IMU's yaw increments, pulled
    /// towards the anchored soles' yaw with [`AnchorEstimate::heading_time_constant_s`]).
    heading: Option<f64>,
    /// The IMU's yaw of the last frame used [rad] (its own frame: only increments count).
    imu_yaw: Option<f64>,
    /// Time constant of the heading's correction towards the soles' [s]
    /// ([`HEADING_TIME_CONSTANT_S`]).
    pub heading_time_constant_s: f64,
}

/// Default time constant of the heading observer [s]: the gyro's yaw is trusted below
/// `1 / (2 pi tau)`, the anchored soles' above. A foot that slips in yaw (an impact on stiff
/// servos turns the whole robot about its support foot by up to 3 degrees) is seen by the gyro at
/// once and kept until the next landing anchors the turned foot; a constant gyro bias `b` leaves
/// a heading error `b tau` (0.001 rad/s: 0.6 degrees). docs/robustness.md.
pub const HEADING_TIME_CONSTANT_S: f64 = 10.0;

impl AnchorEstimate {
    /// An estimate for `model` with the sole frames of `config`.
    pub fn new(model: &Model, config: &RobotConfig) -> Self {
        let sole = |name: &str| model.link(name).expect("the robot configuration was checked against the model");
        Self {
            data: Data::new(model),
            soles: [sole(&config.feet.left_sole), sole(&config.feet.right_sole)],
            sensors: [sole(&config.sensors.left_force_sensor), sole(&config.sensors.right_force_sensor)],
            initialised: false,
            base: Isometry3::identity(),
            com: Vector3::zeros(),
            model_com: Vector3::zeros(),
            com_calibration: ComCalibration::new(&ComCalibrationParams {
                com_calibration: false,
                ..ComCalibrationParams::hrp4_defaults()
            }),
            com_velocity: Vector3::zeros(),
            dcm: Vector3::zeros(),
            feet: [
                Foot { pose: Isometry3::identity(), x: config.feet.sole_x, y: config.feet.left_sole_y },
                Foot { pose: Isometry3::identity(), x: config.feet.sole_x, y: config.feet.right_sole_y },
            ],
            support_height: 0.0,
            support: None,
            foot_force_z: [0.0; 2],
            sole_wrench: [(Vector3::zeros(), Vector3::zeros()); 2],
            contact: [false; 2],
            zmp: Vector3::zeros(),
            anchor: None,
            standing_frame: Isometry3::identity(),
            attitude: AttitudeEstimator::new(),
            attitude_params: AttitudeParams::default(),
            tilt: [0.0; 2],
            expected_acceleration: Vector3::zeros(),
            last_stamp_ns: None,
            heading: None,
            imu_yaw: None,
            heading_time_constant_s: HEADING_TIME_CONSTANT_S,
        }
    }

    /// Expresses the standing estimate in `frame`, the frame of the initial stance (a plan's first
    /// two contacts, [`robot_model::stance::Stance::frame`]): the midpoint of the soles at its
    /// origin, the robot facing its x axis. The identity (the default) is the frame of a run
    /// without a plan.
    pub fn set_standing_frame(&mut self, frame: Isometry3<f64>) {
        self.standing_frame = frame;
    }

    /// Calibrates the CoM at start with the DCM feedback's parameters `params` (off until this
    /// is called: [`crate::com_calibration`]).
    pub fn set_com_calibration(&mut self, params: &ComCalibrationParams) {
        self.com_calibration = ComCalibration::new(params);
    }

    /// The CoM calibration's state (for the summary).
    pub fn com_calibration(&self) -> CalibrationState {
        self.com_calibration.state()
    }

    /// The offset of the real CoM from the control model's that [`AnchorEstimate::com`] includes,
    /// world, horizontal [m]: a CoM target for the model is the real one less it.
    pub fn com_offset(&self) -> Vector3<f64> {
        self.com - self.model_com
    }

    /// The CoM acceleration of the reference (the walking pattern's), which the attitude filter
    /// takes as the IMU's own when it reads the accelerometer.
    pub fn set_expected_acceleration(&mut self, acceleration: Vector3<f64>) {
        self.expected_acceleration = acceleration;
    }

    /// Anchors the next updates on the soles (docs/design.md §5 step 2): the base is placed so that the
    /// measured soles match `feet` (world poses of the feet on the ground: where they were
    /// measured to land, see `footstep_follower`), weighted `left_weight` for the left foot and `1 - left_weight` for the right (0
    /// or 1 in single support: the foot in the air does not count); the yaw likewise.
    pub fn set_anchor(&mut self, feet: [Isometry3<f64>; 2], left_weight: f64) {
        self.anchor = Some((feet, left_weight.clamp(0.0, 1.0)));
    }

    /// One step of the heading observer: the IMU turned by `turned` [rad] since the last frame,
    /// the soles on the ground put the base at yaw `soles` [rad]. Returns the base's yaw.
    fn observe_heading(&mut self, soles: f64, turned: f64, dt: f64) -> f64 {
        let heading = match self.heading {
            None => soles,
            Some(h) => {
                let h = h + turned;
                wrap(h + (dt / self.heading_time_constant_s).min(1.0) * wrap(soles - h))
            }
        };
        self.heading = Some(heading);
        heading
    }

    /// Updates the estimate from a sensor frame. Allocation-free. The time since the previous
    /// frame used is the frames' robot time (frames rejected or lost in between make it several
    /// periods), so that neither the gyro's integral nor the CoM velocity assumes one period.
    pub fn update(&mut self, model: &Model, frame: &SensorFrame) {
        let dt = match self.last_stamp_ns {
            Some(last) if frame.header.stamp_ns > last => {
                ((frame.header.stamp_ns - last) as f64 * 1e-9).clamp(0.5 * CONTROL_PERIOD_S, 0.1)
            }
            _ => CONTROL_PERIOD_S,
        };
        self.last_stamp_ns = Some(frame.header.stamp_ns);
        // The IMU's known acceleration: the walking pattern's CoM acceleration (the waist moves
        // with the CoM to first order), in the filter's world, which differs from the estimate's by
        // a yaw (the filter's yaw is the gyro's integral).
        let yaw = self.attitude.orientation.euler_angles().2 - self.base.rotation.euler_angles().2;
        let acceleration = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw) * self.expected_acceleration;
        let imu = self.attitude.update(
            &self.attitude_params,
            &Vector3::from(frame.imu.angular_velocity),
            &Vector3::from(frame.imu.linear_acceleration),
            &acceleration,
            dt,
        );
        let (roll, pitch, _) = imu.euler_angles();
        self.tilt = [roll, pitch];
        // An attitude sensor's orientation where the HAL gives one (a unit quaternion); the
        // estimate where it does not (zeros: the robot's iob without one, and the simulation,
        // which never gives one).
        let [w, x, y, z] = frame.imu.orientation;
        let sensed = nalgebra::Quaternion::new(w, x, y, z);
        let (roll, pitch, imu_yaw) = if (sensed.norm() - 1.0).abs() < 1e-3 {
            UnitQuaternion::from_quaternion(sensed).euler_angles()
        } else {
            (roll, pitch, imu.euler_angles().2)
        };
        let turned = self.imu_yaw.map_or(0.0, |last| wrap(imu_yaw - last));
        self.imu_yaw = Some(imu_yaw);
        let tilt = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
        let n = model.joint_count();
        let upright = Isometry3::from_parts(Translation3::identity(), tilt);
        kinematics::forward_kinematics(model, &mut self.data, &upright, &frame.q[..n]);
        let offset = match self.anchor {
            None => {
                // Standing frame: the midpoint of the soles at its origin, on the ground.
                let l = self.data.link_poses[self.soles[0]].translation.vector;
                let r = self.data.link_poses[self.soles[1]].translation.vector;
                let mid = (l + r) / 2.0;
                let frame = self.standing_frame
                    * Isometry3::from_parts(
                        Translation3::new(-mid.x, -mid.y, -l.z.min(r.z)),
                        UnitQuaternion::identity(),
                    );
                self.observe_heading(frame.rotation.euler_angles().2, turned, dt);
                frame
            }
            Some((feet, left_weight)) => {
                let weights = [left_weight, 1.0 - left_weight];
                // The base yaw that puts the soles on the ground at their anchored yaw.
                let mut yaw = 0.0;
                for f in [LEFT, RIGHT] {
                    let measured = self.data.link_poses[self.soles[f]].rotation.euler_angles().2;
                    let target = feet[f].rotation.euler_angles().2;
                    yaw += weights[f] * wrap(target - measured);
                }
                // The heading observer's instead: the soles' yaw corrects the gyro's slowly, and
                // a support foot that slipped turns the estimate with it.
                let yaw = self.observe_heading(yaw, turned, dt);
                let rz = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
                let mut shift = Vector3::zeros();
                for f in [LEFT, RIGHT] {
                    let measured = rz * self.data.link_poses[self.soles[f]].translation.vector;
                    shift += weights[f] * (feet[f].translation.vector - measured);
                }
                Isometry3::from_parts(Translation3::from(shift), rz)
            }
        };
        self.base = offset * Isometry3::from_parts(Translation3::identity(), tilt);
        // The velocity is the model's (the calibration's offset is constant once ramped in).
        let com = (offset * nalgebra::Point3::from(self.data.com)).coords;
        if self.initialised {
            let raw = (com - self.model_com) / dt;
            let tau = 1.0 / (2.0 * std::f64::consts::PI * COM_VELOCITY_CUTOFF_HZ);
            let alpha = dt / (dt + tau);
            self.com_velocity += alpha * (raw - self.com_velocity);
        }
        self.model_com = com;
        self.initialised = true;
        for f in [LEFT, RIGHT] {
            self.feet[f].pose = offset * self.data.link_poses[self.soles[f]];
        }
        // Net ground reaction wrench about the world origin from the feet in contact.
        let mut net = WorldWrench::default();
        for f in [LEFT, RIGHT] {
            let sensor = offset * self.data.link_poses[self.sensors[f]];
            let w = &frame.foot_wrench[f];
            let fw = sensor.rotation * Vector3::from(w.force);
            let tw = sensor.rotation * Vector3::from(w.torque) + sensor.translation.vector.cross(&fw);
            self.foot_force_z[f] = fw.z;
            // The same wrench about the sole centre, in the sole frame.
            let sole = &self.feet[f].pose;
            let inv = sole.rotation.inverse();
            self.sole_wrench[f] = (inv * fw, inv * (tw - sole.translation.vector.cross(&fw)));
            self.contact[f] = fw.z > CONTACT_FORCE_THRESHOLD;
            if self.contact[f] {
                net.force += fw;
                net.moment += tw;
            }
        }
        let any_contact = self.contact[LEFT] || self.contact[RIGHT];
        let on_plane = if any_contact { self.contact } else { [true; 2] };
        let (sum, count) = (0..2)
            .filter(|&f| on_plane[f])
            .fold((0.0, 0.0), |(s, n), f| (s + self.feet[f].pose.translation.vector.z, n + 1.0));
        self.support_height = sum / count;
        self.support = support_area::from_soles(&self.feet, self.contact);
        if any_contact && net.force.z > CONTACT_FORCE_THRESHOLD {
            self.zmp = zmp_of(&net, self.support_height);
        }
        let height = (self.model_com.z - self.zmp.z).max(0.1);
        let omega = lipm_omega(height);
        let yaw = self.base.rotation.euler_angles().2;
        let specific_force = Vector3::from(frame.imu.linear_acceleration);
        let (l, r) = (self.feet[LEFT].pose.translation.vector, self.feet[RIGHT].pose.translation.vector);
        let calibration_frame = crate::com_calibration::Frame {
            zmp: self.zmp,
            com: self.model_com,
            com_velocity: self.com_velocity,
            omega,
            gravity_direction: self.base.rotation * specific_force.try_normalize(1e-6).unwrap_or_else(Vector3::z),
            base_position: self.base.translation.vector,
            pivot: Vector3::new(0.5 * (l.x + r.x), 0.5 * (l.y + r.y), l.z.min(r.z)),
            both_in_contact: self.contact[LEFT] && self.contact[RIGHT],
            yaw,
        };
        self.com_calibration.step(&calibration_frame, dt);
        self.com = self.model_com + self.com_calibration.offset(yaw);
        self.dcm = self.com + self.com_velocity / omega;
    }
}

/// A frame of `model` standing still in its half-sitting posture, upright, no load on the feet,
/// and that posture (for tests).
#[cfg(test)]
pub(crate) fn half_sitting_frame(model: &Model, config: &RobotConfig) -> (SensorFrame, Vec<f64>) {
    let q = config.half_sitting_posture(model);
    let mut frame = SensorFrame::zeroed();
    frame.joint_count = q.len() as u32;
    frame.q[..q.len()].copy_from_slice(&q);
    (frame, q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::pendulum::GRAVITY;

    #[test]
    fn the_half_sitting_com_is_above_the_feet_at_about_the_hrp4_height() {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let (frame, _) = half_sitting_frame(&model, &config);
        let mut est = AnchorEstimate::new(&model, &config);
        est.update(&model, &frame);
        assert!(est.com.x.abs() < 0.05 && est.com.y.abs() < 0.01, "com {:?}", est.com);
        assert!(est.com.z > 0.7 && est.com.z < 0.85, "com height {}", est.com.z);
    }

    #[test]
    fn the_measured_zmp_is_the_centre_of_pressure_of_the_two_feet() {
        // Known forces at known points under the soles: the ZMP is their weighted mean.
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let (mut frame, q) = half_sitting_frame(&model, &config);
        let mut est = AnchorEstimate::new(&model, &config);
        est.update(&model, &frame);
        let cops = [Vector3::new(0.03, 0.0, 0.0), Vector3::new(-0.02, 0.01, 0.0)];
        let fz = [300.0, 120.0];
        for f in [LEFT, RIGHT] {
            // The CoP in the world, then the wrench it produces about the sensor, in its frame.
            let point = est.feet[f].pose * nalgebra::Point3::from(cops[f]);
            let mut data = Data::new(&model);
            kinematics::forward_kinematics(&model, &mut data, &est.base, &q);
            let sensor = data.link_poses[est.sensors[f]];
            let force = Vector3::new(0.0, 0.0, fz[f]);
            let torque = (point.coords - sensor.translation.vector).cross(&force);
            frame.foot_wrench[f].force = (sensor.rotation.inverse() * force).into();
            frame.foot_wrench[f].torque = (sensor.rotation.inverse() * torque).into();
        }
        est.update(&model, &frame);
        let expected = (est.feet[LEFT].pose * nalgebra::Point3::from(cops[LEFT])).coords * fz[LEFT]
            + (est.feet[RIGHT].pose * nalgebra::Point3::from(cops[RIGHT])).coords * fz[RIGHT];
        let expected = expected / (fz[LEFT] + fz[RIGHT]);
        assert!(
            (est.zmp.x - expected.x).abs() < 1e-9 && (est.zmp.y - expected.y).abs() < 1e-9,
            "{:?} vs {expected:?}",
            est.zmp
        );
        assert!(est.contact[LEFT] && est.contact[RIGHT]);
    }

    #[test]
    fn a_turn_the_joints_do_not_explain_is_the_robots_and_fades_to_the_soles_with_the_time_constant() {
        // Standing still on anchored soles, the IMU turns by 0.05 rad with the joints unchanged
        // (the robot turned on its feet: a slip). The estimate turns with it at once, and then
        // back to the anchored soles' yaw as exp(-t / tau).
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let (mut frame, _) = half_sitting_frame(&model, &config);
        frame.imu.orientation = [1.0, 0.0, 0.0, 0.0];
        frame.imu.linear_acceleration = [0.0, 0.0, GRAVITY];
        let mut est = AnchorEstimate::new(&model, &config);
        let step = |est: &mut AnchorEstimate, frame: &mut SensorFrame| {
            frame.header.stamp_ns += 5_000_000;
            est.update(&model, frame);
        };
        step(&mut est, &mut frame);
        est.set_anchor([est.feet[LEFT].pose, est.feet[RIGHT].pose], 0.5);
        step(&mut est, &mut frame);
        let yaw = |est: &AnchorEstimate| est.base.rotation.euler_angles().2;
        assert!(yaw(&est).abs() < 1e-9, "on the anchors: {}", yaw(&est));
        let turn = 0.05_f64;
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, turn);
        frame.imu.orientation = [q.w, q.i, q.j, q.k];
        step(&mut est, &mut frame);
        let first = yaw(&est);
        assert!((first - turn * (1.0 - CONTROL_PERIOD_S / HEADING_TIME_CONSTANT_S)).abs() < 1e-9, "turned: {first}");
        let sole = est.feet[LEFT].pose.rotation.euler_angles().2;
        assert!((sole - first).abs() < 1e-3, "the soles turned with the robot: {sole}");
        for _ in 0..399 {
            step(&mut est, &mut frame);
        }
        let expected = turn * (1.0 - CONTROL_PERIOD_S / HEADING_TIME_CONSTANT_S).powi(400);
        assert!((yaw(&est) - expected).abs() < 1e-6, "{} after 2 s, expected {expected}", yaw(&est));
    }
}
