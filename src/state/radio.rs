//! The Crazyflie connection as the page shows it: folded from the radio
//! service's [`RadioEvent`]s (plus the URI the user types).

use std::collections::BTreeMap;

use lhgeo_crazyflie_link::plan::GeometryWritePlan;
use lhgeo_crazyflie_link::proto::CalibrationRecord;
use lhgeo_crazyflie_protocol::log::LighthouseStatus;
use lhgeo_geometry::describe::station_label;
use lhgeo_geometry::{BsId, Calibration, Pose, SystemType};

use crate::radio::event::{
    LinkChoice, RadioError, RadioEvent, SlotRecord, SwarmStatus, SystemSwitch, TocProgress, WriteProgress,
};
use crate::radio::records::system_type_of;
// the valid f32 record of a calibration, the conversion the simulated room uses for its stations
use lhgeo_crazyflie_sim::calibration_record;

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

/// One Crazyflie of a write to several.
#[derive(Clone, Debug, PartialEq)]
pub struct SwarmRow {
    /// Its URI, as listed.
    pub uri: String,
    /// Where it is.
    pub status: SwarmStatus,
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
    /// The last system-type switch the user asked for.
    pub system_switch: Option<SystemSwitch>,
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
    /// Where the simulated drone is (classroom mode), while connected to it.
    pub sim_drone: Option<Pose>,
    /// A device granted earlier: reconnect without the chooser.
    pub known_device: Option<(LinkChoice, String)>,
    /// The last error (connection-level), shown with advice.
    pub error: Option<RadioError>,
    /// The "other Crazyflies" field: one URI per line, as typed.
    pub swarm_uris: String,
    /// The last write to several Crazyflies, one row per URI in order.
    pub swarm: Vec<SwarmRow>,
    /// That write is running (the dongle is in use).
    pub swarm_running: bool,
    /// How the page connected last (kept after the link closes): a write to
    /// several Crazyflies goes where that link went.
    pub last_link: Option<LinkChoice>,
}

/// Where the calibrations of a write to several Crazyflies come from
/// ([`RadioState::swarm_calibrations`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CalibrationSource {
    /// The system config shown.
    Config,
    /// The Crazyflie the page connected to last.
    Crazyflie,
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
            system_switch: None,
            slots: BTreeMap::new(),
            status: None,
            stream: StreamState::Off,
            write_plan: None,
            write: WriteState::Idle,
            stats: (0, 0),
            sim_stations: 2,
            sim_room: None,
            sim_drone: None,
            known_device: None,
            error: None,
            swarm_uris: String::new(),
            swarm: Vec::new(),
            swarm_running: false,
            last_link: None,
        }
    }
}

/// An opened system config's calibrations as the records a write puts on
/// the Crazyflie (cfclient writes a loaded config's `calibs` with its
/// geometry).
pub fn config_calibrations(config: &BTreeMap<BsId, Calibration>) -> BTreeMap<BsId, CalibrationRecord> {
    config.iter().map(|(&s, c)| (s, calibration_record(c))).collect()
}

impl RadioState {
    /// Is a link up (or coming up), or the dongle in use by a write to
    /// several Crazyflies?
    pub fn busy(&self) -> bool {
        !matches!(self.phase, Phase::Idle) || self.swarm_running
    }

    /// The URIs of the "other Crazyflies" field: one per non-empty line,
    /// trimmed, in order.
    pub fn swarm_uri_list(&self) -> Vec<String> {
        self.swarm_uris.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::to_owned).collect()
    }

    /// Where a write to several Crazyflies goes: to the simulated
    /// classroom's Crazyflies after the page connected to the simulated one
    /// (classroom mode, no hardware), else over the Crazyradio.
    pub fn swarm_over(&self) -> LinkChoice {
        if self.last_link == Some(LinkChoice::Sim) {
            LinkChoice::Sim
        } else {
            LinkChoice::Radio
        }
    }

    /// The calibrations a write to several Crazyflies copies with the
    /// geometry, and where they come from: those of the system config shown
    /// (`config`, a cfclient file's `calibs` as [`config_calibrations`]
    /// makes them records), as cfcli writes a file's;
    /// else every valid one read from the Crazyflie the page connected to
    /// last (it decoded them from the stations' light), as cfclient saves
    /// them beside the geometry. `None` when there are neither: the write
    /// then leaves calibrations alone.
    pub fn swarm_calibrations(
        &self,
        config: &BTreeMap<BsId, CalibrationRecord>,
    ) -> Option<(CalibrationSource, BTreeMap<BsId, CalibrationRecord>)> {
        if !config.is_empty() {
            return Some((CalibrationSource::Config, config.clone()));
        }
        let read: BTreeMap<_, _> = self.slots.iter().filter_map(|(&s, r)| Some((s, r.record.calibration?))).collect();
        (!read.is_empty()).then_some((CalibrationSource::Crazyflie, read))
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
                let swarm_uris = std::mem::take(&mut self.swarm_uris);
                let swarm = std::mem::take(&mut self.swarm);
                *self = RadioState {
                    uri,
                    known_device,
                    sim_stations,
                    swarm_uris,
                    swarm,
                    phase: Phase::Connecting(c),
                    last_link: Some(c),
                    ..RadioState::default()
                };
            }
            RadioEvent::Connected { choice, device, uri } => self.phase = Phase::Connected { choice, device, uri },
            RadioEvent::Protocol(v) => self.protocol = Some(v),
            RadioEvent::Toc(p) => self.toc = Some(p),
            RadioEvent::Ready => self.ready = true,
            RadioEvent::SystemType(t) => self.system_type = Some(t),
            RadioEvent::SystemSwitch(s) => self.system_switch = Some(s),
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
            RadioEvent::SimDrone(p) => self.sim_drone = Some(p),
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
            RadioEvent::SwarmStarted(uris) => {
                self.swarm = uris.into_iter().map(|uri| SwarmRow { uri, status: SwarmStatus::Waiting }).collect();
                self.swarm_running = true;
            }
            RadioEvent::Swarm { index, status } => {
                if let Some(row) = self.swarm.get_mut(index) {
                    row.status = status;
                }
            }
            RadioEvent::SwarmDone => self.swarm_running = false,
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
                self.sim_drone = None;
                self.slots.values_mut().for_each(|r| r.rate_hz = None);
            }
        }
    }

    /// The Lighthouse system the Crazyflie is set to, when known.
    pub fn system(&self) -> Option<SystemType> {
        self.system_type.and_then(system_type_of)
    }

    /// Why a geometry cannot be written now because of the system type:
    /// a switch not yet applied by the firmware would wipe it later.
    pub fn write_blocked(&self) -> Option<String> {
        match &self.system_switch {
            Some(SystemSwitch::Switching(t)) => Some(format!("switching to {} first", system_name(*t))),
            Some(SystemSwitch::Pending(t)) => Some(format!(
                "the switch to {} is not applied yet: put the Crazyflie where its deck sees a base station, \
                 then check again",
                system_name(*t)
            )),
            _ => None,
        }
    }

    /// What switching to `to` erases, for the user to read before saying
    /// yes: every geometry and calibration in the Crazyflie's RAM (the
    /// firmware's wipe, crazyflie-firmware lighthouse_core.c
    /// lighthouseUpdateSystemType()), named slot by slot as read.
    pub fn switch_warning(&self, to: SystemType) -> String {
        let list = |f: &dyn Fn(&SlotRecord) -> bool| {
            let v: Vec<String> =
                self.slots.iter().filter(|(_, r)| f(&r.record)).map(|(&s, _)| station_label(s)).collect();
            if v.is_empty() {
                "none".to_owned()
            } else {
                v.join(", ")
            }
        };
        format!(
            "Switching to {} erases every base-station geometry and calibration in the Crazyflie's RAM \
             (geometry now: {}; calibration now: {}). Copies stored in flash come back at the next restart \
             unless a new geometry is written. The firmware makes the switch when the deck next sees a base \
             station; writing is refused until it has.",
            system_name(to),
            list(&|r| r.geometry.is_some()),
            list(&|r| r.calibration.is_some()),
        )
    }

    /// What is wrong with the geometry on the Crazyflie, station by station,
    /// from the latest status bitmaps (the firmware's own bookkeeping,
    /// crazyflie-firmware lighthouse_core.c): a station whose calibration
    /// changed since its geometry was stored was replaced or re-mounted
    /// (cfclient shows it orange); a station received but without geometry
    /// is not used for positioning.
    pub fn health(&self) -> Vec<(BsId, String)> {
        let Some(s) = self.status else { return vec![] };
        let bit = |m: u16, b: BsId| b < 16 && m & (1 << b) != 0;
        let mut notes = vec![];
        for b in 0..16u8 {
            if bit(s.bs_geo_val.0, b) && bit(s.bs_cal_ud.0, b) {
                notes.push((
                    b,
                    format!(
                        "{}: its calibration changed since its geometry was stored — the station was probably \
                         replaced or re-mounted, so its geometry may be wrong. Capture new samples where it is seen \
                         and write the new solution.",
                        station_label(b)
                    ),
                ));
            } else if bit(s.bs_receive.0, b) && !bit(s.bs_geo_val.0, b) {
                notes.push((
                    b,
                    format!(
                        "{}: received, but the Crazyflie has no geometry for it, so positioning does not use it. \
                         Include it in a solution and write that.",
                        station_label(b)
                    ),
                ));
            }
        }
        notes
    }

    /// Stations whose angles arrive now (packets in the last rate window).
    pub fn receiving(&self) -> impl Iterator<Item = BsId> + '_ {
        self.slots.iter().filter(|(_, r)| r.rate_hz.is_some_and(|h| h > 0.0)).map(|(&s, _)| s)
    }
}

/// The system's name as the page writes it.
pub fn system_name(t: SystemType) -> &'static str {
    match t {
        SystemType::Lh1 => "Lighthouse 1 (V1 base stations)",
        SystemType::Lh2 => "Lighthouse 2 (V2 base stations)",
    }
}
