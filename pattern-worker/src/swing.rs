//! Swing-foot trajectories (DESIGN §6): quintic pieces with takeoff and landing phases.
//!
//! Over a single-support duration `T`:
//! * vertical: one quintic from the takeoff height up to the apex at `T/2`, one from the apex
//!   down to the landing height, each with zero velocity and acceleration at its ends; the apex
//!   is `min(z_takeoff, z_landing) + swing_height`;
//! * horizontal position and yaw: a quintic (zero velocity and acceleration at both ends) over
//!   `[takeoff, T - landing]` only, with `takeoff = landing = TAKEOFF_FRACTION * T`: the foot
//!   first lifts straight up (clear of a stair's nosing) and lands straight down (no scuffing).

use nalgebra::Vector3;

/// Share of the swing spent lifting (and landing) vertically.
pub const TAKEOFF_FRACTION: f64 = 0.2;

/// Quintic with zero velocity and acceleration at both ends, from 0 to 1 over s in [0, 1]:
/// value, first and second derivative with respect to s.
pub fn min_jerk(s: f64) -> (f64, f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let (s2, s3) = (s * s, s * s * s);
    (s3 * (10.0 - 15.0 * s + 6.0 * s2), 30.0 * s2 * (1.0 - s) * (1.0 - s), 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s))
}

/// One swing of a foot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Swing {
    /// Takeoff sole position [m].
    pub start: Vector3<f64>,
    /// Landing sole position [m].
    pub end: Vector3<f64>,
    /// Takeoff and landing yaw [rad].
    pub yaw: [f64; 2],
    /// Duration [s].
    pub duration: f64,
    /// Apex height [m] (world).
    pub apex: f64,
    /// Sole pitch (toe down) at the end of the takeoff phase [rad], back to level by 60 % of
    /// the swing; 0 by default (see [`Swing::with_takeoff_pitch`]).
    pub takeoff_pitch: f64,
    /// Distance from the sole centre forward to the toe edge [m], the pivot of the pitch.
    pub toe: f64,
}

/// Position, velocity and acceleration of the sole, and its yaw, at a time of the swing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingState {
    /// Sole position [m].
    pub position: Vector3<f64>,
    /// Sole velocity [m/s].
    pub velocity: Vector3<f64>,
    /// Sole acceleration [m/s^2].
    pub acceleration: Vector3<f64>,
    /// Yaw [rad].
    pub yaw: f64,
    /// Pitch, toe down [rad].
    pub pitch: f64,
}

impl Swing {
    /// A swing from `start` to `end` lasting `duration`, with the apex `swing_height` above the
    /// lower of the two.
    pub fn new(start: Vector3<f64>, end: Vector3<f64>, yaw: [f64; 2], duration: f64, swing_height: f64) -> Self {
        Self { start, end, yaw, duration, apex: start.z.min(end.z) + swing_height, takeoff_pitch: 0.0, toe: 0.0 }
    }

    /// The same swing with the sole pitched toe down by `pitch` [rad] around takeoff (the heel
    /// leaves first, as in lipm_walking_controller's takeoff pitch): it rises over the takeoff
    /// phase, holds until 40 % of the swing and is back to level at 60 %, before the landing.
    /// A trailing foot lifted behind the body (stepping up) then needs less ankle flexion.
    ///
    /// The sole turns about its toe edge, `toe` [m] ahead of the sole centre: the centre rises
    /// by `toe sin(pitch)` and moves forward by `toe (1 - cos(pitch))` on top of the swing, so that
    /// the toe never goes below the swing's path (pitching about the centre would push the toe
    /// into the ground and the robot forward).
    pub fn with_takeoff_pitch(mut self, pitch: f64, toe: f64) -> Self {
        self.takeoff_pitch = pitch;
        self.toe = toe;
        self
    }

    /// The sole at time `t` [s] from takeoff (clamped to the swing).
    pub fn at(&self, t: f64) -> SwingState {
        let big_t = self.duration.max(1e-6);
        let t = t.clamp(0.0, big_t);
        // Horizontal: between the takeoff and landing phases.
        let t0 = TAKEOFF_FRACTION * big_t;
        let span = big_t - 2.0 * t0;
        let (h, hd, hdd) = min_jerk((t - t0) / span);
        let dxy = self.end - self.start;
        // Vertical: two pieces meeting at the apex.
        let half = 0.5 * big_t;
        let (z, zd, zdd) = if t <= half {
            let (v, d, dd) = min_jerk(t / half);
            let rise = self.apex - self.start.z;
            (self.start.z + rise * v, rise * d / half, rise * dd / (half * half))
        } else {
            let (v, d, dd) = min_jerk((t - half) / half);
            let fall = self.end.z - self.apex;
            (self.apex + fall * v, fall * d / half, fall * dd / (half * half))
        };
        let yaw = self.yaw[0] + (self.yaw[1] - self.yaw[0]) * h;
        // Pitch: up over the takeoff phase, down over the same duration from 40 % of the swing.
        let (up, upd, updd) = min_jerk(t / t0);
        let (down, downd, downdd) = min_jerk((t - 2.0 * t0) / t0);
        let pitch = self.takeoff_pitch * (up - down);
        let pitchd = self.takeoff_pitch * (upd - downd) / t0;
        let pitchdd = self.takeoff_pitch * (updd - downdd) / (t0 * t0);
        // The pivot about the toe: offset (toe (1 - cos), toe sin) along the sole's forward axis
        // (taken at the takeoff yaw: the offset is 2.5 mm at most for 0.25 rad, so a turn during
        // the pitched part of the swing moves the toe by well under a millimetre) and up.
        let (sp, cp) = pitch.sin_cos();
        let (fwd, up_) = (self.toe * (1.0 - cp), self.toe * sp);
        let (fwdd, upd_) = (self.toe * sp * pitchd, self.toe * cp * pitchd);
        let (fwddd, updd_) =
            (self.toe * (cp * pitchd * pitchd + sp * pitchdd), self.toe * (cp * pitchdd - sp * pitchd * pitchd));
        let (sy, cy) = self.yaw[0].sin_cos();
        SwingState {
            position: Vector3::new(self.start.x + dxy.x * h + fwd * cy, self.start.y + dxy.y * h + fwd * sy, z + up_),
            velocity: Vector3::new(dxy.x * hd / span + fwdd * cy, dxy.y * hd / span + fwdd * sy, zd + upd_),
            acceleration: Vector3::new(
                dxy.x * hdd / (span * span) + fwddd * cy,
                dxy.y * hdd / (span * span) + fwddd * sy,
                zdd + updd_,
            ),
            yaw,
            pitch,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stair_step() -> Swing {
        // The HRP-4 staircase: 0.24 m tread, 0.185 m rise, swing height 0.24 m, SSP 1.4 s.
        Swing::new(Vector3::new(0.0, 0.1, 0.0), Vector3::new(0.24, 0.1, 0.185), [0.0, 0.2], 1.4, 0.24)
    }

    #[test]
    fn the_swing_starts_and_ends_at_rest_on_its_contacts() {
        let s = stair_step();
        for (t, p) in [(0.0, s.start), (s.duration, s.end)] {
            let st = s.at(t);
            assert!((st.position - p).norm() < 1e-12, "{t}: {:?}", st.position);
            assert!(st.velocity.norm() < 1e-12 && st.acceleration.norm() < 1e-9, "{t}: {st:?}");
        }
        assert_eq!(s.at(0.0).yaw, 0.0);
        assert!((s.at(s.duration).yaw - 0.2).abs() < 1e-12);
    }

    #[test]
    fn the_apex_is_the_swing_height_above_the_lower_contact_at_mid_swing() {
        let s = stair_step();
        assert!((s.apex - 0.24).abs() < 1e-12);
        let mid = s.at(0.5 * s.duration);
        assert!((mid.position.z - 0.24).abs() < 1e-12);
        assert!(mid.velocity.z.abs() < 1e-12);
        let highest = (0..=1400).map(|k| s.at(k as f64 * 1e-3).position.z).fold(f64::MIN, f64::max);
        assert!((highest - 0.24).abs() < 1e-9, "{highest}");
    }

    #[test]
    fn the_foot_lifts_and_lands_vertically() {
        let s = stair_step();
        let t0 = TAKEOFF_FRACTION * s.duration;
        for k in 0..=100 {
            let t = t0 * k as f64 / 100.0;
            let (up, down) = (s.at(t), s.at(s.duration - t));
            let flat = |p: Vector3<f64>| Vector3::new(p.x, p.y, 0.0);
            assert!((flat(up.position) - flat(s.start)).norm() < 1e-12, "no horizontal motion while lifting");
            assert!((flat(down.position) - flat(s.end)).norm() < 1e-12, "nor while landing");
        }
        // Clear of the stair's nosing: when the foot reaches the edge (x = tread) it is above
        // the tread.
        let over_edge = (0..=1400).map(|k| s.at(k as f64 * 1e-3)).find(|st| st.position.x >= 0.24 - 1e-9).unwrap();
        assert!(over_edge.position.z > 0.185, "{over_edge:?}");
    }

    #[test]
    fn the_takeoff_pitch_rises_during_takeoff_and_is_gone_before_the_landing() {
        let s = stair_step().with_takeoff_pitch(0.25, 0.08);
        let t0 = TAKEOFF_FRACTION * s.duration;
        assert_eq!(s.at(0.0).pitch, 0.0);
        assert!((s.at(t0).pitch - 0.25).abs() < 1e-12);
        assert!((s.at(1.5 * t0).pitch - 0.25).abs() < 1e-12);
        for k in 0..=100 {
            let t = 3.0 * t0 + (s.duration - 3.0 * t0) * k as f64 / 100.0;
            assert!(s.at(t).pitch.abs() < 1e-12, "level from 60 % of the swing: {t}");
        }
        assert_eq!(stair_step().at(t0).pitch, 0.0, "no pitch by default");
    }

    #[test]
    fn a_pitched_sole_turns_about_its_toe_which_follows_the_level_swing() {
        let (level, toe) = (stair_step(), 0.08);
        let pitched = level.with_takeoff_pitch(0.25, toe);
        let mut highest_lift = 0.0_f64;
        for k in 0..=1400 {
            let t = k as f64 * 1e-3;
            let (a, b) = (level.at(t), pitched.at(t));
            // Toe edge of the pitched sole (toe down = positive pitch about the sole's y axis).
            let toe_of = |st: &SwingState| {
                let (sp, cp) = st.pitch.sin_cos();
                st.position + Vector3::new(toe * cp * st.yaw.cos(), toe * cp * st.yaw.sin(), -toe * sp)
            };
            let level_toe = a.position + Vector3::new(toe * a.yaw.cos(), toe * a.yaw.sin(), 0.0);
            assert!((toe_of(&b).z - level_toe.z).abs() < 1e-12, "t = {t}: the toe stays on the path");
            assert!((toe_of(&b) - level_toe).norm() < 1e-3, "t = {t}: {:?} vs {level_toe:?}", toe_of(&b));
            highest_lift = highest_lift.max(b.position.z - a.position.z);
        }
        assert!((highest_lift - toe * 0.25_f64.sin()).abs() < 1e-9, "{highest_lift}");
    }

    #[test]
    fn velocities_and_accelerations_are_the_derivatives_of_the_positions() {
        let s = stair_step().with_takeoff_pitch(0.25, 0.08);
        let h = 1e-6;
        for k in 1..140 {
            let t = k as f64 * 0.01;
            let (a, b, c) = (s.at(t - h), s.at(t), s.at(t + h));
            let v = (c.position - a.position) / (2.0 * h);
            let acc = (c.velocity - a.velocity) / (2.0 * h);
            assert!((v - b.velocity).norm() < 1e-5, "t = {t}: {v:?} vs {:?}", b.velocity);
            assert!((acc - b.acceleration).norm() < 1e-3, "t = {t}: {acc:?} vs {:?}", b.acceleration);
        }
    }
}
