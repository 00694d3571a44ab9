//! Teaching mode: one recorded solve (lhgeo_geometry::lesson) as steps a
//! class walks forward and back — the mirror ambiguity of one sample, the
//! chaining of the stations, every Levenberg–Marquardt iteration, the
//! alignment — each with its words and with what the 3D view draws. Pure;
//! host-tested.
//!
//! Every pose of a lesson is in the shown result's world frame, so a step's
//! scene is the result's scene with its stations moved to where that step
//! had them.

use lhgeo_geometry::describe::station_label;
use lhgeo_geometry::lesson::{IterationKind, Lesson, LmIteration, MirrorResolution};
use lhgeo_geometry::{BsId, Pose, SystemType};
use nalgebra::Point3;

use crate::compare::Comparison;
use crate::view3d::{in_range, station_frustum, Scene};

/// One step of a lesson.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// Both IPPE candidates of the lesson's sample.
    Mirror,
    /// The first `n` stations of the chain placed.
    Chain(usize),
    /// After the lesson's iteration record `i`.
    Iteration(usize),
    /// Raw frame → world frame.
    Alignment,
}

/// The steps of `l`, in the order the solver took them.
pub fn steps(l: &Lesson) -> Vec<Step> {
    let mirror = l.mirror.iter().map(|_| Step::Mirror);
    let chain = (1..=l.chain.len()).map(Step::Chain);
    let iterations = (0..l.iterations.len()).map(Step::Iteration);
    mirror.chain(chain).chain(iterations).chain([Step::Alignment]).collect()
}

/// The step's heading.
pub fn title(l: &Lesson, step: Step) -> String {
    match step {
        Step::Mirror => "1. Two poses per station: the mirror ambiguity".to_owned(),
        Step::Chain(n) => format!("2. Chaining the stations ({n} of {} placed)", l.chain.len()),
        Step::Iteration(i) => match l.iterations.get(i) {
            Some(it) => match it.kind {
                IterationKind::Start => "3. Levenberg–Marquardt: the start".to_owned(),
                IterationKind::End => "3. Levenberg–Marquardt: the end".to_owned(),
                _ => format!("3. Levenberg–Marquardt: iteration {}", it.iteration),
            },
            None => "3. Levenberg–Marquardt".to_owned(),
        },
        Step::Alignment => "4. Alignment and scale".to_owned(),
    }
}

fn mrad(rad: f64) -> String {
    format!("{:.2} mrad", rad * 1e3)
}

/// What the step shows, in words, with its figures.
pub fn caption(l: &Lesson, step: Step, sample_name: &dyn Fn(usize) -> String) -> String {
    match step {
        Step::Mirror => {
            let Some(m) = &l.mirror else { return String::new() };
            let mut t = format!(
                "Sample {} sees {} station(s). A station's sensor angles fit two poses of the flat deck equally \
                 well, mirror images of each other (IPPE finds both; the dashed one is the pose not kept).",
                sample_name(m.session_index),
                m.stations.len()
            );
            for s in &m.stations {
                let (Some(kept), other) =
                    (s.candidates.get(s.chosen), s.candidates.iter().enumerate().find(|(i, _)| *i != s.chosen))
                else {
                    continue;
                };
                t += &format!(" {}: kept pose fits to {}", station_label(s.bs), mrad(kept.reprojection_rms_rad));
                if let Some((_, o)) = other {
                    t += &format!(
                        ", the mirror to {}, {:.2} m away",
                        mrad(o.reprojection_rms_rad),
                        o.distance_to_solution_m
                    );
                }
                t += &match s.resolved_by {
                    MirrorResolution::Consensus { agreeing_samples, linked_samples } => {
                        format!("; decided by {agreeing_samples} of {linked_samples} shared samples agreeing.")
                    }
                    MirrorResolution::SingleSample => {
                        "; only one shared sample: decided by the deck being upright.".to_owned()
                    }
                    MirrorResolution::Unambiguous => "; only one pose fits.".to_owned(),
                    MirrorResolution::NotUsed => "; this observation was not used.".to_owned(),
                };
            }
            t
        }
        Step::Chain(n) => {
            let Some(s) = n.checked_sub(1).and_then(|i| l.chain.get(i)) else { return String::new() };
            match s.from {
                None => format!(
                    "The first station, {}, is placed from the origin sample's deck frame. The others are joined \
                     one by one through the samples they share with a placed station.",
                    station_label(s.bs)
                ),
                Some(from) => format!(
                    "{} is joined to {} through {} shared sample(s), {} of which agree on where it is.",
                    station_label(s.bs),
                    station_label(from),
                    s.shared_samples,
                    s.agreeing_samples
                ),
            }
        }
        Step::Iteration(i) => {
            let Some(it) = l.iterations.get(i) else { return String::new() };
            iteration_caption(it, i.checked_sub(1).and_then(|p| l.iterations.get(p)), l.omitted_iterations)
        }
        Step::Alignment => format!(
            "The solve worked in the origin sample's deck frame (dashed crosses). Alignment turns it by {:.1}°, \
             moves it by {:.2} m and scales it by {:.4}, so that the origin sample is at (0, 0, 0), the x-axis \
             sample on +x and the floor samples at z = 0.",
            l.alignment.rotation_deg,
            nalgebra::Vector3::from(l.alignment.translation).norm(),
            l.alignment.scale
        ),
    }
}

fn iteration_caption(it: &LmIteration, before: Option<&LmIteration>, omitted: usize) -> String {
    match it.kind {
        IterationKind::Start => format!(
            "Levenberg–Marquardt starts from the chained estimate: cost {:.4e} (the sum of squared, robustly \
             weighted angle residuals). Dashed crosses: where the stations end up.",
            it.cost
        ),
        IterationKind::Restart => format!(
            "Round {} starts: outliers were removed or the weights changed, so the cost is measured anew: {:.4e}.",
            it.round + 1,
            it.cost
        ),
        IterationKind::End => {
            let gap =
                if omitted > 0 { format!(" ({omitted} iterations before it are not shown)") } else { String::new() };
            format!("The refinement ended after {} iterations at cost {:.4e}{gap}.", it.iteration, it.cost)
        }
        IterationKind::Step => {
            let change = match before {
                Some(b) if b.cost > 0.0 => format!(" ({:+.1} %)", (it.cost / b.cost - 1.0) * 100.0),
                _ => String::new(),
            };
            let lambda = it.lambda.map_or_else(String::new, |l| format!(", damping λ = {l:.1e}"));
            let step = it.step_max.map_or_else(String::new, |s| format!(", largest step {s:.2e}"));
            let verdict = if it.accepted {
                "accepted: the stations move"
            } else {
                "rejected: the cost would rise, so λ grows and the step shrinks"
            };
            format!("Iteration {}: cost {:.4e}{change}{lambda}{step}; {verdict}.", it.iteration, it.cost)
        }
    }
}

fn place_stations(scene: &mut Scene, system: SystemType, poses: &dyn Fn(BsId) -> Option<Pose>) {
    scene.stations.retain_mut(|m| {
        let Some(q) = poses(m.id) else { return false };
        let t = q.translation.vector;
        let Some(p) = in_range([t.x, t.y, t.z]) else { return false };
        m.position = p;
        m.frustum = Some(station_frustum(&q, system));
        m.uncertainty = None;
        true
    });
}

/// What the 3D view draws for `step`: the result's scene with the stations
/// where that step had them (those not placed yet left out), the mirror
/// poses dashed, and dashed crosses for where the stations end up (while
/// refining) or where the raw frame had them (alignment).
pub fn scene(base: &Scene, l: &Lesson, step: Step, system: SystemType) -> Scene {
    let mut s = base.clone();
    s.other_candidate.clear();
    s.compared = None;
    s.suggestions.clear();
    s.guides.clear();
    s.legend = None;
    let solved: Vec<(BsId, Point3<f64>)> = base.stations.iter().map(|m| (m.id, m.position)).collect();
    match step {
        Step::Mirror => {
            if let Some(m) = &l.mirror {
                s.legend = Some(
                    "Dashed: the mirror pose of each station the lesson's sample sees; lines: the sample's rays to \
                     both poses of each station."
                        .to_owned(),
                );
                let t = m.world_from_cf.translation.vector;
                let deck = in_range([t.x, t.y, t.z]);
                for st in &m.stations {
                    for (i, c) in st.candidates.iter().enumerate() {
                        let t = c.world_from_bs.translation.vector;
                        let Some(p) = in_range([t.x, t.y, t.z]) else { continue };
                        if i != st.chosen {
                            s.other_candidate.push((st.bs, p, Some(station_frustum(&c.world_from_bs, system))));
                        }
                        if let Some(d) = deck {
                            s.guides.push((d, p));
                        }
                    }
                }
            }
        }
        Step::Chain(n) => {
            s.legend = Some("Lines: each placed station joined to the station it was placed from.".to_owned());
            let placed = &l.chain[..n.min(l.chain.len())];
            place_stations(&mut s, system, &|id| placed.iter().find(|c| c.bs == id).map(|c| c.world_from_bs));
            for c in placed {
                let (Some(a), Some(b)) = (c.from.and_then(|f| s.position_of(f)), s.position_of(c.bs)) else { continue };
                s.guides.push((a, b));
            }
        }
        Step::Iteration(i) => {
            if let Some(it) = l.iterations.get(i) {
                place_stations(&mut s, system, &|id| it.world_from_bs.get(&id).copied());
                s.compared = Some(("where the stations end up".to_owned(), solved));
            }
        }
        Step::Alignment => {
            let raw = Comparison { name: "the raw frame".to_owned(), world_from_bs: l.alignment.raw_from_bs.clone() };
            s = s.with_comparison(&raw);
        }
    }
    // the box holds every step's stations, so that a Home view stays put
    // from step to step
    let lesson_points = lesson_poses(l).filter_map(|q| {
        let t = q.translation.vector;
        in_range([t.x, t.y, t.z])
    });
    for p in lesson_points {
        s.min = s.min.inf(&p);
        s.max = s.max.sup(&p);
    }
    s
}

/// Every station pose any step of `l` draws.
fn lesson_poses(l: &Lesson) -> impl Iterator<Item = &Pose> {
    let mirror =
        l.mirror.iter().flat_map(|m| m.stations.iter().flat_map(|s| s.candidates.iter().map(|c| &c.world_from_bs)));
    let chain = l.chain.iter().map(|c| &c.world_from_bs);
    let iterations = l.iterations.iter().flat_map(|i| i.world_from_bs.values());
    mirror.chain(chain).chain(iterations).chain(l.alignment.raw_from_bs.values())
}
