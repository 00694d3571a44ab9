//! Memory subsystem (CRTP port 4): enumeration, chunked read and write.
//!
//! | Ch | Request | Reply |
//! |---|---|---|
//! | 0 | `[0x01]` GET_NBR_OF_MEMS | `[0x01, count:u8]` |
//! | 0 | `[0x02, id]` GET_MEM_INFO | `[0x02, id, type:u8, size:u32, serial…]` (15–19 bytes) |
//! | 1 | `[id, addr:u32, len:u8]` READ | `[id, addr:u32, status:u8, data…]`: status 0 ⇒ `len` bytes, 5 (EIO) ⇒ none |
//! | 2 | `[id, addr:u32, data…]` WRITE | `[id, addr:u32, status:u8]` |
//!
//! What halts or corrupts the firmware, and how the types prevent it:
//!
//! * a memory id ≥ the reported count (`ASSERT`): a [`MemId`] can only be obtained from a
//!   [`MemCount`] (decoded from the GET_NBR_OF_MEMS reply) via [`MemCount::id`], which checks it;
//! * a read `len` > 24 (the firmware writes past its packet buffer): [`ReadLen`] is 1..=24;
//! * write data > 25 bytes: [`WriteData`] is 1..=25 bytes ([`write_chunks`] uses 24).
//!
//! The device-side decoder [`MemRequest::decode`] applies the same checks against the
//! simulator's own count, so an invalid request is an `Err` (a test failure) there too.

use crate::crtp::{Channel, CrtpPacket, Header, Port};
use crate::error::{ProtocolError, Result};
use crate::wire::{check_max, Reader};

/// Info channel (count, info).
pub const INFO_CHANNEL: Channel = Channel::C0;
/// Read channel.
pub const READ_CHANNEL: Channel = Channel::C1;
/// Write channel.
pub const WRITE_CHANNEL: Channel = Channel::C2;
/// Largest read `len` (30 − 6 header bytes).
pub const MAX_READ_LEN: u8 = 24;
/// Largest write data length (30 − 5 header bytes).
pub const MAX_WRITE_LEN: usize = 25;
/// Chunk size used by [`read_chunks`] and [`write_chunks`] (as cflib and crazyflie-lib).
pub const CHUNK_SIZE: usize = 24;
/// Status byte of a successful read/write.
pub const STATUS_OK: u8 = 0;
/// Status byte of a refused read/write (EIO).
pub const STATUS_EIO: u8 = 5;

const CMD_GET_COUNT: u8 = 0x01;
const CMD_GET_INFO: u8 = 0x02;

/// Memory type codes (GET_MEM_INFO byte 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
#[non_exhaustive]
pub enum MemType {
    /// 0x00 I2C EEPROM (config block).
    I2cEeprom = 0x00,
    /// 0x01 1-wire deck memory.
    OneWire = 0x01,
    /// 0x10 LED ring.
    LedRing = 0x10,
    /// 0x11 Loco.
    Loco = 0x11,
    /// 0x12 trajectory.
    Trajectory = 0x12,
    /// 0x13 Loco2.
    Loco2 = 0x13,
    /// 0x14 Lighthouse (geometry + calibration).
    Lighthouse = 0x14,
    /// 0x15 memory tester (`addr & 0xFF` in every byte).
    MemoryTester = 0x15,
    /// 0x16 µSD.
    Usd = 0x16,
    /// 0x17 LED memory.
    LedMemory = 0x17,
    /// 0x18 app.
    App = 0x18,
    /// 0x19 deck memory.
    DeckMemory = 0x19,
    /// 0x20 deck-ctrl DFU.
    DeckCtrlDfu = 0x20,
    /// 0x21 deck-ctrl.
    DeckCtrl = 0x21,
}

impl MemType {
    /// The type for a code, `None` if unknown.
    pub fn from_code(code: u8) -> Option<MemType> {
        use MemType::*;
        Some(match code {
            0x00 => I2cEeprom,
            0x01 => OneWire,
            0x10 => LedRing,
            0x11 => Loco,
            0x12 => Trajectory,
            0x13 => Loco2,
            0x14 => Lighthouse,
            0x15 => MemoryTester,
            0x16 => Usd,
            0x17 => LedMemory,
            0x18 => App,
            0x19 => DeckMemory,
            0x20 => DeckCtrlDfu,
            0x21 => DeckCtrl,
            _ => return None,
        })
    }
}

/// Number of memories reported by the Crazyflie; the only source of [`MemId`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MemCount(u8);

impl MemCount {
    /// A count (as reported by a GET_NBR_OF_MEMS reply, or a simulator's own count).
    pub fn new(count: u8) -> MemCount {
        MemCount(count)
    }

    /// The count.
    pub fn get(self) -> u8 {
        self.0
    }

    /// A memory id; `Err(MemIdOutOfRange)` unless `id < count`.
    pub fn id(self, id: u8) -> Result<MemId> {
        if id < self.0 {
            Ok(MemId(id))
        } else {
            Err(ProtocolError::MemIdOutOfRange { id, count: self.0 })
        }
    }

    /// All valid ids, in order.
    pub fn ids(self) -> impl Iterator<Item = MemId> {
        (0..self.0).map(MemId)
    }
}

/// A memory id below the reported count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MemId(u8);

impl MemId {
    /// The id.
    pub fn get(self) -> u8 {
        self.0
    }
}

impl From<MemId> for u8 {
    fn from(id: MemId) -> u8 {
        id.0
    }
}

/// A read length 1..=24.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ReadLen(u8);

impl ReadLen {
    /// The largest read, 24 bytes.
    pub const MAX: ReadLen = ReadLen(MAX_READ_LEN);

    /// `Err` unless `1 <= len <= 24`.
    pub fn new(len: u8) -> Result<ReadLen> {
        if (1..=MAX_READ_LEN).contains(&len) {
            Ok(ReadLen(len))
        } else {
            Err(ProtocolError::OutOfRange {
                what: "memory read length",
                value: len.into(),
                min: 1,
                max: MAX_READ_LEN.into(),
            })
        }
    }

    /// The length.
    pub fn get(self) -> u8 {
        self.0
    }
}

/// Write data, 1..=25 bytes.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct WriteData(Vec<u8>);

impl WriteData {
    /// `Err` unless `1 <= data.len() <= 25`.
    pub fn new(data: Vec<u8>) -> Result<WriteData> {
        if data.is_empty() {
            return Err(ProtocolError::Truncated { what: "memory write data", expected: 1, got: 0 });
        }
        check_max("memory write data", MAX_WRITE_LEN, data.len())?;
        Ok(WriteData(data))
    }

    /// The bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.0
    }
}

/// A memory's description (GET_MEM_INFO reply).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct MemInfo {
    /// Memory id (raw, as echoed).
    pub id: u8,
    /// Type code; see [`MemInfo::mem_type`].
    pub type_code: u8,
    /// Size in bytes.
    pub size: u32,
    /// Serial / 1-wire address bytes (≥ 8 in current firmware).
    pub serial: Vec<u8>,
}

impl MemInfo {
    /// The known memory type, if any.
    pub fn mem_type(&self) -> Option<MemType> {
        MemType::from_code(self.type_code)
    }
}

/// A memory request (host → Crazyflie).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum MemRequest {
    /// `[0x01]` on channel 0.
    GetCount,
    /// `[0x02, id]` on channel 0.
    GetInfo(MemId),
    /// `[id, addr, len]` on channel 1.
    Read {
        /// Memory.
        id: MemId,
        /// Start address.
        addr: u32,
        /// Length.
        len: ReadLen,
    },
    /// `[id, addr, data]` on channel 2.
    Write {
        /// Memory.
        id: MemId,
        /// Start address.
        addr: u32,
        /// Data.
        data: WriteData,
    },
}

impl MemRequest {
    /// The request packet.
    pub fn to_packet(&self) -> CrtpPacket {
        let (channel, data) = match self {
            MemRequest::GetCount => (INFO_CHANNEL, vec![CMD_GET_COUNT]),
            MemRequest::GetInfo(id) => (INFO_CHANNEL, vec![CMD_GET_INFO, id.0]),
            MemRequest::Read { id, addr, len } => {
                let mut v = vec![id.0];
                v.extend_from_slice(&addr.to_le_bytes());
                v.push(len.0);
                (READ_CHANNEL, v)
            }
            MemRequest::Write { id, addr, data } => {
                let mut v = vec![id.0];
                v.extend_from_slice(&addr.to_le_bytes());
                v.extend_from_slice(&data.0);
                (WRITE_CHANNEL, v)
            }
        };
        // lengths are bounded by the newtypes: at most 30 bytes
        CrtpPacket::with_header(Header::new(Port::MEM, channel), data).unwrap_or_else(|_| CrtpPacket::null())
    }

    /// Device side: decodes a request on port 4, validating it against the device's own
    /// `count` and the length limits. `Err` = a request that would halt or corrupt a real
    /// Crazyflie (or is malformed).
    pub fn decode(packet: &CrtpPacket, count: MemCount) -> Result<MemRequest> {
        if packet.port() != Port::MEM {
            return Err(ProtocolError::UnexpectedByte {
                what: "memory request port",
                offset: 0,
                found: packet.header().to_byte(),
            });
        }
        let mut r = Reader::new("memory request", packet.data());
        match packet.channel().get() {
            0 => match r.u8()? {
                CMD_GET_COUNT => {
                    r.finish()?;
                    Ok(MemRequest::GetCount)
                }
                CMD_GET_INFO => {
                    let id = count.id(r.u8()?)?;
                    r.finish()?;
                    Ok(MemRequest::GetInfo(id))
                }
                found => Err(ProtocolError::UnexpectedByte { what: "memory info command", offset: 0, found }),
            },
            1 => {
                let id = count.id(r.u8()?)?;
                let addr = r.u32()?;
                let len = ReadLen::new(r.u8()?)?;
                r.finish()?;
                Ok(MemRequest::Read { id, addr, len })
            }
            2 => {
                let id = count.id(r.u8()?)?;
                let addr = r.u32()?;
                let data = WriteData::new(r.rest().to_vec())?;
                Ok(MemRequest::Write { id, addr, data })
            }
            c => Err(ProtocolError::OutOfRange { what: "memory channel", value: c.into(), min: 0, max: 2 }),
        }
    }

    /// `true` if `reply` answers this request (same kind, id and address).
    pub fn is_answered_by(&self, reply: &MemReply) -> bool {
        match (self, reply) {
            (MemRequest::GetCount, MemReply::Count(_)) => true,
            (MemRequest::GetInfo(id), MemReply::Info(info)) => info.id == id.0,
            (MemRequest::Read { id, addr, .. }, MemReply::Read(r)) => r.id == id.0 && r.addr == *addr,
            (MemRequest::Write { id, addr, .. }, MemReply::Write(w)) => w.id == id.0 && w.addr == *addr,
            _ => false,
        }
    }
}

/// READ reply.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ReadReply {
    /// Memory id (raw, as echoed).
    pub id: u8,
    /// Address.
    pub addr: u32,
    /// 0 = ok, else errno (5 EIO).
    pub status: u8,
    /// Data (empty unless status is 0).
    pub data: Vec<u8>,
}

/// WRITE reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct WriteReply {
    /// Memory id (raw, as echoed).
    pub id: u8,
    /// Address.
    pub addr: u32,
    /// 0 = ok, else errno (5 EIO).
    pub status: u8,
}

/// A memory reply (Crazyflie → host).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum MemReply {
    /// GET_NBR_OF_MEMS reply.
    Count(MemCount),
    /// GET_MEM_INFO reply.
    Info(MemInfo),
    /// READ reply.
    Read(ReadReply),
    /// WRITE reply.
    Write(WriteReply),
}

impl MemReply {
    /// Decodes a reply packet on port 4.
    pub fn decode(packet: &CrtpPacket) -> Result<MemReply> {
        if packet.port() != Port::MEM {
            return Err(ProtocolError::UnexpectedByte {
                what: "memory reply port",
                offset: 0,
                found: packet.header().to_byte(),
            });
        }
        let mut r = Reader::new("memory reply", packet.data());
        match packet.channel().get() {
            0 => match r.u8()? {
                CMD_GET_COUNT => Ok(MemReply::Count(MemCount(r.u8()?))),
                CMD_GET_INFO => {
                    let id = r.u8()?;
                    let type_code = r.u8()?;
                    let size = r.u32()?;
                    Ok(MemReply::Info(MemInfo { id, type_code, size, serial: r.rest().to_vec() }))
                }
                found => Err(ProtocolError::UnexpectedByte { what: "memory info reply", offset: 0, found }),
            },
            1 => {
                let id = r.u8()?;
                let addr = r.u32()?;
                let status = r.u8()?;
                Ok(MemReply::Read(ReadReply { id, addr, status, data: r.rest().to_vec() }))
            }
            2 => {
                let id = r.u8()?;
                let addr = r.u32()?;
                let status = r.u8()?;
                r.finish()?;
                Ok(MemReply::Write(WriteReply { id, addr, status }))
            }
            c => Err(ProtocolError::OutOfRange { what: "memory channel", value: c.into(), min: 0, max: 2 }),
        }
    }

    /// Encodes the reply packet (device side). `Err` if it does not fit 30 bytes.
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        let (channel, v) = match self {
            MemReply::Count(c) => (INFO_CHANNEL, vec![CMD_GET_COUNT, c.0]),
            MemReply::Info(i) => {
                let mut v = vec![CMD_GET_INFO, i.id, i.type_code];
                v.extend_from_slice(&i.size.to_le_bytes());
                v.extend_from_slice(&i.serial);
                (INFO_CHANNEL, v)
            }
            MemReply::Read(r) => {
                let mut v = vec![r.id];
                v.extend_from_slice(&r.addr.to_le_bytes());
                v.push(r.status);
                v.extend_from_slice(&r.data);
                (READ_CHANNEL, v)
            }
            MemReply::Write(w) => {
                let mut v = vec![w.id];
                v.extend_from_slice(&w.addr.to_le_bytes());
                v.push(w.status);
                (WRITE_CHANNEL, v)
            }
        };
        CrtpPacket::with_header(Header::new(Port::MEM, channel), v)
    }
}

/// Reads of `len` bytes from `addr` in 24-byte chunks, increasing address order.
/// `Err` if the range overflows the 32-bit address space.
pub fn read_chunks(id: MemId, addr: u32, len: u32) -> Result<Vec<MemRequest>> {
    addr.checked_add(len).ok_or(ProtocolError::OutOfRange {
        what: "memory read end",
        value: u64::from(addr) + u64::from(len),
        min: 0,
        max: u32::MAX.into(),
    })?;
    let mut out = Vec::new();
    let mut done = 0u32;
    while done < len {
        let n = (len - done).min(CHUNK_SIZE as u32) as u8;
        out.push(MemRequest::Read { id, addr: addr + done, len: ReadLen(n) });
        done += u32::from(n);
    }
    Ok(out)
}

/// Writes of `data` at `addr` in 24-byte chunks, increasing address order (the last
/// chunk carries the last byte — the Lighthouse records' valid flag).
pub fn write_chunks(id: MemId, addr: u32, data: &[u8]) -> Result<Vec<MemRequest>> {
    let end = u64::from(addr) + data.len() as u64;
    if end > u64::from(u32::MAX) + 1 {
        return Err(ProtocolError::OutOfRange { what: "memory write end", value: end, min: 0, max: u32::MAX.into() });
    }
    Ok(data
        .chunks(CHUNK_SIZE)
        .enumerate()
        .map(|(i, c)| MemRequest::Write {
            id,
            addr: addr.wrapping_add((i * CHUNK_SIZE) as u32),
            data: WriteData(c.to_vec()),
        })
        .collect())
}

/// Progress of a [`ReadTransfer`] / [`WriteTransfer`] after a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransferStep {
    /// The reply does not answer the outstanding chunk (other memory/address, or a late
    /// duplicate): ignore it and keep waiting.
    NotMine,
    /// Chunk accepted; send [`ReadTransfer::request`] / [`WriteTransfer::request`] next.
    Continue {
        /// Bytes transferred so far.
        done: u32,
        /// Total bytes.
        total: u32,
    },
    /// All chunks accepted.
    Done,
}

/// A chunked read as a sans-IO state machine: send [`ReadTransfer::request`], feed every
/// memory reply to [`ReadTransfer::on_reply`], resend the same request on timeout
/// (reads are idempotent). Chunks go in increasing address order, one at a time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadTransfer {
    chunks: Vec<MemRequest>,
    next: usize,
    data: Vec<u8>,
    total: u32,
}

impl ReadTransfer {
    /// A read of `len` bytes at `addr` of memory `id`.
    pub fn new(id: MemId, addr: u32, len: u32) -> Result<ReadTransfer> {
        Ok(ReadTransfer { chunks: read_chunks(id, addr, len)?, next: 0, data: Vec::new(), total: len })
    }

    /// The chunk to send now (or resend after a timeout); `None` when done.
    pub fn request(&self) -> Option<&MemRequest> {
        self.chunks.get(self.next)
    }

    /// `(done, total)` bytes.
    pub fn progress(&self) -> (u32, u32) {
        (self.data.len() as u32, self.total)
    }

    /// `true` when all chunks were read.
    pub fn is_done(&self) -> bool {
        self.next >= self.chunks.len()
    }

    /// The bytes read so far (all of them once done).
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// Consumes the transfer, returning the data.
    pub fn into_data(self) -> Vec<u8> {
        self.data
    }

    /// Feeds a memory reply. `Err(DeviceStatus)` if the Crazyflie refused the chunk
    /// (EIO: out of range / unsupported), `Err` if it returned the wrong number of bytes.
    pub fn on_reply(&mut self, reply: &MemReply) -> Result<TransferStep> {
        let Some(req) = self.chunks.get(self.next) else {
            return Ok(TransferStep::NotMine);
        };
        if !req.is_answered_by(reply) {
            return Ok(TransferStep::NotMine);
        }
        let (MemRequest::Read { len, .. }, MemReply::Read(r)) = (req, reply) else {
            return Ok(TransferStep::NotMine);
        };
        if r.status != STATUS_OK {
            return Err(ProtocolError::DeviceStatus { what: "memory read", status: r.status });
        }
        let want = usize::from(len.get());
        if r.data.len() < want {
            return Err(ProtocolError::Truncated { what: "memory read reply data", expected: want, got: r.data.len() });
        }
        check_max("memory read reply data", want, r.data.len())?;
        self.data.extend_from_slice(&r.data);
        self.next += 1;
        Ok(if self.is_done() {
            TransferStep::Done
        } else {
            TransferStep::Continue { done: self.data.len() as u32, total: self.total }
        })
    }
}

/// A chunked write as a sans-IO state machine (same protocol as [`ReadTransfer`]; LH
/// record writes are idempotent, so resending the outstanding chunk on timeout is safe).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteTransfer {
    chunks: Vec<MemRequest>,
    next: usize,
    done: u32,
    total: u32,
}

impl WriteTransfer {
    /// A write of `data` at `addr` of memory `id`, in 24-byte chunks.
    pub fn new(id: MemId, addr: u32, data: &[u8]) -> Result<WriteTransfer> {
        Ok(WriteTransfer { chunks: write_chunks(id, addr, data)?, next: 0, done: 0, total: data.len() as u32 })
    }

    /// From an explicit chunk list (e.g. [`crate::lighthouse::BsGeometry::write_requests`]);
    /// `Err` if any entry is not a write.
    pub fn from_requests(chunks: Vec<MemRequest>) -> Result<WriteTransfer> {
        let mut total = 0u32;
        for c in &chunks {
            match c {
                MemRequest::Write { data, .. } => total += data.0.len() as u32,
                _ => {
                    return Err(ProtocolError::UnexpectedByte {
                        what: "write transfer chunk kind",
                        offset: 0,
                        found: 0,
                    })
                }
            }
        }
        Ok(WriteTransfer { chunks, next: 0, done: 0, total })
    }

    /// The chunk to send now (or resend after a timeout); `None` when done.
    pub fn request(&self) -> Option<&MemRequest> {
        self.chunks.get(self.next)
    }

    /// `(done, total)` bytes.
    pub fn progress(&self) -> (u32, u32) {
        (self.done, self.total)
    }

    /// `true` when all chunks were acknowledged.
    pub fn is_done(&self) -> bool {
        self.next >= self.chunks.len()
    }

    /// Feeds a memory reply. `Err(DeviceStatus)` if the Crazyflie refused the chunk.
    pub fn on_reply(&mut self, reply: &MemReply) -> Result<TransferStep> {
        let Some(req) = self.chunks.get(self.next) else {
            return Ok(TransferStep::NotMine);
        };
        if !req.is_answered_by(reply) {
            return Ok(TransferStep::NotMine);
        }
        let (MemRequest::Write { data, .. }, MemReply::Write(w)) = (req, reply) else {
            return Ok(TransferStep::NotMine);
        };
        if w.status != STATUS_OK {
            return Err(ProtocolError::DeviceStatus { what: "memory write", status: w.status });
        }
        self.done += data.0.len() as u32;
        self.next += 1;
        Ok(if self.is_done() {
            TransferStep::Done
        } else {
            TransferStep::Continue { done: self.done, total: self.total }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(r: &MemRequest) -> Vec<u8> {
        r.to_packet().to_bytes()
    }

    #[test]
    fn ids_only_below_count() {
        let count = MemCount::new(3);
        assert!(count.id(2).is_ok());
        assert_eq!(count.id(3), Err(ProtocolError::MemIdOutOfRange { id: 3, count: 3 }));
        assert!(MemCount::new(0).id(0).is_err());
        assert_eq!(count.ids().map(MemId::get).collect::<Vec<_>>(), vec![0, 1, 2]);
    }

    #[test]
    fn lengths_validated() {
        assert!(ReadLen::new(0).is_err());
        assert!(ReadLen::new(24).is_ok());
        assert!(matches!(ReadLen::new(25), Err(ProtocolError::OutOfRange { value: 25, max: 24, .. })));
        assert!(WriteData::new(vec![]).is_err());
        assert!(WriteData::new(vec![0; 25]).is_ok());
        assert!(WriteData::new(vec![0; 26]).is_err());
    }

    #[test]
    fn request_vectors() {
        let id = MemCount::new(4).id(2).unwrap();
        assert_eq!(bytes(&MemRequest::GetCount), vec![0x40, 0x01]);
        assert_eq!(bytes(&MemRequest::GetInfo(id)), vec![0x40, 0x02, 0x02]);
        let read = MemRequest::Read { id, addr: 0x1000_0100, len: ReadLen::new(24).unwrap() };
        assert_eq!(bytes(&read), vec![0x41, 0x02, 0x00, 0x01, 0x00, 0x10, 24]);
        let write = MemRequest::Write { id, addr: 0x30, data: WriteData::new(vec![1]).unwrap() };
        assert_eq!(bytes(&write), vec![0x42, 0x02, 0x30, 0x00, 0x00, 0x00, 0x01]);
        let count = MemCount::new(4);
        for r in [MemRequest::GetCount, MemRequest::GetInfo(id), read, write] {
            assert_eq!(MemRequest::decode(&r.to_packet(), count).unwrap(), r);
        }
    }

    #[test]
    fn device_decoder_rejects_halting_requests() {
        let count = MemCount::new(2);
        let p = |ch: u8, d: &[u8]| CrtpPacket::new(Port::MEM, Channel::new(ch).unwrap(), d.to_vec()).unwrap();
        assert!(matches!(MemRequest::decode(&p(0, &[0x02, 2]), count), Err(ProtocolError::MemIdOutOfRange { .. })));
        assert!(matches!(
            MemRequest::decode(&p(1, &[2, 0, 0, 0, 0, 1]), count),
            Err(ProtocolError::MemIdOutOfRange { .. })
        ));
        assert!(MemRequest::decode(&p(1, &[1, 0, 0, 0, 0, 25]), count).is_err());
        assert!(MemRequest::decode(&p(1, &[1, 0, 0, 0, 0, 24]), count).is_ok());
        assert!(MemRequest::decode(&p(2, &[1, 0, 0, 0, 0]), count).is_err());
        let mut w = vec![1, 0, 0, 0, 0];
        w.extend([0u8; 25]);
        assert!(MemRequest::decode(&p(2, &w), count).is_ok());
        assert!(MemRequest::decode(&p(0, &[0x03]), count).is_err());
        assert!(MemRequest::decode(&p(3, &[0]), count).is_err());
    }

    #[test]
    fn reply_vectors() {
        let p = |ch: u8, d: &[u8]| CrtpPacket::new(Port::MEM, Channel::new(ch).unwrap(), d.to_vec()).unwrap();
        assert_eq!(MemReply::decode(&p(0, &[0x01, 5])).unwrap(), MemReply::Count(MemCount::new(5)));
        // Lighthouse memory with the default 4 slots: size 0x10F4 = 4340
        let info = p(0, &[0x02, 1, 0x14, 0xF4, 0x10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        let MemReply::Info(i) = MemReply::decode(&info).unwrap() else { panic!() };
        assert_eq!((i.id, i.mem_type(), i.size, i.serial.len()), (1, Some(MemType::Lighthouse), 4340, 8));
        assert_eq!(MemReply::Info(i).to_packet().unwrap(), info);
        let read = p(1, &[1, 0x00, 0x10, 0, 0, 0, 0xAA, 0xBB]);
        assert_eq!(
            MemReply::decode(&read).unwrap(),
            MemReply::Read(ReadReply { id: 1, addr: 0x1000, status: 0, data: vec![0xAA, 0xBB] })
        );
        let eio = p(1, &[1, 0x00, 0x04, 0, 0, 5]);
        let MemReply::Read(r) = MemReply::decode(&eio).unwrap() else { panic!() };
        assert_eq!((r.status, r.data.len()), (STATUS_EIO, 0));
        let write = p(2, &[1, 0x30, 0, 0, 0, 0]);
        assert_eq!(MemReply::decode(&write).unwrap(), MemReply::Write(WriteReply { id: 1, addr: 0x30, status: 0 }));
        for pkt in [read, eio, write, p(0, &[0x01, 5])] {
            assert_eq!(MemReply::decode(&pkt).unwrap().to_packet().unwrap(), pkt);
        }
        assert!(MemReply::decode(&p(2, &[1, 0x30, 0, 0, 0])).is_err());
        assert!(MemReply::decode(&p(0, &[0x02, 1, 0x14, 0xF4])).is_err());
    }

    #[test]
    fn matching() {
        let id = MemCount::new(2).id(1).unwrap();
        let req = MemRequest::Read { id, addr: 24, len: ReadLen::new(24).unwrap() };
        let ok = MemReply::Read(ReadReply { id: 1, addr: 24, status: 0, data: vec![0; 24] });
        let other = MemReply::Read(ReadReply { id: 1, addr: 0, status: 0, data: vec![0; 24] });
        assert!(req.is_answered_by(&ok));
        assert!(!req.is_answered_by(&other));
        assert!(!MemRequest::GetCount.is_answered_by(&ok));
    }

    /// The memory tester: every byte reads as `addr & 0xFF`.
    fn tester_reply(req: &MemRequest) -> MemReply {
        match req {
            MemRequest::Read { id, addr, len } => MemReply::Read(ReadReply {
                id: id.get(),
                addr: *addr,
                status: 0,
                data: (0..u32::from(len.get())).map(|i| ((addr + i) & 0xFF) as u8).collect(),
            }),
            MemRequest::Write { id, addr, .. } => MemReply::Write(WriteReply { id: id.get(), addr: *addr, status: 0 }),
            _ => unreachable!(),
        }
    }

    #[test]
    fn read_transfer_against_memory_tester() {
        let id = MemCount::new(2).id(1).unwrap();
        let mut t = ReadTransfer::new(id, 0xF0, 61).unwrap();
        let mut steps = Vec::new();
        while let Some(req) = t.request().cloned() {
            // a stale reply for another address is ignored
            let stale = MemReply::Read(ReadReply { id: 1, addr: 0x10, status: 0, data: vec![0; 24] });
            assert_eq!(t.on_reply(&stale).unwrap(), TransferStep::NotMine);
            steps.push(t.on_reply(&tester_reply(&req)).unwrap());
        }
        assert_eq!(
            steps,
            vec![
                TransferStep::Continue { done: 24, total: 61 },
                TransferStep::Continue { done: 48, total: 61 },
                TransferStep::Done
            ]
        );
        let expected: Vec<u8> = (0xF0u32..0xF0 + 61).map(|a| (a & 0xFF) as u8).collect();
        assert_eq!(t.data(), &expected[..]);
        // once done, every reply is NotMine
        let late = MemReply::Read(ReadReply { id: 1, addr: 0xF0, status: 0, data: vec![0; 24] });
        assert_eq!(t.on_reply(&late).unwrap(), TransferStep::NotMine);
    }

    #[test]
    fn transfer_errors() {
        let id = MemCount::new(1).id(0).unwrap();
        let mut t = ReadTransfer::new(id, 0, 10).unwrap();
        let eio = MemReply::Read(ReadReply { id: 0, addr: 0, status: STATUS_EIO, data: vec![] });
        assert_eq!(t.on_reply(&eio), Err(ProtocolError::DeviceStatus { what: "memory read", status: 5 }));
        let short = MemReply::Read(ReadReply { id: 0, addr: 0, status: 0, data: vec![0; 9] });
        assert!(t.on_reply(&short).is_err());
        let long = MemReply::Read(ReadReply { id: 0, addr: 0, status: 0, data: vec![0; 11] });
        assert!(t.on_reply(&long).is_err());
        assert!(!t.is_done());

        let mut w = WriteTransfer::new(id, 0x30, &[1; 30]).unwrap();
        assert_eq!(w.progress(), (0, 30));
        let first = w.request().cloned().unwrap();
        assert_eq!(w.on_reply(&tester_reply(&first)).unwrap(), TransferStep::Continue { done: 24, total: 30 });
        // a duplicate reply for the first chunk (after a resend) no longer matches
        assert_eq!(w.on_reply(&tester_reply(&first)).unwrap(), TransferStep::NotMine);
        let bad = MemReply::Write(WriteReply { id: 0, addr: 0x48, status: 5 });
        assert!(matches!(w.on_reply(&bad), Err(ProtocolError::DeviceStatus { status: 5, .. })));
        let second = w.request().cloned().unwrap();
        assert_eq!(w.on_reply(&tester_reply(&second)).unwrap(), TransferStep::Done);
        assert!(w.is_done() && w.request().is_none());
        assert!(WriteTransfer::from_requests(vec![MemRequest::GetCount]).is_err());
        let w = WriteTransfer::from_requests(write_chunks(id, 0, &[0; 49]).unwrap()).unwrap();
        assert_eq!(w.progress(), (0, 49));
    }

    #[test]
    fn chunk_planner() {
        let id = MemCount::new(1).id(0).unwrap();
        let lens = |v: &[MemRequest]| -> Vec<(u32, usize)> {
            v.iter()
                .map(|r| match r {
                    MemRequest::Read { addr, len, .. } => (*addr, len.get() as usize),
                    MemRequest::Write { addr, data, .. } => (*addr, data.as_bytes().len()),
                    _ => unreachable!(),
                })
                .collect()
        };
        assert_eq!(lens(&read_chunks(id, 0x100, 49).unwrap()), vec![(0x100, 24), (0x118, 24), (0x130, 1)]);
        assert_eq!(lens(&read_chunks(id, 0x1000, 61).unwrap()), vec![(0x1000, 24), (0x1018, 24), (0x1030, 13)]);
        assert!(read_chunks(id, 0, 0).unwrap().is_empty());
        assert!(read_chunks(id, u32::MAX, 2).is_err());
        let data: Vec<u8> = (0..49).collect();
        let w = write_chunks(id, 0x200, &data).unwrap();
        assert_eq!(lens(&w), vec![(0x200, 24), (0x218, 24), (0x230, 1)]);
        let MemRequest::Write { data: last, .. } = &w[2] else { panic!() };
        assert_eq!(last.as_bytes(), &[48]);
        assert!(write_chunks(id, u32::MAX, &[1, 2]).is_err());
        assert!(write_chunks(id, u32::MAX, &[1]).is_ok());
    }
}
