mod common;

use std::collections::BTreeSet;

use common::{max_diff, pose, Stream};
use lhgeo_capture::{AnglePacket, Refusal, SpaceBuffer, SpaceOptions};
use lhgeo_formats::MatchedGroup;
use lhgeo_geometry::{BsId, BsVectors, Lh1Angles, SampleRole};

fn pkt(t: f64, bs: BsId, x: f64) -> AnglePacket {
    AnglePacket { time_s: t, bs, angles: BsVectors([Lh1Angles { horizontal: x, vertical: -x }; 4]), matched: None }
}

fn buffer(packets: &[AnglePacket]) -> SpaceBuffer {
    let mut b = SpaceBuffer::new(SpaceOptions::default());
    for p in packets {
        b.push(p);
    }
    b
}

fn stations(c: &lhgeo_capture::Captured) -> Vec<BsId> {
    c.sample.angles.keys().copied().collect()
}

#[test]
fn picks_the_closed_window_with_most_stations_newest_first() {
    let packets = [
        pkt(1.000, 0, 0.1),
        pkt(1.004, 1, 0.1),
        pkt(1.100, 0, 0.2),
        pkt(1.103, 1, 0.2),
        pkt(1.108, 2, 0.2),
        pkt(1.200, 0, 0.3),
        pkt(1.205, 1, 0.3),
    ];
    let b = buffer(&packets);
    let c = b.take(1.25, SampleRole::Space).unwrap();
    assert_eq!(stations(&c), vec![0, 1, 2]);
    assert_eq!(c.sample.time_s, Some(1.100));
    assert_eq!(c.packets.len(), 3);
    // At 1.105 the three-station window has not closed yet.
    let c = b.take(1.105, SampleRole::Space).unwrap();
    assert_eq!((stations(&c), c.sample.time_s), (vec![0, 1], Some(1.000)));
    // Without station 2, all windows have two: the newest wins.
    let two: Vec<AnglePacket> = packets.iter().filter(|p| p.bs != 2).copied().collect();
    let c = buffer(&two).take(1.3, SampleRole::Verification).unwrap();
    assert_eq!((c.sample.role, c.sample.time_s), (SampleRole::Verification, Some(1.200)));
    // Packets older than the lookback are not used.
    assert!(matches!(buffer(&two).take(1.6, SampleRole::Space), Err(Refusal::NothingReceived { .. })));
}

#[test]
fn windows_are_ten_milliseconds_and_hold_the_most_stations_there_are() {
    let mut s = Stream::new(21);
    let at = pose(0.5, -0.4, 1.2, 0.3);
    let truth = s.truth(&at);
    let packets = s.still(&at, 0.0, 1.0);
    let b = buffer(&packets);
    for k in 0..20 {
        let now = 0.4 + 0.03 * k as f64;
        let c = b.take(now, SampleRole::Space).unwrap();
        let t0 = c.sample.time_s.unwrap();
        assert!(c.packets.iter().all(|p| p.time_s >= t0 && p.time_s <= t0 + 0.010 && p.time_s <= now));
        assert!(t0 >= now - 0.3);
        assert!(max_diff(&c.sample.angles, &truth) < 5e-4);
        // No closed window in the lookback has more stations (brute force).
        let most = packets
            .iter()
            .filter(|p| p.time_s >= now - 0.3 && p.time_s + 0.010 <= now)
            .map(|p0| {
                packets
                    .iter()
                    .filter(|p| p.time_s >= p0.time_s && p.time_s <= p0.time_s + 0.010)
                    .map(|p| p.bs)
                    .collect::<BTreeSet<_>>()
                    .len()
            })
            .max()
            .unwrap();
        assert_eq!(c.sample.angles.len(), most, "at {now}");
        assert!(most >= 2);
    }
}

#[test]
fn a_moving_deck_gives_the_pose_of_its_window() {
    let mut s = Stream::new(22);
    s.sigma = 0.0;
    let path = |t: f64| pose(-1.0 + 0.8 * t, 0.2, 1.0, 0.0);
    let packets = s.moving(0.0, 2.0, path);
    let c = buffer(&packets).take(1.5, SampleRole::Space).unwrap();
    let t0 = c.sample.time_s.unwrap();
    // Within the 10 ms window the deck moves 8 mm: the angles match the pose at the window's start to that.
    let d = max_diff(&c.sample.angles, &s.truth(&path(t0)));
    assert!(d < 5e-3, "{d}");
    // And far from where it was 0.5 s earlier.
    assert!(max_diff(&c.sample.angles, &s.truth(&path(t0 - 0.5))) > 2e-2);
}

#[test]
fn matched_groups_are_preferred() {
    let m = |t, bs, id, count, x| AnglePacket { matched: Some(MatchedGroup { id, count }), ..pkt(t, bs, x) };
    let packets = [
        pkt(2.000, 0, 0.9),
        pkt(2.002, 1, 0.9),
        pkt(2.004, 2, 0.9),
        m(2.010, 0, 4, 2, 0.1),
        m(2.011, 3, 4, 2, 0.1),
        m(2.040, 0, 5, 3, 0.2),
        m(2.041, 1, 5, 3, 0.2),
        m(2.042, 3, 5, 3, 0.2),
    ];
    let c = buffer(&packets).take(2.1, SampleRole::Space).unwrap();
    assert_eq!(stations(&c), vec![0, 1, 3]);
    assert_eq!(c.sample.angles[&0].0[0].horizontal, 0.2);
    assert!(c.packets.iter().all(|p| p.matched.map(|g| g.id) == Some(5)));
    // Told not to, it groups every packet by time.
    let mut b = SpaceBuffer::new(SpaceOptions { prefer_matched: false, ..SpaceOptions::default() });
    for p in &packets {
        b.push(p);
    }
    let c = b.take(2.1, SampleRole::Space).unwrap();
    assert_eq!(stations(&c), vec![0, 1, 2, 3]);
}

#[test]
fn refusals_nothing_one_station_link_lost() {
    let mut b = SpaceBuffer::new(SpaceOptions::default());
    assert_eq!(
        b.take(1.0, SampleRole::Space),
        Err(Refusal::NothingReceived { role: SampleRole::Space, waited_s: 0.3 })
    );
    for k in 0..20 {
        b.push(&pkt(0.5 + 0.02 * k as f64, 3, 0.1));
    }
    let e = b.take(0.9, SampleRole::Space).unwrap_err();
    assert_eq!(e, Refusal::TooFewStations { role: SampleRole::Space, seen: vec![3], need: 2 });
    assert!(e.to_string().contains("only base station 4;"), "{e}");
    assert_eq!(b.stations_now(0.9), BTreeSet::from([3]));
    b.link_lost();
    assert_eq!(b.take(0.9, SampleRole::Space), Err(Refusal::LinkLost { role: SampleRole::Space }));
    assert!(b.stations_now(0.9).is_empty());
    b.push(&pkt(1.0, 0, 0.1));
    b.push(&pkt(1.001, 1, 0.1));
    assert!(b.take(1.05, SampleRole::Space).is_ok());
}

#[test]
fn the_buffer_stays_bounded_and_survives_a_clock_restart() {
    let mut s = Stream::new(23);
    let packets = s.still(&pose(0.0, 0.0, 1.0, 0.0), 0.0, 10.0);
    let mut b = SpaceBuffer::new(SpaceOptions::default());
    for p in &packets {
        b.push(p);
    }
    let n = b.packets().count();
    assert!((4 * 98..=4 * 102).contains(&n), "{n}");
    let newest = packets.last().unwrap().time_s;
    assert!(b.packets().all(|p| p.time_s >= newest - 2.0));
    // A new connection restarts the clock near zero.
    for p in s.still(&pose(0.0, 0.0, 1.0, 0.0), 0.0, 0.5).iter() {
        b.push(p);
    }
    assert!(b.packets().all(|p| p.time_s < 0.5));
    assert!(b.take(0.5, SampleRole::Space).is_ok());
}

#[test]
fn buffer_state_round_trips_through_serde() {
    let b = buffer(&[pkt(1.0, 0, 0.1), pkt(1.001, 1, 0.2)]);
    let back: SpaceBuffer = serde_json::from_str(&serde_json::to_string(&b).unwrap()).unwrap();
    assert_eq!(back, b);
}
