//! The HAL process: publishes sensor frames, applies joint commands, in lockstep or real time
//! (docs/design.md §4).
//!
//! * Lockstep: publish frame k, wait for the command answering frame k, step the plant by one
//!   period. Simulated time advances by exactly one period per command, so a run is
//!   deterministic whatever the machine's load.
//! * Real time: every 5 ms on the wall clock (absolute deadlines, SCHED_FIFO where permitted),
//!   apply the newest command, step, publish.
//!
//! Sensor faults of the scenario (`nan_sensors_at`, `freeze_sensors_at`) are injected here, after
//! the backend, so that they reach the rt-loop exactly as corrupted hardware data would.

use std::fmt;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use robot_model::scenario::{Mode, Scenario, CONTROL_PERIOD_NS, CONTROL_PERIOD_S};
use robot_model::ConfigError;
use rt_support::{child_process::ChildArgs, clock, rt_setup, signals};
use shm_types::services::{self, Domain, ServiceError};
use shm_types::wake;
use shm_types::{HalStatus, JointCommand, SensorFrame};

use crate::backend::Backend;
use crate::iob::{Gains, IobBackend, IobError, IobOptions};
use crate::mujoco_sim::{MujocoSim, SimError, SimOptions};
use crate::safety_filter::{SafetyFilter, Staleness, Verdict};
use crate::sensor_model::SensorModel;

/// How long the HAL waits for the rt-loop to attach at start [s].
const ATTACH_TIMEOUT: Duration = Duration::from_secs(20);
/// Wall time without a command after which the lockstep HAL reports that the rt-loop is not
/// answering (it keeps holding the last safe posture and waiting).
const LOCKSTEP_WATCHDOG: Duration = Duration::from_secs(2);
/// How long the real-time HAL waits for the answer to its last frame before it exits.
const LAST_COMMAND_WAIT: Duration = Duration::from_millis(200);
/// Number of frames a `nan_sensors_at` fault corrupts (docs/design.md §9).
const NAN_FRAMES: u64 = 10;
/// Duration of a `freeze_sensors_at` fault [s] (docs/design.md §9).
const FREEZE_S: f64 = 0.5;
/// Number of frames a `spike_sensors_at` fault corrupts.
const SPIKE_FRAMES: u64 = 3;
/// Number of old frames an `out_of_order_sensors_at` fault publishes again.
const REPLAYED_FRAMES: usize = 10;

/// Errors that stop the HAL.
#[derive(Debug)]
pub enum HalError {
    /// The scenario or robot configuration is invalid.
    Config(ConfigError),
    /// Shared memory could not be set up.
    Service(ServiceError),
    /// A port could not be created.
    Port(services::PortError),
    /// The simulation could not be built.
    Sim(SimError),
    /// The robot's I/O library could not be opened or refused the servo-on sequence.
    Iob(IobError),
    /// The rt-loop did not attach in time.
    RtLoopAbsent,
    /// The summary could not be written.
    Summary(String),
}

impl fmt::Display for HalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => write!(f, "{e}"),
            Self::Service(e) => write!(f, "{e}"),
            Self::Port(e) => write!(f, "{e}"),
            Self::Sim(e) => write!(f, "{e}"),
            Self::Iob(e) => write!(f, "{e}"),
            Self::RtLoopAbsent => write!(f, "the rt-loop did not attach within {} s", ATTACH_TIMEOUT.as_secs()),
            Self::Summary(e) => write!(f, "cannot write summary: {e}"),
        }
    }
}

impl std::error::Error for HalError {}

impl From<ConfigError> for HalError {
    fn from(e: ConfigError) -> Self {
        Self::Config(e)
    }
}

impl From<SimError> for HalError {
    fn from(e: SimError) -> Self {
        Self::Sim(e)
    }
}

impl From<IobError> for HalError {
    fn from(e: IobError) -> Self {
        Self::Iob(e)
    }
}

impl From<ServiceError> for HalError {
    fn from(e: ServiceError) -> Self {
        Self::Service(e)
    }
}

fn port_err(e: impl Into<services::PortError>) -> HalError {
    HalError::Port(e.into())
}

/// What the HAL reports at the end of a run.
#[derive(Debug, Clone, Default)]
pub struct HalSummary {
    /// Sensor frames published.
    pub frames_sent: u64,
    /// Sensor frames dropped by the sensor model (not published).
    pub frames_dropped: u64,
    /// FNV-1a hash of every published frame (publish timestamps excluded): two lockstep runs of
    /// one scenario and seed give the same hash.
    pub sensor_stream_hash: u64,
    /// Commands received.
    pub commands_received: u64,
    /// Commands that answered the frame they were due for.
    pub commands_matched: u64,
    /// Commands that answered another frame (stale, duplicate or out of order).
    pub commands_out_of_order: u64,
    /// Periods without a new command (real time) or watchdog expiries (lockstep).
    pub commands_missed: u64,
    /// Commands refused by the safety filter.
    pub commands_rejected: u64,
    /// Commands clamped or rate-limited by the safety filter.
    pub commands_limited: u64,
    /// Periods in which the safety filter held the last safe posture for stale commands.
    pub holding_periods: u64,
    /// Backend: `loopback` or `iob`.
    pub backend: &'static str,
    /// Simulated or robot time at the end [s].
    pub sim_time_s: f64,
    /// Ground-truth base position at the end [m].
    pub final_base_position: Option<[f64; 3]>,
    /// Ground-truth base position of the first frame [m] (standing in the initial stance).
    pub initial_base_position: Option<[f64; 3]>,
    /// Ground-truth sole centres at the end, `[LEFT, RIGHT]` [m]: where the walk put the feet.
    pub final_sole_positions: Option<[[f64; 3]; 2]>,
    /// Whether the robot fell.
    pub fell: bool,
    /// Time of the fall [s].
    pub fall_time_s: Option<f64>,
    /// Periods in which a link other than the feet touched the scene before a fall (simulation).
    pub body_contact_periods: Option<u64>,
    /// The first such contact: time [s] and link.
    pub first_body_contact: Option<(f64, String)>,
    /// Wall time of the run loop [s].
    pub wall_time_s: f64,
    /// Whether the run stopped early on SIGINT/SIGTERM.
    pub interrupted: bool,
    /// Faults observed or injected, one line each.
    pub faults: Vec<String>,
    /// What the backend probed and did at start (the robot: its features, conventions, gains).
    pub backend_report: Option<serde_json::Value>,
    /// Messages that could not be published (the loan or the send failed).
    pub publish_failures: PublishFailures,
    /// Where the run loop's wall time went.
    pub wall: WallTimes,
}

/// Wall time of the run loop by activity, summed over the run [ns]: what bounds the speed of a
/// lockstep run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WallTimes {
    /// Stepping the plant (the simulation's physics; the robot's wait for its period).
    pub plant_ns: u64,
    /// Reading the sensors and publishing the frame.
    pub sensors_ns: u64,
    /// Waiting for the rt-loop's command answering the frame (lockstep).
    pub waiting_ns: u64,
    /// Periods of the loop.
    pub periods: u64,
}

impl WallTimes {
    fn per_period_us(&self, ns: u64) -> f64 {
        ns as f64 * 1e-3 / self.periods.max(1) as f64
    }
}

/// Messages the HAL could not publish, by service.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PublishFailures {
    /// Sensor frames (each one a period without a frame for the rt-loop).
    pub sensors: u64,
    /// Ground-truth samples (missing from the log).
    pub ground_truth: u64,
    /// Status samples.
    pub status: u64,
}

impl HalSummary {
    /// The summary as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "frames_sent": self.frames_sent,
            "frames_dropped": self.frames_dropped,
            "sensor_stream_hash": format!("{:016x}", self.sensor_stream_hash),
            "real_time_factor": if self.wall_time_s > 0.0 { Some(self.sim_time_s / self.wall_time_s) } else { None },
            "commands_received": self.commands_received,
            "commands_matched": self.commands_matched,
            "commands_out_of_order": self.commands_out_of_order,
            "commands_missed": self.commands_missed,
            "commands_rejected": self.commands_rejected,
            "commands_limited": self.commands_limited,
            "holding_periods": self.holding_periods,
            "backend": self.backend,
            "sim_time_s": self.sim_time_s,
            "final_base_position": self.final_base_position,
            "initial_base_position": self.initial_base_position,
            "final_sole_positions": self.final_sole_positions,
            "fell": self.fell,
            "fall_time_s": self.fall_time_s,
            "body_contact_periods": self.body_contact_periods,
            "first_body_contact": self.first_body_contact.as_ref().map(|(t, link)| serde_json::json!({"time_s": t, "link": link})),
            "wall_time_s": self.wall_time_s,
            "interrupted": self.interrupted,
            "faults": self.faults,
            "iob": self.backend_report,
            "wall_per_period_us": {
                "plant": self.wall.per_period_us(self.wall.plant_ns),
                "sensors": self.wall.per_period_us(self.wall.sensors_ns),
                "waiting_for_command": self.wall.per_period_us(self.wall.waiting_ns),
                "total": self.wall_time_s * 1e6 / self.wall.periods.max(1) as f64,
            },
            "publish_failures": {
                "sensors": self.publish_failures.sensors,
                "ground_truth": self.publish_failures.ground_truth,
                "status": self.publish_failures.status,
            },
        })
    }
}

/// Injects the scenario's sensor faults into outgoing frames.
#[derive(Debug, Clone)]
struct FaultInjector {
    nan_from: Option<u64>,
    freeze_from: Option<u64>,
    freeze_cycles: u64,
    frozen: Option<SensorFrame>,
    spike_from: Option<u64>,
    spike_force: f64,
    spike_joint: usize,
    replay_at: Option<u64>,
    history: Vec<SensorFrame>,
}

impl FaultInjector {
    fn new(scenario: &Scenario, model: &robot_model::Model) -> Self {
        let cycle = |t: f64| (t / CONTROL_PERIOD_S).round() as u64;
        let replay_at = scenario.faults.out_of_order_sensors_at.map(cycle);
        Self {
            nan_from: scenario.faults.nan_sensors_at.map(cycle),
            freeze_from: scenario.faults.freeze_sensors_at.map(cycle),
            freeze_cycles: cycle(FREEZE_S),
            frozen: None,
            spike_from: scenario.faults.spike_sensors_at.map(cycle),
            spike_force: 20.0 * model.total_mass * robot_model::pendulum::GRAVITY,
            spike_joint: model.joint("L_KNEE_P").unwrap_or(0),
            replay_at,
            history: Vec::with_capacity(if replay_at.is_some() { REPLAYED_FRAMES } else { 0 }),
        }
    }

    /// Corrupts `frame` (measurements only; the header is the HAL's) if cycle `k` is faulty.
    /// Returns a description the first time a fault starts.
    fn apply(&mut self, k: u64, frame: &mut SensorFrame) -> Option<String> {
        let mut started = None;
        let t = k as f64 * CONTROL_PERIOD_S;
        if let Some(from) = self.freeze_from {
            if k >= from && k < from + self.freeze_cycles {
                let header = frame.header;
                match self.frozen {
                    None => {
                        self.frozen = Some(*frame);
                        started = Some(format!("sensor stream frozen at t={t:.3} s for {FREEZE_S} s (injected)"));
                    }
                    Some(frozen) => *frame = frozen,
                }
                frame.header = header;
            }
        }
        if let Some(from) = self.nan_from {
            if k >= from && k < from + NAN_FRAMES {
                let n = frame.joint_count as usize;
                frame.q[..n].fill(f64::NAN);
                frame.foot_wrench[0].force[2] = f64::NAN;
                if k == from {
                    started = Some(format!("NaN in {NAN_FRAMES} sensor frames from t={t:.3} s (injected)"));
                }
            }
        }
        if let Some(from) = self.spike_from {
            if k >= from && k < from + SPIKE_FRAMES {
                frame.foot_wrench[shm_types::LEFT].force[2] = self.spike_force;
                frame.q[self.spike_joint] += 0.5;
                if k == from {
                    started = Some(format!(
                        "spikes in {SPIKE_FRAMES} sensor frames from t={t:.3} s (left F/T {:.0} N, knee +0.5 rad; injected)",
                        self.spike_force
                    ));
                }
            }
        }
        started
    }

    /// Keeps `frame` (as published) for a later replay.
    fn remember(&mut self, frame: &SensorFrame) {
        if self.replay_at.is_some() {
            if self.history.len() == REPLAYED_FRAMES {
                self.history.remove(0);
            }
            self.history.push(*frame);
        }
    }

    /// The old frames to publish again before frame `k`, out of sequence.
    fn replay(&self, k: u64) -> &[SensorFrame] {
        if self.replay_at == Some(k) {
            &self.history
        } else {
            &[]
        }
    }
}

/// Runs the HAL until the scenario's duration is over or SIGINT/SIGTERM; writes the summary.
pub fn run(options: &ChildArgs) -> Result<HalSummary, HalError> {
    signals::install_termination_handler();
    let scenario = Scenario::from_file(&options.scenario)?;
    let robot = scenario.robot_config()?;
    let model = robot.load_model()?;
    // A plan's initial stance is where the robot starts standing (checked with the plan).
    let posture = match scenario.footstep_plan(&robot, &model)? {
        Some(plan) => Some(
            robot_model::stance::standing_posture(&model, &robot, &plan.initial_stance())
                .map_err(|e| ConfigError::new(plan.source.display().to_string(), "contact[1].position", e.0))?,
        ),
        None => None,
    };
    let sim_options = SimOptions {
        posture,
        scene: scenario.scene.clone(),
        model_error: scenario.model_error.unwrap_or_default(),
        pushes: scenario.push.clone(),
        servo_alarm_at: scenario.faults.servo_alarm_at,
        ..Default::default()
    };
    match scenario.iob_setup(&robot, &model)? {
        Some(setup) => {
            let iob = &setup.iob;
            let period_s = CONTROL_PERIOD_NS as f64 * 1e-9;
            let plant = IobBackend::open(&IobOptions {
                library: setup.library,
                joint_names: setup
                    .joint_of_iob
                    .iter()
                    .map(|j| j.map_or(String::new(), |j| model.joints[j].name.clone()))
                    .collect(),
                joint_of_iob: setup.joint_of_iob,
                model_joints: model.joint_count(),
                force_sensors: robot.iob.force_sensors,
                imu: robot.iob.imu,
                period_ns: CONTROL_PERIOD_NS,
                signal_success: iob.signal_success,
                jid_all: iob.jid_all,
                gains: (!iob.pgain.is_empty()).then(|| Gains {
                    pgain: iob.pgain.clone(),
                    dgain: iob.dgain.clone(),
                    ramp_s: iob.gain_ramp_s,
                }),
                status_period: ((iob.status_period_s / period_s).round() as u32).max(1),
                max_driver_temperature: iob.max_driver_temperature,
                calibration: setup.calibration,
            })?;
            serve(options, &scenario, &robot, &model, plant, "iob")
        }
        None => {
            let plant = MujocoSim::new(&model, &robot, &sim_options)?;
            serve(options, &scenario, &robot, &model, plant, "loopback")
        }
    }
}

/// The HAL's loop over one backend.
fn serve<B: Backend>(
    options: &ChildArgs,
    scenario: &Scenario,
    robot: &robot_model::RobotConfig,
    model: &robot_model::Model,
    mut plant: B,
    backend: &'static str,
) -> Result<HalSummary, HalError> {
    let mut sensor_model = scenario.sensors.as_ref().map(|s| SensorModel::new(s, scenario.seed));
    // The supervisor, and whether the HAL holds the robot after its death.
    let (started_under, mut orphan_hold) = (rt_support::child_process::parent(), false);

    let domain = Domain::new(&options.domain)?;
    let node = domain.node("hal")?;
    let sensors = services::sensors(&node)?;
    let sensor_publisher = sensors.publisher_builder().create().map_err(port_err)?;
    let sensor_event = services::sensors_event(&node)?;
    let sensor_notifier = sensor_event.notifier_builder().create().map_err(port_err)?;
    let commands = services::commands(&node)?;
    let command_subscriber =
        commands.subscriber_builder().buffer_size(services::CONTROL_BUFFER).create().map_err(port_err)?;
    let command_event = services::commands_event(&node)?;
    let command_listener = command_event.listener_builder().create().map_err(port_err)?;
    let status = services::hal_status(&node)?;
    let status_publisher = status.publisher_builder().create().map_err(port_err)?;
    let truth = services::ground_truth(&node)?;
    let truth_publisher = truth.publisher_builder().create().map_err(port_err)?;
    let mut truth_sample = shm_types::GroundTruth::zeroed();

    if scenario.mode == Mode::Realtime {
        let report = rt_setup::apply(&rt_setup::RtSettings {
            core: Some(robot.rt.worker_core),
            fifo_priority: Some(robot.rt.hal_priority),
            lock_memory: true,
            prefault_stack_bytes: 256 * 1024,
            ..Default::default()
        });
        report.warn("hal-hrp4");
    }

    // Wait for the rt-loop: its command publisher exists once its sensor subscriber does.
    let attach_start = Instant::now();
    while commands.dynamic_config().number_of_publishers() == 0 {
        if signals::termination_requested() {
            return finish(options, HalSummary { interrupted: true, ..Default::default() });
        }
        if attach_start.elapsed() > ATTACH_TIMEOUT {
            return Err(HalError::RtLoopAbsent);
        }
        std::thread::sleep(Duration::from_millis(2));
    }

    let n = plant.joint_count();
    let mut frame = SensorFrame::zeroed();
    plant.read_sensors(&mut frame);
    let mut filter = SafetyFilter::new(model, &frame.q[..n], CONTROL_PERIOD_S, robot.safety.stale_command_cycles);
    let mut faults = FaultInjector::new(scenario, model);
    let mut summary = HalSummary { backend, ..Default::default() };
    let mut hal_status = HalStatus::zeroed();
    let cycles = scenario.cycles();
    let wall_start = Instant::now();
    let mut next_deadline = clock::monotonic_ns();
    let mut last_command_seen = Instant::now();
    let mut watchdog_reported = false;

    let apply_command = |cmd: &JointCommand, filter: &mut SafetyFilter, summary: &mut HalSummary, t: f64| {
        let count = (cmd.joint_count as usize).min(shm_types::MAX_JOINTS);
        let (verdict, staleness) = filter.command(&cmd.q[..count]);
        match verdict {
            Verdict::Passed => {}
            Verdict::Limited => summary.commands_limited += 1,
            Verdict::Rejected => summary.commands_rejected += 1,
        }
        if staleness == Staleness::Resumed {
            summary.faults.push(format!("hal: commands resumed at t={t:.3} s"));
        }
    };

    'run: for k in 0..cycles {
        if signals::termination_requested() {
            // On the robot, the SIGTERM of a dead supervisor (its parent-death signal) does not
            // drop the robot: the HAL goes on to the end of the run with no commands coming, so
            // the safety filter holds the last safe posture. A second SIGINT/SIGTERM stops it.
            if plant.clocks_itself() && !orphan_hold && rt_support::child_process::parent() != started_under {
                orphan_hold = true;
                signals::clear_termination_request();
                summary.faults.push(format!(
                    "hal: the supervisor died at t={:.3} s; holding the last safe posture to the end of the run \
                     (SIGINT or SIGTERM to stop)",
                    k as f64 * CONTROL_PERIOD_S
                ));
            } else {
                summary.interrupted = true;
                break;
            }
        }
        let seq = k + 1;
        let t = k as f64 * CONTROL_PERIOD_S;
        if scenario.mode == Mode::Realtime {
            // The period starts: on the robot's I/O signal, or on the wall clock for a
            // simulation (which then computes the period once the command is written).
            if plant.clocks_itself() {
                plant.step();
            } else {
                next_deadline += CONTROL_PERIOD_NS;
                clock::sleep_until_ns(next_deadline);
            }
            // Newest command first; anything that is not the answer to the previous frame is
            // counted as out of order.
            let mut newest: Option<JointCommand> = None;
            while let Ok(Some(sample)) = command_subscriber.receive() {
                summary.commands_received += 1;
                newest = Some(*sample);
            }
            match newest {
                Some(cmd) => {
                    if cmd.sensor_seq + 1 == seq {
                        summary.commands_matched += 1;
                    } else {
                        summary.commands_out_of_order += 1;
                    }
                    apply_command(&cmd, &mut filter, &mut summary, t);
                }
                // Commands are stale once they have started: the rt-loop's start-up (first
                // frame, set-up) is not a fault.
                None if summary.commands_received > 0 => {
                    summary.commands_missed += 1;
                    if filter.no_command() == Staleness::StartedHolding {
                        summary.faults.push(format!(
                            "hal: no command for {} periods at t={t:.3} s; holding the last safe posture",
                            robot.safety.stale_command_cycles
                        ));
                    }
                }
                None => {}
            }
            if filter.holding() {
                summary.holding_periods += 1;
            }
            plant.write_command(filter.output());
            if !plant.clocks_itself() {
                plant.step();
            }
        }

        let last_frame = k + 1 == cycles;
        let sensors_start = clock::monotonic_ns();
        summary.wall.periods += 1;
        frame.header.seq = seq;
        frame.header.stamp_ns = plant.time_ns();
        plant.read_sensors(&mut frame);
        while let Some(fault) = plant.take_fault() {
            summary.faults.push(fault);
        }
        frame.header.flags = if last_frame { SensorFrame::FLAG_LAST } else { 0 }
            | if plant.hardware_fault() { SensorFrame::FLAG_HARDWARE_FAULT } else { 0 };
        // The last frame is never dropped: the rt-loop must see the end of the run.
        let delivered = sensor_model.as_mut().is_none_or(|m| m.apply(&mut frame)) || last_frame;
        if let Some(fault) = faults.apply(k, &mut frame) {
            summary.faults.push(fault);
        }
        let replay = faults.replay(k);
        for old in replay {
            let mut old = *old;
            old.header.publish_mono_ns = clock::monotonic_ns();
            if !services::publish(&sensor_publisher, old) {
                summary.publish_failures.sensors += 1;
            }
        }
        if !replay.is_empty() {
            summary.faults.push(format!(
                "{REPLAYED_FRAMES} old sensor frames published again, out of sequence, at t={t:.3} s (injected)"
            ));
        }
        if delivered {
            faults.remember(&frame);
            frame.header.publish_mono_ns = 0;
            summary.sensor_stream_hash = fnv1a(summary.sensor_stream_hash, &frame);
            frame.header.publish_mono_ns = clock::monotonic_ns();
            if services::publish(&sensor_publisher, frame) {
                summary.frames_sent += 1;
            } else {
                summary.publish_failures.sensors += 1;
            }
            let _ = sensor_notifier.notify();
        } else {
            summary.frames_dropped += 1;
        }
        summary.wall.sensors_ns += clock::monotonic_ns() - sensors_start;

        // Lockstep: wait for the command answering this frame (a dropped frame gets no answer:
        // the servos keep the last command for a period), then step the plant by one period.
        if scenario.mode == Mode::Lockstep && delivered {
            let wait_start_ns = clock::monotonic_ns();
            loop {
                let mut answer: Option<JointCommand> = None;
                while let Ok(Some(sample)) = command_subscriber.receive() {
                    summary.commands_received += 1;
                    if sample.sensor_seq == seq {
                        answer = Some(*sample);
                    } else {
                        summary.commands_out_of_order += 1;
                    }
                }
                if let Some(cmd) = answer {
                    summary.commands_matched += 1;
                    apply_command(&cmd, &mut filter, &mut summary, t);
                    last_command_seen = Instant::now();
                    watchdog_reported = false;
                    break;
                }
                if signals::termination_requested() {
                    summary.interrupted = true;
                    break 'run;
                }
                if !watchdog_reported && last_command_seen.elapsed() > LOCKSTEP_WATCHDOG {
                    summary.commands_missed += 1;
                    // Simulated time stands still in lockstep: the posture is held as it is.
                    filter.hold();
                    hal_status.holding = u32::from(filter.holding());
                    publish_status(&status_publisher, &mut hal_status, &mut summary, seq, plant.time_ns());
                    summary.faults.push(format!(
                        "hal: no command for frame {seq} (t={:.3} s) within {} s; holding the last safe posture",
                        k as f64 * CONTROL_PERIOD_S,
                        LOCKSTEP_WATCHDOG.as_secs()
                    ));
                    watchdog_reported = true;
                }
                let _ = wake::wait(&command_listener, Duration::from_millis(50));
            }
            summary.wall.waiting_ns += clock::monotonic_ns() - wait_start_ns;
        }
        if scenario.mode == Mode::Lockstep {
            let plant_start = clock::monotonic_ns();
            plant.write_command(filter.output());
            plant.step();
            summary.wall.plant_ns += clock::monotonic_ns() - plant_start;
        }

        if let Some(sim) = plant.simulation() {
            sim.ground_truth(&mut truth_sample);
            summary.initial_base_position.get_or_insert(truth_sample.base_position);
            truth_sample.header.seq = seq;
            truth_sample.header.stamp_ns = plant.time_ns();
            truth_sample.header.publish_mono_ns = clock::monotonic_ns();
            if !services::publish(&truth_publisher, truth_sample) {
                summary.publish_failures.ground_truth += 1;
            }
        }
        hal_status.holding = u32::from(filter.holding());
        publish_status(&status_publisher, &mut hal_status, &mut summary, seq, plant.time_ns());
    }

    if scenario.mode == Mode::Realtime && !summary.interrupted {
        // Let the rt-loop answer the last frame before this process (and its ports) go away.
        let deadline = Instant::now() + LAST_COMMAND_WAIT;
        'last: while Instant::now() < deadline {
            while let Ok(Some(sample)) = command_subscriber.receive() {
                summary.commands_received += 1;
                if sample.header.flags & JointCommand::FLAG_LAST != 0 {
                    summary.commands_matched += 1;
                    break 'last;
                }
            }
            let _ = wake::wait(&command_listener, Duration::from_millis(5));
        }
    }
    summary.wall_time_s = wall_start.elapsed().as_secs_f64();
    summary.sim_time_s = plant.time_ns() as f64 * 1e-9;
    if let Some(sim) = plant.simulation() {
        sim.ground_truth(&mut truth_sample);
        summary.final_base_position = Some(truth_sample.base_position);
        summary.final_sole_positions = Some(truth_sample.sole_position);
        summary.fall_time_s = sim.fall_time_ns().map(|t| t as f64 * 1e-9);
        let contacts = sim.body_contacts();
        summary.body_contact_periods = Some(contacts.periods);
        summary.first_body_contact = contacts.first.as_ref().map(|(t, link)| (*t as f64 * 1e-9, link.clone()));
    }
    while let Some(fault) = plant.take_fault() {
        summary.faults.push(fault);
    }
    summary.backend_report = plant.report();
    if summary.publish_failures.sensors > 0 {
        summary.faults.push(format!(
            "hal: {} sensor frames could not be published (shared-memory loan or send failed)",
            summary.publish_failures.sensors
        ));
    }
    summary.fell = summary.fall_time_s.is_some();
    finish(options, summary)
}

/// Publishes the HAL's status of frame `seq`; a status that could not be published is counted.
fn publish_status(
    publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, HalStatus, ()>,
    status: &mut HalStatus,
    summary: &mut HalSummary,
    seq: u64,
    time_ns: u64,
) {
    status.header.seq = seq;
    status.header.stamp_ns = time_ns;
    status.header.publish_mono_ns = clock::monotonic_ns();
    status.frames_sent = summary.frames_sent;
    status.commands_received = summary.commands_received;
    status.commands_out_of_order = summary.commands_out_of_order;
    status.commands_missed = summary.commands_missed;
    if !services::publish(publisher, *status) {
        summary.publish_failures.status += 1;
    }
}

/// FNV-1a over the bytes of a frame, continuing from `hash` (0 starts a new stream).
fn fnv1a(hash: u64, frame: &SensorFrame) -> u64 {
    let mut h = if hash == 0 { 0xcbf2_9ce4_8422_2325 } else { hash };
    // SAFETY: SensorFrame is `repr(C)`, `Copy`, made of integers and floats; reading its bytes
    // (padding is explicit and zero) is sound.
    let bytes = unsafe {
        std::slice::from_raw_parts((frame as *const SensorFrame).cast::<u8>(), std::mem::size_of::<SensorFrame>())
    };
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn finish(options: &ChildArgs, summary: HalSummary) -> Result<HalSummary, HalError> {
    if let Some(path) = &options.summary_out {
        let bytes = serde_json::to_vec_pretty(&summary.to_json()).expect("a JSON value serialises");
        rt_support::fs::write_atomically(path, &bytes)
            .map_err(|e| HalError::Summary(format!("{}: {e}", path.display())))?;
    }
    Ok(summary)
}
