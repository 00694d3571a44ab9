mod common;

use common::{max_diff, pose, Stream};
use lhgeo_capture::{AnglePacket, CaptureWarning, Refusal, StaticCapture, StaticOptions};
use lhgeo_geometry::SampleRole;

/// Feed packets in time order, polling every 50 ms like the page's timer;
/// returns the result and the poll time it came at.
fn run(
    cap: &mut StaticCapture,
    packets: &[AnglePacket],
    until_s: f64,
) -> Option<(Result<lhgeo_capture::Captured, Refusal>, f64)> {
    let mut i = 0;
    let mut now = cap.start_s();
    while now <= until_s + 1e-9 {
        while i < packets.len() && packets[i].time_s <= now {
            cap.push(&packets[i]);
            i += 1;
        }
        if let Some(r) = cap.poll(now) {
            return Some((r, now));
        }
        now += 0.05;
    }
    None
}

#[test]
fn origin_averages_fifty_packets_per_station_and_ends_early() {
    let mut s = Stream::new(1);
    let at = pose(0.0, 0.0, 0.0, 0.0);
    let truth = s.truth(&at);
    assert!(truth.len() >= 3, "scene A sees the origin from {} stations", truth.len());
    let packets = s.still(&at, 10.0, 13.0);
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 10.0);
    let (r, t) = run(&mut cap, &packets, 13.0).expect("finishes");
    let c = r.expect("accepted");
    // 50 packets at ≈ 50 Hz: about one second, well before the 2 s timeout.
    assert!(t < 11.3, "ended at {t}");
    assert_eq!(c.sample.angles.len(), truth.len());
    assert!(c.per_bs.values().all(|n| n.received == 50 && n.used == 50), "{:?}", c.per_bs);
    assert_eq!(c.packets.len(), 50 * truth.len());
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    // The mean of 50 packets: σ/√50 ≈ 1.4e-5; the largest of 32 angles stays below 5 of those.
    let err = max_diff(&c.sample.angles, &truth);
    assert!(err < 7e-5, "error {err}");
    assert!(cap.poll(t + 1.0).is_none(), "the result comes once");
    assert!(cap.is_finished());
}

#[test]
fn reflections_are_rejected_where_a_plain_mean_would_be_pulled() {
    let mut s = Stream::new(2);
    let at = pose(0.3, -0.2, 0.0, 0.4);
    let truth = s.truth(&at);
    let mut packets = s.still(&at, 0.0, 1.5);
    // Six reflected packets of station 1: sensor 0 off by 30 mrad.
    let mut hit = 0;
    for p in packets.iter_mut().filter(|p| p.bs == 1).skip(5).step_by(7) {
        if hit < 6 {
            p.angles.0[0].horizontal += 0.03;
            hit += 1;
        }
    }
    assert_eq!(hit, 6);
    let mut cap = StaticCapture::new(SampleRole::XyPlane, StaticOptions::default(), 0.0);
    let (r, _) = run(&mut cap, &packets, 3.0).unwrap();
    let c = r.unwrap();
    assert_eq!(c.per_bs[&1].rejected, 6);
    assert!(c.warnings.contains(&CaptureWarning::OutliersRejected { bs: 1, rejected: 6, of: 50 }), "{:?}", c.warnings);
    let err = max_diff(&c.sample.angles, &truth);
    assert!(err < 7e-5, "robust error {err}");
    // What the plain mean of the same packets would have given.
    let used: Vec<_> = c.packets.iter().filter(|p| p.bs == 1).collect();
    let mean = used.iter().map(|p| p.angles.0[0].horizontal).sum::<f64>() / used.len() as f64;
    assert!((mean - truth[&1].0[0].horizontal).abs() > 2e-3, "the outliers matter");
}

#[test]
fn timeout_uses_what_arrived_and_names_the_weak_station() {
    let mut s = Stream::new(3);
    let at = pose(0.0, 0.5, 0.0, 0.0);
    let truth = s.truth(&at);
    // Station 2 loses four packets in five (partly blocked).
    let packets: Vec<AnglePacket> = s
        .still(&at, 0.0, 3.0)
        .into_iter()
        .enumerate()
        .filter(|(i, p)| p.bs != 2 || i % 5 == 0)
        .map(|(_, p)| p)
        .collect();
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 0.0);
    let (r, t) = run(&mut cap, &packets, 3.0).unwrap();
    assert!((t - 2.0).abs() < 0.051, "ends at the timeout, not at {t}");
    let c = r.unwrap();
    let got = c.per_bs[&2].received;
    assert!(got > 3 && got < 50, "{got}");
    assert!(c.warnings.contains(&CaptureWarning::FewPackets { bs: 2, got, wanted: 50 }), "{:?}", c.warnings);
    assert!(c.warnings.iter().all(|w| !matches!(w, CaptureWarning::FewPackets { bs, .. } if *bs != 2)));
    assert_eq!(c.sample.angles.len(), truth.len());
    let text = c.warnings.iter().find(|w| matches!(w, CaptureWarning::FewPackets { .. })).unwrap().to_string();
    assert!(text.contains("base station 3"), "users read channel + 1: {text}");
}

#[test]
fn a_station_with_a_glimpse_is_left_out_and_said_so() {
    let mut s = Stream::new(4);
    let at = pose(0.0, 0.0, 0.0, 0.0);
    let packets: Vec<AnglePacket> = s
        .still(&at, 0.0, 3.0)
        .into_iter()
        .scan(0, |n3, p| {
            if p.bs == 3 {
                *n3 += 1;
                Some((*n3 <= 2).then_some(p))
            } else {
                Some(Some(p))
            }
        })
        .flatten()
        .collect();
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 0.0);
    let (r, _) = run(&mut cap, &packets, 3.0).unwrap();
    let c = r.unwrap();
    assert!(!c.sample.angles.contains_key(&3));
    assert!(c.warnings.contains(&CaptureWarning::StationLeftOut { bs: 3, got: 2, needed: 3 }), "{:?}", c.warnings);
}

#[test]
fn packets_from_before_the_start_are_not_used() {
    let mut s = Stream::new(5);
    let before = s.still(&pose(1.5, 1.5, 0.0, 0.0), 0.0, 1.0);
    let at = pose(0.0, 0.0, 0.0, 0.0);
    let after = s.still(&at, 1.0, 3.0);
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 1.0);
    let all: Vec<AnglePacket> = before.into_iter().chain(after).collect();
    for p in &all {
        cap.push(p);
    }
    let c = cap.poll(3.0).unwrap().unwrap();
    assert!(c.packets.iter().all(|p| p.time_s >= 1.0));
    assert!(max_diff(&c.sample.angles, &s.truth(&at)) < 7e-5);
}

#[test]
fn refused_with_one_station() {
    let mut s = Stream::new(6);
    let packets: Vec<AnglePacket> =
        s.still(&pose(0.0, 0.0, 0.0, 0.0), 0.0, 3.0).into_iter().filter(|p| p.bs == 1).collect();
    let mut cap = StaticCapture::new(SampleRole::XAxis, StaticOptions::default(), 0.0);
    let (r, t) = run(&mut cap, &packets, 3.0).unwrap();
    assert!(t >= 2.0 - 1e-9, "one station waits for a second until the timeout ({t})");
    let e = r.unwrap_err();
    assert_eq!(e, Refusal::TooFewStations { role: SampleRole::XAxis, seen: vec![1], need: 2 });
    let text = e.to_string();
    assert!(text.contains("x-axis") && text.contains("only base station 2;") && text.contains("at least 2"), "{text}");
}

#[test]
fn refused_when_nothing_arrives() {
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 5.0);
    assert!(cap.poll(6.9).is_none());
    let e = cap.poll(7.0).unwrap().unwrap_err();
    assert_eq!(e, Refusal::NothingReceived { role: SampleRole::Origin, waited_s: 2.0 });
    assert!(e.to_string().contains("No angles arrived in 2.0 s"), "{e}");
}

#[test]
fn refused_when_the_link_drops() {
    let mut s = Stream::new(7);
    let packets = s.still(&pose(0.0, 0.0, 0.0, 0.0), 0.0, 0.5);
    let mut cap = StaticCapture::new(SampleRole::XyPlane, StaticOptions::default(), 0.0);
    for p in &packets {
        cap.push(p);
    }
    assert!(cap.poll(0.5).is_none());
    cap.link_lost();
    let e = cap.poll(0.6).unwrap().unwrap_err();
    assert_eq!(e, Refusal::LinkLost { role: SampleRole::XyPlane });
    assert!(e.to_string().contains("captured before are kept"));
    assert!(cap.poll(5.0).is_none());
}

#[test]
fn refused_when_the_drone_moves() {
    let mut s = Stream::new(8);
    // Sliding 0.1 m/s along X during the capture.
    let packets = s.moving(0.0, 3.0, |t| pose(0.1 * t, 0.0, 0.0, 0.0));
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 0.0);
    let (r, _) = run(&mut cap, &packets, 3.0).unwrap();
    match r {
        Err(Refusal::Moved { role: SampleRole::Origin, spread_rad, limit_rad, .. }) => assert!(spread_rad > limit_rad),
        other => panic!("expected a Moved refusal, got {other:?}"),
    }
    // The same stream with the deck at rest is accepted.
    let still = s.still(&pose(0.0, 0.0, 0.0, 0.0), 0.0, 3.0);
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 0.0);
    assert!(run(&mut cap, &still, 3.0).unwrap().0.is_ok());
}

#[test]
fn progress_rises_to_one() {
    let mut s = Stream::new(9);
    let packets = s.still(&pose(0.0, 0.0, 0.0, 0.0), 0.0, 0.5);
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 0.0);
    assert_eq!(cap.progress(0.0), 0.0);
    for p in &packets {
        cap.push(p);
    }
    let p = cap.progress(0.5);
    assert!(p > 0.3 && p < 0.7, "{p}");
    assert_eq!(cap.progress(2.5), 1.0);
}

#[test]
fn capture_state_round_trips_through_serde() {
    let mut s = Stream::new(10);
    let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), 0.0);
    for p in &s.still(&pose(0.0, 0.0, 0.0, 0.0), 0.0, 0.4) {
        cap.push(p);
    }
    let json = serde_json::to_string(&cap).unwrap();
    let back: StaticCapture = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cap);
}
