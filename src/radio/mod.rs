//! The page's radio layer: a service that takes typed commands and reports
//! domain events ([`event`]), and never names a UI action.
//!
//! * [`event`] — `RadioCommand` in, `RadioEvent` out, `RadioError` (portable);
//! * [`records`] — the Crazyflie's geometry records as poses and back (portable);
//! * `service` — runs the link with `spawn_local` over [`crate::usb`] (WebUSB)
//!   or the in-page simulated Crazyflie;
//! * `clock` — the browser [`lhgeo_crazyflie_link::Clock`] and a paced
//!   variant for the in-page simulator;
//! * `toc_cache` — a `TocCache` over localStorage.

pub mod event;
pub mod records;

#[cfg(target_arch = "wasm32")]
pub mod clock;
#[cfg(target_arch = "wasm32")]
pub mod service;
#[cfg(target_arch = "wasm32")]
pub mod toc_cache;

/// The default radio URI (cfclient's default address on channel 80, 2M).
pub const DEFAULT_URI: &str = "radio://0/80/2M/E7E7E7E7E7";

/// The simulated classroom's Crazyflies, in one room: the one *Simulated
/// Crazyflie* connects to, at [`DEFAULT_URI`], and two more on the same
/// channel at the next addresses, for a write to several Crazyflies without
/// hardware. The two others are as Crazyflies fresh from the box (no
/// geometry, no calibration; the simulator never has them decode a
/// calibration over the air), so a write gives them both.
pub const CLASSROOM_URIS: [&str; 3] = [DEFAULT_URI, "radio://0/80/2M/E7E7E7E7E8", "radio://0/80/2M/E7E7E7E7E9"];
