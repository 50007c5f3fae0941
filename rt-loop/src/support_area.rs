//! The support area: the convex hull of the soles in contact, projected on the ground, and the
//! signed distance of a point (the measured ZMP) to its edge. Fixed-size, allocation-free.
//!
//! The summary's `zmp_saturation_ratio` is the fraction of cycles with a foot in contact whose
//! measured ZMP lies within [`SATURATION_MARGIN_M`] of the edge (or outside): the ZMP "sticking"
//! to the support boundary that Figure 1 of the stair-climbing talk shows without CoM admittance.

use nalgebra::{Point3, Vector2};

use crate::wrench_distribution::Foot;

/// Distance to the support edge under which the measured ZMP counts as saturated [m].
pub const SATURATION_MARGIN_M: f64 = 0.005;

/// Corners of two soles.
const MAX_POINTS: usize = 8;

/// A convex polygon, counter-clockwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportArea {
    vertices: [Vector2<f64>; MAX_POINTS],
    count: usize,
}

fn cross(o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

impl SupportArea {
    /// The hull of the soles whose `contact` flag is set; `None` when none is.
    pub fn from_soles(soles: &[Foot; 2], contact: [bool; 2]) -> Option<Self> {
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
        (n > 0).then(|| Self::hull(&mut points[..n]))
    }

    /// Convex hull (Andrew's monotone chain) of at most eight points.
    fn hull(points: &mut [Vector2<f64>]) -> Self {
        // Insertion sort: at most eight points, no allocation.
        for i in 1..points.len() {
            let mut j = i;
            while j > 0 && (points[j - 1].x, points[j - 1].y) > (points[j].x, points[j].y) {
                points.swap(j - 1, j);
                j -= 1;
            }
        }
        let mut chain = [Vector2::zeros(); 2 * MAX_POINTS];
        let mut k = 0;
        for p in points.iter() {
            while k >= 2 && cross(&chain[k - 2], &chain[k - 1], p) <= 0.0 {
                k -= 1;
            }
            chain[k] = *p;
            k += 1;
        }
        let lower = k + 1;
        for p in points.iter().rev().skip(1) {
            while k >= lower && cross(&chain[k - 2], &chain[k - 1], p) <= 0.0 {
                k -= 1;
            }
            chain[k] = *p;
            k += 1;
        }
        let count = if points.len() == 1 { 1 } else { k - 1 };
        let mut vertices = [Vector2::zeros(); MAX_POINTS];
        vertices[..count].copy_from_slice(&chain[..count]);
        Self { vertices, count }
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Vector2<f64>] {
        &self.vertices[..self.count]
    }

    /// Signed distance of `p` to the edge [m]: positive inside, negative outside.
    pub fn signed_distance(&self, p: &Vector2<f64>) -> f64 {
        let v = self.vertices();
        if v.len() < 3 {
            return -v.iter().map(|q| (p - q).norm()).fold(f64::INFINITY, f64::min);
        }
        let mut inside = true;
        let mut to_edge_lines = f64::INFINITY;
        let mut to_segments = f64::INFINITY;
        for i in 0..v.len() {
            let (a, b) = (v[i], v[(i + 1) % v.len()]);
            let edge = b - a;
            let length = edge.norm();
            let side = cross(&a, &b, p) / length; // > 0: left of the edge, inside
            inside &= side >= 0.0;
            to_edge_lines = to_edge_lines.min(side);
            let t = ((p - a).dot(&edge) / (length * length)).clamp(0.0, 1.0);
            to_segments = to_segments.min((p - (a + edge * t)).norm());
        }
        if inside {
            to_edge_lines
        } else {
            -to_segments
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    fn sole(x: f64, y: f64, yaw: f64) -> Foot {
        Foot {
            pose: Isometry3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)),
            x: [-0.08, 0.08],
            y: [-0.04, 0.04],
        }
    }

    #[test]
    fn two_parallel_soles_make_a_rectangle() {
        let area = SupportArea::from_soles(&[sole(0.0, 0.1, 0.0), sole(0.0, -0.1, 0.0)], [true, true]).unwrap();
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
        let area = SupportArea::from_soles(&[sole(0.0, 0.1, 0.0), sole(0.0, -0.1, 0.0)], [false, true]).unwrap();
        assert!((area.signed_distance(&Vector2::new(0.0, -0.1)) - 0.04).abs() < 1e-12);
        assert!(area.signed_distance(&Vector2::new(0.0, 0.0)) < 0.0);
        assert!(SupportArea::from_soles(&[sole(0.0, 0.1, 0.0), sole(0.0, -0.1, 0.0)], [false, false]).is_none());
    }

    #[test]
    fn staggered_and_turned_soles_give_a_hexagon_whose_distances_match_brute_force() {
        let soles = [sole(0.1, 0.1, 0.3), sole(-0.05, -0.1, -0.2)];
        let area = SupportArea::from_soles(&soles, [true, true]).unwrap();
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
