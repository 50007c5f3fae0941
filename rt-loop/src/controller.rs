//! The interface of the controllers the cycle runs, with the lifecycle of every cyclic component
//! (in the spirit of copper-rs' tasks): a fallible constructor before the loop (the registry,
//! [`crate::controllers`]), [`Controller::process`] every cycle (short, allocation-free), then
//! [`Controller::postprocess`], which writes the controller's own part of the cycle's telemetry.

use nalgebra::Vector2;
use robot_model::Model;
use rt_support::component::Component;
use shm_types::{PreviewSample, SensorFrame, Telemetry};

use crate::anchor_estimate::AnchorEstimate;
use crate::footstep_follower::FootState;
use crate::stats::RunStats;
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

    /// Prepares what the next cycle's command needs from the controller's own state alone (the
    /// whole-body IK's kinematics and factor), after this cycle's command is out. Must not
    /// allocate, lock or do I/O. Nothing by default.
    fn prepare_next(&mut self, _model: &Model) {}

    /// The stiffness probe's state, for a controller that measures the legs.
    fn stiffness_probe(&self) -> Option<ProbeState> {
        None
    }
}

/// The control stage of the cycle: the controller chosen at start, run on valid frames only (a
/// rejected frame holds the last command), and the DCM error it reports.
pub struct Control {
    /// The controller.
    pub controller: Box<dyn Controller>,
    processed: bool,
}

impl Control {
    /// The stage over `controller` (from the registry, [`crate::controllers`]).
    pub fn new(controller: Box<dyn Controller>) -> Self {
        Self { controller, processed: false }
    }

    /// After the command is out: the controller prepares the next cycle
    /// ([`Controller::prepare_next`]).
    pub fn prepare_next(&mut self, model: &Model) {
        self.controller.prepare_next(model);
    }
}

impl Component<Telemetry, RunStats> for Control {
    /// The cycle's input, whether the frame is valid, and the command to write.
    type Input<'a> = (CycleInput<'a>, bool, &'a mut [f64]);
    type Output = ();

    fn process(&mut self, (input, valid, q): (CycleInput<'_>, bool, &mut [f64])) {
        self.processed = valid;
        if valid {
            self.controller.process(&input, q);
        }
    }

    fn postprocess(&self, t: &mut Telemetry, stats: &mut RunStats) {
        self.controller.postprocess(t);
        // DCM error against the reference.
        let dcm_error = self.controller.dcm_error();
        t.dcm_error_valid = u32::from(dcm_error.is_some() && self.processed);
        t.dcm_error = dcm_error.map_or([0.0; 2], Into::into);
        if let (Some(e), true) = (dcm_error, self.processed) {
            stats.record_dcm_error(e.norm());
        }
        if self.processed && self.controller.balances() {
            stats.record_wrench_qp(t.qp_optimal != 0, t.qp_iterations);
        }
    }

    fn stop(&mut self, stats: &mut RunStats) {
        stats.stiffness_probe = self.controller.stiffness_probe();
    }
}
