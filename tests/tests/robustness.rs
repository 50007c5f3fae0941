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

/// The walk stayed up, completed its `steps` and reached its goal.
fn assert_reached_goal(s: &Value, steps: u64) {
    assert_eq!(s["fell"], false, "{:?}", faults(s));
    assert_eq!(s["steps_completed"], steps, "{:?}", faults(s));
    assert_eq!(s["goal_reached"], true, "final soles {} from the goal", s["goal_offset_m"]);
}

fn run(name: &str, test: &str) -> Value {
    let scenario = repo_root().join("scenarios/robustness").join(name);
    let text = std::fs::read_to_string(&scenario).unwrap();
    assert!(
        !text.lines().any(|l| l.trim_start().starts_with("[tuning")),
        "{name}: the robot configuration's defaults, no per-scenario tuning"
    );
    run_scenario(&scenario, &temp_dir(test), test)
}

/// A full stack run of `scenario`, its summary in `dir`, in the test's own domain: it ends
/// cleanly, allocation-free in the loop, leaving no shared-memory resource behind.
fn run_scenario(scenario: &Path, dir: &Path, test: &str) -> Value {
    let domain = domain(test);
    let output = stack_command(scenario, &dir.join("summary.json"), &domain).output().expect("run stack");
    assert!(output.status.success(), "{}: {}", scenario.display(), String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).expect("summary written");
    assert_eq!(s["heap_allocations_in_loop"], 0);
    assert_no_resources_left(&domain);
    s
}

#[test]
fn the_2m_walk_onto_an_unseen_1cm_step_with_sensor_latency_completes_every_step() {
    // Every step, no fall, no body contact, the goal reached (it was missed 5 cm sideways
    // before the heading was observed: docs/robustness.md).
    let s = run("walk_unseen_step.toml", "robust_walk_step");
    assert_reached_goal(&s, 11);
    assert!(f(&s["final_base_position"][0]) > 1.9, "walked 2 m: {}", s["final_base_position"]);
    assert_eq!(s["body_contact_periods"], 0, "{}", s["first_body_contact"]);
}

#[test]
fn the_staircase_with_an_unseen_1cm_higher_landing_and_sensor_latency_is_climbed() {
    let s = run("stairs_unseen_step.toml", "robust_stairs_step");
    assert_reached_goal(&s, 10);
    assert_eq!(s["body_contact_periods"], 0, "{}", s["first_body_contact"]);
    let standing = f(&s["processes"]["hal"]["initial_base_position"][2]);
    let z = f(&s["final_base_position"][2]);
    assert!((z - (standing + 5.0 * 0.185 + 0.01)).abs() < 0.03, "final base height {z}");
}

#[test]
fn the_robot_configuration_climbs_every_step_on_servos_20_times_stiffer_with_two_cycles_of_latency() {
    // Every step, no fall, no link but the soles touching the stairs, the goal reached: with the
    // servos' reference stepped every period the support foot crept on these servos and the climb
    // ended about 6 cm sideways (docs/robustness.md, cause 7; docs/simulation.md).
    let s = run("stairs_stiff_servos_latency.toml", "robust_stairs_stiff");
    assert_reached_goal(&s, 10);
    assert_eq!(s["body_contact_periods"], 0, "{}", s["first_body_contact"]);
    let standing = f(&s["processes"]["hal"]["initial_base_position"][2]);
    let z = f(&s["final_base_position"][2]);
    assert!((z - (standing + 5.0 * 0.185)).abs() < 0.03, "on the top tread: final base height {z}");
}

#[test]
fn the_staircase_with_the_real_com_2cm_behind_the_models_is_climbed_after_the_com_calibration() {
    // Servos x20, two cycles of latency, 10 % more mass: it fell at the fifth step before the
    // calibration. The calibration must find the simulation's offset (2 cm behind, in the base's
    // frame; the mass scale moves no CoM) standing at start.
    let s = run("stairs_com_behind_stiff_servos.toml", "robust_stairs_com");
    let calibration = &s["processes"]["rt_loop"]["com_calibration"];
    assert_eq!(calibration["state"], "done", "{calibration}");
    let offset = [f(&calibration["offset_m"][0]), f(&calibration["offset_m"][1])];
    assert!(
        (offset[0] + 0.02).abs() < 0.005 && offset[1].abs() < 0.005,
        "found {offset:?}, the model error is [-0.02, 0]"
    );
    assert_reached_goal(&s, 10);
    assert_eq!(s["body_contact_periods"], 0, "{}", s["first_body_contact"]);
}

#[test]
fn the_2m_walk_on_stiff_servos_with_latency_and_model_error_completes_every_step_after_the_stiffness_probe() {
    // One of the CI corners; it fell at its fourth step with the force-difference admittance as
    // configured (the feet unloading in turn at about 15 Hz). The probe measures the legs about
    // six times stiffer than on the default servos, and the admittance is scaled to them.
    let s = run("walk_stiff_servos_latency_model_error.toml", "robust_walk_stiff");
    assert_reached_goal(&s, 11);
    let stiff = &s["processes"]["rt_loop"]["stiffness_probe"];
    assert_eq!(stiff["state"], "done", "{stiff}");
    // The same walk on the default servos: the probe measures them softer, by about six.
    let text =
        std::fs::read_to_string(repo_root().join("scenarios/robustness/walk_stiff_servos_latency_model_error.toml"))
            .unwrap()
            .replace("servo_stiffness_scale = 20.0", "servo_stiffness_scale = 1.0")
            .replace("\"../../plans/", &format!("\"{}/", repo_root().join("plans").display()));
    assert!(text.contains("servo_stiffness_scale = 1.0") && !text.contains("../../"), "{text}");
    let dir = temp_dir("robust_walk_soft");
    let scenario = write_scenario(&dir, "soft", &text);
    let soft = run_scenario(&scenario, &dir, "robust_walk_soft");
    let soft_probe = &soft["processes"]["rt_loop"]["stiffness_probe"];
    assert_eq!(soft_probe["state"], "done", "{soft_probe}");
    let ratio = f(&stiff["stiffness_n_per_m"]) / f(&soft_probe["stiffness_n_per_m"]);
    assert!((3.0..12.0).contains(&ratio), "stiff/soft legs: {ratio} ({stiff} vs {soft_probe})");
    assert_reached_goal(&soft, 11);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_2m_walk_on_a_floor_rolled_by_2_degrees_with_sensor_latency_completes_every_step() {
    // Every step, no fall, the goal reached (it was missed 14 cm sideways before the heading was
    // observed: docs/robustness.md).
    let s = run("walk_tilted_ground.toml", "robust_walk_tilt");
    assert_reached_goal(&s, 11);
    assert!(f(&s["final_base_position"][0]) > 1.9, "walked 2 m: {}", s["final_base_position"]);
}

#[test]
fn a_walk_halted_at_three_instants_of_its_single_supports_ends_standing() {
    // The pattern worker killed and not restarted: the walking preview runs out about 2 s later,
    // at 5.5, 6.7 and 7.4 s (the start, the start and the end of a single support; the kill lands
    // on a cycle that varies, by up to a replanning period). Each of these fell while halted
    // with the VHIP in one of the two measurements of `sweeps/halts.toml` made before a halt put
    // the swing foot down (docs/walking.md); every run must end standing, the walk stopped.
    let base = std::fs::read_to_string(repo_root().join("scenarios/walking/walk_forward_lmpc.toml")).unwrap();
    let plan = repo_root().join("plans/walk_forward_2m.toml");
    for (k, kill) in [3.5, 4.75, 5.5].into_iter().enumerate() {
        let test = format!("robust_halt{k}");
        let dir = temp_dir(&test);
        let text = base
            .replace("generator = \"lmpc\"", "generator = \"vhip\"")
            .replace("\"../../plans/walk_forward_2m.toml\"", &format!("{:?}", plan.display().to_string()))
            + &format!("\n[faults]\nkill_worker_at = {kill}\nworker_restart_after = 15.9\n");
        assert!(text.contains("generator = \"vhip\"") && text.contains("kill_worker_at"), "{text}");
        let scenario = write_scenario(&dir, "halt", &text);
        let s = run_scenario(&scenario, &dir, &test);
        let stopped = &s["processes"]["rt_loop"]["walking"]["walking_stopped_at_s"];
        assert!(f(stopped) > kill + 1.5, "kill at {kill}: the preview ran out and the walk stopped: {stopped}");
        assert_eq!(s["fell"], false, "kill at {kill}: stood while halted: {:?}", faults(&s));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
