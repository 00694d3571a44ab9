//! The Crazyflie's geometry records (the codec's `BsGeometry`, f32 as the firmware stores
//! them) as the geometry crate's poses, and back: the app is the layer that knows both, so
//! the conversion lives here and the link carries records only.

use lhgeo_crazyflie_protocol::lighthouse::{self as wire, BsGeometry};
use lhgeo_geometry::{Pose, SystemType};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};

/// A valid geometry record from a `world_from_bs` pose.
pub fn geometry_from_pose(p: &Pose) -> BsGeometry {
    let m = p.rotation.to_rotation_matrix();
    let m = m.matrix();
    let rotation = std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)] as f32));
    let t = p.translation.vector;
    BsGeometry { origin: [t.x as f32, t.y as f32, t.z as f32], rotation, valid: true }
}

/// The `world_from_bs` pose of a geometry record (rotation re-orthonormalised: the record's
/// f32 matrix is only nearly a rotation).
pub fn pose_from_geometry(g: &BsGeometry) -> Pose {
    let r = &g.rotation;
    let rot = Rotation3::from_matrix(&Matrix3::from_fn(|i, j| f64::from(r[i][j])));
    Pose::from_parts(
        Translation3::new(f64::from(g.origin[0]), f64::from(g.origin[1]), f64::from(g.origin[2])),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// The `lighthouse.systemType` value the firmware uses for `t`.
pub fn wire_system_type(t: SystemType) -> wire::SystemType {
    match t {
        SystemType::Lh1 => wire::SystemType::Lh1,
        SystemType::Lh2 => wire::SystemType::Lh2,
    }
}

/// The system of a `lighthouse.systemType` value, if it is one.
pub fn system_type_of(value: u8) -> Option<SystemType> {
    match wire::SystemType::try_from(value).ok()? {
        wire::SystemType::Lh1 => Some(SystemType::Lh1),
        wire::SystemType::Lh2 => Some(SystemType::Lh2),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_becomes_a_pose_and_back_within_f32_precision() {
        let g = BsGeometry {
            origin: [1.0, -2.0, 3.0],
            rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
            valid: true,
        };
        let pose = pose_from_geometry(&g);
        // The record's rows are the rotation's rows: the station's z axis is world −y.
        let z_tip = pose.transform_point(&nalgebra::Point3::new(0.0, 0.0, 1.0));
        assert!((z_tip - nalgebra::Point3::new(1.0, -3.0, 3.0)).norm() < 1e-9, "{z_tip}");
        let back = geometry_from_pose(&pose);
        assert_eq!((back.origin, back.valid), (g.origin, true));
        for i in 0..3 {
            for j in 0..3 {
                assert!((back.rotation[i][j] - g.rotation[i][j]).abs() < 1e-6, "{back:?}");
            }
        }
    }

    #[test]
    fn system_types_map_to_the_firmware_values_and_unknown_values_are_none() {
        for (t, v) in [(SystemType::Lh1, 1u8), (SystemType::Lh2, 2)] {
            assert_eq!(wire_system_type(t) as u8, v);
            assert_eq!(system_type_of(v), Some(t));
        }
        assert_eq!(system_type_of(0), None);
        assert_eq!(system_type_of(3), None);
    }
}
