//! The rt-loop process: set-up, then the 5 ms cycle (docs/design.md §4, §5).
//!
//! Everything is allocated and connected before the loop; the loop then reads the newest sensor
//! frame, estimates, samples the reference, runs the controller, publishes the command (echoing
//! the sensor sequence number), the plan request and the telemetry. It never blocks on the worker:
//! the one exception is lockstep, where simulated time stands still and the loop waits (bounded in
//! wall time) for the preview whose modelled latency is due, so that the run stays deterministic.

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use robot_model::pendulum::lipm_omega;
use std::fmt;

use robot_model::scenario::{Clock, Mode, Scenario, CONTROL_PERIOD_NS};
use robot_model::stance::{self, Stance};
use robot_model::Model;
use rt_support::child_process::{write_summary, ChildArgs, ChildError};
use rt_support::component::Component;
use rt_support::{clock, rt_setup, signals};
use serde::Serialize;
use serde_json::{json, Value};
use shm_types::services::{self, Domain};
use shm_types::{ContactPhase, JointCommand, PreviewSample, SensorFrame, Telemetry, LEFT, MAX_JOINTS, RIGHT};

use crate::anchor_estimate::AnchorEstimate;
use crate::controller::{Control, CycleInput};
use crate::cycle_meter::{CycleMeter, Stamps, WARMUP_CYCLES};
use crate::fault::{Fault, Message};
use crate::footstep_follower::FootstepFollower;
use crate::observer::{Observer, ObserverInput};
use crate::plan_link::{PlanLink, RequestInput, WorkerPorts};
use crate::sensor_intake::{FirstFrame, Intake, SensorIntake, SENSOR_TIMEOUT};
use crate::sensor_watchdog::SensorWatchdog;
use crate::stats::{percentiles_us, PublishFailures, RunStats, WrenchQpStats};
use crate::support_area;
use crate::walk_supervisor::{FollowInput, WalkSupervisor};

/// Errors that stop the rt-loop before its loop starts: those every child shares, and its own
/// ([`SetupError`]).
pub type RtLoopError = ChildError<SetupError>;

/// What stops the rt-loop before its loop starts, besides its configuration and ports.
#[derive(Debug)]
pub enum SetupError {
    /// No valid first sensor frame arrived.
    NoSensorFrame,
    /// The model has more joints than the messages carry.
    TooManyJoints(usize),
    /// The stabilizer's frames (soles, chest) named by the robot configuration are not links of
    /// the model.
    MissingFrames,
    /// The robot does not stand in the plan's initial stance.
    StanceMismatch {
        /// The plan's stance.
        plan: String,
        /// The measured one.
        measured: String,
    },
}

impl fmt::Display for SetupError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoSensorFrame => write!(f, "no valid sensor frame within {} s", SENSOR_TIMEOUT.as_secs()),
            Self::TooManyJoints(n) => write!(f, "the model has {n} joints, messages carry at most {MAX_JOINTS}"),
            Self::MissingFrames => write!(f, "the robot configuration's frames are missing from the model"),
            Self::StanceMismatch { plan, measured } => write!(
                f,
                "the robot does not stand in the plan's initial stance (tolerance {} m, {} rad per sole); nothing was commanded\n  plan:     {plan}\n  measured: {measured}",
                stance::MATCH_TOLERANCE_M,
                stance::MATCH_TOLERANCE_RAD
            ),
        }
    }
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
        return Err(ChildError::Own(SetupError::TooManyJoints(n)));
    }
    let lockstep = scenario.mode == Mode::Lockstep;
    let clock_source = if lockstep { Clock::Hal } else { scenario.rt.clock };

    let domain = Domain::new(&options.domain)?;
    let node = domain.node("rt_loop")?;
    // The sensor subscriber exists before the command publisher: the HAL starts publishing once
    // it sees the command publisher.
    let ports = Ports::open(&node)?;
    let mut intake = SensorIntake::new(
        ports.sensors,
        ports.sensor_event,
        clock_source,
        lockstep,
        SensorWatchdog::new(&model, &robot.safety),
    );
    let mut plan_link =
        PlanLink::new(ports.worker, lockstep, scenario.rt.preview_latency_cycles, scenario.rt.replan_every_cycles);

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
    let mut output = CommandOutput::open(&node, n, ports.telemetry, ports.command_event)?;

    // First valid frame: the controller starts from it.
    match intake.first_frame(n) {
        FirstFrame::Received => {}
        FirstFrame::Signal => return finish(options, &scenario, &report, stats, StopReason::Signal),
        FirstFrame::TimedOut => return Err(ChildError::Own(SetupError::NoSensorFrame)),
    }
    let frame = *intake.frame();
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
            return Err(ChildError::Own(SetupError::StanceMismatch {
                plan: format!("{}: {}", plan.source.display(), planned.describe()),
                measured: measured.describe(),
            }));
        }
    }
    let stabilizer_params = scenario.stabilizer_config(&robot)?;
    estimate.set_com_calibration(&stabilizer_params.dcm);
    let controller =
        crate::controllers::controller(scenario.stabilizer, &model, &robot, &estimate, &frame, stabilizer_params)
            .ok_or(ChildError::Own(SetupError::MissingFrames))?;
    let mut control = Control::new(controller);
    let mut observer = Observer::new(estimate);
    stats.steps_planned = plan.as_ref().map(|plan| plan.steps().len() as u32);
    stats.walking_goal = plan.as_ref().map(|plan| plan.goal().into());
    // A halt in a single support puts its swing foot down on a foothold of the preview in use.
    let mut walk = WalkSupervisor::new(
        plan.map(|_| FootstepFollower::new(crate::contact_switching::Params::for_mass(model.total_mass))),
    );
    if scenario.on_command() {
        walk = walk.landing_every_swing();
    }
    let mut meter = CycleMeter::new(lockstep, CONTROL_PERIOD_NS);
    let mut safe_reference = PreviewSample::zeroed();
    let mut reference_sample_before: Option<PreviewSample> = None;
    let mut cycle = 0u64;

    meter.start();
    intake.start();
    let stop = loop {
        // 1. Wait for and read the newest sensor frame, checked by the watchdog.
        let woken = match intake.process((cycle, &mut stats)) {
            Intake::Frame(woken) => woken,
            Intake::Retry => continue,
            Intake::Stop(reason) => break reason,
        };
        let frame = *intake.frame();
        let valid = woken.valid;
        if valid && frame.header.flags & SensorFrame::FLAG_HARDWARE_FAULT != 0 {
            walk.hardware_fault(cycle);
        }
        if woken.entered_safe_mode {
            safe_reference = standing_reference(&observer.estimate, reference_sample_before);
        }
        let t_read = clock::monotonic_ns();

        // 2. Estimate (walking: anchored on the soles on the ground, as last commanded).
        observer.process(ObserverInput { model: &model, frame: &frame, valid, feet: walk.feet() });
        let estimate = &observer.estimate;
        let t_observer = clock::monotonic_ns();

        // 3. Reference: the preview in use (in lockstep the one due, waited for), then the walk:
        // resumed when a worker is back and the robot at rest, halted when the preview runs out or
        // the HAL reports a hardware fault, the follower's contacts and foot targets from the
        // preview's phase and soles.
        let mut reference = plan_link.process((cycle, &mut stats));
        let safe_mode = intake.safe_mode();
        walk.resume_if_answered(&reference, safe_mode, cycle, |feet| {
            let weight = model.total_mass * robot_model::pendulum::GRAVITY;
            control.controller.balances()
                && control.controller.dcm_error().is_some_and(|e| e.norm() < RESUME_DCM_ERROR_M)
                && feet.is_some_and(|state| (0..2).all(|f| state.contact[f] || estimate.foot_force_z[f] < 0.1 * weight))
        });
        walk.halt_if_ran_out(&reference, plan_link.previews().footholds(), cycle, &estimate.feet, &estimate.dcm);
        // Pattern time, and the soles as the observer measures them (through the support foot and
        // the heading).
        let input = FollowInput {
            pattern_t: walk.pattern_cycle(cycle) as f64 * robot_model::scenario::CONTROL_PERIOD_S,
            safe_mode,
            valid,
            fz: estimate.foot_force_z,
            measured: [estimate.feet[LEFT].pose, estimate.feet[RIGHT].pose],
            footholds: plan_link.previews().footholds(),
        };
        let feet = walk.follow(reference.sample.as_ref(), &input, &mut stats);
        if let Some(stop) = walk.held_reference() {
            reference.sample = Some(stop);
            reference.held = true;
        }
        if safe_mode {
            reference.sample = Some(safe_reference);
            reference.held = true;
        }
        reference_sample_before = reference.sample;
        plan_link.set_in_use(reference);
        // The attitude filter takes the reference's CoM acceleration as the IMU's (next cycle).
        observer.estimate.set_expected_acceleration(
            reference.sample.map_or(nalgebra::Vector3::zeros(), |s| nalgebra::Vector3::from(s.com_acceleration)),
        );
        let estimate = &observer.estimate;
        let t_reference = clock::monotonic_ns();

        // 4-7. Control (rejected frames: hold the last command).
        let input = CycleInput {
            model: &model,
            frame: &frame,
            estimate,
            reference: reference.sample.as_ref(),
            feet: feet.as_ref(),
            dt: robot_model::scenario::CONTROL_PERIOD_S,
        };
        control.process((input, valid, output.joints_mut()));
        let t_control = clock::monotonic_ns();

        // 8. Publish the command, echoing the frame it answers, then the plan request.
        let last = frame.header.flags & SensorFrame::FLAG_LAST != 0;
        output.publish_command(cycle, &frame, last, &mut stats);
        let t_command = clock::monotonic_ns();
        let request = RequestInput {
            cycle,
            stamp_ns: frame.header.stamp_ns,
            publish_mono_ns: t_command,
            walk: &walk,
            dcm_error: control.controller.dcm_error(),
            reference: reference.sample.as_ref(),
            estimate,
        };
        plan_link.request(&request, &mut stats);

        // Statistics and telemetry: each stage writes its own part.
        let stamps = Stamps {
            wake: woken.t_wake,
            read: t_read,
            observer: t_observer,
            reference: t_reference,
            control: t_control,
            command: t_command,
            waited: plan_link.waited_ns(),
            frame_published: frame.header.publish_mono_ns,
        };
        meter.process((cycle, stamps, &mut stats));
        let t = output.telemetry(cycle, &frame);
        intake.postprocess(t, &mut stats);
        meter.postprocess(t, &mut stats);
        plan_link.postprocess(t, &mut stats);
        observer.postprocess(t, &mut stats);
        walk.postprocess(t);
        control.postprocess(t, &mut stats);
        output.publish_telemetry(&mut stats);
        // What the next command needs from the controller's own state alone (the IK's kinematics
        // and factor), prepared off the path from the next frame to its command.
        control.prepare_next(&model);
        stats.after_command.record(clock::monotonic_ns() - t_command);

        if last {
            break StopReason::Completed;
        }
        cycle += 1;
    };
    // Stalls happen only in real time and worker timeouts only in lockstep, so the order of the
    // two stages' faults does not matter.
    meter.stop(&mut stats);
    plan_link.stop(&mut stats);
    output.stop(&mut stats);
    intake.stop(&mut stats);
    for fault in walk.finish(&mut stats) {
        stats.faults.push(Fault::Walk(fault));
    }
    control.stop(&mut stats);
    observer.stop(&mut stats);
    finish(options, &scenario, &report, stats, stop)
}

/// The rt-loop's ports, opened before its components are built.
struct Ports {
    sensors: Subscriber<ipc::Service, SensorFrame, ()>,
    sensor_event: Listener<ipc::Service>,
    worker: WorkerPorts,
    telemetry: Publisher<ipc::Service, Telemetry, ()>,
    command_event: Notifier<ipc::Service>,
}

impl Ports {
    /// Every port but the command publisher, which announces the loop to the HAL and is opened
    /// last ([`CommandOutput::open`]).
    fn open(node: &Node<ipc::Service>) -> Result<Self, RtLoopError> {
        let sensors = services::sensors(node)?;
        let sensors = sensors.subscriber_builder().buffer_size(services::CONTROL_BUFFER).create()?;
        let sensor_event = services::sensors_event(node)?.listener_builder().create()?;
        let previews = services::previews(node)?.subscriber_builder().create()?;
        let preview_event = services::previews_event(node)?.listener_builder().create()?;
        let requests = services::plan_requests(node)?.publisher_builder().create()?;
        let request_event = services::plan_requests_event(node)?.notifier_builder().create()?;
        let telemetry = services::telemetry(node)?.publisher_builder().create()?;
        let command_event = services::commands_event(node)?.notifier_builder().create()?;
        let restarts = services::worker_restarts_event(node)?.listener_builder().create()?;
        Ok(Self {
            sensors,
            sensor_event,
            worker: WorkerPorts { previews, preview_event, requests, request_event, restarts },
            telemetry,
            command_event,
        })
    }
}

/// The last stage of the cycle: the joint command and the telemetry sample, published.
struct CommandOutput {
    commands: Publisher<ipc::Service, JointCommand, ()>,
    command_event: Notifier<ipc::Service>,
    telemetry: Publisher<ipc::Service, Telemetry, ()>,
    command: JointCommand,
    sample: Telemetry,
}

impl CommandOutput {
    fn open(
        node: &Node<ipc::Service>,
        joint_count: usize,
        telemetry: Publisher<ipc::Service, Telemetry, ()>,
        command_event: Notifier<ipc::Service>,
    ) -> Result<Self, RtLoopError> {
        let commands = services::commands(node)?.publisher_builder().create()?;
        let mut command = JointCommand::zeroed();
        command.joint_count = joint_count as u32;
        Ok(Self { commands, command_event, telemetry, command, sample: Telemetry::zeroed() })
    }

    /// The command's joint positions, which the controller writes.
    fn joints_mut(&mut self) -> &mut [f64] {
        let n = self.command.joint_count as usize;
        &mut self.command.q[..n]
    }

    fn publish_command(&mut self, cycle: u64, frame: &SensorFrame, last: bool, stats: &mut RunStats) {
        let command = &mut self.command;
        command.header.seq = cycle + 1;
        command.header.stamp_ns = frame.header.stamp_ns;
        command.header.flags = if last { JointCommand::FLAG_LAST } else { 0 };
        command.sensor_seq = frame.header.seq;
        command.header.publish_mono_ns = clock::monotonic_ns();
        if !services::publish(&self.commands, *command) {
            stats.publish_failures.commands += 1;
        }
        let _ = self.command_event.notify();
    }

    /// The cycle's telemetry sample, for the stages to write their parts into.
    fn telemetry(&mut self, cycle: u64, frame: &SensorFrame) -> &mut Telemetry {
        let t = &mut self.sample;
        t.header.seq = cycle + 1;
        t.header.stamp_ns = frame.header.stamp_ns;
        t.cycle = cycle;
        t
    }

    fn publish_telemetry(&mut self, stats: &mut RunStats) {
        self.sample.header.publish_mono_ns = clock::monotonic_ns();
        if !services::publish(&self.telemetry, self.sample) {
            stats.publish_failures.telemetry += 1;
        }
    }

    /// Every message that could not be published, as a fault.
    fn stop(&mut self, stats: &mut RunStats) {
        let p = stats.publish_failures;
        for (count, message) in
            [(p.commands, Message::Command), (p.plan_requests, Message::PlanRequest), (p.telemetry, Message::Telemetry)]
        {
            if count > 0 {
                stats.faults.push(Fault::PublishFailed { message, count });
            }
        }
    }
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
    write_summary(options, &RtLoopSummary::new(scenario, report, &stats, stop))?;
    Ok(stats)
}

/// The rt-loop's run summary (`--summary FILE`): one JSON object, this struct's fields as keys
/// (docs/running.md, "The summary").
#[derive(Debug, Serialize)]
pub struct RtLoopSummary {
    /// Why the loop stopped ([`StopReason`]).
    pub stop: String,
    /// `lockstep` or `realtime`.
    pub mode: &'static str,
    /// What paced the loop: `hal` (the sensor frames) or `own` (its clock).
    pub clock: &'static str,
    /// Cycles run.
    pub cycles: u64,
    /// Deadline misses ([`RunStats::deadline_misses`]).
    pub deadline_misses: u64,
    /// Sensor frames not used.
    pub rejected_frames: u64,
    /// Faulty sensor cycles (rejected or missing frames).
    pub sensor_faults: u64,
    /// Frames missing.
    pub sensor_frames_missing: u64,
    /// Frames frozen.
    pub sensor_frames_frozen: u64,
    /// Frames implausible.
    pub sensor_frames_implausible: u64,
    /// When safe mode latched [s].
    pub safe_mode_at_s: Option<f64>,
    /// Sensor frames never seen (sequence gaps).
    pub frames_skipped: u64,
    /// Cycles whose compute exceeded the period.
    pub compute_overruns: u64,
    /// Frames not newer than the last, ignored.
    pub out_of_order_frames: u64,
    /// System-heap calls of the loop after warm-up (0: the allocation-free loop).
    pub heap_allocations_in_loop: u64,
    /// The cycle of the first one.
    pub first_heap_allocation_cycle: Option<u64>,
    /// The largest of them [bytes].
    pub largest_heap_request_in_loop_bytes: usize,
    /// Allocations served by the preallocated pool after warm-up.
    pub pool_allocations_in_loop: u64,
    /// The pool's high water [blocks].
    pub pool_high_water_blocks: usize,
    /// Cycles before allocation counting starts.
    pub warmup_cycles: u64,
    /// Compute time per cycle [us]: count, p50, p99, p999, max.
    pub cycle_compute_us: Value,
    /// The same per stage (read, observer, reference, control, publish).
    pub stage_compute_us: Value,
    /// Wake-up latency [us].
    pub wake_latency_us: Value,
    /// From the HAL's publication to the wake-up [us].
    pub hal_to_rt_us: Value,
    /// From the HAL's publication to the command's [us].
    pub sensor_to_command_us: Value,
    /// From the command's publication to the end of the cycle's work [us]: the plan request, the
    /// telemetry, the controller's preparation of the next cycle (docs/design.md §5).
    pub after_command_us: Value,
    /// The bare sleep loop's wake-up latency before the run [us] (real time).
    pub baseline_wake_latency_us: Value,
    /// Every histogram's non-empty bins [ns], for merging runs.
    pub histograms_ns: Value,
    /// Lockstep waits for the worker that timed out.
    pub worker_timeouts: u64,
    /// DCM error, RMS [m] over the valid cycles with a reference.
    pub dcm_error_rms_m: Option<f64>,
    /// Its maximum [m].
    pub dcm_error_max_m: Option<f64>,
    /// The cycles counted.
    pub dcm_error_cycles: u64,
    /// The wrench distribution's QP solves, and those that stopped at the iteration limit.
    pub wrench_qp: WrenchQpStats,
    /// Share of contact cycles with the measured ZMP within the margin of the support's edge.
    pub zmp_saturation_ratio: Option<f64>,
    /// That margin [m].
    pub zmp_saturation_margin_m: f64,
    /// The smallest signed distance of the measured ZMP to the support's edge [m].
    pub zmp_margin_min_m: Option<f64>,
    /// Previews received.
    pub previews_received: u64,
    /// The walk, when the scenario has a plan or commands.
    pub walking: Option<WalkingSummary>,
    /// Largest age of the preview in use [cycles].
    pub preview_age_max_cycles: Option<u32>,
    /// What the real-time set-up achieved.
    pub rt_setup: RtSetupSummary,
    /// The faults, in order (their texts in the summary).
    #[serde(serialize_with = "rt_support::child_process::serialize_texts")]
    pub faults: Vec<Fault>,
    /// The longest stall [ms] (real time).
    pub longest_stall_ms: f64,
    /// Stalls of two periods or more.
    pub stalls: u64,
    /// Largest estimated base tilt [deg].
    pub max_base_tilt_deg: f64,
    /// The stabilizer's stiffness probe at the end.
    pub stiffness_probe: Option<crate::stiffness_probe::ProbeState>,
    /// The CoM calibration at the end.
    pub com_calibration: Option<crate::com_calibration::CalibrationState>,
    /// Lockstep holds for a restarted worker's first preview.
    pub worker_restart_waits: u64,
    /// Messages that could not be published, by service.
    pub publish_failures: PublishFailures,
}

/// The walk's part of [`RtLoopSummary`].
#[derive(Debug, Serialize)]
pub struct WalkingSummary {
    /// Steps of the plan (or planned on command).
    pub steps_planned: u32,
    /// Touchdowns.
    pub steps_completed: u32,
    /// Touchdowns before their window.
    pub early_touchdowns: u32,
    /// Touchdowns after it.
    pub late_touchdowns: u32,
    /// Swing feet that touched the ground on the way.
    pub scuffs: u32,
    /// When the walk halted or stopped [s].
    pub walking_stopped_at_s: Option<f64>,
    /// When it resumed [s].
    pub walking_resumed_at_s: Option<f64>,
    /// The plan's goal (x, y, yaw).
    pub goal: Option<[f64; 3]>,
    /// Mean landing error (x, y) [m].
    pub landing_error_mean_m: Option<[f64; 2]>,
    /// Largest landing error [m].
    pub landing_error_max_m: f64,
}

/// The real-time set-up's part of [`RtLoopSummary`].
#[derive(Debug, Serialize)]
pub struct RtSetupSummary {
    /// The core the loop was pinned to.
    pub pinned_core: Option<usize>,
    /// Whether it runs SCHED_FIFO.
    pub sched_fifo: bool,
    /// Whether its memory is locked.
    pub memory_locked: bool,
}

impl RtLoopSummary {
    /// The summary of a run that stopped for `stop`.
    pub fn new(scenario: &Scenario, report: &rt_setup::RtSetupReport, stats: &RunStats, stop: StopReason) -> Self {
        let mut histograms = stage_map(stats, bins, "stage_");
        for (name, h) in [
            ("compute", &stats.compute),
            ("wake_latency", &stats.wake_latency),
            ("hal_to_rt", &stats.hal_to_rt),
            ("sensor_to_command", &stats.sensor_to_command),
            ("baseline_wake_latency", &stats.baseline_wake_latency),
        ] {
            histograms[name] = bins(h);
        }
        let walking = stats.steps_planned.map(|steps_planned| WalkingSummary {
            steps_planned,
            steps_completed: stats.steps_completed,
            early_touchdowns: stats.early_touchdowns,
            late_touchdowns: stats.late_touchdowns,
            scuffs: stats.scuffs,
            walking_stopped_at_s: stats.walking_stopped_at_s,
            walking_resumed_at_s: stats.walking_resumed_at_s,
            goal: stats.walking_goal,
            landing_error_mean_m: stats.landing_error_mean(),
            landing_error_max_m: stats.landing_error_max,
        });
        let hal_clock = scenario.mode == Mode::Lockstep || scenario.rt.clock == Clock::Hal;
        Self {
            stop: format!("{stop:?}"),
            mode: scenario.mode_name(),
            clock: if hal_clock { "hal" } else { "own" },
            cycles: stats.cycles,
            deadline_misses: stats.deadline_misses,
            rejected_frames: stats.rejected_frames,
            sensor_faults: stats.sensor_faults,
            sensor_frames_missing: stats.sensor_frames_missing,
            sensor_frames_frozen: stats.sensor_frames_frozen,
            sensor_frames_implausible: stats.sensor_frames_implausible,
            safe_mode_at_s: stats.safe_mode_at_s,
            frames_skipped: stats.frames_skipped,
            compute_overruns: stats.compute_overruns,
            out_of_order_frames: stats.out_of_order_frames,
            heap_allocations_in_loop: stats.heap_allocations_in_loop,
            first_heap_allocation_cycle: stats.first_heap_allocation_cycle,
            largest_heap_request_in_loop_bytes: rt_support::alloc_counter::largest_heap_request_while_active(),
            pool_allocations_in_loop: stats.pool_allocations_in_loop,
            pool_high_water_blocks: stats.pool_high_water,
            warmup_cycles: WARMUP_CYCLES,
            cycle_compute_us: percentiles_us(&stats.compute),
            stage_compute_us: stage_map(stats, percentiles_us, ""),
            wake_latency_us: percentiles_us(&stats.wake_latency),
            hal_to_rt_us: percentiles_us(&stats.hal_to_rt),
            sensor_to_command_us: percentiles_us(&stats.sensor_to_command),
            after_command_us: percentiles_us(&stats.after_command),
            baseline_wake_latency_us: percentiles_us(&stats.baseline_wake_latency),
            histograms_ns: histograms,
            worker_timeouts: stats.worker_timeouts,
            dcm_error_rms_m: stats.dcm_error_rms(),
            dcm_error_max_m: (stats.dcm_error_cycles > 0).then_some(stats.dcm_error_max),
            dcm_error_cycles: stats.dcm_error_cycles,
            wrench_qp: stats.wrench_qp,
            zmp_saturation_ratio: stats.zmp_saturation_ratio(),
            zmp_saturation_margin_m: support_area::SATURATION_MARGIN_M,
            zmp_margin_min_m: stats.zmp_margin_min,
            previews_received: stats.previews_received,
            walking,
            preview_age_max_cycles: stats.preview_age_max_cycles,
            rt_setup: RtSetupSummary {
                pinned_core: report.pinned_core,
                sched_fifo: report.fifo,
                memory_locked: report.memory_locked,
            },
            faults: stats.faults.clone(),
            longest_stall_ms: stats.longest_stall_ns as f64 * 1e-6,
            stalls: stats.stall_count,
            max_base_tilt_deg: stats.max_base_tilt.to_degrees(),
            stiffness_probe: stats.stiffness_probe,
            com_calibration: stats.com_calibration,
            worker_restart_waits: stats.worker_restart_waits,
            publish_failures: stats.publish_failures,
        }
    }
}
