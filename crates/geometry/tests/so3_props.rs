//! Property tests of the so(3) maps and the pose ⊞ / ⊟ (manifold invariants).

use lhgeo_geometry::so3;
use lhgeo_geometry::Pose;
use nalgebra::{Translation3, UnitQuaternion, Vector3, Vector6};
use proptest::prelude::*;

fn vec3(max: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-max..max, -max..max, -max..max).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

/// Rotation vectors with |ω| < π − 1e-3 (where log is unique), including tiny ones.
fn rotvec() -> impl Strategy<Value = Vector3<f64>> {
    prop_oneof![vec3(1e-5), vec3(1.8).prop_filter("|w| < pi", |w| w.norm() < std::f64::consts::PI - 1e-3),]
}

fn pose() -> impl Strategy<Value = Pose> {
    (rotvec(), vec3(10.0))
        .prop_map(|(w, t)| Pose::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&so3::exp(&w))))
}

proptest! {
    #[test]
    fn exp_is_a_rotation(w in rotvec()) {
        let r = so3::exp(&w).into_inner();
        prop_assert!((r.transpose() * r - nalgebra::Matrix3::identity()).amax() < 1e-12);
        prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn exp_of_log_is_identity_map(w in vec3(4.0)) {
        // any rotation, including angles beyond π (log wraps them)
        let r = so3::exp(&w);
        let back = so3::exp(&so3::log(&r));
        prop_assert!((back.into_inner() - r.into_inner()).amax() < 1e-10);
    }

    #[test]
    fn log_of_exp_recovers_vector(w in rotvec()) {
        let back = so3::log(&so3::exp(&w));
        prop_assert!((back - w).amax() < 1e-9 * (1.0 + w.norm()), "{} vs {}", back, w);
    }

    #[test]
    fn hat_vee_round_trip(w in vec3(5.0), v in vec3(5.0)) {
        prop_assert!((so3::vee(&so3::hat(&w)) - w).amax() < 1e-15);
        prop_assert!((so3::hat(&w) * v - w.cross(&v)).amax() < 1e-12);
    }

    #[test]
    fn oplus_zero_is_identity(x in pose()) {
        let y = so3::oplus(&x, &Vector6::zeros());
        prop_assert!(so3::ominus(&y, &x).amax() < 1e-12);
    }

    #[test]
    fn ominus_inverts_oplus(x in pose(), w in rotvec(), t in vec3(3.0)) {
        let d = Vector6::new(w.x, w.y, w.z, t.x, t.y, t.z);
        let y = so3::oplus(&x, &d);
        prop_assert!((so3::ominus(&y, &x) - d).amax() < 1e-9, "{}", so3::ominus(&y, &x) - d);
    }

    #[test]
    fn oplus_of_ominus_reaches_target(x in pose(), y in pose()) {
        let d = so3::ominus(&y, &x);
        prop_assume!(Vector3::new(d[0], d[1], d[2]).norm() < std::f64::consts::PI - 1e-3);
        let z = so3::oplus(&x, &d);
        prop_assert!((z.to_homogeneous() - y.to_homogeneous()).amax() < 1e-9);
    }
}
