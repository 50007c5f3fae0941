//! The 3D DCM stabilizer of the HRP-4 stair-climbing work (docs/design.md §5 steps 4-7), chaining
//! [`crate::dcm_feedback`], [`crate::wrench_distribution`], [`crate::whole_body_admittance`] and
//! [`crate::whole_body_ik`] on the observer's estimate ([`crate::anchor_estimate`]).
//!
//! Per cycle: the DCM feedback turns the DCM error into a desired ZMP and net force; the
//! distribution splits that wrench between the feet in contact; the admittance turns the gap
//! between desired and measured foot wrenches (and ZMP) into foot rotation, foot height and CoM
//! offsets; the IK moves the control model to the feet and CoM targets so offset, and its joint
//! angles are the command. Everything is allocated in [`DcmStabilizer::new`].

use std::fmt;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use robot_model::pendulum::lipm_omega;
use robot_model::pendulum::GRAVITY;
use robot_model::{Model, RobotConfig};
use rt_support::clock;
use shm_types::{PreviewSample, Telemetry, LEFT, RIGHT};

use crate::anchor_estimate::AnchorEstimate;
use crate::controller::{Controller, CycleInput};
use crate::dcm_feedback::{self, DcmFeedback};
use crate::dense_qp::QpStatus;
use crate::footstep_follower::FootState;
use crate::stiffness_probe::StiffnessProbe;
use crate::vhip_stabilizer;
use crate::whole_body_admittance::{self, FootWrench, WholeBodyAdmittance};
use crate::whole_body_ik::{Targets, WholeBodyIk};
use crate::wrench_distribution::{net_wrench, zmp_of, WorldWrench, WrenchDistribution};
use robot_model::stabilizer::AdmittanceParams;

/// Name of the chest link of the HRP-4 family, whose orientation the IK holds.
pub const CHEST_LINK: &str = "CHEST_Y_LINK";

/// All the parameters of the stabilizer (the robot configuration's `[stabilizer]` section).
pub use robot_model::stabilizer::StabilizerConfig as Params;

/// Intermediates of the last cycle (for telemetry).
#[derive(Debug, Clone, Copy, Default)]
pub struct Intermediates {
    /// Desired ZMP [m].
    pub zmp_desired: Vector3<f64>,
    /// ZMP of the distributed wrench [m] (inside the support area).
    pub zmp_distributed: Vector3<f64>,
    /// Desired net force [N].
    pub force_desired: Vector3<f64>,
    /// Status of the distribution QP.
    pub qp_optimal: bool,
    /// Iterations of the distribution QP.
    pub qp_iterations: u32,
    /// DCM error `xi - xi_ref`, horizontal [m].
    pub dcm_error: Vector2<f64>,
    /// Distributed foot wrenches in the sole frames, `[LEFT, RIGHT]`: (force, torque).
    pub foot_wrench: [(Vector3<f64>, Vector3<f64>); 2],
    /// Admittance offsets: foot rotations `[roll, pitch]`, foot heights, CoM (horizontal).
    pub foot_rotation: [Vector2<f64>; 2],
    /// Admittance foot height offsets [m].
    pub foot_height: [f64; 2],
    /// Admittance CoM offset [m].
    pub com_offset: Vector2<f64>,
    /// Compute time of the parts [ns]: feedback, distribution, admittance, IK.
    pub stage_ns: [u32; 4],
}

/// What a cycle follows.
#[derive(Debug, Clone, Copy, Default)]
pub struct Reference<'a> {
    /// The preview's sample; `None`: stand where the robot started.
    pub sample: Option<&'a PreviewSample>,
    /// Walking: the footstep follower's contacts and sole targets; `None`: standing on the
    /// measured contacts, soles where they started.
    pub feet: Option<&'a FootState>,
}

/// What a balance law sees in one cycle: the reference (the preview's sample, or standing where
/// the robot started) and the estimate.
pub struct LawInput<'a> {
    /// Reference CoM [m].
    pub com_ref: Vector3<f64>,
    /// Reference DCM [m].
    pub dcm_ref: Vector3<f64>,
    /// Reference ZMP [m].
    pub zmp_ref: Vector3<f64>,
    /// Reference CoM acceleration [m/s^2].
    pub com_acceleration: Vector3<f64>,
    /// Reference natural frequency [1/s].
    pub omega: f64,
    /// The preview's sample, `None` standing.
    pub sample: Option<&'a PreviewSample>,
    /// The state estimate.
    pub estimate: &'a AnchorEstimate,
    /// The robot's mass [kg].
    pub mass: f64,
    /// Control period [s].
    pub dt: f64,
}

/// A balance law: turns the DCM error into a desired ZMP and contact force; the rest of the
/// stabilizer (distribution, admittance, IK) is the same under every law. One file implements it
/// and one line of [`balance_law`] names it.
pub trait BalanceLaw: fmt::Debug {
    /// The desired ZMP, net force and DCM error of this cycle. Must not allocate.
    fn update(&mut self, params: &Params, input: &LawInput<'_>) -> dcm_feedback::Output;

    /// Offset of the CoM height target from the reference [m], for a law with a height strategy.
    fn height_offset(&self) -> f64 {
        0.0
    }
}

/// The registry of balance laws: the law `law` of the scenario's `stabilizer`.
pub fn balance_law(law: Law) -> Box<dyn BalanceLaw> {
    match law {
        Law::Dcm => Box::new(DcmFeedback::new()),
        Law::Vhip => Box::new(vhip_stabilizer::VhipLaw::default()),
    }
}

/// The balance laws of the scenarios' `stabilizer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    /// 3D DCM feedback (docs/design.md §5 step 4).
    Dcm,
    /// 4D DCM of the VHIP, least-squares pole placement ([`crate::vhip_stabilizer`]).
    Vhip,
}

/// The stabilizer and its control model.
#[derive(Debug)]
pub struct DcmStabilizer {
    law: Box<dyn BalanceLaw>,
    distribution: WrenchDistribution,
    admittance: WholeBodyAdmittance,
    /// Measures the legs' stiffness standing at start; scales the force-difference admittances.
    probe: StiffnessProbe,
    ik: WholeBodyIk,
    nominal_feet: [Isometry3<f64>; 2],
    /// Pelvis and chest orientations of the standing posture, relative to the stance's yaw.
    nominal_pelvis: UnitQuaternion<f64>,
    nominal_chest: UnitQuaternion<f64>,
    /// Yaw of the initial stance (the mean yaw of the soles).
    stance_yaw: UnitQuaternion<f64>,
    initial_com: Vector3<f64>,
    mass: f64,
    /// The reference's left-foot ratio of the previous cycle (walking).
    previous_left_foot_ratio: Option<f64>,
    /// Intermediates of the last cycle.
    pub last: Intermediates,
}

/// Mean yaw of two sole poses, wrapped [rad].
fn mean_yaw(soles: &[Isometry3<f64>; 2]) -> f64 {
    let (l, r) = (soles[LEFT].rotation.euler_angles().2, soles[RIGHT].rotation.euler_angles().2);
    r + 0.5 * robot_model::stance::wrap_angle(l - r)
}

impl DcmStabilizer {
    /// A stabilizer whose control model starts at the estimate of the first frame.
    pub fn new(model: &Model, config: &RobotConfig, estimate: &AnchorEstimate, q: &[f64]) -> Option<Self> {
        Self::with_law(Law::Dcm, model, config, estimate, q)
    }

    /// A stabilizer with the balance law `law` ([`balance_law`]).
    pub fn with_law(
        law: Law,
        model: &Model,
        config: &RobotConfig,
        estimate: &AnchorEstimate,
        q: &[f64],
    ) -> Option<Self> {
        Self::with_balance_law(balance_law(law), model, config, estimate, q)
    }

    /// A stabilizer with the balance law `law`, any implementation of [`BalanceLaw`].
    pub fn with_balance_law(
        law: Box<dyn BalanceLaw>,
        model: &Model,
        config: &RobotConfig,
        estimate: &AnchorEstimate,
        q: &[f64],
    ) -> Option<Self> {
        let mut ik = WholeBodyIk::new(model, config, CHEST_LINK, estimate.base, q)?;
        let (com, feet, pelvis, chest) = ik.current(model);
        let stance_yaw = UnitQuaternion::from_euler_angles(0.0, 0.0, mean_yaw(&feet));
        Some(Self {
            law,
            distribution: WrenchDistribution::new(),
            admittance: WholeBodyAdmittance::new(),
            probe: StiffnessProbe::new(),
            ik,
            nominal_feet: feet,
            nominal_pelvis: stance_yaw.inverse() * pelvis,
            nominal_chest: stance_yaw.inverse() * chest,
            stance_yaw,
            initial_com: com,
            mass: model.total_mass,
            previous_left_foot_ratio: None,
            last: Intermediates::default(),
        })
    }

    /// The stiffness probe (its state for the summary).
    pub fn stiffness_probe(&self) -> crate::stiffness_probe::ProbeState {
        self.probe.state()
    }

    /// After a cycle's command is out: prepares the next cycle's whole-body IK step for the
    /// control model as this one left it ([`WholeBodyIk::prepare`]). Allocation-free.
    pub fn prepare_next(&mut self, model: &Model, params: &Params) {
        self.ik.prepare(model, &params.ik);
    }

    /// One cycle: writes the joint command into `q`. Allocation-free.
    pub fn process(
        &mut self,
        model: &Model,
        params: &Params,
        estimate: &AnchorEstimate,
        reference: &Reference<'_>,
        dt: f64,
        q: &mut [f64],
    ) {
        let (reference, walking) = (reference.sample, reference.feet);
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
                (c, c, Vector3::new(c.x, c.y, 0.0), Vector3::zeros(), lipm_omega(c.z.max(0.1)))
            }
        };
        let t0 = clock::monotonic_ns();
        let input = LawInput {
            com_ref,
            dcm_ref,
            zmp_ref,
            com_acceleration: com_acc,
            omega,
            sample: reference,
            estimate,
            mass: self.mass,
            dt,
        };
        let fb = self.law.update(params, &input);
        let t1 = clock::monotonic_ns();
        let desired = WorldWrench { force: fb.force, moment: estimate.com.cross(&fb.force) };
        let feet = &estimate.feet;
        // Walking: the feet the footstep follower puts the robot on; standing: those measured.
        let contact = walking.map_or(estimate.contact, |w| w.contact);
        let left_foot_ratio = walking.map_or(0.5, |w| w.left_foot_ratio);
        // A walking double support moving the weight: the ratio changes from cycle to cycle.
        let previous = std::mem::replace(&mut self.previous_left_foot_ratio, walking.map(|w| w.left_foot_ratio));
        let transfer = contact[LEFT]
            && contact[RIGHT]
            && (walking.is_some_and(|w| w.holding_liftoff)
                || previous.zip(walking).is_some_and(|(p, w)| (w.left_foot_ratio - p).abs() > 1e-9));
        let dist = match (contact[LEFT], contact[RIGHT]) {
            (true, false) => self.distribution.single_support(&params.distribution, &desired, &feet[LEFT], LEFT),
            (false, true) => self.distribution.single_support(&params.distribution, &desired, &feet[RIGHT], RIGHT),
            _ => self.distribution.double_support(&params.distribution, &desired, feet, left_foot_ratio),
        };
        // ZMP of the distributed wrench, on the plane of the soles in contact.
        let net = net_wrench(&dist, feet);
        let zmp_distributed = if net.force.z > 1.0 { zmp_of(&net, estimate.support_height) } else { fb.zmp };
        let t2 = clock::monotonic_ns();
        let mut desired_feet = [FootWrench::default(); 2];
        let mut measured_feet = [FootWrench::default(); 2];
        for f in [LEFT, RIGHT] {
            let inv = feet[f].pose.rotation.inverse();
            let (force, torque) = (inv * dist.feet[f].force, inv * dist.feet[f].moment);
            desired_feet[f] = FootWrench { fz: force.z, tau_x: torque.x, tau_y: torque.y };
            self.last.foot_wrench[f] = (force, torque);
            let (mf, mt) = estimate.sole_wrench[f];
            measured_feet[f] = FootWrench { fz: mf.z, tau_x: mt.x, tau_y: mt.y };
        }
        // Standing at start the probe holds a height difference between the feet and the
        // force-difference loop waits (the CoP damping runs); then the loops run with the
        // admittances the measured stiffness allows.
        let loaded = |f: usize| contact[f] && measured_feet[f].fz > 0.1 * self.mass * GRAVITY;
        let quiet = loaded(LEFT) && loaded(RIGHT) && !transfer;
        let probing = self.probe.step(&params.admittance, measured_feet[LEFT].fz - measured_feet[RIGHT].fz, quiet);
        let adapted = self.probe.adapt(&params.admittance);
        let admittance =
            if probing.is_some() { AdmittanceParams { force_difference: false, ..adapted } } else { adapted };
        self.admittance.update(
            &admittance,
            &whole_body_admittance::Inputs {
                desired: desired_feet,
                measured: measured_feet,
                contact,
                zmp_desired: zmp_distributed,
                zmp_measured: estimate.zmp,
                transfer,
            },
            dt,
        );
        if let Some(difference) = probing {
            self.admittance.foot_height = [-0.5 * difference, 0.5 * difference];
        }
        let t3 = clock::monotonic_ns();
        // Walking: the soles where the follower puts them, the pelvis and chest turned with the
        // mean yaw of the feet.
        let (mut feet_targets, yaw) = match walking {
            Some(w) => (w.targets, UnitQuaternion::from_euler_angles(0.0, 0.0, mean_yaw(&w.targets))),
            None => (self.nominal_feet, self.stance_yaw),
        };
        // A plan's torso pitch, about the robot's lateral axis.
        let torso_pitch = reference.map_or(0.0, |s| s.torso_pitch);
        let chest = if torso_pitch == 0.0 {
            yaw * self.nominal_chest
        } else {
            yaw * UnitQuaternion::from_euler_angles(0.0, torso_pitch, 0.0) * self.nominal_chest
        };
        // Single support: the admittance tilts the support foot's target while the real sole
        // stays flat, which tilts the whole control model about that sole; the swing foot's
        // target gets the same rigid motion, so that it lands where planned on the real ground.
        if let (Some(_), [true, false] | [false, true]) = (walking, contact) {
            let (support, swing) = if contact[LEFT] { (LEFT, RIGHT) } else { (RIGHT, LEFT) };
            let r = self.admittance.foot_rotation[support];
            let sole = feet_targets[support];
            let tilt = sole
                * Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(r.x, r.y, 0.0))
                * sole.inverse();
            feet_targets[swing] = tilt * feet_targets[swing];
        }
        // The control model's frame differs from the world by the servo errors and slips of the
        // steps so far (a yaw and a horizontal translation).
        let frame_offset = walking.map_or(Isometry3::identity(), |w| w.offset);
        // The reference is the real CoM's; the model's target is it less the calibrated offset.
        let com_offset =
            Vector3::new(self.admittance.com_offset.x, self.admittance.com_offset.y, self.law.height_offset())
                - estimate.com_offset();
        let mut targets = Targets {
            com: (frame_offset * nalgebra::Point3::from(com_ref + com_offset)).coords,
            com_velocity: frame_offset.rotation * reference.map_or(Vector3::zeros(), |s| Vector3::from(s.com_velocity)),
            feet: feet_targets,
            pelvis: yaw * self.nominal_pelvis,
            chest,
        };
        for f in [LEFT, RIGHT] {
            let r = self.admittance.foot_rotation[f];
            let nominal = feet_targets[f];
            targets.feet[f] = Isometry3::from_parts(
                Translation3::from(nominal.translation.vector + Vector3::new(0.0, 0.0, self.admittance.foot_height[f])),
                nominal.rotation * UnitQuaternion::from_euler_angles(r.x, r.y, 0.0),
            );
        }
        if let Some(rebase) = walking.and_then(|w| w.rebase) {
            // The follower re-based its frame on the world: the control model moves with it.
            self.ik.base = rebase * self.ik.base;
        }
        let command = self.ik.step(model, &params.ik, &targets, dt);
        q.copy_from_slice(command);
        let t4 = clock::monotonic_ns();
        let last = &mut self.last;
        last.zmp_desired = fb.zmp;
        last.zmp_distributed = zmp_distributed;
        last.force_desired = fb.force;
        last.qp_optimal = dist.status == QpStatus::Optimal;
        last.qp_iterations = dist.iterations;
        last.dcm_error = fb.dcm_error;
        last.foot_rotation = self.admittance.foot_rotation;
        last.foot_height = self.admittance.foot_height;
        last.com_offset = self.admittance.com_offset;
        last.stage_ns = [t1 - t0, t2 - t1, t3 - t2, t4 - t3].map(|ns| ns.min(u64::from(u32::MAX)) as u32);
    }
}

/// The stabilizer as the rt-loop's [`Controller`]: with its parameters and its balance law, both
/// chosen at start.
pub struct ConfiguredStabilizer {
    stabilizer: DcmStabilizer,
    params: Params,
}

impl ConfiguredStabilizer {
    /// The stabilizer with the balance law `law` and the parameters `params`
    /// ([`DcmStabilizer::with_law`]).
    pub fn new(
        law: Law,
        model: &Model,
        config: &RobotConfig,
        estimate: &AnchorEstimate,
        q: &[f64],
        params: Params,
    ) -> Option<Self> {
        Some(Self { stabilizer: DcmStabilizer::with_law(law, model, config, estimate, q)?, params })
    }
}

impl Controller for ConfiguredStabilizer {
    fn process(&mut self, input: &CycleInput<'_>, q: &mut [f64]) {
        let reference = Reference { sample: input.reference, feet: input.feet };
        self.stabilizer.process(input.model, &self.params, input.estimate, &reference, input.dt, q);
    }

    fn dcm_error(&self) -> Option<Vector2<f64>> {
        Some(self.stabilizer.last.dcm_error)
    }

    fn balances(&self) -> bool {
        true
    }

    fn postprocess(&self, t: &mut Telemetry) {
        let l = &self.stabilizer.last;
        t.zmp_desired = l.zmp_desired.into();
        t.zmp_distributed = l.zmp_distributed.into();
        t.force_desired = l.force_desired.into();
        t.qp_iterations = l.qp_iterations;
        t.qp_optimal = u32::from(l.qp_optimal);
        for f in [LEFT, RIGHT] {
            t.foot_wrench_desired[f] =
                shm_types::Wrench { force: l.foot_wrench[f].0.into(), torque: l.foot_wrench[f].1.into() };
            t.foot_rotation_offset[f] = l.foot_rotation[f].into();
        }
        t.foot_height_offset = l.foot_height;
        t.com_offset = l.com_offset.into();
        t.stabilizer_ns = l.stage_ns;
    }

    fn prepare_next(&mut self, model: &Model) {
        self.stabilizer.prepare_next(model, &self.params);
    }

    fn stiffness_probe(&self) -> Option<crate::stiffness_probe::ProbeState> {
        Some(self.stabilizer.stiffness_probe())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The robot standing still in half-sitting (a synthetic frame: upright, half the weight on
    /// each foot), its estimate, and a standing reference sample at its CoM.
    struct Standing {
        config: RobotConfig,
        model: Model,
        frame: shm_types::SensorFrame,
        q: Vec<f64>,
        estimate: AnchorEstimate,
        sample: PreviewSample,
    }

    fn standing() -> Standing {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let (mut frame, q) = crate::anchor_estimate::half_sitting_frame(&model, &config);
        frame.imu.linear_acceleration = [0.0, 0.0, GRAVITY];
        for f in [LEFT, RIGHT] {
            frame.foot_wrench[f].force = [0.0, 0.0, 0.5 * model.total_mass * GRAVITY];
        }
        let mut estimate = AnchorEstimate::new(&model, &config);
        estimate.update(&model, &frame);
        let mut sample = PreviewSample::zeroed();
        let c = estimate.com;
        sample.com = c.into();
        sample.dcm = c.into();
        sample.zmp = [c.x, c.y, 0.0];
        sample.omega = lipm_omega(c.z);
        sample.lambda = sample.omega * sample.omega;
        Standing { config, model, frame, q, estimate, sample }
    }

    /// The control model's chest pitch relative to its start after 1 s of cycles with the robot
    /// standing still in half-sitting (a synthetic frame: upright, half the weight on each
    /// foot), following a standing reference sample whose `torso_pitch` is `pitch`.
    fn chest_pitch_after_one_second(pitch: f64) -> f64 {
        let Standing { config, model, frame, q, mut estimate, mut sample } = standing();
        let mut stabilizer = DcmStabilizer::new(&model, &config, &estimate, &q).unwrap();
        let start = stabilizer.ik.current(&model).3;
        sample.torso_pitch = pitch;
        let mut command = q.clone();
        for _ in 0..200 {
            estimate.update(&model, &frame);
            let reference = Reference { sample: Some(&sample), feet: None };
            stabilizer.process(&model, &config.stabilizer, &estimate, &reference, 0.005, &mut command);
        }
        let chest = stabilizer.ik.current(&model).3;
        (start.inverse() * chest).euler_angles().1
    }

    #[test]
    fn a_plans_torso_pitch_pitches_the_chest_forward_about_the_lateral_axis() {
        let none = chest_pitch_after_one_second(0.0);
        let pitched = chest_pitch_after_one_second(0.2);
        assert!(none.abs() < 0.01, "the standing chest stays: {none}");
        assert!((pitched - 0.2).abs() < 0.05, "the chest follows the plan's 0.2 rad: {pitched}");
    }

    /// A toy balance law, as a user would add one: the reference ZMP and the weight, no feedback;
    /// it counts its cycles.
    #[derive(Debug)]
    struct NoFeedback {
        cycles: std::rc::Rc<std::cell::Cell<u32>>,
    }

    impl BalanceLaw for NoFeedback {
        fn update(&mut self, _params: &Params, input: &LawInput<'_>) -> dcm_feedback::Output {
            self.cycles.set(self.cycles.get() + 1);
            dcm_feedback::Output {
                zmp: input.zmp_ref,
                force: Vector3::new(0.0, 0.0, input.mass * GRAVITY),
                dcm_error: Vector2::new(0.25, -0.5),
                dcm_average_error: Vector2::zeros(),
            }
        }
    }

    #[test]
    fn a_balance_law_of_ones_own_plugs_into_the_stabilizer_through_the_trait() {
        let Standing { config, model, q, estimate, mut sample, .. } = standing();
        let cycles = std::rc::Rc::new(std::cell::Cell::new(0));
        let law = Box::new(NoFeedback { cycles: cycles.clone() });
        let mut stabilizer = DcmStabilizer::with_balance_law(law, &model, &config, &estimate, &q).unwrap();
        let c = estimate.com;
        sample.zmp[0] += 0.01;
        let mut command = q.clone();
        for _ in 0..10 {
            let reference = Reference { sample: Some(&sample), feet: None };
            stabilizer.process(&model, &config.stabilizer, &estimate, &reference, 0.005, &mut command);
        }
        assert_eq!(cycles.get(), 10);
        // The law's outputs are the stabilizer's: its ZMP and DCM error, through the same
        // distribution, admittance and IK as the shipped laws.
        assert_eq!(stabilizer.last.zmp_desired, Vector3::new(c.x + 0.01, c.y, 0.0));
        assert_eq!(stabilizer.last.dcm_error, Vector2::new(0.25, -0.5));
        assert!((stabilizer.last.force_desired.z - model.total_mass * GRAVITY).abs() < 1e-9);
        assert!(command.iter().all(|x| x.is_finite()));
    }
}
