//! Scenario files (docs/design.md §9): what one run of the stack does.
//!
//! The `stack` launcher validates the file before anything starts; every child process reads the
//! same file through [`Scenario::from_file`], so that all of them agree on it. Unknown keys, wrong
//! types and out-of-range values are refused with the file, the key and the allowed range.
//!
//! # Examples
//!
//! ```
//! use robot_model::scenario::{Mode, Scenario};
//! let s = Scenario::from_str("name = \"stand\"\nduration = 10.0\nmode = \"lockstep\"\n", "stand.toml").unwrap();
//! assert_eq!(s.mode, Mode::Lockstep);
//! assert_eq!(s.cycles(), 2000);
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::config::{check_range, ConfigError};

/// Control period of the stack [s] (docs/design.md §4).
pub const CONTROL_PERIOD_S: f64 = 0.005;
/// Control period of the stack [ns].
pub const CONTROL_PERIOD_NS: u64 = 5_000_000;

/// How simulated time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// One period per command received: deterministic, as fast as the machine goes.
    Lockstep,
    /// Paced by the wall clock.
    Realtime,
}

/// Pattern generator of the worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Generator {
    /// Linear model-predictive control of the LIPM.
    Lmpc,
    /// Foot-guided control.
    FootGuided,
    /// VHIP capturability.
    Vhip,
}

impl Generator {
    /// Every generator, in the order above: the harnesses walk each one, so a new generator's name
    /// goes here too.
    pub const ALL: [Generator; 3] = [Generator::Lmpc, Generator::FootGuided, Generator::Vhip];
}

/// Balance stabilizer of the rt-loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stabilizer {
    /// 3D DCM feedback with whole-body admittance.
    Dcm,
    /// 4D VHIP DCM by least-squares pole placement.
    Vhip,
    /// Hold the initial posture, no balance feedback.
    None,
}

/// Clock that paces the rt-loop (docs/design.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// Woken by the HAL's sensor event.
    Hal,
    /// Absolute-deadline `clock_nanosleep`.
    Own,
}

/// HAL backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HalBackend {
    /// Simulation.
    Loopback,
    /// The real robot through hrpsys' iob library.
    Iob,
}

/// Scene kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// Flat ground.
    Flat,
    /// A staircase.
    Stairs,
}

/// `[scene]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Flat ground or stairs (default flat).
    #[serde(default = "default_scene_kind")]
    pub kind: SceneKind,
    /// Step rise [m].
    #[serde(default)]
    pub rise: f64,
    /// Step tread [m].
    #[serde(default)]
    pub tread: f64,
    /// Number of steps.
    #[serde(default)]
    pub steps: u32,
    /// x of the first step's front edge [m].
    #[serde(default)]
    pub start_x: f64,
    /// Extension of the last step [m].
    #[serde(default = "default_landing")]
    pub landing: f64,
    /// Width of the steps, centred on y = 0 [m].
    #[serde(default = "default_width")]
    pub width: f64,
    /// Extra boxes (`[[scene.box]]`): obstacles, or an unseen step of the ground (a box the
    /// plan does not know about).
    #[serde(default, rename = "box")]
    pub boxes: Vec<SceneBox>,
    /// Friction coefficient of the ground and the soles; default the robot configuration's
    /// `[simulation] friction` (this project's key).
    pub friction: Option<f64>,
    /// Tilt of the floor plane `[roll, pitch]` about the world origin [rad], at most 3 degrees
    /// each; the robot starts standing on it, the stairs and boxes stay level (this project's key).
    #[serde(default)]
    pub ground_tilt: [f64; 2],
}

/// Clearance a sole must leave on a staircase between its heel and the nosing of its tread (the
/// edge below) [m] ([`Scene::check_on_treads`]).
pub const STAIR_NOSING_CLEARANCE_M: f64 = 0.02;
/// Clearance a sole must leave between its toe and the riser above [m]: at the deepest bend of a
/// step up the support shin (a cylinder of 4.5 cm radius) leans about 38 degrees forward, and its
/// front at the next nosing's height is then about 3 cm ahead of the toe (measured on the HRP-4
/// staircase: with the toe 3.0 cm from the riser the knee touched the nosing, with 3.5 cm it did
/// not without latency but did with one or two cycles of it, with 4 cm it never did; docs/plans.md).
pub const STAIR_RISER_CLEARANCE_M: f64 = 0.04;

/// A solid box of the scene: a stair step or a `[[scene.box]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolidBox {
    /// Centre in the world [m].
    pub center: [f64; 3],
    /// Full extents [m].
    pub size: [f64; 3],
    /// Rotation about z [rad].
    pub yaw: f64,
}

impl Scene {
    /// The scene's solids, as the simulation builds them: each stair step a box from the ground
    /// to its tread (the last one extended by the landing), then the extra boxes.
    pub fn solid_boxes(&self) -> Vec<SolidBox> {
        let mut out = Vec::new();
        if self.kind == SceneKind::Stairs {
            for k in 1..=self.steps {
                let x0 = self.start_x + f64::from(k - 1) * self.tread;
                let length = self.tread + if k == self.steps { self.landing } else { 0.0 };
                let height = f64::from(k) * self.rise;
                out.push(SolidBox {
                    center: [x0 + length / 2.0, 0.0, height / 2.0],
                    size: [length, self.width, height],
                    yaw: 0.0,
                });
            }
        }
        out.extend(self.boxes.iter().map(|b| SolidBox { center: b.center, size: b.size, yaw: b.yaw }));
        out
    }

    /// Checks that every contact of `plan` stands on a tread of this staircase: at a tread's
    /// height (within 1 mm), its sole rectangle (turned by the contact's yaw) on that tread and
    /// across the staircase's width, at least [`STAIR_NOSING_CLEARANCE_M`] from the tread's
    /// nosing and [`STAIR_RISER_CLEARANCE_M`] from the riser above (the first riser for the
    /// ground before the stairs; the top landing has none).
    /// The error names the contact and the clearance. docs/plans.md.
    pub fn check_on_treads(
        &self,
        plan: &crate::footstep_plan::Plan,
        robot: &crate::RobotConfig,
    ) -> Result<(), ConfigError> {
        let file = plan.source.display().to_string();
        let steps = self.steps as i64;
        for (k, c) in plan.contacts.iter().enumerate() {
            let key = format!("contact[{k}].position");
            let z = c.position[2];
            let level = if self.rise > 0.0 { (z / self.rise).round() as i64 } else { 0 };
            if !(0..=steps).contains(&level) || (z - level as f64 * self.rise).abs() > 1e-3 {
                return Err(ConfigError::new(
                    &file,
                    key,
                    format!(
                        "height {z:.3} m is not a tread of the scene's staircase (steps of {:.3} m rise: 0 to {:.3} m)",
                        self.rise,
                        steps as f64 * self.rise
                    ),
                ));
            }
            let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for corner in crate::stance::corners(&c.pose(), robot.feet.sole_x, robot.feet.sole_y(c.foot)) {
                for i in 0..2 {
                    lo[i] = lo[i].min(corner[i]);
                    hi[i] = hi[i].max(corner[i]);
                }
            }
            let what =
                || if level == 0 { "the ground before the stairs".to_string() } else { format!("tread {level}") };
            // The tread's nosing (its front edge, towards the step below) and the riser above:
            // (the sole's distance to it, its end, the edge, the edge's x, the clearance, why).
            let edges = [
                (level > 0).then(|| {
                    let n = self.start_x + (level - 1) as f64 * self.tread;
                    (
                        lo[0] - n,
                        "heel",
                        "from the nosing of",
                        n,
                        STAIR_NOSING_CLEARANCE_M,
                        "the sole must stand on the tread, clear of its edge",
                    )
                }),
                (level < steps).then(|| {
                    let r = self.start_x + level as f64 * self.tread;
                    (
                        r - hi[0],
                        "toe",
                        "from the riser above",
                        r,
                        STAIR_RISER_CLEARANCE_M,
                        "the support shin leans over the toe at a step up and must clear the nosing above",
                    )
                }),
            ];
            for (distance, end, edge, x, clearance, why) in edges.into_iter().flatten() {
                if distance < clearance - 1e-9 {
                    return Err(ConfigError::new(
                        &file,
                        key,
                        format!(
                            "the {} sole's {end} is {distance:.3} m {edge} {} (x = {x:.3} m): at least {clearance} m ({why})",
                            c.foot.name(),
                            what()
                        ),
                    ));
                }
            }
            if level > 0 && (lo[1] < -self.width / 2.0 || hi[1] > self.width / 2.0) {
                return Err(ConfigError::new(
                    &file,
                    key,
                    format!(
                        "the {} sole spans y in [{:.3}, {:.3}] m, beyond the staircase's width (y in [{:.3}, {:.3}] m)",
                        c.foot.name(),
                        lo[1],
                        hi[1],
                        -self.width / 2.0,
                        self.width / 2.0
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Largest ground tilt a scene may have, about each axis [rad] (3 degrees).
pub const MAX_GROUND_TILT_RAD: f64 = 3.0 * std::f64::consts::PI / 180.0;

/// One `[[scene.box]]`: an extra box in the scene.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneBox {
    /// Centre in the world [m].
    pub center: [f64; 3],
    /// Full extents [m].
    pub size: [f64; 3],
    /// Rotation about z [rad].
    #[serde(default)]
    pub yaw: f64,
}

fn default_scene_kind() -> SceneKind {
    SceneKind::Flat
}

fn default_landing() -> f64 {
    0.6
}

fn default_width() -> f64 {
    1.0
}

/// One `[[push]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Push {
    /// Start time [s].
    pub t: f64,
    /// Force in the world frame [N].
    pub force: [f64; 3],
    /// Duration [s].
    pub duration: f64,
    /// Link pushed.
    pub link: String,
}

/// `[model_error]`: applied to the simulated robot only.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelError {
    /// Scale of every link mass.
    #[serde(default = "one")]
    pub mass_scale: f64,
    /// Offset of the CoM [m].
    #[serde(default)]
    pub com_offset: [f64; 3],
    /// Scale of every servo's stiffness `kp`; the damping `kv` is scaled by its square root, so
    /// that the servos keep their damping ratio (this project's key).
    #[serde(default = "one")]
    pub servo_stiffness_scale: f64,
    /// Further scale of every servo's damping `kv` (this project's key).
    #[serde(default = "one")]
    pub servo_damping_scale: f64,
}

impl Default for ModelError {
    fn default() -> Self {
        Self { mass_scale: 1.0, com_offset: [0.0; 3], servo_stiffness_scale: 1.0, servo_damping_scale: 1.0 }
    }
}

fn one() -> f64 {
    1.0
}

/// `[sensors]`: noise and imperfections of the simulated sensors.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// Force/torque noise standard deviation [N, N m].
    #[serde(default)]
    pub ft_noise_std: f64,
    /// Gyro noise standard deviation [rad/s].
    #[serde(default)]
    pub imu_gyro_noise_std: f64,
    /// Accelerometer noise standard deviation [m/s^2].
    #[serde(default)]
    pub imu_acc_noise_std: f64,
    /// Encoder noise standard deviation [rad].
    #[serde(default)]
    pub encoder_noise_std: f64,
    /// Sensor latency [cycles].
    #[serde(default)]
    pub latency_cycles: u32,
    /// Probability that a frame is dropped.
    #[serde(default)]
    pub dropout_probability: f64,
    /// Constant bias of both force/torque sensors `[fx, fy, fz, tx, ty, tz]` [N, N m] (this
    /// project's addition).
    #[serde(default)]
    pub ft_bias: [f64; 6],
    /// Constant gyro bias [rad/s] (this project's addition).
    #[serde(default)]
    pub imu_gyro_bias: [f64; 3],
    /// Constant accelerometer bias [m/s^2] (this project's addition).
    #[serde(default)]
    pub imu_acc_bias: [f64; 3],
    /// Drift of both force/torque sensors' bias, `[fx, fy, fz, tx, ty, tz]` per second of run
    /// time [N/s, N m/s] (this project's addition).
    #[serde(default)]
    pub ft_bias_rate: [f64; 6],
    /// Drift of the gyro bias [rad/s per s] (this project's addition).
    #[serde(default)]
    pub imu_gyro_bias_rate: [f64; 3],
    /// Constant offset of every encoder [rad] (this project's addition).
    #[serde(default)]
    pub encoder_bias: f64,
}

/// `[faults]`: injected faults, times in seconds of simulated time.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Faults {
    /// SIGKILL the pattern worker (the supervisor restarts it).
    pub kill_worker_at: Option<f64>,
    /// SIGKILL the HAL.
    pub kill_hal_at: Option<f64>,
    /// SIGKILL the rt-loop.
    pub kill_rt_loop_at: Option<f64>,
    /// NaN in 10 consecutive sensor frames.
    pub nan_sensors_at: Option<f64>,
    /// One sensor frame repeated for 0.5 s.
    pub freeze_sensors_at: Option<f64>,
    /// Spikes (a force sensor at 20 times the robot's weight, a knee encoder 0.5 rad off) in 3
    /// consecutive sensor frames (this project's addition).
    pub spike_sensors_at: Option<f64>,
    /// The 10 previous sensor frames published again, out of sequence (this project's addition).
    pub out_of_order_sensors_at: Option<f64>,
    /// A second publisher tries to attach to the command service (this project's addition).
    pub rogue_publisher_at: Option<f64>,
    /// Simulated time between the worker's death and its restart [s] (default 0: at once;
    /// this project's addition, to let a walking preview run out).
    pub worker_restart_after: Option<f64>,
    /// The simulated HAL reports a servo alarm from then on, as the robot's HAL does when a
    /// servo driver raises one (the servos keep working; this project's addition).
    pub servo_alarm_at: Option<f64>,
}

/// A checked `[iob]` set-up ([`Scenario::iob_setup`]).
#[derive(Debug, Clone)]
pub struct IobSetup {
    /// The library's path.
    pub library: PathBuf,
    /// Model joint index of each iob joint id (`None`: not in the model).
    pub joint_of_iob: Vec<Option<usize>>,
    /// The `[iob]` section as written (conventions, gains, calibration, status polling).
    pub iob: Iob,
    /// The calibration file's offsets, where `[iob] calibration` names one.
    pub calibration: Option<crate::calibration::Calibration>,
}

impl Faults {
    /// Whether a sensor-stream fault (injected by the simulating HAL) is set.
    pub fn injects_sensor_faults(&self) -> bool {
        self.nan_sensors_at.is_some()
            || self.freeze_sensors_at.is_some()
            || self.spike_sensors_at.is_some()
            || self.out_of_order_sensors_at.is_some()
    }
}

/// `[iob]`: the real robot's I/O library.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Iob {
    /// Path of the vendor's iob shared library (relative to the scenario file, or absolute).
    pub library: PathBuf,
    /// Model joint name of each iob joint id, in id order (`""`: not in the model); default the
    /// robot configuration's `[iob] joint_map`.
    pub joint_map: Option<Vec<String>>,
    /// The value of `wait_for_iob_signal` that means the signal arrived: 0 as hrpsys's execution
    /// context takes it (`ec/hrpEC`: any non-zero return is the error), 1 (TRUE) as iob.h's
    /// comment says (docs/robot.md).
    #[serde(default)]
    pub signal_success: i32,
    /// Switch power and servos with one `JID_ALL` call instead of joint by joint (hrpsys's
    /// `robot::power` and `robot::servo` loop over the joints; the reference library refuses
    /// `JID_ALL`). Only for a library known to take it.
    #[serde(default)]
    pub jid_all: bool,
    /// Target P gains by iob id [N m/rad], ramped from zero at servo-on over `gain_ramp_s` where
    /// the library supports `write_pgain` (empty: the gains are not written).
    #[serde(default)]
    pub pgain: Vec<f64>,
    /// Target D gains by iob id [N m s/rad] (as `pgain`).
    #[serde(default)]
    pub dgain: Vec<f64>,
    /// Duration of the gain ramp from zero to `pgain`/`dgain` [s] (hrpsys: 5 s).
    #[serde(default = "default_gain_ramp")]
    pub gain_ramp_s: f64,
    /// Period of the servo alarm, power state and driver temperature polling [s].
    #[serde(default = "default_status_period")]
    pub status_period_s: f64,
    /// Driver temperature above which a joint is faulted [deg C].
    #[serde(default = "default_max_temperature")]
    pub max_driver_temperature: f64,
    /// Sensor offsets written by `stack calibrate` (relative to the scenario file, or absolute).
    pub calibration: Option<PathBuf>,
}

fn default_gain_ramp() -> f64 {
    5.0
}

fn default_status_period() -> f64 {
    0.1
}

fn default_max_temperature() -> f64 {
    80.0
}

/// `[rt]`: real-time settings of this run (the defaults come from the robot configuration).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rt {
    /// Clock source of the rt-loop.
    #[serde(default = "default_clock")]
    pub clock: Clock,
    /// Cycles of a bare `clock_nanosleep` loop the rt-loop measures before its own loop, on the
    /// same core, as the baseline of its wake-up latency (realtime mode only).
    #[serde(default)]
    pub baseline_cycles: u32,
    /// Worker latency modelled in lockstep: a preview requested at cycle k is used from cycle
    /// k + `preview_latency_cycles` (docs/design.md §4).
    #[serde(default = "default_preview_latency")]
    pub preview_latency_cycles: u32,
    /// Cycles between two plan requests.
    #[serde(default = "default_replan")]
    pub replan_every_cycles: u32,
}

fn default_clock() -> Clock {
    Clock::Hal
}

fn default_preview_latency() -> u32 {
    2
}

fn default_replan() -> u32 {
    20
}

impl Default for Rt {
    fn default() -> Self {
        Self {
            clock: default_clock(),
            baseline_cycles: 0,
            preview_latency_cycles: default_preview_latency(),
            replan_every_cycles: default_replan(),
        }
    }
}

/// A scenario file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name, reported in the summary.
    pub name: String,
    /// Duration [s] of simulated (or robot) time.
    pub duration: f64,
    /// Lockstep or realtime.
    pub mode: Mode,
    /// Seed of every random draw of the run.
    #[serde(default)]
    pub seed: u64,
    /// Pattern generator.
    #[serde(default = "default_generator")]
    pub generator: Generator,
    /// Stabilizer.
    #[serde(default = "default_stabilizer")]
    pub stabilizer: Stabilizer,
    /// Footstep plan, relative to the scenario file; none: stand in the initial stance. With
    /// `[[command]]`, a plan of the initial stance only: the commanded walk's stance and gait
    /// (durations, heights).
    pub plan: Option<PathBuf>,
    /// `[[command]]`: a walk on command, scripted in robot time (docs/walking.md).
    #[serde(default)]
    pub command: Vec<crate::walk_command::WalkCommand>,
    /// A walk on the commands `stack teleop` publishes while the run goes on (docs/walking.md);
    /// the robot stands until the first.
    #[serde(default)]
    pub live_commands: bool,
    /// Whether a walk on command moves its next footstep to catch a DCM error its ankles cannot
    /// (docs/walking.md, "Stepping to recover"); true by default, false to compare without.
    #[serde(default = "default_true")]
    pub adjust_steps: bool,
    /// Robot configuration, relative to the scenario file; none: the shipped HRP-4C one.
    pub robot: Option<PathBuf>,
    /// HAL backend.
    #[serde(default = "default_hal")]
    pub hal: HalBackend,
    /// Scene; none: flat ground.
    pub scene: Option<Scene>,
    /// Pushes.
    #[serde(default)]
    pub push: Vec<Push>,
    /// Model error of the simulated robot.
    pub model_error: Option<ModelError>,
    /// Sensor imperfections.
    pub sensors: Option<Sensors>,
    /// Injected faults.
    #[serde(default)]
    pub faults: Faults,
    /// iob backend settings.
    pub iob: Option<Iob>,
    /// Real-time settings.
    #[serde(default)]
    pub rt: Rt,
    /// `[tuning]`: overrides of the robot configuration's `[stabilizer]` keys for this run
    /// (same layout: `[tuning.dcm]`, `[tuning.distribution]`, `[tuning.admittance]`,
    /// `[tuning.ik]`).
    #[serde(default)]
    pub tuning: Option<toml::Table>,
    /// The file the scenario was read from (set by the loader).
    #[serde(skip)]
    pub source: PathBuf,
}

fn default_true() -> bool {
    true
}

fn default_generator() -> Generator {
    Generator::Lmpc
}

fn default_stabilizer() -> Stabilizer {
    Stabilizer::None
}

fn default_hal() -> HalBackend {
    HalBackend::Loopback
}

/// Longest run a scenario may ask for [s].
pub const MAX_DURATION_S: f64 = 3600.0;

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| ConfigError::new(&file, "", format!("cannot read: {e}")))?;
        let mut s = Self::from_str(&text, &file)?;
        s.source = path.to_path_buf();
        Ok(s)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let s: Self = toml::from_str(text).map_err(|e| ConfigError::from_toml(file, text, &e))?;
        s.validate(file)?;
        Ok(s)
    }

    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        if self.name.trim().is_empty() {
            return Err(ConfigError::new(file, "name", "must not be empty"));
        }
        check_range(file, "duration", self.duration, CONTROL_PERIOD_S, MAX_DURATION_S, "s")?;
        if let Some(scene) = &self.scene {
            if scene.kind == SceneKind::Stairs {
                check_range(file, "scene.rise", scene.rise, 0.01, 0.3, "m")?;
                check_range(file, "scene.tread", scene.tread, 0.1, 1.0, "m")?;
                check_range(file, "scene.steps", f64::from(scene.steps), 1.0, 50.0, "")?;
            }
            check_range(file, "scene.start_x", scene.start_x, -10.0, 10.0, "m")?;
            check_range(file, "scene.landing", scene.landing, 0.0, 10.0, "m")?;
            check_range(file, "scene.width", scene.width, 0.3, 10.0, "m")?;
            if let Some(mu) = scene.friction {
                check_range(file, "scene.friction", mu, 0.1, 2.0, "")?;
            }
            for (k, t) in scene.ground_tilt.iter().enumerate() {
                check_range(
                    file,
                    &format!("scene.ground_tilt[{k}]"),
                    *t,
                    -MAX_GROUND_TILT_RAD,
                    MAX_GROUND_TILT_RAD,
                    "rad",
                )?;
            }
            for (i, b) in scene.boxes.iter().enumerate() {
                for k in 0..3 {
                    check_range(file, &format!("scene.box[{i}].center[{k}]"), b.center[k], -50.0, 50.0, "m")?;
                    check_range(file, &format!("scene.box[{i}].size[{k}]"), b.size[k], 0.001, 20.0, "m")?;
                }
                check_range(
                    file,
                    &format!("scene.box[{i}].yaw"),
                    b.yaw,
                    -std::f64::consts::PI,
                    std::f64::consts::PI,
                    "rad",
                )?;
            }
        }
        for (i, p) in self.push.iter().enumerate() {
            check_range(file, &format!("push[{i}].t"), p.t, 0.0, self.duration, "s (within the duration)")?;
            check_range(file, &format!("push[{i}].duration"), p.duration, 0.0, 5.0, "s")?;
            for (k, f) in p.force.iter().enumerate() {
                check_range(file, &format!("push[{i}].force[{k}]"), *f, -2000.0, 2000.0, "N")?;
            }
        }
        if let Some(m) = &self.model_error {
            check_range(file, "model_error.mass_scale", m.mass_scale, 0.5, 2.0, "")?;
            for (k, c) in m.com_offset.iter().enumerate() {
                check_range(file, &format!("model_error.com_offset[{k}]"), *c, -0.1, 0.1, "m")?;
            }
            check_range(file, "model_error.servo_stiffness_scale", m.servo_stiffness_scale, 0.5, 20.0, "")?;
            check_range(file, "model_error.servo_damping_scale", m.servo_damping_scale, 0.25, 20.0, "")?;
        }
        if let Some(s) = &self.sensors {
            check_range(file, "sensors.ft_noise_std", s.ft_noise_std, 0.0, 50.0, "N, N m")?;
            check_range(file, "sensors.imu_gyro_noise_std", s.imu_gyro_noise_std, 0.0, 1.0, "rad/s")?;
            check_range(file, "sensors.imu_acc_noise_std", s.imu_acc_noise_std, 0.0, 5.0, "m/s^2")?;
            check_range(file, "sensors.encoder_noise_std", s.encoder_noise_std, 0.0, 0.1, "rad")?;
            check_range(file, "sensors.latency_cycles", f64::from(s.latency_cycles), 0.0, 20.0, "cycles")?;
            check_range(file, "sensors.dropout_probability", s.dropout_probability, 0.0, 0.5, "")?;
            for k in 0..6 {
                check_range(file, &format!("sensors.ft_bias[{k}]"), s.ft_bias[k], -100.0, 100.0, "N, N m")?;
            }
            for k in 0..3 {
                check_range(file, &format!("sensors.imu_gyro_bias[{k}]"), s.imu_gyro_bias[k], -0.5, 0.5, "rad/s")?;
                check_range(file, &format!("sensors.imu_acc_bias[{k}]"), s.imu_acc_bias[k], -2.0, 2.0, "m/s^2")?;
            }
            check_range(file, "sensors.encoder_bias", s.encoder_bias, -0.1, 0.1, "rad")?;
            for k in 0..6 {
                check_range(file, &format!("sensors.ft_bias_rate[{k}]"), s.ft_bias_rate[k], -10.0, 10.0, "N/s, N m/s")?;
            }
            for k in 0..3 {
                check_range(
                    file,
                    &format!("sensors.imu_gyro_bias_rate[{k}]"),
                    s.imu_gyro_bias_rate[k],
                    -0.01,
                    0.01,
                    "rad/s per s",
                )?;
            }
        }
        let f = &self.faults;
        for (key, t) in [
            ("faults.kill_worker_at", f.kill_worker_at),
            ("faults.kill_hal_at", f.kill_hal_at),
            ("faults.kill_rt_loop_at", f.kill_rt_loop_at),
            ("faults.nan_sensors_at", f.nan_sensors_at),
            ("faults.freeze_sensors_at", f.freeze_sensors_at),
            ("faults.spike_sensors_at", f.spike_sensors_at),
            ("faults.out_of_order_sensors_at", f.out_of_order_sensors_at),
            ("faults.rogue_publisher_at", f.rogue_publisher_at),
            ("faults.worker_restart_after", f.worker_restart_after),
            ("faults.servo_alarm_at", f.servo_alarm_at),
        ] {
            if let Some(t) = t {
                check_range(file, key, t, 0.0, self.duration, "s (within the duration)")?;
            }
        }
        check_range(file, "rt.baseline_cycles", f64::from(self.rt.baseline_cycles), 0.0, 1_000_000.0, "cycles")?;
        check_range(
            file,
            "rt.preview_latency_cycles",
            f64::from(self.rt.preview_latency_cycles),
            0.0,
            100.0,
            "cycles",
        )?;
        check_range(file, "rt.replan_every_cycles", f64::from(self.rt.replan_every_cycles), 1.0, 200.0, "cycles")?;
        if !self.command.is_empty() && self.live_commands {
            return Err(ConfigError::new(
                file,
                "live_commands",
                "a walk on command is scripted ([[command]]) or live, not both",
            ));
        }
        if self.on_command() && self.plan.is_none() {
            return Err(ConfigError::new(
                file,
                "command",
                "a walk on command needs `plan`: a plan of its initial stance only, which gives its gait",
            ));
        }
        if !self.adjust_steps && !self.on_command() {
            return Err(ConfigError::new(
                file,
                "adjust_steps",
                "only a walk on command ([[command]] or live_commands) moves its footsteps; a plan's are fixed",
            ));
        }
        if let Some(t) = &self.tuning {
            crate::stabilizer::StabilizerConfig::default().with_overrides(t, file, "tuning")?;
        }
        match (self.hal, &self.iob) {
            (HalBackend::Iob, None) => {
                return Err(ConfigError::new(file, "iob", "hal = \"iob\" needs an [iob] section (library, joint_map)"))
            }
            (HalBackend::Loopback, Some(_)) => {
                return Err(ConfigError::new(file, "iob", "an [iob] section needs hal = \"iob\""))
            }
            _ => {}
        }
        if self.hal == HalBackend::Iob {
            if self.mode != Mode::Realtime {
                return Err(ConfigError::new(
                    file,
                    "mode",
                    "hal = \"iob\" runs on the robot's clock: mode must be \"realtime\"",
                ));
            }
            let sim_only = [
                ("scene", self.scene.is_some()),
                ("push", !self.push.is_empty()),
                ("model_error", self.model_error.is_some()),
                ("sensors", self.sensors.is_some()),
                (
                    "faults",
                    self.faults.injects_sensor_faults()
                        || self.faults.kill_hal_at.is_some()
                        || self.faults.servo_alarm_at.is_some(),
                ),
            ];
            if let Some((key, _)) = sim_only.iter().find(|(_, set)| *set) {
                return Err(ConfigError::new(
                    file,
                    *key,
                    "only the simulation has this; a run on the robot (hal = \"iob\") cannot",
                ));
            }
        }
        Ok(())
    }

    /// Whether the robot walks on command (scripted or live) rather than along a plan.
    pub fn on_command(&self) -> bool {
        !self.command.is_empty() || self.live_commands
    }

    /// The scenario's footstep plan, read relative to the scenario file and checked against the
    /// robot (reach, and an initial stance that is the robot's standing stance centred on the
    /// origin); its errors are wrapped under the key `plan`. `None` without a plan.
    pub fn footstep_plan(
        &self,
        robot: &crate::RobotConfig,
        model: &crate::Model,
    ) -> Result<Option<crate::footstep_plan::Plan>, ConfigError> {
        Ok(self.footstep_plan_with_warnings(robot, model)?.map(|(plan, _)| plan))
    }

    /// [`Scenario::footstep_plan`] with the warnings of reading the plan
    /// ([`crate::footstep_plan::Plan::load`]).
    pub fn footstep_plan_with_warnings(
        &self,
        robot: &crate::RobotConfig,
        model: &crate::Model,
    ) -> Result<Option<(crate::footstep_plan::Plan, Vec<String>)>, ConfigError> {
        let Some(plan) = &self.plan else { return Ok(None) };
        let path = self.source.parent().unwrap_or(Path::new(".")).join(plan);
        let (plan, warnings) = crate::footstep_plan::Plan::load(&path, model, robot)
            .map_err(|e| ConfigError::new(self.source.display().to_string(), "plan", e.to_string()))?;
        if self.on_command() {
            let file = self.source.display().to_string();
            if plan.contacts.len() != 2 {
                return Err(ConfigError::new(
                    &file,
                    "plan",
                    format!(
                        "{}: {} contacts; a walk on command ([[command]] or live_commands) takes only its initial stance and gait from the plan (2 contacts)",
                        plan.source.display(),
                        plan.contacts.len()
                    ),
                ));
            }
            robot.walk_command.check_commands(&file, &self.command, self.duration)?;
        }
        if let Some(scene) = self.scene.as_ref().filter(|s| s.kind == SceneKind::Stairs) {
            scene
                .check_on_treads(&plan, robot)
                .map_err(|e| ConfigError::new(self.source.display().to_string(), "plan", e.to_string()))?;
        }
        Ok(Some((plan, warnings)))
    }

    /// For `hal = "iob"`: the library's path and the iob joint index of each model joint,
    /// checked against `model` (library present, every model joint mapped once). `None` for
    /// other backends.
    pub fn iob_setup(&self, robot: &crate::RobotConfig, model: &crate::Model) -> Result<Option<IobSetup>, ConfigError> {
        let Some(iob) = self.iob.as_ref().filter(|_| self.hal == HalBackend::Iob) else { return Ok(None) };
        let file = self.source.display().to_string();
        let library = self.source.parent().unwrap_or(Path::new(".")).join(&iob.library);
        if !library.is_file() {
            return Err(ConfigError::new(&file, "iob.library", format!("{} is not a file", library.display())));
        }
        // An absolute path: `dlopen` searches the library path, not the working directory, for
        // a bare file name.
        let library = library.canonicalize().unwrap_or(library);
        let indices = match &iob.joint_map {
            Some(map) => crate::RobotConfig::iob_joint_indices(model, map, &file, "iob.joint_map")?,
            None => {
                let robot_file = robot.source.display().to_string();
                if robot.iob.joint_map.is_empty() {
                    return Err(ConfigError::new(
                        &file,
                        "iob.joint_map",
                        format!("missing, and the robot configuration {robot_file} has no [iob] joint_map"),
                    ));
                }
                crate::RobotConfig::iob_joint_indices(model, &robot.iob.joint_map, &robot_file, "iob.joint_map")?
            }
        };
        let n = indices.len();
        if !matches!(iob.signal_success, 0 | 1) {
            return Err(ConfigError::new(
                &file,
                "iob.signal_success",
                "must be 0 (hrpsys's execution context) or 1 (iob.h)",
            ));
        }
        for (key, gains) in [("iob.pgain", &iob.pgain), ("iob.dgain", &iob.dgain)] {
            if !gains.is_empty() && gains.len() != n {
                return Err(ConfigError::new(
                    &file,
                    key,
                    format!("{} gains for {n} iob joints (one per iob id, or none)", gains.len()),
                ));
            }
            if let Some(i) = gains.iter().position(|g| !(g.is_finite() && *g >= 0.0)) {
                return Err(ConfigError::new(&file, format!("{key}[{i}]"), "must be finite and >= 0"));
            }
        }
        if iob.pgain.is_empty() != iob.dgain.is_empty() {
            return Err(ConfigError::new(&file, "iob.dgain", "pgain and dgain are given together or not at all"));
        }
        if !(0.0..=60.0).contains(&iob.gain_ramp_s) {
            return Err(ConfigError::new(&file, "iob.gain_ramp_s", "must be in [0, 60] s"));
        }
        if !(CONTROL_PERIOD_S..=5.0).contains(&iob.status_period_s) {
            return Err(ConfigError::new(&file, "iob.status_period_s", "must be in [0.005, 5] s"));
        }
        if !(20.0..=150.0).contains(&iob.max_driver_temperature) {
            return Err(ConfigError::new(&file, "iob.max_driver_temperature", "must be in [20, 150] deg C"));
        }
        let calibration = match &iob.calibration {
            Some(path) => {
                let path = self.source.parent().unwrap_or(Path::new(".")).join(path);
                Some(
                    crate::calibration::Calibration::from_file(&path)
                        .map_err(|e| ConfigError::new(&file, "iob.calibration", format!("{}: {e}", path.display())))?,
                )
            }
            None => None,
        };
        Ok(Some(IobSetup { library, joint_of_iob: indices, iob: iob.clone(), calibration }))
    }

    /// Number of control cycles of the run.
    pub fn cycles(&self) -> u64 {
        (self.duration / CONTROL_PERIOD_S).round() as u64
    }

    /// The robot configuration file this scenario uses.
    pub fn robot_config_path(&self) -> Option<PathBuf> {
        self.robot.as_ref().map(|r| self.source.parent().unwrap_or(Path::new(".")).join(r))
    }

    /// Loads the robot configuration this scenario uses.
    pub fn robot_config(&self) -> Result<crate::RobotConfig, ConfigError> {
        match self.robot_config_path() {
            Some(path) => crate::RobotConfig::from_file(&path)
                .map_err(|e| ConfigError::new(self.source.display().to_string(), "robot", e.to_string())),
            None => crate::RobotConfig::hrp4c_defaults(),
        }
    }

    /// The stabilizer's parameters for this run: the robot configuration's `[stabilizer]`
    /// section with this scenario's `[tuning]` applied.
    pub fn stabilizer_config(
        &self,
        robot: &crate::RobotConfig,
    ) -> Result<crate::stabilizer::StabilizerConfig, ConfigError> {
        match &self.tuning {
            Some(t) => robot.stabilizer.with_overrides(t, &self.source.display().to_string(), "tuning"),
            None => Ok(robot.stabilizer),
        }
    }

    /// The generator's name as written in scenario files.
    pub fn generator_name(&self) -> &'static str {
        match self.generator {
            Generator::Lmpc => "lmpc",
            Generator::FootGuided => "foot-guided",
            Generator::Vhip => "vhip",
        }
    }

    /// The stabilizer's name as written in scenario files.
    pub fn stabilizer_name(&self) -> &'static str {
        match self.stabilizer {
            Stabilizer::Dcm => "dcm",
            Stabilizer::Vhip => "vhip",
            Stabilizer::None => "none",
        }
    }

    /// The mode's name as written in scenario files.
    pub fn mode_name(&self) -> &'static str {
        match self.mode {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> ConfigError {
        Scenario::from_str(text, "s.toml").unwrap_err()
    }

    const BASE: &str = "name = \"t\"\nduration = 2.0\nmode = \"lockstep\"\n";

    #[test]
    fn a_minimal_scenario_takes_the_defaults() {
        let s = Scenario::from_str(BASE, "s.toml").unwrap();
        assert_eq!(s.stabilizer, Stabilizer::None);
        assert_eq!(s.rt.clock, Clock::Hal);
        assert_eq!(s.cycles(), 400);
    }

    #[test]
    fn bad_toml_is_refused_with_the_line() {
        let e = err("name = \"t\nduration = 2");
        assert!(e.message.contains("line"), "{e}");
    }

    #[test]
    fn an_unknown_key_is_refused_by_name() {
        let e = err(&format!("{BASE}durration = 3\n"));
        assert_eq!(e.key, "durration");
        assert!(e.message.contains("unknown field"), "{e}");
        let e = err(&format!("{BASE}[faults]\nkill_worker = 1.0\n"));
        assert_eq!(e.key, "faults.kill_worker", "{e}");
    }

    #[test]
    fn a_wrong_type_is_refused_by_key() {
        let e = err("name = \"t\"\nduration = \"long\"\nmode = \"lockstep\"\n");
        assert_eq!(e.key, "duration", "{e}");
        let e = err("name = \"t\"\nduration = 1.0\nmode = \"fast\"\n");
        assert_eq!(e.key, "mode", "{e}");
        assert!(e.message.contains("lockstep"), "the allowed values are listed: {e}");
    }

    #[test]
    fn an_out_of_range_value_is_refused_with_the_range() {
        let e = err("name = \"t\"\nduration = -1.0\nmode = \"lockstep\"\n");
        assert_eq!(e.key, "duration");
        assert!(e.message.contains("[0.005, 3600]"), "{e}");
        let e = err(&format!("{BASE}[faults]\nkill_worker_at = 5.0\n"));
        assert_eq!(e.key, "faults.kill_worker_at");
        let e = err(&format!("{BASE}[sensors]\ndropout_probability = 0.9\n"));
        assert_eq!(e.key, "sensors.dropout_probability");
    }

    #[test]
    fn a_nan_is_refused() {
        let e = err("name = \"t\"\nduration = nan\nmode = \"lockstep\"\n");
        assert_eq!(e.key, "duration", "{e}");
    }

    #[test]
    fn the_robustness_keys_are_range_checked_with_their_key() {
        let base = "name = \"s\"\nduration = 1.0\nmode = \"lockstep\"\n";
        for (section, key) in [
            ("[model_error]\nservo_stiffness_scale = 25.0\n", "model_error.servo_stiffness_scale"),
            ("[model_error]\nservo_damping_scale = 0.1\n", "model_error.servo_damping_scale"),
            ("[scene]\nfriction = 0.05\n", "scene.friction"),
            ("[scene]\nground_tilt = [0.0, 0.06]\n", "scene.ground_tilt[1]"),
            ("[sensors]\nft_bias_rate = [0.0, 0.0, 11.0, 0.0, 0.0, 0.0]\n", "sensors.ft_bias_rate[2]"),
            ("[sensors]\nimu_gyro_bias_rate = [0.02, 0.0, 0.0]\n", "sensors.imu_gyro_bias_rate[0]"),
        ] {
            let e = Scenario::from_str(&format!("{base}{section}"), "s.toml").unwrap_err();
            assert_eq!(e.key, key, "{e}");
        }
        // In range: a flat scene (the default kind) with friction and a 2 degree tilt.
        let s = Scenario::from_str(&format!("{base}[scene]\nfriction = 0.5\nground_tilt = [0.0, 0.035]\n"), "s.toml")
            .unwrap();
        let scene = s.scene.unwrap();
        assert_eq!((scene.kind, scene.friction, scene.ground_tilt), (SceneKind::Flat, Some(0.5), [0.0, 0.035]));
    }
}
