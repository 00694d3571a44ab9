//! Refinement from a perturbed truth on seeded synthetic scenes (built here
//! with `model::lh1_of_point`, independent of the initial estimator).

use std::ops::ControlFlow;

use lhgeo_geometry::model::lh1_of_point;
use lhgeo_geometry::problem::{Problem, ProblemSample, State};
use lhgeo_geometry::refine::{covariance, RefineOptions, Refiner};
use lhgeo_geometry::residual::RobustLoss;
use lhgeo_geometry::so3;
use lhgeo_geometry::{BsId, BsVectors, DeckGeometry, Lh1Angles, Pose};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

struct Scene {
    true_world_from_bs: Vec<Pose>,
    true_world_from_cf: Vec<Pose>,
    samples: Vec<ProblemSample>,
    deck: DeckGeometry,
}

fn aim(bs: Vector3<f64>, target: Vector3<f64>) -> UnitQuaternion<f64> {
    let d = (target - bs).normalize();
    UnitQuaternion::from_euler_angles(0.0, -d.z.asin(), d.y.atan2(d.x))
}

/// `n_bs` stations on a ring (r 2.9 m, 3 m up), `n` samples in a 4×4×2 m box,
/// sample 0 at the identity (the gauge), at most `max_bs` stations per sample.
fn scene(seed: u64, n_bs: usize, n: usize, sigma: f64, max_bs: usize) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let deck = DeckGeometry::default();
    let true_world_from_bs: Vec<Pose> = (0..n_bs)
        .map(|i| {
            let a = i as f64 / n_bs as f64 * std::f64::consts::TAU + rng.random_range(-0.2..0.2);
            let p = Vector3::new(2.9 * a.cos(), 2.9 * a.sin(), 3.0 + rng.random_range(-0.2..0.2));
            Pose::from_parts(Translation3::from(p), aim(p, Vector3::new(0.0, 0.0, 0.8)))
        })
        .collect();
    let noise = Normal::new(0.0, sigma.max(1e-300)).unwrap();
    let mut true_world_from_cf = Vec::new();
    let mut samples = Vec::new();
    while samples.len() < n {
        let cf = if samples.is_empty() {
            Pose::identity()
        } else {
            let t = Vector3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(0.0..2.0));
            let r = UnitQuaternion::from_euler_angles(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-3.1..3.1),
            );
            Pose::from_parts(Translation3::from(t), r)
        };
        let mut obs: Vec<(BsId, BsVectors)> = Vec::new();
        for (b, bs) in true_world_from_bs.iter().enumerate() {
            let mut a = [Lh1Angles { horizontal: 0.0, vertical: 0.0 }; 4];
            for (ak, sensor) in a.iter_mut().zip(&deck.sensors) {
                let p = bs.inverse() * (cf * sensor);
                let mut l = lh1_of_point(&p);
                if sigma > 0.0 {
                    l.horizontal += noise.sample(&mut rng);
                    l.vertical += noise.sample(&mut rng);
                }
                *ak = l;
            }
            obs.push((b as BsId, BsVectors(a)));
        }
        while obs.len() > max_bs {
            obs.remove(rng.random_range(0..obs.len()));
        }
        true_world_from_cf.push(cf);
        samples.push(ProblemSample::new(samples.len(), obs));
    }
    Scene { true_world_from_bs, true_world_from_cf, samples, deck }
}

fn perturb(p: &Pose, rng: &mut ChaCha8Rng, rot: f64, pos: f64) -> Pose {
    let mut d = Vector6::zeros();
    for i in 0..3 {
        d[i] = rng.random_range(-rot..rot);
        d[i + 3] = rng.random_range(-pos..pos);
    }
    so3::oplus(p, &d)
}

/// Largest BS position error after a similarity (Umeyama) fit of all
/// estimated BS and CF positions onto the truth: the raw frame's rotation
/// and scale are gauge (origin deck orientation, deck baseline) that the
/// pipeline fixes afterwards by alignment.
fn max_bs_position_error_sim(a: &State, s: &Scene) -> f64 {
    let est: Vec<Vector3<f64>> = a.world_from_bs.iter().chain(&a.world_from_cf).map(|p| p.translation.vector).collect();
    let tru: Vec<Vector3<f64>> =
        s.true_world_from_bs.iter().chain(&s.true_world_from_cf).map(|p| p.translation.vector).collect();
    let n = est.len() as f64;
    let ce = est.iter().sum::<Vector3<f64>>() / n;
    let ct = tru.iter().sum::<Vector3<f64>>() / n;
    let pe: Vec<Point3<f64>> = est.iter().map(|p| Point3::from(p - ce)).collect();
    let pt: Vec<Point3<f64>> = tru.iter().map(|p| Point3::from(p - ct)).collect();
    let rot = lhgeo_geometry::refine::fit_rigid(&pe, &pt).unwrap().rotation;
    let k = pe.iter().zip(&pt).map(|(x, y)| (rot * x.coords).dot(&y.coords)).sum::<f64>()
        / pe.iter().map(|x| x.coords.norm_squared()).sum::<f64>();
    (0..a.world_from_bs.len()).map(|b| (k * (rot * pe[b].coords) - pt[b].coords).norm()).fold(0.0, f64::max)
}

fn perturbed_state(s: &Scene, seed: u64) -> State {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    State::new(
        s.true_world_from_bs.iter().map(|p| perturb(p, &mut rng, 0.03, 0.05)).collect(),
        s.true_world_from_cf
            .iter()
            .enumerate()
            .map(|(j, p)| if j == 0 { *p } else { perturb(p, &mut rng, 0.03, 0.02) })
            .collect(),
    )
}

#[test]
fn noise_free_scene_converges_to_truth() {
    let s = scene(1, 4, 60, 0.0, 4);
    let problem = Problem::new(s.deck, &[0, 1, 2, 3], &s.samples).unwrap();
    let init = perturbed_state(&s, 2);
    assert!(max_bs_position_error_sim(&init, &s) > 0.01);
    let mut r = Refiner::new(problem, init, RefineOptions::default()).unwrap();
    let report = r.run(&mut |_| ControlFlow::Continue(()));
    assert!(report.termination.unwrap().is_converged(), "{report:?}");
    assert!(report.final_cost < 1e-20, "{report:?}");
    let err = max_bs_position_error_sim(r.state(), &s);
    assert!(err < 1e-8, "position error {err}");
}

#[test]
fn noisy_scene_error_matches_covariance() {
    let sigma = 4e-5;
    let s = scene(3, 4, 200, sigma, 4);
    let problem = Problem::new(s.deck, &[0, 1, 2, 3], &s.samples).unwrap();
    let init = perturbed_state(&s, 4);
    let init_err = max_bs_position_error_sim(&init, &s);
    let mut r = Refiner::new(problem, init, RefineOptions::default()).unwrap();
    let report = r.run(&mut |_| ControlFlow::Continue(()));
    assert!(report.termination.unwrap().is_converged(), "{report:?}");
    let err = max_bs_position_error_sim(r.state(), &s);
    // the raw frame is only weakly metric (deck baseline), so compare with the
    // covariance-predicted spread rather than a fixed number
    let cov = covariance(r.problem(), r.state(), &RobustLoss::Squared, &[]).unwrap();
    let sd_max = (0..4)
        .map(|b| {
            let c = cov.bs(b).unwrap();
            (sigma * sigma * (c[(3, 3)] + c[(4, 4)] + c[(5, 5)])).sqrt()
        })
        .fold(0.0, f64::max);
    assert!(err < 5.0 * sd_max, "err {err} vs sd {sd_max}");
    assert!(init_err > 20.0 * err, "init {init_err} final {err}");
    // ML fit: the residual variance estimate Σr²/(m − n) ≈ σ²
    let dof = (report.residual_count - report.parameter_count) as f64;
    let sigma_hat = (2.0 * report.final_cost / dof).sqrt();
    assert!((sigma_hat / sigma - 1.0).abs() < 0.05, "sigma_hat {sigma_hat}");
}

#[test]
fn fixed_station_stays_put_and_others_converge() {
    let s = scene(5, 4, 80, 0.0, 3);
    let mut problem = Problem::new(s.deck, &[0, 1, 2, 3], &s.samples).unwrap();
    problem.fix_base_station(2);
    let mut init = perturbed_state(&s, 6);
    init.world_from_bs[2] = s.true_world_from_bs[2];
    let mut r = Refiner::new(problem, init, RefineOptions::default()).unwrap();
    r.run(&mut |_| ControlFlow::Continue(()));
    assert_eq!(r.state().world_from_bs[2], s.true_world_from_bs[2]);
    assert!(max_bs_position_error_sim(r.state(), &s) < 1e-7);
}

#[test]
fn cancel_stops_with_a_report() {
    let s = scene(7, 4, 50, 1e-4, 4);
    let problem = Problem::new(s.deck, &[0, 1, 2, 3], &s.samples).unwrap();
    let mut r = Refiner::new(problem, perturbed_state(&s, 8), RefineOptions::default()).unwrap();
    let mut n = 0;
    let report = r.run(&mut |_| {
        n += 1;
        if n >= 2 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert_eq!(report.termination, Some(lhgeo_geometry::refine::Termination::Cancelled));
    assert!(report.final_cost < report.initial_cost);
}

#[test]
fn huber_loss_resists_gross_outliers() {
    let sigma = 4e-5;
    let mut s = scene(9, 4, 200, sigma, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    // 5 % of the observations get one sensor off by up to 3°
    for smp in s.samples.iter_mut().skip(1) {
        for (_, v) in smp.observations.iter_mut() {
            if rng.random_bool(0.05) {
                let k = rng.random_range(0..4);
                v.0[k].horizontal += rng.random_range(-0.052..0.052);
            }
        }
    }
    let solve = |loss: RobustLoss| {
        let problem = Problem::new(s.deck, &[0, 1, 2, 3], &s.samples).unwrap();
        let o = RefineOptions { loss, ..Default::default() };
        let mut r = Refiner::new(problem, perturbed_state(&s, 11), o).unwrap();
        r.run(&mut |_| ControlFlow::Continue(()));
        max_bs_position_error_sim(r.state(), &s)
    };
    let plain = solve(RobustLoss::Squared);
    let huber = solve(RobustLoss::Huber { scale_rad: 2.0 * sigma });
    let cauchy = solve(RobustLoss::Cauchy { scale_rad: 2.0 * sigma });
    assert!(huber < 0.5 * plain, "huber {huber} plain {plain}");
    assert!(cauchy < 0.5 * plain, "cauchy {cauchy} plain {plain}");
}

#[test]
fn singular_point_is_not_a_panic() {
    // a sample right at a station's centre: finite residuals, no panic
    let s = scene(12, 2, 5, 0.0, 2);
    let problem = Problem::new(s.deck, &[0, 1], &s.samples).unwrap();
    let mut st = perturbed_state(&s, 13);
    st.world_from_cf[1] = s.true_world_from_bs[0];
    let mut r = Refiner::new(problem, st, RefineOptions::default()).expect("the residuals are finite there");
    let rep = r.run(&mut |_| ControlFlow::Continue(()));
    assert!(rep.termination.is_some(), "{rep:?}");
    assert!(rep.final_cost.is_finite() && rep.final_cost <= rep.initial_cost, "{rep:?}");
    let st = r.state();
    assert!(st.world_from_bs.iter().chain(&st.world_from_cf).all(|p| p
        .translation
        .vector
        .iter()
        .all(|x| x.is_finite())));
}

/// A station solved with the deck poses held (refine::refine_bs_pose, the
/// re-placement of a misplaced station) comes back from 0.2 rad and 0.3 m
/// off to the truth on noise-free angles.
#[test]
fn station_pose_from_fixed_deck_poses() {
    use lhgeo_geometry::refine::refine_bs_pose;
    use lhgeo_geometry::sim::{aimed, angles_of};
    let deck = DeckGeometry::default();
    let bs = aimed(&Point3::new(3.0, -2.0, 2.6), &Point3::new(0.0, 0.0, 0.5));
    let samples: Vec<(Pose, BsVectors)> = (0..12)
        .map(|i| {
            let f = i as f64;
            let cf = Pose::from_parts(
                Translation3::new((0.7 * f).sin(), (1.3 * f).cos(), 0.3 + 0.1 * f),
                UnitQuaternion::from_euler_angles(0.1 * (f).sin(), 0.1 * (2.0 * f).cos(), 0.5 * f),
            );
            (cf, angles_of(&deck, &(bs.inverse() * cf)))
        })
        .collect();
    let start = Pose::from_parts(
        (bs.translation.vector + Vector3::new(0.2, -0.1, 0.2)).into(),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.1, -0.15, 0.08)) * bs.rotation,
    );
    let (p, cost) = refine_bs_pose(&samples, &deck, &start, &RobustLoss::Squared);
    assert!(
        (p.translation.vector - bs.translation.vector).norm() < 1e-6,
        "{} m",
        (p.translation.vector - bs.translation.vector).norm()
    );
    assert!(p.rotation.angle_to(&bs.rotation) < 1e-6);
    assert!(cost < 1e-16, "cost {cost}");
}
