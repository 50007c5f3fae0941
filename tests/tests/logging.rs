//! MCAP logging end to end: every sample of every stream reaches the file, the file is finalized
//! on every exit path, and the standard (Python) MCAP reader reads it.

use std::process::Command;
use std::time::Duration;

use stack_tests::*;

fn topic_counts(mcap: &std::path::Path) -> serde_json::Value {
    // The MCAP project's own Python reader: an independent implementation of the format.
    let script = r#"
import json, sys, collections
from mcap.reader import make_reader
counts = collections.Counter()
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    assert summary is not None, "no summary: the file was not finalized"
    compressions = sorted({c.compression for c in summary.chunk_indexes})
    encodings = sorted({ch.message_encoding for ch in summary.channels.values()})
    schemas = sorted({s.encoding for s in summary.schemas.values()})
    for schema, channel, message in reader.iter_messages():
        json.loads(message.data)
        counts[channel.topic] += 1
print(json.dumps({"counts": counts, "compressions": compressions, "encodings": encodings, "schemas": schemas}))
"#;
    let out = Command::new("python3").arg("-c").arg(script).arg(mcap).output().expect("python3");
    assert!(
        out.status.success(),
        "the Python mcap reader (pip install mcap zstandard; cargo xtask test installs it) failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_logged_lockstep_run_holds_every_sample_and_reads_back() {
    let dir = temp_dir("log_lockstep");
    let domain = domain("log_lockstep");
    let scenario = write_scenario(&dir, "log", "name = \"log\"\nduration = 4.0\nmode = \"lockstep\"\n");
    let mcap = dir.join("run.mcap");
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).unwrap();
    assert_eq!(s["logger_dropped"], 0);
    assert_eq!(s["heap_allocations_in_loop"], 0, "the logger connected before the loop started");
    let py = topic_counts(&mcap);
    for topic in ["/telemetry", "/sensors", "/commands", "/ground_truth", "/hal_status"] {
        assert_eq!(py["counts"][topic], 800, "{topic}: every one of the 800 samples");
    }
    assert_eq!(py["compressions"], serde_json::json!(["zstd"]));
    assert_eq!(py["encodings"], serde_json::json!(["json"]));
    assert_eq!(py["schemas"], serde_json::json!(["jsonschema"]));
    // Our own reader agrees, and the content is the run's.
    let messages = tools_read(&mcap);
    let telemetry = &messages["/telemetry"];
    assert_eq!(telemetry.len(), 800);
    for (k, t) in telemetry.iter().enumerate() {
        assert_eq!(t["cycle"], k as u64, "in order, no gap");
    }
    let last = telemetry.last().unwrap();
    assert!((last["com"][2].as_f64().unwrap() - 0.78).abs() < 0.05, "a standing CoM height: {}", last["com"]);
    // The log says which run it is.
    let run = tools::logger::read_run_metadata(&mcap).expect("the log's run metadata");
    assert_eq!(run.get("scenario").map(String::as_str), Some("log"), "{run:?}");
    assert_eq!(run.get("generator").map(String::as_str), Some("standing"), "{run:?}");
    assert_eq!(run.get("mode").map(String::as_str), Some("lockstep"), "{run:?}");
    assert_no_resources_left(&domain);
}

fn tools_read(mcap: &std::path::Path) -> std::collections::BTreeMap<String, Vec<serde_json::Value>> {
    tools::logger::read_json_messages(mcap).expect("our reader reads our file")
}

#[test]
fn the_log_is_finalized_when_the_stack_is_interrupted() {
    let dir = temp_dir("log_sigint");
    let domain = domain("log_sigint");
    let scenario = write_scenario(&dir, "log", "name = \"log\"\nduration = 30.0\nmode = \"realtime\"\n");
    let mcap = dir.join("run.mcap");
    let child = stack_command(&scenario, &dir.join("summary.json"), &domain)
        .arg("--log")
        .arg(&mcap)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let output = child.wait_with_output().unwrap();
    assert_eq!(output.status.code(), Some(1));
    let s = read_summary(&dir.join("summary.json")).unwrap();
    assert_eq!(s["logger_dropped"], 0, "real time, 200 Hz: nothing lost");
    let cycles = s["cycles"].as_u64().unwrap();
    let py = topic_counts(&mcap);
    assert_eq!(py["counts"]["/telemetry"].as_u64().unwrap(), cycles, "the log holds every cycle up to the stop");
    assert_no_resources_left(&domain);
}

#[test]
fn the_log_is_finalized_when_a_process_dies() {
    let dir = temp_dir("log_kill");
    let domain = domain("log_kill");
    let scenario = write_scenario(
        &dir,
        "log",
        "name = \"log\"\nduration = 5.0\nmode = \"lockstep\"\n[faults]\nkill_rt_loop_at = 2.0\n",
    );
    let mcap = dir.join("run.mcap");
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    assert_eq!(output.status.code(), Some(1));
    let py = topic_counts(&mcap);
    let telemetry = py["counts"]["/telemetry"].as_u64().unwrap();
    assert!(telemetry >= 390, "the log is complete up to the fault at 2 s: {telemetry} cycles");
    assert_no_resources_left(&domain);
}

#[test]
fn the_figures_of_a_log_are_rendered_as_png_and_svg() {
    let dir = temp_dir("plot");
    let domain = domain("plot");
    let scenario = write_scenario(
        &dir,
        "plot",
        "name = \"plot\"\nduration = 3.0\nmode = \"lockstep\"\n[[push]]\nt = 1.0\nforce = [0.0, 50.0, 0.0]\nduration = 0.1\nlink = \"BODY\"\n",
    );
    let mcap = dir.join("run.mcap");
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let figures = dir.join("figures");
    let output =
        Command::new(bin_dir().join("stack")).arg("plot").arg(&mcap).arg("--out").arg(&figures).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    for stem in [
        "zmp_dcm_sagittal",
        "zmp_dcm_lateral",
        "top_view",
        "foot_forces",
        "com_height",
        "compute_histogram",
        "deadline_misses",
    ] {
        let png = std::fs::read(figures.join(format!("{stem}.png"))).unwrap_or_else(|_| panic!("{stem}.png"));
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png is a PNG");
        // IHDR: width and height, big-endian, at bytes 16..24.
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 1100);
        assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 600);
        let svg = std::fs::read_to_string(figures.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("polyline"), "{stem}.svg has lines");
    }
    assert_no_resources_left(&domain);
}

#[test]
fn a_missing_log_is_a_clear_error() {
    let output = Command::new(bin_dir().join("stack"))
        .args(["plot", "/nonexistent/run.mcap", "--out", "/tmp/x"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("/nonexistent/run.mcap") && !stderr.contains("panicked"), "{stderr}");
}
