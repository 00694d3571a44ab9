//! so(3) / SO(3) helpers and the pose manifold used by the refinement.
//!
//! ## Pose manifold (the convention every Jacobian in this crate uses)
//! A pose `a_from_b = (R, t)` is treated as an element of SO(3) × ℝ³ (not
//! SE(3)) with a 6-vector tangent `δ = [ω, ν]` (rotation first, then
//! translation):
//!
//! ```text
//! R ⊞ δ = exp(ω̂) · R        (left perturbation: ω in the parent frame `a`)
//! t ⊞ δ = t + ν             (additive, ν in the parent frame `a`)
//! ```
//!
//! For `world_from_bs` this means ω rotates the station about its own
//! centre with axes expressed in world, and ν moves its position in world.
//! The translation block of a covariance is therefore directly the position
//! covariance of the station (used by the diagnostics).
//!
//! ## Invariants (tested in `tests/so3_props.rs`)
//! * `exp(log R) = R` for every rotation, `log(exp ω) = ω` for `|ω| < π`;
//! * `x ⊞ 0 = x`, `(x ⊞ δ) ⊟ x = δ` for `|ω| < π`;
//! * `exp(ω)` is orthonormal with determinant +1.

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

use crate::types::Pose;

/// Skew-symmetric matrix `ω̂` with `ω̂ · v = ω × v`.
#[inline]
pub fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Inverse of [`hat`] (takes the antisymmetric part).
#[inline]
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(m[(2, 1)] - m[(1, 2)], m[(0, 2)] - m[(2, 0)], m[(1, 0)] - m[(0, 1)]) * 0.5
}

/// Exponential map so(3) → SO(3) (Rodrigues):
/// `exp(ω̂) = I + sin θ/θ · ω̂ + (1 − cos θ)/θ² · ω̂²`, θ = |ω|, with Taylor
/// coefficients below θ = 1e-4 (relative error < 1e-16 there).
pub fn exp(w: &Vector3<f64>) -> Rotation3<f64> {
    let theta2 = w.norm_squared();
    let (a, b) = if theta2 < 1e-8 {
        (1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
    } else {
        let theta = theta2.sqrt();
        (theta.sin() / theta, (1.0 - theta.cos()) / theta2)
    };
    let k = hat(w);
    Rotation3::from_matrix_unchecked(Matrix3::identity() + k * a + k * k * b)
}

/// Logarithm SO(3) → so(3): the rotation vector ω with `exp(ω) = R`, |ω| ≤ π.
/// Uses the unit quaternion for numerical robustness near 0 and near π.
pub fn log(r: &Rotation3<f64>) -> Vector3<f64> {
    let q = UnitQuaternion::from_rotation_matrix(r);
    // q and −q are the same rotation; pick w ≥ 0 so the angle is in [0, π].
    let (w, v) = if q.w < 0.0 { (-q.w, -q.imag()) } else { (q.w, q.imag()) };
    let s = v.norm();
    if s < 1e-12 {
        // θ ≈ 2·s/w; first order is exact to 1e-24.
        return v * (2.0 / w.max(1e-300));
    }
    let theta = 2.0 * s.atan2(w);
    v * (theta / s)
}

/// `pose ⊞ δ` on SO(3) × ℝ³ with tangent `[ω, ν]`, left rotation
/// perturbation (see module docs).
pub fn oplus(pose: &Pose, delta: &Vector6<f64>) -> Pose {
    let w = Vector3::new(delta[0], delta[1], delta[2]);
    let nu = Vector3::new(delta[3], delta[4], delta[5]);
    let r = exp(&w) * pose.rotation.to_rotation_matrix();
    Pose::from_parts(Translation3::from(pose.translation.vector + nu), UnitQuaternion::from_rotation_matrix(&r))
}

/// `b ⊟ a`: the tangent δ with `a ⊞ δ = b` (|ω| < π).
pub fn ominus(b: &Pose, a: &Pose) -> Vector6<f64> {
    let r = b.rotation.to_rotation_matrix() * a.rotation.to_rotation_matrix().inverse();
    let w = log(&r);
    let t = b.translation.vector - a.translation.vector;
    Vector6::new(w.x, w.y, w.z, t.x, t.y, t.z)
}

/// Angle of the relative rotation between two poses, rad.
pub fn rotation_angle_between(a: &Pose, b: &Pose) -> f64 {
    a.rotation.angle_to(&b.rotation)
}
