//! Typed errors of the link (layer 2) and the client (layers 4–5).

use std::time::Duration;

use lhgeo_crazyflie_protocol::ProtocolError;

use crate::transport::TransportError;

/// Errors of the radio/USB link.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// A USB operation failed (its text says what happened to the device).
    #[error("{0}")]
    Transport(#[from] TransportError),
    /// A bulk IN did not complete within the transfer timeout (the transfer was aborted).
    #[error("USB transfer timed out after {0:?}")]
    TransferTimeout(Duration),
    /// Nothing was acked for the link-loss timeout.
    #[error("link lost: nothing acked for {0:?}")]
    LinkLost(Duration),
    /// The device is not the expected kind.
    #[error("unexpected USB device {vendor_id:04x}:{product_id:04x} ({product})")]
    WrongDevice {
        /// idVendor.
        vendor_id: u16,
        /// idProduct.
        product_id: u16,
        /// Product string.
        product: String,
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
    #[error("the {what} of BS {} read back different from what was written", u16::from(*slot) + 1)]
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
    /// A write of Lighthouse records failed after its first byte was sent: what the
    /// Crazyflie holds now, slot by slot, and whether its flash was touched. A failure before
    /// the first byte is the plain error instead (nothing changed).
    /// [`crate::Crazyflie::restore_system`] writes the plan's old records back.
    #[error("{}", partial_write_message(*.restoring, .slots, *.persisted, .cause))]
    PartialWrite {
        /// The records being written were the plan's old ones (a restore), not its new ones.
        restoring: bool,
        /// Every slot of the Crazyflie, in slot order.
        slots: Vec<SlotState>,
        /// Whether the persist command was sent.
        persisted: PersistState,
        /// What failed.
        cause: Box<ClientError>,
    },
}

/// What one Lighthouse record in the Crazyflie's RAM holds after a write failed part-way.
/// Records are written one slot at a time and each is read back before the next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RamState {
    /// No byte of it was sent: RAM holds the record it held before.
    Untouched,
    /// Every chunk of the record was acknowledged, but reading it back failed.
    Written,
    /// Written and read back identical.
    Verified,
    /// Written, and reads back as neither the record written nor (in general) the old one.
    ReadBackDiffers,
    /// The link failed while it was being written: some chunks may have landed. The firmware
    /// clears a record's valid flag before copying each chunk (lighthouse_position_est.c
    /// handleMemWrite()), so the estimator does not use a half-written record.
    Unknown,
}

/// RAM state of one base-station slot after a write failed part-way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SlotState {
    /// Slot, 0-based as in the firmware ("BS 1" is slot 0).
    pub slot: u8,
    /// Its geometry record.
    pub geometry: RamState,
    /// Its calibration record, when the write included calibrations.
    pub calibration: Option<RamState>,
}

/// Whether a failed write reached the flash.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PersistState {
    /// The persist command was not sent: the flash holds what it held before, and that is
    /// what the firmware loads into RAM at the next boot (lighthouse_storage.c
    /// lighthouseStorageInitializeGeoDataFromStorage()).
    NotPersisted,
    /// The persist command was sent and failed or was not answered in time. The firmware
    /// stores slot by slot and stops at the first it cannot store
    /// (crtp_localization_service.c lhPersistDataWorker()), so the flash may hold the new
    /// records for some slots and the old ones for others.
    Unknown,
}

/// How a user reads a [`RamState`]; `restoring` when the record being written was the old one.
fn ram_state_words(state: RamState, restoring: bool) -> &'static str {
    match (state, restoring) {
        (RamState::Untouched, false) => "old record, untouched",
        (RamState::Untouched, true) => "not restored",
        (RamState::Written, false) => "new record written, not verified",
        (RamState::Written, true) => "old record written back, not verified",
        (RamState::Verified, false) => "new record, verified",
        (RamState::Verified, true) => "old record, verified",
        (RamState::ReadBackDiffers, _) => "reads back wrong",
        (RamState::Unknown, _) => "unknown, it was being written when the write failed",
    }
}

/// "BS 1–2 new record, verified; BS 3 unknown, …": runs of slots in the same state, numbered
/// as cfclient numbers base stations (slot + 1).
fn describe_records(states: &[(u8, RamState)], restoring: bool) -> String {
    let mut runs: Vec<(u8, u8, RamState)> = Vec::new();
    for &(slot, state) in states {
        match runs.last_mut() {
            Some((_, last, s)) if *s == state && *last + 1 == slot => *last = slot,
            _ => runs.push((slot, slot, state)),
        }
    }
    let runs: Vec<String> = runs
        .iter()
        .map(|&(first, last, state)| {
            let (a, b) = (u16::from(first) + 1, u16::from(last) + 1);
            let bs = if a == b { format!("BS {a}") } else { format!("BS {a}–{b}") };
            format!("{bs} {}", ram_state_words(state, restoring))
        })
        .collect();
    runs.join("; ")
}

fn partial_write_message(restoring: bool, slots: &[SlotState], persisted: PersistState, cause: &ClientError) -> String {
    let what = if restoring { "restoring the previous records" } else { "writing" };
    let geometry: Vec<(u8, RamState)> = slots.iter().map(|s| (s.slot, s.geometry)).collect();
    let mut out = format!(
        "{what} failed part-way ({cause}). Geometry in the Crazyflie's RAM now: {}.",
        describe_records(&geometry, restoring)
    );
    let calibration: Vec<(u8, RamState)> = slots.iter().filter_map(|s| Some((s.slot, s.calibration?))).collect();
    if !calibration.is_empty() {
        out += &format!(" Calibration: {}.", describe_records(&calibration, restoring));
    }
    out += match (persisted, restoring) {
        (PersistState::NotPersisted, false) => {
            " Nothing was persisted: the flash still holds the previous records, which a reboot loads."
        }
        (PersistState::NotPersisted, true) => " A restore persists nothing.",
        (PersistState::Unknown, _) => {
            " Persisting was attempted: what the flash holds, and so what a reboot loads, is unknown."
        }
    };
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::TransportError;

    #[test]
    fn a_partial_write_says_per_base_station_what_ram_holds_and_what_the_flash_holds() {
        let slot = |slot, geometry, calibration| SlotState { slot, geometry, calibration };
        let e = ClientError::PartialWrite {
            restoring: false,
            slots: vec![
                slot(0, RamState::Verified, None),
                slot(1, RamState::Verified, None),
                slot(2, RamState::Unknown, None),
                slot(3, RamState::Untouched, None),
            ],
            persisted: PersistState::NotPersisted,
            cause: Box::new(ClientError::Link(LinkError::Transport(TransportError::Disconnected))),
        };
        let text = e.to_string();
        assert!(text.starts_with("writing failed part-way (link: the device was unplugged"), "{text}");
        assert!(
            text.contains(
                "RAM now: BS 1–2 new record, verified; BS 3 unknown, it was being written when the write failed; \
                 BS 4 old record, untouched. Nothing was persisted"
            ),
            "{text}"
        );
        assert!(!text.contains("Calibration"), "{text}");

        let e = ClientError::PartialWrite {
            restoring: false,
            slots: vec![
                slot(0, RamState::Verified, Some(RamState::Verified)),
                slot(1, RamState::Verified, Some(RamState::ReadBackDiffers)),
            ],
            persisted: PersistState::Unknown,
            cause: Box::new(ClientError::VerifyFailed { what: "calibration", slot: 1 }),
        };
        let text = e.to_string();
        assert!(text.contains("(the calibration of BS 2 read back different from what was written)"), "{text}");
        assert!(text.contains("Calibration: BS 1 new record, verified; BS 2 reads back wrong."), "{text}");
        assert!(text.ends_with("what the flash holds, and so what a reboot loads, is unknown."), "{text}");
    }
}
