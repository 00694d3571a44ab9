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
//!
//! Invariants: decoders never panic on any input (fuzzed with proptest); requests that
//! would halt or reflash the Crazyflie cannot be built (see [`usb::CrazyflieUsbRoute`]).
#![warn(missing_docs)]

pub mod crtp;
pub mod error;
pub mod safelink;
pub mod usb;
#[allow(dead_code)] // some helpers are only used by later modules
mod wire;

pub use error::{Errno, ProtocolError, Result};
