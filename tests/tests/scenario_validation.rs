//! Malformed scenarios are refused with the file, the key and the allowed range, and nothing is
//! started: `stack` is pointed at stand-in child binaries that would leave a mark if run.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;

use stack_tests::*;

/// Stand-in binaries that record being started.
fn tripwire_bin_dir(dir: &Path) -> (PathBuf, PathBuf) {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let marker = dir.join("started");
    for name in ["hal-hrp4", "rt-loop", "pattern-worker"] {
        let path = bin.join(name);
        std::fs::write(&path, format!("#!/bin/sh\necho {name} >> {}\n", marker.display())).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    (bin, marker)
}

fn refused(test: &str, text: &str, expected: &[&str]) {
    let dir = temp_dir(test);
    let domain = domain(test);
    let (bin, marker) = tripwire_bin_dir(&dir);
    let scenario = write_scenario(&dir, test, text);
    let summary = dir.join("summary.json");
    let output = Command::new(bin_dir().join("stack"))
        .arg("run")
        .arg(&scenario)
        .arg("--summary")
        .arg(&summary)
        .arg("--domain")
        .arg(&domain)
        .env("HRP4_STACK_BIN_DIR", &bin)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "refused with exit code 2: {stderr}");
    assert!(stderr.contains(&scenario.display().to_string()), "the file is named: {stderr}");
    for e in expected {
        assert!(stderr.contains(e), "{e:?} missing from: {stderr}");
    }
    assert!(stderr.contains("nothing was started"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!marker.exists(), "a child process was started");
    assert!(!summary.exists(), "no summary for a run that never started");
    assert_no_resources_left(&domain);
}

#[test]
fn bad_toml_is_refused() {
    refused("bad_toml", "name = \"x\nduration = 1.0\n", &["line"]);
}

#[test]
fn an_unknown_key_is_refused() {
    refused(
        "unknown_key",
        "name = \"x\"\nduration = 1.0\nmode = \"lockstep\"\nspeed = 2\n",
        &["key `speed`", "unknown field"],
    );
}

#[test]
fn an_unknown_key_in_a_section_is_refused() {
    refused(
        "unknown_section_key",
        "name = \"x\"\nduration = 1.0\nmode = \"lockstep\"\n[faults]\nkill_everything_at = 1.0\n",
        &["key `faults.kill_everything_at`"],
    );
}

#[test]
fn a_wrong_type_is_refused() {
    refused(
        "wrong_type",
        "name = \"x\"\nduration = \"ten\"\nmode = \"lockstep\"\n",
        &["key `duration`", "invalid type"],
    );
}

#[test]
fn an_unknown_mode_is_refused_with_the_allowed_values() {
    refused("bad_mode", "name = \"x\"\nduration = 1.0\nmode = \"turbo\"\n", &["key `mode`", "lockstep", "realtime"]);
}

#[test]
fn an_out_of_range_value_is_refused_with_the_range() {
    refused(
        "out_of_range",
        "name = \"x\"\nduration = 7200.0\nmode = \"lockstep\"\n",
        &["key `duration`", "allowed [0.005, 3600] s"],
    );
}

#[test]
fn a_fault_time_beyond_the_duration_is_refused() {
    refused(
        "fault_range",
        "name = \"x\"\nduration = 2.0\nmode = \"lockstep\"\n[faults]\nkill_worker_at = 3.0\n",
        &["key `faults.kill_worker_at`", "within the duration"],
    );
}

#[test]
fn a_nan_is_refused() {
    refused("nan", "name = \"x\"\nduration = nan\nmode = \"lockstep\"\n", &["key `duration`"]);
}

#[test]
fn an_iob_run_in_lockstep_is_refused() {
    refused(
        "iob_lockstep",
        "name = \"x\"\nduration = 1.0\nmode = \"lockstep\"\nhal = \"iob\"\n[iob]\nlibrary = \"libiob.so\"\n",
        &["key `mode`", "must be \"realtime\""],
    );
}

#[test]
fn an_iob_library_that_does_not_exist_is_refused() {
    refused(
        "iob_library",
        "name = \"x\"\nduration = 1.0\nmode = \"realtime\"\nhal = \"iob\"\n[iob]\nlibrary = \"no_such_libiob.so\"\n",
        &["key `iob.library`", "no_such_libiob.so is not a file"],
    );
}

#[test]
fn an_iob_joint_map_with_an_unknown_or_missing_joint_is_refused() {
    let lib = std::env::current_exe().unwrap(); // an existing file: the map is checked next
    let lib = lib.display();
    refused(
        "iob_map_unknown",
        &format!("name = \"x\"\nduration = 1.0\nmode = \"realtime\"\nhal = \"iob\"\n[iob]\nlibrary = \"{lib}\"\njoint_map = [\"CHEST_P\", \"TAIL\"]\n"),
        &["key `iob.joint_map[1]`", "no actuated joint \"TAIL\""],
    );
    refused(
        "iob_map_missing",
        &format!("name = \"x\"\nduration = 1.0\nmode = \"realtime\"\nhal = \"iob\"\n[iob]\nlibrary = \"{lib}\"\njoint_map = [\"CHEST_P\", \"\"]\n"),
        &["key `iob.joint_map`", "has no iob joint id"],
    );
}

#[test]
fn a_push_in_a_run_on_the_robot_is_refused() {
    refused(
        "iob_push",
        "name = \"x\"\nduration = 1.0\nmode = \"realtime\"\nhal = \"iob\"\n[iob]\nlibrary = \"l.so\"\n[[push]]\nt = 0.5\nforce = [0.0, 50.0, 0.0]\nduration = 0.1\nlink = \"BODY\"\n",
        &["key `push`", "only the simulation"],
    );
}

#[test]
fn an_out_of_range_push_is_refused() {
    refused("push_range", "name = \"x\"\nduration = 1.0\nmode = \"lockstep\"\n[[push]]\nt = 0.5\nforce = [0.0, 5000.0, 0.0]\nduration = 0.1\nlink = \"BODY\"\n", &[
        "key `push[0].force[1]`",
        "allowed [-2000, 2000] N",
    ]);
}

#[test]
fn a_push_on_an_unknown_link_is_refused() {
    refused("push_link", "name = \"x\"\nduration = 1.0\nmode = \"lockstep\"\n[[push]]\nt = 0.5\nforce = [0.0, 50.0, 0.0]\nduration = 0.1\nlink = \"TAIL\"\n", &[
        "key `push[0].link`",
        "no link \"TAIL\"",
    ]);
}

#[test]
fn a_missing_robot_configuration_is_refused() {
    refused(
        "no_robot",
        "name = \"x\"\nduration = 1.0\nmode = \"lockstep\"\nrobot = \"absent/robot.toml\"\n",
        &["cannot read"],
    );
}

#[test]
fn an_unreachable_footstep_in_the_plan_is_refused_with_the_plan_file_and_key() {
    let dir = temp_dir("plan_reach_files");
    let plan = dir.join("far.toml");
    let text = std::fs::read_to_string(repo_root().join("plans/walk_forward_2m.toml")).unwrap().replacen(
        "position = [0.2000, 0.0685, 0.0000]",
        "position = [0.9000, 0.0685, 0.0000]",
        1,
    );
    std::fs::write(&plan, text).unwrap();
    refused(
        "plan_reach",
        &format!("name = \"x\"\nduration = 5.0\nmode = \"lockstep\"\nplan = {:?}\n", plan.display().to_string()),
        &["key `plan`", "far.toml: key `contact[2].position`", "out of the robot's reach"],
    );
}

#[test]
fn a_valid_plan_validates_with_every_generator() {
    let plan = repo_root().join("plans/hrp4_staircase.toml");
    let dir = temp_dir("plan_generators");
    for generator in ["lmpc", "foot-guided", "vhip"] {
        let text = format!(
            "name = \"x\"\nduration = 5.0\nmode = \"lockstep\"\ngenerator = \"{generator}\"\nplan = {:?}\n",
            plan.display().to_string()
        );
        let scenario = write_scenario(&dir, &format!("{generator}.toml"), &text);
        let out = Command::new(bin_dir().join("stack")).arg("validate").arg(&scenario).output().unwrap();
        assert!(out.status.success(), "{generator}: {}", String::from_utf8_lossy(&out.stderr));
    }
}

#[test]
fn bad_iob_conventions_gains_and_calibration_are_refused_with_their_key() {
    let lib = std::env::current_exe().unwrap(); // an existing file: the keys are checked next
    let head = format!(
        "name = \"x\"\nduration = 1.0\nmode = \"realtime\"\nhal = \"iob\"\n[iob]\nlibrary = \"{}\"\n",
        lib.display()
    );
    let gains = |n: usize| vec!["100.0"; n].join(", ");
    for (test, keys, expected) in [
        ("iob_signal", "signal_success = 2\n".to_string(), vec!["key `iob.signal_success`", "must be 0"]),
        (
            "iob_pgain_len",
            format!("pgain = [{}]\ndgain = [{}]\n", gains(3), gains(3)),
            vec!["key `iob.pgain`", "3 gains for 30 iob joints"],
        ),
        ("iob_dgain_only", format!("pgain = [{}]\n", gains(30)), vec!["key `iob.dgain`", "together"]),
        ("iob_ramp", "gain_ramp_s = 100.0\n".to_string(), vec!["key `iob.gain_ramp_s`", "[0, 60] s"]),
        ("iob_poll", "status_period_s = 0.0\n".to_string(), vec!["key `iob.status_period_s`"]),
        ("iob_temp", "max_driver_temperature = 500.0\n".to_string(), vec!["key `iob.max_driver_temperature`"]),
        (
            "iob_cal",
            "calibration = \"no_such_calibration.toml\"\n".to_string(),
            vec!["key `iob.calibration`", "no_such_calibration.toml"],
        ),
    ] {
        refused(test, &format!("{head}{keys}"), &expected);
    }
}

#[test]
fn the_removed_attitude_sensor_key_is_refused() {
    // The simulation never gives an orientation now: the key is gone, and named when used.
    refused(
        "no_attitude_key",
        "name = \"x\"\nduration = 1.0\nmode = \"lockstep\"\n[sensors]\nno_attitude_sensor = true\n",
        &["no_attitude_sensor"],
    );
}

/// A scenario walking on command, with `commands` appended, on the plan `plan` of the repository.
fn on_command(plan: &str, commands: &str) -> String {
    let plan = repo_root().join("plans").join(plan);
    format!("name = \"x\"\nduration = 10.0\nmode = \"lockstep\"\nplan = {:?}\n{commands}", plan.display().to_string())
}

#[test]
fn a_command_beyond_the_robot_configurations_limits_is_refused_with_its_key_and_range() {
    let text = on_command("gait_walk.toml", "[[command]]\nt = 1.0\nvx = 0.5\n");
    refused("command_too_fast", &text, &["command[0].vx", "allowed [-0.15, 0.3]", "[walk_command]"]);
}

#[test]
fn commands_out_of_order_or_a_stop_with_a_velocity_are_refused() {
    let text = on_command("gait_walk.toml", "[[command]]\nt = 3.0\nvx = 0.1\n[[command]]\nt = 2.0\nvx = 0.1\n");
    refused("command_order", &text, &["command[1].t", "must increase"]);
    let text = on_command("gait_walk.toml", "[[command]]\nt = 3.0\nvx = 0.1\nstop = true\n");
    refused("command_stop_velocity", &text, &["command[0].stop"]);
}

#[test]
fn commands_with_a_plan_of_footsteps_or_without_a_plan_are_refused() {
    let text = on_command("walk_forward_2m.toml", "[[command]]\nt = 1.0\nvx = 0.1\n");
    refused("command_with_steps", &text, &["plan", "only its initial stance"]);
    refused(
        "command_without_plan",
        "name = \"x\"\nduration = 10.0\nmode = \"lockstep\"\n[[command]]\nt = 1.0\nvx = 0.1\n",
        &["command", "needs `plan`"],
    );
}

#[test]
fn turning_step_adjustment_off_outside_a_walk_on_command_is_refused() {
    let plan = repo_root().join("plans/walk_forward_2m.toml");
    let text = format!(
        "name = \"x\"\nduration = 10.0\nmode = \"lockstep\"\nadjust_steps = false\nplan = {:?}\n",
        plan.display().to_string()
    );
    refused("adjust_steps_on_a_plan", &text, &["adjust_steps", "only a walk on command"]);
}
