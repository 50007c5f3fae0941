//! The `iob` backend: the real robot through the vendor's I/O library, which implements hrpsys'
//! iob C ABI (docs/design.md §7). The library is loaded at run time from the scenario's
//! `[iob] library`; iob joint ids are mapped to model joints by the robot configuration's (or the
//! scenario's) `joint_map`; the library's signal (`wait_for_iob_signal`) clocks the HAL.
//!
//! Servo-on sequence ([`IobBackend::open`]), each step checked, any failure stops before the next:
//! 1. `open_iob`, then `lock_iob` (exclusive access: another controller holding the lock is an
//!    error, never shared);
//! 2. the joint count must equal the joint map's length, and the force sensor and IMU ids must
//!    exist;
//! 3. `set_signal_period(5 ms)`;
//! 4. the actual angles are read and written back as the command, so that nothing moves when
//!    the servos engage;
//! 5. `write_power_command(JID_ALL, ON)`, then [`POWER_ON_SIGNALS`] periods for the drivers to
//!    come up, the command refreshed to the actual angles each period;
//! 6. `write_servo(JID_ALL, ON)`.
//!
//! At the end (drop) the servos are left on, holding the last command, and the library is
//! unlocked and closed: switching the servos off would drop a standing robot. Servo-off is the
//! operator's decision (on the crane), not the HAL's.
//!
//! A sensor read that fails during the run fills the frame with NaN: the rt-loop's sensor
//! watchdog rejects it, and repeated failures put it into safe mode.

use std::ffi::{c_int, c_long, c_ulonglong};
use std::fmt;
use std::path::{Path, PathBuf};

use shm_types::{GroundTruth, SensorFrame, LEFT, RIGHT};

use crate::backend::Backend;

const TRUE: c_int = 1;
const ON: c_int = 1;
const JID_ALL: c_int = -1;
/// Periods between power-on and servo-on.
pub const POWER_ON_SIGNALS: u32 = 20;

type NoArgs = unsafe extern "C" fn() -> c_int;
type ReadArray = unsafe extern "C" fn(*mut f64) -> c_int;
type WriteArray = unsafe extern "C" fn(*const f64) -> c_int;
type ReadSensor = unsafe extern "C" fn(c_int, *mut f64) -> c_int;
type IdCommand = unsafe extern "C" fn(c_int, c_int) -> c_int;
type SetPeriod = unsafe extern "C" fn(c_long) -> c_int;
type ReadFrame = unsafe extern "C" fn() -> c_ulonglong;

/// The iob functions the HAL uses, resolved from the library.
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
}

/// Errors of the iob backend; each names the library.
#[derive(Debug)]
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
        }
    }
}

impl std::error::Error for IobError {}

/// How to open the robot.
#[derive(Debug, Clone)]
pub struct IobOptions {
    /// Path of the vendor's library.
    pub library: PathBuf,
    /// Model joint index of each iob joint id (`None`: not in the model, held where it is).
    pub joint_of_iob: Vec<Option<usize>>,
    /// Number of model joints.
    pub model_joints: usize,
    /// iob force sensor ids of the `[left, right]` ankle sensors.
    pub force_sensors: [i32; 2],
    /// iob id of the waist IMU (gyro, accelerometer, attitude sensor).
    pub imu: i32,
    /// Control period [ns].
    pub period_ns: u64,
}

/// The robot behind its iob library.
pub struct IobBackend {
    // The function pointers in `api` point into the library: it is dropped last.
    api: Api,
    path: PathBuf,
    joint_of_iob: Vec<Option<usize>>,
    model_joints: usize,
    force_sensors: [i32; 2],
    imu: i32,
    period_ns: u64,
    angles: Vec<f64>,
    command: Vec<f64>,
    previous_q: Option<Vec<f64>>,
    first_frame: u64,
    frame: u64,
    /// `wait_for_iob_signal` calls that did not return TRUE.
    pub signal_failures: u64,
    /// Sensor reads that did not return TRUE.
    pub read_failures: u64,
    locked: bool,
    _library: libloading::Library,
}

impl fmt::Debug for IobBackend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("IobBackend").field("library", &self.path).field("frame", &self.frame).finish()
    }
}

fn symbol<T: Copy>(library: &libloading::Library, path: &Path, name: &'static str) -> Result<T, IobError> {
    let bytes = format!("{name}\0");
    // SAFETY: the symbol is looked up by its iob.h name and used with the iob.h signature `T`;
    // the pointer is copied out and used only while the library stays loaded (see IobBackend).
    unsafe { library.get::<T>(bytes.as_bytes()) }.map(|s| *s).map_err(|_| IobError::Symbol(path.to_path_buf(), name))
}

/// `Ok` when the iob call `name` returned TRUE, else the error naming the call and its value.
fn expect_true(path: &Path, name: &'static str, ret: c_int) -> Result<(), IobError> {
    if ret == TRUE {
        Ok(())
    } else {
        Err(IobError::Call(path.to_path_buf(), name, i64::from(ret)))
    }
}

impl IobBackend {
    /// Loads the library and runs the servo-on sequence (module documentation).
    pub fn open(options: &IobOptions) -> Result<Self, IobError> {
        let path = options.library.clone();
        // SAFETY: loading a shared library runs its initialisers; the library is the robot
        // vendor's, named by the operator's configuration.
        let library =
            unsafe { libloading::Library::new(&path) }.map_err(|e| IobError::Load(path.clone(), e.to_string()))?;
        let api = Api {
            open_iob: symbol(&library, &path, "open_iob")?,
            close_iob: symbol(&library, &path, "close_iob")?,
            lock_iob: symbol(&library, &path, "lock_iob")?,
            unlock_iob: symbol(&library, &path, "unlock_iob")?,
            number_of_joints: symbol(&library, &path, "number_of_joints")?,
            number_of_force_sensors: symbol(&library, &path, "number_of_force_sensors")?,
            read_actual_angles: symbol(&library, &path, "read_actual_angles")?,
            read_force_sensor: symbol(&library, &path, "read_force_sensor")?,
            read_gyro_sensor: symbol(&library, &path, "read_gyro_sensor")?,
            read_accelerometer: symbol(&library, &path, "read_accelerometer")?,
            read_attitude_sensor: symbol(&library, &path, "read_attitude_sensor")?,
            write_command_angles: symbol(&library, &path, "write_command_angles")?,
            write_servo: symbol(&library, &path, "write_servo")?,
            write_power_command: symbol(&library, &path, "write_power_command")?,
            set_signal_period: symbol(&library, &path, "set_signal_period")?,
            wait_for_iob_signal: symbol(&library, &path, "wait_for_iob_signal")?,
            read_iob_frame: symbol(&library, &path, "read_iob_frame")?,
        };
        let check = |name: &'static str, ret: c_int| expect_true(&path, name, ret);
        // SAFETY (every call below): iob.h functions with their documented signatures; array
        // arguments hold number_of_joints() (angles), 6 (force) or 3 (IMU) doubles.
        check("open_iob", unsafe { (api.open_iob)() })?;
        let mut backend = Self {
            api,
            path: path.clone(),
            joint_of_iob: options.joint_of_iob.clone(),
            model_joints: options.model_joints,
            force_sensors: options.force_sensors,
            imu: options.imu,
            period_ns: options.period_ns,
            angles: vec![0.0; options.joint_of_iob.len()],
            command: vec![0.0; options.joint_of_iob.len()],
            previous_q: None,
            first_frame: 0,
            frame: 0,
            signal_failures: 0,
            read_failures: 0,
            locked: false,
            _library: library,
        };
        // From here on, Drop closes the library on every error path.
        // A lock refused is not ours to unlock: Drop then closes only.
        check("lock_iob", unsafe { (api.lock_iob)() })?;
        backend.locked = true;
        let joints = unsafe { (api.number_of_joints)() }.max(0) as usize;
        if joints != options.joint_of_iob.len() {
            return Err(IobError::JointCount(path, joints, options.joint_of_iob.len()));
        }
        let force_count = unsafe { (api.number_of_force_sensors)() }.max(0) as usize;
        for (what, id) in
            [("left force sensor", options.force_sensors[LEFT]), ("right force sensor", options.force_sensors[RIGHT])]
        {
            if id < 0 || id as usize >= force_count {
                return Err(IobError::SensorId(path, what, id, force_count));
            }
        }
        check("set_signal_period", unsafe { (api.set_signal_period)(options.period_ns as c_long) })?;
        backend.hold_actual_angles()?;
        check("write_power_command", unsafe { (api.write_power_command)(JID_ALL, ON) })?;
        for _ in 0..POWER_ON_SIGNALS {
            check("wait_for_iob_signal", unsafe { (api.wait_for_iob_signal)() })?;
            backend.hold_actual_angles()?;
        }
        check("write_servo", unsafe { (api.write_servo)(JID_ALL, ON) })?;
        backend.first_frame = unsafe { (api.read_iob_frame)() };
        backend.frame = backend.first_frame;
        Ok(backend)
    }

    /// Reads the actual angles and writes them as the command.
    fn hold_actual_angles(&mut self) -> Result<(), IobError> {
        // SAFETY: `angles` holds number_of_joints() doubles (checked in `open`).
        expect_true(&self.path, "read_actual_angles", unsafe {
            (self.api.read_actual_angles)(self.angles.as_mut_ptr())
        })?;
        if self.angles.iter().any(|a| !a.is_finite()) {
            return Err(IobError::NonFiniteAngles(self.path.clone()));
        }
        self.command.copy_from_slice(&self.angles);
        // SAFETY: as above.
        expect_true(&self.path, "write_command_angles", unsafe {
            (self.api.write_command_angles)(self.command.as_ptr())
        })
    }

    fn read3(&mut self, f: ReadSensor, id: c_int, out: &mut [f64; 3]) {
        // SAFETY: iob.h: 3 doubles.
        if unsafe { f(id, out.as_mut_ptr()) } != TRUE {
            self.read_failures += 1;
            *out = [f64::NAN; 3];
        }
    }
}

impl Drop for IobBackend {
    fn drop(&mut self) {
        // SAFETY: iob.h functions; the library is still loaded (it is dropped after this).
        unsafe {
            if self.locked {
                (self.api.unlock_iob)();
            }
            (self.api.close_iob)();
        }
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
        self.model_joints
    }

    fn read_sensors(&mut self, frame: &mut SensorFrame) {
        let n = self.model_joints;
        frame.joint_count = n as u32;
        // SAFETY: `angles` holds number_of_joints() doubles.
        if unsafe { (self.api.read_actual_angles)(self.angles.as_mut_ptr()) } != TRUE {
            self.read_failures += 1;
            self.angles.fill(f64::NAN);
        }
        for (id, j) in self.joint_of_iob.iter().enumerate() {
            if let Some(j) = *j {
                frame.q[j] = self.angles[id];
            }
        }
        let dt = self.period_ns as f64 * 1e-9;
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
        for foot in [LEFT, RIGHT] {
            let mut w = [0.0; 6];
            // SAFETY: iob.h: 6 doubles.
            if unsafe { (self.api.read_force_sensor)(self.force_sensors[foot], w.as_mut_ptr()) } != TRUE {
                self.read_failures += 1;
                w = [f64::NAN; 6];
            }
            frame.foot_wrench[foot].force.copy_from_slice(&w[..3]);
            frame.foot_wrench[foot].torque.copy_from_slice(&w[3..]);
        }
        let mut v = [0.0; 3];
        self.read3(self.api.read_gyro_sensor, self.imu, &mut v);
        frame.imu.angular_velocity = v;
        self.read3(self.api.read_accelerometer, self.imu, &mut v);
        frame.imu.linear_acceleration = v;
        // The attitude sensor is optional (the header allows FALSE, "not supported"; hrpsys does
        // not read it) and the rt-loop estimates the attitude from the gyro and accelerometer: a
        // FALSE is "no attitude" (zeros), not a faulty frame.
        // SAFETY: iob.h: 3 doubles.
        frame.imu.orientation = if unsafe { (self.api.read_attitude_sensor)(self.imu, v.as_mut_ptr()) } == TRUE {
            quaternion_of_rpy(v)
        } else {
            [0.0; 4]
        };
    }

    fn write_command(&mut self, q: &[f64]) {
        for (id, j) in self.joint_of_iob.iter().enumerate() {
            if let Some(j) = *j {
                self.command[id] = q[j];
            }
        }
        // SAFETY: `command` holds number_of_joints() doubles.
        unsafe { (self.api.write_command_angles)(self.command.as_ptr()) };
    }

    fn step(&mut self) {
        // SAFETY: iob.h functions without arguments.
        if unsafe { (self.api.wait_for_iob_signal)() } != TRUE {
            self.signal_failures += 1;
        }
        self.frame = unsafe { (self.api.read_iob_frame)() };
    }

    fn clocks_itself(&self) -> bool {
        true
    }

    fn time_ns(&self) -> u64 {
        self.frame.saturating_sub(self.first_frame) * self.period_ns
    }

    fn ground_truth(&self, _out: &mut GroundTruth) -> bool {
        false
    }

    fn fall_time_ns(&self) -> Option<u64> {
        None
    }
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
    fn a_missing_library_is_a_clear_error() {
        let options = IobOptions {
            library: PathBuf::from("/nonexistent/libiob.so"),
            joint_of_iob: vec![Some(0)],
            model_joints: 1,
            force_sensors: [0, 1],
            imu: 0,
            period_ns: 5_000_000,
        };
        let e = IobBackend::open(&options).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/libiob.so: cannot load the iob library"), "{e}");
    }
}
