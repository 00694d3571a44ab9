//! WebUSB access from the page. For now a probe that opens a Crazyradio and
//! sends one null CRTP packet; the full transport (issue 5) implements the
//! link crate's transport trait here. This module is the one place where
//! JavaScript errors become typed errors ([`UsbError`]).

use js_sys::{Reflect, Uint8Array};
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_futures::JsFuture;
use web_sys::{
    UsbControlTransferParameters, UsbDevice, UsbDeviceFilter, UsbDeviceRequestOptions,
    UsbInTransferResult, UsbRecipient, UsbRequestType, UsbTransferStatus,
};

/// Crazyradio PA and Crazyradio 2.0 (legacy USB protocol) share this id.
pub const CRAZYRADIO_VID: u16 = 0x1915;
pub const CRAZYRADIO_PID: u16 = 0x7777;
/// `SET_RADIO_CHANNEL` vendor request (wValue = channel).
const SET_RADIO_CHANNEL: u8 = 0x01;
/// The CRTP null packet: header 0xFF, no payload.
const CRTP_NULL: [u8; 1] = [0xFF];

/// What can go wrong talking to a USB device from the browser.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UsbError {
    #[error(
        "this browser has no WebUSB: use Chrome or Edge on a secure (https or localhost) page"
    )]
    Unavailable,
    #[error("no device chosen (the chooser was closed or no matching device is plugged in)")]
    NoDeviceChosen,
    #[error("access to the device was denied: on Linux install the udev rule from README.md; on Windows the device needs the WinUSB driver")]
    AccessDenied,
    #[error("the device was unplugged or the link was lost")]
    Disconnected,
    #[error("the device refused the request (USB stall)")]
    Stall,
    #[error("USB error {name}: {message}")]
    Other { name: String, message: String },
}

/// Maps a rejected WebUSB promise (a `DOMException`) to a [`UsbError`].
pub fn map_js_error(err: &JsValue) -> UsbError {
    let get = |k: &str| {
        Reflect::get(err, &JsValue::from_str(k))
            .ok()
            .and_then(|v| v.as_string())
            .unwrap_or_default()
    };
    let (name, message) = (get("name"), get("message"));
    match name.as_str() {
        "NotFoundError" if message.contains("disconnected") => UsbError::Disconnected,
        "NotFoundError" => UsbError::NoDeviceChosen,
        "SecurityError" | "NotAllowedError" => UsbError::AccessDenied,
        "NetworkError" => UsbError::Disconnected,
        _ => UsbError::Other { name, message },
    }
}

async fn wait(p: js_sys::Promise) -> Result<JsValue, UsbError> {
    JsFuture::from(p).await.map_err(|e| map_js_error(&e))
}

fn usb() -> Result<web_sys::Usb, UsbError> {
    let nav = web_sys::window().ok_or(UsbError::Unavailable)?.navigator();
    let has = Reflect::has(&nav, &JsValue::from_str("usb")).unwrap_or(false);
    if !has {
        return Err(UsbError::Unavailable);
    }
    Ok(nav.usb())
}

/// Asks the user for a Crazyradio, opens it, tunes channel 80 and sends one
/// null packet. Returns a human-readable line with the ack status.
pub async fn probe_crazyradio() -> Result<String, UsbError> {
    let usb = usb()?;
    let filter = UsbDeviceFilter::new();
    filter.set_vendor_id(CRAZYRADIO_VID);
    filter.set_product_id(CRAZYRADIO_PID);
    let opts = UsbDeviceRequestOptions::new(&[filter]);
    // A test double need not be `instanceof USBDevice`: every call below is structural.
    let device: UsbDevice = wait(usb.request_device(&opts).unchecked_into())
        .await?
        .unchecked_into();
    wait(device.open().unchecked_into()).await?;
    wait(device.select_configuration(1).unchecked_into()).await?;
    wait(device.claim_interface(0).unchecked_into()).await?;
    let setup = UsbControlTransferParameters::new(
        0,
        UsbRecipient::Device,
        SET_RADIO_CHANNEL,
        UsbRequestType::Vendor,
        80,
    );
    wait(device.control_transfer_out(&setup).unchecked_into()).await?;
    wait(
        device
            .transfer_out_with_u8_slice(1, &CRTP_NULL)
            .map_err(|e| map_js_error(&e))?
            .unchecked_into(),
    )
    .await?;
    let res: UsbInTransferResult = wait(device.transfer_in(1, 64).unchecked_into())
        .await?
        .unchecked_into();
    if res.status() == UsbTransferStatus::Stall {
        return Err(UsbError::Stall);
    }
    let bytes = res
        .data()
        .map(|dv| {
            Uint8Array::new_with_byte_offset_and_length(
                &dv.buffer(),
                dv.byte_offset() as u32,
                dv.byte_length() as u32,
            )
            .to_vec()
        })
        .unwrap_or_default();
    let status = bytes.first().copied().unwrap_or(0);
    let acked = status & 1 == 1;
    let retries = status >> 4;
    let _ = wait(device.close().unchecked_into()).await;
    let product = Reflect::get(&device, &JsValue::from_str("productName"))
        .ok()
        .and_then(|v| v.as_string())
        .unwrap_or_else(|| "Crazyradio".to_owned());
    Ok(format!(
        "{product} {CRAZYRADIO_VID:04x}:{CRAZYRADIO_PID:04x}: null packet {} (retries {retries}, ack payload {} bytes)",
        if acked { "acked" } else { "not acked" },
        bytes.len().saturating_sub(1)
    ))
}
