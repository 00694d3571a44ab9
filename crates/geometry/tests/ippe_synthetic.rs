//! IPPE: known pose → synthesized angles → both candidates.

use lhgeo_geometry::ippe::{ippe, reprojection_rms};
use lhgeo_geometry::model::lh1_of_point;
use lhgeo_geometry::{BsVectors, DeckGeometry, Lh1Angles, Pose};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn angles_of(deck: &DeckGeometry, bs_from_cf: &Pose) -> BsVectors {
    BsVectors(deck.sensors.map(|s| lh1_of_point(&(bs_from_cf * s))))
}

fn pose(t: [f64; 3], rpy: [f64; 3]) -> Pose {
    Pose::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]))
}

fn rot_err(a: &Pose, b: &Pose) -> f64 {
    a.rotation.angle_to(&b.rotation)
}

#[test]
fn noise_free_recovers_known_pose() {
    let deck = DeckGeometry::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..200 {
        // Deck 0.5–5 m in front of the BS, tilted up to ~60°, any yaw.
        let d = rng.random_range(0.5..5.0);
        let t = [d, rng.random_range(-0.6..0.6) * d, rng.random_range(-0.5..0.5) * d];
        let truth = pose(t, [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-3.1..3.1)]);
        let c = ippe(&deck, &angles_of(&deck, &truth));
        assert!(!c.is_empty() && c.len() <= 2);
        assert!(c.windows(2).all(|w| w[0].reprojection_rms <= w[1].reprojection_rms));
        let best = &c[0];
        assert!(best.reprojection_rms < 1e-9, "{}", best.reprojection_rms);
        assert!(rot_err(&best.bs_from_cf, &truth) < 1e-6, "rot {}", rot_err(&best.bs_from_cf, &truth));
        assert!((best.bs_from_cf.translation.vector - truth.translation.vector).norm() < 1e-6 * d);
    }
}

#[test]
fn mirror_candidate_has_same_position_and_flipped_tilt() {
    // BS at identity, deck 1 m ahead and 1 m below, level (z up): the deck
    // plane is seen at 45°; the mirror solution tilts it the other way.
    let deck = DeckGeometry::default();
    let truth = pose([1.0, 0.0, -1.0], [0.0, 0.0, 0.0]);
    let c = ippe(&deck, &angles_of(&deck, &truth));
    assert_eq!(c.len(), 2);
    let mirror = &c[1].bs_from_cf;
    assert!((mirror.translation.vector - truth.translation.vector).norm() < 1e-3);
    // The mirror normal is the true normal reflected about the viewing ray:
    // here +Z reflected about (1, 0, −1)/√2 gives −X, a 90° rotation.
    let n_true = truth.rotation * Vector3::z();
    let n_mirror = mirror.rotation * Vector3::z();
    assert!((n_true.angle(&n_mirror) - std::f64::consts::FRAC_PI_2).abs() < 1e-3, "{}", n_true.angle(&n_mirror));
    assert!((n_mirror - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-3, "{n_mirror}");
    // Noise free, the mirror does not reproject exactly (finite deck).
    assert!(c[1].reprojection_rms > c[0].reprojection_rms);
    assert!(
        (reprojection_rms(&deck, &angles_of(&deck, &truth), mirror).unwrap() - c[1].reprojection_rms).abs() < 1e-15
    );
}

#[test]
fn noisy_input_error_scales_with_noise() {
    use rand_distr::{Distribution, Normal};
    let deck = DeckGeometry::default();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let truth = pose([3.0, 0.5, -1.5], [0.1, -0.2, 0.4]);
    let clean = angles_of(&deck, &truth);
    let mut worst_pos: f64 = 0.0;
    for _ in 0..50 {
        let n = Normal::new(0.0, 4e-5).unwrap();
        let noisy = BsVectors(clean.0.map(|a| Lh1Angles {
            horizontal: a.horizontal + n.sample(&mut rng),
            vertical: a.vertical + n.sample(&mut rng),
        }));
        let c = ippe(&deck, &noisy);
        assert!(!c.is_empty());
        // The best or the mirror is close to the truth (with noise the order may swap).
        let e = c
            .iter()
            .map(|k| (k.bs_from_cf.translation.vector - truth.translation.vector).norm())
            .fold(f64::INFINITY, f64::min);
        worst_pos = worst_pos.max(e);
    }
    // Depth error ≈ σ·d²/deck size: 4e-5 · 12 / 0.017 ≈ 3 cm.
    assert!(worst_pos < 0.2, "{worst_pos}");
}

#[test]
fn degenerate_inputs_return_empty() {
    let deck = DeckGeometry::default();
    let good = angles_of(&deck, &pose([2.0, 0.1, 0.2], [0.1, 0.2, 0.3]));
    // All sensors on one ray.
    let same = BsVectors([good.0[0]; 4]);
    assert!(ippe(&deck, &same).is_empty());
    // NaN / infinite / beyond 90°.
    let mut nan = good;
    nan.0[2].vertical = f64::NAN;
    assert!(ippe(&deck, &nan).is_empty());
    let mut inf = good;
    inf.0[1].horizontal = f64::INFINITY;
    assert!(ippe(&deck, &inf).is_empty());
    let mut wide = good;
    wide.0[0].horizontal = 1.6;
    assert!(ippe(&deck, &wide).is_empty());
    // Collinear image points.
    let line = BsVectors([0.0, 0.01, 0.02, 0.03].map(|h| Lh1Angles { horizontal: h, vertical: 0.0 }));
    assert!(ippe(&deck, &line).is_empty());
    // Collinear deck.
    let mut flat = deck;
    for (i, s) in flat.sensors.iter_mut().enumerate() {
        *s = nalgebra::Point3::new(0.01 * i as f64, 0.0, 0.0);
    }
    assert!(ippe(&flat, &good).is_empty());
    // Zero angles everywhere.
    let zero = BsVectors([Lh1Angles { horizontal: 0.0, vertical: 0.0 }; 4]);
    assert!(ippe(&deck, &zero).is_empty());
}

#[test]
fn tilted_deck_geometry_is_supported() {
    // A deck whose sensors are not in z = 0 (but coplanar) still works.
    let mut deck = DeckGeometry::default();
    let tilt = pose([0.0, 0.0, 0.01], [0.3, 0.0, 0.0]);
    for s in deck.sensors.iter_mut() {
        *s = tilt * *s;
    }
    let truth = pose([2.0, -0.3, 0.4], [0.2, 0.1, -1.0]);
    let c = ippe(&deck, &angles_of(&deck, &truth));
    assert!(!c.is_empty());
    assert!(rot_err(&c[0].bs_from_cf, &truth) < 1e-6);
    assert!((c[0].bs_from_cf.translation.vector - truth.translation.vector).norm() < 1e-6);
}
