//! The rt-loop's faults, typed: each stage reports its own at the end of the run
//! ([`rt_support::component::Component::stop`]), and the summary lists their texts
//! ([`std::fmt::Display`]), so that tests can match variants and fields.

use std::fmt;

use crate::walk_supervisor::WalkFault;

/// A message the rt-loop could not publish.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    /// The joint command.
    Command,
    /// The plan request.
    PlanRequest,
    /// The telemetry sample.
    Telemetry,
}

/// Something that went wrong during a run.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    /// In lockstep the worker did not answer a due request within the wait, `count` times.
    WorkerTimeouts {
        /// How many times.
        count: u64,
    },
    /// The loop did not run for `periods` periods (real time).
    Stall {
        /// Periods without a cycle.
        periods: u64,
        /// Its length [ms].
        ms: f64,
        /// Time stamp of the frame the loop resumed on [s].
        before_s: f64,
    },
    /// Stalls beyond those listed.
    MoreStalls {
        /// How many.
        count: u64,
    },
    /// Messages that could not be published.
    PublishFailed {
        /// Which.
        message: Message,
        /// How many.
        count: u64,
    },
    /// No sensor frame for `seconds`: the loop stopped.
    SensorTimeout {
        /// The timeout [s].
        seconds: u64,
    },
    /// The watchdog latched safe mode.
    SafeMode {
        /// When [s].
        at_s: f64,
        /// Consecutive faulty cycles.
        streak: u32,
        /// The last fault's description.
        cause: &'static str,
    },
    /// Frames rejected as non-finite or of another ABI.
    NonFiniteFrames {
        /// How many.
        count: u64,
    },
    /// Frames rejected as implausible (spikes).
    ImplausibleFrames {
        /// How many.
        count: u64,
    },
    /// Frames bit-identical to their predecessors.
    FrozenFrames {
        /// How many.
        count: u64,
    },
    /// Frames not newer than the last one, ignored.
    OutOfOrderFrames {
        /// How many.
        count: u64,
    },
    /// The walk's faults.
    Walk(WalkFault),
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::WorkerTimeouts { count } => {
                write!(f, "rt-loop: the worker did not answer in time {count} times (lockstep)")
            }
            Self::Stall { periods, ms, before_s } => {
                write!(f, "rt-loop: stalled {periods} periods ({ms:.1} ms) before t={before_s:.3} s; counted as deadline misses")
            }
            Self::MoreStalls { count } => write!(f, "rt-loop: {count} more stalls"),
            Self::PublishFailed { message, count } => {
                let what = match message {
                    Message::Command => "joint commands",
                    Message::PlanRequest => "plan requests",
                    Message::Telemetry => "telemetry samples",
                };
                write!(f, "rt-loop: {count} {what} could not be published (shared-memory loan or send failed)")
            }
            Self::SensorTimeout { seconds } => write!(f, "rt-loop: no sensor frame for {seconds} s; stopped"),
            Self::SafeMode { at_s, streak, cause } => write!(
                f,
                "rt-loop: safe mode at t={at_s:.3} s after {streak} consecutive faulty sensor cycles (last: {cause}); \
                 preview no longer followed, balancing over the current support"
            ),
            Self::NonFiniteFrames { count } => {
                write!(f, "rt-loop: {count} sensor frames rejected (non-finite or wrong ABI); last command held")
            }
            Self::ImplausibleFrames { count } => {
                write!(f, "rt-loop: {count} sensor frames rejected as implausible (spikes); last command held")
            }
            Self::FrozenFrames { count } => {
                write!(f, "rt-loop: sensor stream frozen: {count} frames bit-identical to their predecessors, not used")
            }
            Self::OutOfOrderFrames { count } => {
                write!(f, "rt-loop: {count} sensor frames out of sequence (not newer than the last) ignored")
            }
            Self::Walk(fault) => write!(f, "{fault}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_texts_are_the_summarys() {
        // The summary's texts, which the end-to-end tests and users' scripts read.
        let safe = Fault::SafeMode { at_s: 1.53, streak: 5, cause: "a frozen sensor stream" };
        assert_eq!(
            safe.to_string(),
            "rt-loop: safe mode at t=1.530 s after 5 consecutive faulty sensor cycles (last: a frozen sensor stream); \
             preview no longer followed, balancing over the current support"
        );
        let publish = Fault::PublishFailed { message: Message::PlanRequest, count: 3 };
        assert_eq!(
            publish.to_string(),
            "rt-loop: 3 plan requests could not be published (shared-memory loan or send failed)"
        );
        let stall = Fault::Stall { periods: 4, ms: 21.04, before_s: 2.0 };
        assert_eq!(
            stall.to_string(),
            "rt-loop: stalled 4 periods (21.0 ms) before t=2.000 s; counted as deadline misses"
        );
    }
}
