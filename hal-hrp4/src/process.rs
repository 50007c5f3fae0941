//! The HAL process: publishes sensor frames, applies joint commands, in lockstep or real time
//! (docs/design.md §4).
//!
//! * Lockstep: publish frame k, wait for the command answering frame k, step the plant by one
//!   period. Simulated time advances by exactly one period per command, so a run is
//!   deterministic whatever the machine's load.
//! * Real time: every 5 ms on the wall clock (absolute deadlines, SCHED_FIFO where permitted),
//!   apply the newest command, step, publish.
//!
//! Each period is a short pipeline of the HAL's parts: the command side ([`CommandIntake`]: the
//! rt-loop's commands through the safety filter), the backend ([`Backend`]: the robot or its
//! simulation), the sensor side ([`SensorOutput`]: the frame with the scenario's sensor model and
//! injected faults) and the status (with the simulation's ground truth).

use std::fmt;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use robot_model::scenario::{Mode, Scenario, CONTROL_PERIOD_NS, CONTROL_PERIOD_S};
use robot_model::ConfigError;
use rt_support::child_process::{write_summary, ChildArgs, ChildError};
use rt_support::{clock, rt_setup, signals};
use serde::Serialize;
use shm_types::services::{self, Domain};
use shm_types::{GroundTruth, HalStatus, SensorFrame};

use crate::backend::{Backend, BackendError};
use crate::command_intake::{Answer, CommandIntake};
use crate::fault::HalFault;
use crate::iob::{Gains, IobBackend, IobOptions};
use crate::mujoco_sim::{MujocoSim, SimOptions};
use crate::safety_filter::SafetyFilter;
use crate::sensor_output::SensorOutput;

/// How long the HAL waits for the rt-loop to attach at start [s].
const ATTACH_TIMEOUT: Duration = Duration::from_secs(20);
/// How long the real-time HAL waits for the answer to its last frame before it exits.
const LAST_COMMAND_WAIT: Duration = Duration::from_millis(200);

/// Errors that stop the HAL: those every child shares, and its own ([`HalFailure`]).
pub type HalError = ChildError<HalFailure>;

/// What stops the HAL besides its configuration, ports and summary.
#[derive(Debug)]
pub enum HalFailure {
    /// The backend could not start (the simulation could not be built; the robot's I/O library
    /// could not be opened or refused the servo-on sequence).
    Backend(BackendError),
    /// The rt-loop did not attach in time.
    RtLoopAbsent,
}

impl fmt::Display for HalFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Backend(e) => write!(f, "{e}"),
            Self::RtLoopAbsent => write!(f, "the rt-loop did not attach within {} s", ATTACH_TIMEOUT.as_secs()),
        }
    }
}

fn backend_err(e: impl Into<BackendError>) -> HalError {
    ChildError::Own(HalFailure::Backend(e.into()))
}

/// What the HAL reports at the end of a run (`--summary-out`: this struct's fields as keys).
#[derive(Debug, Clone, Default, Serialize)]
pub struct HalSummary {
    /// Sensor frames published.
    pub frames_sent: u64,
    /// Sensor frames dropped by the sensor model (not published).
    pub frames_dropped: u64,
    /// FNV-1a hash of every published frame (publish timestamps excluded): two lockstep runs of
    /// one scenario and seed give the same hash (16 hexadecimal digits in the summary).
    #[serde(serialize_with = "hex")]
    pub sensor_stream_hash: u64,
    /// Simulated (or robot) time over wall time; none before the loop ran.
    pub real_time_factor: Option<f64>,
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
    /// The first such contact.
    pub first_body_contact: Option<BodyContact>,
    /// Wall time of the run loop [s].
    pub wall_time_s: f64,
    /// Whether the run stopped early on SIGINT/SIGTERM.
    pub interrupted: bool,
    /// The CPUs the HAL may run on, after its set-up (docs/running.md, "Cores").
    pub cpus: Vec<usize>,
    /// Faults observed or injected, in order (their texts in the summary).
    #[serde(serialize_with = "rt_support::child_process::serialize_texts")]
    pub faults: Vec<HalFault>,
    /// What the backend probed and did at start (the robot: its features, conventions, gains)
    /// and its failure counters.
    #[serde(rename = "iob")]
    pub backend_report: Option<serde_json::Value>,
    /// Where the run loop's wall time went, per period [us].
    pub wall_per_period_us: WallPerPeriod,
    /// Messages that could not be published (the loan or the send failed).
    pub publish_failures: PublishFailures,
    /// Where the run loop's wall time went [ns].
    #[serde(skip)]
    pub wall: WallTimes,
}

/// A contact of a link other than the feet with the scene.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BodyContact {
    /// When [s].
    pub time_s: f64,
    /// The link.
    pub link: String,
}

/// The run loop's wall time per period, by activity [us] ([`WallTimes`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WallPerPeriod {
    /// Stepping the plant.
    pub plant: f64,
    /// Reading the sensors and publishing the frame.
    pub sensors: f64,
    /// Waiting for the rt-loop's command (lockstep).
    pub waiting_for_command: f64,
    /// The whole period.
    pub total: f64,
}

fn hex<S: serde::Serializer>(hash: &u64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{hash:016x}"))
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
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PublishFailures {
    /// Sensor frames (each one a period without a frame for the rt-loop).
    pub sensors: u64,
    /// Ground-truth samples (missing from the log).
    pub ground_truth: u64,
    /// Status samples.
    pub status: u64,
}

impl HalSummary {
    /// Fills the figures computed from the others at the end of the run.
    fn close(&mut self) {
        self.real_time_factor = (self.wall_time_s > 0.0).then(|| self.sim_time_s / self.wall_time_s);
        let w = &self.wall;
        self.wall_per_period_us = WallPerPeriod {
            plant: w.per_period_us(w.plant_ns),
            sensors: w.per_period_us(w.sensors_ns),
            waiting_for_command: w.per_period_us(w.waiting_ns),
            total: self.wall_time_s * 1e6 / w.periods.max(1) as f64,
        };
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
            })
            .map_err(backend_err)?;
            serve(options, &scenario, &robot, &model, plant, "iob")
        }
        None => {
            let plant = MujocoSim::new(&model, &robot, &sim_options).map_err(backend_err)?;
            serve(options, &scenario, &robot, &model, plant, "loopback")
        }
    }
}

/// The HAL's ports other than the sensor and command sides: its status and the simulation's
/// ground truth, published every period.
struct StatusOutput {
    status: Publisher<ipc::Service, HalStatus, ()>,
    truth: Publisher<ipc::Service, GroundTruth, ()>,
    hal_status: HalStatus,
    truth_sample: GroundTruth,
}

impl StatusOutput {
    /// Publishes the HAL's status of frame `seq`; a status that could not be published is counted.
    fn publish_status(&mut self, commands: &CommandIntake, summary: &mut HalSummary, seq: u64, time_ns: u64) {
        let status = &mut self.hal_status;
        commands.status(status, summary);
        status.header.seq = seq;
        status.header.stamp_ns = time_ns;
        status.header.publish_mono_ns = clock::monotonic_ns();
        status.frames_sent = summary.frames_sent;
        if !services::publish(&self.status, *status) {
            summary.publish_failures.status += 1;
        }
    }

    /// Publishes the simulation's ground truth of frame `seq` (nothing on the robot).
    fn publish_truth(&mut self, plant: &dyn Backend, summary: &mut HalSummary, seq: u64) {
        let Some(sim) = plant.simulation() else { return };
        let truth = &mut self.truth_sample;
        sim.ground_truth(truth);
        summary.initial_base_position.get_or_insert(truth.base_position);
        truth.header.seq = seq;
        truth.header.stamp_ns = plant.time_ns();
        truth.header.publish_mono_ns = clock::monotonic_ns();
        if !services::publish(&self.truth, *truth) {
            summary.publish_failures.ground_truth += 1;
        }
    }
}

/// The HAL's loop over one backend: each period a pipeline of the command side
/// ([`CommandIntake`]), the plant, the sensor side ([`SensorOutput`]) and the status, in the
/// order of the mode (the module documentation).
fn serve<B: Backend>(
    options: &ChildArgs,
    scenario: &Scenario,
    robot: &robot_model::RobotConfig,
    model: &robot_model::Model,
    mut plant: B,
    backend: &'static str,
) -> Result<HalSummary, HalError> {
    // The supervisor, and whether the HAL holds the robot after its death.
    let (started_under, mut orphan_hold) = (rt_support::child_process::parent(), false);

    let domain = Domain::new(&options.domain)?;
    let node = domain.node("hal")?;
    let mut sensors = SensorOutput::new(
        services::sensors(&node)?.publisher_builder().create()?,
        services::sensors_event(&node)?.notifier_builder().create()?,
        scenario,
        model,
    );
    let commands_service = services::commands(&node)?;
    let command_subscriber = commands_service.subscriber_builder().buffer_size(services::CONTROL_BUFFER).create()?;
    let command_listener = services::commands_event(&node)?.listener_builder().create()?;
    let mut status = StatusOutput {
        status: services::hal_status(&node)?.publisher_builder().create()?,
        truth: services::ground_truth(&node)?.publisher_builder().create()?,
        hal_status: HalStatus::zeroed(),
        truth_sample: GroundTruth::zeroed(),
    };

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
    while commands_service.dynamic_config().number_of_publishers() == 0 {
        if signals::termination_requested() {
            return finish(options, HalSummary { interrupted: true, ..Default::default() });
        }
        if attach_start.elapsed() > ATTACH_TIMEOUT {
            return Err(ChildError::Own(HalFailure::RtLoopAbsent));
        }
        std::thread::sleep(Duration::from_millis(2));
    }

    let n = plant.joint_count();
    let mut first = SensorFrame::zeroed();
    plant.read_sensors(&mut first);
    let filter = SafetyFilter::new(model, &first.q[..n], CONTROL_PERIOD_S, robot.safety.stale_command_cycles);
    let mut commands =
        CommandIntake::new(command_subscriber, command_listener, filter, robot.safety.stale_command_cycles);
    let mut summary = HalSummary { backend, cpus: rt_setup::allowed_cpus(), ..Default::default() };
    let cycles = scenario.cycles();
    let wall_start = Instant::now();
    let mut next_deadline = clock::monotonic_ns();

    'run: for k in 0..cycles {
        if signals::termination_requested() {
            // On the robot, the SIGTERM of a dead supervisor (its parent-death signal) does not
            // drop the robot: the HAL goes on to the end of the run with no commands coming, so
            // the safety filter holds the last safe posture. A second SIGINT/SIGTERM stops it.
            if plant.clocks_itself() && !orphan_hold && rt_support::child_process::parent() != started_under {
                orphan_hold = true;
                signals::clear_termination_request();
                summary.faults.push(HalFault::SupervisorDied { t: k as f64 * CONTROL_PERIOD_S });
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
            commands.newest(seq, t, &mut summary);
            plant.write_command(commands.output());
            if !plant.clocks_itself() {
                plant.step();
            }
        }

        let sensors_start = clock::monotonic_ns();
        summary.wall.periods += 1;
        let delivered = sensors.publish(k, k + 1 == cycles, &mut plant, &mut summary);
        summary.wall.sensors_ns += clock::monotonic_ns() - sensors_start;

        if scenario.mode == Mode::Lockstep {
            // Wait for the command answering this frame (a dropped frame gets no answer: the
            // servos keep the last command for a period), then step the plant by one period.
            if delivered {
                let wait_start_ns = clock::monotonic_ns();
                loop {
                    match commands.answer(seq, t, &mut summary) {
                        Answer::Applied => break,
                        Answer::WatchdogExpired => status.publish_status(&commands, &mut summary, seq, plant.time_ns()),
                        Answer::Interrupted => {
                            summary.interrupted = true;
                            break 'run;
                        }
                    }
                }
                summary.wall.waiting_ns += clock::monotonic_ns() - wait_start_ns;
            }
            let plant_start = clock::monotonic_ns();
            plant.write_command(commands.output());
            plant.step();
            summary.wall.plant_ns += clock::monotonic_ns() - plant_start;
        }

        status.publish_truth(&plant, &mut summary, seq);
        status.publish_status(&commands, &mut summary, seq, plant.time_ns());
    }

    if scenario.mode == Mode::Realtime && !summary.interrupted {
        // Let the rt-loop answer the last frame before this process (and its ports) go away.
        commands.last(LAST_COMMAND_WAIT, &mut summary);
    }
    summary.wall_time_s = wall_start.elapsed().as_secs_f64();
    summary.sim_time_s = plant.time_ns() as f64 * 1e-9;
    if let Some(sim) = plant.simulation() {
        let mut truth = GroundTruth::zeroed();
        sim.ground_truth(&mut truth);
        summary.final_base_position = Some(truth.base_position);
        summary.final_sole_positions = Some(truth.sole_position);
        summary.fall_time_s = sim.fall_time_ns().map(|t| t as f64 * 1e-9);
        let contacts = sim.body_contacts();
        summary.body_contact_periods = Some(contacts.periods);
        summary.first_body_contact =
            contacts.first.as_ref().map(|(t, link)| BodyContact { time_s: *t as f64 * 1e-9, link: link.clone() });
    }
    while let Some(fault) = plant.take_fault() {
        summary.faults.push(fault);
    }
    if let Err(e) = plant.stop() {
        summary.faults.push(HalFault::StopFailed(e));
    }
    summary.backend_report = plant.report();
    if summary.publish_failures.sensors > 0 {
        summary.faults.push(HalFault::SensorPublishFailed { frames: summary.publish_failures.sensors });
    }
    summary.fell = summary.fall_time_s.is_some();
    finish(options, summary)
}

fn finish(options: &ChildArgs, mut summary: HalSummary) -> Result<HalSummary, HalError> {
    summary.close();
    write_summary(options, &summary)?;
    Ok(summary)
}
