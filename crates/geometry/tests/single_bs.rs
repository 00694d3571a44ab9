//! Single-base-station sessions: both geometries in the world frame, the
//! right one first (crate::single).

use lhgeo_geometry::initial::InitialError;
use lhgeo_geometry::sim::{simulate, single_station_session, NoiseDomain, NoiseModel, SceneConfig, SimulatedSession};
use lhgeo_geometry::single::{single_bs_geometries, SingleBsError};
use lhgeo_geometry::{BsId, SampleRole};

/// Scene A reduced to one station that every reference sample sees.
fn one_station(sigma: f64) -> (SimulatedSession, BsId) {
    let mut c = SceneConfig::preset_a();
    c.reference_averaging = 50;
    c.noise = NoiseModel { sigma, domain: NoiseDomain::Lh2 };
    let sim = simulate(&c);
    let (session, bs) = single_station_session(&sim.session).expect("a station every reference sample sees");
    (SimulatedSession { session, ..sim }, bs)
}

#[test]
fn noise_free_single_station_first_candidate_is_the_truth() {
    let (sim, bs) = one_station(0.0);
    let g = single_bs_geometries(&sim.session, 1.0).unwrap();
    assert_eq!(g.len(), 2, "both IPPE candidates");
    let truth = sim.scene.world_from_bs[&bs];
    let d0 = (g[0].world_from_bs.translation.vector - truth.translation.vector).norm();
    let r0 = g[0].world_from_bs.rotation.angle_to(&truth.rotation);
    assert!(d0 < 1e-6 && r0 < 1e-6, "first candidate off by {d0} m, {r0} rad, rms {}", g[0].origin_reprojection_rms);
    assert!(g[0].floor_tilt_rad < 1e-6 && (g[0].height_m - truth.translation.vector.z).abs() < 1e-6);
    assert!(g[1].floor_tilt_rad > 1e-3, "the mirror tilts the reference decks: {}", g[1].floor_tilt_rad);
    // The mirror differs in the deck orientations, not in the station: the
    // alignment uses reference positions only, and both IPPE solutions put
    // the decks at nearly the same place relative to the station.
    let d1 = (g[1].world_from_bs.translation.vector - truth.translation.vector).norm();
    assert!(d1 < 0.01, "second candidate {d1} m from the truth");
}

#[test]
fn noisy_single_station_is_centimetre_close() {
    let (sim, bs) = one_station(4e-5);
    let g = single_bs_geometries(&sim.session, 1.0).unwrap();
    let truth = sim.scene.world_from_bs[&bs];
    let d0 = (g[0].world_from_bs.translation.vector - truth.translation.vector).norm();
    // one averaged sample per reference role at ~3.5 m: centimetres (module docs)
    assert!(d0 < 0.1, "first candidate {d0} m from the truth");
    assert!(g[1].floor_tilt_rad > 3.0 * g[0].floor_tilt_rad, "{} vs {}", g[1].floor_tilt_rad, g[0].floor_tilt_rad);
}

#[test]
fn several_stations_or_an_unseen_reference_are_typed_errors() {
    let sim = simulate(&SceneConfig::preset_a());
    assert!(matches!(
        single_bs_geometries(&sim.session, 1.0),
        Err(SingleBsError::Initial(InitialError::NotSingleBaseStation { .. }))
    ));
    let (mut sim, _) = one_station(0.0);
    let x = sim.session.samples.iter().position(|s| s.role == SampleRole::XAxis).unwrap();
    sim.session.samples[x].angles.clear();
    assert!(matches!(
        single_bs_geometries(&sim.session, 1.0),
        Err(SingleBsError::ReferenceNotSeen { role: SampleRole::XAxis, .. })
    ));
}
