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
//! | [`incoming`] | routing of any downlink packet to its decoder |
//! | [`param`] | param TOC v2, read, write, SET_BY_NAME, VALUE_UPDATED; values of all types |
//! | [`log`] | log TOC, block create/start/stop/delete, data decoding, Lighthouse status block |
//! | [`toc`] | TOC cache key, CRC |
//! | [`mem`] | memory subsystem: count, info, ≤ 24-byte reads, ≤ 25-byte writes, chunk planner |
//! | [`lighthouse`] | Lighthouse memory records (geometry 49 B, calibration 61 B), slots, bitmaps |
//! | [`localization`] | angle stream (type 10), matched stream (12), persist (11), fp16 |
//!
//! # Which firmware understands what
//!
//! Everything here works from CRTP protocol 4 (TOC v2, [`crtp::MIN_PROTOCOL_VERSION`]) except
//! what [`crtp::Feature`] lists; the client reads the version with
//! [`crtp::platform::VersionCommand::GetProtocolVersion`] (reply `[0x00, i32 LE]`) and asks
//! [`crtp::ProtocolVersion::supports`] before using one:
//!
//! | Message | Protocol | crazyflie-firmware release |
//! |---|---|---|
//! | log START_BLOCK (0x03, 10 ms units) and everything not below | ≥ 4 | all supported |
//! | log START_BLOCK_V2 (0x08, ms) — older firmware answers ENOEXEC | ≥ 8 | 2024.10 |
//! | matched angle stream (localization type 12, `locSrv.enLhMtchStm`, `…MtchStm` params) | ≥ 10 | 2025.09 |
//! | param misc 0x07/0x08 (extended type, default value) | ≥ 11 | 2026.04 |
//!
//! (2023.11 reports protocol 7, 2024.10 8, 2025.02 9, 2025.09 and 2025.12 10, 2026.04 and
//! 2026.08 12: `CRTP_PROTOCOL_VERSION` in src/modules/interface/crtp.h at each tag.) The
//! Crazyradio side has its own gates in [`usb::RadioKind`]: inline mode on the 2.0 from 5.1
//! (with RSSI from 5.3), and inline framing is only correct at 2M there (the 2.0 firmware
//! passes the inline rate byte to its radio unmapped); sniffer mode (SET_RADIO_MODE) from
//! 5.4, after which the host syncs on [`usb::Ack::not_transmitted`] (a sniffed packet can
//! frame like an ack).
//!
//! Invariants: decoders never panic on any input (fuzzed with proptest); requests that
//! would halt or reflash the Crazyflie cannot be built (see [`usb::CrazyflieUsbRoute`]).
//!
//! Typical client flow (reading a base station's geometry):
//!
//! ```
//! use lhgeo_crazyflie_protocol::crtp::CrtpPacket;
//! use lhgeo_crazyflie_protocol::lighthouse::{BsGeometry, LighthouseLayout};
//! use lhgeo_crazyflie_protocol::mem::{MemReply, MemRequest};
//!
//! # fn main() -> Result<(), lhgeo_crazyflie_protocol::ProtocolError> {
//! // 1. GET_NBR_OF_MEMS: the reply is the only source of valid memory ids.
//! assert_eq!(MemRequest::GetCount.to_packet().to_bytes(), [0x40, 0x01]);
//! let reply = CrtpPacket::try_from(&[0x40, 0x01, 2][..])?;
//! let MemReply::Count(count) = MemReply::decode(&reply)? else { unreachable!() };
//! assert!(count.id(2).is_err()); // id >= count would halt the firmware: not constructible
//! let lh = count.id(1)?;
//!
//! // 2. GET_MEM_INFO said type 0x14, size 4340 => 4 slots.
//! let layout = LighthouseLayout::from_mem_size(4340)?;
//! let slot = layout.slot(0)?;
//!
//! // 3. Read the 49-byte record in 24-byte chunks, stop-and-wait per chunk.
//! let reads = BsGeometry::read_requests(lh, slot)?;
//! assert_eq!(reads.len(), 3);
//! let mut record = Vec::new();
//! for req in &reads {
//!     let _bytes = req.to_packet().to_bytes(); // send, then await the matching reply
//!     # let MemRequest::Read { len, .. } = req else { unreachable!() };
//!     # record.extend(std::iter::repeat(0u8).take(len.get().into()));
//! }
//! let geometry = BsGeometry::try_from(&record[..])?;
//! assert!(!geometry.valid);
//! # Ok(())
//! # }
//! ```
#![warn(missing_docs)]
#![forbid(unsafe_code)]
#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::expect_used, clippy::panic))]

pub mod crtp;
pub mod error;
pub mod incoming;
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
