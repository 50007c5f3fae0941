//! Foot-guided control (docs/design.md §6): the ZMP that brings the DCM to a target at the end of the
//! step with the least deviation from the support foot's centre, in closed form, re-evaluated
//! from the current DCM as often as wanted; and step-timing adaptation when that ZMP would leave
//! the support area.
//!
//! With the LIPM's DCM `xi' = omega (xi - z)`, the ZMP `z(t)` minimising the integral of
//! `|z - z_s|^2` over the remaining step time `T` subject to `xi(T) = z_e` is
//! `z_s + a exp(-omega t)` (Pontryagin), and its value now is
//!
//! `z* = z_s + 2 ((xi - z_s) - (z_e - z_s) exp(-omega T)) / (1 - exp(-2 omega T))`.
//!
//! Re-evaluated continuously along the optimal path it stays on it, so the DCM reaches `z_e` at
//! `T` (tested). When `z*` leaves the support rectangle, the remaining time is changed (within
//! bounds) to the one closest to the nominal for which it fits, and what still does not fit is
//! clamped.

use nalgebra::Vector2;

/// The optimal ZMP now (per axis, vectorised over x and y).
pub fn optimal_zmp(
    xi: &Vector2<f64>,
    z_s: &Vector2<f64>,
    z_e: &Vector2<f64>,
    omega: f64,
    remaining: f64,
) -> Vector2<f64> {
    let t = remaining.max(1e-4);
    let e1 = (-omega * t).exp();
    let e2 = e1 * e1;
    z_s + 2.0 * ((xi - z_s) - (z_e - z_s) * e1) / (1.0 - e2)
}

/// The same optimum around a reference that moves: with the reference ZMP `z_ref(t)` and the DCM
/// it implies, `xi_ref(t)` (the stable solution of `xi' = omega (xi - z_ref)`), the ZMP that
/// minimises the integral of `|z - z_ref|^2` over the remaining time `T` and brings the DCM back
/// onto `xi_ref` at `T` is `z_ref + 2 (xi - xi_ref) / (1 - exp(-2 omega T))`. With a constant
/// `z_ref = z_s` and `xi_ref = z_s + (z_e - z_s) exp(-omega T)` it is [`optimal_zmp`].
pub fn tracking_zmp(
    xi: &Vector2<f64>,
    xi_ref: &Vector2<f64>,
    z_ref: &Vector2<f64>,
    omega: f64,
    remaining: f64,
) -> Vector2<f64> {
    let t = remaining.max(1e-4);
    z_ref + 2.0 * (xi - xi_ref) / (1.0 - (-2.0 * omega * t).exp())
}

/// An axis-aligned support rectangle (the support foot's ZMP limits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Lower corner [m].
    pub min: Vector2<f64>,
    /// Upper corner [m].
    pub max: Vector2<f64>,
}

impl Rect {
    /// The rectangle of half-sizes `half` around `centre`.
    pub fn around(centre: &Vector2<f64>, half: &Vector2<f64>) -> Self {
        Self { min: centre - half, max: centre + half }
    }

    /// How far `p` is outside (0 inside) [m].
    pub fn excess(&self, p: &Vector2<f64>) -> f64 {
        let dx = (self.min.x - p.x).max(p.x - self.max.x).max(0.0);
        let dy = (self.min.y - p.y).max(p.y - self.max.y).max(0.0);
        dx.hypot(dy)
    }

    /// `p` clamped into the rectangle.
    pub fn clamp(&self, p: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(p.x.clamp(self.min.x, self.max.x), p.y.clamp(self.min.y, self.max.y))
    }
}

/// Bounds of the step-timing adaptation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingBounds {
    /// Shortest remaining step time [s] (a swing cannot land sooner).
    pub min_remaining: f64,
    /// Longest remaining step time [s].
    pub max_remaining: f64,
}

/// The foot-guided command of one evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// ZMP to apply now [m] (inside the support).
    pub zmp: Vector2<f64>,
    /// Remaining step time [s] after adaptation.
    pub remaining: f64,
    /// Whether the timing was changed.
    pub adapted: bool,
    /// Whether the ZMP had to be clamped (no timing within bounds made it fit).
    pub clamped: bool,
}

/// Candidate remaining times scanned by the adaptation.
const TIMING_CANDIDATES: usize = 48;

/// Foot-guided control with step-timing adaptation.
pub fn control(
    xi: &Vector2<f64>,
    z_s: &Vector2<f64>,
    z_e: &Vector2<f64>,
    omega: f64,
    remaining: f64,
    support: &Rect,
    bounds: &TimingBounds,
) -> Command {
    let nominal = optimal_zmp(xi, z_s, z_e, omega, remaining);
    if support.excess(&nominal) == 0.0 || remaining <= bounds.min_remaining {
        let zmp = support.clamp(&nominal);
        return Command { zmp, remaining, adapted: false, clamped: zmp != nominal };
    }
    // The fitting time closest to the nominal, else the least excess.
    let (lo, hi) = (bounds.min_remaining, bounds.max_remaining.max(bounds.min_remaining));
    let mut best: Option<(f64, f64, Vector2<f64>)> = None; // (score, time, zmp)
    for k in 0..TIMING_CANDIDATES {
        let t = lo + (hi - lo) * k as f64 / (TIMING_CANDIDATES - 1) as f64;
        let z = optimal_zmp(xi, z_s, z_e, omega, t);
        let excess = support.excess(&z);
        // Fitting candidates score by their distance to the nominal time; others after all of
        // them, by their excess.
        let score = if excess == 0.0 { (t - remaining).abs() } else { 1e3 + excess };
        if best.is_none_or(|(s, _, _)| score < s) {
            best = Some((score, t, z));
        }
    }
    let (_, t, z) = best.expect("candidates");
    let zmp = support.clamp(&z);
    Command { zmp, remaining: t, adapted: t != remaining, clamped: zmp != z }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OMEGA: f64 = 3.132; // sqrt(9.81 / 1.0)

    /// Integrates the DCM under the foot-guided ZMP re-evaluated every `dt`, over `duration`.
    fn follow(xi0: Vector2<f64>, z_s: Vector2<f64>, z_e: Vector2<f64>, duration: f64, dt: f64) -> Vector2<f64> {
        let mut xi = xi0;
        let steps = (duration / dt).round() as usize;
        for k in 0..steps {
            let remaining = duration - k as f64 * dt;
            let z = optimal_zmp(&xi, &z_s, &z_e, OMEGA, remaining);
            // Exact DCM step under a constant ZMP.
            xi = z + (xi - z) * (OMEGA * dt).exp();
        }
        xi
    }

    #[test]
    fn re_evaluated_continuously_the_dcm_reaches_the_target_at_the_end_of_the_step() {
        let z_s = Vector2::new(0.2, 0.1);
        let z_e = Vector2::new(0.35, -0.02);
        let xi0 = Vector2::new(0.17, 0.05);
        // At the worker's 5 ms and finer: the error shrinks with the evaluation period.
        let coarse = (follow(xi0, z_s, z_e, 0.8, 5e-3) - z_e).norm();
        let fine = (follow(xi0, z_s, z_e, 0.8, 1e-4) - z_e).norm();
        assert!(coarse < 2e-3 && fine < 1e-4 && fine < coarse, "{coarse} {fine}");
    }

    #[test]
    fn on_the_nominal_path_the_zmp_is_the_foot_centre() {
        // xi0 such that z = z_s all along brings xi to z_e: xi0 = z_s + (z_e - z_s) e^(-omega T).
        let z_s = Vector2::new(0.2, 0.1);
        let z_e = Vector2::new(0.4, -0.1);
        let t = 0.8;
        let xi0 = z_s + (z_e - z_s) * (-OMEGA * t).exp();
        let z = optimal_zmp(&xi0, &z_s, &z_e, OMEGA, t);
        assert!((z - z_s).norm() < 1e-12, "{z:?}");
    }

    #[test]
    fn the_optimal_zmp_has_the_least_deviation_among_constant_offset_exponentials() {
        // The closed form against a brute-force minimisation of the integral over the family
        // z(t) = z_s + a e^(-omega t) (the optimal family) and two other families meeting the
        // terminal condition: it is the least.
        let (z_s, z_e, xi0, t) = (0.0, 0.3, 0.05, 0.7);
        let z_star = optimal_zmp(&Vector2::new(xi0, 0.0), &Vector2::zeros(), &Vector2::new(z_e, 0.0), OMEGA, t).x;
        let cost = |z: &dyn Fn(f64) -> f64| {
            let n = 20_000;
            let dt = t / n as f64;
            let (mut xi, mut c) = (xi0, 0.0);
            for k in 0..n {
                let zk = z(k as f64 * dt);
                c += (zk - z_s) * (zk - z_s) * dt;
                xi = zk + (xi - zk) * (OMEGA * dt).exp();
            }
            (c, xi)
        };
        let a = z_star - z_s;
        let (c_opt, xi_end) = cost(&|s| z_s + a * (-OMEGA * s).exp());
        assert!((xi_end - z_e).abs() < 1e-3, "{xi_end}");
        // A constant ZMP meeting the same terminal DCM.
        let e = (OMEGA * t).exp();
        let z_const = (xi0 * e - z_e) / (e - 1.0);
        let (c_const, xi_c) = cost(&|_| z_const);
        assert!((xi_c - z_e).abs() < 1e-3);
        assert!(c_opt < c_const, "{c_opt} vs {c_const}");
    }

    #[test]
    fn when_the_zmp_would_leave_the_foot_the_step_timing_adapts_within_bounds() {
        // Pushed forward: the DCM is far ahead; finishing the step at the nominal time needs a
        // ZMP beyond the toe, stepping sooner does not.
        let z_s = Vector2::new(0.2, 0.0);
        let z_e = Vector2::new(0.4, 0.0);
        let support = Rect::around(&z_s, &Vector2::new(0.1, 0.05));
        let bounds = TimingBounds { min_remaining: 0.1, max_remaining: 1.2 };
        let xi = Vector2::new(0.36, 0.0);
        let nominal = optimal_zmp(&xi, &z_s, &z_e, OMEGA, 0.8);
        assert!(support.excess(&nominal) > 0.0, "the case needs adaptation: {nominal:?}");
        let cmd = control(&xi, &z_s, &z_e, OMEGA, 0.8, &support, &bounds);
        assert!(cmd.adapted && !cmd.clamped, "{cmd:?}");
        assert!(cmd.remaining < 0.8 && cmd.remaining >= 0.1, "{cmd:?}");
        assert_eq!(support.excess(&cmd.zmp), 0.0);
        // And that ZMP is the optimal one for the adapted time.
        let z = optimal_zmp(&xi, &z_s, &z_e, OMEGA, cmd.remaining);
        assert!((z - cmd.zmp).norm() < 1e-12);
    }

    #[test]
    fn the_tracking_form_is_the_closed_form_for_a_constant_reference() {
        let (z_s, z_e, xi, t) = (Vector2::new(0.2, 0.1), Vector2::new(0.4, -0.1), Vector2::new(0.27, 0.03), 0.6);
        let xi_ref = z_s + (z_e - z_s) * (-OMEGA * t).exp();
        let a = optimal_zmp(&xi, &z_s, &z_e, OMEGA, t);
        let b = tracking_zmp(&xi, &xi_ref, &z_s, OMEGA, t);
        assert!((a - b).norm() < 1e-12);
    }

    #[test]
    fn inside_the_support_nothing_is_adapted() {
        let z_s = Vector2::new(0.0, 0.1);
        let z_e = Vector2::new(0.2, -0.1);
        let support = Rect::around(&z_s, &Vector2::new(0.1, 0.05));
        let bounds = TimingBounds { min_remaining: 0.1, max_remaining: 1.2 };
        let xi = z_s + (z_e - z_s) * (-OMEGA * 0.8_f64).exp();
        let cmd = control(&xi, &z_s, &z_e, OMEGA, 0.8, &support, &bounds);
        assert_eq!((cmd.remaining, cmd.adapted, cmd.clamped), (0.8, false, false));
    }
}
