//! The live view end to end: `stack run --live` serves the streams over the Foxglove WebSocket
//! protocol from the logger; a viewer (a WebSocket client speaking the protocol, here) connects,
//! sees the channels advertised, subscribes, receives telemetry and link frames, unsubscribes
//! and leaves, and the run is not disturbed: the log written beside it keeps every cycle and
//! nothing is dropped.

use std::net::TcpStream;
use std::time::{Duration, Instant};

use foxglove::messages::FrameTransforms;
use foxglove::Decode;
use serde_json::{json, Value};
use stack_tests::*;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

type Socket = WebSocket<MaybeTlsStream<TcpStream>>;

fn connect(port: u16, deadline: Duration) -> Socket {
    let start = Instant::now();
    loop {
        let mut request = format!("ws://127.0.0.1:{port}").into_client_request().unwrap();
        request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        match tungstenite::connect(request) {
            Ok((socket, response)) => {
                let protocol =
                    response.headers().get("Sec-WebSocket-Protocol").map(|v| v.to_str().unwrap().to_string());
                assert_eq!(protocol.as_deref(), Some("foxglove.sdk.v1"), "the server speaks Foxglove's protocol");
                if let MaybeTlsStream::Plain(s) = socket.get_ref() {
                    s.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
                }
                return socket;
            }
            Err(e) if start.elapsed() > deadline => panic!("no live server on port {port}: {e}"),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

/// A binary message of the protocol: opcode 1, subscription id, time, payload.
fn data_message(bytes: &[u8]) -> Option<(u32, u64, &[u8])> {
    if bytes.len() < 13 || bytes[0] != 1 {
        return None;
    }
    let sub = u32::from_le_bytes(bytes[1..5].try_into().unwrap());
    let time = u64::from_le_bytes(bytes[5..13].try_into().unwrap());
    Some((sub, time, &bytes[13..]))
}

#[test]
fn a_viewer_connects_subscribes_and_leaves_without_disturbing_the_run() {
    let dir = temp_dir("live");
    let domain = domain("live");
    let port = 20000 + (std::process::id() % 20000) as u16;
    let scenario = write_scenario(&dir, "live", "name = \"live\"\nduration = 6.0\nmode = \"realtime\"\n");
    let mcap = dir.join("run.mcap");
    let child = stack_command(&scenario, &dir.join("summary.json"), &domain)
        .arg("--log")
        .arg(&mcap)
        .arg("--live")
        .arg(format!("127.0.0.1:{port}"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut socket = connect(port, Duration::from_secs(5));

    // The channels, as advertised.
    let mut channels: std::collections::BTreeMap<String, (u64, String)> = Default::default();
    let start = Instant::now();
    // The channels come in several advertise messages: every one must be advertised within 5 s.
    let expected =
        ["/telemetry", "/tf/ground_truth", "/sensors", "/markers", "/scene", "/robot_description", "/tf/estimate"];
    while !expected.iter().all(|topic| channels.contains_key(*topic)) {
        assert!(start.elapsed() < Duration::from_secs(5), "advertised: {channels:?}");
        if let Ok(Message::Text(text)) = socket.read() {
            let v: Value = serde_json::from_str(&text).unwrap();
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().unwrap() {
                    let topic = c["topic"].as_str().unwrap().to_string();
                    channels.insert(topic, (c["id"].as_u64().unwrap(), c["schemaName"].as_str().unwrap().to_string()));
                }
            }
        }
    }
    assert_eq!(channels["/tf/ground_truth"].1, "foxglove.FrameTransforms");
    assert_eq!(channels["/telemetry"].1, "hrp4.Telemetry");
    let subscribe = json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": channels["/telemetry"].0},
        {"id": 2, "channelId": channels["/tf/ground_truth"].0},
    ]});
    socket.send(Message::Text(subscribe.to_string().into())).unwrap();

    // Telemetry (JSON, in cycle order) and the robot's link frames (protobuf) arrive.
    let links = robot_model::RobotConfig::hrp4c_defaults().unwrap().load_model().unwrap().links.len();
    let (mut telemetry, mut frames, mut last_cycle) = (0, 0, None::<u64>);
    let start = Instant::now();
    while telemetry < 40 || frames < 40 {
        assert!(start.elapsed() < Duration::from_secs(5), "received {telemetry} telemetry and {frames} frames");
        let Ok(Message::Binary(bytes)) = socket.read() else { continue };
        let Some((sub, _time, payload)) = data_message(&bytes) else { continue };
        match sub {
            1 => {
                let t: Value = serde_json::from_slice(payload).unwrap();
                let cycle = t["cycle"].as_u64().unwrap();
                assert!(last_cycle.is_none_or(|c| cycle > c), "in order");
                last_cycle = Some(cycle);
                telemetry += 1;
            }
            2 => {
                let tf = FrameTransforms::decode(payload).unwrap();
                if tf.transforms.len() > 1 {
                    assert_eq!(tf.transforms.len(), links, "every link");
                    frames += 1;
                }
            }
            other => panic!("a message of subscription {other}, never asked for"),
        }
    }

    // Unsubscribed, nothing more comes (after what was already in flight).
    let unsubscribe = json!({"op": "unsubscribe", "subscriptionIds": [1, 2]});
    socket.send(Message::Text(unsubscribe.to_string().into())).unwrap();
    let quiet = Instant::now() + Duration::from_millis(300);
    while Instant::now() < quiet {
        let _ = socket.read();
    }
    let mut after = 0;
    let end = Instant::now() + Duration::from_millis(500);
    while Instant::now() < end {
        if let Ok(Message::Binary(bytes)) = socket.read() {
            after += usize::from(data_message(&bytes).is_some());
        }
    }
    assert_eq!(after, 0, "no data after unsubscribing");
    let _ = socket.close(None);
    drop(socket);

    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).unwrap();
    assert!(faults_beside_host_stalls(&s).is_empty(), "{:?}", faults(&s));
    assert_eq!(s["logger_dropped"], 0, "the logger kept up with a viewer attached");
    let logger = &s["processes"]["logger"];
    assert_eq!(logger["live"]["address"], format!("127.0.0.1:{port}"));
    assert!(logger["live"]["clients_max"].as_u64().unwrap() >= 1, "{}", logger["live"]);
    let cycles = s["cycles"].as_u64().unwrap();
    assert!(cycles >= 1150, "6 s real time: {cycles}");
    assert_eq!(logger["streams"]["/telemetry"]["messages"].as_u64(), Some(cycles), "the log holds every cycle");
    assert_no_resources_left(&domain);
}

/// `--live` refuses an address that is not HOST:PORT before anything starts.
#[test]
fn a_bad_live_address_is_refused_before_start() {
    let dir = temp_dir("live_bad");
    let domain = domain("live_bad");
    let scenario = write_scenario(&dir, "live", "name = \"live\"\nduration = 1.0\nmode = \"lockstep\"\n");
    let output =
        stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--live").arg("8765").output().unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("--live") && stderr.contains("expected HOST:PORT"), "{stderr}");
    assert!(processes_of(&domain).is_empty());
    assert_no_resources_left(&domain);
    assert!(run_dirs_of(&domain).is_empty(), "a refused run leaves no run directory: {:?}", run_dirs_of(&domain));
    // The same for a log in a directory that does not exist.
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain)
        .arg("--log")
        .arg(dir.join("no/such/dir/run.mcap"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&output.stderr).contains("does not exist"));
    assert!(run_dirs_of(&domain).is_empty(), "{:?}", run_dirs_of(&domain));
}

/// The supervisor's run directories (`/tmp/hrp4-stack-<pid>-<domain>`) of a domain.
fn run_dirs_of(domain: &str) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(std::env::temp_dir())
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            name.starts_with("hrp4-stack-") && name.ends_with(&format!("-{domain}"))
        })
        .collect()
}
