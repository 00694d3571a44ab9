//! The browser's USB errors as data (portable, so the page's reducer can hold
//! them and be tested natively). [`crate::usb`] maps every rejected WebUSB
//! promise into a [`UsbError`].

/// Where the user finds the udev rule and the WinUSB instructions.
pub const HELP_REF: &str = "README.md, section \"Browser requirements\" (also under \"USB help\" below)";

/// What can go wrong talking to a USB device from the browser.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UsbError {
    /// No `navigator.usb` (Firefox, Safari, insecure page).
    #[error("this browser has no WebUSB: use Chrome or Edge on a secure (https or localhost) page")]
    Unavailable,
    /// `requestDevice` rejected with `NotFoundError`.
    #[error("no device chosen (the chooser was closed or no matching device is plugged in)")]
    NoDeviceChosen,
    /// `SecurityError` / `NotAllowedError`.
    #[error("access to the device was denied: on Linux install the udev rule, on Windows the device needs the WinUSB driver (see {HELP_REF})")]
    AccessDenied,
    /// The device went away.
    #[error("the device was unplugged or the link was lost")]
    Disconnected,
    /// `claimInterface` failed: another program or tab owns the device.
    #[error("the device is in use by another program or tab (close cfclient or the other lhgeo tab); on Windows check the WinUSB driver (see {HELP_REF})")]
    Busy,
    /// Transfer status `stall`.
    #[error("the device refused the request (USB stall)")]
    Stall,
    /// Transfer status `babble`.
    #[error("the device sent more data than expected (USB babble)")]
    Babble,
    /// A pending transfer was cancelled by `close()` (`AbortError`).
    #[error("the USB transfer was aborted")]
    Aborted,
    /// The chosen device is not what was asked for.
    #[error("unexpected USB device {vendor_id:04x}:{product_id:04x} ({product})")]
    WrongDevice {
        /// idVendor.
        vendor_id: u16,
        /// idProduct.
        product_id: u16,
        /// Product string.
        product: String,
    },
    /// Anything else, with the browser's error class and message.
    #[error("USB error {name}: {message}")]
    Other {
        /// DOMException name.
        name: String,
        /// DOMException message.
        message: String,
    },
}

impl UsbError {
    /// Extra advice for the user, if this error usually has a known fix.
    pub fn advice(&self) -> Option<&'static str> {
        match self {
            UsbError::Unavailable => Some("WebUSB works in Chrome, Edge or Opera on desktop and Chrome on Android, on an https:// or http://localhost page. Firefox and Safari can still open and solve files."),
            UsbError::AccessDenied | UsbError::Busy => Some("Linux: install the udev rule for 1915:7777 and 0483:5740 and replug. Windows: install the WinUSB driver with Zadig (cfclient then needs libusb-win32 back). Only one program can use a radio at a time."),
            UsbError::NoDeviceChosen => Some("Plug the Crazyradio (or the Crazyflie's USB cable) in and choose it in the browser's chooser. If it is not listed, see the udev / WinUSB notes."),
            _ => None,
        }
    }
}
