//! The wrench distribution allocates nothing: 1000 solves under the counting allocator.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rt_loop::wrench_distribution::{Foot, Params, WorldWrench, WrenchDistribution};
use rt_support::alloc_counter::thread_heap_allocations;

#[global_allocator]
static ALLOCATOR: rt_support::CountingAllocator = rt_support::CountingAllocator;

#[test]
fn a_thousand_distributions_make_no_heap_allocation() {
    let foot = |y: f64, left: bool| Foot {
        pose: Isometry3::from_parts(Translation3::new(0.0, y, 0.0), UnitQuaternion::identity()),
        x: [-0.08, 0.08],
        y: if left { [-0.028, 0.048] } else { [-0.048, 0.028] },
    };
    let feet = [foot(0.09, true), foot(-0.09, false)];
    let params = Params::hrp4_defaults();
    let mut wd = WrenchDistribution::new();
    let before = thread_heap_allocations();
    let mut total = 0.0;
    for k in 0..1000 {
        let zmp = Vector3::new(0.15 * ((k as f64) * 0.01).sin(), 0.2 * ((k as f64) * 0.013).cos(), 0.0);
        let force = Vector3::new(0.0, 0.0, 420.0);
        let desired = WorldWrench { force, moment: zmp.cross(&force) };
        let d = if k % 3 == 0 {
            wd.single_support(&params, &desired, &feet[0], 0)
        } else {
            wd.double_support(&params, &desired, &feet, 0.5)
        };
        total += d.feet[0].force.z;
    }
    assert_eq!(thread_heap_allocations(), before, "no heap allocation in 1000 solves");
    assert!(total > 0.0);
}
