//! Helpers of the end-to-end tests: locate the built binaries, write scenarios, run `stack`.
//!
//! The tests start the real `stack` binary, which starts the real processes; they need the
//! workspace's binaries built in the same profile (`cargo build --release` before
//! `cargo test --release`, as `cargo xtask test` and `.ci/run` do).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use serde_json::Value;

/// The directory holding the workspace's binaries of the profile the tests were built in.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>
    let dir = exe.parent().and_then(Path::parent).expect("target directory").to_path_buf();
    for bin in ["stack", "hal-hrp4", "rt-loop", "pattern-worker"] {
        assert!(
            dir.join(bin).exists(),
            "{} is missing: build the binaries in this profile first (cargo build --release --workspace)",
            dir.join(bin).display()
        );
    }
    dir
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

/// The shipped robot configuration's text, its model path made absolute: a copy of it written
/// anywhere (with a test's edits) loads the shipped model.
pub fn shipped_robot_config_text() -> String {
    let shipped = repo_root().join("robot-model/models/hrp4c/robot.toml");
    let text = std::fs::read_to_string(&shipped).expect("read the shipped robot configuration");
    let urdf = repo_root().join("robot-model/models/hrp4c/hrp4c.urdf");
    text.replace("model = \"hrp4c.urdf\"", &format!("model = {:?}", urdf.display().to_string()))
}

/// A fresh temporary directory for one test, removed when dropped, unless the test is failing
/// (then it is kept for inspection, and its path is in the failure's output).
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept for inspection: {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// The prefix of the tests' temporary directories (`cargo xtask test` checks none is left).
pub const TEMP_PREFIX: &str = "hrp4-e2e-";

/// A fresh temporary directory for one test.
pub fn temp_dir(test: &str) -> TempDir {
    let dir = std::env::temp_dir().join(format!("{TEMP_PREFIX}{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create temp dir");
    TempDir(dir)
}

/// The processes whose command line names `--domain domain`: `(pid, arguments)`.
pub fn processes_of(domain: &str) -> Vec<(i32, Vec<String>)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else { continue };
        let Ok(raw) = std::fs::read(entry.path().join("cmdline")) else { continue };
        let args: Vec<String> =
            raw.split(|b| *b == 0).filter(|a| !a.is_empty()).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        if args.windows(2).any(|w| w[0] == "--domain" && w[1] == domain) {
            out.push((pid, args));
        }
    }
    out
}

/// Waits (up to 20 s, else panics saying `what`) until `count` processes name `--domain domain`.
pub fn wait_for_processes(domain: &str, count: usize, what: &str) {
    let start = std::time::Instant::now();
    while processes_of(domain).len() < count {
        assert!(start.elapsed() < std::time::Duration::from_secs(20), "{what} did not start");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// A domain name unique to this test process and test.
pub fn domain(test: &str) -> String {
    format!("t{}_{test}", std::process::id())
}

/// Writes a scenario file and returns its path.
pub fn write_scenario(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("write scenario");
    path
}

/// `stack run SCENARIO --summary DIR/summary.json --domain DOMAIN --share-cores` as a command
/// (the test harness runs tests side by side, so their stacks share the cores).
pub fn stack_command(scenario: &Path, summary: &Path, domain: &str) -> Command {
    let mut cmd = Command::new(bin_dir().join("stack"));
    cmd.arg("run").arg(scenario).arg("--summary").arg(summary).arg("--domain").arg(domain).arg("--share-cores");
    cmd.stdin(Stdio::null());
    cmd
}

/// Runs the stack to the end; returns its output and the summary (if written).
pub fn run_stack(scenario: &Path, dir: &Path, domain: &str) -> (Output, Option<Value>) {
    let summary = dir.join("summary.json");
    let output = stack_command(scenario, &summary, domain).output().expect("run stack");
    (output, read_summary(&summary))
}

/// Starts the stack in the background.
pub fn spawn_stack(scenario: &Path, dir: &Path, domain: &str) -> Child {
    stack_command(scenario, &dir.join("summary.json"), domain)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn stack")
}

/// Reads a summary file, `None` if absent.
pub fn read_summary(path: &Path) -> Option<Value> {
    std::fs::read(path).ok().map(|b| serde_json::from_slice(&b).expect("summary is JSON"))
}

/// Where the walk put the feet: the midpoint of the final soles (the HAL's ground truth, read
/// from its own report, not from the summary's `goal_offset_m`) less the plan's goal, x and y [m].
pub fn feet_from_goal(summary: &Value) -> (f64, f64) {
    let soles = &summary["processes"]["hal"]["final_sole_positions"];
    let goal = &summary["processes"]["rt_loop"]["walking"]["goal"];
    let at = |v: &Value| v.as_f64().unwrap_or_else(|| panic!("not a number: {v} in {soles} / {goal}"));
    let mid = |k: usize| 0.5 * (at(&soles[0][k]) + at(&soles[1][k]));
    (mid(0) - at(&goal[0]), mid(1) - at(&goal[1]))
}

/// The faults of a summary, as strings.
pub fn faults(summary: &Value) -> Vec<String> {
    summary["faults"]
        .as_array()
        .map(|a| a.iter().filter_map(|f| f.as_str().map(str::to_string)).collect())
        .unwrap_or_default()
}

/// The faults of a summary without those a stalled host causes: the HAL's stale-command reports
/// ("hal: no command for N periods", "hal: commands resumed"), the rt-loop's stalls and its safe
/// mode after missing frames. In real-time mode on a machine without real-time guarantees (a CI VM), the
/// host stalls processes for tens of milliseconds now and then, and both rightly report it;
/// tests that are not about timing look at the other faults.
pub fn faults_beside_host_stalls(summary: &Value) -> Vec<String> {
    faults(summary)
        .into_iter()
        .filter(|f| {
            !(f.starts_with("hal: no command for ")
                || f.starts_with("hal: commands resumed")
                || f.starts_with("rt-loop: stalled ")
                || (f.starts_with("rt-loop: ") && f.ends_with(" more stalls"))
                || (f.starts_with("rt-loop: safe mode") && f.contains("(last: missing frames)")))
        })
        .collect()
}

/// Asserts that no iceoryx2 resource of `domain` is left: no node, no service, no file.
pub fn assert_no_resources_left(domain: &str) {
    let d = shm_types::services::Domain::new(domain).expect("domain");
    assert_eq!(d.node_count(), 0, "nodes left in domain {domain}");
    assert_eq!(d.service_count(), 0, "services left in domain {domain}");
    let files = d.leftover_files();
    assert!(files.is_empty(), "files left in domain {domain}: {files:?}");
}

/// A walk on command walked every one of its `steps` planned in `walks` walks: no fall, no halt,
/// the feet within 5 cm of where the planner put them, no LMPC failure, no body contact.
pub fn assert_walked_on_command(s: &Value, steps: u64, walks: u64) {
    assert_eq!(s["fell"], false, "{:?}", faults(s));
    assert_eq!(s["steps_planned"], steps);
    assert_eq!(s["steps_completed"], steps);
    assert_eq!(s["goal_reached"], true, "final feet {:?} m from the goal", feet_from_goal(s));
    let command = &s["processes"]["pattern_worker"]["command"];
    assert_eq!(command["walks"], walks);
    assert_eq!(command["halts"], 0);
    assert_eq!(s["processes"]["pattern_worker"]["lmpc_failures"], 0);
    assert_eq!(s["body_contact_periods"], 0, "{}", s["first_body_contact"]);
}
