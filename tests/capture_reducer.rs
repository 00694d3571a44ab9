//! Host tests of the capture part of the page's reducer: angle batches from
//! the radio and the user's capture actions in, samples, refusals and solve
//! requests out. The stream is synthetic, from a known scene.

use lhgeo_app::messages::SolverRequest;
use lhgeo_app::radio::event::RadioEvent;
use lhgeo_app::state::capture::Note;
use lhgeo_app::state::{Action, AppState, CaptureAction};
use lhgeo_capture::{AnglePacket, Edit, Refusal};
use lhgeo_formats::MatchedGroup;
use lhgeo_geometry::sim::{Scene, SceneConfig};
use lhgeo_geometry::{Pose, SampleRole, SystemType};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

fn pose(x: f64, y: f64, z: f64) -> Pose {
    Pose::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.0))
}

/// `seconds` of packets (every visible station every 20 ms, exact angles)
/// of a deck resting at `at`, from `t0`, in 100 ms batches as the radio
/// service sends them.
fn still(scene: &Scene, at: &Pose, t0: f64, seconds: f64) -> Vec<Vec<AnglePacket>> {
    let angles = scene.visible_angles(at);
    let mut batches = vec![];
    let mut t = t0;
    while t < t0 + seconds {
        let batch = (0..5)
            .flat_map(|k| {
                let tk = t + 0.02 * k as f64;
                angles.iter().map(move |(&bs, v)| AnglePacket {
                    time_s: tk + 0.001 * f64::from(bs),
                    bs,
                    angles: *v,
                    matched: None,
                })
            })
            .collect();
        batches.push(batch);
        t += 0.1;
    }
    batches
}

struct Room {
    scene: Scene,
    state: AppState,
    t: f64,
}

impl Room {
    fn new() -> Room {
        Room { scene: Scene::new(&SceneConfig::preset_a()), state: AppState::default(), t: 10.0 }
    }
    fn act(&mut self, a: CaptureAction) {
        self.state = std::mem::take(&mut self.state).reduce(Action::Capture(a));
    }
    /// The deck rests at `at` for `seconds`.
    fn hold(&mut self, at: Pose, seconds: f64) {
        for b in still(&self.scene, &at, self.t, seconds) {
            self.state = std::mem::take(&mut self.state).reduce(Action::Radio(RadioEvent::Angles(b)));
        }
        self.t += seconds;
    }
    fn capture(&mut self, role: SampleRole, at: Pose) {
        self.hold(at, 0.3);
        self.act(CaptureAction::Take(role));
        self.hold(at, 2.2);
        self.act(CaptureAction::Tick(self.t));
    }
}

#[test]
fn a_guided_capture_fills_the_document_and_asks_for_a_solve_once_solvable() {
    let mut r = Room::new();
    assert_eq!(r.state.capture.doc.next_role(), SampleRole::Origin);
    r.capture(SampleRole::Origin, pose(0.0, 0.0, 0.0));
    assert!(
        matches!(r.state.capture.note, Some(Note::Added { role: SampleRole::Origin, .. })),
        "{:?}",
        r.state.capture.note
    );
    assert!(r.state.outbox.pending.is_empty(), "an origin alone is not solved");
    r.capture(SampleRole::XAxis, pose(1.0, 0.0, 0.0));
    r.capture(SampleRole::XyPlane, pose(0.4, 0.9, 0.0));
    assert_eq!(r.state.capture.doc.samples().len(), 3);
    assert_eq!(r.state.capture.doc.next_role(), SampleRole::Space);
    // now the frame is fixed: the first solve is queued
    let first = r.state.outbox.pending.last().map(|(_, q)| (**q).clone());
    match first {
        Some(SolverRequest::SolveSession { input, previous: false, .. }) => {
            assert_eq!(input.session.samples.len(), 3);
            assert_eq!(input.sample_ids.len(), 3, "the worker matches samples by id");
        }
        other => panic!("{other:?}"),
    }
    let job = r.state.running_job().expect("the live solve runs");
    assert_eq!(r.state.live_job, Some(job));
    // a space sample: the newest window, a warm re-solve of the edited session
    r.hold(pose(0.2, 0.3, 1.0), 0.3);
    r.act(CaptureAction::Take(SampleRole::Space));
    assert_eq!(r.state.capture.doc.samples().len(), 4);
    assert!(matches!(r.state.outbox.pending.last().map(|(_, q)| &**q), Some(SolverRequest::Edit { .. })));
    assert_ne!(r.state.running_job(), Some(job), "a newer job replaces the running one");
}

#[test]
fn edits_and_undo_re_solve_and_a_failed_edit_says_why() {
    let mut r = Room::new();
    r.capture(SampleRole::Origin, pose(0.0, 0.0, 0.0));
    r.capture(SampleRole::XAxis, pose(1.0, 0.0, 0.0));
    r.capture(SampleRole::XyPlane, pose(0.4, 0.9, 0.0));
    r.capture(SampleRole::XyPlane, pose(-0.5, 0.6, 0.0));
    let n = r.state.outbox.pending.len();
    let id = r.state.capture.doc.samples()[3].id;
    r.act(CaptureAction::Edit(Edit::DeleteSample(id)));
    assert_eq!(r.state.capture.doc.samples().len(), 3);
    assert_eq!(r.state.outbox.pending.len(), n + 1, "a deletion re-solves");
    r.act(CaptureAction::Undo);
    assert_eq!(r.state.capture.doc.samples()[3].id, id, "undo brings the same sample back");
    assert_eq!(r.state.outbox.pending.len(), n + 2);
    // a second origin role is refused by the document, with the reason
    r.act(CaptureAction::Edit(Edit::ChangeRole { id, role: SampleRole::Origin }));
    assert!(matches!(r.state.capture.note, Some(Note::EditFailed(_))), "{:?}", r.state.capture.note);
    assert_eq!(r.state.outbox.pending.len(), n + 2, "nothing changed, nothing solved");
}

#[test]
fn a_sample_that_sees_one_station_is_refused_with_the_reason() {
    let mut r = Room::new();
    // keep only one station's packets
    let at = pose(0.0, 0.0, 0.0);
    for b in still(&r.scene, &at, r.t, 0.3) {
        let one: Vec<AnglePacket> = b.into_iter().filter(|p| p.bs == 0).collect();
        r.state = std::mem::take(&mut r.state).reduce(Action::Radio(RadioEvent::Angles(one)));
    }
    r.act(CaptureAction::Take(SampleRole::Space));
    match &r.state.capture.note {
        Some(Note::Refused(Refusal::TooFewStations { seen, need, .. })) => {
            assert_eq!((seen.len(), *need), (1, 2));
        }
        other => panic!("{other:?}"),
    }
    assert!(r.state.capture.doc.samples().is_empty(), "nothing silently added");
}

#[test]
fn every_capture_answer_goes_to_the_drones_leds_taken_or_refused() {
    let mut r = Room::new();
    assert_eq!(r.state.capture.answered, None, "nothing to flash before a capture");
    // a space sample seeing one station only is refused
    for b in still(&r.scene, &pose(0.0, 0.0, 0.0), r.t, 0.3) {
        let one: Vec<AnglePacket> = b.into_iter().filter(|p| p.bs == 0).collect();
        r.state = std::mem::take(&mut r.state).reduce(Action::Radio(RadioEvent::Angles(one)));
    }
    r.t += 0.3;
    r.act(CaptureAction::Take(SampleRole::Space));
    assert!(matches!(r.state.capture.note, Some(Note::Refused(_))), "{:?}", r.state.capture.note);
    assert_eq!(r.state.capture.answered, Some((0, false)));
    r.capture(SampleRole::Origin, pose(0.0, 0.0, 0.0));
    assert_eq!(r.state.capture.answered, Some((1, true)));
    r.capture(SampleRole::XAxis, pose(1.0, 0.0, 0.0));
    assert_eq!(r.state.capture.answered, Some((2, true)), "a second alike is a new answer");
    // an edit is no capture: nothing to flash
    r.act(CaptureAction::Undo);
    assert_eq!(r.state.capture.answered, Some((2, true)));
}

#[test]
fn the_page_sounds_each_answer_until_the_user_turns_it_off_and_the_answers_go_on() {
    let mut r = Room::new();
    assert!(r.state.capture.sound, "on by default: hands-free capture needs it");
    r.act(CaptureAction::SetSound(false));
    assert!(!r.state.capture.sound);
    // the drone's LEDs still get every answer
    r.capture(SampleRole::Origin, pose(0.0, 0.0, 0.0));
    assert_eq!(r.state.capture.answered, Some((0, true)));
    r.act(CaptureAction::SetSound(true));
    assert!(r.state.capture.sound);
    assert_eq!(r.state.capture.answered, Some((0, true)), "turning the sound on is no answer");
}

/// `batches` with the firmware's matched stream beside the plain one: each
/// 20 ms round of stations again, as one group, a little later.
fn with_matched(batches: Vec<Vec<AnglePacket>>) -> Vec<Vec<AnglePacket>> {
    let mut group = 0u8;
    batches
        .into_iter()
        .map(|b| {
            let mut out = b.clone();
            for round in b.chunk_by(|a, b| (a.time_s / 0.02).floor() == (b.time_s / 0.02).floor()) {
                let g = MatchedGroup { id: group % 16, count: round.len() as u8 };
                out.extend(round.iter().map(|p| AnglePacket { time_s: p.time_s + 0.004, matched: Some(g), ..*p }));
                group = group.wrapping_add(1);
            }
            out
        })
        .collect()
}

#[test]
fn with_the_matched_stream_space_samples_are_its_groups_and_static_ones_count_the_plain_stream() {
    let mut r = Room::new();
    let feed = |r: &mut Room, at: Pose, seconds: f64| {
        for b in with_matched(still(&r.scene, &at, r.t, seconds)) {
            r.state = std::mem::take(&mut r.state).reduce(Action::Radio(RadioEvent::Angles(b)));
        }
        r.t += seconds;
    };
    let origin = pose(0.0, 0.0, 0.0);
    feed(&mut r, origin, 0.3);
    r.act(CaptureAction::Take(SampleRole::Origin));
    feed(&mut r, origin, 2.2);
    r.act(CaptureAction::Tick(r.t));
    let s = r.state.capture.doc.samples().last().expect("the origin sample").clone();
    assert!(s.packets.iter().all(|p| p.matched.is_none()), "a static sample averages the plain stream");
    let per_bs = s.packets.iter().filter(|p| p.bs == s.packets[0].bs).count();
    assert!(per_bs <= 50, "each rotation once: {per_bs} packets of one station");
    feed(&mut r, pose(0.3, 0.2, 1.0), 0.3);
    r.act(CaptureAction::Take(SampleRole::Space));
    assert!(matches!(r.state.capture.note, Some(Note::Added { .. })), "{:?}", r.state.capture.note);
    let s = r.state.capture.doc.samples().last().expect("the space sample");
    assert!(!s.packets.is_empty() && s.packets.iter().all(|p| p.matched.is_some()), "a firmware group");
}

#[test]
fn a_lost_link_during_a_static_capture_refuses_it_and_keeps_the_session() {
    let mut r = Room::new();
    r.capture(SampleRole::Origin, pose(0.0, 0.0, 0.0));
    r.hold(pose(1.0, 0.0, 0.0), 0.3);
    r.act(CaptureAction::Take(SampleRole::XAxis));
    r.hold(pose(1.0, 0.0, 0.0), 0.2);
    assert!(r.state.capture.capturing());
    r.state = std::mem::take(&mut r.state).reduce(Action::Radio(RadioEvent::Disconnected(None)));
    assert!(!r.state.capture.capturing());
    assert!(
        matches!(r.state.capture.note, Some(Note::Refused(Refusal::LinkLost { .. }))),
        "{:?}",
        r.state.capture.note
    );
    assert_eq!(r.state.capture.doc.samples().len(), 1, "the origin is still there");
}

#[test]
fn continuous_mode_keeps_one_sample_per_still_period() {
    let mut r = Room::new();
    r.act(CaptureAction::SetContinuous(true));
    r.hold(pose(0.2, 0.2, 1.0), 1.5);
    // moving between the two rests
    for k in 0..10 {
        let f = k as f64 / 10.0;
        r.hold(pose(0.2 + 0.6 * f, 0.2, 1.0), 0.1);
    }
    r.hold(pose(0.8, 0.2, 1.0), 1.5);
    let kept = r.state.capture.doc.samples().len();
    assert_eq!(kept, 2, "one sample per still period, {:?}", r.state.capture.note);
}

/// The live session the capture builds solves to the room's truth in the
/// worker's job (here natively, with noise-free angles).
#[test]
fn a_captured_session_solves_to_the_truth() {
    solves_to_the_truth(Room::new());
    // the classroom's room: two stations on a ring
    let scene = lhgeo_crazyflie_sim::crazyflie::Scene::ring(2).room;
    solves_to_the_truth(Room { scene, state: AppState::default(), t: 10.0 });
}

fn solves_to_the_truth(mut r: Room) {
    use lhgeo_app::job::{Job, StepOutcome};
    r.capture(SampleRole::Origin, pose(0.0, 0.0, 0.0));
    r.capture(SampleRole::XAxis, pose(1.0, 0.0, 0.0));
    r.capture(SampleRole::XyPlane, pose(0.4, 0.9, 0.0));
    r.capture(SampleRole::XyPlane, pose(-0.5, 0.6, 0.0));
    for i in 0..12 {
        let a = i as f64 / 12.0 * std::f64::consts::TAU;
        r.hold(pose(0.8 * a.cos(), 0.8 * a.sin(), 0.5 + 0.05 * i as f64), 0.3);
        r.act(CaptureAction::Take(SampleRole::Space));
    }
    assert_eq!(r.state.capture.doc.samples().len(), 16, "{:?}", r.state.capture.note);
    let mut job = Job::solve(r.state.capture.input(), None);
    let result = loop {
        match job.step() {
            StepOutcome::Progress(_) => {}
            StepOutcome::Done(res) => break res,
            StepOutcome::Failed(e) => panic!("{e}"),
        }
    };
    assert_eq!(result.converged(), Some(true), "{}", result.outcome);
    for (id, p) in &result.world_from_bs {
        let d = (p.translation.vector - r.scene.world_from_bs[id].translation.vector).norm();
        assert!(d < 1e-3, "BS {id} is {d} m off");
    }
}

#[test]
fn a_sample_of_another_system_than_the_sessions_is_refused_and_a_new_session_takes_the_drones() {
    let mut r = Room::new();
    r.state = std::mem::take(&mut r.state).reduce(Action::Radio(RadioEvent::SystemType(2)));
    r.capture(SampleRole::Origin, pose(0.0, 0.0, 0.0));
    assert_eq!(r.state.capture.doc.samples().len(), 1);
    // the drone is switched to LH1 under a session of LH2 samples
    r.state = std::mem::take(&mut r.state).reduce(Action::Radio(RadioEvent::SystemType(1)));
    assert_eq!(r.state.capture.system_mismatch(), Some((SystemType::Lh2, SystemType::Lh1)));
    r.capture(SampleRole::XAxis, pose(1.0, 0.0, 0.0));
    match &r.state.capture.note {
        Some(Note::Refused(refusal @ Refusal::OtherSystem { role: SampleRole::XAxis, .. })) => {
            assert!(refusal.to_string().contains("Start a new session"), "{refusal}")
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(r.state.capture.doc.samples().len(), 1, "nothing added, nothing lost");
    r.act(CaptureAction::New);
    assert_eq!(r.state.capture.doc.system_type(), SystemType::Lh1);
    assert_eq!(r.state.capture.system_mismatch(), None);
}
