//! The standing pattern: the CoM held where the request puts it, the ZMP under it, in double
//! support. It is the pattern the worker answers with when there is no footstep plan, and the
//! first valid pattern it can always publish (anytime planning).

use robot_model::pendulum::{lipm_omega, GRAVITY};
use shm_types::{ContactPhase, PlanRequest, Preview, PreviewSample, PREVIEW_CAPACITY};

/// Parameters of the standing pattern.
#[derive(Debug, Clone, Copy)]
pub struct Params {
    /// Time between samples [ns].
    pub sample_period_ns: u64,
    /// Lowest CoM height accepted from a request [m]; below it the request is not a standing
    /// robot and the height is clamped.
    pub min_com_height: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self { sample_period_ns: robot_model::scenario::CONTROL_PERIOD_NS, min_com_height: 0.3 }
    }
}

/// Writes into `preview` a standing pattern answering `request` (start at the request's cycle).
pub fn plan_once(params: &Params, request: &PlanRequest, preview: &mut Preview) {
    let height = request.com[2].max(params.min_com_height);
    let omega = lipm_omega(height);
    let com = [request.com[0], request.com[1], height];
    let sample = PreviewSample {
        com,
        com_velocity: [0.0; 3],
        com_acceleration: [0.0; 3],
        zmp: [com[0], com[1], 0.0],
        dcm: com,
        omega,
        lambda: GRAVITY / height,
        left_foot_ratio: 0.5,
        phase: ContactPhase::DoubleSupport.raw(),
        ..PreviewSample::zeroed()
    };
    preview.request_seq = request.header.seq;
    preview.start_cycle = request.cycle;
    preview.sample_period_ns = params.sample_period_ns;
    preview.sample_count = PREVIEW_CAPACITY as u32;
    preview.samples.fill(sample);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_standing_pattern_is_an_equilibrium_of_the_lipm() {
        let mut request = PlanRequest::zeroed();
        request.header.seq = 7;
        request.cycle = 40;
        request.com = [0.01, -0.002, 0.78];
        let mut preview = Preview::zeroed();
        plan_once(&Params::default(), &request, &mut preview);
        assert_eq!(preview.request_seq, 7);
        assert_eq!(preview.start_cycle, 40);
        for s in &preview.samples {
            // LIPM: cdd = omega^2 (c - z) = 0 at equilibrium, and xi = c when cdot = 0.
            let omega2 = s.omega * s.omega;
            assert!((omega2 * (s.com[0] - s.zmp[0])).abs() < 1e-12);
            assert_eq!(s.dcm, s.com);
            assert!((omega2 - s.lambda).abs() < 1e-9);
        }
    }
}
