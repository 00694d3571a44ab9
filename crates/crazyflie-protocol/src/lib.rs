//! Layer: Crazyflie protocol bytes <-> types. Pure, sans-IO.
//!
//! Everything here turns typed requests into bytes and bytes into typed replies —
//! for the host (client) *and* for the device (simulated Crazyflie / Crazyradio) side,
//! so both ends of the link crate share one codec. No I/O, no async, no allocation
//! beyond `Vec`; compiles for `wasm32-unknown-unknown`.
//!
//! | Module | Wire format |
//! |---|---|
//! | [`usb`] | Crazyradio vendor requests, ack status, inline mode; Crazyflie USB mode request |
//! | [`crtp`] | CRTP header `pppp llcc`, null packet, platform version channel |
//! | [`safelink`] | safelink sequence bits (host and device state machines) |
//! | [`param`] | param TOC v2, read, write, SET_BY_NAME, VALUE_UPDATED; values of all types |
//! | [`log`] | log TOC, block create/start/stop/delete, data decoding, Lighthouse status block |
//! | [`toc`] | TOC cache key, CRC |
//! | [`mem`] | memory subsystem: count, info, ≤ 24-byte reads, ≤ 25-byte writes, chunk planner |
//! | [`lighthouse`] | Lighthouse memory records (geometry 49 B, calibration 61 B), slots, bitmaps |
//! | [`localization`] | angle stream (type 10), matched stream (12), persist (11), fp16 |
//!
//! Invariants: decoders never panic on any input (fuzzed with proptest); requests that
//! would halt or reflash the Crazyflie cannot be built (see [`usb::CrazyflieUsbRoute`]).
#![warn(missing_docs)]

pub mod crtp;
pub mod error;
pub mod lighthouse;
pub mod localization;
pub mod log;
pub mod mem;
pub mod param;
pub mod safelink;
pub mod toc;
pub mod usb;
mod wire;

pub use error::{Errno, ProtocolError, Result};
