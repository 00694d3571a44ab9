//! The live calibration as the page holds it: the session document, the
//! capture in progress, hands-free triggers, and what happened last. Fed by
//! the radio's angle and gyro batches and by the user's capture actions;
//! every change of the document asks for a warm re-solve. Pure: the
//! capture logic itself is the `lhgeo-capture` crate.

use std::collections::BTreeSet;
use std::rc::Rc;

use lhgeo_capture::{
    CalibrationDoc, CaptureSource, CaptureWarning, Captured, ContinuousCapture, ContinuousOptions, Edit, EditError,
    GestureDetector, NewSample, Refusal, SampleId, SpaceBuffer, SpaceOptions, StaticCapture, StaticOptions,
};
use lhgeo_formats::AnglePacket;
use lhgeo_geometry::{BsId, SampleRole, SystemType};

use crate::messages::{SessionInput, Suggestion};

/// What the user asks of the capture.
/// The name a live session's job and result carry.
pub const LIVE_NAME: &str = "live capture";

#[derive(Clone, Debug, PartialEq)]
pub enum CaptureAction {
    /// Capture a sample of `role` now: origin, x-axis and xy-plane average
    /// the stream for a fixed window; space and verification take the
    /// newest grouping window.
    Take(SampleRole),
    /// Abandon a static capture in progress.
    Abort,
    /// Hands-free: a quick twist of the drone, then holding it still, takes
    /// a space sample.
    SetGesture(bool),
    /// Keep a space sample whenever the drone has been still long enough.
    SetContinuous(bool),
    /// A short tone in the page for each capture's answer (on by default).
    SetSound(bool),
    /// Change the session.
    Edit(Edit),
    Undo,
    Redo,
    /// Start a new, empty session.
    New,
    /// Replace the session (a saved or imported one).
    Restore(Rc<CalibrationDoc>),
    /// Time passes (the page's clock, s): static captures end on timeouts.
    Tick(f64),
    /// Ask where one more sample would help most, at this deck height.
    Suggest(f64),
}

/// How a sample was triggered, as the user reads it.
fn source_label(s: CaptureSource) -> &'static str {
    match s {
        CaptureSource::Button => "button",
        CaptureSource::Gesture => "gesture",
        CaptureSource::Continuous => "continuous",
        _ => "import",
    }
}

/// The outcome of the last capture attempt or edit, shown until the next.
#[derive(Clone, Debug, PartialEq)]
pub enum Note {
    /// A sample joined the session.
    Added { id: SampleId, role: SampleRole, how: &'static str, stations: usize, warnings: Vec<CaptureWarning> },
    /// A sample was not taken, and why.
    Refused(Refusal),
    /// An edit could not be made.
    EditFailed(EditError),
}

/// The live calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct CaptureState {
    /// The session: samples, roles, edits, undo.
    pub doc: Rc<CalibrationDoc>,
    /// A static capture in progress.
    pub active: Option<StaticCapture>,
    /// The newest packets, for space samples and for "sees now".
    pub space: SpaceBuffer,
    /// Continuous mode.
    pub continuous: Option<ContinuousCapture>,
    /// Hands-free gesture trigger.
    pub gesture: Option<GestureDetector>,
    /// What happened last.
    pub note: Option<Note>,
    /// Time of the newest packet or tick, s (the page's clock).
    pub now_s: f64,
    /// Stations whose angles arrive now.
    pub seeing: BTreeSet<BsId>,
    /// Best places for the next sample, from the last solve.
    pub suggestions: Vec<Suggestion>,
    /// Document revision last handed to the solver.
    pub solved_revision: Option<u64>,
    /// Samples taken by a trigger since the page started (a counter for
    /// the flash / sound feedback of hands-free captures).
    pub triggered: u32,
    /// The Lighthouse system the connected Crazyflie runs, when known.
    pub drone_system: Option<SystemType>,
    /// The last capture's answer for the Crazyflie's LEDs: a count of
    /// answers (so that two alike are two) and whether a sample was taken.
    pub answered: Option<(u32, bool)>,
    /// Each answer is also a tone in the page (for hands-free capture,
    /// where the user watches the drone, not the screen).
    pub sound: bool,
}

impl Default for CaptureState {
    fn default() -> Self {
        CaptureState {
            doc: Rc::new(CalibrationDoc::default()),
            active: None,
            space: SpaceBuffer::new(SpaceOptions::default()),
            continuous: None,
            gesture: None,
            note: None,
            now_s: 0.0,
            seeing: BTreeSet::new(),
            suggestions: Vec::new(),
            solved_revision: None,
            triggered: 0,
            drone_system: None,
            answered: None,
            sound: true,
        }
    }
}

impl CaptureState {
    /// The document can be solved: it has the samples that fix the frame.
    pub fn solvable(&self) -> bool {
        let has = |r| self.doc.sample_of_role(r).is_some();
        has(SampleRole::Origin)
            && has(SampleRole::XAxis)
            && has(SampleRole::XyPlane)
            && self.doc.samples().iter().filter(|s| s.role != SampleRole::Verification).count() >= 3
    }

    /// The session for the solver.
    pub fn input(&self) -> SessionInput {
        let g = self.doc.to_geometry_input();
        SessionInput {
            name: LIVE_NAME.to_owned(),
            session: g.session,
            system_type: self.doc.system_type(),
            reference_distance_m: g.reference_distance_m,
            sample_ids: g.ids.iter().map(|i| i.0).collect(),
        }
    }

    /// A static capture is running.
    pub fn capturing(&self) -> bool {
        self.active.is_some()
    }

    fn add(&mut self, result: Result<Captured, Refusal>, source: CaptureSource) {
        self.add_sample(result, source);
        let taken = matches!(self.note, Some(Note::Added { .. }));
        let n = self.answered.map_or(0, |(n, _)| n.wrapping_add(1));
        self.answered = Some((n, taken));
    }

    fn add_sample(&mut self, result: Result<Captured, Refusal>, source: CaptureSource) {
        let c = match result {
            Ok(c) => match self.system_mismatch() {
                Some((session, drone)) => {
                    self.note = Some(Note::Refused(Refusal::OtherSystem { role: c.sample.role, session, drone }));
                    return;
                }
                None => c,
            },
            Err(r) => {
                self.note = Some(Note::Refused(r));
                return;
            }
        };
        let (role, stations, warnings) = (c.sample.role, c.sample.angles.len(), c.warnings.clone());
        match Rc::make_mut(&mut self.doc).apply(Edit::AddSample(NewSample::from_captured(c, source))) {
            Ok(o) => {
                if source != CaptureSource::Button {
                    self.triggered = self.triggered.wrapping_add(1);
                }
                let id = o.added.unwrap_or(SampleId(0));
                self.note = Some(Note::Added { id, role, how: source_label(source), stations, warnings });
            }
            Err(EditError::Refused(r)) => self.note = Some(Note::Refused(r)),
            Err(e) => self.note = Some(Note::EditFailed(e)),
        }
    }

    fn poll(&mut self) {
        let now = self.now_s;
        if let Some(a) = self.active.as_mut() {
            if let Some(r) = a.poll(now) {
                self.active = None;
                self.add(r, CaptureSource::Button);
            }
        }
        if let Some(r) = self.continuous.as_mut().and_then(|c| c.poll(now)) {
            self.add(r, CaptureSource::Continuous);
        }
    }

    /// A batch of angle packets from the radio.
    pub fn angles(&mut self, batch: &[AnglePacket]) {
        for p in batch {
            self.space.push(p);
            self.now_s = self.now_s.max(p.time_s);
            // the matched stream repeats the plain stream's rotations in
            // groups: space samples choose between them, the static and
            // continuous captures count rotations and take the plain ones
            if p.matched.is_some() {
                continue;
            }
            if let Some(a) = self.active.as_mut() {
                a.push(p);
            }
            if let Some(c) = self.continuous.as_mut() {
                c.push(p);
            }
        }
        self.seeing = self.space.stations_now(self.now_s);
        self.poll();
    }

    /// A batch of `(time s, gyro z °/s)` readings from the radio.
    pub fn gyro(&mut self, batch: &[(f64, f64)]) {
        let mut fired = None;
        for &(t, z) in batch {
            if let Some(c) = self.continuous.as_mut() {
                c.push_gyro(t, z);
            }
            if let Some(trigger) = self.gesture.as_mut().and_then(|g| g.push(t, z)) {
                fired = Some(trigger.t_s);
            }
        }
        if let Some(t) = fired {
            let r = self.space.take(t.max(self.now_s), SampleRole::Space);
            self.add(r, CaptureSource::Gesture);
        }
    }

    /// The Crazyflie runs `t`: an empty session takes it (one with samples
    /// keeps its own; [`CaptureState::system_mismatch`] tells).
    pub fn drone_system(&mut self, t: Option<SystemType>) {
        self.drone_system = t;
        if let Some(t) = t {
            if self.doc.system_type() != t && self.doc.samples().is_empty() {
                Rc::make_mut(&mut self.doc).adopt_system_type(t);
            }
        }
    }

    /// The session's samples are of another system than the Crazyflie runs
    /// now: `(session's, drone's)`.
    pub fn system_mismatch(&self) -> Option<(SystemType, SystemType)> {
        let d = self.drone_system?;
        (d != self.doc.system_type()).then(|| (self.doc.system_type(), d))
    }

    /// The link went away: a capture in progress is refused with the reason.
    pub fn link_lost(&mut self) {
        if let Some(mut a) = self.active.take() {
            a.link_lost();
            if let Some(r) = a.poll(self.now_s) {
                self.add(r, CaptureSource::Button);
            }
        }
        self.space.link_lost();
        if let Some(c) = self.continuous.as_mut() {
            c.link_lost();
        }
        self.seeing.clear();
    }

    /// The user's capture actions (except `Suggest`, which the page's
    /// reducer sends to the solver).
    pub fn apply(&mut self, action: CaptureAction) {
        match action {
            CaptureAction::Take(role) => match role {
                SampleRole::Origin | SampleRole::XAxis | SampleRole::XyPlane => {
                    self.note = None;
                    self.active = Some(StaticCapture::new(role, StaticOptions::default(), self.now_s));
                }
                SampleRole::Space | SampleRole::Verification => {
                    let r = self.space.take(self.now_s, role);
                    self.add(r, CaptureSource::Button);
                }
            },
            CaptureAction::Abort => self.active = None,
            CaptureAction::SetGesture(on) => self.gesture = on.then(GestureDetector::default),
            CaptureAction::SetSound(on) => self.sound = on,
            CaptureAction::SetContinuous(on) => {
                self.continuous = on.then(|| ContinuousCapture::new(ContinuousOptions::default()))
            }
            CaptureAction::Edit(e) => match Rc::make_mut(&mut self.doc).apply(e) {
                Ok(_) => self.note = None,
                Err(EditError::Refused(r)) => self.note = Some(Note::Refused(r)),
                Err(e) => self.note = Some(Note::EditFailed(e)),
            },
            CaptureAction::Undo => {
                Rc::make_mut(&mut self.doc).undo();
            }
            CaptureAction::Redo => {
                Rc::make_mut(&mut self.doc).redo();
            }
            CaptureAction::New => {
                let drone = self.drone_system;
                *self =
                    CaptureState { space: std::mem::take(&mut self.space), now_s: self.now_s, ..Default::default() };
                self.drone_system(drone);
            }
            CaptureAction::Restore(doc) => {
                self.doc = doc;
                self.active = None;
                self.note = None;
                self.solved_revision = None;
                self.suggestions.clear();
            }
            CaptureAction::Tick(now_s) => {
                self.now_s = self.now_s.max(now_s);
                self.seeing = self.space.stations_now(self.now_s);
                self.poll();
            }
            CaptureAction::Suggest(_) => {}
        }
    }
}
