//! `stack vhip-push`: the pendulum-level push test of the VHIP stabilization example (DCM
//! seminar): a 38 kg variable-height inverted pendulum, CoM 0.8 m above a 0.2 x 0.1 m contact,
//! pushed sideways by CoM-velocity jumps of 0.08, 0.12 and 0.18 m/s (3.0, 4.6, 6.8 N s), under the
//! 3D DCM "VRP" law and the 4D DCM pole-placement law of `rt_loop::vhip_stabilizer`, same gain k.
//!
//! The plant is the VHIP itself, `cdd = lambda (c - z) + g`, integrated at 0.5 ms; the control runs
//! every 5 ms and its ZMP and lambda are clamped to what the contact can give (ZMP in the contact
//! rectangle, lambda within its bounds) before they reach the plant. A run *recovers* when, 5 s
//! after the push, the CoM is within 1 cm of its initial position horizontally, within 5 cm
//! vertically, and slower than 1 cm/s; it *falls* when the CoM leaves a 0.5 m box or the legs'
//! height range. Figures per push: lateral DCM and ZMP, DCM height, omega^2 and lambda.

use std::path::{Path, PathBuf};

use nalgebra::{Vector2, Vector3};
use plotters::style::RGBColor;
use robot_model::pendulum::GRAVITY;
use rt_loop::vhip_stabilizer::{vrp_dcm_law, Params, PolePlacement, Reference, Support};
use serde_json::{json, Value};

use crate::plot::{line_chart, register_font, series};

/// Mass of the example [kg].
pub const MASS: f64 = 38.0;
/// CoM height [m].
pub const HEIGHT: f64 = 0.8;
/// Contact half-sizes [m].
pub const HALF_SIZE: [f64; 2] = [0.1, 0.05];
/// The pushes: lateral CoM-velocity jumps [m/s].
pub const PUSHES: [f64; 3] = [0.08, 0.12, 0.18];
const PUSH_TIME: f64 = 1.0;
const DURATION: f64 = 6.0;
const CONTROL_DT: f64 = 0.005;
const SUBSTEPS: usize = 10;

/// The two laws compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    /// 3D DCM with its VRP, omega fixed.
    Dcm3d,
    /// 4D DCM, least-squares pole placement.
    Vhip4d,
}

impl Law {
    fn name(self) -> &'static str {
        match self {
            Self::Dcm3d => "3D DCM (VRP)",
            Self::Vhip4d => "4D DCM (VHIP)",
        }
    }

    fn key(self) -> &'static str {
        match self {
            Self::Dcm3d => "dcm_3d",
            Self::Vhip4d => "vhip_4d",
        }
    }
}

/// One control step of a run.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Time [s].
    pub t: f64,
    /// The law's DCM (4D: for its chosen omega; 3D: for the reference omega) [m].
    pub dcm: Vector3<f64>,
    /// CoM [m].
    pub com: Vector3<f64>,
    /// ZMP the law asked for [m].
    pub zmp_asked: Vector3<f64>,
    /// ZMP the contact gave (clamped to it) [m].
    pub zmp: Vector3<f64>,
    /// The law's omega^2 [1/s^2].
    pub omega_squared: f64,
    /// lambda the law asked for [1/s^2].
    pub lambda_asked: f64,
    /// lambda the contact gave (clamped to its bounds) [1/s^2].
    pub lambda: f64,
}

/// One run's outcome and trace.
#[derive(Debug, Clone)]
pub struct Run {
    /// Recovered (see the module's criteria).
    pub recovered: bool,
    /// Time of the fall [s], if it fell.
    pub fall_time: Option<f64>,
    /// One sample per control step.
    pub trace: Vec<Sample>,
}

/// Simulates one push under one law.
pub fn simulate(law: Law, push: f64, params: &Params) -> Run {
    let c0 = Vector3::new(0.0, 0.0, HEIGHT);
    let reference = Reference::standing(&c0, &Vector3::zeros());
    let support = Support::rectangle(Vector2::zeros(), Vector2::new(HALF_SIZE[0], HALF_SIZE[1]));
    let (lmin, lmax) = (params.lambda_min_ratio * reference.lambda, params.lambda_max_ratio * reference.lambda);
    let mut pp = PolePlacement::new();
    let (mut c, mut cd) = (c0, Vector3::zeros());
    let g = Vector3::new(0.0, 0.0, -GRAVITY);
    let steps = (DURATION / CONTROL_DT).round() as usize;
    let mut trace = Vec::with_capacity(steps);
    let mut pushed = false;
    for k in 0..steps {
        let t = k as f64 * CONTROL_DT;
        if !pushed && t >= PUSH_TIME {
            cd.y += push;
            pushed = true;
        }
        let (zmp_asked, lambda_asked, xi, omega) = match law {
            Law::Dcm3d => {
                let (z, l) = vrp_dcm_law(params.k, &reference, &c, &cd);
                (z, l, c + cd / reference.omega, reference.omega)
            }
            Law::Vhip4d => {
                let out = pp.solve(params, &reference, &c, &cd, &support);
                (out.zmp, out.lambda, out.dcm, out.omega)
            }
        };
        // What the contact can give.
        let zc = support.clamp(&zmp_asked.xy());
        let z = Vector3::new(zc.x, zc.y, 0.0);
        let lambda = lambda_asked.clamp(lmin, lmax);
        trace.push(Sample {
            t,
            dcm: xi,
            com: c,
            zmp_asked,
            zmp: z,
            omega_squared: omega * omega,
            lambda_asked,
            lambda,
        });
        let h = CONTROL_DT / SUBSTEPS as f64;
        for _ in 0..SUBSTEPS {
            let cdd = (c - z) * lambda + g;
            cd += cdd * h;
            c += cd * h;
        }
        let fell = c.xy().norm() > 0.5 || c.z < 0.4 || c.z > 1.2;
        if fell {
            return Run { recovered: false, fall_time: Some(t), trace };
        }
    }
    let recovered = (c - c0).xy().norm() < 0.01 && (c.z - c0.z).abs() < 0.05 && cd.norm() < 0.01;
    Run { recovered, fall_time: None, trace }
}

/// Runs every push under both laws; writes the figures into `out` when given. Returns the report.
pub fn run(params: &Params, out: Option<&Path>) -> Result<(Value, Vec<PathBuf>), String> {
    let mut rows = Vec::new();
    let mut files = Vec::new();
    if out.is_some() {
        register_font()?;
    }
    for push in PUSHES {
        let runs =
            [(Law::Dcm3d, simulate(Law::Dcm3d, push, params)), (Law::Vhip4d, simulate(Law::Vhip4d, push, params))];
        let mut row = json!({"push_mps": push, "impulse_ns": (MASS * push * 10.0).round() / 10.0});
        for (law, r) in &runs {
            row[law.key()] = json!({"recovered": r.recovered, "fall_time_s": r.fall_time.map(|t| t - PUSH_TIME)});
        }
        rows.push(row);
        if let Some(dir) = out {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let stem = format!("vhip_push_{:03}", (push * 100.0).round() as u32);
            let colors =
                [(RGBColor(31, 119, 180), RGBColor(174, 199, 232)), (RGBColor(214, 39, 40), RGBColor(255, 152, 150))];
            let mut lateral = Vec::new();
            let mut height = Vec::new();
            let mut stiffness = Vec::new();
            for ((law, r), (dark, light)) in runs.iter().zip(colors) {
                let pick = |f: fn(&Sample) -> f64| r.trace.iter().map(|s| (s.t, f(s))).collect::<Vec<_>>();
                lateral.push(series(&format!("{} DCM", law.name()), dark, pick(|s| s.dcm.y), false));
                lateral.push(series(&format!("{} ZMP", law.name()), light, pick(|s| s.zmp.y), true));
                height.push(series(&format!("{} DCM height", law.name()), dark, pick(|s| s.dcm.z), false));
                height.push(series(&format!("{} CoM height", law.name()), light, pick(|s| s.com.z), true));
                stiffness.push(series(&format!("{} omega^2", law.name()), dark, pick(|s| s.omega_squared), false));
                stiffness.push(series(&format!("{} lambda", law.name()), light, pick(|s| s.lambda), true));
            }
            let edge = vec![(0.0, HALF_SIZE[1]), (DURATION, HALF_SIZE[1])];
            lateral.push(series("contact edge", RGBColor(100, 100, 100), edge, true));
            let title = format!("push {push} m/s ({:.1} N s)", MASS * push);
            files.extend(line_chart(
                dir,
                &format!("{stem}_lateral"),
                &format!("Lateral DCM and ZMP, {title}"),
                "time [s]",
                "y [m]",
                &lateral,
                false,
            )?);
            files.extend(line_chart(
                dir,
                &format!("{stem}_height"),
                &format!("DCM and CoM height, {title}"),
                "time [s]",
                "z [m]",
                &height,
                false,
            )?);
            files.extend(line_chart(
                dir,
                &format!("{stem}_lambda"),
                &format!("omega^2 and lambda, {title}"),
                "time [s]",
                "[1/s^2]",
                &stiffness,
                false,
            )?);
        }
    }
    let report = json!({
        "mass_kg": MASS,
        "com_height_m": HEIGHT,
        "contact_half_size_m": HALF_SIZE,
        "k": params.k,
        "lambda_bounds_ratio": [params.lambda_min_ratio, params.lambda_max_ratio],
        "dcm_height_margin_m": params.dcm_height_margin,
        "pushes": rows,
    });
    Ok((report, files))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_laws_recover_the_two_smaller_pushes_within_the_contact_limits() {
        let params = Params::default();
        for push in [0.08, 0.12] {
            for law in [Law::Dcm3d, Law::Vhip4d] {
                let r = simulate(law, push, &params);
                assert!(r.recovered, "{law:?} {push}: fell at {:?}", r.fall_time);
                // The 4D law never asks for more than the contact gives (its own outputs, before
                // the plant clamps them).
                if law == Law::Vhip4d {
                    let lmax = params.lambda_max_ratio * GRAVITY / HEIGHT;
                    assert!(r.trace.iter().all(|s| s.zmp_asked.y.abs() <= HALF_SIZE[1] + 1e-9
                        && s.zmp_asked.x.abs() <= HALF_SIZE[0] + 1e-9
                        && s.lambda_asked <= lmax + 1e-9));
                }
            }
        }
    }

    #[test]
    fn a_push_whose_capture_point_leaves_the_contact_topples_the_3d_law() {
        // 0.18 m/s: xi = 0.18 / 3.5 = 5.1 cm > 5 cm, the ZMP cannot reach it.
        let r = simulate(Law::Dcm3d, 0.18, &Params::default());
        assert!(!r.recovered && r.fall_time.is_some());
    }
}
