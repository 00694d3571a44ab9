//! The page's side effects, one hook each: the solver worker carries out the
//! state's [`crate::state::Outbox`], the radio service turns commands into
//! events. Both report back as [`Action`]s; neither decides anything.

use std::cell::Cell;
use std::rc::Rc;

use gloo_worker::{Spawnable, WorkerBridge};
use yew::prelude::*;

use wasm_bindgen::closure::Closure;
use wasm_bindgen::JsCast;

use crate::radio::event::RadioCommand;
use crate::radio::service::RadioService;
use crate::state::{Action, CaptureAction, Outbox};
use crate::worker::SolverWorker;

/// One solver worker for the page's lifetime. Sends each queued request of
/// `outbox` once, in order, then acknowledges it.
#[hook]
pub fn use_solver(outbox: &Outbox, dispatch: Callback<Action>) {
    let bridge: Rc<WorkerBridge<SolverWorker>> = {
        let dispatch = dispatch.clone();
        use_memo((), move |_| {
            SolverWorker::spawner().callback(move |event| dispatch.emit(Action::Solver(event))).spawn("./worker.js")
        })
    };
    let sent = use_mut_ref(|| Cell::new(0u64));
    let pending = outbox.pending.clone();
    use_effect_with(outbox.last, move |_| {
        let done = sent.borrow().get();
        let mut last = done;
        for (n, request) in pending.iter().filter(|(n, _)| *n > done) {
            bridge.send(request.as_ref().clone());
            last = *n;
        }
        sent.borrow().set(last);
        if last > done {
            dispatch.emit(Action::Sent(last));
        }
    });
}

/// The radio service for the page's lifetime; returns its command input.
#[hook]
pub fn use_radio(dispatch: Callback<Action>) -> Callback<RadioCommand> {
    let service = use_memo((), move |_| RadioService::new(Rc::new(move |e| dispatch.emit(Action::Radio(e)))));
    Callback::from(move |c| service.command(c))
}

/// The page's clock in seconds: the same time base as the angle packets'
/// receive times (the radio's `BrowserClock`).
pub fn page_seconds() -> f64 {
    web_sys::window().and_then(|w| w.performance()).map_or(0.0, |p| p.now() / 1000.0)
}

/// While `running`, tells the capture the time four times a second, so a
/// static capture ends at its timeout even when no packet arrives.
#[hook]
pub fn use_capture_clock(running: bool, dispatch: Callback<Action>) {
    use_effect_with(running, move |&running| {
        let interval = running.then(|| {
            gloo_timers::callback::Interval::new(250, move || {
                dispatch.emit(Action::Capture(CaptureAction::Tick(page_seconds())))
            })
        });
        move || drop(interval)
    });
}

/// Keyboard shortcuts of the capture: S space sample, V verification
/// sample, Ctrl+Z / Ctrl+Shift+Z undo / redo (not while typing in a field).
#[hook]
pub fn use_capture_shortcuts(dispatch: Callback<Action>) {
    use_effect_with((), move |_| {
        let handler = Closure::<dyn Fn(web_sys::KeyboardEvent)>::new(move |e: web_sys::KeyboardEvent| {
            let typing = e
                .target()
                .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
                .is_some_and(|el| matches!(el.tag_name().as_str(), "INPUT" | "SELECT" | "TEXTAREA"));
            if typing || e.alt_key() || e.meta_key() {
                return;
            }
            let action = match (e.key().as_str(), e.ctrl_key(), e.shift_key()) {
                ("s" | "S", false, _) => CaptureAction::Take(lhgeo_geometry::SampleRole::Space),
                ("v" | "V", false, _) => CaptureAction::Take(lhgeo_geometry::SampleRole::Verification),
                ("z" | "Z", true, false) => CaptureAction::Undo,
                ("z" | "Z", true, true) | ("y" | "Y", true, _) => CaptureAction::Redo,
                _ => return,
            };
            e.prevent_default();
            dispatch.emit(Action::Capture(action));
        });
        let doc = web_sys::window().and_then(|w| w.document());
        if let Some(d) = &doc {
            let _ = d.add_event_listener_with_callback("keydown", handler.as_ref().unchecked_ref());
        }
        move || {
            if let Some(d) = &doc {
                let _ = d.remove_event_listener_with_callback("keydown", handler.as_ref().unchecked_ref());
            }
        }
    });
}
