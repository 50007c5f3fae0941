//! The interface of the controllers the cycle runs, with the lifecycle of every cyclic component
//! (copper-rs tasks): [`Controller::start`] prepares from the first sensor frame, outside the
//! loop; [`Controller::process`] is the short, allocation-free part run every cycle.

use shm_types::{PreviewSample, SensorFrame};

/// What a controller sees in one cycle.
#[derive(Debug, Clone, Copy)]
pub struct CycleInput<'a> {
    /// The newest valid sensor frame.
    pub frame: &'a SensorFrame,
    /// The reference sample for this cycle, `None` before the first preview.
    pub reference: Option<&'a PreviewSample>,
}

/// A controller of the rt-loop.
pub trait Controller {
    /// Called once with the first valid sensor frame, before the loop.
    fn start(&mut self, frame: &SensorFrame);

    /// Computes the joint position command [rad] into `q` (length: the model's joint count).
    /// Must not allocate, lock or do I/O.
    fn process(&mut self, input: &CycleInput<'_>, q: &mut [f64]);
}
