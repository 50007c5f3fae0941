//! The 3D DCM stabilizer of the HRP-4 stair-climbing work (DESIGN §5 steps 4-7), chaining
//! [`crate::dcm_feedback`], [`crate::wrench_distribution`], [`crate::whole_body_admittance`] and
//! [`crate::whole_body_ik`] on the observer's estimate ([`crate::anchor_estimate`]).
//!
//! Per cycle: the DCM feedback turns the DCM error into a desired ZMP and net force; the
//! distribution splits that wrench between the feet in contact; the admittance turns the gap
//! between desired and measured foot wrenches (and ZMP) into foot rotation, foot height and CoM
//! offsets; the IK moves the control model to the feet and CoM targets so offset, and its joint
//! angles are the command. Everything is allocated in [`DcmStabilizer::new`].

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_model::pendulum::GRAVITY;
use robot_model::{Model, RobotConfig};
use shm_types::{PreviewSample, LEFT, RIGHT};

use crate::anchor_estimate::AnchorEstimate;
use crate::dcm_feedback::{self, DcmFeedback};
use crate::dense_qp::QpStatus;
use crate::whole_body_admittance::{self, FootWrench, WholeBodyAdmittance};
use crate::whole_body_ik::{self, Targets, WholeBodyIk};
use crate::wrench_distribution::{self, Foot, WorldWrench, WrenchDistribution};

/// Name of the chest link of the HRP-4 family, whose orientation the IK holds.
pub const CHEST_LINK: &str = "CHEST_Y_LINK";

/// All the parameters of the stabilizer.
#[derive(Debug, Clone, Copy, Default)]
pub struct Params {
    /// DCM feedback.
    pub dcm: dcm_feedback::Params,
    /// Wrench distribution.
    pub distribution: wrench_distribution::Params,
    /// Whole-body admittance.
    pub admittance: whole_body_admittance::Params,
    /// Whole-body IK.
    pub ik: whole_body_ik::Params,
}

/// Intermediates of the last cycle (for telemetry).
#[derive(Debug, Clone, Copy, Default)]
pub struct Intermediates {
    /// Desired ZMP [m].
    pub zmp_desired: Vector3<f64>,
    /// Desired net force [N].
    pub force_desired: Vector3<f64>,
    /// Status of the distribution QP.
    pub qp_optimal: bool,
    /// Iterations of the distribution QP.
    pub qp_iterations: u32,
}

/// The stabilizer and its control model.
#[derive(Debug, Clone)]
pub struct DcmStabilizer {
    feedback: DcmFeedback,
    distribution: WrenchDistribution,
    admittance: WholeBodyAdmittance,
    ik: WholeBodyIk,
    nominal_feet: [Isometry3<f64>; 2],
    nominal_pelvis: UnitQuaternion<f64>,
    nominal_chest: UnitQuaternion<f64>,
    initial_com: Vector3<f64>,
    sole_x: [f64; 2],
    sole_y: [[f64; 2]; 2],
    mass: f64,
    /// Intermediates of the last cycle.
    pub last: Intermediates,
}

impl DcmStabilizer {
    /// A stabilizer whose control model starts at the estimate of the first frame.
    pub fn new(model: &Model, config: &RobotConfig, estimate: &AnchorEstimate, q: &[f64]) -> Option<Self> {
        let mut ik = WholeBodyIk::new(model, config, CHEST_LINK, estimate.base, q)?;
        let (com, feet, pelvis, chest) = ik.current(model);
        Some(Self {
            feedback: DcmFeedback::new(),
            distribution: WrenchDistribution::new(),
            admittance: WholeBodyAdmittance::new(),
            ik,
            nominal_feet: feet,
            nominal_pelvis: pelvis,
            nominal_chest: chest,
            initial_com: com,
            sole_x: config.feet.sole_x,
            sole_y: [config.feet.left_sole_y, config.feet.right_sole_y],
            mass: model.total_mass,
            last: Intermediates::default(),
        })
    }

    /// One cycle: writes the joint command into `q`. Allocation-free.
    pub fn process(
        &mut self,
        model: &Model,
        params: &Params,
        estimate: &AnchorEstimate,
        reference: Option<&PreviewSample>,
        dt: f64,
        q: &mut [f64],
    ) {
        // Reference: the preview, or standing where the robot started.
        let (com_ref, dcm_ref, zmp_ref, com_acc, omega) = match reference {
            Some(s) => (
                Vector3::from(s.com),
                Vector3::from(s.dcm),
                Vector3::from(s.zmp),
                Vector3::from(s.com_acceleration),
                s.omega,
            ),
            None => {
                let c = self.initial_com;
                (c, c, Vector3::new(c.x, c.y, 0.0), Vector3::zeros(), (GRAVITY / c.z.max(0.1)).sqrt())
            }
        };
        let fb = self.feedback.update(
            &params.dcm,
            &dcm_feedback::Reference { dcm: dcm_ref, zmp: zmp_ref, com_acceleration: com_acc, omega },
            &estimate.com,
            &estimate.dcm,
            self.mass,
            dt,
        );
        let desired = WorldWrench { force: fb.force, moment: estimate.com.cross(&fb.force) };
        let feet = [
            Foot { pose: estimate.soles_pose[LEFT], x: self.sole_x, y: self.sole_y[LEFT] },
            Foot { pose: estimate.soles_pose[RIGHT], x: self.sole_x, y: self.sole_y[RIGHT] },
        ];
        let dist = match (estimate.contact[LEFT], estimate.contact[RIGHT]) {
            (true, false) => self.distribution.single_support(&params.distribution, &desired, &feet[LEFT], LEFT),
            (false, true) => self.distribution.single_support(&params.distribution, &desired, &feet[RIGHT], RIGHT),
            _ => self.distribution.double_support(&params.distribution, &desired, &feet, 0.5),
        };
        self.last = Intermediates {
            zmp_desired: fb.zmp,
            force_desired: fb.force,
            qp_optimal: dist.status == QpStatus::Optimal,
            qp_iterations: dist.iterations,
        };
        let mut desired_feet = [FootWrench::default(); 2];
        let mut measured_feet = [FootWrench::default(); 2];
        for f in [LEFT, RIGHT] {
            let inv = feet[f].pose.rotation.inverse();
            let (force, torque) = (inv * dist.feet[f].force, inv * dist.feet[f].moment);
            desired_feet[f] = FootWrench { fz: force.z, tau_x: torque.x, tau_y: torque.y };
            let (mf, mt) = estimate.sole_wrench[f];
            measured_feet[f] = FootWrench { fz: mf.z, tau_x: mt.x, tau_y: mt.y };
        }
        self.admittance.update(
            &params.admittance,
            &whole_body_admittance::Inputs {
                desired: desired_feet,
                measured: measured_feet,
                contact: estimate.contact,
                zmp_desired: fb.zmp,
                zmp_measured: estimate.zmp,
            },
            dt,
        );
        let mut targets = Targets {
            com: com_ref + Vector3::new(self.admittance.com_offset.x, self.admittance.com_offset.y, 0.0),
            feet: self.nominal_feet,
            pelvis: self.nominal_pelvis,
            chest: self.nominal_chest,
        };
        for f in [LEFT, RIGHT] {
            let r = self.admittance.foot_rotation[f];
            let nominal = self.nominal_feet[f];
            targets.feet[f] = Isometry3::from_parts(
                Translation3::from(nominal.translation.vector + Vector3::new(0.0, 0.0, self.admittance.foot_height[f])),
                nominal.rotation * UnitQuaternion::from_euler_angles(r.x, r.y, 0.0),
            );
        }
        let command = self.ik.step(model, &params.ik, &targets, dt);
        q.copy_from_slice(command);
    }
}
