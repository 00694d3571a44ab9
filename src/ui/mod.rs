//! The page: one state ([`AppState`]) with one reducer, provided to the
//! tree through a Yew context; side effects in [`hooks`]; small leaf
//! components that take data and callbacks.

mod capture;
mod compare;
mod components;
pub mod connection;
mod hooks;
mod insight;
mod plot;
mod raw_import;
mod teach;
mod view3d;

use std::rc::Rc;

use wasm_bindgen_futures::spawn_local;
use yew::prelude::*;

use crate::radio::event::RadioCommand;
use crate::state::{Action, AppState, SolveState};
use components::{ErrorBanner, FileOpen, Header, ProgressView, ResultTable};

/// Yew's reducer glue over the pure [`AppState::reduce`].
/// It holds the state behind an `Rc`, so the context hands it out without
/// copying; each action copies it once.
#[derive(Default, PartialEq)]
struct Store(Rc<AppState>);

impl Reducible for Store {
    type Action = Action;
    fn reduce(self: Rc<Self>, action: Action) -> Rc<Self> {
        Rc::new(Store(Rc::new(AppState::clone(&self.0).reduce(action))))
    }
}

/// What every part of the page can reach: the state and the two ways to
/// change the world.
#[derive(Clone, PartialEq)]
pub struct AppContext {
    /// The page's state, as of this render.
    pub state: Rc<AppState>,
    /// Change the state.
    pub dispatch: Callback<Action>,
    /// Tell the radio service.
    pub radio: Callback<RadioCommand>,
    /// The saved sessions.
    pub storage: Callback<hooks::StorageCommand>,
}

/// Path of the embedded demo session, relative to the page.
pub const DEMO_PATH: &str = "demo/session.yaml";

/// The root component: the store, the hooks, the context.
#[function_component(App)]
pub fn app() -> Html {
    let store = use_reducer(Store::default);
    let dispatch = {
        let d = store.dispatcher();
        Callback::from(move |a: Action| d.dispatch(a))
    };
    hooks::use_solver(&store.0.outbox, store.0.solver_generation, store.0.running_job(), dispatch.clone());
    let radio = hooks::use_radio(dispatch.clone());
    let c = &store.0.capture;
    // the watch of a written geometry (crate::health) samples on the same clock
    let watching = store.0.radio.stream == crate::state::radio::StreamState::On && store.0.result.is_some();
    hooks::use_capture_clock(c.active.is_some() || c.continuous.is_some() || watching, dispatch.clone());
    hooks::use_capture_shortcuts(dispatch.clone());
    hooks::use_drone_feedback(c.answered, radio.clone());
    hooks::use_sound_feedback(c.answered, c.sound);
    let storage =
        hooks::use_autosave(store.0.capture.doc.clone(), store.0.storage.session_id.clone(), dispatch.clone());
    let state = store.0.clone();
    let ctx = AppContext { state, dispatch, radio, storage };
    html! {
        <ContextProvider<AppContext> context={ctx}>
            <Page />
        </ContextProvider<AppContext>>
    }
}

/// The page's sections, wired to the context.
#[function_component(Page)]
fn page() -> Html {
    let ctx = use_context::<AppContext>().expect("Page is rendered inside App's context");
    let state = &ctx.state;
    let d = ctx.dispatch.clone();
    let submit =
        d.reform(|(file_name, bytes): (String, Vec<u8>)| Action::OpenFile { file_name, bytes: Rc::new(bytes) });
    let on_files = d.reform(|files: Vec<(String, Vec<u8>)>| {
        Action::OpenFiles(files.into_iter().map(|(n, b)| (n, Rc::new(b))).collect())
    });
    let on_file_error = d.reform(Action::FileFailed);
    let on_demo = {
        let (submit, on_err) = (submit.clone(), on_file_error.clone());
        Callback::from(move |_| {
            let (submit, on_err) = (submit.clone(), on_err.clone());
            spawn_local(async move {
                match components::fetch_bytes(DEMO_PATH).await {
                    Ok(bytes) => submit.emit(("demo session".to_owned(), bytes)),
                    Err(e) => on_err.emit(format!("could not load the demo: {e}")),
                }
            });
        })
    };
    let updates = match &state.solve {
        SolveState::Done { updates, .. } => *updates,
        _ => 0,
    };
    let connected_sim = state.radio.connected()
        && matches!(&state.radio.phase, crate::state::radio::Phase::Connected { choice, .. }
            if *choice == crate::radio::event::LinkChoice::Sim);
    let geometry = state.result.as_ref().map(|s| s.result.world_from_bs.clone()).filter(|g| !g.is_empty());
    let verdict = state.result.as_ref().and_then(|s| s.result.verdict.clone());
    let geometry_system = state.result.as_ref().map(|s| s.result.system_type);
    let calibrations = state.result.as_ref().map(|s| s.result.calibrations.clone()).unwrap_or_default();
    let moved = match (&state.watch, &state.result) {
        (Some(w), Some(s)) if w.job == s.job => crate::health::moved(&s.result, &w.checks),
        _ => vec![],
    };
    // the suggestions are for the live session: drawn only on its result
    let live_suggestions = match &state.result {
        Some(s) if s.result.file_name == crate::state::capture::LIVE_NAME => state.capture.suggestions.clone(),
        _ => vec![],
    };
    html! {
        <>
            <Header />
            <main>
                <ErrorBanner message={state.error.as_ref().map(ToString::to_string)} on_dismiss={d.reform(|_| Action::DismissError)} />
                // (for the end-to-end benchmarks: when the worker's warm-up ended)
                <section class="panel" id="open-panel" data-solver-warm-ms={state.solver_warm_ms.map(|ms| format!("{ms:.0}"))}>
                    <FileOpen {on_files} on_error={on_file_error.clone()} on_demo={on_demo} />
                </section>
                if let Some(import) = state.raw_import.as_ref().filter(|r| r.job.is_none()) {
                    <raw_import::RawImportPanel import={import.clone()} on_action={d.reform(Action::RawImport)}
                        on_error={on_file_error} />
                }
                <ProgressView solve={state.solve.clone()} on_cancel={d.reform(|_| Action::CancelSolve)}
                    quiet_s={state.solver_quiet_s} on_restart={d.reform(|_| Action::RestartSolver)} />
                // always mounted (empty without a result): a panel that comes and goes
                // beside the result's was placed after the compare panel
                <teach::TeachPanel teaching={state.teaching.clone()} busy={state.teach_job.is_some()}
                    shown={state.result.clone()}
                    on_start={d.reform(|_| Action::Teach)} on_step={d.reform(Action::TeachStep)}
                    on_stop={d.reform(|_| Action::StopTeaching)} />
                <ResultTable result={state.result.clone()} progress_updates={updates} suggestions={live_suggestions}
                    compare={state.compare.clone()} teaching={state.teaching.clone()}
                    drone={state.radio.sim_drone.filter(|_| connected_sim).or(state.live_drone)}
                    drone_draggable={connected_sim}
                    on_move_drone={ctx.radio.reform(|world_from_cf| RadioCommand::MoveSimDrone { world_from_cf, twist: false })}
                    on_pick_candidate={d.reform(|_| Action::PickOtherCandidate)} />
                if let Some(shown) = state.result.clone() {
                    <compare::ComparePanel {shown} compare={state.compare.clone()}
                        drone_has_geometry={state.radio.connected() && state.radio.slots.values().any(|r| r.record.geometry.is_some())}
                        on_drone={d.reform(|_| Action::CompareWithDrone)}
                        on_file={d.reform(|(file_name, bytes)| Action::CompareWithFile { file_name, bytes })}
                        on_stop={d.reform(|_| Action::StopComparing)} on_error={d.reform(Action::FileFailed)} />
                }
                if let Some((_, notes)) = state.raw_notes.as_ref().filter(|_| state.result.is_some()) {
                    <raw_import::RawNotes notes={notes.clone()} />
                }
                <connection::ConnectionPanel radio={state.radio.clone()} geometry={geometry} verdict={verdict} geometry_system={geometry_system} {calibrations} {moved}
                    on_command={ctx.radio.clone()} on_uri={d.reform(Action::SetUri)}
                    on_sim_stations={d.reform(Action::SetSimStations)}
                    on_dismiss={d.reform(|_| Action::DismissRadioError)}
                    on_swarm_uris={d.reform(Action::SetSwarmUris)} />
                if connected_sim {
                    <section class="panel"><capture::ClassroomDrone on_radio={ctx.radio.clone()} capture={state.capture.clone()}
                        at={state.radio.sim_drone}
                        on_capture={d.reform(Action::Capture)} streaming={state.radio.stream == crate::state::radio::StreamState::On}
                        sim_room={state.radio.sim_room.clone()} /></section>
                }
                <capture::CapturePanel capture={state.capture.clone()} result={state.result.clone()}
                    connected={state.radio.connected() && state.radio.ready}
                    streaming={state.radio.stream == crate::state::radio::StreamState::On}
                    sim_room={state.radio.sim_room.clone()}
                    on_action={d.reform(Action::Capture)} on_radio={ctx.radio.clone()} />
                <capture::SavedSessions storage={state.storage.clone()} doc={state.capture.doc.clone()}
                    on_command={ctx.storage.clone()} on_dismiss={d.reform(|_| Action::DismissStorageError)} />
            </main>
        </>
    }
}
