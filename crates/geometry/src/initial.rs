//! Robust initial estimate of the base-station and sample poses from IPPE
//! candidates: mirror disambiguation by consensus, chaining over the
//! co-visibility graph, robust averaging.
//!
//! ## API (stable; the solver builds on it)
//! ```text
//! initial_estimate(&Session, &InitialOptions) -> Result<InitialEstimate, InitialError>
//! initial_estimate_with(&Session, &InitialOptions, &mut hook) -> …   // hook may cancel
//! InitialSteps::new(&Session, &InitialOptions)?.step(&Session, &InitialOptions)  // resumable
//! single_bs_candidates(&Session) -> Result<Vec<SingleBsCandidate>, InitialError>
//! ```
//! * The stepwise form ([`InitialSteps`], crate::checkpoint) does the same
//!   work in bounded pieces, for a caller that must react between them
//!   (the web worker's Cancel).
//! * **Frame**: `world` is the *raw* solver frame = the cf frame of the
//!   first origin sample, so `world_from_cf[origin] == identity` exactly.
//!   Metres, radians; nothing is aligned or scaled here.
//! * `InitialEstimate::world_from_cf[i]` belongs to `session.samples[i]`;
//!   `None` = the sample is not usable (its reason is in `rejected`).
//!   Verification samples are never used (`RejectReason::Verification`).
//! * `rejected` also lists single (sample, BS) measurements
//!   (`Rejection::bs = Some(id)`) that were dropped although the sample was
//!   kept: the solver should skip those blocks.
//! * `single_sample_bs` lists stations whose mirror ambiguity no consensus
//!   could resolve (seen together with another station in one sample only);
//!   their pose comes from the upright prior and may be the mirror.
//! * Mandatory samples (origin, x-axis, xy-plane) that fail the consensus
//!   are retried with wider tolerances; if all x-axis (or all xy-plane)
//!   samples still fail, or the origin does, the result is an error
//!   ([`InitialError::ReferenceSampleRejected`]), never a silent drop.
//!
//! ## Noise model (what "relative to distance and noise" means)
//! IPPE of a deck of radius ρ (RMS sensor distance from the deck centre,
//! 16.8 mm for the Lighthouse deck) seen at distance d with angle noise σ has
//! errors of roughly `σ_rot ≈ σ·d/ρ` (rad) and `σ_pos ≈ σ·d²/ρ` (m, mostly
//! along the ray). σ is estimated from the data as
//! `median(best IPPE reprojection RMS) / 0.42` (the median RMS of 8 residuals
//! with 2 redundant degrees of freedom is ≈ 0.42 σ), floored at
//! [`InitialOptions::min_angle_noise`]. Two pose hypotheses agree when both
//! `Δθ ≤ n·σ_rot,comb` and `Δp ≤ n·σ_pos,comb` (combined in quadrature, with
//! floors), n = [`InitialOptions::n_sigma`]. No absolute metre thresholds.
//!
//! ## Algorithm
//! 1. Validate the mandatory samples (typed [`InitialError`]s).
//! 2. IPPE per (sample, BS); drop degenerate blocks and blocks whose best
//!    reprojection RMS exceeds `max_reprojection_sigma · σ` (reflections).
//! 3. Per BS pair (i, j): every co-visible sample gives 4 hypotheses of
//!    `bsi_from_bsj` (candidate combinations). Hypotheses of the most
//!    confident samples (smallest predicted error) are seeds; each seed is
//!    scored by the number of samples having a combination that agrees with
//!    it. The best seed's agreeing combinations are averaged robustly.
//!    A vote the tolerances cannot decide (two hypotheses that disagree,
//!    each agreed by almost every sample) is a tie.
//! 4. Maximum spanning tree over the pair graph weighted by agreeing-sample
//!    counts, rooted at a base station of the origin sample; base stations
//!    outside the root's component are an [`InitialError::Island`].
//! 5. Alternate (`refinement_passes` times): per sample choose one candidate
//!    per BS by consensus of the per-BS hypotheses of `world_from_cf`, and
//!    average; per BS average `world_from_cf · cf_from_bs` over its samples
//!    (this closes loops, unlike one-pass chaining). A station that shares
//!    no *other* sample with another station does not vote in the sample
//!    (it would only confirm its own, possibly mirrored, candidate).
//!
//! Ties the data cannot decide (a pair seen in one sample only, a
//! contested pair vote, a non-voting station) go to the candidate whose
//! station +Z points more along the deck's +Z
//! ([`InitialOptions::upright_prior`]; base stations are mounted upright
//! and decks flown level — the rule cflib used before 2022).
//! 6. Re-express everything in the origin sample's cf frame.
//!
//! Averages are IRLS with Huber weights on the normalised residual; rotations
//! are averaged as sign-aligned weighted quaternion means.
//!
//! ## Measured (tests `initial_*`, seeded simulator scenes)
//! * Samples kept: ≥ 99 % on scenes A/B/C and for σ = 0…2e-4 rad (LH1),
//!   where cflib 0.1.34 rejects 76 % at 2e-4; all 42 outlier blocks (3°
//!   reflections) of the outlier scene rejected; real 16-BS recording
//!   2041 / 2071 (tolerance widened ×1.9 by the measured consistency).
//! * Shape (BS positions after a rigid fit to the truth): 2–3 mm (A),
//!   6–9 mm (B), 14–28 mm at σ = 2e-4, 7–14 mm multi-room; real data
//!   median 7 cm / max 12 cm vs the committed `Lighthouse_x16.yaml`
//!   (BS 14: 10 cm; cflib: 4.8 m).
//! * Raw-frame error is larger (A: ≈ 0.1 m, 1.5°): the frame is the single
//!   origin sample's deck pose, known only to that sample's precision
//!   (≈ σ·d/ρ rad). It shrinks with averaged reference samples (17 mm at
//!   50 packets) and is a gauge choice the refinement keeps, not a shape error.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::ControlFlow;

use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::checkpoint::{Checkpoint, UNITS_PER_STEP};
use crate::estimate::Stage;
use crate::ippe::{ippe, IppeCandidate, IppeDeck};
use crate::ordered::CollectByInsert;
use crate::residual::atan2_small;
use crate::types::{BsId, DeckGeometry, Pose, SampleRole, Session};

/// Options of [`initial_estimate`]. Defaults are tuned on the simulator's
/// benchmark scenes (see the tests).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct InitialOptions {
    /// Agreement threshold in standard deviations of the predicted error.
    pub n_sigma: f64,
    /// Angle noise σ, rad; `None` = estimate it from the IPPE residuals.
    pub angle_noise: Option<f64>,
    /// Lower bound of the estimated σ, rad.
    pub min_angle_noise: f64,
    /// Floor of the rotation tolerance, rad.
    pub min_rotation_tolerance: f64,
    /// Floor of the position tolerance, m.
    pub min_position_tolerance: f64,
    /// A block whose best IPPE reprojection RMS exceeds this many σ is dropped.
    pub max_reprojection_sigma: f64,
    /// Number of seed samples tried per base-station pair.
    pub max_seeds: usize,
    /// The seeds' hypotheses are scored on at most this many of the pair's
    /// samples, evenly spaced in sample order (all of them when fewer); the
    /// pair's relative pose is then the mean over every sample that agrees
    /// with the winner. The vote only has to tell the right combination of
    /// mirror candidates from wrong ones, which are agreed by almost no
    /// sample, so a subset decides it as well as all samples do.
    pub max_voters: usize,
    /// Sample/base-station alternation passes (step 5). Default 1: the LM
    /// refinement starts from the result, and more passes changed no solved
    /// figure of the benchmark scenes (A, B, C, outliers, multi-room, 10–30
    /// seeds each, identical to 0.1 µm) while costing 0.6 ms per pass on A;
    /// on the real 16-station hall 1 and 3 passes predict held-back
    /// samples equally well (median ratio to cflib 1.05 / 0.51 / 0.95 vs
    /// 1.05 / 0.51 / 0.95 on three splits).
    pub refinement_passes: usize,
    /// Require x-axis and xy-plane samples (errors if missing).
    pub require_reference_samples: bool,
    /// Measure how well the stations agree (median over samples of the
    /// closest normalised distance between two stations' hypotheses) and, if
    /// it is worse than the noise model predicts, widen all tolerances by
    /// the ratio and redo steps 3–5 (real data: deck motion within the
    /// matching window and calibration residuals add to σ).
    pub adaptive_tolerance: bool,
    /// Upper bound of that widening.
    pub max_tolerance_scale: f64,
    /// Break ties the data cannot decide (a pair seen in one sample, a pair
    /// vote whose tolerances admit every relative pose, a station seen with
    /// others in one sample only) in favour of the
    /// candidate whose base station is more upright relative to the deck
    /// (+Z of the station towards +Z of the deck), as base stations are
    /// normally mounted upright and decks flown level. Never overrides a
    /// consensus.
    pub upright_prior: bool,
    /// Origin, x-axis and xy-plane samples that fail the consensus are
    /// retried with all tolerances multiplied by this (they cannot be dropped).
    pub reference_tolerance_factor: f64,
}

impl Default for InitialOptions {
    fn default() -> Self {
        InitialOptions {
            n_sigma: 5.0,
            angle_noise: None,
            min_angle_noise: 1e-5,
            min_rotation_tolerance: 0.01,
            min_position_tolerance: 0.01,
            max_reprojection_sigma: 10.0,
            max_seeds: 16,
            max_voters: 64,
            refinement_passes: 1,
            require_reference_samples: true,
            reference_tolerance_factor: 3.0,
            upright_prior: true,
            adaptive_tolerance: true,
            max_tolerance_scale: 4.0,
        }
    }
}

/// Why a sample or a single (sample, BS) measurement was not used.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum RejectReason {
    /// Verification samples are only evaluated, never used.
    Verification,
    /// IPPE found no candidate (degenerate angles).
    IppeDegenerate,
    /// The best IPPE candidate reprojects badly (reflection / outlier).
    LargeReprojection {
        /// Its RMS, rad.
        rms: f64,
        /// The limit, rad.
        limit: f64,
    },
    /// The base station is not in the estimate (no link to the others).
    UnknownBaseStation,
    /// Fewer than 2 usable base stations in the sample.
    TooFewBaseStations {
        /// Usable base stations.
        usable: usize,
    },
    /// No two base stations of the sample agree on the deck pose.
    Inconsistent {
        /// Smallest normalised disagreement found (1 = at the threshold).
        best_normalised_distance: f64,
    },
    /// This base station disagrees with the others in the sample.
    DisagreesWithSample {
        /// Its normalised disagreement (1 = at the threshold).
        normalised_distance: f64,
    },
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RejectReason::Verification => write!(f, "verification sample (not used)"),
            RejectReason::IppeDegenerate => write!(f, "degenerate angles (no IPPE solution)"),
            RejectReason::LargeReprojection { rms, limit } => {
                write!(f, "reprojection RMS {rms:.2e} rad > {limit:.2e} rad")
            }
            RejectReason::UnknownBaseStation => write!(f, "base station not linked to the others"),
            RejectReason::TooFewBaseStations { usable } => write!(f, "only {usable} usable base station(s)"),
            RejectReason::Inconsistent { best_normalised_distance } => {
                write!(f, "base stations disagree ({best_normalised_distance:.1}× the tolerance)")
            }
            RejectReason::DisagreesWithSample { normalised_distance } => {
                write!(f, "disagrees with the other base stations ({normalised_distance:.1}× the tolerance)")
            }
        }
    }
}

/// One rejected sample (`bs = None`) or one rejected measurement of a kept
/// or rejected sample (`bs = Some(id)`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rejection {
    /// Index into `session.samples`.
    pub sample: usize,
    /// The base station, for a single measurement.
    pub bs: Option<BsId>,
    /// Why.
    pub reason: RejectReason,
}

/// Co-visibility of one base-station pair (for the UI's link map).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairLink {
    /// Samples seeing both (after block rejection).
    pub samples: usize,
    /// Samples agreeing with the chosen relative pose.
    pub agreeing: usize,
}

/// Result of [`initial_estimate`]. Frame: see the module docs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InitialEstimate {
    /// Pose of every linked base station in the raw frame.
    pub world_from_bs: BTreeMap<BsId, Pose>,
    /// Per session sample; `None` = not used.
    pub world_from_cf: Vec<Option<Pose>>,
    /// Everything not used, with the reason.
    pub rejected: Vec<Rejection>,
    /// Angle noise σ used for the thresholds, rad.
    pub angle_noise: f64,
    /// Factor (≥ 1) the tolerances were widened by because the stations
    /// agreed less well than σ predicts (1 = the noise model fitted).
    pub consistency_scale: f64,
    /// Per base-station pair `(low id, high id)`.
    pub links: BTreeMap<(BsId, BsId), PairLink>,
    /// The order in which step 4 placed the stations: `(bs, from)`, where
    /// `from` is the already-placed station whose link (the heaviest by
    /// agreeing samples to any placed station) gave its first pose; `None`
    /// only for the first entry, the root (the origin sample's station with
    /// the most agreeing links). Covers every station of `world_from_bs`
    /// once. Those first poses are then re-averaged over the samples (step
    /// 5), so `world_from_bs` is not the product along the chain. Empty in
    /// estimates serialised before it existed.
    #[serde(default)]
    pub chain: Vec<(BsId, Option<BsId>)>,
    /// Base stations seen together with another station in only one sample:
    /// their mirror ambiguity cannot be resolved by consensus (their pose
    /// follows that sample's best-matching IPPE candidate and may be the
    /// mirror). The UI should ask for more samples where they are visible.
    pub single_sample_bs: Vec<BsId>,
}

impl InitialEstimate {
    /// Number of samples with a pose.
    pub fn kept_samples(&self) -> usize {
        self.world_from_cf.iter().filter(|p| p.is_some()).count()
    }

    /// Whether the (sample, BS) measurement was dropped on its own.
    pub fn is_block_rejected(&self, sample: usize, bs: BsId) -> bool {
        self.rejected.iter().any(|r| r.sample == sample && r.bs == Some(bs))
    }
}

/// One of the two geometries of a single-base-station session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SingleBsCandidate {
    /// The base station.
    pub bs: BsId,
    /// Its pose in the raw frame (the origin sample's cf frame).
    pub world_from_bs: Pose,
    /// Per session sample (`None` = not usable); each sample takes the IPPE
    /// candidate whose deck +Z is closer to the origin deck's +Z (decks are
    /// rarely upside down).
    pub world_from_cf: Vec<Option<Pose>>,
    /// Reprojection RMS of the origin sample's candidate, rad.
    pub origin_reprojection_rms: f64,
}

/// Why no initial estimate could be made. Each variant names the problem.
#[derive(Clone, Debug, PartialEq, Error)]
#[non_exhaustive]
pub enum InitialError {
    /// The session has no origin sample.
    #[error("no origin sample: record one with the deck at the desired world origin")]
    NoOriginSample,
    /// The first origin sample sees fewer than two base stations.
    #[error("the origin sample (#{sample}) sees {} base station(s) {seen:?}; at least 2 are needed", seen.len())]
    OriginTooFewBaseStations {
        /// Sample index.
        sample: usize,
        /// Ids it sees.
        seen: Vec<BsId>,
    },
    /// No x-axis sample.
    #[error("no x-axis sample")]
    NoXAxisSample,
    /// The x-axis sample sees fewer than two base stations.
    #[error("the x-axis sample (#{sample}) sees {} base station(s) {seen:?}; at least 2 are needed", seen.len())]
    XAxisTooFewBaseStations {
        /// Sample index.
        sample: usize,
        /// Ids it sees.
        seen: Vec<BsId>,
    },
    /// No xy-plane sample.
    #[error("no xy-plane sample")]
    NoXyPlaneSample,
    /// No xy-plane sample sees two base stations.
    #[error("no xy-plane sample sees 2 base stations (samples {samples:?})")]
    XyPlaneTooFewBaseStations {
        /// Indices of the xy-plane samples.
        samples: Vec<usize>,
    },
    /// The whole session sees only one base station: use [`single_bs_candidates`].
    #[error("only {} is seen: one station has two candidate geometries (`lhgeo solve` writes both); add a second station to solve normally", crate::describe::station_label(*.bs))]
    SingleBaseStation {
        /// The only id.
        bs: BsId,
    },
    /// [`single_bs_candidates`] was called on a session with several base stations.
    #[error("the session sees base stations {seen:?}, not just one; use the full initial estimate")]
    NotSingleBaseStation {
        /// All ids seen.
        seen: Vec<BsId>,
    },
    /// No base station at all.
    #[error("no sample sees any base station")]
    NoBaseStations,
    /// Groups of base stations that share no sample with the origin's group.
    #[error("base stations {} not linked to the origin's base stations {}", fmt_islands(.islands), labels(.linked))]
    Island {
        /// Each island's ids.
        islands: Vec<Vec<BsId>>,
        /// The group linked to the origin.
        linked: Vec<BsId>,
    },
    /// A mandatory sample could not be used.
    #[error("the {role:?} sample (#{sample}) was rejected: {reason}")]
    ReferenceSampleRejected {
        /// Sample index.
        sample: usize,
        /// Its role.
        role: SampleRole,
        /// Why.
        reason: RejectReason,
    },
    /// The hook of [`initial_estimate_with`] stopped it.
    #[error("the initial estimate was cancelled")]
    Cancelled,
    /// [`InitialSteps::step`] was called after it had returned its result.
    #[error("the initial estimate has already finished")]
    AlreadyFinished,
}

/// "BS 1, BS 2": the numbers users know the stations by (crate::describe).
fn labels(ids: &[BsId]) -> String {
    ids.iter().map(|b| crate::describe::station_label(*b)).collect::<Vec<_>>().join(", ")
}

fn fmt_islands(islands: &[Vec<BsId>]) -> String {
    islands
        .iter()
        .map(|i| format!("{{{}}} form{} an island", labels(i), if i.len() == 1 { "s" } else { "" }))
        .collect::<Vec<_>>()
        .join("; ")
}

// ---------------------------------------------------------------------------
// Internals

/// One usable (sample, BS) measurement.
#[derive(Clone, Debug)]
struct Block {
    bs: BsId,
    /// IPPE candidates as `cf_from_bs` (best first, 1–2).
    cf_from_bs: Cands<Pose>,
    /// IPPE candidates as `bs_from_cf`.
    bs_from_cf: Cands<Pose>,
    /// Predicted rotation / position σ of a candidate (noise model).
    sigma_rot: f64,
    sigma_pos: f64,
    /// Per candidate: z-component of the station's +Z axis in the cf frame
    /// (the upright prior; 0 for all when the prior is off).
    upright: Cands<f64>,
}

/// The 1–2 per-candidate values of a block, stored inline (no heap: the
/// blocks of a sample stay contiguous for the passes over all samples).
/// Derefs to the slice of the first `n`.
#[derive(Clone, Copy, Debug)]
struct Cands<T> {
    v: [T; 2],
    n: usize,
}

impl<T: Copy> Cands<T> {
    /// The first two items of `it` (IPPE gives at most 2 candidates).
    fn collect_from(it: impl IntoIterator<Item = T>, fill: T) -> Self {
        let mut c = Cands { v: [fill; 2], n: 0 };
        for x in it {
            debug_assert!(c.n < 2, "IPPE gives at most 2 candidates");
            if c.n < 2 {
                c.v[c.n] = x;
                c.n += 1;
            }
        }
        c
    }
}

impl<T> std::ops::Deref for Cands<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.v[..self.n]
    }
}

/// Median over samples of the closest normalised distance between two
/// stations' hypotheses when the noise model holds: 0.19–0.25 on the
/// simulator's scenes (A, B, C, outliers, multi-room, 16 BS; n_sigma = 5),
/// so the upper end triggers no widening there. The real 16-BS recording
/// measures 0.49 (widening ×1.9).
const EXPECTED_MEDIAN_CLOSEST: f64 = 0.25;

/// Tolerances of one comparison.
#[derive(Clone, Copy, Debug)]
struct Tol {
    rot: f64,
    pos: f64,
}

struct Ctx<'a> {
    opts: &'a InitialOptions,
    /// Multiplier of all tolerances (1, or `reference_tolerance_factor`).
    scale: f64,
}

impl Ctx<'_> {
    fn tol(&self, sigma_rot_sq: f64, sigma_pos_sq: f64) -> Tol {
        Tol {
            rot: self.scale * (self.opts.n_sigma * sigma_rot_sq.sqrt()).max(self.opts.min_rotation_tolerance),
            pos: self.scale * (self.opts.n_sigma * sigma_pos_sq.sqrt()).max(self.opts.min_position_tolerance),
        }
    }
}

/// Normalised distance of two poses (≤ 1 = agree).
fn ndist(a: &Pose, b: &Pose, tol: Tol) -> f64 {
    let (s, c) = rel_rotation_sc(&a.rotation, &b.rotation);
    let dr = angle_of_sc(s, c) / tol.rot;
    let dp = (a.translation.vector - b.translation.vector).norm() / tol.pos;
    dr.max(dp)
}

/// The rotation angle `2·atan2(s, c)` of [`rel_rotation_sc`]: the same as
/// `UnitQuaternion::angle_to` to rounding, by a series for small angles
/// (crate::residual::atan2_small).
#[inline]
fn angle_of_sc(s: f64, c: f64) -> f64 {
    2.0 * atan2_small(s, c)
}

/// Relative margin of the trig-free bounds below (far above their rounding).
const BOUND_MARGIN: f64 = 1e-9;

/// `(s, c) = (‖v‖, |w|)` of the relative rotation `(w, v) = a.rotation_to(b)`,
/// as `UnitQuaternion::angle_to` computes it: the angle is `2·atan2(s, c)`
/// ([`angle_of_sc`]).
/// Bounds without trig: `2s/√(s² + c²) ≤ angle ≤ 2s/c` (`sin θ ≤ θ ≤ tan θ`
/// for θ = atan2(s, c) ∈ [0, π/2]).
#[inline]
fn rel_rotation_sc(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> (f64, f64) {
    let d = a.rotation_to(b);
    (d.imag().norm(), d.w.abs())
}

/// [`ndist`], or `None` when it is certainly `≥ bound` (then the exact value
/// is not needed: the caller keeps the smallest value below `bound`).
#[inline]
fn ndist_below(a: &Pose, b: &Pose, tol: Tol, bound: f64) -> Option<f64> {
    let dp = (a.translation.vector - b.translation.vector).norm() / tol.pos;
    if dp >= bound {
        return None;
    }
    let (s, c) = rel_rotation_sc(&a.rotation, &b.rotation);
    let lower = 2.0 * s / (s * s + c * c).sqrt() / tol.rot;
    if lower * (1.0 - BOUND_MARGIN) >= bound {
        return None;
    }
    // exactly `ndist`
    let dr = angle_of_sc(s, c) / tol.rot;
    Some(dr.max(dp))
}

/// Weighted robust (Huber IRLS) mean of poses; `w_rot`/`w_pos` are inverse
/// variances; the normalised residual uses them. Empty input → `None`.
fn robust_mean(items: &[(Pose, f64, f64)]) -> Option<Pose> {
    if items.is_empty() {
        return None;
    }
    let mut k = vec![1.0; items.len()];
    let mut mean = items[0].0;
    let mut flip = vec![false; items.len()];
    for _ in 0..5 {
        let reference = mean.rotation;
        let mut q = Vector3::zeros();
        let mut qw = 0.0;
        let mut p = Vector3::zeros();
        let (mut sr, mut sp) = (0.0, 0.0);
        for ((&(pose, wr, wp), &ki), fi) in items.iter().zip(&k).zip(flip.iter_mut()) {
            let mut qi = pose.rotation.into_inner();
            *fi = qi.dot(&reference.into_inner()) < 0.0;
            if *fi {
                qi = -qi;
            }
            q += qi.imag() * wr * ki;
            qw += qi.w * wr * ki;
            sr += wr * ki;
            p += pose.translation.vector * wp * ki;
            sp += wp * ki;
        }
        if !(sr > 0.0 && sp > 0.0) {
            return None;
        }
        let rot = UnitQuaternion::from_quaternion(Quaternion::from_parts(qw / sr, q / sr));
        mean = Pose::from_parts(Translation3::from(p / sp), rot);
        // Huber weights, threshold 2 (normalised residual).
        let mut same = true;
        for (((pose, wr, wp), ki), &fi) in items.iter().zip(k.iter_mut()).zip(&flip) {
            let dp2 = (pose.translation.vector - mean.translation.vector).norm_squared() * wp;
            let (s, c) = rel_rotation_sc(&pose.rotation, &mean.rotation);
            // Certainly z ≤ 2 (angle ≤ 2s/c): the weight is 1 without the trig.
            let upper = 2.0 * s / c;
            let new = if (upper * upper * wr + dp2) * (1.0 + BOUND_MARGIN) <= 4.0 {
                1.0
            } else {
                let z = (angle_of_sc(s, c).powi(2) * wr + dp2).sqrt();
                if z <= 2.0 {
                    1.0
                } else {
                    2.0 / z
                }
            };
            same &= new == *ki && (pose.rotation.into_inner().dot(mean.rotation.as_ref()) < 0.0) == fi;
            *ki = new;
        }
        // Same weights and sign choices: every further iteration would
        // reproduce this mean exactly.
        if same {
            break;
        }
    }
    mean.translation.vector.iter().all(|x| x.is_finite()).then_some(mean)
}

/// RMS distance of the sensors from their centroid (ρ of the noise model).
fn deck_radius(deck: &DeckGeometry) -> f64 {
    let c = deck.sensors.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / 4.0;
    (deck.sensors.iter().map(|p| (p.coords - c).norm_squared()).sum::<f64>() / 4.0).sqrt().max(1e-6)
}

/// Every station some estimation (non-verification) sample sees.
fn estimation_stations(session: &Session) -> BTreeSet<BsId> {
    session
        .samples
        .iter()
        .filter(|s| s.role != SampleRole::Verification)
        .flat_map(|s| s.angles.keys().copied())
        .collect()
}

fn first_of(session: &Session, role: SampleRole) -> Option<usize> {
    session.samples.iter().position(|s| s.role == role)
}

/// Step 1: the typed errors about the mandatory samples.
fn validate(session: &Session, opts: &InitialOptions) -> Result<usize, InitialError> {
    let origin = first_of(session, SampleRole::Origin).ok_or(InitialError::NoOriginSample)?;
    let all = estimation_stations(session);
    match all.len() {
        0 => return Err(InitialError::NoBaseStations),
        1 => return Err(InitialError::SingleBaseStation { bs: *all.iter().next().unwrap_or(&0) }),
        _ => {}
    }
    let seen = |i: usize| session.samples[i].angles.keys().copied().collect::<Vec<_>>();
    if session.samples[origin].angles.len() < 2 {
        return Err(InitialError::OriginTooFewBaseStations { sample: origin, seen: seen(origin) });
    }
    if opts.require_reference_samples {
        let x = first_of(session, SampleRole::XAxis).ok_or(InitialError::NoXAxisSample)?;
        let xs: Vec<usize> =
            (0..session.samples.len()).filter(|&i| session.samples[i].role == SampleRole::XAxis).collect();
        if xs.iter().all(|&i| session.samples[i].angles.len() < 2) {
            return Err(InitialError::XAxisTooFewBaseStations { sample: x, seen: seen(x) });
        }
        let xy: Vec<usize> =
            (0..session.samples.len()).filter(|&i| session.samples[i].role == SampleRole::XyPlane).collect();
        if xy.is_empty() {
            return Err(InitialError::NoXyPlaneSample);
        }
        if xy.iter().all(|&i| session.samples[i].angles.len() < 2) {
            return Err(InitialError::XyPlaneTooFewBaseStations { samples: xy });
        }
    }
    Ok(origin)
}

/// IPPE candidates of every (sample, BS) measurement of one sample.
type RawBlocks = Vec<(BsId, Vec<IppeCandidate>)>;

/// Step 2a, for the samples `range` (appended to `raw`): IPPE per block,
/// degenerate blocks rejected.
fn ippe_samples(
    session: &Session,
    range: std::ops::Range<usize>,
    raw: &mut Vec<RawBlocks>,
    rms_all: &mut Vec<f64>,
    rejected: &mut Vec<Rejection>,
) {
    // The deck's plane frame once per chunk (exactly what every `ippe` call computes).
    let prepared = IppeDeck::new(&session.deck);
    for i in range {
        let s = &session.samples[i];
        let mut v = Vec::new();
        if s.role == SampleRole::Verification {
            raw.push(v);
            continue;
        }
        for (&bs, angles) in &s.angles {
            let c = prepared.as_ref().map(|p| p.ippe(&session.deck, angles)).unwrap_or_default();
            if c.is_empty() {
                rejected.push(Rejection { sample: i, bs: Some(bs), reason: RejectReason::IppeDegenerate });
                continue;
            }
            rms_all.push(c[0].reprojection_rms);
            v.push((bs, c));
        }
        raw.push(v);
    }
}

/// Step 2b: σ from the IPPE residuals, and the blocks that reproject well
/// enough (the others rejected).
fn finish_blocks(
    raw: Vec<RawBlocks>,
    mut rms_all: Vec<f64>,
    opts: &InitialOptions,
    session: &Session,
    rejected: &mut Vec<Rejection>,
) -> (Vec<Vec<Block>>, f64) {
    let rho = deck_radius(&session.deck);
    let sigma = opts.angle_noise.unwrap_or_else(|| {
        rms_all.sort_unstable_by(f64::total_cmp);
        let med = rms_all.get(rms_all.len() / 2).copied().unwrap_or(0.0);
        (med / 0.42).max(opts.min_angle_noise)
    });
    let limit = opts.max_reprojection_sigma * sigma;
    let blocks = raw
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            v.into_iter()
                .filter_map(|(bs, c)| {
                    if c[0].reprojection_rms > limit {
                        rejected.push(Rejection {
                            sample: i,
                            bs: Some(bs),
                            reason: RejectReason::LargeReprojection { rms: c[0].reprojection_rms, limit },
                        });
                        return None;
                    }
                    let d = c[0].bs_from_cf.translation.vector.norm();
                    Some(Block {
                        bs,
                        cf_from_bs: Cands::collect_from(c.iter().map(|k| k.bs_from_cf.inverse()), Pose::identity()),
                        bs_from_cf: Cands::collect_from(c.iter().map(|k| k.bs_from_cf), Pose::identity()),
                        sigma_rot: sigma * d / rho,
                        sigma_pos: sigma * d * d / rho,
                        upright: Cands::collect_from(
                            c.iter().map(|k| {
                                if opts.upright_prior {
                                    (k.bs_from_cf.rotation.inverse() * Vector3::z()).z
                                } else {
                                    0.0
                                }
                            }),
                            0.0,
                        ),
                    })
                })
                .collect()
        })
        .collect();
    (blocks, sigma)
}

/// Relative pose hypothesis of one pair in one sample.
struct PairObs {
    /// `bsi_from_bsj` for the candidate combinations (the first `n`).
    hyps: [Pose; 4],
    /// Upright prior of each combination (sum of both stations').
    upright: [f64; 4],
    n: usize,
    sr2: f64,
    sp2: f64,
}

impl PairObs {
    fn hyps(&self) -> &[Pose] {
        &self.hyps[..self.n]
    }
}

/// Relative margin of the cheap rejection tests in [`Prefilter`]: far above
/// the rounding of either test, so a rejected comparison always has
/// `ndist > 1` exactly.
const PREFILTER_MARGIN: f64 = 1e-6;

/// Cheap conservative test of `ndist(a, b, tol) > 1` (no trig, no sqrt):
/// `rejects` implies `ndist > 1`; otherwise call [`ndist`].
#[derive(Clone, Copy)]
struct Prefilter {
    /// `1 − |⟨q_a, q_b⟩|` above this ⇒ the angle exceeds `tol.rot`
    /// (`1 − cos x ≤ x²/2`, plus a rounding margin).
    max_one_minus_dot: f64,
    /// `‖Δt‖²` above this ⇒ the distance exceeds `tol.pos`.
    max_dist_sq: f64,
}

impl Prefilter {
    /// NaN or infinite tolerances never reject (the exact test decides).
    #[inline]
    fn new(tol: Tol) -> Self {
        let half = 0.5 * tol.rot * (1.0 + PREFILTER_MARGIN);
        let pos = tol.pos * (1.0 + PREFILTER_MARGIN);
        Prefilter { max_one_minus_dot: 0.5 * half * half + 1e-15, max_dist_sq: pos * pos }
    }

    #[inline]
    fn rejects(&self, a: &Pose, b: &Pose) -> bool {
        let d = (a.translation.vector - b.translation.vector).norm_squared();
        if d > self.max_dist_sq {
            return true;
        }
        let dot = a.rotation.as_ref().coords.dot(&b.rotation.as_ref().coords).abs();
        1.0 - dot > self.max_one_minus_dot
    }
}

/// A base-station pair `(low id, high id)`.
type PairKey = (BsId, BsId);
/// Co-visible (sample, block, block) of one pair, in sample order.
type Members = Vec<(u32, u16, u16)>;
/// Consensus relative pose and link of every pair that has one.
type PairMap = BTreeMap<PairKey, (Pose, PairLink)>;
/// `(bs, from)` in placement order ([`InitialEstimate::chain`]).
type PlacementOrder = Vec<(BsId, Option<BsId>)>;

/// Step 3a, for the samples `range`: the co-visible blocks of every pair
/// (the hypotheses are built one pair at a time: bounded memory).
fn add_members(blocks: &[Vec<Block>], range: std::ops::Range<usize>, members_of: &mut BTreeMap<PairKey, Members>) {
    for si in range {
        let sample = &blocks[si];
        for (a, bi) in sample.iter().enumerate() {
            for (b, bj) in sample.iter().enumerate().skip(a + 1) {
                members_of.entry((bi.bs, bj.bs)).or_default().push((si as u32, a as u16, b as u16));
            }
        }
    }
}

/// See [`pair_pose`]: a pair's vote is contested when a hypothesis that
/// disagrees with the count's winner is agreed by at least this fraction of
/// the voters, and the winner by as many (the regression scene
/// `a_pair_vote_the_tolerances_cannot_decide_goes_to_the_upright_prior`: the
/// right relative pose agreed by all samples but one, a wrong one 157° from
/// it by all).
const CONTESTED_FRACTION: f64 = 0.9;

/// Step 3b: consensus relative pose of one co-visible pair (`list`: scratch
/// space kept between pairs).
fn pair_pose(ctx: &Ctx, blocks: &[Vec<Block>], idx: &Members, list: &mut Vec<PairObs>) -> Option<(Pose, PairLink)> {
    list.clear();
    list.extend(idx.iter().map(|&(si, a, b)| {
        let bi = &blocks[si as usize][a as usize];
        let bj = &blocks[si as usize][b as usize];
        let mut o = PairObs { hyps: [Pose::identity(); 4], upright: [0.0; 4], n: 0, sr2: 0.0, sp2: 0.0 };
        for (ci, ui) in bi.cf_from_bs.iter().zip(bi.upright.iter()) {
            for (cj, uj) in bj.cf_from_bs.iter().zip(bj.upright.iter()) {
                o.hyps[o.n] = ci.inverse() * cj;
                o.upright[o.n] = ui + uj;
                o.n += 1;
            }
        }
        let l = o.hyps[0].translation.vector.norm();
        o.sr2 = bi.sigma_rot.powi(2) + bj.sigma_rot.powi(2);
        o.sp2 = bi.sigma_pos.powi(2) + bj.sigma_pos.powi(2) + (bi.sigma_rot * l).powi(2);
        o
    }));
    let mut order: Vec<usize> = (0..list.len()).collect();
    crate::ordered::sort_by(&mut order, |&a, &b| (list[a].sr2 + list[a].sp2).total_cmp(&(list[b].sr2 + list[b].sp2)));
    // Score every seed hypothesis in one pass over the samples (the
    // per-hypothesis sums accumulate in sample order, as one pass per
    // hypothesis would): (count, upright votes, cost).
    let seeds: Vec<usize> = order.iter().take(ctx.opts.max_seeds.max(1)).copied().collect();
    let mut score: Vec<[(usize, f64, f64); 4]> = vec![[(0, 0.0, 0.0); 4]; seeds.len()];
    // The vote runs on at most `max_voters` samples spread evenly over
    // the list (all of them when fewer).
    let stride = list.len().div_ceil(ctx.opts.max_voters.max(1)).max(1);
    for o in list.iter().step_by(stride) {
        for (&s, sc) in seeds.iter().zip(score.iter_mut()) {
            let seed = &list[s];
            let tol = ctx.tol(o.sr2 + seed.sr2, o.sp2 + seed.sp2);
            let pre = Prefilter::new(tol);
            for (h, acc) in seed.hyps().iter().zip(sc.iter_mut()) {
                // Closest combination of `o` (first on ties); only one
                // within the tolerance counts, so skip the rest cheaply.
                let (mut z, mut u) = (f64::INFINITY, 0.0);
                for (g, &ug) in o.hyps().iter().zip(&o.upright) {
                    if pre.rejects(h, g) {
                        continue;
                    }
                    let zg = ndist(h, g, tol);
                    if zg < z {
                        (z, u) = (zg, ug);
                    }
                }
                if z <= 1.0 {
                    acc.0 += 1;
                    acc.2 += z;
                    acc.1 += u;
                }
            }
        }
    }
    // Most agreeing samples; on a tie the more upright explanation;
    // then the tighter one (first in seed order on a full tie).
    let mut best: Option<(usize, f64, f64, Pose, f64, f64)> = None;
    for (&s, sc) in seeds.iter().zip(&score) {
        for (h, &(count, up, cost)) in list[s].hyps().iter().zip(sc) {
            let better = match &best {
                None => true,
                Some((c, u, k, ..)) => {
                    count > *c || (count == *c && (up > *u + 1e-9 || ((up - *u).abs() <= 1e-9 && cost < *k)))
                }
            };
            if better {
                best = Some((count, up, cost, *h, list[s].sr2, list[s].sp2));
            }
        }
    }
    let (count, up, _, mut seed, mut ssr2, mut ssp2) = best?;
    // A vote the tolerances cannot decide: at high noise and long
    // baselines they reach a radian and metres, each sample's four
    // combinations then cover most relative poses, and hypotheses that
    // disagree with each other are agreed by (almost) every sample alike;
    // which has one more sample is chance (an outlier, a sample at the
    // tolerance's edge). Then the upright prior decides, as for a tie: the
    // most upright hypothesis agreed by [`CONTESTED_FRACTION`] of the
    // voters replaces the winner when it is more upright and outside the
    // winner's tolerance (inside it, both are the same relative pose).
    let voters = list.len().div_ceil(stride);
    // (upright votes, count, cost, hypothesis, its σ²s)
    let mut contender: Option<(f64, usize, f64, Pose, f64, f64)> = None;
    for (&s, sc) in seeds.iter().zip(&score) {
        for (h, &(c, u, k)) in list[s].hyps().iter().zip(sc) {
            if (c as f64) < CONTESTED_FRACTION * voters as f64 || u <= up + 1e-9 {
                continue;
            }
            let better = contender.as_ref().is_none_or(|(cu, cc, ck, ..)| {
                u > *cu + 1e-9 || ((u - *cu).abs() <= 1e-9 && (c > *cc || (c == *cc && k < *ck)))
            });
            if better {
                contender = Some((u, c, k, *h, list[s].sr2, list[s].sp2));
            }
        }
    }
    if let Some((.., h, sr2, sp2)) = contender {
        let contested = count as f64 >= CONTESTED_FRACTION * voters as f64
            && ndist(&seed, &h, ctx.tol(ssr2 + sr2, ssp2 + sp2)) > 1.0;
        if contested {
            (seed, ssr2, ssp2) = (h, sr2, sp2);
        }
    }
    let mut members = Vec::new();
    for o in list.iter() {
        let tol = ctx.tol(o.sr2 + ssr2, o.sp2 + ssp2);
        // First closest combination (as `Iterator::min_by`).
        // (A combination that certainly cannot beat the closest so far is skipped.)
        let mut closest: Option<(f64, &Pose)> = None;
        for g in o.hyps() {
            let bound = closest.map_or(f64::INFINITY, |c| c.0);
            let Some(z) = ndist_below(&seed, g, tol, bound) else { continue };
            if closest.is_none_or(|(c, _)| z.total_cmp(&c).is_lt()) {
                closest = Some((z, g));
            }
        }
        if let Some((z, g)) = closest {
            if z <= 1.0 {
                members.push((*g, 1.0 / o.sr2.max(1e-18), 1.0 / o.sp2.max(1e-18)));
            }
        }
    }
    let agreeing = members.len();
    robust_mean(&members).map(|mean| (mean, PairLink { samples: list.len(), agreeing }))
}

/// Step 4: maximum spanning tree from `root`; returns `root_from_bs` of the
/// reachable stations and the order they were placed in (see
/// [`InitialEstimate::chain`]), or the islands.
fn spanning_tree(
    root: BsId,
    all: &BTreeSet<BsId>,
    pairs: &BTreeMap<(BsId, BsId), (Pose, PairLink)>,
) -> Result<(BTreeMap<BsId, Pose>, PlacementOrder), InitialError> {
    let mut known: BTreeMap<BsId, Pose> = BTreeMap::new();
    known.insert(root, Pose::identity());
    let mut chain = vec![(root, None)];
    loop {
        // Heaviest edge from a known to an unknown station (Prim).
        let mut best: Option<(usize, BsId, BsId, Pose)> = None;
        for (&(i, j), (i_from_j, link)) in pairs {
            let cand = match (known.get(&i), known.get(&j)) {
                (Some(r_from_i), None) => Some((j, i, r_from_i * i_from_j)),
                (None, Some(r_from_j)) => Some((i, j, r_from_j * i_from_j.inverse())),
                _ => None,
            };
            if let Some((id, from, pose)) = cand {
                if best.as_ref().is_none_or(|(w, ..)| link.agreeing > *w) {
                    best = Some((link.agreeing, id, from, pose));
                }
            }
        }
        match best {
            Some((_, id, from, pose)) => {
                known.insert(id, pose);
                chain.push((id, Some(from)));
            }
            None => break,
        }
    }
    let missing: BTreeSet<BsId> = all.iter().copied().filter(|b| !known.contains_key(b)).collect_by_insert();
    if missing.is_empty() {
        return Ok((known, chain));
    }
    // Group the missing stations into connected components.
    let mut islands = Vec::new();
    let mut left = missing;
    while let Some(&start) = left.iter().next() {
        let mut comp: BTreeSet<BsId> = [start].into_iter().collect_by_insert();
        let mut grew = true;
        while grew {
            grew = false;
            for &(i, j) in pairs.keys() {
                if comp.contains(&i) != comp.contains(&j) && left.contains(&i) && left.contains(&j) {
                    comp.insert(i);
                    comp.insert(j);
                    grew = true;
                }
            }
        }
        left.retain(|b| !comp.contains(b));
        islands.push(comp.into_iter().collect());
    }
    Err(InitialError::Island { islands, linked: known.keys().copied().collect() })
}

/// Outcome of resolving one sample against known base-station poses.
struct Resolved {
    world_from_cf: Pose,
    /// (block index, candidate index) used.
    used: Vec<(usize, usize)>,
    /// Blocks that disagree, with their normalised distance.
    outliers: Vec<(usize, f64)>,
    /// Smallest normalised distance between two stations' hypotheses.
    closest: f64,
}

/// Step 5a: choose one candidate per BS by consensus on `world_from_cf`.
fn resolve(
    ctx: &Ctx,
    blocks: &[Block],
    world_from_bs: &BTreeMap<BsId, Pose>,
    unsupported: &BTreeSet<BsId>,
) -> Result<Resolved, RejectReason> {
    let all_known: Vec<(usize, &Block, &Pose)> =
        blocks.iter().enumerate().filter_map(|(i, b)| world_from_bs.get(&b.bs).map(|w| (i, b, w))).collect();
    if all_known.len() < 2 {
        return Err(RejectReason::TooFewBaseStations { usable: all_known.len() });
    }
    // Stations whose pose rests on this very sample only would confirm
    // themselves: they do not vote (unless nothing else is left).
    let voters: Vec<(usize, &Block, &Pose)> =
        all_known.iter().copied().filter(|(_, b, _)| !unsupported.contains(&b.bs)).collect();
    let known = if voters.len() >= 2 { voters } else { all_known.clone() };
    let non_voters: Vec<(usize, &Block, &Pose)> =
        all_known.iter().copied().filter(|(i, ..)| !known.iter().any(|(j, ..)| j == i)).collect();
    let hyp = |b: &Block, w: &Pose, k: usize| w * b.bs_from_cf[k];
    // Every voter's hypotheses once: `hyps[start[a]..start[a + 1]]`.
    let mut start = Vec::with_capacity(known.len() + 1);
    let mut hyps = Vec::with_capacity(2 * known.len());
    for &(_, b, w) in &known {
        start.push(hyps.len());
        hyps.extend((0..b.bs_from_cf.len()).map(|k| hyp(b, w, k)));
    }
    start.push(hyps.len());
    // (agreeing blocks, cost, matched (block, candidate) pairs)
    type Vote = (usize, f64, Vec<(usize, usize)>);
    let mut best: Option<Vote> = None;
    let mut closest = f64::INFINITY;
    let mut matches = Vec::with_capacity(known.len());
    for (a, &(bi, b, _)) in known.iter().enumerate() {
        for k in 0..b.bs_from_cf.len() {
            let h = &hyps[start[a] + k];
            matches.clear();
            matches.push((bi, k));
            let mut cost = 0.0;
            for (c, &(oi, o, _)) in known.iter().enumerate() {
                if oi == bi {
                    continue;
                }
                let tol = ctx.tol(b.sigma_rot.powi(2) + o.sigma_rot.powi(2), b.sigma_pos.powi(2) + o.sigma_pos.powi(2));
                // A candidate farther than both 1 and `closest` changes
                // neither the match nor `closest`: skip it cheaply.
                let t = closest.max(1.0);
                let pre = Prefilter::new(Tol { rot: tol.rot * t, pos: tol.pos * t });
                let (mut z, mut kk) = (f64::INFINITY, 0);
                for (j, g) in hyps[start[c]..start[c + 1]].iter().enumerate() {
                    if pre.rejects(h, g) {
                        continue;
                    }
                    let zj = ndist(h, g, tol);
                    if zj < z {
                        (z, kk) = (zj, j);
                    }
                }
                closest = closest.min(z);
                if z <= 1.0 {
                    matches.push((oi, kk));
                    cost += z;
                }
            }
            let n = matches.len();
            let better = match &best {
                None => true,
                Some((c, k, ..)) => n > *c || (n == *c && cost < *k),
            };
            if better {
                best = Some((n, cost, matches.clone()));
            }
        }
    }
    let Some((n, _, matches)) = best else {
        return Err(RejectReason::TooFewBaseStations { usable: 0 });
    };
    if n < 2 {
        return Err(RejectReason::Inconsistent { best_normalised_distance: closest });
    }
    // (hypothesis, rotation weight, position weight) of chosen (block, candidate) pairs
    let weighted = |chosen: &[(usize, usize)]| -> Vec<(Pose, f64, f64)> {
        chosen
            .iter()
            .map(|&(bi, k)| {
                let b = &blocks[bi];
                (
                    hyp(b, &world_from_bs[&b.bs], k),
                    1.0 / b.sigma_rot.powi(2).max(1e-18),
                    1.0 / b.sigma_pos.powi(2).max(1e-18),
                )
            })
            .collect()
    };
    let mut world_from_cf =
        robust_mean(&weighted(&matches)).ok_or(RejectReason::Inconsistent { best_normalised_distance: closest })?;
    // Re-check every block against the mean (its best candidate), so the
    // inlier set does not depend on which hypothesis won the vote.
    let check = |mean: &Pose| -> Vec<(usize, usize, f64)> {
        known
            .iter()
            .map(|&(i, b, w)| {
                let tol = ctx.tol(2.0 * b.sigma_rot.powi(2), 2.0 * b.sigma_pos.powi(2));
                // the first smallest distance (candidates that cannot beat it are skipped)
                let mut best = (i, 0, f64::INFINITY);
                for k in 0..b.bs_from_cf.len() {
                    if let Some(z) = ndist_below(mean, &hyp(b, w, k), tol, best.2) {
                        if z < best.2 {
                            best = (i, k, z);
                        }
                    }
                }
                best
            })
            .collect()
    };
    let mut checked = check(&world_from_cf);
    let inliers: Vec<(usize, usize)> = checked.iter().filter(|c| c.2 <= 1.0).map(|c| (c.0, c.1)).collect();
    // The usual case: the check confirms exactly the vote's matches, and a
    // second mean over the same items would repeat the first.
    let confirmed = inliers.len() == matches.len() && inliers.iter().all(|m| matches.contains(m));
    let used = if confirmed {
        inliers
    } else if inliers.len() >= 2 {
        if let Some(m) = robust_mean(&weighted(&inliers)) {
            world_from_cf = m;
            checked = check(&world_from_cf);
        }
        inliers
    } else {
        matches
    };
    let used_blocks: BTreeSet<usize> = used.iter().map(|m| m.0).collect_by_insert();
    let outliers = checked.iter().filter(|c| !used_blocks.contains(&c.0)).map(|c| (c.0, c.2)).collect();
    // Non-voters follow the sample (this updates their pose in step 5b):
    // nothing else can tell their mirror apart, so the upright prior
    // decides; without it, the candidate closest to their current pose.
    let mut used = used;
    for &(i, b, w) in &non_voters {
        let tol = ctx.tol(2.0 * b.sigma_rot.powi(2), 2.0 * b.sigma_pos.powi(2));
        let k = if ctx.opts.upright_prior {
            (0..b.upright.len()).max_by(|&x, &y| b.upright[x].total_cmp(&b.upright[y])).unwrap_or(0)
        } else {
            (0..b.bs_from_cf.len())
                .min_by(|&x, &y| {
                    ndist(&world_from_cf, &hyp(b, w, x), tol).total_cmp(&ndist(&world_from_cf, &hyp(b, w, y), tol))
                })
                .unwrap_or(0)
        };
        used.push((i, k));
    }
    Ok(Resolved { world_from_cf, used, outliers, closest })
}

/// The initial estimate of the base-station and sample poses. See the module docs.
pub fn initial_estimate(session: &Session, opts: &InitialOptions) -> Result<InitialEstimate, InitialError> {
    initial_estimate_with(session, opts, &mut |_| ControlFlow::Continue(()))
}

/// [`initial_estimate`] with a hook called at every [`Checkpoint`] (after
/// each bounded piece of work, [`InitialSteps`]); `Break` stops it with
/// [`InitialError::Cancelled`] and nothing of the estimate is kept.
pub fn initial_estimate_with(
    session: &Session,
    opts: &InitialOptions,
    hook: &mut dyn FnMut(&Checkpoint) -> ControlFlow<()>,
) -> Result<InitialEstimate, InitialError> {
    let mut steps = InitialSteps::new(session, opts)?;
    loop {
        if let Some(estimate) = steps.step(session, opts)? {
            return Ok(estimate);
        }
        if hook(&steps.checkpoint()).is_break() {
            return Err(InitialError::Cancelled);
        }
    }
}

/// Steps 3–5 with the given tolerances.
struct Chained {
    world_from_bs: BTreeMap<BsId, Pose>,
    resolved: Vec<Option<Result<Resolved, RejectReason>>>,
    pairs: PairMap,
    chain: PlacementOrder,
    single_sample_bs: Vec<BsId>,
}

/// Where one run of steps 3–5 is.
enum ChainWork {
    /// Step 3a: the co-visible blocks of every pair, for samples `next..`.
    Members { next: usize, members_of: BTreeMap<PairKey, Members> },
    /// Step 3b: the pairs still to agree on, and those done.
    Pairs { todo: std::collections::btree_map::IntoIter<PairKey, Members>, pairs: PairMap, list: Vec<PairObs> },
    /// Step 5, after the tree of step 4.
    Resolve(Box<ResolveWork>),
}

impl ChainWork {
    fn start() -> Self {
        ChainWork::Members { next: 0, members_of: BTreeMap::new() }
    }
}

/// Step 5 in progress: pass `pass`, samples `resolved.len()..` still to resolve.
#[derive(Default)]
struct ResolveWork {
    pairs: PairMap,
    /// The spanning tree's placement order (step 4).
    chain: PlacementOrder,
    world_from_bs: BTreeMap<BsId, Pose>,
    /// Per sample: its stations that share no *other* sample with another
    /// station (their pose can only come from this sample).
    unsupported: Vec<BTreeSet<BsId>>,
    single_sample_bs: Vec<BsId>,
    pass: usize,
    resolved: Vec<Option<Result<Resolved, RejectReason>>>,
}

impl ResolveWork {
    /// Step 4 and the set-up of step 5.
    fn new(blocks: &[Vec<Block>], origin: usize, pairs: PairMap) -> Result<Self, InitialError> {
        // Root: the origin's station with the most agreeing links.
        let weight = |b: BsId| {
            pairs.iter().filter(|((i, j), _)| *i == b || *j == b).map(|(_, (_, l))| l.agreeing).sum::<usize>()
        };
        let root = blocks[origin].iter().map(|b| b.bs).max_by_key(|&b| (weight(b), std::cmp::Reverse(b))).unwrap_or(0);
        let all: BTreeSet<BsId> = blocks.iter().flatten().map(|b| b.bs).collect_by_insert();
        let (world_from_bs, chain) = spanning_tree(root, &all, &pairs)?;
        let mut cooccur: BTreeMap<BsId, Vec<usize>> = BTreeMap::new();
        for (i, b) in blocks.iter().enumerate() {
            if b.len() >= 2 {
                for blk in b {
                    cooccur.entry(blk.bs).or_default().push(i);
                }
            }
        }
        let unsupported: Vec<BTreeSet<BsId>> = blocks
            .iter()
            .enumerate()
            .map(|(i, b)| {
                b.iter().map(|k| k.bs).filter(|bs| cooccur.get(bs).is_none_or(|v| v.iter().all(|&j| j == i))).collect()
            })
            .collect();
        let single_sample_bs: Vec<BsId> = cooccur.iter().filter(|(_, v)| v.len() == 1).map(|(&b, _)| b).collect();
        Ok(ResolveWork {
            pairs,
            chain,
            world_from_bs,
            unsupported,
            single_sample_bs,
            pass: 0,
            resolved: Vec::with_capacity(blocks.len()),
        })
    }

    /// Step 5a for sample `i`.
    fn resolve_sample(
        &self,
        ctx: &Ctx,
        ref_ctx: &Ctx,
        session: &Session,
        blocks: &[Vec<Block>],
        i: usize,
    ) -> Option<Result<Resolved, RejectReason>> {
        let (b, uns) = (&blocks[i], &self.unsupported[i]);
        match session.samples[i].role {
            SampleRole::Verification => None,
            SampleRole::Space => Some(resolve(ctx, b, &self.world_from_bs, uns)),
            // Mandatory samples: retry with wider tolerances before giving up.
            _ => Some(
                resolve(ctx, b, &self.world_from_bs, uns).or_else(|_| resolve(ref_ctx, b, &self.world_from_bs, uns)),
            ),
        }
    }

    /// Step 5b: per BS, the average of `world_from_cf · cf_from_bs` over its
    /// resolved samples (this closes loops, unlike one-pass chaining).
    fn average_stations(&mut self, blocks: &[Vec<Block>]) {
        let mut per_bs: BTreeMap<BsId, Vec<(Pose, f64, f64)>> = BTreeMap::new();
        for (i, r) in self.resolved.iter().enumerate() {
            let Some(Ok(r)) = r else { continue };
            for &(bi, k) in &r.used {
                let b = &blocks[i][bi];
                per_bs.entry(b.bs).or_default().push((
                    r.world_from_cf * b.cf_from_bs[k],
                    1.0 / b.sigma_rot.powi(2).max(1e-18),
                    1.0 / b.sigma_pos.powi(2).max(1e-18),
                ));
            }
        }
        for (bs, items) in per_bs {
            if let Some(m) = robust_mean(&items) {
                self.world_from_bs.insert(bs, m);
            }
        }
    }
}

/// One run of steps 3–5 on the blocks, with the tolerances scaled by `scale`.
struct ChainRun {
    blocks: Vec<Vec<Block>>,
    sigma: f64,
    /// 1 for the first run; the consistency scale for the widened one.
    scale: f64,
    widened: bool,
    work: ChainWork,
}

/// Work units of one run of steps 3–5 ([`Checkpoint`]): the samples of
/// step 3a, the (sample, pair) hypotheses of step 3b, the samples of every
/// pass of step 5.
fn chain_units(samples: usize, sample_pairs: usize, opts: &InitialOptions) -> usize {
    samples + sample_pairs + samples * (opts.refinement_passes + 1)
}

/// Station pairs of a sample that sees `n` stations.
fn pairs_of(n: usize) -> usize {
    n * n.saturating_sub(1) / 2
}

impl ChainRun {
    /// One bounded piece of the run; the result once it is complete.
    fn step(
        &mut self,
        session: &Session,
        origin: usize,
        opts: &InitialOptions,
        done: &mut usize,
    ) -> Result<Option<Chained>, InitialError> {
        let ctx = Ctx { opts, scale: self.scale };
        let ref_ctx = Ctx { opts, scale: self.scale * opts.reference_tolerance_factor.max(1.0) };
        let blocks = &self.blocks;
        let n = blocks.len();
        match &mut self.work {
            ChainWork::Members { next, members_of } => {
                let end = (*next + UNITS_PER_STEP).min(n);
                add_members(blocks, *next..end, members_of);
                *done += end - *next;
                *next = end;
                if end == n {
                    let todo = std::mem::take(members_of).into_iter();
                    self.work = ChainWork::Pairs { todo, pairs: BTreeMap::new(), list: Vec::new() };
                }
                Ok(None)
            }
            ChainWork::Pairs { todo, pairs, list } => {
                // whole pairs, at least one, until the step's share is used
                let mut units = 0;
                while units < UNITS_PER_STEP {
                    let Some((key, idx)) = todo.next() else { break };
                    units += idx.len();
                    if let Some(p) = pair_pose(&ctx, blocks, &idx, list) {
                        pairs.insert(key, p);
                    }
                }
                *done += units;
                if todo.len() == 0 {
                    let pairs = std::mem::take(pairs);
                    self.work = ChainWork::Resolve(Box::new(ResolveWork::new(blocks, origin, pairs)?));
                }
                Ok(None)
            }
            ChainWork::Resolve(w) => {
                let start = w.resolved.len();
                let end = (start + UNITS_PER_STEP).min(n);
                for i in start..end {
                    let r = w.resolve_sample(&ctx, &ref_ctx, session, blocks, i);
                    w.resolved.push(r);
                }
                *done += end - start;
                if end < n {
                    return Ok(None);
                }
                if w.pass < opts.refinement_passes {
                    w.average_stations(blocks);
                    w.pass += 1;
                    w.resolved.clear();
                    return Ok(None);
                }
                let ResolveWork { world_from_bs, resolved, pairs, chain, single_sample_bs, .. } =
                    std::mem::take(w.as_mut());
                Ok(Some(Chained { world_from_bs, resolved, pairs, chain, single_sample_bs }))
            }
        }
    }
}

/// The initial estimate as a resumable computation: each
/// [`InitialSteps::step`] does a bounded piece of it (IPPE of a chunk of
/// samples, a few station pairs' consensus, the resolution of a chunk of
/// samples) and the last one returns the [`InitialEstimate`], with the
/// same work in the same order as one uninterrupted run: the pieces change
/// when the caller may act, not the result. For callers that must stay
/// responsive (the web worker) or be able to stop it;
/// [`initial_estimate`] runs it to its end, [`initial_estimate_with`] with
/// a hook.
pub struct InitialSteps {
    origin: usize,
    rejected: Vec<Rejection>,
    work: InitialWork,
    done: usize,
    total: usize,
}

enum InitialWork {
    /// Step 2a: IPPE of samples `raw.len()..`.
    Ippe { raw: Vec<RawBlocks>, rms_all: Vec<f64> },
    /// Steps 3–5, the first run or the widened one.
    Chain(Box<ChainRun>),
    /// The result (or the error) has been returned.
    Finished,
}

impl std::fmt::Debug for InitialSteps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InitialSteps").field("checkpoint", &self.checkpoint()).finish_non_exhaustive()
    }
}

impl InitialSteps {
    /// Step 1 (the typed errors about the mandatory samples); the work
    /// starts with the first [`InitialSteps::step`].
    pub fn new(session: &Session, opts: &InitialOptions) -> Result<Self, InitialError> {
        let origin = validate(session, opts)?;
        let mut rejected = Vec::new();
        for (i, s) in session.samples.iter().enumerate() {
            if s.role == SampleRole::Verification {
                rejected.push(Rejection { sample: i, bs: None, reason: RejectReason::Verification });
            }
        }
        let n = session.samples.len();
        let sample_pairs: usize = session
            .samples
            .iter()
            .filter(|s| s.role != SampleRole::Verification)
            .map(|s| pairs_of(s.angles.len()))
            .sum();
        let runs = if opts.adaptive_tolerance { 2 } else { 1 };
        let total = n + runs * chain_units(n, sample_pairs, opts);
        let work = InitialWork::Ippe { raw: Vec::with_capacity(n), rms_all: Vec::new() };
        Ok(InitialSteps { origin, rejected, work, done: 0, total })
    }

    /// How far it is (a widening run that turns out not to be needed is
    /// skipped: the fraction then jumps to the end).
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint { stage: Stage::InitialEstimate, done: self.done.min(self.total), total: self.total }
    }

    /// One bounded piece of the work: `Ok(None)` while there is more, then
    /// the estimate (or the error) once. `session` and `opts` must be the
    /// ones given to [`InitialSteps::new`]. Stepping on after that returns
    /// [`InitialError::AlreadyFinished`].
    pub fn step(&mut self, session: &Session, opts: &InitialOptions) -> Result<Option<InitialEstimate>, InitialError> {
        let n = session.samples.len();
        match std::mem::replace(&mut self.work, InitialWork::Finished) {
            InitialWork::Ippe { mut raw, mut rms_all } => {
                let start = raw.len().min(n);
                let end = (start + UNITS_PER_STEP).min(n);
                ippe_samples(session, start..end, &mut raw, &mut rms_all, &mut self.rejected);
                self.done += end - start;
                if end < n {
                    self.work = InitialWork::Ippe { raw, rms_all };
                    return Ok(None);
                }
                let (blocks, sigma) = finish_blocks(raw, rms_all, opts, session, &mut self.rejected);
                if blocks[self.origin].len() < 2 {
                    let reason = RejectReason::TooFewBaseStations { usable: blocks[self.origin].len() };
                    return Err(InitialError::ReferenceSampleRejected {
                        sample: self.origin,
                        role: SampleRole::Origin,
                        reason,
                    });
                }
                // the blocks are known now: fewer hypotheses than the angles promised
                let sample_pairs: usize = blocks.iter().map(|b| pairs_of(b.len())).sum();
                let runs = if opts.adaptive_tolerance { 2 } else { 1 };
                self.total = self.total.min(self.done + runs * chain_units(n, sample_pairs, opts));
                let run = ChainRun { blocks, sigma, scale: 1.0, widened: false, work: ChainWork::start() };
                self.work = InitialWork::Chain(Box::new(run));
                Ok(None)
            }
            InitialWork::Chain(mut run) => {
                let Some(chained) = run.step(session, self.origin, opts, &mut self.done)? else {
                    self.work = InitialWork::Chain(run);
                    return Ok(None);
                };
                // Steps 3–5 again with tolerances widened by the measured
                // consistency scale if the data is less consistent than the
                // noise model.
                if opts.adaptive_tolerance && !run.widened {
                    if let Some(scale) = consistency_scale(&chained, opts) {
                        run.scale = scale;
                        run.widened = true;
                        run.work = ChainWork::start();
                        self.work = InitialWork::Chain(run);
                        return Ok(None);
                    }
                }
                self.total = self.done;
                let rejected = std::mem::take(&mut self.rejected);
                finish(session, self.origin, opts, *run, chained, rejected).map(Some)
            }
            InitialWork::Finished => Err(InitialError::AlreadyFinished),
        }
    }
}

/// The factor (> 1.05) by which the tolerances are widened when the
/// stations agree less well than the noise model predicts; None if they
/// agree as predicted.
fn consistency_scale(chained: &Chained, opts: &InitialOptions) -> Option<f64> {
    let mut z: Vec<f64> = chained
        .resolved
        .iter()
        .filter_map(|r| match r {
            Some(Ok(r)) => Some(r.closest),
            Some(Err(RejectReason::Inconsistent { best_normalised_distance })) => Some(*best_normalised_distance),
            _ => None,
        })
        .filter(|z| z.is_finite())
        .collect();
    z.sort_unstable_by(f64::total_cmp);
    let median = *z.get(z.len() / 2)?;
    let scale = (median / EXPECTED_MEDIAN_CLOSEST).clamp(1.0, opts.max_tolerance_scale.max(1.0));
    (scale > 1.05).then_some(scale)
}

/// Step 6: the origin sample's cf frame becomes the world frame; the
/// rejections are collected.
fn finish(
    session: &Session,
    origin: usize,
    opts: &InitialOptions,
    run: ChainRun,
    chained: Chained,
    mut rejected: Vec<Rejection>,
) -> Result<InitialEstimate, InitialError> {
    let ChainRun { blocks, sigma, scale: consistency_scale, .. } = run;
    let Chained { world_from_bs, resolved, pairs, chain, single_sample_bs } = chained;
    let origin_pose = match &resolved[origin] {
        Some(Ok(r)) => r.world_from_cf,
        Some(Err(reason)) => {
            return Err(InitialError::ReferenceSampleRejected {
                sample: origin,
                role: SampleRole::Origin,
                reason: reason.clone(),
            })
        }
        None => return Err(InitialError::NoOriginSample),
    };
    let cf0_from_world = origin_pose.inverse();
    let world_from_bs: BTreeMap<BsId, Pose> =
        world_from_bs.into_iter().map(|(b, p)| (b, cf0_from_world * p)).collect_by_insert();
    let mut world_from_cf = vec![None; session.samples.len()];
    for (i, r) in resolved.into_iter().enumerate() {
        match r {
            None => {}
            Some(Ok(r)) => {
                world_from_cf[i] = Some(if i == origin { Pose::identity() } else { cf0_from_world * r.world_from_cf });
                for (bi, z) in r.outliers {
                    rejected.push(Rejection {
                        sample: i,
                        bs: Some(blocks[i][bi].bs),
                        reason: RejectReason::DisagreesWithSample { normalised_distance: z },
                    });
                }
            }
            Some(Err(reason)) => rejected.push(Rejection { sample: i, bs: None, reason }),
        }
    }
    if opts.require_reference_samples {
        for role in [SampleRole::XAxis, SampleRole::XyPlane] {
            let idx: Vec<usize> = (0..session.samples.len()).filter(|&i| session.samples[i].role == role).collect();
            if !idx.is_empty() && idx.iter().all(|&i| world_from_cf[i].is_none()) {
                let reason = rejected
                    .iter()
                    .find(|r| r.sample == idx[0] && r.bs.is_none())
                    .map(|r| r.reason.clone())
                    .unwrap_or(RejectReason::TooFewBaseStations { usable: 0 });
                return Err(InitialError::ReferenceSampleRejected { sample: idx[0], role, reason });
            }
        }
    }
    crate::ordered::sort_by_key(&mut rejected, |r| (r.sample, r.bs));
    let links = pairs.into_iter().map(|(k, (_, l))| (k, l)).collect();
    Ok(InitialEstimate {
        world_from_bs,
        world_from_cf,
        rejected,
        angle_noise: sigma,
        consistency_scale,
        links,
        chain,
        single_sample_bs,
    })
}

/// Both geometries of a session that sees only one base station (the
/// planar mirror ambiguity cannot be resolved without a second one). The
/// frame is the origin sample's cf frame. Order: the more plausible first —
/// the one whose station +Z points more upwards in the (flat) origin deck's
/// frame (stations are mounted upright), ties by origin reprojection RMS;
/// the UI should still let the user pick.
/// Errors: no origin sample, no base station, more than one base station
/// ([`InitialError::NotSingleBaseStation`]: use [`initial_estimate`]), the
/// origin does not see the station, or its angles are degenerate.
pub fn single_bs_candidates(session: &Session) -> Result<Vec<SingleBsCandidate>, InitialError> {
    let origin = first_of(session, SampleRole::Origin).ok_or(InitialError::NoOriginSample)?;
    let all = estimation_stations(session);
    let bs = match all.len() {
        0 => return Err(InitialError::NoBaseStations),
        1 => *all.iter().next().unwrap_or(&0),
        _ => return Err(InitialError::NotSingleBaseStation { seen: all.into_iter().collect() }),
    };
    let seen: Vec<BsId> = session.samples[origin].angles.keys().copied().collect();
    let Some(origin_angles) = session.samples[origin].angles.get(&bs) else {
        return Err(InitialError::OriginTooFewBaseStations { sample: origin, seen });
    };
    let origin_c = ippe(&session.deck, origin_angles);
    if origin_c.is_empty() {
        return Err(InitialError::ReferenceSampleRejected {
            sample: origin,
            role: SampleRole::Origin,
            reason: RejectReason::IppeDegenerate,
        });
    }
    let mut out = Vec::new();
    for c in &origin_c {
        let world_from_bs = c.bs_from_cf.inverse();
        let world_from_cf = session
            .samples
            .iter()
            .enumerate()
            .map(|(i, s)| {
                if i == origin {
                    return Some(Pose::identity());
                }
                if s.role == SampleRole::Verification {
                    return None;
                }
                let a = s.angles.get(&bs)?;
                ippe(&session.deck, a)
                    .into_iter()
                    .map(|k| world_from_bs * k.bs_from_cf)
                    .max_by(|p, q| (p.rotation * Vector3::z()).z.total_cmp(&(q.rotation * Vector3::z()).z))
            })
            .collect();
        out.push(SingleBsCandidate { bs, world_from_bs, world_from_cf, origin_reprojection_rms: c.reprojection_rms });
    }
    let up = |c: &SingleBsCandidate| (c.world_from_bs.rotation * Vector3::z()).z;
    crate::ordered::sort_by(&mut out, |a, b| {
        up(b).total_cmp(&up(a)).then(a.origin_reprojection_rms.total_cmp(&b.origin_reprojection_rms))
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The trig-free rotation distance is `angle_to` to rounding, and the
    /// bounds of `ndist_below` / `robust_mean` hold.
    #[test]
    fn rotation_distance_and_bounds() {
        let mut x: u64 = 0x2545_f491_4f6c_dd1d;
        let mut rnd = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for i in 0..20000 {
            let a = UnitQuaternion::from_euler_angles(6.0 * rnd(), 3.0 * rnd(), 6.0 * rnd());
            let size = [1e-6, 1e-3, 0.04, 0.5, 3.0][i % 5];
            let b = a * UnitQuaternion::from_scaled_axis(Vector3::new(rnd(), rnd(), rnd()) * size);
            let exact = a.angle_to(&b);
            let (s, c) = rel_rotation_sc(&a, &b);
            let fast = angle_of_sc(s, c);
            assert!((exact - fast).abs() <= 1e-15 * (1.0 + exact), "{exact} vs {fast}");
            let lower = 2.0 * s / (s * s + c * c).sqrt();
            let upper = 2.0 * s / c;
            assert!(
                lower * (1.0 - BOUND_MARGIN) <= fast && fast <= upper * (1.0 + BOUND_MARGIN),
                "{lower} {fast} {upper}"
            );
        }
    }
}
