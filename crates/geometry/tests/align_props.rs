//! Alignment and scaling: recovery of a known similarity transform, the
//! de-flip, least squares over several floor samples, degenerate inputs.

use lhgeo_geometry::align::{compute_alignment, AlignError};
use lhgeo_geometry::so3;
use lhgeo_geometry::Pose;
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

/// (origin, x-axis sample, floor samples, stations).
type World = (Point3<f64>, Point3<f64>, Vec<Point3<f64>>, Vec<Point3<f64>>);

/// A world configuration: origin, x-axis at `d` on +X, floor samples, stations above.
fn world(d: f64) -> World {
    (
        Point3::origin(),
        Point3::new(d, 0.0, 0.0),
        vec![Point3::new(0.3, 1.2, 0.0), Point3::new(-1.0, -0.7, 0.0), Point3::new(2.0, 0.4, 0.0)],
        vec![Point3::new(2.0, 2.0, 3.0), Point3::new(-2.0, 2.0, 2.8), Point3::new(0.0, -2.5, 3.1)],
    )
}

proptest! {
    #[test]
    fn recovers_a_similarity_transform(
        wx in -3.0..3.0f64, wy in -3.0..3.0f64, wz in -3.0..3.0f64,
        tx in -5.0..5.0f64, ty in -5.0..5.0f64, tz in -5.0..5.0f64,
        scale in 0.5..2.0f64, d in 0.5..3.0f64,
    ) {
        let w = Vector3::new(wx, wy, wz);
        prop_assume!(w.norm() < 3.1);
        let raw_from_world = Pose::from_parts(Translation3::new(tx, ty, tz), UnitQuaternion::from_rotation_matrix(&so3::exp(&w)));
        // raw = raw_from_world · (world / scale)
        let to_raw = |p: &Point3<f64>| raw_from_world * Point3::from(p.coords / scale);
        let (o, x, xy, bs) = world(d);
        let al = compute_alignment(&to_raw(&o), &[to_raw(&x)], &xy.iter().map(to_raw).collect::<Vec<_>>(),
            &bs.iter().map(to_raw).collect::<Vec<_>>(), d).unwrap();
        prop_assert!((al.scale - scale).abs() < 1e-9 * scale);
        for p in bs.iter().chain(&xy).chain([&o, &x]) {
            prop_assert!((al.point(&to_raw(p)) - p).norm() < 1e-8, "{} vs {}", al.point(&to_raw(p)), p);
        }
        // poses map consistently with points, and raw_pose inverts pose
        let raw_pose = Pose::from_parts(Translation3::from(to_raw(&bs[0]).coords), raw_from_world.rotation);
        let wp = al.pose(&raw_pose);
        prop_assert!((wp.translation.vector - bs[0].coords).norm() < 1e-8);
        prop_assert!((al.raw_pose(&wp).to_homogeneous() - raw_pose.to_homogeneous()).amax() < 1e-9);
    }
}

#[test]
fn stations_below_the_floor_flip_the_z_axis() {
    let (o, x, xy, bs) = world(1.0);
    // mirror everything through the floor: stations below z = 0 in the raw frame
    let flip = |p: &Point3<f64>| Point3::new(p.x, -p.y, -p.z);
    let al = compute_alignment(
        &flip(&o),
        &[flip(&x)],
        &xy.iter().map(flip).collect::<Vec<_>>(),
        &bs.iter().map(flip).collect::<Vec<_>>(),
        1.0,
    )
    .unwrap();
    for p in &bs {
        assert!((al.point(&flip(p)) - p).norm() < 1e-9);
    }
}

#[test]
fn floor_normal_is_a_least_squares_fit() {
    let (o, x, mut xy, bs) = world(1.0);
    // floor samples with small ± height errors that cancel: the fit stays level
    xy.push(Point3::new(0.3, 1.2, 0.004));
    xy.push(Point3::new(0.3, 1.2, -0.004));
    let al = compute_alignment(&o, &[x], &xy, &bs, 1.0).unwrap();
    assert!(al.world_from_raw.rotation.angle() < 1e-9);
    // a single tilted floor sample tilts the frame exactly onto it
    let al = compute_alignment(&o, &[x], &[Point3::new(0.0, 1.0, 0.1)], &bs, 1.0).unwrap();
    assert!(al.point(&Point3::new(0.0, 1.0, 0.1)).z.abs() < 1e-12);
}

#[test]
fn degenerate_references_are_typed_errors() {
    let (o, x, xy, bs) = world(1.0);
    assert_eq!(compute_alignment(&o, &[], &xy, &bs, 1.0), Err(AlignError::NoXAxis));
    assert_eq!(compute_alignment(&o, &[x], &[], &bs, 1.0), Err(AlignError::NoXyPlane));
    assert!(matches!(compute_alignment(&o, &[o], &xy, &bs, 1.0), Err(AlignError::XAxisAtOrigin { .. })));
    assert!(matches!(
        compute_alignment(&o, &[x], &[Point3::new(2.5, 0.0, 0.0)], &bs, 1.0),
        Err(AlignError::XyPlaneOnAxis { .. })
    ));
    assert!(matches!(compute_alignment(&o, &[x], &xy, &bs, 0.0), Err(AlignError::InvalidReferenceDistance(_))));
    assert!(matches!(compute_alignment(&o, &[x], &xy, &bs, f64::NAN), Err(AlignError::InvalidReferenceDistance(_))));
}
