//! Imperfections of the simulated sensors (scenario `[sensors]`): Gaussian noise, constant bias,
//! latency in cycles and frame dropouts, all drawn from one seeded generator so that a lockstep
//! run is reproducible bit for bit.
//!
//! Applied by the HAL process to the frames of the simulation backend, never on the robot.

use robot_model::scenario::Sensors;
use shm_types::{SensorFrame, MAX_JOINTS};

/// A small, fast, seedable generator (PCG-XSH-RR 64/32), enough for sensor noise; written here to
/// keep the stream independent of any crate's version.
#[derive(Debug, Clone)]
pub struct Pcg32 {
    state: u64,
    spare_normal: Option<f64>,
}

impl Pcg32 {
    const MULTIPLIER: u64 = 6_364_136_223_846_793_005;
    const INCREMENT: u64 = 1_442_695_040_888_963_407;

    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        let mut g = Self { state: 0, spare_normal: None };
        g.next_u32();
        g.state = g.state.wrapping_add(seed);
        g.next_u32();
        g
    }

    /// Next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(Self::MULTIPLIER).wrapping_add(Self::INCREMENT);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        (f64::from(self.next_u32()) + 0.5) / 4_294_967_296.0
    }

    /// Standard normal (Box-Muller, pairs cached).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let theta = 2.0 * std::f64::consts::PI * u2;
        self.spare_normal = Some(r * theta.sin());
        r * theta.cos()
    }
}

/// Most cycles of latency the model holds.
pub const MAX_LATENCY_CYCLES: usize = 20;

/// The sensor imperfections of one run.
#[derive(Debug, Clone)]
pub struct SensorModel {
    params: Sensors,
    rng: Pcg32,
    history: Box<[SensorFrame; MAX_LATENCY_CYCLES + 1]>,
    /// Frames measured so far: the latency's history slot and the biases' drift time.
    measured: usize,
}

impl SensorModel {
    /// A model with the scenario's parameters and seed.
    pub fn new(params: &Sensors, seed: u64) -> Self {
        Self {
            params: params.clone(),
            rng: Pcg32::new(seed),
            history: Box::new([SensorFrame::zeroed(); MAX_LATENCY_CYCLES + 1]),
            measured: 0,
        }
    }

    /// Turns the ideal measurement `frame` into what the sensors deliver this cycle (the header
    /// is left alone). Returns `false` when the frame is dropped.
    pub fn apply(&mut self, frame: &mut SensorFrame) -> bool {
        let p = &self.params;
        let rng = &mut self.rng;
        // Run time of this measurement, for the biases' drift.
        let index = self.measured;
        self.measured += 1;
        let t = index as f64 * robot_model::scenario::CONTROL_PERIOD_S;
        let n = (frame.joint_count as usize).min(MAX_JOINTS);
        for q in &mut frame.q[..n] {
            *q += p.encoder_bias + p.encoder_noise_std * rng.normal();
        }
        for w in &mut frame.foot_wrench {
            for k in 0..3 {
                w.force[k] += p.ft_bias[k] + p.ft_bias_rate[k] * t + p.ft_noise_std * rng.normal();
                w.torque[k] += p.ft_bias[3 + k] + p.ft_bias_rate[3 + k] * t + p.ft_noise_std * rng.normal();
            }
        }
        for k in 0..3 {
            frame.imu.angular_velocity[k] +=
                p.imu_gyro_bias[k] + p.imu_gyro_bias_rate[k] * t + p.imu_gyro_noise_std * rng.normal();
            frame.imu.linear_acceleration[k] += p.imu_acc_bias[k] + p.imu_acc_noise_std * rng.normal();
        }
        let mut dropped = p.dropout_probability > 0.0 && rng.uniform() < p.dropout_probability;
        // Latency: deliver the measurement of `latency_cycles` ago; the first `latency_cycles`
        // periods have none yet and deliver nothing (repeating the first one would be a frozen
        // stream to the rt-loop's watchdog).
        let latency = (p.latency_cycles as usize).min(MAX_LATENCY_CYCLES);
        if latency > 0 {
            dropped |= index < latency;
            let header = frame.header;
            self.history[index % (MAX_LATENCY_CYCLES + 1)] = *frame;
            *frame = self.history[index.saturating_sub(latency) % (MAX_LATENCY_CYCLES + 1)];
            frame.header = header;
        }
        !dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_normal_draws_have_unit_variance_and_the_same_seed_repeats() {
        let mut g = Pcg32::new(42);
        let n = 200_000;
        let samples: Vec<f64> = (0..n).map(|_| g.normal()).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "variance {var}");
        let mut again = Pcg32::new(42);
        assert_eq!(again.normal(), samples[0]);
        assert_ne!(Pcg32::new(43).normal(), samples[0]);
    }

    #[test]
    fn latency_delivers_the_frame_of_n_cycles_ago() {
        let params = Sensors { latency_cycles: 3, ..Default::default() };
        let mut m = SensorModel::new(&params, 1);
        let mut out = Vec::new();
        for k in 0..8 {
            let mut f = SensorFrame::zeroed();
            f.joint_count = 1;
            f.q[0] = k as f64;
            f.header.seq = k;
            let delivered = m.apply(&mut f);
            assert_eq!(delivered, k >= 3, "nothing measured yet in the first 3 periods");
            assert_eq!(f.header.seq, k, "the header is the HAL's");
            if delivered {
                out.push(f.q[0]);
            }
        }
        assert_eq!(out, vec![0.0, 1.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn dropouts_happen_at_the_configured_rate() {
        let params = Sensors { dropout_probability: 0.2, ..Default::default() };
        let mut m = SensorModel::new(&params, 7);
        let dropped = (0..10_000).filter(|_| !m.apply(&mut SensorFrame::zeroed())).count();
        assert!((dropped as f64 / 10_000.0 - 0.2).abs() < 0.02, "{dropped}");
    }

    #[test]
    fn bias_and_noise_are_added() {
        let params = Sensors { ft_bias: [0.0, 0.0, 5.0, 0.0, 0.0, 0.0], encoder_noise_std: 0.01, ..Default::default() };
        let mut m = SensorModel::new(&params, 3);
        let mut f = SensorFrame::zeroed();
        f.joint_count = 2;
        m.apply(&mut f);
        assert_eq!(f.foot_wrench[0].force[2], 5.0);
        assert!(f.q[0] != 0.0 && f.q[0].abs() < 0.1);
    }

    #[test]
    fn the_biases_drift_at_their_rate() {
        let params = Sensors {
            ft_bias_rate: [0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
            imu_gyro_bias_rate: [0.0, 0.001, 0.0],
            ..Default::default()
        };
        let mut m = SensorModel::new(&params, 3);
        let mut last = SensorFrame::zeroed();
        for _ in 0..=1000 {
            last = SensorFrame::zeroed();
            m.apply(&mut last);
        }
        // Frame 1000 is measured 5 s into the run.
        assert!((last.foot_wrench[1].force[2] - 10.0).abs() < 1e-9, "{}", last.foot_wrench[1].force[2]);
        assert!((last.imu.angular_velocity[1] - 0.005).abs() < 1e-12);
        assert_eq!(last.foot_wrench[1].force[0], 0.0);
    }
}
