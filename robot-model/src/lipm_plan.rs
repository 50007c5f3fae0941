//! Plans of a lipm_walking_controller configuration, read as they are (docs/walking.md, "Plans").
//!
//! That controller's YAML configuration (`etc/LIPMWalking.in.yaml`) holds its plans under
//! `plans.<robot>.<name>`: timing keys, `contacts` (each a `pose` with a `translation` and an
//! optional `rotation`, a `surface`, an optional `ref_vel` and `swing`), `mpc.weights`, and for
//! its `custom_*` plans a `step_length` with only the initial stance. A plan is named
//! `FILE.yaml#robot/name`. The mapping to this project's plan ([`crate::footstep_plan::Plan`]):
//! * `surface`: the robot configuration's sole frames (`LeftFootCenter`, `RightFootCenter` for
//!   HRP-4C) give the foot; `pose.translation` the sole centre;
//! * `pose.rotation`: 9 numbers, row-major, in SpaceVecAlg's convention (the transpose of the
//!   sole-to-world rotation; `RotZ(a)` is `[cos a, sin a, 0, -sin a, cos a, 0, 0, 0, 1]`), or 3
//!   (roll, pitch, yaw); contacts must be flat, the yaw is kept;
//! * every other key has the same name, meaning and units as in this project's plans; the file's
//!   top-level `mpc.weights` apply to plans without their own, as in that controller;
//! * a robot section with `base: other` takes the other robot's plans, the section's own keys
//!   overriding them key by key (that controller's convention);
//! * `custom_forward`, `custom_backward`, `custom_lateral`: generated, the direction from the name
//!   (sideways towards the first contact's foot, which swings first); the file gives no distance,
//!   so [`CUSTOM_DISTANCE_M`] ([`CUSTOM_LATERAL_DISTANCE_M`] sideways) is walked, with a warning;
//! * `robot_models.<robot>.sole`: ignored, the robot model's soles are used; a warning says so
//!   when the sizes differ by more than a millimetre.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_yaml_ng::{Mapping, Value};

use crate::config::{ConfigError, RobotConfig};
use crate::footstep_plan::{Contact, Direction, Foot, MpcSection, Plan, SwingOverrides};

/// Distance walked by a `custom_forward` or `custom_backward` plan, which gives none [m].
pub const CUSTOM_DISTANCE_M: f64 = 1.0;
/// Distance walked by a `custom_lateral` plan [m].
pub const CUSTOM_LATERAL_DISTANCE_M: f64 = 0.3;

/// `FILE#robot/name`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlanRef {
    /// The YAML file.
    pub file: PathBuf,
    /// Robot section of `plans`.
    pub robot: String,
    /// Plan name.
    pub name: String,
}

impl PlanRef {
    /// `Some` for a path `FILE.yaml#robot/name` (or `.yml`), `None` for any other path.
    pub fn parse(path: &Path) -> Option<Self> {
        let text = path.to_str()?;
        let (file, fragment) = text.rsplit_once('#')?;
        let (robot, name) = fragment.split_once('/')?;
        let yaml = file.ends_with(".yaml") || file.ends_with(".yml");
        yaml.then(|| Self { file: PathBuf::from(file), robot: robot.to_string(), name: name.to_string() })
    }
}

/// One contact of that format.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LipmContact {
    pose: LipmPose,
    surface: String,
    #[serde(default)]
    ref_vel: Option<[f64; 3]>,
    #[serde(default)]
    swing: Option<SwingOverrides>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LipmPose {
    translation: [f64; 3],
    #[serde(default)]
    rotation: Option<Vec<f64>>,
}

/// A plan of that format, every key optional but the contacts.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LipmPlan {
    com_height: Option<f64>,
    double_support_duration: Option<f64>,
    single_support_duration: Option<f64>,
    init_dsp_duration: Option<f64>,
    final_dsp_duration: Option<f64>,
    swing_height: Option<f64>,
    landing_duration: Option<f64>,
    takeoff_duration: Option<f64>,
    landing_pitch: Option<f64>,
    takeoff_pitch: Option<f64>,
    takeoff_offset: Option<[f64; 3]>,
    torso_pitch: Option<f64>,
    step_length: Option<f64>,
    mpc: Option<MpcSection>,
    contacts: Vec<Value>,
}

/// The yaw of a flat `rotation` (module documentation), or why it is refused.
fn yaw_of_rotation(r: &[f64]) -> Result<f64, String> {
    let flat = |v: &[f64]| v.iter().all(|x| x.abs() < 1e-6);
    match r.len() {
        3 => {
            if !flat(&r[..2]) {
                return Err(format!("roll {} and pitch {}: contacts are flat (allowed within 1e-6 rad)", r[0], r[1]));
            }
            Ok(r[2])
        }
        9 => {
            let (c, s) = (r[0], r[1]);
            let orthonormal = (c * c + s * s - 1.0).abs() < 1e-4
                && (r[3] + s).abs() < 1e-4
                && (r[4] - c).abs() < 1e-4
                && (r[8] - 1.0).abs() < 1e-6;
            if !orthonormal || !flat(&[r[2], r[5], r[6], r[7]]) {
                return Err("not a flat rotation about z (contacts are flat)".into());
            }
            Ok(s.atan2(c))
        }
        n => Err(format!("{n} numbers: give 9 (a rotation matrix, row-major) or 3 (roll, pitch, yaw)")),
    }
}

fn get<'a>(map: &'a Mapping, key: &str) -> Option<&'a Value> {
    map.get(Value::String(key.to_string()))
}

/// Reads plan `r` of a lipm_walking_controller YAML configuration for the soles of `config`:
/// the plan (not yet generated or checked: [`Plan::load`] does that) and the warnings.
pub fn load(r: &PlanRef, config: &RobotConfig) -> Result<(Plan, Vec<String>), ConfigError> {
    let file = r.file.display().to_string();
    let text =
        std::fs::read_to_string(&r.file).map_err(|e| ConfigError::new(&file, "", format!("cannot read: {e}")))?;
    let root: Value = serde_yaml_ng::from_str(&text).map_err(|e| ConfigError::new(&file, "", e.to_string()))?;
    let section = format!("plans.{}", r.robot);
    let plans = root
        .get("plans")
        .and_then(Value::as_mapping)
        .ok_or_else(|| ConfigError::new(&file, "plans", "missing: not a lipm_walking_controller configuration"))?;
    let robots: Vec<String> = plans.keys().filter_map(|k| k.as_str().map(str::to_string)).collect();
    let robot = plans.get(r.robot.as_str()).and_then(Value::as_mapping).ok_or_else(|| {
        ConfigError::new(&file, &section, format!("no robot {:?}: the file has {}", r.robot, robots.join(", ")))
    })?;
    // `base: other`: the other robot's plans, overridden key by key by this section's.
    let inherited = get(robot, "base").and_then(Value::as_str).and_then(|b| plans.get(b)).and_then(Value::as_mapping);
    let own = get(robot, &r.name).and_then(Value::as_mapping);
    let from_base = inherited.and_then(|b| get(b, &r.name)).and_then(Value::as_mapping);
    let key = format!("{section}.{}", r.name);
    let mut merged = match (from_base, own) {
        (None, None) => {
            let mut names: Vec<String> = robot
                .iter()
                .filter(|(_, v)| v.is_mapping())
                .filter_map(|(k, _)| k.as_str().map(str::to_string))
                .chain(inherited.into_iter().flat_map(|b| b.keys().filter_map(|k| k.as_str().map(str::to_string))))
                .collect();
            names.sort();
            names.dedup();
            return Err(ConfigError::new(
                &file,
                &key,
                format!("no plan {:?} for robot {:?}: it has {}", r.name, r.robot, names.join(", ")),
            ));
        }
        (base, own) => {
            let mut m = base.cloned().unwrap_or_default();
            for (k, v) in own.into_iter().flatten() {
                m.insert(k.clone(), v.clone());
            }
            m
        }
    };
    if get(&merged, "mpc").is_none() {
        if let Some(mpc) = root.get("mpc") {
            merged.insert(Value::String("mpc".into()), mpc.clone());
        }
    }
    let lipm: LipmPlan =
        serde_yaml_ng::from_value(Value::Mapping(merged)).map_err(|e| ConfigError::new(&file, &key, e.to_string()))?;
    let mut warnings = Vec::new();
    // The configuration's sole size is ignored in favour of the model's.
    if let Some(sole) = root.get("robot_models").and_then(|m| m.get(r.robot.as_str())).and_then(|m| m.get("sole")) {
        let half = |k: &str| sole.get(k).and_then(Value::as_f64);
        let model_length = 0.5 * (config.feet.sole_x[1] - config.feet.sole_x[0]);
        let model_width = 0.5 * (config.feet.left_sole_y[1] - config.feet.left_sole_y[0]);
        if let (Some(l), Some(w)) = (half("half_length"), half("half_width")) {
            if (l - model_length).abs() > 1e-3 || (w - model_width).abs() > 1e-3 {
                warnings.push(format!(
                    "{file}: robot_models.{}.sole (half length {l}, half width {w} m) is ignored: the robot model's soles are used (half length {model_length:.4}, half width {model_width:.4} m)",
                    r.robot
                ));
            }
        }
    }
    let mut contacts = Vec::with_capacity(lipm.contacts.len());
    for (k, value) in lipm.contacts.iter().enumerate() {
        let ckey = format!("{key}.contacts[{k}]");
        let c: LipmContact =
            serde_yaml_ng::from_value(value.clone()).map_err(|e| ConfigError::new(&file, &ckey, e.to_string()))?;
        let foot = if c.surface == config.feet.left_sole {
            Foot::Left
        } else if c.surface == config.feet.right_sole {
            Foot::Right
        } else {
            return Err(ConfigError::new(
                &file,
                format!("{ckey}.surface"),
                format!(
                    "unknown surface {:?}: allowed {:?} (left sole) or {:?} (right sole)",
                    c.surface, config.feet.left_sole, config.feet.right_sole
                ),
            ));
        };
        let yaw = match &c.pose.rotation {
            Some(rot) => {
                yaw_of_rotation(rot).map_err(|e| ConfigError::new(&file, format!("{ckey}.pose.rotation"), e))?
            }
            None => 0.0,
        };
        contacts.push(Contact {
            foot,
            position: c.pose.translation,
            yaw,
            rpy: None,
            ref_vel: c.ref_vel.unwrap_or([0.0; 3]),
            swing: c.swing,
        });
    }
    let mut plan = Plan {
        com_height: lipm.com_height.unwrap_or(crate::footstep_plan::DEFAULT_COM_HEIGHT),
        double_support_duration: lipm.double_support_duration.unwrap_or(0.2),
        single_support_duration: lipm.single_support_duration.unwrap_or(0.8),
        init_dsp_duration: lipm.init_dsp_duration.unwrap_or(0.6),
        final_dsp_duration: lipm.final_dsp_duration.unwrap_or(0.6),
        swing_height: lipm.swing_height.unwrap_or(0.04),
        torso_pitch: lipm.torso_pitch,
        takeoff_duration: lipm.takeoff_duration,
        landing_duration: lipm.landing_duration,
        takeoff_pitch: lipm.takeoff_pitch,
        landing_pitch: lipm.landing_pitch.unwrap_or(0.0),
        takeoff_offset: lipm.takeoff_offset.unwrap_or([0.0; 3]),
        mpc: lipm.mpc,
        step_length: lipm.step_length,
        direction: None,
        steps: None,
        distance: None,
        contacts,
        source: PathBuf::from(format!("{file}#{}/{}", r.robot, r.name)),
    };
    if plan.step_length.is_some() {
        let lateral = r.name.contains("lateral");
        plan.direction = Some(if r.name.contains("backward") {
            Direction::Backward
        } else if lateral {
            match plan.contacts.first().map(|c| c.foot) {
                Some(Foot::Right) => Direction::Right,
                _ => Direction::Left,
            }
        } else {
            Direction::Forward
        });
        let distance = if lateral { CUSTOM_LATERAL_DISTANCE_M } else { CUSTOM_DISTANCE_M };
        plan.distance = Some(distance);
        let towards = match plan.direction {
            Some(Direction::Backward) => "backward",
            Some(Direction::Left) => "to the left",
            Some(Direction::Right) => "to the right",
            _ => "forward",
        };
        warnings.push(format!(
            "{file}: {key} is generated from step_length and the file gives no distance: walking {distance} m {towards} \
             (a TOML plan with `step_length`, `direction` and `distance` or `steps` chooses)"
        ));
    }
    Ok((plan, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> RobotConfig {
        RobotConfig::hrp4c_defaults().unwrap()
    }

    fn write(text: &str) -> (tempdir::Dir, PathBuf) {
        let dir = tempdir::Dir::new();
        let path = dir.0.join("LIPMWalking.yaml");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    /// A scratch directory removed on drop.
    mod tempdir {
        pub struct Dir(pub std::path::PathBuf);
        impl Dir {
            pub fn new() -> Self {
                use std::sync::atomic::{AtomicU32, Ordering};
                static N: AtomicU32 = AtomicU32::new(0);
                let p = std::env::temp_dir().join(format!(
                    "lipm-plan-test-{}-{}",
                    std::process::id(),
                    N.fetch_add(1, Ordering::Relaxed)
                ));
                std::fs::create_dir_all(&p).unwrap();
                Self(p)
            }
        }
        impl Drop for Dir {
            fn drop(&mut self) {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
    }

    const FILE: &str = "
mpc:
  weights: {jerk: 1.0, vel: [10.0, 100.0], zmp: 1000.0}
robot_models:
  hrp4:
    sole: {half_length: 0.112, half_width: 0.065, friction: 0.7}
plans:
  hrp4:
    turn:
      swing_height: 0.05
      torso_pitch: 0.1
      contacts:
        - pose: {translation: [0.0, -0.09, 0.0]}
          surface: RightFootCenter
          swing: {takeoff_offset: [-0.03, 0.0, 0.0], takeoff_pitch: 0.6}
        - pose: {translation: [0.0, 0.09, 0.0]}
          surface: LeftFootCenter
        - pose:
            translation: [0.1, -0.1, 0.0]
            rotation: [0.980067, -0.198669, 0, 0.198669, 0.980067, 0, 0, 0, 1]
          ref_vel: [0.1, 0.0, 0.0]
          surface: RightFootCenter
    custom_lateral:
      step_length: 0.1
      contacts:
        - pose: {translation: [0.0, -0.09, 0.0]}
          surface: RightFootCenter
        - pose: {translation: [0.0, 0.09, 0.0]}
          surface: LeftFootCenter
  hrp4cr:
    base: hrp4
    turn:
      com_height: 0.75
";

    #[test]
    fn a_plan_is_read_with_its_keys_rotations_and_the_files_mpc_weights() {
        let (_dir, path) = write(FILE);
        let r = PlanRef { file: path, robot: "hrp4".into(), name: "turn".into() };
        let (plan, warnings) = load(&r, &config()).unwrap();
        assert_eq!(plan.contacts.len(), 3);
        assert_eq!(plan.contacts[0].foot, Foot::Right);
        assert_eq!(plan.contacts[1].position, [0.0, 0.09, 0.0]);
        // SpaceVecAlg's RotZ(a) is the transpose: this matrix is a yaw of -0.2 rad.
        assert!((plan.contacts[2].yaw + 0.2).abs() < 1e-5, "{}", plan.contacts[2].yaw);
        assert_eq!(plan.contacts[2].ref_vel, [0.1, 0.0, 0.0]);
        assert_eq!(plan.contacts[0].swing.unwrap().takeoff_pitch, Some(0.6));
        assert_eq!((plan.swing_height, plan.torso_pitch), (0.05, Some(0.1)));
        assert_eq!(plan.com_height, crate::footstep_plan::DEFAULT_COM_HEIGHT);
        assert_eq!(plan.mpc.unwrap().weights.vel, [10.0, 100.0], "the file's mpc applies");
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].contains("robot_models.hrp4.sole") && warnings[0].contains("ignored"));
    }

    #[test]
    fn a_robot_section_with_a_base_inherits_and_overrides_its_plans() {
        let (_dir, path) = write(FILE);
        let r = PlanRef { file: path, robot: "hrp4cr".into(), name: "turn".into() };
        let (plan, _) = load(&r, &config()).unwrap();
        assert_eq!((plan.com_height, plan.swing_height, plan.contacts.len()), (0.75, 0.05, 3));
    }

    #[test]
    fn a_custom_plan_is_generated_sideways_towards_its_first_foot() {
        let (_dir, path) = write(FILE);
        let r = PlanRef { file: path, robot: "hrp4".into(), name: "custom_lateral".into() };
        let (plan, warnings) = load(&r, &config()).unwrap();
        assert_eq!((plan.direction, plan.distance, plan.step_length), (Some(Direction::Right), Some(0.3), Some(0.1)));
        assert!(warnings.iter().any(|w| w.contains("no distance")), "{warnings:?}");
    }

    #[test]
    fn bad_references_name_the_key() {
        let (_dir, path) = write(FILE);
        let bad = |robot: &str, name: &str| {
            load(&PlanRef { file: path.clone(), robot: robot.into(), name: name.into() }, &config()).unwrap_err()
        };
        let e = bad("hrp4", "moonwalk");
        assert_eq!(e.key, "plans.hrp4.moonwalk");
        assert!(e.message.contains("custom_lateral, turn"), "{e}");
        let e = bad("hrp2", "turn");
        assert!(e.message.contains("no robot \"hrp2\"") && e.message.contains("hrp4, hrp4cr"), "{e}");
        let (_d2, other) = write(&FILE.replace("surface: LeftFootCenter", "surface: LeftHand"));
        let e = load(&PlanRef { file: other, robot: "hrp4".into(), name: "turn".into() }, &config()).unwrap_err();
        assert_eq!(e.key, "plans.hrp4.turn.contacts[1].surface", "{e}");
        assert!(e.message.contains("LeftHand") && e.message.contains("LeftFootCenter"), "{e}");
        let (_d3, tilted) = write(&FILE.replace("0, 0, 0, 1]", "0, 0.1, 0, 1]"));
        let e = load(&PlanRef { file: tilted, robot: "hrp4".into(), name: "turn".into() }, &config()).unwrap_err();
        assert_eq!(e.key, "plans.hrp4.turn.contacts[2].pose.rotation", "{e}");
        let (_d4, unknown) = write(&FILE.replace("torso_pitch: 0.1", "torso_pitch: 0.1\n      speed: 2"));
        let e = load(&PlanRef { file: unknown, robot: "hrp4".into(), name: "turn".into() }, &config()).unwrap_err();
        assert!(e.message.contains("speed"), "{e}");
    }

    #[test]
    fn only_yaml_fragments_are_lipm_references() {
        let r = PlanRef::parse(Path::new("etc/LIPMWalking.yaml#hrp4/comanoid_airbus_staircase")).unwrap();
        assert_eq!(
            (r.file, r.robot.as_str(), r.name.as_str()),
            (PathBuf::from("etc/LIPMWalking.yaml"), "hrp4", "comanoid_airbus_staircase")
        );
        assert!(PlanRef::parse(Path::new("plans/walk.toml")).is_none());
        assert!(PlanRef::parse(Path::new("plans/walk.toml#hrp4/x")).is_none());
    }
}
