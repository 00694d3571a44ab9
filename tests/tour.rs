//! The guided tour in the classroom's room, natively: the simulated Crazyflie
//! of the page (its scene and its realistic room: noise, lost packets,
//! occlusions, reflections, at most 4 stations at once) is moved to every stop,
//! its angle stream goes through the page's reducer in the radio's 100 ms
//! batches, the stop's sample is taken as the tour hook takes it, the tour
//! goes on by `advance`, and the live session is solved by the worker's job.
//! Every station must end within 5 mm of the room's truth (`--nocapture`
//! prints the errors). The link is the page's own (Crazyradio, client) in
//! virtual time: when packets arrive decides which stations a space sample's
//! 10 ms window holds, so the test reads them as the page does.

use std::collections::BTreeMap;
use std::time::Duration;

use futures::future::{select, Either};
use futures::stream::{LocalBoxStream, StreamExt};
use lhgeo_app::job::{Job, StepOutcome};
use lhgeo_app::radio::event::RadioEvent;
use lhgeo_app::state::capture::Note;
use lhgeo_app::state::{Action, AppState, CaptureAction};
use lhgeo_app::tour::{advance, stops, TourState, TourStop};
use lhgeo_capture::AnglePacket;
use lhgeo_crazyflie_link::client::AngleSample;
use lhgeo_crazyflie_link::connection::{self, run_until, LinkOptions};
use lhgeo_crazyflie_link::{ClientOptions, Clock, Crazyflie, VirtualClock};
use lhgeo_crazyflie_sim::{DeckPath, RoomEffects, Scene, Sim, SimOptions};
use lhgeo_geometry::{BsId, Pose, SampleRole};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

/// The tour hook's timing (src/ui/capture.rs): the stream settles this long
/// at a new place before the sample is taken, ms.
const SETTLE_MS: u64 = 1500;
/// The simulated Crazyflie's address (the page's default URI).
const URI: &str = "radio://0/80/2M/E7E7E7E7E7";

fn pose_of(q: [f64; 4]) -> Pose {
    Pose::from_parts(
        Translation3::new(q[0], q[1], q[2]),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[3].to_radians()),
    )
}

/// The classroom's simulation with `n` stations, as the page builds it
/// (src/radio/service.rs `classroom`).
fn classroom(n: u8, clock: &VirtualClock) -> Sim {
    let mut opts = SimOptions::default();
    opts.crazyflie.scene = Scene::ring(n);
    opts.crazyflie.room = RoomEffects::classroom();
    opts.crazyflie.slots = opts.crazyflie.slots.max(n);
    Sim::new(clock.shared(), opts)
}

/// The page's reducer fed by the simulated Crazyflie's angle stream.
struct Page {
    state: AppState,
}

impl Page {
    fn reduce(&mut self, a: Action) {
        self.state = std::mem::take(&mut self.state).reduce(a);
    }

    /// 100 ms of the stream into the reducer, as one batch of the radio
    /// service (packets stamped when the link delivered them), then the
    /// capture clock's tick.
    async fn batch(&mut self, stream: &mut LocalBoxStream<'static, AngleSample>, clock: &VirtualClock) {
        let end = clock.now() + Duration::from_millis(100);
        let mut batch = Vec::new();
        let mut tick = clock.sleep(end - clock.now());
        loop {
            match select(stream.next(), &mut tick).await {
                Either::Left((Some(a), _)) => {
                    let (bs, sensors) = (a.packet.base_station, a.packet.sensor_angles());
                    batch.push(AnglePacket::from_sensor_angles(a.time.as_secs_f64(), bs, sensors, None));
                }
                Either::Left((None, _)) => panic!("the angle stream ended"),
                Either::Right(((), _)) => break,
            }
        }
        self.reduce(Action::Radio(RadioEvent::Angles(batch)));
        self.reduce(Action::Capture(CaptureAction::Tick(clock.now().as_secs_f64())));
    }
}

/// Tour the classroom room of `n` stations along `tour` as the tour hook
/// does; per station, how far the solution is from the room's truth, m
/// (absent: not solved), and the samples taken.
fn tour_errors(n: u8, tour: &[TourStop]) -> (BTreeMap<BsId, f64>, usize) {
    let clock = VirtualClock::new();
    let sim = classroom(n, &clock);
    let c = clock.clone();
    let page = clock.run(async {
        let parts = connection::open(&URI.parse().unwrap(), sim.radio_transport(), c.shared(), LinkOptions::default())
            .await
            .unwrap();
        let (cf, driver) = Crazyflie::new(parts, c.shared(), ClientOptions::default());
        run_until(driver, async {
            cf.init().await.unwrap();
            let mut stream = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let mut page = Page { state: AppState::default() };
            let mut at = TourState::START;
            while let TourState::Moving { stop: i, attempt } = at {
                sim.crazyflie.borrow_mut().set_deck_path(DeckPath::Fixed(pose_of(tour[i].at)));
                for _ in 0..SETTLE_MS / 100 {
                    page.batch(&mut stream, &c).await;
                }
                let after = page.state.capture.doc.samples().last().map(|s| s.id);
                let before = page.state.capture.note.clone();
                page.reduce(Action::Capture(CaptureAction::Take(tour[i].role)));
                at = TourState::Taking { stop: i, after, attempt };
                // a static capture answers within its 2 s timeout
                for _ in 0..25 {
                    let note = &page.state.capture.note;
                    let refused = *note != before && matches!(note, Some(Note::Refused(_) | Note::EditFailed(_)));
                    assert!(!refused, "stop {} of the {n}-station tour refused: {note:?}", i + 1);
                    let next = advance(at, &page.state.capture.doc, refused, tour.len());
                    if next != at {
                        at = next;
                        break;
                    }
                    page.batch(&mut stream, &c).await;
                }
                assert!(!matches!(at, TourState::Taking { .. }), "stop {} never answered", i + 1);
            }
            page
        })
        .await
        .unwrap()
    });
    let taken = page.state.capture.doc.samples().len();
    let mut job = Job::solve(page.state.capture.input(), None);
    let result = loop {
        match job.step() {
            StepOutcome::Progress(_) => {}
            StepOutcome::Done(res) => break res,
            StepOutcome::Failed(e) => panic!("{n} stations: {e}"),
        }
    };
    let truth = &sim.crazyflie.borrow().opts.scene.room.world_from_bs;
    let errors = result
        .world_from_bs
        .iter()
        .map(|(b, p)| (*b, (p.translation.vector - truth[b].translation.vector).norm()))
        .collect();
    (errors, taken)
}

fn mm(errors: &BTreeMap<BsId, f64>) -> String {
    errors.iter().map(|(b, e)| format!("BS {} {:.1}", b + 1, e * 1e3)).collect::<Vec<_>>().join(", ")
}

#[test]
fn a_tour_of_the_classroom_room_solves_every_station_within_5_mm_of_its_truth() {
    for n in [2u8, 4, 8, 16] {
        let tour = stops(&Scene::ring(n).room.world_from_bs);
        let (errors, taken) = tour_errors(n, &tour);
        println!("{n} stations, {taken} samples: {} mm", mm(&errors));
        assert_eq!(taken, tour.len(), "every stop took its sample");
        assert_eq!(errors.len(), n as usize, "every station solved: {}", mm(&errors));
        assert!(errors.values().all(|e| *e < 0.005), "{n} stations: {} mm", mm(&errors));
    }
}

/// The stations the deck receives at each stop of `tour` in the room of `n`
/// stations: the simulator's own rule (field of view, range, incidence, the
/// 4 strongest), without occlusions.
fn received(n: u8, tour: &[TourStop]) -> Vec<Vec<BsId>> {
    let room = RoomEffects { occlusion_rate_hz: 0.0, ..RoomEffects::classroom() };
    let mut cf = lhgeo_crazyflie_sim::SimCrazyflie::new(lhgeo_crazyflie_sim::CrazyflieOptions {
        scene: Scene::ring(n),
        room,
        slots: 16,
        ..Default::default()
    });
    tour.iter()
        .map(|s| {
            cf.set_deck_path(DeckPath::Fixed(pose_of(s.at)));
            cf.strongest_at(Duration::ZERO)
        })
        .collect()
}

#[test]
fn the_stops_stay_in_the_room_below_the_stations_and_see_every_station_and_pair_of_neighbours_from_several_places() {
    for n in [2u8, 4, 8, 16] {
        let stations = Scene::ring(n).room.world_from_bs;
        let tour = stops(&stations);
        assert!(tour.len() <= 40, "{n} stations: {} stops, the e2e tour must stay short", tour.len());
        let (lo, hi) = stations.values().fold(([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]), |(lo, hi), p| {
            let t = p.translation.vector;
            (std::array::from_fn(|i| lo[i].min(t[i])), std::array::from_fn(|i| hi[i].max(t[i])))
        });
        for s in &tour {
            let [x, y, z, _] = s.at;
            assert!((lo[0]..=hi[0]).contains(&x) && (lo[1]..=hi[1]).contains(&y), "{n} stations: {s:?} outside");
            assert!((0.0..=lo[2] - 1.0).contains(&z), "{n} stations: {s:?} not below the stations");
        }
        let seen = received(n, &tour);
        let space: Vec<&Vec<BsId>> =
            tour.iter().zip(&seen).filter(|(s, _)| s.role == SampleRole::Space).map(|(_, v)| v).collect();
        for b in stations.keys() {
            let k = space.iter().filter(|v| v.contains(b)).count();
            assert!(k >= 4, "{n} stations: BS {} received at {k} space stops", b + 1);
        }
        // the ring's neighbours
        for b in 0..n {
            let c = (b + 1) % n;
            let k = space.iter().filter(|v| v.contains(&b) && v.contains(&c)).count();
            assert!(k >= 2, "{n} stations: BS {} and BS {} together at {k} space stops", b + 1, c + 1);
        }
    }
}
