//! The calibration-session document: every sample the user kept, with a
//! stable id, its role, angles, the raw packets it was made from and how it
//! was captured; the exclusions the user chose; the x-axis distance and the
//! system type. It changes only through [`Edit`]s, each of which can be
//! undone and redone without limit. Serde (JSON) round-trips it exactly,
//! history included, so an autosave restores the same session.
//!
//! ## Rules an edit applies
//! * A new sample must see at least `min_stations` (2) stations
//!   ([`Refusal::TooFewStations`]).
//! * A new **x-axis** sample must share a station with the origin sample, when
//!   there is one ([`Refusal::XAxisNotLinked`]).
//! * There is one origin and one x-axis sample, as in cfclient: capturing a
//!   new one replaces the old (reported in [`EditOutcome::replaced`],
//!   undoable). Changing another sample's role to origin or x-axis while one
//!   exists is refused ([`EditError::RoleTaken`]) instead of silently
//!   deleting it.
//! * Exclusions hide data from the solve without deleting it: a whole base
//!   station, or one (sample, station) observation.
//!
//! ## Into the solver and out to files
//! [`CalibrationDoc::to_geometry_input`] gives the `lhgeo_geometry::Session`
//! to solve, with exclusions applied, plus the map from the session's sample
//! index to the doc's [`SampleId`]. Exports: cflib session YAML
//! ([`CalibrationDoc::to_session_yaml`]) and the lhgeo stream log
//! ([`CalibrationDoc::to_stream_log`]); imports from a parsed session or a
//! stream log.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use lhgeo_formats::grouping::{average_static, group_moving, is_static_role};
use lhgeo_formats::stream_log::MarkReport;
use lhgeo_formats::{
    write_session_yaml, AnglePacket, FormatError, GroupingOptions, SampleMark, StreamLog, StreamLogHeader, StreamRecord,
};
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, BsVectors, DeckGeometry, Sample, SampleRole, Session, SystemType};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::outcome::{check_stations, role_label, station_label, CaptureWarning, Captured, Refusal};

/// Stable id of a sample in a [`CalibrationDoc`]: never reused, kept by
/// undo/redo, saved with the document.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct SampleId(pub u64);

impl fmt::Display for SampleId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "#{}", self.0)
    }
}

/// How a sample was captured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CaptureSource {
    /// The user pressed the button (or its keyboard shortcut).
    Button,
    /// The hands-free gyro gesture.
    Gesture,
    /// Continuous mode kept it when the drone was still.
    Continuous,
    /// Read from a file.
    Imported,
}

/// One sample of the document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DocSample {
    /// Stable id.
    pub id: SampleId,
    /// What the sample is for.
    pub role: SampleRole,
    /// Calibrated LH1 angles per station, as captured (no exclusions applied).
    pub angles: BTreeMap<BsId, BsVectors>,
    /// Receive time of its first packet, s (the packets' clock), when known.
    pub time_s: Option<f64>,
    /// The raw packets it was made from, in receive order (empty for samples
    /// imported from a cflib session file).
    pub packets: Vec<AnglePacket>,
    /// How it was captured.
    pub source: CaptureSource,
    /// Stations whose observation in this sample the user excluded.
    pub excluded: BTreeSet<BsId>,
    /// Warnings from the capture.
    pub warnings: Vec<CaptureWarning>,
}

impl DocSample {
    /// The angles the solve uses: without this sample's excluded observations
    /// and without the document's excluded stations.
    pub fn used_angles(&self, excluded_stations: &BTreeSet<BsId>) -> BTreeMap<BsId, BsVectors> {
        self.angles
            .iter()
            .filter(|(bs, _)| !self.excluded.contains(bs) && !excluded_stations.contains(bs))
            .map(|(&bs, v)| (bs, *v))
            .collect_by_insert()
    }
}

/// A sample to add: what a capture produced, or what a file held.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NewSample {
    /// What the sample is for.
    pub role: SampleRole,
    /// Calibrated angles per station.
    pub angles: BTreeMap<BsId, BsVectors>,
    /// Receive time of its first packet, s.
    pub time_s: Option<f64>,
    /// Raw packets it was made from.
    pub packets: Vec<AnglePacket>,
    /// How it was captured.
    pub source: CaptureSource,
    /// Warnings from the capture.
    pub warnings: Vec<CaptureWarning>,
}

impl NewSample {
    /// From a capture's result.
    pub fn from_captured(c: Captured, source: CaptureSource) -> Self {
        NewSample {
            role: c.sample.role,
            angles: c.sample.angles,
            time_s: c.sample.time_s,
            packets: c.packets,
            source,
            warnings: c.warnings,
        }
    }

    /// From a bare sample (no packets).
    pub fn from_sample(s: Sample, source: CaptureSource) -> Self {
        NewSample {
            role: s.role,
            angles: s.angles,
            time_s: s.time_s,
            packets: Vec::new(),
            source,
            warnings: Vec::new(),
        }
    }
}

/// A change to the document; every one can be undone.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
// Externally tagged: an internally tagged enum cannot hold the integer-keyed
// angle maps in JSON (serde buffers them with string keys).
#[serde(rename_all = "kebab-case")]
pub enum Edit {
    /// Add a sample (an origin or x-axis sample replaces the existing one).
    AddSample(NewSample),
    /// Delete a sample.
    DeleteSample(SampleId),
    /// Change a sample's role.
    ChangeRole {
        /// The sample.
        id: SampleId,
        /// Its new role.
        role: SampleRole,
    },
    /// Leave a base station out of the solve (all its observations).
    ExcludeStation(BsId),
    /// Use an excluded base station again.
    RestoreStation(BsId),
    /// Leave one station's observation in one sample out of the solve.
    ExcludeObservation {
        /// The sample.
        id: SampleId,
        /// The station.
        bs: BsId,
    },
    /// Use an excluded observation again.
    RestoreObservation {
        /// The sample.
        id: SampleId,
        /// The station.
        bs: BsId,
    },
    /// Distance of the x-axis sample from the origin, m.
    SetXAxisDistance(f64),
}

/// Why an edit was not applied (the document is unchanged).
#[derive(Clone, Debug, PartialEq, Error, Serialize, Deserialize)]
#[non_exhaustive]
pub enum EditError {
    /// The new sample is refused (see the refusal's text).
    #[error("{0}")]
    Refused(Refusal),
    /// No sample with this id.
    #[error("sample {0} is not in the session (deleted?)")]
    UnknownSample(SampleId),
    /// The sample has no observation from this station.
    #[error("sample {id} has no observation from base station {}", station_label(*bs))]
    UnknownObservation {
        /// The sample.
        id: SampleId,
        /// The station.
        bs: BsId,
    },
    /// Another sample already has this single-sample role.
    #[error("sample {by} is already the {} sample; delete it or change its role first", role_label(*role))]
    RoleTaken {
        /// The role.
        role: SampleRole,
        /// The sample holding it.
        by: SampleId,
    },
    /// The x-axis distance is not a positive finite number.
    #[error("the x-axis distance must be a positive number of metres, not {0}")]
    InvalidDistance(f64),
}

impl From<Refusal> for EditError {
    fn from(r: Refusal) -> Self {
        EditError::Refused(r)
    }
}

/// What an applied edit did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EditOutcome {
    /// False when the edit changed nothing (e.g. excluding an excluded
    /// station); such edits are not recorded for undo.
    pub changed: bool,
    /// Id of the sample an [`Edit::AddSample`] added.
    pub added: Option<SampleId>,
    /// Id of the origin / x-axis sample the new one replaced.
    pub replaced: Option<SampleId>,
}

/// Whether an export leaves out what the user excluded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Exclusions {
    /// Leave excluded stations and observations out (what the solve sees).
    Apply,
    /// Write everything that was captured.
    Keep,
}

/// A solver input built from the document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeometryInput {
    /// The session to solve, exclusions applied; samples in document order.
    pub session: Session,
    /// `ids[i]` is the document id of `session.samples[i]`.
    pub ids: Vec<SampleId>,
    /// The x-axis distance, m (`EstimateOptions::reference_distance_m`).
    pub reference_distance_m: f64,
}

impl GeometryInput {
    /// Document id of session sample `index`.
    pub fn id_of(&self, index: usize) -> Option<SampleId> {
        self.ids.get(index).copied()
    }

    /// Session index of document sample `id`.
    pub fn index_of(&self, id: SampleId) -> Option<usize> {
        self.ids.iter().position(|&i| i == id)
    }
}

/// Low-level, invertible changes; an edit is a list of them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum Op {
    Insert { index: usize, sample: Box<DocSample> },
    Remove { id: SampleId },
    SetRole { id: SampleId, role: SampleRole },
    StationExcluded { bs: BsId, excluded: bool },
    ObservationExcluded { id: SampleId, bs: BsId, excluded: bool },
    Distance { metres: f64 },
}

/// One undoable step: `forward` redoes it, `backward` undoes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Step {
    forward: Vec<Op>,
    backward: Vec<Op>,
}

fn default_distance() -> f64 {
    1.0
}

fn default_min_stations() -> usize {
    2
}

/// The calibration session (module docs). Serde; `Clone` and `PartialEq`
/// for the page's state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationDoc {
    deck: DeckGeometry,
    system_type: SystemType,
    #[serde(default = "default_distance")]
    x_axis_distance_m: f64,
    #[serde(default = "default_min_stations")]
    min_stations: usize,
    samples: Vec<DocSample>,
    #[serde(default)]
    excluded_stations: BTreeSet<BsId>,
    next_id: u64,
    #[serde(default)]
    revision: u64,
    #[serde(default)]
    undo: Vec<Step>,
    #[serde(default)]
    redo: Vec<Step>,
}

impl Default for CalibrationDoc {
    fn default() -> Self {
        CalibrationDoc::new(SystemType::default(), DeckGeometry::default())
    }
}

impl CalibrationDoc {
    /// An empty session for `system_type`, x-axis distance 1 m.
    pub fn new(system_type: SystemType, deck: DeckGeometry) -> Self {
        CalibrationDoc {
            deck,
            system_type,
            x_axis_distance_m: 1.0,
            min_stations: 2,
            samples: Vec::new(),
            excluded_stations: BTreeSet::new(),
            next_id: 0,
            revision: 0,
            undo: Vec::new(),
            redo: Vec::new(),
        }
    }

    /// Deck sensor positions.
    pub fn deck(&self) -> &DeckGeometry {
        &self.deck
    }

    /// Lighthouse system the samples were taken in.
    pub fn system_type(&self) -> SystemType {
        self.system_type
    }

    /// Take samples in `t` from now on, if there are none yet: samples of
    /// one system cannot be solved with another's model. Returns whether
    /// the session is (now) in `t`.
    pub fn adopt_system_type(&mut self, t: SystemType) -> bool {
        if self.samples.is_empty() {
            self.system_type = t;
        }
        self.system_type == t
    }

    /// Distance of the x-axis sample from the origin, m.
    pub fn x_axis_distance_m(&self) -> f64 {
        self.x_axis_distance_m
    }

    /// Stations a new sample must see (2).
    pub fn min_stations(&self) -> usize {
        self.min_stations
    }

    /// Samples in recording order.
    pub fn samples(&self) -> &[DocSample] {
        &self.samples
    }

    /// The sample with this id.
    pub fn sample(&self, id: SampleId) -> Option<&DocSample> {
        self.samples.iter().find(|s| s.id == id)
    }

    /// The first sample of `role` (the origin and x-axis are unique).
    pub fn sample_of_role(&self, role: SampleRole) -> Option<&DocSample> {
        self.samples.iter().find(|s| s.role == role)
    }

    /// The step the guided capture is at: the first missing reference role
    /// (origin, then x-axis, then xy-plane), else [`SampleRole::Space`].
    pub fn next_role(&self) -> SampleRole {
        [SampleRole::Origin, SampleRole::XAxis, SampleRole::XyPlane]
            .into_iter()
            .find(|r| self.sample_of_role(*r).is_none())
            .unwrap_or(SampleRole::Space)
    }

    /// Per station, how many samples observe it (all roles, exclusions not
    /// applied): the "samples seen" count of the station table.
    pub fn station_sample_counts(&self) -> BTreeMap<BsId, usize> {
        let mut out = BTreeMap::new();
        for s in &self.samples {
            for bs in s.angles.keys() {
                *out.entry(*bs).or_default() += 1;
            }
        }
        out
    }

    /// Stations left out of the solve.
    pub fn excluded_stations(&self) -> &BTreeSet<BsId> {
        &self.excluded_stations
    }

    /// Counts every change (edits, undo, redo): a cheap "has it changed" for
    /// autosave and re-solve.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Whether [`CalibrationDoc::undo`] would do something.
    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    /// Whether [`CalibrationDoc::redo`] would do something.
    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    /// Would `sample` be accepted as a new sample? The checks of
    /// [`Edit::AddSample`] (station count, x-axis linked to the origin)
    /// without changing anything.
    pub fn check_new_sample(&self, role: SampleRole, angles: &BTreeMap<BsId, BsVectors>) -> Result<(), Refusal> {
        check_stations(role, angles, self.min_stations)?;
        if role == SampleRole::XAxis {
            if let Some(origin) = self.sample_of_role(SampleRole::Origin) {
                if !angles.keys().any(|bs| origin.angles.contains_key(bs)) {
                    return Err(Refusal::XAxisNotLinked {
                        x_axis: angles.keys().copied().collect(),
                        origin: origin.angles.keys().copied().collect(),
                    });
                }
            }
        }
        Ok(())
    }

    fn index_of(&self, id: SampleId) -> Result<usize, EditError> {
        self.samples.iter().position(|s| s.id == id).ok_or(EditError::UnknownSample(id))
    }

    /// Apply an edit: `Ok` with what it did (recorded for undo when it
    /// changed something; the redo list is then cleared), or `Err` with the
    /// document unchanged.
    pub fn apply(&mut self, edit: Edit) -> Result<EditOutcome, EditError> {
        let mut outcome = EditOutcome::default();
        let step = match edit {
            Edit::AddSample(ns) => {
                self.check_new_sample(ns.role, &ns.angles)?;
                let id = SampleId(self.next_id);
                self.next_id += 1;
                let mut forward = Vec::new();
                let mut backward = vec![Op::Remove { id }];
                if matches!(ns.role, SampleRole::Origin | SampleRole::XAxis) {
                    if let Some(index) = self.samples.iter().position(|s| s.role == ns.role) {
                        let old = self.samples[index].clone();
                        outcome.replaced = Some(old.id);
                        forward.push(Op::Remove { id: old.id });
                        backward.push(Op::Insert { index, sample: Box::new(old) });
                    }
                }
                let sample = DocSample {
                    id,
                    role: ns.role,
                    angles: ns.angles,
                    time_s: ns.time_s,
                    packets: ns.packets,
                    source: ns.source,
                    excluded: BTreeSet::new(),
                    warnings: ns.warnings,
                };
                let index = self.samples.len() - usize::from(outcome.replaced.is_some());
                forward.push(Op::Insert { index, sample: Box::new(sample) });
                outcome.added = Some(id);
                Step { forward, backward }
            }
            Edit::DeleteSample(id) => {
                let index = self.index_of(id)?;
                let old = self.samples[index].clone();
                Step { forward: vec![Op::Remove { id }], backward: vec![Op::Insert { index, sample: Box::new(old) }] }
            }
            Edit::ChangeRole { id, role } => {
                let index = self.index_of(id)?;
                let s = &self.samples[index];
                if s.role == role {
                    return Ok(outcome);
                }
                if matches!(role, SampleRole::Origin | SampleRole::XAxis) {
                    if let Some(other) = self.samples.iter().find(|o| o.role == role) {
                        return Err(EditError::RoleTaken { role, by: other.id });
                    }
                }
                self.check_new_sample(role, &s.angles)?;
                Step { forward: vec![Op::SetRole { id, role }], backward: vec![Op::SetRole { id, role: s.role }] }
            }
            Edit::ExcludeStation(bs) | Edit::RestoreStation(bs) => {
                let excluded = matches!(edit, Edit::ExcludeStation(_));
                if self.excluded_stations.contains(&bs) == excluded {
                    return Ok(outcome);
                }
                Step {
                    forward: vec![Op::StationExcluded { bs, excluded }],
                    backward: vec![Op::StationExcluded { bs, excluded: !excluded }],
                }
            }
            Edit::ExcludeObservation { id, bs } | Edit::RestoreObservation { id, bs } => {
                let excluded = matches!(edit, Edit::ExcludeObservation { .. });
                let s = &self.samples[self.index_of(id)?];
                if !s.angles.contains_key(&bs) {
                    return Err(EditError::UnknownObservation { id, bs });
                }
                if s.excluded.contains(&bs) == excluded {
                    return Ok(outcome);
                }
                Step {
                    forward: vec![Op::ObservationExcluded { id, bs, excluded }],
                    backward: vec![Op::ObservationExcluded { id, bs, excluded: !excluded }],
                }
            }
            Edit::SetXAxisDistance(metres) => {
                if !(metres.is_finite() && metres > 0.0) {
                    return Err(EditError::InvalidDistance(metres));
                }
                if metres == self.x_axis_distance_m {
                    return Ok(outcome);
                }
                Step {
                    forward: vec![Op::Distance { metres }],
                    backward: vec![Op::Distance { metres: self.x_axis_distance_m }],
                }
            }
        };
        self.run(&step.forward);
        self.undo.push(step);
        self.redo.clear();
        outcome.changed = true;
        Ok(outcome)
    }

    /// Undo the last applied edit; false when there is none.
    pub fn undo(&mut self) -> bool {
        let Some(step) = self.undo.pop() else { return false };
        self.run(&step.backward);
        self.redo.push(step);
        true
    }

    /// Redo the last undone edit; false when there is none.
    pub fn redo(&mut self) -> bool {
        let Some(step) = self.redo.pop() else { return false };
        self.run(&step.forward);
        self.undo.push(step);
        true
    }

    // Ops were built against the state they are run on (apply checks first,
    // undo/redo replay in stack order), so every lookup succeeds; a miss
    // would be a bug here and is skipped rather than panicking.
    fn run(&mut self, ops: &[Op]) {
        for op in ops {
            match op {
                Op::Insert { index, sample } => {
                    let i = (*index).min(self.samples.len());
                    self.samples.insert(i, (**sample).clone());
                }
                Op::Remove { id } => self.samples.retain(|s| s.id != *id),
                Op::SetRole { id, role } => {
                    if let Some(s) = self.samples.iter_mut().find(|s| s.id == *id) {
                        s.role = *role;
                    }
                }
                Op::StationExcluded { bs, excluded } => {
                    if *excluded {
                        self.excluded_stations.insert(*bs);
                    } else {
                        self.excluded_stations.remove(bs);
                    }
                }
                Op::ObservationExcluded { id, bs, excluded } => {
                    if let Some(s) = self.samples.iter_mut().find(|s| s.id == *id) {
                        if *excluded {
                            s.excluded.insert(*bs);
                        } else {
                            s.excluded.remove(bs);
                        }
                    }
                }
                Op::Distance { metres } => self.x_axis_distance_m = *metres,
            }
        }
        self.revision += 1;
    }

    /// The solver input: every sample in document order with its excluded
    /// stations and observations left out, the map back to sample ids, and
    /// the x-axis distance.
    pub fn to_geometry_input(&self) -> GeometryInput {
        let samples = self
            .samples
            .iter()
            .map(|s| Sample::new(s.role, s.used_angles(&self.excluded_stations), s.time_s))
            .collect();
        GeometryInput {
            session: Session { deck: self.deck, samples },
            ids: self.samples.iter().map(|s| s.id).collect(),
            reference_distance_m: self.x_axis_distance_m,
        }
    }

    /// The session as cflib geometry-estimation YAML (cfclient reads it),
    /// exclusions applied: the file has no way to mark them.
    pub fn to_session_yaml(&self) -> Result<String, FormatError> {
        write_session_yaml(&self.to_geometry_input().session)
    }

    /// The session as an lhgeo stream log: every sample's raw packets in
    /// receive order, then one `sample` mark per sample (id = [`SampleId`],
    /// range = its packets' first to last receive time). A sample without
    /// packets (imported from YAML) is written as a burst of identical
    /// packets of its angles at made-up times after the last real packet, as
    /// `StreamLog::from_session` does. Reading the log back with the same
    /// grouping options gives the same samples, as long as samples' time
    /// ranges do not overlap (two captures at the same moment).
    pub fn to_stream_log(&self, exclusions: Exclusions) -> StreamLog {
        let keep = |s: &DocSample, bs: BsId| {
            exclusions == Exclusions::Keep || (!s.excluded.contains(&bs) && !self.excluded_stations.contains(&bs))
        };
        let mut packets: Vec<AnglePacket> = Vec::new();
        let mut marks = Vec::new();
        let last_real = self
            .samples
            .iter()
            .flat_map(|s| s.packets.iter().map(|p| p.time_s))
            .filter(|t| t.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        let mut synthetic_t = if last_real.is_finite() { last_real.floor() + 1.0 } else { 0.0 };
        for s in &self.samples {
            let mine: Vec<AnglePacket> = if s.packets.is_empty() {
                let t0 = synthetic_t;
                synthetic_t += 1.0;
                (0..lhgeo_formats::stream_log::SYNTHETIC_COPIES)
                    .flat_map(|k| {
                        s.angles.iter().map(move |(&bs, v)| AnglePacket {
                            time_s: t0 + 1e-4 * k as f64,
                            bs,
                            angles: *v,
                            matched: None,
                        })
                    })
                    .collect()
            } else {
                s.packets.clone()
            };
            let times = mine.iter().map(|p| p.time_s).filter(|t| t.is_finite());
            let start = times.clone().fold(f64::INFINITY, f64::min);
            let end = times.fold(f64::NEG_INFINITY, f64::max);
            if start.is_finite() {
                marks.push(SampleMark { id: Some(s.id.0), role: s.role, start_s: start, end_s: end });
            }
            packets.extend(mine.into_iter().filter(|p| keep(s, p.bs)));
        }
        // One stream: sorted by time (stable), a packet shared by two samples once.
        lhgeo_geometry::ordered::sort_by(&mut packets, |a, b| a.time_s.total_cmp(&b.time_s));
        packets.dedup();
        let mut records: Vec<StreamRecord> = packets.into_iter().map(StreamRecord::Angles).collect();
        records.extend(marks.into_iter().map(StreamRecord::Sample));
        StreamLog {
            header: StreamLogHeader { system_type: Some(self.system_type), deck: self.deck, ..Default::default() },
            records,
            skipped_records: 0,
        }
    }

    fn push_imported(&mut self, ns: NewSample) {
        let id = SampleId(self.next_id);
        self.next_id += 1;
        self.samples.push(DocSample {
            id,
            role: ns.role,
            angles: ns.angles,
            time_s: ns.time_s,
            packets: ns.packets,
            source: CaptureSource::Imported,
            excluded: BTreeSet::new(),
            warnings: ns.warnings,
        });
    }

    /// A document holding a parsed session's samples as they are (source
    /// [`CaptureSource::Imported`], no packets, no history). File contents
    /// are not refused: what the estimator cannot use it reports itself.
    pub fn from_session(session: &Session, system_type: SystemType) -> Self {
        let mut doc = CalibrationDoc::new(system_type, session.deck);
        for s in &session.samples {
            doc.push_imported(NewSample::from_sample(s.clone(), CaptureSource::Imported));
        }
        doc
    }

    /// A document from a stream log: per active mark, its packets averaged
    /// (static roles) or grouped (moving roles) with `grouping`, as
    /// `StreamLog::to_session` does, each sample keeping its packets. The
    /// system type is the header's (LH2 when absent). The reports say what
    /// became of each mark, including marks that gave no sample.
    pub fn from_stream_log(log: &StreamLog, grouping: &GroupingOptions) -> (Self, Vec<MarkReport>) {
        let mut doc = CalibrationDoc::new(log.header.system_type.unwrap_or_default(), log.header.deck);
        let packets = log.packets();
        let mut reports = Vec::new();
        for mark in log.active_marks() {
            let inside: Vec<AnglePacket> =
                packets.iter().filter(|p| p.time_s >= mark.start_s && p.time_s <= mark.end_s).copied().collect();
            let mut report = MarkReport { mark, packets: inside.len(), samples: 0, problem: None };
            if inside.is_empty() {
                report.problem = Some("no packets in its time range".into());
            } else if is_static_role(mark.role) {
                let avg = average_static(&inside, mark.role, grouping);
                if avg.sample.angles.len() >= grouping.min_bs {
                    report.samples = 1;
                    let mut ns = NewSample::from_sample(avg.sample, CaptureSource::Imported);
                    ns.packets = inside;
                    doc.push_imported(ns);
                } else {
                    report.problem = Some(format!(
                        "{} base station(s) with ≥ {} good packets, need {}",
                        avg.sample.angles.len(),
                        grouping.static_min_packets_per_bs,
                        grouping.min_bs
                    ));
                }
            } else {
                let samples = group_moving(&inside, mark.role, grouping);
                report.samples = samples.len();
                if samples.is_empty() {
                    report.problem = Some(format!("no group with ≥ {} base stations", grouping.min_bs));
                }
                let starts: Vec<f64> = samples.iter().map(|s| s.time_s.unwrap_or(f64::NEG_INFINITY)).collect();
                for (k, s) in samples.into_iter().enumerate() {
                    let from = starts[k];
                    let to = starts.get(k + 1).copied().unwrap_or(f64::INFINITY);
                    let mut ns = NewSample::from_sample(s, CaptureSource::Imported);
                    ns.packets = inside.iter().filter(|p| p.time_s >= from && p.time_s < to).copied().collect();
                    doc.push_imported(ns);
                }
            }
            reports.push(report);
        }
        (doc, reports)
    }
}
