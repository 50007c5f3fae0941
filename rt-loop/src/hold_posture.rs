//! The first controller of the stack: hold the posture measured at start, with no balance
//! feedback (scenario `stabilizer = "none"`).

use shm_types::SensorFrame;

use crate::controller::{Controller, CycleInput};

/// Holds the joint angles of the first sensor frame.
#[derive(Debug, Clone)]
pub struct HoldPosture {
    posture: Vec<f64>,
}

impl HoldPosture {
    /// A controller for `joint_count` joints (the posture is taken at [`Controller::start`]).
    pub fn new(joint_count: usize) -> Self {
        Self { posture: vec![0.0; joint_count] }
    }

    /// The posture held [rad].
    pub fn posture(&self) -> &[f64] {
        &self.posture
    }
}

impl Controller for HoldPosture {
    fn start(&mut self, frame: &SensorFrame) {
        let n = self.posture.len();
        self.posture.copy_from_slice(&frame.q[..n]);
    }

    fn process(&mut self, _input: &CycleInput<'_>, q: &mut [f64]) {
        q.copy_from_slice(&self.posture);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_posture_of_the_first_frame_is_held() {
        let mut c = HoldPosture::new(3);
        let mut frame = SensorFrame::zeroed();
        frame.joint_count = 3;
        frame.q[..3].copy_from_slice(&[0.1, -0.2, 0.3]);
        c.start(&frame);
        frame.q[..3].copy_from_slice(&[1.0, 1.0, 1.0]);
        let mut q = [0.0; 3];
        c.process(&CycleInput { frame: &frame, reference: None }, &mut q);
        assert_eq!(q, [0.1, -0.2, 0.3]);
    }
}
