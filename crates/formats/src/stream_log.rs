//! The **lhgeo stream log**: what the app records from the radio — every
//! decoded angle-stream packet with its receive time, plus the sample
//! boundaries and roles the user set. Self-describing, versioned, line
//! oriented (JSON Lines, UTF-8, `\n`), so the app can append as it records.
//! The full description is in `docs/stream-log.md` (included below).
#![doc = include_str!("../docs/stream-log.md")]

use std::collections::{BTreeMap, BTreeSet};

use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{
    BsId, BsVectors, Calibration, DeckGeometry, Lh1Angles, SampleRole, Session, SystemType, MAX_BASE_STATIONS,
};
use nalgebra::Point3;
use serde::Serialize;
use serde_json::{Map, Value};

use crate::error::{check_input_size, FormatError};
use crate::grouping::{average_static, group_moving, is_static_role, AnglePacket, GroupingOptions, MatchedGroup};

/// Value of the header's `format` field.
pub const STREAM_LOG_FORMAT: &str = "lhgeo-stream-log";
/// The version this crate writes and reads.
pub const STREAM_LOG_VERSION: u64 = 1;

/// Bound on the packets of all marks together in [`StreamLog::to_session`],
/// as a multiple of the log's packets: marks of a recording do not overlap
/// (1×); 8× leaves room for marks drawn over each other by hand.
pub const MAX_GROUPED_PACKETS_PER_PACKET: usize = 8;

/// Packets per base station written per sample by [`StreamLog::from_session`].
pub const SYNTHETIC_COPIES: usize = 3;

/// The header (first line) of a stream log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamLogHeader {
    /// When recording started (free text, RFC 3339 recommended).
    pub created: Option<String>,
    /// Where the packets came from (free text, e.g. a radio URI).
    pub source: Option<String>,
    /// `lighthouse.systemType` of the Crazyflie while recording, if known.
    pub system_type: Option<SystemType>,
    /// Deck sensor positions.
    pub deck: DeckGeometry,
    /// LH2 calibrations the angles were calibrated with, when the recording
    /// knows them (raw imports). With them the raw angles, and so when each
    /// sweep crossed each sensor, follow exactly from the calibrated ones:
    /// [`StreamLog::to_session`] then times every sweep
    /// (crate::raw::add_lh2_sweep_offsets).
    pub calibrations: BTreeMap<BsId, Calibration>,
}

/// A sample boundary the user set: packets received in `start_s..=end_s`
/// make up a sample (static roles) or samples (moving roles).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleMark {
    /// Id for later `sample-removed` records, if the app assigns ids.
    pub id: Option<u64>,
    /// Role of the sample(s).
    pub role: SampleRole,
    /// First receive time, s.
    pub start_s: f64,
    /// Last receive time, s.
    pub end_s: f64,
}

/// One record (line after the header).
#[derive(Clone, Debug, PartialEq)]
pub enum StreamRecord {
    /// An angle-stream packet (type 10, or type 12 when `matched` is set).
    Angles(AnglePacket),
    /// A sample boundary.
    Sample(SampleMark),
    /// The user removed the sample mark with this id.
    SampleRemoved {
        /// Id of the removed mark.
        id: u64,
    },
}

/// A whole stream log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamLog {
    /// The header.
    pub header: StreamLogHeader,
    /// Records in file order.
    pub records: Vec<StreamRecord>,
    /// Records of unknown `kind` skipped when reading (forward compatibility).
    pub skipped_records: usize,
}

/// What became of one sample mark in [`StreamLog::to_session`].
#[derive(Clone, Debug, PartialEq)]
pub struct MarkReport {
    /// The mark.
    pub mark: SampleMark,
    /// Packets inside its time range.
    pub packets: usize,
    /// Samples produced.
    pub samples: usize,
    /// Why no sample came out, if none did.
    pub problem: Option<String>,
}

fn role_name(role: SampleRole) -> &'static str {
    match role {
        SampleRole::Origin => "origin",
        SampleRole::XAxis => "x-axis",
        SampleRole::XyPlane => "xy-plane",
        SampleRole::Space => "space",
        SampleRole::Verification => "verification",
    }
}

fn role_of(name: &str) -> Option<SampleRole> {
    Some(match name {
        "origin" => SampleRole::Origin,
        "x-axis" | "x_axis" => SampleRole::XAxis,
        "xy-plane" | "xy_plane" => SampleRole::XyPlane,
        "space" | "xyz-space" | "xyz_space" => SampleRole::Space,
        "verification" => SampleRole::Verification,
        _ => return None,
    })
}

fn jerr(line: usize, message: impl Into<String>) -> FormatError {
    FormatError::Json { line, message: message.into() }
}

fn field<'a>(m: &'a Map<String, Value>, key: &str, line: usize) -> Result<&'a Value, FormatError> {
    m.get(key).ok_or_else(|| FormatError::MissingField { field: key.to_string(), line: Some(line) })
}

fn invalid(key: &str, expected: &'static str, v: &Value, line: usize) -> FormatError {
    let mut found = v.to_string();
    if found.len() > 40 {
        found = found.chars().take(40).collect::<String>() + "…";
    }
    FormatError::InvalidField { field: key.to_string(), expected, found, line: Some(line) }
}

fn finite_f64(m: &Map<String, Value>, key: &str, line: usize) -> Result<f64, FormatError> {
    let v = field(m, key, line)?;
    v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| invalid(key, "a finite number", v, line))
}

/// An integer `0..=max`, compared at full width (JSON integers beyond
/// 64 bits, negative ones and fractions are refused, never narrowed).
fn uint(m: &Map<String, Value>, key: &str, max: u64, expected: &'static str, line: usize) -> Result<u64, FormatError> {
    let v = field(m, key, line)?;
    v.as_u64().filter(|&x| x <= max).ok_or_else(|| invalid(key, expected, v, line))
}

/// Four angles; `null` stands for a non-finite value.
fn angles4(m: &Map<String, Value>, key: &str, line: usize) -> Result<[f64; 4], FormatError> {
    let v = field(m, key, line)?;
    let a = v.as_array().filter(|a| a.len() == 4).ok_or_else(|| invalid(key, "a list of 4 numbers", v, line))?;
    let mut out = [0.0; 4];
    for (i, x) in a.iter().enumerate() {
        out[i] = match x {
            Value::Null => f64::NAN,
            x => x.as_f64().ok_or_else(|| invalid(key, "a list of 4 numbers", v, line))?,
        };
    }
    Ok(out)
}

fn parse_header(v: &Value, line: usize) -> Result<StreamLogHeader, FormatError> {
    let m = v.as_object().ok_or_else(|| jerr(line, "header is not a JSON object"))?;
    match m.get("format").and_then(Value::as_str) {
        Some(STREAM_LOG_FORMAT) => {}
        other => {
            return Err(FormatError::WrongFileType {
                format: "lhgeo stream log",
                field: "format",
                expected: STREAM_LOG_FORMAT,
                found: other.unwrap_or("(missing)").to_string(),
                line: Some(line),
            })
        }
    }
    let version = field(m, "version", line)?;
    if version.as_u64() != Some(STREAM_LOG_VERSION) {
        return Err(FormatError::UnsupportedVersion {
            format: "lhgeo stream log",
            found: version.to_string(),
            supported: "1",
            line: Some(line),
        });
    }
    let text = |k: &str| m.get(k).and_then(Value::as_str).map(str::to_string);
    let system_type = match m.get("system_type") {
        None | Some(Value::Null) => None,
        Some(v) => match v.as_u64() {
            Some(1) => Some(SystemType::Lh1),
            Some(2) => Some(SystemType::Lh2),
            _ => return Err(invalid("system_type", "1 (LH1) or 2 (LH2)", v, line)),
        },
    };
    let deck = match m.get("deck") {
        None | Some(Value::Null) => DeckGeometry::default(),
        Some(v) => {
            let rows = v
                .as_array()
                .filter(|a| a.len() == 4)
                .ok_or_else(|| invalid("deck", "4 sensor positions [x, y, z]", v, line))?;
            let mut sensors = [Point3::origin(); 4];
            for (i, r) in rows.iter().enumerate() {
                let xyz: Vec<f64> = r
                    .as_array()
                    .filter(|a| a.len() == 3)
                    .map(|a| a.iter().filter_map(Value::as_f64).filter(|x| x.is_finite()).collect())
                    .unwrap_or_default();
                if xyz.len() != 3 {
                    return Err(invalid("deck", "4 sensor positions [x, y, z]", v, line));
                }
                sensors[i] = Point3::new(xyz[0], xyz[1], xyz[2]);
            }
            DeckGeometry { sensors }
        }
    };
    let calibrations = match m.get("calibs") {
        None | Some(Value::Null) => BTreeMap::new(),
        Some(v) => {
            let c: BTreeMap<BsId, Calibration> = serde_json::from_value(v.clone())
                .map_err(|_| invalid("calibs", "calibrations by base-station id 0..=15", v, line))?;
            if c.keys().any(|b| usize::from(*b) >= MAX_BASE_STATIONS) {
                return Err(invalid("calibs", "calibrations by base-station id 0..=15", v, line));
            }
            c
        }
    };
    Ok(StreamLogHeader { created: text("created"), source: text("source"), system_type, deck, calibrations })
}

/// Parse one record line; `Ok(None)` for an unknown `kind`.
fn parse_record(v: &Value, line: usize) -> Result<Option<StreamRecord>, FormatError> {
    let m = v.as_object().ok_or_else(|| jerr(line, "record is not a JSON object"))?;
    let kind = field(m, "kind", line)?;
    let kind = kind.as_str().ok_or_else(|| invalid("kind", "a string", kind, line))?;
    Ok(Some(match kind {
        "angles" => {
            let bs = uint(m, "bs", MAX_BASE_STATIONS as u64 - 1, "a base-station id (integer 0..=15)", line)? as BsId;
            let time_s = finite_f64(m, "t", line)?;
            let h = angles4(m, "h", line)?;
            let vv = angles4(m, "v", line)?;
            let angles = BsVectors([0, 1, 2, 3].map(|i| Lh1Angles { horizontal: h[i], vertical: vv[i] }));
            let ty = uint(m, "type", 255, "10 (angle stream) or 12 (matched stream)", line)?;
            let matched = match ty {
                10 => None,
                12 => Some(MatchedGroup {
                    id: uint(m, "group", 15, "a group id (integer 0..=15)", line)? as u8,
                    count: uint(m, "count", 15, "a group size (integer 0..=15)", line)? as u8,
                }),
                _ => {
                    return Err(invalid(
                        "type",
                        "10 (angle stream) or 12 (matched stream)",
                        m.get("type").unwrap_or(&Value::Null),
                        line,
                    ))
                }
            };
            StreamRecord::Angles(AnglePacket { time_s, bs, angles, matched })
        }
        "sample" => {
            let rv = field(m, "role", line)?;
            let role = rv
                .as_str()
                .and_then(role_of)
                .ok_or_else(|| invalid("role", "origin, x-axis, xy-plane, space or verification", rv, line))?;
            let start_s = finite_f64(m, "start", line)?;
            let end_s = finite_f64(m, "end", line)?;
            if end_s < start_s {
                return Err(invalid("end", "a time not before `start`", m.get("end").unwrap_or(&Value::Null), line));
            }
            let id = match m.get("id") {
                None | Some(Value::Null) => None,
                Some(v) => Some(v.as_u64().ok_or_else(|| invalid("id", "a non-negative integer", v, line))?),
            };
            StreamRecord::Sample(SampleMark { id, role, start_s, end_s })
        }
        "sample-removed" => {
            StreamRecord::SampleRemoved { id: uint(m, "id", u64::MAX, "a non-negative integer", line)? }
        }
        _ => return Ok(None),
    }))
}

/// A line as a generic JSON value, after refusing duplicate keys anywhere in it.
fn checked_value(t: &str, line: usize) -> Result<Value, FormatError> {
    let json_err = |e: serde_json::Error| jerr(line, format!("invalid JSON: {e}"));
    let checked: fast::Checked = serde_json::from_str(t).map_err(json_err)?;
    if let Some((key, field)) = checked.duplicate {
        return Err(FormatError::DuplicateKey { key, field, line: Some(line), first_line: Some(line) });
    }
    serde_json::from_str(t).map_err(json_err)
}

/// Reading a record line without a generic value: the known fields typed,
/// others skipped, every key of every object checked for duplicates. A line
/// this path cannot take as it is (any error, or a value out of range) is
/// read again through [`checked_value`] and [`parse_record`], which accept
/// exactly the same records and give the message; so both paths agree and
/// only the rare bad line pays twice.
mod fast {
    use std::borrow::Cow;
    use std::fmt;

    use lhgeo_geometry::{BsVectors, Lh1Angles, MAX_BASE_STATIONS};
    use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};

    use super::{checked_value, parse_record, role_of, AnglePacket, MatchedGroup, SampleMark, StreamRecord};
    use crate::error::FormatError;

    /// A string, borrowed from the line when it has no escapes.
    struct Str<'a>(Cow<'a, str>);

    impl<'de> Deserialize<'de> for Str<'de> {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> Visitor<'de> for V {
                type Value = Str<'de>;
                fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                    f.write_str("a string")
                }
                fn visit_borrowed_str<E: de::Error>(self, v: &'de str) -> Result<Self::Value, E> {
                    Ok(Str(Cow::Borrowed(v)))
                }
                fn visit_str<E: de::Error>(self, v: &str) -> Result<Self::Value, E> {
                    Ok(Str(Cow::Owned(v.to_string())))
                }
            }
            d.deserialize_str(V)
        }
    }

    /// Any JSON value, kept only as the first duplicate key found in it
    /// (the key and the object's own key, or `(record)` at the top).
    #[derive(Default)]
    pub(super) struct Checked {
        pub(super) duplicate: Option<(String, String)>,
    }

    impl<'de> Deserialize<'de> for Checked {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            d.deserialize_any(CheckedVisitor("(record)"))
        }
    }

    struct CheckedVisitor<'k>(&'k str);

    impl<'de> Visitor<'de> for CheckedVisitor<'_> {
        type Value = Checked;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("any JSON value")
        }
        fn visit_bool<E>(self, _: bool) -> Result<Checked, E> {
            Ok(Checked::default())
        }
        fn visit_i64<E>(self, _: i64) -> Result<Checked, E> {
            Ok(Checked::default())
        }
        fn visit_u64<E>(self, _: u64) -> Result<Checked, E> {
            Ok(Checked::default())
        }
        fn visit_f64<E>(self, _: f64) -> Result<Checked, E> {
            Ok(Checked::default())
        }
        fn visit_str<E>(self, _: &str) -> Result<Checked, E> {
            Ok(Checked::default())
        }
        fn visit_unit<E>(self) -> Result<Checked, E> {
            Ok(Checked::default())
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Checked, A::Error> {
            let mut out = Checked::default();
            while let Some(c) = seq.next_element_seed(Nested(self.0))? {
                out.duplicate = out.duplicate.or(c.duplicate);
            }
            Ok(out)
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Checked, A::Error> {
            let mut out = Checked::default();
            let mut seen: Vec<Str<'de>> = Vec::new();
            while let Some(k) = map.next_key::<Str<'de>>()? {
                let c = map.next_value_seed(Nested(&k.0))?;
                if out.duplicate.is_none() {
                    if seen.iter().any(|s| s.0 == k.0) {
                        out.duplicate = Some((k.0.to_string(), self.0.to_string()));
                    } else {
                        out.duplicate = c.duplicate;
                    }
                }
                // Objects of our records have a handful of keys; a hostile one
                // with many is still bounded by the line's length.
                seen.push(k);
            }
            Ok(out)
        }
    }

    struct Nested<'k>(&'k str);

    impl<'de> de::DeserializeSeed<'de> for Nested<'_> {
        type Value = Checked;
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Checked, D::Error> {
            d.deserialize_any(CheckedVisitor(self.0))
        }
    }

    /// The known fields of any record kind.
    #[derive(Default)]
    struct Fields<'a> {
        kind: Option<Str<'a>>,
        t: Option<f64>,
        ty: Option<u64>,
        bs: Option<u64>,
        group: Option<u64>,
        count: Option<u64>,
        h: Option<[Option<f64>; 4]>,
        v: Option<[Option<f64>; 4]>,
        role: Option<Str<'a>>,
        start: Option<f64>,
        end: Option<f64>,
        id: Option<Option<u64>>,
        duplicate: Option<(String, String)>,
    }

    impl<'de> Deserialize<'de> for Fields<'de> {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> Visitor<'de> for V {
                type Value = Fields<'de>;
                fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                    f.write_str("a record object")
                }
                fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Fields<'de>, A::Error> {
                    let mut f = Fields::default();
                    let mut seen: [bool; 12] = [false; 12];
                    let mut others: Vec<Str<'de>> = Vec::new();
                    while let Some(k) = map.next_key::<Str<'de>>()? {
                        let slot = match k.0.as_ref() {
                            "kind" => 0,
                            "t" => 1,
                            "type" => 2,
                            "bs" => 3,
                            "group" => 4,
                            "count" => 5,
                            "h" => 6,
                            "v" => 7,
                            "role" => 8,
                            "start" => 9,
                            "end" => 10,
                            "id" => 11,
                            _ => {
                                let c = map.next_value_seed(Nested(&k.0))?;
                                if f.duplicate.is_none() {
                                    if others.iter().any(|o| o.0 == k.0) {
                                        f.duplicate = Some((k.0.to_string(), "(record)".into()));
                                    } else {
                                        f.duplicate = c.duplicate;
                                    }
                                }
                                others.push(k);
                                continue;
                            }
                        };
                        if seen[slot] {
                            if f.duplicate.is_none() {
                                f.duplicate = Some((k.0.to_string(), "(record)".into()));
                            }
                            // read as the generic path would (a bad number is still a JSON error)
                            map.next_value_seed(Nested(&k.0))?;
                            continue;
                        }
                        seen[slot] = true;
                        match slot {
                            0 => f.kind = Some(map.next_value()?),
                            1 => f.t = Some(map.next_value()?),
                            2 => f.ty = Some(map.next_value()?),
                            3 => f.bs = Some(map.next_value()?),
                            4 => f.group = Some(map.next_value()?),
                            5 => f.count = Some(map.next_value()?),
                            6 => f.h = Some(map.next_value()?),
                            7 => f.v = Some(map.next_value()?),
                            8 => f.role = Some(map.next_value()?),
                            9 => f.start = Some(map.next_value()?),
                            10 => f.end = Some(map.next_value()?),
                            _ => f.id = Some(map.next_value()?),
                        }
                    }
                    Ok(f)
                }
            }
            d.deserialize_map(V)
        }
    }

    /// The record of `f` if it is a valid one; None sends the line to the
    /// generic path (which then reports what is wrong).
    fn record_of(f: &Fields<'_>) -> Option<Option<StreamRecord>> {
        let finite = |x: Option<f64>| x.filter(|x| x.is_finite());
        let angle = |a: Option<f64>| a.unwrap_or(f64::NAN);
        Some(Some(match f.kind.as_ref()?.0.as_ref() {
            "angles" => {
                let bs = f.bs.filter(|&b| b < MAX_BASE_STATIONS as u64)? as u8;
                let time_s = finite(f.t)?;
                let (h, v) = (f.h?, f.v?);
                let angles =
                    BsVectors([0, 1, 2, 3].map(|i| Lh1Angles { horizontal: angle(h[i]), vertical: angle(v[i]) }));
                let matched = match f.ty? {
                    10 => None,
                    12 => Some(MatchedGroup {
                        id: f.group.filter(|&g| g <= 15)? as u8,
                        count: f.count.filter(|&c| c <= 15)? as u8,
                    }),
                    _ => return None,
                };
                StreamRecord::Angles(AnglePacket { time_s, bs, angles, matched })
            }
            "sample" => {
                let role = role_of(&f.role.as_ref()?.0)?;
                let (start_s, end_s) = (finite(f.start)?, finite(f.end)?);
                if end_s < start_s {
                    return None;
                }
                StreamRecord::Sample(SampleMark { id: f.id.flatten(), role, start_s, end_s })
            }
            "sample-removed" => StreamRecord::SampleRemoved { id: f.id.flatten()? },
            _ => return Some(None),
        }))
    }

    /// One record line; `Ok(None)` for an unknown `kind`.
    pub(super) fn record(t: &str, line: usize) -> Result<Option<StreamRecord>, FormatError> {
        if let Ok(f) = serde_json::from_str::<Fields<'_>>(t) {
            if let Some((key, field)) = f.duplicate {
                return Err(FormatError::DuplicateKey { key, field, line: Some(line), first_line: Some(line) });
            }
            if let Some(r) = record_of(&f) {
                return Ok(r);
            }
        }
        parse_record(&checked_value(t, line)?, line)
    }
}

/// `Some(x)` for finite numbers; `None` is written as `null`, read back as NaN.
fn num(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

// Writing goes through structs so that the key order is fixed (format first).
#[derive(Serialize)]
struct HeaderOut<'a> {
    format: &'static str,
    version: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    created: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    source: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    system_type: Option<u8>,
    deck: [[Option<f64>; 3]; 4],
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    calibs: &'a BTreeMap<BsId, Calibration>,
}

#[derive(Serialize)]
struct AnglesOut {
    kind: &'static str,
    t: Option<f64>,
    #[serde(rename = "type")]
    ty: u8,
    bs: BsId,
    #[serde(skip_serializing_if = "Option::is_none")]
    group: Option<u8>,
    #[serde(skip_serializing_if = "Option::is_none")]
    count: Option<u8>,
    h: [Option<f64>; 4],
    v: [Option<f64>; 4],
}

#[derive(Serialize)]
struct SampleOut {
    kind: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    id: Option<u64>,
    role: &'static str,
    start: Option<f64>,
    end: Option<f64>,
}

#[derive(Serialize)]
struct RemovedOut {
    kind: &'static str,
    id: u64,
}

fn to_line<T: Serialize>(v: &T) -> String {
    // Serialising these plain structs cannot fail.
    serde_json::to_string(v).unwrap_or_default()
}

/// The header line (without the trailing newline).
pub fn header_line(h: &StreamLogHeader) -> String {
    to_line(&HeaderOut {
        format: STREAM_LOG_FORMAT,
        version: STREAM_LOG_VERSION,
        created: h.created.as_deref(),
        source: h.source.as_deref(),
        system_type: h.system_type.map(|t| if t == SystemType::Lh1 { 1 } else { 2 }),
        deck: h.deck.sensors.map(|p| [num(p.x), num(p.y), num(p.z)]),
        calibs: &h.calibrations,
    })
}

/// One record line (without the trailing newline).
pub fn record_line(r: &StreamRecord) -> String {
    match r {
        StreamRecord::Angles(p) => to_line(&AnglesOut {
            kind: "angles",
            t: num(p.time_s),
            ty: if p.matched.is_some() { 12 } else { 10 },
            bs: p.bs,
            group: p.matched.map(|g| g.id),
            count: p.matched.map(|g| g.count),
            h: p.angles.0.map(|a| num(a.horizontal)),
            v: p.angles.0.map(|a| num(a.vertical)),
        }),
        StreamRecord::Sample(s) => to_line(&SampleOut {
            kind: "sample",
            id: s.id,
            role: role_name(s.role),
            start: num(s.start_s),
            end: num(s.end_s),
        }),
        StreamRecord::SampleRemoved { id } => to_line(&RemovedOut { kind: "sample-removed", id: *id }),
    }
}

/// Whether a text is (claims to be) a stream log: its first non-blank line
/// is a JSON object naming the format.
pub fn looks_like_stream_log(text: &str) -> bool {
    text.lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .is_some_and(|l| l.starts_with('{') && l.contains(STREAM_LOG_FORMAT))
}

/// [`StreamLog::parse`] a number of lines at a time, for a caller that
/// must stay responsive between them (the web worker sees a Cancel only
/// between its steps). The log it gives at the end is the one `parse` gives.
#[derive(Debug)]
pub struct StreamLogReader {
    header: Option<StreamLogHeader>,
    records: Vec<StreamRecord>,
    skipped_records: usize,
    /// Bytes of the text read so far, and the lines among them.
    offset: usize,
    lines: usize,
}

impl StreamLogReader {
    /// Checks the size of `text`; reading starts with [`StreamLogReader::read`].
    pub fn new(text: &str) -> Result<Self, FormatError> {
        check_input_size(text.len())?;
        Ok(StreamLogReader { header: None, records: Vec::new(), skipped_records: 0, offset: 0, lines: 0 })
    }

    /// Reads up to `lines` more lines of `text` (the text given to `new`):
    /// `None` while there is more, then the log (its records handed over).
    pub fn read(&mut self, text: &str, lines: usize) -> Result<Option<StreamLog>, FormatError> {
        let rest = text.get(self.offset..).unwrap_or_default();
        // the lines of `str::lines`, each with its line ending (trimmed below)
        for line in rest.split_inclusive('\n').take(lines.max(1)) {
            self.offset += line.len();
            self.lines += 1;
            let lineno = self.lines;
            let t = line.trim();
            if t.is_empty() {
                continue;
            }
            if self.header.is_none() {
                self.header = Some(parse_header(&checked_value(t, lineno)?, lineno)?);
                continue;
            }
            match fast::record(t, lineno)? {
                Some(r) => self.records.push(r),
                None => self.skipped_records += 1,
            }
        }
        if self.offset < text.len() {
            return Ok(None);
        }
        let header = self
            .header
            .take()
            .ok_or_else(|| FormatError::NoData { what: "empty stream log (no header line)".into() })?;
        let records = std::mem::take(&mut self.records);
        Ok(Some(StreamLog { header, records, skipped_records: self.skipped_records }))
    }

    /// Bytes of the text read so far.
    pub fn bytes_read(&self) -> usize {
        self.offset
    }
}

impl StreamLog {
    /// Parse a stream log. Blank lines are allowed; records of unknown
    /// `kind` are skipped and counted; anything else wrong is an error
    /// naming the line.
    pub fn parse(text: &str) -> Result<Self, FormatError> {
        let mut reader = StreamLogReader::new(text)?;
        loop {
            if let Some(log) = reader.read(text, usize::MAX)? {
                return Ok(log);
            }
        }
    }

    /// The whole log as text (header, then one line per record, each ending in `\n`).
    pub fn to_jsonl(&self) -> String {
        let mut s = header_line(&self.header);
        s.push('\n');
        for r in &self.records {
            s.push_str(&record_line(r));
            s.push('\n');
        }
        s
    }

    /// Sample marks that were not removed, in file order.
    pub fn active_marks(&self) -> Vec<SampleMark> {
        let removed: BTreeSet<u64> = self
            .records
            .iter()
            .filter_map(|r| match r {
                StreamRecord::SampleRemoved { id } => Some(*id),
                _ => None,
            })
            .collect_by_insert();
        self.records
            .iter()
            .filter_map(|r| match r {
                StreamRecord::Sample(m) if m.id.is_none_or(|id| !removed.contains(&id)) => Some(*m),
                _ => None,
            })
            .collect()
    }

    /// The angle packets in file order.
    pub fn packets(&self) -> Vec<AnglePacket> {
        self.records
            .iter()
            .filter_map(|r| match r {
                StreamRecord::Angles(p) => Some(*p),
                _ => None,
            })
            .collect()
    }

    /// Samples of the log: per active mark, the packets received in its
    /// time range (in file order), averaged (static roles) or grouped
    /// (moving roles), see [`crate::grouping`].
    ///
    /// Each mark finds its packets by binary search over the packets in time
    /// order, so a log of `n` packets and `m` marks takes O((n + m) log n)
    /// plus the packets inside the marks. The marks' packets together may
    /// be at most [`MAX_GROUPED_PACKETS_PER_PACKET`] times the log's (at
    /// least 2²⁰): marks over that are skipped with a problem in their
    /// report, since overlapping marks would otherwise copy the log without
    /// bound.
    pub fn to_session(&self, opts: &GroupingOptions) -> (Session, Vec<MarkReport>) {
        let sweep_timed = self.header.system_type != Some(SystemType::Lh1) && !self.header.calibrations.is_empty();
        let timed_opts;
        let opts = if sweep_timed {
            timed_opts =
                GroupingOptions { window_periods: crate::grouping::SWEEP_TIMED_WINDOW_PERIODS, ..opts.clone() };
            &timed_opts
        } else {
            opts
        };
        let packets = self.packets();
        let in_time_order = packets.windows(2).all(|w| w[0].time_s <= w[1].time_s);
        // When the file is not in time order (a clock reset, or records
        // appended late), search an index sorted by time, then restore file order.
        let by_time: Vec<usize> = if in_time_order {
            Vec::new()
        } else {
            let mut idx: Vec<usize> = (0..packets.len()).filter(|&i| !packets[i].time_s.is_nan()).collect();
            lhgeo_geometry::ordered::sort_by(&mut idx, |&a, &b| {
                packets[a].time_s.total_cmp(&packets[b].time_s).then(a.cmp(&b))
            });
            idx
        };
        let budget = packets.len().saturating_mul(MAX_GROUPED_PACKETS_PER_PACKET).max(1 << 20);
        let mut used = 0usize;
        let mut session = Session { deck: self.header.deck, samples: Vec::new() };
        let mut reports = Vec::new();
        let mut scratch: Vec<AnglePacket> = Vec::new();
        for mark in self.active_marks() {
            // `t < start` and `t <= end` are monotone over times sorted with
            // total_cmp (NaN left out), which is what partition_point needs.
            let inside: &[AnglePacket] = if in_time_order {
                let lo = packets.partition_point(|p| p.time_s < mark.start_s);
                let hi = packets.partition_point(|p| p.time_s <= mark.end_s);
                &packets[lo..hi.max(lo)]
            } else {
                let lo = by_time.partition_point(|&i| packets[i].time_s < mark.start_s);
                let hi = by_time.partition_point(|&i| packets[i].time_s <= mark.end_s);
                let mut idx = by_time[lo..hi.max(lo)].to_vec();
                idx.sort_unstable();
                scratch.clear();
                scratch.extend(idx.iter().map(|&i| packets[i]));
                &scratch
            };
            let mut report = MarkReport { mark, packets: inside.len(), samples: 0, problem: None };
            used = used.saturating_add(inside.len());
            if used > budget {
                report.problem = Some(format!(
                    "skipped: the marks overlap so much that their packets add up to more than {budget} \
                     ({MAX_GROUPED_PACKETS_PER_PACKET} times the log's {} packets)",
                    packets.len()
                ));
            } else if inside.is_empty() {
                report.problem = Some("no packets in its time range".into());
            } else if is_static_role(mark.role) {
                let avg = average_static(inside, mark.role, opts);
                if avg.sample.angles.len() >= opts.min_bs {
                    report.samples = 1;
                    session.samples.push(avg.sample);
                } else {
                    report.problem = Some(format!(
                        "{} base station(s) with ≥ {} good packets, need {}",
                        avg.sample.angles.len(),
                        opts.static_min_packets_per_bs,
                        opts.min_bs
                    ));
                }
            } else {
                let samples = group_moving(inside, mark.role, opts);
                report.samples = samples.len();
                if samples.is_empty() {
                    report.problem = Some(format!("no group with ≥ {} base stations", opts.min_bs));
                }
                session.samples.extend(samples);
            }
            reports.push(report);
        }
        if sweep_timed {
            crate::raw::add_lh2_sweep_offsets(&mut session, &self.header.calibrations);
        }
        (session, reports)
    }

    /// A log holding a session's samples as synthetic records: each sample
    /// gets its own mark (1 s apart) with [`SYNTHETIC_COPIES`] identical packets
    /// per base station, so that [`StreamLog::to_session`] with default options
    /// gives the same angles back exactly. Lets `convert` write a session as a
    /// stream log.
    pub fn from_session(session: &Session) -> Self {
        let mut records = Vec::new();
        for (i, s) in session.samples.iter().enumerate() {
            let t = i as f64;
            records.push(StreamRecord::Sample(SampleMark {
                id: Some(i as u64),
                role: s.role,
                start_s: t,
                end_s: t + 0.001,
            }));
            for k in 0..SYNTHETIC_COPIES {
                for (&bs, v) in &s.angles {
                    let time_s = t + 1e-4 * k as f64;
                    records.push(StreamRecord::Angles(AnglePacket { time_s, bs, angles: *v, matched: None }));
                }
            }
        }
        StreamLog { header: StreamLogHeader { deck: session.deck, ..Default::default() }, records, skipped_records: 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The typed path takes a line only as the generic path would: for
    /// mutated record lines both give the same record or both an error.
    #[test]
    fn typed_record_path_agrees_with_the_generic_one() {
        let lines = [
            r#"{"kind":"angles","t":17.048752,"type":10,"bs":2,"h":[0.0307,0.0319,null,0.0255],"v":[0.0724,0.0714,0.0659,0.0648]}"#,
            r#"{"kind":"angles","t":17.051,"type":12,"bs":3,"group":5,"count":4,"h":[1,2,3,4],"v":[0.1,0.2,0.3,0.4]}"#,
            r#"{"kind":"sample","id":3,"role":"origin","start":20.0,"end":21.5}"#,
            r#"{"kind":"sample","role":"xyz-space","start":20.0,"end":21.5,"id":null}"#,
            r#"{"kind":"sample-removed","id":3}"#,
            r#"{"kind":"later-thing","t":"x","h":{}}"#,
        ];
        let values = [
            "0",
            "1",
            "15",
            "16",
            "-1",
            "1.0",
            "1e400",
            "4294967297",
            "18446744073709551615",
            "18446744073709551616",
            "null",
            "true",
            "\"x\"",
            "\"angles\"",
            "\"sample\"",
            "\"origin\"",
            "[]",
            "[1,2,3,4]",
            "[1,2,3]",
            "[null,null,null,null]",
            "{}",
            "\"sample-removed\"",
            "0.5",
            "-0.0",
            "12",
            "10",
        ];
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rand = move |n: usize| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % n as u64) as usize
        };
        let mut accepted = 0;
        for round in 0..4000 {
            let mut line = lines[round % lines.len()].to_string();
            for _ in 0..1 + rand(3) {
                // the values of the object: after each `:`
                let colons: Vec<usize> = line.match_indices(':').map(|(i, _)| i).collect();
                let at = colons[rand(colons.len())] + 1;
                let end = at + line[at..].find([',', '}']).map_or(line.len() - at, |e| e);
                let end = if line[at..].starts_with('[') {
                    at + line[at..].find(']').map_or(end - at, |e| e + 1)
                } else {
                    end
                };
                match rand(3) {
                    0 => line.replace_range(at..end.min(line.len()), values[rand(values.len())]),
                    1 => {
                        // drop the key-value pair before this value (not the first: `{` stays)
                        let start = line[..at].rfind(',').unwrap_or(0);
                        if start > 0 {
                            line.replace_range(start..end.min(line.len()), "");
                        }
                    }
                    _ => {
                        let start = line[..at].rfind([',', '{']).unwrap_or(0) + 1;
                        let pair = line[start..end.min(line.len())].to_string();
                        line.insert_str(line.len() - 1, &format!(",{pair}"));
                    }
                }
                if line.matches(':').count() == 0 {
                    break;
                }
            }
            let fast = fast::record(&line, 7);
            let generic = checked_value(&line, 7).and_then(|v| parse_record(&v, 7));
            // (Debug, so that NaN angles compare equal and -0.0 differs from 0.0)
            assert_eq!(format!("{fast:?}"), format!("{generic:?}"), "{line}");
            accepted += usize::from(fast.is_ok());
        }
        assert!(accepted > 400, "only {accepted} mutated lines were valid records");
    }
}
