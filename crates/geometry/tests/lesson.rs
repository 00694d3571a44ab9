//! The recorded lesson of one solve (crate::lesson) on seeded simulator
//! scenes with known truth: the same solution as the plain pipeline, and
//! each step consistent with it and with the truth.

use std::collections::BTreeSet;
use std::ops::ControlFlow;
use std::sync::OnceLock;

use lhgeo_geometry::estimate::{estimate, EstimateOptions, Solution, Timings};
use lhgeo_geometry::lesson::{record, record_bounded, IterationKind, Lesson, MirrorResolution};
use lhgeo_geometry::sim::{simulate, SceneConfig, SimulatedSession};
use lhgeo_geometry::Pose;

fn scene_a() -> &'static (SimulatedSession, Solution, Lesson) {
    static A: OnceLock<(SimulatedSession, Solution, Lesson)> = OnceLock::new();
    A.get_or_init(|| {
        // reference samples averaged over 50 packets, as cflib records them:
        // one IPPE of the origin then lands within a few cm of its station
        let sim = simulate(&SceneConfig { reference_averaging: 50, ..SceneConfig::preset_a() });
        let (solution, lesson) = record(&sim.session, &EstimateOptions::default()).unwrap();
        (sim, solution, lesson)
    })
}

/// The clocks differ between two runs; nothing else may.
fn without_timings(s: &Solution) -> Solution {
    Solution { timings: Timings::default(), ..s.clone() }
}

fn pose_diff(a: &Pose, b: &Pose) -> f64 {
    (a.translation.vector - b.translation.vector).norm().max(a.rotation.angle_to(&b.rotation))
}

#[test]
fn the_recorded_solution_is_the_pipelines() {
    let (sim, solution, _) = scene_a();
    let plain = estimate(&sim.session, &EstimateOptions::default(), &mut |_| ControlFlow::Continue(())).unwrap();
    assert_eq!(without_timings(solution), without_timings(&plain));
    // and on a scene with outliers, where the rejection rebuilds the problem
    let sim = simulate(&SceneConfig::preset_outliers());
    let plain = estimate(&sim.session, &EstimateOptions::default(), &mut |_| ControlFlow::Continue(())).unwrap();
    let (recorded, lesson) = record(&sim.session, &EstimateOptions::default()).unwrap();
    assert_eq!(without_timings(&recorded), without_timings(&plain));
    assert!(!recorded.rejected_observations.is_empty(), "the scene should exercise the rejection");
    assert!(lesson.iterations.iter().any(|i| i.kind == IterationKind::Restart));
}

#[test]
fn the_chosen_ippe_candidate_is_the_true_station_and_the_other_its_mirror() {
    let (sim, solution, lesson) = scene_a();
    let m = lesson.mirror.as_ref().expect("a mirror step");
    // the origin sees two stations in scene A
    assert_eq!(sim.session.samples[m.session_index].role, lhgeo_geometry::SampleRole::Origin);
    assert_eq!(m.world_from_cf, solution.world_from_cf[&m.session_index]);
    assert_eq!(m.stations.len(), sim.session.samples[m.session_index].angles.len());
    let mut mirrors = 0;
    for st in &m.stations {
        let truth = sim.scene.world_from_bs[&st.bs].translation.vector;
        let off = |k: usize| (st.candidates[k].world_from_bs.translation.vector - truth).norm();
        assert!(off(st.chosen) < 0.05, "bs {}: chosen candidate {} m from the truth", st.bs, off(st.chosen));
        let nearest = (0..st.candidates.len()).min_by(|&a, &b| {
            st.candidates[a].distance_to_solution_m.total_cmp(&st.candidates[b].distance_to_solution_m)
        });
        assert_eq!(Some(st.chosen), nearest);
        if st.candidates.len() == 2 && off(1 - st.chosen) > 0.5 {
            mirrors += 1;
        }
        // scene A has hundreds of samples per pair: every mirror is voted out
        match st.resolved_by {
            MirrorResolution::Consensus { agreeing_samples, linked_samples } => {
                assert!(
                    agreeing_samples >= 10 && agreeing_samples <= linked_samples,
                    "bs {}: {:?}",
                    st.bs,
                    st.resolved_by
                )
            }
            other => panic!("bs {}: resolved by {other:?}", st.bs),
        }
        assert!(st.candidates.iter().all(|c| c.reprojection_rms_rad.is_finite() && c.reprojection_rms_rad >= 0.0));
    }
    assert!(mirrors >= 1, "no station with a far mirror candidate");
}

#[test]
fn the_chain_places_every_station_once_from_an_earlier_one() {
    // the origin sees one room of three: most stations are chained through others
    let rooms = simulate(&SceneConfig::preset_multi_room());
    let (rooms_solution, rooms_lesson) = record(&rooms.session, &EstimateOptions::default()).unwrap();
    let root = rooms_lesson.chain[0].bs;
    assert!(rooms_lesson.chain.iter().any(|c| c.from.is_some_and(|f| f != root)), "{:?}", rooms_lesson.chain);
    let a = scene_a();
    for (sim, solution, lesson) in [(&a.0, &a.1, &a.2), (&rooms, &rooms_solution, &rooms_lesson)] {
        let chain = &lesson.chain;
        assert_eq!(chain[0].from, None, "the root comes first");
        assert_eq!((chain[0].shared_samples, chain[0].agreeing_samples), (0, 0));
        let mut placed = BTreeSet::new();
        for c in chain {
            assert!(placed.insert(c.bs), "bs {} placed twice", c.bs);
            if let Some(f) = c.from {
                assert!(placed.contains(&f), "bs {} chained from {f}, not placed before it", c.bs);
                assert!(c.agreeing_samples >= 1 && c.agreeing_samples <= c.shared_samples, "{c:?}");
            } else {
                assert_eq!(c.bs, chain[0].bs, "a second root");
            }
            // the initial estimate is already close to the truth (world frame)
            let truth = sim.scene.world_from_bs[&c.bs].translation.vector;
            assert!((c.world_from_bs.translation.vector - truth).norm() < 0.5, "bs {}: {c:?}", c.bs);
        }
        let estimated: BTreeSet<_> = solution.world_from_bs.keys().copied().collect();
        assert!(estimated.is_subset(&placed), "estimated {estimated:?}, chained {placed:?}");
    }
}

#[test]
fn the_cost_never_rises_within_a_round_and_the_last_iteration_is_the_solution() {
    let (_, solution, lesson) = scene_a();
    let it = &lesson.iterations;
    assert_eq!(it[0].kind, IterationKind::Start);
    assert_eq!(it[0].iteration, 0);
    assert_eq!(it[0].cost, solution.refine.initial_cost);
    assert_eq!(lesson.omitted_iterations, 0);
    assert!(it.iter().filter(|i| i.accepted).count() >= 2);
    for w in it.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        assert!(b.iteration >= a.iteration);
        if matches!(b.kind, IterationKind::Restart | IterationKind::Start) {
            continue;
        }
        // relinearising after a re-weighting recomputes the same cost
        assert!(b.cost <= a.cost * (1.0 + 1e-12), "cost rose {} → {} at iteration {}", a.cost, b.cost, b.iteration);
        if b.accepted {
            assert!(b.cost < a.cost, "an accepted step that did not lower the cost at iteration {}", b.iteration);
        } else {
            assert!((b.cost - a.cost).abs() <= 1e-12 * a.cost, "a rejected step changed the cost at {}", b.iteration);
        }
    }
    for i in it {
        assert_eq!(i.lambda.is_some(), i.kind == IterationKind::Step);
        assert_eq!(i.step_max.is_some(), i.kind == IterationKind::Step);
        if i.accepted {
            assert!(i.step_max.unwrap() > 0.0 && i.lambda.unwrap() > 0.0);
        }
    }
    let last = it.last().unwrap();
    assert_eq!(last.iteration, solution.refine.iterations);
    assert_eq!(last.cost, solution.refine.final_cost);
    assert_eq!(last.world_from_bs.len(), solution.world_from_bs.len());
    for (b, p) in &solution.world_from_bs {
        assert!(pose_diff(&last.world_from_bs[b], p) < 1e-9, "bs {b}");
    }
    // the first record is the initial estimate, not yet the solution
    let moved = solution.world_from_bs.iter().map(|(b, p)| pose_diff(&it[0].world_from_bs[b], p)).fold(0.0, f64::max);
    assert!(moved > 1e-4, "the refinement moved no station ({moved})");
}

#[test]
fn the_alignment_step_maps_the_raw_stations_onto_the_solution() {
    let (_, solution, lesson) = scene_a();
    let a = &lesson.alignment;
    assert_eq!(a.world_from_bs, solution.world_from_bs);
    assert_eq!(a.world_from_raw, solution.alignment.world_from_raw);
    assert_eq!(a.scale, solution.alignment.scale);
    assert_eq!(a.raw_from_bs.len(), solution.world_from_bs.len());
    for (b, raw) in &a.raw_from_bs {
        assert!(pose_diff(&solution.alignment.pose(raw), &solution.world_from_bs[b]) < 1e-12, "bs {b}");
    }
    let q = solution.alignment.world_from_raw.rotation;
    assert!((a.rotation_deg - q.angle().to_degrees()).abs() < 1e-12);
    let t = solution.alignment.world_from_raw.translation.vector;
    assert_eq!(a.translation, [t.x, t.y, t.z]);
    assert!((a.scale - 1.0).abs() < 0.05, "scale {}", a.scale);
}

#[test]
fn a_bounded_lesson_keeps_the_first_records_and_the_last() {
    let (sim, solution, full) = scene_a();
    let (s, short) = record_bounded(&sim.session, &EstimateOptions::default(), 4).unwrap();
    assert_eq!(without_timings(&s), without_timings(solution));
    assert!(full.iterations.len() > 4, "scene A has {} records", full.iterations.len());
    assert_eq!(short.iterations.len(), 4);
    assert_eq!(short.omitted_iterations, full.iterations.len() - 4);
    assert_eq!(short.iterations[..3], full.iterations[..3]);
    assert_eq!(short.iterations.last(), full.iterations.last());
    assert_eq!((&short.mirror, &short.chain, &short.alignment), (&full.mirror, &full.chain, &full.alignment));
}

#[test]
fn a_lesson_survives_json() {
    let (_, _, lesson) = scene_a();
    let json = serde_json::to_string(lesson).unwrap();
    let back: Lesson = serde_json::from_str(&json).unwrap();
    assert_eq!(&back, lesson);
}
