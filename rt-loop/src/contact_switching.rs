//! Contact switching for walking (issue 5): touchdown detection from the ankle force sensors,
//! with early and late touchdowns handled, one swing at a time. Pure logic, allocation-free; the
//! walking cycle (not wired yet) calls [`SwingMonitor::update`] every period with the swing
//! foot's measured normal force.
//!
//! * Touchdown: the normal force above `touchdown_force` for `confirm_cycles` periods in a row
//!   (one noisy sample is not a contact), inside the landing window (the last `early_window`
//!   seconds of the planned swing, or later). Before the window a force is a scuff: reported,
//!   not a contact.
//! * Early touchdown: detected before the planned end: the swing stops where it is (the foot is
//!   on the ground) and double support starts now; the event says how early.
//! * Late touchdown: the planned end has passed without contact: the swing foot keeps descending
//!   below its planned landing height at `descent_speed` ([`SwingMonitor::extra_descent`]) for
//!   at most `max_late`; contact then ends the swing (late by so much), otherwise the touchdown
//!   is missed and the caller stops walking (safe mode over the stance foot).
//! * Liftoff of the next swing foot: its force below `liftoff_force` for `confirm_cycles`.

/// Thresholds of the contact switching.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Normal force that makes a contact [N].
    pub touchdown_force: f64,
    /// Normal force below which a foot has left the ground [N].
    pub liftoff_force: f64,
    /// Periods a force condition must hold.
    pub confirm_cycles: u32,
    /// Landing window before the planned end of the swing [s].
    pub early_window: f64,
    /// Longest wait past the planned end [s].
    pub max_late: f64,
    /// Longest the swing foot is held on the ground at the start of a single support while it
    /// still carries weight [s]: it lifts once unloaded (below `liftoff_force`), or after this.
    pub max_liftoff_delay: f64,
    /// Descent speed below the planned landing while late [m/s].
    pub descent_speed: f64,
    /// Fastest the swing foot's target moves horizontally [m/s]: a preview that jumps (a walk
    /// resumed after a halt, re-timed) is followed at this speed, not in one period.
    pub max_swing_speed: f64,
    /// How long a landed foot must carry almost nothing (under half `liftoff_force`) before its
    /// target is lowered to find the ground again [s] (longer than a touchdown's bounce:
    /// [`crate::footstep_follower::FootstepFollower`]'s seating).
    pub reseat_after: f64,
}

impl Params {
    /// Thresholds for a robot of `mass` [kg]: touchdown at 10 % of its weight, liftoff below 5 %,
    /// 2 periods, a 0.15 s landing window, 0.3 s of late descent at 5 cm/s, a loaded foot held
    /// down for at most 0.1 s, swing targets followed at up to 1.2 m/s (the 2 m walk's swings
    /// peak at about 0.95 m/s; a swing whose landing moves is followed faster:
    /// [`crate::footstep_follower::FootstepFollower::track_landing`]), a landed foot lowered
    /// again after 0.05 s without load (a bounce on the stiffest servos lasts 2 to 3 periods).
    pub fn for_mass(mass: f64) -> Self {
        let weight = mass * robot_model::pendulum::GRAVITY;
        Self {
            touchdown_force: 0.1 * weight,
            liftoff_force: 0.05 * weight,
            confirm_cycles: 2,
            early_window: 0.15,
            max_late: 0.3,
            max_liftoff_delay: 0.1,
            descent_speed: 0.05,
            max_swing_speed: 1.2,
            reseat_after: 0.05,
        }
    }
}

/// What an update found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Nothing new.
    None,
    /// Force on the swing foot before the landing window (not a contact).
    Scuff,
    /// The swing foot landed, `early_by` [s] before the planned end (0 or more).
    Touchdown {
        /// How early [s].
        early_by: f64,
    },
    /// The swing foot landed `late_by` [s] after the planned end.
    LateTouchdown {
        /// How late [s].
        late_by: f64,
    },
    /// No contact by `max_late` after the planned end.
    TouchdownMissed,
    /// The foot about to swing has left the ground.
    Liftoff,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Waiting for the next swing foot to leave the ground.
    Lifting,
    /// In the air until about `planned_end`.
    Swinging,
    /// Landed (or missed): this swing is over.
    Done,
}

/// Watches one swing foot from liftoff to touchdown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingMonitor {
    params: Params,
    planned_end: f64,
    state: State,
    streak: u32,
    late_since: Option<f64>,
    /// Time of the first update (the single support's start).
    started: Option<f64>,
}

impl SwingMonitor {
    /// A swing planned to land at `planned_end` [s]; the foot is still on the ground.
    pub fn new(params: Params, planned_end: f64) -> Self {
        Self { params, planned_end, state: State::Lifting, streak: 0, late_since: None, started: None }
    }

    /// The swing re-timed in the air (a walk on command moved its touchdown to catch a DCM
    /// error): it is now planned to land at `planned_end` [s]. Not once it is late, nor once it is
    /// over.
    pub fn retime(&mut self, planned_end: f64) {
        if self.late_since.is_none() && self.state != State::Done {
            self.planned_end = planned_end;
        }
    }

    /// Whether the foot has left the ground (or was let go after `max_liftoff_delay`).
    pub fn lifted(&self) -> bool {
        self.state != State::Lifting
    }

    /// Whether the swing is over (landed or missed).
    pub fn done(&self) -> bool {
        self.state == State::Done
    }

    /// How far below its planned landing height the swing foot should be at `t` [m]: 0 until the
    /// planned end, then the late descent.
    pub fn extra_descent(&self, t: f64) -> f64 {
        match self.late_since {
            Some(start) if self.state == State::Swinging => {
                self.params.descent_speed * (t - start).clamp(0.0, self.params.max_late)
            }
            _ => 0.0,
        }
    }

    /// One period at time `t` [s] with the swing foot's normal force `fz` [N].
    pub fn update(&mut self, t: f64, fz: f64) -> Event {
        let p = self.params;
        match self.state {
            State::Done => Event::None,
            State::Lifting => {
                let started = *self.started.get_or_insert(t);
                self.streak = if fz < p.liftoff_force { self.streak + 1 } else { 0 };
                if self.streak >= p.confirm_cycles || t - started >= p.max_liftoff_delay {
                    self.state = State::Swinging;
                    self.streak = 0;
                    return Event::Liftoff;
                }
                Event::None
            }
            State::Swinging => {
                let loaded = fz > p.touchdown_force;
                self.streak = if loaded { self.streak + 1 } else { 0 };
                let in_window = t >= self.planned_end - p.early_window;
                if self.streak >= p.confirm_cycles && in_window {
                    self.state = State::Done;
                    return if t <= self.planned_end {
                        Event::Touchdown { early_by: self.planned_end - t }
                    } else {
                        Event::LateTouchdown { late_by: t - self.planned_end }
                    };
                }
                if t > self.planned_end {
                    let since = *self.late_since.get_or_insert(self.planned_end);
                    if t - since > p.max_late {
                        self.state = State::Done;
                        return Event::TouchdownMissed;
                    }
                }
                if loaded && !in_window && self.streak == 1 {
                    return Event::Scuff;
                }
                Event::None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;
    const WEIGHT: f64 = 39.0 * 9.81;

    fn params() -> Params {
        Params::for_mass(39.0)
    }

    /// Runs a swing planned to end at 1.0 s with the force profile `fz(t)` until an event other
    /// than None/Liftoff/Scuff; returns it, its time, and the scuffs seen.
    fn run(fz: impl Fn(f64) -> f64) -> (Event, f64, usize, f64) {
        let mut m = SwingMonitor::new(params(), 1.0);
        let mut scuffs = 0;
        let mut deepest = 0.0f64;
        for k in 0..400 {
            let t = k as f64 * DT;
            deepest = deepest.max(m.extra_descent(t));
            match m.update(t, fz(t)) {
                Event::None | Event::Liftoff => {}
                Event::Scuff => scuffs += 1,
                e => return (e, t, scuffs, deepest),
            }
        }
        (Event::None, 2.0, scuffs, deepest)
    }

    /// Loaded until 0.1 s (liftoff), in the air, loaded again from `landing`.
    fn profile(landing: f64) -> impl Fn(f64) -> f64 {
        move |t| if t < 0.1 || t >= landing { 0.5 * WEIGHT } else { 2.0 }
    }

    /// The touchdown's offset from the planned end [s] (negative: early).
    fn offset(e: Event) -> f64 {
        match e {
            Event::Touchdown { early_by } => -early_by,
            Event::LateTouchdown { late_by } => late_by,
            other => panic!("not a touchdown: {other:?}"),
        }
    }

    #[test]
    fn a_touchdown_on_time_is_confirmed_after_the_confirmation_periods() {
        let (e, t, scuffs, _) = run(profile(1.0));
        assert_eq!(scuffs, 0);
        // Contact from 1.0 s, confirmed by the second loaded period.
        assert!((offset(e) - DT).abs() < 1e-9, "{e:?} at {t}");
        let (e, _, _, _) = run(profile(1.0 - DT));
        assert!(offset(e).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn an_early_touchdown_inside_the_window_ends_the_swing_early() {
        let (e, t, _, _) = run(profile(0.9));
        assert!(matches!(e, Event::Touchdown { early_by } if (early_by - (0.1 - DT)).abs() < 1e-9), "{e:?} at {t}");
    }

    #[test]
    fn a_force_before_the_landing_window_is_a_scuff_not_a_contact() {
        // A 20 ms knock at 0.5 s, then a landing on time.
        let (e, _, scuffs, _) =
            run(|t| if t < 0.1 || (0.5..0.52).contains(&t) || t >= 1.0 { 0.5 * WEIGHT } else { 2.0 });
        assert_eq!(scuffs, 1);
        assert!((offset(e) - DT).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn one_noisy_sample_is_not_a_contact() {
        let (e, _, _, _) = run(|t| if t < 0.1 || (t - 0.95).abs() < 1e-9 || t >= 1.05 { 0.5 * WEIGHT } else { 2.0 });
        assert!(matches!(e, Event::LateTouchdown { late_by } if (late_by - 0.055).abs() < 1e-9), "{e:?}");
    }

    #[test]
    fn a_late_touchdown_descends_below_the_planned_landing_then_lands() {
        let (e, _, _, deepest) = run(profile(1.08));
        assert!(matches!(e, Event::LateTouchdown { late_by } if (late_by - 0.085).abs() < 1e-9), "{e:?}");
        // Descending from the planned end until the confirming period, at 5 cm/s.
        assert!((deepest - 0.05 * 0.085).abs() < 1e-9, "descended {deepest} m");
    }

    #[test]
    fn no_contact_by_the_late_limit_is_a_missed_touchdown() {
        let (e, t, _, deepest) = run(profile(5.0));
        assert_eq!(e, Event::TouchdownMissed);
        let late = Params::for_mass(40.0).max_late;
        assert!(t > 1.0 + late - 1e-9 && t < 1.0 + late + DT + 1e-9, "given up {late} s after the planned end: {t}");
        assert!((deepest - 0.05 * late).abs() < 1e-9);
    }

    #[test]
    fn the_swing_starts_once_the_foot_is_unloaded() {
        let mut m = SwingMonitor::new(params(), 1.0);
        assert_eq!(m.update(0.0, 0.5 * WEIGHT), Event::None);
        assert_eq!(m.update(0.005, 3.0), Event::None);
        assert_eq!(m.update(0.010, 3.0), Event::Liftoff);
        assert!(!m.done());
    }
}
