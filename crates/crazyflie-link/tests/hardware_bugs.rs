//! One regression test per behaviour that differed from the real firmware or
//! dongle. Each runs the whole stack against the simulator, which follows the
//! upstream sources cited in `src/sim/*.rs`; each failed before its fix.

use std::time::Duration;

use lhgeo_crazyflie_link::connection::{self, run_until};
use lhgeo_crazyflie_link::proto::Datarate;
use lhgeo_crazyflie_link::radio::scan_for_crazyflies;
use lhgeo_crazyflie_link::sim::{CrazyflieOptions, RadioPersonality, Sim, SimOptions};
use lhgeo_crazyflie_link::{ClientOptions, Crazyflie, LinkOptions, LinkUri, VirtualClock};

fn sim(clock: &VirtualClock, radio: RadioPersonality, crazyflie: CrazyflieOptions) -> Sim {
    Sim::new(clock.shared(), SimOptions { radio, crazyflie, ..Default::default() })
}

/// Open `uri`, read the protocol version, close.
fn connect_and_init(sim: &Sim, clock: &VirtualClock, uri: &str) -> Result<u8, String> {
    let uri: LinkUri = uri.parse().unwrap();
    let c = clock.clone();
    clock.run(async move {
        let parts = connection::open(&uri, sim.radio_transport(), c.shared(), LinkOptions::default())
            .await
            .map_err(|e| e.to_string())?;
        let (cf, driver) = Crazyflie::new(parts, c.shared(), ClientOptions::default());
        let v = run_until(driver, cf.init()).await.map_err(|e| e.to_string())?.map_err(|e| e.to_string())?;
        Ok(v)
    })
}

#[test]
fn crazyradio2_inline_rate_byte_bug_1m_crazyflie_is_reachable_and_scans_report_the_true_rate() {
    for rate in [Datarate::R1M, Datarate::R2M] {
        let clock = VirtualClock::new();
        let s = sim(&clock, RadioPersonality::Radio2, CrazyflieOptions { datarate: rate, ..Default::default() });
        let uri = format!("radio://0/80/{}/E7E7E7E7E7", rate.as_str());
        assert!(connect_and_init(&s, &clock, &uri).is_ok(), "{uri} over a Crazyradio 2.0");

        let clock = VirtualClock::new();
        let s = sim(&clock, RadioPersonality::Radio2, CrazyflieOptions { datarate: rate, ..Default::default() });
        let found = clock.run(scan_for_crazyflies(s.radio_transport(), clock.shared(), [0xE7; 5])).unwrap();
        let found: Vec<String> = found.iter().map(|u| u.to_string()).collect();
        assert_eq!(found, vec![uri.clone()], "scan over a Crazyradio 2.0");
    }
    let _ = Duration::ZERO;
}
