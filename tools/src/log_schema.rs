//! How the logged streams look in MCAP: one channel per stream, JSON messages with a JSON Schema,
//! which Foxglove decodes and plots without any plug-in (message encoding `json`, schema encoding
//! `jsonschema`). Field names follow the Rust messages of `shm-types`.
//!
//! Each message is described once, as the list of its logged fields (`telemetry`, `sensors`, ...,
//! generic over a [`Sink`]); the JSON of a message and its schema are both produced from that one
//! list, the schema of each field following from its Rust type ([`Logged`]). A field cannot be
//! written without its schema, and a schema cannot name a field that is not written.

use serde_json::{json, Map, Value};
use shm_types::{
    GroundTruth, HalStatus, Header, JointCommand, SensorFrame, StageTimes, Telemetry, WalkCommandMessage, Wrench,
};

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
/// Topic of the walk commands (`stack teleop`), logged at the robot time they were received.
pub const WALK_COMMAND_TOPIC: &str = "/walk_command";

/// A value written into a logged message: its JSON, and the JSON Schema of every value of its type.
pub trait Logged {
    /// The JSON Schema of the type.
    fn schema() -> Value;
    /// The value as JSON.
    fn json(&self) -> Value;
}

/// What a message description writes its fields into: the message's JSON or its schema.
pub trait Sink {
    /// Writes the field `name` with the value `v`.
    fn field<T: Logged + ?Sized>(&mut self, name: &str, v: &T);
    /// Writes the nested object `name`, whose fields `fields` writes.
    fn object(&mut self, name: &str, fields: impl FnOnce(&mut Self));
}

/// Builds a message's JSON.
#[derive(Default)]
struct JsonSink(Map<String, Value>);

impl Sink for JsonSink {
    fn field<T: Logged + ?Sized>(&mut self, name: &str, v: &T) {
        self.0.insert(name.to_string(), v.json());
    }

    fn object(&mut self, name: &str, fields: impl FnOnce(&mut Self)) {
        let mut inner = Self::default();
        fields(&mut inner);
        self.0.insert(name.to_string(), Value::Object(inner.0));
    }
}

/// Builds a message's schema (the values written are not looked at, only their types).
#[derive(Default)]
struct SchemaSink(Map<String, Value>);

impl SchemaSink {
    fn into_schema(self) -> Value {
        json!({"type": "object", "properties": self.0})
    }
}

impl Sink for SchemaSink {
    fn field<T: Logged + ?Sized>(&mut self, name: &str, _: &T) {
        self.0.insert(name.to_string(), T::schema());
    }

    fn object(&mut self, name: &str, fields: impl FnOnce(&mut Self)) {
        let mut inner = Self::default();
        fields(&mut inner);
        self.0.insert(name.to_string(), inner.into_schema());
    }
}

fn json_of(describe: impl FnOnce(&mut JsonSink)) -> Value {
    let mut sink = JsonSink::default();
    describe(&mut sink);
    Value::Object(sink.0)
}

fn schema_of(describe: impl FnOnce(&mut SchemaSink)) -> Value {
    let mut sink = SchemaSink::default();
    describe(&mut sink);
    sink.into_schema()
}

impl Logged for f64 {
    fn schema() -> Value {
        json!({"type": "number"})
    }

    /// A non-finite number (an injected NaN fault) cannot be a JSON number: it is written as null.
    fn json(&self) -> Value {
        json!(self)
    }
}

macro_rules! logged_integer {
    ($($t:ty),*) => {$(
        impl Logged for $t {
            fn schema() -> Value {
                json!({"type": "integer"})
            }

            fn json(&self) -> Value {
                json!(self)
            }
        }
    )*};
}

logged_integer!(u32, u64);

impl<T: Logged, const N: usize> Logged for [T; N] {
    fn schema() -> Value {
        json!({"type": "array", "items": T::schema(), "minItems": N, "maxItems": N})
    }

    fn json(&self) -> Value {
        Value::Array(self.iter().map(Logged::json).collect())
    }
}

/// The joint vectors: as long as the robot's joint count.
impl Logged for [f64] {
    fn schema() -> Value {
        json!({"type": "array", "items": f64::schema()})
    }

    fn json(&self) -> Value {
        Value::Array(self.iter().map(Logged::json).collect())
    }
}

/// A time in nanoseconds, logged in seconds (what a plot's axis wants).
struct Seconds(u64);

impl Logged for Seconds {
    fn schema() -> Value {
        f64::schema()
    }

    fn json(&self) -> Value {
        json!(self.0 as f64 * 1e-9)
    }
}

/// A duration in nanoseconds, logged in microseconds.
struct Micros(u64);

impl Logged for Micros {
    fn schema() -> Value {
        f64::schema()
    }

    fn json(&self) -> Value {
        json!(self.0 as f64 * 1e-3)
    }
}

/// Implements [`Logged`] for a struct from its description `describe(&value, sink)`.
macro_rules! logged_struct {
    ($t:ty, $describe:ident) => {
        impl Logged for $t {
            fn schema() -> Value {
                schema_of(|s| $describe(&<$t>::default(), s))
            }

            fn json(&self) -> Value {
                json_of(|s| $describe(self, s))
            }
        }
    };
}

fn header<S: Sink>(h: &Header, s: &mut S) {
    s.field("seq", &h.seq);
    s.field("stamp_ns", &h.stamp_ns);
    s.field("publish_mono_ns", &h.publish_mono_ns);
    s.field("flags", &h.flags);
}

fn wrench<S: Sink>(w: &Wrench, s: &mut S) {
    s.field("force", &w.force);
    s.field("torque", &w.torque);
}

fn stage_times<S: Sink>(t: &StageTimes, s: &mut S) {
    s.field("read_ns", &t.read_ns);
    s.field("observer_ns", &t.observer_ns);
    s.field("reference_ns", &t.reference_ns);
    s.field("control_ns", &t.control_ns);
    s.field("publish_ns", &t.publish_ns);
}

logged_struct!(Header, header);
logged_struct!(Wrench, wrench);
logged_struct!(StageTimes, stage_times);

fn titled(title: &str, schema: Value) -> Vec<u8> {
    let mut s = schema;
    s["title"] = json!(title);
    s["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
    serde_json::to_vec(&s).expect("a JSON value serialises")
}

/// The logged fields of a telemetry message.
fn telemetry<S: Sink>(t: &Telemetry, s: &mut S) {
    s.field("header", &t.header);
    s.field("time_s", &Seconds(t.header.stamp_ns));
    s.field("cycle", &t.cycle);
    s.field("sensor_seq", &t.sensor_seq);
    s.field("deadline_misses", &t.deadline_misses);
    s.field("rejected_frames", &t.rejected_frames);
    s.field("sensor_faults", &t.sensor_faults);
    s.field("heap_allocations_in_loop", &t.heap_allocations_in_loop);
    s.field("pool_allocations_in_loop", &t.pool_allocations_in_loop);
    s.field("wake_latency_us", &Micros(t.wake_latency_ns));
    s.field("hal_to_rt_us", &Micros(t.hal_to_rt_ns));
    s.field("compute_us", &Micros(t.compute_ns));
    s.field("stages", &t.stages);
    s.field("preview_age_cycles", &t.preview_age_cycles);
    s.field("reference_held", &t.reference_held);
    s.field("safe_mode", &t.safe_mode);
    s.field("sensor_fault_streak", &t.sensor_fault_streak);
    s.field("com_ref", &t.com_ref);
    s.field("com", &t.com);
    s.field("com_velocity", &t.com_velocity);
    s.field("dcm_ref", &t.dcm_ref);
    s.field("dcm", &t.dcm);
    s.field("zmp_ref", &t.zmp_ref);
    s.field("zmp_desired", &t.zmp_desired);
    s.field("zmp_distributed", &t.zmp_distributed);
    s.field("force_desired", &t.force_desired);
    s.field("qp_iterations", &t.qp_iterations);
    s.field("qp_optimal", &t.qp_optimal);
    s.field("zmp", &t.zmp);
    s.field("foot_wrench", &t.foot_wrench);
    s.field("sole_position", &t.sole_position);
    s.field("sole_yaw", &t.sole_yaw);
    s.field("foot_force_z", &t.foot_force_z);
    s.field("foot_contact", &t.foot_contact);
    s.field("foot_wrench_desired", &t.foot_wrench_desired);
    s.field("foot_rotation_offset", &t.foot_rotation_offset);
    s.field("foot_height_offset", &t.foot_height_offset);
    s.field("com_offset", &t.com_offset);
    s.field("dcm_error", &t.dcm_error);
    s.field("zmp_support_margin", &t.zmp_support_margin);
    s.field("planned_footholds", &t.planned_footholds);
    s.field("planned_foothold_steps", &t.planned_foothold_steps);
    s.field("zmp_saturated", &t.zmp_saturated);
    s.field("dcm_error_valid", &t.dcm_error_valid);
    s.field("foot_support", &t.foot_support);
    s.field("phase", &t.phase);
    s.field("step", &t.step);
    s.field("sole_target", &t.sole_target);
    s.field("frame_offset", &t.frame_offset);
    s.field("base_tilt", &t.base_tilt);
    s.field("base_position", &t.base_position);
    s.field("base_orientation", &t.base_orientation);
    s.object("stabilizer_ns", |s| {
        s.field("dcm_feedback", &t.stabilizer_ns[0]);
        s.field("distribution", &t.stabilizer_ns[1]);
        s.field("admittance", &t.stabilizer_ns[2]);
        s.field("ik", &t.stabilizer_ns[3]);
    });
}

/// JSON Schema of the telemetry messages.
pub fn telemetry_schema() -> Vec<u8> {
    titled("hrp4.Telemetry", schema_of(|s| telemetry(&Telemetry::zeroed(), s)))
}

/// A telemetry message as JSON.
pub fn telemetry_json(t: &Telemetry) -> Value {
    json_of(|s| telemetry(t, s))
}

/// The logged fields of a sensor frame.
fn sensors<S: Sink>(f: &SensorFrame, s: &mut S) {
    s.field("header", &f.header);
    s.field("time_s", &Seconds(f.header.stamp_ns));
    s.field("q", f.joints());
    s.field("dq", &f.dq[..f.joints().len()]);
    s.field("foot_wrench", &f.foot_wrench);
    s.object("imu", |s| {
        s.field("orientation", &f.imu.orientation);
        s.field("angular_velocity", &f.imu.angular_velocity);
        s.field("linear_acceleration", &f.imu.linear_acceleration);
    });
}

/// JSON Schema of the sensor frames.
pub fn sensors_schema() -> Vec<u8> {
    titled("hrp4.SensorFrame", schema_of(|s| sensors(&SensorFrame::zeroed(), s)))
}

/// A sensor frame as JSON.
pub fn sensors_json(f: &SensorFrame) -> Value {
    json_of(|s| sensors(f, s))
}

/// The logged fields of a joint command.
fn commands<S: Sink>(c: &JointCommand, s: &mut S) {
    s.field("header", &c.header);
    s.field("time_s", &Seconds(c.header.stamp_ns));
    s.field("sensor_seq", &c.sensor_seq);
    s.field("q", &c.q[..(c.joint_count as usize).min(shm_types::MAX_JOINTS)]);
}

/// JSON Schema of the joint commands.
pub fn commands_schema() -> Vec<u8> {
    titled("hrp4.JointCommand", schema_of(|s| commands(&JointCommand::zeroed(), s)))
}

/// A joint command as JSON.
pub fn commands_json(c: &JointCommand) -> Value {
    json_of(|s| commands(c, s))
}

/// The logged fields of a ground-truth sample.
fn ground_truth<S: Sink>(g: &GroundTruth, s: &mut S) {
    s.field("header", &g.header);
    s.field("time_s", &Seconds(g.header.stamp_ns));
    s.field("base_position", &g.base_position);
    s.field("base_orientation", &g.base_orientation);
    s.field("base_linear_velocity", &g.base_linear_velocity);
    s.field("base_angular_velocity", &g.base_angular_velocity);
    s.field("com", &g.com);
    s.field("com_velocity", &g.com_velocity);
    s.field("foot_contact", &g.foot_contact);
    s.field("fell", &g.fell);
    s.field("sole_position", &g.sole_position);
    s.field("sole_yaw", &g.sole_yaw);
    s.field("q", g.joints());
}

/// JSON Schema of the ground truth.
pub fn ground_truth_schema() -> Vec<u8> {
    titled("hrp4.GroundTruth", schema_of(|s| ground_truth(&GroundTruth::zeroed(), s)))
}

/// A ground-truth sample as JSON.
pub fn ground_truth_json(g: &GroundTruth) -> Value {
    json_of(|s| ground_truth(g, s))
}

/// The logged fields of a HAL status.
fn hal_status<S: Sink>(h: &HalStatus, s: &mut S) {
    s.field("header", &h.header);
    s.field("time_s", &Seconds(h.header.stamp_ns));
    s.field("frames_sent", &h.frames_sent);
    s.field("commands_received", &h.commands_received);
    s.field("commands_out_of_order", &h.commands_out_of_order);
    s.field("commands_missed", &h.commands_missed);
    s.field("holding", &h.holding);
}

/// The logged fields of a walk command.
fn walk_command(c: &WalkCommandMessage, s: &mut impl Sink) {
    s.field("header", &c.header);
    s.field("velocity", &c.velocity[..]);
    s.field("stop", &u32::from(c.is_stop()));
}

/// JSON Schema of a walk command.
pub fn walk_command_schema() -> Vec<u8> {
    titled("hrp4.WalkCommand", schema_of(|s| walk_command(&WalkCommandMessage::zeroed(), s)))
}

/// A walk command as JSON.
pub fn walk_command_json(c: &WalkCommandMessage) -> Value {
    json_of(|s| walk_command(c, s))
}

/// JSON Schema of the HAL status.
pub fn hal_status_schema() -> Vec<u8> {
    titled("hrp4.HalStatus", schema_of(|s| hal_status(&HalStatus::zeroed(), s)))
}

/// A HAL status as JSON.
pub fn hal_status_json(h: &HalStatus) -> Value {
    json_of(|s| hal_status(h, s))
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

    /// Messages with every kind of content: zeros, and numbers in every field (a NaN where the
    /// sensors can deliver one, a full joint vector).
    fn messages() -> Vec<(&'static str, Vec<u8>, Value)> {
        let mut t = Telemetry::zeroed();
        t.header.seq = 7;
        t.wake_latency_ns = 1_500;
        t.com = [0.1, -0.2, 0.78];
        t.foot_wrench[1].force = [1.0, 2.0, 300.0];
        t.stabilizer_ns = [1, 2, 3, 4];
        let mut f = SensorFrame::zeroed();
        f.joint_count = shm_types::MAX_JOINTS as u32;
        f.q[3] = f64::NAN;
        f.imu.angular_velocity = [f64::INFINITY, 0.5, -0.5];
        let mut c = JointCommand::zeroed();
        c.joint_count = 34;
        c.q[0] = 0.25;
        let mut g = GroundTruth::zeroed();
        g.joint_count = 34;
        g.fell = 1;
        let mut h = HalStatus::zeroed();
        h.holding = 1;
        let mut out = Vec::new();
        for (t, f, c, g, h) in [
            (
                Telemetry::zeroed(),
                SensorFrame::zeroed(),
                JointCommand::zeroed(),
                GroundTruth::zeroed(),
                HalStatus::zeroed(),
            ),
            (t, f, c, g, h),
        ] {
            out.push(("telemetry", telemetry_schema(), telemetry_json(&t)));
            out.push(("sensors", sensors_schema(), sensors_json(&f)));
            out.push(("commands", commands_schema(), commands_json(&c)));
            out.push(("ground truth", ground_truth_schema(), ground_truth_json(&g)));
            out.push(("hal status", hal_status_schema(), hal_status_json(&h)));
        }
        out
    }

    #[test]
    fn every_field_of_every_logged_message_is_in_its_schema() {
        for (name, schema, message) in messages() {
            let schema: Value = serde_json::from_slice(&schema).unwrap();
            declared(&message, &schema, name).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn every_field_of_every_schema_is_in_its_messages() {
        // The other direction: a schema names no field the messages leave out (Foxglove offers
        // every schema path for plotting).
        fn present(schema: &Value, value: &Value, path: &str) {
            if let Some(props) = schema["properties"].as_object() {
                for (k, sub) in props {
                    let v = value.get(k).unwrap_or_else(|| panic!("{path}.{k}: in the schema, not in the message"));
                    present(sub, v, &format!("{path}.{k}"));
                }
            }
        }
        for (name, schema, message) in messages() {
            present(&serde_json::from_slice(&schema).unwrap(), &message, name);
        }
    }

    #[test]
    fn the_json_format_is_the_one_readers_know() {
        // The wire format every reader (plots, export, the tests' Python readers) depends on:
        // field names, seconds and microseconds from nanoseconds, null for a non-finite number.
        let mut h = HalStatus::zeroed();
        h.header.seq = 3;
        h.header.stamp_ns = 1_500_000_000;
        h.frames_sent = 4;
        h.holding = 1;
        assert_eq!(
            serde_json::to_string(&hal_status_json(&h)).unwrap(),
            r#"{"commands_missed":0,"commands_out_of_order":0,"commands_received":0,"frames_sent":4,"header":{"flags":0,"publish_mono_ns":0,"seq":3,"stamp_ns":1500000000},"holding":1,"time_s":1.5}"#
        );
        let mut f = SensorFrame::zeroed();
        f.joint_count = 2;
        f.q = [0.0; shm_types::MAX_JOINTS];
        f.q[1] = f64::NAN;
        let v = sensors_json(&f);
        assert_eq!(v["q"], json!([0.0, null]));
        assert_eq!(v["dq"].as_array().map(Vec::len), Some(2));
        let mut t = Telemetry::zeroed();
        t.compute_ns = 12_500;
        t.stabilizer_ns = [1, 2, 3, 4];
        let v = telemetry_json(&t);
        assert_eq!(v["compute_us"], json!(12.5));
        assert_eq!(v["stabilizer_ns"], json!({"dcm_feedback": 1, "distribution": 2, "admittance": 3, "ik": 4}));
        let schema: Value = serde_json::from_slice(&telemetry_schema()).unwrap();
        assert_eq!(schema["properties"]["foot_wrench"]["maxItems"], json!(2));
        assert_eq!(
            schema["properties"]["foot_wrench"]["items"]["properties"]["force"]["items"]["type"],
            json!("number")
        );
        assert_eq!(schema["properties"]["cycle"]["type"], json!("integer"));
    }

    #[test]
    fn a_field_missing_from_a_schema_is_found() {
        let schema = json!({"type": "object", "properties": {"a": {"type": "number"}}});
        assert!(declared(&json!({"a": 1.0}), &schema, "m").is_ok());
        assert_eq!(declared(&json!({"a": 1.0, "b": 2}), &schema, "m").unwrap_err(), "m.b: not in the schema");
        assert!(declared(&json!({"a": [1.0]}), &schema, "m").unwrap_err().contains("an array"));
    }
}
