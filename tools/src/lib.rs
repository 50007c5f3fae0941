//! The `stack` command of the HRP-4 stack: `stack run` launches and supervises the processes
//! (DESIGN §9); `stack validate` checks a scenario without starting anything.

#![warn(missing_docs)]

pub mod summary;
pub mod supervisor;
