//! Lockstep simulation speed: one 5 ms control period of the MuJoCo plant of the full HRP-4C model
//! (command, five 1 ms physics steps, sensors), standing in half-sitting. The real-time factor is
//! 5 ms divided by the time per period (budget: at least 5x, docs/design.md §10).

use criterion::{criterion_group, criterion_main, Criterion};
use hal_hrp4::backend::Backend;
use hal_hrp4::mujoco_sim::{MujocoSim, SimOptions};
use robot_model::RobotConfig;
use shm_types::SensorFrame;

fn bench(c: &mut Criterion) {
    let config = RobotConfig::hrp4c_defaults().unwrap();
    let model = config.load_model().unwrap();
    let q = config.half_sitting_posture(&model);
    let mut sim = MujocoSim::new(&model, &config, &SimOptions::default()).unwrap();
    let mut frame = SensorFrame::zeroed();
    // Settle first, so the measured periods have their steady-state contacts.
    for _ in 0..200 {
        sim.write_command(&q);
        sim.step();
    }
    c.bench_function("simulation_control_period", |b| {
        b.iter(|| {
            sim.write_command(&q);
            sim.step();
            sim.read_sensors(&mut frame);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
