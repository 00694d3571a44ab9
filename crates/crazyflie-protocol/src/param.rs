//! Parameter subsystem (CRTP port 2), TOC v2 (16-bit ids) only.
//!
//! | Ch | Request | Reply |
//! |---|---|---|
//! | 0 | `[0x03]` GET_INFO_V2 | `[0x03, count:u16, crc:u32]` |
//! | 0 | `[0x02, id:u16]` GET_ITEM_V2 | `[0x02, id:u16, type:u8, group, 0, name, 0]`; id ≥ count → `[0x02]` |
//! | 1 | `[id:u16]` read | `[id:u16, status:u8, value…]` (status 2 ENOENT: no value) |
//! | 2 | `[id:u16, value…]` write | echo of the request; unknown id → `[id:u16, 2]`; **read-only: no reply** |
//! | 3 | `[0x00, group, 0, name, 0, type:u8, value…]` SET_BY_NAME | `[0x00, group, 0, name, 0, result:u8]` |
//! | 3 | — | `[0x01, id:u16, value…]` VALUE_UPDATED (unsolicited) |
//!
//! Type byte: bits 0–1 size (1/2/4/8), bit 2 float, bit 3 unsigned, `0x10` extended,
//! `0x20` core, `0x40` read-only; `type & 0x0F` is the [`ParamType`] code.
//!
//! Writes are built from a TOC item ([`ParamWrite::new`]): a value of the wrong type is
//! refused and a write to a read-only parameter (which the firmware never answers) too.

use crate::crtp::{Channel, CrtpPacket, Header, Port};
use crate::error::{ProtocolError, Result};
use crate::localization::{f16_to_f32, f32_to_f16_firmware};
use crate::toc::{check_names, put_names, read_names, TocCacheKey};
use crate::wire::Reader;

/// TOC channel.
pub const TOC_CHANNEL: Channel = Channel::C0;
/// Read channel.
pub const READ_CHANNEL: Channel = Channel::C1;
/// Write channel.
pub const WRITE_CHANNEL: Channel = Channel::C2;
/// Misc channel (set by name, value updated).
pub const MISC_CHANNEL: Channel = Channel::C3;

const CMD_GET_ITEM_V2: u8 = 0x02;
const CMD_GET_INFO_V2: u8 = 0x03;
const MISC_SET_BY_NAME: u8 = 0x00;
/// First byte of a VALUE_UPDATED packet on the misc channel (firmware → host).
pub const MISC_VALUE_UPDATED: u8 = 0x01;

fn packet(channel: Channel, data: Vec<u8>) -> Result<CrtpPacket> {
    CrtpPacket::with_header(Header::new(Port::PARAM, channel), data)
}

/// Value types (`type & 0x0F`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ParamType {
    /// `0x00` int8.
    I8 = 0x00,
    /// `0x01` int16.
    I16 = 0x01,
    /// `0x02` int32.
    I32 = 0x02,
    /// `0x03` int64.
    I64 = 0x03,
    /// `0x05` IEEE binary16.
    F16 = 0x05,
    /// `0x06` float.
    F32 = 0x06,
    /// `0x07` double.
    F64 = 0x07,
    /// `0x08` uint8.
    U8 = 0x08,
    /// `0x09` uint16.
    U16 = 0x09,
    /// `0x0A` uint32.
    U32 = 0x0A,
    /// `0x0B` uint64.
    U64 = 0x0B,
}

impl ParamType {
    /// The type for `code & 0x0F`-style codes; `Err` for unknown codes.
    pub fn from_code(code: u8) -> Result<ParamType> {
        use ParamType::*;
        Ok(match code {
            0x00 => I8,
            0x01 => I16,
            0x02 => I32,
            0x03 => I64,
            0x05 => F16,
            0x06 => F32,
            0x07 => F64,
            0x08 => U8,
            0x09 => U16,
            0x0A => U32,
            0x0B => U64,
            _ => return Err(ProtocolError::UnknownType { what: "param type", code }),
        })
    }

    /// The code.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Size of a value in bytes.
    pub fn size(self) -> usize {
        1 << (self as u8 & 0x03)
    }

    /// Rust-style name (`"u8"`, `"f32"`, …).
    pub fn name(self) -> &'static str {
        use ParamType::*;
        match self {
            I8 => "i8",
            I16 => "i16",
            I32 => "i32",
            I64 => "i64",
            F16 => "f16",
            F32 => "f32",
            F64 => "f64",
            U8 => "u8",
            U16 => "u16",
            U32 => "u32",
            U64 => "u64",
        }
    }
}

/// The full TOC type byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ParamItemType {
    /// Value type.
    pub value_type: ParamType,
    /// `0x10`: has an extended type (misc 0x07).
    pub extended: bool,
    /// `0x20`: part of the stable API.
    pub core: bool,
    /// `0x40`: read-only.
    pub read_only: bool,
}

impl ParamItemType {
    /// A plain read-write, non-core item of `value_type`.
    pub fn new(value_type: ParamType) -> ParamItemType {
        ParamItemType { value_type, extended: false, core: false, read_only: false }
    }

    /// Decodes a type byte; `Err` for an unknown value type or bit 7 set.
    pub fn from_byte(b: u8) -> Result<ParamItemType> {
        if b & 0x80 != 0 {
            return Err(ProtocolError::UnknownType { what: "param type byte", code: b });
        }
        Ok(ParamItemType {
            value_type: ParamType::from_code(b & 0x0F)?,
            extended: b & 0x10 != 0,
            core: b & 0x20 != 0,
            read_only: b & 0x40 != 0,
        })
    }

    /// The type byte.
    pub fn to_byte(self) -> u8 {
        self.value_type.code() | u8::from(self.extended) << 4 | u8::from(self.core) << 5 | u8::from(self.read_only) << 6
    }
}

/// A typed parameter value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// int8.
    I8(i8),
    /// int16.
    I16(i16),
    /// int32.
    I32(i32),
    /// int64.
    I64(i64),
    /// binary16, held as `f32` (encoded with the firmware-style converter).
    F16(f32),
    /// float.
    F32(f32),
    /// double.
    F64(f64),
    /// uint8.
    U8(u8),
    /// uint16.
    U16(u16),
    /// uint32.
    U32(u32),
    /// uint64.
    U64(u64),
}

impl ParamValue {
    /// The value's type.
    pub fn param_type(&self) -> ParamType {
        match self {
            ParamValue::I8(_) => ParamType::I8,
            ParamValue::I16(_) => ParamType::I16,
            ParamValue::I32(_) => ParamType::I32,
            ParamValue::I64(_) => ParamType::I64,
            ParamValue::F16(_) => ParamType::F16,
            ParamValue::F32(_) => ParamType::F32,
            ParamValue::F64(_) => ParamType::F64,
            ParamValue::U8(_) => ParamType::U8,
            ParamValue::U16(_) => ParamType::U16,
            ParamValue::U32(_) => ParamType::U32,
            ParamValue::U64(_) => ParamType::U64,
        }
    }

    /// Little-endian bytes in the type's native size.
    pub fn to_le_bytes(&self) -> Vec<u8> {
        match *self {
            ParamValue::I8(v) => v.to_le_bytes().to_vec(),
            ParamValue::I16(v) => v.to_le_bytes().to_vec(),
            ParamValue::I32(v) => v.to_le_bytes().to_vec(),
            ParamValue::I64(v) => v.to_le_bytes().to_vec(),
            ParamValue::F16(v) => f32_to_f16_firmware(v).to_le_bytes().to_vec(),
            ParamValue::F32(v) => v.to_le_bytes().to_vec(),
            ParamValue::F64(v) => v.to_le_bytes().to_vec(),
            ParamValue::U8(v) => v.to_le_bytes().to_vec(),
            ParamValue::U16(v) => v.to_le_bytes().to_vec(),
            ParamValue::U32(v) => v.to_le_bytes().to_vec(),
            ParamValue::U64(v) => v.to_le_bytes().to_vec(),
        }
    }

    /// Decodes exactly `ty.size()` bytes.
    pub fn from_le_bytes(ty: ParamType, b: &[u8]) -> Result<ParamValue> {
        let mut r = Reader::new("param value", b);
        let v = match ty {
            ParamType::I8 => ParamValue::I8(i8::from_le_bytes(r.array()?)),
            ParamType::I16 => ParamValue::I16(i16::from_le_bytes(r.array()?)),
            ParamType::I32 => ParamValue::I32(i32::from_le_bytes(r.array()?)),
            ParamType::I64 => ParamValue::I64(i64::from_le_bytes(r.array()?)),
            ParamType::F16 => ParamValue::F16(f16_to_f32(r.u16()?)),
            ParamType::F32 => ParamValue::F32(r.f32()?),
            ParamType::F64 => ParamValue::F64(f64::from_le_bytes(r.array()?)),
            ParamType::U8 => ParamValue::U8(r.u8()?),
            ParamType::U16 => ParamValue::U16(r.u16()?),
            ParamType::U32 => ParamValue::U32(r.u32()?),
            ParamType::U64 => ParamValue::U64(u64::from_le_bytes(r.array()?)),
        };
        r.finish()?;
        Ok(v)
    }

    /// The value as `f64` (lossy for 64-bit integers beyond 2^53).
    pub fn as_f64(&self) -> f64 {
        match *self {
            ParamValue::I8(v) => v.into(),
            ParamValue::I16(v) => v.into(),
            ParamValue::I32(v) => v.into(),
            ParamValue::I64(v) => v as f64,
            ParamValue::F16(v) | ParamValue::F32(v) => v.into(),
            ParamValue::F64(v) => v,
            ParamValue::U8(v) => v.into(),
            ParamValue::U16(v) => v.into(),
            ParamValue::U32(v) => v.into(),
            ParamValue::U64(v) => v as f64,
        }
    }

    /// The value converted to `ty` numerically (Rust `as` rules: saturating, fractions
    /// truncated), to write a user's value in the param's own type.
    pub fn cast(&self, ty: ParamType) -> ParamValue {
        let f = self.as_f64();
        match ty {
            ParamType::U8 => ParamValue::U8(f as u8),
            ParamType::U16 => ParamValue::U16(f as u16),
            ParamType::U32 => ParamValue::U32(f as u32),
            ParamType::U64 => ParamValue::U64(f as u64),
            ParamType::I8 => ParamValue::I8(f as i8),
            ParamType::I16 => ParamValue::I16(f as i16),
            ParamType::I32 => ParamValue::I32(f as i32),
            ParamType::I64 => ParamValue::I64(f as i64),
            ParamType::F16 => ParamValue::F16(f as f32),
            ParamType::F32 => ParamValue::F32(f as f32),
            ParamType::F64 => ParamValue::F64(f),
        }
    }

    /// Parses a decimal (or float) string as a value of `ty` (e.g. from a CLI/UI field).
    pub fn parse(ty: ParamType, s: &str) -> Result<ParamValue> {
        let s = s.trim();
        let bad = || ProtocolError::InvalidString { what: "param value" };
        Ok(match ty {
            ParamType::I8 => ParamValue::I8(s.parse().map_err(|_| bad())?),
            ParamType::I16 => ParamValue::I16(s.parse().map_err(|_| bad())?),
            ParamType::I32 => ParamValue::I32(s.parse().map_err(|_| bad())?),
            ParamType::I64 => ParamValue::I64(s.parse().map_err(|_| bad())?),
            ParamType::F16 => ParamValue::F16(s.parse().map_err(|_| bad())?),
            ParamType::F32 => ParamValue::F32(s.parse().map_err(|_| bad())?),
            ParamType::F64 => ParamValue::F64(s.parse().map_err(|_| bad())?),
            ParamType::U8 => ParamValue::U8(s.parse().map_err(|_| bad())?),
            ParamType::U16 => ParamValue::U16(s.parse().map_err(|_| bad())?),
            ParamType::U32 => ParamValue::U32(s.parse().map_err(|_| bad())?),
            ParamType::U64 => ParamValue::U64(s.parse().map_err(|_| bad())?),
        })
    }
}

/// TOC info (GET_INFO_V2 reply).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TocInfo {
    /// Number of items; ids are `0..count`.
    pub count: u16,
    /// TOC CRC (cache key).
    pub crc: u32,
}

impl TocInfo {
    /// The cache key for this TOC.
    pub fn cache_key(&self) -> TocCacheKey {
        TocCacheKey { crc: self.crc }
    }
}

/// One parameter TOC entry.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ParamTocItem {
    /// Id (valid for this firmware build only).
    pub id: u16,
    /// Type byte.
    pub item_type: ParamItemType,
    /// Group, e.g. `"locSrv"`.
    pub group: String,
    /// Name, e.g. `"enLhAngleStream"`.
    pub name: String,
}

/// TOC request (channel 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TocRequest {
    /// `[0x03]`.
    GetInfo,
    /// `[0x02, id:u16]`.
    GetItem(u16),
}

impl TocRequest {
    /// Payload bytes.
    pub fn encode(&self) -> Vec<u8> {
        match *self {
            TocRequest::GetInfo => vec![CMD_GET_INFO_V2],
            TocRequest::GetItem(id) => {
                let [a, b] = id.to_le_bytes();
                vec![CMD_GET_ITEM_V2, a, b]
            }
        }
    }

    /// The request on `port` channel 0 (param port 2 or log port 5 share the format).
    pub fn to_packet_on(&self, port: Port) -> CrtpPacket {
        CrtpPacket::with_header(Header::new(port, TOC_CHANNEL), self.encode()).unwrap_or_else(|_| CrtpPacket::null())
    }

    /// The request on 2:0.
    pub fn to_packet(&self) -> CrtpPacket {
        self.to_packet_on(Port::PARAM)
    }

    /// Device side: decodes a TOC request payload (v1 commands are `Err`).
    pub fn decode(data: &[u8]) -> Result<TocRequest> {
        let mut r = Reader::new("TOC request", data);
        let req = match r.u8()? {
            CMD_GET_INFO_V2 => TocRequest::GetInfo,
            CMD_GET_ITEM_V2 => TocRequest::GetItem(r.u16()?),
            found => return Err(ProtocolError::UnexpectedByte { what: "TOC command", offset: 0, found }),
        };
        r.finish()?;
        Ok(req)
    }
}

/// TOC reply (channel 0).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum TocReply {
    /// `[0x03, count, crc]`.
    Info(TocInfo),
    /// `[0x02, id, type, group, 0, name, 0]`.
    Item(ParamTocItem),
    /// `[0x02]`: requested id ≥ count.
    ItemOutOfRange,
}

impl TocReply {
    /// Decodes a reply payload.
    pub fn decode(data: &[u8]) -> Result<TocReply> {
        let mut r = Reader::new("param TOC reply", data);
        match r.u8()? {
            CMD_GET_INFO_V2 => {
                let count = r.u16()?;
                let crc = r.u32()?;
                Ok(TocReply::Info(TocInfo { count, crc }))
            }
            CMD_GET_ITEM_V2 if r.remaining() == 0 => Ok(TocReply::ItemOutOfRange),
            CMD_GET_ITEM_V2 => {
                let id = r.u16()?;
                let item_type = ParamItemType::from_byte(r.u8()?)?;
                let (group, name) = read_names(&mut r)?;
                Ok(TocReply::Item(ParamTocItem { id, item_type, group, name }))
            }
            found => Err(ProtocolError::UnexpectedByte { what: "param TOC reply", offset: 0, found }),
        }
    }

    /// Encodes a reply payload (device side). `Err` for names that do not fit.
    pub fn encode(&self) -> Result<Vec<u8>> {
        Ok(match self {
            TocReply::Info(i) => {
                let mut v = vec![CMD_GET_INFO_V2];
                v.extend_from_slice(&i.count.to_le_bytes());
                v.extend_from_slice(&i.crc.to_le_bytes());
                v
            }
            TocReply::Item(it) => {
                check_names(&it.group, &it.name)?;
                let mut v = vec![CMD_GET_ITEM_V2];
                v.extend_from_slice(&it.id.to_le_bytes());
                v.push(it.item_type.to_byte());
                put_names(&mut v, &it.group, &it.name);
                v
            }
            TocReply::ItemOutOfRange => vec![CMD_GET_ITEM_V2],
        })
    }

    /// The reply on 2:0 (device side).
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        packet(TOC_CHANNEL, self.encode()?)
    }
}

/// A complete parameter TOC (ids `0..count`), with a pinned binary cache format.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ParamToc {
    crc: u32,
    items: Vec<ParamTocItem>,
}

impl ParamToc {
    /// Assembles a TOC from its info and every item; `Err` unless the items are exactly
    /// ids `0..info.count` (in any order).
    pub fn new(info: TocInfo, mut items: Vec<ParamTocItem>) -> Result<ParamToc> {
        items.sort_by_key(|i| i.id);
        if items.len() != usize::from(info.count) {
            return Err(ProtocolError::OutOfRange {
                what: "param TOC item count",
                value: items.len() as u64,
                min: info.count.into(),
                max: info.count.into(),
            });
        }
        for (i, it) in items.iter().enumerate() {
            if usize::from(it.id) != i {
                return Err(ProtocolError::OutOfRange {
                    what: "param TOC id",
                    value: it.id.into(),
                    min: i as u64,
                    max: i as u64,
                });
            }
        }
        Ok(ParamToc { crc: info.crc, items })
    }

    /// The TOC info this was built from.
    pub fn info(&self) -> TocInfo {
        TocInfo { count: self.items.len() as u16, crc: self.crc }
    }

    /// Items in id order.
    pub fn items(&self) -> &[ParamTocItem] {
        &self.items
    }

    /// Item by id.
    pub fn get(&self, id: u16) -> Option<&ParamTocItem> {
        self.items.get(usize::from(id))
    }

    /// Item by `group.name`.
    pub fn find(&self, group: &str, name: &str) -> Option<&ParamTocItem> {
        self.items.iter().find(|i| i.group == group && i.name == name)
    }

    /// Cache bytes: `[version, crc:u32, count:u16, (type, group, 0, name, 0)…]`.
    pub fn to_cache_bytes(&self) -> Vec<u8> {
        let mut v = self.info().cache_key().to_bytes().to_vec();
        v.extend_from_slice(&(self.items.len() as u16).to_le_bytes());
        for it in &self.items {
            v.push(it.item_type.to_byte());
            put_names(&mut v, &it.group, &it.name);
        }
        v
    }

    /// Decodes [`ParamToc::to_cache_bytes`]; `Err` on another cache version or bad data.
    pub fn from_cache_bytes(b: &[u8]) -> Result<ParamToc> {
        let mut r = Reader::new("param TOC cache", b);
        r.expect(crate::toc::TOC_CACHE_VERSION)?;
        let crc = r.u32()?;
        let count = r.u16()?;
        let mut items = Vec::new();
        for id in 0..count {
            let item_type = ParamItemType::from_byte(r.u8()?)?;
            let (group, name) = read_names(&mut r)?;
            items.push(ParamTocItem { id, item_type, group, name });
        }
        r.finish()?;
        ParamToc::new(TocInfo { count, crc }, items)
    }
}

/// Progress of a TOC download after a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TocStep {
    /// The reply does not answer the outstanding request: ignore it.
    NotMine,
    /// The info arrived: check the cache for [`TocInfo::cache_key`] (and stop downloading
    /// on a hit), otherwise keep sending requests.
    Info(TocInfo),
    /// An item arrived.
    Continue {
        /// Items received.
        done: u16,
        /// Items in the TOC.
        total: u16,
    },
    /// All items received.
    Done,
}

/// Parameter TOC download as a sans-IO state machine: send [`ParamTocDownload::request`]
/// (again on timeout), feed channel-0 replies to [`ParamTocDownload::on_reply`].
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ParamTocDownload {
    info: Option<TocInfo>,
    items: Vec<ParamTocItem>,
}

impl ParamTocDownload {
    /// Starts with GET_INFO.
    pub fn new() -> ParamTocDownload {
        ParamTocDownload::default()
    }

    /// The request to send now; `None` when complete.
    pub fn request(&self) -> Option<TocRequest> {
        match self.info {
            None => Some(TocRequest::GetInfo),
            Some(i) if self.items.len() < usize::from(i.count) => Some(TocRequest::GetItem(self.items.len() as u16)),
            Some(_) => None,
        }
    }

    /// The info, once received.
    pub fn info(&self) -> Option<TocInfo> {
        self.info
    }

    /// Feeds a reply. `Err` if the Crazyflie says an id below its own count is out of range.
    pub fn on_reply(&mut self, reply: &TocReply) -> Result<TocStep> {
        match (self.request(), reply) {
            (Some(TocRequest::GetInfo), TocReply::Info(i)) => {
                self.info = Some(*i);
                Ok(if i.count == 0 { TocStep::Done } else { TocStep::Info(*i) })
            }
            (Some(TocRequest::GetItem(id)), TocReply::Item(it)) if it.id == id => {
                self.items.push(it.clone());
                let total = self.info.map_or(0, |i| i.count);
                Ok(if self.items.len() == usize::from(total) {
                    TocStep::Done
                } else {
                    TocStep::Continue { done: self.items.len() as u16, total }
                })
            }
            (Some(TocRequest::GetItem(id)), TocReply::ItemOutOfRange) => Err(ProtocolError::OutOfRange {
                what: "param TOC item reported out of range",
                value: id.into(),
                min: 0,
                max: self.info.map_or(0, |i| i.count).into(),
            }),
            _ => Ok(TocStep::NotMine),
        }
    }

    /// The complete TOC; `Err` if not done yet.
    pub fn into_toc(self) -> Result<ParamToc> {
        let info = self.info.ok_or(ProtocolError::Truncated { what: "param TOC download", expected: 1, got: 0 })?;
        ParamToc::new(info, self.items)
    }
}

/// Read request `[id:u16]` on channel 1.
pub fn read_request(id: u16) -> CrtpPacket {
    CrtpPacket::with_header(Header::new(Port::PARAM, READ_CHANNEL), id.to_le_bytes().to_vec())
        .unwrap_or_else(|_| CrtpPacket::null())
}

/// Device side: decodes a read request payload.
pub fn decode_read_request(data: &[u8]) -> Result<u16> {
    let mut r = Reader::new("param read request", data);
    let id = r.u16()?;
    r.finish()?;
    Ok(id)
}

/// Read reply `[id, status, value…]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ReadReply {
    /// Id.
    pub id: u16,
    /// 0 = ok, 2 = ENOENT.
    pub status: u8,
    /// Value bytes (decode with [`ReadReply::value`]).
    pub value: Vec<u8>,
}

impl ReadReply {
    /// Decodes a reply payload.
    pub fn decode(data: &[u8]) -> Result<ReadReply> {
        let mut r = Reader::new("param read reply", data);
        let id = r.u16()?;
        let status = r.u8()?;
        Ok(ReadReply { id, status, value: r.rest().to_vec() })
    }

    /// The value for an item of type `ty`; `Err` on error status or size mismatch.
    pub fn value(&self, ty: ParamType) -> Result<ParamValue> {
        if self.status != 0 {
            return Err(ProtocolError::UnexpectedByte { what: "param read status", offset: 2, found: self.status });
        }
        ParamValue::from_le_bytes(ty, &self.value)
    }

    /// Device side: a successful reply.
    pub fn ok(id: u16, value: &ParamValue) -> ReadReply {
        ReadReply { id, status: 0, value: value.to_le_bytes() }
    }

    /// Device side: the ENOENT reply for an unknown id.
    pub fn not_found(id: u16) -> ReadReply {
        ReadReply { id, status: crate::Errno::Enoent.code(), value: Vec::new() }
    }

    /// The reply on 2:1.
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        let mut v = self.id.to_le_bytes().to_vec();
        v.push(self.status);
        v.extend_from_slice(&self.value);
        packet(READ_CHANNEL, v)
    }
}

/// A write by id: `[id:u16, value…]` on channel 2.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ParamWrite {
    id: u16,
    value: Vec<u8>,
}

/// Outcome of a write, from its reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WriteOutcome {
    /// The request was echoed: written (and its callback ran).
    Written,
    /// `[id, 2]`: no such id.
    NotFound,
}

impl ParamWrite {
    /// A write of `value` to `item`. `Err(TypeMismatch)` if the value's type differs from
    /// the item's, `Err(Forbidden)` for a read-only item (the firmware would never reply).
    pub fn new(item: &ParamTocItem, value: ParamValue) -> Result<ParamWrite> {
        if item.item_type.read_only {
            return Err(ProtocolError::Forbidden { what: "write to a read-only parameter (never answered)" });
        }
        if value.param_type() != item.item_type.value_type {
            return Err(ProtocolError::TypeMismatch {
                what: "param write",
                expected: item.item_type.value_type.name(),
                got: value.param_type().name(),
            });
        }
        Ok(ParamWrite { id: item.id, value: value.to_le_bytes() })
    }

    /// The id.
    pub fn id(&self) -> u16 {
        self.id
    }

    /// The value bytes.
    pub fn value_bytes(&self) -> &[u8] {
        &self.value
    }

    /// Payload `[id, value]` (also the expected echo).
    pub fn encode(&self) -> Vec<u8> {
        let mut v = self.id.to_le_bytes().to_vec();
        v.extend_from_slice(&self.value);
        v
    }

    /// The request on 2:2.
    pub fn to_packet(&self) -> CrtpPacket {
        packet(WRITE_CHANNEL, self.encode()).unwrap_or_else(|_| CrtpPacket::null())
    }

    /// Interprets a reply on 2:2 carrying this write's id. The echo is checked first
    /// (a u8 write of 2 looks like an ENOENT reply and is reported as written).
    pub fn decode_reply(&self, data: &[u8]) -> Result<WriteOutcome> {
        if data == self.encode().as_slice() {
            return Ok(WriteOutcome::Written);
        }
        let mut r = Reader::new("param write reply", data);
        let id = r.u16()?;
        if id != self.id {
            return Err(ProtocolError::UnexpectedByte {
                what: "param write reply id",
                offset: 0,
                found: data.first().copied().unwrap_or(0),
            });
        }
        let status = r.u8()?;
        r.finish()?;
        if status == crate::Errno::Enoent.code() {
            Ok(WriteOutcome::NotFound)
        } else {
            Err(ProtocolError::UnexpectedByte { what: "param write reply", offset: 2, found: status })
        }
    }

    /// Device side: decodes a write request payload into id and raw value bytes
    /// (the device knows the size from its own table).
    pub fn decode(data: &[u8]) -> Result<ParamWrite> {
        let mut r = Reader::new("param write request", data);
        let id = r.u16()?;
        let value = r.rest().to_vec();
        if value.is_empty() {
            return Err(ProtocolError::Truncated { what: "param write request", expected: 3, got: data.len() });
        }
        Ok(ParamWrite { id, value })
    }

    /// Device side: the value decoded for an item of type `ty` (exact size).
    pub fn value(&self, ty: ParamType) -> Result<ParamValue> {
        ParamValue::from_le_bytes(ty, &self.value)
    }

    /// Device side: the ENOENT reply `[id, 2]` on 2:2.
    pub fn not_found_reply(id: u16) -> CrtpPacket {
        let mut v = id.to_le_bytes().to_vec();
        v.push(crate::Errno::Enoent.code());
        packet(WRITE_CHANNEL, v).unwrap_or_else(|_| CrtpPacket::null())
    }
}

/// SET_BY_NAME request: writes a param without knowing its id.
#[derive(Debug, Clone, PartialEq)]
pub struct SetByName {
    group: String,
    name: String,
    value: ParamValue,
}

impl SetByName {
    /// `Err` for names that are not NUL-free ASCII or a packet longer than 30 bytes.
    pub fn new(group: &str, name: &str, value: ParamValue) -> Result<SetByName> {
        check_names(group, name)?;
        let s = SetByName { group: group.to_owned(), name: name.to_owned(), value };
        crate::wire::check_max("SET_BY_NAME", crate::crtp::MAX_PAYLOAD, s.encode().len())?;
        Ok(s)
    }

    /// Group.
    pub fn group(&self) -> &str {
        &self.group
    }

    /// Name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Value.
    pub fn value(&self) -> ParamValue {
        self.value
    }

    /// `[0x00, group, 0, name, 0, type, value…]`.
    pub fn encode(&self) -> Vec<u8> {
        let mut v = vec![MISC_SET_BY_NAME];
        put_names(&mut v, &self.group, &self.name);
        v.push(self.value.param_type().code());
        v.extend_from_slice(&self.value.to_le_bytes());
        v
    }

    /// The request on 2:3.
    pub fn to_packet(&self) -> CrtpPacket {
        packet(MISC_CHANNEL, self.encode()).unwrap_or_else(|_| CrtpPacket::null())
    }

    /// Device side: decodes the request payload.
    pub fn decode(data: &[u8]) -> Result<SetByName> {
        let mut r = Reader::new("SET_BY_NAME request", data);
        r.expect(MISC_SET_BY_NAME)?;
        let (group, name) = read_names(&mut r)?;
        let ty = ParamType::from_code(r.u8()?)?;
        let value = ParamValue::from_le_bytes(ty, r.rest())?;
        Ok(SetByName { group, name, value })
    }

    /// `true` if `reply` answers this request (same group and name).
    pub fn is_answered_by(&self, reply: &SetByNameReply) -> bool {
        reply.group == self.group && reply.name == self.name
    }
}

/// SET_BY_NAME reply `[0x00, group, 0, name, 0, result]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SetByNameReply {
    /// Group.
    pub group: String,
    /// Name.
    pub name: String,
    /// 0 ok, 2 ENOENT, 13 EACCES (read-only), 22 EINVAL (type mismatch).
    pub result: u8,
}

impl SetByNameReply {
    /// Decodes the reply payload.
    pub fn decode(data: &[u8]) -> Result<SetByNameReply> {
        let mut r = Reader::new("SET_BY_NAME reply", data);
        r.expect(MISC_SET_BY_NAME)?;
        let (group, name) = read_names(&mut r)?;
        let result = r.u8()?;
        r.finish()?;
        Ok(SetByNameReply { group, name, result })
    }

    /// Encodes the reply payload (device side).
    pub fn encode(&self) -> Result<Vec<u8>> {
        check_names(&self.group, &self.name)?;
        let mut v = vec![MISC_SET_BY_NAME];
        put_names(&mut v, &self.group, &self.name);
        v.push(self.result);
        Ok(v)
    }

    /// The reply on 2:3 (device side).
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        packet(MISC_CHANNEL, self.encode()?)
    }
}

/// VALUE_UPDATED `[0x01, id, value…]` (Crazyflie → host).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ValueUpdated {
    /// Id.
    pub id: u16,
    /// Value bytes (decode with the TOC type).
    pub value: Vec<u8>,
}

impl ValueUpdated {
    /// Decodes the payload.
    pub fn decode(data: &[u8]) -> Result<ValueUpdated> {
        let mut r = Reader::new("VALUE_UPDATED", data);
        r.expect(MISC_VALUE_UPDATED)?;
        let id = r.u16()?;
        Ok(ValueUpdated { id, value: r.rest().to_vec() })
    }

    /// The value, for an item of type `ty` (from the param TOC): the first `ty.size()` value
    /// bytes; `Err` if there are fewer.
    pub fn value(&self, ty: ParamType) -> Result<ParamValue> {
        let bytes = self.value.get(..ty.size()).ok_or(ProtocolError::Truncated {
            what: "VALUE_UPDATED value",
            expected: ty.size(),
            got: self.value.len(),
        })?;
        ParamValue::from_le_bytes(ty, bytes)
    }

    /// Device side: for a param changed by the firmware itself.
    pub fn new(id: u16, value: &ParamValue) -> ValueUpdated {
        ValueUpdated { id, value: value.to_le_bytes() }
    }

    /// The packet on 2:3.
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        let mut v = vec![MISC_VALUE_UPDATED];
        v.extend_from_slice(&self.id.to_le_bytes());
        v.extend_from_slice(&self.value);
        packet(MISC_CHANNEL, v)
    }
}

const MISC_PERSISTENT_STORE: u8 = 0x03;
const MISC_PERSISTENT_GET_STATE: u8 = 0x04;
const MISC_PERSISTENT_CLEAR: u8 = 0x05;
const MISC_GET_EXTENDED_TYPE_V2: u8 = 0x07;
const MISC_GET_DEFAULT_VALUE_V2: u8 = 0x08;

/// Id-based misc requests (channel 3); SET_BY_NAME is [`SetByName`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum MiscRequest {
    /// `[0x03, id]`: store the current value to flash (params whose extended type has bit 0).
    PersistentStore(u16),
    /// `[0x04, id]`: stored/default state.
    PersistentGetState(u16),
    /// `[0x05, id]`: remove the stored value.
    PersistentClear(u16),
    /// `[0x07, id]`: extended type (bit 0 = persistent).
    GetExtendedType(u16),
    /// `[0x08, id]`: default value.
    GetDefaultValue(u16),
}

impl MiscRequest {
    fn parts(self) -> (u8, u16) {
        match self {
            MiscRequest::PersistentStore(id) => (MISC_PERSISTENT_STORE, id),
            MiscRequest::PersistentGetState(id) => (MISC_PERSISTENT_GET_STATE, id),
            MiscRequest::PersistentClear(id) => (MISC_PERSISTENT_CLEAR, id),
            MiscRequest::GetExtendedType(id) => (MISC_GET_EXTENDED_TYPE_V2, id),
            MiscRequest::GetDefaultValue(id) => (MISC_GET_DEFAULT_VALUE_V2, id),
        }
    }

    /// `[cmd, id:u16]`.
    pub fn encode(self) -> Vec<u8> {
        let (c, id) = self.parts();
        let [a, b] = id.to_le_bytes();
        vec![c, a, b]
    }

    /// The request on 2:3.
    pub fn to_packet(self) -> CrtpPacket {
        packet(MISC_CHANNEL, self.encode()).unwrap_or_else(|_| CrtpPacket::null())
    }

    /// Device side: decodes an id-based misc request (`Err` for SET_BY_NAME, deprecated
    /// v1 commands and malformed input).
    pub fn decode(data: &[u8]) -> Result<MiscRequest> {
        let mut r = Reader::new("param misc request", data);
        let c = r.u8()?;
        let id = r.u16()?;
        r.finish()?;
        Ok(match c {
            MISC_PERSISTENT_STORE => MiscRequest::PersistentStore(id),
            MISC_PERSISTENT_GET_STATE => MiscRequest::PersistentGetState(id),
            MISC_PERSISTENT_CLEAR => MiscRequest::PersistentClear(id),
            MISC_GET_EXTENDED_TYPE_V2 => MiscRequest::GetExtendedType(id),
            MISC_GET_DEFAULT_VALUE_V2 => MiscRequest::GetDefaultValue(id),
            found => return Err(ProtocolError::UnexpectedByte { what: "param misc command", offset: 0, found }),
        })
    }
}

/// An id-based misc reply: `[cmd, id:u16, rest…]` (meaning of `rest` per command, see
/// the helper methods).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct MiscIdReply {
    /// Command byte (0x03, 0x04, 0x05, 0x07, 0x08).
    pub command: u8,
    /// Id.
    pub id: u16,
    /// Bytes after the id.
    pub rest: Vec<u8>,
}

impl MiscIdReply {
    fn first(&self) -> Result<u8> {
        self.rest.first().copied().ok_or(ProtocolError::Truncated { what: "param misc reply", expected: 4, got: 3 })
    }

    /// `true` if it answers `req` (same command and id).
    pub fn answers(&self, req: MiscRequest) -> bool {
        req.parts() == (self.command, self.id)
    }

    /// PERSISTENT_STORE / PERSISTENT_CLEAR: the result byte (0 ok).
    pub fn result(&self) -> Result<u8> {
        self.first()
    }

    /// GET_EXTENDED_TYPE_V2: `Ok(ext)` for `[0, ext]`, `Err` carrying the errno otherwise.
    pub fn extended_type(&self) -> Result<u8> {
        match self.rest.as_slice() {
            [0, ext] => Ok(*ext),
            [e, ..] => Err(ProtocolError::UnexpectedByte { what: "extended type status", offset: 3, found: *e }),
            [] => Err(ProtocolError::Truncated { what: "extended type reply", expected: 4, got: 3 }),
        }
    }

    /// GET_DEFAULT_VALUE_V2: the default value for a param of type `ty`.
    pub fn default_value(&self, ty: ParamType) -> Result<ParamValue> {
        match self.rest.split_first() {
            Some((0, v)) => ParamValue::from_le_bytes(ty, v),
            Some((&e, _)) => Err(ProtocolError::UnexpectedByte { what: "default value status", offset: 3, found: e }),
            None => Err(ProtocolError::Truncated { what: "default value reply", expected: 4, got: 3 }),
        }
    }

    /// PERSISTENT_GET_STATE: `(stored?, default, stored value)`; state 2 (not found) is `Err`.
    pub fn persistent_state(&self, ty: ParamType) -> Result<(bool, ParamValue, Option<ParamValue>)> {
        let mut r = Reader::new("persistent state reply", &self.rest);
        let state = r.u8()?;
        let n = ty.size();
        match state {
            0 | 1 => {
                let default = ParamValue::from_le_bytes(ty, r.bytes(n)?)?;
                let stored = if state == 1 { Some(ParamValue::from_le_bytes(ty, r.bytes(n)?)?) } else { None };
                r.finish()?;
                Ok((state == 1, default, stored))
            }
            found => Err(ProtocolError::UnexpectedByte { what: "persistent state", offset: 3, found }),
        }
    }

    /// Encodes `[cmd, id, rest…]` (device side).
    pub fn encode(&self) -> Vec<u8> {
        let mut v = vec![self.command];
        v.extend_from_slice(&self.id.to_le_bytes());
        v.extend_from_slice(&self.rest);
        v
    }

    /// The reply on 2:3 (device side).
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        packet(MISC_CHANNEL, self.encode())
    }
}

/// What the Crazyflie sends on the misc channel.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum MiscReply {
    /// SET_BY_NAME result.
    SetByName(SetByNameReply),
    /// VALUE_UPDATED.
    ValueUpdated(ValueUpdated),
    /// Reply to a [`MiscRequest`].
    Id(MiscIdReply),
    /// Another misc command (deprecated v1 forms).
    Other {
        /// Command byte.
        command: u8,
    },
}

impl MiscReply {
    /// Decodes a payload on 2:3 from the Crazyflie.
    pub fn decode(data: &[u8]) -> Result<MiscReply> {
        let c = *data.first().ok_or(ProtocolError::Truncated { what: "param misc reply", expected: 1, got: 0 })?;
        Ok(match c {
            MISC_SET_BY_NAME => MiscReply::SetByName(SetByNameReply::decode(data)?),
            MISC_VALUE_UPDATED => MiscReply::ValueUpdated(ValueUpdated::decode(data)?),
            MISC_PERSISTENT_STORE
            | MISC_PERSISTENT_GET_STATE
            | MISC_PERSISTENT_CLEAR
            | MISC_GET_EXTENDED_TYPE_V2
            | MISC_GET_DEFAULT_VALUE_V2 => {
                let mut r = Reader::new("param misc reply", data);
                let command = r.u8()?;
                let id = r.u16()?;
                MiscReply::Id(MiscIdReply { command, id, rest: r.rest().to_vec() })
            }
            command => MiscReply::Other { command },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(id: u16, ty: u8, g: &str, n: &str) -> ParamTocItem {
        ParamTocItem { id, item_type: ParamItemType::from_byte(ty).unwrap(), group: g.into(), name: n.into() }
    }

    #[test]
    fn type_byte() {
        let t = ParamItemType::from_byte(0x68).unwrap(); // u8, core, read-only
        assert_eq!(t.value_type, ParamType::U8);
        assert!(t.core && t.read_only && !t.extended);
        assert_eq!(t.to_byte(), 0x68);
        assert_eq!(ParamItemType::from_byte(0x16).unwrap().value_type, ParamType::F32);
        assert!(ParamItemType::from_byte(0x04).is_err());
        assert!(ParamItemType::from_byte(0x88).is_err());
        for code in 0..16u8 {
            if let Ok(t) = ParamType::from_code(code) {
                assert_eq!(t.code(), code);
                let size = match t {
                    ParamType::I8 | ParamType::U8 => 1,
                    ParamType::I16 | ParamType::U16 | ParamType::F16 => 2,
                    ParamType::I32 | ParamType::U32 | ParamType::F32 => 4,
                    _ => 8,
                };
                assert_eq!(t.size(), size);
            }
        }
    }

    #[test]
    fn value_updated_is_decoded_with_the_toc_type_and_casts_follow_as_rules() {
        // [0x01, id 0x0102, u16 0x0304] on 2:3.
        let u = ValueUpdated::decode(&[0x01, 0x02, 0x01, 0x04, 0x03]).unwrap();
        assert_eq!(u.id, 0x0102);
        assert_eq!(u.value(ParamType::U16).unwrap(), ParamValue::U16(0x0304));
        assert_eq!(u.value(ParamType::U8).unwrap(), ParamValue::U8(0x04), "prefix of the value bytes");
        assert!(u.value(ParamType::U32).is_err(), "too few bytes for a u32");
        assert_eq!(ParamValue::F32(2.7).cast(ParamType::U8), ParamValue::U8(2));
        assert_eq!(ParamValue::I32(-1).cast(ParamType::U8), ParamValue::U8(0));
        assert_eq!(ParamValue::U8(1).cast(ParamType::F32), ParamValue::F32(1.0));
    }

    #[test]
    fn value_encoding_all_types() {
        let cases: Vec<(ParamValue, Vec<u8>)> = vec![
            (ParamValue::I8(-2), vec![0xFE]),
            (ParamValue::I16(-2), vec![0xFE, 0xFF]),
            (ParamValue::I32(-2), vec![0xFE, 0xFF, 0xFF, 0xFF]),
            (ParamValue::I64(-2), vec![0xFE, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]),
            (ParamValue::F16(1.5), vec![0x00, 0x3E]),
            (ParamValue::F32(1.5), vec![0x00, 0x00, 0xC0, 0x3F]),
            (ParamValue::F64(1.5), vec![0, 0, 0, 0, 0, 0, 0xF8, 0x3F]),
            (ParamValue::U8(200), vec![200]),
            (ParamValue::U16(0x1234), vec![0x34, 0x12]),
            (ParamValue::U32(0x1234_5678), vec![0x78, 0x56, 0x34, 0x12]),
            (ParamValue::U64(1), vec![1, 0, 0, 0, 0, 0, 0, 0]),
        ];
        for (v, b) in cases {
            assert_eq!(v.to_le_bytes(), b, "{v:?}");
            assert_eq!(b.len(), v.param_type().size());
            assert_eq!(ParamValue::from_le_bytes(v.param_type(), &b).unwrap(), v);
            assert!(ParamValue::from_le_bytes(v.param_type(), &b[1..]).is_err());
            let mut long = b.clone();
            long.push(0);
            assert!(ParamValue::from_le_bytes(v.param_type(), &long).is_err());
        }
        assert_eq!(ParamValue::parse(ParamType::U8, " 2 ").unwrap(), ParamValue::U8(2));
        assert_eq!(ParamValue::parse(ParamType::F32, "0.5").unwrap(), ParamValue::F32(0.5));
        assert!(ParamValue::parse(ParamType::U8, "256").is_err());
        assert!(ParamValue::parse(ParamType::I16, "x").is_err());
        assert_eq!(ParamValue::U16(7).as_f64(), 7.0);
    }

    #[test]
    fn toc_vectors() {
        assert_eq!(TocRequest::GetInfo.to_packet().to_bytes(), vec![0x20, 0x03]);
        assert_eq!(TocRequest::GetItem(0x0102).to_packet().to_bytes(), vec![0x20, 0x02, 0x02, 0x01]);
        assert_eq!(TocRequest::GetInfo.to_packet_on(Port::LOG).to_bytes(), vec![0x50, 0x03]);
        for r in [TocRequest::GetInfo, TocRequest::GetItem(7)] {
            assert_eq!(TocRequest::decode(&r.encode()).unwrap(), r);
        }
        assert!(TocRequest::decode(&[0x00]).is_err());

        let info = [0x03, 0x2C, 0x01, 0xEF, 0xBE, 0xAD, 0xDE];
        assert_eq!(TocReply::decode(&info).unwrap(), TocReply::Info(TocInfo { count: 300, crc: 0xDEAD_BEEF }));
        let mut it = vec![0x02, 0x05, 0x00, 0x28];
        it.extend(b"locSrv\0enLhAngleStream\0");
        let expected = item(5, 0x28, "locSrv", "enLhAngleStream");
        assert_eq!(TocReply::decode(&it).unwrap(), TocReply::Item(expected.clone()));
        assert_eq!(TocReply::Item(expected).encode().unwrap(), it);
        assert_eq!(TocReply::decode(&[0x02]).unwrap(), TocReply::ItemOutOfRange);
        assert_eq!(TocReply::ItemOutOfRange.encode().unwrap(), vec![0x02]);
        assert_eq!(TocReply::Info(TocInfo { count: 300, crc: 0xDEAD_BEEF }).encode().unwrap(), info.to_vec());
        assert!(TocReply::decode(&it[..it.len() - 1]).is_err()); // missing NUL
        assert!(TocReply::decode(&[0x03, 1, 0]).is_err());
    }

    #[test]
    fn toc_assembly_and_cache_format() {
        let items = vec![item(1, 0x08, "lighthouse", "systemType"), item(0, 0x28, "locSrv", "enLhAngleStream")];
        let toc = ParamToc::new(TocInfo { count: 2, crc: 0x0102_0304 }, items.clone()).unwrap();
        assert_eq!(toc.find("lighthouse", "systemType").unwrap().id, 1);
        assert_eq!(toc.get(0).unwrap().name, "enLhAngleStream");
        assert!(toc.find("x", "y").is_none());
        let bytes = toc.to_cache_bytes();
        let mut expected = vec![1, 0x04, 0x03, 0x02, 0x01, 2, 0, 0x28];
        expected.extend(b"locSrv\0enLhAngleStream\0");
        expected.push(0x08);
        expected.extend(b"lighthouse\0systemType\0");
        assert_eq!(bytes, expected, "cache format is pinned");
        assert_eq!(ParamToc::from_cache_bytes(&bytes).unwrap(), toc);
        assert!(ParamToc::from_cache_bytes(&bytes[..bytes.len() - 1]).is_err());
        let mut v2 = bytes.clone();
        v2[0] = 2;
        assert!(ParamToc::from_cache_bytes(&v2).is_err());
        assert!(ParamToc::new(TocInfo { count: 3, crc: 0 }, items.clone()).is_err());
        assert!(ParamToc::new(TocInfo { count: 2, crc: 0 }, vec![items[0].clone(), items[0].clone()]).is_err());
    }

    #[test]
    fn toc_download() {
        let mut d = ParamTocDownload::new();
        assert_eq!(d.request(), Some(TocRequest::GetInfo));
        assert_eq!(d.on_reply(&TocReply::ItemOutOfRange).unwrap(), TocStep::NotMine);
        let info = TocInfo { count: 2, crc: 7 };
        assert_eq!(d.on_reply(&TocReply::Info(info)).unwrap(), TocStep::Info(info));
        assert_eq!(d.request(), Some(TocRequest::GetItem(0)));
        assert_eq!(d.on_reply(&TocReply::Item(item(1, 0x08, "a", "b"))).unwrap(), TocStep::NotMine);
        assert_eq!(
            d.on_reply(&TocReply::Item(item(0, 0x08, "a", "b"))).unwrap(),
            TocStep::Continue { done: 1, total: 2 }
        );
        assert_eq!(d.on_reply(&TocReply::Item(item(0, 0x08, "a", "b"))).unwrap(), TocStep::NotMine); // duplicate
        assert!(d.clone().into_toc().is_err());
        assert_eq!(d.on_reply(&TocReply::Item(item(1, 0x09, "a", "c"))).unwrap(), TocStep::Done);
        assert_eq!(d.request(), None);
        let toc = d.into_toc().unwrap();
        assert_eq!(toc.find("a", "c").unwrap().item_type.value_type, ParamType::U16);
        let mut e = ParamTocDownload::new();
        e.on_reply(&TocReply::Info(info)).unwrap();
        assert!(e.on_reply(&TocReply::ItemOutOfRange).is_err());
        let mut empty = ParamTocDownload::new();
        assert_eq!(empty.on_reply(&TocReply::Info(TocInfo { count: 0, crc: 0 })).unwrap(), TocStep::Done);
        assert!(empty.into_toc().unwrap().items().is_empty());
    }

    #[test]
    fn read_vectors() {
        assert_eq!(read_request(0x0105).to_bytes(), vec![0x21, 0x05, 0x01]);
        assert_eq!(decode_read_request(&[0x05, 0x01]).unwrap(), 0x0105);
        assert!(decode_read_request(&[0x05]).is_err());
        let r = ReadReply::decode(&[0x05, 0x01, 0x00, 0x02]).unwrap();
        assert_eq!(r.value(ParamType::U8).unwrap(), ParamValue::U8(2));
        assert!(r.value(ParamType::U16).is_err());
        let nf = ReadReply::decode(&[0x05, 0x01, 0x02]).unwrap();
        assert!(nf.value(ParamType::U8).is_err());
        assert_eq!(ReadReply::not_found(0x0105).to_packet().unwrap().to_bytes(), vec![0x21, 0x05, 0x01, 0x02]);
        assert_eq!(
            ReadReply::ok(3, &ParamValue::U16(0xABCD)).to_packet().unwrap().to_bytes(),
            vec![0x21, 0x03, 0x00, 0x00, 0xCD, 0xAB]
        );
    }

    #[test]
    fn write_vectors_and_guards() {
        let rw = item(0x10, 0x28, "locSrv", "enLhAngleStream");
        let w = ParamWrite::new(&rw, ParamValue::U8(1)).unwrap();
        assert_eq!(w.to_packet().to_bytes(), vec![0x22, 0x10, 0x00, 0x01]);
        assert_eq!(w.decode_reply(&[0x10, 0x00, 0x01]).unwrap(), WriteOutcome::Written);
        assert_eq!(w.decode_reply(&[0x10, 0x00, 0x02]).unwrap(), WriteOutcome::NotFound);
        assert!(w.decode_reply(&[0x11, 0x00, 0x01]).is_err());
        assert!(w.decode_reply(&[0x10]).is_err());
        assert_eq!(ParamWrite::decode(&w.encode()).unwrap(), w);
        assert_eq!(ParamWrite::decode(&w.encode()).unwrap().value(ParamType::U8).unwrap(), ParamValue::U8(1));
        assert!(ParamWrite::decode(&[0x10, 0x00]).is_err());
        assert_eq!(ParamWrite::not_found_reply(0x10).to_bytes(), vec![0x22, 0x10, 0x00, 0x02]);
        // read-only: the firmware never answers, so the write cannot be built
        let ro = item(0x11, 0x69, "lighthouse", "bsAvailable");
        assert!(matches!(ParamWrite::new(&ro, ParamValue::U16(1)), Err(ProtocolError::Forbidden { .. })));
        assert!(matches!(
            ParamWrite::new(&rw, ParamValue::U16(1)),
            Err(ProtocolError::TypeMismatch { expected: "u8", got: "u16", .. })
        ));
    }

    #[test]
    fn set_by_name_vectors_from_spec() {
        let s = SetByName::new("locSrv", "enLhAngleStream", ParamValue::U8(1)).unwrap();
        let mut expected = vec![0x00];
        expected.extend(b"locSrv\0enLhAngleStream\0");
        expected.extend([0x08, 0x01]);
        assert_eq!(expected.len(), 26);
        assert_eq!(s.encode(), expected);
        assert_eq!(s.to_packet().to_bytes()[0], 0x23);
        assert_eq!(SetByName::decode(&expected).unwrap(), s);
        let t = SetByName::new("lighthouse", "systemType", ParamValue::U8(2)).unwrap();
        assert_eq!(t.encode().len(), 25);
        assert_eq!(*t.encode().last().unwrap(), 0x02);
        // names <= 26 bytes, packet <= 30 bytes
        assert!(SetByName::new("aaaaaaaaaaaa", "bbbbbbbbbbbb", ParamValue::U8(1)).is_ok()); // 1+26+1+1 = 29
        assert!(SetByName::new("aaaaaaaaaaaa", "bbbbbbbbbbbbb", ParamValue::U8(1)).is_err()); // names > 26
        assert!(SetByName::new("aaaaaaaaaa", "bbbbbbbbbbbb", ParamValue::F64(1.0)).is_err()); // 1+24+1+8 = 34
        assert!(SetByName::new("aaaaaaaaaa", "bbbbbbbbbbbb", ParamValue::F32(1.0)).is_ok()); // 30

        let mut reply = vec![0x00];
        reply.extend(b"locSrv\0enLhAngleStream\0");
        reply.push(0);
        let r = SetByNameReply::decode(&reply).unwrap();
        assert_eq!(r.result, 0);
        assert!(s.is_answered_by(&r));
        assert!(!t.is_answered_by(&r));
        assert_eq!(r.encode().unwrap(), reply);
        assert_eq!(MiscReply::decode(&reply).unwrap(), MiscReply::SetByName(r));
        assert!(SetByNameReply::decode(&reply[..reply.len() - 1]).is_err());
    }

    #[test]
    fn misc_id_requests_and_replies() {
        let cases = [
            (MiscRequest::PersistentStore(0x0102), [0x03, 0x02, 0x01]),
            (MiscRequest::PersistentGetState(5), [0x04, 5, 0]),
            (MiscRequest::PersistentClear(5), [0x05, 5, 0]),
            (MiscRequest::GetExtendedType(5), [0x07, 5, 0]),
            (MiscRequest::GetDefaultValue(5), [0x08, 5, 0]),
        ];
        for (req, bytes) in cases {
            assert_eq!(req.encode(), bytes.to_vec());
            assert_eq!(req.to_packet().to_bytes()[0], 0x23);
            assert_eq!(MiscRequest::decode(&bytes).unwrap(), req);
        }
        assert!(MiscRequest::decode(&[0x00, 5, 0]).is_err());
        assert!(MiscRequest::decode(&[0x03, 5]).is_err());

        let id = |b: &[u8]| match MiscReply::decode(b).unwrap() {
            MiscReply::Id(r) => r,
            other => panic!("{other:?}"),
        };
        let store = id(&[0x03, 5, 0, 0]);
        assert!(store.answers(MiscRequest::PersistentStore(5)));
        assert!(!store.answers(MiscRequest::PersistentClear(5)));
        assert_eq!(store.result().unwrap(), 0);
        assert_eq!(store.encode(), vec![0x03, 5, 0, 0]);
        assert_eq!(id(&[0x07, 5, 0, 0, 1]).extended_type().unwrap(), 1);
        assert!(id(&[0x07, 5, 0, 2]).extended_type().is_err());
        assert_eq!(id(&[0x08, 5, 0, 0, 0x10, 0x00]).default_value(ParamType::U16).unwrap(), ParamValue::U16(16));
        assert!(id(&[0x08, 5, 0, 2]).default_value(ParamType::U16).is_err());
        // [0x04, id, state, default, stored]
        let st = id(&[0x04, 5, 0, 1, 7, 9]);
        assert_eq!(st.persistent_state(ParamType::U8).unwrap(), (true, ParamValue::U8(7), Some(ParamValue::U8(9))));
        let st = id(&[0x04, 5, 0, 0, 7]);
        assert_eq!(st.persistent_state(ParamType::U8).unwrap(), (false, ParamValue::U8(7), None));
        assert!(id(&[0x04, 5, 0, 2]).persistent_state(ParamType::U8).is_err());
        assert!(id(&[0x04, 5, 0, 1, 7]).persistent_state(ParamType::U8).is_err());
        assert!(MiscReply::decode(&[0x03, 5]).is_err());
    }

    #[test]
    fn value_updated_vector() {
        let v = ValueUpdated::decode(&[0x01, 0x10, 0x00, 0x00]).unwrap();
        assert_eq!(v, ValueUpdated { id: 0x10, value: vec![0] });
        assert_eq!(
            ValueUpdated::new(0x10, &ParamValue::U8(0)).to_packet().unwrap().to_bytes(),
            vec![0x23, 0x01, 0x10, 0x00, 0x00]
        );
        assert_eq!(MiscReply::decode(&[0x01, 0x10, 0x00, 0x00]).unwrap(), MiscReply::ValueUpdated(v));
        assert_eq!(MiscReply::decode(&[0x06, 1, 0, 0, 1]).unwrap(), MiscReply::Other { command: 6 });
        assert!(MiscReply::decode(&[]).is_err());
    }
}
