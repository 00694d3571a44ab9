//! A "lesson": what the solver did on one session, recorded step by step
//! for the page's teaching mode (the 3D view draws each step).
//!
//! [`record`] runs the normal pipeline ([`Estimator`], stepped to its end as
//! [`crate::estimate::estimate`] does) and watches it; the [`Solution`] it
//! returns is the one `estimate` gives for the same inputs (only the
//! wall-clock [`crate::estimate::Timings`] differ). The lesson has four parts:
//!
//! 1. [`MirrorStep`]: the planar mirror ambiguity of IPPE on one sample.
//! 2. [`ChainStep`]s: the order in which the initial estimate placed the
//!    stations over the co-visibility graph (crate::initial, step 4).
//! 3. [`LmIteration`]s: the refinement, iteration by iteration.
//! 4. [`AlignmentStep`]: raw frame → world frame and scale.
//!
//! ## Frames
//! Every pose is `world_from_bs` / `world_from_cf` in the **final** world
//! frame (the solution's), so that all steps draw in one frame: a raw-frame
//! pose `raw_from_x` (the initial estimate and the refinement work in the
//! raw frame, the origin sample's deck frame, crate::estimate) is shown as
//! `Solution::alignment.pose(raw_from_x)`, i.e. `s · (world_from_raw ·
//! raw_from_x)` for the translation, `world_from_raw`'s rotation times the
//! pose's. Only [`AlignmentStep::raw_from_bs`] stays raw. Metres, radians
//! unless a name says `_deg`.
//!
//! The initial estimate is run here once (crate::initial) and handed to the
//! estimator as its initial guess ([`Estimator::with_initial`]): that is the
//! path the estimator takes itself after its own initial estimate, and it
//! keeps the chaining order that the guess does not carry.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::estimate::{EstimateError, EstimateOptions, Estimator, Solution, Stage};
use crate::initial::{initial_estimate, InitialEstimate};
use crate::ordered::CollectByInsert;
use crate::types::{BsId, Pose, Session};

/// At most this many [`LmIteration`]s are kept by [`record`]: the first
/// `MAX_ITERATIONS − 1` and the last one (the final state, which always
/// matches the solution); [`Lesson::omitted_iterations`] counts those left
/// out between. Default options stop each round at 100 iterations, and the
/// simulator's scene A takes 7 in all (10 records); the bound keeps a
/// lesson small for the page whatever the options ([`record_bounded`] for
/// another bound).
pub const MAX_ITERATIONS: usize = 200;

/// One recorded solve (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lesson {
    /// The mirror ambiguity of one sample (None only when no solved sample
    /// sees two estimated stations).
    pub mirror: Option<MirrorStep>,
    /// The initial estimate's chaining, in placement order; the first entry
    /// is the root.
    pub chain: Vec<ChainStep>,
    /// The refinement: the start, then one record after every pipeline
    /// step of the refining stage.
    pub iterations: Vec<LmIteration>,
    /// Records left out just before the last one ([`MAX_ITERATIONS`]).
    pub omitted_iterations: usize,
    /// The alignment into the world frame.
    pub alignment: AlignmentStep,
}

/// Both IPPE candidates of one sample's stations, placed in the world
/// frame by that sample's final deck pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MirrorStep {
    /// Index into `Session::samples`: the origin sample if it sees two
    /// estimated stations, else the solved sample that sees the most.
    pub session_index: usize,
    /// Its final `world_from_cf`.
    pub world_from_cf: Pose,
    /// Each estimated station it sees, by id (one whose angles IPPE finds
    /// no candidate for is left out).
    pub stations: Vec<MirrorStation>,
}

/// One station of the [`MirrorStep`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MirrorStation {
    /// The station.
    pub bs: BsId,
    /// IPPE's candidates (1 or 2, smallest reprojection RMS first).
    pub candidates: Vec<MirrorCandidate>,
    /// Index into `candidates` of the one nearest (by position) the solved
    /// station: the one the solver ended up near.
    pub chosen: usize,
    /// How the initial estimate told the candidates apart.
    pub resolved_by: MirrorResolution,
}

/// One IPPE candidate as a station pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MirrorCandidate {
    /// `world_from_cf · cf_from_bs`, with `world_from_cf` the sample's final
    /// pose and `cf_from_bs` the inverse of the candidate's `bs_from_cf`
    /// (composed in the raw frame, then mapped: module docs).
    pub world_from_bs: Pose,
    /// RMS over the 8 angles of (reprojected − measured), rad.
    pub reprojection_rms_rad: f64,
    /// Distance of its position from the solved station's, m.
    pub distance_to_solution_m: f64,
}

/// How crate::initial decided between the two IPPE candidates of a
/// (sample, station) observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MirrorResolution {
    /// The sample's stations voted: the candidate that puts the deck where
    /// the other stations' candidates put it wins (initial step 5), and the
    /// station's pose rests on a consensus over the samples it shares with
    /// another station. The numbers are those of the chain link that placed
    /// it (for the root: of the link that placed the first station from
    /// it): `agreeing_samples` of the `linked_samples` that see both agreed
    /// on their relative pose.
    Consensus { agreeing_samples: usize, linked_samples: usize },
    /// The station is seen together with another one in a single sample
    /// (`InitialEstimate::single_sample_bs`): no consensus exists; the
    /// upright prior (station +Z along deck +Z) decided, so it may be the
    /// mirror.
    SingleSample,
    /// IPPE found one candidate only (the other puts the deck behind the
    /// station): nothing to resolve.
    Unambiguous,
    /// The initial estimate did not use this observation (it reprojected
    /// badly or disagreed with the sample); the refinement placed the
    /// station from the other samples.
    NotUsed,
}

/// One station placed by the initial estimate's spanning tree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChainStep {
    /// The station placed.
    pub bs: BsId,
    /// The already-placed station it was chained from; None for the root.
    pub from: Option<BsId>,
    /// Samples that see both `from` and `bs` (0 for the root).
    pub shared_samples: usize,
    /// Of those, the samples that agreed on their relative pose (the link's
    /// weight in the tree).
    pub agreeing_samples: usize,
    /// The initial estimate's pose of the station (after its averaging over
    /// the samples, crate::initial step 5), in the world frame.
    pub world_from_bs: Pose,
}

/// What a recorded refinement step was.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IterationKind {
    /// Before the first LM iteration (the initial estimate, the first
    /// round's loss).
    Start,
    /// One LM iteration.
    Step,
    /// A round ended and the pipeline changed the cost function (robust
    /// scale or loss, rejected or re-admitted observations, weights, the
    /// motion model): the cost is the new function's and not comparable
    /// with the records before.
    Restart,
    /// The refinement ended (nothing changed).
    End,
}

/// The refinement after one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LmIteration {
    /// What the step was.
    pub kind: IterationKind,
    /// LM iterations so far over all rounds (trial steps included, as
    /// `Progress::iteration`).
    pub iteration: usize,
    /// Robust round (0-based; the final least-squares round counts too).
    pub round: usize,
    /// Cost Σρ of the current (best) state, in the current round's loss.
    pub cost: f64,
    /// Damping λ after the iteration (Step only).
    pub lambda: Option<f64>,
    /// Largest component of the last accepted step, rad or raw-frame m
    /// (Step only).
    pub step_max: Option<f64>,
    /// The iteration's trial step was accepted (false for the other kinds).
    pub accepted: bool,
    /// Every station being refined, in the world frame.
    pub world_from_bs: BTreeMap<BsId, Pose>,
}

/// Raw frame → world frame (crate::align).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlignmentStep {
    /// The stations as the refinement left them, in the raw frame (the
    /// origin sample's deck frame, the scale the deck geometry gives).
    pub raw_from_bs: BTreeMap<BsId, Pose>,
    /// After the alignment: `Solution::world_from_bs`.
    pub world_from_bs: BTreeMap<BsId, Pose>,
    /// The rigid part, applied first (translation in raw units).
    pub world_from_raw: Pose,
    /// The uniform scale applied after it (reference distance / the raw
    /// distance of the x-axis sample from the origin).
    pub scale: f64,
    /// Rotation angle of `world_from_raw`, degrees.
    pub rotation_deg: f64,
    /// Translation of `world_from_raw`, raw units (× `scale` for metres).
    pub translation: [f64; 3],
}

/// A refinement record before the final alignment is known.
struct RawIteration {
    kind: IterationKind,
    iteration: usize,
    round: usize,
    cost: f64,
    lambda: Option<f64>,
    step_max: Option<f64>,
    accepted: bool,
    raw_from_bs: Vec<(BsId, Pose)>,
}

fn raw_stations(e: &Estimator) -> Vec<(BsId, Pose)> {
    e.refiner()
        .map(|r| r.problem().bs_ids().iter().copied().zip(r.state().world_from_bs.iter().copied()).collect())
        .unwrap_or_default()
}

/// Run the pipeline on `session` and record it (module docs), keeping at
/// most [`MAX_ITERATIONS`] refinement records. Errors are those of
/// [`crate::estimate::estimate`].
pub fn record(session: &Session, options: &EstimateOptions) -> Result<(Solution, Lesson), EstimateError> {
    record_bounded(session, options, MAX_ITERATIONS)
}

/// [`record`] keeping at most `max_iterations` (≥ 1) refinement records:
/// the first `max_iterations − 1` and the last.
pub fn record_bounded(
    session: &Session,
    options: &EstimateOptions,
    max_iterations: usize,
) -> Result<(Solution, Lesson), EstimateError> {
    let max_iterations = max_iterations.max(1);
    // the estimator's own checks first, so that bad input fails as in `estimate`
    drop(Estimator::new(session.clone(), options.clone())?);
    let initial = initial_estimate(session, &options.initial)?;
    let mut e = Estimator::with_initial(session.clone(), options.clone(), initial.clone().into())?;

    let mut kept: Vec<RawIteration> = Vec::new();
    let mut last: Option<RawIteration> = None;
    let mut omitted = 0;
    let mut keep = |it: RawIteration| {
        if kept.len() + 1 < max_iterations {
            kept.push(it);
        } else if last.replace(it).is_some() {
            omitted += 1;
        }
    };
    while !e.is_done() {
        let p = e.step()?;
        let Some(cost) = p.cost else { continue };
        let (kind, info) = match (p.stage, e.last_step()) {
            // the step that started the refinement
            (Stage::InitialEstimate, _) => (IterationKind::Start, None),
            (Stage::Refining, Some(info)) => (IterationKind::Step, Some(info)),
            // no LM iteration: a round ended; the refinement goes on only if
            // the pipeline cleared the termination for a new round
            (Stage::Refining, None) if e.refiner().is_some_and(|r| r.termination().is_none()) => {
                (IterationKind::Restart, None)
            }
            (Stage::Refining, None) => (IterationKind::End, None),
            _ => continue,
        };
        keep(RawIteration {
            kind,
            iteration: p.iteration,
            round: p.round,
            cost,
            lambda: info.map(|i| i.lambda),
            step_max: info.map(|i| i.step_max),
            accepted: info.is_some_and(|i| i.accepted),
            raw_from_bs: raw_stations(&e),
        });
    }
    kept.extend(last);
    let raw_from_bs: BTreeMap<BsId, Pose> = raw_stations(&e).into_iter().collect_by_insert();
    let solution = e.into_solution()?;
    let al = solution.alignment;

    let iterations = kept
        .into_iter()
        .map(|r| LmIteration {
            kind: r.kind,
            iteration: r.iteration,
            round: r.round,
            cost: r.cost,
            lambda: r.lambda,
            step_max: r.step_max,
            accepted: r.accepted,
            world_from_bs: r.raw_from_bs.iter().map(|(b, p)| (*b, al.pose(p))).collect_by_insert(),
        })
        .collect();
    let chain = chain_steps(&initial, &solution);
    let mirror = mirror_step(session, &initial, &solution, &chain);
    let t = al.world_from_raw.translation.vector;
    let alignment = AlignmentStep {
        raw_from_bs,
        world_from_bs: solution.world_from_bs.clone(),
        world_from_raw: al.world_from_raw,
        scale: al.scale,
        rotation_deg: al.world_from_raw.rotation.angle().to_degrees(),
        translation: [t.x, t.y, t.z],
    };
    let lesson = Lesson { mirror, chain, iterations, omitted_iterations: omitted, alignment };
    Ok((solution, lesson))
}

fn link_of(initial: &InitialEstimate, a: BsId, b: BsId) -> (usize, usize) {
    initial.links.get(&(a.min(b), a.max(b))).map(|l| (l.samples, l.agreeing)).unwrap_or((0, 0))
}

fn chain_steps(initial: &InitialEstimate, solution: &Solution) -> Vec<ChainStep> {
    let al = solution.alignment;
    initial
        .chain
        .iter()
        .filter_map(|&(bs, from)| {
            let raw = initial.world_from_bs.get(&bs)?;
            let (shared_samples, agreeing_samples) = from.map(|f| link_of(initial, f, bs)).unwrap_or((0, 0));
            Some(ChainStep { bs, from, shared_samples, agreeing_samples, world_from_bs: al.pose(raw) })
        })
        .collect()
}

fn mirror_step(
    session: &Session,
    initial: &InitialEstimate,
    solution: &Solution,
    chain: &[ChainStep],
) -> Option<MirrorStep> {
    let estimated = |i: usize| {
        session.samples.get(i).map_or(0, |s| s.angles.keys().filter(|b| solution.world_from_bs.contains_key(b)).count())
    };
    let origin = session.samples.iter().position(|s| s.role == crate::types::SampleRole::Origin);
    let session_index = match origin.filter(|&o| estimated(o) >= 2 && solution.world_from_cf.contains_key(&o)) {
        Some(o) => o,
        // the first of the samples seeing the most
        None => {
            solution.world_from_cf.keys().copied().rev().max_by_key(|&i| estimated(i)).filter(|&i| estimated(i) >= 2)?
        }
    };
    let al = solution.alignment;
    let world_from_cf = solution.world_from_cf[&session_index];
    let raw_from_cf = al.raw_pose(&world_from_cf);
    let stations = session.samples[session_index]
        .angles
        .iter()
        .filter_map(|(&bs, angles)| {
            let solved = solution.world_from_bs.get(&bs)?;
            let candidates: Vec<MirrorCandidate> = crate::ippe::ippe(&session.deck, angles)
                .iter()
                .map(|c| {
                    let world_from_bs = al.pose(&(raw_from_cf * c.bs_from_cf.inverse()));
                    MirrorCandidate {
                        world_from_bs,
                        reprojection_rms_rad: c.reprojection_rms,
                        distance_to_solution_m: (world_from_bs.translation.vector - solved.translation.vector).norm(),
                    }
                })
                .collect();
            let chosen = (0..candidates.len()).min_by(|&a, &b| {
                candidates[a].distance_to_solution_m.total_cmp(&candidates[b].distance_to_solution_m)
            })?;
            let resolved_by = if initial.is_block_rejected(session_index, bs)
                || initial.world_from_cf.get(session_index).is_none_or(|p| p.is_none())
            {
                MirrorResolution::NotUsed
            } else if candidates.len() < 2 {
                MirrorResolution::Unambiguous
            } else if initial.single_sample_bs.contains(&bs) {
                MirrorResolution::SingleSample
            } else {
                let link = chain.iter().find(|c| c.bs == bs).and_then(|c| match c.from {
                    Some(_) => Some(c),
                    None => chain.iter().find(|d| d.from == Some(bs)),
                });
                let (agreeing_samples, linked_samples) =
                    link.map_or((0, 0), |c| (c.agreeing_samples, c.shared_samples));
                MirrorResolution::Consensus { agreeing_samples, linked_samples }
            };
            Some(MirrorStation { bs, candidates, chosen, resolved_by })
        })
        .collect();
    Some(MirrorStep { session_index, world_from_cf, stations })
}
