//! QP instances from a folder (benchmark inputs the repository does not ship, one JSON object per
//! instance: `P`, `q`, `G`, `h`, optional `A`, `b`, and the reference `x_opt`, `obj_opt`), solved by the worker's
//! dual active-set solver (`pattern_worker::dual_qp`): per instance, the median solve time, the
//! objective error and the solution error, beside the reference timings of the folder's
//! `TIMINGS.md` when it has them.
//!
//! `cargo bench -p stack-benches --bench qp_folder [-- DIR]`; the folder defaults to
//! `$HRP4_QP_BENCH_DIR`, else the development machine's `bench/qp` beside the workspace
//! (`../shared`). Without a folder it says so and exits 0 (a fresh clone has none).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use pattern_worker::dual_qp::{DualQp, Problem, Status};
use serde_json::Value;

/// Timed solves per instance.
const SOLVES: usize = 200;

fn matrix(v: &Value, cols: usize) -> DMatrix<f64> {
    match v.as_array() {
        Some(rows) if !rows.is_empty() => {
            let data: Vec<f64> =
                rows.iter().flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap())).collect();
            DMatrix::from_row_slice(rows.len(), cols, &data)
        }
        _ => DMatrix::zeros(0, cols),
    }
}

fn vector(v: &Value) -> DVector<f64> {
    match v.as_array() {
        Some(a) => DVector::from_iterator(a.len(), a.iter().map(|x| x.as_f64().unwrap())),
        None => DVector::zeros(0),
    }
}

/// `instance -> [quadprog, daqp, clarabel]` median microseconds from TIMINGS.md's per-instance
/// table, when the folder has one.
fn reference_timings(dir: &Path) -> BTreeMap<String, Vec<String>> {
    let Ok(text) = std::fs::read_to_string(dir.join("TIMINGS.md")) else { return BTreeMap::new() };
    let mut out = BTreeMap::new();
    let mut columns: Vec<String> = vec![];
    for line in text.lines().filter(|l| l.starts_with('|')) {
        let cells: Vec<String> = line.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect();
        if cells.first().is_some_and(|c| c == "instance") {
            columns = cells.clone();
            continue;
        }
        if columns.is_empty() || !cells.first().is_some_and(|c| c.starts_with("LIPM")) {
            continue;
        }
        let pick =
            |name: &str| columns.iter().position(|c| c == name).and_then(|i| cells.get(i)).cloned().unwrap_or_default();
        out.insert(cells[0].clone(), vec![pick("quadprog"), pick("daqp"), pick("clarabel")]);
    }
    out
}

fn main() {
    let dir = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HRP4_QP_BENCH_DIR").map(PathBuf::from))
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/bench/qp"));
    let Ok(entries) = std::fs::read_dir(&dir) else {
        println!("qp_folder: no folder {} (set HRP4_QP_BENCH_DIR); nothing to do", dir.display());
        return;
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort_by_key(|p| {
        let name = p.file_stem().unwrap().to_string_lossy().to_string();
        let digits: String = name.chars().filter(char::is_ascii_digit).collect();
        (name.trim_end_matches(|c: char| c.is_ascii_digit()).to_string(), digits.parse::<u64>().unwrap_or(0))
    });
    let reference = reference_timings(&dir);
    println!(
        "qp_folder: {} ({} instances), dual active-set solver, median of {SOLVES} solves: cold, re-solve of the same instance (warm), re-solve after the previous instance (warm)",
        dir.display(),
        files.len()
    );
    println!(
        "{:<12} {:>4} {:>4} {:>10} {:>10} {:>10} {:>10} {:>10} {:>6} | reference (TIMINGS.md, via qpsolvers): quadprog / daqp / clarabel us",
        "instance", "n", "m", "cold [us]", "same [us]", "prev [us]", "obj err", "x err", "iters"
    );
    let mut problems = vec![];
    for path in &files {
        let text = std::fs::read_to_string(path).unwrap();
        let v: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let q = vector(&v["q"]);
        let n = q.len();
        let problem = Problem {
            p: matrix(&v["P"], n),
            q,
            a: matrix(&v["A"], n),
            b: vector(&v["b"]),
            g: matrix(&v["G"], n),
            h: vector(&v["h"]),
        };
        problems.push((v, problem));
    }
    let median_us = |times: &mut Vec<f64>| {
        times.sort_by(f64::total_cmp);
        times[times.len() / 2]
    };
    let mut medians = vec![];
    let (mut warm_same, mut warm_next) = (vec![], vec![]);
    for (index, (v, problem)) in problems.iter().enumerate() {
        let n = problem.q.len();
        let mut qp = DualQp::new(n, problem.b.len() + problem.h.len());
        let mut times = Vec::with_capacity(SOLVES);
        let mut status = Status::Optimal;
        for _ in 0..SOLVES {
            let start = Instant::now();
            status = qp.solve(problem);
            times.push(start.elapsed().as_nanos() as f64 * 1e-3);
        }
        let median = median_us(&mut times);
        medians.push(median);
        let iterations = qp.iterations;
        // Re-solve of the same instance: the factorisation and the optimal active set reused.
        times.clear();
        for _ in 0..SOLVES {
            let start = Instant::now();
            assert_eq!(qp.resolve(problem), Status::Optimal);
            times.push(start.elapsed().as_nanos() as f64 * 1e-3);
        }
        let same = median_us(&mut times);
        warm_same.push(same);
        // Re-solve from the folder's previous instance (the MPC's earlier tick).
        let next = if index > 0 && problems[index - 1].1.p == problem.p && problems[index - 1].1.g == problem.g {
            times.clear();
            for _ in 0..SOLVES {
                assert_eq!(qp.resolve(&problems[index - 1].1), Status::Optimal);
                let start = Instant::now();
                assert_eq!(qp.resolve(problem), Status::Optimal);
                times.push(start.elapsed().as_nanos() as f64 * 1e-3);
            }
            let t = median_us(&mut times);
            warm_next.push(t);
            format!("{t:>10.2}")
        } else {
            format!("{:>10}", "-")
        };
        let obj = problem.objective(&qp.x);
        let obj_err = v["obj_opt"].as_f64().map_or(f64::NAN, |o| (obj - o).abs());
        let x_err = match v["x_opt"].as_array() {
            Some(_) => (&qp.x - vector(&v["x_opt"])).amax(),
            None => f64::NAN,
        };
        let name = v["name"].as_str().unwrap_or_default().to_string();
        let refs = reference.get(&name).map(|r| r.join(" / ")).unwrap_or_else(|| "-".into());
        println!(
            "{name:<12} {n:>4} {:>4} {median:>10.2} {same:>10.2} {next} {obj_err:>10.1e} {x_err:>10.1e} {iterations:>6} | {refs}{}",
            problem.h.len() + problem.b.len(),
            if status == Status::Optimal { "" } else { "  NOT OPTIMAL" }
        );
    }
    for (label, times) in
        [("warm, same instance", &mut warm_same), ("warm, from the previous instance", &mut warm_next)]
    {
        if !times.is_empty() {
            let all = times.len();
            println!("{label}: median over instances {:.2} us ({all} instances)", median_us(times));
        }
    }
    if !medians.is_empty() {
        medians.sort_by(f64::total_cmp);
        println!(
            "median over instances {:.1} us (min {:.1}, max {:.1})",
            medians[medians.len() / 2],
            medians[0],
            medians[medians.len() - 1]
        );
    }
    daqp_reference(&dir);
}

/// DAQP's own C timers on the same folder, in the same session (`daqp_ref.py` beside the
/// instances; the interpreter is `$HRP4_QP_PYTHON`, else `python3`, with `daqp` and `numpy`).
fn daqp_reference(dir: &Path) {
    let script = dir.join("daqp_ref.py");
    if !script.exists() {
        return;
    }
    let python = std::env::var("HRP4_QP_PYTHON").unwrap_or_else(|_| "python3".into());
    match std::process::Command::new(&python).arg(&script).arg(dir).output() {
        Ok(out) if out.status.success() => {
            println!("DAQP, its own timers (setup + solve), this session:");
            print!("{}", String::from_utf8_lossy(&out.stdout));
        }
        _ => println!(
            "DAQP reference not run: {python} {} failed (python3 -m venv /tmp/qpref && /tmp/qpref/bin/pip install daqp numpy; HRP4_QP_PYTHON=/tmp/qpref/bin/python)",
            script.display()
        ),
    }
}
