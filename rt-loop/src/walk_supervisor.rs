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
use shm_types::{PreviewFoothold, PreviewSample, Telemetry, LEFT, RIGHT};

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
    /// was in the air is put down on `landing`'s foothold, and the walk goes on from the double
    /// support that foothold stands in (after the step, or before it when the foot went back).
    Halted {
        /// The resting reference.
        rest: PreviewSample,
        /// Pattern time the walk goes on from [cycles]: the halt's, or with a swing put down,
        /// a cycle of the double support after its step (landing foothold) or before it
        /// (takeoff foothold).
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
    /// The swing foot was put down, the robot rested on both feet and the walk resumed at this
    /// robot time [s].
    LandedResumed(f64),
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
            Self::PreviewRanOut { at_s: t, then: AfterHalt::LandedResumed(r) } => write!(
                f,
                "rt-loop: the walking preview ran out at t={t:.3} s in a single support; the swing foot was put down on a foothold, the robot rested on both feet and resumed at t={r:.3} s"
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

/// What the walk's cycle measures, for [`WalkSupervisor::follow`].
#[derive(Debug, Clone, Copy)]
pub struct FollowInput<'a> {
    /// Pattern time [s].
    pub pattern_t: f64,
    /// Whether the watchdog holds the loop in safe mode.
    pub safe_mode: bool,
    /// Whether the cycle's frame was accepted.
    pub valid: bool,
    /// The measured normal forces of the feet [N].
    pub fz: [f64; 2],
    /// The soles as the observer measures them.
    pub measured: [Isometry3<f64>; 2],
    /// The footholds of the preview in use (a swing's landing may move while it is in the air).
    pub footholds: &'a [PreviewFoothold],
}

/// The walk's state and its history over a run.
pub struct WalkSupervisor {
    state: WalkState,
    follower: Option<FootstepFollower>,
    /// The soles the walk stands on since its last halt, `[LEFT, RIGHT]` (x, y, z, yaw in the
    /// previews' frame), for the plan requests.
    halted_stance: [[f64; 4]; 2],
    /// Whether a halt puts every swing in the air down (a walk on command: its worker goes on
    /// from a stance, and cannot finish a swing held in the air).
    land_every_swing: bool,
    /// Cycles the walk stood halted before it resumed.
    paused_cycles: u64,
    /// Control cycles of the first halt, the first resumption and the first hardware fault.
    halted_at: Option<u64>,
    resumed_at: Option<u64>,
    hardware_fault_at: Option<u64>,
    /// A worker answered while the robot was not at rest (the walk stayed halted then).
    resume_refused: bool,
    /// The walk resumed after a swing had been put down at a halt.
    resumed_after_landing: bool,
    /// This cycle's contacts and foot targets (`None` without a reference or a plan).
    cycle_feet: Option<FootState>,
}

impl WalkSupervisor {
    /// The supervisor of a walk with `follower`, or of a stand (`None`).
    pub fn new(follower: Option<FootstepFollower>) -> Self {
        Self {
            state: if follower.is_some() { WalkState::Walking } else { WalkState::Standing },
            follower,
            halted_stance: [[0.0; 4]; 2],
            land_every_swing: false,
            paused_cycles: 0,
            halted_at: None,
            resumed_at: None,
            hardware_fault_at: None,
            resume_refused: false,
            resumed_after_landing: false,
            cycle_feet: None,
        }
    }

    /// The walk's part of the cycle's telemetry: the follower's contacts, sole targets and the
    /// control model's frame offset.
    pub fn postprocess(&self, t: &mut Telemetry) {
        if let Some(state) = self.cycle_feet.as_ref() {
            for f in [shm_types::LEFT, shm_types::RIGHT] {
                t.foot_support[f] = u32::from(state.contact[f]);
                t.sole_target[f] = state.targets[f].translation.vector.into();
            }
            let o = &state.offset;
            t.frame_offset = [o.translation.x, o.translation.y, o.rotation.euler_angles().2];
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
    /// (a halted walk asks for the pattern time it goes on from, from rest); `None` while a swing
    /// put down at a halt has not yet settled on both feet (the worker re-times a walk once per
    /// halt, from the resting state of the request: that state must be the final one).
    pub fn request_pattern_cycle(&self, cycle: u64) -> Option<(u64, bool)> {
        match self.state {
            WalkState::Halted { landing: Some(l), .. } if !l.settled(self.pattern_t(cycle)) => None,
            WalkState::Halted { pattern_cycle, .. } => Some((pattern_cycle, true)),
            _ => Some((self.pattern_cycle(cycle), false)),
        }
    }

    /// This supervisor with every swing in the air put down at a halt, on its landing foothold
    /// unless it had just lifted (a walk on command). By default a swing whose DCM the support
    /// foot captures is held in the air, and the plan's walk finishes it when it resumes.
    pub fn landing_every_swing(mut self) -> Self {
        self.land_every_swing = true;
        self
    }

    /// Steps whose touchdown the follower confirmed (0 for a stand).
    pub fn steps_completed(&self) -> u32 {
        let walked = self.follower.as_ref().map_or(0, |f| f.steps_completed);
        // A swing put back where it took off counted a touchdown that is no step (retracted
        // when the walk resumes).
        let back =
            matches!(&self.state, WalkState::Halted { landing: Some(l), .. } if l.went_back() && l.has_touched_down());
        walked.saturating_sub(u32::from(back))
    }

    /// The soles the walk stands on since its last halt, `[LEFT, RIGHT]` (x, y, z, yaw in the
    /// previews' frame).
    pub fn halted_stance(&self) -> [[f64; 4]; 2] {
        self.halted_stance
    }

    fn pattern_t(&self, cycle: u64) -> f64 {
        self.pattern_cycle(cycle) as f64 * robot_model::scenario::CONTROL_PERIOD_S
    }

    /// A halted walk resumes when a worker is back (its preview, `reference`, starts after the
    /// halt) and the robot is at rest (`at_rest`: the DCM on the resting reference, no foot
    /// loaded that it does not stand on; a swing put down at the halt settled on both feet),
    /// unless the HAL reported a hardware fault.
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
        let settled = landing.is_none_or(|l| l.settled(self.pattern_t(cycle)));
        if settled && at_rest(self.feet()) && self.hardware_fault_at.is_none() {
            if let (Some(l), Some(f)) = (landing, self.follower.as_mut()) {
                if l.went_back() {
                    // Put back where it took off: the step is still to be made.
                    f.retract_step();
                }
                self.resumed_after_landing = true;
            }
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
    /// `footholds` are those of the preview in use (a swing in the air is put down on its own).
    pub fn halt_if_ran_out(
        &mut self,
        reference: &Reference,
        footholds: &[PreviewFoothold],
        cycle: u64,
        feet: &[Foot; 2],
        dcm: &Vector3<f64>,
    ) {
        if !matches!(self.state, WalkState::Walking) || !(reference.held || self.hardware_fault_at.is_some()) {
            return;
        }
        let Some(f) = self.follower.as_ref() else { return };
        let (Some(state), Some(sample)) = (f.last(), reference.sample.as_ref()) else { return };
        let pattern_cycle = self.pattern_cycle(cycle);
        let pattern_t = self.pattern_t(cycle);
        let landing = f.swing_in_air().and_then(|(foot, step)| {
            let foothold = footholds.iter().find(|f| f.step == step)?;
            let pose = |p: &[f64; 4]| robot_model::stance::flat_pose(Vector3::new(p[0], p[1], p[2]), p[3]);
            let (takeoff, landing, single_support) =
                (pose(&foothold.takeoff), pose(&foothold.landing), foothold.single_support);
            let back = if !HaltLanding::captures(&feet[1 - foot], dcm) {
                false
            } else if sample.phase_remaining > (1.0 - HaltLanding::JUST_LIFTED) * single_support {
                true
            } else if self.land_every_swing {
                false
            } else {
                return None;
            };
            let foothold = if back { takeoff } else { landing };
            // The walk goes on from the double support after the step (the sample's single
            // support ends `phase_remaining` after it, one cycle before the halt), or from the
            // one before it; two cycles inside either.
            let dt = robot_model::scenario::CONTROL_PERIOD_S;
            let remaining = (sample.phase_remaining / dt).round() as u64;
            let elapsed = ((single_support - sample.phase_remaining).max(0.0) / dt).round() as u64;
            let from = if back { pattern_cycle.saturating_sub(elapsed + 3) } else { pattern_cycle + remaining + 1 };
            Some((HaltLanding::new(sample, foot, foothold, pattern_t, back, single_support), from))
        });
        let (landing, pattern_cycle) = match landing {
            Some((l, from)) => (Some(l), from),
            None => (None, pattern_cycle),
        };
        // The stance the walk goes on from: the sample's soles, the swing's put down on its
        // foothold.
        for f in 0..2 {
            let p = sample.sole_position[f];
            self.halted_stance[f] = [p[0], p[1], p[2], sample.sole_yaw[f]];
        }
        if let Some(l) = &landing {
            let t = l.foothold().translation.vector;
            self.halted_stance[l.foot()] = [t.x, t.y, t.z, robot_model::stance::yaw_of(l.foothold())];
        }
        self.state = WalkState::Halted { rest: resting(sample, state), pattern_cycle, since_cycle: cycle, landing };
        self.halted_at.get_or_insert(cycle);
    }

    /// The contacts and foot targets of this cycle from the preview's `sample` (none before the
    /// first preview) and the cycle's measurements ([`FollowInput`]): the follower's, frozen while
    /// the walk rests, in safe mode or on a rejected frame; a halted swing follows its landing. A
    /// missed touchdown stops the walk. The telemetry ([`Self::postprocess`]) shows them.
    pub fn follow(
        &mut self,
        sample: Option<&PreviewSample>,
        input: &FollowInput<'_>,
        stats: &mut RunStats,
    ) -> Option<FootState> {
        self.cycle_feet = sample.and_then(|s| self.follow_sample(s, input, stats));
        self.cycle_feet
    }

    fn follow_sample(
        &mut self,
        sample: &PreviewSample,
        input: &FollowInput<'_>,
        stats: &mut RunStats,
    ) -> Option<FootState> {
        let FollowInput { pattern_t, safe_mode, valid, fz, measured, footholds } = *input;
        let f = self.follower.as_mut()?;
        let landing = match self.state {
            WalkState::Halted { landing, .. } => landing.filter(|_| !safe_mode && valid),
            _ => None,
        };
        if let Some(mut landing) = landing {
            // Halted in the air: the swing lands on its foothold, then the robot moves its weight
            // onto both feet and rests on them.
            let swing = landing.sample(pattern_t);
            let mut foot_state = f.update(pattern_t, &swing, fz, measured);
            if foot_state.is_some_and(|s| s.touched_down.is_some_and(|(foot, _)| foot == landing.foot())) {
                f.set_landed_height(landing.foot(), landing.ground_height());
                foot_state = f.last().copied();
                landing.touched_down(pattern_t);
            }
            if let (Some(state), WalkState::Halted { rest, landing: kept, .. }) = (foot_state.as_ref(), &mut self.state)
            {
                *kept = Some(landing);
                let support = 1 - landing.foot();
                *rest = match landing.transfer(pattern_t) {
                    Some(u) if state.contact[support] => transferring(&swing, state, support, u),
                    _ => resting(&swing, state),
                };
            }
            return foot_state;
        }
        if safe_mode || !matches!(self.state, WalkState::Walking) || !valid {
            return f.last().copied();
        }
        let step_landing = footholds.iter().find(|h| h.step == sample.step).map(|h| h.landing);
        f.track_landing(pattern_t, sample.step, step_landing);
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
                Some(r) if self.resumed_after_landing => AfterHalt::LandedResumed(r),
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

/// The resting reference of a weight transfer from the sole `support` alone onto both feet,
/// `u` of the way (0 to 1): the CoM, DCM and ZMP at rest on the straight line from above that
/// sole to above the centre of the feet in contact, the left-foot ratio the ZMP's place between
/// the two soles (all on `support` at the start, half on each at the end).
fn transferring(s: &PreviewSample, feet: &FootState, support: usize, u: f64) -> PreviewSample {
    let mut r = resting(s, feet);
    let from = feet.anchors[support].translation.vector.xy();
    let to = nalgebra::Vector2::new(r.zmp[0], r.zmp[1]);
    let p = from + (to - from) * u;
    r.com[..2].copy_from_slice(p.as_slice());
    r.zmp[..2].copy_from_slice(p.as_slice());
    r.dcm = r.com;
    if feet.contact == [true, true] {
        let (l, rt) = (feet.anchors[LEFT].translation.vector.xy(), feet.anchors[RIGHT].translation.vector.xy());
        let across = l - rt;
        r.left_foot_ratio = ((p - rt).dot(&across) / across.norm_squared().max(1e-9)).clamp(0.0, 1.0);
    }
    r
}

/// The resting reference over the feet in contact: the CoM and ZMP above their centre, at rest.
fn resting(s: &PreviewSample, feet: &FootState) -> PreviewSample {
    let (mut x, mut y, mut n) = (0.0, 0.0, 0.0);
    for f in [LEFT, RIGHT].into_iter().filter(|&f| feet.contact[f]) {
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
        assert!(ran_out(AfterHalt::LandedResumed(6.5))
            .ends_with("put down on a foothold, the robot rested on both feet and resumed at t=6.500 s"));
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
        let mut walk = WalkSupervisor::new(None);
        let reference =
            Reference { sample: Some(PreviewSample::zeroed()), age_cycles: 0, held: true, start_cycle: Some(0) };
        walk.hardware_fault(7);
        let foot = Foot { pose: Isometry3::identity(), x: [-0.1, 0.1], y: [-0.05, 0.05] };
        walk.halt_if_ran_out(&reference, &[], 10, &[foot, foot], &Vector3::zeros());
        assert!(matches!(walk.state(), WalkState::Standing));
        assert_eq!(walk.request_pattern_cycle(12), Some((12, false)));
        assert!(walk.held_reference().is_none());
        let faults = walk.finish(&mut RunStats::new());
        assert_eq!(faults, vec![WalkFault::HardwareFault { at_s: 7.0 * 0.005, walking: false, landed: false }]);
    }

    const DT: f64 = 0.005;
    /// The 40 kg robot of the follower's tests: its weight [N].
    const WEIGHT: f64 = 40.0 * 9.81;
    const LEFT_SOLE: Vector3<f64> = Vector3::new(0.0, 0.07, 0.0);
    const TAKEOFF: Vector3<f64> = Vector3::new(0.0, -0.07, 0.0);
    const LANDING: Vector3<f64> = Vector3::new(0.2, -0.07, 0.0);

    /// The left single support of step 1 (0.8 s from `start` [s]) at `t`: the right foot's
    /// target at the landing, 5 cm up.
    fn left_support(start: f64, t: f64) -> PreviewSample {
        let mut s = PreviewSample::zeroed();
        s.phase = shm_types::ContactPhase::LeftSupport.raw();
        s.step = 1;
        s.phase_remaining = start + 0.8 - t;
        s.sole_position = [LEFT_SOLE.into(), (LANDING + Vector3::new(0.0, 0.0, 0.05)).into()];
        s.left_foot_ratio = 1.0;
        s
    }

    fn sole(at: Vector3<f64>) -> Foot {
        Foot { pose: Isometry3::translation(at.x, at.y, at.z), x: [-0.1, 0.1], y: [-0.05, 0.05] }
    }

    /// A walk whose right foot lifted off for step 1 at cycle `start` and swung 4 cycles, then
    /// halted there (preview run out) with the DCM at `dcm`; returns it and the halt's cycle.
    fn halted_in_the_air(start: u64, dcm: Vector3<f64>) -> (WalkSupervisor, u64) {
        halted_after(start, 4, dcm, false)
    }

    /// [`halted_in_the_air`] after `swung` cycles of swing, with every swing put down at a halt
    /// when `land_every_swing` (a walk on command).
    fn halted_after(start: u64, swung: u64, dcm: Vector3<f64>, land_every_swing: bool) -> (WalkSupervisor, u64) {
        let follower = FootstepFollower::new(crate::contact_switching::Params::for_mass(40.0));
        let footholds = [PreviewFoothold {
            step: 1,
            reserved: 0,
            takeoff: [TAKEOFF.x, TAKEOFF.y, 0.0, 0.0],
            landing: [LANDING.x, LANDING.y, 0.0, 0.0],
            single_support: 0.8,
        }];
        let mut walk = WalkSupervisor::new(Some(follower));
        if land_every_swing {
            walk = walk.landing_every_swing();
        }
        let t0 = start as f64 * DT;
        let measured =
            [Isometry3::translation(LEFT_SOLE.x, LEFT_SOLE.y, 0.0), Isometry3::translation(TAKEOFF.x, TAKEOFF.y, 0.0)];
        let mut stats = RunStats::new();
        let mut last = PreviewSample::zeroed();
        for cycle in start..start + swung {
            let t = cycle as f64 * DT;
            last = left_support(t0, t);
            let input = FollowInput {
                pattern_t: t,
                safe_mode: false,
                valid: true,
                fz: [WEIGHT, 0.0],
                measured,
                footholds: &[],
            };
            walk.follow(Some(&last), &input, &mut stats);
        }
        let halt = start + swung;
        let reference = Reference { sample: Some(last), age_cycles: 400, held: true, start_cycle: Some(0) };
        walk.halt_if_ran_out(&reference, &footholds, halt, &[sole(LEFT_SOLE), sole(TAKEOFF)], &dcm);
        (walk, halt)
    }

    /// Runs the halted walk from `from` with the swing's foot landing at `at` once `touch` [s]
    /// is reached, up to cycle `to`; returns the resting reference of the last cycle.
    fn land(walk: &mut WalkSupervisor, from: u64, to: u64, touch: f64, at: Vector3<f64>) -> PreviewSample {
        let mut stats = RunStats::new();
        let measured = [Isometry3::translation(LEFT_SOLE.x, LEFT_SOLE.y, 0.0), Isometry3::translation(at.x, at.y, 0.0)];
        for cycle in from..to {
            let t = walk.pattern_cycle(cycle) as f64 * DT;
            let fz = if t >= touch { [WEIGHT / 2.0; 2] } else { [WEIGHT, 0.0] };
            let input = FollowInput { pattern_t: t, safe_mode: false, valid: true, fz, measured, footholds: &[] };
            walk.follow(Some(&PreviewSample::zeroed()), &input, &mut stats);
        }
        walk.held_reference().expect("halted")
    }

    #[test]
    fn mid_swing_over_its_support_a_plans_swing_is_held_in_the_air_and_a_commanded_one_put_down() {
        // 0.25 s into the 0.8 s swing, the DCM over the left sole.
        let over_support = Vector3::new(0.0, 0.07, 0.0);
        let (walk, _) = halted_after(0, 50, over_support, false);
        assert!(matches!(*walk.state(), WalkState::Halted { landing: None, .. }), "held in the air");
        let (walk, _) = halted_after(0, 50, over_support, true);
        let WalkState::Halted { landing: Some(landing), .. } = *walk.state() else { panic!("not put down") };
        assert!(!landing.went_back());
        // The stance the walk on command goes on from: the left sole, the right on its landing.
        let stance = walk.halted_stance();
        assert_eq!(stance[1], [LANDING.x, LANDING.y, 0.0, 0.0]);
        assert_eq!(stance[0], [LEFT_SOLE.x, LEFT_SOLE.y, 0.0, 0.0]);
    }

    #[test]
    fn a_swing_put_down_ahead_moves_the_weight_onto_both_feet_and_the_walk_goes_on_after_its_step() {
        // The DCM ahead of the left sole: the right foot lands on its landing foothold.
        let (mut walk, halt) = halted_in_the_air(0, Vector3::new(0.15, 0.0, 0.0));
        let WalkState::Halted { landing: Some(landing), pattern_cycle, .. } = *walk.state() else {
            panic!("no landing")
        };
        assert!(!landing.went_back());
        // The sample's single support ends 157 cycles after it (one before the halt): the walk
        // goes on two cycles into the double support after the step.
        assert_eq!(pattern_cycle, halt + 157 + 1);
        // No request until the robot rests on both feet (the worker re-times once per halt).
        assert_eq!(walk.request_pattern_cycle(halt + 1), None);
        // Touched down at 0.7 s (confirmed two cycles later): the weight still on the left sole.
        let touch = 0.7;
        let confirmed = (touch / DT).round() as u64 + 2;
        let just_landed = land(&mut walk, halt, confirmed, touch, LANDING);
        assert!((just_landed.zmp[0] - LEFT_SOLE.x).abs() < 1e-9 && (just_landed.zmp[1] - LEFT_SOLE.y).abs() < 1e-9);
        assert!((just_landed.left_foot_ratio - 1.0).abs() < 1e-9, "{}", just_landed.left_foot_ratio);
        assert_eq!(walk.request_pattern_cycle(confirmed), None);
        // Half-way through the transfer: on the line between the soles, the ratio following.
        let half = confirmed + (HaltLanding::TRANSFER_S / 2.0 / DT).round() as u64;
        let mid = land(&mut walk, confirmed, half, touch, LANDING);
        let (centre, across) = ((LEFT_SOLE + LANDING) / 2.0, LEFT_SOLE - LANDING);
        let u = (Vector3::new(mid.zmp[0], mid.zmp[1], 0.0) - LEFT_SOLE).norm() / (centre - LEFT_SOLE).norm();
        assert!(u > 0.3 && u < 0.7, "{u}");
        let ratio = (Vector3::new(mid.zmp[0], mid.zmp[1], 0.0) - LANDING).dot(&across) / across.norm_squared();
        assert!((mid.left_foot_ratio - ratio).abs() < 1e-9 && (mid.left_foot_ratio - (1.0 - u / 2.0)).abs() < 1e-9);
        assert_eq!(mid.com, mid.dcm);
        assert_eq!(mid.com_velocity, [0.0; 3]);
        // Settled: at rest over both soles, half the weight on each; the requests ask for the
        // double support after the step.
        let settled = half + (HaltLanding::TRANSFER_S / DT).round() as u64;
        let rest = land(&mut walk, half, settled, touch, LANDING);
        assert!((rest.zmp[0] - centre.x).abs() < 1e-9 && (rest.zmp[1] - centre.y).abs() < 1e-9);
        assert!((rest.left_foot_ratio - 0.5).abs() < 1e-9);
        assert_eq!(walk.request_pattern_cycle(settled), Some((pattern_cycle, true)));
        // A worker answers: the walk resumes there.
        let answer = Reference { sample: Some(rest), age_cycles: 0, held: false, start_cycle: Some(settled + 2) };
        walk.resume_if_answered(&answer, false, settled + 2, |_| true);
        assert!(matches!(walk.state(), WalkState::Walking));
        assert_eq!(walk.pattern_cycle(settled + 2), pattern_cycle);
        let mut stats = RunStats::new();
        let faults = walk.finish(&mut stats);
        assert_eq!(stats.steps_completed, 1);
        assert!(
            matches!(faults[..], [WalkFault::PreviewRanOut { then: AfterHalt::LandedResumed(_), .. }]),
            "{faults:?}"
        );
    }

    #[test]
    fn a_swing_put_back_where_it_took_off_is_not_a_step_and_the_walk_goes_on_before_it() {
        // The DCM on the left sole and the swing just lifted: the right foot goes back.
        let (mut walk, halt) = halted_in_the_air(200, LEFT_SOLE);
        let WalkState::Halted { landing: Some(landing), pattern_cycle, .. } = *walk.state() else {
            panic!("no landing")
        };
        assert!(landing.went_back());
        // The single support began at cycle 200: two cycles into the double support before it.
        assert_eq!(pattern_cycle, 198);
        let touch = 1.7;
        let settled = (touch / DT).round() as u64 + 2 + (HaltLanding::TRANSFER_S / DT).round() as u64;
        land(&mut walk, halt, settled, touch, TAKEOFF);
        assert_eq!(walk.request_pattern_cycle(settled), Some((198, true)));
        let answer = Reference {
            sample: Some(PreviewSample::zeroed()),
            age_cycles: 0,
            held: false,
            start_cycle: Some(settled + 1),
        };
        walk.resume_if_answered(&answer, false, settled + 1, |_| true);
        assert_eq!(walk.pattern_cycle(settled + 1), 198);
        let mut stats = RunStats::new();
        walk.finish(&mut stats);
        assert_eq!(stats.steps_completed, 0, "the foot put back is not a step");
    }
}
