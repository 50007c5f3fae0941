//! Solve times of the pattern generators against docs/design.md §10: the LMPC re-solve (N = 16, both
//! horizontal axes) on the pendulum benchmark's walk, and one foot-guided evaluation (nominal, and
//! with step-timing adaptation), the VHIP capture problem (n = 10, a step up; and its vertical
//! part alone, as the walking VHIP solves it), and one whole walking preview (400 samples of 5 ms; the LMPC's 320, its horizon)
//! per generator on the staircase plan. And a walk on command's re-plan (its footsteps placed
//! again for a new command, the timeline laid out anew, the LMPC preview) after 1 and after 30
//! minutes of walking: it must not grow with the walk (docs/walking.md, "Walking on command").

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Vector2, Vector3};
use pattern_worker::capture_problem::{CaptureProblem, Params as CaptureParams};
use pattern_worker::commanded_walk::{scripted, CommandInForce, CommandedWalk};
use pattern_worker::foot_guided::{self, Rect, TimingBounds};
use pattern_worker::pendulum_harness::{Controller, LmpcController};
use pattern_worker::walking_pattern::WalkingPattern;
use robot_model::footstep_plan::Plan;
use robot_model::scenario::{Generator, CONTROL_PERIOD_S};
use robot_model::walk_command::WalkCommand;
use robot_model::{Model, RobotConfig};
use shm_types::{PlanRequest, Preview};

fn lmpc(c: &mut Criterion) {
    let mut controller = LmpcController::new();
    // Mid-walk: single support on the first footstep, CoM on its way.
    let (com, cd, z) = (Vector2::new(0.21, 0.087), Vector2::new(0.26, 0.04), Vector2::new(0.246, 0.126));
    c.bench_function("lmpc_resolve_n16_both_axes", |b| {
        b.iter(|| std::hint::black_box(controller.zmp(2.5, &com, &cd, &z)));
    });
}

fn foot_guided_control(c: &mut Criterion) {
    let omega = (9.81f64 / 1.0).sqrt();
    let (z_s, z_e) = (Vector2::new(0.2, 0.0), Vector2::new(0.4, 0.0));
    let support = Rect::around(&z_s, &Vector2::new(0.1, 0.05));
    let bounds = TimingBounds { min_remaining: 0.1, max_remaining: 1.2 };
    let nominal = z_s + (z_e - z_s) * (-omega * 0.8f64).exp();
    c.bench_function("foot_guided_nominal", |b| {
        b.iter(|| std::hint::black_box(foot_guided::control(&nominal, &z_s, &z_e, omega, 0.8, &support, &bounds)));
    });
    let pushed = Vector2::new(0.36, 0.0);
    c.bench_function("foot_guided_with_timing_adaptation", |b| {
        b.iter(|| std::hint::black_box(foot_guided::control(&pushed, &z_s, &z_e, omega, 0.8, &support, &bounds)));
    });
}

fn capture_problem(c: &mut Criterion) {
    let mut solver = CaptureProblem::new(CaptureParams::for_height(0.8));
    // A step up: the CoM 10 cm below its final height, rising, moving onto the foot.
    let mut corners =
        [Vector2::new(-0.03, -0.04), Vector2::new(0.13, -0.04), Vector2::new(0.13, 0.04), Vector2::new(-0.03, 0.04)];
    let foot = robot_model::convex_polygon::ConvexPolygon::hull(&mut corners);
    let (com, cd) = (Vector3::new(-0.03, 0.01, 0.7), Vector3::new(0.15, 0.0, 0.2));
    c.bench_function("vhip_capture_problem_n10", |b| {
        b.iter(|| std::hint::black_box(solver.solve(&com, &cd, &foot, 0.0).expect("capturable")));
    });
    // The staircase's step up: at rest 0.635 m above the new tread, to rest 0.82 m above it.
    let mut vertical = CaptureProblem::new(CaptureParams::for_height(0.82));
    let omega = vertical.params().omega_bounds();
    c.bench_function("vhip_capture_problem_vertical_step_up", |b| {
        b.iter(|| std::hint::black_box(vertical.solve_vertical(0.635, 0.0, 0.185, omega).expect("capturable")));
    });
}

/// The shipped configuration, its model and the shipped plan `name` (`plans/`).
fn shipped_plan(name: &str) -> (RobotConfig, Model, Plan) {
    let config = RobotConfig::hrp4c_defaults().unwrap();
    let model = config.load_model().unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../plans").join(name);
    let plan = Plan::from_file(&path, &model, &config).unwrap();
    (config, model, plan)
}

fn walking_previews(c: &mut Criterion) {
    let (config, _, plan) = shipped_plan("hrp4_staircase.toml");
    let mut preview = Box::new(Preview::zeroed());
    // Mid-climb: the request of the reference state 3.1 s in (the double support onto tread 1).
    for (generator, name) in
        [(Generator::Lmpc, "lmpc"), (Generator::FootGuided, "foot_guided"), (Generator::Vhip, "vhip")]
    {
        let mut pattern = WalkingPattern::new(&plan, &config, generator);
        let mut request = PlanRequest::zeroed();
        request.com = [0.0, 0.0, 0.82];
        pattern.plan_once(&request, &mut preview);
        let state = preview.samples[0];
        request.pattern_cycle = 620;
        request.cycle = 620;
        request.com = [0.14, 0.0, 0.83];
        request.com_velocity = [0.35, 0.17, 0.1];
        request.com_acceleration = state.com_acceleration;
        c.bench_function(&format!("walking_preview_{name}"), |b| {
            b.iter(|| {
                pattern.plan_once(&request, &mut preview);
                std::hint::black_box(preview.samples[preview.sample_count as usize - 1].com)
            })
        });
    }
}

fn commanded_walk_replan(c: &mut Criterion) {
    let (config, model, gait) = shipped_plan("gait_walk.toml");
    let mut preview = Box::new(Preview::zeroed());
    // A drive changing its command every 2 s between turning and walking forward, never stopping.
    let script: Vec<WalkCommand> = (0..1000)
        .map(|k| {
            let (vx, wz) = if k % 2 == 0 { (0.0, 0.1) } else { (0.1, 0.0) };
            WalkCommand { t: 1.0 + 2.0 * k as f64, vx, vy: 0.0, wz, stop: false }
        })
        .collect();
    for minutes in [1, 30] {
        let mut walk = CommandedWalk::new(&gait, &model, &config, Generator::Lmpc);
        let mut request = PlanRequest::zeroed();
        request.com = [0.0, 0.0, 0.78];
        let end = (minutes * 60 * 200) as u64;
        for cycle in (0..end).step_by(20) {
            (request.cycle, request.pattern_cycle) = (cycle, cycle);
            walk.plan_once(&request, scripted(&script, cycle as f64 * CONTROL_PERIOD_S), &mut preview);
            let s = preview.samples[20];
            (request.com, request.com_velocity, request.com_acceleration) = (s.com, s.com_velocity, s.com_acceleration);
        }
        (request.cycle, request.pattern_cycle) = (end, end);
        // A new command at every request: the steps ahead placed again, the timeline laid out anew.
        let mut id = 1_000_000;
        c.bench_function(&format!("commanded_walk_replan_after_{minutes}_min"), |b| {
            b.iter(|| {
                id += 1;
                let velocity = if id % 2 == 0 { [0.1, 0.0, 0.0] } else { [0.0, 0.0, 0.1] };
                walk.plan_once(&request, Some(CommandInForce { id, velocity, stop: false }), &mut preview);
                std::hint::black_box(preview.samples[preview.sample_count as usize - 1].com)
            })
        });
    }
}

criterion_group!(benches, lmpc, foot_guided_control, capture_problem, walking_previews, commanded_walk_replan);
criterion_main!(benches);
