//! cflib 0.1.34 **geometry-estimation session** YAML
//! (`LhGeoInputContainer.save_as_yaml_file`), spec solver.md §8.2.
//!
//! ```yaml
//! data: !LhGeoInputContainerData
//!   origin: !LhCfPoseSample
//!     angles_calibrated:
//!       0: !LighthouseBsVectors
//!       - - -0.0247737956      # sensor 0: [horizontal, vertical], rad
//!         - -0.1172033372
//!       - ...                  # sensors 1..3
//!   sensor_positions:
//!   - - -0.015
//!     - 0.0075
//!     - 0.0
//!   - ...
//!   verification: []
//!   x_axis:
//!   - !LhCfPoseSample
//!     angles_calibrated: ...
//!   xy_plane: [...]
//!   xyz_space: [...]
//! file_type_version: 1
//! ```
//!
//! Mapping to [`Session`]: samples in the order origin, x_axis, xy_plane,
//! xyz_space, verification (recording order inside each list), roles
//! [`SampleRole::Origin`] … [`SampleRole::Verification`]; `sensor_positions`
//! → [`DeckGeometry`] (default deck when absent). Tags are checked when
//! present but not required (a hand-written file without tags reads too).
//! Missing lists are empty; `origin: null` means no origin sample. `time_s`
//! is not stored by cflib and therefore lost on writing.
//!
//! Writing produces PyYAML's layout with cflib's tags. cflib has exactly one
//! origin slot: a session with more than one origin sample cannot be written.

use std::collections::BTreeMap;

use crate::error::{check_input_size, FormatError};
use crate::yaml::{self, is_fatal, Ev, Item, Keys, Kind, Node, Reader};
use crate::yaml_block::may_be_block_subset;
use lhgeo_geometry::{BsVectors, DeckGeometry, Lh1Angles, Sample, SampleRole, Session};
use nalgebra::Point3;

/// The only `file_type_version` cflib 0.1.34 reads and writes.
pub const SESSION_FILE_TYPE_VERSION: u64 = 1;

const ROLE_KEYS: [(&str, SampleRole); 4] = [
    ("x_axis", SampleRole::XAxis),
    ("xy_plane", SampleRole::XyPlane),
    ("xyz_space", SampleRole::Space),
    ("verification", SampleRole::Verification),
];

fn check_tag(v: &Item<'_>, expected: &'static str, field: &dyn Fn() -> String) -> Result<(), FormatError> {
    if v.tag_is_absent_or(expected) {
        return Ok(());
    }
    let t = v.tag_name().unwrap_or_default();
    Err(FormatError::invalid(field(), tag_expectation(expected), format!("tag !{t}")))
}

fn tag_expectation(tag: &'static str) -> &'static str {
    match tag {
        "LhGeoInputContainerData" => "tag !LhGeoInputContainerData",
        "LhCfPoseSample" => "tag !LhCfPoseSample",
        _ => "tag !LighthouseBsVectors",
    }
}

fn skip_value(r: &mut Reader<'_>) -> Result<(), FormatError> {
    let x = r.next()?;
    r.skip(&x)
}

fn read_vectors<'a>(r: &mut Reader<'a>, v: Item<'a>, field: &dyn Fn() -> String) -> Result<BsVectors, FormatError> {
    check_tag(&v, "LighthouseBsVectors", field)?;
    let pairs = r.list_n::<[f64; 2], 4>(v, field, "4 sensors of [horizontal, vertical]", |r, it, i| {
        // cflib writes a pair; a single `!LighthouseBsVector {lh_v1_angles: [h, v]}` is accepted too.
        if it.is_map() {
            let f2 = || format!("{}[{i}].lh_v1_angles", field());
            let mut pair = None;
            let mut keys = Keys::default();
            while let Some(k) = r.key(&mut keys, &|| format!("{}[{i}]", field()))? {
                if k.as_str() == Some("lh_v1_angles") {
                    pair = Some(r.value(|r, p| read_pair(r, p, &f2))?);
                } else {
                    skip_value(r)?;
                }
            }
            pair.ok_or_else(|| FormatError::missing(f2()))?
        } else {
            read_pair(r, it, &|| format!("{}[{i}]", field()))
        }
    })?;
    Ok(BsVectors(pairs.map(|[horizontal, vertical]| Lh1Angles { horizontal, vertical })))
}

fn read_pair<'a>(r: &mut Reader<'a>, p: Item<'a>, field: &dyn Fn() -> String) -> Result<[f64; 2], FormatError> {
    r.list_n::<f64, 2>(p, field, "[horizontal, vertical]", |r, x, j| r.number(x, &|| format!("{}[{j}]", field())))
}

fn read_sample<'a>(
    r: &mut Reader<'a>,
    v: Item<'a>,
    role: SampleRole,
    field: &dyn Fn() -> String,
) -> Result<Sample, FormatError> {
    check_tag(&v, "LhCfPoseSample", field)?;
    if !v.is_map() {
        return Err(FormatError::invalid(field(), "a mapping", r.describe(v)?));
    }
    let mut angles = None;
    let mut keys = Keys::default();
    while let Some(k) = r.key(&mut keys, field)? {
        if k.as_str() != Some("angles_calibrated") {
            skip_value(r)?;
            continue;
        }
        let a = r.next()?;
        let mut map = BTreeMap::new();
        if !a.is_null() {
            // Field paths are made only for messages (they would cost more than the numbers).
            let fa = || format!("{}.angles_calibrated", field());
            if !a.is_map() {
                return Err(FormatError::invalid(fa(), "a mapping", r.describe(a)?));
            }
            let mut ids = Keys::default();
            while let Some(k) = r.key(&mut ids, &fa)? {
                let fk = || format!("{}.{}", fa(), yaml::key_name(&k));
                let id = yaml::bs_id(&k, &fk)?;
                let vv = r.next()?;
                map.insert(id, read_vectors(r, vv, &fk)?);
            }
        }
        angles = Some(map);
    }
    let angles = angles.ok_or_else(|| FormatError::missing(format!("{}.angles_calibrated", field())))?;
    Ok(Sample { role, angles, time_s: None, observations: Vec::new() })
}

/// `data.sensor_positions`: 4 rows `[x, y, z]`.
fn read_deck<'a>(r: &mut Reader<'a>, sp: Item<'a>) -> Result<DeckGeometry, FormatError> {
    if sp.is_null() {
        return Ok(DeckGeometry::default());
    }
    let f = "data.sensor_positions";
    let rows = r.list_n::<[f64; 3], 4>(sp, &|| f.into(), "4 sensor positions [x, y, z]", |r, row, i| {
        r.list_n::<f64, 3>(row, &|| format!("{f}[{i}]"), "[x, y, z]", |r, x, j| {
            r.number(x, &|| format!("{f}[{i}][{j}]"))
        })
    })?;
    Ok(DeckGeometry { sensors: rows.map(|[x, y, z]| Point3::new(x, y, z)) })
}

type Field<T> = Option<Result<T, FormatError>>;

/// What `data` holds, each part as read (problems are reported in a fixed
/// order once the whole mapping is read).
#[derive(Default)]
struct Data {
    deck: Field<DeckGeometry>,
    origin: Field<Option<Sample>>,
    lists: [Field<Vec<Sample>>; 4],
}

/// Where a [`Stepper`] is in the document. Depths are the reader's before
/// the value they name, where reading resumes after a field error in it.
enum At {
    /// The root node is next.
    Root,
    /// A key of the top-level mapping (or its end) is next.
    Top,
    /// A key of `data` (or its end) is next.
    Data { depth: usize },
    /// A sample of the list `ROLE_KEYS[j]` (or its end) is next.
    List { data_depth: usize, j: usize, depth: usize, out: Vec<Sample> },
}

/// The session reader, resumable between samples: [`SessionYamlReader`]
/// runs it a bounded number of samples per call, [`parse_session_yaml`]
/// to the end. A field error is kept and reading goes on, so that errors
/// come in a fixed order and a syntax error anywhere outranks them (as
/// `yaml::read` does for the other formats).
struct Stepper<'a> {
    text: &'a str,
    r: Reader<'a>,
    at: At,
    top_keys: Keys<'a>,
    data_keys: Keys<'a>,
    version: Field<()>,
    data: Field<Data>,
    /// `data` while its mapping is read.
    reading: Data,
    /// Line of the last sample read, for the fraction done.
    line: usize,
}

impl<'a> Stepper<'a> {
    fn new(text: &'a str) -> Self {
        // PyYAML's block layout (cflib's files) by the fast scanner; should
        // it give up anywhere, the text is read again by the parser
        Self::with_reader(text, may_be_block_subset(text))
    }

    fn with_reader(text: &'a str, block: bool) -> Self {
        Stepper {
            text,
            r: Reader::new(text, block),
            at: At::Root,
            top_keys: Keys::default(),
            data_keys: Keys::default(),
            version: None,
            data: None,
            reading: Data::default(),
            line: 0,
        }
    }

    /// Reads on for at most `budget` samples: None while the document is
    /// not read to its end, then the session or why not.
    fn step(&mut self, budget: usize) -> Option<Result<Session, FormatError>> {
        match self.advance(budget) {
            Ok(None) => None,
            Ok(Some(session)) => Some(Ok(session)),
            Err(_) if self.r.gave_up() => {
                *self = Self::with_reader(self.text, false);
                None
            }
            Err(e) => Some(Err(e)),
        }
    }

    fn advance(&mut self, budget: usize) -> Result<Option<Session>, FormatError> {
        let mut samples = 0;
        loop {
            match &mut self.at {
                At::Root => {
                    let top = self.r.next()?;
                    if !top.is_map() {
                        let found = self.r.describe(top)?;
                        return self.r.end(Err(FormatError::invalid("(top level)", "a mapping", found)));
                    }
                    self.at = At::Top;
                }
                At::Top => match self.top_key() {
                    Ok(None) => {}
                    Ok(Some(())) => {
                        let out = self.session().map(Some);
                        return self.r.end(out);
                    }
                    Err(e) => return self.r.end(Err(e)),
                },
                At::Data { depth } => {
                    let depth = *depth;
                    match self.data_key(depth) {
                        Ok(()) => {}
                        Err(e) if is_fatal(&e) => return Err(e),
                        Err(e) => {
                            self.r.skip_to_depth(depth)?;
                            self.data = Some(Err(e));
                            self.at = At::Top;
                        }
                    }
                }
                At::List { data_depth, j, depth, out } => {
                    if samples >= budget {
                        return Ok(None);
                    }
                    let (data_depth, j, depth) = (*data_depth, *j, *depth);
                    let s = self.r.next()?;
                    if matches!(s.ev, Ev::SeqEnd) {
                        self.reading.lists[j] = Some(Ok(std::mem::take(out)));
                        self.at = At::Data { depth: data_depth };
                        continue;
                    }
                    let (i, (key, role)) = (out.len(), ROLE_KEYS[j]);
                    self.line = s.line;
                    match read_sample(&mut self.r, s, role, &|| format!("data.{key}[{i}]")) {
                        Ok(sample) => {
                            out.push(sample);
                            samples += 1;
                        }
                        Err(e) if is_fatal(&e) => return Err(e),
                        Err(e) => {
                            self.r.skip_to_depth(depth)?;
                            self.reading.lists[j] = Some(Err(e));
                            self.at = At::Data { depth: data_depth };
                        }
                    }
                }
            }
        }
    }

    /// One key of the top-level mapping and what it starts; Some at its end.
    fn top_key(&mut self) -> Result<Option<()>, FormatError> {
        let Some(k) = self.r.key(&mut self.top_keys, &|| "(top level)".into())? else {
            return Ok(Some(()));
        };
        match k.as_str().unwrap_or("") {
            "file_type_version" => self.version = Some(self.r.value(read_version)?),
            "data" => {
                let depth = self.r.depth();
                let d = self.r.next()?;
                let bad = match check_tag(&d, "LhGeoInputContainerData", &|| "data".into()) {
                    Err(e) => Some(e),
                    Ok(()) if !d.is_map() => Some(FormatError::invalid("data", "a mapping", self.r.describe(d)?)),
                    Ok(()) => None,
                };
                match bad {
                    Some(e) => {
                        self.r.skip_to_depth(depth)?;
                        self.data = Some(Err(e));
                    }
                    None => {
                        self.reading = Data::default();
                        self.at = At::Data { depth };
                    }
                }
            }
            _ => skip_value(&mut self.r)?,
        }
        Ok(None)
    }

    /// One key of `data` and its value, or the start of a list of samples.
    fn data_key(&mut self, depth: usize) -> Result<(), FormatError> {
        let Some(k) = self.r.key(&mut self.data_keys, &|| "data".into())? else {
            self.data = Some(Ok(std::mem::take(&mut self.reading)));
            self.at = At::Top;
            return Ok(());
        };
        let name = k.as_str().unwrap_or("");
        if name == "sensor_positions" {
            self.reading.deck = Some(self.r.value(read_deck)?);
        } else if name == "origin" {
            self.reading.origin = Some(self.r.value(|r, o| {
                if o.is_null() {
                    return Ok(None);
                }
                read_sample(r, o, SampleRole::Origin, &|| "data.origin".into()).map(Some)
            })?);
        } else if let Some(j) = ROLE_KEYS.iter().position(|(key, _)| *key == name) {
            let list_depth = self.r.depth();
            let l = self.r.next()?;
            if l.is_null() {
                self.reading.lists[j] = Some(Ok(Vec::new()));
            } else if !matches!(l.ev, Ev::SeqStart) {
                let e = FormatError::invalid(format!("data.{}", ROLE_KEYS[j].0), "a list", self.r.describe(l)?);
                self.r.skip_to_depth(list_depth)?;
                self.reading.lists[j] = Some(Err(e));
            } else {
                self.at = At::List { data_depth: depth, j, depth: list_depth, out: Vec::new() };
            }
        } else {
            skip_value(&mut self.r)?;
        }
        Ok(())
    }

    /// The session, once the top-level mapping is read.
    fn session(&mut self) -> Result<Session, FormatError> {
        self.version.take().ok_or_else(|| FormatError::missing("file_type_version"))??;
        let data = self.data.take().ok_or_else(|| FormatError::missing("data"))??;
        let deck = data.deck.transpose()?.unwrap_or_default();
        let mut samples = Vec::new();
        if let Some(o) = data.origin.transpose()?.flatten() {
            samples.push(o);
        }
        for list in data.lists {
            samples.extend(list.transpose()?.unwrap_or_default());
        }
        Ok(Session { deck, samples })
    }
}

fn read_version<'a>(r: &mut Reader<'a>, v: Item<'a>) -> Result<(), FormatError> {
    let found = match &v.ev {
        Ev::Scalar { text, kind: Kind::Int } if yaml::parse_int(text) == Some(1) => return Ok(()),
        Ev::Scalar { text, kind: Kind::Int | Kind::Float(_) | Kind::Str } => text.to_string(),
        _ => r.describe(v)?,
    };
    Err(FormatError::UnsupportedVersion { format: "cflib session", found, supported: "1", line: None })
}

/// Parse a cflib session YAML.
pub fn parse_session_yaml(text: &str) -> Result<Session, FormatError> {
    check_input_size(text.len())?;
    let mut s = Stepper::new(text);
    loop {
        if let Some(out) = s.step(usize::MAX) {
            return out;
        }
    }
}

self_cell::self_cell!(
    /// The text and the reader borrowing it, kept together between steps.
    struct OwnedStepper {
        owner: String,
        #[not_covariant]
        dependent: Stepper,
    }
);

/// A cflib session YAML read in steps of a bounded number of samples, so
/// that a reader with an event loop (the web app's solver worker) can stop
/// between them; the same reader as [`parse_session_yaml`], which reads to
/// the end at once.
pub struct SessionYamlReader {
    cell: OwnedStepper,
    lines: usize,
}

impl SessionYamlReader {
    /// Takes the text (inputs over [`crate::MAX_INPUT_BYTES`] are refused).
    pub fn new(text: String) -> Result<SessionYamlReader, FormatError> {
        check_input_size(text.len())?;
        let lines = text.bytes().filter(|&b| b == b'\n').count().max(1);
        Ok(SessionYamlReader { cell: OwnedStepper::new(text, |t| Stepper::new(t)), lines })
    }

    /// Reads on for at most `max_samples` samples: None while there is more
    /// to read, then the session or why it is refused.
    pub fn read(&mut self, max_samples: usize) -> Option<Result<Session, FormatError>> {
        self.cell.with_dependent_mut(|_, s| s.step(max_samples.max(1)))
    }

    /// How far the reading is, in [0, 1] (by lines).
    pub fn fraction(&self) -> f32 {
        let line = self.cell.with_dependent(|_, s| s.line);
        (line as f32 / self.lines as f32).min(1.0)
    }
}

fn sample_node(s: &Sample) -> Node {
    let angles = s
        .angles
        .iter()
        .map(|(id, v)| {
            let pairs = v.0.iter().map(|a| Node::floats(&[a.horizontal, a.vertical])).collect();
            (id.to_string(), Node::Tagged("LighthouseBsVectors", Box::new(Node::Seq(pairs))))
        })
        .collect();
    Node::Tagged("LhCfPoseSample", Box::new(Node::Map(vec![("angles_calibrated".into(), Node::Map(angles))])))
}

/// Write a session as cflib's session YAML (fails if it has several origin samples).
pub fn write_session_yaml(session: &Session) -> Result<String, FormatError> {
    let origins: Vec<&Sample> = session.samples.iter().filter(|s| s.role == SampleRole::Origin).collect();
    if origins.len() > 1 {
        return Err(FormatError::Unrepresentable {
            format: "cflib session YAML",
            reason: format!("{} origin samples, cflib stores exactly one", origins.len()),
        });
    }
    let list =
        |role: SampleRole| Node::Seq(session.samples.iter().filter(|s| s.role == role).map(sample_node).collect());
    let sensors = Node::Seq(session.deck.sensors.iter().map(|p| Node::floats(&[p.x, p.y, p.z])).collect());
    let data = Node::Map(vec![
        ("origin".into(), origins.first().map_or(Node::Scalar("null".into()), |s| sample_node(s))),
        ("sensor_positions".into(), sensors),
        ("verification".into(), list(SampleRole::Verification)),
        ("x_axis".into(), list(SampleRole::XAxis)),
        ("xy_plane".into(), list(SampleRole::XyPlane)),
        ("xyz_space".into(), list(SampleRole::Space)),
    ]);
    Ok(yaml::emit(&[
        ("data".into(), Node::Tagged("LhGeoInputContainerData", Box::new(data))),
        ("file_type_version".into(), Node::Scalar(SESSION_FILE_TYPE_VERSION.to_string())),
    ]))
}
