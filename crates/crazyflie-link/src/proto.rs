//! The link's view of the wire types: re-exports of the protocol crate's codec types under
//! the names the client uses. Nothing here builds or parses bytes itself; that is
//! `lhgeo-crazyflie-protocol`'s job.

pub use lhgeo_crazyflie_protocol::crtp::{Channel, CrtpPacket, Port};
pub use lhgeo_crazyflie_protocol::lighthouse::{BsCalibration as CalibrationRecord, BsGeometry as GeometryRecord};
pub use lhgeo_crazyflie_protocol::localization::{f16_to_f32, f32_to_f16_firmware};

pub use lhgeo_crazyflie_protocol::usb::DataRate;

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
