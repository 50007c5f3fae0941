//! The capture problem of the variable-height inverted pendulum (VHIP), after Caron, Escande,
//! Lanari and Mallein, "Capturability-based pattern generation for walking with variable height"
//! (IEEE T-RO 2019; the seed talk's "boundedness condition, tailored optimization, 30-50 us").
//!
//! The VHIP `cdd = lambda (c - r) + g` with a fixed contact point `r` and the stiffness
//! `lambda(t) >= 0` as input. Its natural frequency `omega(t)` obeys `omega' = omega^2 - lambda`,
//! and with `Omega(t)` its integral, a solution is bounded (the CoM comes to rest) iff
//!
//! `cd(0) + omega(0) (c(0) - r) = integral_0^inf g exp(-Omega(t)) dt`   (boundedness condition).
//!
//! Horizontally (`g_xy = 0`) this puts `r` at `c + cd / omega(0)`: `omega(0)` is bounded by `r`
//! staying in the support polygon. Vertically it is a nonlinear condition on `lambda(t)`. The
//! change of variable `s = exp(-Omega(t))` (s from 1 at t = 0 to 0 at t = inf) and
//! `phi(s) = (s omega)^2` gives `dphi/ds = 2 s lambda`: with `lambda` piecewise constant over a
//! partition `0 = s_0 < ... < s_n = 1` (here uniform, `n` = [`INTERVALS`]), `phi` is piecewise
//! quadratic, `lambda_i = (phi_{i+1} - phi_i) / delta_i` with `delta_i = s_{i+1}^2 - s_i^2`,
//! `phi_0 = 0`, `phi_n = omega(0)^2`, and the integral is a sum:
//!
//! `zd(0) + sqrt(phi_n) (z(0) - r_z) = g sum_i delta_i / (sqrt(phi_{i+1}) + sqrt(phi_i))`.
//!
//! The problem over `phi_1..phi_n`: minimise the variation of `lambda` (plus a small pull to the
//! final stiffness) subject to the boundedness condition, `lambda_min <= lambda_i <= lambda_max`,
//! the final stiffness `lambda_0 = g / z_f` (at rest `z_f` above `r`), and the bounds on
//! `omega(0)` from the support polygon. The tailored SQP linearises the one nonlinear equality
//! and solves each subproblem with the dual active-set QP ([`crate::dual_qp`]); workspaces are
//! allocated once.
//!
//! Time is recovered from `ds/dt = -sqrt(phi(s))` ([`CaptureSolution::trajectory`]).

use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use robot_model::convex_polygon::ConvexPolygon;
use robot_model::pendulum::GRAVITY;

use crate::dual_qp::{DualQp, Problem, Status};

/// Intervals of the partition of `s` (docs/design.md §6: n = 10).
pub const INTERVALS: usize = 10;
/// Most SQP iterations.
pub const MAX_SQP_ITERATIONS: u32 = 20;
/// Integration substeps per trajectory sample.
pub const SUBSTEPS: usize = 100;
/// Boundedness-condition residual accepted as solved [m/s].
pub const TOLERANCE: f64 = 1e-10;

/// Bounds and targets of the problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Smallest stiffness [1/s^2] (> 0: the contact pushes).
    pub lambda_min: f64,
    /// Largest stiffness [1/s^2].
    pub lambda_max: f64,
    /// Height of the CoM above the contact point once at rest [m].
    pub final_height: f64,
    /// Weight of the pull of each `lambda_i` to the final stiffness (relative to the variation).
    pub weight_final: f64,
}

impl Params {
    /// HRP-4-like bounds: `lambda` within [0.1, 2] `g / z_f`.
    pub fn for_height(final_height: f64) -> Self {
        let l = GRAVITY / final_height;
        Self { lambda_min: 0.1 * l, lambda_max: 2.0 * l, final_height, weight_final: 1e-3 }
    }

    /// The natural frequencies of the stiffness bounds, `[sqrt(lambda_min), sqrt(lambda_max)]`
    /// [1/s]: the range of `omega(0)` for a vertical capture problem alone.
    pub fn omega_bounds(&self) -> [f64; 2] {
        [self.lambda_min.sqrt(), self.lambda_max.sqrt()]
    }
}

/// Why a capture problem has no solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CaptureError {
    /// No `omega(0)` puts the contact point `c + cd / omega(0)` inside the support.
    NoContactPoint,
    /// A subproblem was infeasible (the bounds on `lambda` cannot meet the boundedness
    /// condition from this state).
    Infeasible,
    /// The SQP did not converge within [`MAX_SQP_ITERATIONS`].
    NotConverged,
}

/// A solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaptureSolution {
    /// `phi_0..phi_n` (`phi_0 = 0`).
    pub phi: [f64; INTERVALS + 1],
    /// `lambda_0..lambda_{n-1}` (`lambda_{n-1}` applies first, at t = 0).
    pub lambda: [f64; INTERVALS],
    /// `omega(0)` [1/s].
    pub omega0: f64,
    /// The contact point `r` [m].
    pub contact: Vector3<f64>,
    /// SQP iterations.
    pub iterations: u32,
}

fn s_at(i: usize) -> f64 {
    i as f64 / INTERVALS as f64
}

fn delta(i: usize) -> f64 {
    s_at(i + 1).powi(2) - s_at(i).powi(2)
}

/// `g sum_i delta_i / (sqrt(phi_{i+1}) + sqrt(phi_i))`: the right-hand side of the vertical
/// boundedness condition.
pub fn boundedness_integral(phi: &[f64; INTERVALS + 1]) -> f64 {
    GRAVITY * (0..INTERVALS).map(|i| delta(i) / (phi[i + 1].sqrt() + phi[i].sqrt())).sum::<f64>()
}

impl CaptureSolution {
    /// Residual of the vertical boundedness condition for the initial height `z0` above the
    /// contact and vertical velocity `zd0` [m/s]: 0 for a capturing solution.
    pub fn boundedness_residual(&self, z0: f64, zd0: f64) -> f64 {
        boundedness_integral(&self.phi) - zd0 - self.omega0 * z0
    }

    /// `lambda` at `s` in [0, 1].
    pub fn lambda_at(&self, s: f64) -> f64 {
        let i = ((s * INTERVALS as f64).floor() as usize).min(INTERVALS - 1);
        self.lambda[i]
    }

    /// `phi` at `s` in [0, 1].
    pub fn phi_at(&self, s: f64) -> f64 {
        let i = ((s * INTERVALS as f64).floor() as usize).min(INTERVALS - 1);
        self.phi[i] + self.lambda[i] * (s * s - s_at(i).powi(2))
    }

    /// `omega` at `s` in [0, 1]: `sqrt(phi(s)) / s` (at `s = 0`, the final stiffness's).
    pub fn omega_at(&self, s: f64) -> f64 {
        if s > 1e-6 {
            self.phi_at(s).max(0.0).sqrt() / s
        } else {
            self.lambda[0].sqrt()
        }
    }

    /// Advances `s`, the CoM `c` and its velocity `cd` together by `dt` under this solution's
    /// `lambda` with the contact point `r` held: fourth-order Runge-Kutta in `substeps` steps,
    /// `lambda` evaluated at each stage's `s` (the VHIP is unstable, so the time map must be
    /// accurate for the CoM to stay on the captured solution).
    pub fn advance(
        &self,
        (s, c, cd): (f64, Vector3<f64>, Vector3<f64>),
        r: &Vector3<f64>,
        dt: f64,
        substeps: usize,
    ) -> (f64, Vector3<f64>, Vector3<f64>) {
        let g = Vector3::new(0.0, 0.0, -GRAVITY);
        let h = dt / substeps as f64;
        let f = |s: f64, c: Vector3<f64>, cd: Vector3<f64>| {
            let s = s.clamp(0.0, 1.0);
            (-self.phi_at(s).max(0.0).sqrt(), cd, (c - r) * self.lambda_at(s) + g)
        };
        let mut state = (s, c, cd);
        for _ in 0..substeps {
            let (s, c, cd) = state;
            let k1 = f(s, c, cd);
            let k2 = f(s + 0.5 * h * k1.0, c + k1.1 * (0.5 * h), cd + k1.2 * (0.5 * h));
            let k3 = f(s + 0.5 * h * k2.0, c + k2.1 * (0.5 * h), cd + k2.2 * (0.5 * h));
            let k4 = f(s + h * k3.0, c + k3.1 * h, cd + k3.2 * h);
            state = (
                (s + h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0)).max(0.0),
                c + (k1.1 + k2.1 * 2.0 + k3.1 * 2.0 + k4.1) * (h / 6.0),
                cd + (k1.2 + k2.2 * 2.0 + k3.2 * 2.0 + k4.2) * (h / 6.0),
            );
        }
        state
    }

    /// The CoM from `(c, cd)` under this solution with its contact point, sampled every `dt` for
    /// `count` samples: `(c, cd, cdd, lambda)` each ([`Self::advance`], [`SUBSTEPS`] per sample).
    pub fn trajectory(
        &self,
        c: Vector3<f64>,
        cd: Vector3<f64>,
        dt: f64,
        count: usize,
    ) -> impl Iterator<Item = (Vector3<f64>, Vector3<f64>, Vector3<f64>, f64)> + '_ {
        let g = Vector3::new(0.0, 0.0, -GRAVITY);
        let r = self.contact;
        let mut state = (1.0f64, c, cd);
        (0..count).map(move |_| {
            let (s0, c0, cd0) = state;
            let lambda = self.lambda_at(s0);
            let out = (c0, cd0, (c0 - r) * lambda + g, lambda);
            state = self.advance(state, &r, dt, SUBSTEPS);
            out
        })
    }
}

/// The range of `omega(0)` for which `c + cd / omega` is inside `support` (`None`: empty).
pub fn omega_range(support: &ConvexPolygon, c: &Vector2<f64>, cd: &Vector2<f64>, bounds: [f64; 2]) -> Option<[f64; 2]> {
    // r(u) = c + cd u with u = 1 / omega in [1 / omega_max, 1 / omega_min], clipped to each edge's
    // half-plane n . (p - a) <= 0.
    let (mut lo, mut hi) = (1.0 / bounds[1], 1.0 / bounds[0]);
    let v = support.vertices();
    let k = v.len();
    for i in 0..k {
        let (a, b) = (v[i], v[(i + 1) % k]);
        let edge = b - a;
        // Counter-clockwise polygon: the outward normal is (edge.y, -edge.x).
        let normal = Vector2::new(edge.y, -edge.x);
        let base = normal.dot(&(c - a));
        let rate = normal.dot(cd);
        if rate.abs() < 1e-12 {
            if base > 0.0 {
                return None;
            }
        } else if rate > 0.0 {
            hi = hi.min(-base / rate);
        } else {
            lo = lo.max(-base / rate);
        }
    }
    (lo <= hi && hi > 0.0).then(|| [1.0 / hi, 1.0 / lo.max(1e-9)])
}

/// The solver with its workspaces.
#[derive(Debug, Clone)]
pub struct CaptureProblem {
    params: Params,
    qp: DualQp,
    problem: Problem,
    /// The cost's linear term without the proximal part.
    base_q: DVector<f64>,
}

/// Weight of the proximal term keeping each SQP step near the current iterate.
const PROXIMAL: f64 = 1e-8;

impl CaptureProblem {
    /// A solver for `params`.
    pub fn new(params: Params) -> Self {
        let n = INTERVALS;
        // lambda = D phi (phi_0 = 0).
        let mut d = DMatrix::zeros(n, n);
        for i in 0..n {
            d[(i, i)] = 1.0 / delta(i);
            if i > 0 {
                d[(i, i - 1)] = -1.0 / delta(i);
            }
        }
        let mut v = DMatrix::zeros(n - 1, n);
        for i in 1..n {
            for j in 0..n {
                v[(i - 1, j)] = d[(i, j)] - d[(i - 1, j)];
            }
        }
        let lambda_f = GRAVITY / params.final_height;
        let w = params.weight_final;
        // What every subproblem shares: the cost's Hessian (with the proximal term), the final
        // stiffness equality (row 1 of A), the lambda bounds (rows 0..2n of G) and the omega(0)
        // rows (2n, 2n + 1; their bounds come with each solve's state).
        let p = (v.transpose() * &v + d.transpose() * &d * w + DMatrix::identity(n, n) * PROXIMAL) * 2.0;
        let base_q = d.transpose() * DVector::from_element(n, -2.0 * w * lambda_f);
        let mut a = DMatrix::zeros(2, n);
        a.row_mut(1).copy_from(&d.row(0));
        let mut b = DVector::zeros(2);
        b[1] = lambda_f;
        let mut g = DMatrix::zeros(2 * n + 2, n);
        let mut h = DVector::zeros(2 * n + 2);
        for i in 0..n {
            for k in 0..n {
                g[(i, k)] = d[(i, k)];
                g[(n + i, k)] = -d[(i, k)];
            }
            h[i] = params.lambda_max;
            h[n + i] = -params.lambda_min;
        }
        g[(2 * n, n - 1)] = 1.0;
        g[(2 * n + 1, n - 1)] = -1.0;
        let problem = Problem { p, q: DVector::zeros(n), a, b, g, h };
        Self { params, qp: DualQp::new(n, 2 * n + 4), problem, base_q }
    }

    /// Parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Solves for the CoM `c`, velocity `cd` and the support polygon (on the plane of height
    /// `ground`) into which the contact point must fall.
    pub fn solve(
        &mut self,
        c: &Vector3<f64>,
        cd: &Vector3<f64>,
        support: &ConvexPolygon,
        ground: f64,
    ) -> Result<CaptureSolution, CaptureError> {
        let p = self.params;
        let omega = omega_range(support, &c.xy(), &cd.xy(), [p.lambda_min.sqrt() * 0.5, p.lambda_max.sqrt() * 2.0])
            .ok_or(CaptureError::NoContactPoint)?;
        let (phi, iterations) = self.solve_phi(c.z - ground, cd.z, omega)?;
        let omega0 = phi[INTERVALS].sqrt();
        let r = c.xy() + cd.xy() / omega0;
        Ok(Self::solution(phi, Vector3::new(r.x, r.y, ground), iterations))
    }

    /// The vertical capture problem alone: from `z0` [m] above the contact height and `zd0`
    /// [m/s] to rest at the final height, with `omega(0)` within `omega` [1/s] (the caller
    /// chooses the horizontal contact point; the solution's `contact` is `(NaN, NaN, ground)`).
    pub fn solve_vertical(
        &mut self,
        z0: f64,
        zd0: f64,
        ground: f64,
        omega: [f64; 2],
    ) -> Result<CaptureSolution, CaptureError> {
        let (phi, iterations) = self.solve_phi(z0, zd0, omega)?;
        Ok(Self::solution(phi, Vector3::new(f64::NAN, f64::NAN, ground), iterations))
    }

    /// The tailored SQP: `phi_0..phi_n` and the iterations.
    fn solve_phi(&mut self, z0: f64, zd0: f64, omega: [f64; 2]) -> Result<([f64; INTERVALS + 1], u32), CaptureError> {
        let n = INTERVALS;
        let p = self.params;
        let lambda_f = GRAVITY / p.final_height;
        // Start: constant stiffness at the final value, omega(0) clamped into its range.
        let mut x = DVector::from_fn(n, |k, _| lambda_f * s_at(k + 1).powi(2));
        let w0 = lambda_f.sqrt().clamp(omega[0], omega[1]);
        x[n - 1] = w0 * w0;
        for k in 0..n - 1 {
            x[k] = x[k].min(x[n - 1] * s_at(k + 1).powi(2));
        }
        self.problem.h[2 * n] = omega[1] * omega[1];
        self.problem.h[2 * n + 1] = -omega[0] * omega[0];
        let mut phi = [0.0; INTERVALS + 1];
        for iteration in 1..=MAX_SQP_ITERATIONS {
            for k in 0..n {
                phi[k + 1] = x[k];
            }
            let residual = boundedness_integral(&phi) - zd0 - phi[n].sqrt() * z0;
            // Gradient of the residual with respect to phi_1..phi_n.
            let mut grad = [0.0; INTERVALS];
            for i in 0..n {
                let (a, b) = (phi[i + 1].sqrt(), phi[i].sqrt());
                let common = -GRAVITY * delta(i) / ((a + b) * (a + b));
                grad[i] += common / (2.0 * a);
                if i > 0 {
                    grad[i - 1] += common / (2.0 * b);
                }
            }
            grad[n - 1] -= z0 / (2.0 * phi[n].sqrt());
            // Subproblem: the cost with a proximal term, the linearised condition, lambda_0 fixed,
            // lambda bounds, omega(0) bounds.
            let pr = &mut self.problem;
            let mut lin = 0.0;
            for k in 0..n {
                pr.q[k] = self.base_q[k] - 2.0 * PROXIMAL * x[k];
                pr.a[(0, k)] = grad[k];
                lin += grad[k] * x[k];
            }
            pr.b[0] = lin - residual;
            match self.qp.resolve(&self.problem) {
                Status::Optimal => {}
                Status::Infeasible => return Err(CaptureError::Infeasible),
                _ => return Err(CaptureError::NotConverged),
            }
            let step = (&self.qp.x - &x).amax();
            x.copy_from(&self.qp.x);
            if residual.abs() < TOLERANCE && step < 1e-9 {
                for k in 0..n {
                    phi[k + 1] = x[k];
                }
                return Ok((phi, iteration));
            }
        }
        // Accept the last iterate when it meets the condition.
        for k in 0..n {
            phi[k + 1] = x[k];
        }
        let residual = boundedness_integral(&phi) - zd0 - phi[n].sqrt() * z0;
        if residual.abs() < 1e3 * TOLERANCE {
            return Ok((phi, MAX_SQP_ITERATIONS));
        }
        Err(CaptureError::NotConverged)
    }

    fn solution(phi: [f64; INTERVALS + 1], contact: Vector3<f64>, iterations: u32) -> CaptureSolution {
        let mut lambda = [0.0; INTERVALS];
        for (i, l) in lambda.iter_mut().enumerate() {
            *l = (phi[i + 1] - phi[i]) / delta(i);
        }
        CaptureSolution { phi, lambda, omega0: phi[INTERVALS].sqrt(), contact, iterations }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::pendulum::lipm_omega;

    fn foot(x: f64, y: f64) -> ConvexPolygon {
        let mut pts = [
            Vector2::new(x - 0.08, y - 0.04),
            Vector2::new(x + 0.08, y - 0.04),
            Vector2::new(x + 0.08, y + 0.04),
            Vector2::new(x - 0.08, y + 0.04),
        ];
        ConvexPolygon::hull(&mut pts)
    }

    /// Simulates the VHIP under the solution for 2.5 s (the convergent mode is then down to
    /// exp(-2.5 omega) ~ 1e-4) and returns the final CoM and velocity.
    fn simulate(sol: &CaptureSolution, c: Vector3<f64>, cd: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let last = sol.trajectory(c, cd, 1e-3, 2500).last().unwrap();
        (last.0, last.1)
    }

    #[test]
    fn a_pendulum_already_on_its_capture_keeps_the_lipm_stiffness() {
        let h = 0.8;
        let mut solver = CaptureProblem::new(Params::for_height(h));
        let omega = lipm_omega(h);
        // Moving towards the foot centre with the LIPM's DCM on it.
        let c = Vector3::new(-0.05, 0.0, h);
        let cd = Vector3::new(0.05 * omega, 0.0, 0.0);
        let sol = solver.solve(&c, &cd, &foot(0.0, 0.0), 0.0).unwrap();
        assert!(sol.boundedness_residual(h, 0.0).abs() < 1e-9);
        for l in sol.lambda {
            assert!((l - omega * omega).abs() < 1e-6, "{:?}", sol.lambda);
        }
        assert!((sol.omega0 - omega).abs() < 1e-6);
        assert!(sol.contact.xy().norm() < 1e-9);
    }

    #[test]
    fn stepping_up_the_com_is_captured_at_the_final_height_above_the_contact() {
        let h = 0.8;
        let mut solver = CaptureProblem::new(Params::for_height(h));
        for (z0, zd0, vx) in [(0.7, 0.2, 0.15), (0.75, 0.0, 0.1), (0.85, -0.1, 0.2), (0.65, 0.35, 0.05)] {
            let c = Vector3::new(-0.03, 0.01, z0);
            let cd = Vector3::new(vx, 0.0, zd0);
            let sol = solver.solve(&c, &cd, &foot(0.05, 0.0), 0.0).unwrap_or_else(|e| panic!("{z0} {zd0}: {e:?}"));
            // The boundedness condition holds, and the bounds.
            assert!(sol.boundedness_residual(z0, zd0).abs() < 1e-7, "{z0}: {}", sol.boundedness_residual(z0, zd0));
            let p = solver.params();
            assert!(
                sol.lambda.iter().all(|&l| l >= p.lambda_min - 1e-9 && l <= p.lambda_max + 1e-9),
                "{:?}",
                sol.lambda
            );
            assert!((sol.lambda[0] - GRAVITY / h).abs() < 1e-6);
            assert!(foot(0.05, 0.0).signed_distance(&sol.contact.xy()) >= -1e-9, "contact {:?}", sol.contact);
            // Closed form aside, the pendulum itself comes to rest above the contact.
            let (end, v) = simulate(&sol, c, cd);
            assert!((end.xy() - sol.contact.xy()).norm() < 3e-3, "{z0}: {end:?} vs {:?}", sol.contact);
            assert!((end.z - h).abs() < 3e-3, "{z0}: final height {}", end.z);
            assert!(v.norm() < 0.01, "{z0}: final speed {}", v.norm());
        }
    }

    #[test]
    fn a_com_running_away_from_the_support_has_no_contact_point() {
        let mut solver = CaptureProblem::new(Params::for_height(0.8));
        let c = Vector3::new(0.2, 0.0, 0.8);
        let cd = Vector3::new(0.5, 0.0, 0.0);
        assert_eq!(solver.solve(&c, &cd, &foot(0.0, 0.0), 0.0), Err(CaptureError::NoContactPoint));
    }
}
