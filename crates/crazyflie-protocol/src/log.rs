//! Log subsystem (CRTP port 5), the v2 commands: enough for the Lighthouse status
//! bitmaps and a few variables such as `gyro.z`.
//!
//! | Ch | Request | Reply |
//! |---|---|---|
//! | 0 | `[0x03]` | `[0x03, count:u16, crc:u32, max_blocks:u8, max_ops:u8]` |
//! | 0 | `[0x02, id:u16]` | `[0x02, id:u16, type:u8, group, 0, name, 0]`; id ≥ count → `[0x02]` |
//! | 1 | `[0x05]` RESET | `[0x05, 0, result]` |
//! | 1 | `[0x06, block, (type:u8, id:u16)…]` CREATE_BLOCK_V2 | `[0x06, block, result]` |
//! | 1 | `[0x07, block, (type:u8, id:u16)…]` APPEND_BLOCK_V2 | `[0x07, block, result]` |
//! | 1 | `[0x08, block, period_ms:u16]` START_BLOCK_V2 (protocol ≥ 8) | `[0x08, block, result]` |
//! | 1 | `[0x03, block, period_10ms:u8]` START_BLOCK (all versions) | `[0x03, block, result]` |
//! | 1 | `[0x04, block]` STOP_BLOCK | `[0x04, block, result]` |
//! | 1 | `[0x02, block]` DELETE_BLOCK | `[0x02, block, result]` |
//! | 2 | — | `[block, timestamp_ms:u24, values…]` in variable order |
//!
//! Type byte: `type & 0x0F` = 1 u8, 2 u16, 3 u32, 4 i8, 5 i16, 6 i32, 7 f32, 8 fp16;
//! `0x20` core, `0x40` by function. A block holds at most 26 value bytes; one
//! create/append packet carries at most 9 variables.

use crate::crtp::{Channel, CrtpPacket, Header, Port};
use crate::error::{ProtocolError, Result};
use crate::lighthouse::BsBitmap;
use crate::localization::{f16_to_f32, f32_to_f16_firmware};
use crate::toc::{check_names, put_names, read_names, TocCacheKey};
use crate::wire::{check_max, Reader};

/// TOC channel.
pub const TOC_CHANNEL: Channel = Channel::C0;
/// Control channel.
pub const CONTROL_CHANNEL: Channel = Channel::C1;
/// Data channel.
pub const DATA_CHANNEL: Channel = Channel::C2;
/// Largest sum of value sizes in one block.
pub const MAX_BLOCK_PAYLOAD: usize = 26;
/// Largest number of variables in one create/append packet ((30 − 2) / 3).
pub const MAX_VARS_PER_PACKET: usize = 9;

/// Log variable `gyro.z` (f32, deg/s).
pub const VAR_GYRO_Z: (&str, &str) = ("gyro", "z");

fn packet(channel: Channel, data: Vec<u8>) -> Result<CrtpPacket> {
    CrtpPacket::with_header(Header::new(Port::LOG, channel), data)
}

/// Log value types (`type & 0x0F`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum LogType {
    /// 1 uint8.
    U8 = 1,
    /// 2 uint16.
    U16 = 2,
    /// 3 uint32.
    U32 = 3,
    /// 4 int8.
    I8 = 4,
    /// 5 int16.
    I16 = 5,
    /// 6 int32.
    I32 = 6,
    /// 7 float.
    F32 = 7,
    /// 8 binary16.
    F16 = 8,
}

impl LogType {
    /// The type for a code; `Err` if unknown.
    pub fn from_code(code: u8) -> Result<LogType> {
        use LogType::*;
        Ok(match code {
            1 => U8,
            2 => U16,
            3 => U32,
            4 => I8,
            5 => I16,
            6 => I32,
            7 => F32,
            8 => F16,
            _ => return Err(ProtocolError::UnknownType { what: "log type", code }),
        })
    }

    /// The code.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Value size in bytes.
    pub fn size(self) -> usize {
        match self {
            LogType::U8 | LogType::I8 => 1,
            LogType::U16 | LogType::I16 | LogType::F16 => 2,
            LogType::U32 | LogType::I32 | LogType::F32 => 4,
        }
    }
}

/// The param type of the same size, signedness and float-ness: the log and param TOCs
/// number the same C types differently (log 1..=8, param `0x00..=0x0B`), and a client that
/// keeps one value type per TOC entry maps log entries through this.
impl From<LogType> for crate::param::ParamType {
    fn from(t: LogType) -> Self {
        use crate::param::ParamType as P;
        match t {
            LogType::U8 => P::U8,
            LogType::U16 => P::U16,
            LogType::U32 => P::U32,
            LogType::I8 => P::I8,
            LogType::I16 => P::I16,
            LogType::I32 => P::I32,
            LogType::F32 => P::F32,
            LogType::F16 => P::F16,
        }
    }
}

/// The log TOC type byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LogItemType {
    /// Value type.
    pub value_type: LogType,
    /// `0x20`: core (stable) variable.
    pub core: bool,
    /// `0x40`: computed on read ("by function"), still loggable.
    pub by_function: bool,
}

impl LogItemType {
    /// Decodes a type byte (other flag bits ignored); `Err` for unknown value types.
    pub fn from_byte(b: u8) -> Result<LogItemType> {
        Ok(LogItemType { value_type: LogType::from_code(b & 0x0F)?, core: b & 0x20 != 0, by_function: b & 0x40 != 0 })
    }

    /// The type byte.
    pub fn to_byte(self) -> u8 {
        self.value_type.code() | u8::from(self.core) << 5 | u8::from(self.by_function) << 6
    }
}

/// Log TOC info.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LogTocInfo {
    /// Number of variables.
    pub count: u16,
    /// TOC CRC (cache key).
    pub crc: u32,
    /// Maximum number of blocks (16).
    pub max_blocks: u8,
    /// Maximum number of variables over all blocks (128).
    pub max_ops: u8,
}

impl LogTocInfo {
    /// The cache key for this TOC.
    pub fn cache_key(&self) -> TocCacheKey {
        TocCacheKey { crc: self.crc }
    }
}

/// One log TOC entry.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct LogTocItem {
    /// Id.
    pub id: u16,
    /// Type byte.
    pub item_type: LogItemType,
    /// Group.
    pub group: String,
    /// Name.
    pub name: String,
}

impl LogTocItem {
    /// The variable to put in a block.
    pub fn var(&self) -> LogVar {
        LogVar { id: self.id, ty: self.item_type.value_type }
    }
}

/// Log TOC reply (channel 0). Requests are [`crate::param::TocRequest`] sent with
/// `to_packet_on(Port::LOG)`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum LogTocReply {
    /// Info.
    Info(LogTocInfo),
    /// Item.
    Item(LogTocItem),
    /// `[0x02]`: id ≥ count.
    ItemOutOfRange,
}

impl LogTocReply {
    /// Decodes a reply payload.
    pub fn decode(data: &[u8]) -> Result<LogTocReply> {
        let mut r = Reader::new("log TOC reply", data);
        match r.u8()? {
            0x03 => {
                let count = r.u16()?;
                let crc = r.u32()?;
                let max_blocks = r.u8()?;
                let max_ops = r.u8()?;
                Ok(LogTocReply::Info(LogTocInfo { count, crc, max_blocks, max_ops }))
            }
            0x02 if r.remaining() == 0 => Ok(LogTocReply::ItemOutOfRange),
            0x02 => {
                let id = r.u16()?;
                let item_type = LogItemType::from_byte(r.u8()?)?;
                let (group, name) = read_names(&mut r)?;
                Ok(LogTocReply::Item(LogTocItem { id, item_type, group, name }))
            }
            found => Err(ProtocolError::UnexpectedByte { what: "log TOC reply", offset: 0, found }),
        }
    }

    /// Encodes the reply payload (device side).
    pub fn encode(&self) -> Result<Vec<u8>> {
        Ok(match self {
            LogTocReply::Info(i) => {
                let mut v = vec![0x03];
                v.extend_from_slice(&i.count.to_le_bytes());
                v.extend_from_slice(&i.crc.to_le_bytes());
                v.extend([i.max_blocks, i.max_ops]);
                v
            }
            LogTocReply::Item(it) => {
                check_names(&it.group, &it.name)?;
                let mut v = vec![0x02];
                v.extend_from_slice(&it.id.to_le_bytes());
                v.push(it.item_type.to_byte());
                put_names(&mut v, &it.group, &it.name);
                v
            }
            LogTocReply::ItemOutOfRange => vec![0x02],
        })
    }

    /// The reply on 5:0 (device side).
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        packet(TOC_CHANNEL, self.encode()?)
    }
}

/// A complete log TOC (ids `0..count`).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct LogToc {
    info: LogTocInfo,
    items: Vec<LogTocItem>,
}

impl LogToc {
    /// Assembles a TOC; `Err` unless the items are exactly ids `0..info.count`.
    pub fn new(info: LogTocInfo, mut items: Vec<LogTocItem>) -> Result<LogToc> {
        items.sort_by_key(|i| i.id);
        let ok =
            items.len() == usize::from(info.count) && items.iter().enumerate().all(|(i, it)| usize::from(it.id) == i);
        if !ok {
            return Err(ProtocolError::OutOfRange {
                what: "log TOC items",
                value: items.len() as u64,
                min: info.count.into(),
                max: info.count.into(),
            });
        }
        Ok(LogToc { info, items })
    }

    /// The info.
    pub fn info(&self) -> LogTocInfo {
        self.info
    }

    /// Items in id order.
    pub fn items(&self) -> &[LogTocItem] {
        &self.items
    }

    /// Item by `group.name`.
    pub fn find(&self, group: &str, name: &str) -> Option<&LogTocItem> {
        self.items.iter().find(|i| i.group == group && i.name == name)
    }

    /// Cache bytes: `[version, crc:u32, count:u16, max_blocks, max_ops, (type, group, 0, name, 0)…]`.
    pub fn to_cache_bytes(&self) -> Vec<u8> {
        let mut v = self.info.cache_key().to_bytes().to_vec();
        v.extend_from_slice(&self.info.count.to_le_bytes());
        v.extend([self.info.max_blocks, self.info.max_ops]);
        for it in &self.items {
            v.push(it.item_type.to_byte());
            put_names(&mut v, &it.group, &it.name);
        }
        v
    }

    /// Decodes [`LogToc::to_cache_bytes`].
    pub fn from_cache_bytes(b: &[u8]) -> Result<LogToc> {
        let mut r = Reader::new("log TOC cache", b);
        r.expect(crate::toc::TOC_CACHE_VERSION)?;
        let crc = r.u32()?;
        let count = r.u16()?;
        let max_blocks = r.u8()?;
        let max_ops = r.u8()?;
        let mut items = Vec::new();
        for id in 0..count {
            let item_type = LogItemType::from_byte(r.u8()?)?;
            let (group, name) = read_names(&mut r)?;
            items.push(LogTocItem { id, item_type, group, name });
        }
        r.finish()?;
        LogToc::new(LogTocInfo { count, crc, max_blocks, max_ops }, items)
    }
}

/// Log TOC download as a sans-IO state machine (requests are
/// [`crate::param::TocRequest`] sent with `to_packet_on(Port::LOG)`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct LogTocDownload {
    info: Option<LogTocInfo>,
    items: Vec<LogTocItem>,
}

impl LogTocDownload {
    /// Starts with GET_INFO.
    pub fn new() -> LogTocDownload {
        LogTocDownload::default()
    }

    /// The request to send now; `None` when complete.
    pub fn request(&self) -> Option<crate::param::TocRequest> {
        use crate::param::TocRequest;
        match self.info {
            None => Some(TocRequest::GetInfo),
            Some(i) if self.items.len() < usize::from(i.count) => Some(TocRequest::GetItem(self.items.len() as u16)),
            Some(_) => None,
        }
    }

    /// The info, once received.
    pub fn info(&self) -> Option<LogTocInfo> {
        self.info
    }

    /// Feeds a reply (same steps as the param TOC; [`LogTocDownload::info`] has the
    /// block limits). `Err` if an id below the count is reported out of range.
    pub fn on_reply(&mut self, reply: &LogTocReply) -> Result<crate::param::TocStep> {
        use crate::param::{TocInfo, TocRequest, TocStep};
        match (self.request(), reply) {
            (Some(TocRequest::GetInfo), LogTocReply::Info(i)) => {
                self.info = Some(*i);
                Ok(if i.count == 0 { TocStep::Done } else { TocStep::Info(TocInfo { count: i.count, crc: i.crc }) })
            }
            (Some(TocRequest::GetItem(id)), LogTocReply::Item(it)) if it.id == id => {
                self.items.push(it.clone());
                let total = self.info.map_or(0, |i| i.count);
                Ok(if self.items.len() == usize::from(total) {
                    TocStep::Done
                } else {
                    TocStep::Continue { done: self.items.len() as u16, total }
                })
            }
            (Some(TocRequest::GetItem(id)), LogTocReply::ItemOutOfRange) => Err(ProtocolError::OutOfRange {
                what: "log TOC item reported out of range",
                value: id.into(),
                min: 0,
                max: self.info.map_or(0, |i| i.count).into(),
            }),
            _ => Ok(TocStep::NotMine),
        }
    }

    /// The complete TOC; `Err` if not done yet.
    pub fn into_toc(self) -> Result<LogToc> {
        let info = self.info.ok_or(ProtocolError::Truncated { what: "log TOC download", expected: 1, got: 0 })?;
        LogToc::new(info, self.items)
    }
}

/// A variable in a block: TOC id and type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LogVar {
    /// TOC id.
    pub id: u16,
    /// Type (as in the TOC).
    pub ty: LogType,
}

/// Control command codes (channel 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
#[non_exhaustive]
pub enum LogCommand {
    /// 0x02 DELETE_BLOCK.
    DeleteBlock = 0x02,
    /// 0x03 START_BLOCK (period in 10 ms units, u8): the only start before protocol 8.
    StartBlockV1 = 0x03,
    /// 0x04 STOP_BLOCK.
    StopBlock = 0x04,
    /// 0x05 RESET (delete all blocks).
    Reset = 0x05,
    /// 0x06 CREATE_BLOCK_V2.
    CreateBlock = 0x06,
    /// 0x07 APPEND_BLOCK_V2.
    AppendBlock = 0x07,
    /// 0x08 START_BLOCK_V2.
    StartBlock = 0x08,
}

/// A control request (channel 1).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum LogControl {
    /// Delete all blocks (send once at connect: blocks survive link loss).
    Reset,
    /// Create block `block` with `vars` (1..=9 per packet).
    CreateBlock {
        /// Block id.
        block: u8,
        /// Variables.
        vars: Vec<LogVar>,
    },
    /// Append `vars` to `block`.
    AppendBlock {
        /// Block id.
        block: u8,
        /// Variables.
        vars: Vec<LogVar>,
    },
    /// START_BLOCK (0x03): start `block` with a period in 10 ms units (firmware log.c
    /// logControlProcess(): `p.data[2]*10`). Every firmware knows it.
    StartBlockV1 {
        /// Block id.
        block: u8,
        /// Period in units of 10 ms (0 is not a valid period).
        period_10ms: u8,
    },
    /// START_BLOCK_V2 (0x08): start `block` with a period in ms (protocol ≥ 8,
    /// [`crate::crtp::Feature::LogStartV2`]).
    StartBlock {
        /// Block id.
        block: u8,
        /// Period, ms.
        period_ms: u16,
    },
    /// Stop `block`.
    StopBlock {
        /// Block id.
        block: u8,
    },
    /// Delete `block`.
    DeleteBlock {
        /// Block id.
        block: u8,
    },
}

impl LogControl {
    /// The start request this firmware understands: START_BLOCK_V2 with the period in ms from
    /// protocol 8, else START_BLOCK with the period rounded to 10 ms units (1..=255, i.e.
    /// 10 ms to 2.55 s), as cflib does for every firmware (cflib/crazyflie/log.py).
    pub fn start(block: u8, period: std::time::Duration, protocol: crate::crtp::ProtocolVersion) -> LogControl {
        if protocol.supports(crate::crtp::Feature::LogStartV2) {
            Self::start_v2(block, period)
        } else {
            Self::start_v1(block, period)
        }
    }

    /// START_BLOCK_V2 with the period in ms (1..=65535).
    pub fn start_v2(block: u8, period: std::time::Duration) -> LogControl {
        LogControl::StartBlock { block, period_ms: period.as_millis().clamp(1, u128::from(u16::MAX)) as u16 }
    }

    /// START_BLOCK with the period in 10 ms units, rounded (1..=255).
    pub fn start_v1(block: u8, period: std::time::Duration) -> LogControl {
        LogControl::StartBlockV1 { block, period_10ms: ((period.as_millis() + 5) / 10).clamp(1, 255) as u8 }
    }

    /// The command code.
    pub fn command(&self) -> LogCommand {
        match self {
            LogControl::Reset => LogCommand::Reset,
            LogControl::CreateBlock { .. } => LogCommand::CreateBlock,
            LogControl::AppendBlock { .. } => LogCommand::AppendBlock,
            LogControl::StartBlock { .. } => LogCommand::StartBlock,
            LogControl::StartBlockV1 { .. } => LogCommand::StartBlockV1,
            LogControl::StopBlock { .. } => LogCommand::StopBlock,
            LogControl::DeleteBlock { .. } => LogCommand::DeleteBlock,
        }
    }

    /// Payload bytes; `Err` for 0 or more than 9 variables in one packet.
    pub fn encode(&self) -> Result<Vec<u8>> {
        let cmd = self.command() as u8;
        Ok(match self {
            LogControl::Reset => vec![cmd],
            LogControl::CreateBlock { block, vars } | LogControl::AppendBlock { block, vars } => {
                if vars.is_empty() {
                    return Err(ProtocolError::Truncated { what: "log block variables", expected: 1, got: 0 });
                }
                check_max("log block variables per packet", MAX_VARS_PER_PACKET, vars.len())?;
                let mut v = vec![cmd, *block];
                for var in vars {
                    v.push(var.ty.code());
                    v.extend_from_slice(&var.id.to_le_bytes());
                }
                v
            }
            LogControl::StartBlock { block, period_ms } => {
                let [a, b] = period_ms.to_le_bytes();
                vec![cmd, *block, a, b]
            }
            LogControl::StartBlockV1 { block, period_10ms } => vec![cmd, *block, *period_10ms],
            LogControl::StopBlock { block } | LogControl::DeleteBlock { block } => vec![cmd, *block],
        })
    }

    /// The request on 5:1.
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        packet(CONTROL_CHANNEL, self.encode()?)
    }

    /// Device side: decodes a control payload.
    pub fn decode(data: &[u8]) -> Result<LogControl> {
        let mut r = Reader::new("log control request", data);
        let cmd = r.u8()?;
        let c = match cmd {
            0x05 => LogControl::Reset,
            0x06 | 0x07 => {
                let block = r.u8()?;
                let mut vars = Vec::new();
                while r.remaining() > 0 {
                    let ty = LogType::from_code(r.u8()?)?;
                    let id = r.u16()?;
                    vars.push(LogVar { id, ty });
                }
                if vars.is_empty() {
                    return Err(ProtocolError::Truncated { what: "log block variables", expected: 5, got: data.len() });
                }
                if cmd == 0x06 {
                    LogControl::CreateBlock { block, vars }
                } else {
                    LogControl::AppendBlock { block, vars }
                }
            }
            0x08 => {
                let block = r.u8()?;
                LogControl::StartBlock { block, period_ms: r.u16()? }
            }
            0x03 => {
                let block = r.u8()?;
                LogControl::StartBlockV1 { block, period_10ms: r.u8()? }
            }
            0x04 => LogControl::StopBlock { block: r.u8()? },
            0x02 => LogControl::DeleteBlock { block: r.u8()? },
            found => return Err(ProtocolError::UnexpectedByte { what: "log control command", offset: 0, found }),
        };
        r.finish()?;
        Ok(c)
    }
}

/// Control reply `[cmd, block, result]` (result 0 or errno: E2BIG, ENOMEM, ENOENT, EEXIST).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LogControlReply {
    /// Command byte echoed.
    pub command: u8,
    /// Block id echoed.
    pub block: u8,
    /// 0 ok, else errno.
    pub result: u8,
}

impl LogControlReply {
    /// Decodes a reply payload.
    pub fn decode(data: &[u8]) -> Result<LogControlReply> {
        let mut r = Reader::new("log control reply", data);
        let command = r.u8()?;
        let block = r.u8()?;
        let result = r.u8()?;
        r.finish()?;
        Ok(LogControlReply { command, block, result })
    }

    /// `[cmd, block, result]`.
    pub fn encode(&self) -> Vec<u8> {
        vec![self.command, self.block, self.result]
    }

    /// The reply on 5:1 (device side).
    pub fn to_packet(&self) -> CrtpPacket {
        packet(CONTROL_CHANNEL, self.encode()).unwrap_or_else(|_| CrtpPacket::null())
    }

    /// `true` if it answers `req` (same command and block; RESET replies match any block).
    pub fn answers(&self, req: &LogControl) -> bool {
        let block = match req {
            LogControl::Reset => return self.command == LogCommand::Reset as u8,
            LogControl::CreateBlock { block, .. }
            | LogControl::AppendBlock { block, .. }
            | LogControl::StartBlock { block, .. }
            | LogControl::StartBlockV1 { block, .. }
            | LogControl::StopBlock { block }
            | LogControl::DeleteBlock { block } => *block,
        };
        self.command == req.command() as u8 && self.block == block
    }
}

/// A decoded log value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LogValue {
    /// uint8.
    U8(u8),
    /// uint16.
    U16(u16),
    /// uint32.
    U32(u32),
    /// int8.
    I8(i8),
    /// int16.
    I16(i16),
    /// int32.
    I32(i32),
    /// float.
    F32(f32),
    /// binary16 as `f32`.
    F16(f32),
}

impl LogValue {
    /// The value as `f64`.
    pub fn as_f64(&self) -> f64 {
        match *self {
            LogValue::U8(v) => v.into(),
            LogValue::U16(v) => v.into(),
            LogValue::U32(v) => v.into(),
            LogValue::I8(v) => v.into(),
            LogValue::I16(v) => v.into(),
            LogValue::I32(v) => v.into(),
            LogValue::F32(v) | LogValue::F16(v) => v.into(),
        }
    }

    /// The value as `u16` if it is an unsigned integer that fits (bitmaps).
    pub fn as_u16(&self) -> Option<u16> {
        match *self {
            LogValue::U8(v) => Some(v.into()),
            LogValue::U16(v) => Some(v),
            LogValue::U32(v) => u16::try_from(v).ok(),
            _ => None,
        }
    }

    /// The value's type.
    pub fn log_type(&self) -> LogType {
        match self {
            LogValue::U8(_) => LogType::U8,
            LogValue::U16(_) => LogType::U16,
            LogValue::U32(_) => LogType::U32,
            LogValue::I8(_) => LogType::I8,
            LogValue::I16(_) => LogType::I16,
            LogValue::I32(_) => LogType::I32,
            LogValue::F32(_) => LogType::F32,
            LogValue::F16(_) => LogType::F16,
        }
    }

    fn read(ty: LogType, r: &mut Reader) -> Result<LogValue> {
        Ok(match ty {
            LogType::U8 => LogValue::U8(r.u8()?),
            LogType::U16 => LogValue::U16(r.u16()?),
            LogType::U32 => LogValue::U32(r.u32()?),
            LogType::I8 => LogValue::I8(i8::from_le_bytes(r.array()?)),
            LogType::I16 => LogValue::I16(i16::from_le_bytes(r.array()?)),
            LogType::I32 => LogValue::I32(i32::from_le_bytes(r.array()?)),
            LogType::F32 => LogValue::F32(r.f32()?),
            LogType::F16 => LogValue::F16(f16_to_f32(r.u16()?)),
        })
    }

    /// Little-endian bytes.
    pub fn to_le_bytes(&self) -> Vec<u8> {
        match *self {
            LogValue::U8(v) => vec![v],
            LogValue::U16(v) => v.to_le_bytes().to_vec(),
            LogValue::U32(v) => v.to_le_bytes().to_vec(),
            LogValue::I8(v) => v.to_le_bytes().to_vec(),
            LogValue::I16(v) => v.to_le_bytes().to_vec(),
            LogValue::I32(v) => v.to_le_bytes().to_vec(),
            LogValue::F32(v) => v.to_le_bytes().to_vec(),
            LogValue::F16(v) => f32_to_f16_firmware(v).to_le_bytes().to_vec(),
        }
    }
}

/// A data packet `[block, timestamp:u24, values…]` (channel 2).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct LogData {
    /// Block id.
    pub block: u8,
    /// Crazyflie time, ms (24 bits, wraps after ~4.7 h).
    pub timestamp_ms: u32,
    /// Raw values (decode with [`LogBlock::decode_values`]).
    pub values: Vec<u8>,
}

impl LogData {
    /// Decodes a data payload.
    pub fn decode(data: &[u8]) -> Result<LogData> {
        let mut r = Reader::new("log data", data);
        let block = r.u8()?;
        let timestamp_ms = r.u24()?;
        Ok(LogData { block, timestamp_ms, values: r.rest().to_vec() })
    }

    /// Encodes a data payload (device side); the timestamp is truncated to 24 bits.
    pub fn encode(&self) -> Vec<u8> {
        let t = self.timestamp_ms.to_le_bytes();
        let mut v = vec![self.block, t[0], t[1], t[2]];
        v.extend_from_slice(&self.values);
        v
    }

    /// The packet on 5:2 (device side).
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        packet(DATA_CHANNEL, self.encode())
    }
}

/// A log block definition: id and variables (≤ 26 value bytes).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct LogBlock {
    id: u8,
    vars: Vec<LogVar>,
}

impl LogBlock {
    /// `Err` if the values do not fit one block (26 bytes) or the block is empty.
    pub fn new(id: u8, vars: Vec<LogVar>) -> Result<LogBlock> {
        if vars.is_empty() {
            return Err(ProtocolError::Truncated { what: "log block variables", expected: 1, got: 0 });
        }
        check_max("log block payload", MAX_BLOCK_PAYLOAD, vars.iter().map(|v| v.ty.size()).sum())?;
        Ok(LogBlock { id, vars })
    }

    /// Block id.
    pub fn id(&self) -> u8 {
        self.id
    }

    /// Variables in order.
    pub fn vars(&self) -> &[LogVar] {
        &self.vars
    }

    /// CREATE_BLOCK_V2 followed by APPEND_BLOCK_V2 for variables beyond 9.
    pub fn create_requests(&self) -> Vec<LogControl> {
        self.vars
            .chunks(MAX_VARS_PER_PACKET)
            .enumerate()
            .map(|(i, c)| {
                if i == 0 {
                    LogControl::CreateBlock { block: self.id, vars: c.to_vec() }
                } else {
                    LogControl::AppendBlock { block: self.id, vars: c.to_vec() }
                }
            })
            .collect()
    }

    /// Decodes the values of a data packet of this block, in variable order.
    pub fn decode_values(&self, data: &LogData) -> Result<Vec<LogValue>> {
        if data.block != self.id {
            return Err(ProtocolError::UnexpectedByte { what: "log data block id", offset: 0, found: data.block });
        }
        let mut r = Reader::new("log data values", &data.values);
        let v = self.vars.iter().map(|var| LogValue::read(var.ty, &mut r)).collect::<Result<Vec<_>>>()?;
        r.finish()?;
        Ok(v)
    }

    /// Device side: encodes values (in variable order) into a data packet.
    pub fn encode_values(&self, timestamp_ms: u32, values: &[LogValue]) -> Result<LogData> {
        if values.len() != self.vars.len() {
            return Err(ProtocolError::OutOfRange {
                what: "log value count",
                value: values.len() as u64,
                min: self.vars.len() as u64,
                max: self.vars.len() as u64,
            });
        }
        let mut out = Vec::new();
        for (var, val) in self.vars.iter().zip(values) {
            if var.ty != val.log_type() {
                return Err(ProtocolError::TypeMismatch {
                    what: "log value",
                    expected: "block variable type",
                    got: "other",
                });
            }
            out.extend(val.to_le_bytes());
        }
        Ok(LogData { block: self.id, timestamp_ms: timestamp_ms & 0x00FF_FFFF, values: out })
    }
}

/// The Lighthouse status view (log group `lighthouse`, see
/// [`crate::lighthouse::STATUS_LOG_VARS`] for the variable order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct LighthouseStatus {
    /// Slots supported.
    pub bs_available: BsBitmap,
    /// Sweeps received in the last window.
    pub bs_receive: BsBitmap,
    /// Used by the estimator.
    pub bs_active: BsBitmap,
    /// Valid calibration.
    pub bs_cal_val: BsBitmap,
    /// Valid geometry.
    pub bs_geo_val: BsBitmap,
    /// Calibration confirmed over the air since boot.
    pub bs_cal_con: BsBitmap,
    /// Calibration differs from the stored one.
    pub bs_cal_ud: BsBitmap,
    /// 0 not receiving, 1 missing calibration/geometry, 2 feeding the estimator.
    pub status: u8,
}

impl LighthouseStatus {
    /// From the 8 values of a block built in `STATUS_LOG_VARS` order.
    pub fn from_values(v: &[LogValue]) -> Result<LighthouseStatus> {
        let get = |i: usize| -> Result<u16> {
            v.get(i).and_then(LogValue::as_u16).ok_or(ProtocolError::TypeMismatch {
                what: "lighthouse status value",
                expected: "unsigned integer",
                got: "missing or other",
            })
        };
        Ok(LighthouseStatus {
            bs_available: BsBitmap(get(0)?),
            bs_receive: BsBitmap(get(1)?),
            bs_active: BsBitmap(get(2)?),
            bs_cal_val: BsBitmap(get(3)?),
            bs_geo_val: BsBitmap(get(4)?),
            bs_cal_con: BsBitmap(get(5)?),
            bs_cal_ud: BsBitmap(get(6)?),
            status: u8::try_from(get(7)?).unwrap_or(u8::MAX),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_type_codes_map_to_the_param_type_of_the_same_c_type() {
        use crate::param::ParamType as P;
        let want =
            [(1, P::U8), (2, P::U16), (3, P::U32), (4, P::I8), (5, P::I16), (6, P::I32), (7, P::F32), (8, P::F16)];
        for (code, param) in want {
            let t = LogType::from_code(code).unwrap();
            assert_eq!(P::from(t), param, "log code {code}");
            assert_eq!(t.size(), param.size());
        }
        assert!(LogType::from_code(0).is_err() && LogType::from_code(9).is_err());
        // The TOC type byte's flags do not change the value type.
        assert_eq!(LogItemType::from_byte(0x68).unwrap().value_type, LogType::F16);
    }

    #[test]
    fn start_request_follows_the_protocol_version() {
        use crate::crtp::ProtocolVersion;
        use std::time::Duration;
        let p = |c: LogControl| c.encode().unwrap();
        // 2023.11 (protocol 7) only knows 0x03 with the period in 10 ms units.
        assert_eq!(p(LogControl::start(4, Duration::from_millis(100), ProtocolVersion(7))), vec![0x03, 4, 10]);
        assert_eq!(p(LogControl::start(4, Duration::from_millis(25), ProtocolVersion(7))), vec![0x03, 4, 3]);
        assert_eq!(p(LogControl::start(4, Duration::from_secs(10), ProtocolVersion(7))), vec![0x03, 4, 255]);
        assert_eq!(p(LogControl::start(4, Duration::from_millis(1), ProtocolVersion(7))), vec![0x03, 4, 1]);
        // 2024.10 (protocol 8) and later: 0x08 with u16 ms.
        assert_eq!(p(LogControl::start(4, Duration::from_millis(25), ProtocolVersion(8))), vec![0x08, 4, 25, 0]);
        assert_eq!(LogControl::decode(&[0x03, 4, 10]).unwrap(), LogControl::StartBlockV1 { block: 4, period_10ms: 10 });
        assert!(LogControlReply { command: 0x03, block: 4, result: 0 }
            .answers(&LogControl::StartBlockV1 { block: 4, period_10ms: 10 }));
    }
    use crate::lighthouse::STATUS_LOG_VARS;

    #[test]
    fn toc_vectors() {
        let info = [0x03, 0x10, 0x00, 0x78, 0x56, 0x34, 0x12, 16, 128];
        let r = LogTocReply::decode(&info).unwrap();
        assert_eq!(r, LogTocReply::Info(LogTocInfo { count: 16, crc: 0x1234_5678, max_blocks: 16, max_ops: 128 }));
        assert_eq!(r.encode().unwrap(), info.to_vec());
        let mut it = vec![0x02, 0x07, 0x00, 0x22];
        it.extend(b"lighthouse\0bsGeoVal\0");
        let LogTocReply::Item(item) = LogTocReply::decode(&it).unwrap() else { panic!() };
        assert_eq!((item.id, item.item_type.value_type, item.item_type.core), (7, LogType::U16, true));
        assert_eq!(item.var(), LogVar { id: 7, ty: LogType::U16 });
        assert_eq!(LogTocReply::Item(item).encode().unwrap(), it);
        assert_eq!(LogTocReply::decode(&[0x02]).unwrap(), LogTocReply::ItemOutOfRange);
        assert!(LogTocReply::decode(&[0x02, 0x07, 0x00, 0x0F, b'a', 0, b'b', 0]).is_err());
        assert!(LogTocReply::decode(&info[..8]).is_err());
    }

    #[test]
    fn toc_download_and_cache() {
        let item = |id: u16, n: &str| LogTocItem {
            id,
            item_type: LogItemType::from_byte(0x22).unwrap(),
            group: "lighthouse".into(),
            name: n.into(),
        };
        let mut d = LogTocDownload::new();
        let info = LogTocInfo { count: 2, crc: 0xAABB_CCDD, max_blocks: 16, max_ops: 128 };
        use crate::param::{TocInfo, TocStep};
        assert_eq!(d.on_reply(&LogTocReply::Item(item(0, "x"))).unwrap(), TocStep::NotMine);
        assert_eq!(
            d.on_reply(&LogTocReply::Info(info)).unwrap(),
            TocStep::Info(TocInfo { count: 2, crc: 0xAABB_CCDD })
        );
        assert_eq!(d.info(), Some(info));
        assert_eq!(
            d.on_reply(&LogTocReply::Item(item(0, "bsGeoVal"))).unwrap(),
            TocStep::Continue { done: 1, total: 2 }
        );
        assert_eq!(d.on_reply(&LogTocReply::Item(item(1, "bsCalVal"))).unwrap(), TocStep::Done);
        assert_eq!(d.request(), None);
        let toc = d.into_toc().unwrap();
        assert_eq!(toc.find("lighthouse", "bsCalVal").unwrap().var(), LogVar { id: 1, ty: LogType::U16 });
        let bytes = toc.to_cache_bytes();
        assert_eq!(&bytes[..9], &[1, 0xDD, 0xCC, 0xBB, 0xAA, 2, 0, 16, 128]);
        assert_eq!(LogToc::from_cache_bytes(&bytes).unwrap(), toc);
        assert!(LogToc::from_cache_bytes(&bytes[..bytes.len() - 2]).is_err());
        let mut e = LogTocDownload::new();
        e.on_reply(&LogTocReply::Info(info)).unwrap();
        assert!(e.on_reply(&LogTocReply::ItemOutOfRange).is_err());
        assert!(LogToc::new(info, vec![item(1, "a"), item(1, "b")]).is_err());
    }

    #[test]
    fn control_vectors() {
        let vars = vec![LogVar { id: 0x0102, ty: LogType::U16 }, LogVar { id: 3, ty: LogType::F32 }];
        let cases = vec![
            (LogControl::Reset, vec![0x05]),
            (
                LogControl::CreateBlock { block: 1, vars: vars.clone() },
                vec![0x06, 1, 0x02, 0x02, 0x01, 0x07, 0x03, 0x00],
            ),
            (LogControl::AppendBlock { block: 1, vars: vars[..1].to_vec() }, vec![0x07, 1, 0x02, 0x02, 0x01]),
            (LogControl::StartBlock { block: 1, period_ms: 200 }, vec![0x08, 1, 200, 0]),
            (LogControl::StartBlockV1 { block: 1, period_10ms: 10 }, vec![0x03, 1, 10]),
            (LogControl::StopBlock { block: 1 }, vec![0x04, 1]),
            (LogControl::DeleteBlock { block: 1 }, vec![0x02, 1]),
        ];
        for (c, b) in cases {
            assert_eq!(c.encode().unwrap(), b, "{c:?}");
            assert_eq!(c.to_packet().unwrap().to_bytes()[0], 0x51);
            assert_eq!(LogControl::decode(&b).unwrap(), c);
        }
        assert!(LogControl::CreateBlock { block: 1, vars: vec![] }.encode().is_err());
        assert!(LogControl::CreateBlock { block: 1, vars: vec![vars[0]; 10] }.encode().is_err());
        assert!(LogControl::decode(&[0x06, 1]).is_err());
        assert!(LogControl::decode(&[0x06, 1, 0x02, 0x01]).is_err());
        assert!(LogControl::decode(&[0x01, 1]).is_err());
        let rep = LogControlReply::decode(&[0x06, 1, 0]).unwrap();
        assert!(rep.answers(&LogControl::CreateBlock { block: 1, vars }));
        assert!(!rep.answers(&LogControl::StartBlock { block: 1, period_ms: 1 }));
        assert!(LogControlReply { command: 5, block: 0, result: 0 }.answers(&LogControl::Reset));
        assert_eq!(rep.to_packet().to_bytes(), vec![0x51, 0x06, 1, 0]);
        assert!(LogControlReply::decode(&[0x06, 1]).is_err());
    }

    #[test]
    fn block_limits_and_split() {
        assert!(LogBlock::new(0, vec![]).is_err());
        assert!(LogBlock::new(0, vec![LogVar { id: 0, ty: LogType::U16 }; 13]).is_ok()); // 26 bytes
        assert!(LogBlock::new(0, vec![LogVar { id: 0, ty: LogType::U16 }; 14]).is_err());
        let b = LogBlock::new(2, vec![LogVar { id: 0, ty: LogType::U8 }; 12]).unwrap();
        let reqs = b.create_requests();
        assert_eq!(reqs.len(), 2);
        assert!(matches!(&reqs[0], LogControl::CreateBlock { vars, .. } if vars.len() == 9));
        assert!(matches!(&reqs[1], LogControl::AppendBlock { vars, .. } if vars.len() == 3));
    }

    #[test]
    fn lighthouse_status_block() {
        // the 15-byte status block: 7 u16 bitmaps + u8 status
        let vars: Vec<LogVar> = STATUS_LOG_VARS
            .iter()
            .enumerate()
            .map(|(i, &(_, _, t))| LogVar { id: i as u16 + 10, ty: LogType::from_code(t).unwrap() })
            .collect();
        let block = LogBlock::new(0, vars).unwrap();
        let wire = [
            0x00, 0x34, 0x12, 0x00, // block 0, t = 0x001234 ms
            0x0F, 0x00, 0x03, 0x00, 0x01, 0x00, 0x03, 0x00, 0x01, 0x00, 0x00, 0x00, 0x02, 0x00, 0x02,
        ];
        let d = LogData::decode(&wire).unwrap();
        assert_eq!(d.timestamp_ms, 0x1234);
        assert_eq!(d.values.len(), 15);
        let values = block.decode_values(&d).unwrap();
        let s = LighthouseStatus::from_values(&values).unwrap();
        assert_eq!(s.bs_available, BsBitmap(0x0F));
        assert_eq!(s.bs_receive, BsBitmap(0x03));
        assert_eq!(s.bs_geo_val, BsBitmap(0x01));
        assert_eq!(s.bs_cal_ud, BsBitmap(0x02));
        assert_eq!(s.status, 2);
        assert_eq!(block.encode_values(0x1234, &values).unwrap().encode(), wire.to_vec());
        let mut short = d.clone();
        short.values.pop();
        assert!(block.decode_values(&short).is_err());
        assert!(block.decode_values(&LogData { block: 1, ..d }).is_err());
        assert!(LighthouseStatus::from_values(&values[..7]).is_err());
    }

    #[test]
    fn gyro_and_data_round_trip() {
        let block =
            LogBlock::new(3, vec![LogVar { id: 42, ty: LogType::F32 }, LogVar { id: 43, ty: LogType::F16 }]).unwrap();
        let d = block.encode_values(0x0100_0001, &[LogValue::F32(-12.5), LogValue::F16(0.5)]).unwrap();
        assert_eq!(d.encode(), vec![3, 0x01, 0x00, 0x00, 0x00, 0x00, 0x48, 0xC1, 0x00, 0x38]);
        let back = LogData::decode(&d.encode()).unwrap();
        assert_eq!(block.decode_values(&back).unwrap(), vec![LogValue::F32(-12.5), LogValue::F16(0.5)]);
        assert!(block.encode_values(0, &[LogValue::F32(1.0)]).is_err());
        assert!(block.encode_values(0, &[LogValue::U8(1), LogValue::F16(0.5)]).is_err());
        assert!(LogData::decode(&[3, 0, 0]).is_err());
    }
}
