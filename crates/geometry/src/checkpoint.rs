//! Cooperative checkpoints of the computations that used to run in one
//! piece: the initial estimate (crate::initial) and the diagnostics
//! (crate::diagnostics).
//!
//! Each of them is a resumable state machine whose `step` does a bounded
//! amount of work (a chunk of samples, a few station pairs) and says how far
//! it is. A caller that must stay responsive — the web worker, which only
//! sees a Cancel message between two of its slices — steps it itself; a
//! caller that runs it in one go passes a hook, called at every checkpoint,
//! that may stop it (`ControlFlow::Break`), as `estimate::drive` does for the
//! refinement. A stopped computation returns a typed "cancelled" error and
//! drops what it had built: nothing half-made reaches the caller.

use serde::{Deserialize, Serialize};

use crate::estimate::Stage;

/// How far a stepped computation is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// What is running.
    pub stage: Stage,
    /// Work units done (samples, or sample pairs of a station pair).
    pub done: usize,
    /// Work units expected in all: an upper bound known so far, which only
    /// shrinks, so `done / total` never goes back.
    pub total: usize,
}

impl Checkpoint {
    /// `done / total` in [0, 1].
    pub fn fraction(&self) -> f64 {
        if self.total == 0 {
            1.0
        } else {
            (self.done as f64 / self.total as f64).min(1.0)
        }
    }
}

/// Work units per step: about a millisecond of initial estimate or
/// diagnostics (IPPE of a few hundred deck poses, the crossing beams of a
/// few hundred samples) on the 2-core test machine, natively.
pub(crate) const UNITS_PER_STEP: usize = 256;

/// A hook stopped the computation; nothing of it was kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("cancelled")]
pub struct Cancelled;
