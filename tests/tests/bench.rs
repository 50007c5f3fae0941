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
