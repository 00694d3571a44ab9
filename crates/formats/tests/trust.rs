//! No silent reinterpretation and bounded reading: integers out of range,
//! duplicate keys and oversized inputs are refused with a message naming
//! what and where. Inputs are byte literals, so what is tested is exactly
//! what a file would hold.

use lhgeo_formats::*;

fn text(bytes: &'static [u8]) -> &'static str {
    text_of(bytes).unwrap()
}

const CONFIG_HEAD: &[u8] = b"systemType: 2\ntype: lighthouse_system_configuration\nversion: '1'\n";

fn config_with(geos: &str) -> String {
    format!("{geos}{}", text(CONFIG_HEAD))
}

const GEO: &str = "    origin:\n    - 1.0\n    - 2.0\n    - 3.0\n    rotation:\n    - - 1.0\n      - 0.0\n      - 0.0\n    - - 0.0\n      - 1.0\n      - 0.0\n    - - 0.0\n      - 0.0\n      - 1.0\n";

// ---------------------------------------------------------------- integers of the right width

#[test]
fn yaml_station_id_beyond_32_bits_is_refused_not_wrapped() {
    // 4294967297 = 2^32 + 1: `as usize` on wasm32 would make it station 1.
    let e = SystemConfigFile::parse(&config_with(&format!("geos:\n  4294967297:\n{GEO}"))).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("geos.4294967297") && msg.contains("number 4294967297") && msg.contains("0..=15"), "{msg}");
    assert_eq!(e.line(), Some(2), "{msg}");
    // the same id written in flow style (read by the YAML parser, not the block scanner)
    let flow = config_with("geos: {4294967297: {origin: [1.0, 2.0, 3.0], rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}}\n");
    assert!(SystemConfigFile::parse(&flow).unwrap_err().to_string().contains("geos.4294967297"));
    // and in a session's angles
    let session = b"data: !LhGeoInputContainerData\n  origin: !LhCfPoseSample\n    angles_calibrated:\n      18446744073709551617: !LighthouseBsVectors\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\nfile_type_version: 1\n";
    let e = parse_session_yaml(text(session)).unwrap_err();
    assert!(e.to_string().contains("data.origin.angles_calibrated.18446744073709551617"), "{e}");
    let e = parse_session_yaml(&text(session).replace("18446744073709551617", "-1")).unwrap_err();
    assert!(e.to_string().contains("number -1"), "{e}");
    // a float is not an id
    let e = parse_session_yaml(&text(session).replace("18446744073709551617", "1.0")).unwrap_err();
    assert!(e.to_string().contains("number 1.0"), "{e}");
}

#[test]
fn yaml_other_integers_are_checked_at_their_width() {
    let cfg = b"calibs:\n  0:\n    sweeps:\n    - curve: 0.0\n      gibmag: 0.0\n      gibphase: 0.0\n      ogeemag: 0.0\n      ogeephase: 0.0\n      phase: 0.0\n      tilt: 0.0\n    - curve: 0.0\n      gibmag: 0.0\n      gibphase: 0.0\n      ogeemag: 0.0\n      ogeephase: 0.0\n      phase: 0.0\n      tilt: 0.0\n    uid: 4294967296\nsystemType: 2\ntype: lighthouse_system_configuration\nversion: '1'\n";
    let e = SystemConfigFile::parse(text(cfg)).unwrap_err();
    assert_eq!(e.to_string(), "field `calibs.0.uid`: expected a 32-bit unsigned integer, found 4294967296");
    let ok = text(cfg).replace("4294967296", "4294967295");
    assert_eq!(SystemConfigFile::parse(&ok).unwrap().calibs[&0].uid, u32::MAX);
    let e =
        SystemConfigFile::parse(&text(cfg).replace("systemType: 2", "systemType: 18446744073709551618")).unwrap_err();
    assert!(e.to_string().contains("systemType") && e.to_string().contains("18446744073709551618"), "{e}");
    let e = SystemConfigFile::parse(&text(cfg).replace("systemType: 2", "systemType: 258")).unwrap_err();
    assert!(e.to_string().contains("1 (LH1) or 2 (LH2)"), "{e}");
}

#[test]
fn json_integers_out_of_range_are_refused_with_line_and_field() {
    let head = "{\"format\":\"lhgeo-stream-log\",\"version\":1}\n";
    let angles = |bs: &str| {
        format!("{head}{{\"kind\":\"angles\",\"t\":1.0,\"type\":10,\"bs\":{bs},\"h\":[0,0,0,0],\"v\":[0,0,0,0]}}\n")
    };
    for bs in ["4294967297", "16", "-1", "1.0", "18446744073709551616", "\"1\""] {
        let e = StreamLog::parse(&angles(bs)).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("line 2: field `bs`: expected a base-station id (integer 0..=15)"), "{bs}: {msg}");
    }
    assert!(StreamLog::parse(&angles("15")).is_ok());
    let mark =
        |id: &str| format!("{head}{{\"kind\":\"sample\",\"id\":{id},\"role\":\"origin\",\"start\":0.0,\"end\":1.0}}\n");
    for id in ["-1", "18446744073709551616", "0.5"] {
        let e = StreamLog::parse(&mark(id)).unwrap_err();
        assert!(e.to_string().starts_with("line 2: field `id`"), "{id}: {e}");
    }
    assert_eq!(StreamLog::parse(&mark("18446744073709551615")).unwrap().active_marks()[0].id, Some(u64::MAX));
    let matched = format!("{head}{{\"kind\":\"angles\",\"t\":1.0,\"type\":12,\"bs\":1,\"group\":4294967297,\"count\":2,\"h\":[0,0,0,0],\"v\":[0,0,0,0]}}\n");
    assert!(StreamLog::parse(&matched).unwrap_err().to_string().contains("field `group`"));
}

#[test]
fn raw_station_id_beyond_32_bits_is_a_malformed_line() {
    let raw = b"full-rotation, 4294967297, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 1.0\nfull-rotation, 99999999999999999999999, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 1.0\nfull-rotation, 1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 1.0\n";
    let rec = parse_raw_lh2(text(raw));
    assert_eq!(rec.rotations.len(), 1);
    assert_eq!(rec.rotations[0].bs, 1);
    assert_eq!(rec.malformed[0], (1, "base-station id 4294967297 out of range 0..=15".to_string()));
    assert_eq!(rec.malformed[1], (2, "base-station id 99999999999999999999999 out of range 0..=15".to_string()));
}

// ---------------------------------------------------------------- duplicate keys

#[test]
fn yaml_duplicate_keys_are_refused_naming_key_and_lines() {
    let two = config_with(&format!("geos:\n  0:\n{GEO}  0:\n{GEO}"));
    let e = SystemConfigFile::parse(&two).unwrap_err();
    assert_eq!(e.to_string(), "line 17: duplicate key `0` in `geos` (first at line 2)");
    assert!(matches!(e, FormatError::DuplicateKey { .. }));
    // `00` is not guessed to be 0 (YAML 1.1 reads leading zeros as octal, 1.2 as decimal)
    let e = SystemConfigFile::parse(&config_with(&format!("geos:\n  0:\n{GEO}  00:\n{GEO}"))).unwrap_err();
    assert_eq!(
        e.to_string(),
        "line 17: field `geos.00`: expected a base-station id (integer 0..=15), found string \"00\""
    );
    let e = SystemConfigFile::parse(&config_with(&format!("geos:\n  017:\n{GEO}"))).unwrap_err();
    assert!(e.to_string().contains("string \"017\""), "{e}");
    // inside values that are otherwise not read, at any depth
    let e =
        SystemConfigFile::parse(&format!("extra:\n- a: 1\n  b: [{{c: 1, c: 2}}]\n{}", text(CONFIG_HEAD))).unwrap_err();
    assert_eq!(e.to_string(), "line 3: duplicate key `c` in `(a value not otherwise read)` (first at line 3)");
    let e = parse_session_yaml("data:\n  comment:\n    x: 1\n    x: 2\nfile_type_version: 1\n").unwrap_err();
    assert!(
        matches!(&e, FormatError::DuplicateKey { key, line: Some(4), first_line: Some(3), .. } if key == "x"),
        "{e}"
    );
    // 1.0 and 1.00 are the same float key
    let e = SystemConfigFile::parse("a:\n  1.0: x\n  1.00: y\n").unwrap_err();
    assert!(matches!(&e, FormatError::DuplicateKey { key, .. } if key == "1.00"), "{e}");
    // top level, and inside a station's entry
    let e =
        SystemConfigFile::parse(&format!("{}type: lighthouse_system_configuration\n", text(CONFIG_HEAD))).unwrap_err();
    assert_eq!(e.to_string(), "line 4: duplicate key `type` in `(top level)` (first at line 2)");
    let e = SystemConfigFile::parse(&config_with(&format!("geos:\n  3:\n{GEO}    origin: []\n"))).unwrap_err();
    assert_eq!(e.to_string(), "line 17: duplicate key `origin` in `geos.3` (first at line 3)");
    // flow style (the YAML parser's events)
    let e = SystemConfigFile::parse("{type: lighthouse_system_configuration, version: '1', version: '2'}").unwrap_err();
    assert!(matches!(&e, FormatError::DuplicateKey { key, line: Some(1), .. } if key == "version"), "{e}");
    // a session: the same station twice in one sample, the same list twice
    let s = b"data: !LhGeoInputContainerData\n  origin: !LhCfPoseSample\n    angles_calibrated:\n      2: !LighthouseBsVectors\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\n      2: !LighthouseBsVectors\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\n      - - 0.1\n        - 0.2\nfile_type_version: 1\n";
    let e = parse_session_yaml(text(s)).unwrap_err();
    assert_eq!(e.to_string(), "line 13: duplicate key `2` in `data.origin.angles_calibrated` (first at line 4)");
    let s = b"data:\n  x_axis: []\n  xy_plane: []\n  x_axis: []\nfile_type_version: 1\n";
    assert!(parse_session_yaml(text(s)).unwrap_err().to_string().contains("duplicate key `x_axis` in `data`"));
    // detection looks at top-level keys too
    assert!(matches!(detect("{a: 1, a: 2}"), Err(FormatError::DuplicateKey { .. })));
}

#[test]
fn json_duplicate_keys_are_refused_naming_key_and_line() {
    let log = b"{\"format\":\"lhgeo-stream-log\",\"version\":1}\n{\"kind\":\"angles\",\"t\":1.0,\"type\":10,\"bs\":1,\"bs\":2,\"h\":[0,0,0,0],\"v\":[0,0,0,0]}\n";
    let e = StreamLog::parse(text(log)).unwrap_err();
    assert_eq!(e.to_string(), "line 2: duplicate key `bs` in `(record)` (first at line 2)");
    // a key this version does not know, twice; and inside a nested object
    let log = b"{\"format\":\"lhgeo-stream-log\",\"version\":1}\n{\"kind\":\"sample\",\"role\":\"origin\",\"start\":0,\"end\":1,\"note\":1,\"note\":2}\n";
    assert!(
        matches!(StreamLog::parse(text(log)), Err(FormatError::DuplicateKey { key, line: Some(2), .. }) if key == "note")
    );
    let log = b"{\"format\":\"lhgeo-stream-log\",\"version\":1}\n{\"kind\":\"future\",\"x\":{\"a\":1,\"a\":2}}\n";
    assert!(
        matches!(StreamLog::parse(text(log)), Err(FormatError::DuplicateKey { key, field, .. }) if key == "a" && field == "x")
    );
    // the header, and a line the fast path cannot take (bad type) with a duplicate
    let log = b"{\"format\":\"lhgeo-stream-log\",\"version\":1,\"version\":2}\n";
    assert!(
        matches!(StreamLog::parse(text(log)), Err(FormatError::DuplicateKey { key, line: Some(1), .. }) if key == "version")
    );
    let log = b"{\"format\":\"lhgeo-stream-log\",\"version\":1}\n{\"kind\":\"angles\",\"t\":\"x\",\"t\":1}\n";
    assert!(matches!(StreamLog::parse(text(log)), Err(FormatError::DuplicateKey { key, .. }) if key == "t"));
}

// ---------------------------------------------------------------- bounds

#[test]
fn oversized_input_is_refused_with_the_limit_and_why() {
    // Zeroed pages are not touched until read, so this costs no memory.
    let big = vec![0u8; MAX_INPUT_BYTES + 1];
    let e = text_of(&big).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, FormatError::TooLarge { .. }));
    assert!(msg.starts_with("the input is too large: 268435457 bytes, the limit is 268435456 bytes ("), "{msg}");
    assert!(msg.contains("half an hour") && msg.contains("4 GiB"), "{msg}");
    let s = std::str::from_utf8(&big).unwrap();
    for e in [
        detect(s).unwrap_err(),
        parse_session_yaml(s).unwrap_err(),
        SystemConfigFile::parse(s).unwrap_err(),
        StreamLog::parse(s).unwrap_err(),
        import_raw(
            &[RawInput { name: "r", text: s, role: lhgeo_geometry::SampleRole::Space }],
            &Default::default(),
            &Default::default(),
        )
        .unwrap_err(),
    ] {
        assert!(matches!(e, FormatError::TooLarge { what: "the input", .. }), "{e}");
    }
}

#[test]
fn alias_expansion_is_bounded() {
    // Each level repeats the previous one 9 times: 9^8 scalars from 500 bytes.
    let bomb = b"a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\ne: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\ng: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f]\nh: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g]\ntype: lighthouse_system_configuration\n";
    let e = SystemConfigFile::parse(text(bomb)).unwrap_err();
    assert!(matches!(e, FormatError::TooLarge { .. }), "{e}");
    assert!(e.to_string().starts_with("the YAML aliases' expansion is too large"), "{e}");
    // small aliases are read as what they stand for
    let ok = b"o: &o [1.0, 2.0, 3.0]\ngeos:\n  0:\n    origin: *o\n    rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\ntype: lighthouse_system_configuration\nversion: '1'\n";
    assert_eq!(SystemConfigFile::parse(text(ok)).unwrap().geos[&0].origin, [1.0, 2.0, 3.0]);
    let recursive = b"a: &a [*a]\n";
    assert!(SystemConfigFile::parse(text(recursive)).is_err());
}

#[test]
fn nesting_is_bounded() {
    let deep = format!("type: {}1{}\n", "[".repeat(70), "]".repeat(70));
    assert!(SystemConfigFile::parse(&deep).unwrap_err().to_string().contains("nesting deeper than 64 levels"));
    let block: String = (0..70).map(|i| format!("{}k:\n", "  ".repeat(i))).collect();
    assert!(parse_session_yaml(&block).unwrap_err().to_string().contains("nesting deeper than 64 levels"));
}

#[test]
fn syntax_errors_name_the_line_in_either_reader() {
    // flow style: read by the YAML parser
    let e = parse_session_yaml("data: !LhGeoInputContainerData\n  origin: [1, 2\nfile_type_version: 1\n").unwrap_err();
    assert!(matches!(e, FormatError::YamlSyntax { line: Some(_), .. }), "{e}");
    assert!(e.to_string().starts_with("line "), "{e}");
    // block layout with a bad indentation: the block scanner gives up, the parser names the line
    let e = SystemConfigFile::parse("type: lighthouse_system_configuration\n  version: '1'\n").unwrap_err();
    assert_eq!(e.line(), Some(2), "{e}");
    // a second document is refused, not ignored
    let e = SystemConfigFile::parse("type: lighthouse_system_configuration\nversion: '1'\n---\ntype: x\n").unwrap_err();
    assert!(e.to_string().contains("second YAML document"), "{e}");
}
