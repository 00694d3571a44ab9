//! Host tests of the worker's job: progress, results against the demo's
//! known truth, cancel, and typed errors on bad bytes.

use lhgeo_app::job::{Job, StepOutcome};
use lhgeo_app::messages::SessionInput;
use lhgeo_app::messages::{JobError, JobResult, Outcome, Stage, StationNote};
use lhgeo_geometry::refine::Termination;
use lhgeo_geometry::SystemType;

const DEMO: &[u8] = include_bytes!("../static/demo/session.yaml");
const DEMO_TRUTH: &str = include_str!("../static/demo/truth.yaml");

fn run(job: &mut Job, mut on_progress: impl FnMut(&lhgeo_app::messages::Progress)) -> Result<JobResult, JobError> {
    for _ in 0..10_000 {
        match job.step() {
            StepOutcome::Progress(p) => on_progress(&p),
            StepOutcome::Done(r) => return Ok(*r),
            StepOutcome::Failed(e) => return Err(e),
        }
    }
    panic!("the job never finished");
}

#[test]
fn demo_solves_to_its_truth_with_monotone_progress() {
    let mut job = Job::start("demo", DEMO.to_vec());
    let mut seen = vec![];
    let result = run(&mut job, |p| seen.push((p.stage, p.fraction))).expect("demo solves");
    assert!(seen.windows(2).all(|w| w[0].1 <= w[1].1), "progress never goes back: {seen:?}");
    for stage in [Stage::Read, Stage::Validate, Stage::InitialEstimate, Stage::Refine, Stage::Align] {
        assert!(seen.iter().any(|(s, _)| *s == stage), "no {stage:?} progress");
    }
    // the session is read some samples per step (a Cancel lands between
    // them), and the initial estimate and the diagnostics report how far they are
    let samples = result.samples_used + result.samples_rejected;
    let read: Vec<f32> = seen.iter().filter(|(s, _)| *s == Stage::Read).map(|(_, f)| *f).collect();
    assert!(read.len() > samples / 300 + 1, "{samples} samples read in {} steps: {read:?}", read.len());
    for stage in [Stage::InitialEstimate, Stage::Diagnostics] {
        let within: Vec<f32> = seen.iter().filter(|(s, _)| *s == stage).map(|(_, f)| *f).collect();
        assert!(within.len() >= 2 && within.first() < within.last(), "{stage:?}: {within:?}");
    }
    assert_eq!(result.converged(), Some(true), "{}", result.outcome);
    let truth = lhgeo_formats::parse_system_config(DEMO_TRUTH).expect("truth");
    assert_eq!(result.world_from_bs.len(), truth.geometries.len());
    for (id, t) in &truth.geometries {
        let got = &result.world_from_bs[id];
        let err = (got.translation.vector - t.translation.vector).norm();
        assert!(err < 2e-3, "BS {id} is {err} m from the truth");
    }
    // The downloadable YAML reads back as the same geometry.
    let yaml = result.config_yaml.as_deref().expect("config yaml");
    let back = lhgeo_formats::parse_system_config(yaml).expect("our YAML reads back");
    assert_eq!(back.geometries.keys().collect::<Vec<_>>(), result.world_from_bs.keys().collect::<Vec<_>>());
}

#[test]
fn cancel_while_refining_still_gives_the_best_solution_so_far() {
    let mut job = Job::start("demo", DEMO.to_vec());
    let mut cancelled = false;
    let result = loop {
        match job.step() {
            StepOutcome::Progress(p) if p.stage == Stage::Refine && !cancelled => {
                cancelled = job.cancel();
                assert!(cancelled, "a refining job can be wound down");
            }
            StepOutcome::Progress(_) => {}
            StepOutcome::Done(r) => break *r,
            StepOutcome::Failed(e) => panic!("{e}"),
        }
    };
    assert!(cancelled);
    assert_eq!(result.converged(), Some(false));
    assert_eq!(result.outcome, Outcome::Solved { termination: Some((&Termination::Cancelled).into()) });
    assert_eq!(result.outcome.to_string(), Termination::Cancelled.to_string());
    assert!(result.outcome.to_string().contains("cancelled"), "{}", result.outcome);
}

#[test]
fn a_job_that_has_not_started_solving_cannot_be_wound_down() {
    let mut job = Job::start("demo", DEMO.to_vec());
    assert!(!job.cancel());
}

/// Steps the demo until `at` a progress report, then cancels: whether the
/// job keeps going to a result (it must not, there).
fn cancel_at(at: impl Fn(&lhgeo_app::messages::Progress) -> bool) -> bool {
    let mut job = Job::start("demo", DEMO.to_vec());
    for _ in 0..10_000 {
        match job.step() {
            StepOutcome::Progress(p) if at(&p) => return job.cancel(),
            StepOutcome::Progress(_) => {}
            other => panic!("finished before the cancel point: {other:?}"),
        }
    }
    panic!("the job never finished");
}

#[test]
fn cancel_lands_while_reading_inside_the_initial_estimate_and_inside_the_diagnostics() {
    // Each of them is reported in several steps: the worker sees a Cancel
    // between any two, and then drops the job.
    assert!(!cancel_at(|p| p.stage == Stage::Read));
    assert!(!cancel_at(|p| p.stage == Stage::InitialEstimate && p.fraction < 0.1));
    assert!(!cancel_at(|p| p.stage == Stage::Diagnostics && p.fraction < 1.0));
}

#[test]
fn garbage_is_a_typed_error_naming_the_file() {
    for bytes in [&b""[..], b"\x00\x01\x02", b"{\"samples\": 3}", b"data: !LhGeo", b"\xff\xfe not utf-8"] {
        let mut job = Job::start("x.yaml", bytes.to_vec());
        match run(&mut job, |_| {}) {
            Err(JobError::UnreadableFile { file_name, detail }) => {
                assert_eq!(file_name, "x.yaml");
                assert!(!detail.is_empty());
            }
            other => panic!("garbage gave {other:?}"),
        }
    }
}

#[test]
fn a_session_without_an_origin_is_unsolvable_with_the_reason() {
    let text = std::str::from_utf8(DEMO).expect("utf-8");
    let mut session = lhgeo_formats::parse_session_yaml(text).expect("demo");
    session.samples.retain(|s| s.role != lhgeo_geometry::SampleRole::Origin);
    let yaml = lhgeo_formats::write_session_yaml(&session).expect("write");
    let mut job = Job::start("no-origin.yaml", yaml.into_bytes());
    match run(&mut job, |_| {}) {
        Err(JobError::Unsolvable { detail, .. }) => assert!(detail.contains("origin"), "{detail}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_system_config_is_shown_without_solving() {
    let mut job = Job::start("truth.yaml", DEMO_TRUTH.as_bytes().to_vec());
    let r = run(&mut job, |_| {}).expect("config reads");
    assert_eq!(r.converged(), None);
    assert_eq!(r.outcome, Outcome::Loaded);
    assert!(r.base_stations.iter().all(|b| b.position_m.is_some()));
    assert!(r.base_stations.len() >= 2);
}

#[test]
fn a_system_config_keeps_its_calibrations_for_a_write_to_other_crazyflies() {
    let yaml = include_bytes!("../crates/formats/tests/fixtures/cflib_example_config.yaml");
    let r = run(&mut Job::start("cfclient.yaml", yaml.to_vec()), |_| {}).expect("config reads");
    assert_eq!(r.outcome, Outcome::Loaded);
    assert_eq!(r.calibrations.keys().copied().collect::<Vec<_>>(), [0]);
    assert_eq!(r.calibrations[&0].uid, 305419896);
    assert!((r.calibrations[&0].sweeps[1].ogeephase - 0.632).abs() < 1e-12);
}

/// The demo reduced to one station: no solve (cflib refuses), the more
/// plausible of its two geometries, with a note saying so.
#[test]
fn a_single_station_session_shows_its_more_plausible_geometry() {
    let demo = lhgeo_formats::parse_session_yaml(std::str::from_utf8(DEMO).unwrap()).expect("demo");
    let (session, bs) =
        lhgeo_geometry::sim::single_station_session(&demo).expect("a station every reference sample sees");
    let bytes = lhgeo_formats::write_session_yaml(&session).unwrap().into_bytes();
    let result = run(&mut Job::start("one.yaml", bytes), |_| {}).expect("a geometry, not an error");
    assert_eq!(result.world_from_bs.keys().copied().collect::<Vec<_>>(), [bs]);
    // the geometry crate's choice (its accuracy is tested there: one
    // single-shot sample per reference role at 5 m is decimetres)
    let want = lhgeo_geometry::single::single_bs_geometries(&session, 1.0).unwrap();
    assert_eq!(result.world_from_bs[&bs], want[0].world_from_bs);
    assert!(result.base_stations[0].notes.iter().any(|w| w.to_string().contains("two candidate geometries")));
    assert!(result.config_yaml.is_some());
    // the page's heading and counts: what was done and on how many samples
    use lhgeo_geometry::SampleRole::{Origin, XAxis, XyPlane};
    let reference = session.samples.iter().filter(|s| matches!(s.role, Origin | XAxis | XyPlane)).count();
    assert_eq!((result.samples_used, result.base_stations[0].samples), (reference, reference));
    assert_eq!(result.outcome, Outcome::SingleStation { reference_samples: reference });
    assert!(result.outcome.to_string().starts_with("one base station"));
    let alt =
        lhgeo_formats::parse_system_config(result.alternative_config_yaml.as_deref().expect("the other candidate"))
            .expect("reads back");
    // through the YAML's printed digits
    let (got, want) = (alt.geometries[&bs], want[1].world_from_bs);
    assert!((got.translation.vector - want.translation.vector).norm() < 1e-6);
    assert!(got.rotation.angle_to(&want.rotation) < 1e-6);

    // The user picks the other one: it is what is shown, downloaded and
    // written now, and the note's tilts follow; picking again goes back.
    let want = lhgeo_geometry::single::single_bs_geometries(&session, 1.0).unwrap();
    let mut picked = result.clone();
    assert!(picked.pick_other_candidate());
    assert!(picked.picked_alternative);
    assert_eq!(picked.world_from_bs[&bs], want[1].world_from_bs);
    assert_eq!(picked.config_yaml, result.alternative_config_yaml);
    assert_eq!(picked.alternative_config_yaml, result.config_yaml);
    let t = want[1].world_from_bs.translation.vector;
    assert_eq!(picked.base_stations[0].position_m, Some([t.x, t.y, t.z]));
    let tilt = |r: &lhgeo_app::messages::JobResult| {
        r.base_stations[0].notes.iter().find_map(|n| match n {
            StationNote::SingleStation { floor_tilt_rad, other } => Some((*floor_tilt_rad, other.map(|o| o.1))),
            _ => None,
        })
    };
    assert_eq!(tilt(&picked), Some((want[1].floor_tilt_rad, Some(want[0].floor_tilt_rad))));
    assert!(picked.pick_other_candidate());
    assert_eq!(picked, result, "picking twice is where it started");
    let mut none = result.clone();
    none.alternative = None;
    assert!(!none.pick_other_candidate(), "nothing to pick without a second candidate");
}

/// A file to compare with: a system config's geometry, or a message naming
/// the file and what is wrong with it.
#[test]
fn a_geometry_to_compare_with_is_read_from_a_system_config_and_anything_else_is_named() {
    use lhgeo_app::job::{read_geometry, MAX_COMPARE_BYTES};
    let yaml = lhgeo_formats::write_system_config(&lhgeo_geometry::SystemConfig {
        system_type: SystemType::Lh2,
        geometries: [(3, lhgeo_geometry::Pose::identity())].into_iter().collect(),
        calibrations: Default::default(),
    });
    let g = read_geometry("old.yaml", yaml.as_bytes()).expect("a system config");
    assert_eq!(g.keys().copied().collect::<Vec<_>>(), [3]);
    let message = |bytes: &[u8]| read_geometry("notes.txt", bytes).unwrap_err().to_string();
    assert!(message(b"hello").starts_with("cannot read notes.txt: cannot compare with it"), "{}", message(b"hello"));
    assert!(message(&[0xFF, 0xFE]).contains("not text"));
    assert!(message(&vec![b' '; MAX_COMPARE_BYTES + 1]).contains("too large"));
}

/// A large position σ says which way it points: along the line of sight
/// (distance), sideways, or nothing in between.
#[test]
fn a_weak_station_says_which_way_its_position_is_uncertain() {
    use lhgeo_geometry::diagnostics::Weakness;
    let words = |a: f64| {
        StationNote::Weak {
            weakness: Weakness::LargePositionSigma { sigma_m: 0.05, max_m: 0.01 },
            major_axis_to_line_of_sight_rad: Some(a.to_radians()),
        }
        .to_string()
    };
    assert_eq!(words(10.0), "position uncertain by 50 mm, mostly in its distance from the samples");
    assert_eq!(words(80.0), "position uncertain by 50 mm, mostly sideways to its line of sight");
    assert_eq!(words(45.0), "position uncertain by 50 mm");
}

fn demo_input() -> SessionInput {
    let session = lhgeo_formats::parse_session_yaml(std::str::from_utf8(DEMO).unwrap()).expect("demo");
    SessionInput {
        name: "live".into(),
        session,
        system_type: SystemType::Lh2,
        reference_distance_m: 1.0,
        sample_ids: vec![],
    }
}

/// A session given as data (the live capture) solves like the file, and the
/// kept estimator warm-starts the next solve with one more sample: same
/// geometry, fewer iterations.
#[test]
fn a_kept_solve_warm_starts_the_next_one() {
    let mut input = demo_input();
    let extra = input.session.samples.pop().expect("a sample");
    let mut cold = Job::solve(input.clone(), None);
    let first = run(&mut cold, |_| {}).expect("solves");
    assert_eq!(first.converged(), Some(true));
    assert_eq!(first.samples.len(), input.session.samples.len(), "one row per session sample");
    let kept = cold.take_kept().expect("a solve keeps its estimator");
    input.session.samples.push(extra);
    let n = input.session.samples.len();
    let previous = kept.previous_for(&(0..n).map(|i| (i + 1 < n).then_some(i)).collect::<Vec<_>>());
    let mut warm = Job::solve(input.clone(), previous);
    assert!(warm.is_warm());
    let mut warm_iterations = 0;
    let second = run(&mut warm, |p| warm_iterations = warm_iterations.max(p.iteration.unwrap_or(0))).expect("solves");
    let mut cold_iterations = 0;
    run(&mut Job::solve(input, None), |p| cold_iterations = cold_iterations.max(p.iteration.unwrap_or(0))).unwrap();
    assert!(warm_iterations <= cold_iterations, "warm {warm_iterations} vs cold {cold_iterations} iterations");
    for (id, p) in &second.world_from_bs {
        let d = (p.translation.vector - first.world_from_bs[id].translation.vector).norm();
        assert!(d < 5e-3, "BS {id} moved {d} m with one more sample");
    }
}

/// Deleting a sample re-keys the kept poses: sample i of the new session
/// starts where sample previous_index[i] was.
#[test]
fn previous_poses_follow_their_samples_through_an_edit() {
    let input = demo_input();
    let mut job = Job::solve(input.clone(), None);
    run(&mut job, |_| {}).expect("solves");
    let kept = job.take_kept().unwrap();
    let old = kept.solution().unwrap().world_from_cf.clone();
    // drop sample 5
    let map: Vec<Option<usize>> = (0..input.session.samples.len()).filter(|&i| i != 5).map(Some).collect();
    let re = kept.previous_for(&map).unwrap();
    for (new, o) in map.iter().enumerate() {
        assert_eq!(re.world_from_cf.get(&new), old.get(&o.unwrap()), "sample {new}");
    }
}

/// With ids on both sides the worker needs no map: an edited session's
/// samples find their kept poses by id, whatever their new order.
#[test]
fn kept_poses_are_matched_by_sample_id() {
    let mut input = demo_input();
    let n = input.session.samples.len();
    input.sample_ids = (100..100 + n as u64).collect();
    let mut job = Job::solve(input.clone(), None);
    run(&mut job, |_| {}).expect("solves");
    let kept = job.take_kept().unwrap();
    let old = kept.solution().unwrap().world_from_cf.clone();
    // delete the sample with id 103 and move the last one to the front
    let mut edited = input.clone();
    edited.session.samples.remove(3);
    edited.sample_ids.remove(3);
    let last = edited.session.samples.pop().unwrap();
    let last_id = edited.sample_ids.pop().unwrap();
    edited.session.samples.insert(0, last);
    edited.sample_ids.insert(0, last_id);
    let re = kept.previous_matching(&edited).unwrap();
    for (i, id) in edited.sample_ids.iter().enumerate() {
        let was = (*id - 100) as usize;
        assert_eq!(re.world_from_cf.get(&i), old.get(&was), "sample id {id}");
    }
}

#[test]
fn suggestions_come_from_the_kept_solve() {
    let mut job = Job::solve(demo_input(), None);
    run(&mut job, |_| {}).expect("solves");
    let mut kept = job.take_kept().unwrap();
    let s = kept.suggest(1.0, 5).expect("suggestions");
    assert!(!s.is_empty() && s.len() <= 5);
    assert!(s.windows(2).all(|w| w[0].worst_after_m <= w[1].worst_after_m), "best first");
    assert!(s.iter().all(|x| x.worst_after_m <= x.worst_now_m + 1e-12 && x.visible.len() >= 2));
    assert!(s.iter().all(|x| (x.position_m[2] - 1.0).abs() < 1e-12));
}

/// Every used sample of a solved session reports its crossing-beam error,
/// as cfclient's per-sample list does.
#[test]
fn sample_rows_carry_their_crossing_beam_error() {
    let mut job = Job::solve(demo_input(), None);
    let r = run(&mut job, |_| {}).expect("solves");
    let used: Vec<_> = r.samples.iter().filter(|s| s.position_m.is_some()).collect();
    assert!(!used.is_empty());
    assert!(used.iter().all(|s| s.crossing_beam_m.is_some_and(|b| b.is_finite() && b >= 0.0)));
    let mean = used.iter().filter_map(|s| s.crossing_beam_m).sum::<f64>() / used.len() as f64;
    let (reported, _) = r.crossing_beam_m.expect("a mean");
    assert!((mean - reported).abs() < 0.5 * reported + 1e-6, "rows {mean} vs summary {reported}");
}

/// The page judges a result by the core's one definition of "fit to fly":
/// the demo is, a one-station guess is not (and says so), a loaded config
/// is not judged.
#[test]
fn results_carry_the_cores_verdict() {
    let demo = run(&mut Job::start("demo", DEMO.to_vec()), |_| {}).expect("demo solves");
    assert_eq!(demo.usable(), Some(true), "{}", demo.verdict.as_ref().unwrap());

    let session = lhgeo_formats::parse_session_yaml(std::str::from_utf8(DEMO).unwrap()).expect("demo");
    let (one, _) = lhgeo_geometry::sim::single_station_session(&session).expect("one station");
    let bytes = lhgeo_formats::write_session_yaml(&one).unwrap().into_bytes();
    let guess = run(&mut Job::start("one.yaml", bytes), |_| {}).expect("a guess");
    let verdict = guess.verdict.as_ref().expect("judged");
    assert!(!verdict.is_usable());
    assert!(
        verdict.reasons.iter().any(|r| r.kind == "one-station-guess" && r.bs.is_some() && r.text.contains("guess")),
        "{verdict}"
    );

    let loaded = run(&mut Job::start("truth.yaml", DEMO_TRUTH.as_bytes().to_vec()), |_| {}).expect("config");
    assert_eq!(loaded.usable(), None);
}

/// A stream log recorded on a Lighthouse 1 system gives an LH1 geometry.
#[test]
fn a_stream_logs_system_type_reaches_the_config() {
    let session = lhgeo_formats::parse_session_yaml(std::str::from_utf8(DEMO).unwrap()).expect("demo");
    let mut log = lhgeo_formats::StreamLog::from_session(&session);
    for (t, digit) in [(SystemType::Lh1, "1"), (SystemType::Lh2, "2")] {
        log.header.system_type = Some(t);
        let r = run(&mut Job::start("demo.jsonl", log.to_jsonl().into_bytes()), |_| {}).expect("the log solves");
        assert_eq!(r.system_type, t);
        let yaml = r.config_yaml.expect("a config");
        assert!(yaml.contains(&format!("systemType: {digit}")), "{yaml}");
    }
}

/// The result carries what the pictures need: the cost after each LM
/// iteration (never rising within a robust round, one point per iteration)
/// and each solved station's uncertainty axes, consistent with its σ.
#[test]
fn results_carry_the_cost_per_iteration_and_the_uncertainty_axes() {
    let r = run(&mut Job::start("demo", DEMO.to_vec()), |_| {}).expect("demo solves");
    assert!(r.cost_trace.len() >= 2, "{:?}", r.cost_trace);
    assert!(r.cost_trace.windows(2).all(|w| w[0].iteration < w[1].iteration), "{:?}", r.cost_trace);
    for w in r.cost_trace.windows(2).filter(|w| w[0].round == w[1].round) {
        assert!(w[1].cost <= w[0].cost * (1.0 + 1e-12), "LM accepts only steps that lower the cost: {w:?}");
    }
    for b in &r.base_stations {
        let (Some(u), Some(sigma)) = (b.uncertainty, b.position_sigma_m) else {
            panic!("BS {} has no uncertainty", b.id + 1)
        };
        let sum: f64 = u.sigmas_m.iter().map(|s| s * s).sum();
        assert!((sum.sqrt() - sigma).abs() <= 1e-9 + 1e-6 * sigma, "BS {}: {sum} vs {sigma}", b.id + 1);
        assert!(u.sigmas_m.windows(2).all(|w| w[0] >= w[1]));
    }
}

// the formats crate's hand-made µSD-card logs (firmware byte layout)
#[path = "../crates/formats/tests/usd_builder/mod.rs"]
mod usd_builder;

#[test]
fn a_usd_card_log_is_read_from_its_bytes() {
    // read (not refused as non-UTF-8 text): a walk alone has no origin sample
    let mut job = Job::start("log00", usd_builder::two_station_log(40));
    match run(&mut job, |_| {}) {
        Err(JobError::Unsolvable { file_name, detail }) => {
            assert_eq!(file_name, "log00");
            assert!(detail.contains("origin"), "{detail}");
        }
        other => panic!("{other:?}"),
    }
    // a log cut short is unreadable, with the byte and why
    let mut cut = usd_builder::two_station_log(40);
    cut.truncate(cut.len() - 1);
    match run(&mut Job::start("log01", cut), |_| {}) {
        Err(JobError::UnreadableFile { detail, .. }) => assert!(detail.contains("CRC mismatch"), "{detail}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_large_stream_log_is_read_in_steps_a_cancel_can_land_between() {
    let sim = lhgeo_geometry::sim::simulate(&lhgeo_geometry::sim::SceneConfig::preset_16_bs(2000));
    let text = lhgeo_formats::StreamLog::from_session(&sim.session).to_jsonl();
    assert!(text.lines().count() > 20_000, "{} lines", text.lines().count());
    let mut job = Job::start("big.jsonl", text.clone().into_bytes());
    let mut reads = vec![];
    loop {
        match job.step() {
            StepOutcome::Progress(p) if p.stage == Stage::Read => reads.push(p.fraction),
            StepOutcome::Progress(_) => break,
            other => panic!("{other:?}"),
        }
    }
    // the kind, three or more pieces of lines, the grouping
    assert!(reads.len() >= 5 && reads.windows(2).all(|w| w[0] <= w[1]), "{reads:?}");
    let mut job = Job::start("big.jsonl", text.into_bytes());
    for _ in 0..3 {
        assert!(matches!(job.step(), StepOutcome::Progress(p) if p.stage == Stage::Read));
    }
    assert!(!job.cancel(), "a job that is reading is dropped at once");
}
