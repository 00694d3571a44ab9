//! Whether a result can be flown with: one definition, shared by the CLI
//! (its exit status and report) and the web page (via the worker).
//!
//! A solve always produces *something*; this module decides whether that
//! something is good enough to write to a Crazyflie. [`assess`] is a pure
//! function of a [`Solution`] (its diagnostics included) and, optionally, an
//! [`Evaluation`] of verification samples captured after the solve; it lists
//! every reason the result is not flyable ([`NotUsable`]). An empty list is
//! the only "usable". [`assess_single_station`] gives the verdict of a
//! one-station session, whose geometry is always a guess.
//!
//! The words of each reason are written once, here ([`std::fmt::Display`]),
//! with stations named as the user knows them ("BS 1"–"BS 16",
//! crate::describe::station_label).

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::describe::station_label;
use crate::diagnostics::Evaluation;
use crate::estimate::Solution;
use crate::refine::Termination;
use crate::single::SingleBsGeometry;
use crate::BsId;

/// The lines a result must stay within to be usable.
///
/// Defaults, and why:
/// * `max_position_sigma_m` = 10 mm. A station displaced by δ moves every
///   ray it casts by up to δ, so a deck position computed from it is off by
///   up to about δ: at 1σ = 10 mm a single station stays within the same
///   10 mm line cfclient draws for the verification error (below). The σ is
///   √tr of the station's world-frame position covariance (all three axes,
///   crate::diagnostics), which also counts the error along the station's
///   line of sight that hardly moves the deck: the test is conservative. It
///   is the same line at which crate::diagnostics flags a station as weak
///   (`DiagnosticsOptions::weak_max_position_sigma_m`).
/// * `max_verification_error_m` = 10 mm: cflib marks a sample whose
///   crossing-beam error exceeds 0.01 m as a large error
///   (`LARGE_ERROR_THRESHOLD`, shown in cfclient); any verification sample
///   above it fails the result. Samples used in the solve
///   are not judged by it (they were fitted, so they say little about
///   the geometry's error).
/// * `require_convergence` = true: a refinement stopped at its iteration
///   limit, cancelled, stalled or numerically failed has no guarantee of
///   being at the minimum, so the diagnostics above describe an unknown
///   point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UsableLimits {
    /// Largest position standard deviation of any station, m.
    pub max_position_sigma_m: f64,
    /// Largest crossing-beam error of any verification sample, m.
    pub max_verification_error_m: f64,
    /// The refinement must have met a convergence test.
    pub require_convergence: bool,
}

impl Default for UsableLimits {
    fn default() -> Self {
        UsableLimits { max_position_sigma_m: 0.010, max_verification_error_m: 0.010, require_convergence: true }
    }
}

/// One reason a result is not flyable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
#[non_exhaustive]
pub enum NotUsable {
    /// The refinement never ran (no termination was recorded).
    NotRefined,
    /// The refinement ended without meeting a convergence test.
    NotConverged {
        /// How it ended.
        termination: Termination,
    },
    /// The solution has no station at all.
    NoBaseStations,
    /// A station is seen by samples but has no pose: it shares no usable
    /// sample with the stations linked to the origin.
    StationNotSolved {
        /// The station.
        bs: BsId,
    },
    /// A station's position standard deviation could not be computed (the
    /// samples do not determine it, or the covariance was not computed).
    StationSigmaUnknown {
        /// The station.
        bs: BsId,
    },
    /// A station's position standard deviation is above the limit.
    StationSigmaTooLarge {
        /// The station.
        bs: BsId,
        /// Its σ, m.
        sigma_m: f64,
        /// The limit, m.
        limit_m: f64,
    },
    /// Verification samples' crossing-beam errors are above the limit.
    VerificationErrorTooLarge {
        /// Session index of the worst sample.
        worst_sample: usize,
        /// Its crossing-beam error, m.
        error_m: f64,
        /// Verification samples above the limit.
        above: usize,
        /// Verification samples judged (those seen by two known stations).
        judged: usize,
        /// The limit, m.
        limit_m: f64,
    },
    /// One station only: the mirror ambiguity is resolved by a plausibility
    /// guess (crate::single), not by data.
    OneStationGuess {
        /// The station.
        bs: BsId,
        /// Candidate geometries produced.
        candidates: usize,
    },
}

impl NotUsable {
    /// The reason's name as its JSON form spells it (`kind`, kebab-case),
    /// e.g. `station-sigma-too-large`.
    pub fn kind(&self) -> &'static str {
        match self {
            NotUsable::NotRefined => "not-refined",
            NotUsable::NotConverged { .. } => "not-converged",
            NotUsable::NoBaseStations => "no-base-stations",
            NotUsable::StationNotSolved { .. } => "station-not-solved",
            NotUsable::StationSigmaUnknown { .. } => "station-sigma-unknown",
            NotUsable::StationSigmaTooLarge { .. } => "station-sigma-too-large",
            NotUsable::VerificationErrorTooLarge { .. } => "verification-error-too-large",
            NotUsable::OneStationGuess { .. } => "one-station-guess",
        }
    }

    /// The base station the reason is about, if it is about one.
    pub fn station(&self) -> Option<BsId> {
        match self {
            NotUsable::StationNotSolved { bs }
            | NotUsable::StationSigmaUnknown { bs }
            | NotUsable::StationSigmaTooLarge { bs, .. }
            | NotUsable::OneStationGuess { bs, .. } => Some(*bs),
            _ => None,
        }
    }
}

impl fmt::Display for NotUsable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mm = |m: f64| m * 1e3;
        match self {
            NotUsable::NotRefined => f.write_str("the refinement did not run"),
            NotUsable::NotConverged { termination } => {
                write!(f, "the refinement did not converge ({termination})")
            }
            NotUsable::NoBaseStations => f.write_str("no base station was solved"),
            NotUsable::StationNotSolved { bs } => write!(
                f,
                "{} is seen but not solved: no sample links it to the base stations the origin sees",
                station_label(*bs)
            ),
            NotUsable::StationSigmaUnknown { bs } => {
                write!(f, "{}: position uncertainty unknown (not determined by the samples)", station_label(*bs))
            }
            NotUsable::StationSigmaTooLarge { bs, sigma_m, limit_m } => write!(
                f,
                "{}: position uncertain by {:.1} mm (limit {:.1} mm)",
                station_label(*bs),
                mm(*sigma_m),
                mm(*limit_m)
            ),
            NotUsable::VerificationErrorTooLarge { worst_sample, error_m, above, judged, limit_m } => write!(
                f,
                "verification: {above} of {judged} samples above {:.1} mm crossing-beam error, worst {:.1} mm (sample {worst_sample})",
                mm(*limit_m),
                mm(*error_m)
            ),
            NotUsable::OneStationGuess { bs, candidates } => write!(
                f,
                "only {} is seen: one station cannot resolve the mirror ambiguity, the geometry is a guess between {candidates} candidates",
                station_label(*bs)
            ),
        }
    }
}

/// The verdict on a result: usable exactly when `reasons` is empty.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// Every reason the result is not flyable, in a fixed order:
    /// refinement, stations (by id), verification.
    pub reasons: Vec<NotUsable>,
    /// The limits it was judged by.
    pub limits: UsableLimits,
}

impl Verdict {
    /// No reason against flying it.
    pub fn is_usable(&self) -> bool {
        self.reasons.is_empty()
    }
}

impl fmt::Display for Verdict {
    /// "usable", or the reasons separated by "; ".
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.reasons.is_empty() {
            return f.write_str("usable");
        }
        for (i, r) in self.reasons.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            write!(f, "{r}")?;
        }
        Ok(())
    }
}

/// Judge a solution against `limits`.
///
/// `verification`: `None` judges the verification samples of the solved
/// session (`solution.diagnostics.verification`); `Some(ev)` judges every
/// sample of `ev` instead, e.g. verification samples captured after the
/// solve and evaluated against `solution.world_from_bs` with
/// crate::diagnostics::evaluate. Samples without a crossing-beam error (seen
/// by fewer than two known stations) are not judged.
pub fn assess(solution: &Solution, verification: Option<&Evaluation>, limits: &UsableLimits) -> Verdict {
    let mut reasons = Vec::new();
    match solution.refine.termination {
        None => reasons.push(NotUsable::NotRefined),
        Some(t) if limits.require_convergence && !t.is_converged() => {
            reasons.push(NotUsable::NotConverged { termination: t })
        }
        // a numerical failure leaves no estimate, whatever the limits say
        Some(t) if !t.is_usable() => reasons.push(NotUsable::NotConverged { termination: t }),
        Some(_) => {}
    }
    if solution.world_from_bs.is_empty() {
        reasons.push(NotUsable::NoBaseStations);
    }
    // stations in id order: unsolved ones and uncertain ones interleaved
    let mut station_reasons: Vec<(BsId, NotUsable)> = solution
        .unestimated_base_stations
        .iter()
        .filter(|b| !solution.world_from_bs.contains_key(b))
        .map(|&bs| (bs, NotUsable::StationNotSolved { bs }))
        .collect();
    for &bs in solution.world_from_bs.keys() {
        let sigma = solution.diagnostics.base_stations.get(&bs).and_then(|d| d.position_sigma_m);
        match sigma {
            Some(s) if s.is_finite() && s <= limits.max_position_sigma_m => {}
            Some(s) if s.is_finite() => station_reasons
                .push((bs, NotUsable::StationSigmaTooLarge { bs, sigma_m: s, limit_m: limits.max_position_sigma_m })),
            _ => station_reasons.push((bs, NotUsable::StationSigmaUnknown { bs })),
        }
    }
    crate::ordered::sort_by_key(&mut station_reasons, |(b, _)| *b);
    reasons.extend(station_reasons.into_iter().map(|(_, r)| r));
    let errors: Vec<(usize, f64)> = match verification {
        None => solution
            .diagnostics
            .verification
            .iter()
            .filter_map(|s| s.crossing_beam_error_m.map(|e| (s.session_index, e)))
            .collect(),
        Some(ev) => ev.samples.iter().filter_map(|s| s.crossing_beam_error_m.map(|e| (s.session_index, e))).collect(),
    };
    let bad: Vec<&(usize, f64)> =
        errors.iter().filter(|(_, e)| !(e.is_finite() && *e <= limits.max_verification_error_m)).collect();
    // NaN sorts last with total_cmp, so it is the worst
    if let Some(&&(worst_sample, error_m)) = bad.iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
        reasons.push(NotUsable::VerificationErrorTooLarge {
            worst_sample,
            error_m,
            above: bad.len(),
            judged: errors.len(),
            limit_m: limits.max_verification_error_m,
        });
    }
    Verdict { reasons, limits: *limits }
}

/// The verdict on a one-station session's candidate geometries
/// (crate::single::single_bs_geometries): never usable, the pick between the
/// candidates is a plausibility guess. An empty list (no candidate) gives
/// [`NotUsable::NoBaseStations`].
pub fn assess_single_station(candidates: &[SingleBsGeometry], limits: &UsableLimits) -> Verdict {
    let reasons = match candidates.first() {
        Some(g) => vec![NotUsable::OneStationGuess { bs: g.bs, candidates: candidates.len() }],
        None => vec![NotUsable::NoBaseStations],
    };
    Verdict { reasons, limits: *limits }
}
