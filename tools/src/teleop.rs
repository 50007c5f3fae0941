//! `stack teleop`: drives a walk on command (a scenario with `live_commands = true`, started by
//! `stack run` in the same domain) from the terminal, over the stack's walk-command service
//! (docs/walking.md, "Walking on command").
//!
//! * On a terminal: the keys change the velocity by a step (`w`/`s` forward and back, `a`/`d`
//!   left and right, `q`/`e` turn left and right), `x` steps in place (zero velocity), space
//!   stops (the feet side by side), Esc or Ctrl-C stops and quits.
//! * On a terminal, a gamepad drives too, when one is connected ([`crate::gamepad`]: the left
//!   stick walks, the right stick turns, South stops, East steps in place, Start quits).
//! * Otherwise (a pipe, a script): one command per line, `VX VY WZ` [m/s, m/s, rad/s] or `stop`;
//!   end of input quits.
//!
//! Each change is published once, with the next sequence number; the service keeps the newest
//! for a worker that starts later. The service has a single publisher: a second `stack teleop`
//! on a domain is refused. Velocities are held to the robot configuration's `[walk_command]`
//! limits axis by axis, and what is sent (and shown) is scaled into their ellipsoid, as the worker
//! walks it.

use std::fmt;
use std::io::{BufRead, Read, Write};

use robot_model::walk_command::WalkCommandConfig;
use shm_types::services::{self, Domain, PortError, ServiceError};
use shm_types::{Header, WalkCommandMessage};

use crate::gamepad::{GamepadDriver, Gamepads};

/// Velocity change of one key press: forward, sideways [m/s], turning [rad/s].
pub const KEY_STEP: [f64; 3] = [0.05, 0.025, 0.05];

/// What the operator asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    /// Walk at this velocity `[vx, vy, wz]`.
    Walk([f64; 3]),
    /// Stop: the feet side by side.
    Stop,
    /// Stop and quit.
    Quit,
}

/// The command a key gives from the current one (`None` for a key that does nothing).
pub fn key(current: Input, key: u8, limits: &WalkCommandConfig) -> Option<Input> {
    let v = match current {
        Input::Walk(v) => v,
        _ => [0.0; 3],
    };
    let change = |axis: usize, sign: f64| {
        let mut v = v;
        v[axis] += sign * KEY_STEP[axis];
        Input::Walk(held(v, limits))
    };
    Some(match key {
        b'w' => change(0, 1.0),
        b's' => change(0, -1.0),
        b'a' => change(1, 1.0),
        b'd' => change(1, -1.0),
        b'q' => change(2, 1.0),
        b'e' => change(2, -1.0),
        b'x' => Input::Walk([0.0; 3]),
        b' ' => Input::Stop,
        0x1b | 0x03 => Input::Quit,
        _ => return None,
    })
}

/// `v` held to `limits` axis by axis (rounded to 1e-3 against the keys' sums).
pub fn held(v: [f64; 3], limits: &WalkCommandConfig) -> [f64; 3] {
    let round = |x: f64| (x * 1000.0).round() / 1000.0;
    [
        round(v[0].clamp(-limits.max_backward, limits.max_forward)),
        round(v[1].clamp(-limits.max_lateral, limits.max_lateral)),
        round(v[2].clamp(-limits.max_turn, limits.max_turn)),
    ]
}

/// A line of input: `VX VY WZ`, `stop` or `quit`; empty lines and `#` comments give `None`.
pub fn line(text: &str, limits: &WalkCommandConfig) -> Result<Option<Input>, String> {
    let text = text.split('#').next().unwrap_or("").trim();
    match text {
        "" => Ok(None),
        "stop" => Ok(Some(Input::Stop)),
        "quit" => Ok(Some(Input::Quit)),
        _ => {
            let numbers: Vec<f64> = text
                .split_whitespace()
                .map(|w| w.parse::<f64>().map_err(|_| format!("{w:?} is not a number")))
                .collect::<Result<_, _>>()?;
            match numbers[..] {
                [vx, vy, wz] if numbers.iter().all(|v| v.is_finite()) => {
                    Ok(Some(Input::Walk(held([vx, vy, wz], limits))))
                }
                _ => Err(format!("{text:?}: give `VX VY WZ` (m/s, m/s, rad/s), `stop` or `quit`")),
            }
        }
    }
}

/// Why teleop stopped short.
#[derive(Debug)]
pub enum TeleopError {
    /// The domain or the service could not be opened.
    Service(ServiceError),
    /// The publisher could not be created (another `stack teleop` holds the service).
    Port(PortError),
    /// The terminal could not be read or set up.
    Terminal(std::io::Error),
}

impl fmt::Display for TeleopError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Service(e) => write!(f, "{e}"),
            Self::Port(e) => write!(f, "{e} (is another `stack teleop` driving this domain?)"),
            Self::Terminal(e) => write!(f, "terminal: {e}"),
        }
    }
}

impl std::error::Error for TeleopError {}

/// What a teleop session sent.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TeleopReport {
    /// Commands published.
    pub sent: u64,
    /// Input lines refused (bad numbers).
    pub refused: u64,
}

/// The terminal in character mode (no line editing, no echo) until dropped.
struct RawTerminal(libc::termios);

impl RawTerminal {
    fn new() -> std::io::Result<Self> {
        // SAFETY: tcgetattr and tcsetattr on stdin, with a termios the first one filled in.
        unsafe {
            let mut saved: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(0, &mut saved) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            let mut raw = saved;
            raw.c_lflag &= !(libc::ICANON | libc::ECHO);
            // A read returns after a key or 0.1 s, so that a termination request is seen.
            raw.c_cc[libc::VMIN] = 0;
            raw.c_cc[libc::VTIME] = 1;
            if libc::tcsetattr(0, libc::TCSANOW, &raw) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(Self(saved))
        }
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        // SAFETY: restores the attributes read in `new`.
        unsafe {
            libc::tcsetattr(0, libc::TCSANOW, &self.0);
        }
    }
}

fn describe(input: Input) -> String {
    match input {
        Input::Walk([vx, vy, wz]) => format!("vx {vx:+.3} m/s  vy {vy:+.3} m/s  wz {wz:+.3} rad/s"),
        Input::Stop => "stop".to_string(),
        Input::Quit => "stop, quit".to_string(),
    }
}

/// Drives the walk of domain `domain` until quit, the end of input or a termination signal,
/// with `limits`; from the keys when stdin is a terminal, else from lines.
///
/// Leaves nothing in shared memory: with no node of the domain left (no stack running), the
/// domain's management segment iceoryx2 created with teleop's node is removed too.
pub fn run(domain: &str, limits: &WalkCommandConfig) -> Result<TeleopReport, TeleopError> {
    rt_support::signals::install_termination_handler();
    let domain = Domain::new(domain).map_err(TeleopError::Service)?;
    let report = session(&domain, limits);
    // The node is gone with the session.
    domain.release();
    report
}

/// [`run`]'s session on `domain`, its node and publisher dropped at its end.
fn session(domain: &Domain, limits: &WalkCommandConfig) -> Result<TeleopReport, TeleopError> {
    let node = domain.node(services::TELEOP_NODE).map_err(TeleopError::Service)?;
    let service = services::walk_commands(&node).map_err(TeleopError::Service)?;
    let publisher = service.publisher_builder().create().map_err(|e| TeleopError::Port(e.into()))?;
    let mut report = TeleopReport::default();
    // SAFETY: isatty on stdin.
    let terminal = unsafe { libc::isatty(0) } == 1;
    let publish = |input: Input, report: &mut TeleopReport| {
        let mut message = WalkCommandMessage::zeroed();
        message.header = Header::new();
        message.header.seq = report.sent + 1;
        message.header.publish_mono_ns = rt_support::clock::monotonic_ns();
        // What the worker walks: the command scaled into the limits' ellipsoid.
        let input = match input {
            Input::Walk(v) => Input::Walk(limits.bounded(v)),
            other => other,
        };
        match input {
            Input::Walk(v) => message.velocity = v,
            Input::Stop | Input::Quit => message.header.flags = WalkCommandMessage::FLAG_STOP,
        }
        if services::publish_in_place(&publisher, |m: &mut WalkCommandMessage| *m = message) {
            report.sent += 1;
        }
        if terminal {
            eprint!("\r\x1b[2K{}", describe(input));
            let _ = std::io::stderr().flush();
        } else {
            eprintln!("stack teleop: sent {}", describe(input));
        }
    };
    if terminal {
        eprintln!("w/s forward-back, a/d left-right, q/e turn, x in place, space stop, Esc quit");
        let (mut gamepads, found) = Gamepads::open();
        eprintln!("{found}");
        let mut driver = GamepadDriver::new(limits);
        let _raw = RawTerminal::new().map_err(TeleopError::Terminal)?;
        let mut current = Input::Stop;
        let mut byte = [0u8; 1];
        let mut stdin = std::io::stdin();
        'session: loop {
            if rt_support::signals::termination_requested() {
                publish(Input::Quit, &mut report);
                break;
            }
            // A key, or 0.1 s without one (the terminal's VTIME), then the gamepad's controls
            // since: what they come to is sent once.
            let pressed = match stdin.read(&mut byte) {
                Ok(1) => key(current, byte[0], limits),
                Ok(_) => None,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => None,
                Err(e) => return Err(TeleopError::Terminal(e)),
            };
            if let Some(input) = pressed {
                publish(input, &mut report);
                if input == Input::Quit {
                    break;
                }
                current = input;
            }
            let mut pad = None;
            while let Some(control) = gamepads.as_mut().and_then(Gamepads::next_control) {
                if let Some(input) = driver.update(pad.unwrap_or(current), control) {
                    if input == Input::Quit {
                        publish(input, &mut report);
                        break 'session;
                    }
                    pad = Some(input);
                }
            }
            if let Some(input) = pad.filter(|&input| input != current) {
                publish(input, &mut report);
                current = input;
            }
        }
    } else {
        for text in std::io::stdin().lock().lines() {
            if rt_support::signals::termination_requested() {
                break;
            }
            let text = text.map_err(TeleopError::Terminal)?;
            match line(&text, limits) {
                Ok(Some(Input::Quit)) => break,
                Ok(Some(input)) => publish(input, &mut report),
                Ok(None) => {}
                Err(e) => {
                    report.refused += 1;
                    eprintln!("\nstack teleop: {e}");
                }
            }
        }
    }
    if terminal {
        eprintln!();
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_step_the_velocity_within_the_limits() {
        let limits = WalkCommandConfig::default();
        let mut input = Input::Stop;
        for _ in 0..10 {
            input = key(input, b'w', &limits).unwrap();
        }
        assert_eq!(input, Input::Walk([0.3, 0.0, 0.0]), "held at max_forward");
        input = key(input, b'q', &limits).unwrap();
        input = key(input, b'd', &limits).unwrap();
        assert_eq!(input, Input::Walk([0.3, -0.025, 0.05]));
        assert_eq!(key(input, b'x', &limits), Some(Input::Walk([0.0; 3])));
        assert_eq!(key(input, b' ', &limits), Some(Input::Stop));
        assert_eq!(key(input, 0x1b, &limits), Some(Input::Quit));
        assert_eq!(key(input, b'z', &limits), None);
        // From a stop, a key walks from rest.
        assert_eq!(key(Input::Stop, b's', &limits), Some(Input::Walk([-0.05, 0.0, 0.0])));
    }

    #[test]
    fn lines_are_velocities_stops_or_quits_and_bad_ones_are_refused() {
        let limits = WalkCommandConfig::default();
        assert_eq!(line("0.2 0 -0.1", &limits), Ok(Some(Input::Walk([0.2, 0.0, -0.1]))));
        assert_eq!(line("  1.0 0.5 9 # too fast", &limits), Ok(Some(Input::Walk([0.3, 0.05, 0.3]))));
        assert_eq!(line("stop", &limits), Ok(Some(Input::Stop)));
        assert_eq!(line("quit", &limits), Ok(Some(Input::Quit)));
        assert_eq!(line("# a comment", &limits), Ok(None));
        assert!(line("0.2 0", &limits).is_err());
        assert!(line("fast 0 0", &limits).is_err());
        assert!(line("nan 0 0", &limits).is_err());
    }
}
