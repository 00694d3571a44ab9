//! The initial estimate and the diagnostics run in bounded pieces with a
//! checkpoint after each: a hook can stop them (typed "cancelled", nothing
//! kept), the number of pieces grows with the input (each piece is bounded,
//! not the whole computation one piece), and the pipeline's Cancel lands
//! inside both stages.

use std::ops::ControlFlow;

use lhgeo_geometry::checkpoint::{Cancelled, Checkpoint};
use lhgeo_geometry::diagnostics::{diagnose_with, DiagnosticsInput, DiagnosticsOptions};
use lhgeo_geometry::estimate::{estimate, EstimateError, EstimateOptions, Estimator, Stage};
use lhgeo_geometry::initial::{initial_estimate, initial_estimate_with, InitialError, InitialOptions, InitialSteps};
use lhgeo_geometry::sim::{simulate, SceneConfig};
use lhgeo_geometry::Session;

fn scene(space_samples: usize) -> Session {
    simulate(&SceneConfig { space_samples, ..SceneConfig::preset_a() }).session
}

/// Every checkpoint of the initial estimate, run to its end.
fn initial_checkpoints(session: &Session) -> Vec<Checkpoint> {
    let mut seen = Vec::new();
    initial_estimate_with(session, &InitialOptions::default(), &mut |c| {
        seen.push(*c);
        ControlFlow::Continue(())
    })
    .expect("initial estimate");
    seen
}

#[test]
fn the_initial_estimate_reports_monotone_progress_in_pieces_that_grow_in_number_with_the_input() {
    let small = initial_checkpoints(&scene(200));
    let large = initial_checkpoints(&scene(2000));
    for seen in [&small, &large] {
        assert!(seen.iter().all(|c| c.stage == Stage::InitialEstimate && c.done <= c.total), "{seen:?}");
        let f: Vec<f64> = seen.iter().map(Checkpoint::fraction).collect();
        assert!(f.windows(2).all(|w| w[0] <= w[1]), "progress never goes back: {f:?}");
    }
    // ten times the samples: several times the pieces (each one is bounded)
    assert!(large.len() >= 4 * small.len(), "{} pieces for 200 samples, {} for 2000", small.len(), large.len());
}

#[test]
fn a_stepped_initial_estimate_is_the_one_shot_one() {
    let s = scene(300);
    let opts = InitialOptions::default();
    let mut steps = InitialSteps::new(&s, &opts).expect("valid session");
    let mut pieces = 0;
    let stepped = loop {
        pieces += 1;
        if let Some(e) = steps.step(&s, &opts).expect("estimate") {
            break e;
        }
    };
    assert!(pieces > 3, "{pieces}");
    assert_eq!(stepped, initial_estimate(&s, &opts).expect("estimate"));
    // it has handed over its result
    assert_eq!(steps.step(&s, &opts), Err(InitialError::AlreadyFinished));
}

#[test]
fn a_hook_cancels_the_initial_estimate_with_a_typed_error() {
    let s = scene(500);
    let mut calls = 0;
    let r = initial_estimate_with(&s, &InitialOptions::default(), &mut |_| {
        calls += 1;
        if calls == 3 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert_eq!(r, Err(InitialError::Cancelled));
    assert_eq!(calls, 3, "nothing runs after the hook said stop");
}

#[test]
fn diagnostics_can_be_cancelled_and_count_their_pieces() {
    let count = |s: &Session| {
        let sol = estimate(s, &EstimateOptions::default(), &mut |_| ControlFlow::Continue(())).expect("solves");
        let (problem, order) = sol.problem(s).expect("problem");
        let state = sol.raw_state(&order);
        let options = DiagnosticsOptions::default();
        let input = DiagnosticsInput {
            problem: &problem,
            state: &state,
            session: s,
            world_from_bs: &sol.world_from_bs,
            reference_distance_m: 1.0,
            options: &options,
        };
        let mut pieces = 0;
        let d = diagnose_with(&input, None, &mut |c| {
            assert_eq!(c.stage, Stage::Diagnostics);
            pieces += 1;
            ControlFlow::Continue(())
        })
        .expect("not cancelled");
        assert_eq!(d.samples.len(), sol.world_from_cf.len());
        let mut calls = 0;
        let stopped = diagnose_with(&input, None, &mut |_| {
            calls += 1;
            ControlFlow::Break(())
        });
        assert_eq!(stopped, Err(Cancelled));
        assert_eq!(calls, 1);
        pieces
    };
    let small = count(&scene(200));
    let large = count(&scene(2000));
    assert!(small >= 2, "{small}");
    assert!(large >= 4 * small, "{small} pieces for 200 samples, {large} for 2000");
}

/// Steps the pipeline of `s` until `at` says to cancel; what `cancel`
/// returned and what the estimator then gives.
fn cancel_at(s: &Session, at: impl Fn(&lhgeo_geometry::Progress) -> bool) -> (bool, Result<(), EstimateError>) {
    let mut e = Estimator::new(s.clone(), EstimateOptions::default()).expect("valid");
    while !e.is_done() {
        let p = e.step().expect("step");
        if at(&p) {
            let keeps = e.cancel();
            assert!(e.is_done() != keeps, "a cancel that keeps a result steps on; else it has ended");
            while !e.is_done() {
                e.step().expect("step");
            }
            return (keeps, e.into_solution().map(|_| ()));
        }
    }
    panic!("the cancel point never came");
}

#[test]
fn cancel_lands_inside_the_initial_estimate_and_the_diagnostics() {
    let s = scene(1000);
    let inside = |stage: Stage| {
        move |p: &lhgeo_geometry::Progress| p.stage == stage && p.checkpoint.is_some_and(|c| c.done < c.total)
    };
    assert_eq!(cancel_at(&s, inside(Stage::InitialEstimate)), (false, Err(EstimateError::Cancelled)));
    assert_eq!(cancel_at(&s, inside(Stage::Diagnostics)), (false, Err(EstimateError::Cancelled)));
    // while refining, the best state so far is still finished and kept
    let (keeps, r) = cancel_at(&s, |p| p.stage == Stage::Refining);
    assert!(keeps);
    assert_eq!(r, Ok(()));
}

#[test]
fn a_hook_that_stops_the_pipeline_in_its_initial_estimate_gets_no_solution() {
    let s = scene(1000);
    let r = estimate(&s, &EstimateOptions::default(), &mut |p| {
        if p.stage == Stage::InitialEstimate {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert_eq!(r.err(), Some(EstimateError::Cancelled));
}
