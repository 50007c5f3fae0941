//! The estimation stage of the rt-loop's cycle: the state estimate of each valid frame, anchored
//! on the soles the walk stands on (docs/design.md §5 steps 1-2), and its part of the telemetry.

use robot_model::Model;
use rt_support::component::Component;
use shm_types::{SensorFrame, Telemetry, LEFT, RIGHT};

use crate::anchor_estimate::AnchorEstimate;
use crate::footstep_follower::FootState;
use crate::stats::RunStats;
use crate::support_area;

/// The estimate, and whether this cycle's frame updated it.
pub struct Observer {
    /// The state estimate.
    pub estimate: AnchorEstimate,
    updated: bool,
}

/// What the estimate reads in a cycle.
pub struct ObserverInput<'a> {
    /// The robot model.
    pub model: &'a Model,
    /// The newest frame.
    pub frame: &'a SensorFrame,
    /// Whether the watchdog accepted it (a rejected frame leaves the estimate as it was).
    pub valid: bool,
    /// Walking: the soles on the ground, as last commanded.
    pub feet: Option<&'a FootState>,
}

impl Observer {
    /// The stage over an estimate already initialised on the first frame.
    pub fn new(estimate: AnchorEstimate) -> Self {
        Self { estimate, updated: false }
    }
}

impl Component<Telemetry, RunStats> for Observer {
    type Input<'a> = ObserverInput<'a>;
    type Output = ();

    fn process(&mut self, input: ObserverInput<'_>) {
        self.updated = input.valid;
        if input.valid {
            if let Some(state) = input.feet {
                self.estimate.set_anchor(state.anchors, state.anchor_weight_left());
            }
            self.estimate.update(input.model, input.frame);
        }
    }

    fn postprocess(&self, t: &mut Telemetry, stats: &mut RunStats) {
        let e = &self.estimate;
        t.com = e.com.into();
        t.com_velocity = e.com_velocity.into();
        t.dcm = e.dcm.into();
        t.zmp = e.zmp.into();
        for f in [LEFT, RIGHT] {
            t.sole_position[f] = e.feet[f].pose.translation.vector.into();
            t.sole_yaw[f] = e.feet[f].pose.rotation.euler_angles().2;
            t.foot_force_z[f] = e.foot_force_z[f];
            t.foot_contact[f] = u32::from(e.contact[f]);
        }
        t.base_tilt = e.tilt;
        t.base_position = e.base.translation.vector.into();
        let r = e.base.rotation;
        t.base_orientation = [r.w, r.i, r.j, r.k];
        if self.updated {
            stats.max_base_tilt = stats.max_base_tilt.max(e.tilt[0].hypot(e.tilt[1]));
        }
        // The ZMP's margin to the support's edge, and its saturation there.
        t.zmp_support_margin = 0.0;
        t.zmp_saturated = 0;
        if let (Some(area), true) = (e.support.as_ref(), self.updated) {
            let margin = area.signed_distance(&nalgebra::Vector2::new(e.zmp.x, e.zmp.y));
            t.zmp_support_margin = margin;
            t.zmp_saturated = u32::from(margin < support_area::SATURATION_MARGIN_M);
            stats.record_zmp_margin(margin, t.zmp_saturated != 0);
        }
    }

    fn stop(&mut self, stats: &mut RunStats) {
        stats.com_calibration = Some(self.estimate.com_calibration());
    }
}
