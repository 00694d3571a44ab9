//! Test-only code, compiled with the `e2e` cargo feature (the end-to-end
//! build) and never in the release build that `scripts/serve` serves: the
//! simulator as a synchronous USB device behind the fake `navigator.usb`
//! of the browser tests, and control runs of the solver on the main thread.
//! The bin exports them to JavaScript (`src/bin/app.rs`).

pub mod sim_backend;
