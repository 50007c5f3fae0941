//! The first stage of the rt-loop's cycle: wait for the newest sensor frame, by the HAL's
//! notification or the loop's own clock, count what the wait missed, and check the frame with
//! the sensor watchdog (docs/design.md §4, §7).

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use robot_model::scenario::{Clock, CONTROL_PERIOD_NS};
use rt_support::{clock, component::Component, signals};
use shm_types::{wake, SensorFrame, Telemetry};

use crate::fault::Fault;
use crate::process::StopReason;
use crate::sensor_watchdog::{FrameCheck, SensorWatchdog};
use crate::stats::RunStats;

/// Wall time without a sensor frame after which the rt-loop gives up on the HAL.
pub const SENSOR_TIMEOUT: Duration = Duration::from_secs(3);
/// Shortest wait for a sensor frame [ns] (a miss was just counted, or is due).
const MIN_WAIT_NS: u64 = 50_000;

/// A frame to process this cycle, and how it came.
#[derive(Debug, Clone, Copy)]
pub struct Woken {
    /// When the loop woke with the frame [ns, monotonic].
    pub t_wake: u64,
    /// Wake-up latency [ns]: after the deadline (own clock) or after the HAL published (HAL clock).
    pub wake_latency: u64,
    /// From the HAL's publication to the wake-up [ns].
    pub hal_to_rt: u64,
    /// Whether the watchdog accepted the frame.
    pub valid: bool,
    /// Whether the watchdog latched safe mode with this frame or the frames missing before it.
    pub entered_safe_mode: bool,
}

/// How the wait for the first frame ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FirstFrame {
    /// A usable frame came; the first cycle processes it.
    Received,
    /// A termination signal came first.
    Signal,
    /// Nothing usable within [`SENSOR_TIMEOUT`].
    TimedOut,
}

/// What a cycle's wait gave.
#[derive(Debug, Clone, Copy)]
pub enum Intake {
    /// A frame to process.
    Frame(Woken),
    /// No frame yet: wait again.
    Retry,
    /// The loop ends.
    Stop(StopReason),
}

/// The sensor stream's subscriber and everything the wait keeps between cycles.
pub struct SensorIntake {
    subscriber: Subscriber<ipc::Service, SensorFrame, ()>,
    listener: Listener<ipc::Service>,
    clock: Clock,
    lockstep: bool,
    period_ns: u64,
    frame: SensorFrame,
    /// The first frame is processed in the first cycle.
    have_frame: bool,
    last_seq: u64,
    next_deadline: u64,
    last_frame_wall: u64,
    miss_window_start: u64,
    /// Deadline misses the clock counted while waiting for the current frame (real time).
    missed_in_wait: u64,
    last_wake: Option<Woken>,
    watchdog: SensorWatchdog,
    safe_mode_at: Option<f64>,
    timed_out: bool,
}

impl SensorIntake {
    /// The intake over the process's sensor ports, with the loop's clock and the watchdog that
    /// checks every frame.
    pub fn new(
        subscriber: Subscriber<ipc::Service, SensorFrame, ()>,
        listener: Listener<ipc::Service>,
        clock: Clock,
        lockstep: bool,
        watchdog: SensorWatchdog,
    ) -> Self {
        Self {
            subscriber,
            listener,
            clock,
            lockstep,
            period_ns: CONTROL_PERIOD_NS,
            frame: SensorFrame::zeroed(),
            have_frame: false,
            last_seq: 0,
            next_deadline: 0,
            last_frame_wall: 0,
            miss_window_start: 0,
            missed_in_wait: 0,
            last_wake: None,
            watchdog,
            safe_mode_at: None,
            timed_out: false,
        }
    }

    /// Waits (up to [`SENSOR_TIMEOUT`]) for the first frame that has this ABI, finite values and
    /// `joint_count` joints; it is processed in the first cycle.
    pub fn first_frame(&mut self, joint_count: usize) -> FirstFrame {
        let wait_start = clock::monotonic_ns();
        loop {
            if let Ok(Some(sample)) = self.subscriber.receive() {
                if sample.header.is_compatible() && sample.is_finite() && sample.joint_count as usize == joint_count {
                    self.frame = *sample;
                    self.have_frame = true;
                    return FirstFrame::Received;
                }
            }
            if signals::termination_requested() {
                return FirstFrame::Signal;
            }
            if clock::monotonic_ns() - wait_start > SENSOR_TIMEOUT.as_nanos() as u64 {
                return FirstFrame::TimedOut;
            }
            let _ = wake::wait(&self.listener, Duration::from_millis(10));
        }
    }

    /// The newest frame (the first one before the loop).
    pub fn frame(&self) -> &SensorFrame {
        &self.frame
    }

    /// Whether the watchdog holds the loop in safe mode.
    pub fn safe_mode(&self) -> bool {
        self.watchdog.safe_mode
    }

    /// Waits for the HAL's notification and takes the newest frame.
    fn wait_hal_clock(&mut self, stats: &mut RunStats) {
        // Two system calls per frame (`ppoll`, `recvfrom`: shm_types::wake), the wait first: a
        // frame already there has its notification pending (or about to be: the HAL publishes,
        // then notifies), so the wait returns at once. Reading first raced the HAL between its
        // publish and its notify: the frame was read, the notification not yet sent, so taking
        // it failed (`EAGAIN`) and it ended a later wait early.
        while !self.have_frame {
            if signals::termination_requested() {
                break;
            }
            let now = clock::monotonic_ns();
            if now - self.last_frame_wall > SENSOR_TIMEOUT.as_nanos() as u64 {
                break;
            }
            // Real time: a frame missing for 1.5 periods is a deadline miss and a sensor fault.
            if !self.lockstep && now - self.miss_window_start > self.period_ns * 3 / 2 {
                stats.deadline_misses += 1;
                self.missed_in_wait += 1;
                self.miss_window_start = now;
                self.watchdog.missing_frames(1);
            }
            // Until the frame comes or would be a miss: one wait per frame on time.
            let miss_at = self.miss_window_start + self.period_ns * 3 / 2 + 1;
            let timeout = miss_at.saturating_sub(now).max(MIN_WAIT_NS);
            let _ = wake::wait(&self.listener, Duration::from_nanos(timeout));
            self.receive(stats);
        }
    }

    /// Sleeps to the loop's own deadline and takes the newest frame; returns the wake latency.
    fn wait_own_clock(&mut self, stats: &mut RunStats) -> u64 {
        clock::sleep_until_ns(self.next_deadline);
        let wake_latency = clock::monotonic_ns().saturating_sub(self.next_deadline);
        self.next_deadline += self.period_ns;
        // Woken a period or more late (the process was stopped or starved): those periods are
        // missed, and the clock skips them instead of catching up.
        if !self.lockstep && wake_latency >= self.period_ns {
            let skipped = wake_latency / self.period_ns;
            self.next_deadline += skipped * self.period_ns;
            stats.resumed_after(self.frame.header.stamp_ns as f64 * 1e-9, wake_latency + self.period_ns, skipped, 0);
        }
        // The HAL notifies every frame; this clock does not wait for it, so drain it.
        let _ = wake::take(&self.listener);
        self.receive(stats);
        if !self.have_frame && clock::monotonic_ns() - self.last_frame_wall > self.period_ns * 3 / 2 {
            stats.deadline_misses += 1;
            self.watchdog.missing_frames(1);
        }
        wake_latency
    }

    /// Takes every frame newer than the last one processed.
    fn receive(&mut self, stats: &mut RunStats) {
        while let Ok(Some(sample)) = self.subscriber.receive() {
            if sample.header.seq <= self.last_seq {
                stats.out_of_order_frames += 1;
                continue;
            }
            self.frame = *sample;
            self.have_frame = true;
        }
    }
}

impl Component<Telemetry, RunStats> for SensorIntake {
    /// The cycle's number and the run's statistics.
    type Input<'a> = (u64, &'a mut RunStats);
    type Output = Intake;

    fn start(&mut self) {
        let now = clock::monotonic_ns();
        self.next_deadline = now + self.period_ns;
        self.last_frame_wall = now;
        self.miss_window_start = now;
    }

    fn process(&mut self, (cycle, stats): (u64, &mut RunStats)) -> Intake {
        let mut wake_latency = match self.clock {
            Clock::Hal => {
                self.wait_hal_clock(stats);
                0
            }
            Clock::Own => self.wait_own_clock(stats),
        };
        if signals::termination_requested() {
            return Intake::Stop(StopReason::Signal);
        }
        let t_wake = clock::monotonic_ns();
        if !self.have_frame {
            if t_wake - self.last_frame_wall > SENSOR_TIMEOUT.as_nanos() as u64 {
                self.timed_out = true;
                return Intake::Stop(StopReason::SensorTimeout);
            }
            return Intake::Retry;
        }
        self.have_frame = false;
        let frame = &self.frame;
        // Frames published since the last one processed and never processed.
        let skipped = if self.last_seq == 0 { 0 } else { frame.header.seq.saturating_sub(self.last_seq + 1) };
        // Real time, HAL clock: the HAL's periods since the previous cycle without one are misses
        // (a stopped or starved loop counts none while it is stopped). The frame sequence tells
        // them: one frame per period, the newest taken. The wall-clock gap did not: a cycle woken
        // late (its frame waiting) and the next one on time rounded to a miss although no frame
        // went unanswered (one loaded CI run, 2026-12-24: 238 misses for 225 frames skipped).
        if !self.lockstep && self.clock == Clock::Hal && cycle > 0 && self.last_seq != 0 {
            let gap = t_wake - self.last_frame_wall;
            stats.resumed_after(frame.header.stamp_ns as f64 * 1e-9, gap, skipped, self.missed_in_wait);
        }
        self.missed_in_wait = 0;
        self.last_frame_wall = t_wake;
        self.miss_window_start = t_wake;
        let hal_to_rt = t_wake.saturating_sub(frame.header.publish_mono_ns);
        if self.clock == Clock::Hal {
            wake_latency = hal_to_rt;
        }
        if skipped > 0 {
            stats.frames_skipped += skipped;
            // In lockstep a sequence gap is a frame that never came; in real time it is frames the
            // loop was too late for, counted as misses above (and missing ones by the wait).
            if self.lockstep {
                self.watchdog.missing_frames(skipped);
            }
        }
        self.last_seq = frame.header.seq;
        let valid = self.watchdog.check(&self.frame).0 == FrameCheck::Valid;
        let entered_safe_mode = self.watchdog.safe_mode && self.safe_mode_at.is_none();
        if entered_safe_mode {
            // Latched by this frame or by the frames missing before it.
            self.safe_mode_at = Some(self.frame.header.stamp_ns as f64 * 1e-9);
        }
        let woken = Woken { t_wake, wake_latency, hal_to_rt, valid, entered_safe_mode };
        self.last_wake = Some(woken);
        Intake::Frame(woken)
    }

    fn postprocess(&self, t: &mut Telemetry, stats: &mut RunStats) {
        t.sensor_seq = self.frame.header.seq;
        t.deadline_misses = stats.deadline_misses;
        t.rejected_frames = self.watchdog.rejected();
        t.sensor_faults = self.watchdog.faults;
        t.safe_mode = u32::from(self.watchdog.safe_mode);
        t.sensor_fault_streak = self.watchdog.streak;
        if let Some(w) = self.last_wake {
            t.wake_latency_ns = w.wake_latency;
            t.hal_to_rt_ns = w.hal_to_rt;
            stats.wake_latency.record(w.wake_latency);
            stats.hal_to_rt.record(w.hal_to_rt);
        }
        t.foot_wrench = self.frame.foot_wrench;
    }

    /// The sensor faults, in the summary's order: the stream lost, safe mode, rejected frames.
    fn stop(&mut self, stats: &mut RunStats) {
        let w = &self.watchdog;
        if self.timed_out {
            stats.faults.push(Fault::SensorTimeout { seconds: SENSOR_TIMEOUT.as_secs() });
        }
        if let Some(t) = self.safe_mode_at {
            stats.safe_mode_at_s = Some(t);
            stats.faults.push(Fault::SafeMode { at_s: t, streak: w.safe_mode_streak, cause: w.safe_mode_cause });
        }
        if w.non_finite > 0 {
            stats.faults.push(Fault::NonFiniteFrames { count: w.non_finite });
        }
        if w.implausible > 0 {
            stats.faults.push(Fault::ImplausibleFrames { count: w.implausible });
        }
        if w.frozen > 0 {
            stats.faults.push(Fault::FrozenFrames { count: w.frozen });
        }
        if stats.out_of_order_frames > 0 {
            stats.faults.push(Fault::OutOfOrderFrames { count: stats.out_of_order_frames });
        }
        stats.rejected_frames = w.rejected();
        stats.sensor_faults = w.faults;
        stats.sensor_frames_missing = w.missing;
        stats.sensor_frames_frozen = w.frozen;
        stats.sensor_frames_implausible = w.implausible;
    }
}
