//! Teaching mode's controls (a leaf): start, back, forward, leave, and the
//! step's words; the 3D view draws the step (crate::teach::scene).

use yew::prelude::*;

use std::rc::Rc;

use crate::messages::Outcome;
use crate::state::{Shown, Teaching};
use crate::teach::{caption, title, Step};

/// Props of [`TeachPanel`].
#[derive(Properties, PartialEq)]
pub struct TeachProps {
    pub teaching: Option<Teaching>,
    /// The shown result (without one the panel is empty); teaching mode
    /// replays it when it is a solve.
    pub shown: Option<Rc<Shown>>,
    /// The worker is recording the lesson.
    pub busy: bool,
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
    let Some(shown) = p.shown.clone() else { return html! {} };
    let can_teach = matches!(shown.result.outcome, Outcome::Solved { .. });
    let body = match &p.teaching {
        None => html! {
            <p>
                <button id="teach-start" onclick={p.on_start.reform(|_: MouseEvent| ())} disabled={!can_teach || p.busy}>
                    {if p.busy { "Recording the solve…" } else { "Step through the solve" }}</button>
                {" Replays this solve one step at a time: the mirror ambiguity, the chaining of the stations, \
                   every Levenberg–Marquardt iteration, the alignment."}
            </p>
        },
        Some(t) => {
            let step = t.step();
            let name = move |i: usize| shown.result.sample_name(i);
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
