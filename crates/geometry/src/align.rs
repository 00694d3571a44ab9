//! Alignment and scaling of a raw solution into the user's world frame.
//!
//! Inputs are positions in the raw frame: the origin sample `o`, the x-axis
//! sample(s) `xᵢ`, the xy-plane samples `pⱼ`, and the station positions
//! (for the up/down de-flip only).
//!
//! ## Method (closed form, no iteration)
//! 1. **Origin → 0 exactly**: translate by `−o`.
//! 2. **x-axis sample on +X exactly**: `x̂ = normalize(x̄ − o)` with `x̄` the
//!    mean of the x-axis samples. This is the least-squares solution of
//!    cflib's residuals (`y, z` of the x-axis sample = 0) when they are
//!    satisfied exactly, and it already points to **+X** (cflib's first
//!    de-flip, `Rz(π)` when x < 0, can never trigger).
//! 3. **Floor plane z = 0 in least squares**: with x̂ fixed, the remaining
//!    freedom is the rotation about x̂, i.e. the floor normal `ẑ ⊥ x̂`.
//!    Minimising `Σⱼ (ẑ·(pⱼ − o))²` over unit `ẑ ⊥ x̂` is the smallest
//!    eigenvector of the 2×2 scatter of the `pⱼ − o` projected onto the plane
//!    ⊥ x̂ (exact when there is a single xy-plane sample).
//!    `ŷ = ẑ × x̂`, and `world_from_raw` has rows `x̂, ŷ, ẑ`.
//! 4. **Up/down de-flip** (cflib §5.1 second rule): if the mean z of the
//!    stations is negative, rotate by `Rx(π)` (ẑ → −ẑ, ŷ → −ŷ).
//! 5. **Scale**: `s = reference_distance_m / x` where `x` is the aligned
//!    **x coordinate** of the mean x-axis sample (= its distance from the
//!    origin sample, as it lies on +X after step 2). cflib uses the 3-D norm
//!    of the aligned x-axis position measured from the frame origin; the two
//!    agree here because our origin constraint is exact.
//!
//! The world point of a raw point is `p_w = s · (world_from_raw · p_raw)`,
//! a pose maps to `(R_align·R, s·(R_align·t + t_align))`.

#![allow(clippy::neg_cmp_op_on_partial_ord)] // `!(x > t)` deliberately also rejects NaN

use nalgebra::{Matrix2, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::types::Pose;

/// Alignment failures (degenerate reference samples).
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum AlignError {
    /// No x-axis sample position.
    #[error("no x-axis sample")]
    NoXAxis,
    /// No xy-plane sample position.
    #[error("no xy-plane sample")]
    NoXyPlane,
    /// The x-axis sample coincides with the origin sample.
    #[error("the x-axis sample is {distance_m} m from the origin sample")]
    XAxisAtOrigin { distance_m: f64 },
    /// The xy-plane samples lie on the x axis: the floor plane is undefined.
    #[error("the xy-plane samples are on the x axis (off-axis spread {spread_m} m)")]
    XyPlaneOnAxis { spread_m: f64 },
    /// A non-positive or non-finite reference distance.
    #[error("invalid reference distance {0} m")]
    InvalidReferenceDistance(f64),
}

/// Rigid transform and scale from the raw solver frame to the world frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// Rigid part, applied first.
    pub world_from_raw: Pose,
    /// Uniform scale applied after the rigid part.
    pub scale: f64,
}

impl Alignment {
    /// Identity (no alignment).
    pub fn identity() -> Self {
        Alignment { world_from_raw: Pose::identity(), scale: 1.0 }
    }

    /// A raw point in world coordinates.
    pub fn point(&self, p_raw: &Point3<f64>) -> Point3<f64> {
        Point3::from((self.world_from_raw * p_raw).coords * self.scale)
    }

    /// A raw `raw_from_x` pose as `world_from_x`.
    pub fn pose(&self, raw_from_x: &Pose) -> Pose {
        let p = self.world_from_raw * raw_from_x;
        Pose::from_parts(Translation3::from(p.translation.vector * self.scale), p.rotation)
    }

    /// Inverse map of [`Alignment::pose`]: a world pose back into the raw frame.
    pub fn raw_pose(&self, world_from_x: &Pose) -> Pose {
        let unscaled = Pose::from_parts(Translation3::from(world_from_x.translation.vector / self.scale), world_from_x.rotation);
        self.world_from_raw.inverse() * unscaled
    }
}

/// Compute the alignment (see module docs). Positions in the raw frame.
pub fn compute_alignment(
    origin: &Point3<f64>,
    x_axis: &[Point3<f64>],
    xy_plane: &[Point3<f64>],
    bs_positions: &[Point3<f64>],
    reference_distance_m: f64,
) -> Result<Alignment, AlignError> {
    if !(reference_distance_m.is_finite() && reference_distance_m > 0.0) {
        return Err(AlignError::InvalidReferenceDistance(reference_distance_m));
    }
    if x_axis.is_empty() {
        return Err(AlignError::NoXAxis);
    }
    if xy_plane.is_empty() {
        return Err(AlignError::NoXyPlane);
    }
    let xm = x_axis.iter().map(|p| p.coords).sum::<Vector3<f64>>() / x_axis.len() as f64 - origin.coords;
    let dist = xm.norm();
    if !(dist > 1e-6) {
        return Err(AlignError::XAxisAtOrigin { distance_m: dist });
    }
    let ex = xm / dist;
    // orthonormal basis (a, b) of the plane ⊥ ex
    let helper = if ex.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let a = ex.cross(&helper).normalize();
    let b = ex.cross(&a);
    let mut scatter = Matrix2::zeros();
    let mut spread = 0.0f64;
    for p in xy_plane {
        let d = p.coords - origin.coords;
        let q = nalgebra::Vector2::new(d.dot(&a), d.dot(&b));
        spread = spread.max(q.norm());
        scatter += q * q.transpose();
    }
    if !(spread > 1e-6) {
        return Err(AlignError::XyPlaneOnAxis { spread_m: spread });
    }
    // smallest eigenvector of the symmetric 2×2 scatter
    let eig = scatter.symmetric_eigen();
    let i = if eig.eigenvalues[0] <= eig.eigenvalues[1] { 0 } else { 1 };
    let n2 = eig.eigenvectors.column(i);
    let mut ez = (a * n2[0] + b * n2[1]).normalize();
    // de-flip: stations above the floor on average
    let mean_z = if bs_positions.is_empty() {
        0.0
    } else {
        bs_positions.iter().map(|p| (p.coords - origin.coords).dot(&ez)).sum::<f64>() / bs_positions.len() as f64
    };
    if mean_z < 0.0 {
        ez = -ez;
    }
    let ey = ez.cross(&ex);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[ex.transpose(), ey.transpose(), ez.transpose()]));
    let t = -(r * origin.coords);
    Ok(Alignment {
        world_from_raw: Pose::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r)),
        scale: reference_distance_m / dist,
    })
}

/// Problem-sample indices of the reference samples (by session role).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReferenceSamples {
    /// The first `Origin` sample (problem sample 0 in the pipeline).
    pub origin: Option<usize>,
    /// `XAxis` samples.
    pub x_axis: Vec<usize>,
    /// `XyPlane` samples.
    pub xy_plane: Vec<usize>,
}

impl ReferenceSamples {
    /// Find them in a problem by the roles of its session samples.
    pub fn find(problem: &crate::problem::Problem, session: &crate::types::Session) -> Self {
        use crate::types::SampleRole;
        let mut r = ReferenceSamples::default();
        for (j, &si) in problem.sample_session_indices().iter().enumerate() {
            match session.samples.get(si).map(|s| s.role) {
                Some(SampleRole::Origin) if r.origin.is_none() => r.origin = Some(j),
                Some(SampleRole::XAxis) => r.x_axis.push(j),
                Some(SampleRole::XyPlane) => r.xy_plane.push(j),
                _ => {}
            }
        }
        r
    }

    /// The alignment of a raw state from these samples' positions.
    pub fn align(&self, state: &crate::problem::State, reference_distance_m: f64) -> Result<Alignment, AlignError> {
        let pos = |j: usize| Point3::from(state.world_from_cf[j].translation.vector);
        // without an origin sample the raw origin (the gauge sample's frame) is used
        let origin = self.origin.map(pos).unwrap_or_else(Point3::origin);
        let x: Vec<Point3<f64>> = self.x_axis.iter().map(|&j| pos(j)).collect();
        let xy: Vec<Point3<f64>> = self.xy_plane.iter().map(|&j| pos(j)).collect();
        let bs: Vec<Point3<f64>> = state.world_from_bs.iter().map(|p| Point3::from(p.translation.vector)).collect();
        compute_alignment(&origin, &x, &xy, &bs, reference_distance_m)
    }
}

/// Collect the reference positions of a raw state and compute its
/// alignment: problem samples whose session role is `Origin`, `XAxis`,
/// `XyPlane` (the first `Origin` is used; it is problem sample 0 in the pipeline).
pub fn align_state(
    problem: &crate::problem::Problem,
    state: &crate::problem::State,
    session: &crate::types::Session,
    reference_distance_m: f64,
) -> Result<Alignment, AlignError> {
    ReferenceSamples::find(problem, session).align(state, reference_distance_m)
}
