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
use robot_model::linalg::cholesky_in_place;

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
///
/// [`DualQp::solve`] starts cold: it factorises `P` and adds constraints from the unconstrained
/// minimum. [`DualQp::resolve`] is for a sequence of problems with the same matrices, as an
/// MPC's consecutive solves: when `P` equals (entry by entry) that of the previous solve, its
/// factorisation is reused; when `A` and `G` are equal too and the previous solve was optimal,
/// the solve starts from its active set, whose factorisation `J`, `R` is still valid for the same
/// constraint rows: the primal point on those constraints is one triangular solve, inequalities
/// whose multiplier has turned negative are dropped, and the dual iteration goes on from there
/// (any primal-dual pair with the active constraints holding and nonnegative multipliers is a
/// valid start of the dual method). Otherwise it solves cold.
#[derive(Debug, Clone)]
pub struct DualQp {
    n: usize,
    /// Cholesky factor of `P` (lower triangle).
    l: DMatrix<f64>,
    /// `L^-T`, column-major, upper triangular: what re-solves with the same `P` reuse.
    j0: Vec<f64>,
    /// `J = L^-T Q`, column-major.
    j: Vec<f64>,
    /// The active set's `R`, column-major, upper triangular.
    r: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rv: Vec<f64>,
    u: Vec<f64>,
    /// The normal of the constraint being added, as `np' x >= rhs`.
    np: Vec<f64>,
    /// Active constraints: inequality `i` as `i`, equality `i` as `usize::MAX - i`.
    active: Vec<usize>,
    is_active: Vec<bool>,
    slack: Vec<f64>,
    r_norm: f64,
    /// `P` of the factorisation, `A` and `G` of the last solve (what a re-solve compares).
    key_p: Vec<f64>,
    key_a: Vec<f64>,
    key_g: Vec<f64>,
    factorised: bool,
    /// The active set and its factorisation are those of an optimal last solve.
    warm: bool,
    /// Solution of the last solve.
    pub x: DVector<f64>,
    /// Iterations (constraints added or dropped) of the last solve.
    pub iterations: u32,
    /// Factorisations of `P` so far.
    pub factorisations: u64,
    /// Solves started from the previous active set so far.
    pub warm_starts: u64,
}

/// Most iterations of one solve.
pub const MAX_ITERATIONS: u32 = 500;
const EPS: f64 = 1e-12;

/// `a' b`, four partial sums.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = a4.remainder().iter().zip(b4.remainder()).map(|(x, y)| x * y).sum();
    let mut s = [0.0; 4];
    for (x, y) in a4.zip(b4) {
        for k in 0..4 {
            s[k] += x[k] * y[k];
        }
    }
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

/// `y += t x`.
#[inline]
fn axpy(y: &mut [f64], t: f64, x: &[f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += t * x;
    }
}

impl DualQp {
    /// A workspace for `n` variables and up to `m` constraints in all.
    pub fn new(n: usize, m: usize) -> Self {
        Self {
            n,
            l: DMatrix::zeros(n, n),
            j0: vec![0.0; n * n],
            j: vec![0.0; n * n],
            r: vec![0.0; n * n],
            d: vec![0.0; n],
            z: vec![0.0; n],
            rv: vec![0.0; n + 1],
            u: vec![0.0; n + 1],
            np: vec![0.0; n],
            active: Vec::with_capacity(n + 1),
            is_active: Vec::with_capacity(m),
            slack: vec![0.0; m],
            r_norm: 1.0,
            key_p: Vec::with_capacity(n * n),
            key_a: Vec::with_capacity(m * n),
            key_g: Vec::with_capacity(m * n),
            factorised: false,
            warm: false,
            x: DVector::zeros(n),
            iterations: 0,
            factorisations: 0,
            warm_starts: 0,
        }
    }

    /// Solves `problem` from scratch (sizes as given to [`Self::new`]); the solution is
    /// [`Self::x`].
    pub fn solve(&mut self, problem: &Problem) -> Status {
        self.warm = false;
        self.factorised = false;
        self.iterations = 0;
        if !self.factorise(problem) {
            return Status::NotConvex;
        }
        self.start_cold(problem)
    }

    /// Solves `problem`, reusing the previous solve's factorisation of `P` when `P` is unchanged
    /// and starting from its active set when `A` and `G` are unchanged too; else as
    /// [`Self::solve`].
    pub fn resolve(&mut self, problem: &Problem) -> Status {
        if !(self.factorised && self.key_p == problem.p.as_slice()) {
            return self.solve(problem);
        }
        self.iterations = 0;
        let same_rows = self.key_a == problem.a.as_slice() && self.key_g == problem.g.as_slice();
        if !(self.warm && same_rows) {
            self.keep_rows(problem);
            return self.start_cold(problem);
        }
        self.warm_starts += 1;
        self.start_warm(problem)
    }

    /// Keeps `A` and `G` (what a warm start compares).
    fn keep_rows(&mut self, problem: &Problem) {
        self.key_a.clear();
        self.key_a.extend_from_slice(problem.a.as_slice());
        self.key_g.clear();
        self.key_g.extend_from_slice(problem.g.as_slice());
    }

    /// Cholesky `P = L L'` and `J0 = L^-T`; keeps `P`, `A` and `G` for [`Self::resolve`].
    fn factorise(&mut self, problem: &Problem) -> bool {
        let n = self.n;
        self.l.copy_from(&problem.p);
        if !cholesky_in_place(&mut self.l, n) {
            return false;
        }
        self.factorisations += 1;
        let l = self.l.as_slice();
        self.j0.fill(0.0);
        for c in 0..n {
            // Column c of L^-T solves L' j = e_c; it is zero below row c.
            let col = &mut self.j0[c * n..(c + 1) * n];
            col[c] = 1.0 / l[c * n + c];
            for row in (0..c).rev() {
                let v = -dot(&l[row * n + row + 1..row * n + c + 1], &col[row + 1..=c]);
                col[row] = v / l[row * n + row];
            }
        }
        self.key_p.clear();
        self.key_p.extend_from_slice(problem.p.as_slice());
        self.keep_rows(problem);
        self.factorised = true;
        true
    }

    /// `x = -P^-1 q = -J0 J0' q`.
    fn unconstrained_minimum(&mut self, q: &DVector<f64>) {
        let n = self.n;
        let q = q.as_slice();
        let x = self.x.as_mut_slice();
        x.fill(0.0);
        for c in 0..n {
            let col = &self.j0[c * n..c * n + c + 1];
            let t = -dot(col, &q[..=c]);
            axpy(&mut x[..=c], t, col);
        }
    }

    /// Loads the normal of constraint `id` into `np` (as `np' x >= rhs`) and returns `rhs`.
    fn load_normal(&mut self, problem: &Problem, id: usize) -> f64 {
        let mi = problem.h.len();
        if id < mi {
            for (c, v) in self.np.iter_mut().enumerate() {
                *v = -problem.g[(id, c)];
            }
            -problem.h[id]
        } else {
            let i = usize::MAX - id;
            for (c, v) in self.np.iter_mut().enumerate() {
                *v = problem.a[(i, c)];
            }
            problem.b[i]
        }
    }

    fn start_cold(&mut self, problem: &Problem) -> Status {
        let me = problem.b.len();
        let mi = problem.h.len();
        self.j.copy_from_slice(&self.j0);
        self.unconstrained_minimum(&problem.q);
        self.r.fill(0.0);
        self.u.fill(0.0);
        self.active.clear();
        self.is_active.clear();
        self.is_active.resize(mi, false);
        self.r_norm = 1.0;
        // Equalities first, each a full step.
        for i in 0..me {
            let rhs = self.load_normal(problem, usize::MAX - i);
            self.direction();
            let zn = dot(&self.z, &self.np);
            let z2 = dot(&self.z, &self.z);
            let t = if z2 > EPS { (rhs - dot(&self.np, self.x.as_slice())) / zn } else { 0.0 };
            axpy(self.x.as_mut_slice(), t, &self.z);
            let iq = self.active.len();
            self.u[iq] = t;
            for k in 0..iq {
                self.u[k] -= t * self.rv[k];
            }
            if !self.add_constraint() {
                return Status::Infeasible; // dependent equalities
            }
            self.active.push(usize::MAX - i);
        }
        self.iterate(problem)
    }

    /// Starts from the last solve's active set: the point where those constraints hold with
    /// equality, `x = x0 + J1 R^-T (rhs - N' x0)`, and its multipliers `u = R^-1 R^-T (rhs - N'
    /// x0)`; an inequality whose multiplier is negative is dropped and the point recomputed.
    fn start_warm(&mut self, problem: &Problem) -> Status {
        let n = self.n;
        let me = problem.b.len();
        let mi = problem.h.len();
        self.is_active.clear();
        self.is_active.resize(mi, false);
        loop {
            self.unconstrained_minimum(&problem.q);
            let iq = self.active.len();
            // rv <- R^-T (rhs - N' x0), forward substitution (R' is lower triangular).
            for k in 0..iq {
                let rhs = self.load_normal(problem, self.active[k]);
                let mut v = rhs - dot(&self.np, self.x.as_slice());
                for p in 0..k {
                    v -= self.r[k * n + p] * self.rv[p];
                }
                self.rv[k] = v / self.r[k * n + k];
            }
            for k in 0..iq {
                axpy(self.x.as_mut_slice(), self.rv[k], &self.j[k * n..(k + 1) * n]);
            }
            // u <- R^-1 rv, back substitution.
            for k in (0..iq).rev() {
                let mut v = self.rv[k];
                for p in k + 1..iq {
                    v -= self.r[p * n + k] * self.u[p];
                }
                self.u[k] = v / self.r[k * n + k];
            }
            self.u[iq] = 0.0;
            let mut most_negative = None;
            let mut worst = 0.0;
            for k in me..iq {
                if self.u[k] < worst {
                    worst = self.u[k];
                    most_negative = Some(k);
                }
            }
            match most_negative {
                Some(k) => {
                    self.iterations += 1;
                    self.delete_constraint(k);
                }
                None => break,
            }
        }
        for &id in &self.active[me..] {
            self.is_active[id] = true;
        }
        self.iterate(problem)
    }

    /// The dual iteration on the inequalities from the current primal-dual pair.
    fn iterate(&mut self, problem: &Problem) -> Status {
        let n = self.n;
        let me = problem.b.len();
        let mi = problem.h.len();
        let g = problem.g.as_slice();
        let threshold = -1e-10 * (1.0 + problem.h.amax());
        // Inequalities: `g_i' x <= h_i` is `s_i = h_i - g_i' x >= 0`.
        let status = loop {
            let slack = &mut self.slack[..mi];
            slack.copy_from_slice(problem.h.as_slice());
            for c in 0..n {
                axpy(slack, -self.x[c], &g[c * mi..(c + 1) * mi]);
            }
            // The most violated inactive constraint.
            let mut ip = None;
            let mut worst = threshold;
            for (i, (&s, &active)) in slack.iter().zip(&self.is_active).enumerate() {
                if !active && s < worst {
                    worst = s;
                    ip = Some(i);
                }
            }
            let Some(ip) = ip else { break Status::Optimal };
            let rhs = self.load_normal(problem, ip);
            let iq0 = self.active.len();
            self.u[iq0] = 0.0;
            // Step 2: add ip, dropping blocking constraints on the way.
            let added = loop {
                self.iterations += 1;
                if self.iterations > MAX_ITERATIONS {
                    break Err(Status::IterationLimit);
                }
                self.direction();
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
                let zn = dot(&self.z, &self.np);
                let s_ip = dot(&self.np, self.x.as_slice()) - rhs;
                let z2 = dot(&self.z, &self.z);
                let t2 = if z2 > EPS && zn.abs() > EPS { (-s_ip / zn).max(0.0) } else { f64::INFINITY };
                let t = t1.min(t2);
                if !t.is_finite() {
                    break Err(Status::Infeasible);
                }
                if t2.is_finite() {
                    axpy(self.x.as_mut_slice(), t, &self.z);
                }
                for k in 0..iq {
                    self.u[k] -= t * self.rv[k];
                }
                self.u[iq] += t;
                if t2.is_finite() && t == t2 {
                    if !self.add_constraint() {
                        break Err(Status::Infeasible);
                    }
                    self.active.push(ip);
                    self.is_active[ip] = true;
                    break Ok(());
                }
                let k = drop.expect("a blocking constraint");
                self.delete_constraint(k);
            };
            if let Err(status) = added {
                break status;
            }
        };
        self.warm = status == Status::Optimal;
        status
    }

    /// For the constraint normal `np` (as `np' x >= ...`): `d = J' np`, the primal direction
    /// `z = J2 d2` and the dual direction `r = R^-1 d1` of the current active set.
    fn direction(&mut self) {
        let (n, iq) = (self.n, self.active.len());
        for c in 0..n {
            self.d[c] = dot(&self.j[c * n..(c + 1) * n], &self.np);
        }
        self.z.fill(0.0);
        for c in iq..n {
            axpy(&mut self.z, self.d[c], &self.j[c * n..(c + 1) * n]);
        }
        for i in (0..iq).rev() {
            let mut v = self.d[i];
            for k in i + 1..iq {
                v -= self.r[k * n + i] * self.rv[k];
            }
            self.rv[i] = v / self.r[i * n + i];
        }
    }

    /// Appends the constraint whose `d` was just computed to the factorisation.
    fn add_constraint(&mut self) -> bool {
        let (n, iq) = (self.n, self.active.len());
        if iq >= n {
            return false; // n constraints active already: any other is dependent
        }
        for jj in (iq + 1..n).rev() {
            let (mut cc, mut ss) = (self.d[jj - 1], self.d[jj]);
            let h = (cc * cc + ss * ss).sqrt();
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
            let (left, right) = self.j[(jj - 1) * n..(jj + 1) * n].split_at_mut(n);
            for (a, b) in left.iter_mut().zip(right.iter_mut()) {
                let (t1, t2) = (*a, *b);
                *a = t1 * cc + t2 * ss;
                *b = xny * (t1 + *a) - t2;
            }
        }
        self.r[iq * n..iq * n + iq + 1].copy_from_slice(&self.d[..=iq]);
        if self.d[iq].abs() <= EPS * self.r_norm {
            return false;
        }
        self.r_norm = self.r_norm.max(self.d[iq].abs());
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
        }
        self.r.copy_within((qq + 1) * n..iq * n, qq * n);
        // The multiplier of the constraint being added moves down with the others.
        self.u[iq - 1] = self.u[iq];
        self.u[iq] = 0.0;
        self.r[(iq - 1) * n..iq * n].fill(0.0);
        let iq = iq - 1;
        for jj in qq..iq {
            let (mut cc, mut ss) = (self.r[jj * n + jj], self.r[jj * n + jj + 1]);
            let h = (cc * cc + ss * ss).sqrt();
            if h == 0.0 {
                continue;
            }
            cc /= h;
            ss /= h;
            self.r[jj * n + jj + 1] = 0.0;
            if cc < 0.0 {
                self.r[jj * n + jj] = -h;
                cc = -cc;
                ss = -ss;
            } else {
                self.r[jj * n + jj] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in jj + 1..iq {
                let (t1, t2) = (self.r[k * n + jj], self.r[k * n + jj + 1]);
                self.r[k * n + jj] = t1 * cc + t2 * ss;
                self.r[k * n + jj + 1] = xny * (t1 + self.r[k * n + jj]) - t2;
            }
            let (left, right) = self.j[jj * n..(jj + 2) * n].split_at_mut(n);
            for (a, b) in left.iter_mut().zip(right.iter_mut()) {
                let (t1, t2) = (*a, *b);
                *a = t1 * cc + t2 * ss;
                *b = xny * (*a + t1) - t2;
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
    fn re_solves_reuse_the_factorisation_and_the_active_set_and_match_cold_solves_and_clarabel() {
        // A sequence like an MPC's: the same P, A and G, q, b and h moving from solve to solve.
        let mut rng = Lcg(7);
        let (n, me, mi) = (12, 2, 24);
        let mut problem = random_problem(&mut rng, n, me, mi);
        let mut warm = DualQp::new(n, me + mi);
        let mut cold = DualQp::new(n, me + mi);
        let mut worst = 0.0f64;
        let (mut changed, mut active) = (0, 0);
        for step in 0..200 {
            for v in problem.q.iter_mut() {
                *v += 0.3 * rng.next();
            }
            for v in problem.h.iter_mut() {
                *v = (*v + 0.1 * rng.next()).max(0.05);
            }
            for v in problem.b.iter_mut() {
                *v += 0.02 * rng.next();
            }
            // Feasible: x = 0 satisfies G x <= h; the equalities through a point near it.
            let x0 = DVector::from_fn(n, |_, _| 0.01 * rng.next());
            problem.h = problem.h.sup(&(&problem.g * &x0 + DVector::from_element(mi, 0.01)));
            problem.b = &problem.a * &x0;
            assert_eq!(warm.resolve(&problem), Status::Optimal, "step {step}");
            changed += usize::from(warm.iterations > 0);
            active += warm.active.len() - me;
            assert_eq!(cold.solve(&problem), Status::Optimal, "step {step}");
            let (a, b) = (problem.objective(&warm.x), problem.objective(&cold.x));
            worst = worst.max((&warm.x - &cold.x).amax());
            assert!((a - b).abs() <= 1e-10 * (1.0 + b.abs()), "step {step}: {a} warm vs {b} cold");
            assert!(problem.violation(&warm.x) < 1e-9, "step {step}");
            if step % 20 == 0 {
                let reference = clarabel_solution(&problem);
                let c = problem.objective(&reference);
                assert!((a - c).abs() <= 1e-7 * (1.0 + c.abs()), "step {step}: {a} vs Clarabel {c}");
            }
        }
        assert_eq!(warm.factorisations, 1);
        assert_eq!(warm.warm_starts, 199);
        assert_eq!(cold.factorisations, 200);
        // The sequence exercises the warm start: inequalities active, the active set changing.
        assert!(active > 200 && changed > 50, "{active} active in all, {changed} solves changed the set");
        eprintln!("worst difference warm - cold {worst:.1e}, {active} active, {changed} changed");
        // Another P: factorised again, and right.
        problem.p += DMatrix::identity(n, n);
        assert_eq!(warm.resolve(&problem), Status::Optimal);
        assert_eq!(warm.factorisations, 2);
        assert_eq!(cold.solve(&problem), Status::Optimal);
        assert!((&warm.x - &cold.x).amax() < 1e-9);
    }

    #[test]
    fn a_warm_start_drops_the_constraints_that_no_longer_hold_the_optimum() {
        // min 1/2 |x - c|^2, x <= 1: x = min(c, 1). From c = (2, 0.5, 3) (x0 and x2 on their
        // bounds) to c = (0.5, 2, 3): the bound of x0 must go, that of x1 come in.
        let mut problem = Problem {
            p: DMatrix::identity(3, 3),
            q: -DVector::from_row_slice(&[2.0, 0.5, 3.0]),
            a: DMatrix::zeros(0, 3),
            b: DVector::zeros(0),
            g: DMatrix::identity(3, 3),
            h: DVector::from_element(3, 1.0),
        };
        let mut qp = DualQp::new(3, 3);
        assert_eq!(qp.resolve(&problem), Status::Optimal);
        assert!((&qp.x - DVector::from_row_slice(&[1.0, 0.5, 1.0])).amax() < 1e-12, "{}", qp.x);
        problem.q = -DVector::from_row_slice(&[0.5, 2.0, 3.0]);
        assert_eq!(qp.resolve(&problem), Status::Optimal);
        assert_eq!(qp.warm_starts, 1);
        assert!((&qp.x - DVector::from_row_slice(&[0.5, 1.0, 1.0])).amax() < 1e-12, "{}", qp.x);
        // And the same problem again: the active set is the optimum's, no iteration.
        assert_eq!(qp.resolve(&problem), Status::Optimal);
        assert_eq!(qp.iterations, 0);
        assert!((&qp.x - DVector::from_row_slice(&[0.5, 1.0, 1.0])).amax() < 1e-12, "{}", qp.x);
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
