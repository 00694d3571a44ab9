//! Crazyflie µSD-card event logs (crate::usd_log): hand-made logs, built
//! here byte by byte as the firmware writes them (usddeck.c,
//! `usdWriteTask`), read back; every malformed one is a typed error naming
//! the byte offset.

use lhgeo_formats::usd_log::{
    angle_packets, import_usd_stream_log, infer_system_type, looks_like_usd_log, UsdAngleSource, UsdInput, UsdLog,
};
use lhgeo_formats::{detect_bytes, FileKind, FormatError, GroupingOptions};
use lhgeo_geometry::{SampleRole, SystemType};

mod usd_builder;
use usd_builder::{header, lh2_set, lh_angle, seal, two_station_log};

#[test]
fn a_byte_literal_header_only_log_reads() {
    // Spelled out in full, CRC included (zlib.crc32 of the 78 bytes before it = 0xF84DDB93).
    let bytes: &[u8] = b"\xBC\x02\x00\x01\x00\x07\x00lhAngle\x00\x05\x00sensor(B)\x00basestation(B)\x00sweep(B)\x00angle(f)\x00correctedAngle(f)\x00\x93\xDB\x4D\xF8";
    assert_eq!(seal(bytes[..bytes.len() - 4].to_vec()), bytes, "the test's CRC is zlib's");
    let log = UsdLog::parse(bytes).expect("reads");
    assert_eq!(log.version, 2);
    let s = log.series("lhAngle").expect("declared");
    assert_eq!(s.id, 7);
    let names: Vec<&str> = s.variables.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["sensor", "basestation", "sweep", "angle", "correctedAngle"]);
    assert!(s.is_empty());
    assert_eq!(detect_bytes(bytes), Ok(FileKind::UsdLog));
    let a = log.lighthouse_packets().expect("an empty angle stream");
    assert!(a.packets.is_empty() && a.has_corrected);
}

#[test]
fn events_read_with_their_times_and_values() {
    let mut v = header();
    v.extend_from_slice(b"\x00\x00\x40\x42\x0F\x00\x00\x00\x00\x00\x01"); // mode 1 at 1 000 000 µs
    lh_angle(&mut v, 1_000_123, 2, 1, 1, 0.25, -0.5);
    let bytes = seal(v);
    let log = UsdLog::parse(&bytes).expect("reads");
    let m = log.series("activeMarkerModeChanged").unwrap();
    assert_eq!((m.times_us.clone(), m.value(0, 0)), (vec![1_000_000], Some(1.0)));
    let s = log.series("lhAngle").unwrap();
    assert_eq!(s.times_us, [1_000_123]);
    let row: Vec<f64> = (0..5).map(|k| s.value(0, k).unwrap()).collect();
    assert_eq!(row, [2.0, 1.0, 1.0, 0.25, -0.5]);
    assert_eq!(s.value(1, 0), None, "no second event");
    // one sensor's sweep is not a set
    let a = log.lighthouse_packets().unwrap();
    assert_eq!((a.packets.len(), a.incomplete), (0, 1));
}

#[test]
fn bursts_become_one_packet_per_new_rotation() {
    let bytes = two_station_log(30);
    let log = UsdLog::parse(&bytes).expect("reads");
    let a = log.lighthouse_packets().expect("angles");
    // 60 rotations; every burst after the first repeats the other station's set once
    assert_eq!(a.packets.len(), 60);
    assert_eq!(a.repeated, 59);
    assert_eq!(a.incomplete, 0);
    assert!(
        a.packets.windows(2).all(|w| (w[1].time_us as i64 - w[0].time_us as i64 - 10_000).abs() <= 10),
        "one per rotation, in time order"
    );
    // the time is the station's first event in its own burst: after station
    // 0's repeated two sweeps of sensor 0, 5 µs each
    let first_bs1 = a.packets.iter().find(|p| p.bs == 1).unwrap();
    assert_eq!(first_bs1.time_us, 1_010_010);
    assert_eq!(infer_system_type(&a.packets), Some(SystemType::Lh2));

    // LH2 corrected sweeps → the LH1 angles they were made from (f32 rounding)
    let pk = angle_packets(&a, SystemType::Lh2, &UsdAngleSource::Firmware);
    let (_, lh1) = lh2_set(0.1 + 1e-3 * 3.0, 0.05 - 1e-3 * 3.0);
    let p = pk.iter().filter(|p| p.bs == 1).nth(3).unwrap();
    for s in 0..4 {
        assert!((p.angles.0[s].horizontal - lh1[s].horizontal).abs() < 1e-6, "{:?} {:?}", p.angles.0[s], lh1[s]);
        assert!((p.angles.0[s].vertical - lh1[s].vertical).abs() < 1e-6, "{:?} {:?}", p.angles.0[s], lh1[s]);
    }
    assert!((p.time_s - 1.070_010).abs() < 1e-9, "{}", p.time_s);
    // LH1: the corrected angles are LH1 angles already
    let pk1 = angle_packets(&a, SystemType::Lh1, &UsdAngleSource::Firmware);
    assert_eq!(pk1[0].angles.0[2].vertical, f64::from(a.packets[0].corrected[2][1]));
}

#[test]
fn a_log_becomes_a_stream_log_that_groups_into_timed_samples() {
    let bytes = two_station_log(40);
    let input = UsdInput { name: "log00", bytes: &bytes, role: SampleRole::Space };
    let (log, reports) = import_usd_stream_log(&[input], None, &UsdAngleSource::Firmware).expect("imports");
    assert_eq!(log.header.system_type, Some(SystemType::Lh2), "inferred from the 20 ms period");
    assert_eq!((reports[0].packets, reports[0].repeated), (80, 79));
    let (session, _) = log.to_session(&GroupingOptions { auto_window: true, ..Default::default() });
    assert!(session.samples.len() >= 15, "{} samples", session.samples.len());
    for s in &session.samples {
        assert_eq!(s.role, SampleRole::Space);
        assert_eq!(s.angles.len(), 2);
        assert!(s.observations.len() >= 2, "timed packets are kept");
    }
    // the text round trip is the same log
    let back = lhgeo_formats::StreamLog::parse(&log.to_jsonl()).unwrap();
    assert_eq!(back.packets(), log.packets());
    // the system type can be given; an undecidable one is an error naming the log
    let (l1, _) = import_usd_stream_log(&[input], Some(SystemType::Lh1), &UsdAngleSource::Firmware).unwrap();
    assert_eq!(l1.header.system_type, Some(SystemType::Lh1));
    let short = two_station_log(5);
    let e = import_usd_stream_log(
        &[UsdInput { name: "short", bytes: &short, role: SampleRole::Space }],
        None,
        &UsdAngleSource::Firmware,
    )
    .unwrap_err();
    assert_eq!(e.input, None);
    assert!(e.error.to_string().contains("short: undecided"), "{}", e.error);
}

fn err_of(bytes: &[u8]) -> String {
    match UsdLog::parse(bytes) {
        Ok(_) => panic!("read"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn malformed_logs_are_errors_naming_the_byte() {
    let good = two_station_log(2);
    // not a µSD log at all
    assert!(err_of(b"lighthouse").starts_with("byte 0: first byte is 0x6C"), "{}", err_of(b"lighthouse"));
    assert!(!looks_like_usd_log(b"\xBC\x02"));
    // cut short: the CRC is gone (power lost while logging)
    let cut = &good[..good.len() - 7];
    let e = err_of(cut);
    assert!(e.contains("CRC mismatch") && e.contains("cut short"), "{e}");
    // one flipped bit anywhere
    let mut flipped = good.clone();
    flipped[100] ^= 0x10;
    assert!(err_of(&flipped).contains("CRC mismatch"));
    // a cut event, re-sealed: the offset of the event and what it needed
    let mut v = header();
    let h = v.len();
    lh_angle(&mut v, 5, 0, 0, 0, 0.1, 0.1);
    v.truncate(v.len() - 3);
    let e = err_of(&seal(v));
    assert!(e.starts_with(&format!("byte {}: the file ends inside a `lhAngle` event", h + 10)), "{e}");
    // an undeclared event id
    let mut v = header();
    v.extend_from_slice(b"\x09\x00");
    v.extend_from_slice(&[0; 8]);
    let e = err_of(&seal(v));
    assert!(e.starts_with(&format!("byte {h}: event id 9 is not declared")), "{e}");
    assert!(e.contains("7 (lhAngle)"), "{e}");
    // a variable without a type, an unknown type letter
    for decl in [&b"angle\x00"[..], b"angle(d)\x00", b"(f)\x00"] {
        let mut v = b"\xBC\x01\x00\x01\x00\x03\x00ev\x00\x01\x00".to_vec();
        v.extend_from_slice(decl);
        let e = err_of(&seal(v));
        assert!(e.starts_with("byte 12: variable 0 of event type `ev` is declared as"), "{e}");
    }
    // a name without its NUL, a non-ASCII name, two types with one id
    let e = err_of(&seal(b"\xBC\x02\x00\x01\x00\x03\x00ev".to_vec()));
    assert!(e.starts_with("byte 7: the name of event type 0 (id 3): no terminating NUL"), "{e}");
    let e = err_of(&seal(b"\xBC\x02\x00\x01\x00\x03\x00e\xFFv\x00\x00\x00".to_vec()));
    assert!(e.starts_with("byte 8:") && e.contains("0xFF"), "{e}");
    let e = err_of(&seal(b"\xBC\x02\x00\x02\x00\x03\x00a\x00\x00\x00\x03\x00b\x00\x00\x00".to_vec()));
    assert!(e.contains("event type `b` has id 3, already used by `a`"), "{e}");
    // an unknown version
    let mut v = header();
    v[1] = 3;
    assert!(matches!(UsdLog::parse(&seal(v)), Err(FormatError::UnsupportedVersion { .. })));
    // angles out of the deck's range: the event's offset
    let mut v = header();
    lh_angle(&mut v, 5, 4, 0, 0, 0.1, 0.1);
    let log = UsdLog::parse(&seal(v)).unwrap();
    let e = log.lighthouse_packets().unwrap_err().to_string();
    assert!(e.starts_with(&format!("byte {h}: lhAngle event 0: sensor 4")), "{e}");
    // a log without lhAngle says what to log
    let e = UsdLog::parse(&seal(b"\xBC\x02\x00\x00\x00".to_vec())).unwrap().lighthouse_packets().unwrap_err();
    assert!(e.to_string().contains("on:lhAngle"), "{e}");
}

#[test]
fn a_header_of_65535_event_types_reads_quickly() {
    let mut v = b"\xBC\x02\x00\xFF\xFF".to_vec();
    for id in 0..=u16::MAX - 1 {
        v.extend_from_slice(&id.to_le_bytes());
        v.extend_from_slice(b"e\x00\x00\x00");
    }
    let t = std::time::Instant::now();
    let log = UsdLog::parse(&seal(v)).expect("reads");
    assert_eq!(log.series.len(), 65_535);
    // a search of the types read so far for each id took 58 s here (debug build); the map < 1 s
    assert!(t.elapsed().as_secs_f64() < 10.0, "{:?}", t.elapsed());
}

#[test]
fn version_1_timestamps_are_milliseconds() {
    let mut v = b"\xBC\x01\x00\x01\x00\x00\x00m\x00\x01\x00mode(B)\x00".to_vec();
    v.extend_from_slice(b"\x00\x00\x10\x27\x00\x00\x02"); // id 0, 10 000 ms, mode 2
    let log = UsdLog::parse(&seal(v)).unwrap();
    let s = log.series("m").unwrap();
    assert_eq!((s.times_us[0], s.value(0, 0)), (10_000_000, Some(2.0)));
}

#[test]
fn text_formats_are_still_recognised_from_bytes() {
    assert_eq!(detect_bytes(b"full-rotation, 0, 1,2,3,4,5,6,7,8, 0.5\n"), Ok(FileKind::RawLh2));
    assert!(matches!(detect_bytes(b"\xBCnot a log"), Err(FormatError::NotUtf8 { offset: 0 })));
}

#[test]
fn the_system_type_follows_the_rotation_period_of_the_best_seen_station() {
    use lhgeo_formats::usd_log::UsdAnglePacket;
    let packets = |periods_us: &[u64]| -> Vec<UsdAnglePacket> {
        let mut v: Vec<UsdAnglePacket> = periods_us
            .iter()
            .enumerate()
            .flat_map(|(bs, &p)| {
                (0..60u64).map(move |k| UsdAnglePacket {
                    time_us: 1_000_000 + k * p + bs as u64 * 3_000,
                    bs: bs as u8,
                    raw: [[0.0; 2]; 4],
                    corrected: [[0.0; 2]; 4],
                })
            })
            .collect();
        v.sort_by_key(|p| p.time_us);
        v
    };
    assert_eq!(infer_system_type(&packets(&[19_800, 19_760])), Some(SystemType::Lh2));
    // a station the deck sees every other rotation does not hide the period
    assert_eq!(infer_system_type(&packets(&[39_600, 19_760])), Some(SystemType::Lh2));
    assert_eq!(infer_system_type(&packets(&[33_333, 33_333])), Some(SystemType::Lh1));
    assert_eq!(infer_system_type(&packets(&[16_667])), Some(SystemType::Lh1));
    assert_eq!(infer_system_type(&packets(&[100_000, 100_000])), None);
    assert_eq!(infer_system_type(&packets(&[19_800])[..10]), None, "too few packets to tell");
}
