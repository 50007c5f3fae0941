//! Pendulum models shared by every process: the linear inverted pendulum (LIPM) and its
//! divergent component of motion (DCM).
//!
//! Reference: J. Englsberger, C. Ott, A. Albu-Schäffer, "Three-dimensional bipedal walking
//! control based on divergent component of motion", IEEE T-RO 2015.

use nalgebra::{Vector2, Vector3};

/// Standard gravity [m/s^2].
pub const GRAVITY: f64 = 9.81;

/// Natural frequency `omega = sqrt(g / h)` of a LIPM of CoM height `height` [m] above the ZMP
/// plane, in [1/s].
pub fn lipm_omega(height: f64) -> f64 {
    debug_assert!(height > 0.0);
    (GRAVITY / height).sqrt()
}

/// DCM `xi = c + cdot / omega` [m].
pub fn dcm(com: &Vector3<f64>, com_velocity: &Vector3<f64>, omega: f64) -> Vector3<f64> {
    com + com_velocity / omega
}

/// Exact step of `dt` [s] of a LIPM of frequency `omega` under a constant ZMP `z`, per
/// horizontal axis: `c - z` and `cd` evolve by `cosh(omega dt)` and `sinh(omega dt)`.
pub fn lipm_step(c: &mut Vector2<f64>, cd: &mut Vector2<f64>, z: &Vector2<f64>, omega: f64, dt: f64) {
    let (ch, sh) = ((omega * dt).cosh(), (omega * dt).sinh());
    let e = *c - z;
    *c = z + e * ch + *cd * (sh / omega);
    *cd = e * (omega * sh) + *cd * ch;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dcm_of_a_lipm_diverges_at_omega_from_the_zmp() {
        // LIPM: cdd = omega^2 (c - z). Integrate and check xi_dot = omega (xi - z).
        let omega = lipm_omega(0.8);
        let z = Vector3::new(0.0, 0.0, 0.0);
        let (mut c, mut cd) = (Vector3::new(0.01, 0.0, 0.8), Vector3::zeros());
        let dt = 1e-5;
        let xi0 = dcm(&c, &cd, omega);
        for _ in 0..10_000 {
            let cdd = omega * omega * (c - z);
            cd += cdd * dt;
            c += cd * dt;
        }
        let xi = dcm(&c, &cd, omega);
        let expected = (xi0.x - z.x) * (omega * 0.1).exp();
        assert!((xi.x - expected).abs() < 1e-4 * expected.abs(), "{} vs {expected}", xi.x);
    }

    #[test]
    fn the_exact_lipm_step_matches_a_fine_integration() {
        let omega = lipm_omega(0.8);
        let z = Vector2::new(0.02, -0.01);
        let (mut c, mut cd) = (Vector2::new(0.05, 0.03), Vector2::new(-0.1, 0.2));
        let (mut ci, mut cdi) = (c, cd);
        lipm_step(&mut c, &mut cd, &z, omega, 0.1);
        let dt = 1e-6;
        for _ in 0..100_000 {
            cdi += (ci - z) * (omega * omega * dt);
            ci += cdi * dt;
        }
        assert!((c - ci).norm() < 1e-6 && (cd - cdi).norm() < 1e-5, "{c} {ci} / {cd} {cdi}");
    }
}
