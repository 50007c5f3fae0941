//! Forward kinematics, CoM and Jacobians of the HRP-4C model: the building blocks of every
//! stage of the cycle.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Matrix3xX, Matrix6xX, Vector3};
use robot_model::{kinematics, Data, RobotConfig};
use rt_loop::anchor_estimate::AnchorEstimate;
use shm_types::SensorFrame;

fn bench(c: &mut Criterion) {
    let config = RobotConfig::hrp4c_defaults().unwrap();
    let model = config.load_model().unwrap();
    let q = config.half_sitting_posture(&model);
    let mut data = Data::new(&model);
    let base = Isometry3::identity();
    c.bench_function("forward_kinematics_and_com", |b| {
        b.iter(|| kinematics::forward_kinematics(&model, &mut data, &base, std::hint::black_box(&q)))
    });
    kinematics::forward_kinematics(&model, &mut data, &base, &q);
    let foot = model.link("LeftFootCenter").unwrap();
    let mut jac = Matrix6xX::zeros(model.dof());
    c.bench_function("frame_jacobian_left_sole", |b| {
        b.iter(|| kinematics::frame_jacobian(&model, &data, foot, &Vector3::zeros(), &mut jac))
    });
    let mut com_jac = Matrix3xX::zeros(model.dof());
    c.bench_function("com_jacobian", |b| b.iter(|| kinematics::com_jacobian(&model, &data, &mut com_jac)));
    let mut frame = SensorFrame::zeroed();
    frame.joint_count = q.len() as u32;
    frame.q[..q.len()].copy_from_slice(&q);
    let mut estimate = AnchorEstimate::new(&model, &config);
    c.bench_function("anchor_estimate_update", |b| b.iter(|| estimate.update(&model, std::hint::black_box(&frame))));
}

criterion_group!(benches, bench);
criterion_main!(benches);
