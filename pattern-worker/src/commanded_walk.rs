//! A walk on command (docs/walking.md, "Walking on command"): the footsteps of the command in
//! force, planned a few steps ahead ([`crate::command_steps`]) and re-planned as it changes,
//! walked by the scenario's generator along their timeline ([`WalkingPattern`]).
//!
//! The walk is a plan that grows: its stance and gait (durations, heights) are the scenario's
//! plan, which lists only the initial stance. At each request, the steps whose double support
//! has begun keep their footholds; when the command changed, or fewer steps than
//! `walk_command.steps_ahead` lie ahead, the others are placed again from the command and the
//! timeline is laid out anew. A stop puts the swing foot of the next step beside the other one;
//! standing after it, a new command starts a new walk from that stance, its steps numbered on
//! (the rt-loop counts them). The caller hands each request the command in force: a scenario's
//! script looked up at the request's control time ([`scripted`], so that a lockstep run is
//! deterministic), or the newest one `stack teleop` published.
//!
//! A halt (the rt-loop's preview ran out) ends the walk on the stance the halted requests give
//! (the rt-loop puts every swing in the air down); once the rt-loop asks again from rest, a walk
//! command in force starts a new walk from there. A worker restarted mid-walk answers nothing
//! until then ([`CommandedWalk::can_answer`]).

use nalgebra::{Vector2, Vector3};
use robot_model::footstep_plan::{Contact, Foot, Plan, ReachLimits};
use robot_model::scenario::{Generator, CONTROL_PERIOD_S};
use robot_model::walk_command::{command_at, WalkCommand};
use robot_model::{Model, RobotConfig};
use shm_types::{PlanRequest, Preview};

use crate::command_steps::{next_step, within_reach, GroundPose, Placement, StepLimits};
use crate::footstep_timeline::{FootstepTimeline, WALK_START_S};
use crate::step_adjustment::{error_after_shift, landing_move, touchdown_shift};
use crate::swing::{LandingMove, MAX_LANDING_MOVES};
use crate::walking_pattern::{PatternStats, WalkingPattern};

/// Shortest time left of a swing's horizontal motion in which its landing may still move [s].
const MIN_MOVE_TIME_S: f64 = 0.1;
/// The same for a landing that has moved already [s]: late corrections of a moved landing (some
/// 3.5 cm of move per centimetre of error there) started the cascades of moves that fell
/// (docs/walking.md, "Stepping to recover").
const MIN_MOVE_AGAIN_TIME_S: f64 = 0.15;
/// Smallest landing move made [m]: below it the ankles are left the error.
const MIN_MOVE_M: f64 = 0.005;
/// Least time of horizontal motion left in which a swing may still be re-timed [s]: later, the
/// foot is about to descend.
const MIN_RETIME_TIME_S: f64 = 0.02;
/// Time of horizontal motion a swing re-timed to land sooner keeps [s]: two of the worker's
/// requests, so that its landing can still move.
const RETIMED_MOVE_TIME_S: f64 = 0.25;
/// How far back from the request a re-laid-out walk's reference DCM is integrated [s].
const DCM_HISTORY_S: f64 = 1.0;
/// Smallest change of a touchdown's time made [s] (four control periods).
const MIN_RETIME_S: f64 = 0.02;

/// What the walk on command did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CommandStats {
    /// Walks started (from standing).
    pub walks: u32,
    /// Times the footsteps ahead were placed again.
    pub replans: u64,
    /// Steps planned over the run (begun or ahead; a swing put back at a halt not counted).
    pub steps_planned: u32,
    /// Largest planned step velocity, each axis `[vx, vy, wz]` in absolute value.
    pub velocity_max: [f64; 3],
    /// Halts that ended a walk.
    pub halts: u32,
    /// Moves of a swing's landing to catch a DCM error ("Stepping to recover").
    pub landing_moves: u32,
    /// Longest of those moves [m].
    pub landing_move_max: f64,
    /// Swings re-timed to catch a DCM error ("Stepping to recover").
    pub swings_retimed: u32,
    /// The largest of those changes of a touchdown's time [s] (negative: sooner).
    pub retime_max: f64,
}

/// The command a request is planned with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandInForce {
    /// Which command: its index in a script, its sequence number when live. A new one re-plans
    /// the steps ahead.
    pub id: u64,
    /// `[vx, vy, wz]` [m/s, rad/s] (scaled into the limits when the steps are placed).
    pub velocity: [f64; 3],
    /// A stop.
    pub stop: bool,
}

/// The command of `script` in force at robot time `t` [s], `None` before the first.
pub fn scripted(script: &[WalkCommand], t: f64) -> Option<CommandInForce> {
    command_at(script, t).map(|(k, c)| CommandInForce { id: k as u64, velocity: c.velocity(), stop: c.stop })
}

/// A walk on command.
pub struct CommandedWalk {
    /// The walk in progress: its stance, then its steps.
    plan: Plan,
    config: RobotConfig,
    limits: StepLimits,
    pattern: WalkingPattern,
    /// Where each contact of `plan` was placed, and why.
    placed: Vec<Placement>,
    /// Pattern time of the walk's first double support [s].
    start: f64,
    /// Steps of the earlier walks (numbered, walked or not).
    first_step: u32,
    /// Steps numbered but not walked: swings put back where they took off at halts.
    aborted: u32,
    /// The command the footsteps ahead follow.
    applied: Option<u64>,
    /// Pattern cycle of the last halt handled.
    halted_at: Option<u64>,
    /// Whether a request was answered.
    answered: bool,
    /// Whether the swing's landing moves to catch a DCM error the ankles cannot.
    adjust_steps: bool,
    /// The velocity the steps ahead follow: `None` when the last command handed in was a stop (or
    /// none came).
    velocity: Option<[f64; 3]>,
    /// The step whose landing moved, and its moves.
    moved_step: Option<u32>,
    moves: Vec<LandingMove>,
    /// Pattern time of the request being answered [s].
    now: f64,
    /// The swings of this walk re-timed: `(step, at, by)`
    /// ([`FootstepTimeline::retime_single_supports`]).
    retimes: Vec<(u32, f64, f64)>,
    stats: CommandStats,
}

/// The walk frame of a stance: between the soles, at their mean yaw.
fn stance_frame(a: &GroundPose, b: &GroundPose) -> GroundPose {
    let yaw = a.yaw + 0.5 * robot_model::stance::wrap_angle(b.yaw - a.yaw);
    GroundPose { x: 0.5 * (a.x + b.x), y: 0.5 * (a.y + b.y), yaw }
}

fn ground_pose(contact: &Contact) -> GroundPose {
    GroundPose { x: contact.position[0], y: contact.position[1], yaw: contact.yaw }
}

/// The placements of a stance's two contacts, at rest in the stance's frame.
fn standing_placements(stance: &[Contact]) -> Vec<Placement> {
    let [a, b] = [ground_pose(&stance[0]), ground_pose(&stance[1])];
    let frame = stance_frame(&a, &b);
    vec![Placement::standing(stance[0].foot, a, frame), Placement::standing(stance[1].foot, b, frame)]
}

impl CommandedWalk {
    /// The walk on command from the stance and gait of `gait` (a plan of its initial stance
    /// only), for `model` with `config`, planned by `generator`.
    pub fn new(gait: &Plan, model: &Model, config: &RobotConfig, generator: Generator) -> Self {
        let plan = gait.clone();
        let [a, b] = [ground_pose(&plan.contacts[0]), ground_pose(&plan.contacts[1])];
        let width = (a.x - b.x).hypot(a.y - b.y);
        let limits = StepLimits {
            reach: ReachLimits::from_model(model, config),
            command: config.walk_command,
            width,
            period: gait.single_support_duration + gait.double_support_duration,
        };
        let placed = standing_placements(&plan.contacts);
        let pattern = WalkingPattern::new(&plan, config, generator);
        Self {
            plan,
            config: config.clone(),
            limits,
            pattern,
            placed,
            start: WALK_START_S,
            first_step: 0,
            aborted: 0,
            applied: None,
            halted_at: None,
            answered: false,
            adjust_steps: true,
            velocity: None,
            moved_step: None,
            moves: Vec::with_capacity(MAX_LANDING_MOVES),
            now: 0.0,
            retimes: Vec::new(),
            stats: CommandStats::default(),
        }
    }

    /// The same walk, its swings' landings moved to catch DCM errors (`true`, the default) or
    /// never (the scenario's `adjust_steps`).
    pub fn adjusting_steps(mut self, adjust: bool) -> Self {
        self.adjust_steps = adjust;
        self
    }

    /// The walking pattern's counters.
    pub fn pattern_stats(&self) -> PatternStats {
        self.pattern.stats()
    }

    /// What the walk on command did.
    pub fn stats(&self) -> CommandStats {
        CommandStats { steps_planned: self.first_step + self.steps() as u32 - self.aborted, ..self.stats }
    }

    /// Where the walk ends: the midpoint of its final stance, once the last command handed in
    /// is a stop (or none came); `None` while it walks on.
    pub fn goal(&self) -> Option<Vector3<f64>> {
        self.velocity.is_none().then(|| self.plan.goal())
    }

    /// The contacts of the walk in progress (its stance first).
    pub fn contacts(&self) -> &[Contact] {
        &self.plan.contacts
    }

    /// Whether the walk can answer `request`: not when it has planned nothing yet and the
    /// rt-loop already walks steps (a worker restarted mid-walk does not know them); the
    /// rt-loop's preview then runs out, the walk halts on its footholds, and the halted requests
    /// give the stance to go on from.
    pub fn can_answer(&self, request: &PlanRequest) -> bool {
        self.answered || request.step_index == 0 || request.is_halted()
    }

    /// Writes into `preview` the pattern from `request`'s cycle and state, with the footsteps of
    /// `command`, the command in force.
    pub fn plan_once(&mut self, request: &PlanRequest, command: Option<CommandInForce>, preview: &mut Preview) {
        let t = request.pattern_cycle as f64 * CONTROL_PERIOD_S;
        self.now = t;
        if request.is_halted() && self.halted_at != Some(request.pattern_cycle) {
            self.halted_at = Some(request.pattern_cycle);
            self.halt(t, &request.stance, request.step_index, request.steps_completed);
        }
        self.answered = true;
        self.update(t, command);
        // The halt was handled here: the walking pattern does not re-time this walk.
        let mut request = *request;
        request.header.flags &= !PlanRequest::FLAG_HALTED;
        if let Some(error) = request.dcm_error().filter(|_| self.adjust_steps) {
            // The error beyond the band of an undisturbed walk.
            let band = self.config.walk_command.dcm_error_band;
            let error = Vector2::from_fn(|i, _| error[i].signum() * (error[i].abs() - band[i]).max(0.0));
            if self.adjust(t, &error) {
                // Planned from the measured DCM (less the band): the pattern catches it on the
                // moved landing, and the stabilizer's error starts again from the band.
                let omega = self.pattern.timeline().omega();
                request.com_velocity[0] += omega * error.x;
                request.com_velocity[1] += omega * error.y;
            }
        }
        self.pattern.plan_once(&request, preview);
    }

    /// Adapts the swing in progress at `t` to the DCM error `error`: first its timing, the
    /// touchdown moved to when the DCM reaches where the plan has it at touchdown
    /// ([`touchdown_shift`], within `walk_command.step_retime`), then its landing, by what the
    /// error left will have become at that touchdown beyond what the ankles catch
    /// ([`landing_move`]), within the support foot's reach; places the steps after it again.
    /// Returns whether it changed anything.
    fn adjust(&mut self, t: f64, error: &Vector2<f64>) -> bool {
        let timeline = self.pattern.timeline();
        let Some((step, start, end, swing)) = timeline.single_support_at(t) else { return false };
        // Not before the foot has lifted (the error measured as the weight leaves it swings with
        // the transfer, back and forth: moves made then went both ways, 0.3 m), nor once the foot
        // descends.
        let lifted = t - start >= swing.takeoff;
        let left = start + swing.horizontal_end() - t;
        if !lifted || left < MIN_RETIME_TIME_S {
            return false;
        }
        let Some(s) = step.checked_sub(self.first_step + 1).map(|s| s as usize).filter(|&s| s < self.steps()) else {
            return false;
        };
        let instant = timeline.at(t);
        let zmp = instant.zmp.xy();
        let (omega, transfer, share) =
            (timeline.omega(), self.plan.double_support_duration, self.config.walk_command.ankle_share);
        // The timing, once a swing, at most twice as fast as laid out, and sooner only while
        // `RETIMED_MOVE_TIME_S` of horizontal motion is left after it: the landing must still
        // catch what the error grows to beyond the model.
        let way = timeline.dcm(t) - zmp;
        let [earlier, later] = self.config.walk_command.step_retime;
        let soonest = (end - t) * (1.0 - RETIMED_MOVE_TIME_S / left).max(0.0);
        let shift = if swing.retime_by == 0.0 {
            touchdown_shift(error, &way, omega, earlier.min(0.5 * (end - t)).min(soonest), later)
        } else {
            0.0
        };
        let shift = if shift.abs() >= MIN_RETIME_S { shift } else { 0.0 };
        let error = error_after_shift(error, &way, omega, shift);
        // The landing, while enough of the horizontal motion is left (at the new pace).
        let left = left * (end + shift - t) / (end - t);
        let c = s + 2;
        let landing = self.placed[c];
        let min_left = if swing.move_count == 0 { MIN_MOVE_TIME_S } else { MIN_MOVE_AGAIN_TIME_S };
        let moved_to = (left >= min_left && swing.move_count < MAX_LANDING_MOVES)
            .then(|| landing_move(&error, &zmp, &instant.zmp_box, omega, end + shift - t, transfer, share))
            .filter(|wanted| wanted.norm() >= MIN_MOVE_M)
            .map(|wanted| {
                let target = GroundPose { x: landing.pose.x + wanted.x, y: landing.pose.y + wanted.y, ..landing.pose };
                within_reach(&self.limits, &self.placed[c - 1].pose, landing.foot, &target)
            })
            .filter(|pose| (pose.x - landing.pose.x).hypot(pose.y - landing.pose.y) >= MIN_MOVE_M);
        if shift == 0.0 && moved_to.is_none() {
            return false;
        }
        if shift != 0.0 {
            self.retimes.push((step, t - start, shift));
            self.stats.swings_retimed += 1;
            self.stats.retime_max =
                if shift.abs() > self.stats.retime_max.abs() { shift } else { self.stats.retime_max };
        }
        if let Some(pose) = moved_to {
            let delta = Vector2::new(pose.x - landing.pose.x, pose.y - landing.pose.y);
            if self.moved_step != Some(step) {
                self.moved_step = Some(step);
                self.moves.clear();
            }
            // On the swing's clock as laid out (the moves are blended in on it).
            self.moves.push(LandingMove { t: swing.laid_out_time(t - start).0, delta: [delta.x, delta.y] });
            self.stats.landing_moves += 1;
            self.stats.landing_move_max = self.stats.landing_move_max.max(delta.norm());
            // The walk goes on from the moved landing: its frame moves with it.
            let frame = GroundPose { x: landing.frame.x + delta.x, y: landing.frame.y + delta.y, ..landing.frame };
            self.placed[c] = Placement { pose, frame, ..landing };
            self.plan.contacts[c].position[0] = pose.x;
            self.plan.contacts[c].position[1] = pose.y;
        }
        self.place_ahead(s + 1, self.velocity);
        true
    }

    /// Steps of the walk in progress.
    fn steps(&self) -> usize {
        self.plan.contacts.len() - 2
    }

    /// Steps of the walk whose double support has begun by `t`.
    fn begun(&self, t: f64) -> usize {
        self.pattern.timeline().steps_begun(self.first_step + 1, t)
    }

    fn update(&mut self, t: f64, command: Option<CommandInForce>) {
        let index = command.map(|c| c.id);
        let walk = command.filter(|c| !c.stop).map(|c| c.velocity);
        self.velocity = walk;
        let standing = self.steps() == 0 || t >= self.pattern.timeline().end();
        if standing {
            if let Some(v) = walk {
                self.start_walk(t, v);
                self.applied = index;
            }
            return;
        }
        let begun = self.begun(t);
        let ahead = self.steps() - begun;
        let wanted = self.limits.command.steps_ahead as usize + 1;
        if index != self.applied || (walk.is_some() && ahead < wanted) {
            self.place_ahead(begun, walk);
            self.applied = index;
        }
    }

    /// Starts a walk at `t` from the stance the last one ended in, at the velocity `v`.
    fn start_walk(&mut self, t: f64, v: [f64; 3]) {
        let n = self.plan.contacts.len();
        self.first_step += self.steps() as u32;
        let mut stance = [self.plan.contacts[n - 2].clone(), self.plan.contacts[n - 1].clone()];
        // The leading foot of a walk sideways or of a turn swings first; otherwise the foot that
        // did not land last (the plan's first contact at the start).
        let lead = if v[1] != 0.0 {
            Some(if v[1] > 0.0 { Foot::Left } else { Foot::Right })
        } else if v[2] != 0.0 {
            Some(if v[2] > 0.0 { Foot::Left } else { Foot::Right })
        } else {
            None
        };
        if lead.is_some_and(|lead| stance[0].foot != lead) {
            stance.swap(0, 1);
        }
        self.placed = standing_placements(&stance);
        self.plan.contacts = stance.to_vec();
        self.moved_step = None;
        self.retimes.clear();
        self.start = t.max(WALK_START_S);
        self.stats.walks += 1;
        self.place_ahead(0, Some(v));
    }

    /// Keeps the first `keep` steps and places the next ones for the velocity `walk`, or for a
    /// stop (`None`); lays out the timeline again.
    fn place_ahead(&mut self, keep: usize, walk: Option<[f64; 3]>) {
        self.plan.contacts.truncate(keep + 2);
        self.placed.truncate(keep + 2);
        match walk {
            Some(v) => {
                for _ in 0..=self.limits.command.steps_ahead {
                    let next = next_step(&self.limits, self.placed.last().expect("a stance"), v, false);
                    self.push(next);
                }
            }
            // One more step, beside the last foot placed (in place if it is beside already):
            // the pattern planned the DCM towards a step after the one in progress, and ended
            // with that step's swing the walk falls (a turn stopped in the trailing foot's
            // swing: the DCM, already on its way out of the support, left the final stance).
            None => {
                let next = next_step(&self.limits, self.placed.last().expect("a stance"), [0.0; 3], true);
                self.push(next);
            }
        }
        self.stats.replans += 1;
        self.relayout();
    }

    fn push(&mut self, p: Placement) {
        let z = self.plan.contacts[self.plan.contacts.len() - 1].position[2];
        // The yaw as placed, counting the turns (not wrapped).
        self.plan.contacts.push(Contact::at(p.foot, Vector3::new(p.pose.x, p.pose.y, z), p.pose.yaw));
        for k in 0..3 {
            self.stats.velocity_max[k] = self.stats.velocity_max[k].max(p.velocity[k].abs());
        }
        self.placed.push(p);
    }

    fn relayout(&mut self) {
        // The reference DCM from a second before the request on: the walk's past is not planned
        // from again.
        let mut timeline = FootstepTimeline::starting_from(
            &self.plan,
            &self.config,
            CONTROL_PERIOD_S,
            self.start,
            self.first_step,
            self.now - DCM_HISTORY_S,
        );
        if let Some(step) = self.moved_step {
            timeline.set_landing_moves(step, &self.moves);
        }
        timeline.retime_single_supports(&self.retimes);
        self.pattern.set_timeline(timeline);
    }

    /// The walk halted at pattern time `t` on the soles `stance` (`[LEFT, RIGHT]`, x, y, z and
    /// yaw, the rt-loop's: the swing in the air put down), the rt-loop at step `step` with
    /// `completed` steps walked: it ends there, and the command in force starts a new walk from
    /// that stance, its steps numbered from `step` on (a worker that restarted never planned
    /// the steps walked), counted from `completed`.
    fn halt(&mut self, t: f64, stance: &[[f64; 4]; 2], step: u32, completed: u32) {
        let contact = |foot: Foot, s: &[f64; 4]| Contact::at(foot, Vector3::new(s[0], s[1], s[2]), s[3]);
        self.plan.contacts = vec![contact(Foot::Left, &stance[0]), contact(Foot::Right, &stance[1])];
        self.placed = standing_placements(&self.plan.contacts);
        self.moved_step = None;
        self.retimes.clear();
        self.first_step = step;
        self.aborted = step.saturating_sub(completed);
        self.start = t;
        self.stats.halts += 1;
        self.relayout();
        // The command in force starts a new walk from this stance.
        self.applied = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::ContactPhase;

    fn gait() -> (Plan, Model, RobotConfig) {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        let text = r#"
            com_height = 0.78
            double_support_duration = 0.2
            single_support_duration = 0.8
            init_dsp_duration = 0.6
            final_dsp_duration = 0.6
            swing_height = 0.04
            [[contact]]
            foot = "left"
            position = [0.0, 0.0685, 0.0]
            [[contact]]
            foot = "right"
            position = [0.0, -0.0685, 0.0]
        "#;
        let mut plan = Plan::from_str(text, "gait.toml").unwrap();
        plan.normalize("gait.toml").unwrap();
        (plan, model, config)
    }

    fn command(t: f64, v: [f64; 3]) -> WalkCommand {
        WalkCommand { t, vx: v[0], vy: v[1], wz: v[2], stop: false }
    }

    fn stop(t: f64) -> WalkCommand {
        WalkCommand { t, vx: 0.0, vy: 0.0, wz: 0.0, stop: true }
    }

    /// Requests every 0.1 s from the previous preview's sample, as the worker runs, until `end`
    /// [s]; returns the samples used, one per 5 ms.
    fn run(walk: &mut CommandedWalk, script: &[WalkCommand], end: f64) -> Vec<shm_types::PreviewSample> {
        run_from(walk, script, 0.0, end)
    }

    /// `request` made at `cycle` from the state of the preview sample `sample`.
    fn follow(request: &mut PlanRequest, sample: &shm_types::PreviewSample, cycle: u64) {
        (request.cycle, request.pattern_cycle) = (cycle, cycle);
        (request.com, request.com_velocity, request.com_acceleration) =
            (sample.com, sample.com_velocity, sample.com_acceleration);
    }

    /// [`run`] from `from` [s] (the CoM at rest at the origin there).
    fn run_from(
        walk: &mut CommandedWalk,
        script: &[WalkCommand],
        from: f64,
        end: f64,
    ) -> Vec<shm_types::PreviewSample> {
        let mut preview = Box::new(Preview::zeroed());
        let mut request = PlanRequest::zeroed();
        request.com = [0.0, 0.0, 0.78];
        let mut used = Vec::new();
        let mut cycle = (from / CONTROL_PERIOD_S).round() as u64;
        while (cycle as f64) * CONTROL_PERIOD_S < end {
            (request.cycle, request.pattern_cycle) = (cycle, cycle);
            walk.plan_once(&request, scripted(script, cycle as f64 * CONTROL_PERIOD_S), &mut preview);
            used.extend_from_slice(&preview.samples[..20]);
            cycle += 20;
            follow(&mut request, &preview.samples[20], cycle);
        }
        used
    }

    #[test]
    fn it_stands_until_the_first_command_walks_and_stops_with_the_feet_side_by_side() {
        let (plan, model, config) = gait();
        let commands = [command(3.0, [0.2, 0.0, 0.0]), stop(10.0)];
        let mut walk = CommandedWalk::new(&plan, &model, &config, Generator::Lmpc);
        let samples = run(&mut walk, &commands, 16.0);
        let at = |t: f64| samples[(t / CONTROL_PERIOD_S) as usize];
        // Standing before the command.
        assert!((0..600).all(|k| samples[k].phase == ContactPhase::DoubleSupport.raw()));
        assert!(at(2.9).com[0].abs() < 0.01);
        // Walking after it, stopped and standing at the end, the feet side by side.
        assert!(samples[700..1400].iter().any(|s| s.phase != ContactPhase::DoubleSupport.raw()));
        let last = samples.last().unwrap();
        assert_eq!(last.phase, ContactPhase::DoubleSupport.raw());
        let (l, r) = (last.sole_position[0], last.sole_position[1]);
        assert!((l[0] - r[0]).abs() < 0.01 && ((l[1] - r[1]) - 0.137).abs() < 0.01, "feet {l:?} {r:?}");
        // At 0.2 m/s from t = 3 s (the first double support 0.6 s), stopped from t = 10 s: the
        // stance went 1.2 to 1.6 m.
        assert!(l[0] > 1.1 && l[0] < 1.7, "stopped at x = {}", l[0]);
        assert!((last.com[0] - l[0]).abs() < 0.03, "CoM over the stance: {} for {}", last.com[0], l[0]);
        let stats = walk.stats();
        assert_eq!(stats.walks, 1);
        assert_eq!(last.step, stats.steps_planned);
        assert!(walk.goal().is_some());
    }

    #[test]
    fn a_command_after_a_stop_walks_on_with_its_steps_numbered_on() {
        let (plan, model, config) = gait();
        let commands = [command(1.0, [0.1, 0.0, 0.0]), stop(4.0), command(9.0, [0.0, 0.1, 0.0]), stop(13.0)];
        let mut walk = CommandedWalk::new(&plan, &model, &config, Generator::Lmpc);
        let samples = run(&mut walk, &commands, 18.0);
        let stats = walk.stats();
        assert_eq!(stats.walks, 2);
        // The step number never goes back.
        assert!(samples.windows(2).all(|w| w[1].step >= w[0].step));
        let last = samples.last().unwrap();
        assert_eq!(last.step, stats.steps_planned);
        // The second walk went left.
        let (l, r) = (last.sole_position[0], last.sole_position[1]);
        assert!(0.5 * (l[1] + r[1]) > 0.15, "stance midpoint y {}", 0.5 * (l[1] + r[1]));
    }

    #[test]
    fn a_changed_command_keeps_the_footholds_of_the_steps_begun() {
        let (plan, model, config) = gait();
        let commands = [command(1.0, [0.2, 0.0, 0.0]), command(5.05, [0.0, 0.0, 0.3])];
        let mut walk = CommandedWalk::new(&plan, &model, &config, Generator::Lmpc);
        run(&mut walk, &commands, 5.0);
        let before = walk.contacts().to_vec();
        let begun = walk.begun(5.0);
        run_from(&mut walk, &commands, 5.0, 5.2);
        let after = walk.contacts();
        assert_eq!(&after[..begun + 2], &before[..begun + 2]);
        assert_ne!(after[begun + 2..], before[begun + 2..]);
    }

    #[test]
    fn a_stop_at_any_instant_of_a_walk_ends_at_rest_over_the_final_stance() {
        let (plan, model, config) = gait();
        for v in [[0.0, 0.0, 0.15], [0.0, 0.0, -0.3], [0.3, 0.0, 0.0], [0.1, -0.1, 0.2]] {
            // Stops in every phase of the steps (a step every 1 s).
            for k in 0..8 {
                let t = 5.0 + 0.125 * f64::from(k);
                let commands = [command(1.0, v), stop(t)];
                let mut walk = CommandedWalk::new(&plan, &model, &config, Generator::Lmpc);
                let samples = run(&mut walk, &commands, t + 6.0);
                let last = samples.last().unwrap();
                let goal = walk.goal().unwrap();
                let off = (last.dcm[0] - goal.x).hypot(last.dcm[1] - goal.y);
                assert!(off < 0.01, "{v:?} stopped at {t}: the DCM ends {off} m from the final stance");
            }
        }
    }

    #[test]
    fn a_walk_turning_past_half_a_turn_turns_its_feet_the_short_way() {
        let (plan, model, config) = gait();
        // 0.3 rad/s for 14 s: 4.2 rad, past +-pi.
        let commands = [command(1.0, [0.0, 0.0, 0.3]), stop(15.0)];
        let mut walk = CommandedWalk::new(&plan, &model, &config, Generator::Lmpc);
        let samples = run(&mut walk, &commands, 20.0);
        let wrap = robot_model::stance::wrap_angle;
        let mut turned = 0.0;
        for w in samples.windows(2) {
            for f in 0..2 {
                let d = wrap(w[1].sole_yaw[f] - w[0].sole_yaw[f]);
                // A 0.6 rad turn of the leading foot over a 0.8 s swing: never a full turn.
                assert!(d.abs() < 0.03, "a sole turned {d} rad in 5 ms");
                if f == 0 {
                    turned += d;
                }
            }
        }
        assert!((turned - 4.2).abs() < 0.35, "turned {turned} rad");
    }

    #[test]
    fn a_dcm_error_beyond_the_ankles_moves_the_landing_of_the_swing_in_progress_only() {
        let (plan, model, config) = gait();
        let commands = [command(1.0, [0.2, 0.0, 0.0])];
        let mut walk = CommandedWalk::new(&plan, &model, &config, Generator::Lmpc);
        let samples = run(&mut walk, &commands, 6.0);
        let before = walk.contacts().to_vec();
        let (step, start, end, swing) = walk.pattern.timeline().single_support_at(6.0).expect("a single support");
        assert!(6.0 - start > 0.2 && end - 6.0 > 0.3, "mid-swing");
        // Pushed leftwards, the left foot swinging: the error beyond the band and the ankles.
        let last = samples.last().unwrap();
        let mut request = PlanRequest::zeroed();
        follow(&mut request, last, 1200);
        request.step_index = step;
        request.header.flags = PlanRequest::FLAG_DCM_ERROR;
        request.dcm_error = [0.0, 0.06];
        let mut preview = Box::new(Preview::zeroed());
        walk.plan_once(&request, scripted(&commands, 6.0), &mut preview);
        let after = walk.contacts();
        let c = (step - 1 + 2) as usize;
        assert_eq!(after[c].foot, Foot::Left);
        // 4.5 cm beyond the band, 0.4 s before the touchdown: some 0.25 m out, within reach.
        let moved = after[c].position[1] - before[c].position[1];
        let reach = walk.limits.reach.max_width - (after[c].position[1] - after[c - 1].position[1]);
        assert!(moved > 0.2 && reach > -1e-9, "moved {moved} m, {reach} m of reach left");
        // Planned from the DCM measured (less the band).
        let xi = last.com[1] + last.com_velocity[1] / preview.samples[0].omega;
        assert!((preview.samples[0].dcm[1] - (xi + 0.045)).abs() < 1e-9);
        assert_eq!(after[c].position[0], before[c].position[0], "not forward: no forward error");
        assert_eq!(&after[..c], &before[..c], "the footholds walked on stay");
        // The preview's foothold of that step is the moved one, and the swing goes on from where it was.
        let foothold = preview.footholds[..preview.foothold_count as usize].iter().find(|f| f.step == step).unwrap();
        assert!((foothold.landing[1] - after[c].position[1]).abs() < 1e-12);
        assert!((foothold.takeoff[1] - swing.start.y).abs() < 1e-12);
        let old = swing.at(6.0 - start).position;
        let new = preview.samples[0].sole_position[0];
        assert!((old.y - new[1]).abs() < 1e-9 && (old.x - new[0]).abs() < 1e-9, "{old:?} then {new:?}");
        assert_eq!(walk.stats().landing_moves, 1);
        // The next step is placed from the moved one: the walk goes on beside it.
        assert!((after[c + 1].position[1] - after[c].position[1] + 0.137).abs() < 0.01);
        // And the pattern walks it on from the DCM measured, within its constraints, to a stop.
        let stop_at = [command(1.0, [0.2, 0.0, 0.0]), stop(8.0)];
        request.header.flags = 0;
        let mut last = preview.samples[0];
        for cycle in (1220..2800).step_by(20) {
            follow(&mut request, &preview.samples[20], cycle);
            walk.plan_once(&request, scripted(&stop_at, cycle as f64 * CONTROL_PERIOD_S), &mut preview);
            last = preview.samples[0];
        }
        assert_eq!(walk.pattern_stats().lmpc_fallbacks, 0, "the terminal constraints held");
        let goal = walk.goal().expect("stopped");
        assert!((last.dcm[0] - goal.x).hypot(last.dcm[1] - goal.y) < 0.01, "{last:?} for {goal:?}");
    }

    #[test]
    fn a_landing_moved_once_moves_again_only_while_enough_of_the_swing_is_left() {
        let (plan, model, mut config) = gait();
        // The timing fixed: the swing's horizontal motion ends where it was laid out.
        config.walk_command.step_retime = [0.0, 0.0];
        let commands = [command(1.0, [0.2, 0.0, 0.0])];
        // Two walks to 6 s; one is pushed leftwards then (1.5 cm beyond the band), the other not.
        // Both are then pushed leftwards again 0.125 s before the end of the swing's horizontal
        // motion, between `MIN_MOVE_TIME_S` and `MIN_MOVE_AGAIN_TIME_S`.
        let mut outcomes = Vec::new();
        for first in [[0.0, 0.03], [0.0, 0.0]] {
            let mut walk = CommandedWalk::new(&plan, &model, &config, Generator::Lmpc);
            let samples = run(&mut walk, &commands, 6.0);
            let mut request = PlanRequest::zeroed();
            follow(&mut request, samples.last().unwrap(), 1200);
            request.header.flags = PlanRequest::FLAG_DCM_ERROR;
            request.dcm_error = first;
            let mut preview = Box::new(Preview::zeroed());
            walk.plan_once(&request, scripted(&commands, 6.0), &mut preview);
            let moves = walk.stats().landing_moves;
            let (step, start, _, swing) = walk.pattern.timeline().single_support_at(6.0).expect("a single support");
            let end = start + swing.horizontal_end();
            let cycle = ((end - 0.125) / CONTROL_PERIOD_S).round() as u64;
            let t = cycle as f64 * CONTROL_PERIOD_S;
            assert!(end - t > MIN_MOVE_TIME_S && end - t < MIN_MOVE_AGAIN_TIME_S, "{} s left", end - t);
            let before = walk.contacts().to_vec();
            follow(&mut request, &preview.samples[(cycle - 1200) as usize], cycle);
            request.step_index = step;
            request.dcm_error = [0.0, 0.04];
            walk.plan_once(&request, scripted(&commands, t), &mut preview);
            let c = (step - 1 + 2) as usize;
            let moved = walk.contacts()[c].position[1] - before[c].position[1];
            let reach = walk.limits.reach.max_width - (before[c].position[1] - before[c - 1].position[1]);
            outcomes.push((moves, walk.stats().landing_moves, moved, reach));
        }
        let [(first_a, second_a, moved_a, reach_a), (first_b, second_b, moved_b, _)] = outcomes[..] else { panic!() };
        // Not moved before: the late error moves the landing out.
        assert_eq!((first_b, second_b), (0, 1));
        assert!(moved_b > 0.01, "moved {moved_b} m");
        // Moved before, with the reach to move it as far again: it stays.
        assert_eq!((first_a, second_a), (1, 1));
        assert!(reach_a > moved_b + 0.01, "{reach_a} m of reach left");
        assert_eq!(moved_a, 0.0);
    }

    #[test]
    fn a_dcm_error_within_the_band_of_an_undisturbed_walk_moves_nothing() {
        let (plan, model, config) = gait();
        let commands = [command(1.0, [0.2, 0.0, 0.0])];
        let mut walk = CommandedWalk::new(&plan, &model, &config, Generator::Lmpc);
        let samples = run(&mut walk, &commands, 6.0);
        let before = walk.contacts().to_vec();
        let last = samples.last().unwrap();
        let mut request = PlanRequest::zeroed();
        follow(&mut request, last, 1200);
        request.header.flags = PlanRequest::FLAG_DCM_ERROR;
        // 4 cm forward and 1.5 cm sideways: the band's edge.
        request.dcm_error = [0.04, 0.015];
        let mut preview = Box::new(Preview::zeroed());
        walk.plan_once(&request, scripted(&commands, 6.0), &mut preview);
        assert_eq!(walk.contacts(), &before[..]);
        assert_eq!(walk.stats().landing_moves, 0);
        // Planned from the reference, not from the DCM measured.
        let xi = last.com[1] + last.com_velocity[1] / preview.samples[0].omega;
        assert!((preview.samples[0].dcm[1] - xi).abs() < 1e-9);
    }

    #[test]
    fn a_dcm_error_early_in_a_swing_brings_its_touchdown_sooner_and_moves_its_landing_less() {
        let (plan, model, config) = gait();
        let commands = [command(1.0, [0.2, 0.0, 0.0])];
        let mut fixed = config.clone();
        fixed.walk_command.step_retime = [0.0, 0.0];
        let t = 5.8;
        let mut outcomes = Vec::new();
        for config in [&config, &fixed] {
            let mut walk = CommandedWalk::new(&plan, &model, config, Generator::Lmpc);
            let samples = run(&mut walk, &commands, t);
            let before = walk.contacts().to_vec();
            let (step, start, end, swing) = walk.pattern.timeline().single_support_at(t).expect("a single support");
            assert!(t - start >= swing.takeoff && start + swing.horizontal_end() - t > 0.3, "early in the swing");
            // Pushed leftwards, the left foot swinging: 2.5 cm beyond the band.
            let mut request = PlanRequest::zeroed();
            follow(&mut request, samples.last().unwrap(), (t / CONTROL_PERIOD_S).round() as u64);
            request.step_index = step;
            request.header.flags = PlanRequest::FLAG_DCM_ERROR;
            request.dcm_error = [0.0, 0.04];
            let mut preview = Box::new(Preview::zeroed());
            walk.plan_once(&request, scripted(&commands, t), &mut preview);
            let c = (step - 1 + 2) as usize;
            let moved = walk.contacts()[c].position[1] - before[c].position[1];
            let (_, _, new_end, _) = walk.pattern.timeline().single_support_at(t).unwrap();
            // The swing goes on from where it was, towards the touchdown the preview now gives.
            let old = swing.at(t - start).position;
            let new = preview.samples[0].sole_position[0];
            assert!((old.y - new[1]).abs() < 1e-9 && (old.x - new[0]).abs() < 1e-9, "{old:?} then {new:?}");
            assert!((preview.samples[0].phase_remaining - (new_end - t)).abs() < 1e-9);
            // And the pattern walks on to a stop within its constraints.
            let stop_at = [command(1.0, [0.2, 0.0, 0.0]), stop(8.0)];
            request.header.flags = 0;
            let first = request.cycle;
            for cycle in (first + 20..2800).step_by(20) {
                follow(&mut request, &preview.samples[20], cycle);
                walk.plan_once(&request, scripted(&stop_at, cycle as f64 * CONTROL_PERIOD_S), &mut preview);
            }
            assert_eq!(walk.pattern_stats().lmpc_fallbacks, 0, "the terminal constraints held");
            outcomes.push((moved, new_end - end, walk.stats()));
        }
        let [(moved, shift, stats), (moved_fixed, shift_fixed, stats_fixed)] = outcomes[..] else { unreachable!() };
        // Sooner, within the configuration's 0.2 s, and the landing moved out less far than with
        // the timing fixed (where the touchdown stays).
        assert!(shift < -0.05 && shift > -0.2 - 1e-9, "{shift}");
        assert!(stats.swings_retimed == 1 && (stats.retime_max - shift).abs() < 1e-9, "{stats:?}");
        assert_eq!((shift_fixed, stats_fixed.swings_retimed), (0.0, 0));
        assert!(moved > 0.0 && moved < moved_fixed - 0.02, "moved {moved} against {moved_fixed}");
    }
}
