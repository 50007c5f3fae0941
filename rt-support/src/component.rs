//! The lifecycle of a cyclic component of a real-time process, in the spirit of copper-rs' tasks.
//!
//! A component is built before the loop by a fallible constructor of its own (it takes the model
//! and the configuration it needs, and may allocate, open ports, read files). Then:
//!
//! 1. [`Component::start`] once, right before the first cycle (clocks and deadlines start here,
//!    so that the set-up's duration does not count against the first period);
//! 2. [`Component::process`] every cycle, in the pipeline's order;
//! 3. [`Component::postprocess`] every cycle once every component has processed: each writes its
//!    own part of the cycle's telemetry and run statistics;
//! 4. [`Component::stop`] once after the last cycle: its totals and faults into the statistics.
//!
//! `process` and `postprocess` run in the loop: they must not allocate, lock or do I/O beyond
//! the component's shared-memory ports.
//!
//! # Examples
//!
//! ```
//! use rt_support::component::Component;
//!
//! /// Counts cycles and reports the count.
//! struct Counter(u64);
//! #[derive(Default)]
//! struct Telemetry { cycle: u64 }
//! #[derive(Default)]
//! struct Stats { cycles: u64 }
//!
//! impl Component<Telemetry, Stats> for Counter {
//!     type Input<'a> = ();
//!     type Output = u64;
//!     fn process(&mut self, (): ()) -> u64 {
//!         self.0 += 1;
//!         self.0
//!     }
//!     fn postprocess(&self, telemetry: &mut Telemetry, _: &mut Stats) {
//!         telemetry.cycle = self.0;
//!     }
//!     fn stop(&mut self, stats: &mut Stats) {
//!         stats.cycles = self.0;
//!     }
//! }
//!
//! let (mut counter, mut telemetry, mut stats) = (Counter(0), Telemetry::default(), Stats::default());
//! counter.start();
//! for _ in 0..3 {
//!     counter.process(());
//!     counter.postprocess(&mut telemetry, &mut stats);
//! }
//! counter.stop(&mut stats);
//! assert_eq!((telemetry.cycle, stats.cycles), (3, 3));
//! ```

/// A cyclic component with telemetry `T` and run statistics `S` (see the module documentation).
pub trait Component<T, S> {
    /// What the component reads in a cycle.
    type Input<'a>;
    /// What it hands to the next stage.
    type Output;

    /// Once, right before the first cycle.
    fn start(&mut self) {}

    /// One cycle. Must not allocate, lock or do I/O beyond the component's ports.
    fn process(&mut self, input: Self::Input<'_>) -> Self::Output;

    /// The component's part of the cycle's telemetry and statistics. Must not allocate.
    fn postprocess(&self, telemetry: &mut T, stats: &mut S);

    /// Once, after the last cycle: totals and faults into the statistics.
    fn stop(&mut self, _stats: &mut S) {}
}
