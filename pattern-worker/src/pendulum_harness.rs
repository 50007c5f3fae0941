//! The pendulum-level benchmark of the pattern generators (issue 5): each generator closed-loop
//! on an ideal inverted pendulum at 5 ms: the variable-height pendulum `cdd = lambda (c - r) + g`
//! with the contact point `r` on the ground and the stiffness `lambda` held for each period,
//! integrated exactly. The LIPM generators ask for `lambda = g / 1.0 m` (the LIPM at its height);
//! the VHIP generator chooses `lambda` with the capture problem, and also runs the benchmark
//! starting 5 cm below its height, which it must regain while walking.
//!
//! The benchmark: CoM height 1.0 m; feet starting at y = +-0.1; six footsteps L(0.2, 0.1),
//! R(0.4, -0.1), L(0.6, 0.1), R(0.8, -0.1), L(0.6, 0.1), R(0.6, -0.1), one per second from
//! t = 2 s, each reached by a 0.2 s ZMP transition; foot ZMP limits of +-0.1 m (x) by +-0.05 m
//! (y) around each foot; CoM velocity impulses of 0.05 m/s at t = 4.5 s (sideways, +y) and 8.5 s
//! (forward, +x); 10 s in all. Pass: the ZMP within the limits throughout, the final CoM within
//! 1 cm of the final support centre, the final CoM speed below 1 cm/s.
//!
//! Interpretation of the schedule (a pendulum has no swing): the support is a sequence of
//! phases, the initial stance (the hull of both feet, centre the midpoint) until t = 2 s, then
//! each footstep for 1 s, then the final stance (the hull of the last two footsteps) from 8 s on;
//! during the first 0.2 s of a phase the ZMP may be anywhere in the hull of the previous phase's
//! region and the new one, and its reference moves linearly between their centres.

use nalgebra::{Vector2, Vector3};
use robot_model::convex_polygon::ConvexPolygon;
use robot_model::pendulum::lipm_omega;
use robot_model::pendulum::lipm_step;

use crate::capture_problem::{CaptureProblem, Params as CaptureParams};
use crate::foot_guided;
use crate::lmpc::{AxisInput, Lmpc, Params as LmpcParams};

/// Control period [s].
pub const DT: f64 = 0.005;
/// CoM height [m].
pub const HEIGHT: f64 = 1.0;
/// Duration [s].
pub const DURATION: f64 = 10.0;
/// ZMP transition at the start of each phase [s].
pub const TRANSITION: f64 = 0.2;
/// Foot ZMP half-sizes [m].
pub const HALF: [f64; 2] = [0.1, 0.05];
/// CoM velocity impulses: time [s], velocity change [m/s].
pub const IMPULSES: [(f64, [f64; 2]); 2] = [(4.5, [0.0, 0.05]), (8.5, [0.05, 0.0])];

/// An axis-aligned region of the support [m].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// Lower corner.
    pub min: Vector2<f64>,
    /// Upper corner.
    pub max: Vector2<f64>,
}

impl Region {
    fn foot(x: f64, y: f64) -> Self {
        Self { min: Vector2::new(x - HALF[0], y - HALF[1]), max: Vector2::new(x + HALF[0], y + HALF[1]) }
    }

    fn hull_of(a: &Self, b: &Self) -> Self {
        Self { min: a.min.inf(&b.min), max: a.max.sup(&b.max) }
    }

    /// Centre.
    pub fn centre(&self) -> Vector2<f64> {
        0.5 * (self.min + self.max)
    }

    fn lerp(a: &Self, b: &Self, s: f64) -> Self {
        Self { min: a.min + (b.min - a.min) * s, max: a.max + (b.max - a.max) * s }
    }

    fn contains(&self, p: &Vector2<f64>, tol: f64) -> bool {
        p.x >= self.min.x - tol && p.x <= self.max.x + tol && p.y >= self.min.y - tol && p.y <= self.max.y + tol
    }

    fn corners(&self) -> [Vector2<f64>; 4] {
        [self.min, Vector2::new(self.max.x, self.min.y), self.max, Vector2::new(self.min.x, self.max.y)]
    }
}

/// One support phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phase {
    /// Start [s].
    pub start: f64,
    /// End [s].
    pub end: f64,
    /// Support region once the transition is over.
    pub region: Region,
    /// ZMP target (the region's centre).
    pub centre: Vector2<f64>,
}

/// The benchmark's phases.
pub fn phases() -> Vec<Phase> {
    let steps = [(0.2, 0.1), (0.4, -0.1), (0.6, 0.1), (0.8, -0.1), (0.6, 0.1), (0.6, -0.1)];
    let initial = Region::hull_of(&Region::foot(0.0, 0.1), &Region::foot(0.0, -0.1));
    let mut phases = vec![Phase { start: 0.0, end: 2.0, region: initial, centre: initial.centre() }];
    for (k, (x, y)) in steps.iter().enumerate() {
        let r = Region::foot(*x, *y);
        let start = 2.0 + k as f64;
        phases.push(Phase { start, end: start + 1.0, region: r, centre: r.centre() });
    }
    let (a, b) = (steps[4], steps[5]);
    let last = Region::hull_of(&Region::foot(a.0, a.1), &Region::foot(b.0, b.1));
    phases.push(Phase { start: 8.0, end: f64::INFINITY, region: last, centre: last.centre() });
    phases
}

/// The phase at time `t`.
pub fn phase_index(phases: &[Phase], t: f64) -> usize {
    phases.iter().rposition(|p| t >= p.start).unwrap_or(0)
}

/// ZMP reference, the region the ZMP is held in by the generators (the previous and the new
/// region interpolated during a transition: inside their hull), and the region it is checked
/// against (the hull itself during a transition).
pub fn support_at(phases: &[Phase], t: f64) -> (Vector2<f64>, Region, Region) {
    let k = phase_index(phases, t);
    let p = &phases[k];
    let s = ((t - p.start) / TRANSITION).clamp(0.0, 1.0);
    if k == 0 || s >= 1.0 {
        return (p.centre, p.region, p.region);
    }
    let q = &phases[k - 1];
    (q.centre + (p.centre - q.centre) * s, Region::lerp(&q.region, &p.region, s), Region::hull_of(&q.region, &p.region))
}

/// Whether `p` is inside the convex hull of two rectangles (exactly, not their bounding box).
fn in_hull_of_two(a: &Region, b: &Region, p: &Vector2<f64>, tol: f64) -> bool {
    let mut corners = [Vector2::zeros(); 8];
    corners[..4].copy_from_slice(&a.corners());
    corners[4..].copy_from_slice(&b.corners());
    ConvexPolygon::hull(&mut corners).signed_distance(p) >= -tol
}

/// A pattern generator closed on the pendulum: the ZMP to hold for the next period.
pub trait Controller {
    /// Name for reports.
    fn name(&self) -> &'static str;
    /// ZMP for `[t, t + DT)` given the CoM position and velocity and the ZMP held until now.
    fn zmp(
        &mut self,
        t: f64,
        com: &Vector2<f64>,
        com_velocity: &Vector2<f64>,
        zmp_before: &Vector2<f64>,
    ) -> Vector2<f64>;
    /// Contact point (horizontal) and stiffness `lambda` [1/s^2] for `[t, t + DT)` given the
    /// CoM's 3D position and velocity; by default the LIPM at the benchmark's height.
    fn contact(
        &mut self,
        t: f64,
        com: &Vector3<f64>,
        com_velocity: &Vector3<f64>,
        zmp_before: &Vector2<f64>,
    ) -> (Vector2<f64>, f64) {
        (self.zmp(t, &com.xy(), &com_velocity.xy(), zmp_before), robot_model::pendulum::GRAVITY / HEIGHT)
    }
}

/// What a run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Largest distance of the ZMP outside its limits [m] (0: always inside).
    pub zmp_excess_max: f64,
    /// Periods with the ZMP outside its limits.
    pub zmp_outside_periods: usize,
    /// Final CoM's distance to the final support centre [m].
    pub final_com_error: f64,
    /// Final CoM speed, horizontal [m/s].
    pub final_com_speed: f64,
    /// Final CoM height's distance to the benchmark's [m].
    pub final_height_error: f64,
    /// Final CoM vertical speed [m/s].
    pub final_vertical_speed: f64,
    /// Samples (t, com, zmp) every period.
    pub trajectory: Vec<(f64, Vector2<f64>, Vector2<f64>)>,
    /// Solve times [ns] of the controller, one per period.
    pub solve_ns: Vec<u64>,
}

impl Outcome {
    /// The benchmark's pass criteria.
    pub fn passed(&self) -> bool {
        self.zmp_outside_periods == 0
            && self.final_com_error < 0.01
            && self.final_com_speed < 0.01
            && self.final_height_error < 0.01
            && self.final_vertical_speed < 0.01
    }
}

/// Runs `controller` through the benchmark.
pub fn run(controller: &mut dyn Controller) -> Outcome {
    run_with(controller, &IMPULSES)
}

/// Adds to the CoM velocity `cd` the impulses (time [s], velocity change [m/s]) due at `t`, and
/// removes them from `impulses`.
pub fn apply_impulses(impulses: &mut Vec<(f64, [f64; 2])>, t: f64, cd: &mut Vector2<f64>) {
    impulses.retain(|(at, dv)| {
        let due = t + 1e-9 >= *at;
        if due {
            *cd += Vector2::new(dv[0], dv[1]);
        }
        !due
    });
}

/// Runs `controller` through the benchmark's schedule with the given CoM velocity impulses.
pub fn run_with(controller: &mut dyn Controller, impulses: &[(f64, [f64; 2])]) -> Outcome {
    run_from_height(controller, HEIGHT, impulses)
}

/// Runs `controller` through the benchmark's schedule from the CoM height `height` [m].
pub fn run_from_height(controller: &mut dyn Controller, height: f64, impulses: &[(f64, [f64; 2])]) -> Outcome {
    let phases = phases();
    let g = robot_model::pendulum::GRAVITY;
    let mut c = phases[0].centre;
    let mut cd = Vector2::zeros();
    let (mut cz, mut czd) = (height, 0.0);
    let mut z = c;
    let steps = (DURATION / DT).round() as usize;
    let mut outcome = Outcome {
        zmp_excess_max: 0.0,
        zmp_outside_periods: 0,
        final_com_error: 0.0,
        final_com_speed: 0.0,
        final_height_error: 0.0,
        final_vertical_speed: 0.0,
        trajectory: Vec::with_capacity(steps),
        solve_ns: Vec::with_capacity(steps),
    };
    let mut impulses = impulses.to_vec();
    for k in 0..steps {
        let t = k as f64 * DT;
        apply_impulses(&mut impulses, t, &mut cd);
        let start = std::time::Instant::now();
        let (contact, lambda) = controller.contact(t, &Vector3::new(c.x, c.y, cz), &Vector3::new(cd.x, cd.y, czd), &z);
        z = contact;
        outcome.solve_ns.push(start.elapsed().as_nanos() as u64);
        // Checked at the start and the end of the period (the region moves in transitions).
        for tc in [t, t + DT - 1e-9] {
            let k = phase_index(&phases, tc);
            let p = &phases[k];
            let inside = if k > 0 && tc - p.start < TRANSITION {
                in_hull_of_two(&phases[k - 1].region, &p.region, &z, 1e-9)
            } else {
                p.region.contains(&z, 1e-9)
            };
            if !inside {
                let (_, _, check) = support_at(&phases, tc);
                let excess = (check.min - z).sup(&(z - check.max)).sup(&Vector2::zeros()).norm().max(1e-9);
                outcome.zmp_excess_max = outcome.zmp_excess_max.max(excess);
                outcome.zmp_outside_periods += 1;
                break;
            }
        }
        outcome.trajectory.push((t, c, z));
        // cdd = lambda (c - r) + g with lambda held: horizontally the LIPM of omega = sqrt(lambda)
        // about r, vertically the same about g / lambda.
        let omega = lambda.sqrt();
        lipm_step(&mut c, &mut cd, &z, omega, DT);
        let (mut v, mut vd) = (Vector2::new(cz, 0.0), Vector2::new(czd, 0.0));
        lipm_step(&mut v, &mut vd, &Vector2::new(g / lambda, 0.0), omega, DT);
        (cz, czd) = (v.x, vd.x);
    }
    let goal = phases.last().expect("phases").centre;
    outcome.final_com_error = (c - goal).norm();
    outcome.final_com_speed = cd.norm();
    outcome.final_height_error = (cz - HEIGHT).abs();
    outcome.final_vertical_speed = czd.abs();
    outcome
}

/// Weight of the DCM tracking term the pendulum benchmark's LMPC adds (`Params::weight_dcm`,
/// this project's addition to docs/design.md §6's cost: without it the benchmark passes as well, with
/// 1.5 mm instead of 0.3 mm of final error).
pub const DCM_WEIGHT: f64 = 10.0;

/// The LMPC closed on the measured pendulum state every period (docs/design.md §6's closed-loop option),
/// with a DCM tracking term on the reference DCM of the ZMP reference.
#[derive(Debug, Clone)]
pub struct LmpcController {
    lmpc: Lmpc,
    phases: Vec<Phase>,
    reference: ReferenceDcm,
    /// Periods in which the solve failed and the ZMP was held.
    pub failures: usize,
    /// Periods whose ZMP had to be clamped into the current region.
    pub clamped: usize,
}

impl LmpcController {
    /// The LMPC of docs/design.md §6 (N = 16 steps of 0.1 s) for the benchmark's pendulum.
    pub fn new() -> Self {
        Self::with_params(LmpcParams { weight_dcm: DCM_WEIGHT, ..LmpcParams::hrp4(HEIGHT) })
    }

    /// The LMPC with other parameters.
    pub fn with_params(params: LmpcParams) -> Self {
        let phases = phases();
        let reference = ReferenceDcm::new(&phases, params.omega);
        Self { lmpc: Lmpc::new(params), phases, reference, failures: 0, clamped: 0 }
    }
}

impl Default for LmpcController {
    fn default() -> Self {
        Self::new()
    }
}

impl Controller for LmpcController {
    fn name(&self) -> &'static str {
        "lmpc"
    }

    fn zmp(&mut self, t: f64, com: &Vector2<f64>, cd: &Vector2<f64>, zmp_before: &Vector2<f64>) -> Vector2<f64> {
        let p = *self.lmpc.params();
        let n = p.horizon;
        let w2 = p.omega * p.omega;
        let mut out = *zmp_before;
        for axis in 0..2 {
            let mut zr = [0.0; 32];
            let mut xr = [0.0; 32];
            let mut lo = [0.0; 32];
            let mut hi = [0.0; 32];
            for k in 0..n {
                let (r, allowed, _) = support_at(&self.phases, t + (k + 1) as f64 * p.step);
                zr[k] = r[axis];
                xr[k] = self.reference.at(t + (k + 1) as f64 * p.step)[axis];
                lo[k] = allowed.min[axis];
                hi[k] = allowed.max[axis];
            }
            let state = Vector3::new(com[axis], cd[axis], w2 * (com[axis] - zmp_before[axis]));
            // docs/design.md §6: the DCM at the horizon's end on the last ZMP reference.
            let terminal_dcm = zr[n - 1];
            let input = AxisInput {
                state,
                zmp_ref: &zr[..n],
                zmp_min: &lo[..n],
                zmp_max: &hi[..n],
                velocity_ref: &[0.0; 32][..n],
                dcm_ref: &xr[..n],
                terminal_dcm,
            };
            match self.lmpc.solve(&input) {
                Ok(jerks) => {
                    // The plant holds the ZMP for the period: hold the one planned for the end
                    // of it. (The middle of the period would be the better sample of the
                    // planned curve, but each re-solve starts from the held value, so that
                    // would advance the ZMP by half a period per period: it would move at half
                    // the planned rate, which destabilised the loop.)
                    let j0 = jerks[0];
                    let next = Lmpc::integrate(&state, j0, DT);
                    out[axis] = next[0] - next[2] / w2;
                }
                Err(_) => self.failures += 1,
            }
        }
        let (_, allowed, _) = support_at(&self.phases, t);
        let clamped =
            Vector2::new(out.x.clamp(allowed.min.x, allowed.max.x), out.y.clamp(allowed.min.y, allowed.max.y));
        if clamped != out {
            self.clamped += 1;
        }
        clamped
    }
}

/// The reference DCM of the benchmark's ZMP reference (transitions included): the stable
/// solution of `xi' = omega (xi - z_ref)`, integrated backwards from the final stance on a 1 ms
/// grid.
#[derive(Debug, Clone)]
pub struct ReferenceDcm {
    grid: Vec<Vector2<f64>>,
    dt: f64,
}

impl ReferenceDcm {
    /// The reference DCM of `phases` for the pendulum frequency `omega`, to [`DURATION`] (+1 s).
    pub fn new(phases: &[Phase], omega: f64) -> Self {
        let dt = 1e-3;
        let n = ((DURATION + 1.0) / dt).round() as usize;
        let mut grid = vec![Vector2::zeros(); n + 1];
        grid[n] = support_at(phases, n as f64 * dt).0;
        let decay = (-omega * dt).exp();
        for k in (0..n).rev() {
            let z = support_at(phases, (k as f64 + 0.5) * dt).0;
            grid[k] = z + (grid[k + 1] - z) * decay;
        }
        Self { grid, dt }
    }

    /// At time `t` (linear interpolation).
    pub fn at(&self, t: f64) -> Vector2<f64> {
        let x = (t / self.dt).clamp(0.0, (self.grid.len() - 1) as f64);
        let k = (x.floor() as usize).min(self.grid.len() - 2);
        let s = x - k as f64;
        self.grid[k] * (1.0 - s) + self.grid[k + 1] * s
    }
}

/// Foot-guided control: in each phase the ZMP with the least deviation from the reference ZMP
/// that brings the DCM back onto the reference DCM by the end of the phase
/// ([`foot_guided::tracking_zmp`]), clamped into the region; in the final stance (no end) a DCM
/// feedback onto the reference.
#[derive(Debug, Clone)]
pub struct FootGuidedController {
    phases: Vec<Phase>,
    reference: ReferenceDcm,
    omega: f64,
    /// Periods whose ZMP had to be clamped.
    pub clamped: usize,
}

impl FootGuidedController {
    /// Foot-guided control for the benchmark.
    pub fn new() -> Self {
        let phases = phases();
        let omega = lipm_omega(HEIGHT);
        let reference = ReferenceDcm::new(&phases, omega);
        Self { phases, reference, omega, clamped: 0 }
    }
}

impl Default for FootGuidedController {
    fn default() -> Self {
        Self::new()
    }
}

/// Gain of the final stance's DCM feedback (`z = z_ref + k (xi - xi_ref)`; k > 1 is stable).
const FINAL_DCM_GAIN: f64 = 3.0;

impl Controller for FootGuidedController {
    fn name(&self) -> &'static str {
        "foot-guided"
    }

    fn zmp(&mut self, t: f64, com: &Vector2<f64>, cd: &Vector2<f64>, _zmp_before: &Vector2<f64>) -> Vector2<f64> {
        self.zmp_with_omega(t, com, cd, self.omega)
    }
}

impl FootGuidedController {
    /// The ZMP for the natural frequency `omega` (the LIPM's, or a VHIP's `omega(t)`).
    fn zmp_with_omega(&mut self, t: f64, com: &Vector2<f64>, cd: &Vector2<f64>, omega: f64) -> Vector2<f64> {
        let k = phase_index(&self.phases, t);
        let p = &self.phases[k];
        let xi = com + cd / omega;
        let (z_ref, allowed, _) = support_at(&self.phases, t);
        let xi_ref = self.reference.at(t);
        let z = if p.end.is_finite() {
            foot_guided::tracking_zmp(&xi, &xi_ref, &z_ref, omega, p.end - t)
        } else {
            z_ref + (xi - xi_ref) * FINAL_DCM_GAIN
        };
        let rect = foot_guided::Rect { min: allowed.min, max: allowed.max };
        let clamped = rect.clamp(&z);
        if clamped != z {
            self.clamped += 1;
        }
        clamped
    }
}

/// The walking VHIP of the worker on the pendulum: every period, the vertical capture problem
/// from the CoM height and vertical velocity to rest at the benchmark's height gives `omega(0)`
/// and the stiffness to apply now (its first interval's `lambda`); the contact point is
/// foot-guided control's tracking ZMP with that `omega(0)`, clamped into the allowed region.
#[derive(Debug, Clone)]
pub struct VhipController {
    guided: FootGuidedController,
    problem: CaptureProblem,
    omega_bounds: [f64; 2],
    /// Capture problems without a solution (the period then used the LIPM stiffness).
    pub failures: usize,
    /// Largest residual of the boundedness condition over the solutions [m/s].
    pub residual_max: f64,
}

impl VhipController {
    /// The VHIP generator for the benchmark.
    pub fn new() -> Self {
        let problem = CaptureProblem::new(CaptureParams::for_height(HEIGHT));
        let omega_bounds = problem.params().omega_bounds();
        Self { guided: FootGuidedController::new(), problem, omega_bounds, failures: 0, residual_max: 0.0 }
    }

    /// Periods whose contact point had to be clamped.
    pub fn clamped(&self) -> usize {
        self.guided.clamped
    }
}

impl Default for VhipController {
    fn default() -> Self {
        Self::new()
    }
}

impl Controller for VhipController {
    fn name(&self) -> &'static str {
        "vhip"
    }

    fn zmp(&mut self, t: f64, com: &Vector2<f64>, cd: &Vector2<f64>, zmp_before: &Vector2<f64>) -> Vector2<f64> {
        self.guided.zmp(t, com, cd, zmp_before)
    }

    fn contact(
        &mut self,
        t: f64,
        com: &Vector3<f64>,
        cd: &Vector3<f64>,
        _zmp_before: &Vector2<f64>,
    ) -> (Vector2<f64>, f64) {
        let lipm = robot_model::pendulum::GRAVITY / HEIGHT;
        let (omega, lambda) = match self.problem.solve_vertical(com.z, cd.z, 0.0, self.omega_bounds) {
            Ok(sol) => {
                self.residual_max = self.residual_max.max(sol.boundedness_residual(com.z, cd.z).abs());
                (sol.omega0, sol.lambda_at(1.0))
            }
            Err(_) => {
                self.failures += 1;
                (lipm.sqrt(), lipm)
            }
        };
        (self.guided.zmp_with_omega(t, &com.xy(), &cd.xy(), omega), lambda)
    }
}

/// Solve-time percentiles [us] of an outcome: (p50, p99, max).
pub fn solve_percentiles_us(outcome: &Outcome) -> (f64, f64, f64) {
    let mut v = outcome.solve_ns.clone();
    v.sort_unstable();
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] as f64 * 1e-3;
    (at(0.5), at(0.99), at(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_is_the_benchmark() {
        let p = phases();
        assert_eq!(p.len(), 8);
        assert_eq!(p[1].centre, Vector2::new(0.2, 0.1));
        assert_eq!(p[6].centre, Vector2::new(0.6, -0.1));
        assert_eq!(p[7].centre, Vector2::new(0.6, 0.0));
        let (r, allowed, hull) = support_at(&p, 2.1);
        assert!((r - Vector2::new(0.1, 0.05)).norm() < 1e-12, "halfway through the first transition: {r:?}");
        assert!(hull.contains(&allowed.min, 1e-12) && hull.contains(&allowed.max, 1e-12));
    }

    #[test]
    fn the_exact_hull_test_excludes_the_corners_of_the_bounding_box() {
        let (a, b) = (Region::foot(0.0, 0.1), Region::foot(0.2, -0.1));
        assert!(in_hull_of_two(&a, &b, &Vector2::new(0.1, 0.0), 0.0));
        assert!(!in_hull_of_two(&a, &b, &Vector2::new(-0.09, -0.14), 0.0), "a bounding-box corner");
    }

    #[test]
    fn the_lmpc_passes_the_pendulum_benchmark() {
        let mut c = LmpcController::new();
        let o = run(&mut c);
        let (p50, p99, _) = solve_percentiles_us(&o);
        eprintln!(
            "lmpc: zmp excess max {:.4} m ({} periods), final CoM error {:.4} m, speed {:.4} m/s, clamped {}, terminal fallbacks {}, solve (both axes) p50 {p50:.0} us p99 {p99:.0} us",
            o.zmp_excess_max, o.zmp_outside_periods, o.final_com_error, o.final_com_speed, c.clamped, c.lmpc.fallbacks
        );
        assert_eq!(c.failures, 0);
        assert!(o.passed(), "{:?}", (o.zmp_excess_max, o.zmp_outside_periods, o.final_com_error, o.final_com_speed));
    }

    #[test]
    fn the_lmpc_without_dcm_tracking_passes_too() {
        // docs/design.md §6's cost (jerk, ZMP, CoM velocity) alone.
        let params = LmpcParams { weight_dcm: 0.0, ..LmpcParams::hrp4(HEIGHT) };
        let mut c = LmpcController::with_params(params);
        let o = run(&mut c);
        eprintln!(
            "lmpc (no DCM term): final CoM error {:.4} m, speed {:.4} m/s, clamped {}",
            o.final_com_error, o.final_com_speed, c.clamped
        );
        assert!(o.passed());
    }

    #[test]
    fn the_vhip_passes_the_pendulum_benchmark_and_regains_its_height_while_walking() {
        for start in [HEIGHT, HEIGHT - 0.05] {
            let mut c = VhipController::new();
            let o = run_from_height(&mut c, start, &IMPULSES);
            eprintln!(
                "vhip from {start} m: zmp excess max {:.4} m ({} periods), final CoM error {:.4} m, speed {:.4} m/s, height error {:.4} m, vertical speed {:.4} m/s, clamped {}, residual max {:.1e}",
                o.zmp_excess_max, o.zmp_outside_periods, o.final_com_error, o.final_com_speed, o.final_height_error,
                o.final_vertical_speed, c.clamped(), c.residual_max
            );
            assert_eq!(c.failures, 0);
            // The boundedness condition holds on every solution.
            assert!(c.residual_max < 1e-7, "{}", c.residual_max);
            assert!(
                o.passed(),
                "{start}: {:?}",
                (
                    o.zmp_outside_periods,
                    o.final_com_error,
                    o.final_com_speed,
                    o.final_height_error,
                    o.final_vertical_speed
                )
            );
        }
    }

    #[test]
    fn foot_guided_control_passes_the_pendulum_benchmark() {
        let mut c = FootGuidedController::new();
        let o = run(&mut c);
        eprintln!(
            "foot-guided: zmp excess max {:.4} m ({} periods), final CoM error {:.4} m, speed {:.4} m/s, clamped {}",
            o.zmp_excess_max, o.zmp_outside_periods, o.final_com_error, o.final_com_speed, c.clamped
        );
        assert!(o.passed(), "{:?}", (o.zmp_excess_max, o.zmp_outside_periods, o.final_com_error, o.final_com_speed));
    }
}
