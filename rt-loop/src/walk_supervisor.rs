//! The walk's state in the rt-loop: whether the robot follows the walking preview, stands halted
//! over its support until a worker answers again, or has stopped for good, and what it reports
//! about it (docs/design.md §5 step 3, docs/faults.md).
//!
//! One cycle calls, in order: [`WalkSupervisor::resume_if_answered`] (a halted walk resumes from
//! rest when a preview answering a request made since the halt arrives),
//! [`WalkSupervisor::halt_if_ran_out`] (the preview ran out or the HAL reported a hardware fault),
//! [`WalkSupervisor::follow`] (the footstep follower's contacts and foot targets) and
//! [`WalkSupervisor::held_reference`] (the resting reference that replaces the preview while the
//! walk does not follow it). Pattern time is control time less the cycles the walk stood halted
//! before it resumed.

use std::fmt;

use nalgebra::{Isometry3, Vector3};
use shm_types::PreviewSample;

use crate::footstep_follower::{FootState, FootstepFollower, HaltLanding};
use crate::reference::Reference;
use crate::stats::RunStats;
use crate::wrench_distribution::Foot;

/// Where the walk is.
// One value for the run, held in place: boxing the resting reference would allocate in the loop.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub enum WalkState {
    /// No plan: the robot stands on the standing preview.
    Standing,
    /// Following the walking preview.
    Walking,
    /// The walking preview ran out (worker dead or late) or the HAL reported a hardware fault:
    /// the robot rests over its support (`rest`), pattern time stands at `pattern_cycle` since
    /// the control cycle `since_cycle` (the plan requests ask for it, from rest); a swing that
    /// was in the air is put down on `landing`'s foothold, and such a halt never resumes.
    Halted {
        /// The resting reference.
        rest: PreviewSample,
        /// Pattern time of the halt [cycles].
        pattern_cycle: u64,
        /// Control cycle of the halt.
        since_cycle: u64,
        /// The swing being put down.
        landing: Option<HaltLanding>,
    },
    /// A touchdown was missed: the robot rests over its support for good.
    Stopped {
        /// The resting reference.
        rest: PreviewSample,
    },
}

/// What the walk reports in the summary's faults.
#[derive(Debug, Clone, PartialEq)]
pub enum WalkFault {
    /// The HAL flagged a hardware fault (servo alarm, power, temperature) at `at_s`.
    HardwareFault {
        /// Robot time [s].
        at_s: f64,
        /// Whether a plan was being walked.
        walking: bool,
        /// Whether a swing in the air was put down on a foothold.
        landed: bool,
    },
    /// The walking preview ran out at `at_s`.
    PreviewRanOut {
        /// Robot time [s].
        at_s: f64,
        /// What followed.
        then: AfterHalt,
    },
    /// The touchdown of `step` (1-based) was missed at `at_s`.
    MissedTouchdown {
        /// The step.
        step: u32,
        /// Robot time [s].
        at_s: f64,
    },
}

/// What followed a halt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AfterHalt {
    /// The walk resumed at this robot time [s].
    Resumed(f64),
    /// The swing foot was put down and the robot stopped on both feet.
    Landed,
    /// A worker answered while the robot was not at rest on its support.
    NotAtRest,
    /// No worker answered.
    NotResumed,
}

impl fmt::Display for WalkFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::HardwareFault { at_s, walking: false, .. } => write!(
                f,
                "rt-loop: the HAL reported a hardware fault at t={at_s:.3} s (its summary names it); standing"
            ),
            Self::HardwareFault { at_s, walking: true, landed } => write!(
                f,
                "rt-loop: the HAL reported a hardware fault at t={at_s:.3} s (its summary names it); walking stopped{}, standing (not resumed)",
                if landed { ", the swing foot put down on a foothold" } else { "" }
            ),
            Self::PreviewRanOut { at_s: t, then: AfterHalt::Resumed(r) } => write!(
                f,
                "rt-loop: the walking preview ran out at t={t:.3} s; walking stopped at rest over the support, resumed at t={r:.3} s"
            ),
            Self::PreviewRanOut { at_s: t, then: AfterHalt::Landed } => write!(
                f,
                "rt-loop: the walking preview ran out at t={t:.3} s in a single support; the swing foot was put down on a foothold and the robot stopped on both feet (not resumed)"
            ),
            Self::PreviewRanOut { at_s: t, then: AfterHalt::NotAtRest } => write!(
                f,
                "rt-loop: the walking preview ran out at t={t:.3} s; walking stopped over the support, not resumed (the robot was not at rest on its support when the worker answered again)"
            ),
            Self::PreviewRanOut { at_s: t, then: AfterHalt::NotResumed } => write!(
                f,
                "rt-loop: the walking preview ran out at t={t:.3} s; walking stopped, at rest over the support (not resumed)"
            ),
            Self::MissedTouchdown { step, at_s: t } => write!(
                f,
                "rt-loop: touchdown of step {step} missed at t={t:.3} s; walking stopped, standing over the support"
            ),
        }
    }
}

/// A step's takeoff and landing footholds (world) and its single-support duration [s].
pub type Foothold = (Isometry3<f64>, Isometry3<f64>, f64);

/// The walk's state and its history over a run.
pub struct WalkSupervisor {
    state: WalkState,
    follower: Option<FootstepFollower>,
    /// Each step's footholds, for a halt in a single support to put its swing foot down.
    footholds: Vec<Foothold>,
    /// Cycles the walk stood halted before it resumed.
    paused_cycles: u64,
    /// Control cycles of the first halt, the first resumption and the first hardware fault.
    halted_at: Option<u64>,
    resumed_at: Option<u64>,
    hardware_fault_at: Option<u64>,
    /// A worker answered while the robot was not at rest (the walk stayed halted then).
    resume_refused: bool,
}

impl WalkSupervisor {
    /// The supervisor of a walk along `footholds` with `follower`, or of a stand (`None`).
    pub fn new(follower: Option<FootstepFollower>, footholds: Vec<Foothold>) -> Self {
        Self {
            state: if follower.is_some() { WalkState::Walking } else { WalkState::Standing },
            follower,
            footholds,
            paused_cycles: 0,
            halted_at: None,
            resumed_at: None,
            hardware_fault_at: None,
            resume_refused: false,
        }
    }

    /// Where the walk is.
    pub fn state(&self) -> &WalkState {
        &self.state
    }

    /// The footstep follower's last state (contacts, anchors), when walking a plan.
    pub fn feet(&self) -> Option<&FootState> {
        self.follower.as_ref().and_then(FootstepFollower::last)
    }

    /// The HAL flagged a hardware fault in the frame of `cycle`: the walk halts and never
    /// resumes.
    pub fn hardware_fault(&mut self, cycle: u64) {
        self.hardware_fault_at.get_or_insert(cycle);
    }

    /// Pattern time of the control cycle `cycle` [cycles].
    pub fn pattern_cycle(&self, cycle: u64) -> u64 {
        cycle - self.paused_cycles
    }

    /// The pattern time a plan request made at `cycle` asks for, and whether the walk is halted
    /// (a halted walk asks for the halt's pattern time, from rest).
    pub fn request_pattern_cycle(&self, cycle: u64) -> (u64, bool) {
        match self.state {
            WalkState::Halted { pattern_cycle, .. } => (pattern_cycle, true),
            _ => (self.pattern_cycle(cycle), false),
        }
    }

    /// A halted walk resumes when a worker is back (its preview, `reference`, starts after the
    /// halt) and the robot is at rest (`at_rest`: the DCM on the resting reference, no foot
    /// loaded that it does not stand on), unless a swing was put down or the HAL reported a
    /// hardware fault.
    pub fn resume_if_answered(
        &mut self,
        reference: &Reference,
        safe_mode: bool,
        cycle: u64,
        at_rest: impl FnOnce(Option<&FootState>) -> bool,
    ) {
        let (WalkState::Halted { pattern_cycle, since_cycle, landing, .. }, Some(start)) =
            (self.state, reference.start_cycle)
        else {
            return;
        };
        if start <= since_cycle || reference.held || reference.sample.is_none() || safe_mode {
            return;
        }
        // A halt that finished its step stands where the re-timed walk (which resumes mid-swing)
        // does not know: it stays halted.
        if at_rest(self.feet()) && landing.is_none() && self.hardware_fault_at.is_none() {
            self.state = WalkState::Walking;
            self.paused_cycles = start - pattern_cycle;
            self.resumed_at.get_or_insert(cycle);
        } else {
            self.resume_refused = true;
        }
    }

    /// A walk whose preview ran out (`reference.held`: worker dead or late) or whose HAL reported
    /// a hardware fault halts: the robot comes to rest over the feet it stands on, as they are (a
    /// swing foot stays where it is), and so stays until a worker answers again. A swing in the
    /// air is put down when resting on the support foot alone could fail: onto its landing
    /// foothold when that foot cannot capture the DCM, back onto its takeoff foothold when it has
    /// just lifted (held a few millimetres up, it touches the ground as the robot sways);
    /// otherwise it is held where it is.
    pub fn halt_if_ran_out(&mut self, reference: &Reference, cycle: u64, feet: &[Foot; 2], dcm: &Vector3<f64>) {
        if !matches!(self.state, WalkState::Walking) || !(reference.held || self.hardware_fault_at.is_some()) {
            return;
        }
        let Some(f) = self.follower.as_ref() else { return };
        let (Some(state), Some(sample)) = (f.last(), reference.sample.as_ref()) else { return };
        let pattern_cycle = self.pattern_cycle(cycle);
        let pattern_t = pattern_cycle as f64 * robot_model::scenario::CONTROL_PERIOD_S;
        let landing = f.swing_in_air().and_then(|(foot, step)| {
            let &(takeoff, landing, single_support) = self.footholds.get((step as usize).checked_sub(1)?)?;
            let foothold = if !HaltLanding::captures(&feet[1 - foot], dcm) {
                landing
            } else if sample.phase_remaining > (1.0 - HaltLanding::JUST_LIFTED) * single_support {
                takeoff
            } else {
                return None;
            };
            Some(HaltLanding::new(sample, foot, foothold, pattern_t))
        });
        self.state = WalkState::Halted { rest: resting(sample, state), pattern_cycle, since_cycle: cycle, landing };
        self.halted_at.get_or_insert(cycle);
    }

    /// The contacts and foot targets of this cycle at pattern time `pattern_t` from the preview's
    /// `sample`, the measured normal forces `fz` and soles `measured`: the follower's, frozen
    /// while the walk rests, in safe mode or on a rejected frame (`valid` false); a halted swing
    /// follows its landing. A missed touchdown stops the walk.
    #[allow(clippy::too_many_arguments)]
    pub fn follow(
        &mut self,
        sample: &PreviewSample,
        pattern_t: f64,
        safe_mode: bool,
        valid: bool,
        fz: [f64; 2],
        measured: [Isometry3<f64>; 2],
        stats: &mut RunStats,
    ) -> Option<FootState> {
        let f = self.follower.as_mut()?;
        let landing = match self.state {
            WalkState::Halted { landing, .. } => landing.filter(|_| !safe_mode && valid),
            _ => None,
        };
        if let Some(landing) = landing {
            // Halted in the air: the swing lands on its foothold, then the robot rests on both
            // feet.
            let swing = landing.sample(pattern_t);
            let mut foot_state = f.update(pattern_t, &swing, fz, measured);
            if foot_state.is_some_and(|s| s.touched_down.is_some_and(|(foot, _)| foot == landing.foot())) {
                f.set_landed_height(landing.foot(), landing.ground_height());
                foot_state = f.last().copied();
            }
            if let (Some(state), WalkState::Halted { rest, .. }) = (foot_state.as_ref(), &mut self.state) {
                *rest = resting(&swing, state);
            }
            return foot_state;
        }
        if safe_mode || !matches!(self.state, WalkState::Walking) || !valid {
            return f.last().copied();
        }
        let foot_state = f.update(pattern_t, sample, fz, measured);
        if let Some((_, error)) = foot_state.and_then(|s| s.touched_down) {
            stats.record_landing_error(error.x, error.y);
        }
        if let (Some(_), Some(state)) = (f.missed_at, foot_state.as_ref()) {
            self.state = WalkState::Stopped { rest: resting(sample, state) };
        }
        foot_state
    }

    /// The resting reference that replaces the preview while the walk is halted or stopped.
    pub fn held_reference(&self) -> Option<PreviewSample> {
        match self.state {
            WalkState::Halted { rest, .. } | WalkState::Stopped { rest } => Some(rest),
            WalkState::Standing | WalkState::Walking => None,
        }
    }

    /// The run's end: the walk's figures into `stats`, and its faults (in control time).
    pub fn finish(&mut self, stats: &mut RunStats) -> Vec<WalkFault> {
        let dt = robot_model::scenario::CONTROL_PERIOD_S;
        let time = |c: u64| c as f64 * dt;
        let mut faults = Vec::new();
        let landed = matches!(self.state, WalkState::Halted { landing: Some(_), .. });
        if let Some(at) = self.hardware_fault_at {
            stats.walking_stopped_at_s = self.halted_at.map(time);
            faults.push(WalkFault::HardwareFault { at_s: time(at), walking: self.follower.is_some(), landed });
        } else if let Some(at) = self.halted_at {
            stats.walking_stopped_at_s = Some(time(at));
            stats.walking_resumed_at_s = self.resumed_at.map(time);
            let then = match stats.walking_resumed_at_s {
                Some(r) => AfterHalt::Resumed(r),
                None if landed => AfterHalt::Landed,
                None if self.resume_refused => AfterHalt::NotAtRest,
                None => AfterHalt::NotResumed,
            };
            faults.push(WalkFault::PreviewRanOut { at_s: time(at), then });
        }
        if let Some(f) = self.follower.as_mut() {
            // The follower counts in pattern time; the report in control time.
            f.missed_at = f.missed_at.map(|t| t + self.paused_cycles as f64 * dt);
            stats.walking_stopped_at_s = stats.walking_stopped_at_s.or(f.missed_at);
            stats.steps_completed = f.steps_completed;
            stats.early_touchdowns = f.early_touchdowns;
            stats.late_touchdowns = f.late_touchdowns;
            stats.scuffs = f.scuffs;
            if let Some(t) = f.missed_at {
                faults.push(WalkFault::MissedTouchdown { step: f.steps_completed + 1, at_s: t });
            }
        }
        faults
    }
}

/// The resting reference over the feet in contact: the CoM and ZMP above their centre, at rest.
fn resting(s: &PreviewSample, feet: &FootState) -> PreviewSample {
    let (mut x, mut y, mut n) = (0.0, 0.0, 0.0);
    for f in [shm_types::LEFT, shm_types::RIGHT].into_iter().filter(|&f| feet.contact[f]) {
        x += feet.anchors[f].translation.x;
        y += feet.anchors[f].translation.y;
        n += 1.0;
    }
    let mut r = *s;
    r.com = [x / n, y / n, s.com[2]];
    r.com_velocity = [0.0; 3];
    r.com_acceleration = [0.0; 3];
    r.zmp = [x / n, y / n, s.zmp[2]];
    r.dcm = r.com;
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_faults_read_as_the_summary_prints_them() {
        let ran_out = |then| WalkFault::PreviewRanOut { at_s: 4.0, then }.to_string();
        assert!(ran_out(AfterHalt::Resumed(5.25))
            .ends_with("walking stopped at rest over the support, resumed at t=5.250 s"));
        assert!(ran_out(AfterHalt::Landed).contains("at t=4.000 s in a single support; the swing foot was put down"));
        assert!(ran_out(AfterHalt::NotAtRest).contains("not resumed (the robot was not at rest"));
        assert!(ran_out(AfterHalt::NotResumed).ends_with("at rest over the support (not resumed)"));
        let hw = WalkFault::HardwareFault { at_s: 4.0, walking: true, landed: true }.to_string();
        assert!(hw.starts_with("rt-loop: the HAL reported a hardware fault at t=4.000 s"));
        assert!(hw.contains("walking stopped, the swing foot put down on a foothold, standing (not resumed)"));
        let standing = WalkFault::HardwareFault { at_s: 1.0, walking: false, landed: false }.to_string();
        assert!(standing.ends_with("(its summary names it); standing"), "{standing}");
        assert_eq!(
            WalkFault::MissedTouchdown { step: 3, at_s: 2.5 }.to_string(),
            "rt-loop: touchdown of step 3 missed at t=2.500 s; walking stopped, standing over the support"
        );
    }

    #[test]
    fn a_stand_never_halts_and_asks_for_control_time() {
        let mut walk = WalkSupervisor::new(None, Vec::new());
        let reference =
            Reference { sample: Some(PreviewSample::zeroed()), age_cycles: 0, held: true, start_cycle: Some(0) };
        walk.hardware_fault(7);
        let foot = Foot { pose: Isometry3::identity(), x: [-0.1, 0.1], y: [-0.05, 0.05] };
        walk.halt_if_ran_out(&reference, 10, &[foot, foot], &Vector3::zeros());
        assert!(matches!(walk.state(), WalkState::Standing));
        assert_eq!(walk.request_pattern_cycle(12), (12, false));
        assert!(walk.held_reference().is_none());
        let faults = walk.finish(&mut RunStats::new());
        assert_eq!(faults, vec![WalkFault::HardwareFault { at_s: 7.0 * 0.005, walking: false, landed: false }]);
    }
}
