//! MCAP logging end to end: every sample of every stream reaches the file, the file is finalized
//! on every exit path, and the standard (Python) MCAP reader reads it.

use std::process::Command;
use std::time::Duration;

use stack_tests::*;

fn topic_counts(mcap: &std::path::Path) -> serde_json::Value {
    // The MCAP project's own Python reader: an independent implementation of the format.
    let script = r#"
import json, sys, collections
from mcap.reader import make_reader
counts = collections.Counter()
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    assert summary is not None, "no summary: the file was not finalized"
    compressions = sorted({c.compression for c in summary.chunk_indexes})
    encodings = sorted({ch.message_encoding for ch in summary.channels.values()})
    schemas = sorted({s.encoding for s in summary.schemas.values()})
    for schema, channel, message in reader.iter_messages():
        if channel.message_encoding == "json":
            json.loads(message.data)
        counts[channel.topic] += 1
print(json.dumps({"counts": counts, "compressions": compressions, "encodings": encodings, "schemas": schemas}))
"#;
    let out = Command::new("python3").arg("-c").arg(script).arg(mcap).output().expect("python3");
    assert!(
        out.status.success(),
        "the Python mcap reader (pip install mcap zstandard; cargo xtask test installs it) failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_logged_lockstep_run_holds_every_sample_and_reads_back() {
    let dir = temp_dir("log_lockstep");
    let domain = domain("log_lockstep");
    let scenario = write_scenario(&dir, "log", "name = \"log\"\nduration = 4.0\nmode = \"lockstep\"\n");
    let mcap = dir.join("run.mcap");
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).unwrap();
    assert_eq!(s["logger_dropped"], 0);
    assert_eq!(s["heap_allocations_in_loop"], 0, "the logger connected before the loop started");
    let py = topic_counts(&mcap);
    for topic in ["/telemetry", "/sensors", "/commands", "/ground_truth", "/hal_status"] {
        assert_eq!(py["counts"][topic], 800, "{topic}: every one of the 800 samples");
    }
    assert_eq!(py["compressions"], serde_json::json!(["zstd"]));
    assert_eq!(py["encodings"], serde_json::json!(["json", "protobuf"]), "our streams, and Foxglove's for the 3D view");
    assert_eq!(py["schemas"], serde_json::json!(["jsonschema", "protobuf"]));
    // Our own reader agrees, and the content is the run's.
    let messages = tools_read(&mcap);
    let telemetry = &messages["/telemetry"];
    assert_eq!(telemetry.len(), 800);
    for (k, t) in telemetry.iter().enumerate() {
        assert_eq!(t["cycle"], k as u64, "in order, no gap");
    }
    let last = telemetry.last().unwrap();
    assert!((last["com"][2].as_f64().unwrap() - 0.78).abs() < 0.05, "a standing CoM height: {}", last["com"]);
    // The log says which run it is.
    let run = tools::logger::read_run_metadata(&mcap).expect("the log's run metadata");
    assert_eq!(run.get("scenario").map(String::as_str), Some("log"), "{run:?}");
    assert_eq!(run.get("generator").map(String::as_str), Some("standing"), "{run:?}");
    assert_eq!(run.get("mode").map(String::as_str), Some("lockstep"), "{run:?}");
    assert_no_resources_left(&domain);
}

/// What the 3D view's channels hold, read by the MCAP project's Python reader with its protobuf
/// decoder (the SDK's schemas, decoded by an independent implementation).
fn foxglove_channels(mcap: &std::path::Path) -> serde_json::Value {
    let script = r#"
import json, re, sys, collections
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
out = {"tf": collections.defaultdict(list), "markers": collections.Counter(), "scene": [], "description": [],
       "schemas": {}, "last_truth_body": None}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message in reader.iter_messages(topics=["/robot_description"]):
        out["schemas"][channel.topic] = schema.name
        out["description"].append(re.findall(r'<link name="([^"]+)"', json.loads(message.data)["data"]))
    f.seek(0)
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    topics = ["/tf/ground_truth", "/tf/estimate", "/markers", "/scene"]
    for schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
        out["schemas"][channel.topic] = schema.name
        if channel.topic in ("/tf/ground_truth", "/tf/estimate"):
            frames = [(t.parent_frame_id, t.child_frame_id) for t in decoded.transforms]
            out["tf"][channel.topic].append([message.log_time, len(frames), frames if len(out["tf"][channel.topic]) < 2 else []])
            for t in decoded.transforms:
                if t.child_frame_id == "BODY":
                    v = t.translation
                    out["last_truth_body"] = [message.log_time, v.x, v.y, v.z]
        elif channel.topic == "/markers":
            for e in decoded.entities:
                out["markers"][e.id] += 1
        elif channel.topic == "/scene":
            out["scene"].append({e.id: {"cubes": len(e.cubes), "lines": len(e.lines), "frame": e.frame_id} for e in decoded.entities})
print(json.dumps(out))
"#;
    let out = Command::new("python3").arg("-c").arg(script).arg(mcap).output().expect("python3");
    assert!(
        out.status.success(),
        "the Python mcap reader with its protobuf decoder (cargo xtask test installs it) failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The log of the staircase carries the robot for Foxglove's 3D panel: its description, every
/// link's frame every cycle for the simulated and the estimated robot, the stairs and the
/// planned footsteps once, and the markers every cycle.
#[test]
fn the_log_draws_the_robot_and_its_scene_in_foxglove() {
    let dir = temp_dir("log_foxglove");
    let domain = domain("log_foxglove");
    let scenario = repo_root().join("scenarios/walking/stairs_lmpc.toml");
    let mcap = dir.join("run.mcap");
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let s = read_summary(&dir.join("summary.json")).unwrap();
    assert_eq!(s["logger_dropped"], 0);
    let cycles = s["cycles"].as_u64().unwrap();
    let fx = foxglove_channels(&mcap);
    assert_eq!(fx["schemas"]["/tf/ground_truth"], "foxglove.FrameTransforms");
    assert_eq!(fx["schemas"]["/markers"], "foxglove.SceneUpdate");
    assert_eq!(fx["schemas"]["/robot_description"], "std_msgs/String");

    // The description: the shipped model, once.
    let links: Vec<String> = serde_json::from_value(fx["description"][0].clone()).unwrap();
    assert_eq!(fx["description"].as_array().unwrap().len(), 1);
    let model = robot_model::RobotConfig::hrp4c_defaults().unwrap().load_model().unwrap();
    assert_eq!(links.len(), model.links.len());

    // The simulated robot: the estimate's root placed once, then every link every cycle,
    // parented as the URDF's tree.
    let truth = fx["tf"]["/tf/ground_truth"].as_array().unwrap();
    assert_eq!(truth.len() as u64, cycles + 1, "one message a cycle after the estimate's root");
    assert_eq!(truth[0][2], serde_json::json!([["world", "estimate"]]));
    assert!(truth[1..].iter().all(|m| m[1] == links.len()), "every link, every cycle");
    let frames: Vec<(String, String)> = serde_json::from_value(truth[1][2].clone()).unwrap();
    let children: std::collections::BTreeSet<_> = frames.iter().map(|(_, c)| c.clone()).collect();
    assert_eq!(children, links.iter().cloned().collect(), "the description's links");
    for (parent, child) in &frames {
        let link = &model.links[model.link(child).unwrap()];
        let want = link.parent.map_or("world".to_string(), |p| model.links[p].name.clone());
        assert_eq!(parent, &want, "{child}");
    }
    // The estimated robot: the same links under its own root, every cycle.
    let estimate = fx["tf"]["/tf/estimate"].as_array().unwrap();
    assert_eq!(estimate.len() as u64, cycles, "every telemetry sample's sensor frame was drawn");
    assert!(estimate.iter().all(|m| m[1] == links.len()));
    let frames: Vec<(String, String)> = serde_json::from_value(estimate[0][2].clone()).unwrap();
    assert_eq!(frames[0], ("estimate".to_string(), "estimate/BODY".to_string()));
    assert!(frames.iter().all(|(_, c)| c.starts_with("estimate/")));

    // The values are the run's: the last true base position is the ground truth's.
    let messages = tools_read(&mcap);
    let last = messages["/ground_truth"].last().unwrap();
    let body = fx["last_truth_body"].as_array().unwrap();
    assert_eq!(body[0], last["header"]["stamp_ns"]);
    for k in 0..3 {
        assert!((body[k + 1].as_f64().unwrap() - last["base_position"][k].as_f64().unwrap()).abs() < 1e-12);
    }

    // The scene once: the five steps of the staircase and the plan's contacts (the initial
    // stance and the ten steps the summary counts).
    let scene = fx["scene"].as_array().unwrap();
    assert_eq!(scene.len(), 1);
    assert_eq!(scene[0]["scene"]["cubes"], 5);
    let planned = s["steps_planned"].as_u64().unwrap();
    assert_eq!(scene[0]["planned_footsteps"]["lines"].as_u64().unwrap(), planned + 2);
    // The markers: the estimate's every cycle, the truth's every period.
    for id in ["zmp_dcm_com", "support_polygon", "contact_forces", "com_truth"] {
        assert_eq!(fx["markers"][id].as_u64().unwrap(), cycles, "{id}");
    }
    assert_no_resources_left(&domain);

    // The shipped Foxglove layout names only what the log has: its 3D topics are channels of
    // the log, and every plotted path a field of the telemetry.
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(repo_root().join("docs/foxglove/layout.json")).unwrap()).unwrap();
    let three_d = &layout["configById"]["3D!robot"];
    for topic in three_d["topics"].as_object().unwrap().keys() {
        assert!(fx["schemas"].get(topic).is_some(), "the layout's 3D topic {topic} is in the log");
    }
    let telemetry_sample = &messages["/telemetry"][10];
    let mut plotted = 0;
    for (id, panel) in layout["configById"].as_object().unwrap() {
        for path in panel["paths"].as_array().into_iter().flatten() {
            let value = path["value"].as_str().unwrap();
            let field = value.strip_prefix("/telemetry.").unwrap_or_else(|| panel_error(id, value));
            let (name, index) = match field.split_once('[') {
                Some((n, i)) => (n, Some(i.trim_end_matches(']').parse::<usize>().unwrap())),
                None => (field, None),
            };
            let v = &telemetry_sample[name];
            let v = index.map_or(v, |i| &v[i]);
            assert!(v.is_number(), "{id}: {value} is a number of the telemetry: {v}");
            plotted += 1;
        }
    }
    assert!(plotted >= 10, "{plotted} plotted paths");

    // `stack render` draws the run from this log alone: one frame every 1/fps of the link
    // frames' time span, each with the robot drawn on the white background.
    let gif_path = dir.join("run.gif");
    let out = Command::new(bin_dir().join("stack"))
        .args(["render", "--fps", "5", "--size", "320x240", "--out"])
        .arg(&gif_path)
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let first = truth[1][0].as_u64().unwrap();
    let last = truth.last().unwrap()[0].as_u64().unwrap();
    let expected = (last - first) / 200_000_000 + 1;
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options.read_info(std::fs::File::open(&gif_path).unwrap()).unwrap();
    let (w, h) = (decoder.width() as usize, decoder.height() as usize);
    assert_eq!((w, h), (320, 240));
    let mut frames = 0u64;
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        frames += 1;
        if frames == 50 {
            // The robot's shaded grey-blue, in the middle third of the picture (it follows the base).
            let pixels: Vec<&[u8]> = frame.buffer.chunks(4).collect();
            let robot = (h / 3..2 * h / 3)
                .flat_map(|y| (w / 3..2 * w / 3).map(move |x| y * w + x))
                .filter(|&i| {
                    let p = pixels[i];
                    p[2] > p[0] + 8 && p[2] < 250 && p[0] > 60
                })
                .count();
            assert!(robot > 200, "the robot is in the frame: {robot} pixels of its colour");
        }
    }
    assert_eq!(frames, expected, "one frame every 0.2 s of the run");
    let still = dir.join("still.png");
    let out = Command::new(bin_dir().join("stack"))
        .args(["render", "--still", "30", "--out"])
        .arg(&still)
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(out.status.success(), "a still after the end is the last frame: {}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::metadata(&still).unwrap().len() > 10_000);
}

/// `stack render` refuses what it cannot do, with the reason, and writes nothing.
#[test]
fn render_refuses_bad_output_and_a_missing_log() {
    let dir = temp_dir("render_refused");
    let mcap = dir.join("missing.mcap");
    let stack = |args: &[&str]| Command::new(bin_dir().join("stack")).arg("render").args(args).output().unwrap();
    let out = stack(&[mcap.to_str().unwrap(), "--out", dir.join("x.avi").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("the output must end in gif or mp4"));
    let out = stack(&[mcap.to_str().unwrap(), "--out", dir.join("x.gif").to_str().unwrap(), "--fps", "0"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--fps 0: must be in (0, 100]"));
    let out = stack(&[mcap.to_str().unwrap(), "--out", dir.join("x.gif").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.mcap"), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!dir.join("x.gif").exists() && !dir.join("x.avi").exists());
}

fn panel_error(id: &str, value: &str) -> ! {
    panic!("{id}: {value} is not a telemetry path")
}

fn tools_read(mcap: &std::path::Path) -> std::collections::BTreeMap<String, Vec<serde_json::Value>> {
    tools::logger::read_json_messages(mcap).expect("our reader reads our file")
}

#[test]
fn the_log_is_finalized_when_the_stack_is_interrupted() {
    let dir = temp_dir("log_sigint");
    let domain = domain("log_sigint");
    let scenario = write_scenario(&dir, "log", "name = \"log\"\nduration = 30.0\nmode = \"realtime\"\n");
    let mcap = dir.join("run.mcap");
    let child = stack_command(&scenario, &dir.join("summary.json"), &domain)
        .arg("--log")
        .arg(&mcap)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let output = child.wait_with_output().unwrap();
    assert_eq!(output.status.code(), Some(1));
    let s = read_summary(&dir.join("summary.json")).unwrap();
    assert_eq!(s["logger_dropped"], 0, "real time, 200 Hz: nothing lost");
    let cycles = s["cycles"].as_u64().unwrap();
    let py = topic_counts(&mcap);
    assert_eq!(py["counts"]["/telemetry"].as_u64().unwrap(), cycles, "the log holds every cycle up to the stop");
    assert_no_resources_left(&domain);
}

#[test]
fn the_log_is_finalized_when_a_process_dies() {
    let dir = temp_dir("log_kill");
    let domain = domain("log_kill");
    let scenario = write_scenario(
        &dir,
        "log",
        "name = \"log\"\nduration = 5.0\nmode = \"lockstep\"\n[faults]\nkill_rt_loop_at = 2.0\n",
    );
    let mcap = dir.join("run.mcap");
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    assert_eq!(output.status.code(), Some(1));
    let py = topic_counts(&mcap);
    let telemetry = py["counts"]["/telemetry"].as_u64().unwrap();
    assert!(telemetry >= 390, "the log is complete up to the fault at 2 s: {telemetry} cycles");
    assert_no_resources_left(&domain);
}

#[test]
fn the_figures_of_a_log_are_rendered_as_png_and_svg() {
    let dir = temp_dir("plot");
    let domain = domain("plot");
    let scenario = write_scenario(
        &dir,
        "plot",
        "name = \"plot\"\nduration = 3.0\nmode = \"lockstep\"\n[[push]]\nt = 1.0\nforce = [0.0, 50.0, 0.0]\nduration = 0.1\nlink = \"BODY\"\n",
    );
    let mcap = dir.join("run.mcap");
    let output = stack_command(&scenario, &dir.join("summary.json"), &domain).arg("--log").arg(&mcap).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let figures = dir.join("figures");
    let output =
        Command::new(bin_dir().join("stack")).arg("plot").arg(&mcap).arg("--out").arg(&figures).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    for stem in [
        "zmp_dcm_sagittal",
        "zmp_dcm_lateral",
        "top_view",
        "foot_forces",
        "com_height",
        "compute_histogram",
        "deadline_misses",
    ] {
        let png = std::fs::read(figures.join(format!("{stem}.png"))).unwrap_or_else(|_| panic!("{stem}.png"));
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png is a PNG");
        // IHDR: width and height, big-endian, at bytes 16..24.
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 1100);
        assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 600);
        let svg = std::fs::read_to_string(figures.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("polyline"), "{stem}.svg has lines");
    }
    assert_no_resources_left(&domain);
}

#[test]
fn a_missing_log_is_a_clear_error() {
    let output = Command::new(bin_dir().join("stack"))
        .args(["plot", "/nonexistent/run.mcap", "--out", "/tmp/x"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("/nonexistent/run.mcap") && !stderr.contains("panicked"), "{stderr}");
}
