//! Host tests of the page's one reducer: sequences of actions → state.

use std::collections::BTreeMap;
use std::rc::Rc;

use lhgeo_app::messages::{
    BsRow, JobError, JobResult, Outcome, Progress, SolverEvent, SolverRequest, Stage, WorkerInfo,
};
use lhgeo_app::radio::event::{
    LinkChoice, RadioError, RadioEvent, SlotRecord, SwarmStatus, SystemSwitch, WriteProgress,
};
use lhgeo_app::state::radio::{config_calibrations, CalibrationSource, Phase, StreamState, SwarmRow, WriteState};
use lhgeo_app::state::{Action, AppState, PageError, SolveState};
use lhgeo_crazyflie_link::proto::CalibrationRecord;
use lhgeo_crazyflie_link::swarm::CalibrationChange;
use lhgeo_crazyflie_link::{LinkError, TransportError};
use lhgeo_geometry::{BsId, Calibration, Pose, SystemType};

fn result(name: &str) -> JobResult {
    JobResult {
        samples_used: 3,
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
        ..JobResult::empty(name, Outcome::Loaded)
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

fn calibration(uid: u32) -> CalibrationRecord {
    CalibrationRecord { uid, valid: true, ..Default::default() }
}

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
            SlotRecord { geometry: Some(Pose::identity()), calibration: Some(calibration(7)) },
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
    assert_eq!(s.radio.slots[&0].record.calibration_uid(), Some(7));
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
        .reduce(Action::Radio(RadioEvent::Write(WriteProgress::Persisted { written: 3, cleared: 0, calibrations: 0 })))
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
fn a_system_switch_names_what_it_erases_and_blocks_writing_until_applied() {
    let s = connected().reduce(Action::Radio(RadioEvent::SystemType(2)));
    assert_eq!(s.radio.system(), Some(SystemType::Lh2));
    assert_eq!(s.capture.doc.system_type(), SystemType::Lh2);
    let w = s.radio.switch_warning(SystemType::Lh1);
    assert!(
        w.contains("Lighthouse 1") && w.contains("geometry now: BS 1;") && w.contains("calibration now: BS 1)"),
        "{w}"
    );
    assert_eq!(s.radio.write_blocked(), None);
    let s = s.reduce(Action::Radio(RadioEvent::SystemSwitch(SystemSwitch::Switching(SystemType::Lh1))));
    assert!(s.radio.write_blocked().is_some_and(|r| r.contains("switching to Lighthouse 1")));
    let s = s
        .reduce(Action::Radio(RadioEvent::SystemType(1)))
        .reduce(Action::Radio(RadioEvent::SystemSwitch(SystemSwitch::Pending(SystemType::Lh1))));
    assert!(s.radio.write_blocked().is_some_and(|r| r.contains("not applied yet")), "a late wipe would erase a write");
    assert_eq!(s.capture.doc.system_type(), SystemType::Lh1, "the empty session follows the drone");
    let s =
        s.reduce(Action::Radio(RadioEvent::SystemSwitch(SystemSwitch::Done { to: SystemType::Lh1, changed: true })));
    assert_eq!(s.radio.write_blocked(), None);
    assert_eq!(s.radio.system(), Some(SystemType::Lh1));
    // an unknown value is shown as unknown, not taken for a system
    let s = s.reduce(Action::Radio(RadioEvent::SystemType(7)));
    assert_eq!(s.radio.system(), None);
    // a new connection forgets the switch
    let s = s.reduce(Action::Radio(RadioEvent::Connecting(LinkChoice::Sim)));
    assert_eq!(s.radio.system_switch, None);
}

#[test]
fn a_result_is_compared_with_the_drones_geometry_or_a_file_and_a_bad_file_changes_nothing() {
    let s = connected().reduce(Action::CompareWithDrone);
    let c = s.compare.clone().expect("slot 0 holds a geometry");
    assert_eq!(c.name, "the Crazyflie's geometry");
    assert_eq!(c.world_from_bs.keys().copied().collect::<Vec<_>>(), [0], "only the valid slot");
    // A file is read by the worker (it has the YAML reader); its answer sets the comparison.
    let s = s.reduce(Action::CompareWithFile { file_name: "old.yaml".into(), bytes: Rc::new(b"yaml".to_vec()) });
    let Some((_, req)) = s.outbox.pending.last().cloned() else { panic!("a request for the worker") };
    let SolverRequest::ReadGeometry { job, ref file_name, .. } = *req else { panic!("{req:?}") };
    assert_eq!(file_name, "old.yaml");
    let answer = SolverEvent::Geometry {
        job,
        file_name: "old.yaml".into(),
        world_from_bs: [(3, Pose::identity())].into_iter().collect(),
    };
    let s = s.reduce(Action::Solver(answer));
    assert_eq!(s.compare.as_ref().map(|c| c.name.as_str()), Some("old.yaml"));
    assert_eq!(s.compare_job, None);
    // a file the worker cannot read: its message is shown, the comparison stays
    let s = s.reduce(Action::CompareWithFile { file_name: "notes.txt".into(), bytes: Rc::new(b"hello".to_vec()) });
    let job = s.compare_job.expect("asked");
    let error = JobError::UnreadableFile { file_name: "notes.txt".into(), detail: "not a system config".into() };
    let s = s.reduce(Action::Solver(SolverEvent::Failed { job, error: error.clone() }));
    assert_eq!(s.error, Some(PageError::Job(error)));
    assert_eq!(s.compare.as_ref().map(|c| c.name.as_str()), Some("old.yaml"));
    assert_eq!(s.solve, SolveState::Idle, "reading a file to compare is not a solve");
    let s = s.reduce(Action::StopComparing);
    assert_eq!(s.compare, None);
    // no valid slot: said so, nothing to compare
    let empty = AppState::default()
        .reduce(Action::Radio(RadioEvent::Records(vec![SlotRecord::default()])))
        .reduce(Action::CompareWithDrone);
    assert_eq!(empty.compare, None);
    assert!(matches!(&empty.error, Some(PageError::File(m)) if m.contains("no valid geometry")));
}

#[test]
fn the_status_bitmaps_say_which_station_was_replaced_and_which_has_no_geometry() {
    use lhgeo_crazyflie_protocol::lighthouse::BsBitmap;
    use lhgeo_crazyflie_protocol::log::LighthouseStatus;
    let status = LighthouseStatus {
        bs_available: BsBitmap(0b1111),
        bs_receive: BsBitmap(0b1011),
        bs_active: BsBitmap(0b0011),
        bs_cal_val: BsBitmap(0b1011),
        bs_geo_val: BsBitmap(0b0011),
        bs_cal_con: BsBitmap(0b1011),
        bs_cal_ud: BsBitmap(0b0010),
        status: 2,
    };
    let s = connected();
    assert!(s.radio.health().is_empty(), "nothing known before the first status");
    let s = s.reduce(Action::Radio(RadioEvent::Status(status)));
    let health = s.radio.health();
    assert_eq!(health.iter().map(|h| h.0).collect::<Vec<_>>(), [1, 3]);
    assert!(health[0].1.starts_with("BS 2: its calibration changed") && health[0].1.contains("replaced"));
    assert!(health[1].1.starts_with("BS 4: received, but the Crazyflie has no geometry"));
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
fn the_worker_says_when_its_warm_up_ended_and_a_new_worker_starts_cold() {
    let s = open(AppState::default(), "a.yaml");
    let job = s.running_job();
    let s = s.reduce(Action::Solver(SolverEvent::WarmedUp { ms: 840.0 }));
    assert_eq!(s.solver_warm_ms, Some(840.0));
    assert_eq!(s.running_job(), job, "not an event of the running job");
    let s = s.reduce(Action::Solver(SolverEvent::Crashed { job: None, message: "x".into() }));
    assert_eq!(s.solver_warm_ms, None, "the new worker warms up again");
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

// ---- writing to several Crazyflies ----

#[test]
fn the_other_crazyflies_field_lists_one_uri_per_non_empty_line() {
    let s = AppState::default()
        .reduce(Action::SetSwarmUris(" radio://0/80/2M/E7E7E7E7E8 \n\n\tradio://0/90/2M/E7E7E7E7E9\n".into()));
    assert_eq!(s.radio.swarm_uri_list(), ["radio://0/80/2M/E7E7E7E7E8", "radio://0/90/2M/E7E7E7E7E9"]);
    assert_eq!(s.radio.swarm_uris, " radio://0/80/2M/E7E7E7E7E8 \n\n\tradio://0/90/2M/E7E7E7E7E9\n", "kept as typed");
}

/// A drone written with calibrations (BS 1 and 2 copied, BS 3's cleared).
fn written() -> SwarmStatus {
    SwarmStatus::Written {
        written: 3,
        cleared: 4,
        geometry_changed: true,
        calibration: Some(CalibrationChange { written: 3, cleared: 4 }),
    }
}

#[test]
fn a_write_to_several_copies_the_valid_calibrations_read_last_and_goes_where_the_last_link_went() {
    let s = AppState::default();
    assert_eq!(s.radio.swarm_over(), LinkChoice::Radio, "no link yet: the Crazyradio");
    let none = BTreeMap::new();
    assert_eq!(s.radio.swarm_calibrations(&none), None, "nothing read: calibrations are left alone");
    // The simulated Crazyflie: slot 0 calibrated, slot 1 not.
    let s = connected();
    assert_eq!(s.radio.swarm_over(), LinkChoice::Sim);
    let from_drone = Some((CalibrationSource::Crazyflie, [(0, calibration(7))].into()));
    assert_eq!(s.radio.swarm_calibrations(&none), from_drone);
    // A system config's calibrations are the ones written, as cfcli writes a file's.
    let file: BTreeMap<BsId, Calibration> = [(2, Calibration { uid: 0x1234, ..Default::default() })].into();
    let file = config_calibrations(&file);
    assert_eq!(s.radio.swarm_calibrations(&file), Some((CalibrationSource::Config, [(2, calibration(0x1234))].into())));
    // The swarm write closes the link: the classroom and what was read stay.
    let s = s
        .reduce(Action::Radio(RadioEvent::Disconnecting))
        .reduce(Action::Radio(RadioEvent::Disconnected(None)))
        .reduce(Action::Radio(RadioEvent::SwarmStarted(vec!["radio://0/80/2M/E7E7E7E7E8".into()])))
        .reduce(Action::Radio(RadioEvent::Swarm { index: 0, status: written() }))
        .reduce(Action::Radio(RadioEvent::SwarmDone));
    assert_eq!(s.radio.swarm_over(), LinkChoice::Sim, "a second run goes to the classroom again");
    assert_eq!(s.radio.swarm_calibrations(&none), from_drone);
    // Connecting over the Crazyradio: the next write goes there, with what that drone holds.
    let s = s.reduce(Action::Radio(RadioEvent::Connecting(LinkChoice::Radio)));
    assert_eq!(s.radio.swarm_over(), LinkChoice::Radio);
    assert_eq!(s.radio.swarm_calibrations(&none), None, "not read from the new one yet");
    let s = s.reduce(Action::Radio(RadioEvent::Records(vec![
        SlotRecord::default(),
        SlotRecord { geometry: None, calibration: Some(calibration(9)) },
    ])));
    assert_eq!(s.radio.swarm_calibrations(&none), Some((CalibrationSource::Crazyflie, [(1, calibration(9))].into())));
    assert_eq!(s.radio.swarm[0].status, written(), "the last outcome stays listed");
}

#[test]
fn a_write_to_several_is_folded_per_uri_and_one_failure_leaves_the_others_their_outcome() {
    let uris: Vec<String> = ["radio://0/80/2M/E7E7E7E7E7", "radio://0/80/2M/E7E7E7E7E9", "radio://0/80/2M/E7E7E7E7E8"]
        .map(String::from)
        .into();
    let nobody = RadioError::Link(LinkError::NoCrazyflie(uris[1].clone()));
    let ev = |index, status| Action::Radio(RadioEvent::Swarm { index, status });
    let s = connected()
        .reduce(Action::Radio(RadioEvent::Disconnecting))
        .reduce(Action::Radio(RadioEvent::Disconnected(None)))
        .reduce(Action::Radio(RadioEvent::SwarmStarted(uris.clone())));
    assert!(s.radio.swarm_running && s.radio.busy(), "the dongle is in use: no connecting meanwhile");
    assert!(s.radio.swarm.iter().all(|r| r.status == SwarmStatus::Waiting));
    let s = s
        .reduce(ev(0, SwarmStatus::Connecting))
        .reduce(ev(0, SwarmStatus::Skipped))
        .reduce(ev(1, SwarmStatus::Connecting))
        .reduce(ev(1, SwarmStatus::Failed(nobody.clone())))
        .reduce(ev(2, SwarmStatus::Connecting))
        .reduce(ev(2, written()))
        .reduce(ev(7, SwarmStatus::Skipped))
        .reduce(Action::Radio(RadioEvent::SwarmDone));
    assert_eq!(
        s.radio.swarm,
        vec![
            SwarmRow { uri: uris[0].clone(), status: SwarmStatus::Skipped },
            SwarmRow { uri: uris[1].clone(), status: SwarmStatus::Failed(nobody) },
            SwarmRow { uri: uris[2].clone(), status: written() },
        ],
        "an index outside the list changes nothing"
    );
    assert!(!s.radio.swarm_running && !s.radio.busy());
    assert_eq!(s.radio.error, None, "a drone's failure is its row's, not the connection's");
}

#[test]
fn a_cancelled_write_to_several_marks_the_rest_and_a_new_connection_keeps_the_list() {
    let uris: Vec<String> = ["radio://0/80/2M/E7E7E7E7E8", "radio://0/80/2M/E7E7E7E7E9"].map(String::from).into();
    let s = AppState::default()
        .reduce(Action::SetSwarmUris(uris.join("\n")))
        .reduce(Action::Radio(RadioEvent::SwarmStarted(uris.clone())))
        .reduce(Action::Radio(RadioEvent::Swarm { index: 0, status: written() }))
        .reduce(Action::Radio(RadioEvent::Swarm { index: 1, status: SwarmStatus::Cancelled }))
        .reduce(Action::Radio(RadioEvent::SwarmDone))
        .reduce(Action::Radio(RadioEvent::Connecting(LinkChoice::Radio)));
    assert_eq!(s.radio.swarm_uri_list(), uris);
    assert_eq!(s.radio.swarm[1].status, SwarmStatus::Cancelled);
    assert!(!s.radio.swarm_running);
}

#[test]
fn the_simulated_drone_is_where_the_service_put_it_until_the_link_goes() {
    let s = AppState::default();
    assert_eq!(s.radio.sim_drone, None);
    let at = Pose::translation(0.5, -0.3, 1.0);
    let s = s.reduce(Action::Radio(RadioEvent::SimDrone(at)));
    assert_eq!(s.radio.sim_drone, Some(at));
    let s = s.reduce(Action::Radio(RadioEvent::Disconnected(None)));
    assert_eq!(s.radio.sim_drone, None);
}
