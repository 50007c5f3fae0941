//! The payload types exchanged between the processes.
//!
//! Sizes are fixed at compile time ([`MAX_JOINTS`], [`PREVIEW_CAPACITY`]); a message carries the
//! number of entries in use. Vectors are `[f64; 3]` in the world frame unless the field's doc says
//! otherwise; quaternions are `[w, x, y, z]`.

use iceoryx2::prelude::ZeroCopySend;

/// Version of the binary layout of every message. Bumped whenever a field changes, so that a
/// process built from another revision refuses the data instead of misreading it.
pub const ABI_VERSION: u32 = 8;

/// Largest number of actuated joints a message can carry. HRP-4 has 34 body joints once the face
/// and hand joints are fixed; 48 leaves room for other robots of the family.
pub const MAX_JOINTS: usize = 48;

/// Number of samples in a [`Preview`]: 2 s at the 5 ms control period.
pub const PREVIEW_CAPACITY: usize = 400;

/// Header at the start of every message.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct Header {
    /// [`ABI_VERSION`] of the publisher.
    pub abi_version: u32,
    /// Message-specific flags (see the `FLAG_*` constants of each message).
    pub flags: u32,
    /// Sequence number, incremented by one for every message of this service.
    pub seq: u64,
    /// Time of the robot or the simulation at which the data is valid [ns].
    pub stamp_ns: u64,
    /// `CLOCK_MONOTONIC` time at which the message was published [ns]; used to measure the
    /// latency between processes.
    pub publish_mono_ns: u64,
}

impl Header {
    /// A header with the current ABI version and every other field zero.
    pub const fn new() -> Self {
        Self { abi_version: ABI_VERSION, flags: 0, seq: 0, stamp_ns: 0, publish_mono_ns: 0 }
    }

    /// Whether the publisher was built with the same message layout as this process.
    pub fn is_compatible(&self) -> bool {
        self.abi_version == ABI_VERSION
    }
}

impl Default for Header {
    fn default() -> Self {
        Self::new()
    }
}

/// A 6D force/torque measurement or command, expressed in the frame named by its owner.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
pub struct Wrench {
    /// Force [N].
    pub force: [f64; 3],
    /// Torque [N m].
    pub torque: [f64; 3],
}

/// Inertial measurement of the waist IMU.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct Imu {
    /// Orientation of the IMU frame in the world, quaternion `[w, x, y, z]`, from an attitude
    /// sensor where the hardware has one; `[0, 0, 0, 0]` where it does not. The rt-loop does not
    /// use it: it estimates the attitude from the gyro and accelerometer (docs/design.md §5 step
    /// 2), and the simulation publishes none.
    pub orientation: [f64; 4],
    /// Angular velocity in the IMU frame [rad/s].
    pub angular_velocity: [f64; 3],
    /// Specific force (linear acceleration minus gravity) in the IMU frame [m/s^2]; a robot at
    /// rest reads `[0, 0, +9.81]` when upright.
    pub linear_acceleration: [f64; 3],
}

impl Default for Imu {
    fn default() -> Self {
        Self { orientation: [1.0, 0.0, 0.0, 0.0], angular_velocity: [0.0; 3], linear_acceleration: [0.0; 3] }
    }
}

/// Index of the left foot in per-foot arrays.
pub const LEFT: usize = 0;
/// Index of the right foot in per-foot arrays.
pub const RIGHT: usize = 1;

/// One sample of the robot's sensors, published by the HAL every control period.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::SensorFrame")]
pub struct SensorFrame {
    /// Header; `stamp_ns` is the robot (or simulated) time of the measurement.
    pub header: Header,
    /// Number of joints in use in `q` and `dq`.
    pub joint_count: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Measured joint positions [rad], in the model's actuated-joint order.
    pub q: [f64; MAX_JOINTS],
    /// Measured joint velocities [rad/s].
    pub dq: [f64; MAX_JOINTS],
    /// Ankle force/torque sensors, `[LEFT, RIGHT]`, in each sensor's frame.
    pub foot_wrench: [Wrench; 2],
    /// Waist IMU.
    pub imu: Imu,
}

impl SensorFrame {
    /// Set in `header.flags` on the last frame of a run: the rt-loop answers it and stops.
    pub const FLAG_LAST: u32 = 1;
    /// Set in `header.flags` on every frame after the HAL found a hardware fault (a servo alarm,
    /// a joint's power lost, a driver over temperature): the rt-loop stops walking and stands.
    pub const FLAG_HARDWARE_FAULT: u32 = 2;

    /// A frame with every measurement zero (IMU upright).
    pub const fn zeroed() -> Self {
        Self {
            header: Header::new(),
            joint_count: 0,
            reserved: 0,
            q: [0.0; MAX_JOINTS],
            dq: [0.0; MAX_JOINTS],
            foot_wrench: [Wrench { force: [0.0; 3], torque: [0.0; 3] }; 2],
            imu: Imu { orientation: [1.0, 0.0, 0.0, 0.0], angular_velocity: [0.0; 3], linear_acceleration: [0.0; 3] },
        }
    }

    /// The joint positions in use.
    pub fn joints(&self) -> &[f64] {
        &self.q[..(self.joint_count as usize).min(MAX_JOINTS)]
    }

    /// Whether every number in the frame is finite.
    pub fn is_finite(&self) -> bool {
        let n = (self.joint_count as usize).min(MAX_JOINTS);
        self.q[..n].iter().chain(&self.dq[..n]).all(|v| v.is_finite())
            && self.foot_wrench.iter().all(|w| w.force.iter().chain(&w.torque).all(|v| v.is_finite()))
            && self
                .imu
                .orientation
                .iter()
                .chain(&self.imu.angular_velocity)
                .chain(&self.imu.linear_acceleration)
                .all(|v| v.is_finite())
    }
}

/// Joint position command, published by the rt-loop in answer to one sensor frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::JointCommand")]
pub struct JointCommand {
    /// Header; `stamp_ns` is the time of the sensor frame answered.
    pub header: Header,
    /// `header.seq` of the sensor frame this command answers.
    pub sensor_seq: u64,
    /// Number of joints in use in `q`.
    pub joint_count: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Commanded joint positions [rad].
    pub q: [f64; MAX_JOINTS],
}

impl JointCommand {
    /// Set in `header.flags` when the rt-loop stops after this command.
    pub const FLAG_LAST: u32 = 1;

    /// A command with every position zero.
    pub const fn zeroed() -> Self {
        Self { header: Header::new(), sensor_seq: 0, joint_count: 0, reserved: 0, q: [0.0; MAX_JOINTS] }
    }
}

/// Contact phase of the walking pattern. Carried in messages as a `u32` (see
/// [`ContactPhase::from_raw`]) so that a corrupted value from another process is an error, not
/// undefined behaviour.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactPhase {
    /// Both feet on the ground.
    DoubleSupport = 0,
    /// Only the left foot on the ground.
    LeftSupport = 1,
    /// Only the right foot on the ground.
    RightSupport = 2,
}

impl ContactPhase {
    /// The phase of a raw message value, `None` when the value is not a phase.
    pub fn from_raw(raw: u32) -> Option<Self> {
        match raw {
            0 => Some(Self::DoubleSupport),
            1 => Some(Self::LeftSupport),
            2 => Some(Self::RightSupport),
            _ => None,
        }
    }

    /// The raw message value.
    pub const fn raw(self) -> u32 {
        self as u32
    }
}

/// Request for a new walking pattern, published by the rt-loop (never waited on).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::PlanRequest")]
pub struct PlanRequest {
    /// Header; `stamp_ns` is the control time of the request.
    pub header: Header,
    /// Control cycle at which the request was made.
    pub cycle: u64,
    /// CoM position from which to plan [m].
    pub com: [f64; 3],
    /// CoM velocity [m/s].
    pub com_velocity: [f64; 3],
    /// CoM acceleration [m/s^2].
    pub com_acceleration: [f64; 3],
    /// Current ZMP [m].
    pub zmp: [f64; 3],
    /// Current contact phase ([`ContactPhase::raw`]).
    pub phase: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Index of the footstep being executed (0: initial stance).
    pub step_index: u32,
    /// Steps whose touchdown the rt-loop confirmed (a swing put back where it took off at a
    /// halt is not one).
    pub steps_completed: u32,
    /// Pattern time of the request [control periods], from which the worker plans: the control
    /// cycle less the cycles the walk stood halted (it stands still while halted).
    pub pattern_cycle: u64,
    /// While [`PlanRequest::FLAG_HALTED`]: the soles the halted walk stands on, `[LEFT, RIGHT]`,
    /// position [m] and yaw [rad] in the frame of the previews (a walk on command goes on from
    /// them, also with a worker that restarted and never planned them).
    pub stance: [[f64; 4]; 2],
    /// While [`PlanRequest::FLAG_DCM_ERROR`]: the rt-loop's DCM error at the request, measured
    /// less reference, horizontal [m] (a walk on command moves its next footstep by it).
    pub dcm_error: [f64; 2],
}

impl PlanRequest {
    /// Set in `header.flags` while the walk stands halted at rest at `pattern_cycle` (its
    /// preview ran out): the worker re-times the rest of the walk to go on from rest there.
    pub const FLAG_HALTED: u32 = 1;
    /// Set in `header.flags` when [`PlanRequest::dcm_error`] holds the stabilizer's DCM error.
    pub const FLAG_DCM_ERROR: u32 = 2;

    /// Whether [`PlanRequest::FLAG_HALTED`] is set.
    pub fn is_halted(&self) -> bool {
        self.header.flags & Self::FLAG_HALTED != 0
    }

    /// A request at cycle 0 with every state zero.
    pub const fn zeroed() -> Self {
        Self {
            header: Header::new(),
            cycle: 0,
            com: [0.0; 3],
            com_velocity: [0.0; 3],
            com_acceleration: [0.0; 3],
            zmp: [0.0; 3],
            phase: ContactPhase::DoubleSupport.raw(),
            reserved: 0,
            step_index: 0,
            steps_completed: 0,
            pattern_cycle: 0,
            stance: [[0.0; 4]; 2],
            dcm_error: [0.0; 2],
        }
    }

    /// The rt-loop's DCM error at the request, when it sent one.
    pub fn dcm_error(&self) -> Option<[f64; 2]> {
        (self.header.flags & Self::FLAG_DCM_ERROR != 0).then_some(self.dcm_error)
    }
}

/// One sample of the reference pattern.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct PreviewSample {
    /// CoM position [m].
    pub com: [f64; 3],
    /// CoM velocity [m/s].
    pub com_velocity: [f64; 3],
    /// CoM acceleration [m/s^2].
    pub com_acceleration: [f64; 3],
    /// ZMP [m].
    pub zmp: [f64; 3],
    /// DCM [m].
    pub dcm: [f64; 3],
    /// Natural frequency of the pendulum [1/s] (`sqrt(g / h)` for the LIPM).
    pub omega: f64,
    /// VHIP stiffness `lambda` [1/s^2]; `omega^2` for the LIPM.
    pub lambda: f64,
    /// Share of the vertical force carried by the left foot, in [0, 1].
    pub left_foot_ratio: f64,
    /// Contact phase ([`ContactPhase::raw`]).
    pub phase: u32,
    /// Footstep in progress: 0 before the first swing, `k` from the start of the `k`-th step's
    /// swing (1-based) until the next one starts.
    pub step: u32,
    /// Time left in the current contact phase [s] (for a single support: until the planned
    /// touchdown); `f64::INFINITY` in the final stance.
    pub phase_remaining: f64,
    /// Sole frame targets, `[LEFT, RIGHT]`: the contact's position for a foot on the ground, the
    /// swing trajectory for the swing foot [m].
    pub sole_position: [[f64; 3]; 2],
    /// Sole yaw targets, `[LEFT, RIGHT]` [rad].
    pub sole_yaw: [f64; 2],
    /// Sole pitch targets (toe down), `[LEFT, RIGHT]` [rad]: 0 on the ground, the takeoff pitch
    /// (positive) or landing pitch (negative, toe up) of a swing foot.
    pub sole_pitch: [f64; 2],
    /// Chest pitch, forward, relative to the standing posture's [rad] (a plan's `torso_pitch`).
    pub torso_pitch: f64,
}

impl PreviewSample {
    /// A sample with every quantity zero, in double support, without sole targets.
    pub const fn zeroed() -> Self {
        Self {
            com: [0.0; 3],
            com_velocity: [0.0; 3],
            com_acceleration: [0.0; 3],
            zmp: [0.0; 3],
            dcm: [0.0; 3],
            omega: 0.0,
            lambda: 0.0,
            left_foot_ratio: 0.5,
            phase: ContactPhase::DoubleSupport.raw(),
            step: 0,
            phase_remaining: f64::INFINITY,
            sole_position: [[f64::NAN; 3]; 2],
            sole_yaw: [0.0; 2],
            sole_pitch: [0.0; 2],
            torso_pitch: 0.0,
        }
    }

    /// Whether the sample carries sole targets (a walking pattern); the standing pattern leaves
    /// them to the rt-loop (every coordinate NaN).
    pub fn has_sole_targets(&self) -> bool {
        self.sole_position.iter().flatten().all(|v| v.is_finite())
    }
}

/// A reference pattern over the next [`PREVIEW_CAPACITY`] control periods, published by the
/// pattern worker in answer to a [`PlanRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::Preview")]
pub struct Preview {
    /// Header.
    pub header: Header,
    /// `header.seq` of the request answered.
    pub request_seq: u64,
    /// Control cycle of the first sample.
    pub start_cycle: u64,
    /// Time between samples [ns].
    pub sample_period_ns: u64,
    /// Number of samples in use.
    pub sample_count: u32,
    /// Number of [`Preview::footholds`] in use.
    pub foothold_count: u32,
    /// The footholds of the steps whose single support overlaps the preview, in step order: a
    /// halt puts a swing in the air down on one of them.
    pub footholds: [PreviewFoothold; PREVIEW_FOOTHOLDS],
    /// The samples.
    pub samples: [PreviewSample; PREVIEW_CAPACITY],
}

/// Footholds a [`Preview`] carries: steps whose single support lies within its 2 s.
pub const PREVIEW_FOOTHOLDS: usize = 8;

/// A step's takeoff and landing footholds.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::PreviewFoothold")]
pub struct PreviewFoothold {
    /// The step ([`PreviewSample::step`] of its single support).
    pub step: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Where the swing foot takes off: position [m] and yaw [rad].
    pub takeoff: [f64; 4],
    /// Where it lands: position [m] and yaw [rad].
    pub landing: [f64; 4],
    /// Duration of the single support [s].
    pub single_support: f64,
}

impl PreviewFoothold {
    /// No step.
    pub const fn zeroed() -> Self {
        Self { step: 0, reserved: 0, takeoff: [0.0; 4], landing: [0.0; 4], single_support: 0.0 }
    }
}

impl Preview {
    /// An empty preview.
    pub const fn zeroed() -> Self {
        Self {
            header: Header::new(),
            request_seq: 0,
            start_cycle: 0,
            sample_period_ns: 0,
            sample_count: 0,
            foothold_count: 0,
            footholds: [PreviewFoothold::zeroed(); PREVIEW_FOOTHOLDS],
            samples: [PreviewSample::zeroed(); PREVIEW_CAPACITY],
        }
    }

    /// The sample for control cycle `cycle`: the one at that cycle, the last one once the
    /// preview has run out, `None` before it starts or when it is empty.
    pub fn sample_at(&self, cycle: u64) -> Option<&PreviewSample> {
        if self.sample_count == 0 || cycle < self.start_cycle {
            return None;
        }
        let count = (self.sample_count as usize).min(PREVIEW_CAPACITY);
        let index = ((cycle - self.start_cycle) as usize).min(count - 1);
        Some(&self.samples[index])
    }

    /// Whether the preview has run out at control cycle `cycle`.
    pub fn is_exhausted_at(&self, cycle: u64) -> bool {
        cycle >= self.start_cycle + u64::from(self.sample_count)
    }
}

/// Names of the stages of the control cycle, in the order of [`StageTimes`]'s fields; the key of
/// each stage in summaries and benches.
pub const STAGE_NAMES: [&str; 5] = ["read", "observer", "reference", "control", "publish"];

/// Per-stage compute times of one control cycle [ns].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
pub struct StageTimes {
    /// Reading and checking the sensor frame.
    pub read_ns: u32,
    /// State observer.
    pub observer_ns: u32,
    /// Reference sampling.
    pub reference_ns: u32,
    /// Controller (stabilizer, distribution, admittance, IK).
    pub control_ns: u32,
    /// Publishing command and telemetry.
    pub publish_ns: u32,
    /// Padding, zero.
    pub reserved: u32,
}

/// Telemetry of one control cycle, published by the rt-loop every cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::Telemetry")]
pub struct Telemetry {
    /// Header; `stamp_ns` is the control time of the cycle.
    pub header: Header,
    /// Control cycle.
    pub cycle: u64,
    /// Sequence number of the sensor frame used.
    pub sensor_seq: u64,
    /// Deadline misses since start.
    pub deadline_misses: u64,
    /// Rejected sensor frames since start (non-finite, implausible, wrong ABI).
    pub rejected_frames: u64,
    /// Faulty sensor cycles since start: frame missing for more than 1.5 periods, rejected, or
    /// frozen (the sensor watchdog's count).
    pub sensor_faults: u64,
    /// Calls into the system heap by the rt-loop process since the end of warm-up.
    pub heap_allocations_in_loop: u64,
    /// Allocations served by the rt-loop's preallocated block pool since the end of warm-up
    /// (iceoryx2's per-sample bookkeeping; see `rt_support::alloc_counter`).
    pub pool_allocations_in_loop: u64,
    /// Wake-up latency of this cycle [ns]: for clock `own` the lateness against the absolute
    /// deadline, for clock `hal` the time from the HAL's publish to the rt-loop's wake-up.
    pub wake_latency_ns: u64,
    /// Time from the HAL's publish of the sensor frame to its receipt by the rt-loop [ns].
    pub hal_to_rt_ns: u64,
    /// Compute time of the whole cycle, from wake-up to the command's publish [ns].
    pub compute_ns: u64,
    /// Per-stage compute times.
    pub stages: StageTimes,
    /// Age of the preview in use [cycles]; `u32::MAX` when none has arrived.
    pub preview_age_cycles: u32,
    /// Whether the reference is held because the preview ran out or is stale (graceful stop).
    pub reference_held: u32,
    /// Whether the rt-loop is in safe mode (too many consecutive sensor faults): it has stopped
    /// following the preview and balances over the current support.
    pub safe_mode: u32,
    /// Consecutive faulty sensor cycles up to this one.
    pub sensor_fault_streak: u32,
    /// Reference CoM [m].
    pub com_ref: [f64; 3],
    /// Estimated CoM [m].
    pub com: [f64; 3],
    /// Estimated CoM velocity [m/s].
    pub com_velocity: [f64; 3],
    /// Reference DCM [m].
    pub dcm_ref: [f64; 3],
    /// Estimated DCM [m].
    pub dcm: [f64; 3],
    /// Reference ZMP [m].
    pub zmp_ref: [f64; 3],
    /// ZMP asked for by the stabilizer's DCM feedback [m] (the reference ZMP without stabilizer).
    pub zmp_desired: [f64; 3],
    /// ZMP of the wrench the distribution gave the feet [m] (inside the support area; the
    /// reference ZMP without stabilizer).
    pub zmp_distributed: [f64; 3],
    /// Desired net contact force of the stabilizer [N] (zero without stabilizer).
    pub force_desired: [f64; 3],
    /// Iterations of the wrench-distribution QP (0 without stabilizer).
    pub qp_iterations: u32,
    /// Whether the wrench-distribution QP ended optimal (1), or not (0; also without stabilizer).
    pub qp_optimal: u32,
    /// Measured ZMP [m].
    pub zmp: [f64; 3],
    /// Measured foot wrenches in the sensor frames, `[LEFT, RIGHT]`.
    pub foot_wrench: [Wrench; 2],
    /// Estimated sole-centre positions, `[LEFT, RIGHT]` [m].
    pub sole_position: [[f64; 3]; 2],
    /// Estimated sole yaw, `[LEFT, RIGHT]` [rad].
    pub sole_yaw: [f64; 2],
    /// Vertical ground reaction force of each foot, world frame [N].
    pub foot_force_z: [f64; 2],
    /// Whether each foot is in contact (0 or 1).
    pub foot_contact: [u32; 2],
    /// Walking: the feet the footstep follower puts the robot on (0 or 1; both when standing).
    pub foot_support: [u32; 2],
    /// The reference's contact phase ([`ContactPhase::raw`]).
    pub phase: u32,
    /// Walking: the step in progress ([`PreviewSample::step`]).
    pub step: u32,
    /// Walking: the sole targets given to the IK (control-model frame), `[LEFT, RIGHT]` [m]
    /// (zero when standing).
    pub sole_target: [[f64; 3]; 2],
    /// Walking: the control-model frame from the world at the feet on the ground: horizontal
    /// translation [m] and yaw [rad], `[x, y, yaw]`.
    pub frame_offset: [f64; 3],
    /// Estimated base roll and pitch (the attitude estimator's) [rad].
    pub base_tilt: [f64; 2],
    /// Estimated base position (the observer's floating base, initial-stance frame) [m].
    pub base_position: [f64; 3],
    /// Estimated base orientation, `[w, x, y, z]`.
    pub base_orientation: [f64; 4],
    /// Foot wrenches given by the distribution, in the sole frames at the sole centres,
    /// `[LEFT, RIGHT]` (zero without stabilizer).
    pub foot_wrench_desired: [Wrench; 2],
    /// Admittance foot rotation offsets `[roll, pitch]` in the sole frames [rad].
    pub foot_rotation_offset: [[f64; 2]; 2],
    /// Admittance foot height offsets [m].
    pub foot_height_offset: [f64; 2],
    /// Admittance CoM offset, horizontal [m].
    pub com_offset: [f64; 2],
    /// DCM error `xi - xi_ref`, horizontal [m] (zero when there is no reference).
    pub dcm_error: [f64; 2],
    /// Signed distance of the measured ZMP to the edge of the support area [m], positive
    /// inside (zero when no foot is in contact).
    pub zmp_support_margin: f64,
    /// Whether the measured ZMP counts as saturated this cycle (within the saturation margin of
    /// the support edge, or outside), 0 or 1.
    pub zmp_saturated: u32,
    /// Whether a reference DCM existed this cycle (the DCM error counts), 0 or 1.
    pub dcm_error_valid: u32,
    /// Compute time of the stabilizer's parts [ns]: DCM feedback, wrench distribution,
    /// admittance, IK (zero without stabilizer).
    pub stabilizer_ns: [u32; 4],
    /// The next footholds of the preview in use, from the step in progress on: landing position
    /// [m] and yaw [rad] in the previews' frame (a walk on command re-plans them).
    pub planned_footholds: [[f64; 4]; PLANNED_FOOTHOLDS],
    /// The step of each of [`Telemetry::planned_footholds`], 0 where there is none.
    pub planned_foothold_steps: [u32; PLANNED_FOOTHOLDS],
    /// Padding, zero.
    pub reserved: u32,
}

/// Footholds a [`Telemetry`] sample shows ahead.
pub const PLANNED_FOOTHOLDS: usize = 3;

impl Telemetry {
    /// A sample with every quantity zero.
    pub const fn zeroed() -> Self {
        Self {
            header: Header::new(),
            cycle: 0,
            sensor_seq: 0,
            deadline_misses: 0,
            rejected_frames: 0,
            sensor_faults: 0,
            heap_allocations_in_loop: 0,
            pool_allocations_in_loop: 0,
            wake_latency_ns: 0,
            hal_to_rt_ns: 0,
            compute_ns: 0,
            stages: StageTimes {
                read_ns: 0,
                observer_ns: 0,
                reference_ns: 0,
                control_ns: 0,
                publish_ns: 0,
                reserved: 0,
            },
            preview_age_cycles: u32::MAX,
            reference_held: 0,
            safe_mode: 0,
            sensor_fault_streak: 0,
            com_ref: [0.0; 3],
            com: [0.0; 3],
            com_velocity: [0.0; 3],
            dcm_ref: [0.0; 3],
            dcm: [0.0; 3],
            zmp_ref: [0.0; 3],
            zmp_desired: [0.0; 3],
            zmp_distributed: [0.0; 3],
            force_desired: [0.0; 3],
            qp_iterations: 0,
            qp_optimal: 0,
            zmp: [0.0; 3],
            foot_wrench: [Wrench { force: [0.0; 3], torque: [0.0; 3] }; 2],
            sole_position: [[0.0; 3]; 2],
            sole_yaw: [0.0; 2],
            foot_force_z: [0.0; 2],
            foot_contact: [0; 2],
            foot_support: [1; 2],
            phase: 0,
            step: 0,
            sole_target: [[0.0; 3]; 2],
            frame_offset: [0.0; 3],
            base_tilt: [0.0; 2],
            base_position: [0.0; 3],
            base_orientation: [1.0, 0.0, 0.0, 0.0],
            foot_wrench_desired: [Wrench { force: [0.0; 3], torque: [0.0; 3] }; 2],
            foot_rotation_offset: [[0.0; 2]; 2],
            foot_height_offset: [0.0; 2],
            com_offset: [0.0; 2],
            dcm_error: [0.0; 2],
            zmp_support_margin: 0.0,
            zmp_saturated: 0,
            dcm_error_valid: 0,
            stabilizer_ns: [0; 4],
            planned_footholds: [[0.0; 4]; PLANNED_FOOTHOLDS],
            planned_foothold_steps: [0; PLANNED_FOOTHOLDS],
            reserved: 0,
        }
    }
}

/// What only a simulation knows, published by the loopback HAL every period on its own service,
/// for logs and tests only: the controller never reads it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::GroundTruth")]
pub struct GroundTruth {
    /// Header; `stamp_ns` is the simulated time.
    pub header: Header,
    /// Position of the floating-base link [m].
    pub base_position: [f64; 3],
    /// Orientation of the floating-base link, `[w, x, y, z]`.
    pub base_orientation: [f64; 4],
    /// Linear velocity of the floating-base link [m/s].
    pub base_linear_velocity: [f64; 3],
    /// Angular velocity of the floating-base link, world frame [rad/s].
    pub base_angular_velocity: [f64; 3],
    /// Centre of mass [m].
    pub com: [f64; 3],
    /// Centre-of-mass velocity [m/s].
    pub com_velocity: [f64; 3],
    /// Whether each foot touches the scene, `[LEFT, RIGHT]` (0 or 1).
    pub foot_contact: [u32; 2],
    /// Whether the robot has fallen (0 or 1).
    pub fell: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Sole-centre positions, `[LEFT, RIGHT]` [m].
    pub sole_position: [[f64; 3]; 2],
    /// Sole yaw, `[LEFT, RIGHT]` [rad].
    pub sole_yaw: [f64; 2],
    /// True joint positions, in the model's joint order (the first `joint_count`) [rad or m].
    pub q: [f64; MAX_JOINTS],
    /// Number of joints in `q`.
    pub joint_count: u32,
    /// Padding, zero.
    pub reserved2: u32,
}

impl GroundTruth {
    /// The true joint positions.
    pub fn joints(&self) -> &[f64] {
        &self.q[..(self.joint_count as usize).min(MAX_JOINTS)]
    }

    /// A sample with every quantity zero.
    pub const fn zeroed() -> Self {
        Self {
            header: Header::new(),
            base_position: [0.0; 3],
            base_orientation: [1.0, 0.0, 0.0, 0.0],
            base_linear_velocity: [0.0; 3],
            base_angular_velocity: [0.0; 3],
            com: [0.0; 3],
            com_velocity: [0.0; 3],
            foot_contact: [0; 2],
            fell: 0,
            reserved: 0,
            sole_position: [[0.0; 3]; 2],
            sole_yaw: [0.0; 2],
            q: [0.0; MAX_JOINTS],
            joint_count: 0,
            reserved2: 0,
        }
    }
}

/// State of the HAL, published every period for supervision and logs.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::HalStatus")]
pub struct HalStatus {
    /// Header; `stamp_ns` is the robot or simulated time.
    pub header: Header,
    /// Sensor frames published.
    pub frames_sent: u64,
    /// Commands received.
    pub commands_received: u64,
    /// Commands that did not answer the newest sensor frame (lockstep) or went back in sequence.
    pub commands_out_of_order: u64,
    /// Periods in which no new command arrived and the last one was held.
    pub commands_missed: u64,
    /// Whether the HAL is holding the last safe posture because commands stopped.
    pub holding: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl HalStatus {
    /// A status with every counter zero.
    pub const fn zeroed() -> Self {
        Self {
            header: Header::new(),
            frames_sent: 0,
            commands_received: 0,
            commands_out_of_order: 0,
            commands_missed: 0,
            holding: 0,
            reserved: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preview_sample_at_holds_the_last_sample_once_run_out() {
        let mut p = Preview::zeroed();
        p.start_cycle = 10;
        p.sample_count = 3;
        for (i, s) in p.samples.iter_mut().take(3).enumerate() {
            s.com[0] = i as f64;
        }
        assert!(p.sample_at(9).is_none());
        assert_eq!(p.sample_at(10).unwrap().com[0], 0.0);
        assert_eq!(p.sample_at(12).unwrap().com[0], 2.0);
        assert_eq!(p.sample_at(100).unwrap().com[0], 2.0);
        assert!(!p.is_exhausted_at(12));
        assert!(p.is_exhausted_at(13));
    }

    #[test]
    fn a_frame_with_a_nan_is_not_finite() {
        let mut f = SensorFrame::zeroed();
        f.joint_count = 3;
        assert!(f.is_finite());
        f.q[2] = f64::NAN;
        assert!(!f.is_finite());
        f.q[2] = 0.0;
        f.foot_wrench[RIGHT].torque[1] = f64::INFINITY;
        assert!(!f.is_finite());
    }
}

/// A velocity command for a walk on command, from its single publisher (`stack teleop`) to the
/// pattern worker (and the logger). The newest one holds until the next; `header.seq` counts
/// the publisher's commands.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hrp4::WalkCommand")]
pub struct WalkCommandMessage {
    /// Header; `flags` holds [`WalkCommandMessage::FLAG_STOP`].
    pub header: Header,
    /// Velocity in the frame of the stance: forward, leftward [m/s], turning counter-clockwise
    /// [rad/s]. The worker scales it into the robot configuration's `[walk_command]` limits.
    pub velocity: [f64; 3],
}

impl WalkCommandMessage {
    /// Stop: the feet side by side, then stand (`velocity` ignored).
    pub const FLAG_STOP: u32 = 1;

    /// A stop.
    pub const fn zeroed() -> Self {
        let mut header = Header::new();
        header.flags = Self::FLAG_STOP;
        Self { header, velocity: [0.0; 3] }
    }

    /// Whether this is a stop.
    pub fn is_stop(&self) -> bool {
        self.header.flags & Self::FLAG_STOP != 0
    }
}
