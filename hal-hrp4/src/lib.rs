//! Hardware abstraction layer of the HRP-4 stack (DESIGN §7).
//!
//! The HAL process owns the robot (or its simulation): it publishes a sensor frame every control
//! period and applies the joint commands of the rt-loop through the safety filter. Backends sit
//! behind [`backend::Backend`]:
//!
//! * `loopback`: for now the kinematic loopback of [`kinematic_loopback`] (servo lag, static
//!   wrenches); the physics simulation will replace it behind the same interface;
//! * `iob`: the real robot through hrpsys' iob library (not built yet).

#![warn(missing_docs)]

pub mod backend;
pub mod kinematic_loopback;
pub mod process;
pub mod safety_filter;
