//! Layers 4–5: the Crazyflie client — CRTP dispatch by port/channel with
//! reply matching by prefix, and the param, log, memory and Lighthouse
//! subsystems. Every method takes `&self` (single-threaded; share with `Rc`).
//!
//! ```text
//! let parts = connection::open(&uri, transport, clock.clone(), LinkOptions::default()).await?;
//! let (cf, driver) = Crazyflie::new(parts, clock);
//! spawn_local(driver);                       // or select/join it in a test
//! cf.init().await?;                          // protocol version gate
//! let toc = cf.param_toc(&mut |p| ui(p)).await?;
//! ```

use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::rc::Rc;
use std::time::Duration;

use futures::channel::mpsc::{unbounded, UnboundedSender};
use futures::channel::oneshot;
use futures::future::LocalBoxFuture;
use futures::stream::LocalBoxStream;
use futures::{FutureExt, StreamExt};
use lhgeo_crazyflie_protocol::crtp::platform::{self, VersionCommand, VersionReply};
use lhgeo_crazyflie_protocol::crtp::CrtpPacket;
pub use lhgeo_crazyflie_protocol::crtp::{Feature, ProtocolVersion};
use lhgeo_crazyflie_protocol::localization::{LocPacketType, MatchedAngleStreamPacket};
use lhgeo_crazyflie_protocol::log::{LogBlock, LogControl, LogControlReply, LogData, LogType, LogVar};
use lhgeo_geometry::SystemType;

use crate::clock::{timeout, SharedClock};
use crate::connection::{Connection, LinkParts, LinkStats, LinkStatus};
use crate::error::{ClientError, LinkError};
use crate::plan::{GeometryWritePlan, PlanError};
use crate::proto::{
    self, loc, param_flags, parse_toc_item, port, AnglePacket, CalibrationRecord, GeometryRecord, Packet, Value,
    ValueExt, ValueType, ValueTypeExt, LH_CALIB_BASE, LH_CALIB_SIZE, LH_GEO_SIZE, LH_PAGE, MEM_MAX_READ,
    MEM_TYPE_LIGHTHOUSE, MEM_WRITE_CHUNK,
};

/// Lowest supported CRTP protocol version (TOC v2 needs ≥ 4); newer ones are accepted.
pub use lhgeo_crazyflie_protocol::crtp::MIN_PROTOCOL_VERSION;

/// Request timing.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClientOptions {
    /// Wait for one reply.
    pub request_timeout: Duration,
    /// Attempts for idempotent requests.
    pub attempts: u32,
    /// Wait for the persist reply (flash writes can be slow).
    pub persist_timeout: Duration,
    /// How long to wait for a new `lighthouse.systemType` to be applied (it needs base-station
    /// light) before reporting it pending.
    pub system_type_settle: Duration,
    /// TOC items requested ahead (1 = strictly one at a time, as cflib).
    pub toc_window: usize,
    /// Matched stream: fewest base stations in a group (`locSrv.minBsLhMtchStm`; firmware
    /// default 2); also the least an incomplete group must have to be yielded.
    pub matched_min_bs: u8,
    /// Matched stream: group window, ms (`locSrv.maxTimeLhMtchStm`; firmware default 25).
    pub matched_max_time_ms: u8,
}

impl Default for ClientOptions {
    fn default() -> Self {
        ClientOptions {
            request_timeout: Duration::from_millis(500),
            attempts: 4,
            persist_timeout: Duration::from_secs(5),
            system_type_settle: Duration::from_millis(1000),
            toc_window: 4,
            matched_min_bs: 2,
            matched_max_time_ms: 25,
        }
    }
}

struct Waiter {
    port: u8,
    channel: u8,
    prefix: Vec<u8>,
    tx: Option<oneshot::Sender<Packet>>,
}

struct Subscriber {
    port: u8,
    channel: u8,
    first: Option<u8>,
    tx: UnboundedSender<Packet>,
}

#[derive(Default)]
struct Dispatch {
    waiters: Vec<Waiter>,
    subscribers: Vec<Subscriber>,
    closed: bool,
}

impl Dispatch {
    fn deliver(&mut self, p: Packet) {
        if let Some(i) = self
            .waiters
            .iter()
            .position(|w| w.port == p.port && w.channel == p.channel && p.data.starts_with(&w.prefix))
        {
            let mut w = self.waiters.remove(i);
            if let Some(tx) = w.tx.take() {
                let _ = tx.send(p);
            }
            return;
        }
        self.subscribers.retain(|s| !s.tx.is_closed());
        for s in &self.subscribers {
            if s.port == p.port && s.channel == p.channel && s.first.is_none_or(|f| p.data.first() == Some(&f)) {
                let _ = s.tx.unbounded_send(p.clone());
            }
        }
    }
}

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
    /// Read-only param?
    pub fn read_only(&self) -> bool {
        self.type_byte & param_flags::READ_ONLY != 0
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
            let value_type =
                if log { ValueType::from_log_code(type_byte)? } else { ValueType::from_param_code(type_byte)? };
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

/// Progress of a long operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    /// Units done.
    pub done: usize,
    /// Units in total.
    pub total: usize,
    /// Served from the cache.
    pub cached: bool,
}

/// A memory of the Crazyflie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryInfo {
    /// Id for read/write.
    pub id: u8,
    /// Type code.
    pub mem_type: u8,
    /// Size in bytes.
    pub size: u32,
}

/// A decoded angle-stream packet with its receive time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleSample {
    /// Clock time when the packet arrived.
    pub time: Duration,
    /// The packet.
    pub packet: AnglePacket,
}

/// Mean sensor angles of one base station over a window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleAverage {
    /// Mean LH1 angles of the four sensors.
    pub vectors: lhgeo_geometry::BsVectors,
    /// Packets averaged.
    pub packets: u32,
}

/// One matched-stream group: simultaneous angles of several base stations.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchedGroup {
    /// Clock time the group completed.
    pub time: Duration,
    /// Firmware group id (wraps mod 16).
    pub group_id: u8,
    /// Angles by base-station slot.
    pub angles: BTreeMap<u8, AnglePacket>,
}

impl MatchedGroup {
    /// As the geometry crate's per-base-station sensor angles (a sample's `angles`).
    pub fn to_vectors(&self) -> BTreeMap<lhgeo_geometry::BsId, lhgeo_geometry::BsVectors> {
        self.angles.iter().map(|(&k, p)| (k, p.to_vectors())).collect()
    }
}

/// A param the firmware changed itself.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamUpdate {
    /// `group.name`.
    pub name: String,
    /// New value.
    pub value: Value,
}

/// One data packet of a [`Crazyflie::log_stream`] block.
#[derive(Clone, Debug, PartialEq)]
pub struct LogRecord {
    /// Clock time of arrival.
    pub time: Duration,
    /// Firmware timestamp, ms (24 bits, wraps after about 4.7 h).
    pub timestamp_ms: u32,
    /// The variables' values, in the order asked for.
    pub values: Vec<f64>,
}

/// Deletes its log block when the stream that owns it is dropped, so finished streams do not
/// use up the firmware's 16 blocks (crazyflie-firmware log.c `LOG_MAX_BLOCKS`).
struct LogBlockGuard {
    conn: Connection,
    block: u8,
}

impl Drop for LogBlockGuard {
    fn drop(&mut self) {
        if let Ok(p) = (LogControl::DeleteBlock { block: self.block }).to_packet() {
            // Best effort: if the link is gone, so is the need.
            let _ = self.conn.send(Packet::from(p));
        }
    }
}

/// How often [`Crazyflie::set_system_type`] looks whether the switch was applied.
const SYSTEM_TYPE_POLL: Duration = Duration::from_millis(100);

// Firmware errno values in log-control replies (newlib errno.h).
const E2BIG: u8 = 7;
const ENOEXEC: u8 = 8;
const EEXIST: u8 = 17;

/// Lighthouse status bitmaps (bit i = slot i), from a log block.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BsStatus {
    /// Clock time of arrival.
    pub time: Duration,
    /// Firmware timestamp, ms.
    pub timestamp_ms: u32,
    /// Slots supported.
    pub available: u16,
    /// Base stations received.
    pub receive: u16,
    /// Used by the estimator.
    pub active: u16,
    /// Valid calibration.
    pub cal_valid: u16,
    /// Valid geometry.
    pub geo_valid: u16,
    /// Calibration confirmed over the air.
    pub cal_confirmed: u16,
    /// Calibration updated (differs from stored).
    pub cal_updated: u16,
    /// 0 not receiving, 1 missing data, 2 estimating.
    pub status: u8,
}

const STATUS_VARS: [&str; 8] = [
    "lighthouse.bsAvailable",
    "lighthouse.bsReceive",
    "lighthouse.bsActive",
    "lighthouse.bsCalVal",
    "lighthouse.bsGeoVal",
    "lighthouse.bsCalCon",
    "lighthouse.bsCalUd",
    "lighthouse.status",
];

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

/// Wire value of a system type.
pub fn system_type_value(t: SystemType) -> u8 {
    match t {
        SystemType::Lh1 => 1,
        SystemType::Lh2 => 2,
    }
}

/// The Crazyflie client.
pub struct Crazyflie {
    conn: Connection,
    clock: SharedClock,
    dispatch: Rc<RefCell<Dispatch>>,
    opts: ClientOptions,
    param_toc: RefCell<Option<Rc<Toc>>>,
    log_toc: RefCell<Option<Rc<Toc>>>,
    memories: RefCell<Option<Vec<MemoryInfo>>>,
    protocol_version: RefCell<Option<ProtocolVersion>>,
    pending_system_type: Cell<Option<u8>>,
    next_block: RefCell<u8>,
}

impl Crazyflie {
    /// Wrap an open link. Returns the client and the driver future (link +
    /// dispatcher) which must be run; it resolves with the reason the link ended.
    pub fn new(
        parts: LinkParts,
        clock: SharedClock,
        opts: ClientOptions,
    ) -> (Crazyflie, LocalBoxFuture<'static, LinkError>) {
        let dispatch = Rc::new(RefCell::new(Dispatch::default()));
        let d = dispatch.clone();
        let mut downlink = parts.downlink;
        let dispatch_loop = async move {
            while let Some(p) = downlink.next().await {
                d.borrow_mut().deliver(p);
            }
            let mut d = d.borrow_mut();
            d.closed = true;
            d.waiters.clear();
            d.subscribers.clear();
        };
        let link = parts.driver;
        let driver = async move { futures::join!(link, dispatch_loop).0 }.boxed_local();
        let cf = Crazyflie {
            conn: parts.connection,
            clock,
            dispatch,
            opts,
            param_toc: RefCell::new(None),
            log_toc: RefCell::new(None),
            memories: RefCell::new(None),
            protocol_version: RefCell::new(None),
            pending_system_type: Cell::new(None),
            next_block: RefCell::new(0),
        };
        (cf, driver)
    }

    /// Open `uri` over `transport` (radio: reset + safelink; USB: mode
    /// request) and wrap it; the driver future must then be run.
    pub async fn connect(
        uri: &crate::uri::LinkUri,
        transport: Rc<dyn crate::transport::UsbTransport>,
        clock: SharedClock,
        link: crate::connection::LinkOptions,
        opts: ClientOptions,
    ) -> Result<(Crazyflie, LocalBoxFuture<'static, LinkError>), LinkError> {
        let parts = crate::connection::open(uri, transport, clock.clone(), link).await?;
        Ok(Crazyflie::new(parts, clock, opts))
    }

    /// The link handle (stats, status, close).
    pub fn connection(&self) -> &Connection {
        &self.conn
    }

    /// Link counters.
    pub fn link_stats(&self) -> LinkStats {
        self.conn.stats()
    }

    fn link_error(&self) -> ClientError {
        match self.conn.status() {
            LinkStatus::Disconnected(e) => ClientError::Link(e),
            LinkStatus::Connected => ClientError::Link(LinkError::Closed),
        }
    }

    /// Send `data` on `port:channel` and wait for a reply starting with `prefix`,
    /// resending after each timeout (only for idempotent requests).
    pub async fn request(
        &self,
        port: u8,
        channel: u8,
        data: Vec<u8>,
        prefix: &[u8],
        wait: Duration,
        attempts: u32,
    ) -> Result<Packet, ClientError> {
        for _ in 0..attempts {
            let (tx, rx) = oneshot::channel();
            {
                let mut d = self.dispatch.borrow_mut();
                if d.closed {
                    return Err(self.link_error());
                }
                d.waiters.push(Waiter { port, channel, prefix: prefix.to_vec(), tx: Some(tx) });
            }
            self.conn.send(Packet::new(port, channel, data.clone()))?;
            match timeout(&*self.clock, wait, rx).await {
                Some(Ok(p)) => return Ok(p),
                Some(Err(_canceled)) => return Err(self.link_error()),
                None => self.dispatch.borrow_mut().waiters.retain(|w| w.tx.as_ref().is_some_and(|t| !t.is_canceled())),
            }
        }
        Err(ClientError::Timeout { port, channel, attempts })
    }

    async fn req(&self, port: u8, channel: u8, data: Vec<u8>, prefix_len: usize) -> Result<Packet, ClientError> {
        let prefix = data[..prefix_len.min(data.len())].to_vec();
        self.request(port, channel, data, &prefix, self.opts.request_timeout, self.opts.attempts).await
    }

    /// Subscribe to unsolicited packets on `port:channel` (optionally only those whose first byte is `first`).
    pub fn subscribe(
        &self,
        port: u8,
        channel: u8,
        first: Option<u8>,
    ) -> futures::channel::mpsc::UnboundedReceiver<Packet> {
        let (tx, rx) = unbounded();
        self.dispatch.borrow_mut().subscribers.push(Subscriber { port, channel, first, tx });
        rx
    }

    /// Ask the CRTP protocol version and check it (Appendix A.1 step 3). The version gates
    /// the features that came later ([`ProtocolVersion::supports`]); the client picks the
    /// message each firmware understands.
    pub async fn init(&self) -> Result<ProtocolVersion, ClientError> {
        let r = self.request_packet(VersionCommand::GetProtocolVersion.request(), 1).await?;
        let VersionReply::ProtocolVersion(v) =
            VersionReply::decode(&r.data).map_err(|_| ClientError::Malformed("protocol version"))?
        else {
            return Err(ClientError::Malformed("protocol version"));
        };
        if platform::check_protocol_version(v).is_err() {
            return Err(ClientError::ProtocolVersionNotSupported { min: MIN_PROTOCOL_VERSION, found: v });
        }
        *self.protocol_version.borrow_mut() = Some(ProtocolVersion(v));
        Ok(ProtocolVersion(v))
    }

    /// The protocol version, asking the Crazyflie if [`Crazyflie::init`] was not called yet.
    pub async fn protocol(&self) -> Result<ProtocolVersion, ClientError> {
        let known = *self.protocol_version.borrow();
        match known {
            Some(v) => Ok(v),
            None => self.init().await,
        }
    }

    /// `Err(Unsupported)` unless this firmware has `feature`.
    pub async fn require(&self, feature: Feature) -> Result<(), ClientError> {
        let v = self.protocol().await?;
        if v.supports(feature) {
            Ok(())
        } else {
            Err(ClientError::Unsupported { feature, found: v.get() })
        }
    }

    /// Send a codec-built packet, wait for the reply on the same port and channel that starts
    /// with the request's first `prefix_len` bytes (resent as configured).
    async fn request_packet(&self, p: CrtpPacket, prefix_len: usize) -> Result<Packet, ClientError> {
        let (port, channel) = (p.port().get(), p.channel().get());
        self.req(port, channel, p.into_data(), prefix_len).await
    }

    /// Firmware version string, e.g. "2026.08" (platform 13:1 `[0x01]`).
    pub async fn firmware_version(&self) -> Result<String, ClientError> {
        let r = self.req(port::PLATFORM, 1, vec![0x01], 1).await?;
        Ok(String::from_utf8_lossy(r.data.get(1..).unwrap_or_default()).trim_end_matches('\0').to_string())
    }

    /// Device type string, e.g. "CF21", "C21B" (platform 13:1 `[0x02]`).
    pub async fn device_type(&self) -> Result<String, ClientError> {
        let r = self.req(port::PLATFORM, 1, vec![0x02], 1).await?;
        Ok(String::from_utf8_lossy(r.data.get(1..).unwrap_or_default()).trim_end_matches('\0').to_string())
    }

    // ------------------------------------------------------------ TOCs ---

    async fn fetch_toc(
        &self,
        kind: TocKind,
        cache: &dyn TocCache,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Toc, ClientError> {
        let (p, log) = match kind {
            TocKind::Param => (port::PARAM, false),
            TocKind::Log => (port::LOG, true),
        };
        let info = self.req(p, 0, vec![0x03], 1).await?;
        let count = u16::from_le_bytes(
            info.data.get(1..3).and_then(|b| b.try_into().ok()).ok_or(ClientError::Malformed("TOC info"))?,
        );
        let crc = u32::from_le_bytes(
            info.data.get(3..7).and_then(|b| b.try_into().ok()).ok_or(ClientError::Malformed("TOC info"))?,
        );
        let key = TocKey { kind, crc };
        if let Some(toc) = cache.get(&key).and_then(|b| Toc::from_cache_bytes(&b, log)) {
            if toc.items.len() == count as usize {
                progress(Progress { done: count as usize, total: count as usize, cached: true });
                return Ok(toc);
            }
        }
        let mut toc = Toc { crc, items: BTreeMap::new() };
        progress(Progress { done: 0, total: count as usize, cached: false });
        // Pipelined: up to `toc_window` GET_ITEMs in flight (replies carry the id), results in id order.
        let mut replies = futures::stream::iter(0..count)
            .map(|id| {
                let mut req = vec![0x02];
                req.extend_from_slice(&id.to_le_bytes());
                async move { (id, self.req(p, 0, req, 3).await) }
            })
            .buffered(self.opts.toc_window.max(1));
        while let Some((id, r)) = replies.next().await {
            let r = r?;
            let (type_byte, group, name) =
                r.data.get(3..).and_then(parse_toc_item).ok_or(ClientError::Malformed("TOC item"))?;
            let value_type =
                if log { ValueType::from_log_code(type_byte) } else { ValueType::from_param_code(type_byte) }
                    .ok_or(ClientError::Malformed("TOC item type"))?;
            toc.items.insert(format!("{group}.{name}"), TocItem { id, type_byte, value_type });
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

    async fn param_item(&self, name: &str) -> Result<TocItem, ClientError> {
        let toc = self.param_toc(&NoTocCache, &mut |_| {}).await?;
        toc.get(name).cloned().ok_or_else(|| ClientError::NotFound(name.to_string()))
    }

    // ---------------------------------------------------------- params ---

    /// Read a param by `group.name`.
    pub async fn param_get(&self, name: &str) -> Result<Value, ClientError> {
        let it = self.param_item(name).await?;
        let r = self.req(port::PARAM, 1, it.id.to_le_bytes().to_vec(), 2).await?;
        match r.data.get(2) {
            Some(0) => Value::decode_prefix(it.value_type, &r.data[3..]).ok_or(ClientError::Malformed("param read")),
            Some(&e) => Err(ClientError::Device { op: "param read", errno: e }),
            None => Err(ClientError::Malformed("param read")),
        }
    }

    /// Write a param by `group.name` (value converted to the param's type), checking the echo.
    pub async fn param_set(&self, name: &str, value: Value) -> Result<(), ClientError> {
        let it = self.param_item(name).await?;
        if it.read_only() {
            return Err(ClientError::ReadOnly(name.to_string()));
        }
        let v = value.cast(it.value_type).to_le_bytes();
        let mut req = it.id.to_le_bytes().to_vec();
        req.extend_from_slice(&v);
        let r = self.req(port::PARAM, 2, req.clone(), 2).await?;
        if r.data == req {
            Ok(())
        } else if r.data.len() == 3 {
            Err(ClientError::Device { op: "param write", errno: r.data[2] })
        } else {
            Err(ClientError::Malformed("param write echo"))
        }
    }

    /// SET_BY_NAME (needs no TOC): `value`'s own type is sent.
    pub async fn param_set_by_name(&self, group: &str, name: &str, value: Value) -> Result<(), ClientError> {
        let mut prefix = vec![0x00];
        prefix.extend_from_slice(group.as_bytes());
        prefix.push(0);
        prefix.extend_from_slice(name.as_bytes());
        prefix.push(0);
        let mut req = prefix.clone();
        req.push(value.value_type().param_code());
        req.extend_from_slice(&value.to_le_bytes());
        let r = self.request(port::PARAM, 3, req, &prefix, self.opts.request_timeout, self.opts.attempts).await?;
        match r.data.get(prefix.len()) {
            Some(0) => Ok(()),
            Some(2) => Err(ClientError::NotFound(format!("{group}.{name}"))),
            Some(13) => Err(ClientError::ReadOnly(format!("{group}.{name}"))),
            Some(&e) => Err(ClientError::Device { op: "param set by name", errno: e }),
            None => Err(ClientError::Malformed("set by name")),
        }
    }

    // ---------------------------------------------------------- memory ---

    /// Enumerate memories (once per connection).
    pub async fn memories(&self) -> Result<Vec<MemoryInfo>, ClientError> {
        if let Some(m) = self.memories.borrow().clone() {
            return Ok(m);
        }
        let r = self.req(port::MEM, 0, vec![0x01], 1).await?;
        let n = *r.data.get(1).ok_or(ClientError::Malformed("mem count"))?;
        let mut v = Vec::new();
        for id in 0..n {
            let r = self.req(port::MEM, 0, vec![0x02, id], 2).await?;
            let t = *r.data.get(2).ok_or(ClientError::Malformed("mem info"))?;
            let size = u32::from_le_bytes(
                r.data.get(3..7).and_then(|b| b.try_into().ok()).ok_or(ClientError::Malformed("mem info"))?,
            );
            v.push(MemoryInfo { id, mem_type: t, size });
        }
        *self.memories.borrow_mut() = Some(v.clone());
        Ok(v)
    }

    async fn known_mem(&self, id: u8) -> Result<(), ClientError> {
        // Never send an id ≥ count: the firmware asserts (radio spec §5.1).
        if self.memories().await?.iter().any(|m| m.id == id) {
            Ok(())
        } else {
            Err(ClientError::NotFound(format!("memory {id}")))
        }
    }

    /// Read `len` bytes at `addr` in 24-byte chunks, in address order.
    pub async fn mem_read(
        &self,
        id: u8,
        addr: u32,
        len: usize,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Vec<u8>, ClientError> {
        self.known_mem(id).await?;
        let mut out = Vec::with_capacity(len);
        while out.len() < len {
            let a = addr + out.len() as u32;
            let n = (len - out.len()).min(MEM_MAX_READ);
            let mut req = vec![id];
            req.extend_from_slice(&a.to_le_bytes());
            req.push(n as u8);
            let r = self.req(port::MEM, 1, req, 5).await?;
            match r.data.get(5) {
                Some(0) => {
                    let d = r.data.get(6..6 + n).ok_or(ClientError::Malformed("mem read"))?;
                    out.extend_from_slice(d);
                }
                Some(&e) => return Err(ClientError::Device { op: "mem read", errno: e }),
                None => return Err(ClientError::Malformed("mem read")),
            }
            progress(Progress { done: out.len(), total: len, cached: false });
        }
        Ok(out)
    }

    /// Write `data` at `addr` in 24-byte chunks, in address order, each acknowledged.
    pub async fn mem_write(
        &self,
        id: u8,
        addr: u32,
        data: &[u8],
        progress: &mut dyn FnMut(Progress),
    ) -> Result<(), ClientError> {
        self.known_mem(id).await?;
        for (i, chunk) in data.chunks(MEM_WRITE_CHUNK).enumerate() {
            let a = addr + (i * MEM_WRITE_CHUNK) as u32;
            let mut req = vec![id];
            req.extend_from_slice(&a.to_le_bytes());
            req.extend_from_slice(chunk);
            let r = self.req(port::MEM, 2, req, 5).await?;
            match r.data.get(5) {
                Some(0) => {}
                Some(&e) => return Err(ClientError::Device { op: "mem write", errno: e }),
                None => return Err(ClientError::Malformed("mem write")),
            }
            progress(Progress { done: (i * MEM_WRITE_CHUNK + chunk.len()), total: data.len(), cached: false });
        }
        Ok(())
    }

    // ------------------------------------------------------ lighthouse ---

    /// The Lighthouse memory and its number of base-station slots N.
    pub async fn lighthouse_memory(&self) -> Result<(MemoryInfo, u8), ClientError> {
        let m = self
            .memories()
            .await?
            .into_iter()
            .find(|m| m.mem_type == MEM_TYPE_LIGHTHOUSE)
            .ok_or(ClientError::NoLighthouseDeck)?;
        let n = (m.size.saturating_sub(LH_CALIB_BASE) / LH_CALIB_SIZE as u32) as u8;
        Ok((m, n))
    }

    /// Geometry of every slot (valid or not), index = slot.
    pub async fn read_geometries(&self) -> Result<Vec<GeometryRecord>, ClientError> {
        let (m, n) = self.lighthouse_memory().await?;
        let mut v = Vec::new();
        for i in 0..n {
            let b = self.mem_read(m.id, i as u32 * LH_PAGE, LH_GEO_SIZE, &mut |_| {}).await?;
            v.push(proto::geometry_from_bytes(&b).ok_or(ClientError::Malformed("geometry record"))?);
        }
        Ok(v)
    }

    /// Calibration of every slot (valid or not), index = slot.
    pub async fn read_calibrations(&self) -> Result<Vec<CalibrationRecord>, ClientError> {
        let (m, n) = self.lighthouse_memory().await?;
        let mut v = Vec::new();
        for i in 0..n {
            let b = self.mem_read(m.id, LH_CALIB_BASE + i as u32 * LH_PAGE, LH_CALIB_SIZE, &mut |_| {}).await?;
            v.push(proto::calibration_from_bytes(&b).ok_or(ClientError::Malformed("calibration record"))?);
        }
        Ok(v)
    }

    async fn write_records(
        &self,
        what: &'static str,
        base: u32,
        records: &BTreeMap<u8, Vec<u8>>,
    ) -> Result<u16, ClientError> {
        self.check_system_type_settled().await?;
        let (m, n) = self.lighthouse_memory().await?;
        let mut mask = 0u16;
        for (&slot, bytes) in records {
            if slot >= n {
                return Err(ClientError::SlotOutOfRange { slot, slots: n });
            }
            self.mem_write(m.id, base + slot as u32 * LH_PAGE, bytes, &mut |_| {}).await?;
            mask |= 1 << slot;
        }
        for (&slot, bytes) in records {
            let back = self.mem_read(m.id, base + slot as u32 * LH_PAGE, bytes.len(), &mut |_| {}).await?;
            if &back != bytes {
                return Err(ClientError::VerifyFailed { what, slot });
            }
        }
        Ok(mask)
    }

    /// Write geometry records (RAM only) and verify each by read-back.
    /// Returns the slot mask written. A record with `valid = false` clears a slot.
    pub async fn write_geometries(&self, records: &BTreeMap<u8, GeometryRecord>) -> Result<u16, ClientError> {
        let bytes = records.iter().map(|(&k, r)| (k, r.to_bytes().to_vec())).collect();
        self.write_records("geometry", 0, &bytes).await
    }

    /// Write calibration records (RAM only) and verify each by read-back.
    pub async fn write_calibrations(&self, records: &BTreeMap<u8, CalibrationRecord>) -> Result<u16, ClientError> {
        let bytes = records.iter().map(|(&k, r)| (k, r.to_bytes().to_vec())).collect();
        self.write_records("calibration", LH_CALIB_BASE, &bytes).await
    }

    /// Store the current RAM records of the masked slots to flash.
    pub async fn persist(&self, geo_mask: u16, calib_mask: u16) -> Result<(), ClientError> {
        // Not resent: one request, long wait (flash may need defragmentation).
        let r = self
            .request(
                port::LOCALIZATION,
                loc::GENERIC_CHANNEL,
                proto::persist_request(geo_mask, calib_mask),
                &[loc::LH_PERSIST_DATA],
                self.opts.persist_timeout,
                1,
            )
            .await?;
        match r.data.get(1) {
            Some(1) => Ok(()),
            Some(_) => Err(ClientError::PersistFailed),
            None => Err(ClientError::Malformed("persist reply")),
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

    /// Write a whole system's geometry as cflib does: every slot of `plan` (unsolved ones as
    /// the invalid record), verify all by read-back, then persist every persistable slot.
    /// Returns the persist mask. Fails before writing anything if the plan was made for a
    /// different slot count.
    pub async fn write_system_geometry(&self, plan: &GeometryWritePlan) -> Result<u16, ClientError> {
        let (_, n) = self.lighthouse_memory().await?;
        if plan.slots.len() != n as usize {
            return Err(ClientError::Plan(PlanError::SlotOutOfRange { slot: plan.slots.len() as u8, slots: n }));
        }
        self.write_geometries(&plan.records()).await?;
        let mask = plan.persist_mask();
        self.persist(mask, 0).await?;
        Ok(mask)
    }

    /// Write geometry (and optionally calibration) as the whole system, cflib's
    /// `write_and_store_config`: every slot is written, those not given as invalid (a given
    /// empty calibration map means "leave calibrations alone"), all verified by read-back,
    /// and only then every persistable slot is persisted.
    pub async fn store_system(
        &self,
        geometries: &BTreeMap<u8, GeometryRecord>,
        calibrations: &BTreeMap<u8, CalibrationRecord>,
    ) -> Result<(), ClientError> {
        // Everything is validated before the first write.
        let plan = self.plan_geometry_write(geometries).await?;
        let calibrations = if calibrations.is_empty() {
            None
        } else {
            let (_, n) = self.lighthouse_memory().await?;
            if let Some(&slot) = calibrations.keys().find(|&&s| s >= n) {
                return Err(ClientError::SlotOutOfRange { slot, slots: n });
            }
            let invalid = CalibrationRecord::try_from(&[0u8; LH_CALIB_SIZE][..])
                .map_err(|_| ClientError::Malformed("calibration record"))?;
            Some((0..n).map(|i| (i, calibrations.get(&i).copied().unwrap_or(invalid))).collect::<BTreeMap<_, _>>())
        };
        self.write_geometries(&plan.records()).await?;
        let geo_mask = plan.persist_mask();
        let cal_mask = match calibrations {
            Some(all) => {
                self.write_calibrations(&all).await?;
                geo_mask
            }
            None => 0,
        };
        self.persist(geo_mask, cal_mask).await
    }

    /// Current `lighthouse.systemType`.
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
    /// [`ClientOptions::system_type_settle`] (no base station in view), it returns
    /// [`ClientError::SystemTypePending`] and every write is refused until the switch shows,
    /// because the late wipe would erase it. (cflib just sleeps 0.8 s.)
    pub async fn set_system_type(
        &self,
        t: SystemType,
        _ack: WipeAcknowledged,
    ) -> Result<SystemTypeChange, ClientError> {
        let wanted = system_type_value(t);
        if self.system_type().await? == wanted {
            if self.pending_system_type.get().is_none() {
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

    // --------------------------------------------------------- streams ---

    /// Turn the angle stream on/off (`locSrv.enLhAngleStream`); polls at full rate while on.
    pub async fn set_angle_stream(&self, on: bool) -> Result<(), ClientError> {
        self.param_set("locSrv.enLhAngleStream", Value::U8(on as u8)).await?;
        self.conn.set_fast_poll(on);
        Ok(())
    }

    /// Decoded angle-stream packets from now on.
    pub fn angle_stream(&self) -> LocalBoxStream<'static, AngleSample> {
        let clock = self.clock.clone();
        self.subscribe(port::LOCALIZATION, loc::GENERIC_CHANNEL, Some(loc::LH_ANGLE_STREAM))
            .filter_map(move |p| {
                let s = AnglePacket::decode(&p.data).map(|packet| AngleSample { time: clock.now(), packet });
                futures::future::ready(s)
            })
            .boxed_local()
    }

    /// Average the angle stream over `window` (the stream must be on, see
    /// [`Crazyflie::set_angle_stream`]): per base station, the mean angle of
    /// each sensor and the number of packets — one sample for geometry estimation.
    pub async fn average_angles(&self, window: Duration) -> BTreeMap<u8, AngleAverage> {
        let mut stream = self.angle_stream();
        let end = self.clock.now() + window;
        let mut sums: BTreeMap<u8, ([[f64; 4]; 2], u32)> = BTreeMap::new();
        loop {
            let now = self.clock.now();
            if now >= end {
                break;
            }
            match timeout(&*self.clock, end - now, stream.next()).await {
                Some(Some(a)) => {
                    let e = sums.entry(a.packet.bs).or_insert(([[0.0; 4]; 2], 0));
                    for (sweep, sum) in e.0.iter_mut().enumerate() {
                        for (k, v) in sum.iter_mut().enumerate() {
                            *v += a.packet.angles[sweep][k] as f64;
                        }
                    }
                    e.1 += 1;
                }
                _ => break,
            }
        }
        sums.into_iter()
            .map(|(bs, (sum, n))| {
                let m = |sweep: usize, k: usize| sum[sweep][k] / n as f64;
                let vectors = lhgeo_geometry::BsVectors(std::array::from_fn(|k| lhgeo_geometry::Lh1Angles {
                    horizontal: m(0, k),
                    vertical: m(1, k),
                }));
                (bs, AngleAverage { vectors, packets: n })
            })
            .collect()
    }

    /// Set `locSrv.enLhMtchStm`: 0 off, 1–254 that many groups then off (the firmware sends
    /// VALUE_UPDATED when it reaches 0), 255 continuous. Starting also writes
    /// `minBsLhMtchStm` and `maxTimeLhMtchStm` ([`ClientOptions::matched_min_bs`],
    /// [`ClientOptions::matched_max_time_ms`]; firmware defaults 2 and 25 ms) every time, as
    /// cflib's sweep-angle reader does, so values left by an earlier session cannot linger —
    /// but before the enable, so the first group already uses them. Needs firmware 2025.09
    /// (protocol 10): else [`ClientError::Unsupported`]. Polls at full rate while on.
    pub async fn set_matched_stream(&self, groups: u8) -> Result<(), ClientError> {
        self.require(Feature::MatchedAngleStream).await?;
        if groups != 0 {
            self.param_set("locSrv.minBsLhMtchStm", Value::U8(self.opts.matched_min_bs)).await?;
            self.param_set("locSrv.maxTimeLhMtchStm", Value::U8(self.opts.matched_max_time_ms)).await?;
        }
        self.param_set("locSrv.enLhMtchStm", Value::U8(groups)).await?;
        self.conn.set_fast_poll(groups != 0);
        Ok(())
    }

    /// Matched-stream groups (type 12, firmware ≥ 2025.09): angles of ≥ 2 base stations
    /// captured within a few ms — simultaneous samples for geometry estimation. As cflib's
    /// sweep-angle reader: a group is yielded when all its `bs_count` packets arrived, or —
    /// when the next group starts — if it has at least [`ClientOptions::matched_min_bs`]
    /// stations (the firmware drops best-effort packets when its queue is full).
    pub fn matched_stream(&self) -> LocalBoxStream<'static, MatchedGroup> {
        let clock = self.clock.clone();
        let min_bs = self.opts.matched_min_bs.max(1) as usize;
        // (group id, its packets, already yielded)
        let mut current: Option<(u8, BTreeMap<u8, AnglePacket>, bool)> = None;
        self.subscribe(port::LOCALIZATION, loc::GENERIC_CHANNEL, Some(LocPacketType::MatchedAngleStream as u8))
            .flat_map(move |p| {
                let mut out = Vec::new();
                if let Ok(m) = MatchedAngleStreamPacket::decode(&p.data) {
                    let pkt = AnglePacket { bs: m.angles.base_station, angles: m.angles.angles() };
                    let now = clock.now();
                    let group = |id: u8, angles: &BTreeMap<u8, AnglePacket>| MatchedGroup {
                        time: now,
                        group_id: id,
                        angles: angles.clone(),
                    };
                    match &mut current {
                        Some((g, map, _)) if *g == m.group_id => {
                            map.insert(pkt.bs, pkt);
                        }
                        _ => {
                            if let Some((g, map, false)) = &current {
                                if map.len() >= min_bs {
                                    out.push(group(*g, map));
                                }
                            }
                            current = Some((m.group_id, [(pkt.bs, pkt)].into(), false));
                        }
                    }
                    if let Some((g, map, done)) = &mut current {
                        if !*done && map.len() >= m.bs_count as usize {
                            out.push(group(*g, map));
                            *done = true;
                        }
                    }
                }
                futures::stream::iter(out)
            })
            .boxed_local()
    }

    /// Params the firmware changed by itself (VALUE_UPDATED), resolved through the param TOC.
    pub async fn param_updates(&self) -> Result<LocalBoxStream<'static, ParamUpdate>, ClientError> {
        let toc = self.param_toc(&NoTocCache, &mut |_| {}).await?;
        let by_id: BTreeMap<u16, (String, ValueType)> =
            toc.items.iter().map(|(n, it)| (it.id, (n.clone(), it.value_type))).collect();
        Ok(self
            .subscribe(port::PARAM, 3, Some(0x01))
            .filter_map(move |p| {
                let u = (|| {
                    let id = u16::from_le_bytes([*p.data.get(1)?, *p.data.get(2)?]);
                    let (name, t) = by_id.get(&id)?;
                    Some(ParamUpdate { name: name.clone(), value: Value::decode_prefix(*t, p.data.get(3..)?)? })
                })();
                futures::future::ready(u)
            })
            .boxed_local())
    }

    /// One log-control request (5:1) and its `[cmd, block, result]` reply.
    async fn log_control(&self, c: &LogControl) -> Result<LogControlReply, ClientError> {
        let p = c.to_packet().map_err(|_| ClientError::Malformed("log control request"))?;
        let prefix = if matches!(c, LogControl::Reset) { 1 } else { 2 };
        let r = self.request_packet(p, prefix).await?;
        LogControlReply::decode(&r.data).map_err(|_| ClientError::Malformed("log control reply"))
    }

    /// Log `vars` (`group.name`, from the log TOC) every `period`: creates a log block, starts
    /// it and yields one [`LogRecord`] per data packet. The block is deleted when the stream is
    /// dropped. The start request is the one the firmware knows: START_BLOCK_V2 (ms) from
    /// protocol 8, else START_BLOCK (10 ms units, 10 ms..2.55 s); an ENOEXEC answer to V2 is
    /// retried as V1 (crazyflie-firmware log.c logControlProcess() answers unknown commands so).
    pub async fn log_stream(
        &self,
        vars: &[&str],
        period: Duration,
    ) -> Result<LocalBoxStream<'static, LogRecord>, ClientError> {
        let toc = self.log_toc(&NoTocCache, &mut |_| {}).await?;
        let mut block_vars = Vec::with_capacity(vars.len());
        for &name in vars {
            let it = toc.get(name).ok_or_else(|| ClientError::NotFound(name.to_string()))?;
            let ty = LogType::from_code(it.type_byte & 0x0F).map_err(|_| ClientError::Malformed("log type"))?;
            block_vars.push(LogVar { id: it.id, ty });
        }
        let id = {
            let mut b = self.next_block.borrow_mut();
            *b = b.wrapping_add(1).max(1);
            *b
        };
        let block = LogBlock::new(id, block_vars).map_err(|_| ClientError::LogBlock(E2BIG))?;
        // A block with this id may be left from an earlier session (ENOENT if not: fine).
        self.log_control(&LogControl::DeleteBlock { block: id }).await?;
        for c in block.create_requests() {
            match self.log_control(&c).await?.result {
                // EEXIST: our own earlier attempt (its reply was lost on an unsafe link).
                0 | EEXIST => {}
                e => return Err(ClientError::LogBlock(e)),
            }
        }
        let rx = self.subscribe(port::LOG, 2, Some(id));
        let start = LogControl::start(id, period, self.protocol().await?);
        let mut r = self.log_control(&start).await?;
        if r.result == ENOEXEC && matches!(start, LogControl::StartBlock { .. }) {
            r = self.log_control(&LogControl::start_v1(id, period)).await?;
        }
        if r.result != 0 {
            return Err(ClientError::LogBlock(r.result));
        }
        let clock = self.clock.clone();
        let guard = LogBlockGuard { conn: self.conn.clone(), block: id };
        Ok(rx
            .filter_map(move |p| {
                let _keep = &guard;
                let rec = LogData::decode(&p.data).ok().and_then(|d| {
                    let values = block.decode_values(&d).ok()?;
                    Some(LogRecord {
                        time: clock.now(),
                        timestamp_ms: d.timestamp_ms,
                        values: values.iter().map(|v| v.as_f64()).collect(),
                    })
                });
                futures::future::ready(rec)
            })
            .boxed_local())
    }

    /// The Lighthouse status bitmaps (radio spec §6.6) every `period`, on [`Crazyflie::log_stream`].
    pub async fn bs_status_stream(&self, period: Duration) -> Result<LocalBoxStream<'static, BsStatus>, ClientError> {
        let records = self.log_stream(&STATUS_VARS, period).await?;
        Ok(records
            .map(|r| {
                let v = |i: usize| r.values.get(i).copied().unwrap_or(0.0) as u16;
                BsStatus {
                    time: r.time,
                    timestamp_ms: r.timestamp_ms,
                    available: v(0),
                    receive: v(1),
                    active: v(2),
                    cal_valid: v(3),
                    geo_valid: v(4),
                    cal_confirmed: v(5),
                    cal_updated: v(6),
                    status: v(7) as u8,
                }
            })
            .boxed_local())
    }

    /// Reset all log blocks (blocks survive link loss; do this once after connecting).
    pub async fn log_reset(&self) -> Result<(), ClientError> {
        self.req(port::LOG, 1, vec![0x05], 1).await.map(|_| ())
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
