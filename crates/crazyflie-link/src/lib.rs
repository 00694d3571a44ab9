//! Layer: async link + client over a transport trait. Pure: no web dependencies.
//!
//! # Layers (STYLE.md §5.8)
//! * [`transport`]: the USB seam ([`UsbTransport`]) — WebUSB in the app,
//!   [`ScriptedTransport`] in tests, the simulator of `lhgeo-crazyflie-sim` — and
//!   [`clock`]: injectable time ([`Clock`], [`VirtualClock`]).
//! * [`radio`]: the Crazyradio PA / 2.0 (open/reset sequence, settings cache, inline mode, scan).
//! * [`connection`]: the CRTP link — radio polling with safelink, retries and
//!   link-loss detection, or direct USB — run by a driver future.
//! * [`client`]: the Crazyflie client — dispatch, then one module per subsystem
//!   ([`client::toc`], [`client::param`], [`client::log`], [`client::mem`],
//!   [`client::lighthouse`], [`client::streams`]); [`plan`]: the pure full-system
//!   geometry-write plan.
//!
//! Every byte sent or received — by the client, the dongle driver and the simulator alike —
//! is built and parsed by `lhgeo-crazyflie-protocol`, the crate the byte-literal and fuzz
//! tests cover; [`proto`] only re-exports its types. The link knows nothing of geometry:
//! it reads and writes the Crazyflie's records as the codec has them, and the layer that
//! knows both (the app) converts them.
//!
//! Everything is single-threaded (`!Send` futures, `Rc`, `futures` channels),
//! uses no OS clock and no threads, and so runs in `wasm32-unknown-unknown`.
//!
//! # Example
//! Connecting to a simulated Crazyflie in virtual time, reading its geometry: see the
//! `lhgeo-crazyflie-sim` crate, which simulates the Crazyflie and both dongles behind
//! [`UsbTransport`].
#![warn(missing_docs)]

pub mod client;
pub mod clock;
pub mod connection;
pub mod error;
pub mod plan;
pub mod proto;
pub mod radio;
pub mod swarm;
pub mod transport;
pub mod uri;

pub use client::{ClientOptions, Crazyflie, Feature, LogRecord, ProtocolVersion};
pub use clock::{Clock, SharedClock, VirtualClock};
pub use connection::{Connection, LinkOptions, LinkParts};
pub use error::{ClientError, LinkError, PersistState, RamState, SlotState};
pub use plan::{CalibrationPlan, GeometryWritePlan, PlanError, SlotChange, SlotPlan};
pub use transport::{ScriptedTransport, TransportError, UsbTransport};
pub use uri::LinkUri;
