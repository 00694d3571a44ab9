//! Typed errors of the initial estimate on degenerate sessions, and the
//! single-base-station candidates.

use lhgeo_geometry::initial::{initial_estimate, single_bs_candidates, InitialError, InitialOptions, RejectReason};
use lhgeo_geometry::sim::{simulate, SceneConfig};
use lhgeo_geometry::{Lh1Angles, SampleRole, Session};

fn scene_a() -> Session {
    simulate(&SceneConfig::preset_a()).session
}

fn est(s: &Session) -> Result<lhgeo_geometry::initial::InitialEstimate, InitialError> {
    initial_estimate(s, &InitialOptions::default())
}

fn index_of(s: &Session, role: SampleRole) -> usize {
    s.samples.iter().position(|x| x.role == role).unwrap()
}

#[test]
fn empty_session_has_no_origin() {
    assert!(matches!(est(&Session::default()), Err(InitialError::NoOriginSample)));
}

#[test]
fn missing_origin() {
    let mut s = scene_a();
    s.samples.retain(|x| x.role != SampleRole::Origin);
    assert!(matches!(est(&s), Err(InitialError::NoOriginSample)));
}

#[test]
fn origin_sees_one_base_station() {
    let mut s = scene_a();
    let o = index_of(&s, SampleRole::Origin);
    let keep = *s.samples[o].angles.keys().next().unwrap();
    s.samples[o].angles.retain(|k, _| *k == keep);
    let e = est(&s);
    assert!(
        matches!(&e, Err(InitialError::OriginTooFewBaseStations { sample, seen }) if *sample == o && seen == &vec![keep]),
        "{e:?}"
    );
}

#[test]
fn x_axis_sees_one_base_station() {
    let mut s = scene_a();
    let x = index_of(&s, SampleRole::XAxis);
    let keep = *s.samples[x].angles.keys().last().unwrap();
    s.samples[x].angles.retain(|k, _| *k == keep);
    assert!(matches!(est(&s), Err(InitialError::XAxisTooFewBaseStations { sample, .. }) if sample == x));
    // Without the reference-sample requirement the estimate goes on.
    let opts = InitialOptions { require_reference_samples: false, ..InitialOptions::default() };
    let e = initial_estimate(&s, &opts).expect("estimate without reference checks");
    assert!(e.world_from_cf[x].is_none());
    assert!(e.rejected.iter().any(|r| r.sample == x && matches!(r.reason, RejectReason::TooFewBaseStations { .. })));
}

#[test]
fn missing_x_axis_and_xy_plane() {
    let mut s = scene_a();
    s.samples.retain(|x| x.role != SampleRole::XyPlane);
    assert!(matches!(est(&s), Err(InitialError::NoXyPlaneSample)));
    s.samples.retain(|x| x.role != SampleRole::XAxis);
    assert!(matches!(est(&s), Err(InitialError::NoXAxisSample)));
}

#[test]
fn island_is_named() {
    // Scene B (8 BS, ≤ 4 per sample): cut every link between {6, 7} and the rest.
    let mut s = simulate(&SceneConfig::preset_b()).session;
    for x in s.samples.iter_mut() {
        if x.role != SampleRole::Space {
            x.angles.retain(|k, _| *k < 6);
        } else if x.angles.keys().any(|k| *k == 6 || *k == 7) {
            x.angles.retain(|k, _| *k == 6 || *k == 7);
        }
    }
    let e = est(&s);
    match &e {
        Err(InitialError::Island { islands, linked }) => {
            assert_eq!(islands, &vec![vec![6, 7]]);
            assert_eq!(linked, &vec![0, 1, 2, 3, 4, 5]);
        }
        other => panic!("expected an island, got {other:?}"),
    }
    let msg = e.unwrap_err().to_string();
    assert!(
        msg.contains("{BS 7, BS 8} form an island") && msg.ends_with("BS 1, BS 2, BS 3, BS 4, BS 5, BS 6"),
        "{msg}"
    );
}

#[test]
fn degenerate_origin_angles_are_a_typed_error() {
    let mut s = scene_a();
    let o = index_of(&s, SampleRole::Origin);
    for v in s.samples[o].angles.values_mut() {
        v.0 = [Lh1Angles { horizontal: f64::NAN, vertical: 0.0 }; 4];
    }
    let e = est(&s);
    assert!(
        matches!(
            &e,
            Err(InitialError::ReferenceSampleRejected {
                role: SampleRole::Origin,
                reason: RejectReason::TooFewBaseStations { usable: 0 },
                ..
            })
        ),
        "{e:?}"
    );
}

#[test]
fn garbage_angles_never_panic() {
    // Every sample's angles replaced by junk: a typed error, no panic.
    let mut s = scene_a();
    for (i, x) in s.samples.iter_mut().enumerate() {
        for v in x.angles.values_mut() {
            for (k, a) in v.0.iter_mut().enumerate() {
                a.horizontal = [0.0, 1e300, -3.0, f64::INFINITY][(i + k) % 4];
                a.vertical = [0.0, -0.0, 2.0, 1e-300][(i * 3 + k) % 4];
            }
        }
    }
    assert!(est(&s).is_err());
}

#[test]
fn single_base_station_gives_both_candidates() {
    let sim = simulate(&SceneConfig::preset_a());
    let mut s = sim.session.clone();
    let o = index_of(&s, SampleRole::Origin);
    let bs = *s.samples[o].angles.keys().next().unwrap();
    for x in s.samples.iter_mut() {
        x.angles.retain(|k, _| *k == bs);
    }
    assert!(matches!(est(&s), Err(InitialError::SingleBaseStation { bs: b }) if b == bs));
    let c = single_bs_candidates(&s).expect("candidates");
    assert_eq!(c.len(), 2);
    let truth = sim.true_raw_from_bs()[&bs];
    let err = |p: &lhgeo_geometry::Pose| (p.translation.vector - truth.translation.vector).norm();
    // The first (more upright) is the truth up to the single-shot origin's
    // noise; the second is its mirror, far away.
    assert!(err(&c[0].world_from_bs) < 0.1, "{}", err(&c[0].world_from_bs));
    assert!(err(&c[1].world_from_bs) > 1.0, "{}", err(&c[1].world_from_bs));
    // Most samples' decks come out level in the true geometry.
    let level = c[0].world_from_cf.iter().flatten().filter(|p| (p.rotation * nalgebra::Vector3::z()).z > 0.9).count();
    assert!(level as f64 > 0.9 * c[0].world_from_cf.iter().flatten().count() as f64);
    assert!(c.iter().all(|k| k.world_from_cf[o] == Some(lhgeo_geometry::Pose::identity())));
    // And the full session is not a single-BS session.
    assert!(matches!(single_bs_candidates(&sim.session), Err(InitialError::NotSingleBaseStation { .. })));
}
