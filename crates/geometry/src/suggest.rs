//! What to sample next: the predicted effect of one more sample on every
//! station's position uncertainty.
//!
//! ## Method
//! At the solution, the stations' Schur-reduced information is
//! `S = U − Σ_c W_c V_c⁻¹ W_cᵀ` (crate::refine, raw frame, gauge: the
//! origin deck). A space sample at a candidate deck pose `P` seen by the
//! stations `V` adds, with the 8×6 Jacobians `J_b`, `J_c` of its angles at
//! their noise-free prediction (the information does not depend on the
//! measured values) and its own pose eliminated:
//! ```text
//! U_P,b = J_bᵀJ_b,  W_P,b = J_bᵀJ_c,  V_P = Σ_b J_cᵀJ_c        (b ∈ V)
//! S' = S + U_P − W_P V_P⁻¹ W_Pᵀ
//! ```
//! The covariance with `S'` in place of `S` (the reference samples' blocks
//! unchanged: the sample is not one of them) goes through the alignment
//! exactly as the diagnostics' does (crate::diagnostics::world_bs_covariance),
//! so `position_sigma_now_m` is the diagnostics' `position_sigma_m` and
//! `position_sigma_after_m` what it would be with the sample: the
//! linearised prediction of a new noise-free sample at `P` (the test
//! `the_prediction_is_the_covariance_with_the_sample_added` checks it against
//! the problem with that sample added). What a space sample cannot change —
//! the frame's own uncertainty from the origin, x-axis and floor samples —
//! stays in both. Candidates come from the caller (e.g. a grid over the
//! room); which stations see them, from a [`Visibility`] model and the
//! solved geometry.
//!
//! ## Use
//! ```text
//! let mut est = Estimator::new(session, options)?;  … step until done …
//! let ranked = est.suggest_samples(&grid, &Visibility::default())?;   // best first
//! ```

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::sim::Visibility;
use crate::types::{BsId, Pose};

/// The predicted effect of one more sample at a candidate pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleSuggestion {
    /// The candidate deck pose, world frame.
    pub world_from_cf: Pose,
    /// The stations that would see it.
    pub visible: Vec<BsId>,
    /// √trace of each free station's world-frame position covariance now
    /// (the diagnostics' `position_sigma_m`), m.
    pub position_sigma_now_m: BTreeMap<BsId, f64>,
    /// The same after adding the sample, m.
    pub position_sigma_after_m: BTreeMap<BsId, f64>,
}

impl SampleSuggestion {
    /// The largest σ over the stations after the sample, m (what ranks
    /// candidates: the weakest station is what a user fixes first).
    pub fn worst_after_m(&self) -> f64 {
        self.position_sigma_after_m.values().copied().fold(0.0, f64::max)
    }

    /// Σ over the stations of the variance removed, m².
    pub fn variance_removed_m2(&self) -> f64 {
        self.position_sigma_now_m
            .iter()
            .map(|(b, now)| now * now - self.position_sigma_after_m.get(b).map_or(now * now, |a| a * a))
            .sum()
    }
}

/// Rank suggestions: the smallest worst-station σ after the sample first,
/// then the most variance removed.
pub fn rank(suggestions: &mut [SampleSuggestion]) {
    crate::ordered::sort_by(suggestions, |a, b| {
        a.worst_after_m()
            .total_cmp(&b.worst_after_m())
            .then_with(|| b.variance_removed_m2().total_cmp(&a.variance_removed_m2()))
    });
}

/// The stations of `world_from_bs` that see a deck at `world_from_cf`.
pub fn visible_stations(
    world_from_bs: &BTreeMap<BsId, Pose>,
    world_from_cf: &Pose,
    visibility: &Visibility,
) -> Vec<BsId> {
    world_from_bs.iter().filter(|(_, bs)| visibility.sees(bs, world_from_cf)).map(|(b, _)| *b).collect()
}
