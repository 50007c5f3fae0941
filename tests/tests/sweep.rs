//! `stack sweep` end to end (issue 17): a grid's runs made as real stack runs, each in its own
//! domain with nothing left behind, their summaries gathered into the reports; a bad grid refused
//! before any run starts; `--emit-jobs` and `stack sweep merge` for runs made elsewhere.

use std::path::Path;
use std::process::Command;

use serde_json::Value;
use stack_tests::*;

fn stack() -> Command {
    Command::new(bin_dir().join("stack"))
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A grid on the shipped standing scenario (shortened), with a second block on a tilted ground.
fn write_grid(dir: &Path, latency: &str) -> std::path::PathBuf {
    let base = repo_root().join("scenarios/stand.toml");
    let text = format!(
        "description = \"test grid\"\n[axes]\nscenario = [\"{}\"]\nduration = [1.5]\n[[block]]\nname = \"latency\"\n\"sensors.latency_cycles\" = {latency}\n[[block]]\nname = \"tilt\"\n\"scene.ground_tilt\" = [[0.0, 0.0349]]\n",
        base.display()
    );
    let path = dir.join("grid.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_sweep_makes_every_run_in_its_own_domain_and_writes_the_reports() {
    let dir = temp_dir("sweep_runs");
    let grid = write_grid(&dir, "[0, 2]");
    let out = dir.join("out");
    let output = stack()
        .args(["sweep", "--grid", grid.to_str().unwrap(), "--jobs", "2", "--out", out.to_str().unwrap(), "--strict"])
        .output()
        .expect("run stack sweep");
    // --strict: every run stood (status 0).
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let results: Value = serde_json::from_str(&read(&out.join("results.json"))).unwrap();
    assert_eq!(results["totals"]["runs"], 3);
    assert_eq!(results["totals"]["goal"], 3);
    assert_eq!(results["totals"]["error"], 0, "every run made its summary");
    let runs = results["runs"].as_array().unwrap();
    // Each run is the base with its values: the name carries the run, the HAL saw the latency
    // (the first two periods deliver no frame) and the tilted floor.
    for (run, id, dropped) in [(&runs[0], "0001", 0), (&runs[1], "0002", 2), (&runs[2], "0003", 0)] {
        let s = &run["summary"];
        assert_eq!(s["scenario"], format!("stand#{id}"));
        assert_eq!(s["processes"]["hal"]["frames_dropped"], dropped, "run {id}");
        assert_eq!(s["heap_allocations_in_loop"], 0);
        assert_no_resources_left(s["domain"].as_str().unwrap());
    }
    assert_eq!(runs[2]["block"], "tilt");
    assert_eq!(runs[1]["values"]["sensors.latency_cycles"], "2");
    // The robot stood on the tilted floor (placed on it: the unit tests of the simulation).
    assert_eq!(runs[2]["summary"]["fell"], false);
    let csv = read(&out.join("results.csv"));
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(csv.lines().next().unwrap().starts_with("id,block,scenario,duration,sensors.latency_cycles"), "{csv}");
    let md = read(&out.join("results.md"));
    assert!(md.contains("| sensors.latency_cycles | 2 |"), "{md}");
    let svg = read(&out.join("success.svg"));
    assert_eq!(svg.matches("<title>").count(), 3, "a cell per run");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bad_grid_is_refused_before_any_run_with_the_file_and_key() {
    let dir = temp_dir("sweep_bad");
    let grid = write_grid(&dir, "[0, 99]");
    let out = dir.join("out");
    let output = stack()
        .args(["sweep", "--grid", grid.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .expect("run stack sweep");
    assert_eq!(output.status.code(), Some(2));
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("grid.toml") && err.contains("sensors.latency_cycles") && err.contains("20"), "{err}");
    assert!(!out.join("sweep.json").exists() && !out.join("runs/0001.json").exists(), "nothing ran");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn emitted_jobs_run_elsewhere_are_merged_into_the_same_reports() {
    let dir = temp_dir("sweep_emit");
    let grid = write_grid(&dir, "[1]");
    let out = dir.join("out");
    let jobs = dir.join("jobs.txt");
    let output = stack()
        .args(["sweep", "--grid", grid.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--emit-jobs", jobs.to_str().unwrap()])
        .output()
        .expect("run stack sweep --emit-jobs");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let lines: Vec<String> = read(&jobs).lines().map(str::to_string).collect();
    assert_eq!(lines.len(), 2);
    assert!(!out.join("runs/0001.json").exists(), "emitting runs nothing");
    // Only the first job is run (as a cluster would, by a shell); the merge counts the other as
    // not made.
    let status = Command::new("sh").args(["-c", &lines[0]]).status().unwrap();
    assert!(status.success());
    let merged = dir.join("merged");
    let output = stack()
        .args(["sweep", "merge", out.to_str().unwrap(), "--out", merged.to_str().unwrap()])
        .output()
        .expect("run stack sweep merge");
    assert_eq!(output.status.code(), Some(1), "a run not made is an error");
    let results: Value = serde_json::from_str(&read(&merged.join("results.json"))).unwrap();
    assert_eq!(results["totals"]["runs"], 2);
    assert_eq!(results["totals"]["error"], 1);
    assert_eq!(results["runs"][0]["summary"]["scenario"], "stand#0001");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// SIGTERM to the sweep alone (as a service manager or `kill PID` sends it): the run in progress
/// is stopped with it instead of running on orphaned, no further run starts, and the sweep
/// exits 1 saying so, its report written for the runs made; nothing is left behind.
#[test]
fn a_terminated_sweep_stops_its_runs_and_starts_no_more() {
    let dir = temp_dir("sweep_term");
    let base = repo_root().join("scenarios/stand.toml");
    // Three 30 s stands one after the other: the first runs for seconds of wall time.
    let grid = dir.join("grid.toml");
    std::fs::write(
        &grid,
        format!(
            "description = \"terminated\"\n[axes]\nscenario = [\"{}\"]\nduration = [30.0]\n\"sensors.latency_cycles\" = [0, 1, 2]\n",
            base.display()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let sweep = stack()
        .args(["sweep", "--grid", grid.to_str().unwrap(), "--jobs", "1", "--out", out.to_str().unwrap()])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn stack sweep");
    let first = format!("sw{}x0001", sweep.id());
    // The run's stack and its three processes.
    wait_for_processes(&first, 4, "the first run");
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(sweep.id() as libc::pid_t, libc::SIGTERM) };
    let output = sweep.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("interrupted by signal 15 after 0 of 3 runs"), "{stderr}");
    assert!(processes_of(&first).is_empty(), "the run outlived its sweep: {:?}", processes_of(&first));
    assert_no_resources_left(&first);
    let s: Value = serde_json::from_str(&read(&out.join("runs/0001.json"))).expect("the stopped run's summary");
    assert!(faults(&s).iter().any(|f| f.starts_with("stack: interrupted by signal 15")), "{:?}", faults(&s));
    for id in ["0002", "0003"] {
        assert!(!out.join(format!("runs/{id}.log")).exists(), "run {id} started after the signal");
    }
    assert!(out.join("results.json").exists(), "the report of the runs made");
    std::fs::remove_dir_all(&dir).unwrap();
}
