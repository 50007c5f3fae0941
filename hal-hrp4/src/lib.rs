//! Hardware abstraction layer of the HRP-4 stack (docs/design.md §7).
//!
//! The HAL process owns the robot (or its simulation): it publishes a sensor frame every control
//! period and applies the joint commands of the rt-loop through the safety filter. Backends sit
//! behind [`backend::Backend`]:
//!
//! * `loopback`: the MuJoCo simulation of [`mujoco_sim`], built from the robot model by [`mjcf`],
//!   with the sensor imperfections of [`sensor_model`];
//! * `iob`: the real robot through the vendor's library with hrpsys' iob C ABI, [`iob`], loaded
//!   at run time.

#![warn(missing_docs)]

pub mod backend;
pub mod command_hold;
pub mod command_intake;
pub mod fault;
pub mod iob;
pub mod mjcf;
pub mod mujoco_sim;
pub mod process;
pub mod safety_filter;
pub mod sensor_model;
pub mod sensor_output;
