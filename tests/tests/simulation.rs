//! End to end on the MuJoCo plant: the robot is not rigged (a stable posture stands, an unstable
//! one falls), and lockstep runs are deterministic.

use stack_tests::*;

fn robot_config_with_legs(dir: &std::path::Path, hip: f64, knee: f64, ankle: f64) -> std::path::PathBuf {
    let mut text = shipped_robot_config_text();
    for side in ["L", "R"] {
        text = text
            .replace(&format!("{side}_HIP_P = -0.38"), &format!("{side}_HIP_P = {hip}"))
            .replace(&format!("{side}_KNEE_P = 0.74"), &format!("{side}_KNEE_P = {knee}"))
            .replace(&format!("{side}_ANKLE_P = -0.36"), &format!("{side}_ANKLE_P = {ankle}"));
    }
    let path = dir.join("robot.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_posture_with_the_com_outside_the_support_falls_without_a_stabilizer() {
    let dir = temp_dir("lean");
    let domain = domain("lean");
    // Soles flat (hip + knee + ankle = 0) but the hips 15 cm ahead of the ankles: the CoM is
    // beyond the toes.
    let robot = robot_config_with_legs(&dir, 0.1, 0.25, -0.35);
    let scenario = write_scenario(
        &dir,
        "lean",
        &format!("name = \"lean\"\nduration = 5.0\nmode = \"lockstep\"\nrobot = \"{}\"\n", robot.display()),
    );
    let (output, summary) = run_stack(&scenario, &dir, &domain);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = summary.unwrap();
    assert_eq!(s["fell"], true, "the plant is not rigged: an unstable posture falls");
    let t = s["fall_time_s"].as_f64().expect("fall time");
    assert!(t > 0.0 && t < 5.0, "fell at {t} s");
    assert_eq!(s["goal_reached"], false);
    assert_no_resources_left(&domain);
}

#[test]
fn the_half_sitting_posture_stands_ten_seconds_without_a_stabilizer() {
    let dir = temp_dir("hold");
    let domain = domain("hold");
    let scenario = write_scenario(
        &dir,
        "hold",
        "name = \"hold\"\nduration = 10.0\nmode = \"lockstep\"\nseed = 3\n[sensors]\nft_noise_std = 2.0\nimu_gyro_noise_std = 0.005\nimu_acc_noise_std = 0.05\nencoder_noise_std = 0.0005\n",
    );
    let (output, summary) = run_stack(&scenario, &dir, &domain);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = summary.unwrap();
    assert_eq!(s["fell"], false);
    assert!(s.get("fall_time_s").expect("the summary has the key").is_null());
    let base = s["final_base_position"].as_array().unwrap();
    assert!(base[2].as_f64().unwrap() > 0.7, "still at standing height: {base:?}");
    assert_no_resources_left(&domain);
}

fn hash_of(test: &str, seed: u64) -> String {
    let dir = temp_dir(test);
    let domain = domain(test);
    let scenario = write_scenario(
        &dir,
        "det",
        &format!(
            "name = \"det\"\nduration = 3.0\nmode = \"lockstep\"\nseed = {seed}\n\
             [sensors]\nft_noise_std = 1.0\nencoder_noise_std = 0.001\nlatency_cycles = 1\ndropout_probability = 0.01\n\
             [[push]]\nt = 1.0\nforce = [0.0, 40.0, 0.0]\nduration = 0.2\nlink = \"BODY\"\n"
        ),
    );
    let (output, summary) = run_stack(&scenario, &dir, &domain);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = summary.unwrap();
    // One frame is not delivered for the latency (none measured a period before the first); the
    // rest are dropouts.
    assert!(s["processes"]["hal"]["frames_dropped"].as_u64().unwrap() > 1, "dropouts happened");
    s["processes"]["hal"]["sensor_stream_hash"].as_str().unwrap().to_string()
}

#[test]
fn two_lockstep_runs_of_one_scenario_give_identical_sensor_streams() {
    let a = hash_of("det_a", 11);
    let b = hash_of("det_b", 11);
    assert_eq!(a, b, "same scenario, same seed: same sensor stream");
    let c = hash_of("det_c", 12);
    assert_ne!(a, c, "another seed draws other noise: the hash sees the stream");
}

fn survives_sagittal_push(test: &str, stabilizer: &str, impulse_ns: f64) -> bool {
    let dir = temp_dir(test);
    let domain = domain(test);
    let scenario = write_scenario(
        &dir,
        "push",
        &format!(
            "name = \"push\"\nduration = 5.0\nmode = \"lockstep\"\nstabilizer = \"{stabilizer}\"\n\
             [[push]]\nt = 1.0\nforce = [{}, 0.0, 0.0]\nduration = 0.1\nlink = \"BODY\"\n",
            impulse_ns / 0.1
        ),
    );
    let (output, summary) = run_stack(&scenario, &dir, &domain);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = summary.unwrap();
    assert_eq!(s["heap_allocations_in_loop"], 0);
    assert_no_resources_left(&domain);
    s["fell"] == false
}

#[test]
fn the_dcm_stabilizer_recovers_from_a_sagittal_push_that_topples_the_robot_without_it() {
    // 15 N s forward at the waist, 0.1 s (measured thresholds: without a stabilizer the robot
    // falls from 13 N s on, with the DCM stabilizer it survives up to 16 N s).
    assert!(!survives_sagittal_push("push_none", "none", 15.0), "without a stabilizer the push topples the robot");
    assert!(survives_sagittal_push("push_dcm", "dcm", 15.0), "the DCM stabilizer recovers");
}
