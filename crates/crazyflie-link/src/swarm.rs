//! Writing one system — geometry and, when given, calibration — to several Crazyflies over
//! one dongle, one after the other, as cfcli's `swarm lh write` / `swarm lh check` do in
//! cflib's terms: for each URI, connect, plan the full-system write ([`crate::plan`], cflib's
//! lighthouse_config_manager.py `write_and_store_config`, which takes geometries and
//! calibrations), skip the drone when its RAM already holds exactly that system (the check,
//! by read-back of every geometry and calibration record), otherwise write, verify by
//! read-back and persist ([`Crazyflie::write_system_geometry`], the single write's path);
//! then close the link.
//!
//! One URI is one call of [`write_one`], so a caller decides what happens between drones
//! (the page reports each, and stops when the user cancels); a failure on one drone is that
//! drone's result and says nothing about the next.

use std::collections::BTreeMap;
use std::rc::Rc;

use futures::future::{select, Either};

use crate::client::{ClientOptions, Crazyflie, TocCache};
use crate::clock::SharedClock;
use crate::connection::{self, LinkOptions};
use crate::error::{ClientError, LinkError};
use crate::proto::{CalibrationRecord, GeometryRecord};
use crate::transport::UsbTransport;
use crate::uri::LinkUri;

/// What [`write_one`] did to one Crazyflie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SwarmOutcome {
    /// Every slot already held what would be written (geometry, and calibration when given):
    /// nothing was written.
    AlreadyMatching,
    /// Written, read back and persisted: the slots that now hold a geometry, and those whose
    /// earlier geometry was cleared (masks).
    Written {
        /// Slots given a geometry.
        written: u16,
        /// Slots whose old geometry was invalidated.
        cleared: u16,
        /// Slots whose geometry differed (new, changed or cleared). 0 when only calibrations
        /// differed: the geometry was then written again as it was (the full-system write
        /// always writes it).
        geometry_changed: u16,
        /// The calibration part, when calibrations were given.
        calibration: Option<CalibrationChange>,
    },
}

/// What a write of [`write_one`] did to the calibrations, when it was given some.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CalibrationChange {
    /// Slots given a calibration they did not hold.
    pub written: u16,
    /// Slots whose valid calibration was invalidated (not among those given, as cflib's
    /// write_and_store_config clears them).
    pub cleared: u16,
}

impl CalibrationChange {
    /// Every calibration already matched: none was written.
    pub fn matched(&self) -> bool {
        self.written == 0 && self.cleared == 0
    }
}

/// Why [`write_one`] failed on one Crazyflie.
// Exhaustive on purpose: the page maps each kind to its own error.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SwarmError {
    /// Opening the link (nothing answered, the dongle, the URI's settings).
    #[error("link: {0}")]
    Link(#[from] LinkError),
    /// Talking to the Crazyflie once connected (a part-way write says what RAM holds).
    #[error("{0}")]
    Client(#[from] ClientError),
    /// The Crazyflie runs another Lighthouse system than the geometry was solved for: a
    /// geometry used with the wrong model, so it is not written.
    #[error("the Crazyflie runs lighthouse.systemType {found}, the geometry is for {wanted}: not written")]
    WrongSystem {
        /// `lighthouse.systemType` the geometry was solved for.
        wanted: u8,
        /// What the Crazyflie has.
        found: u8,
    },
}

/// Connect to `uri` over `transport` (the dongle, which stays open for the next URI), and
/// write `geometries` — and `calibrations`, unless empty — as the whole system unless the
/// Crazyflie already has exactly it. Calibrations that already match are left alone (the
/// plan drops them); the geometry is always written when anything differs, since the
/// full-system write writes it. With `system` set, the parameter TOC is loaded (through
/// `cache`) and a Crazyflie running another `lighthouse.systemType` is refused before
/// anything is written. The link is closed before this returns, also on failure.
#[allow(clippy::too_many_arguments)] // one drone's whole write: each argument is needed
pub async fn write_one(
    uri: &LinkUri,
    transport: Rc<dyn UsbTransport>,
    clock: SharedClock,
    link: LinkOptions,
    opts: ClientOptions,
    geometries: &BTreeMap<u8, GeometryRecord>,
    calibrations: &BTreeMap<u8, CalibrationRecord>,
    system: Option<(u8, &dyn TocCache)>,
) -> Result<SwarmOutcome, SwarmError> {
    let parts = connection::open(uri, transport, clock.clone(), link).await?;
    let (cf, mut driver) = Crazyflie::new(parts, clock, opts);
    let body = async {
        cf.init().await?;
        if let Some((wanted, cache)) = system {
            cf.param_toc(cache, &mut |_| {}).await?;
            let found = cf.system_type().await?;
            if found != wanted {
                return Err(SwarmError::WrongSystem { wanted, found });
            }
        }
        // The single write's plan: every record read back and compared.
        let plan = cf.plan_system_write(geometries, calibrations).await?;
        let geometry_changed = plan.geometry_changes();
        let calibration_changed = plan.calibration_changes();
        if geometry_changed == 0 && calibration_changed == 0 {
            return Ok(SwarmOutcome::AlreadyMatching);
        }
        let calibration = plan.writes_calibrations().then(|| {
            let cleared = plan.calibration_cleared();
            CalibrationChange { written: calibration_changed & !cleared, cleared }
        });
        let plan = if calibration_changed == 0 { plan.without_calibrations() } else { plan };
        // write_system_geometry reads every record back and fails on a mismatch.
        cf.write_system_geometry(&plan).await?;
        Ok(SwarmOutcome::Written {
            written: plan.geometry_held(),
            cleared: plan.geometry_cleared(),
            geometry_changed,
            calibration,
        })
    };
    futures::pin_mut!(body);
    match select(&mut driver, body).await {
        Either::Left((end, body)) => {
            // The link ended under the body: the body's own error (a part-way write, say)
            // is the one that tells what happened, so let it finish.
            let _ = end;
            body.await
        }
        Either::Right((r, _)) => {
            cf.connection().close();
            driver.await;
            r
        }
    }
}
