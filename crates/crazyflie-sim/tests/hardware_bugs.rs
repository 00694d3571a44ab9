//! One regression test per behaviour that differed from the real firmware or
//! dongle. Each runs the whole stack against the simulator, which follows the
//! upstream sources cited in `lhgeo-crazyflie-sim`; each failed before its fix.

use std::collections::BTreeMap;
use std::time::Duration;

use futures::StreamExt;
use lhgeo_crazyflie_link::clock::timeout;
use lhgeo_crazyflie_link::connection::{self, run_until};
use lhgeo_crazyflie_link::proto::{DataRate, GeometryRecord, Value};
use lhgeo_crazyflie_link::radio::scan_for_crazyflies;
use lhgeo_crazyflie_link::{
    ClientOptions, Clock, Crazyflie, LinkError, LinkOptions, LinkUri, SlotChange, VirtualClock,
};
use lhgeo_crazyflie_sim::{CrazyflieOptions, FirmwareRelease, LinkFaults, RadioPersonality, Sim, SimOptions};

mod common;
use common::{connect_uri, geometry, matched_samples};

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
        Ok(v.get())
    })
}

#[test]
fn crazyradio2_inline_rate_byte_bug_1m_crazyflie_is_reachable_and_scans_report_the_true_rate() {
    for rate in [DataRate::Rate1M, DataRate::Rate2M] {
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
}

/// Connect through a dongle with `faults`, set 30 params to distinct values and
/// return (host-confirmed uplink packets, packets the Crazyflie really got, values ok).
fn write_params_through(faults: LinkFaults, link: LinkOptions) -> (u64, u64, bool) {
    let clock = VirtualClock::new();
    let s = Sim::new(clock.shared(), SimOptions { faults, ..Default::default() });
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let host = clock.run(async {
        let parts = connection::open(&uri, s.radio_transport(), c.shared(), link).await.unwrap();
        let (cf, driver) = Crazyflie::new(parts, c.shared(), ClientOptions::default());
        run_until(driver, async {
            cf.init().await.unwrap();
            for i in 0..30u8 {
                cf.param_set(&format!("sim.gain{i:02}"), Value::F32(100.0 + i as f32)).await.unwrap();
            }
            cf.link_stats().uplink_packets
        })
        .await
        .unwrap()
    });
    let cf = s.crazyflie.borrow();
    let ok = (0..30u8).all(|i| cf.param("sim", &format!("gain{i:02}")) == Some(Value::F32(100.0 + i as f32)));
    (host, cf.stats.uplink_delivered, ok)
}

#[test]
fn slow_bulk_in_desync_late_dongle_answers_neither_lose_nor_duplicate_uplink_packets() {
    // Answers 400 ms late (longer than the old 250 ms abort) and 1.3 s late (past the
    // transfer timeout: aborted, and the late answer must then be drained, not read as the
    // next transaction's ack). With loss both ways, an off-by-one ack makes safelink
    // advance on the wrong packet. (A 1.3 s silence is more than the default 1 s link
    // timeout, so that case runs with a longer one.)
    for (delay, link_timeout) in [(400, 1000), (1300, 3000)] {
        let delay = Duration::from_millis(delay);
        let link = LinkOptions { link_timeout: Duration::from_millis(link_timeout), ..Default::default() };
        let faults = LinkFaults {
            uplink_loss: 0.2,
            ack_loss: 0.2,
            late_answers: (1..8).map(|k| (k * 150, delay)).collect(),
            seed: 5,
            ..Default::default()
        };
        let (host, delivered, ok) = write_params_through(faults, link);
        assert_eq!(host, delivered, "uplink packets confirmed vs received, answers {delay:?} late");
        assert!(ok, "param values after late answers of {delay:?}");
    }
}

#[test]
fn unbounded_safelink_enable_a_silent_dongle_fails_after_ten_tries() {
    let clock = VirtualClock::new();
    let faults = LinkFaults { silent: true, ..Default::default() };
    let s = Sim::new(clock.shared(), SimOptions { faults, ..Default::default() });
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let c = clock.clone();
    let r = clock.run(async move {
        let open = connection::open(&uri, s.radio_transport(), c.shared(), LinkOptions::default());
        timeout(&c, Duration::from_secs(120), open).await
    });
    match r {
        Some(Err(LinkError::DongleNotAnswering { attempts })) => assert_eq!(attempts, 10),
        Some(Err(e)) => panic!("wrong error {e}"),
        Some(Ok(_)) => panic!("opened a link through a silent dongle"),
        None => panic!("open still running after 120 s"),
    }
}

#[test]
fn log_start_v2_on_old_firmware_status_stream_falls_back_to_v1_with_10ms_units() {
    for release in FirmwareRelease::ALL {
        let clock = VirtualClock::new();
        let s = sim(&clock, RadioPersonality::Radio2, CrazyflieOptions::release(release));
        let c = clock.clone();
        let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
        let (version, times) = clock.run(async {
            let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
            run_until(driver, async {
                let v = cf.init().await.unwrap();
                let stream = cf.bs_status_stream(Duration::from_millis(100)).await.unwrap();
                let statuses: Vec<_> = stream.take(5).collect().await;
                (v, statuses.iter().map(|s| s.timestamp_ms).collect::<Vec<_>>())
            })
            .await
            .unwrap()
        });
        assert_eq!(version.get(), release.protocol(), "the [0x00, i32] reply of {release:?}");
        assert_eq!(times.len(), 5, "{release:?}");
        for w in times.windows(2) {
            assert_eq!(w[1] - w[0], 100, "status period on {release:?}: {times:?}");
        }
    }
}

#[test]
fn writing_a_geometry_leaves_stale_slots_valid_now_every_slot_is_written_and_persisted() {
    let clock = VirtualClock::new();
    let s = sim(&clock, RadioPersonality::Radio2, CrazyflieOptions::default());
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let plan = clock.run(async {
        let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
        run_until(driver, async {
            // An earlier set-up used channel 4 (slot 3).
            let old: BTreeMap<u8, GeometryRecord> = [(0, geometry(9.0)), (3, geometry(7.0))].into();
            let mask = cf.write_geometries(&old).await.unwrap();
            cf.persist(mask, 0).await.unwrap();
            // Today's solve has slots 0 and 1.
            let new: BTreeMap<u8, GeometryRecord> = [(0, geometry(1.0)), (1, geometry(2.0))].into();
            let plan = cf.plan_geometry_write(&new).await.unwrap();
            cf.store_system(&new, &BTreeMap::new()).await.unwrap();
            plan
        })
        .await
        .unwrap()
    });
    let changes: Vec<SlotChange> = plan.slots.iter().map(|s| s.change).collect();
    assert!(
        matches!(changes[0], SlotChange::Changed { position_delta_m, .. } if (position_delta_m - 8.0).abs() < 1e-6)
    );
    assert_eq!(changes[1..], [SlotChange::New, SlotChange::Empty, SlotChange::Cleared]);
    let mut cf = s.crazyflie.borrow_mut();
    let valid = |b: Option<[u8; 52]>| b.is_some_and(|b| b[48] != 0);
    assert!(!valid(cf.geometry_ram(3)), "stale slot 3 still valid in RAM");
    assert!(!valid(cf.geometry_flash(3)), "stale slot 3 still valid in flash");
    cf.reboot();
    let after: Vec<bool> = (0..4).map(|i| valid(cf.geometry_ram(i))).collect();
    assert_eq!(after, vec![true, true, false, false], "valid slots after a reboot");
}

#[test]
fn system_type_switch_without_light_is_pending_and_refuses_writes_until_the_wipe_is_visible() {
    use lhgeo_crazyflie_link::client::WipeAcknowledged;
    use lhgeo_crazyflie_link::ClientError;
    use lhgeo_crazyflie_protocol::lighthouse::SystemType;
    use lhgeo_crazyflie_sim::DeckPath;
    use lhgeo_geometry::Pose;
    let clock = VirtualClock::new();
    let s = sim(&clock, RadioPersonality::Radio2, CrazyflieOptions::default());
    // The deck is far from every base station: no light, no deck frames.
    let away = DeckPath::Fixed(Pose::translation(100.0, 0.0, 0.0));
    let home = s.crazyflie.borrow().opts.scene.deck.clone();
    s.crazyflie.borrow_mut().set_deck_path(away);
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let cf_model = s.crazyflie.clone();
    let (switch, early_write, late_write) = clock.run(async {
        let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
        run_until(driver, async {
            let switch = cf.set_system_type(SystemType::Lh1, WipeAcknowledged::erases_geometry_and_calibration()).await;
            let early = cf.write_geometries(&[(0, geometry(1.0))].into()).await.map(|_| ());
            // Light again: the firmware applies the new type and wipes.
            cf_model.borrow_mut().set_deck_path(home);
            c.sleep(Duration::from_millis(300)).await;
            let late = cf.write_geometries(&[(0, geometry(1.0))].into()).await.map(|_| ());
            c.sleep(Duration::from_secs(2)).await;
            (switch, early, late)
        })
        .await
        .unwrap()
    });
    assert_eq!(switch, Err(ClientError::SystemTypePending { wanted: 1 }));
    assert_eq!(early_write, Err(ClientError::SystemTypePending { wanted: 1 }));
    assert_eq!(late_write, Ok(()));
    let cf = s.crazyflie.borrow();
    assert_eq!(cf.applied_system_type(), 1);
    assert!(cf.geometry_ram(0).is_some_and(|g| g[48] == 1), "the geometry written after the switch survives");
}

#[test]
fn matched_stream_delivers_incomplete_groups_and_rewrites_its_settings_at_every_start() {
    use lhgeo_crazyflie_sim::Scene;
    let clock = VirtualClock::new();
    // Four stations in view, but the Crazyflie's queue only takes three best-effort packets:
    // the fourth packet of every group is dropped, as the firmware's crtpSendPacket() does.
    let opts = CrazyflieOptions { scene: Scene::ring(4), tx_queue: 3, ..Default::default() };
    let s = sim(&clock, RadioPersonality::Radio2, opts);
    {
        // An earlier session left other settings behind.
        let mut cf = s.crazyflie.borrow_mut();
        cf.set_param_by_name("locSrv", "minBsLhMtchStm", Value::U8(3));
        cf.set_param_by_name("locSrv", "maxTimeLhMtchStm", Value::U8(5));
    }
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let groups = clock.run(async {
        let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
        run_until(driver, async {
            let stream = cf.matched_stream();
            cf.set_matched_stream(255).await.unwrap();
            stream.take_until(c.sleep(Duration::from_secs(1))).collect::<Vec<_>>().await
        })
        .await
        .unwrap()
    });
    let cf = s.crazyflie.borrow();
    assert_eq!(cf.param("locSrv", "minBsLhMtchStm"), Some(Value::U8(2)));
    assert_eq!(cf.param("locSrv", "maxTimeLhMtchStm"), Some(Value::U8(25)));
    assert!(cf.stats.downlink_dropped > 0, "the scenario drops packets");
    let groups = matched_samples(&groups);
    assert!(groups.len() >= 5, "incomplete groups of 3 of 4 stations are delivered: {}", groups.len());
    assert!(
        groups.iter().all(|g| g.angles.len() == 3),
        "{:?}",
        groups.iter().map(|g| g.angles.len()).collect::<Vec<_>>()
    );
}

#[test]
fn matched_stream_is_offered_only_from_firmware_2025_09() {
    use lhgeo_crazyflie_link::client::Feature;
    use lhgeo_crazyflie_link::ClientError;
    for release in FirmwareRelease::ALL {
        let clock = VirtualClock::new();
        let s = sim(&clock, RadioPersonality::Radio2, CrazyflieOptions::release(release));
        let c = clock.clone();
        let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
        let r = clock.run(async {
            let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
            run_until(driver, cf.set_matched_stream(1)).await.unwrap()
        });
        if release.protocol() >= 10 {
            assert_eq!(r, Ok(()), "{release:?}");
        } else {
            assert_eq!(
                r,
                Err(ClientError::Unsupported { feature: Feature::MatchedAngleStream, found: release.protocol() }),
                "{release:?}"
            );
        }
    }
}

#[test]
fn simulator_follows_the_firmware_log_blocks_reset_on_link_loss_and_einval_before_eacces() {
    use lhgeo_crazyflie_link::ClientError;
    let clock = VirtualClock::new();
    let s = sim(&clock, RadioPersonality::Radio2, CrazyflieOptions::default());
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let (blocks, set_by_name) = clock.run(async {
        let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
        run_until(driver, async {
            let _status = cf.bs_status_stream(Duration::from_millis(100)).await.unwrap();
            // A read-only u16 written as a u8: the firmware checks the type first.
            let r = cf.param_set_by_name("lighthouse", "bsAvailable", Value::U8(1)).await;
            (s.crazyflie.borrow().log_blocks(), r)
        })
        .await
        .unwrap()
    });
    assert_eq!(blocks, 1);
    assert_eq!(set_by_name, Err(ClientError::Device { op: "param set by name", errno: 22 }));
    // The host went away (driver dropped): the first block tick after 1 s of silence resets.
    let mut cf = s.crazyflie.borrow_mut();
    let now = clock.now();
    cf.advance(now + Duration::from_millis(1500));
    assert_eq!(cf.log_blocks(), 0, "log blocks reset after link loss");
    assert_eq!(cf.tx_len(), 0, "CRTP queues flushed");
}

#[test]
fn log_start_v2_answered_enoexec_is_retried_as_v1() {
    // A build that reports protocol 12 but has no START_BLOCK_V2.
    let clock = VirtualClock::new();
    let opts = CrazyflieOptions { log_start_v2: Some(false), ..Default::default() };
    let s = sim(&clock, RadioPersonality::Radio2, opts);
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let times = clock.run(async {
        let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
        run_until(driver, async {
            let stream = cf.log_stream(&["gyro.z"], Duration::from_millis(30)).await.unwrap();
            stream.take(3).map(|r| r.timestamp_ms).collect::<Vec<_>>().await
        })
        .await
        .unwrap()
    });
    assert_eq!(times.len(), 3);
    assert!(times.windows(2).all(|w| w[1] - w[0] == 30), "{times:?}");
}

#[test]
fn system_type_written_by_an_earlier_session_without_light_is_not_reported_unchanged() {
    use lhgeo_crazyflie_link::client::WipeAcknowledged;
    use lhgeo_crazyflie_link::ClientError;
    use lhgeo_crazyflie_protocol::lighthouse::SystemType;
    use lhgeo_crazyflie_sim::DeckPath;
    use lhgeo_geometry::Pose;
    let clock = VirtualClock::new();
    let s = sim(&clock, RadioPersonality::Radio2, CrazyflieOptions::default());
    {
        let mut cf = s.crazyflie.borrow_mut();
        cf.set_deck_path(DeckPath::Fixed(Pose::translation(100.0, 0.0, 0.0)));
        // Written, never applied: the deck has seen no light since.
        cf.set_param_by_name("lighthouse", "systemType", Value::U8(1));
    }
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let r = clock.run(async {
        let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
        run_until(driver, cf.set_system_type(SystemType::Lh1, WipeAcknowledged::erases_geometry_and_calibration()))
            .await
            .unwrap()
    });
    assert_eq!(r, Err(ClientError::SystemTypePending { wanted: 1 }));
    assert_eq!(s.crazyflie.borrow().applied_system_type(), 2);
}
