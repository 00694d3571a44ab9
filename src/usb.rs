//! WebUSB access from the page: the link crate's [`UsbTransport`] over a
//! `web_sys::UsbDevice` (Crazyradio PA, Crazyradio 2.0, Crazyflie USB port).
//!
//! This module is the one place where JavaScript errors become typed errors:
//! every rejected WebUSB promise goes through [`map_js_error`] into the link
//! crate's [`TransportError`].
//!
//! WebUSB transfers have no timeout; the link races them with its
//! [`lhgeo_crazyflie_link::Clock`] and aborts with
//! [`UsbTransport::abort_pending`], which here is `close()` (pending transfers
//! reject with `AbortError`) followed by `open()`, `selectConfiguration(1)` if
//! needed and `claimInterface(0)`.
//!
//! Aborting does not take back the OUT: the Crazyradio still sends the IN answer
//! for it later, and it waits in the device for the next `transferIn` after the
//! reopen. The link therefore waits 1 s (as cflib) before aborting — the
//! Crazyradio 2.0 can take 200 ms for one packet — and after an abort reads and
//! drops that late answer before the next transaction, so no transaction reads
//! its predecessor's ack (crazyflie-link `radio.rs`, `drop_late_answer`).

use std::cell::Cell;
use std::rc::Rc;

use futures::future::LocalBoxFuture;
use futures::FutureExt;
use js_sys::{Reflect, Uint8Array};
use lhgeo_crazyflie_link::transport::{
    DeviceInfo, TransportError, UsbTransport, CRAZYFLIE_USB_VID_PID, CRAZYRADIO_VID_PID,
};
use lhgeo_crazyflie_link::LinkError;
use wasm_bindgen::closure::Closure;
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_futures::JsFuture;
use web_sys::{
    UsbControlTransferParameters, UsbDevice, UsbDeviceFilter, UsbDeviceRequestOptions, UsbInTransferResult,
    UsbOutTransferResult, UsbRecipient, UsbRequestType, UsbTransferStatus,
};

/// Crazyradio PA and Crazyradio 2.0 (legacy USB protocol) share this id.
pub const CRAZYRADIO_VID: u16 = CRAZYRADIO_VID_PID.0;
/// Product id of the Crazyradio PA / 2.0.
pub const CRAZYRADIO_PID: u16 = CRAZYRADIO_VID_PID.1;

/// Maps a rejected WebUSB promise (a `DOMException`) to a [`TransportError`].
pub fn map_js_error(err: &JsValue) -> TransportError {
    let get = |k: &str| Reflect::get(err, &JsValue::from_str(k)).ok().and_then(|v| v.as_string()).unwrap_or_default();
    let (name, message) = (get("name"), get("message"));
    match name.as_str() {
        "NotFoundError" if message.contains("disconnected") => TransportError::Disconnected,
        "NotFoundError" => TransportError::NotFound,
        "SecurityError" | "NotAllowedError" => TransportError::PermissionDenied,
        "NetworkError" => TransportError::Disconnected,
        "AbortError" => TransportError::Aborted,
        _ => TransportError::Other { name, message },
    }
}

async fn wait(p: js_sys::Promise) -> Result<JsValue, TransportError> {
    JsFuture::from(p).await.map_err(|e| map_js_error(&e))
}

fn usb() -> Result<web_sys::Usb, TransportError> {
    let nav = web_sys::window().ok_or(TransportError::Unavailable)?.navigator();
    let has = Reflect::has(&nav, &JsValue::from_str("usb")).unwrap_or(false);
    if !has {
        return Err(TransportError::Unavailable);
    }
    Ok(nav.usb())
}

/// Which device to ask the user for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceKind {
    /// Crazyradio PA / 2.0 (`1915:7777`).
    Crazyradio,
    /// The Crazyflie's own USB port (`0483:5740`).
    CrazyflieUsb,
}

impl DeviceKind {
    /// `(vendor id, product id)`.
    pub fn vid_pid(self) -> (u16, u16) {
        match self {
            DeviceKind::Crazyradio => CRAZYRADIO_VID_PID,
            DeviceKind::CrazyflieUsb => CRAZYFLIE_USB_VID_PID,
        }
    }
}

/// Shows the browser's device chooser for `kind`. Must be the **first await**
/// of the future spawned by the click handler (transient user activation).
pub async fn request_device(kind: DeviceKind) -> Result<UsbDevice, TransportError> {
    let usb = usb()?;
    let (vid, pid) = kind.vid_pid();
    let filter = UsbDeviceFilter::new();
    filter.set_vendor_id(vid);
    filter.set_product_id(pid);
    let opts = UsbDeviceRequestOptions::new(&[filter]);
    // A test double need not be `instanceof USBDevice`: every call below is structural.
    Ok(wait(usb.request_device(&opts).unchecked_into()).await?.unchecked_into())
}

/// Devices this origin was granted before and that are plugged in
/// (`navigator.usb.getDevices()`, no user activation needed), with their kind:
/// used to reconnect without the chooser.
pub async fn granted_devices() -> Result<Vec<(DeviceKind, UsbDevice)>, TransportError> {
    let usb = usb()?;
    let list: js_sys::Array = wait(usb.get_devices().unchecked_into()).await?.unchecked_into();
    Ok(list
        .iter()
        .filter_map(|d| {
            let d: UsbDevice = d.unchecked_into();
            kind_of(&d).map(|k| (k, d))
        })
        .collect())
}

/// The kind of a device, from its ids.
pub fn kind_of(d: &UsbDevice) -> Option<DeviceKind> {
    let id = (d.vendor_id(), d.product_id());
    [DeviceKind::Crazyradio, DeviceKind::CrazyflieUsb].into_iter().find(|k| k.vid_pid() == id)
}

/// Listens to `navigator.usb` `connect` / `disconnect` events (granted
/// devices only) until dropped.
pub struct Hotplug {
    usb: web_sys::Usb,
    on_connect: Closure<dyn FnMut(web_sys::UsbConnectionEvent)>,
    on_disconnect: Closure<dyn FnMut(web_sys::UsbConnectionEvent)>,
}

impl Drop for Hotplug {
    fn drop(&mut self) {
        let _ = self.usb.remove_event_listener_with_callback("connect", self.on_connect.as_ref().unchecked_ref());
        let _ = self.usb.remove_event_listener_with_callback("disconnect", self.on_disconnect.as_ref().unchecked_ref());
    }
}

/// Calls `f(plugged, device)` on hot-plug of a Crazyradio / Crazyflie;
/// `None` without WebUSB.
pub fn watch_hotplug(f: Rc<dyn Fn(bool, DeviceKind, UsbDevice)>) -> Option<Hotplug> {
    let usb = usb().ok()?;
    let handler = |plugged: bool| {
        let f = f.clone();
        Closure::<dyn FnMut(web_sys::UsbConnectionEvent)>::new(move |e: web_sys::UsbConnectionEvent| {
            let d = e.device();
            if let Some(k) = kind_of(&d) {
                f(plugged, k, d);
            }
        })
    };
    let (on_connect, on_disconnect) = (handler(true), handler(false));
    usb.add_event_listener_with_callback("connect", on_connect.as_ref().unchecked_ref()).ok()?;
    usb.add_event_listener_with_callback("disconnect", on_disconnect.as_ref().unchecked_ref()).ok()?;
    Some(Hotplug { usb, on_connect, on_disconnect })
}

/// Product string of a device (for "Reconnect …" labels).
pub fn product_name(d: &UsbDevice) -> String {
    d.product_name().unwrap_or_else(|| format!("{:04x}:{:04x}", d.vendor_id(), d.product_id()))
}

fn device_info(d: &UsbDevice) -> DeviceInfo {
    DeviceInfo {
        vendor_id: d.vendor_id(),
        product_id: d.product_id(),
        bcd_device: (u16::from(d.device_version_major()) << 8)
            | (u16::from(d.device_version_minor() & 0x0F) << 4)
            | u16::from(d.device_version_subminor() & 0x0F),
        product: d.product_name().unwrap_or_default(),
        manufacturer: d.manufacturer_name().unwrap_or_default(),
        serial: d.serial_number().unwrap_or_default(),
    }
}

/// `open()`, `selectConfiguration(1)` if none is selected, `claimInterface(0)`.
async fn open_and_claim(device: &UsbDevice) -> Result<(), TransportError> {
    if !device.opened() {
        wait(device.open().unchecked_into()).await?;
    }
    // Structural read that cannot throw (a test double may lack the getter).
    let configured = Reflect::get(device, &JsValue::from_str("configuration"))
        .map(|c| !c.is_null() && !c.is_undefined())
        .unwrap_or(false);
    if !configured {
        wait(device.select_configuration(1).unchecked_into()).await?;
    }
    wait(device.claim_interface(0).unchecked_into())
        .await
        .map_err(|e| match e {
            // On claimInterface a NetworkError means someone else owns it.
            TransportError::Disconnected => TransportError::Busy,
            e => e,
        })
        .map(|_| ())
}

/// A claimed WebUSB device as the link crate's transport.
pub struct WebUsbTransport {
    device: UsbDevice,
    info: DeviceInfo,
    closed: Cell<bool>,
}

impl WebUsbTransport {
    /// Opens and claims `device`, checking it is a `kind`.
    pub async fn open(device: UsbDevice, kind: DeviceKind) -> Result<Rc<Self>, LinkError> {
        let info = device_info(&device);
        if (info.vendor_id, info.product_id) != kind.vid_pid()
            || (kind == DeviceKind::CrazyflieUsb
                && !info.manufacturer.is_empty()
                && !info.manufacturer.starts_with("Bitcraze"))
        {
            return Err(LinkError::WrongDevice {
                vendor_id: info.vendor_id,
                product_id: info.product_id,
                product: info.product,
            });
        }
        open_and_claim(&device).await?;
        Ok(Rc::new(WebUsbTransport { device, info, closed: Cell::new(false) }))
    }

    /// The underlying WebUSB device (to reconnect to it later).
    pub fn device(&self) -> &UsbDevice {
        &self.device
    }

    /// Release the interface and close the device (best effort, idempotent).
    pub async fn close(&self) {
        if self.closed.replace(true) {
            return;
        }
        let _ = wait(self.device.release_interface(0).unchecked_into()).await;
        let _ = wait(self.device.close().unchecked_into()).await;
    }

    fn check_open(&self) -> Result<(), TransportError> {
        if self.closed.get() {
            Err(TransportError::Disconnected)
        } else {
            Ok(())
        }
    }

    fn setup(request: u8, value: u16, index: u16) -> UsbControlTransferParameters {
        UsbControlTransferParameters::new(index, UsbRecipient::Device, request, UsbRequestType::Vendor, value)
    }
}

fn status_error(s: UsbTransferStatus) -> Option<TransportError> {
    match s {
        UsbTransferStatus::Ok => None,
        UsbTransferStatus::Stall => Some(TransportError::Stall),
        UsbTransferStatus::Babble => Some(TransportError::Babble),
        _ => Some(TransportError::Other { name: "status".into(), message: format!("{s:?}") }),
    }
}

fn in_result(v: JsValue) -> Result<Vec<u8>, TransportError> {
    let res: UsbInTransferResult = v.unchecked_into();
    if let Some(e) = status_error(res.status()) {
        return Err(e);
    }
    // Copy out of the DataView now: it may alias memory that changes later.
    Ok(res
        .data()
        .map(|dv| {
            Uint8Array::new_with_byte_offset_and_length(&dv.buffer(), dv.byte_offset() as u32, dv.byte_length() as u32)
                .to_vec()
        })
        .unwrap_or_default())
}

fn out_result(v: JsValue) -> Result<(), TransportError> {
    let res: UsbOutTransferResult = v.unchecked_into();
    status_error(res.status()).map_or(Ok(()), Err)
}

impl UsbTransport for WebUsbTransport {
    fn device_info(&self) -> DeviceInfo {
        self.info.clone()
    }

    fn control_out<'a>(
        &'a self,
        request: u8,
        value: u16,
        index: u16,
        data: &'a [u8],
    ) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        async move {
            self.check_open()?;
            let setup = Self::setup(request, value, index);
            // The buffer is copied at call time, so a view into wasm memory is fine.
            let p = if data.is_empty() {
                self.device.control_transfer_out(&setup).unchecked_into()
            } else {
                self.device
                    .control_transfer_out_with_u8_slice(&setup, data)
                    .map_err(|e| map_js_error(&e))?
                    .unchecked_into()
            };
            out_result(wait(p).await?)
        }
        .boxed_local()
    }

    fn control_in<'a>(
        &'a self,
        request: u8,
        value: u16,
        index: u16,
        length: u16,
    ) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        async move {
            self.check_open()?;
            let setup = Self::setup(request, value, index);
            let p = self.device.control_transfer_in(&setup, length).unchecked_into();
            in_result(wait(p).await?)
        }
        .boxed_local()
    }

    fn bulk_out<'a>(&'a self, endpoint: u8, data: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        async move {
            self.check_open()?;
            let p =
                self.device.transfer_out_with_u8_slice(endpoint, data).map_err(|e| map_js_error(&e))?.unchecked_into();
            out_result(wait(p).await?)
        }
        .boxed_local()
    }

    fn bulk_in<'a>(&'a self, endpoint: u8, length: usize) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        async move {
            self.check_open()?;
            let p = self.device.transfer_in(endpoint, length as u32).unchecked_into();
            in_result(wait(p).await?)
        }
        .boxed_local()
    }

    fn abort_pending(&self) -> LocalBoxFuture<'_, Result<(), TransportError>> {
        async move {
            self.check_open()?;
            // close() makes every pending transfer reject with AbortError.
            wait(self.device.close().unchecked_into()).await?;
            open_and_claim(&self.device).await
        }
        .boxed_local()
    }
}
