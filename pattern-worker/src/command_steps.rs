//! Footsteps from a velocity command (docs/walking.md, "Walking on command"), one at a time.
//!
//! The walk carries a frame on the ground, the stance the robot would stand in; each step moves
//! it by the step's velocity times the step's duration `T` (single plus double support), turned
//! about the frame's middle, and the swing foot lands half the stance width beside it. The
//! forward motion goes into every step. A sideways or turning motion goes into the steps of the
//! leading foot only (the left foot for a walk to the left or a left turn), twice over, and the
//! trailing foot then lands back beside it, parallel: the feet open and close, never cross, and a
//! turning foot turns away from the other one, so the toes do not meet. The command is scaled
//! into the ellipsoid of the configuration's limits ([`WalkCommandConfig::bounded`]), and each step's velocity
//! differs from the last one's by at most the configuration's acceleration times `T`. A step is
//! then kept within the reach of the support foot (forward, backward, the width between the
//! soles, the yaw); the frame follows the foot that was actually placed. A zero velocity steps in
//! place; a stop puts the swing foot beside the support foot, parallel.

use robot_model::footstep_plan::{Foot, ReachLimits};
use robot_model::stance::wrap_angle;
use robot_model::walk_command::WalkCommandConfig;

/// A pose on the ground: position [m] and yaw [rad].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPose {
    /// x [m].
    pub x: f64,
    /// y [m].
    pub y: f64,
    /// Yaw [rad].
    pub yaw: f64,
}

impl GroundPose {
    /// This pose moved by `(dx, dy)` in its own frame and turned by `dyaw` (the yaw not wrapped:
    /// a walk turning on keeps counting its turns).
    pub fn moved(&self, dx: f64, dy: f64, dyaw: f64) -> Self {
        let (s, c) = self.yaw.sin_cos();
        Self { x: self.x + c * dx - s * dy, y: self.y + s * dx + c * dy, yaw: self.yaw + dyaw }
    }

    /// `other` in this pose's frame: `(dx, dy, dyaw)`.
    pub fn relative(&self, other: &Self) -> (f64, f64, f64) {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (other.x - self.x, other.y - self.y);
        (c * dx + s * dy, -s * dx + c * dy, wrap_angle(other.yaw - self.yaw))
    }
}

/// A footstep placed on command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// The foot.
    pub foot: Foot,
    /// Where it lands.
    pub pose: GroundPose,
    /// The walk's frame after the step.
    pub frame: GroundPose,
    /// The step's velocity `[vx, vy, wz]` (after the acceleration limit) [m/s, rad/s].
    pub velocity: [f64; 3],
}

impl Placement {
    /// A foot of the initial stance, whose frame is the stance's (`frame`), at rest.
    pub fn standing(foot: Foot, pose: GroundPose, frame: GroundPose) -> Self {
        Self { foot, pose, frame, velocity: [0.0; 3] }
    }
}

/// What bounds the steps.
#[derive(Debug, Clone, Copy)]
pub struct StepLimits {
    /// The robot's reach ([`ReachLimits::from_model`]).
    pub reach: ReachLimits,
    /// The commands' limits.
    pub command: WalkCommandConfig,
    /// Distance between the sole centres standing [m] (the gait's stance).
    pub width: f64,
    /// Duration of a step: single plus double support [s].
    pub period: f64,
}

/// Side sign of `foot`: +1 left, -1 right.
fn side(foot: Foot) -> f64 {
    if foot == Foot::Left {
        1.0
    } else {
        -1.0
    }
}

/// The step after `support` (the last foot placed) for the commanded velocity `target`
/// `[vx, vy, wz]`, or for a stop (`target` ignored): the other foot swings.
pub fn next_step(limits: &StepLimits, support: &Placement, target: [f64; 3], stop: bool) -> Placement {
    let foot = support.foot.other();
    let s = side(foot);
    let t = limits.period;
    let c = &limits.command;
    let velocity = if stop {
        [0.0; 3]
    } else {
        let bounded = c.bounded(target);
        let mut v = [0.0; 3];
        for k in 0..3 {
            let dv = c.max_acceleration[k] * t;
            v[k] = support.velocity[k] + (bounded[k] - support.velocity[k]).clamp(-dv, dv);
        }
        v
    };
    // The leading foot takes the sideways and turning motion of two steps.
    let lead = |v: f64| if v * s > 0.0 { 2.0 * v * t } else { 0.0 };
    let (dx, dy, dyaw) = (velocity[0] * t, lead(velocity[1]), lead(velocity[2]));
    let middle = GroundPose { yaw: support.frame.yaw + 0.5 * dyaw, ..support.frame }.moved(dx, dy, 0.0);
    let frame = GroundPose { yaw: support.frame.yaw + dyaw, ..middle };
    let wanted = frame.moved(0.0, s * 0.5 * limits.width, 0.0);
    let pose = within_reach(limits, &support.pose, foot, &wanted);
    let frame = pose.moved(0.0, -s * 0.5 * limits.width, 0.0);
    Placement { foot, pose, frame, velocity }
}

/// `wanted`, a landing of `foot`, brought within reach of the other foot standing at `support`:
/// forward and backward, the width between the soles (the feet apart, never crossed), and the
/// yaw (turned away from the support foot only: not toed in).
pub fn within_reach(limits: &StepLimits, support: &GroundPose, foot: Foot, wanted: &GroundPose) -> GroundPose {
    let s = side(foot);
    let r = &limits.reach;
    let (rx, ry, ryaw) = support.relative(wanted);
    let rx = rx.clamp(-r.max_backward, r.max_forward);
    let ry = s * (s * ry).clamp(r.min_width, r.max_width);
    let ryaw = s * (s * ryaw).clamp(0.0, r.max_yaw);
    support.moved(rx, ry, ryaw)
}

/// Whether `a` and `b` stand side by side, parallel, `width` apart (within 1 cm and 0.02 rad).
pub fn side_by_side(a: &Placement, b: &Placement, width: f64) -> bool {
    let (dx, dy, dyaw) = a.pose.relative(&b.pose);
    dx.abs() < 0.01 && (dy.abs() - width).abs() < 0.01 && dyaw.abs() < 0.02 && a.foot != b.foot
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_model::RobotConfig;

    fn limits() -> StepLimits {
        let config = RobotConfig::hrp4c_defaults().unwrap();
        let model = config.load_model().unwrap();
        StepLimits {
            reach: ReachLimits::from_model(&model, &config),
            command: config.walk_command,
            width: 0.137,
            period: 1.0,
        }
    }

    fn stance(width: f64) -> [Placement; 2] {
        let frame = GroundPose { x: 0.0, y: 0.0, yaw: 0.0 };
        [
            Placement::standing(Foot::Right, frame.moved(0.0, -0.5 * width, 0.0), frame),
            Placement::standing(Foot::Left, frame.moved(0.0, 0.5 * width, 0.0), frame),
        ]
    }

    /// `n` steps from the stance at the velocity `v`; the placements, the stance's first.
    fn walk(limits: &StepLimits, v: [f64; 3], n: usize) -> Vec<Placement> {
        let mut steps = stance(limits.width).to_vec();
        for _ in 0..n {
            let next = next_step(limits, steps.last().unwrap(), v, false);
            steps.push(next);
        }
        steps
    }

    /// Checks every step of `steps` against the reach: feet alternate, apart, not toed in.
    fn check_reach(limits: &StepLimits, steps: &[Placement]) {
        let r = &limits.reach;
        for w in steps.windows(2) {
            let (support, step) = (&w[0], &w[1]);
            assert_ne!(support.foot, step.foot, "feet alternate");
            let s = side(step.foot);
            let (dx, dy, dyaw) = support.pose.relative(&step.pose);
            assert!(dx <= r.max_forward + 1e-9 && dx >= -r.max_backward - 1e-9, "reach: {dx}");
            assert!(s * dy >= r.min_width - 1e-9, "feet crossed or touching: {} < {}", s * dy, r.min_width);
            assert!(s * dy <= r.max_width + 1e-9, "too wide: {}", s * dy);
            assert!(s * dyaw >= -1e-9 && s * dyaw <= r.max_yaw + 1e-9, "toed in or turned too far: {dyaw}");
        }
    }

    #[test]
    fn walking_forward_reaches_the_commanded_speed_after_the_ramp() {
        let l = limits();
        let steps = walk(&l, [0.2, 0.0, 0.0], 12);
        check_reach(&l, &steps);
        // Ramp: 0.3 m/s^2 over 1 s steps reaches 0.2 m/s at the first step.
        let (a, b) = (&steps[8], &steps[11]);
        let speed = (b.frame.x - a.frame.x) / (3.0 * l.period);
        assert!((speed - 0.2).abs() < 1e-9, "speed {speed}");
        assert!(steps.iter().all(|p| p.pose.yaw.abs() < 1e-12 && (p.pose.y.abs() - 0.5 * l.width).abs() < 1e-9));
    }

    #[test]
    fn the_velocity_changes_by_at_most_the_acceleration_per_step() {
        let l = limits();
        let steps = walk(&l, [0.3, -0.1, 0.3], 10);
        for w in steps.windows(2) {
            for k in 0..3 {
                let dv = (w[1].velocity[k] - w[0].velocity[k]).abs();
                assert!(dv <= l.command.max_acceleration[k] * l.period + 1e-12, "axis {k}: {dv}");
            }
        }
        assert_eq!(steps.last().unwrap().velocity, l.command.bounded([0.3, -0.1, 0.3]));
    }

    #[test]
    fn sideways_the_leading_foot_opens_and_the_other_closes() {
        let l = limits();
        let steps = walk(&l, [0.0, 0.05, 0.0], 12);
        check_reach(&l, &steps);
        // With the right foot the support, the left opens 2 vy T; with the left foot the
        // support, the right comes back beside it.
        for w in steps[6..].windows(2) {
            let (dx, dy, _) = w[0].pose.relative(&w[1].pose);
            let expected = if w[1].foot == Foot::Left { l.width + 0.1 } else { -l.width };
            assert!(dx.abs() < 1e-9 && (dy - expected).abs() < 1e-9, "{dx} {dy} for {expected}");
        }
        let speed = (steps[12].frame.y - steps[6].frame.y) / (6.0 * l.period);
        assert!((speed - 0.05).abs() < 1e-9, "speed {speed}");
    }

    #[test]
    fn turning_in_place_turns_the_frame_at_the_commanded_rate_without_toeing_in() {
        let l = limits();
        let steps = walk(&l, [0.0, 0.0, 0.3], 12);
        check_reach(&l, &steps);
        let turned = wrap_angle(steps[12].frame.yaw - steps[6].frame.yaw);
        assert!((turned - 0.3 * 6.0 * l.period).abs() < 1e-9, "turned {turned}");
        // Turning about the stance: its middle stays where it was.
        let middle = |a: &Placement, b: &Placement| ((a.pose.x + b.pose.x) / 2.0, (a.pose.y + b.pose.y) / 2.0);
        let (x, y) = middle(&steps[11], &steps[12]);
        assert!(x.hypot(y) < 1e-9, "the stance moved to ({x}, {y})");
    }

    #[test]
    fn commands_beyond_the_reach_are_held_to_it_and_the_feet_never_cross() {
        let mut l = limits();
        // Limits wider than the reach: the step is kept within it.
        l.command.max_forward = 1.0;
        l.command.max_lateral = 0.5;
        l.command.max_turn = 1.5;
        l.command.max_acceleration = [5.0; 3];
        let commands = [[1.0, 0.5, 1.5], [-0.5, -0.5, -1.5], [0.7, -0.3, 1.0], [0.0, 0.5, -1.5]];
        let mut steps = stance(l.width).to_vec();
        for k in 0..40 {
            let next = next_step(&l, steps.last().unwrap(), commands[(k / 3) % commands.len()], false);
            steps.push(next);
        }
        check_reach(&l, &steps);
        let forward = walk(&l, [1.0, 0.0, 0.0], 4);
        for w in forward[2..].windows(2) {
            let (dx, _, _) = w[0].pose.relative(&w[1].pose);
            assert!((dx - l.reach.max_forward).abs() < 1e-9, "a 1 m/s step is held to the reach: {dx}");
        }
    }

    #[test]
    fn a_stop_puts_the_feet_side_by_side_in_one_step() {
        let l = limits();
        for v in [[0.3, 0.0, 0.0], [0.1, 0.1, 0.0], [0.0, -0.1, 0.3], [0.2, 0.0, -0.3]] {
            let mut steps = walk(&l, v, 7);
            assert!(!side_by_side(&steps[7], &steps[8], l.width), "walking at {v:?}");
            let stop = next_step(&l, steps.last().unwrap(), v, true);
            steps.push(stop);
            check_reach(&l, &steps);
            assert!(side_by_side(&steps[8], &steps[9], l.width), "stopped from {v:?}");
        }
    }
}
