//! Project tasks, run as `cargo xtask <task>` (the cargo-xtask convention): one command each for
//! what a fresh machine needs.
//!
//! * `setup`: check that libudev's development files are there (the gamepad of `stack teleop`),
//!   and fetch MuJoCo when missing (docs/design.md §7): the PyPI wheel `mujoco==3.17.0` ships
//!   `libmujoco.so.3.17.0` and its headers; it is downloaded with pip and extracted into the
//!   git-ignored `third_party/mujoco/` (`lib/`, `include/`), which `.cargo/config.toml` points
//!   `MUJOCO_DYNAMIC_LINK_DIR` at. Every other task runs it first.
//! * `demo [SCENARIO]`: build everything, then `stack run` the scenario and `stack render` its log (default
//!   `scenarios/walking/walk_forward_lmpc.toml`, the 2 m walk).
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

/// MuJoCo version the `mujoco-rs` crate is built for.
const MUJOCO_VERSION: &str = "3.17.0";

fn mujoco_dir() -> PathBuf {
    root().join("third_party/mujoco")
}

fn setup() -> Result<(), String> {
    // `stack teleop`'s gamepad (gilrs) links libudev: say so before the build fails deep in it.
    let udev = Command::new("pkg-config").args(["--exists", "libudev"]).status();
    if !udev.is_ok_and(|s| s.success()) {
        return Err("libudev's development files are missing (pkg-config finds no `libudev`): \
                    install them, e.g. `apt-get install libudev-dev pkg-config`"
            .into());
    }
    let dir = mujoco_dir();
    let lib = dir.join("lib");
    let versioned = lib.join(format!("libmujoco.so.{MUJOCO_VERSION}"));
    if versioned.is_file() && lib.join("libmujoco.so").exists() && dir.join("include/mujoco/mujoco.h").is_file() {
        return Ok(());
    }
    let download = root().join("target/mujoco-wheel");
    let _ = std::fs::remove_dir_all(&download);
    std::fs::create_dir_all(&download).map_err(|e| format!("{}: {e}", download.display()))?;
    eprintln!("xtask: fetching MuJoCo {MUJOCO_VERSION} (PyPI wheel mujoco=={MUJOCO_VERSION})");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let status = Command::new(&python)
        .args(["-m", "pip", "download", "--no-deps", "--only-binary=:all:", "--dest"])
        .arg(&download)
        .arg(format!("mujoco=={MUJOCO_VERSION}"))
        .status()
        .map_err(|e| format!("cannot run {python} -m pip: {e}"))?;
    if !status.success() {
        return Err(format!("pip download mujoco=={MUJOCO_VERSION} failed ({status})"));
    }
    // Extract the library and the headers with Python's zipfile (pip implies Python).
    let script = r#"
import os, sys, zipfile, glob
download, dest, version = sys.argv[1], sys.argv[2], sys.argv[3]
wheels = glob.glob(os.path.join(download, "mujoco-*.whl"))
if len(wheels) != 1:
    sys.exit(f"expected one mujoco wheel in {download}, found {wheels}")
lib = os.path.join(dest, "lib")
os.makedirs(lib, exist_ok=True)
with zipfile.ZipFile(wheels[0]) as z:
    for name in z.namelist():
        if name == f"mujoco/libmujoco.so.{version}":
            with open(os.path.join(lib, f"libmujoco.so.{version}"), "wb") as out:
                out.write(z.read(name))
        elif name.startswith("mujoco/include/") and not name.endswith("/"):
            path = os.path.join(dest, name[len("mujoco/"):])
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "wb") as out:
                out.write(z.read(name))
link = os.path.join(lib, "libmujoco.so")
if os.path.lexists(link):
    os.remove(link)
os.symlink(f"libmujoco.so.{version}", link)
"#;
    let status = Command::new(&python)
        .args(["-c", script])
        .arg(&download)
        .arg(&dir)
        .arg(MUJOCO_VERSION)
        .status()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if !status.success() || !versioned.is_file() {
        return Err(format!("extracting MuJoCo into {} failed", dir.display()));
    }
    eprintln!("xtask: MuJoCo {MUJOCO_VERSION} in {}", dir.display());
    Ok(())
}

/// The Python reader of the MCAP project, which the logger's round-trip test reads the files
/// with (the "standard mcap tools" check).
fn setup_python_mcap() -> Result<(), String> {
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let present = Command::new(&python)
        .args(["-c", "import mcap, zstandard, mcap_protobuf.decoder"])
        .status()
        .is_ok_and(|s| s.success());
    if present {
        return Ok(());
    }
    eprintln!("xtask: installing the Python mcap reader (mcap==1.6.0, zstandard, mcap-protobuf-support==0.6.0)");
    let status = Command::new(&python)
        .args(["-m", "pip", "install", "--quiet", "mcap==1.6.0", "zstandard", "mcap-protobuf-support==0.6.0"])
        .status()
        .map_err(|e| format!("cannot run {python} -m pip: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("pip install mcap failed ({status})"))
    }
}

fn build() -> Result<(), String> {
    setup()?;
    // `--lib` too: the mock iob library (a cdylib) is loaded by the iob tests at run time.
    cargo(&["build", "--release", "--workspace", "--bins", "--lib"])
}

fn demo(scenario: Option<&str>) -> Result<(), String> {
    // `build` runs `setup` first.
    build()?;
    let scenario = scenario.unwrap_or("scenarios/walking/walk_forward_lmpc.toml");
    let stack = root().join("target/release/stack");
    eprintln!("xtask: stack run {scenario}");
    let status = Command::new(stack)
        .args(["run", scenario, "--summary", "target/demo-summary.json", "--log", "target/demo.mcap"])
        .current_dir(root())
        .status()
        .map_err(|e| format!("cannot run stack: {e}"))?;
    if !status.success() {
        return Err(format!("stack run {scenario} failed ({status})"));
    }
    // The animation of the run, from its log.
    let status = Command::new(root().join("target/release/stack"))
        .args(["render", "target/demo.mcap", "--out", "target/demo.gif"])
        .current_dir(root())
        .status()
        .map_err(|e| format!("cannot run stack: {e}"))?;
    if status.success() {
        eprintln!("xtask: the animation is target/demo.gif; the log target/demo.mcap opens in Foxglove with docs/foxglove/layout.json");
        Ok(())
    } else {
        Err(format!("stack render target/demo.mcap failed ({status})"))
    }
}

/// What the stack and its tests leave in `/tmp` and `/dev/shm`: the tests' directories
/// (`hrp4-e2e-*`), the supervisor's run directories (`hrp4-stack-*`), `stack bench`'s and
/// `stack push-limit`'s scenario directories (`hrp4-bench-*`, `hrp4-push-limit-*`), iceoryx2's
/// files (`/tmp/iceoryx2`) and shared memory.
fn leftovers() -> std::collections::BTreeSet<std::path::PathBuf> {
    let mut out = std::collections::BTreeSet::new();
    let tmp = std::env::temp_dir();
    let mut scan = |dir: &Path, keep: &dyn Fn(&str) -> bool| {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                if keep(&e.file_name().to_string_lossy()) {
                    out.insert(e.path());
                }
            }
        }
    };
    scan(&tmp, &|n| ["hrp4-e2e-", "hrp4-stack-", "hrp4-bench-", "hrp4-push-limit-"].iter().any(|p| n.starts_with(p)));
    scan(Path::new("/dev/shm"), &|_| true);
    for sub in ["nodes", "services"] {
        scan(&tmp.join("iceoryx2").join(sub), &|_| true);
    }
    out
}

fn test() -> Result<(), String> {
    build()?;
    setup_python_mcap()?;
    let before = leftovers();
    cargo(&["test", "--release", "--workspace"])?;
    let left: Vec<_> = leftovers().difference(&before).cloned().collect();
    if left.is_empty() {
        eprintln!("xtask: the tests left nothing in /tmp or /dev/shm");
        Ok(())
    } else {
        Err(format!(
            "the tests left {} file(s) behind: {}",
            left.len(),
            left.iter().take(20).map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        ))
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("demo") => demo(args.get(1).map(String::as_str)),
        Some("test") => test(),
        Some("build") => build(),
        Some("setup") => setup(),
        _ => Err("usage: cargo xtask <setup | build | demo [SCENARIO] | test>".into()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: error: {e}");
            ExitCode::FAILURE
        }
    }
}
