//! The **lhgeo stream log**: what the app records from the radio — every
//! decoded angle-stream packet with its receive time, plus the sample
//! boundaries and roles the user set. Self-describing, versioned, line
//! oriented (JSON Lines, UTF-8, `\n`), so the app can append as it records.
//! The full description is in `docs/stream-log.md` (included below).
#![doc = include_str!("../docs/stream-log.md")]

use std::collections::BTreeSet;

use lhgeo_geometry::{BsId, BsVectors, DeckGeometry, Lh1Angles, SampleRole, Session, SystemType, MAX_BASE_STATIONS};
use nalgebra::Point3;
use serde::Serialize;
use serde_json::{Map, Value};

use crate::error::FormatError;
use crate::grouping::{average_static, group_moving, is_static_role, AnglePacket, GroupingOptions, MatchedGroup};

/// Value of the header's `format` field.
pub const STREAM_LOG_FORMAT: &str = "lhgeo-stream-log";
/// The version this crate writes and reads.
pub const STREAM_LOG_VERSION: u64 = 1;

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

fn uint(m: &Map<String, Value>, key: &str, max: u64, line: usize) -> Result<u64, FormatError> {
    let v = field(m, key, line)?;
    v.as_u64().filter(|&x| x <= max).ok_or_else(|| invalid(key, "an integer in range", v, line))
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
    Ok(StreamLogHeader { created: text("created"), source: text("source"), system_type, deck })
}

/// Parse one record line; `Ok(None)` for an unknown `kind`.
fn parse_record(v: &Value, line: usize) -> Result<Option<StreamRecord>, FormatError> {
    let m = v.as_object().ok_or_else(|| jerr(line, "record is not a JSON object"))?;
    let kind = field(m, "kind", line)?;
    let kind = kind.as_str().ok_or_else(|| invalid("kind", "a string", kind, line))?;
    Ok(Some(match kind {
        "angles" => {
            let bs = uint(m, "bs", MAX_BASE_STATIONS as u64 - 1, line)? as BsId;
            let time_s = finite_f64(m, "t", line)?;
            let h = angles4(m, "h", line)?;
            let vv = angles4(m, "v", line)?;
            let angles = BsVectors([0, 1, 2, 3].map(|i| Lh1Angles { horizontal: h[i], vertical: vv[i] }));
            let ty = uint(m, "type", 255, line)?;
            let matched = match ty {
                10 => None,
                12 => Some(MatchedGroup {
                    id: uint(m, "group", 15, line)? as u8,
                    count: uint(m, "count", 15, line)? as u8,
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
        "sample-removed" => StreamRecord::SampleRemoved { id: uint(m, "id", u64::MAX, line)? },
        _ => return Ok(None),
    }))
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

impl StreamLog {
    /// Parse a stream log. Blank lines are allowed; records of unknown
    /// `kind` are skipped and counted; anything else wrong is an error
    /// naming the line.
    pub fn parse(text: &str) -> Result<Self, FormatError> {
        let mut header = None;
        let mut records = Vec::new();
        let mut skipped_records = 0;
        for (i, line) in text.lines().enumerate() {
            let lineno = i + 1;
            let t = line.trim();
            if t.is_empty() {
                continue;
            }
            let v: Value = serde_json::from_str(t).map_err(|e| jerr(lineno, format!("invalid JSON: {e}")))?;
            if header.is_none() {
                header = Some(parse_header(&v, lineno)?);
                continue;
            }
            match parse_record(&v, lineno)? {
                Some(r) => records.push(r),
                None => skipped_records += 1,
            }
        }
        let header = header.ok_or_else(|| FormatError::NoData { what: "empty stream log (no header line)".into() })?;
        Ok(StreamLog { header, records, skipped_records })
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
            .collect();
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
    /// time range, averaged (static roles) or grouped (moving roles), see
    /// [`crate::grouping`].
    pub fn to_session(&self, opts: &GroupingOptions) -> (Session, Vec<MarkReport>) {
        let packets = self.packets();
        let mut session = Session { deck: self.header.deck, samples: Vec::new() };
        let mut reports = Vec::new();
        for mark in self.active_marks() {
            let inside: Vec<AnglePacket> =
                packets.iter().filter(|p| p.time_s >= mark.start_s && p.time_s <= mark.end_s).copied().collect();
            let mut report = MarkReport { mark, packets: inside.len(), samples: 0, problem: None };
            if inside.is_empty() {
                report.problem = Some("no packets in its time range".into());
            } else if is_static_role(mark.role) {
                let avg = average_static(&inside, mark.role, opts);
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
                let samples = group_moving(&inside, mark.role, opts);
                report.samples = samples.len();
                if samples.is_empty() {
                    report.problem = Some(format!("no group with ≥ {} base stations", opts.min_bs));
                }
                session.samples.extend(samples);
            }
            reports.push(report);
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
