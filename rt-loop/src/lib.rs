//! The real-time process of the HRP-4 stack (docs/design.md §4, §5): a pinned, SCHED_FIFO, 5 ms loop
//! that allocates nothing, locks nothing and does no I/O after start-up.
//!
//! One algorithm per file: [`anchor_estimate`] (standing base and CoM estimate),
//! [`hold_posture`] (the controller of `stabilizer = "none"`), [`reference`] (preview sampling);
//! [`process`] wires them into the cycle.

#![warn(missing_docs)]
#![deny(clippy::disallowed_types)]

pub mod anchor_estimate;
pub mod attitude_estimator;
pub mod com_calibration;
pub mod contact_switching;
pub mod controller;
pub mod controllers;
pub mod dcm_feedback;
pub mod dcm_stabilizer;
pub mod dense_qp;
pub mod footstep_follower;
pub mod hold_posture;
pub mod process;
pub mod reference;
pub mod sensor_watchdog;
pub mod stats;
pub mod stiffness_probe;
pub mod support_area;
pub mod vhip_stabilizer;
pub mod walk_supervisor;
pub mod whole_body_admittance;
pub mod whole_body_ik;
pub mod wrench_distribution;
