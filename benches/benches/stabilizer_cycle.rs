//! The control part of the rt-loop cycle with the DCM stabilizer (docs/design.md §5 steps 2 and 4-7:
//! observer, DCM feedback, wrench distribution, whole-body admittance, whole-body IK), closed
//! loop on the MuJoCo plant of the full HRP-4C model, pushed forward and sideways every second so
//! that the distribution's active set and the admittance change. Only the controller is timed
//! (the plant steps between samples): from the frame to the command, and apart from it the next
//! cycle's preparation, which the rt-loop makes after publishing the command (the IK's
//! kinematics and factor, docs/design.md §5 step 7). Budget (docs/design.md §10): whole cycle p99
//! <= 150 us, max <= 500 us; the shared-memory read and publish are measured by `stack bench`. The
//! percentile pass also counts heap allocations inside both timed sections (budget 0).

use criterion::{criterion_group, criterion_main, Criterion};
use hal_hrp4::backend::{Backend, SimulationProbe};
use hal_hrp4::mujoco_sim::{MujocoSim, SimOptions};
use robot_model::scenario::{Push, CONTROL_PERIOD_S};
use robot_model::{Model, RobotConfig};
use rt_loop::anchor_estimate::AnchorEstimate;
use rt_loop::dcm_stabilizer::{DcmStabilizer, Params, Reference};
use rt_support::alloc_counter::heap_allocations;
use rt_support::clock::monotonic_ns;
use rt_support::LatencyHistogram;
use shm_types::SensorFrame;

#[global_allocator]
static ALLOCATOR: rt_support::CountingAllocator = rt_support::CountingAllocator;

struct Loop {
    model: Model,
    sim: MujocoSim,
    frame: SensorFrame,
    estimate: AnchorEstimate,
    stabilizer: DcmStabilizer,
    params: Params,
    command: Vec<f64>,
}

impl Loop {
    fn new() -> Self {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let q = config.half_sitting_posture(&model);
        // 8 N s pushes, alternating forward, left, backward, right, one per second for 40 s.
        let pushes = (0..40)
            .map(|k| {
                let dir = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]][k % 4];
                Push {
                    t: 1.0 + k as f64,
                    force: [80.0 * dir[0], 80.0 * dir[1], 0.0],
                    duration: 0.1,
                    link: "BODY".into(),
                }
            })
            .collect();
        let mut sim = MujocoSim::new(&model, &config, &SimOptions { pushes, ..SimOptions::default() }).unwrap();
        let mut frame = SensorFrame::zeroed();
        sim.write_command(&q);
        sim.step();
        sim.read_sensors(&mut frame);
        let mut estimate = AnchorEstimate::new(&model, &config);
        estimate.update(&model, &frame);
        let stabilizer = DcmStabilizer::new(&model, &config, &estimate, &frame.q[..q.len()]).unwrap();
        Self { model, sim, frame, estimate, stabilizer, params: config.stabilizer, command: q }
    }

    /// One control cycle up to its command (timed by the caller); [`Loop::prepare`] then
    /// prepares the next, as the rt-loop does after publishing the command.
    fn control(&mut self) {
        self.estimate.update(&self.model, &self.frame);
        self.stabilizer.process(
            &self.model,
            &self.params,
            &self.estimate,
            &Reference::default(),
            CONTROL_PERIOD_S,
            &mut self.command,
        );
    }

    fn prepare(&mut self) {
        self.stabilizer.prepare_next(&self.model, &self.params);
    }

    fn plant(&mut self) {
        self.sim.write_command(&self.command);
        self.sim.step();
        self.sim.read_sensors(&mut self.frame);
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn bench(c: &mut Criterion) {
    let mut l = Loop::new();
    for _ in 0..100 {
        l.control();
        l.prepare();
        l.plant();
    }
    // The cycle as the rt-loop runs it: from the frame to the command, the next cycle's
    // preparation after it (not timed here; its own percentiles below).
    c.bench_function("stabilizer_cycle", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                let t0 = std::time::Instant::now();
                l.control();
                total += t0.elapsed();
                l.prepare();
                l.plant();
            }
            total
        })
    });

    // Percentiles over 8000 cycles (40 s of the pushed robot).
    let mut l = Loop::new();
    for _ in 0..100 {
        l.control();
        l.prepare();
        l.plant();
    }
    let names = ["observer", "dcm_feedback", "distribution", "admittance", "ik", "cycle", "prepare_next"];
    let mut h: Vec<LatencyHistogram> = names.iter().map(|_| LatencyHistogram::new()).collect();
    let mut allocations = 0;
    let mut fell = false;
    for _ in 0..8000 {
        let before = heap_allocations();
        let t0 = monotonic_ns();
        l.estimate.update(&l.model, &l.frame);
        let t1 = monotonic_ns();
        l.stabilizer.process(&l.model, &l.params, &l.estimate, &Reference::default(), CONTROL_PERIOD_S, &mut l.command);
        let t2 = monotonic_ns();
        allocations += heap_allocations() - before;
        h[0].record(t1 - t0);
        for (k, ns) in l.stabilizer.last.stage_ns.iter().enumerate() {
            h[1 + k].record(u64::from(*ns));
        }
        h[5].record(t2 - t0);
        let before = heap_allocations();
        let t3 = monotonic_ns();
        l.prepare();
        h[6].record(monotonic_ns() - t3);
        allocations += heap_allocations() - before;
        l.plant();
        fell |= l.sim.fall_time_ns().is_some();
    }
    for (name, h) in names.iter().zip(&h) {
        println!(
            "stabilizer {name}: p50 {:.2} us, p99 {:.2} us, p99.9 {:.2} us, max {:.2} us",
            us(h.quantile(0.5)),
            us(h.quantile(0.99)),
            us(h.quantile(0.999)),
            us(h.max())
        );
    }
    println!("stabilizer: {allocations} heap allocations in 8000 cycles; robot fell: {fell}");
}

criterion_group!(benches, bench);
criterion_main!(benches);
