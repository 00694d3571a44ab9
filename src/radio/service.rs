//! The radio service: takes [`RadioCommand`]s, runs the link (WebUSB
//! Crazyradio, WebUSB Crazyflie cable, or the in-page simulated Crazyflie)
//! with `spawn_local`, and reports everything as [`RadioEvent`]s through one
//! callback. It knows nothing of the page's state or actions.

use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::rc::Rc;
use std::time::Duration;

use futures::future::{select, Either};
use futures::StreamExt;
use lhgeo_crazyflie_link::client::{Progress, SystemTypeChange, TocCache, WipeAcknowledged};
use lhgeo_crazyflie_link::connection::{self, LinkOptions};
use lhgeo_crazyflie_link::plan::GeometryWritePlan;
use lhgeo_crazyflie_link::proto::{CalibrationRecord, GeometryRecord};
use lhgeo_crazyflie_link::swarm::{self, SwarmOutcome};
use lhgeo_crazyflie_link::transport::UsbTransport;
use lhgeo_crazyflie_link::uri::{LinkUri, UriError};
use lhgeo_crazyflie_link::{ClientError, ClientOptions, Crazyflie, LinkError, SharedClock};
use lhgeo_crazyflie_sim::crazyflie::{DeckPath, Scene};
use lhgeo_crazyflie_sim::{Sim, SimCrazyflie, SimOptions};
use lhgeo_formats::{AnglePacket, MatchedGroup};
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, Pose, SystemType};
use wasm_bindgen_futures::spawn_local;
use web_sys::UsbDevice;

use super::clock::{BrowserClock, PacedClock};
use super::event::{
    LinkChoice, RadioCommand, RadioError, RadioEvent, SlotRecord, SwarmStatus, SystemSwitch, SystemWrite, TocProgress,
    WriteProgress,
};
use super::records::{geometry_from_pose, pose_from_geometry, wire_system_type};
use super::toc_cache::LocalStorageTocCache;
use crate::usb::{self, DeviceKind, WebUsbTransport};

fn records(geometry: &BTreeMap<BsId, Pose>) -> BTreeMap<u8, GeometryRecord> {
    geometry.iter().map(|(&k, p)| (k, geometry_from_pose(p))).collect_by_insert()
}

/// Where events go.
pub type Emit = Rc<dyn Fn(RadioEvent)>;

/// `locSrv.enLhMtchStm` for a matched stream that runs until it is set to 0
/// (crazyflie-firmware crtp_localization_service.c: other values count groups down).
const MATCHED_UNTIL_OFF: u8 = 255;
/// How often received angle packets are handed on (a batch per event keeps
/// the page at ≤ 10 renders a second for the stream).
const ANGLE_BATCH: Duration = Duration::from_millis(100);
/// Rates are counted over this many batches (0.5 s).
const RATE_BATCHES: u32 = 5;

/// An open connection.
struct Link {
    cf: Rc<Crazyflie>,
    clock: SharedClock,
    usb: Option<Rc<WebUsbTransport>>,
    sim: Option<Rc<Classroom>>,
    stream_gen: Cell<u32>,
    closing: Cell<bool>,
    /// The driver has ended and the USB device is closed (another link
    /// may open it now).
    ended: Cell<bool>,
}

/// The page's radio: one per page.
pub struct RadioService {
    emit: Emit,
    link: RefCell<Option<Rc<Link>>>,
    known: RefCell<Option<(LinkChoice, UsbDevice)>>,
    hotplug: RefCell<Option<usb::Hotplug>>,
    /// The plan of the last write that failed part-way: it holds what every
    /// slot had before, for [`RadioCommand::RestoreGeometry`] (also after a
    /// reconnect, since the drone keeps its RAM while powered).
    failed_write: Rc<RefCell<Option<GeometryWritePlan>>>,
    /// A [`RadioCommand::WriteToMany`] is running.
    swarm_running: Cell<bool>,
    /// The user asked it to stop after the current Crazyflie.
    swarm_cancel: Cell<bool>,
    /// The simulated classroom, once the page has connected to it: kept
    /// while the page is open (and its room is not changed), so each of its
    /// Crazyflies keeps what was written to it, as real ones do.
    classroom: RefCell<Option<Rc<Classroom>>>,
}

/// The simulated classroom: one room and its Crazyflies, one per
/// [`super::CLASSROOM_URIS`], all reached by the one simulated Crazyradio.
struct Classroom {
    /// Base stations of the room (as asked for; see [`classroom`]).
    stations: u8,
    /// The radio and the Crazyflie *Simulated Crazyflie* connects to.
    sim: Sim,
    /// Every Crazyflie of the room, that one first: each has its own memory.
    drones: Vec<Rc<RefCell<SimCrazyflie>>>,
}

fn choice_of(kind: DeviceKind) -> LinkChoice {
    match kind {
        DeviceKind::Crazyradio => LinkChoice::Radio,
        DeviceKind::CrazyflieUsb => LinkChoice::Usb,
    }
}

impl RadioService {
    /// A service reporting to `emit`. Looks for devices granted earlier and
    /// watches hot-plugging, so a known device can be reconnected without
    /// the chooser.
    pub fn new(emit: Emit) -> Rc<Self> {
        let s = Rc::new(RadioService {
            emit,
            link: RefCell::new(None),
            known: RefCell::new(None),
            hotplug: RefCell::new(None),
            failed_write: Rc::new(RefCell::new(None)),
            swarm_running: Cell::new(false),
            swarm_cancel: Cell::new(false),
            classroom: RefCell::new(None),
        });
        {
            let s = s.clone();
            spawn_local(async move {
                if let Ok(devices) = usb::granted_devices().await {
                    if let Some((kind, d)) = devices.into_iter().next() {
                        s.set_known(Some((choice_of(kind), d)));
                    }
                }
            });
        }
        let weak = Rc::downgrade(&s);
        let guard = usb::watch_hotplug(Rc::new(move |plugged, kind, d| {
            if let Some(s) = weak.upgrade() {
                s.set_known(plugged.then(|| (choice_of(kind), d)));
            }
        }));
        *s.hotplug.borrow_mut() = guard;
        s
    }

    fn set_known(&self, known: Option<(LinkChoice, UsbDevice)>) {
        (self.emit)(RadioEvent::KnownDevice(known.as_ref().map(|(c, d)| (*c, usb::product_name(d)))));
        *self.known.borrow_mut() = known;
    }

    /// Carry out `cmd`; what happens is reported as events.
    pub fn command(self: &Rc<Self>, cmd: RadioCommand) {
        match cmd {
            RadioCommand::Connect { choice, uri, sim_stations } => self.connect(choice, uri, sim_stations, None),
            RadioCommand::MoveSimDrone { world_from_cf, twist } => {
                let moved = self.link.borrow().as_ref().is_some_and(|l| l.move_sim_drone(world_from_cf, twist));
                if moved {
                    (self.emit)(RadioEvent::SimDrone(world_from_cf));
                }
            }
            RadioCommand::KnockSimStation(bs) => {
                let room = self.link.borrow().as_ref().and_then(|l| l.knock_sim_station(bs));
                if let Some(room) = room {
                    (self.emit)(RadioEvent::SimRoom(room));
                }
            }
            RadioCommand::NotifyUser(success) => {
                // Best effort: a lost link shows itself elsewhere, and a
                // missing flash costs the user nothing.
                if let Some(l) = self.link.borrow().clone() {
                    spawn_local(async move {
                        let _ = l.cf.notify_user(success).await;
                    });
                }
            }
            RadioCommand::Reconnect => {
                let known = self.known.borrow().clone();
                if let Some((choice, d)) = known {
                    self.connect(choice, String::new(), 0, Some(d));
                }
            }
            RadioCommand::Disconnect => {
                if let Some(l) = self.link.borrow_mut().take() {
                    (self.emit)(RadioEvent::Disconnecting);
                    l.close();
                }
            }
            RadioCommand::SetStream(on) => {
                let Some(l) = self.link.borrow().clone() else {
                    return (self.emit)(RadioEvent::Error(RadioError::NotConnected));
                };
                let emit = self.emit.clone();
                spawn_local(async move {
                    let r = if on { l.start_stream(&emit).await } else { l.stop_stream(&emit).await };
                    if let Err(e) = r {
                        emit(RadioEvent::Stream(false));
                        emit(RadioEvent::Error(e));
                    }
                });
            }
            RadioCommand::SetSystemType(t) => {
                let Some(l) = self.link.borrow().clone() else {
                    return (self.emit)(RadioEvent::Error(RadioError::NotConnected));
                };
                let emit = self.emit.clone();
                spawn_local(async move { l.switch_system(t, &emit).await });
            }
            RadioCommand::PlanWrite(w) => {
                let Some(l) = self.link.borrow().clone() else {
                    return (self.emit)(RadioEvent::Error(RadioError::NotConnected));
                };
                let emit = self.emit.clone();
                spawn_local(async move {
                    match l.cf.plan_system_write(&records(&w.geometry), &w.calibrations).await {
                        Ok(plan) => emit(RadioEvent::WritePlan(Some(plan))),
                        Err(e) => emit(RadioEvent::Write(WriteProgress::Failed(e.into()))),
                    }
                });
            }
            RadioCommand::CancelWrite => (self.emit)(RadioEvent::WritePlan(None)),
            RadioCommand::WriteSystem(w) => {
                let Some(l) = self.link.borrow().clone() else {
                    return (self.emit)(RadioEvent::Write(WriteProgress::Failed(RadioError::NotConnected)));
                };
                let emit = self.emit.clone();
                let failed = self.failed_write.clone();
                spawn_local(async move {
                    failed.borrow_mut().take();
                    if let Err((e, plan)) = l.write_system(&w, &emit).await {
                        if matches!(e, RadioError::Client(ClientError::PartialWrite { .. })) {
                            *failed.borrow_mut() = plan;
                        }
                        emit(RadioEvent::Write(WriteProgress::Failed(e)));
                    }
                });
            }
            RadioCommand::WriteToMany { uris, geometry, calibrations, over, system } => {
                self.write_to_many(uris, geometry, calibrations, over, system)
            }
            RadioCommand::CancelWriteToMany => self.swarm_cancel.set(true),
            RadioCommand::RestoreGeometry => {
                let Some(l) = self.link.borrow().clone() else {
                    return (self.emit)(RadioEvent::Write(WriteProgress::Failed(RadioError::NotConnected)));
                };
                let Some(plan) = self.failed_write.borrow().clone() else {
                    return (self.emit)(RadioEvent::Write(WriteProgress::Failed(RadioError::NothingToRestore)));
                };
                let emit = self.emit.clone();
                let failed = self.failed_write.clone();
                spawn_local(async move {
                    emit(RadioEvent::Write(WriteProgress::Restoring));
                    // restore_system re-reads every slot and rewrites only those that differ
                    // from what the plan read before the write, so repeating it is safe.
                    match l.cf.restore_system(&plan).await {
                        Ok(mask) => {
                            failed.borrow_mut().take();
                            emit(RadioEvent::Write(WriteProgress::Restored(u32::from(mask))));
                            if let Err(e) = l.read_records(&emit).await {
                                emit(RadioEvent::Error(e));
                            }
                        }
                        Err(e) => emit(RadioEvent::Write(WriteProgress::Failed(e.into()))),
                    }
                });
            }
        }
    }

    /// For the WebUSB choices, the device chooser is the **first await**
    /// (it needs the click's user activation).
    fn connect(self: &Rc<Self>, choice: LinkChoice, uri_text: String, sim_stations: u8, known: Option<UsbDevice>) {
        (self.emit)(RadioEvent::Connecting(choice));
        let s = self.clone();
        spawn_local(async move {
            if let Err(e) = s.open(choice, uri_text, sim_stations, known).await {
                (s.emit)(RadioEvent::Failed(e));
            }
        });
    }

    async fn open(
        self: &Rc<Self>,
        choice: LinkChoice,
        uri_text: String,
        sim_stations: u8,
        known: Option<UsbDevice>,
    ) -> Result<(), RadioError> {
        let clock = BrowserClock::shared();
        let (transport, usb_dev, sim, uri): (Rc<dyn UsbTransport>, _, _, LinkUri) = match choice {
            LinkChoice::Radio => {
                // A bad URI never opens the chooser (parsing is synchronous,
                // so the chooser is still the first await).
                let uri: LinkUri =
                    if uri_text.trim().is_empty() { super::DEFAULT_URI.parse()? } else { uri_text.trim().parse()? };
                if !matches!(uri, LinkUri::Radio(_)) {
                    return Err(UriError::UnknownScheme(uri_text).into());
                }
                let device = match known {
                    Some(d) => d,
                    None => usb::request_device(DeviceKind::Crazyradio).await?,
                };
                let t = WebUsbTransport::open(device, DeviceKind::Crazyradio).await?;
                (t.clone(), Some(t), None, uri)
            }
            LinkChoice::Usb => {
                let device = match known {
                    Some(d) => d,
                    None => usb::request_device(DeviceKind::CrazyflieUsb).await?,
                };
                let t = WebUsbTransport::open(device, DeviceKind::CrazyflieUsb).await?;
                (t.clone(), Some(t), None, "usb://0".parse()?)
            }
            LinkChoice::Sim => {
                let room = self.classroom(Some(sim_stations));
                // The drone rests at the origin, where the panel's fields
                // start, and the 3D view draws it (it can be dragged) before
                // it is first moved.
                let truth = {
                    let mut cf = room.sim.crazyflie.borrow_mut();
                    cf.set_deck_path(DeckPath::Fixed(Pose::identity()));
                    cf.opts.scene.room.world_from_bs.clone()
                };
                (self.emit)(RadioEvent::SimRoom(truth));
                (self.emit)(RadioEvent::SimDrone(Pose::identity()));
                (room.sim.radio_transport(), None, Some(room), super::DEFAULT_URI.parse()?)
            }
        };
        if let Some(u) = &usb_dev {
            self.set_known(Some((choice, u.device().clone())));
        }
        let device = transport.device_info().product;
        let parts = match connection::open(&uri, transport, clock.clone(), LinkOptions::default()).await {
            Ok(p) => p,
            Err(e) => {
                if let Some(u) = &usb_dev {
                    u.close().await;
                }
                return Err(e.into());
            }
        };
        let (cf, driver) = Crazyflie::new(parts, clock.clone(), ClientOptions::default());
        let link = Rc::new(Link {
            cf: Rc::new(cf),
            clock,
            usb: usb_dev,
            sim,
            stream_gen: Cell::new(0),
            closing: Cell::new(false),
            ended: Cell::new(false),
        });
        {
            let (l, emit) = (link.clone(), self.emit.clone());
            spawn_local(async move {
                let end = driver.await;
                l.stream_gen.set(l.stream_gen.get().wrapping_add(1));
                if let Some(u) = &l.usb {
                    u.close().await;
                }
                l.ended.set(true);
                let user = l.closing.get() || end == LinkError::Closed;
                emit(RadioEvent::Disconnected((!user).then(|| end.into())));
            });
        }
        *self.link.borrow_mut() = Some(link.clone());
        (self.emit)(RadioEvent::Connected { choice, device, uri: uri.to_string() });
        let r = link.load(&self.emit).await;
        if r.is_err() {
            if link.closing.get() {
                // The user pressed Disconnect during the TOC: not an error.
                return Ok(());
            }
            self.link.borrow_mut().take();
            link.close();
        }
        r
    }
}

impl RadioService {
    /// The simulated classroom with `stations` base stations (`None`: the
    /// one there is, whatever its room): the one kept, unless its room has
    /// another number of stations, when a new room replaces it.
    fn classroom(&self, stations: Option<u8>) -> Rc<Classroom> {
        let wanted = stations.map(classroom_stations);
        if let Some(c) = self.classroom.borrow().as_ref().filter(|c| wanted.is_none_or(|n| n == c.stations)) {
            return c.clone();
        }
        let room = Rc::new(Classroom::new(wanted.unwrap_or(classroom_stations(0))));
        *self.classroom.borrow_mut() = Some(room.clone());
        room
    }

    /// [`RadioCommand::WriteToMany`]. The link open now is closed first
    /// (also when it is one of the URIs: every Crazyflie then gets the same
    /// connect–check–write–close), and not reopened afterwards.
    fn write_to_many(
        self: &Rc<Self>,
        uris: Vec<String>,
        geometry: BTreeMap<BsId, Pose>,
        calibrations: BTreeMap<BsId, CalibrationRecord>,
        over: LinkChoice,
        system: Option<SystemType>,
    ) {
        if self.swarm_running.get() {
            return;
        }
        if geometry.is_empty() {
            return (self.emit)(RadioEvent::Error(RadioError::NoGeometry));
        }
        self.swarm_running.set(true);
        self.swarm_cancel.set(false);
        (self.emit)(RadioEvent::SwarmStarted(uris.clone()));
        // The Crazyradio granted earlier; else the chooser, which must be
        // the first await (it needs the click's user activation).
        let known = self.known.borrow().clone().filter(|(c, _)| *c == LinkChoice::Radio).map(|(_, d)| d);
        let s = self.clone();
        spawn_local(async move {
            s.run_swarm(&uris, &geometry, &calibrations, system, over, known).await;
            s.swarm_running.set(false);
            (s.emit)(RadioEvent::SwarmDone);
        });
    }

    async fn run_swarm(
        self: &Rc<Self>,
        uris: &[String],
        geometry: &BTreeMap<BsId, Pose>,
        calibrations: &BTreeMap<BsId, CalibrationRecord>,
        system: Option<SystemType>,
        over: LinkChoice,
        known: Option<UsbDevice>,
    ) {
        let emit = &self.emit;
        let fail_all = |from: usize, e: RadioError| {
            for index in from..uris.len() {
                emit(RadioEvent::Swarm { index, status: SwarmStatus::Failed(e.clone()) });
            }
        };
        // The classroom's Crazyflies need no device; a dongle is asked for
        // (or the one granted earlier taken) before anything else.
        let device = match (over, known) {
            (LinkChoice::Sim, _) => None,
            (_, Some(d)) => Some(d),
            (_, None) => match usb::request_device(DeviceKind::Crazyradio).await {
                Ok(d) => Some(d),
                Err(e) => return fail_all(0, e.into()),
            },
        };
        let clock = BrowserClock::shared();
        let open = self.link.borrow_mut().take();
        if let Some(l) = open {
            emit(RadioEvent::Disconnecting);
            l.close();
            // The dongle is free once the old link's driver has closed it
            // (bounded: opening an open WebUSB device is harmless).
            for _ in 0..500 {
                if l.ended.get() {
                    break;
                }
                clock.sleep(Duration::from_millis(10)).await;
            }
        }
        let (transport, dongle): (Rc<dyn UsbTransport>, _) = match device {
            None => (self.classroom(None).sim.radio_transport(), None),
            Some(device) => match WebUsbTransport::open(device.clone(), DeviceKind::Crazyradio).await {
                Ok(t) => {
                    self.set_known(Some((LinkChoice::Radio, device)));
                    (t.clone(), Some(t))
                }
                Err(e) => return fail_all(0, e.into()),
            },
        };
        let records = records(geometry);
        let cache = LocalStorageTocCache::new();
        for (index, text) in uris.iter().enumerate() {
            if self.swarm_cancel.get() {
                for index in index..uris.len() {
                    emit(RadioEvent::Swarm { index, status: SwarmStatus::Cancelled });
                }
                break;
            }
            emit(RadioEvent::Swarm { index, status: SwarmStatus::Connecting });
            let status = match text.parse::<LinkUri>() {
                Err(e) => SwarmStatus::Failed(e.into()),
                Ok(uri @ LinkUri::Radio(_)) => {
                    let r = swarm::write_one(
                        &uri,
                        transport.clone(),
                        clock.clone(),
                        LinkOptions::default(),
                        ClientOptions::default(),
                        &records,
                        calibrations,
                        system.map(|t| (wire_system_type(t) as u8, &cache as &dyn TocCache)),
                    )
                    .await;
                    match r {
                        Ok(SwarmOutcome::AlreadyMatching) => SwarmStatus::Skipped,
                        Ok(SwarmOutcome::Written { written, cleared, geometry_changed, calibration }) => {
                            SwarmStatus::Written {
                                written: u32::from(written),
                                cleared: u32::from(cleared),
                                geometry_changed: geometry_changed != 0,
                                calibration,
                            }
                        }
                        Err(e) => SwarmStatus::Failed(e.into()),
                    }
                }
                // Only a Crazyradio reaches several Crazyflies.
                Ok(_) => SwarmStatus::Failed(UriError::UnknownScheme(text.clone()).into()),
            };
            emit(RadioEvent::Swarm { index, status });
        }
        if let Some(d) = dongle {
            d.close().await;
        }
    }
}

/// The classroom's simulated room: `stations` base stations on a ring
/// (2 when unset), every slot the firmware has for them, and a room as real
/// ones are (`RoomEffects::classroom`: LH2 sweep noise, lost rotations, short
/// occlusions, rare reflections, at most 4 stations received at once; field
/// of view and range from the scene).
fn classroom(stations: u8) -> SimOptions {
    let n = classroom_stations(stations);
    let mut opts = SimOptions::default();
    opts.crazyflie.scene = Scene::ring(n);
    opts.crazyflie.room = lhgeo_crazyflie_sim::RoomEffects::classroom();
    opts.crazyflie.slots = opts.crazyflie.slots.max(n);
    opts
}

/// The classroom's station count for `stations` asked for (2 when unset, at most 16).
fn classroom_stations(stations: u8) -> u8 {
    if stations == 0 {
        2
    } else {
        stations.min(16)
    }
}

impl Classroom {
    /// The room of [`classroom`] and a Crazyflie at each of
    /// [`super::CLASSROOM_URIS`]. The first is the one *Simulated
    /// Crazyflie* connects to, calibrated as a Crazyflie in the room is; the
    /// others are as a Crazyflie fresh from the box, resting on the floor:
    /// no geometry and no calibration, and (a simplification of the
    /// simulator: none of them is ever flown) they decode none over the air,
    /// so a write to several Crazyflies is what gives them one.
    fn new(stations: u8) -> Classroom {
        // The simulator's transfer times yield to the event loop without
        // setTimeout's 4 ms clamp (see PacedClock).
        let opts = classroom(stations);
        let sim = Sim::new(Rc::new(PacedClock::new()), opts.clone());
        let mut drones = vec![sim.crazyflie.clone()];
        for (i, uri) in super::CLASSROOM_URIS.iter().enumerate().skip(1) {
            let Ok(LinkUri::Radio(r)) = uri.parse::<LinkUri>() else { continue };
            let rest = nalgebra::Translation3::new(0.3 * i as f64, -0.5, 0.0);
            let mut scene = opts.crazyflie.scene.clone();
            scene.deck = DeckPath::Fixed(Pose::from_parts(rest, nalgebra::UnitQuaternion::identity()));
            drones.push(sim.add_crazyflie(lhgeo_crazyflie_sim::CrazyflieOptions {
                channel: r.channel,
                datarate: r.datarate,
                address: r.address,
                calibrated_at_boot: false,
                ootx_delay: None,
                seed: opts.crazyflie.seed + i as u64,
                scene,
                ..opts.crazyflie.clone()
            }));
        }
        Classroom { stations, sim, drones }
    }
}

impl Link {
    /// Classroom mode: `bs` knocked (RadioCommand::KnockSimStation); the
    /// room's geometry after it, if there is a simulated room with `bs`.
    /// Every Crazyflie of the classroom is in the same room: the station
    /// moves for each of them.
    fn knock_sim_station(&self, bs: BsId) -> Option<BTreeMap<BsId, Pose>> {
        let classroom = self.sim.as_ref()?;
        let mut moved = None;
        for drone in &classroom.drones {
            let mut cf = drone.borrow_mut();
            let room = &mut cf.opts.scene.room.world_from_bs;
            let Some(q) = room.get_mut(&bs) else { continue };
            let shift = q.rotation * nalgebra::Vector3::y() * super::event::KNOCK_M;
            q.translation.vector += shift;
            q.rotation = nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::z_axis(),
                super::event::KNOCK_DEG.to_radians(),
            ) * q.rotation;
            moved.get_or_insert_with(|| room.clone());
        }
        moved
    }

    /// Classroom mode: the simulated drone goes to `to`; a twist flicks it
    /// ±40° about z over 0.2 s first (≈ 400 °/s, the gesture's trigger).
    /// Whether there is a simulated drone to move.
    fn move_sim_drone(&self, to: Pose, twist: bool) -> bool {
        let Some(sim) = self.sim.as_ref().map(|c| &c.sim) else { return false };
        let now = self.clock.now();
        let path = if twist {
            let turn = |deg: f64| {
                to * Pose::from_parts(
                    nalgebra::Translation3::identity(),
                    nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), deg.to_radians()),
                )
            };
            let ms = |m: u64| now + Duration::from_millis(m);
            DeckPath::Keyframes(vec![(now, to), (ms(100), turn(40.0)), (ms(200), to), (ms(300), to)])
        } else {
            DeckPath::Fixed(to)
        };
        sim.crazyflie.borrow_mut().set_deck_path(path);
        true
    }

    fn close(&self) {
        self.closing.set(true);
        self.stream_gen.set(self.stream_gen.get().wrapping_add(1));
        self.cf.connection().close();
    }

    async fn load(&self, emit: &Emit) -> Result<(), RadioError> {
        let cf = &self.cf;
        emit(RadioEvent::Protocol(cf.init().await?.get()));
        // Log blocks survive link loss: start clean.
        cf.log_reset().await?;
        let cache = LocalStorageTocCache::new();
        for (which, log) in [("param", false), ("log", true)] {
            let e = emit.clone();
            let mut progress = move |p: Progress| {
                e(RadioEvent::Toc(TocProgress { which, done: p.done, total: p.total, cached: p.cached }))
            };
            let c: &dyn TocCache = &cache;
            if log {
                cf.log_toc(c, &mut progress).await?;
            } else {
                cf.param_toc(c, &mut progress).await?;
            }
        }
        emit(RadioEvent::Ready);
        match cf.system_type().await {
            Ok(t) => emit(RadioEvent::SystemType(t)),
            Err(e) => emit(RadioEvent::Error(e.into())),
        }
        self.read_records(emit).await
    }

    /// Switch `lighthouse.systemType` to `t` (the user was told what it
    /// erases) and report the outcome; after a change, the slots (which the
    /// firmware has wiped) are re-read before the switch is reported done.
    async fn switch_system(&self, t: lhgeo_geometry::SystemType, emit: &Emit) {
        emit(RadioEvent::SystemSwitch(SystemSwitch::Switching(t)));
        let ack = WipeAcknowledged::erases_geometry_and_calibration();
        match self.cf.set_system_type(wire_system_type(t), ack).await {
            Ok(change) => {
                let changed = change != SystemTypeChange::Unchanged;
                emit(RadioEvent::SystemType(wire_system_type(t) as u8));
                // the slots as the wipe left them, before "done" is said
                if changed {
                    if let Err(e) = self.read_records(emit).await {
                        emit(RadioEvent::Error(e));
                    }
                }
                emit(RadioEvent::SystemSwitch(SystemSwitch::Done { to: t, changed }));
            }
            Err(ClientError::SystemTypePending { .. }) => {
                emit(RadioEvent::SystemType(wire_system_type(t) as u8));
                emit(RadioEvent::SystemSwitch(SystemSwitch::Pending(t)));
            }
            Err(e) => emit(RadioEvent::SystemSwitch(SystemSwitch::Failed(e.into()))),
        }
    }

    /// Read geometry and calibration of every slot.
    async fn read_records(&self, emit: &Emit) -> Result<(), RadioError> {
        let geo = self.cf.read_geometries().await?;
        let cal = self.cf.read_calibrations().await?;
        let records = (0..geo.len().max(cal.len()))
            .map(|i| SlotRecord {
                geometry: geo.get(i).filter(|g| g.valid).map(pose_from_geometry),
                calibration: cal.get(i).filter(|c| c.valid).copied(),
            })
            .collect();
        emit(RadioEvent::Records(records));
        self.emit_stats(emit);
        Ok(())
    }

    fn emit_stats(&self, emit: &Emit) {
        let st = self.cf.link_stats();
        emit(RadioEvent::Stats { transactions: st.transactions, acked: st.acked });
    }

    /// Switch the angle stream on; hand the packets on in batches with
    /// per-station rates, plus the Lighthouse status log block.
    async fn start_stream(self: &Rc<Self>, emit: &Emit) -> Result<(), RadioError> {
        emit(RadioEvent::StreamSwitching);
        let generation = self.stream_gen.get().wrapping_add(1);
        self.stream_gen.set(generation);
        let plain = self.cf.angle_stream().map(|a| {
            let (bs, sensors) = (a.packet.base_station, a.packet.sensor_angles());
            (AnglePacket::from_sensor_angles(a.time.as_secs_f64(), bs, sensors, None), true)
        });
        // The firmware's own groups of the stations it received within a few
        // ms (the matched stream, 2025.09 on; 255: until switched off): space
        // samples take them over the page's grouping of the plain stream
        // (lhgeo_capture::space), which the firmware's timing makes more complete.
        let matched = self.cf.matched_stream().map(|m| {
            let (bs, sensors) = (m.packet.angles.base_station, m.packet.angles.sensor_angles());
            let group = MatchedGroup { id: m.packet.group_id, count: m.packet.bs_count };
            (AnglePacket::from_sensor_angles(m.time.as_secs_f64(), bs, sensors, Some(group)), false)
        });
        let mut angles = futures::stream::select(plain, matched);
        self.cf.set_angle_stream(true).await?;
        match self.cf.set_matched_stream(MATCHED_UNTIL_OFF).await {
            Ok(()) | Err(ClientError::Unsupported { .. }) => {}
            // the plain stream still gives space samples
            Err(e) => emit(RadioEvent::Error(e.into())),
        }
        let status = self.cf.bs_status_stream(Duration::from_millis(500)).await;
        emit(RadioEvent::Stream(true));
        match status {
            Ok(mut status) => {
                let (l, e) = (self.clone(), emit.clone());
                spawn_local(async move {
                    while let Some(st) = status.next().await {
                        if l.stream_gen.get() != generation {
                            break;
                        }
                        e(RadioEvent::Status(st.values));
                    }
                });
            }
            // The angles still flow; the page says what is missing.
            Err(e) => emit(RadioEvent::Error(e.into())),
        }
        // The twist gesture reads gyro.z every 25 ms (as cflib's detector);
        // without it the buttons and continuous mode still work.
        let gyro: Rc<RefCell<Vec<(f64, f64)>>> = Rc::default();
        match self.cf.log_stream(&["gyro.z"], Duration::from_millis(25)).await {
            Ok(mut readings) => {
                let (l, g) = (self.clone(), gyro.clone());
                spawn_local(async move {
                    while let Some(r) = readings.next().await {
                        if l.stream_gen.get() != generation {
                            break;
                        }
                        if let Some(z) = r.values.first() {
                            g.borrow_mut().push((r.time.as_secs_f64(), *z));
                        }
                    }
                });
            }
            Err(e) => emit(RadioEvent::Error(e.into())),
        }
        let (l, e) = (self.clone(), emit.clone());
        spawn_local(async move {
            let mut batch: Vec<AnglePacket> = Vec::new();
            let mut counts: BTreeMap<BsId, u32> = BTreeMap::new();
            let mut batches = 0;
            let mut start = l.clock.now();
            let mut tick = l.clock.sleep(ANGLE_BATCH);
            loop {
                match select(angles.next(), &mut tick).await {
                    Either::Left((Some((packet, plain)), _)) => {
                        // the rates are the plain stream's: one packet per rotation
                        if plain {
                            *counts.entry(packet.bs).or_default() += 1;
                        }
                        batch.push(packet);
                    }
                    Either::Left((None, _)) => break,
                    Either::Right(((), _)) => {
                        if l.stream_gen.get() != generation {
                            break;
                        }
                        if !batch.is_empty() {
                            e(RadioEvent::Angles(std::mem::take(&mut batch)));
                        }
                        let readings = std::mem::take(&mut *gyro.borrow_mut());
                        if !readings.is_empty() {
                            e(RadioEvent::Gyro(readings));
                        }
                        batches += 1;
                        if batches == RATE_BATCHES {
                            batches = 0;
                            let now = l.clock.now();
                            let dt = (now - start).as_secs_f64().max(1e-3);
                            let rates =
                                std::mem::take(&mut counts).into_iter().map(|(k, n)| (k, n as f64 / dt)).collect();
                            e(RadioEvent::Rates(rates));
                            l.emit_stats(&e);
                            start = now;
                        }
                        tick = l.clock.sleep(ANGLE_BATCH);
                    }
                }
            }
        });
        Ok(())
    }

    /// Switch the angle stream and the status block off.
    async fn stop_stream(&self, emit: &Emit) -> Result<(), RadioError> {
        emit(RadioEvent::StreamSwitching);
        self.stream_gen.set(self.stream_gen.get().wrapping_add(1));
        self.cf.set_angle_stream(false).await?;
        match self.cf.set_matched_stream(0).await {
            Ok(()) | Err(ClientError::Unsupported { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        self.cf.log_reset().await?;
        emit(RadioEvent::Stream(false));
        Ok(())
    }

    /// Write `w.geometry` as the whole system — every slot, the ones it
    /// lacks as invalid, as cflib's lighthouse_config_manager does, so a
    /// station of an earlier set-up cannot stay valid — and `w.calibrations`
    /// when given (the same rule), verify by read-back, persist; finally
    /// re-read the slots. The plan validates every slot before the first
    /// byte is written.
    /// A failure comes with the plan when one was made (it knows what every
    /// slot held before).
    async fn write_system(&self, w: &SystemWrite, emit: &Emit) -> Result<(), (RadioError, Option<GeometryWritePlan>)> {
        let geometry = &w.geometry;
        if geometry.is_empty() {
            return Err((RadioError::NoGeometry, None));
        }
        emit(RadioEvent::WritePlan(None));
        let plan =
            self.cf.plan_system_write(&records(geometry), &w.calibrations).await.map_err(|e| (e.into(), None))?;
        let (written, cleared) = (u32::from(plan.geometry_held()), u32::from(plan.geometry_cleared()));
        let calibrations = u32::from(plan.calibration_changes());
        emit(RadioEvent::Write(WriteProgress::Writing(geometry.len())));
        // write_system_geometry reads every record back and fails on a mismatch.
        let persisted = match self.cf.write_system_geometry(&plan).await {
            Ok(mask) => mask,
            Err(e) => return Err((e.into(), Some(plan))),
        };
        emit(RadioEvent::Write(WriteProgress::Verified(u32::from(persisted))));
        emit(RadioEvent::Write(WriteProgress::Persisted { written, cleared, calibrations }));
        self.read_records(emit).await.map_err(|e| (e, None))
    }
}
