//! A raw LH2 recording picked or dropped in the page: the `-rots.txt` files
//! and their calibration YAML, as `lhgeo import-raw` takes them. The CLI is
//! told each file's role by a flag (`--origin`, `--x-axis`, `--xy-plane`,
//! `--space`, `--verification`, `--calib`); the page guesses it from the
//! file name ([`guess_role`]) and lets the user confirm or change it before
//! anything is solved. Pure: host-tested in `tests/raw_import.rs`.

use std::fmt;
use std::rc::Rc;

use lhgeo_formats::{detect_without_parsing, FileKind};
use lhgeo_geometry::SampleRole;

use crate::messages::{JobId, RawFile, SolverRequest};

/// What a file is for in a raw import: one of the CLI's flags, or left out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum RawRole {
    /// A recording whose samples have this role (static roles are averaged
    /// into one sample, space and verification grouped by time).
    Sample(SampleRole),
    /// The system-config YAML with the stations' calibrations (`--calib`).
    Calibration,
    /// Not used.
    LeaveOut,
}

impl RawRole {
    /// Every role, in the order the choice lists them.
    pub const ALL: [RawRole; 7] = [
        RawRole::Sample(SampleRole::Origin),
        RawRole::Sample(SampleRole::XAxis),
        RawRole::Sample(SampleRole::XyPlane),
        RawRole::Sample(SampleRole::Space),
        RawRole::Sample(SampleRole::Verification),
        RawRole::Calibration,
        RawRole::LeaveOut,
    ];

    /// A stable short key (a `<select>` value, a test's handle).
    pub fn key(self) -> &'static str {
        match self {
            RawRole::Sample(SampleRole::Origin) => "origin",
            RawRole::Sample(SampleRole::XAxis) => "x-axis",
            RawRole::Sample(SampleRole::XyPlane) => "xy-plane",
            RawRole::Sample(SampleRole::Space) => "space",
            RawRole::Sample(SampleRole::Verification) => "verification",
            RawRole::Calibration => "calibration",
            RawRole::LeaveOut => "leave-out",
        }
    }

    /// The role of a [`RawRole::key`].
    pub fn from_key(key: &str) -> Option<RawRole> {
        RawRole::ALL.into_iter().find(|r| r.key() == key)
    }

    /// Whether a file with `content` can take this role.
    pub fn fits(self, content: FileContent) -> bool {
        match self {
            RawRole::Sample(_) => content == FileContent::RawRecording,
            RawRole::Calibration => content == FileContent::SystemConfig,
            RawRole::LeaveOut => true,
        }
    }
}

impl fmt::Display for RawRole {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RawRole::Sample(SampleRole::Origin) => "origin",
            RawRole::Sample(SampleRole::XAxis) => "x-axis",
            RawRole::Sample(SampleRole::XyPlane) => "xy-plane",
            RawRole::Sample(SampleRole::Space) => "space samples",
            RawRole::Sample(SampleRole::Verification) => "verification samples",
            RawRole::Calibration => "calibration",
            RawRole::LeaveOut => "leave out",
        })
    }
}

/// The role a file's name suggests, or None when the name does not say
/// (the page then asks). Names as the `lighthouse16` recording has them
/// (`1_Origin_…-rots.txt`, `2_X-axis_…`, `3_XY-plane_pointA_…`,
/// `7_Samples_…`, `8_Calibs_….yaml`) and common variants: case, `-`, `_`,
/// spaces and dots are ignored.
pub fn guess_role(file_name: &str) -> Option<RawRole> {
    // only the name, not a folder a browser may prefix
    let base = file_name.rsplit(['/', '\\']).next().unwrap_or(file_name);
    let squeezed: String = base.chars().filter(char::is_ascii_alphanumeric).map(|c| c.to_ascii_lowercase()).collect();
    let has = |w: &str| squeezed.contains(w);
    let yaml = {
        let lower = base.to_ascii_lowercase();
        lower.ends_with(".yaml") || lower.ends_with(".yml")
    };
    // checked most specific first: "xyplane" before "xaxis", "verification
    // samples" before "samples"
    if has("calib") {
        Some(RawRole::Calibration)
    } else if yaml {
        // a YAML that does not say it holds calibrations (a geometry, a session)
        None
    } else if has("verif") {
        Some(RawRole::Sample(SampleRole::Verification))
    } else if has("origin") {
        Some(RawRole::Sample(SampleRole::Origin))
    } else if has("xyplane") || has("floor") {
        Some(RawRole::Sample(SampleRole::XyPlane))
    } else if has("xaxis") {
        Some(RawRole::Sample(SampleRole::XAxis))
    } else if has("sample") || has("space") {
        Some(RawRole::Sample(SampleRole::Space))
    } else {
        None
    }
}

/// What a picked file holds, from its content.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileContent {
    /// `full-rotation, …` lines.
    RawRecording,
    /// A system-config YAML (it may hold calibrations).
    SystemConfig,
    /// Anything else (a session, a stream log, not text).
    Other,
}

/// What `bytes` hold, as far as the page can tell without the YAML reader
/// ([`lhgeo_formats::detect_without_parsing`]; the worker reads the files
/// and says what is wrong with one).
pub fn classify(bytes: &[u8]) -> FileContent {
    match lhgeo_formats::text_of(bytes).ok().and_then(detect_without_parsing) {
        Some(FileKind::RawLh2) => FileContent::RawRecording,
        Some(FileKind::SystemConfig) => FileContent::SystemConfig,
        _ => FileContent::Other,
    }
}

/// A file's bytes, shared with the action that brought them. Equal when
/// they are the same bytes in memory: states are compared on every render,
/// and recordings are megabytes.
#[derive(Clone, Debug)]
pub struct SharedBytes(pub Rc<Vec<u8>>);

impl PartialEq for SharedBytes {
    fn eq(&self, other: &Self) -> bool {
        Rc::ptr_eq(&self.0, &other.0)
    }
}

/// One file of a raw import.
#[derive(Clone, Debug, PartialEq)]
pub struct RawEntry {
    pub name: String,
    pub content: FileContent,
    /// What [`guess_role`] made of the name.
    pub guessed: Option<RawRole>,
    /// The role as it stands (the guess, or the user's choice); None: to choose.
    pub role: Option<RawRole>,
    pub bytes: SharedBytes,
}

impl RawEntry {
    /// A picked file with its guessed role; a guess that does not fit the
    /// content (a `…calib….txt` recording) is no guess. A file that is
    /// neither a recording nor a config is left out.
    pub fn new(name: String, bytes: Rc<Vec<u8>>) -> RawEntry {
        let content = classify(&bytes);
        let guessed = guess_role(&name).filter(|r| r.fits(content));
        let role = match content {
            FileContent::Other => Some(RawRole::LeaveOut),
            _ => guessed,
        };
        RawEntry { name, content, guessed, role, bytes: SharedBytes(bytes) }
    }
}

/// Why the files cannot be solved yet. `Display` says what to do.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RawProblem {
    /// No file has the calibration role.
    NoCalibration,
    /// More than one file has it (the CLI takes one `--calib`).
    SeveralCalibrations(Vec<String>),
    NoOrigin,
    /// More than one origin file (the CLI takes one `--origin`).
    SeveralOrigins(Vec<String>),
    NoXAxis,
    NoXyPlane,
    /// A file whose role is still to choose.
    NoRole(String),
}

impl fmt::Display for RawProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RawProblem::NoCalibration => f.write_str(
                "no calibration file: add the system-config YAML with the stations' calibrations \
                 (e.g. 8_Calibs_….yaml) with Add files…",
            ),
            RawProblem::SeveralCalibrations(names) => {
                write!(f, "more than one calibration file ({}): keep one, leave the others out", names.join(", "))
            }
            RawProblem::NoOrigin => f.write_str("no origin recording: give one file the role origin"),
            RawProblem::SeveralOrigins(names) => {
                write!(f, "more than one origin recording ({}): keep one, leave the others out", names.join(", "))
            }
            RawProblem::NoXAxis => f.write_str("no x-axis recording: give one file the role x-axis"),
            RawProblem::NoXyPlane => f.write_str("no xy-plane recording: give at least one file the role xy-plane"),
            RawProblem::NoRole(name) => write!(f, "{name}: choose its role (or leave it out)"),
        }
    }
}

/// The files of a raw recording waiting for the user's go.
#[derive(Clone, Debug, PartialEq)]
pub struct RawImport {
    /// In the order they were picked.
    pub files: Vec<RawEntry>,
    /// The job solving them, once the user said go. The import is kept
    /// until that job is done, so a failed or cancelled solve comes back to
    /// the same files and roles.
    pub job: Option<JobId>,
}

/// What the user does with a raw import.
#[derive(Clone, Debug, PartialEq)]
pub enum RawImportAction {
    /// Files picked in the import step: added (a file of the same name is replaced).
    Add(Vec<(String, Rc<Vec<u8>>)>),
    /// File `index` takes `role` (None: to choose again).
    SetRole { index: usize, role: Option<RawRole> },
    /// Solve the files with their roles.
    Solve,
    /// Drop the import.
    Cancel,
}

/// Whether picked files are a raw import: at least one recording among them.
pub fn has_recording(files: &[(String, Rc<Vec<u8>>)]) -> bool {
    files.iter().any(|(_, b)| classify(b) == FileContent::RawRecording)
}

/// The message for a raw recording picked alone.
pub fn alone_message(file_name: &str) -> String {
    format!(
        "{file_name} is a raw LH2 recording: it needs its calibration file (the system-config YAML, e.g. \
         8_Calibs_….yaml) and the other recordings of the session (origin, x-axis, xy-plane, space). \
         Pick or drop them all together."
    )
}

impl RawImport {
    /// Picked files, roles guessed.
    pub fn new(files: Vec<(String, Rc<Vec<u8>>)>) -> RawImport {
        let mut r = RawImport { files: vec![], job: None };
        r.add(files);
        r
    }

    /// More files; one with the name of a file already there replaces it.
    pub fn add(&mut self, files: Vec<(String, Rc<Vec<u8>>)>) {
        for (name, bytes) in files {
            let entry = RawEntry::new(name, bytes);
            match self.files.iter_mut().find(|f| f.name == entry.name) {
                Some(f) => *f = entry,
                None => self.files.push(entry),
            }
        }
    }

    /// Files with `role`, in the order picked.
    fn named(&self, role: RawRole) -> Vec<String> {
        self.files.iter().filter(|f| f.role == Some(role)).map(|f| f.name.clone()).collect()
    }

    /// The calibration file, when there is exactly one.
    pub fn calibration(&self) -> Option<&RawEntry> {
        let mut c = self.files.iter().filter(|f| f.role == Some(RawRole::Calibration));
        match (c.next(), c.next()) {
            (Some(f), None) => Some(f),
            _ => None,
        }
    }

    /// What stands between these files and a solve (empty: ready), in the
    /// order the user best fixes them.
    pub fn problems(&self) -> Vec<RawProblem> {
        let mut p: Vec<RawProblem> =
            self.files.iter().filter(|f| f.role.is_none()).map(|f| RawProblem::NoRole(f.name.clone())).collect();
        match self.named(RawRole::Calibration) {
            c if c.is_empty() => p.push(RawProblem::NoCalibration),
            c if c.len() > 1 => p.push(RawProblem::SeveralCalibrations(c)),
            _ => {}
        }
        match self.named(RawRole::Sample(SampleRole::Origin)) {
            o if o.is_empty() => p.push(RawProblem::NoOrigin),
            o if o.len() > 1 => p.push(RawProblem::SeveralOrigins(o)),
            _ => {}
        }
        if self.named(RawRole::Sample(SampleRole::XAxis)).is_empty() {
            p.push(RawProblem::NoXAxis);
        }
        if self.named(RawRole::Sample(SampleRole::XyPlane)).is_empty() {
            p.push(RawProblem::NoXyPlane);
        }
        p
    }

    /// Applies one of the user's actions other than [`RawImportAction::Solve`]
    /// and [`RawImportAction::Cancel`], which the page's reducer handles. A
    /// role that does not fit a file's content is refused (the choice only
    /// offers those that fit).
    pub fn apply(&mut self, action: RawImportAction) {
        match action {
            RawImportAction::Add(files) => self.add(files),
            RawImportAction::SetRole { index, role } => {
                if let Some(f) = self.files.get_mut(index) {
                    if role.is_none_or(|r| r.fits(f.content)) {
                        f.role = role;
                    }
                }
            }
            RawImportAction::Solve | RawImportAction::Cancel => {}
        }
    }

    /// The name the result is shown under.
    pub fn display_name(&self) -> String {
        let n = self.files.iter().filter(|f| matches!(f.role, Some(RawRole::Sample(_)))).count();
        format!("raw LH2 recording of {n} files")
    }

    /// The worker's request, when [`RawImport::problems`] is empty: the
    /// recordings in the CLI's order (origin, x-axis, xy-plane, space,
    /// verification; within a role by file name) so that the session is the
    /// one `lhgeo import-raw` makes of the same files.
    pub fn request(&self, job: JobId) -> Option<SolverRequest> {
        if !self.problems().is_empty() {
            return None;
        }
        let calib = self.calibration()?;
        let mut files: Vec<&RawEntry> =
            self.files.iter().filter(|f| matches!(f.role, Some(RawRole::Sample(_)))).collect();
        lhgeo_geometry::ordered::sort_by(&mut files, |a, b| (a.role, &a.name).cmp(&(b.role, &b.name)));
        Some(SolverRequest::OpenRaw {
            job,
            name: self.display_name(),
            files: files
                .into_iter()
                .filter_map(|f| match f.role {
                    Some(RawRole::Sample(role)) => {
                        Some(RawFile { name: f.name.clone(), role, bytes: f.bytes.0.as_ref().clone() })
                    }
                    _ => None,
                })
                .collect(),
            calib_name: calib.name.clone(),
            calib: calib.bytes.0.as_ref().clone(),
        })
    }
}
