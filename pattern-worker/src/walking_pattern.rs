//! Previews of a walk: the footstep plan's timeline ([`crate::footstep_timeline`]) with the
//! horizontal CoM motion of the scenario's generator, re-planned from each request's state.
//!
//! * `lmpc`: the LMPC of [`crate::lmpc`] (N = 16 x 0.1 s, ZMP boxes of the timeline, terminal
//!   DCM and ZMP on the last ZMP reference, a DCM tracking term on the timeline's reference DCM)
//!   from the request's CoM position, velocity and acceleration; its piecewise-constant jerks are
//!   integrated exactly on the 5 ms grid. Past the horizon the preview continues as the LIPM with
//!   the ZMP held at its terminal value (where the DCM is: the CoM comes to rest over it).
//! * `foot-guided`: [`crate::foot_guided::tracking_zmp`] re-evaluated every 5 ms sample along the
//!   preview, from the request's CoM position and velocity, with the time left in the current
//!   phase, clamped into the ZMP box, the LIPM integrated exactly over each sample; in the final
//!   stance a DCM feedback onto the final stance midpoint.
//! * `vhip`: the variable-height inverted pendulum `cdd = lambda (c - r) + g`. Vertically, the
//!   capture problem of [`crate::capture_problem`] (piecewise-constant `lambda`, boundedness
//!   condition, tailored SQP) from the request's CoM height and vertical velocity to rest at
//!   `com_height` above the support level the timeline is heading for, re-solved wherever that
//!   level changes along the preview (a step onto another tread): the CoM height is the captured
//!   solution's, not a prescribed curve. Horizontally, the VHIP's DCM `xi = c + cd / omega` obeys
//!   `xi' = (lambda / omega) (xi - r)`; the contact point `r` is foot-guided control's tracking
//!   ZMP with the solution's `omega(t)`, clamped into the ZMP box. `s = exp(-Omega)` and the CoM
//!   are integrated together (fourth-order Runge-Kutta, 10 substeps per 5 ms sample).
//!
//! The CoM height, the ZMP's height, the contact phase, the left-foot ratio and the sole targets
//! come from the timeline. The preview starts at the request's cycle, at the request's pattern
//! time (`pattern_cycle` x 5 ms, which the rt-loop keeps equal to its control time), so a lockstep
//! run is deterministic whatever the worker's speed.

use nalgebra::{Vector2, Vector3};
use robot_model::footstep_plan::Plan;
use robot_model::pendulum::lipm_step;
use robot_model::scenario::{Generator, CONTROL_PERIOD_NS, CONTROL_PERIOD_S};
use robot_model::RobotConfig;
use shm_types::{PlanRequest, Preview, PreviewSample, PREVIEW_CAPACITY};

use crate::capture_problem::{CaptureProblem, CaptureSolution, Params as CaptureParams};
use crate::foot_guided;
use crate::footstep_timeline::{FootstepTimeline, WALK_START_S};
use crate::lmpc::{AxisInput, Lmpc, Params as LmpcParams};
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

#[derive(Debug, Clone)]
enum Method {
    /// One LMPC per axis (their velocity weights may differ: a plan's `mpc.weights.vel`).
    Lmpc(Box<[Lmpc; 2]>),
    FootGuided,
    Vhip(Box<CaptureProblem>),
}

/// RK4 substeps per 5 ms sample of the VHIP preview.
const VHIP_SUBSTEPS: usize = 10;

/// The walking pattern generator of one plan.
#[derive(Debug, Clone)]
pub struct WalkingPattern {
    timeline: FootstepTimeline,
    /// The plan's initial double support, that of a walk resumed from rest [s].
    resume_transfer: f64,
    /// Pattern cycle of the last halt the timeline was re-timed for.
    resumed_from: Option<u64>,
    method: Method,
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
    /// The pattern of `plan` for the soles of `config`, planned by `generator`.
    pub fn new(plan: &Plan, config: &RobotConfig, generator: Generator) -> Self {
        let timeline = FootstepTimeline::new(plan, config, CONTROL_PERIOD_S);
        let omega = timeline.omega();
        let method = match generator {
            Generator::Lmpc => {
                let params = lmpc_params(plan);
                Method::Lmpc(Box::new([Lmpc::new(params[0]), Lmpc::new(params[1])]))
            }
            Generator::FootGuided => Method::FootGuided,
            Generator::Vhip => Method::Vhip(Box::new(CaptureProblem::new(CaptureParams::for_height(plan.com_height)))),
        };
        Self {
            timeline,
            resume_transfer: plan.init_dsp_duration,
            resumed_from: None,
            method,
            omega,
            initial_height: None,
            counts: PatternStats::default(),
        }
    }

    /// Counters of the planning so far.
    pub fn stats(&self) -> PatternStats {
        let lmpc_fallbacks = match &self.method {
            Method::Lmpc(lmpc) => lmpc[0].fallbacks + lmpc[1].fallbacks,
            Method::FootGuided | Method::Vhip(_) => 0,
        };
        PatternStats { lmpc_fallbacks, ..self.counts }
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
        if request.header.flags & PlanRequest::FLAG_HALTED != 0 && self.resumed_from != Some(request.pattern_cycle) {
            self.resumed_from = Some(request.pattern_cycle);
            let rest = Vector2::new(request.com[0], request.com[1]);
            if self.timeline.resume_at(t0, &rest, self.resume_transfer) {
                self.counts.resumes += 1;
            }
        }
        let c0 = Vector2::new(request.com[0], request.com[1]);
        let cd0 = Vector2::new(request.com_velocity[0], request.com_velocity[1]);
        let cdd0 = Vector2::new(request.com_acceleration[0], request.com_acceleration[1]);
        let planned = match &mut self.method {
            Method::Lmpc(lmpc) => {
                let ok = Self::lmpc_preview(lmpc, &self.timeline, t0, c0, cd0, cdd0, preview);
                if !ok {
                    self.counts.lmpc_failures += 1;
                }
                ok
            }
            Method::FootGuided => false,
            Method::Vhip(_) => {
                let c = Vector3::from(request.com);
                let cd = Vector3::from(request.com_velocity);
                let ok = self.vhip_preview(t0, c, cd, preview);
                if !ok {
                    self.counts.capture_failures += 1;
                }
                ok
            }
        };
        if !planned {
            self.foot_guided_preview(t0, c0, cd0, preview);
        }
        // The VHIP plans its own vertical motion, from the standing height too; the others rise
        // from the robot's height to the plan's over the standing time.
        let own_height = planned && matches!(self.method, Method::Vhip(_));
        let gap = self.timeline.com_height() + self.timeline.at(0.0).zmp.z - h0;
        for (k, s) in preview.samples.iter_mut().enumerate() {
            let t = t0 + k as f64 * CONTROL_PERIOD_S;
            if t < WALK_START_S && !own_height {
                let (v, dv, ddv) = min_jerk(t / WALK_START_S);
                s.com[2] = h0 + gap * v;
                s.com_velocity[2] = gap * dv / WALK_START_S;
                s.com_acceleration[2] = gap * ddv / (WALK_START_S * WALK_START_S);
                s.dcm[2] = s.com[2];
            }
        }
        preview.request_seq = request.header.seq;
        preview.start_cycle = request.cycle;
        preview.sample_period_ns = CONTROL_PERIOD_NS;
        preview.sample_count = PREVIEW_CAPACITY as u32;
        self.counts.previews += 1;
    }

    /// The preview sample at `t` for the horizontal CoM state `(c, cd, cdd)` and ZMP `z`.
    fn sample(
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

    fn lmpc_preview(
        lmpc: &mut [Lmpc; 2],
        timeline: &FootstepTimeline,
        t0: f64,
        c0: Vector2<f64>,
        cd0: Vector2<f64>,
        cdd0: Vector2<f64>,
        preview: &mut Preview,
    ) -> bool {
        let p = *lmpc[0].params();
        let n = p.horizon;
        let w2 = p.omega * p.omega;
        // The horizon's references, both axes at once: [axis][step].
        let (mut zr, mut xr, mut lo, mut hi) = ([[0.0; 64]; 2], [[0.0; 64]; 2], [[0.0; 64]; 2], [[0.0; 64]; 2]);
        let mut vr = [[0.0; 64]; 2];
        for k in 0..n {
            let t = t0 + (k + 1) as f64 * p.step;
            let i = timeline.at(t);
            let dcm = timeline.dcm(t);
            for axis in 0..2 {
                zr[axis][k] = i.zmp[axis];
                xr[axis][k] = dcm[axis];
                lo[axis][k] = i.zmp_box.min[axis];
                vr[axis][k] = i.ref_vel[axis];
                hi[axis][k] = i.zmp_box.max[axis];
            }
        }
        let mut jerks = [[0.0; 64]; 2];
        for axis in 0..2 {
            let input = AxisInput {
                state: Vector3::new(c0[axis], cd0[axis], cdd0[axis]),
                zmp_ref: &zr[axis][..n],
                zmp_min: &lo[axis][..n],
                zmp_max: &hi[axis][..n],
                velocity_ref: &vr[axis][..n],
                dcm_ref: &xr[axis][..n],
                terminal_dcm: zr[axis][n - 1],
            };
            match lmpc[axis].solve(&input) {
                Ok(x) => jerks[axis][..n].copy_from_slice(x.as_slice()),
                Err(_) => return false,
            }
        }
        let dt = CONTROL_PERIOD_S;
        let per_step = (p.step / dt).round() as usize;
        let horizon_samples = n * per_step;
        let mut state = [Vector3::new(c0.x, cd0.x, cdd0.x), Vector3::new(c0.y, cd0.y, cdd0.y)];
        let (mut c, mut cd, mut z_hold) = (c0, cd0, Vector2::zeros());
        for (k, out) in preview.samples.iter_mut().enumerate() {
            let t = t0 + k as f64 * dt;
            if k < horizon_samples {
                c = Vector2::new(state[0][0], state[1][0]);
                cd = Vector2::new(state[0][1], state[1][1]);
                let cdd = Vector2::new(state[0][2], state[1][2]);
                *out = Self::sample(timeline, p.omega, t, c, cd, cdd, c - cdd / w2);
                for axis in 0..2 {
                    state[axis] = Lmpc::integrate(&state[axis], jerks[axis][k / per_step], dt);
                }
                if k + 1 == horizon_samples {
                    // Past the horizon: the LIPM on the terminal ZMP.
                    c = Vector2::new(state[0][0], state[1][0]);
                    cd = Vector2::new(state[0][1], state[1][1]);
                    z_hold = c - Vector2::new(state[0][2], state[1][2]) / w2;
                }
            } else {
                *out = Self::sample(timeline, p.omega, t, c, cd, (c - z_hold) * w2, z_hold);
                lipm_step(&mut c, &mut cd, &z_hold, p.omega, dt);
            }
        }
        true
    }

    /// Foot-guided control's ZMP for the DCM `xi` at `t` with the natural frequency `omega`:
    /// the tracking ZMP with the time left in the phase, in the final stance a DCM feedback;
    /// clamped into the ZMP box (counted).
    fn guided_zmp(
        &mut self,
        i: &crate::footstep_timeline::Instant,
        t: f64,
        xi: &Vector2<f64>,
        omega: f64,
    ) -> Vector2<f64> {
        let xi_ref = self.timeline.dcm(t);
        let z_ref = i.zmp.xy();
        let z = if i.phase_end.is_finite() {
            foot_guided::tracking_zmp(xi, &xi_ref, &z_ref, omega, (i.phase_end - t).max(CONTROL_PERIOD_S))
        } else {
            z_ref + (xi - xi_ref) * FINAL_DCM_GAIN
        };
        let clamped = i.zmp_box.clamp(&z);
        if clamped != z {
            self.counts.zmp_clamped += 1;
        }
        clamped
    }

    /// The VHIP preview from the CoM `c0`, `cd0` (see the module's documentation); `false` when
    /// a capture problem has no solution.
    fn vhip_preview(&mut self, t0: f64, c0: Vector3<f64>, cd0: Vector3<f64>, preview: &mut Preview) -> bool {
        let dt = CONTROL_PERIOD_S;
        let g = Vector3::new(0.0, 0.0, -robot_model::pendulum::GRAVITY);
        let omega_bounds = match &self.method {
            Method::Vhip(problem) => problem.params().omega_bounds(),
            _ => return false,
        };
        let (mut c, mut cd) = (c0, cd0);
        let mut level = f64::NAN;
        let mut solution: Option<CaptureSolution> = None;
        let mut s = 1.0f64;
        for k in 0..preview.samples.len() {
            let t = t0 + k as f64 * dt;
            let target = self.timeline.target_level(t);
            if target != level {
                level = target;
                let Method::Vhip(problem) = &mut self.method else { return false };
                self.counts.capture_solves += 1;
                match problem.solve_vertical(c.z - level, cd.z, level, omega_bounds) {
                    Ok(sol) => {
                        let residual = sol.boundedness_residual(c.z - level, cd.z).abs();
                        self.counts.capture_residual_max = self.counts.capture_residual_max.max(residual);
                        solution = Some(sol);
                    }
                    Err(_) => return false,
                }
                s = 1.0;
            }
            let Some(sol) = solution.as_ref() else { return false };
            let omega = sol.omega_at(s);
            let lambda = sol.lambda_at(s);
            let i = self.timeline.at(t);
            let xi = c.xy() + cd.xy() / omega;
            let zmp = self.guided_zmp(&i, t, &xi, omega);
            let r = Vector3::new(zmp.x, zmp.y, level);
            let cdd = (c - r) * lambda + g;
            let mut sample = Self::sample(&self.timeline, omega, t, c.xy(), cd.xy(), cdd.xy(), zmp);
            sample.com[2] = c.z;
            sample.com_velocity[2] = cd.z;
            sample.com_acceleration[2] = cdd.z;
            sample.zmp[2] = level;
            sample.dcm[2] = c.z;
            sample.lambda = lambda;
            preview.samples[k] = sample;
            (s, c, cd) = sol.advance((s, c, cd), &r, dt, VHIP_SUBSTEPS);
        }
        true
    }

    fn foot_guided_preview(&mut self, t0: f64, c0: Vector2<f64>, cd0: Vector2<f64>, preview: &mut Preview) {
        let dt = CONTROL_PERIOD_S;
        let omega = self.omega;
        let (mut c, mut cd) = (c0, cd0);
        for k in 0..preview.samples.len() {
            let t = t0 + k as f64 * dt;
            let i = self.timeline.at(t);
            let xi = c + cd / omega;
            let clamped = self.guided_zmp(&i, t, &xi, omega);
            let cdd = (c - clamped) * (omega * omega);
            preview.samples[k] = Self::sample(&self.timeline, omega, t, c, cd, cdd, clamped);
            lipm_step(&mut c, &mut cd, &clamped, omega, dt);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::ContactPhase;

    fn pattern(generator: Generator, plan: &str) -> (WalkingPattern, Plan) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../plans").join(plan);
        let plan = Plan::from_file(&path, &model, &config).unwrap();
        (WalkingPattern::new(&plan, &config, generator), plan)
    }

    /// Replans every 0.1 s from the previous preview's sample (the rt-loop's reference state),
    /// as the worker runs, over the whole walk; returns the samples used, one per 5 ms.
    fn walk(p: &mut WalkingPattern, height: f64) -> Vec<PreviewSample> {
        let mut preview = Box::new(Preview::zeroed());
        let mut request = PlanRequest::zeroed();
        request.com = [0.0, 0.0, height];
        let mut used = Vec::new();
        let end = ((p.timeline().end() + 1.5) / CONTROL_PERIOD_S) as u64;
        let mut cycle = 0;
        while cycle < end {
            request.cycle = cycle;
            request.pattern_cycle = cycle;
            p.plan_once(&request, &mut preview);
            for k in 0..20 {
                used.push(preview.samples[k]);
            }
            let next = preview.samples[20];
            request.com = next.com;
            request.com_velocity = next.com_velocity;
            request.com_acceleration = next.com_acceleration;
            cycle += 20;
        }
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
        assert!(preview.samples.iter().all(|s| s.has_sole_targets()));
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
}
