//! Layer: file formats over lhgeo-geometry types. Pure: no web dependencies,
//! no file system — every reader takes `&str` (use [`text_of`] for bytes),
//! every writer returns a `String`; file I/O belongs to the caller (CLI, app).
//! Compiles natively and for wasm32 (used by the web worker).
//!
//! | format | read | write | module |
//! | --- | --- | --- | --- |
//! | cflib/cfcli system config YAML (`lighthouse_system_configuration`, v1/v2) | [`SystemConfigFile::parse`], [`parse_system_config`] | [`SystemConfigFile::to_yaml`], [`write_system_config`] | [`config`] |
//! | cflib session YAML (`!LhGeoInputContainerData`) | [`parse_session_yaml`] | [`write_session_yaml`] | [`session`] |
//! | raw LH2 recordings (`full-rotation, …`) + calibrations | [`parse_raw_lh2`], [`import_raw`] | — | [`raw`] |
//! | Crazyflie µSD-card event log (`lhAngle` events, binary) | [`UsdLog::parse`], [`import_usd_stream_log`] | — | [`usd_log`] |
//! | lhgeo stream log (JSON Lines) | [`StreamLog::parse`] | [`StreamLog::to_jsonl`], [`header_line`], [`record_line`] | [`stream_log`] |
//!
//! [`detect`] recognises a file from its content ([`detect_bytes`] also the
//! binary µSD-card logs); [`read_session`] reads a
//! session from either session format. [`grouping`] turns streamed packets
//! into samples ([`GroupingOptions`]). All errors are [`FormatError`]; no
//! input, however malformed, makes a parser panic (tested with proptest on
//! mutated files of every format).
//!
//! Reading is bounded and literal: inputs over [`MAX_INPUT_BYTES`] are
//! refused, so are YAML aliases that expand beyond the file's size and
//! nesting deeper than 64 levels; a key twice in a YAML mapping or a JSON
//! object is an error ([`FormatError::DuplicateKey`]); integers (station
//! ids, uids, versions) are checked against their range at full width, on
//! every target. Memory while reading stays below the input's size plus
//! what is kept (`cargo bench -p lhgeo-formats --bench read`).
#![warn(missing_docs)]

pub mod config;
pub mod detect;
pub mod error;
pub mod grouping;
pub mod raw;
pub mod session;
pub mod stream_log;
pub mod usd_log;
mod yaml;
mod yaml_block;

pub use config::{parse_system_config, write_system_config, ConfigVersion, GeometryEntry, SystemConfigFile};
pub use detect::{detect, detect_bytes, detect_without_parsing, read_session, FileKind};
pub use error::{text_of, FormatError, MAX_INPUT_BYTES};
pub use grouping::{AnglePacket, DuplicatePolicy, GroupingOptions, MatchedGroup};
pub use raw::{import_raw, import_raw_stream_log, parse_raw_lh2, RawFileReport, RawInput, RawRecording};
pub use session::{parse_session_yaml, write_session_yaml, SessionYamlReader};
pub use stream_log::{header_line, record_line, SampleMark, StreamLog, StreamLogHeader, StreamLogReader, StreamRecord};
pub use usd_log::{import_usd_stream_log, looks_like_usd_log, UsdInput, UsdLog};
