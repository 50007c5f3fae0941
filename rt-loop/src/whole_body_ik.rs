//! Whole-body kinematic control (docs/design.md §5 step 7): from CoM, foot-pose, pelvis and chest
//! orientation targets to joint position commands, by weighted damped least squares on joint and
//! floating-base velocities, one resolved-rate step per control cycle.
//!
//! ```text
//! minimise  sum_i w_i |J_i v - k_i e_i|^2 + w_posture |v_q + k_posture (q - q_posture)|^2 + damping |v|^2
//! ```
//!
//! over `v = [v_base (6), v_q (n)]`; `e_i` is each task's error (position, or orientation as a
//! world-frame rotation vector). The solution is scaled down to the joints' velocity limits,
//! integrated on the *control model* (its own base pose and joint angles, as mc_rtc's control
//! robot), and clamped to the joint limits. Workspace preallocated at construction: a step never
//! touches the heap.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Matrix3xX, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use robot_model::linalg::{cholesky_in_place, cholesky_solve};
use robot_model::{kinematics, Data, Model, RobotConfig};

pub use robot_model::stabilizer::IkParams as Params;

/// Indices of [`WholeBodyIk`]'s frame tasks' column lists after the two feet.
const PELVIS: usize = 2;
const CHEST: usize = 3;

/// Targets of one step, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// CoM [m].
    pub com: Vector3<f64>,
    /// CoM velocity of the reference [m/s], fed forward (the task asks `velocity + gain *
    /// error`, so a moving target is followed without the lag `velocity / gain`).
    pub com_velocity: Vector3<f64>,
    /// Sole frames, `[LEFT, RIGHT]`.
    pub feet: [Isometry3<f64>; 2],
    /// Pelvis (root link) orientation.
    pub pelvis: UnitQuaternion<f64>,
    /// Chest orientation.
    pub chest: UnitQuaternion<f64>,
}

/// The IK with its control model and workspace.
///
/// The velocity columns split in two: the *frame* columns (the base and every joint on a frame
/// task's chain: legs, chest) and the *free* ones (arms, neck), which only the CoM task, the
/// posture and the damping reach. The free ones are eliminated in closed form (their block is
/// diagonal plus the CoM's rank-3 term: Woodbury), which leaves a 20 x 20 system instead of
/// 36 x 36 for the Cholesky; the solution is the dense least squares' (unit-tested against it).
///
/// A step splits in two. Everything that depends on the control model and the weights alone (its
/// kinematics and Jacobians, the normal matrix, its Cholesky factor) is [`WholeBodyIk::prepare`]d
/// for the model as the last step left it, which the rt-loop does after publishing that step's
/// command; the next [`WholeBodyIk::step`] then only builds the right-hand side from the targets
/// and solves. A step whose control model or weights differ from the prepared ones (the first,
/// a re-based model, new weights) prepares first, so the result never depends on the split.
#[derive(Debug, Clone)]
pub struct WholeBodyIk {
    data: Data,
    soles: [usize; 2],
    chest: usize,
    /// `(column, position among the frame columns)` of each frame task's Jacobian columns that
    /// can be non-zero, `[LEFT, RIGHT, PELVIS, CHEST]`.
    chains: [Vec<(usize, usize)>; 4],
    /// The frame columns, ascending, and the free ones.
    frame_columns: Vec<usize>,
    free_columns: Vec<usize>,
    jac: Matrix6xX<f64>,
    jac_com: Matrix3xX<f64>,
    /// The Cholesky factor of the normal matrix over the frame columns (lower triangle), and the
    /// right-hand side.
    normal: DMatrix<f64>,
    rhs: DVector<f64>,
    /// Per free column: its right-hand side.
    free_rhs: Vec<f64>,
    /// The CoM Jacobian's frame columns, gathered.
    frame_com: Vec<[f64; 3]>,
    /// Each frame task's Jacobian columns, gathered (`chains`' order).
    gathered: [Vec<[f64; 6]>; 4],
    /// The free columns' Woodbury terms: `H = Jf D^-1 Jf'` and `K = (I / w + H)^-1`.
    free_h: Matrix3<f64>,
    free_k: Matrix3<f64>,
    /// What the workspace was prepared for.
    prepared: Prepared,
    /// The velocity over all columns.
    solution: DVector<f64>,
    posture: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    velocity: Vec<f64>,
    /// Joint angles of the control model [rad] (the command).
    pub q: Vec<f64>,
    /// Base pose of the control model.
    pub base: Isometry3<f64>,
}

/// The control model and weights the workspace holds the factor of.
#[derive(Debug, Clone)]
struct Prepared {
    /// Whether the workspace holds a preparation at all (none before the first). A step or
    /// [`WholeBodyIk::current`] leaves it: the key below tells whether it is still the model's.
    valid: bool,
    /// Whether the normal matrix was positive definite (a step then holds the command).
    factored: bool,
    base: Isometry3<f64>,
    q: Vec<f64>,
    params: Params,
}

impl WholeBodyIk {
    /// An IK whose control model starts at `(base, q)`, with `chest` the chest link's name and the
    /// posture task pulling towards `q`.
    pub fn new(model: &Model, config: &RobotConfig, chest: &str, base: Isometry3<f64>, q: &[f64]) -> Option<Self> {
        let dof = model.dof();
        let soles = [model.link(&config.feet.left_sole)?, model.link(&config.feet.right_sole)?];
        let chest = model.link(chest)?;
        let columns = [soles[0], soles[1], 0, chest].map(|link| kinematics::chain_columns(model, link));
        let frame_columns: Vec<usize> = (0..dof).filter(|c| columns.iter().any(|chain| chain.contains(c))).collect();
        let free_columns: Vec<usize> = (0..dof).filter(|c| !frame_columns.contains(c)).collect();
        let position = |c: usize| frame_columns.iter().position(|&f| f == c).expect("a chain column is a frame column");
        let chains: [Vec<(usize, usize)>; 4] =
            columns.map(|chain| chain.into_iter().map(|c| (c, position(c))).collect());
        let (m, f) = (frame_columns.len(), free_columns.len());
        let gathered = std::array::from_fn(|k| vec![[0.0; 6]; chains[k].len()]);
        Some(Self {
            data: Data::new(model),
            soles,
            chest,
            chains,
            frame_columns,
            free_columns,
            jac: Matrix6xX::zeros(dof),
            jac_com: Matrix3xX::zeros(dof),
            normal: DMatrix::zeros(m, m),
            rhs: DVector::zeros(m),
            free_rhs: vec![0.0; f],
            frame_com: vec![[0.0; 3]; m],
            gathered,
            free_h: Matrix3::zeros(),
            free_k: Matrix3::zeros(),
            prepared: Prepared { valid: false, factored: false, base, q: q.to_vec(), params: Params::hrp4_defaults() },
            solution: DVector::zeros(dof),
            posture: q.to_vec(),
            lower: model.joints.iter().map(|j| j.lower).collect(),
            upper: model.joints.iter().map(|j| j.upper).collect(),
            velocity: model.joints.iter().map(|j| j.velocity).collect(),
            q: q.to_vec(),
            base,
        })
    }

    /// Current task values of the control model: `(CoM, soles, pelvis, chest)`.
    pub fn current(
        &mut self,
        model: &Model,
    ) -> (Vector3<f64>, [Isometry3<f64>; 2], UnitQuaternion<f64>, UnitQuaternion<f64>) {
        kinematics::forward_kinematics(model, &mut self.data, &self.base, &self.q);
        (
            self.data.com,
            [self.data.link_poses[self.soles[0]], self.data.link_poses[self.soles[1]]],
            self.data.link_poses[0].rotation,
            self.data.link_poses[self.chest].rotation,
        )
    }

    /// Whether the workspace is prepared for the control model as it is and for `params`.
    fn is_prepared(&self, params: &Params) -> bool {
        let p = &self.prepared;
        // The rotation's coordinates, not the rotation: `q` and `-q` compare equal as rotations,
        // and the kinematics of each differ in their signs.
        p.valid
            && p.params == *params
            && p.base.translation == self.base.translation
            && p.base.rotation.coords == self.base.rotation.coords
            && p.q == self.q
    }

    /// Prepares the next step for the control model as it is and the weights of `params`: its
    /// kinematics and Jacobians, the normal matrix over the frame columns and its Cholesky
    /// factor. Allocation-free. The rt-loop calls it after publishing a command, off the path
    /// from a sensor frame to the next one; [`WholeBodyIk::step`] calls it when it was not.
    pub fn prepare(&mut self, model: &Model, params: &Params) {
        kinematics::forward_kinematics(model, &mut self.data, &self.base, &self.q);
        self.normal.as_mut_slice().fill(0.0);
        let zero = Vector3::zeros();
        // Feet: full pose; pelvis and chest: orientation only.
        for (chain, link, w) in [
            (0, self.soles[0], params.w_foot),
            (1, self.soles[1], params.w_foot),
            (PELVIS, 0, params.w_pelvis),
            (CHEST, self.chest, params.w_chest),
        ] {
            kinematics::frame_jacobian(model, &self.data, link, &zero, &mut self.jac);
            if chain < PELVIS {
                self.add_frame_block::<true>(chain, w);
            } else {
                self.add_frame_block::<false>(chain, w);
            }
        }
        // CoM, posture and damping. The free columns' block is D + w Jf' Jf (D diagonal), so by
        // Woodbury, with H = Jf D^-1 Jf' and K = (I / w + H)^-1, eliminating them leaves the CoM
        // task on the frame columns with the weight W = w I - w^2 (H - H K H) and the target
        // dc - Jf y, y the free block's solution for its own right-hand side ([`Self::step`]).
        kinematics::com_jacobian(model, &self.data, &mut self.jac_com);
        let w = params.w_com;
        let mut h = Matrix3::zeros();
        for &c in &self.free_columns {
            let j = self.com_column(c);
            h += j * j.transpose() / diagonal(params, c);
        }
        let Some(k) = (Matrix3::identity() / w + h).try_inverse() else {
            self.set_prepared(params, false);
            return;
        };
        (self.free_h, self.free_k) = (h, k);
        let weight = Matrix3::identity() * w - (h - h * k * h) * (w * w);
        let m = self.frame_columns.len();
        for (rb, &b) in self.frame_columns.iter().enumerate() {
            let j = self.com_column(b);
            self.frame_com[rb] = [j.x, j.y, j.z];
        }
        for rb in 0..m {
            let b = self.frame_columns[rb];
            let jb = self.frame_com[rb];
            let wb = weight * Vector3::from(jb);
            let wb = [wb.x, wb.y, wb.z];
            let below = &mut self.normal.as_mut_slice()[rb * m..(rb + 1) * m];
            below[rb] += diagonal(params, b);
            for (x, ja) in below[rb..].iter_mut().zip(&self.frame_com[rb..]) {
                *x += dot3(ja, &wb);
            }
        }
        let factored = cholesky_in_place(&mut self.normal, m);
        self.set_prepared(params, factored);
    }

    fn set_prepared(&mut self, params: &Params, factored: bool) {
        let p = &mut self.prepared;
        p.valid = true;
        p.factored = factored;
        p.params = *params;
        p.base = self.base;
        p.q.copy_from_slice(&self.q);
    }

    /// Gathers the frame Jacobian in `self.jac` over the columns of `chain` (the others are zero:
    /// [`kinematics::chain_columns`]) and adds `w J' J` to the lower triangle of the normal matrix
    /// (all that the Cholesky reads): the angular rows, after the linear rows when `LINEAR` (each
    /// entry takes the two terms in that order, as two calls of one block each would add them).
    fn add_frame_block<const LINEAR: bool>(&mut self, chain: usize, w: f64) {
        let Self { chains, jac, normal, gathered, .. } = self;
        let columns = &chains[chain];
        let gathered = &mut gathered[chain];
        // The chain's columns of the 6-row, column-major Jacobian, side by side.
        let jac = jac.as_slice();
        for (g, &(c, _)) in gathered.iter_mut().zip(columns) {
            g.copy_from_slice(&jac[6 * c..6 * c + 6]);
        }
        let rows = normal.nrows();
        let normal = normal.as_mut_slice();
        for (i, (jb, &(_, rb))) in gathered.iter().zip(columns).enumerate() {
            let (bl, ba) = split(jb);
            let below = &mut normal[rb * rows..(rb + 1) * rows];
            for (ja, &(_, ra)) in gathered[i..].iter().zip(&columns[i..]) {
                let (al, aa) = split(ja);
                if LINEAR {
                    below[ra] += w * dot3(&al, &bl);
                }
                below[ra] += w * dot3(&aa, &ba);
            }
        }
    }

    /// Adds `w J' target` for the prepared Jacobian of `chain` to the right-hand side: the
    /// angular rows towards `angular`, after the linear rows towards `linear` when `LINEAR`.
    fn add_frame_rhs<const LINEAR: bool>(
        &mut self,
        chain: usize,
        w: f64,
        linear: &Vector3<f64>,
        angular: &Vector3<f64>,
    ) {
        let (linear, angular) = ([linear.x, linear.y, linear.z], [angular.x, angular.y, angular.z]);
        for (jb, &(_, rb)) in self.gathered[chain].iter().zip(&self.chains[chain]) {
            let (bl, ba) = split(jb);
            if LINEAR {
                self.rhs[rb] += w * dot3(&bl, &linear);
            }
            self.rhs[rb] += w * dot3(&ba, &angular);
        }
    }

    /// The CoM Jacobian's column `c`.
    fn com_column(&self, c: usize) -> Vector3<f64> {
        self.jac_com.fixed_view::<3, 1>(0, c).into_owned()
    }

    /// One step of `dt` [s] towards `targets`; returns the joint command. Allocation-free.
    pub fn step(&mut self, model: &Model, params: &Params, targets: &Targets, dt: f64) -> &[f64] {
        if !self.is_prepared(params) {
            self.prepare(model, params);
        }
        if !self.prepared.factored {
            return &self.q;
        }
        self.rhs.as_mut_slice().fill(0.0);
        // Feet: full pose.
        for f in 0..2 {
            let pose = self.data.link_poses[self.soles[f]];
            let dp = (targets.feet[f].translation.vector - pose.translation.vector) * params.gain;
            let dr = (targets.feet[f].rotation * pose.rotation.inverse()).scaled_axis() * params.gain;
            self.add_frame_rhs::<true>(f, params.w_foot, &dp, &dr);
        }
        // Pelvis and chest: orientation only.
        let zero = Vector3::zeros();
        for (chain, link, target, w) in
            [(PELVIS, 0, targets.pelvis, params.w_pelvis), (CHEST, self.chest, targets.chest, params.w_chest)]
        {
            let dr = (target * self.data.link_poses[link].rotation.inverse()).scaled_axis() * params.gain;
            self.add_frame_rhs::<false>(chain, w, &zero, &dr);
        }
        // CoM and posture: the free block's own solution y enters the frame columns' CoM target.
        let dc = targets.com_velocity + (targets.com - self.data.com) * params.gain;
        let w = params.w_com;
        let posture_rhs = |ik: &Self, c: usize| {
            if c >= 6 {
                -params.w_posture * params.posture_gain * (ik.q[c - 6] - ik.posture[c - 6])
            } else {
                0.0
            }
        };
        let mut u = Vector3::zeros();
        for (i, &c) in self.free_columns.iter().enumerate() {
            let j = self.com_column(c);
            let b = w * j.dot(&dc) + posture_rhs(self, c);
            self.free_rhs[i] = b;
            u += j * (b / diagonal(params, c));
        }
        let (h, k) = (self.free_h, self.free_k);
        let target = dc - (u - h * (k * u));
        let target = [target.x, target.y, target.z];
        for rb in 0..self.frame_columns.len() {
            let b = self.frame_columns[rb];
            self.rhs[rb] += w * dot3(&self.frame_com[rb], &target) + posture_rhs(self, b);
        }
        let m = self.frame_columns.len();
        cholesky_solve(&self.normal, m, &mut self.rhs);
        // Back to the free columns: v_f = (D + w Jf' Jf)^-1 (b_f - w Jf' Jr v_r), by Woodbury.
        let mut z = Vector3::zeros();
        for (rb, &b) in self.frame_columns.iter().enumerate() {
            self.solution[b] = self.rhs[rb];
            z += self.com_column(b) * (w * self.rhs[rb]);
        }
        let mut t = Vector3::zeros();
        for (i, &c) in self.free_columns.iter().enumerate() {
            let j = self.com_column(c);
            self.free_rhs[i] -= j.dot(&z);
            t += j * (self.free_rhs[i] / diagonal(params, c));
        }
        let s = k * t;
        for (i, &c) in self.free_columns.iter().enumerate() {
            self.solution[c] = (self.free_rhs[i] - self.com_column(c).dot(&s)) / diagonal(params, c);
        }
        let v = &self.solution;
        let n = model.joint_count();
        // Scale to the velocity limits, then integrate the control model.
        let mut scale: f64 = 1.0;
        for k in 0..n {
            let limit = self.velocity[k];
            if v[6 + k].abs() > limit {
                scale = scale.min(limit / v[6 + k].abs());
            }
        }
        for k in 0..n {
            self.q[k] = (self.q[k] + v[6 + k] * scale * dt).clamp(self.lower[k], self.upper[k]);
        }
        let lin = Vector3::new(v[0], v[1], v[2]) * scale * dt;
        let ang = Vector3::new(v[3], v[4], v[5]) * scale * dt;
        self.base = Isometry3::from_parts(
            Translation3::from(self.base.translation.vector + lin),
            UnitQuaternion::from_scaled_axis(ang) * self.base.rotation,
        );
        &self.q
    }
}

/// The damping, plus the posture's weight on a joint column.
fn diagonal(params: &Params, c: usize) -> f64 {
    params.damping + if c >= 6 { params.w_posture } else { 0.0 }
}

/// A Jacobian column's linear and angular halves.
fn split(j: &[f64; 6]) -> ([f64; 3], [f64; 3]) {
    ([j[0], j[1], j[2]], [j[3], j[4], j[5]])
}

/// `a . b` in nalgebra's order for 3-vectors, `(a0 b0 + a1 b1) + a2 b2`.
fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::Data;

    fn setup() -> (Model, RobotConfig, WholeBodyIk) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let q = config.half_sitting_posture(&model);
        let base = Isometry3::from_parts(Translation3::new(0.03, 0.0, 0.74), UnitQuaternion::identity());
        let ik = WholeBodyIk::new(&model, &config, "CHEST_Y_LINK", base, &q).unwrap();
        (model, config, ik)
    }

    fn targets_now(ik: &mut WholeBodyIk, model: &Model) -> Targets {
        let (com, feet, pelvis, chest) = ik.current(model);
        Targets { com, com_velocity: Vector3::zeros(), feet, pelvis, chest }
    }

    /// The step's velocity against the same weighted least squares written densely (every task
    /// row stacked over all 36 columns) and solved by nalgebra's own Cholesky.
    #[test]
    fn a_step_solves_the_dense_weighted_least_squares() {
        let (model, _, mut ik) = setup();
        let params = Params::hrp4_defaults();
        let mut targets = targets_now(&mut ik, &model);
        targets.com += Vector3::new(0.004, -0.003, -0.002);
        targets.feet[0].translation.vector += Vector3::new(0.002, 0.001, 0.003);
        targets.feet[1].rotation = UnitQuaternion::from_euler_angles(0.01, -0.02, 0.005) * targets.feet[1].rotation;
        targets.chest = UnitQuaternion::from_euler_angles(0.0, 0.03, 0.0) * targets.chest;
        targets.com_velocity = Vector3::new(0.01, 0.0, 0.0);
        for _ in 0..3 {
            ik.step(&model, &params, &targets, 0.005);
        }
        let (base, q) = (ik.base, ik.q.clone());
        // Dense normal equations at (base, q).
        let dof = model.dof();
        let mut data = Data::new(&model);
        kinematics::forward_kinematics(&model, &mut data, &base, &q);
        let mut normal = DMatrix::<f64>::zeros(dof, dof);
        let mut rhs = DVector::<f64>::zeros(dof);
        let mut jac = Matrix6xX::zeros(dof);
        let mut add = |j: DMatrix<f64>, e: DVector<f64>, w: f64| {
            normal += w * j.transpose() * &j;
            rhs += w * j.transpose() * e;
        };
        let soles = [model.link("LeftFootCenter").unwrap(), model.link("RightFootCenter").unwrap()];
        for (f, &sole) in soles.iter().enumerate() {
            let pose = data.link_poses[sole];
            kinematics::frame_jacobian(&model, &data, sole, &Vector3::zeros(), &mut jac);
            let dp = (targets.feet[f].translation.vector - pose.translation.vector) * params.gain;
            let dr = (targets.feet[f].rotation * pose.rotation.inverse()).scaled_axis() * params.gain;
            let e = DVector::from_iterator(6, dp.iter().chain(dr.iter()).copied());
            add(DMatrix::from_iterator(6, dof, jac.iter().copied()), e, params.w_foot);
        }
        let chest = model.link("CHEST_Y_LINK").unwrap();
        for (link, target, w) in [(0, targets.pelvis, params.w_pelvis), (chest, targets.chest, params.w_chest)] {
            kinematics::frame_jacobian(&model, &data, link, &Vector3::zeros(), &mut jac);
            let dr = (target * data.link_poses[link].rotation.inverse()).scaled_axis() * params.gain;
            add(
                DMatrix::from_iterator(3, dof, jac.rows(3, 3).iter().copied()),
                DVector::from_column_slice(dr.as_slice()),
                w,
            );
        }
        let mut jac_com = Matrix3xX::zeros(dof);
        kinematics::com_jacobian(&model, &data, &mut jac_com);
        let dc = targets.com_velocity + (targets.com - data.com) * params.gain;
        add(
            DMatrix::from_iterator(3, dof, jac_com.iter().copied()),
            DVector::from_column_slice(dc.as_slice()),
            params.w_com,
        );
        for k in 0..model.joint_count() {
            normal[(6 + k, 6 + k)] += params.w_posture;
            rhs[6 + k] -= params.w_posture * params.posture_gain * (q[k] - ik.posture[k]);
        }
        for k in 0..dof {
            normal[(k, k)] += params.damping;
        }
        let v = normal.cholesky().expect("positive definite").solve(&rhs);
        for (k, j) in model.joints.iter().enumerate() {
            assert!(
                v[6 + k].abs() < j.velocity,
                "{}: {} beyond its velocity limit: the step would scale",
                j.name,
                v[6 + k]
            );
        }
        // One more step from (base, q): the joints move by v dt.
        let dt = 0.005;
        ik.step(&model, &params, &targets, dt);
        for k in 0..model.joint_count() {
            let step = (ik.q[k] - q[k]) / dt;
            assert!((step - v[6 + k]).abs() < 1e-9, "joint {k}: {step} against {}", v[6 + k]);
        }
        let lin = (ik.base.translation.vector - base.translation.vector) / dt;
        assert!((lin - Vector3::new(v[0], v[1], v[2])).norm() < 1e-9, "base {lin} against {}", v.rows(0, 3));
    }

    /// Steps prepared after each command (as the rt-loop does) against steps that prepare
    /// themselves, bit for bit, through the changes a prepared workspace must not survive: the
    /// control model re-based, a joint moved from outside, new weights, and a preparation for
    /// weights the step does not use.
    #[test]
    fn a_prepared_step_is_the_step_and_a_changed_model_is_prepared_again() {
        let (model, _, mut own) = setup();
        let mut params = Params::hrp4_defaults();
        let start = targets_now(&mut own, &model);
        let mut prepared = own.clone();
        for k in 0..60 {
            let t = k as f64 * 0.005;
            let mut targets = start;
            targets.com += Vector3::new(0.01 * t, 0.03 * (7.0 * t).sin(), -0.005 * t);
            targets.feet[1].translation.vector.z += 0.02 * t;
            match k {
                20 | 25 => {
                    // Shifted, then turned about the base's own origin.
                    let rebase = if k == 20 {
                        Isometry3::translation(0.002, -0.001, 0.0)
                    } else {
                        Isometry3::from_parts(
                            Translation3::identity(),
                            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.01),
                        )
                    };
                    for ik in [&mut own, &mut prepared] {
                        ik.base = if k == 20 { rebase * ik.base } else { ik.base * rebase };
                    }
                }
                30 => {
                    for ik in [&mut own, &mut prepared] {
                        ik.q[3] += 0.01;
                    }
                }
                40 => params.w_com *= 2.0,
                _ => {}
            }
            let a = own.step(&model, &params, &targets, 0.005).to_vec();
            let b = prepared.step(&model, &params, &targets, 0.005).to_vec();
            // Before step 40, the weights it will have; before step 50, weights it will not.
            let next = match k {
                39 => Params { w_com: params.w_com * 2.0, ..params },
                49 => Params { w_foot: params.w_foot * 3.0, ..params },
                _ => params,
            };
            prepared.prepare(&model, &next);
            assert_eq!(a, b, "step {k}");
            assert_eq!(own.base.to_homogeneous(), prepared.base.to_homogeneous(), "step {k}");
        }
    }

    #[test]
    fn targets_at_the_current_state_leave_it_unchanged() {
        let (model, _, mut ik) = setup();
        let targets = targets_now(&mut ik, &model);
        let q0 = ik.q.clone();
        for _ in 0..100 {
            ik.step(&model, &Params::hrp4_defaults(), &targets, 0.005);
        }
        let drift = ik.q.iter().zip(&q0).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(drift < 1e-9, "joint drift {drift}");
    }

    #[test]
    fn the_com_moves_to_its_target_while_the_feet_stay() {
        let (model, _, mut ik) = setup();
        let mut targets = targets_now(&mut ik, &model);
        let start = targets;
        targets.com += Vector3::new(0.01, 0.03, -0.02);
        for _ in 0..200 {
            ik.step(&model, &Params::hrp4_defaults(), &targets, 0.005);
        }
        let (com, feet, pelvis, _) = ik.current(&model);
        assert!((com - targets.com).norm() < 1e-3, "CoM {com:?} vs {:?}", targets.com);
        for (f, (foot, initial)) in feet.iter().zip(&start.feet).enumerate() {
            let dp = (foot.translation.vector - initial.translation.vector).norm();
            let dr = (foot.rotation * initial.rotation.inverse()).angle();
            assert!(dp < 1e-4 && dr < 1e-3, "foot {f} moved {dp} m, {dr} rad");
        }
        assert!((pelvis * start.pelvis.inverse()).angle() < 0.05, "the pelvis stays nearly upright");
    }

    #[test]
    fn an_unreachable_com_keeps_the_joints_within_their_limits() {
        let (model, _, mut ik) = setup();
        let mut targets = targets_now(&mut ik, &model);
        targets.com.z -= 0.5;
        for _ in 0..400 {
            ik.step(&model, &Params::hrp4_defaults(), &targets, 0.005);
        }
        for (k, j) in model.joints.iter().enumerate() {
            assert!(ik.q[k].is_finite() && ik.q[k] >= j.lower && ik.q[k] <= j.upper, "{}: {}", j.name, ik.q[k]);
        }
    }

    #[test]
    fn a_moving_com_target_is_followed_without_lag_when_its_velocity_is_fed_forward() {
        // 0.1 m/s sideways for 0.5 s: without the feedforward the control model would trail by
        // velocity / gain = 2.5 mm.
        let (model, _, mut ik) = setup();
        let start = targets_now(&mut ik, &model);
        let velocity = Vector3::new(0.0, 0.1, 0.0);
        let dt = 0.005;
        let mut targets = start;
        targets.com_velocity = velocity;
        for k in 1..=100 {
            targets.com = start.com + velocity * (k as f64 * dt);
            ik.step(&model, &Params::hrp4_defaults(), &targets, dt);
        }
        let (com, _, _, _) = ik.current(&model);
        let lag = (targets.com - com).norm();
        assert!(lag < 5e-4, "CoM {lag} m behind its target");
    }
}
