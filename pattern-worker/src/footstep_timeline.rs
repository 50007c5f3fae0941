//! A footstep plan laid out in time on the control grid: what every generator needs at each
//! instant of the walk (contact phase, ZMP reference and the box the ZMP must stay in, the
//! reference DCM, the CoM height, the sole targets with their swing trajectories).
//!
//! Phases, in pattern time `t` (the rt-loop's control time, cycle x period):
//! * standing in the initial stance until [`WALK_START_S`] (the robot settles on its feet after
//!   the HAL's start);
//! * per step `s` landing on contact `c = s + 2`: a double support (the plan's
//!   `init_dsp_duration` for the first step, the step's `double_support_duration` after) in
//!   which the ZMP reference moves linearly from the previous support (the stance midpoint for
//!   the first step) to the next support foot, contact `c - 1`, and the left-foot ratio with it;
//!   then a single support on contact `c - 1` while the other foot swings from contact `c - 2`
//!   to `c` ([`crate::swing`]);
//! * a final double support (`final_dsp_duration`) moving the ZMP to the final stance's
//!   midpoint, then standing there.
//!
//! The ZMP box of a support foot is its sole rectangle shrunk by [`ZMP_MARGIN_M`] (for a yawed
//! foot, a box inside the rotated rectangle); during a double support the box moves linearly
//! from the previous support's box to the next (so it stays inside their hull). The CoM height
//! is `com_height` above the ground level of the support, which changes (minimum jerk) over the
//! double support and the first [`LEVEL_SSP_SHARE`] of the single support that follow a step
//! onto a different height (stairs). The
//! reference DCM is the stable solution of `xi' = omega (xi - z_ref)`, integrated backwards from
//! the final stance.

use nalgebra::{Vector2, Vector3};
use robot_model::footstep_plan::{Foot, Plan};
use robot_model::pendulum::lipm_omega;
use robot_model::RobotConfig;
use shm_types::{ContactPhase, PreviewFoothold};

use crate::swing::{min_jerk, LandingMove, Swing};

/// Standing time before the plan's first double support [s].
pub const WALK_START_S: f64 = 1.0;
/// Takeoff pitch (toe down) of a swing stepping up by more than [`STEP_UP_M`] [rad]
/// ([`Swing::with_takeoff_pitch`]): the trailing foot, lifted behind the body, stays within the
/// ankle's range.
pub const STEP_UP_TAKEOFF_PITCH: f64 = 0.25;
/// Standing on the support foot after a halted swing has landed, before the walk resumes [s]
/// ([`FootstepTimeline::resume_at`]).
pub const RESUME_PAUSE_S: f64 = 0.3;
/// A CoM at rest further than this from the support foot's centre in single support is still on
/// both feet ([`FootstepTimeline::resume_at`]) [m].
pub const RESUME_OFF_SUPPORT_M: f64 = 0.03;
/// Rise above which a step is a step up [m].
pub const STEP_UP_M: f64 = 0.05;
/// Share of the single support by the end of which the CoM height has reached a new support
/// level (the change starts with the double support before it). On the HRP-4 staircase the
/// support knee, bent deepest at the start of each step up, must straighten early enough for
/// the shin to clear the next nosing: 0.9-1.0 let it touch, 0.6-0.7 climb clean, 0.4-0.5 rise
/// too fast and fall (the climb measured with each).
pub const LEVEL_SSP_SHARE: f64 = 0.65;
/// Margin of the ZMP boxes inside the sole rectangles [m].
pub const ZMP_MARGIN_M: f64 = 0.02;

/// An axis-aligned box of the ground plane [m].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZmpBox {
    /// Lower corner.
    pub min: Vector2<f64>,
    /// Upper corner.
    pub max: Vector2<f64>,
}

impl ZmpBox {
    fn hull(a: &Self, b: &Self) -> Self {
        Self { min: a.min.inf(&b.min), max: a.max.sup(&b.max) }
    }

    fn lerp(a: &Self, b: &Self, s: f64) -> Self {
        Self { min: a.min + (b.min - a.min) * s, max: a.max + (b.max - a.max) * s }
    }

    /// Whether `p` is inside, within `tol`.
    pub fn contains(&self, p: &Vector2<f64>, tol: f64) -> bool {
        (0..2).all(|i| p[i] >= self.min[i] - tol && p[i] <= self.max[i] + tol)
    }

    /// `p` clamped into the box.
    pub fn clamp(&self, p: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(p.x.clamp(self.min.x, self.max.x), p.y.clamp(self.min.y, self.max.y))
    }
}

/// Everything about one instant of the pattern.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Instant {
    /// Contact phase.
    pub phase: ContactPhase,
    /// Step in progress (0 before the first swing; see `shm_types::PreviewSample::step`).
    pub step: u32,
    /// End of the current phase [s] (`INFINITY` when standing at the end).
    pub phase_end: f64,
    /// ZMP reference; `z` is the ground level of the support [m].
    pub zmp: Vector3<f64>,
    /// Where the ZMP must stay.
    pub zmp_box: ZmpBox,
    /// Share of the weight on the left foot.
    pub left_foot_ratio: f64,
    /// Sole targets `[LEFT, RIGHT]`: position [m], yaw and pitch (toe down) [rad].
    pub soles: [(Vector3<f64>, f64, f64); 2],
    /// CoM height reference: position, velocity, acceleration (world z).
    pub com_z: Vector3<f64>,
    /// Reference CoM velocity (the plan's `ref_vel` of the step in progress; zero standing)
    /// [m/s].
    pub ref_vel: Vector2<f64>,
    /// Chest pitch (the plan's `torso_pitch`, reached over the standing time) [rad].
    pub torso_pitch: f64,
}

// A single support carries its swing inline (with its landing moves): a timeline holds a few
// dozen spans, copied when laid out; boxing the swing would only add an allocation per step.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
enum Segment {
    /// Standing in a stance (both soles fixed).
    Stand { zmp: Vector2<f64>, zmp_box: ZmpBox, lfr: f64 },
    /// Double support moving from one support to the next.
    Transfer { from: (Vector2<f64>, ZmpBox, f64), to: (Vector2<f64>, ZmpBox, f64) },
    /// Single support on `support` while `swing` moves.
    Single { swing: Swing, swing_foot: usize, zmp: Vector2<f64>, zmp_box: ZmpBox },
}

#[derive(Debug, Clone, Copy)]
struct Span {
    start: f64,
    end: f64,
    step: u32,
    segment: Segment,
    /// Sole targets when no swing is in progress.
    soles: [(Vector3<f64>, f64, f64); 2],
    /// Reference CoM velocity [m/s].
    ref_vel: Vector2<f64>,
}

/// A ground-level change of the support: from `from` to `to` over `[start, end]`.
#[derive(Debug, Clone, Copy)]
struct LevelChange {
    start: f64,
    end: f64,
    from: f64,
    to: f64,
}

/// The plan on a time grid.
#[derive(Debug, Clone)]
pub struct FootstepTimeline {
    spans: Vec<Span>,
    levels: Vec<LevelChange>,
    initial_level: f64,
    com_height: f64,
    torso_pitch: f64,
    omega: f64,
    dt: f64,
    /// The reference DCM on the grid, from the grid index `dcm_first` on.
    dcm: Vec<Vector2<f64>>,
    dcm_first: usize,
    steps: u32,
    end: f64,
}

/// Half-sizes of the largest axis-aligned box centred in a rectangle of half-sizes `(a, b)`
/// turned by `yaw`. A centred box `(u, v)` is inside iff `u |cos| + v |sin| <= a` and
/// `u |sin| + v |cos| <= b`; the largest area is where both bind, or where one binds at its own
/// optimum (`u |cos| = v |sin| = a / 2`, or the same for `b`) with the other satisfied.
pub fn inscribed_half(a: f64, b: f64, yaw: f64) -> Vector2<f64> {
    let (c, s) = (yaw.cos().abs(), yaw.sin().abs());
    let inside = |u: f64, v: f64| u > 0.0 && v > 0.0 && u * c + v * s <= a + 1e-12 && u * s + v * c <= b + 1e-12;
    let det = c * c - s * s;
    let mut candidates = [(0.0, 0.0); 3];
    if det.abs() > 1e-12 {
        candidates[0] = ((a * c - b * s) / det, (b * c - a * s) / det);
    }
    if s > 1e-12 {
        candidates[1] = (a / (2.0 * c.max(1e-12)), a / (2.0 * s));
        candidates[2] = (b / (2.0 * s), b / (2.0 * c.max(1e-12)));
    }
    candidates
        .iter()
        .filter(|(u, v)| inside(*u, *v))
        .max_by(|p, q| (p.0 * p.1).total_cmp(&(q.0 * q.1)))
        .map_or(Vector2::new(0.005, 0.005), |&(u, v)| Vector2::new(u, v))
}

impl FootstepTimeline {
    /// Lays out `plan` for the soles of `config`, with the reference DCM on a grid of `dt` [s].
    pub fn new(plan: &Plan, config: &RobotConfig, dt: f64) -> Self {
        Self::starting(plan, config, dt, WALK_START_S, 0)
    }

    /// [`FootstepTimeline::new`] for a walk whose first double support starts at `start` [s]
    /// (standing in the initial stance before) and whose steps are numbered from `first_step`
    /// (a walk on command goes on from the stance an earlier walk stopped in: the rt-loop counts
    /// its steps on).
    pub fn starting(plan: &Plan, config: &RobotConfig, dt: f64, start: f64, first_step: u32) -> Self {
        Self::starting_from(plan, config, dt, start, first_step, 0.0)
    }

    /// [`FootstepTimeline::starting`] whose reference DCM is integrated back to `dcm_from` [s]
    /// only (on the same grid: the values are those of the whole integration), and held there
    /// before: a walk on command, laid out anew at every re-plan, would otherwise integrate its
    /// whole past each time, and its re-plans slowed down as it walked on (60 ms on average after
    /// 30 minutes, up to 0.9 s).
    pub fn starting_from(
        plan: &Plan,
        config: &RobotConfig,
        dt: f64,
        start: f64,
        first_step: u32,
        dcm_from: f64,
    ) -> Self {
        let sole_box = |c: usize| -> ZmpBox {
            let contact = &plan.contacts[c];
            let y = config.feet.sole_y(contact.foot);
            let x = config.feet.sole_x;
            let (x0, x1) = (x[0] + ZMP_MARGIN_M, x[1] - ZMP_MARGIN_M);
            let (y0, y1) = (y[0] + ZMP_MARGIN_M, y[1] - ZMP_MARGIN_M);
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            let (hx, hy) = (0.5 * (x1 - x0), 0.5 * (y1 - y0));
            let (s, c_) = contact.yaw.sin_cos();
            let centre = Vector2::new(contact.position[0] + c_ * cx - s * cy, contact.position[1] + s * cx + c_ * cy);
            let half = inscribed_half(hx, hy, contact.yaw);
            ZmpBox { min: centre - half, max: centre + half }
        };
        // The toe edge, pivot of a takeoff pitch; the heel edge, of a landing pitch.
        let (toe, heel) = (config.feet.sole_x[1], -config.feet.sole_x[0]);
        let point = |c: usize| Vector2::new(plan.contacts[c].position[0], plan.contacts[c].position[1]);
        let sole = |c: usize| (Vector3::from(plan.contacts[c].position), plan.contacts[c].yaw, 0.0);
        let lfr_of = |c: usize| if plan.contacts[c].foot == Foot::Left { 1.0 } else { 0.0 };
        let foot = |c: usize| plan.contacts[c].foot.index();

        let mut spans = Vec::new();
        let mut levels = Vec::new();
        let mut soles = [sole(0), sole(1)];
        if foot(0) != 0 {
            soles.swap(0, 1);
        }
        let stance = |a: usize, b: usize| (0.5 * (point(a) + point(b)), ZmpBox::hull(&sole_box(a), &sole_box(b)), 0.5);
        let initial = stance(0, 1);
        let initial_level = plan.contacts[0].position[2];
        spans.push(Span {
            start: 0.0,
            end: start,
            step: first_step,
            segment: Segment::Stand { zmp: initial.0, zmp_box: initial.1, lfr: 0.5 },
            soles,
            ref_vel: Vector2::zeros(),
        });
        let mut t = start;
        let mut from = initial;
        let mut level = initial_level;
        let steps = plan.steps();
        for (s, step) in steps.iter().enumerate() {
            let c = step.contact;
            let support = c - 1;
            let to = (point(support), sole_box(support), lfr_of(support));
            let dsp = if s == 0 { plan.init_dsp_duration } else { step.double_support };
            let ref_vel = step.ref_vel.xy();
            spans.push(Span {
                start: t,
                end: t + dsp,
                step: first_step + s as u32,
                segment: Segment::Transfer { from, to },
                soles,
                ref_vel,
            });
            // The support's ground level changes over this double support and the single
            // support that follows (a step onto another height).
            let support_level = plan.contacts[support].position[2];
            if (support_level - level).abs() > 1e-9 {
                levels.push(LevelChange {
                    start: t,
                    end: t + dsp + LEVEL_SSP_SHARE * step.single_support,
                    from: level,
                    to: support_level,
                });
                level = support_level;
            }
            t += dsp;
            let swing_foot = foot(c);
            let (start, yaw0, _) = soles[swing_foot];
            let end = Vector3::from(plan.contacts[c].position);
            // The foot turns the short way: yaws given on either side of +-pi (a walk on command
            // turning past half a turn, a plan's wrapped yaw) differ by less than half a turn.
            let yaw1 = yaw0 + robot_model::stance::wrap_angle(plan.contacts[c].yaw - yaw0);
            let mut swing = Swing::new(start, end, [yaw0, yaw1], step.single_support, step.swing_height)
                .with_phases(step.takeoff_duration, step.landing_duration)
                .with_takeoff_offset(step.takeoff_offset);
            // The plan's takeoff pitch, or this project's automatic one for a step up.
            let automatic = if end.z - start.z > STEP_UP_M { STEP_UP_TAKEOFF_PITCH } else { 0.0 };
            let pitch = step.takeoff_pitch.unwrap_or(automatic);
            if pitch != 0.0 {
                swing = swing.with_takeoff_pitch(pitch, toe);
            }
            if step.landing_pitch != 0.0 {
                swing = swing.with_landing_pitch(step.landing_pitch, heel);
            }
            spans.push(Span {
                start: t,
                end: t + step.single_support,
                step: first_step + s as u32 + 1,
                segment: Segment::Single { swing, swing_foot, zmp: to.0, zmp_box: to.1 },
                soles,
                ref_vel,
            });
            t += step.single_support;
            // Landed as the swing ended: the yaw goes on from there (not wrapped back).
            soles[swing_foot] = (end, yaw1, 0.0);
            from = to;
        }
        let n = plan.contacts.len();
        let last = stance(n - 2, n - 1);
        let final_level = 0.5 * (plan.contacts[n - 2].position[2] + plan.contacts[n - 1].position[2]);
        if !steps.is_empty() {
            spans.push(Span {
                start: t,
                end: t + plan.final_dsp_duration,
                step: first_step + steps.len() as u32,
                segment: Segment::Transfer { from, to: last },
                soles,
                ref_vel: Vector2::zeros(),
            });
            if (final_level - level).abs() > 1e-9 {
                levels.push(LevelChange { start: t, end: t + plan.final_dsp_duration, from: level, to: final_level });
            }
            t += plan.final_dsp_duration;
        }
        spans.push(Span {
            start: t,
            end: f64::INFINITY,
            step: first_step + steps.len() as u32,
            segment: Segment::Stand { zmp: last.0, zmp_box: last.1, lfr: 0.5 },
            soles,
            ref_vel: Vector2::zeros(),
        });
        let omega = lipm_omega(plan.com_height);
        let mut timeline = Self {
            spans,
            levels,
            initial_level,
            com_height: plan.com_height,
            torso_pitch: plan.torso_pitch.unwrap_or(0.0),
            omega,
            dt,
            dcm: Vec::new(),
            dcm_first: (dcm_from.max(0.0) / dt).floor() as usize,
            steps: steps.len() as u32,
            end: t,
        };
        timeline.integrate_dcm();
        timeline
    }

    /// Reference DCM, backwards from the final stance (2 s past the end of the walk).
    fn integrate_dcm(&mut self) {
        let count = ((self.end + 2.0) / self.dt).ceil() as usize;
        let first = self.dcm_first.min(count.saturating_sub(1));
        self.dcm_first = first;
        let mut dcm = vec![Vector2::zeros(); count + 1 - first];
        dcm[count - first] = self.at(self.end + 2.0).zmp.xy();
        let decay = (-self.omega * self.dt).exp();
        for k in (first..count).rev() {
            let z = self.at((k as f64 + 0.5) * self.dt).zmp.xy();
            dcm[k - first] = z + (dcm[k + 1 - first] - z) * decay;
        }
        self.dcm = dcm;
    }

    /// Re-times the rest of the walk for a robot that stood halted at rest at `h` [s] with its
    /// CoM over `rest` (the feet it stood on; the walk's clock stopped) and goes on from there;
    /// returns whether anything changed (not while standing before or after the walk). Halted
    /// in a single support over its support foot, the swing finishes as planned with the ZMP on
    /// that foot, the robot stands [`RESUME_PAUSE_S`] on it, and the next double support lasts
    /// `transfer` [s] (the plan's initial one: the robot starts from rest, as at the first step).
    /// Halted in a double support (or as a single support began, the CoM not yet over the
    /// support foot), a double support of `transfer` from `rest` to the next support takes its
    /// place. Everything after is shifted in time; the reference DCM is integrated again.
    pub fn resume_at(&mut self, h: f64, rest: &Vector2<f64>, transfer: f64) -> bool {
        let k = self.spans.iter().rposition(|s| h >= s.start).unwrap_or(0);
        let span = self.spans[k];
        let (inserted, rest_from, delta) = match span.segment {
            // Halted as a single support began, the weight still on both feet: a double support
            // from where the robot rests onto the support, then the single support anew.
            Segment::Single { zmp, zmp_box, swing_foot, .. } if (rest - zmp).norm() > RESUME_OFF_SUPPORT_M && k > 0 => {
                let Segment::Transfer { from, .. } = self.spans[k - 1].segment else { return false };
                let lfr = if swing_foot == 0 { 0.0 } else { 1.0 };
                let moved = Span {
                    start: h,
                    end: h + transfer,
                    step: self.spans[k - 1].step,
                    segment: Segment::Transfer {
                        from: (*rest, ZmpBox::hull(&from.1, &zmp_box), 0.5),
                        to: (zmp, zmp_box, lfr),
                    },
                    soles: span.soles,
                    ref_vel: span.ref_vel,
                };
                (vec![moved], k, h + transfer - span.start)
            }
            Segment::Single { .. } => {
                let Some(next) = self.spans.get(k + 1).copied() else { return false };
                let Segment::Transfer { from, to } = next.segment else { return false };
                let stand = Span {
                    start: span.end,
                    end: span.end + RESUME_PAUSE_S,
                    step: next.step,
                    segment: Segment::Stand { zmp: from.0, zmp_box: from.1, lfr: from.2 },
                    soles: next.soles,
                    ref_vel: Vector2::zeros(),
                };
                let moved = Span {
                    start: stand.end,
                    end: stand.end + transfer,
                    step: next.step,
                    segment: Segment::Transfer { from, to },
                    soles: next.soles,
                    ref_vel: next.ref_vel,
                };
                (vec![span, stand, moved], k + 2, RESUME_PAUSE_S + transfer - (next.end - next.start))
            }
            Segment::Transfer { from, to } if span.end.is_finite() => {
                let both = ZmpBox::hull(&from.1, &to.1);
                let moved = Span {
                    start: h,
                    end: h + transfer,
                    step: span.step,
                    segment: Segment::Transfer { from: (*rest, both, 0.5), to },
                    soles: span.soles,
                    ref_vel: span.ref_vel,
                };
                (vec![Span { end: h, ..span }, moved], k + 1, h + transfer - span.end)
            }
            _ => return false,
        };
        let mut spans: Vec<Span> = self.spans[..k].to_vec();
        let after = k + inserted.len();
        spans.extend(inserted);
        spans.extend_from_slice(&self.spans[rest_from..]);
        self.spans = spans;
        let pivot = self.spans[k].end;
        self.shift_from(after, pivot, delta);
        self.integrate_dcm();
        true
    }

    /// Shifts the spans from index `first` on, the ground-level changes starting at or after
    /// `pivot` [s] and the walk's end by `delta` [s] (the reference DCM is the caller's to
    /// integrate again).
    fn shift_from(&mut self, first: usize, pivot: f64, delta: f64) {
        for s in &mut self.spans[first..] {
            s.start += delta;
            s.end += delta;
        }
        for c in self.levels.iter_mut().filter(|c| c.start >= pivot - 1e-9) {
            c.start += delta;
            c.end += delta;
        }
        self.end += delta;
    }

    /// The instant `t` [s] of the pattern.
    pub fn at(&self, t: f64) -> Instant {
        let span = self.span_at(t);
        let s = if span.end.is_finite() { ((t - span.start) / (span.end - span.start)).clamp(0.0, 1.0) } else { 0.0 };
        let mut soles = span.soles;
        let (phase, zmp, zmp_box, lfr) = match span.segment {
            Segment::Stand { zmp, zmp_box, lfr } => (ContactPhase::DoubleSupport, zmp, zmp_box, lfr),
            Segment::Transfer { from, to } => (
                ContactPhase::DoubleSupport,
                from.0 + (to.0 - from.0) * s,
                ZmpBox::lerp(&from.1, &to.1, s),
                from.2 + (to.2 - from.2) * s,
            ),
            Segment::Single { swing, swing_foot, zmp, zmp_box } => {
                let state = swing.at(t - span.start);
                soles[swing_foot] = (state.position, state.yaw, state.pitch);
                let phase = if swing_foot == 0 { ContactPhase::RightSupport } else { ContactPhase::LeftSupport };
                (phase, zmp, zmp_box, if swing_foot == 0 { 0.0 } else { 1.0 })
            }
        };
        let ground = self.ground(t);
        Instant {
            phase,
            step: span.step,
            phase_end: span.end,
            zmp: Vector3::new(zmp.x, zmp.y, ground[0]),
            zmp_box,
            left_foot_ratio: lfr,
            soles,
            com_z: ground + Vector3::new(self.com_height, 0.0, 0.0),
            ref_vel: span.ref_vel,
            torso_pitch: self.torso_pitch * min_jerk(t / WALK_START_S).0,
        }
    }

    /// Ground level of the support at `t`: height, its rate and acceleration.
    fn ground(&self, t: f64) -> Vector3<f64> {
        let mut level = Vector3::new(self.initial_level, 0.0, 0.0);
        for c in &self.levels {
            if t >= c.end {
                level = Vector3::new(c.to, 0.0, 0.0);
            } else if t > c.start {
                let d = c.end - c.start;
                let (v, dv, ddv) = min_jerk((t - c.start) / d);
                let h = c.to - c.from;
                level = Vector3::new(c.from + h * v, h * dv / d, h * ddv / (d * d));
            }
        }
        level
    }

    /// The support level the CoM height is heading for at `t` [m]: the end of the level change
    /// in progress (or the current level).
    pub fn target_level(&self, t: f64) -> f64 {
        self.levels.iter().rev().find(|c| t >= c.start).map_or(self.initial_level, |c| c.to)
    }

    /// Reference DCM at `t` (horizontal) [m].
    pub fn dcm(&self, t: f64) -> Vector2<f64> {
        // On the grid of the whole integration (its first samples left out): the same values.
        let first = self.dcm_first;
        let x = (t / self.dt).clamp(first as f64, (first + self.dcm.len() - 1) as f64);
        let k = (x.floor() as usize).min(first + self.dcm.len() - 2);
        let s = x - k as f64;
        self.dcm[k - first] * (1.0 - s) + self.dcm[k + 1 - first] * s
    }

    /// LIPM natural frequency of the plan's CoM height [1/s].
    pub fn omega(&self) -> f64 {
        self.omega
    }

    /// CoM height above the ground [m].
    pub fn com_height(&self) -> f64 {
        self.com_height
    }

    /// Start of the double support before the single support of step `step` (numbered as in the
    /// preview: 1 is the first swing), `None` for a step the timeline does not have (the tests'
    /// step-by-step search; the walk counts the steps begun with [`FootstepTimeline::steps_begun`]).
    #[cfg(test)]
    pub fn transfer_start(&self, step: u32) -> Option<f64> {
        let k = self.spans.iter().position(|s| s.step == step && matches!(s.segment, Segment::Single { .. }))?;
        self.spans[..k].iter().rev().find(|s| matches!(s.segment, Segment::Transfer { .. })).map(|s| s.start)
    }

    /// Writes into `out` the footholds of the steps whose single support overlaps `[from, to]`
    /// [s], in step order; returns how many.
    pub fn footholds(&self, from: f64, to: f64, out: &mut [PreviewFoothold]) -> usize {
        let mut n = 0;
        for span in self.spans.iter().filter(|s| s.end >= from && s.start <= to) {
            let Segment::Single { swing, .. } = &span.segment else { continue };
            let Some(slot) = out.get_mut(n) else { break };
            let pose = |p: &Vector3<f64>, yaw: f64| [p.x, p.y, p.z, yaw];
            *slot = PreviewFoothold {
                step: span.step,
                reserved: 0,
                takeoff: pose(&swing.start, swing.yaw[0]),
                landing: pose(&swing.end, swing.yaw[1]),
                single_support: span.end - span.start,
            };
            n += 1;
        }
        n
    }

    /// The span in progress at `t` [s] (the first, standing, before it).
    fn span_at(&self, t: f64) -> &Span {
        // The spans follow each other in time: the last one started by `t`.
        let k = self.spans.partition_point(|s| s.start <= t);
        &self.spans[k.saturating_sub(1)]
    }

    /// How many steps from `first` on, in order, have their double support begun by `t` [s].
    pub fn steps_begun(&self, first: u32, t: f64) -> usize {
        let mut begun = 0;
        let mut transferred = false;
        for span in &self.spans {
            match span.segment {
                // The spans follow each other in time: no later step's double support has begun.
                Segment::Transfer { .. } if span.start > t + 1e-9 => break,
                Segment::Transfer { .. } => transferred = true,
                Segment::Single { .. } if span.step == first + begun as u32 => {
                    if !transferred {
                        break;
                    }
                    begun += 1;
                }
                _ => {}
            }
        }
        begun
    }

    /// The single support in progress at `t` [s]: its step, start and end [s] and swing.
    pub fn single_support_at(&self, t: f64) -> Option<(u32, f64, f64, Swing)> {
        let span = self.span_at(t);
        match span.segment {
            Segment::Single { swing, .. } if t < span.end => Some((span.step, span.start, span.end, swing)),
            _ => None,
        }
    }

    /// Re-times single supports, each `(step, at, by)`: step `step`'s lands `by` [s] later
    /// (negative: sooner), its swing re-timed `at` [s after its takeoff] ([`Swing::retimed`]:
    /// the same path at another pace); everything after each is shifted in time, and the
    /// reference DCM integrated again. A step without a single support, or whose swing cannot be
    /// re-timed so, is left as it is. Returns how many were re-timed.
    pub fn retime_single_supports(&mut self, retimes: &[(u32, f64, f64)]) -> usize {
        let mut done = 0;
        for &(step, at, by) in retimes {
            let single = |s: &Span| s.step == step && matches!(s.segment, Segment::Single { .. });
            let Some(k) = self.spans.iter().position(single) else { continue };
            let Segment::Single { swing, swing_foot, zmp, zmp_box } = self.spans[k].segment else { continue };
            let retimed = swing.retimed(at, by);
            if retimed == swing {
                continue;
            }
            let pivot = self.spans[k].end;
            self.spans[k].segment = Segment::Single { swing: retimed, swing_foot, zmp, zmp_box };
            self.spans[k].end += by;
            self.shift_from(k + 1, pivot, by);
            done += 1;
        }
        if done > 0 {
            self.integrate_dcm();
        }
        done
    }

    /// Gives the swing of step `step` the landing moves `moves` ([`Swing::with_moves`]; its
    /// landing is the plan's, already moved).
    pub fn set_landing_moves(&mut self, step: u32, moves: &[LandingMove]) {
        for span in self.spans.iter_mut().filter(|s| s.step == step) {
            if let Segment::Single { swing, .. } = &mut span.segment {
                *swing = swing.with_moves(moves);
            }
        }
    }

    /// Number of steps.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Time at which the robot stands in the final stance [s].
    pub fn end(&self) -> f64 {
        self.end
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(name: &str) -> (Plan, RobotConfig) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../plans").join(name);
        (Plan::from_file(&path, &model, &config).unwrap(), config)
    }

    /// The reference DCM satisfies xi' = omega (xi - z_ref) over [from, to].
    fn assert_dcm_consistent(tl: &FootstepTimeline, from: f64, to: f64) {
        let dt = 0.005;
        let mut t = from + dt;
        while t < to {
            let d = (tl.dcm(t + dt) - tl.dcm(t - dt)) / (2.0 * dt);
            let rhs = (tl.dcm(t) - tl.at(t).zmp.xy()) * tl.omega();
            assert!((d - rhs).norm() < 0.02, "t={t}: {d:?} vs {rhs:?}");
            t += dt;
        }
    }

    #[test]
    fn a_timeline_integrated_from_an_instant_has_the_whole_integrations_dcm_from_there_on() {
        for name in ["walk_forward_2m.toml", "hrp4_staircase.toml"] {
            let (plan, config) = load(name);
            let whole = FootstepTimeline::starting(&plan, &config, 0.005, WALK_START_S, 3);
            let from = 0.5 * whole.end();
            let part = FootstepTimeline::starting_from(&plan, &config, 0.005, WALK_START_S, 3, from);
            // Only the samples from `from` on (a period's rounding), the same values.
            let samples = ((whole.end() + 2.0 - from) / 0.005).ceil() as usize;
            assert!(part.dcm.len() <= samples + 2 && part.dcm.len() + 2 >= samples, "{name}: {}", part.dcm.len());
            assert!(whole.dcm.len() > part.dcm.len() + 1000, "{name}");
            let mut t = from;
            while t < whole.end() + 2.0 {
                assert_eq!(part.dcm(t), whole.dcm(t), "{name}: t={t}");
                t += 0.0025;
            }
            // Before it the DCM is held at its first value.
            assert_eq!(part.dcm(0.0), part.dcm[0]);
        }
    }

    #[test]
    fn the_steps_begun_are_those_whose_double_support_has_started() {
        let (plan, config) = load("walk_forward_2m.toml");
        let tl = FootstepTimeline::starting(&plan, &config, 0.005, WALK_START_S, 4);
        let steps = plan.steps().len();
        let mut t = 0.0;
        while t < tl.end() + 1.0 {
            // Each step's double support, searched one by one.
            let expected = (0..steps)
                .take_while(|&s| tl.transfer_start(4 + s as u32 + 1).is_some_and(|start| start <= t + 1e-9))
                .count();
            assert_eq!(tl.steps_begun(5, t), expected, "t={t}");
            t += 0.01;
        }
        assert_eq!(tl.steps_begun(5, tl.end()), steps);
        assert_eq!(tl.steps_begun(5, 0.0), 0);
    }

    #[test]
    fn a_walk_halted_in_a_single_support_resumes_by_finishing_the_swing_standing_and_a_long_transfer() {
        let (plan, config) = load("walk_forward_2m.toml");
        let original = FootstepTimeline::new(&plan, &config, 0.005);
        let mut tl = original.clone();
        // Mid-swing of the fifth step (its single support is [5.6, 6.4]), at rest over the support.
        let h = 6.0;
        let before = original.at(h);
        let support = if before.phase == ContactPhase::LeftSupport { 0 } else { 1 };
        let rest = before.soles[support].0.xy();
        assert!(tl.resume_at(h, &rest, plan.init_dsp_duration));
        // The swing goes on as planned to its landing at 6.4 s.
        for t in [6.0, 6.2, 6.399] {
            assert_eq!(tl.at(t).soles, original.at(t).soles, "t={t}");
            assert_eq!(tl.at(t).phase, before.phase);
        }
        // Then standing on the support foot, then the long transfer, then the next step.
        let stand = tl.at(6.4 + 0.5 * RESUME_PAUSE_S);
        assert_eq!(stand.phase, ContactPhase::DoubleSupport);
        assert!((stand.zmp.xy() - rest).norm() < 1e-9, "{stand:?}");
        let transfer_end = 6.4 + RESUME_PAUSE_S + plan.init_dsp_duration;
        assert_eq!(tl.at(transfer_end - 0.01).phase, ContactPhase::DoubleSupport);
        assert_ne!(tl.at(transfer_end + 0.01).phase, ContactPhase::DoubleSupport);
        let delta = RESUME_PAUSE_S + plan.init_dsp_duration - plan.double_support_duration;
        assert!((tl.end() - (original.end() + delta)).abs() < 1e-9);
        assert_eq!(tl.at(tl.end() + 1.0).zmp.xy(), original.at(original.end() + 1.0).zmp.xy(), "same goal");
        // The reference DCM at the halt is near the robot at rest over its support (the
        // original's was on its way to the next foot).
        let (resumed, planned) = ((tl.dcm(h) - rest).norm(), (original.dcm(h) - rest).norm());
        assert!(resumed < 0.015 && resumed < 0.5 * planned, "{resumed} vs {planned}");
        assert_dcm_consistent(&tl, h, tl.end());
    }

    #[test]
    fn a_walk_halted_on_both_feet_resumes_with_a_transfer_from_where_it_rests() {
        let (plan, config) = load("walk_forward_2m.toml");
        let original = FootstepTimeline::new(&plan, &config, 0.005);
        // In the double support [6.4, 6.6], and as the next single support begins (the weight
        // still on both feet).
        for h in [6.5, 6.6] {
            let mut tl = original.clone();
            let soles = original.at(6.5).soles;
            let rest = 0.5 * (soles[0].0.xy() + soles[1].0.xy());
            assert!(tl.resume_at(h, &rest, plan.init_dsp_duration));
            let start = tl.at(h + 1e-6);
            assert_eq!(start.phase, ContactPhase::DoubleSupport, "h={h}");
            assert!((start.zmp.xy() - rest).norm() < 1e-3, "h={h}: {start:?}");
            assert_ne!(tl.at(h + plan.init_dsp_duration + 0.01).phase, ContactPhase::DoubleSupport, "h={h}");
            assert_eq!(tl.steps, original.steps);
            assert_dcm_consistent(&tl, h, tl.end());
        }
        // Standing before the walk or after it: nothing to re-time.
        let mut tl = original.clone();
        assert!(!tl.resume_at(0.5, &Vector2::zeros(), plan.init_dsp_duration));
        assert!(!tl.resume_at(original.end() + 1.0, &Vector2::zeros(), plan.init_dsp_duration));
    }

    #[test]
    fn the_walk_alternates_phases_and_ends_standing_on_the_goal() {
        let (plan, config) = load("walk_forward_2m.toml");
        let tl = FootstepTimeline::new(&plan, &config, 0.005);
        assert_eq!(tl.steps() as usize, plan.contacts.len() - 2);
        let expected_end = WALK_START_S
            + plan.init_dsp_duration
            + plan.steps().iter().skip(1).map(|s| s.double_support).sum::<f64>()
            + plan.steps().iter().map(|s| s.single_support).sum::<f64>()
            + plan.final_dsp_duration;
        assert!((tl.end() - expected_end).abs() < 1e-9);
        // The first swing is the first step's foot, supported by the other.
        let first = tl.at(WALK_START_S + plan.init_dsp_duration + 0.1);
        let expected =
            if plan.contacts[2].foot == Foot::Left { ContactPhase::RightSupport } else { ContactPhase::LeftSupport };
        assert_eq!(first.phase, expected);
        assert_eq!(first.step, 1);
        let end = tl.at(tl.end() + 1.0);
        let goal = plan.goal();
        assert!((end.zmp.xy() - goal.xy()).norm() < 1e-9);
        assert!((tl.dcm(tl.end() + 1.9) - goal.xy()).norm() < 1e-6);
        assert_eq!(end.phase_end, f64::INFINITY);
    }

    #[test]
    fn the_zmp_reference_stays_in_its_box_and_the_dcm_reference_is_the_stable_solution() {
        let (plan, config) = load("walk_forward_2m.toml");
        let dt = 0.005;
        let tl = FootstepTimeline::new(&plan, &config, dt);
        let omega = tl.omega();
        let mut t = 0.0;
        while t < tl.end() + 1.0 {
            let i = tl.at(t);
            assert!(i.zmp_box.contains(&i.zmp.xy(), 1e-9), "t={t}: {:?} outside {:?}", i.zmp, i.zmp_box);
            // xi' = omega (xi - z_ref), by central differences on the grid.
            let d = (tl.dcm(t + dt) - tl.dcm(t - dt)) / (2.0 * dt);
            let rhs = (tl.dcm(t) - i.zmp.xy()) * omega;
            if t > dt {
                assert!((d - rhs).norm() < 0.02, "t={t}: {d:?} vs {rhs:?}");
            }
            t += dt;
        }
    }

    #[test]
    fn the_zmp_box_of_a_turned_sole_is_the_largest_centred_box_inside_it() {
        let (a, b) = (0.06, 0.018);
        assert!((inscribed_half(a, b, 0.0) - Vector2::new(a, b)).norm() < 1e-12);
        assert!((inscribed_half(a, b, std::f64::consts::FRAC_PI_2) - Vector2::new(b, a)).norm() < 1e-9);
        for k in 1..16 {
            let yaw = k as f64 * 0.1;
            let h = inscribed_half(a, b, yaw);
            // Every corner inside the turned rectangle.
            let (s, c) = yaw.sin_cos();
            for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                let (x, y) = (sx * h.x, sy * h.y);
                let (u, v) = (c * x + s * y, -s * x + c * y);
                assert!(u.abs() <= a + 1e-9 && v.abs() <= b + 1e-9, "yaw {yaw}: corner ({x}, {y})");
            }
            // No centred box of larger area fits (grid search over the first constraint's line
            // and below).
            let mut best: f64 = 0.0;
            for i in 1..400 {
                for j in 1..400 {
                    let (u, v) = (a * i as f64 / 400.0, a * j as f64 / 400.0);
                    if u * c.abs() + v * s.abs() <= a && u * s.abs() + v * c.abs() <= b {
                        best = best.max(u * v);
                    }
                }
            }
            assert!(h.x * h.y >= best - 1e-6, "yaw {yaw}: {} < {best}", h.x * h.y);
        }
    }

    #[test]
    fn on_the_staircase_the_com_rises_smoothly_by_the_stairs_height() {
        let (plan, config) = load("hrp4_staircase.toml");
        let tl = FootstepTimeline::new(&plan, &config, 0.005);
        let start = tl.at(0.0).com_z;
        let end = tl.at(tl.end() + 0.5).com_z;
        let top = plan.contacts.last().unwrap().position[2];
        assert!((start[0] - plan.com_height).abs() < 1e-12);
        assert!((end[0] - (top + plan.com_height)).abs() < 1e-9, "{end:?}");
        // Smooth: the vertical acceleration stays far below g.
        let mut t = 0.0;
        while t < tl.end() {
            let i = tl.at(t);
            assert!(i.com_z[2].abs() < 2.0, "t={t}: {:?}", i.com_z);
            t += 0.005;
        }
        // Each step up has raised the CoM to its new level by LEVEL_SSP_SHARE of the single
        // support standing on the higher tread.
        let support_level = |i: &Instant| match i.phase {
            ContactPhase::LeftSupport => Some(i.soles[0].0.z),
            ContactPhase::RightSupport => Some(i.soles[1].0.z),
            ContactPhase::DoubleSupport => None,
        };
        let (mut t, mut step_ups, mut previous, mut last_level) = (0.0, 0, tl.at(0.0), 0.0);
        while t < tl.end() {
            let i = tl.at(t);
            last_level = support_level(&previous).unwrap_or(last_level);
            match (support_level(&previous), support_level(&i)) {
                (None, Some(level)) if level > last_level + 0.1 => {
                    step_ups += 1;
                    let ssp = plan.single_support_duration;
                    let reached = tl.at(t + LEVEL_SSP_SHARE * ssp + 1e-6);
                    assert!((reached.com_z[0] - (level + plan.com_height)).abs() < 1e-6, "t={t}: {:?}", reached.com_z);
                    assert!(reached.com_z[1].abs() < 1e-6, "at rest: {:?}", reached.com_z);
                    let start = tl.at(t + 1e-6);
                    assert!(start.com_z[0] < level + plan.com_height - 0.1, "still rising at {t}: {:?}", start.com_z);
                }
                _ => {}
            }
            previous = i;
            t += 0.005;
        }
        assert_eq!(step_ups, 5, "one per tread");
    }
    #[test]
    fn the_plans_swing_keys_shape_the_sole_targets() {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let text = "takeoff_duration = 0.3\nlanding_duration = 0.1\nlanding_pitch = 0.2\n\
            [[contact]]\nfoot = \"left\"\nposition = [0.0, 0.09, 0.0]\n\
            [contact.swing]\ntakeoff_pitch = 0.4\ntakeoff_offset = [-0.02, 0.0, 0.0]\n\
            [[contact]]\nfoot = \"right\"\nposition = [0.0, -0.09, 0.0]\n\
            [[contact]]\nfoot = \"left\"\nposition = [0.2, 0.09, 0.0]\n";
        let plan = Plan::from_str(text, "p.toml").unwrap();
        plan.check("p.toml", &model, &config).unwrap();
        let tl = FootstepTimeline::new(&plan, &config, 0.005);
        let start = WALK_START_S + plan.init_dsp_duration;
        let left = |t: f64| tl.at(start + t).soles[0];
        // The swing leaving contact 0 (its takeoff offset and pitch), 0.3 s of takeoff, 0.1 s of
        // landing, heel first by 0.2 rad.
        let (p0, _, pitch0) = left(0.3);
        assert!((p0.x + 0.02 - (1.0 - 0.4f64.cos()) * config.feet.sole_x[1]).abs() < 1e-9, "{p0:?}");
        assert!((pitch0 - 0.4).abs() < 1e-12);
        let land = plan.single_support_duration - 0.1;
        let (p1, _, pitch1) = left(land);
        assert!((pitch1 + 0.2).abs() < 1e-12, "toe up by the landing pitch: {pitch1}");
        assert!((p1.x - 0.2 + (1.0 - 0.2f64.cos()) * -config.feet.sole_x[0]).abs() < 1e-9, "{p1:?}");
        let (p2, _, pitch2) = left(plan.single_support_duration);
        assert!((p2 - Vector3::new(0.2, 0.09, 0.0)).norm() < 1e-12 && pitch2.abs() < 1e-12);
    }

    #[test]
    fn a_swing_between_yaws_given_either_side_of_half_a_turn_turns_the_short_way() {
        let (_, config) = load("turn_in_place.toml");
        // A stance turned 3.0 rad; the left foot steps to 3.3 rad, written wrapped (-2.983).
        let (s, c) = 3.0f64.sin_cos();
        let at = |y: f64| [-s * y, c * y];
        let text = format!(
            "com_height = 0.78\ndouble_support_duration = 0.2\nsingle_support_duration = 0.8\n\
             init_dsp_duration = 0.6\nfinal_dsp_duration = 0.6\nswing_height = 0.04\n\
             [[contact]]\nfoot = \"left\"\nposition = [{}, {}, 0.0]\nyaw = 3.0\n\
             [[contact]]\nfoot = \"right\"\nposition = [{}, {}, 0.0]\nyaw = 3.0\n\
             [[contact]]\nfoot = \"left\"\nposition = [{}, {}, 0.0]\nyaw = {}\n",
            at(0.0685)[0],
            at(0.0685)[1],
            at(-0.0685)[0],
            at(-0.0685)[1],
            at(0.0685)[0],
            at(0.0685)[1],
            robot_model::stance::wrap_angle(3.3),
        );
        let plan = Plan::from_str(&text, "wrapped.toml").unwrap();
        let tl = FootstepTimeline::new(&plan, &config, 0.005);
        let yaws: Vec<f64> = (0..800).map(|k| tl.at(k as f64 * 0.005).soles[0].1).collect();
        let largest = yaws.windows(2).map(|w| (w[1] - w[0]).abs()).fold(0.0, f64::max);
        assert!(largest < 0.01, "the sole turned {largest} rad in 5 ms");
        let turned = yaws[799] - yaws[0];
        assert!((turned - 0.3).abs() < 1e-9, "turned {turned}");
    }

    #[test]
    fn a_single_support_retimed_shifts_the_rest_of_the_walk_and_keeps_the_past() {
        let (plan, config) = load("walk_forward_2m.toml");
        let laid = FootstepTimeline::new(&plan, &config, 0.005);
        let mut tl = laid.clone();
        let (step, start, end, swing) =
            laid.single_support_at(laid.transfer_start(3).unwrap() + plan.double_support_duration + 0.1).unwrap();
        let at = 0.3;
        for by in [-0.12, 0.1] {
            let mut tl = laid.clone();
            assert_eq!(tl.retime_single_supports(&[(step, at, by)]), 1);
            // Until the re-timing, the same instants.
            for k in 0..=((start + at) / 0.01) as usize {
                let t = k as f64 * 0.01;
                let (a, b) = (tl.at(t), laid.at(t));
                assert_eq!((a.phase, a.step, a.zmp, a.soles), (b.phase, b.step, b.zmp, b.soles), "t = {t}");
            }
            // The touchdown `by` later, and the walk after it as laid out, shifted.
            let (_, _, new_end, retimed) = tl.single_support_at(start + at).unwrap();
            assert!((new_end - (end + by)).abs() < 1e-12 && retimed.retime_by == by);
            assert!((tl.end() - (laid.end() + by)).abs() < 1e-12);
            for later in step + 1..=laid.steps() {
                assert!((tl.transfer_start(later).unwrap() - laid.transfer_start(later).unwrap() - by).abs() < 1e-12);
            }
            let t = end + 0.5;
            let (a, b) = (tl.at(t + by), laid.at(t));
            assert_eq!((a.phase, a.step, a.zmp, a.soles), (b.phase, b.step, b.zmp, b.soles));
            // The preview's foothold of the step carries its new duration.
            let mut out = [PreviewFoothold::zeroed(); 2];
            tl.footholds(start + at, start + at, &mut out);
            assert_eq!(out[0].step, step);
            assert!((out[0].single_support - (end - start + by)).abs() < 1e-12);
            // The reference DCM integrated again over the re-timed walk.
            assert_dcm_consistent(&tl, 0.1, tl.end());
        }
        // A swing that cannot be re-timed so leaves the walk as it is.
        assert_eq!(tl.retime_single_supports(&[(step, swing.takeoff - 0.05, -0.1), (step, at, 0.0)]), 0);
        assert_eq!(tl.end(), laid.end());
    }
}
