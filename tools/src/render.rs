//! `stack render LOG.mcap --out run.gif`: an animation of a run, headless, from its log alone
//! (docs/logs.md).
//!
//! The robot is drawn from the log's link frames ([`crate::foxglove_scene`]: the simulation's
//! when the log has them, else the estimate's) and the primitive shapes of the logged robot
//! description, as a shaded 3D figure in an orthographic view that follows the base; the scene's
//! stairs and boxes and the planned footsteps come from the log's `/scene`, the measured ZMP
//! (orange) and DCM (violet) from the telemetry, and the caption gives the run, the time, the step
//! and the faults seen so far (a fall, the safe mode, deadline misses, rejected frames). The
//! frames are encoded as GIF, or as MP4 through `ffmpeg` when it is installed; `--still T` writes
//! the frame at time T as PNG.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};

use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::Decode;
use nalgebra::{Isometry3, Point3, Vector3};
use plotters::prelude::*;
use robot_model::model::ShapeKind;
use robot_model::Model;
use serde_json::Value;

use crate::foxglove_scene::{
    isometry, DESCRIPTION_TOPIC, ESTIMATE_PREFIX, SCENE_TOPIC, TF_ESTIMATE_TOPIC, TF_TRUTH_TOPIC,
};
use crate::log_schema::{GROUND_TRUTH_TOPIC, TELEMETRY_TOPIC};

/// Options of `stack render`.
#[derive(Debug, Clone)]
pub struct RenderOptions {
    /// Frames per second of simulated time.
    pub fps: f64,
    /// Image size in pixels.
    pub size: (u32, u32),
    /// Render only this frame (PNG), at this time [s].
    pub still: Option<f64>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self { fps: 10.0, size: (640, 480), still: None }
    }
}

/// What a render wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// The file written.
    pub file: PathBuf,
    /// Frames in it.
    pub frames: usize,
    /// Which robot was drawn (`ground truth` or `estimate`).
    pub source: &'static str,
}

/// One link-frame sample: the time and every link's world pose by name.
struct Pose3 {
    time_ns: u64,
    links: HashMap<String, Isometry3<f64>>,
}

/// The telemetry an animation frame shows.
#[derive(Debug, Clone, Copy)]
struct Marks {
    time_ns: u64,
    zmp: [f64; 3],
    dcm: [f64; 3],
    step: u64,
    safe_mode: bool,
    deadline_misses: u64,
    rejected_frames: u64,
}

/// Everything of a log the animation needs.
struct RunLog {
    model: Model,
    poses: Vec<Pose3>,
    source: &'static str,
    solids: Vec<(Isometry3<f64>, [f64; 3])>,
    footsteps: Vec<(Vec<[f64; 3]>, RGBColor)>,
    marks: Vec<Marks>,
    fall_ns: Option<u64>,
    title: String,
}

fn vec3(v: &Value) -> Option<[f64; 3]> {
    let a = v.as_array()?;
    Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?, a.get(2)?.as_f64()?])
}

fn read_log(mcap: &Path) -> Result<RunLog, String> {
    let name = mcap.display();
    let bytes = std::fs::read(mcap).map_err(|e| format!("{name}: {e}"))?;
    let mut urdf = None;
    let mut tf: BTreeMap<&'static str, Vec<(u64, FrameTransforms)>> = BTreeMap::new();
    let mut scene = None;
    let mut telemetry = Vec::new();
    let mut fall_ns = None;
    for message in mcap::read::MessageStream::new(&bytes).map_err(|e| format!("{name}: {e}"))? {
        let m = message.map_err(|e| format!("{name}: {e}"))?;
        let topic = m.channel.topic.as_str();
        let decode_error = |e: &dyn std::fmt::Display| format!("{name}: {topic}: {e}");
        match topic {
            DESCRIPTION_TOPIC => {
                let v: Value = serde_json::from_slice(&m.data).map_err(|e| decode_error(&e))?;
                urdf = v["data"].as_str().map(str::to_string);
            }
            TF_TRUTH_TOPIC | TF_ESTIMATE_TOPIC => {
                let key = if topic == TF_TRUTH_TOPIC { TF_TRUTH_TOPIC } else { TF_ESTIMATE_TOPIC };
                let t = FrameTransforms::decode(&m.data[..]).map_err(|e| decode_error(&e))?;
                tf.entry(key).or_default().push((m.log_time, t));
            }
            SCENE_TOPIC => scene = Some(SceneUpdate::decode(&m.data[..]).map_err(|e| decode_error(&e))?),
            TELEMETRY_TOPIC => {
                let v: Value = serde_json::from_slice(&m.data).map_err(|e| decode_error(&e))?;
                telemetry.push(Marks {
                    time_ns: m.log_time,
                    zmp: vec3(&v["zmp"]).unwrap_or([f64::NAN; 3]),
                    dcm: vec3(&v["dcm"]).unwrap_or([f64::NAN; 3]),
                    step: v["step"].as_u64().unwrap_or(0),
                    safe_mode: v["safe_mode"].as_u64().unwrap_or(0) != 0,
                    deadline_misses: v["deadline_misses"].as_u64().unwrap_or(0),
                    rejected_frames: v["rejected_frames"].as_u64().unwrap_or(0),
                });
            }
            GROUND_TRUTH_TOPIC if fall_ns.is_none() => {
                let v: Value = serde_json::from_slice(&m.data).map_err(|e| decode_error(&e))?;
                if v["fell"].as_u64().unwrap_or(0) != 0 {
                    fall_ns = Some(m.log_time);
                }
            }
            _ => {}
        }
    }
    let urdf = urdf.ok_or_else(|| {
        format!("{name}: no robot description ({DESCRIPTION_TOPIC}): the log was written before the 3D view, or without its scenario")
    })?;
    let model = Model::from_urdf_str(&urdf, DESCRIPTION_TOPIC).map_err(|e| format!("{name}: {e}"))?;
    // The simulation's robot where there is one (its first message only places the estimate's
    // root), else the estimate's.
    let truth_frames = tf.get(TF_TRUTH_TOPIC).map_or(0, |v| v.iter().filter(|(_, t)| t.transforms.len() > 1).count());
    let (source, topic) =
        if truth_frames > 0 { ("ground truth", TF_TRUTH_TOPIC) } else { ("estimate", TF_ESTIMATE_TOPIC) };
    let poses: Vec<Pose3> = tf
        .remove(topic)
        .unwrap_or_default()
        .into_iter()
        .filter(|(_, t)| t.transforms.len() > 1)
        .map(|(time_ns, t)| {
            // Keyed by link name: the estimate's frames without their prefix; a root's parent
            // (`world`, `estimate`) is the origin.
            let link = |frame: &str| frame.strip_prefix(ESTIMATE_PREFIX).unwrap_or(frame).to_string();
            let mut world: HashMap<String, Isometry3<f64>> = HashMap::new();
            for f in &t.transforms {
                let parent = world.get(&link(&f.parent_frame_id)).copied().unwrap_or_else(Isometry3::identity);
                world.insert(link(&f.child_frame_id), parent * isometry(&f.translation, &f.rotation));
            }
            Pose3 { time_ns, links: world }
        })
        .collect();
    if poses.is_empty() {
        return Err(format!("{name}: no link frames ({TF_TRUTH_TOPIC} or {TF_ESTIMATE_TOPIC}) to draw"));
    }
    let mut solids = Vec::new();
    let mut footsteps = Vec::new();
    for e in scene.iter().flat_map(|s| s.entities.iter()) {
        for c in &e.cubes {
            let p = c.pose.unwrap_or_default();
            let s = c.size.unwrap_or_default();
            solids.push((isometry(&p.position, &p.orientation), [s.x, s.y, s.z]));
        }
        for l in &e.lines {
            let c = l.color.unwrap_or_default();
            let rgb = RGBColor((c.r * 255.0) as u8, (c.g * 255.0) as u8, (c.b * 255.0) as u8);
            footsteps.push((l.points.iter().map(|p| [p.x, p.y, p.z]).collect(), rgb));
        }
    }
    let run = crate::logger::read_run_metadata(mcap).unwrap_or_default();
    let title = match (run.get("scenario"), run.get("generator")) {
        (Some(s), Some(g)) => format!("{s} ({g}, {})", run.get("stabilizer").map_or("?", String::as_str)),
        _ => name.to_string(),
    };
    Ok(RunLog { model, poses, source, solids, footsteps, marks: telemetry, fall_ns, title })
}

/// Orthographic camera looking at `target` from the azimuth and elevation of [`VIEW`].
struct Camera {
    target: Vector3<f64>,
    right: Vector3<f64>,
    up: Vector3<f64>,
    toward: Vector3<f64>,
    scale: f64,
    center: (f64, f64),
}

/// The view: azimuth and elevation of the camera [rad], and the height of the picture [m].
const VIEW: (f64, f64, f64) = (-1.15, 0.32, 2.2);

impl Camera {
    fn new(target: Vector3<f64>, size: (u32, u32)) -> Self {
        let (az, el, height) = VIEW;
        let toward = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let right = Vector3::z().cross(&toward).normalize();
        let up = toward.cross(&right);
        Self {
            target,
            right,
            up,
            toward,
            scale: f64::from(size.1) / height,
            center: (f64::from(size.0) / 2.0, f64::from(size.1) * 0.55),
        }
    }

    fn project(&self, p: &Vector3<f64>) -> ((i32, i32), f64) {
        let d = p - self.target;
        let x = self.center.0 + d.dot(&self.right) * self.scale;
        let y = self.center.1 - d.dot(&self.up) * self.scale;
        ((x.round() as i32, y.round() as i32), d.dot(&self.toward))
    }
}

/// A filled face or disc to draw, back to front.
enum Item {
    Face { points: Vec<(i32, i32)>, color: RGBColor },
    Disc { center: (i32, i32), radius: i32, color: RGBColor },
}

fn shade(color: RGBColor, normal: &Vector3<f64>) -> RGBColor {
    let light = Vector3::new(0.3, -0.5, 0.8).normalize();
    let k = 0.5 + 0.5 * normal.dot(&light).max(0.0);
    let s = |c: u8| (f64::from(c) * k).min(255.0) as u8;
    RGBColor(s(color.0), s(color.1), s(color.2))
}

/// The faces of a convex polyhedron given by its vertices and faces (counter-clockwise seen from
/// outside), those facing the camera.
fn faces(cam: &Camera, vertices: &[Vector3<f64>], polys: &[Vec<usize>], color: RGBColor, out: &mut Vec<(f64, Item)>) {
    for poly in polys {
        let (a, b, c) = (vertices[poly[0]], vertices[poly[1]], vertices[poly[2]]);
        let normal = (b - a).cross(&(c - a));
        if normal.norm() < 1e-12 || normal.dot(&cam.toward) <= 0.0 {
            continue;
        }
        let normal = normal.normalize();
        let mut depth = 0.0;
        let points = poly
            .iter()
            .map(|&i| {
                let (p, d) = cam.project(&vertices[i]);
                depth += d;
                p
            })
            .collect();
        out.push((depth / poly.len() as f64, Item::Face { points, color: shade(color, &normal) }));
    }
}

fn cuboid(cam: &Camera, pose: &Isometry3<f64>, size: [f64; 3], color: RGBColor, out: &mut Vec<(f64, Item)>) {
    let h = size.map(|s| s / 2.0);
    let v: Vec<Vector3<f64>> = (0..8)
        .map(|i| {
            let sx = if i & 1 == 0 { -h[0] } else { h[0] };
            let sy = if i & 2 == 0 { -h[1] } else { h[1] };
            let sz = if i & 4 == 0 { -h[2] } else { h[2] };
            pose.transform_point(&Point3::new(sx, sy, sz)).coords
        })
        .collect();
    let polys =
        [vec![0, 2, 3, 1], vec![4, 5, 7, 6], vec![0, 1, 5, 4], vec![2, 6, 7, 3], vec![0, 4, 6, 2], vec![1, 3, 7, 5]];
    faces(cam, &v, &polys, color, out);
}

const CYLINDER_SIDES: usize = 12;

fn cylinder(
    cam: &Camera,
    pose: &Isometry3<f64>,
    radius: f64,
    length: f64,
    color: RGBColor,
    out: &mut Vec<(f64, Item)>,
) {
    let n = CYLINDER_SIDES;
    let mut v = Vec::with_capacity(2 * n);
    for z in [-length / 2.0, length / 2.0] {
        for k in 0..n {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            v.push(pose.transform_point(&Point3::new(radius * a.cos(), radius * a.sin(), z)).coords);
        }
    }
    let mut polys: Vec<Vec<usize>> = (0..n).map(|k| vec![k, (k + 1) % n, n + (k + 1) % n, n + k]).collect();
    polys.push((0..n).rev().collect());
    polys.push((n..2 * n).collect());
    faces(cam, &v, &polys, color, out);
}

fn disc(cam: &Camera, center: &Vector3<f64>, radius: f64, color: RGBColor, out: &mut Vec<(f64, Item)>) {
    let (p, d) = cam.project(center);
    out.push((d, Item::Disc { center: p, radius: (radius * cam.scale).round().max(1.0) as i32, color }));
}

const ROBOT_COLOR: RGBColor = RGBColor(176, 186, 204);
const SCENE_COLOR: RGBColor = RGBColor(170, 170, 170);
const ZMP_COLOR: RGBColor = RGBColor(230, 85, 13);
const DCM_COLOR: RGBColor = RGBColor(117, 107, 177);

fn drawing_error<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

fn draw_items<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    mut items: Vec<(f64, Item)>,
) -> Result<(), String> {
    items.sort_by(|a, b| a.0.total_cmp(&b.0));
    let e = drawing_error::<DB::ErrorType>;
    for (_, item) in items {
        match item {
            Item::Face { points, color } => {
                area.draw(&Polygon::new(points.clone(), color.filled())).map_err(e)?;
                let mut outline = points;
                outline.push(outline[0]);
                area.draw(&PathElement::new(outline, RGBColor(90, 95, 105).stroke_width(1))).map_err(e)?;
            }
            Item::Disc { center, radius, color } => {
                area.draw(&Circle::new(center, radius, color.filled())).map_err(e)?;
            }
        }
    }
    Ok(())
}

/// Draws the frame at `time_ns` into an RGB buffer.
fn draw_frame(log: &RunLog, time_ns: u64, size: (u32, u32), buffer: &mut [u8]) -> Result<(), String> {
    let pose = &log.poses[log.poses.partition_point(|p| p.time_ns <= time_ns).saturating_sub(1)];
    let base = pose.links.get(&log.model.links[0].name).copied().unwrap_or_else(Isometry3::identity);
    let b = base.translation.vector;
    let cam = Camera::new(Vector3::new(b.x, b.y, b.z - 0.1), size);
    let area = BitMapBackend::with_buffer(buffer, size).into_drawing_area();
    let e = drawing_error;
    area.fill(&WHITE).map_err(|x| x.to_string())?;

    // The ground: a 0.25 m grid around the robot.
    let (gx, gy) = ((b.x / 0.25).round() * 0.25, (b.y / 0.25).round() * 0.25);
    for k in -8..=8 {
        let o = f64::from(k) * 0.25;
        for (p, q) in [
            (Vector3::new(gx + o, gy - 2.0, 0.0), Vector3::new(gx + o, gy + 2.0, 0.0)),
            (Vector3::new(gx - 2.0, gy + o, 0.0), Vector3::new(gx + 2.0, gy + o, 0.0)),
        ] {
            area.draw(&PathElement::new(vec![cam.project(&p).0, cam.project(&q).0], RGBColor(225, 225, 225)))
                .map_err(e)?;
        }
    }
    let mut scene = Vec::new();
    for (pose, size) in &log.solids {
        cuboid(&cam, pose, *size, SCENE_COLOR, &mut scene);
    }
    draw_items(&area, scene)?;
    for (points, color) in &log.footsteps {
        let mut path: Vec<(i32, i32)> = points.iter().map(|p| cam.project(&Vector3::from(*p)).0).collect();
        path.extend(path.first().copied());
        area.draw(&PathElement::new(path, color.stroke_width(2))).map_err(e)?;
    }
    let marks = log.marks.partition_point(|m| m.time_ns <= time_ns).checked_sub(1).map(|k| log.marks[k]);
    if let Some(m) = marks {
        for (p, color) in [(m.zmp, ZMP_COLOR), (m.dcm, DCM_COLOR)] {
            if p.iter().all(|v| v.is_finite()) {
                let (c, _) = cam.project(&Vector3::from(p));
                area.draw(&Circle::new(c, 5, color.filled())).map_err(e)?;
            }
        }
    }

    let mut robot = Vec::new();
    for link in &log.model.links {
        let Some(world) = pose.links.get(&link.name) else { continue };
        for shape in &link.shapes {
            let at = world * shape.origin;
            match shape.kind {
                ShapeKind::Box(size) => cuboid(&cam, &at, size, ROBOT_COLOR, &mut robot),
                ShapeKind::Cylinder { radius, length } => cylinder(&cam, &at, radius, length, ROBOT_COLOR, &mut robot),
                ShapeKind::Capsule { radius, length } => {
                    cylinder(&cam, &at, radius, length, ROBOT_COLOR, &mut robot);
                    for z in [-length / 2.0, length / 2.0] {
                        let c = at.transform_point(&Point3::new(0.0, 0.0, z)).coords;
                        disc(&cam, &c, radius, shade(ROBOT_COLOR, &cam.toward), &mut robot);
                    }
                }
                ShapeKind::Sphere(radius) => {
                    disc(&cam, &at.translation.vector, radius, shade(ROBOT_COLOR, &cam.toward), &mut robot)
                }
            }
        }
    }
    draw_items(&area, robot)?;

    // Caption: the run, the time, the step, and the faults so far.
    let t = time_ns as f64 * 1e-9;
    let mut status = vec![format!("t = {t:6.2} s")];
    if let Some(m) = marks {
        status.push(format!("step {}", m.step));
        if m.safe_mode {
            status.push("SAFE MODE".to_string());
        }
        if m.deadline_misses > 0 {
            status.push(format!("{} deadline misses", m.deadline_misses));
        }
        if m.rejected_frames > 0 {
            status.push(format!("{} rejected frames", m.rejected_frames));
        }
    }
    if let Some(f) = log.fall_ns.filter(|f| *f <= time_ns) {
        status.push(format!("FELL at {:.2} s", f as f64 * 1e-9));
    }
    let font = ("sans-serif", 16).into_font();
    area.draw(&Text::new(log.title.clone(), (10, 8), font.clone().color(&BLACK))).map_err(e)?;
    area.draw(&Text::new(status.join("   "), (10, 28), font.color(&BLACK))).map_err(e)?;
    let legend =
        format!("robot: {}   planned footsteps: left blue, right red   dots: ZMP orange, DCM violet", log.source);
    area.draw(&Text::new(
        legend,
        (10, size.1 as i32 - 22),
        ("sans-serif", 13).into_font().color(&RGBColor(80, 80, 80)),
    ))
    .map_err(e)?;
    area.present().map_err(|x| x.to_string())?;
    Ok(())
}

/// Renders the run of `mcap` into `out` (`.gif`, `.mp4`, or `.png` with `still`).
pub fn render(mcap: &Path, out: &Path, options: &RenderOptions) -> Result<Rendered, String> {
    if !(options.fps > 0.0 && options.fps <= 100.0) {
        return Err(format!("--fps {}: must be in (0, 100]", options.fps));
    }
    let (w, h) = options.size;
    if !(64..=4096).contains(&w) || !(64..=4096).contains(&h) {
        return Err(format!("--size {w}x{h}: each side must be in [64, 4096] pixels"));
    }
    let kind = out.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let allowed = if options.still.is_some() { ["png"].as_slice() } else { ["gif", "mp4"].as_slice() };
    if !allowed.contains(&kind.as_str()) {
        return Err(format!("{}: the output must end in {}", out.display(), allowed.join(" or ")));
    }
    crate::plot::register_font()?;
    let log = read_log(mcap)?;
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    if let Some(t) = options.still {
        draw_frame(&log, (t.max(0.0) * 1e9) as u64, options.size, &mut buffer)?;
        write_png(out, options.size, &buffer)?;
        return Ok(Rendered { file: out.to_path_buf(), frames: 1, source: log.source });
    }
    let first = log.poses.first().map_or(0, |p| p.time_ns);
    let last = log.poses.last().map_or(0, |p| p.time_ns);
    let step = (1e9 / options.fps) as u64;
    let times: Vec<u64> = (0..).map(|k| first + k * step).take_while(|t| *t <= last).collect();
    let mut encode = || -> Result<(), String> {
        let mut encoder = match kind.as_str() {
            "gif" => Encoder::gif(out, options.size, options.fps)?,
            _ => Encoder::mp4(out, options.size, options.fps)?,
        };
        for &t in &times {
            draw_frame(&log, t, options.size, &mut buffer)?;
            encoder.frame(&buffer)?;
        }
        encoder.finish()
    };
    // A failed render leaves no half-written animation behind.
    encode().inspect_err(|_| {
        let _ = std::fs::remove_file(out);
    })?;
    Ok(Rendered { file: out.to_path_buf(), frames: times.len(), source: log.source })
}

fn write_png(out: &Path, size: (u32, u32), buffer: &[u8]) -> Result<(), String> {
    let image = image::RgbImage::from_raw(size.0, size.1, buffer.to_vec()).ok_or("a frame of the wrong size")?;
    image.save(out).map_err(|e| format!("{}: {e}", out.display()))
}

/// The animation's encoder: GIF (the `gif` crate), or MP4 through an `ffmpeg` child.
enum Encoder {
    Gif(gif::Encoder<std::io::BufWriter<std::fs::File>>, (u32, u32), u16),
    Mp4(std::process::Child, PathBuf),
}

impl Encoder {
    fn gif(out: &Path, size: (u32, u32), fps: f64) -> Result<Self, String> {
        let file = std::fs::File::create(out).map_err(|e| format!("{}: {e}", out.display()))?;
        let mut e = gif::Encoder::new(std::io::BufWriter::new(file), size.0 as u16, size.1 as u16, &[])
            .map_err(|e| format!("{}: {e}", out.display()))?;
        e.set_repeat(gif::Repeat::Infinite).map_err(|e| format!("{}: {e}", out.display()))?;
        Ok(Self::Gif(e, size, (100.0 / fps).round().max(1.0) as u16))
    }

    fn mp4(out: &Path, size: (u32, u32), fps: f64) -> Result<Self, String> {
        let child = std::process::Command::new("ffmpeg")
            .args(["-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s"])
            .arg(format!("{}x{}", size.0, size.1))
            .arg("-r")
            .arg(format!("{fps}"))
            .args(["-i", "-", "-pix_fmt", "yuv420p", "-vcodec", "libx264"])
            .arg(out)
            .stdin(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| format!("{}: MP4 needs ffmpeg on the PATH ({e}); write a .gif instead", out.display()))?;
        Ok(Self::Mp4(child, out.to_path_buf()))
    }

    fn frame(&mut self, rgb: &[u8]) -> Result<(), String> {
        match self {
            Self::Gif(e, size, delay) => {
                let mut frame = gif::Frame::from_rgb_speed(size.0 as u16, size.1 as u16, rgb, 10);
                frame.delay = *delay;
                e.write_frame(&frame).map_err(|e| e.to_string())
            }
            Self::Mp4(child, out) => child
                .stdin
                .as_mut()
                .expect("ffmpeg's stdin is piped")
                .write_all(rgb)
                .map_err(|e| format!("{}: ffmpeg: {e}", out.display())),
        }
    }

    fn finish(self) -> Result<(), String> {
        match self {
            Self::Gif(e, _, _) => e.into_inner().map_err(|e| e.to_string())?.flush().map_err(|e| e.to_string()),
            Self::Mp4(mut child, out) => {
                drop(child.stdin.take());
                let status = child.wait().map_err(|e| e.to_string())?;
                if status.success() {
                    Ok(())
                } else {
                    Err(format!("{}: ffmpeg failed ({status})", out.display()))
                }
            }
        }
    }
}
