//! Core data types shared by every layer: measurements, samples, poses,
//! calibration. These are the vocabulary of the file formats, the worker
//! boundary and the solver.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

/// Base-station id: the 0-based Lighthouse channel (0..=15). The UI shows `id + 1`.
pub type BsId = u8;

/// Highest number of base stations the wire formats can address (ids 0..=15).
pub const MAX_BASE_STATIONS: usize = 16;

/// A rigid transform `a_from_b` (rotation + translation, metres).
pub type Pose = Isometry3<f64>;

/// LH1-style angles of one sensor seen from one base station, radians, in
/// the base-station frame: `horizontal = atan2(y, x)`, `vertical = atan2(z, x)`
/// of the sensor position (x, y, z) in that frame. 0 is straight ahead;
/// horizontal is positive to the left (+Y), vertical positive up (+Z).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lh1Angles {
    /// Horizontal angle, rad.
    pub horizontal: f64,
    /// Vertical angle, rad.
    pub vertical: f64,
}

/// The four sensors' angles from one base station, sensor order 0..=3 as on
/// the Lighthouse deck (see [`DeckGeometry`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BsVectors(pub [Lh1Angles; 4]);

impl BsVectors {
    /// The eight angles as `[h0, v0, h1, v1, h2, v2, h3, v3]`, rad.
    pub fn to_array(&self) -> [f64; 8] {
        let a = &self.0;
        std::array::from_fn(|k| if k % 2 == 0 { a[k / 2].horizontal } else { a[k / 2].vertical })
    }

    /// From [`BsVectors::to_array`]'s layout.
    pub fn from_array(x: &[f64; 8]) -> Self {
        BsVectors(std::array::from_fn(|i| Lh1Angles { horizontal: x[2 * i], vertical: x[2 * i + 1] }))
    }
}

/// What a sample is for. Mirrors cflib's `LhCfPoseSampleType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SampleRole {
    /// The deck at the desired world origin; fixes the gauge.
    Origin,
    /// The deck on +X at the reference distance (default 1 m); fixes direction and scale.
    XAxis,
    /// The deck anywhere on the floor plane (z = 0), off the X axis.
    XyPlane,
    /// A free sample anywhere in the flight volume.
    Space,
    /// Recorded like a space sample but never used by the estimate; only evaluated.
    Verification,
}

/// One angle packet of a sample with the time it was measured: the four
/// sensors' calibrated LH1 angles from base station `bs` at `time_s`
/// (seconds, the same clock as [`Sample::time_s`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimedObservation {
    /// Base-station id.
    pub bs: BsId,
    /// Measurement (or receive) time, s.
    pub time_s: f64,
    /// Calibrated angles of the four sensors.
    pub angles: BsVectors,
    /// LH2: when each sweep crossed each sensor, `[sensor][first, second]`,
    /// s relative to `time_s` (crate::model::lh2_sweep_offsets_s): the two
    /// sweeps of a packet are ≈ 6.5 ms apart. None when unknown (LH1,
    /// sources without the rotor timing); the packet is then one instant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep_offsets_s: Option<[[f64; 2]; 4]>,
}

/// One physical position of the deck: per base station, the four sensors'
/// calibrated LH1 angles.
///
/// A sample grouped from a stream of a moving deck also keeps every packet
/// it was made of with its own time ([`Sample::observations`]); the motion
/// model of the estimator (crate::motion) uses them. `angles` stays the
/// one-pose-per-sample view (one packet per station) everything else reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// What the sample is for.
    pub role: SampleRole,
    /// Calibrated angles keyed by base-station id (sorted, deterministic).
    pub angles: BTreeMap<BsId, BsVectors>,
    /// Receive time of the first packet of the sample, seconds, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
    /// Every packet of the sample in time order, repeated stations
    /// included; empty when the times are unknown (cflib session files,
    /// averaged static samples).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub observations: Vec<TimedObservation>,
}

impl Sample {
    /// A sample without per-packet times.
    pub fn new(role: SampleRole, angles: BTreeMap<BsId, BsVectors>, time_s: Option<f64>) -> Self {
        Sample { role, angles, time_s, observations: Vec::new() }
    }

    /// Spread of the packet times (last − first), s; 0 without times.
    pub fn time_span_s(&self) -> f64 {
        let mut it = self.observations.iter().map(|o| o.time_s);
        match it.next() {
            None => 0.0,
            Some(t0) => {
                let (lo, hi) = it.fold((t0, t0), |(lo, hi), t| (lo.min(t), hi.max(t)));
                hi - lo
            }
        }
    }
}

/// Positions of the four sensors on the deck, in the cf frame, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeckGeometry {
    /// `sensor_in_cf` for sensors 0..=3.
    pub sensors: [Point3<f64>; 4],
}

impl Default for DeckGeometry {
    /// The Bitcraze Lighthouse deck: 30 mm along X, 15 mm along Y, in the
    /// firmware's sensor order.
    fn default() -> Self {
        DeckGeometry {
            sensors: [
                Point3::new(-0.015, 0.0075, 0.0),
                Point3::new(-0.015, -0.0075, 0.0),
                Point3::new(0.015, 0.0075, 0.0),
                Point3::new(0.015, -0.0075, 0.0),
            ],
        }
    }
}

/// All samples of a calibration session plus the deck they were taken with.
/// The order inside each role is the order the user recorded them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Session {
    /// Deck sensor positions.
    pub deck: DeckGeometry,
    /// Samples in recording order; their `role` says what each is for.
    pub samples: Vec<Sample>,
}

/// One sweep's LH2 calibration parameters (OOTX frame), as stored by the
/// Crazyflie and in cflib's system-config YAML. Radians / unitless.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CalibrationSweep {
    pub phase: f64,
    pub tilt: f64,
    pub curve: f64,
    pub gibmag: f64,
    pub gibphase: f64,
    pub ogeemag: f64,
    pub ogeephase: f64,
}

/// Calibration of one base station: two sweeps and the station's uid.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub sweeps: [CalibrationSweep; 2],
    pub uid: u32,
}

/// Lighthouse generation of the whole system (`lighthouse.systemType`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum SystemType {
    /// Lighthouse V1 (value 1).
    Lh1,
    /// Lighthouse V2 (value 2), the default.
    #[default]
    Lh2,
}

/// A system configuration: what a Crazyflie needs to fly (cflib's
/// `lighthouse_system_configuration` file, the Lighthouse memory).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SystemConfig {
    pub system_type: SystemType,
    /// `world_from_bs` of each base station.
    pub geometries: BTreeMap<BsId, Pose>,
    pub calibrations: BTreeMap<BsId, Calibration>,
}

#[cfg(test)]
mod bs_vectors_tests {
    use super::*;

    #[test]
    fn the_flat_layout_round_trips_and_interleaves_sweeps() {
        let v = BsVectors(std::array::from_fn(|i| Lh1Angles { horizontal: i as f64, vertical: 10.0 + i as f64 }));
        let a = v.to_array();
        assert_eq!(a, [0.0, 10.0, 1.0, 11.0, 2.0, 12.0, 3.0, 13.0]);
        assert_eq!(BsVectors::from_array(&a), v);
    }
}
