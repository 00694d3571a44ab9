//! Layer: async link + client over a transport trait. Pure: no web dependencies.
//!
//! # Layers (STYLE.md §5.8)
//! * [`transport`]: the USB seam ([`UsbTransport`]) — WebUSB in the app,
//!   [`ScriptedTransport`] in tests, [`sim`] for the simulator — and
//!   [`clock`]: injectable time ([`Clock`], [`VirtualClock`]).
//! * [`radio`]: the Crazyradio PA / 2.0 (open/reset sequence, settings cache, inline mode, scan).
//! * [`connection`]: the CRTP link — radio polling with safelink, retries and
//!   link-loss detection, or direct USB — run by a driver future.
//! * [`client`]: the Crazyflie client (dispatch, param, log, memory, Lighthouse).
//! * [`sim`]: a simulated Crazyradio + Crazyflie behind the same transport trait.
//!
//! Everything is single-threaded (`!Send` futures, `Rc`, `futures` channels),
//! uses no OS clock and no threads, and so runs in `wasm32-unknown-unknown`.
#![warn(missing_docs)]

pub mod client;
pub mod clock;
pub mod connection;
pub mod error;
pub mod proto;
pub mod radio;
pub mod sim;
pub mod transport;
pub mod uri;

pub use client::{ClientOptions, Crazyflie};
pub use clock::{Clock, SharedClock, VirtualClock};
pub use connection::{Connection, LinkOptions, LinkParts};
pub use error::{ClientError, LinkError};
pub use transport::{ScriptedTransport, TransportError, UsbTransport};
pub use uri::LinkUri;
