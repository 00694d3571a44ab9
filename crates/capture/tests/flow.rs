//! The whole capture flow on a simulated room: static origin / x-axis /
//! xy-plane captures, space samples by button, by gesture and in continuous
//! mode, all into one document, solved with the geometry crate and compared
//! with the room's truth.

mod common;

use std::ops::ControlFlow;

use common::{pose, Stream};
use lhgeo_capture::{
    AnglePacket, CalibrationDoc, CaptureSource, ContinuousCapture, ContinuousOptions, Edit, Exclusions,
    GestureDetector, NewSample, SpaceBuffer, SpaceOptions, StaticCapture, StaticOptions,
};
use lhgeo_formats::{GroupingOptions, StreamLog};
use lhgeo_geometry::estimate::{estimate, EstimateOptions};
use lhgeo_geometry::{DeckGeometry, Pose, SampleRole, SystemType};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn static_sample(s: &mut Stream, role: SampleRole, at: &Pose, t0: f64) -> NewSample {
    let mut cap = StaticCapture::new(role, StaticOptions::default(), t0);
    for p in s.still(at, t0, t0 + 2.0) {
        cap.push(&p);
    }
    NewSample::from_captured(cap.poll(t0 + 2.0).unwrap().unwrap(), CaptureSource::Button)
}

#[test]
fn captured_session_solves_to_the_rooms_truth() {
    let mut s = Stream::new(41);
    s.sigma = 5e-5;
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let mut doc = CalibrationDoc::new(SystemType::Lh2, DeckGeometry::default());
    let mut t = 0.0;
    for (role, at) in [
        (SampleRole::Origin, pose(0.0, 0.0, 0.0, 0.0)),
        (SampleRole::XAxis, pose(1.0, 0.0, 0.0, 0.0)),
        (SampleRole::XyPlane, pose(0.4, 0.9, 0.0, 0.7)),
        (SampleRole::XyPlane, pose(-0.8, 0.5, 0.0, -0.4)),
    ] {
        doc.apply(Edit::AddSample(static_sample(&mut s, role, &at, t))).unwrap();
        t += 3.0;
    }
    let random_pose = |rng: &mut ChaCha8Rng| {
        pose(
            rng.random_range(-1.5..1.5),
            rng.random_range(-1.5..1.5),
            rng.random_range(0.3..1.8),
            rng.random_range(-3.0..3.0),
        )
    };
    // Button: the deck held still, the user presses after 0.4 s.
    let mut buffer = SpaceBuffer::new(SpaceOptions::default());
    for _ in 0..12 {
        let at = random_pose(&mut rng);
        for p in s.still(&at, t, t + 0.4) {
            buffer.push(&p);
        }
        let c = buffer.take(t + 0.4, SampleRole::Space).unwrap();
        doc.apply(Edit::AddSample(NewSample::from_captured(c, CaptureSource::Button))).unwrap();
        t += 1.0;
    }
    // Gesture: a flick of the gyro, then still; the sample is taken at the trigger.
    let mut gesture = GestureDetector::default();
    for _ in 0..4 {
        let at = random_pose(&mut rng);
        let packets = s.still(&at, t, t + 1.5);
        let mut i = 0;
        let mut k = 0;
        let mut taken = false;
        while k < 60 && !taken {
            let tk = t + 0.025 * k as f64;
            while i < packets.len() && packets[i].time_s <= tk {
                buffer.push(&packets[i]);
                i += 1;
            }
            let x = tk - t - 0.2;
            let rate = if (0.0..0.15).contains(&x) { 500.0 * (std::f64::consts::TAU * x / 0.15).sin() } else { 3.0 };
            if let Some(tr) = gesture.push(tk, rate) {
                let c = buffer.take(tr.t_s, SampleRole::Space).unwrap();
                doc.apply(Edit::AddSample(NewSample::from_captured(c, CaptureSource::Gesture))).unwrap();
                taken = true;
            }
            k += 1;
        }
        assert!(taken, "the gesture fired");
        t += 2.0;
    }
    // Continuous: a walk over 6 stops.
    let stops: Vec<Pose> = (0..6).map(|_| random_pose(&mut rng)).collect();
    let start = t;
    let leg = 2.0;
    let walk = |tt: f64| {
        let x = tt - start;
        let i = ((x / leg) as usize).min(stops.len() - 1);
        let u = x - i as f64 * leg;
        if u < 1.2 || i + 1 == stops.len() {
            stops[i]
        } else {
            stops[i].lerp_slerp(&stops[i + 1], (u - 1.2) / 0.8)
        }
    };
    let packets: Vec<AnglePacket> = s.moving(start, start + leg * stops.len() as f64, walk);
    let mut cont = ContinuousCapture::new(ContinuousOptions::default());
    let mut i = 0;
    let mut kept = 0;
    let mut now = start;
    while now <= start + leg * stops.len() as f64 {
        while i < packets.len() && packets[i].time_s <= now {
            cont.push(&packets[i]);
            i += 1;
        }
        if let Some(r) = cont.poll(now) {
            doc.apply(Edit::AddSample(NewSample::from_captured(r.unwrap(), CaptureSource::Continuous))).unwrap();
            kept += 1;
        }
        now += 0.1;
    }
    assert_eq!(kept, stops.len());

    let count = |src| doc.samples().iter().filter(|d| d.source == src).count();
    assert_eq!((count(CaptureSource::Button), count(CaptureSource::Gesture)), (16, 4));
    let input = doc.to_geometry_input();
    let opts = EstimateOptions { reference_distance_m: input.reference_distance_m, ..Default::default() };
    let sol = estimate(&input.session, &opts, &mut |_| ControlFlow::Continue(())).unwrap();
    assert_eq!(sol.world_from_bs.len(), s.scene.world_from_bs.len());
    for (bs, truth) in &s.scene.world_from_bs {
        let err = (sol.world_from_bs[bs].translation.vector - truth.translation.vector).norm();
        assert!(err < 0.005, "base station {bs}: {:.1} mm from the truth", err * 1e3);
    }

    // Delete a sample and undo: the solver input is the same again.
    let before = doc.to_geometry_input();
    let victim = doc.samples()[7].id;
    doc.apply(Edit::DeleteSample(victim)).unwrap();
    assert_eq!(doc.to_geometry_input().session.samples.len(), before.session.samples.len() - 1);
    assert_eq!(doc.to_geometry_input().index_of(victim), None);
    doc.undo();
    assert_eq!(doc.to_geometry_input(), before);

    // The whole capture as a stream log reads back as the same samples.
    let log = StreamLog::parse(&doc.to_stream_log(Exclusions::Keep).to_jsonl()).unwrap();
    let (back, reports) = CalibrationDoc::from_stream_log(&log, &GroupingOptions::default());
    assert!(reports.iter().all(|r| r.samples == 1), "{reports:?}");
    let roles_angles = |d: &CalibrationDoc| d.samples().iter().map(|s| (s.role, s.angles.clone())).collect::<Vec<_>>();
    assert_eq!(roles_angles(&back), roles_angles(&doc));
}
