//! `stack bench [--cycles N] [--json FILE] [--out DIR]`: the latency-jitter bench of the stack
//! (docs/design.md §9, §10).
//!
//! In one invocation, in alternating rounds on the rt-loop's pinned core:
//! 1. a bare SCHED_FIFO absolute-deadline `clock_nanosleep` loop (the cyclictest equivalent),
//!    in a thread of this process pinned and prioritised as the rt-loop is;
//! 2. the stack in real time with the rt-loop on its own clock (wake-up latency against its
//!    deadline, compute time per cycle);
//! 3. the stack in real time with the rt-loop woken by the HAL (HAL-to-rt-loop one-way latency,
//!    sensor-to-command latency).
//!
//! The rounds are merged in HdrHistograms and reported as p50, p99, p99.9 and max, with the
//! rt-loop/baseline ratio of the p99 wake-up latency. Where `cyclictest` is installed, it also
//! runs it for the same number of cycles and prints its figures alongside.

use std::path::{Path, PathBuf};
use std::process::Command;

use hdrhistogram::Histogram;
use plotters::prelude::*;
use robot_model::scenario::CONTROL_PERIOD_NS;
use robot_model::RobotConfig;
use rt_support::fs::OwnedDir;
use rt_support::{clock, rt_setup, LatencyHistogram};
use serde_json::{json, Value};

use crate::supervisor::{self, RunOptions};

/// Options of the bench.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Cycles of each measurement in all (split over the rounds).
    pub cycles: u32,
    /// Rounds of alternation.
    pub rounds: u32,
    /// Where to write the JSON report.
    pub json: Option<PathBuf>,
    /// Where to write the histogram figure.
    pub out: Option<PathBuf>,
    /// Directory of the child binaries; `None`: beside `stack`.
    pub bin_dir: Option<PathBuf>,
}

fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid HdrHistogram bounds")
}

fn percentiles(h: &Histogram<u64>) -> Value {
    let us = |ns: u64| (ns as f64 / 10.0).round() / 100.0;
    json!({
        "p50": us(h.value_at_quantile(0.5)),
        "p99": us(h.value_at_quantile(0.99)),
        "p999": us(h.value_at_quantile(0.999)),
        "max": us(h.max()),
        "count": h.len(),
    })
}

/// Adds the histogram bins an rt-loop summary reports (`histograms_ns.<name>`).
fn merge_bins(h: &mut Histogram<u64>, summary: &Value, name: &str) {
    let entry = &summary["processes"]["rt_loop"]["histograms_ns"][name];
    let max = entry["max"].as_u64().unwrap_or(0);
    for bin in entry["bins"].as_array().into_iter().flatten() {
        let (lo, width, count) =
            (bin[0].as_u64().unwrap_or(0), bin[1].as_u64().unwrap_or(0), bin[2].as_u64().unwrap_or(0));
        // The overflow bin (width 0) holds values up to the exact maximum: record them there.
        let value = if width == 0 { max } else { (lo + width / 2).min(max.max(1)) };
        let _ = h.record_n(value.max(1), count);
    }
}

fn baseline_round(cycles: u32, config: &RobotConfig) -> LatencyHistogram {
    let core = config.rt.core;
    let priority = config.rt.priority;
    std::thread::spawn(move || {
        let report = rt_setup::apply(&rt_setup::RtSettings {
            core: Some(core),
            fifo_priority: Some(priority),
            ..Default::default()
        });
        report.warn("stack bench (baseline)");
        let mut h = LatencyHistogram::new();
        let mut deadline = clock::monotonic_ns() + CONTROL_PERIOD_NS;
        for _ in 0..cycles {
            clock::sleep_until_ns(deadline);
            h.record(clock::monotonic_ns().saturating_sub(deadline));
            deadline += CONTROL_PERIOD_NS;
        }
        h
    })
    .join()
    .expect("the baseline thread does not panic")
}

fn stack_round(
    dir: &Path,
    cycles: u32,
    clock_name: &str,
    round: u32,
    bin_dir: &Option<PathBuf>,
) -> Result<Value, String> {
    let scenario = dir.join(format!("bench_{clock_name}_{round}.toml"));
    let duration = f64::from(cycles) * 0.005;
    std::fs::write(
        &scenario,
        format!("name = \"bench-{clock_name}\"\nduration = {duration}\nmode = \"realtime\"\nstabilizer = \"none\"\n[rt]\nclock = \"{clock_name}\"\n"),
    )
    .map_err(|e| e.to_string())?;
    let options = RunOptions {
        scenario,
        summary: None,
        domain: Some(format!("bench_{}", std::process::id())),
        bin_dir: bin_dir.clone(),
        log: None,
        live: None,
        share_cores: false,
    };
    let outcome = supervisor::run(&options).map_err(|e| e.to_string())?;
    if !outcome.clean {
        return Err(format!("the {clock_name}-clock round did not run cleanly: {}", outcome.faults_text()));
    }
    Ok(outcome.summary)
}

/// Runs cyclictest when installed, for `cycles` loops on `core` at `priority`.
fn cyclictest(cycles: u32, core: usize, priority: i32) -> Option<Value> {
    let out = Command::new("cyclictest")
        .args([
            "-q",
            "-m",
            "-p",
            &priority.to_string(),
            "-a",
            &core.to_string(),
            "-i",
            "5000",
            "-l",
            &cycles.to_string(),
            "-h",
            "20000",
        ])
        .output()
        .ok()?;
    if !out.status.success() {
        return Some(json!({"error": String::from_utf8_lossy(&out.stderr).trim().to_string()}));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split(':').nth(1))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
    };
    // Histogram lines: "<us> <count>" per microsecond bucket.
    let mut h = new_histogram();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let mut it = line.split_whitespace();
        if let (Some(us), Some(count)) =
            (it.next().and_then(|v| v.parse::<u64>().ok()), it.next().and_then(|v| v.parse::<u64>().ok()))
        {
            if count > 0 {
                let _ = h.record_n((us * 1000).max(1), count);
            }
        }
    }
    Some(json!({
        "min_us": field("# Min Latencies"),
        "avg_us": field("# Avg Latencies"),
        "max_us": field("# Max Latencies"),
        "overflows_over_20ms": field("# Histogram Overflows"),
        "histogram_us_excluding_overflows": percentiles(&h),
    }))
}

/// Runs the bench; returns the report (docs/design.md §9 keys).
pub fn run(options: &BenchOptions) -> Result<Value, String> {
    let config = RobotConfig::hrp4c_defaults().map_err(|e| e.to_string())?;
    let rounds = options.rounds.max(1);
    let per_round = (options.cycles / rounds).max(10);
    // The directory of round scenarios, removed on every way out (a round that fails or is
    // interrupted returns early).
    let owned = OwnedDir::create(std::env::temp_dir().join(format!("hrp4-bench-{}", std::process::id())))
        .map_err(|e| e.to_string())?;
    let dir = owned.path();
    let progress = indicatif::ProgressBar::new(u64::from(rounds) * 3);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    progress.set_prefix("stack bench");
    let (mut baseline, mut wake, mut compute, mut hal_to_rt, mut s2c) =
        (new_histogram(), new_histogram(), new_histogram(), new_histogram(), new_histogram());
    use shm_types::STAGE_NAMES as STAGES;
    let mut stages: Vec<Histogram<u64>> = STAGES.iter().map(|_| new_histogram()).collect();
    let mut misses = json!({"own": 0, "hal": 0});
    for round in 0..rounds {
        progress.set_message(format!("round {}: bare clock_nanosleep loop", round + 1));
        let b = baseline_round(per_round, &config);
        for (lo, width, count) in b.nonempty_bins() {
            let value = if width == 0 { b.max() } else { lo + width / 2 };
            let _ = baseline.record_n(value.max(1), count);
        }
        progress.inc(1);
        progress.set_message(format!("round {}: rt-loop, own clock", round + 1));
        let own = stack_round(dir, per_round, "own", round, &options.bin_dir)?;
        merge_bins(&mut wake, &own, "wake_latency");
        merge_bins(&mut compute, &own, "compute");
        for (h, name) in stages.iter_mut().zip(STAGES) {
            merge_bins(h, &own, &format!("stage_{name}"));
        }
        misses["own"] = json!(misses["own"].as_u64().unwrap_or(0) + own["deadline_misses"].as_u64().unwrap_or(0));
        progress.inc(1);
        progress.set_message(format!("round {}: rt-loop, HAL clock", round + 1));
        let hal = stack_round(dir, per_round, "hal", round, &options.bin_dir)?;
        merge_bins(&mut hal_to_rt, &hal, "hal_to_rt");
        merge_bins(&mut s2c, &hal, "sensor_to_command");
        merge_bins(&mut compute, &hal, "compute");
        for (h, name) in stages.iter_mut().zip(STAGES) {
            merge_bins(h, &hal, &format!("stage_{name}"));
        }
        misses["hal"] = json!(misses["hal"].as_u64().unwrap_or(0) + hal["deadline_misses"].as_u64().unwrap_or(0));
        progress.inc(1);
    }
    progress.finish_and_clear();
    let ratio = wake.value_at_quantile(0.99) as f64 / baseline.value_at_quantile(0.99).max(1) as f64;
    let mut report = json!({
        "cycles": per_round * rounds,
        "rounds": rounds,
        "core": config.rt.core,
        "priority": config.rt.priority,
        "baseline": {"wake_latency_us": percentiles(&baseline)},
        "rt_loop": {
            "wake_latency_us": percentiles(&wake),
            "compute_us": percentiles(&compute),
            "stage_compute_us": STAGES.iter().zip(&stages).map(|(n, h)| (n.to_string(), percentiles(h))).collect::<serde_json::Map<_, _>>(),
            "hal_to_rt_us": percentiles(&hal_to_rt),
            "sensor_to_command_us": percentiles(&s2c),
            "deadline_misses": misses,
        },
        "ratio_p99": (ratio * 1000.0).round() / 1000.0,
    });
    if let Some(c) = cyclictest(per_round * rounds, config.rt.core, config.rt.priority) {
        report["cyclictest"] = c;
    }
    if let Some(out) = &options.out {
        std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
        crate::plot::latency_histogram(
            out,
            &[("bare clock_nanosleep", &baseline), ("rt-loop wake-up", &wake), ("HAL to rt-loop", &hal_to_rt)],
        )?;
    }
    if let Some(path) = &options.json {
        let bytes = serde_json::to_vec_pretty(&report).expect("a JSON value serialises");
        rt_support::fs::write_atomically(path, &bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(report)
}

/// Colours of the latency histogram series.
pub const SERIES_COLORS: [RGBColor; 3] = [RGBColor(90, 90, 90), RGBColor(214, 39, 40), RGBColor(31, 119, 180)];
