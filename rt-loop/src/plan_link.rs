//! The rt-loop's side of the pattern worker: the previews it receives, the reference it samples
//! from them, and the plan requests it sends (docs/design.md §2, §4, §5 step 3).
//!
//! It never blocks on the worker, with one exception: in lockstep simulated time stands still
//! while the loop waits (bounded in wall time) for the preview whose modelled latency is due, so
//! that the run stays deterministic. Once the supervisor says it restarted a dead worker, time
//! waits for the new worker's first answer (up to [`LOCKSTEP_RESTART_WAIT`]), so that where the
//! walk resumes does not depend on how long the process took to start on this machine.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::ipc;
use nalgebra::Vector2;
use rt_support::{clock, component::Component, signals};
use shm_types::{services, wake, ContactPhase, PlanRequest, Preview, PreviewSample, Telemetry, PLANNED_FOOTHOLDS};

use crate::anchor_estimate::AnchorEstimate;
use crate::fault::Fault;
use crate::reference::{PreviewTracker, Reference};
use crate::stats::RunStats;
use crate::walk_supervisor::WalkSupervisor;

/// Wall time the lockstep loop waits for a preview that is due before it declares the worker
/// unresponsive and carries on with the last preview.
const LOCKSTEP_PREVIEW_WAIT: Duration = Duration::from_millis(500);
/// The same for the first preview of a worker the supervisor restarted (it loads the model and
/// plans from scratch first); below the lockstep HAL's 2 s watchdog on commands.
const LOCKSTEP_RESTART_WAIT: Duration = Duration::from_millis(1500);

/// The worker's ports, as the rt-loop opens them.
pub struct WorkerPorts {
    /// The previews.
    pub previews: Subscriber<ipc::Service, Preview, ()>,
    /// Their notifications.
    pub preview_event: Listener<ipc::Service>,
    /// The plan requests.
    pub requests: Publisher<ipc::Service, PlanRequest, ()>,
    /// Their notifications.
    pub request_event: Notifier<ipc::Service>,
    /// The supervisor's notification that it restarted the worker.
    pub restarts: Listener<ipc::Service>,
}

/// What a plan request says besides the walk's own state.
pub struct RequestInput<'a> {
    /// The cycle.
    pub cycle: u64,
    /// The frame's time stamp [ns].
    pub stamp_ns: u64,
    /// When the command went out [ns, monotonic].
    pub publish_mono_ns: u64,
    /// The walk.
    pub walk: &'a WalkSupervisor,
    /// The stabilizer's DCM error, when it has one.
    pub dcm_error: Option<Vector2<f64>>,
    /// The cycle's reference sample.
    pub reference: Option<&'a PreviewSample>,
    /// The estimate (the request's state before the first preview).
    pub estimate: &'a AnchorEstimate,
}

/// The previews in use, the plan requests, and the lockstep waits for the worker.
pub struct PlanLink {
    ports: WorkerPorts,
    previews: PreviewTracker,
    request: PlanRequest,
    lockstep: bool,
    replan_every_cycles: u64,
    pending_request_cycle: Option<u64>,
    worker_unresponsive: bool,
    awaiting_restarted_worker: bool,
    /// Wall time the cycle waited for the worker [ns] (lockstep; not compute time).
    waited_ns: u64,
    /// The reference the cycle used (after the walk or safe mode held it).
    in_use: Reference,
}

impl PlanLink {
    /// The link over the worker's ports; `latency_cycles` is the lockstep worker latency (ignored
    /// in real time), and a request goes out every `replan_every_cycles`.
    pub fn new(ports: WorkerPorts, lockstep: bool, latency_cycles: u32, replan_every_cycles: u32) -> Self {
        Self {
            ports,
            previews: PreviewTracker::new(if lockstep { u64::from(latency_cycles) } else { 0 }),
            request: PlanRequest::zeroed(),
            lockstep,
            replan_every_cycles: u64::from(replan_every_cycles),
            pending_request_cycle: None,
            worker_unresponsive: false,
            awaiting_restarted_worker: false,
            waited_ns: 0,
            in_use: Reference { sample: None, age_cycles: u32::MAX, held: false, start_cycle: None },
        }
    }

    /// The reference the cycle used in the end, for the telemetry.
    pub fn set_in_use(&mut self, reference: Reference) {
        self.in_use = reference;
    }

    /// The previews in use.
    pub fn previews(&self) -> &PreviewTracker {
        &self.previews
    }

    /// Wall time this cycle waited for the worker [ns] (lockstep; 0 otherwise).
    pub fn waited_ns(&self) -> u64 {
        self.waited_ns
    }

    /// In lockstep, the preview requested L cycles ago is due now: waits for it (simulated time
    /// stands still) unless the worker is known to be unresponsive.
    fn wait_for_due_preview(&mut self, cycle: u64, stats: &mut RunStats) {
        let Some(requested) = self.pending_request_cycle else { return };
        if !self.lockstep || cycle < requested + self.previews.latency_cycles() {
            return;
        }
        if !self.previews.has_answer_to(requested) && !self.worker_unresponsive {
            let limit = if self.awaiting_restarted_worker { LOCKSTEP_RESTART_WAIT } else { LOCKSTEP_PREVIEW_WAIT };
            let wait_start = clock::monotonic_ns();
            while !self.previews.has_answer_to(requested) {
                if clock::monotonic_ns() - wait_start > limit.as_nanos() as u64 || signals::termination_requested() {
                    self.worker_unresponsive = true;
                    stats.worker_timeouts += 1;
                    break;
                }
                // A worker that subscribed after the request was sent gets it from the service's
                // history when the publisher updates its connections.
                let _ = self.ports.requests.update_connections();
                let _ = wake::wait(&self.ports.preview_event, Duration::from_millis(5));
                self.previews.poll(&self.ports.previews, cycle);
            }
            self.waited_ns = clock::monotonic_ns() - wait_start;
            self.awaiting_restarted_worker = false;
        }
        self.pending_request_cycle = None;
    }

    /// Sends the cycle's plan request when one is due and the walk asks for a pattern.
    pub fn request(&mut self, input: &RequestInput<'_>, stats: &mut RunStats) {
        if !input.cycle.is_multiple_of(self.replan_every_cycles) {
            return;
        }
        let Some((pattern_cycle, halted)) = input.walk.request_pattern_cycle(input.cycle) else { return };
        let request = &mut self.request;
        request.header.seq += 1;
        request.header.stamp_ns = input.stamp_ns;
        request.header.publish_mono_ns = input.publish_mono_ns;
        request.cycle = input.cycle;
        request.pattern_cycle = pattern_cycle;
        request.header.flags = if halted { PlanRequest::FLAG_HALTED } else { 0 };
        request.stance = if halted { input.walk.halted_stance() } else { [[0.0; 4]; 2] };
        if let Some(e) = input.dcm_error {
            request.header.flags |= PlanRequest::FLAG_DCM_ERROR;
            request.dcm_error = [e.x, e.y];
        }
        request.steps_completed = input.walk.steps_completed();
        match input.reference {
            Some(s) => {
                request.com = s.com;
                request.com_velocity = s.com_velocity;
                request.com_acceleration = s.com_acceleration;
                request.zmp = s.zmp;
                request.phase = s.phase;
                request.step_index = s.step;
            }
            None => {
                let com = input.estimate.com;
                request.com = com.into();
                request.zmp = [com.x, com.y, 0.0];
                request.phase = ContactPhase::DoubleSupport.raw();
            }
        }
        if !services::publish(&self.ports.requests, *request) {
            stats.publish_failures.plan_requests += 1;
        }
        let _ = self.ports.request_event.notify();
        if self.pending_request_cycle.is_none() {
            self.pending_request_cycle = Some(input.cycle);
        }
    }
}

impl Component<Telemetry, RunStats> for PlanLink {
    /// The cycle's number and the run's statistics.
    type Input<'a> = (u64, &'a mut RunStats);
    /// The cycle's reference, before the walk holds it.
    type Output = Reference;

    fn process(&mut self, (cycle, stats): (u64, &mut RunStats)) -> Reference {
        self.waited_ns = 0;
        self.previews.poll(&self.ports.previews, cycle);
        if self.lockstep && self.worker_unresponsive && wake::take(&self.ports.restarts) == wake::Woken::Notified {
            self.worker_unresponsive = false;
            self.awaiting_restarted_worker = true;
            stats.worker_restart_waits += 1;
        }
        self.wait_for_due_preview(cycle, stats);
        if self.worker_unresponsive && self.previews.has_answer_to(self.request.cycle) {
            self.worker_unresponsive = false;
        }
        self.previews.reference(cycle)
    }

    fn postprocess(&self, t: &mut Telemetry, _: &mut RunStats) {
        let reference = &self.in_use;
        t.preview_age_cycles = reference.age_cycles;
        t.reference_held = u32::from(reference.held);
        if let Some(s) = reference.sample {
            t.com_ref = s.com;
            t.dcm_ref = s.dcm;
            t.zmp_ref = s.zmp;
            t.phase = s.phase;
            t.step = s.step;
        }
        // The footholds ahead, from the step in progress on.
        t.planned_foothold_steps = [0; PLANNED_FOOTHOLDS];
        let step = reference.sample.map_or(0, |s| s.step);
        let ahead = self.previews.footholds().iter().filter(|f| f.step >= step);
        for (k, f) in ahead.take(PLANNED_FOOTHOLDS).enumerate() {
            t.planned_footholds[k] = f.landing;
            t.planned_foothold_steps[k] = f.step;
        }
    }

    fn stop(&mut self, stats: &mut RunStats) {
        if stats.worker_timeouts > 0 {
            stats.faults.push(Fault::WorkerTimeouts { count: stats.worker_timeouts });
        }
        stats.previews_received = self.previews.received;
        stats.preview_age_max_cycles = (self.previews.received > 0).then_some(self.previews.age_max_cycles);
    }
}
