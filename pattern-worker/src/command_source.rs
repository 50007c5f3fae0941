//! Where a walk on command takes its command from (docs/walking.md, "Walking on command"): the
//! scenario's `[[command]]` script, looked up at each request's control time (a lockstep run is
//! deterministic), or the stack's walk-command service, the newest command `stack teleop`
//! published holding.

use iceoryx2::node::Node;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use robot_model::scenario::{Scenario, CONTROL_PERIOD_S};
use robot_model::walk_command::WalkCommand;
use shm_types::services::{self, PortError, ServiceError};
use shm_types::WalkCommandMessage;

use crate::commanded_walk::{scripted, CommandInForce};

/// What the source received (a live one only).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SourceStats {
    /// Commands received.
    pub received: u64,
    /// Commands refused: another ABI, or a velocity that is not a number (the last one holds).
    pub rejected: u64,
}

/// Errors setting up a live source.
#[derive(Debug)]
pub enum SourceError {
    /// The service could not be opened.
    Service(ServiceError),
    /// Its subscriber could not be created.
    Port(PortError),
}

impl std::fmt::Display for SourceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Service(e) => write!(f, "{e}"),
            Self::Port(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for SourceError {}

/// The command source of a walk on command.
pub enum CommandSource {
    /// The scenario's `[[command]]` entries.
    Script(Vec<WalkCommand>),
    /// The walk-command service.
    Live {
        /// Keeps the service open.
        _service: services::PubSub<WalkCommandMessage>,
        /// Receives the commands.
        subscriber: Subscriber<ipc::Service, WalkCommandMessage, ()>,
        /// The newest command accepted: it holds until the next.
        newest: Option<CommandInForce>,
        /// What was received.
        stats: SourceStats,
    },
}

impl CommandSource {
    /// The source of `scenario` (`live_commands`, or its script) on `node`.
    pub fn of(scenario: &Scenario, node: &Node<ipc::Service>) -> Result<Self, SourceError> {
        if !scenario.live_commands {
            return Ok(Self::Script(scenario.command.clone()));
        }
        let service = services::walk_commands(node).map_err(SourceError::Service)?;
        let subscriber = service.subscriber_builder().create().map_err(|e| SourceError::Port(e.into()))?;
        Ok(Self::Live { _service: service, subscriber, newest: None, stats: SourceStats::default() })
    }

    /// Takes the commands that arrived (a live source).
    pub fn poll(&mut self) {
        let Self::Live { subscriber, newest, stats, .. } = self else { return };
        while let Ok(Some(sample)) = subscriber.receive() {
            stats.received += 1;
            if !sample.header.is_compatible() || sample.velocity.iter().any(|v| !v.is_finite()) {
                stats.rejected += 1;
                continue;
            }
            *newest = Some(CommandInForce { id: sample.header.seq, velocity: sample.velocity, stop: sample.is_stop() });
        }
    }

    /// The command in force for a request made at control cycle `cycle`.
    pub fn at(&self, cycle: u64) -> Option<CommandInForce> {
        match self {
            Self::Script(script) => scripted(script, cycle as f64 * CONTROL_PERIOD_S),
            Self::Live { newest, .. } => *newest,
        }
    }

    /// `"live"` or `"script"`, as the summary names it.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Script(_) => "script",
            Self::Live { .. } => "live",
        }
    }

    /// What a live source received (zeros for a script).
    pub fn stats(&self) -> SourceStats {
        match self {
            Self::Script(_) => SourceStats::default(),
            Self::Live { stats, .. } => *stats,
        }
    }
}
