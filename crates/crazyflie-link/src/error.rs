//! Typed errors of the link (layer 2) and the client (layers 4–5).

use std::time::Duration;

use lhgeo_crazyflie_protocol::ProtocolError;

use crate::transport::TransportError;

/// Errors of the radio/USB link.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// A USB operation failed.
    #[error("transport: {0}")]
    Transport(#[from] TransportError),
    /// A bulk IN did not complete within the transfer timeout (the transfer was aborted).
    #[error("USB transfer timed out after {0:?}")]
    TransferTimeout(Duration),
    /// Nothing was acked for the link-loss timeout.
    #[error("link lost: nothing acked for {0:?}")]
    LinkLost(Duration),
    /// The device is not the expected kind.
    #[error("unexpected USB device {vendor_id:04x}:{product_id:04x}")]
    WrongDevice {
        /// idVendor.
        vendor_id: u16,
        /// idProduct.
        product_id: u16,
    },
    /// Crazyradio firmware too old (< 0.5).
    #[error("Crazyradio firmware {0:#06x} too old (need ≥ 0.5)")]
    DongleTooOld(u16),
    /// This dongle cannot use the requested channel / data rate (Crazyradio 2.0: channels 0–100, no 250K).
    #[error("this Crazyradio cannot use channel {channel} at {datarate}")]
    UnsupportedSetting {
        /// Requested channel.
        channel: u8,
        /// Requested data rate ("250K", "1M", "2M").
        datarate: &'static str,
    },
    /// The dongle returned something that is not a valid ack.
    #[error("malformed ack of {0} bytes")]
    MalformedAck(usize),
    /// The codec refused to build a request (a setting out of range for this dongle).
    #[error("radio request refused by the codec: {0}")]
    Protocol(#[from] ProtocolError),
    /// The link was closed (handle dropped or `close` called).
    #[error("link closed")]
    Closed,
    /// The dongle took every OUT transfer of the safelink handshake but answered none of them
    /// (each IN timed out): a hung or wedged Crazyradio. Replug it.
    #[error("the Crazyradio answered none of {attempts} transfers (replug it)")]
    DongleNotAnswering {
        /// Transfers tried.
        attempts: u32,
    },
    /// Nothing answered on this URI.
    #[error("no Crazyflie answers on {0}")]
    NoCrazyflie(String),
}

impl LinkError {
    /// Is this the device going away (as opposed to a radio problem)?
    pub fn is_disconnect(&self) -> bool {
        matches!(self, LinkError::Transport(TransportError::Disconnected))
    }
}

/// Errors of the Crazyflie client.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    /// The link failed or went away.
    #[error("link: {0}")]
    Link(#[from] LinkError),
    /// No reply to a request on `port:channel` after all retries.
    #[error("no reply on port {port} channel {channel} after {attempts} attempts")]
    Timeout {
        /// CRTP port.
        port: u8,
        /// CRTP channel.
        channel: u8,
        /// Attempts made.
        attempts: u32,
    },
    /// CRTP protocol version too old (the v2 TOC commands are needed).
    #[error("CRTP protocol version {found} not supported (need ≥ {min})")]
    ProtocolVersionNotSupported {
        /// Lowest supported.
        min: u8,
        /// Reported by the Crazyflie.
        found: u8,
    },
    /// No such parameter or log variable in the TOC.
    #[error("no variable {0:?} in the TOC")]
    NotFound(String),
    /// Parameter is read-only.
    #[error("parameter {0:?} is read-only")]
    ReadOnly(String),
    /// The Crazyflie answered with an errno.
    #[error("{op} failed with errno {errno}")]
    Device {
        /// What was attempted.
        op: &'static str,
        /// C errno from the firmware.
        errno: u8,
    },
    /// A reply could not be decoded.
    #[error("malformed {what}: {error}")]
    Malformed {
        /// What was being decoded.
        what: &'static str,
        /// Why the codec refused it.
        error: ProtocolError,
    },
    /// A reply decoded but is not the kind that answers the request.
    #[error("unexpected reply: {0}")]
    UnexpectedReply(&'static str),
    /// The codec refused to build a request (it would be refused or would halt the
    /// Crazyflie, e.g. a persist of a slot the firmware cannot store).
    #[error("request refused by the codec: {0}")]
    Protocol(#[from] ProtocolError),
    /// The Crazyflie has no Lighthouse memory (no deck detected at boot).
    #[error("no Lighthouse deck (no Lighthouse memory)")]
    NoLighthouseDeck,
    /// Base-station slot outside the firmware's N.
    #[error("base-station slot {slot} out of range (firmware has {slots})")]
    SlotOutOfRange {
        /// Requested slot.
        slot: u8,
        /// Slots available.
        slots: u8,
    },
    /// Read-back after a write differed.
    #[error("verification of {what} slot {slot} failed")]
    VerifyFailed {
        /// "geometry" or "calibration".
        what: &'static str,
        /// Slot.
        slot: u8,
    },
    /// The persist command answered failure.
    #[error("persisting to flash failed")]
    PersistFailed,
    /// A new `lighthouse.systemType` was written but the Crazyflie has not applied it yet: it
    /// does so (and erases geometry and calibration) only once a base station's light
    /// reaches the deck. Writing now would be erased then, so writes are refused.
    #[error("the Crazyflie has not switched to system type {wanted} yet: it does when it sees a base station; nothing can be written until then")]
    SystemTypePending {
        /// Requested value.
        wanted: u8,
    },
    /// This firmware does not have `feature` (its protocol version is older).
    #[error("{} needs Crazyflie firmware {} or newer (protocol {}); this one has protocol {found}", feature.name(), feature.first_release(), feature.min_protocol())]
    Unsupported {
        /// What was asked for.
        feature: lhgeo_crazyflie_protocol::crtp::Feature,
        /// Protocol version of the Crazyflie.
        found: u8,
    },
    /// A geometry write plan is not valid for this Crazyflie.
    #[error("geometry write: {0}")]
    Plan(#[from] crate::plan::PlanError),
    /// The log block could not be created.
    #[error("log block: errno {0}")]
    LogBlock(u8),
}
