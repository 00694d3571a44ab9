//! The 3D view of the solved geometry on a 2D canvas. All the geometry —
//! camera, projection, picking, what to draw — is in `crate::view3d`; this
//! component holds the view's own state (camera, selection), turns pointer,
//! wheel and key events into its actions, and paints the resulting
//! `Frame` in a `requestAnimationFrame` callback when something changed.

use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};
use std::f64::consts::TAU;
use std::rc::Rc;

use lhgeo_geometry::describe::station_number;
use wasm_bindgen::closure::Closure;
use wasm_bindgen::{JsCast, JsValue};
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement};
use yew::prelude::*;

use crate::messages::Suggestion;
use crate::state::Shown;
use crate::view3d::{
    caption, drone_screen, frame, frame_stats, grab_drone, station_screen, station_text, DroneDrag, Frame, Ink, Preset,
    Scene, ViewAction, ViewState, ORBIT_RAD_PER_PX,
};

/// Frame times kept for `data-frame-ms`.
const FRAME_WINDOW: usize = 120;
/// A press of an arrow key turns the view by 5°.
const KEY_ORBIT_PX: f64 = 5.0 * std::f64::consts::PI / 180.0 / ORBIT_RAD_PER_PX;
const KEY_PAN_PX: f64 = 30.0;
const KEY_ZOOM: f64 = 1.2;
/// The top view's label font: each new font size or weight costs a font
/// lookup that stalls the page's first frame (tens of ms in a sandboxed
/// Chromium), so the canvas reuses one the page already has.
const FONT: &str = "bold 11px system-ui, sans-serif";
/// How long after the result the view appears, ms.
const MOUNT_DELAY_MS: u32 = 50;
/// A pointer that moved less than this between down and up clicked.
const CLICK_SLOP_PX: f64 = 4.0;

#[derive(Properties, PartialEq)]
pub struct View3dProps {
    pub result: Rc<Shown>,
    /// Where to sample next (a live session), drawn as rings.
    #[prop_or_default]
    pub suggestions: Vec<Suggestion>,
    /// A geometry to draw beside the result's.
    #[prop_or_default]
    pub compare: Option<Rc<crate::compare::Comparison>>,
    /// Teaching mode: its step is drawn instead of the result as it is.
    #[prop_or_default]
    pub teaching: Option<crate::state::Teaching>,
    /// The drone's pose: the simulated one (classroom mode), or the
    /// Crazyflie's where its live angles put it.
    #[prop_or_default]
    pub drone: Option<lhgeo_geometry::Pose>,
    /// The drone is the simulated one, which a drag moves.
    #[prop_or_default]
    pub drone_draggable: bool,
    /// The drone was dragged here (the command its x/y/z fields send).
    #[prop_or_default]
    pub on_move_drone: Callback<lhgeo_geometry::Pose>,
}

enum Msg {
    Scene(Rc<Scene>),
    View(ViewAction),
}

/// The view's state beside the scene it shows (its reducer needs both).
struct Store {
    scene: Rc<Scene>,
    view: ViewState,
}

impl Reducible for Store {
    type Action = Msg;
    fn reduce(self: Rc<Self>, m: Msg) -> Rc<Self> {
        let (scene, a) = match m {
            Msg::Scene(s) => (s, ViewAction::Scene),
            Msg::View(a) => (self.scene.clone(), a),
        };
        let view = self.view.clone().reduce(a, &scene);
        Rc::new(Store { scene, view })
    }
}

/// Pointers down on the canvas: one drags, two pinch.
#[derive(Default)]
struct Pointers {
    /// id → last position, CSS px.
    down: Vec<(i32, f64, f64)>,
    travelled: f64,
    pan: bool,
    pinch: Option<f64>,
    /// A press on the simulated drone drags it instead of turning the view.
    drone: Option<DroneDrag>,
}

/// The cursor over the canvas, as its class says.
#[derive(Clone, Copy, PartialEq)]
enum DroneCursor {
    Off,
    Over,
    Dragging,
}

/// What the animation-frame callback paints and keeps between frames. The
/// callback is one closure made on mount and dropped on unmount (after its
/// pending frame is cancelled), so no closure is dropped while it runs.
#[derive(Default)]
struct Painter {
    canvas: NodeRef,
    dispatch: Option<UseReducerDispatcher<Store>>,
    /// The newest scene and view, painted by the next frame.
    latest: Option<(Rc<Scene>, ViewState)>,
    /// The requested frame, if any.
    pending: Option<i32>,
    times: VecDeque<f64>,
    frames: u64,
}

#[function_component(View3d)]
pub fn view3d(p: &View3dProps) -> Html {
    // Rebuilt only for a new result (compared by address: a deep compare of
    // thousands of samples per render is what the memo is there to avoid).
    let scene = {
        let r = p.result.clone();
        let lesson = p.teaching.as_ref().map(|t| (t.lesson.clone(), t.step()));
        let key = (Rc::as_ptr(&p.result) as usize, p.suggestions.clone(), p.compare.clone(), p.drone);
        let lesson_key = lesson.as_ref().map(|(l, s)| (Rc::as_ptr(l) as usize, *s));
        use_memo((key, lesson_key), move |((_, s, c, drone), _)| {
            let scene = Scene::from_result(&r.result).with_suggestions(s);
            let scene = match drone {
                Some(d) => scene.with_drone(d),
                None => scene,
            };
            let scene = match c {
                Some(c) => scene.with_comparison(c),
                None => scene,
            };
            match lesson {
                Some((l, step)) => crate::teach::scene(&scene, &l, step, r.result.system_type),
                None => scene,
            }
        })
    };
    let store = {
        let scene = scene.clone();
        use_reducer(move || Store { view: ViewState::new(&scene, 800.0, 500.0), scene })
    };
    {
        let (store, scene) = (store.dispatcher(), scene.clone());
        use_effect_with(Rc::as_ptr(&scene) as usize, move |_| store.dispatch(Msg::Scene(scene)));
    }
    // The view comes a moment after the result: its layout, font look-ups
    // and first paint then take a frame of their own instead of lengthening
    // the one that shows the table.
    let ready = use_state(|| false);
    {
        let ready = ready.clone();
        use_effect_with((), move |_| {
            let t = gloo_timers::callback::Timeout::new(MOUNT_DELAY_MS, move || ready.set(true));
            move || drop(t)
        });
    }
    let canvas = use_node_ref();
    let painter = use_mut_ref(Painter::default);
    {
        let mut pt = painter.borrow_mut();
        pt.canvas = canvas.clone();
        pt.dispatch = Some(store.dispatcher());
    }
    let on_frame = {
        let weak = Rc::downgrade(&painter);
        use_memo((), move |_| Closure::<dyn FnMut()>::new(move || on_animation_frame(&weak)))
    };
    {
        let (painter, on_frame) = (painter.clone(), on_frame.clone());
        let (scene, view) = (store.scene.clone(), store.view.clone());
        use_effect_with((Rc::as_ptr(&store.scene) as usize, store.view.clone(), *ready), move |_| {
            let mut pt = painter.borrow_mut();
            pt.latest = Some((scene, view));
            if pt.pending.is_none() {
                pt.pending = web_sys::window()
                    .and_then(|w| w.request_animation_frame(on_frame.as_ref().as_ref().unchecked_ref()).ok());
            }
        });
    }
    {
        // The viewport follows the window; a preset view re-frames to it.
        let (canvas, dispatch) = (canvas.clone(), store.dispatcher());
        use_effect_with((), move |_| {
            let on_resize = Closure::<dyn FnMut()>::new(move || {
                if let Some(c) = canvas.cast::<HtmlCanvasElement>() {
                    let (w, h) = (f64::from(c.client_width()), f64::from(c.client_height()));
                    dispatch.dispatch(Msg::View(ViewAction::Resize { w, h }));
                }
            });
            let window = web_sys::window();
            if let Some(w) = &window {
                let _ = w.add_event_listener_with_callback("resize", on_resize.as_ref().unchecked_ref());
            }
            move || {
                if let Some(w) = &window {
                    let _ = w.remove_event_listener_with_callback("resize", on_resize.as_ref().unchecked_ref());
                }
                drop(on_resize);
            }
        });
    }
    {
        // Cancel a pending frame before its callback goes away.
        let (painter, on_frame) = (painter.clone(), on_frame.clone());
        use_effect_with((), move |_| {
            move || {
                if let Some(id) = painter.borrow_mut().pending.take() {
                    if let Some(w) = web_sys::window() {
                        let _ = w.cancel_animation_frame(id);
                    }
                }
                drop(on_frame);
            }
        });
    }

    let act = {
        let d = store.dispatcher();
        Callback::from(move |a: ViewAction| d.dispatch(Msg::View(a)))
    };
    let pointers = use_mut_ref(Pointers::default);
    // The cursor says what a press does: "move" over the drone, "grabbing" while it is dragged.
    let on_drone = use_state_eq(|| DroneCursor::Off);
    let draggable = p.drone_draggable;
    let onpointerdown = {
        let (pointers, scene, view, on_drone) =
            (pointers.clone(), store.scene.clone(), store.view.clone(), on_drone.clone());
        Callback::from(move |e: PointerEvent| {
            let mut p = pointers.borrow_mut();
            if p.down.is_empty() {
                p.travelled = 0.0;
                p.pan = e.button() == 2 || e.shift_key();
                p.drone = (draggable && e.button() == 0)
                    .then(|| grab_drone(&scene, &view, e.offset_x(), e.offset_y(), e.shift_key()))
                    .flatten();
                if p.drone.is_some() {
                    on_drone.set(DroneCursor::Dragging);
                }
            } else {
                // a second finger: pinch, not drag
                p.drone = None;
            }
            p.down.retain(|q| q.0 != e.pointer_id());
            p.down.push((e.pointer_id(), e.offset_x(), e.offset_y()));
            p.pinch = None;
            if let Some(t) = e.target_dyn_into::<web_sys::Element>() {
                let _ = t.set_pointer_capture(e.pointer_id());
            }
        })
    };
    let onpointermove = {
        let (pointers, act) = (pointers.clone(), act.clone());
        let (scene, view, on_drone, drone, on_move) =
            (store.scene.clone(), store.view.clone(), on_drone.clone(), p.drone, p.on_move_drone.clone());
        Callback::from(move |e: PointerEvent| {
            let mut p = pointers.borrow_mut();
            let (x, y) = (e.offset_x(), e.offset_y());
            let Some(i) = p.down.iter().position(|q| q.0 == e.pointer_id()) else {
                if p.down.is_empty() {
                    let over = draggable && grab_drone(&scene, &view, x, y, false).is_some();
                    on_drone.set(if over { DroneCursor::Over } else { DroneCursor::Off });
                }
                return;
            };
            let (dx, dy) = (x - p.down[i].1, y - p.down[i].2);
            p.down[i] = (e.pointer_id(), x, y);
            p.travelled += dx.hypot(dy);
            if let (Some(g), Some(pose)) = (p.drone, drone) {
                // Shift pressed or let go mid-drag: go on from here in the other mode.
                let at = pose.translation.vector.into();
                let g = if g.height != e.shift_key() { g.again(at, x, y, e.shift_key()).unwrap_or(g) } else { g };
                p.drone = Some(g);
                // Chrome sends at most one pointermove a frame, so this is at most one command a frame.
                if let Some(to) = g.to(&scene, x, y).filter(|to| *to != at) {
                    on_move.emit(lhgeo_geometry::Pose::from_parts(to.coords.into(), pose.rotation));
                }
                return;
            }
            match p.down.len() {
                1 if dx != 0.0 || dy != 0.0 => {
                    act.emit(if p.pan { ViewAction::Pan { dx, dy } } else { ViewAction::Orbit { dx, dy } })
                }
                2 => {
                    let d = (p.down[0].1 - p.down[1].1).hypot(p.down[0].2 - p.down[1].2);
                    if let Some(before) = p.pinch.filter(|b| *b > 1.0 && d > 1.0) {
                        act.emit(ViewAction::Zoom(before / d));
                    }
                    p.pinch = Some(d);
                }
                _ => {}
            }
        })
    };
    let pointer_end = |click: bool| {
        let (pointers, act, on_drone) = (pointers.clone(), act.clone(), on_drone.clone());
        Callback::from(move |e: PointerEvent| {
            let mut p = pointers.borrow_mut();
            let single = p.down.len() == 1;
            p.down.retain(|q| q.0 != e.pointer_id());
            p.pinch = None;
            if p.drone.take().is_some() {
                on_drone.set(DroneCursor::Over);
                return;
            }
            if click && single && p.travelled < CLICK_SLOP_PX && e.button() == 0 {
                act.emit(ViewAction::Click { x: e.offset_x(), y: e.offset_y() });
            }
        })
    };
    let onpointerup = pointer_end(true);
    let onpointercancel = pointer_end(false);
    let onwheel = {
        let act = act.clone();
        Callback::from(move |e: WheelEvent| {
            e.prevent_default();
            // a mouse notch is about 100 px: 16 % closer or farther
            let lines = if e.delta_mode() == 1 { 40.0 } else { 1.0 };
            act.emit(ViewAction::Zoom(1.0015f64.powf((e.delta_y() * lines).clamp(-500.0, 500.0))));
        })
    };
    let oncontextmenu = Callback::from(|e: MouseEvent| e.prevent_default());
    let onkeydown = {
        let act = act.clone();
        Callback::from(move |e: KeyboardEvent| {
            let shift = e.shift_key();
            let a = match (e.key().as_str(), shift) {
                ("ArrowLeft", false) => ViewAction::Orbit { dx: -KEY_ORBIT_PX, dy: 0.0 },
                ("ArrowRight", false) => ViewAction::Orbit { dx: KEY_ORBIT_PX, dy: 0.0 },
                ("ArrowUp", false) => ViewAction::Orbit { dx: 0.0, dy: -KEY_ORBIT_PX },
                ("ArrowDown", false) => ViewAction::Orbit { dx: 0.0, dy: KEY_ORBIT_PX },
                ("ArrowLeft", true) => ViewAction::Pan { dx: -KEY_PAN_PX, dy: 0.0 },
                ("ArrowRight", true) => ViewAction::Pan { dx: KEY_PAN_PX, dy: 0.0 },
                ("ArrowUp", true) => ViewAction::Pan { dx: 0.0, dy: -KEY_PAN_PX },
                ("ArrowDown", true) => ViewAction::Pan { dx: 0.0, dy: KEY_PAN_PX },
                ("+" | "=", _) => ViewAction::Zoom(1.0 / KEY_ZOOM),
                ("-" | "_", _) => ViewAction::Zoom(KEY_ZOOM),
                ("n" | "N", _) => ViewAction::NextStation,
                ("p" | "P", _) => ViewAction::PreviousStation,
                ("Enter", _) => ViewAction::Activate,
                ("Escape", _) => ViewAction::Clear,
                ("Home", _) => ViewAction::Preset(Preset::Home),
                _ => return,
            };
            e.prevent_default();
            act.emit(a);
        })
    };
    let preset = |p: Preset| act.reform(move |_: MouseEvent| ViewAction::Preset(p));
    let on_colour = act.reform(|e: Event| {
        let input: web_sys::HtmlInputElement = e.target_unchecked_into();
        ViewAction::ColourByError(input.checked())
    });

    if !*ready {
        return html! { <figure class="view3d"><div class="view3d-canvas"></div></figure> };
    }
    let (scene, view) = (&store.scene, &store.view);
    let screen = station_screen(scene, view);
    let list = scene.stations.iter().zip(&screen).map(|(m, (_, at))| {
        let (x, y) = at.map_or((String::new(), String::new()), |[x, y]| (format!("{x:.1}"), format!("{y:.1}")));
        html! { <li data-station={station_number(m.id).to_string()} data-x={x} data-y={y}>{station_text(m)}</li> }
    });
    let pressed = |p: Preset| if view.preset == Some(p) { "true" } else { "false" };
    // where the drone is drawn, for the tests (as the stations' data-x/data-y)
    let (drone_x, drone_y) =
        drone_screen(scene, view).map_or((None, None), |[x, y]| (Some(format!("{x:.1}")), Some(format!("{y:.1}"))));
    let cursor = match *on_drone {
        DroneCursor::Over if scene.drone.is_some() => Some("over-drone"),
        DroneCursor::Dragging => Some("dragging-drone"),
        _ => None,
    };
    html! {
        <figure class="view3d">
            <div class="view3d-tools" role="toolbar" aria-label="3D view">
                <button type="button" onclick={preset(Preset::Home)} aria-pressed={pressed(Preset::Home)}>{"Home"}</button>
                <button type="button" onclick={preset(Preset::Top)} aria-pressed={pressed(Preset::Top)}>{"Top"}</button>
                <button type="button" onclick={preset(Preset::Front)} aria-pressed={pressed(Preset::Front)}>{"Front"}</button>
                <button type="button" onclick={preset(Preset::Side)} aria-pressed={pressed(Preset::Side)}>{"Side"}</button>
                <label><input type="checkbox" checked={view.colour_by_error} onchange={on_colour} />{"Colour by error"}</label>
            </div>
            <canvas id="view3d" ref={canvas} class={classes!("view3d-canvas", cursor)} role="img" tabindex="0"
                aria-label={scene.summary()} aria-describedby="view3d-caption view3d-hint"
                data-selected={view.selected_station_number()} data-drone-x={drone_x} data-drone-y={drone_y}
                {onpointerdown} {onpointermove} {onpointerup} {onpointercancel} {onwheel} {oncontextmenu} {onkeydown} />
            <ul id="view3d-stations" class="visually-hidden">{ for list }</ul>
            <figcaption>
                <p id="view3d-caption" class="view3d-caption" aria-live="polite">{caption(scene, view)}</p>
                <p id="view3d-hint" class="hint">{format!("Floor grid {} m. ", scene.grid_step())}{"Drag to turn, shift-drag or right-drag to pan, wheel or pinch to zoom; click a base \
                    station for its links, a sample for its rays. Keys on the focused view: arrows turn, shift+arrows \
                    pan, + and − zoom, N and P step through the stations, Escape clears. Green: well observed, \
                    orange: weak, grey: not solved. Dots: origin black, x-axis red, floor green, space grey, \
                    verification purple; by error: red above 10 mm."}
                    if scene.drone.is_some() && draggable {
                        {" The simulated drone: drag it to move it over the floor, shift-drag it to change its height \
                          (its x, y, z fields and arrow keys do the same)."}
                    } else if scene.drone.is_some() {
                        {" The drone: where the Crazyflie's live angles put it in this geometry."}
                    }</p>
            </figcaption>
        </figure>
    }
}

/// Paints the newest scene and view. No borrow of the painter is held
/// across `dispatch`, which may render (and so schedule) at once.
fn on_animation_frame(painter: &std::rc::Weak<RefCell<Painter>>) {
    let Some(painter) = painter.upgrade() else { return };
    let (canvas, dispatch, latest) = {
        let mut pt = painter.borrow_mut();
        pt.pending = None;
        (pt.canvas.clone(), pt.dispatch.clone(), pt.latest.clone())
    };
    let (Some(c), Some((scene, view))) = (canvas.cast::<HtmlCanvasElement>(), latest) else { return };
    let (w, h) = (f64::from(c.client_width()), f64::from(c.client_height()));
    if w < 1.0 || h < 1.0 {
        return;
    }
    if (w - view.size.0).abs() > 0.5 || (h - view.size.1).abs() > 0.5 {
        // paint at the real size next frame, the camera re-framed to it
        if let Some(d) = dispatch {
            d.dispatch(Msg::View(ViewAction::Resize { w, h }));
        }
        return;
    }
    let perf = web_sys::window().and_then(|w| w.performance());
    let t0 = perf.as_ref().map_or(0.0, |p| p.now());
    paint(&c, &frame(&scene, &view), w, h);
    let ms = perf.as_ref().map_or(0.0, |p| p.now()) - t0;
    let mut pt = painter.borrow_mut();
    pt.frames += 1;
    pt.times.push_back(ms);
    if pt.times.len() > FRAME_WINDOW {
        pt.times.pop_front();
    }
    let all: Vec<f64> = pt.times.iter().copied().collect();
    if let Some((median, p95)) = frame_stats(&all) {
        let _ = c.set_attribute("data-frame-ms", &format!("{median:.2} {p95:.2}"));
    }
    let _ = c.set_attribute("data-frames", &pt.frames.to_string());
}

/// Paints one frame: strokes batched by style, dots by colour, then the
/// station markers and the axis labels.
fn paint(c: &HtmlCanvasElement, f: &Frame, w: f64, h: f64) {
    let dpr = web_sys::window().map_or(1.0, |w| w.device_pixel_ratio()).clamp(1.0, 3.0);
    let (pw, ph) = ((w * dpr).round() as u32, (h * dpr).round() as u32);
    if c.width() != pw || c.height() != ph {
        c.set_width(pw);
        c.set_height(ph);
    }
    let Ok(Some(ctx)) = c.get_context("2d") else { return };
    let ctx: CanvasRenderingContext2d = ctx.unchecked_into();
    let _ = ctx.set_transform(dpr, 0.0, 0.0, dpr, 0.0, 0.0);
    ctx.set_fill_style_str("#fbfcfd");
    ctx.fill_rect(0.0, 0.0, w, h);
    ctx.set_line_cap("round");
    let solid = js_sys::Array::new();
    let dash = js_sys::Array::of2(&JsValue::from(6.0), &JsValue::from(5.0));
    let mut i = 0;
    while i < f.strokes.len() {
        let s = &f.strokes[i];
        let mut j = i;
        ctx.begin_path();
        while j < f.strokes.len() {
            let t = &f.strokes[j];
            if t.ink != s.ink || t.width != s.width || t.dashed != s.dashed {
                break;
            }
            ctx.move_to(t.a[0], t.a[1]);
            ctx.line_to(t.b[0], t.b[1]);
            j += 1;
        }
        ctx.set_stroke_style_str(s.ink.css());
        ctx.set_line_width(s.width);
        let _ = ctx.set_line_dash(if s.dashed { &dash } else { &solid });
        ctx.stroke();
        i = j;
    }
    let _ = ctx.set_line_dash(&solid);
    // Highlighted dots over the others.
    let mut groups: BTreeMap<(bool, Ink, u64), Vec<[f64; 2]>> = BTreeMap::new();
    for d in &f.dots {
        groups.entry((d.ink == Ink::Highlight, d.ink, d.radius.to_bits())).or_default().push(d.at);
    }
    for ((_, ink, r), pts) in groups {
        let r = f64::from_bits(r);
        ctx.begin_path();
        for [x, y] in pts {
            ctx.move_to(x + r, y);
            let _ = ctx.arc(x, y, r, 0.0, TAU);
        }
        ctx.set_fill_style_str(ink.css());
        ctx.fill();
    }
    ctx.set_text_align("center");
    ctx.set_text_baseline("middle");
    ctx.set_font(FONT);
    for m in &f.markers {
        let [x, y] = m.at;
        if m.selected {
            ctx.begin_path();
            let _ = ctx.arc(x, y, 15.0, 0.0, TAU);
            ctx.set_stroke_style_str(Ink::Highlight.css());
            ctx.set_line_width(3.0);
            ctx.stroke();
        }
        ctx.begin_path();
        let _ = ctx.arc(x, y, 11.0, 0.0, TAU);
        ctx.set_fill_style_str(m.ink.css());
        ctx.fill();
        ctx.set_stroke_style_str("#ffffff");
        ctx.set_line_width(2.0);
        ctx.stroke();
        ctx.set_fill_style_str("#ffffff");
        let _ = ctx.fill_text(&station_number(m.id).to_string(), x, y + 0.5);
    }
    for l in &f.labels {
        ctx.set_fill_style_str(l.ink.css());
        let _ = ctx.fill_text(l.text, l.at[0], l.at[1]);
    }
}
