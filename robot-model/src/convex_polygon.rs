//! Convex polygons of at most eight vertices on the ground plane (the support area of two soles):
//! the hull of a few points and the signed distance of a point to its edge. Fixed-size,
//! allocation-free, shared by the rt-loop (support area of the soles in contact) and the pattern
//! benchmarks.

use nalgebra::Vector2;

/// Most points a hull is built from (the corners of two soles).
pub const MAX_POINTS: usize = 8;

/// A convex polygon, counter-clockwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvexPolygon {
    vertices: [Vector2<f64>; MAX_POINTS],
    count: usize,
}

/// `(a - o) x (b - o)`: positive when `o, a, b` turn counter-clockwise.
pub fn cross(o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

impl ConvexPolygon {
    /// Convex hull (Andrew's monotone chain) of one to [`MAX_POINTS`] points (reordered).
    pub fn hull(points: &mut [Vector2<f64>]) -> Self {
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
