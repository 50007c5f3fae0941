//! The registry of walking-pattern generators: the scenario's `generator` name to the
//! [`PatternGenerator`] the worker plans with. A new generator is one file implementing
//! [`PatternGenerator`] and one line here (and its name in the scenario's `Generator`).

use robot_model::footstep_plan::Plan;
use robot_model::scenario::Generator;

use crate::foot_guided_generator::FootGuidedGenerator;
use crate::lmpc_generator::LmpcGenerator;
use crate::vhip_generator::VhipGenerator;
use crate::walking_pattern::PatternGenerator;

/// The generator `kind` for `plan`.
pub fn generator(kind: Generator, plan: &Plan) -> Box<dyn PatternGenerator> {
    match kind {
        Generator::Lmpc => Box::new(LmpcGenerator::new(plan)),
        Generator::FootGuided => Box::new(FootGuidedGenerator),
        Generator::Vhip => Box::new(VhipGenerator::new(plan)),
    }
}
