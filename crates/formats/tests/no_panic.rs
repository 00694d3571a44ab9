//! Structure-aware fuzzing: valid files of every format, mutated the way
//! files really go wrong (lines lost, doubled, swapped or cut, numbers
//! swapped for huge, non-finite, negative or non-numbers, keys doubled,
//! values nested deeper), must read as `Ok` or a typed [`FormatError`] —
//! never a panic — and whatever reads as a session must also be safe to
//! hand to the estimator. Inputs stay under 64 KiB, so every case is quick
//! (the readers are linear in their input).

use std::ops::ControlFlow;
use std::sync::OnceLock;

use lhgeo_formats::*;
use lhgeo_geometry::sim::{simulate, SceneConfig};
use lhgeo_geometry::{estimate, EstimateOptions, SampleRole, Session, Stage};
use proptest::prelude::*;
use proptest::strategy::ValueTree;

const EXAMPLE: &str = include_str!("fixtures/cflib_example_config.yaml");
const TEST_CONFIG: &str = include_str!("fixtures/cflib_test_system_config.yaml");
const SESSION: &str = include_str!("fixtures/cflib_session.yaml");
const RAW: &str = "File size: 1\nfull-rotation, 2, 0.030785084, 0.031945467, 0.024297714, 0.025563478, 0.072435856, 0.071433544, 0.06589556, 0.064787865, 17.048752\nfull-rotation, 3, 0.05, 0.06, 0.06, 0.06, -0.09, -0.09, -0.1, -0.09, 17.05\nLost sync\nfull-rotation, 2, 0.030785084, 0.031945467, 0.024297714, 0.025563478, 0.072435856, 0.071433544, 0.06589556, 0.064787865, 17.068752\nfull-rotation, 3, 0.05, 0.06, 0.06, 0.06, -0.09, -0.09, -0.1, -0.09, 17.07\n";

const MAX_INPUT: usize = 64 * 1024;

/// A small solvable session (4 stations, 12 space samples).
fn simulated() -> &'static Session {
    static S: OnceLock<Session> = OnceLock::new();
    S.get_or_init(|| {
        let mut c = SceneConfig::preset_a();
        c.space_samples = 12;
        c.verification_samples = 2;
        simulate(&c).session
    })
}

fn session_yaml() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(|| write_session_yaml(simulated()).unwrap())
}

/// A stream log with plain and matched packets, marks and a removal.
fn stream_log() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(stream_log_text)
}

fn stream_log_text() -> String {
    let mut log = StreamLog::from_session(simulated());
    let t0 = log.packets().last().map_or(0.0, |p| p.time_s) + 1.0;
    let angles = log.packets()[0].angles;
    for k in 0..12u8 {
        for bs in 0..3u8 {
            log.records.push(StreamRecord::Angles(AnglePacket {
                time_s: t0 + f64::from(k) * 0.02 + f64::from(bs) * 0.001,
                bs,
                angles,
                matched: Some(MatchedGroup { id: k % 16, count: 3 }),
            }));
        }
    }
    log.records.push(StreamRecord::Sample(SampleMark {
        id: Some(99),
        role: SampleRole::Space,
        start_s: t0,
        end_s: t0 + 1.0,
    }));
    log.records.push(StreamRecord::SampleRemoved { id: 0 });
    log.to_jsonl()
}

/// System config with the simulated scene's geometry and calibrations.
fn system_config() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(system_config_text)
}

fn system_config_text() -> String {
    let mut c = SceneConfig::preset_a();
    c.space_samples = 1;
    let sim = simulate(&c);
    let cfg = lhgeo_geometry::SystemConfig {
        geometries: sim.scene.world_from_bs.clone(),
        calibrations: sim.scene.calibrations.clone(),
        ..Default::default()
    };
    write_system_config(&cfg)
}

/// Values a number in a file may turn into.
const REPLACEMENTS: &[&str] = &[
    "1e400",
    "-1e400",
    ".nan",
    "NaN",
    ".inf",
    "-.inf",
    "nan",
    "inf",
    "-1",
    "-0.0",
    "0",
    "15",
    "16",
    "255",
    "256",
    "4294967297",
    "18446744073709551616",
    "99999999999999999999999",
    "1e308",
    "5e-324",
    "0x10",
    "1.5",
    "\"x\"",
    "'x'",
    "abc",
    "null",
    "~",
    "true",
    "[]",
    "{}",
    "[1, 2]",
    "[1.0, 2.0, 3.0]",
    "{a: 1}",
    "-",
    "",
];

#[derive(Clone, Debug)]
enum Op {
    DeleteLine(usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    MoveLine(usize, usize),
    RepeatBlock(usize, usize, usize),
    Truncate(usize),
    ReplaceNumber(usize, usize),
    DuplicateSegment(usize, usize),
    NestDeeper(usize),
    Indent(usize, usize),
    Dedent(usize),
    InsertChar(usize, u8),
}

fn op() -> impl Strategy<Value = Op> {
    let n = any::<usize>();
    prop_oneof![
        1 => n.prop_map(Op::DeleteLine),
        1 => n.prop_map(Op::DuplicateLine),
        1 => (n, n).prop_map(|(a, b)| Op::SwapLines(a, b)),
        1 => (n, n).prop_map(|(a, b)| Op::MoveLine(a, b)),
        1 => (n, 1usize..6, 2usize..20).prop_map(|(a, l, k)| Op::RepeatBlock(a, l, k)),
        1 => n.prop_map(Op::Truncate),
        3 => (n, 0..REPLACEMENTS.len()).prop_map(|(a, r)| Op::ReplaceNumber(a, r)),
        1 => (n, n).prop_map(|(a, b)| Op::DuplicateSegment(a, b)),
        1 => n.prop_map(Op::NestDeeper),
        1 => (n, 1usize..5).prop_map(|(a, k)| Op::Indent(a, k)),
        1 => n.prop_map(Op::Dedent),
        1 => (n, proptest::sample::select(b"-:,[]{}!'\"&*# \n0.e".to_vec())).prop_map(|(a, c)| Op::InsertChar(a, c)),
    ]
}

/// Byte ranges of number-like tokens.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let tok = |c: u8| c.is_ascii_digit() || matches!(c, b'.' | b'e' | b'E' | b'+' | b'-');
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if tok(b[i]) && (i == 0 || !b[i - 1].is_ascii_alphanumeric()) {
            let j = i + b[i..].iter().take_while(|&&c| tok(c)).count();
            if b[i..j].iter().any(u8::is_ascii_digit) {
                out.push((i, j));
            }
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn apply(text: &str, ops: &[Op]) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    for op in ops {
        let n = lines.len().max(1);
        match *op {
            Op::DeleteLine(i) if !lines.is_empty() => {
                lines.remove(i % n);
            }
            Op::DuplicateLine(i) if !lines.is_empty() => lines.insert(i % n, lines[i % n].clone()),
            Op::SwapLines(a, b) if !lines.is_empty() => lines.swap(a % n, b % n),
            Op::MoveLine(a, b) if !lines.is_empty() => {
                let l = lines.remove(a % n);
                lines.insert(b % lines.len().max(1), l);
            }
            Op::RepeatBlock(a, len, k) if !lines.is_empty() => {
                let a = a % n;
                let block: Vec<String> = lines[a..(a + len).min(lines.len())].to_vec();
                for _ in 0..k {
                    for (j, l) in block.iter().enumerate() {
                        lines.insert(a + j, l.clone());
                    }
                }
            }
            Op::Truncate(at) => {
                let mut t = lines.join("\n");
                let at = at % (t.len() + 1);
                t.truncate(at);
                lines = t.lines().map(String::from).collect();
            }
            Op::ReplaceNumber(k, r) => {
                let t = lines.join("\n");
                let nums = numbers(&t);
                if !nums.is_empty() {
                    let (s, e) = nums[k % nums.len()];
                    lines = format!("{}{}{}", &t[..s], REPLACEMENTS[r], &t[e..]).lines().map(String::from).collect();
                }
            }
            Op::DuplicateSegment(i, j) if !lines.is_empty() => {
                let l = &mut lines[i % n];
                let segs: Vec<&str> = l.split(',').collect();
                let j = j % segs.len();
                let mut out: Vec<&str> = segs.clone();
                out.insert(j, segs[j]);
                *l = out.join(",");
            }
            Op::NestDeeper(i) if !lines.is_empty() => {
                let l = &mut lines[i % n];
                *l = match l.find(": ") {
                    Some(p) => format!("{}: [{}]", &l[..p], &l[p + 2..]),
                    None => format!("[{l}]"),
                };
            }
            Op::Indent(i, k) if !lines.is_empty() => lines[i % n].insert_str(0, &"  ".repeat(k)),
            Op::Dedent(i) if !lines.is_empty() => {
                let l = &mut lines[i % n];
                let k = l.len() - l.trim_start().len();
                l.drain(..k.min(2));
            }
            Op::InsertChar(i, c) => {
                let mut t = lines.join("\n");
                let mut at = i % (t.len() + 1);
                while !t.is_char_boundary(at) {
                    at -= 1;
                }
                t.insert(at, c as char);
                lines = t.lines().map(String::from).collect();
            }
            _ => {}
        }
    }
    let mut t = lines.join("\n");
    t.push('\n');
    while t.len() > MAX_INPUT {
        t.truncate(MAX_INPUT);
        while !t.is_char_boundary(t.len()) {
            t.pop();
        }
    }
    t
}

/// The estimator must take any session a reader produced (Ok or a typed
/// error). It is cancelled once, after a few refinement steps (the best
/// state so far is still aligned and diagnosed): safety, not accuracy, is
/// tested. The initial estimate runs to its end first: it is reported in
/// pieces, and a cancel there would end the pipeline.
fn solve(session: &Session) {
    let mut steps = 0;
    let _ = estimate(session, &EstimateOptions::default(), &mut |p| {
        if p.stage != Stage::InitialEstimate {
            steps += 1;
        }
        if steps == 3 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
}

/// Every entry point that takes text. Results may be errors; a panic fails
/// the test. Errors are rendered too (their messages must not panic either).
fn exercise(text: &str) {
    let opts = GroupingOptions { min_bs: 1, static_min_packets_per_bs: 1, ..Default::default() };
    let seen = |r: &Result<(), FormatError>| {
        if let Err(e) = r {
            let _ = (e.to_string(), e.line());
        }
    };
    seen(&detect(text).map(drop));
    match read_session(text, &opts) {
        Ok((s, _)) => solve(&s),
        Err(e) => seen(&Err(e)),
    }
    match SystemConfigFile::parse(text) {
        Ok(f) => {
            assert_eq!(SystemConfigFile::parse(&f.to_yaml()).unwrap(), f, "config round trip");
            let _ = f.to_system_config();
        }
        Err(e) => seen(&Err(e)),
    }
    let whole = parse_session_yaml(text);
    // the web worker's reader, a few samples per step, must read the same
    assert_eq!(format!("{:?}", in_steps(text, 3)), format!("{whole:?}"), "session read in steps");
    match whole {
        Ok(s) => {
            if let Ok(y) = write_session_yaml(&s) {
                assert_eq!(parse_session_yaml(&y).unwrap(), s, "session round trip");
            }
            solve(&s);
        }
        Err(e) => seen(&Err(e)),
    }
    match StreamLog::parse(text) {
        Ok(log) => {
            let (s, _) = log.to_session(&opts);
            solve(&s);
            let _ = log.to_session(&GroupingOptions { auto_window: true, ..Default::default() });
            let again = StreamLog::parse(&log.to_jsonl()).unwrap();
            assert_eq!(again.records.len(), log.records.len(), "stream log round trip");
        }
        Err(e) => seen(&Err(e)),
    }
    let calibs = std::collections::BTreeMap::from([(2u8, Default::default()), (3u8, Default::default())]);
    let inputs =
        [RawInput { name: "a", text, role: SampleRole::Origin }, RawInput { name: "b", text, role: SampleRole::Space }];
    if let Ok((s, _)) = import_raw(&inputs, &calibs, &opts) {
        solve(&s);
    }
    if let Ok((log, _)) = import_raw_stream_log(&inputs, &calibs) {
        let _ = log.to_session(&opts);
    }
}

/// `text` read by [`SessionYamlReader`], `samples` per step.
fn in_steps(text: &str, samples: usize) -> Result<Session, FormatError> {
    let mut r = SessionYamlReader::new(text.to_owned())?;
    loop {
        if let Some(out) = r.read(samples) {
            return out;
        }
    }
}

fn mutations() -> impl Strategy<Value = Vec<Op>> {
    proptest::collection::vec(op(), 1..6)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

    #[test]
    fn mutated_cflib_configs_read_or_fail_typed(ops in mutations(), which in any::<bool>()) {
        exercise(&apply(if which { EXAMPLE } else { TEST_CONFIG }, &ops));
    }

    #[test]
    fn mutated_generated_configs_read_or_fail_typed(ops in mutations()) {
        exercise(&apply(system_config(), &ops));
    }

    #[test]
    fn mutated_cflib_sessions_read_or_fail_typed(ops in mutations()) {
        exercise(&apply(SESSION, &ops));
    }

}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, .. ProptestConfig::default() })]

    /// (Fewer cases: each readable one runs the estimator.)
    #[test]
    fn mutated_simulated_sessions_read_or_fail_typed(ops in mutations()) {
        exercise(&apply(session_yaml(), &ops));
    }

    #[test]
    fn mutated_stream_logs_read_or_fail_typed(ops in mutations()) {
        exercise(&apply(stream_log(), &ops));
    }

}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

    #[test]
    fn mutated_raw_recordings_read_or_fail_typed(ops in mutations()) {
        exercise(&apply(RAW, &ops));
    }

    /// Arbitrary bytes, decoded lossily so that every case reaches the
    /// readers (a strict decode would stop nearly all of them at UTF-8).
    #[test]
    fn random_bytes_read_or_fail_typed(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = text_of(&bytes);
        exercise(&String::from_utf8_lossy(&bytes));
    }
}

/// The mutations do reach the readers' typed paths: a good share of them
/// still parse, and the errors of the others are of several kinds (a fuzzer
/// whose inputs all fail at the first byte tests nothing).
#[test]
fn mutations_reach_past_the_first_check() {
    let seeds = [EXAMPLE, SESSION, session_yaml(), stream_log()];
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let (mut ok, mut kinds) = (0, std::collections::BTreeSet::new());
    for i in 0..120 {
        let ops = mutations().new_tree(&mut runner).unwrap().current();
        let t = apply(seeds[i % seeds.len()], &ops);
        let r =
            read_session(&t, &GroupingOptions::default()).map(drop).or_else(|_| SystemConfigFile::parse(&t).map(drop));
        match r {
            Ok(()) => ok += 1,
            Err(e) => {
                kinds.insert(format!("{e:?}").split([' ', '{', '(']).next().unwrap_or_default().to_string());
            }
        }
    }
    assert!(ok >= 6, "only {ok} of 120 mutated files still read");
    assert!(kinds.len() >= 4, "errors of too few kinds: {kinds:?}");
}

#[test]
fn hostile_yaml_is_an_error_not_a_hang() {
    // Alias bomb ("billion laughs") and deep nesting.
    let bomb = "a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\ne: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\ng: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f]\nh: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g]\ntype: lighthouse_system_configuration\n";
    exercise(bomb);
    let deep = "[".repeat(100_000);
    exercise(&deep);
    assert!(parse_session_yaml(&deep).unwrap_err().to_string().contains("nesting deeper"));
    exercise(&"- ".repeat(100_000));
    let deep_json = format!("{}\n{}", "{\"format\":\"lhgeo-stream-log\",\"version\":1}", "[".repeat(100_000));
    exercise(&deep_json);
}

// ---------------------------------------------------------------- µSD event logs (binary)

mod usd_builder;

/// How binary logs go wrong: a byte changed, bytes lost, doubled or cut.
/// `reseal` recomputes the CRC after the damage, so that the case reaches
/// the structure behind it (else nearly every case stops at the CRC).
#[derive(Clone, Debug)]
enum ByteOp {
    Set(prop::sample::Index, u8),
    Remove(prop::sample::Index, usize),
    Double(prop::sample::Index, usize),
    Cut(prop::sample::Index),
}

fn byte_op() -> impl Strategy<Value = ByteOp> {
    prop_oneof![
        (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(i, b)| ByteOp::Set(i, b)),
        (any::<prop::sample::Index>(), 1..24usize).prop_map(|(i, n)| ByteOp::Remove(i, n)),
        (any::<prop::sample::Index>(), 1..48usize).prop_map(|(i, n)| ByteOp::Double(i, n)),
        any::<prop::sample::Index>().prop_map(ByteOp::Cut),
    ]
}

fn damage(log: &[u8], ops: &[ByteOp], reseal: bool) -> Vec<u8> {
    let mut v = log[..log.len() - 4].to_vec();
    for op in ops {
        if v.is_empty() {
            break;
        }
        match op {
            ByteOp::Set(i, b) => {
                let k = i.index(v.len());
                v[k] = *b;
            }
            ByteOp::Remove(i, n) => {
                let k = i.index(v.len());
                v.drain(k..(k + n).min(v.len()));
            }
            ByteOp::Double(i, n) => {
                let k = i.index(v.len());
                let part = v[k..(k + n).min(v.len())].to_vec();
                v.splice(k..k, part);
            }
            ByteOp::Cut(i) => v.truncate(i.index(v.len())),
        }
    }
    if reseal {
        usd_builder::seal(v)
    } else {
        v.extend_from_slice(&log[log.len() - 4..]);
        v
    }
}

/// Every entry point that takes a µSD log's bytes; readable angle sets go
/// on into grouping and the estimator.
fn exercise_usd(bytes: &[u8]) -> Result<(), FormatError> {
    let _ = detect_bytes(bytes).map_err(|e| e.to_string());
    let _ = looks_like_usd_log(bytes);
    let log = UsdLog::parse(bytes)?;
    for s in &log.series {
        for i in 0..s.len() {
            for k in 0..s.variables.len() {
                assert!(s.value(i, k).is_some(), "every event has every variable");
            }
        }
    }
    let a = log.lighthouse_packets()?;
    let _ = usd_log::infer_system_type(&a.packets);
    for system in [lhgeo_geometry::SystemType::Lh1, lhgeo_geometry::SystemType::Lh2] {
        let _ = usd_log::angle_packets(&a, system, &usd_log::UsdAngleSource::Firmware);
    }
    let input = UsdInput { name: "log", bytes, role: SampleRole::Space };
    let (stream, _) =
        import_usd_stream_log(&[input], Some(lhgeo_geometry::SystemType::Lh2), &usd_log::UsdAngleSource::Firmware)
            .map_err(|e| e.error)?;
    let opts = GroupingOptions { min_bs: 1, auto_window: true, ..Default::default() };
    let (mut s, _) = stream.to_session(&opts);
    // the estimator needs reference samples: make the first three so
    for (k, sample) in s.samples.iter_mut().take(3).enumerate() {
        sample.role = [SampleRole::Origin, SampleRole::XAxis, SampleRole::XyPlane][k];
    }
    solve(&s);
    Ok(())
}

fn usd_log_seed() -> &'static [u8] {
    static S: OnceLock<Vec<u8>> = OnceLock::new();
    S.get_or_init(|| usd_builder::two_station_log(6))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

    #[test]
    fn mutated_usd_logs_read_or_fail_typed(ops in proptest::collection::vec(byte_op(), 1..5), reseal in any::<bool>()) {
        if let Err(e) = exercise_usd(&damage(usd_log_seed(), &ops, reseal)) {
            let _ = (e.to_string(), e.line());
        }
    }

    #[test]
    fn random_bytes_after_the_magic_read_or_fail_typed(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        let mut v = vec![0xBC, 2, 0];
        v.extend_from_slice(&bytes);
        let _ = exercise_usd(&usd_builder::seal(v));
    }
}

/// The byte mutations reach past the CRC and the header: some logs still
/// read, and the others fail in several different ways.
#[test]
fn usd_mutations_reach_the_events() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let (mut ok, mut kinds) = (0, std::collections::BTreeSet::new());
    for _ in 0..200 {
        let ops = proptest::collection::vec(byte_op(), 1..3).new_tree(&mut runner).unwrap().current();
        match exercise_usd(&damage(usd_log_seed(), &ops, true)) {
            Ok(()) => ok += 1,
            Err(e) => {
                let msg = e.to_string();
                let words: Vec<&str> = msg.split_whitespace().skip(2).take(3).collect();
                kinds.insert(words.join(" "));
            }
        }
    }
    assert!(ok >= 10, "only {ok} of 200 damaged logs still read");
    assert!(kinds.len() >= 4, "errors of too few kinds: {kinds:?}");
}

// ---------------------------------------------------------------- exact round trips of random content

use lhgeo_geometry::{BsVectors, Lh1Angles, Sample};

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
