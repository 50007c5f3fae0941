//! `stack run`: validate the scenario, clean stale shared memory, start the HAL, the rt-loop and
//! the pattern worker as child processes, supervise them, stop them, and write the summary.
//!
//! * Nothing starts unless the scenario and the robot configuration are valid.
//! * Each child runs in its own process group, so a Ctrl-C at the terminal reaches the supervisor
//!   only, which then stops every child through SIGTERM (each writes its summary and releases its
//!   shared memory), and SIGKILL after a grace period.
//! * A dead worker is restarted (the rt-loop keeps standing meanwhile) and named in `faults`.
//! * A dead rt-loop is named in `faults`; the HAL holds the last safe posture (its safety
//!   filter's stale-command rule) until the end of the run (real time) or for
//!   [`RT_LOOP_DEATH_HOLD`] (lockstep, where simulated time waits for commands), then the run
//!   stops. The rt-loop is not restarted: resuming control of a robot mid-motion is the
//!   operator's decision.
//! * A dead HAL stops the run (there is no robot to control), named in `faults`.
//! * `rogue_publisher_at`: the supervisor tries to attach a second command publisher, and
//!   reports whether it was refused (it must be: `max_publishers = 1`).
//! * Faults of the scenario's `[faults]` section that kill a process are injected here, on the
//!   simulated time the HAL reports.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::prelude::{ipc, PortFactory};
use robot_model::scenario::{Mode, Scenario};
use robot_model::ConfigError;
use rt_support::child_process::RUN_DIR_PREFIX;
use rt_support::fs::OwnedDir;
use rt_support::signals;
use serde_json::Value;
use shm_types::services::{self, Domain};
use shm_types::HalStatus;

use crate::summary::{self, SupervisorReport};

/// Grace period between SIGTERM and SIGKILL when stopping a child.
const STOP_GRACE: Duration = Duration::from_secs(5);
/// Most worker restarts in one run.
const MAX_WORKER_RESTARTS: u32 = 5;
/// Supervision period.
const POLL: Duration = Duration::from_millis(5);
/// Wall time a lockstep run goes on after the rt-loop died (the HAL holding), before it stops.
pub const RT_LOOP_DEATH_HOLD: Duration = Duration::from_secs(3);

/// Errors that stop `stack run` before or while starting the robot.
#[derive(Debug)]
pub enum RunError {
    /// Invalid input: nothing was started.
    Invalid(ConfigError),
    /// Another stack is running in the domain.
    DomainInUse(String, usize),
    /// A child binary is missing.
    MissingBinary(PathBuf),
    /// Shared memory (the domain, the node or a service) could not be opened.
    Service(services::ServiceError),
    /// A port could not be created (iceoryx2's own error).
    Port(services::PortError),
    /// Spawning, a file or the summary failed.
    Io(String),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Invalid(e) => write!(f, "{e}"),
            Self::DomainInUse(d, n) => {
                write!(f, "another stack is running in domain {d:?} ({n} live nodes); stop it or pass --domain")
            }
            Self::MissingBinary(p) => {
                write!(f, "{} not found: build the workspace first (cargo build --release)", p.display())
            }
            Self::Service(e) => write!(f, "{e}"),
            Self::Port(e) => write!(f, "{e}"),
            Self::Io(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for RunError {}

impl From<ConfigError> for RunError {
    fn from(e: ConfigError) -> Self {
        Self::Invalid(e)
    }
}

impl From<services::ServiceError> for RunError {
    fn from(e: services::ServiceError) -> Self {
        Self::Service(e)
    }
}

fn port_error(e: impl Into<services::PortError>) -> RunError {
    RunError::Port(e.into())
}

/// Options of `stack run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Where to write the summary JSON.
    pub summary: Option<PathBuf>,
    /// iceoryx2 domain; `None`: [`services::DEFAULT_DOMAIN`].
    pub domain: Option<String>,
    /// Directory of the child binaries; `None`: beside the `stack` executable.
    pub bin_dir: Option<PathBuf>,
    /// MCAP file to log every stream to.
    pub log: Option<PathBuf>,
    /// Serve the streams live over the Foxglove WebSocket protocol at this `HOST:PORT`
    /// (crate::live), from the logger.
    pub live: Option<String>,
    /// Leave the HAL free to run on any core in lockstep. By default a lockstep HAL runs on the
    /// rt-loop's core (docs/running.md, "Cores"): the two take turns, so the frame and the
    /// command wake their reader on the same core, and the core does not idle between them.
    /// Runs side by side (`stack sweep --jobs 2`, the tests) share the cores instead, or every
    /// run's HAL would crowd onto the one core.
    pub share_cores: bool,
}

/// Outcome of a run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The summary (docs/design.md §9).
    pub summary: Value,
    /// Whether every process ended as it should (no unexpected death, no timeout, no signal).
    pub clean: bool,
}

impl RunOutcome {
    /// The summary's faults joined by "; ", or a line saying that a process did not end as it
    /// should when there are none (what a run that is not clean reports).
    pub fn faults_text(&self) -> String {
        let faults: Vec<&str> =
            self.summary["faults"].as_array().into_iter().flatten().filter_map(Value::as_str).collect();
        if faults.is_empty() {
            "a process did not end as it should".to_string()
        } else {
            faults.join("; ")
        }
    }
}

/// Validates a scenario and everything it refers to, without starting anything.
pub fn validate(path: &Path) -> Result<Scenario, ConfigError> {
    validate_with_warnings(path).map(|(scenario, _)| scenario)
}

/// [`validate`], with the warnings of reading the scenario's plan (a lipm_walking_controller file's
/// sole size ignored, a generated plan's defaults).
pub fn validate_with_warnings(path: &Path) -> Result<(Scenario, Vec<String>), ConfigError> {
    let scenario = Scenario::from_file(path)?;
    let robot = scenario.robot_config()?;
    let model = robot.load_model().map_err(|e| ConfigError::new(path.display().to_string(), "robot", e.to_string()))?;
    // The plan first (format, reach, stance), so that a plan's errors are its own.
    let warnings = scenario.footstep_plan_with_warnings(&robot, &model)?.map(|(_, w)| w).unwrap_or_default();
    scenario.stabilizer_config(&robot)?;
    scenario.iob_setup(&robot, &model)?;
    for (i, push) in scenario.push.iter().enumerate() {
        if model.link(&push.link).is_none() {
            return Err(ConfigError::new(
                path.display().to_string(),
                format!("push[{i}].link"),
                format!("no link {:?} in the robot model", push.link),
            ));
        }
    }
    Ok((scenario, warnings))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Hal,
    RtLoop,
    Worker,
    Logger,
}

impl Role {
    fn binary(self) -> &'static str {
        match self {
            Self::Hal => "hal-hrp4",
            Self::RtLoop => "rt-loop",
            Self::Worker => "pattern-worker",
            Self::Logger => "logger",
        }
    }
}

struct Proc {
    role: Role,
    child: Option<Child>,
    status: Option<ExitStatus>,
    summary_path: PathBuf,
}

fn describe(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(sig)) => format!("signal {sig}{}", if sig == libc::SIGKILL { " (SIGKILL)" } else { "" }),
        _ => "unknown status".into(),
    }
}

fn send_signal(child: &Child, signal: i32) {
    // SAFETY: plain kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, signal) };
}

struct Launcher {
    bin_dir: PathBuf,
    scenario: PathBuf,
    domain: String,
    run_dir: PathBuf,
    log: Option<PathBuf>,
    live: Option<String>,
    /// The core the HAL is started on (lockstep: the rt-loop's), or `None` to leave it free. The
    /// logger starts there too when it only drains the streams (no log file, no live view):
    /// writing MCAP it would take the HAL's time on that core.
    hal_core: Option<usize>,
}

impl Launcher {
    fn spawn(&self, role: Role, generation: u32) -> Result<Proc, RunError> {
        let summary_path = self.run_dir.join(format!("{}-{generation}.json", role.binary()));
        let mut command = if role == Role::Logger {
            // The logger is this executable's `log` subcommand.
            let exe = std::env::current_exe().map_err(|e| RunError::Io(e.to_string()))?;
            let mut c = Command::new(exe);
            c.arg("log").arg("--scenario").arg(&self.scenario);
            if let Some(log) = &self.log {
                c.arg("--out").arg(log);
            }
            if let Some(live) = &self.live {
                c.arg("--live").arg(live);
            }
            c
        } else {
            let mut c = Command::new(self.bin_dir.join(role.binary()));
            c.arg("--scenario").arg(&self.scenario);
            c
        };
        let binary = role.binary();
        let supervisor = std::process::id() as libc::pid_t;
        let drains_only = self.log.is_none() && self.live.is_none();
        let core = self.hal_core.filter(|_| role == Role::Hal || (role == Role::Logger && drains_only));
        command.arg("--domain").arg(&self.domain).arg("--summary-out").arg(&summary_path).process_group(0);
        // The child learns of this process's death: SIGTERM from the kernel (each role's
        // termination path: the HAL ends, the rt-loop stops commanding, the worker exits, the
        // logger drains and finalizes). A supervisor that died before the request took effect is
        // caught by the parent check.
        // SAFETY: between fork and exec only async-signal-safe calls (prctl, getppid, _exit,
        // sched_setaffinity).
        unsafe {
            command.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() != supervisor {
                    libc::_exit(1);
                }
                if let Some(core) = core {
                    // A core that cannot be had leaves the HAL where it is, as the rt-loop's own
                    // pinning does.
                    let _ = rt_support::rt_setup::pin_to_cpu(core);
                }
                Ok(())
            });
        }
        let child = command.spawn().map_err(|e| RunError::Io(format!("cannot start {binary}: {e}")))?;
        Ok(Proc { role, child: Some(child), status: None, summary_path })
    }
}

fn read_json(path: &Path) -> Option<Value> {
    std::fs::read(path).ok().and_then(|b| serde_json::from_slice(&b).ok())
}

/// The stack's processes of one run: the logger (if any) and the worker, rt-loop and HAL.
struct Children {
    launcher: Launcher,
    procs: Vec<Proc>,
    logger: Option<Proc>,
    worker_generation: u32,
    /// Summaries of the workers that died and were restarted, oldest first.
    worker_summaries: Vec<PathBuf>,
}

/// What the children's exits in one poll call for.
#[derive(Debug, Default)]
struct Exits {
    /// The worker died (to restart after `faults.worker_restart_after`).
    worker_died: bool,
    /// The rt-loop died with an error: the HAL holds the last safe posture.
    rt_loop_died: bool,
    /// The HAL died with an error: the run stops, for this reason.
    stop: Option<String>,
}

impl Children {
    /// Starts the logger first, and connected (its subscribers exist once the HAL-status one
    /// does, `status` counting the supervisor's own), before anything publishes: a subscriber that
    /// connects later would make the rt-loop set up a connection (and allocate) inside its loop.
    /// Then the worker, the rt-loop and the HAL. A child that cannot start stops those started.
    fn start(launcher: Launcher, status: &services::PubSub<HalStatus>) -> Result<Self, RunError> {
        let mut logger: Option<Proc> = None;
        if launcher.log.is_some() || launcher.live.is_some() {
            let p = launcher.spawn(Role::Logger, 0)?;
            let start = Instant::now();
            while status.dynamic_config().number_of_subscribers() < 2 {
                if start.elapsed() > Duration::from_secs(10) {
                    stop_all(&mut [p]);
                    return Err(RunError::Io("the logger did not connect within 10 s".into()));
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            logger = Some(p);
        }
        let mut procs = Vec::new();
        for role in [Role::Worker, Role::RtLoop, Role::Hal] {
            match launcher.spawn(role, 0) {
                Ok(p) => procs.push(p),
                Err(e) => {
                    stop_all(&mut procs);
                    stop_all(logger.as_mut().map(std::slice::from_mut).unwrap_or_default());
                    return Err(e);
                }
            }
        }
        Ok(Self { launcher, procs, logger, worker_generation: 0, worker_summaries: Vec::new() })
    }

    /// Kills `role` with SIGKILL (the `kill_*_at` faults), if it runs.
    fn kill(&self, role: Role, sim_time: f64, report: &mut SupervisorReport) {
        if let Some(child) =
            self.procs.iter().find(|p| p.role == role && p.status.is_none()).and_then(|p| p.child.as_ref())
        {
            send_signal(child, libc::SIGKILL);
            report.faults.push(format!("{} killed with SIGKILL at t={sim_time:.3} s (injected)", role.binary()));
        }
    }

    /// Collects the exits since the last call, with their faults.
    fn poll(&mut self, sim_time: f64, report: &mut SupervisorReport) -> Exits {
        let mut exits = Exits::default();
        for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
            let Some(child) = p.child.as_mut() else { continue };
            let Ok(Some(status)) = child.try_wait() else { continue };
            p.status = Some(status);
            match p.role {
                Role::Worker => {
                    report.faults.push(format!("pattern-worker died ({}) at t={sim_time:.3} s", describe(&status)));
                    exits.worker_died = true;
                }
                Role::RtLoop if !status.success() => {
                    report.faults.push(format!(
                        "rt-loop died ({}) at t={sim_time:.3} s; the HAL holds the last safe posture",
                        describe(&status)
                    ));
                    exits.rt_loop_died = true;
                }
                Role::Hal if !status.success() => {
                    exits.stop = Some(format!(
                        "{} died ({}) at t={sim_time:.3} s; run stopped",
                        p.role.binary(),
                        describe(&status)
                    ));
                }
                _ => {}
            }
        }
        if let Some(p) = self.logger.as_mut().filter(|p| p.status.is_none()) {
            if let Some(Ok(Some(status))) = p.child.as_mut().map(|c| c.try_wait()) {
                p.status = Some(status);
                report.faults.push(format!(
                    "logger died ({}) at t={sim_time:.3} s; the run goes on unlogged",
                    describe(&status)
                ));
            }
        }
        exits
    }

    /// Whether `role` exited successfully.
    fn finished(&self, role: Role) -> bool {
        self.procs.iter().any(|p| p.role == role && p.status.is_some_and(|s| s.success()))
    }

    /// Starts a new worker (at most [`MAX_WORKER_RESTARTS`] times), once the dead one's stale
    /// resources are removed from `domain`, and tells the rt-loop with `restarted`.
    fn restart_worker(
        &mut self,
        domain: &Domain,
        restarted: &iceoryx2::port::notifier::Notifier<iceoryx2::prelude::ipc::Service>,
        sim_time: f64,
        report: &mut SupervisorReport,
    ) {
        if report.worker_restarts >= MAX_WORKER_RESTARTS {
            report.faults.push(format!("pattern-worker not restarted: {MAX_WORKER_RESTARTS} restarts already"));
            return;
        }
        let (removed, _) = domain.remove_stale_resources();
        self.worker_generation += 1;
        if let Some(old) = self.procs.iter().position(|p| p.role == Role::Worker) {
            self.worker_summaries.push(self.procs.remove(old).summary_path);
        }
        match self.launcher.spawn(Role::Worker, self.worker_generation) {
            Ok(p) => {
                self.procs.push(p);
                // The rt-loop (lockstep) holds simulated time until the new worker answers.
                let _ = restarted.notify();
                report.worker_restarts += 1;
                report.faults.push(format!(
                    "pattern-worker restarted at t={sim_time:.3} s (stale resources of {removed} dead node(s) removed)"
                ));
            }
            Err(e) => report.faults.push(format!("pattern-worker could not be restarted: {e}")),
        }
    }

    /// Stops every child (SIGTERM, then SIGKILL after [`STOP_GRACE`]), the logger last: it drains
    /// what the others published, then finalizes the file.
    fn stop(&mut self, report: &mut SupervisorReport) {
        stop_all(&mut self.procs);
        if let Some(p) = self.logger.as_mut() {
            let was_running = p.status.is_none();
            stop_all(std::slice::from_mut(p));
            if was_running && !p.status.is_some_and(|s| s.success()) {
                report.faults.push(format!(
                    "logger did not finish cleanly ({})",
                    p.status.as_ref().map(describe).unwrap_or_else(|| "unknown".into())
                ));
            }
        }
    }

    /// Whether every child but the worker (which may be killed and restarted) exited successfully.
    fn all_succeeded(&self) -> bool {
        self.procs.iter().filter(|p| p.role != Role::Worker).all(|p| p.status.is_none_or(|s| s.success()))
    }

    /// The summaries the children wrote: HAL, rt-loop, worker (the last one that wrote one), logger.
    fn summaries(&self) -> [Option<Value>; 4] {
        let of = |role: Role| self.procs.iter().find(|p| p.role == role).and_then(|p| read_json(&p.summary_path));
        [
            of(Role::Hal),
            of(Role::RtLoop),
            of(Role::Worker).or_else(|| self.worker_summaries.iter().rev().find_map(|p| read_json(p))),
            self.logger.as_ref().and_then(|p| read_json(&p.summary_path)),
        ]
    }
}

/// The scenario's process faults, due at instants of simulated time: kills, the rogue publisher,
/// and the worker's restart after its death.
struct FaultSchedule {
    kills: Vec<(f64, Role)>,
    rogue_at: Option<f64>,
    restart_after: f64,
    restart_worker_at: Option<f64>,
}

impl FaultSchedule {
    fn new(scenario: &Scenario) -> Self {
        let f = &scenario.faults;
        let kills = [(f.kill_worker_at, Role::Worker), (f.kill_hal_at, Role::Hal), (f.kill_rt_loop_at, Role::RtLoop)];
        Self {
            kills: kills.into_iter().filter_map(|(t, r)| t.map(|t| (t, r))).collect(),
            rogue_at: f.rogue_publisher_at,
            restart_after: f.worker_restart_after.unwrap_or(0.0),
            restart_worker_at: None,
        }
    }

    /// Injects the faults due at `sim_time`.
    fn inject(&mut self, sim_time: f64, children: &Children, node: &Node<ipc::Service>, report: &mut SupervisorReport) {
        self.kills.retain(|&(t, role)| {
            let due = sim_time >= t;
            if due {
                children.kill(role, sim_time, report);
            }
            !due
        });
        if self.rogue_at.is_some_and(|t| sim_time >= t) {
            self.rogue_at = None;
            report.faults.push(try_rogue_publisher(node, sim_time));
        }
    }

    /// The worker died at `sim_time`.
    fn worker_died(&mut self, sim_time: f64) {
        self.restart_worker_at = Some(sim_time + self.restart_after);
    }

    /// Whether the dead worker's restart is due at `sim_time` (once).
    fn restart_due(&mut self, sim_time: f64) -> bool {
        self.restart_worker_at.take_if(|t| sim_time >= *t).is_some()
    }
}

/// Runs a scenario end to end.
pub fn run(options: &RunOptions) -> Result<RunOutcome, RunError> {
    let wall_start = Instant::now();
    let (scenario, warnings) = validate_with_warnings(&options.scenario)?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let (mut launcher, resources, stale_nodes_removed) = prepare(options)?;
    let domain = &resources.domain;
    if scenario.mode == Mode::Lockstep && !options.share_cores {
        launcher.hal_core = Some(scenario.robot_config()?.rt.core);
    }
    let mut report = SupervisorReport { domain: launcher.domain.clone(), stale_nodes_removed, ..Default::default() };

    // The supervisor's own ports exist before the children, so that the rt-loop connects to
    // them during its warm-up.
    let node = domain.node("stack")?;
    let telemetry = services::telemetry(&node)?;
    let telemetry_subscriber = telemetry.subscriber_builder().create().map_err(port_error)?;
    let status = services::hal_status(&node)?;
    let status_subscriber = status.subscriber_builder().create().map_err(port_error)?;
    let restarts = services::worker_restarts_event(&node)?;
    let restart_notifier = restarts.notifier_builder().create().map_err(port_error)?;
    let mut children = Children::start(launcher, &status)?;

    let wall_limit = Duration::from_secs_f64(match scenario.mode {
        Mode::Lockstep => 120.0 + scenario.duration * 2.0,
        Mode::Realtime => 30.0 + scenario.duration * 1.5,
    });
    // A progress bar on a terminal, nothing otherwise (indicatif hides itself when stderr is
    // not a terminal).
    let progress = indicatif::ProgressBar::new(scenario.cycles());
    progress.set_style(
        indicatif::ProgressStyle::with_template("[{prefix}] {bar:30} t = {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    progress.set_prefix(scenario.name.clone());
    let (mut sim_time, mut cycles, mut misses) = (0.0f64, 0u64, 0u64);
    let mut faults = FaultSchedule::new(&scenario);
    let mut clean = true;
    let mut rt_loop_died: Option<Instant> = None;

    loop {
        std::thread::sleep(POLL);
        while let Ok(Some(s)) = status_subscriber.receive() {
            sim_time = s.header.stamp_ns as f64 * 1e-9;
        }
        while let Ok(Some(t)) = telemetry_subscriber.receive() {
            cycles = t.cycle + 1;
            misses = t.deadline_misses;
        }
        if signals::termination_requested() {
            let sig = signals::received_signal();
            report
                .faults
                .push(format!("stack: interrupted by signal {sig} at t={sim_time:.3} s; every process stopped"));
            clean = false;
            break;
        }
        if wall_start.elapsed() > wall_limit {
            report.faults.push(format!(
                "stack: the run did not end within {:.0} s of wall time; stopped",
                wall_limit.as_secs_f64()
            ));
            clean = false;
            break;
        }
        faults.inject(sim_time, &children, &node, &mut report);
        let exits = children.poll(sim_time, &mut report);
        if exits.worker_died {
            faults.worker_died(sim_time);
        }
        if exits.rt_loop_died {
            rt_loop_died = Some(Instant::now());
            clean = false;
        }
        if let Some(reason) = exits.stop {
            report.faults.push(reason);
            clean = false;
            break;
        }
        let rt_loop_gone = rt_loop_died.is_some() || children.finished(Role::RtLoop);
        if children.finished(Role::Hal) && rt_loop_gone {
            break;
        }
        if scenario.mode == Mode::Lockstep && rt_loop_died.is_some_and(|t| t.elapsed() > RT_LOOP_DEATH_HOLD) {
            report.faults.push(format!(
                "stack: run stopped {} s after the rt-loop's death (lockstep: time waits for commands)",
                RT_LOOP_DEATH_HOLD.as_secs()
            ));
            break;
        }
        if faults.restart_due(sim_time) {
            children.restart_worker(domain, &restart_notifier, sim_time, &mut report);
        }
        progress.set_position(cycles);
        progress.set_message(format!(
            "{sim_time:.2} / {:.2} s | cycles {cycles} | deadline misses {misses} | faults {}",
            scenario.duration,
            report.faults.len()
        ));
    }
    children.stop(&mut report);
    progress.finish_and_clear();
    drop((telemetry_subscriber, status_subscriber, restart_notifier, telemetry, status, restarts, node));

    let [hal, rt, worker, logger] = children.summaries();
    clean &= children.all_succeeded();
    report.wall_time_s = wall_start.elapsed().as_secs_f64();
    let summary = summary::build(&scenario, &report, &hal, &rt, &worker, &logger);
    drop(resources);
    if let Some(path) = &options.summary {
        let bytes = serde_json::to_vec_pretty(&summary).expect("a JSON value serialises");
        rt_support::fs::write_atomically(path, &bytes).map_err(|e| RunError::Io(format!("{}: {e}", path.display())))?;
    }
    Ok(RunOutcome { summary, clean })
}

/// What a run holds from [`prepare`] on, given back on every way out of [`run`] (its end, and the
/// early returns: a port that cannot be made, a child that cannot start): the domain is released
/// (the nodes killed processes left, then its counter segment), then the run directory (the
/// children's summaries) is removed.
struct RunResources {
    domain: Domain,
    _run_dir: OwnedDir,
}

impl Drop for RunResources {
    fn drop(&mut self) {
        self.domain.release();
    }
}

/// Everything checked and made before any child starts (a refused run leaves nothing behind):
/// the child binaries, the domain (its stale resources removed; refused when a stack runs in it),
/// the log's directory, the live address, and the run directory. Returns the launcher, the
/// resources to give back and the count of stale nodes removed.
fn prepare(options: &RunOptions) -> Result<(Launcher, RunResources, usize), RunError> {
    let scenario_path = std::fs::canonicalize(&options.scenario)
        .map_err(|e| RunError::Io(format!("{}: {e}", options.scenario.display())))?;
    let bin_dir = match &options.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()
            .map_err(|e| RunError::Io(e.to_string()))?
            .parent()
            .unwrap_or(Path::new("."))
            .to_path_buf(),
    };
    for role in [Role::Hal, Role::RtLoop, Role::Worker] {
        let path = bin_dir.join(role.binary());
        if !path.exists() {
            return Err(RunError::MissingBinary(path));
        }
    }
    let domain_name = options.domain.clone().unwrap_or_else(|| services::DEFAULT_DOMAIN.to_string());
    let domain = Domain::new(&domain_name)
        .map_err(|e| RunError::Invalid(ConfigError::new("--domain", "domain", e.to_string())))?;
    let stale = clean_stale(&domain, &domain_name);
    if stale.nodes + stale.run_dirs > 0 {
        eprintln!("stack: {stale}");
    }
    let stale_nodes_removed = stale.nodes;
    // A `stack teleop` may be waiting for the stack (it publishes the walk commands).
    let live = domain.live_node_count_except(&[services::TELEOP_NODE]);
    if live > 0 {
        return Err(RunError::DomainInUse(domain_name, live));
    }
    signals::install_termination_handler();

    // The options are checked before anything is made: a refused run leaves nothing behind.
    let log = match &options.log {
        Some(path) => {
            let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            if !parent.is_dir() {
                return Err(RunError::Invalid(ConfigError::new(
                    path.display().to_string(),
                    "--log",
                    format!("directory {} does not exist", parent.display()),
                )));
            }
            Some(std::env::current_dir().map_err(|e| RunError::Io(e.to_string()))?.join(path))
        }
        None => None,
    };
    if let Some(live) = &options.live {
        crate::live::parse_address(live)
            .map_err(|e| RunError::Invalid(ConfigError::new(options.scenario.display().to_string(), "--live", e)))?;
    }
    // `RUN_DIR_PREFIX<supervisor pid>-<domain>`: what `clean_stale` looks for.
    let run_dir = std::env::temp_dir().join(format!("{RUN_DIR_PREFIX}{}-{domain_name}", std::process::id()));
    let owned_run_dir =
        OwnedDir::create(run_dir.clone()).map_err(|e| RunError::Io(format!("{}: {e}", run_dir.display())))?;
    let launcher = Launcher {
        bin_dir,
        scenario: scenario_path,
        domain: domain_name,
        run_dir,
        log,
        live: options.live.clone(),
        hal_core: None,
    };
    Ok((launcher, RunResources { domain, _run_dir: owned_run_dir }, stale_nodes_removed))
}

/// The `rogue_publisher_at` fault: tries to attach a second publisher to the command service.
fn try_rogue_publisher(node: &Node<ipc::Service>, sim_time: f64) -> String {
    match services::commands(node) {
        Ok(commands) => match commands.publisher_builder().create() {
            Err(e) => format!(
                "rogue command publisher refused at t={sim_time:.3} s ({e}; the command service allows one publisher)"
            ),
            Ok(_) => format!("rogue command publisher ATTACHED at t={sim_time:.3} s: max_publishers not enforced"),
        },
        Err(e) => format!("rogue command publisher: the command service could not be opened at t={sim_time:.3} s: {e}"),
    }
}

/// What [`clean_stale`] removed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StaleResources {
    /// iceoryx2 nodes of dead processes.
    pub nodes: usize,
    /// Nodes whose resources could not be removed.
    pub nodes_failed: usize,
    /// Run directories of dead supervisors.
    pub run_dirs: usize,
}

impl std::fmt::Display for StaleResources {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "removed what dead processes left: {} iceoryx2 node(s), {} run directory(ies)",
            self.nodes, self.run_dirs
        )?;
        if self.nodes_failed > 0 {
            write!(f, "; {} node(s) could not be removed", self.nodes_failed)?;
        }
        Ok(())
    }
}

/// Whether a process `pid` exists.
fn process_alive(pid: libc::pid_t) -> bool {
    // SAFETY: kill(2) with signal 0 only checks for existence and permission.
    unsafe { libc::kill(pid, 0) == 0 || *libc::__errno_location() == libc::EPERM }
}

/// Removes what dead processes left of `domain`: its iceoryx2 nodes and the run directories of
/// supervisors that are gone (after a SIGKILL or a power loss). Live processes are not touched.
pub fn clean_stale(domain: &Domain, name: &str) -> StaleResources {
    let (nodes, nodes_failed) = domain.release();
    let mut run_dirs = 0;
    let suffix = format!("-{name}");
    if let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) {
        for entry in entries.flatten() {
            let file_name = entry.file_name();
            let Some(rest) = file_name.to_str().and_then(|n| n.strip_prefix(RUN_DIR_PREFIX)) else { continue };
            let Some(pid) = rest.strip_suffix(&suffix).and_then(|p| p.parse::<libc::pid_t>().ok()) else { continue };
            if !process_alive(pid) && std::fs::remove_dir_all(entry.path()).is_ok() {
                run_dirs += 1;
            }
        }
    }
    StaleResources { nodes, nodes_failed, run_dirs }
}

/// Stops every running child: SIGTERM, then SIGKILL after [`STOP_GRACE`].
fn stop_all(procs: &mut [Proc]) {
    for p in procs.iter().filter(|p| p.status.is_none()) {
        if let Some(child) = &p.child {
            send_signal(child, libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + STOP_GRACE;
    for p in procs.iter_mut().filter(|p| p.status.is_none()) {
        let Some(child) = p.child.as_mut() else { continue };
        loop {
            match child.try_wait() {
                Ok(Some(status)) => {
                    p.status = Some(status);
                    break;
                }
                Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
                _ => {
                    send_signal(child, libc::SIGKILL);
                    p.status = child.wait().ok();
                    break;
                }
            }
        }
    }
}
