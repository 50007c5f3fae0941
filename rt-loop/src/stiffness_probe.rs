//! The legs' stiffness, measured at start, sets the force-difference admittance.
//!
//! The force-difference loop of [`crate::whole_body_admittance`] is a delayed integral loop whose
//! gain per cycle is `g = A_dfz k dt`, with `k` the stiffness of the force difference to the feet's
//! height difference [N/m]: the servos, the drives and the soles in series. `k` is not known
//! beforehand: simulated servos 20 times stiffer (the robustness matrix's range) multiply it by
//! eight to twelve, and a gain chosen on one servo model is unstable on the other with the sensor
//! latency (docs/robustness.md, cause 8). So the stabilizer measures it. Standing, before the
//! force-difference loop starts (the CoP damping runs), it steps the height difference `z_R - z_L`
//! to `+probe_height_difference`, back to zero, to the opposite and back, [`STEP_CYCLES`] each, and
//! takes each step's response: the mean force difference over [`RESPONSE_CYCLES`] after it (past
//! the latency and the servo's rise) less the mean over the [`BASELINE_CYCLES`] before it. The
//! responses are signed and the sequence symmetric, so that a force difference drifting at a
//! constant rate (the robot settling on a slope drifts by 100 N in 0.3 s) cancels out of their
//! mean. The early response, not the settled one: the robot then rolls on its feet and the force
//! difference relaxes towards what the CoM's position dictates, while the loop's stability is
//! decided by the fast response (the legs and soles as springs). Both force-difference admittances
//! are then scaled by `min(1, dfz_reference_stiffness / k)`: the configured values were tuned on
//! legs of the reference stiffness (the default simulation's, measured by this probe) and keep the
//! loop's gain `A k dt` there on stiffer legs; on softer legs they stay as configured.
//!
//! The probe needs both feet loaded and no weight transfer; otherwise (a walk that starts at once,
//! a push) it stops, sets nothing and says so in the summary. A stiffness outside
//! [`STIFFNESS_RANGE`] (a sensor fault, a foot off the ground) is refused likewise.

use serde::Serialize;

pub use robot_model::stabilizer::AdmittanceParams as Params;

/// Cycles before the first step (the robot settles on the ground).
pub const SETTLE_CYCLES: u32 = 20;
/// Cycles each height difference is held.
pub const STEP_CYCLES: u32 = 15;
/// Cycles before a step whose mean force difference is the step's baseline.
pub const BASELINE_CYCLES: u32 = 8;
/// The response is the mean over the cycles `RESPONSE_CYCLES` after a step.
pub const RESPONSE_CYCLES: std::ops::Range<u32> = 2..12;
/// The height differences held, in units of `probe_height_difference`, from `SETTLE_CYCLES` on.
const SEQUENCE: [f64; 4] = [1.0, 0.0, -1.0, 0.0];
/// Accepted stiffness of the force difference to the height difference [N/m].
pub const STIFFNESS_RANGE: (f64, f64) = (1e4, 1e8);

/// Where the probe is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum ProbeState {
    /// Switched off (`stiffness_probe = false`): the configured admittances.
    Off,
    /// Measuring; `cycle` counts from the stabilizer's first cycle.
    Probing {
        /// Cycles so far.
        cycle: u32,
    },
    /// Measured: the force-difference admittances are scaled to it.
    Done {
        /// Stiffness of the force difference to the height difference [N/m].
        stiffness_n_per_m: f64,
    },
    /// Stopped before the end (a foot unloaded, the weight moving): the configured admittances.
    Stopped {
        /// The cycle it stopped at.
        cycle: u32,
    },
    /// Measured, but outside [`STIFFNESS_RANGE`]: the configured admittances.
    Refused {
        /// The stiffness it measured [N/m].
        stiffness_n_per_m: f64,
    },
}

/// The probe: its state and, per step, the force differences summed before and after it.
#[derive(Debug, Clone, PartialEq)]
pub struct StiffnessProbe {
    state: ProbeState,
    baseline_sum: [f64; SEQUENCE.len()],
    response_sum: [f64; SEQUENCE.len()],
}

impl Default for StiffnessProbe {
    fn default() -> Self {
        Self::new()
    }
}

impl StiffnessProbe {
    /// A probe that starts at the first cycle (or is `Off` there if the parameters say so).
    pub fn new() -> Self {
        Self {
            state: ProbeState::Probing { cycle: 0 },
            baseline_sum: [0.0; SEQUENCE.len()],
            response_sum: [0.0; SEQUENCE.len()],
        }
    }

    /// Where it is.
    pub fn state(&self) -> ProbeState {
        self.state
    }

    /// One cycle. `force_difference` is the measured `f_Lz - f_Rz` [N]; `quiet` says both feet
    /// are loaded and no weight is being moved. Returns the height difference `z_R - z_L` [m] to
    /// command this cycle while probing, `None` once it is over (the admittance loops run).
    pub fn step(&mut self, params: &Params, force_difference: f64, quiet: bool) -> Option<f64> {
        let ProbeState::Probing { cycle } = self.state else { return None };
        if !params.stiffness_probe {
            self.state = ProbeState::Off;
            return None;
        }
        if cycle >= SETTLE_CYCLES - BASELINE_CYCLES && !quiet {
            self.state = ProbeState::Stopped { cycle };
            return None;
        }
        let delta = params.probe_height_difference;
        let held = |s: usize| if s == 0 { 0.0 } else { SEQUENCE[s - 1] };
        // Step `s` (1-based) goes from `held(s - 1)` to `held(s)` at `start(s)`.
        let start = |s: usize| SETTLE_CYCLES + (s as u32 - 1) * STEP_CYCLES;
        for s in 1..=SEQUENCE.len() {
            let t0 = start(s);
            if (t0 - BASELINE_CYCLES..t0).contains(&cycle) {
                self.baseline_sum[s - 1] += force_difference;
            }
            if (t0 + RESPONSE_CYCLES.start..t0 + RESPONSE_CYCLES.end).contains(&cycle) {
                self.response_sum[s - 1] += force_difference;
            }
        }
        if cycle >= start(SEQUENCE.len()) + STEP_CYCLES {
            let n = f64::from(RESPONSE_CYCLES.end - RESPONSE_CYCLES.start);
            let k = (1..=SEQUENCE.len())
                .map(|s| {
                    let response = self.response_sum[s - 1] / n - self.baseline_sum[s - 1] / f64::from(BASELINE_CYCLES);
                    response / ((held(s) - held(s - 1)) * delta)
                })
                .sum::<f64>()
                / SEQUENCE.len() as f64;
            self.state = if (STIFFNESS_RANGE.0..=STIFFNESS_RANGE.1).contains(&k) {
                ProbeState::Done { stiffness_n_per_m: k }
            } else {
                ProbeState::Refused { stiffness_n_per_m: k }
            };
            return None;
        }
        self.state = ProbeState::Probing { cycle: cycle + 1 };
        // The height difference held this cycle; lowering the left foot (z_R - z_L > 0) loads it.
        let s = (1..=SEQUENCE.len()).rev().find(|&s| cycle >= start(s)).unwrap_or(0);
        Some(held(s) * delta)
    }

    /// The admittance parameters to run with: the configured ones, with both force-difference
    /// admittances scaled by `min(1, dfz_reference_stiffness / k)` once the stiffness `k` is
    /// measured.
    pub fn adapt(&self, params: &Params) -> Params {
        match self.state {
            ProbeState::Done { stiffness_n_per_m: k } => {
                let scale = (params.dfz_reference_stiffness / k).min(1.0);
                Params {
                    dfz_admittance: params.dfz_admittance * scale,
                    dfz_transfer_admittance: params.dfz_transfer_admittance * scale,
                    ..*params
                }
            }
            _ => *params,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;

    /// The probe on legs of stiffness `k`: the command reaches the legs `delay` cycles later
    /// through a first-order servo lag of `tau` [s]; the force difference is the legs' spring
    /// on the height difference less a part that relaxes with `relax` [s] (the robot rolling
    /// on its feet), plus an offset (the CoM not quite centred) drifting by `drift` per cycle
    /// (the robot settling on a slope).
    fn probe_on(k: f64, delay: usize, tau: f64, relax: f64, drift: f64) -> StiffnessProbe {
        let params = Params::hrp4_defaults();
        let mut probe = StiffnessProbe::new();
        let mut commanded = vec![0.0; delay + 1];
        let (mut height, mut rolled) = (0.0, 0.0);
        for cycle in 0..1000 {
            let measured = 35.0 + drift * f64::from(cycle) + k * (height - rolled);
            let Some(u) = probe.step(&params, measured, true) else { break };
            commanded.rotate_right(1);
            commanded[0] = u;
            height += (commanded[delay] - height) * (DT / tau).min(1.0);
            rolled += (height - rolled) * DT / relax;
        }
        probe
    }

    fn measured(probe: &StiffnessProbe) -> f64 {
        match probe.state() {
            ProbeState::Done { stiffness_n_per_m } => stiffness_n_per_m,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_probe_is_proportional_to_the_stiffness_and_blind_to_a_steady_drift() {
        for delay in [0, 2, 4] {
            // The fast response, measured through the latency, the servo lag and the roll.
            let reference = measured(&probe_on(1e5, delay, 0.005, 0.1, 0.0)) / 1e5;
            assert!(reference > 0.3 && reference < 1.0, "delay {delay}: {reference}");
            for k in [5e4, 7e5, 3e6] {
                for drift in [0.0, -1.6, 3.0] {
                    let ratio = measured(&probe_on(k, delay, 0.005, 0.1, drift)) / k;
                    assert!((ratio / reference - 1.0).abs() < 0.01, "k {k}, delay {delay}, drift {drift}: {ratio}");
                }
            }
        }
    }

    #[test]
    fn after_the_probe_the_force_difference_loop_gain_is_the_reference_legs_one_on_stiffer_legs() {
        let params = Params::hrp4_defaults();
        let reference = params.dfz_reference_stiffness;
        let gain = |a: f64, k: f64| a * k * DT;
        for k in [0.5 * reference, reference, 3.0 * reference, 6.0 * reference, 20.0 * reference] {
            let probe = probe_on(k, 2, 0.005, 1e9, 0.0);
            let measured = measured(&probe);
            let adapted = probe.adapt(&params);
            for (a, configured) in [
                (adapted.dfz_admittance, params.dfz_admittance),
                (adapted.dfz_transfer_admittance, params.dfz_transfer_admittance),
            ] {
                if measured <= reference {
                    assert_eq!(a, configured, "k {k}: softer legs keep the configured admittance");
                } else {
                    let g = gain(a, k);
                    let at_reference = gain(configured, reference * k / measured);
                    assert!((g / at_reference - 1.0).abs() < 1e-9, "k {k}: g {g} vs {at_reference}");
                    assert!(a < configured, "k {k}");
                }
            }
        }
    }

    #[test]
    fn the_probe_stops_when_a_foot_unloads_and_then_changes_nothing() {
        let params = Params::hrp4_defaults();
        let mut probe = StiffnessProbe::new();
        for c in 0..SETTLE_CYCLES + 5 {
            assert!(probe.step(&params, 0.0, true).is_some(), "cycle {c}");
        }
        assert_eq!(probe.step(&params, 0.0, false), None);
        assert_eq!(probe.state(), ProbeState::Stopped { cycle: SETTLE_CYCLES + 5 });
        assert_eq!(probe.step(&params, 0.0, true), None);
        assert_eq!(probe.adapt(&params), params);
    }

    #[test]
    fn a_stiffness_out_of_range_is_refused_and_switched_off_means_off() {
        let params = Params::hrp4_defaults();
        // No response at all (a foot that does not touch): refused.
        let mut probe = StiffnessProbe::new();
        while probe.step(&params, 12.0, true).is_some() {}
        assert_eq!(probe.state(), ProbeState::Refused { stiffness_n_per_m: 0.0 });
        assert_eq!(probe.adapt(&params), params);
        let off = Params { stiffness_probe: false, ..params };
        let mut probe = StiffnessProbe::new();
        assert_eq!(probe.step(&off, 0.0, true), None);
        assert_eq!(probe.state(), ProbeState::Off);
    }
}
