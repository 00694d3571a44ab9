//! The solver job in a real dedicated worker (wasm-bindgen-test in headless Chromium).
#![cfg(target_arch = "wasm32")]

use lhgeo_app::job::{Job, StepOutcome};
use wasm_bindgen::JsCast;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_dedicated_worker);

const DEMO: &[u8] = include_bytes!("../static/demo/session.yaml");

#[path = "common/resolve.rs"]
mod resolve;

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

/// A benchmark, printed (`cargo bench -p lhgeo-app --bench job -- resolve`
/// prints the native figures): the live re-solve after one more sample,
/// warm-started, in Chromium's wasm in a dedicated worker. It asserts only
/// that every solve converges and is warm-started; times are load-dependent.
#[wasm_bindgen_test]
fn re_solve_after_one_more_sample_in_a_worker() {
    let perf = js_sys::Reflect::get(&js_sys::global(), &"performance".into())
        .ok()
        .and_then(|p| p.dyn_into::<web_sys::Performance>().ok())
        .expect("performance in a worker");
    for (stations, samples) in [(8, 400), (16, 2000)] {
        let (cold, warm) = resolve::resolve_after_one_more(&resolve::room(stations, samples), 5, || perf.now());
        let w: Vec<String> = warm.iter().map(|m| format!("{m:.1}")).collect();
        console_log!(
            "re-solve {stations} stations × {samples} samples (Chromium worker, {}): cold {cold:.1} ms, after one \
             more sample, warm: {} ms",
            if cfg!(debug_assertions) {
                "test profile: the geometry crate and nalgebra at opt-level 2"
            } else {
                "release"
            },
            w.join(" / ")
        );
    }
}
