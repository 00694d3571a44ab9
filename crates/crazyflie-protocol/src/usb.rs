//! Crazyradio PA / 2.0 USB: typed vendor requests, the ack status byte, the
//! Crazyradio 2.0 inline-settings framing, and the Crazyflie's own USB mode request.
//!
//! All vendor requests are device-recipient: bmRequestType `0x40` (OUT) or `0xC0` (IN).
//! [`RadioCommand::to_control`] produces a [`ControlOut`]; the link layer performs it
//! (WebUSB `controlTransferOut({requestType:"vendor", recipient:"device", request, value, index}, data)`).
//! [`RadioCommand::decode`] is the device-side inverse, for the simulated dongle.
//!
//! Legacy data path: bulk OUT = raw ESB payload (1..=32 bytes), bulk IN (only when
//! ack is enabled) = `[status, ack payload 0..=32]`:
//!
//! ```text
//! status:  r r r r 0 0 p a     a = ack received, p = power detector ("strong signal"),
//!                              rrrr = retransmissions (0..=15); no ack => single 0x00
//! ```
//!
//! Inline mode (Crazyradio 2.0 ≥ 5.1), OUT:
//!
//! ```text
//! [len = 8 + n] [0b000a00rr] [channel] [addr0..addr4] [payload n ≤ 32]
//!                   │    └── datarate 0/1/2
//!                   └─────── ack enable (bit 4)
//! ```
//!
//! IN (one for every OUT): mode 1 `[len = 2 + n, status, payload]`, mode 2 (RSSI, ≥ 5.3)
//! `[len = 3 + n, status, rssi (-dBm), payload]`; status bit 2 = invalid settings.

use crate::error::{ProtocolError, Result};
use crate::wire::{check_max, Reader};

/// The oldest Crazyradio firmware the link drives, as bcdDevice (0.50).
pub const MIN_CRAZYRADIO_BCD: u16 = 0x0050;
/// Crazyradio (PA and 2.0) USB vendor id.
pub const CRAZYRADIO_VID: u16 = 0x1915;
/// Crazyradio (PA and 2.0) USB product id.
pub const CRAZYRADIO_PID: u16 = 0x7777;
/// Crazyflie 2.x direct USB vendor id (ST's generic VCP id: also check the manufacturer).
pub const CRAZYFLIE_VID: u16 = 0x0483;
/// Crazyflie 2.x direct USB product id.
pub const CRAZYFLIE_PID: u16 = 0x5740;
/// Manufacturer string of the Crazyflie USB device.
pub const CRAZYFLIE_MANUFACTURER: &str = "Bitcraze AB";
/// Interface to claim on both devices.
pub const INTERFACE: u8 = 0;
/// Bulk endpoint number (OUT `0x01`, IN `0x81`) on both devices.
pub const ENDPOINT: u8 = 1;
/// Bulk packet size.
pub const MAX_USB_PACKET: usize = 64;
/// bmRequestType of vendor device-recipient OUT requests.
pub const REQUEST_TYPE_VENDOR_OUT: u8 = 0x40;
/// bmRequestType of vendor device-recipient IN requests.
pub const REQUEST_TYPE_VENDOR_IN: u8 = 0xC0;
/// Maximum ESB payload (one radio packet).
pub const MAX_ESB_PAYLOAD: usize = 32;
/// Length of the inline-mode OUT header.
pub const INLINE_OUT_HEADER: usize = 8;
/// An IN transfer longer than this in inline mode is a stale sniffer packet.
pub const MAX_INLINE_IN: usize = 35;

/// bRequest codes of the Crazyradio (PA-only raw register pokes `0x30..=0x40` omitted,
/// except `0x30` which is packet-loss simulation on 2.0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
#[non_exhaustive]
pub enum RadioRequest {
    /// Channel 0..=125 (wValue).
    SetRadioChannel = 0x01,
    /// 5-byte address (data stage).
    SetRadioAddress = 0x02,
    /// 0 = 250K, 1 = 1M, 2 = 2M (wValue).
    SetDataRate = 0x03,
    /// 0..=3 (wValue).
    SetRadioPower = 0x04,
    /// Auto-retransmit delay or ack payload length (wValue).
    SetRadioArd = 0x05,
    /// Auto-retransmit count 0..=15 (wValue).
    SetRadioArc = 0x06,
    /// 0 = no ack (broadcast), otherwise wait for acks.
    AckEnable = 0x10,
    /// Continuous carrier test mode.
    SetContCarrier = 0x20,
    /// OUT: start a scan (wValue start, wIndex stop, data packet); IN: get results.
    ScanChannels = 0x21,
    /// Inline-settings mode (2.0 ≥ 5.1).
    SetInlineMode = 0x23,
    /// 0 normal PTX, 1 sniffer (2.0 ≥ 5.4).
    SetRadioMode = 0x24,
    /// Sniffer address (2.0 ≥ 5.4).
    SetSnifferAddress = 0x25,
    /// IN: sniffer drop count u32 (2.0 ≥ 5.4).
    GetSnifferDropCount = 0x26,
    /// 2 bytes [packet loss %, ack loss %] (2.0 ≥ 5.0 only; a register poke on the PA!).
    SetPacketLossSimulation = 0x30,
    /// Reboot into the bootloader (the dongle disappears).
    LaunchBootloader = 0xFF,
}

/// A vendor device-recipient control OUT transfer (bmRequestType `0x40`).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ControlOut {
    /// bRequest.
    #[doc(alias = "bRequest")]
    pub request: u8,
    /// wValue.
    #[doc(alias = "wValue")]
    pub value: u16,
    /// wIndex.
    #[doc(alias = "wIndex")]
    pub index: u16,
    /// Data stage (may be empty).
    pub data: Vec<u8>,
}

/// A vendor device-recipient control IN transfer (bmRequestType `0xC0`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ControlIn {
    /// bRequest.
    #[doc(alias = "bRequest")]
    pub request: u8,
    /// wValue.
    #[doc(alias = "wValue")]
    pub value: u16,
    /// wIndex.
    #[doc(alias = "wIndex")]
    pub index: u16,
    /// wLength.
    #[doc(alias = "wLength")]
    pub length: u16,
}

/// A radio channel 0..=125 (2400 + n MHz). Crazyradio 2.0 only acks on 0..=100.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RadioChannel(u8);

impl RadioChannel {
    /// Highest channel (PA).
    pub const MAX: u8 = 125;
    /// Highest channel usable on a Crazyradio 2.0.
    pub const MAX_CR2: u8 = 100;
    /// Crazyflie default channel 80.
    pub const CRAZYFLIE_DEFAULT: RadioChannel = RadioChannel(80);
    /// Dongle power-on default channel 2.
    pub const DONGLE_DEFAULT: RadioChannel = RadioChannel(2);
    /// A channel the Crazyradio 2.0 accepts but never transmits on (above [`Self::MAX_CR2`]):
    /// an OUT there gets the "not sent" answer of [`Ack::not_transmitted`] at once
    /// (crazyradio2-firmware src/esb.c esb_set_channel() ignores it, src/legacy_usb.c
    /// usb_thread() does not send).
    pub const NOT_TRANSMITTED_CR2: RadioChannel = RadioChannel(Self::MAX_CR2 + 1);

    /// A channel; `Err` above 125.
    pub fn new(n: u8) -> Result<RadioChannel> {
        if n <= Self::MAX {
            Ok(RadioChannel(n))
        } else {
            Err(ProtocolError::OutOfRange { what: "radio channel", value: n.into(), min: 0, max: Self::MAX.into() })
        }
    }

    /// The channel number.
    pub fn get(self) -> u8 {
        self.0
    }
}

impl From<RadioChannel> for u8 {
    fn from(c: RadioChannel) -> u8 {
        c.0
    }
}

/// A 5-byte radio address, in URI/wire order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RadioAddress(pub [u8; 5]);

impl Default for RadioAddress {
    fn default() -> Self {
        RadioAddress::DEFAULT
    }
}

impl RadioAddress {
    /// `E7E7E7E7E7`, the default of dongle and Crazyflie.
    pub const DEFAULT: RadioAddress = RadioAddress([0xE7; 5]);

    /// Parses up to 10 hex digits (left-padded with 0), as in a `radio://` URI.
    pub fn from_hex(s: &str) -> Result<RadioAddress> {
        if s.is_empty() || s.len() > 10 || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(ProtocolError::InvalidString { what: "radio address" });
        }
        let v = u64::from_str_radix(s, 16).map_err(|_| ProtocolError::InvalidString { what: "radio address" })?;
        let b = v.to_be_bytes();
        Ok(RadioAddress([b[3], b[4], b[5], b[6], b[7]]))
    }

    /// Upper-case 10-digit hex form.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02X}")).collect()
    }
}

/// Air data rate (wValue of SET_DATA_RATE, bits 0–1 of the inline settings byte).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum DataRate {
    /// 250 kbit/s (PA only; Crazyradio 2.0 reports every packet "not acked").
    Rate250K = 0,
    /// 1 Mbit/s.
    Rate1M = 1,
    /// 2 Mbit/s (default).
    #[default]
    Rate2M = 2,
}

impl DataRate {
    /// URI spelling: `250K`, `1M`, `2M`.
    pub fn as_str(self) -> &'static str {
        match self {
            DataRate::Rate250K => "250K",
            DataRate::Rate1M => "1M",
            DataRate::Rate2M => "2M",
        }
    }

    /// Parses the URI spelling (case-insensitive).
    pub fn from_uri(s: &str) -> Result<DataRate> {
        match s.to_ascii_uppercase().as_str() {
            "250K" => Ok(DataRate::Rate250K),
            "1M" => Ok(DataRate::Rate1M),
            "2M" => Ok(DataRate::Rate2M),
            _ => Err(ProtocolError::InvalidString { what: "data rate" }),
        }
    }
}

impl TryFrom<u16> for DataRate {
    type Error = ProtocolError;
    fn try_from(v: u16) -> Result<DataRate> {
        Ok(match v {
            0 => DataRate::Rate250K,
            1 => DataRate::Rate1M,
            2 => DataRate::Rate2M,
            _ => return Err(ProtocolError::OutOfRange { what: "data rate", value: v.into(), min: 0, max: 2 }),
        })
    }
}

/// Transmit power (wValue of SET_RADIO_POWER).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum Power {
    /// −18 dBm.
    Minus18Dbm = 0,
    /// −12 dBm.
    Minus12Dbm = 1,
    /// −6 dBm.
    Minus6Dbm = 2,
    /// 0 dBm (default).
    #[default]
    ZeroDbm = 3,
}

impl TryFrom<u16> for Power {
    type Error = ProtocolError;
    fn try_from(v: u16) -> Result<Power> {
        Ok(match v {
            0 => Power::Minus18Dbm,
            1 => Power::Minus12Dbm,
            2 => Power::Minus6Dbm,
            3 => Power::ZeroDbm,
            _ => return Err(ProtocolError::OutOfRange { what: "radio power", value: v.into(), min: 0, max: 3 }),
        })
    }
}

/// Auto-retransmit delay setting (wValue of SET_RADIO_ARD).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Ard {
    /// Delay step 0..=15: (step + 1) × 250 µs. wValue = step.
    Delay(u8),
    /// Delay long enough for an ack payload of 0..=32 bytes. wValue = `0x80 | len`.
    AckPayload(u8),
}

impl Default for Ard {
    /// `0xA0`: 32-byte ack payload.
    fn default() -> Self {
        Ard::AckPayload(32)
    }
}

impl Ard {
    fn value(self) -> Result<u16> {
        match self {
            Ard::Delay(s) if s <= 15 => Ok(s.into()),
            Ard::Delay(s) => {
                Err(ProtocolError::OutOfRange { what: "ARD delay step", value: s.into(), min: 0, max: 15 })
            }
            Ard::AckPayload(n) if n <= 32 => Ok(0x80 | u16::from(n)),
            Ard::AckPayload(n) => {
                Err(ProtocolError::OutOfRange { what: "ARD ack payload", value: n.into(), min: 0, max: 32 })
            }
        }
    }

    fn from_value(v: u16) -> Result<Ard> {
        let err = ProtocolError::OutOfRange { what: "ARD", value: v.into(), min: 0, max: 0xA0 };
        let b = u8::try_from(v).map_err(|_| err.clone())?;
        if b & 0x80 != 0 {
            let n = b & 0x7F;
            if n <= 32 {
                Ok(Ard::AckPayload(n))
            } else {
                Err(err)
            }
        } else if b <= 15 {
            Ok(Ard::Delay(b))
        } else {
            Err(err)
        }
    }
}

/// Auto-retransmit count 0..=15 (default 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Arc(u8);

impl Default for Arc {
    fn default() -> Self {
        Arc(3)
    }
}

impl Arc {
    /// A retransmit count; `Err` above 15.
    pub fn new(n: u8) -> Result<Arc> {
        if n <= 15 {
            Ok(Arc(n))
        } else {
            Err(ProtocolError::OutOfRange { what: "ARC", value: n.into(), min: 0, max: 15 })
        }
    }

    /// The count.
    pub fn get(self) -> u8 {
        self.0
    }
}

/// Inline-settings mode (wValue of SET_INLINE_MODE).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum InlineMode {
    /// Legacy framing (default; the only mode of a PA).
    #[default]
    Off = 0,
    /// Inline header on every transfer (2.0 ≥ 5.1).
    On = 1,
    /// Inline header plus RSSI byte in every IN (2.0 ≥ 5.3).
    OnWithRssi = 2,
}

impl InlineMode {
    /// `true` for [`InlineMode::On`] and [`InlineMode::OnWithRssi`].
    pub fn is_on(self) -> bool {
        self != InlineMode::Off
    }
}

/// Radio mode (wValue of SET_RADIO_MODE, 2.0 ≥ 5.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum RadioMode {
    /// Normal PTX (default).
    #[default]
    Normal = 0,
    /// Sniffer: continuous RX, unsolicited IN packets.
    Sniffer = 1,
}

/// Which dongle is attached, from its USB descriptors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RadioKind {
    /// Crazyradio PA (nRF24LU1+), bcdDevice `0x00xx` (or `0x99xx` for dev builds).
    Pa {
        /// bcdDevice, e.g. `0x0053` for 0.53.
        bcd_device: u16,
    },
    /// Crazyradio 2.0 (nRF52840), bcdDevice `major.minor` BCD, e.g. `0x0504` for 5.4.
    Cr2 {
        /// bcdDevice.
        bcd_device: u16,
    },
}

impl RadioKind {
    /// Classifies a Crazyradio from `productName` (if known) and bcdDevice.
    pub fn from_descriptors(product_name: Option<&str>, bcd_device: u16) -> RadioKind {
        let by_name = product_name.map(|p| p.contains("2.0"));
        let major = bcd_device >> 8;
        let cr2 = by_name.unwrap_or(major >= 1 && major != 0x99);
        if cr2 {
            RadioKind::Cr2 { bcd_device }
        } else {
            RadioKind::Pa { bcd_device }
        }
    }

    /// Crazyradio 2.0 firmware version `(major, minor)` decoded from BCD, `None` for a PA.
    pub fn cr2_version(self) -> Option<(u8, u8)> {
        match self {
            RadioKind::Cr2 { bcd_device } => {
                let bcd = |b: u16| ((b >> 4) & 0xF) * 10 + (b & 0xF);
                Some((bcd(bcd_device >> 8) as u8, bcd(bcd_device & 0xFF) as u8))
            }
            RadioKind::Pa { .. } => None,
        }
    }

    fn cr2_at_least(self, major: u8, minor: u8) -> bool {
        self.cr2_version().is_some_and(|v| v >= (major, minor))
    }

    /// Highest channel on which the dongle can get acks.
    pub fn max_channel(self) -> u8 {
        match self {
            RadioKind::Pa { .. } => RadioChannel::MAX,
            RadioKind::Cr2 { .. } => RadioChannel::MAX_CR2,
        }
    }

    /// `true` if the data rate works (2.0 has no 250K).
    pub fn supports_data_rate(self, rate: DataRate) -> bool {
        !(matches!(self, RadioKind::Cr2 { .. }) && rate == DataRate::Rate250K)
    }

    /// `true` if SET_INLINE_MODE with `mode` is known to be accepted (the driver may still
    /// just try: a STALL is harmless).
    pub fn supports_inline_mode(self, mode: InlineMode) -> bool {
        match mode {
            InlineMode::Off => true,
            InlineMode::On => self.cr2_at_least(5, 1),
            InlineMode::OnWithRssi => self.cr2_at_least(5, 3),
        }
    }

    /// `true` if SET_RADIO_MODE, and so sniffer mode, exists (2.0 ≥ 5.4): only such a dongle
    /// can have been left sniffing by another program.
    pub fn supports_sniffer_mode(self) -> bool {
        self.cr2_at_least(5, 4)
    }

    /// `true` if SET_PACKET_LOSS_SIMULATION exists (2.0 ≥ 5.0). On a PA the same code is a
    /// raw register poke, so [`RadioCommand::to_control`] refuses it there.
    pub fn supports_packet_loss_simulation(self) -> bool {
        self.cr2_at_least(5, 0)
    }
}

/// A typed Crazyradio configuration request (all OUT).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum RadioCommand {
    /// SET_RADIO_CHANNEL. (2.0: turns inline mode off.)
    SetChannel(RadioChannel),
    /// SET_RADIO_ADDRESS. (2.0: turns inline mode off.)
    SetAddress(RadioAddress),
    /// SET_DATA_RATE. (2.0: turns inline mode off.)
    SetDataRate(DataRate),
    /// SET_RADIO_POWER.
    SetPower(Power),
    /// SET_RADIO_ARD (ignored by 2.0).
    SetArd(Ard),
    /// SET_RADIO_ARC.
    SetArc(Arc),
    /// ACK_ENABLE. (2.0: turns inline mode and RSSI off.)
    SetAckEnable(bool),
    /// SET_CONT_CARRIER (test mode; `false` in every reset sequence).
    SetContCarrier(bool),
    /// START_SCAN_CHANNELS: firmware scan from `start` to `stop` sending `packet` (1..=32 bytes).
    StartScanChannels {
        /// First channel.
        start: RadioChannel,
        /// Last channel.
        stop: RadioChannel,
        /// Packet to send on each channel, e.g. `[0xFF]`.
        packet: Vec<u8>,
    },
    /// SET_INLINE_MODE (STALLs on a PA and on older 2.0 firmware; harmless).
    SetInlineMode(InlineMode),
    /// SET_RADIO_MODE (STALLs on a PA; harmless).
    SetRadioMode(RadioMode),
    /// SET_PACKET_LOSS_SIMULATION (2.0 ≥ 5.0 only), percentages 0..=100.
    SetPacketLossSimulation {
        /// Percentage of uplink packets dropped.
        packet_loss_percent: u8,
        /// Percentage of acks dropped.
        ack_loss_percent: u8,
    },
}

impl RadioCommand {
    /// The full configuration of the §1.7 reset sequence, in order, without the
    /// surrounding drains and the final inline-mode attempts.
    pub fn reset_sequence(channel: RadioChannel, address: RadioAddress) -> Vec<RadioCommand> {
        vec![
            RadioCommand::SetRadioMode(RadioMode::Normal),
            RadioCommand::SetDataRate(DataRate::Rate2M),
            RadioCommand::SetChannel(channel),
            RadioCommand::SetContCarrier(false),
            RadioCommand::SetAddress(address),
            RadioCommand::SetPower(Power::ZeroDbm),
            RadioCommand::SetArc(Arc::default()),
            RadioCommand::SetArd(Ard::default()),
            RadioCommand::SetAckEnable(true),
        ]
    }

    /// The control transfer for this command on `radio`. `Err` for values out of range
    /// and for requests the radio would misinterpret (packet-loss simulation on a PA).
    pub fn to_control(&self, radio: RadioKind) -> Result<ControlOut> {
        let simple = |r: RadioRequest, value: u16| ControlOut { request: r as u8, value, index: 0, data: Vec::new() };
        Ok(match self {
            RadioCommand::SetChannel(c) => simple(RadioRequest::SetRadioChannel, c.0.into()),
            RadioCommand::SetAddress(a) => {
                ControlOut { request: RadioRequest::SetRadioAddress as u8, value: 0, index: 0, data: a.0.to_vec() }
            }
            RadioCommand::SetDataRate(r) => simple(RadioRequest::SetDataRate, *r as u16),
            RadioCommand::SetPower(p) => simple(RadioRequest::SetRadioPower, *p as u16),
            RadioCommand::SetArd(a) => simple(RadioRequest::SetRadioArd, a.value()?),
            RadioCommand::SetArc(a) => simple(RadioRequest::SetRadioArc, a.0.into()),
            RadioCommand::SetAckEnable(on) => simple(RadioRequest::AckEnable, (*on).into()),
            RadioCommand::SetContCarrier(on) => simple(RadioRequest::SetContCarrier, (*on).into()),
            RadioCommand::StartScanChannels { start, stop, packet } => {
                if packet.is_empty() {
                    return Err(ProtocolError::Truncated { what: "scan packet", expected: 1, got: 0 });
                }
                check_max("scan packet", MAX_ESB_PAYLOAD, packet.len())?;
                ControlOut {
                    request: RadioRequest::ScanChannels as u8,
                    value: start.0.into(),
                    index: stop.0.into(),
                    data: packet.clone(),
                }
            }
            RadioCommand::SetInlineMode(m) => simple(RadioRequest::SetInlineMode, *m as u16),
            RadioCommand::SetRadioMode(m) => simple(RadioRequest::SetRadioMode, *m as u16),
            RadioCommand::SetPacketLossSimulation { packet_loss_percent, ack_loss_percent } => {
                if !radio.supports_packet_loss_simulation() {
                    return Err(ProtocolError::Unsupported { what: "SET_PACKET_LOSS_SIMULATION" });
                }
                for (what, v) in [("packet loss %", *packet_loss_percent), ("ack loss %", *ack_loss_percent)] {
                    if v > 100 {
                        return Err(ProtocolError::OutOfRange { what, value: v.into(), min: 0, max: 100 });
                    }
                }
                ControlOut {
                    request: RadioRequest::SetPacketLossSimulation as u8,
                    value: 0,
                    index: 0,
                    data: vec![*packet_loss_percent, *ack_loss_percent],
                }
            }
        })
    }

    /// Device side: decodes a control OUT as a Crazyradio `radio` would. `Err` for requests
    /// the dongle STALLs or ignores (unknown request, value out of range, wrong data length).
    pub fn decode(c: &ControlOut, radio: RadioKind) -> Result<RadioCommand> {
        let v = c.value;
        let no_data = || -> Result<()> { check_max("vendor request data", 0, c.data.len()) };
        let byte = |what: &'static str, max: u16| -> Result<u8> {
            if v <= max {
                Ok(v as u8)
            } else {
                Err(ProtocolError::OutOfRange { what, value: v.into(), min: 0, max: max.into() })
            }
        };
        let is_pa = matches!(radio, RadioKind::Pa { .. });
        Ok(match c.request {
            0x01 => {
                no_data()?;
                RadioCommand::SetChannel(RadioChannel(byte("radio channel", RadioChannel::MAX.into())?))
            }
            0x02 => {
                let a: [u8; 5] = c.data.as_slice().try_into().map_err(|_| ProtocolError::OutOfRange {
                    what: "address length",
                    value: c.data.len() as u64,
                    min: 5,
                    max: 5,
                })?;
                RadioCommand::SetAddress(RadioAddress(a))
            }
            0x03 => {
                no_data()?;
                RadioCommand::SetDataRate(DataRate::try_from(v)?)
            }
            0x04 => {
                no_data()?;
                RadioCommand::SetPower(Power::try_from(v)?)
            }
            0x05 => {
                no_data()?;
                RadioCommand::SetArd(Ard::from_value(v)?)
            }
            0x06 => {
                no_data()?;
                RadioCommand::SetArc(Arc((v & 0x0F) as u8))
            }
            0x10 => {
                no_data()?;
                RadioCommand::SetAckEnable(v != 0)
            }
            0x20 => {
                no_data()?;
                RadioCommand::SetContCarrier(v != 0)
            }
            0x21 => {
                let start = RadioChannel(byte("scan start", RadioChannel::MAX.into())?);
                let stop = RadioChannel::new(u8::try_from(c.index).unwrap_or(u8::MAX))?;
                if c.data.is_empty() {
                    return Err(ProtocolError::Truncated { what: "scan packet", expected: 1, got: 0 });
                }
                check_max("scan packet", MAX_ESB_PAYLOAD, c.data.len())?;
                RadioCommand::StartScanChannels { start, stop, packet: c.data.clone() }
            }
            0x23 if !is_pa => {
                no_data()?;
                RadioCommand::SetInlineMode(match byte("inline mode", 2)? {
                    0 => InlineMode::Off,
                    1 => InlineMode::On,
                    _ => InlineMode::OnWithRssi,
                })
            }
            0x24 if !is_pa => {
                no_data()?;
                RadioCommand::SetRadioMode(if byte("radio mode", 1)? == 0 {
                    RadioMode::Normal
                } else {
                    RadioMode::Sniffer
                })
            }
            0x30 if !is_pa => {
                let [p, a]: [u8; 2] = c.data.as_slice().try_into().map_err(|_| ProtocolError::OutOfRange {
                    what: "packet loss data length",
                    value: c.data.len() as u64,
                    min: 2,
                    max: 2,
                })?;
                RadioCommand::SetPacketLossSimulation { packet_loss_percent: p, ack_loss_percent: a }
            }
            found => return Err(ProtocolError::UnexpectedByte { what: "Crazyradio vendor request", offset: 1, found }),
        })
    }
}

/// GET_SCAN_CHANNELS control IN (wLength 64).
pub fn get_scan_channels_request() -> ControlIn {
    ControlIn { request: RadioRequest::ScanChannels as u8, value: 0, index: 0, length: 64 }
}

/// Decodes a GET_SCAN_CHANNELS reply. A reply longer than 63 bytes is the known firmware
/// bug for an empty result (crazyradio-firmware #9) and yields no channels.
pub fn decode_scan_channels(data: &[u8]) -> Vec<RadioChannel> {
    if data.len() > 63 {
        return Vec::new();
    }
    data.iter().filter_map(|&c| RadioChannel::new(c).ok()).collect()
}

/// The ack status byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct AckStatus {
    /// Bit 0: an ack was received.
    pub received: bool,
    /// Bit 1: "power detector", signal stronger than about −64 dBm.
    pub power_detector: bool,
    /// Bit 2 (inline mode only): invalid settings (datarate 0 or channel > 100 on 2.0).
    pub invalid_settings: bool,
    /// Bits 4–7: retransmissions before success, 0..=15.
    pub retry: u8,
}

impl AckStatus {
    /// Decodes a status byte (reserved bit 3 ignored).
    pub fn from_byte(b: u8) -> AckStatus {
        AckStatus {
            received: b & 0x01 != 0,
            power_detector: b & 0x02 != 0,
            invalid_settings: b & 0x04 != 0,
            retry: b >> 4,
        }
    }

    /// Encodes the status byte (retry masked to 4 bits).
    pub fn to_byte(self) -> u8 {
        u8::from(self.received)
            | u8::from(self.power_detector) << 1
            | u8::from(self.invalid_settings) << 2
            | (self.retry & 0x0F) << 4
    }
}

/// Result of one radio transaction.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct Ack {
    /// Status bits.
    pub status: AckStatus,
    /// RSSI of the ack in dBm (negative), only in inline mode 2 and only when acked.
    pub rssi_dbm: Option<i16>,
    /// Ack payload, 0..=32 bytes (empty when not acked).
    pub payload: Vec<u8>,
}

impl Ack {
    /// `true` if the ack was received.
    pub fn received(&self) -> bool {
        self.status.received
    }

    /// Decodes a legacy-mode bulk IN: `[status, payload 0..=32]`.
    pub fn decode_legacy(data: &[u8]) -> Result<Ack> {
        let (&s, payload) =
            data.split_first().ok_or(ProtocolError::Truncated { what: "Crazyradio ack", expected: 1, got: 0 })?;
        check_max("Crazyradio ack", 1 + MAX_ESB_PAYLOAD, data.len())?;
        Ok(Ack { status: AckStatus::from_byte(s), rssi_dbm: None, payload: payload.to_vec() })
    }

    /// Encodes a legacy-mode bulk IN (device side). A non-received ack is the single byte `0x00`.
    pub fn encode_legacy(&self) -> Result<Vec<u8>> {
        if !self.status.received {
            return Ok(vec![0x00]);
        }
        check_max("ack payload", MAX_ESB_PAYLOAD, self.payload.len())?;
        let mut v = vec![self.status.to_byte()];
        v.extend_from_slice(&self.payload);
        Ok(v)
    }

    /// Decodes an inline-mode bulk IN; `mode` must be the inline mode that is on.
    /// `Err(TooLong)` for > 35 bytes (a stale sniffer packet: read again).
    pub fn decode_inline(data: &[u8], mode: InlineMode) -> Result<Ack> {
        check_max("inline ack", MAX_INLINE_IN, data.len())?;
        let mut r = Reader::new("inline ack", data);
        let len = r.u8()?;
        if usize::from(len) != data.len() {
            return Err(ProtocolError::UnexpectedByte { what: "inline ack length", offset: 0, found: len });
        }
        let status = AckStatus::from_byte(r.u8()?);
        let rssi = match mode {
            InlineMode::OnWithRssi => Some(r.u8()?),
            InlineMode::On => None,
            InlineMode::Off => return Err(ProtocolError::Unsupported { what: "inline decode with inline mode off" }),
        };
        let payload = r.rest();
        check_max("inline ack payload", MAX_ESB_PAYLOAD, payload.len())?;
        Ok(Ack { status, rssi_dbm: rssi.filter(|_| status.received).map(|d| -i16::from(d)), payload: payload.to_vec() })
    }

    /// The bulk IN a Crazyradio 2.0 gives for an OUT it did not transmit because of its
    /// settings (channel > 100, or rate 0): legacy `[0x00]`, inline `[2, 0x04]`, inline with
    /// RSSI `[3, 0x04, 0x00]` (crazyradio2-firmware src/legacy_usb.c usb_thread(), the branch
    /// for settings it does not handle). A sniffed packet is never this short
    /// ([`SnifferPacket::HEADER`] bytes at least), although one with ≤ 28 payload bytes frames
    /// like an inline ack; so after an OUT on [`RadioChannel::NOT_TRANSMITTED_CR2`], these
    /// bytes mark where the answers to the host's own OUTs begin.
    pub fn not_transmitted(mode: InlineMode) -> Vec<u8> {
        let ack =
            Ack { status: AckStatus { invalid_settings: mode.is_on(), ..AckStatus::default() }, ..Ack::default() };
        match mode {
            InlineMode::Off => ack.encode_legacy(),
            mode => ack.encode_inline(mode),
        }
        .unwrap_or_default()
    }

    /// Encodes an inline-mode bulk IN (device side).
    pub fn encode_inline(&self, mode: InlineMode) -> Result<Vec<u8>> {
        check_max("ack payload", MAX_ESB_PAYLOAD, self.payload.len())?;
        let hdr = match mode {
            InlineMode::On => 2,
            InlineMode::OnWithRssi => 3,
            InlineMode::Off => return Err(ProtocolError::Unsupported { what: "inline encode with inline mode off" }),
        };
        let mut v = vec![(hdr + self.payload.len()) as u8, self.status.to_byte()];
        if mode == InlineMode::OnWithRssi {
            let rssi = self.rssi_dbm.unwrap_or(0).unsigned_abs().min(255) as u8;
            v.push(rssi);
        }
        v.extend_from_slice(&self.payload);
        Ok(v)
    }
}

/// The per-packet settings of an inline-mode OUT transfer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct InlineSettings {
    /// Data rate (250K is invalid on 2.0 and flagged "invalid settings").
    pub datarate: DataRate,
    /// Wait for an ack.
    pub ack_enable: bool,
    /// Channel (> 100 is flagged "invalid settings" on 2.0).
    pub channel: RadioChannel,
    /// Address.
    pub address: RadioAddress,
}

impl InlineSettings {
    /// Encodes an inline-mode OUT transfer: 8-byte header then `payload` (≤ 32 bytes).
    pub fn encode_out(&self, payload: &[u8]) -> Result<Vec<u8>> {
        check_max("inline payload", MAX_ESB_PAYLOAD, payload.len())?;
        let mut v = Vec::with_capacity(INLINE_OUT_HEADER + payload.len());
        v.push((INLINE_OUT_HEADER + payload.len()) as u8);
        v.push(self.datarate as u8 | u8::from(self.ack_enable) << 4);
        v.push(self.channel.0);
        v.extend_from_slice(&self.address.0);
        v.extend_from_slice(payload);
        Ok(v)
    }

    /// Device side: decodes an inline-mode OUT transfer into settings and payload.
    pub fn decode_out(data: &[u8]) -> Result<(InlineSettings, &[u8])> {
        let mut r = Reader::new("inline OUT", data);
        let len = r.u8()?;
        if usize::from(len) != data.len() {
            return Err(ProtocolError::UnexpectedByte { what: "inline OUT length", offset: 0, found: len });
        }
        let flags = r.u8()?;
        if flags & !0x13 != 0 {
            return Err(ProtocolError::UnexpectedByte { what: "inline OUT flags", offset: 1, found: flags });
        }
        let datarate = DataRate::try_from(u16::from(flags & 0x03))?;
        let channel = RadioChannel::new(r.u8()?)?;
        let address = RadioAddress(r.array()?);
        let payload = r.rest();
        check_max("inline payload", MAX_ESB_PAYLOAD, payload.len())?;
        Ok((InlineSettings { datarate, ack_enable: flags & 0x10 != 0, channel, address }, payload))
    }
}

/// Where the Crazyflie routes CRTP: the only two values of the Crazyflie USB mode request
/// that this crate can build. (wIndex 2, which reboots the STM32 into DFU, is not representable.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CrazyflieUsbRoute {
    /// Route CRTP back to the radio (wIndex 0; sent when closing).
    Radio,
    /// Route CRTP over USB (wIndex 1; sent after opening).
    Usb,
}

impl CrazyflieUsbRoute {
    /// The control OUT: bRequest `0x01`, wValue `0x01`, wIndex 0 or 1, no data.
    pub fn to_control(self) -> ControlOut {
        ControlOut {
            request: 0x01,
            value: 0x01,
            index: match self {
                CrazyflieUsbRoute::Radio => 0,
                CrazyflieUsbRoute::Usb => 1,
            },
            data: Vec::new(),
        }
    }
}

/// Device side: what a control OUT does to a Crazyflie (the firmware only looks at wIndex).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CrazyflieUsbRequest {
    /// Changes the CRTP route.
    Route(CrazyflieUsbRoute),
    /// wIndex 2: reboot into the STM32 DFU bootloader. A simulator should fail the test.
    DfuReboot,
}

impl CrazyflieUsbRequest {
    /// Decodes a control OUT sent to the Crazyflie. `Err` for bRequest ≠ 1.
    pub fn decode(c: &ControlOut) -> Result<CrazyflieUsbRequest> {
        if c.request != 0x01 {
            return Err(ProtocolError::UnexpectedByte { what: "Crazyflie USB request", offset: 1, found: c.request });
        }
        Ok(match c.index {
            1 => CrazyflieUsbRequest::Route(CrazyflieUsbRoute::Usb),
            2 => CrazyflieUsbRequest::DfuReboot,
            _ => CrazyflieUsbRequest::Route(CrazyflieUsbRoute::Radio),
        })
    }
}

/// A radio packet the Crazyradio 2.0 received in sniffer mode (firmware ≥ 5.4), as it sends
/// it on bulk IN without being asked: `[total length, rssi, pipe, timestamp µs (u32 LE),
/// payload 0..=32]` (crazyradio2-firmware src/legacy_usb.c, the sniffer branch of the USB
/// loop, and src/esb.h `struct esbSnifferPacket_s`). One with a full payload is 39 bytes,
/// longer than any inline ack ([`MAX_INLINE_IN`]).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct SnifferPacket {
    /// RSSI as the radio reports it (dBm, sign dropped).
    pub rssi: u8,
    /// Pipe the packet arrived on (0 or 1).
    pub pipe: u8,
    /// Receive time on the dongle's clock, µs.
    pub timestamp_us: u32,
    /// The ESB payload, 0..=32 bytes.
    pub payload: Vec<u8>,
}

impl SnifferPacket {
    /// Bytes before the payload.
    pub const HEADER: usize = 7;

    /// Encodes the bulk IN (device side).
    pub fn encode(&self) -> Result<Vec<u8>> {
        check_max("sniffer payload", MAX_ESB_PAYLOAD, self.payload.len())?;
        let mut v = vec![(Self::HEADER + self.payload.len()) as u8, self.rssi, self.pipe];
        v.extend_from_slice(&self.timestamp_us.to_le_bytes());
        v.extend_from_slice(&self.payload);
        Ok(v)
    }

    /// Decodes a bulk IN in sniffer mode.
    pub fn decode(data: &[u8]) -> Result<SnifferPacket> {
        check_max("sniffer packet", Self::HEADER + MAX_ESB_PAYLOAD, data.len())?;
        let mut r = Reader::new("sniffer packet", data);
        let len = r.u8()?;
        if usize::from(len) != data.len() {
            return Err(ProtocolError::UnexpectedByte { what: "sniffer packet length", offset: 0, found: len });
        }
        let (rssi, pipe, timestamp_us) = (r.u8()?, r.u8()?, r.u32()?);
        Ok(SnifferPacket { rssi, pipe, timestamp_us, payload: r.rest().to_vec() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sniffer_packets_are_length_rssi_pipe_timestamp_then_payload() {
        let p = SnifferPacket { rssi: 60, pipe: 1, timestamp_us: 0x0102_0304, payload: vec![0xF3, 0x01] };
        let b = p.encode().unwrap();
        assert_eq!(b, vec![9, 60, 1, 0x04, 0x03, 0x02, 0x01, 0xF3, 0x01]);
        assert_eq!(SnifferPacket::decode(&b).unwrap(), p);
        let full = SnifferPacket { payload: vec![0; 32], ..p }.encode().unwrap();
        assert!(full.len() > MAX_INLINE_IN, "a full sniffed packet is longer than any inline ack");
        assert!(matches!(Ack::decode_inline(&full, InlineMode::OnWithRssi), Err(ProtocolError::TooLong { .. })));
        assert!(SnifferPacket::decode(&b[..8]).is_err(), "length byte says 9");
        assert!(SnifferPacket { payload: vec![0; 33], ..Default::default() }.encode().is_err());
    }

    #[test]
    fn a_short_sniffed_packet_frames_like_an_inline_ack_but_never_like_the_not_sent_answer() {
        // A sniffed null packet: [len 8, rssi 60, pipe 0, timestamp 0x04030201, 0xFF].
        let sniffed = [8, 60, 0, 0x01, 0x02, 0x03, 0x04, 0xFF];
        assert!(SnifferPacket::decode(&sniffed).is_ok());
        // The hazard: its length byte fits, so the inline codec cannot refuse it.
        assert!(Ack::decode_inline(&sniffed, InlineMode::OnWithRssi).is_ok());
        assert!(Ack::decode_inline(&sniffed, InlineMode::On).is_ok());
        // The guard: the "not sent" answers are shorter than any sniffed packet.
        assert_eq!(Ack::not_transmitted(InlineMode::OnWithRssi), vec![3, 0x04, 0x00]);
        assert_eq!(Ack::not_transmitted(InlineMode::On), vec![2, 0x04]);
        assert_eq!(Ack::not_transmitted(InlineMode::Off), vec![0x00]);
        for mode in [InlineMode::Off, InlineMode::On, InlineMode::OnWithRssi] {
            assert!(Ack::not_transmitted(mode).len() < SnifferPacket::HEADER);
        }
        assert_eq!(RadioChannel::NOT_TRANSMITTED_CR2.get(), 101);
        assert!(CR2.supports_sniffer_mode());
        assert!(!RadioKind::Cr2 { bcd_device: 0x0503 }.supports_sniffer_mode() && !PA.supports_sniffer_mode());
    }

    const PA: RadioKind = RadioKind::Pa { bcd_device: 0x0053 };
    const CR2: RadioKind = RadioKind::Cr2 { bcd_device: 0x0504 };

    fn ctl(request: u8, value: u16, index: u16, data: &[u8]) -> ControlOut {
        ControlOut { request, value, index, data: data.to_vec() }
    }

    #[test]
    fn radio_kind_from_descriptors() {
        assert_eq!(RadioKind::from_descriptors(Some("Crazyradio PA USB Dongle"), 0x0053), PA);
        assert_eq!(RadioKind::from_descriptors(Some("Crazyradio 2.0"), 0x0504), CR2);
        assert_eq!(RadioKind::from_descriptors(None, 0x0504), CR2);
        assert_eq!(RadioKind::from_descriptors(None, 0x9955), RadioKind::Pa { bcd_device: 0x9955 });
        assert_eq!(CR2.cr2_version(), Some((5, 4)));
        assert_eq!(PA.cr2_version(), None);
        assert!(CR2.supports_inline_mode(InlineMode::OnWithRssi));
        assert!(!PA.supports_inline_mode(InlineMode::On));
        assert!(!RadioKind::Cr2 { bcd_device: 0x0502 }.supports_inline_mode(InlineMode::OnWithRssi));
        assert!(RadioKind::Cr2 { bcd_device: 0x0502 }.supports_inline_mode(InlineMode::On));
        assert!(!CR2.supports_data_rate(DataRate::Rate250K));
        assert_eq!(CR2.max_channel(), 100);
    }

    #[test]
    fn command_vectors() {
        let cases: Vec<(RadioCommand, ControlOut)> = vec![
            (RadioCommand::SetChannel(RadioChannel::new(80).unwrap()), ctl(0x01, 80, 0, &[])),
            (RadioCommand::SetAddress(RadioAddress::DEFAULT), ctl(0x02, 0, 0, &[0xE7; 5])),
            (RadioCommand::SetDataRate(DataRate::Rate2M), ctl(0x03, 2, 0, &[])),
            (RadioCommand::SetPower(Power::ZeroDbm), ctl(0x04, 3, 0, &[])),
            (RadioCommand::SetArd(Ard::AckPayload(32)), ctl(0x05, 0xA0, 0, &[])),
            (RadioCommand::SetArd(Ard::Delay(15)), ctl(0x05, 15, 0, &[])),
            (RadioCommand::SetArc(Arc::new(3).unwrap()), ctl(0x06, 3, 0, &[])),
            (RadioCommand::SetAckEnable(true), ctl(0x10, 1, 0, &[])),
            (RadioCommand::SetContCarrier(false), ctl(0x20, 0, 0, &[])),
            (
                RadioCommand::StartScanChannels {
                    start: RadioChannel::new(0).unwrap(),
                    stop: RadioChannel::new(125).unwrap(),
                    packet: vec![0xFF],
                },
                ctl(0x21, 0, 125, &[0xFF]),
            ),
            (RadioCommand::SetInlineMode(InlineMode::OnWithRssi), ctl(0x23, 2, 0, &[])),
            (RadioCommand::SetRadioMode(RadioMode::Normal), ctl(0x24, 0, 0, &[])),
            (
                RadioCommand::SetPacketLossSimulation { packet_loss_percent: 10, ack_loss_percent: 20 },
                ctl(0x30, 0, 0, &[10, 20]),
            ),
        ];
        for (cmd, expected) in cases {
            let c = cmd.to_control(CR2).unwrap();
            assert_eq!(c, expected, "{cmd:?}");
            assert_eq!(RadioCommand::decode(&c, CR2).unwrap(), cmd);
        }
    }

    #[test]
    fn invalid_commands_rejected() {
        assert!(RadioChannel::new(126).is_err());
        assert!(Arc::new(16).is_err());
        assert!(RadioCommand::SetArd(Ard::Delay(16)).to_control(PA).is_err());
        assert!(RadioCommand::SetArd(Ard::AckPayload(33)).to_control(PA).is_err());
        // packet-loss simulation is a register poke on the PA: refused
        let sim = RadioCommand::SetPacketLossSimulation { packet_loss_percent: 10, ack_loss_percent: 10 };
        assert_eq!(sim.to_control(PA), Err(ProtocolError::Unsupported { what: "SET_PACKET_LOSS_SIMULATION" }));
        assert!(sim.to_control(RadioKind::Cr2 { bcd_device: 0x0204 }).is_err());
        assert!(RadioCommand::SetPacketLossSimulation { packet_loss_percent: 101, ack_loss_percent: 0 }
            .to_control(CR2)
            .is_err());
        let empty_scan = RadioCommand::StartScanChannels {
            start: RadioChannel::new(0).unwrap(),
            stop: RadioChannel::new(1).unwrap(),
            packet: vec![],
        };
        assert!(empty_scan.to_control(PA).is_err());
        // device side: PA stalls the 2.0-only requests, 2.0 stalls values > 2 / >= 2
        assert!(RadioCommand::decode(&ctl(0x23, 1, 0, &[]), PA).is_err());
        assert!(RadioCommand::decode(&ctl(0x23, 3, 0, &[]), CR2).is_err());
        assert!(RadioCommand::decode(&ctl(0x24, 2, 0, &[]), CR2).is_err());
        assert!(RadioCommand::decode(&ctl(0x01, 126, 0, &[]), PA).is_err());
        assert!(RadioCommand::decode(&ctl(0x02, 0, 0, &[1, 2, 3]), CR2).is_err());
        assert!(RadioCommand::decode(&ctl(0x77, 0, 0, &[]), CR2).is_err());
        assert!(RadioCommand::decode(&ctl(0x30, 0, 0, &[1, 2]), PA).is_err());
    }

    #[test]
    fn reset_sequence_order() {
        let seq = RadioCommand::reset_sequence(RadioChannel::CRAZYFLIE_DEFAULT, RadioAddress::DEFAULT);
        let reqs: Vec<u8> = seq.iter().map(|c| c.to_control(PA).unwrap().request).collect();
        assert_eq!(reqs, vec![0x24, 0x03, 0x01, 0x20, 0x02, 0x04, 0x06, 0x05, 0x10]);
    }

    #[test]
    fn data_rate_uri() {
        for r in [DataRate::Rate250K, DataRate::Rate1M, DataRate::Rate2M] {
            assert_eq!(DataRate::from_uri(r.as_str()).unwrap(), r);
        }
        assert_eq!(DataRate::from_uri("2m").unwrap(), DataRate::Rate2M);
        assert!(DataRate::from_uri("3M").is_err());
    }

    #[test]
    fn address_hex() {
        assert_eq!(RadioAddress::from_hex("E7E7E7E7E7").unwrap(), RadioAddress::DEFAULT);
        assert_eq!(RadioAddress::from_hex("1").unwrap(), RadioAddress([0, 0, 0, 0, 1]));
        assert_eq!(RadioAddress::from_hex("0102030405").unwrap().0, [1, 2, 3, 4, 5]);
        assert_eq!(RadioAddress([0xAB, 0, 1, 2, 0xFF]).to_hex(), "AB000102FF");
        assert!(RadioAddress::from_hex("").is_err());
        assert!(RadioAddress::from_hex("E7E7E7E7E7E").is_err());
        assert!(RadioAddress::from_hex("G7").is_err());
        assert!(RadioAddress::from_hex("+1").is_err());
    }

    #[test]
    fn legacy_ack_vectors() {
        // the spec's runtime trace: IN [01 F3] => ack, 1-byte payload (empty safelink ack)
        let a = Ack::decode_legacy(&[0x01, 0xF3]).unwrap();
        assert!(a.received());
        assert_eq!(a.payload, vec![0xF3]);
        assert_eq!(a.status.retry, 0);
        let a = Ack::decode_legacy(&[0x33, 0x21, 0x05]).unwrap();
        assert_eq!(a.status, AckStatus { received: true, power_detector: true, invalid_settings: false, retry: 3 });
        assert_eq!(a.encode_legacy().unwrap(), vec![0x33, 0x21, 0x05]);
        let none = Ack::decode_legacy(&[0x00]).unwrap();
        assert!(!none.received());
        assert_eq!(none.encode_legacy().unwrap(), vec![0x00]);
        assert!(Ack::decode_legacy(&[]).is_err());
        assert!(Ack::decode_legacy(&[0x01; 34]).is_err());
        assert_eq!(AckStatus::from_byte(0xF1).retry, 15);
    }

    #[test]
    fn inline_vectors() {
        let s = InlineSettings {
            datarate: DataRate::Rate2M,
            ack_enable: true,
            channel: RadioChannel::new(80).unwrap(),
            address: RadioAddress::DEFAULT,
        };
        let out = s.encode_out(&[0xFF]).unwrap();
        assert_eq!(out, vec![9, 0x12, 80, 0xE7, 0xE7, 0xE7, 0xE7, 0xE7, 0xFF]);
        assert_eq!(InlineSettings::decode_out(&out).unwrap(), (s, &[0xFF][..]));
        assert!(s.encode_out(&[0; 33]).is_err());
        assert!(InlineSettings::decode_out(&[9, 0x12, 80, 0xE7, 0xE7]).is_err());
        assert!(InlineSettings::decode_out(&[8, 0x13, 80, 0xE7, 0xE7, 0xE7, 0xE7, 0xE7]).is_err()); // rate 3

        // mode 1: [len, status, payload]
        let a = Ack::decode_inline(&[4, 0x11, 0xF7, 0x00], InlineMode::On).unwrap();
        assert_eq!(a.status.retry, 1);
        assert_eq!(a.payload, vec![0xF7, 0x00]);
        assert_eq!(a.rssi_dbm, None);
        assert_eq!(a.encode_inline(InlineMode::On).unwrap(), vec![4, 0x11, 0xF7, 0x00]);
        // mode 2: [len, status, rssi, payload]
        let a = Ack::decode_inline(&[4, 0x01, 60, 0xF3], InlineMode::OnWithRssi).unwrap();
        assert_eq!(a.rssi_dbm, Some(-60));
        assert_eq!(a.payload, vec![0xF3]);
        assert_eq!(a.encode_inline(InlineMode::OnWithRssi).unwrap(), vec![4, 0x01, 60, 0xF3]);
        // not acked + invalid settings; rssi not meaningful
        let a = Ack::decode_inline(&[3, 0x04, 0], InlineMode::OnWithRssi).unwrap();
        assert!(a.status.invalid_settings && !a.received());
        assert_eq!(a.rssi_dbm, None);
        // length mismatch and stale sniffer packets
        assert!(Ack::decode_inline(&[5, 0x01, 0xF3], InlineMode::On).is_err());
        assert!(matches!(Ack::decode_inline(&[36; 36], InlineMode::On), Err(ProtocolError::TooLong { .. })));
    }

    #[test]
    fn scan_results() {
        assert_eq!(decode_scan_channels(&[2, 80]), vec![RadioChannel::new(2).unwrap(), RadioChannel::new(80).unwrap()]);
        assert!(decode_scan_channels(&[0x55; 64]).is_empty());
        assert_eq!(get_scan_channels_request(), ControlIn { request: 0x21, value: 0, index: 0, length: 64 });
    }

    #[test]
    fn crazyflie_usb_never_dfu() {
        assert_eq!(CrazyflieUsbRoute::Usb.to_control(), ctl(0x01, 0x01, 1, &[]));
        assert_eq!(CrazyflieUsbRoute::Radio.to_control(), ctl(0x01, 0x01, 0, &[]));
        for r in [CrazyflieUsbRoute::Usb, CrazyflieUsbRoute::Radio] {
            assert_ne!(r.to_control().index, 2);
            assert_eq!(CrazyflieUsbRequest::decode(&r.to_control()).unwrap(), CrazyflieUsbRequest::Route(r));
        }
        assert_eq!(CrazyflieUsbRequest::decode(&ctl(0x01, 1, 2, &[])).unwrap(), CrazyflieUsbRequest::DfuReboot);
        assert_eq!(
            CrazyflieUsbRequest::decode(&ctl(0x01, 1, 7, &[])).unwrap(),
            CrazyflieUsbRequest::Route(CrazyflieUsbRoute::Radio)
        );
        assert!(CrazyflieUsbRequest::decode(&ctl(0x02, 1, 1, &[])).is_err());
    }
}
