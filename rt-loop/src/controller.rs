//! The interface of the controllers the cycle runs, with the lifecycle of every cyclic component
//! (in the spirit of copper-rs' tasks): a fallible constructor before the loop (the registry,
//! [`crate::controllers`]), [`Controller::process`] every cycle (short, allocation-free), then
//! [`Controller::postprocess`], which writes the controller's own part of the cycle's telemetry.

use nalgebra::Vector2;
use robot_model::Model;
use shm_types::{PreviewSample, SensorFrame, Telemetry};

use crate::anchor_estimate::AnchorEstimate;
use crate::footstep_follower::FootState;
use crate::stiffness_probe::ProbeState;

/// What a controller sees in one cycle.
#[derive(Clone, Copy)]
pub struct CycleInput<'a> {
    /// The robot model.
    pub model: &'a Model,
    /// The newest valid sensor frame.
    pub frame: &'a SensorFrame,
    /// The state estimate of this frame.
    pub estimate: &'a AnchorEstimate,
    /// The reference sample for this cycle, `None` before the first preview.
    pub reference: Option<&'a PreviewSample>,
    /// Walking: the footstep follower's contacts and sole targets.
    pub feet: Option<&'a FootState>,
    /// Control period [s].
    pub dt: f64,
}

/// A controller of the rt-loop: the hold-posture controller or the stabilizer.
pub trait Controller {
    /// Computes the joint position command [rad] into `q` (length: the model's joint count).
    /// Must not allocate, lock or do I/O.
    fn process(&mut self, input: &CycleInput<'_>, q: &mut [f64]);

    /// The horizontal DCM error `xi - xi_ref` of the last processed cycle [m], `None` when the
    /// controller had no reference to compare with.
    fn dcm_error(&self) -> Option<Vector2<f64>>;

    /// Whether the controller balances the robot: a halted walk resumes only when a balancing
    /// controller has brought the DCM to rest.
    fn balances(&self) -> bool;

    /// Writes the controller's part of the telemetry of the cycle (desired ZMP and forces, its
    /// intermediates), after `telemetry.zmp_ref` is set. Must not allocate.
    fn postprocess(&self, telemetry: &mut Telemetry);

    /// The stiffness probe's state, for a controller that measures the legs.
    fn stiffness_probe(&self) -> Option<ProbeState> {
        None
    }
}
