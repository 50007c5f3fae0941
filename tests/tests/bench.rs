//! `stack bench` runs the bare loop and the rt-loop alternately and reports the docs/design.md §9 keys.

use std::process::Command;

use stack_tests::*;

#[test]
fn the_bench_reports_every_latency_with_its_percentiles() {
    let dir = temp_dir("bench");
    let json = dir.join("bench.json");
    let output = Command::new(bin_dir().join("stack"))
        .args(["bench", "--cycles", "400", "--rounds", "2", "--json"])
        .arg(&json)
        .arg("--out")
        .arg(dir.join("figures"))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    for key in [
        "/baseline/wake_latency_us",
        "/rt_loop/wake_latency_us",
        "/rt_loop/compute_us",
        "/rt_loop/hal_to_rt_us",
        "/rt_loop/sensor_to_command_us",
    ] {
        let h = report.pointer(key).unwrap_or_else(|| panic!("{key} missing"));
        let (p50, p99, p999, max) = (
            h["p50"].as_f64().unwrap(),
            h["p99"].as_f64().unwrap(),
            h["p999"].as_f64().unwrap(),
            h["max"].as_f64().unwrap(),
        );
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= p999 && p999 <= max * 1.001, "{key}: {h}");
        // About 400 samples per stream; a stall of this VM's host (100-200 ms, now and then)
        // loses the frames it spans, the newest frame winning.
        assert!(h["count"].as_u64().unwrap() >= 300, "{key}: about 400 samples: {h}");
    }
    for stage in ["read", "observer", "reference", "control", "publish"] {
        let h = &report["rt_loop"]["stage_compute_us"][stage];
        assert!(
            h["count"].as_u64().unwrap() >= 300 && h["p50"].as_f64().unwrap() <= h["max"].as_f64().unwrap(),
            "{stage}: {h}"
        );
    }
    assert_eq!(report["baseline"]["wake_latency_us"]["count"], 400);
    assert!(report["ratio_p99"].as_f64().unwrap() > 0.0);
    assert!(dir.join("figures/latency_histogram.png").exists() && dir.join("figures/latency_histogram.svg").exists());
}

/// A round that cannot run (here: the process binaries missing) ends the bench with an error
/// naming it, exit status 1, and the bench's directory of round scenarios removed all the same.
#[test]
fn a_failed_bench_round_is_an_error_and_leaves_no_directory() {
    let empty = temp_dir("bench_no_binaries");
    let bench = Command::new(bin_dir().join("stack"))
        .args(["bench", "--cycles", "20", "--rounds", "1"])
        .env("HRP4_STACK_BIN_DIR", &*empty)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let scenarios = std::env::temp_dir().join(format!("hrp4-bench-{}", bench.id()));
    let output = bench.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("error: bench:"), "{stderr}");
    assert!(!scenarios.exists(), "{} left", scenarios.display());
}

/// The rt-loop waits for the HAL's frame in two system calls per cycle (`ppoll` on the event's
/// socket, then one `recvfrom` taking the notification: shm_types::wake; iceoryx2's
/// `Listener::timed_wait` made seven: four `fcntl`, two `recvfrom`, one `setsockopt`). Counted
/// with strace over a 4 s real-time stand, from the rt-loop's first wait to its last (its ports'
/// set-up and removal before and after are iceoryx2's `fcntl` locks); a frame missed adds one
/// `ppoll` that times out, so 2.1 per cycle is the bound (2.01 here).
#[test]
fn the_rt_loop_waits_for_a_frame_in_two_system_calls() {
    let available = Command::new("strace").arg("-V").output().is_ok_and(|o| o.status.success());
    assert!(available, "strace is needed to count the wait path's system calls (apt-get install strace)");
    let dir = temp_dir("wait_syscalls");
    let scenario = write_scenario(
        &dir,
        "stand_rt.toml",
        "name = \"stand-rt-syscalls\"\nduration = 4.0\nmode = \"realtime\"\nseed = 1\nstabilizer = \"none\"\n\n[rt]\nclock = \"hal\"\n",
    );
    let domain = domain("wait_syscalls");
    let summary = dir.join("summary.json");
    let prefix = dir.join("trace");
    let run = stack_command(&scenario, &summary, &domain);
    let output = Command::new("strace")
        .args(["-f", "-ff", "-qq", "-e", "trace=execve,ppoll,poll,recvfrom,recvmsg,fcntl,setsockopt,select,epoll_wait"])
        .arg("-o")
        .arg(&prefix)
        .arg(run.get_program())
        .args(run.get_args())
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let cycles = read_summary(&summary).unwrap()["processes"]["rt_loop"]["cycles"].as_u64().unwrap();
    assert!(cycles >= 700, "about 800 cycles in 4 s: {cycles}");
    // One trace file per process; the rt-loop's has its execve (the calls before it are the
    // supervisor's, forking it).
    let traces: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("trace."))
        .map(|e| std::fs::read_to_string(e.path()).unwrap())
        .collect();
    let rt_loop: Vec<&String> = traces.iter().filter(|t| t.contains("/rt-loop\", [")).collect();
    assert_eq!(rt_loop.len(), 1, "one rt-loop trace among {}", traces.len());
    let lines: Vec<&str> = rt_loop[0].lines().collect();
    let waits = |l: &&str| l.starts_with("ppoll(") || l.starts_with("recvfrom(");
    let first = lines.iter().position(waits).expect("the rt-loop waited");
    let last = lines.iter().rposition(waits).unwrap();
    let calls = last + 1 - first;
    let per_cycle = calls as f64 / cycles as f64;
    assert!(
        per_cycle <= 2.1,
        "{calls} calls from the first wait to the last in {cycles} cycles: {per_cycle:.2} per cycle"
    );
    assert_no_resources_left(&domain);
}
