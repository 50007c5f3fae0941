//! The `lmpc` generator: the LMPC of [`crate::lmpc`], one per axis (N = 16 x 0.1 s, the ZMP boxes
//! of the timeline, terminal DCM and ZMP on the last ZMP reference, a DCM tracking term on the
//! timeline's reference DCM), from the request's CoM position, velocity and acceleration; its
//! piecewise-constant jerks are integrated exactly on the 5 ms grid. The preview ends with the
//! horizon (1.6 s, 320 samples): its last sample is a state the LMPC planned, the DCM on the
//! terminal ZMP, from which a robot whose worker stopped answering can halt. (Continued past the
//! horizon with the ZMP held at its terminal value, the CoM came to rest there while the timeline
//! went on lifting feet: halted at that end, the robot stood on one foot with its DCM between
//! the feet, and 1 to 3 of 21 such halts fell.)

use nalgebra::{Vector2, Vector3};
use robot_model::footstep_plan::Plan;
use robot_model::scenario::CONTROL_PERIOD_S;
use shm_types::{Preview, PREVIEW_CAPACITY};

use crate::lmpc::{AxisInput, Lmpc};
use crate::walking_pattern::{lmpc_params, sample, ComState, PatternGenerator, PatternStats, Planning};

/// One LMPC per axis (their velocity weights may differ: a plan's `mpc.weights.vel`).
pub struct LmpcGenerator {
    lmpc: Box<[Lmpc; 2]>,
}

impl LmpcGenerator {
    /// The LMPC of `plan` ([`lmpc_params`]).
    pub fn new(plan: &Plan) -> Self {
        let params = lmpc_params(plan);
        Self { lmpc: Box::new([Lmpc::new(params[0]), Lmpc::new(params[1])]) }
    }
}

impl PatternGenerator for LmpcGenerator {
    fn plan(&mut self, planning: &mut Planning<'_>, t0: f64, com: &ComState, preview: &mut Preview) -> bool {
        let timeline = planning.timeline;
        let (c0, cd0, cdd0) = (com.c.xy(), com.cd.xy(), com.cdd.xy());
        let lmpc = &mut self.lmpc;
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
        let mut state = [Vector3::new(c0.x, cd0.x, cdd0.x), Vector3::new(c0.y, cd0.y, cdd0.y)];
        for (k, out) in preview.samples.iter_mut().take(self.planned_samples()).enumerate() {
            let t = t0 + k as f64 * dt;
            let c = Vector2::new(state[0][0], state[1][0]);
            let cd = Vector2::new(state[0][1], state[1][1]);
            let cdd = Vector2::new(state[0][2], state[1][2]);
            *out = sample(timeline, p.omega, t, c, cd, cdd, c - cdd / w2);
            for axis in 0..2 {
                state[axis] = Lmpc::integrate(&state[axis], jerks[axis][k / per_step], dt);
            }
        }
        true
    }

    fn planned_samples(&self) -> usize {
        let p = self.lmpc[0].params();
        (p.horizon * (p.step / CONTROL_PERIOD_S).round() as usize).min(PREVIEW_CAPACITY)
    }

    fn record_failure(&self, counts: &mut PatternStats) {
        counts.lmpc_failures += 1;
    }

    fn lmpc_fallbacks(&self) -> u64 {
        self.lmpc[0].fallbacks + self.lmpc[1].fallbacks
    }
}
