//! The run summary of docs/design.md §9, merged from what each child process reports.

use serde_json::{json, Map, Value};

use robot_model::scenario::Scenario;

/// Distance in x and y within which the midpoint of the final soles (ground truth) must be of the
/// plan's final stance midpoint for `goal_reached` [m] (docs/design.md §9).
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
    let (mut steps_planned, steps_completed) = (count("steps_planned"), count("steps_completed"));
    let origin = json!([0.0, 0.0]);
    let mut goal = walking.and_then(|w| w.get("goal")).unwrap_or(&origin);
    // A walk on command: the worker placed the steps, and its goal is the stance it stopped in
    // (none while it walks on at the end of the run: the goal is then missed).
    let command = get(worker, "command");
    if let Some(c) = command {
        steps_planned = c.get("steps_planned").and_then(Value::as_u64).unwrap_or(0);
        goal = c.get("goal").unwrap_or(&Value::Null);
    }
    // Where the walk put the feet: the midpoint of the final soles. Not the base: in the
    // half-sitting posture the base stands 1.5 to 3 cm behind the soles' midpoint, and with a CoM
    // that differs from the model's, balancing the real CoM moves it further.
    let final_stance = get(hal, "final_sole_positions").and_then(stance_midpoint);
    let offset = final_stance.as_ref().and_then(|stance| goal_offset(stance, goal));
    let goal_reached = fell == Some(false)
        && offset.is_some_and(|(x, y)| {
            steps_completed == steps_planned && x.abs() <= GOAL_TOLERANCE_M && y.abs() <= GOAL_TOLERANCE_M
        });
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
        // Midpoint of the final soles (ground truth) and its offset from the goal, x and y [m].
        "final_stance_position": final_stance,
        "goal_offset_m": offset.map(|(x, y)| [x, y]),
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

/// The midpoint of the two soles of `[[x, y, z]; 2]`, as a JSON array.
fn stance_midpoint(soles: &Value) -> Option<Value> {
    let coordinate = |f: usize, k: usize| soles.get(f)?.get(k)?.as_f64();
    let mid = (0..3).map(|k| Some(0.5 * (coordinate(0, k)? + coordinate(1, k)?))).collect::<Option<Vec<f64>>>()?;
    Some(json!(mid))
}

/// A position's horizontal offset from the goal `(x, y)` [m], from their JSON arrays.
fn goal_offset(base: &Value, goal: &Value) -> Option<(f64, f64)> {
    let xy = |v: &Value| Some((v.get(0)?.as_f64()?, v.get(1)?.as_f64()?));
    let ((x, y), (gx, gy)) = (xy(base)?, xy(goal)?);
    Some((x - gx, y - gy))
}

/// What a newcomer wants to know at the end of `stack run`, one line each: the walk's steps and
/// how far from its goal it ended (or the fall and its time), and where the log is with the
/// command that draws it.
pub fn outcome_lines(summary: &Value, log: Option<&std::path::Path>) -> Vec<String> {
    let mut lines = Vec::new();
    let fall = summary["fall_time_s"].as_f64();
    let walking = &summary["processes"]["rt_loop"]["walking"];
    let offset = summary["goal_offset_m"].as_array().and_then(|o| Some((o.first()?.as_f64()?, o.get(1)?.as_f64()?)));
    let fell = fall.map(|t| format!("fell at t={t:.2} s"));
    if walking.is_object() {
        let steps = format!("{} of {} steps", summary["steps_completed"], summary["steps_planned"]);
        let end = match (fell, offset) {
            (Some(fell), _) => fell,
            (None, Some((dx, dy))) => {
                let verdict = if summary["goal_reached"] == true { "goal reached" } else { "goal missed" };
                format!(
                    "{verdict}: the feet ended {:.1} cm from the goal ({:+.1} cm in x, {:+.1} cm in y; tolerance {:.0} cm)",
                    dx.hypot(dy) * 100.0,
                    dx * 100.0,
                    dy * 100.0,
                    GOAL_TOLERANCE_M * 100.0
                )
            }
            (None, None) => "standing at the end (no ground truth to measure the goal)".to_string(),
        };
        lines.push(format!("walk: {steps}, {end}"));
    } else {
        lines.push(format!("stand: {}", fell.unwrap_or_else(|| "standing at the end".to_string())));
    }
    if let Some(log) = log {
        lines.push(format!(
            "log: {log} (figures: `stack plot {log} --out DIR`; animation: `stack render {log} --out run.gif`; 3D view: open it in Foxglove with docs/foxglove/layout.json)",
            log = log.display()
        ));
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk(fall: Option<f64>, offset: [f64; 2], reached: bool) -> Value {
        json!({
            "fall_time_s": fall,
            "goal_offset_m": offset,
            "steps_completed": 9,
            "steps_planned": 11,
            "goal_reached": reached,
            "processes": {"rt_loop": {"walking": {"goal": [2.0, 0.0, 0.0]}}},
        })
    }

    #[test]
    fn the_outcome_says_steps_and_the_distance_to_the_goal_or_the_fall() {
        let lines = outcome_lines(&walk(None, [-0.03, 0.04], true), Some(std::path::Path::new("run.mcap")));
        assert_eq!(lines[0], "walk: 9 of 11 steps, goal reached: the feet ended 5.0 cm from the goal (-3.0 cm in x, +4.0 cm in y; tolerance 5 cm)");
        assert!(lines[1].starts_with("log: run.mcap (figures: `stack plot run.mcap --out DIR`"), "{}", lines[1]);
        assert!(lines[1].contains("`stack render run.mcap --out run.gif`"), "{}", lines[1]);
        let lines = outcome_lines(&walk(Some(7.066), [-1.0, 0.0], false), None);
        assert_eq!(lines, ["walk: 9 of 11 steps, fell at t=7.07 s"]);
        let stand = json!({"fall_time_s": null, "processes": {"rt_loop": {}}});
        assert_eq!(outcome_lines(&stand, None), ["stand: standing at the end"]);
    }
}
