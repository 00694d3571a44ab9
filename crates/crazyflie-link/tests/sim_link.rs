//! The whole stack (Crazyradio reset, safelink poll loop, client) against the
//! simulated Crazyradio + Crazyflie, in virtual time.

use std::collections::BTreeMap;
use std::rc::Rc;
use std::time::Duration;

use futures::StreamExt;
use lhgeo_crazyflie_link::client::{MemoryTocCache, Progress, SystemTypeChange, WipeAcknowledged};
use lhgeo_crazyflie_link::connection::{self, run_until, LinkKind};
use lhgeo_crazyflie_link::proto::{GeometryRecord, Value};
use lhgeo_crazyflie_link::sim::{CrazyflieOptions, LinkFaults, Scene, Sim, SimOptions};
use lhgeo_crazyflie_link::transport::TransportError;
use lhgeo_crazyflie_link::{ClientError, ClientOptions, Clock, Crazyflie, LinkError, LinkOptions, LinkUri, VirtualClock};

const URI: &str = "radio://0/80/2M/E7E7E7E7E7";

fn geometry(slot: u8) -> GeometryRecord {
    let s = slot as f32;
    GeometryRecord { origin: [1.0 + s, -2.0, 2.5], rotation: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], valid: true }
}

fn sim_with(uplink_loss: f64, ack_loss: f64, cf: CrazyflieOptions, clock: &VirtualClock) -> Sim {
    Sim::new(clock.shared(), SimOptions { faults: LinkFaults { uplink_loss, ack_loss, seed: 11, ..Default::default() }, crazyflie: cf, ..Default::default() })
}

async fn connect(sim: &Sim, clock: &VirtualClock) -> Result<(Crazyflie, futures::future::LocalBoxFuture<'static, LinkError>), LinkError> {
    let uri: LinkUri = URI.parse().unwrap();
    let parts = connection::open(&uri, sim.radio_transport(), clock.shared(), LinkOptions::default()).await?;
    Ok(Crazyflie::new(parts, clock.shared(), ClientOptions::default()))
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
            assert_eq!(cf.init().await.unwrap(), 12);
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
                Err(e) => panic!("{e:?} host {:?} sim {:?} txq {} t {:?}", cf.link_stats(), sim.stats(), sim.crazyflie.borrow().tx_len(), c.now()),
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
    // The loss really happened.
    assert!(radio.uplink_lost > 100 && radio.acks_lost > 100, "{radio:?}");
    assert!(host_stats.resends > 100, "{host_stats:?}");
    // Safelink: every uplink packet delivered exactly once, every downlink packet received exactly once.
    assert!(sim_stats.uplink_duplicates > 0, "lost acks caused resends that safelink suppressed");
    assert_eq!(host_stats.uplink_packets, sim_stats.uplink_delivered, "{host_stats:?} {sim_stats:?}");
    assert_eq!(host_stats.downlink_packets, sim_stats.downlink_popped, "{host_stats:?} {sim_stats:?}");
    // TOC complete with progress.
    assert_eq!(toc_len, 8 + 40);
    assert_eq!(progress_calls.last().map(|p| (p.done, p.total)), Some((48, 48)));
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
        let r = run_until(driver, async { cf.store_system(&geos, &BTreeMap::new()).await }).await;
        (r, cf.connection().status())
    });
    match first {
        (Ok(Err(ClientError::Link(e))), _) | (Err(e), _) => assert_eq!(e, LinkError::Transport(TransportError::Disconnected)),
        other => panic!("expected a disconnect, got {other:?}"),
    }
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
                *per_bs.entry(a.packet.bs).or_default() += 1;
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
            assert_eq!(cf.param_set("deck.bcLighthouse4", Value::U8(0)).await, Err(ClientError::ReadOnly("deck.bcLighthouse4".into())));
            assert_eq!(cf.param_get("no.such").await, Err(ClientError::NotFound("no.such".into())));
            cf.param_set_by_name("locSrv", "enLhAngleStream", Value::U8(1)).await.unwrap();
            assert_eq!(cf.param_get("locSrv.enLhAngleStream").await.unwrap(), Value::U8(1));
            assert_eq!(cf.param_set_by_name("locSrv", "nope", Value::U8(1)).await, Err(ClientError::NotFound("locSrv.nope".into())));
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
            let truth = lhgeo_crazyflie_link::proto::calibration_from_geometry(&sim.crazyflie.borrow().opts.scene.room.calibrations[&1]);
            assert_eq!(cals[1], truth);
            cf.write_geometries(&[(0, geometry(0))].into_iter().collect()).await.unwrap();
            cf.log_reset().await.unwrap();
            let mut status = cf.bs_status_stream(Duration::from_millis(100)).await.unwrap();
            let s = status.next().await.unwrap();
            assert_eq!((s.available, s.cal_valid, s.geo_valid, s.active), (0x000F, 0b11, 0b01, s.receive & 0b01));
            // Same type: nothing happens.
            assert_eq!(cf.set_system_type(lhgeo_geometry::SystemType::Lh2, WipeAcknowledged::erases_geometry_and_calibration()).await, Ok(SystemTypeChange::Unchanged));
            assert!(cf.read_geometries().await.unwrap()[0].valid);
            // Changing it wipes RAM geometry; the call reports it.
            let r = cf.set_system_type(lhgeo_geometry::SystemType::Lh1, WipeAcknowledged::erases_geometry_and_calibration()).await;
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
        let parts = connection::open(&"usb://0".parse().unwrap(), sim.usb_transport(), c.shared(), LinkOptions::default()).await.unwrap();
        let (cf, driver) = Crazyflie::new(parts, c.shared(), ClientOptions::default());
        run_until(driver, async {
            assert_eq!(cf.init().await.unwrap(), 12);
            let data = cf.mem_read(0, 0x0F0, 40, &mut |_| {}).await.unwrap();
            assert_eq!(data, (0xF0..0x118u32).map(|a| (a & 0xFF) as u8).collect::<Vec<_>>());
            cf.store_system(&[(2, geometry(2))].into_iter().collect(), &BTreeMap::new()).await.unwrap();
            let mut stream = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let a = stream.next().await.unwrap();
            assert!(a.packet.bs < 2);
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
    let faults = LinkFaults { stale_in: vec![vec![0x01, 0x21, 0x99]], start_in_sniffer_mode: true, ..Default::default() };
    let sim = Sim::new(clock.shared(), SimOptions { faults, ..Default::default() });
    let c = clock.clone();
    let v = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, cf.init()).await
    });
    assert_eq!(v, Ok(Ok(12)));
    assert_eq!(sim.radio.inline_mode(), 2);
    let _ = Rc::new(());
}
