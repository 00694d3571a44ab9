//! "Station N may have moved": after a geometry is written, the page keeps
//! taking samples from the angle stream and asks the worker how well they
//! fit that geometry, station by station (`SolverRequest::Check`). A station
//! whose angles now fit much worse than when the geometry was solved was
//! probably knocked or re-mounted — the counterpart of SteamVR's "base
//! station may have moved". (A replaced station shows in the firmware's own
//! calibration bookkeeping instead, `RadioState::health`.) Pure; host-tested.
//!
//! The test: a station's residual RMS over at least [`MIN_SAMPLES`] new
//! samples above [`MOVED_FACTOR`] times its RMS in the solve and above
//! [`MOVED_FLOOR_RAD`]. A station 1 cm off at 3 m misfits by some 3 mrad,
//! against tens of µrad of sensor noise, so the margin is wide; the floor
//! keeps a noise-free solve (a simulator) from flagging noise.

use lhgeo_geometry::describe::station_label;
use lhgeo_geometry::BsId;

use crate::messages::{JobResult, StationCheck};

/// New samples a station needs before it is judged.
pub const MIN_SAMPLES: usize = 5;
/// How many times its solve's residual RMS a station may misfit by.
pub const MOVED_FACTOR: f64 = 4.0;
/// Below this residual RMS no station is flagged, rad.
pub const MOVED_FLOOR_RAD: f64 = 3e-4;
/// Seconds between two samples taken for the check.
pub const EVERY_S: f64 = 1.0;
/// The newest samples kept for the check.
pub const WINDOW: usize = 20;
/// New samples between two checks.
pub const CHECK_AFTER: usize = 5;

/// The stations that may have moved since `result` was solved, with what
/// the user reads for each.
pub fn moved(result: &JobResult, checks: &[StationCheck]) -> Vec<(BsId, String)> {
    checks
        .iter()
        .filter(|c| c.samples >= MIN_SAMPLES)
        .filter_map(|c| {
            let solved = result.base_stations.iter().find(|b| b.id == c.bs)?.residual_rms_rad?;
            let limit = (solved * MOVED_FACTOR).max(MOVED_FLOOR_RAD);
            (c.residual_rms_rad > limit).then(|| {
                (
                    c.bs,
                    format!(
                        "{}{} may have moved: its angles fit the geometry on the Crazyflie {:.0}× worse than when it \
                         was solved ({:.0} µrad RMS over the last {} samples, {:.0} µrad then). Check its mount; \
                         capture new samples and write the new solution.",
                        station_label(c.bs),
                        if c.singled_out { "" } else { " (or the station seen with it: two alone cannot tell which)" },
                        c.residual_rms_rad / solved.max(1e-12),
                        c.residual_rms_rad * 1e6,
                        c.samples,
                        solved * 1e6
                    ),
                )
            })
        })
        .collect()
}
