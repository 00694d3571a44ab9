//! Arbitrary and mutated inputs never make a parser panic.

use lhgeo_formats::*;
use proptest::prelude::*;

const EXAMPLE: &str = include_str!("fixtures/cflib_example_config.yaml");
const SESSION: &str = include_str!("fixtures/cflib_session.yaml");

fn log_text() -> String {
    concat!(
        "{\"format\":\"lhgeo-stream-log\",\"version\":1}\n",
        "{\"kind\":\"sample\",\"id\":0,\"role\":\"origin\",\"start\":0.0,\"end\":1.0}\n",
        "{\"kind\":\"angles\",\"t\":0.1,\"type\":10,\"bs\":0,\"h\":[0.1,0.1,0.1,0.1],\"v\":[0.2,0.2,0.2,0.2]}\n",
        "{\"kind\":\"angles\",\"t\":0.1,\"type\":12,\"bs\":1,\"group\":3,\"count\":2,\"h\":[0.1,0.1,0.1,0.1],\"v\":[0.2,0.2,0.2,0.2]}\n",
        "{\"kind\":\"sample\",\"role\":\"space\",\"start\":0.0,\"end\":1.0}\n",
        "{\"kind\":\"sample-removed\",\"id\":0}\n",
    )
    .to_string()
}

const RAW: &str = "File size: 1\nfull-rotation, 2, 0.030785084, 0.031945467, 0.024297714, 0.025563478, 0.072435856, 0.071433544, 0.06589556, 0.064787865, 17.048752\nfull-rotation, 3, 0.05, 0.06, 0.06, 0.06, -0.09, -0.09, -0.1, -0.09, 17.05\n";

/// Every entry point that takes text; results are ignored, only panics matter.
fn exercise(bytes: &[u8]) {
    let Ok(text) = text_of(bytes) else { return };
    let opts = GroupingOptions { min_bs: 1, static_min_packets_per_bs: 1, ..Default::default() };
    let _ = detect(text);
    let _ = read_session(text, &opts);
    if let Ok(f) = SystemConfigFile::parse(text) {
        let _ = SystemConfigFile::parse(&f.to_yaml()).unwrap();
        let _ = f.to_system_config();
    }
    if let Ok(s) = parse_session_yaml(text) {
        if let Ok(y) = write_session_yaml(&s) {
            assert_eq!(parse_session_yaml(&y).unwrap(), s);
        }
    }
    if let Ok(log) = StreamLog::parse(text) {
        let _ = log.to_session(&opts);
        let _ = log.to_session(&GroupingOptions::default());
        let again = StreamLog::parse(&log.to_jsonl()).unwrap();
        assert_eq!(again.records.len(), log.records.len());
    }
    let rec = parse_raw_lh2(text);
    let calibs = std::collections::BTreeMap::from([(2u8, Default::default()), (3u8, Default::default())]);
    let _ = import_raw(
        &[
            RawInput { name: "a", text, role: lhgeo_geometry::SampleRole::Origin },
            RawInput { name: "b", text, role: lhgeo_geometry::SampleRole::Space },
        ],
        &calibs,
        &opts,
    );
    let _ = rec;
}

/// A seed text with bytes replaced, inserted or deleted at random places.
fn mutated(seed: &'static str) -> impl Strategy<Value = Vec<u8>> {
    let seed = seed.as_bytes().to_vec();
    let n = seed.len();
    proptest::collection::vec((0..n, any::<u8>(), 0u8..3), 1..8).prop_map(move |edits| {
        let mut b = seed.clone();
        for (pos, byte, op) in edits {
            let pos = pos.min(b.len().saturating_sub(1));
            match op {
                0 if !b.is_empty() => b[pos] = byte,
                1 => b.insert(pos, byte),
                _ if !b.is_empty() => {
                    b.remove(pos);
                }
                _ => {}
            }
        }
        b
    })
}

/// Mutations that keep the text ASCII and structure-ish (digits, signs, YAML/JSON punctuation).
fn mutated_text(seed: String) -> impl Strategy<Value = Vec<u8>> {
    let n = seed.len();
    let alphabet: Vec<u8> = b"0123456789-.e:,[]{}!\" \n-x".to_vec();
    proptest::collection::vec((0..n, proptest::sample::select(alphabet), any::<bool>()), 1..6).prop_map(move |edits| {
        let mut b = seed.clone().into_bytes();
        for (pos, c, replace) in edits {
            let pos = pos.min(b.len() - 1);
            if replace {
                b[pos] = c;
            } else {
                b.insert(pos, c);
            }
        }
        b
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, .. ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        exercise(&bytes);
    }

    #[test]
    fn mutated_config_never_panics(bytes in mutated(EXAMPLE)) {
        exercise(&bytes);
    }

    #[test]
    fn mutated_session_never_panics(bytes in mutated(SESSION)) {
        exercise(&bytes);
    }

    #[test]
    fn mutated_raw_never_panics(bytes in mutated(RAW)) {
        exercise(&bytes);
    }

    #[test]
    fn mutated_log_never_panics(bytes in mutated_text(log_text())) {
        exercise(&bytes);
    }

    #[test]
    fn punctuated_config_never_panics(bytes in mutated_text(EXAMPLE.to_string())) {
        exercise(&bytes);
    }
}

#[test]
fn hostile_yaml_is_an_error_not_a_hang() {
    // Alias bomb ("billion laughs") and deep nesting.
    let bomb = "a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\ne: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\ng: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f]\nh: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g]\ntype: lighthouse_system_configuration\n";
    let t = std::time::Instant::now();
    exercise(bomb.as_bytes());
    let deep = "[".repeat(100_000);
    exercise(deep.as_bytes());
    assert!(parse_session_yaml(&deep).unwrap_err().to_string().contains("nesting deeper"));
    exercise("- ".repeat(100_000).as_bytes());
    let deep_json = format!("{}\n{}", "{\"format\":\"lhgeo-stream-log\",\"version\":1}", "[".repeat(100_000));
    exercise(deep_json.as_bytes());
    assert!(t.elapsed().as_secs() < 30, "hostile inputs took {:?}", t.elapsed());
}

// ---------------------------------------------------------------- exact round trips of random content

use lhgeo_geometry::{BsVectors, Lh1Angles, Sample, SampleRole, Session};

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        -4.0f64..4.0,
        any::<f64>().prop_filter("finite", |x| x.is_finite()),
        Just(0.0),
        Just(-0.0),
        Just(5e-324),
    ]
}

fn any_vectors() -> impl Strategy<Value = BsVectors> {
    proptest::array::uniform8(any_f64())
        .prop_map(|a| BsVectors([0, 1, 2, 3].map(|i| Lh1Angles { horizontal: a[2 * i], vertical: a[2 * i + 1] })))
}

fn any_role() -> impl Strategy<Value = SampleRole> {
    proptest::sample::select(vec![SampleRole::XAxis, SampleRole::XyPlane, SampleRole::Space, SampleRole::Verification])
}

fn any_session() -> impl Strategy<Value = Session> {
    let sample = (any_role(), proptest::collection::btree_map(0u8..16, any_vectors(), 0..5))
        .prop_map(|(role, angles)| Sample { role, angles, time_s: None, observations: Vec::new() });
    (proptest::collection::btree_map(0u8..16, any_vectors(), 0..4), proptest::collection::vec(sample, 0..6)).prop_map(
        |(origin, rest)| {
            let mut samples =
                vec![Sample { role: SampleRole::Origin, angles: origin, time_s: None, observations: Vec::new() }];
            // cflib's file keeps the samples grouped by role.
            for role in [SampleRole::XAxis, SampleRole::XyPlane, SampleRole::Space, SampleRole::Verification] {
                samples.extend(rest.iter().filter(|s| s.role == role).cloned());
            }
            Session { deck: Default::default(), samples }
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, .. ProptestConfig::default() })]

    #[test]
    fn session_yaml_round_trips_any_floats(session in any_session()) {
        let text = write_session_yaml(&session).unwrap();
        prop_assert_eq!(parse_session_yaml(&text).unwrap(), session);
    }

    #[test]
    fn stream_log_round_trips_any_packets(
        packets in proptest::collection::vec((any_f64(), 0u8..16, any_vectors(), proptest::option::of((0u8..16, 1u8..5))), 0..20)
    ) {
        let records = packets
            .into_iter()
            .map(|(t, bs, angles, g)| StreamRecord::Angles(AnglePacket { time_s: t, bs, angles, matched: g.map(|(id, count)| MatchedGroup { id, count }) }))
            .collect();
        let log = StreamLog { header: Default::default(), records, skipped_records: 0 };
        prop_assert_eq!(StreamLog::parse(&log.to_jsonl()).unwrap(), log);
    }

    #[test]
    fn config_file_round_trips_any_floats(
        origin in proptest::array::uniform3(any_f64()),
        sweep in proptest::array::uniform7(any_f64()),
        uid in any::<u32>(),
        id in 0u8..16,
    ) {
        let mut f = SystemConfigFile::default();
        f.geos.insert(id, GeometryEntry { origin, rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] });
        let [curve, gibmag, gibphase, ogeemag, ogeephase, phase, tilt] = sweep;
        let s = lhgeo_geometry::CalibrationSweep { phase, tilt, curve, gibmag, gibphase, ogeemag, ogeephase };
        f.calibs.insert(id, lhgeo_geometry::Calibration { sweeps: [s, s], uid });
        prop_assert_eq!(SystemConfigFile::parse(&f.to_yaml()).unwrap(), f);
    }
}
