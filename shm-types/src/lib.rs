//! Shared-memory message types of the HRP-4 stack (docs/design.md §2).
//!
//! Every payload is `#[repr(C)]`, [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend), of fixed
//! size and free of heap pointers, so that it can live in an iceoryx2 shared-memory segment and
//! be read by another process without copying or deserialising. Each message starts with a
//! [`Header`] carrying the ABI version, a sequence number and monotonic timestamps.
//!
//! The service names and their quality of service live in [`services`]: every process opens its
//! ports through those functions, so that the QoS of a service is defined in one place.
//!
//! # Examples
//!
//! ```
//! use shm_types::{SensorFrame, ABI_VERSION};
//! let frame = SensorFrame::zeroed();
//! assert_eq!(frame.header.abi_version, ABI_VERSION);
//! assert!(frame.joints().is_empty());
//! ```

#![warn(missing_docs)]

pub mod messages;
pub mod services;
pub mod wake;

pub use messages::*;
