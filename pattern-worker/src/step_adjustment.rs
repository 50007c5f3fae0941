//! Stepping to recover (docs/walking.md, "Stepping to recover"): how far the landing of the swing
//! in progress must move to catch a DCM error the ankles cannot.
//!
//! In a single support on the ZMP `z`, the LIPM's DCM error `e` (measured less reference)
//! obeys `de/dt = omega (e - d)`, `d` the ZMP's offset from its reference. Held at `d` until the
//! touchdown `tau` [s] away, the error there is `d + (e - d) g`, `g = exp(omega tau)`. The ankles
//! may offset the ZMP by `d`, up to the configuration's `ankle_share` of the room between the
//! reference ZMP and the edge of the support's ZMP box towards the error, per axis. What is left
//! at touchdown, `E = e g - d (g - 1)` when positive, is where the DCM will be past the planned
//! one. Over the double support that follows, the ZMP goes from the support to the landing in
//! `T` [s] and the DCM runs on ahead of it: with the ZMP moving linearly, an error `E` at
//! touchdown and a landing moved by `D` leave at the end of the transfer an error
//! `G E - k D` (`G = exp(omega T)`, `k = (G - 1 - omega T) / (omega T)`). The landing moves by
//! `D = G E / (1 + k)`, so that the DCM then stands where it would have, relative to the moved
//! landing, and the walk (re-planned from the measured DCM, the steps after placed from the moved
//! one) goes on from there as planned, shifted. An error the ankles can bring back to zero by
//! the touchdown (`|e| <= d (1 - 1 / g)`) moves nothing.
//!
//! Before the landing, the timing ([`touchdown_shift`]). With the ZMP held at `z`, the
//! reference DCM of a single support runs out along a ray from `z`: `xi(t) - z = w
//! exp(omega (t - t0))`, `w` its way from `z` at `t0`, and the touchdown state it aims at lies on
//! that ray. A DCM pushed ahead along it by `e` reaches that state `-ln(1 + e.w / |w|^2) /
//! omega` sooner (held back, later): landing then, on the planned landing, the robot is where the
//! plan had it at touchdown. A touchdown moved by `s` changes the reference at `t0` to
//! `z + w exp(-omega s)`, so that the error from it is `e + w (1 - exp(-omega s))`
//! ([`error_after_shift`]); the shift is the least-squares one, and what is left across the ray
//! is the landing's to catch.

use nalgebra::Vector2;

use crate::footstep_timeline::ZmpBox;

/// The landing move `[dx, dy]` [m] that captures the DCM error `error` [m] of a single support
/// whose reference ZMP is `zmp` in the ZMP box `zmp_box`, `tau` [s] before the touchdown, with
/// the LIPM's `omega` [1/s], the ankles counted on for `ankle_share` of the room, the double
/// support after the touchdown lasting `transfer` [s].
pub fn landing_move(
    error: &Vector2<f64>,
    zmp: &Vector2<f64>,
    zmp_box: &ZmpBox,
    omega: f64,
    tau: f64,
    transfer: f64,
    ankle_share: f64,
) -> Vector2<f64> {
    let g = (omega * tau.max(0.0)).exp();
    let wt = omega * transfer.max(0.0);
    let gt = wt.exp();
    let k = if wt > 1e-9 { (gt - 1.0 - wt) / wt } else { 0.0 };
    let gain = gt / (1.0 + k);
    Vector2::from_fn(|i, _| {
        let e = error[i];
        let room = if e >= 0.0 { zmp_box.max[i] - zmp[i] } else { zmp[i] - zmp_box.min[i] };
        let d = ankle_share * room.max(0.0);
        gain * e.signum() * (e.abs() * g - d * (g - 1.0)).max(0.0)
    })
}

/// How much later [s] (negative: sooner) a single support's touchdown should come for the DCM
/// error `error` [m], the reference DCM `way` [m] from the support's ZMP, with the LIPM's
/// `omega` [1/s]: the shift after which the error is least ([`error_after_shift`]), within
/// `earlier` and `later` [s]. An error that sends the DCM back past the ZMP (no touchdown time
/// reaches the plan's state) asks for `later`; no way (the DCM on its ZMP) shifts nothing.
pub fn touchdown_shift(error: &Vector2<f64>, way: &Vector2<f64>, omega: f64, earlier: f64, later: f64) -> f64 {
    let w2 = way.norm_squared();
    if w2 < 1e-8 {
        return 0.0;
    }
    let q = 1.0 + error.dot(way) / w2;
    let shift = if q > 0.0 { -q.ln() / omega } else { later };
    shift.clamp(-earlier.max(0.0), later.max(0.0))
}

/// The DCM error [m] from the reference of a single support whose touchdown came `shift` [s]
/// later (negative: sooner), for the error `error` [m] now, the reference DCM `way` [m] from the
/// support's ZMP: `error + way (1 - exp(-omega shift))`.
pub fn error_after_shift(error: &Vector2<f64>, way: &Vector2<f64>, omega: f64, shift: f64) -> Vector2<f64> {
    error + way * (1.0 - (-omega * shift).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    const OMEGA: f64 = 3.55;

    fn sole() -> (Vector2<f64>, ZmpBox) {
        // A support sole's box 0.16 x 0.08 m, the reference ZMP 1 cm inside of its centre.
        let zmp_box = ZmpBox { min: Vector2::new(-0.08, -0.04), max: Vector2::new(0.08, 0.04) };
        (Vector2::new(0.0, 0.01), zmp_box)
    }

    /// The LIPM's DCM error at the touchdown `tau` [s] away from `e`, the ZMP held `d` off its
    /// reference (integrated in 0.1 ms steps, not from the closed form).
    fn error_at_touchdown(e: Vector2<f64>, d: Vector2<f64>, tau: f64) -> Vector2<f64> {
        let dt = 1e-4;
        let mut e = e;
        for _ in 0..(tau / dt).round() as usize {
            e += OMEGA * (e - d) * dt;
        }
        e
    }

    #[test]
    fn the_move_is_where_the_dcm_error_reaches_at_touchdown_with_the_ankles_at_their_share() {
        let (zmp, zmp_box) = sole();
        let tau = 0.4;
        for (e, share) in [
            (Vector2::new(0.0, 0.06), 0.5),
            (Vector2::new(0.05, -0.04), 0.5),
            (Vector2::new(-0.09, 0.02), 1.0),
            (Vector2::new(0.04, 0.04), 0.0),
        ] {
            let m = landing_move(&e, &zmp, &zmp_box, OMEGA, tau, 0.0, share);
            // The ankles at their share of the room towards the error, each axis.
            let d = Vector2::from_fn(|i, _| {
                let room = if e[i] >= 0.0 { zmp_box.max[i] - zmp[i] } else { zmp[i] - zmp_box.min[i] };
                if e[i] == 0.0 {
                    0.0
                } else {
                    e[i].signum() * share * room
                }
            });
            let reached = error_at_touchdown(e, d, tau);
            for i in 0..2 {
                if m[i] != 0.0 {
                    assert!((m[i] - reached[i]).abs() < 2e-4, "{e:?} x {share}: moved {m:?}, reached {reached:?}");
                    assert_eq!(m[i].signum(), e[i].signum());
                }
            }
        }
    }

    #[test]
    fn an_error_the_ankles_bring_back_by_touchdown_moves_nothing() {
        let (zmp, zmp_box) = sole();
        let tau = 0.3;
        let g = (OMEGA * tau).exp();
        // Forward room 8 cm, half of it counted: errors up to 4 (1 - 1/g) cm are caught.
        let caught = 0.5 * 0.08 * (1.0 - 1.0 / g);
        let m = landing_move(&Vector2::new(0.98 * caught, 0.0), &zmp, &zmp_box, OMEGA, tau, 0.0, 0.5);
        assert_eq!(m, Vector2::zeros());
        // The ZMP that catches it is within the share: the error is back to zero at touchdown.
        let d = 0.98 * caught * g / (g - 1.0);
        assert!(d <= 0.5 * 0.08);
        let reached = error_at_touchdown(Vector2::new(0.98 * caught, 0.0), Vector2::new(d, 0.0), tau);
        assert!(reached.x.abs() < 1e-4, "{reached:?}");
        // Just past it, the landing moves; the move grows continuously from zero.
        let m = landing_move(&Vector2::new(1.02 * caught, 0.0), &zmp, &zmp_box, OMEGA, tau, 0.0, 0.5);
        assert!(m.x > 0.0 && m.x < 0.002, "{m:?}");
        assert_eq!(m.y, 0.0);
    }

    #[test]
    fn the_room_is_counted_towards_the_error_from_the_reference_zmp() {
        let (zmp, zmp_box) = sole();
        // Leftwards the room is 3 cm (reference 1 cm left of the centre), rightwards 5 cm: the
        // same error moves the landing further to the left.
        let left = landing_move(&Vector2::new(0.0, 0.05), &zmp, &zmp_box, OMEGA, 0.4, 0.0, 1.0);
        let right = landing_move(&Vector2::new(0.0, -0.05), &zmp, &zmp_box, OMEGA, 0.4, 0.0, 1.0);
        assert!(left.y > -right.y && right.y < 0.0, "{left:?} {right:?}");
        // At touchdown (tau = 0), the move is the error less the share of the room.
        let m = landing_move(&Vector2::new(0.0, 0.05), &zmp, &zmp_box, OMEGA, 0.0, 0.0, 1.0);
        assert!((m.y - 0.05).abs() < 1e-12, "{m:?}");
    }

    /// The DCM `xi` after `duration` [s] with the ZMP moving linearly from `from` to `to`.
    fn dcm_after_transfer(xi: Vector2<f64>, from: Vector2<f64>, to: Vector2<f64>, duration: f64) -> Vector2<f64> {
        let dt = 1e-5;
        let n = (duration / dt).round() as usize;
        let mut xi = xi;
        for k in 0..n {
            let z = from + (to - from) * ((k as f64 + 0.5) / n as f64);
            xi += OMEGA * (xi - z) * dt;
        }
        xi
    }

    #[test]
    fn after_the_double_support_the_dcm_stands_to_the_moved_landing_as_it_would_have_to_the_planned_one() {
        let (zmp, zmp_box) = sole();
        let (tau, transfer) = (0.4, 0.2);
        // The planned walk: at touchdown the DCM 4 cm inside of the landing 13.7 cm to the left.
        let landing = Vector2::new(0.2, 0.147);
        let planned_touchdown = Vector2::new(0.16, 0.107);
        let nominal = dcm_after_transfer(planned_touchdown, zmp, landing, transfer) - landing;
        for e in [Vector2::new(0.0, 0.05), Vector2::new(0.05, 0.08), Vector2::new(-0.06, 0.0)] {
            let m = landing_move(&e, &zmp, &zmp_box, OMEGA, tau, transfer, 0.5);
            let d = Vector2::from_fn(|i, _| {
                let room = if e[i] >= 0.0 { zmp_box.max[i] - zmp[i] } else { zmp[i] - zmp_box.min[i] };
                if e[i] == 0.0 {
                    0.0
                } else {
                    e[i].signum() * 0.5 * room
                }
            });
            // Pushed: the single support with the ankles at their share, then the transfer onto the
            // moved landing (from the ZMP where it was: the transfer is the same shape).
            let touchdown = planned_touchdown + error_at_touchdown(e, d, tau);
            let after = dcm_after_transfer(touchdown, zmp, landing + m, transfer) - (landing + m);
            assert!((after - nominal).norm() < 1e-3, "{e:?}: moved {m:?}, {after:?} for {nominal:?}");
            // Further than the DCM at touchdown: the DCM runs on ahead of the transfer.
            assert!(m.norm() > error_at_touchdown(e, d, tau).norm());
        }
    }

    /// The DCM after `duration` [s] on the ZMP `z` from `xi` (integrated in 1e-5 s steps).
    fn dcm_on(xi: Vector2<f64>, z: Vector2<f64>, duration: f64) -> Vector2<f64> {
        dcm_after_transfer(xi, z, z, duration)
    }

    #[test]
    fn a_dcm_pushed_along_its_way_lands_sooner_where_the_plan_has_it_at_touchdown() {
        // A single support on z, the reference DCM 4.8 cm out and 6 cm ahead of it, 0.3 s before
        // the touchdown; the DCM pushed 1.5 cm further along that way.
        let z = Vector2::new(0.0, -0.07);
        let way = Vector2::new(0.06, 0.048);
        let tau = 0.3;
        let planned = dcm_on(z + way, z, tau);
        let error = way * (0.015 / way.norm());
        let shift = touchdown_shift(&error, &way, OMEGA, 0.2, 0.2);
        assert!(shift < -0.02, "{shift}");
        // Landing `shift` sooner, the DCM is where the plan had it at touchdown.
        let reached = dcm_on(z + way + error, z, tau + shift);
        assert!((reached - planned).norm() < 1e-4, "{reached:?} against {planned:?}");
        // And the error from the re-timed reference is then zero.
        assert!(error_after_shift(&error, &way, OMEGA, shift).norm() < 1e-12);
        // Held back along it, the touchdown comes later, to the same state.
        let back = -error * 0.5;
        let shift = touchdown_shift(&back, &way, OMEGA, 0.2, 0.2);
        assert!(shift > 0.02, "{shift}");
        let reached = dcm_on(z + way + back, z, tau + shift);
        assert!((reached - planned).norm() < 1e-4, "{reached:?} against {planned:?}");
    }

    #[test]
    fn the_shift_is_bounded_and_leaves_the_error_across_the_way_to_the_landing() {
        let way = Vector2::new(0.0, 0.05);
        // Across the way: no shift, the error unchanged.
        let across = Vector2::new(0.03, 0.0);
        assert_eq!(touchdown_shift(&across, &way, OMEGA, 0.2, 0.2), 0.0);
        assert_eq!(error_after_shift(&across, &way, OMEGA, 0.0), across);
        // A large push ahead: the soonest allowed, and the error left is what a landing move
        // catches, along the way.
        let ahead = Vector2::new(0.0, 0.2);
        let shift = touchdown_shift(&ahead, &way, OMEGA, 0.1, 0.2);
        assert_eq!(shift, -0.1);
        let left = error_after_shift(&ahead, &way, OMEGA, shift);
        assert!(left.y > 0.0 && left.y < ahead.y && left.x == 0.0, "{left:?}");
        // Sent back past the ZMP: the latest allowed; none allowed: none.
        assert_eq!(touchdown_shift(&Vector2::new(0.0, -0.06), &way, OMEGA, 0.1, 0.15), 0.15);
        assert_eq!(touchdown_shift(&ahead, &way, OMEGA, 0.0, 0.0), 0.0);
        // No way (the DCM on its ZMP): nothing to time.
        assert_eq!(touchdown_shift(&ahead, &Vector2::zeros(), OMEGA, 0.2, 0.2), 0.0);
    }
}
