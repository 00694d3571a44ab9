//! CRTP: the Crazyflie packet format, identical over radio and USB.
//!
//! ```text
//! byte 0 (header):  p p p p l l c c
//!                   │       │   └── channel 0..=3
//!                   │       └────── link bits: safelink sequence bits on radio
//!                   │               (bit 3 up, bit 2 down), 0 on USB
//!                   └────────────── port 0..=15
//! bytes 1..       : payload, at most 30 bytes (CRTP_MAX_DATA_SIZE)
//! ```
//!
//! Port 15 channel 3 is the *null packet*: `(header & 0xF3) == 0xF3`. The host
//! polls the radio with `[0xFF]` and enables safelink with `FF 05 01`; the
//! Crazyflie answers empty acks with `0xF3 | down << 2`.
//!
//! [`CrtpPacket`] never stores link bits: decoding strips them, encoding writes 0
//! (the [`crate::safelink`] state machine stamps them on the radio).

use crate::error::{ProtocolError, Result};

/// Maximum CRTP payload length (`CRTP_MAX_DATA_SIZE`).
pub const MAX_PAYLOAD: usize = 30;
/// Maximum CRTP packet length (header + payload).
pub const MAX_PACKET: usize = MAX_PAYLOAD + 1;
/// Mask of the header bits that carry port and channel (link bits cleared).
pub const HEADER_MASK: u8 = 0xF3;
/// The null packet the host sends to poll the Crazyflie.
pub const NULL_PACKET: [u8; 1] = [0xFF];
/// Null packet that enables safelink (echoed by the Crazyflie nRF51 in the same ack).
pub const SAFELINK_ENABLE: [u8; 3] = [0xFF, 0x05, 0x01];
/// Null packet that disables safelink.
pub const SAFELINK_DISABLE: [u8; 3] = [0xFF, 0x05, 0x00];
/// Probe sent once to check a chosen URI before connecting.
pub const URI_PROBE: [u8; 3] = [0xFF, 0xFF, 0xFF];

/// Link port (15) channel 0: echo (the Crazyflie sends the packet back).
pub const LINK_ECHO_CHANNEL: Channel = Channel(0);
/// Link port (15) channel 1: source (the Crazyflie sends data, for bandwidth tests).
pub const LINK_SOURCE_CHANNEL: Channel = Channel(1);
/// Link port (15) channel 2: sink (the Crazyflie drops the packet).
pub const LINK_SINK_CHANNEL: Channel = Channel(2);
/// Link port (15) channel 3: null packet.
pub const NULL_CHANNEL: Channel = Channel(3);

/// CRTP protocol version of current firmware (2026.x).
pub const CURRENT_PROTOCOL_VERSION: u8 = 12;
/// Lowest protocol version with the v2 (16-bit id) TOC commands this crate uses.
pub const MIN_PROTOCOL_VERSION: u8 = 4;

/// `true` if `header` is a null packet header (port 15, channel 3, any link bits).
pub fn is_null_header(header: u8) -> bool {
    header & HEADER_MASK == HEADER_MASK
}

/// A CRTP port, 0..=15. Named ports are associated constants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Port(u8);

impl Port {
    /// 0: console text from the Crazyflie.
    pub const CONSOLE: Port = Port(0);
    /// 2: parameters.
    pub const PARAM: Port = Port(2);
    /// 3: legacy RPYT commander.
    pub const COMMANDER: Port = Port(3);
    /// 4: memory.
    pub const MEM: Port = Port(4);
    /// 5: log.
    pub const LOG: Port = Port(5);
    /// 6: localization (angle stream, persist).
    pub const LOCALIZATION: Port = Port(6);
    /// 7: generic setpoint.
    pub const GENERIC_SETPOINT: Port = Port(7);
    /// 8: high-level commander.
    pub const HIGH_LEVEL_COMMANDER: Port = Port(8);
    /// 9: supervisor.
    pub const SUPERVISOR: Port = Port(9);
    /// 13: platform (version, device type).
    pub const PLATFORM: Port = Port(13);
    /// 14: reserved for client-side debug, never on the wire.
    pub const CLIENT_DEBUG: Port = Port(14);
    /// 15: link layer (echo, source, sink, null).
    pub const LINK: Port = Port(15);

    /// A port number; `Err` above 15.
    pub fn new(port: u8) -> Result<Port> {
        if port <= 15 {
            Ok(Port(port))
        } else {
            Err(ProtocolError::OutOfRange { what: "CRTP port", value: port.into(), min: 0, max: 15 })
        }
    }

    /// The port number.
    pub fn get(self) -> u8 {
        self.0
    }
}

impl From<Port> for u8 {
    fn from(p: Port) -> u8 {
        p.0
    }
}

/// A CRTP channel, 0..=3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Channel(u8);

impl Channel {
    /// Channel 0.
    pub const C0: Channel = Channel(0);
    /// Channel 1.
    pub const C1: Channel = Channel(1);
    /// Channel 2.
    pub const C2: Channel = Channel(2);
    /// Channel 3.
    pub const C3: Channel = Channel(3);

    /// A channel number; `Err` above 3.
    pub fn new(channel: u8) -> Result<Channel> {
        if channel <= 3 {
            Ok(Channel(channel))
        } else {
            Err(ProtocolError::OutOfRange { what: "CRTP channel", value: channel.into(), min: 0, max: 3 })
        }
    }

    /// The channel number.
    pub fn get(self) -> u8 {
        self.0
    }
}

impl From<Channel> for u8 {
    fn from(c: Channel) -> u8 {
        c.0
    }
}

/// Port and channel of a CRTP header (link bits excluded).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Header {
    /// Port 0..=15.
    pub port: Port,
    /// Channel 0..=3.
    pub channel: Channel,
}

impl Header {
    /// The null-packet header (15:3).
    pub const NULL: Header = Header { port: Port::LINK, channel: Channel::C3 };

    /// A header for `port:channel`.
    pub fn new(port: Port, channel: Channel) -> Header {
        Header { port, channel }
    }

    /// Decodes a header byte, ignoring the link bits (every byte is a valid header).
    pub fn from_byte(b: u8) -> Header {
        Header { port: Port(b >> 4), channel: Channel(b & 0x03) }
    }

    /// The header byte with link bits 0.
    pub fn to_byte(self) -> u8 {
        (self.port.0 << 4) | self.channel.0
    }

    /// `true` for port 15 channel 3.
    pub fn is_null(self) -> bool {
        self == Header::NULL
    }
}

/// One CRTP packet: header plus at most 30 payload bytes, link bits stripped.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct CrtpPacket {
    header: Header,
    data: Vec<u8>,
}

impl CrtpPacket {
    /// A packet on `port:channel`; `Err` if `data` is longer than 30 bytes, and
    /// `Err(Forbidden)` for a null packet (15:3) with a payload: the Crazyflie's nRF51
    /// interprets those itself (`FF FE …` power off / reset to bootloader, `FF 03 …` radio
    /// control, …). The only null packets a client sends are the poll
    /// ([`CrtpPacket::null`]) and the constants [`SAFELINK_ENABLE`] / [`URI_PROBE`].
    pub fn new(port: Port, channel: Channel, data: Vec<u8>) -> Result<CrtpPacket> {
        crate::wire::check_max("CRTP payload", MAX_PAYLOAD, data.len())?;
        let header = Header::new(port, channel);
        if header.is_null() && !data.is_empty() {
            return Err(ProtocolError::Forbidden { what: "null packet with payload (nRF51 side-channel command)" });
        }
        Ok(CrtpPacket { header, data })
    }

    /// The null packet `[0xFF]` with link bits 0, i.e. `[0xF3]` (a poll once stamped).
    pub fn null() -> CrtpPacket {
        CrtpPacket { header: Header::NULL, data: Vec::new() }
    }

    /// A packet with the given header; `Err` if `data` is longer than 30 bytes.
    pub fn with_header(header: Header, data: Vec<u8>) -> Result<CrtpPacket> {
        CrtpPacket::new(header.port, header.channel, data)
    }

    /// The header (port and channel).
    pub fn header(&self) -> Header {
        self.header
    }

    /// The port.
    pub fn port(&self) -> Port {
        self.header.port
    }

    /// The channel.
    pub fn channel(&self) -> Channel {
        self.header.channel
    }

    /// The payload (0..=30 bytes).
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// Consumes the packet and returns its payload.
    pub fn into_data(self) -> Vec<u8> {
        self.data
    }

    /// `true` for a null packet (15:3).
    pub fn is_null(&self) -> bool {
        self.header.is_null()
    }

    /// Wire bytes: header with link bits 0, then the payload.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(1 + self.data.len());
        v.push(self.header.to_byte());
        v.extend_from_slice(&self.data);
        v
    }
}

impl TryFrom<&[u8]> for CrtpPacket {
    type Error = ProtocolError;

    /// Decodes wire bytes; link bits are ignored. `Err` if empty or longer than 31 bytes.
    fn try_from(bytes: &[u8]) -> Result<CrtpPacket> {
        let (&h, data) =
            bytes.split_first().ok_or(ProtocolError::Truncated { what: "CRTP packet", expected: 1, got: 0 })?;
        crate::wire::check_max("CRTP packet", MAX_PACKET, bytes.len())?;
        Ok(CrtpPacket { header: Header::from_byte(h), data: data.to_vec() })
    }
}

/// A Crazyflie's CRTP protocol version (from [`platform::VersionReply::ProtocolVersion`]) and
/// the features it gates. Each feature needs the version that added it to the firmware.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ProtocolVersion(pub u8);

impl ProtocolVersion {
    /// The number.
    pub fn get(self) -> u8 {
        self.0
    }

    /// `true` if this firmware has `feature`.
    pub fn supports(self, feature: Feature) -> bool {
        self.0 >= feature.min_protocol()
    }
}

/// Messages that not every supported firmware understands.
///
/// | Feature | Protocol | First release | Firmware |
/// |---|---|---|---|
/// | [`Feature::LogStartV2`] | 8 | 2024.10 | `log.c` logControlProcess(), `CONTROL_START_BLOCK_V2` |
/// | [`Feature::MatchedAngleStream`] | 10 | 2025.09 | `crtp_localization_service.c`, `LH_MATCHED_ANGLE_STREAM` |
/// | [`Feature::UserNotification`] | 10 | 2025.09 | `platformservice.c` platformCommandProcess(), `userNotification` |
/// | [`Feature::ParamMiscGetSet`] | 11 | 2026.04 | `param_logic.c`, misc commands 0x07/0x08 |
///
/// Everything else this crate builds works from protocol [`MIN_PROTOCOL_VERSION`] (TOC v2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Feature {
    /// Log START_BLOCK_V2 (0x08, period as u16 ms); older firmware answers ENOEXEC and only
    /// knows START_BLOCK (0x03, period in 10 ms units as u8).
    LogStartV2,
    /// The Lighthouse matched angle stream (localization type 12, `locSrv.enLhMtchStm`).
    MatchedAngleStream,
    /// Param misc GET/SET by id with extended types (0x07/0x08).
    ParamMiscGetSet,
    /// The platform's user notification (13:0 command 3): the Crazyflie flashes its LEDs
    /// for success or failure. Older firmware ignores the command and echoes the packet.
    UserNotification,
}

impl Feature {
    /// The first CRTP protocol version with this feature.
    pub fn min_protocol(self) -> u8 {
        match self {
            Feature::LogStartV2 => 8,
            Feature::MatchedAngleStream | Feature::UserNotification => 10,
            Feature::ParamMiscGetSet => 11,
        }
    }

    /// The first crazyflie-firmware release with this feature.
    pub fn first_release(self) -> &'static str {
        match self {
            Feature::LogStartV2 => "2024.10",
            Feature::MatchedAngleStream | Feature::UserNotification => "2025.09",
            Feature::ParamMiscGetSet => "2026.04",
        }
    }

    /// A short description for messages.
    pub fn name(self) -> &'static str {
        match self {
            Feature::LogStartV2 => "log blocks with ms periods",
            Feature::MatchedAngleStream => "the matched angle stream",
            Feature::ParamMiscGetSet => "extended param get/set",
            Feature::UserNotification => "LED notifications",
        }
    }
}

/// Platform port (13): version channel (1) requests, and the one command of the command
/// channel (0) this crate sends.
pub mod platform {
    use super::{Channel, CrtpPacket, Port};
    use crate::error::{ProtocolError, Result};
    use crate::wire::Reader;

    /// The version channel of the platform port.
    pub const VERSION_CHANNEL: Channel = Channel::C1;
    /// The command channel of the platform port.
    pub const COMMAND_CHANNEL: Channel = Channel::C0;
    /// `userNotification` on 13:0 (crazyflie-firmware platformservice.c; command 0 there
    /// is `setContinuousWave`, which no client should send by mistake).
    const USER_NOTIFICATION: u8 = 0x03;

    /// 13:0 `[0x03, success]`: the Crazyflie runs its "success" or "fail" LED sequence
    /// (platformservice.c runUserNotification(); [`super::Feature::UserNotification`]). It
    /// replies with an empty 13:0 packet; older firmware echoes the request unchanged.
    pub fn user_notification(success: bool) -> CrtpPacket {
        CrtpPacket {
            header: super::Header::new(Port::PLATFORM, COMMAND_CHANNEL),
            data: vec![USER_NOTIFICATION, u8::from(success)],
        }
    }

    /// The notification a 13:0 payload asks for, if it is one (simulator side).
    pub fn decode_user_notification(data: &[u8]) -> Result<Option<bool>> {
        let mut r = Reader::new("platform command", data);
        if r.u8()? != USER_NOTIFICATION {
            return Ok(None);
        }
        let kind = r.u8()?;
        r.finish()?;
        Ok(Some(kind != 0))
    }

    /// Commands on 13:1.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    #[repr(u8)]
    pub enum VersionCommand {
        /// `[0x00]` → `[0x00, protocol_version: i32 LE]` (5 bytes; crazyflie-firmware
        /// src/modules/src/platformservice.c versionCommandProcess() writes an `int`).
        GetProtocolVersion = 0x00,
        /// `[0x01]` → `[0x01, ASCII firmware version]`.
        GetFirmwareVersion = 0x01,
        /// `[0x02]` → `[0x02, ASCII device type]`.
        GetDeviceType = 0x02,
    }

    impl VersionCommand {
        /// The request packet (13:1 `[cmd]`).
        pub fn request(self) -> CrtpPacket {
            CrtpPacket { header: super::Header::new(Port::PLATFORM, VERSION_CHANNEL), data: vec![self as u8] }
        }

        /// Decodes a request payload (simulator side).
        pub fn decode_request(data: &[u8]) -> Result<VersionCommand> {
            let mut r = Reader::new("platform version request", data);
            let b = r.u8()?;
            r.finish()?;
            Ok(match b {
                0x00 => VersionCommand::GetProtocolVersion,
                0x01 => VersionCommand::GetFirmwareVersion,
                0x02 => VersionCommand::GetDeviceType,
                found => {
                    return Err(ProtocolError::UnexpectedByte { what: "platform version request", offset: 0, found })
                }
            })
        }
    }

    /// Checks a reported CRTP protocol version against [`super::MIN_PROTOCOL_VERSION`]
    /// (v2 TOC commands); newer versions are accepted.
    pub fn check_protocol_version(found: u8) -> Result<u8> {
        if found >= super::MIN_PROTOCOL_VERSION {
            Ok(found)
        } else {
            Err(ProtocolError::ProtocolVersionNotSupported { min: super::MIN_PROTOCOL_VERSION, found })
        }
    }

    /// A reply on 13:1.
    #[derive(Debug, Clone, PartialEq, Eq, Hash)]
    pub enum VersionReply {
        /// CRTP protocol version.
        ProtocolVersion(u8),
        /// Firmware version string, e.g. "2026.08".
        FirmwareVersion(String),
        /// Device type string, e.g. "CF21".
        DeviceType(String),
    }

    impl VersionReply {
        /// Decodes a reply payload.
        pub fn decode(data: &[u8]) -> Result<VersionReply> {
            let mut r = Reader::new("platform version reply", data);
            let cmd = r.u8()?;
            let text = |r: &mut Reader| -> Result<String> {
                let s = r.rest();
                let s = s.split(|&b| b == 0).next().unwrap_or(&[]);
                if s.is_ascii() {
                    Ok(s.iter().map(|&b| b as char).collect())
                } else {
                    Err(ProtocolError::InvalidString { what: "platform version reply" })
                }
            };
            match cmd {
                0x00 => {
                    let raw = r.u32()?;
                    r.finish()?;
                    let v = u8::try_from(raw as i32).map_err(|_| ProtocolError::OutOfRange {
                        what: "CRTP protocol version",
                        value: u64::from(raw),
                        min: 0,
                        max: 255,
                    })?;
                    Ok(VersionReply::ProtocolVersion(v))
                }
                0x01 => Ok(VersionReply::FirmwareVersion(text(&mut r)?)),
                0x02 => Ok(VersionReply::DeviceType(text(&mut r)?)),
                found => Err(ProtocolError::UnexpectedByte { what: "platform version reply", offset: 0, found }),
            }
        }

        /// Encodes the reply payload (simulator side); strings are cut to fit 30 bytes.
        pub fn encode(&self) -> Vec<u8> {
            match self {
                VersionReply::ProtocolVersion(v) => {
                    let mut b = vec![0x00];
                    b.extend_from_slice(&i32::from(*v).to_le_bytes());
                    b
                }
                VersionReply::FirmwareVersion(s) | VersionReply::DeviceType(s) => {
                    let cmd = if matches!(self, VersionReply::FirmwareVersion(_)) { 0x01 } else { 0x02 };
                    let mut v = vec![cmd];
                    v.extend(s.bytes().filter(u8::is_ascii).take(super::MAX_PAYLOAD - 1));
                    v
                }
            }
        }

        /// The reply as a packet on 13:1.
        pub fn to_packet(&self) -> CrtpPacket {
            CrtpPacket { header: super::Header::new(Port::PLATFORM, VERSION_CHANNEL), data: self.encode() }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::platform::*;
    use super::*;

    #[test]
    fn user_notification_bytes() {
        // header 0xD0 (port 13, channel 0), command 3, 1 = success / 0 = fail
        assert_eq!(user_notification(true).to_bytes(), [0xD0, 0x03, 0x01]);
        assert_eq!(user_notification(false).to_bytes(), [0xD0, 0x03, 0x00]);
        assert_eq!(decode_user_notification(&[0x03, 0x01]), Ok(Some(true)));
        assert_eq!(decode_user_notification(&[0x03, 0x00]), Ok(Some(false)));
        assert_eq!(decode_user_notification(&[0x00, 0x01]), Ok(None), "setContinuousWave is not a notification");
        assert!(decode_user_notification(&[0x03]).is_err());
        assert!(decode_user_notification(&[0x03, 0x01, 0x00]).is_err());
        assert!(
            Feature::UserNotification.min_protocol() == 10 && !ProtocolVersion(9).supports(Feature::UserNotification)
        );
    }

    #[test]
    fn header_byte_layout() {
        // pppp llcc: param port 2, channel 1 -> 0x21
        let h = Header::new(Port::PARAM, Channel::C1);
        assert_eq!(h.to_byte(), 0x21);
        assert_eq!(Header::from_byte(0x21), h);
        // link bits ignored
        assert_eq!(Header::from_byte(0x2D), h);
        assert_eq!(Header::new(Port::LOCALIZATION, Channel::C1).to_byte(), 0x61);
        assert_eq!(Header::new(Port::MEM, Channel::C2).to_byte(), 0x42);
        assert_eq!(Header::NULL.to_byte(), 0xF3);
        assert_eq!(Header::new(Port::PLATFORM, Channel::C1).to_byte(), 0xD1);
    }

    #[test]
    fn null_detection() {
        for b in [0xF3u8, 0xF7, 0xFB, 0xFF] {
            assert!(is_null_header(b));
            assert!(Header::from_byte(b).is_null());
        }
        assert!(!is_null_header(0xF2));
        assert!(!is_null_header(0xE3));
        assert!(CrtpPacket::try_from(&NULL_PACKET[..]).unwrap().is_null());
    }

    #[test]
    fn packet_round_trip_and_limits() {
        let p = CrtpPacket::new(Port::MEM, Channel::C1, vec![1, 2, 3]).unwrap();
        assert_eq!(p.to_bytes(), vec![0x41, 1, 2, 3]);
        assert_eq!(CrtpPacket::try_from(&p.to_bytes()[..]).unwrap(), p);
        // link bits stripped
        let q = CrtpPacket::try_from(&[0x4D, 1, 2, 3][..]).unwrap();
        assert_eq!(q, p);
        assert!(CrtpPacket::new(Port::MEM, Channel::C1, vec![0; 30]).is_ok());
        assert!(matches!(
            CrtpPacket::new(Port::MEM, Channel::C1, vec![0; 31]),
            Err(ProtocolError::TooLong { max: 30, got: 31, .. })
        ));
        assert!(CrtpPacket::try_from(&[][..]).is_err());
        assert!(CrtpPacket::try_from(&[0u8; 32][..]).is_err());
        assert!(CrtpPacket::try_from(&[0u8; 31][..]).is_ok());
    }

    #[test]
    fn nrf_side_channel_commands_cannot_be_built() {
        for data in [vec![0xFE, 0x01], vec![0x05, 0x01], vec![0x03, 0x00], vec![0x80]] {
            assert!(matches!(CrtpPacket::new(Port::LINK, Channel::C3, data), Err(ProtocolError::Forbidden { .. })));
        }
        assert!(CrtpPacket::new(Port::LINK, Channel::C3, vec![]).unwrap().is_null());
        assert!(CrtpPacket::new(Port::LINK, Channel::C0, vec![1, 2]).is_ok()); // link echo is fine
                                                                               // received null packets with data still decode (e.g. RSSI in special nRF builds)
        assert!(CrtpPacket::try_from(&[0xF7, 0x01][..]).unwrap().is_null());
    }

    #[test]
    fn feature_gates_follow_the_firmware_releases() {
        // 2023.11 = protocol 7, 2024.10 = 8, 2025.09 = 10, 2026.04 = 12 (crtp.h CRTP_PROTOCOL_VERSION).
        let (v7, v8, v10, v12) = (ProtocolVersion(7), ProtocolVersion(8), ProtocolVersion(10), ProtocolVersion(12));
        assert!(!v7.supports(Feature::LogStartV2) && v8.supports(Feature::LogStartV2));
        assert!(!v8.supports(Feature::MatchedAngleStream) && v10.supports(Feature::MatchedAngleStream));
        assert!(!v10.supports(Feature::ParamMiscGetSet) && v12.supports(Feature::ParamMiscGetSet));
        assert_eq!(Feature::MatchedAngleStream.first_release(), "2025.09");
    }

    #[test]
    fn port_channel_validation() {
        assert!(Port::new(15).is_ok());
        assert!(Port::new(16).is_err());
        assert!(Channel::new(3).is_ok());
        assert!(Channel::new(4).is_err());
    }

    #[test]
    fn platform_version_vectors() {
        assert_eq!(VersionCommand::GetProtocolVersion.request().to_bytes(), vec![0xD1, 0x00]);
        // The firmware's reply is [0x00, int32 LE].
        assert_eq!(VersionReply::decode(&[0x00, 12, 0, 0, 0]).unwrap(), VersionReply::ProtocolVersion(12));
        assert_eq!(VersionReply::ProtocolVersion(7).encode(), vec![0x00, 7, 0, 0, 0]);
        assert!(VersionReply::decode(&[0x00, 12]).is_err());
        assert!(VersionReply::decode(&[0x00, 0xFF, 0xFF, 0xFF, 0xFF]).is_err());
        assert_eq!(VersionReply::decode(b"\x012026.08").unwrap(), VersionReply::FirmwareVersion("2026.08".into()));
        assert_eq!(VersionReply::decode(b"\x02CF21").unwrap(), VersionReply::DeviceType("CF21".into()));
        for r in [
            VersionReply::ProtocolVersion(7),
            VersionReply::FirmwareVersion("2025.12".into()),
            VersionReply::DeviceType("C21B".into()),
        ] {
            assert_eq!(VersionReply::decode(&r.encode()).unwrap(), r);
        }
        assert_eq!(VersionCommand::decode_request(&[0x02]).unwrap(), VersionCommand::GetDeviceType);
        assert!(VersionCommand::decode_request(&[0x03]).is_err());
        assert!(VersionReply::decode(&[0x00]).is_err());
        assert_eq!(check_protocol_version(12), Ok(12));
        assert_eq!(check_protocol_version(4), Ok(4));
        assert_eq!(check_protocol_version(3), Err(ProtocolError::ProtocolVersionNotSupported { min: 4, found: 3 }));
    }
}
