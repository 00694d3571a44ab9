mod common;

use common::{max_diff, pose, Stream};
use lhgeo_capture::{AnglePacket, Captured, ContinuousCapture, ContinuousOptions, Refusal};
use lhgeo_geometry::{Pose, SampleRole};

/// A walk: still at each of `stops` for `still` s, carried between them in `move_s` s.
struct Walk {
    stops: Vec<[f64; 3]>,
    still: f64,
    move_s: f64,
}

impl Walk {
    fn leg(&self) -> f64 {
        self.still + self.move_s
    }
    fn end(&self) -> f64 {
        self.leg() * self.stops.len() as f64
    }
    fn pose_at(&self, t: f64) -> Pose {
        let i = ((t / self.leg()) as usize).min(self.stops.len() - 1);
        let x = t - i as f64 * self.leg();
        let a = self.stops[i];
        if x < self.still || i + 1 == self.stops.len() {
            return pose(a[0], a[1], a[2], 0.0);
        }
        let b = self.stops[i + 1];
        let u = (x - self.still) / self.move_s;
        // A small bounce while carried, as a hand does.
        let lift = 0.1 * (std::f64::consts::PI * u).sin();
        pose(a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1]), a[2] + u * (b[2] - a[2]) + lift, 0.5 * u)
    }
    /// Which stop a time belongs to, if the deck is still then.
    fn stop_at(&self, t: f64) -> Option<usize> {
        let i = (t / self.leg()) as usize;
        (i < self.stops.len() && t - i as f64 * self.leg() < self.still).then_some(i)
    }
}

/// Feed the packets, polling every 100 ms.
fn run(cap: &mut ContinuousCapture, packets: &[AnglePacket], end: f64) -> Vec<(f64, Result<Captured, Refusal>)> {
    let mut out = Vec::new();
    let mut i = 0;
    let mut now = 0.0;
    while now <= end {
        while i < packets.len() && packets[i].time_s <= now {
            cap.push(&packets[i]);
            i += 1;
        }
        if let Some(r) = cap.poll(now) {
            out.push((now, r));
        }
        now += 0.1;
    }
    out
}

fn stops() -> Vec<[f64; 3]> {
    vec![[0.0, 0.0, 1.0], [0.8, 0.3, 1.2], [0.6, -0.9, 0.6], [-0.7, -0.5, 1.5], [-0.4, 0.9, 0.9]]
}

#[test]
fn one_sample_per_pause_from_the_angles_alone() {
    let walk = Walk { stops: stops(), still: 1.5, move_s: 1.2 };
    let mut s = Stream::new(31);
    let packets = s.moving(0.0, walk.end(), |t| walk.pose_at(t));
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    let got = run(&mut cap, &packets, walk.end());
    assert_eq!(got.len(), walk.stops.len(), "{:?}", got.iter().map(|(t, r)| (t, r.is_ok())).collect::<Vec<_>>());
    for (k, (now, r)) in got.iter().enumerate() {
        let c = r.as_ref().unwrap();
        assert_eq!(c.sample.role, SampleRole::Space);
        let t0 = c.sample.time_s.unwrap();
        assert_eq!(walk.stop_at(t0), Some(k), "sample at {t0} (polled {now})");
        assert!(c.packets.iter().all(|p| walk.stop_at(p.time_s) == Some(k)));
        let truth = s.truth(&walk.pose_at(t0));
        assert!(max_diff(&c.sample.angles, &truth) < 5e-4);
        assert!(c.sample.angles.len() >= 2);
        // Recognised within about the still time (0.5 s) plus a poll.
        let arrive = k as f64 * walk.leg();
        assert!(*now - arrive < 0.5 + 0.25, "stop {k} kept at {now}, reached at {arrive}");
    }
    assert_eq!(cap.results(), walk.stops.len());
}

#[test]
fn a_long_pause_gives_one_sample_and_moving_gives_none() {
    let mut s = Stream::new(32);
    let at = pose(0.2, 0.1, 1.0, 0.0);
    let packets = s.still(&at, 0.0, 8.0);
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    assert_eq!(run(&mut cap, &packets, 8.0).len(), 1);
    let mut s = Stream::new(33);
    let packets = s.moving(0.0, 6.0, |t| pose(-1.0 + 0.4 * t, 0.3 * (t * 2.0).sin(), 1.0, 0.0));
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    assert!(run(&mut cap, &packets, 6.0).is_empty(), "a deck carried at 0.4 m/s is never still");
}

#[test]
fn motion_nobody_saw_still_counts_as_a_new_place() {
    // Still at A, then the deck is covered (no packets) while carried to B, then still at B.
    let mut s = Stream::new(34);
    let a = s.still(&pose(0.0, 0.0, 1.0, 0.0), 0.0, 2.0);
    let b = s.still(&pose(0.7, 0.4, 1.3, 0.0), 3.0, 5.0);
    let packets: Vec<AnglePacket> = a.into_iter().chain(b).collect();
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    let got = run(&mut cap, &packets, 5.0);
    assert_eq!(got.len(), 2);
    assert!(got[1].1.as_ref().unwrap().sample.time_s.unwrap() >= 3.0);
    // Covered and uncovered at the same place: no second sample.
    let mut s = Stream::new(35);
    let a = s.still(&pose(0.0, 0.0, 1.0, 0.0), 0.0, 2.0);
    let b = s.still(&pose(0.0, 0.0, 1.0, 0.0), 3.0, 5.0);
    let packets: Vec<AnglePacket> = a.into_iter().chain(b).collect();
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    assert_eq!(run(&mut cap, &packets, 5.0).len(), 1);
}

#[test]
fn the_gyro_vetoes_stillness_the_angles_cannot_see() {
    // The angles say still (a resting deck's stream), the gyro says 40 °/s:
    // the gyro wins, no sample.
    let mut s = Stream::new(36);
    let packets = s.still(&pose(0.0, 0.0, 1.0, 0.0), 0.0, 3.0);
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    let mut i = 0;
    let mut n = 0;
    for k in 0..30 {
        let now = 0.1 * k as f64;
        let mut t = now - 0.1;
        while t < now {
            cap.push_gyro(t, 40.0);
            t += 0.025;
        }
        while i < packets.len() && packets[i].time_s <= now {
            cap.push(&packets[i]);
            i += 1;
        }
        n += usize::from(cap.poll(now).is_some());
    }
    assert_eq!(n, 0);
    // Gyro quiet: the same stream gives its sample.
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    for k in 0..120 {
        cap.push_gyro(0.025 * k as f64, 2.0);
    }
    assert_eq!(run(&mut cap, &packets, 3.0).len(), 1);
}

#[test]
fn a_pause_seen_by_one_station_is_refused_once() {
    let mut s = Stream::new(37);
    let packets: Vec<AnglePacket> =
        s.still(&pose(0.0, 0.0, 1.0, 0.0), 0.0, 4.0).into_iter().filter(|p| p.bs == 2).collect();
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    let got = run(&mut cap, &packets, 4.0);
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].1, Err(Refusal::TooFewStations { role: SampleRole::Space, seen: vec![2], need: 2 }));
}

#[test]
fn link_lost_is_reported_once_and_capture_resumes() {
    let mut s = Stream::new(38);
    let mut cap = ContinuousCapture::new(ContinuousOptions::default());
    let first = s.still(&pose(0.0, 0.0, 1.0, 0.0), 0.0, 1.5);
    assert_eq!(run(&mut cap, &first, 1.5).len(), 1);
    cap.link_lost();
    assert_eq!(cap.poll(1.6), Some(Err(Refusal::LinkLost { role: SampleRole::Space })));
    assert_eq!(cap.poll(1.7), None);
    let later = s.still(&pose(0.5, 0.5, 1.0, 0.0), 2.0, 3.5);
    let got: Vec<_> = run(&mut cap, &later, 3.5);
    assert_eq!(got.len(), 1);
    assert!(got[0].1.is_ok());
}
