//! One conformance test for every HAL backend, generic over [`Backend`]: run on the MuJoCo
//! simulation and on the mock iob library (`iob-mock`, loaded through the robot's code path).
//! What the HAL's loop relies on: frames of the right size with finite readings, time advancing
//! one control period per step, a held command holding the posture, a commanded joint reaching
//! its target, no fault on a healthy robot, the simulation probe only where there is one, and a
//! clean stop.

use hal_hrp4::backend::Backend;
use hal_hrp4::iob::{IobBackend, IobOptions};
use hal_hrp4::mujoco_sim::{MujocoSim, SimOptions};
use robot_model::scenario::CONTROL_PERIOD_NS;
use robot_model::{Model, RobotConfig};
use shm_types::SensorFrame;

fn conformance(backend: &mut dyn Backend, model: &Model, simulated: bool) {
    let n = backend.joint_count();
    assert_eq!(n, model.joint_count());
    let mut frame = SensorFrame::zeroed();
    backend.read_sensors(&mut frame);
    assert_eq!(frame.joint_count as usize, n);
    let finite = |f: &SensorFrame| {
        f.q[..n].iter().chain(&f.dq[..n]).all(|v| v.is_finite())
            && f.foot_wrench.iter().all(|w| w.force.iter().chain(&w.torque).all(|v| v.is_finite()))
            && f.imu.angular_velocity.iter().chain(&f.imu.linear_acceleration).all(|v| v.is_finite())
    };
    assert!(finite(&frame), "{frame:?}");
    let q0 = frame.q[..n].to_vec();
    // Holding the measured posture, time advances one period per step.
    let t0 = backend.time_ns();
    for k in 1..=40 {
        backend.write_command(&q0);
        backend.step();
        assert_eq!(backend.time_ns() - t0, k * CONTROL_PERIOD_NS);
        backend.read_sensors(&mut frame);
        assert!(finite(&frame));
    }
    // Position servos under load settle within their compliance (the simulation's PD servos
    // sag under gravity by up to about 10 mrad; the mock's are ideal).
    for (j, (q, q0)) in frame.q[..n].iter().zip(&q0).enumerate() {
        assert!((q - q0).abs() < 0.02, "joint {j} ({}) drifted to {q} from {q0}", model.joints[j].name);
    }
    let worst = frame.q[..n].iter().zip(&q0).map(|(q, q0)| (q - q0).abs()).fold(0.0, f64::max);
    eprintln!("largest posture error holding the measured posture: {worst:.4} rad");
    // A joint that carries little load follows a 0.02 rad step within 0.25 s.
    let j = model.joint("NECK_Y").expect("the HRP-4C model has NECK_Y");
    let mut target = q0.clone();
    target[j] += 0.02;
    for _ in 0..50 {
        backend.write_command(&target);
        backend.step();
    }
    backend.read_sensors(&mut frame);
    assert!((frame.q[j] - target[j]).abs() < 2e-3, "NECK_Y at {} for {}", frame.q[j], target[j]);
    assert!(backend.take_fault().is_none());
    assert!(!backend.hardware_fault());
    assert_eq!(backend.simulation().is_some(), simulated);
    if let Some(sim) = backend.simulation() {
        let mut truth = shm_types::GroundTruth::zeroed();
        sim.ground_truth(&mut truth);
        assert!(truth.base_position.iter().all(|v| v.is_finite()) && truth.base_position[2] > 0.3, "{truth:?}");
        assert!(sim.fall_time_ns().is_none());
    }
    // The end of the run: a healthy backend stops (the robot's library unlocked and closed, each
    // call checked), and a second stop does nothing.
    assert_eq!(backend.stop(), Ok(()));
    assert_eq!(backend.stop(), Ok(()));
}

fn model() -> (RobotConfig, Model) {
    let config = RobotConfig::hrp4c_defaults().unwrap();
    let model = config.load_model().unwrap();
    (config, model)
}

#[test]
fn the_mujoco_simulation_conforms() {
    let (config, model) = model();
    let mut sim = MujocoSim::new(&model, &config, &SimOptions::default()).unwrap();
    conformance(&mut sim, &model, true);
}

#[test]
fn the_iob_backend_on_the_mock_library_conforms() {
    // The mock (30 joints by default, the header's conventions) is built into the target
    // directory beside this test's `deps/`.
    let exe = std::env::current_exe().unwrap();
    let library = exe.parent().and_then(|d| d.parent()).unwrap().join("libiob_mock.so");
    assert!(library.exists(), "{} missing: cargo build --release --workspace --lib builds it", library.display());
    let (config, model) = model();
    let n = model.joint_count();
    let mut robot = IobBackend::open(&IobOptions {
        library,
        joint_of_iob: (0..n).map(Some).collect(),
        joint_names: model.joints.iter().map(|j| j.name.clone()).collect(),
        model_joints: n,
        force_sensors: config.iob.force_sensors,
        imu: config.iob.imu,
        period_ns: CONTROL_PERIOD_NS,
        signal_success: 1,
        jid_all: false,
        gains: None,
        status_period: 20,
        max_driver_temperature: 80.0,
        calibration: None,
    })
    .unwrap();
    conformance(&mut robot, &model, false);
}
