//! The rt-loop process: set-up, then the 5 ms cycle (docs/design.md §4, §5).
//!
//! Everything is allocated and connected before the loop; the loop then reads the newest sensor
//! frame, estimates, samples the reference, runs the controller, publishes the command (echoing
//! the sensor sequence number), the plan request and the telemetry. It never blocks on the worker:
//! the one exception is lockstep, where simulated time stands still and the loop waits (bounded in
//! wall time) for the preview whose modelled latency is due, so that the run stays deterministic.

use iceoryx2::port::update_connections::UpdateConnections;
use robot_model::pendulum::lipm_omega;
use std::fmt;
use std::time::Duration;

use robot_model::scenario::{Clock, Mode, Scenario, CONTROL_PERIOD_NS};
use robot_model::stance::{self, Stance};
use robot_model::{ConfigError, Model};
use rt_support::{alloc_counter, child_process::ChildArgs, clock, rt_setup, signals};
use serde_json::json;
use shm_types::services::{self, Domain, ServiceError};
use shm_types::wake;
use shm_types::{
    ContactPhase, JointCommand, PlanRequest, PreviewSample, SensorFrame, Telemetry, LEFT, MAX_JOINTS, RIGHT,
};

use crate::anchor_estimate::AnchorEstimate;
use crate::controller::CycleInput;
use crate::footstep_follower::FootstepFollower;
use crate::reference::PreviewTracker;
use crate::sensor_watchdog::{FrameCheck, SensorWatchdog};
use crate::stats::{percentiles_us, RunStats, STALLS_LISTED};
use crate::support_area;
use crate::walk_supervisor::WalkSupervisor;

/// Cycles before allocation counting starts (first connections, first samples).
pub const WARMUP_CYCLES: u64 = 50;
/// Wall time without a sensor frame after which the rt-loop gives up on the HAL.
const SENSOR_TIMEOUT: Duration = Duration::from_secs(3);
/// Shortest wait for a sensor frame [ns] (a miss was just counted, or is due).
const MIN_WAIT_NS: u64 = 50_000;
/// Wall time the lockstep loop waits for a preview that is due before it declares the worker
/// unresponsive and carries on with the last preview.
const LOCKSTEP_PREVIEW_WAIT: Duration = Duration::from_millis(500);
/// The same for the first preview of a worker the supervisor restarted (it loads the model and
/// plans from scratch first); below the lockstep HAL's 2 s watchdog on commands.
const LOCKSTEP_RESTART_WAIT: Duration = Duration::from_millis(1500);

/// Errors that stop the rt-loop before its loop starts.
#[derive(Debug)]
pub enum RtLoopError {
    /// Invalid scenario or robot configuration.
    Config(ConfigError),
    /// Shared memory could not be set up.
    Service(ServiceError),
    /// A port could not be created.
    Port(services::PortError),
    /// No valid first sensor frame arrived.
    NoSensorFrame,
    /// The model has more joints than the messages carry.
    TooManyJoints(usize),
    /// The stabilizer's frames (soles, chest) named by the robot configuration are not links of
    /// the model.
    MissingFrames,
    /// The summary could not be written.
    Summary(String),
    /// The robot does not stand in the plan's initial stance.
    StanceMismatch {
        /// The plan's stance.
        plan: String,
        /// The measured one.
        measured: String,
    },
}

impl fmt::Display for RtLoopError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => write!(f, "{e}"),
            Self::Service(e) => write!(f, "{e}"),
            Self::Port(e) => write!(f, "{e}"),
            Self::NoSensorFrame => write!(f, "no valid sensor frame within {} s", SENSOR_TIMEOUT.as_secs()),
            Self::TooManyJoints(n) => write!(f, "the model has {n} joints, messages carry at most {MAX_JOINTS}"),
            Self::MissingFrames => write!(f, "the robot configuration's frames are missing from the model"),
            Self::Summary(e) => write!(f, "cannot write summary: {e}"),
            Self::StanceMismatch { plan, measured } => write!(
                f,
                "the robot does not stand in the plan's initial stance (tolerance {} m, {} rad per sole); nothing was commanded\n  plan:     {plan}\n  measured: {measured}",
                stance::MATCH_TOLERANCE_M,
                stance::MATCH_TOLERANCE_RAD
            ),
        }
    }
}

impl std::error::Error for RtLoopError {}

impl From<ConfigError> for RtLoopError {
    fn from(e: ConfigError) -> Self {
        Self::Config(e)
    }
}

impl From<ServiceError> for RtLoopError {
    fn from(e: ServiceError) -> Self {
        Self::Service(e)
    }
}

fn port_err(e: impl Into<services::PortError>) -> RtLoopError {
    RtLoopError::Port(e.into())
}

/// Largest DCM error [m] with which a halted walk resumes (at rest over its support).
const RESUME_DCM_ERROR_M: f64 = 0.02;

/// Why the loop stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The HAL's last frame was answered.
    Completed,
    /// SIGINT or SIGTERM.
    Signal,
    /// No sensor frame for [`SENSOR_TIMEOUT`].
    SensorTimeout,
}

/// Runs a bare absolute-deadline `clock_nanosleep` loop of `cycles` periods (the cyclictest
/// equivalent) and records each wake-up's lateness.
pub fn baseline_loop(cycles: u32, histogram: &mut rt_support::LatencyHistogram) {
    let mut deadline = clock::monotonic_ns() + CONTROL_PERIOD_NS;
    for _ in 0..cycles {
        clock::sleep_until_ns(deadline);
        histogram.record(clock::monotonic_ns().saturating_sub(deadline));
        deadline += CONTROL_PERIOD_NS;
        if signals::termination_requested() {
            return;
        }
    }
}

/// Runs the rt-loop until the HAL's last frame, a signal, or a sensor timeout; writes the summary.
pub fn run(options: &ChildArgs) -> Result<RunStats, RtLoopError> {
    signals::install_termination_handler();
    let scenario = Scenario::from_file(&options.scenario)?;
    let robot = scenario.robot_config()?;
    let model: Model = robot.load_model()?;
    let n = model.joint_count();
    if n > MAX_JOINTS {
        return Err(RtLoopError::TooManyJoints(n));
    }
    let lockstep = scenario.mode == Mode::Lockstep;
    let clock_source = if lockstep { Clock::Hal } else { scenario.rt.clock };

    let domain = Domain::new(&options.domain)?;
    let node = domain.node("rt_loop")?;
    // The sensor subscriber exists before the command publisher: the HAL starts publishing once
    // it sees the command publisher.
    let sensors = services::sensors(&node)?;
    let sensor_subscriber =
        sensors.subscriber_builder().buffer_size(services::CONTROL_BUFFER).create().map_err(port_err)?;
    let sensor_event = services::sensors_event(&node)?;
    let sensor_listener = sensor_event.listener_builder().create().map_err(port_err)?;
    let previews = services::previews(&node)?;
    let preview_subscriber = previews.subscriber_builder().create().map_err(port_err)?;
    let preview_event = services::previews_event(&node)?;
    let preview_listener = preview_event.listener_builder().create().map_err(port_err)?;
    let plan_requests = services::plan_requests(&node)?;
    let plan_publisher = plan_requests.publisher_builder().create().map_err(port_err)?;
    let plan_event = services::plan_requests_event(&node)?;
    let plan_notifier = plan_event.notifier_builder().create().map_err(port_err)?;
    let telemetry = services::telemetry(&node)?;
    let telemetry_publisher = telemetry.publisher_builder().create().map_err(port_err)?;
    let command_event = services::commands_event(&node)?;
    let command_notifier = command_event.notifier_builder().create().map_err(port_err)?;
    let restart_event = services::worker_restarts_event(&node)?;
    let restart_listener = restart_event.listener_builder().create().map_err(port_err)?;

    let mut stats = RunStats::new();
    let report = rt_setup::apply(&rt_setup::RtSettings {
        core: Some(robot.rt.core),
        fifo_priority: Some(robot.rt.priority),
        lock_memory: true,
        prefault_stack_bytes: 512 * 1024,
        prefault_heap_bytes: 8 << 20,
        ..Default::default()
    });
    report.warn("rt-loop");
    // The baseline runs before the command publisher exists: the HAL waits for it, so the
    // baseline sees the same machine as the loop will, minus the stack's own traffic.
    if !lockstep && scenario.rt.baseline_cycles > 0 {
        baseline_loop(scenario.rt.baseline_cycles, &mut stats.baseline_wake_latency);
    }
    let commands = services::commands(&node)?;
    let command_publisher = commands.publisher_builder().create().map_err(port_err)?;

    // First valid frame: the controller starts from it.
    let mut frame;
    let wait_start = clock::monotonic_ns();
    loop {
        if let Ok(Some(sample)) = sensor_subscriber.receive() {
            if sample.header.is_compatible() && sample.is_finite() && sample.joint_count as usize == n {
                frame = *sample;
                break;
            }
        }
        if signals::termination_requested() {
            return finish(options, &scenario, &report, stats, StopReason::Signal);
        }
        if clock::monotonic_ns() - wait_start > SENSOR_TIMEOUT.as_nanos() as u64 {
            return Err(RtLoopError::NoSensorFrame);
        }
        let _ = wake::wait(&sensor_listener, Duration::from_millis(10));
    }
    let plan = scenario.footstep_plan(&robot, &model)?;
    let mut estimate = AnchorEstimate::new(&model, &robot);
    if let Some(plan) = &plan {
        estimate.set_standing_frame(plan.initial_stance().frame());
    }
    estimate.update(&model, &frame);
    if let Some(plan) = &plan {
        // The plan is expressed relative to where the robot stands (docs/design.md, "Geometry"):
        // its initial stance must be the measured one (in simulation the HAL placed the robot on
        // it; on the robot the operator did).
        let planned = plan.initial_stance();
        let measured = Stance { soles: [estimate.feet[LEFT].pose, estimate.feet[RIGHT].pose] };
        let (dp, dyaw) = planned.difference(&measured);
        if dp > stance::MATCH_TOLERANCE_M || dyaw > stance::MATCH_TOLERANCE_RAD {
            return Err(RtLoopError::StanceMismatch {
                plan: format!("{}: {}", plan.source.display(), planned.describe()),
                measured: measured.describe(),
            });
        }
    }
    let stabilizer_params = scenario.stabilizer_config(&robot)?;
    estimate.set_com_calibration(&stabilizer_params.dcm);
    let mut controller =
        crate::controllers::controller(scenario.stabilizer, &model, &robot, &estimate, &frame, stabilizer_params)
            .ok_or(RtLoopError::MissingFrames)?;
    stats.steps_planned = plan.as_ref().map(|plan| plan.steps().len() as u32);
    stats.walking_goal = plan.as_ref().map(|plan| plan.goal().into());
    // A halt in a single support puts its swing foot down on a foothold of the preview in use.
    let mut walk = WalkSupervisor::new(
        plan.map(|_| FootstepFollower::new(crate::contact_switching::Params::for_mass(model.total_mass))),
    );
    if scenario.on_command() {
        walk = walk.landing_every_swing();
    }
    let mut previews_in_use =
        PreviewTracker::new(if lockstep { u64::from(scenario.rt.preview_latency_cycles) } else { 0 });
    let mut command = JointCommand::zeroed();
    command.joint_count = n as u32;
    let mut telemetry_sample = Telemetry::zeroed();
    let mut request = PlanRequest::zeroed();
    let mut last_seq = 0u64;
    let mut pending_request_cycle: Option<u64> = None;
    let mut worker_unresponsive = false;
    let mut awaiting_restarted_worker = false;
    let mut heap_base = alloc_counter::heap_allocations();
    let mut pool_base = alloc_counter::pool_allocations();
    let period_ns = CONTROL_PERIOD_NS;
    let mut next_deadline = clock::monotonic_ns() + period_ns;
    let mut have_frame = true; // the first frame is processed in the first cycle
    let mut last_frame_wall = clock::monotonic_ns();
    let mut miss_window_start = last_frame_wall;
    // Deadline misses the clock counted while waiting for the current frame (real time).
    let mut missed_in_wait = 0u64;
    let mut cycle = 0u64;
    let mut watchdog = SensorWatchdog::new(&model, &robot.safety);
    let mut safe_mode_at: Option<f64> = None;
    let mut safe_reference = PreviewSample::zeroed();
    let mut reference_sample_before: Option<PreviewSample> = None;

    let stop = loop {
        // 1. Wait for and read the newest sensor frame.
        let mut wake_latency = 0u64;
        match clock_source {
            Clock::Hal => {
                // Two system calls per frame (`ppoll`, `recvfrom`: shm_types::wake).
                let mut waited = false;
                while !have_frame {
                    while let Ok(Some(sample)) = sensor_subscriber.receive() {
                        if sample.header.seq <= last_seq {
                            stats.out_of_order_frames += 1;
                            continue;
                        }
                        frame = *sample;
                        have_frame = true;
                    }
                    if have_frame {
                        if !waited {
                            // Read before its notification was waited for: take it, or it
                            // would end the next wait at once.
                            let _ = wake::take(&sensor_listener);
                        }
                        break;
                    }
                    if signals::termination_requested() {
                        break;
                    }
                    let now = clock::monotonic_ns();
                    if now - last_frame_wall > SENSOR_TIMEOUT.as_nanos() as u64 {
                        break;
                    }
                    // Real time: a frame missing for 1.5 periods is a deadline miss and a sensor
                    // fault.
                    if !lockstep && now - miss_window_start > period_ns * 3 / 2 {
                        stats.deadline_misses += 1;
                        missed_in_wait += 1;
                        miss_window_start = now;
                        watchdog.missing_frames(1);
                    }
                    // Until the frame comes or would be a miss: one wait per frame on time.
                    let miss_at = miss_window_start + period_ns * 3 / 2 + 1;
                    let timeout = miss_at.saturating_sub(now).max(MIN_WAIT_NS);
                    let _ = wake::wait(&sensor_listener, Duration::from_nanos(timeout));
                    waited = true;
                }
            }
            Clock::Own => {
                clock::sleep_until_ns(next_deadline);
                wake_latency = clock::monotonic_ns().saturating_sub(next_deadline);
                next_deadline += period_ns;
                // Woken a period or more late (the process was stopped or starved): those
                // periods are missed, and the clock skips them instead of catching up.
                if !lockstep && wake_latency >= period_ns {
                    let skipped = wake_latency / period_ns;
                    next_deadline += skipped * period_ns;
                    stats.resumed_after(frame.header.stamp_ns as f64 * 1e-9, wake_latency + period_ns, skipped, 0);
                }
                // The HAL notifies every frame; this clock does not wait for it, so drain it.
                let _ = wake::take(&sensor_listener);
                while let Ok(Some(sample)) = sensor_subscriber.receive() {
                    if sample.header.seq <= last_seq {
                        stats.out_of_order_frames += 1;
                        continue;
                    }
                    frame = *sample;
                    have_frame = true;
                }
                if !have_frame && clock::monotonic_ns() - last_frame_wall > period_ns * 3 / 2 {
                    stats.deadline_misses += 1;
                    watchdog.missing_frames(1);
                }
            }
        }
        if signals::termination_requested() {
            break StopReason::Signal;
        }
        let t_wake = clock::monotonic_ns();
        let cpu_wake = if lockstep { clock::thread_cpu_ns() } else { 0 };
        if !have_frame {
            if t_wake - last_frame_wall > SENSOR_TIMEOUT.as_nanos() as u64 {
                break StopReason::SensorTimeout;
            }
            continue;
        }
        have_frame = false;
        // Real time, HAL clock: the periods since the previous cycle without one are misses (a
        // stopped or starved loop counts none while it is stopped).
        if !lockstep && clock_source == Clock::Hal && cycle > 0 {
            let gap = t_wake - last_frame_wall;
            let periods = ((gap + period_ns / 2) / period_ns).saturating_sub(1);
            stats.resumed_after(frame.header.stamp_ns as f64 * 1e-9, gap, periods, missed_in_wait);
        }
        missed_in_wait = 0;
        last_frame_wall = t_wake;
        miss_window_start = t_wake;
        let hal_to_rt = t_wake.saturating_sub(frame.header.publish_mono_ns);
        if clock_source == Clock::Hal {
            wake_latency = hal_to_rt;
        }
        if last_seq != 0 && frame.header.seq > last_seq + 1 {
            let skipped = frame.header.seq - last_seq - 1;
            stats.frames_skipped += skipped;
            // In lockstep a sequence gap is a frame that never came; in real time missing
            // frames are counted by the clock above (a gap there is a frame the loop was too
            // late for).
            if lockstep {
                watchdog.missing_frames(skipped);
            }
        }
        last_seq = frame.header.seq;
        let valid = watchdog.check(&frame).0 == FrameCheck::Valid;
        if valid && frame.header.flags & SensorFrame::FLAG_HARDWARE_FAULT != 0 {
            walk.hardware_fault(cycle);
        }
        if watchdog.safe_mode && safe_mode_at.is_none() {
            // Latched by this frame or by the frames missing before it.
            safe_mode_at = Some(frame.header.stamp_ns as f64 * 1e-9);
            safe_reference = standing_reference(&estimate, reference_sample_before);
        }
        let t_read = clock::monotonic_ns();

        // 2. Estimate (walking: anchored on the soles on the ground, as last commanded).
        if valid {
            if let Some(state) = walk.feet() {
                estimate.set_anchor(state.anchors, state.anchor_weight_left());
            }
            estimate.update(&model, &frame);
        }
        let t_observer = clock::monotonic_ns();

        // 3. Reference. In lockstep, the preview requested L cycles ago is due now: wait for it
        // (simulated time stands still) unless the worker is known to be unresponsive. Once the
        // supervisor says it restarted the worker, time waits for the new worker's first answer
        // (up to `LOCKSTEP_RESTART_WAIT`), so that where the walk resumes does not depend on how
        // long the process took to start on this machine.
        previews_in_use.poll(&preview_subscriber, cycle);
        if lockstep && worker_unresponsive && wake::take(&restart_listener) == wake::Woken::Notified {
            worker_unresponsive = false;
            awaiting_restarted_worker = true;
            stats.worker_restart_waits += 1;
        }
        let mut lockstep_wait_ns = 0;
        if let Some(requested) = pending_request_cycle {
            if lockstep && cycle >= requested + u64::from(scenario.rt.preview_latency_cycles) {
                if !previews_in_use.has_answer_to(requested) && !worker_unresponsive {
                    let limit = if awaiting_restarted_worker { LOCKSTEP_RESTART_WAIT } else { LOCKSTEP_PREVIEW_WAIT };
                    let wait_start = clock::monotonic_ns();
                    while !previews_in_use.has_answer_to(requested) {
                        if clock::monotonic_ns() - wait_start > limit.as_nanos() as u64
                            || signals::termination_requested()
                        {
                            worker_unresponsive = true;
                            stats.worker_timeouts += 1;
                            break;
                        }
                        // A worker that subscribed after the request was sent gets it from the
                        // service's history when the publisher updates its connections.
                        let _ = plan_publisher.update_connections();
                        let _ = wake::wait(&preview_listener, Duration::from_millis(5));
                        previews_in_use.poll(&preview_subscriber, cycle);
                    }
                    // Simulated time stood still while waiting: not compute time.
                    lockstep_wait_ns = clock::monotonic_ns() - wait_start;
                    awaiting_restarted_worker = false;
                }
                pending_request_cycle = None;
            }
        }
        if worker_unresponsive && previews_in_use.has_answer_to(request.cycle) {
            worker_unresponsive = false;
        }
        let mut reference = previews_in_use.reference(cycle);
        // The walk: resumed when a worker is back and the robot at rest, halted when the
        // preview runs out or the HAL reports a hardware fault, the follower's contacts and foot
        // targets from the preview's phase and soles.
        walk.resume_if_answered(&reference, watchdog.safe_mode, cycle, |feet| {
            let weight = model.total_mass * robot_model::pendulum::GRAVITY;
            controller.balances()
                && controller.dcm_error().is_some_and(|e| e.norm() < RESUME_DCM_ERROR_M)
                && feet.is_some_and(|state| (0..2).all(|f| state.contact[f] || estimate.foot_force_z[f] < 0.1 * weight))
        });
        walk.halt_if_ran_out(&reference, previews_in_use.footholds(), cycle, &estimate.feet, &estimate.dcm);
        // Pattern time, and the soles as the observer measures them (through the support foot and
        // the heading).
        let pattern_t = walk.pattern_cycle(cycle) as f64 * robot_model::scenario::CONTROL_PERIOD_S;
        let measured = [estimate.feet[shm_types::LEFT].pose, estimate.feet[shm_types::RIGHT].pose];
        let foot_state = match reference.sample.as_ref() {
            Some(sample) => {
                walk.follow(sample, pattern_t, watchdog.safe_mode, valid, estimate.foot_force_z, measured, &mut stats)
            }
            None => None,
        };
        if let Some(stop) = walk.held_reference() {
            reference.sample = Some(stop);
            reference.held = true;
        }
        if watchdog.safe_mode {
            reference.sample = Some(safe_reference);
            reference.held = true;
        }
        reference_sample_before = reference.sample;
        // The attitude filter takes the reference's CoM acceleration as the IMU's (next cycle).
        estimate.set_expected_acceleration(
            reference.sample.map_or(nalgebra::Vector3::zeros(), |s| nalgebra::Vector3::from(s.com_acceleration)),
        );
        let t_reference = clock::monotonic_ns();

        // 4-7. Control (rejected frames: hold the last command).
        if valid {
            let input = CycleInput {
                model: &model,
                frame: &frame,
                estimate: &estimate,
                reference: reference.sample.as_ref(),
                feet: foot_state.as_ref(),
                dt: robot_model::scenario::CONTROL_PERIOD_S,
            };
            controller.process(&input, &mut command.q[..n]);
        }
        let t_control = clock::monotonic_ns();

        // 8. Publish the command, echoing the frame it answers.
        let last = frame.header.flags & SensorFrame::FLAG_LAST != 0;
        command.header.seq = cycle + 1;
        command.header.stamp_ns = frame.header.stamp_ns;
        command.header.flags = if last { JointCommand::FLAG_LAST } else { 0 };
        command.sensor_seq = frame.header.seq;
        command.header.publish_mono_ns = clock::monotonic_ns();
        if !services::publish(&command_publisher, command) {
            stats.publish_failures.commands += 1;
        }
        let _ = command_notifier.notify();
        let t_command = clock::monotonic_ns();

        let due = cycle.is_multiple_of(u64::from(scenario.rt.replan_every_cycles));
        if let Some((pattern_cycle, halted)) = walk.request_pattern_cycle(cycle).filter(|_| due) {
            request.header.seq += 1;
            request.header.stamp_ns = frame.header.stamp_ns;
            request.header.publish_mono_ns = t_command;
            request.cycle = cycle;
            request.pattern_cycle = pattern_cycle;
            request.header.flags = if halted { PlanRequest::FLAG_HALTED } else { 0 };
            request.stance = if halted { walk.halted_stance() } else { [[0.0; 4]; 2] };
            if let Some(e) = controller.dcm_error() {
                request.header.flags |= PlanRequest::FLAG_DCM_ERROR;
                request.dcm_error = [e.x, e.y];
            }
            request.steps_completed = walk.steps_completed();
            match reference.sample {
                Some(s) => {
                    request.com = s.com;
                    request.com_velocity = s.com_velocity;
                    request.com_acceleration = s.com_acceleration;
                    request.zmp = s.zmp;
                    request.phase = s.phase;
                    request.step_index = s.step;
                }
                None => {
                    request.com = estimate.com.into();
                    request.zmp = [estimate.com.x, estimate.com.y, 0.0];
                    request.phase = ContactPhase::DoubleSupport.raw();
                }
            }
            if !services::publish(&plan_publisher, request) {
                stats.publish_failures.plan_requests += 1;
            }
            let _ = plan_notifier.notify();
            if pending_request_cycle.is_none() {
                pending_request_cycle = Some(cycle);
            }
        }

        // Statistics and telemetry.
        if cycle + 1 == WARMUP_CYCLES {
            // Warm-up is over: from now on small allocations come from the preallocated pool
            // and any call into the system heap is counted against the loop.
            alloc_counter::activate_pool();
            heap_base = alloc_counter::heap_allocations();
            pool_base = alloc_counter::pool_allocations();
        }
        if cycle >= WARMUP_CYCLES {
            stats.heap_allocations_in_loop = alloc_counter::heap_allocations() - heap_base;
            if stats.heap_allocations_in_loop > 0 && stats.first_heap_allocation_cycle.is_none() {
                stats.first_heap_allocation_cycle = Some(cycle);
            }
            stats.pool_allocations_in_loop = alloc_counter::pool_allocations() - pool_base;
        }
        let compute = t_command - t_wake - lockstep_wait_ns;
        if compute > period_ns {
            stats.compute_overruns += 1;
            if !lockstep {
                stats.deadline_misses += 1;
            }
        }
        // In lockstep, simulated time waits for the command, so wall time says nothing about
        // the deadline (and must not make the run depend on the machine's load): the cycle
        // misses it when its own CPU time exceeds the period.
        if lockstep && clock::thread_cpu_ns() - cpu_wake > period_ns {
            stats.deadline_misses += 1;
        }
        stats.cycles += 1;
        stats.compute.record(compute);
        let stage_ns = [
            t_read - t_wake,
            t_observer - t_read,
            t_reference - t_observer - lockstep_wait_ns,
            t_control - t_reference,
            t_command - t_control,
        ];
        for (h, ns) in stats.stages.iter_mut().zip(stage_ns) {
            h.record(ns);
        }
        stats.wake_latency.record(wake_latency);
        stats.hal_to_rt.record(hal_to_rt);
        stats
            .sensor_to_command
            .record(t_command.saturating_sub(frame.header.publish_mono_ns).saturating_sub(lockstep_wait_ns));

        let t = &mut telemetry_sample;
        t.header.seq = cycle + 1;
        t.header.stamp_ns = frame.header.stamp_ns;
        t.cycle = cycle;
        t.sensor_seq = frame.header.seq;
        t.deadline_misses = stats.deadline_misses;
        t.rejected_frames = watchdog.rejected();
        t.sensor_faults = watchdog.faults;
        t.safe_mode = u32::from(watchdog.safe_mode);
        t.sensor_fault_streak = watchdog.streak;
        t.heap_allocations_in_loop = stats.heap_allocations_in_loop;
        t.pool_allocations_in_loop = stats.pool_allocations_in_loop;
        t.wake_latency_ns = wake_latency;
        t.hal_to_rt_ns = hal_to_rt;
        t.compute_ns = compute;
        t.stages.read_ns = (t_read - t_wake) as u32;
        t.stages.observer_ns = (t_observer - t_read) as u32;
        t.stages.reference_ns = (t_reference - t_observer - lockstep_wait_ns) as u32;
        t.stages.control_ns = (t_control - t_reference) as u32;
        t.stages.publish_ns = (t_command - t_control) as u32;
        t.preview_age_cycles = reference.age_cycles;
        t.reference_held = u32::from(reference.held);
        t.com = estimate.com.into();
        t.com_velocity = estimate.com_velocity.into();
        t.dcm = estimate.dcm.into();
        t.zmp = estimate.zmp.into();
        for f in [shm_types::LEFT, shm_types::RIGHT] {
            t.sole_position[f] = estimate.feet[f].pose.translation.vector.into();
            t.sole_yaw[f] = estimate.feet[f].pose.rotation.euler_angles().2;
            t.foot_force_z[f] = estimate.foot_force_z[f];
            t.foot_contact[f] = u32::from(estimate.contact[f]);
        }
        if let Some(s) = reference.sample {
            t.com_ref = s.com;
            t.dcm_ref = s.dcm;
            t.zmp_ref = s.zmp;
            t.phase = s.phase;
            t.step = s.step;
        }
        // The footholds ahead, from the step in progress on.
        t.planned_foothold_steps = [0; shm_types::PLANNED_FOOTHOLDS];
        let step = reference.sample.map_or(0, |s| s.step);
        let ahead = previews_in_use.footholds().iter().filter(|f| f.step >= step);
        for (k, f) in ahead.take(shm_types::PLANNED_FOOTHOLDS).enumerate() {
            t.planned_footholds[k] = f.landing;
            t.planned_foothold_steps[k] = f.step;
        }
        if let Some(state) = foot_state.as_ref() {
            for f in [shm_types::LEFT, shm_types::RIGHT] {
                t.foot_support[f] = u32::from(state.contact[f]);
                t.sole_target[f] = state.targets[f].translation.vector.into();
            }
            let o = &state.offset;
            t.frame_offset = [o.translation.x, o.translation.y, o.rotation.euler_angles().2];
        }
        t.base_tilt = estimate.tilt;
        t.base_position = estimate.base.translation.vector.into();
        let r = estimate.base.rotation;
        t.base_orientation = [r.w, r.i, r.j, r.k];
        if valid {
            stats.max_base_tilt = stats.max_base_tilt.max(estimate.tilt[0].hypot(estimate.tilt[1]));
        }
        controller.postprocess(t);
        t.foot_wrench = frame.foot_wrench;
        // DCM error against the reference, and ZMP saturation at the support edge.
        let dcm_error = controller.dcm_error();
        t.dcm_error_valid = u32::from(dcm_error.is_some() && valid);
        t.dcm_error = dcm_error.map_or([0.0; 2], Into::into);
        if let (Some(e), true) = (dcm_error, valid) {
            stats.record_dcm_error(e.norm());
        }
        t.zmp_support_margin = 0.0;
        t.zmp_saturated = 0;
        if let (Some(area), true) = (estimate.support.as_ref(), valid) {
            let margin = area.signed_distance(&nalgebra::Vector2::new(estimate.zmp.x, estimate.zmp.y));
            t.zmp_support_margin = margin;
            t.zmp_saturated = u32::from(margin < support_area::SATURATION_MARGIN_M);
            stats.record_zmp_margin(margin, t.zmp_saturated != 0);
        }
        t.header.publish_mono_ns = clock::monotonic_ns();
        if !services::publish(&telemetry_publisher, *t) {
            stats.publish_failures.telemetry += 1;
        }

        if last {
            break StopReason::Completed;
        }
        cycle += 1;
    };
    alloc_counter::deactivate_pool();
    stats.pool_high_water = alloc_counter::pool_high_water();
    if stats.worker_timeouts > 0 {
        stats
            .faults
            .push(format!("rt-loop: the worker did not answer in time {} times (lockstep)", stats.worker_timeouts));
    }
    for stall in stats.stalls.iter().take(stats.stall_count as usize) {
        stats.faults.push(format!(
            "rt-loop: stalled {} periods ({:.1} ms) before t={:.3} s; counted as deadline misses",
            stall.periods,
            stall.ns as f64 * 1e-6,
            stall.at_s
        ));
    }
    if stats.stall_count > STALLS_LISTED as u64 {
        stats.faults.push(format!("rt-loop: {} more stalls", stats.stall_count - STALLS_LISTED as u64));
    }
    let p = stats.publish_failures;
    for (n, what) in
        [(p.commands, "joint commands"), (p.plan_requests, "plan requests"), (p.telemetry, "telemetry samples")]
    {
        if n > 0 {
            stats
                .faults
                .push(format!("rt-loop: {n} {what} could not be published (shared-memory loan or send failed)"));
        }
    }
    if stop == StopReason::SensorTimeout {
        stats.faults.push(format!("rt-loop: no sensor frame for {} s; stopped", SENSOR_TIMEOUT.as_secs()));
    }
    if let Some(t) = safe_mode_at {
        stats.safe_mode_at_s = Some(t);
        stats.faults.push(format!(
            "rt-loop: safe mode at t={t:.3} s after {} consecutive faulty sensor cycles (last: {}); \
             preview no longer followed, balancing over the current support",
            watchdog.safe_mode_streak, watchdog.safe_mode_cause
        ));
    }
    if watchdog.non_finite > 0 {
        stats.faults.push(format!(
            "rt-loop: {} sensor frames rejected (non-finite or wrong ABI); last command held",
            watchdog.non_finite
        ));
    }
    if watchdog.implausible > 0 {
        stats.faults.push(format!(
            "rt-loop: {} sensor frames rejected as implausible (spikes); last command held",
            watchdog.implausible
        ));
    }
    if watchdog.frozen > 0 {
        stats.faults.push(format!(
            "rt-loop: sensor stream frozen: {} frames bit-identical to their predecessors, not used",
            watchdog.frozen
        ));
    }
    if stats.out_of_order_frames > 0 {
        stats.faults.push(format!(
            "rt-loop: {} sensor frames out of sequence (not newer than the last) ignored",
            stats.out_of_order_frames
        ));
    }
    for fault in walk.finish(&mut stats) {
        stats.faults.push(fault.to_string());
    }
    stats.stiffness_probe = controller.stiffness_probe();
    stats.com_calibration = Some(estimate.com_calibration());
    stats.rejected_frames = watchdog.rejected();
    stats.sensor_faults = watchdog.faults;
    stats.sensor_frames_missing = watchdog.missing;
    stats.sensor_frames_frozen = watchdog.frozen;
    stats.sensor_frames_implausible = watchdog.implausible;
    stats.previews_received = previews_in_use.received;
    stats.preview_age_max_cycles = (previews_in_use.received > 0).then_some(previews_in_use.age_max_cycles);
    finish(options, &scenario, &report, stats, stop)
}

/// The reference of safe mode: standing over the centre of the current support (the feet in
/// contact, or both), at the CoM height of the last reference (or the estimate), at rest.
fn standing_reference(estimate: &AnchorEstimate, last: Option<PreviewSample>) -> PreviewSample {
    let contact = if estimate.contact.iter().any(|&c| c) { estimate.contact } else { [true; 2] };
    let (mut x, mut y, mut count) = (0.0, 0.0, 0.0);
    for (foot, _) in estimate.feet.iter().zip(contact).filter(|(_, c)| *c) {
        x += foot.pose.translation.x;
        y += foot.pose.translation.y;
        count += 1.0;
    }
    let (x, y) = (x / count, y / count);
    let ground = estimate.support_height;
    let height = last.map_or(estimate.com.z, |s| s.com[2]) - ground;
    let height = height.max(0.1);
    let omega = lipm_omega(height);
    let mut s = PreviewSample::zeroed();
    s.com = [x, y, ground + height];
    s.dcm = s.com;
    s.zmp = [x, y, ground];
    s.omega = omega;
    s.lambda = omega * omega;
    s.left_foot_ratio = match contact {
        [true, false] => 1.0,
        [false, true] => 0.0,
        _ => 0.5,
    };
    s.phase = ContactPhase::DoubleSupport.raw();
    s
}

/// One entry per cycle stage, keyed `prefix + STAGE_NAMES[k]`.
fn stage_map(
    stats: &RunStats,
    f: impl Fn(&rt_support::LatencyHistogram) -> serde_json::Value,
    prefix: &str,
) -> serde_json::Value {
    shm_types::STAGE_NAMES
        .iter()
        .zip(&stats.stages)
        .map(|(name, h)| (format!("{prefix}{name}"), f(h)))
        .collect::<serde_json::Map<_, _>>()
        .into()
}

/// The non-empty bins of a histogram as `[lower edge, width, count]` [ns] (width 0: overflow),
/// with the exact maximum last, so that another tool can merge runs.
fn bins(h: &rt_support::LatencyHistogram) -> serde_json::Value {
    json!({
        "bins": h.nonempty_bins().map(|(lo, w, n)| [lo, w, n]).collect::<Vec<_>>(),
        "max": h.max(),
    })
}

fn finish(
    options: &ChildArgs,
    scenario: &Scenario,
    report: &rt_setup::RtSetupReport,
    stats: RunStats,
    stop: StopReason,
) -> Result<RunStats, RtLoopError> {
    if let Some(path) = &options.summary_out {
        let mut histograms = stage_map(&stats, bins, "stage_");
        for (name, h) in [
            ("compute", &stats.compute),
            ("wake_latency", &stats.wake_latency),
            ("hal_to_rt", &stats.hal_to_rt),
            ("sensor_to_command", &stats.sensor_to_command),
            ("baseline_wake_latency", &stats.baseline_wake_latency),
        ] {
            histograms[name] = bins(h);
        }
        let walking = stats.steps_planned.map(|steps_planned| {
            json!({
                "steps_planned": steps_planned,
                "steps_completed": stats.steps_completed,
                "early_touchdowns": stats.early_touchdowns,
                "late_touchdowns": stats.late_touchdowns,
                "scuffs": stats.scuffs,
                "walking_stopped_at_s": stats.walking_stopped_at_s,
                "walking_resumed_at_s": stats.walking_resumed_at_s,
                "goal": stats.walking_goal,
                "landing_error_mean_m": stats.landing_error_mean(),
                "landing_error_max_m": stats.landing_error_max,
            })
        });
        let mut value = json!({
            "stop": format!("{stop:?}"),
            "mode": scenario.mode_name(),
            "clock": if scenario.mode == Mode::Lockstep || scenario.rt.clock == Clock::Hal { "hal" } else { "own" },
            "cycles": stats.cycles,
            "deadline_misses": stats.deadline_misses,
            "rejected_frames": stats.rejected_frames,
            "sensor_faults": stats.sensor_faults,
            "sensor_frames_missing": stats.sensor_frames_missing,
            "sensor_frames_frozen": stats.sensor_frames_frozen,
            "sensor_frames_implausible": stats.sensor_frames_implausible,
            "safe_mode_at_s": stats.safe_mode_at_s,
            "frames_skipped": stats.frames_skipped,
            "compute_overruns": stats.compute_overruns,
            "out_of_order_frames": stats.out_of_order_frames,
            "heap_allocations_in_loop": stats.heap_allocations_in_loop,
            "first_heap_allocation_cycle": stats.first_heap_allocation_cycle,
            "largest_heap_request_in_loop_bytes": rt_support::alloc_counter::largest_heap_request_while_active(),
            "pool_allocations_in_loop": stats.pool_allocations_in_loop,
            "pool_high_water_blocks": stats.pool_high_water,
            "warmup_cycles": WARMUP_CYCLES,
            "cycle_compute_us": percentiles_us(&stats.compute),
            "stage_compute_us": stage_map(&stats, percentiles_us, ""),
            "wake_latency_us": percentiles_us(&stats.wake_latency),
            "hal_to_rt_us": percentiles_us(&stats.hal_to_rt),
            "sensor_to_command_us": percentiles_us(&stats.sensor_to_command),
            "baseline_wake_latency_us": percentiles_us(&stats.baseline_wake_latency),
            "histograms_ns": histograms,
            "worker_timeouts": stats.worker_timeouts,
            "dcm_error_rms_m": stats.dcm_error_rms(),
            "dcm_error_max_m": (stats.dcm_error_cycles > 0).then_some(stats.dcm_error_max),
            "dcm_error_cycles": stats.dcm_error_cycles,
            "zmp_saturation_ratio": stats.zmp_saturation_ratio(),
            "zmp_saturation_margin_m": support_area::SATURATION_MARGIN_M,
            "zmp_margin_min_m": stats.zmp_margin_min,
            "previews_received": stats.previews_received,
            "walking": walking,
            "preview_age_max_cycles": stats.preview_age_max_cycles,
            "rt_setup": {
                "pinned_core": report.pinned_core,
                "sched_fifo": report.fifo,
                "memory_locked": report.memory_locked,
            },
            "faults": stats.faults,
        });
        // Beside the object literal: one more key there exceeds the macro's recursion limit.
        value["longest_stall_ms"] = json!(stats.longest_stall_ns as f64 * 1e-6);
        value["stalls"] = json!(stats.stall_count);
        value["max_base_tilt_deg"] = json!(stats.max_base_tilt.to_degrees());
        value["stiffness_probe"] = json!(stats.stiffness_probe);
        value["com_calibration"] = json!(stats.com_calibration);
        value["worker_restart_waits"] = json!(stats.worker_restart_waits);
        let p = &stats.publish_failures;
        value["publish_failures"] =
            json!({"commands": p.commands, "plan_requests": p.plan_requests, "telemetry": p.telemetry});
        let bytes = serde_json::to_vec_pretty(&value).expect("a JSON value serialises");
        rt_support::fs::write_atomically(path, &bytes)
            .map_err(|e| RtLoopError::Summary(format!("{}: {e}", path.display())))?;
    }
    Ok(stats)
}
