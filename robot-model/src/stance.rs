//! The initial stance: where the robot starts standing (a plan's first two contacts), whether it
//! can stand there, and the posture it stands in (docs/design.md, "Geometry").
//!
//! A stance is the pose of both soles, flat on the ground. Its frame has its origin at the
//! midpoint of the sole centres and faces the mean yaw of the soles: the rt-loop's standing
//! estimate is expressed in it, and in simulation the HAL places the robot standing on it.
//!
//! [`standing_posture`] adapts the robot's half-sitting posture to a stance: the floating base
//! keeps its height and its place relative to the soles' midpoint, turned with the stance, and
//! each leg is solved (Newton on the sole's 6-D pose over that leg's joints) so that its sole lies
//! flat on its contact. A stance the legs cannot reach within the joint limits is refused.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6xX, Translation3, UnitQuaternion, Vector2, Vector3};

use crate::config::RobotConfig;
use crate::kinematics::{forward_kinematics, frame_jacobian, Data};
use crate::model::{JointKind, Model};

/// `[LEFT, RIGHT]` indices, as in the messages.
const FEET: [usize; 2] = [0, 1];
/// Margin the standing posture keeps from every joint limit [rad].
pub const JOINT_LIMIT_MARGIN: f64 = 0.01;
/// Largest height difference between the two soles of a stance: the soles stand on level ground
/// [m] (the simulation's scenes and the rt-loop's standing estimate assume it).
pub const LEVEL_TOLERANCE_M: f64 = 1e-3;
/// Largest yaw between the two soles of a stance [rad].
pub const MAX_RELATIVE_YAW: f64 = 0.6;
/// Largest fore-aft offset between the two soles of a stance, in the stance frame [m].
pub const MAX_STAGGER_M: f64 = 0.15;
/// Tolerance within which the measured initial stance must match the plan's, per sole: position
/// [m] and yaw [rad] (checked by the rt-loop on its first frame, on every backend).
pub const MATCH_TOLERANCE_M: f64 = 0.01;
/// See [`MATCH_TOLERANCE_M`].
pub const MATCH_TOLERANCE_RAD: f64 = 0.03;

/// Angle wrapped to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let a = a.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a - std::f64::consts::TAU
    } else {
        a
    }
}

/// The soles of a stance, `[LEFT, RIGHT]`, world poses (flat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stance {
    /// Sole poses `[LEFT, RIGHT]`.
    pub soles: [Isometry3<f64>; 2],
}

/// A sole pose from its centre and yaw, flat.
pub fn flat_pose(position: Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(position), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
}

/// Yaw of a pose [rad].
pub fn yaw_of(pose: &Isometry3<f64>) -> f64 {
    pose.rotation.euler_angles().2
}

impl Stance {
    /// The stance of the robot in posture `q`, its soles' midpoint on the origin, facing x, on
    /// the ground `z = 0` (forward kinematics with the base upright).
    pub fn of_posture(model: &Model, config: &RobotConfig, q: &[f64]) -> Self {
        let (soles, _) = soles_at_identity(model, config, q);
        let mid = 0.5 * (soles[0].translation.vector + soles[1].translation.vector);
        let ground = soles[0].translation.z.min(soles[1].translation.z);
        let shift = Translation3::new(-mid.x, -mid.y, -ground);
        Self { soles: soles.map(|s| shift * s) }
    }

    /// The frame of the stance: origin at the midpoint of the sole centres (at their mean height),
    /// z up, x along the mean yaw of the soles.
    pub fn frame(&self) -> Isometry3<f64> {
        let (l, r) = (&self.soles[0], &self.soles[1]);
        let mid = 0.5 * (l.translation.vector + r.translation.vector);
        let (yl, yr) = (yaw_of(l), yaw_of(r));
        let yaw = yr + 0.5 * wrap_angle(yl - yr);
        flat_pose(mid, yaw)
    }

    /// Each sole in the stance frame.
    pub fn local(&self) -> [Isometry3<f64>; 2] {
        let inv = self.frame().inverse();
        self.soles.map(|s| inv * s)
    }

    /// Lateral distance of the sole centres in the stance frame (left minus right) [m].
    pub fn width(&self) -> f64 {
        let [l, r] = self.local();
        l.translation.y - r.translation.y
    }

    /// One line: both soles' positions and yaws.
    pub fn describe(&self) -> String {
        let one = |p: &Isometry3<f64>| {
            let t = p.translation.vector;
            format!("[{:.4}, {:.4}, {:.4}] yaw {:.4}", t.x, t.y, t.z, yaw_of(p))
        };
        format!("left {}, right {}", one(&self.soles[0]), one(&self.soles[1]))
    }

    /// Largest difference between the soles of `self` and `other`: position [m] and yaw [rad].
    pub fn difference(&self, other: &Self) -> (f64, f64) {
        let mut d = (0.0f64, 0.0f64);
        for f in FEET {
            let p = (self.soles[f].translation.vector - other.soles[f].translation.vector).norm();
            let y = wrap_angle(yaw_of(&self.soles[f]) - yaw_of(&other.soles[f])).abs();
            d = (d.0.max(p), d.1.max(y));
        }
        d
    }
}

/// Why a stance is refused: which quantity, its value and the allowed range (the caller adds the
/// file and the key).
#[derive(Debug, Clone, PartialEq)]
pub struct StanceError(pub String);

impl std::fmt::Display for StanceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Corners of a sole rectangle (`x` and `y` extents in the sole frame) at `pose`, on the ground.
pub fn corners(pose: &Isometry3<f64>, x: [f64; 2], y: [f64; 2]) -> [Vector2<f64>; 4] {
    [(x[0], y[0]), (x[1], y[0]), (x[1], y[1]), (x[0], y[1])].map(|(a, b)| {
        let p = pose.transform_point(&nalgebra::Point3::new(a, b, 0.0));
        Vector2::new(p.x, p.y)
    })
}

/// Whether two convex quadrilaterals overlap (separating axis test on their edge normals).
fn overlap(a: &[Vector2<f64>; 4], b: &[Vector2<f64>; 4]) -> bool {
    for poly in [a, b] {
        for i in 0..4 {
            let e = poly[(i + 1) % 4] - poly[i];
            let n = Vector2::new(-e.y, e.x);
            let project = |p: &[Vector2<f64>; 4]| {
                p.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(n.dot(v)), hi.max(n.dot(v))))
            };
            let (pa, pb) = (project(a), project(b));
            if pa.1 < pb.0 || pb.1 < pa.0 {
                return false;
            }
        }
    }
    true
}

/// Checks the geometry of `stance` for the soles of `config`: level, soles apart (not
/// overlapping, centres at least `min_width` apart sideways, left on the left), within
/// `max_width`, [`MAX_RELATIVE_YAW`] and [`MAX_STAGGER_M`]. The legs' reach is
/// [`standing_posture`]'s.
pub fn check_geometry(
    stance: &Stance,
    config: &RobotConfig,
    min_width: f64,
    max_width: f64,
) -> Result<(), StanceError> {
    let (l, r) = (&stance.soles[0], &stance.soles[1]);
    let dz = l.translation.z - r.translation.z;
    if dz.abs() > LEVEL_TOLERANCE_M {
        return Err(StanceError(format!(
            "the soles of the initial stance are {dz:.4} m apart in height: allowed [-{LEVEL_TOLERANCE_M}, {LEVEL_TOLERANCE_M}] m (level ground)"
        )));
    }
    let feet = &config.feet;
    if overlap(&corners(l, feet.sole_x, feet.left_sole_y), &corners(r, feet.sole_x, feet.right_sole_y)) {
        return Err(StanceError("the soles of the initial stance overlap".into()));
    }
    let width = stance.width();
    if !(min_width..=max_width).contains(&width) {
        return Err(StanceError(format!(
            "the initial stance is {width:.3} m wide (left sole centre to the left of the right one): allowed [{min_width:.3}, {max_width:.3}] m"
        )));
    }
    let dyaw = wrap_angle(yaw_of(l) - yaw_of(r));
    if dyaw.abs() > MAX_RELATIVE_YAW {
        return Err(StanceError(format!(
            "the soles of the initial stance are turned {dyaw:.3} rad apart: allowed [-{MAX_RELATIVE_YAW}, {MAX_RELATIVE_YAW}] rad"
        )));
    }
    let [ll, rl] = stance.local();
    let stagger = ll.translation.x - rl.translation.x;
    if stagger.abs() > MAX_STAGGER_M {
        return Err(StanceError(format!(
            "one sole of the initial stance is {stagger:.3} m ahead of the other: allowed [-{MAX_STAGGER_M}, {MAX_STAGGER_M}] m"
        )));
    }
    Ok(())
}

/// A posture standing on a stance: the floating base's world pose (soles on the ground) and the
/// joint angles.
#[derive(Debug, Clone, PartialEq)]
pub struct StandingPosture {
    /// World pose of the floating base.
    pub base: Isometry3<f64>,
    /// Joint angles, model order [rad].
    pub q: Vec<f64>,
    /// Height of the ground the soles stand on (the stance's) [m].
    pub ground: f64,
}

/// Sole poses with the base at the identity.
fn soles_at_identity(model: &Model, config: &RobotConfig, q: &[f64]) -> ([Isometry3<f64>; 2], [usize; 2]) {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, &Isometry3::identity(), q);
    let link = |name: &str| model.link(name).expect("the robot configuration was checked against the model");
    let ids = [link(&config.feet.left_sole), link(&config.feet.right_sole)];
    (ids.map(|l| data.link_poses[l]), ids)
}

/// Joint indices on the chain from the root to `link`.
fn chain(model: &Model, mut link: usize) -> Vec<usize> {
    let mut joints = Vec::new();
    loop {
        if let JointKind::Revolute { index, .. } | JointKind::Prismatic { index, .. } = model.links[link].joint {
            joints.push(index);
        }
        match model.links[link].parent {
            Some(p) => link = p,
            None => return joints,
        }
    }
}

/// The half-sitting posture of `config` adapted to `stance` (module documentation). The robot's
/// own stance gives the half-sitting posture itself, unchanged.
pub fn standing_posture(model: &Model, config: &RobotConfig, stance: &Stance) -> Result<StandingPosture, StanceError> {
    let mut q = config.half_sitting_posture(model);
    let own = Stance::of_posture(model, config, &q);
    let (soles0, ids) = soles_at_identity(model, config, &q);
    let mid0 = 0.5 * (soles0[0].translation.vector + soles0[1].translation.vector);
    let ground0 = soles0[0].translation.z.min(soles0[1].translation.z);
    // The stance frame sits where the half-sitting soles' midpoint is, relative to the base.
    let frame_in_base = Translation3::new(mid0.x, mid0.y, ground0);
    let frame = stance.frame();
    let base = frame * frame_in_base.inverse();
    let own_local = own.local();
    let local = stance.local();
    let same = FEET.iter().all(|&f| {
        (own_local[f].translation.vector - local[f].translation.vector).norm() < 1e-9
            && own_local[f].rotation.angle_to(&local[f].rotation) < 1e-9
    });
    if !same {
        let mut data = Data::new(model);
        let mut jac = Matrix6xX::zeros(model.dof());
        for f in FEET {
            let target = frame_in_base * local[f];
            let joints = chain(model, ids[f]);
            let mut converged = false;
            for _ in 0..100 {
                forward_kinematics(model, &mut data, &Isometry3::identity(), &q);
                let pose = data.link_poses[ids[f]];
                let dp = target.translation.vector - pose.translation.vector;
                let dr = (target.rotation * pose.rotation.inverse()).scaled_axis();
                let mut e = DVector::zeros(6);
                e.fixed_rows_mut::<3>(0).copy_from(&dp);
                e.fixed_rows_mut::<3>(3).copy_from(&dr);
                if e.norm() < 1e-10 {
                    converged = true;
                    break;
                }
                frame_jacobian(model, &data, ids[f], &Vector3::zeros(), &mut jac);
                let mut j = DMatrix::zeros(6, joints.len());
                for (c, &k) in joints.iter().enumerate() {
                    j.set_column(c, &jac.column(6 + k));
                }
                // Damped least squares, the damping small: the legs have as many joints as the
                // sole's pose has coordinates.
                let jjt = &j * j.transpose() + DMatrix::identity(6, 6) * 1e-8;
                let Some(inv) = jjt.try_inverse() else { break };
                let dq = j.transpose() * inv * e;
                for (c, &k) in joints.iter().enumerate() {
                    q[k] += dq[c].clamp(-0.2, 0.2);
                }
            }
            if !converged {
                return Err(StanceError(format!(
                    "the {} leg cannot put its sole on its contact from the half-sitting base pose (out of reach)",
                    if f == 0 { "left" } else { "right" }
                )));
            }
            for &k in &joints {
                let joint = &model.joints[k];
                if q[k] < joint.lower + JOINT_LIMIT_MARGIN || q[k] > joint.upper - JOINT_LIMIT_MARGIN {
                    return Err(StanceError(format!(
                        "standing there needs joint {} at {:.3} rad: allowed [{:.3}, {:.3}] rad (its limits less {JOINT_LIMIT_MARGIN})",
                        joint.name, q[k], joint.lower, joint.upper
                    )));
                }
            }
        }
    }
    Ok(StandingPosture { base, q, ground: frame.translation.z })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> (RobotConfig, Model) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        (config, model)
    }

    fn stance(l: [f64; 3], yl: f64, r: [f64; 3], yr: f64) -> Stance {
        Stance { soles: [flat_pose(Vector3::from(l), yl), flat_pose(Vector3::from(r), yr)] }
    }

    /// World sole poses of a standing posture, by forward kinematics from its base.
    fn soles_of(model: &Model, config: &RobotConfig, p: &StandingPosture) -> [Isometry3<f64>; 2] {
        let mut data = Data::new(model);
        forward_kinematics(model, &mut data, &p.base, &p.q);
        let link = |n: &str| model.link(n).unwrap();
        [data.link_poses[link(&config.feet.left_sole)], data.link_poses[link(&config.feet.right_sole)]]
    }

    #[test]
    fn the_robots_own_stance_keeps_the_half_sitting_posture() {
        let (config, model) = robot();
        let q0 = config.half_sitting_posture(&model);
        let own = Stance::of_posture(&model, &config, &q0);
        let p = standing_posture(&model, &config, &own).unwrap();
        assert_eq!(p.q, q0);
        assert!(own.frame().translation.vector.norm() < 1e-12, "{:?}", own.frame());
        assert!((own.width() - 0.137).abs() < 0.002, "HRP-4C half-sitting stance: {}", own.width());
    }

    #[test]
    fn a_wide_yawed_displaced_stance_puts_both_soles_flat_on_their_contacts() {
        let (config, model) = robot();
        let frame = flat_pose(Vector3::new(0.5, -0.3, 0.0), 0.4);
        for (width, turn) in [(0.18, 0.0), (0.137, 0.0), (0.22, 0.2), (0.12, -0.1)] {
            let l = frame * flat_pose(Vector3::new(0.01, 0.5 * width, 0.0), 0.5 * turn);
            let r = frame * flat_pose(Vector3::new(-0.01, -0.5 * width, 0.0), -0.5 * turn);
            let s = Stance { soles: [l, r] };
            let p = standing_posture(&model, &config, &s).unwrap_or_else(|e| panic!("{width} {turn}: {e}"));
            let soles = soles_of(&model, &config, &p);
            for f in FEET {
                let dp = (soles[f].translation.vector - s.soles[f].translation.vector).norm();
                let dr = soles[f].rotation.angle_to(&s.soles[f].rotation);
                assert!(dp < 1e-8 && dr < 1e-8, "width {width}, turn {turn}, foot {f}: {dp} m, {dr} rad");
                assert!((soles[f].translation.z - p.ground).abs() < 1e-8, "the soles stand on `ground`");
            }
            assert!((s.width() - width).abs() < 1e-12);
            // The base faces the stance's yaw and keeps its height above the soles.
            assert!((yaw_of(&p.base) - 0.4).abs() < 1e-12);
        }
    }

    #[test]
    fn stances_the_robot_cannot_stand_in_are_refused_with_the_reason() {
        let (config, model) = robot();
        let geometry = |s: &Stance| check_geometry(s, &config, 0.096, 0.42);
        let overlapping = stance([0.0, 0.02, 0.0], 0.0, [0.05, -0.02, 0.0], 0.0);
        assert!(geometry(&overlapping).unwrap_err().0.contains("overlap"));
        let crossed = stance([0.0, -0.1, 0.0], 0.0, [0.0, 0.1, 0.0], 0.0);
        assert!(geometry(&crossed).unwrap_err().0.contains("wide"), "left foot on the right");
        let wide = stance([0.0, 0.3, 0.0], 0.0, [0.0, -0.3, 0.0], 0.0);
        assert!(geometry(&wide).unwrap_err().0.contains("allowed [0.096, 0.420]"));
        let unlevel = stance([0.0, 0.09, 0.02], 0.0, [0.0, -0.09, 0.0], 0.0);
        assert!(geometry(&unlevel).unwrap_err().0.contains("height"));
        let turned = stance([0.0, 0.09, 0.0], 0.5, [0.0, -0.09, 0.0], -0.5);
        assert!(geometry(&turned).unwrap_err().0.contains("turned"));
        let staggered = stance([0.2, 0.09, 0.0], 0.0, [0.0, -0.09, 0.0], 0.0);
        assert!(geometry(&staggered).unwrap_err().0.contains("ahead"));
        // The widest stance of the geometry is within the legs' reach; much wider is not.
        let widest = stance([0.0, 0.21, 0.0], 0.0, [0.0, -0.21, 0.0], 0.0);
        assert!(geometry(&widest).is_ok() && standing_posture(&model, &config, &widest).is_ok());
        let far = stance([0.0, 0.5, 0.0], 0.0, [0.0, -0.5, 0.0], 0.0);
        let e = standing_posture(&model, &config, &far).unwrap_err();
        assert!(e.0.contains("out of reach") || e.0.contains("needs joint"), "{e}");
        let hip = stance([0.0, 0.09, 0.0], 0.0, [0.0, -0.09, 0.0], -3.0);
        let e = standing_posture(&model, &config, &hip).unwrap_err();
        assert!(e.0.contains("needs joint") || e.0.contains("out of reach"), "the feet turned 3 rad apart: {e}");
        // A 0.18 m stance (lipm_walking_controller's HRP-4 plans) is within reach.
        let lipm = stance([0.0, 0.09, 0.0], 0.0, [0.0, -0.09, 0.0], 0.0);
        assert!(geometry(&lipm).is_ok() && standing_posture(&model, &config, &lipm).is_ok());
    }
}
