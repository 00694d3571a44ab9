//! The page's side effects, one hook each: the solver worker carries out the
//! state's [`crate::state::Outbox`], the radio service turns commands into
//! events. Both report back as [`Action`]s; neither decides anything.

use std::cell::Cell;
use std::rc::Rc;

use gloo_worker::{Spawnable, WorkerBridge};
use yew::prelude::*;

use crate::radio::event::RadioCommand;
use crate::radio::service::RadioService;
use crate::state::{Action, Outbox};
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
