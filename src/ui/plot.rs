//! A top view (x–y plane, metres) of the solved geometry: base stations with
//! the direction they face, the samples that were used, and the room axes.
//! Plain SVG: no canvas, no JavaScript.

use std::rc::Rc;

use lhgeo_geometry::describe::{station_label, station_number};
use lhgeo_geometry::SampleRole;
use yew::prelude::*;

use crate::state::Shown;
use crate::view3d::{grid_lines, in_range, ROOM_BOUND_M};

const W: f64 = 640.0;
const H: f64 = 420.0;
const PAD: f64 = 36.0;

#[derive(Properties, PartialEq)]
pub struct TopViewProps {
    pub result: Rc<Shown>,
}

fn role_class(role: SampleRole) -> &'static str {
    match role {
        SampleRole::Origin => "s-origin",
        SampleRole::XAxis => "s-xaxis",
        SampleRole::XyPlane => "s-xy",
        SampleRole::Space => "s-space",
        SampleRole::Verification => "s-verif",
    }
}

/// Top view of base stations and samples.
#[function_component(TopView)]
pub fn top_view(p: &TopViewProps) -> Html {
    let Some(shown) = super::hooks::use_next_task(&p.result) else { return html! {} };
    let r = &shown.result;
    // Only what `in_range` accepts sets the bounds: one absurd position
    // (1e300 m, NaN) would otherwise ask for a grid line per metre of it.
    let used: Vec<(SampleRole, [f64; 3])> =
        r.samples.iter().filter_map(|s| Some((s.role, s.position_m.filter(|q| in_range(*q).is_some())?))).collect();
    let bs: Vec<_> = r.base_stations.iter().filter_map(|b| b.position_m.map(|q| (b, q))).collect();
    if bs.is_empty() {
        return html! {};
    }
    let out_of_range: Vec<String> =
        bs.iter().filter(|(_, q)| in_range(*q).is_none()).map(|(b, _)| station_label(b.id)).collect();
    let bs: Vec<_> = bs.into_iter().filter(|(_, q)| in_range(*q).is_some()).collect();
    // Bounds over everything drawn, with the origin always in view.
    let xs = bs.iter().map(|(_, q)| q[0]).chain(used.iter().map(|s| s.1[0])).chain([0.0]);
    let ys = bs.iter().map(|(_, q)| q[1]).chain(used.iter().map(|s| s.1[1])).chain([0.0]);
    let (x0, x1) = xs.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let (y0, y1) = ys.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let scale = ((W - 2.0 * PAD) / (x1 - x0).max(1.0)).min((H - 2.0 * PAD) / (y1 - y0).max(1.0));
    // World +X points right, +Y up (a map seen from above).
    let sx = |x: f64| PAD + (x - x0) * scale + ((W - 2.0 * PAD) - (x1 - x0) * scale) / 2.0;
    let sy = |y: f64| H - PAD - (y - y0) * scale - ((H - 2.0 * PAD) - (y1 - y0) * scale) / 2.0;
    let (step, gxs) = grid_lines(x0, x1);
    let (step_y, gys) = grid_lines(y0, y1);
    let step = step.max(step_y);
    let grid: Html = {
        let mut lines = vec![];
        for gx in gxs.iter().filter(|g| (*g / step).round() * step == **g) {
            let x = sx(*gx);
            lines.push(html! { <line class="grid" x1={x.to_string()} x2={x.to_string()} y1="0" y2={H.to_string()} /> });
        }
        for gy in gys.iter().filter(|g| (*g / step).round() * step == **g) {
            let y = sy(*gy);
            lines.push(html! { <line class="grid" y1={y.to_string()} y2={y.to_string()} x1="0" x2={W.to_string()} /> });
        }
        lines.into_iter().collect()
    };
    let (ox, oy) = (sx(0.0), sy(0.0));
    // One path per role, a zero-length round-capped segment per sample: a
    // few elements instead of one circle each, which kept thousands of
    // nodes in the page and made drawing a result slow.
    let samples: Html =
        [SampleRole::Space, SampleRole::XyPlane, SampleRole::Verification, SampleRole::XAxis, SampleRole::Origin]
            .into_iter()
            .filter_map(|role| {
                let d: String = used
                    .iter()
                    .filter(|(r, _)| *r == role)
                    .map(|(_, q)| format!("M{:.1} {:.1}h0", sx(q[0]), sy(q[1])))
                    .collect();
                (!d.is_empty()).then(|| html! { <path class={classes!("samples", role_class(role))} d={d} /> })
            })
            .collect();
    let stations: Html = bs
        .iter()
        .map(|(b, q)| {
            let (cx, cy) = (sx(q[0]), sy(q[1]));
            let arrow = b.facing.map(|f| {
                let n = (f[0] * f[0] + f[1] * f[1]).sqrt().max(1e-9);
                let (dx, dy) = (f[0] / n * 22.0, -f[1] / n * 22.0);
                html! { <line class="facing" x1={cx.to_string()} y1={cy.to_string()}
                    x2={(cx + dx).to_string()} y2={(cy + dy).to_string()} /> }
            });
            let class = if b.notes.is_empty() { "bs" } else { "bs weak" };
            html! {
                <g class={class}>
                    { for arrow }
                    <circle cx={cx.to_string()} cy={cy.to_string()} r="9" />
                    <text x={cx.to_string()} y={(cy + 4.0).to_string()} text-anchor="middle">{station_number(b.id)}</text>
                    <title>{format!("Base station {} at ({:.2}, {:.2}, {:.2}) m{}", station_number(b.id), q[0], q[1], q[2],
                        if b.notes.is_empty() { String::new() } else { format!(" — {}", b.notes.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ")) })}</title>
                </g>
            }
        })
        .collect();
    html! {
        <figure class="topview">
            <svg id="topview" viewBox={format!("0 0 {W} {H}")} role="img"
                aria-label="Top view of the base stations and samples">
                {grid}
                <line class="axis-x" x1={ox.to_string()} y1={oy.to_string()} x2={(ox + scale).to_string()} y2={oy.to_string()} />
                <line class="axis-y" x1={ox.to_string()} y1={oy.to_string()} x2={ox.to_string()} y2={(oy - scale).to_string()} />
                {samples}
                {stations}
            </svg>
            <figcaption>{format!("Seen from above; grid {step} m.")}{" Red: +X (1 m), green: +Y. Dots: samples (origin black, x-axis red, floor green). Numbers: base stations, the line shows where each faces; orange = weakly observed."}
                if !out_of_range.is_empty() {
                    <span class="out-of-range">{format!(" Out of range (non-finite or farther than {ROOM_BOUND_M:.0} m, not drawn): {}.", out_of_range.join(", "))}</span>
                }
            </figcaption>
        </figure>
    }
}
