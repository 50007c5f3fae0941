//! Footstep plans (DESIGN §9): the TOML format of the HRP-4 stair plans, and their validation
//! against the robot's reach.
//!
//! A plan is a list of contacts, alternating feet; the first two are the initial stance. Each
//! later contact is a step of one foot while the other (the previous contact) supports the
//! robot; it is checked in that support foot's frame against [`ReachLimits`] derived from the
//! model (leg length and stance), and its swing must clear both ends by [`SWING_CLEARANCE_M`].
//! Errors name the file, the key (`contact[k].position`, ...) and the allowed range.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Vector3};
use serde::Deserialize;

use crate::config::{check_range, ConfigError, RobotConfig};
use crate::kinematics::{forward_kinematics, Data};
use crate::Model;

/// Height the swing apex must keep above both of its contacts [m].
pub const SWING_CLEARANCE_M: f64 = 0.02;
/// How far the initial stance may be from the robot's standing stance [m].
pub const STANCE_TOLERANCE_M: f64 = 0.005;
/// Most contacts in a plan: about a step a second over the longest run (3600 s; the soak walks
/// back and forth for 1800 s).
pub const MAX_CONTACTS: usize = 4000;

/// Which foot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Foot {
    /// Left foot.
    Left,
    /// Right foot.
    Right,
}

impl Foot {
    /// Index in `[LEFT, RIGHT]` arrays.
    pub fn index(self) -> usize {
        match self {
            Self::Left => 0,
            Self::Right => 1,
        }
    }
}

/// `[contact.swing]`: per-step overrides of the plan's timing and swing height.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwingOverrides {
    /// Swing height of the step landing on this contact [m].
    pub height: Option<f64>,
    /// Single-support duration of that step [s].
    pub single_support_duration: Option<f64>,
    /// Double-support duration before that step [s].
    pub double_support_duration: Option<f64>,
}

/// One `[[contact]]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Contact {
    /// The foot.
    pub foot: Foot,
    /// Sole centre in the world [m].
    pub position: [f64; 3],
    /// Sole yaw [rad].
    #[serde(default)]
    pub yaw: f64,
    /// Reference CoM velocity while this contact supports the robot [m/s] (the LMPC's velocity
    /// tracking target).
    #[serde(default)]
    pub ref_vel: [f64; 3],
    /// Overrides of the step landing here.
    #[serde(default)]
    pub swing: Option<SwingOverrides>,
}

impl Contact {
    /// Sole pose (flat, yawed).
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::new(Vector3::from(self.position), Vector3::z() * self.yaw)
    }
}

/// A footstep plan.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// CoM height above the support [m].
    pub com_height: f64,
    /// Double-support duration between steps [s].
    pub double_support_duration: f64,
    /// Single-support duration of a step [s].
    pub single_support_duration: f64,
    /// Double support before the first step [s].
    pub init_dsp_duration: f64,
    /// Double support after the last step [s].
    pub final_dsp_duration: f64,
    /// Swing height [m] (apex above the lower of takeoff and landing).
    pub swing_height: f64,
    /// The contacts; the first two are the initial stance.
    #[serde(rename = "contact")]
    pub contacts: Vec<Contact>,
    /// The file the plan was read from (set by the loader).
    #[serde(skip)]
    pub source: PathBuf,
}

/// A step of a plan with its effective timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Index of the contact the step lands on.
    pub contact: usize,
    /// Double support before the step [s].
    pub double_support: f64,
    /// Single support (the swing) [s].
    pub single_support: f64,
    /// Swing height [m].
    pub swing_height: f64,
}

/// How far the robot can step, derived from its model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachLimits {
    /// Leg length: height of the floating base above the soles with straight legs [m].
    pub leg_length: f64,
    /// Longest step forward, in the support foot's frame [m] (0.5 leg lengths).
    pub max_forward: f64,
    /// Longest step backward [m] (0.3 leg lengths).
    pub max_backward: f64,
    /// Narrowest lateral distance between the sole centres [m] (the soles' width plus 2 cm: the
    /// feet do not touch).
    pub min_width: f64,
    /// Widest lateral distance [m] (the initial stance plus 0.4 leg lengths).
    pub max_width: f64,
    /// Highest step up or down [m] (0.35 leg lengths).
    pub max_height: f64,
    /// Largest yaw change of a step [rad].
    pub max_yaw: f64,
    /// CoM heights above the soles the legs can hold [m] (0.7 to 0.99 of the straight-leg CoM
    /// height).
    pub com_height: [f64; 2],
}

impl ReachLimits {
    /// The limits of `model` with the soles and stance of `config`.
    pub fn from_model(model: &Model, config: &RobotConfig) -> Self {
        let mut data = Data::new(model);
        forward_kinematics(model, &mut data, &Isometry3::identity(), &vec![0.0; model.joint_count()]);
        let sole = |name: &str| model.link(name).map(|l| data.link_poses[l].translation.vector);
        let (left, right) = (sole(&config.feet.left_sole), sole(&config.feet.right_sole));
        let (left, right) = (left.unwrap_or_default(), right.unwrap_or_default());
        let leg_length = -0.5 * (left.z + right.z);
        let straight_com = data.com.z + leg_length;
        let stance = (left.y - right.y).abs();
        let sole_width = (config.feet.left_sole_y[1] - config.feet.left_sole_y[0])
            .max(config.feet.right_sole_y[1] - config.feet.right_sole_y[0]);
        Self {
            leg_length,
            max_forward: 0.5 * leg_length,
            max_backward: 0.3 * leg_length,
            min_width: sole_width + 0.02,
            max_width: stance + 0.4 * leg_length,
            max_height: 0.35 * leg_length,
            max_yaw: 0.6,
            com_height: [0.7 * straight_com, 0.99 * straight_com],
        }
    }
}

/// Angle wrapped to (-pi, pi].
fn wrap(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let a = a.rem_euclid(two_pi);
    if a > std::f64::consts::PI {
        a - two_pi
    } else {
        a
    }
}

impl Plan {
    /// Reads and checks a plan file for `model` (the checks of [`Plan::validate`]).
    pub fn from_file(path: &Path, model: &Model, config: &RobotConfig) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| ConfigError::new(&file, "", format!("cannot read: {e}")))?;
        let mut plan = Self::from_str(&text, &file)?;
        plan.source = path.to_path_buf();
        plan.validate(&file, &ReachLimits::from_model(model, config))?;
        plan.check_initial_stance(&file, model, config)?;
        Ok(plan)
    }

    /// Checks that the first two contacts are where the robot starts (DESIGN §9): its standing
    /// (half-sitting) stance, centred on the plan's origin, facing x. The HAL places the robot
    /// so; a plan starting elsewhere would make the first targets jump.
    pub fn check_initial_stance(&self, file: &str, model: &Model, config: &RobotConfig) -> Result<(), ConfigError> {
        let mut data = Data::new(model);
        forward_kinematics(model, &mut data, &Isometry3::identity(), &config.half_sitting_posture(model));
        let sole = |name: &str| model.link(name).map(|l| data.link_poses[l].translation.vector).unwrap_or_default();
        let (left, right) = (sole(&config.feet.left_sole), sole(&config.feet.right_sole));
        let mid = 0.5 * (left + right);
        for (k, c) in self.contacts[..2].iter().enumerate() {
            let expected = if c.foot == Foot::Left { left - mid } else { right - mid };
            let p = Vector3::from(c.position);
            if (p - Vector3::new(expected.x, expected.y, 0.0)).norm() > STANCE_TOLERANCE_M {
                return Err(ConfigError::new(
                    file,
                    format!("contact[{k}].position"),
                    format!(
                        "the initial stance must be the robot's standing stance centred on the origin: \
                         [{:.4}, {:.4}, 0] (within {STANCE_TOLERANCE_M} m)",
                        expected.x, expected.y
                    ),
                ));
            }
            if c.yaw.abs() > 1e-3 {
                return Err(ConfigError::new(file, format!("contact[{k}].yaw"), "the initial stance faces x: yaw 0"));
            }
        }
        Ok(())
    }

    /// Parses a plan (no reach checks).
    pub fn from_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::from_toml(file, text, &e))
    }

    /// The steps, with their effective timing and swing height.
    pub fn steps(&self) -> Vec<Step> {
        (2..self.contacts.len())
            .map(|k| {
                let o = self.contacts[k].swing.unwrap_or_default();
                Step {
                    contact: k,
                    double_support: o.double_support_duration.unwrap_or(self.double_support_duration),
                    single_support: o.single_support_duration.unwrap_or(self.single_support_duration),
                    swing_height: o.height.unwrap_or(self.swing_height),
                }
            })
            .collect()
    }

    /// Midpoint of the final stance [m].
    pub fn goal(&self) -> Vector3<f64> {
        let n = self.contacts.len();
        0.5 * (Vector3::from(self.contacts[n - 1].position) + Vector3::from(self.contacts[n - 2].position))
    }

    /// Checks ranges, the alternation of the feet, and every step against `limits`.
    pub fn validate(&self, file: &str, limits: &ReachLimits) -> Result<(), ConfigError> {
        check_range(
            file,
            "com_height",
            self.com_height,
            limits.com_height[0],
            limits.com_height[1],
            "m (this robot's legs)",
        )?;
        check_range(file, "double_support_duration", self.double_support_duration, 0.05, 5.0, "s")?;
        check_range(file, "single_support_duration", self.single_support_duration, 0.3, 5.0, "s")?;
        check_range(file, "init_dsp_duration", self.init_dsp_duration, 0.1, 10.0, "s")?;
        check_range(file, "final_dsp_duration", self.final_dsp_duration, 0.1, 10.0, "s")?;
        check_range(file, "swing_height", self.swing_height, 0.01, limits.max_height + 0.1, "m")?;
        let n = self.contacts.len();
        if !(2..=MAX_CONTACTS).contains(&n) {
            return Err(ConfigError::new(
                file,
                "contact",
                format!("{n} contacts: allowed 2 to {MAX_CONTACTS} (the first two are the initial stance)"),
            ));
        }
        for (k, c) in self.contacts.iter().enumerate() {
            for (i, v) in c.position.iter().enumerate() {
                check_range(file, &format!("contact[{k}].position[{i}]"), *v, -100.0, 100.0, "m")?;
            }
            check_range(file, &format!("contact[{k}].yaw"), c.yaw, -10.0, 10.0, "rad")?;
            for (i, v) in c.ref_vel.iter().enumerate() {
                check_range(file, &format!("contact[{k}].ref_vel[{i}]"), *v, -1.0, 1.0, "m/s")?;
            }
            if let Some(o) = &c.swing {
                if let Some(h) = o.height {
                    check_range(file, &format!("contact[{k}].swing.height"), h, 0.01, limits.max_height + 0.1, "m")?;
                }
                if let Some(t) = o.single_support_duration {
                    check_range(file, &format!("contact[{k}].swing.single_support_duration"), t, 0.3, 5.0, "s")?;
                }
                if let Some(t) = o.double_support_duration {
                    check_range(file, &format!("contact[{k}].swing.double_support_duration"), t, 0.05, 5.0, "s")?;
                }
            }
            if k > 0 && c.foot == self.contacts[k - 1].foot {
                return Err(ConfigError::new(
                    file,
                    format!("contact[{k}].foot"),
                    format!("{:?} after {:?}: contacts must alternate feet", c.foot, self.contacts[k - 1].foot),
                ));
            }
        }
        let (a, b) = (&self.contacts[0], &self.contacts[1]);
        if (a.position[2] - b.position[2]).abs() > 1e-6 {
            return Err(ConfigError::new(file, "contact[1].position[2]", "the initial stance must be level"));
        }
        self.check_step(file, limits, 1)?;
        let steps = self.steps();
        for s in &steps {
            self.check_step(file, limits, s.contact)?;
            let (from, to) = (&self.contacts[s.contact - 2], &self.contacts[s.contact]);
            let apex = from.position[2].min(to.position[2]) + s.swing_height;
            let needed = from.position[2].max(to.position[2]) + SWING_CLEARANCE_M;
            if apex < needed {
                return Err(ConfigError::new(
                    file,
                    format!("contact[{}].swing.height", s.contact),
                    format!(
                        "swing apex {apex:.3} m does not clear the higher contact by {SWING_CLEARANCE_M} m: swing height at least {:.3} m",
                        needed - from.position[2].min(to.position[2])
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Checks contact `k` as a step from contact `k - 1` (the support foot).
    fn check_step(&self, file: &str, limits: &ReachLimits, k: usize) -> Result<(), ConfigError> {
        let (support, step) = (&self.contacts[k - 1], &self.contacts[k]);
        let local = support.pose().inverse_transform_point(&Vector3::from(step.position).into());
        let key = format!("contact[{k}].position");
        let side = if step.foot == Foot::Left { 1.0 } else { -1.0 };
        let checks = [
            ("forward", local.x, -limits.max_backward, limits.max_forward),
            ("sideways (away from the support foot)", side * local.y, limits.min_width, limits.max_width),
            ("up or down", local.z, -limits.max_height, limits.max_height),
        ];
        for (what, value, lo, hi) in checks {
            if !(lo..=hi).contains(&value) {
                return Err(ConfigError::new(
                    file,
                    &key,
                    format!(
                        "step of the {:?} foot {what} {value:.3} m from contact[{}] is out of the robot's reach: allowed [{lo:.3}, {hi:.3}] m",
                        step.foot,
                        k - 1
                    ),
                ));
            }
        }
        let dyaw = wrap(step.yaw - support.yaw);
        if dyaw.abs() > limits.max_yaw {
            return Err(ConfigError::new(
                file,
                format!("contact[{k}].yaw"),
                format!("turn of {dyaw:.3} rad from contact[{}]: allowed [-{m}, {m}] rad", k - 1, m = limits.max_yaw),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> ReachLimits {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        ReachLimits::from_model(&model, &config)
    }

    fn walk(steps: &str) -> String {
        format!(
            "com_height = 0.78\ndouble_support_duration = 0.2\nsingle_support_duration = 0.8\n\
             init_dsp_duration = 0.6\nfinal_dsp_duration = 0.6\nswing_height = 0.04\n\
             [[contact]]\nfoot = \"left\"\nposition = [0.0, 0.0685, 0.0]\n\
             [[contact]]\nfoot = \"right\"\nposition = [0.0, -0.0685, 0.0]\n{steps}"
        )
    }

    fn check(text: &str) -> Result<Plan, ConfigError> {
        let plan = Plan::from_str(text, "p.toml")?;
        plan.validate("p.toml", &limits())?;
        Ok(plan)
    }

    #[test]
    fn the_limits_come_from_the_model() {
        let l = limits();
        // HRP-4C: the waist is about 0.7 m above the soles with straight legs.
        assert!((0.6..0.8).contains(&l.leg_length), "{l:?}");
        assert!(l.max_forward >= 0.3 && l.max_height >= 0.2, "the staircase is within reach: {l:?}");
        assert!(l.min_width < 0.137 && 0.137 < l.max_width, "the initial stance is: {l:?}");
        assert!(l.com_height[0] < 0.78 && 0.78 < l.com_height[1], "HRP-4's walking CoM height is: {l:?}");
    }

    #[test]
    fn a_plain_walk_is_valid_and_its_steps_carry_the_overrides() {
        let plan = check(&walk(
            "[[contact]]\nfoot = \"left\"\nposition = [0.2, 0.0685, 0.0]\n\
             [[contact]]\nfoot = \"right\"\nposition = [0.4, -0.0685, 0.0]\n[contact.swing]\nheight = 0.06\n",
        ))
        .unwrap();
        let steps = plan.steps();
        assert_eq!(steps.len(), 2);
        assert_eq!((steps[0].swing_height, steps[1].swing_height), (0.04, 0.06));
        assert!((plan.goal() - Vector3::new(0.3, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn an_unreachable_step_is_refused_with_the_key_and_the_range() {
        let e = check(&walk("[[contact]]\nfoot = \"left\"\nposition = [0.6, 0.0685, 0.0]\n")).unwrap_err();
        assert_eq!(e.key, "contact[2].position", "{e}");
        assert!(e.message.contains("forward 0.600 m") && e.message.contains("allowed [-"), "{e}");
        let e = check(&walk("[[contact]]\nfoot = \"left\"\nposition = [0.1, -0.02, 0.0]\n")).unwrap_err();
        assert!(e.message.contains("sideways"), "feet crossing: {e}");
        let e = check(&walk("[[contact]]\nfoot = \"left\"\nposition = [0.1, 0.0685, 0.5]\n")).unwrap_err();
        assert!(e.message.contains("up or down"), "{e}");
        let e = check(&walk("[[contact]]\nfoot = \"left\"\nposition = [0.1, 0.0685, 0.0]\nyaw = 1.2\n")).unwrap_err();
        assert_eq!(e.key, "contact[2].yaw", "{e}");
    }

    #[test]
    fn feet_must_alternate_and_swings_clear_their_contacts() {
        let e = check(&walk("[[contact]]\nfoot = \"right\"\nposition = [0.2, -0.0685, 0.0]\n")).unwrap_err();
        assert_eq!(e.key, "contact[2].foot", "{e}");
        // A 0.185 m step with a 4 cm swing height cannot clear the tread.
        let e = check(&walk("[[contact]]\nfoot = \"left\"\nposition = [0.25, 0.0685, 0.185]\n")).unwrap_err();
        assert_eq!(e.key, "contact[2].swing.height", "{e}");
        assert!(e.message.contains("at least 0.205 m"), "{e}");
    }

    #[test]
    fn malformed_plans_name_the_key() {
        let e = check(&walk("[[contact]]\nfoot = \"middle\"\nposition = [0.2, 0.0685, 0.0]\n")).unwrap_err();
        assert!(e.to_string().contains("middle"), "{e}");
        let e = check(&walk("").replace("com_height = 0.78", "com_height = 2.0")).unwrap_err();
        assert_eq!(e.key, "com_height", "{e}");
        let e = check(&walk("[[contact]]\nfoot = \"left\"\nposition = [0.2, 0.0685, 0.0]\nspeed = 3\n")).unwrap_err();
        assert!(e.to_string().contains("speed"), "{e}");
    }

    #[test]
    fn the_shipped_plans_are_valid_and_within_reach() {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../plans");
        let mut names = vec![];
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let plan = Plan::from_file(&path, &model, &config).unwrap_or_else(|e| panic!("{e}"));
                names.push((path.file_stem().unwrap().to_string_lossy().to_string(), plan));
            }
        }
        names.sort_by(|a, b| a.0.cmp(&b.0));
        let find = |n: &str| &names.iter().find(|(m, _)| m == n).unwrap_or_else(|| panic!("plans/{n}.toml")).1;
        assert!((find("walk_forward_2m").goal() - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-9);
        let stairs = find("hrp4_staircase");
        assert_eq!(stairs.steps().len(), 10, "both feet on each of five steps");
        assert!((stairs.goal().z - 5.0 * 0.185).abs() < 1e-9);
        assert!(stairs
            .steps()
            .iter()
            .all(|s| s.single_support == 1.4 && s.double_support == 0.2 && s.swing_height == 0.24));
        let turn = find("lateral_turn");
        let last = turn.contacts.last().unwrap();
        assert!((last.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-3, "a quarter turn: {}", last.yaw);
    }
}
