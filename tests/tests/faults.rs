//! End to end: each fault of a scenario's `[faults]` section (`scenarios/faults/`), injected into
//! the running stack while it stands with the DCM stabilizer and noisy sensors. For each: the
//! robot does not fall where that is physically avoidable, nothing panics, the MCAP log is
//! complete up to the fault, and the summary names the fault and what the stack did about it.

use std::path::Path;

use serde_json::Value;
use stack_tests::*;

/// Time of every injected fault in `scenarios/faults/*.toml` [s].
const FAULT_AT_S: f64 = 1.5;

struct FaultRun {
    status: std::process::ExitStatus,
    summary: Value,
    faults: Vec<String>,
    /// Telemetry samples of the log: (cycle, time [s], sensor_seq, safe_mode).
    telemetry: Vec<(u64, f64, u64, u64)>,
}

fn run_fault(name: &str) -> FaultRun {
    let dir = temp_dir(&format!("fault_{name}"));
    let domain = domain(&format!("fault_{name}"));
    let scenario = repo_root().join(format!("scenarios/faults/{name}.toml"));
    let mcap = dir.join("run.mcap");
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("panicked"), "a process panicked: {stderr}");
    let summary = read_summary(&dir.join("summary.json")).unwrap_or_else(|| panic!("no summary: {stderr}"));
    let faults = faults(&summary);
    let telemetry = read_telemetry(&mcap);
    assert_no_resources_left(&domain);
    FaultRun { status: output.status, summary, faults, telemetry }
}

fn read_telemetry(mcap: &Path) -> Vec<(u64, f64, u64, u64)> {
    let messages = tools::logger::read_json_messages(mcap).expect("the log is a finalized MCAP file");
    messages
        .get("/telemetry")
        .map(|samples| {
            samples
                .iter()
                .map(|t| {
                    let u = |k: &str| t[k].as_u64().unwrap_or_else(|| panic!("{k} missing in {t}"));
                    (u("cycle"), t["time_s"].as_f64().unwrap(), u("sensor_seq"), u("safe_mode"))
                })
                .collect()
        })
        .unwrap_or_default()
}

impl FaultRun {
    fn has(&self, prefix: &str) -> bool {
        self.faults.iter().any(|f| f.starts_with(prefix))
    }

    fn assert_has(&self, prefix: &str) {
        assert!(self.has(prefix), "no fault starting with {prefix:?} in {:#?}", self.faults);
    }

    /// Asserts a fault starting with `prefix` followed by `t=<time> s`, injected by the
    /// supervisor, which acts on the simulated time it sees every 5 ms of wall time: at or after
    /// [`FAULT_AT_S`], within a second of simulated time (lockstep runs at 10-20x real time, and a
    /// loaded CI host may delay the supervisor's poll).
    fn assert_injected_at(&self, prefix: &str) {
        let line = self
            .faults
            .iter()
            .find(|f| f.starts_with(prefix))
            .unwrap_or_else(|| panic!("no fault starting with {prefix:?} in {:#?}", self.faults));
        let t: f64 = line[prefix.len()..]
            .split(" s")
            .next()
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no time after {prefix:?} in {line:?}"));
        assert!((FAULT_AT_S..FAULT_AT_S + 1.0).contains(&t), "{line}");
    }

    /// The log holds every control cycle from the first up to the fault, in order.
    fn assert_log_complete_up_to(&self, t: f64) {
        self.assert_log_complete_within(t, 0.01);
    }

    /// The same, the last logged cycle at most `slack` [s] before `t` (a real-time rt-loop on a
    /// host that stalls it may not have reached `t` when it is killed).
    fn assert_log_complete_within(&self, t: f64, slack: f64) {
        let upto: Vec<_> = self.telemetry.iter().take_while(|s| s.1 <= t + 1e-9).collect();
        assert!(!upto.is_empty() && upto.last().unwrap().1 >= t - slack, "log ends before t = {t}: {:?}", upto.last());
        for (k, s) in upto.iter().enumerate() {
            assert_eq!(s.0, k as u64, "telemetry cycle {k} missing or out of order");
        }
    }

    fn assert_standing(&self) {
        assert_eq!(self.summary["fell"], false, "{:#?}", self.faults);
        assert_eq!(self.summary["sim_time_s"].as_f64(), Some(4.0), "the run went on to its end");
    }

    fn rt(&self, key: &str) -> &Value {
        &self.summary["processes"]["rt_loop"][key]
    }
}

#[test]
fn a_killed_worker_is_restarted_and_previews_resume_without_an_allocation_in_the_loop() {
    let r = run_fault("kill_worker");
    assert!(r.status.success(), "{:#?}", r.faults);
    r.assert_injected_at("pattern-worker killed with SIGKILL at t=");
    r.assert_has("pattern-worker died (signal 9");
    r.assert_has("pattern-worker restarted at t=");
    r.assert_standing();
    r.assert_log_complete_up_to(4.0);
    // Standing on the last preview meanwhile, then the new worker's previews: about one per
    // 20 cycles over 4 s, minus the gap.
    assert!(r.rt("previews_received").as_u64().unwrap() >= 30, "{}", r.rt("previews_received"));
    assert_eq!(r.summary["heap_allocations_in_loop"].as_u64(), Some(0), "reconnection served from the pool");
}

#[test]
fn a_killed_hal_stops_the_run_with_the_log_complete_up_to_its_death() {
    let r = run_fault("kill_hal");
    assert_eq!(r.status.code(), Some(1), "a HAL death is a failed run");
    r.assert_injected_at("hal-hrp4 killed with SIGKILL at t=");
    r.assert_has("hal-hrp4 died (signal 9");
    r.assert_log_complete_up_to(FAULT_AT_S);
    // No simulation left to ask: the fall is unknown, not "false".
    assert_eq!(r.summary["fell"], Value::Null);
}

#[test]
fn a_killed_rt_loop_leaves_the_hal_holding_and_the_robot_standing() {
    let r = run_fault("kill_rt_loop");
    assert_eq!(r.status.code(), Some(1), "a controller death is a failed run");
    r.assert_injected_at("rt-loop killed with SIGKILL at t=");
    r.assert_has("rt-loop died (signal 9");
    r.assert_has("hal: no command for 4 periods at t=");
    r.assert_standing();
    let hal = &r.summary["processes"]["hal"];
    assert!(hal["holding_periods"].as_u64().unwrap() >= 400, "held from the death to the end (2.5 s): {hal}");
    assert_eq!(hal["interrupted"], false, "the HAL ran to the end");
    r.assert_log_complete_within(FAULT_AT_S, 0.25);
}

#[test]
fn nan_sensor_frames_are_rejected_and_the_rt_loop_balances_on_in_safe_mode() {
    let r = run_fault("nan_sensors");
    assert!(r.status.success(), "{:#?}", r.faults);
    r.assert_has("NaN in 10 sensor frames from t=1.500 s (injected)");
    r.assert_has("rt-loop: 10 sensor frames rejected (non-finite");
    r.assert_has("rt-loop: safe mode at t=1.520 s after 5 consecutive faulty sensor cycles (last: non-finite");
    assert_eq!(r.rt("rejected_frames").as_u64(), Some(10));
    r.assert_standing();
    r.assert_log_complete_up_to(4.0);
    let first_safe = r.telemetry.iter().find(|s| s.3 == 1).expect("safe mode in the telemetry");
    assert!((first_safe.1 - 1.52).abs() < 1e-6, "{first_safe:?}");
    assert!(r.summary["dcm_error_max_m"].as_f64().unwrap() < 0.03, "{}", r.summary["dcm_error_max_m"]);
    assert_eq!(r.summary["heap_allocations_in_loop"].as_u64(), Some(0));
}

#[test]
fn a_frozen_sensor_stream_is_detected_and_not_used() {
    let r = run_fault("freeze_sensors");
    assert!(r.status.success(), "{:#?}", r.faults);
    r.assert_has("sensor stream frozen at t=1.500 s for 0.5 s (injected)");
    r.assert_has("rt-loop: sensor stream frozen:");
    r.assert_has("rt-loop: safe mode at t=");
    // 100 frames repeat the first one; the first repeat is tolerated (frozen_frames = 3).
    assert_eq!(r.rt("sensor_frames_frozen").as_u64(), Some(98));
    r.assert_standing();
    r.assert_log_complete_up_to(4.0);
}

#[test]
fn sensor_spikes_are_rejected_as_implausible_without_safe_mode() {
    let r = run_fault("spike_sensors");
    assert!(r.status.success(), "{:#?}", r.faults);
    r.assert_has("spikes in 3 sensor frames from t=1.500 s");
    r.assert_has("rt-loop: 3 sensor frames rejected as implausible (spikes)");
    assert!(!r.has("rt-loop: safe mode"), "3 faulty cycles stay below the limit of 5: {:#?}", r.faults);
    assert_eq!(r.rt("sensor_frames_implausible").as_u64(), Some(3));
    r.assert_standing();
    r.assert_log_complete_up_to(4.0);
}

#[test]
fn out_of_sequence_sensor_frames_are_ignored() {
    let r = run_fault("out_of_order_sensors");
    assert!(r.status.success(), "{:#?}", r.faults);
    r.assert_has("10 old sensor frames published again, out of sequence, at t=1.500 s (injected)");
    assert!(
        r.faults.iter().any(|f| f.starts_with("rt-loop: ")
            && f.ends_with("sensor frames out of sequence (not newer than the last) ignored")),
        "{:#?}",
        r.faults
    );
    // The rt-loop's subscriber buffer keeps the newest few of the replayed frames; each that
    // reached it was ignored, and the frames used stay in strict sequence.
    assert!(r.rt("out_of_order_frames").as_u64().unwrap() >= 1, "{}", r.rt("out_of_order_frames"));
    for pair in r.telemetry.windows(2) {
        assert!(pair[1].2 > pair[0].2, "sensor frames used out of sequence: {pair:?}");
    }
    r.assert_standing();
    r.assert_log_complete_up_to(4.0);
}

#[test]
fn a_rogue_command_publisher_is_refused_and_named() {
    let r = run_fault("rogue_publisher");
    assert!(r.status.success(), "{:#?}", r.faults);
    r.assert_injected_at("rogue command publisher refused at t=");
    assert_eq!(r.faults.len(), 1, "nothing else happened: {:#?}", r.faults);
    assert_eq!(r.summary["processes"]["hal"]["commands_out_of_order"].as_u64(), Some(0));
    r.assert_standing();
    r.assert_log_complete_up_to(4.0);
}

#[test]
fn a_servo_alarm_while_walking_stops_the_walk_and_the_robot_stands() {
    let run = run_fault("servo_alarm_walk");
    assert!(run.status.success(), "{:#?}", run.faults);
    assert_eq!(run.summary["fell"], false, "{:#?}", run.faults);
    assert_eq!(run.summary["sim_time_s"].as_f64(), Some(10.0), "the run went on to its end");
    run.assert_has("hal: servo alarm at t=4.000 s (injected)");
    run.assert_has("rt-loop: the HAL reported a hardware fault at t=4.0");
    let walking = run.rt("walking");
    let stopped = walking["walking_stopped_at_s"].as_f64().unwrap_or_else(|| panic!("{walking}"));
    assert!((4.0..4.02).contains(&stopped), "walking stopped at {stopped} s");
    assert!(walking.get("walking_resumed_at_s").expect("the walk reports it").is_null(), "{walking}");
    // Mid-plan: some steps made, not all of them.
    let (done, planned) = (walking["steps_completed"].as_u64().unwrap(), walking["steps_planned"].as_u64().unwrap());
    assert!(done >= 2 && done < planned, "{done} of {planned} steps");
    assert_eq!(run.summary["goal_reached"], false);
}
