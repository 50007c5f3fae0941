//! Robot model of the HRP-4 stack: URDF loading, the kinematic tree, forward kinematics of
//! every link, the centre of mass, frame and CoM Jacobians, the robot configuration file and the
//! pendulum models shared by all processes.
//!
//! The model is immutable ([`Model`]); the workspace ([`Data`]) is allocated once from it and
//! every hot function writes into it, so that the real-time loop never allocates.

#![warn(missing_docs)]

pub mod calibration;
pub mod config;
pub mod convex_polygon;
pub mod footstep_plan;
pub mod kinematics;
pub mod linalg;
pub mod lipm_plan;
pub mod model;
pub mod pendulum;
pub mod scenario;
pub mod stabilizer;
pub mod stance;
#[cfg(test)]
mod test_models;
pub mod walk_command;

pub use config::{ConfigError, RobotConfig};
pub use kinematics::Data;
pub use model::{Joint, JointKind, Link, Model, ModelError};
