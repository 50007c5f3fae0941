//! The support area: the convex hull of the soles in contact, projected on the ground, and the
//! signed distance of a point (the measured ZMP) to its edge
//! ([`robot_model::convex_polygon::ConvexPolygon`]). Fixed-size, allocation-free.
//!
//! The summary's `zmp_saturation_ratio` is the fraction of cycles with a foot in contact whose
//! measured ZMP lies within [`SATURATION_MARGIN_M`] of the edge (or outside): the ZMP "sticking"
//! to the support boundary that Figure 1 of the stair-climbing talk shows without CoM admittance.

use nalgebra::{Point3, Vector2};
pub use robot_model::convex_polygon::ConvexPolygon as SupportArea;
use robot_model::convex_polygon::MAX_POINTS;

use crate::wrench_distribution::Foot;

/// Distance to the support edge under which the measured ZMP counts as saturated [m].
pub const SATURATION_MARGIN_M: f64 = 0.005;

/// The hull of the soles whose `contact` flag is set; `None` when none is.
pub fn from_soles(soles: &[Foot; 2], contact: [bool; 2]) -> Option<SupportArea> {
    let mut points = [Vector2::zeros(); MAX_POINTS];
    let mut n = 0;
    for (sole, _) in soles.iter().zip(contact).filter(|(_, c)| *c) {
        for x in sole.x {
            for y in sole.y {
                let p = sole.pose * Point3::new(x, y, 0.0);
                points[n] = Vector2::new(p.x, p.y);
                n += 1;
            }
        }
    }
    (n > 0).then(|| SupportArea::hull(&mut points[..n]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use robot_model::convex_polygon::cross;

    fn sole(x: f64, y: f64, yaw: f64) -> Foot {
        Foot {
            pose: Isometry3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)),
            x: [-0.08, 0.08],
            y: [-0.04, 0.04],
        }
    }

    #[test]
    fn two_parallel_soles_make_a_rectangle() {
        let area = from_soles(&[sole(0.0, 0.1, 0.0), sole(0.0, -0.1, 0.0)], [true, true]).unwrap();
        assert_eq!(area.vertices().len(), 4);
        // Rectangle x in [-0.08, 0.08], y in [-0.14, 0.14].
        assert!((area.signed_distance(&Vector2::new(0.0, 0.0)) - 0.08).abs() < 1e-12);
        assert!((area.signed_distance(&Vector2::new(0.07, 0.0)) - 0.01).abs() < 1e-12);
        assert!((area.signed_distance(&Vector2::new(0.0, 0.135)) - 0.005).abs() < 1e-12);
        assert!((area.signed_distance(&Vector2::new(0.11, 0.0)) + 0.03).abs() < 1e-12);
        // Outside a corner: the distance to the corner.
        assert!((area.signed_distance(&Vector2::new(0.11, 0.18)) + 0.05).abs() < 1e-12);
    }

    #[test]
    fn single_support_is_the_support_sole_only() {
        let area = from_soles(&[sole(0.0, 0.1, 0.0), sole(0.0, -0.1, 0.0)], [false, true]).unwrap();
        assert!((area.signed_distance(&Vector2::new(0.0, -0.1)) - 0.04).abs() < 1e-12);
        assert!(area.signed_distance(&Vector2::new(0.0, 0.0)) < 0.0);
        assert!(from_soles(&[sole(0.0, 0.1, 0.0), sole(0.0, -0.1, 0.0)], [false, false]).is_none());
    }

    #[test]
    fn staggered_and_turned_soles_give_a_hexagon_whose_distances_match_brute_force() {
        let soles = [sole(0.1, 0.1, 0.3), sole(-0.05, -0.1, -0.2)];
        let area = from_soles(&soles, [true, true]).unwrap();
        let v = area.vertices();
        assert!(v.len() >= 5 && v.len() <= 8, "{} vertices", v.len());
        // Counter-clockwise and convex.
        for i in 0..v.len() {
            assert!(cross(&v[i], &v[(i + 1) % v.len()], &v[(i + 2) % v.len()]) > 0.0);
        }
        // Every corner of both soles is inside or on the hull.
        for s in &soles {
            for x in s.x {
                for y in s.y {
                    let p = s.pose * Point3::new(x, y, 0.0);
                    assert!(area.signed_distance(&Vector2::new(p.x, p.y)) > -1e-12);
                }
            }
        }
        // Against brute force: the distance to the boundary sampled densely.
        let mut rng = 12345u64;
        for _ in 0..200 {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let px = ((rng >> 33) as f64 / (1u64 << 31) as f64) * 0.5 - 0.25;
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let py = ((rng >> 33) as f64 / (1u64 << 31) as f64) * 0.5 - 0.25;
            let p = Vector2::new(px, py);
            let mut best = f64::INFINITY;
            for i in 0..v.len() {
                let (a, b) = (v[i], v[(i + 1) % v.len()]);
                for k in 0..=2000 {
                    let q = a + (b - a) * (k as f64 / 2000.0);
                    best = best.min((p - q).norm());
                }
            }
            let d = area.signed_distance(&p);
            assert!((d.abs() - best).abs() < 2e-4, "{p:?}: {d} vs {best}");
        }
    }
}
