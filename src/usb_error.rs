//! What the page adds to USB errors. The errors themselves are the link
//! crate's [`TransportError`] (portable, so the page's reducer can hold them
//! and be tested natively); [`crate::usb`] maps every rejected WebUSB promise
//! into one, and this module gives the known fixes.

use lhgeo_crazyflie_link::TransportError;

/// Extra advice for the user, if this error usually has a known fix.
pub fn advice(e: &TransportError) -> Option<&'static str> {
    match e {
        TransportError::Unavailable => Some("WebUSB works in Chrome, Edge or Opera on desktop and Chrome on Android, on an https:// or http://localhost page. Firefox and Safari can still open and solve files."),
        TransportError::PermissionDenied | TransportError::Busy => Some("Linux: install the udev rule for 1915:7777 and 0483:5740 and replug. Windows: install the WinUSB driver with Zadig (cfclient then needs libusb-win32 back). Only one program can use a radio at a time. See README.md, section \"Browser requirements\" (also under \"USB help\" below)."),
        TransportError::NotFound => Some("Plug the Crazyradio (or the Crazyflie's USB cable) in and choose it in the browser's chooser. If it is not listed, see the udev / WinUSB notes."),
        TransportError::Disconnected => Some("The device went away: check the cable, replug and connect again."),
        _ => None,
    }
}
