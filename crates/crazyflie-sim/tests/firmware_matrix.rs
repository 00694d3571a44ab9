//! The client against the simulated Crazyflie as each supported firmware release, and
//! through both dongles at every data rate.

use std::collections::BTreeMap;
use std::time::Duration;

use futures::StreamExt;
use lhgeo_crazyflie_link::client::{Feature, NoTocCache};
use lhgeo_crazyflie_link::clock::timeout;
use lhgeo_crazyflie_link::connection::{self, run_until};
use lhgeo_crazyflie_link::proto::{DataRate, GeometryRecord};
use lhgeo_crazyflie_link::{ClientError, ClientOptions, Crazyflie, LinkOptions, LinkUri, VirtualClock};
use lhgeo_crazyflie_sim::{CrazyflieOptions, DeckPath, FirmwareRelease, RadioPersonality, Scene, Sim, SimOptions};
use lhgeo_geometry::Pose;
use nalgebra::{UnitQuaternion, Vector3};

mod common;
use common::{connect_uri, geometry};

#[test]
fn every_release_connects_downloads_tocs_streams_and_writes_and_matched_only_from_2025_09() {
    for release in FirmwareRelease::ALL {
        let clock = VirtualClock::new();
        let opts = CrazyflieOptions { scene: Scene::ring(3), ..CrazyflieOptions::release(release) };
        let s = Sim::new(clock.shared(), SimOptions { crazyflie: opts, ..Default::default() });
        let c = clock.clone();
        let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
        let out = clock.run(async {
            let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
            run_until(driver, async {
                let v = cf.init().await.unwrap();
                cf.log_reset().await.unwrap();
                let params = cf.param_toc(&NoTocCache, &mut |_| {}).await.unwrap().items.len();
                let logs = cf.log_toc(&NoTocCache, &mut |_| {}).await.unwrap().items.len();
                let status = cf.bs_status_stream(Duration::from_millis(50)).await.unwrap().next().await.unwrap();
                let angles = cf.angle_stream();
                cf.set_angle_stream(true).await.unwrap();
                let angle = timeout(&c, Duration::from_secs(1), angles.take(3).collect::<Vec<_>>()).await;
                cf.set_angle_stream(false).await.unwrap();
                let new: BTreeMap<u8, GeometryRecord> = [(0, geometry(1.0)), (2, geometry(3.0))].into();
                let plan = cf.plan_geometry_write(&new).await.unwrap();
                let mask = cf.write_system_geometry(&plan).await.unwrap();
                let back = cf.read_geometries().await.unwrap();
                let matched = cf.set_matched_stream(3).await;
                (v, params, logs, status, angle.map(|a| a.len()), mask, back, matched)
            })
            .await
            .unwrap()
        });
        let (v, params, logs, status, angles, mask, back, matched) = out;
        assert_eq!(v.get(), release.protocol(), "{release:?}");
        assert!(params > 10 && logs > 8, "{release:?}: TOCs {params} / {logs}");
        assert_eq!(status.values.bs_available.0, 0x0F, "{release:?}");
        assert_eq!(angles, Some(3), "{release:?}: angle stream");
        assert_eq!(mask, 0x0F, "{release:?}");
        assert_eq!(back.iter().map(|g| g.valid).collect::<Vec<_>>(), vec![true, false, true, false], "{release:?}");
        assert!(s.crazyflie.borrow().geometry_flash(2).is_some_and(|g| g[48] == 1), "{release:?}: persisted");
        if v.supports(Feature::MatchedAngleStream) {
            assert_eq!(matched, Ok(()), "{release:?}");
        } else {
            assert_eq!(matched, Err(ClientError::Unsupported { feature: Feature::MatchedAngleStream, found: v.get() }));
        }
    }
}

#[test]
fn user_notifications_flash_the_leds_from_2025_09_and_are_not_sent_before() {
    for release in FirmwareRelease::ALL {
        let clock = VirtualClock::new();
        let s = Sim::new(
            clock.shared(),
            SimOptions { crazyflie: CrazyflieOptions::release(release), ..Default::default() },
        );
        let c = clock.clone();
        let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
        let (v, sent) = clock.run(async {
            let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
            run_until(driver, async {
                let v = cf.init().await.unwrap();
                let sent = [cf.notify_user(true).await.unwrap(), cf.notify_user(false).await.unwrap()];
                // the link stays usable after them (the firmware's reply is no request's)
                cf.firmware_version().await.unwrap();
                (v, sent)
            })
            .await
            .unwrap()
        });
        let knows = v.supports(Feature::UserNotification);
        assert_eq!(sent, [knows; 2], "{release:?}");
        let expected = if knows { [1, 1] } else { [0, 0] };
        assert_eq!(s.crazyflie.borrow().stats.notified, expected, "{release:?}: success, fail");
    }
}

#[test]
fn both_dongles_connect_at_every_rate_they_have() {
    for radio in [RadioPersonality::Pa, RadioPersonality::Radio2] {
        for rate in [DataRate::Rate250K, DataRate::Rate1M, DataRate::Rate2M] {
            let clock = VirtualClock::new();
            let opts = CrazyflieOptions { datarate: rate, ..Default::default() };
            let s = Sim::new(clock.shared(), SimOptions { radio, crazyflie: opts, ..Default::default() });
            let c = clock.clone();
            let uri: LinkUri = format!("radio://0/80/{}/E7E7E7E7E7", rate.as_str()).parse().unwrap();
            let r = clock.run(async {
                let parts = connection::open(&uri, s.radio_transport(), c.shared(), LinkOptions::default()).await?;
                let (cf, driver) = Crazyflie::new(parts, c.shared(), ClientOptions::default());
                Ok::<_, lhgeo_crazyflie_link::LinkError>(run_until(driver, cf.init()).await?.map(|v| v.get()))
            });
            // The 2.0 has no 250K (crazyradio2-firmware legacy_usb.c: packets are not sent).
            if radio == RadioPersonality::Radio2 && rate == DataRate::Rate250K {
                assert!(
                    matches!(r, Err(lhgeo_crazyflie_link::LinkError::UnsupportedSetting { .. })),
                    "{radio:?} {rate:?}: {r:?}"
                );
            } else {
                assert_eq!(r, Ok(Ok(12)), "{radio:?} {rate:?}");
            }
        }
    }
}

#[test]
fn gyro_log_follows_the_deck_path_set_at_run_time() {
    let clock = VirtualClock::new();
    let s = Sim::new(clock.shared(), SimOptions::default());
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let model = s.crazyflie.clone();
    let (circling, turning, resting) = clock.run(async {
        let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
        run_until(driver, async {
            // The default deck circles once per 20 s: 18 deg/s about z.
            let mut gyro = cf.log_stream(&["gyro.x", "gyro.y", "gyro.z"], Duration::from_millis(25)).await.unwrap();
            let circling = gyro.next().await.unwrap();
            // The page turns the drone by 90 degrees about z in 1 s, starting now.
            let t0 = lhgeo_crazyflie_link::Clock::now(&c);
            let p = Pose::translation(0.0, 0.0, 0.5);
            let turned = Pose::from_parts(p.translation, UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0));
            model.borrow_mut().set_deck_path(DeckPath::Keyframes(vec![(t0, p), (t0 + Duration::from_secs(1), turned)]));
            let mut first_after = async |t: Duration| loop {
                let r = gyro.next().await.unwrap();
                if r.time > t {
                    break r;
                }
            };
            let turning = first_after(t0 + Duration::from_millis(200)).await;
            let resting = first_after(t0 + Duration::from_millis(1100)).await;
            (circling, turning, resting)
        })
        .await
        .unwrap()
    });
    assert_eq!(circling.values.len(), 3);
    assert!((circling.values[2] - 18.0).abs() < 0.1, "{circling:?}");
    assert!(circling.values[0].abs() < 1e-3 && circling.values[1].abs() < 1e-3);
    assert!((turning.values[2] - 1f64.to_degrees()).abs() < 0.5, "{turning:?}");
    assert!(resting.values[2].abs() < 1e-6, "{resting:?}");
}

#[test]
fn a_dropped_log_stream_deletes_its_block_so_blocks_do_not_run_out() {
    let clock = VirtualClock::new();
    let s = Sim::new(clock.shared(), SimOptions::default());
    let c = clock.clone();
    let uri: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
    let model = s.crazyflie.clone();
    let counts = clock.run(async {
        let (cf, driver) = connect_uri(&s, &c, &uri).await.unwrap();
        run_until(driver, async {
            let mut counts = Vec::new();
            // More streams than the firmware's 16 blocks, one after the other (the twist
            // gesture starts one each time).
            for _ in 0..20 {
                let mut gyro = cf.log_stream(&["gyro.z"], Duration::from_millis(25)).await.unwrap();
                gyro.next().await.unwrap();
                counts.push(model.borrow().log_blocks());
                drop(gyro);
                lhgeo_crazyflie_link::Clock::sleep(&c, Duration::from_millis(50)).await;
            }
            counts.push(model.borrow().log_blocks());
            counts
        })
        .await
        .unwrap()
    });
    assert!(counts[..20].iter().all(|&n| n == 1), "{counts:?}");
    assert_eq!(counts[20], 0);
}
