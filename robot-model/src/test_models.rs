//! Models and configurations for the unit tests.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::model::Model;

/// The shipped HRP-4C model.
pub fn hrp4c() -> Model {
    Model::from_urdf_str(include_str!("../models/hrp4c/hrp4c.urdf"), "hrp4c.urdf").unwrap()
}

/// A reproducible pseudo-random base pose and joint vector within limits.
pub fn random_configuration(model: &Model, seed: u64) -> (Isometry3<f64>, Vec<f64>) {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64) / ((1u64 << 53) as f64)
    };
    let q = model
        .joints
        .iter()
        .map(|j| {
            let (lo, hi) = (j.lower.max(-3.0), j.upper.min(3.0));
            lo + (hi - lo) * next()
        })
        .collect();
    let base = Isometry3::from_parts(
        Translation3::new(next() - 0.5, next() - 0.5, 0.5 + next()),
        UnitQuaternion::from_euler_angles(next() - 0.5, next() - 0.5, 3.0 * (next() - 0.5)),
    );
    (base, q)
}
