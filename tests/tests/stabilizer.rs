//! End to end with the DCM stabilizer on the MuJoCo plant, lockstep, sensor noise on: the
//! scenarios of `scenarios/` that the README's figures come from.
//!
//! The lockstep deadline-miss count is not asserted here: it is the cycle's thread CPU time, and
//! on a virtual machine a vCPU stall inside a cycle is accounted to it; the budgets are checked by
//! the benchmarks instead. Heap allocations in the loop are asserted (zero).

use serde_json::Value;
use stack_tests::*;

fn run_shipped(scenario: &str, test: &str) -> Value {
    let dir = temp_dir(test);
    let domain = domain(test);
    let path = repo_root().join("scenarios").join(scenario);
    let (output, summary) = run_stack(&path, &dir, &domain);
    assert!(output.status.success(), "{scenario}: {}", String::from_utf8_lossy(&output.stderr));
    let s = summary.expect("summary written");
    assert_eq!(s["heap_allocations_in_loop"], 0, "{scenario}");
    assert_no_resources_left(&domain);
    s
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn standing_twenty_seconds_with_noise_keeps_the_dcm_within_five_millimetres() {
    let s = run_shipped("stand_dcm_noise.toml", "stand_noise");
    assert_eq!(s["fell"], false);
    assert_eq!(s["cycles"], 4000);
    let rms = f(&s["dcm_error_rms_m"]);
    assert!(rms < 0.005, "DCM error RMS {rms} m");
    assert_eq!(f(&s["zmp_saturation_ratio"]), 0.0, "standing never needs the support edge");
    assert!(faults(&s).is_empty(), "{:?}", faults(&s));
}

#[test]
fn a_heavier_robot_with_its_com_off_the_model_still_stands_with_a_bounded_dcm_error() {
    let s = run_shipped("model_mismatch_dcm.toml", "mismatch");
    assert_eq!(s["fell"], false);
    // Measured 8.5 mm RMS, 15 mm max: the model's CoM is 2 cm off, the error stays bounded.
    assert!(f(&s["dcm_error_max_m"]) < 0.03, "DCM error max {}", s["dcm_error_max_m"]);
    assert!(f(&s["dcm_error_rms_m"]) < 0.015, "DCM error RMS {}", s["dcm_error_rms_m"]);
}

#[test]
fn com_admittance_takes_the_measured_zmp_off_the_support_edge_after_a_push() {
    // Figure 1 of the stair-climbing talk, standing version: same push, same seed.
    let without = run_shipped("figure1_no_com_admittance.toml", "fig1_without");
    let with = run_shipped("figure1_com_admittance.toml", "fig1_with");
    assert_eq!(without["fell"], false);
    assert_eq!(with["fell"], false);
    let (a, b) = (f(&without["zmp_saturation_ratio"]), f(&with["zmp_saturation_ratio"]));
    // Measured 0.19 without, 0.15 with.
    assert!(a > 0.1, "without CoM admittance the ZMP saturates ({a})");
    assert!(b < 0.9 * a, "with A_c = 20 Hz^2 the saturation ratio drops by more than 10%: {a} -> {b}");
}

/// Runs `stack push-limit` on a shipped scenario (1 N s resolution), the report into `json`.
fn run_push_limit(
    scenario: &str,
    direction: &str,
    low: f64,
    high: f64,
    json: &std::path::Path,
) -> std::process::Output {
    std::process::Command::new(bin_dir().join("stack"))
        .arg("push-limit")
        .arg(repo_root().join("scenarios").join(scenario))
        .args(["--direction", direction, "--resolution", "1.0"])
        .args(["--low", &low.to_string(), "--high", &high.to_string()])
        .arg("--json")
        .arg(json)
        .output()
        .expect("run stack push-limit")
}

/// `stack push-limit` from `low`: fails (not bracketed) if `low` is not survived.
fn push_limit(scenario: &str, direction: &str, low: f64, high: f64) -> Value {
    let dir = temp_dir(&format!("push_limit_{direction}_{}", scenario.replace('.', "_")));
    let json = dir.join("limit.json");
    let output = run_push_limit(scenario, direction, low, high, &json);
    assert!(output.status.success(), "{scenario} {direction}: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&std::fs::read(&json).expect("report written")).expect("report is JSON")
}

#[test]
fn the_dcm_stabilizer_survives_pushes_just_below_its_measured_limits() {
    // Limits measured with `stack push-limit` (0.1 s at the waist, t = 1 s; README): forward
    // 16.1 N s, left 18.4 N s (0.16 N s resolution, 2026-12-15). Floors just below them.
    // The search's report is checked against runs of its own: the limit it names is survived and
    // the next impulse it names is not, each in a plain `stack run` with that push.
    for (direction, floor) in [("forward", 15.0), ("left", 17.5)] {
        let r = push_limit("push_recovery_dcm.toml", direction, floor, 30.0);
        let (survived, fallen) = (f(&r["largest_survived_ns"]), f(&r["smallest_fallen_ns"]));
        assert!(fallen - survived <= 1.0 + 1e-9, "{direction}: bracket {survived}..{fallen}");
        assert_eq!(
            pushed_run("push_recovery_dcm.toml", direction, survived, "")["fell"],
            false,
            "{direction} {survived}"
        );
        assert_eq!(pushed_run("push_recovery_dcm.toml", direction, fallen, "")["fell"], true, "{direction} {fallen}");
    }
}

/// A plain run of a shipped push-recovery scenario with one push of `impulse` [N s] for 0.1 s at
/// the waist at t = 1 s, as `stack push-limit` applies it, and the scenario keys `extra`;
/// returns the summary.
fn pushed_run(scenario: &str, direction: &str, impulse: f64, extra: &str) -> Value {
    let base = std::fs::read_to_string(repo_root().join("scenarios").join(scenario)).expect("the scenario");
    let force = impulse / 0.1;
    let vector = match direction {
        "forward" => [force, 0.0, 0.0],
        "left" => [0.0, force, 0.0],
        other => panic!("direction {other}"),
    };
    let stem = scenario.trim_end_matches(".toml").trim_start_matches("push_recovery_");
    let tuned = if extra.is_empty() { "" } else { "_tuned" };
    let tag = format!("pushed_{stem}{tuned}_{direction}_{}", (impulse * 1000.0).round() as u64);
    let dir = temp_dir(&tag);
    let text = format!(
        "{base}\n[[push]]\nt = 1.0\nforce = [{}, {}, {}]\nduration = 0.1\nlink = \"BODY\"\n{extra}",
        vector[0], vector[1], vector[2]
    );
    let path = write_scenario(&dir, "pushed", &text);
    let (output, s) = run_stack(&path, &dir, &domain(&tag));
    s.unwrap_or_else(|| panic!("{tag}: no summary: {}", String::from_utf8_lossy(&output.stderr)))
}

/// `stack push-limit --scan`: every impulse at the step, in order, each a trial whose outcome a
/// plain run with that push reproduces; the report's `holds_up_to_ns` is the last before the
/// first fall (standing, forward: 10 N s held, 20 and 30 fall; the limit is 15.9).
#[test]
fn a_push_limit_scan_runs_every_impulse_and_reports_the_first_fall() {
    let dir = temp_dir("push_limit_scan");
    let json = dir.join("scan.json");
    let output = std::process::Command::new(bin_dir().join("stack"))
        .arg("push-limit")
        .arg(repo_root().join("scenarios/push_recovery_dcm.toml"))
        .args(["--direction", "forward", "--low", "0", "--high", "30", "--scan", "10", "--json"])
        .arg(&json)
        .output()
        .expect("run stack push-limit --scan");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let r: Value = serde_json::from_slice(&std::fs::read(&json).expect("report written")).expect("JSON");
    let trials: Vec<(f64, bool)> =
        r["trials"].as_array().expect("trials").iter().map(|t| (f(&t["impulse_ns"]), t["survived"] == true)).collect();
    assert_eq!(trials.iter().map(|t| t.0).collect::<Vec<_>>(), vec![10.0, 20.0, 30.0], "{r}");
    for &(impulse, survived) in &trials[..2] {
        assert_eq!(pushed_run("push_recovery_dcm.toml", "forward", impulse, "")["fell"], !survived, "{impulse} N s");
    }
    assert_eq!(trials.iter().map(|t| t.1).collect::<Vec<_>>(), vec![true, false, false], "{r}");
    assert_eq!((f(&r["holds_up_to_ns"]), f(&r["largest_survived_ns"])), (10.0, 10.0));
    assert_eq!(r["fallen_ns"], serde_json::json!([20.0, 30.0]));
}

/// `--resolution` is the bisection's: given with `--scan`, the command is refused before any trial.
#[test]
fn a_push_limit_scan_refuses_a_resolution() {
    let output = std::process::Command::new(bin_dir().join("stack"))
        .arg("push-limit")
        .arg(repo_root().join("scenarios/push_recovery_dcm.toml"))
        .args(["--scan", "1", "--resolution", "0.5"])
        .output()
        .expect("run stack push-limit");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--scan") && stderr.contains("--resolution"), "{stderr}");
}

#[test]
fn without_a_stabilizer_the_sagittal_push_limit_is_lower() {
    // Measured 12.5 N s without, 15.9 with: the search from 15 N s must find 15 already fatal.
    let dir = temp_dir("push_limit_none");
    let output = run_push_limit("push_recovery_none.toml", "forward", 15.0, 30.0, &dir.join("limit.json"));
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("already falls at --low 15"), "{stderr}");
}

#[test]
fn the_vhip_stabilizer_stands_with_noise_and_survives_pushes_below_its_limits() {
    let s = run_shipped("stand_vhip_noise.toml", "stand_vhip");
    assert_eq!(s["fell"], false);
    assert_eq!(s["stabilizer"], "vhip");
    let rms = f(&s["dcm_error_rms_m"]);
    assert!(rms < 0.005, "DCM error RMS {rms} m");
    // Measured with `stack push-limit` (0.16 N s resolution, 2026-12-15): forward 16.1 N s, left
    // 18.4 N s, as the DCM stabilizer.
    // The search fails unless the floor is survived; its limit is then checked by plain runs.
    for (direction, floor) in [("forward", 15.5), ("left", 17.5)] {
        let r = push_limit("push_recovery_vhip.toml", direction, floor, 30.0);
        let (survived, fallen) = (f(&r["largest_survived_ns"]), f(&r["smallest_fallen_ns"]));
        assert_eq!(
            pushed_run("push_recovery_vhip.toml", direction, survived, "")["fell"],
            false,
            "{direction} {survived}"
        );
        assert_eq!(pushed_run("push_recovery_vhip.toml", direction, fallen, "")["fell"], true, "{direction} {fallen}");
    }
}

#[test]
fn standing_the_height_strategy_survives_a_forward_push_the_3d_law_does_not() {
    // 16.2 N s forward at the waist, between the two limits (`stack push-limit`, 0.1 N s
    // resolution, 2026-12-23, with the soles that hold of docs/robustness.md cause 11): the DCM
    // stabilizer's is 15.8 N s, the 4D law's with the height strategy (the CoM height target
    // moved by its vertical acceleration, the vertical DCM row light) 16.4 N s. With the creeping
    // soles before they were 16.1 and 16.9, and this test pushed 16.6 N s. [tuning] reason: the
    // height strategy is not the robot's default (it loses the VHIP staircase,
    // docs/stabilizers.md); this is what it does standing.
    let s = pushed_run("push_recovery_dcm.toml", "forward", 16.2, "");
    assert_eq!(s["fell"], true, "the 3D law falls at 16.2 N s");
    let s = pushed_run(
        "push_recovery_vhip.toml",
        "forward",
        16.2,
        "\n[tuning.vhip]\nheight_strategy = true\nw_dcm = [1.0, 1.0, 1e-3]\n",
    );
    assert_eq!(s["fell"], false, "the height strategy survives 16.2 N s: {s}");
    assert_eq!(s["stabilizer"], "vhip");
}
