//! The pattern worker of the HRP-4 stack (DESIGN §6): answers the rt-loop's plan requests with
//! previews, asynchronously, at lower priority on the other core.
//!
//! Generators, one per file: [`standing`] (no footstep plan) for now; the walking generators
//! (linear MPC, foot-guided control, VHIP capturability) plug in beside it.

#![warn(missing_docs)]

pub mod process;
pub mod standing;
