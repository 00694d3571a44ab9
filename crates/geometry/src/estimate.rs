//! The geometry-estimation pipeline: validate → initial estimate → robust
//! refinement → outlier rejection → final refinement → align → scale →
//! diagnostics.
//!
//! ## API
//! * One call: [`estimate`]`(&session, &options, &mut progress) -> Result<Solution, EstimateError>`;
//!   `progress` gets a [`Progress`] after every step and may return
//!   `ControlFlow::Break(())` to cancel: during the refinement it stops and
//!   the best state so far is still aligned and reported with
//!   `Termination::Cancelled`; during the initial estimate or the
//!   diagnostics the result is [`EstimateError::Cancelled`].
//! * Stepwise (for the web worker, which interleaves cancel messages):
//!   ```text
//!   let mut est = Estimator::new(session, options)?;     // validates, typed errors
//!   while !est.is_done() {
//!       let progress = est.step()?;                      // stage + iteration + cost
//!       post(progress);
//!       if cancel_requested() { est.cancel(); }
//!   }
//!   let solution = est.into_solution()?;
//!   ```
//!   One `step()` is one LM iteration while refining, a bounded piece of
//!   the initial estimate or of the diagnostics (crate::checkpoint: a chunk
//!   of samples, a few station pairs; `Progress::checkpoint` says how far)
//!   and the alignment in one. Cancel lands within one step: while refining
//!   it keeps the best state so far, elsewhere it ends the pipeline without
//!   a solution ([`Estimator::cancel`]).
//! * Warm start when samples were appended: [`Estimator::warm_start`] reuses
//!   a previous [`Solution`]'s station and deck poses and initialises the new
//!   samples' poses from the stations (ray triangulation + rigid fit); it
//!   falls back to the full initial estimate when a sample sees a station the
//!   previous solution does not have.
//! * [`Estimator::with_initial`] starts from a caller-provided
//!   [`InitialGuess`] (raw frame).
//! * `EstimateOptions::fixed_base_stations` holds chosen stations at their
//!   initial poses (partial refine).
//!
//! ## Robust scheme
//! Round 0 uses the chosen robust loss (Huber by default) with its kink at
//! `k·σ̂`, σ̂ = 1.4826·median|r| at the initial estimate; each further round
//! re-estimates σ̂ and continues while σ̂ shrinks by more than 30 % (at most
//! `max_rounds`). Then every (sample, station) observation with a residual
//! above `reject_sigmas·σ̂` (σ̂ corrected for the fitted degrees of
//! freedom) is removed (a sample left with fewer than `min_base_stations`
//! stations is rejected; the origin, x-axis and xy-plane samples define the
//! frame and the scale, so they lose their worst stations only above
//! `reference_reject_factor` (3) times the threshold and only while
//! `min_base_stations` remain: a persistent reflection in a static
//! recording, which the import's packet filter cannot see, is removed, the
//! sample itself never). Observations whose IPPE pose disagreed with their
//! sample in the initial estimate take part in round 0 (the loss bounds
//! their influence; the rejection decides by their residual). Samples and
//! other observations that the initial estimate rejected are re-admitted if the refined stations explain them (deck pose solved with
//! the stations fixed, every residual below the same threshold) — on the
//! real 16-station recording this brings 315 of the 319 samples the initial
//! estimate dropped back, and the similarity between our result and the
//! geometry committed with the recording shrinks from 4.2° / 2.7 % to
//! 0.3° / 0.8 % (direct position differences: median 8 cm, max 20 cm).
//! A last round with plain least squares gives the maximum-likelihood
//! estimate on the inliers; optionally the reference-sample weight is then
//! re-estimated from the residuals (variance components) and the last round
//! repeated.
//!
//! ## Frames
//! The raw solver frame is the deck frame of the origin sample (its pose is
//! the gauge, held at the identity). [`Solution::alignment`] maps raw to
//! world (crate::align); all poses in the [`Solution`] are world-frame.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::ControlFlow;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::align::{align_state, AlignError, Alignment};
use crate::checkpoint::Checkpoint;
use crate::diagnostics::{
    alignment_jacobian, covariance_samples, world_bs_blocks, Diagnostics, DiagnosticsInput, DiagnosticsOptions,
    DiagnosticsSteps,
};
use crate::initial::{InitialError, InitialOptions, InitialSteps};
use crate::motion::Twist;
use crate::ordered::CollectByInsert;
use crate::problem::{robust_sigma, Problem, ProblemError, ProblemSample, State};
use crate::refine::{
    initial_cf_pose, refine_cf_pose, ConvergenceCriterion, RefineError, RefineOptions, RefineReport, Refiner, StepInfo,
    Termination,
};
use crate::residual::RobustLoss;
use crate::types::{BsId, Pose, SampleRole, Session};

/// Bad input to the pipeline (non-convergence is not an error).
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum EstimateError {
    /// The session has no samples.
    #[error("the session has no samples")]
    NoSamples,
    /// No origin sample.
    #[error("no origin sample")]
    MissingOrigin,
    /// More than one origin sample.
    #[error("{count} origin samples, expected exactly one")]
    MultipleOrigins { count: usize },
    /// No x-axis sample.
    #[error("no x-axis sample")]
    MissingXAxis,
    /// No xy-plane sample.
    #[error("no xy-plane sample")]
    MissingXyPlane,
    /// A mandatory sample sees too few stations.
    #[error("{role:?} sample {session_index} sees {have} base station(s), needs {need}")]
    TooFewBaseStations { session_index: usize, role: SampleRole, have: usize, need: usize },
    /// A mandatory sample has a NaN / infinite angle.
    #[error("{role:?} sample {session_index}: non-finite angle from {}", crate::describe::station_label(*.bs))]
    NonFiniteAngle { session_index: usize, role: SampleRole, bs: BsId },
    /// An option is out of range.
    #[error("invalid option {name}: {value}")]
    InvalidOption { name: &'static str, value: f64 },
    /// The initial estimate failed.
    #[error("initial estimate failed: {0}")]
    Initial(#[from] InitialError),
    /// The initial guess has no pose for a mandatory sample.
    #[error("no initial pose for {role:?} sample {session_index}")]
    MandatoryWithoutInitialPose { session_index: usize, role: SampleRole },
    /// The problem could not be assembled.
    #[error(transparent)]
    Problem(#[from] ProblemError),
    /// The refinement could not start.
    #[error(transparent)]
    Refine(#[from] RefineError),
    /// Alignment is degenerate.
    #[error(transparent)]
    Align(#[from] AlignError),
    /// `into_solution` called before the pipeline finished.
    #[error("the estimation has not finished")]
    NotFinished,
    /// Cancelled before the refinement or during the diagnostics
    /// ([`Estimator::cancel`]): there is no solution.
    #[error("the estimation was cancelled")]
    Cancelled,
}

/// The kind of robust loss (its scale is tied to the noise estimate).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum LossKind {
    Squared,
    Huber,
    Cauchy,
}

/// Robust refinement and outlier rejection (see module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RobustOptions {
    /// Loss of the robust rounds.
    pub loss: LossKind,
    /// Loss kink = `scale_sigmas · σ̂`.
    pub scale_sigmas: f64,
    /// Maximum robust rounds before the rejection: round r + 1 re-estimates
    /// σ̂ and runs again if σ̂ shrank by more than 30 %. Default 1 (no
    /// re-estimation: the rejection at `reject_sigmas·σ̂` and the final
    /// least-squares round already remove what a lenient first round let in;
    /// on the real 16-station recording, further rounds at narrower kinks
    /// (tried with up to 4 rounds) reject 65 more samples and move the
    /// stations 10 cm median from the committed geometry instead of 3 cm:
    /// its residuals are mostly deck motion within a sample, not noise).
    pub max_rounds: usize,
    /// Remove observations with a residual above `reject_sigmas · σ̂` (None: keep all).
    pub reject_sigmas: Option<f64>,
    /// Reference samples (origin, x-axis, xy-plane) lose an observation only
    /// above `reference_reject_factor` times that threshold (whitened by
    /// their weight). They define the frame: on a 19 m hall one station less
    /// in the x-axis sample turns its yaw by centimetres at the far wall, so
    /// only a clear reflection is worth it, not a marginal residual of an
    /// imperfect model. Default 3.
    pub reference_reject_factor: f64,
    /// Finish with plain least squares (maximum likelihood on the inliers).
    pub final_squared: bool,
    /// After the robust rounds, re-admit samples and observations that the
    /// initial estimate rejected if the refined stations explain them (every
    /// residual below the rejection threshold; needs `reject_sigmas`).
    pub readmit: bool,
    /// Relative-cost tolerance of the intermediate robust rounds (the final
    /// round uses `EstimateOptions::refine`'s tolerances).
    pub round_function_tolerance: f64,
}

impl Default for RobustOptions {
    fn default() -> Self {
        RobustOptions {
            loss: LossKind::Huber,
            scale_sigmas: 2.0,
            max_rounds: 1,
            reject_sigmas: Some(6.0),
            reference_reject_factor: 3.0,
            final_squared: true,
            readmit: true,
            round_function_tolerance: 1e-6,
        }
    }
}

/// Options of the whole pipeline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EstimateOptions {
    /// Distance of the x-axis sample from the origin sample, m (cflib: 1.0).
    pub reference_distance_m: f64,
    /// Minimum stations per estimation sample (cflib: 2).
    pub min_base_stations: usize,
    /// Weight of the reference samples (origin, x-axis, xy-plane) relative
    /// to space samples: the ratio of their angle variances, i.e. the number
    /// of packets averaged into each reference sample when space samples are
    /// single packets (cflib's averaging reader: up to 50). 1 = no assumption.
    pub reference_sample_weight: f64,
    /// Estimate the reference weight from the data instead (variance
    /// components): after the final round, σ̂² of the reference and of the
    /// space samples are computed from their residuals, each corrected for
    /// the samples' 6 pose parameters, and the weight is set to
    /// σ̂²_space/σ̂²_ref (clamped to [0.01, 1e6]); repeated until it changes by
    /// less than 10 % (at most 4 times). `reference_sample_weight` is the start.
    pub reference_sample_weight_auto: bool,
    /// LM options of each refinement round (`loss` is set by the pipeline).
    pub refine: RefineOptions,
    /// A round also ends when no station pose of the aligned geometry
    /// moved by more than this in the last step (m, and rad at a 1 m lever)
    /// while the cost fell by less than 1e-5 relative
    /// (refine::ConvergenceCriterion::AlignedGeometryTolerance); 0 = off.
    /// Default 1e-5 (10 µm): a hundredth of the smallest station σ of any
    /// real or simulated scene here, and what stops the slow drift of the
    /// raw frame's scale that high noise leaves (σ ≳ 5e-4 rad: 100+
    /// iterations without it) and the creep of the moving samples' weakly
    /// observed twists: on the `lighthouse16` hall with the sweeps timed,
    /// 1e-7 takes 21 iterations (it ends on the function tolerance), 1e-5
    /// takes 18 and leaves the stations within 0.9 µm of the former's (before
    /// the refinement settled and froze failing moving samples,
    /// crate::refine: 58 and 37 iterations, 2.7 µm).
    pub aligned_step_tolerance: f64,
    /// Robust scheme.
    pub robust: RobustOptions,
    /// Stations held at their initial poses (partial refine).
    pub fixed_base_stations: Vec<BsId>,
    /// Diagnostics thresholds.
    pub diagnostics: DiagnosticsOptions,
    /// Options of the initial estimate (crate::initial).
    pub initial: InitialOptions,
    /// Which deck model the samples with per-packet times get (crate::motion).
    pub motion: MotionOptions,
}

/// Which model a recording's timed samples get.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotionChoice {
    /// Decided from the data (see [`MotionOptions`]).
    #[default]
    Auto,
    /// Every sample is one static pose (cflib's model).
    Static,
    /// Every space sample with per-packet times gets pose + twist (where
    /// [`MotionOptions::min_packets_per_station`] allows).
    Moving,
}

/// Choice of the deck model.
///
/// With [`MotionChoice::Auto`] the first refinement round uses the static
/// model; then every space sample with per-packet times is refitted against
/// the fixed stations twice, as one static pose and as pose + twist, on the
/// same packets. With σ̂² the pooled variance of the moving fits, a sample
/// needs the motion model when `Δχ² = 2(cost_static − cost_moving)/σ̂²`
/// exceeds `sample_chi2` (default 22.46: the 99.9 % point of χ² with the
/// twist's 6 degrees of freedom, so a deck at rest is flagged once in a
/// thousand samples). The recording gets the motion model when more than
/// `min_fraction` of its timed samples need it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionOptions {
    /// The choice (default: from the data).
    pub model: MotionChoice,
    /// Per-sample test threshold on Δχ².
    pub sample_chi2: f64,
    /// Fraction of timed samples that must need motion. Default 0.1.
    pub min_fraction: f64,
    /// Weight the moving samples by a speed-dependent noise model estimated
    /// from their residuals (default false: on the hall it only brings the
    /// reference samples from 1.1e-3 to 7.8e-4 rad, see below): after the motion model has
    /// converged, each moving sample's residual variance `s_j²` (corrected for
    /// its 12 parameters) is regressed on its squared speed,
    /// `s² ≈ σ₀² + c²v²`; when the speed term is significant (c²·median v²
    /// above a quarter of σ₀²), sample j gets weight `σ₀²/(σ₀² + c²v_j²)`.
    ///
    /// Why: a packet is not one instant. The two LH2 light planes cross a
    /// sensor at different rotor angles, so a packet's two sweeps (and its
    /// four sensors) are measured milliseconds apart, and a fast deck moves
    /// between them by more than the noise; pose + twist per packet cannot
    /// follow that. On the `lighthouse16` hall the moving residual RMS grows
    /// from 1.3e-4 (< 0.5 m/s) to 2.1e-4 rad (0.75–1 m/s), and a fit of the
    /// samples below 0.3 m/s explains the static reference samples at 3e-5
    /// rad where the fit of all samples leaves them at 1.1e-3. The weighting
    /// finds σ₀ = 1.3e-4 rad, c = 2.0e-4 rad/(m/s) there, but the fast
    /// samples' error is a bias shared along the walk more than noise, so
    /// down-weighting helps little; modelling each sweep at its own instant
    /// is the fix the data points to.
    pub speed_weighting: bool,
    /// A timed sample gets the twist only when every station in it reports
    /// at least this often ([`twist_supported`], which says why the default
    /// is 1: every timed sample); the others keep one static pose.
    pub min_packets_per_station: usize,
}

impl Default for MotionOptions {
    fn default() -> Self {
        MotionOptions {
            model: MotionChoice::Auto,
            sample_chi2: 22.46,
            min_fraction: 0.1,
            speed_weighting: false,
            min_packets_per_station: 1,
        }
    }
}

/// What the pipeline decided about motion, and on what evidence.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionReport {
    /// The model the timed space samples got: true = pose + twist.
    pub moving: bool,
    /// Whether the choice came from the data (else from the options).
    pub from_data: bool,
    /// Space samples with per-packet times (the candidates).
    pub timed_samples: usize,
    /// Of those, the ones whose packets the static pose could not explain
    /// (Δχ² above the threshold); 0 when not tested.
    pub samples_needing_motion: usize,
    /// Median Δχ² of the tested samples.
    pub median_delta_chi2: Option<f64>,
    /// Samples solved with the motion model.
    pub moving_samples: usize,
    /// Median packet-time span of the moving samples, s.
    pub median_window_s: Option<f64>,
    /// The speed-dependent noise found in the moving samples' residuals,
    /// `σ²(v) = σ₀² + (c·v)²`: `[σ₀ rad, c rad/(m/s)]`, when it was
    /// significant and the moving samples were weighted by `σ₀²/σ²(v)`
    /// (see [`MotionOptions::speed_weighting`]).
    pub speed_noise: Option<[f64; 2]>,
}

impl Default for EstimateOptions {
    fn default() -> Self {
        EstimateOptions {
            reference_distance_m: 1.0,
            min_base_stations: 2,
            reference_sample_weight: 1.0,
            reference_sample_weight_auto: false,
            refine: RefineOptions::default(),
            aligned_step_tolerance: 1e-5,
            robust: RobustOptions::default(),
            fixed_base_stations: Vec::new(),
            diagnostics: DiagnosticsOptions::default(),
            initial: InitialOptions::default(),
            motion: MotionOptions::default(),
        }
    }
}

/// Initial poses in the raw frame (deck frame of the origin sample).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InitialGuess {
    /// `raw_from_bs` per station.
    pub world_from_bs: BTreeMap<BsId, Pose>,
    /// `raw_from_cf` per session sample (None: no initial pose, the sample is rejected).
    pub world_from_cf: Vec<Option<Pose>>,
    /// Samples the initial estimate rejected.
    pub rejected: Vec<RejectedSample>,
    /// Single (sample, station) observations the initial estimate rejected.
    pub rejected_observations: Vec<RejectedObservation>,
}

impl From<crate::initial::InitialEstimate> for InitialGuess {
    fn from(e: crate::initial::InitialEstimate) -> Self {
        let mut rejected = Vec::new();
        let mut rejected_observations = Vec::new();
        for r in e.rejected {
            if matches!(r.reason, crate::initial::RejectReason::Verification) {
                continue;
            }
            match r.bs {
                None => rejected.push(RejectedSample {
                    session_index: r.sample,
                    reason: RejectReason::Initial { reason: r.reason },
                }),
                Some(bs) => rejected_observations.push(RejectedObservation {
                    session_index: r.sample,
                    bs,
                    reason: ObservationRejectReason::Initial { reason: r.reason },
                }),
            }
        }
        InitialGuess { world_from_bs: e.world_from_bs, world_from_cf: e.world_from_cf, rejected, rejected_observations }
    }
}

/// Why a sample is not in the solution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
#[non_exhaustive]
pub enum RejectReason {
    /// Sees fewer stations than required.
    TooFewBaseStations { have: usize, need: usize },
    /// Has a NaN / infinite angle.
    NonFiniteAngle { bs: BsId },
    /// The initial estimate rejected it.
    Initial { reason: crate::initial::RejectReason },
    /// The initial estimate gave it no pose.
    NoInitialPose,
    /// Too few stations left after removing outlier observations.
    Outlier { remaining_base_stations: usize },
}

/// A sample that is not in the solution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RejectedSample {
    /// Index into `Session::samples`.
    pub session_index: usize,
    /// Why.
    pub reason: RejectReason,
}

/// A (sample, station) observation that is not used.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RejectedObservation {
    /// Index into `Session::samples`.
    pub session_index: usize,
    /// The station.
    pub bs: BsId,
    /// Why.
    pub reason: ObservationRejectReason,
}

/// Why a (sample, station) observation is not used.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
#[non_exhaustive]
pub enum ObservationRejectReason {
    /// A residual above the threshold after the robust refinement.
    Residual {
        /// Its largest |residual|, rad.
        max_abs_residual_rad: f64,
        /// The threshold it exceeded, rad.
        threshold_rad: f64,
    },
    /// The initial estimate rejected it.
    Initial { reason: crate::initial::RejectReason },
}

/// Pipeline stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Stage {
    InitialEstimate,
    Refining,
    Aligning,
    Diagnostics,
    Done,
}

/// Progress after one [`Estimator::step`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// The stage that the step ran.
    pub stage: Stage,
    /// Total LM iterations so far.
    pub iteration: usize,
    /// Robust round (0-based; the final least-squares round counts too).
    pub round: usize,
    /// Current cost of the refinement (None before it starts).
    pub cost: Option<f64>,
    /// Current noise estimate σ̂, rad (None before the refinement).
    pub sigma_rad: Option<f64>,
    /// How far the initial estimate or the diagnostics are, while they run
    /// (they are stepped in bounded pieces, crate::checkpoint).
    pub checkpoint: Option<Checkpoint>,
}

/// Wall-clock seconds per stage (None where no clock exists, e.g. wasm).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    pub initial_s: Option<f64>,
    pub refine_s: Option<f64>,
    pub align_s: Option<f64>,
    pub diagnostics_s: Option<f64>,
    pub total_s: Option<f64>,
}

/// Result of the pipeline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Solution {
    /// `world_from_bs` of every estimated station.
    pub world_from_bs: BTreeMap<BsId, Pose>,
    /// `world_from_cf` of every used sample, by session index.
    pub world_from_cf: BTreeMap<usize, Pose>,
    /// Samples not used, with reasons.
    pub rejected_samples: Vec<RejectedSample>,
    /// Outlier observations removed.
    pub rejected_observations: Vec<RejectedObservation>,
    /// Stations seen by some sample but not estimated (no initial pose).
    pub unestimated_base_stations: Vec<BsId>,
    /// Raw → world transform and scale.
    pub alignment: Alignment,
    /// Termination and costs: iterations are the total over all rounds,
    /// `initial_cost` is the first round's, `termination`/`final_cost` the last round's.
    pub refine: RefineReport,
    /// Number of refinement rounds run.
    pub rounds: usize,
    /// Weight of the reference samples used in the end (estimated when
    /// `reference_sample_weight_auto`).
    pub reference_sample_weight: f64,
    /// Diagnostics.
    pub diagnostics: Diagnostics,
    /// Timings.
    pub timings: Timings,
    /// The motion decision.
    #[serde(default)]
    pub motion: MotionReport,
    /// Twist `[ω, v]` (world frame, rad/s and m/s) of every sample solved
    /// with the motion model, by session index; its `world_from_cf` is the
    /// pose at the mean time of its packets.
    #[serde(default)]
    pub sample_twist: BTreeMap<usize, [f64; 6]>,
}

impl Solution {
    /// The termination of the last refinement round.
    pub fn termination(&self) -> Option<Termination> {
        self.refine.termination
    }

    /// The problem this solution solved, rebuilt from its session: the used
    /// samples (the origin first: the gauge) with their observations that
    /// were not rejected, the reference samples weighted by
    /// `reference_sample_weight`; and the session index of each problem
    /// sample (for [`Solution::raw_state`]).
    pub fn problem(&self, session: &Session) -> Result<(Problem, Vec<usize>), ProblemError> {
        let rejected: BTreeSet<(usize, BsId)> =
            self.rejected_observations.iter().map(|r| (r.session_index, r.bs)).collect_by_insert();
        let origin = session.samples.iter().position(|x| x.role == SampleRole::Origin);
        let mut order: Vec<usize> = self.world_from_cf.keys().copied().filter(|&i| Some(i) != origin).collect();
        if let Some(o) = origin.filter(|o| self.world_from_cf.contains_key(o)) {
            order.insert(0, o);
        }
        let samples: Vec<ProblemSample> = order
            .iter()
            .map(|&i| {
                let keep = |b: BsId| !rejected.contains(&(i, b)) && self.world_from_bs.contains_key(&b);
                if self.sample_twist.contains_key(&i) {
                    if let Some(ps) = moving_problem_sample(session, i, keep) {
                        return ps;
                    }
                }
                ProblemSample::new(
                    i,
                    session.samples[i]
                        .angles
                        .iter()
                        .filter(|(b, _)| !rejected.contains(&(i, **b)) && self.world_from_bs.contains_key(b))
                        .map(|(b, v)| (*b, *v))
                        .collect(),
                )
            })
            .collect();
        let ids: Vec<BsId> = self.world_from_bs.keys().copied().collect();
        let mut problem = Problem::new(session.deck, &ids, &samples)?;
        for (j, &i) in order.iter().enumerate() {
            if session.samples[i].role != SampleRole::Space {
                problem.set_sample_weight(j, self.reference_sample_weight);
            }
        }
        Ok((problem, order))
    }

    /// The solution's poses in the raw frame, stations by id and samples in
    /// `order` (the session indices [`Solution::problem`] returns).
    pub fn raw_state(&self, order: &[usize]) -> State {
        let al = self.alignment;
        let mut st = State::new(
            self.world_from_bs.values().map(|p| al.raw_pose(p)).collect(),
            order.iter().map(|i| al.raw_pose(&self.world_from_cf[i])).collect(),
        );
        for (j, i) in order.iter().enumerate() {
            if let Some(t) = self.sample_twist.get(i) {
                st.twist[j] = raw_twist(&al, t);
            }
        }
        st
    }

    /// Speed of the deck centre of a sample solved with the motion model, m/s.
    pub fn sample_speed_m_s(&self, session_index: usize) -> Option<f64> {
        self.sample_twist.get(&session_index).map(|t| (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]).sqrt())
    }
}

/// A twist `[ω, v]` of the raw frame in the world frame of `al`.
pub fn world_twist(al: &Alignment, t: &Twist) -> [f64; 6] {
    let r = al.world_from_raw.rotation;
    let w = r * nalgebra::Vector3::new(t[0], t[1], t[2]);
    let v = r * nalgebra::Vector3::new(t[3], t[4], t[5]) * al.scale;
    [w.x, w.y, w.z, v.x, v.y, v.z]
}

/// Inverse of [`world_twist`].
pub fn raw_twist(al: &Alignment, t: &[f64; 6]) -> Twist {
    let r = al.world_from_raw.rotation.inverse();
    let w = r * nalgebra::Vector3::new(t[0], t[1], t[2]);
    let v = r * nalgebra::Vector3::new(t[3], t[4], t[5]) / al.scale;
    Twist::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

/// See [`Estimator::replace_misplaced_stations`]: a station is suspect when
/// its median observation residual is this many times the stations' median.
/// Measured after the first round: the mirrored station of stress-harsh
/// seed 10431 17×, its nine others 0.6–1.6×; over the other 899 stress and
/// stress-harsh scenes and the lighthouse16 hall the largest is 10.1× (a
/// station none of whose candidates explains its angles better: left as it
/// was), the next 4.2×.
const MISPLACED_RATIO: f64 = 10.0;
/// Deck poses (the best-observed samples') whose IPPE candidates seed
/// [`Estimator::replace_misplaced_stations`].
const REPLACEMENT_SEEDS: usize = 10;

/// Session sample `i` as a moving problem sample: every packet of a station
/// `keep` accepts, at its own time. None when the sample has no per-packet
/// times, or they span less than 1 µs (nothing to move over).
///
/// A two-packet sample is kept moving although its 12 unknowns fit the two
/// packets' poses exactly: its twist then absorbs the inter-station geometry
/// it would measure at rest, so it adds (almost) nothing — the honest
/// answer, where the static pose would add a bias (on the simulated 0.5 m/s
/// capture keeping them static left the stations 2.5× their σ off). Its
/// speed means nothing and is not reported. On the `lighthouse16` hall at
/// 6–18 ms windows (2.2–2.4 packets per sample) most samples are such; from
/// 30 ms on (4–6 packets) the speeds are a walk's, 0.7 m/s median: hence
/// the grouping window of two station periods (formats `choose_window`).
pub fn moving_problem_sample(session: &Session, i: usize, keep: impl Fn(BsId) -> bool) -> Option<ProblemSample> {
    let s = session.samples.get(i)?;
    let obs: Vec<&crate::types::TimedObservation> = s.observations.iter().filter(|o| keep(o.bs)).collect();
    let (lo, hi) = obs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), o| (l.min(o.time_s), h.max(o.time_s)));
    if obs.is_empty() || !hi.is_finite() || hi - lo < 1e-6 {
        return None;
    }

    // sweep by sweep only when every packet has its sweep times
    let sweep_offsets = obs.iter().map(|o| o.sweep_offsets_s).collect::<Option<Vec<_>>>().unwrap_or_default();
    Some(ProblemSample {
        session_index: i,
        observations: obs.iter().map(|o| (o.bs, o.angles)).collect(),
        times: obs.iter().map(|o| o.time_s).collect(),
        sweep_offsets,
    })
}

/// Whether session sample `i` can carry a twist: every station `keep`
/// accepts reports in it at least `min_packets` times
/// ([`MotionOptions::min_packets_per_station`]).
///
/// Why the default is 1 (every timed sample moving): the rule "every
/// station twice" was proposed from Bitcraze's positioning_dataset
/// (tools/positioning-dataset), where the motion model's poses were
/// 0.24–2.45 cm from the reference in samples with every station twice and
/// 4–63 cm in the others. Where the sweeps are timed it does harm: on the
/// lighthouse16 hall (one-revolution window: nearly every sample has a
/// station once) it leaves 10 samples moving instead of 1699 and the
/// residual RMS goes from 5.5e-5 to 7.5e-4 rad; on the simulated 8-station LH2 capture of the
/// bench `support` (two revolutions, a fifth of the samples with a station
/// once) those samples' pose error goes from 0.10 to 4.4 mm (median) and the
/// stations' from 0.21 to 0.30 mm RMS, since a packet's two timed sweeps see
/// the motion by themselves. 2 stays available for recordings like the
/// dataset's, to be measured there.
pub fn twist_supported(session: &Session, i: usize, keep: impl Fn(BsId) -> bool, min_packets: usize) -> bool {
    let Some(s) = session.samples.get(i) else { return false };
    let mut count: BTreeMap<BsId, usize> = BTreeMap::new();
    for o in s.observations.iter().filter(|o| keep(o.bs)) {
        *count.entry(o.bs).or_insert(0) += 1;
    }
    !count.is_empty() && count.values().all(|&n| n >= min_packets)
}

#[cfg(not(target_arch = "wasm32"))]
#[derive(Clone, Copy, Debug)]
struct Clock(std::time::Instant);
#[cfg(not(target_arch = "wasm32"))]
impl Clock {
    fn now() -> Self {
        Clock(std::time::Instant::now())
    }
    fn seconds(&self) -> Option<f64> {
        Some(self.0.elapsed().as_secs_f64())
    }
}
#[cfg(target_arch = "wasm32")]
#[derive(Clone, Copy, Debug)]
struct Clock;
#[cfg(target_arch = "wasm32")]
impl Clock {
    fn now() -> Self {
        Clock
    }
    fn seconds(&self) -> Option<f64> {
        None
    }
}

fn add(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x + y),
        (x, None) => x,
        (None, y) => y,
    }
}

#[derive(Debug)]
enum Phase {
    Initial,
    Refine,
    Align,
    Diagnose,
    Done,
}

/// Stepwise pipeline (see module docs).
#[derive(Debug)]
pub struct Estimator {
    session: Session,
    options: EstimateOptions,
    phase: Phase,
    /// Session indices of estimation candidates: origin, x-axis…, xy-plane…, space….
    candidates: Vec<usize>,
    guess: Option<InitialGuess>,
    rejected: Vec<RejectedSample>,
    rejected_obs: Vec<RejectedObservation>,
    unestimated: Vec<BsId>,
    refiner: Option<Refiner>,
    round: usize,
    final_round: bool,
    sigma: Option<f64>,
    iterations_before: usize,
    first_cost: Option<f64>,
    alignment: Option<Alignment>,
    solution: Option<Solution>,
    reference_weight: f64,
    weight_rounds: usize,
    /// Started from a previous solution ([`Estimator::warm_start`]).
    warm: bool,
    /// Aligned station poses after the last accepted step of this round.
    last_aligned: Option<Vec<Pose>>,
    timings: Timings,
    started: Clock,
    /// The motion test is still to run (after the first round, [`MotionChoice::Auto`]).
    motion_pending: bool,
    motion: MotionReport,
    /// Per tested session sample: Δχ² of the motion test.
    motion_delta_chi2: BTreeMap<usize, f64>,
    /// The speed weighting has been tried.
    speed_weighted: bool,
    /// [`Estimator::replace_misplaced_stations`] has run.
    replacement_checked: bool,
    /// The initial estimate in progress (no guess given).
    initial_steps: Option<Box<InitialSteps>>,
    /// The diagnostics in progress.
    diagnosing: Option<Box<Diagnosing>>,
    /// [`Estimator::cancel`] ended the pipeline without a solution.
    cancelled: bool,
    /// The LM iteration of the last [`Estimator::step`], if it ran one.
    last_step: Option<StepInfo>,
}

/// The diagnostics in progress, with the aligned poses they describe.
#[derive(Debug)]
struct Diagnosing {
    world_from_bs: BTreeMap<BsId, Pose>,
    world_from_cf: BTreeMap<usize, Pose>,
    steps: DiagnosticsSteps,
}

fn loss_of(kind: LossKind, scale: f64) -> RobustLoss {
    let scale = scale.max(1e-12);
    match kind {
        LossKind::Squared => RobustLoss::Squared,
        LossKind::Huber => RobustLoss::Huber { scale_rad: scale },
        LossKind::Cauchy => RobustLoss::Cauchy { scale_rad: scale },
    }
}

impl Estimator {
    /// Validate the session and prepare the pipeline (the initial estimate
    /// runs in the first `step`).
    pub fn new(session: Session, options: EstimateOptions) -> Result<Self, EstimateError> {
        let started = Clock::now();
        if !(options.reference_distance_m.is_finite() && options.reference_distance_m > 0.0) {
            return Err(EstimateError::InvalidOption {
                name: "reference_distance_m",
                value: options.reference_distance_m,
            });
        }
        if !(options.reference_sample_weight.is_finite() && options.reference_sample_weight > 0.0) {
            return Err(EstimateError::InvalidOption {
                name: "reference_sample_weight",
                value: options.reference_sample_weight,
            });
        }
        if options.min_base_stations < 1 {
            return Err(EstimateError::InvalidOption { name: "min_base_stations", value: 0.0 });
        }
        if !(options.robust.scale_sigmas.is_finite() && options.robust.scale_sigmas > 0.0) {
            return Err(EstimateError::InvalidOption {
                name: "robust.scale_sigmas",
                value: options.robust.scale_sigmas,
            });
        }
        if session.samples.is_empty() {
            return Err(EstimateError::NoSamples);
        }
        let of_role = |r: SampleRole| -> Vec<usize> {
            session.samples.iter().enumerate().filter(|(_, s)| s.role == r).map(|(i, _)| i).collect()
        };
        let origins = of_role(SampleRole::Origin);
        match origins.len() {
            0 => return Err(EstimateError::MissingOrigin),
            1 => {}
            n => return Err(EstimateError::MultipleOrigins { count: n }),
        }
        let x_axis = of_role(SampleRole::XAxis);
        if x_axis.is_empty() {
            return Err(EstimateError::MissingXAxis);
        }
        let xy = of_role(SampleRole::XyPlane);
        if xy.is_empty() {
            return Err(EstimateError::MissingXyPlane);
        }
        // one station: cflib refuses; the caller can offer both candidates (crate::single)
        let mut seen =
            session.samples.iter().filter(|s| s.role != SampleRole::Verification).flat_map(|s| s.angles.keys());
        if let Some(&first) = seen.next() {
            if seen.all(|b| *b == first) {
                return Err(EstimateError::Initial(InitialError::SingleBaseStation { bs: first }));
            }
        }
        let need = options.min_base_stations.max(2);
        let mut candidates = Vec::new();
        let mut rejected = Vec::new();
        for &i in origins.iter().chain(&x_axis).chain(&xy) {
            let s = &session.samples[i];
            if let Some((&bs, _)) =
                s.angles.iter().find(|(_, v)| v.0.iter().any(|a| !a.horizontal.is_finite() || !a.vertical.is_finite()))
            {
                return Err(EstimateError::NonFiniteAngle { session_index: i, role: s.role, bs });
            }
            if s.angles.len() < need {
                return Err(EstimateError::TooFewBaseStations {
                    session_index: i,
                    role: s.role,
                    have: s.angles.len(),
                    need,
                });
            }
            candidates.push(i);
        }
        for i in of_role(SampleRole::Space) {
            let s = &session.samples[i];
            if let Some((&bs, _)) =
                s.angles.iter().find(|(_, v)| v.0.iter().any(|a| !a.horizontal.is_finite() || !a.vertical.is_finite()))
            {
                rejected.push(RejectedSample { session_index: i, reason: RejectReason::NonFiniteAngle { bs } });
            } else if s.angles.len() < need {
                rejected.push(RejectedSample {
                    session_index: i,
                    reason: RejectReason::TooFewBaseStations { have: s.angles.len(), need },
                });
            } else {
                candidates.push(i);
            }
        }
        let reference_weight = options.reference_sample_weight;
        Ok(Estimator {
            session,
            options,
            phase: Phase::Initial,
            candidates,
            guess: None,
            rejected,
            rejected_obs: Vec::new(),
            unestimated: Vec::new(),
            refiner: None,
            round: 0,
            final_round: false,
            sigma: None,
            iterations_before: 0,
            first_cost: None,
            alignment: None,
            solution: None,
            reference_weight,
            weight_rounds: 0,
            warm: false,
            last_aligned: None,
            timings: Timings::default(),
            started,
            motion_pending: false,
            motion: MotionReport::default(),
            motion_delta_chi2: BTreeMap::new(),
            speed_weighted: false,
            replacement_checked: false,
            initial_steps: None,
            diagnosing: None,
            cancelled: false,
            last_step: None,
        })
    }

    /// Start from a caller-provided initial guess (raw frame).
    pub fn with_initial(
        session: Session,
        options: EstimateOptions,
        guess: InitialGuess,
    ) -> Result<Self, EstimateError> {
        let mut e = Estimator::new(session, options)?;
        e.guess = Some(guess);
        Ok(e)
    }

    /// Warm start from a previous solution of (a prefix of) this session:
    /// previous poses are reused, new samples are initialised from the
    /// stations. Falls back to the full initial estimate when a candidate
    /// sample sees a station the previous solution lacks.
    pub fn warm_start(session: Session, options: EstimateOptions, previous: &Solution) -> Result<Self, EstimateError> {
        let mut e = Estimator::new(session, options)?;
        let al = previous.alignment;
        let raw_bs: BTreeMap<BsId, Pose> =
            previous.world_from_bs.iter().map(|(b, p)| (*b, al.raw_pose(p))).collect_by_insert();
        let all_known =
            e.candidates.iter().all(|&i| e.session.samples[i].angles.keys().all(|b| raw_bs.contains_key(b)));
        if !all_known {
            return Ok(e);
        }
        let mut cf = vec![None; e.session.samples.len()];
        for &i in &e.candidates {
            cf[i] = match previous.world_from_cf.get(&i) {
                Some(p) => Some(al.raw_pose(p)),
                None => {
                    let known = crate::refine::known_stations(&raw_bs, &e.session.samples[i].angles);
                    initial_cf_pose(&known, &e.session.deck)
                }
            };
        }
        e.guess = Some(InitialGuess { world_from_bs: raw_bs, world_from_cf: cf, ..Default::default() });
        e.warm = true;
        Ok(e)
    }

    /// The pipeline has finished (successfully or not).
    pub fn is_done(&self) -> bool {
        matches!(self.phase, Phase::Done)
    }

    /// Cancel. While refining, the refinement stops and the best state so
    /// far is still aligned and diagnosed (returns true: step on to get it,
    /// its termination says "cancelled"). During the initial estimate, the
    /// alignment or the diagnostics the pipeline ends at once without a
    /// solution (returns false; [`Estimator::into_solution`] gives
    /// [`EstimateError::Cancelled`]): nothing half-computed is kept. Once
    /// done, returns whether there is a solution.
    pub fn cancel(&mut self) -> bool {
        if let (Phase::Refine, Some(r)) = (&self.phase, self.refiner.as_mut()) {
            r.cancel();
            self.final_round = true;
            return true;
        }
        if matches!(self.phase, Phase::Done) {
            return self.solution.is_some();
        }
        self.initial_steps = None;
        self.diagnosing = None;
        self.solution = None;
        self.cancelled = true;
        self.phase = Phase::Done;
        false
    }

    fn progress(&self, stage: Stage) -> Progress {
        Progress {
            stage,
            iteration: self.iterations_before + self.refiner.as_ref().map(|r| r.report().iterations).unwrap_or(0),
            round: self.round,
            cost: self.refiner.as_ref().map(|r| r.cost()),
            sigma_rad: self.sigma,
            checkpoint: match self.phase {
                Phase::Initial => self.initial_steps.as_ref().map(|s| s.checkpoint()),
                Phase::Diagnose => self.diagnosing.as_ref().map(|d| d.steps.checkpoint()),
                _ => None,
            },
        }
    }

    /// Run one step (one LM iteration while refining, a whole stage otherwise).
    pub fn step(&mut self) -> Result<Progress, EstimateError> {
        self.last_step = None;
        match self.phase {
            Phase::Initial => {
                let t = Clock::now();
                if self.guess.is_none() {
                    let steps = match self.initial_steps.as_mut() {
                        Some(s) => s,
                        None => self
                            .initial_steps
                            .insert(Box::new(InitialSteps::new(&self.session, &self.options.initial)?)),
                    };
                    let estimate = steps.step(&self.session, &self.options.initial)?;
                    self.timings.initial_s = add(self.timings.initial_s, t.seconds());
                    let Some(estimate) = estimate else { return Ok(self.progress(Stage::InitialEstimate)) };
                    self.initial_steps = None;
                    self.guess = Some(estimate.into());
                }
                let t = Clock::now();
                self.start_refinement()?;
                self.timings.initial_s = add(self.timings.initial_s, t.seconds());
                self.phase = Phase::Refine;
                Ok(self.progress(Stage::InitialEstimate))
            }
            Phase::Refine => {
                let t = Clock::now();
                self.refine_step()?;
                self.timings.refine_s = add(self.timings.refine_s, t.seconds());
                Ok(self.progress(Stage::Refining))
            }
            Phase::Align => {
                let t = Clock::now();
                let r = self.refiner.as_ref().ok_or(EstimateError::NotFinished)?;
                self.alignment =
                    Some(align_state(r.problem(), r.state(), &self.session, self.options.reference_distance_m)?);
                self.timings.align_s = t.seconds();
                self.phase = Phase::Diagnose;
                Ok(self.progress(Stage::Aligning))
            }
            Phase::Diagnose => {
                let t = Clock::now();
                let finished = self.diagnose_step()?;
                self.timings.diagnostics_s = add(self.timings.diagnostics_s, t.seconds());
                if !finished {
                    return Ok(self.progress(Stage::Diagnostics));
                }
                self.phase = Phase::Done;
                if let Some(s) = self.solution.as_mut() {
                    s.timings = self.timings;
                    s.timings.total_s = self.started.seconds();
                }
                Ok(self.progress(Stage::Diagnostics))
            }
            Phase::Done => Ok(self.progress(Stage::Done)),
        }
    }

    /// The solution, once [`Estimator::is_done`].
    pub fn into_solution(self) -> Result<Solution, EstimateError> {
        let missing = if self.cancelled { EstimateError::Cancelled } else { EstimateError::NotFinished };
        self.solution.ok_or(missing)
    }

    /// What one more sample at each candidate deck pose (world frame)
    /// would do to every station's position uncertainty, best first
    /// (crate::suggest). The stations that see a candidate come from
    /// `visibility` and the solved geometry; candidates no station pair
    /// sees are left out. Needs the finished pipeline
    /// ([`EstimateError::NotFinished`] before).
    pub fn suggest_samples(
        &mut self,
        candidates: &[Pose],
        visibility: &crate::sim::Visibility,
    ) -> Result<Vec<crate::suggest::SampleSuggestion>, EstimateError> {
        let (Some(sol), Some(r)) = (self.solution.as_ref(), self.refiner.as_mut()) else {
            return Err(EstimateError::NotFinished);
        };
        let al = sol.alignment;
        let ids = r.problem().bs_ids().to_vec();
        let mut kept = Vec::new();
        let mut raw = Vec::new();
        for c in candidates {
            let visible = crate::suggest::visible_stations(&sol.world_from_bs, c, visibility);
            if visible.len() < 2 {
                continue;
            }
            let idx: Vec<usize> = visible.iter().filter_map(|b| ids.binary_search(b).ok()).collect();
            raw.push((al.raw_pose(c), idx));
            kept.push((*c, visible));
        }
        let selected = covariance_samples(r.problem(), &self.session);
        let now = r.covariance(&selected)?;
        let r = &*r;
        // world-frame metres (× σ̂²) through the alignment, as the diagnostics
        // do; its Jacobian F is the same for every candidate
        let f = alignment_jacobian(&now, r.problem(), r.state(), &self.session, self.options.reference_distance_m)
            .map_err(|e| match e {
                crate::diagnostics::CovarianceError::Align(a) => EstimateError::Align(a),
                crate::diagnostics::CovarianceError::Refine(r) => EstimateError::Refine(r),
            })?;
        let sigma = sol.diagnostics.sigma_rad;
        let sigmas = |c: &crate::refine::Covariance| -> BTreeMap<BsId, f64> {
            ids.iter()
                .enumerate()
                .zip(world_bs_blocks(c, &f))
                .filter(|((bi, _), _)| !r.problem().is_bs_fixed(*bi))
                .map(|((_, b), m)| (*b, sigma * (m[(3, 3)] + m[(4, 4)] + m[(5, 5)]).max(0.0).sqrt()))
                .collect()
        };
        let now = sigmas(&now);
        let mut out = Vec::with_capacity(kept.len());
        for ((world_from_cf, visible), (raw_from_cf, idx)) in kept.into_iter().zip(&raw) {
            // one covariance at a time: a large grid never holds more
            let after = r.predicted_covariance(raw_from_cf, idx, &selected)?;
            out.push(crate::suggest::SampleSuggestion {
                world_from_cf,
                visible,
                position_sigma_now_m: now.clone(),
                position_sigma_after_m: sigmas(&after),
            });
        }
        crate::suggest::rank(&mut out);
        Ok(out)
    }

    /// The solution so far, once done.
    pub fn solution(&self) -> Option<&Solution> {
        self.solution.as_ref()
    }

    /// What the LM iteration of the last [`Estimator::step`] did (damping,
    /// largest step component, accepted); None when that step ran none (a
    /// piece of another stage, or the end of a refinement round, where the
    /// pipeline changes the loss, the observations or the weights).
    pub fn last_step(&self) -> Option<StepInfo> {
        self.last_step
    }

    /// The refiner, from the start of the refinement on: its problem and
    /// its raw-frame state (read-only; for observers such as crate::lesson).
    pub fn refiner(&self) -> Option<&Refiner> {
        self.refiner.as_ref()
    }

    fn start_refinement(&mut self) -> Result<(), EstimateError> {
        // given, or made by the initial estimate's steps
        let guess = self.guess.take().ok_or(EstimateError::NotFinished)?;
        // An observation whose IPPE pose disagreed with its sample's
        // consensus enters the robust round: its angles are compared with
        // the sample's pose there, and the rejection after that round
        // decides by its residual (on clean scenes these are noise-level
        // observations the pose-distance model judged too strictly; keeping
        // them out cost a rebuild and two more iterations on scene A).
        // Only where the rejection can still remove it: with rejection on, and
        // in space samples (a reference sample keeps its stations down to
        // `min_base_stations` and its observations otherwise come back only
        // through the re-admission test).
        let rejection_on = self.options.robust.reject_sigmas.is_some();
        let session = &self.session;
        let refit = |r: &&RejectedObservation| {
            rejection_on
                && session.samples.get(r.session_index).is_some_and(|s| s.role == SampleRole::Space)
                && matches!(
                    r.reason,
                    ObservationRejectReason::Initial {
                        reason: crate::initial::RejectReason::DisagreesWithSample { .. }
                    }
                )
        };
        let dropped: BTreeSet<(usize, BsId)> = guess
            .rejected_observations
            .iter()
            .filter(|r| !refit(r))
            .map(|r| (r.session_index, r.bs))
            .collect_by_insert();
        let is_candidate: BTreeSet<usize> = self.candidates.iter().copied().collect_by_insert();
        self.rejected_obs.extend(
            guess
                .rejected_observations
                .iter()
                .filter(|r| !refit(r) && is_candidate.contains(&r.session_index))
                .cloned(),
        );
        let n = self.session.samples.len();
        let rejected_by_initial: BTreeSet<usize> = guess.rejected.iter().map(|r| r.session_index).collect_by_insert();
        self.rejected.extend(guess.rejected.iter().filter(|r| is_candidate.contains(&r.session_index)).cloned());
        let need = self.options.min_base_stations.max(2);
        let mut samples = Vec::new();
        let mut poses = Vec::new();
        let mut unestimated = BTreeSet::new();
        for &i in &self.candidates {
            let s = &self.session.samples[i];
            let mandatory = s.role != SampleRole::Space;
            let pose = guess.world_from_cf.get(i).copied().flatten();
            if rejected_by_initial.contains(&i) && !mandatory {
                continue;
            }
            let Some(pose) = pose.filter(|_| i < n) else {
                if mandatory {
                    return Err(EstimateError::MandatoryWithoutInitialPose { session_index: i, role: s.role });
                }
                self.rejected.push(RejectedSample { session_index: i, reason: RejectReason::NoInitialPose });
                continue;
            };
            let obs: Vec<_> = s
                .angles
                .iter()
                .filter(|(b, _)| !dropped.contains(&(i, **b)))
                .filter(|(b, _)| {
                    let k = guess.world_from_bs.contains_key(b);
                    if !k {
                        unestimated.insert(**b);
                    }
                    k
                })
                .map(|(b, v)| (*b, *v))
                .collect();
            if obs.len() < need && (!mandatory || obs.is_empty()) {
                if mandatory {
                    return Err(EstimateError::TooFewBaseStations {
                        session_index: i,
                        role: s.role,
                        have: obs.len(),
                        need,
                    });
                }
                self.rejected.push(RejectedSample {
                    session_index: i,
                    reason: RejectReason::TooFewBaseStations { have: obs.len(), need },
                });
                continue;
            }
            let moving = (self.options.motion.model == MotionChoice::Moving && s.role == SampleRole::Space)
                .then(|| {
                    let stations: BTreeSet<BsId> = obs.iter().map(|(b, _)| *b).collect_by_insert();
                    let keep = |b| stations.contains(&b);
                    let min = self.options.motion.min_packets_per_station;
                    twist_supported(&self.session, i, keep, min)
                        .then(|| moving_problem_sample(&self.session, i, keep))
                        .flatten()
                })
                .flatten();
            if s.role == SampleRole::Space && !s.observations.is_empty() {
                self.motion.timed_samples += 1;
            }
            samples.push(moving.unwrap_or_else(|| ProblemSample::new(i, obs)));
            // the origin (gauge, problem sample 0) is held at its guess pose
            poses.push(pose);
        }
        let seen: BTreeSet<BsId> =
            samples.iter().flat_map(|s| s.observations.iter().map(|(b, _)| *b)).collect_by_insert();
        let ids: Vec<BsId> = seen.iter().copied().collect();
        self.unestimated = unestimated.into_iter().collect();
        self.motion.from_data = self.options.motion.model == MotionChoice::Auto;
        self.motion.moving = self.options.motion.model == MotionChoice::Moving;
        self.motion_pending = self.motion.from_data && self.motion.timed_samples > 0;
        let mut problem = Problem::new(self.session.deck, &ids, &samples)?;
        for b in &self.options.fixed_base_stations {
            problem.fix_base_station(*b);
        }
        for (j, smp) in samples.iter().enumerate() {
            if self.session.samples[smp.session_index].role != SampleRole::Space {
                problem.set_sample_weight(j, self.options.reference_sample_weight);
            }
        }
        let state = State::new(ids.iter().map(|b| guess.world_from_bs[b]).collect(), poses);
        let mut res = problem.residuals(&state);
        let sigma = robust_sigma(&mut res);
        self.sigma = Some(sigma);
        let mut ro = self.options.refine;
        // From a previous solution the robust round would first walk to the
        // Huber optimum and the final round walk back: least squares at once,
        // then the same rejection (a new sample's reflection stays far above
        // it: the stations are already pinned by the earlier samples).
        ro.loss = if self.warm {
            RobustLoss::Squared
        } else {
            loss_of(self.options.robust.loss, self.options.robust.scale_sigmas * sigma)
        };
        self.round = 0;
        self.final_round = self.options.robust.loss == LossKind::Squared && self.options.robust.reject_sigmas.is_none();
        if !self.final_round {
            ro.function_tolerance = ro.function_tolerance.max(self.options.robust.round_function_tolerance);
        }
        let refiner = Refiner::new(problem, state, ro)?;
        self.first_cost = Some(refiner.cost());
        self.refiner = Some(refiner);
        Ok(())
    }

    fn refine_step(&mut self) -> Result<(), EstimateError> {
        let Some(r) = self.refiner.as_mut() else { return Err(EstimateError::NotFinished) };
        if r.termination().is_none() {
            let before = r.cost();
            let info = r.step();
            self.last_step = Some(info);
            let tol = self.options.aligned_step_tolerance;
            let mut creeping = None;
            if info.accepted && info.termination.is_none() && tol > 0.0 {
                // the world-frame geometry the caller gets (see ConvergenceCriterion::AlignedGeometryTolerance)
                let aligned: Option<Vec<Pose>> =
                    align_state(r.problem(), r.state(), &self.session, self.options.reference_distance_m)
                        .ok()
                        .map(|al| r.state().world_from_bs.iter().map(|p| al.pose(p)).collect());
                if let (Some(now), Some(prev)) = (&aligned, &self.last_aligned) {
                    let step = now
                        .iter()
                        .zip(prev)
                        .map(|(a, b)| {
                            (a.translation.vector - b.translation.vector).norm().max(a.rotation.angle_to(&b.rotation))
                        })
                        .fold(0.0, f64::max);
                    if step < tol && (before - info.cost) < 1e-5 * before && now.len() == prev.len() {
                        r.mark_converged(ConvergenceCriterion::AlignedGeometryTolerance { step, threshold: tol });
                    } else if step < tol {
                        creeping = Some(before - info.cost);
                    }
                }
                self.last_aligned = aligned;
            }
            if let Some(gain) = creeping {
                self.regauge(gain)?;
            }
            return Ok(());
        }
        // a new round (or the end) compares afresh
        self.last_aligned = None;
        // a round has ended
        if matches!(r.termination(), Some(Termination::Cancelled | Termination::NumericalFailure)) {
            self.phase = Phase::Align;
            return Ok(());
        }
        if !self.replacement_checked && !self.final_round {
            self.replacement_checked = true;
            if self.replace_misplaced_stations()? {
                return Ok(());
            }
        }
        if self.motion_pending {
            self.motion_pending = false;
            if self.motion_test()? {
                return Ok(());
            }
        } else if self.options.motion.speed_weighting && !self.speed_weighted && self.motion.moving {
            self.speed_weighted = true;
            if self.speed_weighting() {
                return Ok(());
            }
        }
        let r = self.refiner.as_mut().ok_or(EstimateError::NotFinished)?;
        if self.final_round {
            if self.options.reference_sample_weight_auto && self.weight_rounds < 4 {
                if let Some(w) = reference_weight_estimate(r.problem(), r.state(), &self.session) {
                    let cur = self.reference_weight;
                    if (w / cur).ln().abs() > 0.1_f64.ln_1p() {
                        self.weight_rounds += 1;
                        self.reference_weight = w;
                        for j in 0..r.problem().sample_count() {
                            let si = r.problem().sample_session_indices()[j];
                            if self.session.samples[si].role != SampleRole::Space {
                                r.set_sample_weight(j, w);
                            }
                        }
                        r.extend_iterations(self.options.refine.max_iterations);
                        return Ok(());
                    }
                }
            }
            self.phase = Phase::Align;
            return Ok(());
        }
        let mut res = r.problem().residuals(r.state());
        let sigma = robust_sigma(&mut res);
        let prev = self.sigma.unwrap_or(f64::INFINITY);
        self.sigma = Some(sigma);
        let robust = self.options.robust;
        if robust.loss != LossKind::Squared && self.round + 1 < robust.max_rounds && sigma < 0.7 * prev {
            self.round += 1;
            r.set_loss(loss_of(robust.loss, robust.scale_sigmas * sigma));
            r.extend_iterations(self.options.refine.max_iterations);
            return Ok(());
        }
        // outlier rejection, then the final least-squares round
        self.round += 1;
        self.final_round = true;
        let final_loss =
            if robust.final_squared { RobustLoss::Squared } else { loss_of(robust.loss, robust.scale_sigmas * sigma) };
        let mut removed: BTreeSet<(usize, usize)> = BTreeSet::new();
        // the MAD of fitted residuals underestimates σ by √((m − n)/m)
        let (m, n) = (r.problem().residual_count() as f64, r.problem().parameter_count() as f64);
        let thr_opt = robust.reject_sigmas.map(|k| k * sigma * (m / (m - n).max(1.0)).sqrt());
        if let Some(thr) = thr_opt {
            let stats = r.problem().observation_stats(r.state());
            let mut per_sample: BTreeMap<usize, Vec<(usize, f64)>> = BTreeMap::new();
            let sessions = r.problem().sample_session_indices();
            let ref_thr = thr * robust.reference_reject_factor.max(1.0);
            let is_space = |j: usize| self.session.samples[sessions[j]].role == SampleRole::Space;
            let limit_of = |j: usize| if is_space(j) { thr } else { ref_thr };
            for s in &stats {
                if s.max_abs_whitened > limit_of(s.sample) {
                    per_sample.entry(s.sample).or_default().push((s.bs, s.max_abs_whitened));
                }
            }
            let need = self.options.min_base_stations.max(2);
            for (j, mut bad) in per_sample {
                let si = sessions[j];
                let limit = limit_of(j);
                if !is_space(j) {
                    // a reference sample defines the frame or the scale: it
                    // loses its worst stations only while `need` remain
                    let spare = r.problem().observations_of(j).count().saturating_sub(need);
                    crate::ordered::sort_by(&mut bad, |a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
                    bad.truncate(spare);
                }
                let sw = r.problem().sample_weight(j).sqrt();
                for (b, m) in bad {
                    removed.insert((j, b));
                    self.rejected_obs.push(RejectedObservation {
                        session_index: si,
                        bs: r.problem().bs_ids()[b],
                        reason: ObservationRejectReason::Residual {
                            max_abs_residual_rad: m / sw,
                            threshold_rad: limit / sw,
                        },
                    });
                }
            }
        }
        // re-admit what the initial estimate dropped but the refined geometry explains
        let need = self.options.min_base_stations.max(2);
        type Observations = Vec<(BsId, crate::types::BsVectors)>;
        let mut readd_obs: BTreeMap<usize, Observations> = BTreeMap::new();
        let mut readmit: Vec<(usize, Pose, Observations)> = Vec::new();
        if let (Some(thr), true) = (thr_opt, robust.readmit) {
            let (problem, state) = (r.problem(), r.state());
            let deck = &self.session.deck;
            let raw_bs: BTreeMap<BsId, Pose> =
                problem.bs_ids().iter().zip(&state.world_from_bs).map(|(b, p)| (*b, *p)).collect_by_insert();
            let in_problem: BTreeMap<usize, usize> =
                problem.sample_session_indices().iter().enumerate().map(|(j, &si)| (si, j)).collect_by_insert();
            self.rejected_obs.retain(|ro| {
                if !matches!(ro.reason, ObservationRejectReason::Initial { .. }) {
                    return true;
                }
                let (Some(&j), Some(bs)) = (in_problem.get(&ro.session_index), raw_bs.get(&ro.bs)) else { return true };
                let Some(v) = self.session.samples.get(ro.session_index).and_then(|x| x.angles.get(&ro.bs)) else {
                    return true;
                };
                let sw = problem.sample_weight(j).sqrt();
                if sw * max_abs_residual(bs, &state.world_from_cf[j], deck, v) < thr {
                    readd_obs.entry(j).or_default().push((ro.bs, *v));
                    false
                } else {
                    true
                }
            });
            self.rejected.retain(|rs| {
                if !matches!(rs.reason, RejectReason::Initial { .. } | RejectReason::NoInitialPose) {
                    return true;
                }
                let Some(smp) = self.session.samples.get(rs.session_index) else { return true };
                if smp.role != SampleRole::Space {
                    return true;
                }
                let known = crate::refine::known_stations(&raw_bs, &smp.angles);
                let Some(init) = initial_cf_pose(&known, deck) else { return true };
                let fit = refine_cf_pose(&known, deck, &init, &loss_of(LossKind::Huber, robust.scale_sigmas * sigma));
                let good: Vec<(BsId, crate::types::BsVectors)> = smp
                    .angles
                    .iter()
                    .filter(|(b, v)| {
                        raw_bs.get(b).is_some_and(|bs| max_abs_residual(bs, &fit.world_from_cf, deck, v) < thr)
                    })
                    .map(|(b, v)| (*b, *v))
                    .collect();
                if good.len() >= need {
                    readmit.push((rs.session_index, fit.world_from_cf, good));
                    false
                } else {
                    true
                }
            });
        }
        if removed.is_empty() && readd_obs.is_empty() && readmit.is_empty() {
            // continue from the current state with the final loss and tolerance
            r.set_loss(final_loss);
            r.set_function_tolerance(self.options.refine.function_tolerance);
            r.extend_iterations(self.options.refine.max_iterations);
            return Ok(());
        }
        // rebuild without the removed observations, with the re-admitted ones
        let (problem, state) = (r.problem(), r.state());
        let mut weights = Vec::new();
        let mut samples = Vec::new();
        let mut poses = Vec::new();
        let mut twists = Vec::new();
        for j in 0..problem.sample_count() {
            let si = problem.sample_session_indices()[j];
            let mut ps = problem.problem_sample(j);
            let keep: Vec<bool> = problem.observations_of(j).map(|(b, _)| !removed.contains(&(j, b))).collect();
            let mut n = 0;
            ps.observations.retain(|_| {
                n += 1;
                keep[n - 1]
            });
            if !ps.times.is_empty() {
                let mut n = 0;
                ps.times.retain(|_| {
                    n += 1;
                    keep[n - 1]
                });
            }
            if !ps.sweep_offsets.is_empty() {
                let mut n = 0;
                ps.sweep_offsets.retain(|_| {
                    n += 1;
                    keep[n - 1]
                });
            }
            let readd = readd_obs.remove(&j).unwrap_or_default();
            if !readd.is_empty() {
                // a re-admitted observation has no time here: the sample goes static
                ps.times.clear();
                ps.sweep_offsets.clear();
                ps.observations.extend(readd);
            }
            let stations: BTreeSet<BsId> = ps.observations.iter().map(|(b, _)| *b).collect_by_insert();
            let mandatory = self.session.samples[si].role != SampleRole::Space;
            if !mandatory && stations.len() < need {
                self.rejected.push(RejectedSample {
                    session_index: si,
                    reason: RejectReason::Outlier { remaining_base_stations: stations.len() },
                });
                continue;
            }
            twists.push(if ps.times.is_empty() { Twist::zeros() } else { state.twist[j] });
            samples.push(ps);
            poses.push(state.world_from_cf[j]);
            weights.push(problem.sample_weight(j));
        }
        for (si, pose, obs) in readmit {
            samples.push(ProblemSample::new(si, obs));
            poses.push(pose);
            twists.push(Twist::zeros());
            weights.push(1.0);
        }
        let seen: BTreeSet<BsId> =
            samples.iter().flat_map(|s| s.observations.iter().map(|(b, _)| *b)).collect_by_insert();
        let ids: Vec<BsId> = seen.into_iter().collect();
        let mut new_problem = Problem::new(self.session.deck, &ids, &samples)?;
        for (j, w) in weights.iter().enumerate() {
            new_problem.set_sample_weight(j, *w);
        }
        let mut bs_poses = Vec::with_capacity(ids.len());
        for b in &ids {
            let old = problem.bs_ids().binary_search(b).map_err(|_| ProblemError::BaseStationUnobserved(*b))?;
            bs_poses.push(state.world_from_bs[old]);
            if problem.is_bs_fixed(old) {
                new_problem.fix_base_station(*b);
            }
        }
        for b in problem.bs_ids() {
            if !ids.contains(b) {
                self.unestimated.push(*b);
            }
        }
        let mut ro = self.options.refine;
        ro.loss = final_loss;
        self.iterations_before += r.report().iterations;
        let new_state = State { world_from_bs: bs_poses, world_from_cf: poses, twist: twists };
        // what Refiner::new can refuse, checked while the old refiner still
        // stands (a failed step leaves the estimator as it was)
        if !new_problem.cost(&new_state, &ro.loss).is_finite() {
            return Err(EstimateError::Refine(RefineError::NonFiniteInitialCost));
        }
        // free the old problem and its normal equations before the new ones
        // are allocated (the peak memory of a large session)
        self.refiner = None;
        self.refiner = Some(Refiner::new(new_problem, new_state, ro)?);
        Ok(())
    }

    /// Move the gauge to where the origin sample fits best: the origin's
    /// pose is solved against the stations (crate::refine::refine_cf_pose)
    /// and every pose is carried rigidly so that it is the identity again;
    /// the refinement continues from there when that lowers the cost.
    ///
    /// Why: the raw frame is the origin sample's deck frame, held fixed, and
    /// its orientation rests on that one sample. At high noise the rest of
    /// the scene can turn about it along a weakly observed, curved valley:
    /// LM's linear steps follow it a few centimetres at a time while the
    /// aligned stations stand still and the cost keeps falling (stress-harsh
    /// seed 10341: the raw frame turned 27° over 100 iterations, which ended
    /// unconverged; with this step it converges in 76). A rigid motion of everything leaves every other
    /// residual as it is, so this step goes the whole way along the valley
    /// at once and only lowers the cost. Run when an accepted step left the
    /// aligned stations within the tolerance while the cost still fell by
    /// more than the convergence test allows; taken when it lowers the cost
    /// by more than that step did (`step_gain`), so that it cannot become a
    /// stream of tiny moves.
    fn regauge(&mut self, step_gain: f64) -> Result<bool, EstimateError> {
        let Some(r) = self.refiner.as_mut() else { return Err(EstimateError::NotFinished) };
        let (problem, state) = (r.problem(), r.state());
        if problem.is_moving(0) {
            return Ok(false);
        }
        let obs: Vec<(Pose, crate::types::BsVectors)> =
            problem.observations_of(0).map(|(b, a)| (state.world_from_bs[b], crate::types::BsVectors(*a))).collect();
        let fit = refine_cf_pose(&obs, &self.session.deck, &state.world_from_cf[0], &RobustLoss::Squared);
        let t = state.world_from_cf[0] * fit.world_from_cf.inverse();
        let mut new_state = state.clone();
        for p in new_state.world_from_bs.iter_mut().chain(new_state.world_from_cf.iter_mut()) {
            *p = t * *p;
        }
        new_state.world_from_cf[0] = state.world_from_cf[0];
        for tw in new_state.twist.iter_mut() {
            let w = t.rotation * Vector3::new(tw[0], tw[1], tw[2]);
            let v = t.rotation * Vector3::new(tw[3], tw[4], tw[5]);
            *tw = Twist::new(w.x, w.y, w.z, v.x, v.y, v.z);
        }
        let cost = problem.cost(&new_state, &r.options().loss);
        let gain = r.cost() - cost;
        if gain.is_nan() || gain <= step_gain {
            return Ok(false);
        }
        r.set_state(new_state)?;
        Ok(true)
    }

    /// After the first robust round: a station whose residuals stand far
    /// above the others' was placed on the wrong branch by the initial
    /// estimate, and is placed again from the refined deck poses; true when
    /// one moved (the round continues from there).
    ///
    /// Why: at high noise (σ·d/ρ of ten degrees and more per IPPE pose) the
    /// initial estimate's agreement tolerances are wide enough for a mirrored
    /// relative pose to gather a consensus, and the refinement cannot leave
    /// that basin: its observations are then rejected as outliers and the
    /// station ends metres off (stress-harsh seed 10431: 47 of 47 samples of
    /// the pair that placed it "agreed", 158° off; tests/estimate_scenes.rs).
    /// Once the other stations are refined, each sample's deck pose is known
    /// to their precision, so `world_from_cf · cf_from_bs` of either IPPE
    /// candidate is a hypothesis for the station; the best of these after a
    /// station-only refinement (crate::refine::refine_bs_pose) replaces it
    /// when it explains the station's angles better. A station is suspect
    /// when the median |residual| of its observations exceeds
    /// [`MISPLACED_RATIO`] times the median over the stations.
    fn replace_misplaced_stations(&mut self) -> Result<bool, EstimateError> {
        let Some(r) = self.refiner.as_ref() else { return Err(EstimateError::NotFinished) };
        let (problem, state) = (r.problem(), r.state());
        let nb = problem.bs_ids().len();
        if nb < 3 {
            return Ok(false);
        }
        let mut per_bs: Vec<Vec<f64>> = vec![Vec::new(); nb];
        for s in problem.observation_stats(state) {
            per_bs[s.bs].push(s.rms_rad);
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied()
        };
        let mut meds: Vec<f64> = per_bs.iter_mut().filter_map(med).collect();
        let Some(typical) = med(&mut meds) else { return Ok(false) };
        let deck = self.session.deck;
        let loss = r.options().loss;
        let mut new_state = state.clone();
        let mut moved = false;
        for (b, residuals) in per_bs.iter_mut().enumerate() {
            let Some(m) = med(residuals) else { continue };
            if problem.is_bs_fixed(b) || m.is_nan() || m <= MISPLACED_RATIO * typical {
                continue;
            }
            // the samples that see b, those with the most other stations first
            let mut seen: Vec<(usize, Pose, crate::types::BsVectors)> = Vec::new();
            for j in 0..problem.sample_count() {
                let obs: Vec<(usize, &[crate::types::Lh1Angles; 4])> = problem.observations_of(j).collect();
                if let Some((_, a)) = obs.iter().find(|(i, _)| *i == b) {
                    let others = obs.iter().filter(|(i, _)| *i != b).count();
                    seen.push((others, state.world_from_cf[j], crate::types::BsVectors(**a)));
                }
            }
            let pairs: Vec<(Pose, crate::types::BsVectors)> = seen.iter().map(|(_, p, v)| (*p, *v)).collect();
            let (_, mut best_cost) = crate::refine::refine_bs_pose(&pairs, &deck, &state.world_from_bs[b], &loss);
            let mut best = None;
            crate::ordered::sort_by(&mut seen, |x, y| y.0.cmp(&x.0));
            for (_, cf, v) in seen.iter().take(REPLACEMENT_SEEDS) {
                for c in crate::ippe::ippe(&deck, v) {
                    let start = cf * c.bs_from_cf.inverse();
                    let (p, cost) = crate::refine::refine_bs_pose(&pairs, &deck, &start, &loss);
                    if cost < best_cost {
                        best_cost = cost;
                        best = Some(p);
                    }
                }
            }
            if let Some(p) = best.filter(|p| p.rotation.angle_to(&state.world_from_bs[b].rotation) > 0.1) {
                new_state.world_from_bs[b] = p;
                moved = true;
            }
        }
        if !moved {
            return Ok(false);
        }
        let (problem, ro) = (problem.clone(), *r.options());
        self.iterations_before += r.report().iterations;
        self.refiner = Some(Refiner::new(problem, new_state, ro)?);
        Ok(true)
    }

    /// The motion test of [`MotionOptions`] on the current (static)
    /// solution; when the recording moves, the refinement continues with
    /// the motion model (true).
    fn motion_test(&mut self) -> Result<bool, EstimateError> {
        let r = self.refiner.as_ref().ok_or(EstimateError::NotFinished)?;
        let (problem, state) = (r.problem(), r.state());
        let deck = self.session.deck;
        let ids = problem.bs_ids();
        let raw_bs: BTreeMap<BsId, Pose> =
            ids.iter().zip(&state.world_from_bs).map(|(b, p)| (*b, *p)).collect_by_insert();
        struct Tested {
            j: usize,
            sample: ProblemSample,
            static_cost: f64,
            fit: crate::motion::MovingCfFit,
            residuals: usize,
        }
        let mut tested = Vec::new();
        for j in 0..problem.sample_count() {
            let si = problem.sample_session_indices()[j];
            if self.session.samples[si].role != SampleRole::Space || problem.is_moving(j) {
                continue;
            }
            let stations: BTreeSet<BsId> = problem.observations_of(j).map(|(b, _)| ids[b]).collect_by_insert();
            let keep = |b| stations.contains(&b);
            if !twist_supported(&self.session, si, keep, self.options.motion.min_packets_per_station) {
                continue;
            }
            let Some(ps) = moving_problem_sample(&self.session, si, keep) else { continue };
            let t_ref = ps.times.iter().sum::<f64>() / ps.times.len() as f64;
            let timed: Vec<crate::motion::TimedStation> = ps
                .observations
                .iter()
                .zip(&ps.times)
                .map(|((b, v), t)| crate::motion::TimedStation { world_from_bs: raw_bs[b], tau: t - t_ref, angles: *v })
                .collect();
            // both models on the same packets
            let pairs: Vec<(Pose, crate::types::BsVectors)> =
                timed.iter().map(|o| (o.world_from_bs, o.angles)).collect();
            let fs = refine_cf_pose(&pairs, &deck, &state.world_from_cf[j], &RobustLoss::Squared);
            let fm = crate::motion::refine_moving_cf(&timed, &deck, &fs.world_from_cf, &RobustLoss::Squared);
            let n = 8 * timed.len();
            tested.push(Tested {
                j,
                sample: ps,
                static_cost: 0.5 * fs.rms_rad * fs.rms_rad * n as f64,
                fit: fm,
                residuals: n,
            });
        }
        if tested.is_empty() {
            return Ok(false);
        }
        let (ss, dof) =
            tested.iter().fold((0.0, 0usize), |(a, d), t| (a + 2.0 * t.fit.cost, d + t.residuals.saturating_sub(12)));
        let var = if dof > 0 { ss / dof as f64 } else { 0.0 };
        let mut chi: Vec<f64> = Vec::with_capacity(tested.len());
        for t in &tested {
            let d = if var > 0.0 { 2.0 * (t.static_cost - t.fit.cost).max(0.0) / var } else { 0.0 };
            chi.push(d);
            self.motion_delta_chi2.insert(t.sample.session_index, d);
        }
        let needed = chi.iter().filter(|d| **d > self.options.motion.sample_chi2).count();
        self.motion.samples_needing_motion = needed;
        let mut sorted = chi.clone();
        sorted.sort_unstable_by(f64::total_cmp);
        self.motion.median_delta_chi2 = sorted.get(sorted.len() / 2).copied();
        let moving = needed as f64 > self.options.motion.min_fraction * tested.len() as f64;
        self.motion.moving = moving;
        if !moving {
            return Ok(false);
        }
        // continue with the motion model, from the local fits
        let mut samples = Vec::with_capacity(problem.sample_count());
        let mut poses = Vec::with_capacity(problem.sample_count());
        let mut twists = Vec::with_capacity(problem.sample_count());
        let mut next = tested.into_iter().peekable();
        for j in 0..problem.sample_count() {
            if next.peek().is_some_and(|t| t.j == j) {
                let Some(t) = next.next() else { break };
                samples.push(t.sample);
                poses.push(t.fit.world_from_cf);
                twists.push(t.fit.twist);
            } else {
                samples.push(problem.problem_sample(j));
                poses.push(state.world_from_cf[j]);
                twists.push(state.twist[j]);
            }
        }
        let mut new_problem = Problem::new(deck, ids, &samples)?;
        for j in 0..problem.sample_count() {
            new_problem.set_sample_weight(j, problem.sample_weight(j));
        }
        for (bi, b) in ids.iter().enumerate() {
            if problem.is_bs_fixed(bi) {
                new_problem.fix_base_station(*b);
            }
        }
        let new_state = State { world_from_bs: state.world_from_bs.clone(), world_from_cf: poses, twist: twists };
        let mut ro = *r.options();
        ro.max_iterations = self.options.refine.max_iterations;
        self.iterations_before += r.report().iterations;
        if !new_problem.cost(&new_state, &ro.loss).is_finite() {
            return Err(EstimateError::Refine(RefineError::NonFiniteInitialCost));
        }
        self.refiner = None;
        self.refiner = Some(Refiner::new(new_problem, new_state, ro)?);
        Ok(true)
    }

    /// The speed-dependent weighting of [`MotionOptions::speed_weighting`];
    /// true when the weights changed (the round continues with them).
    fn speed_weighting(&mut self) -> bool {
        let Some(r) = self.refiner.as_mut() else { return false };
        let (problem, state) = (r.problem(), r.state());
        let mut ss = vec![0.0; problem.sample_count()];
        let mut n = vec![0usize; problem.sample_count()];
        for o in problem.observation_stats(state) {
            ss[o.sample] += 8.0 * o.rms_rad * o.rms_rad;
            n[o.sample] += 8;
        }
        // (v², s²) of the moving samples with residual degrees of freedom left
        let pts: Vec<(usize, f64, f64)> = (0..problem.sample_count())
            .filter(|&j| problem.is_moving(j) && n[j] >= 12 + 8)
            .map(|j| {
                let t = &state.twist[j];
                (j, t[3] * t[3] + t[4] * t[4] + t[5] * t[5], ss[j] / (n[j] - 12) as f64)
            })
            .collect();
        if pts.len() < 20 {
            return false;
        }
        // s² = a + b v² through the medians of five speed quintiles: the
        // per-sample variances have a heavy tail (reflections) a plain fit
        // follows; a common scale of the medians cancels in the weights
        let mut sorted = pts.clone();
        crate::ordered::sort_by(&mut sorted, |x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
        let bins = 5;
        let med = |v: &mut Vec<f64>| {
            v.sort_unstable_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let q: Vec<(f64, f64)> = (0..bins)
            .map(|k| {
                let part = &sorted[k * sorted.len() / bins..(k + 1) * sorted.len() / bins];
                (med(&mut part.iter().map(|p| p.1).collect()), med(&mut part.iter().map(|p| p.2).collect()))
            })
            .collect();
        let m = bins as f64;
        let (mx, my) = q.iter().fold((0.0, 0.0), |(x, y), p| (x + p.0 / m, y + p.1 / m));
        let (sxx, sxy) = q.iter().fold((0.0, 0.0), |(a, b), p| (a + (p.0 - mx).powi(2), b + (p.0 - mx) * (p.1 - my)));
        if sxx.is_nan() || sxx <= 0.0 {
            return false;
        }
        let b = sxy / sxx;
        let a = my - b * mx;
        let v2_med = q[bins / 2].0;
        if !(a > 0.0 && b > 0.0 && b * v2_med > 0.25 * a) {
            return false;
        }
        let weights: Vec<(usize, f64)> = (0..problem.sample_count())
            .filter(|&j| problem.is_moving(j))
            .map(|j| {
                let t = &state.twist[j];
                let v2 = t[3] * t[3] + t[4] * t[4] + t[5] * t[5];
                (j, a / (a + b * v2))
            })
            .collect();
        self.motion.speed_noise = Some([a.sqrt(), b.sqrt()]);
        r.set_sample_weights(&weights);
        r.extend_iterations(self.options.refine.max_iterations);
        true
    }

    /// One piece of the diagnostics (the first: the covariance and the
    /// passes over all observations); true once the solution is complete.
    fn diagnose_step(&mut self) -> Result<bool, EstimateError> {
        let r = self.refiner.as_mut().ok_or(EstimateError::NotFinished)?;
        let al = self.alignment.ok_or(EstimateError::NotFinished)?;
        let Some(mut d) = self.diagnosing.take() else {
            // in the refiner's buffers (no second set of normal equations)
            let raw_cov = self
                .options
                .diagnostics
                .covariance
                .then(|| r.covariance(&covariance_samples(r.problem(), &self.session)));
            let (problem, state) = (r.problem(), r.state());
            let world_from_bs: BTreeMap<BsId, Pose> =
                problem.bs_ids().iter().zip(&state.world_from_bs).map(|(b, p)| (*b, al.pose(p))).collect_by_insert();
            let world_from_cf: BTreeMap<usize, Pose> = problem
                .sample_session_indices()
                .iter()
                .zip(&state.world_from_cf)
                .map(|(i, p)| (*i, al.pose(p)))
                .collect_by_insert();
            let input = DiagnosticsInput {
                problem,
                state,
                session: &self.session,
                world_from_bs: &world_from_bs,
                reference_distance_m: self.options.reference_distance_m,
                options: &self.options.diagnostics,
            };
            let steps = DiagnosticsSteps::new(&input, raw_cov);
            self.diagnosing = Some(Box::new(Diagnosing { world_from_bs, world_from_cf, steps }));
            return Ok(false);
        };
        let input = DiagnosticsInput {
            problem: r.problem(),
            state: r.state(),
            session: &self.session,
            world_from_bs: &d.world_from_bs,
            reference_distance_m: self.options.reference_distance_m,
            options: &self.options.diagnostics,
        };
        let Some(diagnostics) = d.steps.step(&input) else {
            self.diagnosing = Some(d);
            return Ok(false);
        };
        let Diagnosing { world_from_bs, world_from_cf, .. } = *d;
        self.finish(world_from_bs, world_from_cf, diagnostics)?;
        Ok(true)
    }

    fn finish(
        &mut self,
        world_from_bs: BTreeMap<BsId, Pose>,
        world_from_cf: BTreeMap<usize, Pose>,
        diagnostics: Diagnostics,
    ) -> Result<(), EstimateError> {
        let r = self.refiner.as_ref().ok_or(EstimateError::NotFinished)?;
        let al = self.alignment.ok_or(EstimateError::NotFinished)?;
        let problem = r.problem();
        let state = r.state();
        let mut report = r.report();
        report.iterations += self.iterations_before;
        if let Some(c) = self.first_cost {
            report.initial_cost = c;
        }
        let mut sample_twist = BTreeMap::new();
        let mut spans = Vec::new();
        for j in 0..problem.sample_count() {
            if problem.is_moving(j) {
                let si = problem.sample_session_indices()[j];
                sample_twist.insert(si, world_twist(&al, &state.twist[j]));
                spans.push(self.session.samples[si].time_span_s());
            }
        }
        let mut motion = self.motion.clone();
        motion.moving_samples = sample_twist.len();
        spans.sort_unstable_by(f64::total_cmp);
        motion.median_window_s = spans.get(spans.len() / 2).copied();
        let mut diagnostics = diagnostics;
        let packets: BTreeMap<usize, usize> = (0..problem.sample_count())
            .map(|j| (problem.sample_session_indices()[j], problem.observations_of(j).count()))
            .collect_by_insert();
        for d in diagnostics.samples.iter_mut() {
            // two packets fit any twist: no speed to report
            d.speed_m_s = sample_twist
                .get(&d.session_index)
                .filter(|_| packets.get(&d.session_index).is_some_and(|n| *n >= 3))
                .map(|t: &[f64; 6]| (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]).sqrt());
            d.motion_delta_chi2 = self.motion_delta_chi2.get(&d.session_index).copied();
            d.motion_needed = d.motion_delta_chi2.map(|c| c > self.options.motion.sample_chi2);
        }
        let mut rejected = self.rejected.clone();
        crate::ordered::sort_by_key(&mut rejected, |r| r.session_index);
        let mut unest = self.unestimated.clone();
        unest.sort_unstable();
        unest.dedup();
        self.solution = Some(Solution {
            world_from_bs,
            world_from_cf,
            rejected_samples: rejected,
            rejected_observations: self.rejected_obs.clone(),
            unestimated_base_stations: unest,
            alignment: al,
            refine: report,
            rounds: self.round + 1 + self.weight_rounds,
            reference_sample_weight: self.reference_weight,
            diagnostics,
            timings: self.timings,
            motion,
            sample_twist,
        });
        Ok(())
    }
}

/// Largest |residual| of one observation, rad.
fn max_abs_residual(
    world_from_bs: &Pose,
    world_from_cf: &Pose,
    deck: &crate::types::DeckGeometry,
    v: &crate::types::BsVectors,
) -> f64 {
    let pg = crate::residual::PairGeometry::new(world_from_bs, world_from_cf);
    (0..4).map(|k| pg.residual(&deck.sensors[k], &v.0[k]).amax()).fold(0.0, f64::max)
}

/// σ̂²_space / σ̂²_reference from the residuals (each class corrected for its
/// samples' free pose parameters); None if a class has too few degrees of freedom.
fn reference_weight_estimate(problem: &Problem, state: &State, session: &Session) -> Option<f64> {
    let mut ss = [0.0f64; 2];
    let mut n = [0usize; 2];
    let mut dof = [0usize; 2];
    let mut seen = vec![false; problem.sample_count()];
    for s in problem.observation_stats(state) {
        let si = problem.sample_session_indices()[s.sample];
        let class = usize::from(session.samples.get(si).map(|x| x.role) != Some(SampleRole::Space));
        ss[class] += 8.0 * s.rms_rad * s.rms_rad;
        n[class] += 8;
        if !seen[s.sample] {
            seen[s.sample] = true;
            if s.sample != 0 {
                dof[class] += if problem.is_moving(s.sample) { 12 } else { 6 };
            }
        }
    }
    if n[0] < dof[0] + 8 || n[1] < dof[1] + 8 {
        return None;
    }
    let var_space = ss[0] / (n[0] - dof[0]) as f64;
    let var_ref = ss[1] / (n[1] - dof[1]) as f64;
    (var_ref > 0.0 && var_space > 0.0).then(|| (var_space / var_ref).clamp(0.01, 1e6))
}

/// Run the whole pipeline. `progress` is called after every step; returning
/// `Break` cancels ([`Estimator::cancel`]: while refining the best state so
/// far is still aligned and returned, elsewhere [`EstimateError::Cancelled`]).
pub fn estimate(
    session: &Session,
    options: &EstimateOptions,
    progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Solution, EstimateError> {
    let mut e = Estimator::new(session.clone(), options.clone())?;
    drive(&mut e, progress)?;
    e.into_solution()
}

/// Step an estimator to the end.
pub fn drive(e: &mut Estimator, progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>) -> Result<(), EstimateError> {
    while !e.is_done() {
        let p = e.step()?;
        if progress(&p).is_break() {
            e.cancel();
        }
    }
    Ok(())
}
