//! Floating-base estimate for a robot standing on flat ground: base roll and pitch from the IMU,
//! yaw zero, and the base placed so that the midpoint of the sole centres is at the world origin
//! on the ground (the initial-stance frame of DESIGN §9). It gives the CoM the plan requests and
//! telemetry carry; the full observer (support-foot anchor while walking, filtered CoM velocity,
//! DCM, measured ZMP) supersedes it with the stabilizer.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_model::{kinematics, Data, Model, RobotConfig};
use shm_types::SensorFrame;

/// Workspace and frames of the estimate, allocated once.
#[derive(Debug, Clone)]
pub struct AnchorEstimate {
    data: Data,
    soles: [usize; 2],
    /// Estimated base pose.
    pub base: Isometry3<f64>,
    /// Estimated CoM [m].
    pub com: Vector3<f64>,
}

impl AnchorEstimate {
    /// An estimate for `model` with the sole frames of `config`.
    pub fn new(model: &Model, config: &RobotConfig) -> Self {
        let sole = |name: &str| model.link(name).expect("the robot configuration was checked against the model");
        Self {
            data: Data::new(model),
            soles: [sole(&config.feet.left_sole), sole(&config.feet.right_sole)],
            base: Isometry3::identity(),
            com: Vector3::zeros(),
        }
    }

    /// Updates the estimate from a sensor frame. Allocation-free.
    pub fn update(&mut self, model: &Model, frame: &SensorFrame) {
        let [w, x, y, z] = frame.imu.orientation;
        let imu = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let (roll, pitch, _) = imu.euler_angles();
        let tilt = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
        let n = model.joint_count();
        let upright = Isometry3::from_parts(Translation3::identity(), tilt);
        kinematics::forward_kinematics(model, &mut self.data, &upright, &frame.q[..n]);
        let l = self.data.link_poses[self.soles[0]].translation.vector;
        let r = self.data.link_poses[self.soles[1]].translation.vector;
        let mid = (l + r) / 2.0;
        let shift = Vector3::new(-mid.x, -mid.y, -l.z.min(r.z));
        self.base = Isometry3::from_parts(Translation3::from(shift), tilt);
        self.com = self.data.com + shift;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_half_sitting_com_is_above_the_feet_at_about_the_hrp4_height() {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let mut frame = SensorFrame::zeroed();
        let q = config.half_sitting_posture(&model);
        frame.joint_count = q.len() as u32;
        frame.q[..q.len()].copy_from_slice(&q);
        let mut est = AnchorEstimate::new(&model, &config);
        est.update(&model, &frame);
        assert!(est.com.x.abs() < 0.05 && est.com.y.abs() < 0.01, "com {:?}", est.com);
        assert!(est.com.z > 0.7 && est.com.z < 0.85, "com height {}", est.com.z);
    }
}
