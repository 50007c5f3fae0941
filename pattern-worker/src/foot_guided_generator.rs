//! The `foot-guided` generator: [`crate::foot_guided::tracking_zmp`] re-evaluated every 5 ms
//! sample along the preview, from the request's CoM position and velocity, with the time left in
//! the current phase, clamped into the ZMP box, the LIPM integrated exactly over each sample; in
//! the final stance a DCM feedback onto the final stance midpoint. It never fails, and plans the
//! preview of any generator that does.

use robot_model::pendulum::lipm_step;
use robot_model::scenario::CONTROL_PERIOD_S;
use shm_types::Preview;

use crate::walking_pattern::{guided_zmp, sample, ComState, PatternGenerator, Planning};

/// Foot-guided control (no state of its own).
pub struct FootGuidedGenerator;

impl PatternGenerator for FootGuidedGenerator {
    fn plan(&mut self, planning: &mut Planning<'_>, t0: f64, com: &ComState, preview: &mut Preview) -> bool {
        let dt = CONTROL_PERIOD_S;
        let omega = planning.omega;
        let (mut c, mut cd) = (com.c.xy(), com.cd.xy());
        for k in 0..preview.samples.len() {
            let t = t0 + k as f64 * dt;
            let i = planning.timeline.at(t);
            let xi = c + cd / omega;
            let clamped = guided_zmp(planning.timeline, planning.counts, &i, t, &xi, omega);
            let cdd = (c - clamped) * (omega * omega);
            preview.samples[k] = sample(planning.timeline, omega, t, c, cd, cdd, clamped);
            lipm_step(&mut c, &mut cd, &clamped, omega, dt);
        }
        true
    }
}
