//! The page: small components around one reducer ([`crate::state`]).
//! Side effects (worker, file reads, USB) live in [`App`]'s callbacks and
//! report back as [`Action`]s.

mod components;
pub mod connection;
mod plot;

use std::rc::Rc;

use gloo_worker::{Spawnable, WorkerBridge};
use wasm_bindgen_futures::spawn_local;
use yew::prelude::*;

use crate::messages::SolverRequest;
use crate::state::{Action, AppState};
use crate::worker::SolverWorker;
use components::{ErrorBanner, FileOpen, Header, ProgressView, ResultTable};

/// Yew's reducer glue over the pure [`AppState::reduce`].
#[derive(Default, PartialEq)]
struct Store(AppState);

impl Reducible for Store {
    type Action = Action;
    fn reduce(self: Rc<Self>, action: Action) -> Rc<Self> {
        Rc::new(Store(self.0.clone().reduce(action)))
    }
}

/// Path of the embedded demo session, relative to the page.
pub const DEMO_PATH: &str = "demo/session.yaml";

/// The root component.
#[function_component(App)]
pub fn app() -> Html {
    let store = use_reducer(Store::default);
    // One worker for the page's lifetime; `use_memo` runs the spawn once.
    let bridge: Rc<WorkerBridge<SolverWorker>> = {
        let dispatch = store.dispatcher();
        use_memo((), move |_| {
            SolverWorker::spawner().callback(move |event| dispatch.dispatch(Action::Solver(event))).spawn("./worker.js")
        })
    };
    let state = &store.0;

    let submit = {
        let store = store.clone();
        let bridge = bridge.clone();
        Callback::from(move |(file_name, bytes): (String, Vec<u8>)| {
            let job = store.0.new_job_id();
            store.dispatch(Action::Started { job, file_name: file_name.clone() });
            bridge.send(SolverRequest::Solve { job, file_name, bytes });
        })
    };
    let on_file_error = {
        let d = store.dispatcher();
        Callback::from(move |msg: String| d.dispatch(Action::FileFailed(msg)))
    };
    let on_demo = {
        let submit = submit.clone();
        let on_err = on_file_error.clone();
        Callback::from(move |_| {
            let submit = submit.clone();
            let on_err = on_err.clone();
            spawn_local(async move {
                match components::fetch_bytes(DEMO_PATH).await {
                    Ok(bytes) => submit.emit(("demo session".to_owned(), bytes)),
                    Err(e) => on_err.emit(format!("could not load the demo: {e}")),
                }
            });
        })
    };
    let on_cancel = {
        let store = store.clone();
        let bridge = bridge.clone();
        Callback::from(move |_| {
            if let crate::state::SolveState::Running { job, .. } = &store.0.solve {
                bridge.send(SolverRequest::Cancel { job: *job });
            }
        })
    };
    let on_dismiss = {
        let d = store.dispatcher();
        Callback::from(move |_| d.dispatch(Action::DismissError))
    };

    let updates = match &state.solve {
        crate::state::SolveState::Done { updates, .. } => *updates,
        _ => 0,
    };
    html! {
        <>
            <Header />
            <main>
                <ErrorBanner message={state.error.clone()} on_dismiss={on_dismiss} />
                <section class="panel">
                    <FileOpen on_file={submit} on_error={on_file_error} on_demo={on_demo} />
                </section>
                <ProgressView solve={state.solve.clone()} on_cancel={on_cancel} />
                <ResultTable result={state.last_result.clone()} progress_updates={updates} />
                <connection::ConnectionPanel solved_geometry={state.last_result.as_ref().map(|(r, _)| r.world_from_bs.clone())} />
            </main>
        </>
    }
}
