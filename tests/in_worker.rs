//! The solver job in a real dedicated worker (wasm-bindgen-test in headless Chromium).
#![cfg(target_arch = "wasm32")]

use lhgeo_app::job::{Job, StepOutcome};
use wasm_bindgen::JsCast;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_dedicated_worker);

const DEMO: &[u8] = include_bytes!("../static/demo/session.yaml");

#[wasm_bindgen_test]
fn the_demo_solves_in_a_dedicated_worker() {
    assert!(js_sys::global().dyn_into::<web_sys::DedicatedWorkerGlobalScope>().is_ok());
    let mut job = Job::start("demo", DEMO.to_vec());
    let mut progress = 0;
    let result = loop {
        match job.step() {
            StepOutcome::Progress(_) => progress += 1,
            StepOutcome::Done(r) => break r,
            StepOutcome::Failed(e) => panic!("{e}"),
        }
    };
    assert!(progress > 3);
    assert_eq!(result.converged(), Some(true), "{}", result.outcome);
    assert_eq!(result.world_from_bs.len(), 8);
}
