//! Start-up calibration standing: the base's tilt, and where the robot's real CoM is relative to
//! its control model's.
//!
//! A mass distribution that differs from the model's (a battery, a cable harness, a link heavier
//! than its CAD) puts the real CoM off the one the kinematics compute, by centimetres on a
//! humanoid. The stabilizer then balances the wrong point: the real CoM, and with it the ZMP,
//! sits that far from where the reference puts it, which costs the ZMP margin on one side and,
//! climbing with the CoM behind, the support knee's torque (docs/robustness.md).
//!
//! Standing in double support at start, the LIPM `c'' = omega^2 (c - z)` holds for the real CoM
//! `c = c_k + d`, with `c_k` the kinematic CoM and `d` the offset. Over a window of duration `T`
//! its mean gives
//!
//! ```text
//! d = mean(z - c_k) + (c_k'(end) - c_k'(start)) / (omega^2 T)
//! ```
//!
//! which holds while the robot sways (the second term is the sway's mean acceleration), with the
//! ZMP `z` measured by the force sensors; the end velocities are means over [`VELOCITY_FRAMES`]
//! (the kinematic velocity carries the encoders' noise).
//!
//! A tilt error of the estimate looks the same: it moves the kinematic CoM by the CoM height
//! times the error (1.4 cm per degree), and the attitude filter starts upright and corrects
//! itself over seconds (`attitude_estimator`), so on a floor tilted by 2 degrees the window would
//! see a 2.8 cm "offset" that the filter later removes a second time. So the window also measures
//! the tilt error: the accelerometer's specific force, rotated into the world by the estimated
//! orientation and averaged, less the base's mean acceleration (from its kinematic positions),
//! must point up; the rotation that makes it is the tilt correction, and the offset is taken
//! relative to the kinematic CoM that correction gives (the tree turned about the soles). The
//! correction is reported and not applied to the attitude filter: applied over the same ramp, it
//! made 9 of the 54 walks on the 2 degree floors of the robustness matrix fall or miss that reach
//! their goal with the filter left to converge (docs/robustness.md, cause 9).
//!
//! The window is frames [`WINDOW`]: after the robot has settled on its feet and before any plan's
//! first weight transfer (`pattern-worker` starts walking at 1 s). The offset is applied over
//! [`RAMP_FRAMES`] after it (a smoothstep): the estimate's CoM and DCM moved by it (kept in the
//! base's yaw frame: it is the body's, it turns with the robot), and the stabilizer's CoM target
//! for the control model by the opposite, so that the real CoM follows the reference. A foot that
//! unloads during the window stops the calibration and nothing is corrected; an offset above
//! `max_com_calibration` on either axis, or a tilt error above [`MAX_TILT_CORRECTION_RAD`], is
//! refused likewise (a sensor fault, not a model error). Only constant errors are found: an
//! unmodelled force that comes later (a push, a load picked up) is left to the DCM feedback's
//! integral.

use nalgebra::{Rotation2, UnitQuaternion, Vector2, Vector3};
use robot_model::pendulum::GRAVITY;
use serde::Serialize;

pub use robot_model::stabilizer::DcmFeedbackParams as Params;

/// Frames of the measurement, counted from the estimate's first: `[start, end)`.
pub const WINDOW: (u32, u32) = (30, 110);
/// Frames over which the offset found is applied after the window.
pub const RAMP_FRAMES: u32 = 80;
/// Frames averaged for the CoM velocity at each end of the window.
pub const VELOCITY_FRAMES: u32 = 10;
/// Offsets smaller than this (their length) are not applied [m]: on the robot as modelled the
/// calibration finds up to 4 mm (over the robustness matrix's runs without a CoM offset: the
/// torso's angular momentum as the plan's torso pitch ramps in, which the LIPM leaves out, on the
/// staircase), and 4 mm applied there made a knee touch a nosing at the front of the stair band
/// (docs/robustness.md, cause 9).
pub const RESOLUTION_M: f64 = 0.005;
/// Largest tilt correction accepted [rad] (5 degrees).
pub const MAX_TILT_CORRECTION_RAD: f64 = 0.087;

/// Where the calibration is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum CalibrationState {
    /// Switched off (`com_calibration = false`): the model's CoM is taken as the real one.
    Off,
    /// Measuring (or waiting for the window).
    Measuring,
    /// Found: the real CoM is `offset_m` from the model's, in the base's yaw frame (x forward),
    /// and the estimate's tilt was `tilt_correction_rad` (world roll and pitch) from the one the
    /// accelerometer gives in the window (reported, not applied: see the module's doc).
    Done {
        /// The offset `[x, y]` [m].
        offset_m: [f64; 2],
        /// The offset applied: none when within [`RESOLUTION_M`], else all of it.
        applied_m: [f64; 2],
        /// The tilt correction `[roll, pitch]` [rad].
        tilt_correction_rad: [f64; 2],
    },
    /// Stopped: a foot was not in contact during the window (a walk that starts at once).
    Stopped {
        /// The frame it stopped at.
        frame: u32,
    },
    /// Measured, but beyond the bounds: not applied.
    Refused {
        /// The offset it measured `[x, y]` [m], base yaw frame.
        offset_m: [f64; 2],
        /// The tilt correction it measured `[roll, pitch]` [rad].
        tilt_correction_rad: [f64; 2],
    },
}

/// What the estimate measures in one frame, for the calibration.
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    /// Measured ZMP [m].
    pub zmp: Vector3<f64>,
    /// Kinematic (model) CoM [m].
    pub com: Vector3<f64>,
    /// Kinematic CoM velocity [m/s].
    pub com_velocity: Vector3<f64>,
    /// `omega` of the CoM's height above the ZMP [1/s].
    pub omega: f64,
    /// The accelerometer's specific force in the world by the estimated orientation, unit.
    pub gravity_direction: Vector3<f64>,
    /// Kinematic base position [m] (where the IMU is).
    pub base_position: Vector3<f64>,
    /// Midpoint of the soles on the ground [m]: the point the kinematic tree turns about.
    pub pivot: Vector3<f64>,
    /// Whether both feet are in contact.
    pub both_in_contact: bool,
    /// Base yaw [rad].
    pub yaw: f64,
}

/// The calibration: its state, its sums over the window and the corrections found.
#[derive(Debug, Clone, PartialEq)]
pub struct ComCalibration {
    state: CalibrationState,
    frame: u32,
    /// Integral of `z - c_k` over the window [m s], world, and its duration [s].
    integral: Vector2<f64>,
    duration: f64,
    /// Sums of `omega`, of the CoM, of the pivot, of the gravity direction, of the yaw.
    omega_sum: f64,
    com_sum: Vector3<f64>,
    pivot_sum: Vector3<f64>,
    gravity_sum: Vector3<f64>,
    yaw_sum: f64,
    samples: u32,
    /// Sums of the CoM velocity over the first and the last [`VELOCITY_FRAMES`].
    velocity_start: Vector2<f64>,
    velocity_end: Vector2<f64>,
    /// The base's positions at the window's start, [`VELOCITY_FRAMES`] later, as many before its
    /// end, and at its end (for its mean velocity at each end).
    base_positions: [Vector2<f64>; 4],
    max: f64,
    /// The offset applied, in the base's yaw frame.
    offset_base: Vector2<f64>,
}

impl ComCalibration {
    /// A calibration with the DCM feedback's parameters `params`.
    pub fn new(params: &Params) -> Self {
        Self {
            state: if params.com_calibration { CalibrationState::Measuring } else { CalibrationState::Off },
            frame: 0,
            integral: Vector2::zeros(),
            duration: 0.0,
            omega_sum: 0.0,
            com_sum: Vector3::zeros(),
            pivot_sum: Vector3::zeros(),
            gravity_sum: Vector3::zeros(),
            yaw_sum: 0.0,
            samples: 0,
            velocity_start: Vector2::zeros(),
            velocity_end: Vector2::zeros(),
            base_positions: [Vector2::zeros(); 4],
            max: params.max_com_calibration,
            offset_base: Vector2::zeros(),
        }
    }

    /// Where it is.
    pub fn state(&self) -> CalibrationState {
        self.state
    }

    /// One frame of the estimate, `dt` after the previous one [s].
    pub fn step(&mut self, m: &Frame, dt: f64) {
        let frame = self.frame;
        self.frame = self.frame.saturating_add(1);
        if self.state != CalibrationState::Measuring || frame < WINDOW.0 {
            return;
        }
        if !m.both_in_contact {
            self.state = CalibrationState::Stopped { frame };
            return;
        }
        let v = m.com_velocity.xy();
        if frame < WINDOW.0 + VELOCITY_FRAMES {
            self.velocity_start += v;
        }
        if frame >= WINDOW.1 - VELOCITY_FRAMES {
            self.velocity_end += v;
        }
        let base = m.base_position.xy();
        for (k, at) in
            [WINDOW.0, WINDOW.0 + VELOCITY_FRAMES, WINDOW.1 - 1 - VELOCITY_FRAMES, WINDOW.1 - 1].into_iter().enumerate()
        {
            if frame == at {
                self.base_positions[k] = base;
            }
        }
        self.omega_sum += m.omega;
        self.com_sum += m.com;
        self.pivot_sum += m.pivot;
        self.gravity_sum += m.gravity_direction;
        self.yaw_sum += m.yaw;
        self.samples += 1;
        // Each frame but the last opens one period of the integral (its ZMP held over it).
        if frame + 1 < WINDOW.1 {
            self.integral += (m.zmp.xy() - m.com.xy()) * dt;
            self.duration += dt;
            return;
        }
        let n = f64::from(self.samples);
        let omega = self.omega_sum / n;
        let t = self.duration;
        let velocity_change = (self.velocity_end - self.velocity_start) / f64::from(VELOCITY_FRAMES);
        // The tilt: the mean specific force less the IMU's mean acceleration points up once
        // corrected. That acceleration is the base's, from its kinematic positions (not the CoM's:
        // the legs bending as the CoM height settles move the two apart).
        let dt = t / (n - 1.0);
        let span = f64::from(VELOCITY_FRAMES) * dt;
        let [b0, b1, b2, b3] = self.base_positions;
        let acceleration = ((b3 - b2) - (b1 - b0)) / (span * (t - span));
        let measured = self.gravity_sum / n - Vector3::new(acceleration.x, acceleration.y, 0.0) / GRAVITY;
        let tilt = UnitQuaternion::rotation_between(&measured, &Vector3::z()).unwrap_or_else(UnitQuaternion::identity);
        // The offset, relative to the kinematic CoM the corrected tilt gives.
        let arm = self.com_sum / n - self.pivot_sum / n;
        let moved = (tilt * arm - arm).xy();
        let world = self.integral / t + velocity_change / (omega * omega * t) - moved;
        let offset = Rotation2::new(-self.yaw_sum / n) * world;
        let (roll, pitch, _) = tilt.euler_angles();
        let too_large =
            offset.x.abs() > self.max || offset.y.abs() > self.max || tilt.angle() > MAX_TILT_CORRECTION_RAD;
        if too_large {
            self.state = CalibrationState::Refused { offset_m: offset.into(), tilt_correction_rad: [roll, pitch] };
        } else {
            // Within the calibration's resolution the CoM is left as modelled; beyond it the
            // offset is applied whole (an axis left out would keep a few millimetres of error
            // the other's correction assumes gone).
            self.offset_base = if offset.norm() < RESOLUTION_M { Vector2::zeros() } else { offset };
            self.state = CalibrationState::Done {
                offset_m: offset.into(),
                applied_m: self.offset_base.into(),
                tilt_correction_rad: [roll, pitch],
            };
        }
    }

    /// The real CoM's offset from the model's in the world, horizontal, for a base at yaw `yaw`
    /// [rad]: zero until found, then ramped in over [`RAMP_FRAMES`] ([`ramp`]).
    pub fn offset(&self, yaw: f64) -> Vector3<f64> {
        let world = Rotation2::new(yaw) * self.offset_base * ramp(self.frame);
        Vector3::new(world.x, world.y, 0.0)
    }
}

/// The share of the offset applied once `frames` frames have been seen: a smoothstep over
/// [`RAMP_FRAMES`] after the window (the CoM target starts and ends at rest).
fn ramp(frames: u32) -> f64 {
    let r = (f64::from(frames.saturating_sub(WINDOW.1)) / f64::from(RAMP_FRAMES)).min(1.0);
    r * r * (3.0 - 2.0 * r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::pendulum::lipm_omega;

    const DT: f64 = 0.005;
    const HEIGHT: f64 = 0.78;

    /// What the estimate sees of a LIPM swaying under a CoP that regulates the real CoM: the real
    /// CoM `offset` off the model's, the estimate's orientation off the real one by the inverse of
    /// `tilt` (the rotation that corrects it), velocity `v0` at start. `frames` frames.
    struct Sway {
        offset: Vector2<f64>,
        tilt: UnitQuaternion<f64>,
        yaw: f64,
        v0: Vector2<f64>,
        contact_lost_at: Option<u32>,
    }

    impl Sway {
        fn run(
            &self,
            calibration: &mut ComCalibration,
            frames: u32,
            mut each: impl FnMut(u32, &Frame, Vector2<f64>, &ComCalibration),
        ) {
            let omega = lipm_omega(HEIGHT);
            let (mut c, mut cd) = (Vector2::new(0.003, -0.002) + self.offset, self.v0);
            let pivot = Vector3::new(0.0, 0.0, 0.0);
            for frame in 0..frames {
                let xi = c + cd / omega;
                let z =
                    self.offset + (xi - self.offset) * 2.5 + Vector2::new(1e-3 * (0.7 * f64::from(frame)).sin(), 0.0);
                let acceleration = (c - z) * omega * omega;
                // The model's CoM as the estimate computes it with its wrong tilt: the real tree
                // turned about the soles by the inverse of the correction.
                let model_true = Vector3::new(c.x - self.offset.x, c.y - self.offset.y, HEIGHT);
                let model = pivot + self.tilt.inverse() * (model_true - pivot);
                let model_velocity = self.tilt.inverse() * Vector3::new(cd.x, cd.y, 0.0);
                let force = Vector3::new(acceleration.x, acceleration.y, GRAVITY);
                let m = Frame {
                    zmp: Vector3::new(z.x, z.y, 0.0),
                    com: model,
                    com_velocity: model_velocity,
                    omega,
                    gravity_direction: (self.tilt.inverse() * force).normalize(),
                    // The IMU accelerates with the CoM here.
                    base_position: model,
                    pivot,
                    both_in_contact: self.contact_lost_at.is_none_or(|f| frame < f),
                    yaw: self.yaw,
                };
                calibration.step(&m, DT);
                each(frame, &m, z, calibration);
                for _ in 0..50 {
                    let h = DT / 50.0;
                    let cdd = (c - z) * omega * omega;
                    c += cd * h + cdd * (0.5 * h * h);
                    cd += cdd * h;
                }
            }
        }

        fn calibrated(&self) -> ComCalibration {
            let mut calibration = ComCalibration::new(&Params::hrp4_defaults());
            self.run(&mut calibration, WINDOW.1 + RAMP_FRAMES, |_, _, _, _| {});
            calibration
        }
    }

    fn still(offset: Vector2<f64>) -> Sway {
        Sway {
            offset,
            tilt: UnitQuaternion::identity(),
            yaw: 0.0,
            v0: Vector2::new(0.01, 0.005),
            contact_lost_at: None,
        }
    }

    fn done(calibration: &ComCalibration) -> ([f64; 2], [f64; 2]) {
        match calibration.state() {
            CalibrationState::Done { offset_m, tilt_correction_rad, .. } => (offset_m, tilt_correction_rad),
            state => panic!("{state:?}"),
        }
    }

    #[test]
    fn it_finds_the_offset_of_a_swaying_pendulum_in_the_bases_frame() {
        // Facing +y (yaw 90 degrees), the real CoM 2 cm behind and 8 mm to the left of the model's:
        // in the world -x is the robot's left, -y its back.
        let yaw = std::f64::consts::FRAC_PI_2;
        let body = Vector2::new(-0.02, 0.008);
        let world = Rotation2::new(yaw) * body;
        let calibration = Sway { yaw, ..still(world) }.calibrated();
        let (offset, tilt) = done(&calibration);
        for k in 0..2 {
            assert!((offset[k] - body[k]).abs() < 2e-4, "axis {k}: {offset:?} vs {body:?}");
            assert!(tilt[k].abs() < 1e-3, "no tilt error, corrected by {tilt:?}");
        }
        // Applied in full after the ramp, in the world, turned with the base.
        let applied = calibration.offset(yaw);
        assert!((applied.xy() - world).norm() < 2e-4, "{applied:?} vs {world:?}");
        let turned = calibration.offset(0.0);
        assert!((turned.xy() - body).norm() < 2e-4, "{turned:?} vs {body:?}");
    }

    #[test]
    fn a_tilt_error_is_measured_as_a_tilt_and_not_taken_for_a_com_offset() {
        // The estimate 2 degrees off in roll and 1 in pitch (a tilted floor at start), the real
        // CoM 1 cm ahead: the correction is the tilt, the offset the 1 cm.
        let tilt = UnitQuaternion::from_euler_angles(0.0349, -0.0175, 0.0);
        let calibration = Sway { tilt, ..still(Vector2::new(0.01, 0.0)) }.calibrated();
        let (offset, correction) = done(&calibration);
        assert!((offset[0] - 0.01).abs() < 3e-4 && offset[1].abs() < 3e-4, "offset {offset:?}");
        assert!((correction[0] - 0.0349).abs() < 1e-3 && (correction[1] + 0.0175).abs() < 1e-3, "tilt {correction:?}");
        let found = UnitQuaternion::from_euler_angles(correction[0], correction[1], 0.0);
        assert!(found.angle_to(&tilt) < 1e-3, "{found:?} vs {tilt:?}");
    }

    #[test]
    fn without_the_sway_term_the_mean_alone_would_be_off() {
        // The second term matters: the mean of z - c_k alone is the offset less the sway's mean
        // acceleration over omega^2, here about a millimetre off.
        let sway = Sway { v0: Vector2::new(0.03, 0.0), ..still(Vector2::new(0.01, 0.0)) };
        let mut calibration = ComCalibration::new(&Params::hrp4_defaults());
        let mut mean = Vector2::zeros();
        sway.run(&mut calibration, WINDOW.1, |frame, m, z, _| {
            if (WINDOW.0..WINDOW.1 - 1).contains(&frame) {
                mean += (z - m.com.xy()) / f64::from(WINDOW.1 - WINDOW.0 - 1);
            }
        });
        let (offset, _) = done(&calibration);
        assert!((offset[0] - 0.01).abs() < 2e-4, "{offset:?}");
        assert!((mean.x - 0.01).abs() > 5e-4, "the mean alone {mean:?} is as good: the test shows nothing");
    }

    #[test]
    fn an_offset_within_the_resolution_is_reported_and_not_applied_and_one_beyond_it_whole() {
        // 4 mm forward, 2 mm sideways: 4.5 mm in all, within the 5 mm.
        let small = still(Vector2::new(0.004, 0.002)).calibrated();
        let CalibrationState::Done { offset_m, applied_m, .. } = small.state() else { panic!() };
        assert!((offset_m[0] - 0.004).abs() < 2e-4 && (offset_m[1] - 0.002).abs() < 2e-4, "{offset_m:?}");
        assert_eq!(applied_m, [0.0, 0.0]);
        assert_eq!(small.offset(0.0), Vector3::zeros());
        // 12 mm forward, 3 mm sideways: both axes applied, the 3 mm too.
        let large = still(Vector2::new(0.012, 0.003)).calibrated();
        let CalibrationState::Done { offset_m, applied_m, .. } = large.state() else { panic!() };
        assert!((offset_m[1] - 0.003).abs() < 2e-4 && (offset_m[0] - 0.012).abs() < 2e-4, "{offset_m:?}");
        assert_eq!(applied_m, offset_m);
        assert!((large.offset(0.0) - Vector3::new(offset_m[0], offset_m[1], 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_foot_unloading_in_the_window_stops_it_and_nothing_is_corrected() {
        let calibration = Sway { contact_lost_at: Some(WINDOW.0 + 10), ..still(Vector2::new(0.02, 0.0)) }.calibrated();
        assert_eq!(calibration.state(), CalibrationState::Stopped { frame: WINDOW.0 + 10 });
        assert_eq!(calibration.offset(0.0), Vector3::zeros());
    }

    #[test]
    fn an_offset_or_a_tilt_beyond_the_bounds_is_refused_and_off_is_off() {
        let calibration = still(Vector2::new(0.07, 0.0)).calibrated();
        assert!(
            matches!(calibration.state(), CalibrationState::Refused { offset_m, .. } if (offset_m[0] - 0.07).abs() < 1e-3)
        );
        assert_eq!(calibration.offset(0.0), Vector3::zeros());
        let tilted = Sway { tilt: UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0), ..still(Vector2::zeros()) };
        let calibration = tilted.calibrated();
        assert!(matches!(calibration.state(), CalibrationState::Refused { .. }), "{:?}", calibration.state());
        assert_eq!(calibration.offset(0.0), Vector3::zeros());
        let off = ComCalibration::new(&Params { com_calibration: false, ..Params::hrp4_defaults() });
        assert_eq!(off.state(), CalibrationState::Off);
    }
}
