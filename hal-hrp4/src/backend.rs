//! The interface every HAL backend implements, the MuJoCo simulation and the robot's iob library
//! behind the same calls ([`Backend`]: the robot's I/O), and what only a simulation adds
//! ([`SimulationProbe`]).

use std::fmt;

use shm_types::{GroundTruth, SensorFrame};

use crate::fault::HalFault;
use crate::iob::IobError;
use crate::mujoco_sim::SimError;

/// Why a backend could not start or stop; each names its backend's own error.
#[derive(Debug, Clone, PartialEq)]
pub enum BackendError {
    /// The MuJoCo simulation could not be built.
    Sim(SimError),
    /// The robot's I/O library could not be opened, refused the servo-on sequence, or refused to
    /// be released at the end.
    Iob(IobError),
}

impl fmt::Display for BackendError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sim(e) => write!(f, "{e}"),
            Self::Iob(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for BackendError {}

impl From<SimError> for BackendError {
    fn from(e: SimError) -> Self {
        Self::Sim(e)
    }
}

impl From<IobError> for BackendError {
    fn from(e: IobError) -> Self {
        Self::Iob(e)
    }
}

/// A source of sensor frames and a sink of joint commands, advanced one control period at a time.
///
/// Its lifecycle: a fallible constructor starts it ([`crate::mujoco_sim::MujocoSim::new`],
/// [`crate::iob::IobBackend::open`], each with its typed error, [`BackendError`]); then, every
/// period, [`Self::step`] (on the robot: the wait for its period), [`Self::read_sensors`] and
/// [`Self::write_command`]; at the end [`Self::stop`]. What went wrong meanwhile is reported as
/// [`HalFault`]s ([`Self::take_fault`]) and counters ([`Self::report`]), which reach the summary.
pub trait Backend {
    /// Number of actuated joints, in the model's order.
    fn joint_count(&self) -> usize;

    /// Writes the current measurements into `frame` (all fields but the header).
    fn read_sensors(&mut self, frame: &mut SensorFrame);

    /// Sets the joint position targets [rad] (already checked by the safety filter).
    fn write_command(&mut self, q: &[f64]);

    /// Advances by one control period. A backend that [`Self::clocks_itself`] blocks here until
    /// its next period starts.
    fn step(&mut self);

    /// Whether [`Self::step`] waits for the hardware's own clock (the robot's I/O signal), so
    /// that the real-time HAL must not sleep on the wall clock as well.
    fn clocks_itself(&self) -> bool {
        false
    }

    /// Time of the backend [ns] since start.
    fn time_ns(&self) -> u64;

    /// A hardware fault found since the last call (a servo alarm, a joint's power lost, a hot
    /// driver, a missed I/O signal), one at a time, where the backend polls the hardware (the
    /// robot).
    fn take_fault(&mut self) -> Option<HalFault> {
        None
    }

    /// Whether a hardware fault was found in this run: the HAL flags its frames
    /// ([`shm_types::SensorFrame::FLAG_HARDWARE_FAULT`]) and the rt-loop stops walking.
    fn hardware_fault(&self) -> bool {
        false
    }

    /// What the backend found and did at start (the robot's probed features) and its failure
    /// counters (reads and I/O signals that failed), for the summary.
    fn report(&self) -> Option<serde_json::Value> {
        None
    }

    /// Ends the run, after the last period: releases the hardware (the robot's library unlocked
    /// and closed; the servos stay on, since switching them off would drop a standing robot). A
    /// second call does nothing.
    fn stop(&mut self) -> Result<(), BackendError>;

    /// What only a simulation knows (its ground truth, falls, body contacts); `None` on the
    /// robot.
    fn simulation(&self) -> Option<&dyn SimulationProbe> {
        None
    }
}

/// The view into a simulated robot that a real one does not give.
pub trait SimulationProbe {
    /// Fills the ground truth of the current state.
    fn ground_truth(&self, out: &mut GroundTruth);

    /// Time of the fall [ns], once the robot fell.
    fn fall_time_ns(&self) -> Option<u64>;

    /// Contacts of the robot's body other than its soles with the scene before any fall (a
    /// shin on a stair's nosing, a toe on a riser).
    fn body_contacts(&self) -> &BodyContacts;
}

/// Contacts of links other than the feet with the scene, before a fall.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BodyContacts {
    /// Control periods with at least one such contact.
    pub periods: u64,
    /// Time of the first [ns] and the link that made it.
    pub first: Option<(u64, String)>,
}
