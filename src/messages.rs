//! The worker boundary: [`SolverRequest`] goes from the page to the solver
//! worker, [`SolverEvent`] comes back. Nothing else crosses it. Both are
//! serde types (crossing as JavaScript values, crate::worker::WorkerCodec)
//! in domain terms: sessions, samples, weaknesses and lessons as data. The
//! words a user reads are written once, as `Display` impls (the core's in
//! `lhgeo_geometry::describe`, the page's own below); a termination and a
//! verdict's reasons cross as the core's kind and words ([`Ending`],
//! [`Reason`]), which is all the page reads of them.

use std::collections::BTreeMap;
use std::fmt;

use lhgeo_geometry::diagnostics::{PositionUncertainty, Weakness};
use lhgeo_geometry::lesson::Lesson;
use lhgeo_geometry::refine::Termination;
use lhgeo_geometry::usable::{UsableLimits, Verdict};
use lhgeo_geometry::{BsId, Calibration, DeckGeometry, Pose, Sample, SampleRole, Session, SystemType};
use serde::{Deserialize, Serialize};

/// Identifies one request so that late events of a replaced or cancelled
/// job are ignored. Minted by the page's reducer.
pub type JobId = u32;

/// A session to solve, with what the solve needs beside the samples.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionInput {
    /// What the user calls it (file name, "live capture", …).
    pub name: String,
    /// The samples, in recording order.
    pub session: Session,
    /// Lighthouse generation the written config says.
    pub system_type: SystemType,
    /// Distance of the x-axis sample from the origin, m (cflib: 1 m).
    pub reference_distance_m: f64,
    /// A stable id per sample (the capture document's), so a re-solve after
    /// an edit starts each sample where it was. Empty: samples are matched
    /// by index.
    #[serde(default)]
    pub sample_ids: Vec<u64>,
}

/// Page → worker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum SolverRequest {
    /// Read `bytes` (an uploaded file or the embedded demo) and solve it, or
    /// show it as it is when it is a system config. Forgets the kept session.
    OpenFile {
        job: JobId,
        file_name: String,
        #[serde(with = "serde_bytes")]
        bytes: Vec<u8>,
    },
    /// Import a raw LH2 recording as `lhgeo import-raw` does (`files` with
    /// their roles, `calib` the system-config YAML with the stations'
    /// calibrations) and solve it; the result is shown under `name`.
    /// Forgets the kept session.
    OpenRaw {
        job: JobId,
        name: String,
        files: Vec<RawFile>,
        calib_name: String,
        #[serde(with = "serde_bytes")]
        calib: Vec<u8>,
    },
    /// Solve `input`. With `previous`, start from the worker's last solution
    /// (a warm start: the stations it knows start where they were).
    SolveSession { job: JobId, input: Box<SessionInput>, previous: bool },
    /// Append samples (with their ids) to the kept session and re-solve,
    /// warm-started.
    AddSamples { job: JobId, ids: Vec<u64>, samples: Vec<Sample> },
    /// The user edited the session (deleted a sample, changed a role,
    /// excluded a station or an observation): this is the edited session;
    /// re-solve it warm-started (samples matched to the kept ones by id).
    Edit { job: JobId, input: Box<SessionInput> },
    /// Where one more sample would help the weakest station most, at deck
    /// height `height_m`, from the kept solution.
    Suggest { job: JobId, height_m: f64 },
    /// Read `bytes` as a cfclient system config, to compare the shown
    /// result with (answered by [`SolverEvent::Geometry`]); the worker
    /// reads it because it holds the YAML reader, which the page does not.
    ReadGeometry {
        job: JobId,
        file_name: String,
        #[serde(with = "serde_bytes")]
        bytes: Vec<u8>,
    },
    /// Record the kept session's solve step by step for teaching mode
    /// (lhgeo_geometry::lesson); answered by [`SolverEvent::Lesson`]. It runs
    /// as one step, which suits the classroom-sized sessions it is for.
    Teach { job: JobId },
    /// How well new samples, taken while the Crazyflie flies on a written
    /// geometry, fit that geometry, per station (crate::health); answered
    /// by [`SolverEvent::Checked`].
    Check { job: JobId, deck: DeckGeometry, world_from_bs: BTreeMap<BsId, Pose>, samples: Vec<Sample> },
    /// Where the deck is now: its pose fitted to `sample` (the newest
    /// window of the live stream) against `world_from_bs`, the geometry the
    /// page shows; answered by [`SolverEvent::Located`]. The 3D view draws
    /// the drone there.
    Locate { job: JobId, deck: DeckGeometry, world_from_bs: BTreeMap<BsId, Pose>, sample: Sample },
    /// Stop the job as soon as the current step ends.
    Cancel { job: JobId },
}

impl SolverRequest {
    /// The job this request starts or addresses.
    pub fn job(&self) -> JobId {
        match self {
            SolverRequest::OpenFile { job, .. }
            | SolverRequest::OpenRaw { job, .. }
            | SolverRequest::SolveSession { job, .. }
            | SolverRequest::AddSamples { job, .. }
            | SolverRequest::Edit { job, .. }
            | SolverRequest::Suggest { job, .. }
            | SolverRequest::ReadGeometry { job, .. }
            | SolverRequest::Teach { job }
            | SolverRequest::Check { job, .. }
            | SolverRequest::Locate { job, .. }
            | SolverRequest::Cancel { job } => *job,
        }
    }
}

/// One recording of [`SolverRequest::OpenRaw`]: a `-rots.txt` file and
/// the role of its samples (the CLI's `--origin`, `--x-axis`, … flag).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RawFile {
    pub name: String,
    pub role: SampleRole,
    #[serde(with = "serde_bytes")]
    pub bytes: Vec<u8>,
}

/// What the import of one raw recording found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RawFileNote {
    pub name: String,
    pub role: SampleRole,
    /// Data lines read.
    pub rotations: usize,
    /// Lines that are not data (headers, statistics, lost-sync notes).
    pub skipped_lines: usize,
    /// Data lines that did not parse: how many, and the first (line, reason).
    pub malformed: usize,
    pub first_malformed: Option<(usize, String)>,
    /// Stations without a calibration in the calibration file: their lines are unused.
    pub uncalibrated: Vec<BsId>,
    /// Samples the file gave.
    pub samples: usize,
}

impl RawFileNote {
    /// Something in the file was not used.
    pub fn has_warning(&self) -> bool {
        self.malformed > 0 || !self.uncalibrated.is_empty()
    }
}

impl fmt::Display for RawFileNote {
    /// The line `lhgeo import-raw` prints for the file.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} rotations, {} other lines skipped, {} sample(s)",
            self.name, self.rotations, self.skipped_lines, self.samples
        )?;
        if let Some((line, reason)) = &self.first_malformed {
            write!(f, ", {} malformed lines skipped (first: line {line}: {reason})", self.malformed)?;
        }
        if !self.uncalibrated.is_empty() {
            let ids: Vec<String> =
                self.uncalibrated.iter().map(|b| lhgeo_geometry::describe::station_label(*b)).collect();
            write!(f, ", no calibration for {} (unused)", ids.join(", "))?;
        }
        Ok(())
    }
}

/// Worker → page.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum SolverEvent {
    /// Sent after every step of a running job.
    Progress { job: JobId, progress: Progress },
    /// The job finished; `result.outcome` says how.
    Done { job: JobId, result: Box<JobResult>, worker: WorkerInfo },
    /// The input could not be used. The page shows `error` and keeps what it had.
    Failed { job: JobId, error: JobError },
    /// The job stopped on request.
    Cancelled { job: JobId },
    /// What the import of a raw LH2 recording ([`SolverRequest::OpenRaw`])
    /// found in each file, as `lhgeo import-raw` reports it; sent just
    /// before the job's `Done`.
    Imported { job: JobId, files: Vec<RawFileNote> },
    /// Answer to [`SolverRequest::Suggest`], best first.
    Suggestions { job: JobId, suggestions: Vec<Suggestion> },
    /// Answer to [`SolverRequest::ReadGeometry`]: the file's geometry.
    Geometry { job: JobId, file_name: String, world_from_bs: BTreeMap<BsId, Pose> },
    /// Answer to [`SolverRequest::Teach`]: the kept session's solve, step by
    /// step, in the shown result's world frame.
    Lesson { job: JobId, lesson: Box<Lesson> },
    /// Answer to [`SolverRequest::Check`]: each station the samples saw.
    Checked { job: JobId, stations: Vec<StationCheck> },
    /// Answer to [`SolverRequest::Locate`]: the deck's pose, None when the
    /// sample saw fewer than two of the geometry's stations or did not fit.
    Located { job: JobId, world_from_cf: Option<Pose> },
    /// The worker's idle warm-up (`crate::warmup`) ended, `ms` after the
    /// worker started: a first solve from now on runs on optimised code.
    /// Not sent when a request came first (the warm-up is then dropped).
    WarmedUp { ms: f64 },
    /// The worker hit a bug and stopped for good (a Rust panic aborts the
    /// whole wasm instance); `job` is what it was working on, if anything.
    /// The page starts a new worker.
    Crashed { job: Option<JobId>, message: String },
}

/// Which part of the pipeline a job is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Stage {
    Read,
    Validate,
    InitialEstimate,
    Refine,
    Align,
    Diagnostics,
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Stage::Read => "Reading file",
            Stage::Validate => "Checking samples",
            Stage::InitialEstimate => "Initial estimate",
            Stage::Refine => "Refining geometry",
            Stage::Align => "Aligning to the room",
            Stage::Diagnostics => "Computing statistics",
        })
    }
}

/// One progress report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub stage: Stage,
    /// Overall completion estimate, 0..=1.
    pub fraction: f32,
    /// Iteration of the refinement, when refining.
    pub iteration: Option<u32>,
    /// Current cost of the refinement, when refining.
    pub cost: Option<f64>,
}

/// Where the job ran and how long it took (measured inside the worker).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkerInfo {
    /// True when the code ran in a `DedicatedWorkerGlobalScope`.
    pub in_worker: bool,
    pub elapsed_ms: f64,
    /// The solve started from the previous solution.
    #[serde(default)]
    pub warm_start: bool,
}

/// How a job produced its geometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Outcome {
    /// The estimator ran; how its refinement ended.
    Solved { termination: Option<Ending> },
    /// A system config, shown as it is (nothing solved).
    Loaded,
    /// One base station: no refinement, the more plausible of its two
    /// candidate geometries from `reference_samples` reference samples.
    SingleStation { reference_samples: usize },
}

impl Outcome {
    /// A refinement converged (`None`: no refinement ran).
    pub fn converged(&self) -> Option<bool> {
        match self {
            Outcome::Solved { termination } => Some(termination.as_ref().is_some_and(|t| t.converged)),
            _ => None,
        }
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::Solved { termination: Some(t) } => write!(f, "{t}"),
            Outcome::Solved { termination: None } => f.write_str("solved"),
            Outcome::Loaded => f.write_str("system config, shown as it is"),
            Outcome::SingleStation { reference_samples } => write!(
                f,
                "one base station: no refinement, the more plausible of its two geometries from the \
                 {reference_samples} reference samples"
            ),
        }
    }
}

/// How a refinement ended, as the page needs it: the core's
/// [`Termination`] by its kind (as its JSON form and the CLI's report name
/// it), whether it converged, and its words (the core's `Display`). The
/// page never reads the termination's figures apart from its words, and a
/// tagged enum's decoder is among the largest code the page would carry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ending {
    pub kind: String,
    pub converged: bool,
    pub text: String,
}

impl From<&Termination> for Ending {
    fn from(t: &Termination) -> Ending {
        Ending { kind: t.kind().to_owned(), converged: t.is_converged(), text: t.to_string() }
    }
}

impl fmt::Display for Ending {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// One reason a result is not fit to fly on (the core's
/// `lhgeo_geometry::usable::NotUsable`), as the CLI's report carries it:
/// its kind, the station it is about, and the core's words.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reason {
    pub kind: String,
    pub bs: Option<BsId>,
    pub text: String,
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// The core's verdict on a result (`lhgeo_geometry::usable::Verdict`):
/// usable exactly when `reasons` is empty.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Judgement {
    pub reasons: Vec<Reason>,
    /// The limits it was judged by.
    pub limits: UsableLimits,
}

impl Judgement {
    /// No reason against flying it.
    pub fn is_usable(&self) -> bool {
        self.reasons.is_empty()
    }
}

impl From<&Verdict> for Judgement {
    fn from(v: &Verdict) -> Judgement {
        let reasons = v
            .reasons
            .iter()
            .map(|r| Reason { kind: r.kind().to_owned(), bs: r.station(), text: r.to_string() })
            .collect();
        Judgement { reasons, limits: v.limits }
    }
}

impl fmt::Display for Judgement {
    /// As the core's verdict reads: "usable", or the reasons separated by "; ".
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.reasons.is_empty() {
            return f.write_str("usable");
        }
        let texts: Vec<&str> = self.reasons.iter().map(|r| r.text.as_str()).collect();
        f.write_str(&texts.join("; "))
    }
}

/// How new samples fit a geometry at one station.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StationCheck {
    pub bs: BsId,
    /// Samples whose deck pose could be fitted that saw it.
    pub samples: usize,
    /// Median over them of its angle residual RMS in each, rad.
    pub residual_rms_rad: f64,
    /// Some of them saw three or more stations, so a misfit could be told
    /// apart from the other stations' (with two, either may be the one).
    pub singled_out: bool,
}

/// What a finished job shows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    pub file_name: String,
    /// The ids of the solved session's samples (`SessionInput::sample_ids`).
    #[serde(default)]
    pub sample_ids: Vec<u64>,
    pub outcome: Outcome,
    pub samples_used: usize,
    pub samples_rejected: usize,
    pub base_stations: Vec<BsRow>,
    /// The solved (or loaded) `world_from_bs` of every base station.
    pub world_from_bs: BTreeMap<BsId, Pose>,
    /// Lighthouse generation of the geometry.
    pub system_type: SystemType,
    /// The geometry as a cflib system-config YAML, ready to download.
    pub config_yaml: Option<String>,
    /// The calibrations of a loaded system config (cfclient's `calibs`;
    /// empty for a solve): what a write to other Crazyflies copies with the
    /// geometry, as cfcli's `swarm lh write` writes a file's.
    #[serde(default)]
    pub calibrations: BTreeMap<BsId, Calibration>,
    /// Per sample of the session (by session index), what the solve made of it.
    pub samples: Vec<SampleRow>,
    /// Crossing-beam error of the used samples (mean, max), metres.
    pub crossing_beam_m: Option<(f64, f64)>,
    /// Crossing-beam error of the verification samples (mean, max), metres.
    pub verification_m: Option<(f64, f64)>,
    /// A one-station session's other candidate geometry (system-config
    /// YAML), for the user to pick if the shown one is wrong.
    pub alternative_config_yaml: Option<String>,
    /// That candidate's geometry, for the picture and for picking it
    /// ([`JobResult::pick_other_candidate`]).
    #[serde(default)]
    pub alternative: Option<Candidate>,
    /// The user picked the candidate the solver did not prefer: it is what
    /// is shown, downloaded and written now.
    #[serde(default)]
    pub picked_alternative: bool,
    /// Whether the geometry is fit to fly on, by the core's one definition
    /// (`lhgeo_geometry::usable`); `None` for a system config shown as it is.
    #[serde(default)]
    pub verdict: Option<Judgement>,
    /// The refinement's cost after each LM iteration, as progress reported
    /// it (empty for a loaded config).
    #[serde(default)]
    pub cost_trace: Vec<CostPoint>,
}

/// One of a one-station session's two candidate geometries (the mirror
/// images that its reference samples cannot tell apart).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// `world_from_bs` of the station.
    pub world_from_bs: BTreeMap<BsId, Pose>,
    /// Largest tilt of the reference decks off the floor with it, rad.
    pub floor_tilt_rad: f64,
}

/// The refinement's cost at one LM iteration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CostPoint {
    /// LM iterations so far, over all robust rounds.
    pub iteration: u32,
    /// Robust round (0-based): the cost is re-weighted between rounds, so it
    /// may jump there.
    pub round: u32,
    /// Half the weighted sum of squared residuals, rad².
    pub cost: f64,
}

impl JobResult {
    /// What the user knows the session's sample `index` by: the capture
    /// document's id ("#12"), else its 1-based place in the file.
    pub fn sample_name(&self, index: usize) -> String {
        self.sample_ids.get(index).map_or_else(|| format!("{}", index + 1), |id| format!("#{id}"))
    }

    /// A result of `file_name` with nothing in it yet: no stations, samples,
    /// geometry, files or verdict (LH2).
    pub fn empty(file_name: impl Into<String>, outcome: Outcome) -> JobResult {
        JobResult {
            file_name: file_name.into(),
            sample_ids: vec![],
            outcome,
            samples_used: 0,
            samples_rejected: 0,
            base_stations: vec![],
            world_from_bs: BTreeMap::new(),
            system_type: SystemType::Lh2,
            config_yaml: None,
            calibrations: BTreeMap::new(),
            samples: vec![],
            crossing_beam_m: None,
            verification_m: None,
            alternative_config_yaml: None,
            alternative: None,
            picked_alternative: false,
            verdict: None,
            cost_trace: vec![],
        }
    }

    /// A refinement converged (`None`: no refinement ran).
    pub fn converged(&self) -> Option<bool> {
        self.outcome.converged()
    }

    /// Fit to fly on (`None`: not judged, a loaded system config).
    pub fn usable(&self) -> Option<bool> {
        self.verdict.as_ref().map(Judgement::is_usable)
    }

    /// One station: make the other candidate the one shown, downloaded and
    /// written (the table's position and facing, the note's tilts and the
    /// YAML follow); calling it again goes back. Returns false when there
    /// is no other candidate.
    pub fn pick_other_candidate(&mut self) -> bool {
        let (Some(alt), Some(alt_yaml)) = (self.alternative.as_mut(), self.alternative_config_yaml.as_mut()) else {
            return false;
        };
        std::mem::swap(&mut self.world_from_bs, &mut alt.world_from_bs);
        if let Some(yaml) = self.config_yaml.as_mut() {
            std::mem::swap(yaml, alt_yaml);
        }
        let old_tilt = alt.floor_tilt_rad;
        for row in &mut self.base_stations {
            let Some(q) = self.world_from_bs.get(&row.id) else { continue };
            let t = q.translation.vector;
            row.position_m = Some([t.x, t.y, t.z]);
            let x = q.rotation * nalgebra::Vector3::x();
            row.facing = Some([x.x, x.y, x.z]);
            for note in &mut row.notes {
                if let StationNote::SingleStation { floor_tilt_rad, other } = note {
                    alt.floor_tilt_rad = *floor_tilt_rad;
                    *floor_tilt_rad = old_tilt;
                    if let Some((_, tilt)) = other {
                        *tilt = alt.floor_tilt_rad;
                    }
                }
            }
        }
        self.picked_alternative = !self.picked_alternative;
        true
    }
}

/// One sample of the solved session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleRow {
    /// Index in the session that was solved.
    pub index: usize,
    pub role: SampleRole,
    /// `world_from_cf` translation, metres, when the sample was used.
    pub position_m: Option<[f64; 3]>,
    /// Stations that saw it.
    pub stations: Vec<BsId>,
    /// Why the estimator did not use it, in words (None: used).
    pub rejected: Option<String>,
    /// Observations (stations) the estimator removed as outliers.
    pub rejected_stations: Vec<BsId>,
    /// Crossing-beam error against the solution, m (verification samples:
    /// with the stations fixed).
    #[serde(default)]
    pub crossing_beam_m: Option<f64>,
    /// RMS of its angle residuals, rad.
    #[serde(default)]
    pub residual_rms_rad: Option<f64>,
}

/// One row of the per-base-station table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BsRow {
    /// 0-based id, as in files and the Crazyflie (shown as its number, id + 1).
    pub id: BsId,
    pub samples: usize,
    /// Number of other base stations seen in the same sample at least once.
    pub links: usize,
    /// `world_from_bs` translation, metres, when solved.
    pub position_m: Option<[f64; 3]>,
    pub residual_rms_rad: Option<f64>,
    pub position_sigma_m: Option<f64>,
    /// The station's optical axis (+X of its frame) in the world, for the picture.
    pub facing: Option<[f64; 3]>,
    /// Why the station is weakly observed (empty: fine).
    pub notes: Vec<StationNote>,
    /// Principal axes of its position covariance, for the uncertainty
    /// ellipsoid.
    #[serde(default)]
    pub uncertainty: Option<PositionUncertainty>,
}

/// Something a user should know about one station.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum StationNote {
    /// The estimator's diagnosis; `major_axis_to_line_of_sight_rad` says
    /// which way a large position uncertainty points.
    Weak { weakness: Weakness, major_axis_to_line_of_sight_rad: Option<f64> },
    /// Only one station in the session.
    SingleStation {
        /// Largest tilt of the reference decks off the floor with this geometry, rad.
        floor_tilt_rad: f64,
        /// The other candidate: its distance from this one (m) and its tilt (rad).
        other: Option<(f64, f64)>,
    },
}

impl fmt::Display for StationNote {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StationNote::Weak { weakness, major_axis_to_line_of_sight_rad } => {
                write!(f, "{weakness}")?;
                if matches!(weakness, Weakness::LargePositionSigma { .. }) {
                    // Words of fact only: the world-frame covariance includes
                    // the frame's own uncertainty (origin, x-axis, floor
                    // samples), so the cause is not always the station's samples.
                    match major_axis_to_line_of_sight_rad.map(f64::to_degrees) {
                        Some(a) if a < 30.0 => f.write_str(", mostly in its distance from the samples")?,
                        Some(a) if a > 60.0 => f.write_str(", mostly sideways to its line of sight")?,
                        _ => {}
                    }
                }
                Ok(())
            }
            StationNote::SingleStation { floor_tilt_rad, other } => {
                write!(
                    f,
                    "only one station: with this one of its two candidate geometries the reference decks lie \
                     within {:.2}° of the floor",
                    floor_tilt_rad.to_degrees()
                )?;
                if let Some((d, tilt)) = other {
                    write!(
                        f,
                        "; the other one is {:.1} mm away and tilts them by up to {:.1}°",
                        d * 1e3,
                        tilt.to_degrees()
                    )?;
                }
                f.write_str(
                    ". One station places itself only as well as single samples allow (centimetres to \
                     decimetres at 3–5 m); a second station gives millimetres",
                )
            }
        }
    }
}

/// Where one more sample would help.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Suggestion {
    /// Deck position, world frame, m.
    pub position_m: [f64; 3],
    /// Stations that would see it.
    pub visible: Vec<BsId>,
    /// The weakest station's position σ now and after the sample, m.
    pub worst_now_m: f64,
    pub worst_after_m: f64,
}

/// Why a job could not produce a result. `Display` is the message the page shows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[non_exhaustive]
pub enum JobError {
    /// The file is not one we can read; `detail` names the line or field.
    #[error("cannot read {file_name}: {detail}")]
    UnreadableFile { file_name: String, detail: String },
    /// The file was read but its samples cannot be solved.
    #[error("cannot solve {file_name}: {detail}")]
    Unsolvable { file_name: String, detail: String },
    /// A request that needs a solved session arrived before one.
    #[error("nothing solved yet: {what} needs a solved session")]
    NothingSolved { what: String },
}
