//! Writing one system (geometry, and calibration when given) to several Crazyflies over one
//! simulated dongle, one URI after the other (`lhgeo_crazyflie_link::swarm::write_one`, what
//! cfcli's `swarm lh write/check` do): a drone that already holds the system is skipped, one
//! that differs is written and persisted, and a URI nobody answers fails on its own without
//! stopping the ones after it.

use std::collections::BTreeMap;

use lhgeo_crazyflie_link::client::NoTocCache;
use lhgeo_crazyflie_link::connection::run_until;
use lhgeo_crazyflie_link::proto::{CalibrationRecord, GeometryRecord};
use lhgeo_crazyflie_link::swarm::{write_one, CalibrationChange, SwarmError, SwarmOutcome};
use lhgeo_crazyflie_link::{ClientOptions, LinkError, LinkOptions, LinkUri, VirtualClock};
use lhgeo_crazyflie_sim::{calibration_record, CrazyflieOptions, Sim, SimOptions};

mod common;
use common::{connect, connect_uri, geometry, URI};

const SECOND: &str = "radio://0/80/2M/E7E7E7E7E8";
const NOBODY: &str = "radio://0/80/2M/E7E7E7E7E9";
/// The default address on another channel.
const THIRD: &str = "radio://0/90/2M/E7E7E7E7E7";

fn todays_geometry() -> BTreeMap<u8, GeometryRecord> {
    (0..2).map(|s| (s, geometry(s as f32))).collect()
}

#[test]
fn a_matching_drone_is_skipped_a_different_one_written_and_an_unreachable_uri_fails_alone() {
    let clock = VirtualClock::new();
    let sim = Sim::new(clock.shared(), SimOptions::default());
    let second = sim.add_crazyflie(CrazyflieOptions { address: [0xE7, 0xE7, 0xE7, 0xE7, 0xE8], ..Default::default() });
    let third = sim.add_crazyflie(CrazyflieOptions { channel: 90, ..Default::default() });
    let first = sim.crazyflie.clone();
    let c = clock.clone();
    let results = clock.run(async {
        // The first drone got today's system earlier (as the page's single write does).
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async { cf.store_system(&todays_geometry(), &BTreeMap::new()).await.unwrap() })
            .await
            .unwrap();
        let persists = (first.borrow().stats.persists, second.borrow().stats.persists, third.borrow().stats.persists);
        let mut out = Vec::new();
        for uri in [URI, NOBODY, SECOND, THIRD] {
            let uri: LinkUri = uri.parse().unwrap();
            let r = write_one(
                &uri,
                sim.radio_transport(),
                c.shared(),
                LinkOptions::default(),
                ClientOptions::default(),
                &todays_geometry(),
                &BTreeMap::new(),
                None,
            )
            .await;
            out.push(r);
        }
        (persists, out)
    });
    let ((first_persists, second_persists, third_persists), out) = results;
    assert_eq!(out[0], Ok(SwarmOutcome::AlreadyMatching), "{out:?}");
    assert!(
        matches!(&out[1], Err(SwarmError::Link(LinkError::NoCrazyflie(u))) if u.contains("E7E7E7E7E9")),
        "the unreachable URI is named: {out:?}"
    );
    let err = out[1].as_ref().unwrap_err().to_string();
    assert!(err.contains("no Crazyflie answers on") && err.contains("E7E7E7E7E9"), "{err}");
    // Slots 0-1 get a geometry; the default drone's slots 2-3 held one and are cleared.
    assert!(matches!(out[2], Ok(SwarmOutcome::Written { written: 0b11, .. })), "{out:?}");
    assert_eq!(first.borrow().stats.persists, first_persists, "the matching drone was not written");
    assert_eq!(second.borrow().stats.persists, second_persists + 1, "the other drone was persisted once");
    assert!(matches!(out[3], Ok(SwarmOutcome::Written { written: 0b11, .. })), "on another channel: {out:?}");
    assert_eq!(third.borrow().stats.persists, third_persists + 1);
    for s in 0..2u8 {
        let want = todays_geometry()[&s].to_bytes();
        assert_eq!(second.borrow().geometry_ram(s).unwrap()[..49], want[..49], "slot {s} in RAM");
        assert_eq!(second.borrow().geometry_flash(s).unwrap()[..49], want[..49], "slot {s} in flash");
    }
}

#[test]
fn a_drone_of_the_other_lighthouse_system_is_refused_before_anything_is_written() {
    let clock = VirtualClock::new();
    let sim = Sim::new(clock.shared(), SimOptions::default());
    let c = clock.clone();
    let r = clock.run(async {
        let uri: LinkUri = URI.parse().unwrap();
        write_one(
            &uri,
            sim.radio_transport(),
            c.shared(),
            LinkOptions::default(),
            ClientOptions::default(),
            &todays_geometry(),
            &BTreeMap::new(),
            Some((1, &NoTocCache)),
        )
        .await
    });
    assert_eq!(r, Err(SwarmError::WrongSystem { wanted: 1, found: 2 }));
    assert_eq!(sim.stats().persists, 0);
}

/// The calibrations the room's stations broadcast, as the first drone decoded them.
fn room_calibrations(sim: &Sim) -> BTreeMap<u8, CalibrationRecord> {
    let cf = sim.crazyflie.borrow();
    cf.opts.scene.room.calibrations.iter().map(|(&s, c)| (s, calibration_record(c))).collect()
}

#[test]
fn calibration_goes_with_the_geometry_is_skipped_once_it_matches_and_an_absent_drone_fails_alone() {
    let clock = VirtualClock::new();
    // No calibration arrives over the air during the test: each drone holds only what it
    // booted with and what is written.
    let quiet = CrazyflieOptions { ootx_delay: None, ..Default::default() };
    let sim = Sim::new(clock.shared(), SimOptions { crazyflie: quiet.clone(), ..Default::default() });
    // A drone fresh from the box: no geometry, no calibration.
    let fresh = CrazyflieOptions { calibrated_at_boot: false, ..quiet.clone() };
    let second = sim.add_crazyflie(CrazyflieOptions { address: [0xE7, 0xE7, 0xE7, 0xE7, 0xE8], ..fresh.clone() });
    let third = sim.add_crazyflie(CrazyflieOptions { channel: 90, ..fresh });
    let calibrations = room_calibrations(&sim);
    assert_eq!(calibrations.len(), 2);
    let c = clock.clone();
    let write = |uri: &'static str, calibrations: BTreeMap<u8, CalibrationRecord>| {
        let (sim, c) = (&sim, c.clone());
        async move {
            let uri: LinkUri = uri.parse().unwrap();
            let (link, opts) = (LinkOptions::default(), ClientOptions::default());
            write_one(&uri, sim.radio_transport(), c.shared(), link, opts, &todays_geometry(), &calibrations, None)
                .await
        }
    };
    let (first_run, second_run, third_drone) = clock.run(async {
        let mut first_run = Vec::new();
        for uri in [URI, NOBODY, SECOND] {
            first_run.push(write(uri, calibrations.clone()).await);
        }
        let persists = (sim.stats().persists, second.borrow().stats.persists);
        let mut second_run = Vec::new();
        for uri in [URI, NOBODY, SECOND] {
            second_run.push(write(uri, calibrations.clone()).await);
        }
        assert_eq!((sim.stats().persists, second.borrow().stats.persists), persists, "nothing written again");
        // The third drone got today's geometry alone earlier, and has an old station's
        // calibration in slot 3: only its calibrations differ.
        let geometry_only = write(THIRD, BTreeMap::new()).await;
        assert!(matches!(geometry_only, Ok(SwarmOutcome::Written { calibration: None, .. })), "{geometry_only:?}");
        let (cf, driver) = connect_uri(&sim, &c, &THIRD.parse().unwrap()).await.unwrap();
        let old = CalibrationRecord { uid: 9, valid: true, ..Default::default() };
        run_until(driver, async { cf.write_calibrations(&[(3, old)].into()).await.unwrap() }).await.unwrap();
        (first_run, second_run, write(THIRD, calibrations.clone()).await)
    });

    // The first drone decoded the calibrations itself: they already match; its geometry is new.
    let matched = Some(CalibrationChange::default());
    assert_eq!(
        first_run[0],
        Ok(SwarmOutcome::Written { written: 0b11, cleared: 0, geometry_changed: 0b11, calibration: matched }),
        "{first_run:?}"
    );
    assert!(matches!(&first_run[1], Err(SwarmError::Link(LinkError::NoCrazyflie(_)))), "{first_run:?}");
    let copied = Some(CalibrationChange { written: 0b11, cleared: 0 });
    assert_eq!(
        first_run[2],
        Ok(SwarmOutcome::Written { written: 0b11, cleared: 0, geometry_changed: 0b11, calibration: copied }),
        "the absent drone before it stopped nothing: {first_run:?}"
    );
    for s in 0..2u8 {
        let want = calibrations[&s].to_bytes();
        assert_eq!(second.borrow().calibration_ram(s), Some(want), "slot {s} in RAM");
        assert_eq!(second.borrow().calibration_flash(s), Some(want), "slot {s} in flash");
    }
    assert_eq!(second_run[0], Ok(SwarmOutcome::AlreadyMatching), "{second_run:?}");
    assert!(matches!(&second_run[1], Err(SwarmError::Link(LinkError::NoCrazyflie(_)))), "{second_run:?}");
    assert_eq!(second_run[2], Ok(SwarmOutcome::AlreadyMatching), "{second_run:?}");

    assert_eq!(
        third_drone,
        Ok(SwarmOutcome::Written {
            written: 0b11,
            cleared: 0,
            geometry_changed: 0,
            calibration: Some(CalibrationChange { written: 0b11, cleared: 0b1000 }),
        })
    );
    assert_eq!(third.borrow().calibration_ram(3).map(|c| c[60]), Some(0), "the old station's calibration is cleared");
    assert_eq!(third.borrow().calibration_flash(1), Some(calibrations[&1].to_bytes()));
}
