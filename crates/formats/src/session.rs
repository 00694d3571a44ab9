//! cflib 0.1.34 **geometry-estimation session** YAML
//! (`LhGeoInputContainer.save_as_yaml_file`), spec solver.md §8.2.
//!
//! ```yaml
//! data: !LhGeoInputContainerData
//!   origin: !LhCfPoseSample
//!     angles_calibrated:
//!       0: !LighthouseBsVectors
//!       - - -0.0247737956      # sensor 0: [horizontal, vertical], rad
//!         - -0.1172033372
//!       - ...                  # sensors 1..3
//!   sensor_positions:
//!   - - -0.015
//!     - 0.0075
//!     - 0.0
//!   - ...
//!   verification: []
//!   x_axis:
//!   - !LhCfPoseSample
//!     angles_calibrated: ...
//!   xy_plane: [...]
//!   xyz_space: [...]
//! file_type_version: 1
//! ```
//!
//! Mapping to [`Session`]: samples in the order origin, x_axis, xy_plane,
//! xyz_space, verification (recording order inside each list), roles
//! [`SampleRole::Origin`] … [`SampleRole::Verification`]; `sensor_positions`
//! → [`DeckGeometry`] (default deck when absent). Tags are checked when
//! present but not required (a hand-written file without tags reads too).
//! Missing lists are empty; `origin: null` means no origin sample. `time_s`
//! is not stored by cflib and therefore lost on writing.
//!
//! Writing produces PyYAML's layout with cflib's tags. cflib has exactly one
//! origin slot: a session with more than one origin sample cannot be written.

use std::collections::BTreeMap;

use lhgeo_geometry::{BsVectors, DeckGeometry, Lh1Angles, Sample, SampleRole, Session};
use nalgebra::Point3;
use serde_yaml_ng::Value;

use crate::error::FormatError;
use crate::yaml::{self, Node};

/// The only `file_type_version` cflib 0.1.34 reads and writes.
pub const SESSION_FILE_TYPE_VERSION: u64 = 1;

const ROLE_KEYS: [(&str, SampleRole); 4] = [
    ("x_axis", SampleRole::XAxis),
    ("xy_plane", SampleRole::XyPlane),
    ("xyz_space", SampleRole::Space),
    ("verification", SampleRole::Verification),
];

fn check_tag(v: &Value, expected: &'static str, field: &str) -> Result<(), FormatError> {
    match yaml::tag_of(v) {
        Some(t) if t != expected => Err(FormatError::invalid(field, tag_expectation(expected), format!("tag !{t}"))),
        _ => Ok(()),
    }
}

fn tag_expectation(tag: &'static str) -> &'static str {
    match tag {
        "LhGeoInputContainerData" => "tag !LhGeoInputContainerData",
        "LhCfPoseSample" => "tag !LhCfPoseSample",
        _ => "tag !LighthouseBsVectors",
    }
}

fn parse_vectors(v: &Value, field: &str) -> Result<BsVectors, FormatError> {
    check_tag(v, "LighthouseBsVectors", field)?;
    let items = yaml::as_seq_n(v, 4, field, "4 sensors of [horizontal, vertical]")?;
    let mut out = [Lh1Angles { horizontal: 0.0, vertical: 0.0 }; 4];
    for (i, it) in items.iter().enumerate() {
        let fi = format!("{field}[{i}]");
        // cflib writes a pair; a single `!LighthouseBsVector {lh_v1_angles: [h, v]}` is accepted too.
        let pair_v = match yaml::untag(it) {
            Value::Mapping(m) => {
                let f2 = format!("{fi}.lh_v1_angles");
                (yaml::get(m, "lh_v1_angles").ok_or_else(|| FormatError::missing(&f2))?, f2)
            }
            _ => (it, fi),
        };
        let pair = yaml::as_seq_n(pair_v.0, 2, &pair_v.1, "[horizontal, vertical]")?;
        out[i] = Lh1Angles {
            horizontal: yaml::as_f64(&pair[0], &format!("{}[0]", pair_v.1))?,
            vertical: yaml::as_f64(&pair[1], &format!("{}[1]", pair_v.1))?,
        };
    }
    Ok(BsVectors(out))
}

fn parse_sample(v: &Value, role: SampleRole, field: &str) -> Result<Sample, FormatError> {
    check_tag(v, "LhCfPoseSample", field)?;
    let m = yaml::as_map(v, field)?;
    let fa = format!("{field}.angles_calibrated");
    let mut angles = BTreeMap::new();
    match yaml::get(m, "angles_calibrated") {
        None => return Err(FormatError::missing(fa)),
        Some(a) if a.is_null() => {}
        Some(a) => {
            for (k, vv) in yaml::as_map(a, &fa)? {
                let fk = format!("{fa}.{}", yaml::key_name(k));
                let id = yaml::as_bs_id(k, &fk)?;
                angles.insert(id, parse_vectors(vv, &fk)?);
            }
        }
    }
    Ok(Sample { role, angles, time_s: None, observations: Vec::new() })
}

/// Parse a cflib session YAML.
pub fn parse_session_yaml(text: &str) -> Result<Session, FormatError> {
    let doc = yaml::parse(text)?;
    let top = yaml::as_map(&doc, "(top level)")?;
    let version = yaml::get(top, "file_type_version").ok_or_else(|| FormatError::missing("file_type_version"))?;
    match yaml::untag(version) {
        Value::Number(n) if n.as_u64() == Some(SESSION_FILE_TYPE_VERSION) => {}
        other => {
            return Err(FormatError::UnsupportedVersion {
                format: "cflib session",
                found: match other {
                    Value::Number(n) => n.to_string(),
                    Value::String(s) => s.clone(),
                    v => yaml::describe(v),
                },
                supported: "1",
                line: None,
            })
        }
    }
    let data_v = yaml::get(top, "data").ok_or_else(|| FormatError::missing("data"))?;
    check_tag(data_v, "LhGeoInputContainerData", "data")?;
    let data = yaml::as_map(data_v, "data")?;

    let deck = match yaml::get(data, "sensor_positions").filter(|v| !v.is_null()) {
        None => DeckGeometry::default(),
        Some(sp) => {
            let rows = yaml::as_seq_n(sp, 4, "data.sensor_positions", "4 sensor positions [x, y, z]")?;
            let mut sensors = [Point3::origin(); 4];
            for (i, r) in rows.iter().enumerate() {
                let f = format!("data.sensor_positions[{i}]");
                let xyz = yaml::as_seq_n(r, 3, &f, "[x, y, z]")?;
                let c = |j: usize| yaml::as_f64(&xyz[j], &format!("{f}[{j}]"));
                sensors[i] = Point3::new(c(0)?, c(1)?, c(2)?);
            }
            DeckGeometry { sensors }
        }
    };

    let mut samples = Vec::new();
    if let Some(o) = yaml::get(data, "origin").filter(|v| !v.is_null()) {
        samples.push(parse_sample(o, SampleRole::Origin, "data.origin")?);
    }
    for (key, role) in ROLE_KEYS {
        let f = format!("data.{key}");
        if let Some(list) = yaml::get(data, key).filter(|v| !v.is_null()) {
            for (i, s) in yaml::as_seq(list, &f)?.iter().enumerate() {
                samples.push(parse_sample(s, role, &format!("{f}[{i}]"))?);
            }
        }
    }
    Ok(Session { deck, samples })
}

fn sample_node(s: &Sample) -> Node {
    let angles = s
        .angles
        .iter()
        .map(|(id, v)| {
            let pairs = v.0.iter().map(|a| Node::floats(&[a.horizontal, a.vertical])).collect();
            (id.to_string(), Node::Tagged("LighthouseBsVectors", Box::new(Node::Seq(pairs))))
        })
        .collect();
    Node::Tagged("LhCfPoseSample", Box::new(Node::Map(vec![("angles_calibrated".into(), Node::Map(angles))])))
}

/// Write a session as cflib's session YAML (fails if it has several origin samples).
pub fn write_session_yaml(session: &Session) -> Result<String, FormatError> {
    let origins: Vec<&Sample> = session.samples.iter().filter(|s| s.role == SampleRole::Origin).collect();
    if origins.len() > 1 {
        return Err(FormatError::Unrepresentable {
            format: "cflib session YAML",
            reason: format!("{} origin samples, cflib stores exactly one", origins.len()),
        });
    }
    let list =
        |role: SampleRole| Node::Seq(session.samples.iter().filter(|s| s.role == role).map(sample_node).collect());
    let sensors = Node::Seq(session.deck.sensors.iter().map(|p| Node::floats(&[p.x, p.y, p.z])).collect());
    let data = Node::Map(vec![
        ("origin".into(), origins.first().map_or(Node::Scalar("null".into()), |s| sample_node(s))),
        ("sensor_positions".into(), sensors),
        ("verification".into(), list(SampleRole::Verification)),
        ("x_axis".into(), list(SampleRole::XAxis)),
        ("xy_plane".into(), list(SampleRole::XyPlane)),
        ("xyz_space".into(), list(SampleRole::Space)),
    ]);
    Ok(yaml::emit(&[
        ("data".into(), Node::Tagged("LhGeoInputContainerData", Box::new(data))),
        ("file_type_version".into(), Node::Scalar(SESSION_FILE_TYPE_VERSION.to_string())),
    ]))
}
