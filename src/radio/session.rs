//! Connection glue: open a link (WebUSB Crazyradio, WebUSB Crazyflie cable or
//! the in-page simulator), run the link driver with `spawn_local`, and the
//! panel's operations (TOC, records, angle stream, write + verify + persist).
//! Every step reports to the panel as a [`PanelAction`].

use std::cell::Cell;
use std::collections::BTreeMap;
use std::rc::Rc;
use std::time::Duration;

use futures::future::{select, Either};
use futures::StreamExt;
use lhgeo_crazyflie_link::client::{Progress, TocCache};
use lhgeo_crazyflie_link::connection::{self, LinkOptions};
use lhgeo_crazyflie_link::proto::geometry_from_pose;
use lhgeo_crazyflie_link::sim::{Sim, SimOptions};
use lhgeo_crazyflie_link::transport::{TransportError, UsbTransport};
use lhgeo_crazyflie_link::uri::{LinkUri, UriError};
use lhgeo_crazyflie_link::{ClientError, ClientOptions, Crazyflie, LinkError, SharedClock};
use lhgeo_geometry::Pose;
use wasm_bindgen_futures::spawn_local;
use web_sys::UsbDevice;

use super::clock::{BrowserClock, PacedClock};
use super::panel::{LinkChoice, PanelAction, TocProgress};
use super::toc_cache::LocalStorageTocCache;
use crate::usb::{self, DeviceKind, UsbError, WebUsbTransport};

/// Typed errors shown by the panel.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PanelError {
    /// WebUSB (chooser, permissions, open/claim).
    #[error("{0}")]
    Usb(#[from] UsbError),
    /// The link.
    #[error("link: {0}")]
    Link(#[from] LinkError),
    /// The Crazyflie client.
    #[error("{0}")]
    Client(#[from] ClientError),
    /// The URI field.
    #[error("invalid URI: {0}")]
    Uri(#[from] UriError),
    /// Write pressed without a solved geometry.
    #[error("no solved geometry to write yet: solve a session first")]
    NoGeometry,
}

impl PanelError {
    /// Advice for the user, when there is a known fix.
    pub fn advice(&self) -> Option<&'static str> {
        let transport = |t: &TransportError| match t {
            TransportError::PermissionDenied => UsbError::AccessDenied.advice(),
            TransportError::Busy => UsbError::Busy.advice(),
            TransportError::Disconnected => Some("The device went away: check the cable, replug and connect again."),
            _ => None,
        };
        match self {
            PanelError::Usb(u) => u.advice(),
            PanelError::Link(LinkError::Transport(t))
            | PanelError::Client(ClientError::Link(LinkError::Transport(t))) => transport(t),
            PanelError::Link(LinkError::NoCrazyflie(_)) => Some("Is the Crazyflie switched on? Check channel, data rate and address in the URI (cfclient shows them under Connect → Configure 2.x)."),
            PanelError::Link(LinkError::DongleTooOld(_)) => Some("Update the Crazyradio firmware (≥ 0.5) with cfclient's bootloader."),
            PanelError::Link(LinkError::LinkLost(_)) | PanelError::Client(ClientError::Link(LinkError::LinkLost(_))) => {
                Some("The Crazyflie stopped answering: out of range, battery, or rebooted. Connect again.")
            }
            PanelError::Client(ClientError::NoLighthouseDeck) => Some("No Lighthouse deck detected: check the deck is seated and restart the Crazyflie."),
            PanelError::Client(ClientError::ProtocolVersionNotSupported { .. }) => Some("Update the Crazyflie firmware."),
            _ => None,
        }
    }
}

/// Where panel actions go.
pub type Report = Rc<dyn Fn(PanelAction)>;

/// An open connection.
pub struct Session {
    /// The client.
    pub cf: Rc<Crazyflie>,
    clock: SharedClock,
    usb: Option<Rc<WebUsbTransport>>,
    _sim: Option<Sim>,
    stream_gen: Cell<u32>,
    closing: Cell<bool>,
}

fn valid_records(
    geo: &[lhgeo_crazyflie_link::proto::GeometryRecord],
    cal: &[lhgeo_crazyflie_link::proto::CalibrationRecord],
) -> Vec<(Option<[f32; 3]>, Option<u32>)> {
    (0..geo.len().max(cal.len()))
        .map(|i| (geo.get(i).filter(|g| g.valid).map(|g| g.origin), cal.get(i).filter(|c| c.valid).map(|c| c.uid)))
        .collect()
}

/// Connect as `choice` and load everything the panel shows. `store` receives
/// the session as soon as the link is up (so Disconnect works during the TOC).
///
/// For the WebUSB choices, the device chooser is the **first await**.
///
/// `known`: a device granted earlier (from `getDevices()` or the last
/// connection): then no chooser is shown.
pub async fn connect(
    choice: LinkChoice,
    uri_text: String,
    known: Option<UsbDevice>,
    report: Report,
    store: impl FnOnce(Rc<Session>),
) -> Result<(), PanelError> {
    let clock = BrowserClock::shared();
    let (transport, usb_dev, sim, uri): (Rc<dyn UsbTransport>, _, _, LinkUri) = match choice {
        LinkChoice::Radio => {
            let uri: LinkUri = uri_text.trim().parse()?;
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
            let uri = "usb://0".parse()?;
            (t.clone(), Some(t), None, uri)
        }
        LinkChoice::Sim => {
            // The simulator's transfer times yield to the event loop without
            // setTimeout's 4 ms clamp (see PacedClock).
            let sim = Sim::new(Rc::new(PacedClock::new()), SimOptions::default());
            let uri = "radio://0/80/2M/E7E7E7E7E7".parse()?;
            (sim.radio_transport(), None, Some(sim), uri)
        }
    };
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
    let session = Rc::new(Session {
        cf: Rc::new(cf),
        clock,
        usb: usb_dev,
        _sim: sim,
        stream_gen: Cell::new(0),
        closing: Cell::new(false),
    });
    {
        let s = session.clone();
        let report = report.clone();
        spawn_local(async move {
            let end = driver.await;
            s.stream_gen.set(s.stream_gen.get().wrapping_add(1));
            if let Some(u) = &s.usb {
                u.close().await;
            }
            let user = s.closing.get() || end == LinkError::Closed;
            report(PanelAction::Ended((!user).then(|| end.into())));
        });
    }
    store(session.clone());
    report(PanelAction::Connected { choice, device, uri: uri.to_string() });
    let r = load(&session, &report).await;
    if r.is_err() {
        if session.closing.get() {
            // The user pressed Disconnect during the TOC: not an error.
            return Ok(());
        }
        session.close();
    }
    r
}

async fn load(s: &Session, report: &Report) -> Result<(), PanelError> {
    let cf = &s.cf;
    report(PanelAction::Protocol(cf.init().await?));
    // Log blocks survive link loss: start clean.
    cf.log_reset().await?;
    let cache = LocalStorageTocCache::new();
    for (which, log) in [("param", false), ("log", true)] {
        let r = report.clone();
        let mut progress = move |p: Progress| {
            r(PanelAction::Toc(TocProgress { which, done: p.done, total: p.total, cached: p.cached }))
        };
        let c: &dyn TocCache = &cache;
        if log {
            cf.log_toc(c, &mut progress).await?;
        } else {
            cf.param_toc(c, &mut progress).await?;
        }
    }
    report(PanelAction::TocReady);
    read_records(s, report).await
}

/// Read geometry and calibration of every slot.
pub async fn read_records(s: &Session, report: &Report) -> Result<(), PanelError> {
    let geo = s.cf.read_geometries().await?;
    let cal = s.cf.read_calibrations().await?;
    report(PanelAction::Records(valid_records(&geo, &cal)));
    let st = s.cf.link_stats();
    report(PanelAction::Stats(st.transactions, st.acked));
    Ok(())
}

impl Session {
    /// The WebUSB device of this session (none for the simulator).
    pub fn usb_device(&self) -> Option<UsbDevice> {
        self.usb.as_ref().map(|u| u.device().clone())
    }

    /// Stop the link (the driver task then reports [`PanelAction::Ended`]).
    pub fn close(&self) {
        self.closing.set(true);
        self.stream_gen.set(self.stream_gen.get().wrapping_add(1));
        self.cf.connection().close();
    }

    /// Switch the angle stream on and count packets per base station, plus
    /// the Lighthouse status log block.
    pub async fn start_stream(self: &Rc<Self>, report: &Report) -> Result<(), PanelError> {
        report(PanelAction::StreamSwitching);
        let generation = self.stream_gen.get().wrapping_add(1);
        self.stream_gen.set(generation);
        let mut angles = self.cf.angle_stream();
        self.cf.set_angle_stream(true).await?;
        let status = self.cf.bs_status_stream(Duration::from_millis(500)).await;
        report(PanelAction::Stream(true));
        if let Ok(mut status) = status {
            let (s, r) = (self.clone(), report.clone());
            spawn_local(async move {
                while let Some(st) = status.next().await {
                    if s.stream_gen.get() != generation {
                        break;
                    }
                    r(PanelAction::Status(st));
                }
            });
        }
        let (s, r) = (self.clone(), report.clone());
        spawn_local(async move {
            const WINDOW: Duration = Duration::from_millis(500);
            let mut counts: BTreeMap<u8, u32> = BTreeMap::new();
            let mut start = s.clock.now();
            let mut tick = s.clock.sleep(WINDOW);
            loop {
                match select(angles.next(), &mut tick).await {
                    Either::Left((Some(a), _)) => *counts.entry(a.packet.bs).or_default() += 1,
                    Either::Left((None, _)) => break,
                    Either::Right(((), _)) => {
                        if s.stream_gen.get() != generation {
                            break;
                        }
                        let now = s.clock.now();
                        let dt = (now - start).as_secs_f64().max(1e-3);
                        let rates = std::mem::take(&mut counts).into_iter().map(|(k, n)| (k, n as f64 / dt)).collect();
                        r(PanelAction::Rates(rates));
                        let st = s.cf.link_stats();
                        r(PanelAction::Stats(st.transactions, st.acked));
                        start = now;
                        tick = s.clock.sleep(WINDOW);
                    }
                }
            }
        });
        Ok(())
    }

    /// Switch the angle stream and the status block off.
    pub async fn stop_stream(&self, report: &Report) -> Result<(), PanelError> {
        report(PanelAction::StreamSwitching);
        self.stream_gen.set(self.stream_gen.get().wrapping_add(1));
        self.cf.set_angle_stream(false).await?;
        self.cf.log_reset().await?;
        report(PanelAction::Stream(false));
        Ok(())
    }

    /// Write `world_from_bs` of each slot, verify by read-back, then persist;
    /// finally re-read the table.
    pub async fn write_geometry(&self, geometry: &BTreeMap<u8, Pose>, report: &Report) -> Result<(), PanelError> {
        if geometry.is_empty() {
            return Err(PanelError::NoGeometry);
        }
        let records = geometry.iter().map(|(&k, p)| (k, geometry_from_pose(p))).collect();
        report(PanelAction::WriteStarted(geometry.len()));
        // write_geometries reads every record back and fails on a mismatch.
        let mask = self.cf.write_geometries(&records).await?;
        report(PanelAction::WriteVerified(mask));
        self.cf.persist(mask, 0).await?;
        report(PanelAction::WritePersisted(mask));
        read_records(self, report).await
    }
}
