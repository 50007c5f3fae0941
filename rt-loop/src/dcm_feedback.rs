//! DCM feedback (docs/design.md §5 step 4), in its ZMP form:
//!
//! ```text
//! z_d = z_ref + (1 + kp / omega) (xi - xi_ref) + (ki / omega) avg(xi - xi_ref) + (kd / omega) d/dt (xi - xi_ref)
//! ```
//!
//! (horizontal components), where `avg` is an exponential moving average of time constant
//! `integrator_time_constant`, saturated to `integrator_saturation`. Under the LIPM
//! (`cdd = omega^2 (c - z)`) it equals the acceleration form
//! `cdd_d = cdd_ref + omega (kp xi_e + cdot_e) + ...` with errors `reference - measured` (tested
//! below). With the ZMP tracked, the DCM error then decays as `exp(-kp t)`.
//!
//! The desired net contact force follows: `f = m (omega^2 (c - z_d) + g)` horizontally and
//! vertically `m (g + cdd_ref_z)`, its line of action through the CoM (no moment about it).
//!
//! References: J. Englsberger et al., "Three-dimensional bipedal walking control based on
//! divergent component of motion", T-RO 2015; S. Caron et al., "Stair climbing stabilization of
//! the HRP-4 humanoid robot using whole-body admittance control", ICRA 2019 (gains kp 5, ki 10,
//! kd 0, integrator time constant 10 s).

use nalgebra::{Vector2, Vector3};
use robot_model::pendulum::GRAVITY;

pub use robot_model::stabilizer::DcmFeedbackParams as Params;

/// The reference at this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// DCM [m].
    pub dcm: Vector3<f64>,
    /// ZMP [m].
    pub zmp: Vector3<f64>,
    /// CoM acceleration, for its vertical component [m/s^2].
    pub com_acceleration: Vector3<f64>,
    /// Natural frequency [1/s].
    pub omega: f64,
}

/// Output of one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// Desired ZMP [m] (height of the reference ZMP).
    pub zmp: Vector3<f64>,
    /// Desired net contact force [N].
    pub force: Vector3<f64>,
    /// DCM error `xi - xi_ref`, horizontal [m].
    pub dcm_error: Vector2<f64>,
    /// Moving average of the error [m].
    pub dcm_average_error: Vector2<f64>,
}

/// State of the feedback: the moving average and the derivative filter.
#[derive(Debug, Clone, Default)]
pub struct DcmFeedback {
    average: Vector2<f64>,
    previous: Option<Vector2<f64>>,
    derivative: Vector2<f64>,
}

impl DcmFeedback {
    /// A feedback with zero integral.
    pub fn new() -> Self {
        Self::default()
    }

    /// Clears the integral and derivative state (on a contact switch or a restart).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// One update, `dt` after the previous one [s], for a robot of mass `mass` [kg] whose
    /// measured CoM is `com` and DCM `dcm` [m].
    pub fn update(
        &mut self,
        params: &Params,
        reference: &Reference,
        com: &Vector3<f64>,
        dcm: &Vector3<f64>,
        mass: f64,
        dt: f64,
    ) -> Output {
        debug_assert!(reference.omega > 0.0 && dt > 0.0);
        let error = Vector2::new(dcm.x - reference.dcm.x, dcm.y - reference.dcm.y);
        let alpha = (dt / params.integrator_time_constant).min(1.0);
        self.average += (error - self.average) * alpha;
        let s = params.integrator_saturation;
        self.average = self.average.map(|v| v.clamp(-s, s));
        if let Some(prev) = self.previous {
            let raw = (error - prev) / dt;
            let tau = 1.0 / (2.0 * std::f64::consts::PI * params.derivative_cutoff_hz);
            self.derivative += (raw - self.derivative) * (dt / (dt + tau));
        }
        self.previous = Some(error);
        let w = reference.omega;
        let offset = error * (1.0 + params.kp / w) + self.average * (params.ki / w) + self.derivative * (params.kd / w);
        let zmp = Vector3::new(reference.zmp.x + offset.x, reference.zmp.y + offset.y, reference.zmp.z);
        let force = Vector3::new(
            mass * w * w * (com.x - zmp.x),
            mass * w * w * (com.y - zmp.y),
            mass * (GRAVITY + reference.com_acceleration.z),
        );
        Output { zmp, force, dcm_error: error, dcm_average_error: self.average }
    }
}

/// The 3D DCM feedback as the stabilizer's balance law (`stabilizer = "dcm"`).
impl crate::dcm_stabilizer::BalanceLaw for DcmFeedback {
    fn update(
        &mut self,
        params: &crate::dcm_stabilizer::Params,
        input: &crate::dcm_stabilizer::LawInput<'_>,
    ) -> Output {
        let reference = Reference {
            dcm: input.dcm_ref,
            zmp: input.zmp_ref,
            com_acceleration: input.com_acceleration,
            omega: input.omega,
        };
        DcmFeedback::update(
            self,
            &params.dcm,
            &reference,
            &input.estimate.com,
            &input.estimate.dcm,
            input.mass,
            input.dt,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::pendulum::lipm_omega;

    const DT: f64 = 0.005;

    /// A LIPM tracking the desired ZMP perfectly, from a CoM-velocity push.
    fn simulate(params: &Params, zmp_bias: f64, seconds: f64) -> (Vec<f64>, DcmFeedback) {
        let omega = lipm_omega(0.8);
        let reference =
            Reference { dcm: Vector3::zeros(), zmp: Vector3::zeros(), com_acceleration: Vector3::zeros(), omega };
        let (mut c, mut cd) = (Vector3::zeros(), Vector3::new(0.0, 0.1, 0.0));
        let mut fb = DcmFeedback::new();
        let mut errors = Vec::new();
        let steps = (seconds / DT).round() as usize;
        for _ in 0..steps {
            let xi = c + cd / omega;
            let out = fb.update(params, &reference, &c, &xi, 40.0, DT);
            errors.push(out.dcm_error.y);
            // Integrate the LIPM finely over the period with the ZMP held.
            let z = out.zmp.y + zmp_bias;
            for _ in 0..50 {
                let h = DT / 50.0;
                let cdd = omega * omega * (c.y - z);
                c.y += cd.y * h + 0.5 * cdd * h * h;
                cd.y += cdd * h;
            }
        }
        (errors, fb)
    }

    #[test]
    fn with_the_zmp_tracked_the_dcm_error_decays_at_rate_kp() {
        let params = Params { ki: 0.0, ..Params::hrp4_defaults() };
        let (errors, _) = simulate(&params, 0.0, 1.0);
        // With the ZMP held over each 5 ms period the LIPM gives, per period,
        // xi+ = z + (xi - z) exp(omega dt) with z = (1 + kp/omega) xi: a factor
        // 1 + (kp/omega)(1 - exp(omega dt)), which is exp(-kp dt) to first order.
        let omega = lipm_omega(0.8);
        let per_period = 1.0 + params.kp / omega * (1.0 - (omega * DT).exp());
        let discrete = errors[0] * per_period.powi(100);
        assert!((errors[100] - discrete).abs() < 1e-4 * discrete.abs(), "{} vs {discrete}", errors[100]);
        // The measured decay rate is kp, up to the zero-order hold's first-order effect:
        // kp (1 + omega dt / 2) = 5.04 1/s here.
        let rate = -(errors[100] / errors[0]).ln() / 0.5;
        let held = params.kp * (1.0 + omega * DT / 2.0);
        assert!((rate - held).abs() < 0.015 * held, "rate {rate} vs {held}");
        assert!((rate - params.kp).abs() < 0.03 * params.kp, "rate {rate} vs kp {}", params.kp);
    }

    #[test]
    fn the_integrator_shrinks_the_steady_error_of_a_zmp_bias_by_kp_over_kp_plus_ki() {
        // A ZMP bias b (model error): without integral the DCM settles at -omega b / kp, with a
        // leaky integral at -omega b / (kp + ki).
        let omega = lipm_omega(0.8);
        let b = 0.002;
        let p = Params::hrp4_defaults();
        let (without, _) = simulate(&Params { ki: 0.0, ..p }, b, 60.0);
        let (with, fb) = simulate(&p, b, 60.0);
        let (e0, e1) = (*without.last().unwrap(), *with.last().unwrap());
        // Steady state of xi' = omega (xi - z), z = (1 + kp/omega) xi + (ki/omega) avg + b, avg = xi.
        let ss = |ki: f64| -omega * b / (p.kp + ki);
        assert!((e0 - ss(0.0)).abs() < 0.02 * ss(0.0).abs(), "{e0} vs {}", ss(0.0));
        assert!((e1 - ss(p.ki)).abs() < 0.02 * ss(p.ki).abs(), "{e1} vs {}", ss(p.ki));
        assert!(fb.average.y.abs() <= p.integrator_saturation);
    }

    #[test]
    fn the_moving_average_is_saturated() {
        let p = Params::hrp4_defaults();
        let mut fb = DcmFeedback::new();
        let reference =
            Reference { dcm: Vector3::zeros(), zmp: Vector3::zeros(), com_acceleration: Vector3::zeros(), omega: 3.5 };
        for _ in 0..100_000 {
            fb.update(&p, &reference, &Vector3::zeros(), &Vector3::new(0.3, -0.3, 0.0), 40.0, DT);
        }
        assert!((fb.average.x - p.integrator_saturation).abs() < 1e-12);
        assert!((fb.average.y + p.integrator_saturation).abs() < 1e-12);
    }

    #[test]
    fn the_zmp_form_equals_the_acceleration_form_of_design_section_5() {
        // cdd_d = cdd_ref + omega (kp xi_e + cdot_e), errors reference minus measured, against
        // omega^2 (c - z_d) - omega^2 (c_ref - z_ref) from the ZMP form (ki = kd = 0).
        let p = Params { ki: 0.0, kd: 0.0, ..Params::hrp4_defaults() };
        let omega = 3.3;
        let (c_ref, cd_ref) = (Vector3::new(0.02, -0.01, 0.8), Vector3::new(0.1, 0.05, 0.0));
        let z_ref = Vector3::new(0.0, 0.03, 0.0);
        let (c, cd) = (Vector3::new(0.025, -0.02, 0.8), Vector3::new(0.07, 0.09, 0.0));
        let reference =
            Reference { dcm: c_ref + cd_ref / omega, zmp: z_ref, com_acceleration: Vector3::zeros(), omega };
        let out = DcmFeedback::new().update(&p, &reference, &c, &(c + cd / omega), 40.0, DT);
        let cdd_ref = (c_ref - z_ref) * omega * omega;
        let xi_e = reference.dcm - (c + cd / omega);
        let cdot_e = cd_ref - cd;
        let cdd_d = cdd_ref + (xi_e * p.kp + cdot_e) * omega;
        let from_zmp = (c - out.zmp) * omega * omega;
        for k in 0..2 {
            assert!((cdd_d[k] - from_zmp[k]).abs() < 1e-12, "axis {k}: {} vs {}", cdd_d[k], from_zmp[k]);
        }
        assert!((out.force.x - 40.0 * from_zmp.x).abs() < 1e-9 && (out.force.z - 40.0 * GRAVITY).abs() < 1e-9);
    }
}
