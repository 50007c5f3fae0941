//! The run summary of docs/design.md §9, merged from what each child process reports.

use serde_json::{json, Map, Value};

use robot_model::scenario::Scenario;

/// Distance in x and y within which the final base must be of the final stance midpoint for
/// `goal_reached` [m] (docs/design.md §9).
pub const GOAL_TOLERANCE_M: f64 = 0.05;

/// What the supervisor itself observed.
#[derive(Debug, Clone, Default)]
pub struct SupervisorReport {
    /// Wall time of the whole run [s].
    pub wall_time_s: f64,
    /// Faults, one line each, in the order they happened.
    pub faults: Vec<String>,
    /// The iceoryx2 domain of the run.
    pub domain: String,
    /// Stale nodes found and removed before start.
    pub stale_nodes_removed: usize,
    /// Worker restarts.
    pub worker_restarts: u32,
}

fn get<'a>(v: &'a Option<Value>, key: &str) -> Option<&'a Value> {
    v.as_ref().and_then(|v| v.get(key)).filter(|v| !v.is_null())
}

/// Builds the summary object.
pub fn build(
    scenario: &Scenario,
    report: &SupervisorReport,
    hal: &Option<Value>,
    rt: &Option<Value>,
    worker: &Option<Value>,
    logger: &Option<Value>,
) -> Value {
    let mut faults = report.faults.clone();
    for child in [hal, rt] {
        if let Some(list) = get(child, "faults").and_then(Value::as_array) {
            faults.extend(list.iter().filter_map(|f| f.as_str().map(str::to_string)));
        }
    }
    let fell = get(hal, "fell").and_then(Value::as_bool);
    let final_base = get(hal, "final_base_position").cloned();
    // The rt-loop reports the plan's steps and goal (the final stance midpoint); without a plan
    // the final stance is the initial one, centred on the origin.
    let walking = get(rt, "walking");
    let count = |key: &str| walking.and_then(|w| w.get(key)).and_then(Value::as_u64).unwrap_or(0);
    let (steps_planned, steps_completed) = (count("steps_planned"), count("steps_completed"));
    let goal = walking
        .and_then(|w| w.get("goal"))
        .and_then(Value::as_array)
        .map(|g| [g[0].as_f64().unwrap_or(f64::NAN), g[1].as_f64().unwrap_or(f64::NAN)])
        .unwrap_or([0.0; 2]);
    let goal_reached = match (&final_base, fell) {
        (Some(Value::Array(p)), Some(false)) if p.len() == 3 => {
            let x = p[0].as_f64().unwrap_or(f64::NAN) - goal[0];
            let y = p[1].as_f64().unwrap_or(f64::NAN) - goal[1];
            steps_completed == steps_planned && x.abs() <= GOAL_TOLERANCE_M && y.abs() <= GOAL_TOLERANCE_M
        }
        _ => false,
    };
    let compute = get(rt, "cycle_compute_us").map(|c| json!({"p50": c["p50"], "p99": c["p99"], "max": c["max"]}));
    let mut processes = Map::new();
    for (name, v) in [("hal", hal), ("rt_loop", rt), ("pattern_worker", worker), ("logger", logger)] {
        processes.insert(name.to_string(), v.clone().unwrap_or(Value::Null));
    }
    json!({
        "scenario": scenario.name,
        // No walking generator runs without a footstep plan: the worker answers with the
        // standing pattern (see "pattern").
        "generator": if scenario.plan.is_some() { json!(scenario.generator_name()) } else { Value::Null },
        "pattern": if scenario.plan.is_some() { scenario.generator_name() } else { "standing" },
        "stabilizer": scenario.stabilizer_name(),
        "mode": scenario.mode_name(),
        "sim_time_s": get(hal, "sim_time_s"),
        "cycles": get(rt, "cycles"),
        "deadline_misses": get(rt, "deadline_misses"),
        "longest_stall_ms": get(rt, "longest_stall_ms"),
        "fell": fell,
        "fall_time_s": get(hal, "fall_time_s"),
        // Links other than the feet touching the scene before a fall (null without a simulation).
        "body_contact_periods": get(hal, "body_contact_periods"),
        "first_body_contact": get(hal, "first_body_contact"),
        "steps_planned": steps_planned,
        "steps_completed": steps_completed,
        "goal_reached": goal_reached,
        "final_base_position": final_base,
        // Estimated DCM against the reference; measured ZMP against the support edge.
        "dcm_error_rms_m": get(rt, "dcm_error_rms_m"),
        "dcm_error_max_m": get(rt, "dcm_error_max_m"),
        "zmp_saturation_ratio": get(rt, "zmp_saturation_ratio"),
        // Smallest distance of the measured ZMP to the support edge (negative: outside).
        "zmp_margin_min_m": get(rt, "zmp_margin_min_m"),
        "cycle_compute_us": compute,
        "preview_age_max_cycles": get(rt, "preview_age_max_cycles"),
        "heap_allocations_in_loop": get(rt, "heap_allocations_in_loop"),
        "wall_time_s": report.wall_time_s,
        // Null when the run was not logged.
        "logger_dropped": get(logger, "logger_dropped"),
        "faults": faults,
        "domain": report.domain,
        "stale_nodes_removed": report.stale_nodes_removed,
        "worker_restarts": report.worker_restarts,
        "processes": processes,
    })
}
