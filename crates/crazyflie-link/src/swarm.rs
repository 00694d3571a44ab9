//! Writing one geometry to several Crazyflies over one dongle, one after the other, as
//! cfcli's `swarm lh write` / `swarm lh check` do in cflib's terms: for each URI, connect,
//! plan the full-system write ([`crate::plan`], cflib's
//! lighthouse_config_manager.py `write_and_store_config`), skip the drone when its RAM
//! already holds exactly that system (the check), otherwise write, verify by read-back and
//! persist ([`Crazyflie::write_system_geometry`]); then close the link.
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
use crate::plan::SlotChange;
use crate::proto::GeometryRecord;
use crate::transport::UsbTransport;
use crate::uri::LinkUri;

/// What [`write_one`] did to one Crazyflie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SwarmOutcome {
    /// Every slot already held what would be written: nothing was written.
    AlreadyMatching,
    /// Written, read back and persisted: the slots that now hold a geometry, and those whose
    /// earlier geometry was cleared (masks).
    Written {
        /// Slots given a geometry.
        written: u16,
        /// Slots whose old geometry was invalidated.
        cleared: u16,
    },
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
/// write `geometries` as the whole system unless the Crazyflie already has exactly it.
/// With `system` set, the parameter TOC is loaded (through `cache`) and a Crazyflie running
/// another `lighthouse.systemType` is refused before anything is written. The link is
/// closed before this returns, also on failure.
pub async fn write_one(
    uri: &LinkUri,
    transport: Rc<dyn UsbTransport>,
    clock: SharedClock,
    link: LinkOptions,
    opts: ClientOptions,
    geometries: &BTreeMap<u8, GeometryRecord>,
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
        let plan = cf.plan_geometry_write(geometries).await?;
        let mask = |f: fn(&SlotChange) -> bool| {
            plan.slots
                .iter()
                .filter(|s| f(&s.change))
                .fold(0u16, |m, s| m | 1u16.checked_shl(u32::from(s.slot)).unwrap_or(0))
        };
        // Empty slots stay empty either way: only a slot that would change counts.
        if mask(|c| !matches!(c, SlotChange::Unchanged | SlotChange::Empty)) == 0 {
            return Ok(SwarmOutcome::AlreadyMatching);
        }
        // write_system_geometry reads every record back and fails on a mismatch.
        cf.write_system_geometry(&plan).await?;
        Ok(SwarmOutcome::Written {
            written: mask(|c| !matches!(c, SlotChange::Cleared | SlotChange::Empty)),
            cleared: mask(|c| matches!(c, SlotChange::Cleared)),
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
