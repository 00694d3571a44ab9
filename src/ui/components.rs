//! Leaf components: data and `Callback` props only.

use js_sys::Uint8Array;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::{spawn_local, JsFuture};
use web_sys::{DragEvent, File, FileList, HtmlInputElement};
use yew::prelude::*;

use std::rc::Rc;

use lhgeo_geometry::describe::station_number;

use crate::messages::StationNote;
use crate::state::{Shown, SolveState};

/// Reads a `File` chosen or dropped by the user.
pub async fn read_file(file: &File) -> Result<Vec<u8>, String> {
    let buf = JsFuture::from(file.array_buffer()).await.map_err(|e| format!("{e:?}"))?;
    Ok(Uint8Array::new(&buf).to_vec())
}

/// Fetches a file that ships with the app.
pub async fn fetch_bytes(path: &str) -> Result<Vec<u8>, String> {
    let window = web_sys::window().ok_or("no window")?;
    let resp: web_sys::Response =
        JsFuture::from(window.fetch_with_str(path)).await.map_err(|e| format!("{e:?}"))?.unchecked_into();
    if !resp.ok() {
        return Err(format!("HTTP {} for {path}", resp.status()));
    }
    let buf = JsFuture::from(resp.array_buffer().map_err(|e| format!("{e:?}"))?).await.map_err(|e| format!("{e:?}"))?;
    Ok(Uint8Array::new(&buf).to_vec())
}

#[function_component(Header)]
pub fn header() -> Html {
    html! {
        <header>
            <h1>{"lhgeo"}</h1>
            <p class="tagline">{"Lighthouse base-station geometry for the Crazyflie — in your browser"}</p>
        </header>
    }
}

#[derive(Properties, PartialEq)]
pub struct ErrorBannerProps {
    pub message: Option<String>,
    pub on_dismiss: Callback<()>,
}

#[function_component(ErrorBanner)]
pub fn error_banner(p: &ErrorBannerProps) -> Html {
    let Some(msg) = &p.message else {
        return html! {};
    };
    let on_dismiss = p.on_dismiss.reform(|_: MouseEvent| ());
    html! {
        <div id="error" class="error" role="alert">
            <span>{msg}</span>
            <button onclick={on_dismiss}>{"Dismiss"}</button>
        </div>
    }
}

#[derive(Properties, PartialEq)]
pub struct FileOpenProps {
    /// (file name, bytes) of every file picked or dropped at once
    pub on_files: Callback<Vec<(String, Vec<u8>)>>,
    pub on_error: Callback<String>,
    pub on_demo: Callback<()>,
}

/// The files of a picker's or a drop's list.
pub fn files_of(list: Option<FileList>) -> Vec<File> {
    list.map(|l| (0..l.length()).filter_map(|i| l.get(i)).collect()).unwrap_or_default()
}

/// Reads `files` and emits them together, once all are read (a raw LH2
/// recording is several files that only make sense together). A file that
/// cannot be read is reported by name and nothing is emitted.
pub fn emit_files(files: Vec<File>, on_files: Callback<Vec<(String, Vec<u8>)>>, on_error: Callback<String>) {
    if files.is_empty() {
        return;
    }
    spawn_local(async move {
        let mut read = Vec::with_capacity(files.len());
        for file in &files {
            match read_file(file).await {
                Ok(bytes) => read.push((file.name(), bytes)),
                Err(e) => return on_error.emit(format!("could not read {}: {e}", file.name())),
            }
        }
        on_files.emit(read);
    });
}

/// "Open file" (picker and drag-and-drop) plus the demo button.
#[function_component(FileOpen)]
pub fn file_open(p: &FileOpenProps) -> Html {
    let dragging = use_state(|| false);
    let onchange = {
        let (on_files, on_error) = (p.on_files.clone(), p.on_error.clone());
        Callback::from(move |e: Event| {
            let input: HtmlInputElement = e.target_unchecked_into();
            emit_files(files_of(input.files()), on_files.clone(), on_error.clone());
            input.set_value("");
        })
    };
    let ondragover = {
        let dragging = dragging.clone();
        Callback::from(move |e: DragEvent| {
            e.prevent_default();
            dragging.set(true);
        })
    };
    let ondragleave = {
        let dragging = dragging.clone();
        Callback::from(move |_: DragEvent| dragging.set(false))
    };
    let ondrop = {
        let (on_files, on_error, dragging) = (p.on_files.clone(), p.on_error.clone(), dragging.clone());
        Callback::from(move |e: DragEvent| {
            e.prevent_default();
            dragging.set(false);
            emit_files(files_of(e.data_transfer().and_then(|d| d.files())), on_files.clone(), on_error.clone());
        })
    };
    let on_demo = p.on_demo.reform(|_: MouseEvent| ());
    let class = classes!("dropzone", dragging.then_some("dragging"));
    html! {
        <div {class} {ondragover} {ondragleave} {ondrop}>
            <label class="button">
                {"Open file…"}
                <input id="file-input" type="file" multiple=true accept=".yaml,.yml,.jsonl,.json,.txt" {onchange} />
            </label>
            <button id="demo" onclick={on_demo}>{"Run the demo"}</button>
            <p class="hint">{"or drop a cfclient session / config YAML or an lhgeo stream log here — or a raw \
                LH2 recording: its -rots.txt files and their calibration YAML, all together"}</p>
        </div>
    }
}

#[derive(Properties, PartialEq)]
pub struct ProgressProps {
    pub solve: SolveState,
    pub on_cancel: Callback<()>,
    /// Seconds the running job has not been heard from (the solver watchdog).
    #[prop_or_default]
    pub quiet_s: Option<u32>,
    pub on_restart: Callback<()>,
}

/// Progress bar of the running job, with cancel.
#[function_component(ProgressView)]
pub fn progress_view(p: &ProgressProps) -> Html {
    match &p.solve {
        SolveState::Running { name, progress, updates, .. } => {
            let fraction = progress.as_ref().map_or(0.0, |p| p.fraction);
            let label = progress.as_ref().map_or_else(|| "Starting".to_owned(), |p| p.stage.to_string());
            let detail = progress
                .as_ref()
                .and_then(|p| p.iteration.zip(p.cost))
                .map(|(i, c)| format!(" — iteration {i}, cost {c:.3e}"))
                .unwrap_or_default();
            let on_cancel = p.on_cancel.reform(|_: MouseEvent| ());
            html! {
                <section class="panel" id="progress-panel">
                    <p>{format!("{name}: {label}{detail}")}</p>
                    <progress id="progress" max="1" value={fraction.to_string()}
                        data-updates={updates.to_string()} />
                    <button id="cancel" onclick={on_cancel}>{"Cancel"}</button>
                    if let Some(quiet) = p.quiet_s {
                        <p id="solver-quiet" role="alert">
                            {format!("No word from the solver for {quiet} s. It may be stuck on this input; \
                                      restarting it drops this job and keeps everything shown. ")}
                            <button id="restart-solver" onclick={p.on_restart.reform(|_: MouseEvent| ())}>
                                {"Restart solver"}</button>
                        </p>
                    }
                </section>
            }
        }
        SolveState::Cancelled { name } => html! {
            <section class="panel"><p id="cancelled">{format!("{name}: cancelled")}</p></section>
        },
        _ => html! {},
    }
}

#[derive(Properties, PartialEq)]
pub struct ResultProps {
    pub result: Option<Rc<Shown>>,
    /// Progress events the page received for this result's job.
    pub progress_updates: u32,
    /// Where to sample next, when the result is the live session's.
    #[prop_or_default]
    pub suggestions: Vec<crate::messages::Suggestion>,
    /// One station: the user picks the other candidate geometry.
    #[prop_or_default]
    pub on_pick_candidate: Callback<()>,
    /// A geometry the 3D view draws beside the result's.
    #[prop_or_default]
    pub compare: Option<Rc<crate::compare::Comparison>>,
    /// Teaching mode: the 3D view draws its step.
    #[prop_or_default]
    pub teaching: Option<crate::state::Teaching>,
    /// The drone's pose, drawn in the 3D view: the simulated one (classroom
    /// mode), or the Crazyflie's where its live angles put it.
    #[prop_or_default]
    pub drone: Option<lhgeo_geometry::Pose>,
    /// The drone was dragged in the 3D view to this pose.
    #[prop_or_default]
    pub on_move_drone: Callback<lhgeo_geometry::Pose>,
    /// The drone is the simulated one, which a drag moves.
    #[prop_or_default]
    pub drone_draggable: bool,
}

fn fmt_opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or_else(|| "—".to_owned(), |x| format!("{:.*}", digits, x * scale))
}

/// Offers `text` as a file download (a failure is logged: the data stays in the page).
pub fn offer_download(file_name: &str, text: &str, mime: &str) {
    if let Err(e) = download(file_name, text, mime) {
        web_sys::console::warn_1(&format!("download failed: {e}").into());
    }
}

/// Offers `text` as a file download.
fn download(file_name: &str, text: &str, mime: &str) -> Result<(), String> {
    let parts = js_sys::Array::of1(&wasm_bindgen::JsValue::from_str(text));
    let opts = web_sys::BlobPropertyBag::new();
    opts.set_type(mime);
    let blob = web_sys::Blob::new_with_str_sequence_and_options(&parts, &opts).map_err(|e| format!("{e:?}"))?;
    let url = web_sys::Url::create_object_url_with_blob(&blob).map_err(|e| format!("{e:?}"))?;
    let doc = web_sys::window().and_then(|w| w.document()).ok_or("no document")?;
    let a: web_sys::HtmlAnchorElement = doc.create_element("a").map_err(|e| format!("{e:?}"))?.unchecked_into();
    a.set_href(&url);
    a.set_download(file_name);
    a.click();
    let _ = web_sys::Url::revoke_object_url(&url);
    Ok(())
}

fn mm_pair(v: Option<(f64, f64)>) -> String {
    v.map_or_else(|| "—".to_owned(), |(mean, max)| format!("{:.1} mm mean, {:.1} mm max", mean * 1e3, max * 1e3))
}

/// Whether the result is fit to fly on, and if not, why (the core's words).
fn verdict_view(r: &crate::messages::JobResult) -> Html {
    let Some(v) = &r.verdict else {
        return html! { <p id="verdict" class="hint">{"A system config, shown as it is: not judged."}</p> };
    };
    let limits = format!(
        "position σ ≤ {:.0} mm per station, verification samples ≤ {:.0} mm",
        v.limits.max_position_sigma_m * 1e3,
        v.limits.max_verification_error_m * 1e3
    );
    if v.is_usable() {
        html! { <p id="verdict" class="usable">{format!("Fit to fly on ({limits}).")}</p> }
    } else {
        html! {
            <div id="verdict" class="unusable" role="status">
                <p>{format!("Not fit to fly on yet ({limits}):")}</p>
                <ul>{ for v.reasons.iter().map(|x| html! { <li>{x.to_string()}</li> }) }</ul>
            </div>
        }
    }
}

/// Per-base-station result table, the top view, and the download.
#[function_component(ResultTable)]
pub fn result_table(p: &ResultProps) -> Html {
    let Some(shown) = &p.result else { return html! {} };
    let (r, w) = (&shown.result, &shown.worker);
    let status = match r.converged() {
        Some(false) => format!("not converged: {}", r.outcome),
        _ => r.outcome.to_string(),
    };
    let stem = r.file_name.trim_end_matches(".yaml").replace(' ', "-");
    let offer = |yaml: Option<String>, name: String| {
        Callback::from(move |_: MouseEvent| {
            if let Some(y) = &yaml {
                if let Err(e) = download(&name, y, "text/yaml") {
                    web_sys::console::warn_1(&format!("download failed: {e}").into());
                }
            }
        })
    };
    let on_download = offer(r.config_yaml.clone(), format!("{stem}-geometry.yaml"));
    let on_download_alt = offer(
        r.alternative_config_yaml.clone(),
        format!("{stem}-geometry-candidate-{}.yaml", if r.picked_alternative { 1 } else { 2 }),
    );
    // One station: both mirror-image candidates side by side, the shown
    // one checked; picking the other makes it what is drawn and written.
    let candidates = r.alternative.as_ref().map(|alt| {
        let shown_tilt = r.base_stations.iter().flat_map(|b| &b.notes).find_map(|n| match n {
            StationNote::SingleStation { floor_tilt_rad, .. } => Some(*floor_tilt_rad),
            _ => None,
        });
        let describe = |g: &std::collections::BTreeMap<lhgeo_geometry::BsId, lhgeo_geometry::Pose>, tilt: Option<f64>| {
            let at = g.values().next().map(|q| q.translation.vector).map_or_else(String::new, |t| {
                format!("at ({:.2}, {:.2}, {:.2}) m", t.x, t.y, t.z)
            });
            let tilt = tilt.map_or_else(String::new, |t| format!(", reference decks within {:.2}° of the floor", t.to_degrees()));
            format!("{at}{tilt}")
        };
        let (first, second) = if r.picked_alternative {
            (describe(&alt.world_from_bs, Some(alt.floor_tilt_rad)), describe(&r.world_from_bs, shown_tilt))
        } else {
            (describe(&r.world_from_bs, shown_tilt), describe(&alt.world_from_bs, Some(alt.floor_tilt_rad)))
        };
        let pick = |want_alt: bool| {
            let (cb, now) = (p.on_pick_candidate.clone(), r.picked_alternative);
            Callback::from(move |_: Event| {
                if want_alt != now {
                    cb.emit(())
                }
            })
        };
        html! {
            <fieldset id="candidates" data-picked={if r.picked_alternative { "2" } else { "1" }}>
                <legend>{"One station: two mirror-image geometries fit the samples. Which is right? The picked one is drawn (the other dashed), downloaded and written."}</legend>
                <label><input type="radio" name="candidate" id="candidate-1" checked={!r.picked_alternative} onchange={pick(false)} />
                    {format!(" Candidate 1 (the solver's pick) {first}")}</label><br />
                <label><input type="radio" name="candidate" id="candidate-2" checked={r.picked_alternative} onchange={pick(true)} />
                    {format!(" Candidate 2 {second}")}</label>
            </fieldset>
        }
    });
    let weak = r.base_stations.iter().filter(|b| !b.notes.is_empty()).count();
    html! {
        <section class="panel" id="result" data-in-worker={w.in_worker.to_string()} data-job={shown.job.to_string()}
            data-base-stations={r.base_stations.len().to_string()}
            data-converged={r.converged().map_or("none".to_owned(), |c| c.to_string())}
            data-progress-updates={p.progress_updates.to_string()}
            data-usable={r.usable().map_or("none".to_owned(), |u| u.to_string())}>
            <h2>{format!("{} — {status}", r.file_name)}</h2>
            { verdict_view(r) }
            <p class="counts">{format!("{} samples used, {} rejected; {:.0} ms in the {}.", r.samples_used,
                r.samples_rejected, w.elapsed_ms, if w.in_worker { "solver worker" } else { "page" })}
               {" Crossing-beam error: "}{mm_pair(r.crossing_beam_m)}
               {if r.verification_m.is_some() { format!("; verification samples: {}", mm_pair(r.verification_m)) } else { String::new() }}
               {if weak > 0 { format!(". {weak} base station(s) weakly observed — record more samples where they are seen.") } else { String::new() }}
            </p>
            if r.config_yaml.is_some() {
                <p><button id="download-geometry" onclick={on_download}>{"Download geometry (cfclient YAML)"}</button>
                if r.alternative_config_yaml.is_some() {
                    {" "}<button id="download-alternative" onclick={on_download_alt}>{"Download the other candidate"}</button>
                }
                </p>
            }
            { for candidates }
            <super::view3d::View3d result={shown.clone()} suggestions={p.suggestions.clone()} compare={p.compare.clone()}
                teaching={p.teaching.clone()} drone={p.drone} on_move_drone={p.on_move_drone.clone()}
                drone_draggable={p.drone_draggable} />
            <div class="result-grid">
            <table>
                <thead><tr>
                    <th>{"Base station"}</th><th>{"Samples"}</th><th>{"Linked to"}</th>
                    <th>{"x (m)"}</th><th>{"y (m)"}</th><th>{"z (m)"}</th>
                    <th>{"σ position (mm)"}</th><th>{"Residual RMS (µrad)"}</th><th>{"Notes"}</th>
                </tr></thead>
                <tbody>
                { for r.base_stations.iter().map(|b| {
                    let pos = |i: usize| b.position_m.map_or_else(|| "—".to_owned(), |p| format!("{:.3}", p[i]));
                    let class = if b.notes.is_empty() { "" } else { "weak" };
                    html! { <tr class={class}>
                        <td>{station_number(b.id)}</td><td>{b.samples}</td><td>{b.links}</td>
                        <td>{pos(0)}</td><td>{pos(1)}</td><td>{pos(2)}</td>
                        <td>{fmt_opt(b.position_sigma_m, 1e3, 2)}</td>
                        <td>{fmt_opt(b.residual_rms_rad, 1e6, 1)}</td>
                        <td class="notes">{b.notes.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ")}</td>
                    </tr> }
                }) }
                </tbody>
            </table>
            <super::plot::TopView result={shown.clone()} />
            </div>
            <super::insight::Insight result={shown.clone()} />
        </section>
    }
}

/// Props of [`NumberField`].
#[derive(Properties, PartialEq, Clone)]
pub struct NumberFieldProps {
    /// The input's id.
    pub id: AttrValue,
    /// Its label, in front of it.
    pub label: AttrValue,
    /// The value the page holds, as shown when the user is not typing.
    pub value: AttrValue,
    /// The step of the arrows.
    pub step: AttrValue,
    /// The smallest value, if any.
    #[prop_or_default]
    pub min: Option<AttrValue>,
    /// The user changed the value (the number as the browser reads it: NaN
    /// when the text is not one).
    pub on_commit: Callback<f64>,
}

/// A number input that keeps what the user is typing. The page re-renders
/// many times a second while the radio streams, and yew writes a controlled
/// input's value back to the DOM on every render: without the draft, what
/// was typed would be replaced before the field reports a change.
#[function_component(NumberField)]
pub fn number_field(p: &NumberFieldProps) -> Html {
    let draft = use_state(|| None::<String>);
    let oninput = {
        let draft = draft.clone();
        Callback::from(move |e: InputEvent| draft.set(Some(e.target_unchecked_into::<HtmlInputElement>().value())))
    };
    let onchange = {
        let (draft, on_commit) = (draft.clone(), p.on_commit.clone());
        Callback::from(move |e: Event| {
            let v = e.target_unchecked_into::<HtmlInputElement>().value_as_number();
            draft.set(None);
            on_commit.emit(v);
        })
    };
    // Leaving the field without a change shows the page's value again.
    let onblur = {
        let draft = draft.clone();
        Callback::from(move |_: FocusEvent| draft.set(None))
    };
    let value = (*draft).clone().map_or_else(|| p.value.clone(), AttrValue::from);
    html! {
        <label>{p.label.clone()}<input id={p.id.clone()} type="number" step={p.step.clone()} min={p.min.clone()}
            {value} {oninput} {onchange} {onblur} /></label>
    }
}
