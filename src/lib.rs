//! # lhgeo web app
//!
//! Layer map. Dependencies point downwards only, and no module imports one
//! that imports it back (no import circles):
//!
//! ```text
//! bin/app ──► ui (App: store + context; hooks; leaf components)
//!               ├─► hooks ──► radio::service ──► usb ──► usb_error
//!               │        └──► worker (spawned as bin/worker)
//!               └─► state (AppState + one pure reducer) ──► messages, radio::event
//! bin/worker ──► worker (gloo-worker actor) ──► job ──► lhgeo-geometry / lhgeo-formats
//! ```
//!
//! * [`messages`] — the only types that cross the worker boundary, in domain terms.
//! * [`job`] — a solve as a resumable state machine (`step()`), so the worker
//!   can stream progress and react to `Cancel` between steps. Portable: host-tested.
//! * [`state`] — `AppState` + `Action` + the one pure `reduce`. Portable: host-tested.
//! * [`radio::event`] — the radio service's commands, events and errors. Portable.
//! * `ui`, `worker`, `usb`, `radio::service` — wasm32 only.
//! * [`health`] — "station N may have moved": how new samples fit a written geometry. Portable: host-tested.
//! * [`teach`] — teaching mode: a recorded solve as steps, their words and their 3D scenes. Portable: host-tested.
//! * [`tour`] — the classroom's guided tour: its stops and when to go on. Portable: host-tested.
//! * [`view3d`] — the 3D view's camera, picking, clamp and picture as data. Portable: host-tested.
//! * [`compare`] — two geometries station by station (position and rotation deltas). Portable: host-tested.
//! * [`insight`] — what the insight plots show (error histogram, room coverage). Portable: host-tested.
//! * [`warmup`] — the solver worker's warm-up job, so a user's first solve runs on optimised code. Portable: host-tested.
//! * `testing` — test-only controls, with the `e2e` feature only.

pub mod compare;
pub mod health;
pub mod insight;
pub mod job;
pub mod messages;
pub mod radio;
pub mod state;
pub mod storage;
pub mod teach;
pub mod tour;
pub mod usb_error;
pub mod view3d;
pub mod warmup;

#[cfg(all(target_arch = "wasm32", feature = "e2e"))]
pub mod testing;
#[cfg(target_arch = "wasm32")]
pub mod ui;
#[cfg(target_arch = "wasm32")]
pub mod usb;
#[cfg(target_arch = "wasm32")]
pub mod worker;
