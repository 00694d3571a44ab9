//! The page's side effects, one hook each: the solver worker carries out the
//! state's [`crate::state::Outbox`], the radio service turns commands into
//! events. Both report back as [`Action`]s; neither decides anything.

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::rc::Rc;

use gloo_worker::{Spawnable, WorkerBridge};
use yew::prelude::*;

use wasm_bindgen::closure::Closure;
use wasm_bindgen::JsCast;

use crate::messages::{JobId, SolverEvent};
use crate::radio::event::RadioCommand;
use crate::radio::service::RadioService;
use crate::state::{Action, CaptureAction, Outbox};
use crate::worker::{SolverWorker, WorkerCodec};

/// How long a running job may go without a word before the page asks the
/// user whether to restart the worker. Slices report progress many times a
/// second; only one step that runs far too long (or a hung worker) is
/// this quiet.
const QUIET_S: f64 = 20.0;

/// The solver worker: one per `generation` of the page state (a new one
/// after a crash or a restart). Sends each queued request of `outbox` once,
/// in order, then acknowledges it; while `running`, watches that the worker
/// keeps talking.
#[hook]
pub fn use_solver(outbox: &Outbox, generation: u32, running: Option<JobId>, dispatch: Callback<Action>) {
    // When the worker last said anything, page seconds.
    let heard = use_mut_ref(|| Rc::new(Cell::new(page_seconds())));
    let bridge: Rc<WorkerBridge<SolverWorker>> = {
        let dispatch = dispatch.clone();
        let heard = heard.borrow().clone();
        // A replaced bridge is dropped here, which tells its worker to close
        // (gloo-worker keeps the Worker object to itself, so a worker that is
        // stuck in a step closes when that step ends).
        use_memo(generation, move |_| {
            // Each event is reduced in a task of its own, after the one that
            // decoded it: decoding a large result and drawing it would
            // otherwise hold the main thread in one piece. Events wait in
            // one queue, so they are reduced in the order they came.
            let queue: Rc<RefCell<VecDeque<SolverEvent>>> = Rc::default();
            SolverWorker::spawner()
                .callback(move |event| {
                    heard.set(page_seconds());
                    queue.borrow_mut().push_back(event);
                    let (queue, dispatch) = (queue.clone(), dispatch.clone());
                    gloo_timers::callback::Timeout::new(0, move || {
                        if let Some(event) = queue.borrow_mut().pop_front() {
                            dispatch.emit(Action::Solver(event))
                        }
                    })
                    .forget();
                })
                .encoding::<WorkerCodec>()
                .spawn("./worker.js")
        })
    };
    {
        let heard = heard.borrow().clone();
        let dispatch = dispatch.clone();
        use_effect_with(running, move |&running| {
            heard.set(page_seconds());
            let interval = running.map(|job| {
                gloo_timers::callback::Interval::new(1000, move || {
                    let quiet = page_seconds() - heard.get();
                    if quiet >= QUIET_S {
                        dispatch.emit(Action::SolverQuiet { job, seconds: quiet as u32 });
                    }
                })
            });
            move || drop(interval)
        });
    }
    let sent = use_mut_ref(|| Cell::new(0u64));
    let pending = outbox.pending.clone();
    use_effect_with((outbox.last, generation), move |_| {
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
/// static capture ends at its timeout even when no packet arrives (and the
/// watch of a written geometry takes its samples, crate::health).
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

/// Each capture's answer (`CaptureState::answered`: a sample taken or
/// refused) also goes to the Crazyflie, which flashes its LEDs for it — the
/// feedback a user walking the drone around sees without looking at the page.
#[hook]
pub fn use_drone_feedback(answered: Option<(u32, bool)>, radio: Callback<RadioCommand>) {
    use_effect_with(answered, move |answered| {
        if let Some((_, taken)) = *answered {
            radio.emit(RadioCommand::NotifyUser(taken));
        }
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

/// What the user asks of the saved sessions.
#[derive(Clone, Debug, PartialEq)]
pub enum StorageCommand {
    /// Open a saved session (it replaces the one in the page, which is saved).
    Open(String),
    /// Delete a saved session.
    Delete(String),
}

async fn list_into(store: &crate::storage::SessionStore, dispatch: &Callback<Action>) {
    use crate::state::StorageEvent;
    match store.list().await {
        Ok(saved) => dispatch.emit(Action::Storage(StorageEvent::Listed(saved))),
        Err(e) => dispatch.emit(Action::Storage(StorageEvent::Failed(e))),
    }
}

async fn open_into(store: &crate::storage::SessionStore, id: String, dispatch: &Callback<Action>) {
    use crate::state::StorageEvent;
    match store.load::<lhgeo_capture::CalibrationDoc>(&id).await {
        Ok(doc) => {
            let _ = store.set_last_session(Some(&id)).await;
            dispatch.emit(Action::Storage(StorageEvent::Restored { id, doc: Rc::new(doc) }));
        }
        Err(e) => dispatch.emit(Action::Storage(StorageEvent::Failed(e))),
    }
}

/// Autosave: on start, reopens the last session (and lists the saved
/// ones); after every change of the capture document, saves it (changes
/// within 300 ms are saved once, the last one always). A failure is
/// reported and loses nothing: the session stays in the page.
#[hook]
pub fn use_autosave(
    doc: Rc<lhgeo_capture::CalibrationDoc>,
    session_id: Option<String>,
    dispatch: Callback<Action>,
) -> Callback<StorageCommand> {
    use crate::state::StorageEvent;
    use crate::storage::{new_session_id, SessionMeta, SessionStore};
    use wasm_bindgen_futures::spawn_local;

    let store = use_state(|| None::<SessionStore>);
    {
        let (store, dispatch) = (store.clone(), dispatch.clone());
        use_effect_with((), move |_| {
            spawn_local(async move {
                let s = match SessionStore::open().await {
                    Ok(s) => s,
                    Err(e) => return dispatch.emit(Action::Storage(StorageEvent::Failed(e))),
                };
                list_into(&s, &dispatch).await;
                if let Ok(Some(id)) = s.last_session().await {
                    open_into(&s, id, &dispatch).await;
                }
                store.set(Some(s));
            });
        });
    }
    {
        let (store, dispatch) = ((*store).clone(), dispatch.clone());
        let key = (doc.revision(), session_id.clone(), store.is_some());
        use_effect_with(key, move |_| {
            let pending = store.filter(|_| session_id.is_some() || !doc.samples().is_empty()).map(|s| {
                gloo_timers::callback::Timeout::new(300, move || {
                    spawn_local(async move {
                        let id = match session_id {
                            Some(id) => id,
                            None => {
                                let id = new_session_id();
                                dispatch.emit(Action::Storage(StorageEvent::SessionId(id.clone())));
                                id
                            }
                        };
                        let meta = SessionMeta {
                            id: id.clone(),
                            name: format!(
                                "capture of {}",
                                js_sys::Date::new_0().to_locale_string("en-GB", &wasm_bindgen::JsValue::UNDEFINED)
                            ),
                            updated_ms: js_sys::Date::now(),
                            samples: doc.samples().len() as u32,
                        };
                        match s.save(&meta, &*doc).await {
                            Ok(_) => {
                                let _ = s.set_last_session(Some(&id)).await;
                                list_into(&s, &dispatch).await;
                            }
                            Err(e) => dispatch.emit(Action::Storage(StorageEvent::Failed(e))),
                        }
                    });
                })
            });
            move || drop(pending)
        });
    }
    let store = (*store).clone();
    Callback::from(move |c: StorageCommand| {
        let Some(s) = store.clone() else { return };
        let dispatch = dispatch.clone();
        spawn_local(async move {
            match c {
                StorageCommand::Open(id) => open_into(&s, id, &dispatch).await,
                StorageCommand::Delete(id) => {
                    if let Err(e) = s.delete(&id).await {
                        dispatch.emit(Action::Storage(StorageEvent::Failed(e)));
                    }
                    list_into(&s, &dispatch).await;
                }
            }
        });
    })
}

/// Each capture's answer as a short tone in the page, while `on`: high
/// when a sample was taken, low and longer when it was refused. Best
/// effort: a page without audio stays silent (a warning in the console).
#[hook]
pub fn use_sound_feedback(answered: Option<(u32, bool)>, on: bool) {
    // One audio context for the page's life; browsers cap how many a page
    // may open, and one made during a click may play later without one.
    let audio = use_mut_ref(|| None::<web_sys::AudioContext>);
    use_effect_with(answered, move |answered| {
        if let (Some((_, taken)), true) = (*answered, on) {
            if let Err(e) = tone(&mut audio.borrow_mut(), taken) {
                web_sys::console::warn_1(&format!("no capture tone: {e:?}").into());
            }
        }
    });
}

fn tone(audio: &mut Option<web_sys::AudioContext>, taken: bool) -> Result<(), wasm_bindgen::JsValue> {
    let ctx = match audio {
        Some(ctx) => ctx,
        None => audio.insert(web_sys::AudioContext::new()?),
    };
    // a context made outside a user gesture starts suspended
    let _ = ctx.resume()?;
    let (hz, seconds) = if taken { (880.0, 0.12) } else { (220.0, 0.35) };
    let oscillator = ctx.create_oscillator()?;
    oscillator.frequency().set_value(hz);
    let gain = ctx.create_gain()?;
    let t = ctx.current_time();
    // a quick fade instead of a hard stop, which clicks
    gain.gain().set_value_at_time(0.2, t)?;
    gain.gain().exponential_ramp_to_value_at_time(0.001, t + seconds)?;
    oscillator.connect_with_audio_node(&gain)?.connect_with_audio_node(&ctx.destination())?;
    oscillator.start()?;
    oscillator.stop_with_when(t + seconds)?;
    Ok(())
}

/// `value` from the task after the one it came in: a component that draws
/// a large result from it draws in a task of its own, after the rest of the
/// page has been updated, so no one task holds the main thread for all of
/// the drawing. None until then (the first result); after that the last
/// value drawn, until the next one's task.
#[hook]
pub fn use_next_task<T: 'static>(value: &Rc<T>) -> Option<Rc<T>> {
    let drawn = use_state(|| None::<Rc<T>>);
    {
        let drawn = drawn.clone();
        use_effect_with(ByAddress(value.clone()), move |ByAddress(value)| {
            let value = value.clone();
            // dropped (so cancelled) when a newer value comes first
            let timeout = gloo_timers::callback::Timeout::new(0, move || drawn.set(Some(value)));
            move || drop(timeout)
        });
    }
    (*drawn).clone()
}

/// An `Rc` compared by address: a result is a new one when it is another
/// allocation, without comparing thousands of samples field by field.
struct ByAddress<T>(Rc<T>);

impl<T> PartialEq for ByAddress<T> {
    fn eq(&self, other: &Self) -> bool {
        Rc::ptr_eq(&self.0, &other.0)
    }
}
