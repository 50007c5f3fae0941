//! The worker process: waits for plan requests, answers each newest one with a preview, at lower
//! priority on the other core. It may allocate and may be slow; the rt-loop never waits for it in
//! real time.

use std::time::{Duration, Instant};

use robot_model::scenario::Scenario;
use rt_support::child_process::{write_summary, ChildError};
use rt_support::{child_process::ChildArgs, rt_setup, signals, LatencyHistogram};
use serde::Serialize;
use shm_types::services::{self, Domain};
use shm_types::wake;
use shm_types::{Header, PlanRequest, Preview};

use crate::command_source::CommandSource;
use crate::commanded_walk::CommandedWalk;
use crate::standing;
use crate::walking_pattern::{PatternStats, WalkingPattern};

/// What the worker plans.
enum Walk {
    /// No plan: the standing pattern.
    Standing,
    /// The scenario's footstep plan.
    Plan(Box<WalkingPattern>),
    /// A walk on command (`[[command]]` or live).
    OnCommand(Box<CommandedWalk>),
}

/// Errors that stop the worker: only those every child shares.
pub type WorkerError = ChildError<std::convert::Infallible>;

/// The worker's summary (`--summary-out`).
#[derive(Debug, Clone, Serialize)]
pub struct WorkerSummary {
    /// The scenario's generator, or `standing` without a plan.
    pub generator: &'static str,
    /// A walk on command: its commands and the footsteps it placed (the rt-loop knows only the
    /// stance); `null` for a walk of a plan.
    pub command: Option<CommandSummary>,
    /// LMPC solves whose terminal constraints had to be softened.
    pub lmpc_fallbacks: u64,
    /// LMPC solves that failed (foot-guided control planned the preview instead).
    pub lmpc_failures: u64,
    /// Foot-guided (and VHIP) samples whose ZMP had to be clamped into the box.
    pub zmp_clamped_samples: u64,
    /// VHIP capture problems solved.
    pub capture_solves: u64,
    /// VHIP capture problems without a solution (foot-guided control at constant height planned
    /// the preview instead).
    pub capture_failures: u64,
    /// Largest residual of the vertical boundedness condition over the capture solutions [m/s].
    pub capture_residual_max: f64,
    /// Walks re-timed to resume from rest after a halt.
    pub resumes: u64,
    /// Previews published.
    pub previews_published: u64,
    /// Previews the loan or the send of which failed (dropped: the rt-loop holds its last one).
    pub preview_publish_failures: u64,
    /// Median time to plan one preview [us].
    pub solve_us_p50: f64,
    /// Longest time to plan one preview [us].
    pub solve_us_max: f64,
}

/// What a walk on command did.
#[derive(Debug, Clone, Serialize)]
pub struct CommandSummary {
    /// Where the commands came from: `script` (the scenario's `[[command]]`) or `live`.
    pub source: &'static str,
    /// Commands received (a live source only).
    pub commands_received: u64,
    /// Commands refused: another ABI, or a velocity that is not a number.
    pub commands_rejected: u64,
    /// Requests a walk restarted mid-walk left unanswered.
    pub requests_unanswered: u64,
    /// Walks started from standing.
    pub walks: u32,
    /// Times the footsteps ahead were placed again.
    pub replans: u64,
    /// Steps planned over the run (begun or ahead; a swing put back at a halt not counted).
    pub steps_planned: u32,
    /// Halts that ended a walk.
    pub halts: u32,
    /// Largest planned step velocity, each axis `[vx, vy, wz]` in absolute value.
    pub velocity_max: [f64; 3],
    /// Moves of a swing's landing to catch a DCM error.
    pub landing_moves: u32,
    /// Largest landing move [m].
    pub landing_move_max_m: f64,
    /// Swings re-timed to catch a DCM error.
    pub swings_retimed: u32,
    /// The largest of those changes of a touchdown's time [s] (negative: sooner).
    pub retime_max_s: f64,
    /// The stance the walk stopped in (its goal), or none while it walks on.
    pub goal: Option<[f64; 3]>,
}

/// Runs the worker until SIGINT/SIGTERM.
pub fn run(options: &ChildArgs) -> Result<u64, WorkerError> {
    signals::install_termination_handler();
    let scenario = Scenario::from_file(&options.scenario)?;
    let robot = scenario.robot_config()?;

    let domain = Domain::new(&options.domain)?;
    let node = domain.node("pattern_worker")?;
    let requests = services::plan_requests(&node)?;
    let request_subscriber = requests.subscriber_builder().create()?;
    let request_event = services::plan_requests_event(&node)?;
    let request_listener = request_event.listener_builder().create()?;
    let previews = services::previews(&node)?;
    let preview_publisher = previews.publisher_builder().create()?;
    let preview_event = services::previews_event(&node)?;
    let preview_notifier = preview_event.notifier_builder().create()?;

    let report = rt_setup::apply(&rt_setup::RtSettings {
        core: Some(robot.rt.worker_core),
        nice: Some(robot.rt.worker_nice),
        ..Default::default()
    });
    report.warn("pattern-worker");

    let params = standing::Params::default();
    let model = robot.load_model()?;
    let mut walk = match scenario.footstep_plan(&robot, &model)? {
        None => Walk::Standing,
        Some(plan) if scenario.on_command() => Walk::OnCommand(Box::new(
            CommandedWalk::new(&plan, &model, &robot, scenario.generator).adjusting_steps(scenario.adjust_steps),
        )),
        Some(plan) => Walk::Plan(Box::new(WalkingPattern::new(&plan, &robot, scenario.generator))),
    };
    // A walk on command's commands: the scenario's script, or the newest `stack teleop` published.
    let mut commands = if scenario.live_commands {
        CommandSource::live(services::walk_commands(&node)?)?
    } else {
        CommandSource::Script(scenario.command.clone())
    };
    // Requests a walk on command restarted mid-walk left unanswered.
    let mut unanswered = 0u64;
    let mut answered = 0u64;
    // Previews the loan or the send of which failed (dropped: the rt-loop holds its last one).
    let mut publish_failures = 0u64;
    let mut solve = LatencyHistogram::new();
    while !signals::termination_requested() {
        let _ = wake::wait(&request_listener, Duration::from_millis(100));
        let mut newest: Option<PlanRequest> = None;
        while let Ok(Some(sample)) = request_subscriber.receive() {
            if sample.header.is_compatible() {
                newest = Some(*sample);
            }
        }
        let Some(request) = newest else { continue };
        commands.poll();
        // A walk on command restarted mid-walk waits for the walk to halt (its preview runs
        // out) before it answers.
        if let Walk::OnCommand(w) = &walk {
            if !w.can_answer(&request) {
                unanswered += 1;
                continue;
            }
        }
        let command = commands.at(request.cycle);
        // The preview is planned straight into the loaned shared-memory sample (no copy).
        let published = services::publish_in_place(&preview_publisher, |preview: &mut Preview| {
            preview.header = Header::new();
            let start = Instant::now();
            match &mut walk {
                Walk::Standing => standing::plan_once(&params, &request, preview),
                Walk::Plan(w) => w.plan_once(&request, preview),
                Walk::OnCommand(w) => w.plan_once(&request, command, preview),
            }
            solve.record(start.elapsed().as_nanos() as u64);
            preview.header.seq = answered + 1;
            preview.header.stamp_ns = request.header.stamp_ns;
            preview.header.publish_mono_ns = rt_support::clock::monotonic_ns();
        });
        if published {
            answered += 1;
        } else {
            publish_failures += 1;
        }
        let _ = preview_notifier.notify();
    }
    let stats = match &walk {
        Walk::Standing => PatternStats::default(),
        Walk::Plan(w) => w.stats(),
        Walk::OnCommand(w) => w.pattern_stats(),
    };
    let command = match &walk {
        Walk::OnCommand(w) => {
            let (c, source) = (w.stats(), commands.stats());
            Some(CommandSummary {
                source: commands.name(),
                commands_received: source.received,
                commands_rejected: source.rejected,
                requests_unanswered: unanswered,
                walks: c.walks,
                replans: c.replans,
                steps_planned: c.steps_planned,
                halts: c.halts,
                velocity_max: c.velocity_max,
                landing_moves: c.landing_moves,
                landing_move_max_m: c.landing_move_max,
                swings_retimed: c.swings_retimed,
                retime_max_s: c.retime_max,
                goal: w.goal().map(|g| [g.x, g.y, g.z]),
            })
        }
        _ => None,
    };
    let summary = WorkerSummary {
        generator: if matches!(walk, Walk::Standing) { "standing" } else { scenario.generator_name() },
        command,
        lmpc_fallbacks: stats.lmpc_fallbacks,
        lmpc_failures: stats.lmpc_failures,
        zmp_clamped_samples: stats.zmp_clamped,
        capture_solves: stats.capture_solves,
        capture_failures: stats.capture_failures,
        capture_residual_max: stats.capture_residual_max,
        resumes: stats.resumes,
        previews_published: answered,
        preview_publish_failures: publish_failures,
        solve_us_p50: solve.quantile(0.5) as f64 / 1000.0,
        solve_us_max: solve.max() as f64 / 1000.0,
    };
    write_summary(options, &summary)?;
    Ok(answered)
}
