//! Entry point of the solver web worker (wasm32 only).

#[cfg(target_arch = "wasm32")]
fn main() {
    use gloo_worker::Registrable;
    lhgeo_app::worker::SolverWorker::registrar().encoding::<lhgeo_app::worker::WorkerCodec>().register();
}

#[cfg(not(target_arch = "wasm32"))]
fn main() {
    eprintln!("the solver worker runs in the browser only; build it with scripts/build.mjs (see README.md)");
}
