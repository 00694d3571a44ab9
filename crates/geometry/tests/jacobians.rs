//! Finite-difference checks of the analytic sweep-residual Jacobians
//! (both 2×6 blocks), at seeded random states and curated edge cases.

use lhgeo_geometry::residual::sensor_residual;
use lhgeo_geometry::so3;
use lhgeo_geometry::{Lh1Angles, Pose};
use nalgebra::{Matrix2x6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn pose(w: Vector3<f64>, t: Vector3<f64>) -> Pose {
    Pose::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&so3::exp(&w)))
}

/// Central differences of the residual wrt the ⊞ tangent of one pose.
fn numeric(bs: &Pose, cf: &Pose, s: &Point3<f64>, m: &Lh1Angles, wrt_bs: bool) -> Matrix2x6<f64> {
    let h = 1e-6;
    let mut j = Matrix2x6::zeros();
    for i in 0..6 {
        let mut d = Vector6::zeros();
        d[i] = h;
        let (bp, cp, bm, cm) = if wrt_bs {
            (so3::oplus(bs, &d), *cf, so3::oplus(bs, &-d), *cf)
        } else {
            (*bs, so3::oplus(cf, &d), *bs, so3::oplus(cf, &-d))
        };
        let rp = sensor_residual(&bp, &cp, s, m).residual;
        let rm = sensor_residual(&bm, &cm, s, m).residual;
        j.set_column(i, &((rp - rm) / (2.0 * h)));
    }
    j
}

fn check(bs: &Pose, cf: &Pose, s: &Point3<f64>) {
    let m = Lh1Angles { horizontal: 0.1, vertical: -0.05 };
    let a = sensor_residual(bs, cf, s, &m);
    for (analytic, wrt_bs) in [(a.d_r_d_bs, true), (a.d_r_d_cf, false)] {
        let n = numeric(bs, cf, s, &m, wrt_bs);
        let scale = n.amax().max(1e-3);
        let err = (analytic - n).amax() / scale;
        assert!(err < 1e-5, "wrt_bs={wrt_bs} rel err {err}\nanalytic {analytic}\nnumeric {n}");
    }
}

/// A station looking at the deck from `dist` m along its +X, with rotations `w_bs`, `w_cf`.
fn scene(w_bs: Vector3<f64>, w_cf: Vector3<f64>, bs_pos: Vector3<f64>, cf_pos: Vector3<f64>) -> (Pose, Pose) {
    // aim the station roughly at the deck: yaw/pitch from the direction, then perturb
    let dir = (cf_pos - bs_pos).normalize();
    let yaw = dir.y.atan2(dir.x);
    let pitch = -dir.z.asin();
    let aim = UnitQuaternion::from_euler_angles(0.0, pitch, yaw);
    let bs = Pose::from_parts(Translation3::from(bs_pos), UnitQuaternion::from_rotation_matrix(&so3::exp(&w_bs)) * aim);
    (bs, pose(w_cf, cf_pos))
}

#[test]
fn random_states_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let deck = lhgeo_geometry::DeckGeometry::default();
    for _ in 0..200 {
        let v = |rng: &mut ChaCha8Rng, a: f64| {
            Vector3::new(rng.random_range(-a..a), rng.random_range(-a..a), rng.random_range(-a..a))
        };
        let (bs, cf) =
            scene(v(&mut rng, 0.5), v(&mut rng, 3.0), v(&mut rng, 3.0) + Vector3::new(0.0, 0.0, 2.0), v(&mut rng, 1.0));
        let s = deck.sensors[rng.random_range(0..4)];
        check(&bs, &cf, &s);
    }
}

#[test]
fn edge_case_rotations_match_finite_differences() {
    let deck = lhgeo_geometry::DeckGeometry::default();
    let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
    for angle in [0.0, 1e-4, 1.0, 2.5, std::f64::consts::PI - 1e-3] {
        for s in deck.sensors {
            let (bs, cf) =
                scene(axis * angle.min(0.4), axis * angle, Vector3::new(-2.0, 1.0, 2.5), Vector3::new(0.3, 0.2, 0.1));
            check(&bs, &cf, &s);
        }
    }
}

#[test]
fn residual_is_zero_at_the_projection() {
    let (bs, cf) =
        scene(Vector3::new(0.1, 0.0, 0.2), Vector3::new(0.0, 0.3, 1.0), Vector3::new(2.0, -1.0, 2.0), Vector3::zeros());
    let s = Point3::new(0.015, 0.0075, 0.0);
    let p_in_bs = bs.inverse() * (cf * s);
    let m = lhgeo_geometry::model::lh1_of_point(&p_in_bs);
    let r = sensor_residual(&bs, &cf, &s, &m).residual;
    assert!(r.amax() < 1e-14, "{r}");
}

#[test]
fn fast_angle_residual_matches_atan2() {
    use lhgeo_geometry::residual::{angle_residual, wrap_angle};
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    for i in 0..20000 {
        let m: f64 = rng.random_range(-3.2..3.2);
        // near the measurement (series branch) and anywhere (atan2 branch)
        let phi = if i % 2 == 0 { m + rng.random_range(-0.03..0.03) } else { rng.random_range(-3.2..3.2) };
        let r: f64 = rng.random_range(0.1..10.0);
        let (x, y) = (r * phi.cos(), r * phi.sin());
        let exact = wrap_angle(m - y.atan2(x));
        let fast = angle_residual(x, y, m.cos(), m.sin());
        assert!((exact - fast).abs() < 1e-14, "m {m} phi {phi}: {exact} vs {fast}");
    }
}

#[test]
fn atan2_small_matches_atan2() {
    use lhgeo_geometry::residual::atan2_small;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for i in 0..20000 {
        // small angles (series branch, also at its 0.02 edge) and anywhere (atan2 branch)
        let phi: f64 = if i % 2 == 0 { rng.random_range(-0.021..0.021) } else { rng.random_range(-3.2..3.2) };
        let r: f64 = rng.random_range(1e-3..10.0);
        let (x, y) = (r * phi.cos(), r * phi.sin());
        let (exact, fast) = (y.atan2(x), atan2_small(y, x));
        // the series' truncation (< 6e-17 rad, documented) plus rounding
        assert!((exact - fast).abs() <= 6e-17 + 4.0 * f64::EPSILON * exact.abs(), "phi {phi}: {exact} vs {fast}");
    }
}
