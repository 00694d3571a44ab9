//! # lhgeo-capture
//!
//! Layer: the live calibration flow without the page. Angle-stream packets
//! ([`AnglePacket`], host receive time in seconds) and gyro readings go in;
//! calibration samples, refusals (as data) and an editable session document
//! come out. Pure Rust over lhgeo-geometry and lhgeo-formats: no web crates,
//! no clock, no I/O — every time is passed in by the caller (`now_s`, on the
//! same clock as the packets' `time_s`), so the page's reducer and hooks can
//! drive it and the host tests can replay synthetic streams.
//!
//! | what | type | module |
//! | --- | --- | --- |
//! | origin / x-axis / xy-plane: robust average of a fixed window | [`StaticCapture`] | [`static_capture`] |
//! | space / verification sample from the newest ~10 ms window or firmware group | [`SpaceBuffer`] | [`space`] |
//! | hands-free trigger from `gyro.z` (twist, then still) | [`GestureDetector`] | [`gesture`] |
//! | keep a sample whenever the deck has been still long enough | [`ContinuousCapture`] | [`continuous`] |
//! | why a sample was not taken, and what to do | [`Refusal`], [`CaptureWarning`] | [`outcome`] |
//! | the session: samples with ids, edits, undo/redo, export/import | [`CalibrationDoc`], [`Edit`] | [`doc`] |
//!
//! Base stations appear in messages as cfclient shows them: channel + 1
//! (`BsId` 0 is "base station 1"); data keeps the 0-based [`BsId`](lhgeo_geometry::BsId).
//!
//! Typical flow (the page's reducer): push every packet into the active
//! capture, call `poll(now_s)` on a timer (≥ 2 Hz), hand a [`Captured`] to
//! [`CalibrationDoc::apply`] as [`Edit::AddSample`] (which also runs the
//! checks that need the rest of the session, e.g. the x-axis sample sharing
//! a station with the origin), and show any [`Refusal`] with its `Display`.

#![warn(missing_docs)]

pub mod continuous;
pub mod doc;
pub mod gesture;
pub mod outcome;
pub mod space;
pub mod static_capture;
mod stats;

pub use continuous::{ContinuousCapture, ContinuousOptions};
pub use doc::{
    CalibrationDoc, CaptureSource, DocSample, Edit, EditError, EditOutcome, Exclusions, GeometryInput, NewSample,
    SampleId,
};
pub use gesture::{GestureDetector, GestureOptions, Trigger};
pub use lhgeo_formats::AnglePacket;
pub use outcome::{check_stations, role_label, station_label, CaptureWarning, Captured, Refusal, StationCount};
pub use space::{SpaceBuffer, SpaceOptions};
pub use static_capture::{StaticCapture, StaticOptions};
