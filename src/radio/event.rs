//! What the radio service says and what it is told: [`RadioEvent`]s out,
//! [`RadioCommand`]s in. Domain terms only (no UI action is named here), and
//! portable, so the page's reducer that folds these events is host-tested.

use std::collections::BTreeMap;

use lhgeo_crazyflie_link::plan::GeometryWritePlan;
use lhgeo_crazyflie_link::proto::CalibrationRecord;
use lhgeo_crazyflie_link::swarm::{CalibrationChange, SwarmError};
use lhgeo_crazyflie_link::transport::TransportError;
use lhgeo_crazyflie_link::uri::UriError;
use lhgeo_crazyflie_link::{ClientError, LinkError};
use lhgeo_crazyflie_protocol::log::LighthouseStatus;
use lhgeo_formats::AnglePacket;
use lhgeo_geometry::{BsId, Pose, SystemType};

use crate::usb_error;

/// How to reach the Crazyflie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkChoice {
    /// Over a Crazyradio PA / 2.0 (editable `radio://` URI).
    Radio,
    /// The Crazyflie's USB cable (`usb://0`).
    Usb,
    /// The in-page simulated Crazyflie in a simulated room (no hardware).
    Sim,
}

impl LinkChoice {
    /// Short name for the UI.
    pub fn label(self) -> &'static str {
        match self {
            LinkChoice::Radio => "Crazyradio",
            LinkChoice::Usb => "USB cable",
            LinkChoice::Sim => "Simulated Crazyflie",
        }
    }
}

/// TOC download progress.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TocProgress {
    /// "param" or "log".
    pub which: &'static str,
    /// Items done.
    pub done: usize,
    /// Items in total.
    pub total: usize,
    /// Served from the page's TOC cache.
    pub cached: bool,
}

/// What the Crazyflie holds for one base-station slot.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SlotRecord {
    /// `world_from_bs` if the geometry record is valid.
    pub geometry: Option<Pose>,
    /// The calibration record if it is valid (what a write to other
    /// Crazyflies copies).
    pub calibration: Option<CalibrationRecord>,
}

impl SlotRecord {
    /// The base station's uid, from its valid calibration.
    pub fn calibration_uid(&self) -> Option<u32> {
        self.calibration.map(|c| c.uid)
    }
}

/// Where a geometry write is.
#[derive(Clone, Debug, PartialEq)]
pub enum WriteProgress {
    /// Writing `n` records to RAM and reading them back.
    Writing(usize),
    /// Read-back matched (slot mask); storing to flash.
    Verified(u32),
    /// Stored in flash: the slots that now hold a geometry, those whose
    /// earlier geometry was cleared, and those whose calibration the write
    /// changed (masks).
    Persisted { written: u32, cleared: u32, calibrations: u32 },
    /// Failed. A failure before the first byte left the drone as it was; one
    /// part-way is a [`ClientError::PartialWrite`] saying, per slot, what
    /// the drone's RAM holds now and whether flash was touched — the page
    /// then offers [`RadioCommand::RestoreGeometry`].
    Failed(RadioError),
    /// Writing back what the drone held before the failed write.
    Restoring,
    /// RAM holds the records it had before the write again (slot mask of
    /// the slots rewritten); flash was not touched by the restore.
    Restored(u32),
}

/// Where a switch of `lighthouse.systemType` is.
#[derive(Clone, Debug, PartialEq)]
pub enum SystemSwitch {
    /// Written; waiting for the firmware to apply it (it does when the deck
    /// next sees a base station).
    Switching(SystemType),
    /// Not applied yet: no base station was in view. Writing a geometry is
    /// refused until it is, because the late wipe would erase it.
    Pending(SystemType),
    /// The Crazyflie runs `to` now; `changed` is false when it already did
    /// (nothing was erased).
    Done { to: SystemType, changed: bool },
    /// The switch could not be made or checked (the link stays up).
    Failed(RadioError),
}

/// Where writing to one Crazyflie of [`RadioCommand::WriteToMany`] is.
#[derive(Clone, Debug, PartialEq)]
pub enum SwarmStatus {
    /// Not reached yet.
    Waiting,
    /// Connecting, reading its slots and, if they differ, writing.
    Connecting,
    /// Its read-back already matched every slot: nothing written.
    Skipped,
    /// Written, verified by read-back and stored in flash (slot masks as
    /// [`WriteProgress::Persisted`]).
    Written {
        /// Slots that now hold a geometry.
        written: u32,
        /// Slots whose earlier geometry was cleared.
        cleared: u32,
        /// Its geometry differed (false: only calibrations did; the geometry
        /// was written again as it was).
        geometry_changed: bool,
        /// What the calibration part did, when calibrations were written
        /// (`None`: none were given, its calibrations were left alone).
        calibration: Option<CalibrationChange>,
    },
    /// This one failed; the others are still tried.
    Failed(RadioError),
    /// Not tried: the user stopped the sequence before it was reached.
    Cancelled,
}

/// Everything the radio service reports, in the order it happens.
#[derive(Clone, Debug, PartialEq)]
pub enum RadioEvent {
    /// A connection attempt started (the chooser may be open).
    Connecting(LinkChoice),
    /// The link is up (TOC and records still to come).
    Connected {
        /// How.
        choice: LinkChoice,
        /// Product string of the device.
        device: String,
        /// URI in use.
        uri: String,
    },
    /// CRTP protocol version of the Crazyflie.
    Protocol(u8),
    /// TOC download progress.
    Toc(TocProgress),
    /// Both TOCs are loaded: the Crazyflie is ready.
    Ready,
    /// `lighthouse.systemType` as the Crazyflie has it (1 LH1, 2 LH2).
    SystemType(u8),
    /// A system-type switch asked for by the user, and how it went.
    SystemSwitch(SystemSwitch),
    /// Geometry and calibration of every slot, as read from the Crazyflie.
    Records(Vec<SlotRecord>),
    /// The angle stream is being switched.
    StreamSwitching,
    /// The angle stream is on or off.
    Stream(bool),
    /// Angle packets received since the last batch (time order; receive time
    /// on the page's clock, seconds).
    Angles(Vec<AnglePacket>),
    /// Gyro readings since the last batch: `(time s, z rate °/s)` (the
    /// `gyro.z` log variable, for the hands-free twist gesture).
    Gyro(Vec<(f64, f64)>),
    /// The simulated room's true geometry (the in-page simulator only), to
    /// compare a solution with.
    SimRoom(BTreeMap<BsId, Pose>),
    /// Where the simulated drone was put (the in-page simulator only):
    /// `world_from_cf`, room frame.
    SimDrone(Pose),
    /// Packets per second per base station over the last window.
    Rates(BTreeMap<BsId, f64>),
    /// New Lighthouse status bitmaps.
    Status(LighthouseStatus),
    /// Link counters.
    Stats {
        /// Radio transactions.
        transactions: u64,
        /// Of which acknowledged.
        acked: u64,
    },
    /// What writing a geometry would do, slot by slot (nothing written yet),
    /// or `None` when the preview is withdrawn.
    WritePlan(Option<GeometryWritePlan>),
    /// Geometry write progress.
    Write(WriteProgress),
    /// Writing to several Crazyflies started, with these URIs in this order
    /// (all [`SwarmStatus::Waiting`]).
    SwarmStarted(Vec<String>),
    /// The URI at `index` of the list is at `status`.
    Swarm {
        /// Position in the list of [`RadioEvent::SwarmStarted`].
        index: usize,
        /// Where it is.
        status: SwarmStatus,
    },
    /// Every URI of the list has its outcome (or was cancelled); the dongle
    /// is closed.
    SwarmDone,
    /// A device this page may use without the chooser (or none any more).
    KnownDevice(Option<(LinkChoice, String)>),
    /// An operation failed while the link stays up.
    Error(RadioError),
    /// The link is being closed on request.
    Disconnecting,
    /// Connecting failed; the link is closed.
    Failed(RadioError),
    /// The link ended: by request (`None`) or lost (`Some`).
    Disconnected(Option<RadioError>),
}

/// How far [`RadioCommand::KnockSimStation`] moves a station, m.
pub const KNOCK_M: f64 = 0.05;
/// How far it turns it, °.
pub const KNOCK_DEG: f64 = 1.0;

/// What a write to the connected Crazyflie puts there.
#[derive(Clone, Debug, PartialEq)]
pub struct SystemWrite {
    /// `world_from_bs` by id; slots it lacks are cleared, as cflib does.
    pub geometry: BTreeMap<BsId, Pose>,
    /// Calibrations by slot (slots not given are cleared, as cflib does);
    /// empty: calibrations are left alone.
    pub calibrations: BTreeMap<BsId, CalibrationRecord>,
}

/// What the radio service is asked to do.
#[derive(Clone, Debug, PartialEq)]
pub enum RadioCommand {
    /// Connect as `choice`; `uri` is used for the Crazyradio.
    Connect {
        /// How.
        choice: LinkChoice,
        /// The `radio://` URI (ignored for USB and the simulator).
        uri: String,
        /// Base stations in the simulated room (the simulator only).
        sim_stations: u8,
    },
    /// Put the simulated drone at `world_from_cf` (classroom mode); with
    /// `twist`, flick it about its z axis first (the hands-free gesture).
    MoveSimDrone {
        /// Where, world frame.
        world_from_cf: Pose,
        /// Twist it first.
        twist: bool,
    },
    /// Classroom mode: knock the simulated room's station `bs` — shift it
    /// [`KNOCK_M`] along its own +y and turn it [`KNOCK_DEG`] about z — as a
    /// bumped tripod would; the room's truth (`RadioEvent::SimRoom`) follows.
    KnockSimStation(BsId),
    /// Ask the Crazyflie to flash its LEDs for a sample taken (`true`) or
    /// refused, as cflib's geometry estimation does; best effort, and only
    /// sent to firmware that has it (2025.09 on).
    NotifyUser(bool),
    /// Connect to the device granted earlier, without the chooser.
    Reconnect,
    /// Close the link.
    Disconnect,
    /// Switch the angle stream on or off.
    SetStream(bool),
    /// Make the Crazyflie run this Lighthouse system. Changing it erases
    /// every geometry and calibration in its RAM: the page asks the user
    /// first. Waits until the firmware has applied it (see
    /// [`SystemSwitch`]); asking again re-checks a pending switch.
    SetSystemType(SystemType),
    /// Show what writing this geometry (and calibrations) would change on
    /// the Crazyflie.
    PlanWrite(SystemWrite),
    /// Withdraw the preview.
    CancelWrite,
    /// After a write that failed part-way: put back what every slot held
    /// before it (read before the write), verify, store nothing.
    RestoreGeometry,
    /// Write the geometry as the whole system (slots it lacks are cleared,
    /// as cflib does), and the calibrations if any, verify by read-back,
    /// persist, re-read.
    WriteSystem(SystemWrite),
    /// Write the geometry and calibrations to each of these Crazyflies, in
    /// order (what cfcli's `swarm lh write/check` does): the link open now
    /// is closed first; each URI is connected, skipped when its slots
    /// already hold both, else written, verified and persisted, then closed.
    /// A failure on one does not stop the others.
    WriteToMany {
        /// `radio://` URIs, one per Crazyflie.
        uris: Vec<String>,
        /// `world_from_bs` by id.
        geometry: BTreeMap<BsId, Pose>,
        /// Calibrations by slot, written with the geometry (slots not given
        /// are cleared, as cflib does); empty: calibrations are left alone.
        calibrations: BTreeMap<BsId, CalibrationRecord>,
        /// Over the Crazyradio ([`LinkChoice::Radio`]), or to the simulated
        /// classroom's Crazyflies ([`LinkChoice::Sim`]).
        over: LinkChoice,
        /// The system the geometry was solved for: a Crazyflie running the
        /// other one is not written.
        system: Option<SystemType>,
    },
    /// Stop [`RadioCommand::WriteToMany`] after the Crazyflie it is at.
    CancelWriteToMany,
}

/// Why a radio operation failed. `Display` is what the page shows;
/// [`RadioError::advice`] adds the known fix.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RadioError {
    /// WebUSB before there is a link (no WebUSB, the chooser, permissions).
    #[error("{0}")]
    Usb(#[from] TransportError),
    /// The link.
    #[error("link: {0}")]
    Link(#[from] LinkError),
    /// The Crazyflie client.
    #[error("{0}")]
    Client(#[from] ClientError),
    /// The URI field.
    #[error("invalid URI: {0}")]
    Uri(#[from] UriError),
    /// Write asked for without a geometry.
    #[error("no solved geometry to write yet: solve a session first")]
    NoGeometry,
    /// A command that needs a link arrived without one.
    #[error("not connected to a Crazyflie")]
    NotConnected,
    /// The Crazyflie runs the other Lighthouse system than the geometry's.
    #[error("this Crazyflie runs lighthouse.systemType {found}, the geometry was solved for {wanted}: not written")]
    WrongSystem {
        /// `lighthouse.systemType` of the geometry (1 LH1, 2 LH2).
        wanted: u8,
        /// That of the Crazyflie.
        found: u8,
    },
    /// Restore asked for, but no write has failed part-way since the page opened.
    #[error("nothing to restore: no write failed part-way")]
    NothingToRestore,
}

impl From<SwarmError> for RadioError {
    fn from(e: SwarmError) -> Self {
        match e {
            SwarmError::Link(e) => RadioError::Link(e),
            SwarmError::Client(e) => RadioError::Client(e),
            SwarmError::WrongSystem { wanted, found } => RadioError::WrongSystem { wanted, found },
        }
    }
}

impl RadioError {
    /// Advice for the user, when there is a known fix.
    pub fn advice(&self) -> Option<&'static str> {
        if let RadioError::Client(ClientError::PartialWrite { cause, .. }) = self {
            return RadioError::Client((**cause).clone()).advice();
        }
        match self {
            RadioError::Usb(t)
            | RadioError::Link(LinkError::Transport(t))
            | RadioError::Client(ClientError::Link(LinkError::Transport(t))) => usb_error::advice(t),
            RadioError::Link(LinkError::NoCrazyflie(_)) => Some(
                "Is the Crazyflie switched on? Check channel, data rate and address in the URI (cfclient shows them \
                 under Connect → Configure 2.x).",
            ),
            RadioError::Link(LinkError::DongleTooOld(_)) => {
                Some("Update the Crazyradio firmware (≥ 0.5) with cfclient's bootloader.")
            }
            RadioError::Link(LinkError::LinkLost(_))
            | RadioError::Client(ClientError::Link(LinkError::LinkLost(_))) => {
                Some("The Crazyflie stopped answering: out of range, battery, or rebooted. Connect again.")
            }
            RadioError::Client(ClientError::NoLighthouseDeck) => {
                Some("No Lighthouse deck detected: check the deck is seated and restart the Crazyflie.")
            }
            RadioError::Client(ClientError::ProtocolVersionNotSupported { .. }) => {
                Some("Update the Crazyflie firmware.")
            }
            _ => None,
        }
    }
}
