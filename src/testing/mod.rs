//! Test-only code, compiled with the `e2e` cargo feature (the end-to-end
//! build) and never in the release build that `scripts/serve` serves: the
//! simulator as a synchronous USB device behind the fake `navigator.usb`
//! of the browser tests, and control runs of the solver on the main thread.
//! The bin exports them to JavaScript (`src/bin/app.rs`).

pub mod sim_backend;

/// File names that make the solver worker misbehave on purpose, so the
/// browser tests can show that the page survives a worker that dies.
pub const PANIC_FILE: &str = "lhgeo-e2e-panic.yaml";

/// Called by the worker for every opened file (e2e builds only).
pub fn worker_controls(file_name: &str) {
    if file_name == PANIC_FILE {
        panic!("test control: the worker was told to panic by opening {PANIC_FILE}");
    }
}
