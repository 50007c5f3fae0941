//! `stack poles`: closed-loop poles of the balance laws (DCM seminar).
//!
//! * LIP tracking, `x = [c, cdot]`, `u = z = kp c + kv cdot` (error coordinates): the poles of
//!   `A + B K`, the system in DCM/CCM coordinates (`xi = c + cdot/omega`, `zeta = c - cdot/omega`),
//!   and whether the gains are the best linear feedback `kv = kp/omega` with `kp > 1` (then the
//!   DCM has its own pole `omega (1 - kp)` and the CCM keeps its natural `-omega`).
//! * VHIP pole placement, linearized at a standing reference: the closed-loop matrix of the
//!   [`rt_loop::vhip_stabilizer`] law, identified from its responses to small measured
//!   perturbations, and its eigenvalues against the placed `(1 - k) lambda/omega` (three times) and `(1 - k) omega`.

use nalgebra::{DMatrix, Matrix4, Vector2, Vector3};
use robot_model::pendulum::lipm_omega;
use rt_loop::vhip_stabilizer::{error_state, linearize, placed_poles, Params, PolePlacement, Reference, Support};
use serde_json::{json, Value};

/// Roots of `s^2 - trace s + det` as `(re, im)` pairs.
fn roots2(trace: f64, det: f64) -> [(f64, f64); 2] {
    let disc = trace * trace / 4.0 - det;
    if disc >= 0.0 {
        [(trace / 2.0 + disc.sqrt(), 0.0), (trace / 2.0 - disc.sqrt(), 0.0)]
    } else {
        [(trace / 2.0, (-disc).sqrt()), (trace / 2.0, -(-disc).sqrt())]
    }
}

/// The LIP tracking analysis; `kv` defaults to `kp / omega`.
pub fn lip(kp: f64, kv: Option<f64>, height: f64) -> Value {
    let w = lipm_omega(height);
    let kv = kv.unwrap_or(kp / w);
    // A + B K with A = [[0, 1], [w^2, 0]], B = [0, -w^2], K = [kp, kv].
    let a_cl = [[0.0, 1.0], [w * w * (1.0 - kp), -w * w * kv]];
    let trace = a_cl[0][0] + a_cl[1][1];
    let det = a_cl[0][0] * a_cl[1][1] - a_cl[0][1] * a_cl[1][0];
    let poles = roots2(trace, det);
    // DCM/CCM coordinates: xi_dot = w[(1 - a) xi - b zeta], zeta_dot = w a xi - w (1 - b) zeta.
    let (a, b) = ((kp + kv * w) / 2.0, (kp - kv * w) / 2.0);
    let dcm_ccm = [[w * (1.0 - a), -w * b], [w * a, -w * (1.0 - b)]];
    let best = (kv - kp / w).abs() < 1e-9 * (1.0 + kv.abs());
    json!({
        "omega": w,
        "kp": kp,
        "kv": kv,
        "closed_loop_matrix": a_cl,
        "poles": poles.iter().map(|(re, im)| json!({"re": re, "im": im})).collect::<Vec<_>>(),
        "stable": poles.iter().all(|(re, _)| *re < 0.0),
        "dcm_ccm_matrix": dcm_ccm,
        "dcm_decoupled": best,
        "best_linear_feedback": best && kp > 1.0,
        "dcm_pole": if best { Some(w * (1.0 - kp)) } else { None },
        "ccm_pole": if best { Some(-w) } else { None },
    })
}

/// The VHIP pole-placement analysis at a standing reference of CoM height `height`.
pub fn vhip(params: &Params, height: f64) -> Value {
    let r = Reference::standing(&Vector3::new(0.0, 0.0, height), &Vector3::zeros());
    let support = Support::rectangle(Vector2::zeros(), Vector2::new(1.0, 1.0));
    let (a, b) = linearize(&r);
    let mut pp = PolePlacement::new();
    let eps = 1e-5;
    let w = r.omega;
    let placed = placed_poles(params.k, &r);
    let target = Matrix4::from_diagonal(&placed);
    // The law's response to small perturbations of the measured CoM and CoM velocity: the
    // resulting 4D DCM rate against the placed one.
    let mut residual: f64 = 0.0;
    for i in 0..6 {
        let mut c = r.dcm;
        let mut cd = Vector3::zeros();
        if i < 3 {
            c[i] += eps;
        } else {
            cd[i - 3] += eps;
        }
        let out = pp.solve(params, &r, &c, &cd, &support);
        let (dx, du) = error_state(&r, &c, &cd, &out);
        residual = residual.max((a * dx + b * du - target * dx).norm() / dx.norm());
    }
    // With omega treated as a measured state instead (no DCM adjustment): least-squares gains over
    // (d_z_x, d_z_y, d_lambda), and the poles of A - B K.
    let b3 = DMatrix::from_fn(4, 3, |i, j| b[(i, [0, 1, 3][j])]);
    let gain = (b3.transpose() * &b3)
        .try_inverse()
        .map(|inv| inv * b3.transpose() * DMatrix::from_fn(4, 4, |i, j| (a - target)[(i, j)]));
    let fixed = gain.map(|k| {
        let a_cl = DMatrix::from_fn(4, 4, |i, j| a[(i, j)]) - &b3 * k;
        Matrix4::from_iterator(a_cl.iter().copied()).complex_eigenvalues()
    });
    json!({
        "omega": w,
        "lambda": r.lambda,
        "k": params.k,
        "open_loop_poles": a.diagonal().as_slice(),
        "placed_poles": placed.as_slice(),
        "placement_residual_max": residual,
        "poles_realised": residual < 1e-3,
        "fixed_omega_poles": fixed.map(|e| e.iter().map(|e| json!({"re": e.re, "im": e.im})).collect::<Vec<_>>()),
        "stable": params.k > 1.0 && residual < 1e-3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_lip_feedback_splits_into_the_dcm_pole_and_the_natural_ccm_pole() {
        let v = lip(3.0, None, 0.8);
        let w = lipm_omega(0.8);
        assert_eq!(v["best_linear_feedback"], true);
        let mut poles: Vec<f64> = v["poles"].as_array().unwrap().iter().map(|p| p["re"].as_f64().unwrap()).collect();
        poles.sort_by(f64::total_cmp);
        assert!((poles[0] - w * (1.0 - 3.0)).abs() < 1e-9 && (poles[1] + w).abs() < 1e-9, "{poles:?}");
        // kp < 1: the DCM pole is unstable.
        let v = lip(0.5, None, 0.8);
        assert_eq!(v["stable"], false);
        assert_eq!(v["best_linear_feedback"], false);
        // Other kv: not decoupled, poles from the characteristic polynomial s^2 + w^2 kv s + w^2 (kp - 1).
        let v = lip(3.0, Some(0.1), 0.8);
        assert_eq!(v["dcm_decoupled"], false);
        let re = v["poles"][0]["re"].as_f64().unwrap();
        let im = v["poles"][0]["im"].as_f64().unwrap();
        let (s_re, s_im) = (re * re - im * im + w * w * 0.1 * re + w * w * 2.0, 2.0 * re * im + w * w * 0.1 * im);
        assert!(s_re.abs() < 1e-9 && s_im.abs() < 1e-9);
    }

    #[test]
    fn the_vhip_law_places_its_poles_at_one_minus_k_times_the_dcm_rate_and_omega() {
        let v = vhip(&Params { k: 2.4, ..Params::default() }, 0.8);
        let w = lipm_omega(0.8);
        let placed: Vec<f64> = v["placed_poles"].as_array().unwrap().iter().map(|p| p.as_f64().unwrap()).collect();
        assert!((placed[0] + 1.4 * w).abs() < 1e-9 && (placed[3] + 1.4 * w).abs() < 1e-9, "{placed:?}");
        // Within 0.1%: the input regularisation w_input shifts them slightly.
        assert!(v["placement_residual_max"].as_f64().unwrap() < 1e-3, "{}", v["placement_residual_max"]);
        assert_eq!(v["stable"], true);
        // Omega as a state (no DCM adjustment): the horizontal poles and omega's are still placed,
        // the vertical DCM's is not, and is unstable.
        let fixed: Vec<f64> =
            v["fixed_omega_poles"].as_array().unwrap().iter().map(|p| p["re"].as_f64().unwrap()).collect();
        assert_eq!(fixed.iter().filter(|p| (**p + 1.4 * w).abs() < 1e-6).count(), 3, "{fixed:?}");
        assert_eq!(fixed.iter().filter(|p| **p > 0.0).count(), 1, "{fixed:?}");
    }
}
