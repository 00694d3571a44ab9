//! The pipeline (validate → refine → reject → align → scale → diagnostics)
//! on seeded synthetic sessions, from a perturbed-truth initial guess, plus
//! typed errors on degenerate input.

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use lhgeo_geometry::estimate::{EstimateError, EstimateOptions, Estimator, InitialGuess, Stage};
use lhgeo_geometry::model::lh1_of_point;
use lhgeo_geometry::so3;
use lhgeo_geometry::{BsId, BsVectors, DeckGeometry, Lh1Angles, Pose, Sample, SampleRole, Session};
use nalgebra::{Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

struct Truth {
    session: Session,
    true_world_from_bs: BTreeMap<BsId, Pose>,
    true_world_from_cf: Vec<Pose>,
}

fn aim(bs: Vector3<f64>, target: Vector3<f64>) -> UnitQuaternion<f64> {
    let d = (target - bs).normalize();
    UnitQuaternion::from_euler_angles(0.0, -d.z.asin(), d.y.atan2(d.x))
}

fn angles(bs: &Pose, cf: &Pose, deck: &DeckGeometry, noise: &mut dyn FnMut() -> f64) -> BsVectors {
    let mut a = [Lh1Angles { horizontal: 0.0, vertical: 0.0 }; 4];
    for (ak, sensor) in a.iter_mut().zip(&deck.sensors) {
        let mut l = lh1_of_point(&(bs.inverse() * (cf * sensor)));
        l.horizontal += noise();
        l.vertical += noise();
        *ak = l;
    }
    BsVectors(a)
}

fn session(seed: u64, n_bs: usize, n_space: usize, sigma: f64, outlier_rate: f64) -> Truth {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let deck = DeckGeometry::default();
    let true_world_from_bs: BTreeMap<BsId, Pose> = (0..n_bs)
        .map(|i| {
            let a = i as f64 / n_bs as f64 * std::f64::consts::TAU + 0.4;
            let p = Vector3::new(2.9 * a.cos(), 2.9 * a.sin(), 3.0);
            (i as BsId, Pose::from_parts(Translation3::from(p), aim(p, Vector3::new(0.0, 0.0, 0.8))))
        })
        .collect();
    let normal = Normal::new(0.0, sigma.max(1e-300)).unwrap();
    let mut samples = Vec::new();
    let mut true_world_from_cf = Vec::new();
    let mut add = |role: SampleRole, cf: Pose, rng: &mut ChaCha8Rng| {
        let mut map = BTreeMap::new();
        for (b, bs) in &true_world_from_bs {
            let mut v = angles(bs, &cf, &deck, &mut || if sigma > 0.0 { normal.sample(rng) } else { 0.0 });
            if role == SampleRole::Space && rng.random_bool(outlier_rate) {
                let k = rng.random_range(0..4);
                v.0[k].horizontal += rng.random_range(-0.052..0.052);
                v.0[k].vertical += rng.random_range(-0.052..0.052);
            }
            map.insert(*b, v);
        }
        samples.push(Sample { role, angles: map, time_s: None, observations: Vec::new() });
        true_world_from_cf.push(cf);
    };
    let yaw = |y: f64, p: Vector3<f64>| {
        Pose::from_parts(Translation3::from(p), UnitQuaternion::from_euler_angles(0.0, 0.0, y))
    };
    add(SampleRole::Origin, yaw(0.3, Vector3::zeros()), &mut rng);
    add(SampleRole::XAxis, yaw(-0.2, Vector3::new(1.0, 0.0, 0.0)), &mut rng);
    add(SampleRole::XyPlane, yaw(1.0, Vector3::new(0.4, 1.3, 0.0)), &mut rng);
    add(SampleRole::XyPlane, yaw(2.0, Vector3::new(-1.1, -0.6, 0.0)), &mut rng);
    for i in 0..n_space + 10 {
        let t = Vector3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(0.0..2.0));
        let r = UnitQuaternion::from_euler_angles(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(-3.1..3.1),
        );
        let role = if i < n_space { SampleRole::Space } else { SampleRole::Verification };
        add(role, Pose::from_parts(Translation3::from(t), r), &mut rng);
    }
    Truth { session: Session { deck, samples }, true_world_from_bs, true_world_from_cf }
}

/// Truth expressed in the raw frame (origin deck frame), perturbed.
fn guess(t: &Truth, seed: u64, rot: f64, pos: f64) -> InitialGuess {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let raw_from_world = t.true_world_from_cf[0].inverse();
    let pert = |p: Pose, rng: &mut ChaCha8Rng| {
        let mut d = Vector6::zeros();
        for i in 0..3 {
            d[i] = rot * rng.random_range(-1.0..1.0);
            d[i + 3] = pos * rng.random_range(-1.0..1.0);
        }
        so3::oplus(&p, &d)
    };
    InitialGuess {
        world_from_bs: t.true_world_from_bs.iter().map(|(b, p)| (*b, pert(raw_from_world * p, &mut rng))).collect(),
        world_from_cf: t
            .true_world_from_cf
            .iter()
            .enumerate()
            .map(|(i, p)| Some(if i == 0 { Pose::identity() } else { pert(raw_from_world * p, &mut rng) }))
            .collect(),
        ..Default::default()
    }
}

fn max_error(world_from_bs: &BTreeMap<BsId, Pose>, t: &Truth) -> f64 {
    world_from_bs
        .iter()
        .map(|(b, p)| (p.translation.vector - t.true_world_from_bs[b].translation.vector).norm())
        .fold(0.0, f64::max)
}

fn run(t: &Truth, g: InitialGuess, opts: EstimateOptions) -> lhgeo_geometry::estimate::Solution {
    let mut e = Estimator::with_initial(t.session.clone(), opts, g).unwrap();
    let mut stages = Vec::new();
    while !e.is_done() {
        stages.push(e.step().unwrap().stage);
    }
    assert_eq!(stages.first(), Some(&Stage::InitialEstimate));
    assert!(stages.contains(&Stage::Refining) && stages.contains(&Stage::Aligning));
    assert_eq!(stages.last(), Some(&Stage::Diagnostics));
    e.into_solution().unwrap()
}

#[test]
fn clean_scene_is_solved_well_beyond_the_initial_guess() {
    let t = session(1, 4, 200, 4e-5, 0.0);
    let g = guess(&t, 2, 0.01, 0.02);
    // the guess, aligned with its own reference samples, is centimetres off
    let mut init_only = EstimateOptions::default();
    init_only.refine.max_iterations = 0;
    let s0 = run(&t, g.clone(), init_only);
    let s = run(&t, g, EstimateOptions::default());
    let e0 = max_error(&s0.world_from_bs, &t);
    let e = max_error(&s.world_from_bs, &t);
    assert!(s.termination().unwrap().is_converged(), "{:?}", s.refine);
    assert!(e < 1e-3, "solved error {e}");
    assert!(e0 > 10.0 * e && e0 > 5e-3, "initial {e0} vs solved {e}");
    assert!(s.rejected_samples.is_empty() && s.rejected_observations.is_empty());
    assert_eq!(s.world_from_cf.len(), 204);
    let d = &s.diagnostics;
    assert_eq!(d.verification.len(), 10);
    assert!(d.verification_crossing_beam.unwrap().mean < 2e-3);
    assert!((d.sigma_rad / 4e-5 - 1.0).abs() < 0.1, "sigma {}", d.sigma_rad);
    for (b, bd) in &d.base_stations {
        assert_eq!(bd.sample_count, 204, "bs {b}");
        assert!(bd.weak.is_empty(), "bs {b}: {:?}", bd.weak);
        let sd = bd.position_sigma_m.unwrap();
        let err = (s.world_from_bs[b].translation.vector - t.true_world_from_bs[b].translation.vector).norm();
        assert!(err < 5.0 * sd, "bs {b}: err {err} sd {sd}");
    }
    // serde round trip of the whole solution
    let json = serde_json::to_string(&s).unwrap();
    let back: lhgeo_geometry::estimate::Solution = serde_json::from_str(&json).unwrap();
    assert_eq!(back.world_from_bs.len(), 4);
}

#[test]
fn outliers_are_rejected_and_do_not_drag_the_solution() {
    let clean = session(3, 4, 200, 4e-5, 0.0);
    let dirty = session(3, 4, 200, 4e-5, 0.05);
    let e_clean =
        max_error(&run(&clean, guess(&clean, 4, 0.01, 0.02), EstimateOptions::default()).world_from_bs, &clean);
    let s = run(&dirty, guess(&dirty, 4, 0.01, 0.02), EstimateOptions::default());
    let e = max_error(&s.world_from_bs, &dirty);
    assert!(!s.rejected_observations.is_empty());
    assert!(e < 1.5 * e_clean.max(1e-4), "dirty {e} clean {e_clean}");
    // without robustness the same data is much worse
    let mut plain = EstimateOptions::default();
    plain.robust.loss = lhgeo_geometry::estimate::LossKind::Squared;
    plain.robust.reject_sigmas = None;
    let e_plain = max_error(&run(&dirty, guess(&dirty, 4, 0.01, 0.02), plain).world_from_bs, &dirty);
    assert!(e_plain > 3.0 * e, "plain {e_plain} robust {e}");
}

#[test]
fn warm_start_after_adding_samples() {
    let t = session(5, 4, 120, 4e-5, 0.0);
    let mut first = t.session.clone();
    first.samples.truncate(60);
    let mut g = guess(&t, 6, 0.01, 0.02);
    g.world_from_cf.truncate(60);
    let mut e = Estimator::with_initial(first, EstimateOptions::default(), g).unwrap();
    lhgeo_geometry::estimate::drive(&mut e, &mut |_| ControlFlow::Continue(())).unwrap();
    let s1 = e.into_solution().unwrap();
    let mut w = Estimator::warm_start(t.session.clone(), EstimateOptions::default(), &s1).unwrap();
    lhgeo_geometry::estimate::drive(&mut w, &mut |_| ControlFlow::Continue(())).unwrap();
    let s2 = w.into_solution().unwrap();
    assert!(s2.termination().unwrap().is_converged());
    assert_eq!(s2.world_from_cf.len(), 124);
    assert!(max_error(&s2.world_from_bs, &t) < 1e-3);
    assert!(s2.refine.iterations < 30, "{:?}", s2.refine);
}

#[test]
fn cancel_returns_a_cancelled_solution() {
    let t = session(7, 4, 100, 1e-4, 0.0);
    let mut e =
        Estimator::with_initial(t.session.clone(), EstimateOptions::default(), guess(&t, 8, 0.02, 0.05)).unwrap();
    let mut n = 0;
    lhgeo_geometry::estimate::drive(&mut e, &mut |_| {
        n += 1;
        if n == 3 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })
    .unwrap();
    let s = e.into_solution().unwrap();
    assert_eq!(s.termination(), Some(lhgeo_geometry::refine::Termination::Cancelled));
}

#[test]
fn degenerate_sessions_give_typed_errors() {
    let t = session(9, 3, 5, 0.0, 0.0);
    let opts = EstimateOptions::default();
    let with = |f: &dyn Fn(&mut Session)| {
        let mut s = t.session.clone();
        f(&mut s);
        Estimator::new(s, opts.clone()).err()
    };
    assert_eq!(with(&|s| s.samples.clear()), Some(EstimateError::NoSamples));
    assert_eq!(with(&|s| s.samples.retain(|x| x.role != SampleRole::Origin)), Some(EstimateError::MissingOrigin));
    assert_eq!(with(&|s| s.samples.retain(|x| x.role != SampleRole::XAxis)), Some(EstimateError::MissingXAxis));
    assert_eq!(with(&|s| s.samples.retain(|x| x.role != SampleRole::XyPlane)), Some(EstimateError::MissingXyPlane));
    assert!(matches!(
        with(&|s| s.samples[1].angles.retain(|b, _| *b == 0)),
        Some(EstimateError::TooFewBaseStations { session_index: 1, .. })
    ));
    assert!(matches!(
        with(&|s| s.samples[0].angles.get_mut(&0).unwrap().0[2].vertical = f64::NAN),
        Some(EstimateError::NonFiniteAngle { session_index: 0, .. })
    ));
    assert!(matches!(
        with(&|s| s.samples[2].role = SampleRole::Origin),
        Some(EstimateError::MultipleOrigins { count: 2 })
    ));
    let mut bad = opts.clone();
    bad.reference_distance_m = -1.0;
    assert!(matches!(Estimator::new(t.session.clone(), bad), Err(EstimateError::InvalidOption { .. })));
    // an x-axis sample at the origin cannot define the x axis
    let mut s = t.session.clone();
    s.samples[1] = s.samples[0].clone();
    s.samples[1].role = SampleRole::XAxis;
    let mut g = guess(&t, 1, 0.0, 0.0);
    g.world_from_cf[1] = g.world_from_cf[0];
    let mut e = Estimator::with_initial(s, opts.clone(), g).unwrap();
    let r = lhgeo_geometry::estimate::drive(&mut e, &mut |_| ControlFlow::Continue(()));
    assert!(matches!(r, Err(EstimateError::Align(_))), "{r:?}");
    // space samples with one station are rejected, not fatal
    let mut s = t.session.clone();
    assert_eq!(s.samples[5].role, SampleRole::Space);
    s.samples[5].angles.retain(|b, _| *b == 1);
    let mut e = Estimator::with_initial(s, opts.clone(), guess(&t, 1, 0.0, 0.0)).unwrap();
    lhgeo_geometry::estimate::drive(&mut e, &mut |_| ControlFlow::Continue(())).unwrap();
    let sol = e.into_solution().unwrap();
    assert!(!sol.world_from_cf.contains_key(&5));
    assert!(
        sol.rejected_samples.iter().any(|r| r.session_index == 5
            && matches!(r.reason, lhgeo_geometry::estimate::RejectReason::TooFewBaseStations { have: 1, need: 2 })),
        "{:?}",
        sol.rejected_samples
    );
}

#[test]
fn options_and_progress_cross_the_worker_boundary_as_json() {
    // options: partial JSON fills the rest with defaults; full round trip is lossless
    let o: EstimateOptions =
        serde_json::from_str(r#"{"reference_distance_m": 2.0, "robust": {"loss": "cauchy"}}"#).unwrap();
    assert_eq!(o.reference_distance_m, 2.0);
    assert_eq!(o.robust.loss, lhgeo_geometry::estimate::LossKind::Cauchy);
    assert_eq!(o.refine, EstimateOptions::default().refine);
    let back: EstimateOptions = serde_json::from_str(&serde_json::to_string(&o).unwrap()).unwrap();
    assert_eq!(back, o);
    // progress values of a real run round-trip too
    let t = session(11, 3, 20, 4e-5, 0.0);
    let mut e =
        Estimator::with_initial(t.session.clone(), EstimateOptions::default(), guess(&t, 12, 0.01, 0.02)).unwrap();
    while !e.is_done() {
        let p = e.step().unwrap();
        let q: lhgeo_geometry::estimate::Progress = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        // (serde_json's default float parsing may differ in the last bit)
        assert_eq!((p.stage, p.iteration, p.round), (q.stage, q.iteration, q.round));
        let close = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(x), Some(y)) => (x - y).abs() <= 1e-14 * x.abs().max(1e-300),
            (None, None) => true,
            _ => false,
        };
        assert!(close(p.cost, q.cost) && close(p.sigma_rad, q.sigma_rad), "{p:?} {q:?}");
    }
    // after the end, step keeps reporting Done and the solution is there
    assert_eq!(e.step().unwrap().stage, Stage::Done);
    assert!(e.solution().is_some());
}
