//! Host tests of "station N may have moved" (crate::health): the worker's
//! check of new samples against a geometry, the words, and the page's watch
//! that takes the samples from the angle stream while the Crazyflie holds
//! the shown geometry.

use std::collections::BTreeMap;
use std::rc::Rc;

use lhgeo_app::health::{moved, CHECK_AFTER, MIN_SAMPLES};
use lhgeo_app::job::{check, locate};
use lhgeo_app::messages::{BsRow, JobResult, Outcome, SolverEvent, SolverRequest, StationCheck, WorkerInfo};
use lhgeo_app::radio::event::{LinkChoice, RadioEvent, SlotRecord};
use lhgeo_app::state::{Action, AppState, CaptureAction};
use lhgeo_capture::AnglePacket;
use lhgeo_geometry::sim::{Scene, SceneConfig};
use lhgeo_geometry::{BsId, DeckGeometry, Pose, Sample, SampleRole};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

fn pose(x: f64, y: f64, z: f64, yaw_deg: f64) -> Pose {
    Pose::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians()),
    )
}

/// Exact samples of the scene at a few places over the room.
fn samples(scene: &Scene) -> Vec<Sample> {
    (0..10)
        .map(|k| {
            let a = k as f64 * 0.6;
            let at = pose(0.8 * a.cos(), 0.8 * a.sin(), 0.3 + 0.1 * k as f64, 20.0 * k as f64);
            Sample::new(SampleRole::Space, scene.visible_angles(&at), None)
        })
        .collect()
}

/// A shown result with `geometry`, each station solved with `rms` rad.
fn result(geometry: &BTreeMap<BsId, Pose>, rms: f64) -> JobResult {
    let rows = geometry
        .keys()
        .map(|&id| BsRow {
            id,
            samples: 50,
            links: 1,
            position_m: None,
            residual_rms_rad: Some(rms),
            position_sigma_m: None,
            facing: None,
            notes: vec![],
            uncertainty: None,
        })
        .collect();
    JobResult {
        base_stations: rows,
        world_from_bs: geometry.clone(),
        ..JobResult::empty("live", Outcome::Solved { termination: None })
    }
}

#[test]
fn a_station_knocked_by_5_cm_is_named_and_the_others_are_not() {
    let scene = Scene::new(&SceneConfig::preset_a());
    let truth = scene.world_from_bs.clone();
    assert!(truth.len() >= 3);
    let new = samples(&scene);
    let r = result(&truth, 4e-5);
    // where the stations still are: everything fits
    let fine = check(DeckGeometry::default(), &truth, new.clone());
    assert!(fine.iter().all(|c| c.samples >= MIN_SAMPLES && c.residual_rms_rad < 1e-6), "{fine:?}");
    assert!(moved(&r, &fine).is_empty());
    // station 0 moved 5 cm after the geometry was written
    let mut knocked = truth.clone();
    let q = knocked.get_mut(&0).unwrap();
    q.translation.vector += Vector3::new(0.05, 0.0, 0.0);
    let real = Scene { world_from_bs: knocked, ..scene.clone() };
    let checks = check(DeckGeometry::default(), &truth, samples(&real));
    let flagged = moved(&r, &checks);
    assert_eq!(flagged.iter().map(|f| f.0).collect::<Vec<_>>(), vec![0], "{checks:?}");
    assert!(flagged[0].1.starts_with("BS 1 may have moved") && flagged[0].1.contains("µrad"), "{}", flagged[0].1);
    assert!(checks.iter().all(|c| c.singled_out), "preset A's samples see three or more stations");
}

#[test]
fn too_few_samples_or_a_misfit_within_the_margin_flag_nothing() {
    let geometry: BTreeMap<BsId, Pose> = [(0, Pose::identity()), (1, Pose::identity())].into_iter().collect();
    let r = result(&geometry, 1e-4);
    let few = [StationCheck { bs: 0, samples: MIN_SAMPLES - 1, residual_rms_rad: 1e-2, singled_out: true }];
    assert!(moved(&r, &few).is_empty());
    let within = [StationCheck { bs: 1, samples: 20, residual_rms_rad: 3.5e-4, singled_out: true }];
    assert!(moved(&r, &within).is_empty(), "below 4× the solve's 100 µrad");
    // a noise-free solve does not make noise look like a move
    let perfect = result(&geometry, 1e-9);
    assert!(
        moved(&perfect, &[StationCheck { bs: 0, samples: 20, residual_rms_rad: 1e-4, singled_out: true }]).is_empty()
    );
    let one = moved(&r, &[StationCheck { bs: 1, samples: 20, residual_rms_rad: 1e-3, singled_out: true }]);
    assert!(one.len() == 1 && one[0].1.starts_with("BS 2 may have moved"), "{one:?}");
    // seen only beside one other station, the words say that either may be the one
    let pair = moved(&r, &[StationCheck { bs: 1, samples: 20, residual_rms_rad: 1e-3, singled_out: false }]);
    assert!(pair[0].1.starts_with("BS 2 (or the station seen with it"), "{pair:?}");
}

const W: WorkerInfo = WorkerInfo { in_worker: true, elapsed_ms: 5.0, warm_start: false };

/// The page connected to a Crazyflie whose slots hold `geometry`, with a
/// result of that geometry shown and the angle stream on.
fn flying_on(geometry: &BTreeMap<BsId, Pose>) -> AppState {
    let calibration =
        Some(lhgeo_crazyflie_link::proto::CalibrationRecord { uid: 1, valid: true, ..Default::default() });
    let records = (0..4u8).map(|id| SlotRecord { geometry: geometry.get(&id).copied(), calibration }).collect();
    let s = [
        RadioEvent::Connecting(LinkChoice::Sim),
        RadioEvent::Connected {
            choice: LinkChoice::Sim,
            device: "sim".into(),
            uri: "radio://0/80/2M/E7E7E7E7E7".into(),
        },
        RadioEvent::Protocol(10),
        RadioEvent::Ready,
        RadioEvent::Records(records),
        RadioEvent::Stream(true),
    ]
    .into_iter()
    .fold(AppState::default(), |s, e| s.reduce(Action::Radio(e)));
    let s = s.reduce(Action::OpenFile { file_name: "live".into(), bytes: Rc::new(vec![]) });
    let job = s.running_job().unwrap();
    s.reduce(Action::Solver(SolverEvent::Done { job, result: Box::new(result(geometry, 4e-5)), worker: W }))
}

/// One second of packets of the deck resting at `at`, from `t0`, then a tick.
fn second(s: AppState, scene: &Scene, at: &Pose, t0: f64) -> AppState {
    let angles = scene.visible_angles(at);
    let batch: Vec<AnglePacket> = (0..50)
        .flat_map(|k| {
            angles.iter().map(move |(&bs, v)| AnglePacket {
                time_s: t0 + 0.02 * k as f64 + 0.001 * f64::from(bs),
                bs,
                angles: *v,
                matched: None,
            })
        })
        .collect();
    s.reduce(Action::Radio(RadioEvent::Angles(batch))).reduce(Action::Capture(CaptureAction::Tick(t0 + 1.0)))
}

fn checks_asked(s: &AppState) -> Vec<usize> {
    s.outbox
        .pending
        .iter()
        .filter_map(|(_, r)| if let SolverRequest::Check { samples, .. } = &**r { Some(samples.len()) } else { None })
        .collect()
}

#[test]
fn while_the_drone_flies_on_the_shown_geometry_the_page_checks_its_newest_samples() {
    let scene = Scene::new(&SceneConfig::preset_a());
    let truth = scene.world_from_bs.clone();
    let mut s = flying_on(&truth);
    let at = pose(0.3, 0.2, 0.8, 0.0);
    for k in 0..CHECK_AFTER {
        assert!(checks_asked(&s).is_empty(), "not before {CHECK_AFTER} samples (after {k})");
        s = second(s, &scene, &at, 10.0 + k as f64);
    }
    assert_eq!(checks_asked(&s), vec![CHECK_AFTER]);
    let w = s.watch.clone().expect("watching");
    let job = w.pending.expect("a check is pending");
    let Some(SolverRequest::Check { world_from_bs, .. }) = s.outbox.pending.last().map(|(_, r)| (**r).clone()) else {
        panic!("no check")
    };
    assert_eq!(world_from_bs, truth, "checked against the geometry the drone holds");
    let stations = vec![StationCheck { bs: 0, samples: 5, residual_rms_rad: 2e-3, singled_out: false }];
    let s = s.reduce(Action::Solver(SolverEvent::Checked { job, stations: stations.clone() }));
    assert_eq!(s.watch.as_ref().map(|w| (w.pending, w.checks.clone())), Some((None, stations)));

    // a drone that does not hold the shown geometry is not watched
    let mut other = truth.clone();
    other.get_mut(&1).unwrap().translation.vector.x += 0.01;
    let mut s = flying_on(&other);
    s.result = flying_on(&truth).result;
    for k in 0..CHECK_AFTER + 1 {
        s = second(s, &scene, &at, 10.0 + k as f64);
    }
    assert!(s.watch.is_none() && checks_asked(&s).is_empty());
}

#[test]
fn the_live_drone_is_fitted_to_the_newest_window_one_fit_at_a_time_while_streaming() {
    let scene = Scene::new(&SceneConfig::preset_a());
    let truth = scene.world_from_bs.clone();
    let at = pose(0.3, 0.2, 0.8, 30.0);
    // the worker's fit: the pose the angles were made at
    let sample = Sample::new(SampleRole::Space, scene.visible_angles(&at), None);
    let got = locate(DeckGeometry::default(), &truth, sample).expect("a pose");
    assert!((got.translation.vector - at.translation.vector).norm() < 1e-4, "{got:?}");
    assert!(got.rotation.angle_to(&at.rotation) < 1e-4, "{got:?}");
    // one station alone leaves the pose ambiguous: none
    let one = Sample::new(SampleRole::Space, scene.visible_angles(&at).into_iter().take(1).collect(), None);
    assert_eq!(locate(DeckGeometry::default(), &truth, one), None);

    // the page asks while it streams with a geometry shown, one fit at a time
    let locates =
        |s: &AppState| s.outbox.pending.iter().filter(|(_, r)| matches!(**r, SolverRequest::Locate { .. })).count();
    let s = second(flying_on(&truth), &scene, &at, 10.0);
    assert_eq!(locates(&s), 1);
    let job = s.locating.pending.expect("a fit is pending");
    let s = second(s, &scene, &at, 11.0);
    assert_eq!(locates(&s), 1, "one fit at a time");
    let s = s.reduce(Action::Solver(SolverEvent::Located { job, world_from_cf: Some(at) }));
    assert_eq!(s.live_drone, Some(at), "drawn where it was fitted");
    let s = second(s, &scene, &at, 12.0);
    assert_eq!(locates(&s), 2, "the next fit after the answer");
    let s = s.reduce(Action::Radio(RadioEvent::Stream(false)));
    assert_eq!(s.live_drone, None, "no stream, no drone");
    // the simulator draws its own drone: no fits
    let s = flying_on(&truth).reduce(Action::Radio(RadioEvent::SimDrone(at)));
    assert_eq!(locates(&second(s, &scene, &at, 10.0)), 0);
}
