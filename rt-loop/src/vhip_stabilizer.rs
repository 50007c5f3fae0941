//! The 4D DCM stabilizer of the variable-height inverted pendulum (VHIP), after the DCM seminar
//! (docs/design.md §5, alternative), and the 3D DCM "VRP" law it is compared with.
//!
//! The VHIP `cdd = lambda (c - z) + g` (both the ZMP `z` and the stiffness `lambda` are inputs)
//! has the exponential dichotomy of the 4D DCM `(xi, omega)`:
//!
//! ```text
//! xi = c + cdot / omega,   xi_dot = (lambda / omega) (xi - z) + g / omega,   omega_dot = omega^2 - lambda
//! ```
//!
//! Linearized about the reference `(xi_d, omega_d, z_d, lambda_d)`: `dx_dot = A dx + B du` with
//! `dx = (d_xi, d_omega)`, `du = (d_z, d_lambda)` ([`linearize`]). `omega` is not measured: the
//! measured `(c, cdot)` only fixes `xi = c + cdot / omega` once `omega` is chosen, so the
//! controller *chooses* `d_omega` (and with it `d_xi`, linearized), with `d_z` and `d_lambda`, by
//! least-squares pole placement:
//!
//! ```text
//! minimise  |A dx + B du - (1 - k) diag(lambda_d/omega_d I3, 2 omega_d) dx|^2 + w_s s^2 + w_u |du|^2
//! s.t.      z_d + d_z in the support polygon,   lambda_min <= lambda_d + d_lambda <= lambda_max,
//!           h_min - s <= xi_d,z + d_xi_z <= h_max + s,   s >= 0
//! ```
//!
//! over `(d_omega, d_z_x, d_z_y, d_lambda, s)` (the ZMP stays on the contact plane). Without
//! active constraints the closed loop has the poles `(1 - k) lambda_d / omega_d` (three times)
//! and `(1 - k) 2 omega_d`, convergent for `k > 1`. Solved by [`crate::dense_qp`]
//! (allocation-free), cross-checked against Clarabel in the tests. The desired contact force is
//! `f = m lambda (c - z)`.
//!
//! References: S. Caron, "Biped stabilization by linear feedback of the variable-height inverted
//! pendulum model", ICRA 2020; the seminar's slides (../shared/seeds); J. Englsberger et al.,
//! T-RO 2015, for the 3D DCM and its virtual repellent point (VRP).

use nalgebra::{Matrix4, SMatrix, SVector, Vector2, Vector3, Vector4};

use crate::dense_qp::{DenseQp, QpProblem, QpStatus};

pub use robot_model::stabilizer::VhipParams as Params;

/// Largest number of support-polygon edges.
pub const MAX_EDGES: usize = 8;
/// Variables: d_omega, d_z_x, d_z_y, d_lambda, slack.
const N: usize = 5;
/// Constraints: polygon edges, lambda bounds (2), height bounds (2), slack >= 0.
const M: usize = MAX_EDGES + 5;

/// Gravity vector [m/s^2].
fn gravity() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -robot_model::pendulum::GRAVITY)
}

/// The reference of the 4D DCM.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// DCM [m].
    pub dcm: Vector3<f64>,
    /// omega [1/s].
    pub omega: f64,
    /// ZMP [m] (on the contact plane).
    pub zmp: Vector3<f64>,
    /// lambda [1/s^2].
    pub lambda: f64,
}

impl Reference {
    /// Standing still with the CoM at `com` above the ZMP `zmp`.
    pub fn standing(com: &Vector3<f64>, zmp: &Vector3<f64>) -> Self {
        let lambda = robot_model::pendulum::GRAVITY / (com.z - zmp.z).max(0.1);
        Self { dcm: *com, omega: lambda.sqrt(), zmp: *zmp, lambda }
    }
}

/// `A` (4x4) and `B` (4x4: d_z in 3D, d_lambda) of the linearized 4D DCM dynamics.
pub fn linearize(r: &Reference) -> (Matrix4<f64>, Matrix4<f64>) {
    let (w, l) = (r.omega, r.lambda);
    let e = r.dcm - r.zmp;
    let a_omega = -(e * l + gravity()) / (w * w);
    let mut a = Matrix4::zeros();
    let mut b = Matrix4::zeros();
    for i in 0..3 {
        a[(i, i)] = l / w;
        a[(i, 3)] = a_omega[i];
        b[(i, i)] = -l / w;
        b[(i, 3)] = e[i] / w;
    }
    a[(3, 3)] = 2.0 * w;
    b[(3, 3)] = -1.0;
    (a, b)
}

/// The right-hand side of the 4D DCM dynamics.
pub fn dynamics(xi: &Vector3<f64>, omega: f64, z: &Vector3<f64>, lambda: f64) -> (Vector3<f64>, f64) {
    ((xi - z) * (lambda / omega) + gravity() / omega, omega * omega - lambda)
}

/// The support polygon as half-planes `n . p <= d` (horizontal), at most [`MAX_EDGES`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Support {
    normals: [Vector2<f64>; MAX_EDGES],
    offsets: [f64; MAX_EDGES],
    count: usize,
    centre: Vector2<f64>,
}

impl Support {
    /// From counter-clockwise vertices (at least three, at most [`MAX_EDGES`]).
    pub fn from_vertices(vertices: &[Vector2<f64>]) -> Self {
        let n = vertices.len().min(MAX_EDGES);
        let mut s = Self {
            normals: [Vector2::zeros(); MAX_EDGES],
            offsets: [0.0; MAX_EDGES],
            count: n,
            centre: Vector2::zeros(),
        };
        for i in 0..n {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            let edge = b - a;
            let normal = Vector2::new(edge.y, -edge.x).normalize(); // outward for CCW
            s.normals[i] = normal;
            s.offsets[i] = normal.dot(&a);
            s.centre += a / n as f64;
        }
        s
    }

    /// An axis-aligned rectangle centred at `centre` with half-sizes `half`.
    pub fn rectangle(centre: Vector2<f64>, half: Vector2<f64>) -> Self {
        let v = [
            centre + Vector2::new(-half.x, -half.y),
            centre + Vector2::new(half.x, -half.y),
            centre + Vector2::new(half.x, half.y),
            centre + Vector2::new(-half.x, half.y),
        ];
        Self::from_vertices(&v)
    }

    /// Whether `p` lies inside (within `tol`).
    pub fn contains(&self, p: &Vector2<f64>, tol: f64) -> bool {
        (0..self.count).all(|i| self.normals[i].dot(p) <= self.offsets[i] + tol)
    }

    /// The closest point inside, by projection onto violated edges (exact for rectangles).
    pub fn clamp(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let mut q = *p;
        for _ in 0..4 {
            for i in 0..self.count {
                let excess = self.normals[i].dot(&q) - self.offsets[i];
                if excess > 0.0 {
                    q -= self.normals[i] * excess;
                }
            }
        }
        q
    }
}

/// Output of one pole-placement solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// ZMP [m].
    pub zmp: Vector3<f64>,
    /// lambda [1/s^2].
    pub lambda: f64,
    /// The chosen omega [1/s].
    pub omega: f64,
    /// The DCM for that omega [m].
    pub dcm: Vector3<f64>,
    /// Slack used on the DCM height bounds [m].
    pub slack: f64,
    /// Solver status and iterations.
    pub status: QpStatus,
    /// Active-set iterations.
    pub iterations: u32,
}

/// The pole-placement law with its solver's warm-start state.
#[derive(Debug, Clone, Default)]
pub struct PolePlacement {
    qp: DenseQp<N, M>,
}

impl PolePlacement {
    /// A fresh solver.
    pub fn new() -> Self {
        Self::default()
    }

    /// The QP for the measured CoM `com` and velocity `com_velocity`, and its feasible start.
    pub fn problem(
        params: &Params,
        r: &Reference,
        com: &Vector3<f64>,
        com_velocity: &Vector3<f64>,
        support: &Support,
    ) -> (QpProblem<N, M>, SVector<f64, N>) {
        let (a, b) = linearize(r);
        let (w, l) = (r.omega, r.lambda);
        let target = {
            let mut d = Matrix4::from_diagonal(&Vector4::new(l / w, l / w, l / w, 2.0 * w));
            d *= 1.0 - params.k;
            d
        };
        // dx = x0 + T v, v = (d_omega, d_z_x, d_z_y, d_lambda, s): d_xi = xi0 - xi_d - cdot/w^2 d_omega.
        let xi0 = com + com_velocity / w - r.dcm;
        let x0 = Vector4::new(xi0.x, xi0.y, xi0.z, 0.0);
        let mut t = SMatrix::<f64, 4, N>::zeros();
        for i in 0..3 {
            t[(i, 0)] = -com_velocity[i] / (w * w);
        }
        t[(3, 0)] = 1.0;
        // du = U v (the ZMP stays on the contact plane: no d_z_z).
        let mut u = SMatrix::<f64, 4, N>::zeros();
        u[(0, 1)] = 1.0;
        u[(1, 2)] = 1.0;
        u[(3, 3)] = 1.0;
        // Residual r = (A - target) dx + B du = J v + r0.
        let j = (a - target) * t + b * u;
        let r0 = (a - target) * x0;
        let mut h = j.transpose() * j;
        for i in 1..4 {
            h[(i, i)] += params.w_input;
        }
        h[(0, 0)] += params.w_input;
        h[(4, 4)] += params.w_slack;
        let h = h * 2.0;
        let g = j.transpose() * r0 * 2.0;
        let mut c = SMatrix::<f64, M, N>::zeros();
        let mut d = SVector::<f64, M>::zeros();
        // Support polygon: n . (z_d + d_z) <= offset.
        for i in 0..MAX_EDGES {
            if i < support.count {
                c[(i, 1)] = support.normals[i].x;
                c[(i, 2)] = support.normals[i].y;
                d[i] = support.offsets[i] - support.normals[i].dot(&Vector2::new(r.zmp.x, r.zmp.y));
            } else {
                d[i] = 1.0; // 0 <= 1: an inert row
            }
        }
        let (lmin, lmax) = (params.lambda_min_ratio * l, params.lambda_max_ratio * l);
        let k = MAX_EDGES;
        c[(k, 3)] = 1.0;
        d[k] = lmax - l;
        c[(k + 1, 3)] = -1.0;
        d[k + 1] = l - lmin;
        // Height: h_min - s <= xi_d,z + xi0_z + t_z d_omega <= h_max + s.
        let (hmin, hmax) = (r.dcm.z - params.dcm_height_margin, r.dcm.z + params.dcm_height_margin);
        let xi_z = r.dcm.z + xi0.z;
        c[(k + 2, 0)] = t[(2, 0)];
        c[(k + 2, 4)] = -1.0;
        d[k + 2] = hmax - xi_z;
        c[(k + 3, 0)] = -t[(2, 0)];
        c[(k + 3, 4)] = -1.0;
        d[k + 3] = xi_z - hmin;
        c[(k + 4, 4)] = -1.0;
        // Feasible start: the ZMP at the support centre, lambda clamped, omega unchanged, slack
        // covering the height bounds.
        let mut x0v = SVector::<f64, N>::zeros();
        x0v[1] = support.centre.x - r.zmp.x;
        x0v[2] = support.centre.y - r.zmp.y;
        x0v[3] = l.clamp(lmin, lmax) - l;
        x0v[4] = (xi_z - hmax).max(hmin - xi_z).max(0.0) + 1e-9;
        (QpProblem { h, g, c, d }, x0v)
    }

    /// One solve. Allocation-free.
    pub fn solve(
        &mut self,
        params: &Params,
        r: &Reference,
        com: &Vector3<f64>,
        com_velocity: &Vector3<f64>,
        support: &Support,
    ) -> Output {
        let (problem, start) = Self::problem(params, r, com, com_velocity, support);
        let result = self.qp.solve(&problem, &start);
        let v = result.x;
        let omega = (r.omega + v[0]).max(0.1 * r.omega);
        Output {
            zmp: Vector3::new(r.zmp.x + v[1], r.zmp.y + v[2], r.zmp.z),
            lambda: r.lambda + v[3],
            omega,
            dcm: com + com_velocity / omega,
            slack: v[4],
            status: result.status,
            iterations: result.iterations,
        }
    }
}

/// The 3D DCM "VRP" law on the VHIP (the baseline): the DCM error decays at `(k - 1) omega`
/// through the virtual repellent point `v = xi_d + k (xi - xi_d)` (standing reference),
/// `cdd = omega^2 (c - v)` with omega fixed at the reference, the contact force `m (cdd - g)` realised by the ZMP where the force's
/// line of action meets the contact plane and `lambda = f_z / (m (c_z - z_z))`. Returns `(z, lambda)`.
pub fn vrp_dcm_law(k: f64, r: &Reference, com: &Vector3<f64>, com_velocity: &Vector3<f64>) -> (Vector3<f64>, f64) {
    let w = r.omega;
    let xi = com + com_velocity / w;
    // The reference's VRP is its DCM when standing (xi_dot_d = 0); plus the feedback.
    let vrp = r.dcm + (xi - r.dcm) * k;
    let accel = (com - vrp) * (w * w);
    let force_over_m = accel - gravity();
    let height = (com.z - r.zmp.z).max(1e-3);
    let lambda = force_over_m.z / height;
    let z = if lambda > 1e-6 { com - force_over_m / lambda } else { *com - Vector3::new(0.0, 0.0, height) };
    (Vector3::new(z.x, z.y, r.zmp.z), lambda)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dense_qp::{clarabel_oracle, Lcg};

    fn standing() -> Reference {
        Reference::standing(&Vector3::new(0.0, 0.0, 0.8), &Vector3::zeros())
    }

    #[test]
    fn the_linearization_matches_finite_differences() {
        let mut rng = Lcg(7);
        for _ in 0..20 {
            let r = Reference {
                dcm: Vector3::new(0.05 * rng.next(), 0.05 * rng.next(), 0.8 + 0.1 * rng.next()),
                omega: 3.5 + 0.3 * rng.next(),
                zmp: Vector3::new(0.05 * rng.next(), 0.05 * rng.next(), 0.0),
                lambda: 12.0 + 2.0 * rng.next(),
            };
            let (a, b) = linearize(&r);
            let f = |x: &Vector4<f64>, u: &Vector4<f64>| {
                let (xi_dot, w_dot) = dynamics(&x.xyz(), x[3], &u.xyz(), u[3]);
                Vector4::new(xi_dot.x, xi_dot.y, xi_dot.z, w_dot)
            };
            let x = Vector4::new(r.dcm.x, r.dcm.y, r.dcm.z, r.omega);
            let u = Vector4::new(r.zmp.x, r.zmp.y, r.zmp.z, r.lambda);
            let h = 1e-6;
            for j in 0..4 {
                let e = Vector4::ith(j, h);
                let da = (f(&(x + e), &u) - f(&(x - e), &u)) / (2.0 * h);
                let db = (f(&x, &(u + e)) - f(&x, &(u - e))) / (2.0 * h);
                assert!((da - a.column(j)).norm() < 1e-6, "A column {j}: {da:?} vs {:?}", a.column(j));
                assert!((db - b.column(j)).norm() < 1e-6, "B column {j}");
            }
        }
    }

    #[test]
    fn without_active_constraints_the_closed_loop_has_the_placed_poles() {
        let params = Params::hrp4_defaults();
        let r = standing();
        let support = Support::rectangle(Vector2::zeros(), Vector2::new(0.2, 0.2));
        let (a, b) = linearize(&r);
        let mut pp = PolePlacement::new();
        let mut rng = Lcg(3);
        for _ in 0..20 {
            let com = Vector3::new(0.005 * rng.next(), 0.005 * rng.next(), 0.8 + 0.005 * rng.next());
            let cd = Vector3::new(0.01 * rng.next(), 0.01 * rng.next(), 0.01 * rng.next());
            let out = pp.solve(&params, &r, &com, &cd, &support);
            assert_eq!(out.status, QpStatus::Optimal);
            assert!(out.slack < 1e-9);
            // The linearized error dynamics with the chosen omega and inputs.
            let d_omega = out.omega - r.omega;
            let d_xi = (com + cd / r.omega - r.dcm) - cd / (r.omega * r.omega) * d_omega;
            let dx = Vector4::new(d_xi.x, d_xi.y, d_xi.z, d_omega);
            let du = Vector4::new(out.zmp.x - r.zmp.x, out.zmp.y - r.zmp.y, 0.0, out.lambda - r.lambda);
            let rate = a * dx + b * du;
            let w = r.omega;
            let target = Vector4::new(w, w, w, 2.0 * w).component_mul(&dx) * (1.0 - params.k);
            assert!((rate - target).norm() < 1e-6 * (1.0 + target.norm()), "{rate:?} vs {target:?}");
        }
    }

    #[test]
    fn the_zmp_and_lambda_bounds_hold_and_a_far_dcm_is_caught_by_raising_omega() {
        let params = Params::hrp4_defaults();
        let r = standing();
        let support = Support::rectangle(Vector2::zeros(), Vector2::new(0.1, 0.05));
        let mut pp = PolePlacement::new();
        // A lateral CoM velocity whose 3D capture point (0.18 / 3.5 = 5.1 cm) lies beyond the
        // 5 cm edge: the 4D DCM with a larger omega brings xi inside.
        let com = Vector3::new(0.0, 0.0, 0.8);
        let cd = Vector3::new(0.0, 0.18, 0.0);
        let out = pp.solve(&params, &r, &com, &cd, &support);
        assert_eq!(out.status, QpStatus::Optimal);
        assert!(support.contains(&out.zmp.xy(), 1e-9), "{:?}", out.zmp);
        let (lmin, lmax) = (params.lambda_min_ratio * r.lambda, params.lambda_max_ratio * r.lambda);
        assert!(out.lambda >= lmin - 1e-9 && out.lambda <= lmax + 1e-9);
        assert!(out.omega > r.omega, "omega raised: {} vs {}", out.omega, r.omega);
        assert!(out.dcm.y < 0.18 / r.omega, "the 4D DCM {} is nearer than the 3D one", out.dcm.y);
    }

    #[test]
    fn the_pole_placement_qp_matches_clarabel_on_1000_random_situations() {
        let params = Params::hrp4_defaults();
        let mut rng = Lcg(2025);
        let mut pp = PolePlacement::new();
        for case in 0..1000 {
            let h = 0.8 + 0.1 * rng.next();
            let r = Reference::standing(&Vector3::new(0.02 * rng.next(), 0.02 * rng.next(), h), &Vector3::zeros());
            let com = r.dcm + Vector3::new(0.05 * rng.next(), 0.05 * rng.next(), 0.05 * rng.next());
            let cd = Vector3::new(0.3 * rng.next(), 0.3 * rng.next(), 0.2 * rng.next());
            let support = Support::rectangle(
                Vector2::new(0.02 * rng.next(), 0.02 * rng.next()),
                Vector2::new(0.08 + 0.04 * rng.next(), 0.04 + 0.1 * (rng.next() + 1.0)),
            );
            let (problem, start) = PolePlacement::problem(&params, &r, &com, &cd, &support);
            assert!(problem.violation(&start) <= 1e-9, "case {case}: the start is feasible");
            let out = pp.solve(&params, &r, &com, &cd, &support);
            assert_eq!(out.status, QpStatus::Optimal, "case {case}");
            let x = SVector::<f64, N>::from_column_slice(&[
                out.omega - r.omega,
                out.zmp.x - r.zmp.x,
                out.zmp.y - r.zmp.y,
                out.lambda - r.lambda,
                out.slack,
            ]);
            assert!(problem.violation(&x) <= 1e-8, "case {case}: violation {}", problem.violation(&x));
            let xc = clarabel_oracle(&problem, 1.0);
            let (fa, fc) = (problem.objective(&x), problem.objective(&xc));
            // Objectives up to the constant |r0|^2, added back so the difference is relative to
            // the cost itself.
            let rel = (fa - fc).abs() / (fc.abs().max(1e-3));
            assert!(rel <= 1e-6 || (fa - fc).abs() <= 1e-10, "case {case}: {fa} vs Clarabel {fc} (rel {rel:e})");
        }
    }

    #[test]
    fn the_vrp_law_holds_a_standing_pendulum_and_pushes_the_dcm_back() {
        let r = standing();
        let (z, lambda) = vrp_dcm_law(2.4, &r, &r.dcm, &Vector3::zeros());
        assert!(z.norm() < 1e-12 && (lambda - r.lambda).abs() < 1e-9);
        let (z, _) = vrp_dcm_law(2.4, &r, &r.dcm, &Vector3::new(0.0, 0.1, 0.0));
        // xi_y = 0.1/omega; the ZMP goes beyond it by (k - 1) xi: xi_dot = (1 - k) omega xi.
        let xi = 0.1 / r.omega;
        assert!((z.y - 2.4 * xi).abs() < 1e-9, "{} vs {}", z.y, 2.4 * xi);
    }
}
