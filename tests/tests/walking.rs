//! Walking end to end (issue 5): footstep plans, the worker's generators, the rt-loop's footstep
//! follower and stabilizer on the MuJoCo plant, lockstep, sensor noise on; the real processes over
//! real shared memory. Heap allocations in the loop are asserted (zero) on every run.

use serde_json::Value;
use stack_tests::*;

/// Runs a walk (with a log at `run.mcap` in the returned directory when `log`): the run
/// succeeded, its loop did not allocate, and it left no iceoryx2 resource behind.
fn run_checked(scenario: &str, test: &str, log: bool) -> (Value, TempDir) {
    let dir = temp_dir(test);
    let domain = domain(test);
    let path = repo_root().join("scenarios/walking").join(scenario);
    let mcap = dir.join("run.mcap");
    let mut command = stack_command(&path, &dir.join("summary.json"), &domain);
    if log {
        command.arg("--log").arg(&mcap);
    }
    let output = command.output().expect("run stack");
    assert!(output.status.success(), "{scenario}: {}", String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).expect("summary written");
    assert_eq!(s["heap_allocations_in_loop"], 0, "{scenario}");
    assert_no_resources_left(&domain);
    (s, dir)
}

fn run_walk(scenario: &str, test: &str) -> Value {
    run_checked(scenario, test, false).0
}

/// Runs a walk with a log; returns the summary and the ground-truth base height [m] at `t` [s].
fn run_logged_walk(scenario: &str, test: &str, t: f64) -> (Value, f64) {
    let (s, dir) = run_checked(scenario, test, true);
    (s, base_at(&base_track(&dir), t)[2])
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Every one of the plan's `steps` completed, no fall, the feet within 5 cm of the goal.
fn assert_walked_to_the_goal(s: &Value, generator: &str, steps: u64) {
    assert_eq!(s["generator"], generator);
    assert_eq!(s["fell"], false, "{generator}: {:?}", faults(s));
    assert_eq!(s["steps_planned"], steps);
    assert_eq!(s["steps_completed"], steps, "{generator}");
    let (ex, ey) = feet_from_goal(s);
    assert!(ex.abs() <= 0.05 && ey.abs() <= 0.05, "{generator}: final feet {ex:+.3}, {ey:+.3} m from the goal");
    assert_eq!(s["goal_reached"], true, "{generator}");
    assert_eq!(s["processes"]["pattern_worker"]["lmpc_failures"], 0);
    assert_eq!(s["body_contact_periods"], 0, "{generator}: {}", s["first_body_contact"]);
}

#[test]
fn lmpc_walks_two_metres_forward_to_the_goal() {
    let s = run_walk("walk_forward_lmpc.toml", "walk_lmpc");
    assert_walked_to_the_goal(&s, "lmpc", 11);
    assert!(faults(&s).is_empty(), "{:?}", faults(&s));
}

#[test]
fn foot_guided_control_walks_two_metres_forward_to_the_goal() {
    let s = run_walk("walk_forward_foot_guided.toml", "walk_foot_guided");
    assert_walked_to_the_goal(&s, "foot-guided", 11);
    assert!(faults(&s).is_empty(), "{:?}", faults(&s));
}

/// The staircase of plans/hrp4_staircase.toml: five treads, ten steps, top tread at 0.925 m.
fn assert_climbed_the_staircase(s: &Value, standing_base_height: f64, generator: &str) {
    assert_eq!(s["generator"], generator);
    assert_eq!(s["fell"], false, "{generator}: {:?}", faults(s));
    assert!(faults(s).is_empty(), "{generator}: {:?}", faults(s));
    assert_eq!(s["steps_planned"], 10);
    assert_eq!(s["steps_completed"], 10, "{generator}");
    assert_eq!(s["goal_reached"], true, "{generator}: final soles {} from the goal", s["goal_offset_m"]);
    // Only the soles touched the stairs (a shin on a nosing would carry the robot up).
    assert_eq!(s["body_contact_periods"], 0, "{generator}: {}", s["first_body_contact"]);
    // Standing on the top tread as it stood on the floor before the first step.
    let top = 5.0 * 0.185;
    let height = f(&s["final_base_position"][2]);
    let expected = top + standing_base_height;
    assert!((height - expected).abs() <= 0.03, "{generator}: base at {height:.3} m, expected {expected:.3} m");
}

#[test]
fn lmpc_climbs_the_hrp4_staircase() {
    // The walk starts at 1 s: the base height then is the standing height at the plan's CoM height.
    let (s, standing) = run_logged_walk("stairs_lmpc.toml", "stairs_lmpc", 1.0);
    assert_climbed_the_staircase(&s, standing, "lmpc");
    assert_eq!(s["processes"]["pattern_worker"]["lmpc_failures"], 0);
}

#[test]
fn foot_guided_control_climbs_the_hrp4_staircase() {
    let (s, standing) = run_logged_walk("stairs_foot_guided.toml", "stairs_foot_guided", 1.0);
    assert_climbed_the_staircase(&s, standing, "foot-guided");
}

#[test]
fn the_vhip_climbs_the_hrp4_staircase() {
    let (s, standing) = run_logged_walk("stairs_vhip.toml", "stairs_vhip", 1.0);
    assert_climbed_the_staircase(&s, standing, "vhip");
    let worker = &s["processes"]["pattern_worker"];
    assert_eq!(worker["capture_failures"], 0);
    assert!(worker["capture_solves"].as_u64().unwrap() > 0);
    assert!(f(&worker["capture_residual_max"]) < 1e-7, "boundedness condition: {}", worker["capture_residual_max"]);
}

#[test]
fn lmpc_climbs_the_staircase_on_a_robot_heavier_than_its_model_with_its_com_off() {
    let (s, standing) = run_logged_walk("stairs_lmpc_model_error.toml", "stairs_model_error", 1.0);
    assert_climbed_the_staircase(&s, standing, "lmpc");
}

#[test]
fn the_vhip_generator_and_the_vhip_stabilizer_climb_the_staircase_together() {
    let (s, standing) = run_logged_walk("stairs_vhip_vhip_stabilizer.toml", "vhip_stabilizer_stairs", 1.0);
    assert_eq!(s["stabilizer"], "vhip");
    assert_climbed_the_staircase(&s, standing, "vhip");
    assert_eq!(s["processes"]["pattern_worker"]["capture_failures"], 0);
}

#[test]
fn lmpc_walks_the_lateral_and_turning_plan_to_the_goal() {
    let s = run_walk("walk_lateral_turn_lmpc.toml", "turn_lmpc");
    assert_walked_to_the_goal(&s, "lmpc", 18);
    assert!(faults(&s).is_empty(), "{:?}", faults(&s));
}

#[test]
fn foot_guided_control_walks_the_lateral_and_turning_plan_to_the_goal() {
    let s = run_walk("walk_lateral_turn_foot_guided.toml", "turn_fg");
    assert_walked_to_the_goal(&s, "foot-guided", 18);
    assert!(faults(&s).is_empty(), "{:?}", faults(&s));
}

#[test]
fn a_lateral_push_in_single_support_is_survived_and_every_step_completed() {
    // 5 N s leftwards on the right foot's single support (push-limit: 6.75 N s survived).
    let s = run_walk("walk_lateral_push.toml", "walk_push");
    assert_eq!(s["fell"], false, "{:?}", faults(&s));
    assert_eq!(s["steps_completed"], 11);
    assert!(s["processes"]["rt_loop"]["walking"].get("walking_stopped_at_s").expect("the walk reports it").is_null());
}

#[test]
fn a_worker_killed_mid_walk_and_restarted_at_once_lets_the_walk_go_on_to_the_goal() {
    let s = run_walk("walk_kill_worker_restart.toml", "walk_kill_restart");
    let faults = faults(&s);
    assert!(faults.iter().any(|f| f.contains("pattern-worker restarted")), "{faults:?}");
    assert_eq!(s["worker_restarts"], 1);
    assert_walked_to_the_goal(&s, "lmpc", 11);
}

#[test]
fn a_worker_dead_until_the_preview_runs_out_halts_the_walk_at_rest_and_the_walk_resumes_when_it_is_back() {
    let s = run_walk("walk_kill_worker.toml", "walk_kill_halt");
    let faults = faults(&s);
    assert!(faults.iter().any(|f| f.contains("walking preview ran out") && f.contains("resumed at")), "{faults:?}");
    let walking = &s["processes"]["rt_loop"]["walking"];
    // Killed at 5.1 s; the preview in use covers 1.6 s (the LMPC's horizon): the walk halts
    // then, mid-plan.
    let stopped = f(&walking["walking_stopped_at_s"]);
    assert!((6.5..9.0).contains(&stopped), "halted at {stopped} s");
    // Restarted 3 s after its death: the walk resumes once its first preview is due.
    let resumed = f(&walking["walking_resumed_at_s"]);
    assert!(resumed > 8.0 && resumed < 9.5, "resumed at {resumed} s");
    assert_eq!(s["processes"]["pattern_worker"]["resumes"], 1);
    // Simulated time waited for the restarted worker (not the machine's process start-up).
    assert_eq!(s["processes"]["rt_loop"]["worker_restart_waits"], 1);
    assert_walked_to_the_goal(&s, "lmpc", 11);
}

/// The ground-truth base positions of a logged run, with their times.
fn base_track(dir: &std::path::Path) -> Vec<(f64, [f64; 3])> {
    let messages = tools::logger::read_json_messages(&dir.join("run.mcap")).expect("the log is a finalized MCAP file");
    let truth = messages.get("/ground_truth").expect("ground truth logged");
    truth.iter().map(|m| (f(&m["time_s"]), [0, 1, 2].map(|k| f(&m["base_position"][k])))).collect()
}

fn base_at(track: &[(f64, [f64; 3])], t: f64) -> [f64; 3] {
    track.iter().find(|(s, _)| *s >= t - 1e-9).unwrap_or_else(|| panic!("no ground truth at {t} s")).1
}

/// A walk on command that stopped where its planner put the feet: no fall, every planned step.
#[test]
fn walking_on_command_starts_at_the_limit_speed_stops_side_by_side_and_turns_from_there() {
    let (s, dir) = run_checked("command_stop_start_lmpc.toml", "command_stop_start", true);
    assert_walked_on_command(&s, 11, 2);
    // Both limits were planned: 0.3 m/s forward, 0.3 rad/s turning.
    let planned = &s["processes"]["pattern_worker"]["command"]["velocity_max"];
    assert_eq!((f(&planned[0]), f(&planned[2])), (0.3, 0.3));
    let track = base_track(&dir);
    // The speed reached on the ground, over three steps at the limit (0.297 m/s measured).
    let speed = (base_at(&track, 6.0)[0] - base_at(&track, 3.0)[0]) / 3.0;
    assert!(speed > 0.27, "walked at {speed:.3} m/s for 0.3 commanded");
    // Standing still between the stop and the turn.
    let (a, b) = (base_at(&track, 9.0), base_at(&track, 10.9));
    assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 0.01, "moved while stopped: {a:?} to {b:?}");
    // The feet side by side at the end, the stance turned by the commanded 0.3 rad/s over the
    // turn's steps (1.2 rad planned).
    let soles = &s["processes"]["hal"]["final_sole_positions"];
    let (l, r) = ([f(&soles[0][0]), f(&soles[0][1])], [f(&soles[1][0]), f(&soles[1][1])]);
    let (dx, dy) = (l[0] - r[0], l[1] - r[1]);
    assert!((dx.hypot(dy) - 0.137).abs() < 0.02, "feet {:.3} m apart", dx.hypot(dy));
    let yaw = (-dx).atan2(dy);
    assert!((yaw - 1.2).abs() < 0.1, "the stance turned {yaw:.3} rad");
    // Every step was in the telemetry's planned footholds before it was walked.
    let messages = tools::logger::read_json_messages(&dir.join("run.mcap")).expect("the log is a finalized MCAP file");
    let mut shown = std::collections::BTreeSet::new();
    for t in messages.get("/telemetry").expect("telemetry logged") {
        for k in 0..shm_types::PLANNED_FOOTHOLDS {
            shown.insert(t["planned_foothold_steps"][k].as_u64().unwrap());
        }
    }
    shown.remove(&0);
    assert_eq!(shown, (1..=11).collect(), "steps shown ahead");
}

#[test]
fn a_sixty_second_drive_changing_command_every_two_seconds_walks_without_a_fall() {
    let (s, dir) = run_checked("command_drive_lmpc.toml", "command_drive", true);
    assert_walked_on_command(&s, 61, 1);
    let planned = &s["processes"]["pattern_worker"]["command"]["velocity_max"];
    assert_eq!([0, 1, 2].map(|k| f(&planned[k])), [0.3, 0.05, 0.3]);
    // The base went round the drive: 11.9 m of path measured (sway included), ending 5.2 m from
    // the start.
    let track = base_track(&dir);
    let path: f64 = track.windows(20).step_by(20).map(|w| (w[19].1[0] - w[0].1[0]).hypot(w[19].1[1] - w[0].1[1])).sum();
    let end = track.last().unwrap().1;
    assert!(path > 10.0 && end[0].hypot(end[1]) > 4.0, "path {path:.2} m, ended at {end:?}");
}

#[test]
fn a_walk_on_command_whose_worker_restarts_mid_walk_halts_on_its_footholds_and_walks_on() {
    let s = run_walk("command_kill_worker_lmpc.toml", "command_kill_worker");
    assert_eq!(s["fell"], false, "{:?}", faults(&s));
    assert_eq!(s["worker_restarts"], 1);
    let command = &s["processes"]["pattern_worker"]["command"];
    // The restarted worker waited for the halt, then planned from the stance it was given.
    assert!(command["requests_unanswered"].as_u64().unwrap() > 0, "{command}");
    assert_eq!(command["halts"], 1);
    assert!(
        faults(&s).iter().any(|f| f.contains("swing foot was put down on a foothold") && f.contains("resumed at")),
        "{:?}",
        faults(&s)
    );
    let steps = s["steps_planned"].as_u64().unwrap();
    assert!(steps >= 10, "{steps} steps");
    assert_eq!(s["steps_completed"], steps);
    assert_eq!(s["goal_reached"], true, "final feet {:?} m from the goal", feet_from_goal(&s));
}
