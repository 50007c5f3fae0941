//! The HAL's sensor side: each period's frame read from the backend, the scenario's sensor
//! model (noise, latency, drops) and injected faults applied, then published in shared memory
//! with its event, and hashed (the sensor-stream hash of the summary).
//!
//! Sensor faults of the scenario (`nan_sensors_at`, `freeze_sensors_at`, `spike_sensors_at`,
//! `out_of_order_sensors_at`) are injected here, after the backend, so that they reach the rt-loop
//! exactly as corrupted hardware data would.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::ipc;
use robot_model::scenario::{Scenario, CONTROL_PERIOD_S};
use rt_support::clock;
use shm_types::services;
use shm_types::SensorFrame;

use crate::backend::Backend;
use crate::fault::{HalFault, InjectedSensorFault};
use crate::process::HalSummary;
use crate::sensor_model::SensorModel;

/// Number of frames a `nan_sensors_at` fault corrupts (docs/design.md §9).
const NAN_FRAMES: u64 = 10;
/// Duration of a `freeze_sensors_at` fault [s] (docs/design.md §9).
const FREEZE_S: f64 = 0.5;
/// Number of frames a `spike_sensors_at` fault corrupts.
const SPIKE_FRAMES: u64 = 3;
/// Number of old frames an `out_of_order_sensors_at` fault publishes again.
const REPLAYED_FRAMES: usize = 10;

/// The sensor publisher, its event, the sensor model and the fault injector.
pub struct SensorOutput {
    publisher: Publisher<ipc::Service, SensorFrame, ()>,
    notifier: Notifier<ipc::Service>,
    sensor_model: Option<SensorModel>,
    faults: FaultInjector,
    frame: SensorFrame,
}

impl SensorOutput {
    /// Frames of `scenario` (its sensor model and faults, for `model`) on `publisher`, announced
    /// by `notifier`.
    pub fn new(
        publisher: Publisher<ipc::Service, SensorFrame, ()>,
        notifier: Notifier<ipc::Service>,
        scenario: &Scenario,
        model: &robot_model::Model,
    ) -> Self {
        Self {
            publisher,
            notifier,
            sensor_model: scenario.sensors.as_ref().map(|s| SensorModel::new(s, scenario.seed)),
            faults: FaultInjector::new(scenario, model),
            frame: SensorFrame::zeroed(),
        }
    }

    /// Reads, corrupts and publishes frame `seq` of period `k` from `plant` (the last frame of the
    /// run when `last`, which is never dropped: the rt-loop must see the end of the run). Returns
    /// whether the frame was delivered (not dropped by the sensor model).
    pub fn publish(&mut self, k: u64, last: bool, plant: &mut dyn Backend, summary: &mut HalSummary) -> bool {
        let seq = k + 1;
        let t = k as f64 * CONTROL_PERIOD_S;
        let frame = &mut self.frame;
        frame.header.seq = seq;
        frame.header.stamp_ns = plant.time_ns();
        plant.read_sensors(frame);
        while let Some(fault) = plant.take_fault() {
            summary.faults.push(fault);
        }
        frame.header.flags = if last { SensorFrame::FLAG_LAST } else { 0 }
            | if plant.hardware_fault() { SensorFrame::FLAG_HARDWARE_FAULT } else { 0 };
        let delivered = self.sensor_model.as_mut().is_none_or(|m| m.apply(frame)) || last;
        if let Some(fault) = self.faults.apply(k, frame) {
            summary.faults.push(fault);
        }
        let replay = self.faults.replay(k);
        for old in replay {
            let mut old = *old;
            old.header.publish_mono_ns = clock::monotonic_ns();
            if !services::publish(&self.publisher, old) {
                summary.publish_failures.sensors += 1;
            }
        }
        if !replay.is_empty() {
            let fault = InjectedSensorFault::Replayed { frames: REPLAYED_FRAMES };
            summary.faults.push(HalFault::Injected { fault, t });
        }
        if delivered {
            self.faults.remember(frame);
            frame.header.publish_mono_ns = 0;
            summary.sensor_stream_hash = fnv1a(summary.sensor_stream_hash, frame);
            frame.header.publish_mono_ns = clock::monotonic_ns();
            if services::publish(&self.publisher, *frame) {
                summary.frames_sent += 1;
            } else {
                summary.publish_failures.sensors += 1;
            }
            let _ = self.notifier.notify();
        } else {
            summary.frames_dropped += 1;
        }
        delivered
    }
}

/// Injects the scenario's sensor faults into outgoing frames.
#[derive(Debug, Clone)]
struct FaultInjector {
    nan_from: Option<u64>,
    freeze_from: Option<u64>,
    freeze_cycles: u64,
    frozen: Option<SensorFrame>,
    spike_from: Option<u64>,
    spike_force: f64,
    spike_joint: usize,
    replay_at: Option<u64>,
    history: Vec<SensorFrame>,
}

impl FaultInjector {
    fn new(scenario: &Scenario, model: &robot_model::Model) -> Self {
        let cycle = |t: f64| (t / CONTROL_PERIOD_S).round() as u64;
        let replay_at = scenario.faults.out_of_order_sensors_at.map(cycle);
        Self {
            nan_from: scenario.faults.nan_sensors_at.map(cycle),
            freeze_from: scenario.faults.freeze_sensors_at.map(cycle),
            freeze_cycles: cycle(FREEZE_S),
            frozen: None,
            spike_from: scenario.faults.spike_sensors_at.map(cycle),
            spike_force: 20.0 * model.total_mass * robot_model::pendulum::GRAVITY,
            spike_joint: model.joint("L_KNEE_P").unwrap_or(0),
            replay_at,
            history: Vec::with_capacity(if replay_at.is_some() { REPLAYED_FRAMES } else { 0 }),
        }
    }

    /// Corrupts `frame` (measurements only; the header is the HAL's) if cycle `k` is faulty.
    /// Returns a description the first time a fault starts.
    fn apply(&mut self, k: u64, frame: &mut SensorFrame) -> Option<HalFault> {
        let mut started = None;
        let t = k as f64 * CONTROL_PERIOD_S;
        if let Some(from) = self.freeze_from {
            if k >= from && k < from + self.freeze_cycles {
                let header = frame.header;
                match self.frozen {
                    None => {
                        self.frozen = Some(*frame);
                        started = Some(InjectedSensorFault::Frozen { seconds: FREEZE_S });
                    }
                    Some(frozen) => *frame = frozen,
                }
                frame.header = header;
            }
        }
        if let Some(from) = self.nan_from {
            if k >= from && k < from + NAN_FRAMES {
                let n = frame.joint_count as usize;
                frame.q[..n].fill(f64::NAN);
                frame.foot_wrench[0].force[2] = f64::NAN;
                if k == from {
                    started = Some(InjectedSensorFault::NotANumber { frames: NAN_FRAMES });
                }
            }
        }
        if let Some(from) = self.spike_from {
            if k >= from && k < from + SPIKE_FRAMES {
                frame.foot_wrench[shm_types::LEFT].force[2] = self.spike_force;
                frame.q[self.spike_joint] += 0.5;
                if k == from {
                    started = Some(InjectedSensorFault::Spikes { frames: SPIKE_FRAMES, force: self.spike_force });
                }
            }
        }
        started.map(|fault| HalFault::Injected { fault, t })
    }

    /// Keeps `frame` (as published) for a later replay.
    fn remember(&mut self, frame: &SensorFrame) {
        if self.replay_at.is_some() {
            if self.history.len() == REPLAYED_FRAMES {
                self.history.remove(0);
            }
            self.history.push(*frame);
        }
    }

    /// The old frames to publish again before frame `k`, out of sequence.
    fn replay(&self, k: u64) -> &[SensorFrame] {
        if self.replay_at == Some(k) {
            &self.history
        } else {
            &[]
        }
    }
}

/// FNV-1a over the bytes of a frame, continuing from `hash` (0 starts a new stream).
fn fnv1a(hash: u64, frame: &SensorFrame) -> u64 {
    let mut h = if hash == 0 { 0xcbf2_9ce4_8422_2325 } else { hash };
    // SAFETY: SensorFrame is `repr(C)`, `Copy`, made of integers and floats; reading its bytes
    // (padding is explicit and zero) is sound.
    let bytes = unsafe {
        std::slice::from_raw_parts((frame as *const SensorFrame).cast::<u8>(), std::mem::size_of::<SensorFrame>())
    };
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}
