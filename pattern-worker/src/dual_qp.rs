//! A dense dual active-set QP solver (Goldfarb and Idnani, "A numerically stable dual method for
//! solving strictly convex quadratic programs", Math. Programming 27, 1983), the method of
//! quadprog, for the worker's small dense problems (the LMPC: 16 variables, 32 inequalities, 2
//! equalities).
//!
//! Solves `min 1/2 x'Px + q'x` subject to `A x = b` and `G x <= h`, `P` positive definite. The
//! dual method starts from the unconstrained minimum and adds the most violated constraint at a
//! time, keeping the active set's factorisation `J = L^-T Q` up to date with Givens rotations;
//! it needs no feasible starting point (unlike a primal active-set method), which suits an MPC
//! whose constraints move every solve. Checked against Clarabel (tests) and against the stored
//! optima of the LIPMWALK benchmark (`benches/benches/qp_folder.rs`).
//!
//! Workspaces are allocated once per problem size ([`DualQp::new`]); a solve allocates nothing.

use nalgebra::{DMatrix, DVector};
use robot_model::linalg::{cholesky_in_place, cholesky_solve};

/// Outcome of a solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Optimal.
    Optimal,
    /// The constraints cannot all hold.
    Infeasible,
    /// `P` is not positive definite.
    NotConvex,
    /// The iteration limit was reached.
    IterationLimit,
}

/// A problem `min 1/2 x'Px + q'x`, `A x = b`, `G x <= h`.
#[derive(Debug, Clone)]
pub struct Problem {
    /// Hessian, n x n, symmetric positive definite.
    pub p: DMatrix<f64>,
    /// Linear term, n.
    pub q: DVector<f64>,
    /// Equality matrix, me x n (me may be 0).
    pub a: DMatrix<f64>,
    /// Equality right-hand side, me.
    pub b: DVector<f64>,
    /// Inequality matrix, mi x n.
    pub g: DMatrix<f64>,
    /// Inequality right-hand side, mi.
    pub h: DVector<f64>,
}

impl Problem {
    /// `1/2 x'Px + q'x`.
    pub fn objective(&self, x: &DVector<f64>) -> f64 {
        0.5 * x.dot(&(&self.p * x)) + self.q.dot(x)
    }

    /// Largest constraint violation of `x`.
    pub fn violation(&self, x: &DVector<f64>) -> f64 {
        let eq = (&self.a * x - &self.b).amax();
        let ineq = (&self.g * x - &self.h).iter().fold(0.0f64, |m, v| m.max(*v));
        if self.b.is_empty() {
            ineq
        } else {
            eq.max(ineq)
        }
    }
}

/// Solver workspace for one problem size.
#[derive(Debug, Clone)]
pub struct DualQp {
    n: usize,
    l: DMatrix<f64>,
    j: DMatrix<f64>,
    r: DMatrix<f64>,
    d: DVector<f64>,
    z: DVector<f64>,
    rv: DVector<f64>,
    u: DVector<f64>,
    active: Vec<usize>,
    is_active: Vec<bool>,
    slack: DVector<f64>,
    /// Solution of the last solve.
    pub x: DVector<f64>,
    /// Iterations (constraints added or dropped) of the last solve.
    pub iterations: u32,
}

/// Most iterations of one solve.
pub const MAX_ITERATIONS: u32 = 500;
const EPS: f64 = 1e-12;

impl DualQp {
    /// A workspace for `n` variables and up to `m` constraints in all.
    pub fn new(n: usize, m: usize) -> Self {
        Self {
            n,
            l: DMatrix::zeros(n, n),
            j: DMatrix::zeros(n, n),
            r: DMatrix::zeros(n, n),
            d: DVector::zeros(n),
            z: DVector::zeros(n),
            rv: DVector::zeros(n),
            u: DVector::zeros(n + 1),
            active: Vec::with_capacity(n + 1),
            is_active: Vec::with_capacity(m),
            slack: DVector::zeros(m),
            x: DVector::zeros(n),
            iterations: 0,
        }
    }

    /// Solves `problem` (sizes as given to [`Self::new`]); the solution is [`Self::x`].
    pub fn solve(&mut self, problem: &Problem) -> Status {
        let n = self.n;
        let me = problem.b.len();
        let mi = problem.h.len();
        self.iterations = 0;
        // Cholesky P = L L', J = L^-T, x = -P^-1 q.
        self.l.copy_from(&problem.p);
        if !cholesky_in_place(&mut self.l, n) {
            return Status::NotConvex;
        }
        self.j.fill(0.0);
        for c in 0..n {
            // Solve L' j_c = e_c (upper triangular).
            for row in (0..n).rev() {
                let mut v = if row == c { 1.0 } else { 0.0 };
                for k in row + 1..n {
                    v -= self.l[(k, row)] * self.j[(k, c)];
                }
                self.j[(row, c)] = v / self.l[(row, row)];
            }
        }
        self.x.copy_from(&problem.q);
        self.x.neg_mut();
        cholesky_solve(&self.l, n, &mut self.x);
        self.r.fill(0.0);
        self.u.fill(0.0);
        self.active.clear();
        self.is_active.clear();
        self.is_active.resize(mi, false);
        let mut r_norm = 1.0f64;

        // Equalities first, each a full step.
        for i in 0..me {
            let np = problem.a.row(i).transpose();
            self.direction(&np);
            let zn = self.z.dot(&np);
            let t = if self.z.norm_squared() > EPS { (problem.b[i] - np.dot(&self.x)) / zn } else { 0.0 };
            self.x.axpy(t, &self.z, 1.0);
            let iq = self.active.len();
            self.u[iq] = t;
            for k in 0..iq {
                self.u[k] -= t * self.rv[k];
            }
            if !self.add_constraint(&mut r_norm) {
                return Status::Infeasible; // dependent equalities
            }
            self.active.push(usize::MAX - i);
        }

        // Inequalities: `g_i' x <= h_i` is `s_i = h_i - g_i' x >= 0`.
        loop {
            for i in 0..mi {
                self.slack[i] = problem.h[i] - problem.g.row(i).dot(&self.x.transpose());
            }
            // The most violated inactive constraint.
            let mut ip = None;
            let mut worst = -1e-10 * (1.0 + problem.h.amax());
            for i in 0..mi {
                if !self.is_active[i] && self.slack[i] < worst {
                    worst = self.slack[i];
                    ip = Some(i);
                }
            }
            let Some(ip) = ip else { return Status::Optimal };
            let np: DVector<f64> = -problem.g.row(ip).transpose();
            let iq0 = self.active.len();
            self.u[iq0] = 0.0;
            // Step 2: add ip, dropping blocking constraints on the way.
            loop {
                self.iterations += 1;
                if self.iterations > MAX_ITERATIONS {
                    return Status::IterationLimit;
                }
                self.direction(&np);
                let iq = self.active.len();
                // Partial (dual) step: the first active inequality whose multiplier reaches 0.
                let mut t1 = f64::INFINITY;
                let mut drop = None;
                for k in me..iq {
                    if self.rv[k] > 0.0 {
                        let ratio = self.u[k] / self.rv[k];
                        if ratio < t1 {
                            t1 = ratio;
                            drop = Some(k);
                        }
                    }
                }
                // Full (primal) step.
                let zn = self.z.dot(&np);
                let s_ip = problem.h[ip] - problem.g.row(ip).dot(&self.x.transpose());
                let t2 =
                    if self.z.norm_squared() > EPS && zn.abs() > EPS { (-s_ip / zn).max(0.0) } else { f64::INFINITY };
                let t = t1.min(t2);
                if !t.is_finite() {
                    return Status::Infeasible;
                }
                if !t2.is_finite() {
                    // Dual step only.
                    for k in 0..iq {
                        self.u[k] -= t * self.rv[k];
                    }
                    self.u[iq] += t;
                    let k = drop.expect("a blocking constraint");
                    self.delete_constraint(k);
                    continue;
                }
                self.x.axpy(t, &self.z, 1.0);
                for k in 0..iq {
                    self.u[k] -= t * self.rv[k];
                }
                self.u[iq] += t;
                if t == t2 {
                    if !self.add_constraint(&mut r_norm) {
                        return Status::Infeasible;
                    }
                    self.active.push(ip);
                    self.is_active[ip] = true;
                    break;
                }
                let k = drop.expect("a blocking constraint");
                self.delete_constraint(k);
            }
        }
    }

    /// For the constraint normal `np` (as `np' x >= ...`): `d = J' np`, the primal direction
    /// `z = J2 d2` and the dual direction `r = R^-1 d1` of the current active set.
    fn direction(&mut self, np: &DVector<f64>) {
        let (n, iq) = (self.n, self.active.len());
        self.j.tr_mul_to(np, &mut self.d);
        self.z.fill(0.0);
        for c in iq..n {
            let dc = self.d[c];
            for k in 0..n {
                self.z[k] += self.j[(k, c)] * dc;
            }
        }
        for i in (0..iq).rev() {
            let mut v = self.d[i];
            for k in i + 1..iq {
                v -= self.r[(i, k)] * self.rv[k];
            }
            self.rv[i] = v / self.r[(i, i)];
        }
    }

    /// Appends the constraint whose `d` was just computed to the factorisation.
    fn add_constraint(&mut self, r_norm: &mut f64) -> bool {
        let (n, iq) = (self.n, self.active.len());
        if iq >= n {
            return false; // n constraints active already: any other is dependent
        }
        for jj in (iq + 1..n).rev() {
            let (mut cc, mut ss) = (self.d[jj - 1], self.d[jj]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            self.d[jj] = 0.0;
            ss /= h;
            cc /= h;
            if cc < 0.0 {
                cc = -cc;
                ss = -ss;
                self.d[jj - 1] = -h;
            } else {
                self.d[jj - 1] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in 0..n {
                let (t1, t2) = (self.j[(k, jj - 1)], self.j[(k, jj)]);
                self.j[(k, jj - 1)] = t1 * cc + t2 * ss;
                self.j[(k, jj)] = xny * (t1 + self.j[(k, jj - 1)]) - t2;
            }
        }
        for i in 0..=iq {
            self.r[(i, iq)] = self.d[i];
        }
        if self.d[iq].abs() <= EPS * *r_norm {
            return false;
        }
        *r_norm = r_norm.max(self.d[iq].abs());
        true
    }

    /// Removes the active constraint at position `qq` and restores the factorisation.
    fn delete_constraint(&mut self, qq: usize) {
        let n = self.n;
        let iq = self.active.len();
        let removed = self.active.remove(qq);
        if removed < self.is_active.len() {
            self.is_active[removed] = false;
        }
        for i in qq..iq - 1 {
            self.u[i] = self.u[i + 1];
            for row in 0..n {
                self.r[(row, i)] = self.r[(row, i + 1)];
            }
        }
        // The multiplier of the constraint being added moves down with the others.
        self.u[iq - 1] = self.u[iq];
        self.u[iq] = 0.0;
        for row in 0..n {
            self.r[(row, iq - 1)] = 0.0;
        }
        let iq = iq - 1;
        for jj in qq..iq {
            let (mut cc, mut ss) = (self.r[(jj, jj)], self.r[(jj + 1, jj)]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            cc /= h;
            ss /= h;
            self.r[(jj + 1, jj)] = 0.0;
            if cc < 0.0 {
                self.r[(jj, jj)] = -h;
                cc = -cc;
                ss = -ss;
            } else {
                self.r[(jj, jj)] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in jj + 1..iq {
                let (t1, t2) = (self.r[(jj, k)], self.r[(jj + 1, k)]);
                self.r[(jj, k)] = t1 * cc + t2 * ss;
                self.r[(jj + 1, k)] = xny * (t1 + self.r[(jj, k)]) - t2;
            }
            for k in 0..n {
                let (t1, t2) = (self.j[(k, jj)], self.j[(k, jj + 1)]);
                self.j[(k, jj)] = t1 * cc + t2 * ss;
                self.j[(k, jj + 1)] = xny * (self.j[(k, jj)] + t1) - t2;
            }
        }
    }
}

#[cfg(test)]
/// Clarabel on the same problem (the oracle of the tests).
pub(crate) fn clarabel_solution(problem: &Problem) -> DVector<f64> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT};
    let n = problem.q.len();
    let (me, mi) = (problem.b.len(), problem.h.len());
    let rows =
        |m: &DMatrix<f64>| (0..m.nrows()).map(|i| m.row(i).iter().copied().collect::<Vec<_>>()).collect::<Vec<_>>();
    let mut a = rows(&problem.a);
    a.extend(rows(&problem.g));
    let mut rhs: Vec<f64> = problem.b.iter().copied().collect();
    rhs.extend(problem.h.iter());
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-10,
        tol_gap_rel: 1e-11,
        tol_feas: 1e-10,
        max_iter: 500,
        ..Default::default()
    };
    let mut cones = vec![];
    if me > 0 {
        cones.push(ZeroConeT(me));
    }
    cones.push(NonnegativeConeT(mi));
    let p = CscMatrix::from(&rows(&problem.p)).to_triu();
    let a = if a.is_empty() { CscMatrix::zeros((0, n)) } else { CscMatrix::from(&a) };
    let q: Vec<f64> = problem.q.iter().copied().collect();
    let mut solver = DefaultSolver::new(&p, &q, &a, &rhs, &cones, settings).unwrap();
    solver.solve();
    assert!(
        matches!(solver.solution.status, SolverStatus::Solved | SolverStatus::AlmostSolved),
        "Clarabel: {:?}",
        solver.solution.status
    );
    DVector::from_column_slice(&solver.solution.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reproducible generator of test problems.
    struct Lcg(u64);

    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    /// A random strictly convex problem with `me` equalities and `mi` inequalities, feasible by
    /// construction (the constraints hold at a random point with slack).
    fn random_problem(rng: &mut Lcg, n: usize, me: usize, mi: usize) -> Problem {
        let m = DMatrix::from_fn(n, n, |_, _| rng.next());
        let p = &m * m.transpose() + DMatrix::identity(n, n) * 0.1;
        let q = DVector::from_fn(n, |_, _| 3.0 * rng.next());
        let x0 = DVector::from_fn(n, |_, _| rng.next());
        let a = DMatrix::from_fn(me, n, |_, _| rng.next());
        let b = &a * &x0;
        let g = DMatrix::from_fn(mi, n, |_, _| rng.next());
        let h = &g * &x0 + DVector::from_fn(mi, |_, _| 0.5 * (rng.next() + 1.0));
        Problem { p, q, a, b, g, h }
    }

    #[test]
    fn the_unconstrained_minimum_is_the_newton_point() {
        let p = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let q = DVector::from_row_slice(&[-1.0, 2.0]);
        let problem = Problem {
            p: p.clone(),
            q: q.clone(),
            a: DMatrix::zeros(0, 2),
            b: DVector::zeros(0),
            g: DMatrix::zeros(0, 2),
            h: DVector::zeros(0),
        };
        let mut qp = DualQp::new(2, 0);
        assert_eq!(qp.solve(&problem), Status::Optimal);
        let expected = -p.try_inverse().unwrap() * q;
        assert!((&qp.x - expected).norm() < 1e-12);
    }

    #[test]
    fn a_box_constrained_problem_has_the_clamped_analytic_solution() {
        // min 1/2 |x - c|^2 with x <= 1 componentwise: x = min(c, 1).
        let c = DVector::from_row_slice(&[2.0, 0.5, 3.0]);
        let problem = Problem {
            p: DMatrix::identity(3, 3),
            q: -c.clone(),
            a: DMatrix::zeros(0, 3),
            b: DVector::zeros(0),
            g: DMatrix::identity(3, 3),
            h: DVector::from_element(3, 1.0),
        };
        let mut qp = DualQp::new(3, 3);
        assert_eq!(qp.solve(&problem), Status::Optimal);
        assert!((&qp.x - DVector::from_row_slice(&[1.0, 0.5, 1.0])).norm() < 1e-12, "{}", qp.x);
    }

    #[test]
    fn it_matches_clarabel_on_random_problems_with_equalities_and_inequalities() {
        let mut rng = Lcg(42);
        let mut worst = (0.0f64, 0.0f64);
        for trial in 0..300 {
            let (n, me, mi) = (4 + trial % 13, trial % 3, 8 + trial % 25);
            let problem = random_problem(&mut rng, n, me, mi);
            let mut qp = DualQp::new(n, me + mi);
            assert_eq!(qp.solve(&problem), Status::Optimal, "trial {trial}");
            let reference = clarabel_solution(&problem);
            let (ours, theirs) = (problem.objective(&qp.x), problem.objective(&reference));
            let rel = (ours - theirs).abs() / (1.0 + theirs.abs());
            worst = (worst.0.max(rel), worst.1.max(problem.violation(&qp.x)));
            assert!(rel < 1e-7, "trial {trial}: objective {ours} vs Clarabel {theirs}");
            assert!(problem.violation(&qp.x) < 1e-8, "trial {trial}: violation {}", problem.violation(&qp.x));
        }
        eprintln!("worst relative objective difference {:.1e}, worst violation {:.1e}", worst.0, worst.1);
    }

    #[test]
    fn contradicting_constraints_are_infeasible() {
        let problem = Problem {
            p: DMatrix::identity(1, 1),
            q: DVector::zeros(1),
            a: DMatrix::zeros(0, 1),
            b: DVector::zeros(0),
            g: DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
            h: DVector::from_row_slice(&[-1.0, -1.0]), // x <= -1 and x >= 1
        };
        assert_eq!(DualQp::new(1, 2).solve(&problem), Status::Infeasible);
    }
}
