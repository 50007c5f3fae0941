//! Following a walking preview in the 5 ms loop: which feet carry the robot, where each sole
//! must be, and which foot anchors the observer, from the preview's contact phase and sole
//! targets and the swing foot's measured force ([`crate::contact_switching`]).
//!
//! * A single support of the preview starts a swing (one [`SwingMonitor`] per step); the swing
//!   foot follows the preview's trajectory, lowered by the monitor's late descent once its
//!   planned landing has passed without contact.
//! * Touchdown (early, on time or late) ends the swing: the foot counts as in contact from then
//!   on, even while the preview still says single support (early touchdown: double support
//!   starts now), and it stays where it landed (its target at the touchdown, held until it
//!   swings again), seated on the ground until it carries the robot alone: lowered onto its
//!   foothold when it touched down above it, and further while it carries nothing
//!   ([`FootstepFollower::seat`]). A foot the preview puts down but that has not touched the
//!   ground (late) does not count as in contact. A missed touchdown stops walking (the caller
//!   stands still over the support foot).
//! * Steps completed: touchdowns of the plan's swings.
//! * Two frames. The preview's targets are in the world (the plan's frame); the observer
//!   anchors on where each foot *was measured* to land (real odometry, so placement errors do
//!   not pile up in the estimate). The control model (the IK, whose joint angles are the
//!   command) lags the measured robot by its servo errors: a landed foot keeps the target it had
//!   at touchdown, and every other target (swing foot, CoM) is moved by the rigid offset between
//!   the two frames at the feet on the ground ([`FootState::offset`]: a horizontal translation
//!   and a yaw), so that the real robot goes where the plan says although position servos under
//!   load do not reach their commands and a support foot may slip (the landing yaw is the
//!   observer's, whose heading the IMU keeps: `anchor_estimate`).
//! * In a double support on two landed feet the control model is re-based on the world
//!   ([`FootState::rebase`]: its base and the held targets moved by the inverse offset, which
//!   changes no joint angle), so that the offset holds the current stance's errors only and does
//!   not pile up over a long walk.
//! * The two feet's offsets differ (each foot's servo errors and slips), so the swing foot,
//!   mapped with the support foot's, would jump at lift-off by their difference: the swing starts
//!   from where its target was and that difference fades out smoothly by the planned landing.
//!
//! Allocation-free.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_model::stance::wrap_angle;
use shm_types::{ContactPhase, PreviewSample, LEFT, RIGHT};

use crate::contact_switching::{Event, Params, SwingMonitor};

/// Change of a swing's planned end, as the preview gives it, taken for a re-timing [s] (half a
/// control period: the sample's time left is on the control grid).
const RETIMED_S: f64 = 0.5 * robot_model::scenario::CONTROL_PERIOD_S;

/// What the controller uses this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootState {
    /// Sole targets, `[LEFT, RIGHT]` (world).
    pub targets: [Isometry3<f64>; 2],
    /// Feet that carry the robot (the wrench distribution's and the admittance's contacts).
    pub contact: [bool; 2],
    /// Share of the vertical force for the left foot when both carry it.
    pub left_foot_ratio: f64,
    /// The touchdown confirmed this cycle: the foot, and where it was measured to land minus its
    /// target in the world [m] (the step's placement error).
    pub touched_down: Option<(usize, Vector3<f64>)>,
    /// Where the observer anchors each sole (world): measured landing positions.
    pub anchors: [Isometry3<f64>; 2],
    /// Control-model frame from the world at the feet on the ground: a yaw about the vertical
    /// and a horizontal translation, applied to the world targets (CoM, swing foot) to get the
    /// control model's.
    pub offset: Isometry3<f64>,
    /// A single support has begun but its swing foot, still loaded, is held on the ground until
    /// it is unloaded ([`Params::max_liftoff_delay`]): the weight is still moving.
    pub holding_liftoff: bool,
    /// The control model's frame was re-based on the world this cycle: the rigid motion (a yaw
    /// and a horizontal translation) that takes its old coordinates to the new ones, which the
    /// controller applies to its control model before its step. `targets` and `offset` are in
    /// the new coordinates already.
    pub rebase: Option<Isometry3<f64>>,
}

impl FootState {
    /// Weight of the left foot in the observer's anchor (docs/design.md §5 step 2): the left-foot ratio
    /// in double support, 1 or 0 in single support.
    pub fn anchor_weight_left(&self) -> f64 {
        match self.contact {
            [true, false] => 1.0,
            [false, true] => 0.0,
            _ => self.left_foot_ratio.clamp(0.0, 1.0),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Swinging {
    foot: usize,
    step: u32,
    monitor: SwingMonitor,
    /// Planned end of the swing [s].
    end: f64,
    /// From the first cycle in the air: its time [s], and the horizontal translation [m] and yaw
    /// [rad] from the mapped preview target to where the foot's target was ([`Swinging::blend`]).
    blend: Option<(f64, Vector3<f64>, f64)>,
    /// The landing foothold last seen for this swing, and the speed its moves since the first
    /// one seen add to the swing's speed cap [m/s].
    landing: Option<[f64; 4]>,
    extra_speed: f64,
}

impl Swinging {
    /// The swing target continuous at lift-off: the foot leaves from where its target was, and
    /// the difference to the preview's target mapped into the control model (the two feet's
    /// offsets differ by their servo errors and slips, so a swing foot mapped with the support
    /// foot's offset would jump by their difference) fades out smoothly by the planned landing.
    fn blend(&self, t: f64, target: &mut Isometry3<f64>) {
        if let Some((start, shift, yaw)) = self.blend {
            let u = ((t - start) / (self.end - start).max(robot_model::scenario::CONTROL_PERIOD_S)).clamp(0.0, 1.0);
            let fade = 1.0 - smoothstep(u);
            target.translation.vector += shift * fade;
            target.rotation = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw * fade) * target.rotation;
        }
    }
}

/// The follower's state across cycles.
#[derive(Debug, Clone)]
pub struct FootstepFollower {
    params: Params,
    swing: Option<Swinging>,
    /// Landed feet: control-model target at touchdown, measured pose in the world.
    landed: [Option<(Isometry3<f64>, Isometry3<f64>)>; 2],
    /// Height of the ground under each landed foot [m] (its landing foothold's) while it is
    /// seated ([`FootstepFollower::seat`]).
    ground: [Option<f64>; 2],
    /// The reference's share of the weight for each seated foot, the cycle before.
    seat_share: [Option<f64>; 2],
    /// Cycles each foot has carried almost nothing.
    unloaded_for: [u32; 2],
    last: Option<FootState>,
    /// Touchdowns of planned swings.
    pub steps_completed: u32,
    /// Touchdowns before the planned end by more than 2 periods.
    pub early_touchdowns: u32,
    /// Touchdowns after the planned end.
    pub late_touchdowns: u32,
    /// Forces on a swing foot before its landing window (not contacts).
    pub scuffs: u32,
    /// Time of a missed touchdown [s], after which walking stopped.
    pub missed_at: Option<f64>,
}

/// `3 u^2 - 2 u^3`: from 0 at `u = 0` to 1 at `u = 1`, with zero slope at both ends.
fn smoothstep(u: f64) -> f64 {
    u * u * (3.0 - 2.0 * u)
}

fn pose(position: [f64; 3], pitch: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(Vector3::from(position)),
        UnitQuaternion::from_euler_angles(0.0, pitch, yaw),
    )
}

impl FootstepFollower {
    /// A follower with the contact-switching thresholds `params`.
    pub fn new(params: Params) -> Self {
        Self {
            params,
            swing: None,
            landed: [None; 2],
            ground: [None; 2],
            seat_share: [None; 2],
            unloaded_for: [0; 2],
            last: None,
            steps_completed: 0,
            early_touchdowns: 0,
            late_touchdowns: 0,
            scuffs: 0,
            missed_at: None,
        }
    }

    /// Where a landed foot is in the world: measured horizontally and in yaw, at the plan's
    /// pitch of its landing and the height `ground` [m] (the plan's: the ground is where the plan
    /// says; neither the control model's offset nor a late descent below the planned landing
    /// moves it, else the observer's ground would sink by them at every late step).
    fn landing(planned: &Isometry3<f64>, measured: &Isometry3<f64>, ground: f64) -> Isometry3<f64> {
        let (_, pitch, _) = planned.rotation.euler_angles();
        let (_, _, yaw) = measured.rotation.euler_angles();
        let p = measured.translation.vector;
        pose([p.x, p.y, ground], pitch, yaw)
    }

    /// The rigid offset (a yaw and a horizontal translation) that takes the world poses of the
    /// landed feet to their control-model targets, weighted `left_weight` for the left foot:
    /// identity for a foot not landed.
    fn offset(&self, left_weight: f64) -> Isometry3<f64> {
        let weights = [left_weight, 1.0 - left_weight];
        let mut yaw = 0.0;
        for f in [LEFT, RIGHT] {
            if let Some((c, m)) = self.landed[f] {
                yaw += weights[f] * wrap_angle(c.rotation.euler_angles().2 - m.rotation.euler_angles().2);
            }
        }
        let rz = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        let mut shift = Vector3::zeros();
        for f in [LEFT, RIGHT] {
            if let Some((c, m)) = self.landed[f] {
                shift += weights[f] * (c.translation.vector - rz * m.translation.vector);
            }
        }
        // Horizontal only: heights are the plan's in both frames (a late descent below the
        // planned landing must not lower every later target).
        shift.z = 0.0;
        Isometry3::from_parts(Translation3::from(shift), rz)
    }

    /// Seats a landed foot on the ground, at the late descent's speed, from its touchdown until it
    /// carries the robot alone (the preview's next single support on it) or the reference starts
    /// to unload it (a foot that swings again first):
    /// * its held target, when it touched down above its foothold (early, on the swing's
    ///   descent), is lowered to the foothold's height;
    /// * once it has carried almost nothing (under half the lift-off force, below the wrench
    ///   distribution's least force for a foot in contact) for [`Params::reseat_after`] (longer
    ///   than a touchdown's bounce), it is lowered further, down to the late descent's depth
    ///   below the foothold.
    ///
    /// A sole that met the ground while the body was rolled towards it (the servos giving under
    /// the load after a push) otherwise rose off the ground again as the body came upright,
    /// faster than the force-difference control lowered it, and the weight could not move onto it
    /// (docs/walking.md, "Stepping to recover"). A halt's landing is not seated (it rests lightly
    /// on the ground while the weight stays on the support foot).
    fn seat(&mut self, fz: [f64; 2], phase: ContactPhase, left_foot_ratio: f64) {
        let p = self.params;
        let step = p.descent_speed * robot_model::scenario::CONTROL_PERIOD_S;
        let share = [left_foot_ratio, 1.0 - left_foot_ratio];
        for f in [LEFT, RIGHT] {
            let alone = matches!((phase, f), (ContactPhase::LeftSupport, LEFT) | (ContactPhase::RightSupport, RIGHT));
            let unloading = self.seat_share[f].is_some_and(|before| share[f] < before - 1e-9);
            if alone || unloading {
                self.ground[f] = None;
            }
            self.seat_share[f] = self.ground[f].map(|_| share[f]);
            self.unloaded_for[f] =
                if fz[f] < 0.5 * p.liftoff_force { self.unloaded_for[f].saturating_add(1) } else { 0 };
            if let (Some((target, _)), Some(ground)) = (self.landed[f].as_mut(), self.ground[f]) {
                let z = &mut target.translation.z;
                if *z > ground {
                    *z = (*z - step).max(ground);
                } else if f64::from(self.unloaded_for[f]) * robot_model::scenario::CONTROL_PERIOD_S >= p.reseat_after {
                    *z = (*z - step).max(ground - p.descent_speed * p.max_late);
                }
            }
        }
    }

    /// The state of the last update.
    pub fn last(&self) -> Option<&FootState> {
        self.last.as_ref()
    }

    /// Anchors a landed `foot` at height `z` [m] (a halt's landing: the ground is the
    /// foothold's, not the height of the arc where the foot touched down).
    pub fn set_landed_height(&mut self, foot: usize, z: f64) {
        if let Some((_, landing)) = self.landed[foot].as_mut() {
            landing.translation.z = z;
            // Not seated: the halt's landing moves the weight onto the foot itself, after resting
            // over the support foot with this one lightly on the ground.
            self.ground[foot] = None;
            if let Some(last) = self.last.as_mut() {
                last.anchors[foot].translation.z = z;
            }
        }
    }

    /// The last touchdown put a swing foot back where it took off (a halt's landing): it was not
    /// a step.
    pub fn retract_step(&mut self) {
        self.steps_completed = self.steps_completed.saturating_sub(1);
    }

    /// Notes at time `t` [s] the landing foothold `landing` the preview in use gives step
    /// `step`. When it moved since the last one seen for that step's swing (a walk on command
    /// moved it to catch a push) by `d` [m], with `tau` [s] left to the planned touchdown, the
    /// swing's speed cap rises by the peak speed of a quintic move of `d` over `tau`
    /// (`1.875 d / tau`, `tau` at least 0.1 s): the foot is not held back from the landing it was
    /// sent to, and an undisturbed swing keeps the cap.
    pub fn track_landing(&mut self, t: f64, step: u32, landing: Option<[f64; 4]>) {
        let (Some(s), Some(landing)) = (self.swing.as_mut().filter(|s| s.step == step), landing) else { return };
        if let Some(last) = s.landing {
            let d = (landing[0] - last[0]).hypot(landing[1] - last[1]);
            if d > 1e-6 {
                s.extra_speed += 1.875 * d / (s.end - t).max(0.1);
            }
        }
        s.landing = Some(landing);
    }

    /// The swing in the air (lifted, not landed): its foot and the preview's step index.
    pub fn swing_in_air(&self) -> Option<(usize, u32)> {
        self.swing.filter(|s| s.monitor.lifted() && !s.monitor.done()).map(|s| (s.foot, s.step))
    }

    /// One cycle at time `t` [s] with a walking preview sample, the feet's measured normal
    /// forces `fz` [N] and the measured sole poses (the observer's, through the support foot and
    /// the heading). `None` when the sample has no sole targets (not walking).
    pub fn update(
        &mut self,
        t: f64,
        sample: &PreviewSample,
        fz: [f64; 2],
        measured: [Isometry3<f64>; 2],
    ) -> Option<FootState> {
        if !sample.has_sole_targets() {
            return None;
        }
        if self.missed_at.is_some() {
            // Walking stopped: the feet stay as they were.
            return self.last;
        }
        let phase = ContactPhase::from_raw(sample.phase).unwrap_or(ContactPhase::DoubleSupport);
        let planned = [
            pose(sample.sole_position[LEFT], sample.sole_pitch[LEFT], sample.sole_yaw[LEFT]),
            pose(sample.sole_position[RIGHT], sample.sole_pitch[RIGHT], sample.sole_yaw[RIGHT]),
        ];
        let mut targets = planned;
        let mut contact = match phase {
            ContactPhase::DoubleSupport => [true, true],
            ContactPhase::LeftSupport => [true, false],
            ContactPhase::RightSupport => [false, true],
        };
        // A new swing.
        let swing_foot = match phase {
            ContactPhase::LeftSupport => Some(RIGHT),
            ContactPhase::RightSupport => Some(LEFT),
            ContactPhase::DoubleSupport => None,
        };
        if let Some(foot) = swing_foot {
            if self.swing.is_none_or(|s| s.step != sample.step) && self.missed_at.is_none() {
                let end = t + sample.phase_remaining;
                self.swing = Some(Swinging {
                    foot,
                    step: sample.step,
                    monitor: SwingMonitor::new(self.params, end),
                    end,
                    blend: None,
                    landing: None,
                    extra_speed: 0.0,
                });
                self.landed[foot] = None;
                self.ground[foot] = None;
            } else if let Some(s) = self.swing.as_mut().filter(|s| s.step == sample.step && !s.monitor.done()) {
                // The same swing re-timed (a walk on command moved its touchdown to catch a DCM
                // error): its touchdown window and late descent follow the new end. Its speed cap
                // stays (raised by its pace, the early pushes of docs/walking.md's sweep fell more
                // often: 9 of 13 survived 7.5 N s instead of 12).
                let end = t + sample.phase_remaining;
                if (end - s.end).abs() > RETIMED_S {
                    s.end = end;
                    s.monitor.retime(end);
                }
            }
        }
        // Frame offset at the feet on the ground (those of the last cycle: they do not change
        // while a foot swings).
        let offset = self.last.map_or(Isometry3::identity(), |last| self.offset(last.anchor_weight_left()));
        let mut touched_down = None;
        let mut holding_liftoff = false;
        if let Some(s) = self.swing.as_mut() {
            targets[s.foot] = offset * targets[s.foot];
            let f = s.foot;
            if s.blend.is_none() {
                if let Some(last) = self.last {
                    let (from, to) = (last.targets[f], targets[f]);
                    let mut shift = from.translation.vector - to.translation.vector;
                    shift.z = 0.0;
                    let yaw = wrap_angle(from.rotation.euler_angles().2 - to.rotation.euler_angles().2);
                    s.blend = Some((t, shift, yaw));
                }
            }
            s.blend(t, &mut targets[f]);
            if !s.monitor.lifted() {
                // Lift-off gate: a foot that still carries weight stays where it was, in
                // contact, while the force-difference control unloads it.
                let _ = s.monitor.update(t, fz[f]);
                // Only a foot that was a support the cycle before is held (not a foot resuming a
                // swing in the air).
                let was_support = self.last.is_some_and(|last| last.contact[f]);
                if !s.monitor.lifted() && was_support && fz[f] >= self.params.liftoff_force {
                    if let Some(last) = self.last {
                        targets[f] = last.targets[f];
                    }
                    holding_liftoff = true;
                }
            } else if !s.monitor.done() {
                // Followed at a bounded speed (a resumed, re-timed preview may jump ahead).
                if let Some(last) = self.last {
                    let from = last.targets[f].translation.vector;
                    let to = &mut targets[f].translation.vector;
                    let step = Vector3::new(to.x - from.x, to.y - from.y, 0.0);
                    let most = (self.params.max_swing_speed + s.extra_speed) * robot_model::scenario::CONTROL_PERIOD_S;
                    if step.norm() > most {
                        let limited = from + step * (most / step.norm());
                        to.x = limited.x;
                        to.y = limited.y;
                    }
                }
                // Late: keep descending below the planned landing.
                let descent = s.monitor.extra_descent(t);
                targets[f].translation.vector.z -= descent;
                let event = s.monitor.update(t, fz[f]);
                match event {
                    Event::Touchdown { early_by } if early_by > 2.0 * robot_model::scenario::CONTROL_PERIOD_S => {
                        self.early_touchdowns += 1;
                    }
                    Event::LateTouchdown { .. } => self.late_touchdowns += 1,
                    Event::TouchdownMissed => self.missed_at = Some(t),
                    Event::Scuff => self.scuffs += 1,
                    Event::Touchdown { .. } | Event::Liftoff | Event::None => {}
                }
                if let Event::Touchdown { .. } | Event::LateTouchdown { .. } = event {
                    self.steps_completed += 1;
                    // The landing foothold's height when the preview gave it (an early touchdown
                    // happens above it, on the arc's descent), else the sample's.
                    self.ground[f] = s.landing.map(|l| l[2]);
                    let ground = self.ground[f].unwrap_or(planned[f].translation.z);
                    self.landed[f] = Some((targets[f], Self::landing(&planned[f], &measured[f], ground)));
                    let mut error = measured[f].translation.vector - (offset.inverse() * targets[f]).translation.vector;
                    error.z = 0.0;
                    touched_down = Some((f, error));
                }
            }
            // In contact once landed (or while held down); not before, whatever the preview says.
            contact[f] = (s.monitor.done() || holding_liftoff) && self.missed_at.is_none();
            if s.monitor.done() && phase == ContactPhase::DoubleSupport {
                self.swing = None;
            }
        }
        // Both feet landed, no swing: re-base the control model on the world. The offset takes up
        // every step's placement and yaw error and would grow without bound over a long walk
        // (1.85 m and 0.94 rad after 290 steps back and forth); moving the whole control model
        // (its base and the held foot targets) by the inverse offset changes no joint angle and
        // brings the offset back to the identity, so that it only ever holds one stance's errors.
        let mut offset = offset;
        let mut rebase = None;
        let both_landed = self.landed[LEFT].is_some() && self.landed[RIGHT].is_some();
        if self.swing.is_none() && phase == ContactPhase::DoubleSupport && both_landed {
            let r = offset.inverse();
            for landed in self.landed.iter_mut().flatten() {
                landed.0 = r * landed.0;
            }
            offset = Isometry3::identity();
            rebase = Some(r);
        }
        self.seat(fz, phase, sample.left_foot_ratio);
        let mut anchors = targets;
        for f in [LEFT, RIGHT] {
            if let Some((target, landing)) = self.landed[f] {
                targets[f] = target;
                anchors[f] = landing;
            }
        }
        if !contact[LEFT] && !contact[RIGHT] {
            // Never both in the air: the support foot of the preview.
            contact = match phase {
                ContactPhase::RightSupport => [false, true],
                _ => [true, false],
            };
        }
        let state = FootState {
            targets,
            contact,
            left_foot_ratio: sample.left_foot_ratio,
            touched_down,
            anchors,
            offset,
            holding_liftoff,
            rebase,
        };
        self.last = Some(state);
        Some(state)
    }
}

/// A halt in a single support puts the swing foot down. When the walking preview runs out with
/// the swing foot in the air, the DCM may already be on its way to the next foothold (at a
/// single support's start 9 to 10 cm ahead of the support sole's centre, beyond its toe), so
/// that resting on the support foot alone cannot stop the robot; and a foot held just above the
/// ground where it lifted touches it as the robot sways. The swing goes on from the last preview
/// sample to a foothold of the plan (the step's landing, or its takeoff), in the time the
/// preview had left for it (at least [`HaltLanding::MIN_DURATION_S`]), and the follower lands it
/// as any other (its late descent and touchdown detection included); the robot then rests on
/// both feet.
#[derive(Debug, Clone, Copy)]
pub struct HaltLanding {
    /// The last preview sample.
    last: PreviewSample,
    foot: usize,
    start: f64,
    end: f64,
    /// The plan's foothold (world).
    landing: Isometry3<f64>,
    /// When the follower confirmed the touchdown [s].
    touchdown: Option<f64>,
    /// Whether the foothold is the step's takeoff (the foot goes back).
    back: bool,
    /// Height of the arc over the straight path [m].
    arc: f64,
}

impl HaltLanding {
    /// Share of the single support within which a swing foot counts as just lifted.
    pub const JUST_LIFTED: f64 = 0.25;
    /// Margin inside the support sole within which a DCM counts as captured by it [m].
    pub const CAPTURE_MARGIN_M: f64 = 0.02;
    /// Shortest time given to the rest of the swing [s].
    pub const MIN_DURATION_S: f64 = 0.25;
    /// Height of the arc added to the straight path from the swing's last target to the
    /// foothold [m] for a foot that had just lifted (so that it clears the ground on its way),
    /// scaled by the share of the single support left: a foot about to touch down goes straight
    /// down (lifted 3 cm again, it touched 0.3 s later while the DCM, already on its way to the
    /// foothold, was pulled back over the support foot; the robot then rocked back onto it and
    /// fell as the weight moved forward).
    pub const ARC_HEIGHT_M: f64 = 0.03;
    /// Duration of the weight transfer after the touchdown [s]: the resting reference moves from
    /// over the support sole to over both soles (as long as the plan's initial double support).
    pub const TRANSFER_S: f64 = 0.6;

    /// Whether resting on `support` alone can stop the robot: its DCM `dcm` (world) lies on the
    /// sole, [`HaltLanding::CAPTURE_MARGIN_M`] inside its edges.
    pub fn captures(support: &crate::wrench_distribution::Foot, dcm: &Vector3<f64>) -> bool {
        let p = support.pose.inverse_transform_point(&nalgebra::Point3::from(*dcm));
        let m = Self::CAPTURE_MARGIN_M;
        p.x > support.x[0] + m && p.x < support.x[1] - m && p.y > support.y[0] + m && p.y < support.y[1] - m
    }

    /// The swinging foot.
    pub fn foot(&self) -> usize {
        self.foot
    }

    /// Whether the follower confirmed the touchdown.
    pub fn has_touched_down(&self) -> bool {
        self.touchdown.is_some()
    }

    /// The foothold the foot is put down on (world).
    pub fn foothold(&self) -> &Isometry3<f64> {
        &self.landing
    }

    /// Height of the foothold [m].
    pub fn ground_height(&self) -> f64 {
        self.landing.translation.z
    }

    /// The rest of the swing of `foot` from the last preview sample `last` at time `t` [s] onto
    /// `landing`, the step's takeoff foothold when `back`, of a single support lasting
    /// `single_support` [s].
    pub fn new(
        last: &PreviewSample,
        foot: usize,
        landing: Isometry3<f64>,
        t: f64,
        back: bool,
        single_support: f64,
    ) -> Self {
        let end = t + last.phase_remaining.max(Self::MIN_DURATION_S);
        let left = if single_support > 0.0 { (last.phase_remaining / single_support).clamp(0.0, 1.0) } else { 1.0 };
        let arc = Self::ARC_HEIGHT_M * left;
        Self { last: *last, foot, start: t, end, landing, touchdown: None, back, arc }
    }

    /// Whether the foot goes back onto the step's takeoff foothold.
    pub fn went_back(&self) -> bool {
        self.back
    }

    /// Whether the foot has landed and the weight transfer onto both feet is over at `t` [s].
    pub fn settled(&self, t: f64) -> bool {
        self.touchdown.is_some_and(|t0| t >= t0 + Self::TRANSFER_S)
    }

    /// The follower confirmed the touchdown at `t` [s].
    pub fn touched_down(&mut self, t: f64) {
        self.touchdown.get_or_insert(t);
    }

    /// Progress of the weight transfer onto both feet at `t` [s], smoothstep from 0 at the
    /// touchdown to 1 [`HaltLanding::TRANSFER_S`] later; `None` before the touchdown.
    pub fn transfer(&self, t: f64) -> Option<f64> {
        self.touchdown.map(|t0| smoothstep(((t - t0) / Self::TRANSFER_S).clamp(0.0, 1.0)))
    }

    /// The preview sample at time `t` [s]: the last one with the swing foot's target moved on
    /// (smoothstep horizontally and in yaw, with an arc), the phase's remaining time counting down.
    pub fn sample(&self, t: f64) -> PreviewSample {
        let u = ((t - self.start) / (self.end - self.start)).clamp(0.0, 1.0);
        let smooth = smoothstep(u);
        let mut s = self.last;
        let f = self.foot;
        let from = Vector3::from(self.last.sole_position[f]);
        let to = self.landing.translation.vector;
        let mut p = from + (to - from) * smooth;
        p.z += self.arc * 4.0 * u * (1.0 - u);
        s.sole_position[f] = p.into();
        let yaw = self.landing.rotation.euler_angles().2;
        s.sole_yaw[f] = self.last.sole_yaw[f] + wrap_angle(yaw - self.last.sole_yaw[f]) * smooth;
        s.sole_pitch[f] = self.last.sole_pitch[f] * (1.0 - smooth);
        s.phase_remaining = self.end - t;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;
    /// Measured soles for the tests that do not look at them.
    const ORIGIN: [Isometry3<f64>; 2] = [Isometry3::from_parts(
        nalgebra::Translation { vector: Vector3::new(0.0, 0.0, 0.0) },
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.0, 0.0, 0.0, 0.0)),
    ); 2];

    fn sample(phase: ContactPhase, step: u32, remaining: f64, right_z: f64) -> PreviewSample {
        let mut s = PreviewSample::zeroed();
        s.phase = phase.raw();
        s.step = step;
        s.phase_remaining = remaining;
        s.sole_position = [[0.0, 0.07, 0.0], [0.2, -0.07, right_z]];
        s.sole_yaw = [0.0; 2];
        s.left_foot_ratio = if phase == ContactPhase::LeftSupport { 1.0 } else { 0.5 };
        s
    }

    fn follower() -> FootstepFollower {
        FootstepFollower::new(Params::for_mass(40.0))
    }

    /// Weight of the 40 kg robot of these tests [N].
    const WEIGHT: f64 = 40.0 * 9.81;

    /// A follower 4 periods into the right foot's 0.8 s swing (lifted off), and the time.
    fn lifted_off() -> (FootstepFollower, f64) {
        let mut f = follower();
        let mut t = 0.0;
        for _ in 0..4 {
            f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.05), [WEIGHT, 0.0], ORIGIN);
            t += DT;
        }
        (f, t)
    }

    /// [`lifted_off`], then the right foot touches down at the end of its swing, measured at
    /// `measured`: the follower, its last state and the time after.
    fn right_landed(measured: [Isometry3<f64>; 2]) -> (FootstepFollower, FootState, f64) {
        let (mut f, _) = lifted_off();
        let mut t = 0.79;
        let mut state = None;
        for _ in 0..3 {
            state = f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.0), [WEIGHT / 2.0; 2], measured);
            t += DT;
        }
        assert_eq!(f.steps_completed, 1);
        (f, state.expect("walking"), t)
    }

    #[test]
    fn the_standing_pattern_is_not_followed() {
        assert!(follower().update(0.0, &PreviewSample::zeroed(), [200.0; 2], ORIGIN).is_none());
    }

    #[test]
    fn a_swing_on_time_completes_a_step_and_the_foot_rejoins_the_support() {
        let mut f = follower();
        let weight = 40.0 * 9.81;
        // Liftoff, 0.8 s of swing, landing at the planned end.
        let mut t = 0.0;
        while t < 0.8 - 1e-9 {
            let s = sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.05);
            let state = f.update(t, &s, [weight, 0.0], ORIGIN).unwrap();
            assert_eq!(state.contact, [true, false], "t={t}");
            assert_eq!(state.anchor_weight_left(), 1.0);
            t += DT;
        }
        let state = f.update(t, &sample(ContactPhase::DoubleSupport, 1, 0.2, 0.0), [weight / 2.0; 2], ORIGIN).unwrap();
        assert_eq!(f.steps_completed, 0, "one loaded period is not a touchdown");
        assert_eq!(state.contact, [true, false]);
        t += DT;
        let state = f.update(t, &sample(ContactPhase::DoubleSupport, 1, 0.2, 0.0), [weight / 2.0; 2], ORIGIN).unwrap();
        assert_eq!(f.steps_completed, 1);
        assert_eq!(state.contact, [true, true]);
        assert_eq!(f.late_touchdowns, 1, "landed 1 period after the planned end");
    }

    #[test]
    fn an_early_touchdown_starts_the_double_support_and_holds_the_foot_where_it_landed() {
        let (mut f, _) = lifted_off();
        let weight = WEIGHT;
        // Move to 0.1 s before the planned end, foot still 2 cm up in the plan, and it lands.
        let mut t = 0.7;
        let mut last = None;
        for _ in 0..3 {
            last =
                f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.02), [weight * 0.7, weight * 0.3], ORIGIN);
            t += DT;
        }
        let state = last.unwrap();
        assert_eq!(f.steps_completed, 1);
        assert_eq!(f.early_touchdowns, 1);
        assert_eq!(state.contact, [true, true]);
        // The plan goes on lowering the foot: the target stays where it landed.
        let state = f
            .update(t, &sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.005), [weight * 0.7, weight * 0.3], ORIGIN)
            .unwrap();
        assert!((state.targets[RIGHT].translation.z - 0.02).abs() < 1e-12);
    }

    /// [`lifted_off`] with step 1's landing foothold on the ground (z 0), then the right foot
    /// touches down 2 cm above it, 0.1 s early, still in the single support: the follower and
    /// the time after.
    fn right_landed_early() -> (FootstepFollower, f64) {
        let (mut f, _) = lifted_off();
        let mut t = 0.7;
        for _ in 0..3 {
            f.track_landing(t, 1, Some([0.2, -0.07, 0.0, 0.0]));
            f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.02), [WEIGHT * 0.7, WEIGHT * 0.3], ORIGIN);
            t += DT;
        }
        assert_eq!(f.early_touchdowns, 1);
        (f, t)
    }

    #[test]
    fn a_foot_landed_early_above_its_foothold_is_lowered_onto_it_at_the_descent_speed() {
        let (mut f, mut t) = right_landed_early();
        let p = Params::for_mass(40.0);
        let z = |f: &FootstepFollower| f.last().unwrap().targets[RIGHT].translation.z;
        let anchor = f.last().unwrap().anchors[RIGHT].translation.z;
        assert_eq!(anchor, 0.0, "the observer anchors the foot on its foothold, not 2 cm above it");
        let landed = z(&f);
        // Loaded (30 % of the weight), the held target goes down by the late descent's speed each
        // period, to the foothold's height and not beyond.
        let mut heights = Vec::new();
        for _ in 0..100 {
            f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.0), [WEIGHT * 0.7, WEIGHT * 0.3], ORIGIN);
            heights.push(z(&f));
            t += DT;
        }
        let step = p.descent_speed * DT;
        assert!((landed - heights[0] - step).abs() < 1e-12, "{landed} then {}", heights[0]);
        assert!(heights.windows(2).all(|w| w[1] <= w[0] && w[0] - w[1] <= step + 1e-12));
        assert_eq!(*heights.last().unwrap(), 0.0);
    }

    #[test]
    fn a_seated_foot_that_carries_nothing_is_lowered_further_once_unloaded_long_enough() {
        let p = Params::for_mass(40.0);
        let z = |f: &FootstepFollower| f.last().unwrap().targets[RIGHT].translation.z;
        // Loaded until on its foothold (0.02 m at 0.25 mm a period: 80 periods).
        let on_foothold = |unloaded: u32| {
            let (mut f, mut t) = right_landed_early();
            for _ in 0..80 {
                f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.0), [WEIGHT * 0.7, WEIGHT * 0.3], ORIGIN);
                t += DT;
            }
            assert_eq!(z(&f), 0.0);
            // The robot rolls away from it: the foot carries nothing for `unloaded` periods.
            for _ in 0..unloaded {
                f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.1, 0.0), [WEIGHT, 2.0], ORIGIN);
                t += DT;
            }
            z(&f)
        };
        let wait = (p.reseat_after / DT).round() as u32;
        // A bounce shorter than the wait moves nothing.
        assert_eq!(on_foothold(wait - 1), 0.0);
        // Past it, the target goes down at the descent speed.
        let step = p.descent_speed * DT;
        assert!((on_foothold(wait + 3) + 4.0 * step).abs() < 1e-12, "{}", on_foothold(wait + 3));
        // And no deeper than the late descent's depth below the foothold.
        let depth = p.descent_speed * p.max_late;
        assert!((on_foothold(wait + 200) + depth).abs() < 1e-12, "{}", on_foothold(wait + 200));
    }

    #[test]
    fn a_foot_the_reference_unloads_or_carrying_the_robot_alone_is_no_longer_seated() {
        let unloaded_after = |next: ContactPhase, ratio: f64| {
            let (mut f, mut t) = right_landed_early();
            let mut s = sample(next, 2, 0.5, 0.0);
            s.left_foot_ratio = ratio;
            // The reference's share for the right foot falls from 0.5 (or it carries alone),
            // then the foot carries nothing for 0.5 s.
            for k in 0..100 {
                let fz = if k < 2 { [WEIGHT * 0.5; 2] } else { [WEIGHT, 0.0] };
                f.update(t, &s, fz, ORIGIN);
                s.left_foot_ratio = (s.left_foot_ratio + 0.01).min(1.0);
                t += DT;
            }
            f.last().unwrap().targets[RIGHT].translation.z
        };
        // Lowered from 2 cm to the foothold in a double support whose ratio keeps the right
        // foot's share; not below it once unloaded by the reference.
        let (mut f, mut t) = right_landed_early();
        let mut s = sample(ContactPhase::DoubleSupport, 1, 0.2, 0.0);
        s.left_foot_ratio = 0.2;
        for _ in 0..100 {
            f.update(t, &s, [WEIGHT * 0.7, WEIGHT * 0.3], ORIGIN);
            t += DT;
        }
        assert_eq!(f.last().unwrap().targets[RIGHT].translation.z, 0.0);
        let unloaded = unloaded_after(ContactPhase::DoubleSupport, 0.5);
        assert!(unloaded > 0.0, "the unloading reference stops the seating: {unloaded}");
        let alone = unloaded_after(ContactPhase::RightSupport, 0.0);
        assert!(alone > 0.0, "a single support on the foot ends it: {alone}");
    }

    #[test]
    fn a_swing_re_timed_in_the_air_has_its_touchdown_window_and_late_descent_follow() {
        // Re-timed 0.2 s sooner, to land at 0.6 s: a contact at 0.5 s is its touchdown (the
        // window of the planned 0.8 s would have taken it for a scuff).
        let (mut f, mut t) = lifted_off();
        while t < 0.5 - 1e-9 {
            f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.6 - t, 0.02), [WEIGHT, 0.0], ORIGIN);
            t += DT;
        }
        for _ in 0..2 {
            f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.6 - t, 0.01), [WEIGHT / 2.0; 2], ORIGIN);
            t += DT;
        }
        assert_eq!((f.steps_completed, f.scuffs, f.early_touchdowns), (1, 0, 1));
        // Re-timed 0.15 s later: still in the air after 0.8 s, the foot follows the plan down
        // instead of descending below it, and lands at 0.95 s.
        let (mut f, mut t) = lifted_off();
        while t < 0.95 - 1e-9 {
            let z = 0.02 * (0.95 - t) / 0.95;
            let state = f.update(t, &sample(ContactPhase::LeftSupport, 1, 0.95 - t, z), [WEIGHT, 0.0], ORIGIN).unwrap();
            assert!((state.targets[RIGHT].translation.z - z).abs() < 1e-12, "t = {t}: no late descent");
            t += DT;
        }
        for _ in 0..2 {
            f.update(t, &sample(ContactPhase::DoubleSupport, 1, 0.2, 0.0), [WEIGHT / 2.0; 2], ORIGIN);
            t += DT;
        }
        assert_eq!(f.steps_completed, 1);
        assert!(f.missed_at.is_none());
    }

    #[test]
    fn a_late_foot_descends_and_a_missed_touchdown_stops_walking() {
        let (mut f, _) = lifted_off();
        let weight = WEIGHT;
        let mut t = 0.8;
        let mut lowest: f64 = 1.0;
        while t < 1.2 {
            let state = f.update(t, &sample(ContactPhase::DoubleSupport, 1, 0.2, 0.0), [weight, 0.0], ORIGIN).unwrap();
            assert_eq!(state.contact, [true, false], "the foot is not down: not a support");
            lowest = lowest.min(state.targets[RIGHT].translation.z);
            t += DT;
        }
        assert!(lowest < -0.005, "the foot was lowered below the plan: {lowest}");
        assert!(f.missed_at.is_some());
        assert_eq!(f.steps_completed, 0);
    }

    #[test]
    fn a_foot_measured_ahead_of_its_target_anchors_the_observer_there_and_shifts_the_next_targets() {
        let weight = WEIGHT;
        // The right foot lands 1 cm further forward than its target (x = 0.2).
        let measured = [pose([0.0, 0.07, 0.0], 0.0, 0.0), pose([0.21, -0.07, 0.0], 0.0, 0.0)];
        let (mut f, state, t) = right_landed(measured);
        // The control model's foot stays at its target; the observer anchors on the measurement.
        assert!((state.targets[RIGHT].translation.x - 0.2).abs() < 1e-12);
        assert!((state.anchors[RIGHT].translation.x - 0.21).abs() < 1e-12);
        // Once the right foot alone carries the robot, the left foot's swing target is shifted
        // by the control-minus-world offset of the right foot, -1 cm.
        let mut s = sample(ContactPhase::RightSupport, 2, 0.8, 0.0);
        s.sole_position[LEFT] = [0.4, 0.07, 0.05];
        s.left_foot_ratio = 0.0;
        // (At the planned landing, 0.8 s on: the swing leaves from where the foot was.)
        let mut state = None;
        for k in 0..=160 {
            s.phase_remaining = 0.8 - f64::from(k) * DT;
            state = f.update(t + f64::from(k) * DT, &s, [0.0, weight], measured);
        }
        let state = state.unwrap();
        assert!((state.offset.translation.x + 0.01).abs() < 1e-12, "{:?}", state.offset);
        assert!((state.targets[LEFT].translation.x - 0.39).abs() < 1e-12);
    }

    /// Two steps that each land 1 cm ahead of their targets, then a double support: the control
    /// model's frame is re-based on the world (the offset back to the identity, the held targets
    /// moved rigidly, their relative pose kept), so the offset does not pile up step after step.
    #[test]
    fn a_double_support_on_two_landed_feet_re_bases_the_control_model_on_the_world() {
        let weight = WEIGHT;
        // The right foot lands at x = 0.21 for its target 0.2.
        let mut measured = [pose([0.0, 0.07, 0.0], 0.0, 0.0), pose([0.21, -0.07, 0.0], 0.0, 0.0)];
        let (mut f, _, mut t) = right_landed(measured);
        // The left foot swings to x = 0.4 and lands at 0.41 (the offset of the right foot, -1 cm,
        // takes its target to 0.39: it lands 2 cm ahead of that).
        let mut s = sample(ContactPhase::RightSupport, 2, 0.8, 0.0);
        s.sole_position[LEFT] = [0.4, 0.07, 0.0];
        s.left_foot_ratio = 0.0;
        let start = t;
        while f.steps_completed < 2 && t < start + 1.2 {
            s.phase_remaining = (start + 0.8 - t).max(0.0);
            let down = t - start > 0.75;
            if down {
                measured[LEFT] = pose([0.41, 0.07, 0.0], 0.0, 0.0);
            }
            let fz = if down { [weight / 2.0; 2] } else { [0.0, weight] };
            f.update(t, &s, fz, measured);
            t += DT;
        }
        assert_eq!(f.steps_completed, 2, "the left foot landed");
        let before = *f.last().unwrap();
        assert!(before.offset.translation.vector.norm() > 0.005, "an offset to re-base: {:?}", before.offset);
        let relative = before.targets[LEFT].inverse() * before.targets[RIGHT];
        // A double support on both landed feet.
        let mut ds = sample(ContactPhase::DoubleSupport, 2, 0.2, 0.0);
        ds.sole_position[LEFT] = [0.4, 0.07, 0.0];
        let state = f.update(t, &ds, [weight / 2.0; 2], measured).unwrap();
        let rebase = state.rebase.expect("re-based");
        assert!((rebase.translation.vector + before.offset.translation.vector).norm() < 1e-3, "{rebase:?}");
        assert_eq!(state.offset, Isometry3::identity());
        for foot in [LEFT, RIGHT] {
            let moved = rebase * before.targets[foot];
            assert!((moved.translation.vector - state.targets[foot].translation.vector).norm() < 1e-12);
        }
        let kept = state.targets[LEFT].inverse() * state.targets[RIGHT];
        assert!(
            (kept.translation.vector - relative.translation.vector).norm() < 1e-12,
            "the feet keep their relative pose"
        );
        // The offset is the two feet's blended by the observer's weight of the cycle before, which
        // moves from the single support's (all on the right foot) to the double support's (half):
        // the next cycle re-bases by that change only, and then, the weight held, by nothing.
        let next = f.update(t + DT, &ds, [weight / 2.0; 2], measured).unwrap();
        let change = next.rebase.expect("still in the double support");
        assert!(change.translation.vector.norm() < 0.01, "{change:?}");
        let held = f.update(t + 2.0 * DT, &ds, [weight / 2.0; 2], measured).unwrap();
        let none = held.rebase.expect("still in the double support");
        assert!(none.translation.vector.norm() < 1e-12 && none.rotation.angle() < 1e-12, "{none:?}");
    }

    #[test]
    fn a_loaded_swing_foot_is_held_down_until_unloaded_then_lifts() {
        let mut f = follower();
        // A double support on both feet, then the single support begins with 40 % of the weight
        // still on the right foot.
        f.update(0.0, &sample(ContactPhase::DoubleSupport, 1, 0.2, 0.0), [0.5 * WEIGHT; 2], ORIGIN);
        let mut t = DT;
        for k in 0..6 {
            let s = sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.01 * f64::from(k));
            let state = f.update(t, &s, [0.6 * WEIGHT, 0.4 * WEIGHT], ORIGIN).unwrap();
            assert_eq!(state.contact, [true, true], "held in contact at t={t}");
            assert!(state.holding_liftoff);
            assert_eq!(state.targets[RIGHT].translation.z, 0.0, "held on the ground, not lifted to the preview's");
            t += DT;
        }
        // Unloaded: confirmed over two periods, then it follows the preview's swing.
        let mut state = None;
        for _ in 0..3 {
            let s = sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.05);
            state = f.update(t, &s, [WEIGHT, 0.0], ORIGIN);
            t += DT;
        }
        let state = state.unwrap();
        assert_eq!(state.contact, [true, false]);
        assert!(!state.holding_liftoff);
        assert!((state.targets[RIGHT].translation.z - 0.05).abs() < 1e-12);
    }

    #[test]
    fn a_swing_foot_resuming_in_the_air_is_not_held_down() {
        // A single support whose swing foot was not a support the cycle before (a walk resumed
        // after a halt with the foot in the air) lifts at once, whatever the force reads.
        let mut f = follower();
        let s = sample(ContactPhase::LeftSupport, 1, 0.4, 0.03);
        let state = f.update(0.0, &s, [0.7 * WEIGHT, 0.3 * WEIGHT], ORIGIN).unwrap();
        assert!(!state.holding_liftoff);
        assert_eq!(state.contact, [true, false]);
    }

    #[test]
    fn a_foot_that_stays_loaded_is_let_go_after_the_longest_delay() {
        let mut f = follower();
        let delay = Params::for_mass(40.0).max_liftoff_delay;
        f.update(0.0, &sample(ContactPhase::DoubleSupport, 1, 0.2, 0.0), [0.5 * WEIGHT; 2], ORIGIN);
        let start = DT;
        let mut t = start;
        let mut released_at = None;
        while t < 0.3 {
            let s = sample(ContactPhase::LeftSupport, 1, 0.8 - t, 0.02);
            let state = f.update(t, &s, [0.7 * WEIGHT, 0.3 * WEIGHT], ORIGIN).unwrap();
            if !state.holding_liftoff && released_at.is_none() {
                released_at = Some(t);
            }
            t += DT;
        }
        let released = released_at.expect("released");
        assert!((released - start - delay).abs() <= DT + 1e-9, "released at {released} s, delay {delay} s");
    }

    #[test]
    fn a_swing_target_that_jumps_is_followed_at_the_bounded_speed() {
        let (mut f, mut t) = lifted_off();
        let most = Params::for_mass(40.0).max_swing_speed * DT;
        let before = f.last().unwrap().targets[RIGHT].translation.x;
        // The preview now puts the swing foot 0.2 m further (a resumed, re-timed walk).
        let mut s = sample(ContactPhase::LeftSupport, 1, 0.4, 0.05);
        s.sole_position[RIGHT][0] = before + 0.2;
        let mut xs = Vec::new();
        for _ in 0..40 {
            xs.push(f.update(t, &s, [WEIGHT, 0.0], ORIGIN).unwrap().targets[RIGHT].translation.x);
            t += DT;
        }
        assert!((xs[0] - (before + most)).abs() < 1e-12, "one bounded step: {} from {before}", xs[0]);
        assert!(xs.windows(2).all(|w| w[1] - w[0] <= most + 1e-12));
        assert!((xs[39] - (before + 0.2)).abs() < 1e-12, "reached: {}", xs[39]);
    }

    #[test]
    fn a_swing_whose_landing_moves_in_the_air_is_followed_faster() {
        // The target jumps 0.2 m, as above, 0.78 s before the planned touchdown (at 0.8 s); the
        // landing foothold of step 1 moved by 0.2 m too, or stayed, or another step's moved.
        let first_step = |moved: [f64; 4], step: u32| {
            let (mut f, t) = lifted_off();
            f.track_landing(t, 1, Some([0.3, -0.07, 0.0, 0.0]));
            f.track_landing(t, step, Some(moved));
            let before = f.last().unwrap().targets[RIGHT].translation.x;
            let mut s = sample(ContactPhase::LeftSupport, 1, 0.4, 0.05);
            s.sole_position[RIGHT][0] = before + 0.2;
            (f.update(t, &s, [WEIGHT, 0.0], ORIGIN).unwrap().targets[RIGHT].translation.x - before, t)
        };
        let most = Params::for_mass(40.0).max_swing_speed * DT;
        let (stayed, _) = first_step([0.3, -0.07, 0.0, 0.0], 1);
        assert!((stayed - most).abs() < 1e-12, "{stayed} for {most}");
        let (other, _) = first_step([0.5, -0.07, 0.0, 0.0], 2);
        assert!((other - most).abs() < 1e-12, "another step's landing: {other}");
        let (moved, t) = first_step([0.5, -0.07, 0.0, 0.0], 1);
        let faster = most + 1.875 * 0.2 / (0.8 - t) * DT;
        assert!((moved - faster).abs() < 1e-12, "{moved} for {faster}");
    }

    #[test]
    fn a_foot_measured_turned_turns_the_next_swing_target_about_it() {
        // The right foot lands 1 cm ahead of its target and turned by -0.05 rad (the robot
        // slipped in yaw): the left foot's next target, in the control model, is where the plan
        // puts it relative to where the right foot really is.
        let measured = [pose([0.0, 0.07, 0.0], 0.0, 0.0), pose([0.21, -0.07, 0.0], 0.0, -0.05)];
        let (mut f, _, t) = right_landed(measured);
        let mut s = sample(ContactPhase::RightSupport, 2, 0.8, 0.0);
        s.sole_position[LEFT] = [0.4, 0.07, 0.05];
        s.sole_yaw[LEFT] = 0.1;
        s.left_foot_ratio = 0.0;
        // At the planned landing, 0.8 s on (the swing leaves from where the foot was).
        let mut state = None;
        for k in 0..=160 {
            s.phase_remaining = 0.8 - f64::from(k) * DT;
            state = f.update(t + f64::from(k) * DT, &s, [0.0, WEIGHT], measured);
        }
        let state = state.unwrap();
        assert!((state.anchors[RIGHT].rotation.euler_angles().2 + 0.05).abs() < 1e-12, "anchored at the measured yaw");
        let planned_left = pose([0.4, 0.07, 0.05], 0.0, 0.1);
        // The left target relative to the right foot's control-model target, against the
        // planned left sole relative to the measured right sole.
        let control = state.targets[RIGHT].inverse() * state.targets[LEFT];
        let world = measured[RIGHT].inverse() * planned_left;
        assert!((control.translation.vector - world.translation.vector).norm() < 1e-12, "{control:?} vs {world:?}");
        assert!(control.rotation.angle_to(&world.rotation) < 1e-12);
    }

    #[test]
    fn a_swing_leaves_from_where_its_foot_was_and_ends_on_the_mapped_target() {
        // The left foot landed 1 cm to the right of and turned 0.04 rad from its target; the
        // right foot lands on its target: their offsets differ. The left foot's next swing
        // starts at its held target (no jump) and ends where the right foot's offset maps the
        // preview's landing.
        let mut f = follower();
        let mut s = sample(ContactPhase::DoubleSupport, 1, 0.2, 0.0);
        s.sole_position[RIGHT] = [0.0, -0.07, 0.0];
        // Step 1: the left foot swings and lands measured off its target.
        let mut t = 0.0;
        let mut swing = sample(ContactPhase::RightSupport, 1, 0.8, 0.05);
        swing.sole_position[RIGHT] = [0.0, -0.07, 0.0];
        swing.sole_position[LEFT] = [0.2, 0.07, 0.0];
        swing.left_foot_ratio = 0.0;
        let off = [pose([0.2, 0.06, 0.0], 0.0, 0.04), pose([0.0, -0.07, 0.0], 0.0, 0.0)];
        while t < 0.8 {
            swing.phase_remaining = 0.8 - t;
            let fz = if t < 0.75 { [0.0, WEIGHT] } else { [WEIGHT / 2.0; 2] };
            f.update(t, &swing, fz, off);
            t += DT;
        }
        assert_eq!(f.steps_completed, 1);
        // Double support, then the right foot swings (the left carries): no jump of the right.
        s.left_foot_ratio = 1.0;
        s.sole_position[LEFT] = [0.2, 0.07, 0.0];
        let held = f.update(t, &s, [WEIGHT, 0.0], off).unwrap().targets[RIGHT];
        t += DT;
        let end = t + 0.8;
        let mut right = sample(ContactPhase::LeftSupport, 2, 0.8, 0.0);
        right.sole_position[LEFT] = [0.2, 0.07, 0.0];
        right.left_foot_ratio = 1.0;
        let mut first = None;
        let mut last = None;
        while t < end - 1e-9 {
            right.phase_remaining = end - t;
            // The preview's swing: from (0, -0.07) to (0.4, -0.07), 5 cm up mid-way.
            let u = 1.0 - (end - t) / 0.8;
            right.sole_position[RIGHT] = [0.4 * u, -0.07, 0.05 * (std::f64::consts::PI * u).sin()];
            let state = f.update(t, &right, [WEIGHT, 0.0], off).unwrap();
            first.get_or_insert(state.targets[RIGHT]);
            last = Some(state);
            t += DT;
        }
        let first = first.unwrap();
        let jump = (first.translation.vector - held.translation.vector).xy().norm();
        assert!(jump < 0.4 * 1.2 * DT + 1e-9, "left from its held target: {jump} m");
        assert!(first.rotation.angle_to(&held.rotation) < 0.005, "and its held yaw");
        // At the planned landing: the preview's landing mapped by the left foot's offset.
        let state = last.unwrap();
        let mapped = state.offset * pose(right.sole_position[RIGHT], 0.0, 0.0);
        let end_error = (state.targets[RIGHT].translation.vector - mapped.translation.vector).xy().norm();
        assert!(end_error < 0.002, "ends on the mapped target: {end_error} m");
        assert!(state.targets[RIGHT].rotation.angle_to(&mapped.rotation) < 0.002);
        assert!(state.offset.rotation.angle() > 0.03, "the offsets differ by the left foot's turn");
    }

    #[test]
    fn a_halt_landing_continues_the_swing_from_the_last_sample_onto_the_foothold() {
        let mut last = sample(ContactPhase::LeftSupport, 1, 0.6, 0.01);
        last.sole_yaw[RIGHT] = 0.02;
        let landing = pose([0.3, -0.08, 0.0], 0.0, 0.1);
        // Just lifted: 0.6 s of a 0.6 s single support left, the whole arc.
        let h = HaltLanding::new(&last, RIGHT, landing, 2.0, false, 0.6);
        let start = h.sample(2.0);
        assert_eq!(start.sole_position[RIGHT], last.sole_position[RIGHT], "continuous with the last sample");
        assert!((start.sole_yaw[RIGHT] - 0.02).abs() < 1e-12);
        assert!((start.phase_remaining - 0.6).abs() < 1e-12);
        let mid = h.sample(2.3);
        assert!(mid.sole_position[RIGHT][2] > 0.01 + 0.5 * HaltLanding::ARC_HEIGHT_M, "clears the ground mid-way");
        let end = h.sample(2.6);
        let p = Vector3::from(end.sole_position[RIGHT]);
        assert!((p - landing.translation.vector).norm() < 1e-12, "on the foothold: {p:?}");
        assert!((end.sole_yaw[RIGHT] - 0.1).abs() < 1e-12);
        assert_eq!(end.sole_position[LEFT], last.sole_position[LEFT], "the support foot stays");
        // A halt at the very end of the swing still gets the shortest duration.
        last.phase_remaining = 0.01;
        let late = HaltLanding::new(&last, RIGHT, landing, 2.0, false, 0.6);
        assert!((late.sample(2.0).phase_remaining - HaltLanding::MIN_DURATION_S).abs() < 1e-12);
        // ... and goes almost straight down: an arc of 1/60 of the whole, 0.5 mm.
        let mid = late.sample(2.0 + 0.5 * HaltLanding::MIN_DURATION_S);
        let straight = 0.5 * (0.01 + landing.translation.z);
        assert!((mid.sole_position[RIGHT][2] - straight - HaltLanding::ARC_HEIGHT_M / 60.0).abs() < 1e-9);
    }

    #[test]
    fn a_support_sole_captures_a_dcm_on_it_with_the_margin_and_not_beyond() {
        let support = crate::wrench_distribution::Foot {
            pose: pose([1.0, 0.1, 0.0], 0.0, 0.0),
            x: [-0.08, 0.08],
            y: [-0.03, 0.05],
        };
        assert!(HaltLanding::captures(&support, &Vector3::new(1.0, 0.1, 0.8)));
        assert!(HaltLanding::captures(&support, &Vector3::new(1.05, 0.12, 0.8)));
        assert!(!HaltLanding::captures(&support, &Vector3::new(1.07, 0.1, 0.8)), "within 2 cm of the toe");
        assert!(!HaltLanding::captures(&support, &Vector3::new(1.1, 0.1, 0.8)), "9-10 cm ahead: beyond the toe");
        assert!(!HaltLanding::captures(&support, &Vector3::new(1.0, 0.14, 0.8)), "beside the sole");
    }
}
