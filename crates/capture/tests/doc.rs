mod common;

use std::collections::BTreeMap;

use common::{pose, Stream};
use lhgeo_capture::{
    CalibrationDoc, CaptureSource, DocSample, Edit, EditError, Exclusions, NewSample, Refusal, SampleId, StaticCapture,
    StaticOptions,
};
use lhgeo_formats::{parse_session_yaml, GroupingOptions, StreamLog};
use lhgeo_geometry::{BsId, BsVectors, DeckGeometry, SampleRole, SystemType};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A static capture of `role` at (x, y) from the synthetic stream, starting at `t0`.
fn captured(s: &mut Stream, role: SampleRole, x: f64, y: f64, t0: f64) -> NewSample {
    let packets = s.still(&pose(x, y, 0.0, 0.0), t0, t0 + 2.0);
    let mut cap = StaticCapture::new(role, StaticOptions::default(), t0);
    for p in &packets {
        cap.push(p);
    }
    NewSample::from_captured(cap.poll(t0 + 2.0).unwrap().unwrap(), CaptureSource::Button)
}

fn bare(role: SampleRole, stations: &[BsId], x: f64) -> NewSample {
    let v = BsVectors([lhgeo_geometry::Lh1Angles { horizontal: x, vertical: -x }; 4]);
    let angles: BTreeMap<BsId, BsVectors> = stations.iter().map(|&b| (b, v)).collect();
    NewSample { role, angles, time_s: None, packets: Vec::new(), source: CaptureSource::Button, warnings: Vec::new() }
}

fn reference_doc(s: &mut Stream) -> CalibrationDoc {
    let mut doc = CalibrationDoc::new(SystemType::Lh2, DeckGeometry::default());
    doc.apply(Edit::AddSample(captured(s, SampleRole::Origin, 0.0, 0.0, 0.0))).unwrap();
    doc.apply(Edit::AddSample(captured(s, SampleRole::XAxis, 1.0, 0.0, 3.0))).unwrap();
    doc.apply(Edit::AddSample(captured(s, SampleRole::XyPlane, 0.4, 0.8, 6.0))).unwrap();
    doc.apply(Edit::AddSample(captured(s, SampleRole::XyPlane, -0.7, 0.5, 9.0))).unwrap();
    doc
}

/// What an undo must restore (everything but history and revision).
fn snapshot(doc: &CalibrationDoc) -> (Vec<DocSample>, Vec<BsId>, f64) {
    (doc.samples().to_vec(), doc.excluded_stations().iter().copied().collect(), doc.x_axis_distance_m())
}

#[test]
fn samples_get_stable_ids_and_origin_is_replaced_not_duplicated() {
    let mut doc = CalibrationDoc::default();
    let a = doc.apply(Edit::AddSample(bare(SampleRole::Origin, &[0, 1], 0.1))).unwrap();
    let b = doc.apply(Edit::AddSample(bare(SampleRole::Space, &[0, 1], 0.2))).unwrap();
    assert_ne!(a.added, b.added);
    let c = doc.apply(Edit::AddSample(bare(SampleRole::Origin, &[1, 2], 0.3))).unwrap();
    assert_eq!(c.replaced, a.added);
    let origins: Vec<_> = doc.samples().iter().filter(|s| s.role == SampleRole::Origin).collect();
    assert_eq!(origins.len(), 1);
    assert_eq!(Some(origins[0].id), c.added);
    assert!(doc.undo());
    assert_eq!(doc.samples()[0].id, a.added.unwrap(), "the old origin is back in its place");
    assert_eq!(doc.samples().len(), 2);
    assert!(doc.redo());
    assert_eq!(doc.sample_of_role(SampleRole::Origin).unwrap().id, c.added.unwrap());
}

#[test]
fn refusals_leave_the_document_unchanged() {
    let mut doc = CalibrationDoc::default();
    doc.apply(Edit::AddSample(bare(SampleRole::Origin, &[0, 1], 0.1))).unwrap();
    let before = doc.clone();
    let e = doc.apply(Edit::AddSample(bare(SampleRole::Space, &[3], 0.2))).unwrap_err();
    assert_eq!(e, EditError::Refused(Refusal::TooFewStations { role: SampleRole::Space, seen: vec![3], need: 2 }));
    let e = doc.apply(Edit::AddSample(bare(SampleRole::XAxis, &[2, 3], 0.2))).unwrap_err();
    assert_eq!(e, EditError::Refused(Refusal::XAxisNotLinked { x_axis: vec![2, 3], origin: vec![0, 1] }));
    let text = e.to_string();
    assert!(text.contains("3, 4") && text.contains("1, 2"), "{text}");
    assert_eq!(doc, before);
    // Sharing one station is enough.
    doc.apply(Edit::AddSample(bare(SampleRole::XAxis, &[1, 3], 0.2))).unwrap();
}

#[test]
fn role_changes_and_their_refusals() {
    let mut doc = CalibrationDoc::default();
    let o = doc.apply(Edit::AddSample(bare(SampleRole::Origin, &[0, 1], 0.1))).unwrap().added.unwrap();
    let s = doc.apply(Edit::AddSample(bare(SampleRole::Space, &[0, 1], 0.2))).unwrap().added.unwrap();
    assert_eq!(
        doc.apply(Edit::ChangeRole { id: s, role: SampleRole::Origin }),
        Err(EditError::RoleTaken { role: SampleRole::Origin, by: o })
    );
    assert!(doc.apply(Edit::ChangeRole { id: s, role: SampleRole::Verification }).unwrap().changed);
    assert!(!doc.apply(Edit::ChangeRole { id: s, role: SampleRole::Verification }).unwrap().changed);
    assert_eq!(doc.sample(s).unwrap().role, SampleRole::Verification);
    assert_eq!(doc.apply(Edit::DeleteSample(SampleId(99))), Err(EditError::UnknownSample(SampleId(99))));
    assert_eq!(
        doc.apply(Edit::ExcludeObservation { id: s, bs: 7 }),
        Err(EditError::UnknownObservation { id: s, bs: 7 })
    );
    assert_eq!(doc.apply(Edit::SetXAxisDistance(-1.0)), Err(EditError::InvalidDistance(-1.0)));
    assert!(doc.apply(Edit::SetXAxisDistance(f64::NAN)).is_err());
}

#[test]
fn exclusions_reach_the_geometry_session_and_nothing_else_is_lost() {
    let mut s = Stream::new(11);
    let mut doc = reference_doc(&mut s);
    let xy = doc.samples()[2].id;
    let stations: Vec<BsId> = doc.samples()[2].angles.keys().copied().collect();
    doc.apply(Edit::ExcludeStation(stations[0])).unwrap();
    doc.apply(Edit::ExcludeObservation { id: xy, bs: stations[1] }).unwrap();
    doc.apply(Edit::SetXAxisDistance(1.5)).unwrap();
    let g = doc.to_geometry_input();
    assert_eq!(g.session.samples.len(), doc.samples().len());
    assert_eq!(g.reference_distance_m, 1.5);
    for (i, gs) in g.session.samples.iter().enumerate() {
        let d = doc.sample(g.id_of(i).unwrap()).unwrap();
        assert_eq!(g.index_of(d.id), Some(i));
        assert_eq!(gs.role, d.role);
        assert!(!gs.angles.contains_key(&stations[0]));
        for (bs, v) in &d.angles {
            let excluded = *bs == stations[0] || (d.id == xy && *bs == stations[1]);
            assert_eq!(gs.angles.get(bs), if excluded { None } else { Some(v) });
        }
    }
    // The document itself still holds every observation.
    assert_eq!(doc.sample(xy).unwrap().angles.len(), stations.len());
    doc.apply(Edit::RestoreStation(stations[0])).unwrap();
    doc.apply(Edit::RestoreObservation { id: xy, bs: stations[1] }).unwrap();
    let g = doc.to_geometry_input();
    assert_eq!(g.session.samples[2].angles, doc.samples()[2].angles);
}

#[test]
fn random_edit_sequences_undo_and_redo_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut doc = CalibrationDoc::default();
    let mut states = vec![snapshot(&doc)];
    let roles =
        [SampleRole::Origin, SampleRole::XAxis, SampleRole::XyPlane, SampleRole::Space, SampleRole::Verification];
    let mut applied = 0;
    while applied < 300 {
        let ids: Vec<SampleId> = doc.samples().iter().map(|s| s.id).collect();
        let pick = |rng: &mut ChaCha8Rng| ids[rng.random_range(0..ids.len())];
        let bs: BsId = rng.random_range(0..4);
        let edit = match rng.random_range(0..8) {
            0 | 1 => {
                let n = rng.random_range(2..=4);
                let st: Vec<BsId> = (0..n).map(|k| (bs + k) % 4).collect();
                Edit::AddSample(bare(roles[rng.random_range(0..5)], &st, rng.random_range(-0.5..0.5)))
            }
            2 if !ids.is_empty() => Edit::DeleteSample(pick(&mut rng)),
            3 if !ids.is_empty() => Edit::ChangeRole { id: pick(&mut rng), role: roles[rng.random_range(0..5)] },
            4 => Edit::ExcludeStation(bs),
            5 => Edit::RestoreStation(bs),
            6 if !ids.is_empty() => {
                let id = pick(&mut rng);
                if rng.random_bool(0.5) {
                    Edit::ExcludeObservation { id, bs }
                } else {
                    Edit::RestoreObservation { id, bs }
                }
            }
            _ => Edit::SetXAxisDistance(rng.random_range(0.5..2.0)),
        };
        let before = doc.clone();
        match doc.apply(edit) {
            Ok(o) if o.changed => {
                applied += 1;
                states.push(snapshot(&doc));
            }
            Ok(_) => assert_eq!(snapshot(&doc), snapshot(&before), "an unchanged edit changes nothing"),
            Err(_) => assert_eq!(doc, before, "a refused edit changes nothing"),
        }
        // The unique roles stay unique.
        for r in [SampleRole::Origin, SampleRole::XAxis] {
            assert!(doc.samples().iter().filter(|s| s.role == r).count() <= 1);
        }
    }
    // Undo everything, one step at a time, through every earlier state.
    for want in states.iter().rev().skip(1) {
        assert!(doc.undo());
        assert_eq!(&snapshot(&doc), want);
    }
    assert!(!doc.undo());
    // Redo half, then a new edit drops the rest of the redo list.
    for want in states.iter().skip(1).take(150) {
        assert!(doc.redo());
        assert_eq!(&snapshot(&doc), want);
    }
    assert!(doc.can_redo());
    doc.apply(Edit::SetXAxisDistance(3.25)).unwrap();
    assert!(!doc.can_redo());
    assert!(doc.undo());
    assert_eq!(snapshot(&doc), states[150]);
}

#[test]
fn revision_counts_changes_only() {
    let mut doc = CalibrationDoc::default();
    let r0 = doc.revision();
    doc.apply(Edit::ExcludeStation(2)).unwrap();
    doc.apply(Edit::ExcludeStation(2)).unwrap();
    assert_eq!(doc.revision(), r0 + 1);
    doc.undo();
    assert_eq!(doc.revision(), r0 + 2);
    let _ = doc.apply(Edit::SetXAxisDistance(0.0));
    assert_eq!(doc.revision(), r0 + 2);
}

#[test]
fn serde_round_trip_keeps_samples_packets_and_history() {
    let mut s = Stream::new(13);
    let mut doc = reference_doc(&mut s);
    let id = doc.samples()[1].id;
    doc.apply(Edit::ExcludeStation(1)).unwrap();
    doc.apply(Edit::DeleteSample(id)).unwrap();
    doc.undo();
    let json = serde_json::to_string(&doc).unwrap();
    let mut back: CalibrationDoc = serde_json::from_str(&json).unwrap();
    assert_eq!(back, doc);
    assert!(back.samples().iter().all(|s| !s.packets.is_empty()));
    // The restored history works the same.
    assert!(back.redo() && doc.redo());
    assert_eq!(back, doc);
    assert!(back.undo() && back.undo());
    assert!(back.excluded_stations().is_empty());
}

#[test]
fn session_yaml_export_reimports_the_same_samples() {
    let mut s = Stream::new(14);
    let mut doc = reference_doc(&mut s);
    doc.apply(Edit::AddSample(bare(SampleRole::Space, &[0, 2, 3], 0.05))).unwrap();
    doc.apply(Edit::AddSample(bare(SampleRole::Verification, &[1, 2], -0.05))).unwrap();
    let xy = doc.samples()[2].id;
    doc.apply(Edit::ExcludeObservation { id: xy, bs: 0 }).unwrap();
    let yaml = doc.to_session_yaml().unwrap();
    let session = parse_session_yaml(&yaml).unwrap();
    let back = CalibrationDoc::from_session(&session, SystemType::Lh2);
    assert!(back.samples().iter().all(|s| s.source == CaptureSource::Imported));
    // cflib's file groups by role; within a role the order is kept.
    let by_role = |d: &CalibrationDoc, apply: bool| {
        let g = d.to_geometry_input();
        let mut v: Vec<_> = g.session.samples.iter().map(|s| (s.role, s.angles.clone())).collect();
        if !apply {
            v = d.samples().iter().map(|s| (s.role, s.angles.clone())).collect();
        }
        v.sort_by_key(|(r, _)| *r);
        v
    };
    let want = by_role(&doc, true);
    let got = by_role(&back, false);
    assert_eq!(want.len(), got.len());
    for ((rw, aw), (rg, ag)) in want.iter().zip(&got) {
        assert_eq!(rw, rg);
        assert_eq!(aw.keys().collect::<Vec<_>>(), ag.keys().collect::<Vec<_>>());
        assert!(common::max_diff(aw, ag) < 1e-12, "{}", common::max_diff(aw, ag));
    }
}

#[test]
fn stream_log_export_reimports_the_same_samples_and_packets() {
    let mut s = Stream::new(15);
    let mut doc = reference_doc(&mut s);
    // One imported sample without packets, and one excluded observation.
    doc.apply(Edit::AddSample(bare(SampleRole::Space, &[0, 1, 2], 0.05))).unwrap();
    let text = doc.to_stream_log(Exclusions::Keep).to_jsonl();
    let log = StreamLog::parse(&text).unwrap();
    assert_eq!(log.header.system_type, Some(SystemType::Lh2));
    let (back, reports) = CalibrationDoc::from_stream_log(&log, &GroupingOptions::default());
    assert!(reports.iter().all(|r| r.problem.is_none() && r.samples == 1), "{reports:?}");
    assert_eq!(back.samples().len(), doc.samples().len());
    for (a, b) in doc.samples().iter().zip(back.samples()) {
        assert_eq!(a.role, b.role);
        assert_eq!(a.angles, b.angles, "sample {}: same packets, same averaging, same angles", a.id);
        if !a.packets.is_empty() {
            assert_eq!(a.packets, b.packets);
        }
    }
    // Exclusions applied: the excluded station's packets are gone, the rest stays.
    let xy = doc.samples()[2].id;
    doc.apply(Edit::ExcludeObservation { id: xy, bs: 0 }).unwrap();
    let (back, _) = CalibrationDoc::from_stream_log(&doc.to_stream_log(Exclusions::Apply), &GroupingOptions::default());
    assert!(!back.samples()[2].angles.contains_key(&0));
    assert_eq!(back.samples()[2].angles.len(), doc.samples()[2].angles.len() - 1);
    assert!(back.samples()[0].angles.contains_key(&0));
}

#[test]
fn guided_steps_and_station_counts_follow_the_samples() {
    let mut doc = CalibrationDoc::default();
    assert_eq!(doc.next_role(), SampleRole::Origin);
    doc.apply(Edit::AddSample(bare(SampleRole::Origin, &[0, 1], 0.1))).unwrap();
    assert_eq!(doc.next_role(), SampleRole::XAxis);
    let x = doc.apply(Edit::AddSample(bare(SampleRole::XAxis, &[1, 2], 0.2))).unwrap().added.unwrap();
    assert_eq!(doc.next_role(), SampleRole::XyPlane);
    doc.apply(Edit::AddSample(bare(SampleRole::XyPlane, &[0, 1, 2], 0.3))).unwrap();
    assert_eq!(doc.next_role(), SampleRole::Space);
    assert_eq!(doc.station_sample_counts(), BTreeMap::from([(0, 2), (1, 3), (2, 2)]));
    doc.apply(Edit::DeleteSample(x)).unwrap();
    assert_eq!(doc.next_role(), SampleRole::XAxis);
    assert_eq!(doc.station_sample_counts(), BTreeMap::from([(0, 2), (1, 2), (2, 1)]));
}

#[test]
fn edits_refusals_and_errors_cross_a_json_boundary() {
    let edits = vec![
        Edit::AddSample(bare(SampleRole::Space, &[0, 3], 0.25)),
        Edit::DeleteSample(SampleId(4)),
        Edit::ChangeRole { id: SampleId(2), role: SampleRole::Verification },
        Edit::ExcludeStation(5),
        Edit::RestoreObservation { id: SampleId(1), bs: 2 },
        Edit::SetXAxisDistance(1.25),
    ];
    let back: Vec<Edit> = serde_json::from_str(&serde_json::to_string(&edits).unwrap()).unwrap();
    assert_eq!(back, edits);
    let refusals = vec![
        Refusal::TooFewStations { role: SampleRole::XAxis, seen: vec![1], need: 2 },
        Refusal::XAxisNotLinked { x_axis: vec![2, 3], origin: vec![0, 1] },
        Refusal::NothingReceived { role: SampleRole::Origin, waited_s: 2.0 },
        Refusal::LinkLost { role: SampleRole::Space },
        Refusal::Moved { role: SampleRole::XyPlane, bs: 1, spread_rad: 3e-3, limit_rad: 2e-3 },
        Refusal::OtherSystem { role: SampleRole::Space, session: SystemType::Lh2, drone: SystemType::Lh1 },
    ];
    let back: Vec<Refusal> = serde_json::from_str(&serde_json::to_string(&refusals).unwrap()).unwrap();
    assert_eq!(back, refusals);
    // Every refusal's text names what to do.
    for r in &refusals {
        let t = r.to_string();
        assert!(["again", "Capture", "Reconnect", "Start a new session"].iter().any(|w| t.contains(w)), "{t}");
    }
    let e = EditError::RoleTaken { role: SampleRole::Origin, by: SampleId(3) };
    let back: EditError = serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
    assert_eq!(back, e);
    assert_eq!(e.to_string(), "sample #3 is already the origin sample; delete it or change its role first");
}

#[test]
fn an_empty_session_takes_the_drones_system_type_and_one_with_samples_keeps_its_own() {
    let mut doc = CalibrationDoc::new(SystemType::Lh2, DeckGeometry::default());
    assert!(doc.adopt_system_type(SystemType::Lh1));
    assert_eq!(doc.system_type(), SystemType::Lh1);
    doc.apply(Edit::AddSample(bare(SampleRole::Origin, &[0, 1], 0.1))).unwrap();
    assert!(!doc.adopt_system_type(SystemType::Lh2), "samples of LH1 stay LH1");
    assert_eq!(doc.system_type(), SystemType::Lh1);
    assert!(doc.adopt_system_type(SystemType::Lh1));
}
