//! Compare the shown geometry with another (a leaf): the Crazyflie's, or a
//! cfclient system config file; a table of per-station deltas. The 3D view
//! draws the other geometry beside the shown one.

use std::rc::Rc;

use lhgeo_geometry::describe::station_number;
use wasm_bindgen_futures::spawn_local;
use web_sys::HtmlInputElement;
use yew::prelude::*;

use crate::compare::{compare, largest_move_m, Comparison, StationDelta};
use crate::state::Shown;

/// Props of [`ComparePanel`].
#[derive(Properties, PartialEq)]
pub struct CompareProps {
    pub shown: Rc<Shown>,
    pub compare: Option<Rc<Comparison>>,
    /// A Crazyflie is connected and holds a valid geometry in some slot.
    pub drone_has_geometry: bool,
    pub on_drone: Callback<()>,
    /// A file was picked: its name and bytes.
    pub on_file: Callback<(String, Rc<Vec<u8>>)>,
    pub on_stop: Callback<()>,
    /// Reading the picked file failed.
    pub on_error: Callback<String>,
}

#[function_component(ComparePanel)]
pub fn compare_panel(p: &CompareProps) -> Html {
    let on_pick = {
        let (on_file, on_error) = (p.on_file.clone(), p.on_error.clone());
        Callback::from(move |e: Event| {
            let input: HtmlInputElement = e.target_unchecked_into();
            let Some(file) = input.files().and_then(|f| f.get(0)) else { return };
            input.set_value("");
            let (on_file, on_error) = (on_file.clone(), on_error.clone());
            spawn_local(async move {
                match super::components::read_file(&file).await {
                    Ok(bytes) => on_file.emit((file.name(), Rc::new(bytes))),
                    Err(e) => on_error.emit(format!("{}: could not be read ({e})", file.name())),
                }
            });
        })
    };
    let table = p.compare.as_ref().map(|c| {
        let deltas = compare(&p.shown.result.world_from_bs, &c.world_from_bs);
        let rows = deltas.iter().map(|(id, d)| {
            let (pos, rot, class) = match d {
                StationDelta::Both { position_m, rotation_rad } => {
                    (format!("{:.1}", position_m * 1e3), format!("{:.2}", rotation_rad.to_degrees()), "both")
                }
                StationDelta::OnlyShown => ("only in the result".to_owned(), String::new(), "only-shown"),
                StationDelta::OnlyCompared => (format!("only in {}", c.name), String::new(), "only-compared"),
            };
            html! { <tr data-bs={id.to_string()} class={class}><td>{station_number(*id)}</td><td>{pos}</td><td>{rot}</td></tr> }
        });
        let summary = largest_move_m(&deltas).map_or_else(
            || "No station is in both.".to_owned(),
            |m| format!("Largest position change: {:.1} mm.", m * 1e3),
        );
        html! {
            <>
                <p id="compare-summary">{format!("{} against {}: ", p.shown.result.file_name, c.name)}{summary}</p>
                <table id="compare-table" aria-label={format!("Change of each base station from {} to the result", c.name)}>
                    <thead><tr><th>{"Base station"}</th><th>{"Position change (mm)"}</th><th>{"Rotation change (°)"}</th></tr></thead>
                    <tbody>{for rows}</tbody>
                </table>
            </>
        }
    });
    html! {
        <section class="panel" id="compare" aria-labelledby="compare-heading">
            <h2 id="compare-heading">{"Compare"}</h2>
            <p>
                <button id="compare-drone" onclick={p.on_drone.reform(|_: MouseEvent| ())} disabled={!p.drone_has_geometry}
                    title={if p.drone_has_geometry { "What the connected Crazyflie holds now" } else { "Connect a Crazyflie that holds a geometry" }}>
                    {"Compare with the Crazyflie's geometry"}</button>
                {" "}<label for="compare-file">{"or with a system config file: "}</label>
                <input id="compare-file" type="file" accept=".yaml,.yml" onchange={on_pick} />
                if p.compare.is_some() {
                    {" "}<button id="compare-stop" onclick={p.on_stop.reform(|_: MouseEvent| ())}>{"Stop comparing"}</button>
                }
            </p>
            { for table }
        </section>
    }
}
