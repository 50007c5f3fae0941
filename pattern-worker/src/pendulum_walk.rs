//! Every generator of the registry ([`crate::generators`]) on an ideal pendulum along a footstep
//! plan, as the stack runs it: the worker's own entry point ([`WalkingPattern::plan_once`])
//! re-plans every [`REPLAN_CYCLES`] from the reference (the request the rt-loop sends), and the
//! pendulum tracks the reference with the rt-loop's DCM feedback. So a new generator, one file
//! and one registry line, is walked and pushed here with nothing else to write.
//!
//! The pendulum is the variable-height one, `cdd = lambda (c - r) + g` horizontally, with the
//! reference's stiffness `lambda` (the LIPM generators' `g / h`, the VHIP's own) and the contact
//! point `r` held over each 5 ms period and integrated exactly; its height follows the
//! reference's (the position-controlled robot's CoM height is tracked). The contact point is the
//! DCM feedback `r = z_ref + (1 + kp / omega) (xi - xi_ref)` with the rt-loop's proportional gain
//! ([`DcmFeedbackParams::kp`]), clamped into the timeline's ZMP box (the sole: an ankle cannot
//! push beyond it). Velocity impulses push the CoM at given instants. A walk passes when the CoM
//! ends within 1 cm of the final stance's midpoint, at rest within 1 cm/s.
//!
//! The pendulum benchmark of issue 5 ([`crate::pendulum_harness`]) is the other harness: its
//! schedule is not a footstep plan (a pendulum there steps onto each footstep at once, without a
//! swing), and it closes each generator's core on the measured state without a stabilizer.

use nalgebra::Vector2;
use robot_model::footstep_plan::Plan;
use robot_model::pendulum::lipm_step;
use robot_model::scenario::{Generator, CONTROL_PERIOD_S};
use robot_model::stabilizer::DcmFeedbackParams;
use robot_model::RobotConfig;
use shm_types::{PlanRequest, Preview, PreviewSample};

use crate::pendulum_harness::apply_impulses;
use crate::walking_pattern::WalkingPattern;

/// Standing time after the plan's end before the final state is measured [s].
pub const SETTLE_S: f64 = 1.5;
/// Re-planning period [cycles]: the scenario's default `rt.replan_every_cycles`.
pub const REPLAN_CYCLES: usize = 20;

/// What a walk on the pendulum measured.
#[derive(Debug, Clone, PartialEq)]
pub struct WalkOutcome {
    /// Periods run.
    pub periods: usize,
    /// Periods in which the DCM feedback asked for a ZMP outside the box (clamped).
    pub saturated_periods: usize,
    /// Largest horizontal DCM error [m].
    pub dcm_error_max: f64,
    /// Horizontal distance of the final CoM to the final stance's midpoint [m].
    pub final_com_error: f64,
    /// Final CoM speed, horizontal [m/s].
    pub final_com_speed: f64,
}

impl WalkOutcome {
    /// The pass criteria of the module documentation.
    pub fn passed(&self) -> bool {
        self.final_com_error < 0.01 && self.final_com_speed < 0.01
    }
}

/// Walks `plan` for the soles of `config` with `generator` on the pendulum, from rest at the
/// plan's CoM height over its initial stance, with CoM velocity `impulses` (time [s], change
/// [m/s] horizontally).
pub fn run(plan: &Plan, config: &RobotConfig, generator: Generator, impulses: &[(f64, [f64; 2])]) -> WalkOutcome {
    let kp = DcmFeedbackParams::hrp4_defaults().kp;
    let mut pattern = WalkingPattern::new(plan, config, generator);
    let start = pattern.timeline().at(0.0).zmp;
    let end_time = pattern.timeline().end() + SETTLE_S;
    let goal = pattern.timeline().at(end_time).zmp;
    let height = pattern.timeline().com_height();
    let (mut c, mut cd) = (start.xy(), Vector2::zeros());
    let mut preview = Box::new(Preview::zeroed());
    let mut request = PlanRequest::zeroed();
    request.com = [c.x, c.y, start.z + height];
    let mut planned_at = 0;
    let periods = (end_time / CONTROL_PERIOD_S).round() as usize;
    let mut outcome =
        WalkOutcome { periods, saturated_periods: 0, dcm_error_max: 0.0, final_com_error: 0.0, final_com_speed: 0.0 };
    let mut impulses = impulses.to_vec();
    for k in 0..periods {
        let t = k as f64 * CONTROL_PERIOD_S;
        apply_impulses(&mut impulses, t, &mut cd);
        // The worker re-plans from the reference, as the rt-loop requests it.
        if k % REPLAN_CYCLES == 0 {
            if k > 0 {
                let s = preview.samples[k - planned_at];
                (request.com, request.com_velocity, request.com_acceleration) =
                    (s.com, s.com_velocity, s.com_acceleration);
            }
            request.cycle = k as u64;
            request.pattern_cycle = k as u64;
            pattern.plan_once(&request, &mut preview);
            planned_at = k;
        }
        let s: PreviewSample = preview.samples[k - planned_at];
        let omega = s.lambda.sqrt();
        let (xi, xi_ref) = (
            c + cd / omega,
            Vector2::new(s.com[0], s.com[1]) + Vector2::new(s.com_velocity[0], s.com_velocity[1]) / omega,
        );
        outcome.dcm_error_max = outcome.dcm_error_max.max((xi - xi_ref).norm());
        let wanted = Vector2::new(s.zmp[0], s.zmp[1]) + (xi - xi_ref) * (1.0 + kp / omega);
        let r = pattern.timeline().at(t).zmp_box.clamp(&wanted);
        if r != wanted {
            outcome.saturated_periods += 1;
        }
        lipm_step(&mut c, &mut cd, &r, omega, CONTROL_PERIOD_S);
    }
    outcome.final_com_error = (c - goal.xy()).norm();
    outcome.final_com_speed = cd.norm();
    outcome
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every generator the scenario can name: a generator added to the registry is walked here.
    const GENERATORS: [Generator; Generator::ALL.len()] = Generator::ALL;

    fn plan(name: &str) -> (Plan, RobotConfig) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../plans").join(name);
        (Plan::from_file(&path, &model, &config).unwrap(), config)
    }

    #[test]
    fn every_registered_generator_walks_the_plans_on_the_pendulum() {
        for name in ["walk_forward_2m.toml", "lateral_turn.toml", "hrp4_staircase.toml"] {
            let (plan, config) = plan(name);
            for generator in GENERATORS {
                let o = run(&plan, &config, generator, &[]);
                eprintln!("{name} {generator:?}: {o:?}");
                // Unpushed, the pendulum follows the reference (the LMPC's preview is a
                // cart-table, whose ZMP moves within a period: about 1 mm of DCM error).
                assert!(o.passed() && o.dcm_error_max < 0.003, "{name}, {generator:?}: {o:?}");
            }
        }
    }

    #[test]
    fn a_push_within_what_the_sole_can_take_is_absorbed_and_one_beyond_it_is_not() {
        // At 4.0 s of the 2 m walk (a single support): 0.03 m/s sideways and 0.08 m/s forward are
        // caught by the DCM feedback within the sole; 0.08 m/s sideways needs a ZMP beyond the
        // sole, which an ankle cannot give (the walk does not end on its goal).
        let (plan, config) = plan("walk_forward_2m.toml");
        for generator in GENERATORS {
            let caught = run(&plan, &config, generator, &[(4.0, [0.0, 0.03]), (6.3, [0.08, 0.0])]);
            assert!(caught.passed() && caught.saturated_periods > 0, "{generator:?}: {caught:?}");
            let beyond = run(&plan, &config, generator, &[(4.0, [0.0, 0.08])]);
            assert!(!beyond.passed(), "{generator:?}: {beyond:?}");
        }
    }
}
