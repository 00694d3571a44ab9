//! Entry point of the web app (wasm32 only).
//!
//! With the `e2e` feature (the end-to-end tests' build only) it also exports
//! test controls (the page's loader puts them on `window.wasmBindings`): `SimUsbBackend`,
//! the link crate's simulated Crazyradio / Crazyflie USB port with the
//! synchronous `controlOut/controlIn/bulkOut/bulkIn` verbs that the fake
//! `navigator.usb` of the browser tests (`tests/e2e/fake-usb.js`) forwards
//! to, so the real WebUSB code of the app runs against the simulator; and
//! control runs of the solver on the main thread.

/// Runs the job the worker runs (parse + solve) to its end on this thread.
#[cfg(all(target_arch = "wasm32", feature = "e2e"))]
fn run_job(bytes: &[u8]) {
    use lhgeo_app::job::{Job, StepOutcome};
    let mut job = Job::start("control", bytes.to_vec());
    while let StepOutcome::Progress(_) = job.step() {}
}

#[cfg(all(target_arch = "wasm32", feature = "e2e"))]
fn now_ms() -> f64 {
    web_sys::window().and_then(|w| w.performance()).map(|p| p.now()).unwrap_or_else(js_sys::Date::now)
}

/// Control run for the end-to-end test: the same job the worker runs, but on
/// the page's main thread. Returns the milliseconds it blocked the page, so
/// the test can show that the worker run blocked far less.
#[cfg(all(target_arch = "wasm32", feature = "e2e"))]
#[wasm_bindgen::prelude::wasm_bindgen]
pub fn solve_on_main_thread(bytes: &[u8]) -> f64 {
    let t0 = now_ms();
    run_job(bytes);
    now_ms() - t0
}

/// The same job `runs` times in a row: milliseconds of each run. The wasm
/// side of the wasm/native ratio; the native side is
/// `cargo bench -p lhgeo-app --bench job` on the same file.
#[cfg(all(target_arch = "wasm32", feature = "e2e"))]
#[wasm_bindgen::prelude::wasm_bindgen]
pub fn time_jobs(bytes: &[u8], runs: u32) -> Vec<f64> {
    (0..runs)
        .map(|_| {
            let t0 = now_ms();
            run_job(bytes);
            now_ms() - t0
        })
        .collect()
}

#[cfg(all(target_arch = "wasm32", feature = "e2e"))]
mod sim_usb_backend {
    use std::time::Duration;

    use js_sys::Reflect;
    use lhgeo_app::testing::sim_backend::{ControlStatus, SimDeviceKind, SimUsbDevice};
    use wasm_bindgen::prelude::*;

    fn page_now() -> Duration {
        let ms = web_sys::window().and_then(|w| w.performance()).map(|p| p.now()).unwrap_or(0.0);
        Duration::from_secs_f64(ms.max(0.0) / 1000.0)
    }

    fn field(setup: &JsValue, k: &str) -> u16 {
        Reflect::get(setup, &JsValue::from_str(k)).ok().and_then(|v| v.as_f64()).unwrap_or(0.0) as u16
    }

    /// A simulated USB device for `window.__fakeUsbBackend`.
    #[wasm_bindgen]
    pub struct SimUsbBackend {
        dev: SimUsbDevice,
    }

    #[wasm_bindgen]
    impl SimUsbBackend {
        /// `kind`: `"radio-pa"` (default), `"radio2"` or `"usb"`.
        #[wasm_bindgen(constructor)]
        pub fn new(kind: Option<String>) -> Result<SimUsbBackend, JsError> {
            let k = kind.unwrap_or_else(|| "radio-pa".into());
            let kind =
                SimDeviceKind::parse(&k).ok_or_else(|| JsError::new(&format!("unknown simulated device {k:?}")))?;
            Ok(SimUsbBackend { dev: SimUsbDevice::new(kind, Box::new(page_now)) })
        }
        #[wasm_bindgen(getter, js_name = vendorId)]
        pub fn vendor_id(&self) -> u16 {
            self.dev.info().vendor_id
        }
        #[wasm_bindgen(getter, js_name = productId)]
        pub fn product_id(&self) -> u16 {
            self.dev.info().product_id
        }
        #[wasm_bindgen(getter, js_name = productName)]
        pub fn product_name(&self) -> String {
            self.dev.info().product
        }
        #[wasm_bindgen(getter, js_name = manufacturerName)]
        pub fn manufacturer_name(&self) -> String {
            self.dev.info().manufacturer
        }
        #[wasm_bindgen(getter, js_name = serialNumber)]
        pub fn serial_number(&self) -> String {
            self.dev.info().serial
        }
        #[wasm_bindgen(getter, js_name = deviceVersionMajor)]
        pub fn device_version_major(&self) -> u8 {
            (self.dev.info().bcd_device >> 8) as u8
        }
        #[wasm_bindgen(getter, js_name = deviceVersionMinor)]
        pub fn device_version_minor(&self) -> u8 {
            ((self.dev.info().bcd_device >> 4) & 0x0F) as u8
        }
        #[wasm_bindgen(getter, js_name = deviceVersionSubminor)]
        pub fn device_version_subminor(&self) -> u8 {
            (self.dev.info().bcd_device & 0x0F) as u8
        }
        /// `setup` = `{requestType, recipient, request, value, index}`; returns `"ok"` or `"stall"`.
        #[wasm_bindgen(js_name = controlOut)]
        pub fn control_out(&self, setup: JsValue, bytes: Vec<u8>) -> String {
            let r = self.dev.control_out(
                field(&setup, "request") as u8,
                field(&setup, "value"),
                field(&setup, "index"),
                &bytes,
            );
            match r {
                ControlStatus::Ok => "ok".into(),
                ControlStatus::Stall => "stall".into(),
            }
        }
        /// Returns the bytes, or `"stall"`.
        #[wasm_bindgen(js_name = controlIn)]
        pub fn control_in(&self, setup: JsValue, length: u16) -> JsValue {
            match self.dev.control_in(
                field(&setup, "request") as u8,
                field(&setup, "value"),
                field(&setup, "index"),
                length,
            ) {
                Some(b) => js_sys::Uint8Array::from(b.as_slice()).into(),
                None => JsValue::from_str("stall"),
            }
        }
        #[wasm_bindgen(js_name = bulkOut)]
        pub fn bulk_out(&self, endpoint: u8, bytes: Vec<u8>) {
            self.dev.bulk_out(endpoint, &bytes)
        }
        /// The next IN packet, or `undefined` while there is none.
        #[wasm_bindgen(js_name = bulkIn)]
        pub fn bulk_in(&self, endpoint: u8, length: usize) -> Option<Vec<u8>> {
            self.dev.bulk_in(endpoint, length)
        }
        /// The fake device was closed: cancel pending transfers.
        pub fn abort(&self) {
            self.dev.abort()
        }
        /// True geometry of the simulated room, as a cflib system-config YAML.
        #[wasm_bindgen(js_name = trueGeometryYaml)]
        pub fn true_geometry_yaml(&self, extra: Option<u8>) -> String {
            self.dev.true_geometry_yaml(extra)
        }
        /// Persist commands the simulated Crazyflie executed.
        #[wasm_bindgen(js_name = persists)]
        pub fn persists(&self) -> f64 {
            self.dev.sim().stats().persists as f64
        }
        /// Fault: after `n` more memory writes, the next one is acknowledged
        /// but stored with a flipped bit (it reads back different).
        #[wasm_bindgen(js_name = corruptAfterMemWrites)]
        pub fn corrupt_after_mem_writes(&self, n: u32) {
            self.dev.sim().crazyflie.borrow_mut().corrupt_after_mem_writes = Some(n);
        }
        /// Test set-up: one more simulated Crazyflie that the simulated
        /// Crazyradio reaches on `uri` (a swarm sharing one dongle).
        #[wasm_bindgen(js_name = addCrazyflie)]
        pub fn add_crazyflie(&self, uri: String) -> Result<(), JsError> {
            self.dev.add_crazyflie(&uri).map_err(|e| JsError::new(&e))
        }
        /// Persist commands executed by the simulated Crazyflie on `uri`.
        #[wasm_bindgen(js_name = persistsOn)]
        pub fn persists_on(&self, uri: String) -> Result<f64, JsError> {
            self.dev
                .persists_on(&uri)
                .map(|n| n as f64)
                .ok_or_else(|| JsError::new(&format!("no simulated Crazyflie on {uri}")))
        }
        /// Is slot `slot`'s geometry in the simulated flash?
        #[wasm_bindgen(js_name = geometryInFlash)]
        pub fn geometry_in_flash(&self, slot: u8) -> bool {
            self.dev.sim().crazyflie.borrow().geometry_flash(slot).is_some()
        }
    }
}

#[cfg(target_arch = "wasm32")]
fn main() {
    yew::Renderer::<lhgeo_app::ui::App>::new().render();
}

#[cfg(not(target_arch = "wasm32"))]
fn main() {
    eprintln!("the lhgeo web app runs in the browser; build and serve it with scripts/serve (see README.md)");
}
