//! Attitude of the waist IMU from its gyro and accelerometer (docs/design.md §5 step 2): a
//! complementary filter in the manner of Mahony's, as hrpsys-based robots estimate it (they do not
//! read an attitude sensor). Allocation-free.
//!
//! The orientation `q` (IMU frame to world) integrates the gyro over each period; the
//! accelerometer's specific
//! force, rotated into the world by `q`, should point along the known acceleration of the IMU plus
//! gravity's reaction (`a + g e_z`); the rotation between the two is fed back as an angular rate
//! `(1 / time_constant)` times its axis, in the IMU frame. So the tilt follows the gyro at high
//! frequency and the accelerometer below `1 / (2 pi time_constant)`; the yaw, which gravity does not
//! observe, is the gyro's integral (the estimate uses roll and pitch only). A specific force far
//! from gravity's magnitude (an impact, a push, a fall) is not trusted: the correction is scaled
//! down linearly from a departure of `accel_gate` to none at twice that.
//!
//! The known acceleration is the walking pattern's planned CoM acceleration, not one derived from
//! the estimate itself: an acceleration computed from the estimated CoM and the measured ZMP
//! (`omega^2 (c - z)`) moves with the tilt error (a tilt error `d` shifts the estimated CoM by about
//! `h d`, hence that acceleration by `g d`) and cancels exactly the accelerometer's view of the
//! tilt, so the error is no longer observed (measured: a 0.8 degree pitch bias standing).
//!
//! The estimate starts upright (a simulated robot starts exactly upright; on the robot, a start-up
//! calibration standing still is the way to a known initial tilt and gyro bias: not built yet).
//!
//! The time constant, measured in the closed loop (lockstep, noisy sensors, tilt error against
//! the simulation's ground truth): the accelerometer sees the waist's accelerations that the
//! pattern does not predict (swing-leg reaction, touchdown transients), so a faster correction is
//! a larger error, and the stabilizer acting on the resulting CoM error makes it larger still. On
//! the 2 m walk the tilt error is 1.10 / 0.77 / 0.50 / 0.36 degrees RMS with 1 / 2 / 4 / 8 s; the
//! staircase falls with 2 s and climbs with 4 and 8 s; a start-up phase at 0.25 s made standing
//! oscillate. 8 s is the default; its cost is the gyro's bias: a constant bias `b` leaves a tilt
//! error `b tau` (0.001 rad/s: 0.46 degrees), which the start-up calibration is to remove.

use nalgebra::{UnitQuaternion, Vector3};
use robot_model::pendulum::GRAVITY;

/// Parameters (the defaults are the project's; not yet in the robot configuration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeParams {
    /// Time constant of the accelerometer correction [s].
    pub time_constant_s: f64,
    /// Departure of the specific force's magnitude from g beyond which the accelerometer's weight
    /// falls off [m/s^2].
    pub accel_gate: f64,
}

impl Default for AttitudeParams {
    fn default() -> Self {
        Self { time_constant_s: 8.0, accel_gate: 2.0 }
    }
}

/// The filter's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeEstimator {
    /// Orientation of the IMU frame in the world.
    pub orientation: UnitQuaternion<f64>,
    /// The previous sample's gyro reading (the rate at the start of the period) [rad/s].
    previous_gyro: Option<Vector3<f64>>,
}

impl Default for AttitudeEstimator {
    fn default() -> Self {
        Self::new()
    }
}

impl AttitudeEstimator {
    /// A filter starting upright.
    pub const fn new() -> Self {
        Self {
            orientation: UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.0, 0.0, 0.0, 0.0)),
            previous_gyro: None,
        }
    }

    /// One sample: `gyro` [rad/s] and `specific_force` [m/s^2] in the IMU frame, `acceleration`
    /// the IMU's known linear acceleration in the world [m/s^2] (zero when unknown), `dt` [s].
    /// Starts upright, yaw zero.
    pub fn update(
        &mut self,
        params: &AttitudeParams,
        gyro: &Vector3<f64>,
        specific_force: &Vector3<f64>,
        acceleration: &Vector3<f64>,
        dt: f64,
    ) -> UnitQuaternion<f64> {
        let norm = specific_force.norm();
        let target = acceleration + Vector3::new(0.0, 0.0, GRAVITY);
        let time_constant = params.time_constant_s;
        // Propagate over the period with the gyro (the mean of the rates at its ends: the end rate
        // alone leads a rotation that speeds up by half a period's rate change per period), then
        // correct with this sample's specific force.
        // The first sample starts the integral.
        if let Some(previous) = self.previous_gyro.replace(*gyro) {
            self.orientation *= UnitQuaternion::from_scaled_axis(0.5 * (previous + gyro) * dt);
        }
        if norm > 1e-6 && target.norm() > 1e-6 {
            let measured = self.orientation * (specific_force / norm);
            let axis = measured.cross(&target.normalize());
            let departure = (norm - GRAVITY).abs();
            let trust = (2.0 - departure / params.accel_gate).clamp(0.0, 1.0);
            let correction = self.orientation.inverse() * axis * (trust / time_constant);
            self.orientation *= UnitQuaternion::from_scaled_axis(correction * dt);
        }
        self.orientation.renormalize_fast();
        self.orientation
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;

    /// The specific force an IMU at `orientation` reads while accelerating at `a` (world).
    fn reading(orientation: &UnitQuaternion<f64>, a: &Vector3<f64>) -> Vector3<f64> {
        orientation.inverse() * (a + Vector3::new(0.0, 0.0, GRAVITY))
    }

    fn tilt_error(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
        // The angle between the two frames' z axes: what roll and pitch see.
        (a * Vector3::z()).angle(&(b * Vector3::z()))
    }

    #[test]
    fn a_wrong_initial_tilt_converges_at_the_time_constant() {
        let params = AttitudeParams { time_constant_s: 0.5, ..AttitudeParams::default() };
        let truth = UnitQuaternion::from_euler_angles(0.05, 0.02, 0.0);
        let mut f = AttitudeEstimator::new();
        let e0 = tilt_error(&f.orientation, &truth);
        let mut after = 0.0;
        for k in 1..=200 {
            f.update(&params, &Vector3::zeros(), &reading(&truth, &Vector3::zeros()), &Vector3::zeros(), DT);
            if k == 100 {
                after = tilt_error(&f.orientation, &truth);
            }
        }
        // First order with time constant 0.5 s (small angles): exp(-1) after 0.5 s.
        assert!((after / e0 - (-1.0f64).exp()).abs() < 0.02, "{after} / {e0}");
        assert!(tilt_error(&f.orientation, &truth) < 0.2 * e0);
    }

    #[test]
    fn a_rotation_is_followed_by_the_gyro_and_a_known_acceleration_does_not_tilt_the_estimate() {
        let params = AttitudeParams::default();
        let mut truth = UnitQuaternion::identity();
        let mut f = AttitudeEstimator::new();
        // A smoothly varying body rate, integrated finely for the truth; the filter sees it every
        // period, with a swaying acceleration it is told about (as the rt-loop's reference).
        let rate = |t: f64| Vector3::new(0.3 * (2.0 * t).cos(), -0.2 * (3.0 * t).sin(), 0.5 * (1.5 * t).cos());
        let mut worst: f64 = 0.0;
        for k in 0..400 {
            let t = k as f64 * DT;
            if k > 0 {
                for m in 0..100 {
                    let s = t - DT + (m as f64 + 0.5) * DT / 100.0;
                    truth *= UnitQuaternion::from_scaled_axis(rate(s) * DT / 100.0);
                }
            }
            let a = Vector3::new(1.5 * (3.0 * t).sin(), 0.8 * (2.0 * t).cos(), 0.0);
            f.update(&params, &rate(t), &reading(&truth, &a), &a, DT);
            worst = worst.max(tilt_error(&f.orientation, &truth));
        }
        // The trapezoidal rule's error over 2 s of these rates.
        assert!(worst < 2e-5, "{worst}");
    }

    #[test]
    fn an_unknown_acceleration_tilts_the_estimate_far_less_than_the_accelerometer_alone() {
        // A lateral sway of 0.7 m/s^2 at 0.5 Hz that the filter is not told about: the
        // accelerometer alone would be 4 degrees off at its peaks.
        let params = AttitudeParams::default();
        let truth = UnitQuaternion::identity();
        let mut f = AttitudeEstimator::new();
        f.update(&params, &Vector3::zeros(), &Vector3::new(0.0, 0.0, GRAVITY), &Vector3::zeros(), DT);
        let mut worst: f64 = 0.0;
        for k in 0..6000 {
            let t = k as f64 * DT;
            let a = Vector3::new(0.0, 0.7 * (std::f64::consts::PI * t).sin(), 0.0);
            f.update(&params, &Vector3::zeros(), &reading(&truth, &a), &Vector3::zeros(), DT);
            if t > 10.0 {
                worst = worst.max(tilt_error(&f.orientation, &truth));
            }
        }
        // In steady state, a first-order low-pass of the accelerometer's tilt: the gain at
        // omega = pi rad/s is 1 / sqrt(1 + (omega tau)^2).
        let alone = (0.7f64 / GRAVITY).atan();
        let gain = 1.0 / (1.0 + (std::f64::consts::PI * params.time_constant_s).powi(2)).sqrt();
        assert!((worst / alone - gain).abs() < 0.02, "{worst} rad against {alone}: {} vs {gain}", worst / alone);
    }

    #[test]
    fn a_robot_in_free_fall_stays_where_it_was() {
        let params = AttitudeParams::default();
        let mut f = AttitudeEstimator::new();
        // Noise only: a sensor reading nothing (held in the air, falling) is not trusted.
        for _ in 0..10 {
            f.update(&params, &Vector3::zeros(), &Vector3::new(0.03, -0.04, 0.05), &Vector3::zeros(), DT);
        }
        assert!(tilt_error(&f.orientation, &UnitQuaternion::identity()) < 1e-6);
    }

    #[test]
    fn an_impact_is_not_trusted() {
        let params = AttitudeParams::default();
        let mut f = AttitudeEstimator::new();
        // 50 m/s^2 sideways for 20 ms.
        for _ in 0..4 {
            f.update(&params, &Vector3::zeros(), &Vector3::new(0.0, 50.0, GRAVITY), &Vector3::zeros(), DT);
        }
        assert!(tilt_error(&f.orientation, &UnitQuaternion::identity()) < 1e-4);
    }
}
