//! The `iob` backend: the real robot through the vendor's I/O library, which implements hrpsys'
//! iob C ABI (docs/robot.md). The library is loaded at run time from the scenario's `[iob]
//! library`; iob joint ids are mapped to model joints by the robot configuration's (or the
//! scenario's) `joint_map`; the library's signal clocks the HAL.
//!
//! The calls follow how hrpsys's own client uses the library (its execution context
//! `ec/hrpEC` and `rtc/RobotHardware/robot.cpp`, which run on HRP robots today), where that
//! differs from the header's comments:
//! * a signal is `wait_for_iob_signal() == signal_success`: 0 for hrpsys's execution context
//!   (any non-zero return is its error), 1 (TRUE) for the header's comment; `[iob]
//!   signal_success`, default 0;
//! * `number_of_substeps()` signals make one control period: `set_signal_period(T / n)`, and a
//!   period ends at a signal after which `read_iob_frame() % n == 0`. The HAL counts its periods
//!   itself (the reference library's frame counter wraps at `n`);
//! * power and servo are switched joint by joint (`JID_ALL` only with `[iob] jid_all`: the
//!   reference library checks ids and refuses it, or indexes with it);
//! * a function that returns FALSE when probed at start ("this function is not supported", as
//!   the header allows) is an absent feature, reported once and not called again: the attitude
//!   sensor (the rt-loop estimates the attitude from the gyro and accelerometer), the gains, the
//!   servo alarms, the power state, the driver temperature.
//!
//! Servo-on ([`IobBackend::open`]), each step checked, any failure stops before the next:
//! 1. the library sized from the joint map and sensor ids where it takes it
//!    (`set_number_of_joints` and the sensors', as hrpsys's `robot::init`), `open_iob`, then
//!    `lock_iob` (exclusive access: another controller holding the lock is an error, never
//!    shared);
//! 2. the joint count must equal the joint map's length, the force sensor and IMU ids must
//!    exist; substeps and the signal period set; the optional functions probed;
//! 3. servo states read: a servo already on is refused (hrpsys's `robot::power` refuses too);
//! 4. the actual angles are read and written back as the command, so that nothing moves when
//!    the servos engage;
//! 5. power on, then [`POWER_ON_SIGNALS`] periods for the drivers to come up, the command of
//!    step 4 written again each period; the power state checked where supported;
//! 6. servo on joint by joint as `robot::servo` does: gains zero, the command set to the actual
//!    angle, `write_servo`; then the gains ramp linearly to `[iob] pgain`/`dgain` over
//!    `gain_ramp_s` while the run goes on (where the library supports gains).
//!
//! During the run, the servo alarms, power states and driver temperatures are polled every
//! `status_period_s`; an alarm, a joint whose power drops, or a driver above
//! `max_driver_temperature` is a hardware fault ([`Backend::hardware_fault`]): the HAL flags its
//! frames and the rt-loop stops walking and stands (docs/faults.md).
//!
//! At the end (drop) the servos are left on, holding the last command, and the library is
//! unlocked and closed: switching the servos off would drop a standing robot. Servo-off is the
//! operator's decision (on the crane), not the HAL's.
//!
//! A sensor read that fails during the run fills the frame with NaN: the rt-loop's sensor
//! watchdog rejects it, and repeated failures put it into safe mode. Offsets of a calibration
//! file (`stack calibrate`, [`calibrate`]) are subtracted from the IMU and force readings.

use std::ffi::{c_int, c_long, c_uchar, c_ulonglong};
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use robot_model::calibration::Calibration;
use shm_types::{SensorFrame, LEFT, RIGHT};

use crate::backend::{Backend, BackendError};
use crate::fault::{HalFault, HardwareFault};

const TRUE: c_int = 1;
const ON: c_int = 1;
const JID_ALL: c_int = -1;
/// Periods between power-on and servo-on.
pub const POWER_ON_SIGNALS: u32 = 20;
/// Largest number of substeps taken as plausible.
const MAX_SUBSTEPS: c_int = 100;

type NoArgs = unsafe extern "C" fn() -> c_int;
type ReadArray = unsafe extern "C" fn(*mut f64) -> c_int;
type WriteArray = unsafe extern "C" fn(*const f64) -> c_int;
type ReadSensor = unsafe extern "C" fn(c_int, *mut f64) -> c_int;
type ReadAngle = unsafe extern "C" fn(c_int, *mut f64) -> c_int;
type WriteAngle = unsafe extern "C" fn(c_int, f64) -> c_int;
type ReadState = unsafe extern "C" fn(c_int, *mut c_int) -> c_int;
type ReadTemperature = unsafe extern "C" fn(c_int, *mut c_uchar) -> c_int;
type IdCommand = unsafe extern "C" fn(c_int, c_int) -> c_int;
type SetPeriod = unsafe extern "C" fn(c_long) -> c_int;
type GetPeriod = unsafe extern "C" fn() -> c_long;
type ReadFrame = unsafe extern "C" fn() -> c_ulonglong;
type SetCount = unsafe extern "C" fn(c_int) -> c_int;

/// The iob functions the HAL uses, resolved from the library; `Option`s may be missing from an
/// older library (absent features).
#[derive(Clone, Copy)]
struct Api {
    open_iob: NoArgs,
    close_iob: NoArgs,
    lock_iob: NoArgs,
    unlock_iob: NoArgs,
    number_of_joints: NoArgs,
    number_of_force_sensors: NoArgs,
    read_actual_angles: ReadArray,
    read_force_sensor: ReadSensor,
    read_gyro_sensor: ReadSensor,
    read_accelerometer: ReadSensor,
    read_attitude_sensor: ReadSensor,
    write_command_angles: WriteArray,
    write_servo: IdCommand,
    write_power_command: IdCommand,
    set_signal_period: SetPeriod,
    wait_for_iob_signal: NoArgs,
    read_iob_frame: ReadFrame,
    number_of_gyro_sensors: Option<NoArgs>,
    number_of_accelerometers: Option<NoArgs>,
    number_of_attitude_sensors: Option<NoArgs>,
    number_of_substeps: Option<NoArgs>,
    get_signal_period: Option<GetPeriod>,
    read_actual_angle: Option<ReadAngle>,
    write_command_angle: Option<WriteAngle>,
    read_servo_state: Option<ReadState>,
    read_power_state: Option<ReadState>,
    read_servo_alarm: Option<ReadState>,
    read_driver_temperature: Option<ReadTemperature>,
    read_pgain: Option<ReadAngle>,
    write_pgain: Option<WriteAngle>,
    write_dgain: Option<WriteAngle>,
    set_number_of_joints: Option<SetCount>,
    set_number_of_force_sensors: Option<SetCount>,
    set_number_of_gyro_sensors: Option<SetCount>,
    set_number_of_accelerometers: Option<SetCount>,
}

/// Errors of the iob backend; each names the library.
#[derive(Debug, Clone, PartialEq)]
pub enum IobError {
    /// The library could not be loaded.
    Load(PathBuf, String),
    /// A required symbol is missing.
    Symbol(PathBuf, &'static str),
    /// A call returned something else than TRUE.
    Call(PathBuf, &'static str, i64),
    /// The library's joint count differs from the joint map's.
    JointCount(PathBuf, usize, usize),
    /// A configured sensor id does not exist.
    SensorId(PathBuf, &'static str, i32, usize),
    /// The actual angles read at servo-on are not finite.
    NonFiniteAngles(PathBuf),
    /// `number_of_substeps` returned a value out of `[1, 100]`.
    Substeps(PathBuf, i64),
    /// Servos already on at start (iob ids): another controller is driving the robot.
    ServoAlreadyOn(PathBuf, Vec<usize>),
    /// Joints whose power stayed off after power-on (iob ids).
    PowerOff(PathBuf, Vec<usize>),
    /// `wait_for_iob_signal` returned the other value than `[iob] signal_success`.
    Signal(PathBuf, i64, i32),
    /// The robot moved (or is not level, or a foot is loaded) during a calibration.
    Calibration(PathBuf, String),
    /// `unlock_iob` or `close_iob` returned something else than TRUE at the end of the run.
    Release(PathBuf, &'static str, i64),
}

impl fmt::Display for IobError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Load(p, e) => write!(f, "{}: cannot load the iob library: {e}", p.display()),
            Self::Symbol(p, s) => write!(f, "{}: the iob library has no symbol `{s}`", p.display()),
            Self::Call(p, s, r) => {
                let hint = if *s == "lock_iob" { " (another process holds the iob lock)" } else { "" };
                write!(f, "{}: `{s}` returned {r}, expected TRUE (1){hint}; servos not switched on", p.display())
            }
            Self::JointCount(p, lib, map) => write!(
                f,
                "{}: the iob library has {lib} joints, the joint map (key `iob.joint_map`) {map}",
                p.display()
            ),
            Self::SensorId(p, what, id, count) => write!(
                f,
                "{}: {what} id {id} does not exist (the library has {count}); see the robot configuration's [iob]",
                p.display()
            ),
            Self::NonFiniteAngles(p) => {
                write!(f, "{}: the actual joint angles read at servo-on are not finite", p.display())
            }
            Self::Substeps(p, n) => {
                write!(f, "{}: `number_of_substeps` returned {n}, allowed 1 to {MAX_SUBSTEPS}", p.display())
            }
            Self::ServoAlreadyOn(p, ids) => write!(
                f,
                "{}: the servos of iob joints {ids:?} are already on (another controller?); refusing to power on",
                p.display()
            ),
            Self::PowerOff(p, ids) => {
                write!(f, "{}: iob joints {ids:?} read power OFF after power-on; servos not switched on", p.display())
            }
            Self::Signal(p, got, success) => write!(
                f,
                "{}: `wait_for_iob_signal` returned {got}, and key `iob.signal_success` is {success} \
                 (0: hrpsys's execution context, 1: iob.h); `stack iob-probe` shows what the library returns",
                p.display()
            ),
            Self::Calibration(p, why) => write!(f, "{}: calibration refused: {why}", p.display()),
            Self::Release(p, s, r) => {
                write!(f, "{}: `{s}` returned {r} at the end of the run, expected TRUE (1)", p.display())
            }
        }
    }
}

impl std::error::Error for IobError {}

/// Target gains and their ramp at servo-on.
#[derive(Debug, Clone, PartialEq)]
pub struct Gains {
    /// P gain by iob id.
    pub pgain: Vec<f64>,
    /// D gain by iob id.
    pub dgain: Vec<f64>,
    /// Ramp duration [s].
    pub ramp_s: f64,
}

/// How to open the robot.
#[derive(Debug, Clone)]
pub struct IobOptions {
    /// Path of the vendor's library.
    pub library: PathBuf,
    /// Model joint index of each iob joint id (`None`: not in the model, held where it is).
    pub joint_of_iob: Vec<Option<usize>>,
    /// Name of each iob joint (for messages; `""` where the model has none).
    pub joint_names: Vec<String>,
    /// Number of model joints.
    pub model_joints: usize,
    /// iob force sensor ids of the `[left, right]` ankle sensors.
    pub force_sensors: [i32; 2],
    /// iob id of the waist IMU (gyro, accelerometer, attitude sensor).
    pub imu: i32,
    /// Control period [ns].
    pub period_ns: u64,
    /// `wait_for_iob_signal`'s value for a signal (0 or 1).
    pub signal_success: i32,
    /// Power and servo with one `JID_ALL` call.
    pub jid_all: bool,
    /// Gains ramped at servo-on; `None`: not written.
    pub gains: Option<Gains>,
    /// Status polling period [periods].
    pub status_period: u32,
    /// Driver temperature fault threshold [deg C].
    pub max_driver_temperature: f64,
    /// Offsets subtracted from the readings.
    pub calibration: Option<Calibration>,
}

/// What the library supports, probed once at start (a function returning TRUE for a valid id).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Features {
    /// `number_of_substeps()` (1 when the function is absent).
    pub substeps: u32,
    /// `read_attitude_sensor`.
    pub attitude_sensor: bool,
    /// `read_servo_state`.
    pub servo_state: bool,
    /// `read_power_state`.
    pub power_state: bool,
    /// `read_servo_alarm`.
    pub servo_alarm: bool,
    /// `read_driver_temperature`.
    pub driver_temperature: bool,
    /// `write_pgain`/`write_dgain` (found at servo-on; `read_pgain` for a probe).
    pub gains: bool,
}

impl Features {
    /// As JSON.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "substeps": self.substeps,
            "attitude_sensor": self.attitude_sensor,
            "servo_state": self.servo_state,
            "power_state": self.power_state,
            "servo_alarm": self.servo_alarm,
            "driver_temperature": self.driver_temperature,
            "gains": self.gains,
        })
    }
}

/// Names of the servo alarm bits of iob.h (`SS_*`), lowest bit first.
const ALARM_BITS: [&str; 16] = [
    "over voltage",
    "over load",
    "over velocity",
    "over current",
    "over heat",
    "torque limit",
    "velocity limit",
    "forward limit",
    "reverse limit",
    "position error",
    "encoder error",
    "other",
    "reserved 1",
    "reserved 2",
    "reserved 3",
    "emergency",
];

/// The names of the bits set in a servo alarm word.
pub fn alarm_names(alarm: i32) -> String {
    let names: Vec<&str> =
        ALARM_BITS.iter().enumerate().filter(|(bit, _)| alarm & (1 << bit) != 0).map(|(_, n)| *n).collect();
    if names.is_empty() {
        format!("code {alarm:#x}")
    } else {
        format!("{alarm:#06x}: {}", names.join(", "))
    }
}

/// The gain ramp in progress.
#[derive(Debug, Clone)]
struct GainRamp {
    gains: Gains,
    done: u32,
    total: u32,
}

/// The robot behind its iob library.
pub struct IobBackend {
    session: Session,
    path: PathBuf,
    options: IobOptions,
    features: Features,
    angles: Vec<f64>,
    command: Vec<f64>,
    previous_q: Option<Vec<f64>>,
    /// Control periods since servo-on.
    periods: u64,
    /// `wait_for_iob_signal` calls that did not return `signal_success`.
    pub signal_failures: u64,
    /// Sensor reads that did not return TRUE.
    pub read_failures: u64,
    ramp: Option<GainRamp>,
    /// Faults found and not yet taken, and whether any was found.
    faults: Vec<HalFault>,
    faulted: bool,
    /// Per iob joint: a fault already reported (alarm, power, temperature).
    reported: Vec<[bool; 3]>,
}

impl fmt::Debug for IobBackend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("IobBackend").field("library", &self.path).field("periods", &self.periods).finish()
    }
}

fn symbol<T: Copy>(library: &libloading::Library, path: &Path, name: &'static str) -> Result<T, IobError> {
    optional(library, name).ok_or_else(|| IobError::Symbol(path.to_path_buf(), name))
}

fn optional<T: Copy>(library: &libloading::Library, name: &'static str) -> Option<T> {
    let bytes = format!("{name}\0");
    // SAFETY: the symbol is looked up by its iob.h name and used with the iob.h signature `T`;
    // the pointer is copied out and used only while the library stays loaded (see IobBackend).
    unsafe { library.get::<T>(bytes.as_bytes()) }.ok().map(|s| *s)
}

/// `Ok` when the iob call `name` returned TRUE, else the error naming the call and its value.
fn expect_true(path: &Path, name: &'static str, ret: c_int) -> Result<(), IobError> {
    expect_true_or(path, name, ret, IobError::Call)
}

/// [`expect_true`] with the error `error` (the call's phase: servo-on, or the end of the run).
fn expect_true_or(
    path: &Path,
    name: &'static str,
    ret: c_int,
    error: fn(PathBuf, &'static str, i64) -> IobError,
) -> Result<(), IobError> {
    if ret == TRUE {
        Ok(())
    } else {
        Err(error(path.to_path_buf(), name, i64::from(ret)))
    }
}

/// Loads the library and resolves its functions.
fn load(path: &Path) -> Result<(libloading::Library, Api), IobError> {
    // SAFETY: loading a shared library runs its initialisers; the library is the robot
    // vendor's, named by the operator's configuration.
    let library =
        unsafe { libloading::Library::new(path) }.map_err(|e| IobError::Load(path.to_path_buf(), e.to_string()))?;
    let l = &library;
    let api = Api {
        open_iob: symbol(l, path, "open_iob")?,
        close_iob: symbol(l, path, "close_iob")?,
        lock_iob: symbol(l, path, "lock_iob")?,
        unlock_iob: symbol(l, path, "unlock_iob")?,
        number_of_joints: symbol(l, path, "number_of_joints")?,
        number_of_force_sensors: symbol(l, path, "number_of_force_sensors")?,
        read_actual_angles: symbol(l, path, "read_actual_angles")?,
        read_force_sensor: symbol(l, path, "read_force_sensor")?,
        read_gyro_sensor: symbol(l, path, "read_gyro_sensor")?,
        read_accelerometer: symbol(l, path, "read_accelerometer")?,
        read_attitude_sensor: symbol(l, path, "read_attitude_sensor")?,
        write_command_angles: symbol(l, path, "write_command_angles")?,
        write_servo: symbol(l, path, "write_servo")?,
        write_power_command: symbol(l, path, "write_power_command")?,
        set_signal_period: symbol(l, path, "set_signal_period")?,
        wait_for_iob_signal: symbol(l, path, "wait_for_iob_signal")?,
        read_iob_frame: symbol(l, path, "read_iob_frame")?,
        number_of_gyro_sensors: optional(l, "number_of_gyro_sensors"),
        number_of_accelerometers: optional(l, "number_of_accelerometers"),
        number_of_attitude_sensors: optional(l, "number_of_attitude_sensors"),
        number_of_substeps: optional(l, "number_of_substeps"),
        get_signal_period: optional(l, "get_signal_period"),
        read_actual_angle: optional(l, "read_actual_angle"),
        write_command_angle: optional(l, "write_command_angle"),
        read_servo_state: optional(l, "read_servo_state"),
        read_power_state: optional(l, "read_power_state"),
        read_servo_alarm: optional(l, "read_servo_alarm"),
        read_driver_temperature: optional(l, "read_driver_temperature"),
        read_pgain: optional(l, "read_pgain"),
        write_pgain: optional(l, "write_pgain"),
        write_dgain: optional(l, "write_dgain"),
        set_number_of_joints: optional(l, "set_number_of_joints"),
        set_number_of_force_sensors: optional(l, "set_number_of_force_sensors"),
        set_number_of_gyro_sensors: optional(l, "set_number_of_gyro_sensors"),
        set_number_of_accelerometers: optional(l, "set_number_of_accelerometers"),
    };
    Ok((library, api))
}

/// An opened iob library: unlocked (when this process locked it) and closed when dropped. The
/// function pointers of `api` point into the library, which is dropped after the calls.
struct Session {
    api: Api,
    /// `open_iob` succeeded and `close_iob` was not called yet.
    open: bool,
    locked: bool,
    _library: libloading::Library,
}

impl Session {
    /// Loads the library, sizes it where its client sizes it (`size`: joints, force sensor ids,
    /// IMU id; [`Api::size`]) and opens it.
    fn open(path: &Path, size: Option<(usize, [i32; 2], i32)>) -> Result<Self, IobError> {
        let (library, api) = load(path)?;
        if let Some((joints, force_sensors, imu)) = size {
            api.size(joints, force_sensors, imu);
        }
        expect_true(path, "open_iob", unsafe { (api.open_iob)() })?;
        Ok(Self { api, open: true, locked: false, _library: library })
    }

    /// `lock_iob`: `Ok` when this process now holds the lock (a lock refused is not ours to
    /// unlock: the drop then only closes).
    fn lock(&mut self, path: &Path) -> Result<(), IobError> {
        expect_true(path, "lock_iob", unsafe { (self.api.lock_iob)() })?;
        self.locked = true;
        Ok(())
    }

    /// Ends the session: `unlock_iob` (when this process holds the lock) and `close_iob`, each
    /// checked; a second call does nothing.
    fn close(&mut self, path: &Path) -> Result<(), IobError> {
        if !self.open {
            return Ok(());
        }
        self.open = false;
        let unlocked = if std::mem::take(&mut self.locked) {
            expect_true_or(path, "unlock_iob", unsafe { (self.api.unlock_iob)() }, IobError::Release)
        } else {
            Ok(())
        };
        let closed = expect_true_or(path, "close_iob", unsafe { (self.api.close_iob)() }, IobError::Release);
        unlocked.and(closed)
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // A session ended by `Backend::stop` is closed already; one dropped on an error path
        // (servo-on refused) has nobody to report a failure to.
        let _ = self.close(Path::new(""));
    }
}

// SAFETY (every call below): iob.h functions with their documented signatures; array arguments
// hold number_of_joints() (angles), 6 (force) or 3 (IMU) doubles; ids are checked against the
// library's counts before use.
impl Api {
    /// Sizes the library before `open_iob`, as hrpsys's `robot::init` does from its model
    /// (`set_number_of_joints`, `..._force_sensors`, `..._gyro_sensors`, `..._accelerometers`,
    /// where the library has them): a library sized by its client, as hrpsys-base's reference
    /// library, has no joints before. A library with fixed counts may refuse; the counts are
    /// checked after `open_iob` either way.
    fn size(&self, joints: usize, force_sensors: [i32; 2], imu: i32) {
        let counts = [
            (self.set_number_of_joints, joints as c_int),
            (self.set_number_of_force_sensors, force_sensors[LEFT].max(force_sensors[RIGHT]) + 1),
            (self.set_number_of_gyro_sensors, imu + 1),
            (self.set_number_of_accelerometers, imu + 1),
        ];
        for (f, n) in counts {
            if let Some(f) = f {
                unsafe { f(n.max(0)) };
            }
        }
    }

    /// `number_of_substeps()`, 1 where the library has no such function.
    fn substeps(&self, path: &Path) -> Result<u32, IobError> {
        let n = self.number_of_substeps.map_or(1, |f| unsafe { f() });
        if (1..=MAX_SUBSTEPS).contains(&n) {
            Ok(n as u32)
        } else {
            Err(IobError::Substeps(path.to_path_buf(), i64::from(n)))
        }
    }

    /// A per-joint state (`read_servo_state`, `read_power_state`, `read_servo_alarm`), `None`
    /// when the library has no such function or the call does not return TRUE.
    fn state(&self, f: Option<ReadState>, j: usize) -> Option<c_int> {
        let mut v = 0;
        (f.is_some_and(|f| unsafe { f(j as c_int, &mut v) } == TRUE)).then_some(v)
    }

    /// `set_signal_period` for `substeps` signals a control period of `period_ns`.
    fn set_period(&self, path: &Path, period_ns: u64, substeps: u32) -> Result<(), IobError> {
        expect_true(path, "set_signal_period", unsafe {
            (self.set_signal_period)((period_ns / u64::from(substeps)) as c_long)
        })
    }

    /// Probes the optional functions (none of them changes the robot's state).
    fn features(&self, path: &Path, imu: c_int) -> Result<Features, IobError> {
        let mut v = [0.0; 3];
        let mut t: c_uchar = 0;
        let mut g = 0.0;
        Ok(Features {
            substeps: self.substeps(path)?,
            attitude_sensor: unsafe { (self.read_attitude_sensor)(imu, v.as_mut_ptr()) } == TRUE,
            servo_state: self.state(self.read_servo_state, 0).is_some(),
            power_state: self.state(self.read_power_state, 0).is_some(),
            servo_alarm: self.state(self.read_servo_alarm, 0).is_some(),
            driver_temperature: self.read_driver_temperature.is_some_and(|f| unsafe { f(0, &mut t) } == TRUE),
            gains: self.write_pgain.is_some()
                && self.write_dgain.is_some()
                && self.read_pgain.is_some_and(|f| unsafe { f(0, &mut g) } == TRUE),
        })
    }

    /// Waits for the end of a control period: signals until the frame counter is a multiple of
    /// `substeps` (hrpsys's `waitForNextPeriod`), at most `2 substeps` signals. Returns the
    /// first return value that was not `success`, if any.
    fn wait_period(&self, substeps: u32, success: c_int) -> Option<c_int> {
        let mut failed = None;
        for _ in 0..2 * substeps {
            let r = unsafe { (self.wait_for_iob_signal)() };
            if r != success {
                failed.get_or_insert(r);
            }
            if unsafe { (self.read_iob_frame)() }.is_multiple_of(u64::from(substeps)) {
                break;
            }
        }
        failed
    }

    /// Checks the counts of joints and sensors against what the run needs.
    fn check_counts(&self, path: &Path, joints: usize, force_sensors: [i32; 2], imu: i32) -> Result<(), IobError> {
        let n = unsafe { (self.number_of_joints)() }.max(0) as usize;
        if n != joints {
            return Err(IobError::JointCount(path.to_path_buf(), n, joints));
        }
        let force_count = unsafe { (self.number_of_force_sensors)() }.max(0) as usize;
        for (what, id) in [("left force sensor", force_sensors[LEFT]), ("right force sensor", force_sensors[RIGHT])] {
            if id < 0 || id as usize >= force_count {
                return Err(IobError::SensorId(path.to_path_buf(), what, id, force_count));
            }
        }
        for (what, count) in [("gyro", self.number_of_gyro_sensors), ("accelerometer", self.number_of_accelerometers)] {
            if let Some(count) = count.map(|f| unsafe { f() }.max(0) as usize) {
                if imu < 0 || imu as usize >= count {
                    return Err(IobError::SensorId(path.to_path_buf(), what, imu, count));
                }
            }
        }
        Ok(())
    }
}

impl IobBackend {
    /// Loads the library and runs the servo-on sequence (module documentation).
    pub fn open(options: &IobOptions) -> Result<Self, IobError> {
        let path = options.library.clone();
        let check = |name: &'static str, ret: c_int| expect_true(&path, name, ret);
        let n = options.joint_of_iob.len();
        let session = Session::open(&path, Some((n, options.force_sensors, options.imu)))?;
        let api = session.api;
        let mut backend = Self {
            session,
            path: path.clone(),
            options: options.clone(),
            features: Features::default(),
            angles: vec![0.0; n],
            command: vec![0.0; n],
            previous_q: None,
            periods: 0,
            signal_failures: 0,
            read_failures: 0,
            ramp: None,
            faults: Vec::new(),
            faulted: false,
            reported: vec![[false; 3]; n],
        };
        // From here on, the session closes the library on every error path.
        backend.session.lock(&path)?;
        api.check_counts(&path, n, options.force_sensors, options.imu)?;
        backend.features = api.features(&path, options.imu)?;
        let substeps = backend.features.substeps;
        api.set_period(&path, options.period_ns, substeps)?;
        if backend.features.servo_state {
            let on: Vec<usize> = (0..n).filter(|&j| api.state(api.read_servo_state, j) == Some(ON)).collect();
            if !on.is_empty() {
                return Err(IobError::ServoAlreadyOn(path, on));
            }
        }
        backend.hold_actual_angles()?;
        if options.jid_all {
            check("write_power_command", unsafe { (api.write_power_command)(JID_ALL, ON) })?;
        } else {
            for j in 0..n {
                check("write_power_command", unsafe { (api.write_power_command)(j as c_int, ON) })?;
            }
        }
        // The command written before power-on is refreshed, not re-read: re-reading the actual
        // angles each period and writing them back would integrate any offset between a
        // joint's reading and its command (hrpsys-base's reference library reads 0.01 rad above
        // the command: 0.2 rad over the wait).
        for _ in 0..POWER_ON_SIGNALS {
            if let Some(r) = api.wait_period(substeps, options.signal_success) {
                return Err(IobError::Signal(path, i64::from(r), options.signal_success));
            }
            expect_true(&path, "write_command_angles", unsafe {
                (api.write_command_angles)(backend.command.as_ptr())
            })?;
        }
        if backend.features.power_state {
            let off: Vec<usize> = (0..n).filter(|&j| api.state(api.read_power_state, j) != Some(ON)).collect();
            if !off.is_empty() {
                return Err(IobError::PowerOff(path, off));
            }
        }
        backend.servo_on()?;
        Ok(backend)
    }

    /// Servo-on as hrpsys's `robot::servo`: per joint, gains zero, command = actual angle, servo
    /// on; then the gain ramp starts.
    fn servo_on(&mut self) -> Result<(), IobError> {
        let api = self.session.api;
        let n = self.angles.len();
        let gains = self.options.gains.clone();
        if let (Some(_), Some(wp), Some(wd)) = (&gains, api.write_pgain, api.write_dgain) {
            // The first write tells whether the library takes gains (FALSE: not supported).
            self.features.gains = (0..n).all(|j| unsafe { wp(j as c_int, 0.0) } == TRUE)
                && (0..n).all(|j| unsafe { wd(j as c_int, 0.0) } == TRUE);
        }
        if self.options.jid_all {
            self.hold_actual_angles()?;
            expect_true(&self.path, "write_servo", unsafe { (api.write_servo)(JID_ALL, ON) })?;
        } else {
            for j in 0..n {
                match (api.read_actual_angle, api.write_command_angle) {
                    (Some(read), Some(write)) => {
                        let mut a = 0.0;
                        expect_true(&self.path, "read_actual_angle", unsafe { read(j as c_int, &mut a) })?;
                        if !a.is_finite() {
                            return Err(IobError::NonFiniteAngles(self.path.clone()));
                        }
                        self.command[j] = a;
                        expect_true(&self.path, "write_command_angle", unsafe { write(j as c_int, a) })?;
                    }
                    _ => self.hold_actual_angles()?,
                }
                expect_true(&self.path, "write_servo", unsafe { (api.write_servo)(j as c_int, ON) })?;
            }
        }
        if let Some(gains) = gains.filter(|_| self.features.gains) {
            let period_s = self.options.period_ns as f64 * 1e-9;
            let total = ((gains.ramp_s / period_s).round() as u32).max(1);
            self.ramp = Some(GainRamp { gains, done: 0, total });
            self.ramp_step();
        }
        Ok(())
    }

    /// One period of the gain ramp (hrpsys's `gain_control`): gains at `done / total` of their
    /// targets.
    fn ramp_step(&mut self) {
        let (Some(ramp), Some(wp), Some(wd)) =
            (self.ramp.as_mut(), self.session.api.write_pgain, self.session.api.write_dgain)
        else {
            return;
        };
        ramp.done += 1;
        let s = f64::from(ramp.done) / f64::from(ramp.total);
        for j in 0..ramp.gains.pgain.len() {
            unsafe {
                wp(j as c_int, s * ramp.gains.pgain[j]);
                wd(j as c_int, s * ramp.gains.dgain[j]);
            }
        }
        if ramp.done >= ramp.total {
            self.ramp = None;
        }
    }

    /// Polls the servo alarms, power states and driver temperatures (where supported); a new
    /// fault is recorded once per joint and kind.
    fn poll_status(&mut self) {
        let t = self.time_ns() as f64 * 1e-9;
        for j in 0..self.angles.len() {
            let mut found: [Option<HardwareFault>; 3] = [None, None, None];
            if self.features.servo_alarm {
                if let Some(a) = self.session.api.state(self.session.api.read_servo_alarm, j).filter(|&a| a != 0) {
                    found[0] = Some(HardwareFault::ServoAlarm(a));
                }
            }
            if self.features.power_state && self.session.api.state(self.session.api.read_power_state, j) == Some(0) {
                found[1] = Some(HardwareFault::PowerOff);
            }
            if let (true, Some(f)) = (self.features.driver_temperature, self.session.api.read_driver_temperature) {
                let mut v: c_uchar = 0;
                if unsafe { f(j as c_int, &mut v) } == TRUE && f64::from(v) > self.options.max_driver_temperature {
                    found[2] =
                        Some(HardwareFault::DriverTemperature { celsius: v, max: self.options.max_driver_temperature });
                }
            }
            for (kind, fault) in found.into_iter().enumerate() {
                if let (Some(fault), false) = (fault, self.reported[j][kind]) {
                    self.reported[j][kind] = true;
                    self.faulted = true;
                    let name = self.options.joint_names.get(j).cloned().unwrap_or_default();
                    self.faults.push(HalFault::Hardware { fault, joint: j, name, t });
                }
            }
        }
    }

    /// Reads the actual angles and writes them as the command.
    fn hold_actual_angles(&mut self) -> Result<(), IobError> {
        expect_true(&self.path, "read_actual_angles", unsafe {
            (self.session.api.read_actual_angles)(self.angles.as_mut_ptr())
        })?;
        if self.angles.iter().any(|a| !a.is_finite()) {
            return Err(IobError::NonFiniteAngles(self.path.clone()));
        }
        self.command.copy_from_slice(&self.angles);
        expect_true(&self.path, "write_command_angles", unsafe {
            (self.session.api.write_command_angles)(self.command.as_ptr())
        })
    }

    fn read3(&mut self, f: ReadSensor, id: c_int, out: &mut [f64; 3]) {
        if unsafe { f(id, out.as_mut_ptr()) } != TRUE {
            self.read_failures += 1;
            *out = [f64::NAN; 3];
        }
    }

    /// What was probed and done at servo-on, for the summary.
    pub fn report(&self) -> serde_json::Value {
        serde_json::json!({
            "features": self.features.to_json(),
            "signal_success": self.options.signal_success,
            "jid_all": self.options.jid_all,
            "gain_ramp_s": self.options.gains.as_ref().filter(|_| self.features.gains).map(|g| g.ramp_s),
            "calibration": self.options.calibration.as_ref().map(|c| c.measured_at.clone()),
            "signal_failures": self.signal_failures,
            "read_failures": self.read_failures,
        })
    }
}

/// Quaternion `[w, x, y, z]` of roll-pitch-yaw angles (rotation `Rz(yaw) Ry(pitch) Rx(roll)`).
fn quaternion_of_rpy(rpy: [f64; 3]) -> [f64; 4] {
    let (sr, cr) = (0.5 * rpy[0]).sin_cos();
    let (sp, cp) = (0.5 * rpy[1]).sin_cos();
    let (sy, cy) = (0.5 * rpy[2]).sin_cos();
    [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
}

impl Backend for IobBackend {
    fn joint_count(&self) -> usize {
        self.options.model_joints
    }

    fn read_sensors(&mut self, frame: &mut SensorFrame) {
        let n = self.options.model_joints;
        frame.joint_count = n as u32;
        if unsafe { (self.session.api.read_actual_angles)(self.angles.as_mut_ptr()) } != TRUE {
            self.read_failures += 1;
            self.angles.fill(f64::NAN);
        }
        for (id, j) in self.options.joint_of_iob.iter().enumerate() {
            if let Some(j) = *j {
                frame.q[j] = self.angles[id];
            }
        }
        let dt = self.options.period_ns as f64 * 1e-9;
        match self.previous_q.as_mut() {
            Some(prev) => {
                for ((dq, q), p) in frame.dq[..n].iter_mut().zip(&frame.q[..n]).zip(prev.iter_mut()) {
                    *dq = (q - *p) / dt;
                    *p = *q;
                }
            }
            None => {
                frame.dq[..n].fill(0.0);
                self.previous_q = Some(frame.q[..n].to_vec());
            }
        }
        let calibration = self.options.calibration.as_ref();
        let (force_offset, gyro_offset, accel_offset) = (
            calibration.and_then(|c| c.force_offset),
            calibration.map(|c| c.gyro_offset),
            calibration.map(|c| c.accel_offset),
        );
        for foot in [LEFT, RIGHT] {
            let mut w = [0.0; 6];
            if unsafe { (self.session.api.read_force_sensor)(self.options.force_sensors[foot], w.as_mut_ptr()) } != TRUE
            {
                self.read_failures += 1;
                w = [f64::NAN; 6];
            }
            if let Some(offset) = force_offset.as_ref() {
                for (v, o) in w.iter_mut().zip(&offset[foot]) {
                    *v -= o;
                }
            }
            frame.foot_wrench[foot].force.copy_from_slice(&w[..3]);
            frame.foot_wrench[foot].torque.copy_from_slice(&w[3..]);
        }
        let sub = |v: [f64; 3], o: Option<[f64; 3]>| o.map_or(v, |o| [v[0] - o[0], v[1] - o[1], v[2] - o[2]]);
        let imu = self.options.imu;
        let mut v = [0.0; 3];
        self.read3(self.session.api.read_gyro_sensor, imu, &mut v);
        frame.imu.angular_velocity = sub(v, gyro_offset);
        self.read3(self.session.api.read_accelerometer, imu, &mut v);
        frame.imu.linear_acceleration = sub(v, accel_offset);
        // An attitude sensor found absent at start is not called again: no attitude (zeros),
        // and the rt-loop runs on its estimate; a present one that fails is a faulty frame.
        frame.imu.orientation = if !self.features.attitude_sensor {
            [0.0; 4]
        } else if unsafe { (self.session.api.read_attitude_sensor)(imu, v.as_mut_ptr()) } == TRUE {
            quaternion_of_rpy(v)
        } else {
            self.read_failures += 1;
            [f64::NAN; 4]
        };
    }

    fn write_command(&mut self, q: &[f64]) {
        for (id, j) in self.options.joint_of_iob.iter().enumerate() {
            if let Some(j) = *j {
                self.command[id] = q[j];
            }
        }
        unsafe { (self.session.api.write_command_angles)(self.command.as_ptr()) };
    }

    fn step(&mut self) {
        if self.session.api.wait_period(self.features.substeps, self.options.signal_success).is_some() {
            self.signal_failures += 1;
            if self.signal_failures == 1 {
                let t = self.time_ns() as f64 * 1e-9;
                self.faults.push(HalFault::SignalMissed { expected: self.options.signal_success, t });
            }
        }
        self.periods += 1;
        self.ramp_step();
        if self.periods.is_multiple_of(u64::from(self.options.status_period.max(1))) {
            self.poll_status();
        }
    }

    fn clocks_itself(&self) -> bool {
        true
    }

    fn time_ns(&self) -> u64 {
        self.periods * self.options.period_ns
    }

    fn take_fault(&mut self) -> Option<HalFault> {
        (!self.faults.is_empty()).then(|| self.faults.remove(0))
    }

    fn hardware_fault(&self) -> bool {
        self.faulted
    }

    fn report(&self) -> Option<serde_json::Value> {
        Some(IobBackend::report(self))
    }

    fn stop(&mut self) -> Result<(), BackendError> {
        self.session.close(&self.path).map_err(BackendError::Iob)
    }
}

/// How to calibrate: the library and the sensors' ids, as for a run.
#[derive(Debug, Clone)]
pub struct CalibrationOptions {
    /// Path of the vendor's library.
    pub library: PathBuf,
    /// Number of iob joints (checked against the library's).
    pub joints: usize,
    /// iob force sensor ids `[left, right]`.
    pub force_sensors: [i32; 2],
    /// iob IMU id.
    pub imu: i32,
    /// Control period [ns].
    pub period_ns: u64,
    /// `wait_for_iob_signal`'s value for a signal.
    pub signal_success: i32,
    /// Averaging time [s].
    pub duration_s: f64,
    /// Measure the force/torque offsets too (the feet must be free).
    pub force_sensors_free: bool,
}

/// Largest departure of a gyro reading from the mean during a calibration [rad/s]: above it the
/// robot moved (a gyro's noise is a few thousandths).
pub const CALIBRATION_GYRO_MOTION: f64 = 0.05;
/// Largest departure of an accelerometer reading from the mean [m/s^2].
pub const CALIBRATION_ACCEL_MOTION: f64 = 0.5;
/// Largest tilt of the mean specific force from the vertical [deg]: the accelerometer offset
/// takes the waist as level.
pub const CALIBRATION_MAX_TILT_DEG: f64 = 5.0;
/// Largest force on a foot's sensor for its offset to be measured [N] (a sensor's offset is a
/// few newtons; a foot on the ground carries hundreds).
pub const CALIBRATION_MAX_FOOT_FORCE: f64 = 30.0;

/// Averages the IMU (and with `force_sensors_free` the force sensors) over `duration_s` with
/// the servos as they are (before servo-on), and returns the offsets; refuses when the robot
/// moved, is not level, or a foot carries load.
pub fn calibrate(options: &CalibrationOptions) -> Result<Calibration, IobError> {
    let path = options.library.clone();
    let mut session = Session::open(&path, Some((options.joints, options.force_sensors, options.imu)))?;
    session.lock(&path)?;
    let api = session.api;
    api.check_counts(&path, options.joints, options.force_sensors, options.imu)?;
    let substeps = api.substeps(&path)?;
    api.set_period(&path, options.period_ns, substeps)?;
    let periods = ((options.duration_s * 1e9 / options.period_ns as f64).round() as usize).max(1);
    let mut gyro = Vec::with_capacity(periods);
    let mut accel = Vec::with_capacity(periods);
    let mut force = Vec::with_capacity(periods);
    for _ in 0..periods {
        if let Some(r) = api.wait_period(substeps, options.signal_success) {
            return Err(IobError::Signal(path.clone(), i64::from(r), options.signal_success));
        }
        let (mut g, mut a) = ([0.0; 3], [0.0; 3]);
        expect_true(&path, "read_gyro_sensor", unsafe { (api.read_gyro_sensor)(options.imu, g.as_mut_ptr()) })?;
        expect_true(&path, "read_accelerometer", unsafe { (api.read_accelerometer)(options.imu, a.as_mut_ptr()) })?;
        gyro.push(nalgebra::Vector3::from(g));
        accel.push(nalgebra::Vector3::from(a));
        if options.force_sensors_free {
            let mut w = [[0.0; 6]; 2];
            for foot in [LEFT, RIGHT] {
                expect_true(&path, "read_force_sensor", unsafe {
                    (api.read_force_sensor)(options.force_sensors[foot], w[foot].as_mut_ptr())
                })?;
            }
            force.push(w);
        }
    }
    let mean = |v: &[nalgebra::Vector3<f64>]| v.iter().sum::<nalgebra::Vector3<f64>>() / v.len() as f64;
    let (g_mean, a_mean) = (mean(&gyro), mean(&accel));
    let spread =
        |v: &[nalgebra::Vector3<f64>], m: &nalgebra::Vector3<f64>| v.iter().map(|x| (x - m).norm()).fold(0.0, f64::max);
    let refuse = |why: String| Err(IobError::Calibration(path.clone(), why));
    let g_spread = spread(&gyro, &g_mean);
    if g_spread > CALIBRATION_GYRO_MOTION {
        return refuse(format!(
            "the robot moved: the gyro departed {g_spread:.3} rad/s from its mean (limit \
             {CALIBRATION_GYRO_MOTION} rad/s); keep the robot still and calibrate again"
        ));
    }
    let a_spread = spread(&accel, &a_mean);
    if a_spread > CALIBRATION_ACCEL_MOTION {
        return refuse(format!(
            "the robot moved: the accelerometer departed {a_spread:.2} m/s^2 from its mean (limit \
             {CALIBRATION_ACCEL_MOTION} m/s^2)"
        ));
    }
    let tilt = a_mean.angle(&nalgebra::Vector3::z()).to_degrees();
    if tilt > CALIBRATION_MAX_TILT_DEG {
        return refuse(format!(
            "the waist is not level: the specific force is {tilt:.1} deg from its z axis (limit \
             {CALIBRATION_MAX_TILT_DEG} deg; the accelerometer offset takes the waist as level)"
        ));
    }
    let force_offset = if options.force_sensors_free {
        let mut offset = [[0.0; 6]; 2];
        for foot in [LEFT, RIGHT] {
            for k in 0..6 {
                offset[foot][k] = force.iter().map(|w| w[foot][k]).sum::<f64>() / force.len() as f64;
            }
            let f = nalgebra::Vector3::new(offset[foot][0], offset[foot][1], offset[foot][2]).norm();
            if f > CALIBRATION_MAX_FOOT_FORCE {
                let which = if foot == LEFT { "left" } else { "right" };
                return refuse(format!(
                    "the {which} foot's sensor reads {f:.1} N (limit {CALIBRATION_MAX_FOOT_FORCE} N): the \
                     force sensors are calibrated with the feet free (the robot hanging)"
                ));
            }
        }
        Some(offset)
    } else {
        None
    };
    let gravity = nalgebra::Vector3::new(0.0, 0.0, robot_model::pendulum::GRAVITY);
    Ok(Calibration {
        library: path.display().to_string(),
        measured_at: rt_support::clock::utc_rfc3339(),
        duration_s: periods as f64 * options.period_ns as f64 * 1e-9,
        gyro_offset: g_mean.into(),
        accel_offset: (a_mean - gravity).into(),
        force_offset,
    })
}

/// What `stack iob-probe` prints: the library's counts, the functions it supports, its signal,
/// without switching anything on. With `size`, a library sized by its client is first given that
/// many joints, 2 force sensors and one IMU (as the HAL sizes it from the joint map).
pub fn probe(library: &Path, period_ns: u64, signals: u32, size: Option<usize>) -> Result<serde_json::Value, IobError> {
    let path = library.to_path_buf();
    let mut session = Session::open(&path, size.map(|n| (n, [0, 1], 0)))?;
    // Another process holding the lock is reported, not an error: nothing is switched.
    let locked = session.lock(&path).is_ok();
    let api = session.api;
    let count = |f: Option<NoArgs>| f.map(|f| unsafe { f() });
    let joints = unsafe { (api.number_of_joints)() };
    let features = api.features(&path, 0)?;
    let servos_on: Vec<usize> =
        (0..joints.max(0) as usize).filter(|&j| api.state(api.read_servo_state, j) == Some(ON)).collect();
    let period_before = api.get_signal_period.map(|f| unsafe { f() });
    let set = unsafe { (api.set_signal_period)((period_ns / u64::from(features.substeps)) as c_long) };
    let mut returns = std::collections::BTreeMap::<c_int, u32>::new();
    let mut frames = Vec::new();
    let start = Instant::now();
    for _ in 0..signals * features.substeps {
        *returns.entry(unsafe { (api.wait_for_iob_signal)() }).or_default() += 1;
        frames.push(unsafe { (api.read_iob_frame)() });
    }
    let elapsed = start.elapsed().as_secs_f64();
    let monotonic = frames.windows(2).all(|w| w[1] > w[0]);
    let value = |r: &c_int| match *r {
        0 => "0 (success for hrpsys's execution context: `[iob] signal_success = 0`)".to_string(),
        1 => "1 (TRUE, success as iob.h says: `[iob] signal_success = 1`)".to_string(),
        r => format!("{r} (neither convention)"),
    };
    Ok(serde_json::json!({
        "library": path.display().to_string(),
        "locked_by_another": !locked,
        "joints": joints,
        "force_sensors": unsafe { (api.number_of_force_sensors)() },
        "gyro_sensors": count(api.number_of_gyro_sensors),
        "accelerometers": count(api.number_of_accelerometers),
        "attitude_sensors": count(api.number_of_attitude_sensors),
        "substeps": features.substeps,
        "number_of_substeps_present": api.number_of_substeps.is_some(),
        // A library sized by its client (hrpsys's robot::init) reports no joints before;
        // the HAL sizes it from the joint map.
        "sized_by_its_client": api.set_number_of_joints.is_some(),
        "supported": {
            "read_attitude_sensor": features.attitude_sensor,
            "read_servo_state": features.servo_state,
            "read_power_state": features.power_state,
            "read_servo_alarm": features.servo_alarm,
            "read_driver_temperature": features.driver_temperature,
            "pgain_dgain": features.gains,
            "read_actual_angle": api.read_actual_angle.is_some(),
            "write_command_angle": api.write_command_angle.is_some(),
        },
        "servos_on": servos_on,
        "signal_period_ns_before": period_before,
        "set_signal_period_returned": set,
        "signal_period_ns": period_ns / u64::from(features.substeps),
        "signals_waited": signals * features.substeps,
        "wait_for_iob_signal_returned": returns.iter().map(|(r, n)| serde_json::json!({"value": value(r), "times": n})).collect::<Vec<_>>(),
        "measured_control_period_ms": elapsed * 1e3 / f64::from(signals.max(1)),
        "frame_counter": if monotonic { "increasing" } else { "wraps (the HAL counts its own periods)" },
        "frames_seen": frames.iter().take(12).collect::<Vec<_>>(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roll_pitch_yaw_become_the_matching_quaternion() {
        let q = quaternion_of_rpy([0.0, 0.0, 0.0]);
        assert_eq!(q, [1.0, 0.0, 0.0, 0.0]);
        let rpy = [0.1, -0.2, 0.3];
        let q = quaternion_of_rpy(rpy);
        let expected = nalgebra::UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]);
        for (a, b) in q.iter().zip([expected.w, expected.i, expected.j, expected.k]) {
            assert!((a - b).abs() < 1e-12, "{q:?} vs {expected:?}");
        }
    }

    #[test]
    fn alarm_words_are_named_by_their_iob_bits() {
        assert_eq!(alarm_names(0x010), "0x0010: over heat");
        assert_eq!(alarm_names(0x8001), "0x8001: over voltage, emergency");
    }

    #[test]
    fn a_missing_library_is_a_clear_error() {
        let options = IobOptions {
            library: PathBuf::from("/nonexistent/libiob.so"),
            joint_of_iob: vec![Some(0)],
            joint_names: vec!["j".into()],
            model_joints: 1,
            force_sensors: [0, 1],
            imu: 0,
            period_ns: 5_000_000,
            signal_success: 0,
            jid_all: false,
            gains: None,
            status_period: 20,
            max_driver_temperature: 80.0,
            calibration: None,
        };
        let e = IobBackend::open(&options).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/libiob.so: cannot load the iob library"), "{e}");
    }
}
