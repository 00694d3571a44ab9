//! The moving-sample model: the deck pose at each observation's own time.
//!
//! A sample grouped from a stream of a moving deck is made of packets of
//! different stations (and of one station more than once) measured at
//! different instants: an LH2 station reports a full rotation every ≈ 20 ms,
//! each at its own phase, so within a 10 ms window the deck moves 5 mm at
//! 0.5 m/s — 1.7 mrad at 3 m, forty times the sweep noise. The static model
//! puts all of them at one pose and the residuals absorb the motion.
//!
//! ## Model (pose + constant twist over the sample's window)
//! Each moving sample has a reference pose `ʷT_cf = (R_c, t_c)` at its
//! reference time `t̄` (the mean of its packet times) and a twist
//! `ξ = [ω, v]` (world frame: angular velocity rad/s, linear velocity of the
//! deck origin m/s), 12 unknowns. The pose of the packet at time `t`,
//! `τ = t − t̄`:
//! ```text
//! R(τ) = exp(τ ω̂) · R_c          t(τ) = t_c + τ v
//! ```
//! (a constant rotation rate about the world axes and a constant velocity
//! of the deck centre). The residual is the static one
//! (crate::residual) evaluated at `(R(τ), t(τ))`.
//!
//! ## Jacobians
//! With the sensor point `p = R(τ) s + t(τ)`, `s_τ = R(τ) s`, `E = exp(τ ω̂)`,
//! `J_l` the left Jacobian of SO(3) and `g = ∂r/∂p` (2×3, crate::residual),
//! in the tangent `[δω_c, δt_c, δω, δv]` (left rotation perturbation of
//! `R_c`, additive elsewhere):
//! ```text
//! ∂p/∂δω_c = −ŝ_τ E          (exp(τω̂) exp(δ̂) = exp((Eδ)^) exp(τω̂))
//! ∂p/∂δt_c = I
//! ∂p/∂δω   = −τ ŝ_τ J_l(τω)  (exp(τ(ω+δ)) ≈ exp((J_l τδ)^) exp(τω))
//! ∂p/∂δv   = τ I
//! ∂r/∂[…]  = g · ∂p/∂[…]     (2×12)
//! ```
//! and the station's block is the static one, `[g·d̂, −g]`, `d = p − t_b`.
//! `tests/motion_jacobians.rs` checks all of them by finite differences.
//!
//! ## Sweeps at their own time (LH2)
//! An LH2 packet holds two sweeps per sensor, the planes crossing ≈ a third
//! of a revolution (6.5 ms) apart (crate::model::lh2_sweep_offsets_s).
//! Such an observation is fitted in the sweep domain, each sweep at its own
//! time: the rotation at the sweep's mean time over the four sensors
//! `τ_k`, the translation at each sensor's own `τ_k + δτ_{s,k}`:
//! ```text
//! p_{s,k} = exp(τ_k ω̂) R_c s + t_c + (τ_k + δτ_{s,k}) v
//! r_{s,k} = a_meas − a_k(ᵇˢT_w · p_{s,k})       (crate::model::lh2_sweep_of_point)
//! ```
//! (the sensors' own times differ by ≤ 0.1 ms, over which the rotation
//! moves a 15 mm lever by < 0.01 µm at 5 rad/s, but the translation by
//! 0.1 mm at 1 m/s). The Jacobian rows are those above with `g` the sweep's
//! 1×3 point gradient and `∂p/∂δv = (τ_k + δτ_{s,k}) I`.
//!
//! ## Weak prior
//! A sample whose packets come from two instants only fixes its twist
//! through its two poses; one with a single instant not at all. A weak
//! zero-mean prior keeps the 12×12 block invertible in every case without
//! moving a well-observed estimate: residuals `(σ_ref/σ_ω)·ω` and
//! `(σ_ref/σ_v)·v` with `σ_ref` = [`PRIOR_REFERENCE_RAD`] (one angle's noise),
//! σ_ω = [`PRIOR_SIGMA_OMEGA`], σ_v = [`PRIOR_SIGMA_VELOCITY`] — a hand-held or
//! flying deck stays well inside them.

use nalgebra::{Matrix2x6, Matrix3, Point3, SMatrix, UnitQuaternion, Vector2, Vector3, Vector6};

use crate::residual::{MeasuredAngles, MeasuredSweep, PairGeometry, RobustLoss};
use crate::so3::{self, hat};
use crate::types::{BsVectors, DeckGeometry, Pose};

/// 2×12 Jacobian of one sensor residual in a moving sample's parameters.
pub type Matrix2x12 = SMatrix<f64, 2, 12>;
/// 12-vector `[δω_c, δt_c, δω, δv]` of a moving sample.
pub type Vector12 = SMatrix<f64, 12, 1>;
/// 12×12 block of a moving sample.
pub type Matrix12 = SMatrix<f64, 12, 12>;

/// Angle noise the prior's residuals are scaled to, rad.
pub const PRIOR_REFERENCE_RAD: f64 = 5e-5;
/// Prior standard deviation of the angular velocity, rad/s.
pub const PRIOR_SIGMA_OMEGA: f64 = 20.0;
/// Prior standard deviation of the linear velocity, m/s.
pub const PRIOR_SIGMA_VELOCITY: f64 = 20.0;

/// Twist `[ω, v]` of a moving sample, world frame (rad/s, m/s).
pub type Twist = Vector6<f64>;

/// `world_from_cf` at `τ` seconds from the reference time (module docs).
#[inline]
pub fn pose_at(world_from_cf: &Pose, twist: &Twist, tau: f64) -> Pose {
    if tau == 0.0 {
        return *world_from_cf;
    }
    let w = Vector3::new(twist[0], twist[1], twist[2]) * tau;
    let v = Vector3::new(twist[3], twist[4], twist[5]);
    // the quaternion of exp(τω̂) directly (one sine and cosine of θ/2)
    let rot = UnitQuaternion::from_scaled_axis(w) * world_from_cf.rotation;
    Pose::from_parts((world_from_cf.translation.vector + v * tau).into(), rot)
}

/// `exp(φ̂)` as a unit quaternion and as a matrix, and the left Jacobian
/// `J_l(φ)` ([`left_jacobian`]), from one sine and cosine of θ/2: with
/// `s, c = sin, cos(θ/2)`, `sin θ = 2sc` and `1 − cos θ = 2s²` (Taylor below
/// θ = 1e-4, as [`so3::exp`] and [`left_jacobian`]).
#[inline]
fn exp_and_left_jacobian(phi: &Vector3<f64>) -> (UnitQuaternion<f64>, Matrix3<f64>, Matrix3<f64>) {
    let t2 = phi.norm_squared();
    // q = (cos θ/2, sin(θ/2)/θ · φ); exp = I + a φ̂ + b φ̂²; J_l = I + b φ̂ + e φ̂²
    let (qw, qs, a, b, e) = if t2 < 1e-8 {
        (1.0 - t2 / 8.0, 0.5 - t2 / 48.0, 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        let (s, c) = (0.5 * t).sin_cos();
        let sin_t = 2.0 * s * c;
        (c, s / t, sin_t / t, 2.0 * s * s / t2, (t - sin_t) / (t2 * t))
    };
    let q = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(qw, qs * phi.x, qs * phi.y, qs * phi.z));
    let k = hat(phi);
    let k2 = k * k;
    (q, Matrix3::identity() + k * a + k2 * b, Matrix3::identity() + k * b + k2 * e)
}

/// Left Jacobian of SO(3): `exp(φ + δ) ≈ exp((J_l(φ) δ)^) exp(φ)`,
/// `J_l = I + (1 − cos θ)/θ² φ̂ + (θ − sin θ)/θ³ φ̂²` (Taylor below θ = 1e-4).
pub fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = phi.norm_squared();
    let (a, b) = if t2 < 1e-8 {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    let k = hat(phi);
    Matrix3::identity() + k * a + k * k * b
}

/// Residual and Jacobians of one sensor of a moving sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MovingSensorResidual {
    /// `[h, v]` measured minus predicted, rad.
    pub residual: Vector2<f64>,
    /// `∂r/∂[ω_b, ν_b]` of `world_from_bs` (2×6).
    pub d_r_d_bs: Matrix2x6<f64>,
    /// `∂r/∂[δω_c, δt_c, δω, δv]` (2×12).
    pub d_r_d_motion: Matrix2x12,
}

/// Precomputed motion of one observation: the pose at its time and the
/// rotation factors of the Jacobian.
#[derive(Clone, Copy, Debug)]
pub struct ObservationMotion {
    tau: f64,
    pose: Pose,
    e: Matrix3<f64>,
    jl: Matrix3<f64>,
}

impl ObservationMotion {
    /// The motion of a sample `(world_from_cf, twist)` at `τ`.
    #[inline]
    pub fn new(world_from_cf: &Pose, twist: &Twist, tau: f64) -> Self {
        let phi = Vector3::new(twist[0], twist[1], twist[2]) * tau;
        let (q, e, jl) = exp_and_left_jacobian(&phi);
        let v = Vector3::new(twist[3], twist[4], twist[5]);
        let pose = if tau == 0.0 {
            *world_from_cf
        } else {
            Pose::from_parts((world_from_cf.translation.vector + v * tau).into(), q * world_from_cf.rotation)
        };
        ObservationMotion { tau, pose, e, jl }
    }

    /// `world_from_cf` at the observation's time.
    #[inline]
    pub fn pose(&self) -> &Pose {
        &self.pose
    }

    /// Residual and Jacobians of sensor `s` seen by `world_from_bs`.
    #[inline]
    pub fn sensor(&self, world_from_bs: &Pose, s: &Point3<f64>, m: &MeasuredAngles) -> MovingSensorResidual {
        let pg = PairGeometry::new(world_from_bs, &self.pose);
        self.sensor_in(&pg, s, m)
    }

    /// [`ObservationMotion::sensor`] with the pair prepared (`pg` must be
    /// built from this observation's [`ObservationMotion::pose`]).
    #[inline]
    pub fn sensor_in(&self, pg: &PairGeometry, s: &Point3<f64>, m: &MeasuredAngles) -> MovingSensorResidual {
        let p = pg.residual_and_point_gradient_fast(s, m);
        let g = p.d_r_d_point;
        let gs = g * hat(&p.s_w); // g ŝ_τ
        let mut d_r_d_bs = Matrix2x6::zeros();
        d_r_d_bs.fixed_view_mut::<2, 3>(0, 0).copy_from(&(g * hat(&p.d)));
        d_r_d_bs.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-g));
        // r = meas − α(p): ∂r/∂x = −∂α/∂p ∂p/∂x = g ∂p/∂x with g = −∂α/∂p
        let mut d = Matrix2x12::zeros();
        d.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-(gs * self.e)));
        d.fixed_view_mut::<2, 3>(0, 3).copy_from(&g);
        d.fixed_view_mut::<2, 3>(0, 6).copy_from(&(-(gs * self.jl) * self.tau));
        d.fixed_view_mut::<2, 3>(0, 9).copy_from(&(g * self.tau));
        MovingSensorResidual { residual: p.residual, d_r_d_bs, d_r_d_motion: d }
    }
}

/// One LH2 sweep of one sensor of a moving sample, at the sweep's own time
/// (module docs, "Sweeps at their own time"): residual and gradients as
/// columns (`∂r/∂[ω_b, ν_b]` 6, `∂r/∂[δω_c, δt_c, δω, δv]` 12).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MovingSweepResidual {
    /// Measured minus predicted sweep angle, rad.
    pub residual: f64,
    /// `∂r/∂[ω_b, ν_b]` of `world_from_bs`.
    pub d_r_d_bs: Vector6<f64>,
    /// `∂r/∂[δω_c, δt_c, δω, δv]`.
    pub d_r_d_motion: Vector12,
}

impl ObservationMotion {
    /// Time of this motion from the sample's reference time, s.
    #[inline]
    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// Sweep `k` of sensor `s` crossing `dtau` seconds after this motion's
    /// time, with `velocity` the sample's `v` (`pg` built from
    /// [`ObservationMotion::pose`]): the sensor at
    /// `p = R(τ)·s + t(τ) + δτ·v` (module docs).
    #[inline]
    pub fn sweep_in(
        &self,
        pg: &PairGeometry,
        velocity: &Vector3<f64>,
        s: &Point3<f64>,
        k: usize,
        dtau: f64,
        measured: impl Into<MeasuredSweep>,
    ) -> MovingSweepResidual {
        let p = pg.sweep_residual_and_gradient(s, &(velocity * dtau), k, measured);
        let g = p.g;
        // rows gᵀX written as columns Xᵀg: (gᵀâ)ᵀ = −âg = g × a
        let a = g.cross(&p.s_w); // (gᵀŝ)ᵀ
        let mut d_r_d_bs = Vector6::zeros();
        d_r_d_bs.fixed_rows_mut::<3>(0).copy_from(&g.cross(&p.d));
        d_r_d_bs.fixed_rows_mut::<3>(3).copy_from(&(-g));
        let mut d = Vector12::zeros();
        d.fixed_rows_mut::<3>(0).copy_from(&(-(self.e.transpose() * a)));
        d.fixed_rows_mut::<3>(3).copy_from(&g);
        d.fixed_rows_mut::<3>(6).copy_from(&(-(self.jl.transpose() * a) * self.tau));
        d.fixed_rows_mut::<3>(9).copy_from(&(g * (self.tau + dtau)));
        MovingSweepResidual { residual: p.residual, d_r_d_bs, d_r_d_motion: d }
    }
}

/// The prior's six residual scales `[ω; v]` (module docs).
#[inline]
pub fn prior_scales() -> [f64; 6] {
    let a = PRIOR_REFERENCE_RAD / PRIOR_SIGMA_OMEGA;
    let b = PRIOR_REFERENCE_RAD / PRIOR_SIGMA_VELOCITY;
    [a, a, a, b, b, b]
}

/// Apply a 12-vector step `[δω_c, δt_c, δω, δv]` to `(pose, twist)`.
#[inline]
pub fn oplus(pose: &Pose, twist: &Twist, d: &Vector12) -> (Pose, Twist) {
    let dp = Vector6::new(d[0], d[1], d[2], d[3], d[4], d[5]);
    let dt = Vector6::new(d[6], d[7], d[8], d[9], d[10], d[11]);
    (so3::oplus(pose, &dp), twist + dt)
}

/// One station's packet of a moving sample, for [`refine_moving_cf`].
#[derive(Clone, Copy, Debug)]
pub struct TimedStation {
    /// The station's `world_from_bs` (held fixed).
    pub world_from_bs: Pose,
    /// Packet time relative to the sample's reference time, s.
    pub tau: f64,
    /// Measured angles.
    pub angles: BsVectors,
}

/// Result of [`refine_moving_cf`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MovingCfFit {
    /// Reference pose.
    pub world_from_cf: Pose,
    /// Twist `[ω, v]`.
    pub twist: Twist,
    /// Σρ of the angle residuals (prior excluded).
    pub cost: f64,
    /// RMS of the angle residuals, rad.
    pub rms_rad: f64,
}

fn moving_cost(
    obs: &[TimedStation],
    trig: &[[MeasuredAngles; 4]],
    deck: &DeckGeometry,
    pose: &Pose,
    twist: &Twist,
    loss: &RobustLoss,
) -> (f64, f64) {
    let mut c = 0.0;
    let mut ss = 0.0;
    for (o, m) in obs.iter().zip(trig) {
        let pg = PairGeometry::new(&o.world_from_bs, &pose_at(pose, twist, o.tau));
        for k in 0..4 {
            let r = pg.residual_fast(&deck.sensors[k], &m[k]);
            c += loss.rho(r.x) + loss.rho(r.y);
            ss += r.norm_squared();
        }
    }
    (c, ss)
}

fn prior_cost(twist: &Twist) -> f64 {
    let sc = prior_scales();
    (0..6).map(|i| 0.5 * (sc[i] * twist[i]).powi(2)).sum()
}

/// [`refine_moving_cf`] stops when a step lowers the cost by less than this
/// fraction. Its fits serve the motion test (a Δχ² per sample, compared
/// with a threshold of several units: a relative error of 1e-6 in a cost
/// of a few dozen residuals moves it by ~1e-5) and the start of the joint
/// refinement, which moves every sample again. On the lighthouse16 hall
/// (1721 samples) 1e-12 took 9900 local iterations and 1e-6 takes 6200,
/// with the same joint iterations and the stations within 1 nm.
const LOCAL_FIT_TOLERANCE: f64 = 1e-6;

/// Solve one moving sample's pose and twist with the stations fixed
/// (damped Gauss–Newton on the 12×12 system, from `initial` at rest).
pub fn refine_moving_cf(obs: &[TimedStation], deck: &DeckGeometry, initial: &Pose, loss: &RobustLoss) -> MovingCfFit {
    let mut pose = *initial;
    let mut twist = Twist::zeros();
    // the measured angles' cosines and sines once, not at every evaluation
    let trig: Vec<[MeasuredAngles; 4]> = obs.iter().map(|o| o.angles.0.map(|a| MeasuredAngles::from(&a))).collect();
    let total = |p: &Pose, t: &Twist| moving_cost(obs, &trig, deck, p, t, loss).0 + prior_cost(t);
    let mut cost = total(&pose, &twist);
    let mut lambda = 1e-6;
    let sc = prior_scales();
    for _ in 0..50 {
        let mut h = Matrix12::zeros();
        let mut g = Vector12::zeros();
        for (o, m) in obs.iter().zip(&trig) {
            let om = ObservationMotion::new(&pose, &twist, o.tau);
            let pg = PairGeometry::new(&o.world_from_bs, om.pose());
            for k in 0..4 {
                let sr = om.sensor_in(&pg, &deck.sensors[k], &m[k]);
                for row in 0..2 {
                    let r = sr.residual[row];
                    let w = loss.weight(r);
                    let j = sr.d_r_d_motion.row(row).transpose();
                    add_outer_lower(&mut h, w, &j);
                    g -= j * (w * r);
                }
            }
        }
        fill_upper(&mut h);
        for i in 0..6 {
            h[(6 + i, 6 + i)] += sc[i] * sc[i];
            g[6 + i] -= sc[i] * sc[i] * twist[i];
        }
        let mut accepted = false;
        let mut done = false;
        for _ in 0..8 {
            let mut hd = h;
            for d in 0..12 {
                hd[(d, d)] += lambda * h[(d, d)].max(1e-9);
            }
            let Some(ch) = hd.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = ch.solve(&g);
            let (p2, t2) = oplus(&pose, &twist, &delta);
            let c = total(&p2, &t2);
            if c.is_finite() && c <= cost {
                done = cost - c <= LOCAL_FIT_TOLERANCE * cost || delta.amax() < 1e-10;
                pose = p2;
                twist = t2;
                cost = c;
                lambda = (lambda * 0.3).max(1e-12);
                accepted = true;
                break;
            }
            lambda *= 10.0;
        }
        if !accepted || done {
            break;
        }
    }
    let (c, ss) = moving_cost(obs, &trig, deck, &pose, &twist, loss);
    let n = (8 * obs.len()).max(1) as f64;
    MovingCfFit { world_from_cf: pose, twist, cost: c, rms_rad: (ss / n).sqrt() }
}

/// `m += a·x xᵀ` on the lower triangle of a symmetric `m` (the normal
/// equations' rank-one updates; [`fill_upper`] completes the matrix).
#[inline(always)]
pub(crate) fn add_outer_lower<const N: usize>(m: &mut SMatrix<f64, N, N>, a: f64, x: &SMatrix<f64, N, 1>) {
    for c in 0..N {
        let ax = a * x[c];
        for r in c..N {
            m[(r, c)] += ax * x[r];
        }
    }
}

/// Copy the lower triangle of `m` onto its upper one.
#[inline]
pub(crate) fn fill_upper<const N: usize>(m: &mut SMatrix<f64, N, N>) {
    for c in 1..N {
        for r in 0..c {
            m[(r, c)] = m[(c, r)];
        }
    }
}
