//! How the logged streams look in MCAP: one channel per stream, JSON messages with a JSON Schema,
//! which Foxglove decodes and plots without any plug-in (message encoding `json`, schema encoding
//! `jsonschema`). Field names follow the Rust messages of `shm-types`.

use serde_json::{json, Map, Value};
use shm_types::{GroundTruth, HalStatus, Header, JointCommand, SensorFrame, Telemetry, Wrench};

/// Topic of the telemetry stream.
pub const TELEMETRY_TOPIC: &str = "/telemetry";
/// Topic of the sensor stream.
pub const SENSORS_TOPIC: &str = "/sensors";
/// Topic of the command stream.
pub const COMMANDS_TOPIC: &str = "/commands";
/// Topic of the ground-truth stream.
pub const GROUND_TRUTH_TOPIC: &str = "/ground_truth";
/// Topic of the HAL status stream.
pub const HAL_STATUS_TOPIC: &str = "/hal_status";

fn number() -> Value {
    json!({"type": "number"})
}

fn integer() -> Value {
    json!({"type": "integer"})
}

fn array_of(items: Value, n: usize) -> Value {
    json!({"type": "array", "items": items, "minItems": n, "maxItems": n})
}

fn vec_n(n: usize) -> Value {
    array_of(number(), n)
}

fn object(fields: &[(&str, Value)]) -> Value {
    let mut props = Map::new();
    for (k, v) in fields {
        props.insert((*k).to_string(), v.clone());
    }
    json!({"type": "object", "properties": props})
}

fn header_schema() -> Value {
    object(&[("seq", integer()), ("stamp_ns", integer()), ("publish_mono_ns", integer()), ("flags", integer())])
}

fn wrench_schema() -> Value {
    object(&[("force", vec_n(3)), ("torque", vec_n(3))])
}

fn header_json(h: &Header) -> Value {
    json!({"seq": h.seq, "stamp_ns": h.stamp_ns, "publish_mono_ns": h.publish_mono_ns, "flags": h.flags})
}

fn wrench_json(w: &Wrench) -> Value {
    json!({"force": w.force, "torque": w.torque})
}

fn titled(title: &str, schema: Value) -> Vec<u8> {
    let mut s = schema;
    s["title"] = json!(title);
    s["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
    serde_json::to_vec(&s).expect("a JSON value serialises")
}

/// JSON Schema of the telemetry messages.
pub fn telemetry_schema() -> Vec<u8> {
    let stages = object(&[
        ("read_ns", integer()),
        ("observer_ns", integer()),
        ("reference_ns", integer()),
        ("control_ns", integer()),
        ("publish_ns", integer()),
    ]);
    titled(
        "hrp4.Telemetry",
        object(&[
            ("header", header_schema()),
            ("time_s", number()),
            ("cycle", integer()),
            ("sensor_seq", integer()),
            ("deadline_misses", integer()),
            ("rejected_frames", integer()),
            ("sensor_faults", integer()),
            ("heap_allocations_in_loop", integer()),
            ("pool_allocations_in_loop", integer()),
            ("wake_latency_us", number()),
            ("hal_to_rt_us", number()),
            ("compute_us", number()),
            ("stages", stages),
            ("preview_age_cycles", integer()),
            ("reference_held", integer()),
            ("safe_mode", integer()),
            ("sensor_fault_streak", integer()),
            ("com_ref", vec_n(3)),
            ("com", vec_n(3)),
            ("com_velocity", vec_n(3)),
            ("dcm_ref", vec_n(3)),
            ("dcm", vec_n(3)),
            ("zmp_ref", vec_n(3)),
            ("zmp_desired", vec_n(3)),
            ("zmp_distributed", vec_n(3)),
            ("force_desired", vec_n(3)),
            ("qp_iterations", integer()),
            ("qp_optimal", integer()),
            ("zmp", vec_n(3)),
            ("foot_wrench", array_of(wrench_schema(), 2)),
            ("sole_position", array_of(vec_n(3), 2)),
            ("sole_yaw", vec_n(2)),
            ("foot_force_z", vec_n(2)),
            ("foot_contact", array_of(integer(), 2)),
            ("foot_support", array_of(integer(), 2)),
            ("phase", integer()),
            ("step", integer()),
            ("sole_target", array_of(vec_n(3), 2)),
            ("frame_offset", vec_n(3)),
            ("base_tilt", vec_n(2)),
            ("base_position", vec_n(3)),
            ("base_orientation", vec_n(4)),
            ("foot_wrench_desired", array_of(wrench_schema(), 2)),
            ("foot_rotation_offset", array_of(vec_n(2), 2)),
            ("foot_height_offset", vec_n(2)),
            ("com_offset", vec_n(2)),
            ("dcm_error", vec_n(2)),
            ("zmp_support_margin", number()),
            ("zmp_saturated", integer()),
            ("dcm_error_valid", integer()),
            (
                "stabilizer_ns",
                object(&[
                    ("dcm_feedback", integer()),
                    ("distribution", integer()),
                    ("admittance", integer()),
                    ("ik", integer()),
                ]),
            ),
        ]),
    )
}

/// A telemetry message as JSON.
pub fn telemetry_json(t: &Telemetry) -> Value {
    let mut value = json!({
        "header": header_json(&t.header),
        "time_s": t.header.stamp_ns as f64 * 1e-9,
        "cycle": t.cycle,
        "sensor_seq": t.sensor_seq,
        "deadline_misses": t.deadline_misses,
        "rejected_frames": t.rejected_frames,
        "sensor_faults": t.sensor_faults,
        "heap_allocations_in_loop": t.heap_allocations_in_loop,
        "pool_allocations_in_loop": t.pool_allocations_in_loop,
        "wake_latency_us": t.wake_latency_ns as f64 * 1e-3,
        "hal_to_rt_us": t.hal_to_rt_ns as f64 * 1e-3,
        "compute_us": t.compute_ns as f64 * 1e-3,
        "stages": {
            "read_ns": t.stages.read_ns,
            "observer_ns": t.stages.observer_ns,
            "reference_ns": t.stages.reference_ns,
            "control_ns": t.stages.control_ns,
            "publish_ns": t.stages.publish_ns,
        },
        "preview_age_cycles": t.preview_age_cycles,
        "reference_held": t.reference_held,
        "safe_mode": t.safe_mode,
        "sensor_fault_streak": t.sensor_fault_streak,
        "com_ref": t.com_ref,
        "com": t.com,
        "com_velocity": t.com_velocity,
        "dcm_ref": t.dcm_ref,
        "dcm": t.dcm,
        "zmp_ref": t.zmp_ref,
        "zmp_desired": t.zmp_desired,
        "zmp_distributed": t.zmp_distributed,
        "force_desired": t.force_desired,
        "qp_iterations": t.qp_iterations,
        "qp_optimal": t.qp_optimal,
        "zmp": t.zmp,
        "foot_wrench": [wrench_json(&t.foot_wrench[0]), wrench_json(&t.foot_wrench[1])],
        "sole_position": t.sole_position,
        "sole_yaw": t.sole_yaw,
        "foot_force_z": t.foot_force_z,
        "foot_contact": t.foot_contact,
    });
    // The stabilizer's intermediates (one json! for all fields exceeds the macro's recursion).
    let extra = json!({
        "foot_wrench_desired": [wrench_json(&t.foot_wrench_desired[0]), wrench_json(&t.foot_wrench_desired[1])],
        "foot_rotation_offset": t.foot_rotation_offset,
        "foot_height_offset": t.foot_height_offset,
        "com_offset": t.com_offset,
        "dcm_error": t.dcm_error,
        "zmp_support_margin": t.zmp_support_margin,
        "zmp_saturated": t.zmp_saturated,
        "dcm_error_valid": t.dcm_error_valid,
        "foot_support": t.foot_support,
        "phase": t.phase,
        "step": t.step,
        "sole_target": t.sole_target,
        "frame_offset": t.frame_offset,
        "base_tilt": t.base_tilt,
        "base_position": t.base_position,
        "base_orientation": t.base_orientation,
        "stabilizer_ns": {
            "dcm_feedback": t.stabilizer_ns[0],
            "distribution": t.stabilizer_ns[1],
            "admittance": t.stabilizer_ns[2],
            "ik": t.stabilizer_ns[3],
        },
    });
    if let (Value::Object(v), Value::Object(extra)) = (&mut value, extra) {
        v.extend(extra);
    }
    value
}

/// JSON Schema of the sensor frames.
pub fn sensors_schema() -> Vec<u8> {
    titled(
        "hrp4.SensorFrame",
        object(&[
            ("header", header_schema()),
            ("time_s", number()),
            ("q", json!({"type": "array", "items": number()})),
            ("dq", json!({"type": "array", "items": number()})),
            ("foot_wrench", array_of(wrench_schema(), 2)),
            (
                "imu",
                object(&[("orientation", vec_n(4)), ("angular_velocity", vec_n(3)), ("linear_acceleration", vec_n(3))]),
            ),
        ]),
    )
}

/// Non-finite numbers (injected NaN faults) cannot be JSON numbers: they are logged as null.
fn finite_slice(v: &[f64]) -> Vec<Value> {
    v.iter().map(|x| if x.is_finite() { json!(x) } else { Value::Null }).collect()
}

fn finite_wrench(w: &Wrench) -> Value {
    json!({"force": finite_slice(&w.force), "torque": finite_slice(&w.torque)})
}

/// A sensor frame as JSON.
pub fn sensors_json(f: &SensorFrame) -> Value {
    let n = (f.joint_count as usize).min(shm_types::MAX_JOINTS);
    json!({
        "header": header_json(&f.header),
        "time_s": f.header.stamp_ns as f64 * 1e-9,
        "q": finite_slice(&f.q[..n]),
        "dq": finite_slice(&f.dq[..n]),
        "foot_wrench": [finite_wrench(&f.foot_wrench[0]), finite_wrench(&f.foot_wrench[1])],
        "imu": {
            "orientation": finite_slice(&f.imu.orientation),
            "angular_velocity": finite_slice(&f.imu.angular_velocity),
            "linear_acceleration": finite_slice(&f.imu.linear_acceleration),
        },
    })
}

/// JSON Schema of the joint commands.
pub fn commands_schema() -> Vec<u8> {
    titled(
        "hrp4.JointCommand",
        object(&[
            ("header", header_schema()),
            ("time_s", number()),
            ("sensor_seq", integer()),
            ("q", json!({"type": "array", "items": number()})),
        ]),
    )
}

/// A joint command as JSON.
pub fn commands_json(c: &JointCommand) -> Value {
    let n = (c.joint_count as usize).min(shm_types::MAX_JOINTS);
    json!({
        "header": header_json(&c.header),
        "time_s": c.header.stamp_ns as f64 * 1e-9,
        "sensor_seq": c.sensor_seq,
        "q": finite_slice(&c.q[..n]),
    })
}

/// JSON Schema of the ground truth.
pub fn ground_truth_schema() -> Vec<u8> {
    titled(
        "hrp4.GroundTruth",
        object(&[
            ("header", header_schema()),
            ("time_s", number()),
            ("base_position", vec_n(3)),
            ("base_orientation", vec_n(4)),
            ("base_linear_velocity", vec_n(3)),
            ("base_angular_velocity", vec_n(3)),
            ("com", vec_n(3)),
            ("com_velocity", vec_n(3)),
            ("foot_contact", array_of(integer(), 2)),
            ("fell", integer()),
            ("sole_position", array_of(vec_n(3), 2)),
            ("sole_yaw", vec_n(2)),
            ("q", json!({"type": "array", "items": number()})),
        ]),
    )
}

/// A ground-truth sample as JSON.
pub fn ground_truth_json(g: &GroundTruth) -> Value {
    json!({
        "header": header_json(&g.header),
        "time_s": g.header.stamp_ns as f64 * 1e-9,
        "base_position": g.base_position,
        "base_orientation": g.base_orientation,
        "base_linear_velocity": g.base_linear_velocity,
        "base_angular_velocity": g.base_angular_velocity,
        "com": g.com,
        "com_velocity": g.com_velocity,
        "foot_contact": g.foot_contact,
        "fell": g.fell,
        "sole_position": g.sole_position,
        "sole_yaw": g.sole_yaw,
        "q": g.joints(),
    })
}

/// JSON Schema of the HAL status.
pub fn hal_status_schema() -> Vec<u8> {
    titled(
        "hrp4.HalStatus",
        object(&[
            ("header", header_schema()),
            ("time_s", number()),
            ("frames_sent", integer()),
            ("commands_received", integer()),
            ("commands_out_of_order", integer()),
            ("commands_missed", integer()),
            ("holding", integer()),
        ]),
    )
}

/// A HAL status as JSON.
pub fn hal_status_json(s: &HalStatus) -> Value {
    json!({
        "header": header_json(&s.header),
        "time_s": s.header.stamp_ns as f64 * 1e-9,
        "frames_sent": s.frames_sent,
        "commands_received": s.commands_received,
        "commands_out_of_order": s.commands_out_of_order,
        "commands_missed": s.commands_missed,
        "holding": s.holding,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Checks that every field of `value` is declared in `schema` with its type, recursively;
    /// `path` names the field in the message.
    fn declared(value: &Value, schema: &Value, path: &str) -> Result<(), String> {
        let kind = schema["type"].as_str().ok_or_else(|| format!("{path}: no type in the schema"))?;
        match value {
            Value::Object(fields) => {
                if kind != "object" {
                    return Err(format!("{path}: an object, the schema says {kind}"));
                }
                for (k, v) in fields {
                    let sub = schema["properties"].get(k).ok_or_else(|| format!("{path}.{k}: not in the schema"))?;
                    declared(v, sub, &format!("{path}.{k}"))?;
                }
                Ok(())
            }
            Value::Array(items) => {
                if kind != "array" {
                    return Err(format!("{path}: an array, the schema says {kind}"));
                }
                for (i, v) in items.iter().enumerate() {
                    declared(v, &schema["items"], &format!("{path}[{i}]"))?;
                }
                Ok(())
            }
            Value::Number(n) => match kind {
                "number" => Ok(()),
                "integer" if n.is_i64() || n.is_u64() => Ok(()),
                _ => Err(format!("{path}: the number {n}, the schema says {kind}")),
            },
            Value::Bool(_) if kind == "boolean" => Ok(()),
            // Non-finite numbers are written as null: the schema allows a number there.
            Value::Null if kind == "number" || schema["type"].is_array() => Ok(()),
            other => Err(format!("{path}: {other}, the schema says {kind}")),
        }
    }

    #[test]
    fn every_field_of_every_logged_message_is_in_its_schema() {
        let cases: [(&str, Vec<u8>, Value); 5] = [
            ("telemetry", telemetry_schema(), telemetry_json(&Telemetry::zeroed())),
            ("sensors", sensors_schema(), sensors_json(&SensorFrame::zeroed())),
            ("commands", commands_schema(), commands_json(&JointCommand::zeroed())),
            ("ground truth", ground_truth_schema(), ground_truth_json(&GroundTruth::zeroed())),
            ("hal status", hal_status_schema(), hal_status_json(&HalStatus::zeroed())),
        ];
        for (name, schema, message) in cases {
            let schema: Value = serde_json::from_slice(&schema).unwrap();
            declared(&message, &schema, name).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn a_field_missing_from_a_schema_is_found() {
        let schema = object(&[("a", number())]);
        assert!(declared(&json!({"a": 1.0}), &schema, "m").is_ok());
        assert_eq!(declared(&json!({"a": 1.0, "b": 2}), &schema, "m").unwrap_err(), "m.b: not in the schema");
        assert!(declared(&json!({"a": [1.0]}), &schema, "m").unwrap_err().contains("an array"));
    }
}
