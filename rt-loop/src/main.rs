//! `rt-loop`: the real-time control process. Started by `stack run`; see the crate documentation.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rt_loop::process::{self, RtLoopOptions};

/// Every heap allocation of the process is counted: the loop reports how many happened after
/// warm-up (`heap_allocations_in_loop`, expected 0).
#[global_allocator]
static ALLOCATOR: rt_support::CountingAllocator = rt_support::CountingAllocator;

/// The real-time control process of the HRP-4 stack.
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
    let options = RtLoopOptions { scenario: args.scenario, domain: args.domain, summary_out: args.summary_out };
    match process::run(&options) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: rt-loop: {e}");
            ExitCode::FAILURE
        }
    }
}
