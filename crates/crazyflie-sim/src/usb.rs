//! The simulated Crazyflie's own USB port (radio spec §7): `0483:5740`,
//! mode request with wIndex semantics, one CRTP packet per transfer.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use futures::future::LocalBoxFuture;
use futures::FutureExt;

use lhgeo_crazyflie_protocol::usb::{
    ControlOut, CrazyflieUsbRequest, CrazyflieUsbRoute, CRAZYFLIE_MANUFACTURER, CRAZYFLIE_PID, CRAZYFLIE_VID,
};

use super::crazyflie::SimCrazyflie;
use lhgeo_crazyflie_link::clock::SharedClock;
use lhgeo_crazyflie_link::transport::{DeviceInfo, TransportError, UsbTransport};

/// The Crazyflie USB personality over a shared [`SimCrazyflie`].
#[derive(Clone)]
pub struct SimCrazyflieUsb {
    cf: Rc<RefCell<SimCrazyflie>>,
    clock: SharedClock,
    state: Rc<RefCell<UsbState>>,
}

struct UsbState {
    crtp_on_usb: bool,
    abort_gen: u64,
    unplugged: bool,
    transfer: Duration,
    in_poll: Duration,
}

impl Default for UsbState {
    fn default() -> Self {
        UsbState {
            crtp_on_usb: false,
            abort_gen: 0,
            unplugged: false,
            transfer: Duration::from_micros(125),
            in_poll: Duration::from_micros(500),
        }
    }
}

impl SimCrazyflieUsb {
    /// USB port of `cf`.
    pub fn new(clock: SharedClock, cf: Rc<RefCell<SimCrazyflie>>) -> Self {
        SimCrazyflieUsb { cf, clock, state: Rc::default() }
    }
    /// Time one transfer takes (default 125 µs; zero = no sleep at all) and how
    /// often a pending IN looks for new data (default 500 µs). With a browser
    /// clock (`setTimeout` ≥ 4 ms) use a zero transfer time and ≈ 4 ms polling.
    pub fn set_timing(&self, transfer: Duration, in_poll: Duration) {
        let mut s = self.state.borrow_mut();
        s.transfer = transfer;
        s.in_poll = in_poll;
    }
    async fn transfer_delay(&self) {
        let t = self.state.borrow().transfer;
        if !t.is_zero() {
            self.clock.sleep(t).await;
        }
    }
    /// Pull the cable.
    pub fn unplug(&self) {
        self.state.borrow_mut().unplugged = true;
    }
    /// Is CRTP routed to USB?
    pub fn crtp_on_usb(&self) -> bool {
        self.state.borrow().crtp_on_usb
    }
    fn check(&self) -> Result<(), TransportError> {
        if std::mem::take(&mut self.cf.borrow_mut().disconnect_requested) {
            self.state.borrow_mut().unplugged = true;
        }
        if self.state.borrow().unplugged {
            Err(TransportError::Disconnected)
        } else {
            Ok(())
        }
    }
}

impl UsbTransport for SimCrazyflieUsb {
    fn device_info(&self) -> DeviceInfo {
        DeviceInfo {
            vendor_id: CRAZYFLIE_VID,
            product_id: CRAZYFLIE_PID,
            bcd_device: 0x0200,
            product: "Crazyflie 2.x".into(),
            manufacturer: CRAZYFLIE_MANUFACTURER.into(),
            serial: "SIM000000000000000000001".into(),
        }
    }
    fn control_out<'a>(
        &'a self,
        r: u8,
        v: u16,
        index: u16,
        d: &'a [u8],
    ) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        async move {
            self.check()?;
            // hal/src/usb.c: the firmware looks only at wIndex (1 USB, 2 DFU, else radio).
            let ctl = ControlOut { request: r, value: v, index, data: d.to_vec() };
            match CrazyflieUsbRequest::decode(&ctl) {
                Ok(CrazyflieUsbRequest::Route(route)) => {
                    self.state.borrow_mut().crtp_on_usb = route == CrazyflieUsbRoute::Usb;
                    Ok(())
                }
                Ok(CrazyflieUsbRequest::DfuReboot) => panic!("wIndex 2 would reboot the Crazyflie into DFU"),
                Err(_) => Err(TransportError::Stall),
            }
        }
        .boxed_local()
    }
    fn control_in<'a>(
        &'a self,
        _r: u8,
        _v: u16,
        _i: u16,
        _l: u16,
    ) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        futures::future::ready(Err(TransportError::Stall)).boxed_local()
    }
    fn bulk_out<'a>(&'a self, _e: u8, data: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        async move {
            self.transfer_delay().await;
            self.check()?;
            if self.state.borrow().crtp_on_usb {
                self.cf.borrow_mut().usb_packet(self.clock.now(), data);
            }
            self.check()
        }
        .boxed_local()
    }
    fn bulk_in<'a>(&'a self, _e: u8, _l: usize) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        async move {
            let generation = self.state.borrow().abort_gen;
            loop {
                self.check()?;
                if self.state.borrow().abort_gen != generation {
                    return Err(TransportError::Aborted);
                }
                if self.state.borrow().crtp_on_usb {
                    let p = self.cf.borrow_mut().usb_pop(self.clock.now());
                    if let Some(p) = p {
                        self.transfer_delay().await;
                        return Ok(p);
                    }
                }
                let poll = self.state.borrow().in_poll;
                self.clock.sleep(poll).await;
            }
        }
        .boxed_local()
    }
    fn abort_pending(&self) -> LocalBoxFuture<'_, Result<(), TransportError>> {
        self.state.borrow_mut().abort_gen += 1;
        futures::future::ready(Ok(())).boxed_local()
    }
}
