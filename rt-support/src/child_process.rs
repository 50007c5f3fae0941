//! The command line every child process of the stack shares (`--scenario`, `--domain`,
//! `--summary-out`), and its `main`: run, report the error on stderr, exit non-zero.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Arguments of a child process, as `stack run` passes them.
#[derive(Debug, Clone, Parser)]
pub struct ChildArgs {
    /// Scenario file.
    #[arg(long)]
    pub scenario: PathBuf,
    /// iceoryx2 domain (resource prefix) of the stack.
    #[arg(long, default_value = "hrp4")]
    pub domain: String,
    /// Where to write the summary JSON on exit.
    #[arg(long)]
    pub summary_out: Option<PathBuf>,
}

/// Parses the arguments, runs `body`, and turns its error into a message on stderr and exit
/// code 1. `name` prefixes the message.
pub fn child_main<E: std::fmt::Display>(
    name: &'static str,
    about: &'static str,
    body: impl FnOnce(ChildArgs) -> Result<(), E>,
) -> ExitCode {
    use clap::CommandFactory;
    let matches = ChildArgs::command().name(name).about(about).get_matches();
    let args = <ChildArgs as clap::FromArgMatches>::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    match body(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {name}: {e}");
            ExitCode::FAILURE
        }
    }
}
