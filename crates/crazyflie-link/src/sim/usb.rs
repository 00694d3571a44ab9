//! The simulated Crazyflie's own USB port (radio spec §7): `0483:5740`,
//! mode request with wIndex semantics, one CRTP packet per transfer.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use futures::future::LocalBoxFuture;
use futures::FutureExt;

use super::crazyflie::SimCrazyflie;
use crate::clock::SharedClock;
use crate::transport::{DeviceInfo, TransportError, UsbTransport};

/// The Crazyflie USB personality over a shared [`SimCrazyflie`].
#[derive(Clone)]
pub struct SimCrazyflieUsb {
    cf: Rc<RefCell<SimCrazyflie>>,
    clock: SharedClock,
    state: Rc<RefCell<UsbState>>,
}

#[derive(Default)]
struct UsbState {
    crtp_on_usb: bool,
    abort_gen: u64,
    unplugged: bool,
}

/// How often a pending IN checks for new downlink data (virtual time).
const IN_POLL: Duration = Duration::from_micros(500);
/// Virtual time one USB transfer takes.
const TRANSFER: Duration = Duration::from_micros(125);

impl SimCrazyflieUsb {
    /// USB port of `cf`.
    pub fn new(clock: SharedClock, cf: Rc<RefCell<SimCrazyflie>>) -> Self {
        SimCrazyflieUsb { cf, clock, state: Rc::default() }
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
        if self.state.borrow().unplugged { Err(TransportError::Disconnected) } else { Ok(()) }
    }
}

impl UsbTransport for SimCrazyflieUsb {
    fn device_info(&self) -> DeviceInfo {
        DeviceInfo {
            vendor_id: 0x0483,
            product_id: 0x5740,
            bcd_device: 0x0200,
            product: "Crazyflie 2.x".into(),
            manufacturer: "Bitcraze AB".into(),
            serial: "SIM000000000000000000001".into(),
        }
    }
    fn control_out<'a>(&'a self, r: u8, _v: u16, index: u16, _d: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        async move {
            self.check()?;
            match r {
                0x01 => {
                    assert_ne!(index, 2, "wIndex 2 would reboot the Crazyflie into DFU");
                    self.state.borrow_mut().crtp_on_usb = index == 1;
                    Ok(())
                }
                _ => Err(TransportError::Stall),
            }
        }
        .boxed_local()
    }
    fn control_in<'a>(&'a self, _r: u8, _v: u16, _i: u16, _l: u16) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        futures::future::ready(Err(TransportError::Stall)).boxed_local()
    }
    fn bulk_out<'a>(&'a self, _e: u8, data: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        async move {
            self.clock.sleep(TRANSFER).await;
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
                        self.clock.sleep(TRANSFER).await;
                        return Ok(p);
                    }
                }
                self.clock.sleep(IN_POLL).await;
            }
        }
        .boxed_local()
    }
    fn abort_pending(&self) -> LocalBoxFuture<'_, Result<(), TransportError>> {
        self.state.borrow_mut().abort_gen += 1;
        futures::future::ready(Ok(())).boxed_local()
    }
}
