//! Host tests of teaching mode: the demo's solve recorded by the worker's
//! job, walked step by step (crate::teach), and the page's reducer around it.

use std::rc::Rc;

use lhgeo_app::job::{Job, Kept, StepOutcome};
use lhgeo_app::messages::{JobError, JobResult, Outcome, SolverEvent, SolverRequest, WorkerInfo};
use lhgeo_app::state::{Action, AppState, PageError};
use lhgeo_app::teach::{caption, scene, steps, title, Step};
use lhgeo_app::view3d::{Scene, ViewState};
use lhgeo_geometry::lesson::Lesson;

const DEMO: &[u8] = include_bytes!("../static/demo/session.yaml");
const W: WorkerInfo = WorkerInfo { in_worker: true, elapsed_ms: 5.0, warm_start: false };

fn solved_demo() -> (JobResult, Kept) {
    let mut job = Job::start("demo", DEMO.to_vec());
    for _ in 0..10_000 {
        match job.step() {
            StepOutcome::Progress(_) => {}
            StepOutcome::Done(r) => return (*r, job.take_kept().expect("a solve keeps its estimator")),
            StepOutcome::Failed(e) => panic!("{e}"),
        }
    }
    panic!("the demo never finished");
}

fn demo_lesson() -> (JobResult, Lesson) {
    let (r, kept) = solved_demo();
    let lesson = kept.lesson().expect("the demo's lesson");
    (r, lesson)
}

#[test]
fn the_steps_go_mirror_chain_iterations_alignment_and_end_on_the_shown_geometry() {
    let (r, l) = demo_lesson();
    let s = steps(&l);
    let n = r.world_from_bs.len();
    assert!(n >= 2);
    assert_eq!(s[0], Step::Mirror);
    assert_eq!(&s[1..=n], &(1..=n).map(Step::Chain).collect::<Vec<_>>()[..]);
    assert_eq!(s.last(), Some(&Step::Alignment));
    let iterations: Vec<usize> =
        s.iter().filter_map(|x| if let Step::Iteration(i) = x { Some(*i) } else { None }).collect();
    assert_eq!(iterations, (0..l.iterations.len()).collect::<Vec<_>>());
    assert!(l.iterations.len() >= 3, "the demo takes a few iterations: {}", l.iterations.len());

    // The lesson replays the cold solve the result came from: its last
    // iteration and its alignment put every station where the table does.
    let base = Scene::from_result(&r);
    for step in [Step::Iteration(l.iterations.len() - 1), Step::Alignment] {
        let sc = scene(&base, &l, step, r.system_type);
        assert_eq!(sc.stations.len(), n, "{step:?}");
        for m in &sc.stations {
            let want = r.world_from_bs[&m.id].translation.vector;
            assert!((m.position.coords - want).norm() < 1e-6, "{step:?} BS {}: {} vs {want}", m.id, m.position);
        }
    }
}

#[test]
fn each_step_draws_what_it_explains() {
    let (r, l) = demo_lesson();
    let base = Scene::from_result(&r);
    let sys = r.system_type;
    // the mirror step: every station of its sample has its mirror pose drawn dashed, and a ray to each pose
    let mirror = l.mirror.as_ref().expect("the demo's origin sample sees two stations");
    let sc = scene(&base, &l, Step::Mirror, sys);
    let with_two = mirror.stations.iter().filter(|s| s.candidates.len() == 2).count();
    assert!(with_two >= 2);
    assert_eq!(sc.other_candidate.len(), with_two);
    assert_eq!(sc.guides.len(), mirror.stations.iter().map(|s| s.candidates.len()).sum::<usize>());
    // and the view's caption says what the dashed poses are here, not the one-station picker's words
    let words = lhgeo_app::view3d::caption(&sc, &ViewState::new(&sc, 800.0, 500.0));
    assert!(words.contains("mirror pose") && !words.contains("pick it above"), "{words}");
    // chaining: stations appear one by one, each joined to the one it was placed from
    for k in 1..=l.chain.len() {
        let sc = scene(&base, &l, Step::Chain(k), sys);
        let ids: Vec<_> = sc.stations.iter().map(|m| m.id).collect();
        let mut want: Vec<_> = l.chain[..k].iter().map(|c| c.bs).collect();
        want.sort_unstable();
        assert_eq!(ids, want, "chain step {k}");
        assert_eq!(sc.guides.len(), k - 1, "one join per station after the first");
    }
    // refining: the stations are where that iteration had them, the end dashed beside them
    let first = scene(&base, &l, Step::Iteration(0), sys);
    let moved = first.stations.iter().map(|m| (m.position.coords - r.world_from_bs[&m.id].translation.vector).norm());
    assert!(moved.fold(0.0, f64::max) > 1e-6, "the start is not the end");
    assert_eq!(first.compared.as_ref().map(|c| c.1.len()), Some(r.world_from_bs.len()));
    // alignment: the raw frame's stations as crosses
    let al = scene(&base, &l, Step::Alignment, sys);
    assert_eq!(al.compared.as_ref().map(|c| c.0.as_str()), Some("the raw frame"));
    // one box for every step, so that the camera's Home view does not jump
    for step in steps(&l) {
        let sc = scene(&base, &l, step, sys);
        assert_eq!((sc.min, sc.max), (first.min, first.max), "{step:?}");
    }
}

#[test]
fn the_words_carry_the_figures_of_their_step() {
    let (_, l) = demo_lesson();
    let name = |i: usize| format!("#{}", i + 1);
    let m = l.mirror.as_ref().unwrap();
    let t = caption(&l, Step::Mirror, &name);
    assert!(t.contains(&format!("Sample #{}", m.session_index + 1)), "{t}");
    assert!(t.contains("mrad") && t.contains("BS "), "{t}");
    let root = caption(&l, Step::Chain(1), &name);
    assert!(root.contains(&format!("BS {}", l.chain[0].bs + 1)) && root.contains("first"), "{root}");
    let joined = caption(&l, Step::Chain(2), &name);
    assert!(joined.contains(&format!("{} shared sample", l.chain[1].shared_samples)), "{joined}");
    let (i, step) =
        l.iterations.iter().enumerate().find(|(_, it)| it.lambda.is_some()).expect("an LM step records its damping");
    let t = caption(&l, Step::Iteration(i), &name);
    assert!(t.contains("λ =") && t.contains(&format!("Iteration {}", step.iteration)), "{t}");
    assert!(title(&l, Step::Iteration(i)).contains(&step.iteration.to_string()));
    let t = caption(&l, Step::Alignment, &name);
    assert!(t.contains(&format!("{:.4}", l.alignment.scale)), "{t}");
}

fn shown(s: AppState) -> (AppState, u32) {
    let s = s.reduce(Action::OpenFile { file_name: "demo".into(), bytes: Rc::new(DEMO.to_vec()) });
    let job = s.running_job().unwrap();
    let s = s.reduce(Action::Solver(SolverEvent::Done {
        job,
        result: Box::new(JobResult::empty("demo", Outcome::Solved { termination: None })),
        worker: W,
    }));
    (s, job)
}

#[test]
fn the_reducer_asks_for_the_lesson_walks_it_within_its_ends_and_ends_it_with_a_new_result() {
    let (_, lesson) = demo_lesson();
    let n = steps(&lesson).len();
    let (s, shown_job) = shown(AppState::default());
    let s = s.reduce(Action::Teach);
    let teach = s.teach_job.expect("asked");
    assert_eq!(*s.outbox.pending.last().unwrap().1, SolverRequest::Teach { job: teach });
    // asking again while it records sends nothing more
    let queued = s.outbox.pending.len();
    let s = s.reduce(Action::Teach);
    assert_eq!(s.outbox.pending.len(), queued);
    let s = s.reduce(Action::Solver(SolverEvent::Lesson { job: teach, lesson: Box::new(lesson.clone()) }));
    let t = s.teaching.clone().expect("teaching");
    assert_eq!((t.job, t.at, t.steps.len(), t.step()), (shown_job, 0, n, Step::Mirror));
    let s = s.reduce(Action::TeachStep(-1));
    assert_eq!(s.teaching.as_ref().unwrap().at, 0, "no step before the first");
    let s = s.reduce(Action::TeachStep(2));
    assert_eq!(s.teaching.as_ref().unwrap().at, 2);
    let s = s.reduce(Action::TeachStep(1000));
    assert_eq!(s.teaching.as_ref().unwrap().step(), Step::Alignment, "no step after the last");
    // a late lesson of an older request is dropped; a new result ends teaching mode
    let (s, _) = shown(s);
    assert!(s.teaching.is_none());
    let s = s.reduce(Action::Solver(SolverEvent::Lesson { job: teach, lesson: Box::new(lesson) }));
    assert!(s.teaching.is_none());
}

#[test]
fn a_lesson_the_worker_cannot_record_is_an_error_and_the_result_stays() {
    let (s, _) = shown(AppState::default());
    let s = s.reduce(Action::Teach);
    let job = s.teach_job.unwrap();
    let error = JobError::NothingSolved { what: "teaching mode".into() };
    let s = s.reduce(Action::Solver(SolverEvent::Failed { job, error: error.clone() }));
    assert_eq!(s.error, Some(PageError::Job(error)));
    assert!(s.teach_job.is_none() && s.teaching.is_none() && s.result.is_some());
    // and it can be asked again
    let s = s.reduce(Action::Teach);
    assert!(s.teach_job.is_some());
}
