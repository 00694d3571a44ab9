//! LH2 base-station calibration: the firmware's forward model (ideal
//! direction → raw sweep angles) and its inversion (raw sweep angles →
//! calibrated, i.e. ideal, sweep angles → LH1 [`BsVectors`]).
//!
//! Frames and units: directions are in the base-station frame (+X optical
//! axis, +Y left, +Z up), angles in radians. Calibration parameters as in the
//! OOTX frame ([`CalibrationSweep`]).
//!
//! ## Forward model (spec §7.4, the firmware's `…MeasurementModelLh2`)
//!
//! For sweep k with nominal plane tilt `t₀ = −30°`, `t₁ = +30°` and an ideal
//! direction `(x, y, z)`:
//!
//! ```text
//! α      = atan2(y, x)
//! raw_k  = α + asin(clamp(z · tan(t_k − tilt_k) / √(x² + y²), −1, 1))
//!            − (phase_k − gibmag_k · cos(α + gibphase_k))
//! ```
//!
//! `curve` and `ogee*` are not used: the firmware does not use them either
//! (a TODO there). With all parameters zero the model is exactly
//! [`crate::model::lh2_of_lh1`].
//!
//! ## Inversion (the firmware's fixed-point iteration)
//!
//! Start from `est = raw`; repeat: build the ideal direction of the pair
//! `est` (`x = 1`, `y = tan((e₁ + e₂)/2)`, `z = sin(e₂ − e₁) / (tan 30° · (cos e₁ + cos e₂))`),
//! `Δ = raw − model(direction)`, `est += Δ`; stop when both `|Δ|` are below
//! the tolerance or after the iteration limit. The firmware uses 5
//! iterations and 0.0005 rad in `f32` ([`InversionOptions::firmware`]); the
//! default here iterates in `f64` to 1e-12 rad (at most 50 iterations), which
//! removes the firmware's residual inversion error: with real calibration
//! numbers the firmware rule leaves up to ≈ 1.1e-4 rad on a ±1.2 × ±0.9 rad
//! grid (test `firmware_iteration_is_close_but_looser`), more than the
//! ≈ 4e-5 rad measurement noise.

use nalgebra::Vector3;

use crate::model::{lh1_of_lh2, Lh2Sweeps, LH2_TILT};
use crate::types::{BsVectors, Calibration, CalibrationSweep, Lh1Angles};

/// Stopping rule of the raw → calibrated fixed-point iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InversionOptions {
    /// Stop when both sweep updates are below this, rad.
    pub tolerance: f64,
    /// Maximum number of iterations.
    pub max_iterations: usize,
}

impl InversionOptions {
    /// The firmware's rule: at most 5 iterations, stop below 0.0005 rad.
    pub fn firmware() -> Self {
        InversionOptions { tolerance: 0.0005, max_iterations: 5 }
    }
}

impl Default for InversionOptions {
    /// Tight: 1e-12 rad, at most 50 iterations (converges in ≈ 4–6 with real data).
    fn default() -> Self {
        InversionOptions { tolerance: 1e-12, max_iterations: 50 }
    }
}

/// Result of inverting the calibration model for one sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inversion {
    /// Calibrated (ideal) sweep angles, rad.
    pub sweeps: Lh2Sweeps,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the last update was below the tolerance (false also for non-finite input).
    pub converged: bool,
}

/// Nominal tilt of sweep `k` (0 → −30°, 1 → +30°).
fn nominal_tilt(k: usize) -> f64 {
    if k == 0 {
        -LH2_TILT
    } else {
        LH2_TILT
    }
}

/// Raw sweep angle of one sweep for an ideal direction in the BS frame.
pub fn raw_sweep_of_direction(sweep: &CalibrationSweep, nominal_tilt: f64, dir_in_bs: &Vector3<f64>) -> f64 {
    let (x, y, z) = (dir_in_bs.x, dir_in_bs.y, dir_in_bs.z);
    let alpha = y.atan2(x);
    let r = (x * x + y * y).sqrt();
    let base = alpha + (z * (nominal_tilt - sweep.tilt).tan() / r).clamp(-1.0, 1.0).asin();
    base - (sweep.phase - sweep.gibmag * (alpha + sweep.gibphase).cos())
}

/// Forward model: raw (uncalibrated) LH2 sweep angles a base station with
/// calibration `calib` produces for a sensor in direction `dir_in_bs`.
pub fn raw_lh2_of_direction(calib: &Calibration, dir_in_bs: &Vector3<f64>) -> Lh2Sweeps {
    Lh2Sweeps {
        first: raw_sweep_of_direction(&calib.sweeps[0], nominal_tilt(0), dir_in_bs),
        second: raw_sweep_of_direction(&calib.sweeps[1], nominal_tilt(1), dir_in_bs),
    }
}

/// Forward model from ideal LH2 sweep angles (equivalently: the ideal
/// direction of that pair, as the firmware builds it).
pub fn raw_lh2_of_ideal(calib: &Calibration, ideal: &Lh2Sweeps) -> Lh2Sweeps {
    raw_lh2_of_direction(calib, &direction_of_ideal_lh2(ideal))
}

/// Forward model from calibrated LH1 angles.
pub fn raw_lh2_of_lh1(calib: &Calibration, a: &Lh1Angles) -> Lh2Sweeps {
    raw_lh2_of_direction(calib, &Vector3::new(1.0, a.horizontal.tan(), a.vertical.tan()))
}

/// The (unnormalised) ideal direction `(1, tan h, tan v)` of an ideal LH2 pair.
pub fn direction_of_ideal_lh2(s: &Lh2Sweeps) -> Vector3<f64> {
    let y = (0.5 * (s.first + s.second)).tan();
    let z = (s.second - s.first).sin() / (LH2_TILT.tan() * (s.first.cos() + s.second.cos()));
    Vector3::new(1.0, y, z)
}

/// Inverse model: raw sweep angles → calibrated (ideal) sweep angles by the
/// fixed-point iteration of the module docs. Never panics; non-finite input
/// gives non-finite output with `converged = false`.
pub fn calibrate_lh2(calib: &Calibration, raw: &Lh2Sweeps, opts: &InversionOptions) -> Inversion {
    let mut est = *raw;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < opts.max_iterations {
        iterations += 1;
        let model = raw_lh2_of_ideal(calib, &est);
        let d1 = raw.first - model.first;
        let d2 = raw.second - model.second;
        est.first += d1;
        est.second += d2;
        if d1.abs() < opts.tolerance && d2.abs() < opts.tolerance {
            converged = true;
            break;
        }
        if !(d1.is_finite() && d2.is_finite()) {
            break;
        }
    }
    Inversion { sweeps: est, iterations, converged }
}

/// Raw LH2 sweeps of one sensor → calibrated LH1 angles (what the firmware
/// streams as `angles_calibrated`).
pub fn calibrated_lh1_of_raw(calib: &Calibration, raw: &Lh2Sweeps, opts: &InversionOptions) -> Lh1Angles {
    lh1_of_lh2(&calibrate_lh2(calib, raw, opts).sweeps)
}

/// Raw LH2 sweeps of the four sensors from one base station → calibrated
/// LH1 [`BsVectors`].
pub fn calibrated_bs_vectors(calib: &Calibration, raw: &[Lh2Sweeps; 4], opts: &InversionOptions) -> BsVectors {
    BsVectors(raw.map(|r| calibrated_lh1_of_raw(calib, &r, opts)))
}

/// Calibrated LH1 [`BsVectors`] → the raw LH2 sweeps a base station with
/// `calib` would have produced (used by the simulator).
pub fn raw_of_bs_vectors(calib: &Calibration, v: &BsVectors) -> [Lh2Sweeps; 4] {
    v.0.map(|a| raw_lh2_of_lh1(calib, &a))
}
