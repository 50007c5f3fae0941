//! What the rt-loop measures of its own cycle: compute time per stage, deadlines, and the heap
//! allocations of the loop after warm-up (docs/running.md, "The allocation-free loop").

use rt_support::{alloc_counter, clock, component::Component};
use shm_types::Telemetry;

use crate::fault::Fault;
use crate::stats::{RunStats, STALLS_LISTED};

/// Cycles before allocation counting starts (first connections, first samples).
pub const WARMUP_CYCLES: u64 = 50;

/// When each stage of one cycle ended [ns, monotonic].
#[derive(Debug, Clone, Copy, Default)]
pub struct Stamps {
    /// Woken with the frame.
    pub wake: u64,
    /// Frame read and checked.
    pub read: u64,
    /// Estimate updated.
    pub observer: u64,
    /// Reference sampled and the walk stepped.
    pub reference: u64,
    /// Command computed.
    pub control: u64,
    /// Command published.
    pub command: u64,
    /// Wall time spent waiting for the worker (lockstep; simulated time stood still).
    pub waited: u64,
    /// The frame's publication by the HAL.
    pub frame_published: u64,
}

/// The meter: the allocation counters' bases, the last cycle's stage times and compute time.
pub struct CycleMeter {
    lockstep: bool,
    period_ns: u64,
    heap_base: u64,
    pool_base: u64,
    /// The last cycle's stages [ns] ([`Stamps::stage_ns`]).
    stages: [u64; 5],
    compute: u64,
    /// The thread's CPU time when the previous cycle's command was out [ns] (lockstep only).
    cpu_before: u64,
}

impl CycleMeter {
    /// A meter of a loop with period `period_ns`.
    pub fn new(lockstep: bool, period_ns: u64) -> Self {
        Self { lockstep, period_ns, heap_base: 0, pool_base: 0, stages: [0; 5], compute: 0, cpu_before: 0 }
    }
}

impl Stamps {
    /// Time in each stage [ns]: read, observer, reference (less the wait for the worker),
    /// control, publish.
    fn stage_ns(&self) -> [u64; 5] {
        [
            self.read - self.wake,
            self.observer - self.read,
            self.reference - self.observer - self.waited,
            self.control - self.reference,
            self.command - self.control,
        ]
    }
}

impl Component<Telemetry, RunStats> for CycleMeter {
    /// The cycle, its stamps and the run's statistics.
    type Input<'a> = (u64, Stamps, &'a mut RunStats);
    type Output = ();

    fn start(&mut self) {
        self.heap_base = alloc_counter::heap_allocations();
        self.pool_base = alloc_counter::pool_allocations();
        if self.lockstep {
            self.cpu_before = clock::thread_cpu_ns();
        }
    }

    fn process(&mut self, (cycle, stamps, stats): (u64, Stamps, &mut RunStats)) {
        self.stages = stamps.stage_ns();
        if cycle + 1 == WARMUP_CYCLES {
            // Warm-up is over: from now on small allocations come from the preallocated pool and
            // any call into the system heap is counted against the loop.
            alloc_counter::activate_pool();
            self.heap_base = alloc_counter::heap_allocations();
            self.pool_base = alloc_counter::pool_allocations();
        }
        if cycle >= WARMUP_CYCLES {
            stats.heap_allocations_in_loop = alloc_counter::heap_allocations() - self.heap_base;
            if stats.heap_allocations_in_loop > 0 && stats.first_heap_allocation_cycle.is_none() {
                stats.first_heap_allocation_cycle = Some(cycle);
            }
            stats.pool_allocations_in_loop = alloc_counter::pool_allocations() - self.pool_base;
        }
        let compute = stamps.command - stamps.wake - stamps.waited;
        self.compute = compute;
        if compute > self.period_ns {
            stats.compute_overruns += 1;
            if !self.lockstep {
                stats.deadline_misses += 1;
            }
        }
        // In lockstep, simulated time waits for the command, so wall time says nothing about the
        // deadline (and must not make the run depend on the machine's load): the cycle misses it
        // when the thread's CPU time from one cycle's command to the next (a whole iteration of
        // the loop: the tail of the cycle before, the wait, this cycle) exceeds the period. One
        // sample per cycle, after the command is out: reading a thread's CPU clock is a system
        // call (1 us on this VM), which at the wake-up delayed every command.
        if self.lockstep {
            let cpu = clock::thread_cpu_ns();
            if cpu - self.cpu_before > self.period_ns {
                stats.deadline_misses += 1;
            }
            self.cpu_before = cpu;
        }
        stats.cycles += 1;
        stats.compute.record(compute);
        for (h, ns) in stats.stages.iter_mut().zip(self.stages) {
            h.record(ns);
        }
        stats
            .sensor_to_command
            .record(stamps.command.saturating_sub(stamps.frame_published).saturating_sub(stamps.waited));
    }

    fn postprocess(&self, t: &mut Telemetry, stats: &mut RunStats) {
        t.heap_allocations_in_loop = stats.heap_allocations_in_loop;
        t.pool_allocations_in_loop = stats.pool_allocations_in_loop;
        t.compute_ns = self.compute;
        let [read, observer, reference, control, publish] = self.stages;
        t.stages.read_ns = read as u32;
        t.stages.observer_ns = observer as u32;
        t.stages.reference_ns = reference as u32;
        t.stages.control_ns = control as u32;
        t.stages.publish_ns = publish as u32;
    }

    /// The pool's high water, and the stalls as faults.
    fn stop(&mut self, stats: &mut RunStats) {
        alloc_counter::deactivate_pool();
        stats.pool_high_water = alloc_counter::pool_high_water();
        for stall in stats.stalls.iter().take(stats.stall_count as usize) {
            stats.faults.push(Fault::Stall {
                periods: stall.periods,
                ms: stall.ns as f64 * 1e-6,
                before_s: stall.at_s,
            });
        }
        if stats.stall_count > STALLS_LISTED as u64 {
            stats.faults.push(Fault::MoreStalls { count: stats.stall_count - STALLS_LISTED as u64 });
        }
    }
}
