//! Layer 2a: the Crazyradio PA / 2.0 dongle over a [`UsbTransport`].
//!
//! Opening drains stale IN data and re-sends the **full** configuration
//! (radio spec §1.7), because the dongle keeps its settings across programs.
//! Settings are cached afterwards; with inline mode (Crazyradio 2.0 ≥ 5.1)
//! channel/rate/address travel in every OUT transfer and cost no control
//! transfer at all.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use crate::clock::{timeout, SharedClock};
use crate::error::LinkError;
use lhgeo_crazyflie_protocol::usb::{
    Ack, Arc, Ard, InlineSettings, Power, RadioAddress, RadioChannel, RadioCommand, RadioKind, RadioMode, ENDPOINT,
    MAX_INLINE_IN, MAX_USB_PACKET, MIN_CRAZYRADIO_BCD,
};
pub use lhgeo_crazyflie_protocol::usb::{DataRate, InlineMode};

use lhgeo_crazyflie_protocol::crtp::{NULL_PACKET, URI_PROBE};

use crate::transport::{TransportError, UsbTransport, CRAZYRADIO_VID_PID};
use crate::uri::RadioUri;

/// Radio settings applied on open.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RadioConfig {
    /// Channel 0–125.
    pub channel: u8,
    /// Data rate.
    pub datarate: DataRate,
    /// Address.
    pub address: [u8; 5],
    /// Transmit power.
    pub power: Power,
    /// Auto-retransmit count 0–15.
    pub arc: Arc,
    /// Auto-retransmit delay.
    pub ard: Ard,
    /// Try inline mode (Crazyradio 2.0).
    pub try_inline: bool,
    /// How long a bulk IN may take before the transaction is declared failed and aborted.
    /// cflib uses 1 s (cflib/drivers/crazyradio.py, `_send_packet` read timeout); the 2.0 can
    /// legitimately take 200 ms for one packet when it resets a stuck radio
    /// (crazyradio2-firmware src/esb.c esb_send_packet()).
    pub transfer_timeout: Duration,
    /// After an abort, how long to wait for the aborted transaction's answer. Both dongles
    /// answer every OUT eventually (crazyradio-firmware firmware/src/main.c main loop;
    /// crazyradio2-firmware src/legacy_usb.c radio thread), so a late answer must be read
    /// and dropped here, or every later transaction would read its predecessor's ack.
    pub late_answer_wait: Duration,
    /// How long to wait for stale data while draining.
    pub drain_wait: Duration,
}

impl Default for RadioConfig {
    fn default() -> Self {
        RadioConfig {
            channel: RadioChannel::CRAZYFLIE_DEFAULT.get(),
            datarate: DataRate::Rate2M,
            address: RadioAddress::DEFAULT.0,
            power: Power::ZeroDbm,
            arc: Arc::default(),
            ard: Ard::default(),
            try_inline: true,
            transfer_timeout: Duration::from_millis(1000),
            late_answer_wait: Duration::from_millis(500),
            drain_wait: Duration::from_millis(20),
        }
    }
}

impl RadioConfig {
    /// Channel, rate and address from a URI, the rest default.
    pub fn from_uri(uri: &RadioUri) -> Self {
        RadioConfig { channel: uri.channel, datarate: uri.datarate, address: uri.address, ..Default::default() }
    }
}

#[derive(Clone, Debug)]
struct Settings {
    channel: u8,
    datarate: DataRate,
    address: [u8; 5],
    arc: Arc,
    ack: bool,
    inline: InlineMode,
}

/// An opened, configured Crazyradio. Transactions are strictly sequential
/// (`&self` methods; the single-threaded caller awaits each one).
pub struct Crazyradio {
    transport: Rc<dyn UsbTransport>,
    clock: SharedClock,
    settings: RefCell<Settings>,
    transfer_timeout: Duration,
    late_answer_wait: Duration,
    drain_wait: Duration,
}

const EP: u8 = ENDPOINT;
const IN_LEN: usize = MAX_USB_PACKET;

impl Crazyradio {
    /// Check the device, drain it and apply `config` (the §1.7 sequence).
    pub async fn open(
        transport: Rc<dyn UsbTransport>,
        clock: SharedClock,
        config: &RadioConfig,
    ) -> Result<Self, LinkError> {
        let info = transport.device_info();
        if (info.vendor_id, info.product_id) != CRAZYRADIO_VID_PID {
            return Err(LinkError::WrongDevice {
                vendor_id: info.vendor_id,
                product_id: info.product_id,
                product: info.product.clone(),
            });
        }
        if info.bcd_device < MIN_CRAZYRADIO_BCD {
            return Err(LinkError::DongleTooOld(info.bcd_device));
        }
        let radio = Crazyradio {
            transport,
            clock,
            settings: RefCell::new(Settings {
                channel: config.channel,
                datarate: config.datarate,
                address: config.address,
                arc: config.arc,
                ack: true,
                inline: InlineMode::Off,
            }),
            transfer_timeout: config.transfer_timeout,
            late_answer_wait: config.late_answer_wait,
            drain_wait: config.drain_wait,
        };
        radio.drain().await?;
        // Leave sniffer mode; a PA or an older 2.0 STALLs, which is fine.
        let left_sniffer_mode = radio.command_ignoring_stall(RadioCommand::SetRadioMode(RadioMode::Normal)).await?
            && radio.kind().supports_sniffer_mode();
        let channel = RadioChannel::new(config.channel)?;
        for c in [
            RadioCommand::SetDataRate(config.datarate),
            RadioCommand::SetChannel(channel),
            RadioCommand::SetContCarrier(false),
            RadioCommand::SetAddress(RadioAddress(config.address)),
            RadioCommand::SetPower(config.power),
            RadioCommand::SetArc(config.arc),
            RadioCommand::SetArd(config.ard),
            RadioCommand::SetAckEnable(true),
        ] {
            radio.command(c).await?;
        }
        // Inline framing only at 2M: the 2.0's inline path hands the rate byte to its
        // radio driver unmapped (crazyradio2-firmware src/legacy_usb.c, inline branch of the
        // radio thread, and src/esb.h esbBitrate_t: 1M = 0, 2M = 1), so inline "1" means 2M
        // and inline "2" leaves the rate that SET_DATA_RATE 2 set above. Every released
        // inline firmware (5.1-5.4) does this; cflib never uses inline mode at all.
        if config.try_inline && config.datarate == DataRate::Rate2M {
            let mode = if radio.command_ignoring_stall(RadioCommand::SetInlineMode(InlineMode::OnWithRssi)).await? {
                InlineMode::OnWithRssi
            } else if radio.command_ignoring_stall(RadioCommand::SetInlineMode(InlineMode::On)).await? {
                InlineMode::On
            } else {
                InlineMode::Off
            };
            radio.settings.borrow_mut().inline = mode;
        }
        radio.drain().await?;
        if left_sniffer_mode {
            radio.sync_answers().await?;
        }
        Ok(radio)
    }

    /// After SET_RADIO_MODE 0: make sure every later IN answers one of our OUTs. A sniffed
    /// packet can still arrive after the request (and after a drain that was too early): the
    /// 2.0's USB thread handles the request, then in the same pass of its sniffer loop still
    /// writes a packet from its sniffer queue, which leaving sniffer mode does not purge
    /// (crazyradio2-firmware src/legacy_usb.c usb_thread() and handle_vendor_command(),
    /// SET_RADIO_MODE). A sniffed packet with ≤ 28 payload bytes frames like an inline ack (or
    /// a legacy one), so no decoder can refuse it. But the dongle answers OUTs in order, and an
    /// OUT on a channel it never transmits on gets a "not sent" answer shorter than any sniffed
    /// packet (`Ack::not_transmitted`): what comes before that answer is stale.
    async fn sync_answers(&self) -> Result<(), LinkError> {
        let s = self.settings.borrow().clone();
        let nowhere = RadioChannel::NOT_TRANSMITTED_CR2;
        let out = match s.inline {
            InlineMode::Off => {
                self.command(RadioCommand::SetChannel(nowhere)).await?;
                NULL_PACKET.to_vec()
            }
            _ => InlineSettings {
                datarate: s.datarate,
                ack_enable: s.ack,
                channel: nowhere,
                address: RadioAddress(s.address),
            }
            .encode_out(&NULL_PACKET)?,
        };
        let marker = Ack::not_transmitted(s.inline);
        self.transport.bulk_out(EP, &out).await?;
        for _ in 0..64 {
            match timeout(&*self.clock, self.transfer_timeout, self.transport.bulk_in(EP, IN_LEN)).await {
                Some(Ok(data)) if data == marker => break,
                Some(Ok(_stale)) => continue,
                Some(Err(e)) => return Err(LinkError::Transport(e)),
                // No answer: handled as a timed-out transaction is (the answer, if it still
                // comes, is dropped), and a dongle that answers nothing at all is then reported
                // by the link's bounded safelink handshake (`LinkError::DongleNotAnswering`).
                None => {
                    self.transport.abort_pending().await?;
                    self.drop_late_answer().await?;
                    break;
                }
            }
        }
        if s.inline == InlineMode::Off {
            // Only the request changed the channel; inline OUTs carry their own.
            self.command(RadioCommand::SetChannel(RadioChannel::new(s.channel)?)).await?;
        }
        Ok(())
    }

    /// The inline mode the dongle ended up in.
    pub fn inline_mode(&self) -> InlineMode {
        self.settings.borrow().inline
    }

    /// Current channel.
    pub fn channel(&self) -> u8 {
        self.settings.borrow().channel
    }

    /// The clock this radio was opened with.
    pub fn clock(&self) -> SharedClock {
        self.clock.clone()
    }

    /// Send a configuration request, built by the codec for this dongle.
    async fn command(&self, c: RadioCommand) -> Result<(), LinkError> {
        let ctl = c.to_control(self.kind())?;
        self.transport.control_out(ctl.request, ctl.value, ctl.index, &ctl.data).await.map_err(LinkError::Transport)
    }

    /// `Ok(true)` if accepted, `Ok(false)` on STALL.
    async fn command_ignoring_stall(&self, c: RadioCommand) -> Result<bool, LinkError> {
        match self.command(c).await {
            Ok(()) => Ok(true),
            Err(LinkError::Transport(TransportError::Stall)) => Ok(false),
            Err(e) => Err(e),
        }
    }

    /// Read and discard stale IN data (≤ 64 packets); a read that does not
    /// complete within `drain_wait` is aborted. Returns how many were dropped.
    pub async fn drain(&self) -> Result<usize, LinkError> {
        for n in 0..64 {
            match timeout(&*self.clock, self.drain_wait, self.transport.bulk_in(EP, IN_LEN)).await {
                Some(Ok(_stale)) => continue,
                Some(Err(e)) => return Err(LinkError::Transport(e)),
                None => {
                    self.transport.abort_pending().await?;
                    return Ok(n);
                }
            }
        }
        Ok(64)
    }

    /// After an aborted IN: wait up to `late_answer_wait` for the answer the dongle still owes,
    /// drop it and anything after it, so the next transaction reads its own answer.
    async fn drop_late_answer(&self) -> Result<(), LinkError> {
        match timeout(&*self.clock, self.late_answer_wait, self.transport.bulk_in(EP, IN_LEN)).await {
            Some(Ok(_late)) => self.drain().await.map(|_| ()),
            Some(Err(e)) => Err(LinkError::Transport(e)),
            None => self.transport.abort_pending().await.map_err(LinkError::Transport),
        }
    }

    /// Set the channel (cached; free in inline mode).
    pub async fn set_channel(&self, channel: u8) -> Result<(), LinkError> {
        let (cur, inline) = {
            let s = self.settings.borrow();
            (s.channel, s.inline)
        };
        if cur != channel && inline == InlineMode::Off {
            self.command(RadioCommand::SetChannel(RadioChannel::new(channel)?)).await?;
        }
        self.settings.borrow_mut().channel = channel;
        Ok(())
    }

    /// Set the data rate (cached). Any rate but 2M leaves inline mode (see [`Crazyradio::open`]):
    /// SET_DATA_RATE turns it off in the dongle, and channel, address and ack are sent again by
    /// control request because in inline mode they only lived in the OUT headers.
    pub async fn set_datarate(&self, rate: DataRate) -> Result<(), LinkError> {
        let s = self.settings.borrow().clone();
        if s.inline != InlineMode::Off && rate != DataRate::Rate2M {
            self.command(RadioCommand::SetDataRate(rate)).await?;
            self.command(RadioCommand::SetChannel(RadioChannel::new(s.channel)?)).await?;
            self.command(RadioCommand::SetAddress(RadioAddress(s.address))).await?;
            self.command(RadioCommand::SetAckEnable(s.ack)).await?;
            self.settings.borrow_mut().inline = InlineMode::Off;
        } else if s.datarate != rate && s.inline == InlineMode::Off {
            self.command(RadioCommand::SetDataRate(rate)).await?;
        }
        self.settings.borrow_mut().datarate = rate;
        Ok(())
    }

    /// Set the address (cached; free in inline mode).
    pub async fn set_address(&self, address: [u8; 5]) -> Result<(), LinkError> {
        let (cur, inline) = {
            let s = self.settings.borrow();
            (s.address, s.inline)
        };
        if cur != address && inline == InlineMode::Off {
            self.command(RadioCommand::SetAddress(RadioAddress(address))).await?;
        }
        self.settings.borrow_mut().address = address;
        Ok(())
    }

    /// Set the auto-retransmit count (cached).
    pub async fn set_arc(&self, arc: Arc) -> Result<(), LinkError> {
        if self.settings.borrow().arc != arc {
            self.command(RadioCommand::SetArc(arc)).await?;
            self.settings.borrow_mut().arc = arc;
        }
        Ok(())
    }

    /// One radio transaction: send `payload` (≤ 32 bytes), return the ack as the codec decodes
    /// it, except that a status with "invalid settings" is no ack.
    pub async fn send_packet(&self, payload: &[u8]) -> Result<Ack, LinkError> {
        let s = self.settings.borrow().clone();
        let payload = &payload[..payload.len().min(32)];
        let out = match s.inline {
            InlineMode::Off => payload.to_vec(),
            _ => InlineSettings {
                datarate: s.datarate,
                ack_enable: s.ack,
                channel: RadioChannel::new(s.channel)?,
                address: RadioAddress(s.address),
            }
            .encode_out(payload)?,
        };
        self.transport.bulk_out(EP, &out).await?;
        for _ in 0..8 {
            let r = timeout(&*self.clock, self.transfer_timeout, self.transport.bulk_in(EP, IN_LEN)).await;
            let data = match r {
                Some(r) => r?,
                None => {
                    self.transport.abort_pending().await?;
                    self.drop_late_answer().await?;
                    return Err(LinkError::TransferTimeout(self.transfer_timeout));
                }
            };
            let ack = match s.inline {
                InlineMode::Off => Ack::decode_legacy(&data),
                // Longer than any inline reply: a sniffed packet; read again. (Shorter ones
                // cannot come after `Crazyradio::open`'s sync.)
                _ if data.len() > MAX_INLINE_IN => continue,
                mode => Ack::decode_inline(&data, mode),
            };
            return ack.map(no_ack_if_invalid_settings).map_err(|_| LinkError::MalformedAck(data.len()));
        }
        Err(LinkError::MalformedAck(IN_LEN))
    }

    /// Host scan (radio spec §1.6/§2.6): for each rate and channel send
    /// `[0xFF]` with ARC 1, return the URIs that acked. Restores the settings.
    pub async fn scan(
        &self,
        address: [u8; 5],
        rates: &[DataRate],
        channels: std::ops::RangeInclusive<u8>,
    ) -> Result<Vec<RadioUri>, LinkError> {
        let saved = self.settings.borrow().clone();
        self.set_arc(Arc::new(1)?).await?;
        self.set_address(address).await?;
        let mut found = Vec::new();
        for &rate in rates {
            self.set_datarate(rate).await?;
            for ch in channels.clone() {
                self.set_channel(ch).await?;
                if self.send_packet(&NULL_PACKET).await?.received() {
                    found.push(RadioUri { channel: ch, datarate: rate, address, ..RadioUri::default() });
                }
            }
        }
        self.set_arc(saved.arc).await?;
        self.set_address(saved.address).await?;
        self.set_datarate(saved.datarate).await?;
        self.set_channel(saved.channel).await?;
        Ok(found)
    }

    /// Does a Crazyflie answer on `uri`? Sends `[0xFF, 0xFF, 0xFF]` once (radio spec §2.6).
    pub async fn probe(&self, uri: &RadioUri) -> Result<bool, LinkError> {
        self.set_address(uri.address).await?;
        self.set_datarate(uri.datarate).await?;
        self.set_channel(uri.channel).await?;
        Ok(self.send_packet(&URI_PROBE).await?.received())
    }
}

impl Crazyradio {
    /// Which dongle this is (PA or 2.0), from its descriptors; by bcdDevice alone when the
    /// product string is missing (WebUSB's `productName` can be empty).
    pub fn kind(&self) -> RadioKind {
        let info = self.transport.device_info();
        let name = Some(info.product.as_str()).filter(|p| !p.is_empty());
        RadioKind::from_descriptors(name, info.bcd_device)
    }

    /// Data rates and highest channel this dongle can use for scanning.
    pub fn scan_plan(&self) -> (Vec<DataRate>, u8) {
        let kind = self.kind();
        let rates = [
            (DataRate::Rate250K, DataRate::Rate250K),
            (DataRate::Rate1M, DataRate::Rate1M),
            (DataRate::Rate2M, DataRate::Rate2M),
        ]
        .into_iter()
        .filter(|(_, r)| kind.supports_data_rate(*r))
        .map(|(d, _)| d)
        .collect();
        (rates, kind.max_channel())
    }
}

/// Open the dongle and scan every channel and data rate it supports for
/// Crazyflies on `address` (radio spec §2.6). Returns the URIs that acked,
/// sorted by rate then channel.
pub async fn scan_for_crazyflies(
    transport: Rc<dyn UsbTransport>,
    clock: SharedClock,
    address: [u8; 5],
) -> Result<Vec<RadioUri>, LinkError> {
    let radio = Crazyradio::open(transport, clock, &RadioConfig { address, ..Default::default() }).await?;
    let (rates, max_channel) = radio.scan_plan();
    radio.scan(address, &rates, 0..=max_channel).await
}

/// A Crazyradio 2.0 asked for a channel above 100 or 250K answers with the "invalid settings"
/// status bit (inline mode only): nothing was sent, so it is no ack, whatever the other bits say.
fn no_ack_if_invalid_settings(ack: Ack) -> Ack {
    if ack.status.invalid_settings {
        Ack::default()
    } else {
        ack
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lhgeo_crazyflie_protocol::crtp::CrtpPacket;
    use lhgeo_crazyflie_protocol::usb::AckStatus;

    #[test]
    fn an_ack_with_invalid_settings_is_no_ack_and_any_other_is_kept() {
        let status = AckStatus { received: true, power_detector: true, invalid_settings: false, retry: 3 };
        let ack = Ack { status, rssi_dbm: Some(-60), payload: CrtpPacket::null().to_bytes() };
        assert_eq!(no_ack_if_invalid_settings(ack.clone()), ack);
        let invalid = Ack { status: AckStatus { invalid_settings: true, ..status }, ..ack };
        assert_eq!(no_ack_if_invalid_settings(invalid), Ack::default());
        assert!(!Ack::default().received());
    }
}
