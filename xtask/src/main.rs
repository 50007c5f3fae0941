//! Project tasks, run as `cargo xtask <task>` (the cargo-xtask convention): one command each for
//! what a fresh machine needs.
//!
//! * `demo [SCENARIO]`: build everything, then `stack run` the scenario (default
//!   `scenarios/stand.toml`).
//! * `test`: build every binary in release, then run every test in release (the end-to-end tests
//!   start the real processes, so the binaries must exist first).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

fn cargo(args: &[&str]) -> Result<(), String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    eprintln!("xtask: cargo {}", args.join(" "));
    let status =
        Command::new(cargo).args(args).current_dir(root()).status().map_err(|e| format!("cannot run cargo: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("cargo {} failed ({status})", args.join(" ")))
    }
}

fn build() -> Result<(), String> {
    cargo(&["build", "--release", "--workspace", "--bins"])
}

fn demo(scenario: Option<&str>) -> Result<(), String> {
    build()?;
    let scenario = scenario.unwrap_or("scenarios/stand.toml");
    let stack = root().join("target/release/stack");
    eprintln!("xtask: stack run {scenario}");
    let status = Command::new(stack)
        .args(["run", scenario, "--summary", "target/demo-summary.json"])
        .current_dir(root())
        .status()
        .map_err(|e| format!("cannot run stack: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("stack run {scenario} failed ({status})"))
    }
}

fn test() -> Result<(), String> {
    build()?;
    cargo(&["test", "--release", "--workspace"])
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("demo") => demo(args.get(1).map(String::as_str)),
        Some("test") => test(),
        Some("build") => build(),
        _ => Err("usage: cargo xtask <demo [SCENARIO] | test | build>".into()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: error: {e}");
            ExitCode::FAILURE
        }
    }
}
