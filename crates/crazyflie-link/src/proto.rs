//! The link's view of the wire types: re-exports of the protocol crate's codec types under
//! the names the client uses, the dongle ack as the link sees it, and the conversions
//! between wire records (f32, as stored in the Crazyflie) and the geometry crate's types.
//! Nothing here builds or parses bytes itself; that is `lhgeo-crazyflie-protocol`'s job.

use lhgeo_crazyflie_protocol::lighthouse::CalibSweep;
use lhgeo_crazyflie_protocol::localization::AngleStreamPacket;
use lhgeo_geometry::{Calibration, CalibrationSweep};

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

/// A valid geometry record from a `world_from_bs` pose.
pub fn geometry_from_pose(p: &lhgeo_geometry::Pose) -> GeometryRecord {
    let m = p.rotation.to_rotation_matrix();
    let m = m.matrix();
    let mut rotation = [[0f32; 3]; 3];
    for (r, row) in rotation.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)] as f32;
        }
    }
    let t = p.translation.vector;
    GeometryRecord { origin: [t.x as f32, t.y as f32, t.z as f32], rotation, valid: true }
}

/// The `world_from_bs` pose of a geometry record (rotation re-orthonormalised).
pub fn pose_from_geometry(g: &GeometryRecord) -> lhgeo_geometry::Pose {
    use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
    let r = &g.rotation;
    let m = Matrix3::from_fn(|i, j| r[i][j] as f64);
    let rot = Rotation3::from_matrix(&m);
    lhgeo_geometry::Pose::from_parts(
        Translation3::new(g.origin[0] as f64, g.origin[1] as f64, g.origin[2] as f64),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// A calibration record as the geometry crate's type.
pub fn calibration_to_geometry(c: &CalibrationRecord) -> Calibration {
    let sw = |s: &CalibSweep| CalibrationSweep {
        phase: s.phase as f64,
        tilt: s.tilt as f64,
        curve: s.curve as f64,
        gibmag: s.gibmag as f64,
        gibphase: s.gibphase as f64,
        ogeemag: s.ogeemag as f64,
        ogeephase: s.ogeephase as f64,
    };
    Calibration { sweeps: [sw(&c.sweeps[0]), sw(&c.sweeps[1])], uid: c.uid }
}

/// A valid calibration record from the geometry crate's type.
pub fn calibration_from_geometry(c: &Calibration) -> CalibrationRecord {
    let sw = |s: &CalibrationSweep| CalibSweep {
        phase: s.phase as f32,
        tilt: s.tilt as f32,
        curve: s.curve as f32,
        gibmag: s.gibmag as f32,
        gibphase: s.gibphase as f32,
        ogeemag: s.ogeemag as f32,
        ogeephase: s.ogeephase as f32,
    };
    CalibrationRecord { sweeps: [sw(&c.sweeps[0]), sw(&c.sweeps[1])], uid: c.uid, valid: true }
}

/// One decoded angle-stream packet: LH1-equivalent angles of the 4 sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnglePacket {
    /// Base-station slot (0-based).
    pub bs: u8,
    /// `[sweep][sensor]` angles, rad (sweep 0 horizontal, 1 vertical).
    pub angles: [[f32; 4]; 2],
}

impl AnglePacket {
    /// Decode the 22-byte payload (starting with 0x0A).
    pub fn decode(b: &[u8]) -> Option<Self> {
        let p = AngleStreamPacket::decode(b).ok()?;
        Some(AnglePacket { bs: p.base_station, angles: p.angles() })
    }
    /// Encode as the firmware does (fp16 differences).
    pub fn encode(&self) -> Vec<u8> {
        AngleStreamPacket::from_angles(self.bs, self.angles).encode()
    }
    /// The per-sensor `(horizontal, vertical)` angles.
    pub fn sensor_angles(&self) -> [(f32, f32); 4] {
        std::array::from_fn(|k| (self.angles[0][k], self.angles[1][k]))
    }
    /// As the geometry crate's per-sensor LH1 angles.
    pub fn to_vectors(&self) -> lhgeo_geometry::BsVectors {
        lhgeo_geometry::BsVectors(std::array::from_fn(|k| lhgeo_geometry::Lh1Angles {
            horizontal: self.angles[0][k] as f64,
            vertical: self.angles[1][k] as f64,
        }))
    }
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

    #[test]
    fn lighthouse_records_round_trip() {
        let g = GeometryRecord {
            origin: [1.0, -2.0, 3.0],
            rotation: [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
            valid: true,
        };
        let b = g.to_bytes();
        assert_eq!(b[48], 1);
        assert_eq!(&b[12..16], &1.0f32.to_le_bytes());
        assert_eq!(GeometryRecord::try_from(&b[..]).unwrap(), g);
        let pose = pose_from_geometry(&g);
        let g2 = geometry_from_pose(&pose);
        for i in 0..3 {
            assert_eq!(g2.origin[i], g.origin[i]);
            for j in 0..3 {
                assert!((g2.rotation[i][j] - g.rotation[i][j]).abs() < 1e-6);
            }
        }
        let cal = Calibration { uid: 0xDEADBEEF, ..Default::default() };
        let c = calibration_from_geometry(&cal);
        assert_eq!(CalibrationRecord::try_from(&c.to_bytes()[..]).map(|c| calibration_to_geometry(&c)), Ok(cal));
        assert!(GeometryRecord::try_from(&b[..48]).is_err());
    }

    #[test]
    fn angle_packet_round_trip() {
        let p = AnglePacket { bs: 3, angles: [[0.1, 0.101, 0.099, 0.1005], [-0.2, -0.201, -0.199, -0.2]] };
        let b = p.encode();
        assert_eq!(b.len(), 22);
        let q = AnglePacket::decode(&b).unwrap();
        assert_eq!(q.bs, 3);
        for s in 0..2 {
            for k in 0..4 {
                assert!((p.angles[s][k] - q.angles[s][k]).abs() < 1e-5);
            }
        }
    }
}
