//! The page's one state and its one reducer. [`AppState::reduce`] is pure:
//! side effects (worker sends, file reads, USB, storage) live in the UI's
//! hooks, which carry out what the state asks for (the solver
//! [`Outbox`]) and report back as [`Action`]s. Host-tested in
//! `tests/reducer.rs`; nothing under this module touches a web API.

pub mod capture;
pub mod radio;
pub mod raw_import;

use std::collections::BTreeMap;
use std::fmt;
use std::rc::Rc;

use crate::compare::Comparison;
use crate::teach::Step;
use lhgeo_geometry::lesson::Lesson;
use lhgeo_geometry::ordered::CollectByInsert;

use crate::messages::{
    JobError, JobId, JobResult, Progress, RawFileNote, SolverEvent, SolverRequest, StationCheck, WorkerInfo,
};
use crate::radio::event::RadioEvent;
use crate::radio::records::system_type_of;
use crate::storage::{SavedMeta, StorageError};
pub use capture::{CaptureAction, CaptureState};
use lhgeo_geometry::{Pose, Sample, SampleRole};
pub use radio::RadioState;
pub use raw_import::{RawImport, RawImportAction};

/// State of the solver as the page sees it.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum SolveState {
    #[default]
    Idle,
    /// A file or session is being read or solved.
    Running {
        job: JobId,
        name: String,
        progress: Option<Progress>,
        updates: u32,
    },
    /// The job finished; its result is [`AppState::result`].
    Done {
        /// Progress events received while it ran.
        updates: u32,
    },
    Cancelled {
        name: String,
    },
}

/// A finished result and where it was computed.
#[derive(Clone, Debug, PartialEq)]
pub struct Shown {
    pub result: JobResult,
    pub worker: WorkerInfo,
    /// The job that computed it.
    pub job: JobId,
}

/// Teaching mode: the shown result's solve, step by step (crate::teach).
#[derive(Clone, Debug, PartialEq)]
pub struct Teaching {
    /// The result's job it teaches (a new result ends it).
    pub job: JobId,
    pub lesson: Rc<Lesson>,
    pub steps: Vec<Step>,
    /// Index into `steps`.
    pub at: usize,
}

impl Teaching {
    /// The step shown.
    pub fn step(&self) -> Step {
        self.steps[self.at.min(self.steps.len() - 1)]
    }
}

/// Watching the geometry the Crazyflie holds for stations that moved
/// (crate::health): samples taken from the angle stream while it flies on
/// the shown result's geometry.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Watch {
    /// The shown result's job, whose geometry the samples are checked against.
    pub job: JobId,
    /// The newest samples (at most `health::WINDOW`).
    pub samples: Vec<Sample>,
    /// Samples taken since the last check was asked for.
    pub new_samples: usize,
    /// When the last sample was taken, s (capture clock).
    pub last_s: Option<f64>,
    /// The check the worker is working on.
    pub pending: Option<JobId>,
    /// The last answer.
    pub checks: Vec<StationCheck>,
}

/// The live drone's fits (see [`AppState::live_drone`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Locating {
    /// The fit the worker is working on.
    pub pending: Option<JobId>,
    /// When the last one was asked for, s (capture clock).
    pub last_s: Option<f64>,
}

/// How often the live drone's pose is fitted, s: twice a second, as each
/// new pose redraws the 3D view's scene.
pub const LOCATE_EVERY_S: f64 = 0.5;

/// What went wrong, as the page's banner shows it.
#[derive(Clone, Debug, PartialEq)]
pub enum PageError {
    /// Reading a file in the page failed before it reached the worker.
    File(String),
    /// The worker could not use the input.
    Job(JobError),
    /// The worker stopped (a bug) or was restarted; a new one took its place.
    Solver(String),
}

impl fmt::Display for PageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PageError::File(m) => f.write_str(m),
            PageError::Job(e) => write!(f, "{e}"),
            PageError::Solver(m) => f.write_str(m),
        }
    }
}

/// Requests the reducer wants sent to the solver worker, numbered; the
/// solver hook sends each once, in order, and acknowledges with
/// [`Action::Sent`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outbox {
    /// Number of the last request queued.
    pub last: u64,
    /// Queued and not yet acknowledged.
    pub pending: Vec<(u64, Rc<SolverRequest>)>,
}

impl Outbox {
    fn push(&mut self, r: SolverRequest) {
        self.last += 1;
        self.pending.push((self.last, Rc::new(r)));
    }
}

/// Everything the page shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AppState {
    /// The Crazyflie connection.
    pub radio: RadioState,
    /// The live calibration.
    pub capture: CaptureState,
    /// The job solving the live capture, if one runs.
    pub live_job: Option<JobId>,
    /// The job asked for suggestions, if one is pending.
    pub suggest_job: Option<JobId>,
    /// Saved sessions in the browser.
    pub storage: StorageState,
    /// The solver.
    pub solve: SolveState,
    /// The last error, shown in a banner until dismissed. A failed job never
    /// discards the previous result: `result` keeps it.
    pub error: Option<PageError>,
    /// The most recent finished result (kept across failed and cancelled jobs).
    pub result: Option<Rc<Shown>>,
    /// Last job id handed out.
    pub last_job: JobId,
    /// Requests for the solver worker.
    pub outbox: Outbox,
    /// Which solver worker the page talks to: the solver hook starts a new
    /// one whenever this changes (after a crash, or a restart the user asked
    /// for when the worker stopped answering).
    pub solver_generation: u32,
    /// The running job has not been heard from for this many seconds.
    pub solver_quiet_s: Option<u32>,
    /// The connected Crazyflie's pose, fitted to the live angle stream
    /// against the shown geometry (the 3D view's drone for real hardware;
    /// the simulator draws its own), with the fit being worked on.
    pub live_drone: Option<Pose>,
    pub locating: Locating,
    /// The solver worker's warm-up ended this many ms after it started
    /// (None while it runs, or when the user's first request came first).
    pub solver_warm_ms: Option<f64>,
    /// A raw LH2 recording picked or dropped, its roles to confirm.
    pub raw_import: Option<RawImport>,
    /// What the import of the raw recording found in each file, with the
    /// job it belongs to: shown with that job's result, dropped when another
    /// result replaces it.
    pub raw_notes: Option<(JobId, Vec<RawFileNote>)>,
    /// A geometry the shown result is compared with (kept across results,
    /// so a live re-solve stays compared with what the drone holds).
    pub compare: Option<Rc<Comparison>>,
    /// The worker is reading a file to compare with.
    pub compare_job: Option<JobId>,
    /// Teaching mode, on the shown result.
    pub teaching: Option<Teaching>,
    /// The worker is recording the lesson for teaching mode.
    pub teach_job: Option<JobId>,
    /// Watching the written geometry (while the Crazyflie holds the shown
    /// result's geometry and streams angles).
    pub watch: Option<Watch>,
}

/// The browser's saved sessions as the page knows them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StorageState {
    /// Key under which the open capture session is saved (None: not yet).
    pub session_id: Option<String>,
    /// The saved sessions, newest first.
    pub saved: Vec<SavedMeta>,
    /// The last storage failure; the session stays in memory.
    pub error: Option<StorageError>,
}

/// What the storage hook reports.
#[derive(Clone, Debug, PartialEq)]
pub enum StorageEvent {
    /// The saved sessions.
    Listed(Vec<SavedMeta>),
    /// A saved session was opened (the last one, on start).
    Restored { id: String, doc: Rc<lhgeo_capture::CalibrationDoc> },
    /// The open session now saves under this key.
    SessionId(String),
    /// Saving, loading or listing failed.
    Failed(StorageError),
}

/// Everything that can happen to the page.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// The user opened a file (or the demo): read and solve it.
    OpenFile {
        file_name: String,
        bytes: Rc<Vec<u8>>,
    },
    /// The user picked or dropped files: one is opened as
    /// [`Action::OpenFile`]; several with a raw LH2 recording among them
    /// start a raw import ([`AppState::raw_import`]).
    OpenFiles(Vec<(String, Rc<Vec<u8>>)>),
    /// The raw import step.
    RawImport(RawImportAction),
    /// The user asked to stop the running job.
    CancelSolve,
    /// One station: show, download and write the other candidate geometry
    /// (again: back to the first).
    PickOtherCandidate,
    /// Compare the shown result with the geometry the Crazyflie holds now.
    CompareWithDrone,
    /// Compare the shown result with a cfclient system config file.
    CompareWithFile {
        file_name: String,
        bytes: Rc<Vec<u8>>,
    },
    /// Stop comparing.
    StopComparing,
    /// Teaching mode on the shown result: ask the worker for its lesson.
    Teach,
    /// Go this many steps forward (negative: back), within the lesson.
    TeachStep(isize),
    /// Leave teaching mode.
    StopTeaching,
    /// An event from the worker, unchanged.
    Solver(SolverEvent),
    /// The solver hook sent the outbox up to this number.
    Sent(u64),
    /// Reading a file in the page failed before it reached the worker.
    FileFailed(String),
    DismissError,
    /// The radio URI was edited.
    SetUri(String),
    /// An event from the radio service, unchanged.
    Radio(RadioEvent),
    DismissRadioError,
    /// Base stations of the simulated room for the next connection.
    SetSimStations(u8),
    /// The "other Crazyflies" URI list was edited.
    SetSwarmUris(String),
    /// The live calibration.
    Capture(CaptureAction),
    /// The storage hook.
    Storage(StorageEvent),
    DismissStorageError,
    /// The solver watchdog: no word from the running job for `seconds`.
    SolverQuiet {
        job: JobId,
        seconds: u32,
    },
    /// The user gave up on a worker that stopped answering.
    RestartSolver,
}

impl AppState {
    /// The running job, if any.
    pub fn running_job(&self) -> Option<JobId> {
        match &self.solve {
            SolveState::Running { job, .. } => Some(*job),
            _ => None,
        }
    }

    fn solve_name(&self) -> String {
        match &self.solve {
            SolveState::Running { name, .. } | SolveState::Cancelled { name } => name.clone(),
            _ => String::new(),
        }
    }

    fn mint_job(&mut self, name: String) -> JobId {
        self.last_job = self.last_job.wrapping_add(1);
        let job = self.last_job;
        self.error = None;
        self.solve = SolveState::Running { job, name, progress: None, updates: 0 };
        // a new job replaces the running one in the worker: a raw import it
        // was solving is the user's to confirm again
        if let Some(r) = &mut self.raw_import {
            r.job = None;
        }
        job
    }

    /// Pure state transition.
    pub fn reduce(mut self, action: Action) -> AppState {
        match action {
            Action::OpenFiles(files) => return self.open_files(files),
            Action::RawImport(a) => self.raw_import_action(a),
            Action::OpenFile { file_name, bytes } => {
                self.raw_import = None;
                self.live_job = None;
                let job = self.mint_job(file_name.clone());
                self.outbox.push(SolverRequest::OpenFile { job, file_name, bytes: bytes.as_ref().clone() });
            }
            Action::CancelSolve => {
                if let Some(job) = self.running_job() {
                    self.outbox.push(SolverRequest::Cancel { job });
                }
            }
            Action::Solver(event) => self.apply_event(event),
            Action::Sent(n) => self.outbox.pending.retain(|(k, _)| *k > n),
            Action::FileFailed(message) => self.error = Some(PageError::File(message)),
            Action::DismissError => self.error = None,
            Action::CompareWithDrone => {
                let world_from_bs: BTreeMap<_, _> = self
                    .radio
                    .slots
                    .iter()
                    .filter_map(|(&id, row)| Some((id, row.record.geometry?)))
                    .collect_by_insert();
                if world_from_bs.is_empty() {
                    self.error = Some(PageError::File(
                        "The Crazyflie holds no valid geometry to compare with (every slot read invalid).".to_owned(),
                    ));
                } else {
                    self.compare =
                        Some(Rc::new(Comparison { name: "the Crazyflie's geometry".to_owned(), world_from_bs }));
                }
            }
            Action::CompareWithFile { file_name, bytes } => {
                self.last_job = self.last_job.wrapping_add(1);
                self.compare_job = Some(self.last_job);
                self.outbox.push(SolverRequest::ReadGeometry {
                    job: self.last_job,
                    file_name,
                    bytes: bytes.as_ref().clone(),
                });
            }
            Action::StopComparing => self.compare = None,
            Action::Teach => {
                if self.result.is_some() && self.teach_job.is_none() {
                    self.last_job = self.last_job.wrapping_add(1);
                    self.teach_job = Some(self.last_job);
                    self.outbox.push(SolverRequest::Teach { job: self.last_job });
                }
            }
            Action::TeachStep(by) => {
                if let Some(t) = self.teaching.as_mut() {
                    t.at = t.at.saturating_add_signed(by).min(t.steps.len() - 1);
                }
            }
            Action::StopTeaching => self.teaching = None,
            Action::PickOtherCandidate => {
                if let Some(shown) = self.result.as_mut() {
                    let mut r = shown.as_ref().clone();
                    if r.result.pick_other_candidate() {
                        *shown = Rc::new(r);
                    }
                }
            }
            Action::SetUri(u) => self.radio.uri = u,
            Action::Radio(e) => {
                match &e {
                    RadioEvent::Angles(batch) => self.capture.angles(batch),
                    RadioEvent::Gyro(batch) => self.capture.gyro(batch),
                    RadioEvent::SystemType(v) => self.capture.drone_system(system_type_of(*v)),
                    RadioEvent::Disconnected(_) | RadioEvent::Failed(_) => self.capture.link_lost(),
                    _ => {}
                }
                self.radio.apply(e);
                if !self.radio.connected() || self.radio.stream != radio::StreamState::On {
                    self.live_drone = None;
                    self.locating = Locating::default();
                }
                self.resolve_live();
            }
            Action::DismissRadioError => self.radio.error = None,
            Action::SetSimStations(n) => self.radio.sim_stations = n,
            Action::SetSwarmUris(text) => self.radio.swarm_uris = text,
            Action::Capture(CaptureAction::Suggest(height_m)) => self.suggest(height_m),
            Action::Capture(a) => {
                if a == CaptureAction::New {
                    self.storage.session_id = None;
                }
                let tick = matches!(a, CaptureAction::Tick(_));
                self.capture.apply(a);
                self.resolve_live();
                if tick {
                    self.watch_tick();
                    self.locate_tick();
                }
            }
            Action::Storage(e) => match e {
                StorageEvent::Listed(saved) => self.storage.saved = saved,
                StorageEvent::Restored { id, doc } => {
                    self.storage.session_id = Some(id);
                    self.capture.apply(CaptureAction::Restore(doc));
                    self.resolve_live();
                }
                StorageEvent::SessionId(id) => self.storage.session_id = Some(id),
                StorageEvent::Failed(e) => self.storage.error = Some(e),
            },
            Action::DismissStorageError => self.storage.error = None,
            Action::SolverQuiet { job, seconds } => {
                if self.running_job() == Some(job) {
                    self.solver_quiet_s = Some(seconds);
                }
            }
            Action::RestartSolver => self.replace_solver(
                "The solver was restarted; the job it was running was dropped. What was shown is kept.".to_owned(),
            ),
        }
        self
    }

    fn open_files(mut self, mut files: Vec<(String, Rc<Vec<u8>>)>) -> AppState {
        if files.len() == 1 {
            let (file_name, bytes) = files.remove(0);
            if raw_import::classify(&bytes) == raw_import::FileContent::RawRecording {
                self.error = Some(PageError::File(raw_import::alone_message(&file_name)));
                return self;
            }
            return self.reduce(Action::OpenFile { file_name, bytes });
        }
        if files.is_empty() {
            return self;
        }
        if !raw_import::has_recording(&files) {
            let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
            self.error = Some(PageError::File(format!(
                "{} files picked ({}): the page opens one session or config file at a time; several files \
                 only as a raw LH2 recording (its -rots.txt files with their calibration YAML). Pick one.",
                files.len(),
                names.join(", ")
            )));
            return self;
        }
        self.error = None;
        self.raw_import = Some(RawImport::new(files));
        self
    }

    fn raw_import_action(&mut self, action: RawImportAction) {
        let Some(import) = self.raw_import.as_mut().filter(|r| r.job.is_none()) else {
            return; // nothing pending, or its solve is running
        };
        match action {
            RawImportAction::Cancel => self.raw_import = None,
            RawImportAction::Solve => {
                let name = import.display_name();
                // the job id is only spent on a request that can go out
                if import.request(0).is_none() {
                    return;
                }
                self.live_job = None;
                let job = self.mint_job(name);
                if let Some(import) = self.raw_import.as_mut() {
                    import.job = Some(job);
                    if let Some(request) = import.request(job) {
                        self.outbox.push(request);
                    }
                }
            }
            a => import.apply(a),
        }
    }

    /// A changed capture session is re-solved, warm-started from the last
    /// solution (the worker matches samples by id); one solve at a time
    /// per revision.
    fn resolve_live(&mut self) {
        let revision = self.capture.doc.revision();
        if self.capture.solved_revision == Some(revision) || !self.capture.solvable() {
            return;
        }
        let first = self.capture.solved_revision.is_none();
        self.capture.solved_revision = Some(revision);
        let input = Box::new(self.capture.input());
        let job = self.mint_job(input.name.clone());
        self.live_job = Some(job);
        self.outbox.push(if first {
            SolverRequest::SolveSession { job, input, previous: false }
        } else {
            SolverRequest::Edit { job, input }
        });
    }

    fn suggest(&mut self, height_m: f64) {
        self.last_job = self.last_job.wrapping_add(1);
        self.suggest_job = Some(self.last_job);
        self.outbox.push(SolverRequest::Suggest { job: self.last_job, height_m });
    }

    /// Whether the connected Crazyflie holds `r`'s geometry: every station
    /// of it, to a millimetre (what was read back after a write, or found
    /// on connecting).
    fn drone_holds(&self, r: &JobResult) -> bool {
        !r.world_from_bs.is_empty()
            && r.world_from_bs.iter().all(|(id, p)| {
                self.radio
                    .slots
                    .get(id)
                    .and_then(|row| row.record.geometry)
                    .is_some_and(|g| (g.translation.vector - p.translation.vector).norm() < 1e-3)
            })
    }

    /// One capture clock tick of the watch (crate::health): while the
    /// Crazyflie streams angles and holds the shown geometry, a sample every
    /// `health::EVERY_S`, and a check of the newest ones every
    /// `health::CHECK_AFTER` samples; otherwise the watch ends.
    fn watch_tick(&mut self) {
        let streaming = self.radio.connected() && self.radio.stream == radio::StreamState::On;
        let held = self.result.as_ref().filter(|s| streaming && self.drone_holds(&s.result)).map(|s| s.job);
        let Some(job) = held else {
            self.watch = None;
            return;
        };
        let now = self.capture.now_s;
        let w = match &mut self.watch {
            Some(w) if w.job == job => w,
            other => other.insert(Watch { job, ..Watch::default() }),
        };
        if w.last_s.is_some_and(|t| now - t < crate::health::EVERY_S) {
            return;
        }
        w.last_s = Some(now);
        if let Ok(c) = self.capture.space.take(now, SampleRole::Space) {
            w.samples.push(c.sample);
            let extra = w.samples.len().saturating_sub(crate::health::WINDOW);
            w.samples.drain(..extra);
            w.new_samples += 1;
        }
        if w.new_samples < crate::health::CHECK_AFTER || w.pending.is_some() {
            return;
        }
        w.new_samples = 0;
        self.last_job = self.last_job.wrapping_add(1);
        w.pending = Some(self.last_job);
        let samples = w.samples.clone();
        let world_from_bs = self.result.as_ref().map(|s| s.result.world_from_bs.clone()).unwrap_or_default();
        let deck = *self.capture.doc.deck();
        self.outbox.push(SolverRequest::Check { job: self.last_job, deck, world_from_bs, samples });
    }

    /// One capture clock tick of the live drone: while a real Crazyflie
    /// streams angles and a geometry is shown, its pose from the newest
    /// window every [`LOCATE_EVERY_S`] (one fit at a time); none while the
    /// stream sees fewer than two stations.
    fn locate_tick(&mut self) {
        let streaming = self.radio.connected() && self.radio.stream == radio::StreamState::On;
        let geometry = self
            .result
            .as_ref()
            .filter(|s| streaming && self.radio.sim_drone.is_none() && !s.result.world_from_bs.is_empty())
            .map(|s| s.result.world_from_bs.clone());
        let Some(world_from_bs) = geometry else {
            self.live_drone = None;
            return;
        };
        let now = self.capture.now_s;
        let l = &mut self.locating;
        if l.pending.is_some() || l.last_s.is_some_and(|t| now - t < LOCATE_EVERY_S) {
            return;
        }
        l.last_s = Some(now);
        let Ok(c) = self.capture.space.take(now, SampleRole::Space) else {
            self.live_drone = None;
            return;
        };
        self.last_job = self.last_job.wrapping_add(1);
        self.locating.pending = Some(self.last_job);
        let deck = *self.capture.doc.deck();
        self.outbox.push(SolverRequest::Locate { job: self.last_job, deck, world_from_bs, sample: c.sample });
    }

    /// The worker is gone (or given up on): every job it had is dropped, a
    /// new worker is started, and what the page shows is kept. The live
    /// capture is solved again (cold) on its next change, not at once: the
    /// same input would likely stop the new worker too.
    fn replace_solver(&mut self, message: String) {
        if let SolveState::Running { .. } = self.solve {
            self.solve = SolveState::Idle;
        }
        self.live_job = None;
        self.suggest_job = None;
        self.compare_job = None;
        self.teach_job = None;
        self.watch = None;
        self.locating = Locating::default();
        self.solver_quiet_s = None;
        if let Some(r) = &mut self.raw_import {
            r.job = None;
        }
        self.solver_generation = self.solver_generation.wrapping_add(1);
        self.solver_warm_ms = None;
        self.error = Some(PageError::Solver(message));
    }

    /// A raw import's solve that failed or was cancelled gives the user the
    /// same files and roles back, to change and try again.
    fn reopen_raw_import(&mut self, job: JobId) {
        if let Some(r) = self.raw_import.as_mut().filter(|r| r.job == Some(job)) {
            r.job = None;
        }
    }

    fn apply_event(&mut self, event: SolverEvent) {
        self.solver_quiet_s = None;
        if let SolverEvent::Crashed { job, message } = &event {
            let what = match job.and_then(|j| (self.running_job() == Some(j)).then(|| self.solve_name())) {
                Some(name) => format!("while working on {name}"),
                None => "between jobs".to_owned(),
            };
            return self.replace_solver(format!(
                "The solver stopped with an internal error {what} ({message}). A new solver was started; \
                 nothing you had is lost. Please report this with the file that caused it."
            ));
        }
        if let SolverEvent::WarmedUp { ms } = event {
            self.solver_warm_ms = Some(ms);
            return;
        }
        let current = self.running_job();
        let is_current = |job: JobId| current == Some(job);
        match event {
            SolverEvent::Progress { job, progress } if is_current(job) => {
                if let SolveState::Running { progress: p, updates, .. } = &mut self.solve {
                    *p = Some(progress);
                    *updates += 1;
                }
            }
            SolverEvent::Done { job, result, worker } if is_current(job) => {
                let updates = match &self.solve {
                    SolveState::Running { updates, .. } => *updates,
                    _ => 0,
                };
                self.result = Some(Rc::new(Shown { result: *result, worker, job }));
                self.solve = SolveState::Done { updates };
                if self.raw_notes.as_ref().is_some_and(|(j, _)| *j != job) {
                    self.raw_notes = None;
                }
                if self.raw_import.as_ref().is_some_and(|r| r.job == Some(job)) {
                    self.raw_import = None;
                }
                if self.teaching.as_ref().is_some_and(|t| t.job != job) {
                    self.teaching = None;
                }
                if self.live_job == Some(job) {
                    // where to go next, from this solution
                    self.suggest(1.0);
                }
            }
            SolverEvent::Imported { job, files } if is_current(job) => self.raw_notes = Some((job, files)),
            SolverEvent::Failed { job, error } if is_current(job) => {
                self.error = Some(PageError::Job(error));
                self.solve = SolveState::Idle;
                self.reopen_raw_import(job);
            }
            SolverEvent::Cancelled { job } if is_current(job) => {
                let name = match &self.solve {
                    SolveState::Running { name, .. } => name.clone(),
                    _ => String::new(),
                };
                self.solve = SolveState::Cancelled { name };
                self.reopen_raw_import(job);
            }
            SolverEvent::Geometry { job, file_name, world_from_bs } if self.compare_job == Some(job) => {
                self.compare_job = None;
                self.compare = Some(Rc::new(Comparison { name: file_name, world_from_bs }));
            }
            // what was compared before stays
            SolverEvent::Failed { job, error } if self.compare_job == Some(job) => {
                self.compare_job = None;
                self.error = Some(PageError::Job(error));
            }
            SolverEvent::Lesson { job, lesson } if self.teach_job == Some(job) => {
                self.teach_job = None;
                let steps = crate::teach::steps(&lesson);
                if let Some(shown) = &self.result {
                    self.teaching = Some(Teaching { job: shown.job, lesson: Rc::from(lesson), steps, at: 0 });
                }
            }
            SolverEvent::Failed { job, error } if self.teach_job == Some(job) => {
                self.teach_job = None;
                self.error = Some(PageError::Job(error));
            }
            SolverEvent::Checked { job, stations } if self.watch.as_ref().is_some_and(|w| w.pending == Some(job)) => {
                if let Some(w) = self.watch.as_mut() {
                    w.pending = None;
                    w.checks = stations;
                }
            }
            // a check that failed is asked again after the next samples
            SolverEvent::Failed { job, .. } if self.watch.as_ref().is_some_and(|w| w.pending == Some(job)) => {
                if let Some(w) = self.watch.as_mut() {
                    w.pending = None;
                }
            }
            SolverEvent::Located { job, world_from_cf } if self.locating.pending == Some(job) => {
                self.locating.pending = None;
                self.live_drone = world_from_cf;
            }
            SolverEvent::Suggestions { job, suggestions } if self.suggest_job == Some(job) => {
                self.capture.suggestions = suggestions;
                self.suggest_job = None;
            }
            // Late events of a replaced or cancelled job.
            _ => {}
        }
    }
}
