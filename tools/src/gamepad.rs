//! The gamepad of `stack teleop` (docs/walking.md, "Walking on command"), read with gilrs.
//!
//! * The left stick walks: up and down forward and backward, sideways left and right; the right
//!   stick's horizontal axis turns. Each axis, past a dead zone of [`DEAD_ZONE`] of its travel,
//!   scales linearly to the robot configuration's `[walk_command]` limit of its direction (full
//!   travel is the limit), in steps of [`QUANTUM`] of it, so that a resting thumb does not send a
//!   stream of commands.
//! * South (A, cross) stops (the feet side by side), East (B, circle) steps in place, Start stops
//!   and quits.
//! * Sticks back in their dead zone step in place, as the keyboard's `x`: a stop is the button's.
//!   From a stop, the sticks resting send nothing; deflecting one walks.
//!
//! [`GamepadDriver`] turns the gamepad's state into the teleop's inputs and knows nothing of
//! gilrs, so it is tested without a device; [`Gamepads`] reads the devices. A machine without a
//! gamepad, or where gilrs cannot enumerate input devices, drives with the keyboard alone.

use robot_model::walk_command::WalkCommandConfig;

use crate::teleop::{held, Input};

/// Share of a stick axis' travel around its centre that reads as zero.
pub const DEAD_ZONE: f64 = 0.15;
/// Resolution of a stick's command, as a share of the axis' limit.
pub const QUANTUM: f64 = 0.05;

/// A gamepad control the teleop reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Left stick, horizontal, -1 (left) ..= 1 (right).
    LeftX(f64),
    /// Left stick, vertical, -1 (down) ..= 1 (up).
    LeftY(f64),
    /// Right stick, horizontal, -1 (left) ..= 1 (right).
    RightX(f64),
    /// The stop button (South).
    Stop,
    /// The step-in-place button (East).
    InPlace,
    /// The quit button (Start).
    Quit,
}

/// `a` in `[-1, 1]` past the dead zone, rescaled to `[-1, 1]` and rounded to [`QUANTUM`].
fn shaped(a: f64) -> f64 {
    let a = if a.is_finite() { a.clamp(-1.0, 1.0) } else { 0.0 };
    let past = ((a.abs() - DEAD_ZONE) / (1.0 - DEAD_ZONE)).max(0.0);
    a.signum() * (past / QUANTUM).round() * QUANTUM
}

/// The velocity `[vx, vy, wz]` of the sticks `[left x, left y, right x]` within `limits`.
pub fn stick_velocity(sticks: [f64; 3], limits: &WalkCommandConfig) -> [f64; 3] {
    let [lx, ly, rx] = sticks.map(shaped);
    let vx = if ly >= 0.0 { ly * limits.max_forward } else { ly * limits.max_backward };
    // Stick right is the robot's right: -y, and a right turn: -wz.
    held([vx, -lx * limits.max_lateral, -rx * limits.max_turn], limits)
}

/// The teleop's inputs from a gamepad's controls.
#[derive(Debug, Clone)]
pub struct GamepadDriver {
    sticks: [f64; 3],
    limits: WalkCommandConfig,
}

impl GamepadDriver {
    /// A driver with the sticks at rest, within `limits`.
    pub fn new(limits: &WalkCommandConfig) -> Self {
        Self { sticks: [0.0; 3], limits: *limits }
    }

    /// The input `control` gives while `current` is in force, `None` when it changes nothing.
    pub fn update(&mut self, current: Input, control: Control) -> Option<Input> {
        let (axis, value) = match control {
            Control::LeftX(a) => (0, a),
            Control::LeftY(a) => (1, a),
            Control::RightX(a) => (2, a),
            Control::Stop => return Some(Input::Stop),
            Control::InPlace => return Some(Input::Walk([0.0; 3])),
            Control::Quit => return Some(Input::Quit),
        };
        self.sticks[axis] = value;
        let v = stick_velocity(self.sticks, &self.limits);
        match current {
            Input::Walk(now) if now == v => None,
            Input::Stop | Input::Quit if v == [0.0; 3] => None,
            _ => Some(Input::Walk(v)),
        }
    }
}

/// The gamepads connected (any of them drives), read without blocking.
pub struct Gamepads {
    gilrs: gilrs::Gilrs,
}

impl Gamepads {
    /// Opens the gamepad subsystem; the message says what was found, or why there is none.
    pub fn open() -> (Option<Self>, String) {
        match gilrs::Gilrs::new() {
            Ok(gilrs) => {
                let names: Vec<String> = gilrs.gamepads().map(|(_, g)| g.name().to_string()).collect();
                let found = if names.is_empty() {
                    "no gamepad connected (one connected later drives too)".to_string()
                } else {
                    format!("gamepad: {}", names.join(", "))
                };
                (Some(Self { gilrs }), found)
            }
            Err(e) => (None, format!("no gamepad: {e}")),
        }
    }

    /// The next control moved or pressed since the last call, `None` when there is none.
    pub fn next_control(&mut self) -> Option<Control> {
        use gilrs::{Axis, Button, EventType};
        while let Some(event) = self.gilrs.next_event() {
            let control = match event.event {
                EventType::AxisChanged(Axis::LeftStickX, a, _) => Control::LeftX(f64::from(a)),
                EventType::AxisChanged(Axis::LeftStickY, a, _) => Control::LeftY(f64::from(a)),
                EventType::AxisChanged(Axis::RightStickX, a, _) => Control::RightX(f64::from(a)),
                EventType::ButtonPressed(Button::South, _) => Control::Stop,
                EventType::ButtonPressed(Button::East, _) => Control::InPlace,
                EventType::ButtonPressed(Button::Start, _) => Control::Quit,
                EventType::Connected => {
                    eprintln!("\r\x1b[2Kgamepad connected: {}", self.gilrs.gamepad(event.id).name());
                    continue;
                }
                // A gamepad unplugged mid-walk stops the robot, as its stop button would.
                EventType::Disconnected => Control::Stop,
                _ => continue,
            };
            return Some(control);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> WalkCommandConfig {
        WalkCommandConfig::default()
    }

    #[test]
    fn full_travel_is_the_limit_of_each_direction_and_the_dead_zone_is_zero() {
        let l = limits();
        assert_eq!(stick_velocity([0.0, 1.0, 0.0], &l), [l.max_forward, 0.0, 0.0]);
        assert_eq!(stick_velocity([0.0, -1.0, 0.0], &l), [-l.max_backward, 0.0, 0.0]);
        // Stick left: the robot's left (+y); stick right on the right stick: a right turn.
        assert_eq!(stick_velocity([-1.0, 0.0, 0.0], &l), [0.0, l.max_lateral, 0.0]);
        assert_eq!(stick_velocity([0.0, 0.0, 1.0], &l), [0.0, 0.0, -l.max_turn]);
        assert_eq!(stick_velocity([0.14, -0.14, 0.1], &l), [0.0; 3]);
        // Half-way past the dead zone is half the limit; out of range and NaN read as the limit
        // and as zero.
        let half = DEAD_ZONE + 0.5 * (1.0 - DEAD_ZONE);
        assert_eq!(stick_velocity([0.0, half, 0.0], &l), [0.5 * l.max_forward, 0.0, 0.0]);
        assert_eq!(stick_velocity([f64::NAN, 3.0, 0.0], &l), [l.max_forward, 0.0, 0.0]);
    }

    #[test]
    fn a_thumb_moving_within_a_quantum_sends_nothing_new() {
        let l = limits();
        let mut driver = GamepadDriver::new(&l);
        let first = driver.update(Input::Stop, Control::LeftY(0.6)).expect("walks");
        let Input::Walk(v) = first else { panic!("{first:?}") };
        assert!(v[0] > 0.0 && v[1] == 0.0 && v[2] == 0.0, "{v:?}");
        // A tremor of 1 % of the travel rounds to the same command.
        assert_eq!(driver.update(first, Control::LeftY(0.61)), None);
        assert_eq!(driver.update(first, Control::LeftX(0.01)), None);
        // Turning while walking adds to it.
        let turned = driver.update(first, Control::RightX(-1.0)).expect("turns");
        assert_eq!(turned, Input::Walk([v[0], 0.0, l.max_turn]));
    }

    #[test]
    fn sticks_at_rest_step_in_place_and_only_the_button_stops() {
        let l = limits();
        let mut driver = GamepadDriver::new(&l);
        let walking = driver.update(Input::Stop, Control::LeftY(1.0)).unwrap();
        assert_eq!(driver.update(walking, Control::LeftY(0.0)), Some(Input::Walk([0.0; 3])));
        assert_eq!(driver.update(Input::Walk([0.0; 3]), Control::Stop), Some(Input::Stop));
        // Stopped, sticks resting send nothing; moving one walks again.
        assert_eq!(driver.update(Input::Stop, Control::LeftX(0.05)), None);
        assert_eq!(driver.update(Input::Stop, Control::LeftX(1.0)), Some(Input::Walk([0.0, -l.max_lateral, 0.0])));
        assert_eq!(driver.update(Input::Stop, Control::InPlace), Some(Input::Walk([0.0; 3])));
        assert_eq!(driver.update(Input::Stop, Control::Quit), Some(Input::Quit));
    }
}
