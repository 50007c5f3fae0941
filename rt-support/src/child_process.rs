//! The command line every child process of the stack shares (`--scenario`, `--domain`,
//! `--summary-out`), the errors they share ([`ChildError`]), the summary they write, and their
//! `main`: run, report the error on stderr, exit non-zero.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use robot_model::ConfigError;
use shm_types::services::{PortError, ServiceError};

/// Why a child process of the stack stopped with an error: what every child can meet (its
/// configuration, shared memory, its ports, its summary file) and its own errors `E`.
#[derive(Debug)]
pub enum ChildError<E> {
    /// The scenario or the robot configuration is invalid.
    Config(ConfigError),
    /// The domain, the node or a service could not be opened.
    Service(ServiceError),
    /// A port could not be created (iceoryx2's own error).
    Port(PortError),
    /// The summary could not be written: its path and the error.
    Summary(PathBuf, std::io::Error),
    /// The process's own error.
    Own(E),
}

impl<E: fmt::Display> fmt::Display for ChildError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => write!(f, "{e}"),
            Self::Service(e) => write!(f, "{e}"),
            Self::Port(e) => write!(f, "{e}"),
            Self::Summary(path, e) => write!(f, "cannot write summary: {}: {e}", path.display()),
            Self::Own(e) => write!(f, "{e}"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> std::error::Error for ChildError<E> {}

impl<E> From<ConfigError> for ChildError<E> {
    fn from(e: ConfigError) -> Self {
        Self::Config(e)
    }
}

impl<E> From<ServiceError> for ChildError<E> {
    fn from(e: ServiceError) -> Self {
        Self::Service(e)
    }
}

impl<E> From<PortError> for ChildError<E> {
    fn from(e: PortError) -> Self {
        Self::Port(e)
    }
}

macro_rules! port_error_from {
    ($($t:ty),*) => {$(
        impl<E> From<$t> for ChildError<E> {
            fn from(e: $t) -> Self {
                Self::Port(e.into())
            }
        }
    )*};
}

port_error_from!(
    iceoryx2::port::publisher::PublisherCreateError,
    iceoryx2::port::subscriber::SubscriberCreateError,
    iceoryx2::port::notifier::NotifierCreateError,
    iceoryx2::port::listener::ListenerCreateError
);

/// Writes `summary` as pretty JSON to the `--summary-out` of `args` (atomically: a reader never
/// sees half a file), if there is one.
pub fn write_summary<T: serde::Serialize, E>(args: &ChildArgs, summary: &T) -> Result<(), ChildError<E>> {
    let Some(path) = &args.summary_out else { return Ok(()) };
    let bytes =
        serde_json::to_vec_pretty(summary).map_err(|e| ChildError::Summary(path.clone(), std::io::Error::other(e)))?;
    crate::fs::write_atomically(path, &bytes).map_err(|e| ChildError::Summary(path.clone(), e))
}

/// Serialises typed faults as their texts, the `faults` of every child's summary (`#[serde(
/// serialize_with = "rt_support::child_process::serialize_texts")]`).
pub fn serialize_texts<S: serde::Serializer, T: fmt::Display>(faults: &[T], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(faults.iter().map(ToString::to_string))
}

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

/// The process's parent when it started (the supervisor, for a child of `stack run`).
pub fn parent() -> i32 {
    // SAFETY: getppid(2) has no preconditions.
    unsafe { libc::getppid() }
}

/// What a child whose supervisor died (`parent()` no longer the one it started with) does on its
/// way out, since no supervisor will: removes its summary (nobody reads it) and the run directory
/// holding it once that is empty (the last child to leave removes it), then calls `release`
/// with the domain (the caller's: removing the domain's stale nodes and, with no node left, its
/// management segment).
pub fn leave_orphaned_run(started_under: i32, summary: Option<&Path>, domain: &str, release: fn(&str)) {
    if parent() == started_under {
        return;
    }
    if let Some(path) = summary {
        let _ = std::fs::remove_file(path);
        if let Some(dir) =
            path.parent().filter(|d| d.file_name().is_some_and(|n| n.to_string_lossy().starts_with(RUN_DIR_PREFIX)))
        {
            let _ = std::fs::remove_dir(dir);
        }
    }
    release(domain);
}

/// The prefix of the supervisor's run directories in the temporary directory.
pub const RUN_DIR_PREFIX: &str = "hrp4-stack-";

/// Parses the arguments, runs `body`, and turns its error into a message on stderr and exit
/// code 1. `name` prefixes the message. If the supervisor died meanwhile, cleans up after the run
/// ([`leave_orphaned_run`] with `release`).
pub fn child_main<E: std::fmt::Display>(
    name: &'static str,
    about: &'static str,
    release: fn(&str),
    body: impl FnOnce(ChildArgs) -> Result<(), E>,
) -> ExitCode {
    use clap::CommandFactory;
    let started_under = parent();
    let matches = ChildArgs::command().name(name).about(about).get_matches();
    let args = <ChildArgs as clap::FromArgMatches>::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let (summary, domain) = (args.summary_out.clone(), args.domain.clone());
    let code = match body(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {name}: {e}");
            ExitCode::FAILURE
        }
    };
    leave_orphaned_run(started_under, summary.as_deref(), &domain, release);
    code
}
