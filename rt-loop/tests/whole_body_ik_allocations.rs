//! The whole-body IK allocates nothing after construction: 1000 steps under the counting allocator.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_model::RobotConfig;
use rt_loop::whole_body_ik::{Params, Targets, WholeBodyIk};
use rt_support::alloc_counter::thread_heap_allocations;

#[global_allocator]
static ALLOCATOR: rt_support::CountingAllocator = rt_support::CountingAllocator;

#[test]
fn a_thousand_ik_steps_make_no_heap_allocation() {
    let config = RobotConfig::hrp4c_defaults().unwrap();
    let model = config.load_model().unwrap();
    let q = config.half_sitting_posture(&model);
    let base = Isometry3::from_parts(Translation3::new(0.03, 0.0, 0.74), UnitQuaternion::identity());
    let mut ik = WholeBodyIk::new(&model, &config, "CHEST_Y_LINK", base, &q).unwrap();
    let (com, feet, pelvis, chest) = ik.current(&model);
    let params = Params::hrp4_defaults();
    let before = thread_heap_allocations();
    for k in 0..1000 {
        let t = k as f64 * 0.005;
        let targets = Targets {
            com: com + Vector3::new(0.0, 0.03 * t.sin(), 0.0),
            com_velocity: Vector3::zeros(),
            feet,
            pelvis,
            chest,
        };
        ik.step(&model, &params, &targets, 0.005);
    }
    assert_eq!(thread_heap_allocations(), before, "no heap allocation in 1000 IK steps");
}
