//! Parameters of the rt-loop's stabilizer: the `[stabilizer]` section of the robot configuration
//! (docs/design.md §5), one table per stage. Every key is optional; an omitted key takes the HRP-4 value
//! given here. A scenario may override any of them for one run in its `[tuning]` section (same
//! layout), which is how the CoM admittance is switched on and off in the Figure 1 scenarios.
//!
//! The rt-loop's stages use these types as their parameters, so that there is one definition of
//! each gain, its unit, its default and its allowed range.

use serde::{Deserialize, Serialize};

use crate::config::{check_range, ConfigError};

/// `[stabilizer.dcm]`: DCM feedback (docs/design.md §5 step 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DcmFeedbackParams {
    /// Proportional gain `kp` (dimensionless; the DCM error decays at rate `kp` [1/s]).
    pub kp: f64,
    /// Integral gain `ki` [1/s].
    pub ki: f64,
    /// Derivative gain `kd` [s].
    pub kd: f64,
    /// Time constant of the error's moving average [s].
    pub integrator_time_constant: f64,
    /// Bound on each component of the moving average [m].
    pub integrator_saturation: f64,
    /// Cut-off of the derivative's low-pass filter [Hz].
    pub derivative_cutoff_hz: f64,
    /// Calibrate the CoM standing at start: measure where the real CoM is relative to the control
    /// model's from the ZMP, and balance the real one (`rt-loop/src/com_calibration.rs`,
    /// docs/robustness.md).
    pub com_calibration: bool,
    /// Largest CoM offset the calibration accepts, each horizontal axis [m]; a larger one is
    /// refused (a sensor fault, not a model error) and nothing is corrected.
    pub max_com_calibration: f64,
}

impl DcmFeedbackParams {
    /// The HRP-4 stair-climbing stabilizer's gains (docs/design.md §5).
    pub fn hrp4_defaults() -> Self {
        Self {
            kp: 5.0,
            ki: 10.0,
            kd: 0.0,
            integrator_time_constant: 10.0,
            integrator_saturation: 0.05,
            derivative_cutoff_hz: 10.0,
            com_calibration: true,
            max_com_calibration: 0.05,
        }
    }
}

impl Default for DcmFeedbackParams {
    fn default() -> Self {
        Self::hrp4_defaults()
    }
}

/// `[stabilizer.distribution]`: wrench distribution (docs/design.md §5 step 5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistributionParams {
    /// Friction coefficient of the cone.
    pub friction: f64,
    /// Smallest normal force of a foot in contact [N].
    pub min_normal_force: f64,
    /// Weight of the net-wrench match.
    pub w_net: f64,
    /// Weight of the ankle-torque regularisation.
    pub w_ankle: f64,
    /// Weight of the pressure ratio.
    pub w_ratio: f64,
    /// Weight of the force regularisation (keeps the Hessian positive definite).
    pub w_force: f64,
}

impl DistributionParams {
    /// The HRP-4 stabilizer's values (docs/design.md §5).
    pub fn hrp4_defaults() -> Self {
        Self { friction: 0.7, min_normal_force: 15.0, w_net: 1e4, w_ankle: 100.0, w_ratio: 1.0, w_force: 1e-3 }
    }
}

impl Default for DistributionParams {
    fn default() -> Self {
        Self::hrp4_defaults()
    }
}

/// `[stabilizer.admittance]`: whole-body admittance (docs/design.md §5 step 6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdmittanceParams {
    /// Foot CoP damping on.
    pub cop_damping: bool,
    /// CoP admittance `[roll, pitch]` [rad/(s N m)].
    pub cop_admittance: [f64; 2],
    /// Cap of the ankle rotation velocity [rad/s].
    pub max_ankle_velocity: f64,
    /// Bound of the foot rotation offsets [rad].
    pub max_foot_rotation: f64,
    /// Foot force difference control on.
    pub force_difference: bool,
    /// Force-difference admittance `A_dfz` [m/(N s)] (lipm_walking_controller's HRP-4 value).
    pub dfz_admittance: f64,
    /// Force-difference admittance while the reference moves the weight from one foot to the
    /// other (a walking double support, or a swing foot held down until unloaded) [m/(N s)].
    /// 6e-4, chosen with `stack sweep` (docs/robustness.md): the loop's gain per cycle is the
    /// admittance times the legs' stiffness times 5 ms and must stay below the delayed loop's
    /// bound (1 with one cycle of latency, 0.62 with two); the former 3e-3 passed only on the
    /// soft simulated servos without latency. The weight the slower loop has not moved by the end
    /// of the double support is left to the lift-off gate (docs/walking.md).
    pub dfz_transfer_admittance: f64,
    /// Measure the legs' stiffness standing at start and scale both force-difference admittances
    /// to it (`rt-loop/src/stiffness_probe.rs`, docs/robustness.md).
    pub stiffness_probe: bool,
    /// The probe's height difference between the feet, held one way, then the other [m].
    pub probe_height_difference: f64,
    /// The stiffness [N/m] of the force difference to the feet's height difference that the
    /// force-difference admittances are tuned for (the default simulation's, as the probe
    /// measures it); on stiffer legs the probe scales them down in proportion.
    pub dfz_reference_stiffness: f64,
    /// Vertical drift compensation frequency [1/s].
    pub vdc_frequency: f64,
    /// Bound of the foot height offsets [m].
    pub max_foot_height: f64,
    /// CoM admittance on.
    pub com_admittance: bool,
    /// CoM admittance `A_c` `[x, y]` [1/s^2].
    pub com_admittance_gain: [f64; 2],
    /// Natural frequency of the critically damped spring that returns the CoM offset to zero
    /// [Hz] (the CoM task's stiffness).
    pub com_offset_frequency: f64,
    /// Bound of the CoM offset [m].
    pub max_com_offset: f64,
}

impl AdmittanceParams {
    /// Defaults after the HRP-4 stabilizer. The CoM admittance gain is the stair-climbing talk's
    /// 20 Hz^2, switched off by default (its effect standing is modest: see the README's
    /// Figure 1 case); scenarios switch it on with `[tuning.admittance] com_admittance = true`.
    pub fn hrp4_defaults() -> Self {
        Self {
            cop_damping: true,
            cop_admittance: [0.01, 0.01],
            max_ankle_velocity: 0.2,
            max_foot_rotation: 0.2,
            force_difference: true,
            dfz_admittance: 1e-4,
            dfz_transfer_admittance: 6e-4,
            stiffness_probe: true,
            probe_height_difference: 1e-4,
            dfz_reference_stiffness: 1.5e5,
            vdc_frequency: 1.0,
            max_foot_height: 0.04,
            com_admittance: false,
            com_admittance_gain: [20.0, 20.0],
            com_offset_frequency: 1.0,
            max_com_offset: 0.05,
        }
    }
}

impl Default for AdmittanceParams {
    fn default() -> Self {
        Self::hrp4_defaults()
    }
}

/// `[stabilizer.ik]`: whole-body IK (docs/design.md §5 step 7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IkParams {
    /// Weight of the CoM task.
    pub w_com: f64,
    /// Weight of each foot-pose task.
    pub w_foot: f64,
    /// Weight of the pelvis orientation task.
    pub w_pelvis: f64,
    /// Weight of the chest orientation task.
    pub w_chest: f64,
    /// Weight of the posture task.
    pub w_posture: f64,
    /// Task-error gain [1/s]: the velocity asked for is `gain * error`.
    pub gain: f64,
    /// Posture gain [1/s].
    pub posture_gain: f64,
    /// Damping of the least squares.
    pub damping: f64,
}

impl IkParams {
    /// Defaults for HRP-4-size robots: feet first, then CoM, then orientations, posture last.
    pub fn hrp4_defaults() -> Self {
        Self {
            w_com: 1e3,
            w_foot: 1e4,
            w_pelvis: 10.0,
            w_chest: 10.0,
            w_posture: 1e-2,
            gain: 40.0,
            posture_gain: 2.0,
            damping: 1e-6,
        }
    }
}

impl Default for IkParams {
    fn default() -> Self {
        Self::hrp4_defaults()
    }
}

/// `[stabilizer.vhip]`: the 4D DCM stabilizer of the variable-height inverted pendulum (docs/design.md §5,
/// alternative): least-squares pole placement of the linearized error dynamics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VhipParams {
    /// Pole-placement gain `k` (> 1): the closed-loop poles are `(1 - k)` times the open-loop
    /// divergent ones of the DCM (`lambda/omega`) and `(1 - k) omega` for omega, as in the DCM
    /// seminar (docs/stabilizers.md). `k = 1 + kp / omega` matches the 3D DCM feedback's `kp`.
    pub k: f64,
    /// Smallest `lambda`, as a fraction of the reference `omega^2` (the normal force's floor).
    pub lambda_min_ratio: f64,
    /// Largest `lambda`, as a multiple of the reference `omega^2`. omega is bounded by the square
    /// roots of the two lambda bounds.
    pub lambda_max_ratio: f64,
    /// The DCM height the law may predict, `[below, above]` the reference DCM height [m] (the
    /// legs' reach; `below` <= 0 <= `above`).
    pub dcm_height_range: [f64; 2],
    /// How far ahead the DCM height is predicted for its bounds [s]: the bound then contains
    /// the rate of the DCM, hence `lambda`, and limits how hard the law pushes up.
    pub dcm_height_lookahead: f64,
    /// Weights of the DCM pole-placement residual rows `[x, y, z]`, the residual expressed in
    /// metres (the DCM error whose placed rate it is). A light vertical row lets the law trade a
    /// vertical DCM error for lateral capture: the height strategy.
    pub w_dcm: [f64; 3],
    /// Weight of the omega pole-placement residual, expressed in 1/s (the omega error whose
    /// placed rate it is).
    pub w_omega: f64,
    /// Weight of the slack on the DCM height bounds.
    pub w_slack: f64,
    /// Realise the law's vertical CoM acceleration on the robot by moving the CoM height target
    /// (else the CoM height target stays the reference's and only the ZMP is realised).
    pub height_strategy: bool,
    /// Regularization of the inputs. Small: the vertical DCM row is light, and a regularization
    /// of lambda comparable to it would shift the vertical pole (1e-12 shifts it by ~1e-9).
    pub w_input: f64,
}

impl VhipParams {
    /// Defaults: `k` matching kp = 5 at omega = 3.5, lambda within [0.1, 2] omega^2, the DCM
    /// height predicted 45 ms ahead within 5 cm of the reference (what HRP-4's knees give from
    /// half-sitting), the DCM rows weighted alike and the height strategy off: on the robot it
    /// loses the VHIP staircase (docs/stabilizers.md). The pendulum's law (`stack vhip-push`)
    /// weighs the vertical row 1e-3.
    pub fn hrp4_defaults() -> Self {
        Self {
            k: 2.4,
            lambda_min_ratio: 0.1,
            lambda_max_ratio: 2.0,
            dcm_height_range: [-0.05, 0.05],
            dcm_height_lookahead: 0.045,
            w_dcm: [1.0, 1.0, 1.0],
            w_omega: 1.0,
            w_slack: 1e3,
            height_strategy: false,
            w_input: 1e-12,
        }
    }
}

impl Default for VhipParams {
    fn default() -> Self {
        Self::hrp4_defaults()
    }
}

/// The `[stabilizer]` section of the robot configuration.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StabilizerConfig {
    /// DCM feedback.
    pub dcm: DcmFeedbackParams,
    /// Wrench distribution.
    pub distribution: DistributionParams,
    /// Whole-body admittance.
    pub admittance: AdmittanceParams,
    /// Whole-body IK.
    pub ik: IkParams,
    /// 4D DCM (VHIP) stabilizer.
    pub vhip: VhipParams,
}

impl StabilizerConfig {
    /// Checks every value against its allowed range; `prefix` is the section's dotted path in
    /// `file` (`stabilizer` in a robot configuration, `tuning` in a scenario).
    pub fn validate(&self, file: &str, prefix: &str) -> Result<(), ConfigError> {
        let key = |k: &str| format!("{prefix}.{k}");
        let d = &self.dcm;
        check_range(file, &key("dcm.kp"), d.kp, 0.0, 50.0, "")?;
        check_range(file, &key("dcm.ki"), d.ki, 0.0, 100.0, "1/s")?;
        check_range(file, &key("dcm.kd"), d.kd, 0.0, 10.0, "s")?;
        check_range(file, &key("dcm.integrator_time_constant"), d.integrator_time_constant, 0.01, 1000.0, "s")?;
        check_range(file, &key("dcm.integrator_saturation"), d.integrator_saturation, 0.0, 0.5, "m")?;
        check_range(file, &key("dcm.derivative_cutoff_hz"), d.derivative_cutoff_hz, 0.1, 100.0, "Hz")?;
        check_range(file, &key("dcm.max_com_calibration"), d.max_com_calibration, 0.0, 0.1, "m")?;
        let w = &self.distribution;
        check_range(file, &key("distribution.friction"), w.friction, 0.05, 2.0, "")?;
        check_range(file, &key("distribution.min_normal_force"), w.min_normal_force, 0.0, 500.0, "N")?;
        check_range(file, &key("distribution.w_net"), w.w_net, 1e-6, 1e8, "")?;
        check_range(file, &key("distribution.w_ankle"), w.w_ankle, 0.0, 1e8, "")?;
        check_range(file, &key("distribution.w_ratio"), w.w_ratio, 0.0, 1e8, "")?;
        check_range(
            file,
            &key("distribution.w_force"),
            w.w_force,
            1e-9,
            1e3,
            "(must be > 0: it keeps the QP strictly convex)",
        )?;
        let a = &self.admittance;
        for k in 0..2 {
            check_range(
                file,
                &key(&format!("admittance.cop_admittance[{k}]")),
                a.cop_admittance[k],
                0.0,
                1.0,
                "rad/(s N m)",
            )?;
            check_range(
                file,
                &key(&format!("admittance.com_admittance_gain[{k}]")),
                a.com_admittance_gain[k],
                0.0,
                200.0,
                "1/s^2",
            )?;
        }
        check_range(file, &key("admittance.max_ankle_velocity"), a.max_ankle_velocity, 0.0, 5.0, "rad/s")?;
        check_range(file, &key("admittance.max_foot_rotation"), a.max_foot_rotation, 0.0, 0.5, "rad")?;
        check_range(file, &key("admittance.dfz_admittance"), a.dfz_admittance, 0.0, 1e-2, "m/(N s)")?;
        check_range(file, &key("admittance.dfz_transfer_admittance"), a.dfz_transfer_admittance, 0.0, 1e-2, "m/(N s)")?;
        check_range(file, &key("admittance.probe_height_difference"), a.probe_height_difference, 1e-5, 2e-3, "m")?;
        check_range(file, &key("admittance.dfz_reference_stiffness"), a.dfz_reference_stiffness, 1e4, 1e8, "N/m")?;
        check_range(file, &key("admittance.vdc_frequency"), a.vdc_frequency, 0.0, 100.0, "1/s")?;
        check_range(file, &key("admittance.max_foot_height"), a.max_foot_height, 0.0, 0.2, "m")?;
        check_range(file, &key("admittance.com_offset_frequency"), a.com_offset_frequency, 0.01, 20.0, "Hz")?;
        check_range(file, &key("admittance.max_com_offset"), a.max_com_offset, 0.0, 0.2, "m")?;
        let i = &self.ik;
        for (name, v) in [
            ("w_com", i.w_com),
            ("w_foot", i.w_foot),
            ("w_pelvis", i.w_pelvis),
            ("w_chest", i.w_chest),
            ("w_posture", i.w_posture),
        ] {
            check_range(file, &key(&format!("ik.{name}")), v, 0.0, 1e8, "")?;
        }
        check_range(file, &key("ik.gain"), i.gain, 0.0, 200.0, "1/s (at most one period's worth)")?;
        check_range(file, &key("ik.posture_gain"), i.posture_gain, 0.0, 200.0, "1/s")?;
        check_range(file, &key("ik.damping"), i.damping, 1e-12, 1e3, "")?;
        let v = &self.vhip;
        check_range(file, &key("vhip.k"), v.k, 1.0001, 20.0, "(> 1: convergent poles)")?;
        check_range(file, &key("vhip.lambda_min_ratio"), v.lambda_min_ratio, 0.0, 1.0, "of omega^2")?;
        check_range(file, &key("vhip.lambda_max_ratio"), v.lambda_max_ratio, 1.0, 10.0, "of omega^2")?;
        check_range(
            file,
            &key("vhip.dcm_height_range[0]"),
            v.dcm_height_range[0],
            -0.5,
            0.0,
            "m (below the reference)",
        )?;
        check_range(
            file,
            &key("vhip.dcm_height_range[1]"),
            v.dcm_height_range[1],
            0.0,
            0.5,
            "m (above the reference)",
        )?;
        check_range(file, &key("vhip.dcm_height_lookahead"), v.dcm_height_lookahead, 0.0, 0.5, "s")?;
        for (i, w) in v.w_dcm.iter().enumerate() {
            check_range(file, &key(&format!("vhip.w_dcm[{i}]")), *w, 1e-9, 1e6, "")?;
        }
        check_range(file, &key("vhip.w_omega"), v.w_omega, 1e-9, 1e9, "")?;
        check_range(file, &key("vhip.w_slack"), v.w_slack, 1e-3, 1e9, "")?;
        check_range(file, &key("vhip.w_input"), v.w_input, 1e-15, 1.0, "")?;
        Ok(())
    }

    /// This configuration with the keys of `overrides` (a table of the same layout, from a
    /// scenario's `[tuning]`) replaced. Unknown keys and wrong types are refused, named
    /// `prefix.table.key` in `file`.
    pub fn with_overrides(&self, overrides: &toml::Table, file: &str, prefix: &str) -> Result<Self, ConfigError> {
        let mut merged = toml::Table::try_from(self).expect("the stabilizer parameters serialise to TOML");
        for (section, table) in overrides {
            let (Some(toml::Value::Table(target)), toml::Value::Table(table)) = (merged.get_mut(section), table) else {
                return Err(ConfigError::new(
                    file,
                    format!("{prefix}.{section}"),
                    "unknown table: allowed dcm, distribution, admittance, ik, vhip",
                ));
            };
            for (k, v) in table {
                if !target.contains_key(k) {
                    return Err(ConfigError::new(
                        file,
                        format!("{prefix}.{section}.{k}"),
                        format!(
                            "unknown key: allowed {}",
                            target.keys().map(String::as_str).collect::<Vec<_>>().join(", ")
                        ),
                    ));
                }
                let key = format!("{prefix}.{section}.{k}");
                let old = &target[k];
                let compatible = match (old, v) {
                    (toml::Value::Float(_), toml::Value::Float(_) | toml::Value::Integer(_)) => true,
                    (toml::Value::Array(a), toml::Value::Array(b)) => a.len() == b.len(),
                    (a, b) => a.same_type(b),
                };
                if !compatible {
                    return Err(ConfigError::new(file, key, format!("wrong type: expected a value like {old}")));
                }
                let v = match v {
                    toml::Value::Integer(i) if old.is_float() => toml::Value::Float(*i as f64),
                    toml::Value::Array(b) => toml::Value::Array(
                        b.iter()
                            .map(|x| {
                                if let toml::Value::Integer(i) = x {
                                    toml::Value::Float(*i as f64)
                                } else {
                                    x.clone()
                                }
                            })
                            .collect(),
                    ),
                    _ => v.clone(),
                };
                target.insert(k.clone(), v);
            }
        }
        let cfg: Self = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::new(file, prefix, e.message().trim().to_string()))?;
        cfg.validate(file, prefix)?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_hrp4_values_and_valid() {
        let c = StabilizerConfig::default();
        assert_eq!((c.dcm.kp, c.dcm.ki, c.dcm.kd, c.dcm.integrator_time_constant), (5.0, 10.0, 0.0, 10.0));
        assert_eq!((c.distribution.w_net, c.distribution.w_ankle, c.distribution.w_ratio), (1e4, 100.0, 1.0));
        assert_eq!(c.admittance.com_admittance_gain, [20.0, 20.0]);
        c.validate("f", "stabilizer").unwrap();
    }

    #[test]
    fn a_partial_section_keeps_the_other_defaults() {
        let c: StabilizerConfig = toml::from_str("[dcm]\nkp = 3.0\n[admittance]\ncom_admittance = true\n").unwrap();
        assert_eq!(c.dcm.kp, 3.0);
        assert_eq!(c.dcm.ki, 10.0);
        assert!(c.admittance.com_admittance);
        assert_eq!(c.ik, IkParams::default());
    }

    #[test]
    fn overrides_replace_keys_and_refuse_unknown_or_bad_ones() {
        let base = StabilizerConfig::default();
        let t: toml::Table =
            toml::from_str("[admittance]\ncom_admittance = true\ncom_admittance_gain = [10, 20]\n[dcm]\nkp = 4\n")
                .unwrap();
        let c = base.with_overrides(&t, "s.toml", "tuning").unwrap();
        assert!(c.admittance.com_admittance);
        assert_eq!(c.admittance.com_admittance_gain, [10.0, 20.0]);
        assert_eq!(c.dcm.kp, 4.0);
        assert_eq!(c.dcm.ki, base.dcm.ki);
        for (text, key) in [
            ("[dcm]\nkq = 1.0\n", "tuning.dcm.kq"),
            ("[dcmm]\nkp = 1.0\n", "tuning.dcmm"),
            ("[dcm]\nkp = \"five\"\n", "tuning.dcm.kp"),
            ("[dcm]\nkp = 500.0\n", "tuning.dcm.kp"),
            ("[admittance]\ncom_admittance_gain = [1.0]\n", "tuning.admittance.com_admittance_gain"),
            ("[vhip]\ndcm_height_range = [0.1, 0.2]\n", "tuning.vhip.dcm_height_range[0]"),
            ("[vhip]\ndcm_height_range = [-0.3, 0.7]\n", "tuning.vhip.dcm_height_range[1]"),
            ("[vhip]\ndcm_height_lookahead = -0.01\n", "tuning.vhip.dcm_height_lookahead"),
            ("[vhip]\nw_dcm = [1.0, 1.0, 0.0]\n", "tuning.vhip.w_dcm[2]"),
            ("[vhip]\ndcm_height_margin = 0.1\n", "tuning.vhip.dcm_height_margin"),
            ("[admittance]\nprobe_height_difference = 0.01\n", "tuning.admittance.probe_height_difference"),
            ("[admittance]\ndfz_reference_stiffness = 0.0\n", "tuning.admittance.dfz_reference_stiffness"),
            ("[admittance]\nstiffness_probe = 1\n", "tuning.admittance.stiffness_probe"),
        ] {
            let t: toml::Table = toml::from_str(text).unwrap();
            let e = base.with_overrides(&t, "s.toml", "tuning").unwrap_err();
            assert_eq!(e.key, key, "{text}: {e}");
            assert_eq!(e.file, "s.toml");
        }
    }
}
