//! The sweep residual: one sensor seen by one base station, in the angle
//! domain, with analytic Jacobians; and the robust losses.
//!
//! ## Residual
//! ```text
//! r = α_meas − α(ᵇˢT_w · ʷT_cf · s_cf)        ∈ ℝ², rad, slots [h, v]
//! α(x, y, z) = (atan2(y, x), atan2(z, x))     (LH1 angles, crate::model)
//! ```
//! with `ʷT_bs = (R_b, t_b)` (`world_from_bs`), `ʷT_cf = (R_c, t_c)`
//! (`world_from_cf`) and `s_cf` the sensor position on the deck.
//!
//! **Why the angle domain.** The Lighthouse measurement noise is (to first
//! order) independent Gaussian noise on each sweep angle, so
//! minimising ½ Σ r² over angles is the maximum-likelihood estimate and
//! `JᵀJ/σ²` is the Fisher information. cflib instead minimises
//! `tan(Δα) · ‖t_b − t_cf‖`, a metric distance to the light plane: that
//! weights far samples more (by distance²) although their angles are no
//! more precise, which is not ML and biases toward far samples. For
//! |Δα| ≪ 1 the two agree up to that distance weighting.
//!
//! Residuals are wrapped into (−π, π] so a prediction near ±π (a sensor
//! behind the station, only possible from a wild initial guess) gives a
//! finite residual.
//!
//! ## Jacobians (tangent `[ω, ν]`, left rotation perturbation, crate::so3)
//! With `p_w = R_c s + t_c`, `d = p_w − t_b`, `q = R_bᵀ d` and
//! `A = ∂α/∂q` (2×3), `M = A·R_bᵀ`:
//! ```text
//! ∂r/∂[ω_b, ν_b] = [ −M·d̂ ,  M ]      (2×6)   since ∂q/∂ω_b = R_bᵀ d̂, ∂q/∂ν_b = −R_bᵀ
//! ∂r/∂[ω_c, ν_c] = [ M·(R_c s)^ , −M ] (2×6)  since ∂q/∂ω_c = −R_bᵀ (R_c s)^, ∂q/∂ν_c = R_bᵀ
//! ```
//! (the sign flip against ∂q comes from r = meas − prediction).

use nalgebra::{Matrix2x3, Matrix2x6, Matrix3, Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::so3::hat;
use crate::types::{Lh1Angles, Pose};

/// Residual and Jacobian blocks of one sensor seen by one base station.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorResidual {
    /// `[h, v]` measured minus predicted, rad.
    pub residual: Vector2<f64>,
    /// `∂r/∂[ω_b, ν_b]` of `world_from_bs` (2×6).
    pub d_r_d_bs: Matrix2x6<f64>,
    /// `∂r/∂[ω_c, ν_c]` of `world_from_cf` (2×6).
    pub d_r_d_cf: Matrix2x6<f64>,
}

/// Wrap an angle difference into (−π, π].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    if a > -std::f64::consts::PI && a <= std::f64::consts::PI {
        a
    } else {
        let two_pi = 2.0 * std::f64::consts::PI;
        let w = a.rem_euclid(two_pi);
        if w > std::f64::consts::PI {
            w - two_pi
        } else {
            w
        }
    }
}

/// A measured LH1 angle pair with its cosines and sines precomputed, so the
/// residual needs no `atan2` in the common case (see [`angle_residual`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeasuredAngles {
    pub cos_h: f64,
    pub sin_h: f64,
    pub cos_v: f64,
    pub sin_v: f64,
}

impl From<&Lh1Angles> for MeasuredAngles {
    #[inline]
    fn from(a: &Lh1Angles) -> Self {
        let (sin_h, cos_h) = a.horizontal.sin_cos();
        let (sin_v, cos_v) = a.vertical.sin_cos();
        MeasuredAngles { cos_h, sin_h, cos_v, sin_v }
    }
}

/// A measured LH2 sweep angle as its cosine and sine, so its residual needs
/// no `atan2`/`asin` in the common case (crate::model::lh2_sweep_residual).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeasuredSweep {
    pub cos: f64,
    pub sin: f64,
}

impl From<f64> for MeasuredSweep {
    #[inline]
    fn from(a: f64) -> Self {
        let (sin, cos) = a.sin_cos();
        MeasuredSweep { cos, sin }
    }
}

/// `wrap(m − atan2(y, x))` for a measured angle `m` given as `(cos m, sin m)`:
/// rotate `(x, y)` by `−m` and take the angle of the result. For
/// |tan| < 0.02 (every inlier) an odd Taylor series of atan to t⁷ is used
/// (truncation < 6e-17 rad), otherwise `atan2`. Same value as
/// `wrap_angle(m − y.atan2(x))` to rounding, several times cheaper.
#[inline]
pub fn angle_residual(x: f64, y: f64, cos_m: f64, sin_m: f64) -> f64 {
    let xr = x * cos_m + y * sin_m;
    let yr = y * cos_m - x * sin_m;
    -atan2_small(yr, xr)
}

/// `y.atan2(x)` to rounding, without the libm call when the angle is small:
/// for `x > 0` and `|y| < 0.02·x` the odd Taylor series of `atan(y/x)` to
/// t⁷ (truncation < t⁹/9 < 6e-17 rad), otherwise `atan2`.
#[inline]
pub fn atan2_small(y: f64, x: f64) -> f64 {
    if x > 0.0 && y.abs() < 0.02 * x {
        let t = y / x;
        let t2 = t * t;
        t * (1.0 - t2 * (1.0 / 3.0 - t2 * (0.2 - t2 * (1.0 / 7.0))))
    } else {
        y.atan2(x)
    }
}

/// A (base station, deck pose) pair prepared for evaluating its four
/// sensors: rotations as matrices, `R_bᵀ` precomputed. Pure stack data; the
/// refinement's hot loop builds one per observation.
#[derive(Clone, Copy, Debug)]
pub struct PairGeometry {
    bs_from_world_rot: Matrix3<f64>,
    bs_in_world: Vector3<f64>,
    world_from_cf_rot: Matrix3<f64>,
    cf_in_world: Vector3<f64>,
}

impl PairGeometry {
    /// Prepare `world_from_bs`, `world_from_cf`.
    #[inline]
    pub fn new(world_from_bs: &Pose, world_from_cf: &Pose) -> Self {
        PairGeometry {
            bs_from_world_rot: world_from_bs.rotation.to_rotation_matrix().into_inner().transpose(),
            bs_in_world: world_from_bs.translation.vector,
            world_from_cf_rot: world_from_cf.rotation.to_rotation_matrix().into_inner(),
            cf_in_world: world_from_cf.translation.vector,
        }
    }

    /// Sensor position in the base-station frame.
    #[inline]
    pub fn sensor_in_bs(&self, sensor_in_cf: &Point3<f64>) -> Vector3<f64> {
        let p_w = self.world_from_cf_rot * sensor_in_cf.coords + self.cf_in_world;
        self.bs_from_world_rot * (p_w - self.bs_in_world)
    }

    /// Residual only (measured − predicted), rad.
    #[inline]
    pub fn residual(&self, sensor_in_cf: &Point3<f64>, measured: &Lh1Angles) -> Vector2<f64> {
        self.residual_fast(sensor_in_cf, &MeasuredAngles::from(measured))
    }

    /// [`PairGeometry::residual`] with precomputed trigonometry (hot loop).
    #[inline]
    pub fn residual_fast(&self, sensor_in_cf: &Point3<f64>, m: &MeasuredAngles) -> Vector2<f64> {
        let q = self.sensor_in_bs(sensor_in_cf);
        Vector2::new(angle_residual(q.x, q.y, m.cos_h, m.sin_h), angle_residual(q.x, q.z, m.cos_v, m.sin_v))
    }

    /// Residual and both 2×6 Jacobian blocks (see module docs).
    #[inline]
    pub fn residual_and_jacobians(&self, sensor_in_cf: &Point3<f64>, measured: &Lh1Angles) -> SensorResidual {
        self.residual_and_jacobians_fast(sensor_in_cf, &MeasuredAngles::from(measured))
    }

    /// [`PairGeometry::residual_and_jacobians`] with precomputed trigonometry (hot loop).
    #[inline]
    pub fn residual_and_jacobians_fast(&self, sensor_in_cf: &Point3<f64>, ma: &MeasuredAngles) -> SensorResidual {
        let p = self.residual_and_point_gradient_fast(sensor_in_cf, ma);
        let g = p.d_r_d_point;
        let mut d_r_d_bs = Matrix2x6::zeros();
        let mut d_r_d_cf = Matrix2x6::zeros();
        d_r_d_bs.fixed_view_mut::<2, 3>(0, 0).copy_from(&(g * hat(&p.d)));
        d_r_d_bs.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-g));
        d_r_d_cf.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-(g * hat(&p.s_w))));
        d_r_d_cf.fixed_view_mut::<2, 3>(0, 3).copy_from(&g);
        SensorResidual { residual: p.residual, d_r_d_bs, d_r_d_cf }
    }

    /// Residual and its gradient with respect to the sensor's world
    /// position, `g = ∂r/∂p_w = −A·R_bᵀ` (2×3), with the lever arms the pose
    /// Jacobians are made of (module docs: `∂r/∂[ω_b, ν_b] = [g·d̂, −g]`,
    /// `∂r/∂[ω_c, ν_c] = [−g·(R_c s)^, g]`). The refinement accumulates its
    /// normal equations from these factors (crate::refine).
    #[inline]
    pub fn residual_and_point_gradient_fast(&self, sensor_in_cf: &Point3<f64>, ma: &MeasuredAngles) -> PointGradient {
        let s_w = self.world_from_cf_rot * sensor_in_cf.coords;
        let d = s_w + self.cf_in_world - self.bs_in_world;
        let r = &self.bs_from_world_rot;
        let q = r * d;
        let residual =
            Vector2::new(angle_residual(q.x, q.y, ma.cos_h, ma.sin_h), angle_residual(q.x, q.z, ma.cos_v, ma.sin_v));
        // A = ∂(atan2(y,x), atan2(z,x))/∂(x,y,z) = [[−y, x, 0]/ρ_h², [−z, 0, x]/ρ_v²]
        // (guarded at the BS centre); g = −A·R_bᵀ row by row.
        // (one reciprocal per row instead of three divisions: the hot loop)
        let rh = 1.0 / (q.x * q.x + q.y * q.y).max(1e-300);
        let rv = 1.0 / (q.x * q.x + q.z * q.z).max(1e-300);
        let (r0, r1, r2) = (r.row(0), r.row(1), r.row(2));
        let g0 = (r0 * q.y - r1 * q.x) * rh;
        let g1 = (r0 * q.z - r2 * q.x) * rv;
        let d_r_d_point = Matrix2x3::from_rows(&[g0, g1]);
        PointGradient { residual, d_r_d_point, s_w, d }
    }
}

impl PairGeometry {
    /// One LH2 sweep of one sensor, the deck's origin shifted by `shift`
    /// (world, m): `r = a_meas − a_k(ᵇˢT_w · (ʷT_cf · s + shift))` with
    /// `a_k` of crate::model::lh2_sweep_of_point, and its gradient in the
    /// sensor's world position `g = ∂r/∂p_w = −R_b·∂a_k/∂q` (a row, as a
    /// 3-vector). The lever arms are those of
    /// [`PairGeometry::residual_and_point_gradient_fast`], so the pose
    /// Jacobians are `[gᵀd̂, −gᵀ]` (station) and `[−gᵀŝ, gᵀ]` (deck).
    #[inline]
    pub fn sweep_residual_and_gradient(
        &self,
        sensor_in_cf: &Point3<f64>,
        shift: &Vector3<f64>,
        sweep: usize,
        measured: impl Into<MeasuredSweep>,
    ) -> SweepGradient {
        let m = measured.into();
        let s_w = self.world_from_cf_rot * sensor_in_cf.coords;
        let d = s_w + self.cf_in_world + shift - self.bs_in_world;
        let q = self.bs_from_world_rot * d;
        let (residual, da) = crate::model::lh2_sweep_residual(&q, sweep, m.cos, m.sin);
        SweepGradient { residual, g: -(self.bs_from_world_rot.transpose() * da), s_w, d }
    }
}

/// One sweep's residual with its point gradient
/// ([`PairGeometry::sweep_residual_and_gradient`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepGradient {
    /// Measured minus predicted sweep angle, rad.
    pub residual: f64,
    /// `∂r/∂p_w` (the 1×3 row as a vector), rad/m.
    pub g: Vector3<f64>,
    /// `R_c·s`, m.
    pub s_w: Vector3<f64>,
    /// The sensor relative to the station in world axes, m.
    pub d: Vector3<f64>,
}

/// Residual of one sensor with its gradient in the sensor's world position
/// ([`PairGeometry::residual_and_point_gradient_fast`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointGradient {
    /// `[h, v]` measured minus predicted, rad.
    pub residual: Vector2<f64>,
    /// `∂r/∂p_w` (2×3), rad/m.
    pub d_r_d_point: Matrix2x3<f64>,
    /// The sensor's offset from the deck origin in world axes, `R_c·s`, m.
    pub s_w: Vector3<f64>,
    /// The sensor relative to the station in world axes, `p_w − t_b`, m.
    pub d: Vector3<f64>,
}

/// Residual and Jacobians of one sensor (convenience over [`PairGeometry`]).
pub fn sensor_residual(
    world_from_bs: &Pose,
    world_from_cf: &Pose,
    sensor_in_cf: &Point3<f64>,
    measured: &Lh1Angles,
) -> SensorResidual {
    PairGeometry::new(world_from_bs, world_from_cf).residual_and_jacobians(sensor_in_cf, measured)
}

/// Robust loss ρ applied to each scalar angle residual; the refinement
/// minimises Σ ρ(rᵢ) by IRLS (weights `ρ'(r)/r` in the normal equations,
/// the cost itself evaluated with ρ so LM stays monotone).
///
/// `scale_rad` is the kink: residuals below it are treated quadratically.
/// The pipeline ties it to the robust noise estimate σ̂ (k · σ̂).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
#[non_exhaustive]
pub enum RobustLoss {
    /// ρ(r) = ½ r² (plain least squares, maximum likelihood for Gaussian noise).
    Squared,
    /// ρ(r) = ½ r² for |r| ≤ δ, δ(|r| − ½δ) beyond: convex, bounded influence.
    Huber { scale_rad: f64 },
    /// ρ(r) = ½ δ² ln(1 + (r/δ)²): redescending, suppresses gross outliers more.
    Cauchy { scale_rad: f64 },
}

impl RobustLoss {
    /// ρ(r).
    #[inline]
    pub fn rho(&self, r: f64) -> f64 {
        match *self {
            RobustLoss::Squared => 0.5 * r * r,
            RobustLoss::Huber { scale_rad: d } => {
                let a = r.abs();
                if a <= d {
                    0.5 * r * r
                } else {
                    d * (a - 0.5 * d)
                }
            }
            RobustLoss::Cauchy { scale_rad: d } => 0.5 * d * d * (r * r / (d * d)).ln_1p(),
        }
    }

    /// IRLS weight `ρ'(r)/r` ∈ (0, 1].
    #[inline]
    pub fn weight(&self, r: f64) -> f64 {
        match *self {
            RobustLoss::Squared => 1.0,
            RobustLoss::Huber { scale_rad: d } => {
                let a = r.abs();
                if a <= d {
                    1.0
                } else {
                    d / a
                }
            }
            RobustLoss::Cauchy { scale_rad: d } => 1.0 / (1.0 + r * r / (d * d)),
        }
    }
}
