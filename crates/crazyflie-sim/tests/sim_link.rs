//! The whole stack (Crazyradio reset, safelink poll loop, client) against the
//! simulated Crazyradio + Crazyflie, in virtual time.

use std::collections::BTreeMap;
use std::rc::Rc;
use std::time::Duration;

use futures::StreamExt;
use lhgeo_crazyflie_link::client::{MemoryTocCache, Progress, ProtocolVersion, SystemTypeChange, WipeAcknowledged};
use lhgeo_crazyflie_link::connection::{self, run_until, LinkKind};
use lhgeo_crazyflie_link::proto::{GeometryRecord, Value};
use lhgeo_crazyflie_link::transport::TransportError;
use lhgeo_crazyflie_link::{
    ClientError, ClientOptions, Clock, Crazyflie, LinkError, LinkOptions, LinkUri, VirtualClock,
};
use lhgeo_crazyflie_sim::{CrazyflieOptions, LinkFaults, Scene, Sim, SimOptions};
use lhgeo_formats::grouping::{average_static, AnglePacket, GroupingOptions};
use lhgeo_geometry::SampleRole;

mod common;
use common::{connect, connect_uri, matched_samples, run_to_end, URI};

/// A distinct valid geometry per slot.
fn geometry(slot: u8) -> GeometryRecord {
    common::geometry(1.0 + f32::from(slot))
}

fn sim_with(uplink_loss: f64, ack_loss: f64, cf: CrazyflieOptions, clock: &VirtualClock) -> Sim {
    Sim::new(
        clock.shared(),
        SimOptions {
            faults: LinkFaults { uplink_loss, ack_loss, seed: 11, ..Default::default() },
            crazyflie: cf,
            ..Default::default()
        },
    )
}

#[test]
fn thirty_percent_loss_both_ways_toc_angles_geometry_persist_without_dup_or_loss() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.3, 0.3, CrazyflieOptions { scene: Scene::ring(4), ..Default::default() }, &clock);
    let c = clock.clone();
    let cache = MemoryTocCache::default();
    let (host_stats, angles, toc_len, progress_calls) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.expect("connect");
        assert_eq!(cf.connection().kind(), LinkKind::RadioSafelink);
        run_until(driver, async {
            assert_eq!(cf.init().await.unwrap().get(), 12);
            let mut calls = Vec::new();
            let toc = cf.param_toc(&cache, &mut |p: Progress| calls.push(p)).await.unwrap();
            // Angle stream for one virtual second.
            let mut stream = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let t0 = c.now();
            let mut angles = Vec::new();
            while c.now() - t0 < Duration::from_secs(1) {
                angles.push(stream.next().await.unwrap());
            }
            cf.set_angle_stream(false).await.unwrap();
            // Geometry write + read-back + persist.
            let geos: BTreeMap<u8, GeometryRecord> = (0..4).map(|s| (s, geometry(s))).collect();
            cf.store_system(&geos, &BTreeMap::new()).await.unwrap();
            let back = match cf.read_geometries().await {
                Ok(b) => b,
                Err(e) => panic!(
                    "{e:?} host {:?} sim {:?} txq {} t {:?}",
                    cf.link_stats(),
                    sim.stats(),
                    sim.crazyflie.borrow().tx_len(),
                    c.now()
                ),
            };
            assert_eq!(back, (0..4).map(geometry).collect::<Vec<_>>());
            // Quiesce: let in-flight packets and stragglers of the stream settle.
            c.sleep(Duration::from_millis(300)).await;
            while let Some(Some(a)) = futures::FutureExt::now_or_never(stream.next()) {
                angles.push(a);
            }
            (cf.link_stats(), angles, toc.items.len(), calls)
        })
        .await
        .expect("link stayed up")
    });
    let sim_stats = sim.stats();
    let radio = sim.radio.stats();
    println!("host {host_stats:?}\nsim {sim_stats:?}\nradio {radio:?}\nangles {}", angles.len());
    // The loss really happened.
    assert!(radio.uplink_lost > 100 && radio.acks_lost > 100, "{radio:?}");
    assert!(host_stats.resends > 100, "{host_stats:?}");
    // Safelink: every uplink packet delivered exactly once, every downlink packet received exactly once.
    assert!(sim_stats.uplink_duplicates > 0, "lost acks caused resends that safelink suppressed");
    assert_eq!(host_stats.uplink_packets, sim_stats.uplink_delivered, "{host_stats:?} {sim_stats:?}");
    assert_eq!(host_stats.downlink_packets, sim_stats.downlink_popped, "{host_stats:?} {sim_stats:?}");
    // TOC complete with progress.
    assert_eq!(toc_len, 10 + 40);
    assert_eq!(progress_calls.last().map(|p| (p.done, p.total)), Some((50, 50)));
    // Angle stream: 4 base stations × 50 Hz, nothing dropped in the Crazyflie.
    assert_eq!(sim_stats.downlink_dropped, 0);
    assert_eq!(angles.len() as u64, sim_stats.angles_generated);
    assert!(angles.len() >= 190, "got {} angle packets", angles.len());
    // Persisted.
    let cfm = sim.crazyflie.borrow();
    for s in 0..4 {
        assert_eq!(cfm.geometry_flash(s).map(|g| g[..49].to_vec()), Some(geometry(s).to_bytes().to_vec()));
    }
    assert_eq!(cfm.stats.persists, 1);
}

#[test]
fn disconnect_in_the_middle_of_a_write_persists_nothing_and_a_retry_succeeds() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    let geos: BTreeMap<u8, GeometryRecord> = (0..2).map(|s| (s, geometry(s))).collect();
    // Unplug after the 4th memory write packet (slot 1, second chunk).
    sim.crazyflie.borrow_mut().disconnect_after_mem_writes = Some(4);
    let first = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_to_end(driver, cf.store_system(&geos, &BTreeMap::new())).await
    });
    use lhgeo_crazyflie_link::{PersistState, RamState, SlotState};
    let states = [RamState::Verified, RamState::Unknown, RamState::Untouched, RamState::Untouched];
    assert_eq!(
        first,
        Err(ClientError::PartialWrite {
            restoring: false,
            slots: (0..4).map(|i| SlotState { slot: i, geometry: states[i as usize], calibration: None }).collect(),
            persisted: PersistState::NotPersisted,
            cause: Box::new(ClientError::Link(LinkError::Transport(TransportError::Disconnected))),
        })
    );
    {
        let cfm = sim.crazyflie.borrow();
        assert_eq!(cfm.stats.persists, 0);
        assert!((0..4).all(|s| cfm.geometry_flash(s).is_none()), "nothing persisted");
        assert_eq!(cfm.geometry_ram(1).unwrap()[48], 0, "half-written slot is not valid");
    }
    sim.radio.replug();
    let second = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async { cf.store_system(&geos, &BTreeMap::new()).await }).await
    });
    assert_eq!(second, Ok(Ok(())));
    let cfm = sim.crazyflie.borrow();
    assert_eq!(cfm.stats.persists, 1);
    for s in 0..2 {
        assert_eq!(cfm.geometry_flash(s).map(|g| g[..49].to_vec()), Some(geometry(s).to_bytes().to_vec()));
    }
}

#[test]
fn sixteen_base_stations_at_50_hz_flow_in_real_virtual_time_without_drops() {
    let clock = VirtualClock::new();
    let cf_opts = CrazyflieOptions { slots: 16, scene: Scene::ring(16), ..Default::default() };
    let sim = sim_with(0.0, 0.0, cf_opts, &clock);
    let c = clock.clone();
    let secs = 3u64;
    let (per_bs, lag) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let mut stream = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let t0 = c.now();
            let mut per_bs = BTreeMap::<u8, u32>::new();
            let mut max_lag = Duration::ZERO;
            while c.now() - t0 < Duration::from_secs(secs) {
                let a = stream.next().await.unwrap();
                *per_bs.entry(a.packet.base_station).or_default() += 1;
                max_lag = max_lag.max(a.time - t0);
            }
            (per_bs, max_lag)
        })
        .await
        .unwrap()
    });
    let st = sim.stats();
    assert_eq!(st.downlink_dropped, 0, "{st:?}");
    assert_eq!(per_bs.len(), 16, "{per_bs:?}");
    for (&bs, &n) in &per_bs {
        assert!((n as i64 - 50 * secs as i64).abs() <= 2, "bs {bs}: {n} packets in {secs} s");
    }
    assert!(lag <= Duration::from_millis(secs * 1000 + 5));
    let total: u32 = per_bs.values().sum();
    assert!(total as u64 + 16 >= st.angles_generated, "received {total} of {}", st.angles_generated);
}

#[test]
fn params_set_get_by_name_and_read_only_and_cache() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.1, 0.1, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    let cache = MemoryTocCache::default();
    clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let mut cached = None;
            cf.param_toc(&cache, &mut |p| cached = Some(p.cached)).await.unwrap();
            assert_eq!(cached, Some(false));
            assert_eq!(cf.param_get("lighthouse.systemType").await.unwrap(), Value::U8(2));
            cf.param_set("sim.gain03", Value::F32(4.25)).await.unwrap();
            assert_eq!(cf.param_get("sim.gain03").await.unwrap(), Value::F32(4.25));
            assert_eq!(
                cf.param_set("deck.bcLighthouse4", Value::U8(0)).await,
                Err(ClientError::ReadOnly("deck.bcLighthouse4".into()))
            );
            assert_eq!(cf.param_get("no.such").await, Err(ClientError::NotFound("no.such".into())));
            cf.param_set_by_name("locSrv", "enLhAngleStream", Value::U8(1)).await.unwrap();
            assert_eq!(cf.param_get("locSrv.enLhAngleStream").await.unwrap(), Value::U8(1));
            assert_eq!(
                cf.param_set_by_name("locSrv", "nope", Value::U8(1)).await,
                Err(ClientError::NotFound("locSrv.nope".into()))
            );
            assert_eq!(
                cf.param_set_by_name("lighthouse", "systemType", Value::U16(1)).await,
                Err(ClientError::Device { op: "param set by name", errno: 22 })
            );
        })
        .await
        .unwrap();
    });
    // Second connection: TOC from the cache, keyed by CRC.
    assert_eq!(cache.entries.borrow().len(), 1);
    clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let mut cached = None;
            let toc = cf.param_toc(&cache, &mut |p| cached = Some(p.cached)).await.unwrap();
            assert_eq!(cached, Some(true));
            assert!(toc.get("locSrv.enLhAngleStream").is_some());
        })
        .await
        .unwrap();
    });
}

#[test]
fn read_calibrations_status_log_and_system_type_wipe_is_acknowledged_and_verified() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let (_, n) = cf.lighthouse_memory().await.unwrap();
            assert_eq!(n, 4);
            let cals = cf.read_calibrations().await.unwrap();
            assert_eq!(cals.iter().map(|c| c.valid).collect::<Vec<_>>(), vec![true, true, false, false]);
            let truth =
                lhgeo_crazyflie_sim::calibration_record(&sim.crazyflie.borrow().opts.scene.room.calibrations[&1]);
            assert_eq!(cals[1], truth);
            cf.write_geometries(&[(0, geometry(0))].into_iter().collect()).await.unwrap();
            cf.log_reset().await.unwrap();
            let mut status = cf.bs_status_stream(Duration::from_millis(100)).await.unwrap();
            let s = status.next().await.unwrap().values;
            assert_eq!(
                (s.bs_available.0, s.bs_cal_val.0, s.bs_geo_val.0, s.bs_active.0),
                (0x000F, 0b11, 0b01, s.bs_receive.0 & 0b01)
            );
            // Same type: nothing happens.
            assert_eq!(
                cf.set_system_type(
                    lhgeo_crazyflie_protocol::lighthouse::SystemType::Lh2,
                    WipeAcknowledged::erases_geometry_and_calibration()
                )
                .await,
                Ok(SystemTypeChange::Unchanged)
            );
            assert!(cf.read_geometries().await.unwrap()[0].valid);
            // Changing it wipes RAM geometry; the call reports it.
            let r = cf
                .set_system_type(
                    lhgeo_crazyflie_protocol::lighthouse::SystemType::Lh1,
                    WipeAcknowledged::erases_geometry_and_calibration(),
                )
                .await;
            assert_eq!(r, Ok(SystemTypeChange::Changed { wiped: true }));
            assert_eq!(cf.system_type().await.unwrap(), 1);
        })
        .await
        .unwrap();
    });
}

#[test]
fn direct_usb_link_runs_the_same_client() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    let usb = sim.usb.clone();
    clock.run(async {
        let parts =
            connection::open(&"usb://0".parse().unwrap(), sim.usb_transport(), c.shared(), LinkOptions::default())
                .await
                .unwrap();
        let (cf, driver) = Crazyflie::new(parts, c.shared(), ClientOptions::default());
        run_until(driver, async {
            assert_eq!(cf.init().await.unwrap().get(), 12);
            let data = cf.mem_read(0, 0x0F0, 40, &mut |_| {}).await.unwrap();
            assert_eq!(data, (0xF0..0x118u32).map(|a| (a & 0xFF) as u8).collect::<Vec<_>>());
            cf.store_system(&[(2, geometry(2))].into_iter().collect(), &BTreeMap::new()).await.unwrap();
            let mut stream = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let a = stream.next().await.unwrap();
            assert!(a.packet.base_station < 2);
        })
        .await
        .unwrap();
    });
    assert!(usb.crtp_on_usb());
    assert!(sim.crazyflie.borrow().geometry_flash(2).is_some());
}

#[test]
fn link_loss_is_detected_and_reported() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    let r = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        let radio = sim.radio.clone();
        let end = run_until(driver, async {
            cf.init().await.unwrap();
            radio.set_loss(1.0, 0.0); // Crazyflie switched off
            let r = cf.param_toc(&lhgeo_crazyflie_link::client::NoTocCache, &mut |_| {}).await;
            c.sleep(Duration::from_secs(5)).await;
            r
        })
        .await;
        (end, cf.connection().status(), c.now())
    });
    match r {
        (Ok(Err(ClientError::Link(LinkError::LinkLost(_)))), _, _) | (Err(LinkError::LinkLost(_)), _, _) => {}
        other => panic!("{other:?}"),
    }
    assert!(r.2 < Duration::from_secs(3), "detected within ~1 s: {:?}", r.2);
}

#[test]
fn stale_in_and_sniffer_mode_are_cleared_on_open() {
    let clock = VirtualClock::new();
    let faults =
        LinkFaults { stale_in: vec![vec![0x01, 0x21, 0x99]], start_in_sniffer_mode: true, ..Default::default() };
    let sim = Sim::new(clock.shared(), SimOptions { faults, ..Default::default() });
    let c = clock.clone();
    let v = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, cf.init()).await
    });
    assert_eq!(v, Ok(Ok(ProtocolVersion(12))));
    assert_eq!(sim.radio.inline_mode(), 2);
    let _ = Rc::new(());
}

#[test]
fn scanning_finds_the_crazyflie_on_its_channel_and_rate() {
    use lhgeo_crazyflie_link::proto::DataRate;
    use lhgeo_crazyflie_link::radio::scan_for_crazyflies;
    use lhgeo_crazyflie_sim::RadioPersonality;
    for (personality, channel, rate, expect) in [
        (RadioPersonality::Radio2, 80, DataRate::Rate2M, "radio://0/80/2M/E7E7E7E7E7"),
        (RadioPersonality::Pa, 110, DataRate::Rate250K, "radio://0/110/250K/E7E7E7E7E7"),
        // A Crazyradio 2.0 cannot reach channel 110 (> 100) or 250K.
        (RadioPersonality::Radio2, 110, DataRate::Rate2M, ""),
    ] {
        let clock = VirtualClock::new();
        let cf = CrazyflieOptions { channel, datarate: rate, ..Default::default() };
        let sim = Sim::new(clock.shared(), SimOptions { radio: personality, crazyflie: cf, ..Default::default() });
        let found = clock.run(scan_for_crazyflies(sim.radio_transport(), clock.shared(), [0xE7; 5])).unwrap();
        let found: Vec<String> = found.iter().map(|u| u.to_string()).collect();
        let want: Vec<String> = if expect.is_empty() { vec![] } else { vec![expect.to_string()] };
        assert_eq!(found, want, "{personality:?}");
    }
}

#[test]
fn crazyradio2_refuses_channels_above_100_and_a_pa_connects_there() {
    let clock = VirtualClock::new();
    let cf = CrazyflieOptions { channel: 110, ..Default::default() };
    let sim = Sim::new(clock.shared(), SimOptions { crazyflie: cf, ..Default::default() });
    let uri: LinkUri = "radio://0/110/2M/E7E7E7E7E7".parse().unwrap();
    let r = clock.run(connection::open(&uri, sim.radio_transport(), clock.shared(), LinkOptions::default()));
    assert!(matches!(r, Err(LinkError::UnsupportedSetting { channel: 110, datarate: "2M" })));
    // A PA reaches it.
    let clock = VirtualClock::new();
    let sim = Sim::new(
        clock.shared(),
        SimOptions {
            radio: lhgeo_crazyflie_sim::RadioPersonality::Pa,
            crazyflie: CrazyflieOptions { channel: 110, ..Default::default() },
            ..Default::default()
        },
    );
    let c = clock.clone();
    let v = clock.run(async {
        let (cf, driver) = connect_uri(&sim, &c, &"radio://0/110/2M/E7E7E7E7E7".parse().unwrap()).await.unwrap();
        run_until(driver, cf.init()).await
    });
    assert_eq!(v, Ok(Ok(ProtocolVersion(12))));
}

#[test]
fn nothing_on_the_channel_is_no_crazyflie_after_the_link_timeout() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let r = clock.run(connection::open(
        &"radio://0/42/2M/E7E7E7E7E7".parse().unwrap(),
        sim.radio_transport(),
        clock.shared(),
        LinkOptions::default(),
    ));
    assert!(matches!(r, Err(LinkError::NoCrazyflie(ref u)) if u == "radio://0/42/2M/E7E7E7E7E7"));
    assert!(clock.now() >= Duration::from_secs(1) && clock.now() < Duration::from_millis(1100));
}

#[test]
fn a_write_that_reads_back_wrong_is_not_persisted() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    sim.crazyflie.borrow_mut().corrupt_mem_writes = 1;
    let c = clock.clone();
    let r = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, cf.store_system(&[(1, geometry(1))].into_iter().collect(), &BTreeMap::new())).await
    });
    // Every slot is written (slot 0 first, as the invalid record), so slot 0 reads back wrong,
    // and the write stops there.
    use lhgeo_crazyflie_link::{PersistState, RamState, SlotState};
    let states = [RamState::ReadBackDiffers, RamState::Untouched, RamState::Untouched, RamState::Untouched];
    assert_eq!(
        r,
        Ok(Err(ClientError::PartialWrite {
            restoring: false,
            slots: (0..4).map(|i| SlotState { slot: i, geometry: states[i as usize], calibration: None }).collect(),
            persisted: PersistState::NotPersisted,
            cause: Box::new(ClientError::VerifyFailed { what: "geometry", slot: 0 }),
        }))
    );
    assert_eq!(sim.crazyflie.borrow().stats.persists, 0);
    assert!(sim.crazyflie.borrow().geometry_flash(1).is_none());
}

#[test]
fn calibration_is_written_verified_and_persisted_with_its_own_mask() {
    use lhgeo_crazyflie_sim::calibration_record;
    let clock = VirtualClock::new();
    let sim = sim_with(0.2, 0.2, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    let mut cal = calibration_record(&lhgeo_geometry::Calibration { uid: 0xCAFE, ..Default::default() });
    cal.sweeps[1].tilt = 0.05;
    let r = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            cf.store_system(&[(3, geometry(3))].into_iter().collect(), &[(3, cal)].into_iter().collect()).await?;
            cf.read_calibrations().await
        })
        .await
    });
    let cals = r.unwrap().unwrap();
    assert_eq!(cals[3], cal);
    let cfm = sim.crazyflie.borrow();
    assert_eq!(cfm.calibration_flash(3), Some(cal.to_bytes()));
    // Every slot is persisted, the ones not given as invalid records.
    assert!(cfm.geometry_flash(3).is_some_and(|g| g[48] == 1));
    assert!(cfm.geometry_flash(0).is_some_and(|g| g[48] == 0));
    assert!(cfm.calibration_flash(0).is_some_and(|c| c[60] == 0));
}

#[test]
fn typed_errors_persist_failure_slot_range_no_deck_and_protocol_version() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions { persist_fails: true, ..Default::default() }, &clock);
    let c = clock.clone();
    let r = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let a = cf.store_system(&[(0, geometry(0))].into_iter().collect(), &BTreeMap::new()).await;
            let b = cf.write_geometries(&[(4, geometry(4))].into_iter().collect()).await;
            (a, b)
        })
        .await
    });
    use lhgeo_crazyflie_link::{PersistState, RamState, SlotState};
    let persist_failed = ClientError::PartialWrite {
        restoring: false,
        slots: (0..4).map(|slot| SlotState { slot, geometry: RamState::Verified, calibration: None }).collect(),
        persisted: PersistState::Unknown,
        cause: Box::new(ClientError::PersistFailed),
    };
    assert_eq!(r, Ok((Err(persist_failed), Err(ClientError::SlotOutOfRange { slot: 4, slots: 4 }))));

    let clock = VirtualClock::new();
    let sim = sim_with(
        0.0,
        0.0,
        CrazyflieOptions { lighthouse_deck: false, protocol_version: 3, ..Default::default() },
        &clock,
    );
    let c = clock.clone();
    let r = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async { (cf.init().await, cf.read_geometries().await.map(|_| ())) }).await
    });
    assert_eq!(
        r,
        Ok((Err(ClientError::ProtocolVersionNotSupported { min: 4, found: 3 }), Err(ClientError::NoLighthouseDeck)))
    );
}

#[test]
fn matched_stream_delivers_counted_groups_then_value_updated_turns_it_off() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.2, 0.2, CrazyflieOptions { scene: Scene::ring(4), ..Default::default() }, &clock);
    let c = clock.clone();
    let (groups, update, stream_param) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let mut updates = cf.param_updates().await.unwrap();
            let stream = cf.matched_stream();
            cf.set_matched_stream(5).await.unwrap();
            let groups: Vec<_> = stream.take_until(c.sleep(Duration::from_secs(2))).collect().await;
            let update = updates.next().await.unwrap();
            (groups, update, cf.param_get("locSrv.enLhMtchStm").await.unwrap())
        })
        .await
        .unwrap()
    });
    let mut ids: Vec<u8> = groups.iter().map(|m| m.packet.group_id).collect();
    ids.dedup();
    assert_eq!(ids, vec![0, 1, 2, 3, 4], "five groups, then the firmware stops the stream");
    let samples = matched_samples(&groups);
    assert_eq!(samples.len(), 5);
    assert!(samples.iter().all(|s| s.angles.len() >= 2 && s.angles.len() <= 4), "{samples:?}");
    assert_eq!(
        update,
        lhgeo_crazyflie_link::client::ParamUpdate { name: "locSrv.enLhMtchStm".into(), value: Value::U8(0) }
    );
    assert_eq!(stream_param, Value::U8(0));
    assert_eq!(sim.stats().matched_groups, 5);
}

#[test]
fn a_dongle_left_at_250k_without_acks_by_another_program_is_fully_reconfigured() {
    use lhgeo_crazyflie_link::proto::DataRate;
    use lhgeo_crazyflie_link::radio::{Crazyradio, RadioConfig};
    use lhgeo_crazyflie_link::UsbTransport;
    let clock = VirtualClock::new();
    let sim =
        Sim::new(clock.shared(), SimOptions { radio: lhgeo_crazyflie_sim::RadioPersonality::Pa, ..Default::default() });
    let c = clock.clone();
    let v = clock.run(async {
        // "cfclient" leaves the dongle on channel 5 at 250K with acks off and ARC 0.
        let t = sim.radio_transport();
        let cfg = RadioConfig {
            channel: 5,
            datarate: DataRate::Rate250K,
            arc: lhgeo_crazyflie_protocol::usb::Arc::new(0).unwrap(),
            ..Default::default()
        };
        drop(Crazyradio::open(t.clone(), c.shared(), &cfg).await.unwrap());
        t.control_out(0x10, 0, 0, &[]).await.unwrap();
        let (cf, driver) =
            Crazyflie::connect(&URI.parse().unwrap(), t, c.shared(), LinkOptions::default(), ClientOptions::default())
                .await
                .unwrap();
        run_until(driver, cf.init()).await
    });
    assert_eq!(v, Ok(Ok(ProtocolVersion(12))));
    assert_eq!(sim.radio.channel(), 80);
}

#[test]
fn persisted_geometry_survives_a_reboot_and_ram_only_writes_do_not() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            cf.store_system(&[(0, geometry(0))].into_iter().collect(), &BTreeMap::new()).await.unwrap();
            cf.write_geometries(&[(1, geometry(1))].into_iter().collect()).await.unwrap();
            // RAM only
        })
        .await
        .unwrap();
    });
    sim.crazyflie.borrow_mut().reboot();
    let back = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, cf.read_geometries()).await.unwrap().unwrap()
    });
    assert_eq!(back[0], geometry(0));
    assert!(!back[1].valid);
}

#[test]
fn usb_unplug_in_the_middle_of_a_write_is_a_typed_error_and_nothing_is_persisted() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    sim.crazyflie.borrow_mut().disconnect_after_mem_writes = Some(2);
    let c = clock.clone();
    let r = clock.run(async {
        let (cf, driver) = Crazyflie::connect(
            &"usb://0".parse().unwrap(),
            sim.usb_transport(),
            c.shared(),
            LinkOptions::default(),
            ClientOptions::default(),
        )
        .await
        .unwrap();
        run_to_end(driver, cf.store_system(&[(0, geometry(0))].into_iter().collect(), &BTreeMap::new())).await
    });
    // The link went on the second chunk of slot 0.
    match r {
        Err(ClientError::PartialWrite { slots, persisted, cause, .. }) => {
            assert!(matches!(*cause, ClientError::Link(ref e) if e.is_disconnect()), "{cause:?}");
            assert_eq!(persisted, lhgeo_crazyflie_link::PersistState::NotPersisted);
            let states: Vec<_> = slots.iter().map(|s| s.geometry).collect();
            use lhgeo_crazyflie_link::RamState::{Unknown, Untouched};
            assert_eq!(states, vec![Unknown, Untouched, Untouched, Untouched]);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(sim.stats().persists, 0);
}

#[test]
fn calibration_arrives_over_the_air_after_a_system_type_wipe() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions { calibrated_at_boot: false, ..Default::default() }, &clock);
    let c = clock.clone();
    let (before, after, status) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let before: Vec<bool> = cf.read_calibrations().await.unwrap().iter().map(|c| c.valid).collect();
            c.sleep(Duration::from_secs(3)).await;
            let after: Vec<bool> = cf.read_calibrations().await.unwrap().iter().map(|c| c.valid).collect();
            let mut st = cf.bs_status_stream(Duration::from_millis(200)).await.unwrap();
            (before, after, st.next().await.unwrap().values)
        })
        .await
        .unwrap()
    });
    assert_eq!(before, vec![false; 4]);
    assert_eq!(after, vec![true, true, false, false]);
    assert_eq!((status.bs_cal_val.0, status.bs_cal_con.0, status.bs_cal_ud.0), (0b11, 0b11, 0));
    assert!(sim.crazyflie.borrow().calibration_flash(0).is_some(), "the firmware stores new calibration itself");
}

#[test]
fn an_ootx_frame_replaces_a_written_calibration_of_another_uid_and_keeps_one_of_the_stations_own() {
    // lighthouse_core.c useCalibrationData(): only uid and valid are compared.
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    let (written, later, status) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let mut cal = cf.read_calibrations().await.unwrap();
            cal[0].sweeps[0].phase += 0.01; // the station's own uid: kept
            cal[1].uid ^= 0xFFFF; // another station's: replaced by what the light says
            let records: BTreeMap<u8, _> = [(0, cal[0]), (1, cal[1])].into_iter().collect();
            cf.write_calibrations(&records).await.unwrap();
            let written = cf.read_calibrations().await.unwrap();
            c.sleep(Duration::from_secs(8)).await;
            let later = cf.read_calibrations().await.unwrap();
            let mut st = cf.bs_status_stream(Duration::from_millis(200)).await.unwrap();
            (written, later, st.next().await.unwrap().values)
        })
        .await
        .unwrap()
    });
    let room = |s: u8| lhgeo_crazyflie_sim::calibration_record(&sim.crazyflie.borrow().scene().room.calibrations[&s]);
    assert_ne!(written[1], room(1), "written as asked");
    assert_eq!(later[0], written[0], "same uid: the host's record stays");
    assert_eq!(later[1], room(1), "another uid: the station's own is back");
    assert_eq!(status.bs_cal_ud.0 & 0b11, 0b10, "updated: RAM held a valid record of another uid");
    let flash = sim.crazyflie.borrow().calibration_flash(1).unwrap();
    assert_eq!(flash, room(1).to_bytes(), "and stored by the firmware itself");
}

#[test]
fn batched_simulator_sleeps_keep_the_nominal_rate() {
    // As the app's browser demo would run it: transfer time accumulated, slept in 4 ms steps.
    let clock = VirtualClock::new();
    let faults = LinkFaults { min_sleep: Duration::from_millis(4), ..Default::default() };
    let sim = Sim::new(
        clock.shared(),
        SimOptions {
            faults,
            crazyflie: CrazyflieOptions { scene: Scene::ring(4), ..Default::default() },
            ..Default::default()
        },
    );
    let c = clock.clone();
    let n = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let mut s = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let t0 = c.now();
            let mut n = 0;
            while c.now() - t0 < Duration::from_secs(2) {
                s.next().await.unwrap();
                n += 1;
            }
            n
        })
        .await
        .unwrap()
    });
    assert!((395..=405).contains(&n), "{n} packets from 4 BS in 2 s");
    assert_eq!(sim.stats().downlink_dropped, 0);
}

#[test]
fn idle_link_backs_off_to_about_100_polls_per_second_and_streams_at_full_rate() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    let (idle, streaming) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            cf.init().await.unwrap();
            let t0 = cf.link_stats().transactions;
            c.sleep(Duration::from_secs(1)).await;
            let idle = cf.link_stats().transactions - t0;
            cf.set_angle_stream(true).await.unwrap();
            let t1 = cf.link_stats().transactions;
            c.sleep(Duration::from_secs(1)).await;
            let streaming = cf.link_stats().transactions - t1;
            (idle, streaming)
        })
        .await
        .unwrap()
    });
    assert!((80..=130).contains(&idle), "idle polls/s: {idle}");
    assert!(streaming > 1000, "streaming polls/s: {streaming}");
    // A payload over 30 bytes cannot even be built, so it can never reach the link.
    use lhgeo_crazyflie_link::proto::{Channel, CrtpPacket, Port};
    assert!(CrtpPacket::new(Port::PARAM, Channel::C3, vec![0; 31]).is_err());
}

#[test]
fn safelink_holds_for_many_seeds_and_loss_rates() {
    for (seed, up, down) in [(1u64, 0.5, 0.1), (2, 0.1, 0.5), (3, 0.4, 0.4), (4, 0.6, 0.2), (5, 0.2, 0.6)] {
        let clock = VirtualClock::new();
        let faults = LinkFaults { uplink_loss: up, ack_loss: down, seed, ..Default::default() };
        let sim = Sim::new(
            clock.shared(),
            SimOptions { faults, crazyflie: CrazyflieOptions { seed, ..Default::default() }, ..Default::default() },
        );
        let c = clock.clone();
        let pattern: Vec<u8> = (0..200u32).map(|i| (i * 7 + seed as u32) as u8).collect();
        let stats = clock.run(async {
            let (cf, driver) = connect(&sim, &c).await.unwrap();
            run_until(driver, async {
                // Memory tester: reads return addr & 0xFF; the link must not reorder, drop or repeat chunks.
                let data = cf.mem_read(0, 0x100, 200, &mut |_| {}).await.unwrap();
                assert_eq!(data, (0x100..0x100 + 200u32).map(|a| (a & 0xFF) as u8).collect::<Vec<_>>());
                cf.mem_write(0, 0x200, &pattern, &mut |_| {}).await.unwrap();
                cf.param_toc(&lhgeo_crazyflie_link::client::NoTocCache, &mut |_| {}).await.unwrap();
                c.sleep(Duration::from_millis(300)).await;
                cf.link_stats()
            })
            .await
            .unwrap()
        });
        let s = sim.stats();
        assert_eq!(
            (stats.uplink_packets, stats.downlink_packets),
            (s.uplink_delivered, s.downlink_popped),
            "seed {seed}: {stats:?} {s:?}"
        );
        assert_eq!(s.mem_writes, 9, "seed {seed}: each 24-byte chunk written exactly once");
    }
}

#[test]
fn averaged_angles_of_a_still_deck_match_the_scene() {
    use lhgeo_crazyflie_sim::DeckPath;
    let clock = VirtualClock::new();
    let pose = lhgeo_geometry::Pose::translation(0.3, -0.2, 0.0);
    let mut scene = Scene::ring(4);
    scene.deck = DeckPath::Fixed(pose);
    // Noisy angles (σ 1e-3 rad per sweep angle, 25 times the real room's), nothing missing.
    let noise = lhgeo_geometry::sim::NoiseModel { sigma: 1e-3, domain: lhgeo_geometry::sim::NoiseDomain::Lh2 };
    let room = lhgeo_crazyflie_sim::RoomEffects { noise, ..lhgeo_crazyflie_sim::RoomEffects::none() };
    let sim = sim_with(0.1, 0.1, CrazyflieOptions { scene, room, ..Default::default() }, &clock);
    let c = clock.clone();
    let avg = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let stream = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let end = lhgeo_crazyflie_link::Clock::now(&c) + Duration::from_millis(500);
            let packets: Vec<AnglePacket> = stream
                .take_while(|a| futures::future::ready(a.time < end))
                .map(|a| {
                    AnglePacket::from_sensor_angles(
                        a.time.as_secs_f64(),
                        a.packet.base_station,
                        a.packet.sensor_angles(),
                        None,
                    )
                })
                .collect()
                .await;
            average_static(&packets, SampleRole::Space, &GroupingOptions::default())
        })
        .await
        .unwrap()
    });
    let cfm = sim.crazyflie.borrow();
    let visible: Vec<u8> =
        (0..4).filter(|&s| cfm.angles_at(s, Duration::ZERO).is_some() && cfm.geometry_ram(s).is_some()).collect();
    // The link's angles averaged by the one robust average of the app (formats::grouping).
    assert!(avg.sample.angles.len() >= 2, "{avg:?}");
    for (bs, a) in &avg.sample.angles {
        assert!(visible.contains(bs));
        let used = avg.per_bs[bs].used + avg.per_bs[bs].rejected;
        assert!((23..=26).contains(&used), "bs {bs}: {used} packets in 0.5 s");
        let truth = cfm.angles_at(*bs, Duration::ZERO).unwrap();
        for (k, got) in a.0.iter().enumerate() {
            assert!((got.horizontal - truth[0][k] as f64).abs() < 1e-3);
            assert!((got.vertical - truth[1][k] as f64).abs() < 1e-3);
        }
    }
}

#[test]
fn closing_or_dropping_the_driver_ends_the_link_cleanly() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    // USB: close() routes CRTP back to the radio (mode request wIndex 0).
    let end = clock.run(async {
        let (cf, driver) = Crazyflie::connect(
            &"usb://0".parse().unwrap(),
            sim.usb_transport(),
            c.shared(),
            LinkOptions::default(),
            ClientOptions::default(),
        )
        .await
        .unwrap();
        let body = async {
            cf.init().await.unwrap();
            cf.connection().close();
            futures::future::pending::<()>().await
        };
        run_until(driver, body).await
    });
    assert_eq!(end, Err(LinkError::Closed));
    assert!(!sim.usb.crtp_on_usb());
    // Radio: a dropped driver leaves a handle that fails fast instead of timing out.
    let cf = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, cf.init()).await.unwrap().unwrap();
        cf
    });
    assert_eq!(cf.connection().status(), lhgeo_crazyflie_link::connection::LinkStatus::Disconnected(LinkError::Closed));
    assert_eq!(clock.run(cf.init()), Err(ClientError::Link(LinkError::Closed)));
}

#[test]
fn platform_strings_link_quality_and_log_block_limits() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.25, 0.0, CrazyflieOptions::default(), &clock);
    let c = clock.clone();
    let (fw, dev, quality, e2big) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let s0 = cf.link_stats();
            let fw = cf.firmware_version().await.unwrap();
            let dev = cf.device_type().await.unwrap();
            c.sleep(Duration::from_millis(500)).await;
            let q = cf.link_stats().since(&s0).link_quality();
            // 8 × f32 = 32 bytes > the 26-byte block limit: E2BIG (7).
            let toc = cf.log_toc(&lhgeo_crazyflie_link::client::NoTocCache, &mut |_| {}).await.unwrap();
            let vbat = toc.get("pm.vbat").unwrap().id.to_le_bytes();
            use lhgeo_crazyflie_protocol::log::{LogControl, LogType, LogVar};
            let vars = vec![LogVar { id: u16::from_le_bytes(vbat), ty: LogType::F32 }; 8];
            let create = LogControl::CreateBlock { block: 9, vars }.to_packet().unwrap();
            let r = cf.request(create, &[0x06, 9], Duration::from_millis(500), 3).await.unwrap();
            (fw, dev, q, r.data().to_vec())
        })
        .await
        .unwrap()
    });
    assert_eq!((fw.as_str(), dev.as_str()), ("2026.08", "CF21"));
    assert!((0.65..0.85).contains(&quality), "{quality}");
    assert_eq!(e2big, vec![0x06, 9, 7]);
}

#[test]
fn without_safelink_support_the_link_falls_back_and_requests_are_retried() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.1, 0.1, CrazyflieOptions { safelink_supported: false, ..Default::default() }, &clock);
    let c = clock.clone();
    let (kind, toc_len, mem) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let toc = cf.param_toc(&lhgeo_crazyflie_link::client::NoTocCache, &mut |_| {}).await.unwrap();
            let mem = cf.mem_read(0, 0, 48, &mut |_| {}).await.unwrap();
            (cf.connection().kind(), toc.items.len(), mem)
        })
        .await
        .unwrap()
    });
    assert_eq!(kind, LinkKind::RadioUnsafe);
    assert_eq!(toc_len, 50);
    assert_eq!(mem, (0..48).collect::<Vec<u8>>());
    // Without safelink, lost acks do duplicate uplink packets (requests are idempotent, replies matched by prefix).
    assert!(sim.stats().uplink_delivered > 50);
}

#[test]
fn pipelined_toc_download_is_faster_and_identical() {
    let mut results = Vec::new();
    for window in [1usize, 4] {
        let clock = VirtualClock::new();
        let sim = sim_with(0.1, 0.1, CrazyflieOptions { filler_params: 300, ..Default::default() }, &clock);
        let c = clock.clone();
        let r = clock.run(async {
            let parts =
                connection::open(&URI.parse().unwrap(), sim.radio_transport(), c.shared(), LinkOptions::default())
                    .await
                    .unwrap();
            let (cf, driver) =
                Crazyflie::new(parts, c.shared(), ClientOptions { toc_window: window, ..Default::default() });
            run_until(driver, async {
                let t0 = c.now();
                let mut last = None;
                let toc =
                    cf.param_toc(&lhgeo_crazyflie_link::client::NoTocCache, &mut |p| last = Some(p)).await.unwrap();
                (toc, c.now() - t0, last)
            })
            .await
            .unwrap()
        });
        results.push(r);
    }
    let (slow, fast) = (&results[0], &results[1]);
    assert_eq!(slow.0, fast.0);
    assert_eq!(fast.0.items.len(), 310);
    assert_eq!(fast.2.map(|p| (p.done, p.total)), Some((310, 310)));
    // One uplink and one downlink per transaction: overlapping them can at most halve the time.
    assert!(fast.1 * 3 < slow.1 * 2, "window 4: {:?}, window 1: {:?}", fast.1, slow.1);
    println!("310-item TOC at 10 % loss: window 1 {:?}, window 4 {:?}", slow.1, fast.1);
}

#[test]
fn usb_sim_with_browser_timing_still_carries_sixteen_stations() {
    let clock = VirtualClock::new();
    let sim = sim_with(0.0, 0.0, CrazyflieOptions { slots: 16, scene: Scene::ring(16), ..Default::default() }, &clock);
    sim.usb.set_timing(Duration::ZERO, Duration::from_millis(4));
    let c = clock.clone();
    let n = clock.run(async {
        let (cf, driver) = Crazyflie::connect(
            &"usb://0".parse().unwrap(),
            sim.usb_transport(),
            c.shared(),
            LinkOptions::default(),
            ClientOptions::default(),
        )
        .await
        .unwrap();
        run_until(driver, async {
            let mut s = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let t0 = c.now();
            let mut n = 0u32;
            while c.now() - t0 < Duration::from_secs(1) {
                s.next().await.unwrap();
                n += 1;
            }
            n
        })
        .await
        .unwrap()
    });
    assert!((790..=810).contains(&n), "{n}");
    assert_eq!(sim.stats().downlink_dropped, 0);
}
