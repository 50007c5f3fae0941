//! Whole-body IK step on the full HRP-4C model (docs/design.md §10 budget: p50 <= 50 us): feet, CoM,
//! pelvis and chest tasks, posture, 36 velocity unknowns; whole, and split as the rt-loop runs it
//! (the preparation after a command, the step from the next frame: docs/design.md §5 step 7).

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_model::RobotConfig;
use rt_loop::whole_body_ik::{Params, Targets, WholeBodyIk};

fn bench(c: &mut Criterion) {
    let config = RobotConfig::hrp4c_defaults().unwrap();
    let model = config.load_model().unwrap();
    let q = config.half_sitting_posture(&model);
    let base = Isometry3::from_parts(Translation3::new(0.03, 0.0, 0.74), UnitQuaternion::identity());
    let mut ik = WholeBodyIk::new(&model, &config, "CHEST_Y_LINK", base, &q).unwrap();
    let (com, feet, pelvis, chest) = ik.current(&model);
    let params = Params::hrp4_defaults();
    let mut k = 0u64;
    let mut targets = move || {
        k += 1;
        let t = k as f64 * 0.005;
        Targets {
            com: com + Vector3::new(0.0, 0.03 * t.sin(), 0.0),
            com_velocity: Vector3::zeros(),
            feet,
            pelvis,
            chest,
        }
    };
    // A step that prepares itself (kinematics, Jacobians, factor, then the solve), then the
    // two halves as the rt-loop runs them: the step from a frame, prepared after the previous
    // command, and the preparation.
    c.bench_function("whole_body_ik_step", |b| b.iter(|| ik.step(&model, &params, &targets(), 0.005).len()));
    c.bench_function("whole_body_ik_prepared_step", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                ik.prepare(&model, &params);
                let t = targets();
                let t0 = std::time::Instant::now();
                std::hint::black_box(ik.step(&model, &params, &t, 0.005).len());
                total += t0.elapsed();
            }
            total
        })
    });
    c.bench_function("whole_body_ik_prepare", |b| b.iter(|| ik.prepare(&model, &params)));
    let mut h = rt_support::LatencyHistogram::new();
    for _ in 0..5000 {
        let t = targets();
        let t0 = rt_support::clock::monotonic_ns();
        ik.step(&model, &params, &t, 0.005);
        h.record(rt_support::clock::monotonic_ns() - t0);
    }
    println!(
        "whole_body_ik_step percentiles: p50 {:.2} us, p99 {:.2} us, max {:.2} us",
        h.quantile(0.5) as f64 / 1e3,
        h.quantile(0.99) as f64 / 1e3,
        h.max() as f64 / 1e3
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
