//! A mock of the robot vendor's I/O library: the hrpsys `iob` C ABI over a simple plant, so that
//! the HAL's `iob` backend is tested through exactly the code path the robot uses (the library
//! is loaded at run time from a path, its symbols looked up by name, its clock drives the loop).
//!
//! The plant: ideal position servos (a joint moves to its command within one period once its
//! servo is on, and stays where it is otherwise), both feet loaded with half of a 39 kg robot's
//! weight, the waist upright and still. Every reading carries a small deterministic noise, as
//! real F/T sensors and gyros do (a frozen stream is a fault the rt-loop detects).
//!
//! Set-up through the environment (read at `open_iob`):
//! * `HRP4_IOB_MOCK_JOINTS`: number of joints (default 30);
//! * `HRP4_IOB_MOCK_INITIAL`: comma-separated initial angles [rad] by iob id (default 0);
//! * `HRP4_IOB_MOCK_NO_ATTITUDE`: when set, `read_attitude_sensor` returns FALSE ("not
//!   supported"), as hrpsys's reference library does;
//! * `HRP4_IOB_MOCK_TRACE`: a JSON file written at `close_iob` with the calls in order
//!   (repeats collapsed), the power/servo state, the last command and the largest command step,
//!   and the gains written;
//! * `HRP4_IOB_MOCK_CONVENTIONS=reference`: the conventions of hrpsys's own reference library
//!   (`lib/io/iob.cpp` of hrpsys-base) instead of the header's comments: every joint id checked
//!   (`JID_ALL` refused with `E_ID`), `wait_for_iob_signal` returning 0, 5 substeps (the frame
//!   counter wrapping at 5), no attitude sensor, and sensor offsets (force/torque a few newtons,
//!   gyro and accelerometer 0.01 as the reference's);
//! * `HRP4_IOB_MOCK_ALARM=T:ID:CODE`: from `T` seconds of the mock's clock, joint `ID` reads the
//!   servo alarm `CODE` (e.g. `16`, over heat);
//! * `HRP4_IOB_MOCK_GYRO_MOTION=A`: a 1 Hz sway of `A` rad/s on the gyro's x axis (a robot that
//!   moves during a calibration);
//! * `HRP4_IOB_MOCK_SUSPENDED`: the feet carry no load (the robot hanging);
//! * `HRP4_IOB_MOCK_SERVO_ON`: the servos are on at `open_iob` (another controller's);
//! * `HRP4_IOB_MOCK_CLOSE_FAILS`: `close_iob` closes but returns FALSE (a library that cannot
//!   release the robot at the end of a run).
//!
//! Return values follow iob.h: `TRUE` (1), `FALSE` (0), `E_ID` (-1) for a bad id.

#![allow(clippy::missing_safety_doc)]

use std::ffi::{c_int, c_long, c_ulonglong};
#[allow(clippy::disallowed_types)]
use std::sync::Mutex;
use std::time::{Duration, Instant};

const TRUE: c_int = 1;
const FALSE: c_int = 0;
const E_ID: c_int = -1;
const JID_ALL: c_int = -1;
const FORCE_SENSORS: c_int = 2;
/// Mass of the mocked robot [kg].
const MASS: f64 = 39.0;
/// Substeps of the reference library.
const REFERENCE_SUBSTEPS: u64 = 5;
/// Force/torque offsets of the reference mode `[left, right]` [N, N m].
const REFERENCE_FT_OFFSET: [[f64; 6]; 2] = [[2.0, -1.5, 3.0, 0.05, -0.04, 0.02], [-2.5, 1.0, 4.0, -0.03, 0.06, 0.01]];
/// Gyro and accelerometer offsets of the reference mode (the reference library's "initial offset").
const REFERENCE_IMU_OFFSET: f64 = 0.01;

#[derive(Debug, Default)]
struct Plant {
    open: bool,
    locked: bool,
    power: bool,
    servo: Vec<bool>,
    actual: Vec<f64>,
    command: Vec<f64>,
    commands_written: u64,
    max_command_step: f64,
    period_ns: c_long,
    frame: u64,
    next_signal: Option<Instant>,
    noise_state: u64,
    calls: Vec<(String, u64)>,
    trace: Option<String>,
    /// The reference library's conventions.
    reference: bool,
    /// Signals waited (each a substep in reference mode).
    signals: u64,
    alarm: Option<(f64, usize, c_int)>,
    gyro_motion: f64,
    suspended: bool,
    /// `close_iob` returns FALSE (after closing).
    close_fails: bool,
    pgain: Vec<f64>,
    dgain: Vec<f64>,
    pgain_writes: u64,
    /// Whether each joint's P gain only rose after its servo came on (a ramp from zero).
    pgain_ramped: Vec<bool>,
    /// P gain of each joint when its servo came on.
    pgain_at_servo_on: Vec<f64>,
}

impl Plant {
    fn call(&mut self, name: &str) {
        match self.calls.last_mut() {
            Some((last, n)) if last == name => *n += 1,
            _ => self.calls.push((name.to_string(), 1)),
        }
    }

    /// Deterministic noise in [-1, 1).
    fn noise(&mut self) -> f64 {
        self.noise_state =
            self.noise_state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((self.noise_state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn joints(&self) -> usize {
        self.actual.len()
    }

    /// The mock's clock [s]: control periods of 5 ms elapsed.
    fn time_s(&self) -> f64 {
        self.frame as f64 * 0.005
    }
}

// The mock stands in for the vendor's library, called from the HAL's thread only: an uncontended
// lock keeps the C entry points sound without `static mut`.
#[allow(clippy::disallowed_types)]
static PLANT: Mutex<Option<Plant>> = Mutex::new(None);

fn with_plant<R>(name: &str, f: impl FnOnce(&mut Plant) -> R, closed: R) -> R {
    let mut guard = PLANT.lock().unwrap_or_else(|e| e.into_inner());
    match guard.as_mut() {
        Some(p) if p.open => {
            if !name.is_empty() {
                p.call(name);
            }
            f(p)
        }
        _ => closed,
    }
}

fn env_joints() -> usize {
    std::env::var("HRP4_IOB_MOCK_JOINTS").ok().and_then(|v| v.parse().ok()).unwrap_or(30)
}

fn env_initial(n: usize) -> Vec<f64> {
    let mut q = vec![0.0; n];
    if let Ok(v) = std::env::var("HRP4_IOB_MOCK_INITIAL") {
        for (slot, text) in q.iter_mut().zip(v.split(',')) {
            *slot = text.trim().parse().unwrap_or(0.0);
        }
    }
    q
}

#[no_mangle]
pub extern "C" fn open_iob() -> c_int {
    let mut guard = PLANT.lock().unwrap_or_else(|e| e.into_inner());
    let n = env_joints();
    let actual = env_initial(n);
    let env = |k: &str| std::env::var(k).ok();
    let alarm = env("HRP4_IOB_MOCK_ALARM").and_then(|v| {
        let mut it = v.split(':');
        Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?, it.next()?.parse().ok()?))
    });
    let mut plant = Plant {
        open: true,
        reference: env("HRP4_IOB_MOCK_CONVENTIONS").as_deref() == Some("reference"),
        alarm,
        gyro_motion: env("HRP4_IOB_MOCK_GYRO_MOTION").and_then(|v| v.parse().ok()).unwrap_or(0.0),
        suspended: env("HRP4_IOB_MOCK_SUSPENDED").is_some(),
        close_fails: env("HRP4_IOB_MOCK_CLOSE_FAILS").is_some(),
        pgain: vec![f64::NAN; n],
        dgain: vec![f64::NAN; n],
        pgain_ramped: vec![true; n],
        pgain_at_servo_on: vec![f64::NAN; n],
        power: env("HRP4_IOB_MOCK_SERVO_ON").is_some(),
        servo: vec![env("HRP4_IOB_MOCK_SERVO_ON").is_some(); n],
        command: actual.clone(),
        actual,
        period_ns: 5_000_000,
        noise_state: 0x2545_f491_4f6c_dd1d,
        trace: std::env::var("HRP4_IOB_MOCK_TRACE").ok(),
        max_command_step: 0.0,
        ..Default::default()
    };
    plant.call("open_iob");
    *guard = Some(plant);
    TRUE
}

#[no_mangle]
pub extern "C" fn close_iob() -> c_int {
    let mut guard = PLANT.lock().unwrap_or_else(|e| e.into_inner());
    let Some(p) = guard.as_mut().filter(|p| p.open) else { return FALSE };
    p.call("close_iob");
    p.open = false;
    if let Some(path) = &p.trace {
        let trace = serde_json::json!({
            "calls": p.calls.iter().map(|(name, n)| serde_json::json!([name, n])).collect::<Vec<_>>(),
            "power": p.power,
            "servo": p.servo,
            "locked": p.locked,
            "frames": p.frame,
            "commands_written": p.commands_written,
            "max_command_step": p.max_command_step,
            "pgain": p.pgain,
            "dgain": p.dgain,
            "pgain_writes": p.pgain_writes,
            "pgain_ramped": p.pgain_ramped,
            "pgain_at_servo_on": p.pgain_at_servo_on,
            "signals": p.signals,
            "command": p.command,
            "actual": p.actual,
        });
        let _ = std::fs::write(path, serde_json::to_vec_pretty(&trace).unwrap_or_default());
    }
    if p.close_fails {
        FALSE
    } else {
        TRUE
    }
}

#[no_mangle]
pub extern "C" fn lock_iob() -> c_int {
    with_plant(
        "lock_iob",
        |p| {
            if p.locked {
                return FALSE;
            }
            p.locked = true;
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub extern "C" fn unlock_iob() -> c_int {
    with_plant(
        "unlock_iob",
        |p| {
            p.locked = false;
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub extern "C" fn number_of_joints() -> c_int {
    with_plant("number_of_joints", |p| p.joints() as c_int, 0)
}

#[no_mangle]
pub extern "C" fn number_of_force_sensors() -> c_int {
    with_plant("number_of_force_sensors", |_| FORCE_SENSORS, 0)
}

#[no_mangle]
pub extern "C" fn number_of_gyro_sensors() -> c_int {
    with_plant("number_of_gyro_sensors", |_| 1, 0)
}

#[no_mangle]
pub extern "C" fn number_of_accelerometers() -> c_int {
    with_plant("number_of_accelerometers", |_| 1, 0)
}

#[no_mangle]
pub extern "C" fn number_of_attitude_sensors() -> c_int {
    with_plant("number_of_attitude_sensors", |_| 1, 0)
}

#[no_mangle]
pub unsafe extern "C" fn read_actual_angles(angles: *mut f64) -> c_int {
    if angles.is_null() {
        return FALSE;
    }
    with_plant(
        "read_actual_angles",
        |p| {
            for (j, &q) in p.actual.iter().enumerate() {
                // SAFETY: iob.h: the array holds number_of_joints() doubles.
                unsafe { *angles.add(j) = q };
            }
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub unsafe extern "C" fn write_command_angles(angles: *const f64) -> c_int {
    if angles.is_null() {
        return FALSE;
    }
    with_plant(
        "write_command_angles",
        |p| {
            for j in 0..p.joints() {
                // SAFETY: iob.h: the array holds number_of_joints() doubles.
                let q = unsafe { *angles.add(j) };
                if p.commands_written > 0 {
                    p.max_command_step = p.max_command_step.max((q - p.command[j]).abs());
                }
                p.command[j] = q;
            }
            p.commands_written += 1;
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub unsafe extern "C" fn read_force_sensor(id: c_int, forces: *mut f64) -> c_int {
    if forces.is_null() {
        return FALSE;
    }
    with_plant(
        "read_force_sensor",
        |p| {
            if !(0..FORCE_SENSORS).contains(&id) {
                return E_ID;
            }
            let load = if p.suspended { 0.0 } else { 0.5 * MASS * 9.81 };
            let mut w = [0.0, 0.0, load, 0.0, 0.0, 0.0];
            for (k, v) in w.iter_mut().enumerate() {
                *v += 0.5 * p.noise();
                if p.reference {
                    *v += REFERENCE_FT_OFFSET[id as usize][k];
                }
            }
            for (k, v) in w.iter().enumerate() {
                // SAFETY: iob.h: 6 doubles.
                unsafe { *forces.add(k) = *v };
            }
            TRUE
        },
        FALSE,
    )
}

unsafe fn read_vector(name: &str, id: c_int, out: *mut f64, value: [f64; 3], noise: f64, offset: bool) -> c_int {
    if out.is_null() {
        return FALSE;
    }
    with_plant(
        name,
        |p| {
            if id != 0 {
                return E_ID;
            }
            let sway = if name == "read_gyro_sensor" {
                p.gyro_motion * (2.0 * std::f64::consts::PI * p.time_s()).sin()
            } else {
                0.0
            };
            let bias = if offset && p.reference { REFERENCE_IMU_OFFSET } else { 0.0 };
            for (k, v) in value.iter().enumerate() {
                let n = noise * p.noise() + bias + if k == 0 { sway } else { 0.0 };
                // SAFETY: iob.h: 3 doubles.
                unsafe { *out.add(k) = v + n };
            }
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub unsafe extern "C" fn read_gyro_sensor(id: c_int, rates: *mut f64) -> c_int {
    // SAFETY: forwarded caller contract.
    unsafe { read_vector("read_gyro_sensor", id, rates, [0.0; 3], 1e-4, true) }
}

#[no_mangle]
pub unsafe extern "C" fn read_accelerometer(id: c_int, accels: *mut f64) -> c_int {
    // SAFETY: forwarded caller contract.
    unsafe { read_vector("read_accelerometer", id, accels, [0.0, 0.0, 9.81], 1e-3, true) }
}

#[no_mangle]
pub unsafe extern "C" fn read_attitude_sensor(id: c_int, att: *mut f64) -> c_int {
    // As hrpsys's reference library: "not supported" when asked.
    if std::env::var_os("HRP4_IOB_MOCK_NO_ATTITUDE").is_some() || with_plant("", |p| p.reference, false) {
        return FALSE;
    }
    // SAFETY: forwarded caller contract.
    unsafe { read_vector("read_attitude_sensor", id, att, [0.0; 3], 1e-5, false) }
}

#[no_mangle]
pub extern "C" fn write_power_command(id: c_int, com: c_int) -> c_int {
    with_plant(
        "write_power_command",
        |p| {
            if (p.reference || id != JID_ALL) && !(0..p.joints() as c_int).contains(&id) {
                return E_ID;
            }
            p.power = com != 0;
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub extern "C" fn write_servo(id: c_int, com: c_int) -> c_int {
    with_plant(
        "write_servo",
        |p| {
            if !p.power && com != 0 {
                return FALSE;
            }
            match id {
                JID_ALL if !p.reference => p.servo.fill(com != 0),
                i if (0..p.joints() as c_int).contains(&i) => {
                    p.servo[i as usize] = com != 0;
                    if com != 0 {
                        p.pgain_at_servo_on[i as usize] = p.pgain[i as usize];
                    }
                }
                _ => return E_ID,
            }
            if id == JID_ALL {
                p.pgain_at_servo_on.clone_from(&p.pgain);
            }
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub extern "C" fn set_signal_period(period_ns: c_long) -> c_int {
    with_plant(
        "set_signal_period",
        |p| {
            if period_ns <= 0 {
                return FALSE;
            }
            p.period_ns = period_ns;
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub extern "C" fn get_signal_period() -> c_long {
    with_plant("get_signal_period", |p| p.period_ns, 0)
}

#[no_mangle]
pub extern "C" fn wait_for_iob_signal() -> c_int {
    // Sleep outside the lock, until the next period of the mock's clock.
    let deadline = with_plant(
        "wait_for_iob_signal",
        |p| {
            let period = Duration::from_nanos(p.period_ns as u64);
            let next = p.next_signal.map_or_else(|| Instant::now() + period, |t| t + period);
            p.next_signal = Some(next);
            Some(next)
        },
        None,
    );
    let Some(deadline) = deadline else { return FALSE };
    let now = Instant::now();
    if deadline > now {
        std::thread::sleep(deadline - now);
    }
    with_plant(
        "",
        |p| {
            // One period of the plant: servos that are on reach their command.
            if p.power {
                for j in 0..p.joints() {
                    if p.servo[j] {
                        p.actual[j] = p.command[j];
                    }
                }
            }
            for j in 0..p.joints() {
                let n = 1e-6 * p.noise();
                p.actual[j] += n;
            }
            p.signals += 1;
            if !p.reference || p.signals.is_multiple_of(REFERENCE_SUBSTEPS) {
                p.frame += 1;
            }
            // hrpsys's reference library returns 0 (its execution context's success).
            if p.reference {
                FALSE
            } else {
                TRUE
            }
        },
        FALSE,
    )
}

#[no_mangle]
pub extern "C" fn read_iob_frame() -> c_ulonglong {
    // The reference library's counter wraps at its substeps.
    with_plant("read_iob_frame", |p| if p.reference { p.signals % REFERENCE_SUBSTEPS } else { p.frame }, 0)
}

#[no_mangle]
pub extern "C" fn number_of_substeps() -> c_int {
    with_plant("number_of_substeps", |p| if p.reference { REFERENCE_SUBSTEPS as c_int } else { 1 }, 0)
}

/// A per-joint reading `f` into `out`, `E_ID` for a bad id.
unsafe fn read_joint<T>(name: &str, id: c_int, out: *mut T, f: impl FnOnce(&Plant, usize) -> T) -> c_int {
    if out.is_null() {
        return FALSE;
    }
    with_plant(
        name,
        |p| {
            if !(0..p.joints() as c_int).contains(&id) {
                return E_ID;
            }
            // SAFETY: iob.h: one value of the reading's type.
            unsafe { *out = f(p, id as usize) };
            TRUE
        },
        FALSE,
    )
}

/// A per-joint write `f`, `E_ID` for a bad id.
fn write_joint(name: &str, id: c_int, f: impl FnOnce(&mut Plant, usize)) -> c_int {
    with_plant(
        name,
        |p| {
            if !(0..p.joints() as c_int).contains(&id) {
                return E_ID;
            }
            f(p, id as usize);
            TRUE
        },
        FALSE,
    )
}

#[no_mangle]
pub unsafe extern "C" fn read_servo_state(id: c_int, s: *mut c_int) -> c_int {
    // SAFETY: forwarded caller contract.
    unsafe { read_joint("read_servo_state", id, s, |p, j| c_int::from(p.servo[j])) }
}

#[no_mangle]
pub unsafe extern "C" fn read_power_state(id: c_int, s: *mut c_int) -> c_int {
    // SAFETY: forwarded caller contract.
    unsafe { read_joint("read_power_state", id, s, |p, _| c_int::from(p.power)) }
}

#[no_mangle]
pub unsafe extern "C" fn read_servo_alarm(id: c_int, a: *mut c_int) -> c_int {
    // SAFETY: forwarded caller contract.
    unsafe {
        read_joint("read_servo_alarm", id, a, |p, j| match p.alarm {
            Some((t, joint, code)) if joint == j && p.time_s() >= t => code,
            _ => 0,
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn read_driver_temperature(id: c_int, v: *mut u8) -> c_int {
    // SAFETY: forwarded caller contract.
    unsafe { read_joint("read_driver_temperature", id, v, |_, _| 35) }
}

#[no_mangle]
pub unsafe extern "C" fn read_actual_angle(id: c_int, angle: *mut f64) -> c_int {
    // SAFETY: forwarded caller contract.
    unsafe { read_joint("read_actual_angle", id, angle, |p, j| p.actual[j]) }
}

#[no_mangle]
pub extern "C" fn write_command_angle(id: c_int, angle: f64) -> c_int {
    write_joint("write_command_angle", id, |p, j| p.command[j] = angle)
}

#[no_mangle]
pub unsafe extern "C" fn read_pgain(id: c_int, gain: *mut f64) -> c_int {
    // SAFETY: forwarded caller contract.
    unsafe { read_joint("read_pgain", id, gain, |p, j| if p.pgain[j].is_nan() { 0.0 } else { p.pgain[j] }) }
}

#[no_mangle]
pub extern "C" fn write_pgain(id: c_int, gain: f64) -> c_int {
    write_joint("write_pgain", id, |p, j| {
        // A gain that falls after the servo came on is not a ramp from zero.
        if p.servo[j] && !p.pgain[j].is_nan() && gain < p.pgain[j] {
            p.pgain_ramped[j] = false;
        }
        p.pgain[j] = gain;
        p.pgain_writes += 1;
    })
}

#[no_mangle]
pub extern "C" fn write_dgain(id: c_int, gain: f64) -> c_int {
    write_joint("write_dgain", id, |p, j| p.dgain[j] = gain)
}
