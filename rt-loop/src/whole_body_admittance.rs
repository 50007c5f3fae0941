//! Whole-body admittance control (docs/design.md §5 step 6): how a position-controlled robot realises the
//! distributed foot wrenches. Three parts, each can be switched off:
//!
//! * **Foot CoP damping**: each foot in contact rotates (roll, pitch in its sole frame) at
//!   `omega = -A_cop (tau_d - tau_m)`, capped at `max_ankle_velocity`; pitching the toes down
//!   moves the centre of pressure forward, so the measured torque `tau_m` converges to `tau_d`.
//! * **Foot force difference**: the foot that needs more normal force is lowered, the other
//!   raised: `dz_L/dt = -A_dfz/2 (dfz_d - dfz_m) - vdc`, `dz_R/dt = +A_dfz/2 (...) - vdc`, with
//!   `dfz = f_Lz - f_Rz` and the vertical drift compensation `vdc = omega_vdc (z_L + z_R)/2`
//!   keeping the mean foot offset at zero.
//! * **CoM admittance**: the CoM target is accelerated by `cdd = A_c (z_m - z_d)`, where `z_d`
//!   is the ZMP of the *distributed* wrench (inside the support area, unlike the DCM feedback's
//!   ZMP, which may lie outside it), as the HRP-4 stair-climbing controller does; the offset is
//!   pulled back to zero by a critically damped spring (`com_offset_frequency`, the CoM task's
//!   stiffness), so that it is a transient acceleration, not an integrator, and saturated. The
//!   stair-climbing talk's A_c = 20 Hz^2 keeps the measured ZMP off the support edge.
//!
//! Conventions: torques are those the ground exerts on each foot, in its sole frame
//! (`tau_y = -CoP_x f_z`, `tau_x = CoP_y f_z`); a positive pitch offset turns the toes down, a
//! positive roll offset lifts the sole's +y edge. References: S. Kajita et al., "Biped walking
//! stabilization based on linear inverted pendulum tracking", IROS 2010; S. Caron et al., "Stair
//! climbing stabilization of the HRP-4 humanoid robot using whole-body admittance control",
//! ICRA 2019.

use nalgebra::{Vector2, Vector3};

pub use robot_model::stabilizer::AdmittanceParams as Params;

/// Largest per-cycle gain `g` for which the delayed integral loop `e[k+1] = e[k] - g e[k-d]`
/// converges: `2 sin(pi / (2 (2d + 1)))` (2 without delay, 1 with one cycle, 0.618 with two, 0.445
/// with three). Each admittance loop is of this form: the force-difference loop's `g` is
/// `A_dfz k dt` on legs of vertical stiffness `k` [N/m], the CoP loop's `A_cop k_rot dt` on an
/// ankle-and-sole rotational stiffness `k_rot` [N m/rad], and `d` is the sensor latency plus the
/// servo's lag, in cycles (docs/robustness.md).
pub fn max_stable_loop_gain(delay_cycles: u32) -> f64 {
    let d = f64::from(delay_cycles);
    2.0 * (std::f64::consts::PI / (2.0 * (2.0 * d + 1.0))).sin()
}

/// Foot wrench components the admittance uses, in the sole frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FootWrench {
    /// Normal force [N].
    pub fz: f64,
    /// Torque about the sole's x axis [N m].
    pub tau_x: f64,
    /// Torque about the sole's y axis [N m].
    pub tau_y: f64,
}

/// Inputs of one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// Desired foot wrenches (from the distribution), `[LEFT, RIGHT]`.
    pub desired: [FootWrench; 2],
    /// Measured foot wrenches, `[LEFT, RIGHT]`.
    pub measured: [FootWrench; 2],
    /// Feet in contact.
    pub contact: [bool; 2],
    /// ZMP of the distributed wrench [m].
    pub zmp_desired: Vector3<f64>,
    /// Measured ZMP [m].
    pub zmp_measured: Vector3<f64>,
    /// The reference moves the weight from one foot to the other (a walking double support):
    /// the force difference is controlled with `dfz_transfer_admittance`.
    pub transfer: bool,
}

/// State and outputs: offsets to add to the IK targets.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WholeBodyAdmittance {
    /// Foot rotation offsets `[roll, pitch]` in each sole frame, `[LEFT, RIGHT]` [rad].
    pub foot_rotation: [Vector2<f64>; 2],
    /// Foot height offsets, `[LEFT, RIGHT]` [m].
    pub foot_height: [f64; 2],
    /// CoM target offset, horizontal [m].
    pub com_offset: Vector2<f64>,
    /// Its velocity [m/s].
    pub com_offset_velocity: Vector2<f64>,
}

impl WholeBodyAdmittance {
    /// Zero offsets.
    pub fn new() -> Self {
        Self::default()
    }

    /// One update of `dt` [s]. Allocation-free.
    pub fn update(&mut self, params: &Params, inputs: &Inputs, dt: f64) {
        // Foot CoP damping; a foot in the air returns to its nominal orientation.
        for f in 0..2 {
            let rotation = &mut self.foot_rotation[f];
            if params.cop_damping && inputs.contact[f] {
                let err = Vector2::new(
                    inputs.desired[f].tau_x - inputs.measured[f].tau_x,
                    inputs.desired[f].tau_y - inputs.measured[f].tau_y,
                );
                let cap = params.max_ankle_velocity;
                let omega = Vector2::new(
                    (-params.cop_admittance[0] * err.x).clamp(-cap, cap),
                    (-params.cop_admittance[1] * err.y).clamp(-cap, cap),
                );
                *rotation += omega * dt;
            } else {
                *rotation *= 1.0 - (dt * 5.0).min(1.0);
            }
            let bound = params.max_foot_rotation;
            *rotation = rotation.map(|v| v.clamp(-bound, bound));
        }
        // Foot force difference with vertical drift compensation.
        if params.force_difference && inputs.contact[0] && inputs.contact[1] {
            let dfz_d = inputs.desired[0].fz - inputs.desired[1].fz;
            let dfz_m = inputs.measured[0].fz - inputs.measured[1].fz;
            let gain = if inputs.transfer { params.dfz_transfer_admittance } else { params.dfz_admittance };
            let dz = gain * (dfz_d - dfz_m);
            let vdc = params.vdc_frequency * (self.foot_height[0] + self.foot_height[1]) / 2.0;
            self.foot_height[0] += (-0.5 * dz - vdc) * dt;
            self.foot_height[1] += (0.5 * dz - vdc) * dt;
        } else {
            for h in &mut self.foot_height {
                *h *= 1.0 - (params.vdc_frequency * dt).min(1.0);
            }
        }
        let bound = params.max_foot_height;
        self.foot_height = self.foot_height.map(|v| v.clamp(-bound, bound));
        // CoM admittance.
        if params.com_admittance {
            let err = Vector2::new(
                inputs.zmp_measured.x - inputs.zmp_desired.x,
                inputs.zmp_measured.y - inputs.zmp_desired.y,
            );
            let w = 2.0 * std::f64::consts::PI * params.com_offset_frequency;
            let acc = Vector2::new(params.com_admittance_gain[0] * err.x, params.com_admittance_gain[1] * err.y)
                - self.com_offset * (w * w)
                - self.com_offset_velocity * (2.0 * w);
            self.com_offset_velocity += acc * dt;
            self.com_offset += self.com_offset_velocity * dt;
            let bound = params.max_com_offset;
            if self.com_offset.norm() > bound {
                self.com_offset *= bound / self.com_offset.norm();
                self.com_offset_velocity = Vector2::zeros();
            }
        } else {
            self.com_offset = Vector2::zeros();
            self.com_offset_velocity = Vector2::zeros();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;

    fn inputs(desired: [FootWrench; 2], measured: [FootWrench; 2]) -> Inputs {
        Inputs {
            desired,
            measured,
            contact: [true, true],
            zmp_desired: Vector3::zeros(),
            zmp_measured: Vector3::zeros(),
            transfer: false,
        }
    }

    #[test]
    fn cop_damping_brings_the_measured_torque_to_the_desired_one_on_a_compliant_contact() {
        // Contact model: pitching the toes down by theta moves the CoP forward, tau_y = tau0 - k theta.
        let params = Params { force_difference: false, com_admittance: false, ..Params::hrp4_defaults() };
        let (k, tau0, tau_d) = (2000.0, -2.0, -6.0);
        let mut adm = WholeBodyAdmittance::new();
        let mut tau = tau0;
        for _ in 0..400 {
            let desired = FootWrench { fz: 200.0, tau_x: 0.0, tau_y: tau_d };
            let measured = FootWrench { fz: 200.0, tau_x: 0.0, tau_y: tau };
            adm.update(&params, &inputs([desired, desired], [measured, measured]), DT);
            tau = tau0 - k * adm.foot_rotation[0].y;
        }
        assert!((tau - tau_d).abs() < 1e-3, "tau {tau} vs {tau_d}");
        assert!(adm.foot_rotation[0].y > 0.0, "the toes went down to move the CoP forward");
    }

    #[test]
    fn the_ankle_velocity_is_capped() {
        let params = Params::hrp4_defaults();
        let mut adm = WholeBodyAdmittance::new();
        let big = FootWrench { fz: 200.0, tau_x: 500.0, tau_y: -500.0 };
        adm.update(&params, &inputs([big, big], [FootWrench::default(); 2]), DT);
        assert!(
            (adm.foot_rotation[0].x.abs() - 0.2 * DT).abs() < 1e-12
                && (adm.foot_rotation[0].y.abs() - 0.2 * DT).abs() < 1e-12
        );
    }

    /// Runs the force-difference loop on a contact model where lowering a foot by h adds k h of
    /// normal force (legs of stiffness `k` [N/m], no lag), in a weight transfer or not; returns
    /// the final force difference and foot heights.
    fn force_difference_loop(params: &Params, k: f64, transfer: bool, cycles: usize) -> (f64, [f64; 2]) {
        let f0 = [260.0, 160.0];
        let mut adm = WholeBodyAdmittance::new();
        let mut f = f0;
        for _ in 0..cycles {
            let desired =
                [FootWrench { fz: 190.0, ..Default::default() }, FootWrench { fz: 230.0, ..Default::default() }];
            let measured =
                [FootWrench { fz: f[0], ..Default::default() }, FootWrench { fz: f[1], ..Default::default() }];
            adm.update(params, &Inputs { transfer, ..inputs(desired, measured) }, DT);
            f = [f0[0] - k * adm.foot_height[0], f0[1] - k * adm.foot_height[1]];
        }
        (f[0] - f[1], adm.foot_height)
    }

    #[test]
    fn the_force_difference_converges_and_the_mean_height_returns_to_zero() {
        let params = Params { cop_damping: false, com_admittance: false, ..Params::hrp4_defaults() };
        // The loop's rate is the admittance times k; per 5 ms cycle the error is multiplied by
        // 1 - admittance k DT. Legs of the simulated ones' order (1e5 N/m: 0.95 standing with
        // 1e-4, 0.7 in a transfer with 6e-4) and a quarter of that stiffness.
        for k in [2.5e4, 1e5] {
            for transfer in [false, true] {
                let (dfz, h) = force_difference_loop(&params, k, transfer, 4000);
                assert!((dfz - -40.0).abs() < 0.5, "k {k}, transfer {transfer}: dfz {dfz} vs -40");
                assert!((h[0] + h[1]).abs() < 1e-6, "k {k}: mean height kept at zero");
            }
        }
        // The transfer's admittance is the faster: after 10 cycles on the soft legs each error
        // has been multiplied by (1 - A k DT)^10.
        let k = 2.5e4;
        let (slow, _) = force_difference_loop(&params, k, false, 10);
        let (fast, _) = force_difference_loop(&params, k, true, 10);
        let expected =
            ((1.0 - params.dfz_transfer_admittance * k * DT) / (1.0 - params.dfz_admittance * k * DT)).powi(10);
        let ratio = (fast - -40.0) / (slow - -40.0);
        assert!(
            ratio < 1.0 && (ratio - expected).abs() < 1e-9,
            "transfer {fast}, standing {slow}: {ratio} vs {expected}"
        );
    }

    #[test]
    fn the_force_difference_loop_is_unstable_on_legs_too_stiff_for_its_admittance() {
        // Past admittance k DT = 2 the loop diverges (held only by the height bound): the reason
        // the robot's scenario (deploy/scenario.toml) starts its transfers from 1e-4 m/(N s).
        let params = Params { cop_damping: false, com_admittance: false, ..Params::hrp4_defaults() };
        let stiff = 3.0 / (params.dfz_transfer_admittance * DT);
        let (dfz, h) = force_difference_loop(&params, stiff, true, 400);
        assert!((dfz - -40.0).abs() > 100.0, "diverged: dfz {dfz}");
        assert!(h.iter().any(|v| (v.abs() - params.max_foot_height).abs() < 1e-12), "{h:?}");
        let robot = Params { dfz_transfer_admittance: 1e-4, ..params };
        let (dfz, _) = force_difference_loop(&robot, stiff, true, 4000);
        assert!((dfz - -40.0).abs() < 0.5, "1e-4 on the same legs: {dfz}");
    }

    #[test]
    fn the_com_admittance_moves_the_com_with_a_zmp_error_and_only_then() {
        let params =
            Params { cop_damping: false, force_difference: false, com_admittance: true, ..Params::hrp4_defaults() };
        let mut adm = WholeBodyAdmittance::new();
        let mut i = inputs([FootWrench::default(); 2], [FootWrench::default(); 2]);
        for _ in 0..100 {
            adm.update(&params, &i, DT);
        }
        assert_eq!(adm.com_offset, Vector2::zeros());
        i.zmp_measured = Vector3::new(0.01, -0.005, 0.0);
        for _ in 0..20 {
            adm.update(&params, &i, DT);
        }
        assert!(adm.com_offset.x > 0.0 && adm.com_offset.y < 0.0, "{:?}", adm.com_offset);
        for _ in 0..10_000 {
            adm.update(&params, &i, DT);
        }
        assert!(adm.com_offset.norm() <= params.max_com_offset + 1e-12);
        let off = Params { com_admittance: false, ..params };
        adm.update(&off, &i, DT);
        assert_eq!(adm.com_offset, Vector2::zeros(), "switched off, no offset");
    }

    #[test]
    fn the_com_offset_settles_at_the_spring_balance_and_returns_to_zero_without_overshoot() {
        let params =
            Params { cop_damping: false, force_difference: false, com_admittance: true, ..Params::hrp4_defaults() };
        let mut adm = WholeBodyAdmittance::new();
        let mut i = inputs([FootWrench::default(); 2], [FootWrench::default(); 2]);
        i.zmp_measured = Vector3::new(0.01, 0.0, 0.0);
        for _ in 0..2000 {
            adm.update(&params, &i, DT);
        }
        // Balance of A_c e = w^2 x.
        let w = 2.0 * std::f64::consts::PI * params.com_offset_frequency;
        let expected = params.com_admittance_gain[0] * 0.01 / (w * w);
        assert!((adm.com_offset.x - expected).abs() < 1e-6, "{} vs {expected}", adm.com_offset.x);
        i.zmp_measured = Vector3::zeros();
        let mut previous = adm.com_offset.x;
        for _ in 0..2000 {
            adm.update(&params, &i, DT);
            assert!(adm.com_offset.x >= -1e-12, "critically damped: no overshoot ({})", adm.com_offset.x);
            assert!(adm.com_offset.x <= previous + 1e-15, "monotonic return");
            previous = adm.com_offset.x;
        }
        assert!(adm.com_offset.x.abs() < 1e-6);
    }

    /// The delayed loop `e[k+1] = e[k] - g e[k-d]` run for `cycles` from `e = 1`; the largest
    /// |e| of the last 100 cycles.
    fn delayed_loop(g: f64, d: usize, cycles: usize) -> f64 {
        let mut e = vec![1.0; d + 1];
        for _ in 0..cycles {
            let next = e[e.len() - 1] - g * e[e.len() - 1 - d];
            e.push(next);
        }
        e[e.len() - 100..].iter().fold(0.0, |m: f64, v| m.max(v.abs()))
    }

    #[test]
    fn the_delayed_loop_converges_below_its_gain_bound_and_diverges_above_it() {
        for d in 0..=4u32 {
            let bound = max_stable_loop_gain(d);
            let below = delayed_loop(0.95 * bound, d as usize, 4000);
            let above = delayed_loop(1.05 * bound, d as usize, 4000);
            assert!(below < 1e-2, "d {d}: g {} converges ({below})", 0.95 * bound);
            assert!(above > 1.0, "d {d}: g {} diverges ({above})", 1.05 * bound);
        }
        // The figures quoted in docs/robustness.md.
        assert!((max_stable_loop_gain(1) - 1.0).abs() < 1e-12);
        assert!((max_stable_loop_gain(2) - 0.618).abs() < 1e-3);
    }

    #[test]
    fn the_former_transfer_admittance_was_past_the_bound_with_one_cycle_of_latency_and_the_default_is_not() {
        // The worst corner the sweep found for the force-difference loop: the former walking
        // transfer admittance, 3e-3 m/(N s), on legs of 1e5 N/m (the simulated ones' order) has
        // g = 1.5, stable without latency (bound 2) and not with one cycle (bound 1): the 10 Hz
        // force oscillation of the double supports at latency 1.
        let former = 3e-3 * 1e5 * DT;
        assert!(former < max_stable_loop_gain(0) && former > max_stable_loop_gain(1), "g {former}");
        assert!(delayed_loop(former, 1, 2000) > 1.0 && delayed_loop(former, 0, 2000) < 1e-2);
        // The default keeps a margin of 2 on the same legs with two cycles of latency.
        let g = Params::hrp4_defaults().dfz_transfer_admittance * 1e5 * DT;
        assert!(2.0 * g < max_stable_loop_gain(2), "g {g}");
        assert!(delayed_loop(g, 2, 2000) < 1e-2);
    }
}
