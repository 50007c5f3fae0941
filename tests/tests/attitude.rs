//! The attitude estimated from the IMU's gyro and accelerometer, end to end: the simulation
//! hands the rt-loop no orientation, as hrpsys-based robots have no attitude sensor (every
//! published frame's `imu.orientation` is zero) and the rt-loop controls on its estimate; the
//! estimated base roll and pitch are compared with the simulation's ground truth standing, walking
//! and climbing, and those runs still stand, walk and climb. Lockstep, noisy sensors, the real
//! processes, the MCAP log read back.

use serde_json::Value;
use stack_tests::*;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Roll and pitch of a `[w, x, y, z]` quaternion [rad].
fn roll_pitch(q: &Value) -> (f64, f64) {
    let (w, x, y, z) = (f(&q[0]), f(&q[1]), f(&q[2]), f(&q[3]));
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// Runs `scenario` with a log; returns the summary and the tilt error (RMS, max) in degrees.
fn tilt_error(scenario: &str, test: &str) -> (Value, f64, f64) {
    let dir = temp_dir(test);
    let domain = domain(test);
    let mcap = dir.join("run.mcap");
    let text = std::fs::read_to_string(repo_root().join("scenarios").join(scenario)).unwrap();
    let plans = repo_root().join("plans").display().to_string();
    let text = text.replace("\"../../plans", &format!("\"{plans}"));
    let path = write_scenario(&dir, "s", &text);
    let out = stack_command(&path, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    assert!(out.status.success(), "{scenario}: {}", String::from_utf8_lossy(&out.stderr));
    let s = read_summary(&dir.join("summary.json")).unwrap();
    assert_eq!(s["heap_allocations_in_loop"], 0);
    assert_no_resources_left(&domain);
    let messages = tools::logger::read_json_messages(&mcap).expect("a finalized MCAP file");
    // No orientation reaches the rt-loop.
    let sensors = &messages["/sensors"];
    assert!(!sensors.is_empty());
    for m in sensors {
        assert!(m["imu"]["orientation"].as_array().unwrap().iter().all(|v| f(v) == 0.0), "{}", m["imu"]);
    }
    let truth: std::collections::HashMap<i64, (f64, f64)> = messages["/ground_truth"]
        .iter()
        .map(|m| ((f(&m["time_s"]) * 1000.0).round() as i64, roll_pitch(&m["base_orientation"])))
        .collect();
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0.0);
    for m in &messages["/telemetry"] {
        let Some(&(roll, pitch)) = truth.get(&((f(&m["time_s"]) * 1000.0).round() as i64)) else { continue };
        let e = (f(&m["base_tilt"][0]) - roll).hypot(f(&m["base_tilt"][1]) - pitch).to_degrees();
        sum += e * e;
        max = max.max(e);
        n += 1.0;
    }
    assert!(n > 1000.0, "{n} cycles compared");
    (s, (sum / n).sqrt(), max)
}

// A tilt error of 1 degree moves the estimated CoM by 1.4 cm (0.8 m above the soles): the bounds
// keep it to a centimetre RMS, which the stabilizer's DCM errors of 1-2 cm RMS allow.

#[test]
fn standing_the_estimated_tilt_is_within_a_tenth_of_a_degree_of_the_truth() {
    let (s, rms, max) = tilt_error("stand_dcm_noise.toml", "att_stand");
    assert_eq!(s["fell"], false);
    assert!(rms < 0.1 && max < 0.3, "standing: {rms:.3} deg RMS, {max:.3} deg max");
    eprintln!("standing: tilt error {rms:.3} deg RMS, {max:.3} deg max");
}

#[test]
fn walking_and_climbing_the_estimated_tilt_stays_within_a_degree_and_the_robot_reaches_its_goals() {
    for (scenario, test) in [("walking/walk_forward_lmpc.toml", "att_walk"), ("walking/stairs_lmpc.toml", "att_stairs")]
    {
        let (s, rms, max) = tilt_error(scenario, test);
        assert_eq!(s["fell"], false, "{scenario}: {:?}", faults(&s));
        assert_eq!(s["goal_reached"], true, "{scenario}");
        assert!(rms < 0.7 && max < 1.5, "{scenario}: {rms:.3} deg RMS, {max:.3} deg max");
        eprintln!("{scenario}: tilt error {rms:.3} deg RMS, {max:.3} deg max");
    }
}
