//! What a capture gives back: a [`Captured`] sample with its raw packets and
//! warnings, or a [`Refusal`] that says why no sample was taken and what the
//! user should do. Both are data (serde), and their `Display` is the one
//! user-facing text, shared by the page and any other front end.

use std::collections::BTreeMap;
use std::fmt;

use lhgeo_formats::AnglePacket;
use lhgeo_geometry::{BsId, BsVectors, Sample, SampleRole, SystemType};
use serde::{Deserialize, Serialize};

/// The number a user reads for a base station: the 0-based channel + 1, as
/// cfclient's Lighthouse tab and the Crazyflie's docs label them.
pub fn station_label(bs: BsId) -> u16 {
    u16::from(bs) + 1
}

/// The role as a user reads it (and as cflib names the sample types).
pub fn role_label(role: SampleRole) -> &'static str {
    match role {
        SampleRole::Origin => "origin",
        SampleRole::XAxis => "x-axis",
        SampleRole::XyPlane => "xy-plane",
        SampleRole::Space => "space",
        SampleRole::Verification => "verification",
    }
}

fn system_label(t: SystemType) -> &'static str {
    match t {
        SystemType::Lh1 => "Lighthouse 1",
        SystemType::Lh2 => "Lighthouse 2",
    }
}

fn list(ids: &[BsId]) -> String {
    ids.iter().map(|b| station_label(*b).to_string()).collect::<Vec<_>>().join(", ")
}

/// Why a sample was not taken. Every variant's `Display` names the cause and
/// what to do; nothing is dropped without one of these.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Refusal {
    /// The sample sees fewer base stations than a pose needs (2: one station
    /// alone cannot relate this sample to the others, and the estimator
    /// refuses reference samples with fewer).
    TooFewStations {
        /// Role of the refused sample.
        role: SampleRole,
        /// Stations it does see (0-based ids).
        seen: Vec<BsId>,
        /// Stations needed.
        need: usize,
    },
    /// The x-axis sample shares no base station with the origin sample. The
    /// x-axis sample fixes the direction and scale of the room through its
    /// position relative to the origin; with no common station that relation
    /// exists only through other samples chained in later, so the solve
    /// right after it would fail and a bad chain would distort the scale.
    XAxisNotLinked {
        /// Stations the x-axis sample sees.
        x_axis: Vec<BsId>,
        /// Stations the origin sample sees.
        origin: Vec<BsId>,
    },
    /// No angle packet arrived within the capture's time.
    NothingReceived {
        /// Role of the refused sample.
        role: SampleRole,
        /// How long the capture waited, s.
        waited_s: f64,
    },
    /// The radio link dropped while the sample was being captured.
    LinkLost {
        /// Role of the refused sample.
        role: SampleRole,
    },
    /// The deck moved during a static capture: the spread of one station's
    /// angles exceeds what a resting deck shows.
    Moved {
        /// Role of the refused sample.
        role: SampleRole,
        /// The station with the largest spread.
        bs: BsId,
        /// Its robust spread, rad.
        spread_rad: f64,
        /// The limit, rad.
        limit_rad: f64,
    },
    /// The Crazyflie runs another Lighthouse system than the session's
    /// samples were taken in: one model cannot solve both.
    OtherSystem {
        /// Role of the refused sample.
        role: SampleRole,
        /// The session's system.
        session: SystemType,
        /// The Crazyflie's.
        drone: SystemType,
    },
}

impl Refusal {
    /// Role of the sample that was refused.
    pub fn role(&self) -> SampleRole {
        match self {
            Refusal::TooFewStations { role, .. }
            | Refusal::NothingReceived { role, .. }
            | Refusal::LinkLost { role }
            | Refusal::Moved { role, .. }
            | Refusal::OtherSystem { role, .. } => *role,
            Refusal::XAxisNotLinked { .. } => SampleRole::XAxis,
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::TooFewStations { role, seen, need } => {
                let role = role_label(*role);
                match seen.len() {
                    0 => write!(
                        f,
                        "The {role} sample sees no base station. Check that nothing covers the Lighthouse deck and \
                         that the base stations are on and face this spot, then capture again."
                    ),
                    n => {
                        let what = if n == 1 {
                            format!("only base station {}", list(seen))
                        } else {
                            format!("only {n} base stations ({})", list(seen))
                        };
                        write!(
                            f,
                            "The {role} sample sees {what}; at least {need} are needed to place it. Move the drone \
                             where the live view shows {need} or more stations receiving (or turn a station towards \
                             this spot), then capture again."
                        )
                    }
                }
            }
            Refusal::XAxisNotLinked { x_axis, origin } => write!(
                f,
                "The x-axis sample sees base station(s) {} but the origin sample saw {}: no station sees both, so \
                 the direction and scale of the room cannot be measured. Capture the x-axis where at least one of \
                 {} is also received, or capture the origin again.",
                list(x_axis),
                list(origin),
                list(origin)
            ),
            Refusal::NothingReceived { role, waited_s } => write!(
                f,
                "No angles arrived in {waited_s:.1} s for the {} sample. Check that the drone is connected, the \
                 Lighthouse deck is mounted and the base stations are on and in view, then capture again.",
                role_label(*role)
            ),
            Refusal::LinkLost { role } => write!(
                f,
                "The link to the Crazyflie was lost during the {} capture, so this sample was not taken; the \
                 samples captured before are kept. Reconnect and capture it again.",
                role_label(*role)
            ),
            Refusal::Moved { role, bs, spread_rad, limit_rad } => write!(
                f,
                "The drone moved during the {} capture (the angles from base station {} spread {:.2} mrad, a \
                 resting drone stays within {:.2} mrad). Put it down, keep it still and capture again.",
                role_label(*role),
                station_label(*bs),
                spread_rad * 1e3,
                limit_rad * 1e3
            ),
            Refusal::OtherSystem { role, session, drone } => write!(
                f,
                "The {} sample was not taken: the Crazyflie runs {} now, but this session's samples are of {}. \
                 Start a new session, or switch the Crazyflie's system back.",
                role_label(*role),
                system_label(*drone),
                system_label(*session)
            ),
        }
    }
}

impl std::error::Error for Refusal {}

/// Something about an accepted sample the user should know (data, not text).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum CaptureWarning {
    /// The station delivered fewer packets than the capture wanted; its
    /// average is used but noisier.
    FewPackets {
        /// Station.
        bs: BsId,
        /// Packets received.
        got: usize,
        /// Packets wanted.
        wanted: usize,
    },
    /// The station was seen but left out of the sample: too few good packets.
    StationLeftOut {
        /// Station.
        bs: BsId,
        /// Good packets received.
        got: usize,
        /// Good packets needed.
        needed: usize,
    },
    /// Packets of the station rejected as outliers (reflections, a bump).
    OutliersRejected {
        /// Station.
        bs: BsId,
        /// Packets rejected.
        rejected: usize,
        /// Packets received.
        of: usize,
    },
    /// Packets with a non-finite angle, ignored.
    InvalidPackets {
        /// Station.
        bs: BsId,
        /// Packets ignored.
        count: usize,
    },
}

impl fmt::Display for CaptureWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CaptureWarning::FewPackets { bs, got, wanted } => write!(
                f,
                "base station {} delivered only {got} of {wanted} packets; its average is noisier (check its line \
                 of sight)",
                station_label(*bs)
            ),
            CaptureWarning::StationLeftOut { bs, got, needed } => write!(
                f,
                "base station {} was left out of this sample: {got} good packet(s), {needed} needed",
                station_label(*bs)
            ),
            CaptureWarning::OutliersRejected { bs, rejected, of } => write!(
                f,
                "base station {}: {rejected} of {of} packets rejected as outliers (a reflection or a bump?)",
                station_label(*bs)
            ),
            CaptureWarning::InvalidPackets { bs, count } => {
                write!(f, "base station {}: {count} packet(s) with invalid angles ignored", station_label(*bs))
            }
        }
    }
}

/// Packet counts of one station in a capture.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StationCount {
    /// Packets received (inside the capture's window).
    pub received: usize,
    /// Packets that went into the sample's angles.
    pub used: usize,
    /// Packets rejected as outliers or invalid.
    pub rejected: usize,
}

/// A sample that was taken, with what it was made from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Captured {
    /// The sample (role, angles per station, time of its first packet).
    pub sample: Sample,
    /// The raw packets it was made from, in receive order (for the stream log).
    pub packets: Vec<AnglePacket>,
    /// Counts per station seen (also stations left out of the sample).
    pub per_bs: BTreeMap<BsId, StationCount>,
    /// What the user should know about it.
    pub warnings: Vec<CaptureWarning>,
}

/// The station-count rule every capture applies: `Err(TooFewStations)` when
/// `angles` has fewer than `need` stations.
pub fn check_stations(role: SampleRole, angles: &BTreeMap<BsId, BsVectors>, need: usize) -> Result<(), Refusal> {
    if angles.len() < need {
        Err(Refusal::TooFewStations { role, seen: angles.keys().copied().collect(), need })
    } else {
        Ok(())
    }
}
