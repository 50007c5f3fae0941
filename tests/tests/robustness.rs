//! Walking and climbing in conditions other than those the controller was tuned in (issue 17),
//! end to end: the real processes, lockstep, noisy sensors, sensor latency, the robot
//! configuration's defaults (no `[tuning]`). The whole matrix is `stack sweep` on
//! `sweeps/robustness.toml` (docs/robustness.md); these are the cases that must hold on every run.

use std::path::Path;

use serde_json::Value;
use stack_tests::*;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn run(name: &str, test: &str) -> Value {
    let scenario = repo_root().join("scenarios/robustness").join(name);
    let text = std::fs::read_to_string(&scenario).unwrap();
    assert!(
        !text.lines().any(|l| l.trim_start().starts_with("[tuning")),
        "{name}: the robot configuration's defaults, no per-scenario tuning"
    );
    let dir = temp_dir(test);
    let domain = domain(test);
    let output = stack_command(Path::new(&scenario), &dir.join("summary.json"), &domain).output().expect("run stack");
    assert!(output.status.success(), "{name}: {}", String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).expect("summary written");
    assert_eq!(s["heap_allocations_in_loop"], 0);
    assert_no_resources_left(&domain);
    s
}

#[test]
fn the_2m_walk_onto_an_unseen_1cm_step_with_sensor_latency_completes_every_step() {
    // Every step, no fall, no body contact; the goal is missed sideways today (about 5 cm with
    // the LMPC since swing targets are bounded at 1.2 m/s; the matrix has foot-guided and VHIP
    // reaching it: docs/robustness.md), which this test does not hide: it asserts what holds.
    let s = run("walk_unseen_step.toml", "robust_walk_step");
    assert_eq!(s["fell"], false, "{:?}", faults(&s));
    assert_eq!(s["steps_completed"], 11, "{:?}", faults(&s));
    assert!(f(&s["final_base_position"][0]) > 1.9, "walked 2 m: {}", s["final_base_position"]);
    assert_eq!(s["body_contact_periods"], 0, "{}", s["first_body_contact"]);
}

#[test]
fn the_staircase_with_an_unseen_1cm_higher_landing_and_sensor_latency_is_climbed() {
    let s = run("stairs_unseen_step.toml", "robust_stairs_step");
    assert_eq!(s["fell"], false, "{:?}", faults(&s));
    assert_eq!(s["steps_completed"], 10, "{:?}", faults(&s));
    assert_eq!(s["goal_reached"], true, "final base {}", s["final_base_position"]);
    assert_eq!(s["body_contact_periods"], 0, "{}", s["first_body_contact"]);
    let standing = f(&s["processes"]["hal"]["initial_base_position"][2]);
    let z = f(&s["final_base_position"][2]);
    assert!((z - (standing + 5.0 * 0.185 + 0.01)).abs() < 0.03, "final base height {z}");
}

#[test]
fn the_robot_configuration_climbs_every_step_on_servos_20_times_stiffer_with_two_cycles_of_latency() {
    // Every step and no fall; the goal itself is missed today (the walk ends about 12 cm
    // sideways of it, the heading is not observed, and a knee brushes a nosing near the top:
    // docs/robustness.md), which this test does not hide: it asserts what holds.
    let s = run("stairs_stiff_servos_latency.toml", "robust_stairs_stiff");
    assert_eq!(s["fell"], false, "{:?}", faults(&s));
    assert_eq!(s["steps_completed"], 10, "{:?}", faults(&s));
    let standing = f(&s["processes"]["hal"]["initial_base_position"][2]);
    let z = f(&s["final_base_position"][2]);
    assert!((z - (standing + 5.0 * 0.185)).abs() < 0.03, "on the top tread: final base height {z}");
}

#[test]
fn the_2m_walk_on_a_floor_rolled_by_2_degrees_with_sensor_latency_completes_every_step() {
    // Every step and no fall; the goal is missed sideways (about 14 cm: the heading drifts
    // unobserved on the slope, docs/robustness.md).
    let s = run("walk_tilted_ground.toml", "robust_walk_tilt");
    assert_eq!(s["fell"], false, "{:?}", faults(&s));
    assert_eq!(s["steps_completed"], 11, "{:?}", faults(&s));
    assert!(f(&s["final_base_position"][0]) > 1.9, "walked 2 m: {}", s["final_base_position"]);
}
