//! Stepping to recover end to end (issue 22; docs/walking.md, "Stepping to recover"): a walk on
//! command pushed sideways in mid-swing, with and without moving the swing's landing; the real
//! processes over real shared memory, lockstep, noisy sensors, one cycle of latency. Its own test
//! binary: its four runs do not load the machine while `walking.rs`'s halt tests run (a halted
//! walk's resumption depends on when the restarted worker first answers).

use serde_json::Value;
use stack_tests::*;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Runs `command_push_lmpc.toml` with its push `force` [N] at `t` [s], stepping to recover or not
/// (`adjust_steps`), with the shipped robot configuration or `robot`: the summary.
fn run_pushed_walk(test: &str, t: f64, force: [f64; 3], adjust_steps: bool, robot: Option<&std::path::Path>) -> Value {
    let dir = temp_dir(test);
    let domain = domain(test);
    let base = repo_root().join("scenarios/walking/command_push_lmpc.toml");
    let text = std::fs::read_to_string(&base).expect("read the scenario");
    let plans = repo_root().join("plans");
    let text = text
        .replace("\"../../plans", &format!("\"{}", plans.display()))
        .replace("t = 5.9\nforce = [0.0, 85.0, 0.0]", &format!("t = {t}\nforce = {force:?}"));
    assert!(text.contains(&format!("force = {force:?}")), "the push was replaced");
    let mut text = format!("adjust_steps = {adjust_steps}\n{text}");
    if let Some(robot) = robot {
        text = format!("robot = {:?}\n{text}", robot.display().to_string());
    }
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).expect("write the scenario");
    let output = stack_command(&path, &dir.join("summary.json"), &domain).output().expect("run stack");
    assert!(output.status.success(), "{test}: {}", String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).expect("summary written");
    assert_eq!(s["heap_allocations_in_loop"], 0);
    assert_no_resources_left(&domain);
    s
}

#[test]
fn a_sideways_push_mid_swing_is_caught_by_moving_the_landing_and_falls_without() {
    // 10 N s leftwards in the left foot's swing (step 5), rightwards in the right foot's (step 6),
    // each 0.3 s into the 0.8 s single support (the test): beyond the ankles (`stack
    // push-limit` without stepping, 2026-12-23: 6.2 N s survived leftwards, 5.5 rightwards; with
    // it see docs/walking.md's map).
    for (t, force, name) in [(5.9, [0.0, 100.0, 0.0], "push_left"), (6.9, [0.0, -100.0, 0.0], "push_right")] {
        let s = run_pushed_walk(&format!("{name}_adjusted"), t, force, true, None);
        assert_walked_on_command(&s, 9, 1);
        let command = &s["processes"]["pattern_worker"]["command"];
        // A landing moved out the push's way (by 0.17 to 0.19 m).
        let moved = f(&command["landing_move_max_m"]);
        assert!(command["landing_moves"].as_u64().unwrap() >= 1 && moved > 0.05, "{name}: {command}");
        let soles = &s["processes"]["hal"]["final_sole_positions"];
        let mid_y = 0.5 * (f(&soles[0][1]) + f(&soles[1][1]));
        assert!(mid_y * force[1] > 0.0 && mid_y.abs() > 0.05, "{name}: the walk went on {mid_y:+.3} m aside");
        let s = run_pushed_walk(&format!("{name}_not_adjusted"), t, force, false, None);
        assert_eq!(s["fell"], true, "{name}: survived without stepping: the push does not prove the feature");
        assert_eq!(s["processes"]["pattern_worker"]["command"]["landing_moves"], 0);
    }
}

/// The shipped robot configuration with the walk's step timing fixed (`walk_command.step_retime`
/// `[0, 0]`), written into `dir`.
fn robot_with_fixed_timing(dir: &std::path::Path) -> std::path::PathBuf {
    let text = shipped_robot_config_text();
    assert!(!text.contains("[walk_command]"), "the shipped configuration sets its own walk_command");
    let path = dir.join("robot_fixed_timing.toml");
    std::fs::write(&path, format!("{text}\n[walk_command]\nstep_retime = [0.0, 0.0]\n")).expect("write it");
    path
}

#[test]
fn a_sideways_push_early_in_a_swing_is_caught_by_landing_sooner_and_falls_with_the_timing_fixed() {
    // 10 N s leftwards 0.1 s into the left foot's swing (step 5, from 5.605 s), rightwards 0.1 s
    // into the right foot's (step 6): with the timing fixed, moving the landing alone survives
    // 6.0 N s each way (`stack push-limit`, 2026-12-24; docs/walking.md, "Step timing").
    let dir = temp_dir("early_push_robot");
    let fixed = robot_with_fixed_timing(&dir);
    for (t, force, name) in [(5.705, [0.0, 100.0, 0.0], "early_left"), (6.705, [0.0, -100.0, 0.0], "early_right")] {
        let s = run_pushed_walk(&format!("{name}_retimed"), t, force, true, None);
        assert_walked_on_command(&s, 9, 1);
        let command = &s["processes"]["pattern_worker"]["command"];
        assert!(command["swings_retimed"].as_u64().unwrap() >= 1, "{name}: {command}");
        assert!(f(&command["retime_max_s"]) < -0.05, "{name}: landed sooner: {command}");
        let s = run_pushed_walk(&format!("{name}_fixed_timing"), t, force, true, Some(&fixed));
        assert_eq!(s["fell"], true, "{name}: survived with the timing fixed: the push does not prove the feature");
        assert_eq!(s["processes"]["pattern_worker"]["command"]["swings_retimed"], 0);
    }
}
