//! The Lighthouse deck: geometry and calibration records in the Lighthouse memory, persist
//! to flash, the full-system write ([`crate::plan`]) and the system type. Wire formats:
//! `lhgeo_crazyflie_protocol::{lighthouse, localization}`.

use std::collections::BTreeMap;
use std::time::Duration;

use lhgeo_crazyflie_protocol::lighthouse::{BsCalibration, BsGeometry, BsSlot, LighthouseLayout, SystemType, MEM_TYPE};
use lhgeo_crazyflie_protocol::localization::{LocPacketType, PersistReply, PersistRequest};
use lhgeo_crazyflie_protocol::ProtocolError;

use super::mem::MemoryInfo;
use super::Crazyflie;
use crate::error::{ClientError, PersistState, RamState, SlotState};
use crate::plan::{GeometryWritePlan, PlanError};
use crate::proto::{CalibrationRecord, GeometryRecord, Value};

/// How often [`Crazyflie::set_system_type`] looks whether the switch was applied.
const SYSTEM_TYPE_POLL: Duration = Duration::from_millis(100);

/// Proof that the caller knows changing the system type erases the
/// geometry and calibration in the Crazyflie's RAM (radio spec §6.5).
#[derive(Debug)]
pub struct WipeAcknowledged(());

impl WipeAcknowledged {
    /// "I know this erases every geometry and calibration record in RAM; I will re-write them."
    pub fn erases_geometry_and_calibration() -> Self {
        WipeAcknowledged(())
    }
}

/// What [`Crazyflie::set_system_type`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SystemTypeChange {
    /// Already that type; nothing written, nothing wiped.
    Unchanged,
    /// Changed and verified; `wiped` says the firmware cleared RAM geometry (as expected).
    Changed {
        /// Every geometry record read back invalid.
        wiped: bool,
    },
}

impl Crazyflie {
    /// The Lighthouse memory and its slot layout (N = (size − 0x1000) / 61).
    pub async fn lighthouse_layout(&self) -> Result<(MemoryInfo, LighthouseLayout), ClientError> {
        let m =
            self.memories().await?.into_iter().find(|m| m.mem_type == MEM_TYPE).ok_or(ClientError::NoLighthouseDeck)?;
        Ok((m, LighthouseLayout::from_mem_size(m.size)?))
    }

    /// The Lighthouse memory and its number of base-station slots N.
    pub async fn lighthouse_memory(&self) -> Result<(MemoryInfo, u8), ClientError> {
        let (m, layout) = self.lighthouse_layout().await?;
        Ok((m, layout.slots()))
    }

    /// Geometry of every slot (valid or not), index = slot.
    pub async fn read_geometries(&self) -> Result<Vec<GeometryRecord>, ClientError> {
        self.read_all(Record::Geometry, |b| BsGeometry::try_from(b)).await
    }

    /// Calibration of every slot (valid or not), index = slot.
    pub async fn read_calibrations(&self) -> Result<Vec<CalibrationRecord>, ClientError> {
        self.read_all(Record::Calibration, |b| BsCalibration::try_from(b)).await
    }

    /// Every slot's record of `kind`, decoded by the codec.
    async fn read_all<R>(
        &self,
        kind: Record,
        decode: impl Fn(&[u8]) -> Result<R, ProtocolError>,
    ) -> Result<Vec<R>, ClientError> {
        let (m, layout) = self.lighthouse_layout().await?;
        let mut v = Vec::new();
        for slot in layout.all_slots() {
            let b = self.read_record(&m, kind, slot).await?;
            v.push(decode(&b).map_err(|error| ClientError::Malformed { what: kind.record_name(), error })?);
        }
        Ok(v)
    }

    /// The raw bytes of one record in RAM.
    async fn read_record(&self, m: &MemoryInfo, kind: Record, slot: BsSlot) -> Result<Vec<u8>, ClientError> {
        self.mem_read(m.id, kind.addr()(slot), kind.size(), &mut |_| {}).await
    }

    /// Refuse, before anything is written, when RAM no longer holds the records a plan was
    /// made against: another client, or a reboot that loaded the flash's records (the
    /// firmware loads flash into RAM at boot, lighthouse_storage.c
    /// lighthouseStorageInitializeGeoDataFromStorage()), changed them since. Writing the plan
    /// then would overwrite a change nobody has seen, and a restore would put back records the
    /// Crazyflie no longer held. Records compare as the codec encodes them, so a record
    /// whose bytes encode the same values (e.g. a valid flag of 2) counts as unchanged.
    async fn check_still_planned(
        &self,
        m: &MemoryInfo,
        kind: Record,
        planned: &[(BsSlot, Vec<u8>)],
    ) -> Result<(), ClientError> {
        for (slot, old) in planned {
            let now = self.read_record(m, kind, *slot).await?;
            if &kind.canonical(&now)? != old {
                return Err(ClientError::Plan(PlanError::ChangedSincePlanned { what: kind.what(), slot: slot.get() }));
            }
        }
        Ok(())
    }

    /// Write each record and read it back before writing the next, so that a failure leaves at
    /// most one record in doubt and every earlier one verified. `states[slot]` follows what RAM
    /// holds, for the error. Returns the mask of the slots written.
    async fn write_verified(
        &self,
        m: &MemoryInfo,
        kind: Record,
        records: &[(BsSlot, Vec<u8>)],
        states: &mut [RamState],
    ) -> Result<u16, ClientError> {
        let (what, addr) = (kind.what(), kind.addr());
        let mut mask = 0u16;
        for (slot, bytes) in records {
            let state = &mut states[usize::from(slot.get())];
            *state = RamState::Unknown;
            self.mem_write(m.id, addr(*slot), bytes, &mut |_| {}).await?;
            *state = RamState::Written;
            let back = self.mem_read(m.id, addr(*slot), bytes.len(), &mut |_| {}).await?;
            if &back != bytes {
                *state = RamState::ReadBackDiffers;
                return Err(ClientError::VerifyFailed { what, slot: slot.get() });
            }
            *state = RamState::Verified;
            mask |= 1 << slot.get();
        }
        Ok(mask)
    }

    /// Write records (RAM only), each verified by read-back; a failure after the first byte is
    /// a [`ClientError::PartialWrite`] listing every slot.
    async fn write_records(&self, kind: Record, records: &BTreeMap<u8, Vec<u8>>) -> Result<u16, ClientError> {
        self.check_system_type_settled().await?;
        let (m, layout) = self.lighthouse_layout().await?;
        let records = records
            .iter()
            .map(|(&i, b)| {
                let slot =
                    layout.slot(i).map_err(|_| ClientError::SlotOutOfRange { slot: i, slots: layout.slots() })?;
                Ok((slot, b.clone()))
            })
            .collect::<Result<Vec<_>, ClientError>>()?;
        let mut states = WriteStates::new(layout.slots(), kind == Record::Calibration);
        let target = match states.calibration.as_mut() {
            Some(c) => c,
            None => &mut states.geometry,
        };
        match self.write_verified(&m, kind, &records, target).await {
            Ok(mask) => Ok(mask),
            Err(cause) => Err(states.failed(false, PersistState::NotPersisted, cause)),
        }
    }

    /// Write geometry records (RAM only) and verify each by read-back.
    /// Returns the slot mask written. A record with `valid = false` clears a slot.
    pub async fn write_geometries(&self, records: &BTreeMap<u8, GeometryRecord>) -> Result<u16, ClientError> {
        let bytes = records.iter().map(|(&k, r)| (k, r.to_bytes().to_vec())).collect();
        self.write_records(Record::Geometry, &bytes).await
    }

    /// Write calibration records (RAM only) and verify each by read-back.
    pub async fn write_calibrations(&self, records: &BTreeMap<u8, CalibrationRecord>) -> Result<u16, ClientError> {
        let bytes = records.iter().map(|(&k, r)| (k, r.to_bytes().to_vec())).collect();
        self.write_records(Record::Calibration, &bytes).await
    }

    /// Store the current RAM records of the masked slots to flash. The codec refuses slots
    /// the firmware cannot persist (above 9 on a build with more than 10 slots).
    pub async fn persist(&self, geo_mask: u16, calib_mask: u16) -> Result<(), ClientError> {
        let (_, layout) = self.lighthouse_layout().await?;
        self.send_persist(PersistRequest::new(geo_mask, calib_mask, layout)?).await
    }

    async fn send_persist(&self, req: PersistRequest) -> Result<(), ClientError> {
        // Not resent: one request, long wait (flash may need defragmentation).
        let r =
            self.request(req.to_packet(), &[LocPacketType::PersistData as u8], self.opts.persist_timeout, 1).await?;
        let reply =
            PersistReply::decode(r.data()).map_err(|error| ClientError::Malformed { what: "persist reply", error })?;
        if reply.is_success() {
            Ok(())
        } else {
            Err(ClientError::PersistFailed)
        }
    }

    /// What writing `geometries` as the whole system would do, slot by slot, against what the
    /// Crazyflie has now (reads every geometry). Nothing is written.
    pub async fn plan_geometry_write(
        &self,
        geometries: &BTreeMap<u8, GeometryRecord>,
    ) -> Result<GeometryWritePlan, ClientError> {
        let current = self.read_geometries().await?;
        Ok(GeometryWritePlan::new(&current, geometries)?)
    }

    /// [`Crazyflie::plan_geometry_write`], and when `calibrations` is not empty also every
    /// calibration (reads them; see [`GeometryWritePlan::with_calibrations`]). An empty map
    /// leaves calibrations alone. Nothing is written.
    pub async fn plan_system_write(
        &self,
        geometries: &BTreeMap<u8, GeometryRecord>,
        calibrations: &BTreeMap<u8, CalibrationRecord>,
    ) -> Result<GeometryWritePlan, ClientError> {
        let plan = self.plan_geometry_write(geometries).await?;
        if calibrations.is_empty() {
            return Ok(plan);
        }
        let current = self.read_calibrations().await?;
        Ok(plan.with_calibrations(&current, calibrations)?)
    }

    /// The Lighthouse memory, checked against the slot count `plan` was made for.
    async fn layout_for(&self, plan: &GeometryWritePlan) -> Result<(MemoryInfo, LighthouseLayout), ClientError> {
        let (m, layout) = self.lighthouse_layout().await?;
        if plan.slots.len() != usize::from(layout.slots()) {
            return Err(ClientError::Plan(PlanError::SlotCountChanged {
                planned: plan.slots.len(),
                slots: layout.slots(),
            }));
        }
        Ok((m, layout))
    }

    /// Write a whole system as cflib does: every slot of `plan` (unsolved ones as the invalid
    /// record), each read back before the next, then the calibrations if the plan has them,
    /// and only then persist every persistable slot. Returns the geometry persist mask.
    /// Fails before writing anything if the plan was made for a different slot count.
    ///
    /// A failure after the first byte is a [`ClientError::PartialWrite`]: what RAM holds per
    /// slot and whether the persist command was sent; [`Crazyflie::restore_system`] with the
    /// same plan puts the old records back.
    pub async fn write_system_geometry(&self, plan: &GeometryWritePlan) -> Result<u16, ClientError> {
        let (m, layout) = self.layout_for(plan).await?;
        self.check_system_type_settled().await?;
        let geo_mask = plan.persist_mask();
        // Built before the first byte: a mask the codec refuses must not leave a half-done write.
        let req = PersistRequest::new(geo_mask, plan.calibration_persist_mask(), layout)?;
        let geometry = slot_bytes(&layout, plan, |s| Some(s.record.to_bytes().to_vec()))?;
        let calibration = slot_bytes(&layout, plan, |s| s.calibration.map(|c| c.record.to_bytes().to_vec()))?;
        let old_geometry = slot_bytes(&layout, plan, |s| Some(s.old.to_bytes().to_vec()))?;
        let old_calibration = slot_bytes(&layout, plan, |s| s.calibration.map(|c| c.old.to_bytes().to_vec()))?;
        self.check_still_planned(&m, Record::Geometry, &old_geometry).await?;
        self.check_still_planned(&m, Record::Calibration, &old_calibration).await?;
        let mut states = WriteStates::new(layout.slots(), plan.writes_calibrations());
        if let Err(cause) = self.write_verified(&m, Record::Geometry, &geometry, &mut states.geometry).await {
            return Err(states.failed(false, PersistState::NotPersisted, cause));
        }
        if let Some(cal) = states.calibration.as_mut() {
            if let Err(cause) = self.write_verified(&m, Record::Calibration, &calibration, cal).await {
                return Err(states.failed(false, PersistState::NotPersisted, cause));
            }
        }
        match self.send_persist(req).await {
            Ok(()) => Ok(geo_mask),
            Err(cause) => Err(states.failed(false, PersistState::Unknown, cause)),
        }
    }

    /// Put back what RAM held when `plan` was made — geometry, and calibration if the plan
    /// writes it — after a write of that plan failed part-way: every slot is read, and those
    /// that differ from the plan's old record are written back and verified. Nothing is
    /// persisted: when the failed write persisted nothing, the flash still holds what it held
    /// before, so RAM and flash are then as before the write (the firmware loads flash into
    /// RAM only at boot, lighthouse_storage.c lighthouseStorageInitializeGeoDataFromStorage()).
    /// When the persist was sent ([`PersistState::Unknown`]) the flash may hold new records
    /// that a reboot would load; persisting after the restore
    /// (`persist(plan.persist_mask(), plan.calibration_persist_mask())`) makes the old RAM
    /// records the flash's too. Safe to repeat, also on a new connection. Returns the mask of
    /// the slots rewritten (geometry or calibration). A failure part-way is a
    /// [`ClientError::PartialWrite`] with `restoring` set.
    pub async fn restore_system(&self, plan: &GeometryWritePlan) -> Result<u16, ClientError> {
        let (m, layout) = self.layout_for(plan).await?;
        self.check_system_type_settled().await?;
        let mut states = WriteStates::new(layout.slots(), plan.writes_calibrations());
        let geometry = slot_bytes(&layout, plan, |s| Some(s.old.to_bytes().to_vec()))?;
        let calibration = slot_bytes(&layout, plan, |s| s.calibration.map(|c| c.old.to_bytes().to_vec()))?;
        let mut mask = match self.restore_records(&m, Record::Geometry, &geometry, &mut states.geometry).await {
            Ok(mask) => mask,
            Err(cause) => return Err(states.failed(true, PersistState::NotPersisted, cause)),
        };
        if let Some(cal) = states.calibration.as_mut() {
            match self.restore_records(&m, Record::Calibration, &calibration, cal).await {
                Ok(m) => mask |= m,
                Err(cause) => return Err(states.failed(true, PersistState::NotPersisted, cause)),
            }
        }
        Ok(mask)
    }

    /// Read each record; write back (verified) those that differ from `records`.
    async fn restore_records(
        &self,
        m: &MemoryInfo,
        kind: Record,
        records: &[(BsSlot, Vec<u8>)],
        states: &mut [RamState],
    ) -> Result<u16, ClientError> {
        let mut mask = 0u16;
        for (slot, bytes) in records {
            let now = self.read_record(m, kind, *slot).await?;
            if &kind.canonical(&now)? == bytes {
                states[usize::from(slot.get())] = RamState::Verified;
            } else {
                mask |= self.write_verified(m, kind, std::slice::from_ref(&(*slot, bytes.clone())), states).await?;
            }
        }
        Ok(mask)
    }

    /// Write geometry (and optionally calibration) as the whole system, cflib's
    /// `write_and_store_config`: [`Crazyflie::plan_system_write`] then
    /// [`Crazyflie::write_system_geometry`]. To be able to restore after a
    /// [`ClientError::PartialWrite`], call those two and keep the plan.
    pub async fn store_system(
        &self,
        geometries: &BTreeMap<u8, GeometryRecord>,
        calibrations: &BTreeMap<u8, CalibrationRecord>,
    ) -> Result<(), ClientError> {
        // Everything is validated before the first write.
        let plan = self.plan_system_write(geometries, calibrations).await?;
        self.write_system_geometry(&plan).await.map(|_| ())
    }

    /// Current `lighthouse.systemType` (1 LH1, 2 LH2) as the param reads; see
    /// [`Crazyflie::pending_system_type`] for whether the firmware runs it yet.
    pub async fn system_type(&self) -> Result<u8, ClientError> {
        Ok(self.param_get("lighthouse.systemType").await?.as_f64() as u8)
    }

    /// A system type written but not yet applied by the firmware (see
    /// [`Crazyflie::set_system_type`]); writes are refused while there is one.
    pub fn pending_system_type(&self) -> Option<u8> {
        self.pending_system_type.get()
    }

    /// Change `lighthouse.systemType` (1 LH1, 2 LH2), which erases every geometry and
    /// calibration in RAM. The firmware applies the new type only when its Lighthouse task
    /// processes a non-sync deck frame (crazyflie-firmware lighthouse_core.c
    /// lighthouseUpdateSystemType(), called from the frame loop), not when the param is
    /// written, so this waits until the switch is visible: `lighthouse.bsAvailable` becomes
    /// the new type's map (LH1: 2 stations, LH2: every slot). If that does not happen within
    /// [`super::ClientOptions::system_type_settle`] (no base station in view), it returns
    /// [`ClientError::SystemTypePending`] and every write is refused until the switch shows,
    /// because the late wipe would erase it. (cflib just sleeps 0.8 s.)
    pub async fn set_system_type(
        &self,
        t: SystemType,
        _ack: WipeAcknowledged,
    ) -> Result<SystemTypeChange, ClientError> {
        let wanted = t as u8;
        if self.system_type().await? == wanted {
            // The param may have been written by an earlier session that never saw light:
            // only "unchanged" if the firmware also runs that type.
            let (_, n) = self.lighthouse_memory().await?;
            let running = n <= 2 || self.system_type_applied(wanted).await?;
            if self.pending_system_type.get().is_none() && running {
                return Ok(SystemTypeChange::Unchanged);
            }
        } else {
            self.param_set("lighthouse.systemType", Value::U8(wanted)).await?;
        }
        self.pending_system_type.set(Some(wanted));
        let deadline = self.clock.now() + self.opts.system_type_settle;
        loop {
            if self.system_type_applied(wanted).await? {
                self.pending_system_type.set(None);
                let wiped = self.read_geometries().await?.iter().all(|g| !g.valid);
                return Ok(SystemTypeChange::Changed { wiped });
            }
            if self.clock.now() >= deadline {
                return Err(ClientError::SystemTypePending { wanted });
            }
            self.clock.sleep(SYSTEM_TYPE_POLL).await;
        }
    }

    /// Has the Lighthouse task switched to `wanted`? `bsAvailable` tells LH1 (3) from LH2
    /// (all slots) when the build has more than 2 slots; with 2 slots only the wipe itself
    /// (no valid geometry or calibration left) can show it.
    async fn system_type_applied(&self, wanted: u8) -> Result<bool, ClientError> {
        let (_, n) = self.lighthouse_memory().await?;
        if n > 2 {
            let map = self.param_get("lighthouse.bsAvailable").await?.as_f64() as u16;
            let expected = if wanted == 1 { 0b11 } else { ((1u32 << n) - 1) as u16 };
            Ok(map == expected)
        } else {
            let geo = self.read_geometries().await?;
            let cal = self.read_calibrations().await?;
            Ok(geo.iter().all(|g| !g.valid) && cal.iter().all(|c| !c.valid))
        }
    }

    /// `Err(SystemTypePending)` while a system-type switch has not been applied yet.
    async fn check_system_type_settled(&self) -> Result<(), ClientError> {
        if let Some(wanted) = self.pending_system_type.get() {
            if !self.system_type_applied(wanted).await? {
                return Err(ClientError::SystemTypePending { wanted });
            }
            self.pending_system_type.set(None);
        }
        Ok(())
    }
}

/// The two kinds of record in the Lighthouse memory.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Record {
    Geometry,
    Calibration,
}

impl Record {
    fn what(self) -> &'static str {
        match self {
            Record::Geometry => "geometry",
            Record::Calibration => "calibration",
        }
    }

    fn addr(self) -> fn(BsSlot) -> u32 {
        match self {
            Record::Geometry => BsSlot::geometry_addr,
            Record::Calibration => BsSlot::calibration_addr,
        }
    }

    fn record_name(self) -> &'static str {
        match self {
            Record::Geometry => "geometry record",
            Record::Calibration => "calibration record",
        }
    }

    fn size(self) -> usize {
        match self {
            Record::Geometry => BsGeometry::SIZE,
            Record::Calibration => BsCalibration::SIZE,
        }
    }

    /// `bytes` decoded and encoded again by the codec: the form records compare in.
    fn canonical(self, bytes: &[u8]) -> Result<Vec<u8>, ClientError> {
        let malformed = |error| ClientError::Malformed { what: self.record_name(), error };
        Ok(match self {
            Record::Geometry => BsGeometry::try_from(bytes).map_err(malformed)?.to_bytes().to_vec(),
            Record::Calibration => BsCalibration::try_from(bytes).map_err(malformed)?.to_bytes().to_vec(),
        })
    }
}

/// What RAM holds, per slot, while a write is under way.
struct WriteStates {
    geometry: Vec<RamState>,
    calibration: Option<Vec<RamState>>,
}

impl WriteStates {
    fn new(slots: u8, calibration: bool) -> Self {
        let all = vec![RamState::Untouched; usize::from(slots)];
        WriteStates { calibration: calibration.then(|| all.clone()), geometry: all }
    }

    /// `cause` as the caller sees it: the plain error when nothing was sent (nothing changed),
    /// else a [`ClientError::PartialWrite`].
    fn failed(self, restoring: bool, persisted: PersistState, cause: ClientError) -> ClientError {
        let untouched = |v: &[RamState]| v.iter().all(|&s| s == RamState::Untouched);
        if persisted == PersistState::NotPersisted
            && untouched(&self.geometry)
            && self.calibration.as_deref().is_none_or(untouched)
        {
            return cause;
        }
        let slots = self
            .geometry
            .iter()
            .enumerate()
            .map(|(i, &geometry)| SlotState {
                slot: i as u8,
                geometry,
                calibration: self.calibration.as_ref().map(|c| c[i]),
            })
            .collect();
        ClientError::PartialWrite { restoring, slots, persisted, cause: Box::new(cause) }
    }
}

/// The bytes `record` gives for each slot of `plan` (slots it gives none for are skipped).
fn slot_bytes(
    layout: &LighthouseLayout,
    plan: &GeometryWritePlan,
    record: impl Fn(&crate::plan::SlotPlan) -> Option<Vec<u8>>,
) -> Result<Vec<(BsSlot, Vec<u8>)>, ClientError> {
    plan.slots
        .iter()
        .filter_map(|s| record(s).map(|b| (s.slot, b)))
        .map(|(i, b)| {
            let slot = layout.slot(i).map_err(|_| ClientError::SlotOutOfRange { slot: i, slots: layout.slots() })?;
            Ok((slot, b))
        })
        .collect()
}
