//! The HAL's command side: the rt-loop's joint commands received, matched against the frame
//! they answer, and passed through the safety filter ([`SafetyFilter`]). In real time the newest
//! command of the period is applied; in lockstep the HAL waits for the answer to its frame.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use rt_support::signals;
use shm_types::{wake, HalStatus, JointCommand};

use crate::fault::HalFault;
use crate::process::HalSummary;
use crate::safety_filter::{SafetyFilter, Staleness, Verdict};

/// Wall time without a command after which the lockstep HAL reports that the rt-loop is not
/// answering (it keeps holding the last safe posture and waiting).
pub const LOCKSTEP_WATCHDOG: Duration = Duration::from_secs(2);

/// What waiting for the answer to a frame ended with (lockstep).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// The command answering the frame was applied.
    Applied,
    /// No answer within [`LOCKSTEP_WATCHDOG`]: the posture is held; the wait goes on when called
    /// again.
    WatchdogExpired,
    /// SIGINT or SIGTERM.
    Interrupted,
}

/// The command subscriber, its event, and the safety filter.
pub struct CommandIntake {
    subscriber: Subscriber<ipc::Service, JointCommand, ()>,
    listener: Listener<ipc::Service>,
    filter: SafetyFilter,
    /// `[safety] stale_command_cycles`.
    stale_cycles: u32,
    last_command_seen: Instant,
    watchdog_reported: bool,
}

impl CommandIntake {
    /// Commands from `subscriber` (woken by `listener`) through `filter`.
    pub fn new(
        subscriber: Subscriber<ipc::Service, JointCommand, ()>,
        listener: Listener<ipc::Service>,
        filter: SafetyFilter,
        stale_cycles: u32,
    ) -> Self {
        Self { subscriber, listener, filter, stale_cycles, last_command_seen: Instant::now(), watchdog_reported: false }
    }

    /// The joint targets to send to the backend [rad].
    pub fn output(&self) -> &[f64] {
        self.filter.output()
    }

    /// The period's newest command (real time), for frame `seq` at time `t` [s]: anything that is
    /// not the answer to the previous frame counts as out of order; a period without a command
    /// (once commands have started) counts as missed, and enough of them hold the posture.
    pub fn newest(&mut self, seq: u64, t: f64, summary: &mut HalSummary) {
        let mut newest: Option<JointCommand> = None;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            summary.commands_received += 1;
            newest = Some(*sample);
        }
        match newest {
            Some(cmd) => {
                if cmd.sensor_seq + 1 == seq {
                    summary.commands_matched += 1;
                } else {
                    summary.commands_out_of_order += 1;
                }
                self.apply(&cmd, t, summary);
            }
            // Commands are stale once they have started: the rt-loop's start-up (first frame,
            // set-up) is not a fault.
            None if summary.commands_received > 0 => {
                summary.commands_missed += 1;
                if self.filter.no_command() == Staleness::StartedHolding {
                    summary.faults.push(HalFault::CommandsStale { periods: self.stale_cycles, t });
                }
            }
            None => {}
        }
        if self.filter.holding() {
            summary.holding_periods += 1;
        }
    }

    /// Waits for the command answering frame `seq` at time `t` [s] (lockstep) and applies it.
    pub fn answer(&mut self, seq: u64, t: f64, summary: &mut HalSummary) -> Answer {
        loop {
            let mut answer: Option<JointCommand> = None;
            while let Ok(Some(sample)) = self.subscriber.receive() {
                summary.commands_received += 1;
                if sample.sensor_seq == seq {
                    answer = Some(*sample);
                } else {
                    summary.commands_out_of_order += 1;
                }
            }
            if let Some(cmd) = answer {
                summary.commands_matched += 1;
                self.apply(&cmd, t, summary);
                self.last_command_seen = Instant::now();
                self.watchdog_reported = false;
                return Answer::Applied;
            }
            if signals::termination_requested() {
                return Answer::Interrupted;
            }
            if !self.watchdog_reported && self.last_command_seen.elapsed() > LOCKSTEP_WATCHDOG {
                summary.commands_missed += 1;
                // Simulated time stands still in lockstep: the posture is held as it is.
                self.filter.hold();
                summary.faults.push(HalFault::NoLockstepCommand { seq, t, timeout_s: LOCKSTEP_WATCHDOG.as_secs() });
                self.watchdog_reported = true;
                return Answer::WatchdogExpired;
            }
            let _ = wake::wait(&self.listener, Duration::from_millis(50));
        }
    }

    /// Waits up to `timeout` for the rt-loop's last command (real time), so that it can answer
    /// the last frame before the HAL's ports go away.
    pub fn last(&mut self, timeout: Duration, summary: &mut HalSummary) {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            while let Ok(Some(sample)) = self.subscriber.receive() {
                summary.commands_received += 1;
                if sample.header.flags & JointCommand::FLAG_LAST != 0 {
                    summary.commands_matched += 1;
                    return;
                }
            }
            let _ = wake::wait(&self.listener, Duration::from_millis(5));
        }
    }

    /// The command side of the HAL's status.
    pub fn status(&self, status: &mut HalStatus, summary: &HalSummary) {
        status.holding = u32::from(self.filter.holding());
        status.commands_received = summary.commands_received;
        status.commands_out_of_order = summary.commands_out_of_order;
        status.commands_missed = summary.commands_missed;
    }

    fn apply(&mut self, cmd: &JointCommand, t: f64, summary: &mut HalSummary) {
        let count = (cmd.joint_count as usize).min(shm_types::MAX_JOINTS);
        let (verdict, staleness) = self.filter.command(&cmd.q[..count]);
        match verdict {
            Verdict::Passed => {}
            Verdict::Limited => summary.commands_limited += 1,
            Verdict::Rejected => summary.commands_rejected += 1,
        }
        if staleness == Staleness::Resumed {
            summary.faults.push(HalFault::CommandsResumed { t });
        }
    }
}
