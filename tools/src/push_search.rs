//! `stack push-limit`: the largest push a scenario survives, by bisection on the impulse, or by
//! a scan of every impulse at a step (`--scan`): a closed loop need not survive every push
//! smaller than one it survives, and the bisection cannot tell (docs/walking.md, "The push-limit
//! bisection is not a threshold").
//!
//! Each trial is the base scenario plus one more `[[push]]`: a constant force of
//! `impulse / duration` in the chosen horizontal direction, at `at` seconds, on `link`. A trial
//! survives when the run's summary says `fell = false`. Every trial is a full stack run (separate
//! processes, lockstep if the scenario is), so the figure is the closed loop's, not a model's.
//! The base scenario is copied into a temporary directory with its relative paths (`robot`,
//! `plan`) made absolute, so that the user's directory is left alone.

use std::fmt;
use std::path::{Path, PathBuf};

use rt_support::fs::OwnedDir;
use serde_json::{json, Value};

use crate::supervisor::{self, RunError, RunOptions};

/// Direction of the push, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Direction {
    /// +x.
    Forward,
    /// -x.
    Backward,
    /// +y.
    Left,
    /// -y.
    Right,
}

impl Direction {
    fn unit(self) -> [f64; 3] {
        match self {
            Self::Forward => [1.0, 0.0, 0.0],
            Self::Backward => [-1.0, 0.0, 0.0],
            Self::Left => [0.0, 1.0, 0.0],
            Self::Right => [0.0, -1.0, 0.0],
        }
    }
}

/// Options of the search.
#[derive(Debug, Clone)]
pub struct PushSearchOptions {
    /// Base scenario.
    pub scenario: PathBuf,
    /// Push direction.
    pub direction: Direction,
    /// Impulse known (or assumed) to be survived [N s].
    pub low: f64,
    /// Impulse known (or assumed) to topple the robot [N s].
    pub high: f64,
    /// Stop when the bracket is this narrow [N s].
    pub resolution: f64,
    /// Instead of the bisection, every impulse from `low + scan` to `high` at this step [N s].
    pub scan: Option<f64>,
    /// Time of the push [s].
    pub at: f64,
    /// Duration of the push [s].
    pub duration: f64,
    /// Link pushed.
    pub link: String,
    /// Directory of the child binaries (`None`: beside this executable).
    pub bin_dir: Option<PathBuf>,
}

/// Why the search could not give an answer.
#[derive(Debug)]
pub enum PushSearchError {
    /// Bad options or scenario.
    Invalid(String),
    /// A trial run failed (not a fall: the stack itself).
    Run(RunError),
    /// The bracket does not bracket: `low` falls, or `high` is survived.
    NotBracketed(String),
    /// A trial run did not end as it should (interrupted by a signal, a process lost, out of
    /// time), so it says nothing about the push: the search stops without a limit.
    Unfinished(String),
}

impl fmt::Display for PushSearchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Invalid(e) => write!(f, "{e}"),
            Self::Run(e) => write!(f, "a trial run failed: {e}"),
            Self::NotBracketed(e) => write!(f, "{e}"),
            Self::Unfinished(e) => write!(f, "{e}; no limit reported"),
        }
    }
}

impl std::error::Error for PushSearchError {}

/// The base scenario as a table, with relative paths made absolute.
fn base_table(path: &Path) -> Result<toml::Table, PushSearchError> {
    supervisor::validate(path).map_err(|e| PushSearchError::Invalid(e.to_string()))?;
    crate::sweep::scenario_table(path).map_err(|e| PushSearchError::Invalid(e.to_string()))
}

/// One trial: whether the robot survives `impulse` [N s].
fn trial(
    options: &PushSearchOptions,
    base: &toml::Table,
    dir: &Path,
    index: usize,
    impulse: f64,
) -> Result<(bool, Value), PushSearchError> {
    let mut table = base.clone();
    let magnitude = impulse / options.duration;
    let force: Vec<toml::Value> = options.direction.unit().iter().map(|u| toml::Value::Float(u * magnitude)).collect();
    let mut push = toml::Table::new();
    push.insert("t".into(), toml::Value::Float(options.at));
    push.insert("force".into(), toml::Value::Array(force));
    push.insert("duration".into(), toml::Value::Float(options.duration));
    push.insert("link".into(), toml::Value::String(options.link.clone()));
    let pushes = table.entry("push").or_insert_with(|| toml::Value::Array(Vec::new()));
    match pushes {
        toml::Value::Array(list) => list.push(toml::Value::Table(push)),
        _ => return Err(PushSearchError::Invalid("the scenario's `push` is not an array of tables".into())),
    }
    let path = dir.join(format!("trial-{index}.toml"));
    std::fs::write(&path, toml::to_string(&table).expect("a TOML table serialises"))
        .map_err(|e| PushSearchError::Invalid(format!("{}: {e}", path.display())))?;
    let outcome = supervisor::run(&RunOptions {
        scenario: path,
        summary: None,
        domain: Some(format!("pushlimit{}", std::process::id())),
        bin_dir: options.bin_dir.clone(),
        log: None,
        live: None,
        share_cores: false,
    })
    .map_err(PushSearchError::Run)?;
    let s = &outcome.summary;
    if !outcome.clean {
        return Err(PushSearchError::Unfinished(format!(
            "the trial at {impulse:.2} N s did not finish: {}",
            outcome.faults_text()
        )));
    }
    let survived = s["fell"] == Value::Bool(false);
    eprintln!("push-limit: {impulse:.2} N s -> {}", if survived { "survived" } else { "fell" });
    Ok((
        survived,
        json!({
            "impulse_ns": impulse,
            "survived": survived,
            "fall_time_s": s["fall_time_s"],
            "dcm_error_max_m": s["dcm_error_max_m"],
            "zmp_saturation_ratio": s["zmp_saturation_ratio"],
        }),
    ))
}

/// Runs the search; the report has `largest_survived_ns`, `smallest_fallen_ns` and every trial.
pub fn run(options: &PushSearchOptions) -> Result<Value, PushSearchError> {
    if !(options.low >= 0.0 && options.high > options.low && options.high <= 500.0) {
        return Err(PushSearchError::Invalid(format!(
            "--low {} and --high {}: need 0 <= low < high <= 500 N s",
            options.low, options.high
        )));
    }
    if !(options.resolution > 0.0 && options.duration > 0.0 && options.duration <= 1.0) {
        return Err(PushSearchError::Invalid("--resolution must be > 0 and --push-duration in (0, 1] s".into()));
    }
    if let Some(step) = options.scan {
        if !(step > 0.0 && (options.high - options.low) / step <= 200.0) {
            return Err(PushSearchError::Invalid(format!(
                "--scan {step}: need a step > 0 N s and at most 200 impulses from --low to --high"
            )));
        }
    }
    let base = base_table(&options.scenario)?;
    // SIGINT and SIGTERM are caught before the trial directory exists: a signal from here on
    // stops the trial in progress (or the first, at once), and the directory is removed.
    rt_support::signals::install_termination_handler();
    let dir = std::env::temp_dir().join(format!("hrp4-push-limit-{}", std::process::id()));
    let owned = OwnedDir::create(dir).map_err(|e| PushSearchError::Invalid(format!("trial directory: {e}")))?;
    search(options, &base, owned.path())
}

/// What a scan found: the impulses that held and those that did not.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// The largest impulse scanned such that it and every one below held [N s] (`low` when the
    /// first did not).
    pub holds_up_to: f64,
    /// The largest impulse that held [N s] (`low` when none did).
    pub largest_holding: f64,
    /// The impulses that did not hold, in order [N s].
    pub failing: Vec<f64>,
}

/// Every impulse `low + k step` (k = 1, 2, ...) up to `high` (within a thousandth of a step),
/// in order, each through `holds`.
pub fn scan<E>(low: f64, high: f64, step: f64, mut holds: impl FnMut(f64) -> Result<bool, E>) -> Result<Scan, E> {
    let mut result = Scan { holds_up_to: low, largest_holding: low, failing: Vec::new() };
    let mut k = 1;
    loop {
        let impulse = low + k as f64 * step;
        if impulse > high + 1e-3 * step {
            return Ok(result);
        }
        if holds(impulse)? {
            result.largest_holding = impulse;
            if result.failing.is_empty() {
                result.holds_up_to = impulse;
            }
        } else {
            result.failing.push(impulse);
        }
        k += 1;
    }
}

/// Bisection of `[low, high]` (`holds(low)`, not `holds(high)`) down to `resolution`, `holds`
/// assumed monotonic: the last bracket `(largest holding, smallest failing)`.
pub fn bisect<E>(
    mut low: f64,
    mut high: f64,
    resolution: f64,
    mut holds: impl FnMut(f64) -> Result<bool, E>,
) -> Result<(f64, f64), E> {
    while high - low > resolution {
        let mid = 0.5 * (low + high);
        if holds(mid)? {
            low = mid;
        } else {
            high = mid;
        }
    }
    Ok((low, high))
}

fn search(options: &PushSearchOptions, base: &toml::Table, dir: &Path) -> Result<Value, PushSearchError> {
    let mut trials = Vec::new();
    let (low, high) = (options.low, options.high);
    let mut index = 0;
    let mut run = |impulse: f64, trials: &mut Vec<Value>| -> Result<bool, PushSearchError> {
        let (survived, record) = trial(options, base, dir, index, impulse)?;
        index += 1;
        trials.push(record);
        Ok(survived)
    };
    let outcome = match options.scan {
        Some(step) => {
            let found = scan(low, high, step, |impulse| run(impulse, &mut trials))?;
            json!({
                "scan_step_ns": step,
                "holds_up_to_ns": found.holds_up_to,
                "largest_survived_ns": found.largest_holding,
                "fallen_ns": found.failing,
            })
        }
        None => {
            if low > 0.0 && !run(low, &mut trials)? {
                return Err(PushSearchError::NotBracketed(format!("the robot already falls at --low {low} N s")));
            }
            if run(high, &mut trials)? {
                return Err(PushSearchError::NotBracketed(format!("the robot survives --high {high} N s: raise it")));
            }
            let (low, high) = bisect(low, high, options.resolution, |impulse| run(impulse, &mut trials))?;
            json!({ "largest_survived_ns": low, "smallest_fallen_ns": high })
        }
    };
    let mut report = json!({
        "scenario": options.scenario.display().to_string(),
        "direction": format!("{:?}", options.direction).to_lowercase(),
        "link": options.link,
        "at_s": options.at,
        "push_duration_s": options.duration,
    });
    let fields = report.as_object_mut().expect("an object");
    fields.extend(outcome.as_object().expect("an object").clone());
    fields.insert("trials".into(), Value::Array(trials));
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scan_finds_the_holes_below_the_largest_impulse_that_holds() {
        // Holds up to 11, fails at 12, holds at 13 and 14, fails from 15 on.
        let holds = |j: f64| -> Result<bool, ()> { Ok(j < 11.5 || (12.5..14.5).contains(&j)) };
        let mut seen = Vec::new();
        let found = scan(5.0, 16.0, 1.0, |j| {
            seen.push(j);
            holds(j)
        })
        .unwrap();
        assert_eq!(seen, (6..=16).map(f64::from).collect::<Vec<_>>(), "every impulse, in order, up to --high");
        assert_eq!(found, Scan { holds_up_to: 11.0, largest_holding: 14.0, failing: vec![12.0, 15.0, 16.0] });
        // The bisection of the same bracket reports one edge only, here the higher one.
        let (low, high) = bisect(5.0, 16.0, 1.0, holds).unwrap();
        assert!(low > 13.0 && high < 15.0, "{low} {high}");
    }

    #[test]
    fn a_scan_whose_first_impulse_fails_holds_up_to_low_and_an_error_stops_it() {
        let found = scan(0.0, 3.0, 1.0, |_| Ok::<_, ()>(false)).unwrap();
        assert_eq!(found, Scan { holds_up_to: 0.0, largest_holding: 0.0, failing: vec![1.0, 2.0, 3.0] });
        let mut calls = 0;
        let stopped = scan(0.0, 10.0, 1.0, |j| {
            calls += 1;
            if j > 2.5 {
                Err("interrupted")
            } else {
                Ok(true)
            }
        });
        assert_eq!((stopped, calls), (Err("interrupted"), 3));
    }
}
