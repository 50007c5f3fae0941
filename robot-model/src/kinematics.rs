//! Forward kinematics, centre of mass, frame and CoM Jacobians of a floating-base tree.
//!
//! Model and workspace are kept apart (as pinocchio's `Model`/`Data`): [`Data::new`] allocates
//! once, and every function here writes into it without touching the heap, so they may run in the
//! real-time loop.
//!
//! Velocities are ordered `[v_base (3), w_base (3), dq (n)]`, where `v_base` is the linear
//! velocity of the base frame's origin and `w_base` its angular velocity, both in the world frame.
//! Jacobians map that vector to the linear velocity of a point and the angular velocity of its
//! link, both in the world frame (pinocchio's `LOCAL_WORLD_ALIGNED`): rows `[v (3), w (3)]`.
//!
//! # Examples
//!
//! ```
//! use nalgebra::{Isometry3, Vector3};
//! use robot_model::{kinematics, Data, Model};
//! let urdf = r#"<robot name="arm">
//!   <link name="base"/> <link name="tip"><inertial><mass value="2"/>
//!   <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
//!   <joint name="j" type="revolute"><parent link="base"/><child link="tip"/>
//!   <origin xyz="0 0 1"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
//! </robot>"#;
//! let model = Model::from_urdf_str(urdf, "inline").unwrap();
//! let mut data = Data::new(&model);
//! kinematics::forward_kinematics(&model, &mut data, &Isometry3::identity(), &[0.0]);
//! assert!((data.com - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
//! ```

use nalgebra::{Isometry3, Matrix3xX, Matrix6xX, Translation3, UnitQuaternion, Vector3};

use crate::model::{JointKind, Model};

/// Workspace of the kinematics functions, allocated once from a model.
#[derive(Debug, Clone)]
pub struct Data {
    /// World pose of every link frame, after [`forward_kinematics`].
    pub link_poses: Vec<Isometry3<f64>>,
    /// World position of the centre of mass [m], after [`forward_kinematics`].
    pub com: Vector3<f64>,
    /// Scratch: mass-weighted sum of the CoM positions of each link's subtree [kg m].
    subtree_moment: Vec<Vector3<f64>>,
    /// Scratch: mass of each link's subtree [kg].
    subtree_mass: Vec<f64>,
}

impl Data {
    /// A workspace for `model`.
    pub fn new(model: &Model) -> Self {
        let n = model.links.len();
        Self {
            link_poses: vec![Isometry3::identity(); n],
            com: Vector3::zeros(),
            subtree_moment: vec![Vector3::zeros(); n],
            subtree_mass: vec![0.0; n],
        }
    }
}

/// Computes the world pose of every link and the centre of mass, for the base pose `base` and
/// the joint positions `q` (length [`Model::joint_count`]).
pub fn forward_kinematics(model: &Model, data: &mut Data, base: &Isometry3<f64>, q: &[f64]) {
    debug_assert_eq!(q.len(), model.joint_count());
    for (i, link) in model.links.iter().enumerate() {
        let pose = match link.parent {
            None => *base,
            Some(p) => {
                // parent * origin * motion, without the products by identities: a fixed joint's
                // motion is the identity and a revolute one's has no translation (the same
                // result to the bit, as x + R 0 = x and q 1 = q exactly).
                let joint_frame = data.link_poses[p] * link.joint_origin;
                match link.joint {
                    JointKind::Fixed => joint_frame,
                    JointKind::Revolute { index, axis } => Isometry3::from_parts(
                        joint_frame.translation,
                        joint_frame.rotation * UnitQuaternion::from_axis_angle(&axis, q[index]),
                    ),
                    JointKind::Prismatic { index, axis } => {
                        joint_frame
                            * Isometry3::from_parts(
                                Translation3::from(axis.into_inner() * q[index]),
                                UnitQuaternion::identity(),
                            )
                    }
                }
            }
        };
        data.link_poses[i] = pose;
    }
    // Subtree masses and moments, children before parents.
    for (i, link) in model.links.iter().enumerate() {
        data.subtree_mass[i] = link.mass;
        data.subtree_moment[i] = link.mass * data.link_poses[i].transform_point(&link.com.into()).coords;
    }
    for i in (1..model.links.len()).rev() {
        let p = model.links[i].parent.expect("only the root has no parent");
        data.subtree_mass[p] += data.subtree_mass[i];
        let m = data.subtree_moment[i];
        data.subtree_moment[p] += m;
    }
    data.com = if data.subtree_mass[0] > 0.0 {
        data.subtree_moment[0] / data.subtree_mass[0]
    } else {
        base.translation.vector
    };
}

/// World position of a point given in a link's frame [m], after [`forward_kinematics`].
pub fn point_position(data: &Data, link: usize, local: &Vector3<f64>) -> Vector3<f64> {
    data.link_poses[link].transform_point(&(*local).into()).coords
}

/// World axis and origin of the joint that moves `link`, after [`forward_kinematics`].
#[inline]
fn joint_axis_world(model: &Model, data: &Data, link: usize) -> Option<(usize, bool, Vector3<f64>, Vector3<f64>)> {
    let l = &model.links[link];
    let (index, prismatic, axis) = match l.joint {
        JointKind::Fixed => return None,
        JointKind::Revolute { index, axis } => (index, false, axis),
        JointKind::Prismatic { index, axis } => (index, true, axis),
    };
    // The joint frame and the link frame share their orientation's axis and their origin.
    let pose = &data.link_poses[link];
    Some((index, prismatic, pose.rotation * axis.into_inner(), pose.translation.vector))
}

/// The columns of [`frame_jacobian`] for `link` that can be non-zero, ascending: the base's six
/// and one per actuated joint between the root and `link`. The others are zero in every
/// configuration, which lets a least-squares problem skip them.
pub fn chain_columns(model: &Model, link: usize) -> Vec<usize> {
    let mut columns: Vec<usize> = (0..6).collect();
    let mut current = Some(link);
    while let Some(l) = current {
        if let Some(index) = model.links[l].joint.index() {
            columns.push(6 + index);
        }
        current = model.links[l].parent;
    }
    columns[6..].sort_unstable();
    columns
}

/// Jacobian (6 x [`Model::dof`]) of the point `local` of `link` (rows: linear velocity of the
/// point, angular velocity of the link, world frame), after [`forward_kinematics`].
pub fn frame_jacobian(model: &Model, data: &Data, link: usize, local: &Vector3<f64>, out: &mut Matrix6xX<f64>) {
    debug_assert_eq!(out.ncols(), model.dof());
    out.as_mut_slice().fill(0.0);
    let p = point_position(data, link, local);
    let base = data.link_poses[0].translation.vector;
    let r = p - base;
    for k in 0..3 {
        out[(k, k)] = 1.0;
        out[(3 + k, 3 + k)] = 1.0;
    }
    // Linear velocity from the base rotation: w x r = -[r]x w.
    out[(0, 4)] = r.z;
    out[(0, 5)] = -r.y;
    out[(1, 3)] = -r.z;
    out[(1, 5)] = r.x;
    out[(2, 3)] = r.y;
    out[(2, 4)] = -r.x;
    let mut current = link;
    loop {
        if let Some((index, prismatic, axis, origin)) = joint_axis_world(model, data, current) {
            let col = 6 + index;
            if prismatic {
                out.fixed_view_mut::<3, 1>(0, col).copy_from(&axis);
            } else {
                out.fixed_view_mut::<3, 1>(0, col).copy_from(&axis.cross(&(p - origin)));
                out.fixed_view_mut::<3, 1>(3, col).copy_from(&axis);
            }
        }
        match model.links[current].parent {
            Some(parent) => current = parent,
            None => break,
        }
    }
}

/// Jacobian (3 x [`Model::dof`]) of the centre of mass, after [`forward_kinematics`].
pub fn com_jacobian(model: &Model, data: &Data, out: &mut Matrix3xX<f64>) {
    debug_assert_eq!(out.ncols(), model.dof());
    out.as_mut_slice().fill(0.0);
    let total = data.subtree_mass[0];
    if total <= 0.0 {
        return;
    }
    let r = data.com - data.link_poses[0].translation.vector;
    for k in 0..3 {
        out[(k, k)] = 1.0;
    }
    out[(0, 4)] = r.z;
    out[(0, 5)] = -r.y;
    out[(1, 3)] = -r.z;
    out[(1, 5)] = r.x;
    out[(2, 3)] = r.y;
    out[(2, 4)] = -r.x;
    for link in 1..model.links.len() {
        if let Some((index, prismatic, axis, origin)) = joint_axis_world(model, data, link) {
            let m = data.subtree_mass[link];
            let col = if prismatic {
                axis * (m / total)
            } else {
                // Moving the subtree about the axis moves its CoM by axis x (c_sub - origin).
                axis.cross(&(data.subtree_moment[link] - m * origin)) / total
            };
            out.fixed_view_mut::<3, 1>(0, 6 + index).copy_from(&col);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{hrp4c, random_configuration};

    fn rotation_delta(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Vector3<f64> {
        (b.rotation * a.rotation.inverse()).scaled_axis()
    }

    /// Integrates the generalized velocity `v` for `eps` from `(base, q)`.
    fn integrate(model: &Model, base: &Isometry3<f64>, q: &[f64], v: &[f64], eps: f64) -> (Isometry3<f64>, Vec<f64>) {
        let lin = Vector3::new(v[0], v[1], v[2]);
        let ang = Vector3::new(v[3], v[4], v[5]);
        let rot = UnitQuaternion::from_scaled_axis(ang * eps) * base.rotation;
        let pos = base.translation.vector + lin * eps;
        let q2 = q.iter().zip(&v[6..]).map(|(qi, vi)| qi + vi * eps).collect();
        let _ = model;
        (Isometry3::from_parts(Translation3::from(pos), rot), q2)
    }

    #[test]
    fn frame_jacobian_is_zero_outside_the_chain_columns() {
        let model = hrp4c();
        let mut data = Data::new(&model);
        let mut jac = Matrix6xX::zeros(model.dof());
        for name in ["LeftFootCenter", "R_WRIST_R_LINK", "CHEST_Y_LINK", "BODY"] {
            let link = model.link(name).unwrap();
            let columns = chain_columns(&model, link);
            assert!(columns.windows(2).all(|w| w[0] < w[1]), "{name}: {columns:?} not ascending");
            let mut seen = vec![false; model.dof()];
            for seed in 0..5 {
                let (base, q) = random_configuration(&model, seed);
                forward_kinematics(&model, &mut data, &base, &q);
                frame_jacobian(&model, &data, link, &Vector3::new(0.03, -0.02, 0.05), &mut jac);
                for (c, seen) in seen.iter_mut().enumerate() {
                    let norm = jac.column(c).norm();
                    if !columns.contains(&c) {
                        assert_eq!(norm, 0.0, "{name}: column {c} outside the chain is {norm}");
                    }
                    *seen |= norm > 0.0;
                }
            }
            // Every listed column moves the frame somewhere: the list is the chain, not all.
            for &c in &columns {
                assert!(seen[c], "{name}: column {c} listed but never non-zero");
            }
            let joints = if name == "BODY" { 0 } else { 1 };
            assert!(columns.len() >= 6 + joints, "{name}: {columns:?}");
        }
    }

    #[test]
    fn frame_jacobian_matches_finite_differences() {
        let model = hrp4c();
        let mut data = Data::new(&model);
        let mut jac = Matrix6xX::zeros(model.dof());
        let eps = 1e-6;
        for seed in 0..5 {
            let (base, q) = random_configuration(&model, seed);
            for name in ["LeftFootCenter", "R_WRIST_R_LINK", "NECK_P_LINK", "BODY"] {
                let link = model.link(name).unwrap();
                let local = Vector3::new(0.03, -0.02, 0.05);
                forward_kinematics(&model, &mut data, &base, &q);
                frame_jacobian(&model, &data, link, &local, &mut jac);
                let p0 = point_position(&data, link, &local);
                let pose0 = data.link_poses[link];
                for col in 0..model.dof() {
                    let mut v = vec![0.0; model.dof()];
                    v[col] = 1.0;
                    let (b2, q2) = integrate(&model, &base, &q, &v, eps);
                    let mut d2 = Data::new(&model);
                    forward_kinematics(&model, &mut d2, &b2, &q2);
                    let dp = (point_position(&d2, link, &local) - p0) / eps;
                    let dw = rotation_delta(&pose0, &d2.link_poses[link]) / eps;
                    for k in 0..3 {
                        assert!(
                            (jac[(k, col)] - dp[k]).abs() < 1e-5,
                            "{name} col {col} lin {k}: {} vs {}",
                            jac[(k, col)],
                            dp[k]
                        );
                        assert!((jac[(3 + k, col)] - dw[k]).abs() < 1e-5, "{name} col {col} ang {k}");
                    }
                }
            }
        }
    }

    #[test]
    fn com_jacobian_matches_finite_differences() {
        let model = hrp4c();
        let mut data = Data::new(&model);
        let mut jac = Matrix3xX::zeros(model.dof());
        let eps = 1e-6;
        for seed in 0..5 {
            let (base, q) = random_configuration(&model, 100 + seed);
            forward_kinematics(&model, &mut data, &base, &q);
            com_jacobian(&model, &data, &mut jac);
            let c0 = data.com;
            for col in 0..model.dof() {
                let mut v = vec![0.0; model.dof()];
                v[col] = 1.0;
                let (b2, q2) = integrate(&model, &base, &q, &v, eps);
                let mut d2 = Data::new(&model);
                forward_kinematics(&model, &mut d2, &b2, &q2);
                let dc = (d2.com - c0) / eps;
                for k in 0..3 {
                    assert!((jac[(k, col)] - dc[k]).abs() < 1e-5, "col {col} row {k}: {} vs {}", jac[(k, col)], dc[k]);
                }
            }
        }
    }

    #[test]
    fn com_is_the_mass_weighted_mean_of_link_coms() {
        let model = hrp4c();
        let mut data = Data::new(&model);
        let (base, q) = random_configuration(&model, 7);
        forward_kinematics(&model, &mut data, &base, &q);
        let mut sum = Vector3::zeros();
        for (i, l) in model.links.iter().enumerate() {
            sum += l.mass * point_position(&data, i, &l.com);
        }
        assert!((sum / model.total_mass - data.com).norm() < 1e-12);
    }

    #[test]
    fn straight_legs_put_the_soles_one_leg_length_below_the_hips() {
        // HRP-4C figures: thigh 0.35 m, shank 0.341151 m, ankle to sole 0.093 m.
        let model = hrp4c();
        let mut data = Data::new(&model);
        let q = vec![0.0; model.joint_count()];
        forward_kinematics(&model, &mut data, &Isometry3::identity(), &q);
        let sole = point_position(&data, model.link("LeftFootCenter").unwrap(), &Vector3::zeros());
        assert!((sole.z + 0.35 + 0.341151 + 0.093).abs() < 1e-9, "sole z {}", sole.z);
        assert!((sole.x - 0.02).abs() < 1e-9);
    }
}
