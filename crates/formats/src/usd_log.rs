//! **Crazyflie µSD-card event logs**: the binary files the µSD-card deck
//! writes (`log00`, `log01`, …) when it logs events, e.g. the `lhAngle`
//! events of Bitcraze's `dev-datacollection` firmware, used for the
//! positioning_dataset.
//!
//! The format, as the firmware writes it (`src/deck/drivers/src/usddeck.c`,
//! `usdWriteTask` and `usddeckWriteEventData`; Bitcraze's reader is
//! `tools/usdlog/cfusdlog.py`), all integers little-endian:
//!
//! ```text
//! u8  magic 0xBC
//! u16 version              1: u32 timestamps in ms; 2: u64 timestamps in µs
//! u16 number of event types
//! per event type:
//!     u16 id                (0xFFFF: the fixed-frequency log event)
//!     NUL-terminated name   (e.g. "lhAngle")
//!     u16 number of variables
//!     per variable: NUL-terminated "name(T)", T one of B b H h I i f
//!                   (u8 i8 u16 i16 u32 i32 f32)
//! events until the last 4 bytes:
//!     u16 id, timestamp (u32 or u64 as above), the variables packed in order
//! u32 CRC-32 (zlib's) of everything before it
//! ```
//!
//! The firmware writes the CRC when logging stops; a file cut short (power
//! lost while logging) has none, and is refused here: its last event
//! cannot be told from garbage. Reading is strict: every byte must belong
//! to the header, a declared event or the CRC, and every error names the
//! byte offset and what was expected there.
//!
//! **Lighthouse angles.** The `dev-datacollection` firmware
//! (`src/modules/src/lighthouse/lighthouse_core.c`, `usePulseResult`)
//! triggers `lhAngle(sensor, basestation, sweep, angle, correctedAngle)`
//! once per sensor, station and sweep each time a station's second sweep
//! completes, looping sensor → station → sweep, and for *every* station
//! whose angles are still valid — so a station's last measurement is
//! repeated in the bursts other stations trigger until it is consumed.
//! [`UsdLog::lighthouse_packets`] splits the events into those bursts (a
//! burst ends where the loop order starts again), keeps a station's angles
//! when all four sensors have both sweeps, and drops a set that is
//! bit-identical to the station's previous one (the repeat; a new
//! measurement differs in some of its sixteen floats). Its time is the
//! burst's first event for that station: when the firmware finished it.
//! In the logs of Bitcraze's positioning_dataset
//! (github.com/bitcraze/positioning_dataset, not in this repository; see
//! tools/positioning-dataset) the repeats are exactly that: with crossing beams
//! (station 0 is kept until station 1 arrives) every repeated set is
//! station 0's in a burst where station 1's set is new (1 088 of 5 100
//! bursts in `lh2_crossingBeam_move/log00`, 448 of 898 in
//! `lh1_crossingBeam_jitter/log00`, at rest); with the Kalman filter (every
//! set consumed) there are none (`lh2_kalman_flight/log00`, 7 147 bursts).
//!
//! `angle` is the raw sweep angle, `correctedAngle` the firmware's
//! calibrated one. For LH1 both are LH1 angles (horizontal, vertical). For
//! LH2 they are the two sweep angles of one rotation (planes at −30° and
//! +30°), converted here to LH1 angles as the firmware converts them
//! (`pulseProcessorV2ConvertToV1Angles`, = `lhgeo_geometry::model::lh1_of_lh2`).
//! With the stations' calibrations ([`UsdAngleSource::Recalibrate`]) the raw
//! LH2 angles are calibrated again with the tight f64 inversion the raw-LH2
//! import uses, instead of the firmware's float one.
//!
//! **System type.** The log does not record it. [`infer_system_type`]
//! reads it from the stations' rotation period (LH2 ≈ 20 ms, LH1 16.7 ms
//! or 33.3 ms), which is what the page uses; the CLI takes it from the user
//! or a system config first.

use std::collections::{BTreeMap, BTreeSet};

use lhgeo_geometry::calibration::{calibrated_bs_vectors, InversionOptions};
use lhgeo_geometry::model::{lh1_of_lh2, Lh2Sweeps};
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, BsVectors, Calibration, Lh1Angles, SampleRole, SystemType, MAX_BASE_STATIONS};

use crate::error::{check_input_size, FormatError};
use crate::grouping::AnglePacket;
use crate::stream_log::{SampleMark, StreamLog, StreamLogHeader, StreamRecord};

/// First byte of every µSD event log.
pub const USD_LOG_MAGIC: u8 = 0xBC;

/// Id the firmware gives the fixed-frequency log event (`usddeck.c`,
/// `FIXED_FREQUENCY_EVENT_ID`).
pub const FIXED_FREQUENCY_EVENT_ID: u16 = 0xFFFF;

/// Sensors on the Lighthouse deck.
const SENSORS: usize = 4;

/// Type of one logged variable (the letter in `name(T)`, Python `struct` codes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UsdValueKind {
    /// `B`, u8.
    U8,
    /// `b`, i8.
    I8,
    /// `H`, u16.
    U16,
    /// `h`, i16.
    I16,
    /// `I`, u32.
    U32,
    /// `i`, i32.
    I32,
    /// `f`, f32.
    F32,
}

impl UsdValueKind {
    fn of_code(c: u8) -> Option<Self> {
        Some(match c {
            b'B' => UsdValueKind::U8,
            b'b' => UsdValueKind::I8,
            b'H' => UsdValueKind::U16,
            b'h' => UsdValueKind::I16,
            b'I' => UsdValueKind::U32,
            b'i' => UsdValueKind::I32,
            b'f' => UsdValueKind::F32,
            _ => return None,
        })
    }

    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            UsdValueKind::U8 | UsdValueKind::I8 => 1,
            UsdValueKind::U16 | UsdValueKind::I16 => 2,
            _ => 4,
        }
    }

    fn read(self, b: &[u8]) -> f64 {
        match self {
            UsdValueKind::U8 => f64::from(b[0]),
            UsdValueKind::I8 => f64::from(b[0] as i8),
            UsdValueKind::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            UsdValueKind::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            UsdValueKind::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            UsdValueKind::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            UsdValueKind::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        }
    }
}

/// One variable of an event type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UsdVariable {
    /// Its name (`sensor`, `stateEstimate.x`, …).
    pub name: String,
    /// Its type.
    pub kind: UsdValueKind,
}

/// One event type declared in the header, with every event of that type.
#[derive(Clone, Debug, PartialEq)]
pub struct UsdEventSeries {
    /// Event id.
    pub id: u16,
    /// Event name (`lhAngle`, `fixedFrequency`, …).
    pub name: String,
    /// Its variables in the order they are packed.
    pub variables: Vec<UsdVariable>,
    /// Timestamps, µs (version 1 logs: ms × 1000).
    pub times_us: Vec<u64>,
    /// Byte offset of each event in the file (for messages).
    pub offsets: Vec<u64>,
    record_size: usize,
    /// Byte offset of each variable inside a record.
    var_offsets: Vec<usize>,
    /// The packed variables of all events, `record_size` bytes each.
    data: Vec<u8>,
}

impl UsdEventSeries {
    /// Number of events.
    pub fn len(&self) -> usize {
        self.times_us.len()
    }

    /// Whether no event of this type was logged.
    pub fn is_empty(&self) -> bool {
        self.times_us.is_empty()
    }

    /// Index of a variable by name.
    pub fn variable(&self, name: &str) -> Option<usize> {
        self.variables.iter().position(|v| v.name == name)
    }

    /// Value of variable `var` of event `i` (every type fits an f64 exactly).
    /// None when out of range.
    pub fn value(&self, i: usize, var: usize) -> Option<f64> {
        let kind = self.variables.get(var)?.kind;
        let start = i.checked_mul(self.record_size)?.checked_add(self.var_offsets[var])?;
        Some(kind.read(self.data.get(start..start + kind.size())?))
    }
}

/// A parsed µSD event log.
#[derive(Clone, Debug, PartialEq)]
pub struct UsdLog {
    /// Format version (1 or 2).
    pub version: u16,
    /// Every declared event type with its events, in header order.
    pub series: Vec<UsdEventSeries>,
}

fn at(offset: usize, message: impl Into<String>) -> FormatError {
    FormatError::AtByte { offset: offset as u64, message: message.into() }
}

/// A cursor over the file's bytes that names the offset of every failure.
struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
    /// Where the events end (the CRC's offset).
    end: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], FormatError> {
        let left = self.end - self.pos;
        if n > left {
            return Err(at(
                self.pos,
                format!("the file ends inside {what}: it needs {n} bytes, {left} are left before the CRC"),
            ));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u16(&mut self, what: &str) -> Result<u16, FormatError> {
        let s = self.take(2, what)?;
        Ok(u16::from_le_bytes([s[0], s[1]]))
    }

    /// A NUL-terminated ASCII name (the NUL is consumed, not returned).
    fn name(&mut self, what: &str) -> Result<(usize, String), FormatError> {
        let start = self.pos;
        let rest = &self.b[self.pos..self.end];
        let Some(len) = rest.iter().position(|&c| c == 0) else {
            return Err(at(start, format!("{what}: no terminating NUL byte before the CRC")));
        };
        let raw = &rest[..len];
        if let Some(k) = raw.iter().position(|c| !c.is_ascii_graphic()) {
            return Err(at(start + k, format!("{what}: byte 0x{:02X} is not a printable ASCII character", raw[k])));
        }
        self.pos += len + 1;
        // ASCII checked above
        Ok((start, String::from_utf8_lossy(raw).into_owned()))
    }
}

/// CRC-32 as zlib computes it (reflected, polynomial 0xEDB88320), which is
/// what the firmware's `crc32Update` writes and cfusdlog.py checks.
fn crc32(bytes: &[u8]) -> u32 {
    let mut table = [0u32; 256];
    for (i, e) in table.iter_mut().enumerate() {
        let mut c = i as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
        *e = c;
    }
    let mut crc = !0u32;
    for &b in bytes {
        crc = table[((crc ^ u32::from(b)) & 0xFF) as usize] ^ (crc >> 8);
    }
    !crc
}

/// Whether bytes look like a µSD event log: the magic byte, a known
/// version and a header that reads (the events are not checked).
pub fn looks_like_usd_log(bytes: &[u8]) -> bool {
    if bytes.len() < 9 || bytes[0] != USD_LOG_MAGIC {
        return false;
    }
    let end = bytes.len() - 4;
    let mut r = Reader { b: bytes, pos: 1, end };
    matches!(r.u16("version"), Ok(1 | 2)) && read_header(&mut r).is_ok()
}

fn read_header(r: &mut Reader<'_>) -> Result<Vec<UsdEventSeries>, FormatError> {
    let count = r.u16("the number of event types")?;
    let mut series: Vec<UsdEventSeries> = Vec::with_capacity(usize::from(count).min(1024));
    let mut seen: BTreeMap<u16, usize> = BTreeMap::new();
    for k in 0..count {
        let id_at = r.pos;
        let id = r.u16(&format!("the id of event type {k}"))?;
        let (_, name) = r.name(&format!("the name of event type {k} (id {id})"))?;
        // a map, not a search: a header may declare 65 535 types
        if let Some(&first) = seen.get(&id) {
            let first: &UsdEventSeries = &series[first];
            return Err(at(id_at, format!("event type `{name}` has id {id}, already used by `{}`", first.name)));
        }
        seen.insert(id, series.len());
        let nvars = r.u16(&format!("the variable count of event type `{name}`"))?;
        let mut variables = Vec::with_capacity(usize::from(nvars).min(1024));
        for j in 0..nvars {
            let (vat, decl) = r.name(&format!("variable {j} of event type `{name}`"))?;
            // "name(T)": the firmware writes the name, '(', the type letter, ")\0"
            let d = decl.as_bytes();
            let kind = match d {
                [n @ .., b'(', t, b')'] if !n.is_empty() => UsdValueKind::of_code(*t),
                _ => None,
            };
            let Some(kind) = kind else {
                return Err(at(
                    vat,
                    format!(
                        "variable {j} of event type `{name}` is declared as `{decl}`, expected `name(T)` with T one of B b H h I i f"
                    ),
                ));
            };
            variables.push(UsdVariable { name: decl[..decl.len() - 3].to_string(), kind });
        }
        let var_offsets: Vec<usize> = variables
            .iter()
            .scan(0, |at, v| {
                let here = *at;
                *at += v.kind.size();
                Some(here)
            })
            .collect();
        let record_size = variables.iter().map(|v| v.kind.size()).sum();
        series.push(UsdEventSeries {
            id,
            name,
            variables,
            times_us: Vec::new(),
            offsets: Vec::new(),
            record_size,
            var_offsets,
            data: Vec::new(),
        });
    }
    Ok(series)
}

impl UsdLog {
    /// Parse a whole log (see the module docs for what is checked).
    pub fn parse(bytes: &[u8]) -> Result<Self, FormatError> {
        check_input_size(bytes.len())?;
        if bytes.is_empty() {
            return Err(FormatError::NoData { what: "the file is empty".into() });
        }
        if bytes[0] != USD_LOG_MAGIC {
            return Err(at(0, format!("first byte is 0x{:02X}, a µSD event log starts with 0xBC", bytes[0])));
        }
        if bytes.len() < 9 {
            return Err(at(
                bytes.len(),
                format!("the file is {} bytes long, shorter than the smallest log (9 bytes)", bytes.len()),
            ));
        }
        let end = bytes.len() - 4;
        let stored = u32::from_le_bytes([bytes[end], bytes[end + 1], bytes[end + 2], bytes[end + 3]]);
        let computed = crc32(&bytes[..end]);
        if stored != computed {
            return Err(at(
                end,
                format!(
                    "CRC mismatch: the last 4 bytes hold 0x{stored:08X}, the data before them gives 0x{computed:08X} \
                     (the file is cut short — the firmware writes the CRC when logging stops — or corrupt)"
                ),
            ));
        }
        let mut r = Reader { b: bytes, pos: 1, end };
        let version = r.u16("the version")?;
        if version != 1 && version != 2 {
            return Err(FormatError::UnsupportedVersion {
                format: "µSD event log",
                found: version.to_string(),
                supported: "1, 2",
                line: None,
            });
        }
        let mut series = read_header(&mut r)?;
        let index: BTreeMap<u16, usize> = series.iter().enumerate().map(|(i, s)| (s.id, i)).collect_by_insert();
        while r.pos < r.end {
            let ev_at = r.pos;
            let id = r.u16("an event id")?;
            let Some(&k) = index.get(&id) else {
                let known: Vec<String> = series.iter().map(|s| format!("{} ({})", s.id, s.name)).collect();
                return Err(at(
                    ev_at,
                    format!("event id {id} is not declared in the header (declared: {})", known.join(", ")),
                ));
            };
            let what = format!("a `{}` event", series[k].name);
            let t = if version == 1 {
                let s = r.take(4, &what)?;
                u64::from(u32::from_le_bytes([s[0], s[1], s[2], s[3]])) * 1000
            } else {
                let s = r.take(8, &what)?;
                u64::from_le_bytes([s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]])
            };
            let n = series[k].record_size;
            let payload = r.take(n, &what)?;
            let s = &mut series[k];
            s.times_us.push(t);
            s.offsets.push(ev_at as u64);
            s.data.extend_from_slice(payload);
        }
        Ok(UsdLog { version, series })
    }

    /// The series of an event type by name.
    pub fn series(&self, name: &str) -> Option<&UsdEventSeries> {
        self.series.iter().find(|s| s.name == name)
    }

    /// The Lighthouse angle sets of the `lhAngle` events (module docs).
    pub fn lighthouse_packets(&self) -> Result<UsdAngles, FormatError> {
        let Some(s) = self.series("lhAngle") else {
            let names: Vec<&str> = self.series.iter().map(|s| s.name.as_str()).collect();
            return Err(FormatError::NoData {
                what: format!(
                    "no `lhAngle` event type in the log's header (it declares: {}); log `on:lhAngle` in the deck's config.txt",
                    names.join(", ")
                ),
            });
        };
        let var = |name: &'static str, ints: bool| -> Result<Option<usize>, FormatError> {
            let Some(i) = s.variable(name) else { return Ok(None) };
            let is_int = s.variables[i].kind != UsdValueKind::F32;
            if is_int != ints {
                return Err(FormatError::invalid(
                    format!("lhAngle.{name}"),
                    if ints { "an integer type" } else { "a float (f)" },
                    format!("{:?}", s.variables[i].kind),
                ));
            }
            Ok(Some(i))
        };
        let need = |name: &'static str, ints: bool| -> Result<usize, FormatError> {
            var(name, ints)?.ok_or_else(|| FormatError::missing(format!("lhAngle.{name}")))
        };
        let (vs, vb, vw, va) =
            (need("sensor", true)?, need("basestation", true)?, need("sweep", true)?, need("angle", false)?);
        let vc = var("correctedAngle", false)?;

        let mut out = UsdAngles { has_corrected: vc.is_some(), ..Default::default() };
        // per station in the current burst: first event time, raw and corrected angles
        type Slots = [[Option<f32>; 2]; SENSORS];
        let mut burst: BTreeMap<BsId, (u64, Slots, Slots)> = BTreeMap::new();
        let mut last: BTreeMap<BsId, ([[f32; 2]; SENSORS], [[f32; 2]; SENSORS])> = BTreeMap::new();
        let mut prev_key: Option<usize> = None;
        let value = |i: usize, v: usize| s.value(i, v).unwrap_or(f64::NAN);
        let mut flush = |burst: &mut BTreeMap<BsId, (u64, Slots, Slots)>, out: &mut UsdAngles| {
            for (bs, (t, raw, cor)) in std::mem::take(burst) {
                let full = |x: &Slots| -> Option<[[f32; 2]; SENSORS]> {
                    let mut o = [[0.0f32; 2]; SENSORS];
                    for (k, r) in x.iter().enumerate() {
                        o[k] = [r[0]?, r[1]?];
                    }
                    Some(o)
                };
                let (Some(raw), cor) = (full(&raw), full(&cor)) else {
                    out.incomplete += 1;
                    continue;
                };
                if vc.is_some() && cor.is_none() {
                    out.incomplete += 1;
                    continue;
                }
                let cor = cor.unwrap_or(raw);
                let bits = |a: &[[f32; 2]; SENSORS]| a.map(|p| p.map(f32::to_bits));
                if last.get(&bs).is_some_and(|(r, c)| bits(r) == bits(&raw) && bits(c) == bits(&cor)) {
                    out.repeated += 1;
                    continue;
                }
                last.insert(bs, (raw, cor));
                out.packets.push(UsdAnglePacket { time_us: t, bs, raw, corrected: cor });
            }
        };
        for i in 0..s.len() {
            let (sensor, bs, sweep) = (value(i, vs), value(i, vb), value(i, vw));
            let off = s.offsets[i] as usize;
            if !(0.0..SENSORS as f64).contains(&sensor) {
                return Err(at(off, format!("lhAngle event {i}: sensor {sensor}, the deck has sensors 0..=3")));
            }
            if !(0.0..MAX_BASE_STATIONS as f64).contains(&bs) {
                return Err(at(off, format!("lhAngle event {i}: basestation {bs}, expected 0..=15")));
            }
            if !(0.0..2.0).contains(&sweep) {
                return Err(at(off, format!("lhAngle event {i}: sweep {sweep}, expected 0 or 1")));
            }
            let (sensor, bs, sweep) = (sensor as usize, bs as BsId, sweep as usize);
            // the firmware's loop order: sensor, then station, then sweep
            let key = (sensor * MAX_BASE_STATIONS + usize::from(bs)) * 2 + sweep;
            if prev_key.is_some_and(|p| key <= p) {
                flush(&mut burst, &mut out);
            }
            prev_key = Some(key);
            let e = burst.entry(bs).or_insert((s.times_us[i], [[None; 2]; SENSORS], [[None; 2]; SENSORS]));
            e.1[sensor][sweep] = Some(value(i, va) as f32);
            if let Some(vc) = vc {
                e.2[sensor][sweep] = Some(value(i, vc) as f32);
            }
        }
        flush(&mut burst, &mut out);
        lhgeo_geometry::ordered::sort_by_key(&mut out.packets, |p| p.time_us);
        Ok(out)
    }
}

/// One station's angles of one rotation, as logged (f32).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UsdAnglePacket {
    /// When the firmware finished the rotation, µs.
    pub time_us: u64,
    /// Station (0-based channel).
    pub bs: BsId,
    /// `angle` of sensors 0..3, sweeps 0 and 1, rad.
    pub raw: [[f32; 2]; SENSORS],
    /// `correctedAngle` (the firmware's calibration applied); `raw` when
    /// the log has no `correctedAngle`.
    pub corrected: [[f32; 2]; SENSORS],
}

/// What [`UsdLog::lighthouse_packets`] found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UsdAngles {
    /// Complete, new angle sets in time order.
    pub packets: Vec<UsdAnglePacket>,
    /// Station sets in a burst without all four sensors' two sweeps (an
    /// event the deck's buffer dropped, or a sensor not hit).
    pub incomplete: usize,
    /// Sets identical to the station's previous one (the firmware's repeat).
    pub repeated: usize,
    /// Whether the log has `correctedAngle`.
    pub has_corrected: bool,
}

/// Which logged angle becomes the calibrated LH1 angle.
#[derive(Clone, Debug, PartialEq)]
pub enum UsdAngleSource {
    /// The firmware's `correctedAngle` (LH2: converted to LH1 angles).
    Firmware,
    /// LH2 only: `angle` calibrated with these calibrations (tight f64
    /// inversion); stations without one fall back to `correctedAngle`.
    Recalibrate(BTreeMap<BsId, Calibration>),
}

/// The system type from the stations' rotation period: the shortest over
/// stations of the median time between a station's packets (a station the
/// deck loses for a while only lengthens its own gaps: in the dataset's LH2
/// `lh2_crossingBeam_jitter/log00` one station's median gap is 39.5 ms, the
/// other's 19.8 ms). LH2 stations
/// turn in 19.2–20.0 ms (48 MHz / ~959 000 counts, per channel); LH1 sweeps
/// each axis at 120 Hz, so one station (mode A) is seen every 16.7 ms and
/// two (modes B/C, taking turns) every 33.3 ms. None when the period is in
/// neither band or there are too few packets (fewer than 20).
pub fn infer_system_type(packets: &[UsdAnglePacket]) -> Option<SystemType> {
    let mut last: BTreeMap<BsId, u64> = BTreeMap::new();
    let mut gaps: BTreeMap<BsId, Vec<u64>> = BTreeMap::new();
    for p in packets {
        if let Some(t) = last.insert(p.bs, p.time_us) {
            if p.time_us > t {
                gaps.entry(p.bs).or_default().push(p.time_us - t);
            }
        }
    }
    let periods: Vec<u64> = gaps
        .into_values()
        .filter(|g| g.len() >= 20)
        .map(|mut g| {
            g.sort_unstable();
            g[g.len() / 2]
        })
        .collect();
    if periods.is_empty() {
        return None;
    }
    let ms = periods.iter().min().copied().unwrap_or(0) as f64 / 1000.0;
    if (18.5..=21.0).contains(&ms) {
        Some(SystemType::Lh2)
    } else if (15.7..=17.7).contains(&ms) || (31.3..=35.3).contains(&ms) {
        Some(SystemType::Lh1)
    } else {
        None
    }
}

/// Calibrated LH1 angle packets (time in s) of a log's angle sets.
pub fn angle_packets(angles: &UsdAngles, system: SystemType, source: &UsdAngleSource) -> Vec<AnglePacket> {
    let inversion = InversionOptions::default();
    angles
        .packets
        .iter()
        .map(|p| {
            let v = match (system, source) {
                (SystemType::Lh1, _) => {
                    BsVectors(p.corrected.map(|[h, v]| Lh1Angles { horizontal: f64::from(h), vertical: f64::from(v) }))
                }
                (SystemType::Lh2, UsdAngleSource::Recalibrate(c)) if c.contains_key(&p.bs) => {
                    let raw = p.raw.map(|[a, b]| Lh2Sweeps { first: f64::from(a), second: f64::from(b) });
                    calibrated_bs_vectors(&c[&p.bs], &raw, &inversion)
                }
                (SystemType::Lh2, _) => BsVectors(
                    p.corrected.map(|[a, b]| lh1_of_lh2(&Lh2Sweeps { first: f64::from(a), second: f64::from(b) })),
                ),
            };
            AnglePacket { time_s: p.time_us as f64 * 1e-6, bs: p.bs, angles: v, matched: None }
        })
        .collect()
}

/// One input of [`import_usd_stream_log`].
#[derive(Clone, Copy, Debug)]
pub struct UsdInput<'a> {
    /// A name for messages (the file name).
    pub name: &'a str,
    /// The file's bytes.
    pub bytes: &'a [u8],
    /// Its role: static roles are averaged into one sample, moving ones
    /// grouped by time (as for raw LH2 recordings).
    pub role: SampleRole,
}

/// What [`import_usd_stream_log`] read from one log.
#[derive(Clone, Debug, PartialEq)]
pub struct UsdFileReport {
    /// The input's name.
    pub name: String,
    /// Its role.
    pub role: SampleRole,
    /// `lhAngle` events.
    pub events: usize,
    /// Complete new angle sets kept.
    pub packets: usize,
    /// Incomplete sets dropped.
    pub incomplete: usize,
    /// Repeated sets dropped.
    pub repeated: usize,
    /// Stations seen.
    pub stations: BTreeSet<BsId>,
    /// The system type inferred from this log's timing (None: undecided).
    pub inferred: Option<SystemType>,
}

/// The system type of a set of logs: `given` when set, else the one every
/// log's timing agrees on; an error naming the logs otherwise.
pub fn system_of(reports: &[UsdFileReport], given: Option<SystemType>) -> Result<SystemType, FormatError> {
    if let Some(t) = given {
        return Ok(t);
    }
    let seen: BTreeSet<_> = reports.iter().map(|r| r.inferred.map(|t| t == SystemType::Lh1)).collect_by_insert();
    match (seen.len(), reports.first().and_then(|r| r.inferred)) {
        (1, Some(t)) => Ok(t),
        _ => Err(FormatError::NoData {
            what: format!(
                "the logs do not record the system type and their timing does not tell it ({}); say which it is",
                reports
                    .iter()
                    .map(|r| format!(
                        "{}: {}",
                        r.name,
                        match r.inferred {
                            Some(SystemType::Lh1) => "LH1",
                            Some(SystemType::Lh2) => "LH2",
                            None => "undecided",
                        }
                    ))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }),
    }
}

/// A failure of [`import_usd_stream_log`]: which input (None: all of them
/// together, e.g. their system type) and what.
#[derive(Clone, Debug, PartialEq)]
pub struct UsdImportError {
    /// Index into the inputs.
    pub input: Option<usize>,
    /// What is wrong.
    pub error: FormatError,
}

/// µSD logs → an lhgeo stream log: every angle set as a packet with its
/// time, one sample mark per log over its time range (so the reader groups
/// them as it groups a live capture), system type from `system` or the
/// logs' timing ([`system_of`]). Each log has its own clock (the
/// Crazyflie's since boot): a log's times are shifted to start 10 s after
/// the previous log's end; differences within a log are kept exactly.
pub fn import_usd_stream_log(
    inputs: &[UsdInput<'_>],
    system: Option<SystemType>,
    source: &UsdAngleSource,
) -> Result<(StreamLog, Vec<UsdFileReport>), UsdImportError> {
    let mut parsed = Vec::new();
    let mut reports = Vec::new();
    for (input, inp) in inputs.iter().enumerate() {
        let named = |error: FormatError| UsdImportError { input: Some(input), error };
        let log = UsdLog::parse(inp.bytes).map_err(named)?;
        let angles = log.lighthouse_packets().map_err(named)?;
        if angles.packets.is_empty() {
            return Err(named(FormatError::NoData {
                what: format!(
                    "no complete lhAngle set ({} incomplete, {} repeated)",
                    angles.incomplete, angles.repeated
                ),
            }));
        }
        reports.push(UsdFileReport {
            name: inp.name.to_string(),
            role: inp.role,
            events: log.series("lhAngle").map_or(0, UsdEventSeries::len),
            packets: angles.packets.len(),
            incomplete: angles.incomplete,
            repeated: angles.repeated,
            stations: angles.packets.iter().map(|p| p.bs).collect(),
            inferred: infer_system_type(&angles.packets),
        });
        parsed.push(angles);
    }
    let system = system_of(&reports, system).map_err(|error| UsdImportError { input: None, error })?;
    let mut records = Vec::new();
    let mut next_start = 0.0;
    for (k, (inp, angles)) in inputs.iter().zip(&parsed).enumerate() {
        let packets = angle_packets(angles, system, source);
        let (lo, hi) = match (packets.first(), packets.last()) {
            (Some(a), Some(b)) => (a.time_s, b.time_s),
            _ => continue,
        };
        let shift = next_start - lo;
        records.push(StreamRecord::Sample(SampleMark {
            id: Some(k as u64),
            role: inp.role,
            start_s: lo + shift,
            end_s: hi + shift,
        }));
        records.extend(packets.iter().map(|p| StreamRecord::Angles(AnglePacket { time_s: p.time_s + shift, ..*p })));
        next_start = hi + shift + 10.0;
    }
    let header = StreamLogHeader {
        source: Some("Crazyflie µSD-card event log (lhAngle)".into()),
        system_type: Some(system),
        ..Default::default()
    };
    Ok((StreamLog { header, records, skipped_records: 0 }, reports))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_is_zlibs() {
        // zlib.crc32(b"123456789") == 0xCBF43926, the CRC-32 check value
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }
}
