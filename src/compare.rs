//! Comparing two geometries station by station: what the Crazyflie holds
//! against the new solution, or two files. Pure; the page draws it
//! (`ui::compare`, and dashed in the 3D view).
//!
//! Both geometries are `world_from_bs` in the same room frame (each was
//! solved or written in it), so a station's change is the difference of its
//! two poses: the position delta is `|t_b − t_a|`, the rotation delta the
//! angle of `R_a⁻¹·R_b`. No alignment is made: a changed frame (a new
//! origin sample) shows as every station having moved, which is what the
//! drone would see.

use std::collections::BTreeMap;

use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, Pose};

/// A geometry to compare the shown one with.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// What the user knows it by ("the Crazyflie", a file name).
    pub name: String,
    /// Its `world_from_bs`, by station id.
    pub world_from_bs: BTreeMap<BsId, Pose>,
}

/// One station of a comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StationDelta {
    /// In both: how far the shown geometry is from the compared one.
    Both { position_m: f64, rotation_rad: f64 },
    /// Only in the shown geometry.
    OnlyShown,
    /// Only in the compared geometry.
    OnlyCompared,
}

/// Every station of either geometry, by id.
pub fn compare(shown: &BTreeMap<BsId, Pose>, other: &BTreeMap<BsId, Pose>) -> Vec<(BsId, StationDelta)> {
    let ids: std::collections::BTreeSet<BsId> = shown.keys().chain(other.keys()).copied().collect_by_insert();
    ids.into_iter()
        .map(|id| {
            let d = match (shown.get(&id), other.get(&id)) {
                (Some(a), Some(b)) => StationDelta::Both {
                    position_m: (a.translation.vector - b.translation.vector).norm(),
                    rotation_rad: a.rotation.angle_to(&b.rotation),
                },
                (Some(_), None) => StationDelta::OnlyShown,
                _ => StationDelta::OnlyCompared,
            };
            (id, d)
        })
        .collect()
}

/// The largest position delta of the stations in both, m.
pub fn largest_move_m(deltas: &[(BsId, StationDelta)]) -> Option<f64> {
    deltas
        .iter()
        .filter_map(|(_, d)| match d {
            StationDelta::Both { position_m, .. } => Some(*position_m),
            _ => None,
        })
        .max_by(f64::total_cmp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn pose(x: f64, yaw_deg: f64) -> Pose {
        Pose::from_parts(
            Translation3::new(x, 1.0, 2.5),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians()),
        )
    }

    #[test]
    fn deltas_per_station_and_the_ones_only_one_side_has() {
        let shown: BTreeMap<BsId, Pose> = [(0, pose(0.0, 10.0)), (1, pose(3.0, 0.0)), (2, pose(1.0, 0.0))].into();
        let other: BTreeMap<BsId, Pose> = [(0, pose(0.0, 10.0)), (1, pose(3.012, 2.0)), (5, pose(0.0, 0.0))].into();
        let d = compare(&shown, &other);
        assert_eq!(d.iter().map(|x| x.0).collect::<Vec<_>>(), [0, 1, 2, 5]);
        match d[0].1 {
            StationDelta::Both { position_m, rotation_rad } => assert!(position_m < 1e-12 && rotation_rad < 1e-7),
            other => panic!("{other:?}"),
        }
        match d[1].1 {
            StationDelta::Both { position_m, rotation_rad } => {
                assert!((position_m - 0.012).abs() < 1e-9, "{position_m}");
                assert!((rotation_rad.to_degrees() - 2.0).abs() < 1e-9);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(d[2].1, StationDelta::OnlyShown);
        assert_eq!(d[3].1, StationDelta::OnlyCompared);
        assert!((largest_move_m(&d).unwrap() - 0.012).abs() < 1e-9);
        assert_eq!(largest_move_m(&[]), None);
    }
}
