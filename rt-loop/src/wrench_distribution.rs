//! Wrench distribution (docs/design.md §5 step 5): split the desired net contact wrench between the feet.
//!
//! Double support, a QP over the two 6D foot wrenches `x = [f_L, tau_L, f_R, tau_R]` (world
//! frame, at the sole centres):
//!
//! ```text
//! minimise  w_net |A x - w_d|^2 + w_ankle (|tau_L|^2 + |tau_R|^2)
//!           + w_ratio ((1 - lfr) f_Lz - lfr f_Rz)^2 + w_force (|f_L|^2 + |f_R|^2)
//! s.t.      each foot in its contact wrench cone, f_z >= f_min
//! ```
//!
//! where `A x` is the net wrench about the world origin. The small `w_force` term removes the one
//! direction the others leave free (equal and opposite forces along the line between the feet),
//! so that the Hessian is positive definite. The contact wrench cone of a foot, in its sole frame:
//! friction pyramid `|f_x|, |f_y| <= mu f_z`, centre of pressure in the sole rectangle, yaw torque
//! `|tau_z| <= mu min(half length, half width) f_z` (a conservative bound), and `f_z >= f_min`.
//!
//! Single support: the desired wrench is saturated to the support foot's cone (the closest wrench
//! in the weighted least-squares sense).
//!
//! Solved by [`crate::dense_qp`], allocation-free, warm-started from the previous working set.
//! Reference: S. Caron, Q.-C. Pham, Y. Nakamura, "Stability of surface contacts for humanoid
//! robots: closed-form formulae of the contact wrench cone for rectangular support areas",
//! ICRA 2015; the HRP-4 stair-climbing stabilizer (weights 1e4, 100, 1).

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Vector3};

use crate::dense_qp::{DenseQp, QpProblem, QpStatus};

pub use robot_model::stabilizer::DistributionParams as Params;

/// A foot in contact: its sole frame and its sole rectangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Foot {
    /// Pose of the sole frame in the world (z along the sole normal).
    pub pose: Isometry3<f64>,
    /// Extent of the sole along its x axis `[min, max]` [m].
    pub x: [f64; 2],
    /// Extent of the sole along its y axis `[min, max]` [m].
    pub y: [f64; 2],
}

/// A wrench in the world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WorldWrench {
    /// Force [N].
    pub force: Vector3<f64>,
    /// Moment [N m] about the point stated by the user (the world origin for desired wrenches,
    /// the sole centre for foot wrenches).
    pub moment: Vector3<f64>,
}

impl WorldWrench {
    /// `[force, moment]` as one 6-vector.
    pub fn as_vector(&self) -> SVector<f64, 6> {
        SVector::<f64, 6>::new(self.force.x, self.force.y, self.force.z, self.moment.x, self.moment.y, self.moment.z)
    }
}

/// Result of a distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distribution {
    /// Wrench of each foot, world frame, about its sole centre, `[LEFT, RIGHT]`; zero for a foot
    /// not in contact.
    pub feet: [WorldWrench; 2],
    /// Solver status.
    pub status: QpStatus,
    /// Active-set iterations.
    pub iterations: u32,
}

/// Constraint rows per foot.
pub const ROWS_PER_FOOT: usize = 11;

fn skew(p: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -p.z, p.y, p.z, 0.0, -p.x, -p.y, p.x, 0.0)
}

/// Writes the 11 cone rows of `foot` acting on a 6-vector block at column `col`.
fn cone_rows<const M: usize, const N: usize>(
    params: &Params,
    foot: &Foot,
    c: &mut SMatrix<f64, M, N>,
    d: &mut SVector<f64, M>,
    row: usize,
    col: usize,
) {
    let mu = params.friction;
    let [x0, x1] = foot.x;
    let [y0, y1] = foot.y;
    let mu_z = mu * ((x1 - x0).min(y1 - y0) / 2.0);
    // Coefficients on (f_s, tau_s), the wrench in the sole frame.
    let rows: [([f64; 3], [f64; 3], f64); ROWS_PER_FOOT] = [
        ([0.0, 0.0, -1.0], [0.0; 3], -params.min_normal_force),
        ([1.0, 0.0, -mu], [0.0; 3], 0.0),
        ([-1.0, 0.0, -mu], [0.0; 3], 0.0),
        ([0.0, 1.0, -mu], [0.0; 3], 0.0),
        ([0.0, -1.0, -mu], [0.0; 3], 0.0),
        ([0.0, 0.0, -x1], [0.0, -1.0, 0.0], 0.0),
        ([0.0, 0.0, x0], [0.0, 1.0, 0.0], 0.0),
        ([0.0, 0.0, -y1], [1.0, 0.0, 0.0], 0.0),
        ([0.0, 0.0, y0], [-1.0, 0.0, 0.0], 0.0),
        ([0.0, 0.0, -mu_z], [0.0, 0.0, 1.0], 0.0),
        ([0.0, 0.0, -mu_z], [0.0, 0.0, -1.0], 0.0),
    ];
    // f_s = R' f, so a row a' f_s = (R a)' f.
    let r = foot.pose.rotation.to_rotation_matrix().into_inner();
    for (k, (rf, rt, bound)) in rows.iter().enumerate() {
        let wf = r * Vector3::from(*rf);
        let wt = r * Vector3::from(*rt);
        for j in 0..3 {
            c[(row + k, col + j)] = wf[j];
            c[(row + k, col + 3 + j)] = wt[j];
        }
        d[row + k] = *bound;
    }
}

/// The double-support QP (exposed for tests against an independent solver).
pub fn double_support_qp(
    params: &Params,
    desired: &WorldWrench,
    feet: &[Foot; 2],
    left_foot_ratio: f64,
) -> QpProblem<12, 22> {
    let mut a = SMatrix::<f64, 6, 12>::zeros();
    for (f, foot) in feet.iter().enumerate() {
        let col = 6 * f;
        let p = foot.pose.translation.vector;
        a.fixed_view_mut::<3, 3>(0, col).copy_from(&Matrix3::identity());
        a.fixed_view_mut::<3, 3>(3, col).copy_from(&skew(&p));
        a.fixed_view_mut::<3, 3>(3, col + 3).copy_from(&Matrix3::identity());
    }
    let w = desired.as_vector();
    let mut h = a.transpose() * a * params.w_net;
    let mut ratio = SVector::<f64, 12>::zeros();
    ratio[2] = 1.0 - left_foot_ratio;
    ratio[8] = -left_foot_ratio;
    h += ratio * ratio.transpose() * params.w_ratio;
    for f in 0..2 {
        for j in 0..3 {
            h[(6 * f + j, 6 * f + j)] += params.w_force;
            h[(6 * f + 3 + j, 6 * f + 3 + j)] += params.w_ankle;
        }
    }
    let h = h * 2.0;
    let g = -(a.transpose() * w) * (2.0 * params.w_net);
    let mut c = SMatrix::<f64, 22, 12>::zeros();
    let mut d = SVector::<f64, 22>::zeros();
    for (f, foot) in feet.iter().enumerate() {
        cone_rows(params, foot, &mut c, &mut d, ROWS_PER_FOOT * f, 6 * f);
    }
    QpProblem { h, g, c, d }
}

/// A point inside every cone: each foot pushing along its normal with `fz`, no torque.
fn feasible_start<const N: usize>(feet: &[&Foot], fz: f64) -> SVector<f64, N> {
    let mut x = SVector::<f64, N>::zeros();
    for (f, foot) in feet.iter().enumerate() {
        let n = foot.pose.rotation * Vector3::z() * fz;
        for j in 0..3 {
            x[6 * f + j] = n[j];
        }
    }
    x
}

/// The distribution, with the solver's warm-start state.
#[derive(Debug, Clone, Default)]
pub struct WrenchDistribution {
    double: DenseQp<12, 22>,
    single: DenseQp<6, 11>,
}

impl WrenchDistribution {
    /// A distribution with cold solvers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Double support. Allocation-free.
    pub fn double_support(
        &mut self,
        params: &Params,
        desired: &WorldWrench,
        feet: &[Foot; 2],
        left_foot_ratio: f64,
    ) -> Distribution {
        debug_assert!((0.0..=1.0).contains(&left_foot_ratio));
        let problem = double_support_qp(params, desired, feet, left_foot_ratio);
        let fz = (desired.force.z / 2.0).max(params.min_normal_force);
        let x0 = feasible_start::<12>(&[&feet[0], &feet[1]], fz);
        let r = self.double.solve(&problem, &x0);
        let wrench = |k: usize| WorldWrench {
            force: Vector3::new(r.x[k], r.x[k + 1], r.x[k + 2]),
            moment: Vector3::new(r.x[k + 3], r.x[k + 4], r.x[k + 5]),
        };
        Distribution { feet: [wrench(0), wrench(6)], status: r.status, iterations: r.iterations }
    }

    /// Single support on foot `support` (0 left, 1 right): the desired wrench saturated to its
    /// cone. Allocation-free.
    pub fn single_support(
        &mut self,
        params: &Params,
        desired: &WorldWrench,
        foot: &Foot,
        support: usize,
    ) -> Distribution {
        let p = foot.pose.translation.vector;
        let mut a = SMatrix::<f64, 6, 6>::identity();
        a.fixed_view_mut::<3, 3>(3, 0).copy_from(&skew(&p));
        let w = desired.as_vector();
        // A is invertible (unit determinant), so the Hessian is positive definite as it is.
        let h = a.transpose() * a * (2.0 * params.w_net);
        let g = -(a.transpose() * w) * (2.0 * params.w_net);
        let mut c = SMatrix::<f64, 11, 6>::zeros();
        let mut d = SVector::<f64, 11>::zeros();
        cone_rows(params, foot, &mut c, &mut d, 0, 0);
        let x0 = feasible_start::<6>(&[foot], desired.force.z.max(params.min_normal_force));
        let r = self.single.solve(&QpProblem { h, g, c, d }, &x0);
        let mut feet = [WorldWrench::default(); 2];
        feet[support] =
            WorldWrench { force: Vector3::new(r.x[0], r.x[1], r.x[2]), moment: Vector3::new(r.x[3], r.x[4], r.x[5]) };
        Distribution { feet, status: r.status, iterations: r.iterations }
    }
}

/// Net wrench about the world origin of foot wrenches given about their sole centres.
pub fn net_wrench(distribution: &Distribution, feet: &[Foot; 2]) -> WorldWrench {
    let mut net = WorldWrench::default();
    for (w, foot) in distribution.feet.iter().zip(feet) {
        net.force += w.force;
        net.moment += w.moment + foot.pose.translation.vector.cross(&w.force);
    }
    net
}

/// ZMP on the plane `z = height` of a net wrench about the world origin [m].
pub fn zmp_of(net: &WorldWrench, height: f64) -> Vector3<f64> {
    let f = net.force;
    let m = net.moment;
    Vector3::new((height * f.x - m.y) / f.z, (m.x + height * f.y) / f.z, height)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dense_qp::clarabel_oracle;
    use nalgebra::{Translation3, UnitQuaternion};

    fn foot(x: f64, y: f64, yaw: f64, left: bool) -> Foot {
        Foot {
            pose: Isometry3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)),
            x: [-0.08, 0.08],
            y: if left { [-0.028, 0.048] } else { [-0.048, 0.028] },
        }
    }

    fn stance() -> [Foot; 2] {
        [foot(0.0, 0.09, 0.0, true), foot(0.0, -0.09, 0.0, false)]
    }

    /// The wrench of weight `m g` with its ZMP at `zmp` (on the ground).
    fn desired_at(zmp: Vector3<f64>, weight: f64) -> WorldWrench {
        let force = Vector3::new(0.0, 0.0, weight);
        WorldWrench { force, moment: zmp.cross(&force) }
    }

    fn as_vector(dist: &Distribution) -> SVector<f64, 12> {
        let mut x = SVector::<f64, 12>::zeros();
        for f in 0..2 {
            for j in 0..3 {
                x[6 * f + j] = dist.feet[f].force[j];
                x[6 * f + 3 + j] = dist.feet[f].moment[j];
            }
        }
        x
    }

    #[test]
    fn a_zmp_inside_the_support_is_reproduced_with_a_small_residual() {
        let feet = stance();
        let params = Params::hrp4_defaults();
        let desired = desired_at(Vector3::new(0.01, 0.03, 0.0), 420.0);
        let dist = WrenchDistribution::new().double_support(&params, &desired, &feet, 0.5);
        assert_eq!(dist.status, QpStatus::Optimal);
        let net = net_wrench(&dist, &feet);
        assert!((net.force - desired.force).norm() < 1e-3, "force {:?}", net.force);
        let zmp = zmp_of(&net, 0.0);
        // The ankle-torque regularisation (100 against 1e4) costs well under a millimetre.
        assert!((zmp.x - 0.01).abs() < 1e-3 && (zmp.y - 0.03).abs() < 1e-3, "zmp {zmp:?}");
        // More weight on the left foot, which is nearer to the ZMP.
        assert!(dist.feet[0].force.z > dist.feet[1].force.z);
    }

    #[test]
    fn a_zmp_beyond_the_toes_is_saturated_onto_the_front_edge() {
        let feet = stance();
        let params = Params::hrp4_defaults();
        let desired = desired_at(Vector3::new(0.2, 0.0, 0.0), 420.0);
        let problem = double_support_qp(&params, &desired, &feet, 0.5);
        let dist = WrenchDistribution::new().double_support(&params, &desired, &feet, 0.5);
        assert_eq!(dist.status, QpStatus::Optimal);
        assert!(problem.violation(&as_vector(&dist)) < 1e-8);
        let zmp = zmp_of(&net_wrench(&dist, &feet), 0.0);
        assert!((zmp.x - 0.08).abs() < 1e-3, "the ZMP is held at the toes (x = 0.08): {zmp:?}");
    }

    #[test]
    fn each_foot_carries_at_least_the_minimum_normal_force() {
        let feet = stance();
        let params = Params::hrp4_defaults();
        // All the weight on the left foot's centre: the right foot still gets 15 N.
        let desired = desired_at(Vector3::new(0.0, 0.09, 0.0), 420.0);
        let dist = WrenchDistribution::new().double_support(&params, &desired, &feet, 1.0);
        assert!(dist.feet[1].force.z >= 15.0 - 1e-9, "{:?}", dist.feet[1]);
    }

    #[test]
    fn single_support_saturates_the_wrench_to_the_support_foot() {
        let feet = stance();
        let params = Params::hrp4_defaults();
        // ZMP between the feet: outside the left sole, saturated to its inner edge (y = 0.09 - 0.028).
        let desired = desired_at(Vector3::new(0.0, 0.0, 0.0), 420.0);
        let dist = WrenchDistribution::new().single_support(&params, &desired, &feet[0], 0);
        assert_eq!(dist.status, QpStatus::Optimal);
        assert_eq!(dist.feet[1], WorldWrench::default());
        let zmp = zmp_of(&net_wrench(&dist, &feet), 0.0);
        assert!((zmp.y - 0.062).abs() < 1e-3, "zmp {zmp:?}");
        // Inside the sole the wrench is reproduced.
        let inside = desired_at(Vector3::new(0.03, 0.1, 0.0), 420.0);
        let dist = WrenchDistribution::new().single_support(&params, &inside, &feet[0], 0);
        let net = net_wrench(&dist, &feet);
        assert!((net.force - inside.force).norm() < 1e-6 && (net.moment - inside.moment).norm() < 1e-6);
    }

    #[test]
    fn the_distribution_matches_clarabel_on_1000_random_situations() {
        let mut state = 99u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64)
        };
        let params = Params::hrp4_defaults();
        let mut wd = WrenchDistribution::new();
        for case in 0..1000 {
            let (dx, dy) = (0.3 * (next() - 0.5), 0.15 + 0.1 * next());
            let feet = [
                foot(dx / 2.0, dy / 2.0, 0.4 * (next() - 0.5), true),
                foot(-dx / 2.0, -dy / 2.0, 0.4 * (next() - 0.5), false),
            ];
            let zmp = Vector3::new(0.4 * (next() - 0.5), 0.4 * (next() - 0.5), 0.0);
            let mut desired = desired_at(zmp, 300.0 + 300.0 * next());
            desired.force.x += 60.0 * (next() - 0.5);
            desired.force.y += 60.0 * (next() - 0.5);
            desired.moment.z += 10.0 * (next() - 0.5);
            let lfr = next();
            let problem = double_support_qp(&params, &desired, &feet, lfr);
            let dist = wd.double_support(&params, &desired, &feet, lfr);
            assert_eq!(dist.status, QpStatus::Optimal, "case {case}");
            let x = as_vector(&dist);
            let violation = problem.violation(&x);
            assert!(violation <= 1e-8, "case {case}: violation {violation}");
            // Clarabel on the same QP, its objective divided by w_net.
            let xc = clarabel_oracle(&problem, params.w_net);
            // Objectives with the constant term w_net |w_d|^2 restored, so that the relative
            // difference is about the cost itself.
            let constant = params.w_net * desired.as_vector().norm_squared();
            let cost = |x: &SVector<f64, 12>| problem.objective(x) + constant;
            let (ours, theirs) = (cost(&x), cost(&xc));
            let rel = (ours - theirs).abs() / theirs.abs().max(1.0);
            assert!(rel <= 1e-6, "case {case}: cost {ours} vs Clarabel {theirs} (rel {rel:e})");
        }
    }
}
