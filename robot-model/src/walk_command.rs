//! Walking on command (docs/walking.md, "Walking on command"): the velocity commands a scenario
//! scripts (`[[command]]`) and the limits the robot configuration puts on them
//! (`[walk_command]`).
//!
//! A command is a velocity of the walk in the frame of the robot's stance: forward `vx`,
//! leftward `vy` [m/s] and turning `wz` (counter-clockwise) [rad/s], or a stop. The worker turns
//! the command in force into footsteps a few steps ahead; a zero velocity steps in place, a stop
//! brings the feet side by side and ends the walk.

use serde::Deserialize;

use crate::config::{check_range, ConfigError};

/// One `[[command]]` of a scenario: from robot time `t` on, walk at this velocity, or stop.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkCommand {
    /// Robot time from which the command holds [s].
    pub t: f64,
    /// Forward velocity [m/s].
    #[serde(default)]
    pub vx: f64,
    /// Leftward velocity [m/s].
    #[serde(default)]
    pub vy: f64,
    /// Turning velocity, counter-clockwise seen from above [rad/s].
    #[serde(default)]
    pub wz: f64,
    /// Stop: the feet side by side, then stand (the velocities must be zero).
    #[serde(default)]
    pub stop: bool,
}

impl WalkCommand {
    /// The velocity `[vx, vy, wz]`.
    pub fn velocity(&self) -> [f64; 3] {
        [self.vx, self.vy, self.wz]
    }
}

/// `[walk_command]` of the robot configuration: how fast a commanded walk may go and change
/// speed, and how far ahead its footsteps are planned.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkCommandConfig {
    /// Largest forward velocity [m/s] (0.01..=1).
    pub max_forward: f64,
    /// Largest backward velocity [m/s] (0..=0.5).
    pub max_backward: f64,
    /// Largest sideways velocity, either side [m/s] (0..=0.5). 0.05 m/s by default: a step of
    /// the leading foot 0.1 m out, as the shipped lateral plan; at 0.1 m/s (0.2 m out) the
    /// robot walked sideways alone, but fell in 60 s drives mixing it with forward steps
    /// (docs/walking.md).
    pub max_lateral: f64,
    /// Largest turning velocity, either way [rad/s] (0..=1.5).
    pub max_turn: f64,
    /// Largest change of the walk's velocity per second: forward, sideways [m/s^2] and turning
    /// [rad/s^2] (each 0.01..=5). Applied step by step: a step's velocity differs from the
    /// previous step's by at most this times the step's duration.
    pub max_acceleration: [f64; 3],
    /// Footsteps planned past the one in progress (2..=10): the horizon of the walking pattern
    /// (1.6 s for the LMPC) must see the next footholds.
    pub steps_ahead: u32,
    /// Share of the ankles' reach (the ZMP's room in the support sole, from its reference
    /// towards the error) a walk on command counts on to bring a DCM error back before it moves
    /// the next footstep instead (0..=1; docs/walking.md, "Stepping to recover"). 0 moves the
    /// footstep at the smallest error, 1 only once the ankles alone cannot catch it.
    pub ankle_share: f64,
    /// DCM error left to the ankles, forward and sideways [m] (each 0..=0.2): only an error
    /// beyond it moves a footstep. Sideways 1.5 cm: undisturbed (lockstep, noisy sensors, one
    /// cycle of latency, 0.2 m/s) the error stays within 0.6 cm. Forward 0.1 m: the error swings
    /// by up to 4 cm at the step frequency and back (it does not diverge), and with a 4 cm band
    /// forward moves made forward pushes worse (10.2 N s survived in mid-swing against 13.3 N s
    /// without moving), so a forward push is the ankles' and the next step's, up to about 13 N s.
    pub dcm_error_band: [f64; 2],
    /// How much sooner and how much later than planned a swing may land to catch a DCM error
    /// [s] (each 0..=0.4; `[0, 0]`: the timing is never adapted). The touchdown moves to when
    /// the DCM, pushed ahead on its way to the landing (or held back), reaches where the plan has
    /// it at touchdown; the landing moves for what is left (docs/walking.md, "Stepping to
    /// recover").
    pub step_retime: [f64; 2],
}

impl Default for WalkCommandConfig {
    fn default() -> Self {
        Self {
            max_forward: 0.3,
            max_backward: 0.15,
            max_lateral: 0.05,
            max_turn: 0.3,
            max_acceleration: [0.3, 0.2, 0.6],
            steps_ahead: 3,
            ankle_share: 0.5,
            dcm_error_band: [0.1, 0.015],
            step_retime: [0.2, 0.0],
        }
    }
}

impl WalkCommandConfig {
    /// Checks the ranges; `file` names the configuration in errors.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        check_range(file, "walk_command.max_forward", self.max_forward, 0.01, 1.0, "m/s")?;
        check_range(file, "walk_command.max_backward", self.max_backward, 0.0, 0.5, "m/s")?;
        check_range(file, "walk_command.max_lateral", self.max_lateral, 0.0, 0.5, "m/s")?;
        check_range(file, "walk_command.max_turn", self.max_turn, 0.0, 1.5, "rad/s")?;
        for (k, a) in self.max_acceleration.iter().enumerate() {
            check_range(file, &format!("walk_command.max_acceleration[{k}]"), *a, 0.01, 5.0, "")?;
        }
        check_range(file, "walk_command.steps_ahead", f64::from(self.steps_ahead), 2.0, 10.0, "steps")?;
        check_range(file, "walk_command.ankle_share", self.ankle_share, 0.0, 1.0, "")?;
        for (k, b) in self.dcm_error_band.iter().enumerate() {
            check_range(file, &format!("walk_command.dcm_error_band[{k}]"), *b, 0.0, 0.2, "m")?;
        }
        for (k, r) in self.step_retime.iter().enumerate() {
            check_range(file, &format!("walk_command.step_retime[{k}]"), *r, 0.0, 0.4, "s")?;
        }
        Ok(())
    }

    /// `v` `[vx, vy, wz]` scaled into the ellipsoid of the limits (whose semi-axes are the
    /// limits: forward or backward, sideways, turning): at most one axis at its limit at a time. A
    /// step forward at the limit and sideways at the limit at once (0.3 m forward and 0.2 m out in
    /// one step of the leading foot) was out of the leg's reach: the foot stayed above the ground
    /// and the robot fell (the 60 s drive, after a turn).
    pub fn bounded(&self, v: [f64; 3]) -> [f64; 3] {
        let axis = |x: f64, lo: f64, hi: f64| if x >= 0.0 { x / hi.max(1e-9) } else { -x / lo.max(1e-9) };
        let n = axis(v[0], self.max_backward, self.max_forward)
            .hypot(axis(v[1], self.max_lateral, self.max_lateral))
            .hypot(axis(v[2], self.max_turn, self.max_turn));
        let k = if n > 1.0 { 1.0 / n } else { 1.0 };
        v.map(|x| x * k)
    }

    /// Checks a scenario's commands against these limits: times increasing within `duration`,
    /// velocities within the limits, a stop without a velocity. `file` names the scenario.
    pub fn check_commands(&self, file: &str, commands: &[WalkCommand], duration: f64) -> Result<(), ConfigError> {
        let mut last = f64::NEG_INFINITY;
        for (k, c) in commands.iter().enumerate() {
            let key = |name: &str| format!("command[{k}].{name}");
            check_range(file, &key("t"), c.t, 0.0, duration, "s (within the duration)")?;
            if c.t <= last {
                return Err(ConfigError::new(file, key("t"), format!("{}: the commands' times must increase", c.t)));
            }
            last = c.t;
            let unit = "m/s (the robot configuration's [walk_command] limits)";
            check_range(file, &key("vx"), c.vx, -self.max_backward, self.max_forward, unit)?;
            check_range(file, &key("vy"), c.vy, -self.max_lateral, self.max_lateral, unit)?;
            let unit = "rad/s (the robot configuration's [walk_command] limits)";
            check_range(file, &key("wz"), c.wz, -self.max_turn, self.max_turn, unit)?;
            if c.stop && c.velocity() != [0.0; 3] {
                return Err(ConfigError::new(file, key("stop"), "a stop has no velocity: leave vx, vy and wz out"));
            }
        }
        Ok(())
    }
}

/// The command in force at robot time `t` [s]: the last one whose `t` has come, `None` before
/// the first (the robot stands).
pub fn command_at(commands: &[WalkCommand], t: f64) -> Option<(usize, &WalkCommand)> {
    let k = commands.partition_point(|c| c.t <= t + 1e-9);
    k.checked_sub(1).map(|k| (k, &commands[k]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(t: f64, vx: f64) -> WalkCommand {
        WalkCommand { t, vx, vy: 0.0, wz: 0.0, stop: false }
    }

    #[test]
    fn the_command_in_force_is_the_last_one_started() {
        let commands = [command(1.0, 0.1), command(3.0, 0.2)];
        assert!(command_at(&commands, 0.5).is_none());
        assert_eq!(command_at(&commands, 1.0).map(|(k, _)| k), Some(0));
        assert_eq!(command_at(&commands, 2.99).map(|(k, _)| k), Some(0));
        assert_eq!(command_at(&commands, 3.5).map(|(k, c)| (k, c.vx)), Some((1, 0.2)));
    }

    #[test]
    fn commands_out_of_the_limits_or_out_of_order_are_refused_with_their_key() {
        let limits = WalkCommandConfig::default();
        let err = limits.check_commands("s.toml", &[command(1.0, 0.5)], 10.0).unwrap_err();
        assert_eq!(err.key, "command[0].vx");
        let err = limits.check_commands("s.toml", &[command(2.0, 0.1), command(1.0, 0.1)], 10.0).unwrap_err();
        assert_eq!(err.key, "command[1].t");
        let err = limits.check_commands("s.toml", &[command(11.0, 0.1)], 10.0).unwrap_err();
        assert_eq!(err.key, "command[0].t");
        let stop = WalkCommand { stop: true, ..command(2.0, 0.1) };
        let err = limits.check_commands("s.toml", &[stop], 10.0).unwrap_err();
        assert_eq!(err.key, "command[0].stop");
        let fine = [command(1.0, 0.3), WalkCommand { stop: true, ..command(2.0, 0.0) }];
        assert!(limits.check_commands("s.toml", &fine, 10.0).is_ok());
    }

    #[test]
    fn commands_are_scaled_into_the_ellipsoid_of_the_limits() {
        let c = WalkCommandConfig::default();
        assert_eq!(c.bounded([0.3, 0.0, 0.0]), [0.3, 0.0, 0.0]);
        assert_eq!(c.bounded([-0.15, 0.0, 0.0]), [-0.15, 0.0, 0.0]);
        let v = c.bounded([0.3, -0.05, 0.0]);
        let r = 0.5f64.sqrt();
        assert!((v[0] - 0.3 * r).abs() < 1e-12 && (v[1] + 0.05 * r).abs() < 1e-12, "{v:?}");
        let v = c.bounded([1.0, 1.0, 1.0]);
        let n = (v[0] / 0.3).hypot(v[1] / 0.05).hypot(v[2] / 0.3);
        assert!((n - 1.0).abs() < 1e-12 && v[0] == v[1] && v[1] == v[2], "{v:?}");
        assert_eq!(c.bounded([0.1, 0.02, 0.1]), [0.1, 0.02, 0.1]);
    }

    #[test]
    fn step_adjustment_settings_out_of_range_are_refused_with_their_key() {
        let bad = WalkCommandConfig { ankle_share: 1.5, ..WalkCommandConfig::default() };
        let e = bad.validate("robot.toml").unwrap_err().to_string();
        assert!(e.contains("walk_command.ankle_share") && e.contains("robot.toml"), "{e}");
        let bad = WalkCommandConfig { dcm_error_band: [0.1, -0.01], ..WalkCommandConfig::default() };
        let e = bad.validate("robot.toml").unwrap_err().to_string();
        assert!(e.contains("walk_command.dcm_error_band[1]"), "{e}");
        let bad = WalkCommandConfig { step_retime: [0.2, 0.5], ..WalkCommandConfig::default() };
        let e = bad.validate("robot.toml").unwrap_err().to_string();
        assert!(e.contains("walk_command.step_retime[1]") && e.contains("0.4"), "{e}");
        assert!(WalkCommandConfig::default().validate("robot.toml").is_ok());
    }
}
