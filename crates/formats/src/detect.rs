//! Recognising a file from its content, and reading "a session" from any
//! file that holds one (cflib session YAML or lhgeo stream log).

use crate::config::CONFIG_TYPE;
use crate::error::{check_input_size, text_of, FormatError};
use crate::grouping::GroupingOptions;
use crate::raw::looks_like_raw_lh2;
use crate::session::parse_session_yaml;
use crate::stream_log::{looks_like_stream_log, StreamLog};
use crate::usd_log::looks_like_usd_log;
use crate::yaml::{self, Keys};
use lhgeo_geometry::Session;

/// The kinds of file this crate reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileKind {
    /// cflib / cfcli system configuration YAML.
    SystemConfig,
    /// cflib geometry-estimation session YAML.
    CflibSession,
    /// lhgeo stream log (JSON Lines).
    StreamLog,
    /// Raw LH2 recording (`full-rotation, …` lines).
    RawLh2,
    /// Crazyflie µSD-card event log (binary; [`crate::usd_log`]).
    UsdLog,
}

impl FileKind {
    /// A name for messages.
    pub fn name(self) -> &'static str {
        match self {
            FileKind::SystemConfig => "system configuration YAML",
            FileKind::CflibSession => "cflib session YAML",
            FileKind::StreamLog => "lhgeo stream log",
            FileKind::RawLh2 => "raw LH2 recording",
            FileKind::UsdLog => "Crazyflie µSD-card event log",
        }
    }
}

/// What [`detect`] can tell without parsing YAML: a stream log's first
/// line, raw LH2 lines, or the top-level keys of block-style YAML (what
/// cflib and cfclient write). `None`: only a parse can tell. For callers
/// that must not carry the YAML reader (the page; the worker reads files).
pub fn detect_without_parsing(text: &str) -> Option<FileKind> {
    if looks_like_stream_log(text) {
        return Some(FileKind::StreamLog);
    }
    if looks_like_raw_lh2(text) {
        return Some(FileKind::RawLh2);
    }
    // big files are not parsed twice
    for line in text.lines().filter(|l| !l.starts_with([' ', '\t', '#', '-'])) {
        let Some((key, value)) = line.split_once(':') else {
            continue;
        };
        let value = value.trim().trim_matches(['\'', '"']);
        match key.trim_matches(['\'', '"']) {
            "type" if value == CONFIG_TYPE => return Some(FileKind::SystemConfig),
            "file_type_version" | "data" => return Some(FileKind::CflibSession),
            _ => {}
        }
    }
    None
}

/// Recognise a file from its content: a first line naming
/// `lhgeo-stream-log` → stream log; `full-rotation` lines → raw LH2; a YAML
/// mapping with `type: lighthouse_system_configuration` → system config; a
/// YAML mapping with `file_type_version` or `data` → cflib session.
pub fn detect(text: &str) -> Result<FileKind, FormatError> {
    check_input_size(text.len())?;
    if let Some(kind) = detect_without_parsing(text) {
        return Ok(kind);
    }
    if text.trim().is_empty() {
        return Err(FormatError::UnknownFormat { reason: "the file is empty".into() });
    }
    // Anything else: the top-level keys of the document (values skipped).
    let (config, session) = yaml::read(text, |r, top| {
        let (mut config, mut session) = (false, false);
        if !top.is_map() {
            r.skip(&top)?;
            return Ok((config, session));
        }
        let mut keys = Keys::default();
        while let Some(k) = r.key(&mut keys, &|| "(top level)".into())? {
            let v = r.next()?;
            match k.as_str().unwrap_or("") {
                "type" => config |= v.as_str() == Some(CONFIG_TYPE),
                "file_type_version" | "data" => session = true,
                _ => {}
            }
            r.skip(&v)?;
        }
        Ok((config, session))
    })?;
    if config {
        return Ok(FileKind::SystemConfig);
    }
    if session {
        return Ok(FileKind::CflibSession);
    }
    Err(FormatError::UnknownFormat {
        reason: "neither a cflib session or system-config YAML, an lhgeo stream log nor a raw LH2 recording".into(),
    })
}

/// Recognise a file from its bytes: a µSD-card event log (binary: magic
/// byte 0xBC and a header that reads) or, as text, whatever [`detect`]
/// recognises.
pub fn detect_bytes(bytes: &[u8]) -> Result<FileKind, FormatError> {
    check_input_size(bytes.len())?;
    if looks_like_usd_log(bytes) {
        return Ok(FileKind::UsdLog);
    }
    detect(text_of(bytes)?)
}

/// Read a session from a cflib session YAML or an lhgeo stream log (the
/// latter grouped with `opts`). Other kinds are an error.
pub fn read_session(text: &str, opts: &GroupingOptions) -> Result<(Session, FileKind), FormatError> {
    match detect(text)? {
        FileKind::CflibSession => Ok((parse_session_yaml(text)?, FileKind::CflibSession)),
        FileKind::StreamLog => Ok((StreamLog::parse(text)?.to_session(opts).0, FileKind::StreamLog)),
        other => Err(FormatError::UnknownFormat {
            reason: format!("this is a {}, expected a cflib session YAML or an lhgeo stream log", other.name()),
        }),
    }
}
