//! Swing-foot trajectories (docs/walking.md, "Swing"): quintic pieces with takeoff and landing
//! phases, in the manner of lipm_walking_controller's swing foot.
//!
//! Over a single-support duration `T`:
//! * vertical: one quintic from the takeoff height up to the apex at `T/2`, one from the apex
//!   down to the landing height, each with zero velocity and acceleration at its ends; the apex
//!   is `min(z_takeoff, z_landing) + swing_height`;
//! * horizontal position and yaw: a quintic (zero velocity and acceleration at both ends) over
//!   `[takeoff, T - landing]` only: the foot first lifts straight up (clear of a stair's nosing)
//!   and lands straight down (no scuffing). The takeoff and landing durations are the plan's
//!   (`takeoff_duration`, `landing_duration`), [`TAKEOFF_FRACTION`] of `T` by default;
//! * a takeoff offset (the plan's `takeoff_offset`, in the takeoff sole's frame) is reached at the
//!   end of the takeoff and blended out over the aerial phase;
//! * a takeoff pitch (toe down) about the toe edge rises over the takeoff and falls back to level
//!   over the same time after a hold; a landing pitch (toe up) about the heel edge rises before
//!   the landing and returns to level at touchdown.

use nalgebra::Vector3;

/// Share of the swing spent lifting (and landing) vertically by default.
pub const TAKEOFF_FRACTION: f64 = robot_model::footstep_plan::DEFAULT_TAKEOFF_FRACTION;
/// Shortest time over which a sole pitch changes, as a share of the swing.
pub const MIN_PITCH_FRACTION: f64 = 0.1;
/// Most moves of one swing's landing ([`Swing::with_moves`]).
pub const MAX_LANDING_MOVES: usize = 6;

/// A move of a swing's landing made during the swing: from `t` [s after takeoff] on, the landing
/// is `delta` further (horizontally) [m].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandingMove {
    /// Time of the move, from takeoff [s].
    pub t: f64,
    /// How far the landing moved, `(x, y)` [m].
    pub delta: [f64; 2],
}

/// Quintic with zero velocity and acceleration at both ends, from 0 to 1 over s in [0, 1]:
/// value, first and second derivative with respect to s.
pub fn min_jerk(s: f64) -> (f64, f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let (s2, s3) = (s * s, s * s * s);
    (s3 * (10.0 - 15.0 * s + 6.0 * s2), 30.0 * s2 * (1.0 - s) * (1.0 - s), 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s))
}

/// [`min_jerk`] over `[t0, t0 + span]` of time `t`: value, first and second time derivatives.
fn ramp(t: f64, t0: f64, span: f64) -> (f64, f64, f64) {
    let (v, d, dd) = min_jerk((t - t0) / span);
    (v, d / span, dd / (span * span))
}

/// One swing of a foot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Swing {
    /// Takeoff sole position [m].
    pub start: Vector3<f64>,
    /// Landing sole position [m].
    pub end: Vector3<f64>,
    /// Takeoff and landing yaw [rad].
    pub yaw: [f64; 2],
    /// Duration [s].
    pub duration: f64,
    /// Apex height [m] (world).
    pub apex: f64,
    /// Vertical lift at the start [s].
    pub takeoff: f64,
    /// Vertical descent at the end [s].
    pub landing: f64,
    /// Sole offset at the end of the takeoff, in the takeoff sole's frame [m].
    pub takeoff_offset: Vector3<f64>,
    /// Sole pitch (toe down) at the end of the takeoff phase [rad], back to level after a hold
    /// (see [`Swing::with_takeoff_pitch`]); 0 by default.
    pub takeoff_pitch: f64,
    /// Distance from the sole centre forward to the toe edge [m], the pivot of the takeoff pitch.
    pub toe: f64,
    /// Sole pitch (toe up) at the start of the landing phase [rad], level at touchdown; 0 by
    /// default.
    pub landing_pitch: f64,
    /// Distance from the sole centre back to the heel edge [m], the pivot of the landing pitch.
    pub heel: f64,
    /// Moves of the landing during the swing (the first `move_count`), included in `end`.
    pub moves: [LandingMove; MAX_LANDING_MOVES],
    /// Moves in `moves`.
    pub move_count: usize,
    /// A re-timing made during the swing ([`Swing::retimed`]): from `retime_at` [s after
    /// takeoff] on, the rest of the swing runs at another pace; 0 when not re-timed.
    pub retime_at: f64,
    /// How much later the swing lands than laid out [s] (negative: sooner; included in
    /// `duration`).
    pub retime_by: f64,
}

/// Position, velocity and acceleration of the sole, and its yaw, at a time of the swing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingState {
    /// Sole position [m].
    pub position: Vector3<f64>,
    /// Sole velocity [m/s].
    pub velocity: Vector3<f64>,
    /// Sole acceleration [m/s^2].
    pub acceleration: Vector3<f64>,
    /// Yaw [rad].
    pub yaw: f64,
    /// Pitch, toe down [rad] (negative: toe up).
    pub pitch: f64,
}

impl Swing {
    /// A swing from `start` to `end` lasting `duration`, with the apex `swing_height` above the
    /// lower of the two, lifting and landing over [`TAKEOFF_FRACTION`] of it.
    pub fn new(start: Vector3<f64>, end: Vector3<f64>, yaw: [f64; 2], duration: f64, swing_height: f64) -> Self {
        Self {
            start,
            end,
            yaw,
            duration,
            apex: start.z.min(end.z) + swing_height,
            takeoff: TAKEOFF_FRACTION * duration,
            landing: TAKEOFF_FRACTION * duration,
            takeoff_offset: Vector3::zeros(),
            takeoff_pitch: 0.0,
            toe: 0.0,
            landing_pitch: 0.0,
            heel: 0.0,
            moves: [LandingMove { t: 0.0, delta: [0.0; 2] }; MAX_LANDING_MOVES],
            move_count: 0,
            retime_at: 0.0,
            retime_by: 0.0,
        }
    }

    /// The same swing whose landing `end` was reached by `moves` made during the swing (at most
    /// [`MAX_LANDING_MOVES`], the rest ignored): before a move the sole goes where the landing
    /// was then, and each move is blended in from its time to the end of the horizontal motion
    /// by a quintic with zero velocity and acceleration at both ends, so that the sole's
    /// position, velocity and acceleration stay continuous across a move.
    pub fn with_moves(mut self, moves: &[LandingMove]) -> Self {
        self.move_count = moves.len().min(MAX_LANDING_MOVES);
        self.moves[..self.move_count].copy_from_slice(&moves[..self.move_count]);
        self
    }

    /// Time from takeoff at which the horizontal motion ends (the landing phase begins) [s].
    pub fn horizontal_end(&self) -> f64 {
        let laid_out = self.laid_out_duration() - self.landing;
        if self.retime_by == 0.0 {
            return laid_out;
        }
        let at = self.retime_at;
        at + (laid_out - at) / self.pace()
    }

    /// The swing's duration as laid out, before a re-timing [s].
    fn laid_out_duration(&self) -> f64 {
        (self.duration - self.retime_by).max(1e-6)
    }

    /// The pace of the swing after its re-timing: laid-out time per time (1 when not re-timed).
    fn pace(&self) -> f64 {
        let rest = self.laid_out_duration() - self.retime_at;
        if self.retime_by == 0.0 || rest <= 0.0 {
            1.0
        } else {
            rest / (rest + self.retime_by)
        }
    }

    /// The same swing re-timed at `at` [s after takeoff], during its horizontal motion, to land
    /// `by` [s] later (negative: sooner): the rest of it, from `at` to the touchdown, runs
    /// through the same path at the pace `(T - at) / (T + by - at)` (`T` its duration as laid
    /// out), at most twice as fast. Its position is continuous; its velocity and acceleration
    /// are scaled from `at` on (by the pace and its square), so they jump at `at`. Landing
    /// later, the foot is also lifted back up over the rest of its horizontal motion, to the
    /// apex half-way (a swing re-timed as it descends would otherwise cross the rest of its way,
    /// its landing moved further, just above the ground). A swing is re-timed once: a second
    /// call, one outside the horizontal motion, or one faster than that returns it unchanged.
    pub fn retimed(mut self, at: f64, by: f64) -> Self {
        let rest = self.duration - at;
        if self.retime_by != 0.0
            || by == 0.0
            || at < self.takeoff
            || at >= self.horizontal_end()
            || rest + by < 0.5 * rest
        {
            return self;
        }
        self.retime_at = at;
        self.retime_by = by;
        self.duration += by;
        self
    }

    /// The time of the swing as laid out, and its pace, at `t` [s after takeoff] of the swing
    /// as re-timed ([`Swing::retimed`]): the identity, at pace 1, when it was not.
    pub fn laid_out_time(&self, t: f64) -> (f64, f64) {
        let at = self.retime_at;
        if self.retime_by == 0.0 || t <= at {
            return (t, 1.0);
        }
        let pace = self.pace();
        (at + (t - at) * pace, pace)
    }

    /// The same swing lifting over `takeoff` and landing over `landing` [s] (the plan's
    /// `takeoff_duration` and `landing_duration`; their sum below the swing's duration).
    pub fn with_phases(mut self, takeoff: f64, landing: f64) -> Self {
        let big_t = self.duration.max(1e-6);
        self.takeoff = takeoff.clamp(0.0, 0.45 * big_t);
        self.landing = landing.clamp(0.0, 0.45 * big_t);
        self
    }

    /// The same swing reaching `offset` (in the takeoff sole's frame) at the end of its takeoff.
    pub fn with_takeoff_offset(mut self, offset: Vector3<f64>) -> Self {
        self.takeoff_offset = offset;
        self
    }

    /// The same swing with the sole pitched toe down by `pitch` [rad] around takeoff (the heel
    /// leaves first, as lipm_walking_controller's takeoff pitch): it rises over the takeoff
    /// phase (at least [`MIN_PITCH_FRACTION`] of the swing), holds as long, and falls back to
    /// level over as long again. A trailing foot lifted behind the body (stepping up) then needs
    /// less ankle flexion.
    ///
    /// The sole turns about its toe edge, `toe` [m] ahead of the sole centre: the centre rises
    /// by `toe sin(pitch)` and moves forward by `toe (1 - cos(pitch))` on top of the swing, so that
    /// the toe never goes below the swing's path (pitching about the centre would push the toe
    /// into the ground and the robot forward).
    pub fn with_takeoff_pitch(mut self, pitch: f64, toe: f64) -> Self {
        self.takeoff_pitch = pitch;
        self.toe = toe;
        self
    }

    /// The same swing landing heel first: the sole pitched toe up by `pitch` [rad] at the start
    /// of the landing phase (rising over as long before it), back to level at touchdown, turning
    /// about its heel edge `heel` [m] behind the sole centre (the heel stays on the swing's path).
    pub fn with_landing_pitch(mut self, pitch: f64, heel: f64) -> Self {
        self.landing_pitch = pitch;
        self.heel = heel;
        self
    }

    /// The sole at time `t` [s] from takeoff (clamped to the swing).
    pub fn at(&self, t: f64) -> SwingState {
        let t = t.clamp(0.0, self.duration.max(1e-6));
        let (tau, pace) = self.laid_out_time(t);
        let mut state = self.laid_out_at(tau);
        if pace != 1.0 {
            state.velocity *= pace;
            state.acceleration *= pace * pace;
            let (at, end) = (self.retime_at, self.horizontal_end());
            if self.retime_by > 0.0 && t < end {
                // Lifted back up over the rest of the horizontal motion, to the apex half-way.
                let span = end - at;
                let middle = self.laid_out_time(at + 0.5 * span).0;
                let lift = (self.apex - self.laid_out_at(middle).position.z).max(0.0);
                let u = (t - at) / span;
                let w = u * (1.0 - u);
                state.position.z += lift * 16.0 * w * w;
                state.velocity.z += lift * 32.0 * w * (1.0 - 2.0 * u) / span;
                state.acceleration.z += lift * 32.0 * (1.0 - 6.0 * w) / (span * span);
            }
        }
        state
    }

    /// The sole at time `t` [s] from takeoff of the swing as laid out (before a re-timing; the
    /// moves' times are on that clock).
    fn laid_out_at(&self, t: f64) -> SwingState {
        let big_t = self.laid_out_duration();
        let t = t.clamp(0.0, big_t);
        // Horizontal: between the takeoff and landing phases; the takeoff offset reached at the
        // end of the takeoff, blended out over the aerial phase.
        let (t0, t1) = (self.takeoff, self.landing);
        let span = (big_t - t0 - t1).max(1e-6);
        let (h, hd, hdd) = ramp(t, t0, span);
        let (a, ad, add) = if t0 > 0.0 { ramp(t, 0.0, t0) } else { (1.0, 0.0, 0.0) };
        // The landing planned at takeoff, and the moves blended in since.
        let mut first_end = self.end;
        let mut moved = [Vector3::zeros(); 3];
        for m in &self.moves[..self.move_count] {
            let d = Vector3::new(m.delta[0], m.delta[1], 0.0);
            first_end -= d;
            let from = m.t.max(t0);
            let (v, vd, vdd) = ramp(t, from, (big_t - t1 - from).max(1e-6));
            moved[0] += d * v;
            moved[1] += d * vd;
            moved[2] += d * vdd;
        }
        let dxy = first_end - self.start;
        let (sy0, cy0) = self.yaw[0].sin_cos();
        let o = &self.takeoff_offset;
        let offset = Vector3::new(cy0 * o.x - sy0 * o.y, sy0 * o.x + cy0 * o.y, o.z);
        let (w, wd, wdd) = (a - h, ad - hd, add - hdd);
        // Vertical: two pieces meeting at the apex.
        let half = 0.5 * big_t;
        let (z, zd, zdd) = if t <= half {
            let (v, d, dd) = ramp(t, 0.0, half);
            let rise = self.apex - self.start.z;
            (self.start.z + rise * v, rise * d, rise * dd)
        } else {
            let (v, d, dd) = ramp(t, half, half);
            let fall = self.end.z - self.apex;
            (self.apex + fall * v, fall * d, fall * dd)
        };
        let yaw = self.yaw[0] + (self.yaw[1] - self.yaw[0]) * h;
        // Takeoff pitch: up over its time, held as long, down over as long again; level again
        // before a landing pitch begins (or before the landing), however long the takeoff.
        let up_span = t0.max(MIN_PITCH_FRACTION * big_t);
        let land_span = t1.max(MIN_PITCH_FRACTION * big_t);
        let level_by = if self.landing_pitch != 0.0 { big_t - t1 - land_span } else { big_t - t1 };
        let down_end = (3.0 * up_span).min(level_by).max(up_span + 1e-6);
        let down_span = up_span.min(down_end - up_span);
        let (u, ud, udd) = ramp(t, 0.0, up_span);
        let (dn, dnd, dndd) = ramp(t, down_end - down_span, down_span);
        let (p, pd, pdd) =
            (self.takeoff_pitch * (u - dn), self.takeoff_pitch * (ud - dnd), self.takeoff_pitch * (udd - dndd));
        // Landing pitch (toe up): up before the landing, down over it.
        let (lu, lud, ludd) = ramp(t, big_t - t1 - land_span, land_span);
        let (ld, ldd, lddd) = if t1 > 0.0 { ramp(t, big_t - t1, t1) } else { (lu, lud, ludd) };
        let (q, qd, qdd) =
            (self.landing_pitch * (lu - ld), self.landing_pitch * (lud - ldd), self.landing_pitch * (ludd - lddd));
        // The pivots: about the toe (offset toe (1 - cos p) forward, toe sin p up) and about the
        // heel (heel (1 - cos q) backward, heel sin q up), along the sole's forward axis at the
        // takeoff yaw (the offset is a few millimetres at most, so a turn during the pitched
        // part of the swing moves the pivot by well under a millimetre).
        let pivot = |r: f64, x: f64, xd: f64, xdd: f64| {
            let (sx, cx) = x.sin_cos();
            (
                (r * (1.0 - cx), r * sx),
                (r * sx * xd, r * cx * xd),
                (r * (cx * xd * xd + sx * xdd), r * (cx * xdd - sx * xd * xd)),
            )
        };
        let (tp, tv, ta) = pivot(self.toe, p, pd, pdd);
        let (lp, lv, la) = pivot(self.heel, q, qd, qdd);
        let (fwd, up) = (tp.0 - lp.0, tp.1 + lp.1);
        let (fwdd, upd) = (tv.0 - lv.0, tv.1 + lv.1);
        let (fwddd, updd) = (ta.0 - la.0, ta.1 + la.1);
        SwingState {
            position: Vector3::new(
                self.start.x + dxy.x * h + offset.x * w + fwd * cy0,
                self.start.y + dxy.y * h + offset.y * w + fwd * sy0,
                z + offset.z * w + up,
            ) + moved[0],
            velocity: Vector3::new(
                dxy.x * hd + offset.x * wd + fwdd * cy0,
                dxy.y * hd + offset.y * wd + fwdd * sy0,
                zd + offset.z * wd + upd,
            ) + moved[1],
            acceleration: Vector3::new(
                dxy.x * hdd + offset.x * wdd + fwddd * cy0,
                dxy.y * hdd + offset.y * wdd + fwddd * sy0,
                zdd + offset.z * wdd + updd,
            ) + moved[2],
            yaw,
            pitch: p - q,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stair_step() -> Swing {
        // The HRP-4 staircase: 0.24 m tread, 0.185 m rise, swing height 0.24 m, SSP 1.4 s.
        Swing::new(Vector3::new(0.0, 0.1, 0.0), Vector3::new(0.24, 0.1, 0.185), [0.0, 0.2], 1.4, 0.24)
    }

    #[test]
    fn the_swing_starts_and_ends_at_rest_on_its_contacts() {
        let s = stair_step();
        for (t, p) in [(0.0, s.start), (s.duration, s.end)] {
            let st = s.at(t);
            assert!((st.position - p).norm() < 1e-12, "{t}: {:?}", st.position);
            assert!(st.velocity.norm() < 1e-12 && st.acceleration.norm() < 1e-9, "{t}: {st:?}");
        }
        assert_eq!(s.at(0.0).yaw, 0.0);
        assert!((s.at(s.duration).yaw - 0.2).abs() < 1e-12);
    }

    #[test]
    fn the_apex_is_the_swing_height_above_the_lower_contact_at_mid_swing() {
        let s = stair_step();
        assert!((s.apex - 0.24).abs() < 1e-12);
        let mid = s.at(0.5 * s.duration);
        assert!((mid.position.z - 0.24).abs() < 1e-12);
        assert!(mid.velocity.z.abs() < 1e-12);
        let highest = (0..=1400).map(|k| s.at(k as f64 * 1e-3).position.z).fold(f64::MIN, f64::max);
        assert!((highest - 0.24).abs() < 1e-9, "{highest}");
    }

    #[test]
    fn the_foot_lifts_and_lands_vertically() {
        let s = stair_step();
        let t0 = TAKEOFF_FRACTION * s.duration;
        for k in 0..=100 {
            let t = t0 * k as f64 / 100.0;
            let (up, down) = (s.at(t), s.at(s.duration - t));
            let flat = |p: Vector3<f64>| Vector3::new(p.x, p.y, 0.0);
            assert!((flat(up.position) - flat(s.start)).norm() < 1e-12, "no horizontal motion while lifting");
            assert!((flat(down.position) - flat(s.end)).norm() < 1e-12, "nor while landing");
        }
        // Clear of the stair's nosing: when the foot reaches the edge (x = tread) it is above
        // the tread.
        let over_edge = (0..=1400).map(|k| s.at(k as f64 * 1e-3)).find(|st| st.position.x >= 0.24 - 1e-9).unwrap();
        assert!(over_edge.position.z > 0.185, "{over_edge:?}");
    }

    #[test]
    fn the_takeoff_pitch_rises_during_takeoff_and_is_gone_before_the_landing() {
        let s = stair_step().with_takeoff_pitch(0.25, 0.08);
        let t0 = TAKEOFF_FRACTION * s.duration;
        assert_eq!(s.at(0.0).pitch, 0.0);
        assert!((s.at(t0).pitch - 0.25).abs() < 1e-12);
        assert!((s.at(1.5 * t0).pitch - 0.25).abs() < 1e-12);
        for k in 0..=100 {
            let t = 3.0 * t0 + (s.duration - 3.0 * t0) * k as f64 / 100.0;
            assert!(s.at(t).pitch.abs() < 1e-12, "level from 60 % of the swing: {t}");
        }
        assert_eq!(stair_step().at(t0).pitch, 0.0, "no pitch by default");
    }

    #[test]
    fn a_pitched_sole_turns_about_its_toe_which_follows_the_level_swing() {
        let (level, toe) = (stair_step(), 0.08);
        let pitched = level.with_takeoff_pitch(0.25, toe);
        let mut highest_lift = 0.0_f64;
        for k in 0..=1400 {
            let t = k as f64 * 1e-3;
            let (a, b) = (level.at(t), pitched.at(t));
            // Toe edge of the pitched sole (toe down = positive pitch about the sole's y axis).
            let toe_of = |st: &SwingState| {
                let (sp, cp) = st.pitch.sin_cos();
                st.position + Vector3::new(toe * cp * st.yaw.cos(), toe * cp * st.yaw.sin(), -toe * sp)
            };
            let level_toe = a.position + Vector3::new(toe * a.yaw.cos(), toe * a.yaw.sin(), 0.0);
            assert!((toe_of(&b).z - level_toe.z).abs() < 1e-12, "t = {t}: the toe stays on the path");
            assert!((toe_of(&b) - level_toe).norm() < 1e-3, "t = {t}: {:?} vs {level_toe:?}", toe_of(&b));
            highest_lift = highest_lift.max(b.position.z - a.position.z);
        }
        assert!((highest_lift - toe * 0.25_f64.sin()).abs() < 1e-9, "{highest_lift}");
    }

    #[test]
    fn the_takeoff_and_landing_durations_bound_the_horizontal_motion() {
        // lipm_walking_controller's staircase: takeoff 0.42 s, landing 0.1 s of a 1.4 s swing.
        let s = stair_step().with_phases(0.42, 0.1);
        let flat = |p: Vector3<f64>| Vector3::new(p.x, p.y, 0.0);
        for k in 0..=100 {
            let up = s.at(0.42 * k as f64 / 100.0);
            let down = s.at(s.duration - 0.1 * k as f64 / 100.0);
            assert!((flat(up.position) - flat(s.start)).norm() < 1e-12, "lifting straight up");
            assert!((flat(down.position) - flat(s.end)).norm() < 1e-12, "landing straight down");
        }
        let default = stair_step();
        let t = 0.35;
        assert!(default.at(t).position.x > 1e-3 && s.at(t).position.x.abs() < 1e-12, "the phases are the plan's");
    }

    #[test]
    fn the_takeoff_offset_is_reached_at_the_end_of_the_takeoff_in_the_sole_frame() {
        let yawed = Swing::new(Vector3::zeros(), Vector3::new(0.3, 0.0, 0.0), [0.5, 0.5], 1.0, 0.05)
            .with_phases(0.2, 0.2)
            .with_takeoff_offset(Vector3::new(-0.03, 0.0, 0.0));
        let at = yawed.at(0.2).position;
        assert!((at.x + 0.03 * 0.5f64.cos()).abs() < 1e-12 && (at.y + 0.03 * 0.5f64.sin()).abs() < 1e-12, "{at:?}");
        assert!((yawed.at(1.0).position - yawed.end).norm() < 1e-12, "blended out by the landing");
        // It moves the foot back first: behind the start during the takeoff.
        assert!(yawed.at(0.1).position.x < -1e-3);
    }

    #[test]
    fn the_landing_pitch_lands_heel_first_about_the_heel() {
        let (heel, level) = (0.08, stair_step().with_phases(0.28, 0.28));
        let pitched = level.with_landing_pitch(0.3, heel);
        let land = pitched.duration - pitched.landing;
        assert!((pitched.at(land).pitch + 0.3).abs() < 1e-12, "toe up at the start of the landing");
        assert!(pitched.at(pitched.duration).pitch.abs() < 1e-12, "level at touchdown");
        assert!(pitched.at(0.5 * pitched.duration).pitch.abs() < 1e-12, "level in mid-swing");
        for k in 0..=1400 {
            let t = k as f64 * 1e-3;
            let (a, b) = (level.at(t), pitched.at(t));
            // Heel edge of the pitched sole: toe up is a negative pitch about the sole's y axis.
            let (sp, cp) = b.pitch.sin_cos();
            let heel_of = b.position + Vector3::new(-heel * cp, 0.0, heel * sp);
            let level_heel = a.position + Vector3::new(-heel, 0.0, 0.0);
            assert!((heel_of - level_heel).norm() < 1e-9, "t = {t}: the heel stays on the path");
        }
    }

    #[test]
    fn velocities_and_accelerations_are_the_derivatives_of_the_positions() {
        let s = stair_step()
            .with_phases(0.3, 0.2)
            .with_takeoff_offset(Vector3::new(-0.03, 0.01, 0.01))
            .with_landing_pitch(0.2, 0.08)
            .with_takeoff_pitch(0.25, 0.08);
        let h = 1e-6;
        for k in 1..140 {
            let t = k as f64 * 0.01;
            let (a, b, c) = (s.at(t - h), s.at(t), s.at(t + h));
            let v = (c.position - a.position) / (2.0 * h);
            let acc = (c.velocity - a.velocity) / (2.0 * h);
            assert!((v - b.velocity).norm() < 1e-5, "t = {t}: {v:?} vs {:?}", b.velocity);
            assert!((acc - b.acceleration).norm() < 1e-3, "t = {t}: {acc:?} vs {:?}", b.acceleration);
        }
    }

    #[test]
    fn a_landing_moved_mid_swing_is_reached_without_a_jump() {
        let before = stair_step().with_phases(0.3, 0.2);
        let moves = [LandingMove { t: 0.5, delta: [0.05, 0.12] }, LandingMove { t: 0.8, delta: [-0.02, 0.03] }];
        let mut after = before;
        after.end += Vector3::new(0.03, 0.15, 0.0);
        let after = after.with_moves(&moves);
        // Until the first move the swing is the one planned; it lands on the moved landing.
        for k in 0..=50 {
            let t = k as f64 * 0.01;
            assert!((after.at(t).position - before.at(t).position).norm() < 1e-12, "t = {t}");
        }
        assert!((after.at(after.duration).position - after.end).norm() < 1e-12);
        assert!(after.at(after.horizontal_end()).velocity.xy().norm() < 1e-9, "at rest horizontally when it descends");
        // Continuous across each move: position, velocity and acceleration.
        let h = 1e-7;
        for m in &moves {
            let (a, b) = (after.at(m.t - h), after.at(m.t + h));
            assert!((a.position - b.position).norm() < 1e-6, "{m:?}");
            assert!((a.velocity - b.velocity).norm() < 1e-4, "{m:?}");
            assert!((a.acceleration - b.acceleration).norm() < 1e-2, "{m:?}");
        }
        // And the derivatives are those of the positions.
        for k in 1..140 {
            let t = k as f64 * 0.01 + 0.003;
            let (a, b, c) = (after.at(t - 1e-6), after.at(t), after.at(t + 1e-6));
            assert!(((c.position - a.position) / 2e-6 - b.velocity).norm() < 1e-5, "t = {t}");
            assert!(((c.velocity - a.velocity) / 2e-6 - b.acceleration).norm() < 1e-3, "t = {t}");
        }
    }

    /// A flat step of 0.8 s, 0.3 m forward and 0.1 m out, 4 cm high.
    fn flat_step() -> Swing {
        Swing::new(Vector3::new(0.0, -0.07, 0.0), Vector3::new(0.3, 0.03, 0.0), [0.0, 0.1], 0.8, 0.04)
    }

    #[test]
    fn a_swing_retimed_sooner_runs_the_rest_of_its_path_faster_and_lands_at_rest() {
        let laid = flat_step();
        let (at, by) = (0.3, -0.15);
        let s = laid.retimed(at, by);
        assert!((s.duration - 0.65).abs() < 1e-12);
        let pace = (0.8 - at) / (0.8 + by - at);
        for k in 0..=650 {
            let t = k as f64 * 1e-3;
            // The same path: before `at` as laid out, after it at the laid-out time `pace` ahead.
            let tau = if t <= at { t } else { at + (t - at) * pace };
            let (a, b) = (s.at(t), laid.at(tau));
            assert!((a.position - b.position).norm() < 1e-12, "t = {t}");
            assert!((a.yaw - b.yaw).abs() < 1e-12, "t = {t}");
            if t > at {
                assert!((a.velocity - b.velocity * pace).norm() < 1e-12, "t = {t}");
            }
        }
        // On the landing, at rest, 0.15 s sooner; the horizontal motion ends as much sooner in
        // proportion.
        let end = s.at(s.duration);
        assert!((end.position - laid.end).norm() < 1e-12 && end.velocity.norm() < 1e-12);
        assert!((s.horizontal_end() - (at + (laid.horizontal_end() - at) / pace)).abs() < 1e-12);
        assert!(s.at(s.horizontal_end()).velocity.xy().norm() < 1e-9);
        // The laid-out clock of the re-timed swing.
        assert_eq!(s.laid_out_time(0.2), (0.2, 1.0));
        let (tau, p) = s.laid_out_time(0.5);
        assert!((tau - (at + 0.2 * pace)).abs() < 1e-12 && (p - pace).abs() < 1e-12);
    }

    #[test]
    fn a_swing_retimed_later_is_lifted_back_up_and_lands_at_rest() {
        let laid = flat_step();
        // Re-timed as it descends (0.5 s in, past its apex), 0.15 s later.
        let (at, by) = (0.5, 0.15);
        let s = laid.retimed(at, by);
        assert!((s.duration - 0.95).abs() < 1e-12);
        let h = 1e-7;
        assert!((s.at(at - h).position - s.at(at + h).position).norm() < 1e-6, "continuous at the re-timing");
        // Back up to the apex half-way through the rest of the horizontal motion.
        let middle = s.at(0.5 * (at + s.horizontal_end())).position.z;
        assert!((middle - laid.apex).abs() < 1e-12, "{middle}");
        assert!(middle > laid.at(at).position.z + 0.004);
        let end = s.at(s.duration);
        assert!((end.position - laid.end).norm() < 1e-12 && end.velocity.norm() < 1e-12);
        // The derivatives are those of the positions after the re-timing.
        for k in 1..44 {
            let t = at + k as f64 * 0.01 + 0.003;
            let (a, b, c) = (s.at(t - 1e-6), s.at(t), s.at(t + 1e-6));
            assert!(((c.position - a.position) / 2e-6 - b.velocity).norm() < 1e-5, "t = {t}");
            assert!(((c.velocity - a.velocity) / 2e-6 - b.acceleration).norm() < 1e-3, "t = {t}");
        }
    }

    #[test]
    fn a_swing_is_retimed_once_in_its_horizontal_motion_and_at_most_twice_as_fast() {
        let laid = flat_step();
        let once = laid.retimed(0.3, -0.1);
        assert_ne!(once, laid);
        assert_eq!(once.retimed(0.4, -0.05), once, "a second re-timing");
        assert_eq!(laid.retimed(0.1, -0.1), laid, "still lifting");
        assert_eq!(laid.retimed(0.7, -0.05), laid, "descending");
        assert_eq!(laid.retimed(0.3, -0.3), laid, "faster than twice");
        assert_eq!(laid.retimed(0.3, 0.0), laid);
    }

    #[test]
    fn a_landing_moved_after_a_retiming_is_reached_on_the_new_clock() {
        let laid = flat_step();
        let s = laid.retimed(0.3, -0.15);
        // A move made 0.35 s into the re-timed swing, on the laid-out clock.
        let (tau, _) = s.laid_out_time(0.35);
        let mut moved = s;
        moved.end += Vector3::new(0.0, 0.1, 0.0);
        let moved = moved.with_moves(&[LandingMove { t: tau, delta: [0.0, 0.1] }]);
        for k in 0..=350 {
            let t = k as f64 * 1e-3;
            assert!((moved.at(t).position - s.at(t).position).norm() < 1e-12, "t = {t}");
        }
        let h = 1e-7;
        assert!((moved.at(0.35 - h).velocity - moved.at(0.35 + h).velocity).norm() < 1e-4);
        let end = moved.at(moved.duration);
        assert!((end.position - moved.end).norm() < 1e-12 && end.velocity.norm() < 1e-12);
        assert!(moved.at(moved.horizontal_end()).velocity.xy().norm() < 1e-9);
    }
}
