//! Host tests of the page's reducer: sequences of actions → state.

use lhgeo_app::messages::{BsRow, JobError, JobResult, Progress, SolverEvent, Stage, WorkerInfo};
use lhgeo_app::state::{Action, AppState, SolveState};

fn result(name: &str) -> JobResult {
    JobResult {
        file_name: name.into(),
        termination: None,
        converged: Some(true),
        samples_used: 3,
        samples_rejected: 0,
        world_from_bs: Default::default(),
        config_yaml: None,
        samples: vec![],
        crossing_beam_m: None,
        verification_m: None,
        alternative_config_yaml: None,
        base_stations: vec![BsRow {
            id: 0,
            samples: 3,
            links: 1,
            position_m: None,
            residual_rms_rad: None,
            position_sigma_m: None,
            facing: None,
            warnings: vec![],
        }],
    }
}
const W: WorkerInfo = WorkerInfo { in_worker: true, elapsed_ms: 5.0 };
fn progress() -> Progress {
    Progress { stage: Stage::Refine, fraction: 0.5, iteration: Some(2), cost: Some(1.0) }
}

#[test]
fn progress_then_done_counts_updates_and_keeps_result() {
    let s = AppState::default();
    let job = s.new_job_id();
    let s = s.reduce(Action::Started { job, file_name: "a".into() });
    let s = s.reduce(Action::Solver(SolverEvent::Progress { job, progress: progress() }));
    let s = s.reduce(Action::Solver(SolverEvent::Progress { job, progress: progress() }));
    let s = s.reduce(Action::Solver(SolverEvent::Done { job, result: Box::new(result("a")), worker: W }));
    assert!(matches!(s.solve, SolveState::Done { updates: 2, .. }), "{:?}", s.solve);
    assert_eq!(s.last_result.as_ref().map(|(r, _)| r.file_name.as_str()), Some("a"));
}

#[test]
fn failure_shows_error_and_keeps_previous_result() {
    let s = AppState::default();
    let j1 = s.new_job_id();
    let s = s.reduce(Action::Started { job: j1, file_name: "good".into() });
    let s = s.reduce(Action::Solver(SolverEvent::Done { job: j1, result: Box::new(result("good")), worker: W }));
    let j2 = s.new_job_id();
    assert_ne!(j1, j2);
    let s = s.reduce(Action::Started { job: j2, file_name: "bad".into() });
    let err = JobError::UnreadableFile { file_name: "bad".into(), detail: "line 3: not YAML".into() };
    let s = s.reduce(Action::Solver(SolverEvent::Failed { job: j2, error: err }));
    assert_eq!(s.error.as_deref(), Some("cannot read bad: line 3: not YAML"));
    assert_eq!(s.solve, SolveState::Idle);
    assert_eq!(s.last_result.as_ref().map(|(r, _)| r.file_name.as_str()), Some("good"));
}

#[test]
fn events_of_a_replaced_job_are_ignored() {
    let s = AppState::default();
    let j1 = s.new_job_id();
    let s = s.reduce(Action::Started { job: j1, file_name: "old".into() });
    let j2 = s.new_job_id();
    let s = s.reduce(Action::Started { job: j2, file_name: "new".into() });
    let s = s.reduce(Action::Solver(SolverEvent::Done { job: j1, result: Box::new(result("old")), worker: W }));
    assert!(matches!(&s.solve, SolveState::Running { file_name, .. } if file_name == "new"));
    assert!(s.last_result.is_none());
    let s = s.reduce(Action::Solver(SolverEvent::Cancelled { job: j2 }));
    assert!(matches!(&s.solve, SolveState::Cancelled { file_name } if file_name == "new"));
}
