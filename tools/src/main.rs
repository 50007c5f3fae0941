//! `stack`: run scenarios of the HRP-4 stack. See `stack --help`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use serde_json::Value;
use tools::supervisor::{self, RunError, RunOptions};

/// The HRP-4 humanoid control stack.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum LogCmd {
    /// Copy every readable message of a log whose logger died without finalizing it (SIGKILL,
    /// power loss) into a finalized MCAP file.
    Recover {
        /// The damaged MCAP file.
        file: PathBuf,
        /// The repaired file (default: FILE with `.recovered.mcap`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Print what an iob library has and supports (counts, optional functions, substeps, what
    /// `wait_for_iob_signal` returns, the measured period) without switching power or servos on
    /// (docs/robot.md): `stack iob-probe LIBRARY [--periods N] [--json FILE]`, run by
    /// `hal-hrp4 iob-probe` (its `--help` lists the options).
    #[command(disable_help_flag = true)]
    IobProbe {
        /// The arguments of `hal-hrp4 iob-probe`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Average the robot's IMU (and with `--force-sensors` its ankle force sensors, feet free)
    /// standing still before servo-on, and write the offsets a scenario's `[iob] calibration`
    /// names; refused when the robot moves (docs/robot.md): `stack calibrate SCENARIO --out FILE
    /// [--duration S] [--force-sensors]`, run by `hal-hrp4 iob-calibrate`.
    #[command(disable_help_flag = true)]
    Calibrate {
        /// The arguments of `hal-hrp4 iob-calibrate`.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<std::ffi::OsString>,
    },
    /// Remove what dead processes left of a domain (iceoryx2 nodes, run directories); `stack
    /// run` does the same at start. Exit 1 if live nodes remain (a stack is running).
    Clean {
        /// iceoryx2 domain.
        #[arg(long, default_value = shm_types::services::DEFAULT_DOMAIN)]
        domain: String,
    },
    /// Start the HAL, the rt-loop and the pattern worker on a scenario, supervise them, and write
    /// the summary.
    Run {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Write the summary JSON here.
        #[arg(long)]
        summary: Option<PathBuf>,
        /// Log every stream to this MCAP file (Foxglove-readable: the JSON streams and the 3D
        /// view's channels).
        #[arg(long)]
        log: Option<PathBuf>,
        /// Serve the same streams live over the Foxglove WebSocket protocol (default address
        /// 127.0.0.1:8765); open it in Foxglove as a Foxglove WebSocket connection.
        #[arg(long, num_args = 0..=1, default_missing_value = tools::live::DEFAULT_ADDRESS, value_name = "HOST:PORT")]
        live: Option<String>,
        /// iceoryx2 domain (resource prefix) of this stack; default "hrp4".
        #[arg(long)]
        domain: Option<String>,
        /// Leave the lockstep HAL free to run on any core (by default it runs on the rt-loop's);
        /// for runs side by side, as `stack sweep --jobs 2` starts them.
        #[arg(long)]
        share_cores: bool,
    },
    /// Drive a walk on command (a scenario with `live_commands = true` run in the same domain):
    /// keys on a terminal (w/s forward-back, a/d left-right, q/e turn, x in place, space stop,
    /// Esc quit) and a gamepad when one is connected (left stick walks, right stick turns, South
    /// stop, East in place, Start quit), else one `VX VY WZ` or `stop` per line of input
    /// (docs/walking.md).
    Teleop {
        /// iceoryx2 domain of the running stack.
        #[arg(long, default_value = shm_types::services::DEFAULT_DOMAIN)]
        domain: String,
        /// Robot configuration whose `[walk_command]` limits hold the velocities (default: the
        /// shipped HRP-4C one).
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// Check a scenario and everything it refers to, without starting anything.
    Validate {
        /// Scenario file (TOML).
        scenario: PathBuf,
    },
    /// Footstep plans.
    Plan {
        #[command(subcommand)]
        command: PlanCmd,
    },
    /// The latency-jitter bench: a bare SCHED_FIFO clock_nanosleep loop and the rt-loop in real
    /// time, alternately on the same pinned core (and cyclictest where installed).
    Bench {
        /// Cycles of each measurement, in all rounds.
        #[arg(long, default_value_t = 2000)]
        cycles: u32,
        /// Rounds of alternation.
        #[arg(long, default_value_t = 4)]
        rounds: u32,
        /// Write the report (JSON) here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the latency histogram figure (PNG and SVG) into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The largest push a scenario survives, by bisection on the impulse, or every impulse at a
    /// step with --scan (each trial a full stack run of the scenario with one more push).
    PushLimit {
        /// Base scenario (TOML).
        scenario: PathBuf,
        /// Direction of the push (world frame).
        #[arg(long, value_enum, default_value = "forward")]
        direction: tools::push_search::Direction,
        /// Impulse assumed survived [N s].
        #[arg(long, default_value_t = 0.0)]
        low: f64,
        /// Impulse assumed to topple the robot [N s].
        #[arg(long, default_value_t = 40.0)]
        high: f64,
        /// Width of the final bracket [N s] (the bisection's; refused with --scan).
        #[arg(long, default_value_t = 0.5)]
        resolution: f64,
        /// Instead of the bisection, run every impulse from --low + STEP to --high at this step
        /// [N s], and report the largest up to which all held and the ones that fell.
        #[arg(long, value_name = "STEP", conflicts_with = "resolution")]
        scan: Option<f64>,
        /// Time of the push [s].
        #[arg(long, default_value_t = 1.0)]
        at: f64,
        /// Duration of the push [s].
        #[arg(long, default_value_t = 0.1)]
        push_duration: f64,
        /// Link pushed.
        #[arg(long, default_value = "BODY")]
        link: String,
        /// Write the report (JSON) here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Run a scenario over the product of a grid's axes (every run a full stack run in its own
    /// domain, `--jobs` at once), and write every run's summary, a JSON, CSV and markdown table
    /// and the success map (SVG) into `--out` (docs/robustness.md).
    #[command(args_conflicts_with_subcommands = true)]
    Sweep {
        #[command(subcommand)]
        command: Option<SweepCmd>,
        /// Base scenario (TOML); may be left out when the grid has a `scenario` axis.
        base: Option<PathBuf>,
        /// Grid file (TOML): the axes and blocks of the sweep.
        #[arg(long)]
        grid: Option<PathBuf>,
        /// Runs at once.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Output directory.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write one command per run into this file instead of running them (for GNU parallel
        /// or a job array), then gather with `stack sweep merge`.
        #[arg(long)]
        emit_jobs: Option<PathBuf>,
        /// Exit with status 3 unless every run reaches its goal (1 when a run made no summary).
        #[arg(long)]
        strict: bool,
    },
    /// Closed-loop poles of the balance laws: LIP tracking with gains (kp, kv), or the VHIP
    /// pole-placement law for a given k.
    Poles {
        #[command(subcommand)]
        system: PolesCmd,
    },
    /// The pendulum-level VHIP push test: 3D DCM (VRP) against 4D DCM pole placement on a 38 kg
    /// pendulum pushed sideways (0.08, 0.12 and 0.18 m/s each from rest, the reference example's
    /// sequence of them, or the largest push each law recovers); figures with --out.
    VhipPush {
        /// single: each push from rest; protocol: 0.08, 0.12, 0.18 m/s in sequence without reset;
        /// bisect: the largest push from rest each law recovers.
        #[arg(long, value_enum, default_value = "single")]
        mode: tools::vhip_push::Mode,
        /// Pole-placement gain k (both laws); default the robot configuration's.
        #[arg(long)]
        k: Option<f64>,
        /// Write the figures (PNG and SVG) into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Render the figures of a log (PNG and SVG): ZMP and DCM, top view, foot forces, CoM height,
    /// compute-time histogram, deadline misses.
    Plot {
        /// MCAP file written by `stack run --log`.
        log: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Robot configuration of the run (for the sole rectangles); default the shipped HRP-4C.
        #[arg(long)]
        robot: Option<PathBuf>,
    },
    /// Draw an animation of a run from its log alone (GIF, or MP4 when ffmpeg is installed): the
    /// robot from the logged link frames, the stairs and boxes, the planned footsteps, the ZMP and
    /// DCM, the time and the faults; `--still T` writes the frame at T as PNG.
    Render {
        /// MCAP file written by `stack run --log`.
        log: PathBuf,
        /// Output file: `.gif` or `.mp4` (`.png` with `--still`).
        #[arg(long)]
        out: PathBuf,
        /// Frames per second of simulated time.
        #[arg(long, default_value_t = 10.0)]
        fps: f64,
        /// Picture size, WIDTHxHEIGHT pixels.
        #[arg(long, default_value = "640x480", value_parser = parse_size)]
        size: (u32, u32),
        /// Write only the frame at this time [s], as PNG.
        #[arg(long)]
        still: Option<f64>,
    },
    /// Print one stream of a log as JSON lines (one message per line, in log order), for
    /// scripts and spreadsheets.
    Export {
        /// MCAP file written by `stack run --log`.
        log: PathBuf,
        /// Topic (`telemetry`, `sensors`, `commands`, ...); without it, the topics and their
        /// message counts.
        #[arg(long)]
        topic: Option<String>,
    },
    /// The logger process (started by `stack run --log`): write the domain's streams to MCAP
    /// until SIGINT/SIGTERM. `stack log recover FILE` repairs a log whose logger was killed.
    #[command(args_conflicts_with_subcommands = true)]
    Log {
        #[command(subcommand)]
        action: Option<LogCmd>,
        /// MCAP file to write (required unless --live).
        #[arg(long, required_unless_present = "live")]
        out: Option<PathBuf>,
        /// Serve the streams over the Foxglove WebSocket protocol at HOST:PORT.
        #[arg(long)]
        live: Option<String>,
        /// iceoryx2 domain.
        #[arg(long, default_value = shm_types::services::DEFAULT_DOMAIN)]
        domain: String,
        /// Where to write the logger's report.
        #[arg(long)]
        summary_out: Option<PathBuf>,
        /// The run's scenario (recorded as the log's `run` metadata).
        #[arg(long)]
        scenario: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum PlanCmd {
    /// Write a plan (a lipm_walking_controller YAML plan `FILE.yaml#robot/name`, a generated
    /// plan, or any plan file) as this project's TOML, every contact listed, after checking it.
    Convert {
        /// The plan: `FILE.yaml#robot/name` or a TOML plan file.
        plan: PathBuf,
        /// Write the TOML here (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Robot configuration (default: the HRP-4C configuration shipped with the stack).
        #[arg(long)]
        robot: Option<PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum SweepCmd {
    /// Build the reports of sweep directories whose runs were made elsewhere (`--emit-jobs`).
    Merge {
        /// Sweep directories (each with its `sweep.json` and `runs/`).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Write the reports here (default: the first directory).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Exit with status 3 unless every run reaches its goal.
        #[arg(long)]
        strict: bool,
    },
}

/// Prints a sweep's totals; the exit status: 1 when a run made no summary, else 3 when `strict`
/// and a run missed its goal.
fn sweep_done(totals: &Value, out: &std::path::Path, strict: bool) -> ExitCode {
    println!(
        "sweep: {} runs: {} reached the goal, {} missed it standing, {} fell, {} failed to run; reports in {}",
        show(&totals["runs"]),
        show(&totals["goal"]),
        show(&totals["missed"]),
        show(&totals["fell"]),
        show(&totals["error"]),
        out.display()
    );
    if totals["error"] != 0 {
        eprintln!("error: sweep: some runs made no summary (their runs/ID.log say why)");
        ExitCode::FAILURE
    } else if strict && totals["goal"] != totals["runs"] {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    }
}

#[derive(Debug, Subcommand)]
enum PolesCmd {
    /// LIP tracking x = [c, cdot], u = z = kp c + kv cdot.
    Lip {
        /// Position gain (dimensionless).
        #[arg(long, default_value_t = 3.0)]
        kp: f64,
        /// Velocity gain [s]; default kp / omega (the best linear feedback).
        #[arg(long)]
        kv: Option<f64>,
        /// CoM height [m].
        #[arg(long, default_value_t = 0.8)]
        height: f64,
    },
    /// VHIP pole placement linearized at a standing reference.
    Vhip {
        /// Pole-placement gain k (> 1).
        #[arg(long, default_value_t = 2.4)]
        k: f64,
        /// CoM height [m].
        #[arg(long, default_value_t = 0.8)]
        height: f64,
    },
}

fn show(v: &Value) -> String {
    match v {
        Value::Null => "n/a".into(),
        Value::Number(n) => n.to_string(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// `stack plan convert`: exit 2 on a bad plan (file and key named), 1 when the output cannot be
/// written.
fn convert_plan(plan: &std::path::Path, out: Option<&std::path::Path>, robot: Option<&std::path::Path>) -> ExitCode {
    let config = match robot {
        Some(path) => robot_model::RobotConfig::from_file(path),
        None => robot_model::RobotConfig::hrp4c_defaults(),
    };
    let loaded = config.and_then(|config| {
        let model = config
            .load_model()
            .map_err(|e| robot_model::ConfigError::new(config.source.display().to_string(), "model", e.to_string()))?;
        robot_model::footstep_plan::Plan::load(plan, &model, &config)
    });
    let (plan_value, warnings) = match loaded {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let text = match plan_value.to_toml() {
        Ok(t) => format!(
            "# Converted by `stack plan convert {}`: {} steps, goal {:?}.\n{t}",
            plan.display(),
            plan_value.steps().len(),
            <[f64; 3]>::from(plan_value.goal())
        ),
        Err(e) => {
            eprintln!("error: cannot write the plan as TOML: {e}");
            return ExitCode::FAILURE;
        }
    };
    match out {
        None => {
            print!("{text}");
            ExitCode::SUCCESS
        }
        Some(path) => match std::fs::write(path, text) {
            Ok(()) => {
                eprintln!("{}: {} contacts written", path.display(), plan_value.contacts.len());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {}: {e}", path.display());
                ExitCode::FAILURE
            }
        },
    }
}

/// For the commands whose output is data on stdout (`export`, `plan convert`): a reader that
/// closes the pipe early (`| head`) ends the command quietly, as Unix tools do, instead of a panic
/// in `println!` (Rust ignores SIGPIPE by default).
fn exit_quietly_on_closed_stdout() {
    // SAFETY: restoring the default disposition of one signal, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(cli.command, Cmd::Export { .. } | Cmd::Plan { .. }) {
        exit_quietly_on_closed_stdout();
    }
    match cli.command {
        Cmd::Plan { command: PlanCmd::Convert { plan, out, robot } } => {
            convert_plan(&plan, out.as_deref(), robot.as_deref())
        }
        Cmd::Validate { scenario } => match supervisor::validate_with_warnings(&scenario) {
            Ok((s, warnings)) => {
                for w in &warnings {
                    eprintln!("warning: {w}");
                }
                println!("{}: valid ({} s, {}, {} cycles)", scenario.display(), s.duration, s.mode_name(), s.cycles());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(2)
            }
        },
        Cmd::Bench { cycles, rounds, json, out } => {
            let options = tools::bench::BenchOptions {
                cycles,
                rounds,
                json,
                out,
                bin_dir: std::env::var_os("HRP4_STACK_BIN_DIR").map(PathBuf::from),
            };
            match tools::bench::run(&options) {
                Ok(report) => {
                    println!("{}", serde_json::to_string_pretty(&report).expect("a JSON value serialises"));
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: bench: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Sweep { command: Some(SweepCmd::Merge { dirs, out, strict }), .. } => {
            let out = out.unwrap_or_else(|| dirs[0].clone());
            match tools::sweep::report(&dirs, &out) {
                Ok(totals) => sweep_done(&totals, &out, strict),
                Err(e) => {
                    eprintln!("error: sweep merge: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Cmd::Sweep { command: None, base, grid, jobs, out, emit_jobs, strict } => {
            let (Some(grid), Some(out)) = (grid, out) else {
                eprintln!("error: sweep: --grid GRID.toml and --out DIR are needed");
                return ExitCode::from(2);
            };
            let options =
                tools::sweep::SweepOptions { base, grid, jobs, out: out.clone(), emit_jobs: emit_jobs.clone() };
            match tools::sweep::run(&options) {
                Ok(totals) if emit_jobs.is_some() => {
                    println!("{totals}");
                    ExitCode::SUCCESS
                }
                Ok(totals) => sweep_done(&totals, &out, strict),
                Err(e @ tools::sweep::SweepError::Config(_)) => {
                    eprintln!("error: sweep: {e}");
                    ExitCode::from(2)
                }
                Err(e) => {
                    eprintln!("error: sweep: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::PushLimit { scenario, direction, low, high, resolution, scan, at, push_duration, link, json } => {
            let options = tools::push_search::PushSearchOptions {
                scenario,
                direction,
                low,
                high,
                resolution,
                scan,
                at,
                duration: push_duration,
                link,
                bin_dir: std::env::var_os("HRP4_STACK_BIN_DIR").map(PathBuf::from),
            };
            match tools::push_search::run(&options) {
                Ok(report) => {
                    let text = serde_json::to_string_pretty(&report).expect("a JSON value serialises");
                    if let Some(path) = json {
                        if let Err(e) = rt_support::fs::write_atomically(&path, text.as_bytes()) {
                            eprintln!("error: push-limit: {}: {e}", path.display());
                            return ExitCode::FAILURE;
                        }
                    }
                    println!("{text}");
                    ExitCode::SUCCESS
                }
                Err(e @ tools::push_search::PushSearchError::Invalid(_)) => {
                    eprintln!("error: push-limit: {e}");
                    ExitCode::from(2)
                }
                Err(e) => {
                    eprintln!("error: push-limit: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Poles { system } => {
            let report = match system {
                PolesCmd::Lip { kp, kv, height } => {
                    if !(height > 0.05 && height < 5.0 && kp.is_finite() && kv.is_none_or(f64::is_finite)) {
                        eprintln!("error: poles lip: --height must be in (0.05, 5) m and the gains finite");
                        return ExitCode::from(2);
                    }
                    tools::poles::lip(kp, kv, height)
                }
                PolesCmd::Vhip { k, height } => {
                    if !(k > 1.0 && k < 20.0 && height > 0.05 && height < 5.0) {
                        eprintln!("error: poles vhip: --k must be in (1, 20) and --height in (0.05, 5) m");
                        return ExitCode::from(2);
                    }
                    let params = rt_loop::vhip_stabilizer::Params { k, ..Default::default() };
                    tools::poles::vhip(&params, height)
                }
            };
            println!("{}", serde_json::to_string_pretty(&report).expect("a JSON value serialises"));
            ExitCode::SUCCESS
        }
        Cmd::VhipPush { mode, k, out } => {
            let mut params = robot_model::RobotConfig::hrp4c_defaults().map(|c| c.stabilizer.vhip).unwrap_or_default();
            if let Some(k) = k {
                if !(k > 1.0 && k < 20.0) {
                    eprintln!("error: vhip-push: --k must be in (1, 20)");
                    return ExitCode::from(2);
                }
                params.k = k;
            }
            match tools::vhip_push::run(&tools::vhip_push::pendulum_params(&params), mode, out.as_deref()) {
                Ok((report, files)) => {
                    println!("{}", serde_json::to_string_pretty(&report).expect("a JSON value serialises"));
                    for f in files {
                        eprintln!("{}", f.display());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: vhip-push: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Export { log, topic } => match tools::logger::read_json_messages(&log) {
            Ok(messages) => match topic {
                None => {
                    for (topic, list) in &messages {
                        println!("{topic}: {} messages", list.len());
                    }
                    ExitCode::SUCCESS
                }
                // The help spells topics without the MCAP channel's leading slash; both work.
                Some(topic) => match messages.get(&topic).or_else(|| messages.get(&format!("/{topic}"))) {
                    Some(list) => {
                        use std::io::Write;
                        let mut out = std::io::BufWriter::new(std::io::stdout().lock());
                        for m in list {
                            if writeln!(out, "{m}").is_err() {
                                return ExitCode::FAILURE;
                            }
                        }
                        ExitCode::SUCCESS
                    }
                    None => {
                        let known = messages.keys().cloned().collect::<Vec<_>>().join(", ");
                        eprintln!("error: {}: no topic {topic:?} (topics: {known})", log.display());
                        ExitCode::FAILURE
                    }
                },
            },
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Cmd::Render { log, out, fps, size, still } => {
            match tools::render::render(&log, &out, &tools::render::RenderOptions { fps, size, still }) {
                Ok(r) => {
                    println!("{}: {} frames ({} robot)", r.file.display(), r.frames, r.source);
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: render: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Plot { log, out, robot } => {
            let config = match robot {
                Some(path) => robot_model::RobotConfig::from_file(&path),
                None => robot_model::RobotConfig::hrp4c_defaults(),
            };
            let result = config.map_err(|e| e.to_string()).and_then(|c| tools::plot::plot(&log, &out, &c));
            match result {
                Ok(files) => {
                    for f in files {
                        println!("{}", f.display());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: plot: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Log { action: Some(LogCmd::Recover { file, out }), .. } => {
            let out = out.unwrap_or_else(|| file.with_extension("recovered.mcap"));
            match tools::logger::recover(&file, &out) {
                Ok(r) => {
                    println!("{}: {} messages", out.display(), r.messages);
                    if let Some(why) = r.stopped_at {
                        println!("the rest of {} is unreadable: {why}", file.display());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: log recover: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::IobProbe { args } => run_hal_command("iob-probe", &args),
        Cmd::Calibrate { args } => run_hal_command("iob-calibrate", &args),
        Cmd::Teleop { domain, robot } => {
            let config = match robot {
                Some(path) => robot_model::RobotConfig::from_file(&path),
                None => robot_model::RobotConfig::hrp4c_defaults(),
            };
            let limits = match config {
                Ok(c) => c.walk_command,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            match tools::teleop::run(&domain, &limits) {
                Ok(report) => {
                    eprintln!("stack teleop: {} commands sent, {} lines refused", report.sent, report.refused);
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Clean { domain } => match shm_types::services::Domain::new(&domain) {
            Ok(d) => {
                let stale = tools::supervisor::clean_stale(&d, &domain);
                println!("stack clean: domain {domain:?}: {stale}");
                let live = d.live_node_count();
                if live > 0 {
                    println!("stack clean: {live} live node(s) remain: a stack is running in {domain:?}");
                    return ExitCode::FAILURE;
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: clean: --domain: {e}");
                ExitCode::from(2)
            }
        },
        Cmd::Log { action: None, out, live, domain, summary_out, scenario } => {
            let started_under = rt_support::child_process::parent();
            let options = tools::logger::LoggerOptions { domain, out, live, summary_out, scenario };
            let code = match tools::logger::run(&options) {
                Ok(_) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: logger: {e}");
                    ExitCode::FAILURE
                }
            };
            rt_support::child_process::leave_orphaned_run(
                started_under,
                options.summary_out.as_deref(),
                &options.domain,
                shm_types::services::release_domain,
            );
            code
        }
        Cmd::Run { scenario, summary, log, live, domain, share_cores } => {
            let options = RunOptions {
                scenario,
                summary,
                domain,
                bin_dir: std::env::var_os("HRP4_STACK_BIN_DIR").map(PathBuf::from),
                log,
                live,
                share_cores,
            };
            match supervisor::run(&options) {
                Ok(outcome) => {
                    let s = &outcome.summary;
                    let faults = s["faults"].as_array().map(|f| f.len()).unwrap_or(0);
                    println!(
                        "{}: {} cycles, {} s simulated in {:.2} s wall, deadline misses {}, heap allocations in loop {}, compute p99 {} us, fell {}, faults {}",
                        show(&s["scenario"]),
                        show(&s["cycles"]),
                        s["sim_time_s"].as_f64().map_or("n/a".into(), |t| format!("{t:.2}")),
                        s["wall_time_s"].as_f64().unwrap_or(0.0),
                        show(&s["deadline_misses"]),
                        show(&s["heap_allocations_in_loop"]),
                        show(&s["cycle_compute_us"]["p99"]),
                        show(&s["fell"]),
                        faults
                    );
                    for f in s["faults"].as_array().into_iter().flatten() {
                        println!("  fault: {}", f.as_str().unwrap_or(""));
                    }
                    if let Some(first) = s["first_body_contact"].as_object() {
                        println!(
                            "  body contact: {} touched the scene at {} s; {} periods with a body contact (counted until a fall)",
                            show(&first["link"]),
                            first["time_s"].as_f64().map_or("n/a".into(), |t| format!("{t:.3}")),
                            show(&s["body_contact_periods"])
                        );
                    }
                    for line in tools::summary::outcome_lines(s, options.log.as_deref()) {
                        println!("  {line}");
                    }
                    if outcome.clean {
                        ExitCode::SUCCESS
                    } else {
                        ExitCode::from(1)
                    }
                }
                Err(e @ (RunError::Invalid(_) | RunError::DomainInUse(..) | RunError::MissingBinary(_))) => {
                    eprintln!("error: {e}; nothing was started");
                    ExitCode::from(2)
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

/// Runs the robot-path command `command` of the HAL binary next to this one (it owns the
/// hardware) with `args`, and passes its exit status on.
fn run_hal_command(command: &str, args: &[std::ffi::OsString]) -> ExitCode {
    let exe = std::env::current_exe().ok().and_then(|e| e.parent().map(|d| d.join("hal-hrp4")));
    let Some(hal) = exe.filter(|p| p.exists()) else {
        eprintln!("error: hal-hrp4 is not next to the stack executable (build the workspace)");
        return ExitCode::FAILURE;
    };
    match std::process::Command::new(&hal).arg(command).args(args).status() {
        Ok(status) if status.success() => ExitCode::SUCCESS,
        Ok(_) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {}: {e}", hal.display());
            ExitCode::FAILURE
        }
    }
}

/// `WIDTHxHEIGHT` in pixels.
fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("{s:?}: expected WIDTHxHEIGHT, e.g. 640x480"))?;
    let n = |v: &str| v.trim().parse::<u32>().map_err(|e| format!("{s:?}: {v:?}: {e}"));
    Ok((n(w)?, n(h)?))
}
