//! The simulated room's imperfections ([`RoomEffects`]) as the angle stream shows them: the
//! noise has the configured σ and is Gaussian, packets go missing at the configured rate and
//! stations vanish for short occlusions, reflections are rare outliers of one sweep angle,
//! at most `max_stations` stations deliver in any window shorter than the hand-over, and
//! `RoomEffects::none()` is the perfect stream of before.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use lhgeo_crazyflie_link::proto::Value;
use lhgeo_crazyflie_protocol::crtp::{CrtpPacket, Port};
use lhgeo_crazyflie_protocol::localization::AngleStreamPacket;
use lhgeo_crazyflie_sim::{CrazyflieOptions, DeckPath, RoomEffects, Scene, SimCrazyflie};
use lhgeo_formats::AnglePacket;
use lhgeo_geometry::model::lh2_of_lh1;
use lhgeo_geometry::sim::{NoiseDomain, NoiseModel};
use lhgeo_geometry::{Lh1Angles, Pose};
use nalgebra::{Translation3, UnitQuaternion};

/// One angle packet as the host reads it, stamped with when it was read (≤ 1 ms late).
struct Received {
    t: Duration,
    bs: u8,
    angles: [[f32; 4]; 2],
}

fn level_at(x: f64, y: f64, z: f64) -> DeckPath {
    DeckPath::Fixed(Pose::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity()))
}

fn opts(scene: Scene, room: RoomEffects) -> CrazyflieOptions {
    let slots = scene.slots().count().max(2) as u8;
    // A queue that never fills: the room, not the radio, decides what arrives.
    CrazyflieOptions { scene, room, slots, tx_queue: usize::MAX, ..Default::default() }
}

/// Stream angles for `secs` s, reading the queue every millisecond.
fn run(opts: CrazyflieOptions, secs: u64) -> (SimCrazyflie, Vec<Received>) {
    let mut cf = SimCrazyflie::new(opts);
    assert!(cf.set_param_by_name("locSrv", "enLhAngleStream", Value::U8(1)));
    let mut out = Vec::new();
    for ms in 0..secs * 1000 {
        let now = Duration::from_millis(ms);
        while let Some(bytes) = cf.usb_pop(now) {
            let p = CrtpPacket::try_from(&bytes[..]).unwrap();
            if p.port() == Port::LOCALIZATION {
                if let Ok(a) = AngleStreamPacket::decode(p.data()) {
                    out.push(Received { t: now, bs: a.base_station, angles: a.angles() });
                }
            }
        }
    }
    (cf, out)
}

/// Sweep-angle errors (LH2, rad) of sensor `k` of a packet against the exact angles.
fn sweep_errors(r: &Received, exact: &[[f32; 4]; 2], k: usize) -> [f64; 2] {
    let lh2 = |a: &[[f32; 4]; 2]| lh2_of_lh1(&Lh1Angles { horizontal: a[0][k] as f64, vertical: a[1][k] as f64 });
    let (got, want) = (lh2(&r.angles), lh2(exact));
    [got.first - want.first, got.second - want.second]
}

fn per_station(packets: &[Received]) -> BTreeMap<u8, usize> {
    let mut n = BTreeMap::new();
    for p in packets {
        *n.entry(p.bs).or_insert(0) += 1;
    }
    n
}

#[test]
fn none_is_the_default_and_streams_the_exact_angles_of_every_station_in_view() {
    assert_eq!(RoomEffects::default(), RoomEffects::none());
    assert_eq!(CrazyflieOptions::default().room, RoomEffects::none());
    let (cf, packets) = run(opts(Scene { deck: level_at(0.4, -0.3, 0.6), ..Scene::ring(4) }, RoomEffects::none()), 10);
    // 50 Hz from each of the 4 stations, not one packet missing …
    assert_eq!(per_station(&packets).into_values().collect::<Vec<_>>(), vec![500; 4]);
    // … each one exactly the angles of the scene (as the wire carries them).
    for p in &packets {
        let exact = cf.angles_at(p.bs, p.t).unwrap();
        assert_eq!(p.angles, AngleStreamPacket::from_angles(p.bs, exact).angles(), "BS {} at {:?}", p.bs, p.t);
    }
    let s = cf.stats;
    assert_eq!((s.angles_not_received, s.angles_lost, s.angles_reflected), (0, 0, 0));
}

#[test]
fn the_noise_of_a_resting_deck_is_gaussian_with_the_configured_sigma_on_each_sweep() {
    for sigma in [4e-5, 2e-4] {
        let room = RoomEffects { noise: NoiseModel { sigma, domain: NoiseDomain::Lh2 }, ..RoomEffects::none() };
        let (cf, packets) = run(opts(Scene { deck: level_at(0.4, -0.3, 0.6), ..Scene::ring(2) }, room), 20);
        let mut e = Vec::new();
        for p in &packets {
            let exact = cf.angles_at(p.bs, p.t).unwrap();
            // sensor 0 travels as a plain f32 (the others as fp16 differences)
            e.extend(sweep_errors(p, &exact, 0));
        }
        assert_eq!(e.len(), 2 * 2000);
        let n = e.len() as f64;
        let mean = e.iter().sum::<f64>() / n;
        let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert!(mean.abs() < 4.0 * sigma / n.sqrt(), "σ {sigma}: mean {mean:e}");
        assert!((sd / sigma - 1.0).abs() < 0.05, "σ {sigma}: measured {sd:e}");
        // Gaussian, not uniform: 68 % within 1σ (a uniform of this σ has 58 %), 95 % within 2σ.
        let within = |k: f64| e.iter().filter(|x| x.abs() < k * sigma).count() as f64 / n;
        assert!((within(1.0) - 0.683).abs() < 0.025, "σ {sigma}: {} within 1σ", within(1.0));
        assert!((within(2.0) - 0.954).abs() < 0.015, "σ {sigma}: {} within 2σ", within(2.0));
    }
}

#[test]
fn packets_go_missing_at_the_configured_rate() {
    let room = RoomEffects { packet_loss: 0.1, ..RoomEffects::none() };
    let (cf, packets) = run(opts(Scene { deck: level_at(0.4, -0.3, 0.6), ..Scene::ring(4) }, room), 30);
    let sent = 4 * 30 * 50;
    let missing = sent - packets.len();
    let rate = missing as f64 / sent as f64;
    assert!((0.085..0.115).contains(&rate), "lost {rate}");
    assert_eq!(cf.stats.angles_lost as usize, missing);
    // seeded: the same room loses the same packets
    let (_, again) = run(opts(Scene { deck: level_at(0.4, -0.3, 0.6), ..Scene::ring(4) }, room), 30);
    assert!(again.iter().map(|p| (p.t, p.bs)).eq(packets.iter().map(|p| (p.t, p.bs))));
}

#[test]
fn stations_vanish_for_short_occlusions_as_often_as_configured() {
    let room = RoomEffects {
        occlusion_rate_hz: 0.5,
        occlusion: [Duration::from_millis(100), Duration::from_millis(300)],
        ..RoomEffects::none()
    };
    let secs = 60;
    let (_, packets) = run(opts(Scene { deck: level_at(0.4, -0.3, 0.6), ..Scene::ring(4) }, room), secs);
    let mut gaps = Vec::new();
    for bs in 0..4 {
        let times: Vec<Duration> = packets.iter().filter(|p| p.bs == bs).map(|p| p.t).collect();
        gaps.extend(times.windows(2).map(|w| w[1] - w[0]).filter(|g| *g > Duration::from_millis(30)));
    }
    // 0.5 per second per station: ≈ 120 in 60 s from 4 stations (two may run together).
    assert!((90..150).contains(&gaps.len()), "{} occlusions", gaps.len());
    // a gap is an occlusion plus up to one rotation: 100–300 ms becomes 80–320 ms, unless
    // two overlap (rare at 1 % of the time per station)
    assert!(gaps.iter().all(|g| g.as_millis() >= 80), "{gaps:?}");
    let longer = gaps.iter().filter(|g| g.as_millis() > 320).count();
    assert!(longer <= gaps.len() / 20, "{gaps:?}");
    let missing = 4 * secs as usize * 50 - packets.len();
    let share = missing as f64 / (4 * secs * 50) as f64;
    assert!((0.07..0.13).contains(&share), "occluded {share} of the time (0.5 × 0.2 s expected)");
}

#[test]
fn reflections_are_rare_outliers_of_one_sweep_angle_by_degrees() {
    let room = RoomEffects {
        noise: NoiseModel { sigma: 4e-5, domain: NoiseDomain::Lh2 },
        reflection_rate: 0.01,
        reflection_offset: [1f64.to_radians(), 4f64.to_radians()],
        ..RoomEffects::none()
    };
    let (cf, packets) = run(opts(Scene { deck: level_at(0.4, -0.3, 0.6), ..Scene::ring(4) }, room), 60);
    let mut outliers = 0;
    for p in &packets {
        let exact = cf.angles_at(p.bs, p.t).unwrap();
        let errors: Vec<f64> = (0..4).flat_map(|k| sweep_errors(p, &exact, k)).collect();
        // 1e-3 rad is 25σ of the noise: only a reflection is that far off
        let off: Vec<f64> = errors.iter().copied().filter(|e| e.abs() > 1e-3).collect();
        if !off.is_empty() {
            outliers += 1;
            assert_eq!(off.len(), 1, "one sweep angle of one sensor: {errors:?}");
            let deg = off[0].abs().to_degrees();
            assert!((0.99..=4.01).contains(&deg), "off by {deg}°");
        }
    }
    let rate = outliers as f64 / packets.len() as f64;
    assert!((0.006..0.014).contains(&rate), "{outliers} reflections in {} packets", packets.len());
    assert_eq!(cf.stats.angles_reflected, outliers);
}

/// A 16-station ring the deck at its centre sees completely.
fn ring16(deck: DeckPath) -> Scene {
    Scene { deck, ..Scene::ring(16) }
}

#[test]
fn a_resting_deck_receives_only_the_four_stations_whose_light_is_strongest() {
    let room = RoomEffects { max_stations: Some(4), handover: Duration::from_millis(100), ..RoomEffects::none() };
    let (cf, packets) = run(opts(ring16(level_at(1.0, 0.3, 0.5)), room), 5);
    assert_eq!((0..16).filter(|&s| cf.angles_at(s, Duration::ZERO).is_some()).count(), 16, "all in view");
    let got: BTreeSet<u8> = packets.iter().map(|p| p.bs).collect();
    // Level deck, stations all at one height: cos(incidence) / range² = height / range³,
    // so the strongest are the nearest.
    let deck = nalgebra::Vector3::new(1.0, 0.3, 0.5);
    let mut by_range: Vec<(f64, u8)> =
        cf.opts.scene.room.world_from_bs.iter().map(|(&s, p)| ((p.translation.vector - deck).norm(), s)).collect();
    by_range.sort_by(|a, b| a.0.total_cmp(&b.0));
    let nearest: BTreeSet<u8> = by_range[..4].iter().map(|x| x.1).collect();
    assert_eq!(got, nearest);
    assert_eq!(per_station(&packets).into_values().collect::<Vec<_>>(), vec![250; 4], "every rotation of those");
}

#[test]
fn never_more_than_four_stations_deliver_in_any_window_shorter_than_the_handover() {
    let room = RoomEffects::classroom();
    assert_eq!((room.max_stations, room.handover), (Some(4), Duration::from_millis(100)));
    // Circling the ring's centre and turning: the strongest four change all the time.
    let deck = DeckPath::Circle { center: [0.0, 0.0, 0.5], radius: 1.5, period_s: 10.0 };
    let (_, packets) = run(opts(ring16(deck), room), 12);
    let window = Duration::from_millis(90);
    let mut start = 0;
    let mut most = 0;
    for (end, p) in packets.iter().enumerate() {
        while packets[start].t + window < p.t {
            start += 1;
        }
        let stations: BTreeSet<u8> = packets[start..=end].iter().map(|q| q.bs).collect();
        assert!(stations.len() <= 4, "{stations:?} within {window:?} before {:?}", p.t);
        most = most.max(stations.len());
    }
    assert_eq!(most, 4, "four at once when more are in view");
    let all: BTreeSet<u8> = packets.iter().map(|p| p.bs).collect();
    assert!(all.len() >= 12, "the deck hands over as it moves: {all:?}");
}

/// Angle packets of the next `ms` milliseconds, as the page reads them.
fn stream_for(cf: &mut SimCrazyflie, from: &mut u64, ms: u64) -> Vec<AnglePacket> {
    let mut out = Vec::new();
    for t in *from..*from + ms {
        let now = Duration::from_millis(t);
        while let Some(bytes) = cf.usb_pop(now) {
            let p = CrtpPacket::try_from(&bytes[..]).unwrap();
            if let Ok(a) = AngleStreamPacket::decode(p.data()) {
                out.push(AnglePacket::from_sensor_angles(now.as_secs_f64(), a.base_station, a.sensor_angles(), None));
            }
        }
    }
    *from += ms;
    out
}

/// The space window the page takes (lhgeo-capture's rule): among the 10 ms windows that
/// start at a packet, the one with the most stations, the newest among equals.
fn space_window(packets: &[AnglePacket]) -> BTreeMap<u8, lhgeo_geometry::BsVectors> {
    let mut best = BTreeMap::new();
    for (i, first) in packets.iter().enumerate() {
        let mut w = BTreeMap::new();
        for p in packets[i..].iter().take_while(|p| p.time_s <= first.time_s + 0.010) {
            w.insert(p.bs, p.angles);
        }
        if w.len() >= best.len() {
            best = w;
        }
    }
    best
}

/// The classroom e2e capture (tests/e2e/capture.test.mjs), natively: origin, x-axis, two floor samples (each the robust
/// average of 1.5 s of packets, as a static capture), 20 space samples on a ring, in the
/// realistic room; every station's solved position against the room's truth, m.
fn classroom_capture_errors(stations: u8, room: RoomEffects) -> BTreeMap<u8, f64> {
    use lhgeo_formats::grouping::{average_static, GroupingOptions};
    use lhgeo_geometry::{estimate, EstimateOptions, Sample, SampleRole, Session};
    let scene = Scene::ring(stations);
    let mut cf = SimCrazyflie::new(opts(scene, room));
    assert!(cf.set_param_by_name("locSrv", "enLhAngleStream", Value::U8(1)));
    let mut t = 0;
    let mut samples = Vec::new();
    for (role, [x, y]) in [
        (SampleRole::Origin, [0.0, 0.0]),
        (SampleRole::XAxis, [1.0, 0.0]),
        (SampleRole::XyPlane, [0.5, 0.8]),
        (SampleRole::XyPlane, [-0.6, 0.5]),
    ] {
        cf.set_deck_path(level_at(x, y, 0.0));
        stream_for(&mut cf, &mut t, 300);
        let packets = stream_for(&mut cf, &mut t, 1500);
        samples.push(average_static(&packets, role, &GroupingOptions::default()).sample);
    }
    for i in 0..20 {
        let a = i as f64 / 20.0 * std::f64::consts::TAU;
        cf.set_deck_path(level_at(0.8 * a.cos(), 0.8 * a.sin(), 0.4 + 0.08 * (i % 8) as f64));
        let packets = stream_for(&mut cf, &mut t, 300);
        samples.push(Sample::new(SampleRole::Space, space_window(&packets), None));
    }
    let session = Session { deck: cf.opts.scene.room.deck, samples };
    let solution =
        estimate(&session, &EstimateOptions::default(), &mut |_| std::ops::ControlFlow::Continue(())).unwrap();
    let truth = &cf.opts.scene.room.world_from_bs;
    solution
        .world_from_bs
        .iter()
        .map(|(b, p)| (*b, (p.translation.vector - truth[b].translation.vector).norm()))
        .collect()
}

#[test]
fn a_session_captured_in_the_classroom_room_solves_within_5_mm_of_its_truth() {
    // (16 stations need more, wider spread samples: 4 at once leaves each station ≈ 5 of
    // these 20, and the far ones land centimetres off.)
    for stations in [2, 4, 8] {
        let errors = classroom_capture_errors(stations, RoomEffects::classroom());
        println!(
            "{stations} stations: errors {:?} mm",
            errors.values().map(|e| (e * 1e4).round() / 10.0).collect::<Vec<_>>()
        );
        assert_eq!(errors.len(), stations as usize, "every station solved");
        assert!(errors.values().all(|e| *e < 0.005), "{errors:?}");
    }
}
