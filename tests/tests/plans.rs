//! Footstep plans as HRP users write them, end to end (issue 15): any initial stance (the HAL
//! places the robot standing on the plan's first two contacts), plans starting with either foot,
//! turning in place, lipm_walking_controller's keys and YAML files, the shipped plans; and bad
//! plans refused before anything starts. Lockstep, noisy sensors, the real processes.

use std::path::{Path, PathBuf};

use serde_json::Value;
use stack_tests::*;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Runs `scenario` (a path): the run succeeded, its loop did not allocate, nothing was left.
fn run_scenario(scenario: &Path, test: &str) -> Value {
    let dir = temp_dir(test);
    let domain = domain(test);
    let output = stack_command(scenario, &dir.join("summary.json"), &domain).output().expect("run stack");
    assert!(output.status.success(), "{}: {}", scenario.display(), String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).expect("summary written");
    assert_eq!(s["heap_allocations_in_loop"], 0, "{}", scenario.display());
    assert_no_resources_left(&domain);
    s
}

fn walking(name: &str) -> PathBuf {
    repo_root().join("scenarios/walking").join(name)
}

/// Every step, no fall, no link but the soles touching the scene, the feet within 5 cm of the
/// goal (the plan's final stance midpoint, in the plan's frame, which is the world's).
fn assert_walked(s: &Value, steps: u64, goal: [f64; 2]) {
    assert_eq!(s["fell"], false, "{:?}", faults(s));
    assert_eq!(s["steps_planned"], steps);
    assert_eq!(s["steps_completed"], steps, "{:?}", faults(s));
    let g = &s["processes"]["rt_loop"]["walking"]["goal"];
    assert!((f(&g[0]) - goal[0]).abs() < 1e-3 && (f(&g[1]) - goal[1]).abs() < 1e-3, "goal {g}");
    let (ex, ey) = feet_from_goal(s);
    assert!(ex.abs() <= 0.05 && ey.abs() <= 0.05, "final feet {ex:+.3}, {ey:+.3} m from the goal");
    assert_eq!(s["goal_reached"], true);
    assert_eq!(s["body_contact_periods"], 0, "{}", s["first_body_contact"]);
}

#[test]
fn the_2m_walk_from_a_wide_stance_starting_with_the_right_foot_reaches_its_goal() {
    let s = run_scenario(&walking("walk_wide_stance_lmpc.toml"), "plan_wide");
    assert_walked(&s, 11, [2.0, 0.0]);
}

#[test]
fn the_2m_walk_from_a_displaced_and_turned_stance_reaches_its_goal() {
    // Initial stance midpoint at (0.5, -0.3), facing 0.4 rad: the goal is 2 m along that heading.
    let s = run_scenario(&walking("walk_yawed_stance_lmpc.toml"), "plan_yawed");
    let (c, sn) = (0.4f64.cos(), 0.4f64.sin());
    assert_walked(&s, 11, [0.5 + 2.0 * c, -0.3 + 2.0 * sn]);
    // The HAL placed the robot there: the first ground-truth base is beside the stance midpoint.
    let start = &s["processes"]["hal"]["initial_base_position"];
    let d = ((f(&start[0]) - 0.5).powi(2) + (f(&start[1]) + 0.3).powi(2)).sqrt();
    assert!(d < 0.05, "the robot started at {start}");
}

#[test]
fn a_quarter_turn_in_place_ends_facing_its_goal() {
    let s = run_scenario(&walking("turn_in_place_lmpc.toml"), "plan_turn");
    assert_walked(&s, 12, [0.0, 0.0]);
}

#[test]
fn the_shipped_lipm_style_plans_walk_stepping_in_place_backward_and_kajitas_walk() {
    let s = run_scenario(&walking("stepping_in_place_lmpc.toml"), "plan_ashibumi");
    assert_walked(&s, 10, [0.0, 0.0]);
    let s = run_scenario(&walking("walk_backward_lmpc.toml"), "plan_backward");
    assert_walked(&s, 6, [-0.75, 0.0]);
    let s = run_scenario(&walking("kajita_2010_lmpc.toml"), "plan_kajita");
    assert_walked(&s, 9, [1.975, 0.0]);
}

/// The shipped staircase plan with every contact on the stairs moved `dx` forward.
fn staircase_moved(dx: f64) -> String {
    let plan = std::fs::read_to_string(repo_root().join("plans/hrp4_staircase.toml")).unwrap();
    let mut shifted = String::new();
    for line in plan.lines() {
        match line.strip_prefix("position = [").and_then(|r| r.strip_suffix(']')) {
            Some(v) => {
                let p: Vec<f64> = v.split(',').map(|x| x.trim().parse().unwrap()).collect();
                let x = if p[2] > 0.0 { p[0] + dx } else { p[0] };
                shifted.push_str(&format!("position = [{x}, {}, {}]\n", p[1], p[2]));
            }
            None => shifted.push_str(&format!("{line}\n")),
        }
    }
    shifted
}

#[test]
fn the_staircase_is_climbed_from_a_wide_stance_and_with_its_soles_on_the_tread_centres() {
    let s = run_scenario(&walking("stairs_wide_lmpc.toml"), "plan_stairs_wide");
    assert_walked(&s, 10, [1.21, 0.0]);
    assert!((f(&s["final_base_position"][2]) - 1.67).abs() < 0.03, "{}", s["final_base_position"]);
    // The shipped staircase has its heels 2 cm from the nosings (the back end of the band that
    // validation allows); with every tread's contacts 2 cm further forward the soles are on the
    // tread centres, the toes 4 cm from the risers (the front end of the band): climbed without
    // a knee touching a nosing (the plan's 0.2 rad torso pitch), also with one and two cycles of
    // sensor latency (with them 3.5 cm touched: docs/plans.md).
    let dir = temp_dir("plan_stairs_forward");
    std::fs::write(dir.join("stairs.toml"), staircase_moved(0.02)).unwrap();
    let base = std::fs::read_to_string(walking("stairs_lmpc.toml")).unwrap();
    let base = base.replace("../../plans/hrp4_staircase.toml", "stairs.toml");
    assert!(base.contains("\n[sensors]\n"), "{base}");
    for latency in [0, 1, 2] {
        let text = base.replace("\n[sensors]\n", &format!("\n[sensors]\nlatency_cycles = {latency}\n"));
        let scenario = write_scenario(&dir, &format!("s{latency}"), &text);
        let s = run_scenario(&scenario, &format!("plan_stairs_forward_run{latency}"));
        assert_walked(&s, 10, [1.23, 0.0]);
    }
}

#[test]
fn a_stair_plan_off_its_treads_is_refused_naming_the_contact_and_the_clearance() {
    let stairs = "[scene]\nkind = \"stairs\"\nrise = 0.185\ntread = 0.24\nsteps = 5\nstart_x = 0.15\n";
    // The band's two ends validate.
    for (test, dx) in [("stairs_band_back", 0.0), ("stairs_band_front", 0.02)] {
        let (scenario, _dir) = scenario_with_plan(test, Some(("p.toml", &staircase_moved(dx))), "p.toml", stairs);
        let out = std::process::Command::new(bin_dir().join("stack")).arg("validate").arg(&scenario).output().unwrap();
        assert!(out.status.success(), "{test}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let refused_on_stairs = |test: &str, plan: &str, scene: &str, expected: &[&str]| {
        let err = refused_in(test, Some(("p.toml", plan)), "p.toml", scene);
        for e in expected {
            assert!(err.contains(e), "{test}: {e:?} missing from {err}");
        }
    };
    // Just outside it: the heel 1.5 cm from the nosing, the toe 3.5 cm from the riser.
    refused_on_stairs(
        "stairs_heel",
        &staircase_moved(-0.005),
        stairs,
        &["contact[2].position", "left sole's heel is 0.015 m from the nosing of tread 1", "at least 0.02 m"],
    );
    refused_on_stairs(
        "stairs_toe",
        &staircase_moved(0.025),
        stairs,
        &["contact[2].position", "left sole's toe is 0.035 m from the riser above tread 1", "at least 0.04 m"],
    );
    // A contact between two treads' heights, and one beyond the staircase's width.
    let plan = staircase_moved(0.0);
    refused_on_stairs(
        "stairs_height",
        &plan.replacen("position = [0.25, 0.0685, 0.185]", "position = [0.25, 0.0685, 0.2]", 1),
        stairs,
        &["contact[2].position", "height 0.200 m is not a tread"],
    );
    refused_on_stairs(
        "stairs_width",
        &plan.replacen("position = [0.25, 0.0685, 0.185]", "position = [0.25, 0.11, 0.185]", 1),
        &format!("{stairs}width = 0.3\n"),
        &["contact[2].position", "left sole spans y in [0.082, 0.158] m, beyond the staircase's width"],
    );
}

#[test]
fn plans_read_from_a_lipm_walking_controller_yaml_file_walk() {
    let s = run_scenario(&walking("lipm_yaml_walk_lmpc.toml"), "plan_yaml");
    assert_walked(&s, 6, [1.0, 0.0]);
    let s = run_scenario(&walking("lipm_yaml_turned_foot_guided.toml"), "plan_yaml_turned");
    assert_walked(&s, 3, [0.232, 0.0465]);
}

/// A scenario with `plan` (written beside it from `plan_file` when given) and the scenario text
/// `extra` (sections after the top-level keys), in the test's directory (removed with it).
fn scenario_with_plan(test: &str, plan_file: Option<(&str, &str)>, plan: &str, extra: &str) -> (PathBuf, TempDir) {
    let dir = temp_dir(test);
    if let Some((name, text)) = plan_file {
        std::fs::write(dir.join(name), text).unwrap();
    }
    let scenario = write_scenario(
        &dir,
        "s",
        &format!("name = \"t\"\nduration = 2.0\nmode = \"lockstep\"\nstabilizer = \"dcm\"\nplan = {plan:?}\n{extra}"),
    );
    (scenario, dir)
}

/// `stack validate` on a scenario with `plan`: exit 2 and the error text.
fn refused(test: &str, plan_file: Option<(&str, &str)>, plan: &str) -> String {
    refused_in(test, plan_file, plan, "")
}

/// [`refused`] with the scenario text `extra`; `stack run` refuses it too, starting nothing.
fn refused_in(test: &str, plan_file: Option<(&str, &str)>, plan: &str, extra: &str) -> String {
    let (scenario, _dir) = scenario_with_plan(test, plan_file, plan, extra);
    for command in ["validate", "run"] {
        let out = std::process::Command::new(bin_dir().join("stack")).arg(command).arg(&scenario).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{command}: {}", String::from_utf8_lossy(&out.stderr));
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(!err.contains("panicked"), "{err}");
        if command == "run" {
            assert!(err.contains("nothing was started"), "{err}");
            continue;
        }
        return err;
    }
    unreachable!()
}

fn stance_plan(left_y: f64, right_y: f64, left_x: f64) -> String {
    format!(
        "[[contact]]\nfoot = \"left\"\nposition = [{left_x}, {left_y}, 0.0]\n\
         [[contact]]\nfoot = \"right\"\nposition = [0.0, {right_y}, 0.0]\n\
         [[contact]]\nfoot = \"left\"\nposition = [0.2, 0.09, 0.0]\n"
    )
}

#[test]
fn bad_plans_are_refused_before_anything_starts_naming_the_file_and_the_key() {
    let e = refused("plan_overlap", Some(("p.toml", &stance_plan(0.02, -0.02, 0.05))), "p.toml");
    assert!(e.contains("p.toml") && e.contains("contact[1].position") && e.contains("overlap"), "{e}");
    let e = refused("plan_wide", Some(("p.toml", &stance_plan(0.3, -0.3, 0.0))), "p.toml");
    assert!(e.contains("p.toml") && e.contains("contact[1].position") && e.contains("allowed ["), "{e}");
    let yaml = std::fs::read_to_string(repo_root().join("plans/lipm/LIPMWalking.yaml")).unwrap();
    let e = refused(
        "plan_surface",
        Some(("L.yaml", &yaml.replacen("surface: LeftFootCenter", "surface: LeftGripper", 1))),
        "L.yaml#hrp4/walk_forward_1m",
    );
    assert!(e.contains("L.yaml") && e.contains("plans.hrp4.walk_forward_1m.contacts[1].surface"), "{e}");
    assert!(e.contains("LeftGripper"), "{e}");
    let e = refused("plan_name", Some(("L.yaml", &yaml)), "L.yaml#hrp4/moonwalk");
    assert!(e.contains("L.yaml") && e.contains("plans.hrp4.moonwalk") && e.contains("walk_forward_1m"), "{e}");
}

#[test]
fn stack_plan_convert_writes_the_toml_of_a_yaml_plan_which_reads_back_the_same() {
    let dir = temp_dir("plan_convert");
    let out = dir.join("plan.toml");
    let reference = repo_root().join("plans/lipm/LIPMWalking.yaml#hrp4/custom_forward");
    let run = std::process::Command::new(bin_dir().join("stack"))
        .args(["plan", "convert"])
        .arg(&reference)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("warning") && err.contains("no distance"), "{err}");
    let config = robot_model::RobotConfig::hrp4c_defaults().unwrap();
    let model = config.load_model().unwrap();
    let (original, _) = robot_model::footstep_plan::Plan::load(&reference, &model, &config).unwrap();
    let converted = robot_model::footstep_plan::Plan::from_file(&out, &model, &config).unwrap();
    assert_eq!(converted.contacts, original.contacts);
    assert_eq!(converted.steps(), original.steps());
    assert_eq!(converted.mpc, original.mpc);
    assert_eq!(converted.contacts.len(), 2 + 6, "1 m in 0.2 m steps, generated");
}
