//! Accuracy of the whole pipeline on the real 16-base-station recording
//! (`shared/data/lighthouse16`, GPL data read at run time beside the
//! repository; `LHGEO_DATA_DIR` overrides; missing data is a failure that
//! says where it was looked for).
//!
//! The committed `Lighthouse_x16.yaml` is Bitcraze's own solution of this
//! recording, a reference and not ground truth. What the test pins down:
//! * the solve converges and uses (nearly) every sample, as cflib does;
//! * the well-observed stations land where cflib's estimate does;
//! * on held-back space samples (fit on a seeded random 80 %, evaluate the
//!   other 20 % with the stations fixed, as `lhgeo evaluate` does) our
//!   geometry explains the data at least as well as the reference;
//! * the station seen only a handful of times (BS 14) is flagged with a
//!   large uncertainty.
//!
//! The raw files are imported through `lhgeo_formats::import_raw` directly
//! (no YAML round trip), so the test stays fast in the debug profile.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

use lhgeo_formats::{import_raw, GroupingOptions, RawInput, SystemConfigFile};
use lhgeo_geometry::diagnostics::{evaluate, Weakness};
use lhgeo_geometry::estimate::{estimate, EstimateOptions, Solution};
use lhgeo_geometry::{BsId, Pose, SampleRole, Session};

mod common;
use common::data_dir;

/// The recording as `lhgeo import-raw` reads it (default grouping: 18 ms
/// window, median/MAD-filtered static averages) and the reference geometry.
fn load(dir: &Path) -> (Session, BTreeMap<BsId, Pose>) {
    let read =
        |n: &str| std::fs::read_to_string(dir.join(n)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(n).display()));
    let calib = SystemConfigFile::parse(&read("8_Calibs_2025-03-12.yaml")).unwrap();
    let files = [
        ("1_Origin_2025-03-12-rots.txt", SampleRole::Origin),
        ("2_X-axis_2025-03-12-rots.txt", SampleRole::XAxis),
        ("3_XY-plane_pointA_2025-03-12-rots.txt", SampleRole::XyPlane),
        ("4_XY-plane_pointB_2025-03-12-rots.txt", SampleRole::XyPlane),
        ("5_XY-plane_pointC_2025-03-12-rots.txt", SampleRole::XyPlane),
        ("6_XY-plane_pointD_2025-03-12-rots.txt", SampleRole::XyPlane),
        ("7_Samples_2025-03-12-rots.txt", SampleRole::Space),
    ];
    let texts: Vec<String> = files.iter().map(|(n, _)| read(n)).collect();
    let inputs: Vec<RawInput> =
        files.iter().zip(&texts).map(|((name, role), text)| RawInput { name, text, role: *role }).collect();
    let (session, _) = import_raw(&inputs, &calib.calibs, &GroupingOptions::default()).unwrap();
    let reference = SystemConfigFile::parse(&read("Lighthouse_x16.yaml")).unwrap().to_system_config();
    (session, reference.geometries)
}

/// The static model (cflib's): the comparison with Bitcraze's committed
/// geometry, itself a static-model solution, is made like for like. The
/// motion model's figures on this recording are printed by
/// `motion_model_on_the_real_recording` (not asserted: see its doc).
fn solve(session: &Session) -> Solution {
    solve_with(session, lhgeo_geometry::estimate::MotionChoice::Static)
}

fn solve_with(session: &Session, model: lhgeo_geometry::estimate::MotionChoice) -> Solution {
    let mut o = EstimateOptions::default();
    o.motion.model = model;
    estimate(session, &o, &mut |_| ControlFlow::Continue(())).unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty());
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Deterministic uniform numbers in [0, 1) (splitmix64), so the split does
/// not depend on a random-number crate's version.
fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn well_observed(sol: &Solution) -> Vec<BsId> {
    sol.diagnostics
        .base_stations
        .iter()
        .filter(|(_, d)| !d.weak.iter().any(|w| matches!(w, Weakness::FewSamples { .. })))
        .map(|(b, _)| *b)
        .collect()
}

#[test]
fn real_recording_matches_the_reference_and_predicts_held_back_samples() {
    let dir = data_dir();
    let (session, reference) = load(&dir);
    let total = session.samples.len();

    // ---- the whole recording ----
    let sol = solve(&session);
    assert!(sol.termination().is_some_and(|t| t.is_converged()), "{:?}", sol.refine);
    let used = sol.world_from_cf.len();
    let dist: BTreeMap<BsId, f64> = sol
        .world_from_bs
        .iter()
        .map(|(b, p)| (*b, (p.translation.vector - reference[b].translation.vector).norm()))
        .collect();
    let sigma = |b: &BsId| sol.diagnostics.base_stations[b].position_sigma_m.unwrap_or(f64::INFINITY);
    let well = well_observed(&sol);
    let d_well: Vec<f64> = well.iter().map(|b| dist[b]).collect();
    let (d_med, d_max) = (median(d_well.clone()), d_well.iter().cloned().fold(0.0, f64::max));
    eprintln!(
        "lighthouse16: {used} of {total} samples used, {} iterations, {:.0} ms; \
         well-observed {well:?}: distance to Lighthouse_x16 median {:.3} m, max {:.3} m; per BS {:?}",
        sol.refine.iterations,
        1e3 * sol.timings.total_s.unwrap_or(f64::NAN),
        d_med,
        d_max,
        dist.iter().map(|(b, d)| format!("{b}:{d:.3}±{:.3}", sigma(b))).collect::<Vec<_>>()
    );
    assert_eq!(sol.world_from_bs.len(), 16);
    // cflib solves with all 2069 samples; the residual rejection is for
    // reflections, a few per cent at most. (When the initial estimate's
    // fixed tolerances discarded the 15 % of samples its own crude geometry
    // could not explain, the solution drifted 0.5 m from the reference.)
    assert!(used as f64 >= 0.95 * total as f64, "{used} of {total} samples used");
    // The README: every station but BS 14 (~9 rows) is seen many times.
    assert!(well.len() >= 15, "well-observed stations {well:?}");
    // cflib 0.1.34 on this recording lands 3.0 cm (median) from the committed
    // geometry (spec §11, row R); two estimators of the same data, each with
    // position σ of 1–3 cm here (our covariance), cannot agree much better.
    // 2× cflib's figure: a genuine regression (the pipeline drifted to
    // 0.2–0.6 m before, 8 cm with the x-axis sample trimmed) fails.
    assert!(d_med <= 0.06, "median distance of the well-observed stations {d_med} m");
    // No well-observed station off by more than ~5σ of the weakest of them
    // (σ up to ≈ 3 cm): 0.15 m. cflib: all 15 within 8.5 cm.
    assert!(d_max <= 0.15, "max distance of the well-observed stations {d_max} m");
    // BS 14 (and any other rarely seen station) must be flagged with an
    // uncertainty well above the well-observed ones' (cflib put it 4.8 m off
    // without a word).
    let sigma_well = median(well.iter().map(sigma).collect());
    for (b, d) in &sol.diagnostics.base_stations {
        if !well.contains(b) {
            assert!(!d.weak.is_empty(), "bs {b} not flagged");
            assert!(sigma(b) > 2.0 * sigma_well, "bs {b}: σ {} vs well-observed {sigma_well}", sigma(b));
        }
    }

    // ---- held-back samples ----
    let mut rnd = uniform(2);
    let test_mask: Vec<bool> = session.samples.iter().map(|s| s.role == SampleRole::Space && rnd() < 0.2).collect();
    let pick = |want: bool| Session {
        deck: session.deck,
        samples: session.samples.iter().zip(&test_mask).filter(|(_, t)| **t == want).map(|(s, _)| s.clone()).collect(),
    };
    let (fit, held) = (pick(false), pick(true));
    let sol = solve(&fit);
    assert!(sol.termination().is_some_and(|t| t.is_converged()), "{:?}", sol.refine);
    let ours = evaluate(&held, &sol.world_from_bs);
    let theirs = evaluate(&held, &reference);
    let per_sample = |e: &lhgeo_geometry::diagnostics::Evaluation| -> Vec<f64> {
        e.samples.iter().filter_map(|s| s.residual_rms_rad).collect()
    };
    let (a, b) = (per_sample(&ours), per_sample(&theirs));
    assert!(a.len() as f64 >= 0.99 * held.samples.len() as f64, "held-back samples evaluated: {}", a.len());
    let median_ratio = median(a) / median(b);
    let rms_ratio = ours.residual_rms_rad.unwrap() / theirs.residual_rms_rad.unwrap();
    eprintln!(
        "held back {} of {} space samples: per-sample residual median ratio {median_ratio:.3}, RMS ratio {rms_ratio:.3} (ours / Lighthouse_x16)",
        held.samples.len(),
        total - 6
    );
    // The goal (issue 3): at least as good as the reference on data the fit
    // did not see. The reference even had these samples in its fit, so
    // matching it is already a real test; cflib's own solution reached 0.66
    // in the median. The median is robust to a few badly explained samples,
    // the RMS is not: a geometry that is right where most samples are but
    // wrong in a corner of the hall fails the RMS (the drifted pipeline gave
    // ≈ 1.2).
    assert!(median_ratio <= 1.0, "held-back median residual ratio {median_ratio}");
    assert!(rms_ratio <= 1.0, "held-back residual RMS ratio {rms_ratio}");
}

/// The recording through the default (data-driven) model choice: the
/// decision, the speeds and the distance to the committed geometry are
/// printed for the record. Not asserted against the reference: that is a
/// static-model solution of the same blurred samples, so agreeing with it
/// is no measure of a motion-aware estimate.
#[test]
fn motion_model_on_the_real_recording() {
    let dir = data_dir();
    let (session, reference) = load(&dir);
    let sol = solve_with(&session, lhgeo_geometry::estimate::MotionChoice::Auto);
    assert!(sol.termination().is_some_and(|t| t.is_usable()), "{:?}", sol.refine);
    let mut speeds: Vec<f64> = sol.diagnostics.samples.iter().filter_map(|s| s.speed_m_s).collect();
    speeds.sort_by(|a, b| a.total_cmp(b));
    let dist: Vec<f64> = well_observed(&sol)
        .iter()
        .map(|b| (sol.world_from_bs[b].translation.vector - reference[b].translation.vector).norm())
        .collect();
    eprintln!(
        "lighthouse16 (auto model): {:?}; speed median {:?} m/s; distance to Lighthouse_x16 median {:.3} m; σ̂ {:.2e} rad",
        sol.motion,
        speeds.get(speeds.len() / 2),
        median(dist),
        sol.diagnostics.sigma_rad
    );
    // speeds exist exactly for samples solved with the motion model
    assert_eq!(sol.motion.moving && sol.motion.moving_samples > 0, !speeds.is_empty(), "{:?}", sol.motion);
}
