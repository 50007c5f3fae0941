//! The pattern worker of the HRP-4 stack (docs/design.md §6): answers the rt-loop's plan requests with
//! previews, asynchronously, at lower priority on the other core.
//!
//! Generators, one per file: [`standing`] (no footstep plan), [`lmpc`] (linear MPC, solved by
//! [`dual_qp`]), [`foot_guided`] (closed-form foot-guided control with step-timing adaptation);
//! [`swing`] gives the swing-foot trajectories, [`pendulum_harness`] closes each generator's loop
//! on an ideal pendulum. The worker process answers with the standing pattern until walking is
//! wired (issue 5).

#![warn(missing_docs)]

pub mod capture_problem;
pub mod dual_qp;
pub mod foot_guided;
pub mod foot_guided_generator;
pub mod footstep_timeline;
pub mod generators;
pub mod lmpc;
pub mod lmpc_generator;
pub mod pendulum_harness;
pub mod process;
pub mod standing;
pub mod swing;
pub mod vhip_generator;
pub mod walking_pattern;
