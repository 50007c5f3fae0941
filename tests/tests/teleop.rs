//! Walking on live commands end to end (issue 22): `stack run` of a real-time scenario with
//! `live_commands = true` and `stack teleop` in the same domain, real processes over real shared
//! memory; the commands are lines on teleop's input.

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use stack_tests::*;

#[test]
fn stack_teleop_walks_the_robot_in_real_time_and_a_second_teleop_is_refused() {
    let dir = temp_dir("teleop");
    let domain = domain("teleop");
    let plan = repo_root().join("plans/gait_walk.toml");
    let text = std::fs::read_to_string(repo_root().join("scenarios/walking/teleop_realtime.toml"))
        .unwrap()
        .replace("duration = 60.0", "duration = 14.0")
        .replace("\"../../plans/gait_walk.toml\"", &format!("{:?}", plan.display().to_string()));
    let scenario = write_scenario(&dir, "teleop", &text);
    let summary = dir.join("summary.json");
    let mcap = dir.join("run.mcap");
    let run = stack_command(&scenario, &summary, &domain)
        .arg("--log")
        .arg(&mcap)
        .stderr(Stdio::piped())
        .spawn()
        .expect("stack run");
    let started = Instant::now();
    let mut teleop = Command::new(bin_dir().join("stack"))
        .args(["teleop", "--domain", &domain])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("stack teleop");
    let mut lines = teleop.stdin.take().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    writeln!(lines, "0.2 0 0").unwrap();
    // The service has one publisher: a second teleop on the domain is refused.
    let second = Command::new(bin_dir().join("stack"))
        .args(["teleop", "--domain", &domain])
        .stdin(Stdio::null())
        .output()
        .expect("second stack teleop");
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("another `stack teleop`"), "{stderr}");
    std::thread::sleep(Duration::from_secs(5));
    writeln!(lines, "stop").unwrap();
    std::thread::sleep(Duration::from_secs(4));
    drop(lines);
    let teleop = teleop.wait_with_output().expect("teleop ends at the end of its input");
    let stderr = String::from_utf8_lossy(&teleop.stderr);
    assert!(teleop.status.success(), "{stderr}");
    assert!(stderr.contains("2 commands sent"), "{stderr}");
    let run = run.wait_with_output().expect("stack run");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(started.elapsed() > Duration::from_secs(13), "a real-time run of 14 s");
    let s = read_summary(&summary).expect("summary written");
    let command = &s["processes"]["pattern_worker"]["command"];
    assert_eq!(command["source"], "live");
    assert_eq!(command["commands_received"], 2);
    assert_eq!(command["walks"], 1);
    assert_eq!(s["fell"], false, "{:?}", faults(&s));
    // 0.2 m/s for about 5 s from about t = 2 s: steps walked, then stopped side by side where
    // the worker put the feet.
    let steps = s["steps_completed"].as_u64().unwrap();
    assert!(steps >= 4 && s["steps_planned"] == steps, "{} of {} steps", steps, s["steps_planned"]);
    assert_eq!(s["goal_reached"], true, "final feet {:?} m from the goal", feet_from_goal(&s));
    assert_eq!(s["heap_allocations_in_loop"], 0);
    // The commands are in the log.
    let messages = tools::logger::read_json_messages(&mcap).expect("the log is a finalized MCAP file");
    let logged = messages.get("/walk_command").expect("walk commands logged");
    assert_eq!(logged.len(), 2);
    assert_eq!((logged[0]["velocity"][0].as_f64(), logged[0]["stop"].as_u64()), (Some(0.2), Some(0)));
    assert_eq!(logged[1]["stop"], 1);
    assert_no_resources_left(&domain);
}

/// On a terminal (a pty, from util-linux's `script`), teleop reads keys one at a time, says
/// whether it found a gamepad, and a session's keys are sent once each: `w` twice (0.05 then
/// 0.1 m/s), then Esc stops and quits. This VM has no input devices: the gamepad's absence is
/// what is checked here, and the keys still drive.
#[test]
fn stack_teleop_on_a_terminal_drives_from_the_keys_and_says_whether_a_gamepad_is_there() {
    let domain = domain("teleop_tty");
    let stack = bin_dir().join("stack");
    let command = format!("{} teleop --domain {domain}", stack.display());
    let mut script = Command::new("script")
        .args(["-q", "-e", "-c", &command, "/dev/null"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("script (util-linux) runs teleop on a pty");
    let mut keys = script.stdin.take().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    for key in [b'w', b'w', 0x1b] {
        if keys.write_all(&[key]).and_then(|()| keys.flush()).is_err() {
            break;
        }
        std::thread::sleep(Duration::from_millis(400));
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    while script.try_wait().unwrap().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(keys);
    let out = script.wait_with_output().expect("script ends with teleop");
    // The pty merges teleop's stderr into script's stdout.
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text} {}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("w/s forward-back"), "{text}");
    assert!(text.contains("gamepad"), "the gamepad's presence or absence is reported: {text}");
    assert!(text.contains("vx +0.100 m/s"), "two key presses, 0.1 m/s: {text}");
    assert!(text.contains("3 commands sent"), "{text}");
    assert_no_resources_left(&domain);
}
