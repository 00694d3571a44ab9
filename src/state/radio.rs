//! The Crazyflie connection as the page shows it: folded from the radio
//! service's [`RadioEvent`]s (plus the URI the user types).

use std::collections::BTreeMap;

use lhgeo_crazyflie_link::plan::GeometryWritePlan;
use lhgeo_crazyflie_protocol::log::LighthouseStatus;
use lhgeo_geometry::{BsId, Pose};

use crate::radio::event::{LinkChoice, RadioError, RadioEvent, SlotRecord, TocProgress, WriteProgress};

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

/// What the page knows of one slot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SlotRow {
    /// As read from the Crazyflie.
    pub record: SlotRecord,
    /// Angle packets per second (while streaming).
    pub rate_hz: Option<f64>,
}

/// Geometry write state.
#[derive(Clone, Debug, PartialEq)]
pub enum WriteState {
    /// Nothing attempted.
    Idle,
    /// In progress or finished.
    Progress(WriteProgress),
}

/// Everything the connection panel shows.
#[derive(Clone, Debug, PartialEq)]
pub struct RadioState {
    /// Editable radio URI.
    pub uri: String,
    /// Connection phase.
    pub phase: Phase,
    /// CRTP protocol version of the Crazyflie.
    pub protocol: Option<u8>,
    /// Last TOC progress.
    pub toc: Option<TocProgress>,
    /// Both TOCs loaded.
    pub ready: bool,
    /// `lighthouse.systemType` (1 LH1, 2 LH2), once read.
    pub system_type: Option<u8>,
    /// Base-station slots read (slot → row); empty until read.
    pub slots: BTreeMap<BsId, SlotRow>,
    /// Latest Lighthouse status bitmaps.
    pub status: Option<LighthouseStatus>,
    /// Angle stream.
    pub stream: StreamState,
    /// What a write would change, shown for the user to confirm.
    pub write_plan: Option<GeometryWritePlan>,
    /// Geometry write.
    pub write: WriteState,
    /// Link counters `(transactions, acked)`.
    pub stats: (u64, u64),
    /// Base stations of the simulated room to connect to.
    pub sim_stations: u8,
    /// The simulated room's truth, while connected to the simulator.
    pub sim_room: Option<BTreeMap<BsId, Pose>>,
    /// A device granted earlier: reconnect without the chooser.
    pub known_device: Option<(LinkChoice, String)>,
    /// The last error (connection-level), shown with advice.
    pub error: Option<RadioError>,
}

/// The default radio URI.
pub use crate::radio::DEFAULT_URI;

impl Default for RadioState {
    fn default() -> Self {
        RadioState {
            uri: DEFAULT_URI.to_owned(),
            phase: Phase::Idle,
            protocol: None,
            toc: None,
            ready: false,
            system_type: None,
            slots: BTreeMap::new(),
            status: None,
            stream: StreamState::Off,
            write_plan: None,
            write: WriteState::Idle,
            stats: (0, 0),
            sim_stations: 2,
            sim_room: None,
            known_device: None,
            error: None,
        }
    }
}

impl RadioState {
    /// Is a link up (or coming up)?
    pub fn busy(&self) -> bool {
        !matches!(self.phase, Phase::Idle)
    }

    /// Is the link up?
    pub fn connected(&self) -> bool {
        matches!(self.phase, Phase::Connected { .. })
    }

    /// Is a write running?
    pub fn writing(&self) -> bool {
        matches!(
            self.write,
            WriteState::Progress(WriteProgress::Writing(_) | WriteProgress::Verified(_) | WriteProgress::Restoring)
        )
    }

    /// Folds one event of the radio service.
    pub fn apply(&mut self, event: RadioEvent) {
        match event {
            RadioEvent::Connecting(c) => {
                let uri = std::mem::take(&mut self.uri);
                let known_device = self.known_device.take();
                let sim_stations = self.sim_stations;
                *self = RadioState {
                    uri,
                    known_device,
                    sim_stations,
                    phase: Phase::Connecting(c),
                    ..RadioState::default()
                };
            }
            RadioEvent::Connected { choice, device, uri } => self.phase = Phase::Connected { choice, device, uri },
            RadioEvent::Protocol(v) => self.protocol = Some(v),
            RadioEvent::Toc(p) => self.toc = Some(p),
            RadioEvent::Ready => self.ready = true,
            RadioEvent::SystemType(t) => self.system_type = Some(t),
            RadioEvent::Records(records) => {
                let old = std::mem::take(&mut self.slots);
                self.slots = records
                    .into_iter()
                    .enumerate()
                    .filter_map(|(slot, record)| {
                        let slot = BsId::try_from(slot).ok()?;
                        let rate_hz = old.get(&slot).and_then(|r| r.rate_hz);
                        Some((slot, SlotRow { record, rate_hz }))
                    })
                    .collect();
            }
            RadioEvent::StreamSwitching => self.stream = StreamState::Switching,
            RadioEvent::Stream(on) => {
                self.stream = if on { StreamState::On } else { StreamState::Off };
                if !on {
                    self.slots.values_mut().for_each(|r| r.rate_hz = None);
                }
            }
            // Samples are the capture's business; the panel shows rates.
            RadioEvent::Angles(_) | RadioEvent::Gyro(_) => {}
            RadioEvent::SimRoom(room) => self.sim_room = Some(room),
            RadioEvent::Rates(rates) => {
                for (slot, row) in self.slots.iter_mut() {
                    row.rate_hz = Some(rates.get(slot).copied().unwrap_or(0.0));
                }
                for (slot, r) in rates {
                    self.slots.entry(slot).or_default().rate_hz = Some(r);
                }
            }
            RadioEvent::Status(s) => self.status = Some(s),
            RadioEvent::Stats { transactions, acked } => self.stats = (transactions, acked),
            RadioEvent::WritePlan(p) => self.write_plan = p,
            RadioEvent::Write(w) => self.write = WriteState::Progress(w),
            RadioEvent::KnownDevice(d) => self.known_device = d,
            RadioEvent::Error(e) => self.error = Some(e),
            RadioEvent::Disconnecting => self.phase = Phase::Disconnecting,
            RadioEvent::Failed(e) => {
                self.error = Some(e);
                self.phase = Phase::Idle;
                self.stream = StreamState::Off;
            }
            RadioEvent::Disconnected(e) => {
                if let Some(e) = e {
                    self.error = Some(e);
                }
                self.phase = Phase::Idle;
                self.stream = StreamState::Off;
                self.write_plan = None;
                self.slots.values_mut().for_each(|r| r.rate_hz = None);
            }
        }
    }

    /// Stations whose angles arrive now (packets in the last rate window).
    pub fn receiving(&self) -> impl Iterator<Item = BsId> + '_ {
        self.slots.iter().filter(|(_, r)| r.rate_hz.is_some_and(|h| h > 0.0)).map(|(&s, _)| s)
    }
}
