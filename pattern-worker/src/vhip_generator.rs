//! The `vhip` generator: the variable-height inverted pendulum `cdd = lambda (c - r) + g`.
//! Vertically, the capture problem of [`crate::capture_problem`] (piecewise-constant `lambda`,
//! boundedness condition, tailored SQP) from the request's CoM height and vertical velocity to rest
//! at `com_height` above the support level the timeline is heading for, re-solved wherever that
//! level changes along the preview (a step onto another tread): the CoM height is the captured
//! solution's, not a prescribed curve. Horizontally, the VHIP's DCM `xi = c + cd / omega` obeys
//! `xi' = (lambda / omega) (xi - r)`; the contact point `r` is foot-guided control's tracking ZMP
//! with the solution's `omega(t)`, clamped into the ZMP box. `s = exp(-Omega)` and the CoM are
//! integrated together (fourth-order Runge-Kutta, 10 substeps per 5 ms sample).

use nalgebra::Vector3;
use robot_model::footstep_plan::Plan;
use robot_model::scenario::CONTROL_PERIOD_S;
use shm_types::Preview;

use crate::capture_problem::{CaptureProblem, CaptureSolution, Params as CaptureParams};
use crate::walking_pattern::{guided_zmp, sample, ComState, PatternGenerator, PatternStats, Planning};

/// RK4 substeps per 5 ms sample of the VHIP preview.
const VHIP_SUBSTEPS: usize = 10;

/// The VHIP's capture problem.
pub struct VhipGenerator {
    problem: Box<CaptureProblem>,
}

impl VhipGenerator {
    /// The capture problem of `plan`'s CoM height.
    pub fn new(plan: &Plan) -> Self {
        Self { problem: Box::new(CaptureProblem::new(CaptureParams::for_height(plan.com_height))) }
    }
}

impl PatternGenerator for VhipGenerator {
    /// False when a capture problem has no solution.
    fn plan(&mut self, planning: &mut Planning<'_>, t0: f64, com: &ComState, preview: &mut Preview) -> bool {
        let dt = CONTROL_PERIOD_S;
        let g = Vector3::new(0.0, 0.0, -robot_model::pendulum::GRAVITY);
        let omega_bounds = self.problem.params().omega_bounds();
        let (mut c, mut cd) = (com.c, com.cd);
        let mut level = f64::NAN;
        let mut solution: Option<CaptureSolution> = None;
        let mut s = 1.0f64;
        for k in 0..preview.samples.len() {
            let t = t0 + k as f64 * dt;
            let target = planning.timeline.target_level(t);
            if target != level {
                level = target;
                planning.counts.capture_solves += 1;
                match self.problem.solve_vertical(c.z - level, cd.z, level, omega_bounds) {
                    Ok(sol) => {
                        let residual = sol.boundedness_residual(c.z - level, cd.z).abs();
                        planning.counts.capture_residual_max = planning.counts.capture_residual_max.max(residual);
                        solution = Some(sol);
                    }
                    Err(_) => return false,
                }
                s = 1.0;
            }
            let Some(sol) = solution.as_ref() else { return false };
            let omega = sol.omega_at(s);
            let lambda = sol.lambda_at(s);
            let i = planning.timeline.at(t);
            let xi = c.xy() + cd.xy() / omega;
            let zmp = guided_zmp(planning.timeline, planning.counts, &i, t, &xi, omega);
            let r = Vector3::new(zmp.x, zmp.y, level);
            let cdd = (c - r) * lambda + g;
            let mut out = sample(planning.timeline, omega, t, c.xy(), cd.xy(), cdd.xy(), zmp);
            out.com[2] = c.z;
            out.com_velocity[2] = cd.z;
            out.com_acceleration[2] = cdd.z;
            out.zmp[2] = level;
            out.dcm[2] = c.z;
            out.lambda = lambda;
            preview.samples[k] = out;
            (s, c, cd) = sol.advance((s, c, cd), &r, dt, VHIP_SUBSTEPS);
        }
        true
    }

    fn record_failure(&self, counts: &mut PatternStats) {
        counts.capture_failures += 1;
    }

    fn plans_height(&self) -> bool {
        true
    }
}
