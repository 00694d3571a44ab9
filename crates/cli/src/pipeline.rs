//! Glue between the two halves of the geometry crate: the estimation
//! pipeline (`estimate`) is driven from the initial estimate of
//! `lhgeo_geometry::initial`, passed in as an `InitialGuess`. (The pipeline's
//! own hook for the initial estimate is not wired in this build; once it is,
//! this module reduces to a call of `estimate::estimate`.)

use std::ops::ControlFlow;

use lhgeo_geometry::estimate::{
    drive, EstimateError, EstimateOptions, Estimator, InitialGuess, Progress, RejectReason, RejectedSample, Solution,
};
use lhgeo_geometry::initial::{initial_estimate, InitialError, InitialOptions, RejectReason as InitialReject};
use lhgeo_geometry::Session;

/// Why the pipeline could not run.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The initial estimate refused the session.
    #[error("initial estimate: {0}")]
    Initial(#[from] InitialError),
    /// The pipeline refused the session.
    #[error(transparent)]
    Estimate(#[from] EstimateError),
}

/// The initial estimate as the pipeline's `InitialGuess` (samples the
/// initial estimate dropped as a whole become rejected samples).
pub fn initial_guess(session: &Session) -> Result<InitialGuess, PipelineError> {
    let init = initial_estimate(session, &InitialOptions::default())?;
    let rejected = init
        .rejected
        .iter()
        .filter(|r| r.bs.is_none() && !matches!(r.reason, InitialReject::Verification))
        .map(|r| RejectedSample {
            session_index: r.sample,
            reason: match r.reason {
                InitialReject::TooFewBaseStations { usable } => RejectReason::TooFewBaseStations { have: usable, need: 2 },
                _ => RejectReason::Ambiguous,
            },
        })
        .collect();
    Ok(InitialGuess { world_from_bs: init.world_from_bs, world_from_cf: init.world_from_cf, rejected })
}

/// Initial estimate, robust refinement, alignment, diagnostics.
pub fn solve(
    session: &Session,
    options: &EstimateOptions,
    progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Solution, PipelineError> {
    let guess = initial_guess(session)?;
    let mut e = Estimator::with_initial(session.clone(), options.clone(), guess)?;
    drive(&mut e, progress)?;
    Ok(e.into_solution()?)
}
