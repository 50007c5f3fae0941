//! The pattern worker of the HRP-4 stack (docs/design.md §6): answers the rt-loop's plan requests with
//! previews, asynchronously, at lower priority on the other core.
//!
//! A footstep plan is laid out in time by [`footstep_timeline`] and walked by
//! [`walking_pattern`] with one of the generators named in [`generators`] (the LMPC of [`lmpc`],
//! solved by [`dual_qp`]; foot-guided control, [`foot_guided`]; the VHIP's capture problem,
//! [`capture_problem`]); without a plan the worker answers with [`standing`]. A walk on command
//! ([`commanded_walk`]) places its footsteps online from the command in force
//! ([`command_steps`]). [`swing`] gives the swing-foot trajectories. Two harnesses put the
//! generators on an ideal pendulum: [`pendulum_walk`] walks every generator of the registry along
//! a footstep plan through the worker's own entry point, with the rt-loop's DCM feedback; and
//! [`pendulum_harness`], issue 5's benchmark, closes each generator's core on its own schedule.

#![warn(missing_docs)]

pub mod capture_problem;
pub mod command_source;
pub mod command_steps;
pub mod commanded_walk;
pub mod dual_qp;
pub mod foot_guided;
pub mod foot_guided_generator;
pub mod footstep_timeline;
pub mod generators;
pub mod lmpc;
pub mod lmpc_generator;
pub mod pendulum_harness;
pub mod pendulum_walk;
pub mod process;
pub mod standing;
pub mod step_adjustment;
pub mod swing;
pub mod vhip_generator;
pub mod walking_pattern;
