//! The reference of the cycle: the newest usable preview of the pattern worker, sampled at the
//! current cycle (docs/design.md §2, §5 step 3).
//!
//! Previews stay in shared memory (zero-copy): the tracker holds the iceoryx2 sample in use and
//! the next one received. A preview becomes usable when it arrives (real time) or, in lockstep,
//! from the cycle of its request plus the modelled worker latency `L` (docs/design.md §4), so that a
//! lockstep run does not depend on how fast the worker happened to answer. A preview that has run
//! out is held at its last sample (stand still over the current support) and flagged.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use iceoryx2::sample::Sample;
use shm_types::{Preview, PreviewFoothold, PreviewSample};

type PreviewSampleRef = Sample<ipc::Service, Preview, ()>;

/// What the cycle uses as its reference.
#[derive(Debug, Clone, Copy)]
pub struct Reference {
    /// The sample, `None` before the first preview.
    pub sample: Option<PreviewSample>,
    /// Age of the preview in use [cycles] (`u32::MAX` when none).
    pub age_cycles: u32,
    /// Whether the preview has run out and its last sample is held.
    pub held: bool,
    /// Cycle of the request the preview in use answers (`None` before the first preview).
    pub start_cycle: Option<u64>,
}

/// Tracks the previews received and picks the one in use.
#[derive(Debug)]
pub struct PreviewTracker {
    current: Option<PreviewSampleRef>,
    pending: Option<PreviewSampleRef>,
    latency_cycles: u64,
    /// Previews received so far.
    pub received: u64,
    /// Largest age of the preview in use so far [cycles].
    pub age_max_cycles: u32,
    /// Previews refused (wrong ABI version, empty).
    pub rejected: u64,
}

impl PreviewTracker {
    /// A tracker; `latency_cycles` is the lockstep worker latency `L` (0 in real time).
    pub fn new(latency_cycles: u64) -> Self {
        Self { current: None, pending: None, latency_cycles, received: 0, age_max_cycles: 0, rejected: 0 }
    }

    /// The modelled worker latency `L` [cycles] (0 in real time).
    pub fn latency_cycles(&self) -> u64 {
        self.latency_cycles
    }

    /// Takes every preview that has arrived (the newest becomes the pending one) and makes the
    /// pending one current once usable at `cycle`. Allocation-free.
    pub fn poll(&mut self, subscriber: &Subscriber<ipc::Service, Preview, ()>, cycle: u64) {
        loop {
            // Release the older pending preview before borrowing the next one.
            if subscriber.has_samples().unwrap_or(false) {
                self.pending = None;
            }
            match subscriber.receive() {
                Ok(Some(sample)) => {
                    if !sample.header.is_compatible() || sample.sample_count == 0 {
                        self.rejected += 1;
                        continue;
                    }
                    self.received += 1;
                    self.pending = Some(sample);
                }
                _ => break,
            }
        }
        if let Some(p) = &self.pending {
            if p.start_cycle + self.latency_cycles <= cycle {
                self.current = self.pending.take();
            }
        }
    }

    /// The footholds of the preview in use (none before the first).
    pub fn footholds(&self) -> &[PreviewFoothold] {
        match &self.current {
            Some(p) => &p.footholds[..(p.foothold_count as usize).min(p.footholds.len())],
            None => &[],
        }
    }

    /// Whether a preview answering a request made at `request_cycle` or later has arrived.
    pub fn has_answer_to(&self, request_cycle: u64) -> bool {
        [&self.pending, &self.current].iter().any(|p| p.as_ref().is_some_and(|p| p.start_cycle >= request_cycle))
    }

    /// The reference at `cycle`.
    pub fn reference(&mut self, cycle: u64) -> Reference {
        match &self.current {
            None => Reference { sample: None, age_cycles: u32::MAX, held: false, start_cycle: None },
            Some(p) => {
                let age = cycle.saturating_sub(p.start_cycle).min(u64::from(u32::MAX - 1)) as u32;
                self.age_max_cycles = self.age_max_cycles.max(age);
                Reference {
                    sample: p.sample_at(cycle).copied(),
                    age_cycles: age,
                    held: p.is_exhausted_at(cycle),
                    start_cycle: Some(p.start_cycle),
                }
            }
        }
    }
}
