//! Linear MPC of the CoM (docs/design.md §6), one horizontal axis at a time: the LIPM as a triple
//! integrator with CoM jerk as input, `N` steps of `T`; cost on jerk, ZMP tracking and CoM
//! velocity tracking; constraints: the ZMP within its bounds at every step, and at the end of the
//! horizon the ZMP on its reference and the DCM on a given value: the last ZMP reference, as
//! docs/design.md §6 has it (the pattern can always stop there), unless the caller knows better. This
//! project adds an optional DCM tracking term (`weight_dcm`, off by default). Solved by the dual
//! active-set method ([`crate::dual_qp`]); the prediction matrices
//! are built once.
//!
//! State `s = (c, c', c'')`, `s+ = A s + B j` with `A = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]]`,
//! `B = (T^3/6, T^2/2, T)`; ZMP `z = c - c''/omega^2`; DCM `xi = c + c'/omega`.

use nalgebra::{DMatrix, DVector, Matrix3, RowVector3, Vector3};
use robot_model::pendulum::lipm_omega;

use crate::dual_qp::{DualQp, Problem, Status};

/// Parameters of the LMPC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Horizon steps.
    pub horizon: usize,
    /// Step duration [s].
    pub step: f64,
    /// LIPM natural frequency [1/s].
    pub omega: f64,
    /// Weight of the squared jerk.
    pub weight_jerk: f64,
    /// Weight of the squared ZMP tracking error.
    pub weight_zmp: f64,
    /// Weight of the squared CoM velocity tracking error.
    pub weight_velocity: f64,
    /// Weight of the squared DCM tracking error (0 without a DCM reference).
    pub weight_dcm: f64,
    /// Weight of the squared terminal DCM and ZMP errors when the terminal constraints cannot
    /// hold (the ZMP bounds leave no way to stop within the horizon, e.g. right after a push):
    /// the solve is repeated with them as costs instead, and counted.
    pub weight_terminal_fallback: f64,
}

impl Params {
    /// docs/design.md §6: N = 16 steps of 0.1 s, for a CoM `height` [m] above the ground.
    pub fn hrp4(height: f64) -> Self {
        Self {
            horizon: 16,
            step: 0.1,
            omega: lipm_omega(height),
            weight_jerk: 1e-4,
            weight_zmp: 1.0,
            weight_velocity: 1e-3,
            weight_dcm: 0.0,
            weight_terminal_fallback: 100.0,
        }
    }
}

/// One axis's data for a solve; slices of length `horizon`, entry k for the end of step k + 1.
#[derive(Debug, Clone, Copy)]
pub struct AxisInput<'a> {
    /// Initial state (position, velocity, acceleration).
    pub state: Vector3<f64>,
    /// ZMP reference.
    pub zmp_ref: &'a [f64],
    /// Lowest ZMP allowed.
    pub zmp_min: &'a [f64],
    /// Highest ZMP allowed.
    pub zmp_max: &'a [f64],
    /// CoM velocity reference.
    pub velocity_ref: &'a [f64],
    /// DCM reference (used with a non-zero `weight_dcm`; may be empty otherwise).
    pub dcm_ref: &'a [f64],
    /// DCM at the end of the horizon.
    pub terminal_dcm: f64,
}

/// The LMPC with its prediction matrices and solver workspace.
#[derive(Debug, Clone)]
pub struct Lmpc {
    params: Params,
    a: Matrix3<f64>,
    b: Vector3<f64>,
    /// Row k: maps the initial state to the state after k + 1 steps (for z, v and xi).
    free_zmp: DMatrix<f64>,
    free_vel: DMatrix<f64>,
    free_dcm: DMatrix<f64>,
    /// Row k: maps the jerks to the ZMP / velocity / DCM after k + 1 steps (the last DCM row is
    /// also the first equality of `problem`).
    forced_zmp: DMatrix<f64>,
    forced_vel: DMatrix<f64>,
    forced_dcm: DMatrix<f64>,
    problem: Problem,
    /// Workspaces of a solve: the free response's ZMP, the ZMP, velocity and DCM tracking errors.
    free: DVector<f64>,
    error_zmp: DVector<f64>,
    error_vel: DVector<f64>,
    error_dcm: DVector<f64>,
    qp: DualQp,
    soft: Problem,
    soft_qp: DualQp,
    /// Solver iterations of the last solve.
    pub iterations: u32,
    /// Solves whose terminal constraints could not hold and became costs.
    pub fallbacks: u64,
}

impl Lmpc {
    /// An LMPC with `params`.
    pub fn new(params: Params) -> Self {
        let (n, t, w2) = (params.horizon, params.step, params.omega * params.omega);
        let a = Matrix3::new(1.0, t, 0.5 * t * t, 0.0, 1.0, t, 0.0, 0.0, 1.0);
        let b = Vector3::new(t * t * t / 6.0, 0.5 * t * t, t);
        let c_zmp = RowVector3::new(1.0, 0.0, -1.0 / w2);
        let c_vel = RowVector3::new(0.0, 1.0, 0.0);
        let c_dcm = RowVector3::new(1.0, 1.0 / params.omega, 0.0);
        let mut free_zmp = DMatrix::zeros(n, 3);
        let mut free_vel = DMatrix::zeros(n, 3);
        let mut forced_zmp = DMatrix::zeros(n, n);
        let mut forced_vel = DMatrix::zeros(n, n);
        let mut free_dcm = DMatrix::zeros(n, 3);
        let mut forced_dcm = DMatrix::zeros(n, n);
        // powers[k] = A^k.
        let mut powers = vec![Matrix3::identity()];
        for k in 1..=n {
            powers.push(a * powers[k - 1]);
        }
        for k in 0..n {
            free_zmp.row_mut(k).copy_from(&(c_zmp * powers[k + 1]));
            free_vel.row_mut(k).copy_from(&(c_vel * powers[k + 1]));
            free_dcm.row_mut(k).copy_from(&(c_dcm * powers[k + 1]));
            for i in 0..=k {
                let effect = powers[k - i] * b;
                forced_zmp[(k, i)] = (c_zmp * effect)[0];
                forced_vel[(k, i)] = (c_vel * effect)[0];
                forced_dcm[(k, i)] = (c_dcm * effect)[0];
            }
        }
        let hessian = 2.0
            * (DMatrix::identity(n, n) * params.weight_jerk
                + forced_zmp.transpose() * &forced_zmp * params.weight_zmp
                + forced_vel.transpose() * &forced_vel * params.weight_velocity
                + forced_dcm.transpose() * &forced_dcm * params.weight_dcm);
        let mut g = DMatrix::zeros(2 * n, n);
        g.rows_mut(0, n).copy_from(&forced_zmp);
        g.rows_mut(n, n).copy_from(&(-&forced_zmp));
        let mut eq = DMatrix::zeros(2, n);
        eq.row_mut(0).copy_from(&forced_dcm.row(n - 1));
        eq.row_mut(1).copy_from(&forced_zmp.row(n - 1));
        let w = params.weight_terminal_fallback;
        let soft = Problem {
            p: &hessian + eq.transpose() * &eq * (2.0 * w),
            q: DVector::zeros(n),
            a: DMatrix::zeros(0, n),
            b: DVector::zeros(0),
            g: g.clone(),
            h: DVector::zeros(2 * n),
        };
        let problem =
            Problem { p: hessian, q: DVector::zeros(n), a: eq, b: DVector::zeros(2), g, h: DVector::zeros(2 * n) };
        Self {
            params,
            a,
            b,
            free_zmp,
            free_vel,
            free_dcm,
            forced_dcm,
            forced_zmp,
            forced_vel,
            problem,
            free: DVector::zeros(n),
            error_zmp: DVector::zeros(n),
            error_vel: DVector::zeros(n),
            error_dcm: DVector::zeros(n),
            qp: DualQp::new(n, 2 * n + 2),
            soft,
            soft_qp: DualQp::new(n, 2 * n),
            iterations: 0,
            fallbacks: 0,
        }
    }

    /// Parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Solves for one axis; returns the jerks (`horizon` of them) or the solver's status.
    /// Consecutive solves reuse the factorisation of the Hessian (constant for given parameters)
    /// and start from the last solve's active set ([`DualQp::resolve`]); nothing is allocated.
    pub fn solve(&mut self, input: &AxisInput<'_>) -> Result<&DVector<f64>, Status> {
        let n = self.params.horizon;
        let p = self.params;
        let s = &input.state;
        // Tracking errors of the free response: z0 - zr, v0 - vr (and xi0 - xir).
        for k in 0..n {
            let z0 = free_response(&self.free_zmp, k, s);
            let v0 = free_response(&self.free_vel, k, s);
            self.free[k] = z0;
            self.error_zmp[k] = z0 - input.zmp_ref[k];
            self.error_vel[k] = v0 - input.velocity_ref[k];
            self.problem.h[k] = input.zmp_max[k] - z0;
            self.problem.h[n + k] = z0 - input.zmp_min[k];
        }
        self.problem.q.gemv_tr(2.0 * p.weight_zmp, &self.forced_zmp, &self.error_zmp, 0.0);
        self.problem.q.gemv_tr(2.0 * p.weight_velocity, &self.forced_vel, &self.error_vel, 1.0);
        if p.weight_dcm > 0.0 {
            for k in 0..n {
                self.error_dcm[k] = free_response(&self.free_dcm, k, s) - input.dcm_ref[k];
            }
            self.problem.q.gemv_tr(2.0 * p.weight_dcm, &self.forced_dcm, &self.error_dcm, 1.0);
        }
        self.problem.b[0] = input.terminal_dcm - (self.free_dcm.row(n - 1) * input.state)[0];
        self.problem.b[1] = input.zmp_ref[n - 1] - self.free[n - 1];
        let status = self.qp.resolve(&self.problem);
        self.iterations = self.qp.iterations;
        match status {
            Status::Optimal => Ok(&self.qp.x),
            Status::Infeasible => {
                // Terminal constraints as costs: w |a x - b|^2 adds 2 w a'a (in P, built once)
                // and -2 w a'b to q.
                self.fallbacks += 1;
                let w = self.params.weight_terminal_fallback;
                self.soft.q.copy_from(&self.problem.q);
                self.soft.q.gemv_tr(-2.0 * w, &self.problem.a, &self.problem.b, 1.0);
                self.soft.h.copy_from(&self.problem.h);
                let status = self.soft_qp.resolve(&self.soft);
                self.iterations += self.soft_qp.iterations;
                match status {
                    Status::Optimal => Ok(&self.soft_qp.x),
                    other => Err(other),
                }
            }
            other => Err(other),
        }
    }

    /// The state after `dt` [s] (any duration) of constant jerk `jerk` from `state`.
    pub fn integrate(state: &Vector3<f64>, jerk: f64, dt: f64) -> Vector3<f64> {
        Vector3::new(
            state[0] + state[1] * dt + 0.5 * state[2] * dt * dt + jerk * dt * dt * dt / 6.0,
            state[1] + state[2] * dt + 0.5 * jerk * dt * dt,
            state[2] + jerk * dt,
        )
    }

    /// The predicted states after each step under `jerks`.
    pub fn predict(&self, state: &Vector3<f64>, jerks: &DVector<f64>) -> Vec<Vector3<f64>> {
        let mut s = *state;
        jerks
            .iter()
            .map(|j| {
                s = self.a * s + self.b * *j;
                s
            })
            .collect()
    }

    /// The problem of the last solve with its terminal constraints (for benchmarks and tests).
    pub fn last_problem(&self) -> &Problem {
        &self.problem
    }
}

/// Row `k` of a free-response matrix (`horizon x 3`) applied to the initial state.
fn free_response(m: &DMatrix<f64>, k: usize, s: &Vector3<f64>) -> f64 {
    m[(k, 0)] * s[0] + m[(k, 1)] * s[1] + m[(k, 2)] * s[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEIGHT: f64 = 0.8;

    fn params() -> Params {
        Params::hrp4(HEIGHT)
    }

    #[test]
    fn the_prediction_matrices_match_step_by_step_integration() {
        let lmpc = Lmpc::new(params());
        let s0 = Vector3::new(0.02, 0.1, -0.3);
        let jerks = DVector::from_fn(16, |k, _| (k as f64 * 0.7).sin());
        let states = lmpc.predict(&s0, &jerks);
        let w2 = params().omega * params().omega;
        let z = &lmpc.free_zmp * s0 + &lmpc.forced_zmp * &jerks;
        let v = &lmpc.free_vel * s0 + &lmpc.forced_vel * &jerks;
        for (k, s) in states.iter().enumerate() {
            // A and B against the closed-form integration over one step.
            let exact = if k == 0 {
                Lmpc::integrate(&s0, jerks[0], 0.1)
            } else {
                Lmpc::integrate(&states[k - 1], jerks[k], 0.1)
            };
            assert!((exact - s).norm() < 1e-12);
            assert!((z[k] - (s[0] - s[2] / w2)).abs() < 1e-12);
            assert!((v[k] - s[1]).abs() < 1e-12);
        }
        let last = states[15];
        // The terminal-DCM equality row maps the jerks to the final DCM.
        let dcm = (lmpc.free_dcm.row(15) * s0)[0] + (lmpc.problem.a.row(0) * &jerks)[0];
        assert!((dcm - (last[0] + last[1] / params().omega)).abs() < 1e-12);
    }

    #[test]
    fn from_rest_on_the_reference_the_optimum_is_to_stay() {
        let mut lmpc = Lmpc::new(params());
        let zr = [0.05; 16];
        let input = AxisInput {
            state: Vector3::new(0.05, 0.0, 0.0),
            zmp_ref: &zr,
            zmp_min: &[-0.05; 16],
            zmp_max: &[0.15; 16],
            velocity_ref: &[0.0; 16],
            dcm_ref: &[],
            terminal_dcm: 0.05,
        };
        let jerks = lmpc.solve(&input).unwrap();
        assert!(jerks.amax() < 1e-9, "{jerks}");
    }

    #[test]
    fn a_shift_of_the_zmp_reference_is_followed_within_bounds_and_ends_captured() {
        // The ZMP reference steps from 0 to 0.2 m after 0.5 s: the CoM must follow, the ZMP stay
        // within [-0.05, 0.25], and at the end of the horizon the DCM and ZMP sit on 0.2.
        let mut lmpc = Lmpc::new(params());
        let zr: Vec<f64> = (0..16).map(|k| if k < 5 { 0.0 } else { 0.2 }).collect();
        let zmin: Vec<f64> = (0..16).map(|k| if k < 5 { -0.05 } else { 0.15 }).collect();
        let zmax: Vec<f64> = (0..16).map(|k| if k < 5 { 0.05 } else { 0.25 }).collect();
        let state = Vector3::zeros();
        let input = AxisInput {
            state,
            zmp_ref: &zr,
            zmp_min: &zmin,
            zmp_max: &zmax,
            velocity_ref: &[0.0; 16],
            dcm_ref: &[],
            terminal_dcm: 0.2,
        };
        let jerks = lmpc.solve(&input).unwrap().clone();
        let states = lmpc.predict(&state, &jerks);
        let w2 = params().omega * params().omega;
        for (k, s) in states.iter().enumerate() {
            let z = s[0] - s[2] / w2;
            assert!(z >= zmin[k] - 1e-9 && z <= zmax[k] + 1e-9, "step {k}: z = {z}");
        }
        let last = states[15];
        assert!((last[0] + last[1] / params().omega - 0.2).abs() < 1e-9);
        assert!((last[0] - last[2] / w2 - 0.2).abs() < 1e-9);
        // The CoM starts moving before the ZMP reference does (preview).
        assert!(states[3][0] > 0.0);
    }

    #[test]
    fn the_dual_active_set_solution_matches_clarabel_on_the_lmpc_problem() {
        let mut lmpc = Lmpc::new(params());
        let zr: Vec<f64> = (0..16).map(|k| if k < 7 { 0.1 } else { 0.3 }).collect();
        let zmin: Vec<f64> = zr.iter().map(|z| z - 0.05).collect();
        let zmax: Vec<f64> = zr.iter().map(|z| z + 0.05).collect();
        let input = AxisInput {
            state: Vector3::new(0.1, 0.1, 0.0),
            zmp_ref: &zr,
            zmp_min: &zmin,
            zmp_max: &zmax,
            velocity_ref: &[0.2; 16],
            dcm_ref: &[],
            terminal_dcm: 0.3,
        };
        let ours = lmpc.solve(&input).unwrap().clone();
        let problem = lmpc.last_problem().clone();
        let reference = crate::dual_qp::clarabel_solution(&problem);
        let (a, b) = (problem.objective(&ours), problem.objective(&reference));
        assert!((a - b).abs() <= 1e-7 * (1.0 + b.abs()), "{a} vs {b}");
        assert!(problem.violation(&ours) < 1e-9);
    }
}
