//! A session that sees only one base station: both geometries, aligned.
//!
//! With one station the mirror ambiguity of IPPE (crate::ippe) cannot be
//! resolved by a second station, and nothing links the samples: each sample's
//! deck pose depends on the station alone, so the space samples add no
//! information about the station. cflib refuses such a session; we return
//! both candidate geometries in the world frame and let the user pick (the
//! one whose station is upright and above the floor is usually right).
//!
//! Per candidate (crate::initial::single_bs_candidates gives them in the raw
//! frame of the origin deck, one per IPPE solution of the origin sample):
//! the x-axis and xy-plane samples take the IPPE pose whose deck +Z is closer
//! to the origin deck's, then the usual alignment and scale (crate::align)
//! map the raw frame to the world. Precision is that of one sample seen by
//! one station: along the ray σ_pos ≈ σ·d²/ρ (centimetres at 3 m for static
//! noise), so the scale from the x-axis sample is uncertain by a few per cent.
//!
//! **Which one is right.** The reprojection errors of the two IPPE solutions
//! differ by about the noise and the station's tilt is arbitrary, so neither
//! decides. The reference decks do: they lie flat on the floor, so under
//! the right candidate every reference deck's +Z is the floor normal that
//! the reference *positions* define; under the mirror candidate the deck
//! orientations disagree with that plane. Candidates are ranked by
//! [`SingleBsGeometry::floor_tilt_rad`], the largest of those angles.
//! The two station poses themselves usually differ by less than the noise:
//! the alignment uses the reference positions only, and both IPPE solutions
//! put a deck at nearly the same place relative to the station (their
//! rotations differ, their translations barely), so in the world frame the
//! choice mostly concerns the deck orientations of the samples.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use nalgebra::{Point3, Vector3};

use crate::align::{compute_alignment, AlignError, Alignment};
use crate::initial::{single_bs_candidates, InitialError};
use crate::types::{BsId, Pose, SampleRole, Session};

/// One of the two world-frame geometries of a single-station session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SingleBsGeometry {
    /// The base station.
    pub bs: BsId,
    /// Its pose in the world frame.
    pub world_from_bs: Pose,
    /// The raw → world alignment of this candidate.
    pub alignment: Alignment,
    /// Reprojection RMS of the origin sample under this candidate, rad
    /// (both are usually equal within the noise: it does not decide).
    pub origin_reprojection_rms: f64,
    /// Height of the station above the floor, m.
    pub height_m: f64,
    /// Cosine of the angle between the station's +Z and the world +Z
    /// (1 = upright; negative = upside down).
    pub upright: f64,
    /// Largest angle between a reference deck's +Z and the world +Z, rad:
    /// near 0 for the right candidate (module docs).
    pub floor_tilt_rad: f64,
}

/// Why no single-station geometry could be made.
#[derive(Clone, Debug, PartialEq, Error)]
#[non_exhaustive]
pub enum SingleBsError {
    /// The candidates could not be formed (no origin, several stations, …).
    #[error(transparent)]
    Initial(#[from] InitialError),
    /// A reference sample does not see the station.
    #[error("the {role:?} sample (#{sample}) does not see {}", crate::describe::station_label(*.bs))]
    ReferenceNotSeen {
        /// Session index.
        sample: usize,
        /// Its role.
        role: SampleRole,
        /// The station.
        bs: BsId,
    },
    /// The reference samples do not define a frame.
    #[error("alignment: {0}")]
    Align(#[from] AlignError),
}

/// Both geometries of a single-station session in the world frame, the
/// more plausible one (smaller [`SingleBsGeometry::floor_tilt_rad`]) first. `reference_distance_m` is the x-axis sample's distance (1 m).
pub fn single_bs_geometries(
    session: &Session,
    reference_distance_m: f64,
) -> Result<Vec<SingleBsGeometry>, SingleBsError> {
    let candidates = single_bs_candidates(session)?;
    let mut out = Vec::with_capacity(candidates.len());
    for c in candidates {
        let position = |role: SampleRole| -> Result<Vec<Point3<f64>>, SingleBsError> {
            session
                .samples
                .iter()
                .enumerate()
                .filter(|(_, s)| s.role == role)
                .map(|(i, _)| {
                    c.world_from_cf
                        .get(i)
                        .copied()
                        .flatten()
                        .map(|p| Point3::from(p.translation.vector))
                        .ok_or(SingleBsError::ReferenceNotSeen { sample: i, role, bs: c.bs })
                })
                .collect()
        };
        let (x_axis, xy_plane) = (position(SampleRole::XAxis)?, position(SampleRole::XyPlane)?);
        let bs_position = Point3::from(c.world_from_bs.translation.vector);
        let alignment = compute_alignment(&Point3::origin(), &x_axis, &xy_plane, &[bs_position], reference_distance_m)?;
        let world_from_bs = alignment.pose(&c.world_from_bs);
        let floor_tilt_rad = session
            .samples
            .iter()
            .zip(&c.world_from_cf)
            .filter(|(s, _)| matches!(s.role, SampleRole::Origin | SampleRole::XAxis | SampleRole::XyPlane))
            .filter_map(|(_, p)| p.map(|p| (alignment.pose(&p).rotation * Vector3::z()).angle(&Vector3::z())))
            .fold(0.0, f64::max);
        out.push(SingleBsGeometry {
            bs: c.bs,
            world_from_bs,
            alignment,
            origin_reprojection_rms: c.origin_reprojection_rms,
            height_m: world_from_bs.translation.vector.z,
            upright: (world_from_bs.rotation * Vector3::z()).z,
            floor_tilt_rad,
        });
    }
    crate::ordered::sort_by(&mut out, |a, b| a.floor_tilt_rad.total_cmp(&b.floor_tilt_rad));
    Ok(out)
}
