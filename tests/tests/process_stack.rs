//! End to end: the real `stack`, HAL, rt-loop and worker processes over real shared memory.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use serde_json::Value;
use stack_tests::*;

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not an unsigned integer: {v}"))
}

#[test]
fn a_lockstep_stand_answers_every_sensor_frame_with_exactly_one_command() {
    let dir = temp_dir("stand");
    let domain = domain("stand");
    let scenario = repo_root().join("scenarios/stand.toml");
    let (output, summary) = run_stack(&scenario, &dir, &domain);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "stack failed: {stderr}");
    let s = summary.expect("summary written");
    assert_eq!(s["scenario"], "stand");
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(u(&s["cycles"]), 2000, "10 s at 5 ms");
    assert_eq!(s["sim_time_s"].as_f64(), Some(10.0));
    let hal = &s["processes"]["hal"];
    assert_eq!(u(&hal["frames_sent"]), 2000);
    assert_eq!(u(&hal["commands_received"]), 2000, "one command per frame, no more");
    assert_eq!(u(&hal["commands_matched"]), 2000, "each command carries its frame's sequence number");
    assert_eq!(u(&hal["commands_out_of_order"]), 0);
    assert_eq!(u(&hal["commands_rejected"]), 0);
    // Reported, not judged here: in lockstep a miss is a cycle whose thread CPU time exceeds the
    // period, a timing figure for the benchmarks and the soak (a CI run under the parallel test
    // load once counted 1 here, from a host stall, while the commands were all on time).
    assert!(s["deadline_misses"].is_u64(), "{}", s["deadline_misses"]);
    assert_eq!(u(&s["heap_allocations_in_loop"]), 0, "no call into the system heap after warm-up");
    let rt = &s["processes"]["rt_loop"];
    assert!(u(&rt["pool_allocations_in_loop"]) > 0, "the publishes went through the pool");
    assert!(u(&rt["pool_high_water_blocks"]) <= 4, "the pool does not grow: {}", rt["pool_high_water_blocks"]);
    assert_eq!(rt["stop"], "Completed");
    assert!(u(&rt["previews_received"]) >= 90, "a preview about every 20 cycles");
    assert_eq!(s["fell"], false);
    assert_eq!(s["goal_reached"], true);
    assert!(faults(&s).is_empty(), "faults: {:?}", faults(&s));
    assert!(s.get("logger_dropped").expect("the summary has the key").is_null(), "not logged: null");
    // Standing still: the DCM stays near the standing reference, the ZMP off the support edge.
    assert!(s["dcm_error_rms_m"].as_f64().unwrap() < 0.01, "{}", s["dcm_error_rms_m"]);
    assert!(s["dcm_error_max_m"].as_f64().unwrap() < 0.03, "{}", s["dcm_error_max_m"]);
    assert_eq!(s["zmp_saturation_ratio"].as_f64(), Some(0.0));
    assert_no_resources_left(&domain);
}

#[test]
fn a_lockstep_hal_runs_on_the_rt_loop_s_core_unless_the_cores_are_shared() {
    // The HAL's summary reports the CPUs it was allowed after its set-up.
    let cpus = |s: &Value| -> Vec<u64> { s["processes"]["hal"]["cpus"].as_array().unwrap().iter().map(u).collect() };
    let dir = temp_dir("cores");
    let scenario =
        write_scenario(&dir, "cores", "name = \"cores\"\nduration = 0.5\nmode = \"lockstep\"\nstabilizer = \"none\"\n");
    let rt_core = robot_model::RobotConfig::hrp4c_defaults().unwrap().rt.core as u64;
    let ours: Vec<u64> = rt_support::rt_setup::allowed_cpus().into_iter().map(|c| c as u64).collect();

    // `run_stack` shares the cores (the tests run side by side): the HAL may run on all of ours.
    let domain_shared = domain("cores_shared");
    let (output, summary) = run_stack(&scenario, &dir, &domain_shared);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(cpus(&summary.unwrap()), ours);

    // By default the lockstep HAL is started on the rt-loop's core (when this process may use it).
    let domain_pinned = domain("cores_pinned");
    let path = dir.join("pinned.json");
    let status = std::process::Command::new(bin_dir().join("stack"))
        .args(["run", scenario.to_str().unwrap(), "--domain", &domain_pinned, "--summary", path.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let expected = if ours.contains(&rt_core) { vec![rt_core] } else { ours.clone() };
    assert_eq!(cpus(&read_summary(&path).unwrap()), expected);
    assert_no_resources_left(&domain_shared);
    assert_no_resources_left(&domain_pinned);
}

#[test]
fn killing_the_worker_mid_run_leaves_the_rt_loop_running_and_standing() {
    let dir = temp_dir("kill_worker");
    let domain = domain("kill_worker");
    let scenario = write_scenario(
        &dir,
        "kill_worker",
        "name = \"kill-worker\"\nduration = 5.0\nmode = \"lockstep\"\n[faults]\nkill_worker_at = 2.0\n",
    );
    let (output, summary) = run_stack(&scenario, &dir, &domain);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "a worker death is survivable: {stderr}");
    let s = summary.expect("summary written");
    assert_eq!(u(&s["cycles"]), 1000, "the rt-loop ran to the end");
    assert_eq!(s["processes"]["rt_loop"]["stop"], "Completed");
    assert_eq!(s["fell"], false);
    let f = faults(&s);
    assert!(f.iter().any(|l| l.starts_with("pattern-worker killed with SIGKILL")), "{f:?}");
    assert!(f.iter().any(|l| l.starts_with("pattern-worker died (signal 9")), "{f:?}");
    assert!(f.iter().any(|l| l.starts_with("pattern-worker restarted")), "{f:?}");
    assert_eq!(u(&s["worker_restarts"]), 1);
    // The restarted worker answered plan requests again.
    assert!(u(&s["processes"]["pattern_worker"]["previews_published"]) > 0);
    assert_no_resources_left(&domain);
}

#[test]
fn a_second_command_publisher_is_refused_while_the_stack_runs() {
    let dir = temp_dir("rogue");
    let domain_name = domain("rogue");
    let scenario = write_scenario(&dir, "rogue", "name = \"rogue\"\nduration = 3.0\nmode = \"realtime\"\n");
    let stack = spawn_stack(&scenario, &dir, &domain_name);
    {
        let domain = shm_types::services::Domain::new(&domain_name).unwrap();
        let start = Instant::now();
        // Wait until the rt-loop's command publisher is attached.
        let node = loop {
            if domain.live_node_count() >= 3 {
                let node = domain.node("rogue").unwrap();
                let commands = shm_types::services::commands(&node).unwrap();
                if commands.dynamic_config().number_of_publishers() == 1 {
                    let rogue = commands.publisher_builder().create();
                    assert!(rogue.is_err(), "a second command publisher must fail to attach");
                    break node;
                }
            }
            assert!(start.elapsed() < Duration::from_secs(10), "the stack did not come up");
            std::thread::sleep(Duration::from_millis(20));
        };
        drop(node);
    }
    let output = stack.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).unwrap();
    assert!(faults_beside_host_stalls(&s).is_empty(), "{:?}", faults(&s));
    assert_no_resources_left(&domain_name);
}

#[test]
fn sigint_stops_every_process_cleanly_and_the_summary_is_written() {
    let dir = temp_dir("sigint");
    let domain = domain("sigint");
    let scenario = write_scenario(&dir, "sigint", "name = \"sigint\"\nduration = 30.0\nmode = \"realtime\"\n");
    let stack = spawn_stack(&scenario, &dir, &domain);
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(stack.id() as libc::pid_t, libc::SIGINT) };
    let started = Instant::now();
    let output = stack.wait_with_output().unwrap();
    assert!(started.elapsed() < Duration::from_secs(10), "the stack stops promptly");
    assert_eq!(output.status.code(), Some(1), "an interrupted run is not a clean one");
    let s = read_summary(&dir.join("summary.json")).expect("summary written on Ctrl-C");
    assert!(faults(&s).iter().any(|f| f.starts_with("stack: interrupted by signal 2")), "{:?}", faults(&s));
    for p in ["hal", "rt_loop", "pattern_worker"] {
        assert!(!s["processes"][p].is_null(), "{p} wrote its summary on SIGTERM");
    }
    assert_eq!(s["processes"]["rt_loop"]["stop"], "Signal");
    assert!(u(&s["cycles"]) > 100, "it ran in real time until interrupted");
    assert_no_resources_left(&domain);
}

#[test]
fn nan_sensor_frames_are_rejected_answered_and_named() {
    let dir = temp_dir("nan");
    let domain = domain("nan");
    let scenario = write_scenario(
        &dir,
        "nan",
        "name = \"nan\"\nduration = 2.0\nmode = \"lockstep\"\n[faults]\nnan_sensors_at = 1.0\n",
    );
    let (output, summary) = run_stack(&scenario, &dir, &domain);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = summary.expect("summary written");
    assert_eq!(u(&s["processes"]["rt_loop"]["rejected_frames"]), 10, "the 10 corrupted frames, no more");
    assert_eq!(u(&s["processes"]["hal"]["commands_matched"]), 400, "rejected frames are still answered");
    assert_eq!(u(&s["processes"]["hal"]["commands_rejected"]), 0, "no NaN reached the joints");
    let f = faults(&s);
    assert!(f.iter().any(|l| l.starts_with("NaN in 10 sensor frames from t=1.000 s")), "{f:?}");
    assert!(f.iter().any(|l| l.starts_with("rt-loop: 10 sensor frames rejected")), "{f:?}");
    assert_no_resources_left(&domain);
}

/// Ctrl-C (SIGINT to the whole process group) during `stack push-limit`: the trial it interrupts
/// decides nothing, so the search stops with an error and no limit, instead of counting the
/// interrupted run (and every later one, started with the signal pending) as survived or fallen
/// and printing a limit; no process, shared-memory file or trial directory is left.
#[test]
fn an_interrupted_push_limit_search_reports_no_limit_and_leaves_nothing() {
    use std::os::unix::process::CommandExt;
    let dir = temp_dir("push_limit_sigint");
    // Standing 30 s in lockstep: the first trial (the bracket's top) runs for seconds of wall time.
    let scenario = write_scenario(&dir, "pl", "name = \"pl\"\nduration = 30.0\nmode = \"lockstep\"\n");
    let search = std::process::Command::new(bin_dir().join("stack"))
        .args(["push-limit", scenario.to_str().unwrap(), "--at", "1.0", "--low", "0", "--high", "40"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .process_group(0)
        .spawn()
        .expect("spawn stack push-limit");
    let pid = search.id() as libc::pid_t;
    let domain = format!("pushlimit{pid}");
    // Wait until the first trial's processes run, then interrupt them all.
    wait_for_processes(&domain, 3, "the first trial");
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: kill(2) on the process group of our own child.
    unsafe { libc::kill(-pid, libc::SIGINT) };
    let output = search.wait_with_output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert_eq!(output.status.code(), Some(1), "an interrupted search is a failed one: {stderr}");
    assert!(stderr.contains("did not finish") && stderr.contains("no limit reported"), "{stderr}");
    assert!(!stdout.contains("largest_survived_ns"), "a limit was reported: {stdout}");
    assert!(processes_of(&domain).is_empty(), "processes left: {:?}", processes_of(&domain));
    assert_no_resources_left(&domain);
    assert!(!std::env::temp_dir().join(format!("hrp4-push-limit-{pid}")).exists(), "trial directory left");
}

/// A run refused after its preparation (here: the process binaries are there but cannot be
/// executed, so the first child cannot start) is an error naming the child, exit status 1, and
/// gives back what it had made: its run directory and the domain's shared memory. Before, that
/// early return left both until a later run's stale clean-up.
#[test]
fn a_run_whose_processes_cannot_start_leaves_no_run_directory_or_shared_memory() {
    let dir = temp_dir("unstartable");
    let bins = dir.join("bin");
    std::fs::create_dir_all(&bins).unwrap();
    for name in ["hal-hrp4", "rt-loop", "pattern-worker"] {
        // Present (the preparation checks that) but not executable (mode 0644).
        std::fs::write(bins.join(name), b"not a program\n").unwrap();
    }
    let domain = domain("unstartable");
    let scenario = write_scenario(&dir, "unstartable", "name = \"unstartable\"\nduration = 1.0\nmode = \"lockstep\"\n");
    let stack = stack_command(&scenario, &dir.join("summary.json"), &domain)
        .env("HRP4_STACK_BIN_DIR", &bins)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let run_dir = std::env::temp_dir().join(format!("hrp4-stack-{}-{domain}", stack.id()));
    let output = stack.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("cannot start pattern-worker"), "{stderr}");
    assert!(!run_dir.exists(), "{} left", run_dir.display());
    assert_no_resources_left(&domain);
}
