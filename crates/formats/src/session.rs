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

use crate::error::FormatError;
use crate::yaml::{self, Ev, Item, Keys, Kind, Node, Reader};
use lhgeo_geometry::{BsVectors, DeckGeometry, Lh1Angles, Sample, SampleRole, Session};
use nalgebra::Point3;

/// The only `file_type_version` cflib 0.1.34 reads and writes.
pub const SESSION_FILE_TYPE_VERSION: u64 = 1;

const ROLE_KEYS: [(&str, SampleRole); 4] = [
    ("x_axis", SampleRole::XAxis),
    ("xy_plane", SampleRole::XyPlane),
    ("xyz_space", SampleRole::Space),
    ("verification", SampleRole::Verification),
];

fn check_tag(v: &Item<'_>, expected: &'static str, field: &dyn Fn() -> String) -> Result<(), FormatError> {
    if v.tag_is_absent_or(expected) {
        return Ok(());
    }
    let t = v.tag_name().unwrap_or_default();
    Err(FormatError::invalid(field(), tag_expectation(expected), format!("tag !{t}")))
}

fn tag_expectation(tag: &'static str) -> &'static str {
    match tag {
        "LhGeoInputContainerData" => "tag !LhGeoInputContainerData",
        "LhCfPoseSample" => "tag !LhCfPoseSample",
        _ => "tag !LighthouseBsVectors",
    }
}

fn skip_value(r: &mut Reader<'_>) -> Result<(), FormatError> {
    let x = r.next()?;
    r.skip(&x)
}

fn read_vectors<'a>(r: &mut Reader<'a>, v: Item<'a>, field: &dyn Fn() -> String) -> Result<BsVectors, FormatError> {
    check_tag(&v, "LighthouseBsVectors", field)?;
    let pairs = r.list_n::<[f64; 2], 4>(v, field, "4 sensors of [horizontal, vertical]", |r, it, i| {
        // cflib writes a pair; a single `!LighthouseBsVector {lh_v1_angles: [h, v]}` is accepted too.
        if it.is_map() {
            let f2 = || format!("{}[{i}].lh_v1_angles", field());
            let mut pair = None;
            let mut keys = Keys::default();
            while let Some(k) = r.key(&mut keys, &|| format!("{}[{i}]", field()))? {
                if k.as_str() == Some("lh_v1_angles") {
                    pair = Some(r.value(|r, p| read_pair(r, p, &f2))?);
                } else {
                    skip_value(r)?;
                }
            }
            pair.ok_or_else(|| FormatError::missing(f2()))?
        } else {
            read_pair(r, it, &|| format!("{}[{i}]", field()))
        }
    })?;
    Ok(BsVectors(pairs.map(|[horizontal, vertical]| Lh1Angles { horizontal, vertical })))
}

fn read_pair<'a>(r: &mut Reader<'a>, p: Item<'a>, field: &dyn Fn() -> String) -> Result<[f64; 2], FormatError> {
    r.list_n::<f64, 2>(p, field, "[horizontal, vertical]", |r, x, j| r.number(x, &|| format!("{}[{j}]", field())))
}

fn read_sample<'a>(
    r: &mut Reader<'a>,
    v: Item<'a>,
    role: SampleRole,
    field: &dyn Fn() -> String,
) -> Result<Sample, FormatError> {
    check_tag(&v, "LhCfPoseSample", field)?;
    if !v.is_map() {
        return Err(FormatError::invalid(field(), "a mapping", r.describe(v)?));
    }
    let mut angles = None;
    let mut keys = Keys::default();
    while let Some(k) = r.key(&mut keys, field)? {
        if k.as_str() != Some("angles_calibrated") {
            skip_value(r)?;
            continue;
        }
        let a = r.next()?;
        let mut map = BTreeMap::new();
        if !a.is_null() {
            // Field paths are made only for messages (they would cost more than the numbers).
            let fa = || format!("{}.angles_calibrated", field());
            if !a.is_map() {
                return Err(FormatError::invalid(fa(), "a mapping", r.describe(a)?));
            }
            let mut ids = Keys::default();
            while let Some(k) = r.key(&mut ids, &fa)? {
                let fk = || format!("{}.{}", fa(), yaml::key_name(&k));
                let id = yaml::bs_id(&k, &fk)?;
                let vv = r.next()?;
                map.insert(id, read_vectors(r, vv, &fk)?);
            }
        }
        angles = Some(map);
    }
    let angles = angles.ok_or_else(|| FormatError::missing(format!("{}.angles_calibrated", field())))?;
    Ok(Sample { role, angles, time_s: None, observations: Vec::new() })
}

/// `data.sensor_positions`: 4 rows `[x, y, z]`.
fn read_deck<'a>(r: &mut Reader<'a>, sp: Item<'a>) -> Result<DeckGeometry, FormatError> {
    if sp.is_null() {
        return Ok(DeckGeometry::default());
    }
    let f = "data.sensor_positions";
    let rows = r.list_n::<[f64; 3], 4>(sp, &|| f.into(), "4 sensor positions [x, y, z]", |r, row, i| {
        r.list_n::<f64, 3>(row, &|| format!("{f}[{i}]"), "[x, y, z]", |r, x, j| {
            r.number(x, &|| format!("{f}[{i}][{j}]"))
        })
    })?;
    Ok(DeckGeometry { sensors: rows.map(|[x, y, z]| Point3::new(x, y, z)) })
}

/// A list of samples of one role (null: none).
fn read_list<'a>(r: &mut Reader<'a>, list: Item<'a>, key: &str, role: SampleRole) -> Result<Vec<Sample>, FormatError> {
    let mut out = Vec::new();
    if list.is_null() {
        return Ok(out);
    }
    if !matches!(list.ev, Ev::SeqStart) {
        return Err(FormatError::invalid(format!("data.{key}"), "a list", r.describe(list)?));
    }
    loop {
        let s = r.next()?;
        if matches!(s.ev, Ev::SeqEnd) {
            return Ok(out);
        }
        let i = out.len();
        out.push(read_sample(r, s, role, &|| format!("data.{key}[{i}]"))?);
    }
}

type Field<T> = Option<Result<T, FormatError>>;

/// What `data` holds, each part as read (problems are reported in a fixed
/// order once the whole mapping is read).
#[derive(Default)]
struct Data {
    deck: Field<DeckGeometry>,
    origin: Field<Option<Sample>>,
    lists: [Field<Vec<Sample>>; 4],
}

fn read_data<'a>(r: &mut Reader<'a>, d: Item<'a>) -> Result<Data, FormatError> {
    check_tag(&d, "LhGeoInputContainerData", &|| "data".into())?;
    if !d.is_map() {
        return Err(FormatError::invalid("data", "a mapping", r.describe(d)?));
    }
    let mut data = Data::default();
    let mut keys = Keys::default();
    while let Some(k) = r.key(&mut keys, &|| "data".into())? {
        let name = k.as_str().unwrap_or("");
        if name == "sensor_positions" {
            data.deck = Some(r.value(read_deck)?);
        } else if name == "origin" {
            data.origin = Some(r.value(|r, o| {
                if o.is_null() {
                    return Ok(None);
                }
                read_sample(r, o, SampleRole::Origin, &|| "data.origin".into()).map(Some)
            })?);
        } else if let Some(j) = ROLE_KEYS.iter().position(|(key, _)| *key == name) {
            let (key, role) = ROLE_KEYS[j];
            data.lists[j] = Some(r.value(|r, l| read_list(r, l, key, role))?);
        } else {
            skip_value(r)?;
        }
    }
    Ok(data)
}

/// Parse a cflib session YAML.
pub fn parse_session_yaml(text: &str) -> Result<Session, FormatError> {
    yaml::read(text, |r, top| {
        if !top.is_map() {
            return Err(FormatError::invalid("(top level)", "a mapping", r.describe(top)?));
        }
        let (mut version, mut data) = (None, None);
        let mut keys = Keys::default();
        while let Some(k) = r.key(&mut keys, &|| "(top level)".into())? {
            match k.as_str().unwrap_or("") {
                "file_type_version" => {
                    version = Some(r.value(|r, v| {
                        let found = match &v.ev {
                            Ev::Scalar { text, kind: Kind::Int } if yaml::parse_int(text) == Some(1) => return Ok(()),
                            Ev::Scalar { text, kind: Kind::Int | Kind::Float(_) | Kind::Str } => text.to_string(),
                            _ => r.describe(v)?,
                        };
                        Err(FormatError::UnsupportedVersion {
                            format: "cflib session",
                            found,
                            supported: "1",
                            line: None,
                        })
                    })?)
                }
                "data" => data = Some(r.value(read_data)?),
                _ => skip_value(r)?,
            }
        }
        version.ok_or_else(|| FormatError::missing("file_type_version"))??;
        let data = data.ok_or_else(|| FormatError::missing("data"))??;
        let deck = data.deck.transpose()?.unwrap_or_default();
        let mut samples = Vec::new();
        if let Some(o) = data.origin.transpose()?.flatten() {
            samples.push(o);
        }
        for list in data.lists {
            samples.extend(list.transpose()?.unwrap_or_default());
        }
        Ok(Session { deck, samples })
    })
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
