//! Run statistics of the rt-loop, collected every cycle without allocating, reported as JSON
//! once the loop has stopped.

use rt_support::LatencyHistogram;
use serde_json::{json, Value};

/// Messages the rt-loop could not publish, by service.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PublishFailures {
    /// Joint commands (each one a period the HAL held the previous command).
    pub commands: u64,
    /// Plan requests.
    pub plan_requests: u64,
    /// Telemetry samples (missing from the log).
    pub telemetry: u64,
}

/// How many stalls the faults list one by one (all are counted, the longest kept).
pub const STALLS_LISTED: usize = 8;

/// A stretch of periods the loop did not run (the process stopped or starved), real time only.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stall {
    /// Time stamp of the sensor frame the loop resumed on (robot or simulated time) [s].
    pub at_s: f64,
    /// Periods without a cycle.
    pub periods: u64,
    /// Its length [ns].
    pub ns: u64,
}

/// The wrench distribution's QP over a run (a balancing controller's valid cycles): a solve that
/// stops at its iteration limit returns a feasible point that is not the optimum, and is counted
/// here rather than lost.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct WrenchQpStats {
    /// Solves.
    pub solves: u64,
    /// Solves that did not end optimal.
    pub not_optimal: u64,
    /// Most iterations of one solve.
    pub iterations_max: u32,
}

/// Counters and histograms of one run.
#[derive(Debug, Clone, Default)]
pub struct RunStats {
    /// Cycles run (commands published).
    pub cycles: u64,
    /// The stabilizer's stiffness probe at the end (`None`: no stabilizer).
    pub stiffness_probe: Option<crate::stiffness_probe::ProbeState>,
    /// The CoM calibration at the end.
    pub com_calibration: Option<crate::com_calibration::CalibrationState>,
    /// Deadline misses. Real time: compute past the period (wall time), or no sensor frame
    /// within 1.5 periods. Lockstep: the cycle's own CPU time past the period (simulated time
    /// waits for the command, so wall-clock overruns caused by preemption do not count).
    pub deadline_misses: u64,
    /// Stalls of two periods or more (real time), the first [`STALLS_LISTED`].
    pub stalls: [Stall; STALLS_LISTED],
    /// Number of stalls.
    pub stall_count: u64,
    /// The longest stall or gap between cycles [ns] (real time).
    pub longest_stall_ns: u64,
    /// Largest estimated base tilt (roll and pitch combined) of the valid frames [rad].
    pub max_base_tilt: f64,
    /// Messages that could not be published (the loan or the send failed).
    pub publish_failures: PublishFailures,
    /// Sensor frames never seen (sequence gaps: dropouts, or a loop too slow in real time).
    pub frames_skipped: u64,
    /// Cycles whose compute exceeded the period in wall time (all modes).
    pub compute_overruns: u64,
    /// Sensor frames not used (wrong ABI or joint count, non-finite, implausible, frozen).
    pub rejected_frames: u64,
    /// Faulty sensor cycles (missing, rejected or frozen frames).
    pub sensor_faults: u64,
    /// Missing sensor frames.
    pub sensor_frames_missing: u64,
    /// Frozen sensor frames.
    pub sensor_frames_frozen: u64,
    /// Implausible sensor frames (spikes).
    pub sensor_frames_implausible: u64,
    /// Time safe mode started [s].
    pub safe_mode_at_s: Option<f64>,
    /// Sensor frames dropped as duplicates or out of order.
    pub out_of_order_frames: u64,
    /// Calls into the system heap after warm-up.
    pub heap_allocations_in_loop: u64,
    /// First cycle after warm-up at which the system heap was called, for diagnosis.
    pub first_heap_allocation_cycle: Option<u64>,
    /// Allocations served by the block pool after warm-up.
    pub pool_allocations_in_loop: u64,
    /// Largest number of pool blocks in use at once.
    pub pool_high_water: usize,
    /// Whole-cycle compute time, wake-up to command published [ns].
    pub compute: LatencyHistogram,
    /// Compute time of each stage [ns]: read, observer, reference, control, publish.
    pub stages: [LatencyHistogram; 5],
    /// Wake-up latency [ns] (clock `own`: lateness against the deadline; clock `hal`: HAL publish
    /// to wake-up).
    pub wake_latency: LatencyHistogram,
    /// HAL publish to receipt by the rt-loop [ns].
    pub hal_to_rt: LatencyHistogram,
    /// HAL publish of the sensor frame to publish of the command answering it [ns].
    pub sensor_to_command: LatencyHistogram,
    /// From the command's publication to the end of the cycle's work [ns]: the plan request,
    /// the telemetry and the controller's preparation of the next cycle.
    pub after_command: LatencyHistogram,
    /// Bare `clock_nanosleep` loop on the same core, same run [ns].
    pub baseline_wake_latency: LatencyHistogram,
    /// Times the lockstep loop waited in vain for a preview (worker unresponsive).
    pub worker_timeouts: u64,
    /// Times the lockstep loop held simulated time for a worker the supervisor restarted.
    pub worker_restart_waits: u64,
    /// Walking: steps of the plan, `None` without a plan.
    pub steps_planned: Option<u32>,
    /// Walking: touchdowns of planned swings.
    pub steps_completed: u32,
    /// Walking: touchdowns more than 2 periods early.
    pub early_touchdowns: u32,
    /// Walking: touchdowns after the planned end.
    pub late_touchdowns: u32,
    /// Walking: forces on a swing foot before its landing window.
    pub scuffs: u32,
    /// Walking: sum of the touchdowns' placement errors (measured landing minus target), x and
    /// y [m].
    pub landing_error_sum: [f64; 2],
    /// Walking: touchdowns whose placement error was recorded.
    pub landing_errors: u32,
    /// Walking: largest placement error (horizontal norm) [m].
    pub landing_error_max: f64,
    /// Walking: the plan's final stance midpoint [m].
    pub walking_goal: Option<[f64; 3]>,
    /// Walking: time walking stopped (missed touchdown or stale preview) [s].
    pub walking_stopped_at_s: Option<f64>,
    /// When walking resumed after a preview that ran out, the first time [s].
    pub walking_resumed_at_s: Option<f64>,
    /// Previews received.
    pub previews_received: u64,
    /// Largest age of the preview in use [cycles], `None` when no preview arrived.
    pub preview_age_max_cycles: Option<u32>,
    /// Sum of the squared horizontal DCM errors [m^2] over the cycles with a reference.
    pub dcm_error_sq_sum: f64,
    /// Cycles with a reference DCM.
    pub dcm_error_cycles: u64,
    /// Largest horizontal DCM error [m].
    pub dcm_error_max: f64,
    /// The wrench distribution's QP solves ([`WrenchQpStats`]).
    pub wrench_qp: WrenchQpStats,
    /// Cycles with a foot in contact (valid frames).
    pub contact_cycles: u64,
    /// Of those, cycles whose measured ZMP was saturated (see `support_area`).
    pub zmp_saturated_cycles: u64,
    /// Smallest signed distance of the measured ZMP to the support area's edge [m] (negative:
    /// outside), `None` without contact.
    pub zmp_margin_min: Option<f64>,
    /// Faults observed, one line each (written outside the loop's hot path, once per fault).
    pub faults: Vec<crate::fault::Fault>,
}

fn us(ns: u64) -> f64 {
    (ns as f64 / 1000.0 * 1000.0).round() / 1000.0
}

/// `{p50, p99, p999, max, count}` of a histogram, in microseconds; null when empty.
pub fn percentiles_us(h: &LatencyHistogram) -> Value {
    if h.count() == 0 {
        return Value::Null;
    }
    json!({
        "p50": us(h.quantile(0.5)),
        "p99": us(h.quantile(0.99)),
        "p999": us(h.quantile(0.999)),
        "max": us(h.max()),
        "count": h.count(),
    })
}

impl RunStats {
    /// The loop ran again `ns` after its previous cycle, `periods` periods without a cycle
    /// (already counted as deadline misses: `counted`). Adds the misses not counted yet and
    /// records the stall (two periods or more). Allocation-free.
    pub fn resumed_after(&mut self, at_s: f64, ns: u64, periods: u64, counted: u64) {
        self.longest_stall_ns = self.longest_stall_ns.max(ns);
        self.deadline_misses += periods.saturating_sub(counted);
        if periods >= 2 {
            if let Some(slot) = self.stalls.get_mut(self.stall_count as usize) {
                *slot = Stall { at_s, periods, ns };
            }
            self.stall_count += 1;
        }
    }

    /// A fresh set of statistics (histograms preallocated).
    pub fn new() -> Self {
        Self::default()
    }

    /// Counts one cycle's horizontal DCM error [m].
    pub fn record_dcm_error(&mut self, error: f64) {
        self.dcm_error_sq_sum += error * error;
        self.dcm_error_cycles += 1;
        self.dcm_error_max = self.dcm_error_max.max(error);
    }

    /// Counts one solve of the wrench distribution's QP: whether it ended optimal, and its
    /// iterations.
    pub fn record_wrench_qp(&mut self, optimal: bool, iterations: u32) {
        let q = &mut self.wrench_qp;
        q.solves += 1;
        q.not_optimal += u64::from(!optimal);
        q.iterations_max = q.iterations_max.max(iterations);
    }

    /// Counts one touchdown's placement error (x, y) [m].
    pub fn record_landing_error(&mut self, x: f64, y: f64) {
        self.landing_error_sum[0] += x;
        self.landing_error_sum[1] += y;
        self.landing_errors += 1;
        self.landing_error_max = self.landing_error_max.max(x.hypot(y));
    }

    /// Mean placement error of the touchdowns (x, y) [m], `None` before the first.
    pub fn landing_error_mean(&self) -> Option<[f64; 2]> {
        let n = f64::from(self.landing_errors);
        (self.landing_errors > 0).then(|| [self.landing_error_sum[0] / n, self.landing_error_sum[1] / n])
    }

    /// RMS of the DCM error [m], `None` without a reference.
    pub fn dcm_error_rms(&self) -> Option<f64> {
        (self.dcm_error_cycles > 0).then(|| (self.dcm_error_sq_sum / self.dcm_error_cycles as f64).sqrt())
    }

    /// Counts one contact cycle's ZMP margin [m] (signed distance to the support edge).
    pub fn record_zmp_margin(&mut self, margin: f64, saturated: bool) {
        self.contact_cycles += 1;
        self.zmp_saturated_cycles += u64::from(saturated);
        self.zmp_margin_min = Some(self.zmp_margin_min.map_or(margin, |m| m.min(margin)));
    }

    /// Fraction of the contact cycles with the measured ZMP saturated, `None` without contact.
    pub fn zmp_saturation_ratio(&self) -> Option<f64> {
        (self.contact_cycles > 0).then(|| self.zmp_saturated_cycles as f64 / self.contact_cycles as f64)
    }
}
