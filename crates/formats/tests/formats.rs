//! Round trips and cflib-written files. The fixtures in `tests/fixtures/` were
//! authored for this project from the spec's descriptions (solver.md §8.1
//! example, §9.1 `system_config.yaml` description, §8.2 layout) and written
//! with PyYAML's `yaml.dump`, i.e. byte for byte what cflib produces.

use std::collections::BTreeMap;

use lhgeo_formats::*;
use lhgeo_geometry::{BsVectors, Lh1Angles, Pose, Sample, SampleRole, Session, SystemType};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

const EXAMPLE: &str = include_str!("fixtures/cflib_example_config.yaml");
const TEST_FIXTURE: &str = include_str!("fixtures/cflib_test_system_config.yaml");
const SESSION: &str = include_str!("fixtures/cflib_session.yaml");

// ---------------------------------------------------------------- system config

#[test]
fn reads_the_spec_example_as_cflib_writes_it() {
    let f = SystemConfigFile::parse(EXAMPLE).unwrap();
    assert_eq!(f.version, ConfigVersion::V1);
    assert_eq!(f.system_type, SystemType::Lh2);
    assert_eq!(f.geos.keys().copied().collect::<Vec<_>>(), vec![0]);
    let g = f.geos[&0];
    assert_eq!(g.origin, [2.0, -1.5, 2.75]);
    assert_eq!(g.rotation[1], [-0.6124, 0.6124, -0.5]);
    let c = f.calibs[&0];
    assert_eq!(c.uid, 305419896);
    assert_eq!(c.sweeps[0].curve, 0.052);
    assert_eq!(c.sweeps[0].ogeephase, 0.433);
    assert_eq!(c.sweeps[1].phase, -0.0053);
    assert_eq!(c.sweeps[1].tilt, 0.048);
    // Our writer reproduces PyYAML's output byte for byte.
    assert_eq!(f.to_yaml(), EXAMPLE);
}

#[test]
fn reads_the_cflib_test_fixture_layout() {
    let f = SystemConfigFile::parse(TEST_FIXTURE).unwrap();
    assert_eq!(f.system_type, SystemType::Lh1);
    assert_eq!(f.geos.len(), 2);
    assert_eq!(f.calibs[&0].uid, 1234);
    assert_eq!(f.calibs[&1].uid, 9876);
    assert_eq!(f.calibs[&1].sweeps[1].tilt, 28.0);
    assert_eq!(f.to_yaml(), TEST_FIXTURE);
    let c = f.to_system_config();
    let p = c.geometries[&1];
    assert!((p * nalgebra::Point3::new(1.0, 0.0, 0.0) - nalgebra::Point3::new(4.0, 6.0, 6.0)).norm() < 1e-15);
}

#[test]
fn rotation_is_orthonormalised_from_4_decimals() {
    let c = parse_system_config(EXAMPLE).unwrap();
    let r = c.geometries[&0].rotation.to_rotation_matrix().into_inner();
    assert!((r.transpose() * r - nalgebra::Matrix3::identity()).abs().max() < 1e-14);
    assert!((r[(0, 0)] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-3);
}

#[test]
fn far_from_rotation_is_rejected_with_field() {
    let bad = EXAMPLE.replace("- - 0.7071\n      - 0.7071", "- - 0.9\n      - 0.7071");
    let e = SystemConfigFile::parse(&bad).unwrap_err();
    assert!(matches!(&e, FormatError::NotARotation { field, .. } if field == "geos.0.rotation"), "{e}");
    let mirror =
        EXAMPLE.replace("- - -0.3536\n      - 0.3536\n      - 0.866", "- - 0.3536\n      - -0.3536\n      - -0.866");
    assert!(matches!(SystemConfigFile::parse(&mirror), Err(FormatError::NotARotation { .. })));
}

#[test]
fn config_header_checks_like_cflib() {
    let only = "type: lighthouse_system_configuration\nversion: '1'\n";
    let f = SystemConfigFile::parse(only).unwrap();
    assert!(f.geos.is_empty() && f.calibs.is_empty());
    assert_eq!(f.system_type, SystemType::Lh2);
    assert!(matches!(SystemConfigFile::parse("version: '1'\n"), Err(FormatError::MissingField { .. })));
    assert!(matches!(
        SystemConfigFile::parse("type: something_else\nversion: '1'\n"),
        Err(FormatError::WrongFileType { .. })
    ));
    assert!(matches!(
        SystemConfigFile::parse("type: lighthouse_system_configuration\n"),
        Err(FormatError::MissingField { .. })
    ));
    assert!(matches!(
        SystemConfigFile::parse("type: lighthouse_system_configuration\nversion: '3'\n"),
        Err(FormatError::UnsupportedVersion { .. })
    ));
    // cfcli's version 2, as string or integer.
    let v2 = SystemConfigFile::parse(&EXAMPLE.replace("version: '1'", "version: '2'")).unwrap();
    assert_eq!(v2.version, ConfigVersion::V2);
    assert!(v2.to_yaml().ends_with("version: '2'\n"));
    assert_eq!(
        SystemConfigFile::parse(&EXAMPLE.replace("version: '1'", "version: 2")).unwrap().version,
        ConfigVersion::V2
    );
}

#[test]
fn config_field_errors_name_the_field() {
    let e = SystemConfigFile::parse(&EXAMPLE.replace("tilt: 0.048", "tilt: abc")).unwrap_err();
    assert_eq!(e.to_string(), "field `calibs.0.sweeps[1].tilt`: expected a number, found string \"abc\"");
    let e = SystemConfigFile::parse(&EXAMPLE.replace("geos:\n  0:", "geos:\n  first:")).unwrap_err();
    assert!(e.to_string().contains("geos.first"), "{e}");
    let e = SystemConfigFile::parse(&EXAMPLE.replace("geos:\n  0:", "geos:\n  16:")).unwrap_err();
    assert!(e.to_string().contains("0..=15"), "{e}");
    let e = SystemConfigFile::parse(&EXAMPLE.replace("    uid: 305419896\n", "")).unwrap_err();
    assert_eq!(e.to_string(), "missing field `calibs.0.uid`");
    let e = SystemConfigFile::parse("type: [unclosed\n").unwrap_err();
    assert!(e.line().is_some() && e.to_string().contains("YAML syntax error"), "{e}");
}

#[test]
fn system_config_round_trip_of_shared_types() {
    let mut cfg = SystemConfigFile::parse(EXAMPLE).unwrap().to_system_config();
    cfg.geometries.insert(
        7,
        Pose::from_parts(
            Translation3::new(0.1, 1.0 / 3.0, -2e-7),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.2, 2.9)),
        ),
    );
    let text = write_system_config(&cfg);
    let back = parse_system_config(&text).unwrap();
    assert_eq!(back.calibrations, cfg.calibrations);
    assert_eq!(back.system_type, cfg.system_type);
    for (id, p) in &cfg.geometries {
        let q = back.geometries[id];
        assert_eq!(q.translation, p.translation, "origins exact");
        assert!(q.rotation.angle_to(&p.rotation) < 1e-15);
    }
    // File level: exact.
    let f = SystemConfigFile::parse(&text).unwrap();
    assert_eq!(SystemConfigFile::parse(&f.to_yaml()).unwrap(), f);
    assert_eq!(f.to_yaml(), text);
}

// ---------------------------------------------------------------- session YAML

#[test]
fn reads_a_cflib_session_file() {
    let s = parse_session_yaml(SESSION).unwrap();
    let roles: Vec<SampleRole> = s.samples.iter().map(|x| x.role).collect();
    use SampleRole::*;
    assert_eq!(roles, vec![Origin, XAxis, XyPlane, XyPlane, Space]);
    assert_eq!(s.samples[0].angles[&0].0[0], Lh1Angles { horizontal: -0.0247737956, vertical: -0.1172033372 });
    assert_eq!(s.samples[4].angles.keys().copied().collect::<Vec<_>>(), vec![0, 1, 3]);
    assert_eq!(s.deck, lhgeo_geometry::DeckGeometry::default());
    // Our writer reproduces PyYAML's layout byte for byte.
    assert_eq!(write_session_yaml(&s).unwrap(), SESSION);
}

fn sample(role: SampleRole, ids: &[u8], x: f64) -> Sample {
    let v = |k: f64| {
        BsVectors([0, 1, 2, 3].map(|i| Lh1Angles { horizontal: x * k + i as f64 * 1e-3, vertical: -x / 3.0 + k }))
    };
    Sample {
        role,
        angles: ids.iter().map(|&id| (id, v(id as f64 + 1.0))).collect(),
        time_s: None,
        observations: Vec::new(),
    }
}

fn demo_session() -> Session {
    use SampleRole::*;
    Session {
        deck: Default::default(),
        samples: vec![
            sample(Origin, &[0, 1], 0.1),
            sample(XAxis, &[0, 1, 5], 0.2),
            sample(XyPlane, &[1, 5], 0.3),
            sample(Space, &[0, 5, 15], 0.4),
            sample(Space, &[0, 1], 1.0 / 7.0),
            sample(Verification, &[0, 1], -0.5),
        ],
    }
}

#[test]
fn session_yaml_round_trip_is_exact() {
    let s = demo_session();
    let text = write_session_yaml(&s).unwrap();
    assert_eq!(parse_session_yaml(&text).unwrap(), s);
    let mut two = s.clone();
    two.samples.push(sample(SampleRole::Origin, &[0, 1], 0.0));
    assert!(matches!(write_session_yaml(&two), Err(FormatError::Unrepresentable { .. })));
}

#[test]
fn session_checks() {
    assert!(matches!(
        parse_session_yaml(&SESSION.replace("file_type_version: 1", "file_type_version: 2")),
        Err(FormatError::UnsupportedVersion { .. })
    ));
    let e = parse_session_yaml(&SESSION.replace("file_type_version: 1\n", "")).unwrap_err();
    assert_eq!(e.to_string(), "missing field `file_type_version`");
    // Tags are optional on read but must be right when present.
    let untagged = SESSION
        .replace(" !LighthouseBsVectors", "")
        .replace(" !LhCfPoseSample", "")
        .replace("- !LhCfPoseSample\n    ", "- ");
    assert_eq!(parse_session_yaml(&untagged).unwrap(), parse_session_yaml(SESSION).unwrap());
    let e = parse_session_yaml(&SESSION.replacen("!LhCfPoseSample", "!Pose", 1)).unwrap_err();
    assert!(e.to_string().contains("data.origin"), "{e}");
    let e = parse_session_yaml(&SESSION.replacen("- - -0.0247737956\n", "- - -0.0247737956\n        - 1.0\n", 1))
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "field `data.origin.angles_calibrated.0[0]`: expected [horizontal, vertical], found a list of 3 items"
    );
    // Missing lists are empty; no origin is allowed.
    let minimal = "data: !LhGeoInputContainerData\n  origin: null\nfile_type_version: 1\n";
    assert!(parse_session_yaml(minimal).unwrap().samples.is_empty());
}

// ---------------------------------------------------------------- stream log

fn demo_log() -> StreamLog {
    let v = |x: f64| BsVectors([0, 1, 2, 3].map(|i| Lh1Angles { horizontal: x + i as f64 * 1e-3, vertical: -x }));
    let mut records = Vec::new();
    records.push(StreamRecord::Sample(SampleMark { id: Some(0), role: SampleRole::Origin, start_s: 0.0, end_s: 1.0 }));
    for k in 0..10 {
        for bs in [0u8, 1, 2] {
            let t = k as f64 * 0.02 + bs as f64 * 0.001;
            records.push(StreamRecord::Angles(AnglePacket {
                time_s: t,
                bs,
                angles: v(0.1 * bs as f64),
                matched: None,
            }));
        }
    }
    for k in 0..6u8 {
        for bs in [0u8, 3] {
            let t = 2.0 + k as f64 * 0.05 + bs as f64 * 0.002;
            records.push(StreamRecord::Angles(AnglePacket {
                time_s: t,
                bs,
                angles: v(0.01 * k as f64 + bs as f64),
                matched: Some(MatchedGroup { id: k % 16, count: 2 }),
            }));
        }
    }
    records.push(StreamRecord::Sample(SampleMark { id: Some(1), role: SampleRole::Space, start_s: 2.0, end_s: 3.0 }));
    records.push(StreamRecord::Sample(SampleMark {
        id: Some(2),
        role: SampleRole::Verification,
        start_s: 2.0,
        end_s: 2.1,
    }));
    records.push(StreamRecord::SampleRemoved { id: 2 });
    StreamLog {
        header: StreamLogHeader {
            created: Some("2026-12-13T07:30:00Z".into()),
            source: Some("radio://0/80/2M".into()),
            system_type: Some(SystemType::Lh2),
            ..Default::default()
        },
        records,
        skipped_records: 0,
    }
}

#[test]
fn stream_log_round_trip_and_samples() {
    let log = demo_log();
    let text = log.to_jsonl();
    assert!(text.starts_with("{\"format\":\"lhgeo-stream-log\",\"version\":1,"));
    let back = StreamLog::parse(&text).unwrap();
    assert_eq!(back, log);
    assert_eq!(detect(&text).unwrap(), FileKind::StreamLog);
    let (session, reports) = log.to_session(&GroupingOptions::default());
    assert_eq!(reports.len(), 2, "removed mark is gone");
    assert_eq!(session.samples.len(), 1 + 6);
    assert_eq!(session.samples[0].role, SampleRole::Origin);
    assert_eq!(session.samples[0].angles.len(), 3);
    assert!(session.samples[1..].iter().all(|s| s.role == SampleRole::Space && s.angles.len() == 2));
    let (s2, _) = read_session(&text, &GroupingOptions::default()).unwrap();
    assert_eq!(s2, session);
}

#[test]
fn stream_log_errors_name_the_line() {
    let text = demo_log().to_jsonl();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[3] = r#"{"kind":"angles","t":1.0,"type":10,"bs":16,"h":[0,0,0,0],"v":[0,0,0,0]}"#.into();
    let e = StreamLog::parse(&lines.join("\n")).unwrap_err();
    assert_eq!(e.line(), Some(4), "{e}");
    assert!(e.to_string().starts_with("line 4: field `bs`"), "{e}");
    lines[3] = "{not json".into();
    assert_eq!(StreamLog::parse(&lines.join("\n")).unwrap_err().line(), Some(4));
    lines[3] = r#"{"kind":"future-thing","x":1}"#.into();
    assert_eq!(StreamLog::parse(&lines.join("\n")).unwrap().skipped_records, 1);
    let e = StreamLog::parse(r#"{"format":"lhgeo-stream-log","version":2}"#).unwrap_err();
    assert!(matches!(e, FormatError::UnsupportedVersion { .. }));
    assert!(matches!(StreamLog::parse("\n\n"), Err(FormatError::NoData { .. })));
}

#[test]
fn session_to_stream_log_and_back_is_exact() {
    let s = demo_session();
    let log = StreamLog::from_session(&s);
    let text = log.to_jsonl();
    let (back, reports) = StreamLog::parse(&text).unwrap().to_session(&GroupingOptions::default());
    assert!(reports.iter().all(|r| r.problem.is_none()), "{reports:?}");
    let strip = |s: &Session| s.samples.iter().map(|x| (x.role, x.angles.clone())).collect::<Vec<_>>();
    assert_eq!(strip(&back), strip(&s));
}

#[test]
fn non_finite_angles_survive_as_null() {
    let mut log = demo_log();
    if let StreamRecord::Angles(p) = &mut log.records[1] {
        p.angles.0[2].vertical = f64::INFINITY;
    }
    let back = StreamLog::parse(&log.to_jsonl()).unwrap();
    let StreamRecord::Angles(p) = back.records[1] else { panic!() };
    assert!(p.angles.0[2].vertical.is_nan());
}

// ---------------------------------------------------------------- detection

#[test]
fn detects_every_kind_from_content() {
    assert_eq!(detect(EXAMPLE).unwrap(), FileKind::SystemConfig);
    assert_eq!(detect(SESSION).unwrap(), FileKind::CflibSession);
    assert_eq!(
        detect("File size: 1\nfull-rotation, 2, 0.1, 0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.2, 17.0\n").unwrap(),
        FileKind::RawLh2
    );
    assert!(matches!(detect("hello: world\n"), Err(FormatError::UnknownFormat { .. })));
    assert!(matches!(detect(""), Err(FormatError::UnknownFormat { .. })));
    let e = read_session(EXAMPLE, &GroupingOptions::default()).unwrap_err();
    assert!(e.to_string().contains("system configuration"), "{e}");
}

#[test]
fn raw_lines_are_parsed_skipped_and_counted() {
    let text = "File size: 1262868\nLost sync @ 0, recovered after 27300 bytes\n\
        full-rotation, 2, 0.030785084, 0.031945467, 0.024297714, 0.025563478, 0.072435856, 0.071433544, 0.06589556, 0.064787865, 17.048752\n\
        full-rotation, 2, 0.03, 0.03\n\
        full-rotation, 17, 0.1, 0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.2, 17.1\n\
        full-rotation, 1, x, 0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.2, 17.1\n\
        Matched 41062 out of 59390 (69.14%)\n";
    let r = parse_raw_lh2(text);
    assert_eq!(r.rotations.len(), 1);
    assert_eq!(r.rotations[0].line, 3);
    assert_eq!(r.rotations[0].bs, 2);
    assert_eq!(r.rotations[0].sweeps[1][3], 0.064787865);
    assert_eq!(r.rotations[0].time_s, 17.048752);
    assert_eq!(r.skipped_lines, 3);
    assert_eq!(r.malformed.iter().map(|m| m.0).collect::<Vec<_>>(), vec![4, 5, 6]);
    // Without calibration the base station is reported, not used.
    let (p, missing) = lhgeo_formats::raw::calibrate_recording(&r, &BTreeMap::new(), &Default::default());
    assert!(p.is_empty());
    assert_eq!(missing.into_iter().collect::<Vec<_>>(), vec![2]);
}
