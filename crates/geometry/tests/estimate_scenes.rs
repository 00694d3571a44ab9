//! The whole pipeline (crate::initial → refine → align → diagnostics) on the
//! simulator's seeded benchmark scenes, against the truth in the world frame.

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use lhgeo_geometry::estimate::{estimate, EstimateOptions, Solution};
use lhgeo_geometry::sim::{simulate, SceneConfig, SimulatedSession};
use lhgeo_geometry::{BsId, Pose};

struct Errors {
    pos_mean: f64,
    pos_max: f64,
    rot_max: f64,
}

fn errors(world_from_bs: &BTreeMap<BsId, Pose>, sim: &SimulatedSession) -> Errors {
    let mut e = Errors { pos_mean: 0.0, pos_max: 0.0, rot_max: 0.0 };
    for (b, t) in &sim.scene.world_from_bs {
        let p = world_from_bs.get(b).expect("every station estimated");
        let d = (p.translation.vector - t.translation.vector).norm();
        e.pos_mean += d / sim.scene.world_from_bs.len() as f64;
        e.pos_max = e.pos_max.max(d);
        e.rot_max = e.rot_max.max(p.rotation.angle_to(&t.rotation));
    }
    e
}

/// Reference samples are averages of `reference_averaging` packets: weight them so.
fn opts(config: &SceneConfig) -> EstimateOptions {
    EstimateOptions { reference_sample_weight: config.reference_averaging as f64, ..Default::default() }
}

fn solve(sim: &SimulatedSession, opts: &EstimateOptions) -> Solution {
    estimate(&sim.session, opts, &mut |_| ControlFlow::Continue(())).expect("estimate")
}

/// The initial estimate alone, aligned and scaled the same way (0 LM iterations).
fn initial_only(sim: &SimulatedSession, config: &SceneConfig) -> Solution {
    let mut o = opts(config);
    o.refine.max_iterations = 0;
    o.robust.reject_sigmas = None;
    solve(sim, &o)
}

/// Solve a scene (reference samples averaged like cflib's reader, 50 packets)
/// and check it against the truth and against the initial estimate alone.
fn check_scene(mut config: SceneConfig, max_pos_m: f64, min_kept: f64) -> (Solution, Errors) {
    config.reference_averaging = 50;
    let sim = simulate(&config);
    let s = solve(&sim, &opts(&config));
    let e = errors(&s.world_from_bs, &sim);
    let e0 = errors(&initial_only(&sim, &config).world_from_bs, &sim);
    assert!(s.termination().unwrap().is_converged(), "{:?}", s.refine);
    assert!(e.pos_max < max_pos_m, "max position error {} m (mean {})", e.pos_max, e.pos_mean);
    assert!(e0.pos_max > 3.0 * e.pos_max && e0.pos_max > max_pos_m, "initial {} vs solved {}", e0.pos_max, e.pos_max);
    let estimation = sim.session.samples.iter().filter(|x| x.role != lhgeo_geometry::SampleRole::Verification).count();
    let kept = s.world_from_cf.len() as f64 / estimation as f64;
    assert!(kept >= min_kept, "kept {kept}");
    (s, e)
}

#[test]
fn scene_a_four_stations() {
    let (s, e) = check_scene(SceneConfig::preset_a(), 3e-4, 0.99);
    assert!(e.rot_max < 1e-4, "rotation {}", e.rot_max);
    assert!(s.diagnostics.verification_crossing_beam.is_some());
    for d in s.diagnostics.base_stations.values() {
        assert!(d.weak.is_empty(), "{:?}", d.weak);
    }
}

#[test]
fn scene_c_noisy_keeps_samples() {
    // σ = 2e-4 rad: cflib rejects 76 % of the samples here; we keep ≥ 95 %
    check_scene(SceneConfig::preset_c(), 1.5e-3, 0.95);
}

#[test]
fn outlier_scene_is_close_to_the_clean_one() {
    let mut clean = SceneConfig::preset_outliers();
    clean.outliers.fraction = 0.0;
    let (_, e_clean) = check_scene(clean, 3e-4, 0.99);
    let (s, e) = check_scene(SceneConfig::preset_outliers(), 3e-4, 0.95);
    assert!(!s.rejected_observations.is_empty());
    // the twin shares every noise draw (sim docs), so the ratio is the
    // outliers' own effect; issue 3 asks ≤ 1.2
    assert!(e.pos_mean < 1.2 * e_clean.pos_mean, "outliers {} clean {}", e.pos_mean, e_clean.pos_mean);
}

#[test]
fn multi_room_chain() {
    check_scene(SceneConfig::preset_multi_room(), 2e-3, 0.95);
}

#[test]
fn scene_b_eight_stations_at_most_four_visible() {
    check_scene(SceneConfig::preset_b(), 6e-4, 0.98);
}

#[test]
fn weakly_observed_station_is_flagged() {
    // drop almost every observation of station 3
    let mut config = SceneConfig::preset_a();
    config.reference_averaging = 50;
    let mut sim = simulate(&config);
    lhgeo_geometry::sim::thin_station(&mut sim.session, 3, 4);
    let s = solve(&sim, &opts(&config));
    let d = &s.diagnostics.base_stations[&3];
    assert!(d.weak.iter().any(|w| matches!(w, lhgeo_geometry::diagnostics::Weakness::FewSamples { .. })), "{d:?}");
    assert!(s.diagnostics.base_stations[&0].weak.is_empty());
    assert!(d.position_sigma_m.unwrap() > s.diagnostics.base_stations[&0].position_sigma_m.unwrap());
    // the shape of its uncertainty: principal σ's that make up the total,
    // orthonormal axes, an angle to its line of sight
    let u = d.position_uncertainty.expect("a covariance");
    let total: f64 = u.sigmas_m.iter().map(|x| x * x).sum();
    assert!((total.sqrt() - d.position_sigma_m.unwrap()).abs() < 1e-9 * total.sqrt(), "{u:?}");
    assert!(u.sigmas_m[0] >= u.sigmas_m[1] && u.sigmas_m[1] >= u.sigmas_m[2]);
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| u.axes[i][k] * u.axes[j][k]).sum();
            assert!((dot - if i == j { 1.0 } else { 0.0 }).abs() < 1e-9, "{u:?}");
        }
    }
    let a = u.major_axis_to_line_of_sight_rad.expect("samples see it");
    assert!((0.0..=std::f64::consts::FRAC_PI_2 + 1e-12).contains(&a));
    println!(
        "station 3: σ {:?} mm, largest {:.0}° from its line of sight",
        u.sigmas_m.map(|x| x * 1e3),
        a.to_degrees()
    );
}

#[test]
fn noise_sweep_errors_follow_the_predicted_sigma() {
    use lhgeo_geometry::sim::{NoiseDomain, NoiseModel};
    let mut prev_err = 0.0;
    for sigma in [0.0, 1e-5, 4e-5, 1e-4, 2e-4] {
        let mut c = SceneConfig::preset_a();
        c.reference_averaging = 50;
        c.noise = NoiseModel { sigma, domain: NoiseDomain::Lh1 };
        let sim = simulate(&c);
        let s = solve(&sim, &opts(&c));
        assert!(s.termination().unwrap().is_converged(), "σ {sigma}: {:?}", s.refine);
        let e = errors(&s.world_from_bs, &sim);
        if sigma == 0.0 {
            assert!(e.pos_max < 1e-7, "noise-free error {}", e.pos_max);
            continue;
        }
        // the covariance-predicted σ of every station bounds its error (5σ), and errors grow with σ
        for (b, d) in &s.diagnostics.base_stations {
            let err = (s.world_from_bs[b].translation.vector - sim.scene.world_from_bs[b].translation.vector).norm();
            let sd = d.position_sigma_m.unwrap();
            assert!(err < 5.0 * sd, "σ {sigma} bs {b}: err {err} sd {sd}");
        }
        assert!((s.diagnostics.sigma_rad / sigma - 1.0).abs() < 0.15, "σ̂ {} vs {sigma}", s.diagnostics.sigma_rad);
        assert!(e.pos_mean > prev_err, "σ {sigma}: {} not above {}", e.pos_mean, prev_err);
        prev_err = e.pos_mean;
    }
}

#[test]
fn evaluate_explains_the_truth_and_spots_a_moved_station() {
    use lhgeo_geometry::diagnostics::evaluate;
    let mut c = SceneConfig::preset_a();
    c.noise = lhgeo_geometry::sim::NoiseModel { sigma: 4e-5, domain: lhgeo_geometry::sim::NoiseDomain::Lh1 };
    let sim = simulate(&c);
    let good = evaluate(&sim.session, &sim.scene.world_from_bs);
    let rms = good.residual_rms_rad.unwrap();
    assert!(rms < 4e-5 && rms > 2e-5, "rms {rms}");
    assert!(good.crossing_beam.unwrap().mean < 2e-3);
    assert_eq!(good.samples.len(), sim.session.samples.len());
    let mut moved = sim.scene.world_from_bs.clone();
    moved.get_mut(&2).unwrap().translation.vector.x += 0.05;
    let bad = evaluate(&sim.session, &moved);
    let r2 = bad.base_stations[&2].residual_rms_rad;
    let r0 = bad.base_stations[&0].residual_rms_rad;
    assert!(r2 > 5.0 * good.base_stations[&2].residual_rms_rad, "moved {r2}");
    assert!(r2 > r0, "moved {r2} other {r0}");
    // a geometry missing a station: its observations are ignored and listed
    let mut partial = sim.scene.world_from_bs.clone();
    partial.remove(&1);
    let ev = evaluate(&sim.session, &partial);
    assert!(ev.samples.iter().any(|s| s.unknown_base_stations == vec![1]));
    assert!(!ev.base_stations.contains_key(&1));
}

#[test]
fn partial_refine_holds_chosen_stations() {
    let mut c = SceneConfig::preset_a();
    c.reference_averaging = 50;
    let sim = simulate(&c);
    let mut o = opts(&c);
    o.fixed_base_stations = vec![1];
    let s = solve(&sim, &o);
    let free = solve(&sim, &opts(&c));
    // the held station keeps its initial raw pose; the others still converge near the truth
    let init = initial_only(&sim, &c);
    let raw = |sol: &Solution, b: BsId| sol.alignment.raw_pose(&sol.world_from_bs[&b]);
    let d = (raw(&s, 1).translation.vector - raw(&init, 1).translation.vector).norm();
    assert!(d < 1e-9, "held station moved {d}");
    assert!(s.termination().unwrap().is_usable());
    let e = errors(&s.world_from_bs, &sim);
    let e_free = errors(&free.world_from_bs, &sim);
    assert!(e.pos_max > e_free.pos_max, "holding a station at its initial pose costs accuracy");
    assert!(e.pos_max < 0.05);
}

#[test]
fn reference_weight_is_estimated_from_the_residuals() {
    let mut c = SceneConfig::preset_a();
    c.reference_averaging = 50;
    c.xy_plane_samples = 6;
    c.noise = lhgeo_geometry::sim::NoiseModel { sigma: 4e-5, domain: lhgeo_geometry::sim::NoiseDomain::Lh1 };
    let sim = simulate(&c);
    let o = EstimateOptions { reference_sample_weight_auto: true, ..Default::default() };
    let s = solve(&sim, &o);
    let w = s.reference_sample_weight;
    // 9 reference samples: the variance ratio is estimated to a few tens of percent
    assert!(w > 25.0 && w < 100.0, "estimated weight {w}");
    let e = errors(&s.world_from_bs, &sim);
    let e_fixed = errors(&solve(&sim, &opts(&c)).world_from_bs, &sim);
    assert!(e.pos_max < 1.5 * e_fixed.pos_max, "auto {} vs known weight {}", e.pos_max, e_fixed.pos_max);
}

#[test]
fn samples_the_initial_estimate_dropped_are_readmitted_when_consistent() {
    let mut c = SceneConfig::preset_c();
    c.reference_averaging = 50;
    let sim = simulate(&c);
    // An initial estimate far stricter than the noise (as on real data,
    // where the pose-distance model is optimistic): it rejects whole samples
    // and observations that the refined stations explain.
    let mut on = opts(&c);
    on.initial.n_sigma = 1.0;
    on.initial.adaptive_tolerance = false;
    let mut off = on.clone();
    off.robust.readmit = false;
    let s_off = solve(&sim, &off);
    let s_on = solve(&sim, &on);
    let dropped_by_initial = |s: &Solution| {
        s.rejected_samples
            .iter()
            .filter(|r| matches!(r.reason, lhgeo_geometry::estimate::RejectReason::Initial { .. }))
            .count()
            + s.rejected_observations
                .iter()
                .filter(|r| matches!(r.reason, lhgeo_geometry::estimate::ObservationRejectReason::Initial { .. }))
                .count()
    };
    assert!(dropped_by_initial(&s_off) > 0, "the scene should exercise re-admission");
    assert!(dropped_by_initial(&s_on) < dropped_by_initial(&s_off));
    assert!(s_on.world_from_cf.len() > s_off.world_from_cf.len(), "whole samples come back");
    let (e_on, e_off) = (errors(&s_on.world_from_bs, &sim), errors(&s_off.world_from_bs, &sim));
    assert!(e_on.pos_mean < 1.2 * e_off.pos_mean, "on {} off {}", e_on.pos_mean, e_off.pos_mean);
}

#[test]
fn warm_start_with_a_new_station_falls_back_to_the_initial_estimate() {
    use lhgeo_geometry::estimate::{drive, Estimator};
    let mut c = SceneConfig::preset_a();
    c.reference_averaging = 50;
    let sim = simulate(&c);
    // the previous session never saw station 3
    let mut before = sim.session.clone();
    for s in before.samples.iter_mut() {
        s.angles.remove(&3);
    }
    before.samples.retain(|s| s.angles.len() >= 2);
    let prev = solve(&SimulatedSession { session: before, ..sim.clone() }, &opts(&c));
    assert!(!prev.world_from_bs.contains_key(&3));
    let mut e = Estimator::warm_start(sim.session.clone(), opts(&c), &prev).unwrap();
    drive(&mut e, &mut |_| ControlFlow::Continue(())).unwrap();
    let s = e.into_solution().unwrap();
    assert!(s.world_from_bs.contains_key(&3));
    assert!(errors(&s.world_from_bs, &sim).pos_max < 3e-4);
}

/// A persistent reflection in a static reference sample (one sensor of one
/// station off for the whole recording, so the import's packet filter cannot
/// drop it) must not drag the frame: the estimator removes that observation
/// and keeps the sample.
#[test]
fn reflection_in_a_reference_sample_is_removed_not_fitted() {
    use lhgeo_geometry::estimate::ObservationRejectReason;
    use lhgeo_geometry::SampleRole;
    let mut config = SceneConfig::preset_a();
    config.reference_averaging = 50;
    let clean = simulate(&config);
    for role in [SampleRole::Origin, SampleRole::XAxis, SampleRole::XyPlane] {
        let i = clean.session.samples.iter().position(|s| s.role == role).unwrap();
        assert!(clean.session.samples[i].angles.len() >= 3, "{role:?} sees {}", clean.session.samples[i].angles.len());
        let mut sim = clean.clone();
        let (&bs, v) = sim.session.samples[i].angles.iter_mut().next().unwrap();
        // 0.01°: ~25 σ of an averaged sample, too small for the initial
        // estimate's consensus to notice; fitted, it doubles the error
        v.0[2].horizontal += 0.01f64.to_radians();
        let s = solve(&sim, &opts(&config));
        let (e, e_clean) =
            (errors(&s.world_from_bs, &sim), errors(&solve(&clean, &opts(&config)).world_from_bs, &clean));
        assert!(s.termination().unwrap().is_converged(), "{role:?}: {:?}", s.refine);
        assert!(s.world_from_cf.contains_key(&i), "{role:?} sample kept");
        assert!(
            s.rejected_observations.iter().any(|r| r.session_index == i
                && r.bs == bs
                && matches!(r.reason, ObservationRejectReason::Residual { .. })),
            "{role:?}: the reflected observation is listed as rejected: {:?}",
            s.rejected_observations.iter().filter(|r| r.session_index == i).collect::<Vec<_>>()
        );
        assert!(
            e.pos_mean < 1.15 * e_clean.pos_mean,
            "{role:?}: error {} m vs clean {} m",
            e.pos_mean,
            e_clean.pos_mean
        );
    }
}

/// The page re-solves after every sample, warm-started: a reflection in the
/// newly added samples is still removed (the warm start skips the robust
/// round and goes to least squares and the rejection at once), and the
/// result equals the cold solve of the same session.
#[test]
fn warm_start_rejects_a_reflection_in_the_new_samples() {
    use lhgeo_geometry::estimate::{drive, Estimator};
    use lhgeo_geometry::SampleRole;
    let mut c = SceneConfig::preset_a();
    c.reference_averaging = 50;
    let mut sim = simulate(&c);
    let space: Vec<usize> =
        (0..sim.session.samples.len()).filter(|&i| sim.session.samples[i].role == SampleRole::Space).collect();
    // the last 5 space samples are the new ones; one of them has a 1° reflection
    let new = &space[space.len() - 5..];
    let (&bs, v) = sim.session.samples[new[2]].angles.iter_mut().next().unwrap();
    v.0[1].vertical += 1f64.to_radians();
    let mut before = sim.session.clone();
    before.samples.drain(new[0]..=new[4]);
    let prev = solve(&SimulatedSession { session: before, ..sim.clone() }, &opts(&c));
    let mut e = Estimator::warm_start(sim.session.clone(), opts(&c), &prev).unwrap();
    drive(&mut e, &mut |_| ControlFlow::Continue(())).unwrap();
    let warm = e.into_solution().unwrap();
    assert!(warm.termination().unwrap().is_converged(), "{:?}", warm.refine);
    assert!(
        warm.rejected_observations.iter().any(|r| r.session_index == new[2] && r.bs == bs),
        "the reflection is rejected: {:?}",
        warm.rejected_observations
    );
    let cold = solve(&sim, &opts(&c));
    for (b, p) in &cold.world_from_bs {
        let d = (warm.world_from_bs[b].translation.vector - p.translation.vector).norm();
        // same observations up to the rejection decisions: within a tenth of σ (~0.1 mm)
        assert!(d < 1e-5, "station {b}: warm and cold differ by {d} m");
    }
}

/// A noisy hall (6 stations on a 5.9 m ring, σ = 5.6e-4 rad, 31 %
/// dropouts, single-shot reference samples; scene 10193 of `cargo bench …
/// -- stress-harsh`): the raw frame keeps drifting along a direction the
/// alignment discards, so the plain LM tests never pass within 100
/// iterations. The aligned-geometry test ends the round, with the same
/// geometry as 300 iterations without it.
#[test]
fn a_drifting_raw_frame_ends_by_the_aligned_geometry_test() {
    use lhgeo_geometry::refine::{ConvergenceCriterion, Termination};
    use lhgeo_geometry::sim::{BsLayout, NoiseDomain, NoiseModel, OutlierModel, Ring};
    let mut c = SceneConfig::preset_a();
    c.seed = 10193;
    c.layout = BsLayout::Ring(Ring {
        count: 6,
        radius: 5.85815756455761,
        height: 2.972565992102477,
        center: [0.0, 0.0],
        aim_at: [0.0, 0.0, 0.5],
        jitter_position: 0.2,
        jitter_angle: 5f64.to_radians(),
        phase: 0.2559663451720991,
    });
    c.volume_min = [-4.100710295190327, -4.100710295190327, 0.0];
    c.volume_max = [4.100710295190327, 4.100710295190327, 2.0];
    c.space_samples = 405;
    c.verification_samples = 10;
    c.xy_plane_samples = 3;
    c.origin_yaw = -1.1297120667013925;
    c.noise = NoiseModel { sigma: 0.000556035725202662, domain: NoiseDomain::Lh2 };
    c.dropout = 0.3072967419515587;
    c.outliers = OutlierModel { fraction: 0.03051869266957983, max_offset: 3f64.to_radians() };
    c.visibility.max_range = 12.0;
    let sim = simulate(&c);
    let with = solve(&sim, &opts(&c));
    assert!(
        matches!(
            with.termination(),
            Some(Termination::Converged { criterion: ConvergenceCriterion::AlignedGeometryTolerance { .. } })
        ),
        "{:?} after {} iterations",
        with.termination(),
        with.refine.iterations
    );
    let mut off = opts(&c);
    off.aligned_step_tolerance = 0.0;
    off.refine.max_iterations = 300;
    let without = solve(&sim, &off);
    assert!(without.refine.iterations > with.refine.iterations);
    let moved = with
        .world_from_bs
        .iter()
        .map(|(b, p)| (p.translation.vector - without.world_from_bs[b].translation.vector).norm())
        .fold(0.0, f64::max);
    assert!(moved < 1e-4, "the stations differ by {moved} m");
}

/// A scene of the bench's stress-harsh run (benches/solver.rs, `stress`):
/// stations on a ring aimed at the middle, the volume 0.7 of the radius,
/// LH2 noise `sigma`, dropouts and 3° reflections as drawn there.
struct Harsh {
    seed: u64,
    count: usize,
    radius: f64,
    height: f64,
    phase: f64,
    space_samples: usize,
    xy_plane_samples: usize,
    origin_yaw: f64,
    sigma: f64,
    reference_averaging: usize,
    dropout: f64,
    outliers: f64,
    at_most_four: bool,
}

fn harsh_scene(h: &Harsh) -> SceneConfig {
    use lhgeo_geometry::sim::{BsLayout, NoiseDomain, NoiseModel, OutlierModel, Ring};
    let mut c = SceneConfig::preset_a();
    c.seed = h.seed;
    c.layout = BsLayout::Ring(Ring {
        count: h.count,
        radius: h.radius,
        height: h.height,
        center: [0.0, 0.0],
        aim_at: [0.0, 0.0, 0.5],
        jitter_position: 0.2,
        jitter_angle: 5f64.to_radians(),
        phase: h.phase,
    });
    let half = h.radius * 0.7;
    c.volume_min = [-half, -half, 0.0];
    c.volume_max = [half, half, 2.0];
    c.visibility.max_range = (2.0 * h.radius + 2.0).min(12.0);
    c.noise = NoiseModel { sigma: h.sigma, domain: NoiseDomain::Lh2 };
    c.dropout = h.dropout;
    c.outliers = OutlierModel { fraction: h.outliers, max_offset: 3f64.to_radians() };
    c.space_samples = h.space_samples;
    c.verification_samples = 10;
    c.max_bs_per_space_sample = if h.at_most_four { Some(4) } else { None };
    c.origin_yaw = h.origin_yaw;
    c.xy_plane_samples = h.xy_plane_samples;
    c.reference_averaging = h.reference_averaging;
    c
}

/// Solve a [`Harsh`] scene: converged, every station within the stress
/// run's limits (5 cm, 1°).
fn check_harsh(h: &Harsh) -> Solution {
    let c = harsh_scene(h);
    let sim = simulate(&c);
    let s = solve(&sim, &opts(&c));
    let e = errors(&s.world_from_bs, &sim);
    println!(
        "seed {}: {} iterations, max {:.4} m / {:.3}°",
        h.seed,
        s.refine.iterations,
        e.pos_max,
        e.rot_max.to_degrees()
    );
    assert!(s.termination().unwrap().is_converged(), "{:?}", s.refine);
    assert!(e.pos_max < 0.05 && e.rot_max < 1f64.to_radians(), "max {} m, {}°", e.pos_max, e.rot_max.to_degrees());
    s
}

/// stress-harsh seed 10431: 10 stations on a 7 m ring, LH2 noise 4.3e-4
/// rad, 34 % dropouts, 14 % reflections. The initial estimate puts one
/// station on the mirrored branch (157° off, its pair link "agreeing" in
/// every sample at that noise); the refinement used to converge there, that
/// station 15 m off and its observations rejected. It is placed again from
/// the refined deck poses after the first round
/// (Estimator::replace_misplaced_stations).
#[test]
fn a_station_the_initial_estimate_mirrored_is_placed_again() {
    check_harsh(&Harsh {
        seed: 10431,
        count: 10,
        radius: 7.02574026342473,
        height: 3.692628209985809,
        phase: 0.07613893569030777,
        space_samples: 238,
        xy_plane_samples: 2,
        origin_yaw: -2.6816502398982958,
        sigma: 0.00042940266122076576,
        reference_averaging: 50,
        dropout: 0.3431133563026129,
        outliers: 0.14165317468492766,
        at_most_four: false,
    });
}

/// stress-harsh seed 10341: 7 stations on a 7.6 m ring, LH2 noise 4.5e-4
/// rad, single-packet reference samples. The scene turned about the origin
/// sample (the gauge) a few centimetres per iteration, the aligned stations
/// still, and ran out of iterations (131); the gauge step
/// (Estimator::regauge) takes it along that valley at once.
#[test]
fn a_scene_turning_about_its_origin_sample_converges() {
    let s = check_harsh(&Harsh {
        seed: 10341,
        count: 7,
        radius: 7.571657689218838,
        height: 2.37157526368146,
        phase: 4.058981742863024,
        space_samples: 481,
        xy_plane_samples: 4,
        origin_yaw: 1.9850880077845838,
        sigma: 0.00045392516964629255,
        reference_averaging: 1,
        dropout: 0.37499702041498106,
        outliers: 0.09423395346214924,
        at_most_four: true,
    });
    assert!(s.refine.iterations < 100, "{} iterations", s.refine.iterations);
}

/// stress-harsh seed 10456: 3 stations on a 5.3 m ring, LH2 noise 2.8e-4
/// rad, 30 % dropouts, single-packet reference samples. At the widened
/// tolerances of the initial estimate (a radian, metres) a wrong relative
/// pose of one pair was agreed by all 28 of its samples, the right one by
/// 27: that station started 144° off and the refinement converged there,
/// 7.5 m off. Such a contested vote goes to the upright prior
/// (crate::initial, pair_pose).
#[test]
fn a_pair_vote_the_tolerances_cannot_decide_goes_to_the_upright_prior() {
    let h = Harsh {
        seed: 10456,
        count: 3,
        radius: 5.335307982790777,
        height: 2.3265283098819167,
        phase: 1.5310863094829763,
        space_samples: 77,
        xy_plane_samples: 1,
        origin_yaw: 2.884990822979714,
        sigma: 0.00027729894179088615,
        reference_averaging: 1,
        dropout: 0.3013100022150704,
        outliers: 0.041738686525718285,
        at_most_four: true,
    };
    let c = harsh_scene(&h);
    let sim = simulate(&c);
    // the initial estimate in the world frame through the true origin pose
    // (its raw frame is the origin sample's deck frame): 7.5° (was 144°)
    let ie = lhgeo_geometry::initial::initial_estimate(&sim.session, &opts(&c).initial).expect("initial estimate");
    let origin = sim.session.samples.iter().position(|s| s.role == lhgeo_geometry::SampleRole::Origin).unwrap();
    let world_from_raw = sim.true_world_from_cf[origin];
    let e0 = errors(&ie.world_from_bs.iter().map(|(b, p)| (*b, world_from_raw * p)).collect(), &sim);
    assert!(e0.rot_max < 15f64.to_radians(), "initial estimate {}° off", e0.rot_max.to_degrees());
    check_harsh(&h);
}
