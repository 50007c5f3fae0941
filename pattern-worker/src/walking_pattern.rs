//! Previews of a walk: the footstep plan's timeline ([`crate::footstep_timeline`]) with the
//! horizontal CoM motion of the scenario's generator, re-planned from each request's state.
//!
//! The generators, each in its own file and named in the registry [`crate::generators`]:
//! `lmpc` ([`crate::lmpc_generator`]), `foot-guided` ([`crate::foot_guided_generator`], also the
//! fallback of the others when they fail) and `vhip` ([`crate::vhip_generator`]), behind
//! [`PatternGenerator`].
//!
//! The CoM height, the ZMP's height, the contact phase, the left-foot ratio and the sole targets
//! come from the timeline. The preview starts at the request's cycle, at the request's pattern
//! time (`pattern_cycle` x 5 ms, which the rt-loop keeps equal to its control time), so a lockstep
//! run is deterministic whatever the worker's speed.

use nalgebra::{Vector2, Vector3};
use robot_model::footstep_plan::Plan;
use robot_model::scenario::{Generator, CONTROL_PERIOD_NS, CONTROL_PERIOD_S};
use robot_model::RobotConfig;
use shm_types::{PlanRequest, Preview, PreviewSample, PREVIEW_CAPACITY};

use crate::foot_guided;
use crate::footstep_timeline::{FootstepTimeline, WALK_START_S};
use crate::lmpc::Params as LmpcParams;
use crate::swing::min_jerk;

/// Weight of the LMPC's DCM tracking term (as in the pendulum benchmark).
pub const LMPC_DCM_WEIGHT: f64 = 10.0;
/// Gain of the foot-guided final-stance DCM feedback (`z = z_ref + k (xi - xi_ref)`, k > 1).
pub const FINAL_DCM_GAIN: f64 = 3.0;

/// Counters of the planning.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PatternStats {
    /// Previews written.
    pub previews: u64,
    /// LMPC solves whose terminal constraints had to be softened.
    pub lmpc_fallbacks: u64,
    /// LMPC solves that failed (the preview was then planned by foot-guided control).
    pub lmpc_failures: u64,
    /// Foot-guided (and VHIP) samples whose ZMP had to be clamped into the box.
    pub zmp_clamped: u64,
    /// VHIP capture problems solved.
    pub capture_solves: u64,
    /// VHIP capture problems without a solution (the preview was then planned by foot-guided
    /// control at constant height).
    pub capture_failures: u64,
    /// Largest residual of the vertical boundedness condition over the capture solutions [m/s].
    pub capture_residual_max: f64,
    /// Walks re-timed to resume from rest after a halt.
    pub resumes: u64,
}

/// The CoM state a preview starts from (the request's).
#[derive(Debug, Clone, Copy)]
pub struct ComState {
    /// Position [m].
    pub c: Vector3<f64>,
    /// Velocity [m/s].
    pub cd: Vector3<f64>,
    /// Acceleration [m/s^2].
    pub cdd: Vector3<f64>,
}

/// What a generator plans with: the plan's timeline, its LIPM natural frequency, and the
/// counters it adds to.
pub struct Planning<'a> {
    /// The plan laid out on the 5 ms grid.
    pub timeline: &'a FootstepTimeline,
    /// `omega` of the plan's CoM height [1/s].
    pub omega: f64,
    /// The planning's counters.
    pub counts: &'a mut PatternStats,
}

/// A walking-pattern generator: the CoM motion of a preview along the plan's timeline, from the
/// request's state. One file implements it and one line of [`crate::generators`] names it.
pub trait PatternGenerator {
    /// Writes the first [`Self::planned_samples`] samples of `preview` from the CoM state `com` at
    /// pattern time `t0` [s] (its horizontal motion, and its vertical one when
    /// [`Self::plans_height`]); false when it could not, and foot-guided control plans that
    /// preview instead.
    fn plan(&mut self, planning: &mut Planning<'_>, t0: f64, com: &ComState, preview: &mut Preview) -> bool;

    /// Samples of a preview the generator plans: its horizon, up to the preview's capacity (2 s).
    /// The preview ends there: a worker that stops answering leaves the robot the last state the
    /// generator planned to halt from.
    fn planned_samples(&self) -> usize {
        PREVIEW_CAPACITY
    }

    /// Adds a failed [`Self::plan`] to the counters.
    fn record_failure(&self, _counts: &mut PatternStats) {}

    /// Whether the generator plans the CoM height itself (else it rises from the robot's height
    /// to the plan's over the standing time).
    fn plans_height(&self) -> bool {
        false
    }

    /// LMPC solves whose terminal constraints had to be softened.
    fn lmpc_fallbacks(&self) -> u64 {
        0
    }
}

/// The walking pattern of one plan.
pub struct WalkingPattern {
    timeline: FootstepTimeline,
    /// The plan's initial double support, that of a walk resumed from rest [s].
    resume_transfer: f64,
    /// Pattern cycle of the last halt the timeline was re-timed for.
    resumed_from: Option<u64>,
    generator: Box<dyn PatternGenerator>,
    omega: f64,
    initial_height: Option<f64>,
    /// Counters (the LMPC's fallbacks are its own, see [`WalkingPattern::stats`]).
    counts: PatternStats,
}

/// The LMPC's parameters of each axis for `plan`: this project's weights, or the plan's
/// `mpc.weights` (lipm_walking_controller's, same cost terms: jerk, velocity error per axis, ZMP
/// error), the DCM tracking term (this project's addition) and the soft-terminal fallback keeping
/// their ratio to the ZMP weight.
pub fn lmpc_params(plan: &Plan) -> [LmpcParams; 2] {
    let base = LmpcParams { weight_dcm: LMPC_DCM_WEIGHT, ..LmpcParams::hrp4(plan.com_height) };
    let Some(mpc) = &plan.mpc else { return [base; 2] };
    let w = &mpc.weights;
    let scale = w.zmp / base.weight_zmp;
    [0, 1].map(|axis| LmpcParams {
        weight_jerk: w.jerk,
        weight_zmp: w.zmp,
        weight_velocity: w.vel[axis],
        weight_dcm: base.weight_dcm * scale,
        weight_terminal_fallback: base.weight_terminal_fallback * scale,
        ..base
    })
}

impl WalkingPattern {
    /// The pattern of `plan` for the soles of `config`, planned by the scenario's `generator`
    /// (the registry [`crate::generators`]).
    pub fn new(plan: &Plan, config: &RobotConfig, generator: Generator) -> Self {
        Self::with_generator(plan, config, crate::generators::generator(generator, plan))
    }

    /// The pattern of `plan` for the soles of `config`, planned by `generator`.
    pub fn with_generator(plan: &Plan, config: &RobotConfig, generator: Box<dyn PatternGenerator>) -> Self {
        let timeline = FootstepTimeline::new(plan, config, CONTROL_PERIOD_S);
        let omega = timeline.omega();
        Self {
            timeline,
            resume_transfer: plan.init_dsp_duration,
            resumed_from: None,
            generator,
            omega,
            initial_height: None,
            counts: PatternStats::default(),
        }
    }

    /// Counters of the planning so far.
    pub fn stats(&self) -> PatternStats {
        PatternStats { lmpc_fallbacks: self.generator.lmpc_fallbacks(), ..self.counts }
    }

    /// Replaces the timeline (a walk on command placed its footsteps again), keeping the
    /// generator, its state and the counters.
    pub fn set_timeline(&mut self, timeline: FootstepTimeline) {
        self.omega = timeline.omega();
        self.timeline = timeline;
    }

    /// The timeline.
    pub fn timeline(&self) -> &FootstepTimeline {
        &self.timeline
    }

    /// Writes into `preview` the pattern from `request`'s cycle and state.
    pub fn plan_once(&mut self, request: &PlanRequest, preview: &mut Preview) {
        // The CoM height moves from where the robot stands to the plan's over the standing time.
        let h0 = *self.initial_height.get_or_insert(request.com[2]);
        let t0 = request.pattern_cycle as f64 * CONTROL_PERIOD_S;
        // The walk stands halted at rest there: the rest of it is re-timed to go on from rest
        // (once per halt).
        if request.is_halted() && self.resumed_from != Some(request.pattern_cycle) {
            self.resumed_from = Some(request.pattern_cycle);
            let rest = Vector2::new(request.com[0], request.com[1]);
            if self.timeline.resume_at(t0, &rest, self.resume_transfer) {
                self.counts.resumes += 1;
            }
        }
        let com = ComState {
            c: Vector3::from(request.com),
            cd: Vector3::from(request.com_velocity),
            cdd: Vector3::from(request.com_acceleration),
        };
        let mut planning = Planning { timeline: &self.timeline, omega: self.omega, counts: &mut self.counts };
        let planned = self.generator.plan(&mut planning, t0, &com, preview);
        let samples = if planned {
            self.generator.planned_samples()
        } else {
            self.generator.record_failure(&mut self.counts);
            let mut planning = Planning { timeline: &self.timeline, omega: self.omega, counts: &mut self.counts };
            let fallback = &mut crate::foot_guided_generator::FootGuidedGenerator;
            fallback.plan(&mut planning, t0, &com, preview);
            fallback.planned_samples()
        };
        preview.sample_count = samples.min(PREVIEW_CAPACITY) as u32;
        // The VHIP plans its own vertical motion, from the standing height too; the others rise
        // from the robot's height to the plan's over the standing time.
        let own_height = planned && self.generator.plans_height();
        let gap = self.timeline.com_height() + self.timeline.at(0.0).zmp.z - h0;
        for (k, s) in preview.samples.iter_mut().take(preview.sample_count as usize).enumerate() {
            let t = t0 + k as f64 * CONTROL_PERIOD_S;
            if t < WALK_START_S && !own_height {
                let (v, dv, ddv) = min_jerk(t / WALK_START_S);
                s.com[2] = h0 + gap * v;
                s.com_velocity[2] = gap * dv / WALK_START_S;
                s.com_acceleration[2] = gap * ddv / (WALK_START_S * WALK_START_S);
                s.dcm[2] = s.com[2];
            }
        }
        let end = t0 + preview.sample_count as f64 * CONTROL_PERIOD_S;
        preview.foothold_count = self.timeline.footholds(t0, end, &mut preview.footholds) as u32;
        preview.request_seq = request.header.seq;
        preview.start_cycle = request.cycle;
        preview.sample_period_ns = CONTROL_PERIOD_NS;
        self.counts.previews += 1;
    }
}

/// The preview sample at `t` for the horizontal CoM state `(c, cd, cdd)` and ZMP `z`, with the
/// timeline's CoM height, phase, left-foot ratio and sole targets.
pub fn sample(
    timeline: &FootstepTimeline,
    omega: f64,
    t: f64,
    c: Vector2<f64>,
    cd: Vector2<f64>,
    cdd: Vector2<f64>,
    z: Vector2<f64>,
) -> PreviewSample {
    let i = timeline.at(t);
    let xi = c + cd / omega;
    let mut sole_position = [[0.0; 3]; 2];
    let mut sole_yaw = [0.0; 2];
    let mut sole_pitch = [0.0; 2];
    for f in 0..2 {
        sole_position[f] = i.soles[f].0.into();
        sole_yaw[f] = i.soles[f].1;
        sole_pitch[f] = i.soles[f].2;
    }
    PreviewSample {
        com: [c.x, c.y, i.com_z[0]],
        com_velocity: [cd.x, cd.y, i.com_z[1]],
        com_acceleration: [cdd.x, cdd.y, i.com_z[2]],
        zmp: [z.x, z.y, i.zmp.z],
        dcm: [xi.x, xi.y, i.com_z[0]],
        omega,
        lambda: omega * omega,
        left_foot_ratio: i.left_foot_ratio,
        phase: i.phase.raw(),
        step: i.step,
        phase_remaining: (i.phase_end - t).max(0.0),
        sole_position,
        sole_yaw,
        sole_pitch,
        torso_pitch: i.torso_pitch,
    }
}

/// Foot-guided control's ZMP for the DCM `xi` at `t` with the natural frequency `omega`: the
/// tracking ZMP with the time left in the phase, in the final stance a DCM feedback; clamped into
/// the ZMP box (counted in `counts`).
pub fn guided_zmp(
    timeline: &FootstepTimeline,
    counts: &mut PatternStats,
    i: &crate::footstep_timeline::Instant,
    t: f64,
    xi: &Vector2<f64>,
    omega: f64,
) -> Vector2<f64> {
    let xi_ref = timeline.dcm(t);
    let z_ref = i.zmp.xy();
    let z = if i.phase_end.is_finite() {
        foot_guided::tracking_zmp(xi, &xi_ref, &z_ref, omega, (i.phase_end - t).max(CONTROL_PERIOD_S))
    } else {
        z_ref + (xi - xi_ref) * FINAL_DCM_GAIN
    };
    let clamped = i.zmp_box.clamp(&z);
    if clamped != z {
        counts.zmp_clamped += 1;
    }
    clamped
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture_problem::Params as CaptureParams;
    use shm_types::ContactPhase;

    fn pattern(generator: Generator, plan: &str) -> (WalkingPattern, Plan) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../plans").join(plan);
        let plan = Plan::from_file(&path, &model, &config).unwrap();
        (WalkingPattern::new(&plan, &config, generator), plan)
    }

    /// Replans every 0.1 s from the previous preview's sample (the rt-loop's reference state),
    /// as the worker runs, from the start to `end` [s]; hands each preview and its cycle to `each`.
    fn replan_along(p: &mut WalkingPattern, height: f64, end: f64, mut each: impl FnMut(u64, &Preview)) {
        let mut preview = Box::new(Preview::zeroed());
        let mut request = PlanRequest::zeroed();
        request.com = [0.0, 0.0, height];
        let end = (end / CONTROL_PERIOD_S) as u64;
        let mut cycle = 0;
        while cycle < end {
            request.cycle = cycle;
            request.pattern_cycle = cycle;
            p.plan_once(&request, &mut preview);
            each(cycle, &preview);
            let next = preview.samples[20];
            request.com = next.com;
            request.com_velocity = next.com_velocity;
            request.com_acceleration = next.com_acceleration;
            cycle += 20;
        }
    }

    /// [`replan_along`] over the whole walk; returns the samples used, one per 5 ms.
    fn walk(p: &mut WalkingPattern, height: f64) -> Vec<PreviewSample> {
        let end = p.timeline().end() + 1.5;
        let mut used = Vec::new();
        replan_along(p, height, end, |_, preview| used.extend_from_slice(&preview.samples[..20]));
        used
    }

    fn check_walk(generator: Generator) {
        let (mut p, plan) = pattern(generator, "walk_forward_2m.toml");
        let samples = walk(&mut p, 0.76);
        let tl = p.timeline().clone();
        let omega = tl.omega();
        for (k, s) in samples.iter().enumerate() {
            let t = k as f64 * CONTROL_PERIOD_S;
            let i = tl.at(t);
            let z = Vector2::new(s.zmp[0], s.zmp[1]);
            assert!(i.zmp_box.contains(&z, 2e-3), "{generator:?} t={t:.3}: zmp {z:?} outside {:?}", i.zmp_box);
            // The samples are the LIPM: cdd = omega^2 (c - z).
            for a in 0..2 {
                let lhs = s.com_acceleration[a];
                let rhs = omega * omega * (s.com[a] - s.zmp[a]);
                assert!((lhs - rhs).abs() < 1e-6, "t={t}: {lhs} vs {rhs}");
            }
            assert_eq!(ContactPhase::from_raw(s.phase), Some(i.phase));
        }
        let last = samples.last().unwrap();
        let goal = plan.goal();
        let err = ((last.com[0] - goal.x).powi(2) + (last.com[1] - goal.y).powi(2)).sqrt();
        let speed = (last.com_velocity[0].powi(2) + last.com_velocity[1].powi(2)).sqrt();
        assert!(err < 0.01 && speed < 0.01, "{generator:?}: final CoM {err} m from the goal at {speed} m/s");
        assert!((last.com[2] - plan.com_height).abs() < 1e-9);
        assert_eq!(p.stats().lmpc_failures, 0);
    }

    #[test]
    fn the_lmpc_preview_ends_with_its_horizon_on_a_state_it_planned_to_stop_from() {
        // Each preview of the 2 m walk, planned from the previous one's state every 0.1 s: it
        // holds the horizon's 1.6 s, and its last sample's DCM is on the ZMP reference there (the
        // terminal constraint): a robot whose worker stops answering halts from a captured state.
        let (mut p, _) = pattern(Generator::Lmpc, "walk_forward_2m.toml");
        let timeline = p.timeline().clone();
        let mut worst = 0.0f64;
        replan_along(&mut p, 0.76, timeline.end(), |cycle, preview| {
            assert_eq!(preview.sample_count, 320);
            let last = preview.samples[319];
            let z = timeline.at((cycle + 320) as f64 * CONTROL_PERIOD_S).zmp;
            worst = worst.max(((last.dcm[0] - z.x).powi(2) + (last.dcm[1] - z.y).powi(2)).sqrt());
        });
        assert_eq!(p.stats().lmpc_fallbacks, 0);
        assert!(worst < 1e-3, "the last DCM {worst} m from the ZMP reference");
        // Foot-guided control plans the whole 2 s.
        let (mut fg, _) = pattern(Generator::FootGuided, "walk_forward_2m.toml");
        let mut preview = Box::new(Preview::zeroed());
        fg.plan_once(&PlanRequest::zeroed(), &mut preview);
        assert_eq!(preview.sample_count, PREVIEW_CAPACITY as u32);
    }

    #[test]
    fn lmpc_walks_the_plan_with_the_zmp_in_its_boxes_and_stops_on_the_goal() {
        check_walk(Generator::Lmpc);
    }

    #[test]
    fn foot_guided_walks_the_plan_with_the_zmp_in_its_boxes_and_stops_on_the_goal() {
        check_walk(Generator::FootGuided);
    }

    #[test]
    fn the_vhip_climbs_the_staircase_plan_on_captured_heights_with_the_zmp_in_its_boxes() {
        let (mut p, plan) = pattern(Generator::Vhip, "hrp4_staircase.toml");
        let samples = walk(&mut p, 0.81);
        let tl = p.timeline().clone();
        let params = CaptureParams::for_height(plan.com_height);
        let stats = p.stats();
        assert_eq!(stats.capture_failures, 0);
        assert!(stats.capture_solves > 0);
        // The boundedness condition holds on every solution.
        assert!(stats.capture_residual_max < 1e-7, "{}", stats.capture_residual_max);
        let g = robot_model::pendulum::GRAVITY;
        let mut first_step_up_end = None;
        for (k, s) in samples.iter().enumerate() {
            let t = k as f64 * CONTROL_PERIOD_S;
            let i = tl.at(t);
            let z = Vector2::new(s.zmp[0], s.zmp[1]);
            assert!(i.zmp_box.contains(&z, 2e-3), "t={t:.3}: zmp {z:?} outside {:?}", i.zmp_box);
            // The samples are the VHIP: cdd = lambda (c - r) + g, lambda within its bounds.
            for a in 0..3 {
                let rhs = s.lambda * (s.com[a] - s.zmp[a]) - if a == 2 { g } else { 0.0 };
                assert!((s.com_acceleration[a] - rhs).abs() < 1e-6, "t={t}, axis {a}: {s:?}");
            }
            assert!(s.lambda >= params.lambda_min - 1e-9 && s.lambda <= params.lambda_max + 1e-9, "t={t}: {s:?}");
            if first_step_up_end.is_none() && s.step == 2 && i.phase == ContactPhase::DoubleSupport {
                first_step_up_end = Some(*s);
            }
        }
        // The height is the captured solution's: it rose most of the way onto the first tread
        // during the single support on it.
        let rest = first_step_up_end.expect("second step").com[2];
        assert!(rest > 0.185 + 0.95 * plan.com_height && rest < 0.185 + plan.com_height + 0.01, "{rest}");
        let last = samples.last().unwrap();
        let goal = plan.goal();
        let top = plan.contacts.last().unwrap().position[2];
        let err = ((last.com[0] - goal.x).powi(2) + (last.com[1] - goal.y).powi(2)).sqrt();
        let speed = Vector3::from(last.com_velocity).norm();
        assert!(err < 0.01 && speed < 0.01, "final CoM {err} m from the goal at {speed} m/s");
        assert!((last.com[2] - (top + plan.com_height)).abs() < 0.01, "final height {}", last.com[2]);
    }

    #[test]
    fn the_vhip_walks_the_flat_plan_like_foot_guided_control_at_constant_height() {
        // On flat ground the captured stiffness is the LIPM's, g / com_height.
        let (mut p, plan) = pattern(Generator::Vhip, "walk_forward_2m.toml");
        let samples = walk(&mut p, plan.com_height);
        let lambda = robot_model::pendulum::GRAVITY / plan.com_height;
        for s in &samples {
            assert!((s.lambda - lambda).abs() < 1e-3 * lambda && (s.com[2] - plan.com_height).abs() < 1e-4, "{s:?}");
        }
        let last = samples.last().unwrap();
        let goal = plan.goal();
        assert!(((last.com[0] - goal.x).powi(2) + (last.com[1] - goal.y).powi(2)).sqrt() < 0.01);
    }

    #[test]
    fn the_height_moves_from_the_robots_to_the_plans_during_the_standing_time() {
        let (mut p, plan) = pattern(Generator::Lmpc, "walk_forward_2m.toml");
        let mut preview = Box::new(Preview::zeroed());
        let mut request = PlanRequest::zeroed();
        request.com = [0.0, 0.0, 0.75];
        p.plan_once(&request, &mut preview);
        assert!((preview.samples[0].com[2] - 0.75).abs() < 1e-12);
        let at_start = (WALK_START_S / CONTROL_PERIOD_S) as usize;
        assert!((preview.samples[at_start].com[2] - plan.com_height).abs() < 1e-9);
        assert!(preview.samples[..preview.sample_count as usize].iter().all(|s| s.has_sole_targets()));
    }
    #[test]
    fn the_plans_ref_vel_pulls_the_lmpc_com_velocity_towards_it() {
        // The velocity term is a light one beside the ZMP's (the plan's weights, 10 against
        // 1000, lipm_walking_controller's): ref_vel nudges the pattern, the ZMP boxes and the
        // footsteps set the gait.
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let (_, plan) = pattern(Generator::Lmpc, "kajita_2010.toml");
        let mut without = plan.clone();
        without.contacts.iter_mut().for_each(|c| c.ref_vel = [0.0; 3]);
        let a = walk(&mut WalkingPattern::new(&plan, &config, Generator::Lmpc), 0.78);
        let b = walk(&mut WalkingPattern::new(&without, &config, Generator::Lmpc), 0.78);
        let steps = plan.steps();
        let reference = |s: &PreviewSample| {
            let k = s.step as usize;
            if (1..=steps.len()).contains(&k) {
                steps[k - 1].ref_vel.x
            } else {
                0.0
            }
        };
        let cost = |samples: &[PreviewSample]| {
            samples.iter().map(|s| (s.com_velocity[0] - reference(s)).powi(2)).sum::<f64>() / samples.len() as f64
        };
        let (with, none) = (cost(&a), cost(&b));
        assert!(with < none, "mean squared velocity error {with} with ref_vel, {none} without");
        // Weighted as much as the ZMP, it moves the CoM ahead of the pattern without it.
        let heavy = |p: &Plan| {
            let mut p = p.clone();
            p.mpc.as_mut().unwrap().weights.vel = [1000.0; 2];
            p
        };
        let a = walk(&mut WalkingPattern::new(&heavy(&plan), &config, Generator::Lmpc), 0.78);
        let b = walk(&mut WalkingPattern::new(&heavy(&without), &config, Generator::Lmpc), 0.78);
        let ahead = a.iter().zip(&b).map(|(p, q)| p.com[0] - q.com[0]).fold(f64::MIN, f64::max);
        assert!(ahead > 1e-3, "the CoM is at most {ahead} m ahead");
        assert!(cost(&a) < cost(&b), "{} vs {}", cost(&a), cost(&b));
    }

    #[test]
    fn the_plans_mpc_weights_are_the_lmpcs_per_axis() {
        let (_, plan) = pattern(Generator::Lmpc, "kajita_2010.toml");
        let w = plan.mpc.unwrap().weights;
        let [x, y] = lmpc_params(&plan);
        assert_eq!(
            (x.weight_jerk, x.weight_zmp, x.weight_velocity, y.weight_velocity),
            (w.jerk, w.zmp, w.vel[0], w.vel[1])
        );
        // The DCM tracking term keeps its ratio to the ZMP weight.
        assert!((x.weight_dcm / x.weight_zmp - LMPC_DCM_WEIGHT).abs() < 1e-12);
        let mut plain = plan.clone();
        plain.mpc = None;
        let [d, _] = lmpc_params(&plain);
        assert_eq!((d.weight_jerk, d.weight_velocity), (1e-4, 1e-3), "this project's defaults");
        // Different weights, different patterns: the velocity weight changes the CoM path.
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let a = walk(&mut WalkingPattern::new(&plan, &config, Generator::Lmpc), 0.78);
        let b = walk(&mut WalkingPattern::new(&plain, &config, Generator::Lmpc), 0.78);
        let gap = a.iter().zip(&b).map(|(p, q)| (p.com[0] - q.com[0]).abs()).fold(0.0, f64::max);
        assert!(gap > 5e-3, "largest CoM difference {gap} m");
    }

    #[test]
    fn the_torso_pitch_is_reached_over_the_standing_time_and_carried_by_the_samples() {
        let (mut p, plan) = pattern(Generator::Lmpc, "hrp4_staircase.toml");
        assert_eq!(plan.torso_pitch, Some(0.2));
        let samples = walk(&mut p, 0.82);
        assert_eq!(samples[0].torso_pitch, 0.0, "from the standing posture's");
        let at_start = (WALK_START_S / CONTROL_PERIOD_S) as usize;
        assert!(samples[at_start / 2].torso_pitch > 0.05 && samples[at_start / 2].torso_pitch < 0.15);
        assert!(samples[at_start..].iter().all(|s| (s.torso_pitch - 0.2).abs() < 1e-12));
        let (mut flat, _) = pattern(Generator::FootGuided, "walk_forward_2m.toml");
        assert!(walk(&mut flat, 0.76).iter().all(|s| s.torso_pitch == 0.0), "no torso pitch without the key");
    }

    /// A toy generator, as a user would add one: the CoM held where the request has it, the ZMP
    /// under it; `fail` makes every plan fail.
    struct HoldCom {
        fail: bool,
    }

    impl PatternGenerator for HoldCom {
        fn plan(&mut self, planning: &mut Planning<'_>, t0: f64, com: &ComState, preview: &mut Preview) -> bool {
            if self.fail {
                return false;
            }
            let c = com.c.xy();
            for (k, out) in preview.samples.iter_mut().enumerate() {
                let t = t0 + k as f64 * CONTROL_PERIOD_S;
                *out = sample(planning.timeline, planning.omega, t, c, Vector2::zeros(), Vector2::zeros(), c);
            }
            true
        }

        fn record_failure(&self, counts: &mut PatternStats) {
            counts.lmpc_failures += 100;
        }
    }

    #[test]
    fn a_generator_of_ones_own_plugs_in_through_the_trait_and_falls_back_to_foot_guided_control() {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../plans/walk_forward_2m.toml");
        let plan = Plan::from_file(&path, &model, &config).unwrap();
        let mut request = PlanRequest::zeroed();
        request.com = [0.02, -0.01, plan.com_height];
        request.cycle = 300;
        request.pattern_cycle = 300;
        let mut preview = Box::new(Preview::zeroed());
        let mut toy = WalkingPattern::with_generator(&plan, &config, Box::new(HoldCom { fail: false }));
        toy.plan_once(&request, &mut preview);
        // Its CoM, and the timeline's phases and soles around it, as for any generator.
        let reference = pattern(Generator::FootGuided, "walk_forward_2m.toml").0;
        for (k, s) in preview.samples.iter().enumerate() {
            assert_eq!(&s.com[..2], &[0.02, -0.01]);
            assert_eq!(&s.zmp[..2], &[0.02, -0.01]);
            let i = reference.timeline().at(1.5 + k as f64 * CONTROL_PERIOD_S);
            assert_eq!(ContactPhase::from_raw(s.phase), Some(i.phase));
        }
        assert_eq!(preview.start_cycle, 300);
        assert_eq!(toy.stats().previews, 1);
        // A failing generator's preview is foot-guided control's, and its failure is counted its way.
        let mut failing = WalkingPattern::with_generator(&plan, &config, Box::new(HoldCom { fail: true }));
        let mut guided = pattern(Generator::FootGuided, "walk_forward_2m.toml").0;
        let mut expected = Box::new(Preview::zeroed());
        failing.plan_once(&request, &mut preview);
        guided.plan_once(&request, &mut expected);
        assert_eq!(preview.samples, expected.samples);
        assert_eq!(failing.stats().lmpc_failures, 100);
    }
}
