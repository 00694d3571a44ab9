//! # lhgeo web app
//!
//! Layer map (dependencies point downwards only):
//!
//! ```text
//! bin/app ──► ui (Yew components, one reducer) ──► state ──► messages
//!                 │                                              ▲
//!                 ├─► radio (connection panel state, session glue, clock, TOC cache)
//!                 └─► usb (WebUSB transport, the only place JsValue errors are mapped)
//! bin/worker ──► worker (gloo-worker actor) ──► job ──► lhgeo-geometry / lhgeo-formats
//! ```
//!
//! * [`messages`] — the only types that cross the worker boundary.
//! * [`job`] — a solve as a resumable state machine (`step()`), so the worker
//!   can stream progress and react to `Cancel` between steps. Portable: host-tested.
//! * [`state`] — `AppState` + `Action` + a pure `reduce`. Portable: host-tested.
//! * `ui`, `worker`, `usb` — wasm32 only.

pub mod job;
pub mod messages;
pub mod state;

#[cfg(target_arch = "wasm32")]
pub mod radio;
#[cfg(target_arch = "wasm32")]
pub mod ui;
#[cfg(target_arch = "wasm32")]
pub mod usb;
#[cfg(target_arch = "wasm32")]
pub mod worker;
