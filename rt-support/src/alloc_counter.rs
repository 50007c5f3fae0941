//! The global allocator of the real-time process: it counts every call into the system heap, and
//! once the loop is running it serves small allocations from a preallocated, lock-free block pool
//! instead of the heap.
//!
//! Why a pool: iceoryx2 0.10 creates one reference-counted bookkeeping object (an `Rc`, ~40 bytes)
//! per loaned sample on the publisher side (upstream issue eclipse-iceoryx/iceoryx2#101, "Introduce
//! `Rc` with custom allocator"), so every publish would call `malloc`; a subscriber that connects to a
//! new publisher (a restarted worker) allocates its connection state too. While the pool is active
//! ([`activate_pool`]), requests of at most [`POOL_BLOCK`] bytes are served in O(1) from a static,
//! prefaulted array without any lock or syscall, and returned to it on free. Anything else still
//! goes to the system heap and is counted in [`heap_allocations`], so a test can prove that the
//! loop never calls the system allocator ([`heap_allocations`] unchanged), and that the pool does
//! not grow ([`pool_high_water`] bounded).
//!
//! A binary installs it and reads the counters around the section under test:
//!
//! ```
//! #[global_allocator]
//! static ALLOCATOR: rt_support::CountingAllocator = rt_support::CountingAllocator;
//!
//! fn main() {
//!     use rt_support::alloc_counter::*;
//!     let before = heap_allocations();
//!     let v = std::hint::black_box(vec![1u8; 16]);
//!     assert!(heap_allocations() > before);
//!     activate_pool();
//!     let heap_before = heap_allocations();
//!     let small = std::hint::black_box(Box::new([7u8; 32])); // from the pool
//!     let large = std::hint::black_box(vec![0u8; 4096]); // too large: system heap
//!     assert_eq!(pool_allocations(), 1);
//!     assert_eq!(heap_allocations(), heap_before + 1);
//!     drop((small, large, v));
//!     assert_eq!(pool_in_use(), 0);
//! }
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

/// Size of a pool block [bytes]; larger requests go to the system heap. 1 KiB: the largest
/// request seen in the loop is the ~480-byte connection state iceoryx2 builds when a restarted
/// pattern worker's publisher appears.
pub const POOL_BLOCK: usize = 1024;
/// Number of pool blocks (1 MiB in all).
pub const POOL_BLOCKS: usize = 1024;
/// Largest alignment a pool block satisfies [bytes].
const POOL_ALIGN: usize = 64;
const NONE: u32 = u32::MAX;

static HEAP_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static LARGEST_HEAP_REQUEST_ACTIVE: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Const-initialised, no destructor: reading or bumping it never allocates, so the allocator
    // itself may use it.
    static THREAD_HEAP_ALLOCATIONS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}
static POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_ACTIVE: AtomicBool = AtomicBool::new(false);
static POOL_IN_USE: AtomicUsize = AtomicUsize::new(0);
static POOL_HIGH_WATER: AtomicUsize = AtomicUsize::new(0);
/// Head of the free list: `(tag << 32) | index`; the tag defeats ABA.
static FREE_HEAD: AtomicU64 = AtomicU64::new(NONE as u64);
static POOL_INITIALISED: AtomicBool = AtomicBool::new(false);

#[repr(C, align(64))]
struct Pool {
    blocks: UnsafeCell<[[u8; POOL_BLOCK]; POOL_BLOCKS]>,
    next: [AtomicU64; POOL_BLOCKS],
}

// SAFETY: a block is owned by exactly one user between its pop and its push; `next` is atomic.
unsafe impl Sync for Pool {}

static POOL: Pool = Pool {
    blocks: UnsafeCell::new([[0; POOL_BLOCK]; POOL_BLOCKS]),
    next: [const { AtomicU64::new(NONE as u64) }; POOL_BLOCKS],
};

fn pool_range() -> (usize, usize) {
    let start = POOL.blocks.get() as usize;
    (start, start + POOL_BLOCK * POOL_BLOCKS)
}

fn pool_pop() -> Option<*mut u8> {
    let mut head = FREE_HEAD.load(Ordering::Acquire);
    loop {
        let index = (head & 0xffff_ffff) as u32;
        if index == NONE {
            return None;
        }
        let next = POOL.next[index as usize].load(Ordering::Relaxed) & 0xffff_ffff;
        let tag = (head >> 32).wrapping_add(1);
        match FREE_HEAD.compare_exchange_weak(head, (tag << 32) | next, Ordering::AcqRel, Ordering::Acquire) {
            Ok(_) => return Some((pool_range().0 + index as usize * POOL_BLOCK) as *mut u8),
            Err(current) => head = current,
        }
    }
}

fn pool_push(ptr: *mut u8) {
    let index = ((ptr as usize - pool_range().0) / POOL_BLOCK) as u64;
    let mut head = FREE_HEAD.load(Ordering::Acquire);
    loop {
        POOL.next[index as usize].store(head & 0xffff_ffff, Ordering::Relaxed);
        let tag = (head >> 32).wrapping_add(1);
        match FREE_HEAD.compare_exchange_weak(head, (tag << 32) | index, Ordering::AcqRel, Ordering::Acquire) {
            Ok(_) => return,
            Err(current) => head = current,
        }
    }
}

/// Links every block into the free list and touches it (prefault); idempotent.
fn init_pool() {
    if POOL_INITIALISED.swap(true, Ordering::AcqRel) {
        return;
    }
    for i in (0..POOL_BLOCKS).rev() {
        // SAFETY: no block has been handed out yet; touching one byte of each page prefaults it.
        unsafe { (*POOL.blocks.get())[i][0] = 0 };
        pool_push((pool_range().0 + i * POOL_BLOCK) as *mut u8);
    }
}

/// The system allocator, counting every allocation, and serving small ones from the pool once
/// [`activate_pool`] has been called.
#[derive(Debug, Default, Clone, Copy)]
pub struct CountingAllocator;

impl CountingAllocator {
    fn try_pool(layout: Layout) -> Option<*mut u8> {
        if !POOL_ACTIVE.load(Ordering::Relaxed) || layout.size() > POOL_BLOCK || layout.align() > POOL_ALIGN {
            return None;
        }
        let ptr = pool_pop()?;
        POOL_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        let in_use = POOL_IN_USE.fetch_add(1, Ordering::Relaxed) + 1;
        POOL_HIGH_WATER.fetch_max(in_use, Ordering::Relaxed);
        Some(ptr)
    }

    fn count_heap(size: usize) {
        HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        let _ = THREAD_HEAP_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        if POOL_ACTIVE.load(Ordering::Relaxed) {
            LARGEST_HEAP_REQUEST_ACTIVE.fetch_max(size, Ordering::Relaxed);
        }
    }

    fn is_pool(ptr: *mut u8) -> bool {
        let (start, end) = pool_range();
        (start..end).contains(&(ptr as usize))
    }
}

// SAFETY: pool blocks are 64-byte aligned, POOL_BLOCK bytes long and owned by one user between
// pop and push; everything else is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if let Some(ptr) = Self::try_pool(layout) {
            return ptr;
        }
        Self::count_heap(layout.size());
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if let Some(ptr) = Self::try_pool(layout) {
            // SAFETY: the block is at least `layout.size()` bytes and ours.
            unsafe { ptr.write_bytes(0, layout.size()) };
            return ptr;
        }
        Self::count_heap(layout.size());
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if Self::is_pool(ptr) {
            if new_size <= POOL_BLOCK {
                return ptr;
            }
            // SAFETY: a fresh allocation of the new size, then copy and free the block.
            let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
            let new = unsafe { self.alloc(new_layout) };
            if !new.is_null() {
                // SAFETY: both regions are valid for `layout.size()` bytes and distinct.
                unsafe { std::ptr::copy_nonoverlapping(ptr, new, layout.size()) };
                unsafe { self.dealloc(ptr, layout) };
            }
            return new;
        }
        Self::count_heap(new_size);
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if Self::is_pool(ptr) {
            POOL_IN_USE.fetch_sub(1, Ordering::Relaxed);
            pool_push(ptr);
            return;
        }
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Calls into the system heap (allocations and reallocations) made by the process so far, when
/// [`CountingAllocator`] is its global allocator; 0 otherwise.
pub fn heap_allocations() -> u64 {
    HEAP_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Calls into the system heap made by the calling thread so far: what a test that shares its
/// process with a test harness (whose threads allocate when they like) should look at.
pub fn thread_heap_allocations() -> u64 {
    THREAD_HEAP_ALLOCATIONS.try_with(std::cell::Cell::get).unwrap_or(0)
}

/// Largest request [bytes] that went to the system heap while the pool was active (0: none):
/// what to look at when the loop is caught allocating.
pub fn largest_heap_request_while_active() -> usize {
    LARGEST_HEAP_REQUEST_ACTIVE.load(Ordering::Relaxed)
}

/// Allocations served by the pool so far.
pub fn pool_allocations() -> u64 {
    POOL_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Pool blocks in use now.
pub fn pool_in_use() -> usize {
    POOL_IN_USE.load(Ordering::Relaxed)
}

/// Largest number of pool blocks in use at once so far.
pub fn pool_high_water() -> usize {
    POOL_HIGH_WATER.load(Ordering::Relaxed)
}

/// From now on, serve small allocations from the pool (prefaulting it on first call). Call it
/// once start-up is over, from a process whose allocations after that are the loop's.
pub fn activate_pool() {
    init_pool();
    POOL_ACTIVE.store(true, Ordering::Release);
}

/// Stops serving new allocations from the pool (blocks already handed out are still freed into
/// it).
pub fn deactivate_pool() {
    POOL_ACTIVE.store(false, Ordering::Release);
}
