//! A global allocator that counts heap allocations, to prove that a loop allocates nothing.
//!
//! A binary installs it as its global allocator and reads [`allocations`] before and after the
//! section under test. Counting costs one relaxed atomic increment per allocation.
//!
//! ```
//! #[global_allocator]
//! static ALLOCATOR: rt_support::CountingAllocator = rt_support::CountingAllocator;
//!
//! fn main() {
//!     let before = rt_support::alloc_counter::allocations();
//!     let v = std::hint::black_box(vec![1u8; 16]);
//!     assert!(rt_support::alloc_counter::allocations() > before);
//!     let between = rt_support::alloc_counter::allocations();
//!     let sum: u32 = v.iter().map(|&x| u32::from(x)).sum();
//!     assert_eq!(sum, 16);
//!     assert_eq!(rt_support::alloc_counter::allocations(), between);
//! }
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// The system allocator, counting every allocation and reallocation.
#[derive(Debug, Default, Clone, Copy)]
pub struct CountingAllocator;

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations (including reallocations) made by the process so far, when [`CountingAllocator`]
/// is its global allocator; 0 otherwise.
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}
