//! Teaching mode's controls (a leaf): start, back, forward, leave, and the
//! step's words; the 3D view draws the step (crate::teach::scene).

use yew::prelude::*;

use crate::state::Teaching;
use crate::teach::{caption, title, Step};

/// Props of [`TeachPanel`].
#[derive(Properties, PartialEq)]
pub struct TeachProps {
    pub teaching: Option<Teaching>,
    /// A result is shown (without one the panel is empty).
    pub shown: bool,
    /// The shown result is a solve teaching mode can replay.
    pub can_teach: bool,
    /// The worker is recording the lesson.
    pub busy: bool,
    /// What the user knows each sample by, by session index.
    pub sample_names: Vec<String>,
    pub on_start: Callback<()>,
    /// Steps forward (negative: back).
    pub on_step: Callback<isize>,
    pub on_stop: Callback<()>,
}

fn kind(s: Step) -> &'static str {
    match s {
        Step::Mirror => "mirror",
        Step::Chain(_) => "chain",
        Step::Iteration(_) => "iteration",
        Step::Alignment => "alignment",
    }
}

#[function_component(TeachPanel)]
pub fn teach_panel(p: &TeachProps) -> Html {
    if !p.shown {
        return html! {};
    }
    let body = match &p.teaching {
        None => html! {
            <p>
                <button id="teach-start" onclick={p.on_start.reform(|_: MouseEvent| ())} disabled={!p.can_teach || p.busy}>
                    {if p.busy { "Recording the solve…" } else { "Step through the solve" }}</button>
                {" Replays this solve one step at a time: the mirror ambiguity, the chaining of the stations, \
                   every Levenberg–Marquardt iteration, the alignment."}
            </p>
        },
        Some(t) => {
            let step = t.step();
            let names = p.sample_names.clone();
            let name = move |i: usize| names.get(i).cloned().unwrap_or_else(|| (i + 1).to_string());
            let last = t.steps.len() - 1;
            html! {
                <>
                    <p>
                        <button id="teach-back" onclick={p.on_step.reform(|_: MouseEvent| -1)} disabled={t.at == 0}>{"◀ Back"}</button>
                        {" "}<button id="teach-forward" onclick={p.on_step.reform(|_: MouseEvent| 1)} disabled={t.at >= last}>{"Forward ▶"}</button>
                        {" "}<span id="teach-count">{format!("Step {} of {}", t.at + 1, t.steps.len())}</span>
                        {" "}<button id="teach-stop" onclick={p.on_stop.reform(|_: MouseEvent| ())}>{"Leave teaching mode"}</button>
                    </p>
                    <div id="teach-step" role="status" aria-live="polite" data-kind={kind(step)}>
                        <h3>{title(&t.lesson, step)}</h3>
                        <p>{caption(&t.lesson, step, &name)}</p>
                    </div>
                </>
            }
        }
    };
    html! {
        <section class="panel" id="teach" aria-labelledby="teach-heading">
            <h2 id="teach-heading">{"Teaching mode"}</h2>
            { body }
        </section>
    }
}
