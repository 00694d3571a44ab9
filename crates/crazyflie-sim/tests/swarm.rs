//! Writing one geometry to several Crazyflies over one simulated dongle, one URI after the
//! other (`lhgeo_crazyflie_link::swarm::write_one`, what cfcli's `swarm lh write/check` do):
//! a drone that already holds the system is skipped, one that differs is written and
//! persisted, and a URI nobody answers fails on its own without stopping the ones after it.

use std::collections::BTreeMap;

use lhgeo_crazyflie_link::client::NoTocCache;
use lhgeo_crazyflie_link::connection::run_until;
use lhgeo_crazyflie_link::proto::GeometryRecord;
use lhgeo_crazyflie_link::swarm::{write_one, SwarmError, SwarmOutcome};
use lhgeo_crazyflie_link::{ClientOptions, LinkError, LinkOptions, LinkUri, VirtualClock};
use lhgeo_crazyflie_sim::{CrazyflieOptions, Sim, SimOptions};

mod common;
use common::{connect, geometry, URI};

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
            Some((1, &NoTocCache)),
        )
        .await
    });
    assert_eq!(r, Err(SwarmError::WrongSystem { wanted: 1, found: 2 }));
    assert_eq!(sim.stats().persists, 0);
}
