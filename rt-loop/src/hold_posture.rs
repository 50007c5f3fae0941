//! The first controller of the stack: hold the posture measured at start, with no balance
//! feedback (scenario `stabilizer = "none"`).

use nalgebra::Vector2;
use shm_types::{SensorFrame, Telemetry};

use crate::controller::{Controller, CycleInput};

/// Holds the joint angles of the first sensor frame.
#[derive(Debug, Clone)]
pub struct HoldPosture {
    posture: Vec<f64>,
    /// The DCM error of the last cycle (the estimate against the reference; not fed back).
    dcm_error: Option<Vector2<f64>>,
}

impl HoldPosture {
    /// Holds the first `joint_count` joint angles of `frame`.
    pub fn from_frame(frame: &SensorFrame, joint_count: usize) -> Self {
        Self { posture: frame.q[..joint_count].to_vec(), dcm_error: None }
    }

    /// The posture held [rad].
    pub fn posture(&self) -> &[f64] {
        &self.posture
    }
}

impl Controller for HoldPosture {
    fn process(&mut self, input: &CycleInput<'_>, q: &mut [f64]) {
        q.copy_from_slice(&self.posture);
        let dcm = &input.estimate.dcm;
        self.dcm_error = input.reference.map(|s| Vector2::new(dcm.x - s.dcm[0], dcm.y - s.dcm[1]));
    }

    fn dcm_error(&self) -> Option<Vector2<f64>> {
        self.dcm_error
    }

    fn balances(&self) -> bool {
        false
    }

    /// No balance feedback: the desired and distributed ZMP are the reference's.
    fn postprocess(&self, t: &mut Telemetry) {
        t.zmp_desired = t.zmp_ref;
        t.zmp_distributed = t.zmp_ref;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::anchor_estimate::AnchorEstimate;

    #[test]
    fn the_posture_of_the_first_frame_is_held_and_the_dcm_error_measured() {
        let robot = robot_model::RobotConfig::hrp4c_defaults().unwrap();
        let model = robot.load_model().unwrap();
        let mut frame = SensorFrame::zeroed();
        frame.joint_count = 3;
        frame.q[..3].copy_from_slice(&[0.1, -0.2, 0.3]);
        let mut c = HoldPosture::from_frame(&frame, 3);
        frame.q[..3].copy_from_slice(&[1.0, 1.0, 1.0]);
        let estimate = AnchorEstimate::new(&model, &robot);
        let mut reference = shm_types::PreviewSample::zeroed();
        reference.dcm = [estimate.dcm.x - 0.01, estimate.dcm.y + 0.02, 0.8];
        let mut q = [0.0; 3];
        let input = CycleInput {
            model: &model,
            frame: &frame,
            estimate: &estimate,
            reference: Some(&reference),
            feet: None,
            dt: 0.005,
        };
        c.process(&input, &mut q);
        assert_eq!(q, [0.1, -0.2, 0.3]);
        let e = c.dcm_error().expect("a reference to compare with");
        assert!((e.x - 0.01).abs() < 1e-12 && (e.y + 0.02).abs() < 1e-12, "{e}");
        let mut t = Telemetry::zeroed();
        t.zmp_ref = [0.1, 0.2, 0.0];
        c.postprocess(&mut t);
        assert_eq!((t.zmp_desired, t.zmp_distributed), (t.zmp_ref, t.zmp_ref));
    }
}
