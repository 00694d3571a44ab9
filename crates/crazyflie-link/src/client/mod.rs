//! Layers 4–5: the Crazyflie client — CRTP dispatch by port/channel with reply matching by
//! prefix ([`Crazyflie::request`]), and one file per subsystem on top of the protocol
//! crate's codecs: [`toc`], [`param`], [`log`], [`mem`], [`lighthouse`], [`streams`].
//! Every byte sent or parsed here goes through `lhgeo-crazyflie-protocol`. Every method
//! takes `&self` (single-threaded; share with `Rc`).
//!
//! ```text
//! let parts = connection::open(&uri, transport, clock.clone(), LinkOptions::default()).await?;
//! let (cf, driver) = Crazyflie::new(parts, clock, ClientOptions::default());
//! spawn_local(driver);                       // or select/join it in a test
//! let protocol = cf.init().await?;           // protocol version gate and feature set
//! let toc = cf.param_toc(&cache, &mut |p| ui(p)).await?;
//! ```

pub mod lighthouse;
pub mod log;
pub mod mem;
pub mod param;
pub mod streams;
pub mod toc;

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::time::Duration;

use futures::channel::mpsc::{unbounded, UnboundedReceiver, UnboundedSender};
use futures::channel::oneshot;
use futures::future::LocalBoxFuture;
use futures::{FutureExt, StreamExt};
use lhgeo_crazyflie_protocol::crtp::platform::{self, VersionCommand, VersionReply};
use lhgeo_crazyflie_protocol::crtp::{Channel, CrtpPacket, Port};

pub use lhgeo_crazyflie_protocol::crtp::{Feature, ProtocolVersion, MIN_PROTOCOL_VERSION};
pub use lighthouse::{SystemTypeChange, WipeAcknowledged};
pub use log::LogRecord;
pub use mem::MemoryInfo;
pub use param::ParamUpdate;
pub use streams::{AngleSample, MatchedSample};
pub use toc::{MemoryTocCache, NoTocCache, Toc, TocCache, TocItem, TocKey, TocKind, TOC_CACHE_VERSION};

use crate::clock::{timeout, SharedClock};
use crate::connection::{Connection, LinkParts, LinkStats, LinkStatus};
use crate::error::{ClientError, LinkError};

/// Request timing and stream settings.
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
    /// default 2), written at every start of the stream.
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

struct Waiter {
    port: Port,
    channel: Channel,
    prefix: Vec<u8>,
    tx: Option<oneshot::Sender<CrtpPacket>>,
}

struct Subscriber {
    port: Port,
    channel: Channel,
    first: Option<u8>,
    tx: UnboundedSender<CrtpPacket>,
}

#[derive(Default)]
struct Dispatch {
    waiters: Vec<Waiter>,
    subscribers: Vec<Subscriber>,
    closed: bool,
}

impl Dispatch {
    /// A reply goes to the oldest waiter whose port, channel and prefix match; anything else
    /// to every matching subscriber.
    fn deliver(&mut self, p: CrtpPacket) {
        if let Some(i) = self
            .waiters
            .iter()
            .position(|w| w.port == p.port() && w.channel == p.channel() && p.data().starts_with(&w.prefix))
        {
            let mut w = self.waiters.remove(i);
            if let Some(tx) = w.tx.take() {
                let _ = tx.send(p);
            }
            return;
        }
        self.subscribers.retain(|s| !s.tx.is_closed());
        for s in &self.subscribers {
            if s.port == p.port() && s.channel == p.channel() && s.first.is_none_or(|f| p.data().first() == Some(&f)) {
                let _ = s.tx.unbounded_send(p.clone());
            }
        }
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
    protocol_version: Cell<Option<ProtocolVersion>>,
    pending_system_type: Cell<Option<u8>>,
    next_block: Cell<u8>,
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
            protocol_version: Cell::new(None),
            pending_system_type: Cell::new(None),
            next_block: Cell::new(0),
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

    /// Send `packet` and wait for a reply on its port and channel that starts with `prefix`,
    /// sending it again after each `wait` (only for idempotent requests), `attempts` times.
    pub async fn request(
        &self,
        packet: CrtpPacket,
        prefix: &[u8],
        wait: Duration,
        attempts: u32,
    ) -> Result<CrtpPacket, ClientError> {
        let (port, channel) = (packet.port(), packet.channel());
        for _ in 0..attempts {
            let (tx, rx) = oneshot::channel();
            {
                let mut d = self.dispatch.borrow_mut();
                if d.closed {
                    return Err(self.link_error());
                }
                d.waiters.push(Waiter { port, channel, prefix: prefix.to_vec(), tx: Some(tx) });
            }
            self.conn.send(packet.clone())?;
            match timeout(&*self.clock, wait, rx).await {
                Some(Ok(p)) => return Ok(p),
                Some(Err(_canceled)) => return Err(self.link_error()),
                None => self.dispatch.borrow_mut().waiters.retain(|w| w.tx.as_ref().is_some_and(|t| !t.is_canceled())),
            }
        }
        Err(ClientError::Timeout { port: port.get(), channel: channel.get(), attempts })
    }

    /// [`Crazyflie::request`] with the default timing, matching the reply on the request's
    /// first `prefix_len` bytes.
    async fn req(&self, packet: CrtpPacket, prefix_len: usize) -> Result<CrtpPacket, ClientError> {
        let prefix = packet.data()[..prefix_len.min(packet.data().len())].to_vec();
        self.request(packet, &prefix, self.opts.request_timeout, self.opts.attempts).await
    }

    /// Unsolicited packets on `port:channel` (only those whose first byte is `first`, if given).
    pub fn subscribe(&self, port: Port, channel: Channel, first: Option<u8>) -> UnboundedReceiver<CrtpPacket> {
        let (tx, rx) = unbounded();
        self.dispatch.borrow_mut().subscribers.push(Subscriber { port, channel, first, tx });
        rx
    }

    // ----------------------------------------------------------- platform ---

    async fn version_request(&self, cmd: VersionCommand) -> Result<VersionReply, ClientError> {
        let r = self.req(cmd.request(), 1).await?;
        VersionReply::decode(r.data()).map_err(|e| ClientError::Malformed { what: "platform version reply", error: e })
    }

    /// Ask the CRTP protocol version and check it (Appendix A.1 step 3). The version gates
    /// the features that came later ([`ProtocolVersion::supports`]); the client then picks
    /// the message each firmware understands.
    pub async fn init(&self) -> Result<ProtocolVersion, ClientError> {
        let VersionReply::ProtocolVersion(v) = self.version_request(VersionCommand::GetProtocolVersion).await? else {
            return Err(ClientError::UnexpectedReply("protocol version"));
        };
        if platform::check_protocol_version(v).is_err() {
            return Err(ClientError::ProtocolVersionNotSupported { min: MIN_PROTOCOL_VERSION, found: v });
        }
        self.protocol_version.set(Some(ProtocolVersion(v)));
        Ok(ProtocolVersion(v))
    }

    /// The protocol version, asking the Crazyflie if [`Crazyflie::init`] was not called yet.
    pub async fn protocol(&self) -> Result<ProtocolVersion, ClientError> {
        match self.protocol_version.get() {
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

    /// Firmware version string, e.g. "2026.08".
    pub async fn firmware_version(&self) -> Result<String, ClientError> {
        match self.version_request(VersionCommand::GetFirmwareVersion).await? {
            VersionReply::FirmwareVersion(s) => Ok(s),
            _ => Err(ClientError::UnexpectedReply("firmware version")),
        }
    }

    /// Asks the Crazyflie to flash its LEDs for a success or a failure (a sample taken or
    /// refused, as cflib's geometry estimation does). Best effort: not waited for, and not
    /// sent to firmware without [`Feature::UserNotification`] (then `Ok(false)`).
    pub async fn notify_user(&self, success: bool) -> Result<bool, ClientError> {
        if !self.protocol().await?.supports(Feature::UserNotification) {
            return Ok(false);
        }
        self.conn.send(platform::user_notification(success))?;
        Ok(true)
    }

    /// Device type string, e.g. "CF21", "C21B".
    pub async fn device_type(&self) -> Result<String, ClientError> {
        match self.version_request(VersionCommand::GetDeviceType).await? {
            VersionReply::DeviceType(s) => Ok(s),
            _ => Err(ClientError::UnexpectedReply("device type")),
        }
    }
}
