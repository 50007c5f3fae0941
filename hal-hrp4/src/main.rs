//! `hal-hrp4`: the HAL process. Started by `stack run`; see the crate documentation.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use hal_hrp4::process::{self, HalOptions};

/// The HAL process of the HRP-4 stack.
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
    let options = HalOptions { scenario: args.scenario, domain: args.domain, summary_out: args.summary_out };
    match process::run(&options) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: hal-hrp4: {e}");
            ExitCode::FAILURE
        }
    }
}
