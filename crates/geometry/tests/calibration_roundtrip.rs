//! LH2 calibration model: apply ∘ invert round trips with real calibration
//! numbers (BS 0 and BS 3 of the 2025-03-12 16-BS recording, copied as literals).

use lhgeo_geometry::calibration::*;
use lhgeo_geometry::model::{lh1_of_lh2, lh2_of_lh1, Lh2Sweeps};
use lhgeo_geometry::{Calibration, CalibrationSweep, Lh1Angles};

/// BS 0 of `8_Calibs_2025-03-12.yaml`.
fn calib_bs0() -> Calibration {
    Calibration {
        sweeps: [
            CalibrationSweep {
                curve: 0.052215576171875,
                gibmag: -0.00391387939453125,
                gibphase: 2.087890625,
                ogeemag: -0.049285888671875,
                ogeephase: 0.43310546875,
                phase: 0.0,
                tilt: -0.04705810546875,
            },
            CalibrationSweep {
                curve: 0.12237548828125,
                gibmag: -0.00388336181640625,
                gibphase: 2.09765625,
                ogeemag: -0.03485107421875,
                ogeephase: 0.6318359375,
                phase: -0.005336761474609375,
                tilt: 0.048065185546875,
            },
        ],
        uid: 3900185618,
    }
}

/// BS 3 (largest gibmag) of the same file; sweep 1 curve/ogee left at 0 (unused by the model).
fn calib_bs3() -> Calibration {
    Calibration {
        sweeps: [
            CalibrationSweep {
                gibmag: 0.006561279296875,
                gibphase: 0.89306640625,
                phase: 0.0,
                tilt: -0.05108642578125,
                ..Default::default()
            },
            CalibrationSweep {
                gibmag: 0.0052642822265625,
                phase: -0.0021,
                tilt: 0.0452,
                gibphase: 1.9,
                ..Default::default()
            },
        ],
        uid: 1,
    }
}

fn grid() -> Vec<Lh1Angles> {
    let mut g = Vec::new();
    for i in -12..=12 {
        for j in -9..=9 {
            g.push(Lh1Angles { horizontal: i as f64 * 0.1, vertical: j as f64 * 0.1 });
        }
    }
    g
}

#[test]
fn zero_calibration_is_the_ideal_lh2_model() {
    let c = Calibration::default();
    for a in grid() {
        let raw = raw_lh2_of_lh1(&c, &a);
        let ideal = lh2_of_lh1(&a);
        assert!((raw.first - ideal.first).abs() < 1e-12 && (raw.second - ideal.second).abs() < 1e-12, "{a:?}");
    }
}

#[test]
fn apply_then_invert_round_trips_on_grid() {
    for c in [calib_bs0(), calib_bs3()] {
        let mut worst: f64 = 0.0;
        for a in grid() {
            let raw = raw_lh2_of_lh1(&c, &a);
            let inv = calibrate_lh2(&c, &raw, &InversionOptions::default());
            assert!(inv.converged, "{a:?} {inv:?}");
            let back = lh1_of_lh2(&inv.sweeps);
            worst = worst.max((back.horizontal - a.horizontal).abs()).max((back.vertical - a.vertical).abs());
        }
        assert!(worst < 1e-10, "worst round-trip error {worst}");
    }
}

#[test]
fn firmware_iteration_is_close_but_looser() {
    // The firmware stops after ≤ 5 iterations or updates < 5e-4 rad: its
    // result differs from the tight inversion, but by far less than the noise.
    let c = calib_bs3();
    let mut worst_fw: f64 = 0.0;
    let mut some_difference = false;
    for a in grid() {
        let raw = raw_lh2_of_lh1(&c, &a);
        let fw = calibrate_lh2(&c, &raw, &InversionOptions::firmware());
        let tight = calibrate_lh2(&c, &raw, &InversionOptions::default());
        assert!(fw.iterations <= 5);
        let ideal = lh2_of_lh1(&a);
        worst_fw = worst_fw.max((fw.sweeps.first - ideal.first).abs()).max((fw.sweeps.second - ideal.second).abs());
        some_difference |= fw.sweeps != tight.sweeps;
    }
    assert!(some_difference);
    // Measured: ≈ 1.0e-4 (BS 0) / 1.1e-4 (BS 3) rad on this ±1.2 × ±0.9 rad grid.
    assert!(worst_fw < 2e-4 && worst_fw > 1e-6, "firmware inversion error {worst_fw}");
}

#[test]
fn calibration_changes_the_angles() {
    // Guard against a model that ignores its parameters.
    let c = calib_bs0();
    let a = Lh1Angles { horizontal: 0.3, vertical: -0.2 };
    let raw = raw_lh2_of_lh1(&c, &a);
    let ideal = lh2_of_lh1(&a);
    assert!((raw.first - ideal.first).abs() > 1e-4 || (raw.second - ideal.second).abs() > 1e-4);
}

#[test]
fn bs_vectors_round_trip_and_non_finite_input_does_not_panic() {
    let c = calib_bs0();
    let v = lhgeo_geometry::BsVectors([
        Lh1Angles { horizontal: 0.1, vertical: 0.2 },
        Lh1Angles { horizontal: 0.11, vertical: 0.2 },
        Lh1Angles { horizontal: 0.1, vertical: 0.21 },
        Lh1Angles { horizontal: 0.11, vertical: 0.21 },
    ]);
    let raw = raw_of_bs_vectors(&c, &v);
    let back = calibrated_bs_vectors(&c, &raw, &InversionOptions::default());
    for (a, b) in v.0.iter().zip(back.0.iter()) {
        assert!((a.horizontal - b.horizontal).abs() < 1e-10 && (a.vertical - b.vertical).abs() < 1e-10);
    }
    let bad = calibrate_lh2(&c, &Lh2Sweeps { first: f64::NAN, second: 0.1 }, &InversionOptions::default());
    assert!(!bad.converged);
}
