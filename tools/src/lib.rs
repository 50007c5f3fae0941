//! The `stack` command of the HRP-4 stack: `stack run` launches and supervises the processes
//! (docs/design.md §9); `stack validate` checks a scenario without starting anything; `stack log` is the
//! MCAP logger process that `stack run --log` starts.

#![warn(missing_docs)]

pub mod bench;
pub mod foxglove_scene;
pub mod gamepad;
pub mod live;
pub mod log_schema;
pub mod logger;
pub mod plot;
pub mod poles;
pub mod push_search;
pub mod render;
pub mod summary;
pub mod supervisor;
pub mod sweep;
pub mod teleop;
pub mod vhip_push;
