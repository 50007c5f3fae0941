//! The HAL's faults, typed: what a backend found on the hardware (or a simulation injected), what
//! the HAL's loop saw of the commands, and the sensor faults a scenario injects. The summary lists
//! their texts ([`std::fmt::Display`]), so that tests can match variants and fields.

use std::fmt;

use crate::backend::BackendError;

/// What the robot's status polling found on one joint.
#[derive(Debug, Clone, PartialEq)]
pub enum HardwareFault {
    /// A servo alarm: the driver's alarm bits.
    ServoAlarm(i32),
    /// The joint's power is off.
    PowerOff,
    /// The driver is hotter than the configured limit.
    DriverTemperature {
        /// Temperature read [deg C].
        celsius: u8,
        /// The limit, `[iob] max_driver_temperature` [deg C].
        max: f64,
    },
}

impl fmt::Display for HardwareFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ServoAlarm(bits) => write!(f, "servo alarm {}", crate::iob::alarm_names(*bits)),
            Self::PowerOff => write!(f, "power off"),
            Self::DriverTemperature { celsius, max } => {
                write!(f, "driver temperature {celsius} deg C above {max} deg C")
            }
        }
    }
}

/// A sensor fault a scenario injects (`[faults]`), after the backend.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InjectedSensorFault {
    /// The stream frozen (the same frame repeated) for `seconds`.
    Frozen {
        /// Duration [s].
        seconds: f64,
    },
    /// NaN joint angles and vertical force in `frames` frames.
    NotANumber {
        /// Frames corrupted.
        frames: u64,
    },
    /// Spikes (a left-foot force, a knee angle) in `frames` frames.
    Spikes {
        /// Frames corrupted.
        frames: u64,
        /// The left foot's vertical force [N].
        force: f64,
    },
    /// `frames` old frames published again, out of sequence.
    Replayed {
        /// Frames replayed.
        frames: usize,
    },
}

/// Something that went wrong during a HAL run; `t` is the backend's time [s].
#[derive(Debug, Clone, PartialEq)]
pub enum HalFault {
    /// The simulated servos' alarm of `[faults] servo_alarm_at`.
    ServoAlarmInjected {
        /// When [s].
        t: f64,
    },
    /// A hardware fault the robot reported on an iob joint.
    Hardware {
        /// What was found.
        fault: HardwareFault,
        /// The iob joint id.
        joint: usize,
        /// The model's joint name (empty for an iob joint the model does not have).
        name: String,
        /// When [s].
        t: f64,
    },
    /// `wait_for_iob_signal` did not return the configured success value (reported once).
    SignalMissed {
        /// `[iob] signal_success`.
        expected: i32,
        /// When [s].
        t: f64,
    },
    /// Stopping the backend failed (the robot's library refused to unlock or close).
    StopFailed(BackendError),
    /// Commands came again after the safety filter had held the posture.
    CommandsResumed {
        /// When [s].
        t: f64,
    },
    /// No command for `periods` periods in real time: the last safe posture is held.
    CommandsStale {
        /// `[safety] stale_command_cycles`.
        periods: u32,
        /// When [s].
        t: f64,
    },
    /// In lockstep, no command answered frame `seq` within `timeout_s` of wall time.
    NoLockstepCommand {
        /// The frame.
        seq: u64,
        /// Its time [s].
        t: f64,
        /// The wall-time watchdog [s].
        timeout_s: u64,
    },
    /// The supervisor died while the robot's HAL ran: it holds the posture to the end of the run.
    SupervisorDied {
        /// When [s].
        t: f64,
    },
    /// A scenario's sensor fault started.
    Injected {
        /// Which.
        fault: InjectedSensorFault,
        /// When [s].
        t: f64,
    },
    /// Sensor frames that could not be published (the shared-memory loan or send failed).
    SensorPublishFailed {
        /// How many.
        frames: u64,
    },
}

impl fmt::Display for HalFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ServoAlarmInjected { t } => write!(f, "hal: servo alarm at t={t:.3} s (injected)"),
            Self::Hardware { fault, joint, name, t } if name.is_empty() => {
                write!(f, "hal: {fault} on iob joint {joint} at t={t:.3} s")
            }
            Self::Hardware { fault, joint, name, t } => {
                write!(f, "hal: {fault} on iob joint {joint} ({name}) at t={t:.3} s")
            }
            Self::SignalMissed { expected, t } => {
                write!(f, "hal: wait_for_iob_signal did not return {expected} at t={t:.3} s")
            }
            Self::StopFailed(e) => write!(f, "hal: stopping the backend failed: {e}"),
            Self::CommandsResumed { t } => write!(f, "hal: commands resumed at t={t:.3} s"),
            Self::CommandsStale { periods, t } => {
                write!(f, "hal: no command for {periods} periods at t={t:.3} s; holding the last safe posture")
            }
            Self::NoLockstepCommand { seq, t, timeout_s } => write!(
                f,
                "hal: no command for frame {seq} (t={t:.3} s) within {timeout_s} s; holding the last safe posture"
            ),
            Self::SupervisorDied { t } => write!(
                f,
                "hal: the supervisor died at t={t:.3} s; holding the last safe posture to the end of the run \
                 (SIGINT or SIGTERM to stop)"
            ),
            Self::Injected { fault, t } => match fault {
                InjectedSensorFault::Frozen { seconds } => {
                    write!(f, "sensor stream frozen at t={t:.3} s for {seconds} s (injected)")
                }
                InjectedSensorFault::NotANumber { frames } => {
                    write!(f, "NaN in {frames} sensor frames from t={t:.3} s (injected)")
                }
                InjectedSensorFault::Spikes { frames, force } => write!(
                    f,
                    "spikes in {frames} sensor frames from t={t:.3} s (left F/T {force:.0} N, knee +0.5 rad; injected)"
                ),
                InjectedSensorFault::Replayed { frames } => {
                    write!(f, "{frames} old sensor frames published again, out of sequence, at t={t:.3} s (injected)")
                }
            },
            Self::SensorPublishFailed { frames } => {
                write!(f, "hal: {frames} sensor frames could not be published (shared-memory loan or send failed)")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_texts_are_those_the_summary_prints() {
        let hw =
            |name: &str| HalFault::Hardware { fault: HardwareFault::PowerOff, joint: 3, name: name.into(), t: 1.25 };
        assert_eq!(hw("R_KNEE_P").to_string(), "hal: power off on iob joint 3 (R_KNEE_P) at t=1.250 s");
        assert_eq!(hw("").to_string(), "hal: power off on iob joint 3 at t=1.250 s");
        let hot = HardwareFault::DriverTemperature { celsius: 81, max: 80.0 };
        assert_eq!(hot.to_string(), "driver temperature 81 deg C above 80 deg C");
        assert_eq!(
            HalFault::CommandsStale { periods: 4, t: 2.0 }.to_string(),
            "hal: no command for 4 periods at t=2.000 s; holding the last safe posture"
        );
        assert_eq!(
            HalFault::Injected { fault: InjectedSensorFault::Spikes { frames: 3, force: 7654.4 }, t: 0.5 }.to_string(),
            "spikes in 3 sensor frames from t=0.500 s (left F/T 7654 N, knee +0.5 rad; injected)"
        );
        assert_eq!(
            HalFault::Injected { fault: InjectedSensorFault::Frozen { seconds: 0.5 }, t: 3.0 }.to_string(),
            "sensor stream frozen at t=3.000 s for 0.5 s (injected)"
        );
    }
}
