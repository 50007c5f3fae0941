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
//! minimise  |W (A dx + B du - P dx)|^2 + w_s s^2 + w_u |v|^2,   P = (1 - k) diag(lambda_d/omega_d I3, omega_d)
//! s.t.      z_d + d_z in the support polygon,   lambda_min <= lambda_d + d_lambda <= lambda_max,
//!           sqrt(lambda_min) <= omega_d + d_omega <= sqrt(lambda_max),
//!           h_min - s <= xi_z + T (A dx + B du)_z <= h_max + s,   s >= 0
//! ```
//!
//! over `v = (d_omega, d_z_x, d_z_y, d_lambda, s)` (the ZMP stays on the contact plane). `W`
//! expresses each residual row in its state's unit (the DCM rows divided by `lambda_d/omega_d`,
//! metres; the omega row by `omega_d`, 1/s) and weighs it (`w_dcm`, `w_omega`): the vertical DCM
//! row is light, so that when the ZMP saturates the law gives up vertical DCM tracking for lateral
//! capture and raises lambda (the height strategy). The height bound acts on the DCM height
//! predicted `T` ahead (`dcm_height_lookahead`), which through the rate contains `d_lambda` and so
//! limits how hard lambda may rise. Without active constraints the residual vanishes whatever the
//! weights, and the closed loop has the poles `(1 - k) lambda_d / omega_d` (three times) and
//! `(1 - k) omega_d`, convergent for `k > 1`. Derivation: docs/stabilizers.md. Solved by
//! [`crate::dense_qp`] (allocation-free), cross-checked against Clarabel in the tests. The
//! desired contact force is `f = m lambda (c - z)`.
//!
//! References: S. Caron, "Biped stabilization by linear feedback of the variable-height inverted
//! pendulum model", ICRA 2020; J. Englsberger et al., T-RO 2015, for the 3D DCM and its virtual
//! repellent point (VRP). The law as built: docs/stabilizers.md.

use nalgebra::{Matrix4, SMatrix, SVector, Vector2, Vector3, Vector4};

use crate::dense_qp::{DenseQp, QpProblem, QpStatus};

pub use robot_model::stabilizer::VhipParams as Params;

/// Largest number of support-polygon edges.
pub const MAX_EDGES: usize = 8;
/// Variables: d_omega, d_z_x, d_z_y, d_lambda, slack.
const N: usize = 5;
/// Constraints: polygon edges, lambda bounds (2), omega bounds (2), height bounds (2), slack >= 0.
const M: usize = MAX_EDGES + 7;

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

/// The closed-loop rates the law places, `(1 - k)` times `(lambda/omega, lambda/omega,
/// lambda/omega, omega)` of the reference: the DCM rows at `(1 - k)` times their open-loop
/// divergence, omega at `(1 - k) omega` (the seminar's choice, not `(1 - k) 2 omega`).
pub fn placed_poles(k: f64, r: &Reference) -> Vector4<f64> {
    let dcm = r.lambda / r.omega;
    Vector4::new(dcm, dcm, dcm, r.omega) * (1.0 - k)
}

/// The linearized error state `dx = (d_xi, d_omega)` and input `du = (d_z, d_lambda)` (4D, `d_z_z`
/// zero) of a solution `out` for the measured CoM `com` and velocity `com_velocity`: what the
/// closed loop's rate `A dx + B du` is evaluated on.
pub fn error_state(
    r: &Reference,
    com: &Vector3<f64>,
    com_velocity: &Vector3<f64>,
    out: &Output,
) -> (Vector4<f64>, Vector4<f64>) {
    let w = r.omega;
    let d_omega = out.omega - w;
    let d_xi = (com + com_velocity / w - r.dcm) - com_velocity / (w * w) * d_omega;
    let dx = Vector4::new(d_xi.x, d_xi.y, d_xi.z, d_omega);
    let du = Vector4::new(out.zmp.x - r.zmp.x, out.zmp.y - r.zmp.y, 0.0, out.lambda - r.lambda);
    (dx, du)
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
        let target = Matrix4::from_diagonal(&placed_poles(params.k, r));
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
        // The linearized rate of the 4D DCM, rate = R v + rate0, and the pole-placement
        // residual, rate - target dx = J v + r0.
        let rate_v = a * t + b * u;
        let rate0 = a * x0;
        let mut j = rate_v - target * t;
        let mut r0 = rate0 - target * x0;
        // Each residual row in the unit of its state (metres for the DCM rows, 1/s for omega):
        // divided by the open-loop rate of that state, then weighted.
        let scale = Vector4::new(
            params.w_dcm[0].sqrt() * w / l,
            params.w_dcm[1].sqrt() * w / l,
            params.w_dcm[2].sqrt() * w / l,
            params.w_omega.sqrt() / w,
        );
        for i in 0..4 {
            j.row_mut(i).scale_mut(scale[i]);
            r0[i] *= scale[i];
        }
        let mut h = j.transpose() * j;
        for i in 0..4 {
            h[(i, i)] += params.w_input;
        }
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
        // omega within the square roots of the lambda bounds (omega^2 = lambda at rest).
        c[(k + 2, 0)] = 1.0;
        d[k + 2] = lmax.sqrt() - w;
        c[(k + 3, 0)] = -1.0;
        d[k + 3] = w - lmin.sqrt();
        // The DCM height predicted `lookahead` ahead, xi_z + lookahead * rate_z = p0 + P v:
        // h_min - s <= p0 + P v <= h_max + s. Through the rate it contains d_lambda.
        let lookahead = params.dcm_height_lookahead;
        let p_v = t.row(2) + rate_v.row(2) * lookahead;
        let p0 = r.dcm.z + xi0.z + rate0[2] * lookahead;
        let (hmin, hmax) = (r.dcm.z + params.dcm_height_range[0], r.dcm.z + params.dcm_height_range[1]);
        for i in 0..N {
            c[(k + 4, i)] = p_v[i];
            c[(k + 5, i)] = -p_v[i];
        }
        c[(k + 4, 4)] = -1.0;
        d[k + 4] = hmax - p0;
        c[(k + 5, 4)] = -1.0;
        d[k + 5] = p0 - hmin;
        c[(k + 6, 4)] = -1.0;
        // Feasible start: the ZMP at the support centre, lambda clamped, omega unchanged, slack
        // covering the height bounds.
        let mut x0v = SVector::<f64, N>::zeros();
        x0v[1] = support.centre.x - r.zmp.x;
        x0v[2] = support.centre.y - r.zmp.y;
        x0v[3] = l.clamp(lmin, lmax) - l;
        let predicted = p0 + (p_v * x0v)[0];
        x0v[4] = (predicted - hmax).max(hmin - predicted).max(0.0) + 1e-9;
        (QpProblem { h, g, c, d }, x0v)
    }

    /// The DCM height predicted [`Params::dcm_height_lookahead`] ahead by the linearized
    /// dynamics for the solution `v` of [`Self::problem`] (what its height rows bound).
    pub fn predicted_dcm_height(
        params: &Params,
        r: &Reference,
        com: &Vector3<f64>,
        com_velocity: &Vector3<f64>,
        out: &Output,
    ) -> f64 {
        let (a, b) = linearize(r);
        let (dx, du) = error_state(r, com, com_velocity, out);
        r.dcm.z + dx.z + params.dcm_height_lookahead * (a * dx + b * du)[2]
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

/// The CoM height a position-controlled robot is commanded to realise the law's vertical
/// acceleration `lambda (c - z)_z - g`: the difference from the reference's vertical acceleration,
/// integrated twice into an offset of the CoM height target, kept within `range` (the offset's
/// rate zeroed at a bound).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HeightTarget {
    /// Offset of the CoM height target from the reference [m].
    pub offset: f64,
    /// Its rate [m/s].
    pub rate: f64,
}

impl HeightTarget {
    /// One step of `dt` with the law's vertical CoM acceleration `acceleration` and the
    /// reference's `reference_acceleration` [m/s^2].
    pub fn update(&mut self, acceleration: f64, reference_acceleration: f64, range: [f64; 2], dt: f64) {
        self.rate += (acceleration - reference_acceleration) * dt;
        self.offset += self.rate * dt;
        if self.offset < range[0] || self.offset > range[1] {
            self.offset = self.offset.clamp(range[0], range[1]);
            self.rate = 0.0;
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

/// The 4D DCM law of the VHIP as the stabilizer's balance law (`stabilizer = "vhip"`): the
/// pole placement, and its height strategy's CoM height offset.
#[derive(Debug, Clone, Default)]
pub struct VhipLaw {
    pole_placement: PolePlacement,
    height: HeightTarget,
}

impl crate::dcm_stabilizer::BalanceLaw for VhipLaw {
    fn update(
        &mut self,
        params: &crate::dcm_stabilizer::Params,
        input: &crate::dcm_stabilizer::LawInput<'_>,
    ) -> crate::dcm_feedback::Output {
        let estimate = input.estimate;
        let omega = input.omega;
        // In the air, the hull of both soles (where they will land).
        let hull = estimate
            .support
            .unwrap_or_else(|| crate::support_area::from_soles(&estimate.feet, [true; 2]).expect("two soles"));
        let support = Support::from_vertices(hull.vertices());
        // The 4D DCM of the reference: its vertical DCM from the CoM's vertical velocity, its
        // lambda the pattern's (the VHIP generator's differs from omega^2 on stairs).
        let (com_velocity_ref, lambda) =
            input.sample.map_or((Vector3::zeros(), omega * omega), |s| (Vector3::from(s.com_velocity), s.lambda));
        let dcm_ref = input.dcm_ref;
        let dcm = Vector3::new(dcm_ref.x, dcm_ref.y, input.com_ref.z + com_velocity_ref.z / omega);
        let reference = Reference { dcm, omega, zmp: input.zmp_ref, lambda };
        let out = self.pole_placement.solve(&params.vhip, &reference, &estimate.com, &estimate.com_velocity, &support);
        let force = (estimate.com - out.zmp) * (input.mass * out.lambda);
        if params.vhip.height_strategy {
            let range = params.vhip.dcm_height_range;
            let g = robot_model::pendulum::GRAVITY;
            self.height.update(force.z / input.mass - g, input.com_acceleration.z, range, input.dt);
        }
        let error = out.dcm - dcm_ref;
        crate::dcm_feedback::Output {
            zmp: out.zmp,
            force,
            dcm_error: Vector2::new(error.x, error.y),
            dcm_average_error: Vector2::zeros(),
        }
    }

    fn height_offset(&self) -> f64 {
        self.height.offset
    }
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
        // Whatever the row weights: the robot's (alike) and the height strategy's (vertical light).
        let defaults = Params::hrp4_defaults();
        for params in [defaults, Params { w_dcm: [1.0, 1.0, 1e-3], ..defaults }] {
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
                let (dx, du) = error_state(&r, &com, &cd, &out);
                let rate = a * dx + b * du;
                let target = placed_poles(params.k, &r).component_mul(&dx);
                assert!((rate - target).norm() < 1e-6 * (1.0 + target.norm()), "{rate:?} vs {target:?}");
            }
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
    fn the_predicted_height_rows_match_finite_differences_of_the_pendulum_dynamics() {
        // The rows bound xi_z + T xi_dot_z. Computed here from the definition xi = c + cdot / omega
        // and the nonlinear rate `dynamics`, differentiated numerically in each variable: the
        // rows' coefficients are that derivative (the linearization's), d_lambda's included.
        let params = Params { w_dcm: [1.0, 1.0, 1e-3], ..Params::hrp4_defaults() };
        let (k, t) = (MAX_EDGES, params.dcm_height_lookahead);
        let mut rng = Lcg(11);
        for case in 0..20 {
            let r = Reference::standing(&Vector3::new(0.01 * rng.next(), 0.01 * rng.next(), 0.8), &Vector3::zeros());
            let com = r.dcm + Vector3::new(1e-4 * rng.next(), 1e-4 * rng.next(), 1e-4 * rng.next());
            let cd = Vector3::new(0.2 * rng.next(), 0.2 * rng.next(), 0.05 * rng.next());
            let support = Support::rectangle(Vector2::zeros(), Vector2::new(0.1, 0.05));
            let (problem, _) = PolePlacement::problem(&params, &r, &com, &cd, &support);
            let predicted = |v: &SVector<f64, N>| {
                let omega = r.omega + v[0];
                let xi = com + cd / omega;
                let z = r.zmp + Vector3::new(v[1], v[2], 0.0);
                xi.z + t * dynamics(&xi, omega, &z, r.lambda + v[3]).0.z
            };
            let h = 1e-6;
            for i in 0..4 {
                let e = SVector::<f64, N>::ith(i, h);
                let fd = (predicted(&e) - predicted(&-e)) / (2.0 * h);
                let (upper, lower) = (problem.c[(k + 4, i)], problem.c[(k + 5, i)]);
                assert!((upper - fd).abs() < 1e-3 * (1.0 + fd.abs()), "case {case}, variable {i}: {upper} vs {fd}");
                assert_eq!(lower, -upper, "case {case}: the lower bound is the same row negated");
            }
            // The lambda column: the look-ahead makes it T (xi_z - z_z) / omega, not zero.
            assert!(problem.c[(k + 4, 3)] > 0.5 * t * 0.8 / r.omega, "case {case}: {}", problem.c[(k + 4, 3)]);
            // The bounds: h_max - p0 and p0 - h_min, with p0 the prediction at v = 0.
            let p0 = predicted(&SVector::zeros());
            let hmax = r.dcm.z + params.dcm_height_range[1];
            assert!(
                (problem.d[k + 4] - (hmax - p0)).abs() < 1e-6,
                "case {case}: {} vs {}",
                problem.d[k + 4],
                hmax - p0
            );
        }
    }

    #[test]
    fn a_saturated_zmp_raises_lambda_within_the_predicted_height_bound() {
        // A lateral push whose capture point is beyond the edge: the ZMP saturates and the light
        // vertical row lets the law raise lambda (the height strategy), as far as the predicted
        // DCM height allows. With the vertical row weighted like the others, lambda hardly moves.
        // The height range of a pendulum's legs (the public VHIP example's [0.5, 1.0] m).
        let params = Params { dcm_height_range: [-0.3, 0.2], w_dcm: [1.0, 1.0, 1e-3], ..Params::hrp4_defaults() };
        let r = standing();
        let support = Support::rectangle(Vector2::zeros(), Vector2::new(0.1, 0.05));
        let (com, cd) = (Vector3::new(0.0, 0.0, 0.8), Vector3::new(0.0, 0.18, 0.0));
        let out = PolePlacement::new().solve(&params, &r, &com, &cd, &support);
        assert_eq!(out.status, QpStatus::Optimal);
        assert!((out.zmp.y - 0.05).abs() < 1e-9, "the ZMP on the edge: {}", out.zmp.y);
        assert!(out.lambda > 1.5 * r.lambda, "lambda {} vs reference {}", out.lambda, r.lambda);
        let predicted = PolePlacement::predicted_dcm_height(&params, &r, &com, &cd, &out);
        assert!(predicted <= r.dcm.z + params.dcm_height_range[1] + out.slack + 1e-9, "{predicted}");
        let omega_max = (params.lambda_max_ratio * r.lambda).sqrt();
        assert!(out.omega <= omega_max + 1e-9, "omega {} within sqrt(lambda_max) {omega_max}", out.omega);
        let uniform = Params { w_dcm: [1.0; 3], ..params };
        let flat = PolePlacement::new().solve(&uniform, &r, &com, &cd, &support);
        assert!(flat.lambda < 1.1 * r.lambda, "uniform weights: lambda {}", flat.lambda);
        // Rising already, the DCM near its upper bound: the look-ahead sees what lambda would
        // add to the height and holds it back; without it, lambda saturates.
        let cd = Vector3::new(0.0, 0.18, 0.6);
        let (ahead, blind) = (params, Params { dcm_height_lookahead: 0.0, ..params });
        let ahead = PolePlacement::new().solve(&ahead, &r, &com, &cd, &support);
        let blind = PolePlacement::new().solve(&blind, &r, &com, &cd, &support);
        assert!(blind.lambda > ahead.lambda + 1.0, "no look-ahead: lambda {} vs {}", blind.lambda, ahead.lambda);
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
    fn the_height_target_integrates_the_acceleration_twice_and_stops_at_its_bounds() {
        // 2 m/s^2 above the reference's for 0.1 s: offset a t^2 / 2 = 1 cm (semi-implicit Euler
        // at 1 ms: a t (t + dt) / 2), rate a t = 0.2 m/s; then held at the 5 cm bound, at rest.
        let mut h = HeightTarget::default();
        let dt = 1e-3;
        for _ in 0..100 {
            h.update(3.0, 1.0, [-0.05, 0.05], dt);
        }
        assert!((h.offset - 2.0 * 0.1 * (0.1 + dt) / 2.0).abs() < 1e-12, "{}", h.offset);
        assert!((h.rate - 0.2).abs() < 1e-12, "{}", h.rate);
        for _ in 0..1000 {
            h.update(3.0, 1.0, [-0.05, 0.05], dt);
        }
        assert_eq!((h.offset, h.rate), (0.05, 0.0));
        // The reference's own acceleration is not added twice: equal accelerations hold it.
        let mut h = HeightTarget::default();
        h.update(-9.0, -9.0, [-0.05, 0.05], dt);
        assert_eq!((h.offset, h.rate), (0.0, 0.0));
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
