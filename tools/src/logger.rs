//! The logger process (`stack log`, started by `stack run --log FILE.mcap`): subscribes to the
//! telemetry, sensor, command, ground-truth and HAL-status streams and writes them to MCAP, chunked
//! and zstd-compressed, one JSON channel per stream (see [`crate::log_schema`]).
//!
//! It may allocate and may be slow: it is not on the real-time path; its subscribers have deep
//! buffers so that it loses nothing when it reads in bursts. Sequence gaps are counted per
//! stream. On SIGINT or SIGTERM it drains what is buffered, then finalizes the file (summary,
//! indexes), so the file is complete on every exit path the supervisor controls.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use rt_support::signals;
use serde_json::{json, Value};
use shm_types::services::{self, Domain};
use shm_types::Telemetry;

use crate::foxglove_scene::{self as fx, ChannelSchema, RobotScene};
use crate::log_schema as schema;
use foxglove::messages::{FrameTransforms, SceneUpdate};
use std::collections::VecDeque;

/// Options of the logger.
#[derive(Debug, Clone)]
pub struct LoggerOptions {
    /// iceoryx2 domain.
    pub domain: String,
    /// MCAP file to write (none: the streams are only served live).
    pub out: Option<PathBuf>,
    /// Serve the streams over the Foxglove WebSocket protocol at this `HOST:PORT`.
    pub live: Option<String>,
    /// Where to write the logger's report (JSON).
    pub summary_out: Option<PathBuf>,
    /// The run's scenario, whose name, generator, stabilizer and mode the log records as its
    /// `run` metadata ([`RUN_METADATA`]).
    pub scenario: Option<PathBuf>,
}

/// Name of the MCAP metadata record that describes the run (`scenario`, `file`, `generator`,
/// `stabilizer`, `mode`).
pub const RUN_METADATA: &str = "run";

/// The `run` metadata of a scenario file (nothing when it cannot be read: the log goes on).
fn run_metadata(path: &std::path::Path) -> Option<BTreeMap<String, String>> {
    let s = robot_model::scenario::Scenario::from_file(path).ok()?;
    let generator = if s.plan.is_some() { s.generator_name() } else { "standing" };
    Some(BTreeMap::from([
        ("scenario".to_string(), s.name.clone()),
        ("file".to_string(), path.display().to_string()),
        ("generator".to_string(), generator.to_string()),
        ("stabilizer".to_string(), s.stabilizer_name().to_string()),
        ("mode".to_string(), s.mode_name().to_string()),
    ]))
}

/// The log's `run` metadata, where it has one.
pub fn read_run_metadata(mcap: &std::path::Path) -> Option<BTreeMap<String, String>> {
    let bytes = std::fs::read(mcap).ok()?;
    let summary = mcap::Summary::read(&bytes).ok()??;
    let index = summary.metadata_indexes.iter().find(|i| i.name == RUN_METADATA)?;
    mcap::read::metadata(&bytes, index).ok().map(|m| m.metadata)
}

/// Per-stream bookkeeping.
#[derive(Debug, Default, Clone)]
struct StreamStats {
    messages: u64,
    gaps: u64,
    last_seq: Option<u64>,
}

impl StreamStats {
    fn see(&mut self, seq: u64) {
        if let Some(last) = self.last_seq {
            if seq > last + 1 {
                self.gaps += seq - last - 1;
            }
        }
        self.last_seq = Some(seq);
        self.messages += 1;
    }
}

struct Channel {
    /// The MCAP channel, when the log is written to a file.
    id: Option<u16>,
    /// The live server's channel, when there is one.
    live: Option<Arc<foxglove::RawChannel>>,
    stats: StreamStats,
}

/// Where the logger's messages go: the MCAP file, the live WebSocket server, or both.
struct Sinks {
    mcap: Option<Writer<BufWriter<File>>>,
    live: Option<crate::live::LiveServer>,
}

impl Sinks {
    fn add_channel(&mut self, topic: &str, schema: &ChannelSchema) -> Result<Channel, String> {
        let id = match self.mcap.as_mut() {
            Some(w) => {
                let schema_id =
                    w.add_schema(&schema.name, &schema.encoding, &schema.data).map_err(|x| x.to_string())?;
                Some(
                    w.add_channel(schema_id, topic, &schema.message_encoding, &BTreeMap::new())
                        .map_err(|x| x.to_string())?,
                )
            }
            None => None,
        };
        let live = self.live.as_ref().map(|l| l.channel(topic, schema)).transpose()?;
        Ok(Channel { id, live, stats: StreamStats::default() })
    }
}

fn write_bytes(sinks: &mut Sinks, ch: &mut Channel, seq: u64, stamp_ns: u64, data: &[u8]) -> Result<(), String> {
    ch.stats.see(seq);
    if let Some(live) = &ch.live {
        live.log_with_meta(data, foxglove::PartialMetadata { log_time: Some(stamp_ns) });
    }
    match (sinks.mcap.as_mut(), ch.id) {
        (Some(writer), Some(channel_id)) => {
            let header = MessageHeader { channel_id, sequence: seq as u32, log_time: stamp_ns, publish_time: stamp_ns };
            writer.write_to_known_channel(&header, data).map_err(|e| format!("cannot write MCAP message: {e}"))
        }
        _ => Ok(()),
    }
}

/// Writes a message of a derived stream, numbered in its own sequence.
fn write_next(sinks: &mut Sinks, ch: &mut Channel, stamp_ns: u64, data: &[u8]) -> Result<(), String> {
    let seq = ch.stats.messages;
    write_bytes(sinks, ch, seq, stamp_ns, data)
}

fn write(sinks: &mut Sinks, ch: &mut Channel, seq: u64, stamp_ns: u64, value: &Value) -> Result<(), String> {
    let data = serde_json::to_vec(value).map_err(|e| e.to_string())?;
    write_bytes(sinks, ch, seq, stamp_ns, &data)
}

/// The Foxglove channels of the 3D view, and the joint positions of the recent sensor frames
/// (the estimate's robot is drawn with the frame the rt-loop used).
struct FoxgloveChannels {
    tf_truth: Channel,
    tf_estimate: Channel,
    markers: Channel,
    joints: VecDeque<(u64, Vec<f64>)>,
    /// Telemetry whose sensor frame may not have been read yet.
    pending: VecDeque<Telemetry>,
}

impl FoxgloveChannels {
    /// Draws the estimate's robot and the markers of the pending telemetry whose sensor frame
    /// has been read; one whose frame was not logged (a dropped frame) gets its markers only.
    /// With `last`, every pending sample is drawn: nothing more will arrive.
    fn draw_estimates(&mut self, sinks: &mut Sinks, robot: &mut RobotScene, last: bool) -> Result<(), String> {
        let newest = self.joints.back().map(|(k, _)| *k);
        while let Some(t) = self.pending.front() {
            let read = newest.is_some_and(|k| k >= t.sensor_seq);
            if !read && !last {
                break;
            }
            let t = self.pending.pop_front().expect("a front sample");
            let stamp = t.header.stamp_ns;
            let q = self.joints.iter().rev().find(|(k, _)| *k == t.sensor_seq).map(|(_, q)| q.as_slice());
            if let Some(tf) = q.and_then(|q| robot.estimate_transforms(&t, q)) {
                write_bytes(sinks, &mut self.tf_estimate, t.header.seq, stamp, &fx::encode(&tf))?;
            }
            // The rt-loop's frames go forward: older ones will not be asked for again.
            while self.joints.front().is_some_and(|(k, _)| *k < t.sensor_seq) {
                self.joints.pop_front();
            }
            write_next(sinks, &mut self.markers, stamp, &fx::encode(&robot.markers(&t)))?;
        }
        Ok(())
    }
}

/// Most sensor frames kept for the estimate's transforms. Frames are dropped once a telemetry
/// sample of a later frame is drawn; this bound only matters when no telemetry comes (a dead
/// rt-loop). A burst read by a logger that fell behind can be a few hundred frames.
const JOINT_HISTORY: usize = 4096;

/// How often the logger closes its chunk and writes it to the file, in wall time and in control
/// cycles (0.125 s of simulated time: lockstep runs faster than the clock): what a SIGKILL loses
/// of what the logger had read (docs/logs.md).
pub const CHUNK_PERIOD: Duration = Duration::from_millis(125);
/// See [`CHUNK_PERIOD`].
pub const CHUNK_CYCLES: u64 = 25;

/// Runs the logger until SIGINT/SIGTERM; returns its report.
pub fn run(options: &LoggerOptions) -> Result<Value, String> {
    signals::install_termination_handler();
    let domain = Domain::new(&options.domain).map_err(|e| e.to_string())?;
    let node = domain.node("logger").map_err(|e| e.to_string())?;
    let e = |e: iceoryx2::port::subscriber::SubscriberCreateError| services::PortError::from(e).to_string();
    let telemetry = services::telemetry(&node).map_err(|x| x.to_string())?;
    let telemetry_sub = telemetry.subscriber_builder().buffer_size(services::TELEMETRY_BUFFER).create().map_err(e)?;
    let sensors = services::sensors(&node).map_err(|x| x.to_string())?;
    let sensors_sub = sensors.subscriber_builder().buffer_size(services::LOG_BUFFER).create().map_err(e)?;
    let commands = services::commands(&node).map_err(|x| x.to_string())?;
    let commands_sub = commands.subscriber_builder().buffer_size(services::LOG_BUFFER).create().map_err(e)?;
    let truth = services::ground_truth(&node).map_err(|x| x.to_string())?;
    let truth_sub = truth.subscriber_builder().buffer_size(services::LOG_BUFFER).create().map_err(e)?;
    let walk_commands = services::walk_commands(&node).map_err(|x| x.to_string())?;
    let walk_commands_sub = walk_commands.subscriber_builder().create().map_err(e)?;
    // Opened last: the supervisor waits for this subscriber to know the logger is connected.
    let status = services::hal_status(&node).map_err(|x| x.to_string())?;
    let status_sub = status.subscriber_builder().buffer_size(services::LOG_BUFFER).create().map_err(e)?;

    let label = options.out.as_ref().map_or("the live view".to_string(), |p| p.display().to_string());
    let mcap = match &options.out {
        Some(out) => {
            let file = File::create(out).map_err(|x| format!("{}: {x}", out.display()))?;
            let mut writer = WriteOptions::new()
                .compression(Some(Compression::Zstd))
                .chunk_size(Some(1 << 20))
                .library("hrp4-stack")
                .create(BufWriter::new(file))
                .map_err(|x| format!("{}: {x}", out.display()))?;
            if let Some(metadata) = options.scenario.as_deref().and_then(run_metadata) {
                writer
                    .write_metadata(&mcap::records::Metadata { name: RUN_METADATA.to_string(), metadata })
                    .map_err(|x| format!("{}: {x}", out.display()))?;
            }
            Some(writer)
        }
        None => None,
    };
    let live = options.live.as_deref().map(crate::live::LiveServer::start).transpose()?;
    let mut sinks = Sinks { mcap, live };
    let channel = |sinks: &mut Sinks, topic: &str, name: &str, data: Vec<u8>| {
        let schema = ChannelSchema {
            name: name.to_string(),
            encoding: "jsonschema".to_string(),
            data,
            message_encoding: "json".to_string(),
        };
        sinks.add_channel(topic, &schema)
    };
    let mut ch_telemetry = channel(&mut sinks, schema::TELEMETRY_TOPIC, "hrp4.Telemetry", schema::telemetry_schema())?;
    let mut ch_sensors = channel(&mut sinks, schema::SENSORS_TOPIC, "hrp4.SensorFrame", schema::sensors_schema())?;
    let mut ch_commands = channel(&mut sinks, schema::COMMANDS_TOPIC, "hrp4.JointCommand", schema::commands_schema())?;
    let mut ch_truth =
        channel(&mut sinks, schema::GROUND_TRUTH_TOPIC, "hrp4.GroundTruth", schema::ground_truth_schema())?;
    let mut ch_status = channel(&mut sinks, schema::HAL_STATUS_TOPIC, "hrp4.HalStatus", schema::hal_status_schema())?;
    let mut ch_walk_command =
        channel(&mut sinks, schema::WALK_COMMAND_TOPIC, "hrp4.WalkCommand", schema::walk_command_schema())?;
    // Robot time of the newest telemetry: a walk command (wall-clock, from teleop) is logged then.
    let mut robot_time_ns = 0u64;

    // The robot in 3D (crate::foxglove_scene), when the scenario's robot loads.
    let scene = options.scenario.as_deref().map(RobotScene::from_scenario);
    let scene_error = match &scene {
        Some(Err(e)) => Some(e.clone()),
        _ => None,
    };
    let mut scene = scene.and_then(Result::ok);
    let mut foxglove = match &scene {
        Some(robot) => {
            let mut description = sinks.add_channel(fx::DESCRIPTION_TOPIC, &fx::description_schema())?;
            let tf = fx::schema_of::<FrameTransforms>();
            let mut tf_truth = sinks.add_channel(fx::TF_TRUTH_TOPIC, &tf)?;
            let tf_estimate = sinks.add_channel(fx::TF_ESTIMATE_TOPIC, &tf)?;
            let updates = fx::schema_of::<SceneUpdate>();
            let mut static_scene = sinks.add_channel(fx::SCENE_TOPIC, &updates)?;
            let markers = sinks.add_channel(fx::MARKERS_TOPIC, &updates)?;
            write_next(&mut sinks, &mut description, 0, &robot.description())?;
            write_next(&mut sinks, &mut tf_truth, 0, &fx::encode(&RobotScene::estimate_root(0)))?;
            write_next(&mut sinks, &mut static_scene, 0, &fx::encode(&robot.static_scene(0)))?;
            Some(FoxgloveChannels { tf_truth, tf_estimate, markers, joints: VecDeque::new(), pending: VecDeque::new() })
        }
        None => None,
    };

    // After a termination request, keep draining until every buffer is empty. Every
    // CHUNK_PERIOD the open chunk is closed and written out, so that a logger killed without
    // warning loses at most that much (`stack log recover` reads the rest).
    let mut last_chunk = (std::time::Instant::now(), 0u64);
    loop {
        let stopping = signals::termination_requested();
        let mut received = 0usize;
        // Sensor frames before telemetry: the frame a telemetry sample answers was published
        // before it, so it is here when the estimate's robot is drawn.
        while let Ok(Some(s)) = sensors_sub.receive() {
            write(&mut sinks, &mut ch_sensors, s.header.seq, s.header.stamp_ns, &schema::sensors_json(&s))?;
            if let Some(fx) = foxglove.as_mut() {
                if fx.joints.len() == JOINT_HISTORY {
                    fx.joints.pop_front();
                }
                fx.joints.push_back((s.header.seq, s.joints().to_vec()));
            }
            received += 1;
        }
        while let Ok(Some(s)) = telemetry_sub.receive() {
            robot_time_ns = robot_time_ns.max(s.header.stamp_ns);
            write(&mut sinks, &mut ch_telemetry, s.header.seq, s.header.stamp_ns, &schema::telemetry_json(&s))?;
            if let Some(fx) = foxglove.as_mut() {
                fx.pending.push_back(*s);
            }
            received += 1;
        }
        if let (Some(fx), Some(robot)) = (foxglove.as_mut(), scene.as_mut()) {
            fx.draw_estimates(&mut sinks, robot, stopping && received == 0)?;
        }
        while let Ok(Some(s)) = commands_sub.receive() {
            write(&mut sinks, &mut ch_commands, s.header.seq, s.header.stamp_ns, &schema::commands_json(&s))?;
            received += 1;
        }
        while let Ok(Some(s)) = truth_sub.receive() {
            write(&mut sinks, &mut ch_truth, s.header.seq, s.header.stamp_ns, &schema::ground_truth_json(&s))?;
            if let (Some(fx), Some(robot)) = (foxglove.as_mut(), scene.as_mut()) {
                let stamp = s.header.stamp_ns;
                if let Some(tf) = robot.truth_transforms(&s) {
                    write_next(&mut sinks, &mut fx.tf_truth, stamp, &fx::encode(&tf))?;
                }
                let markers = fx::encode(&RobotScene::truth_markers(&s));
                write_next(&mut sinks, &mut fx.markers, stamp, &markers)?;
            }
            received += 1;
        }
        while let Ok(Some(s)) = walk_commands_sub.receive() {
            let json = schema::walk_command_json(&s);
            write(&mut sinks, &mut ch_walk_command, s.header.seq, robot_time_ns, &json)?;
            received += 1;
        }
        while let Ok(Some(s)) = status_sub.receive() {
            write(&mut sinks, &mut ch_status, s.header.seq, s.header.stamp_ns, &schema::hal_status_json(&s))?;
            received += 1;
        }
        if stopping && received == 0 {
            break;
        }
        let cycles = ch_telemetry.stats.messages;
        if last_chunk.0.elapsed() >= CHUNK_PERIOD || cycles >= last_chunk.1 + CHUNK_CYCLES {
            if let Some(w) = sinks.mcap.as_mut() {
                w.flush().map_err(|x| format!("cannot write {label}: {x}"))?;
            }
            if let Some(l) = sinks.live.as_mut() {
                l.see_clients();
            }
            last_chunk = (std::time::Instant::now(), cycles);
        }
        if received == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    if let Some(mut w) = sinks.mcap.take() {
        w.finish().map_err(|x| format!("cannot finalize {label}: {x}"))?;
    }
    let live = sinks.live.take().map(crate::live::LiveServer::stop);

    let stream = |c: &Channel| json!({"messages": c.stats.messages, "gaps": c.stats.gaps});
    // Sensor frames may have gaps by design (simulated dropouts): they are reported, but only the
    // streams that are gapless by construction count as samples the logger dropped.
    let dropped = ch_telemetry.stats.gaps + ch_commands.stats.gaps + ch_truth.stats.gaps + ch_status.stats.gaps;
    let mut report = json!({
        "file": options.out.as_ref().map(|p| p.display().to_string()),
        "logger_dropped": dropped,
        "streams": {
            schema::TELEMETRY_TOPIC: stream(&ch_telemetry),
            schema::SENSORS_TOPIC: stream(&ch_sensors),
            schema::COMMANDS_TOPIC: stream(&ch_commands),
            schema::GROUND_TRUTH_TOPIC: stream(&ch_truth),
            schema::HAL_STATUS_TOPIC: stream(&ch_status),
        },
    });
    if let Some(live) = live {
        report["live"] = json!(live);
    }
    // The 3D view's channels, or why there are none.
    match (&foxglove, scene_error) {
        (Some(fx), _) => {
            report["streams"][fx::TF_TRUTH_TOPIC] = json!({"messages": fx.tf_truth.stats.messages});
            report["streams"][fx::TF_ESTIMATE_TOPIC] = json!({"messages": fx.tf_estimate.stats.messages});
            report["streams"][fx::MARKERS_TOPIC] = json!({"messages": fx.markers.stats.messages});
        }
        (None, Some(e)) => report["scene_error"] = json!(e),
        (None, None) => {}
    }
    if let Some(path) = &options.summary_out {
        let bytes = serde_json::to_vec_pretty(&report).expect("a JSON value serialises");
        rt_support::fs::write_atomically(path, &bytes).map_err(|x| format!("{}: {x}", path.display()))?;
    }
    Ok(report)
}

/// Every JSON message of an MCAP file, decoded, grouped by topic (in file order); the Foxglove
/// channels of the 3D view (protobuf) are left out.
pub fn read_json_messages(path: &Path) -> Result<BTreeMap<String, Vec<Value>>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for message in mcap::read::MessageStream::new(&bytes).map_err(|e| format!("{}: {e}", path.display()))? {
        let message = message.map_err(|e| format!("{}: {e}", path.display()))?;
        if message.channel.message_encoding != "json" {
            continue;
        }
        let value: Value = serde_json::from_slice(&message.data).map_err(|e| format!("{}: {e}", path.display()))?;
        out.entry(message.channel.topic.clone()).or_default().push(value);
    }
    Ok(out)
}

/// What [`recover`] read from a damaged file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    /// Messages copied into the new file.
    pub messages: u64,
    /// Why reading stopped before the file's end, if it did (a cut record, a missing summary).
    pub stopped_at: Option<String>,
}

/// Copies every message of `input` that can be read, in file order, into a new finalized MCAP
/// `output`: what a logger killed without warning (SIGKILL, power loss) leaves is a file without
/// its summary and maybe with a cut last chunk; the chunks before the cut are whole.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, String> {
    let bytes = std::fs::read(input).map_err(|e| format!("{}: {e}", input.display()))?;
    let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
    let stream = mcap::read::MessageStream::new_with_options(&bytes, options)
        .map_err(|e| format!("{}: not an MCAP file: {e}", input.display()))?;
    let file = File::create(output).map_err(|e| format!("{}: {e}", output.display()))?;
    let mut writer = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .library("hrp4-stack (recovered)")
        .create(BufWriter::new(file))
        .map_err(|e| format!("{}: {e}", output.display()))?;
    let mut recovered = Recovered { messages: 0, stopped_at: None };
    for message in stream {
        match message {
            Ok(m) => {
                writer.write(&m).map_err(|e| format!("{}: {e}", output.display()))?;
                recovered.messages += 1;
            }
            Err(e) => {
                recovered.stopped_at = Some(e.to_string());
                break;
            }
        }
    }
    writer.finish().map_err(|e| format!("cannot finalize {}: {e}", output.display()))?;
    Ok(recovered)
}
