//! The registry of controllers: the scenario's `stabilizer` name to the [`Controller`] the cycle
//! runs. A new controller is one file implementing [`Controller`] and one line here.

use robot_model::scenario::Stabilizer;
use robot_model::{Model, RobotConfig};
use shm_types::SensorFrame;

use crate::anchor_estimate::AnchorEstimate;
use crate::controller::Controller;
use crate::dcm_stabilizer::{ConfiguredStabilizer, Law, Params};
use crate::hold_posture::HoldPosture;

/// The controller `kind` for the robot standing as `estimate` and `frame` show it, with the
/// stabilizer parameters `params`; `None` when the robot configuration's frames are missing
/// from the model.
pub fn controller(
    kind: Stabilizer,
    model: &Model,
    robot: &RobotConfig,
    estimate: &AnchorEstimate,
    frame: &SensorFrame,
    params: Params,
) -> Option<Box<dyn Controller>> {
    let q = &frame.q[..model.joint_count()];
    Some(match kind {
        Stabilizer::None => Box::new(HoldPosture::from_frame(frame, model.joint_count())),
        Stabilizer::Dcm => Box::new(ConfiguredStabilizer::new(Law::Dcm, model, robot, estimate, q, params)?),
        Stabilizer::Vhip => Box::new(ConfiguredStabilizer::new(Law::Vhip, model, robot, estimate, q, params)?),
    })
}
