//! A solve as a resumable state machine.
//!
//! The worker calls [`Job::step`] repeatedly, yielding to its event loop
//! between slices, so `Cancel` messages are seen while a solve runs and every
//! step reports [`Progress`]. Portable: runs (and is tested) natively too.
//!
//! A job either reads a file (cflib session YAML, lhgeo stream log, or a
//! system config, which is shown without solving), imports a raw LH2
//! recording (its `-rots.txt` files with their roles and the calibration
//! YAML, as `lhgeo import-raw`), or takes a session as data (the live
//! capture), then runs the geometry crate's stepwise
//! [`Estimator`] (one LM iteration per step while refining). When it is done
//! the estimator is kept ([`Kept`]) so that the next solve of the same
//! session, with samples added or edited, warm-starts, and so that
//! suggestions come from the same linearisation.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use lhgeo_formats::{detect, parse_system_config, text_of, write_system_config, FileKind, SessionYamlReader};
use lhgeo_formats::{import_raw, GroupingOptions, RawInput, StreamLog, StreamLogReader, SystemConfigFile};
use lhgeo_geometry::diagnostics::{evaluate, station_residual_ss};
use lhgeo_geometry::estimate::{EstimateError, EstimateOptions, Estimator, Solution, Stage as EstStage};
use lhgeo_geometry::initial::InitialError;
use lhgeo_geometry::lesson::Lesson;
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::single::single_bs_geometries;
use lhgeo_geometry::usable::{assess, assess_single_station, UsableLimits};
use lhgeo_geometry::{BsId, Calibration, DeckGeometry, Pose, Sample, SampleRole, Session, SystemConfig, SystemType};
use nalgebra::Vector3;

use crate::messages::{
    BsRow, Candidate, CostPoint, Ending, JobError, JobResult, Outcome, Progress, RawFile, RawFileNote, SampleRow,
    SessionInput, Stage, StationCheck, StationNote, Suggestion,
};

/// What one call of [`Job::step`] produced.
#[derive(Debug)]
pub enum StepOutcome {
    /// More work to do.
    Progress(Progress),
    /// Finished.
    Done(Box<JobResult>),
    /// The input cannot be used; nothing else happens.
    Failed(JobError),
}

enum Phase {
    /// The file as it came: its text and kind are checked first.
    Read(Vec<u8>),
    /// Its text and kind are known; parsing is the next step.
    Parse(String, FileKind),
    /// A stream log being read, some lines per step.
    ReadLog(String, Box<StreamLogReader>),
    /// A cflib session being read, some samples per step.
    ReadSession(Box<SessionYamlReader>),
    /// A parsed stream log, to be grouped into samples.
    Group(Box<StreamLog>),
    /// A raw LH2 recording being imported: the calibration file, then one
    /// recording per step.
    ReadRaw(Box<RawRead>),
    /// The session is known; the estimator starts on the next step.
    Start(Option<Box<Solution>>),
    Solve(Box<Estimator>),
    Finished,
}

/// A running solve.
pub struct Job {
    input: SessionInput,
    phase: Phase,
    warm: bool,
    /// The estimator of a finished solve, for [`Job::take_kept`].
    kept: Option<Box<Estimator>>,
    /// The refinement's cost per LM iteration so far.
    cost_trace: Vec<CostPoint>,
    /// What a raw import found in each file, for [`Job::take_raw_notes`].
    raw_notes: Vec<RawFileNote>,
}

/// A finished solve, kept by the worker between requests.
pub struct Kept {
    /// What was solved.
    pub input: SessionInput,
    estimator: Box<Estimator>,
}

/// A raw LH2 recording on its way into a session.
struct RawRead {
    calib_name: String,
    /// The calibration file, until it is read.
    calib: Option<Vec<u8>>,
    calibs: BTreeMap<BsId, Calibration>,
    /// Recordings not read yet, in the order they become samples.
    files: VecDeque<RawFile>,
    total_bytes: usize,
    done_bytes: usize,
    session: Session,
}

/// Stream-log lines read per step: about 1.5 MB, some 20 ms natively.
const LOG_LINES_PER_STEP: usize = 10_000;

/// Session samples read per step: about 0.3 MB of cflib's YAML for samples
/// seen by 4 stations, some 10 ms natively.
const SESSION_SAMPLES_PER_STEP: usize = 300;

/// A rough, monotone completion estimate for the progress bar; `within`:
/// how far the stage is, for the stages stepped in pieces (crate docs of
/// `lhgeo_geometry::checkpoint`), 0..=1.
fn fraction(stage: Stage, iteration: usize, within: f32) -> f32 {
    match stage {
        Stage::Read => 0.01 + 0.02 * within,
        Stage::Validate => 0.04,
        Stage::InitialEstimate => 0.05 + 0.05 * within,
        Stage::Refine => 0.1 + 0.75 * (1.0 - (-(iteration as f32) / 12.0).exp()),
        Stage::Align => 0.88,
        Stage::Diagnostics => 0.9 + 0.1 * within,
    }
}

fn read_progress(within: f32) -> StepOutcome {
    StepOutcome::Progress(Progress {
        stage: Stage::Read,
        fraction: fraction(Stage::Read, 0, within),
        iteration: None,
        cost: None,
    })
}

fn options(input: &SessionInput) -> EstimateOptions {
    EstimateOptions { reference_distance_m: input.reference_distance_m, ..EstimateOptions::default() }
}

impl Job {
    /// Queues `bytes` for reading; the first [`Job::step`] parses them.
    pub fn start(file_name: &str, bytes: Vec<u8>) -> Job {
        let input = SessionInput {
            name: file_name.to_owned(),
            session: Session::default(),
            system_type: SystemType::Lh2,
            reference_distance_m: EstimateOptions::default().reference_distance_m,
            sample_ids: Vec::new(),
        };
        Job { input, phase: Phase::Read(bytes), warm: false, kept: None, cost_trace: vec![], raw_notes: vec![] }
    }

    /// Queues a raw LH2 recording: `files` (in the order their samples are
    /// to be in the session) with the system-config YAML `calib` that holds
    /// their stations' calibrations. The result is shown under `name`.
    pub fn open_raw(name: &str, files: Vec<RawFile>, calib_name: &str, calib: Vec<u8>) -> Job {
        let mut job = Job::start(name, Vec::new());
        let total_bytes = files.iter().map(|f| f.bytes.len()).sum();
        job.phase = Phase::ReadRaw(Box::new(RawRead {
            calib_name: calib_name.to_owned(),
            calib: Some(calib),
            calibs: BTreeMap::new(),
            files: files.into(),
            total_bytes,
            done_bytes: 0,
            session: Session::default(),
        }));
        job
    }

    /// Solves `input`; with `previous` (a solution whose sample indices are
    /// this session's), warm-started from it.
    pub fn solve(input: SessionInput, previous: Option<Solution>) -> Job {
        let warm = previous.is_some();
        Job {
            input,
            phase: Phase::Start(previous.map(Box::new)),
            warm,
            kept: None,
            cost_trace: vec![],
            raw_notes: vec![],
        }
    }

    /// The solve started from a previous solution.
    pub fn is_warm(&self) -> bool {
        self.warm
    }

    fn unreadable(&self, detail: impl ToString) -> StepOutcome {
        StepOutcome::Failed(JobError::UnreadableFile { file_name: self.input.name.clone(), detail: detail.to_string() })
    }

    /// `file_name` (one file of several) cannot be read.
    fn unreadable_file(file_name: &str, detail: impl ToString) -> StepOutcome {
        StepOutcome::Failed(JobError::UnreadableFile { file_name: file_name.to_owned(), detail: detail.to_string() })
    }

    fn unsolvable(&self, e: impl ToString) -> StepOutcome {
        StepOutcome::Failed(JobError::Unsolvable { file_name: self.input.name.clone(), detail: e.to_string() })
    }

    /// Requests a stop. While refining, the refinement ends at its next
    /// step and the best state so far is still aligned and reported (returns
    /// true: keep stepping to get it); anywhere else — reading, the initial
    /// estimate, the diagnostics — there is nothing worth finishing (returns
    /// false: drop the job; the worker's previous solution stays).
    pub fn cancel(&mut self) -> bool {
        match &mut self.phase {
            Phase::Solve(est) => est.cancel(),
            _ => false,
        }
    }

    /// What the raw import found in each of its files (empty for other jobs).
    pub fn take_raw_notes(&mut self) -> Vec<RawFileNote> {
        std::mem::take(&mut self.raw_notes)
    }

    /// After [`StepOutcome::Done`] of a solve: the session and its
    /// estimator, for a warm re-solve or suggestions.
    pub fn take_kept(&mut self) -> Option<Kept> {
        let estimator = self.kept.take()?;
        Some(Kept { input: self.input.clone(), estimator })
    }

    /// Does one bounded unit of work.
    pub fn step(&mut self) -> StepOutcome {
        match std::mem::replace(&mut self.phase, Phase::Finished) {
            Phase::Read(bytes) => self.read(bytes),
            Phase::Parse(text, kind) => self.parse(text, kind),
            Phase::ReadLog(text, mut reader) => match reader.read(&text, LOG_LINES_PER_STEP) {
                Ok(None) => {
                    let within = 0.8 * reader.bytes_read() as f32 / text.len().max(1) as f32;
                    self.phase = Phase::ReadLog(text, reader);
                    read_progress(within)
                }
                Ok(Some(log)) => {
                    // A stream log says which system recorded it; a cflib
                    // session does not (LH2 then, as cfclient assumes).
                    if let Some(t) = log.header.system_type {
                        self.input.system_type = t;
                    }
                    self.phase = Phase::Group(Box::new(log));
                    read_progress(0.8)
                }
                Err(e) => self.unreadable(e),
            },
            Phase::ReadSession(mut reader) => match reader.read(SESSION_SAMPLES_PER_STEP) {
                None => {
                    let within = reader.fraction();
                    self.phase = Phase::ReadSession(reader);
                    read_progress(within)
                }
                Some(Ok(s)) => {
                    self.input.session = s;
                    self.phase = Phase::Start(None);
                    read_progress(1.0)
                }
                Some(Err(e)) => self.unreadable(e),
            },
            Phase::Group(log) => {
                self.input.session = log.to_session(&GroupingOptions::default()).0;
                self.phase = Phase::Start(None);
                read_progress(1.0)
            }
            Phase::ReadRaw(raw) => self.read_raw(raw),
            Phase::Start(previous) => self.start_estimator(previous.as_deref()),
            Phase::Solve(mut est) => {
                if est.is_done() {
                    let result = match est.solution() {
                        Some(solution) => StepOutcome::Done(Box::new(self.result(solution))),
                        None => return self.unsolvable("the estimator finished without a solution"),
                    };
                    self.kept = Some(est);
                    return result;
                }
                match est.step() {
                    Ok(p) => {
                        let stage = match p.stage {
                            EstStage::InitialEstimate => Stage::InitialEstimate,
                            EstStage::Refining => Stage::Refine,
                            EstStage::Aligning => Stage::Align,
                            _ => Stage::Diagnostics,
                        };
                        self.phase = Phase::Solve(est);
                        if let (Stage::Refine, Some(cost)) = (stage, p.cost) {
                            let point = CostPoint { iteration: p.iteration as u32, round: p.round as u32, cost };
                            match self.cost_trace.last_mut() {
                                // one point per iteration: the last report of it
                                Some(last) if last.iteration == point.iteration => *last = point,
                                _ => self.cost_trace.push(point),
                            }
                        }
                        // a stepped stage without a checkpoint has just finished
                        let within = p.checkpoint.map_or(1.0, |c| c.fraction() as f32);
                        StepOutcome::Progress(Progress {
                            stage,
                            fraction: fraction(stage, p.iteration, within),
                            iteration: Some(p.iteration as u32),
                            cost: p.cost,
                        })
                    }
                    Err(e) => self.unsolvable(e),
                }
            }
            Phase::Finished => self.unreadable("the job has already finished"),
        }
    }

    /// The first step of a file: its size, encoding and kind. Parsing and
    /// grouping are steps of their own, so that a Cancel between them lands.
    fn read(&mut self, mut bytes: Vec<u8>) -> StepOutcome {
        // binary, so recognised before the bytes are read as text
        if lhgeo_formats::looks_like_usd_log(&bytes) {
            return self.read_usd_log(&bytes);
        }
        let kind = match text_of(&bytes).and_then(detect) {
            Ok(kind) => kind,
            Err(e) => return self.unreadable(e),
        };
        // the text, once, without copying the bytes (text_of has accepted them)
        if bytes.starts_with(b"\xEF\xBB\xBF") {
            bytes.drain(..3);
        }
        match String::from_utf8(bytes) {
            Ok(text) => {
                self.phase = Phase::Parse(text, kind);
                read_progress(0.0)
            }
            Err(e) => self.unreadable(e),
        }
    }

    fn parse(&mut self, text: String, kind: FileKind) -> StepOutcome {
        match kind {
            FileKind::SystemConfig => match parse_system_config(&text) {
                Ok(config) => StepOutcome::Done(Box::new(self.config_result(&config, Outcome::Loaded))),
                Err(e) => self.unreadable(e),
            },
            FileKind::RawLh2 => self.unreadable(
                "this is a raw LH2 recording, which needs its calibration file and the session's other \
                 recordings: pick or drop them all together",
            ),
            FileKind::StreamLog => match StreamLogReader::new(&text) {
                Ok(reader) => {
                    self.phase = Phase::ReadLog(text, Box::new(reader));
                    read_progress(0.0)
                }
                Err(e) => self.unreadable(e),
            },
            FileKind::UsdLog => self.read_usd_log(text.as_bytes()),
            FileKind::CflibSession => match SessionYamlReader::new(text) {
                Ok(reader) => {
                    self.phase = Phase::ReadSession(Box::new(reader));
                    read_progress(0.0)
                }
                Err(e) => self.unreadable(e),
            },
        }
    }

    /// One step of a raw import: the calibrations first, then one recording
    /// through `lhgeo_formats::import_raw` with the default grouping — what
    /// `lhgeo import-raw` does with the same files (one recording at a time
    /// gives the same session: the import treats each file on its own), so
    /// the static samples are averaged and the moving ones grouped and
    /// timed per sweep as the CLI's are.
    fn read_raw(&mut self, mut raw: Box<RawRead>) -> StepOutcome {
        if let Some(bytes) = raw.calib.take() {
            let calibs = text_of(&bytes).and_then(SystemConfigFile::parse).map(|f| f.calibs);
            match calibs {
                Ok(c) if c.is_empty() => {
                    return Self::unreadable_file(
                        &raw.calib_name,
                        "it holds no calibrations (`calibs`): the recordings need the file the \
                         stations' calibration data was saved in",
                    )
                }
                Ok(c) => raw.calibs = c,
                Err(e) => return Self::unreadable_file(&raw.calib_name, e),
            }
            self.phase = Phase::ReadRaw(raw);
            return read_progress(0.0);
        }
        let Some(file) = raw.files.pop_front() else {
            if raw.session.samples.is_empty() {
                return self.unreadable("no recordings to import");
            }
            self.input.session = std::mem::take(&mut raw.session);
            // raw `full-rotation` recordings are LH2 sweeps by definition
            self.input.system_type = SystemType::Lh2;
            self.phase = Phase::Start(None);
            return read_progress(1.0);
        };
        let text = match text_of(&file.bytes) {
            Ok(t) => t,
            Err(e) => return Self::unreadable_file(&file.name, e),
        };
        if !lhgeo_formats::raw::looks_like_raw_lh2(text) {
            return Self::unreadable_file(
                &file.name,
                "no `full-rotation, …` data line in the first 50 lines: not a raw LH2 recording",
            );
        }
        let input = RawInput { name: &file.name, text, role: file.role };
        match import_raw(&[input], &raw.calibs, &GroupingOptions::default()) {
            Ok((s, reports)) => {
                if raw.session.samples.is_empty() {
                    raw.session.deck = s.deck;
                }
                raw.session.samples.extend(s.samples);
                self.raw_notes.extend(reports.into_iter().map(|r| RawFileNote {
                    name: r.name,
                    role: r.role,
                    rotations: r.rotations,
                    skipped_lines: r.skipped_lines,
                    malformed: r.malformed.len(),
                    first_malformed: r.malformed.into_iter().next(),
                    uncalibrated: r.uncalibrated_bs.into_iter().collect(),
                    samples: r.samples,
                }));
            }
            // the import names the input in what it found missing; the name is said once
            Err(lhgeo_formats::FormatError::NoData { what }) => {
                let prefix = format!("{}: ", file.name);
                return Self::unreadable_file(&file.name, what.strip_prefix(&prefix).unwrap_or(&what));
            }
            Err(e) => return Self::unreadable_file(&file.name, e),
        }
        raw.done_bytes += file.bytes.len();
        let within = raw.done_bytes as f32 / raw.total_bytes.max(1) as f32;
        self.phase = Phase::ReadRaw(raw);
        read_progress(within)
    }

    /// A Crazyflie µSD-card event log: its `lhAngle` events as one moving
    /// recording (lhgeo_formats::usd_log), the system type from its timing.
    /// Such a log has no origin, x-axis or floor sample, so the estimator
    /// says so unless a later version of it can fix the frame otherwise.
    fn read_usd_log(&mut self, bytes: &[u8]) -> StepOutcome {
        use lhgeo_formats::usd_log::{import_usd_stream_log, UsdAngleSource, UsdInput};
        let input = UsdInput { name: "the log", bytes, role: SampleRole::Space };
        match import_usd_stream_log(&[input], None, &UsdAngleSource::Firmware) {
            Ok((log, _)) => {
                if let Some(t) = log.header.system_type {
                    self.input.system_type = t;
                }
                self.input.session = log.to_session(&GroupingOptions { auto_window: true, ..Default::default() }).0;
                self.start_estimator(None)
            }
            Err(e) => self.unreadable(e.error),
        }
    }

    fn start_estimator(&mut self, previous: Option<&Solution>) -> StepOutcome {
        let session = self.input.session.clone();
        let est = match previous {
            Some(p) => Estimator::warm_start(session, options(&self.input), p),
            None => Estimator::new(session, options(&self.input)),
        };
        match est {
            Ok(est) => {
                self.phase = Phase::Solve(Box::new(est));
                StepOutcome::Progress(Progress {
                    stage: Stage::Validate,
                    fraction: fraction(Stage::Validate, 0, 1.0),
                    iteration: None,
                    cost: None,
                })
            }
            Err(EstimateError::Initial(InitialError::SingleBaseStation { .. })) => self.single_station(),
            Err(e) => self.unsolvable(e),
        }
    }

    /// One station: both candidate geometries (lhgeo_geometry::single); the
    /// more plausible one is shown, the row says how far the other is.
    fn single_station(&self) -> StepOutcome {
        let session = &self.input.session;
        let geos = match single_bs_geometries(session, self.input.reference_distance_m) {
            Ok(g) if !g.is_empty() => g,
            Ok(_) => return self.unsolvable("one base station, but no candidate geometry"),
            Err(e) => return self.unsolvable(e),
        };
        let verdict = assess_single_station(&geos, &UsableLimits::default());
        let best = &geos[0];
        let config = SystemConfig {
            system_type: self.input.system_type,
            geometries: [(best.bs, best.world_from_bs)].into_iter().collect_by_insert(),
            calibrations: BTreeMap::new(),
        };
        // the geometry rests on the reference samples that see the station
        // (lhgeo_geometry::single: space samples cannot tell the mirror images apart)
        let used = session
            .samples
            .iter()
            .filter(|s| matches!(s.role, SampleRole::Origin | SampleRole::XAxis | SampleRole::XyPlane))
            .filter(|s| s.angles.contains_key(&best.bs))
            .count();
        let mut r = self.config_result(&config, Outcome::SingleStation { reference_samples: used });
        r.samples_used = used;
        r.verdict = Some((&verdict).into());
        if let Some(alt) = geos.get(1) {
            let world_from_bs: BTreeMap<_, _> = [(alt.bs, alt.world_from_bs)].into_iter().collect_by_insert();
            r.alternative_config_yaml =
                Some(write_system_config(&SystemConfig { geometries: world_from_bs.clone(), ..config.clone() }));
            r.alternative = Some(Candidate { world_from_bs, floor_tilt_rad: alt.floor_tilt_rad });
        }
        let other = geos.get(1).map(|alt| {
            ((alt.world_from_bs.translation.vector - best.world_from_bs.translation.vector).norm(), alt.floor_tilt_rad)
        });
        for row in &mut r.base_stations {
            row.samples = used;
            row.notes.push(StationNote::SingleStation { floor_tilt_rad: best.floor_tilt_rad, other });
        }
        StepOutcome::Done(Box::new(r))
    }

    fn config_result(&self, config: &SystemConfig, outcome: Outcome) -> JobResult {
        // A system config is shown as it is: nothing to judge it by (no
        // verdict, no samples, no cost trace).
        JobResult {
            sample_ids: self.input.sample_ids.clone(),
            base_stations: config
                .geometries
                .iter()
                .map(|(&id, p)| BsRow {
                    id,
                    samples: 0,
                    links: 0,
                    position_m: Some(p.translation.vector.into()),
                    residual_rms_rad: None,
                    position_sigma_m: None,
                    facing: Some((p.rotation * Vector3::x()).into()),
                    notes: vec![],
                    uncertainty: None,
                })
                .collect(),
            world_from_bs: config.geometries.clone(),
            system_type: config.system_type,
            config_yaml: Some(write_system_config(config)),
            calibrations: config.calibrations.clone(),
            ..JobResult::empty(self.input.name.clone(), outcome)
        }
    }

    fn result(&self, s: &Solution) -> JobResult {
        let d = &s.diagnostics;
        let base_stations = s
            .world_from_bs
            .iter()
            .map(|(&id, p)| {
                let bd = d.base_stations.get(&id);
                let axis =
                    bd.and_then(|b| b.position_uncertainty.as_ref()).and_then(|u| u.major_axis_to_line_of_sight_rad);
                BsRow {
                    id,
                    samples: bd.map_or(0, |b| b.sample_count),
                    links: bd.map_or(0, |b| b.links.len()),
                    position_m: Some(p.translation.vector.into()),
                    residual_rms_rad: bd.map(|b| b.residual_rms_rad),
                    position_sigma_m: bd.and_then(|b| b.position_sigma_m),
                    facing: Some((p.rotation * Vector3::x()).into()),
                    notes: bd.map_or_else(Vec::new, |b| {
                        b.weak
                            .iter()
                            .map(|w| StationNote::Weak { weakness: *w, major_axis_to_line_of_sight_rad: axis })
                            .collect()
                    }),
                    uncertainty: bd.and_then(|b| b.position_uncertainty),
                }
            })
            .collect();
        let config = SystemConfig {
            system_type: self.input.system_type,
            geometries: s.world_from_bs.clone(),
            calibrations: BTreeMap::new(),
        };
        let rejected: BTreeMap<usize, String> =
            s.rejected_samples.iter().map(|r| (r.session_index, r.reason.to_string())).collect_by_insert();
        let mut outliers: BTreeMap<usize, BTreeSet<u8>> = BTreeMap::new();
        for o in &s.rejected_observations {
            outliers.entry(o.session_index).or_default().insert(o.bs);
        }
        let per_sample: BTreeMap<usize, &lhgeo_geometry::diagnostics::SampleDiagnostics> =
            d.samples.iter().chain(&d.verification).map(|x| (x.session_index, x)).collect_by_insert();
        let samples = self
            .input
            .session
            .samples
            .iter()
            .enumerate()
            .map(|(index, sample)| SampleRow {
                index,
                role: sample.role,
                position_m: s.world_from_cf.get(&index).map(|p| p.translation.vector.into()),
                stations: sample.angles.keys().copied().collect(),
                rejected: rejected.get(&index).cloned(),
                rejected_stations: outliers.get(&index).map(|b| b.iter().copied().collect()).unwrap_or_default(),
                crossing_beam_m: per_sample.get(&index).and_then(|x| x.crossing_beam_error_m),
                residual_rms_rad: per_sample.get(&index).and_then(|x| x.residual_rms_rad),
            })
            .collect();
        JobResult {
            file_name: self.input.name.clone(),
            sample_ids: self.input.sample_ids.clone(),
            outcome: Outcome::Solved { termination: s.termination().as_ref().map(Ending::from) },
            samples_used: s.world_from_cf.len(),
            samples_rejected: s.rejected_samples.len(),
            base_stations,
            world_from_bs: s.world_from_bs.clone(),
            system_type: self.input.system_type,
            config_yaml: Some(write_system_config(&config)),
            // a solve has none: the drone's own are copied
            calibrations: BTreeMap::new(),
            samples,
            crossing_beam_m: d.crossing_beam.map(|e| (e.mean, e.max)),
            verification_m: d.verification_crossing_beam.map(|e| (e.mean, e.max)),
            alternative_config_yaml: None,
            alternative: None,
            picked_alternative: false,
            verdict: Some((&assess(s, None, &UsableLimits::default())).into()),
            cost_trace: self.cost_trace.clone(),
        }
    }
}

impl Kept {
    /// The kept session solved again, step by step, for teaching mode
    /// (lhgeo_geometry::lesson; the same cold pipeline as a first solve, so
    /// its end is the shown geometry to the solver's tolerance).
    pub fn lesson(&self) -> Result<Lesson, JobError> {
        lhgeo_geometry::lesson::record(&self.input.session, &options(&self.input))
            .map(|(_, lesson)| lesson)
            .map_err(|e| JobError::Unsolvable { file_name: self.input.name.clone(), detail: e.to_string() })
    }

    /// The kept solution.
    pub fn solution(&self) -> Option<&Solution> {
        self.estimator.solution()
    }

    /// The kept solution re-keyed for `input`: samples matched by id when
    /// both sessions carry ids, else by index (`input` extends the kept one).
    pub fn previous_matching(&self, input: &SessionInput) -> Option<Solution> {
        let n = input.session.samples.len();
        let old = &self.input;
        let by_id = !input.sample_ids.is_empty()
            && input.sample_ids.len() == n
            && old.sample_ids.len() == old.session.samples.len();
        let map: Vec<Option<usize>> = if by_id {
            let index: BTreeMap<u64, usize> =
                old.sample_ids.iter().enumerate().map(|(i, id)| (*id, i)).collect_by_insert();
            input.sample_ids.iter().map(|id| index.get(id).copied()).collect()
        } else {
            let kept = old.session.samples.len();
            (0..n).map(|i| (i < kept).then_some(i)).collect()
        };
        self.previous_for(&map)
    }

    /// The kept solution with its samples re-keyed for a new session:
    /// `previous_index[i]` is sample i's index in the kept session (None for
    /// a new sample). A warm start needs the indices of the new session.
    pub fn previous_for(&self, previous_index: &[Option<usize>]) -> Option<Solution> {
        let mut s = self.solution()?.clone();
        let old = std::mem::take(&mut s.world_from_cf);
        s.world_from_cf =
            previous_index.iter().enumerate().filter_map(|(new, o)| Some((new, *old.get(&(*o)?)?))).collect();
        Some(s)
    }

    /// Where one more sample at deck height `height_m` would help the
    /// weakest station most: a 0.5 m grid over the area the samples cover
    /// (half a metre around it), best first, at most `top`.
    pub fn suggest(&mut self, height_m: f64, top: usize) -> Result<Vec<Suggestion>, JobError> {
        let nothing = || JobError::NothingSolved { what: "a suggestion".to_owned() };
        let sol = self.estimator.solution().ok_or_else(nothing)?;
        const SPACING: f64 = 0.5;
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in sol.world_from_cf.values() {
            for k in 0..2 {
                lo[k] = lo[k].min(p.translation.vector[k] - 0.5);
                hi[k] = hi[k].max(p.translation.vector[k] + 0.5);
            }
        }
        if !(lo[0].is_finite() && hi[0].is_finite()) {
            return Err(nothing());
        }
        // bounded: a 40 m hall at 0.5 m is 6400 candidates
        let steps = |k: usize| (((hi[k] - lo[k]) / SPACING).floor().max(0.0) as usize).min(80);
        let grid: Vec<Pose> = (0..=steps(0))
            .flat_map(|i| (0..=steps(1)).map(move |j| (i, j)))
            .map(|(i, j)| Pose::translation(lo[0] + i as f64 * SPACING, lo[1] + j as f64 * SPACING, height_m))
            .collect();
        let ranked = self
            .estimator
            .suggest_samples(&grid, &lhgeo_geometry::sim::Visibility::default())
            .map_err(|e| JobError::Unsolvable { file_name: self.input.name.clone(), detail: e.to_string() })?;
        Ok(ranked
            .iter()
            .take(top)
            .map(|r| Suggestion {
                position_m: r.world_from_cf.translation.vector.into(),
                visible: r.visible.clone(),
                worst_now_m: r.position_sigma_now_m.values().copied().fold(0.0, f64::max),
                worst_after_m: r.worst_after_m(),
            })
            .collect())
    }
}

/// Largest system config read for comparing: a 16-station config is a few
/// kilobytes, so anything this large is not one.
pub const MAX_COMPARE_BYTES: usize = 1 << 20;

/// The deck pose of one `sample` against `world_from_bs` (the live drone of
/// the 3D view): None unless it saw at least two of the geometry's stations
/// (one station alone leaves the pose ambiguous) and the fit succeeded.
pub fn locate(deck: DeckGeometry, world_from_bs: &BTreeMap<BsId, Pose>, sample: Sample) -> Option<Pose> {
    let known = sample.angles.keys().filter(|b| world_from_bs.contains_key(b)).count();
    if known < 2 {
        return None;
    }
    fit_deck(deck, &sample, world_from_bs).map(|(world_from_cf, _)| world_from_cf)
}

/// The deck pose of one sample against `geometry`, with its angle residual RMS.
fn fit_deck(deck: DeckGeometry, sample: &Sample, geometry: &BTreeMap<BsId, Pose>) -> Option<(Pose, f64)> {
    let one = Session { deck, samples: vec![sample.clone()] };
    let e = evaluate(&one, geometry).samples.pop()?;
    e.world_from_cf.zip(e.residual_rms_rad)
}

/// How `samples` fit `world_from_bs`, per station they saw: the median over
/// the samples of each station's angle residual RMS at the deck pose the
/// stations agree on (for crate::health; the median, so that one reflected
/// sweep in one sample does not look like a moved station). With three or more stations in a sample, that pose
/// is fitted without the station that fits worst — the one that leaves the
/// others fitting best — so that one moved station does not drag the pose
/// and spread its misfit over the others; with two, it is fitted to both.
pub fn check(deck: DeckGeometry, world_from_bs: &BTreeMap<BsId, Pose>, samples: Vec<Sample>) -> Vec<StationCheck> {
    let fit = |sample: &Sample, geometry: &BTreeMap<BsId, Pose>| fit_deck(deck, sample, geometry);
    let mut per: BTreeMap<BsId, (Vec<f64>, bool)> = BTreeMap::new();
    for sample in &samples {
        let known: Vec<BsId> = sample.angles.keys().copied().filter(|b| world_from_bs.contains_key(b)).collect();
        let singled_out = known.len() >= 3;
        let pose = if singled_out {
            known
                .iter()
                .filter_map(|left_out| {
                    let rest: BTreeMap<BsId, Pose> =
                        world_from_bs.iter().filter(|(b, _)| *b != left_out).map(|(b, p)| (*b, *p)).collect_by_insert();
                    fit(sample, &rest)
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
        } else {
            fit(sample, world_from_bs)
        };
        let Some((world_from_cf, _)) = pose else { continue };
        for &b in &known {
            let ss = station_residual_ss(&deck, &world_from_bs[&b], &world_from_cf, &sample.angles[&b]);
            let e = per.entry(b).or_default();
            e.0.push((ss / 8.0).sqrt());
            e.1 |= singled_out;
        }
    }
    per.into_iter()
        .map(|(bs, (mut rms, singled_out))| {
            rms.sort_unstable_by(f64::total_cmp);
            StationCheck { bs, samples: rms.len(), residual_rms_rad: rms[rms.len() / 2], singled_out }
        })
        .collect()
}

/// A cfclient system config's geometry, to compare a result with
/// ([`crate::messages::SolverRequest::ReadGeometry`]); the error names the
/// file and what is wrong.
pub fn read_geometry(file_name: &str, bytes: &[u8]) -> Result<BTreeMap<BsId, Pose>, JobError> {
    let bad = |detail: String| JobError::UnreadableFile { file_name: file_name.to_owned(), detail };
    if bytes.len() > MAX_COMPARE_BYTES {
        return Err(bad(format!(
            "{} KB is too large for a system config (at most {} KB); pick the geometry file cfclient wrote",
            bytes.len() / 1024,
            MAX_COMPARE_BYTES / 1024
        )));
    }
    let text = std::str::from_utf8(bytes).map_err(|e| bad(format!("not text ({e})")))?;
    let config = parse_system_config(text)
        .map_err(|e| bad(format!("cannot compare with it, it is not a readable system config: {e}")))?;
    if config.geometries.is_empty() {
        return Err(bad("the system config holds no geometry to compare with".to_owned()));
    }
    Ok(config.geometries)
}
