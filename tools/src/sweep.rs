//! `stack sweep`: a scenario run over the product of a grid's axes, every run a full stack run in
//! its own iceoryx2 domain, the results gathered into one table and one figure
//! (docs/robustness.md).
//!
//! A grid file (TOML) has axes: a scenario key (dotted, `sensors.latency_cycles`) and the values
//! it takes. `[axes]` are crossed with every `[[block]]`; a block's other keys are its own axes,
//! and the runs are the union of the blocks' products (no block: the product of `[axes]`). The
//! axis `scenario` swaps the base scenario itself. Paths in values (`scenario`, `plan`, `robot`)
//! are relative to the grid file; the base's own relative paths stay valid (made absolute in the
//! copies). Every run's scenario is written and validated before the first one starts, so a bad
//! grid is refused with the grid file, the axis and the scenario's own error.
//!
//! Output directory: `sweep.json` (the manifest), `runs/ID.toml` (each run's scenario),
//! `runs/ID.json` (its summary), `runs/ID.log` (its output), and the reports `results.json`,
//! `results.csv`, `results.md` and `success.svg`. `--emit-jobs FILE` writes the runs' commands
//! instead of running them (one line each, for GNU parallel or a job array);
//! `stack sweep merge DIR...` builds the reports from directories whose runs were made elsewhere.

use std::collections::BTreeMap;
use std::fmt::{self, Write as _};
use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde_json::{json, Value};

use robot_model::ConfigError;
use rt_support::signals;

/// Why a sweep could not run.
#[derive(Debug)]
pub enum SweepError {
    /// The grid or a run's scenario is bad.
    Config(ConfigError),
    /// A file could not be read or written.
    Io(String),
    /// SIGINT or SIGTERM stopped the sweep: no run was started after it, the runs in progress
    /// were stopped (their summaries say so), and the report covers the runs made.
    Interrupted(String),
}

impl fmt::Display for SweepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => write!(f, "{e}"),
            Self::Io(e) => write!(f, "{e}"),
            Self::Interrupted(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for SweepError {}

impl From<ConfigError> for SweepError {
    fn from(e: ConfigError) -> Self {
        Self::Config(e)
    }
}

fn io(path: &Path, e: impl fmt::Display) -> SweepError {
    SweepError::Io(format!("{}: {e}", path.display()))
}

/// One axis: a dotted scenario key and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Dotted key (`model_error.mass_scale`) or `scenario`.
    pub key: String,
    /// Values, in order.
    pub values: Vec<toml::Value>,
}

/// One block of runs: the product of its axes.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// Name, reported with each run.
    pub name: String,
    /// Its axes, after the grid's `[axes]`.
    pub axes: Vec<Axis>,
}

/// A grid file.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// `description`, for the reports.
    pub description: String,
    /// The blocks (one, named `all`, when the file has none).
    pub blocks: Vec<Block>,
    /// The file.
    pub source: PathBuf,
}

/// Keys whose values are paths, relative to the file that names them.
const PATH_KEYS: [&str; 3] = ["scenario", "plan", "robot"];

fn axes_of(table: &toml::Table, file: &str, prefix: &str, skip: &[&str]) -> Result<Vec<Axis>, ConfigError> {
    let mut axes = Vec::new();
    for (key, value) in table {
        if skip.contains(&key.as_str()) {
            continue;
        }
        let at = format!("{prefix}{key}");
        let values = match value {
            toml::Value::Array(v) if !v.is_empty() => v.clone(),
            _ => return Err(ConfigError::new(file, at, "an axis is a non-empty array of the values the key takes")),
        };
        if key.split('.').any(str::is_empty) {
            return Err(ConfigError::new(file, at, "an axis is a dotted scenario key (`sensors.latency_cycles`)"));
        }
        axes.push(Axis { key: key.clone(), values });
    }
    Ok(axes)
}

impl Grid {
    /// Reads a grid file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| ConfigError::new(&file, "", format!("cannot read: {e}")))?;
        let table: toml::Table = toml::from_str(&text).map_err(|e| ConfigError::from_toml(&file, &text, &e))?;
        let mut description = String::new();
        let mut common = Vec::new();
        let mut blocks = Vec::new();
        for (key, value) in &table {
            match (key.as_str(), value) {
                ("description", toml::Value::String(s)) => description = s.clone(),
                ("axes", toml::Value::Table(t)) => common = axes_of(t, &file, "axes.", &[])?,
                ("block", toml::Value::Array(list)) => {
                    for (i, b) in list.iter().enumerate() {
                        let toml::Value::Table(t) = b else {
                            return Err(ConfigError::new(&file, format!("block[{i}]"), "a block is a table"));
                        };
                        let name = match t.get("name") {
                            Some(toml::Value::String(s)) if !s.is_empty() => s.clone(),
                            _ => {
                                return Err(ConfigError::new(&file, format!("block[{i}].name"), "a block needs a name"))
                            }
                        };
                        blocks.push(Block { name, axes: axes_of(t, &file, &format!("block[{i}]."), &["name"])? });
                    }
                }
                ("description" | "axes" | "block", _) => {
                    return Err(ConfigError::new(
                        &file,
                        key,
                        "description is a string, axes a table, block an array of tables",
                    ))
                }
                _ => {
                    return Err(ConfigError::new(
                        &file,
                        key,
                        "unknown key; a grid has description, [axes] and [[block]]",
                    ))
                }
            }
        }
        if blocks.is_empty() {
            blocks.push(Block { name: "all".into(), axes: Vec::new() });
        }
        for b in &mut blocks {
            let own = std::mem::take(&mut b.axes);
            let mut axes: Vec<Axis> = common.iter().filter(|a| !own.iter().any(|o| o.key == a.key)).cloned().collect();
            axes.extend(own);
            b.axes = axes;
        }
        Ok(Self { description, blocks, source: path.to_path_buf() })
    }
}

/// One run of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Identifier, `0001` on.
    pub id: String,
    /// Its block.
    pub block: String,
    /// The axis values of this run, in axis order (paths as written in the grid).
    pub values: Vec<(String, toml::Value)>,
    /// How the reports name each value ([`short_labels`]), in axis order.
    pub labels: Vec<String>,
}

impl RunSpec {
    /// `key=value key=value`, values as the reports name them.
    pub fn label(&self) -> String {
        self.values.iter().zip(&self.labels).map(|((k, _), l)| format!("{k}={l}")).collect::<Vec<_>>().join(" ")
    }
}

/// How the reports name an axis's values: as written, paths by their file name, or by as many of
/// their last components as tell them apart (`a/robot`, `b/robot`).
fn short_labels(values: &[toml::Value]) -> Vec<String> {
    let tail = |s: &str, n: usize| {
        let path = Path::new(s).with_extension("");
        let parts: Vec<_> = path.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect();
        parts[parts.len().saturating_sub(n)..].join("/")
    };
    let labels = |n: usize| -> Vec<String> {
        values
            .iter()
            .map(|v| match v {
                toml::Value::String(s) => tail(s, n),
                other => other.to_string().replace(' ', ""),
            })
            .collect()
    };
    let deepest =
        values.iter().filter_map(|v| v.as_str()).map(|s| Path::new(s).components().count()).max().unwrap_or(1);
    (1..deepest)
        .map(labels)
        .find(|l| l.iter().collect::<std::collections::BTreeSet<_>>().len() == values.len())
        .unwrap_or_else(|| labels(deepest))
}

/// The runs of `grid`, in order: each block's product, last axis fastest.
pub fn expand(grid: &Grid) -> Vec<RunSpec> {
    let mut runs = Vec::new();
    for block in &grid.blocks {
        let total: usize = block.axes.iter().map(|a| a.values.len()).product();
        let axis_labels: Vec<Vec<String>> = block.axes.iter().map(|a| short_labels(&a.values)).collect();
        for n in 0..total {
            let mut rest = n;
            let mut values = vec![(String::new(), toml::Value::Boolean(false)); block.axes.len()];
            let mut labels = vec![String::new(); block.axes.len()];
            for (k, axis) in block.axes.iter().enumerate().rev() {
                let i = rest % axis.values.len();
                values[k] = (axis.key.clone(), axis.values[i].clone());
                labels[k] = axis_labels[k][i].clone();
                rest /= axis.values.len();
            }
            runs.push(RunSpec { id: format!("{:04}", runs.len() + 1), block: block.name.clone(), values, labels });
        }
    }
    runs
}

/// A scenario file as a table, with its relative `plan` and `robot` made absolute.
pub fn scenario_table(path: &Path) -> Result<toml::Table, ConfigError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::new(&file, "", format!("cannot read: {e}")))?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| ConfigError::from_toml(&file, &text, &e))?;
    let dir = absolute_dir(path);
    for key in ["robot", "plan"] {
        if let Some(toml::Value::String(p)) = table.get(key) {
            let absolute = dir.join(p).display().to_string();
            table.insert(key.into(), toml::Value::String(absolute));
        }
    }
    Ok(table)
}

fn absolute_dir(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).ok().and_then(|p| p.parent().map(Path::to_path_buf)).unwrap_or_default()
}

/// Sets the dotted `key` of `table` to `value`, creating the tables on the way.
fn set(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or_default();
    let mut at = table;
    for p in parts {
        let entry = at.entry(p).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = match entry {
            toml::Value::Table(t) => t,
            _ => return Err(format!("`{p}` of the scenario is not a table")),
        };
    }
    at.insert(last.into(), value);
    Ok(())
}

/// The scenario of one run: the base (or the run's `scenario`) with the run's values set.
fn run_table(base: Option<&Path>, grid: &Grid, run: &RunSpec) -> Result<toml::Table, ConfigError> {
    let grid_file = grid.source.display().to_string();
    let grid_dir = absolute_dir(&grid.source);
    let resolve = |v: &toml::Value| match v {
        toml::Value::String(s) => toml::Value::String(grid_dir.join(s).display().to_string()),
        other => other.clone(),
    };
    let base_path = match run.values.iter().find(|(k, _)| k == "scenario") {
        Some((_, toml::Value::String(s))) => grid_dir.join(s),
        Some(_) => return Err(ConfigError::new(&grid_file, "scenario", "the values of `scenario` are file paths")),
        None => base.map(Path::to_path_buf).ok_or_else(|| {
            ConfigError::new(&grid_file, "scenario", "no base scenario: name one, or give the grid a `scenario` axis")
        })?,
    };
    let mut table = scenario_table(&base_path)?;
    for (key, value) in run.values.iter().filter(|(k, _)| k != "scenario") {
        let value = if PATH_KEYS.contains(&key.as_str()) { resolve(value) } else { value.clone() };
        set(&mut table, key, value).map_err(|e| ConfigError::new(&grid_file, key, e))?;
    }
    let name = table.get("name").and_then(toml::Value::as_str).unwrap_or("sweep").to_string();
    table.insert("name".into(), toml::Value::String(format!("{name}#{}", run.id)));
    Ok(table)
}

/// Options of a sweep.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// Base scenario (`None`: the grid has a `scenario` axis).
    pub base: Option<PathBuf>,
    /// Grid file.
    pub grid: PathBuf,
    /// Runs at once.
    pub jobs: usize,
    /// Output directory.
    pub out: PathBuf,
    /// Write the commands here instead of running them.
    pub emit_jobs: Option<PathBuf>,
}

fn write(path: &Path, text: &str) -> Result<(), SweepError> {
    std::fs::write(path, text).map_err(|e| io(path, e))
}

/// The command of one run (the `stack` executable, the run's files, its own domain); with
/// `share_cores` (runs side by side) its HAL may run on any core (`stack run --share-cores`).
fn command_of(stack: &Path, out: &Path, id: &str, domain_tag: u32, share_cores: bool) -> Vec<String> {
    let runs = out.join("runs");
    let mut command = vec![
        stack.display().to_string(),
        "run".into(),
        runs.join(format!("{id}.toml")).display().to_string(),
        "--summary".into(),
        runs.join(format!("{id}.json")).display().to_string(),
        "--domain".into(),
        format!("sw{domain_tag}x{id}"),
    ];
    if share_cores {
        command.push("--share-cores".into());
    }
    command
}

fn shell_quote(s: &str) -> String {
    if s.chars().all(|c| c.is_ascii_alphanumeric() || "/._-=#".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// Prepares the output directory (every run's scenario written and validated, the manifest), then
/// runs the runs (or writes their commands); returns the report of [`report`].
pub fn run(options: &SweepOptions) -> Result<Value, SweepError> {
    if !(1..=64).contains(&options.jobs) {
        return Err(SweepError::Io(format!("--jobs {}: allowed 1 to 64", options.jobs)));
    }
    let grid = Grid::from_file(&options.grid)?;
    let runs = expand(&grid);
    let runs_dir = options.out.join("runs");
    std::fs::create_dir_all(&runs_dir).map_err(|e| io(&runs_dir, e))?;
    let out = std::fs::canonicalize(&options.out).map_err(|e| io(&options.out, e))?;
    let stack = std::env::current_exe().map_err(|e| SweepError::Io(format!("the stack executable: {e}")))?;
    let tag = std::process::id();
    // Runs side by side (more than one job, or commands for another runner) share the cores.
    let share_cores = options.jobs > 1 || options.emit_jobs.is_some();
    let mut manifest_runs = Vec::with_capacity(runs.len());
    for run in &runs {
        let table = run_table(options.base.as_deref(), &grid, run)?;
        let path = out.join("runs").join(format!("{}.toml", run.id));
        write(&path, &toml::to_string(&table).map_err(|e| SweepError::Io(e.to_string()))?)?;
        crate::supervisor::validate(&path).map_err(|e| {
            ConfigError::new(
                grid.source.display().to_string(),
                format!("block {:?}, run {} ({})", run.block, run.id, run.label()),
                e.to_string(),
            )
        })?;
        manifest_runs.push(json!({
            "id": run.id,
            "block": run.block,
            "label": run.label(),
            "values": run.values.iter().zip(&run.labels).map(|((k, v), l)| json!({"key": k, "value": l, "raw": v.to_string()})).collect::<Vec<_>>(),
            "command": command_of(&stack, &out, &run.id, tag, share_cores),
        }));
    }
    let manifest = json!({
        "grid": std::fs::canonicalize(&grid.source).unwrap_or(grid.source.clone()).display().to_string(),
        "description": grid.description,
        "base": options.base.as_ref().map(|b| b.display().to_string()),
        "axes": grid.blocks.iter().map(|b| json!({"block": b.name, "axes": b.axes.iter().map(|a| a.key.clone()).collect::<Vec<_>>()})).collect::<Vec<_>>(),
        "runs": manifest_runs,
    });
    write(&out.join("sweep.json"), &serde_json::to_string_pretty(&manifest).unwrap_or_default())?;
    if let Some(jobs_file) = &options.emit_jobs {
        let mut text = String::new();
        for r in manifest["runs"].as_array().into_iter().flatten() {
            let words: Vec<String> =
                r["command"].as_array().into_iter().flatten().filter_map(Value::as_str).map(shell_quote).collect();
            let log = out.join("runs").join(format!("{}.log", r["id"].as_str().unwrap_or_default()));
            let _ = writeln!(text, "{} > {} 2>&1", words.join(" "), shell_quote(&log.display().to_string()));
        }
        write(jobs_file, &text)?;
        eprintln!(
            "sweep: {} runs written to {}; run them, then `stack sweep merge {}`",
            runs.len(),
            jobs_file.display(),
            out.display()
        );
        return Ok(json!({"runs": runs.len(), "emitted": jobs_file.display().to_string()}));
    }
    signals::install_termination_handler();
    let done = execute(&manifest, &out, options.jobs);
    let totals = report(std::slice::from_ref(&out), &out)?;
    if signals::termination_requested() {
        return Err(SweepError::Interrupted(format!(
            "interrupted by signal {} after {done} of {} runs; the runs in progress were stopped, and the report in {} \
             counts them as not reaching the goal",
            signals::received_signal(),
            runs.len(),
            out.display()
        )));
    }
    Ok(totals)
}

/// Waits for a run's stack, passing a termination request of the sweep on to it (SIGTERM: the
/// stack stops its processes and writes its summary), so that no run outlives the sweep.
fn wait_passing_termination(child: &mut Child) -> std::io::Result<ExitStatus> {
    let mut passed = false;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if !passed && signals::termination_requested() {
            // SAFETY: kill(2) on our own child, which has not been reaped (try_wait said so).
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
            passed = true;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Runs the manifest's commands, `jobs` at a time, with a progress line on standard error, until
/// they are done or a termination is requested; returns how many ran to their end.
fn execute(manifest: &Value, out: &Path, jobs: usize) -> usize {
    let runs: Vec<&Value> = manifest["runs"].as_array().map(|r| r.iter().collect()).unwrap_or_default();
    let next = AtomicUsize::new(0);
    let (done_count, failed_count) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let tty = std::io::stderr().is_terminal();
    let started = std::time::Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(runs.len()) {
            scope.spawn(|| loop {
                if signals::termination_requested() {
                    break;
                }
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(run) = runs.get(i) else { break };
                let id = run["id"].as_str().unwrap_or_default();
                let words: Vec<&str> =
                    run["command"].as_array().into_iter().flatten().filter_map(Value::as_str).collect();
                let summary = out.join("runs").join(format!("{id}.json"));
                let _ = std::fs::remove_file(&summary);
                let log = std::fs::File::create(out.join("runs").join(format!("{id}.log")));
                let status = log.and_then(|log| {
                    let err = log.try_clone()?;
                    let mut child = Command::new(words[0])
                        .args(&words[1..])
                        .stdin(Stdio::null())
                        .stdout(log)
                        .stderr(err)
                        .spawn()?;
                    wait_passing_termination(&mut child)
                });
                if signals::termination_requested() {
                    break;
                }
                let missed_goal = read_json(&summary).is_none_or(|s| s["goal_reached"] != Value::Bool(true));
                let failed = failed_count.fetch_add(usize::from(missed_goal || status.is_err()), Ordering::Relaxed)
                    + usize::from(missed_goal || status.is_err());
                let done = done_count.fetch_add(1, Ordering::Relaxed) + 1;
                let width = 30;
                let filled = done * width / runs.len().max(1);
                let line = format!(
                    "sweep [{}{}] {done}/{} runs, {failed} not reaching the goal, {:.0} s",
                    "#".repeat(filled),
                    ".".repeat(width - filled),
                    runs.len(),
                    started.elapsed().as_secs_f64()
                );
                if tty {
                    eprint!("\r{line}");
                    let _ = std::io::stderr().flush();
                } else if done % 10 == 0 || done == runs.len() {
                    eprintln!("{line}");
                }
            });
        }
    });
    if tty {
        eprintln!();
    }
    done_count.into_inner()
}

fn read_json(path: &Path) -> Option<Value> {
    std::fs::read_to_string(path).ok().and_then(|t| serde_json::from_str(&t).ok())
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Every step made, the final stance within the goal tolerance, standing.
    Goal,
    /// Standing at the end, but steps or the goal missed.
    Missed,
    /// Fell.
    Fell,
    /// No summary (the stack itself failed, or the run was not made).
    Error,
}

impl Outcome {
    fn of(summary: Option<&Value>) -> Self {
        match summary {
            None => Self::Error,
            Some(s) if s["fell"] == Value::Bool(true) => Self::Fell,
            Some(s) if s["goal_reached"] == Value::Bool(true) => Self::Goal,
            Some(s) if s["fell"] == Value::Bool(false) => Self::Missed,
            Some(_) => Self::Error,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::Goal => "goal",
            Self::Missed => "missed",
            Self::Fell => "fell",
            Self::Error => "error",
        }
    }

    fn colour(self) -> &'static str {
        match self {
            Self::Goal => "#3a9d48",
            Self::Missed => "#e0a020",
            Self::Fell => "#c8342c",
            Self::Error => "#8c8c8c",
        }
    }
}

/// One run's row of the reports.
#[derive(Debug, Clone)]
struct Row {
    id: String,
    block: String,
    values: Vec<(String, String)>,
    outcome: Outcome,
    summary: Option<Value>,
}

impl Row {
    fn number(&self, key: &str) -> Option<f64> {
        self.summary.as_ref().and_then(|s| s[key].as_f64())
    }

    fn label(&self) -> String {
        self.values.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" ")
    }

    fn lateral_error(&self) -> Option<f64> {
        self.summary.as_ref()?["goal_offset_m"].get(1)?.as_f64()
    }
}

fn rows_of(dirs: &[PathBuf]) -> Result<(Vec<Row>, Vec<String>), SweepError> {
    let mut rows = Vec::new();
    let mut descriptions = Vec::new();
    for (d, dir) in dirs.iter().enumerate() {
        let path = dir.join("sweep.json");
        let manifest = read_json(&path).ok_or_else(|| io(&path, "no sweep manifest (written by `stack sweep`)"))?;
        if let Some(text) = manifest["description"].as_str().filter(|t| !t.is_empty()) {
            descriptions.push(text.to_string());
        }
        for run in manifest["runs"].as_array().into_iter().flatten() {
            let id = run["id"].as_str().unwrap_or_default().to_string();
            let summary = read_json(&dir.join("runs").join(format!("{id}.json")));
            let values = run["values"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|v| {
                    (
                        v["key"].as_str().unwrap_or_default().to_string(),
                        v["value"].as_str().unwrap_or_default().to_string(),
                    )
                })
                .collect();
            rows.push(Row {
                id: if dirs.len() > 1 { format!("{d}-{id}") } else { id },
                block: run["block"].as_str().unwrap_or_default().to_string(),
                values,
                outcome: Outcome::of(summary.as_ref()),
                summary,
            });
        }
    }
    Ok((rows, descriptions))
}

fn fmt_opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or("".into(), |v| format!("{:.*}", digits, v * scale))
}

/// Builds the reports (`results.json`, `results.csv`, `results.md`, `success.svg`) in `out` from
/// the runs of the sweep directories `dirs`; returns the counts.
pub fn report(dirs: &[PathBuf], out: &Path) -> Result<Value, SweepError> {
    let (rows, descriptions) = rows_of(dirs)?;
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let count = |o: Outcome| rows.iter().filter(|r| r.outcome == o).count();
    let json_rows: Vec<Value> = rows
        .iter()
        .map(|r| {
            json!({
                "id": r.id,
                "block": r.block,
                "values": r.values.iter().cloned().collect::<BTreeMap<_, _>>(),
                "outcome": r.outcome.name(),
                "fell": r.summary.as_ref().map(|s| s["fell"].clone()),
                "fall_time_s": r.number("fall_time_s"),
                "steps_completed": r.number("steps_completed"),
                "steps_planned": r.number("steps_planned"),
                "dcm_error_max_m": r.number("dcm_error_max_m"),
                "zmp_margin_min_m": r.number("zmp_margin_min_m"),
                "final_lateral_error_m": r.lateral_error(),
                "summary": r.summary,
            })
        })
        .collect();
    let totals = json!({
        "runs": rows.len(),
        "goal": count(Outcome::Goal),
        "missed": count(Outcome::Missed),
        "fell": count(Outcome::Fell),
        "error": count(Outcome::Error),
    });
    write(
        &out.join("results.json"),
        &serde_json::to_string_pretty(&json!({"totals": totals, "runs": json_rows})).unwrap_or_default(),
    )?;
    write(&out.join("results.csv"), &csv(&rows))?;
    write(&out.join("results.md"), &markdown(&rows, &descriptions))?;
    write(&out.join("success.svg"), &svg(&rows))?;
    Ok(totals)
}

/// The items in the order they first appear, each once.
fn first_seen<T: PartialEq>(items: impl IntoIterator<Item = T>) -> Vec<T> {
    let mut seen = Vec::new();
    for item in items {
        if !seen.contains(&item) {
            seen.push(item);
        }
    }
    seen
}

/// Every axis of the runs, in the order they first appear.
fn axis_keys(rows: &[Row]) -> Vec<&str> {
    first_seen(rows.iter().flat_map(|r| r.values.iter().map(|(k, _)| k.as_str())))
}

fn csv(rows: &[Row]) -> String {
    let keys = axis_keys(rows);
    let quote =
        |s: &str| if s.contains([',', '"']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() };
    let mut text = String::from("id,block");
    for k in &keys {
        let _ = write!(text, ",{}", quote(k));
    }
    text.push_str(
        ",outcome,fall_time_s,steps_completed,steps_planned,dcm_error_max_m,zmp_margin_min_m,final_lateral_error_m\n",
    );
    for r in rows {
        let _ = write!(text, "{},{}", r.id, quote(&r.block));
        for k in &keys {
            let v = r.values.iter().find(|(key, _)| key == k).map_or("", |(_, v)| v.as_str());
            let _ = write!(text, ",{}", quote(v));
        }
        let _ = writeln!(
            text,
            ",{},{},{},{},{},{},{}",
            r.outcome.name(),
            fmt_opt(r.number("fall_time_s"), 1.0, 3),
            fmt_opt(r.number("steps_completed"), 1.0, 0),
            fmt_opt(r.number("steps_planned"), 1.0, 0),
            fmt_opt(r.number("dcm_error_max_m"), 1.0, 4),
            fmt_opt(r.number("zmp_margin_min_m"), 1.0, 4),
            fmt_opt(r.lateral_error(), 1.0, 4),
        );
    }
    text
}

fn rate(rows: &[&Row]) -> String {
    let goal = rows.iter().filter(|r| r.outcome == Outcome::Goal).count();
    format!("{goal}/{} ({:.1} %)", rows.len(), 100.0 * goal as f64 / rows.len().max(1) as f64)
}

fn markdown(rows: &[Row], descriptions: &[String]) -> String {
    let mut md = String::from("# Sweep results\n\n");
    for d in descriptions {
        let _ = writeln!(md, "{d}\n");
    }
    let all: Vec<&Row> = rows.iter().collect();
    let _ = writeln!(md, "Goal reached (every step, standing, within 5 cm of the goal): **{}**\n", rate(&all));
    // Success by the value of each axis.
    let keys = axis_keys(rows);
    md.push_str("| axis | value | goal reached | fell | worst DCM error standing [cm] | smallest ZMP margin standing [cm] |\n|---|---|---|---|---|---|\n");
    for k in keys {
        let values =
            first_seen(rows.iter().filter_map(|r| r.values.iter().find(|(key, _)| key == k).map(|(_, v)| v.as_str())));
        for v in values {
            let sel: Vec<&Row> =
                rows.iter().filter(|r| r.values.iter().any(|(key, val)| key == k && val == v)).collect();
            let fell = sel.iter().filter(|r| r.outcome == Outcome::Fell).count();
            // Margins of the runs that stayed up (a fallen run's figures are the fall's).
            let up = sel.iter().filter(|r| matches!(r.outcome, Outcome::Goal | Outcome::Missed));
            let worst = up
                .clone()
                .filter_map(|r| r.number("dcm_error_max_m"))
                .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))));
            let margin = up
                .filter_map(|r| r.number("zmp_margin_min_m"))
                .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.min(x))));
            let _ = writeln!(
                md,
                "| {k} | {v} | {} | {fell} | {} | {} |",
                rate(&sel),
                fmt_opt(worst, 100.0, 1),
                fmt_opt(margin, 100.0, 1)
            );
        }
    }
    let failed: Vec<&Row> = rows.iter().filter(|r| r.outcome != Outcome::Goal).collect();
    if !failed.is_empty() {
        md.push_str("\n## Runs that did not reach the goal\n\n| id | block | values | outcome | fall time [s] | steps | lateral error [cm] |\n|---|---|---|---|---|---|---|\n");
        for r in failed {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {}/{} | {} |",
                r.id,
                r.block,
                r.label(),
                r.outcome.name(),
                fmt_opt(r.number("fall_time_s"), 1.0, 2),
                fmt_opt(r.number("steps_completed"), 1.0, 0),
                fmt_opt(r.number("steps_planned"), 1.0, 0),
                fmt_opt(r.lateral_error(), 100.0, 1),
            );
        }
    }
    md
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// The success map: one panel per block, a cell per run (rows: every axis but the last two;
/// columns: the last two), coloured by outcome, with the worst DCM error [cm] (or the fall time)
/// written in it and every figure in its tooltip.
fn svg(rows: &[Row]) -> String {
    const CELL_W: usize = 44;
    const CELL_H: usize = 18;
    const LABEL_W: usize = 520;
    let blocks = first_seen(rows.iter().map(|r| r.block.as_str()));
    let mut body = String::new();
    let mut y = 30;
    let mut width = 600;
    for block in blocks {
        let sel: Vec<&Row> = rows.iter().filter(|r| r.block == block).collect();
        let n = sel.first().map_or(0, |r| r.values.len());
        let split = n.saturating_sub(2);
        let key_of = |r: &Row, range: std::ops::Range<usize>| {
            r.values[range]
                .iter()
                .map(|(k, v)| format!("{}={v}", k.rsplit('.').next().unwrap_or(k)))
                .collect::<Vec<_>>()
                .join(" ")
        };
        // Each run's row and column label, computed once.
        let cells: Vec<(&Row, String, String)> =
            sel.iter().map(|r| (*r, key_of(r, 0..split), key_of(r, split..n))).collect();
        let row_keys = first_seen(cells.iter().map(|(_, rk, _)| rk));
        let col_keys = first_seen(cells.iter().map(|(_, _, ck)| ck));
        let goal = sel.iter().filter(|r| r.outcome == Outcome::Goal).count();
        let _ = writeln!(
            body,
            "<text x=\"10\" y=\"{y}\" font-size=\"14\" font-weight=\"bold\">{} — goal reached {goal}/{}</text>",
            escape(block),
            sel.len()
        );
        y += 14;
        for (c, ck) in col_keys.iter().enumerate() {
            let x = LABEL_W + c * CELL_W + CELL_W / 2;
            let _ = writeln!(
                body,
                "<text transform=\"translate({x},{}) rotate(-60)\" font-size=\"9\">{}</text>",
                y + 96,
                escape(ck)
            );
        }
        y += 100;
        for (ri, rk) in row_keys.iter().enumerate() {
            let ry = y + ri * CELL_H;
            let _ = writeln!(
                body,
                "<text x=\"{}\" y=\"{}\" font-size=\"9\" text-anchor=\"end\">{}</text>",
                LABEL_W - 6,
                ry + 12,
                escape(rk)
            );
            for (r, _, ck) in cells.iter().filter(|(_, key, _)| key == *rk) {
                let c = col_keys.iter().position(|k| *k == ck).unwrap_or(0);
                let x = LABEL_W + c * CELL_W;
                let text = match r.outcome {
                    Outcome::Fell => format!("f{}", fmt_opt(r.number("fall_time_s"), 1.0, 1)),
                    _ => fmt_opt(r.number("dcm_error_max_m"), 100.0, 1),
                };
                let tip = format!(
                    "{} {}: {}, DCM error max {} cm, ZMP margin min {} cm, fall {} s, lateral error {} cm",
                    r.id,
                    r.label(),
                    r.outcome.name(),
                    fmt_opt(r.number("dcm_error_max_m"), 100.0, 1),
                    fmt_opt(r.number("zmp_margin_min_m"), 100.0, 1),
                    fmt_opt(r.number("fall_time_s"), 1.0, 2),
                    fmt_opt(r.lateral_error(), 100.0, 1)
                );
                let _ = writeln!(
                    body,
                    "<g><title>{}</title><rect x=\"{x}\" y=\"{ry}\" width=\"{}\" height=\"{}\" fill=\"{}\" stroke=\"white\"/><text x=\"{}\" y=\"{}\" font-size=\"9\" fill=\"white\" text-anchor=\"middle\">{text}</text></g>",
                    escape(&tip),
                    CELL_W,
                    CELL_H,
                    r.outcome.colour(),
                    x + CELL_W / 2,
                    ry + 12
                );
            }
        }
        width = width.max(LABEL_W + col_keys.len() * CELL_W + 20);
        y += row_keys.len() * CELL_H + 30;
    }
    let legend = [Outcome::Goal, Outcome::Missed, Outcome::Fell, Outcome::Error]
        .iter()
        .enumerate()
        .map(|(i, o)| {
            format!(
                "<rect x=\"{}\" y=\"{y}\" width=\"12\" height=\"12\" fill=\"{}\"/><text x=\"{}\" y=\"{}\" font-size=\"11\">{}</text>",
                10 + i * 120,
                o.colour(),
                26 + i * 120,
                y + 10,
                o.name()
            )
        })
        .collect::<String>();
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{}\" font-family=\"sans-serif\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n{body}{legend}\n<text x=\"10\" y=\"{}\" font-size=\"10\">cell: worst DCM error [cm], or fN: fell at N s; hover a cell for its figures</text>\n</svg>\n",
        y + 40,
        y + 32
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(text: &str) -> Result<Grid, ConfigError> {
        let dir = std::env::temp_dir().join(format!("sweep-grid-{}-{}", std::process::id(), text.len()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("grid.toml");
        std::fs::write(&path, text).unwrap();
        let g = Grid::from_file(&path);
        let _ = std::fs::remove_dir_all(&dir);
        g
    }

    #[test]
    fn the_runs_are_the_union_of_the_blocks_products_with_the_common_axes() {
        let g = grid(
            "[axes]\ngenerator = [\"lmpc\", \"vhip\"]\n[[block]]\nname = \"a\"\n\"sensors.latency_cycles\" = [0, 1, 2]\n\"model_error.mass_scale\" = [0.9, 1.1]\n[[block]]\nname = \"b\"\n\"scene.friction\" = [0.5]\n",
        )
        .unwrap();
        let runs = expand(&g);
        assert_eq!(runs.len(), 2 * 3 * 2 + 2);
        assert_eq!(runs.iter().filter(|r| r.block == "a").count(), 12);
        // Every combination once.
        let mut labels: Vec<String> = runs.iter().map(RunSpec::label).collect();
        labels.sort();
        labels.dedup();
        assert_eq!(labels.len(), runs.len());
        assert_eq!(runs[0].values[0].0, "generator", "the common axes come first");
        assert_eq!(runs.last().unwrap().label(), "generator=vhip scene.friction=0.5");
        assert_eq!(runs[13].id, "0014");
    }

    #[test]
    fn paths_are_named_by_as_many_of_their_last_components_as_tell_them_apart() {
        let s = |v: &[&str]| short_labels(&v.iter().map(|x| toml::Value::String((*x).into())).collect::<Vec<_>>());
        assert_eq!(s(&["../scenarios/walk.toml", "../scenarios/stairs.toml"]), ["walk", "stairs"]);
        assert_eq!(s(&["soft/robot.toml", "stiff/robot.toml"]), ["soft/robot", "stiff/robot"]);
        assert_eq!(s(&["a/x/robot.toml", "b/x/robot.toml"]), ["a/x/robot", "b/x/robot"]);
        assert_eq!(s(&["lmpc", "foot-guided"]), ["lmpc", "foot-guided"]);
        let numbers = short_labels(&[toml::Value::Float(0.9), toml::Value::Integer(2)]);
        assert_eq!(numbers, ["0.9", "2"]);
    }

    #[test]
    fn a_bad_grid_names_the_key() {
        let e = grid("[axes]\n\"sensors.latency_cycles\" = 3\n").unwrap_err();
        assert_eq!(e.key, "axes.sensors.latency_cycles");
        let e = grid("speed = [1]\n").unwrap_err();
        assert_eq!(e.key, "speed");
        let e = grid("[[block]]\n\"a\" = [1]\n").unwrap_err();
        assert_eq!(e.key, "block[0].name");
    }

    #[test]
    fn a_dotted_key_is_set_in_nested_tables() {
        let mut t: toml::Table = toml::from_str("name = \"x\"\n[sensors]\nft_noise_std = 2.0\n").unwrap();
        set(&mut t, "sensors.latency_cycles", toml::Value::Integer(2)).unwrap();
        set(&mut t, "model_error.mass_scale", toml::Value::Float(1.1)).unwrap();
        assert_eq!(t["sensors"]["latency_cycles"].as_integer(), Some(2));
        assert_eq!(t["sensors"]["ft_noise_std"].as_float(), Some(2.0));
        assert_eq!(t["model_error"]["mass_scale"].as_float(), Some(1.1));
        assert!(set(&mut t, "name.first", toml::Value::Integer(1)).is_err());
    }

    #[test]
    fn the_reports_count_the_outcomes() {
        let dir = std::env::temp_dir().join(format!("sweep-report-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("runs")).unwrap();
        let manifest = json!({"runs": [
            {"id": "0001", "block": "b", "values": [{"key": "sensors.latency_cycles", "value": "0"}]},
            {"id": "0002", "block": "b", "values": [{"key": "sensors.latency_cycles", "value": "1"}]},
            {"id": "0003", "block": "b", "values": [{"key": "sensors.latency_cycles", "value": "2"}]},
        ]});
        std::fs::write(dir.join("sweep.json"), manifest.to_string()).unwrap();
        std::fs::write(
            dir.join("runs/0001.json"),
            json!({"fell": false, "goal_reached": true, "dcm_error_max_m": 0.02}).to_string(),
        )
        .unwrap();
        std::fs::write(
            dir.join("runs/0002.json"),
            json!({"fell": true, "goal_reached": false, "fall_time_s": 3.5}).to_string(),
        )
        .unwrap();
        let totals = report(std::slice::from_ref(&dir), &dir).unwrap();
        assert_eq!(totals, json!({"runs": 3, "goal": 1, "missed": 0, "fell": 1, "error": 1}));
        let md = std::fs::read_to_string(dir.join("results.md")).unwrap();
        assert!(md.contains("1/3 (33.3 %)"), "{md}");
        assert!(md.contains("| sensors.latency_cycles | 1 | 0/1 (0.0 %) | 1 |"), "{md}");
        let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
        assert_eq!(csv.lines().count(), 4);
        assert!(csv.lines().nth(2).unwrap().contains(",fell,3.500,"), "{csv}");
        let svg = std::fs::read_to_string(dir.join("success.svg")).unwrap();
        assert_eq!(svg.matches("<rect x=").count(), 3 + 4, "three cells and the legend");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
