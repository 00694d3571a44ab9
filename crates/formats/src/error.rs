//! The one error type of this crate.
//!
//! Every variant names *where* (a 1-based `line`, or a `field` path such as
//! `geos.3.rotation[1][2]`) and *what* is wrong. The file name is not known
//! here (the parsers take `&str`); callers such as the CLI prefix it.

use thiserror::Error;

/// Errors of all parsers and writers in `lhgeo-formats`.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum FormatError {
    /// The input is not valid UTF-8 (byte offset of the first bad byte).
    #[error("not UTF-8 text (invalid byte at offset {offset})")]
    NotUtf8 {
        /// Byte offset of the first invalid byte.
        offset: usize,
    },
    /// YAML syntax error reported by the YAML parser.
    #[error("{}YAML syntax error: {message}", line_prefix(*line))]
    YamlSyntax {
        /// 1-based line, when the parser knows it.
        line: Option<usize>,
        /// 1-based column, when the parser knows it.
        column: Option<usize>,
        /// The parser's description.
        message: String,
    },
    /// JSON syntax or structure error in one line of a stream log.
    #[error("line {line}: {message}")]
    Json {
        /// 1-based line.
        line: usize,
        /// What is wrong (the JSON parser's description).
        message: String,
    },
    /// A required field is missing.
    #[error("{}missing field `{field}`", line_prefix(*line))]
    MissingField {
        /// Field path, e.g. `data.origin`.
        field: String,
        /// 1-based line, when known.
        line: Option<usize>,
    },
    /// A field has a value of the wrong kind or out of range.
    #[error("{}field `{field}`: expected {expected}, found {found}", line_prefix(*line))]
    InvalidField {
        /// Field path, e.g. `calibs.2.sweeps[1].tilt`.
        field: String,
        /// What was expected, e.g. "a number".
        expected: &'static str,
        /// What was found (short rendering).
        found: String,
        /// 1-based line, when known.
        line: Option<usize>,
    },
    /// The file is of another kind than the one asked for (e.g. `type` is not
    /// `lighthouse_system_configuration`).
    #[error("{}field `{field}`: expected `{expected}`, found `{found}` (not a {format} file)", line_prefix(*line))]
    WrongFileType {
        /// Which format was expected.
        format: &'static str,
        /// The field that identifies the format.
        field: &'static str,
        /// The value expected there.
        expected: &'static str,
        /// The value found there.
        found: String,
        /// 1-based line, when known.
        line: Option<usize>,
    },
    /// A version this crate cannot read.
    #[error("{}unsupported {format} version `{found}` (supported: {supported})", line_prefix(*line))]
    UnsupportedVersion {
        /// Which format.
        format: &'static str,
        /// The version found.
        found: String,
        /// The versions supported.
        supported: &'static str,
        /// 1-based line, when known.
        line: Option<usize>,
    },
    /// A rotation matrix that is too far from a proper rotation to repair.
    #[error(
        "field `{field}`: not a rotation matrix (max |RᵀR − I| = {orthogonality_error:.3e}, det = {determinant:.6}; tolerance {tolerance:.1e})"
    )]
    NotARotation {
        /// Field path, e.g. `geos.3.rotation`.
        field: String,
        /// Largest entry of |RᵀR − I|.
        orthogonality_error: f64,
        /// Determinant of the matrix as read.
        determinant: f64,
        /// The largest orthogonality error accepted.
        tolerance: f64,
    },
    /// The content is not any format this crate knows, or not the one needed.
    #[error("unrecognised content: {reason}")]
    UnknownFormat {
        /// Why it was not recognised.
        reason: String,
    },
    /// The input holds no usable data for the request.
    #[error("no data: {what}")]
    NoData {
        /// What is missing.
        what: String,
    },
    /// A key appears twice in one YAML mapping or JSON object: which value
    /// was meant cannot be known, so neither is taken.
    #[error("{}duplicate key `{key}` in `{field}`{}", line_prefix(*line), first_at(*first_line))]
    DuplicateKey {
        /// The key as written.
        key: String,
        /// The mapping or object holding it, e.g. `geos` or `(record)`.
        field: String,
        /// 1-based line of the second occurrence, when known.
        line: Option<usize>,
        /// 1-based line of the first occurrence, when known.
        first_line: Option<usize>,
    },
    /// The input, or what it would make this crate allocate, is over a limit.
    #[error("{what} is too large: {found} {unit}, the limit is {limit} {unit} ({why})")]
    TooLarge {
        /// What is too large.
        what: &'static str,
        /// Its size.
        found: u64,
        /// The limit.
        limit: u64,
        /// Unit of both.
        unit: &'static str,
        /// Why the limit is there.
        why: &'static str,
    },
    /// Something wrong at a byte offset of a binary file (µSD event logs).
    #[error("byte {offset}: {message}")]
    AtByte {
        /// 0-based byte offset.
        offset: u64,
        /// What is wrong there.
        message: String,
    },
    /// A value cannot be written in the target format.
    #[error("cannot write {format}: {reason}")]
    Unrepresentable {
        /// Target format.
        format: &'static str,
        /// Why.
        reason: String,
    },
}

fn line_prefix(line: Option<usize>) -> String {
    match line {
        Some(l) => format!("line {l}: "),
        None => String::new(),
    }
}

fn first_at(line: Option<usize>) -> String {
    match line {
        Some(l) => format!(" (first at line {l})"),
        None => String::new(),
    }
}

/// Largest input any reader accepts, bytes (256 MiB).
///
/// Why this number: the largest files this crate is for are stream logs,
/// which grow by about 7 MB a minute with 16 base stations streaming at
/// 50 Hz each (some 150 bytes a packet), so 256 MiB is over half an hour of
/// recording, far more than a calibration session takes. Reading needs a
/// few times the input in memory (the text plus what is kept of it), and
/// the web app reads in a wasm32 worker, which cannot have more than 4 GiB.
pub const MAX_INPUT_BYTES: usize = 256 * 1024 * 1024;

/// Refuse inputs over [`MAX_INPUT_BYTES`], before anything is allocated for them.
pub(crate) fn check_input_size(len: usize) -> Result<(), FormatError> {
    if len > MAX_INPUT_BYTES {
        return Err(FormatError::TooLarge {
            what: "the input",
            found: len as u64,
            limit: MAX_INPUT_BYTES as u64,
            unit: "bytes",
            why: "256 MiB is over half an hour of a 16-station stream log; reading takes a few times \
                  the input in memory, and the web app's worker has at most 4 GiB",
        });
    }
    Ok(())
}

impl FormatError {
    /// The 1-based line the error refers to, if known.
    pub fn line(&self) -> Option<usize> {
        match self {
            FormatError::YamlSyntax { line, .. }
            | FormatError::MissingField { line, .. }
            | FormatError::InvalidField { line, .. }
            | FormatError::WrongFileType { line, .. }
            | FormatError::UnsupportedVersion { line, .. }
            | FormatError::DuplicateKey { line, .. } => *line,
            FormatError::Json { line, .. } => Some(*line),
            _ => None,
        }
    }

    pub(crate) fn invalid(field: impl Into<String>, expected: &'static str, found: impl Into<String>) -> Self {
        FormatError::InvalidField { field: field.into(), expected, found: found.into(), line: None }
    }

    pub(crate) fn missing(field: impl Into<String>) -> Self {
        FormatError::MissingField { field: field.into(), line: None }
    }
}

/// Decode bytes as UTF-8 (a leading BOM is dropped), mapping failure to
/// [`FormatError::NotUtf8`]; inputs over [`MAX_INPUT_BYTES`] are refused
/// ([`FormatError::TooLarge`]) before they are looked at.
pub fn text_of(bytes: &[u8]) -> Result<&str, FormatError> {
    check_input_size(bytes.len())?;
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    std::str::from_utf8(bytes).map_err(|e| FormatError::NotUtf8 { offset: e.valid_up_to() })
}
