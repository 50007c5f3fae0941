//! The rt-loop's sensor watchdog (docs/design.md §4): which frames the controller may use, and when the
//! sensor stream has failed for long enough that the loop must fall back to safe mode.
//!
//! A control cycle's sensor input is *faulty* when the frame
//! * is missing: none arrived for more than 1.5 periods (real time), or sequence numbers were
//!   skipped (each skipped frame counts);
//! * is rejected: wrong ABI or joint count, a non-finite number, or an implausible reading
//!   (force above `max_foot_force_ratio` times the robot's weight, gyro or accelerometer out of
//!   range, an encoder that moved faster than `max_encoder_speed_ratio` times its joint's
//!   velocity limit since the last accepted frame);
//! * is frozen: its measurements are bit-identical to the previous frames' (`frozen_frames` in a
//!   row). Real F/T and gyro readings carry noise, so a repeated frame is a stuck driver.
//!
//! Faulty frames are not used: the estimator keeps its state and the last command is held. After
//! `sensor_fault_limit` consecutive faulty cycles the watchdog latches safe mode: the loop stops
//! following the preview and balances over the current support until the end of the run.
//! Everything is fixed-size and allocation-free.

use robot_model::config::SafetyConfig;
use robot_model::Model;
use shm_types::{SensorFrame, MAX_JOINTS};

/// Margin added to the encoder speed check [rad], for the encoders' noise and quantisation.
const ENCODER_MARGIN_RAD: f64 = 0.01;

/// What the watchdog made of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameCheck {
    /// Usable.
    Valid,
    /// Wrong ABI version or joint count.
    Incompatible,
    /// A NaN or infinity.
    NonFinite,
    /// A force, gyro, accelerometer or encoder reading out of the plausible range.
    Implausible,
    /// Bit-identical to the previous frames.
    Frozen,
}

impl FrameCheck {
    /// What is wrong with the frame, for reports.
    pub fn describe(self) -> &'static str {
        match self {
            Self::Valid => "valid",
            Self::Incompatible => "incompatible frames",
            Self::NonFinite => "non-finite readings",
            Self::Implausible => "implausible readings (spikes)",
            Self::Frozen => "a frozen sensor stream",
        }
    }
}

/// State of the sensor watchdog.
#[derive(Debug, Clone)]
pub struct SensorWatchdog {
    joints: usize,
    max_force: f64,
    max_gyro: f64,
    max_acc: f64,
    max_speed: [f64; MAX_JOINTS],
    fault_limit: u32,
    frozen_after: u32,
    previous: Option<SensorFrame>,
    identical_run: u32,
    accepted_q: [f64; MAX_JOINTS],
    accepted_stamp_ns: Option<u64>,
    /// Consecutive faulty cycles up to now.
    pub streak: u32,
    /// Faulty cycles since start.
    pub faults: u64,
    /// Missing frames since start.
    pub missing: u64,
    /// Frames rejected as incompatible or non-finite.
    pub non_finite: u64,
    /// Frames rejected as implausible.
    pub implausible: u64,
    /// Frames taken as frozen.
    pub frozen: u64,
    /// Whether safe mode is latched.
    pub safe_mode: bool,
    /// The streak that latched safe mode.
    pub safe_mode_streak: u32,
    /// What the last fault of that streak was ([`FrameCheck::describe`], or "missing frames").
    pub safe_mode_cause: &'static str,
}

impl SensorWatchdog {
    /// A watchdog for `model` with the limits of `safety`.
    pub fn new(model: &Model, safety: &SafetyConfig) -> Self {
        let mut max_speed = [0.0; MAX_JOINTS];
        for (s, j) in max_speed.iter_mut().zip(&model.joints) {
            *s = safety.max_encoder_speed_ratio * j.velocity;
        }
        Self {
            joints: model.joint_count().min(MAX_JOINTS),
            max_force: safety.max_foot_force_ratio * model.total_mass * robot_model::pendulum::GRAVITY,
            max_gyro: safety.max_gyro_rate,
            max_acc: safety.max_acceleration,
            max_speed,
            fault_limit: safety.sensor_fault_limit,
            frozen_after: safety.frozen_frames,
            previous: None,
            identical_run: 1,
            accepted_q: [0.0; MAX_JOINTS],
            accepted_stamp_ns: None,
            streak: 0,
            faults: 0,
            missing: 0,
            non_finite: 0,
            implausible: 0,
            frozen: 0,
            safe_mode: false,
            safe_mode_streak: 0,
            safe_mode_cause: "",
        }
    }

    /// Checks a received frame and counts it; a [`FrameCheck::Valid`] frame becomes the
    /// reference of the next encoder check. Returns whether safe mode starts with this frame.
    pub fn check(&mut self, frame: &SensorFrame) -> (FrameCheck, bool) {
        let check = self.classify(frame);
        match check {
            FrameCheck::Valid => {
                self.accepted_q[..self.joints].copy_from_slice(&frame.q[..self.joints]);
                self.accepted_stamp_ns = Some(frame.header.stamp_ns);
            }
            FrameCheck::Incompatible | FrameCheck::NonFinite => self.non_finite += 1,
            FrameCheck::Implausible => self.implausible += 1,
            FrameCheck::Frozen => self.frozen += 1,
        }
        (check, self.count((check != FrameCheck::Valid).then(|| check.describe()), 1))
    }

    /// Frames received but not used (incompatible, non-finite, implausible or frozen).
    pub fn rejected(&self) -> u64 {
        self.non_finite + self.implausible + self.frozen
    }

    /// Counts `frames` missing frames as faults. Returns whether safe mode starts.
    pub fn missing_frames(&mut self, frames: u64) -> bool {
        self.missing += frames;
        self.count(Some("missing frames"), frames)
    }

    /// Counts `cycles` cycles, faulty with `fault` (its description) or good.
    fn count(&mut self, fault: Option<&'static str>, cycles: u64) -> bool {
        let Some(fault) = fault else {
            self.streak = 0;
            return false;
        };
        self.faults += cycles;
        self.streak = self.streak.saturating_add(cycles.min(u64::from(u32::MAX)) as u32);
        let starts = !self.safe_mode && self.streak >= self.fault_limit;
        if starts {
            self.safe_mode = true;
            self.safe_mode_streak = self.streak;
            self.safe_mode_cause = fault;
        }
        starts
    }

    fn classify(&mut self, frame: &SensorFrame) -> FrameCheck {
        if !frame.header.is_compatible() || frame.joint_count as usize != self.joints {
            return FrameCheck::Incompatible;
        }
        let same = self.previous.as_ref().is_some_and(|p| same_measurements(p, frame, self.joints));
        self.identical_run = if same { self.identical_run.saturating_add(1) } else { 1 };
        self.previous = Some(*frame);
        if !frame.is_finite() {
            return FrameCheck::NonFinite;
        }
        if self.identical_run >= self.frozen_after {
            return FrameCheck::Frozen;
        }
        let norm = |v: &[f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if frame.foot_wrench.iter().any(|w| norm(&w.force) > self.max_force)
            || norm(&frame.imu.angular_velocity) > self.max_gyro
            || norm(&frame.imu.linear_acceleration) > self.max_acc
        {
            return FrameCheck::Implausible;
        }
        if let Some(stamp) = self.accepted_stamp_ns {
            let dt = frame.header.stamp_ns.saturating_sub(stamp) as f64 * 1e-9;
            let moved_too_fast = (0..self.joints)
                .any(|j| (frame.q[j] - self.accepted_q[j]).abs() > self.max_speed[j] * dt + ENCODER_MARGIN_RAD);
            if moved_too_fast {
                return FrameCheck::Implausible;
            }
        }
        FrameCheck::Valid
    }
}

/// Whether two frames carry bit-identical measurements (headers aside).
fn same_measurements(a: &SensorFrame, b: &SensorFrame, joints: usize) -> bool {
    let eq = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
    eq(&a.q[..joints], &b.q[..joints])
        && eq(&a.dq[..joints], &b.dq[..joints])
        && a.foot_wrench.iter().zip(&b.foot_wrench).all(|(p, q)| eq(&p.force, &q.force) && eq(&p.torque, &q.torque))
        && eq(&a.imu.orientation, &b.imu.orientation)
        && eq(&a.imu.angular_velocity, &b.imu.angular_velocity)
        && eq(&a.imu.linear_acceleration, &b.imu.linear_acceleration)
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::RobotConfig;

    struct Fixture {
        model: Model,
        dog: SensorWatchdog,
        k: u64,
    }

    impl Fixture {
        fn new() -> Self {
            let config = RobotConfig::hrp4c_defaults().unwrap();
            let model = config.load_model().unwrap();
            let dog = SensorWatchdog::new(&model, &config.safety);
            Self { model, dog, k: 0 }
        }

        /// A plausible frame of cycle `k`, every reading slightly different from the last (noise).
        fn frame(&mut self) -> SensorFrame {
            self.k += 1;
            let wiggle = 1e-6 * (self.k % 7) as f64;
            let mut f = SensorFrame::zeroed();
            f.header.seq = self.k;
            f.header.stamp_ns = self.k * 5_000_000;
            f.joint_count = self.model.joint_count() as u32;
            f.q[..self.model.joint_count()].fill(0.1 + wiggle);
            let half_weight = 0.5 * self.model.total_mass * 9.81;
            f.foot_wrench[0].force = [wiggle, 0.0, half_weight];
            f.foot_wrench[1].force = [0.0, wiggle, half_weight];
            f.imu.linear_acceleration = [0.0, 0.0, 9.81 + wiggle];
            f
        }
    }

    #[test]
    fn plausible_noisy_frames_pass() {
        let mut t = Fixture::new();
        for _ in 0..100 {
            let f = t.frame();
            assert_eq!(t.dog.check(&f).0, FrameCheck::Valid);
        }
        assert_eq!(t.dog.faults, 0);
        assert!(!t.dog.safe_mode);
    }

    #[test]
    fn non_finite_incompatible_and_implausible_frames_are_rejected() {
        let mut t = Fixture::new();
        let f = t.frame();
        assert_eq!(t.dog.check(&f).0, FrameCheck::Valid);
        let mut f = t.frame();
        f.q[3] = f64::NAN;
        assert_eq!(t.dog.check(&f).0, FrameCheck::NonFinite);
        let mut f = t.frame();
        f.joint_count -= 1;
        assert_eq!(t.dog.check(&f).0, FrameCheck::Incompatible);
        let mut f = t.frame();
        f.foot_wrench[1].force[2] = 20.0 * t.model.total_mass * 9.81;
        assert_eq!(t.dog.check(&f).0, FrameCheck::Implausible, "force spike");
        let mut f = t.frame();
        f.imu.angular_velocity[0] = 30.0;
        assert_eq!(t.dog.check(&f).0, FrameCheck::Implausible, "gyro spike");
        let mut f = t.frame();
        f.imu.linear_acceleration[1] = 500.0;
        assert_eq!(t.dog.check(&f).0, FrameCheck::Implausible, "accelerometer spike");
        assert_eq!((t.dog.non_finite, t.dog.implausible), (2, 3));
    }

    #[test]
    fn an_encoder_jump_faster_than_the_joint_can_move_is_a_spike_and_the_next_normal_frame_passes() {
        let mut t = Fixture::new();
        let f = t.frame();
        assert_eq!(t.dog.check(&f).0, FrameCheck::Valid);
        let j = t.model.joint("L_KNEE_P").unwrap();
        let limit = t.model.joints[j].velocity;
        // Just within 3 x the velocity limit over one period (plus the margin): valid.
        let mut f = t.frame();
        f.q[j] += 3.0 * limit * 0.005;
        assert_eq!(t.dog.check(&f).0, FrameCheck::Valid);
        let mut spike = t.frame();
        spike.q[j] += 0.5;
        assert_eq!(t.dog.check(&spike).0, FrameCheck::Implausible);
        // Measured against the last accepted frame, over the time since it (two periods now).
        let mut f = t.frame();
        f.q[j] += 3.0 * limit * 0.005;
        assert_eq!(t.dog.check(&f).0, FrameCheck::Valid);
    }

    #[test]
    fn a_repeated_frame_is_frozen_from_the_configured_count_on() {
        let mut t = Fixture::new();
        let f = t.frame();
        let mut repeat = f;
        assert_eq!(t.dog.check(&f).0, FrameCheck::Valid);
        repeat.header.seq += 1;
        assert_eq!(t.dog.check(&repeat).0, FrameCheck::Valid, "one repeat is tolerated (frozen_frames = 3)");
        for _ in 0..5 {
            repeat.header.seq += 1;
            assert_eq!(t.dog.check(&repeat).0, FrameCheck::Frozen);
        }
        let f = t.frame();
        assert_eq!(t.dog.check(&f).0, FrameCheck::Valid, "a changing frame ends the freeze");
        assert_eq!(t.dog.frozen, 5);
    }

    #[test]
    fn safe_mode_latches_after_the_limit_of_consecutive_faults_only() {
        let mut t = Fixture::new();
        let limit = RobotConfig::hrp4c_defaults().unwrap().safety.sensor_fault_limit;
        // Isolated faults (a dropout, a NaN) separated by good frames never add up.
        for _ in 0..50 {
            assert!(!t.dog.missing_frames(u64::from(limit) - 1));
            let f = t.frame();
            assert!(!t.dog.check(&f).1);
        }
        assert!(!t.dog.safe_mode);
        assert_eq!(t.dog.streak, 0);
        for i in 1..=limit {
            let mut f = t.frame();
            f.q[0] = f64::NAN;
            let (_, starts) = t.dog.check(&f);
            assert_eq!(starts, i == limit, "safe mode starts at the {limit}th consecutive fault");
        }
        assert!(t.dog.safe_mode);
        let f = t.frame();
        let (check, starts) = t.dog.check(&f);
        assert_eq!((check, starts), (FrameCheck::Valid, false));
        assert!(t.dog.safe_mode, "latched");
        assert_eq!(t.dog.faults, 50 * u64::from(limit - 1) + u64::from(limit));
    }
}
