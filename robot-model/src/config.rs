//! The robot configuration file (TOML) beside the model, and the error type every configuration
//! file of the stack uses: it names the file, the key and the allowed range.
//!
//! # Examples
//!
//! ```
//! let cfg = robot_model::RobotConfig::hrp4c_defaults().unwrap();
//! assert_eq!(cfg.feet.left_sole, "LeftFootCenter");
//! ```

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::model::{Model, ModelError};

/// A configuration value refused: the file, the key (dotted path) and why.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The file.
    pub file: String,
    /// The key, as a dotted path (`sensors.latency_cycles`); empty when the file itself is bad.
    pub key: String,
    /// What is wrong, with the allowed range where there is one.
    pub message: String,
}

impl ConfigError {
    /// An error about `key` of `file`.
    pub fn new(file: impl Into<String>, key: impl Into<String>, message: impl Into<String>) -> Self {
        Self { file: file.into(), key: key.into(), message: message.into() }
    }

    /// Converts a TOML parse or type error, locating the key from the error's span.
    pub fn from_toml(file: &str, text: &str, err: &toml::de::Error) -> Self {
        let message = err.message().trim().to_string();
        let Some(span) = err.span() else {
            return Self::new(file, "", message);
        };
        let line_no = text[..span.start.min(text.len())].matches('\n').count() + 1;
        let line_start = text[..span.start.min(text.len())].rfind('\n').map_or(0, |i| i + 1);
        let line = text[line_start..].lines().next().unwrap_or("");
        // The innermost table header above the line gives the key's table.
        let table = text[..line_start]
            .lines()
            .rev()
            .find_map(|l| {
                let l = l.trim();
                l.starts_with('[').then(|| l.trim_matches(|c| c == '[' || c == ']').trim().to_string())
            })
            .unwrap_or_default();
        let key = match line.split_once('=') {
            Some((k, _)) if !line.trim_start().starts_with('[') => {
                let k = k.trim().trim_matches('"');
                if table.is_empty() {
                    k.to_string()
                } else {
                    format!("{table}.{k}")
                }
            }
            _ => table,
        };
        Self::new(file, key, format!("line {line_no}: {message}"))
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.file, self.message)
        } else {
            write!(f, "{}: key `{}`: {}", self.file, self.key, self.message)
        }
    }
}

impl std::error::Error for ConfigError {}

/// Checks that `value` lies in `[lo, hi]` (and is finite).
pub fn check_range(file: &str, key: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<(), ConfigError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(ConfigError::new(
            file,
            key,
            format!("{value} is out of range: allowed [{lo}, {hi}] {unit}").trim_end().to_string(),
        ))
    }
}

/// Sole surfaces and their rectangles.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeetConfig {
    /// Frame (link) at the centre of the left sole, on the sole plane.
    pub left_sole: String,
    /// Frame (link) at the centre of the right sole.
    pub right_sole: String,
    /// Extent of both soles along their x axis, `[min, max]` [m].
    pub sole_x: [f64; 2],
    /// Extent of the left sole along its y axis, `[min, max]` [m].
    pub left_sole_y: [f64; 2],
    /// Extent of the right sole along its y axis, `[min, max]` [m].
    pub right_sole_y: [f64; 2],
}

impl FeetConfig {
    /// Extent of `foot`'s sole along its y axis, `[min, max]` [m].
    pub fn sole_y(&self, foot: crate::footstep_plan::Foot) -> [f64; 2] {
        match foot {
            crate::footstep_plan::Foot::Left => self.left_sole_y,
            crate::footstep_plan::Foot::Right => self.right_sole_y,
        }
    }
}

/// Sensor frames.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsConfig {
    /// Frame of the left ankle force/torque sensor.
    pub left_force_sensor: String,
    /// Frame of the right ankle force/torque sensor.
    pub right_force_sensor: String,
    /// Frame of the waist IMU.
    pub imu: String,
}

/// Real-time settings of the processes.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtConfig {
    /// Core the rt-loop is pinned to.
    pub core: usize,
    /// SCHED_FIFO priority of the rt-loop (1..=99).
    pub priority: i32,
    /// Core the pattern worker is pinned to.
    pub worker_core: usize,
    /// Nice value of the pattern worker (0..=19): it runs below the rt-loop.
    pub worker_nice: i32,
    /// SCHED_FIFO priority of the HAL in real-time mode (1..=99); above the rt-loop, as the
    /// robot's I/O thread is.
    pub hal_priority: i32,
}

/// Safety limits of the HAL's command filter and the rt-loop's sensor watchdog (docs/design.md §7, §4).
/// Every key is optional; the defaults are the values below.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// HAL: control periods without a new command after which the HAL reports that it holds the
    /// last safe posture (1..=200). It holds that posture from the first missing command anyway.
    pub stale_command_cycles: u32,
    /// rt-loop: consecutive faulty sensor cycles (frame missing for more than 1.5 periods,
    /// rejected, or frozen) after which it enters safe mode: stops following the preview and
    /// balances over the current support (1..=1000).
    pub sensor_fault_limit: u32,
    /// rt-loop: consecutive bit-identical measurement frames that count as a frozen stream, from
    /// the second one on (2..=100). Analog F/T and gyro readings carry noise, so two identical
    /// frames in a row are a stuck driver.
    pub frozen_frames: u32,
    /// rt-loop: a frame whose force sensor reads more than this multiple of the robot's weight
    /// is a spike and rejected (1.5..=20).
    pub max_foot_force_ratio: f64,
    /// rt-loop: largest plausible gyro rate [rad/s] (0.5..=50).
    pub max_gyro_rate: f64,
    /// rt-loop: largest plausible accelerometer reading [m/s^2] (10..=1000).
    pub max_acceleration: f64,
    /// rt-loop: an encoder that moved faster than this multiple of the joint's velocity limit
    /// since the last accepted frame is a spike (1..=20).
    pub max_encoder_speed_ratio: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            stale_command_cycles: 4,
            sensor_fault_limit: 5,
            frozen_frames: 3,
            max_foot_force_ratio: 5.0,
            max_gyro_rate: 10.0,
            max_acceleration: 200.0,
            max_encoder_speed_ratio: 3.0,
        }
    }
}

impl SafetyConfig {
    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        check_range(file, "safety.stale_command_cycles", f64::from(self.stale_command_cycles), 1.0, 200.0, "cycles")?;
        check_range(file, "safety.sensor_fault_limit", f64::from(self.sensor_fault_limit), 1.0, 1000.0, "cycles")?;
        check_range(file, "safety.frozen_frames", f64::from(self.frozen_frames), 2.0, 100.0, "frames")?;
        check_range(file, "safety.max_foot_force_ratio", self.max_foot_force_ratio, 1.5, 20.0, "")?;
        check_range(file, "safety.max_gyro_rate", self.max_gyro_rate, 0.5, 50.0, "rad/s")?;
        check_range(file, "safety.max_acceleration", self.max_acceleration, 10.0, 1000.0, "m/s^2")?;
        check_range(file, "safety.max_encoder_speed_ratio", self.max_encoder_speed_ratio, 1.0, 20.0, "")
    }
}

/// `[iob]` of the robot configuration: how the vendor's I/O library numbers joints and sensors.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IobConfig {
    /// Model joint name of each iob joint id, in id order (`""` for an iob joint the model does
    /// not have: the HAL holds it where it was at servo-on). A scenario's `[iob] joint_map`
    /// replaces it.
    pub joint_map: Vec<String>,
    /// iob force sensor ids of the `[left, right]` ankle sensors.
    pub force_sensors: [i32; 2],
    /// iob id of the waist gyro, accelerometer and attitude sensor.
    pub imu: i32,
}

impl Default for IobConfig {
    fn default() -> Self {
        Self { joint_map: Vec::new(), force_sensors: [0, 1], imu: 0 }
    }
}

/// Servo parameters of a group of joints (matched by name prefix).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoGroup {
    /// Joint name prefixes of the group (`"L_HIP"` matches `L_HIP_Y`, `L_HIP_R`, `L_HIP_P`).
    pub prefixes: Vec<String>,
    /// Position gain [N m/rad].
    pub kp: f64,
    /// Velocity gain [N m s/rad].
    pub kv: f64,
    /// Reflected rotor inertia [kg m^2].
    pub armature: f64,
}

/// How the simulated servo drivers follow the joint reference, which arrives once per control
/// period, between two periods (docs/simulation.md).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CommandInterpolation {
    /// The new reference at once, held for the period (a zero-order hold): a stiff servo turns
    /// every period's step of the reference into a torque step.
    #[default]
    Step,
    /// A linear ramp from the reference in force to the new one over the period (a first-order
    /// hold, as a drive interpolating its setpoints): smooth, one period behind the stack's
    /// reference instead of half a period.
    Linear,
    /// The new reference, advanced over the period at the velocity of the last two (a drive
    /// given a position and a velocity reference): smooth, and no later than a step.
    Velocity,
}

/// The friction cone MuJoCo's constraint solver uses for every contact (docs/simulation.md).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrictionCone {
    /// Four facets per contact (MuJoCo's default): cheaper, and anisotropic (more friction
    /// along the diagonals).
    #[default]
    Pyramidal,
    /// The Coulomb cone itself; with `impratio` well above 1, a loaded foot below its friction
    /// limit holds instead of creeping.
    Elliptic,
}

impl FrictionCone {
    /// The name MuJoCo's `<option cone>` takes.
    pub fn mjcf_name(self) -> &'static str {
        match self {
            Self::Pyramidal => "pyramidal",
            Self::Elliptic => "elliptic",
        }
    }
}

/// Parameters of the physics simulation of the robot (the loopback HAL).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationConfig {
    /// Physics time step [s]; the 5 ms control period must be a multiple of it.
    pub timestep: f64,
    /// Constraint solver iterations.
    pub solver_iterations: u32,
    /// Sliding friction coefficient of the feet and the scene.
    pub friction: f64,
    /// The contacts' friction cone ([`FrictionCone`]; absent: MuJoCo's default, pyramidal).
    #[serde(default)]
    pub friction_cone: FrictionCone,
    /// MuJoCo's `impratio`: how much stiffer than the normal force the friction force reacts to
    /// a slip (1 to 1000; absent: MuJoCo's default, 1, with which a loaded foot creeps on the
    /// soft contact model).
    #[serde(default = "default_impratio")]
    pub impratio: f64,
    /// MuJoCo `solref` of the foot contacts: time constant [s], damping ratio.
    pub foot_solref: [f64; 2],
    /// MuJoCo `solimp` of the foot contacts: dmin, dmax, width [m].
    pub foot_solimp: [f64; 3],
    /// Viscous joint damping [N m s/rad].
    pub joint_damping: f64,
    /// Torque limit of joints whose URDF gives none [N m].
    pub default_torque_limit: f64,
    /// Delay between a command reaching the HAL and the servos applying it [s].
    pub servo_delay: f64,
    /// How the simulated servo drivers follow the reference between two control periods
    /// ([`CommandInterpolation`]).
    #[serde(default)]
    pub command_interpolation: CommandInterpolation,
    /// Servo gains and armature of joints no group matches.
    pub default_servo: ServoGroup,
    /// Servo groups, first match wins.
    #[serde(default)]
    pub servo_groups: Vec<ServoGroup>,
}

fn default_impratio() -> f64 {
    1.0
}

impl SimulationConfig {
    fn group(&self, joint: &str) -> &ServoGroup {
        self.servo_groups
            .iter()
            .find(|g| g.prefixes.iter().any(|p| joint.starts_with(p.as_str())))
            .unwrap_or(&self.default_servo)
    }

    /// Position and velocity gains of a joint's servo.
    pub fn servo_gains(&self, joint: &str) -> (f64, f64) {
        let g = self.group(joint);
        (g.kp, g.kv)
    }

    /// Armature of a joint [kg m^2].
    pub fn armature(&self, joint: &str) -> f64 {
        self.group(joint).armature
    }
}

/// The robot configuration: what is robot-specific, beside the model file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Path of the URDF model, relative to the configuration file.
    pub model: PathBuf,
    /// Sole surfaces.
    pub feet: FeetConfig,
    /// Sensor frames.
    pub sensors: SensorsConfig,
    /// Initial posture (half-sitting) by joint name [rad]; joints not listed are at 0.
    pub half_sitting: BTreeMap<String, f64>,
    /// Real-time settings.
    pub rt: RtConfig,
    /// Physics simulation of the robot.
    pub simulation: SimulationConfig,
    /// Gains and limits of the rt-loop's stabilizer (every key optional, HRP-4 defaults).
    #[serde(default)]
    pub stabilizer: crate::stabilizer::StabilizerConfig,
    /// Safety filter and sensor watchdog limits (every key optional).
    #[serde(default)]
    pub safety: SafetyConfig,
    /// How the real robot's I/O library numbers joints and sensors.
    #[serde(default)]
    pub iob: IobConfig,
    /// Limits of a walk on command (every key optional).
    #[serde(default)]
    pub walk_command: crate::walk_command::WalkCommandConfig,
    /// The file the configuration was read from (set by the loader).
    #[serde(skip)]
    pub source: PathBuf,
}

/// The shipped HRP-4C configuration, embedded so that tools work from any directory.
const HRP4C_CONFIG: &str = include_str!("../models/hrp4c/robot.toml");
/// The shipped HRP-4C model.
const HRP4C_URDF: &str = include_str!("../models/hrp4c/hrp4c.urdf");

/// Path of the shipped HRP-4C configuration in the source tree.
pub fn hrp4c_config_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/hrp4c/robot.toml")
}

impl RobotConfig {
    /// Reads and checks a robot configuration file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| ConfigError::new(&file, "", format!("cannot read: {e}")))?;
        let mut cfg = Self::from_str(&text, &file)?;
        cfg.source = path.to_path_buf();
        Ok(cfg)
    }

    /// The shipped HRP-4C configuration.
    pub fn hrp4c_defaults() -> Result<Self, ConfigError> {
        let mut cfg = Self::from_str(HRP4C_CONFIG, "hrp4c/robot.toml")?;
        cfg.source = hrp4c_config_path();
        Ok(cfg)
    }

    fn from_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::from_toml(file, text, &e))?;
        check_range(file, "rt.priority", f64::from(cfg.rt.priority), 1.0, 99.0, "")?;
        check_range(file, "rt.hal_priority", f64::from(cfg.rt.hal_priority), 1.0, 99.0, "")?;
        check_range(file, "rt.worker_nice", f64::from(cfg.rt.worker_nice), 0.0, 19.0, "")?;
        cfg.stabilizer.validate(file, "stabilizer")?;
        cfg.safety.validate(file)?;
        cfg.walk_command.validate(file)?;
        check_range(file, "simulation.servo_delay", cfg.simulation.servo_delay, 0.0, 0.05, "s")?;
        check_range(file, "simulation.impratio", cfg.simulation.impratio, 1.0, 1000.0, "")?;
        for (key, [lo, hi]) in [
            ("feet.sole_x", cfg.feet.sole_x),
            ("feet.left_sole_y", cfg.feet.left_sole_y),
            ("feet.right_sole_y", cfg.feet.right_sole_y),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo < hi && hi - lo <= 1.0) {
                return Err(ConfigError::new(
                    file,
                    key,
                    format!("[{lo}, {hi}] must be an interval [min, max] no longer than 1 m"),
                ));
            }
        }
        for (name, value) in &cfg.half_sitting {
            check_range(
                file,
                &format!("half_sitting.{name}"),
                *value,
                -std::f64::consts::PI,
                std::f64::consts::PI,
                "rad",
            )?;
        }
        Ok(cfg)
    }

    /// The text of the URDF the configuration names (`model`, relative to the configuration's
    /// file; the embedded HRP-4C model for the shipped configuration when its file is not there),
    /// with the path it names in errors.
    pub fn model_urdf(&self) -> Result<(String, String), ConfigError> {
        if self.source == hrp4c_config_path() && !self.source.exists() {
            return Ok((HRP4C_URDF.to_string(), "hrp4c.urdf".to_string()));
        }
        let path = self.source.parent().unwrap_or(Path::new(".")).join(&self.model);
        let label = path.display().to_string();
        let text = std::fs::read_to_string(&path).map_err(|e| {
            let e = ModelError::Urdf(label.clone(), e.to_string());
            ConfigError::new(self.source.display().to_string(), "model", e.to_string())
        })?;
        Ok((text, label))
    }

    /// Loads the model the configuration names, and checks that every frame and joint the
    /// configuration names exists in it and that the half-sitting posture is within limits.
    pub fn load_model(&self) -> Result<Model, ConfigError> {
        let file = self.source.display().to_string();
        let (text, label) = self.model_urdf()?;
        let model = Model::from_urdf_str(&text, &label)
            .map_err(|e: ModelError| ConfigError::new(&file, "model", e.to_string()))?;
        for (key, frame) in [
            ("feet.left_sole", &self.feet.left_sole),
            ("feet.right_sole", &self.feet.right_sole),
            ("sensors.left_force_sensor", &self.sensors.left_force_sensor),
            ("sensors.right_force_sensor", &self.sensors.right_force_sensor),
            ("sensors.imu", &self.sensors.imu),
        ] {
            if model.link(frame).is_none() {
                return Err(ConfigError::new(&file, key, format!("no link or frame {frame:?} in the model")));
            }
        }
        for (name, value) in &self.half_sitting {
            let key = format!("half_sitting.{name}");
            let j = model
                .joint(name)
                .ok_or_else(|| ConfigError::new(&file, &key, "no actuated joint of that name in the model"))?;
            let joint = &model.joints[j];
            check_range(&file, &key, *value, joint.lower, joint.upper, "rad (the joint's limits)")?;
        }
        Ok(model)
    }

    /// Checks an iob joint map (model joint name per iob joint id, `""` for none) against
    /// `model`: every name exists, none twice, every model joint mapped. Returns the model joint
    /// index of each iob id. `file` and `key` name where the map came from.
    pub fn iob_joint_indices(
        model: &Model,
        map: &[String],
        file: &str,
        key: &str,
    ) -> Result<Vec<Option<usize>>, ConfigError> {
        let mut seen = vec![None; model.joint_count()];
        let mut indices = Vec::with_capacity(map.len());
        for (id, name) in map.iter().enumerate() {
            if name.is_empty() {
                indices.push(None);
                continue;
            }
            let j = model.joint(name).ok_or_else(|| {
                ConfigError::new(file, format!("{key}[{id}]"), format!("no actuated joint {name:?} in the model"))
            })?;
            if let Some(other) = seen[j] {
                return Err(ConfigError::new(
                    file,
                    format!("{key}[{id}]"),
                    format!("{name:?} is already iob joint {other}"),
                ));
            }
            seen[j] = Some(id);
            indices.push(Some(j));
        }
        if let Some(j) = seen.iter().position(Option::is_none) {
            return Err(ConfigError::new(
                file,
                key,
                format!(
                    "model joint {:?} has no iob joint id (every model joint must be mapped)",
                    model.joints[j].name
                ),
            ));
        }
        Ok(indices)
    }

    /// The half-sitting posture as a joint vector of `model`.
    pub fn half_sitting_posture(&self, model: &Model) -> Vec<f64> {
        let mut q = vec![0.0; model.joint_count()];
        for (name, value) in &self.half_sitting {
            if let Some(j) = model.joint(name) {
                q[j] = *value;
            }
        }
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_stabilizer_section_states_the_defaults() {
        let cfg = RobotConfig::hrp4c_defaults().unwrap();
        assert_eq!(cfg.stabilizer, crate::stabilizer::StabilizerConfig::default());
    }

    #[test]
    fn a_stabilizer_gain_out_of_range_is_refused_with_its_key() {
        let text = HRP4C_CONFIG.replace("kp = 5.0  ", "kp = -1.0 ");
        let e = RobotConfig::from_str(&text, "robot.toml").unwrap_err();
        assert_eq!(e.key, "stabilizer.dcm.kp", "{e}");
        assert!(e.message.contains("allowed [0, 50]"), "{e}");
    }

    #[test]
    fn the_shipped_configuration_loads_its_model() {
        let cfg = RobotConfig::hrp4c_defaults().unwrap();
        let model = cfg.load_model().unwrap();
        assert_eq!(model.joint_count(), 30);
        assert!((model.total_mass - 42.77).abs() < 0.01, "mass {}", model.total_mass);
    }

    #[test]
    fn an_unknown_key_is_refused_with_its_name() {
        let text = HRP4C_CONFIG.replace("[rt]", "[rt]\nspeed = 3");
        let err = RobotConfig::from_str(&text, "robot.toml").unwrap_err();
        assert_eq!(err.key, "rt.speed", "{err}");
        assert!(err.to_string().contains("unknown field"), "{err}");
    }

    #[test]
    fn an_out_of_range_priority_is_refused_with_the_range() {
        let text = HRP4C_CONFIG.replace("priority = 80", "priority = 120");
        let err = RobotConfig::from_str(&text, "robot.toml").unwrap_err();
        assert_eq!(err.key, "rt.priority");
        assert!(err.message.contains("[1, 99]"), "{err}");
    }

    #[test]
    fn a_wrong_type_names_the_key() {
        let text = HRP4C_CONFIG.replace("core = 1", "core = \"one\"");
        let err = RobotConfig::from_str(&text, "robot.toml").unwrap_err();
        assert_eq!(err.key, "rt.core", "{err}");
    }

    #[test]
    fn the_shipped_iob_joint_map_maps_every_model_joint_once() {
        let cfg = RobotConfig::hrp4c_defaults().unwrap();
        let model = cfg.load_model().unwrap();
        let ids = RobotConfig::iob_joint_indices(&model, &cfg.iob.joint_map, "robot.toml", "iob.joint_map").unwrap();
        assert_eq!(ids.len(), model.joint_count());
        assert!(ids.iter().enumerate().all(|(id, j)| *j == Some(id)), "the HRP-4C order is the model's");
    }

    #[test]
    fn an_iob_joint_map_naming_a_joint_twice_is_refused() {
        let cfg = RobotConfig::hrp4c_defaults().unwrap();
        let model = cfg.load_model().unwrap();
        let mut map = cfg.iob.joint_map.clone();
        map[3] = map[2].clone();
        let e = RobotConfig::iob_joint_indices(&model, &map, "r.toml", "iob.joint_map").unwrap_err();
        assert_eq!(e.key, "iob.joint_map[3]", "{e}");
        assert!(e.message.contains("already iob joint 2"), "{e}");
    }

    #[test]
    fn an_out_of_range_safety_limit_is_refused() {
        let text = HRP4C_CONFIG.replace("sensor_fault_limit = 5", "sensor_fault_limit = 0");
        let err = RobotConfig::from_str(&text, "robot.toml").unwrap_err();
        assert_eq!(err.key, "safety.sensor_fault_limit", "{err}");
    }
}
