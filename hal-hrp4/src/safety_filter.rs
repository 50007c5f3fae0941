//! The command safety filter every backend goes through (docs/design.md §7):
//! * non-finite commands (or a wrong joint count) are rejected and the last safe command held;
//! * joint limits are clamped;
//! * the change per period is rate-limited by the joints' velocity limits;
//! * stale commands: a period without a new command holds the last safe posture, and after
//!   `stale_command_cycles` of them the filter reports that it is holding (the HAL names it in
//!   its faults and status). The next command is rate-limited from the held posture, so a
//!   controller that comes back cannot make the robot jump.

use robot_model::Model;

/// Outcome of filtering one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Passed unchanged.
    Passed,
    /// Passed after clamping to position limits or rate limiting.
    Limited,
    /// Refused (non-finite or wrong joint count); the last safe command is held.
    Rejected,
}

/// State of the safety filter: the last safe command.
#[derive(Debug, Clone)]
pub struct SafetyFilter {
    lower: Vec<f64>,
    upper: Vec<f64>,
    max_step: Vec<f64>,
    last: Vec<f64>,
    stale_after: u32,
    periods_without_command: u32,
}

/// Change of the stale-command state after a period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Staleness {
    /// Nothing changed.
    Unchanged,
    /// Commands have been missing for `stale_command_cycles` periods: holding from now on.
    StartedHolding,
    /// A command arrived while holding.
    Resumed,
}

impl SafetyFilter {
    /// A filter for `model`, holding `initial` until the first command and stepping by at most
    /// `velocity limit * period` per command.
    /// `stale_after` periods without a command count as stale.
    pub fn new(model: &Model, initial: &[f64], period: f64, stale_after: u32) -> Self {
        Self {
            lower: model.joints.iter().map(|j| j.lower).collect(),
            upper: model.joints.iter().map(|j| j.upper).collect(),
            max_step: model.joints.iter().map(|j| j.velocity * period).collect(),
            last: initial.to_vec(),
            stale_after: stale_after.max(1),
            periods_without_command: 0,
        }
    }

    /// Counts a period in which no new command arrived: the last safe posture is held.
    pub fn no_command(&mut self) -> Staleness {
        self.periods_without_command = self.periods_without_command.saturating_add(1);
        if self.periods_without_command == self.stale_after {
            Staleness::StartedHolding
        } else {
            Staleness::Unchanged
        }
    }

    /// Declares the commands stale now (the lockstep HAL's wall-clock watchdog, where periods
    /// do not pass without commands): the last safe posture is held.
    pub fn hold(&mut self) {
        self.periods_without_command = self.periods_without_command.max(self.stale_after);
    }

    /// Whether commands are stale and the last safe posture is held.
    pub fn holding(&self) -> bool {
        self.periods_without_command >= self.stale_after
    }

    /// Filters a new `command` (joint positions [rad]); the safe command is then
    /// [`Self::output`]. Returns the verdict and whether it ends a stale period.
    pub fn command(&mut self, command: &[f64]) -> (Verdict, Staleness) {
        let resumed = if self.holding() { Staleness::Resumed } else { Staleness::Unchanged };
        self.periods_without_command = 0;
        (self.apply(command), resumed)
    }

    /// Filters `command` (joint positions [rad]) without touching the stale-command state.
    pub fn apply(&mut self, command: &[f64]) -> Verdict {
        if command.len() != self.last.len() || command.iter().any(|v| !v.is_finite()) {
            return Verdict::Rejected;
        }
        let mut verdict = Verdict::Passed;
        for (i, &target) in command.iter().enumerate() {
            let clamped = target.clamp(self.lower[i], self.upper[i]);
            let step = (clamped - self.last[i]).clamp(-self.max_step[i], self.max_step[i]);
            let safe = self.last[i] + step;
            if safe != target {
                verdict = Verdict::Limited;
            }
            self.last[i] = safe;
        }
        verdict
    }

    /// The last safe command.
    pub fn output(&self) -> &[f64] {
        &self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::RobotConfig;

    fn filter() -> (Model, Vec<f64>, SafetyFilter) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let q0 = config.half_sitting_posture(&model);
        let f = SafetyFilter::new(&model, &q0, 0.005, 4);
        (model, q0, f)
    }

    #[test]
    fn a_non_finite_command_is_rejected_and_the_last_safe_one_held() {
        let (_, q0, mut f) = filter();
        let mut cmd: Vec<f64> = q0.iter().map(|q| q + 0.001).collect();
        let safe = cmd.clone();
        assert_eq!(f.apply(&cmd), Verdict::Passed);
        cmd[3] = f64::NAN;
        assert_eq!(f.apply(&cmd), Verdict::Rejected);
        assert_eq!(f.output(), &safe[..]);
        assert_eq!(f.apply(&cmd[..2]), Verdict::Rejected);
    }

    #[test]
    fn joint_limits_are_clamped_and_steps_rate_limited() {
        let (model, q0, mut f) = filter();
        let j = model.joint("L_KNEE_P").unwrap();
        let mut cmd = q0.clone();
        cmd[j] = 10.0;
        assert_eq!(f.apply(&cmd), Verdict::Limited);
        let step = model.joints[j].velocity * 0.005;
        assert!((f.output()[j] - (q0[j] + step)).abs() < 1e-12);
        for _ in 0..10_000 {
            f.apply(&cmd);
        }
        assert_eq!(f.output()[j], model.joints[j].upper);
    }

    #[test]
    fn stale_commands_hold_the_last_safe_posture_and_a_returning_command_is_rate_limited() {
        let (model, q0, mut f) = filter();
        let j = model.joint("L_KNEE_P").unwrap();
        let step = model.joints[j].velocity * 0.005;
        let mut cmd = q0.clone();
        cmd[j] += 0.5 * step;
        assert_eq!(f.command(&cmd), (Verdict::Passed, Staleness::Unchanged));
        let held = f.output().to_vec();
        for k in 1..=10 {
            let change = f.no_command();
            assert_eq!(change == Staleness::StartedHolding, k == 4, "reported once, at the 4th period");
            assert_eq!(f.holding(), k >= 4);
            assert_eq!(f.output(), &held[..], "the last safe posture is held");
        }
        // The controller comes back with a far-away posture: resumed, and no jump.
        cmd[j] = held[j] + 0.3;
        let (verdict, change) = f.command(&cmd);
        assert_eq!((verdict, change), (Verdict::Limited, Staleness::Resumed));
        assert!((f.output()[j] - (held[j] + step)).abs() < 1e-12);
        assert!(!f.holding());
    }

    #[test]
    fn a_declared_hold_holds_at_once() {
        let (_, q0, mut f) = filter();
        f.hold();
        assert!(f.holding());
        assert_eq!(f.output(), &q0[..]);
        assert_eq!(f.command(&q0).1, Staleness::Resumed);
    }
}
