//! **Raw LH2 recordings** as in cflib's `lighthouse16` branch
//! (`*-rots.txt`, spec solver.md §9.3): text lines
//!
//! ```text
//! full-rotation, <bs>, a0, a1, a2, a3, a4, a5, a6, a7, <t seconds>
//! ```
//!
//! with raw (uncalibrated) LH2 sweep angles in radians: `a0..a3` the first
//! sweep (plane tilted −30°) of sensors 0..3, `a4..a7` the second sweep.
//! Any line not starting with `full-rotation` (`File size: …`, `Lost sync …`,
//! statistics) is not data: it is skipped and counted. A `full-rotation`
//! line that does not parse (wrong field count, bad number, id > 15) is
//! skipped and counted separately, with its line number kept for reports.
//!
//! [`calibrate_recording`] applies the LH2 calibration (the firmware's model,
//! `lhgeo_geometry::calibration`, tight f64 inversion by default) and yields
//! [`AnglePacket`]s of calibrated LH1 angles, ready for
//! [`crate::grouping`]. [`import_raw`] does the whole job for a set of files:
//! static files averaged into one sample each, moving files grouped by time.

use std::collections::{BTreeMap, BTreeSet};

use lhgeo_geometry::calibration::{calibrated_bs_vectors, InversionOptions};
use lhgeo_geometry::model::Lh2Sweeps;
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, Calibration, DeckGeometry, SampleRole, Session, MAX_BASE_STATIONS};

use crate::error::{check_input_size, FormatError};
use crate::grouping::{
    average_static, group_by_time, is_static_role, with_window_for, AnglePacket, GroupingOptions, StaticBsStats,
};
use crate::stream_log::{SampleMark, StreamLog, StreamLogHeader, StreamRecord};

/// The marker starting every data line.
pub const RAW_DATA_PREFIX: &str = "full-rotation";

/// One data line: a full rotation of one base station seen by all four sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawRotation {
    /// 1-based line number in the file.
    pub line: usize,
    /// Base-station id.
    pub bs: BsId,
    /// Raw sweep angles, rad: `sweeps[0]` first sweep of sensors 0..3, `sweeps[1]` second sweep.
    pub sweeps: [[f64; 4]; 2],
    /// Time stamp, s.
    pub time_s: f64,
}

/// A parsed raw recording.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RawRecording {
    /// The data lines in file order.
    pub rotations: Vec<RawRotation>,
    /// Number of non-data lines skipped (blank lines included).
    pub skipped_lines: usize,
    /// Malformed data lines: line number and reason (all of them).
    pub malformed: Vec<(usize, String)>,
}

fn parse_line(line: &str, lineno: usize) -> Result<RawRotation, String> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != 11 {
        return Err(format!("expected 11 comma-separated fields, found {}", fields.len()));
    }
    // Compared as written, at full width: narrowing first (`as usize` is
    // 32 bits on wasm32) would turn 4294967297 into 1.
    let id = fields[1];
    let digits = id.strip_prefix('-').unwrap_or(id);
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("base-station id {id:?} is not an integer"));
    }
    let bs = match id.parse::<u64>() {
        Ok(bs) if bs < MAX_BASE_STATIONS as u64 => bs,
        _ => return Err(format!("base-station id {id} out of range 0..=15")),
    };
    let mut v = [0.0f64; 9];
    for (i, f) in fields[2..].iter().enumerate() {
        let x: f64 = f.parse().map_err(|_| format!("field {} ({f:?}) is not a number", i + 3))?;
        if !x.is_finite() {
            return Err(format!("field {} ({f:?}) is not finite", i + 3));
        }
        v[i] = x;
    }
    Ok(RawRotation {
        line: lineno,
        bs: bs as BsId,
        sweeps: [[v[0], v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]]],
        time_s: v[8],
    })
}

/// Parse a raw recording. Never fails: bad lines are skipped and counted.
pub fn parse_raw_lh2(text: &str) -> RawRecording {
    let mut rec = RawRecording::default();
    for (i, line) in text.lines().enumerate() {
        let lineno = i + 1;
        let t = line.trim();
        if !t.starts_with(RAW_DATA_PREFIX) {
            rec.skipped_lines += 1;
            continue;
        }
        match parse_line(t, lineno) {
            Ok(r) => rec.rotations.push(r),
            Err(reason) => rec.malformed.push((lineno, reason)),
        }
    }
    rec
}

/// Whether a text looks like a raw LH2 recording (a data line within the first 50 lines).
pub fn looks_like_raw_lh2(text: &str) -> bool {
    text.lines().take(50).any(|l| l.trim_start().starts_with(RAW_DATA_PREFIX))
}

/// Calibrated packets of a recording, plus the ids that had no calibration
/// (their rotations are left out, as the firmware streams only calibrated
/// base stations).
pub fn calibrate_recording(
    rec: &RawRecording,
    calibs: &BTreeMap<BsId, Calibration>,
    inversion: &InversionOptions,
) -> (Vec<AnglePacket>, BTreeSet<BsId>) {
    let mut missing = BTreeSet::new();
    let mut out = Vec::with_capacity(rec.rotations.len());
    for r in &rec.rotations {
        let Some(c) = calibs.get(&r.bs) else {
            missing.insert(r.bs);
            continue;
        };
        let raw = [0, 1, 2, 3].map(|s| Lh2Sweeps { first: r.sweeps[0][s], second: r.sweeps[1][s] });
        out.push(AnglePacket {
            time_s: r.time_s,
            bs: r.bs,
            angles: calibrated_bs_vectors(c, &raw, inversion),
            matched: None,
        });
    }
    (out, missing)
}

/// Time every sweep of the moving samples' packets (`TimedObservation::
/// sweep_offsets_s`) from the raw angles, which the calibrations give back
/// exactly from the calibrated ones (the forward model of
/// `lhgeo_geometry::calibration`): a packet's time is taken as the instant
/// its second sweep crossed the deck (`lhgeo_geometry::model::
/// lh2_sweep_offsets_s`). Packets of stations without a calibration are
/// left untimed (their sample then stays one instant per packet).
///
/// Why the raw angles: the rotor's phase at a crossing is the raw angle; a
/// station's calibration corrects where its planes are, up to ±0.1 rad on
/// the real hall's stations (the tilt terms), i.e. ±0.36 ms of the 6.5 ms
/// between the sweeps.
pub fn add_lh2_sweep_offsets(session: &mut Session, calibs: &BTreeMap<BsId, Calibration>) {
    for s in &mut session.samples {
        for o in &mut s.observations {
            let (Some(c), Some(period)) = (calibs.get(&o.bs), lhgeo_geometry::model::lh2_rotor_period_s(o.bs)) else {
                continue;
            };
            let raw = lhgeo_geometry::calibration::raw_of_bs_vectors(c, &o.angles);
            o.sweep_offsets_s = Some(lhgeo_geometry::model::lh2_sweep_offsets_s(&raw, period));
        }
    }
}

/// One input file of [`import_raw`].
#[derive(Clone, Copy, Debug)]
pub struct RawInput<'a> {
    /// A name for messages (e.g. the file name).
    pub name: &'a str,
    /// The file's text.
    pub text: &'a str,
    /// What the file's samples are: static roles are averaged into one
    /// sample, `Space`/`Verification` are grouped by the time window.
    pub role: SampleRole,
}

/// What [`import_raw`] did with one file.
#[derive(Clone, Debug, PartialEq)]
pub struct RawFileReport {
    /// The input's name.
    pub name: String,
    /// Its role.
    pub role: SampleRole,
    /// Data lines read.
    pub rotations: usize,
    /// Non-data lines skipped.
    pub skipped_lines: usize,
    /// Malformed data lines skipped (line, reason).
    pub malformed: Vec<(usize, String)>,
    /// Base stations without calibration (their lines are unused).
    pub uncalibrated_bs: BTreeSet<BsId>,
    /// Samples produced (1 for a static file).
    pub samples: usize,
    /// Static files: per base-station counts of the average.
    pub static_stats: BTreeMap<BsId, StaticBsStats>,
}

/// Raw recordings + calibrations → a [`Session`] (default deck) and a
/// report per file. Fails when a static file yields fewer than
/// `opts.min_bs` base stations or a file has no data line.
pub fn import_raw(
    inputs: &[RawInput<'_>],
    calibs: &BTreeMap<BsId, Calibration>,
    opts: &GroupingOptions,
) -> Result<(Session, Vec<RawFileReport>), FormatError> {
    let inversion = InversionOptions::default();
    let mut session = Session { deck: DeckGeometry::default(), samples: Vec::new() };
    let mut reports = Vec::new();
    for inp in inputs {
        check_input_size(inp.text.len())?;
        let rec = parse_raw_lh2(inp.text);
        if rec.rotations.is_empty() {
            return Err(FormatError::NoData {
                what: format!(
                    "{}: no `{RAW_DATA_PREFIX}` data line ({} other lines)",
                    inp.name,
                    rec.skipped_lines + rec.malformed.len()
                ),
            });
        }
        let (packets, missing) = calibrate_recording(&rec, calibs, &inversion);
        let mut report = RawFileReport {
            name: inp.name.to_string(),
            role: inp.role,
            rotations: rec.rotations.len(),
            skipped_lines: rec.skipped_lines,
            malformed: rec.malformed,
            uncalibrated_bs: missing,
            samples: 0,
            static_stats: BTreeMap::new(),
        };
        if is_static_role(inp.role) {
            let avg = average_static(&packets, inp.role, opts);
            if avg.sample.angles.len() < opts.min_bs {
                return Err(FormatError::NoData {
                    what: format!(
                        "{}: static sample has {} base station(s) with ≥ {} good packets, need {}",
                        inp.name,
                        avg.sample.angles.len(),
                        opts.static_min_packets_per_bs,
                        opts.min_bs
                    ),
                });
            }
            report.samples = 1;
            report.static_stats = avg.per_bs;
            session.samples.push(avg.sample);
        } else {
            let timed = GroupingOptions { window_periods: crate::grouping::SWEEP_TIMED_WINDOW_PERIODS, ..opts.clone() };
            let samples = group_by_time(&packets, inp.role, &with_window_for(&packets, &timed));
            report.samples = samples.len();
            let mut moving = Session { deck: session.deck, samples };
            add_lh2_sweep_offsets(&mut moving, calibs);
            session.samples.extend(moving.samples);
        }
        reports.push(report);
    }
    Ok((session, reports))
}

/// Raw recordings + calibrations → a stream log: every calibrated packet
/// with its time, and one sample mark per file over its time range, so a
/// reader groups them (static roles averaged, moving roles by the window it
/// chooses) exactly as from a live capture. Each file has its own clock: a
/// file's times are shifted to start 10 s after the previous file's end
/// (differences within a file, all the motion model needs, are kept
/// exactly). Reports as [`import_raw`] (`samples` = 0: not grouped yet).
pub fn import_raw_stream_log(
    inputs: &[RawInput<'_>],
    calibs: &BTreeMap<BsId, Calibration>,
) -> Result<(StreamLog, Vec<RawFileReport>), FormatError> {
    let inversion = InversionOptions::default();
    let mut records = Vec::new();
    let mut reports = Vec::new();
    let mut next_start = 0.0;
    for (k, inp) in inputs.iter().enumerate() {
        check_input_size(inp.text.len())?;
        let rec = parse_raw_lh2(inp.text);
        if rec.rotations.is_empty() {
            return Err(FormatError::NoData {
                what: format!(
                    "{}: no `{RAW_DATA_PREFIX}` data line ({} other lines)",
                    inp.name,
                    rec.skipped_lines + rec.malformed.len()
                ),
            });
        }
        let (mut packets, missing) = calibrate_recording(&rec, calibs, &inversion);
        lhgeo_geometry::ordered::sort_by(&mut packets, |a, b| a.time_s.total_cmp(&b.time_s));
        let (lo, hi) = match (packets.first(), packets.last()) {
            (Some(a), Some(b)) => (a.time_s, b.time_s),
            _ => (0.0, 0.0),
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
        reports.push(RawFileReport {
            name: inp.name.to_string(),
            role: inp.role,
            rotations: rec.rotations.len(),
            skipped_lines: rec.skipped_lines,
            malformed: rec.malformed,
            uncalibrated_bs: missing,
            samples: 0,
            static_stats: BTreeMap::new(),
        });
    }
    // the calibrations go along: with them the reader times every sweep
    let used: BTreeSet<BsId> = records
        .iter()
        .filter_map(|r| if let StreamRecord::Angles(p) = r { Some(p.bs) } else { None })
        .collect_by_insert();
    let calibrations = calibs.iter().filter(|(b, _)| used.contains(b)).map(|(b, c)| (*b, *c)).collect();
    let header = StreamLogHeader { source: Some("raw LH2 recordings".into()), calibrations, ..Default::default() };
    Ok((StreamLog { header, records, skipped_records: 0 }, reports))
}
