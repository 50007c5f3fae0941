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
use std::time::Duration;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use rt_support::signals;
use serde_json::{json, Value};
use shm_types::services::{self, Domain};

use crate::log_schema as schema;

/// Options of the logger.
#[derive(Debug, Clone)]
pub struct LoggerOptions {
    /// iceoryx2 domain.
    pub domain: String,
    /// MCAP file to write.
    pub out: PathBuf,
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
    id: u16,
    stats: StreamStats,
}

fn write(
    writer: &mut Writer<BufWriter<File>>,
    ch: &mut Channel,
    seq: u64,
    stamp_ns: u64,
    value: &Value,
) -> Result<(), String> {
    ch.stats.see(seq);
    let data = serde_json::to_vec(value).map_err(|e| e.to_string())?;
    let header = MessageHeader { channel_id: ch.id, sequence: seq as u32, log_time: stamp_ns, publish_time: stamp_ns };
    writer.write_to_known_channel(&header, &data).map_err(|e| format!("cannot write MCAP message: {e}"))
}

/// How often the logger closes its chunk and writes it to the file, in wall time and in control
/// cycles (0.25 s of simulated time: lockstep runs faster than the clock): the most a SIGKILL
/// loses.
pub const CHUNK_PERIOD: Duration = Duration::from_millis(250);
/// See [`CHUNK_PERIOD`].
pub const CHUNK_CYCLES: u64 = 50;

/// Runs the logger until SIGINT/SIGTERM; returns its report.
pub fn run(options: &LoggerOptions) -> Result<Value, String> {
    signals::install_termination_handler();
    let domain = Domain::new(&options.domain).map_err(|e| e.to_string())?;
    let node = domain.node("logger").map_err(|e| e.to_string())?;
    let e = |e: &dyn std::fmt::Debug| format!("{e:?}");
    let telemetry = services::telemetry(&node).map_err(|x| x.to_string())?;
    let telemetry_sub =
        telemetry.subscriber_builder().buffer_size(services::TELEMETRY_BUFFER).create().map_err(|x| e(&x))?;
    let sensors = services::sensors(&node).map_err(|x| x.to_string())?;
    let sensors_sub = sensors.subscriber_builder().buffer_size(services::LOG_BUFFER).create().map_err(|x| e(&x))?;
    let commands = services::commands(&node).map_err(|x| x.to_string())?;
    let commands_sub = commands.subscriber_builder().buffer_size(services::LOG_BUFFER).create().map_err(|x| e(&x))?;
    let truth = services::ground_truth(&node).map_err(|x| x.to_string())?;
    let truth_sub = truth.subscriber_builder().buffer_size(services::LOG_BUFFER).create().map_err(|x| e(&x))?;
    // Opened last: the supervisor waits for this subscriber to know the logger is connected.
    let status = services::hal_status(&node).map_err(|x| x.to_string())?;
    let status_sub = status.subscriber_builder().buffer_size(services::LOG_BUFFER).create().map_err(|x| e(&x))?;

    let file = File::create(&options.out).map_err(|x| format!("{}: {x}", options.out.display()))?;
    let mut writer = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .chunk_size(Some(1 << 20))
        .library("hrp4-stack")
        .create(BufWriter::new(file))
        .map_err(|x| format!("{}: {x}", options.out.display()))?;
    if let Some(metadata) = options.scenario.as_deref().and_then(run_metadata) {
        writer
            .write_metadata(&mcap::records::Metadata { name: RUN_METADATA.to_string(), metadata })
            .map_err(|x| format!("{}: {x}", options.out.display()))?;
    }
    let mut channel = |topic: &str, name: &str, schema_data: Vec<u8>| -> Result<Channel, String> {
        let schema_id = writer.add_schema(name, "jsonschema", &schema_data).map_err(|x| x.to_string())?;
        let id = writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(|x| x.to_string())?;
        Ok(Channel { id, stats: StreamStats::default() })
    };
    let mut ch_telemetry = channel(schema::TELEMETRY_TOPIC, "hrp4.Telemetry", schema::telemetry_schema())?;
    let mut ch_sensors = channel(schema::SENSORS_TOPIC, "hrp4.SensorFrame", schema::sensors_schema())?;
    let mut ch_commands = channel(schema::COMMANDS_TOPIC, "hrp4.JointCommand", schema::commands_schema())?;
    let mut ch_truth = channel(schema::GROUND_TRUTH_TOPIC, "hrp4.GroundTruth", schema::ground_truth_schema())?;
    let mut ch_status = channel(schema::HAL_STATUS_TOPIC, "hrp4.HalStatus", schema::hal_status_schema())?;

    // After a termination request, keep draining until every buffer is empty. Every
    // CHUNK_PERIOD the open chunk is closed and written out, so that a logger killed without
    // warning loses at most that much (`stack log recover` reads the rest).
    let mut last_chunk = (std::time::Instant::now(), 0u64);
    loop {
        let stopping = signals::termination_requested();
        let mut received = 0usize;
        while let Ok(Some(s)) = telemetry_sub.receive() {
            write(&mut writer, &mut ch_telemetry, s.header.seq, s.header.stamp_ns, &schema::telemetry_json(&s))?;
            received += 1;
        }
        while let Ok(Some(s)) = sensors_sub.receive() {
            write(&mut writer, &mut ch_sensors, s.header.seq, s.header.stamp_ns, &schema::sensors_json(&s))?;
            received += 1;
        }
        while let Ok(Some(s)) = commands_sub.receive() {
            write(&mut writer, &mut ch_commands, s.header.seq, s.header.stamp_ns, &schema::commands_json(&s))?;
            received += 1;
        }
        while let Ok(Some(s)) = truth_sub.receive() {
            write(&mut writer, &mut ch_truth, s.header.seq, s.header.stamp_ns, &schema::ground_truth_json(&s))?;
            received += 1;
        }
        while let Ok(Some(s)) = status_sub.receive() {
            write(&mut writer, &mut ch_status, s.header.seq, s.header.stamp_ns, &schema::hal_status_json(&s))?;
            received += 1;
        }
        if stopping && received == 0 {
            break;
        }
        let cycles = ch_telemetry.stats.messages;
        if last_chunk.0.elapsed() >= CHUNK_PERIOD || cycles >= last_chunk.1 + CHUNK_CYCLES {
            writer.flush().map_err(|x| format!("cannot write {}: {x}", options.out.display()))?;
            last_chunk = (std::time::Instant::now(), cycles);
        }
        if received == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    writer.finish().map_err(|x| format!("cannot finalize {}: {x}", options.out.display()))?;
    drop(writer);

    let stream = |c: &Channel| json!({"messages": c.stats.messages, "gaps": c.stats.gaps});
    // Sensor frames may have gaps by design (simulated dropouts): they are reported, but only the
    // streams that are gapless by construction count as samples the logger dropped.
    let dropped = ch_telemetry.stats.gaps + ch_commands.stats.gaps + ch_truth.stats.gaps + ch_status.stats.gaps;
    let report = json!({
        "file": options.out.display().to_string(),
        "logger_dropped": dropped,
        "streams": {
            schema::TELEMETRY_TOPIC: stream(&ch_telemetry),
            schema::SENSORS_TOPIC: stream(&ch_sensors),
            schema::COMMANDS_TOPIC: stream(&ch_commands),
            schema::GROUND_TRUTH_TOPIC: stream(&ch_truth),
            schema::HAL_STATUS_TOPIC: stream(&ch_status),
        },
    });
    if let Some(path) = &options.summary_out {
        let bytes = serde_json::to_vec_pretty(&report).expect("a JSON value serialises");
        rt_support::fs::write_atomically(path, &bytes).map_err(|x| format!("{}: {x}", path.display()))?;
    }
    Ok(report)
}

/// Every message of an MCAP file, decoded from JSON, grouped by topic (in file order).
pub fn read_json_messages(path: &Path) -> Result<BTreeMap<String, Vec<Value>>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for message in mcap::read::MessageStream::new(&bytes).map_err(|e| format!("{}: {e}", path.display()))? {
        let message = message.map_err(|e| format!("{}: {e}", path.display()))?;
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
