//! Param and log TOCs: download (pipelined GET_ITEM_V2 requests through the protocol
//! crate's `param::TocRequest` / `TocReply` and `log::LogTocReply`) and a cache keyed by
//! the firmware's TOC CRC.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use futures::StreamExt;
use lhgeo_crazyflie_protocol::crtp::Port;
use lhgeo_crazyflie_protocol::log::{LogItemType, LogTocReply};
use lhgeo_crazyflie_protocol::param::{ParamItemType, TocReply, TocRequest};

use super::{Crazyflie, Progress};
use crate::error::ClientError;
use crate::proto::ValueType;

/// One entry of a TOC.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TocItem {
    /// Id on this firmware build.
    pub id: u16,
    /// Raw type byte (flags included).
    pub type_byte: u8,
    /// Decoded value type.
    pub value_type: ValueType,
}

impl TocItem {
    /// Read-only param? (Only meaningful in the param TOC: the log TOC's bit 6 means "by
    /// function".)
    pub fn read_only(&self) -> bool {
        ParamItemType::from_byte(self.type_byte).is_ok_and(|t| t.read_only)
    }
}

/// The value type a TOC type byte says, decoded by the protocol crate's param or log TOC
/// codec; `None` for a byte that codec refuses.
fn value_type(type_byte: u8, log: bool) -> Option<ValueType> {
    if log {
        LogItemType::from_byte(type_byte).ok().map(|t| t.value_type.into())
    } else {
        ParamItemType::from_byte(type_byte).ok().map(|t| t.value_type)
    }
}

/// A param or log TOC, keyed by `group.name`.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Toc {
    /// CRC reported by the firmware.
    pub crc: u32,
    /// Items by `group.name` (sorted).
    pub items: BTreeMap<String, TocItem>,
}

/// Format version of [`Toc::to_cache_bytes`]; part of the cache key.
pub const TOC_CACHE_VERSION: u8 = 1;

impl Toc {
    /// Look an item up by `group.name`.
    pub fn get(&self, name: &str) -> Option<&TocItem> {
        self.items.get(name)
    }
    /// Serialise for a [`TocCache`]: `[version, crc:u32, count:u16, (id:u16, type, "group.name"\0)…]`.
    pub fn to_cache_bytes(&self) -> Vec<u8> {
        let mut v = vec![TOC_CACHE_VERSION];
        v.extend_from_slice(&self.crc.to_le_bytes());
        v.extend_from_slice(&(self.items.len() as u16).to_le_bytes());
        for (name, it) in &self.items {
            v.extend_from_slice(&it.id.to_le_bytes());
            v.push(it.type_byte);
            v.extend_from_slice(name.as_bytes());
            v.push(0);
        }
        v
    }
    /// Parse [`Toc::to_cache_bytes`]; `None` if malformed or another version.
    pub fn from_cache_bytes(b: &[u8], log: bool) -> Option<Toc> {
        if *b.first()? != TOC_CACHE_VERSION {
            return None;
        }
        let crc = u32::from_le_bytes(b.get(1..5)?.try_into().ok()?);
        let n = u16::from_le_bytes(b.get(5..7)?.try_into().ok()?);
        let mut rest = b.get(7..)?;
        let mut items = BTreeMap::new();
        for _ in 0..n {
            let id = u16::from_le_bytes(rest.get(0..2)?.try_into().ok()?);
            let type_byte = *rest.get(2)?;
            let end = rest.get(3..)?.iter().position(|&c| c == 0)? + 3;
            let name = std::str::from_utf8(&rest[3..end]).ok()?.to_string();
            let value_type = value_type(type_byte, log)?;
            items.insert(name, TocItem { id, type_byte, value_type });
            rest = rest.get(end + 1..)?;
        }
        Some(Toc { crc, items })
    }
}

/// Which TOC a cache entry is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum TocKind {
    /// Param TOC.
    Param,
    /// Log TOC.
    Log,
}

/// Cache key: kind + firmware CRC + [`TOC_CACHE_VERSION`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct TocKey {
    /// Which TOC.
    pub kind: TocKind,
    /// TOC CRC.
    pub crc: u32,
}

impl TocKey {
    /// A stable string form, e.g. for localStorage: `lhgeo-toc-v1-param-1A2B3C4D`.
    pub fn storage_key(&self) -> String {
        let k = match self.kind {
            TocKind::Param => "param",
            TocKind::Log => "log",
        };
        format!("lhgeo-toc-v{TOC_CACHE_VERSION}-{k}-{:08X}", self.crc)
    }
}

/// A TOC cache (the app implements it with localStorage).
pub trait TocCache {
    /// Cached bytes for `key`.
    fn get(&self, key: &TocKey) -> Option<Vec<u8>>;
    /// Store bytes for `key`.
    fn put(&self, key: &TocKey, bytes: &[u8]);
}

/// No caching.
pub struct NoTocCache;
impl TocCache for NoTocCache {
    fn get(&self, _: &TocKey) -> Option<Vec<u8>> {
        None
    }
    fn put(&self, _: &TocKey, _: &[u8]) {}
}

/// An in-memory cache (tests, native CLI).
#[derive(Default)]
pub struct MemoryTocCache {
    /// Entries by [`TocKey::storage_key`].
    pub entries: RefCell<BTreeMap<String, Vec<u8>>>,
}
impl TocCache for MemoryTocCache {
    fn get(&self, key: &TocKey) -> Option<Vec<u8>> {
        self.entries.borrow().get(&key.storage_key()).cloned()
    }
    fn put(&self, key: &TocKey, bytes: &[u8]) {
        self.entries.borrow_mut().insert(key.storage_key(), bytes.to_vec());
    }
}

/// What a TOC reply says, for either TOC.
enum Reply {
    Info { count: u16, crc: u32 },
    Item { name: String, type_byte: u8, value_type: ValueType },
}

fn decode_reply(kind: TocKind, data: &[u8]) -> Result<Reply, ClientError> {
    let malformed = |error| ClientError::Malformed { what: "TOC reply", error };
    match kind {
        TocKind::Param => match TocReply::decode(data).map_err(malformed)? {
            TocReply::Info(i) => Ok(Reply::Info { count: i.count, crc: i.crc }),
            TocReply::Item(it) => Ok(Reply::Item {
                name: format!("{}.{}", it.group, it.name),
                type_byte: it.item_type.to_byte(),
                value_type: it.item_type.value_type,
            }),
            TocReply::ItemOutOfRange => Err(ClientError::UnexpectedReply("TOC item out of range")),
        },
        TocKind::Log => match LogTocReply::decode(data).map_err(malformed)? {
            LogTocReply::Info(i) => Ok(Reply::Info { count: i.count, crc: i.crc }),
            LogTocReply::Item(it) => Ok(Reply::Item {
                name: format!("{}.{}", it.group, it.name),
                type_byte: it.item_type.to_byte(),
                value_type: it.item_type.value_type.into(),
            }),
            LogTocReply::ItemOutOfRange => Err(ClientError::UnexpectedReply("TOC item out of range")),
        },
    }
}

impl Crazyflie {
    async fn fetch_toc(
        &self,
        kind: TocKind,
        cache: &dyn TocCache,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Toc, ClientError> {
        let port = match kind {
            TocKind::Param => Port::PARAM,
            TocKind::Log => Port::LOG,
        };
        let Reply::Info { count, crc } =
            decode_reply(kind, self.req(TocRequest::GetInfo.to_packet_on(port), 1).await?.data())?
        else {
            return Err(ClientError::UnexpectedReply("TOC info"));
        };
        let key = TocKey { kind, crc };
        if let Some(toc) = cache.get(&key).and_then(|b| Toc::from_cache_bytes(&b, kind == TocKind::Log)) {
            if toc.items.len() == count as usize {
                progress(Progress { done: count as usize, total: count as usize, cached: true });
                return Ok(toc);
            }
        }
        let mut toc = Toc { crc, items: BTreeMap::new() };
        progress(Progress { done: 0, total: count as usize, cached: false });
        // Pipelined: up to `toc_window` GET_ITEMs in flight (replies carry the id), results in id order.
        let mut replies = futures::stream::iter(0..count)
            .map(|id| async move { (id, self.req(TocRequest::GetItem(id).to_packet_on(port), 3).await) })
            .buffered(self.opts.toc_window.max(1));
        while let Some((id, r)) = replies.next().await {
            let Reply::Item { name, type_byte, value_type } = decode_reply(kind, r?.data())? else {
                return Err(ClientError::UnexpectedReply("TOC item"));
            };
            toc.items.insert(name, TocItem { id, type_byte, value_type });
            progress(Progress { done: id as usize + 1, total: count as usize, cached: false });
        }
        cache.put(&key, &toc.to_cache_bytes());
        Ok(toc)
    }

    /// The param TOC (downloaded once per connection, cached by CRC).
    pub async fn param_toc(
        &self,
        cache: &dyn TocCache,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Rc<Toc>, ClientError> {
        if let Some(t) = self.param_toc.borrow().clone() {
            return Ok(t);
        }
        let t = Rc::new(self.fetch_toc(TocKind::Param, cache, progress).await?);
        *self.param_toc.borrow_mut() = Some(t.clone());
        Ok(t)
    }

    /// The log TOC (cached by CRC).
    pub async fn log_toc(
        &self,
        cache: &dyn TocCache,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Rc<Toc>, ClientError> {
        if let Some(t) = self.log_toc.borrow().clone() {
            return Ok(t);
        }
        let t = Rc::new(self.fetch_toc(TocKind::Log, cache, progress).await?);
        *self.log_toc.borrow_mut() = Some(t.clone());
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toc_cache_format_is_stable() {
        let mut toc = Toc { crc: 0x1234_5678, items: BTreeMap::new() };
        toc.items.insert("a.b".into(), TocItem { id: 1, type_byte: 0x48, value_type: ValueType::U8 });
        let b = toc.to_cache_bytes();
        assert_eq!(b, vec![1, 0x78, 0x56, 0x34, 0x12, 1, 0, 1, 0, 0x48, b'a', b'.', b'b', 0]);
        assert_eq!(Toc::from_cache_bytes(&b, false), Some(toc));
        assert_eq!(TocKey { kind: TocKind::Param, crc: 0xAB }.storage_key(), "lhgeo-toc-v1-param-000000AB");
    }
}
