//! Junk input never panics the pipeline: seeded random angles, random
//! station sets and roles give `Ok` or a typed `Err`.

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use lhgeo_geometry::estimate::{estimate, EstimateOptions};
use lhgeo_geometry::{BsVectors, DeckGeometry, Lh1Angles, Sample, SampleRole, Session};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn random_sessions_do_not_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut outcomes = (0, 0);
    for _ in 0..60 {
        let n = rng.random_range(3..30);
        let samples = (0..n)
            .map(|i| {
                let role = match i {
                    0 => SampleRole::Origin,
                    1 => SampleRole::XAxis,
                    2 => SampleRole::XyPlane,
                    _ => [SampleRole::Space, SampleRole::Verification, SampleRole::XyPlane][rng.random_range(0..3)],
                };
                let mut angles = BTreeMap::new();
                for b in 0..rng.random_range(0..5u8) {
                    let mut a = [Lh1Angles { horizontal: 0.0, vertical: 0.0 }; 4];
                    let (h, v) = (rng.random_range(-1.2..1.2), rng.random_range(-1.0..1.0));
                    for x in a.iter_mut() {
                        // sometimes identical sensors (degenerate), sometimes jitter
                        let j = if rng.random_bool(0.3) { 0.0 } else { 0.01 };
                        *x = Lh1Angles {
                            horizontal: h + rng.random_range(-1.0..1.0) * j,
                            vertical: v + rng.random_range(-1.0..1.0) * j,
                        };
                    }
                    angles.insert(b, BsVectors(a));
                }
                Sample { role, angles, time_s: None, observations: Vec::new() }
            })
            .collect();
        let session = Session { deck: DeckGeometry::default(), samples };
        match estimate(&session, &EstimateOptions::default(), &mut |_| ControlFlow::Continue(())) {
            Ok(s) => {
                outcomes.0 += 1;
                assert!(s.world_from_bs.values().all(|p| p.translation.vector.iter().all(|x| x.is_finite())));
            }
            Err(e) => {
                // a typed error with words for the user, not a bare failure
                assert!(!e.to_string().is_empty(), "{e:?}");
                outcomes.1 += 1
            }
        }
    }
    // junk mostly fails with a typed error (and nothing panicked on the way)
    assert!(outcomes.1 > outcomes.0, "{outcomes:?}");
}
