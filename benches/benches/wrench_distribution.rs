//! Wrench distribution QP (docs/design.md §10 budget: p50 <= 10 us, p99 <= 30 us): double support with a
//! ZMP moving inside and outside the support, warm-started as in the loop; single support.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rt_loop::wrench_distribution::{Foot, Params, WorldWrench, WrenchDistribution};

fn bench(c: &mut Criterion) {
    let foot = |y: f64, left: bool| Foot {
        pose: Isometry3::from_parts(Translation3::new(0.0, y, 0.0), UnitQuaternion::identity()),
        x: [-0.08, 0.08],
        y: if left { [-0.028, 0.048] } else { [-0.048, 0.028] },
    };
    let feet = [foot(0.09, true), foot(-0.09, false)];
    let params = Params::hrp4_defaults();
    let mut wd = WrenchDistribution::new();
    let mut k = 0u64;
    let mut desired = move || {
        k += 1;
        let t = k as f64 * 0.005;
        let zmp = Vector3::new(0.12 * (2.0 * t).sin(), 0.15 * (1.3 * t).cos(), 0.0);
        let force = Vector3::new(5.0 * t.sin(), 0.0, 420.0);
        WorldWrench { force, moment: zmp.cross(&force) }
    };
    c.bench_function("wrench_distribution_double_support", |b| {
        b.iter(|| wd.double_support(&params, &desired(), &feet, 0.5))
    });
    // The budget is on percentiles: time 20000 warm-started solves one by one.
    let mut h = rt_support::LatencyHistogram::new();
    let mut iterations = 0;
    for _ in 0..20_000 {
        let w = desired();
        let t0 = rt_support::clock::monotonic_ns();
        let d = wd.double_support(&params, &w, &feet, 0.5);
        h.record(rt_support::clock::monotonic_ns() - t0);
        iterations = iterations.max(d.iterations);
    }
    println!(
        "wrench_distribution_double_support percentiles: p50 {:.2} us, p99 {:.2} us, max {:.2} us (max iterations {iterations})",
        h.quantile(0.5) as f64 / 1e3,
        h.quantile(0.99) as f64 / 1e3,
        h.max() as f64 / 1e3
    );
    let mut wd = WrenchDistribution::new();
    let mut k = 0u64;
    c.bench_function("wrench_distribution_single_support", |b| {
        b.iter(|| {
            k += 1;
            let zmp = Vector3::new(0.1 * (k as f64 * 0.01).sin(), 0.09 + 0.05 * (k as f64 * 0.013).cos(), 0.0);
            let force = Vector3::new(0.0, 0.0, 420.0);
            wd.single_support(&params, &WorldWrench { force, moment: zmp.cross(&force) }, &feet[0], 0)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
