//! The interface every HAL backend implements: the kinematic loopback now, the physics
//! simulation and the robot's iob library later, behind the same calls.

use nalgebra::{Isometry3, Vector3};
use shm_types::SensorFrame;

/// What only a simulation knows: for logs and tests, never for the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Pose of the floating-base link in the world.
    pub base: Isometry3<f64>,
    /// Centre of mass in the world [m].
    pub com: Vector3<f64>,
    /// Whether the robot has fallen (DESIGN §9: base below 60% of nominal height or trunk tilt
    /// above 45 degrees).
    pub fell: bool,
}

/// A source of sensor frames and a sink of joint commands, advanced one control period at a time.
pub trait Backend {
    /// Number of actuated joints, in the model's order.
    fn joint_count(&self) -> usize;

    /// Writes the current measurements into `frame` (all fields but the header).
    fn read_sensors(&mut self, frame: &mut SensorFrame);

    /// Sets the joint position targets [rad] (already checked by the safety filter).
    fn write_command(&mut self, q: &[f64]);

    /// Advances by one control period.
    fn step(&mut self);

    /// Time of the backend [ns] since start.
    fn time_ns(&self) -> u64;

    /// Ground truth, where the backend knows it (simulations).
    fn ground_truth(&self) -> Option<GroundTruth>;
}
