//! The real-time process of the HRP-4 stack (docs/design.md §4, §5): a pinned, SCHED_FIFO, 5 ms loop
//! that allocates nothing, locks nothing and does no I/O after start-up.
//!
//! One algorithm per file: [`anchor_estimate`] (standing base and CoM estimate),
//! [`hold_posture`] (the controller of `stabilizer = "none"`), [`reference`] (preview sampling),
//! and so on. The cycle is a pipeline of components with the lifecycle of
//! [`rt_support::component`]: [`sensor_intake`] -> [`observer`] -> [`plan_link`] and
//! [`walk_supervisor`] -> [`controller::Control`] -> the command output, timed by
//! [`cycle_meter`]; [`process`] opens the ports, builds the components and runs them.

#![warn(missing_docs)]
#![deny(clippy::disallowed_types)]

pub mod anchor_estimate;
pub mod attitude_estimator;
pub mod com_calibration;
pub mod contact_switching;
pub mod controller;
pub mod controllers;
pub mod cycle_meter;
pub mod dcm_feedback;
pub mod dcm_stabilizer;
pub mod dense_qp;
pub mod fault;
pub mod footstep_follower;
pub mod hold_posture;
pub mod observer;
pub mod plan_link;
pub mod process;
pub mod reference;
pub mod sensor_intake;
pub mod sensor_watchdog;
pub mod stats;
pub mod stiffness_probe;
pub mod support_area;
pub mod vhip_stabilizer;
pub mod walk_supervisor;
pub mod whole_body_admittance;
pub mod whole_body_ik;
pub mod wrench_distribution;
