//! Diagnostics of a solution and evaluation of a given geometry.
//!
//! * **Crossing-beam error** (cflib's definition, spec §5.4): for a sample and
//!   a pair of stations, each sensor's two rays `t_b + s·R_b·ray(h, v)` are
//!   intersected (closest points of two lines); the pair's error is the
//!   largest closest-point distance over the 4 sensors, the pair's position
//!   the mean of the 4 midpoints; the sample's error is the largest pair
//!   error, its position the mean of the pair positions. Metres, world frame.
//!   It is a geometric consistency measure, not an error against truth.
//!   For used samples only the observations the solution kept are used
//!   (cflib also uses rejected ones); verification samples use all.
//! * **Residual RMS**: RMS of the angle residuals (rad) of a sample or station.
//! * **Standard deviations** of each station's position (m, `√tr Σ_pos`) and
//!   rotation (rad, `√tr Σ_rot`) in the **aligned world frame**: the
//!   Schur-reduced normal matrix is inverted (crate::refine::covariance),
//!   propagated through the alignment and scale (Jacobian of
//!   crate::align by central differences: the x-axis and xy-plane samples'
//!   own uncertainty enters the stations' world uncertainty), and scaled by
//!   the residual variance σ̂² = Σr²/(m − n).
//! * [`evaluate`]: how well a given geometry explains samples, without
//!   solving for the stations: each sample's deck pose is solved with the
//!   stations held fixed (crate::refine::refine_cf_pose).

#![allow(clippy::neg_cmp_op_on_partial_ord)] // `!(x > t)` deliberately also rejects NaN

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use nalgebra::{DMatrix, Matrix6, Point3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::align::{AlignError, Alignment, ReferenceSamples};
use crate::checkpoint::{Cancelled, Checkpoint, UNITS_PER_STEP};
use crate::estimate::Stage;
use crate::model::ray_of_lh1;
use crate::ordered::CollectByInsert;
use crate::problem::{Problem, State};
use crate::refine::{covariance, initial_cf_pose, known_stations, refine_cf_pose, RefineError};
use crate::residual::RobustLoss;
use crate::so3;
use crate::types::{BsId, BsVectors, DeckGeometry, Pose, Sample, SampleRole, Session};

/// mean / max / population std of a set of values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    pub mean: f64,
    pub max: f64,
    pub std: f64,
    pub count: usize,
}

impl ErrorStats {
    /// Statistics of `values`; None if empty.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        Some(ErrorStats {
            mean,
            max: values.iter().copied().fold(f64::MIN, f64::max),
            std: var.sqrt(),
            count: values.len(),
        })
    }
}

/// Crossing-beam estimate of one sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CrossingBeam {
    /// ≈ deck centre, world frame, m.
    pub position: Point3<f64>,
    /// Largest ray-crossing distance, m.
    pub error_m: f64,
}

/// Closest points of two lines `o₁ + s·d₁`, `o₂ + u·d₂`: (midpoint, distance).
fn closest_points(
    o1: &Vector3<f64>,
    d1: &Vector3<f64>,
    o2: &Vector3<f64>,
    d2: &Vector3<f64>,
) -> Option<(Vector3<f64>, f64)> {
    let w = o1 - o2;
    let a = d1.dot(d1);
    let b = d1.dot(d2);
    let c = d2.dot(d2);
    let d = d1.dot(&w);
    let e = d2.dot(&w);
    let den = a * c - b * b;
    if !(den.abs() > 1e-12 * a * c) {
        return None;
    }
    let s = (b * e - c * d) / den;
    let u = (a * e - b * d) / den;
    let p1 = o1 + d1 * s;
    let p2 = o2 + d2 * u;
    Some(((p1 + p2) * 0.5, (p1 - p2).norm()))
}

/// Crossing-beam error of a sample's angles against known stations. None
/// if fewer than two of its stations are known (or rays are parallel).
pub fn crossing_beam(world_from_bs: &BTreeMap<BsId, Pose>, angles: &BTreeMap<BsId, BsVectors>) -> Option<CrossingBeam> {
    // each station's four world rays once (not once per pair)
    let known: Vec<(Vector3<f64>, [Vector3<f64>; 4])> = angles
        .iter()
        .filter_map(|(b, v)| {
            world_from_bs.get(b).map(|p| (p.translation.vector, v.0.map(|a| p.rotation * ray_of_lh1(&a).into_inner())))
        })
        .collect();
    let mut pos_sum = Vector3::zeros();
    let mut pairs = 0usize;
    let mut err = 0.0f64;
    for i in 0..known.len() {
        for j in (i + 1)..known.len() {
            let (o1, r1) = &known[i];
            let (o2, r2) = &known[j];
            let mut mid = Vector3::zeros();
            let mut e = 0.0f64;
            for k in 0..4 {
                let (m, dist) = closest_points(o1, &r1[k], o2, &r2[k])?;
                mid += m;
                e = e.max(dist);
            }
            pos_sum += mid / 4.0;
            err = err.max(e);
            pairs += 1;
        }
    }
    (pairs > 0).then(|| CrossingBeam { position: Point3::from(pos_sum / pairs as f64), error_m: err })
}

/// Thresholds for flagging weakly observed stations.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DiagnosticsOptions {
    /// A station seen by fewer samples is flagged.
    pub weak_min_samples: usize,
    /// A station whose position standard deviation exceeds this is flagged, m.
    pub weak_max_position_sigma_m: f64,
    /// A station whose residual RMS exceeds this multiple of the median
    /// station's RMS is flagged (model error, reflections, bad calibration).
    pub weak_residual_ratio: f64,
    /// Compute the covariance-based standard deviations (O(samples) + dense (6·N_bs)³).
    pub covariance: bool,
}

impl Default for DiagnosticsOptions {
    fn default() -> Self {
        DiagnosticsOptions {
            weak_min_samples: 10,
            weak_max_position_sigma_m: 0.01,
            weak_residual_ratio: 3.0,
            covariance: true,
        }
    }
}

/// Why a station is flagged as weakly observed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
#[non_exhaustive]
pub enum Weakness {
    /// Seen by `count` samples, fewer than `min`.
    FewSamples { count: usize, min: usize },
    /// Position standard deviation above the threshold.
    LargePositionSigma { sigma_m: f64, max_m: f64 },
    /// Residual RMS far above the median station's.
    LargeResidual { rms_rad: f64, median_rms_rad: f64 },
    /// The covariance could not be computed (unobservable parameters).
    Unobservable,
}

/// Per-station diagnostics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BsDiagnostics {
    /// Used samples that see the station.
    pub sample_count: usize,
    /// Per other station: used samples that see both.
    pub links: BTreeMap<BsId, usize>,
    /// RMS of the station's angle residuals, rad.
    pub residual_rms_rad: f64,
    /// √tr of the world-frame position covariance, m.
    pub position_sigma_m: Option<f64>,
    /// √tr of the world-frame rotation covariance, rad.
    pub rotation_sigma_rad: Option<f64>,
    /// The shape of the position uncertainty (None without a covariance).
    pub position_uncertainty: Option<PositionUncertainty>,
    /// Reasons the station is weakly observed (empty: fine).
    pub weak: Vec<Weakness>,
}

/// Principal axes of a station's world-frame position covariance: where
/// it is uncertain, for words ("along its line of sight") and pictures
/// (an ellipsoid).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PositionUncertainty {
    /// Standard deviation along each principal axis, m, largest first
    /// (their squares sum to `position_sigma_m²`).
    pub sigmas_m: [f64; 3],
    /// The principal axes, world-frame unit vectors, in the same order.
    pub axes: [[f64; 3]; 3],
    /// Angle between the largest axis and the station's mean line of sight
    /// to the samples that see it, rad, in [0, π/2]: near 0 the distance to
    /// the station is what is uncertain, near π/2 its sideways position.
    pub major_axis_to_line_of_sight_rad: Option<f64>,
}

impl PositionUncertainty {
    /// From a 3×3 position covariance (m²) and the line of sight (world).
    pub fn of(cov: &nalgebra::Matrix3<f64>, line_of_sight: Option<Vector3<f64>>) -> Option<Self> {
        let e = nalgebra::SymmetricEigen::new(*cov);
        let mut order = [0usize, 1, 2];
        crate::ordered::sort_by(&mut order, |&a, &b| e.eigenvalues[b].total_cmp(&e.eigenvalues[a]).then(a.cmp(&b)));
        let sigmas_m = order.map(|i| e.eigenvalues[i].max(0.0).sqrt());
        let axes = order.map(|i| {
            let v = e.eigenvectors.column(i);
            [v[0], v[1], v[2]]
        });
        if !sigmas_m.iter().chain(axes.iter().flatten()).all(|x| x.is_finite()) {
            return None;
        }
        let major = Vector3::from(axes[0]);
        let major_axis_to_line_of_sight_rad =
            line_of_sight.and_then(|l| l.try_normalize(1e-12)).map(|l| major.dot(&l).abs().min(1.0).acos());
        Some(PositionUncertainty { sigmas_m, axes, major_axis_to_line_of_sight_rad })
    }
}

/// Per-sample diagnostics (used, rejected or verification sample).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleDiagnostics {
    /// Index into `Session::samples`.
    pub session_index: usize,
    /// Its role.
    pub role: SampleRole,
    /// Crossing-beam error against the solution, m.
    pub crossing_beam_error_m: Option<f64>,
    /// RMS of its angle residuals, rad (for verification samples: with
    /// the deck pose solved against the fixed stations).
    pub residual_rms_rad: Option<f64>,
    /// Estimated speed of the deck centre, m/s, when the sample was solved
    /// with the motion model (crate::motion).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_m_s: Option<f64>,
    /// Δχ² of the motion test (static pose vs pose + twist on its packets),
    /// when it was tested (crate::estimate::MotionOptions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion_delta_chi2: Option<f64>,
    /// Whether the test found that the static pose cannot explain its packets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion_needed: Option<bool>,
}

/// Diagnostics of a solution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    /// Estimation samples used in the solution.
    pub samples: Vec<SampleDiagnostics>,
    /// Verification samples (evaluated, never used).
    pub verification: Vec<SampleDiagnostics>,
    /// Per station.
    pub base_stations: BTreeMap<BsId, BsDiagnostics>,
    /// Crossing-beam error statistics over the used samples, m.
    pub crossing_beam: Option<ErrorStats>,
    /// Crossing-beam error statistics over the verification samples, m.
    pub verification_crossing_beam: Option<ErrorStats>,
    /// Residual RMS of the verification samples, rad.
    pub verification_residual_rms_rad: Option<f64>,
    /// RMS of all angle residuals of the used samples, rad.
    pub residual_rms_rad: f64,
    /// Noise estimate σ̂ = √(Σ w·r²/(m − n)) of a weight-1 (space) sample, rad.
    pub sigma_rad: f64,
}

/// World-frame 6×6 covariance blocks (`[ω, ν]`, unscaled: multiply by σ²)
/// of every problem station, including the alignment's uncertainty.
pub fn world_bs_covariance(
    problem: &Problem,
    state: &State,
    loss: &RobustLoss,
    session: &Session,
    reference_distance_m: f64,
) -> Result<Vec<Matrix6<f64>>, CovarianceError> {
    let cov = covariance(problem, state, loss, &covariance_samples(problem, session))?;
    world_bs_covariance_from(&cov, problem, state, session, reference_distance_m)
}

/// The problem samples whose joint covariance with the stations
/// [`world_bs_covariance_from`] needs: the reference samples, which define
/// the alignment.
pub fn covariance_samples(problem: &Problem, session: &Session) -> Vec<usize> {
    let refs = ReferenceSamples::find(problem, session);
    refs.origin.iter().chain(&refs.x_axis).chain(&refs.xy_plane).copied().collect()
}

/// [`world_bs_covariance`] from a raw covariance computed with
/// [`covariance_samples`] selected (e.g. by `Refiner::covariance`).
pub fn world_bs_covariance_from(
    cov: &crate::refine::Covariance,
    problem: &Problem,
    state: &State,
    session: &Session,
    reference_distance_m: f64,
) -> Result<Vec<Matrix6<f64>>, CovarianceError> {
    let f = alignment_jacobian(cov, problem, state, session, reference_distance_m)?;
    Ok(world_bs_blocks(cov, &f))
}

/// The world-frame station blocks `F Σ Fᵀ` of a raw covariance, with `F`
/// from [`alignment_jacobian`] for the same block layout (many covariances
/// of one problem share it: crate::suggest).
pub fn world_bs_blocks(cov: &crate::refine::Covariance, f: &DMatrix<f64>) -> Vec<Matrix6<f64>> {
    let w = f * &cov.matrix * f.transpose();
    (0..f.nrows() / 6).map(|b| w.fixed_view::<6, 6>(6 * b, 6 * b).into_owned()).collect()
}

/// `F = ∂(world station poses)/∂(raw parameters of cov's blocks)`: the
/// stations' own poses and, through the alignment, the reference samples'
/// (central differences, step 1e-6).
pub fn alignment_jacobian(
    cov: &crate::refine::Covariance,
    problem: &Problem,
    state: &State,
    session: &Session,
    reference_distance_m: f64,
) -> Result<DMatrix<f64>, CovarianceError> {
    let refs = ReferenceSamples::find(problem, session);
    let n = cov.matrix.nrows();
    // parameter block → what it perturbs
    let mut params: Vec<(bool, usize)> = vec![(true, 0); n / 6];
    for (bi, b) in cov.bs_block.iter().enumerate() {
        if let Some(b) = b {
            params[*b] = (true, bi);
        }
    }
    for (j, b) in cov.cf_block.iter().enumerate() {
        if let Some(b) = b {
            params[*b] = (false, j);
        }
    }
    let nb = problem.bs_ids().len();
    let base = refs.align(state, reference_distance_m)?;
    let world = |st: &State, al: &Alignment| -> Vec<Pose> { st.world_from_bs.iter().map(|p| al.pose(p)).collect() };
    let base_world = world(state, &base);
    let mut f = DMatrix::zeros(6 * nb, n);
    let h = 1e-6;
    let mut st = state.clone();
    for (blk, &(is_bs, idx)) in params.iter().enumerate() {
        for c in 0..6 {
            let mut outs = [Vec::new(), Vec::new()];
            for (side, sign) in [1.0, -1.0].iter().enumerate() {
                let mut d = Vector6::zeros();
                d[c] = h * sign;
                if is_bs {
                    st.world_from_bs[idx] = so3::oplus(&state.world_from_bs[idx], &d);
                } else {
                    st.world_from_cf[idx] = so3::oplus(&state.world_from_cf[idx], &d);
                }
                let al = refs.align(&st, reference_distance_m)?;
                outs[side] = world(&st, &al);
                if is_bs {
                    st.world_from_bs[idx] = state.world_from_bs[idx];
                } else {
                    st.world_from_cf[idx] = state.world_from_cf[idx];
                }
            }
            for b in 0..nb {
                let dp = so3::ominus(&outs[0][b], &base_world[b]) - so3::ominus(&outs[1][b], &base_world[b]);
                for r in 0..6 {
                    f[(6 * b + r, 6 * blk + c)] = dp[r] / (2.0 * h);
                }
            }
        }
    }
    Ok(f)
}

/// Mean direction (world frame) from problem station `b` to the samples
/// that see it. The raw state's directions are turned into the world frame
/// by the alignment's rotation, read off the station's two poses.
fn line_of_sight(
    problem: &Problem,
    state: &State,
    world_from_bs: &BTreeMap<BsId, Pose>,
    b: usize,
) -> Option<Vector3<f64>> {
    let raw_bs = state.world_from_bs.get(b)?;
    let world_bs = world_from_bs.get(problem.bs_ids().get(b)?)?;
    let raw_to_world = world_bs.rotation * raw_bs.rotation.inverse();
    let mut sum = Vector3::zeros();
    for j in 0..problem.sample_count() {
        if problem.observations_of(j).any(|(bi, _)| bi == b) {
            let d = state.world_from_cf[j].translation.vector - raw_bs.translation.vector;
            sum += d.try_normalize(1e-12).unwrap_or_else(Vector3::zeros);
        }
    }
    sum.try_normalize(1e-12).map(|v| raw_to_world * v)
}

/// Why a covariance could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CovarianceError {
    #[error(transparent)]
    Refine(#[from] RefineError),
    #[error(transparent)]
    Align(#[from] AlignError),
}

/// √trace of the rotation and position blocks of a `[ω, ν]` covariance.
pub fn sigmas(c: &Matrix6<f64>) -> (f64, f64) {
    ((c[(0, 0)] + c[(1, 1)] + c[(2, 2)]).max(0.0).sqrt(), (c[(3, 3)] + c[(4, 4)] + c[(5, 5)]).max(0.0).sqrt())
}

/// Diagnostics of a refined raw `state` (see module docs).
/// `world_from_bs` is the aligned geometry; `loss` the loss of the final refinement.
#[allow(clippy::too_many_arguments)]
pub fn diagnose(
    problem: &Problem,
    state: &State,
    loss: &RobustLoss,
    session: &Session,
    world_from_bs: &BTreeMap<BsId, Pose>,
    reference_distance_m: f64,
    options: &DiagnosticsOptions,
) -> Diagnostics {
    let cov = options.covariance.then(|| covariance(problem, state, loss, &covariance_samples(problem, session)));
    diagnose_with_covariance(problem, state, session, world_from_bs, reference_distance_m, options, cov)
}

/// What the diagnostics of a refined raw state are computed from (see
/// [`diagnose`]): `world_from_bs` is the aligned geometry.
#[derive(Clone, Copy, Debug)]
pub struct DiagnosticsInput<'a> {
    pub problem: &'a Problem,
    pub state: &'a State,
    pub session: &'a Session,
    pub world_from_bs: &'a BTreeMap<BsId, Pose>,
    pub reference_distance_m: f64,
    pub options: &'a DiagnosticsOptions,
}

/// [`diagnose`] with the raw covariance already computed (with
/// [`covariance_samples`] selected; `None` when `options.covariance` is off).
#[allow(clippy::too_many_arguments)]
pub fn diagnose_with_covariance(
    problem: &Problem,
    state: &State,
    session: &Session,
    world_from_bs: &BTreeMap<BsId, Pose>,
    reference_distance_m: f64,
    options: &DiagnosticsOptions,
    raw_covariance: Option<Result<crate::refine::Covariance, RefineError>>,
) -> Diagnostics {
    let input = DiagnosticsInput { problem, state, session, world_from_bs, reference_distance_m, options };
    let mut steps = DiagnosticsSteps::new(&input, raw_covariance);
    loop {
        if let Some(d) = steps.step(&input) {
            return d;
        }
    }
}

/// [`diagnose_with_covariance`] with a hook called at every [`Checkpoint`]
/// (after each bounded piece of work, [`DiagnosticsSteps`]); `Break` stops
/// it with [`Cancelled`] and nothing of it is kept.
pub fn diagnose_with(
    input: &DiagnosticsInput<'_>,
    raw_covariance: Option<Result<crate::refine::Covariance, RefineError>>,
    hook: &mut dyn FnMut(&Checkpoint) -> ControlFlow<()>,
) -> Result<Diagnostics, Cancelled> {
    let mut steps = DiagnosticsSteps::new(input, raw_covariance);
    loop {
        if let Some(d) = steps.step(input) {
            return Ok(d);
        }
        if hook(&steps.checkpoint()).is_break() {
            return Err(Cancelled);
        }
    }
}

/// The diagnostics as a resumable computation. [`DiagnosticsSteps::new`]
/// does the passes over all observations at once (as long as one
/// refinement iteration's residuals) and the world-frame covariance; each
/// [`DiagnosticsSteps::step`] then does a bounded piece of the per-sample
/// and per-station work (links, lines of sight, crossing beams, verification
/// samples), the last one returns the [`Diagnostics`]. Every step takes the
/// same [`DiagnosticsInput`] as `new`.
#[derive(Debug)]
pub struct DiagnosticsSteps {
    bs_n: Vec<usize>,
    sample_ss: Vec<f64>,
    sample_n: Vec<usize>,
    total_raw_ss: f64,
    sigma: f64,
    /// World-frame 6×6 blocks per problem station (unscaled).
    cov: Option<Vec<Matrix6<f64>>>,
    /// Station residual RMS, and their median.
    rms: Vec<f64>,
    median_rms: f64,
    links: Vec<BTreeMap<BsId, usize>>,
    base_stations: BTreeMap<BsId, BsDiagnostics>,
    samples: Vec<SampleDiagnostics>,
    cb: Vec<f64>,
    verification: Vec<SampleDiagnostics>,
    vcb: Vec<f64>,
    vss: f64,
    vn: usize,
    /// Next item of the current part.
    part: DiagnosticsPart,
    next: usize,
    done: usize,
    total: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum DiagnosticsPart {
    /// Per problem sample: which stations it links.
    Links,
    /// Per problem station: its line of sight, σ and weaknesses.
    Stations,
    /// Per problem sample: its crossing-beam error.
    Samples,
    /// Per session sample: the verification samples, against the stations.
    Verification,
    Finished,
}

impl DiagnosticsSteps {
    /// The passes over all observations and the covariance (see the type's docs).
    pub fn new(
        input: &DiagnosticsInput<'_>,
        raw_covariance: Option<Result<crate::refine::Covariance, RefineError>>,
    ) -> Self {
        let DiagnosticsInput { problem, state, session, reference_distance_m, .. } = *input;
        let stats = problem.observation_stats(state);
        let nb = problem.bs_ids().len();
        let mut bs_ss = vec![0.0; nb];
        let mut bs_n = vec![0usize; nb];
        let mut sample_ss = vec![0.0; problem.sample_count()];
        let mut sample_n = vec![0usize; problem.sample_count()];
        let mut total_ss = 0.0;
        let mut total_raw_ss = 0.0;
        for s in &stats {
            let ss = s.rms_rad * s.rms_rad * 8.0;
            bs_ss[s.bs] += ss;
            bs_n[s.bs] += 8;
            sample_ss[s.sample] += ss;
            sample_n[s.sample] += 8;
            total_ss += s.sum_sq_whitened;
            total_raw_ss += ss;
        }
        let m = problem.residual_count();
        let dof = m.saturating_sub(problem.parameter_count()).max(1);
        let sigma = (total_ss / dof as f64).sqrt();
        let cov = raw_covariance
            .and_then(Result::ok)
            .and_then(|c| world_bs_covariance_from(&c, problem, state, session, reference_distance_m).ok());
        let rms: Vec<f64> = (0..nb).map(|b| (bs_ss[b] / bs_n[b].max(1) as f64).sqrt()).collect();
        let mut sorted = rms.clone();
        sorted.sort_unstable_by(f64::total_cmp);
        let median_rms = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
        let ns = problem.sample_count();
        // a station's line of sight visits every problem sample
        let total = ns + nb * ns.max(1) + ns + session.samples.len();
        DiagnosticsSteps {
            bs_n,
            sample_ss,
            sample_n,
            total_raw_ss,
            sigma,
            cov,
            rms,
            median_rms,
            links: vec![BTreeMap::new(); nb],
            base_stations: BTreeMap::new(),
            samples: Vec::with_capacity(ns),
            cb: Vec::new(),
            verification: Vec::new(),
            vcb: Vec::new(),
            vss: 0.0,
            vn: 0,
            part: DiagnosticsPart::Links,
            next: 0,
            done: 0,
            total,
        }
    }

    /// How far it is.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint { stage: Stage::Diagnostics, done: self.done.min(self.total), total: self.total }
    }

    /// One bounded piece of the work; the diagnostics once they are complete
    /// (then `None` again: nothing is left to do).
    pub fn step(&mut self, input: &DiagnosticsInput<'_>) -> Option<Diagnostics> {
        let problem = input.problem;
        let ns = problem.sample_count();
        match self.part {
            DiagnosticsPart::Links => {
                let end = (self.next + UNITS_PER_STEP).min(ns);
                for j in self.next..end {
                    let seen: Vec<usize> = problem.observations_of(j).map(|(b, _)| b).collect();
                    for &a in &seen {
                        for &b in &seen {
                            if a != b {
                                *self.links[a].entry(problem.bs_ids()[b]).or_default() += 1;
                            }
                        }
                    }
                }
                self.advance(end, ns, DiagnosticsPart::Stations, end - self.next);
            }
            DiagnosticsPart::Stations => {
                let nb = problem.bs_ids().len();
                let mut units = 0;
                let mut b = self.next;
                while b < nb && units < UNITS_PER_STEP {
                    self.station(input, b);
                    units += ns.max(1);
                    b += 1;
                }
                self.advance(b, nb, DiagnosticsPart::Samples, units);
            }
            DiagnosticsPart::Samples => {
                let end = (self.next + UNITS_PER_STEP).min(ns);
                for j in self.next..end {
                    self.sample(input, j);
                }
                self.advance(end, ns, DiagnosticsPart::Verification, end - self.next);
            }
            DiagnosticsPart::Verification => {
                let n = input.session.samples.len();
                let end = (self.next + UNITS_PER_STEP).min(n);
                for si in self.next..end {
                    self.verification_sample(input, si);
                }
                self.advance(end, n, DiagnosticsPart::Finished, end - self.next);
                if self.part == DiagnosticsPart::Finished {
                    return Some(self.finish(input));
                }
            }
            DiagnosticsPart::Finished => {}
        }
        None
    }

    /// `next` = `reached` of `len` items; on to `then` when all are done.
    fn advance(&mut self, reached: usize, len: usize, then: DiagnosticsPart, units: usize) {
        self.done += units;
        self.next = reached;
        if reached >= len {
            self.part = then;
            self.next = 0;
        }
    }

    fn station(&mut self, input: &DiagnosticsInput<'_>, b: usize) {
        let DiagnosticsInput { problem, state, world_from_bs, options, .. } = *input;
        let sigma = self.sigma;
        let sample_count = self.bs_n[b] / 8;
        let (rot_sigma, pos_sigma) = match &self.cov {
            Some(c) => {
                let (r, p) = sigmas(&c[b]);
                (Some(r * sigma), Some(p * sigma))
            }
            None => (None, None),
        };
        let mut weak = Vec::new();
        if sample_count < options.weak_min_samples {
            weak.push(Weakness::FewSamples { count: sample_count, min: options.weak_min_samples });
        }
        if let Some(p) = pos_sigma {
            if !(p <= options.weak_max_position_sigma_m) {
                weak.push(Weakness::LargePositionSigma { sigma_m: p, max_m: options.weak_max_position_sigma_m });
            }
        } else if options.covariance {
            weak.push(Weakness::Unobservable);
        }
        let nb = problem.bs_ids().len();
        if nb > 2 && self.rms[b] > options.weak_residual_ratio * self.median_rms {
            weak.push(Weakness::LargeResidual { rms_rad: self.rms[b], median_rms_rad: self.median_rms });
        }
        let position_uncertainty = self.cov.as_ref().and_then(|c| {
            let pos: nalgebra::Matrix3<f64> = c[b].fixed_view::<3, 3>(3, 3).into_owned() * (sigma * sigma);
            PositionUncertainty::of(&pos, line_of_sight(problem, state, world_from_bs, b))
        });
        self.base_stations.insert(
            problem.bs_ids()[b],
            BsDiagnostics {
                sample_count,
                links: std::mem::take(&mut self.links[b]),
                residual_rms_rad: self.rms[b],
                position_sigma_m: pos_sigma,
                rotation_sigma_rad: rot_sigma,
                position_uncertainty,
                weak,
            },
        );
    }

    fn sample(&mut self, input: &DiagnosticsInput<'_>, j: usize) {
        let DiagnosticsInput { problem, session, world_from_bs, .. } = *input;
        let si = problem.sample_session_indices()[j];
        let Some(smp) = session.samples.get(si) else { return };
        // only the observations the solution used (rejected outliers excluded)
        let used: BTreeMap<BsId, BsVectors> =
            problem.observations_of(j).map(|(b, a)| (problem.bs_ids()[b], BsVectors(*a))).collect_by_insert();
        let e = crossing_beam(world_from_bs, &used).map(|c| c.error_m);
        if let Some(e) = e {
            self.cb.push(e);
        }
        self.samples.push(SampleDiagnostics {
            session_index: si,
            role: smp.role,
            crossing_beam_error_m: e,
            residual_rms_rad: Some((self.sample_ss[j] / self.sample_n[j].max(1) as f64).sqrt()),
            speed_m_s: None,
            motion_delta_chi2: None,
            motion_needed: None,
        });
    }

    fn verification_sample(&mut self, input: &DiagnosticsInput<'_>, si: usize) {
        let smp = &input.session.samples[si];
        if smp.role != SampleRole::Verification {
            return;
        }
        let ev = evaluate_sample(input.world_from_bs, input.session, si, smp);
        if let Some(e) = ev.crossing_beam_error_m {
            self.vcb.push(e);
        }
        if let Some(r) = ev.residual_rms_rad {
            self.vss += r * r * ev.base_stations.len() as f64;
            self.vn += ev.base_stations.len();
        }
        self.verification.push(SampleDiagnostics {
            session_index: si,
            role: smp.role,
            crossing_beam_error_m: ev.crossing_beam_error_m,
            residual_rms_rad: ev.residual_rms_rad,
            speed_m_s: None,
            motion_delta_chi2: None,
            motion_needed: None,
        });
    }

    /// What has been computed so far, as [`Diagnostics`] (all of it once
    /// every step is done).
    fn finish(&mut self, input: &DiagnosticsInput<'_>) -> Diagnostics {
        let m = input.problem.residual_count();
        self.part = DiagnosticsPart::Finished;
        self.done = self.total;
        Diagnostics {
            samples: std::mem::take(&mut self.samples),
            verification: std::mem::take(&mut self.verification),
            base_stations: std::mem::take(&mut self.base_stations),
            crossing_beam: ErrorStats::of(&self.cb),
            verification_crossing_beam: ErrorStats::of(&self.vcb),
            verification_residual_rms_rad: (self.vn > 0).then(|| (self.vss / self.vn as f64).sqrt()),
            residual_rms_rad: (self.total_raw_ss / m.max(1) as f64).sqrt(),
            sigma_rad: self.sigma,
        }
    }
}

/// How one sample is explained by a given geometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleEvaluation {
    /// Index into `Session::samples`.
    pub session_index: usize,
    /// Its role.
    pub role: SampleRole,
    /// Its stations that are in the geometry.
    pub base_stations: Vec<BsId>,
    /// Its stations missing from the geometry (ignored).
    pub unknown_base_stations: Vec<BsId>,
    /// Deck pose solved with the stations fixed (needs ≥ 2 known stations).
    pub world_from_cf: Option<Pose>,
    /// RMS of its angle residuals at that pose, rad.
    pub residual_rms_rad: Option<f64>,
    /// Crossing-beam error, m.
    pub crossing_beam_error_m: Option<f64>,
}

/// Σ of the squared angle residuals (8: two sweeps of four sensors, rad²)
/// of one station's measurement `angles` with the deck at `world_from_cf`.
pub fn station_residual_ss(deck: &DeckGeometry, world_from_bs: &Pose, world_from_cf: &Pose, angles: &BsVectors) -> f64 {
    let pg = crate::residual::PairGeometry::new(world_from_bs, world_from_cf);
    (0..4).map(|k| pg.residual(&deck.sensors[k], &angles.0[k]).norm_squared()).sum()
}

/// How a geometry explains a session ([`evaluate`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Every sample of the session, in order.
    pub samples: Vec<SampleEvaluation>,
    /// Per station: (samples evaluated against it, residual RMS rad).
    pub base_stations: BTreeMap<BsId, BsEvaluation>,
    /// RMS of all residuals of evaluated samples, rad.
    pub residual_rms_rad: Option<f64>,
    /// Crossing-beam error statistics over evaluated samples, m.
    pub crossing_beam: Option<ErrorStats>,
}

/// Per-station part of an [`Evaluation`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BsEvaluation {
    /// Evaluated samples that see the station.
    pub sample_count: usize,
    /// RMS of the station's residuals over those samples, rad.
    pub residual_rms_rad: f64,
}

fn evaluate_sample(geometry: &BTreeMap<BsId, Pose>, session: &Session, si: usize, smp: &Sample) -> SampleEvaluation {
    let known = known_stations(geometry, &smp.angles);
    let base_stations: Vec<BsId> = smp.angles.keys().filter(|b| geometry.contains_key(b)).copied().collect();
    let unknown: Vec<BsId> = smp.angles.keys().filter(|b| !geometry.contains_key(b)).copied().collect();
    let fit = initial_cf_pose(&known, &session.deck)
        .map(|init| refine_cf_pose(&known, &session.deck, &init, &RobustLoss::Squared));
    SampleEvaluation {
        session_index: si,
        role: smp.role,
        base_stations,
        unknown_base_stations: unknown,
        world_from_cf: fit.map(|f| f.world_from_cf),
        residual_rms_rad: fit.map(|f| f.rms_rad),
        crossing_beam_error_m: crossing_beam(geometry, &smp.angles).map(|c| c.error_m),
    }
}

/// Evaluate how well `geometry` (`world_from_bs` per station) explains every
/// sample of `session`, without solving for the stations. Samples with fewer
/// than two known stations get `None` pose and residual.
pub fn evaluate(session: &Session, geometry: &BTreeMap<BsId, Pose>) -> Evaluation {
    let samples: Vec<SampleEvaluation> =
        session.samples.iter().enumerate().map(|(si, s)| evaluate_sample(geometry, session, si, s)).collect();
    let mut per: BTreeMap<BsId, (usize, f64)> = BTreeMap::new();
    let (mut ss, mut n) = (0.0, 0usize);
    for (e, smp) in samples.iter().zip(&session.samples) {
        let Some(cf) = e.world_from_cf else { continue };
        for (b, v) in &smp.angles {
            let Some(bs) = geometry.get(b) else { continue };
            let s = station_residual_ss(&session.deck, bs, &cf, v);
            let ent = per.entry(*b).or_default();
            ent.0 += 1;
            ent.1 += s;
            ss += s;
            n += 8;
        }
    }
    let cb: Vec<f64> = samples.iter().filter_map(|e| e.crossing_beam_error_m).collect();
    Evaluation {
        base_stations: per
            .into_iter()
            .map(|(b, (c, s))| {
                (b, BsEvaluation { sample_count: c, residual_rms_rad: (s / (8 * c).max(1) as f64).sqrt() })
            })
            .collect(),
        samples,
        residual_rms_rad: (n > 0).then(|| (ss / n as f64).sqrt()),
        crossing_beam: ErrorStats::of(&cb),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Rotation3};

    #[test]
    fn principal_axes_of_a_rotated_covariance() {
        // σ = 3, 2, 1 mm along a rotated frame's y, x, z
        let r = Rotation3::from_euler_angles(0.3, -0.2, 1.1);
        let d = Matrix3::from_diagonal(&Vector3::new(4e-6, 9e-6, 1e-6));
        let cov = r * d * r.transpose();
        let los = r * Vector3::new(1.0, 1.0, 0.0); // 45° from the largest axis (rotated y)
        let u = PositionUncertainty::of(&cov, Some(los)).expect("finite");
        for (got, want) in u.sigmas_m.iter().zip([3e-3, 2e-3, 1e-3]) {
            assert!((got - want).abs() < 1e-12, "{u:?}");
        }
        let major = Vector3::from(u.axes[0]);
        assert!((major.dot(&(r * Vector3::y())).abs() - 1.0).abs() < 1e-9, "{u:?}");
        let a = u.major_axis_to_line_of_sight_rad.unwrap();
        assert!((a - std::f64::consts::FRAC_PI_4).abs() < 1e-9, "{a}");
        // the sign of the axis does not matter
        let a2 = PositionUncertainty::of(&cov, Some(-los)).unwrap().major_axis_to_line_of_sight_rad.unwrap();
        assert!((a2 - a).abs() < 1e-12);
        assert_eq!(PositionUncertainty::of(&cov, None).unwrap().major_axis_to_line_of_sight_rad, None);
    }
}
