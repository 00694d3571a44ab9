//! The classroom's guided tour: a whole capture walked through by the page
//! itself — it moves the simulated drone to each place, says why a sample is
//! taken there, and takes it — so a class sees every step of a calibration
//! before doing one by hand. Pure: the script and when to go on; the UI's
//! hook moves the drone and presses the buttons.

use lhgeo_capture::{CalibrationDoc, SampleId};
use lhgeo_geometry::SampleRole;

/// One stop of the tour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TourStop {
    /// Where the drone goes: x, y, z (m, room frame) and yaw (°).
    pub at: [f64; 4],
    /// The sample taken there.
    pub role: SampleRole,
    /// What the class is told.
    pub why: &'static str,
}

/// Space samples on a ring around the origin, at changing heights: they
/// link the stations to each other and fill the room.
const SPACE: [[f64; 3]; 8] = [
    [0.8, 0.0, 0.5],
    [0.57, 0.57, 0.9],
    [0.0, 0.8, 1.3],
    [-0.57, 0.57, 0.6],
    [-0.8, 0.0, 1.0],
    [-0.57, -0.57, 1.4],
    [0.0, -0.8, 0.7],
    [0.57, -0.57, 1.1],
];

/// The tour, in order: the frame (origin, x-axis, floor), then space
/// samples, then one verification sample the solve does not use.
pub fn stops() -> Vec<TourStop> {
    let mut v = vec![
        TourStop {
            at: [0.0, 0.0, 0.0, 0.0],
            role: SampleRole::Origin,
            why: "The origin: the drone on the floor where the room's (0, 0, 0) shall be, pointing along +x.",
        },
        TourStop {
            at: [1.0, 0.0, 0.0, 0.0],
            role: SampleRole::XAxis,
            why: "The x-axis: 1 m along +x from the origin. It fixes the direction of x and the scale.",
        },
        TourStop {
            at: [0.5, 0.8, 0.0, 0.0],
            role: SampleRole::XyPlane,
            why: "A floor sample: with the origin and the x-axis it fixes the floor plane.",
        },
        TourStop {
            at: [-0.6, 0.5, 0.0, 0.0],
            role: SampleRole::XyPlane,
            why: "A second floor sample, away from the others: the floor's tilt is known better.",
        },
    ];
    for (i, p) in SPACE.iter().enumerate() {
        v.push(TourStop {
            at: [p[0], p[1], p[2], 0.0],
            role: SampleRole::Space,
            why: if i == 0 {
                "Space samples: anywhere in the room, at any height. Each one seen by two stations links them."
            } else {
                "Another space sample: more links, and the solver re-solves after every one."
            },
        });
    }
    v.push(TourStop {
        at: [0.3, -0.3, 0.9, 0.0],
        role: SampleRole::Verification,
        why: "A verification sample: never used in the solve, it checks the solution on data it has not seen.",
    });
    v
}

/// Where the tour is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TourState {
    /// Moving to stop `i` (the drone has been sent there; the sample is taken
    /// once the stream is from the new place).
    Moving(usize),
    /// The sample of stop `i` was asked for while the session held `after`
    /// as its newest sample; waiting for the capture's answer.
    Taking { stop: usize, after: Option<SampleId> },
    /// Every stop done.
    Done,
}

/// What comes after `state`, given the session now and whether the last
/// capture attempt was refused: a new sample (or a refusal, which the page
/// shows and the tour goes past) ends a `Taking` stop.
pub fn advance(state: TourState, doc: &CalibrationDoc, refused: bool) -> TourState {
    match state {
        TourState::Taking { stop, after } => {
            let newest = doc.samples().last().map(|s| s.id);
            if newest != after || refused {
                if stop + 1 < stops().len() {
                    TourState::Moving(stop + 1)
                } else {
                    TourState::Done
                }
            } else {
                state
            }
        }
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lhgeo_capture::{CaptureSource, Edit, NewSample};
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

    #[test]
    fn the_tour_fixes_the_frame_first_then_fills_the_room_and_checks_it() {
        let s = stops();
        let roles: Vec<SampleRole> = s.iter().map(|t| t.role).collect();
        assert_eq!(&roles[..4], [SampleRole::Origin, SampleRole::XAxis, SampleRole::XyPlane, SampleRole::XyPlane]);
        assert!(roles[4..roles.len() - 1].iter().all(|r| *r == SampleRole::Space));
        assert_eq!(roles.last(), Some(&SampleRole::Verification));
        assert_eq!(s[1].at, [1.0, 0.0, 0.0, 0.0], "the x-axis sample at the default 1 m");
        assert!(s
            .iter()
            .filter(|t| t.role != SampleRole::Space && t.role != SampleRole::Verification)
            .all(|t| t.at[2] == 0.0));
    }

    #[test]
    fn a_stop_ends_with_a_new_sample_or_a_refusal_and_the_last_one_ends_the_tour() {
        let mut doc = CalibrationDoc::new(SystemType::Lh2, DeckGeometry::default());
        let waiting = TourState::Taking { stop: 0, after: None };
        assert_eq!(advance(waiting, &doc, false), waiting, "nothing happened yet");
        doc.apply(sample(SampleRole::Origin)).unwrap();
        assert_eq!(advance(waiting, &doc, false), TourState::Moving(1));
        let newest = doc.samples().last().map(|s| s.id);
        let refused = TourState::Taking { stop: 1, after: newest };
        assert_eq!(advance(refused, &doc, true), TourState::Moving(2), "a refusal is shown and passed");
        let last = TourState::Taking { stop: stops().len() - 1, after: None };
        assert_eq!(advance(last, &doc, false), TourState::Done);
        assert_eq!(advance(TourState::Moving(3), &doc, false), TourState::Moving(3));
    }
}
