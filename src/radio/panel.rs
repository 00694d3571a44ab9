//! The connection panel's own state: a pure reducer ([`PanelState::reduce`]),
//! fed by [`PanelAction`]s from the session tasks in [`super::session`].

use std::collections::BTreeMap;

use lhgeo_crazyflie_link::client::BsStatus;

use super::session::PanelError;

/// How to reach the Crazyflie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkChoice {
    /// Over a Crazyradio PA / 2.0 (editable `radio://` URI).
    Radio,
    /// The Crazyflie's USB cable (`usb://0`).
    Usb,
    /// The in-page simulator (no hardware).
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

/// Where the connection is.
#[derive(Clone, Debug, PartialEq)]
pub enum Phase {
    /// Not connected.
    Idle,
    /// Chooser shown / device being opened / link starting.
    Connecting(LinkChoice),
    /// Link up (TOC and records may still be loading).
    Connected {
        /// How.
        choice: LinkChoice,
        /// Product string of the device.
        device: String,
        /// URI in use.
        uri: String,
    },
    /// User asked to disconnect; waiting for the link to stop.
    Disconnecting,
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
    /// Served from the localStorage cache.
    pub cached: bool,
}

/// What the Crazyflie holds for one base-station slot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BsRow {
    /// Geometry origin if the record is valid, m.
    pub origin: Option<[f32; 3]>,
    /// Calibration UID if the record is valid.
    pub calibration_uid: Option<u32>,
    /// Angle packets per second (while streaming).
    pub rate_hz: Option<f64>,
}

/// Angle-stream state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StreamState {
    /// Off.
    Off,
    /// Being switched on or off.
    Switching,
    /// On.
    On,
}

/// Write-geometry state.
#[derive(Clone, Debug, PartialEq)]
pub enum WriteState {
    /// Nothing attempted.
    Idle,
    /// Writing `n` records to RAM, then reading them back.
    Writing(usize),
    /// Read-back matched; persisting to flash.
    Persisting(u16),
    /// Stored in flash (slot mask).
    Persisted(u16),
    /// Failed (nothing persisted).
    Failed(PanelError),
}

/// Everything the panel shows.
#[derive(Clone, Debug, PartialEq)]
pub struct PanelState {
    /// Editable radio URI.
    pub uri: String,
    /// Connection phase.
    pub phase: Phase,
    /// CRTP protocol version of the Crazyflie.
    pub protocol: Option<u8>,
    /// Last TOC progress.
    pub toc: Option<TocProgress>,
    /// Both TOCs loaded.
    pub toc_ready: bool,
    /// Base-station records read (slot → row); empty until read.
    pub bs: BTreeMap<u8, BsRow>,
    /// Latest Lighthouse status bitmaps.
    pub status: Option<BsStatus>,
    /// Angle stream.
    pub stream: StreamState,
    /// Geometry write.
    pub write: WriteState,
    /// Link counters `(transactions, acked)`.
    pub stats: (u64, u64),
    /// The last error (connection-level), shown with advice.
    pub error: Option<PanelError>,
}

/// The default radio URI.
pub const DEFAULT_URI: &str = "radio://0/80/2M/E7E7E7E7E7";

impl Default for PanelState {
    fn default() -> Self {
        PanelState {
            uri: DEFAULT_URI.to_owned(),
            phase: Phase::Idle,
            protocol: None,
            toc: None,
            toc_ready: false,
            bs: BTreeMap::new(),
            status: None,
            stream: StreamState::Off,
            write: WriteState::Idle,
            stats: (0, 0),
            error: None,
        }
    }
}

/// Everything that changes the panel.
#[derive(Clone, Debug, PartialEq)]
pub enum PanelAction {
    /// URI edited.
    SetUri(String),
    /// A connect button was pressed.
    Connecting(LinkChoice),
    /// The link is up.
    Connected {
        /// How.
        choice: LinkChoice,
        /// Device product string.
        device: String,
        /// URI.
        uri: String,
    },
    /// Protocol version checked.
    Protocol(u8),
    /// TOC progress.
    Toc(TocProgress),
    /// Both TOCs loaded.
    TocReady,
    /// Geometry (valid origin) and calibration (valid uid) of every slot.
    Records(Vec<(Option<[f32; 3]>, Option<u32>)>),
    /// Stream being switched.
    StreamSwitching,
    /// Stream on / off.
    Stream(bool),
    /// Packet rates per slot over the last window.
    Rates(BTreeMap<u8, f64>),
    /// New status bitmaps.
    Status(BsStatus),
    /// Link counters.
    Stats(u64, u64),
    /// Writing `n` geometry records.
    WriteStarted(usize),
    /// Read-back verified (mask), persisting.
    WriteVerified(u16),
    /// Persisted (mask).
    WritePersisted(u16),
    /// Write failed.
    WriteFailed(PanelError),
    /// Something failed during connect (the link is closed).
    Failed(PanelError),
    /// An operation failed while the link stays up (e.g. switching the stream).
    Error(PanelError),
    /// User pressed disconnect.
    Disconnecting,
    /// The link ended (after a user disconnect, or lost: then `Some(error)`).
    Ended(Option<PanelError>),
    /// Hide the error.
    DismissError,
}

impl PanelState {
    /// Is a link up (or coming up)?
    pub fn busy(&self) -> bool {
        !matches!(self.phase, Phase::Idle)
    }

    /// The pure reducer.
    pub fn reduce(mut self, action: PanelAction) -> Self {
        match action {
            PanelAction::SetUri(u) => self.uri = u,
            PanelAction::Connecting(c) => {
                let uri = std::mem::take(&mut self.uri);
                self = PanelState { uri, phase: Phase::Connecting(c), ..PanelState::default() };
            }
            PanelAction::Connected { choice, device, uri } => self.phase = Phase::Connected { choice, device, uri },
            PanelAction::Protocol(v) => self.protocol = Some(v),
            PanelAction::Toc(p) => self.toc = Some(p),
            PanelAction::TocReady => self.toc_ready = true,
            PanelAction::Records(records) => {
                let old = std::mem::take(&mut self.bs);
                self.bs = records
                    .into_iter()
                    .enumerate()
                    .map(|(slot, (origin, calibration_uid))| {
                        let slot = slot as u8;
                        let rate_hz = old.get(&slot).and_then(|r| r.rate_hz);
                        (slot, BsRow { origin, calibration_uid, rate_hz })
                    })
                    .collect();
            }
            PanelAction::StreamSwitching => self.stream = StreamState::Switching,
            PanelAction::Stream(on) => {
                self.stream = if on { StreamState::On } else { StreamState::Off };
                if !on {
                    self.bs.values_mut().for_each(|r| r.rate_hz = None);
                }
            }
            PanelAction::Rates(rates) => {
                for (slot, row) in self.bs.iter_mut() {
                    row.rate_hz = Some(rates.get(slot).copied().unwrap_or(0.0));
                }
                for (slot, r) in rates {
                    self.bs.entry(slot).or_default().rate_hz = Some(r);
                }
            }
            PanelAction::Status(s) => self.status = Some(s),
            PanelAction::Stats(t, a) => self.stats = (t, a),
            PanelAction::WriteStarted(n) => self.write = WriteState::Writing(n),
            PanelAction::WriteVerified(m) => self.write = WriteState::Persisting(m),
            PanelAction::WritePersisted(m) => self.write = WriteState::Persisted(m),
            PanelAction::WriteFailed(e) => self.write = WriteState::Failed(e),
            PanelAction::Failed(e) => {
                self.error = Some(e);
                self.phase = Phase::Idle;
                self.stream = StreamState::Off;
            }
            PanelAction::Error(e) => self.error = Some(e),
            PanelAction::Disconnecting => self.phase = Phase::Disconnecting,
            PanelAction::Ended(e) => {
                if let Some(e) = e {
                    self.error = Some(e);
                }
                self.phase = Phase::Idle;
                self.stream = StreamState::Off;
                self.bs.values_mut().for_each(|r| r.rate_hz = None);
            }
            PanelAction::DismissError => self.error = None,
        }
        self
    }
}
