//! `stack plot FILE.mcap --out DIR`: the figures a walking-control engineer looks at, as PNG and
//! SVG, from a log of `stack run --log`.
//!
//! * `zmp_dcm_sagittal`, `zmp_dcm_lateral`: desired (the stabilizer's, or the reference without
//!   one) and measured ZMP, reference and measured DCM, against time, with the support limits
//!   along the axis (as Figure 1 of the stair-climbing talk);
//! * `top_view`: the soles in contact, the footholds the previews planned (dashed), the ZMP and CoM
//!   paths, seen from above;
//! * `foot_forces`: vertical force of each foot;
//! * `com_height`: estimated (and, in simulation, true) CoM height;
//! * `compute_histogram`: per-stage compute time of the rt-loop cycle;
//! * `deadline_misses`: deadline misses against time.
//!
//! Text in PNG files is drawn with a TrueType font found on the system (DejaVu Sans, Liberation
//! Sans, or the file named by `HRP4_PLOT_FONT`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use robot_model::RobotConfig;
use serde_json::Value;

use crate::log_schema::{GROUND_TRUTH_TOPIC, TELEMETRY_TOPIC};

const FONT_CANDIDATES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers a system font for the PNG and SVG backends.
pub(crate) fn register_font() -> Result<(), String> {
    let path = std::env::var("HRP4_PLOT_FONT")
        .ok()
        .map(PathBuf::from)
        .or_else(|| FONT_CANDIDATES.iter().map(PathBuf::from).find(|p| p.exists()))
        .ok_or_else(|| {
            format!(
                "no TrueType font found (looked for {}); install fonts-dejavu-core or set HRP4_PLOT_FONT",
                FONT_CANDIDATES.join(", ")
            )
        })?;
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| format!("{}: not a usable TrueType font", path.display()))
}

/// One line of a chart.
pub(crate) struct Series {
    name: String,
    color: RGBColor,
    points: Vec<(f64, f64)>,
    dashed: bool,
}

pub(crate) fn series(name: &str, color: RGBColor, points: Vec<(f64, f64)>, dashed: bool) -> Series {
    Series { name: name.to_string(), color, points, dashed }
}

fn bounds(series: &[Series]) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |a: f64, b: f64| {
        let m = ((b - a) * 0.05).max(1e-6);
        (a - m, b + m)
    };
    (pad(x0, x1), pad(y0, y1))
}

fn draw_lines<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    lines: &[Series],
    equal_axes: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("{title}: {e}");
    root.fill(&WHITE).map_err(err)?;
    let ((mut x0, mut x1), (mut y0, mut y1)) = bounds(lines);
    if equal_axes {
        let (w, h) = root.dim_in_pixel();
        let (dx, dy) = (x1 - x0, y1 - y0);
        let scale = (dx / f64::from(w)).max(dy / f64::from(h));
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        x0 = cx - scale * f64::from(w) / 2.0;
        x1 = cx + scale * f64::from(w) / 2.0;
        y0 = cy - scale * f64::from(h) / 2.0;
        y1 = cy + scale * f64::from(h) / 2.0;
    }
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart.configure_mesh().x_desc(x_label).y_desc(y_label).label_style(("sans-serif", 14)).draw().map_err(err)?;
    let labelled = legend_entries(lines);
    for (k, s) in lines.iter().enumerate() {
        let style = ShapeStyle::from(&s.color).stroke_width(2);
        let annotation = if s.dashed {
            chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, style)).map_err(err)?
        } else {
            chart.draw_series(LineSeries::new(s.points.iter().copied(), style)).map_err(err)?
        };
        // One legend entry per kind, drawn as the series is (a dashed one dashed).
        if labelled.contains(&k) {
            let dashed = s.dashed;
            annotation.label(s.name.clone()).legend(move |(x, y)| {
                let solid = if dashed { vec![(0, 0), (8, 0)] } else { vec![(0, 0), (20, 0)] };
                let rest = if dashed { vec![(12, 0), (20, 0)] } else { vec![] };
                EmptyElement::at((x, y)) + PathElement::new(solid, style) + PathElement::new(rest, style)
            });
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// The run's part of a figure's title: `, SCENARIO (generator GEN, stabilizer STAB)` from the
/// log's metadata, and `, fell at T s` where it fell.
fn run_caption(run: Option<&BTreeMap<String, String>>, fall: Option<f64>) -> String {
    let mut caption = String::new();
    if let Some(run) = run {
        let get = |k: &str| run.get(k).map_or("?", String::as_str);
        caption += &format!(" - {} ({}, stabilizer {})", get("scenario"), get("generator"), get("stabilizer"));
    }
    if let Some(t) = fall {
        caption += &format!(", fell at {t:.2} s");
    }
    caption
}

/// The series that get a legend entry: the first of each name (the top view draws one outline
/// per footstep, named by its foot).
pub(crate) fn legend_entries(lines: &[Series]) -> Vec<usize> {
    let mut seen = std::collections::BTreeSet::new();
    (0..lines.len()).filter(|&k| seen.insert(lines[k].name.as_str())).collect()
}

/// The ZMP/DCM figure's series: each quantity one hue, desired light and dashed, measured dark
/// and solid; the support bounds grey and dotted-dashed.
fn zmp_dcm_series(
    zmp_desired: Vec<(f64, f64)>,
    zmp: Vec<(f64, f64)>,
    dcm_desired: Vec<(f64, f64)>,
    dcm: Vec<(f64, f64)>,
    lo: Vec<(f64, f64)>,
    hi: Vec<(f64, f64)>,
) -> Vec<Series> {
    let (blue, red, grey) = (RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(90, 90, 90));
    vec![
        series("ZMP desired (dashed)", lighter(blue), zmp_desired, true),
        series("ZMP measured", blue, zmp, false),
        series("DCM desired (dashed)", lighter(red), dcm_desired, true),
        series("DCM measured", red, dcm, false),
        series("support bounds", grey, lo, true),
        series("support bounds", grey, hi, true),
    ]
}

/// A lighter shade of `c` (the desired series beside their measured ones).
fn lighter(c: RGBColor) -> RGBColor {
    let mix = |v: u8| (f64::from(v) + 0.55 * (255.0 - f64::from(v))).round() as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

/// Writes `stem.png` and `stem.svg` of a line chart; returns the two paths.
pub(crate) fn line_chart(
    dir: &Path,
    stem: &str,
    title: &str,
    x_label: &str,
    y_label: &str,
    lines: &[Series],
    equal_axes: bool,
) -> Result<Vec<PathBuf>, String> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    draw_lines(BitMapBackend::new(&png, (1100, 600)).into_drawing_area(), title, x_label, y_label, lines, equal_axes)?;
    draw_lines(SVGBackend::new(&svg, (1100, 600)).into_drawing_area(), title, x_label, y_label, lines, equal_axes)?;
    Ok(vec![png, svg])
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn vec_at(v: &Value, k: usize) -> f64 {
    num(&v[k])
}

/// The sole rectangles of `config`, as corner offsets in each sole frame, `[LEFT, RIGHT]`.
fn sole_corners(config: &RobotConfig) -> [[(f64, f64); 4]; 2] {
    let x = config.feet.sole_x;
    let corners = |y: [f64; 2]| [(x[0], y[0]), (x[1], y[0]), (x[1], y[1]), (x[0], y[1])];
    [corners(config.feet.left_sole_y), corners(config.feet.right_sole_y)]
}

/// World corners of the soles in contact in a telemetry sample.
fn support_corners(t: &Value, corners: &[[(f64, f64); 4]; 2]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for (f, foot) in corners.iter().enumerate() {
        if t["foot_contact"][f].as_u64() != Some(1) {
            continue;
        }
        let p = &t["sole_position"][f];
        let yaw = num(&t["sole_yaw"][f]);
        let (c, s) = (yaw.cos(), yaw.sin());
        for &(x, y) in foot {
            out.push((vec_at(p, 0) + c * x - s * y, vec_at(p, 1) + s * x + c * y));
        }
    }
    out
}

/// Renders every figure of a log into `out`; returns the files written.
pub fn plot(mcap: &Path, out: &Path, config: &RobotConfig) -> Result<Vec<PathBuf>, String> {
    register_font()?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let messages: BTreeMap<String, Vec<Value>> = crate::logger::read_json_messages(mcap)?;
    let telemetry = messages
        .get(TELEMETRY_TOPIC)
        .filter(|t| !t.is_empty())
        .ok_or_else(|| format!("{}: no telemetry in the log", mcap.display()))?;
    let corners = sole_corners(config);
    let time = |t: &Value| num(&t["time_s"]);
    let mut files = Vec::new();
    // Every title names the run, and its fall where the simulation saw one.
    let fall = messages.get(GROUND_TRUTH_TOPIC).and_then(|g| g.iter().find(|m| m["fell"] == true)).map(time);
    let run = run_caption(crate::logger::read_run_metadata(mcap).as_ref(), fall);

    for (axis, k, stem) in [("x (sagittal)", 0usize, "zmp_dcm_sagittal"), ("y (lateral)", 1, "zmp_dcm_lateral")] {
        let pick = |key: &str| telemetry.iter().map(|t| (time(t), vec_at(&t[key], k))).collect::<Vec<_>>();
        let (mut lo, mut hi) = (Vec::new(), Vec::new());
        for t in telemetry {
            let c = support_corners(t, &corners);
            if c.is_empty() {
                continue;
            }
            let vals = c.iter().map(|&(x, y)| if k == 0 { x } else { y });
            let (min, max) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
            lo.push((time(t), min));
            hi.push((time(t), max));
        }
        let lines = zmp_dcm_series(pick("zmp_desired"), pick("zmp"), pick("dcm_ref"), pick("dcm"), lo, hi);
        files.extend(line_chart(
            out,
            stem,
            &format!("ZMP and DCM, {axis}{run}"),
            "time [s]",
            &format!("{} [m]", &axis[..1]),
            &lines,
            false,
        )?);
    }

    // Top view: the sole outlines of each distinct stance, the ZMP and CoM paths.
    let mut outlines: Vec<Series> = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for t in telemetry {
        for f in 0..2 {
            if t["foot_contact"][f].as_u64() != Some(1) {
                continue;
            }
            let p = &t["sole_position"][f];
            let key = (f, (vec_at(p, 0) * 50.0).round() as i64, (vec_at(p, 1) * 50.0).round() as i64);
            if !seen.insert(key) {
                continue;
            }
            let yaw = num(&t["sole_yaw"][f]);
            let (c, s) = (yaw.cos(), yaw.sin());
            let mut pts: Vec<(f64, f64)> =
                corners[f].iter().map(|&(x, y)| (vec_at(p, 0) + c * x - s * y, vec_at(p, 1) + s * x + c * y)).collect();
            pts.push(pts[0]);
            let name = if f == 0 { "left sole" } else { "right sole" };
            outlines.push(series(
                name,
                if f == 0 { RGBColor(44, 160, 44) } else { RGBColor(148, 103, 189) },
                pts,
                false,
            ));
        }
    }
    // The footholds the previews planned, each distinct one once (dashed; a walk on command
    // re-plans them): sole rectangles centred on the planned sole centre.
    let (sx, sy) = (config.feet.sole_x, config.feet.left_sole_y);
    let half_width = 0.5 * (sy[1] - sy[0]);
    let mut planned = std::collections::BTreeSet::new();
    for t in telemetry {
        for k in 0..shm_types::PLANNED_FOOTHOLDS {
            if t["planned_foothold_steps"][k].as_u64().unwrap_or(0) == 0 {
                continue;
            }
            let f = &t["planned_footholds"][k];
            let (x, y, yaw) = (vec_at(f, 0), vec_at(f, 1), vec_at(f, 3));
            if !planned.insert(((x * 200.0).round() as i64, (y * 200.0).round() as i64, (yaw * 100.0).round() as i64)) {
                continue;
            }
            let (c, s) = (yaw.cos(), yaw.sin());
            let rect = [(sx[0], -half_width), (sx[1], -half_width), (sx[1], half_width), (sx[0], half_width)];
            let mut pts: Vec<(f64, f64)> = rect.iter().map(|&(a, b)| (x + c * a - s * b, y + s * a + c * b)).collect();
            pts.push(pts[0]);
            outlines.push(series("planned foothold", RGBColor(127, 127, 127), pts, true));
        }
    }
    let xy = |key: &str| telemetry.iter().map(|t| (vec_at(&t[key], 0), vec_at(&t[key], 1))).collect::<Vec<_>>();
    outlines.push(series("ZMP", RGBColor(31, 119, 180), xy("zmp"), false));
    outlines.push(series("CoM", RGBColor(255, 127, 14), xy("com"), false));
    files.extend(line_chart(
        out,
        "top_view",
        &format!("Top view: soles, planned footholds, ZMP and CoM{run}"),
        "x [m]",
        "y [m]",
        &outlines,
        true,
    )?);

    let forces = vec![
        series(
            "left",
            RGBColor(44, 160, 44),
            telemetry.iter().map(|t| (time(t), vec_at(&t["foot_force_z"], 0))).collect(),
            false,
        ),
        series(
            "right",
            RGBColor(148, 103, 189),
            telemetry.iter().map(|t| (time(t), vec_at(&t["foot_force_z"], 1))).collect(),
            false,
        ),
    ];
    files.extend(line_chart(
        out,
        "foot_forces",
        &format!("Foot normal forces{run}"),
        "time [s]",
        "f_z [N]",
        &forces,
        false,
    )?);

    let mut height = vec![series(
        "estimated",
        RGBColor(255, 127, 14),
        telemetry.iter().map(|t| (time(t), vec_at(&t["com"], 2))).collect(),
        false,
    )];
    if let Some(truth) = messages.get(GROUND_TRUTH_TOPIC).filter(|g| !g.is_empty()) {
        height.push(series(
            "simulation (ground truth)",
            RGBColor(90, 90, 90),
            truth.iter().map(|g| (time(g), vec_at(&g["com"], 2))).collect(),
            true,
        ));
    }
    files.extend(line_chart(out, "com_height", &format!("CoM height{run}"), "time [s]", "z [m]", &height, false)?);

    // Per-stage compute time histograms, as counts per microsecond bin.
    let stages = [
        ("read", "read_ns", RGBColor(31, 119, 180)),
        ("observer", "observer_ns", RGBColor(255, 127, 14)),
        ("reference", "reference_ns", RGBColor(44, 160, 44)),
        ("control", "control_ns", RGBColor(214, 39, 40)),
        ("publish", "publish_ns", RGBColor(148, 103, 189)),
    ];
    let mut hist = Vec::new();
    for (name, key, color) in stages {
        hist.push(series(name, color, histogram(telemetry.iter().map(|t| num(&t["stages"][key]) * 1e-3)), false));
    }
    hist.push(series(
        "whole cycle",
        RGBColor(0, 0, 0),
        histogram(telemetry.iter().map(|t| num(&t["compute_us"]))),
        false,
    ));
    files.extend(line_chart(
        out,
        "compute_histogram",
        "rt-loop compute time per stage",
        "time [us]",
        "cycles per 1 us bin",
        &hist,
        false,
    )?);

    let misses = vec![series(
        "deadline misses (cumulative)",
        RGBColor(214, 39, 40),
        telemetry.iter().map(|t| (time(t), num(&t["deadline_misses"]))).collect(),
        false,
    )];
    files.extend(line_chart(out, "deadline_misses", "Deadline misses", "time [s]", "count", &misses, false)?);
    Ok(files)
}

/// Counts per 1 us bin, up to the 99.9th percentile (the long tail would flatten the picture).
fn histogram(values: impl Iterator<Item = f64>) -> Vec<(f64, f64)> {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite() && *x >= 0.0).collect();
    if v.is_empty() {
        return Vec::new();
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let cap = v[((v.len() - 1) as f64 * 0.999) as usize].ceil().max(1.0) as usize;
    let mut counts = vec![0u64; cap + 1];
    for x in v {
        counts[(x as usize).min(cap)] += 1;
    }
    counts.iter().enumerate().map(|(i, &c)| (i as f64 + 0.5, c as f64)).collect()
}

/// Writes `latency_histogram.png` and `.svg`: counts per 1 us bin of each latency histogram, up
/// to the largest 99th percentile, at most 2 ms (the tails and maxima are in the bench's JSON
/// report).
pub fn latency_histogram(
    out: &Path,
    histograms: &[(&str, &hdrhistogram::Histogram<u64>)],
) -> Result<Vec<PathBuf>, String> {
    register_font()?;
    let cap_ns =
        histograms.iter().map(|(_, h)| h.value_at_quantile(0.99)).max().unwrap_or(1000).clamp(200_000, 2_000_000);
    let mut lines = Vec::new();
    for (k, (name, h)) in histograms.iter().enumerate() {
        let mut points = Vec::new();
        for v in h.iter_linear(1000) {
            let us = v.value_iterated_to() as f64 / 1000.0;
            if v.value_iterated_to() > cap_ns {
                break;
            }
            points.push((us, v.count_since_last_iteration() as f64));
        }
        lines.push(series(name, crate::bench::SERIES_COLORS[k % crate::bench::SERIES_COLORS.len()], points, false));
    }
    let title = format!("Latency histograms (stack bench), up to {} us", cap_ns / 1000);
    line_chart(out, "latency_histogram", &title, "latency [us]", "samples per 1 us bin", &lines, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn desired_and_measured_series_differ_in_colour_and_style_and_the_support_bounds_are_one_entry() {
        let v = || vec![(0.0, 0.0), (1.0, 1.0)];
        let lines = zmp_dcm_series(v(), v(), v(), v(), v(), v());
        let entries: Vec<(&str, RGBColor, bool)> = legend_entries(&lines)
            .into_iter()
            .map(|k| (lines[k].name.as_str(), lines[k].color, lines[k].dashed))
            .collect();
        assert_eq!(entries.len(), 5, "{entries:?}");
        for (desired, measured) in [(0, 1), (2, 3)] {
            let (d, m) = (entries[desired], entries[measured]);
            assert!(d.0.contains("desired") && m.0.contains("measured"), "{d:?} {m:?}");
            assert_ne!(d.1, m.1, "{} and {} share a colour", d.0, m.0);
            assert!(d.2 && !m.2, "desired dashed, measured solid");
        }
        assert_eq!(entries[4].0, "support bounds");
    }

    #[test]
    fn titles_name_the_run_and_its_fall() {
        let run = BTreeMap::from([
            ("scenario".to_string(), "walk-forward-lmpc".to_string()),
            ("generator".to_string(), "lmpc".to_string()),
            ("stabilizer".to_string(), "dcm".to_string()),
        ]);
        assert_eq!(run_caption(Some(&run), Some(7.066)), " - walk-forward-lmpc (lmpc, stabilizer dcm), fell at 7.07 s");
        assert_eq!(run_caption(None, None), "");
    }

    #[test]
    fn outlines_of_many_footsteps_make_one_legend_entry_per_foot() {
        let mut lines = Vec::new();
        for k in 0..10 {
            let name = if k % 2 == 0 { "left sole" } else { "right sole" };
            lines.push(series(name, RGBColor(0, 0, 0), vec![(k as f64, 0.0)], false));
        }
        lines.push(series("ZMP", RGBColor(1, 1, 1), vec![], false));
        let names: Vec<&str> = legend_entries(&lines).into_iter().map(|k| lines[k].name.as_str()).collect();
        assert_eq!(names, ["left sole", "right sole", "ZMP"]);
    }
}
