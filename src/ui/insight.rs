//! The insight plots of a result (a leaf): the crossing-beam error
//! histogram with cfclient's 10 mm line, the residual per base station, the
//! solver's cost per iteration and the room's coverage. Plain SVG; what
//! they show is computed in `crate::insight`.

use std::rc::Rc;

use lhgeo_geometry::describe::station_number;
use lhgeo_geometry::SystemType;
use yew::prelude::*;

use crate::insight::{beam_histogram, coverage, BEAM_LIMIT_M, DECK_MAX_STATIONS};
use crate::state::Shown;

const W: f64 = 320.0;
const H: f64 = 170.0;
// Left, right, top and bottom margins of a plot, px.
const L: f64 = 46.0;
const R: f64 = 8.0;
const T: f64 = 8.0;
const B: f64 = 26.0;
/// The slice of the room the coverage map shows, m above the floor.
const COVERAGE_HEIGHT_M: f64 = 1.0;

#[derive(Properties, PartialEq)]
pub struct InsightProps {
    pub result: Rc<Shown>,
}

fn px(v: f64) -> String {
    format!("{v:.1}")
}

/// Axis frame with tick labels at the ends of both axes.
fn frame(y_top: &str, y_bottom: &str, x_left: &str, x_right: &str, x_label: &str) -> Html {
    html! {
        <>
            <line class="axis" x1={px(L)} y1={px(H - B)} x2={px(W - R)} y2={px(H - B)} />
            <line class="axis" x1={px(L)} y1={px(T)} x2={px(L)} y2={px(H - B)} />
            <text class="tick" x={px(L - 4.0)} y={px(T + 8.0)} text-anchor="end">{y_top.to_owned()}</text>
            <text class="tick" x={px(L - 4.0)} y={px(H - B)} text-anchor="end">{y_bottom.to_owned()}</text>
            <text class="tick" x={px(L)} y={px(H - B + 12.0)} text-anchor="middle">{x_left.to_owned()}</text>
            <text class="tick" x={px(W - R)} y={px(H - B + 12.0)} text-anchor="end">{x_right.to_owned()}</text>
            <text class="tick" x={px((L + W - R) / 2.0)} y={px(H - 2.0)} text-anchor="middle">{x_label.to_owned()}</text>
        </>
    }
}

fn histogram(shown: &Shown) -> Option<Html> {
    let h = beam_histogram(&shown.result)?;
    let top = *h.counts.iter().max()? as f64;
    let n = h.counts.len() as f64;
    let (pw, ph) = (W - L - R, H - T - B);
    let bars: Html = h
        .counts
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let x = L + pw * i as f64 / n;
            let bh = ph * c as f64 / top.max(1.0);
            let bad = (i as f64 + 1.0) * h.bin_mm > BEAM_LIMIT_M * 1e3 + 1e-9;
            html! { <rect class={classes!("bar", bad.then_some("bad"))} x={px(x + 0.5)} y={px(H - B - bh)}
            width={px((pw / n - 1.0).max(0.5))} height={px(bh)} /> }
        })
        .collect();
    let x_limit = L + pw * (BEAM_LIMIT_M * 1e3) / (h.bin_mm * n);
    let label = format!(
        "Crossing-beam error histogram: {} samples, {} at or above {:.0} mm",
        h.total,
        h.over_limit,
        BEAM_LIMIT_M * 1e3
    );
    Some(html! {
        <figure>
            <svg id="beam-histogram" viewBox={format!("0 0 {W} {H}")} role="img" aria-label={label}
                data-bins={h.counts.len().to_string()} data-total={h.total.to_string()} data-over-limit={h.over_limit.to_string()}>
                {bars}
                <line class="limit" x1={px(x_limit)} x2={px(x_limit)} y1={px(T)} y2={px(H - B)} />
                {frame(&format!("{top:.0}"), "0", "0", &format!("{:.0}", h.bin_mm * n), "crossing-beam error, mm")}
            </svg>
            <figcaption>{format!("Samples per {} mm of crossing-beam error; the red line is cfclient's {:.0} mm. {} of {} samples at or above it{}.",
                h.bin_mm, BEAM_LIMIT_M * 1e3, h.over_limit, h.total,
                if h.counts.last().is_some_and(|c| *c > 0) { " (the last bar holds everything larger)" } else { "" })}</figcaption>
        </figure>
    })
}

fn residual_bars(shown: &Shown) -> Option<Html> {
    let rows: Vec<_> = shown
        .result
        .base_stations
        .iter()
        .filter_map(|b| Some((b, b.residual_rms_rad.filter(|v| v.is_finite())?)))
        .collect();
    if rows.is_empty() {
        return None;
    }
    let top = rows.iter().map(|(_, v)| *v).fold(0.0, f64::max).max(1e-9) * 1e6;
    let n = rows.len() as f64;
    let (pw, ph) = (W - L - R, H - T - B);
    let bars: Html = rows
        .iter()
        .enumerate()
        .map(|(i, (b, v))| {
            let x = L + pw * i as f64 / n;
            let bh = ph * v * 1e6 / top;
            let weak = !b.notes.is_empty();
            html! {
                <g data-station={station_number(b.id).to_string()}>
                    <rect class={classes!("bar", weak.then_some("weak"))} x={px(x + 1.0)} y={px(H - B - bh)}
                        width={px((pw / n - 2.0).max(0.5))} height={px(bh)}>
                        <title>{format!("BS {}: {:.1} µrad", station_number(b.id), v * 1e6)}</title>
                    </rect>
                    <text class="tick" x={px(x + pw / n / 2.0)} y={px(H - B + 12.0)} text-anchor="middle">{station_number(b.id)}</text>
                </g>
            }
        })
        .collect();
    let worst = rows.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map(|(b, v)| (station_number(b.id), v * 1e6));
    let label = format!("Residual RMS per base station, {} stations", rows.len());
    Some(html! {
        <figure>
            <svg id="station-residuals" viewBox={format!("0 0 {W} {H}")} role="img" aria-label={label} data-bars={rows.len().to_string()}>
                {bars}
                <line class="axis" x1={px(L)} y1={px(H - B)} x2={px(W - R)} y2={px(H - B)} />
                <line class="axis" x1={px(L)} y1={px(T)} x2={px(L)} y2={px(H - B)} />
                <text class="tick" x={px(L - 4.0)} y={px(T + 8.0)} text-anchor="end">{format!("{top:.0}")}</text>
                <text class="tick" x={px(L - 4.0)} y={px(H - B)} text-anchor="end">{"0"}</text>
            </svg>
            <figcaption>{format!("Angle residual RMS per base station, µrad (orange: weakly observed){}.",
                worst.map_or(String::new(), |(n, v)| format!("; largest BS {n}, {v:.0} µrad")))}</figcaption>
        </figure>
    })
}

fn cost_trace(shown: &Shown) -> Option<Html> {
    let t: Vec<_> = shown.result.cost_trace.iter().filter(|p| p.cost.is_finite() && p.cost > 0.0).collect();
    if t.len() < 2 {
        return None;
    }
    let (lo, hi) = t.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.cost.log10()), b.max(p.cost.log10())));
    // a warm re-solve changes the cost by a few per cent: keep that visible
    let pad = (0.05 - (hi - lo) / 2.0).max(0.0) + 0.02;
    let (lo, hi) = (lo - pad, hi + pad);
    let last = t.last().map_or(1, |p| p.iteration).max(1) as f64;
    let (pw, ph) = (W - L - R, H - T - B);
    let xy = |i: u32, c: f64| (L + pw * i as f64 / last, H - B - ph * (c.log10() - lo) / (hi - lo));
    let rounds = t.last().map_or(0, |p| p.round) + 1;
    // one polyline per robust round: the cost is re-weighted between rounds
    let lines: Html = (0..rounds)
        .map(|k| {
            let pts: Vec<String> = t
                .iter()
                .filter(|p| p.round == k)
                .map(|p| xy(p.iteration, p.cost))
                .map(|(x, y)| format!("{x:.1},{y:.1}"))
                .collect();
            html! { <polyline class={format!("cost round-{}", k % 4)} points={pts.join(" ")} /> }
        })
        .collect();
    let dots: Html = t
        .iter()
        .map(|p| {
            let (x, y) = xy(p.iteration, p.cost);
            html! { <circle class={format!("cost round-{}", p.round % 4)} cx={px(x)} cy={px(y)} r="2.5" /> }
        })
        .collect();
    let label = format!("Solver cost per iteration: {} iterations, {} robust rounds", t.len(), rounds);
    Some(html! {
        <figure>
            <svg id="cost-trace" viewBox={format!("0 0 {W} {H}")} role="img" aria-label={label} data-points={t.len().to_string()}>
                {lines}{dots}
                {frame(&format!("{:.1e}", 10f64.powf(hi)), &format!("{:.1e}", 10f64.powf(lo)), "0", &format!("{last:.0}"), "LM iteration")}
            </svg>
            <figcaption>{format!("The solver's cost after each iteration (log scale), {rounds} robust round(s): outliers are re-weighted between rounds, so the cost may jump there.")}</figcaption>
        </figure>
    })
}

fn coverage_map(shown: &Shown) -> Option<Html> {
    let c = coverage(&shown.result, COVERAGE_HEIGHT_M)?;
    let side = ((W - 2.0) / c.nx as f64).min((H - 2.0) / c.ny as f64);
    let (ox, oy) = ((W - side * c.nx as f64) / 2.0, (H - side * c.ny as f64) / 2.0);
    // One path per count, a rectangle per run of equal cells along a row:
    // a handful of elements instead of one per cell (over a thousand, each
    // with four formatted numbers), which made drawing a result stall the
    // page.
    let mut runs: Vec<String> = vec![String::new(); DECK_MAX_STATIONS + 1];
    let mut cells_of = [0usize; DECK_MAX_STATIONS + 1];
    for iy in 0..c.ny {
        // world +Y points up the picture, as in the top view
        let y = oy + (c.ny - 1 - iy) as f64 * side;
        let mut ix = 0;
        while ix < c.nx {
            let n = (c.at(ix, iy) as usize).min(DECK_MAX_STATIONS);
            let start = ix;
            while ix < c.nx && (c.at(ix, iy) as usize).min(DECK_MAX_STATIONS) == n {
                ix += 1;
            }
            cells_of[n] += ix - start;
            // 0.3 px of overlap hides the seams between neighbours
            let (w, h) = (px((ix - start) as f64 * side + 0.3), px(side + 0.3));
            runs[n].push_str(&format!("M{}{}h{w}v{h}h-{w}z", px(ox + start as f64 * side), px(y)));
        }
    }
    let cells: Html = runs
        .into_iter()
        .enumerate()
        .filter(|(_, d)| !d.is_empty())
        .map(|(n, d)| html! { <path class={format!("cover-{n}")} d={d} data-cells={cells_of[n].to_string()} /> })
        .collect();
    let two = c.share_seen_by(2) * 100.0;
    let fov = match shown.result.system_type {
        SystemType::Lh1 => "120°×120°",
        _ => "150°×110°",
    };
    let label = format!(
        "Room coverage at {COVERAGE_HEIGHT_M:.1} m: {two:.0} % of the area is seen by at least 2 base stations"
    );
    Some(html! {
        <figure>
            <svg id="coverage" viewBox={format!("0 0 {W} {H}")} role="img" aria-label={label} shape-rendering="crispEdges"
                data-cells={c.counts.len().to_string()} data-share-two={format!("{two:.1}")}>
                {cells}
            </svg>
            <figcaption>
                <span class="legend" aria-hidden="true">{ for (0..=DECK_MAX_STATIONS).map(|n| html! {
                    <span><span class={format!("swatch cover-{n}")}></span>{if n == DECK_MAX_STATIONS { format!(" {n}+") } else { format!(" {n}") }}</span>
                }) }</span>
                {format!("Base stations that see each {:.2} m cell at {COVERAGE_HEIGHT_M:.1} m height, over the area the stations span (field of view {fov}; range not modelled); the deck uses at most {DECK_MAX_STATIONS} at a time, crossing beams need 2. {two:.0} % of the area sees at least 2.", c.cell_m)}
            </figcaption>
        </figure>
    })
}

/// The four plots, each shown when the result has what it needs.
#[function_component(Insight)]
pub fn insight(p: &InsightProps) -> Html {
    let Some(shown) = super::hooks::use_next_task(&p.result) else { return html! {} };
    let shown = &shown;
    let figures: Vec<Html> = [histogram(shown), residual_bars(shown), cost_trace(shown), coverage_map(shown)]
        .into_iter()
        .flatten()
        .collect();
    if figures.is_empty() {
        return html! {};
    }
    html! {
        <section id="insight" aria-label="Insight plots">
            <h3>{"Insight"}</h3>
            <div class="insight-grid">{ for figures }</div>
        </section>
    }
}
