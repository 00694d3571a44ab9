//! Browser-only code in real headless Chromium (wasm-bindgen-test, main thread).
#![cfg(target_arch = "wasm32")]

use lhgeo_app::usb::{map_js_error, UsbError};
use wasm_bindgen::JsValue;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

fn dom_exception(message: &str, name: &str) -> JsValue {
    web_sys::DomException::new_with_message_and_name(message, name)
        .expect("DOMException")
        .into()
}

#[wasm_bindgen_test]
fn webusb_is_present_on_a_secure_page() {
    let nav = web_sys::window().expect("window").navigator();
    assert!(js_sys::Reflect::has(&nav, &JsValue::from_str("usb")).expect("reflect"));
}

#[wasm_bindgen_test]
fn dom_exceptions_map_to_typed_usb_errors() {
    assert_eq!(
        map_js_error(&dom_exception("No device selected.", "NotFoundError")),
        UsbError::NoDeviceChosen
    );
    assert_eq!(
        map_js_error(&dom_exception(
            "The device was disconnected.",
            "NotFoundError"
        )),
        UsbError::Disconnected
    );
    assert_eq!(
        map_js_error(&dom_exception("Access denied.", "SecurityError")),
        UsbError::AccessDenied
    );
    assert_eq!(
        map_js_error(&dom_exception(
            "A transfer error has occurred.",
            "NetworkError"
        )),
        UsbError::Disconnected
    );
    assert_eq!(
        map_js_error(&dom_exception("boom", "InvalidStateError")),
        UsbError::Other {
            name: "InvalidStateError".into(),
            message: "boom".into()
        }
    );
    // Not an exception at all: still a typed error, never a panic.
    assert!(matches!(
        map_js_error(&JsValue::from_f64(3.0)),
        UsbError::Other { .. }
    ));
}
