//! A write that fails part-way, against a simulated Crazyflie that fails part-way: the error
//! says, slot by slot, what the Crazyflie's RAM holds and whether its flash was touched, and
//! `restore_system` with the same plan brings RAM back to what it held before.

use std::collections::BTreeMap;
use std::time::Duration;

use lhgeo_crazyflie_link::connection::run_until;
use lhgeo_crazyflie_link::proto::{CalibrationRecord, GeometryRecord};
use lhgeo_crazyflie_link::transport::TransportError;
use lhgeo_crazyflie_link::{
    ClientError, Crazyflie, GeometryWritePlan, LinkError, PersistState, PlanError, RamState, SlotState, VirtualClock,
};
use lhgeo_crazyflie_sim::{CrazyflieOptions, Sim, SimOptions};

mod common;
use common::{connect, geometry, run_to_end};

fn calibration(uid: u32) -> CalibrationRecord {
    CalibrationRecord { uid, valid: true, ..Default::default() }
}

/// Four slots; no calibration arrives over the air during the test (it would rewrite an
/// invalidated calibration record by itself).
fn sim(clock: &VirtualClock) -> Sim {
    let crazyflie = CrazyflieOptions { ootx_delay: None, ..Default::default() };
    Sim::new(clock.shared(), SimOptions { crazyflie, ..Default::default() })
}

/// An earlier set-up: slots 0–2 persisted, slot 3 then written to RAM only, so RAM and flash
/// differ at slot 3.
async fn earlier_setup(cf: &Crazyflie) {
    let old: BTreeMap<u8, GeometryRecord> = (0..3).map(|s| (s, geometry(10.0 + s as f32))).collect();
    cf.store_system(&old, &BTreeMap::new()).await.unwrap();
    cf.write_geometries(&[(3, geometry(13.0))].into()).await.unwrap();
}

/// Today's solve: slots 0–2 move, slot 3 is cleared; every slot changes.
fn todays_geometry() -> BTreeMap<u8, GeometryRecord> {
    (0..3).map(|s| (s, geometry(s as f32))).collect()
}

fn ram(sim: &Sim) -> Vec<Vec<u8>> {
    (0..4).map(|s| sim.crazyflie.borrow().geometry_ram(s).unwrap()[..49].to_vec()).collect()
}

fn flash(sim: &Sim) -> Vec<Option<Vec<u8>>> {
    (0..4).map(|s| sim.crazyflie.borrow().geometry_flash(s).map(|g| g[..49].to_vec())).collect()
}

fn geometry_states(states: &[RamState]) -> Vec<SlotState> {
    states.iter().enumerate().map(|(i, &geometry)| SlotState { slot: i as u8, geometry, calibration: None }).collect()
}

/// Restore `plan` on a new connection and read every geometry back.
fn restore_on_a_new_link(sim: &Sim, clock: &VirtualClock, plan: &GeometryWritePlan) -> (u16, Vec<GeometryRecord>) {
    sim.radio.replug();
    let c = clock.clone();
    clock.run(async {
        let (cf, driver) = connect(sim, &c).await.unwrap();
        run_until(driver, async { (cf.restore_system(plan).await.unwrap(), cf.read_geometries().await.unwrap()) })
            .await
            .unwrap()
    })
}

#[test]
fn a_link_failure_at_slot_k_reports_earlier_slots_verified_k_unknown_later_untouched_and_restore_undoes_it() {
    for k in 0..4u8 {
        let clock = VirtualClock::new();
        let sim = sim(&clock);
        let c = clock.clone();
        let model = sim.crazyflie.clone();
        let (plan, r, ram_before, flash_before, persists_before) = clock.run(async {
            let (cf, driver) = connect(&sim, &c).await.unwrap();
            run_to_end(driver, async {
                earlier_setup(&cf).await;
                let plan = cf.plan_geometry_write(&todays_geometry()).await.unwrap();
                let before = (ram(&sim), flash(&sim), sim.stats().persists);
                // A geometry record is three chunks: the link goes after the second of slot k.
                model.borrow_mut().disconnect_after_mem_writes = Some(3 * u32::from(k) + 2);
                let r = cf.write_system_geometry(&plan).await;
                (plan, r, before.0, before.1, before.2)
            })
            .await
        });
        let expected: Vec<RamState> = (0..4)
            .map(|i| match i.cmp(&k) {
                std::cmp::Ordering::Less => RamState::Verified,
                std::cmp::Ordering::Equal => RamState::Unknown,
                std::cmp::Ordering::Greater => RamState::Untouched,
            })
            .collect();
        assert_eq!(
            r,
            Err(ClientError::PartialWrite {
                restoring: false,
                slots: geometry_states(&expected),
                persisted: PersistState::NotPersisted,
                cause: Box::new(ClientError::Link(LinkError::Transport(TransportError::Disconnected))),
            }),
            "failure at slot {k}"
        );
        // The report is what the Crazyflie holds.
        let now = ram(&sim);
        for i in 0..4u8 {
            let new = plan.slots[i as usize].record.to_bytes().to_vec();
            match i.cmp(&k) {
                std::cmp::Ordering::Less => assert_eq!(now[i as usize], new, "slot {i} (failure at {k})"),
                std::cmp::Ordering::Equal => assert_eq!(now[i as usize][48], 0, "half-written slot {i} is invalid"),
                std::cmp::Ordering::Greater => assert_eq!(now[i as usize], ram_before[i as usize], "slot {i}"),
            }
        }
        assert_eq!((flash(&sim), sim.stats().persists), (flash_before.clone(), persists_before), "nothing persisted");

        let (mask, back) = restore_on_a_new_link(&sim, &clock, &plan);
        assert_eq!(mask, (1u16 << (k + 1)) - 1, "slots 0..={k} rewritten");
        assert_eq!(back.iter().map(|g| g.to_bytes().to_vec()).collect::<Vec<_>>(), ram_before, "read back");
        assert_eq!(ram(&sim), ram_before, "RAM as before the write (failure at {k})");
        assert_eq!((flash(&sim), sim.stats().persists), (flash_before, persists_before), "a restore persists nothing");
    }
}

#[test]
fn a_record_that_reads_back_wrong_is_reported_as_such_and_the_write_stops_there() {
    let clock = VirtualClock::new();
    let sim = sim(&clock);
    let c = clock.clone();
    let model = sim.crazyflie.clone();
    let (r, restored, ram_before, ram_after) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            earlier_setup(&cf).await;
            let plan = cf.plan_geometry_write(&todays_geometry()).await.unwrap();
            let before = ram(&sim);
            // The first chunk of slot 2 lands with a flipped bit.
            model.borrow_mut().corrupt_after_mem_writes = Some(6);
            let r = cf.write_system_geometry(&plan).await;
            let restored = cf.restore_system(&plan).await;
            (r, restored, before, ram(&sim))
        })
        .await
        .unwrap()
    });
    use RamState::*;
    assert_eq!(
        r,
        Err(ClientError::PartialWrite {
            restoring: false,
            slots: geometry_states(&[Verified, Verified, ReadBackDiffers, Untouched]),
            persisted: PersistState::NotPersisted,
            cause: Box::new(ClientError::VerifyFailed { what: "geometry", slot: 2 }),
        })
    );
    assert_eq!(restored, Ok(0b0111), "slot 3 was never touched");
    assert_eq!(ram_after, ram_before);
    assert_eq!(sim.stats().persists, 1, "only the earlier set-up's");
}

#[test]
fn a_failed_persist_is_reported_as_flash_unknown_and_restore_brings_ram_back() {
    let clock = VirtualClock::new();
    let sim = sim(&clock);
    let c = clock.clone();
    let model = sim.crazyflie.clone();
    let (plan, r, restored, ram_before, flash_before, ram_after) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            earlier_setup(&cf).await;
            let plan = cf.plan_geometry_write(&todays_geometry()).await.unwrap();
            let before = (ram(&sim), flash(&sim));
            // The firmware's persist worker stores slots 0 and 1, then fails at slot 2.
            model.borrow_mut().persist_fails_at_slot = Some(2);
            let r = cf.write_system_geometry(&plan).await;
            let restored = cf.restore_system(&plan).await;
            (plan, r, restored, before.0, before.1, ram(&sim))
        })
        .await
        .unwrap()
    });
    assert_eq!(
        r,
        Err(ClientError::PartialWrite {
            restoring: false,
            slots: geometry_states(&[RamState::Verified; 4]),
            persisted: PersistState::Unknown,
            cause: Box::new(ClientError::PersistFailed),
        })
    );
    // Why "unknown": the flash now mixes new and old records.
    let flash_now = flash(&sim);
    assert_eq!(flash_now[0], Some(plan.slots[0].record.to_bytes().to_vec()));
    assert_eq!(flash_now[2..], flash_before[2..]);
    assert_eq!(restored, Ok(0b1111));
    assert_eq!(ram_after, ram_before, "RAM as before the write");
    assert_eq!(flash(&sim), flash_now, "a restore persists nothing");
}

#[test]
fn a_persist_not_answered_in_time_is_reported_as_flash_unknown() {
    let clock = VirtualClock::new();
    let sim = sim(&clock);
    let c = clock.clone();
    let r = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let plan = cf.plan_geometry_write(&todays_geometry()).await.unwrap();
            // Longer than the client's 5 s persist timeout (a flash defragmentation).
            sim.crazyflie.borrow_mut().opts.persist_delay = Duration::from_secs(8);
            cf.write_system_geometry(&plan).await
        })
        .await
        .unwrap()
    });
    assert_eq!(
        r,
        Err(ClientError::PartialWrite {
            restoring: false,
            slots: geometry_states(&[RamState::Verified; 4]),
            persisted: PersistState::Unknown,
            cause: Box::new(ClientError::Timeout { port: 6, channel: 1, attempts: 1 }),
        })
    );
    assert!(sim.crazyflie.borrow().geometry_flash(0).is_some(), "the Crazyflie did store it");
}

#[test]
fn a_system_write_with_calibrations_failing_in_the_calibrations_reports_both_and_restores_both() {
    let clock = VirtualClock::new();
    let sim = sim(&clock);
    let c = clock.clone();
    let model = sim.crazyflie.clone();
    let cal_ram = |sim: &Sim| (0..4).map(|s| sim.crazyflie.borrow().calibration_ram(s).unwrap()).collect::<Vec<_>>();
    let cal_before = cal_ram(&sim);
    assert!(cal_before[0][60] == 1 && cal_before[1][60] == 1, "calibrated at boot");
    let (plan, r, geo_before) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_to_end(driver, async {
            earlier_setup(&cf).await;
            let cals: BTreeMap<u8, CalibrationRecord> = [(0, calibration(0xA0)), (1, calibration(0xA1))].into();
            let plan = cf.plan_system_write(&todays_geometry(), &cals).await.unwrap();
            let before = ram(&sim);
            // 4 geometry records of 3 chunks, then calibration slot 0 (3 chunks): the link goes
            // on the first chunk of calibration slot 1.
            model.borrow_mut().disconnect_after_mem_writes = Some(16);
            let r = cf.write_system_geometry(&plan).await;
            (plan, r, before)
        })
        .await
    });
    use RamState::*;
    let slots = [Verified, Unknown, Untouched, Untouched]
        .iter()
        .enumerate()
        .map(|(i, &cal)| SlotState { slot: i as u8, geometry: Verified, calibration: Some(cal) })
        .collect();
    assert_eq!(
        r,
        Err(ClientError::PartialWrite {
            restoring: false,
            slots,
            persisted: PersistState::NotPersisted,
            cause: Box::new(ClientError::Link(LinkError::Transport(TransportError::Disconnected))),
        })
    );
    assert_eq!(cal_ram(&sim)[0], calibration(0xA0).to_bytes(), "calibration slot 0 written");
    let (mask, back) = restore_on_a_new_link(&sim, &clock, &plan);
    assert_eq!(mask, 0b1111);
    assert_eq!(back.iter().map(|g| g.to_bytes().to_vec()).collect::<Vec<_>>(), geo_before);
    assert_eq!(cal_ram(&sim), cal_before, "calibrations as before");
    assert_eq!(sim.stats().persists, 1, "only the earlier set-up's");
}

#[test]
fn a_restore_that_fails_part_way_says_so_and_can_be_repeated_on_a_new_link() {
    let clock = VirtualClock::new();
    let sim = sim(&clock);
    let c = clock.clone();
    let model = sim.crazyflie.clone();
    let (plan, first, restore, ram_before) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_to_end(driver, async {
            earlier_setup(&cf).await;
            let plan = cf.plan_geometry_write(&todays_geometry()).await.unwrap();
            let before = ram(&sim);
            // The first two slots land and read back wrong at slot 2 …
            model.borrow_mut().corrupt_after_mem_writes = Some(6);
            let first = cf.write_system_geometry(&plan).await;
            // … and the link goes while slot 1 is being put back.
            model.borrow_mut().disconnect_after_mem_writes = Some(4);
            let restore = cf.restore_system(&plan).await;
            (plan, first, restore, before)
        })
        .await
    });
    assert!(matches!(first, Err(ClientError::PartialWrite { restoring: false, .. })), "{first:?}");
    use RamState::*;
    let e = ClientError::PartialWrite {
        restoring: true,
        slots: geometry_states(&[Verified, Unknown, Untouched, Untouched]),
        persisted: PersistState::NotPersisted,
        cause: Box::new(ClientError::Link(LinkError::Transport(TransportError::Disconnected))),
    };
    assert_eq!(restore, Err(e.clone()));
    assert!(e.to_string().starts_with("restoring the previous records failed part-way"), "{e}");
    assert!(e.to_string().contains("BS 1 old record, verified; BS 2 unknown"), "{e}");
    assert!(e.to_string().contains("BS 3–4 not restored. A restore persists nothing."), "{e}");
    let (mask, back) = restore_on_a_new_link(&sim, &clock, &plan);
    assert_eq!(mask, 0b0110, "slot 0 was back already, slot 3 never touched");
    assert_eq!(back.iter().map(|g| g.to_bytes().to_vec()).collect::<Vec<_>>(), ram_before);
}

#[test]
fn a_failure_before_the_first_byte_is_the_plain_error() {
    let clock = VirtualClock::new();
    let sim = sim(&clock);
    let c = clock.clone();
    // A plan made for a Crazyflie with three slots; this one has four.
    let plan = GeometryWritePlan::new(&[GeometryRecord::default(); 3], &[(0, geometry(1.0))].into()).unwrap();
    let (write, restore) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async { (cf.write_system_geometry(&plan).await, cf.restore_system(&plan).await) })
            .await
            .unwrap()
    });
    let e = ClientError::Plan(PlanError::SlotCountChanged { planned: 3, slots: 4 });
    assert_eq!((write, restore), (Err(e.clone()), Err(e)));
    assert_eq!((sim.stats().mem_writes, sim.stats().persists), (0, 0));
}

#[test]
fn a_plan_is_refused_before_the_first_byte_when_a_reboot_changed_ram_since() {
    let clock = VirtualClock::new();
    let sim = sim(&clock);
    let c = clock.clone();
    let plan = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            earlier_setup(&cf).await;
            cf.plan_geometry_write(&todays_geometry()).await.unwrap()
        })
        .await
        .unwrap()
    });
    // The Crazyflie reboots: slot 3 was in RAM only, so RAM now holds the flash's record there.
    sim.crazyflie.borrow_mut().reboot();
    sim.radio.replug();
    let (ram_before, writes_before) = (ram(&sim), sim.stats().mem_writes);
    assert_ne!(ram_before[3], plan.slots[3].old.to_bytes().to_vec(), "the reboot changed slot 3");
    let c = clock.clone();
    let (stale, replanned) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let stale = cf.write_system_geometry(&plan).await;
            let plan = cf.plan_geometry_write(&todays_geometry()).await.unwrap();
            (stale, cf.write_system_geometry(&plan).await)
        })
        .await
        .unwrap()
    });
    let e = ClientError::Plan(PlanError::ChangedSincePlanned { what: "geometry", slot: 3 });
    assert_eq!(stale, Err(e.clone()));
    assert!(e.to_string().contains("the geometry of BS 4 on the Crazyflie changed since the write was planned"), "{e}");
    assert_eq!(replanned, Ok(0b1111), "a new plan against what RAM holds now is written");
    let written = sim.stats().mem_writes - writes_before;
    assert_eq!(written, 4 * 3, "only the new plan's four records, three chunks each");
    assert_eq!(ram(&sim)[0], todays_geometry()[&0].to_bytes().to_vec());
}

#[test]
fn a_plan_is_refused_when_another_client_wrote_a_calibration_since() {
    let clock = VirtualClock::new();
    let sim = sim(&clock);
    let c = clock.clone();
    let cal_ram = |sim: &Sim| (0..4).map(|s| sim.crazyflie.borrow().calibration_ram(s).unwrap()).collect::<Vec<_>>();
    let (r, ram_before, cal_before, writes_before) = clock.run(async {
        let (cf, driver) = connect(&sim, &c).await.unwrap();
        run_until(driver, async {
            let cals: BTreeMap<u8, CalibrationRecord> = [(0, calibration(0xA0))].into();
            let plan = cf.plan_system_write(&todays_geometry(), &cals).await.unwrap();
            // Someone else (cfclient, another tab) writes slot 2's calibration meanwhile.
            cf.write_calibrations(&[(2, calibration(0xB2))].into()).await.unwrap();
            let before = (ram(&sim), cal_ram(&sim), sim.stats().mem_writes);
            (cf.write_system_geometry(&plan).await, before.0, before.1, before.2)
        })
        .await
        .unwrap()
    });
    assert_eq!(r, Err(ClientError::Plan(PlanError::ChangedSincePlanned { what: "calibration", slot: 2 })));
    assert_eq!((ram(&sim), cal_ram(&sim)), (ram_before, cal_before), "nothing written");
    assert_eq!((sim.stats().mem_writes, sim.stats().persists), (writes_before, 0));
}
