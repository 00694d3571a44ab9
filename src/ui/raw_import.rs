//! The raw-import step: the files of a raw LH2 recording with the role
//! guessed from each name, for the user to confirm or change, what is still
//! missing, and "Solve these files" / "Cancel". Data and callbacks only; the
//! state is [`crate::state::RawImport`].

use yew::prelude::*;

use crate::state::raw_import::{FileContent, RawImport, RawImportAction, RawRole};

#[derive(Properties, PartialEq)]
pub struct RawImportProps {
    pub import: RawImport,
    pub on_action: Callback<RawImportAction>,
    /// Files picked with "Add files…", read (or a read failure).
    pub on_error: Callback<String>,
}

fn size(bytes: usize) -> String {
    if bytes >= 1_000_000 {
        format!("{:.1} MB", bytes as f64 / 1e6)
    } else {
        format!("{} kB", bytes.div_ceil(1000))
    }
}

fn content_label(c: FileContent) -> &'static str {
    match c {
        FileContent::RawRecording => "raw LH2 recording",
        FileContent::SystemConfig => "system config YAML",
        FileContent::Other => "neither (not used)",
    }
}

#[function_component(RawImportPanel)]
pub fn raw_import_panel(p: &RawImportProps) -> Html {
    let import = &p.import;
    let problems = import.problems();
    let rows = import.files.iter().enumerate().map(|(index, f)| {
        let id = format!("raw-role-{index}");
        let onchange = p.on_action.reform(move |e: Event| {
            let select: web_sys::HtmlSelectElement = e.target_unchecked_into();
            RawImportAction::SetRole { index, role: RawRole::from_key(&select.value()) }
        });
        let options = RawRole::ALL.into_iter().filter(|r| r.fits(f.content)).map(|r| {
            html! { <option value={r.key()} selected={f.role == Some(r)}>{r.to_string()}</option> }
        });
        let guess = match (f.guessed, f.role) {
            (Some(g), Some(r)) if g == r => "from the file name",
            (None, None) => "the name does not say: choose",
            (_, None) => "choose",
            _ => "",
        };
        html! {
            <tr data-file={f.name.clone()}>
                <td><label for={id.clone()}>{&f.name}</label></td>
                <td>{format!("{}, {}", content_label(f.content), size(f.bytes.0.len()))}</td>
                <td>
                    <select id={id} {onchange} aria-invalid={f.role.is_none().then_some("true")}>
                        if f.role.is_none() {
                            <option value="" selected=true disabled=true>{"— choose —"}</option>
                        }
                        { for options }
                    </select>
                    {" "}<span class="hint">{guess}</span>
                </td>
            </tr>
        }
    });
    let calibration = match import.calibration() {
        Some(c) => html! { <p id="raw-calibration">{"Calibration: "}<strong>{&c.name}</strong></p> },
        None => html! {},
    };
    let on_add = {
        let (on_action, on_error) = (p.on_action.clone(), p.on_error.clone());
        Callback::from(move |e: Event| {
            let input: web_sys::HtmlInputElement = e.target_unchecked_into();
            let on_files = on_action.reform(|files: Vec<(String, Vec<u8>)>| {
                RawImportAction::Add(files.into_iter().map(|(n, b)| (n, std::rc::Rc::new(b))).collect())
            });
            super::components::emit_files(super::components::files_of(input.files()), on_files, on_error.clone());
            input.set_value("");
        })
    };
    let on_solve = p.on_action.reform(|_: MouseEvent| RawImportAction::Solve);
    let on_cancel = p.on_action.reform(|_: MouseEvent| RawImportAction::Cancel);
    html! {
        <section class="panel" id="raw-import" aria-labelledby="raw-import-title">
            <h2 id="raw-import-title">{"Raw LH2 recording: confirm the roles"}</h2>
            <p class="hint">{"Each file's role is guessed from its name (what lhgeo import-raw takes as --origin, \
                --x-axis, --xy-plane, --space, --verification and --calib). Check them, change any that is wrong, \
                then solve."}</p>
            <table id="raw-files">
                <thead><tr><th scope="col">{"File"}</th><th scope="col">{"Content"}</th><th scope="col">{"Role"}</th></tr></thead>
                <tbody>{ for rows }</tbody>
            </table>
            {calibration}
            if !problems.is_empty() {
                <div id="raw-problems" role="status">
                    <p>{"Before these files can be solved:"}</p>
                    <ul>{ for problems.iter().map(|x| html! { <li>{x.to_string()}</li> }) }</ul>
                </div>
            }
            <p>
                <label class="button">
                    {"Add files…"}
                    <input id="raw-add" type="file" multiple=true accept=".txt,.yaml,.yml" onchange={on_add} />
                </label>
                {" "}
                <button id="raw-solve" onclick={on_solve} disabled={!problems.is_empty()}>{"Solve these files"}</button>
                {" "}
                <button id="raw-cancel" onclick={on_cancel}>{"Cancel"}</button>
            </p>
        </section>
    }
}

#[derive(Properties, PartialEq)]
pub struct RawNotesProps {
    pub notes: Vec<crate::messages::RawFileNote>,
}

/// What the import found in each file of the shown result's raw recording
/// (the lines `lhgeo import-raw` prints), so that unused lines and
/// uncalibrated stations are seen, not silently dropped.
#[function_component(RawNotes)]
pub fn raw_notes(p: &RawNotesProps) -> Html {
    let warnings = p.notes.iter().filter(|n| n.has_warning()).count();
    html! {
        <section class="panel" id="raw-notes" aria-labelledby="raw-notes-title">
            <h2 id="raw-notes-title">{"Imported from the raw recording"}</h2>
            if warnings > 0 {
                <p role="status">{format!("{warnings} file(s) had lines that were not used: see below.")}</p>
            }
            <ul>
                { for p.notes.iter().map(|n| html! {
                    <li data-warning={n.has_warning().to_string()}>
                        {format!("{} — {n}", crate::state::raw_import::RawRole::Sample(n.role))}
                    </li>
                }) }
            </ul>
        </section>
    }
}
