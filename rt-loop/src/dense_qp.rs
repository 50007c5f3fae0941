//! An allocation-free primal active-set solver for small dense convex QPs:
//!
//! ```text
//! minimise   1/2 x' H x + g' x      (H symmetric positive definite, N x N)
//! subject to C x <= d               (M rows)
//! ```
//!
//! started from a feasible point, as in Nocedal & Wright, *Numerical Optimization*, 2nd ed.,
//! algorithm 16.3. Each equality-constrained step is solved in the range space of H: with
//! `p_u = -H^-1 (H x + g)` and the working-set rows `A`, the multipliers solve
//! `(A H^-1 A') lambda = A p_u` and the step is `p = p_u - H^-1 A' lambda`. Everything is sized at
//! compile time (`N`, `M`), so a solve never touches the heap; a warm start from the previous
//! working set usually ends in one or two iterations in a control loop.
//!
//! Two safeguards keep it from running to its iteration limit: a full step that no constraint
//! blocks lands on the minimiser of the working set, which is then stationary by construction (a
//! tolerance on the next step alone fails on rounding once the unknowns are hundreds of newtons);
//! and a constraint dropped as linearly dependent on the working set (a degenerate vertex) cannot
//! block again until the point moves, with a blocking test relative to the row's and the step's
//! norms.
//!
//! Cross-checked against Clarabel on randomised problems, degenerate ones, and wrench-distribution
//! instances of a walk that had reached the limit (tests below).

use nalgebra::{SMatrix, SVector};
use robot_model::linalg::{cholesky_in_place, cholesky_solve};

/// Why a solve stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// KKT conditions met.
    Optimal,
    /// The iteration limit was reached; the point returned is feasible but not optimal.
    IterationLimit,
    /// H is not positive definite.
    NotPositiveDefinite,
    /// The starting point violates a constraint by more than the tolerance.
    InfeasibleStart,
}

/// Result of a solve.
#[derive(Debug, Clone, Copy)]
pub struct QpResult<const N: usize> {
    /// The solution (or the last iterate).
    pub x: SVector<f64, N>,
    /// Status.
    pub status: QpStatus,
    /// Iterations made.
    pub iterations: u32,
}

/// A problem `min 1/2 x' h x + g' x  s.t.  c x <= d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpProblem<const N: usize, const M: usize> {
    /// Hessian, symmetric positive definite.
    pub h: SMatrix<f64, N, N>,
    /// Linear term.
    pub g: SVector<f64, N>,
    /// Constraint matrix.
    pub c: SMatrix<f64, M, N>,
    /// Constraint bounds.
    pub d: SVector<f64, M>,
}

impl<const N: usize, const M: usize> QpProblem<N, M> {
    /// The objective at `x`.
    pub fn objective(&self, x: &SVector<f64, N>) -> f64 {
        0.5 * (x.transpose() * self.h * x)[0] + self.g.dot(x)
    }

    /// The largest constraint violation at `x` (0 when feasible).
    pub fn violation(&self, x: &SVector<f64, N>) -> f64 {
        (self.c * x - self.d).max().max(0.0)
    }
}

/// Tolerance on constraint feasibility and multipliers.
const TOL: f64 = 1e-10;
/// Largest number of active-set iterations.
pub const MAX_ITERATIONS: u32 = 100;

/// Solver state: the working set of the last solve (warm start) and scratch.
#[derive(Debug, Clone)]
pub struct DenseQp<const N: usize, const M: usize> {
    active: [bool; M],
}

impl<const N: usize, const M: usize> Default for DenseQp<N, M> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize, const M: usize> DenseQp<N, M> {
    /// A solver with an empty working set.
    pub fn new() -> Self {
        Self { active: [false; M] }
    }

    /// Forgets the working set (cold start).
    pub fn reset(&mut self) {
        self.active = [false; M];
    }

    /// Solves `problem` from the feasible point `x0`. Allocation-free.
    pub fn solve(&mut self, problem: &QpProblem<N, M>, x0: &SVector<f64, N>) -> QpResult<N> {
        let QpProblem { h, g, c, d } = problem;
        let mut x = *x0;
        let viol = (c * x - d).max();
        if viol > 1e-7 {
            return QpResult { x, status: QpStatus::InfeasibleStart, iterations: 0 };
        }
        let mut l = *h;
        if !cholesky_in_place(&mut l, N) {
            return QpResult { x, status: QpStatus::NotPositiveDefinite, iterations: 0 };
        }
        // Keep only warm-start constraints that are active at x0.
        for i in 0..M {
            if self.active[i] && (c.row(i) * x)[0] < d[i] - 1e-9 {
                self.active[i] = false;
            }
        }
        // Working-set bookkeeping: indices and H^-1 a_i columns, at most N of them.
        let mut w = [0usize; N];
        let mut k = 0;
        for i in 0..M {
            if self.active[i] {
                if k == N {
                    self.active[i] = false;
                    continue;
                }
                w[k] = i;
                k += 1;
            }
        }
        // Row norms, for a blocking test relative to the scale of the row and the step.
        let mut row_norm = [0.0; M];
        for (i, n) in row_norm.iter_mut().enumerate() {
            *n = c.row(i).norm();
        }
        // Anti-cycling. A constraint dropped because it is linearly dependent on the working set
        // (a degenerate vertex: more constraints through the point than variables, as the friction
        // pyramids' edges meeting at a corner of the support) is excluded from blocking until the
        // point moves: a step on the working set does not move along it, so only rounding could
        // make it block, and adding it again would cycle.
        let mut excluded = [false; M];
        // After a full step that no constraint blocked, the point is the minimiser on the working
        // set: the next step is zero but for rounding, which for forces of hundreds of newtons
        // (the wrench distribution) can stay above any fixed tolerance on the step.
        let mut on_minimum = false;
        let mut iterations = 0;
        while iterations < MAX_ITERATIONS {
            iterations += 1;
            // Unconstrained step.
            let mut pu = -(h * x + g);
            cholesky_solve(&l, N, &mut pu);
            // Y = H^-1 A', S = A Y.
            let mut y = SMatrix::<f64, N, N>::zeros();
            for (j, &row) in w.iter().enumerate().take(k) {
                let mut col = c.row(row).transpose();
                cholesky_solve(&l, N, &mut col);
                y.set_column(j, &col);
            }
            let mut s = SMatrix::<f64, N, N>::zeros();
            let mut rhs = SVector::<f64, N>::zeros();
            for a in 0..k {
                for b in 0..k {
                    s[(a, b)] = (c.row(w[a]) * y.column(b))[0];
                }
                rhs[a] = (c.row(w[a]) * pu)[0];
            }
            if k > 0 && !cholesky_in_place(&mut s, k) {
                // Dependent working set: drop the newest constraint, and keep it out.
                k -= 1;
                self.active[w[k]] = false;
                excluded[w[k]] = true;
                on_minimum = false;
                continue;
            }
            let mut lambda = rhs;
            if k > 0 {
                cholesky_solve(&s, k, &mut lambda);
            }
            let mut p = pu;
            for j in 0..k {
                p -= y.column(j) * lambda[j];
            }
            let scale = 1.0 + x.amax();
            if on_minimum || p.amax() <= 1e-10 * scale {
                // Stationary on the working set: optimal if every multiplier is non-negative.
                let mut worst = None;
                let mut most_negative = -TOL * (1.0 + g.amax());
                for j in 0..k {
                    if lambda[j] < most_negative {
                        most_negative = lambda[j];
                        worst = Some(j);
                    }
                }
                match worst {
                    None => return QpResult { x, status: QpStatus::Optimal, iterations },
                    Some(j) => {
                        self.active[w[j]] = false;
                        w[j] = w[k - 1];
                        k -= 1;
                        on_minimum = false;
                    }
                }
                continue;
            }
            // Longest feasible step along p.
            let p_norm = p.norm();
            let mut alpha = 1.0;
            let mut blocking = None;
            for i in 0..M {
                if self.active[i] || excluded[i] {
                    continue;
                }
                let cp = (c.row(i) * p)[0];
                if cp > 1e-12 * row_norm[i] * p_norm {
                    let slack = (d[i] - (c.row(i) * x)[0]).max(0.0);
                    let t = slack / cp;
                    if t < alpha {
                        alpha = t;
                        blocking = Some(i);
                    }
                }
            }
            x += p * alpha;
            if alpha * p_norm > 1e-14 * scale {
                excluded = [false; M];
            }
            on_minimum = blocking.is_none();
            if let Some(i) = blocking {
                if k < N {
                    self.active[i] = true;
                    w[k] = i;
                    k += 1;
                }
            }
        }
        QpResult { x, status: QpStatus::IterationLimit, iterations }
    }
}

/// A reproducible generator of test problems, uniform in [-1, 1].
#[cfg(test)]
pub(crate) struct Lcg(pub(crate) u64);

#[cfg(test)]
impl Lcg {
    pub(crate) fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Clarabel on the same problem (the oracle of the tests), the objective divided by `scale`
/// (same minimiser, better scaled for an interior-point method). Panics unless Clarabel solves it.
#[cfg(test)]
pub(crate) fn clarabel_oracle<const N: usize, const M: usize>(
    problem: &QpProblem<N, M>,
    scale: f64,
) -> SVector<f64, N> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
    let QpProblem { h, g, c, d } = problem;
    let p: Vec<Vec<f64>> = (0..N).map(|i| (0..N).map(|j| h[(i, j)] / scale).collect()).collect();
    let a: Vec<Vec<f64>> = (0..M).map(|i| (0..N).map(|j| c[(i, j)]).collect()).collect();
    let q: Vec<f64> = g.iter().map(|v| v / scale).collect();
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-14,
        tol_feas: 1e-12,
        tol_ktratio: 1e-10,
        max_iter: 500,
        static_regularization_constant: 1e-12,
        iterative_refinement_reltol: 1e-15,
        iterative_refinement_abstol: 1e-15,
        ..Default::default()
    };
    let mut solver = DefaultSolver::new(
        &CscMatrix::from(&p).to_triu(),
        &q,
        &CscMatrix::from(&a),
        d.as_slice(),
        &[NonnegativeConeT(M)],
        settings,
    )
    .expect("a well-formed problem");
    solver.solve();
    assert!(
        matches!(solver.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved),
        "{:?}",
        solver.solution.status
    );
    SVector::<f64, N>::from_column_slice(&solver.solution.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 12;
    const M: usize = 22;

    fn random_problem(rng: &mut Lcg) -> (QpProblem<N, M>, SVector<f64, N>) {
        let a = SMatrix::<f64, N, N>::from_fn(|_, _| rng.next());
        let h = a * a.transpose() + SMatrix::<f64, N, N>::identity() * 0.1;
        let g = SVector::<f64, N>::from_fn(|_, _| 5.0 * rng.next());
        let c = SMatrix::<f64, M, N>::from_fn(|_, _| rng.next());
        let x0 = SVector::<f64, N>::from_fn(|_, _| rng.next());
        // Feasible at x0, some constraints tight, most with slack.
        let d = c * x0 + SVector::<f64, M>::from_fn(|i, _| if i % 5 == 0 { 0.0 } else { rng.next().abs() });
        (QpProblem { h, g, c, d }, x0)
    }

    #[test]
    fn the_active_set_solution_matches_clarabel_on_1000_random_problems() {
        let mut rng = Lcg(2024);
        let mut qp = DenseQp::<N, M>::new();
        let mut max_iterations = 0;
        for index in 0..1000 {
            let (problem, x0) = random_problem(&mut rng);
            qp.reset();
            let r = qp.solve(&problem, &x0);
            assert_eq!(r.status, QpStatus::Optimal, "problem {index}");
            max_iterations = max_iterations.max(r.iterations);
            let violation = problem.violation(&r.x);
            assert!(violation <= 1e-8, "problem {index}: violation {violation}");
            let xc = clarabel_oracle(&problem, 1.0);
            let (fa, fc) = (problem.objective(&r.x), problem.objective(&xc));
            let rel = (fa - fc).abs() / fc.abs().max(1.0);
            assert!(rel <= 1e-6, "problem {index}: objective {fa} vs Clarabel {fc} (rel {rel:e})");
        }
        eprintln!("max active-set iterations over 1000 problems: {max_iterations}");
    }

    /// A degenerate problem: every constraint passes through the start `x0` (a vertex where more
    /// constraints meet than there are variables), with exact and scaled duplicates and sums of
    /// rows (linearly dependent normals), as the friction pyramids' edges of both feet meet at a
    /// corner of the support.
    fn degenerate_problem(rng: &mut Lcg) -> (QpProblem<N, M>, SVector<f64, N>) {
        let a = SMatrix::<f64, N, N>::from_fn(|_, _| rng.next());
        let h = a * a.transpose() + SMatrix::<f64, N, N>::identity() * 0.1;
        let g = SVector::<f64, N>::from_fn(|_, _| 5.0 * rng.next());
        let mut c = SMatrix::<f64, M, N>::from_fn(|_, _| rng.next());
        for i in (N / 2)..M {
            let (j, k) = (i % (N / 2), (i + 1) % (N / 2));
            let row = match i % 3 {
                0 => c.row(j).into_owned(),
                1 => c.row(j) * (0.5 + rng.next().abs()),
                _ => c.row(j) + c.row(k),
            };
            c.set_row(i, &row);
        }
        let x0 = SVector::<f64, N>::from_fn(|_, _| rng.next());
        let d = c * x0;
        (QpProblem { h, g, c, d }, x0)
    }

    #[test]
    fn the_wrench_distributions_instances_that_hit_the_iteration_limit_end_optimal() {
        // Six solves of the double-support wrench QP of the commanded stop-start walk
        // (scenarios/walking/command_stop_start_lmpc.toml), with the working set they started from,
        // that stopped at the iteration limit: after the full step onto the minimiser of the
        // working set the step stayed at 1e-7 (rounding, with forces of hundreds of newtons),
        // above the stationarity tolerance, for 100 iterations.
        let data = include_str!("testdata/wrench_qp_iteration_limit.jsonl");
        for (index, line) in data.lines().enumerate() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let f = |k: &str| v[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>();
            let problem = QpProblem::<12, 22> {
                h: SMatrix::from_column_slice(&f("h")),
                g: SVector::from_column_slice(&f("g")),
                c: SMatrix::from_column_slice(&f("c")),
                d: SVector::from_column_slice(&f("d")),
            };
            let x0 = SVector::<f64, 12>::from_column_slice(&f("x0"));
            let mut qp = DenseQp::<12, 22>::new();
            for (i, a) in v["active"].as_array().unwrap().iter().enumerate() {
                qp.active[i] = a.as_bool().unwrap();
            }
            let r = qp.solve(&problem, &x0);
            assert_eq!(r.status, QpStatus::Optimal, "instance {index}");
            assert!(r.iterations <= 10, "instance {index}: {} iterations", r.iterations);
            let xc = clarabel_oracle(&problem, 1e3);
            let (fa, fc) = (problem.objective(&r.x), problem.objective(&xc));
            assert!((fa - fc).abs() <= 1e-6 * fc.abs().max(1.0), "instance {index}: {fa} vs Clarabel {fc}");
        }
    }

    #[test]
    fn degenerate_vertices_with_dependent_constraints_do_not_cycle() {
        let mut rng = Lcg(7);
        let mut qp = DenseQp::<N, M>::new();
        let (mut max_iterations, mut failed) = (0, 0);
        for index in 0..1000 {
            let (problem, x0) = degenerate_problem(&mut rng);
            qp.reset();
            let r = qp.solve(&problem, &x0);
            if r.status != QpStatus::Optimal {
                failed += 1;
                continue;
            }
            max_iterations = max_iterations.max(r.iterations);
            assert!(problem.violation(&r.x) <= 1e-8, "problem {index}");
            let xc = clarabel_oracle(&problem, 1.0);
            let (fa, fc) = (problem.objective(&r.x), problem.objective(&xc));
            let rel = (fa - fc).abs() / fc.abs().max(1.0);
            assert!(rel <= 1e-6, "problem {index}: objective {fa} vs Clarabel {fc} (rel {rel:e})");
        }
        eprintln!("degenerate problems: {failed} of 1000 not optimal, max iterations {max_iterations}");
        assert_eq!(failed, 0, "solves that stopped at the iteration limit");
    }

    #[test]
    fn an_unconstrained_minimum_inside_the_feasible_set_is_found_in_one_step() {
        let h = SMatrix::<f64, 2, 2>::new(2.0, 0.0, 0.0, 4.0);
        let g = SVector::<f64, 2>::new(-2.0, -4.0); // minimum at (1, 1)
        let c = SMatrix::<f64, 1, 2>::new(1.0, 1.0);
        let d = SVector::<f64, 1>::new(5.0);
        let r = DenseQp::<2, 1>::new().solve(&QpProblem { h, g, c, d }, &SVector::zeros());
        assert_eq!(r.status, QpStatus::Optimal);
        assert!((r.x - SVector::<f64, 2>::new(1.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn a_projection_onto_a_half_plane_is_analytic() {
        // min |x - (2, 2)|^2 s.t. x1 + x2 <= 2: the answer is (1, 1), multiplier 2.
        let h = SMatrix::<f64, 2, 2>::identity() * 2.0;
        let g = SVector::<f64, 2>::new(-4.0, -4.0);
        let c = SMatrix::<f64, 1, 2>::new(1.0, 1.0);
        let d = SVector::<f64, 1>::new(2.0);
        let r = DenseQp::<2, 1>::new().solve(&QpProblem { h, g, c, d }, &SVector::zeros());
        assert_eq!(r.status, QpStatus::Optimal);
        assert!((r.x - SVector::<f64, 2>::new(1.0, 1.0)).norm() < 1e-12, "{:?}", r.x);
    }

    #[test]
    fn an_infeasible_start_is_reported() {
        let h = SMatrix::<f64, 1, 1>::identity();
        let c = SMatrix::<f64, 1, 1>::new(1.0);
        let problem = QpProblem { h, g: SVector::zeros(), c, d: SVector::<f64, 1>::new(-1.0) };
        let r = DenseQp::<1, 1>::new().solve(&problem, &SVector::zeros());
        assert_eq!(r.status, QpStatus::InfeasibleStart);
    }
}
