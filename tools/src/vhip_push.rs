//! `stack vhip-push`: the pendulum-level push test of the VHIP stabilization example (DCM
//! seminar): a 38 kg variable-height inverted pendulum, CoM 0.8 m above a 0.2 x 0.1 m contact,
//! pushed sideways by CoM-velocity jumps, under the 3D DCM "VRP" law and the 4D DCM
//! pole-placement law of `rt_loop::vhip_stabilizer`, same gain k. Three modes:
//!
//! * `single`: pushes of 0.08, 0.12 and 0.18 m/s (3.0, 4.6, 6.8 N s), each from rest;
//! * `protocol`: the reference example's sequence without reset: 0.08 m/s at 0.3 s, 0.12 m/s
//!   1.2 s later, 0.18 m/s 1.5 s after that;
//! * `bisect`: the largest lateral push from rest each law recovers, by bisection.
//!
//! The plant is the VHIP itself, `cdd = lambda (c - z) + g`, integrated at 0.5 ms; the control runs
//! every 5 ms and its ZMP and lambda are clamped to what the contact can give (ZMP in the contact
//! rectangle, lambda within its bounds) before they reach the plant. A run *recovers* when, 5 s
//! after its last push, the CoM is within 1 cm of its initial position horizontally, within 5 cm
//! vertically, and slower than 1 cm/s; it *falls* when the CoM leaves a 0.5 m box or the legs'
//! height range. Figures per run: lateral DCM and ZMP, DCM and CoM height, omega^2 and lambda.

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
/// When a single push comes [s].
const PUSH_TIME: f64 = 1.0;
/// The reference example's sequence (its 30 ms steps: 10, then 40, then 50): `(time [s], push
/// [m/s])`.
pub const PROTOCOL: [(f64, f64); 3] = [(0.3, 0.08), (1.5, 0.12), (3.0, 0.18)];
/// The pendulum's DCM height range about its 0.8 m reference [m]: the reference example's
/// [0.5, 1.0] m (a pendulum's legs, not a robot's: HRP-4's configuration allows 5 cm).
pub const HEIGHT_RANGE: [f64; 2] = [-0.3, 0.2];
/// How long a run goes on after its last push [s].
const SETTLE: f64 = 5.0;
/// The bisection's bracket [m/s] and resolution [m/s].
const BISECTION: (f64, f64, f64) = (0.0, 0.4, 1e-5);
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

/// Simulates lateral pushes `(time [s], CoM velocity jump [m/s])`, in time order, under one law.
pub fn simulate(law: Law, pushes: &[(f64, f64)], params: &Params) -> Run {
    let c0 = Vector3::new(0.0, 0.0, HEIGHT);
    let reference = Reference::standing(&c0, &Vector3::zeros());
    let support = Support::rectangle(Vector2::zeros(), Vector2::new(HALF_SIZE[0], HALF_SIZE[1]));
    let (lmin, lmax) = (params.lambda_min_ratio * reference.lambda, params.lambda_max_ratio * reference.lambda);
    let mut pp = PolePlacement::new();
    let (mut c, mut cd) = (c0, Vector3::zeros());
    let g = Vector3::new(0.0, 0.0, -GRAVITY);
    let duration = pushes.last().map_or(0.0, |p| p.0) + SETTLE;
    let steps = (duration / CONTROL_DT).round() as usize;
    let mut trace = Vec::with_capacity(steps);
    let mut next = 0;
    for k in 0..steps {
        let t = k as f64 * CONTROL_DT;
        while next < pushes.len() && t >= pushes[next].0 - 1e-9 {
            cd.y += pushes[next].1;
            next += 1;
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

/// What `stack vhip-push` does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Each of [`PUSHES`] from rest.
    Single,
    /// The reference example's [`PROTOCOL`], without reset.
    Protocol,
    /// The largest push from rest each law recovers.
    Bisect,
}

/// The largest lateral push from rest that `law` recovers, by bisection (recovery assumed
/// monotonic in the push; the bracket's ends are checked).
pub fn largest_recovered(law: Law, params: &Params) -> Result<f64, String> {
    let (low, high, resolution) = BISECTION;
    let recovers = |push: f64| simulate(law, &[(PUSH_TIME, push)], params).recovered;
    if !recovers(low) || recovers(high) {
        return Err(format!("{}: the bracket [{low}, {high}] m/s does not contain the limit", law.name()));
    }
    let Ok((largest, _)) =
        crate::push_search::bisect(low, high, resolution, |push| Ok::<_, std::convert::Infallible>(recovers(push)));
    Ok(largest)
}

/// The three figures of a pair of runs.
fn figures(dir: &Path, stem: &str, title: &str, runs: &[(Law, Run)]) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let colors = [(RGBColor(31, 119, 180), RGBColor(174, 199, 232)), (RGBColor(214, 39, 40), RGBColor(255, 152, 150))];
    let mut lateral = Vec::new();
    let mut height = Vec::new();
    let mut stiffness = Vec::new();
    let mut end: f64 = 0.0;
    for ((law, r), (dark, light)) in runs.iter().zip(colors) {
        let pick = |f: fn(&Sample) -> f64| r.trace.iter().map(|s| (s.t, f(s))).collect::<Vec<_>>();
        lateral.push(series(&format!("{} DCM", law.name()), dark, pick(|s| s.dcm.y), false));
        lateral.push(series(&format!("{} ZMP", law.name()), light, pick(|s| s.zmp.y), true));
        height.push(series(&format!("{} DCM height", law.name()), dark, pick(|s| s.dcm.z), false));
        height.push(series(&format!("{} CoM height", law.name()), light, pick(|s| s.com.z), true));
        stiffness.push(series(&format!("{} omega^2", law.name()), dark, pick(|s| s.omega_squared), false));
        stiffness.push(series(&format!("{} lambda", law.name()), light, pick(|s| s.lambda), true));
        end = end.max(r.trace.last().map_or(0.0, |s| s.t));
    }
    lateral.push(series("contact edge", RGBColor(100, 100, 100), vec![(0.0, HALF_SIZE[1]), (end, HALF_SIZE[1])], true));
    let mut files = Vec::new();
    for (suffix, what, unit, list) in [
        ("lateral", "Lateral DCM and ZMP", "y [m]", &lateral),
        ("height", "DCM and CoM height", "z [m]", &height),
        ("lambda", "omega^2 and lambda", "[1/s^2]", &stiffness),
    ] {
        files.extend(line_chart(
            dir,
            &format!("{stem}_{suffix}"),
            &format!("{what}, {title}"),
            "time [s]",
            unit,
            list,
            false,
        )?);
    }
    Ok(files)
}

/// One run's outcome as JSON (the fall time from the last push before it).
fn outcome(r: &Run, pushes: &[(f64, f64)]) -> Value {
    let fall = r.fall_time.map(|t| {
        let last = pushes.iter().rev().find(|p| p.0 <= t + 1e-9).map_or(0.0, |p| p.0);
        t - last
    });
    json!({"recovered": r.recovered, "fall_time_after_push_s": fall})
}

/// The pendulum law's vertical DCM row weight: the height strategy (the robot's configuration
/// has it off, docs/stabilizers.md).
pub const VERTICAL_WEIGHT: f64 = 1e-3;

/// The law's parameters `robot` with the pendulum's own [`HEIGHT_RANGE`] and the height
/// strategy's light vertical row [`VERTICAL_WEIGHT`].
pub fn pendulum_params(robot: &Params) -> Params {
    let w_dcm = [robot.w_dcm[0], robot.w_dcm[1], VERTICAL_WEIGHT];
    Params { dcm_height_range: HEIGHT_RANGE, w_dcm, ..*robot }
}

/// Runs `mode` under both laws with `params` (see [`pendulum_params`]); writes the figures into
/// `out` when given. Returns the report.
pub fn run(params: &Params, mode: Mode, out: Option<&Path>) -> Result<(Value, Vec<PathBuf>), String> {
    let mut files = Vec::new();
    if out.is_some() && mode != Mode::Bisect {
        register_font()?;
    }
    let laws = [Law::Dcm3d, Law::Vhip4d];
    let result = match mode {
        Mode::Single => {
            let mut rows = Vec::new();
            for push in PUSHES {
                let pushes = [(PUSH_TIME, push)];
                let runs = laws.map(|law| (law, simulate(law, &pushes, params)));
                let mut row = json!({"push_mps": push, "impulse_ns": (MASS * push * 10.0).round() / 10.0});
                for (law, r) in &runs {
                    row[law.key()] = outcome(r, &pushes);
                }
                rows.push(row);
                if let Some(dir) = out {
                    let stem = format!("vhip_push_{:03}", (push * 100.0).round() as u32);
                    let title = format!("push {push} m/s ({:.1} N s)", MASS * push);
                    files.extend(figures(dir, &stem, &title, &runs)?);
                }
            }
            json!({"pushes": rows})
        }
        Mode::Protocol => {
            let runs = laws.map(|law| (law, simulate(law, &PROTOCOL, params)));
            if let Some(dir) = out {
                files.extend(figures(dir, "vhip_protocol", "pushes 0.08, 0.12, 0.18 m/s", &runs)?);
            }
            let mut row = json!({"pushes": PROTOCOL.iter().map(|(t, v)| json!({"time_s": t, "push_mps": v})).collect::<Vec<_>>()});
            for (law, r) in &runs {
                row[law.key()] = outcome(r, &PROTOCOL);
            }
            json!({"protocol": row})
        }
        Mode::Bisect => {
            let mut row = json!({"resolution_mps": BISECTION.2});
            let mut limits = [0.0; 2];
            for (i, law) in laws.iter().enumerate() {
                limits[i] = largest_recovered(*law, params)?;
                row[law.key()] = json!({"largest_push_mps": limits[i], "impulse_ns": MASS * limits[i]});
            }
            row["vhip_over_dcm_percent"] = json!(100.0 * (limits[1] / limits[0] - 1.0));
            json!({"largest_recovered": row})
        }
    };
    let mut report = json!({
        "mass_kg": MASS,
        "com_height_m": HEIGHT,
        "contact_half_size_m": HALF_SIZE,
        "k": params.k,
        "lambda_bounds_ratio": [params.lambda_min_ratio, params.lambda_max_ratio],
        "dcm_height_range_m": params.dcm_height_range,
        "dcm_height_lookahead_s": params.dcm_height_lookahead,
        "w_dcm": params.w_dcm,
        "w_omega": params.w_omega,
    });
    for (k, v) in result.as_object().expect("an object") {
        report[k] = v.clone();
    }
    Ok((report, files))
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::pendulum::lipm_omega;

    #[test]
    fn both_laws_recover_the_two_smaller_pushes_within_the_contact_limits() {
        let params = pendulum_params(&Params::default());
        for push in [0.08, 0.12] {
            for law in [Law::Dcm3d, Law::Vhip4d] {
                let r = simulate(law, &[(PUSH_TIME, push)], &params);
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
    fn a_push_whose_capture_point_leaves_the_contact_topples_the_3d_law_and_not_the_4d_one() {
        // 0.18 m/s: xi = 0.18 / 3.5 = 5.1 cm > 5 cm, the ZMP cannot reach it; the 4D law raises
        // lambda while the ZMP is on the edge and brakes the CoM sideways as it rises.
        let params = pendulum_params(&Params::default());
        let r = simulate(Law::Dcm3d, &[(PUSH_TIME, 0.18)], &params);
        assert!(!r.recovered && r.fall_time.is_some());
        let r = simulate(Law::Vhip4d, &[(PUSH_TIME, 0.18)], &params);
        assert!(r.recovered, "fell at {:?}", r.fall_time);
        let peak = r.trace.iter().map(|s| s.lambda).fold(0.0, f64::max);
        assert!(peak > 1.5 * GRAVITY / HEIGHT, "lambda raised: peak {peak}");
        let top = r.trace.iter().map(|s| s.com.z).fold(0.0, f64::max);
        assert!(top > HEIGHT + 0.01, "the CoM rises: {top}");
    }

    #[test]
    fn the_reference_sequence_of_pushes_topples_the_3d_law_and_not_the_4d_one() {
        let params = pendulum_params(&Params::default());
        let r = simulate(Law::Dcm3d, &PROTOCOL, &params);
        assert!(!r.recovered && r.fall_time.is_some_and(|t| t > PROTOCOL[2].0), "{:?}", r.fall_time);
        let r = simulate(Law::Vhip4d, &PROTOCOL, &params);
        assert!(r.recovered, "fell at {:?}", r.fall_time);
    }

    #[test]
    fn the_4d_law_recovers_pushes_at_least_8_percent_larger_than_the_3d_law() {
        let params = pendulum_params(&Params::default());
        let dcm = largest_recovered(Law::Dcm3d, &params).unwrap();
        let vhip = largest_recovered(Law::Vhip4d, &params).unwrap();
        // The 3D law's limit is the capture point on the edge: 0.05 m x omega = 0.1751 m/s.
        assert!((dcm - 0.05 * lipm_omega(HEIGHT)).abs() < 2e-3, "{dcm}");
        assert!(vhip >= 1.08 * dcm, "4D {vhip} vs 3D {dcm}");
    }
}
