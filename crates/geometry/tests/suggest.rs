//! What to sample next (crate::suggest): the predicted uncertainty after one
//! more sample equals the covariance of the problem with that sample added,
//! and the ranking sends the user where the weakest station is seen.

use std::collections::BTreeMap;

use lhgeo_geometry::diagnostics::world_bs_covariance;
use lhgeo_geometry::estimate::{drive, EstimateOptions, Estimator, Solution};
use lhgeo_geometry::problem::{Problem, ProblemSample};
use lhgeo_geometry::residual::RobustLoss;
use lhgeo_geometry::sim::{angles_of, simulate, SceneConfig, SimulatedSession, Visibility};
use lhgeo_geometry::{BsId, BsVectors, Pose};
use nalgebra::{Translation3, UnitQuaternion};

fn solved(sim: &SimulatedSession, weight: f64, fixed: &[BsId]) -> Estimator {
    let o =
        EstimateOptions { reference_sample_weight: weight, fixed_base_stations: fixed.to_vec(), ..Default::default() };
    let mut est = Estimator::new(sim.session.clone(), o).expect("valid");
    drive(&mut est, &mut |_| std::ops::ControlFlow::Continue(())).expect("solves");
    est
}

/// √tr of the world-frame position covariance (the diagnostics' σ) of every
/// station of the solution's own problem (rebuilt from the session),
/// optionally with one more noise-free sample at `extra` (world frame), m.
fn direct_sigmas(sim: &SimulatedSession, s: &Solution, fixed: &[BsId], extra: Option<&Pose>) -> BTreeMap<BsId, f64> {
    let (mut problem, order) = s.problem(&sim.session).unwrap();
    for b in fixed {
        problem.fix_base_station(*b);
    }
    let mut state = s.raw_state(&order);
    let ids = problem.bs_ids().to_vec();
    let problem = match extra {
        None => problem,
        Some(p) => {
            // the same samples plus a noise-free one at `p`
            let mut samples: Vec<ProblemSample> = (0..problem.sample_count())
                .map(|j| ProblemSample {
                    session_index: order[j],
                    observations: problem.observations_of(j).map(|(b, a)| (ids[b], BsVectors(*a))).collect(),
                    times: Vec::new(),
                    sweep_offsets: Vec::new(),
                })
                .collect();
            let obs: Vec<(BsId, BsVectors)> = s
                .world_from_bs
                .iter()
                .filter(|(_, bs)| Visibility::default().sees(bs, p))
                .map(|(b, bs)| (*b, angles_of(&sim.session.deck, &(bs.inverse() * p))))
                .collect();
            samples.push(ProblemSample::new(usize::MAX, obs));
            state.world_from_cf.push(s.alignment.raw_pose(p));
            state.twist.push(nalgebra::Vector6::zeros());
            let mut q = Problem::new(sim.session.deck, &ids, &samples).unwrap();
            for j in 0..problem.sample_count() {
                q.set_sample_weight(j, problem.sample_weight(j));
            }
            for b in fixed {
                q.fix_base_station(*b);
            }
            q
        }
    };
    let cov = world_bs_covariance(&problem, &state, &RobustLoss::Squared, &sim.session, 1.0).unwrap();
    let sigma = s.diagnostics.sigma_rad;
    ids.iter().zip(&cov).map(|(b, c)| (*b, sigma * (c[(3, 3)] + c[(4, 4)] + c[(5, 5)]).sqrt())).collect()
}

fn upright(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
    Pose::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
}

#[test]
fn the_prediction_is_the_covariance_with_the_sample_added() {
    prediction_matches(&[]);
}

/// A fixed station gains nothing but still fixes the candidate's pose.
#[test]
fn the_prediction_holds_with_a_station_held_fixed() {
    prediction_matches(&[0]);
}

fn prediction_matches(fixed: &[BsId]) {
    let mut c = SceneConfig::preset_a();
    c.reference_averaging = 50;
    let sim = simulate(&c);
    let mut est = solved(&sim, 50.0, fixed);
    let s = est.solution().unwrap().clone();
    let candidates = [upright(0.3, -0.4, 1.0, 0.2), upright(-1.2, 1.1, 0.5, 2.0), upright(1.5, 1.5, 1.8, -1.0)];
    let got = est.suggest_samples(&candidates, &Visibility::default()).unwrap();
    assert_eq!(got.len(), 3, "every candidate is seen by ≥ 2 stations");
    let now = direct_sigmas(&sim, &s, fixed, None);
    for (b, n) in now.iter().filter(|(b, _)| !fixed.contains(b)) {
        let diag = s.diagnostics.base_stations[b].position_sigma_m.unwrap();
        assert!((n - diag).abs() < 1e-6 * diag, "bs {b}: the diagnostics' σ {diag} vs {n}");
    }
    for g in &got {
        let want = direct_sigmas(&sim, &s, fixed, Some(&g.world_from_cf));
        assert_eq!(g.position_sigma_after_m.len(), want.len() - fixed.len(), "fixed stations are left out");
        for (b, w) in want.iter().filter(|(b, _)| !fixed.contains(b)) {
            let (n, a) = (g.position_sigma_now_m[b], g.position_sigma_after_m[b]);
            assert!((n - now[b]).abs() < 1e-6 * now[b], "bs {b} now: {n} vs {}", now[b]);
            assert!((a - w).abs() < 1e-6 * w, "bs {b} after: {a} vs {w}");
            assert!(a <= n * (1.0 + 1e-12), "a sample never adds uncertainty");
        }
    }
    // best first
    for w in got.windows(2) {
        assert!(w[0].worst_after_m() <= w[1].worst_after_m());
    }
}

#[test]
fn the_best_suggestion_is_where_the_weak_station_is_seen() {
    // station 3 keeps only 6 space samples
    let mut c = SceneConfig::preset_a();
    c.reference_averaging = 50;
    let mut sim = simulate(&c);
    lhgeo_geometry::sim::thin_station(&mut sim.session, 3, 6);
    let mut est = solved(&sim, 50.0, &[]);
    let mut grid = Vec::new();
    for ix in -3..=3 {
        for iy in -3..=3 {
            grid.push(upright(ix as f64 * 0.6, iy as f64 * 0.6, 1.0, 0.0));
        }
    }
    // every grid position is in station 3's view; one behind it is not (the
    // stations face the centre), but the stations across the room see it
    let b3 = sim.scene.world_from_bs[&3].translation.vector;
    grid.push(upright(1.3 * b3.x, 1.3 * b3.y, 1.0, 0.0));
    let ranked = est.suggest_samples(&grid, &Visibility::default()).unwrap();
    let best = &ranked[0];
    assert!(best.visible.contains(&3), "the best sample is seen by the weak station: {:?}", best.visible);
    let (now, after) = (best.position_sigma_now_m[&3], best.position_sigma_after_m[&3]);
    assert!(after < 0.95 * now, "station 3: {now} → {after} m");
    // a candidate it does not see helps it far less
    let other = ranked.iter().find(|r| !r.visible.contains(&3)).expect("a grid position the weak station does not see");
    let gain = |r: &lhgeo_geometry::suggest::SampleSuggestion| now - r.position_sigma_after_m[&3];
    assert!(gain(other) < 0.5 * gain(best), "{} vs {}", gain(other), gain(best));
    println!(
        "station 3: σ {:.2} → {:.2} mm with a sample at {:?}",
        now * 1e3,
        after * 1e3,
        best.world_from_cf.translation.vector
    );
}
