//! Host tests of the page's one reducer: sequences of actions → state.

use std::rc::Rc;

use lhgeo_app::messages::{
    BsRow, JobError, JobResult, Outcome, Progress, SolverEvent, SolverRequest, Stage, WorkerInfo,
};
use lhgeo_app::radio::event::{LinkChoice, RadioError, RadioEvent, SlotRecord, WriteProgress};
use lhgeo_app::state::radio::{Phase, StreamState, WriteState};
use lhgeo_app::state::{Action, AppState, PageError, SolveState};
use lhgeo_crazyflie_link::TransportError;
use lhgeo_geometry::{Pose, SystemType};

fn result(name: &str) -> JobResult {
    JobResult {
        file_name: name.into(),
        sample_ids: vec![],
        outcome: Outcome::Loaded,
        samples_used: 3,
        samples_rejected: 0,
        world_from_bs: Default::default(),
        system_type: SystemType::Lh2,
        config_yaml: None,
        samples: vec![],
        crossing_beam_m: None,
        verification_m: None,
        alternative_config_yaml: None,
        verdict: None,
        cost_trace: vec![],
        base_stations: vec![BsRow {
            id: 0,
            samples: 3,
            links: 1,
            position_m: None,
            residual_rms_rad: None,
            position_sigma_m: None,
            facing: None,
            notes: vec![],
            uncertainty: None,
        }],
    }
}
const W: WorkerInfo = WorkerInfo { in_worker: true, elapsed_ms: 5.0, warm_start: false };
fn progress() -> Progress {
    Progress { stage: Stage::Refine, fraction: 0.5, iteration: Some(2), cost: Some(1.0) }
}
fn open(s: AppState, name: &str) -> AppState {
    s.reduce(Action::OpenFile { file_name: name.into(), bytes: Rc::new(b"bytes".to_vec()) })
}
fn shown_name(s: &AppState) -> Option<&str> {
    s.result.as_ref().map(|r| r.result.file_name.as_str())
}

#[test]
fn opening_a_file_mints_a_job_and_queues_its_request() {
    let s = open(AppState::default(), "a.yaml");
    let job = s.running_job().expect("running");
    assert_eq!(s.outbox.pending.len(), 1);
    let (n, req) = s.outbox.pending[0].clone();
    assert_eq!(*req, SolverRequest::OpenFile { job, file_name: "a.yaml".into(), bytes: b"bytes".to_vec() });
    // the hook sent it: the outbox forgets it, the job stays
    let s = s.reduce(Action::Sent(n));
    assert!(s.outbox.pending.is_empty());
    assert_eq!(s.running_job(), Some(job));
}

/// Two files opened before the hook sends anything get two ids, in order
/// (a file opened while the demo loads no longer reuses the demo's id).
#[test]
fn job_ids_are_minted_in_the_reducer_and_never_repeat() {
    let s = open(open(AppState::default(), "demo"), "file");
    let ids: Vec<_> = s.outbox.pending.iter().map(|(_, r)| r.job()).collect();
    assert_eq!(ids.len(), 2);
    assert_ne!(ids[0], ids[1]);
    assert_eq!(s.running_job(), Some(ids[1]), "the newer one is current");
    let first = s.outbox.pending[0].0;
    let s = s.reduce(Action::Sent(first));
    assert_eq!(s.outbox.pending.len(), 1, "only what was sent is dropped");
}

#[test]
fn progress_then_done_counts_updates_and_keeps_result() {
    let s = open(AppState::default(), "a");
    let job = s.running_job().unwrap();
    let s = s.reduce(Action::Solver(SolverEvent::Progress { job, progress: progress() }));
    let s = s.reduce(Action::Solver(SolverEvent::Progress { job, progress: progress() }));
    let s = s.reduce(Action::Solver(SolverEvent::Done { job, result: Box::new(result("a")), worker: W }));
    assert!(matches!(s.solve, SolveState::Done { updates: 2 }), "{:?}", s.solve);
    assert_eq!(shown_name(&s), Some("a"));
}

#[test]
fn failure_shows_error_and_keeps_previous_result() {
    let s = open(AppState::default(), "good");
    let j1 = s.running_job().unwrap();
    let s = s.reduce(Action::Solver(SolverEvent::Done { job: j1, result: Box::new(result("good")), worker: W }));
    let s = open(s, "bad");
    let j2 = s.running_job().unwrap();
    assert_ne!(j1, j2);
    let err = JobError::UnreadableFile { file_name: "bad".into(), detail: "line 3: not YAML".into() };
    let s = s.reduce(Action::Solver(SolverEvent::Failed { job: j2, error: err.clone() }));
    assert_eq!(s.error, Some(PageError::Job(err)));
    assert_eq!(s.error.as_ref().unwrap().to_string(), "cannot read bad: line 3: not YAML");
    assert_eq!(s.solve, SolveState::Idle);
    assert_eq!(shown_name(&s), Some("good"));
    let s = s.reduce(Action::DismissError);
    assert_eq!(s.error, None);
}

#[test]
fn events_of_a_replaced_job_are_ignored() {
    let s = open(AppState::default(), "old");
    let j1 = s.running_job().unwrap();
    let s = open(s, "new");
    let j2 = s.running_job().unwrap();
    let s = s.reduce(Action::Solver(SolverEvent::Done { job: j1, result: Box::new(result("old")), worker: W }));
    assert!(matches!(&s.solve, SolveState::Running { name, .. } if name == "new"));
    assert!(s.result.is_none());
    let s = s.reduce(Action::Solver(SolverEvent::Cancelled { job: j2 }));
    assert!(matches!(&s.solve, SolveState::Cancelled { name } if name == "new"));
}

#[test]
fn cancel_asks_the_worker_for_the_running_job_only() {
    let s = AppState::default().reduce(Action::CancelSolve);
    assert!(s.outbox.pending.is_empty(), "nothing to cancel");
    let s = open(s, "a");
    let job = s.running_job().unwrap();
    let s = s.reduce(Action::CancelSolve);
    assert_eq!(*s.outbox.pending.last().unwrap().1, SolverRequest::Cancel { job });
}

#[test]
fn a_file_error_in_the_page_keeps_the_result() {
    let s = open(AppState::default(), "a");
    let job = s.running_job().unwrap();
    let s = s.reduce(Action::Solver(SolverEvent::Done { job, result: Box::new(result("a")), worker: W }));
    let s = s.reduce(Action::FileFailed("could not read x: gone".into()));
    assert_eq!(s.error.as_ref().unwrap().to_string(), "could not read x: gone");
    assert_eq!(shown_name(&s), Some("a"));
}

// ---- the radio part of the state, folded from the service's events ----

fn connected() -> AppState {
    [
        RadioEvent::Connecting(LinkChoice::Sim),
        RadioEvent::Connected {
            choice: LinkChoice::Sim,
            device: "sim".into(),
            uri: "radio://0/80/2M/E7E7E7E7E7".into(),
        },
        RadioEvent::Protocol(10),
        RadioEvent::Ready,
        RadioEvent::Records(vec![
            SlotRecord { geometry: Some(Pose::identity()), calibration_uid: Some(7) },
            SlotRecord::default(),
        ]),
    ]
    .into_iter()
    .fold(AppState::default(), |s, e| s.reduce(Action::Radio(e)))
}

#[test]
fn a_connection_is_folded_from_the_service_events() {
    let s = connected();
    assert!(s.radio.connected() && s.radio.ready);
    assert_eq!(s.radio.protocol, Some(10));
    assert_eq!(s.radio.slots.len(), 2);
    assert_eq!(s.radio.slots[&0].record.calibration_uid, Some(7));
    assert!(s.radio.slots[&1].record.geometry.is_none());
}

#[test]
fn rates_mark_who_is_received_and_stopping_the_stream_clears_them() {
    let s = connected().reduce(Action::Radio(RadioEvent::Stream(true)));
    let s = s.reduce(Action::Radio(RadioEvent::Rates([(1, 48.0), (3, 12.0)].into_iter().collect())));
    assert_eq!(s.radio.stream, StreamState::On);
    assert_eq!(s.radio.receiving().collect::<Vec<_>>(), [1, 3]);
    assert_eq!(s.radio.slots[&0].rate_hz, Some(0.0), "a slot not in the window is received at 0/s");
    let s = s.reduce(Action::Radio(RadioEvent::Stream(false)));
    assert_eq!(s.radio.receiving().count(), 0);
    assert!(s.radio.slots.values().all(|r| r.rate_hz.is_none()));
}

#[test]
fn a_lost_link_keeps_the_error_and_a_user_disconnect_does_not() {
    let lost = RadioError::Usb(TransportError::Disconnected);
    let s = connected().reduce(Action::Radio(RadioEvent::Disconnected(Some(lost.clone()))));
    assert_eq!(s.radio.phase, Phase::Idle);
    assert_eq!(s.radio.error, Some(lost));
    let s = s.reduce(Action::DismissRadioError);
    assert_eq!(s.radio.error, None);
    let s = connected()
        .reduce(Action::Radio(RadioEvent::Disconnecting))
        .reduce(Action::Radio(RadioEvent::Disconnected(None)));
    assert_eq!((s.radio.phase.clone(), s.radio.error.clone()), (Phase::Idle, None));
}

#[test]
fn a_new_connection_starts_clean_but_keeps_the_uri_and_the_known_device() {
    let s = connected()
        .reduce(Action::SetUri("radio://0/60/1M/E7E7E7E7E7".into()))
        .reduce(Action::Radio(RadioEvent::KnownDevice(Some((LinkChoice::Radio, "Crazyradio PA".into())))))
        .reduce(Action::Radio(RadioEvent::Write(WriteProgress::Persisted { written: 3, cleared: 0 })))
        .reduce(Action::Radio(RadioEvent::Connecting(LinkChoice::Radio)));
    assert_eq!(s.radio.uri, "radio://0/60/1M/E7E7E7E7E7");
    assert_eq!(s.radio.known_device, Some((LinkChoice::Radio, "Crazyradio PA".into())));
    assert!(s.radio.slots.is_empty());
    assert_eq!(s.radio.write, WriteState::Idle);
    assert_eq!(s.radio.phase, Phase::Connecting(LinkChoice::Radio));
}

#[test]
fn write_progress_is_shown_and_a_write_in_flight_is_known() {
    let s = connected().reduce(Action::Radio(RadioEvent::Write(WriteProgress::Writing(2))));
    assert!(s.radio.writing());
    let s = s.reduce(Action::Radio(RadioEvent::Write(WriteProgress::Verified(3))));
    assert!(s.radio.writing());
    let s = s.reduce(Action::Radio(RadioEvent::Write(WriteProgress::Failed(RadioError::NotConnected))));
    assert!(!s.radio.writing());
}

#[test]
fn radio_errors_give_advice_where_there_is_a_known_fix() {
    assert!(RadioError::Usb(TransportError::PermissionDenied).advice().unwrap().contains("udev"));
    assert!(RadioError::Usb(TransportError::Busy).advice().is_some());
    assert_eq!(RadioError::NoGeometry.advice(), None);
}

#[test]
fn re_reading_the_slots_after_a_write_keeps_the_rates() {
    let s = connected()
        .reduce(Action::Radio(RadioEvent::Stream(true)))
        .reduce(Action::Radio(RadioEvent::Rates([(0, 50.0)].into_iter().collect())))
        .reduce(Action::Radio(RadioEvent::Records(vec![SlotRecord::default(); 2])));
    assert_eq!(s.radio.slots[&0].rate_hz, Some(50.0));
    assert!(s.radio.slots[&0].record.geometry.is_none(), "the new records replace the old");
    // an operation error while connected keeps the link
    let s = s.reduce(Action::Radio(RadioEvent::Error(RadioError::NoGeometry)));
    assert!(s.radio.connected());
    assert_eq!(s.radio.error, Some(RadioError::NoGeometry));
    let lost = RadioError::Link(lhgeo_crazyflie_link::LinkError::Transport(
        lhgeo_crazyflie_link::TransportError::Disconnected,
    ));
    assert!(lost.advice().is_some_and(|a| a.contains("replug")));
}

#[test]
fn a_crashed_worker_is_replaced_and_nothing_shown_is_lost() {
    let s = open(AppState::default(), "a.yaml");
    let a = s.running_job().unwrap();
    let s = s.reduce(Action::Solver(SolverEvent::Done { job: a, result: Box::new(result("a.yaml")), worker: W }));
    let s = open(s, "b.yaml");
    let b = s.running_job().unwrap();
    let generation = s.solver_generation;
    let s = s.reduce(Action::Solver(SolverEvent::Crashed { job: Some(b), message: "index out of bounds".into() }));
    assert_eq!(s.running_job(), None, "the dead worker's job is dropped");
    assert_eq!(s.solver_generation, generation + 1, "a new worker is asked for");
    assert_eq!(shown_name(&s), Some("a.yaml"), "the last result stays");
    let Some(PageError::Solver(m)) = &s.error else { panic!("a solver error is shown: {:?}", s.error) };
    assert!(m.contains("b.yaml") && m.contains("index out of bounds") && m.contains("new solver"), "{m}");
    // the next file goes to the new worker as usual
    let s = open(s, "c.yaml");
    assert!(s.running_job().is_some_and(|c| c != b));
    // a crash between jobs (no job) still replaces the worker
    let s = AppState::default().reduce(Action::Solver(SolverEvent::Crashed { job: None, message: "x".into() }));
    assert_eq!(s.solver_generation, 1);
    assert!(matches!(&s.error, Some(PageError::Solver(m)) if m.contains("between jobs")));
}

#[test]
fn a_quiet_worker_is_reported_and_restarted_only_when_the_user_asks() {
    let s = open(AppState::default(), "big.yaml");
    let job = s.running_job().unwrap();
    let s = s.reduce(Action::SolverQuiet { job: job + 100, seconds: 30 });
    assert_eq!(s.solver_quiet_s, None, "another job's watchdog is ignored");
    let s = s.reduce(Action::SolverQuiet { job, seconds: 30 });
    assert_eq!(s.solver_quiet_s, Some(30));
    assert_eq!(s.running_job(), Some(job), "still running: only the user gives up on it");
    // any word from the worker clears it
    let s = s.reduce(Action::Solver(SolverEvent::Progress { job, progress: progress() }));
    assert_eq!(s.solver_quiet_s, None);
    let s = s.reduce(Action::SolverQuiet { job, seconds: 45 }).reduce(Action::RestartSolver);
    assert_eq!(s.running_job(), None);
    assert_eq!(s.solver_generation, 1);
    assert_eq!(s.solver_quiet_s, None);
    assert!(matches!(&s.error, Some(PageError::Solver(m)) if m.contains("restarted")));
}
