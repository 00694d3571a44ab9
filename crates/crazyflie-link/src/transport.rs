//! Layer 3 seam: the minimal USB verbs the link needs, as an object-safe,
//! single-threaded (`?Send`) async trait.
//!
//! Implemented by the web app's WebUSB transport (wasm), by
//! [`ScriptedTransport`] (tests: exact request order as literals) and by the
//! simulator ([`crate::sim`]). Every request is a **vendor** request with a
//! **device** recipient (`bmRequestType` `0x40` out / `0xC0` in), which is all
//! the Crazyradio and the Crazyflie USB port use (radio spec §1.2, §7).
//!
//! Futures are boxed ([`LocalBoxFuture`]) so the trait stays object-safe and
//! `Rc<dyn UsbTransport>` works; they need not be `Send`.
//!
//! # Implementing it over WebUSB (the app's `WebUsbTransport`)
//! * Before handing the device over: `open()`, `selectConfiguration(1)` if
//!   `configuration` is null, `claimInterface(0)`; fill [`DeviceInfo`] from
//!   `vendorId`, `productId`, `deviceVersionMajor/Minor/Subminor` (bcdDevice =
//!   `major << 8 | minor << 4 | subminor`), `productName`, `manufacturerName`,
//!   `serialNumber`.
//! * `control_out` / `control_in`: `controlTransferOut/In({requestType:
//!   "vendor", recipient: "device", request, value, index}, data / length)`.
//! * `bulk_out(1, d)`: `transferOut(1, d)`; `bulk_in(1, 64)`: `transferIn(1, 64)`
//!   and copy the `DataView` (honour `byteOffset`/`byteLength`).
//! * Map outcomes: `status "stall"` → [`TransportError::Stall`] (and
//!   `clearHalt` for bulk endpoints), `"babble"` → `Babble`, `NotFoundError`
//!   → `Disconnected` (also on the `navigator.usb` `disconnect` event),
//!   `AbortError` → `Aborted`, `SecurityError` → `PermissionDenied`,
//!   `NetworkError` on claim → `Busy`, user cancelled `requestDevice` → `NotFound`.
//! * WebUSB transfers have no timeout: never time out inside the transport —
//!   the link races `bulk_in` against [`crate::Clock::sleep`] and then calls
//!   [`UsbTransport::abort_pending`], which must `close()` (rejecting the
//!   pending transfer), `open()` and `claimInterface(0)` again.
//! * Keep `JsValue` inside the transport (STYLE §5.3); the futures are `!Send`
//!   (`wasm_bindgen_futures::JsFuture`), which this trait allows.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use futures::future::LocalBoxFuture;
use futures::FutureExt;
use lhgeo_crazyflie_protocol::usb;

/// Why a USB operation failed: the one USB error of the product, from choosing a device in
/// the browser to a bulk transfer. Maps 1:1 onto WebUSB outcomes (see each variant); the
/// texts are what a user reads.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// No USB access at all (no `navigator.usb`: Firefox, Safari, a page that is not secure).
    #[error("this browser has no WebUSB: use Chrome or Edge on a secure (https or localhost) page")]
    Unavailable,
    /// The device went away (WebUSB `NotFoundError` on a transfer, `disconnect` event, unplug).
    #[error("the device was unplugged or the link was lost")]
    Disconnected,
    /// The device answered STALL (WebUSB `status == "stall"`): request not supported or refused.
    #[error("the device refused the request (USB stall)")]
    Stall,
    /// The transport gave up waiting (only transports with their own timeouts; WebUSB has none).
    #[error("the USB transfer timed out")]
    Timeout,
    /// No device chosen (WebUSB `requestDevice` rejected with `NotFoundError`).
    #[error("no device chosen (the chooser was closed or no matching device is plugged in)")]
    NotFound,
    /// The browser/OS refused access (WebUSB `SecurityError` / `NotAllowedError`: a missing
    /// udev rule or WinUSB driver).
    #[error("access to the device was denied: on Linux install the udev rule, on Windows the device needs the WinUSB driver")]
    PermissionDenied,
    /// The interface is claimed by another program or tab (WebUSB `claimInterface` `NetworkError`).
    #[error("the device is in use by another program or tab (close cfclient or the other lhgeo tab); on Windows check the WinUSB driver")]
    Busy,
    /// The transfer was aborted by [`UsbTransport::abort_pending`] (WebUSB `AbortError`).
    #[error("the USB transfer was aborted")]
    Aborted,
    /// The device sent more data than requested (WebUSB `status == "babble"`).
    #[error("the device sent more data than expected (USB babble)")]
    Babble,
    /// Anything else, with the browser's error class and message.
    #[error("USB error {name}: {message}")]
    Other {
        /// Error class (a `DOMException` name, or a transfer status).
        name: String,
        /// Its message.
        message: String,
    },
}

/// Identification of the opened device (from its descriptors).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct DeviceInfo {
    /// `idVendor`.
    pub vendor_id: u16,
    /// `idProduct`.
    pub product_id: u16,
    /// `bcdDevice` (Crazyradio PA 0.53 → `0x0053`, Crazyradio 2.0 v5.4 → `0x0504`).
    pub bcd_device: u16,
    /// Product string, e.g. "Crazyradio PA USB Dongle", "Crazyradio 2.0", "Crazyflie 2.x".
    pub product: String,
    /// Manufacturer string ("Bitcraze", "Bitcraze AB").
    pub manufacturer: String,
    /// Serial number string.
    pub serial: String,
}

/// Vendor id / product id of the Crazyradio PA and 2.0 (legacy protocol).
pub const CRAZYRADIO_VID_PID: (u16, u16) = (usb::CRAZYRADIO_VID, usb::CRAZYRADIO_PID);
/// Vendor id / product id of the Crazyflie's own USB port (also check manufacturer "Bitcraze AB").
pub const CRAZYFLIE_USB_VID_PID: (u16, u16) = (usb::CRAZYFLIE_VID, usb::CRAZYFLIE_PID);

/// The USB verbs of an opened, configured device whose interface 0 is claimed.
///
/// Contract for implementors:
/// * transfers are executed in call order; the link never has more than one
///   OUT and one IN outstanding;
/// * `bulk_in` completes only when the device sends data (no timeout needed:
///   the link races it against [`crate::Clock::sleep`]); dropping its future
///   must not lose data that has not been returned yet **or** must be followed
///   by [`abort_pending`](UsbTransport::abort_pending) (the link always does so);
/// * `abort_pending` cancels any pending transfer (WebUSB: `close()`, `open()`,
///   `selectConfiguration(1)` if needed, `claimInterface(0)`) and keeps the device usable.
pub trait UsbTransport {
    /// Descriptor data of the device.
    fn device_info(&self) -> DeviceInfo;
    /// Vendor/device control OUT (`bmRequestType 0x40`) with an optional data stage.
    fn control_out<'a>(
        &'a self,
        request: u8,
        value: u16,
        index: u16,
        data: &'a [u8],
    ) -> LocalBoxFuture<'a, Result<(), TransportError>>;
    /// Vendor/device control IN (`bmRequestType 0xC0`), reading up to `length` bytes.
    fn control_in<'a>(
        &'a self,
        request: u8,
        value: u16,
        index: u16,
        length: u16,
    ) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>>;
    /// Bulk OUT on endpoint number `endpoint` (1 for both devices).
    fn bulk_out<'a>(&'a self, endpoint: u8, data: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>>;
    /// Bulk IN on endpoint number `endpoint`, up to `length` bytes (64).
    fn bulk_in<'a>(&'a self, endpoint: u8, length: usize) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>>;
    /// Cancel pending transfers and leave the device open and claimed.
    fn abort_pending(&self) -> LocalBoxFuture<'_, Result<(), TransportError>>;
}

impl<T: UsbTransport + ?Sized> UsbTransport for Rc<T> {
    fn device_info(&self) -> DeviceInfo {
        (**self).device_info()
    }
    fn control_out<'a>(&'a self, r: u8, v: u16, i: u16, d: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        (**self).control_out(r, v, i, d)
    }
    fn control_in<'a>(&'a self, r: u8, v: u16, i: u16, l: u16) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        (**self).control_in(r, v, i, l)
    }
    fn bulk_out<'a>(&'a self, e: u8, d: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        (**self).bulk_out(e, d)
    }
    fn bulk_in<'a>(&'a self, e: u8, l: usize) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        (**self).bulk_in(e, l)
    }
    fn abort_pending(&self) -> LocalBoxFuture<'_, Result<(), TransportError>> {
        (**self).abort_pending()
    }
}

/// One USB operation as seen by [`ScriptedTransport`], comparable with literals.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum UsbOp {
    /// `(request, value, index, data)`.
    ControlOut(u8, u16, u16, Vec<u8>),
    /// `(request, value, index, length)`.
    ControlIn(u8, u16, u16, u16),
    /// `(endpoint, data)`.
    BulkOut(u8, Vec<u8>),
    /// `(endpoint, length)`.
    BulkIn(u8, usize),
    /// [`UsbTransport::abort_pending`].
    Abort,
}

/// What a scripted bulk IN / control IN returns.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ScriptedIn {
    /// Return these bytes.
    Data(Vec<u8>),
    /// Never complete (like an idle WebUSB `transferIn`); the caller must time out.
    Pending,
    /// Fail.
    Err(TransportError),
}

/// A transport that records every operation and answers from scripts.
///
/// * Control OUT: `Ok` unless the request number is in `stall_requests`
///   (optionally only for one `value`).
/// * Bulk OUT: always `Ok`.
/// * Bulk IN / control IN: the next entry of `bulk_in_script` / `control_in_script`;
///   when the script is empty, [`ScriptedIn::Pending`].
#[derive(Default)]
pub struct ScriptedTransport {
    inner: RefCell<ScriptedInner>,
    info: DeviceInfo,
}

#[derive(Default)]
struct ScriptedInner {
    log: Vec<UsbOp>,
    bulk_in: VecDeque<ScriptedIn>,
    control_in: VecDeque<ScriptedIn>,
    stall: Vec<(u8, Option<u16>)>,
}

impl ScriptedTransport {
    /// A scripted device with these descriptors.
    pub fn new(info: DeviceInfo) -> Self {
        ScriptedTransport { inner: RefCell::default(), info }
    }
    /// Queue an answer for the next bulk IN.
    pub fn push_bulk_in(&self, answer: ScriptedIn) {
        self.inner.borrow_mut().bulk_in.push_back(answer);
    }
    /// Queue an answer for the next control IN.
    pub fn push_control_in(&self, answer: ScriptedIn) {
        self.inner.borrow_mut().control_in.push_back(answer);
    }
    /// Make control OUT `request` STALL (for every value, or only for `value`).
    pub fn stall(&self, request: u8, value: Option<u16>) {
        self.inner.borrow_mut().stall.push((request, value));
    }
    /// Every operation so far, in order.
    pub fn log(&self) -> Vec<UsbOp> {
        self.inner.borrow().log.clone()
    }
    /// Forget the log.
    pub fn clear_log(&self) {
        self.inner.borrow_mut().log.clear();
    }

    fn next_in(&self, control: bool) -> LocalBoxFuture<'_, Result<Vec<u8>, TransportError>> {
        let next = {
            let mut inner = self.inner.borrow_mut();
            let q = if control { &mut inner.control_in } else { &mut inner.bulk_in };
            q.pop_front().unwrap_or(ScriptedIn::Pending)
        };
        match next {
            ScriptedIn::Data(d) => futures::future::ready(Ok(d)).boxed_local(),
            ScriptedIn::Err(e) => futures::future::ready(Err(e)).boxed_local(),
            ScriptedIn::Pending => futures::future::pending().boxed_local(),
        }
    }
}

impl UsbTransport for ScriptedTransport {
    fn device_info(&self) -> DeviceInfo {
        self.info.clone()
    }
    fn control_out<'a>(&'a self, r: u8, v: u16, i: u16, d: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        let mut inner = self.inner.borrow_mut();
        inner.log.push(UsbOp::ControlOut(r, v, i, d.to_vec()));
        let stalled = inner.stall.iter().any(|&(sr, sv)| sr == r && sv.is_none_or(|sv| sv == v));
        futures::future::ready(if stalled { Err(TransportError::Stall) } else { Ok(()) }).boxed_local()
    }
    fn control_in<'a>(&'a self, r: u8, v: u16, i: u16, l: u16) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        self.inner.borrow_mut().log.push(UsbOp::ControlIn(r, v, i, l));
        self.next_in(true)
    }
    fn bulk_out<'a>(&'a self, e: u8, d: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        self.inner.borrow_mut().log.push(UsbOp::BulkOut(e, d.to_vec()));
        futures::future::ready(Ok(())).boxed_local()
    }
    fn bulk_in<'a>(&'a self, e: u8, l: usize) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        self.inner.borrow_mut().log.push(UsbOp::BulkIn(e, l));
        self.next_in(false)
    }
    fn abort_pending(&self) -> LocalBoxFuture<'_, Result<(), TransportError>> {
        self.inner.borrow_mut().log.push(UsbOp::Abort);
        futures::future::ready(Ok(())).boxed_local()
    }
}
