//! A synchronous USB device backed by the link crate's simulated Crazyradio
//! (or the Crazyflie's USB port) — the backend behind the fake
//! `navigator.usb` of the browser tests (`tests/e2e/fake-usb.js`), so the
//! real WebUSB code in [`crate::usb`] runs against the simulator.
//!
//! The simulator runs on its own [`VirtualClock`], moved forward to page time
//! (`performance.now()`) on every call. Async simulator operations are polled
//! with a no-op waker; a bulk IN that has no data yet is kept and polled again
//! on the next call (the fake retries like a NAKing device).

use std::cell::{Cell, RefCell};
use std::future::Future;
use std::rc::Rc;
use std::task::{Context, Poll, Waker};
use std::time::Duration;

use futures::future::LocalBoxFuture;
use lhgeo_crazyflie_link::transport::{DeviceInfo, TransportError, UsbTransport};
use lhgeo_crazyflie_link::LinkUri;
use lhgeo_crazyflie_link::{Clock, VirtualClock};
use lhgeo_crazyflie_sim::{LinkFaults, RadioPersonality, Sim, SimCrazyflie, SimOptions};

/// Which device the backend imitates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimDeviceKind {
    /// Crazyradio PA (firmware 0.53).
    RadioPa,
    /// Crazyradio 2.0.
    Radio2,
    /// The Crazyflie's USB port.
    CrazyflieUsb,
}

impl SimDeviceKind {
    /// `"radio-pa"`, `"radio2"` or `"usb"`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "radio-pa" | "radio" => Some(SimDeviceKind::RadioPa),
            "radio2" => Some(SimDeviceKind::Radio2),
            "usb" => Some(SimDeviceKind::CrazyflieUsb),
            _ => None,
        }
    }
}

/// Result of a synchronous control OUT.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlStatus {
    /// Accepted.
    Ok,
    /// STALL.
    Stall,
}

type InFuture = LocalBoxFuture<'static, Result<Vec<u8>, TransportError>>;

/// The simulated device with synchronous verbs.
pub struct SimUsbDevice {
    clock: VirtualClock,
    sim: Sim,
    kind: SimDeviceKind,
    origin: Duration,
    page_now: Box<dyn Fn() -> Duration>,
    pending_in: RefCell<Option<InFuture>>,
    crtp_on_usb: Cell<bool>,
    /// Crazyflies added with [`SimUsbDevice::add_crazyflie`], by URI.
    others: RefCell<Vec<(String, Rc<RefCell<SimCrazyflie>>)>>,
}

impl SimUsbDevice {
    /// A device of `kind` whose simulated time follows `page_now`.
    pub fn new(kind: SimDeviceKind, page_now: Box<dyn Fn() -> Duration>) -> Self {
        let clock = VirtualClock::new();
        let radio = if kind == SimDeviceKind::Radio2 { RadioPersonality::Radio2 } else { RadioPersonality::Pa };
        let opts = SimOptions {
            radio,
            faults: LinkFaults { transfer_time: Duration::ZERO, ..LinkFaults::default() },
            ..SimOptions::default()
        };
        let sim = Sim::new(clock.shared(), opts);
        let origin = page_now();
        SimUsbDevice {
            clock,
            sim,
            kind,
            origin,
            page_now,
            pending_in: RefCell::new(None),
            crtp_on_usb: Cell::new(false),
            others: RefCell::new(Vec::new()),
        }
    }

    /// One more simulated Crazyflie in the same room, which the simulated
    /// Crazyradio reaches on `uri`'s channel, data rate and address (a
    /// swarm). It is the first one's model otherwise.
    pub fn add_crazyflie(&self, uri: &str) -> Result<(), String> {
        let Ok(LinkUri::Radio(r)) = uri.parse::<LinkUri>() else {
            return Err(format!("not a radio:// URI: {uri:?}"));
        };
        let mut opts = self.sim.crazyflie.borrow().opts.clone();
        let n = self.others.borrow().len() as u64;
        (opts.channel, opts.datarate, opts.address, opts.seed) = (r.channel, r.datarate, r.address, opts.seed + 1 + n);
        let cf = self.sim.add_crazyflie(opts);
        self.others.borrow_mut().push((LinkUri::Radio(r).to_string(), cf));
        Ok(())
    }

    /// Persist commands executed by the Crazyflie on `uri` (the first one or
    /// an added one), `None` when none is there.
    pub fn persists_on(&self, uri: &str) -> Option<u64> {
        let Ok(LinkUri::Radio(r)) = uri.parse::<LinkUri>() else { return None };
        let first = self.sim.crazyflie.borrow().opts.clone();
        if (r.channel, r.datarate, r.address) == (first.channel, first.datarate, first.address) {
            return Some(self.sim.stats().persists);
        }
        let key = LinkUri::Radio(r).to_string();
        self.others.borrow().iter().find(|(k, _)| *k == key).map(|(_, cf)| cf.borrow().stats.persists)
    }

    /// The simulation (true scene, Crazyflie state).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Descriptor data.
    pub fn info(&self) -> DeviceInfo {
        match self.kind {
            SimDeviceKind::CrazyflieUsb => self.sim.usb.device_info(),
            _ => self.sim.radio.device_info(),
        }
    }

    fn sync_time(&self) {
        let target = (self.page_now)().saturating_sub(self.origin);
        let now = self.clock.now();
        if target > now {
            self.clock.advance(target - now);
        }
    }

    /// Poll `fut` a few times (a zero-length simulator sleep yields once).
    /// Virtual time only moves with page time, in `sync_time`.
    fn drive<T>(&self, fut: &mut (impl Future<Output = T> + Unpin)) -> Option<T> {
        let mut cx = Context::from_waker(Waker::noop());
        for _ in 0..8 {
            if let Poll::Ready(v) = std::pin::Pin::new(&mut *fut).poll(&mut cx) {
                return Some(v);
            }
        }
        None
    }

    /// Vendor control OUT.
    pub fn control_out(&self, request: u8, value: u16, index: u16, data: &[u8]) -> ControlStatus {
        self.sync_time();
        if self.kind == SimDeviceKind::CrazyflieUsb {
            // Mode request: wIndex 1 routes CRTP to USB (2 would be DFU: refuse).
            return match (request, index) {
                (0x01, 2) => ControlStatus::Stall,
                (0x01, i) => {
                    self.crtp_on_usb.set(i == 1);
                    ControlStatus::Ok
                }
                _ => ControlStatus::Stall,
            };
        }
        let mut f = self.sim.radio.control_out(request, value, index, data);
        match self.drive(&mut f) {
            Some(Ok(())) => ControlStatus::Ok,
            _ => ControlStatus::Stall,
        }
    }

    /// Vendor control IN: `None` = STALL.
    pub fn control_in(&self, request: u8, value: u16, index: u16, length: u16) -> Option<Vec<u8>> {
        self.sync_time();
        if self.kind == SimDeviceKind::CrazyflieUsb {
            return None;
        }
        let mut f = self.sim.radio.control_in(request, value, index, length);
        self.drive(&mut f).and_then(Result::ok)
    }

    /// Bulk OUT (completes synchronously).
    pub fn bulk_out(&self, endpoint: u8, data: &[u8]) {
        self.sync_time();
        if self.kind == SimDeviceKind::CrazyflieUsb {
            if self.crtp_on_usb.get() {
                let now = self.clock.now();
                self.sim.crazyflie.borrow_mut().usb_packet(now, data);
            }
            return;
        }
        let mut f = self.sim.radio.bulk_out(endpoint, data);
        let _ = self.drive(&mut f);
    }

    /// Bulk IN: `None` while the device has nothing to send.
    pub fn bulk_in(&self, endpoint: u8, length: usize) -> Option<Vec<u8>> {
        self.sync_time();
        if self.kind == SimDeviceKind::CrazyflieUsb {
            if !self.crtp_on_usb.get() {
                return None;
            }
            let now = self.clock.now();
            return self.sim.crazyflie.borrow_mut().usb_pop(now);
        }
        let mut slot = self.pending_in.borrow_mut();
        let radio = self.sim.radio.clone();
        let fut = slot.get_or_insert_with(|| Box::pin(async move { radio.bulk_in(endpoint, length).await }));
        match self.drive(fut) {
            Some(r) => {
                *slot = None;
                r.ok()
            }
            None => None,
        }
    }

    /// The host closed the device: pending transfers are cancelled.
    pub fn abort(&self) {
        self.pending_in.borrow_mut().take();
        if self.kind != SimDeviceKind::CrazyflieUsb {
            let mut f = self.sim.radio.abort_pending();
            let _ = self.drive(&mut f);
        }
    }

    /// The true `world_from_bs` of the simulated room as a cflib
    /// system-config YAML, which a test opens as a file to have a geometry
    /// to write without solving. `extra`: also put the first station's pose
    /// on this id (to try a slot the firmware lacks).
    pub fn true_geometry_yaml(&self, extra: Option<u8>) -> String {
        let cf = self.sim.crazyflie.borrow();
        let mut geometries = cf.opts.scene.room.world_from_bs.clone();
        if let (Some(id), Some(first)) = (extra, geometries.values().next().copied()) {
            geometries.insert(id, first);
        }
        let config = lhgeo_geometry::SystemConfig { geometries, ..Default::default() };
        lhgeo_formats::write_system_config(&config)
    }
}
