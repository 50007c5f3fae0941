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

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3xX, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use robot_model::linalg::{cholesky_in_place, cholesky_solve};
use robot_model::{kinematics, Data, Model, RobotConfig};

pub use robot_model::stabilizer::IkParams as Params;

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
#[derive(Debug, Clone)]
pub struct WholeBodyIk {
    data: Data,
    soles: [usize; 2],
    chest: usize,
    jac: Matrix6xX<f64>,
    jac_com: Matrix3xX<f64>,
    normal: DMatrix<f64>,
    rhs: DVector<f64>,
    scratch: DVector<f64>,
    posture: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    velocity: Vec<f64>,
    /// Joint angles of the control model [rad] (the command).
    pub q: Vec<f64>,
    /// Base pose of the control model.
    pub base: Isometry3<f64>,
}

impl WholeBodyIk {
    /// An IK whose control model starts at `(base, q)`, with `chest` the chest link's name and the
    /// posture task pulling towards `q`.
    pub fn new(model: &Model, config: &RobotConfig, chest: &str, base: Isometry3<f64>, q: &[f64]) -> Option<Self> {
        let dof = model.dof();
        Some(Self {
            data: Data::new(model),
            soles: [model.link(&config.feet.left_sole)?, model.link(&config.feet.right_sole)?],
            chest: model.link(chest)?,
            jac: Matrix6xX::zeros(dof),
            jac_com: Matrix3xX::zeros(dof),
            normal: DMatrix::zeros(dof, dof),
            rhs: DVector::zeros(dof),
            scratch: DVector::zeros(6),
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

    /// Adds `w |J v - target|^2` for the rows `rows` of the frame Jacobian in `self.jac`.
    fn add_frame_rows(&mut self, first_row: usize, rows: usize, w: f64, target: &Vector3<f64>) {
        let j = self.jac.rows(first_row, rows);
        self.normal.gemm_tr(w, &j, &j, 1.0);
        for k in 0..rows {
            self.scratch[k] = target[k];
        }
        let t = self.scratch.rows(0, rows);
        self.rhs.gemv_tr(w, &j, &t, 1.0);
    }

    /// One step of `dt` [s] towards `targets`; returns the joint command. Allocation-free.
    pub fn step(&mut self, model: &Model, params: &Params, targets: &Targets, dt: f64) -> &[f64] {
        kinematics::forward_kinematics(model, &mut self.data, &self.base, &self.q);
        self.normal.fill(0.0);
        self.rhs.fill(0.0);
        let zero = Vector3::zeros();
        // Feet: full pose.
        for f in 0..2 {
            let link = self.soles[f];
            let pose = self.data.link_poses[link];
            kinematics::frame_jacobian(model, &self.data, link, &zero, &mut self.jac);
            let dp = (targets.feet[f].translation.vector - pose.translation.vector) * params.gain;
            let dr = (targets.feet[f].rotation * pose.rotation.inverse()).scaled_axis() * params.gain;
            self.add_frame_rows(0, 3, params.w_foot, &dp);
            self.add_frame_rows(3, 3, params.w_foot, &dr);
        }
        // Pelvis and chest: orientation only.
        for (link, target, w) in [(0, targets.pelvis, params.w_pelvis), (self.chest, targets.chest, params.w_chest)] {
            kinematics::frame_jacobian(model, &self.data, link, &zero, &mut self.jac);
            let dr = (target * self.data.link_poses[link].rotation.inverse()).scaled_axis() * params.gain;
            self.add_frame_rows(3, 3, w, &dr);
        }
        // CoM.
        kinematics::com_jacobian(model, &self.data, &mut self.jac_com);
        let dc = targets.com_velocity + (targets.com - self.data.com) * params.gain;
        self.normal.gemm_tr(params.w_com, &self.jac_com, &self.jac_com, 1.0);
        self.rhs.gemv_tr(params.w_com, &self.jac_com, &dc, 1.0);
        // Posture and damping.
        let n = model.joint_count();
        for k in 0..n {
            self.normal[(6 + k, 6 + k)] += params.w_posture;
            self.rhs[6 + k] -= params.w_posture * params.posture_gain * (self.q[k] - self.posture[k]);
        }
        for k in 0..model.dof() {
            self.normal[(k, k)] += params.damping;
        }
        let dof = self.normal.nrows();
        if !cholesky_in_place(&mut self.normal, dof) {
            return &self.q;
        }
        cholesky_solve(&self.normal, dof, &mut self.rhs);
        let v = &self.rhs;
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

#[cfg(test)]
mod tests {
    use super::*;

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
