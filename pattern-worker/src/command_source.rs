//! Where a walk on command takes its command from (docs/walking.md, "Walking on command"): the
//! scenario's `[[command]]` script, looked up at each request's control time (a lockstep run is
//! deterministic), or the stack's walk-command service, the newest command `stack teleop`
//! published holding.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use robot_model::scenario::CONTROL_PERIOD_S;
use robot_model::walk_command::WalkCommand;
use shm_types::services::{self, PortError};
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
    /// A live source on the walk-command `service`.
    pub fn live(service: services::PubSub<WalkCommandMessage>) -> Result<Self, PortError> {
        let subscriber = service.subscriber_builder().create().map_err(PortError::from)?;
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
