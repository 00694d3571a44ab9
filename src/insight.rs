//! What the insight plots of a result show, computed without the page
//! (drawn by `ui::insight`): the crossing-beam error histogram, and how many
//! base stations see each part of the room.
//!
//! Frames: world (room) metres; a station's `world_from_bs` maps its own
//! frame, +X along the optical axis, +Y horizontal and +Z vertical across
//! the sweep, into the world.

use lhgeo_geometry::{BsId, Pose, SystemType};
use nalgebra::Point3;

use crate::messages::JobResult;
use crate::view3d::{half_fov, in_range};

/// cfclient marks a sample's crossing-beam error red above this, m (the
/// 3D view colours by the same line).
pub use crate::view3d::BAD_BEAM_M as BEAM_LIMIT_M;
/// The deck uses at most this many stations at once.
pub const DECK_MAX_STATIONS: usize = 4;
/// Coverage is evaluated on a grid of at most this many cells per side.
pub const COVERAGE_CELLS: usize = 40;

/// Counts of samples per crossing-beam error bin.
#[derive(Clone, Debug, PartialEq)]
pub struct Histogram {
    /// Width of a bin, mm; bin `i` holds [i·w, (i+1)·w).
    pub bin_mm: f64,
    /// Samples per bin; the last bin also holds every larger error.
    pub counts: Vec<usize>,
    /// Samples with an error at or above [`BEAM_LIMIT_M`].
    pub over_limit: usize,
    /// Samples counted.
    pub total: usize,
}

/// The smallest of 1, 2, 5 × 10ⁿ at or above `x` (> 0).
fn nice(x: f64) -> f64 {
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * p).find(|v| *v >= x * (1.0 - 1e-12)).unwrap_or(10.0 * p)
}

/// The crossing-beam errors of the used samples in about 20 bins that reach
/// past cfclient's 10 mm line, or past the 95th percentile when most
/// samples are worse than that; `None` when no sample has one.
pub fn beam_histogram(r: &JobResult) -> Option<Histogram> {
    let mut mm: Vec<f64> = r
        .samples
        .iter()
        .filter_map(|s| s.crossing_beam_m)
        .filter(|e| e.is_finite() && *e >= 0.0)
        .map(|e| e * 1e3)
        .collect();
    if mm.is_empty() {
        return None;
    }
    mm.sort_unstable_by(f64::total_cmp);
    let p95 = mm[(mm.len() - 1) * 95 / 100];
    let top = p95.max(1.5 * BEAM_LIMIT_M * 1e3);
    let bin_mm = nice(top / 20.0);
    let n = (top / bin_mm).ceil() as usize;
    let mut counts = vec![0; n];
    for e in &mm {
        counts[((e / bin_mm) as usize).min(n - 1)] += 1;
    }
    let over_limit = mm.iter().filter(|e| **e >= BEAM_LIMIT_M * 1e3).count();
    Some(Histogram { bin_mm, counts, over_limit, total: mm.len() })
}

/// How many stations see each cell of a horizontal slice of the room.
#[derive(Clone, Debug, PartialEq)]
pub struct Coverage {
    /// Height of the slice, m.
    pub height_m: f64,
    /// World x, y of the first cell's corner, m.
    pub origin_m: [f64; 2],
    /// Side of a cell, m.
    pub cell_m: f64,
    pub nx: usize,
    pub ny: usize,
    /// Stations that see each cell's centre, row by row (y, then x).
    pub counts: Vec<u8>,
}

impl Coverage {
    /// Stations that see cell (`ix`, `iy`).
    pub fn at(&self, ix: usize, iy: usize) -> u8 {
        self.counts[iy * self.nx + ix]
    }

    /// Share of the cells that at least `k` stations see.
    pub fn share_seen_by(&self, k: u8) -> f64 {
        self.counts.iter().filter(|c| **c >= k).count() as f64 / self.counts.len().max(1) as f64
    }
}

/// Whether `p` (world) lies in the field of view of the station at
/// `world_from_bs`. Range is not modelled: a station's light reaches
/// further than most rooms.
pub fn sees(world_from_bs: &Pose, system: SystemType, p: &Point3<f64>) -> bool {
    let q = world_from_bs.inverse_transform_point(p);
    let (h, v) = half_fov(system);
    q.x > 0.0 && q.y.atan2(q.x).abs() <= h && q.z.atan2(q.x).abs() <= v
}

/// The stations' coverage of the slice at `height_m` over the room their
/// positions span (the floor area between them); `None` without two
/// stations in range.
pub fn coverage(r: &JobResult, height_m: f64) -> Option<Coverage> {
    let stations: Vec<(BsId, &Pose)> = r
        .world_from_bs
        .iter()
        .filter(|(_, p)| {
            in_range(p.translation.vector.into()).is_some() && p.rotation.coords.iter().all(|c| c.is_finite())
        })
        .map(|(id, p)| (*id, p))
        .collect();
    if stations.len() < 2 {
        return None;
    }
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for (_, p) in &stations {
        for k in 0..2 {
            lo[k] = lo[k].min(p.translation.vector[k]);
            hi[k] = hi[k].max(p.translation.vector[k]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    if span < 0.5 {
        return None;
    }
    let cell_m = nice(span / COVERAGE_CELLS as f64).max(0.1);
    let nx = (((hi[0] - lo[0]) / cell_m).ceil() as usize).max(1);
    let ny = (((hi[1] - lo[1]) / cell_m).ceil() as usize).max(1);
    let mut counts = Vec::with_capacity(nx * ny);
    for iy in 0..ny {
        for ix in 0..nx {
            let p = Point3::new(lo[0] + (ix as f64 + 0.5) * cell_m, lo[1] + (iy as f64 + 0.5) * cell_m, height_m);
            let n = stations.iter().filter(|(_, q)| sees(q, r.system_type, &p)).count();
            counts.push(n.min(u8::MAX as usize) as u8);
        }
    }
    Some(Coverage { height_m, origin_m: lo, cell_m, nx, ny, counts })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{Outcome, SampleRow};
    use lhgeo_geometry::SampleRole;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn result(stations: Vec<(BsId, Pose)>, beams_mm: &[f64]) -> JobResult {
        JobResult {
            samples_used: beams_mm.len(),
            world_from_bs: stations.into_iter().collect(),
            samples: beams_mm
                .iter()
                .enumerate()
                .map(|(index, e)| SampleRow {
                    index,
                    role: SampleRole::Space,
                    position_m: None,
                    stations: vec![],
                    rejected: None,
                    rejected_stations: vec![],
                    crossing_beam_m: Some(e / 1e3),
                    residual_rms_rad: None,
                })
                .collect(),
            ..JobResult::empty("t", Outcome::Solved { termination: None })
        }
    }

    /// A station at `at` (world) whose optical axis (+X) points at `target`,
    /// its +Z as close to world up as that allows.
    fn looking(at: [f64; 3], target: [f64; 3]) -> Pose {
        let x = (Vector3::from(target) - Vector3::from(at)).normalize();
        let y = Vector3::z().cross(&x).normalize();
        let z = x.cross(&y);
        let r = UnitQuaternion::from_matrix(&nalgebra::Matrix3::from_columns(&[x, y, z]));
        Pose::from_parts(Translation3::from(Vector3::from(at)), r)
    }

    #[test]
    fn nice_steps_are_1_2_5() {
        assert_eq!(nice(0.7), 1.0);
        assert_eq!(nice(1.0), 1.0);
        assert_eq!(nice(1.3), 2.0);
        assert_eq!(nice(3.0), 5.0);
        assert!((nice(0.012) - 0.02).abs() < 1e-15);
        assert_eq!(nice(60.0), 100.0);
    }

    #[test]
    fn histogram_counts_every_sample_once_and_reaches_past_the_red_line() {
        let beams = [0.2, 0.4, 0.9, 1.1, 3.0, 9.99, 10.0, 12.0, 80.0];
        let h = beam_histogram(&result(vec![], &beams)).unwrap();
        assert_eq!(h.total, beams.len());
        assert_eq!(h.counts.iter().sum::<usize>(), beams.len());
        assert_eq!(h.over_limit, 3, "10.0, 12.0 and 80.0 mm are at or above 10 mm");
        assert!(h.bin_mm * h.counts.len() as f64 >= 15.0, "{h:?}");
        assert_eq!(h.counts[0], beams.iter().filter(|e| **e < h.bin_mm).count(), "{h:?}");
        assert_eq!(*h.counts.last().unwrap(), 1, "80 mm lands in the last bin: {h:?}");
    }

    #[test]
    fn histogram_widens_when_most_samples_are_bad() {
        let beams: Vec<f64> = (0..100).map(|i| 20.0 + i as f64).collect();
        let h = beam_histogram(&result(vec![], &beams)).unwrap();
        assert!(h.bin_mm * h.counts.len() as f64 >= 114.0, "reaches the 95th percentile: {h:?}");
        assert!(h.counts.len() <= 25, "{h:?}");
        assert_eq!(h.over_limit, 100);
    }

    #[test]
    fn no_histogram_without_crossing_beam_errors() {
        assert_eq!(beam_histogram(&result(vec![], &[])), None);
        assert_eq!(beam_histogram(&result(vec![], &[f64::NAN])), None);
    }

    #[test]
    fn a_station_sees_what_is_in_front_within_its_field_of_view() {
        let q = looking([0.0, 0.0, 2.0], [3.0, 0.0, 2.0]);
        let ahead = Point3::new(3.0, 0.0, 2.0);
        assert!(sees(&q, SystemType::Lh2, &ahead));
        assert!(!sees(&q, SystemType::Lh2, &Point3::new(-3.0, 0.0, 2.0)), "behind");
        // 70° to the side is inside LH2's ±75°, not inside LH1's ±60°
        let side = Point3::new(70f64.to_radians().cos(), 70f64.to_radians().sin(), 2.0);
        assert!(sees(&q, SystemType::Lh2, &side));
        assert!(!sees(&q, SystemType::Lh1, &side));
        // 60° down is outside LH2's ±55° vertical field
        let below = Point3::new(60f64.to_radians().cos(), 0.0, 2.0 - 60f64.to_radians().sin());
        assert!(!sees(&q, SystemType::Lh2, &below));
    }

    #[test]
    fn corner_stations_facing_the_centre_cover_the_room() {
        let corners = [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]];
        let stations: Vec<(BsId, Pose)> =
            corners.iter().enumerate().map(|(i, c)| (i as BsId, looking([c[0], c[1], 2.5], [0.0, 0.0, 0.0]))).collect();
        let c = coverage(&result(stations.clone(), &[]), 1.0).unwrap();
        assert!(c.nx * c.ny <= COVERAGE_CELLS * COVERAGE_CELLS);
        assert_eq!(c.at(c.nx / 2, c.ny / 2), 4, "the centre sees all four");
        assert!(c.share_seen_by(2) > 0.9, "{c:?}");
        // turn station 0 away from the room: the cells near it lose one
        let mut away = stations;
        away[0].1 = looking([-2.0, -2.0, 2.5], [-5.0, -5.0, 2.5]);
        let c2 = coverage(&result(away, &[]), 1.0).unwrap();
        assert_eq!(c2.at(c2.nx / 2, c2.ny / 2), 3);
        assert!(c2.counts.iter().zip(&c.counts).all(|(a, b)| a <= b));
    }

    #[test]
    fn no_coverage_without_two_stations_in_range() {
        let one = vec![(0, looking([0.0, 0.0, 2.0], [1.0, 0.0, 0.0]))];
        assert_eq!(coverage(&result(one, &[]), 1.0), None);
        let far = vec![
            (0, looking([0.0, 0.0, 2.0], [1.0, 0.0, 0.0])),
            (1, Pose::from_parts(Translation3::new(1e300, 0.0, 0.0), UnitQuaternion::identity())),
        ];
        assert_eq!(coverage(&result(far, &[]), 1.0), None);
    }
}
