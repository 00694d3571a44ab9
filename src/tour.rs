//! The classroom's guided tour: a whole capture walked through by the page
//! itself — it moves the simulated drone to each place, says why a sample is
//! taken there, and takes it — so a class sees every step of a calibration
//! before doing one by hand. Pure: the script and when to go on; the UI's
//! hook moves the drone and presses the buttons.

use std::collections::BTreeMap;
use std::f64::consts::TAU;

use lhgeo_capture::{CalibrationDoc, SampleId};
use lhgeo_geometry::describe::station_label;
use lhgeo_geometry::{BsId, Pose, SampleRole};

/// One stop of the tour.
#[derive(Clone, Debug, PartialEq)]
pub struct TourStop {
    /// Where the drone goes: x, y, z (m, room frame) and yaw (°).
    pub at: [f64; 4],
    /// The sample taken there.
    pub role: SampleRole,
    /// What the class is told.
    pub why: String,
}

/// How far in from a station, towards the room's middle, its space samples
/// are: 0.65 of the way out keeps them inside the room and in every nearby
/// station's field of view, and near enough that the station is among the
/// 4 the deck receives at once (the strongest light: the nearest).
const OUT: f64 = 0.65;
/// Heights of the space samples, m, in turn: a station seen from several
/// heights is placed in depth as well as in angle.
const HEIGHTS: [f64; 3] = [0.6, 1.1, 1.6];
/// Space samples a tour takes at least: a small room gets an inner ring.
const MIN_SPACE: usize = 12;
/// The smallest room a tour assumes, and the room of no known stations:
/// stations 1.2 m out from their middle.
const DEFAULT_RADIUS_M: f64 = 1.2;

/// The tour of the room with `stations` (its truth, room frame), in order:
/// the frame (origin, x-axis at the default 1 m, floor), then space samples
/// spread with the stations — an inner ring in a small room, then around the
/// room near each station and between each two neighbours, so every station
/// is seen from several places and neighbours share samples even when the
/// deck receives only 4 at once — then one verification sample the solve
/// does not use. No stations: a small room around the origin.
pub fn stops(stations: &BTreeMap<BsId, Pose>) -> Vec<TourStop> {
    let stop = |at: [f64; 4], role, why: &str| TourStop { at, role, why: why.to_owned() };
    let mut v = vec![
        stop(
            [0.0, 0.0, 0.0, 0.0],
            SampleRole::Origin,
            "The origin: the drone on the floor where the room's (0, 0, 0) shall be, pointing along +x.",
        ),
        stop(
            [1.0, 0.0, 0.0, 0.0],
            SampleRole::XAxis,
            "The x-axis: 1 m along +x from the origin. It fixes the direction of x and the scale.",
        ),
    ];
    let room = Room::of(stations);
    // the floor samples fix the rotation about the x axis: the farther out,
    // the better, as far as half-way to the stations
    let floor = (0.5 * room.radius).clamp(0.95, 3.0);
    let (a, b) = (polar(60f64.to_radians(), floor), polar(225f64.to_radians(), floor));
    v.push(stop(
        [a[0], a[1], 0.0, 0.0],
        SampleRole::XyPlane,
        "A floor sample: with the origin and the x-axis it fixes the floor plane.",
    ));
    v.push(stop(
        [b[0], b[1], 0.0, 0.0],
        SampleRole::XyPlane,
        "A second floor sample, away from the others: the floor's tilt is known better.",
    ));
    let mut space: Vec<([f64; 2], String)> = Vec::new();
    let inner = MIN_SPACE.saturating_sub(2 * room.around.len());
    for k in 0..inner {
        space.push((
            room.at(TAU * k as f64 / inner as f64, 0.35 * room.radius),
            "Nearer the middle: more links, and the solver re-solves after every one.".to_owned(),
        ));
    }
    // around the room in the stations' order of angle, so the drone walks a ring
    let n = room.around.len();
    for (k, &(id, angle, radius)) in room.around.iter().enumerate() {
        space.push((
            room.at(angle, OUT * radius),
            format!(
                "Near {}: there it is among the 4 stations the drone receives at once, seen with its neighbours.",
                station_label(id)
            ),
        ));
        if n < 2 {
            continue;
        }
        let (next, next_angle, next_radius) = room.around[(k + 1) % n];
        let mut gap = (next_angle - angle).rem_euclid(TAU);
        if gap == 0.0 {
            gap = TAU;
        }
        space.push((
            room.at(angle + gap / 2.0, OUT * (radius + next_radius) / 2.0),
            format!(
                "Between {} and {}: a sample both stations see links them to each other.",
                station_label(id),
                station_label(next)
            ),
        ));
    }
    for (i, (p, why)) in space.into_iter().enumerate() {
        let why = if i == 0 {
            format!(
                "Space samples: spread over the whole room, at several heights. The drone receives at most 4 \
                 stations at once, so every station needs samples near it, and each one seen by two stations \
                 links them. {why}"
            )
        } else {
            why
        };
        v.push(TourStop {
            at: [p[0], p[1], room.height(HEIGHTS[i % HEIGHTS.len()]), 0.0],
            role: SampleRole::Space,
            why,
        });
    }
    let q = room.at(TAU / 16.0, 0.4 * room.radius);
    v.push(stop(
        [q[0], q[1], room.height(0.9), 0.0],
        SampleRole::Verification,
        "A verification sample: never used in the solve, it checks the solution on data it has not seen.",
    ));
    v
}

/// The stations' floor extent: their horizontal middle, each station's
/// angle and distance from it, and their mean distance.
struct Room {
    centre: [f64; 2],
    /// (station, angle about the centre, rad, horizontal distance, m), by angle.
    around: Vec<(BsId, f64, f64)>,
    radius: f64,
    /// The lowest station's height, m.
    lowest: f64,
}

impl Room {
    fn of(stations: &BTreeMap<BsId, Pose>) -> Room {
        let finite = |p: &&Pose| p.translation.vector.iter().all(|c| c.is_finite());
        let at: Vec<(BsId, [f64; 3])> = stations
            .iter()
            .filter(|(_, p)| finite(p))
            .map(|(&id, p)| (id, [p.translation.x, p.translation.y, p.translation.z]))
            .collect();
        if at.is_empty() {
            return Room { centre: [0.0; 2], around: Vec::new(), radius: DEFAULT_RADIUS_M, lowest: 2.5 };
        }
        let n = at.len() as f64;
        let centre = [at.iter().map(|a| a.1[0]).sum::<f64>() / n, at.iter().map(|a| a.1[1]).sum::<f64>() / n];
        let mut around: Vec<(BsId, f64, f64)> = at
            .iter()
            .map(|&(id, p)| {
                let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
                (id, dy.atan2(dx).rem_euclid(TAU), dx.hypot(dy))
            })
            .collect();
        around.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        let radius = (around.iter().map(|a| a.2).sum::<f64>() / n).max(DEFAULT_RADIUS_M);
        let lowest = at.iter().map(|a| a.1[2]).fold(f64::INFINITY, f64::min);
        Room { centre, around, radius, lowest }
    }

    /// The point `r` from the centre at `angle`.
    fn at(&self, angle: f64, r: f64) -> [f64; 2] {
        [self.centre[0] + r * angle.cos(), self.centre[1] + r * angle.sin()]
    }

    /// `z`, kept at least 1 m below the lowest station (and 0.3 m above the floor).
    fn height(&self, z: f64) -> f64 {
        z.min(self.lowest - 1.0).max(0.3)
    }
}

/// The point `r` from the room's origin at `angle` (the floor samples stay
/// about the origin and the x-axis, wherever the stations' middle is).
fn polar(angle: f64, r: f64) -> [f64; 2] {
    [r * angle.cos(), r * angle.sin()]
}

/// How often the tour tries a stop whose sample is refused (a station
/// occluded for a moment, a reflection) before it goes on without it.
pub const ATTEMPTS: u8 = 3;

/// Where the tour is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TourState {
    /// Moving to stop `stop` for attempt `attempt` (0-based; the drone has
    /// been sent there, and the sample is taken once the stream is from the
    /// new place).
    Moving { stop: usize, attempt: u8 },
    /// The sample of stop `stop` was asked for while the session held `after`
    /// as its newest sample; waiting for the capture's answer.
    Taking { stop: usize, after: Option<SampleId>, attempt: u8 },
    /// Every stop done.
    Done,
}

impl TourState {
    /// The first stop.
    pub const START: TourState = TourState::Moving { stop: 0, attempt: 0 };
}

/// What comes after `state`, given the session now and whether the last
/// capture attempt was refused: a new sample ends a `Taking` stop; a
/// refusal (which the page shows) tries the stop again, up to [`ATTEMPTS`]
/// in all, and then goes past it; `stops` is the number of stops of the
/// tour ([`stops`] of its room).
pub fn advance(state: TourState, doc: &CalibrationDoc, refused: bool, stops: usize) -> TourState {
    match state {
        TourState::Taking { stop, after, attempt } => {
            let newest = doc.samples().last().map(|s| s.id);
            let taken = newest != after;
            if !taken && !refused {
                state
            } else if !taken && attempt + 1 < ATTEMPTS {
                TourState::Moving { stop, attempt: attempt + 1 }
            } else if stop + 1 < stops {
                TourState::Moving { stop: stop + 1, attempt: 0 }
            } else {
                TourState::Done
            }
        }
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lhgeo_capture::{CaptureSource, Edit, NewSample};
    use lhgeo_geometry::sim::{BsLayout, Scene, SceneConfig};
    use lhgeo_geometry::{BsVectors, DeckGeometry, Lh1Angles, SystemType};

    fn sample(role: SampleRole) -> Edit {
        let v = BsVectors([Lh1Angles { horizontal: 0.1, vertical: -0.1 }; 4]);
        Edit::AddSample(NewSample {
            role,
            angles: [(0, v), (1, v)].into_iter().collect(),
            time_s: None,
            packets: vec![],
            source: CaptureSource::Button,
            warnings: vec![],
        })
    }

    /// The classroom's rooms: `n` stations on the geometry crate's ring
    /// (the 2.9 m ring up to 8, the 6 m ring of 16).
    fn ring(n: usize) -> BTreeMap<BsId, Pose> {
        let mut c = if n <= 8 { SceneConfig::preset_a() } else { SceneConfig::preset_16_bs(0) };
        if let BsLayout::Ring(r) = &mut c.layout {
            r.count = n;
        }
        Scene::new(&c).world_from_bs
    }

    #[test]
    fn the_tour_fixes_the_frame_first_then_fills_the_room_and_checks_it() {
        for room in [BTreeMap::new(), ring(2), ring(16)] {
            let s = stops(&room);
            let roles: Vec<SampleRole> = s.iter().map(|t| t.role).collect();
            assert_eq!(&roles[..4], [SampleRole::Origin, SampleRole::XAxis, SampleRole::XyPlane, SampleRole::XyPlane]);
            assert!(roles[4..roles.len() - 1].iter().all(|r| *r == SampleRole::Space));
            assert!(roles.len() - 5 >= MIN_SPACE, "{} space samples", roles.len() - 5);
            assert_eq!(roles.last(), Some(&SampleRole::Verification));
            assert_eq!(s[0].at, [0.0; 4], "the origin");
            assert_eq!(s[1].at, [1.0, 0.0, 0.0, 0.0], "the x-axis sample at the default 1 m");
            assert!(s[..4].iter().all(|t| t.at[2] == 0.0), "on the floor");
            assert!(s[2..4].iter().all(|t| t.at[1].abs() >= 0.5), "floor samples off the x axis");
            assert!(s.iter().all(|t| t.at.iter().all(|c| c.is_finite()) && t.at[2] >= 0.0));
        }
    }

    #[test]
    fn the_space_samples_spread_with_the_stations_and_visit_each_one() {
        let far = |room: &BTreeMap<BsId, Pose>| stops(room).iter().map(|t| t.at[0].hypot(t.at[1])).fold(0.0, f64::max);
        assert!(far(&BTreeMap::new()) <= 1.0, "no stations: a small tour about the origin");
        assert!((1.5..2.9).contains(&far(&ring(4))), "{}", far(&ring(4)));
        assert!((3.5..6.0).contains(&far(&ring(16))), "{}", far(&ring(16)));
        for n in [2, 4, 8, 16] {
            let s = stops(&ring(n));
            assert!(s.len() <= 40, "{n} stations: {} stops", s.len());
            for b in 0..n as BsId {
                let near = format!("Near {}:", station_label(b));
                assert!(s.iter().any(|t| t.role == SampleRole::Space && t.why.contains(&near)), "{near}");
            }
        }
    }

    #[test]
    fn a_stop_ends_with_a_new_sample_or_its_last_refusal_and_the_last_one_ends_the_tour() {
        let mut doc = CalibrationDoc::new(SystemType::Lh2, DeckGeometry::default());
        let waiting = TourState::Taking { stop: 0, after: None, attempt: 0 };
        assert_eq!(advance(waiting, &doc, false, 13), waiting, "nothing happened yet");
        doc.apply(sample(SampleRole::Origin)).unwrap();
        assert_eq!(advance(waiting, &doc, false, 13), TourState::Moving { stop: 1, attempt: 0 });
        let newest = doc.samples().last().map(|s| s.id);
        // a refusal: the same stop again, until the attempts are used up
        let mut at = TourState::Taking { stop: 1, after: newest, attempt: 0 };
        for attempt in 1..ATTEMPTS {
            assert_eq!(advance(at, &doc, true, 13), TourState::Moving { stop: 1, attempt }, "try {attempt}");
            at = TourState::Taking { stop: 1, after: newest, attempt };
        }
        assert_eq!(advance(at, &doc, true, 13), TourState::Moving { stop: 2, attempt: 0 }, "then shown and passed");
        // a retry that is taken goes on
        doc.apply(sample(SampleRole::XAxis)).unwrap();
        let retried = TourState::Taking { stop: 1, after: newest, attempt: 1 };
        assert_eq!(advance(retried, &doc, false, 13), TourState::Moving { stop: 2, attempt: 0 });
        let last = TourState::Taking { stop: 12, after: None, attempt: 0 };
        assert_eq!(advance(last, &doc, false, 13), TourState::Done);
        let moving = TourState::Moving { stop: 3, attempt: 0 };
        assert_eq!(advance(moving, &doc, false, 13), moving);
    }
}
