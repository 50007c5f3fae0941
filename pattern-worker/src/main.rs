//! `pattern-worker`: the walking-pattern process. Started by `stack run`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use pattern_worker::process::{self, WorkerOptions};

/// The walking-pattern worker of the HRP-4 stack.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Scenario file.
    #[arg(long)]
    scenario: PathBuf,
    /// iceoryx2 domain of the stack.
    #[arg(long, default_value = shm_types::services::DEFAULT_DOMAIN)]
    domain: String,
    /// Where to write the summary JSON.
    #[arg(long)]
    summary_out: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let options = WorkerOptions { scenario: args.scenario, domain: args.domain, summary_out: args.summary_out };
    match process::run(&options) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: pattern-worker: {e}");
            ExitCode::FAILURE
        }
    }
}
