//! The calibration panel (a leaf): the guided capture — origin, x-axis,
//! floor, space and verification samples — with what the drone sees now,
//! hands-free triggers, the samples with their edits and undo, where to
//! sample next, and, in the classroom, the simulated drone's controls and
//! the solution against the room's truth. Data and callbacks only.

use std::collections::{BTreeMap, BTreeSet};
use std::rc::Rc;

use lhgeo_capture::{role_label, Edit, SampleId};
use lhgeo_geometry::describe::{station_label, station_number};
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, Pose, SampleRole};
use wasm_bindgen::JsCast;
use web_sys::HtmlInputElement;
use yew::prelude::*;

use super::components::NumberField;
use super::hooks::StorageCommand;
use crate::radio::event::RadioCommand;
use crate::state::capture::{CaptureAction, CaptureState, Note};
use crate::state::radio::system_name;
use crate::state::{Shown, StorageState};
use crate::tour::{advance, stops, TourState, TourStop};

/// Props of [`CapturePanel`].
#[derive(Properties, PartialEq, Clone)]
pub struct CapturePanelProps {
    /// The live calibration.
    pub capture: CaptureState,
    /// The last result (a live solve shows per-sample outcomes).
    pub result: Option<Rc<Shown>>,
    /// A Crazyflie is connected and ready.
    pub connected: bool,
    /// Its angle stream is on.
    pub streaming: bool,
    /// The simulated room's truth (classroom mode).
    pub sim_room: Option<BTreeMap<BsId, Pose>>,
    /// Capture actions.
    pub on_action: Callback<CaptureAction>,
    /// Radio commands (stream on, the simulated drone).
    pub on_radio: Callback<RadioCommand>,
}

fn stations(set: impl IntoIterator<Item = BsId>) -> String {
    let v: Vec<String> = set.into_iter().map(station_label).collect();
    if v.is_empty() {
        "none".to_owned()
    } else {
        v.join(", ")
    }
}

/// Where the guided step wants the drone, in words.
fn instruction(role: SampleRole, x_distance_m: f64) -> String {
    match role {
        SampleRole::Origin => {
            "Step 1 — origin: put the drone on the floor where the room's origin should be, pointing along +X.".into()
        }
        SampleRole::XAxis => format!(
            "Step 2 — x-axis: put it on the floor on the +X axis, {x_distance_m:.2} m from the origin, pointing along +X."
        ),
        SampleRole::XyPlane => {
            "Step 3 — floor: put it on the floor away from the X axis. More floor samples, spread out, level the room better."
                .into()
        }
        _ => "Step 4 — space: move it anywhere in the flight volume, hold it still and capture; as many as you like."
            .into(),
    }
}

/// A small top view of where the step wants the drone.
fn step_picture(role: SampleRole) -> Html {
    let (cx, cy) = match role {
        SampleRole::Origin => (30.0, 70.0),
        SampleRole::XAxis => (90.0, 70.0),
        SampleRole::XyPlane => (70.0, 30.0),
        _ => (60.0, 45.0),
    };
    html! {
        <svg class="step-picture" viewBox="0 0 120 90" width="120" height="90" role="img"
            aria-label={format!("Where the drone goes for the {} sample", role_label(role))}>
            <line class="axis-x" x1="30" y1="70" x2="110" y2="70" />
            <line class="axis-y" x1="30" y1="70" x2="30" y2="5" />
            <text x="104" y="84">{"X"}</text><text x="34" y="12">{"Y"}</text>
            <circle cx="30" cy="70" r="3" class="s-origin" />
            <circle cx="90" cy="70" r="3" class="s-xaxis" />
            <rect class="drone" x={(cx - 6.0).to_string()} y={(cy - 6.0).to_string()} width="12" height="12" rx="3" />
            <line class="facing" x1={cx.to_string()} y1={cy.to_string()} x2={(cx + 12.0).to_string()} y2={cy.to_string()} />
        </svg>
    }
}

/// The panel.
#[function_component(CapturePanel)]
pub fn capture_panel(p: &CapturePanelProps) -> Html {
    let c = &p.capture;
    let doc = &c.doc;
    let act = |a: CaptureAction| p.on_action.reform(move |_: MouseEvent| a.clone());
    let next = doc.next_role();
    let capturing = c.capturing();
    let can_take = p.connected && p.streaming && !capturing;
    let take = |role: SampleRole, id: &'static str, label: &'static str| {
        let class = classes!((next == role).then_some("next"));
        html! { <button {id} {class} onclick={act(CaptureAction::Take(role))} disabled={!can_take}>{label}</button> }
    };
    let toggle = |id: &'static str, on: bool, make: fn(bool) -> CaptureAction, label: &'static str| {
        let cb = p.on_action.reform(move |e: Event| make(e.target_unchecked_into::<HtmlInputElement>().checked()));
        html! { <label class="toggle"><input type="checkbox" {id} checked={on} onchange={cb} disabled={!p.connected} />{label}</label> }
    };
    let on_distance = p.on_action.reform(|v: f64| CaptureAction::Edit(Edit::SetXAxisDistance(v)));
    let progress = c.active.as_ref().map(|a| {
        let counts = a.counts().iter().map(|(b, n)| format!("{} {n}", station_label(*b))).collect::<Vec<_>>().join(", ");
        html! {
            <p class="capturing">
                <label for="capture-progress">{format!("Capturing the {} sample — hold the drone still: ", role_label(a.role()))}</label>
                <progress id="capture-progress" max="1" value={a.progress(c.now_s).to_string()} />
                {format!(" packets: {}", if counts.is_empty() { "none yet".into() } else { counts })}
                {" "}<button id="capture-abort" onclick={act(CaptureAction::Abort)}>{"Abort"}</button>
            </p>
        }
    });
    let note = c.note.as_ref().map(|n| {
        let (kind, text) = match n {
            Note::Added { id, role, how, stations, warnings } => (
                "added",
                format!(
                    "Sample {id} ({}, {how}) added: {stations} stations.{}",
                    role_label(*role),
                    warnings.iter().map(|w| format!(" {w}.")).collect::<String>()
                ),
            ),
            Note::Refused(r) => ("refused", format!("Not taken: {r}")),
            Note::EditFailed(e) => ("failed", format!("Not changed: {e}")),
        };
        html! { <p id="capture-note" data-kind={kind} role="status">{text}</p> }
    });
    // per sample, what the last live solve made of it (by document id)
    let outcome: BTreeMap<u64, &crate::messages::SampleRow> = p
        .result
        .as_ref()
        .map(|s| {
            let r = &s.result;
            r.samples.iter().filter_map(|row| Some((*r.sample_ids.get(row.index)?, row))).collect_by_insert()
        })
        .unwrap_or_default();
    let rows = doc.samples().iter().map(|s| {
        let id = s.id;
        let solved = outcome.get(&id.0);
        let used = match solved {
            Some(row) => match (&row.rejected, row.position_m) {
                (Some(why), _) => format!("not used: {why}"),
                (None, Some(q)) => format!("at ({:.2}, {:.2}, {:.2}) m", q[0], q[1], q[2]),
                (None, None) => "—".into(),
            },
            None => "—".into(),
        };
        let outliers = solved.map(|r| r.rejected_stations.clone()).unwrap_or_default();
        // cfclient marks a crossing-beam error above 10 mm red
        let beam = solved.and_then(|r| r.crossing_beam_m);
        let beam_cell = html! {
            <td class={classes!("beam", beam.is_some_and(|b| b > crate::view3d::BAD_BEAM_M).then_some("bad"))}>
                {beam.map_or("—".to_owned(), |b| format!("{:.1}", b * 1e3))}</td>
        };
        let on_role = p.on_action.reform(move |e: Event| {
            let v = e.target_unchecked_into::<web_sys::HtmlSelectElement>().value();
            let role = match v.as_str() {
                "origin" => SampleRole::Origin,
                "x-axis" => SampleRole::XAxis,
                "xy-plane" => SampleRole::XyPlane,
                "verification" => SampleRole::Verification,
                _ => SampleRole::Space,
            };
            CaptureAction::Edit(Edit::ChangeRole { id, role })
        });
        let roles = [
            (SampleRole::Origin, "origin"),
            (SampleRole::XAxis, "x-axis"),
            (SampleRole::XyPlane, "xy-plane"),
            (SampleRole::Space, "space"),
            (SampleRole::Verification, "verification"),
        ];
        html! {
            <tr data-id={id.0.to_string()} data-role={role_label(s.role)}>
                <td>{id.to_string()}</td>
                <td><select aria-label={format!("Role of sample {id}")} onchange={on_role}>
                    { for roles.iter().map(|(r, v)| html! { <option value={*v} selected={*r == s.role}>{role_label(*r)}</option> }) }
                </select></td>
                <td>{stations(s.angles.keys().copied().filter(|b| !s.excluded.contains(b)))}</td>
                {beam_cell}
                <td>{used}{if outliers.is_empty() { String::new() } else { format!("; outliers removed: {}", stations(outliers)) }}</td>
                <td><button class="delete" aria-label={format!("Delete sample {id}")}
                    onclick={act(CaptureAction::Edit(Edit::DeleteSample(SampleId(id.0))))}>{"Delete"}</button></td>
            </tr>
        }
    });
    let counts = doc.station_sample_counts();
    let excluded: BTreeSet<BsId> = doc.excluded_stations().clone();
    let station_rows = counts.keys().chain(excluded.iter()).copied().collect_by_insert::<BTreeSet<_>>().into_iter().map(|b| {
        let n = counts.get(&b).copied().unwrap_or(0);
        // a station is well observed from about 10 samples (green), weak below 4 (red)
        let cover = if n >= 10 { "good" } else if n >= 4 { "fair" } else { "weak" };
        let out = excluded.contains(&b);
        let (label, edit) = if out {
            ("Restore", Edit::RestoreStation(b))
        } else {
            ("Exclude", Edit::ExcludeStation(b))
        };
        html! {
            <li data-bs={b.to_string()} class={classes!("coverage", cover, out.then_some("excluded"))}>
                {format!("{}: {n} samples{} ", station_label(b), if out { " (excluded)" } else { "" })}
                <button aria-label={format!("{label} {}", station_label(b))} onclick={act(CaptureAction::Edit(edit))}>{label}</button>
            </li>
        }
    });
    let suggestions = (!c.suggestions.is_empty()).then(|| {
        html! {
            <div id="suggestions">
                <h3>{"Sample here next"}</h3>
                <ol>{ for c.suggestions.iter().map(|s| html! {
                    <li data-x={format!("{:.2}", s.position_m[0])} data-y={format!("{:.2}", s.position_m[1])}>
                        {format!("x {:.2}, y {:.2}, z {:.2} m — seen by {}; weakest station {:.1} → {:.1} mm",
                            s.position_m[0], s.position_m[1], s.position_m[2], stations(s.visible.iter().copied()),
                            s.worst_now_m * 1e3, s.worst_after_m * 1e3)}
                    </li>
                }) }</ol>
            </div>
        }
    });
    let truth = match (&p.sim_room, &p.result) {
        (Some(room), Some(shown)) if shown.result.file_name == crate::state::capture::LIVE_NAME => {
            let rows = shown.result.world_from_bs.iter().filter_map(|(b, got)| {
                let t = room.get(b)?;
                let d = (got.translation.vector - t.translation.vector).norm() * 1e3;
                let a = got.rotation.angle_to(&t.rotation).to_degrees();
                Some(html! { <tr data-bs={b.to_string()} data-error-mm={format!("{d:.2}")}>
                <td>{station_number(*b)}</td><td>{format!("{d:.1}")}</td><td>{format!("{a:.2}")}</td></tr> })
            });
            Some(html! {
                <details id="truth" open=true>
                    <summary>{"The solution against the simulated room's truth"}</summary>
                    <table><thead><tr><th>{"Base station"}</th><th>{"Position error (mm)"}</th><th>{"Rotation error (°)"}</th></tr></thead>
                    <tbody>{for rows}</tbody></table>
                </details>
            })
        }
        _ => None,
    };
    let flash = classes!(
        "panel",
        (c.triggered % 2 == 1).then_some("flash-a"),
        (c.triggered % 2 == 0 && c.triggered > 0).then_some("flash-b")
    );
    html! {
        <section class={flash} id="capture-panel" aria-labelledby="capture-heading" data-samples={doc.samples().len().to_string()}
            data-revision={doc.revision().to_string()} data-triggered={c.triggered.to_string()}>
            <h2 id="capture-heading">{"Calibrate"}</h2>
            if !p.connected {
                <p class="hint">{"Connect a Crazyflie above — or the Simulated Crazyflie, no hardware needed — to capture samples."}</p>
            } else if !p.streaming {
                <p class="hint">{"The angle stream is off. "}
                    <button id="capture-stream" onclick={p.on_radio.reform(|_: MouseEvent| RadioCommand::SetStream(true))}>{"Start the angle stream"}</button></p>
            }
            <div class="step">
                {step_picture(next)}
                <p id="step" data-role={role_label(next)}>{instruction(next, doc.x_axis_distance_m())}</p>
            </div>
            <p id="session-system" data-system={format!("{:?}", doc.system_type())}>
                {format!("Samples of {}.", system_name(doc.system_type()))}
                if let Some((_, drone)) = c.system_mismatch() {
                    <span class="error" role="alert">{format!(
                        " The Crazyflie runs {} now: samples are refused, since one model cannot solve both. Start a \
                         new session, or switch the system back in the connection panel.", system_name(drone))}</span>
                }
            </p>
            <p id="seeing" data-count={c.seeing.len().to_string()}>{format!("The drone sees now: {}", stations(c.seeing.iter().copied()))}</p>
            <p class="take">
                {take(SampleRole::Origin, "take-origin", "Capture origin")}
                {take(SampleRole::XAxis, "take-x-axis", "Capture x-axis")}
                {take(SampleRole::XyPlane, "take-xy-plane", "Capture floor sample")}
                {take(SampleRole::Space, "take-space", "Capture space sample (S)")}
                {take(SampleRole::Verification, "take-verification", "Capture verification sample (V)")}
            </p>
            <p class="modes">
                {toggle("gesture", c.gesture.is_some(), CaptureAction::SetGesture, "Hands-free: twist the drone quickly, then hold it still")}
                {toggle("continuous", c.continuous.is_some(), CaptureAction::SetContinuous, "Continuous: keep a sample whenever the drone is still")}
                {toggle("sound", c.sound, CaptureAction::SetSound, "Sound: a high tone for each sample taken, a low one when refused")}
                <NumberField id="x-distance" label="x-axis distance (m) " min="0.1" step="0.05"
                    value={format!("{}", doc.x_axis_distance_m())} on_commit={on_distance} />
            </p>
            { for progress }
            { for note }
            <p class="edit">
                <button id="undo" onclick={act(CaptureAction::Undo)} disabled={!doc.can_undo()}>{"Undo"}</button>
                <button id="redo" onclick={act(CaptureAction::Redo)} disabled={!doc.can_redo()}>{"Redo"}</button>
                <button id="new-session" onclick={act(CaptureAction::New)}>{"New session"}</button>
            </p>
            if !doc.samples().is_empty() {
                <ul id="stations" aria-label="Samples per base station">{for station_rows}</ul>
                <table id="samples">
                    <thead><tr><th>{"Sample"}</th><th>{"Role"}</th><th>{"Sees"}</th><th>{"Crossing-beam error (mm)"}</th><th>{"In the solution"}</th><th></th></tr></thead>
                    <tbody>{for rows}</tbody>
                </table>
            }
            { for suggestions }
            { for truth }
        </section>
    }
}

/// Props of [`ClassroomDrone`].
#[derive(Properties, PartialEq, Clone)]
pub struct ClassroomDroneProps {
    /// Radio commands.
    pub on_radio: Callback<RadioCommand>,
    /// The live calibration (the guided tour watches it).
    pub capture: CaptureState,
    /// Capture actions (the guided tour takes its samples with them).
    pub on_capture: Callback<CaptureAction>,
    /// The angle stream is on.
    pub streaming: bool,
    /// Where the simulator put the drone (also when it was dragged in the 3D view).
    #[prop_or_default]
    pub at: Option<Pose>,
    /// The simulated room's truth: the tour spreads its stops over it.
    pub sim_room: Option<BTreeMap<BsId, Pose>>,
}

/// How long the tour lets the stream settle at a new place before it takes
/// the sample, ms (the radio hands packets on every 100 ms).
const TOUR_SETTLE_MS: u32 = 1500;
/// Pause after a stop's sample before the drone moves on, ms.
const TOUR_PAUSE_MS: u32 = 400;

fn pose_of(q: [f64; 4]) -> Pose {
    Pose::from_parts(
        nalgebra::Translation3::new(q[0], q[1], q[2]),
        nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), q[3].to_radians()),
    )
}

fn same_pose(a: &Pose, b: &Pose) -> bool {
    (a.translation.vector - b.translation.vector).norm() < 1e-9 && a.rotation.angle_to(&b.rotation) < 1e-9
}

/// The guided tour's side effects (crate::tour has the script): at each stop
/// it moves the drone, waits for the stream from there, takes the stop's
/// sample, and goes on when the capture has answered.
#[hook]
fn use_tour(
    tour: UseStateHandle<Option<(TourState, Option<Note>)>>,
    plan: Rc<Vec<TourStop>>,
    pose: UseStateHandle<[f64; 4]>,
    capture: &CaptureState,
    on_radio: Callback<RadioCommand>,
    on_capture: Callback<CaptureAction>,
) {
    let state = tour.as_ref().map(|t| t.0);
    let (doc, note) = (capture.doc.clone(), capture.note.clone());
    use_effect_with((state, doc.revision(), note.clone()), move |_| {
        let mut timer = None;
        match *tour {
            Some((TourState::Moving { stop: i, attempt }, _)) => {
                if let Some(stop) = plan.get(i) {
                    let (at, role) = (stop.at, stop.role);
                    pose.set(at);
                    on_radio.emit(RadioCommand::MoveSimDrone { world_from_cf: pose_of(at), twist: false });
                    let tour = tour.clone();
                    timer = Some(gloo_timers::callback::Timeout::new(TOUR_SETTLE_MS, move || {
                        let after = doc.samples().last().map(|s| s.id);
                        tour.set(Some((TourState::Taking { stop: i, after, attempt }, note)));
                        on_capture.emit(CaptureAction::Take(role));
                    }));
                }
            }
            Some((taking @ TourState::Taking { .. }, ref before)) => {
                // a refusal (or a failed edit) that came after the take, not
                // one shown before it; a static capture clears the note while
                // it runs, which is no answer yet
                let refused = note != *before && matches!(note, Some(Note::Refused(_) | Note::EditFailed(_)));
                let next = advance(taking, &doc, refused, plan.len());
                if next != taking {
                    let tour = tour.clone();
                    timer = Some(gloo_timers::callback::Timeout::new(TOUR_PAUSE_MS, move || {
                        tour.set(Some((next, None)));
                    }));
                }
            }
            _ => {}
        }
        move || drop(timer)
    });
}

/// Classroom mode: move the simulated drone (x, y, z, yaw), or twist it.
#[function_component(ClassroomDrone)]
pub fn classroom_drone(p: &ClassroomDroneProps) -> Html {
    // What the fields show (a state, for the render), and the same pose as
    // every handler must read it: several changes can come before the next
    // render (a user tabbing through x, y and z quickly, a busy page), and a
    // handler of the last render would start from its stale pose.
    let pose = use_state(|| [0.0f64, 0.0, 0.0, 0.0]);
    let current = use_mut_ref(|| [0.0f64, 0.0, 0.0, 0.0]);
    // Poses this panel sent whose echo (`p.at`) has not come back yet.
    let sent = use_mut_ref(std::collections::VecDeque::<Pose>::new);
    let set_pose = {
        let (pose, current) = (pose.clone(), current.clone());
        move |q: [f64; 4]| {
            *current.borrow_mut() = q;
            pose.set(q);
        }
    };
    let tour = use_state(|| None::<(TourState, Option<Note>)>);
    // the stops of the room the tour started in (a tour keeps its stops)
    let plan = use_state(|| Rc::new(Vec::<TourStop>::new()));
    use_tour(tour.clone(), (*plan).clone(), pose.clone(), &p.capture, p.on_radio.clone(), p.on_capture.clone());
    {
        // The fields follow a move made elsewhere (a drag in the 3D view, the
        // tour); the echoes of their own moves leave them as typed.
        let (current, sent, set_pose) = (current.clone(), sent.clone(), set_pose.clone());
        use_effect_with(p.at, move |at| {
            let Some(at) = *at else { return };
            let mut sent = sent.borrow_mut();
            if let Some(i) = sent.iter().position(|q| same_pose(q, &at)) {
                sent.drain(..=i);
                return;
            }
            let now = *current.borrow();
            if same_pose(&at, &pose_of(now)) {
                return;
            }
            let t = at.translation.vector;
            let yaw = at.rotation.euler_angles().2.to_degrees();
            let yaw = if (yaw - now[3]).rem_euclid(360.0).min((now[3] - yaw).rem_euclid(360.0)) < 1e-6 {
                now[3]
            } else {
                (yaw * 1e3).round() / 1e3
            };
            set_pose([t.x, t.y, t.z, yaw]);
        });
    }
    let send = {
        let (on_radio, sent) = (p.on_radio.clone(), sent.clone());
        move |q: [f64; 4], twist: bool| {
            let to = pose_of(q);
            let mut sent = sent.borrow_mut();
            // a bound, should echoes not come back (no simulator)
            if sent.len() >= 32 {
                sent.pop_front();
            }
            sent.push_back(to);
            on_radio.emit(RadioCommand::MoveSimDrone { world_from_cf: to, twist })
        }
    };
    let touring = matches!(*tour, Some((TourState::Moving { .. } | TourState::Taking { .. }, _)));
    let on_tour = {
        let (tour, plan, on_capture, on_radio, streaming) =
            (tour.clone(), plan.clone(), p.on_capture.clone(), p.on_radio.clone(), p.streaming);
        let room = p.sim_room.clone().unwrap_or_default();
        Callback::from(move |_: MouseEvent| {
            if touring {
                return tour.set(None);
            }
            plan.set(Rc::new(stops(&room)));
            // a session of its own (the one open stays saved), with the stream on
            on_capture.emit(CaptureAction::New);
            if !streaming {
                on_radio.emit(RadioCommand::SetStream(true));
            }
            tour.set(Some((TourState::START, None)));
        })
    };
    let tour_text = tour.as_ref().map(|(t, _)| match t {
        TourState::Moving { stop: i, attempt } | TourState::Taking { stop: i, attempt, .. } => match plan.get(*i) {
            Some(s) => {
                let again = if *attempt > 0 {
                    format!(", try {} of {} (the last one was refused)", attempt + 1, crate::tour::ATTEMPTS)
                } else {
                    String::new()
                };
                format!("Tour, stop {} of {} ({}){again}: {}", i + 1, plan.len(), role_label(s.role), s.why)
            }
            None => String::new(),
        },
        TourState::Done => "Tour done: every step of a calibration, from the origin to a verification sample. \
                            The table and the 3D view show the result; the truth of the room is below."
            .to_owned(),
    });
    let field = |k: usize, id: &'static str, label: &'static str, step: &'static str| {
        let value = format!("{}", pose[k]);
        let (current, set_pose, send) = (current.clone(), set_pose.clone(), send.clone());
        let on_commit = Callback::from(move |v: f64| {
            if v.is_finite() {
                let mut q = *current.borrow();
                q[k] = v;
                set_pose(q);
                send(q, false);
            }
        });
        html! { <NumberField {id} {label} {step} {value} {on_commit} /> }
    };
    let onkeydown = {
        let (current, set_pose, send) = (current.clone(), set_pose.clone(), send.clone());
        Callback::from(move |e: KeyboardEvent| {
            // In a field the arrows step that field (the browser commits
            // each step with a change) and move the caret: not the drone's x/y.
            let in_field = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlInputElement>().ok()).is_some();
            let mut q = *current.borrow();
            match e.key().as_str() {
                k if in_field && k.starts_with("Arrow") => return,
                "ArrowRight" => q[0] += 0.1,
                "ArrowLeft" => q[0] -= 0.1,
                "ArrowUp" => q[1] += 0.1,
                "ArrowDown" => q[1] -= 0.1,
                "PageUp" => q[2] += 0.1,
                "PageDown" => q[2] = (q[2] - 0.1).max(0.0),
                _ => return,
            }
            e.prevent_default();
            set_pose(q);
            send(q, false);
        })
    };
    let on_twist = {
        let (current, send) = (current.clone(), send.clone());
        Callback::from(move |_: MouseEvent| send(*current.borrow(), true))
    };
    // where the simulator has the drone (its echo), for a reader of the page's data
    let at_text = p.at.map(|at| {
        let t = at.translation.vector;
        format!("{:.2},{:.2},{:.2}", t.x, t.y, t.z)
    });
    html! {
        <div id="classroom-drone" class="classroom" tabindex="0" {onkeydown} data-at={at_text}
            aria-label="Simulated drone: arrow keys move it 10 cm, Page Up/Down change its height">
            <h3>{"Simulated drone"}</h3>
            {field(0, "drone-x", "x (m) ", "0.1")}
            {field(1, "drone-y", " y (m) ", "0.1")}
            {field(2, "drone-z", " z (m) ", "0.1")}
            {field(3, "drone-yaw", " yaw (°) ", "5")}
            {" "}<button id="drone-twist" onclick={on_twist} disabled={touring}>{"Twist (gesture)"}</button>
            {" "}<button id="knock-station" onclick={{
                    let on_radio = p.on_radio.clone();
                    move |_: MouseEvent| on_radio.emit(RadioCommand::KnockSimStation(0))
                }} disabled={touring}
                title="Moves base station 1 of the simulated room by 5 cm and turns it by 1°, as a bumped tripod: \
                       after a geometry is written, the page notices">{"Knock BS 1"}</button>
            {" "}<button id="tour-start" onclick={on_tour}
                title="Starts a new session (the open one stays saved) and walks through a whole capture">{if touring { "Stop the tour" } else { "Guided tour" }}</button>
            if let Some(text) = tour_text {
                <p id="tour" role="status" data-done={matches!(*tour, Some((TourState::Done, _))).to_string()}>{text}</p>
            }
        </div>
    }
}

/// Props of [`SavedSessions`].
#[derive(Properties, PartialEq, Clone)]
pub struct SavedSessionsProps {
    /// What the browser holds.
    pub storage: StorageState,
    /// The open session (for the downloads).
    pub doc: Rc<lhgeo_capture::CalibrationDoc>,
    /// Open / delete.
    pub on_command: Callback<StorageCommand>,
    /// The error was dismissed.
    pub on_dismiss: Callback<()>,
}

/// Saved sessions (autosaved in this browser) and the open session's
/// downloads: cflib session YAML (cfclient reads it) and the stream log.
#[function_component(SavedSessions)]
pub fn saved_sessions(p: &SavedSessionsProps) -> Html {
    let st = &p.storage;
    let error = st.error.as_ref().map(|e| {
        html! {
            <div id="storage-error" class="error" role="alert">
                <p>{e.to_string()}</p>
                <button onclick={p.on_dismiss.reform(|_: MouseEvent| ())}>{"Dismiss"}</button>
            </div>
        }
    });
    let rows = st.saved.iter().map(|m| {
        let open = {
            let (id, c) = (m.id.clone(), p.on_command.clone());
            Callback::from(move |_: MouseEvent| c.emit(StorageCommand::Open(id.clone())))
        };
        let delete = {
            let (id, c) = (m.id.clone(), p.on_command.clone());
            Callback::from(move |_: MouseEvent| c.emit(StorageCommand::Delete(id.clone())))
        };
        let current = st.session_id.as_deref() == Some(m.id.as_str());
        html! {
            <li data-id={m.id.clone()} class={classes!(current.then_some("current"), m.problem.is_some().then_some("broken"))}>
                {format!("{} — {} samples{}", m.label(), m.samples, if current { " (open)" } else { "" })}
                if let Some(problem) = &m.problem { <span class="problem">{format!(" — {problem}")}</span> }
                {" "}<button onclick={open} disabled={current || m.problem.is_some()} aria-label={format!("Open {}", m.label())}>{"Open"}</button>
                {" "}<button onclick={delete} aria-label={format!("Delete {}", m.label())}>{"Delete"}</button>
            </li>
        }
    });
    let doc = p.doc.clone();
    let yaml = Callback::from(move |_: MouseEvent| match doc.to_session_yaml() {
        Ok(text) => super::components::offer_download("lhgeo-session.yaml", &text, "text/yaml"),
        Err(e) => web_sys::console::warn_1(&format!("session export failed: {e}").into()),
    });
    let doc = p.doc.clone();
    let log = Callback::from(move |_: MouseEvent| {
        let text = doc.to_stream_log(lhgeo_capture::Exclusions::Keep).to_jsonl();
        super::components::offer_download("lhgeo-stream.jsonl", &text, "application/jsonl");
    });
    let empty = p.doc.samples().is_empty();
    html! {
        <section class="panel" id="saved-sessions" aria-labelledby="saved-heading">
            <h2 id="saved-heading">{"Sessions"}</h2>
            {for error}
            <p>{"Every change is saved in this browser; reloading the page reopens the last session."}</p>
            <p>
                <button id="download-session" onclick={yaml} disabled={empty}>{"Download session (cflib YAML)"}</button>
                {" "}<button id="download-stream" onclick={log} disabled={empty}>{"Download stream log (raw angles)"}</button>
            </p>
            if !st.saved.is_empty() { <ul id="saved-list">{for rows}</ul> }
        </section>
    }
}
