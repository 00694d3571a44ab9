//! Planning a full-system geometry write, as cflib does it
//! (cflib/localization/lighthouse_config_manager.py `write_and_store_config`): every slot
//! the firmware has is written — the solved ones with their geometry, all others with the
//! invalid all-zero record — and every slot is persisted. Slots left alone would keep a
//! base station from an earlier set-up valid in RAM and flash, and the estimator uses any
//! valid geometry of a station it receives (crazyflie-firmware lighthouse_core.c,
//! `bsActive`), again after every reboot (lighthouse_storage.c
//! lighthouseStorageInitializeGeoDataFromStorage()).
//!
//! The plan is pure: it compares what the Crazyflie has now with the new geometry and is
//! validated completely before the first byte is sent. It keeps the records it was made
//! against, so that a write that fails part-way can be undone
//! ([`crate::Crazyflie::restore_system`]).

use std::collections::BTreeMap;

use lhgeo_crazyflie_protocol::lighthouse::MAX_SLOTS;

use crate::proto::{CalibrationRecord, GeometryRecord};

/// Highest slot whose record can be persisted: the firmware's storage key has one digit and
/// asserts above 9 (crazyflie-firmware lighthouse_storage.c generateStorageKey()), so on a
/// build with more than 10 slots, slots 10.. can only be written to RAM.
pub use lhgeo_crazyflie_protocol::lighthouse::MAX_PERSIST_SLOT;

/// What writing the plan does to one slot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SlotChange {
    /// The same record is written again.
    Unchanged,
    /// A geometry where there was none.
    New,
    /// A different geometry replaces a valid one.
    Changed {
        /// Distance between the old and new base-station origins, m.
        position_delta_m: f64,
        /// Angle of the rotation between the old and new orientations, rad.
        rotation_delta_rad: f64,
    },
    /// A valid geometry (from an earlier set-up) is invalidated.
    Cleared,
    /// Nothing there, nothing new: stays invalid.
    Empty,
}

/// One slot of a [`GeometryWritePlan`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlotPlan {
    /// Slot (base-station channel − 1).
    pub slot: u8,
    /// What changes.
    pub change: SlotChange,
    /// The record that will be written (invalid all-zero for cleared and empty slots).
    pub record: GeometryRecord,
    /// The record the Crazyflie's RAM held when the plan was made (what a restore writes back).
    pub old: GeometryRecord,
    /// Also stored to flash (false only for slots above [`MAX_PERSIST_SLOT`]).
    pub persisted: bool,
    /// The calibration of this slot, when the plan also writes calibrations
    /// ([`GeometryWritePlan::with_calibrations`]).
    pub calibration: Option<CalibrationPlan>,
}

/// The calibration part of one [`SlotPlan`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationPlan {
    /// The record that will be written (invalid all-zero for slots not given).
    pub record: CalibrationRecord,
    /// The record the Crazyflie's RAM held when the plan was made.
    pub old: CalibrationRecord,
}

impl CalibrationPlan {
    /// Writing it would change nothing: the same record, or no valid calibration before and
    /// after (as a geometry slot that stays [`SlotChange::Empty`]).
    pub fn unchanged(&self) -> bool {
        self.record == self.old || (!self.record.valid && !self.old.valid)
    }
}

/// Why a plan cannot be made.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The firmware reports more slots than a persist mask (u16) can hold.
    #[error("the Crazyflie reports {0} base-station slots, more than the 16 a mask holds")]
    TooManySlots(usize),
    /// A new geometry for a slot the firmware does not have.
    #[error("base-station slot {slot} out of range (firmware has {slots})")]
    SlotOutOfRange {
        /// Requested slot.
        slot: u8,
        /// Slots available.
        slots: u8,
    },
    /// A new record is marked invalid (use "clear" by leaving the slot out).
    #[error("the new geometry of slot {0} is marked invalid")]
    InvalidRecord(u8),
    /// A new record has a NaN/infinite number or a rotation that is not a rotation.
    #[error("the new geometry of slot {0} is not a finite pose with an orthonormal rotation")]
    NotAPose(u8),
    /// Nothing to write.
    #[error("no geometry to write")]
    Empty,
    /// A record in the Crazyflie's RAM is no longer the one the plan was made against
    /// (another client wrote it, or the Crazyflie rebooted and loaded its flash): nothing was
    /// written. Plan again to see what the write would change now.
    #[error("the {what} of BS {} on the Crazyflie changed since the write was planned (another client or a reboot?): nothing was written; plan the write again", u16::from(*slot) + 1)]
    ChangedSincePlanned {
        /// "geometry" or "calibration".
        what: &'static str,
        /// Slot (0-based; "BS 1" is slot 0).
        slot: u8,
    },
    /// The plan was made for a Crazyflie with another slot count (re-plan after reconnecting).
    #[error("the plan covers {planned} slots but this Crazyflie has {slots}")]
    SlotCountChanged {
        /// Slots in the plan.
        planned: usize,
        /// Slots the Crazyflie has.
        slots: u8,
    },
}

/// Every slot of the Crazyflie, old versus new, in slot order.
#[derive(Clone, Debug, PartialEq)]
pub struct GeometryWritePlan {
    /// One entry per firmware slot.
    pub slots: Vec<SlotPlan>,
}

impl GeometryWritePlan {
    /// Plan writing `new` (by slot) over `current` (what [`crate::Crazyflie::read_geometries`]
    /// returned: one record per firmware slot).
    pub fn new(current: &[GeometryRecord], new: &BTreeMap<u8, GeometryRecord>) -> Result<Self, PlanError> {
        if current.len() > MAX_SLOTS as usize {
            return Err(PlanError::TooManySlots(current.len()));
        }
        if new.is_empty() {
            return Err(PlanError::Empty);
        }
        let n = current.len() as u8;
        for (&slot, rec) in new {
            if slot >= n {
                return Err(PlanError::SlotOutOfRange { slot, slots: n });
            }
            if !rec.valid {
                return Err(PlanError::InvalidRecord(slot));
            }
            if !is_pose(rec) {
                return Err(PlanError::NotAPose(slot));
            }
        }
        let empty = GeometryRecord { origin: [0.0; 3], rotation: [[0.0; 3]; 3], valid: false };
        let slots = current
            .iter()
            .enumerate()
            .map(|(i, old)| {
                let slot = i as u8;
                let (change, record) = match new.get(&slot) {
                    Some(rec) if old.valid && old == rec => (SlotChange::Unchanged, *rec),
                    Some(rec) if old.valid => (
                        SlotChange::Changed {
                            position_delta_m: distance(&old.origin, &rec.origin),
                            rotation_delta_rad: rotation_angle_between(&old.rotation, &rec.rotation),
                        },
                        *rec,
                    ),
                    Some(rec) => (SlotChange::New, *rec),
                    None if old.valid => (SlotChange::Cleared, empty),
                    None => (SlotChange::Empty, empty),
                };
                SlotPlan { slot, change, record, old: *old, persisted: slot <= MAX_PERSIST_SLOT, calibration: None }
            })
            .collect();
        Ok(GeometryWritePlan { slots })
    }

    /// Also write calibrations, as cflib's `write_and_store_config` does when given some: every
    /// slot, those not in `new` as the invalid all-zero record, persisted with the same mask as
    /// the geometry. `current` is what [`crate::Crazyflie::read_calibrations`] returned.
    pub fn with_calibrations(
        mut self,
        current: &[CalibrationRecord],
        new: &BTreeMap<u8, CalibrationRecord>,
    ) -> Result<Self, PlanError> {
        if current.len() != self.slots.len() {
            return Err(PlanError::SlotCountChanged { planned: self.slots.len(), slots: current.len() as u8 });
        }
        let n = current.len() as u8;
        if let Some(&slot) = new.keys().find(|&&s| s >= n) {
            return Err(PlanError::SlotOutOfRange { slot, slots: n });
        }
        for (s, old) in self.slots.iter_mut().zip(current) {
            let record = new.get(&s.slot).copied().unwrap_or_default();
            s.calibration = Some(CalibrationPlan { record, old: *old });
        }
        Ok(self)
    }

    /// Does the plan write calibrations too?
    pub fn writes_calibrations(&self) -> bool {
        self.slots.iter().any(|s| s.calibration.is_some())
    }

    /// The calibration persist mask: the geometry persist mask if calibrations are written, else 0.
    pub fn calibration_persist_mask(&self) -> u16 {
        if self.writes_calibrations() {
            self.persist_mask()
        } else {
            0
        }
    }

    /// Slots whose geometry the write changes (new, changed or cleared): 0 when every slot
    /// already holds what would be written.
    pub fn geometry_changes(&self) -> u16 {
        self.mask(|s| !matches!(s.change, SlotChange::Unchanged | SlotChange::Empty))
    }

    /// Slots whose calibration the write changes (0 when it writes none, or every slot already
    /// holds what would be written).
    pub fn calibration_changes(&self) -> u16 {
        self.mask(|s| s.calibration.is_some_and(|c| !c.unchanged()))
    }

    /// Slots that hold a valid geometry after the write.
    pub fn geometry_held(&self) -> u16 {
        self.mask(|s| !matches!(s.change, SlotChange::Cleared | SlotChange::Empty))
    }

    /// Slots whose valid geometry the write invalidates ([`GeometryWritePlan::cleared`] as a mask).
    pub fn geometry_cleared(&self) -> u16 {
        self.mask(|s| s.change == SlotChange::Cleared)
    }

    /// Slots whose valid calibration the write invalidates.
    pub fn calibration_cleared(&self) -> u16 {
        self.mask(|s| s.calibration.is_some_and(|c| c.old.valid && !c.record.valid))
    }

    /// The same plan without its calibration part: the geometry alone is written and persisted.
    pub fn without_calibrations(mut self) -> Self {
        self.slots.iter_mut().for_each(|s| s.calibration = None);
        self
    }

    fn mask(&self, f: impl Fn(&SlotPlan) -> bool) -> u16 {
        // `new` refuses more than 16 slots, so every slot has its bit.
        self.slots.iter().filter(|s| f(s)).fold(0, |m, s| m | 1 << s.slot)
    }

    /// Slots whose valid geometry will be invalidated.
    pub fn cleared(&self) -> impl Iterator<Item = u8> + '_ {
        self.slots.iter().filter(|s| s.change == SlotChange::Cleared).map(|s| s.slot)
    }

    /// The geometry persist mask: every slot that can be persisted.
    pub fn persist_mask(&self) -> u16 {
        self.slots.iter().filter(|s| s.persisted).fold(0, |m, s| m | 1 << s.slot)
    }

    /// The records to write, by slot (all of them).
    pub fn records(&self) -> BTreeMap<u8, GeometryRecord> {
        self.slots.iter().map(|s| (s.slot, s.record)).collect()
    }

    /// The records RAM held when the plan was made, by slot (all of them).
    pub fn old_records(&self) -> BTreeMap<u8, GeometryRecord> {
        self.slots.iter().map(|s| (s.slot, s.old)).collect()
    }
}

fn distance(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).powi(2)).sum::<f64>().sqrt()
}

/// Angle of `aᵀ·b`: acos((trace − 1) / 2), clamped against rounding.
fn rotation_angle_between(a: &[[f32; 3]; 3], b: &[[f32; 3]; 3]) -> f64 {
    let trace: f64 = (0..3).map(|i| (0..3).map(|k| a[k][i] as f64 * b[k][i] as f64).sum::<f64>()).sum();
    ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

/// Finite numbers and `RᵀR ≈ I`, `det R ≈ 1` (within f32 storage precision).
fn is_pose(g: &GeometryRecord) -> bool {
    let r = &g.rotation;
    if !g.origin.iter().chain(r.iter().flatten()).all(|v| v.is_finite()) {
        return false;
    }
    let m = |i: usize, j: usize| r[i][j] as f64;
    let orthonormal = (0..3).all(|i| {
        (0..3).all(|j| {
            let dot: f64 = (0..3).map(|k| m(k, i) * m(k, j)).sum();
            (dot - if i == j { 1.0 } else { 0.0 }).abs() < 1e-3
        })
    });
    let det = m(0, 0) * (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1)) - m(0, 1) * (m(1, 0) * m(2, 2) - m(1, 2) * m(2, 0))
        + m(0, 2) * (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0));
    orthonormal && (det - 1.0).abs() < 1e-3
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geo(x: f32, yaw: f32) -> GeometryRecord {
        let (s, c) = yaw.sin_cos();
        GeometryRecord { origin: [x, 0.0, 2.0], rotation: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], valid: true }
    }

    #[test]
    fn every_slot_is_planned_and_stale_ones_are_cleared() {
        let invalid = GeometryRecord { origin: [0.0; 3], rotation: [[0.0; 3]; 3], valid: false };
        let current = vec![geo(1.0, 0.0), geo(2.0, 0.0), invalid, geo(4.0, 0.0)];
        let new: BTreeMap<u8, GeometryRecord> = [(0, geo(1.0, 0.0)), (1, geo(2.5, 0.1)), (2, geo(3.0, 0.0))].into();
        let plan = GeometryWritePlan::new(&current, &new).unwrap();
        let changes: Vec<SlotChange> = plan.slots.iter().map(|s| s.change).collect();
        assert_eq!(changes[0], SlotChange::Unchanged);
        let SlotChange::Changed { position_delta_m, rotation_delta_rad } = changes[1] else { panic!("{changes:?}") };
        assert!((position_delta_m - 0.5).abs() < 1e-6 && (rotation_delta_rad - 0.1).abs() < 1e-4);
        assert_eq!(changes[2], SlotChange::New);
        assert_eq!(changes[3], SlotChange::Cleared);
        assert_eq!(plan.cleared().collect::<Vec<_>>(), vec![3]);
        assert_eq!((plan.geometry_held(), plan.geometry_cleared()), (0b0111, 0b1000));
        assert!(!plan.slots[3].record.valid);
        assert_eq!(plan.persist_mask(), 0b1111);
        assert_eq!(plan.records().len(), 4);
    }

    #[test]
    fn plans_are_validated_before_anything_is_sent() {
        let current = vec![geo(1.0, 0.0); 4];
        let one = |slot: u8, g: GeometryRecord| GeometryWritePlan::new(&current, &[(slot, g)].into());
        assert_eq!(one(4, geo(1.0, 0.0)), Err(PlanError::SlotOutOfRange { slot: 4, slots: 4 }));
        assert_eq!(one(0, GeometryRecord { valid: false, ..geo(1.0, 0.0) }), Err(PlanError::InvalidRecord(0)));
        assert_eq!(
            one(0, GeometryRecord { origin: [f32::NAN, 0.0, 0.0], ..geo(1.0, 0.0) }),
            Err(PlanError::NotAPose(0))
        );
        let mut mirrored = geo(1.0, 0.0);
        mirrored.rotation[2][2] = -1.0;
        assert_eq!(one(0, mirrored), Err(PlanError::NotAPose(0)));
        assert_eq!(GeometryWritePlan::new(&current, &BTreeMap::new()), Err(PlanError::Empty));
        assert_eq!(
            GeometryWritePlan::new(&vec![geo(1.0, 0.0); 17], &[(0, geo(1.0, 0.0))].into()),
            Err(PlanError::TooManySlots(17))
        );
        // A 16-slot build: slots 10.. are written but cannot be persisted.
        let plan = GeometryWritePlan::new(&vec![geo(1.0, 0.0); 16], &[(12, geo(1.0, 0.0))].into()).unwrap();
        assert_eq!(plan.persist_mask(), 0x03FF);
        assert!(!plan.slots[12].persisted);
    }

    #[test]
    fn the_plan_keeps_what_ram_held_for_a_restore_and_plans_calibrations_for_every_slot() {
        let invalid = GeometryRecord { origin: [0.0; 3], rotation: [[0.0; 3]; 3], valid: false };
        let current = vec![geo(1.0, 0.0), invalid, geo(3.0, 0.2)];
        let plan = GeometryWritePlan::new(&current, &[(1, geo(2.0, 0.0))].into()).unwrap();
        assert_eq!(plan.slots.iter().map(|s| s.old).collect::<Vec<_>>(), current);
        assert_eq!(plan.old_records(), current.iter().enumerate().map(|(i, g)| (i as u8, *g)).collect());
        assert!(!plan.writes_calibrations() && plan.calibration_persist_mask() == 0);

        let cal = |uid: u32| CalibrationRecord { uid, valid: true, ..Default::default() };
        let old_cal = vec![cal(1), cal(2), CalibrationRecord::default()];
        let with = plan.clone().with_calibrations(&old_cal, &[(2, cal(9))].into()).unwrap();
        let planned: Vec<CalibrationPlan> = with.slots.iter().map(|s| s.calibration.unwrap()).collect();
        assert_eq!(planned.iter().map(|c| c.old).collect::<Vec<_>>(), old_cal);
        assert_eq!(
            planned.iter().map(|c| c.record).collect::<Vec<_>>(),
            vec![Default::default(), Default::default(), cal(9)]
        );
        assert_eq!(with.calibration_persist_mask(), 0b111);
        // Slots 0 and 1 lose their calibration, slot 2 gets one.
        assert_eq!(with.calibration_changes(), 0b111);
        assert_eq!(with.calibration_cleared(), 0b011);
        assert_eq!(with.geometry_changes(), 0b111);
        assert_eq!(with.clone().without_calibrations(), plan);
        let same = plan.clone().with_calibrations(&old_cal, &[(0, cal(1)), (1, cal(2))].into()).unwrap();
        assert_eq!(same.calibration_changes(), 0, "{same:?}");
        let junk = CalibrationRecord { uid: 5, ..Default::default() };
        let same = plan.clone().with_calibrations(&[cal(1), cal(2), junk], &[(0, cal(1)), (1, cal(2))].into()).unwrap();
        assert_eq!(
            same.calibration_changes(),
            0,
            "an invalid record that stays invalid changes nothing, whatever its bytes"
        );
        assert_eq!(
            plan.clone().with_calibrations(&old_cal, &[(3, cal(9))].into()),
            Err(PlanError::SlotOutOfRange { slot: 3, slots: 3 })
        );
        assert_eq!(
            plan.with_calibrations(&old_cal[..2], &[(0, cal(9))].into()),
            Err(PlanError::SlotCountChanged { planned: 3, slots: 2 })
        );
    }
}
