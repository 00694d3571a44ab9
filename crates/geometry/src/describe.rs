//! The words a user reads for the core's results, written once and shared
//! by the web page and the CLI: how a refinement ended, why a station is
//! weakly observed, and how a base station is named.

use std::fmt;

use crate::diagnostics::Weakness;
use crate::estimate::RejectReason;
use crate::refine::{ConvergenceCriterion, Termination};
use crate::BsId;

/// The number a user knows a base station by: its channel, 1–16, as
/// cfclient's Lighthouse tab and the base station itself show it. Files and
/// the Crazyflie's memory keep the 0-based id.
pub fn station_number(id: BsId) -> u16 {
    u16::from(id) + 1
}

/// "BS 3" for id 2.
pub fn station_label(id: BsId) -> String {
    format!("BS {}", station_number(id))
}

impl fmt::Display for ConvergenceCriterion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConvergenceCriterion::FunctionTolerance { relative_decrease, threshold } => {
                write!(f, "relative cost decrease {relative_decrease:.2e} < {threshold:.0e}")
            }
            ConvergenceCriterion::ParameterTolerance { step, threshold } => {
                write!(f, "largest step {step:.2e} < {threshold:.0e}")
            }
            ConvergenceCriterion::ZeroCost { cost } => write!(f, "zero cost ({cost:.2e})"),
            ConvergenceCriterion::AlignedGeometryTolerance { step, threshold } => {
                write!(f, "aligned stations moved {step:.2e} < {threshold:.0e} in the last step")
            }
        }
    }
}

impl fmt::Display for Termination {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Termination::Converged { criterion } => write!(f, "converged: {criterion}"),
            Termination::MaxIterations { max } => write!(f, "stopped at the iteration limit ({max})"),
            Termination::Cancelled => f.write_str("cancelled; best solution so far"),
            Termination::Stalled { lambda } => {
                write!(f, "stalled: no decreasing step (λ = {lambda:.1e}); best state kept")
            }
            Termination::NumericalFailure => f.write_str("numerical failure"),
        }
    }
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RejectReason::TooFewBaseStations { have, need } => write!(f, "sees {have} base station(s), needs {need}"),
            RejectReason::NonFiniteAngle { bs } => write!(f, "non-finite angle from {}", station_label(*bs)),
            RejectReason::Initial { reason } => write!(f, "initial estimate: {reason}"),
            RejectReason::NoInitialPose => f.write_str("no initial pose"),
            RejectReason::Outlier { remaining_base_stations } => {
                write!(f, "outlier: {remaining_base_stations} base station(s) left after removing outlier observations")
            }
        }
    }
}

impl fmt::Display for Weakness {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Weakness::FewSamples { count, min } => write!(f, "seen in only {count} samples (want ≥ {min})"),
            Weakness::LargePositionSigma { sigma_m, .. } => {
                write!(f, "position uncertain by {:.0} mm", sigma_m * 1e3)
            }
            Weakness::LargeResidual { rms_rad, median_rms_rad } => {
                write!(f, "residuals {:.0}× the other stations'", rms_rad / median_rms_rad.max(f64::MIN_POSITIVE))
            }
            Weakness::Unobservable => f.write_str("not determined by the samples"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stations_are_numbered_from_one() {
        assert_eq!(station_label(0), "BS 1");
        assert_eq!(station_label(15), "BS 16");
        assert_eq!(station_number(255), 256);
    }

    #[test]
    fn words_carry_the_numbers() {
        let t = Termination::MaxIterations { max: 40 };
        assert_eq!(t.to_string(), "stopped at the iteration limit (40)");
        let w = Weakness::LargePositionSigma { sigma_m: 0.061, max_m: 0.02 };
        assert_eq!(w.to_string(), "position uncertain by 61 mm");
        let c = Termination::Converged {
            criterion: ConvergenceCriterion::AlignedGeometryTolerance { step: 2.5e-6, threshold: 1e-5 },
        };
        assert_eq!(c.to_string(), "converged: aligned stations moved 2.50e-6 < 1e-5 in the last step");
    }
}
