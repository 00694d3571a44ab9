//! Layer 2b: a CRTP packet link, over a Crazyradio (polling + safelink,
//! radio spec §2) or the Crazyflie's USB port (spec §7).
//!
//! Opening returns [`LinkParts`]: a [`Connection`] handle to send with, the
//! downlink packet stream, and the **driver** future that runs the link. The
//! caller runs the driver (browser: `spawn_local`; tests: `join`/`select` it
//! with the test body) — so the crate needs no executor of its own.

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::time::Duration;

use futures::channel::mpsc::{unbounded, TryRecvError, UnboundedReceiver, UnboundedSender};
use futures::future::{select, Either, LocalBoxFuture};
use futures::{FutureExt, StreamExt};

use crate::clock::{timeout, SharedClock};
use crate::error::LinkError;
use crate::radio::{Crazyradio, RadioConfig};
use crate::transport::{TransportError, UsbTransport, CRAZYFLIE_USB_VID_PID};
use crate::uri::{LinkUri, RadioUri};
use lhgeo_crazyflie_protocol::crtp::{CrtpPacket, NULL_PACKET};
use lhgeo_crazyflie_protocol::usb::{CrazyflieUsbRoute, CRAZYFLIE_MANUFACTURER};

pub use lhgeo_crazyflie_protocol::safelink::{Downlink, SafelinkHost};

/// The safelink enable packet, echoed back in the ack by the nRF51.
pub const SAFELINK_ENABLE: [u8; 3] = lhgeo_crazyflie_protocol::crtp::SAFELINK_ENABLE;

/// Safelink handshake attempts before falling back to the unsafe link (as cflib).
pub const SAFELINK_TRIES: u32 = 10;

/// Link tuning.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LinkOptions {
    /// Declare the link lost when nothing was acked for this long (radio spec §2.5).
    pub link_timeout: Duration,
    /// After this many consecutive empty polls, slow down…
    pub idle_after_empty: u32,
    /// …to one poll per this interval (unless fast polling is on or uplink data arrives).
    pub idle_poll_interval: Duration,
    /// Safelink on radio links.
    pub safelink: bool,
    /// Radio settings beyond channel/rate/address.
    pub radio: RadioConfig,
}

impl Default for LinkOptions {
    fn default() -> Self {
        LinkOptions {
            link_timeout: Duration::from_millis(1000),
            idle_after_empty: 10,
            idle_poll_interval: Duration::from_millis(10),
            safelink: true,
            radio: RadioConfig::default(),
        }
    }
}

/// State of a link.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LinkStatus {
    /// Running.
    Connected,
    /// Ended, with the reason.
    Disconnected(LinkError),
}

/// Counters since the link opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Radio transactions (or USB transfers) attempted.
    pub transactions: u64,
    /// Transactions acked.
    pub acked: u64,
    /// Sum of dongle-reported retransmissions over acked transactions.
    pub retries: u64,
    /// Non-null uplink CRTP packets confirmed sent (each exactly once).
    pub uplink_packets: u64,
    /// Re-sends of an unacked transaction (null polls included).
    pub resends: u64,
    /// Non-null downlink CRTP packets delivered (each exactly once).
    pub downlink_packets: u64,
    /// Downlink repeats suppressed by safelink.
    pub duplicates_dropped: u64,
}

impl LinkStats {
    /// Fraction of transactions acked, 0–1 (1 for USB). For a windowed value
    /// (crazyflie-link's 1 s statistics) diff two snapshots with [`LinkStats::since`].
    pub fn link_quality(&self) -> f64 {
        if self.transactions == 0 {
            1.0
        } else {
            self.acked as f64 / self.transactions as f64
        }
    }
    /// Counters accumulated since the `earlier` snapshot.
    pub fn since(&self, earlier: &LinkStats) -> LinkStats {
        LinkStats {
            transactions: self.transactions - earlier.transactions,
            acked: self.acked - earlier.acked,
            retries: self.retries - earlier.retries,
            uplink_packets: self.uplink_packets - earlier.uplink_packets,
            resends: self.resends - earlier.resends,
            downlink_packets: self.downlink_packets - earlier.downlink_packets,
            duplicates_dropped: self.duplicates_dropped - earlier.duplicates_dropped,
        }
    }
}

struct Shared {
    status: RefCell<LinkStatus>,
    stats: Cell<LinkStats>,
    fast_poll: Cell<bool>,
    kind: LinkKind,
}

/// Which physical link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkKind {
    /// Crazyradio with safelink.
    RadioSafelink,
    /// Crazyradio without safelink (duplicates and losses possible).
    RadioUnsafe,
    /// USB cable.
    Usb,
}

/// Handle to a running link. Cheap to clone; all methods take `&self`.
#[derive(Clone)]
pub struct Connection {
    uplink: UnboundedSender<CrtpPacket>,
    shared: Rc<Shared>,
}

impl Connection {
    /// Queue a packet for sending (the codec already bounds it to 30 bytes).
    pub fn send(&self, packet: CrtpPacket) -> Result<(), LinkError> {
        if let LinkStatus::Disconnected(e) = &*self.shared.status.borrow() {
            return Err(e.clone());
        }
        self.uplink.unbounded_send(packet).map_err(|_| LinkError::Closed)
    }
    /// Current status.
    pub fn status(&self) -> LinkStatus {
        self.shared.status.borrow().clone()
    }
    /// Counters.
    pub fn stats(&self) -> LinkStats {
        self.shared.stats.get()
    }
    /// Poll at full rate even when idle (while a stream is on).
    pub fn set_fast_poll(&self, on: bool) {
        self.shared.fast_poll.set(on);
    }
    /// Which link this is.
    pub fn kind(&self) -> LinkKind {
        self.shared.kind
    }
    /// Stop the link: the driver finishes with [`LinkError::Closed`].
    pub fn close(&self) {
        self.uplink.close_channel();
    }
}

/// What opening a link yields.
pub struct LinkParts {
    /// Send handle.
    pub connection: Connection,
    /// Downlink CRTP packets (link bits stripped, null packets removed). Ends when the link ends.
    pub downlink: UnboundedReceiver<CrtpPacket>,
    /// Runs the link until it ends; returns why. Must be polled (spawned) for anything to happen.
    pub driver: LocalBoxFuture<'static, LinkError>,
}

/// Marks the link closed if its driver is dropped without finishing.
struct DriverGuard(Rc<Shared>);

impl Drop for DriverGuard {
    fn drop(&mut self) {
        let mut st = self.0.status.borrow_mut();
        if *st == LinkStatus::Connected {
            *st = LinkStatus::Disconnected(LinkError::Closed);
        }
    }
}

fn update(shared: &Shared, f: impl FnOnce(&mut LinkStats)) {
    let mut s = shared.stats.get();
    f(&mut s);
    shared.stats.set(s);
}

/// Run `body` while driving the link `driver`; `Err` if the link ended first.
/// When `body` finishes the driver is dropped, which stops the link.
pub async fn run_until<T>(
    driver: LocalBoxFuture<'static, LinkError>,
    body: impl std::future::Future<Output = T>,
) -> Result<T, LinkError> {
    futures::pin_mut!(body);
    match select(driver, body).await {
        Either::Left((e, _)) => Err(e),
        Either::Right((v, _)) => Ok(v),
    }
}

/// Open any URI over `transport` (which must be the matching device).
pub async fn open(
    uri: &LinkUri,
    transport: Rc<dyn UsbTransport>,
    clock: SharedClock,
    opts: LinkOptions,
) -> Result<LinkParts, LinkError> {
    match uri {
        LinkUri::Radio(r) => open_radio(r, transport, clock, opts).await,
        LinkUri::Usb { .. } => open_usb(transport, clock).await,
    }
}

/// Open a Crazyradio link: reset the dongle, check the Crazyflie answers, enable safelink.
pub async fn open_radio(
    uri: &RadioUri,
    transport: Rc<dyn UsbTransport>,
    clock: SharedClock,
    mut opts: LinkOptions,
) -> Result<LinkParts, LinkError> {
    opts.radio.channel = uri.channel;
    opts.radio.datarate = uri.datarate;
    opts.radio.address = uri.address;
    opts.safelink &= uri.safelink;
    if uri.timeout != RadioUri::default().timeout {
        opts.link_timeout = uri.timeout;
    }
    let radio = Crazyradio::open(transport, clock.clone(), &opts.radio).await?;
    let (rates, max_channel) = radio.scan_plan();
    if uri.channel > max_channel || !rates.contains(&uri.datarate) {
        return Err(LinkError::UnsupportedSetting { channel: uri.channel, datarate: uri.datarate.as_str() });
    }
    let safelink = if opts.safelink { enable_safelink(&radio, &clock, opts.link_timeout, uri).await? } else { false };
    let (tx, rx) = unbounded();
    let (dtx, drx) = unbounded();
    let shared = Rc::new(Shared {
        status: RefCell::new(LinkStatus::Connected),
        stats: Cell::new(LinkStats::default()),
        fast_poll: Cell::new(false),
        kind: if safelink { LinkKind::RadioSafelink } else { LinkKind::RadioUnsafe },
    });
    let driver = radio_driver(radio, clock, opts, safelink, rx, dtx, shared.clone()).boxed_local();
    Ok(LinkParts { connection: Connection { uplink: tx, shared }, downlink: drx, driver })
}

/// Returns whether safelink is on; `Err(NoCrazyflie)` if nothing acks within `link_timeout`.
async fn enable_safelink(
    radio: &Crazyradio,
    clock: &SharedClock,
    link_timeout: Duration,
    uri: &RadioUri,
) -> Result<bool, LinkError> {
    let start = clock.now();
    // cflib (cflib/crtp/radiodriver.py, `_enable_safelink` loop) tries exactly 10 times and
    // then uses the unsafe link. Here acked tries and USB timeouts count towards the 10;
    // unacked tries (the dongle already retried ARC times) go on until the link timeout,
    // so an empty channel is "no Crazyflie" rather than an unsafe link to nobody.
    let mut acked = 0;
    let mut timeouts = 0;
    while acked + timeouts < SAFELINK_TRIES {
        match radio.send_packet(&SAFELINK_ENABLE).await {
            Ok(ack) if ack.received() => {
                if ack.payload == SAFELINK_ENABLE {
                    return Ok(true);
                }
                acked += 1;
            }
            Ok(_) if acked == 0 && clock.now() - start > link_timeout => {
                return Err(LinkError::NoCrazyflie(uri.to_string()));
            }
            Ok(_) => {}
            Err(LinkError::TransferTimeout(_)) => timeouts += 1,
            Err(e) => return Err(e),
        }
    }
    if acked == 0 {
        return Err(LinkError::DongleNotAnswering { attempts: timeouts });
    }
    Ok(false)
}

async fn radio_driver(
    radio: Crazyradio,
    clock: SharedClock,
    opts: LinkOptions,
    safe: bool,
    mut uplink: UnboundedReceiver<CrtpPacket>,
    downlink: UnboundedSender<CrtpPacket>,
    shared: Rc<Shared>,
) -> LinkError {
    let _guard = DriverGuard(shared.clone());
    let mut safelink = SafelinkHost::new();
    // The bytes of the current transaction (a null poll included): after a
    // missing ack exactly these are sent again, with the same safelink bits,
    // because the Crazyflie may have received them (only the ack was lost).
    let mut pending: Option<(Vec<u8>, bool)> = None;
    let mut last_ack = clock.now();
    let mut empty = 0u32;
    let mut resend = false;
    let end = loop {
        if pending.is_none() {
            match uplink.try_recv() {
                Ok(p) => pending = Some((p.to_bytes(), false)),
                Err(TryRecvError::Closed) => break LinkError::Closed,
                Err(TryRecvError::Empty) if empty >= opts.idle_after_empty && !shared.fast_poll.get() => {
                    match timeout(&*clock, opts.idle_poll_interval, uplink.next()).await {
                        Some(Some(p)) => pending = Some((p.to_bytes(), false)),
                        Some(None) => break LinkError::Closed,
                        None => {}
                    }
                }
                Err(TryRecvError::Empty) => {}
            }
        }
        let (mut bytes, is_null) = pending.take().unwrap_or_else(|| (NULL_PACKET.to_vec(), true));
        if safe {
            if let Some(h) = bytes.first_mut() {
                *h = safelink.stamp_header(*h);
            }
        }
        update(&shared, |s| {
            s.transactions += 1;
            if resend {
                s.resends += 1;
            }
        });
        let ack = match radio.send_packet(&bytes).await {
            Ok(a) => a,
            Err(LinkError::TransferTimeout(_)) | Err(LinkError::MalformedAck(_)) => Default::default(),
            Err(e) => break e,
        };
        let now = clock.now();
        if !ack.received() {
            resend = true;
            pending = Some((bytes, is_null));
            if now - last_ack > opts.link_timeout {
                break LinkError::LinkLost(opts.link_timeout);
            }
            continue;
        }
        resend = false;
        last_ack = now;
        update(&shared, |s| {
            s.acked += 1;
            s.retries += u64::from(ack.status.retry);
            if !is_null {
                s.uplink_packets += 1;
            }
        });
        let delivered = if safe {
            match safelink.on_ack(true, &ack.payload) {
                Downlink::Packet(p) => Some(p),
                Downlink::Duplicate => {
                    update(&shared, |s| s.duplicates_dropped += 1);
                    None
                }
                _ => None,
            }
        } else {
            CrtpPacket::try_from(&ack.payload[..]).ok().filter(|p| !p.is_null())
        };
        match delivered {
            Some(pkt) => {
                empty = 0;
                update(&shared, |s| s.downlink_packets += 1);
                let _ = downlink.unbounded_send(pkt);
            }
            None => {
                if is_null {
                    empty = empty.saturating_add(1);
                } else {
                    empty = 0;
                }
            }
        }
    };
    *shared.status.borrow_mut() = LinkStatus::Disconnected(end.clone());
    end
}

/// Open the Crazyflie's own USB port: switch CRTP to USB (mode request
/// `0x01`, wValue 1, **wIndex 1** — never 2, which reboots to DFU).
pub async fn open_usb(transport: Rc<dyn UsbTransport>, clock: SharedClock) -> Result<LinkParts, LinkError> {
    let info = transport.device_info();
    // 0483:5740 is ST's generic VCP id: also require Bitcraze as manufacturer (as cflib does).
    if (info.vendor_id, info.product_id) != CRAZYFLIE_USB_VID_PID || info.manufacturer != CRAZYFLIE_MANUFACTURER {
        return Err(LinkError::WrongDevice {
            vendor_id: info.vendor_id,
            product_id: info.product_id,
            product: info.product.clone(),
        });
    }
    let route = CrazyflieUsbRoute::Usb.to_control();
    transport.control_out(route.request, route.value, route.index, &route.data).await?;
    let _ = clock;
    let (tx, rx) = unbounded();
    let (dtx, drx) = unbounded();
    let shared = Rc::new(Shared {
        status: RefCell::new(LinkStatus::Connected),
        stats: Cell::new(LinkStats::default()),
        fast_poll: Cell::new(false),
        kind: LinkKind::Usb,
    });
    let driver = usb_driver(transport, rx, dtx, shared.clone()).boxed_local();
    Ok(LinkParts { connection: Connection { uplink: tx, shared }, downlink: drx, driver })
}

async fn usb_driver(
    t: Rc<dyn UsbTransport>,
    mut uplink: UnboundedReceiver<CrtpPacket>,
    downlink: UnboundedSender<CrtpPacket>,
    shared: Rc<Shared>,
) -> LinkError {
    let _guard = DriverGuard(shared.clone());
    let end = {
        // One IN permanently pending; each completion is one CRTP packet.
        let mut in_fut = t.bulk_in(1, 64);
        loop {
            match select(in_fut, uplink.next()).await {
                Either::Left((Ok(data), _)) => {
                    if let Ok(p) = CrtpPacket::try_from(&data[..]) {
                        if !p.is_null() {
                            update(&shared, |s| s.downlink_packets += 1);
                            let _ = downlink.unbounded_send(p);
                        }
                    }
                    in_fut = t.bulk_in(1, 64);
                }
                Either::Left((Err(e), _)) => break LinkError::Transport(e),
                Either::Right((None, _)) => {
                    let _ = t.abort_pending().await;
                    // Route CRTP back to the radio.
                    let back = CrazyflieUsbRoute::Radio.to_control();
                    let _ = t.control_out(back.request, back.value, back.index, &back.data).await;
                    break LinkError::Closed;
                }
                Either::Right((Some(p), back)) => {
                    in_fut = back;
                    update(&shared, |s| s.transactions += 1);
                    match t.bulk_out(1, &p.to_bytes()).await {
                        Ok(()) => update(&shared, |s| {
                            s.acked += 1;
                            s.uplink_packets += 1
                        }),
                        Err(TransportError::Disconnected) => break LinkError::Transport(TransportError::Disconnected),
                        Err(e) => break LinkError::Transport(e),
                    }
                }
            }
        }
    };
    *shared.status.borrow_mut() = LinkStatus::Disconnected(end.clone());
    end
}
