//! Lighthouse memory (memory type `0x14`) records, slot layout and status bitmaps.
//!
//! | Address | Content |
//! |---|---|
//! | `0x0000 + i·0x100` | geometry of base station `i` (49 bytes, C struct padded to 52) |
//! | `0x1000 + i·0x100` | calibration of base station `i` (61 bytes) |
//!
//! Memory size = `0x1000 + N·61` ⇒ `N = (size − 0x1000) / 61` slots (default 4 → 4340).
//!
//! Geometry record (little-endian, packed):
//!
//! | Offset | Type | Field |
//! |---|---|---|
//! | 0 | f32 × 3 | origin, world frame (m) |
//! | 12 | f32 × 9 | rotation `world_from_bs`, row-major (rows at 12, 24, 36) |
//! | 48 | u8 | valid (0/1) |
//!
//! Calibration record: sweep 0 at 0 and sweep 1 at 28, each 7 × f32
//! (phase, tilt, curve, gibmag, gibphase, ogeemag, ogeephase); uid u32 at 56; valid u8 at 60.
//!
//! A write into a record first clears its valid flag, then copies; so records are written
//! as one in-order chunk sequence whose last chunk carries the valid byte
//! ([`BsGeometry::write_requests`], [`BsCalibration::write_requests`]: 24 + 24 + 1 and 24 + 24 + 13).
//!
//! This crate keeps records in their wire precision (`f32`) and has no dependency on the
//! geometry crate; the link crate converts to `Pose` / `Calibration`.

use crate::error::{ProtocolError, Result};
use crate::mem::{read_chunks, write_chunks, MemId, MemRequest, MemType};
use crate::wire::Reader;

/// Memory type code of the Lighthouse memory ([`MemType::Lighthouse`]).
pub const MEM_TYPE: u8 = MemType::Lighthouse as u8;
/// Base address of the geometry pages.
pub const GEOMETRY_BASE: u32 = 0x0000;
/// Base address of the calibration pages.
pub const CALIBRATION_BASE: u32 = 0x1000;
/// Page size per slot.
pub const PAGE_SIZE: u32 = 0x100;
/// Highest number of slots the wire formats address (ids 0..=15; u16 masks).
pub const MAX_SLOTS: u8 = 16;
/// Slots above this index make the firmware's persist key generation assert.
pub const MAX_PERSIST_SLOT: u8 = 9;

/// Param `lighthouse.systemType` (u8).
pub const PARAM_SYSTEM_TYPE: (&str, &str) = ("lighthouse", "systemType");
/// Param `lighthouse.bsCalibReset` (u8, write 1 to clear `bsCalUd`).
pub const PARAM_CALIB_RESET: (&str, &str) = ("lighthouse", "bsCalibReset");
/// Param `deck.bcLighthouse4` (u8 RO, 1 if the deck is present).
pub const PARAM_DECK_PRESENT: (&str, &str) = ("deck", "bcLighthouse4");

/// `lighthouse.systemType` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum SystemType {
    /// 1: Lighthouse V1 (2 base stations).
    Lh1 = 1,
    /// 2: Lighthouse V2 (default).
    #[default]
    Lh2 = 2,
}

impl TryFrom<u8> for SystemType {
    type Error = ProtocolError;
    fn try_from(v: u8) -> Result<SystemType> {
        match v {
            1 => Ok(SystemType::Lh1),
            2 => Ok(SystemType::Lh2),
            _ => Err(ProtocolError::OutOfRange { what: "lighthouse.systemType", value: v.into(), min: 1, max: 2 }),
        }
    }
}

/// A base-station slot index below the Lighthouse memory's slot count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BsSlot(u8);

impl BsSlot {
    /// The 0-based index (LH2 channel − 1).
    pub fn get(self) -> u8 {
        self.0
    }

    /// Address of this slot's geometry record.
    pub fn geometry_addr(self) -> u32 {
        GEOMETRY_BASE + u32::from(self.0) * PAGE_SIZE
    }

    /// Address of this slot's calibration record.
    pub fn calibration_addr(self) -> u32 {
        CALIBRATION_BASE + u32::from(self.0) * PAGE_SIZE
    }
}

/// The slot layout of one Lighthouse memory, from its reported size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LighthouseLayout {
    slots: u8,
}

impl LighthouseLayout {
    /// Layout for a memory of `size` bytes: `N = (size − 0x1000) / 61`. `Err` if that is not
    /// 1..=16 slots.
    pub fn from_mem_size(size: u32) -> Result<LighthouseLayout> {
        let n = size.checked_sub(CALIBRATION_BASE).map(|d| d / BsCalibration::SIZE as u32).unwrap_or(0);
        if (1..=u32::from(MAX_SLOTS)).contains(&n) {
            Ok(LighthouseLayout { slots: n as u8 })
        } else {
            Err(ProtocolError::OutOfRange {
                what: "Lighthouse slot count",
                value: n.into(),
                min: 1,
                max: MAX_SLOTS.into(),
            })
        }
    }

    /// Layout with `slots` slots (1..=16), e.g. for a simulator.
    pub fn with_slots(slots: u8) -> Result<LighthouseLayout> {
        if (1..=MAX_SLOTS).contains(&slots) {
            Ok(LighthouseLayout { slots })
        } else {
            Err(ProtocolError::OutOfRange {
                what: "Lighthouse slot count",
                value: slots.into(),
                min: 1,
                max: MAX_SLOTS.into(),
            })
        }
    }

    /// Number of slots `N`.
    pub fn slots(self) -> u8 {
        self.slots
    }

    /// Memory size the firmware reports for this layout: `0x1000 + N·61`.
    pub fn mem_size(self) -> u32 {
        CALIBRATION_BASE + u32::from(self.slots) * BsCalibration::SIZE as u32
    }

    /// Slot `i`; `Err` unless `i < N`.
    pub fn slot(self, i: u8) -> Result<BsSlot> {
        if i < self.slots {
            Ok(BsSlot(i))
        } else {
            Err(ProtocolError::OutOfRange {
                what: "base-station slot",
                value: i.into(),
                min: 0,
                max: u64::from(self.slots) - 1,
            })
        }
    }

    /// All slots.
    pub fn all_slots(self) -> impl Iterator<Item = BsSlot> {
        (0..self.slots).map(BsSlot)
    }
}

/// A bitmap over base-station slots (log `lighthouse.bs*`, persist masks): bit i = slot i.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct BsBitmap(pub u16);

impl BsBitmap {
    /// `true` if bit `i` is set (false for i ≥ 16).
    pub fn contains(self, i: u8) -> bool {
        i < 16 && self.0 & (1 << i) != 0
    }

    /// Sets bit `i` (ignored for i ≥ 16).
    pub fn insert(&mut self, i: u8) {
        if i < 16 {
            self.0 |= 1 << i;
        }
    }

    /// Set bits in increasing order.
    pub fn iter(self) -> impl Iterator<Item = u8> {
        (0..16u8).filter(move |&i| self.contains(i))
    }
}

impl FromIterator<u8> for BsBitmap {
    fn from_iter<T: IntoIterator<Item = u8>>(iter: T) -> Self {
        let mut b = BsBitmap::default();
        for i in iter {
            b.insert(i);
        }
        b
    }
}

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

/// Geometry of one base station, as stored in the Lighthouse memory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BsGeometry {
    /// Base-station position in the world frame, metres.
    pub origin: [f32; 3],
    /// Rotation `world_from_bs`, `rotation[row][col]` (columns are the BS axes in world).
    pub rotation: [[f32; 3]; 3],
    /// Valid flag.
    pub valid: bool,
}

impl BsGeometry {
    /// Meaningful record size.
    pub const SIZE: usize = 49;
    /// Size of the padded C struct; reads ending at ≤ 52 bytes into the page are accepted.
    pub const STRUCT_SIZE: usize = 52;
    /// Offset of the valid byte.
    pub const VALID_OFFSET: usize = 48;

    /// The 49 record bytes.
    pub fn to_bytes(&self) -> [u8; Self::SIZE] {
        let mut v = Vec::with_capacity(Self::SIZE);
        put_f32s(&mut v, &self.origin);
        for row in &self.rotation {
            put_f32s(&mut v, row);
        }
        v.push(u8::from(self.valid));
        let mut out = [0u8; Self::SIZE];
        out.copy_from_slice(&v);
        out
    }

    /// Chunked writes of this record into `slot` (24 + 24 + 1, valid byte last).
    pub fn write_requests(&self, mem: MemId, slot: BsSlot) -> Result<Vec<MemRequest>> {
        write_chunks(mem, slot.geometry_addr(), &self.to_bytes())
    }

    /// Chunked reads of the geometry record of `slot` (24 + 24 + 1).
    pub fn read_requests(mem: MemId, slot: BsSlot) -> Result<Vec<MemRequest>> {
        read_chunks(mem, slot.geometry_addr(), Self::SIZE as u32)
    }
}

impl TryFrom<&[u8]> for BsGeometry {
    type Error = ProtocolError;

    /// Decodes 49..=52 bytes (a read of the padded struct is accepted; padding ignored).
    fn try_from(b: &[u8]) -> Result<BsGeometry> {
        crate::wire::check_max("geometry record", Self::STRUCT_SIZE, b.len())?;
        let mut r = Reader::new("geometry record", b);
        let mut g = BsGeometry::default();
        for x in &mut g.origin {
            *x = r.f32()?;
        }
        for row in &mut g.rotation {
            for x in row.iter_mut() {
                *x = r.f32()?;
            }
        }
        g.valid = r.u8()? != 0;
        Ok(g)
    }
}

/// Calibration of one sweep (LH2 OOTX fields; `ogee*` unused by LH1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CalibSweep {
    /// Phase, rad.
    pub phase: f32,
    /// Tilt, rad.
    pub tilt: f32,
    /// Curve.
    pub curve: f32,
    /// Gib magnitude.
    pub gibmag: f32,
    /// Gib phase, rad.
    pub gibphase: f32,
    /// Ogee magnitude.
    pub ogeemag: f32,
    /// Ogee phase, rad.
    pub ogeephase: f32,
}

impl CalibSweep {
    fn fields(&self) -> [f32; 7] {
        [self.phase, self.tilt, self.curve, self.gibmag, self.gibphase, self.ogeemag, self.ogeephase]
    }

    fn from_fields(f: [f32; 7]) -> CalibSweep {
        let [phase, tilt, curve, gibmag, gibphase, ogeemag, ogeephase] = f;
        CalibSweep { phase, tilt, curve, gibmag, gibphase, ogeemag, ogeephase }
    }
}

/// Calibration of one base station, as stored in the Lighthouse memory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BsCalibration {
    /// Sweep 0 and sweep 1.
    pub sweeps: [CalibSweep; 2],
    /// Base-station UID.
    pub uid: u32,
    /// Valid flag.
    pub valid: bool,
}

impl BsCalibration {
    /// Record size.
    pub const SIZE: usize = 61;
    /// Offset of the uid.
    pub const UID_OFFSET: usize = 56;
    /// Offset of the valid byte.
    pub const VALID_OFFSET: usize = 60;

    /// The 61 record bytes.
    pub fn to_bytes(&self) -> [u8; Self::SIZE] {
        let mut v = Vec::with_capacity(Self::SIZE);
        for s in &self.sweeps {
            put_f32s(&mut v, &s.fields());
        }
        v.extend_from_slice(&self.uid.to_le_bytes());
        v.push(u8::from(self.valid));
        let mut out = [0u8; Self::SIZE];
        out.copy_from_slice(&v);
        out
    }

    /// Chunked writes of this record into `slot` (24 + 24 + 13, valid byte last).
    pub fn write_requests(&self, mem: MemId, slot: BsSlot) -> Result<Vec<MemRequest>> {
        write_chunks(mem, slot.calibration_addr(), &self.to_bytes())
    }

    /// Chunked reads of the calibration record of `slot` (24 + 24 + 13).
    pub fn read_requests(mem: MemId, slot: BsSlot) -> Result<Vec<MemRequest>> {
        read_chunks(mem, slot.calibration_addr(), Self::SIZE as u32)
    }
}

impl TryFrom<&[u8]> for BsCalibration {
    type Error = ProtocolError;

    /// Decodes exactly 61 bytes.
    fn try_from(b: &[u8]) -> Result<BsCalibration> {
        crate::wire::check_max("calibration record", Self::SIZE, b.len())?;
        let mut r = Reader::new("calibration record", b);
        let mut c = BsCalibration::default();
        for s in &mut c.sweeps {
            let mut f = [0f32; 7];
            for x in &mut f {
                *x = r.f32()?;
            }
            *s = CalibSweep::from_fields(f);
        }
        c.uid = r.u32()?;
        c.valid = r.u8()? != 0;
        Ok(c)
    }
}

/// Log variables of the Lighthouse status view (group `lighthouse`, §6.6), with their
/// log type codes: the u16 bitmaps and the u8 `status`. 15 bytes: one log block.
pub const STATUS_LOG_VARS: [(&str, &str, u8); 8] = [
    ("lighthouse", "bsAvailable", 2),
    ("lighthouse", "bsReceive", 2),
    ("lighthouse", "bsActive", 2),
    ("lighthouse", "bsCalVal", 2),
    ("lighthouse", "bsGeoVal", 2),
    ("lighthouse", "bsCalCon", 2),
    ("lighthouse", "bsCalUd", 2),
    ("lighthouse", "status", 1),
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mem::MemCount;

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.chars().filter(|c| !c.is_whitespace()).collect();
        (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
    }

    #[test]
    fn geometry_vector_from_spec() {
        // solver.md §7.1: origin (2, -1.5, 2.75), valid => 00000040 0000c0bf 00003040 ... 01
        let g = BsGeometry {
            origin: [2.0, -1.5, 2.75],
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            valid: true,
        };
        let expected = hex("00000040 0000c0bf 00003040
             0000803f 00000000 00000000
             00000000 0000803f 00000000
             00000000 00000000 0000803f 01");
        assert_eq!(g.to_bytes().to_vec(), expected);
        assert_eq!(BsGeometry::try_from(&expected[..]).unwrap(), g);
        // the 52-byte padded read decodes too
        let mut padded = expected.clone();
        padded.extend([0xAA, 0xBB, 0xCC]);
        assert_eq!(BsGeometry::try_from(&padded[..]).unwrap(), g);
        assert!(BsGeometry::try_from(&expected[..48]).is_err());
        assert!(BsGeometry::try_from(&[0u8; 53][..]).is_err());
        assert_eq!(expected[BsGeometry::VALID_OFFSET], 1);
    }

    #[test]
    fn calibration_vector() {
        let c = BsCalibration {
            sweeps: [
                CalibSweep {
                    phase: 1.0,
                    tilt: -0.5,
                    curve: 0.0,
                    gibmag: 0.0,
                    gibphase: 0.0,
                    ogeemag: 0.0,
                    ogeephase: 2.0,
                },
                CalibSweep {
                    phase: 0.0,
                    tilt: 0.5,
                    curve: 0.0,
                    gibmag: 0.0,
                    gibphase: 0.0,
                    ogeemag: 0.0,
                    ogeephase: 0.0,
                },
            ],
            uid: 0x1234_5678,
            valid: true,
        };
        let expected = hex("0000803f 000000bf 00000000 00000000 00000000 00000000 00000040
             00000000 0000003f 00000000 00000000 00000000 00000000 00000000
             78563412 01");
        assert_eq!(c.to_bytes().to_vec(), expected);
        assert_eq!(BsCalibration::try_from(&expected[..]).unwrap(), c);
        assert_eq!(expected[BsCalibration::UID_OFFSET], 0x78);
        assert!(BsCalibration::try_from(&expected[..60]).is_err());
        assert!(BsCalibration::try_from(&[0u8; 62][..]).is_err());
    }

    #[test]
    fn layout_and_addresses() {
        let l = LighthouseLayout::from_mem_size(4340).unwrap();
        assert_eq!(l.slots(), 4);
        assert_eq!(l.mem_size(), 4340);
        assert!(LighthouseLayout::from_mem_size(0x1000).is_err());
        assert!(LighthouseLayout::from_mem_size(0x1000 + 17 * 61).is_err());
        assert_eq!(LighthouseLayout::from_mem_size(0x1000 + 16 * 61).unwrap().slots(), 16);
        assert!(l.slot(4).is_err());
        let s = l.slot(3).unwrap();
        assert_eq!((s.geometry_addr(), s.calibration_addr()), (0x300, 0x1300));
        assert_eq!(l.all_slots().count(), 4);
        assert_eq!(SystemType::try_from(2).unwrap(), SystemType::Lh2);
        assert!(SystemType::try_from(3).is_err());
        let b: BsBitmap = [0u8, 2, 15, 16].into_iter().collect();
        assert_eq!(b, BsBitmap(0x8005));
        assert_eq!(b.iter().collect::<Vec<_>>(), vec![0, 2, 15]);
    }

    #[test]
    fn write_order_puts_valid_last() {
        let mem = MemCount::new(3).id(1).unwrap();
        let slot = LighthouseLayout::with_slots(4).unwrap().slot(2).unwrap();
        let g = BsGeometry { valid: true, ..Default::default() };
        let w = g.write_requests(mem, slot).unwrap();
        let layout: Vec<(u32, Vec<u8>)> = w
            .iter()
            .map(|r| match r {
                MemRequest::Write { addr, data, .. } => (*addr, data.as_bytes().to_vec()),
                _ => unreachable!(),
            })
            .collect();
        assert_eq!(
            layout.iter().map(|(a, d)| (*a, d.len())).collect::<Vec<_>>(),
            vec![(0x200, 24), (0x218, 24), (0x230, 1)]
        );
        assert_eq!(layout[2].1, vec![1]);
        let c = BsCalibration { valid: true, ..Default::default() };
        let w = c.write_requests(mem, slot).unwrap();
        let last = w.last().unwrap().to_packet().to_bytes();
        assert_eq!(last.len(), 1 + 5 + 13);
        assert_eq!(&last[1..6], &[1, 0x30, 0x12, 0, 0]);
        assert_eq!(*last.last().unwrap(), 1);
        assert_eq!(BsGeometry::read_requests(mem, slot).unwrap().len(), 3);
        assert_eq!(BsCalibration::read_requests(mem, slot).unwrap().len(), 3);
    }
}
