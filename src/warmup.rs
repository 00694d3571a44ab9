//! The solver worker's warm-up: a small synthetic session solved again and
//! again for [`WARMUP_MS`] after the worker starts, while it is idle, and
//! dropped the moment a real request arrives.
//!
//! Why: V8 first runs wasm through its baseline compiler and tiers a
//! function up to the optimising one only after it has run for a while, in
//! the background. Without a warm-up the user's first solve runs mostly on
//! baseline code and takes a multiple of a later, identical solve. The
//! warm-up solves through the worker's own job (initial estimate,
//! refinement, alignment, diagnostics), so the same functions are the ones
//! that tier up. It starts from the session written as cflib's session
//! YAML, so that reading a file (detection, the YAML reader, the session's
//! fields) is warm too.

use std::collections::BTreeMap;

use lhgeo_formats::write_session_yaml;
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::sim::{aimed, angles_of};
use lhgeo_geometry::{DeckGeometry, Lh1Angles, Pose, Sample, SampleRole, Session};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

use crate::job::{Job, StepOutcome};

/// The warm-up solves its session again until this long after the worker
/// started, ms: V8 tiers a function up after it has run for a while and
/// compiles the optimised code in the background, so one solve of a small
/// session leaves much of the code on baseline, and on a 2-core machine
/// half of this still left the first real solve visibly slower than later
/// ones (the e2e demo test prints the ratio). A request that comes earlier
/// ends the warm-up.
pub const WARMUP_MS: f64 = 3000.0;

/// Space samples of the warm-up session: enough for every hot loop to run
/// many times, few enough to finish in a fraction of a second on baseline
/// code.
const WARMUP_SPACE_SAMPLES: usize = 60;

/// A deterministic offset in [−1, 1] for index `i` (a fixed hash: the
/// warm-up needs noise for the solver to iterate, not a random generator,
/// which would make the worker larger).
fn wobble(i: usize) -> f64 {
    let x = (i as f64 * 12.9898).sin() * 43_758.545_3;
    2.0 * (x - x.floor()) - 1.0
}

/// Four stations in the corners of a 6 m room looking at its middle, the
/// reference samples and a lattice of space samples, with exact angles
/// plus ±20 µrad of fixed noise.
fn warmup_session() -> Session {
    let deck = DeckGeometry::default();
    let target = Point3::new(0.0, 0.0, 0.5);
    let stations: Vec<Pose> = [(3.0, 3.0), (-3.0, 3.0), (-3.0, -3.0), (3.0, -3.0)]
        .map(|(x, y)| aimed(&Point3::new(x, y, 2.6), &target))
        .into();
    let deck_at = |x: f64, y: f64, z: f64, yaw: f64| {
        Pose::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw))
    };
    let mut poses = vec![
        (SampleRole::Origin, deck_at(0.0, 0.0, 0.0, 0.0)),
        (SampleRole::XAxis, deck_at(1.0, 0.0, 0.0, 0.0)),
        (SampleRole::XyPlane, deck_at(0.4, 0.9, 0.0, 0.3)),
    ];
    for i in 0..WARMUP_SPACE_SAMPLES {
        let (u, v, w) = (wobble(3 * i), wobble(3 * i + 1), wobble(3 * i + 2));
        poses.push((SampleRole::Space, deck_at(1.2 * u, 1.2 * v, 0.9 + 0.6 * w, w)));
    }
    let mut k = 0;
    let samples = poses
        .into_iter()
        .map(|(role, world_from_cf)| {
            let angles: BTreeMap<_, _> = stations
                .iter()
                .enumerate()
                .map(|(id, world_from_bs)| {
                    let mut a = angles_of(&deck, &(world_from_bs.inverse() * world_from_cf));
                    for s in &mut a.0 {
                        k += 2;
                        *s = Lh1Angles {
                            horizontal: s.horizontal + 2e-5 * wobble(k),
                            vertical: s.vertical + 2e-5 * wobble(k + 1),
                        };
                    }
                    (id as u8, a)
                })
                .collect_by_insert();
            Sample::new(role, angles, None)
        })
        .collect();
    Session { deck, samples }
}

/// The warm-up job: the session above as a cflib session file, read and
/// solved as a file the user opens (detection, parsing, validation, initial
/// estimate, refinement, alignment, diagnostics).
pub fn warmup_job() -> Job {
    // One origin sample is all the writer asks for, so it does not fail
    // (were it to, the warm-up would end at once on an empty file).
    Job::start("warm-up.yaml", write_session_yaml(&warmup_session()).unwrap_or_default().into_bytes())
}

/// Runs `job` until it ends or `budget_ms` has passed on `now_ms`'s clock;
/// true when it has ended (its result is discarded).
pub fn warm_for(job: &mut Job, budget_ms: f64, now_ms: impl Fn() -> f64) -> bool {
    let start = now_ms();
    loop {
        match job.step() {
            StepOutcome::Progress(_) => {}
            StepOutcome::Done(_) | StepOutcome::Failed(_) => return true,
        }
        if now_ms() - start >= budget_ms {
            return false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_warm_up_solves_its_session_through_the_users_route() {
        let mut job = warmup_job();
        let result = loop {
            match job.step() {
                StepOutcome::Progress(_) => {}
                StepOutcome::Done(r) => break r,
                StepOutcome::Failed(e) => panic!("the warm-up failed: {e}"),
            }
        };
        assert_eq!(result.file_name, "warm-up.yaml", "read as a file the user opens");
        assert_eq!(result.base_stations.len(), 4);
        assert_eq!(result.converged(), Some(true), "every stage ran, refinement included");
        assert!(result.cost_trace.len() >= 2, "the refinement iterates ({} iterations)", result.cost_trace.len());
        assert_eq!(result.samples_used, 63);
    }

    #[test]
    fn warming_stops_at_its_budget_and_goes_on_later() {
        let mut job = warmup_job();
        let clock = std::cell::Cell::new(0.0);
        // every step "takes" 10 ms: a 25 ms budget runs three steps
        let tick = || {
            clock.set(clock.get() + 10.0);
            clock.get()
        };
        assert!(!warm_for(&mut job, 25.0, tick));
        let mut slices = 1;
        while !warm_for(&mut job, 25.0, tick) {
            slices += 1;
            assert!(slices < 10_000, "the warm-up ends");
        }
        assert!(slices > 1);
    }
}
