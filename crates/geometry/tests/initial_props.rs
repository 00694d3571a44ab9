//! Property tests: arbitrary (garbage) sessions never panic the initial
//! estimate or IPPE; random poses are recovered by IPPE.

use std::collections::BTreeMap;

use lhgeo_geometry::initial::{initial_estimate, single_bs_candidates, InitialOptions};
use lhgeo_geometry::ippe::ippe;
use lhgeo_geometry::sim::angles_of;
use lhgeo_geometry::{BsVectors, DeckGeometry, Lh1Angles, Pose, Sample, SampleRole, Session};
use nalgebra::{Translation3, UnitQuaternion};
use proptest::prelude::*;

fn angle() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -1.6f64..1.6,
        1 => Just(f64::NAN),
        1 => Just(0.0),
        1 => prop::num::f64::ANY,
    ]
}

fn bs_vectors() -> impl Strategy<Value = BsVectors> {
    prop::array::uniform4((angle(), angle()))
        .prop_map(|a| BsVectors(a.map(|(h, v)| Lh1Angles { horizontal: h, vertical: v })))
}

fn role() -> impl Strategy<Value = SampleRole> {
    prop_oneof![
        Just(SampleRole::Origin),
        Just(SampleRole::XAxis),
        Just(SampleRole::XyPlane),
        Just(SampleRole::Space),
        Just(SampleRole::Verification)
    ]
}

fn session() -> impl Strategy<Value = Session> {
    prop::collection::vec((role(), prop::collection::btree_map(0u8..16, bs_vectors(), 0..5)), 0..12).prop_map(|v| {
        Session {
            deck: DeckGeometry::default(),
            samples: v
                .into_iter()
                .map(|(role, angles)| Sample { role, angles, time_s: None, observations: Vec::new() })
                .collect(),
        }
    })
}

proptest! {
    // Fixed seed: the same cases on every run (a failure is reproducible).
    #![proptest_config(ProptestConfig { cases: 200, rng_seed: proptest::test_runner::RngSeed::Fixed(0x1ce5), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn garbage_sessions_never_panic(s in session()) {
        match initial_estimate(&s, &InitialOptions::default()) {
            Ok(e) => {
                prop_assert_eq!(e.world_from_cf.len(), s.samples.len());
                for p in e.world_from_bs.values() {
                    prop_assert!(p.translation.vector.iter().all(|x| x.is_finite()));
                }
            }
            Err(err) => prop_assert!(!err.to_string().is_empty()),
        }
        let _ = single_bs_candidates(&s);
    }

    #[test]
    fn ippe_never_panics(v in bs_vectors()) {
        let c = ippe(&DeckGeometry::default(), &v);
        prop_assert!(c.len() <= 2);
        for k in &c {
            prop_assert!(k.reprojection_rms.is_finite());
        }
    }

    #[test]
    fn ippe_recovers_random_poses(
        d in 0.3f64..6.0, y in -0.7f64..0.7, z in -0.6f64..0.6,
        roll in -1.2f64..1.2, pitch in -1.2f64..1.2, yaw in -3.1f64..3.1,
    ) {
        let deck = DeckGeometry::default();
        let truth = Pose::from_parts(Translation3::new(d, y * d, z * d), UnitQuaternion::from_euler_angles(roll, pitch, yaw));
        // Only decks facing the base station are measurable.
        let normal_in_bs = truth.rotation * nalgebra::Vector3::z();
        let to_bs = -truth.translation.vector.normalize();
        prop_assume!(normal_in_bs.dot(&to_bs) > 0.2);
        let c = ippe(&deck, &angles_of(&deck, &truth));
        prop_assert!(!c.is_empty());
        let best = c.iter().map(|k| k.bs_from_cf.rotation.angle_to(&truth.rotation)).fold(f64::INFINITY, f64::min);
        prop_assert!(best < 1e-6, "rotation error {}", best);
        prop_assert!(c[0].reprojection_rms < 1e-9);
    }
}

#[test]
fn empty_maps_are_fine() {
    let s = Session {
        deck: DeckGeometry::default(),
        samples: vec![Sample {
            role: SampleRole::Origin,
            angles: BTreeMap::new(),
            time_s: None,
            observations: Vec::new(),
        }],
    };
    assert!(initial_estimate(&s, &InitialOptions::default()).is_err());
}
