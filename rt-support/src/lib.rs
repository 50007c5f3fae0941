//! Real-time platform layer of the stack (the "pal" of iceoryx2's layering): monotonic clock and
//! absolute-deadline sleeps, real-time set-up (CPU pinning, SCHED_FIFO, `mlockall`, prefaulting),
//! termination signals, an allocation-free latency histogram, the counting global allocator
//! with its real-time block pool, and the lifecycle of a cyclic component.
//!
//! Nothing here allocates after construction, so every function may be called from the
//! real-time loop.
//!
//! # Examples
//!
//! ```
//! use rt_support::{clock, LatencyHistogram};
//! let mut h = LatencyHistogram::new();
//! let start = clock::monotonic_ns();
//! clock::sleep_until_ns(start + 100_000);
//! h.record(clock::monotonic_ns() - start);
//! assert!(h.max() >= 100_000);
//! ```

#![warn(missing_docs)]
#![deny(clippy::disallowed_types)]

pub mod alloc_counter;
pub mod child_process;
pub mod clock;
pub mod component;
pub mod fs;
pub mod histogram;
pub mod rt_setup;
pub mod signals;

pub use alloc_counter::CountingAllocator;
pub use histogram::LatencyHistogram;
pub use rt_setup::{RtSettings, RtSetupReport};
