//! End to end: the HAL's `iob` backend, through the code path the robot uses (the library loaded
//! at run time from the scenario's path, its clock driving the HAL), on the workspace's mock iob
//! library (`iob-mock`, a cdylib with the hrpsys iob C ABI over ideal position servos).
//!
//! The mock runs in two modes: the header's conventions (`wait_for_iob_signal` TRUE, `JID_ALL`
//! taken, one substep, an attitude sensor) and the reference library's (hrpsys-base's
//! `lib/io/iob.cpp`: ids checked, `wait_for_iob_signal` 0, 5 substeps, no attitude sensor, sensor
//! offsets); the HAL follows the second by default, the first with `[iob] signal_success = 1`.
//!
//! The joint map is deliberately not the identity: the model's joints in reverse order, with an
//! extra iob joint (id 5) the model does not have. The mock starts at a distinct angle per id,
//! so a wrong mapping in either direction shows in the commands the mock receives.

use std::path::{Path, PathBuf};

use serde_json::Value;
use stack_tests::*;

/// Model joints in the model's order (the HRP-4C description's).
const MODEL_JOINTS: [&str; 30] = [
    "CHEST_P",
    "CHEST_R",
    "CHEST_Y",
    "L_SHOULDER_P",
    "L_SHOULDER_R",
    "L_SHOULDER_Y",
    "L_ELBOW_P",
    "L_WRIST_Y",
    "L_WRIST_R",
    "NECK_Y",
    "NECK_R",
    "NECK_P",
    "R_SHOULDER_P",
    "R_SHOULDER_R",
    "R_SHOULDER_Y",
    "R_ELBOW_P",
    "R_WRIST_Y",
    "R_WRIST_R",
    "L_HIP_Y",
    "L_HIP_R",
    "L_HIP_P",
    "L_KNEE_P",
    "L_ANKLE_P",
    "L_ANKLE_R",
    "R_HIP_Y",
    "R_HIP_R",
    "R_HIP_P",
    "R_KNEE_P",
    "R_ANKLE_P",
    "R_ANKLE_R",
];
/// The iob id the model does not have.
const EXTRA_ID: usize = 5;

fn mock_library() -> PathBuf {
    let lib = bin_dir().join("libiob_mock.so");
    assert!(lib.exists(), "{} missing: cargo build --release --workspace builds it", lib.display());
    lib
}

/// iob id -> model joint name ("" for the extra joint).
fn joint_map() -> Vec<&'static str> {
    let mut map: Vec<&str> = MODEL_JOINTS.iter().rev().copied().collect();
    map.insert(EXTRA_ID, "");
    map
}

/// A distinct initial angle per iob id: the middle of the joint's range plus 2 mrad per id (0.3
/// for the extra joint), except `L_WRIST_Y`, which starts at `beyond_limit` when set.
fn initial_angles(beyond_limit: Option<f64>) -> Vec<f64> {
    let model = model();
    joint_map()
        .iter()
        .enumerate()
        .map(|(id, name)| match (*name, beyond_limit) {
            ("L_WRIST_Y", Some(v)) => v,
            ("", _) => 0.3,
            (name, _) => {
                let j = &model.joints[model.joint(name).unwrap()];
                0.5 * (j.lower + j.upper) + 0.002 * id as f64
            }
        })
        .collect()
}

fn model() -> robot_model::Model {
    robot_model::RobotConfig::hrp4c_defaults().unwrap().load_model().unwrap()
}

struct IobRun {
    output: std::process::Output,
    summary: Value,
    trace: Value,
}

/// Real-time runs share 2 cores here: one at a time, so that they do not stall each other.
#[allow(clippy::disallowed_types)] // test code, not the rt-loop
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The mock's conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Conventions {
    /// iob.h's comments, and the `[iob]` keys for them.
    Header,
    /// hrpsys's reference library, and the HAL's defaults.
    Reference,
}

impl Conventions {
    fn iob_keys(self) -> &'static str {
        match self {
            Self::Header => "signal_success = 1\njid_all = true\n",
            Self::Reference => "",
        }
    }

    /// Suffix of the test's directory and domain.
    fn tag(self) -> &'static str {
        match self {
            Self::Header => "hdr",
            Self::Reference => "ref",
        }
    }

    fn env(self) -> &'static [(&'static str, &'static str)] {
        match self {
            Self::Header => &[],
            Self::Reference => &[("HRP4_IOB_MOCK_CONVENTIONS", "reference")],
        }
    }
}

/// Both conventions, each tagged.
const BOTH: [Conventions; 2] = [Conventions::Header, Conventions::Reference];

/// A 2 s run with `conventions` (the test's name tagged with them).
fn run_on_mock(conventions: Conventions, test: &str, extra: &str, initial: &[f64]) -> IobRun {
    run_in(conventions, &format!("{test}_{}", conventions.tag()), 2.0, extra, "", initial, &[])
}

/// A real-time scenario of `duration` [s] on the mock iob library (the test's joint map), with
/// the scenario keys `extra` and the `[iob]` keys `iob`; written into `dir`.
fn mock_scenario(dir: &Path, test: &str, duration: f64, extra: &str, iob: &str) -> PathBuf {
    let map = joint_map().iter().map(|n| format!("{n:?}")).collect::<Vec<_>>().join(", ");
    // The mock's plant has no dynamics: no stabilizer unless `extra` names one.
    let stabilizer = if extra.contains("stabilizer =") { "" } else { "stabilizer = \"none\"\n" };
    write_scenario(
        dir,
        test,
        &format!(
            "name = \"{test}\"\nduration = {duration:?}\nmode = \"realtime\"\n{stabilizer}hal = \"iob\"\n{extra}\n\
             [iob]\nlibrary = {:?}\njoint_map = [{map}]\n{iob}",
            mock_library().display().to_string()
        ),
    )
}

/// [`run_on_mock`] with more of the mock's environment (`env`), header conventions.
fn run_on_mock_with(test: &str, extra: &str, initial: &[f64], env: &[(&str, &str)]) -> IobRun {
    run_in(Conventions::Header, test, 2.0, extra, "", initial, env)
}

/// `command` set up to load the mock with the test's joint count and `conventions`, and to write
/// its trace to `trace` when given.
fn on_mock<'a>(
    command: &'a mut std::process::Command,
    conventions: Conventions,
    trace: Option<&Path>,
) -> &'a mut std::process::Command {
    command.env("HRP4_IOB_MOCK_JOINTS", joint_map().len().to_string()).envs(conventions.env().iter().copied());
    if let Some(trace) = trace {
        command.env("HRP4_IOB_MOCK_TRACE", trace);
    }
    command
}

/// A run of `duration` [s] on the mock with `conventions`, the scenario keys `extra`, the
/// `[iob]` keys `iob`, and more of the mock's environment `env`.
fn run_in(
    conventions: Conventions,
    test: &str,
    duration: f64,
    extra: &str,
    iob: &str,
    initial: &[f64],
    env: &[(&str, &str)],
) -> IobRun {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir(test);
    let domain = domain(test);
    let scenario = mock_scenario(&dir, test, duration, extra, &format!("{}{iob}", conventions.iob_keys()));
    let trace_path = dir.join("iob_trace.json");
    let initial = initial.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",");
    let output =
        on_mock(&mut stack_command(&scenario, &dir.join("summary.json"), &domain), conventions, Some(&trace_path))
            .env("HRP4_IOB_MOCK_INITIAL", initial)
            .envs(env.iter().copied())
            .output()
            .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).to_string();
    assert!(!stderr.contains("panicked"), "{stderr}");
    let summary = read_summary(&dir.join("summary.json")).unwrap_or_else(|| panic!("no summary: {stderr}"));
    let trace =
        read_trace(&trace_path).unwrap_or_else(|| panic!("the mock wrote no trace (close_iob not called?): {stderr}"));
    assert_no_resources_left(&domain);
    IobRun { output, summary, trace }
}

fn read_trace(path: &Path) -> Option<Value> {
    std::fs::read(path).ok().map(|b| serde_json::from_slice(&b).expect("trace is JSON"))
}

fn calls(trace: &Value) -> Vec<(String, u64)> {
    trace["calls"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c[0].as_str().unwrap().to_string(), c[1].as_u64().unwrap()))
        .collect()
}

fn commands(trace: &Value) -> Vec<f64> {
    trace["command"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
}

#[test]
fn the_iob_backend_runs_the_servo_on_sequence_maps_the_joints_and_holds_the_posture() {
    for conventions in [Conventions::Header, Conventions::Reference] {
        servo_on_and_hold(conventions);
    }
}

fn servo_on_and_hold(conventions: Conventions) {
    let initial = initial_angles(None);
    let test = if conventions == Conventions::Header { "iob_hold" } else { "iob_hold_ref" };
    let run = run_in(conventions, test, 2.0, "", "", &initial, &[]);
    let stderr = String::from_utf8_lossy(&run.output.stderr);
    assert!(run.output.status.success(), "{stderr}");
    let s = &run.summary;
    assert!(faults_beside_host_stalls(s).is_empty(), "{:?}", faults(s));
    let hal = &s["processes"]["hal"];
    assert_eq!(hal["backend"], "iob");
    assert_eq!(hal["frames_sent"].as_u64(), Some(400), "2 s of the mock's 5 ms signal");
    // Most periods applied the answer to the previous frame. Not all: at start-up and around a
    // stall of this VM (the mock's clock keeps running) the HAL holds or applies a late answer,
    // and says so; timing is the bench's business, not this test's.
    assert!(hal["commands_matched"].as_u64().unwrap() >= 200, "{hal}");
    assert_eq!(hal["commands_rejected"].as_u64(), Some(0));
    let rt = &s["processes"]["rt_loop"];
    assert_eq!(rt["rejected_frames"].as_u64(), Some(0), "the mock's noisy readings pass the watchdog: {rt}");
    // Nothing was dropped by a failed shared-memory loan or send (the counters exist and are 0).
    for (p, key) in [(hal, "sensors"), (hal, "ground_truth"), (rt, "commands"), (rt, "telemetry")] {
        assert_eq!(p["publish_failures"][key].as_u64(), Some(0), "{key}: {}", p["publish_failures"]);
    }
    let worker = &s["processes"]["pattern_worker"];
    assert_eq!(worker["preview_publish_failures"].as_u64(), Some(0), "{worker}");

    // The servo-on sequence, in order, each once; then the loop on the library's clock.
    let calls = calls(&run.trace);
    let names: Vec<&str> = calls.iter().map(|(n, _)| n.as_str()).collect();
    let position =
        |name: &str| names.iter().position(|n| *n == name).unwrap_or_else(|| panic!("{name} not called: {names:?}"));
    let sequence = [
        "open_iob",
        "lock_iob",
        "number_of_joints",
        "number_of_force_sensors",
        "set_signal_period",
        "read_actual_angles",
        "write_command_angles",
        "write_power_command",
        "wait_for_iob_signal",
        "write_servo",
    ];
    for pair in sequence.windows(2) {
        assert!(position(pair[0]) < position(pair[1]), "{} before {}: {names:?}", pair[0], pair[1]);
    }
    assert_eq!(names.last(), Some(&"close_iob"), "{names:?}");
    assert!(position("unlock_iob") > position("write_servo"));
    assert_eq!(run.trace["power"], true);
    assert!(run.trace["servo"].as_array().unwrap().iter().all(|s| s == true), "servos left on, holding");
    assert!(run.trace["frames"].as_u64().unwrap() >= 400 + 20, "power-on wait plus the run");
    let features = &s["processes"]["hal"]["iob"]["features"];
    if conventions == Conventions::Reference {
        // Five signals a period, each period ending where the (wrapping) frame counter is a
        // multiple of 5; power and servo joint by joint, each servo after its command was set to
        // its actual angle (the reference library refuses JID_ALL: a call with it fails the run).
        assert_eq!(run.trace["signals"].as_u64(), Some(5 * run.trace["frames"].as_u64().unwrap()));
        assert_eq!(features["substeps"], 5, "{features}");
        assert_eq!(features["attitude_sensor"], false, "{features}");
        let per_joint = |name: &str| calls.iter().filter(|(n, _)| n == name).count();
        assert_eq!(per_joint("write_servo"), initial.len(), "one write_servo per joint: {names:?}");
        assert_eq!(per_joint("write_command_angle"), initial.len());
        let power = calls.iter().find(|(n, _)| n == "write_power_command").unwrap();
        assert_eq!(power.1, initial.len() as u64, "one write_power_command per joint, in a row");
    } else {
        assert_eq!(run.trace["signals"], run.trace["frames"]);
        assert_eq!(features["substeps"], 1, "{features}");
        assert_eq!(features["attitude_sensor"], true, "{features}");
    }

    // Holding the initial posture through both directions of the map: every iob joint's last
    // command is its initial angle, the extra joint included.
    let command = commands(&run.trace);
    assert_eq!(command.len(), initial.len());
    for (id, (c, q0)) in command.iter().zip(&initial).enumerate() {
        assert!((c - q0).abs() < 1e-4, "iob joint {id} ({}) commanded {c}, started at {q0}", joint_map()[id]);
    }
    assert!(run.trace["max_command_step"].as_f64().unwrap() < 1e-3, "no jump at servo-on or after");
}

#[test]
fn on_the_iob_backend_a_joint_beyond_its_limit_is_brought_back_at_the_velocity_limit() {
    // L_WRIST_Y starts 0.1 rad beyond its upper limit: the held posture is clamped to the
    // limit, reached at the joint's velocity limit (no jump).
    let model = model();
    let wrist = &model.joints[model.joint("L_WRIST_Y").unwrap()];
    let (upper, velocity) = (wrist.upper, wrist.velocity);
    let initial = initial_angles(Some(upper + 0.1));
    for conventions in BOTH {
        beyond_the_limit(conventions, &initial, upper, velocity);
    }
}

fn beyond_the_limit(conventions: Conventions, initial: &[f64], upper: f64, velocity: f64) {
    let run = run_on_mock(conventions, "iob_limit", "", initial);
    assert!(run.output.status.success(), "{}", String::from_utf8_lossy(&run.output.stderr));
    let id = joint_map().iter().position(|n| *n == "L_WRIST_Y").unwrap();
    let command = commands(&run.trace);
    assert!((command[id] - upper).abs() < 1e-9, "clamped to the limit {upper}: {}", command[id]);
    let step = run.trace["max_command_step"].as_f64().unwrap();
    assert!(step <= velocity * 0.005 + 1e-9, "steps of at most v_max * T = {}: {step}", velocity * 0.005);
    assert!(run.summary["processes"]["hal"]["commands_limited"].as_u64().unwrap() > 0);
}

#[test]
fn when_the_rt_loop_dies_the_iob_hal_holds_the_last_safe_posture_and_the_stack_reports_it() {
    for conventions in BOTH {
        rt_loop_death(conventions);
    }
}

fn rt_loop_death(conventions: Conventions) {
    let initial = initial_angles(None);
    let run = run_on_mock(conventions, "iob_rt_death", "[faults]\nkill_rt_loop_at = 1.0\n", &initial);
    assert_eq!(run.output.status.code(), Some(1), "a controller death is a failed run");
    let f = faults(&run.summary);
    assert!(f.iter().any(|l| l.starts_with("rt-loop died (signal 9")), "{f:?}");
    assert!(f.iter().any(|l| l.starts_with("hal: no command for 4 periods") && l.contains("holding")), "{f:?}");
    let hal = &run.summary["processes"]["hal"];
    assert_eq!(hal["frames_sent"].as_u64(), Some(400), "the HAL ran on to the end");
    assert!(hal["holding_periods"].as_u64().unwrap() >= 180, "about 1 s held: {hal}");
    // The robot kept the posture: the last commands are the initial angles.
    for (c, q0) in commands(&run.trace).iter().zip(&initial) {
        assert!((c - q0).abs() < 1e-4);
    }
    assert_eq!(calls(&run.trace).last().map(|c| c.0.as_str()), Some("close_iob"));
}

/// The half-sitting posture in iob order (the extra joint at 0.3).
fn half_sitting_angles() -> Vec<f64> {
    let config = robot_model::RobotConfig::hrp4c_defaults().unwrap();
    let model = config.load_model().unwrap();
    let q = config.half_sitting_posture(&model);
    joint_map().iter().map(|name| if name.is_empty() { 0.3 } else { q[model.joint(name).unwrap()] }).collect()
}

#[test]
fn on_the_robot_a_plan_is_refused_when_its_initial_stance_is_not_where_the_robot_stands() {
    // The robot stands in its half-sitting stance (0.137 m wide); the plan starts 0.18 m wide.
    for conventions in BOTH {
        stance_check(conventions);
    }
}

fn stance_check(conventions: Conventions) {
    let plan = repo_root().join("plans/walk_forward_2m_wide.toml");
    let run = run_on_mock(
        conventions,
        "iob_stance",
        &format!("plan = {:?}\n", plan.display().to_string()),
        &half_sitting_angles(),
    );
    assert!(!run.output.status.success());
    let text = format!("{}{:?}", String::from_utf8_lossy(&run.output.stderr), faults(&run.summary));
    assert!(text.contains("does not stand in the plan's initial stance"), "{text}");
    assert!(
        text.contains("plan:") && text.contains("measured:") && text.contains("walk_forward_2m_wide.toml"),
        "{text}"
    );
    // Both stances printed: the plan's feet at y = +-0.09, the measured ones at about +-0.068.
    assert!(text.contains("0.0900") && text.contains("-0.0900") && text.contains("0.068"), "{text}");
    // Nothing was commanded but the held posture.
    for (c, q0) in commands(&run.trace).iter().zip(&half_sitting_angles()) {
        assert!((c - q0).abs() < 1e-4);
    }
    // The same stance as the robot's is accepted: the rt-loop runs to the end.
    let plan = repo_root().join("plans/walk_forward_2m.toml");
    let run = run_on_mock(
        conventions,
        "iob_stance_ok",
        &format!("plan = {:?}\n", plan.display().to_string()),
        &half_sitting_angles(),
    );
    let text = format!("{}{:?}", String::from_utf8_lossy(&run.output.stderr), faults(&run.summary));
    assert!(!text.contains("does not stand"), "{text}");
    assert!(run.summary["cycles"].as_u64().unwrap_or(0) > 0, "{text}");
}

#[test]
fn a_library_without_an_attitude_sensor_runs_on_the_estimated_attitude() {
    // hrpsys's reference library answers read_attitude_sensor with FALSE ("not supported"): the
    // frames carry no orientation and are not faulty (the rt-loop estimates the attitude from the
    // gyro and accelerometer and never reads it); before, the HAL made them NaN and the rt-loop
    // rejected every one.
    let run = run_on_mock_with("iob_no_attitude", "", &half_sitting_angles(), &[("HRP4_IOB_MOCK_NO_ATTITUDE", "1")]);
    let stderr = String::from_utf8_lossy(&run.output.stderr);
    assert!(run.output.status.success(), "{stderr}");
    let rt = &run.summary["processes"]["rt_loop"];
    assert_eq!(rt["rejected_frames"].as_u64(), Some(0), "{rt}");
    assert!(rt.get("safe_mode_at_s").expect("the rt-loop reports it").is_null(), "{rt}");
    assert!(!faults(&run.summary).iter().any(|f| f.contains("safe mode")), "{:?}", faults(&run.summary));
}

#[test]
fn a_library_that_refuses_to_close_is_reported_and_the_run_still_ends_with_its_summary() {
    // The HAL stops its backend at the end of the run (unlock_iob, close_iob, each checked); a
    // close_iob that returns FALSE is a typed error the summary lists as a fault, and the run
    // still writes its summary and leaves nothing behind (run_in checks both).
    let run = run_on_mock_with("iob_close_fails", "", &half_sitting_angles(), &[("HRP4_IOB_MOCK_CLOSE_FAILS", "1")]);
    let faults = faults(&run.summary);
    let closing: Vec<_> = faults.iter().filter(|f| f.starts_with("hal: stopping the backend failed:")).collect();
    assert_eq!(closing.len(), 1, "{faults:?}");
    assert!(closing[0].contains("`close_iob` returned 0 at the end of the run"), "{}", closing[0]);
    let calls = calls(&run.trace);
    let names: Vec<_> = calls.iter().map(|(n, _)| n.as_str()).collect();
    let (unlock, close) = (names.iter().position(|n| *n == "unlock_iob"), names.iter().position(|n| *n == "close_iob"));
    assert!(unlock.is_some() && unlock < close, "unlocked, then closed: {names:?}");
}

#[test]
fn on_the_robot_the_hal_holds_the_posture_after_the_supervisor_dies() {
    // `kill -9` of `stack run` 1 s into a 3 s run on the mock iob: the HAL gets SIGTERM from the
    // kernel like every child, but on the robot it goes on to the end of the run holding the last
    // safe posture (no commands come: the rt-loop has stopped), then closes the library; the
    // others end at once.
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let test = "iob_orphan_hold";
    let dir = temp_dir(test);
    let domain = domain(test);
    let scenario = mock_scenario(&dir, test, 3.0, "", Conventions::Header.iob_keys());
    let trace_path = dir.join("iob_trace.json");
    let mut child = on_mock(
        &mut stack_command(&scenario, &dir.join("summary.json"), &domain),
        Conventions::Header,
        Some(&trace_path),
    )
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::null())
    .spawn()
    .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(1));
    child.kill().unwrap();
    child.wait().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let alive = |name: &str| processes_of(&domain).iter().any(|(_, args)| args[0].ends_with(name));
    assert!(alive("hal-hrp4"), "the HAL holds the robot after the supervisor's death");
    assert!(!alive("rt-loop") && !alive("pattern-worker"), "the others end");
    let start = std::time::Instant::now();
    while alive("hal-hrp4") && start.elapsed() < std::time::Duration::from_secs(5) {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(!alive("hal-hrp4"), "the HAL ends with the run");
    let trace = read_trace(&trace_path).expect("the mock wrote its trace at close_iob");
    // To the end of the 3 s run (600 periods), not to the kill (200).
    let frames = trace["frames"].as_u64().unwrap();
    assert!(frames >= 590, "frames {frames}");
    assert_no_resources_left(&domain);
}

/// 31 gains, one per iob id.
fn gains(value: f64) -> String {
    vec![format!("{value:?}"); joint_map().len()].join(", ")
}

#[test]
fn servo_on_ramps_the_gains_from_zero_joint_by_joint_as_hrpsys_does() {
    let initial = initial_angles(None);
    let iob = format!("pgain = [{}]\ndgain = [{}]\ngain_ramp_s = 1.0\n", gains(400.0), gains(2.0));
    let run = run_in(Conventions::Reference, "iob_gains", 2.0, "", &iob, &initial, &[]);
    assert!(run.output.status.success(), "{}", String::from_utf8_lossy(&run.output.stderr));
    let t = &run.trace;
    let all = |key: &str, pred: &dyn Fn(&Value) -> bool| t[key].as_array().unwrap().iter().all(pred);
    assert!(all("pgain_at_servo_on", &|g| g.as_f64() == Some(0.0)), "each servo came on with zero gain: {t}");
    assert!(all("pgain_ramped", &|r| r == true), "the gains only rose once the servos were on");
    assert!(all("pgain", &|g| (g.as_f64().unwrap() - 400.0).abs() < 1e-9), "the ramp reached its target: {t}");
    assert!(all("dgain", &|g| (g.as_f64().unwrap() - 2.0).abs() < 1e-9));
    // A zero per joint, then 200 ramp steps (1 s of 5 ms) per joint.
    let writes = t["pgain_writes"].as_u64().unwrap();
    assert_eq!(writes, 31 * (1 + 200), "{writes}");
    let report = &run.summary["processes"]["hal"]["iob"];
    assert_eq!(report["features"]["gains"], true, "{report}");
    assert_eq!(report["gain_ramp_s"], 1.0, "{report}");
}

#[test]
fn servos_already_on_are_refused_before_anything_is_switched() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let test = "iob_servo_on";
    let dir = temp_dir(test);
    let domain = domain(test);
    let scenario = mock_scenario(&dir, test, 1.0, "", "");
    let trace_path = dir.join("iob_trace.json");
    let out = on_mock(
        &mut stack_command(&scenario, &dir.join("summary.json"), &domain),
        Conventions::Reference,
        Some(&trace_path),
    )
    .env("HRP4_IOB_MOCK_SERVO_ON", "1")
    .output()
    .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("are already on (another controller?); refusing to power on"), "{stderr}");
    let trace = read_trace(&trace_path).expect("the library was closed");
    let names: Vec<String> = calls(&trace).into_iter().map(|c| c.0).collect();
    assert!(!names.iter().any(|n| n == "write_power_command" || n == "write_servo"), "{names:?}");
    assert_eq!(names.last().map(String::as_str), Some("close_iob"));
    assert_no_resources_left(&domain);
}

/// `stack calibrate` on the mock in its reference mode (offsets of the reference library), with
/// more of the mock's environment; returns the output, the calibration file's path, and its
/// directory (removed when dropped).
fn calibrate(test: &str, force_sensors: bool, env: &[(&str, &str)]) -> (std::process::Output, PathBuf, TempDir) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir(test);
    let scenario = mock_scenario(&dir, test, 1.0, "", "");
    let file = dir.join("calibration.toml");
    let mut c = std::process::Command::new(bin_dir().join("stack"));
    c.arg("calibrate").arg(&scenario).arg("--out").arg(&file).arg("--duration").arg("1");
    if force_sensors {
        c.arg("--force-sensors");
    }
    let out = on_mock(&mut c, Conventions::Reference, None).envs(env.iter().copied()).output().unwrap();
    (out, file, dir)
}

#[test]
fn calibration_is_refused_when_the_robot_moves_or_a_foot_is_loaded() {
    let (out, file, _dir) = calibrate("iob_cal_motion", false, &[("HRP4_IOB_MOCK_GYRO_MOTION", "0.2")]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("calibration refused: the robot moved: the gyro departed"), "{stderr}");
    assert!(stderr.contains("limit 0.05 rad/s"), "{stderr}");
    assert!(!file.exists(), "nothing written");
    // The force sensors are calibrated with the feet free: standing, they carry the weight.
    let (out, file, _dir) = calibrate("iob_cal_loaded", true, &[]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("the force sensors are calibrated with the feet free"), "{stderr}");
    assert!(!file.exists());
}

#[test]
fn calibrated_offsets_are_measured_and_a_10_s_stand_runs_on_the_estimated_attitude() {
    let (out, file, _dir) = calibrate("iob_cal", true, &[("HRP4_IOB_MOCK_SUSPENDED", "1")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c = robot_model::calibration::Calibration::from_file(&file).unwrap();
    // The reference mode's offsets: 0.01 on the gyro and accelerometer, a few newtons on the
    // force sensors (the mock's noise is below 1e-3 on the IMU, 0.5 N on the wrenches).
    for k in 0..3 {
        assert!((c.gyro_offset[k] - 0.01).abs() < 1e-3, "{c:?}");
        assert!((c.accel_offset[k] - 0.01).abs() < 1e-3, "{c:?}");
    }
    let f = c.force_offset.expect("measured with --force-sensors");
    for (k, expected) in [2.0, -1.5, 3.0, 0.05, -0.04, 0.02].iter().enumerate() {
        assert!((f[0][k] - expected).abs() < 0.1, "left {k}: {} vs {expected}", f[0][k]);
    }
    assert!((f[1][2] - 4.0).abs() < 0.1, "{f:?}");

    // 10 s standing in real time on the reference library with those offsets: no attitude
    // sensor, so the rt-loop controls on its estimate, and with the gyro's offset removed the
    // estimated tilt stays at the gyro noise's (an uncalibrated 0.01 rad/s would tilt it by up to
    // 0.08 rad over its 8 s time constant).
    let iob = format!("calibration = {:?}\n", file.display().to_string());
    let run = run_in(Conventions::Reference, "iob_stand_cal", 10.0, "", &iob, &half_sitting_angles(), &[]);
    assert!(run.output.status.success(), "{}", String::from_utf8_lossy(&run.output.stderr));
    let s = &run.summary;
    assert!(faults_beside_host_stalls(s).is_empty(), "{:?}", faults(s));
    assert_eq!(s["processes"]["hal"]["frames_sent"].as_u64(), Some(2000));
    assert_eq!(s["processes"]["rt_loop"]["rejected_frames"].as_u64(), Some(0));
    let tilt = s["processes"]["rt_loop"]["max_base_tilt_deg"].as_f64().expect("the rt-loop reports its largest tilt");
    assert!(tilt < 0.5, "largest estimated tilt {tilt} deg");
    assert!(s["processes"]["hal"]["iob"]["calibration"].is_string(), "{}", s["processes"]["hal"]["iob"]);
}

#[test]
fn a_servo_alarm_stops_walking_and_the_robot_stands_with_the_fault_named() {
    let plan = repo_root().join("plans/walk_forward_2m.toml");
    let extra = format!("stabilizer = \"dcm\"\nplan = {:?}\n", plan.display().to_string());
    let run = run_in(
        Conventions::Reference,
        "iob_alarm",
        4.0,
        &extra,
        "",
        &half_sitting_angles(),
        &[("HRP4_IOB_MOCK_ALARM", "1.5:3:16")],
    );
    let f = faults(&run.summary);
    let alarm = f
        .iter()
        .find(|l| l.starts_with("hal: servo alarm 0x0010: over heat on iob joint 3 ("))
        .unwrap_or_else(|| panic!("{f:?}"));
    assert!(alarm.contains(joint_map()[3]), "{alarm}");
    assert!(f.iter().any(|l| l.starts_with("rt-loop: the HAL reported a hardware fault at t=")), "{f:?}");
    let walking = &run.summary["processes"]["rt_loop"]["walking"];
    let stopped = walking["walking_stopped_at_s"].as_f64().unwrap_or_else(|| panic!("walking stopped: {walking}"));
    // The mock's clock started 0.1 s before the run's (the power-on periods).
    assert!((1.3..1.6).contains(&stopped), "stopped at {stopped} s (alarm at 1.4 s of the run, polled every 0.1 s)");
    assert!(walking.get("walking_resumed_at_s").is_some_and(Value::is_null), "not resumed: {walking}");
    // The HAL served the run to its end: the robot stands, holding.
    assert_eq!(run.summary["processes"]["hal"]["frames_sent"].as_u64(), Some(800));
}

#[test]
fn iob_probe_reports_what_each_convention_supports_without_switching_anything() {
    for (conventions, substeps, signal, attitude) in
        [(Conventions::Header, 1, "1 (TRUE", true), (Conventions::Reference, 5, "0 (success", false)]
    {
        let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let dir = temp_dir(&format!("iob_probe_{substeps}"));
        let trace_path = dir.join("trace.json");
        let json = dir.join("probe.json");
        let mut probe = std::process::Command::new(bin_dir().join("stack"));
        probe.arg("iob-probe").arg(mock_library()).args(["--periods", "10", "--json"]).arg(&json);
        let out = on_mock(&mut probe, conventions, Some(&trace_path)).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let p: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        assert_eq!(p["joints"], joint_map().len());
        assert_eq!(p["substeps"], substeps, "{p}");
        assert_eq!(p["supported"]["read_attitude_sensor"], attitude, "{p}");
        assert_eq!(p["signals_waited"], 10 * substeps);
        let returned = p["wait_for_iob_signal_returned"][0]["value"].as_str().unwrap();
        assert!(returned.starts_with(signal), "{returned}");
        let period = p["measured_control_period_ms"].as_f64().unwrap();
        assert!((4.0..20.0).contains(&period), "{period} ms");
        let trace = read_trace(&trace_path).unwrap();
        assert_eq!(trace["power"], false, "power untouched");
        assert!(trace["servo"].as_array().unwrap().iter().all(|s| s == false), "servos untouched");
    }
}
