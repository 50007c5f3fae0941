//! `rt-loop`: the real-time control process. Started by `stack run`; see the crate documentation.

use rt_loop::process;

/// Every heap allocation of the process is counted: the loop reports how many happened after
/// warm-up (`heap_allocations_in_loop`, expected 0).
#[global_allocator]
static ALLOCATOR: rt_support::CountingAllocator = rt_support::CountingAllocator;

fn main() -> std::process::ExitCode {
    rt_support::child_process::child_main(
        "rt-loop",
        "The real-time control process of the HRP-4 stack",
        shm_types::services::release_domain,
        |args| process::run(&args).map(|_| ()),
    )
}
