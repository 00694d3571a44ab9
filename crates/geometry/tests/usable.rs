//! The usable verdict (crate::usable) on simulated scenes with known truth:
//! every reason it can give, and that the limits decide.

use std::ops::ControlFlow;

use lhgeo_geometry::diagnostics::evaluate;
use lhgeo_geometry::estimate::{estimate, EstimateOptions, Solution};
use lhgeo_geometry::refine::Termination;
use lhgeo_geometry::sim::{simulate, single_station_session, NoiseDomain, NoiseModel, SceneConfig, SimulatedSession};
use lhgeo_geometry::single::single_bs_geometries;
use lhgeo_geometry::usable::{assess, assess_single_station, NotUsable, UsableLimits, Verdict};
use lhgeo_geometry::{Pose, SampleRole, Session};

fn solve_with(sim: &SimulatedSession, options: &EstimateOptions) -> Solution {
    estimate(&sim.session, options, &mut |_| ControlFlow::Continue(())).expect("estimate")
}

fn solve(sim: &SimulatedSession) -> Solution {
    solve_with(sim, &EstimateOptions::default())
}

/// Scene A (4 stations, 200 space + 20 verification samples, σ = 4e-5 rad).
fn good() -> SimulatedSession {
    simulate(&SceneConfig::preset_a())
}

/// Scene A with σ = 6e-3 rad: 150 times the noise.
fn noisy() -> SimulatedSession {
    let mut c = SceneConfig::preset_a();
    c.noise = NoiseModel { sigma: 6e-3, domain: NoiseDomain::Lh2 };
    simulate(&c)
}

fn default_verdict(sol: &Solution) -> Verdict {
    assess(sol, None, &UsableLimits::default())
}

#[test]
fn a_good_scene_is_usable_and_close_to_the_truth() {
    let sim = good();
    let sol = solve(&sim);
    let v = default_verdict(&sol);
    assert!(v.is_usable(), "{v}");
    assert_eq!(v.to_string(), "usable");
    assert_eq!(v.limits, UsableLimits::default());
    // usable means the stations really are where the solution says, within the σ limit
    for (b, t) in &sim.scene.world_from_bs {
        let d = (sol.world_from_bs[b].translation.vector - t.translation.vector).norm();
        assert!(d < v.limits.max_position_sigma_m, "BS id {b}: {d} m from the truth");
    }
}

#[test]
fn a_noisy_scene_is_not_usable_because_of_its_stations() {
    let sim = noisy();
    let sol = solve(&sim);
    let v = default_verdict(&sol);
    assert!(!v.is_usable());
    let too_large: Vec<_> = v
        .reasons
        .iter()
        .filter_map(|r| match r {
            NotUsable::StationSigmaTooLarge { bs, sigma_m, limit_m } => Some((*bs, *sigma_m, *limit_m)),
            _ => None,
        })
        .collect();
    assert!(!too_large.is_empty(), "{v}");
    for (bs, sigma, limit) in &too_large {
        assert_eq!(*limit, 0.010);
        assert!(*sigma > *limit);
        assert_eq!(Some(*sigma), sol.diagnostics.base_stations[bs].position_sigma_m);
    }
    // and the σ is honest: the stations really are off by that order
    let worst = sim
        .scene
        .world_from_bs
        .iter()
        .map(|(b, t)| (sol.world_from_bs[b].translation.vector - t.translation.vector).norm())
        .fold(0.0, f64::max);
    assert!(worst > 0.010, "worst station error {worst} m");
    let text = v.to_string();
    assert!(text.contains("position uncertain by") && text.contains("(limit 10.0 mm)"), "{text}");
}

#[test]
fn an_under_sampled_scene_is_not_usable() {
    // σ = 2e-3 rad, reference samples averaged over 50 packets (as cflib's
    // reader) and weighted so: with 200 space samples every station is
    // within the σ limit, with 4 they are not
    let scene = |space: usize| {
        let mut c = SceneConfig::preset_a();
        c.noise = NoiseModel { sigma: 2e-3, domain: NoiseDomain::Lh2 };
        c.reference_averaging = 50;
        c.space_samples = space;
        let sim = simulate(&c);
        let sol = solve_with(&sim, &EstimateOptions { reference_sample_weight: 50.0, ..Default::default() });
        (default_verdict(&sol), sol)
    };
    let sigma_reasons = |v: &Verdict| -> Vec<NotUsable> {
        v.reasons.iter().filter(|r| matches!(r, NotUsable::StationSigmaTooLarge { .. })).cloned().collect()
    };
    let (many, sol) = scene(200);
    assert!(sigma_reasons(&many).is_empty(), "{many}");
    assert!(sol.diagnostics.base_stations.values().all(|d| d.position_sigma_m.unwrap() < 0.010));
    let (few, sol) = scene(4);
    assert!(sol.termination().unwrap().is_converged(), "{:?}", sol.refine);
    let reasons = sigma_reasons(&few);
    assert!(!reasons.is_empty(), "{few}");
    for r in reasons {
        let NotUsable::StationSigmaTooLarge { bs, sigma_m, .. } = r else { unreachable!() };
        assert!(sigma_m > 0.010 && Some(sigma_m) == sol.diagnostics.base_stations[&bs].position_sigma_m);
    }
}

#[test]
fn limits_change_the_verdict() {
    let sim = good();
    let sol = solve(&sim);
    // tight σ: every station fails, in id order
    let tight = UsableLimits { max_position_sigma_m: 1e-6, ..Default::default() };
    let v = assess(&sol, None, &tight);
    let ids: Vec<_> = v
        .reasons
        .iter()
        .map(|r| match r {
            NotUsable::StationSigmaTooLarge { bs, limit_m, .. } => {
                assert_eq!(*limit_m, 1e-6);
                *bs
            }
            other => panic!("unexpected reason {other:?}"),
        })
        .collect();
    assert_eq!(ids, sol.world_from_bs.keys().copied().collect::<Vec<_>>());
    // the noisy scene passes limits loose enough for its errors
    let noisy_sol = solve(&noisy());
    assert!(!default_verdict(&noisy_sol).is_usable());
    let loose = UsableLimits { max_position_sigma_m: 1.0, max_verification_error_m: 1.0, require_convergence: true };
    let v = assess(&noisy_sol, None, &loose);
    assert!(v.is_usable(), "{v}");
}

#[test]
fn verification_errors_above_the_limit_fail() {
    let sim = good();
    let sol = solve(&sim);
    let judged = sol.diagnostics.verification.iter().filter(|s| s.crossing_beam_error_m.is_some()).count();
    assert!(judged >= 15, "{judged} verification samples judged");
    let limit = 1e-5;
    let v = assess(&sol, None, &UsableLimits { max_verification_error_m: limit, ..Default::default() });
    let [NotUsable::VerificationErrorTooLarge { worst_sample, error_m, above, judged: j, limit_m }] = v.reasons[..]
    else {
        panic!("{v:?}")
    };
    assert_eq!((j, limit_m), (judged, limit));
    let errors: Vec<f64> = sol.diagnostics.verification.iter().filter_map(|s| s.crossing_beam_error_m).collect();
    assert_eq!(above, errors.iter().filter(|e| **e > limit).count());
    assert_eq!(error_m, errors.iter().copied().fold(0.0, f64::max));
    assert_eq!(sim.session.samples[worst_sample].role, SampleRole::Verification);

    // verification samples evaluated separately: against the truth they
    // pass, against a geometry with one station 5 cm off they fail
    let verification = Session {
        deck: sim.session.deck,
        samples: sim.session.samples.iter().filter(|s| s.role == SampleRole::Verification).cloned().collect(),
    };
    let ok = evaluate(&verification, &sim.scene.world_from_bs);
    assert!(assess(&sol, Some(&ok), &UsableLimits::default()).is_usable());
    let mut off = sim.scene.world_from_bs.clone();
    let first = *off.keys().next().unwrap();
    off.insert(first, Pose::translation(0.05, 0.0, 0.0) * off[&first]);
    let bad = evaluate(&verification, &off);
    let v = assess(&sol, Some(&bad), &UsableLimits::default());
    assert!(
        matches!(v.reasons[..], [NotUsable::VerificationErrorTooLarge { error_m, limit_m, .. }] if error_m > limit_m),
        "{v:?}"
    );
    assert!(v.to_string().starts_with("verification: "), "{v}");
}

#[test]
fn an_unconverged_refinement_is_not_usable_unless_allowed() {
    let sim = good();
    let mut o = EstimateOptions::default();
    o.refine.max_iterations = 1;
    let sol = solve_with(&sim, &o);
    let t = sol.termination().expect("ran");
    assert!(!t.is_converged(), "{t:?}");
    let v = default_verdict(&sol);
    assert_eq!(v.reasons.first(), Some(&NotUsable::NotConverged { termination: t }), "{v}");
    assert!(v.to_string().starts_with("the refinement did not converge ("), "{v}");
    let lenient = UsableLimits { require_convergence: false, ..Default::default() };
    assert!(!assess(&sol, None, &lenient).reasons.iter().any(|r| matches!(r, NotUsable::NotConverged { .. })));

    // a numerical failure is never usable, and a refinement that never ran neither
    let mut failed = sol.clone();
    failed.refine.termination = Some(Termination::NumericalFailure);
    assert_eq!(
        assess(&failed, None, &lenient).reasons.first(),
        Some(&NotUsable::NotConverged { termination: Termination::NumericalFailure })
    );
    let mut not_run = sol;
    not_run.refine.termination = None;
    assert_eq!(assess(&not_run, None, &lenient).reasons.first(), Some(&NotUsable::NotRefined));
}

#[test]
fn unknown_sigma_unsolved_and_missing_stations_are_named() {
    let sim = good();
    let mut o = EstimateOptions::default();
    o.diagnostics.covariance = false;
    let sol = solve_with(&sim, &o);
    let v = default_verdict(&sol);
    let unknown: Vec<_> = v
        .reasons
        .iter()
        .map(|r| match r {
            NotUsable::StationSigmaUnknown { bs } => *bs,
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(unknown, sol.world_from_bs.keys().copied().collect::<Vec<_>>());
    assert!(v.to_string().starts_with("BS 1: position uncertainty unknown"), "{v}");

    // a station the samples see but the solution could not place (ids 0-3
    // are solved; id 6 stands for one left on an island)
    let mut sol = solve(&sim);
    sol.unestimated_base_stations = vec![6];
    let v = default_verdict(&sol);
    assert_eq!(v.reasons, vec![NotUsable::StationNotSolved { bs: 6 }]);
    assert!(v.to_string().starts_with("BS 7 is seen but not solved"), "{v}");

    sol.world_from_bs.clear();
    sol.unestimated_base_stations.clear();
    assert_eq!(default_verdict(&sol).reasons, vec![NotUsable::NoBaseStations]);
}

#[test]
fn one_station_is_a_guess() {
    let mut c = SceneConfig::preset_a();
    c.noise = NoiseModel { sigma: 0.0, domain: NoiseDomain::Lh2 };
    let sim = simulate(&c);
    let (one, bs) = single_station_session(&sim.session).expect("a station every reference sample sees");
    let geos = single_bs_geometries(&one, 1.0).expect("two candidates");
    let v = assess_single_station(&geos, &UsableLimits::default());
    assert_eq!(v.reasons, vec![NotUsable::OneStationGuess { bs, candidates: geos.len() }]);
    assert_eq!(geos.len(), 2);
    let text = v.to_string();
    assert!(text.starts_with(&format!("only BS {} is seen", bs + 1)) && text.contains("2 candidates"), "{text}");
    assert_eq!(assess_single_station(&[], &UsableLimits::default()).reasons, vec![NotUsable::NoBaseStations]);
}

#[test]
fn the_verdict_travels_as_tagged_json() {
    // the worker sends it to the page through serde; the tag names the reason
    let v = Verdict {
        reasons: vec![
            NotUsable::StationSigmaTooLarge { bs: 2, sigma_m: 0.02, limit_m: 0.01 },
            NotUsable::NotConverged { termination: Termination::MaxIterations { max: 5 } },
        ],
        limits: UsableLimits::default(),
    };
    let json = serde_json::to_value(&v).unwrap();
    assert_eq!(json["reasons"][0]["kind"], "station-sigma-too-large");
    assert_eq!(json["reasons"][0]["bs"], 2);
    assert_eq!(json["reasons"][1]["termination"]["kind"], "max-iterations");
    let back: Verdict = serde_json::from_value(json).unwrap();
    assert_eq!(back, v);
    assert_eq!(
        v.to_string(),
        "BS 3: position uncertain by 20.0 mm (limit 10.0 mm); the refinement did not converge (stopped at the iteration limit (5))"
    );
    // limits missing from a message take their defaults
    let l: UsableLimits = serde_json::from_str(r#"{"max_position_sigma_m":0.02}"#).unwrap();
    assert_eq!(l, UsableLimits { max_position_sigma_m: 0.02, ..Default::default() });
}

#[test]
fn each_reason_and_ending_names_its_kind_as_its_json_does() {
    // kind() is what a reader that does not decode the whole reason (the
    // page) keys on: it must be the tag the JSON form carries
    let reasons = [
        NotUsable::NotRefined,
        NotUsable::NotConverged { termination: Termination::Cancelled },
        NotUsable::NoBaseStations,
        NotUsable::StationNotSolved { bs: 4 },
        NotUsable::StationSigmaUnknown { bs: 5 },
        NotUsable::StationSigmaTooLarge { bs: 6, sigma_m: 0.02, limit_m: 0.01 },
        NotUsable::VerificationErrorTooLarge { worst_sample: 3, error_m: 0.02, above: 1, judged: 2, limit_m: 0.01 },
        NotUsable::OneStationGuess { bs: 7, candidates: 2 },
    ];
    for r in &reasons {
        let json = serde_json::to_value(r).unwrap();
        assert_eq!(json["kind"], r.kind(), "{r:?}");
        assert_eq!(json.get("bs").and_then(|b| b.as_u64()), r.station().map(u64::from), "{r:?}");
    }
    use lhgeo_geometry::refine::ConvergenceCriterion;
    let endings = [
        Termination::Converged { criterion: ConvergenceCriterion::ZeroCost { cost: 0.0 } },
        Termination::MaxIterations { max: 3 },
        Termination::Cancelled,
        Termination::Stalled { lambda: 1.0 },
        Termination::NumericalFailure,
    ];
    for t in &endings {
        assert_eq!(serde_json::to_value(t).unwrap()["kind"], t.kind(), "{t:?}");
    }
}
