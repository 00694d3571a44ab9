//! The link's view of the wire types: re-exports of the protocol crate's codec types under
//! the names the client uses, and the dongle ack as the link sees it. Nothing here builds or
//! parses bytes itself; that is `lhgeo-crazyflie-protocol`'s job.

pub use lhgeo_crazyflie_protocol::crtp::{Channel, CrtpPacket, Port};
pub use lhgeo_crazyflie_protocol::lighthouse::{BsCalibration as CalibrationRecord, BsGeometry as GeometryRecord};
pub use lhgeo_crazyflie_protocol::localization::{f16_to_f32, f32_to_f16_firmware};

pub use lhgeo_crazyflie_protocol::usb::DataRate;

/// Outcome of one radio transaction.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Ack {
    /// An ack was received.
    pub received: bool,
    /// Received power above ≈ −64 dBm.
    pub power_detector: bool,
    /// Retransmissions before success (0–15; meaningless when not received).
    pub retry: u8,
    /// RSSI of the ack in dBm (inline mode 2 only).
    pub rssi_dbm: Option<i16>,
    /// Ack payload (the downlink ESB packet), possibly empty.
    pub payload: Vec<u8>,
}

impl Ack {
    fn from_protocol(a: lhgeo_crazyflie_protocol::usb::Ack) -> Ack {
        if a.status.invalid_settings {
            // Crazyradio 2.0 with channel > 100 or 250K: reported as not acked.
            return Ack::default();
        }
        Ack {
            received: a.status.received,
            power_detector: a.status.power_detector,
            retry: a.status.retry,
            rssi_dbm: a.rssi_dbm,
            payload: a.payload,
        }
    }
    /// Decode a legacy-mode IN transfer `[status, payload…]` (protocol crate's `usb::Ack`).
    pub fn from_legacy(b: &[u8]) -> Option<Ack> {
        lhgeo_crazyflie_protocol::usb::Ack::decode_legacy(b).ok().map(Ack::from_protocol)
    }
    /// Decode an inline-mode IN transfer in `mode` (1: `[len, status, payload…]`, 2: `[len,
    /// status, rssi, payload…]`). `None` if the length byte does not match (or it is a stale
    /// sniffer packet of more than 35 bytes). Bit 2 (invalid settings: channel > 100 or 250K
    /// on a Crazyradio 2.0) decodes as "not acked".
    pub fn from_inline(b: &[u8], mode: lhgeo_crazyflie_protocol::usb::InlineMode) -> Option<Ack> {
        lhgeo_crazyflie_protocol::usb::Ack::decode_inline(b, mode).ok().map(Ack::from_protocol)
    }
}

// ---------------------------------------------------------------- params ---

pub use lhgeo_crazyflie_protocol::param::{ParamType as ValueType, ParamValue as Value};

/// Param/log type-code helpers on [`ValueType`] (the protocol crate's `ParamType`).
pub trait ValueTypeExt: Sized {
    /// From a param TOC type byte (`type & 0x0F`; flags ignored).
    fn from_param_code(c: u8) -> Option<Self>;
    /// The param type code.
    fn param_code(self) -> u8;
    /// From a log TOC type code (1 u8 … 7 f32, 8 fp16).
    fn from_log_code(c: u8) -> Option<Self>;
    /// The log type code (`None` for 64-bit types, which cannot be logged).
    fn log_code(self) -> Option<u8>;
}

impl ValueTypeExt for ValueType {
    fn from_param_code(c: u8) -> Option<Self> {
        ValueType::from_code(c & 0x0F).ok()
    }
    fn param_code(self) -> u8 {
        self.code()
    }
    fn from_log_code(c: u8) -> Option<Self> {
        Some(match c & 0x0F {
            1 => ValueType::U8,
            2 => ValueType::U16,
            3 => ValueType::U32,
            4 => ValueType::I8,
            5 => ValueType::I16,
            6 => ValueType::I32,
            7 => ValueType::F32,
            8 => ValueType::F16,
            _ => return None,
        })
    }
    fn log_code(self) -> Option<u8> {
        Some(match self {
            ValueType::U8 => 1,
            ValueType::U16 => 2,
            ValueType::U32 => 3,
            ValueType::I8 => 4,
            ValueType::I16 => 5,
            ValueType::I32 => 6,
            ValueType::F32 => 7,
            ValueType::F16 => 8,
            _ => return None,
        })
    }
}

/// Helpers on [`Value`] (the protocol crate's `ParamValue`).
pub trait ValueExt: Sized {
    /// The value's type.
    fn value_type(&self) -> ValueType;
    /// Decode `t` from the **start** of `b` (trailing bytes allowed); `None` if too short.
    fn decode_prefix(t: ValueType, b: &[u8]) -> Option<Self>;
    /// Numeric conversion to `t` (to write a user value in the param's own type).
    fn cast(&self, t: ValueType) -> Self;
}

impl ValueExt for Value {
    fn value_type(&self) -> ValueType {
        self.param_type()
    }
    fn decode_prefix(t: ValueType, b: &[u8]) -> Option<Self> {
        Value::from_le_bytes(t, b.get(..t.size())?).ok()
    }
    fn cast(&self, t: ValueType) -> Self {
        let f = self.as_f64();
        match t {
            ValueType::U8 => Value::U8(f as u8),
            ValueType::U16 => Value::U16(f as u16),
            ValueType::U32 => Value::U32(f as u32),
            ValueType::U64 => Value::U64(f as u64),
            ValueType::I8 => Value::I8(f as i8),
            ValueType::I16 => Value::I16(f as i16),
            ValueType::I32 => Value::I32(f as i32),
            ValueType::I64 => Value::I64(f as i64),
            ValueType::F16 => Value::F16(f as f32),
            ValueType::F32 => Value::F32(f as f32),
            ValueType::F64 => Value::F64(f),
        }
    }
}

/// Param type byte flags.
pub mod param_flags {
    /// Has an extended type.
    pub const EXTENDED: u8 = 0x10;
    /// Part of the stable API.
    pub const CORE: u8 = 0x20;
    /// Read-only.
    pub const READ_ONLY: u8 = 0x40;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The byte layouts are the codec's (its own test vectors); what the link adds is the rule
    /// that a status with "invalid settings" is not an ack.
    #[test]
    fn acks_keep_what_the_codec_decodes_and_invalid_settings_are_not_acked() {
        use lhgeo_crazyflie_protocol::usb::{Ack as UsbAck, AckStatus, InlineMode};
        let payload = CrtpPacket::null().to_bytes();
        let status = AckStatus { received: true, power_detector: true, invalid_settings: false, retry: 3 };
        let ack = UsbAck { status, rssi_dbm: None, payload: payload.clone() };
        let expected = Ack { received: true, power_detector: true, retry: 3, rssi_dbm: None, payload };
        assert_eq!(Ack::from_legacy(&ack.encode_legacy().unwrap()), Some(expected.clone()));
        let with_rssi = UsbAck { rssi_dbm: Some(-60), ..ack.clone() }.encode_inline(InlineMode::OnWithRssi).unwrap();
        assert_eq!(Ack::from_inline(&with_rssi, InlineMode::OnWithRssi), Some(Ack { rssi_dbm: Some(-60), ..expected }));
        let invalid = UsbAck { status: AckStatus { invalid_settings: true, ..status }, ..ack };
        assert_eq!(
            Ack::from_inline(&invalid.encode_inline(InlineMode::On).unwrap(), InlineMode::On),
            Some(Ack::default())
        );
    }
}
