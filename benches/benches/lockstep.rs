//! The whole stack's lockstep speed against the simulation's own, measured alternately in one
//! run (this kind of machine drifts in speed from minute to minute, so only figures taken side by
//! side compare): per round, the simulation alone (one 5 ms control period of the MuJoCo plant:
//! command, physics, sensors; the median of 400 periods after settling) and then the three-process
//! stack (`stack run`, lockstep, real shared memory) on the stand and on the 2 m walk, read from
//! the summary's `processes.hal` (`real_time_factor`, `wall_per_period_us`).
//!
//! `cargo bench -p stack-benches --bench lockstep [-- ROUNDS]` after `cargo xtask test` or
//! `cargo build --release --bins` (it runs `target/release/stack`; without it, it says so and
//! exits 0).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use hal_hrp4::backend::Backend;
use hal_hrp4::mujoco_sim::{MujocoSim, SimOptions};
use robot_model::RobotConfig;
use serde_json::Value;
use shm_types::SensorFrame;

const SCENARIOS: [&str; 2] = ["scenarios/stand.toml", "scenarios/walking/walk_forward_lmpc.toml"];
const PERIOD_US: f64 = 5000.0;

/// Median wall time of one control period of the simulation alone [us].
fn simulation_period_us(sim: &mut MujocoSim, q: &[f64], frame: &mut SensorFrame) -> f64 {
    let mut times: Vec<f64> = (0..400)
        .map(|_| {
            let start = Instant::now();
            sim.write_command(q);
            sim.step();
            sim.read_sensors(frame);
            start.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Runs `scenario` on the stack; the HAL's summary.
fn stack_run(stack: &Path, root: &Path, scenario: &str, round: usize) -> Option<Value> {
    let summary = std::env::temp_dir().join(format!("hrp4-bench-lockstep-{}-{round}.json", std::process::id()));
    let status = Command::new(stack)
        .current_dir(root)
        .args(["run", scenario, "--summary"])
        .arg(&summary)
        .args(["--domain", &format!("bench_lockstep_{}", std::process::id())])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .ok()?;
    let text = std::fs::read_to_string(&summary).ok();
    let _ = std::fs::remove_file(&summary);
    if !status.success() {
        println!("lockstep: {scenario}: stack run exited with {status}");
        return None;
    }
    serde_json::from_str::<Value>(&text?).ok().map(|v| v["processes"]["hal"].clone())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let rounds: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(3);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let stack: PathBuf = root.join("target/release/stack");
    if !stack.exists() {
        println!("lockstep: no {} (cargo build --release --bins first); nothing to do", stack.display());
        return;
    }
    let config = RobotConfig::hrp4c_defaults().expect("the shipped robot configuration");
    let model = config.load_model().expect("the shipped model");
    let q = config.half_sitting_posture(&model);
    let mut sim = MujocoSim::new(&model, &config, &SimOptions::default()).expect("the simulation");
    let mut frame = SensorFrame::zeroed();
    for _ in 0..200 {
        sim.write_command(&q);
        sim.step();
    }
    println!("lockstep: {rounds} rounds, each the simulation alone then the stack, per scenario");
    println!(
        "{:<44} {:>5} {:>10} {:>9} {:>9} {:>7} {:>9} {:>9} {:>9}",
        "scenario", "round", "sim [us]", "sim [x]", "stack [x]", "ratio", "plant", "sensors", "waiting"
    );
    for scenario in SCENARIOS {
        let mut ratios = vec![];
        let mut factors = vec![];
        for round in 0..rounds {
            let sim_us = simulation_period_us(&mut sim, &q, &mut frame);
            let Some(hal) = stack_run(&stack, &root, scenario, round) else { continue };
            let factor = hal["real_time_factor"].as_f64().unwrap_or(f64::NAN);
            let wall = &hal["wall_per_period_us"];
            let ratio = factor / (PERIOD_US / sim_us);
            println!(
                "{scenario:<44} {round:>5} {sim_us:>10.0} {:>9.1} {factor:>9.1} {ratio:>7.2} {:>9.0} {:>9.0} {:>9.0}",
                PERIOD_US / sim_us,
                wall["plant"].as_f64().unwrap_or(f64::NAN),
                wall["sensors"].as_f64().unwrap_or(f64::NAN),
                wall["waiting_for_command"].as_f64().unwrap_or(f64::NAN),
            );
            ratios.push(ratio);
            factors.push(factor);
        }
        if !ratios.is_empty() {
            println!(
                "{scenario}: median {:.1}x real time, {:.2} of the simulation's own speed",
                median(factors),
                median(ratios)
            );
        }
    }
}
