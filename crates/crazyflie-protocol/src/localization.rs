//! Localization port (6), generic channel (1): Lighthouse angle streams and persist.
//!
//! Byte 0 of the payload is the packet type.
//!
//! Angle stream, type 10 (`0x0A`), 22 bytes:
//!
//! | Byte | Type | Content |
//! |---|---|---|
//! | 0 | u8 | `0x0A` |
//! | 1 | u8 | base-station slot |
//! | 2 | f32 | sweep 0 (horizontal) angle of sensor 0, rad |
//! | 6, 8, 10 | fp16 | `angle0 − angle_k`, k = 1, 2, 3 |
//! | 12 | f32 | sweep 1 (vertical) angle of sensor 0, rad |
//! | 16, 18, 20 | fp16 | differences for sweep 1 |
//!
//! Matched stream, type 12 (`0x0C`): the same 22 bytes plus byte 22 = `group_id << 4 | bs_count`.
//! Decoders ignore trailing bytes beyond these lengths (forward compatibility).
//!
//! Persist, type 11 (`0x0B`): request `[0x0B, geo_mask:u16, calib_mask:u16]`, reply
//! `[0x0B, result]` (1 = all stored, 0 = failure).
//!
//! fp16 is IEEE binary16. [`f16_to_f32`] is a standard decoder (subnormals decoded as such);
//! [`f32_to_f16_firmware`] mimics the firmware's converter: |x| < 2⁻¹⁵ → 0, [2⁻¹⁵, 2⁻¹⁴)
//! gets a zero exponent field, round half-up on the first dropped bit, |x| ≥ 2¹⁶ → ±inf,
//! NaN → `0x7E00`.

use crate::crtp::{Channel, CrtpPacket, Header, Port};
use crate::error::{ProtocolError, Result};
use crate::lighthouse::{BsBitmap, LighthouseLayout, MAX_PERSIST_SLOT};
use crate::wire::Reader;

/// The generic channel carrying these packets.
pub const GENERIC_CHANNEL: Channel = Channel::C1;
/// Param `locSrv.enLhAngleStream` (u8, 1 = on).
pub const PARAM_ANGLE_STREAM: (&str, &str) = ("locSrv", "enLhAngleStream");
/// Param `locSrv.enLhMtchStm` (u8: 0 off, 1..=254 groups, 255 continuous).
pub const PARAM_MATCHED_STREAM: (&str, &str) = ("locSrv", "enLhMtchStm");
/// Param `locSrv.maxTimeLhMtchStm` (u8 ms).
pub const PARAM_MATCHED_MAX_TIME: (&str, &str) = ("locSrv", "maxTimeLhMtchStm");
/// Param `locSrv.minBsLhMtchStm` (u8).
pub const PARAM_MATCHED_MIN_BS: (&str, &str) = ("locSrv", "minBsLhMtchStm");

/// Packet types on 6:1 used here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
#[non_exhaustive]
pub enum LocPacketType {
    /// 10: per-base-station angle stream.
    AngleStream = 10,
    /// 11: persist geometry/calibration (request and reply).
    PersistData = 11,
    /// 12: matched angle stream.
    MatchedAngleStream = 12,
}

/// Decodes IEEE binary16 bits to `f32` (exact; subnormals, ±0, ±inf, NaN included).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h & 0x8000) << 16;
    let exp = u32::from((h >> 10) & 0x1F);
    let man = u32::from(h & 0x03FF);
    match exp {
        0 => {
            // zero or subnormal: man × 2^-24, exactly representable
            let v = man as f32 * (1.0 / 16_777_216.0);
            if sign != 0 {
                -v
            } else {
                v
            }
        }
        0x1F => f32::from_bits(sign | 0x7F80_0000 | (man << 13)),
        _ => f32::from_bits(sign | ((exp + 112) << 23) | (man << 13)),
    }
}

/// Encodes `f32` to binary16 bits the way the Crazyflie firmware does (see module docs).
pub fn f32_to_f16_firmware(x: f32) -> u16 {
    let n = x.to_bits();
    let s = ((n >> 31) as u16) << 15;
    let e = (n >> 23) & 0xFF;
    let m = n & 0x007F_FFFF;
    if e == 0xFF && m != 0 {
        return 0x7E00;
    }
    if e > 127 + 15 {
        return s | 0x7C00;
    }
    if e < 127 - 15 {
        return 0;
    }
    // a mantissa carry propagates into the exponent (up to inf)
    let h = ((e + 15 - 127) << 10) + (m >> 13) + ((m >> 12) & 1);
    s | (h.min(0x7C00) as u16)
}

/// One sweep of an angle-stream packet in wire form.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SweepDiffs {
    /// Angle of sensor 0, rad.
    pub angle0: f32,
    /// fp16 bits of `angle0 − angle_k` for sensors k = 1, 2, 3.
    pub diffs: [u16; 3],
}

impl SweepDiffs {
    /// Encodes four sensor angles with the firmware's fp16 converter.
    pub fn from_angles(a: [f32; 4]) -> SweepDiffs {
        SweepDiffs { angle0: a[0], diffs: [1, 2, 3].map(|k| f32_to_f16_firmware(a[0] - a[k])) }
    }

    /// The four sensor angles: `angle_k = angle0 − f16(diff_k)`.
    pub fn angles(&self) -> [f32; 4] {
        let d = self.diffs.map(f16_to_f32);
        [self.angle0, self.angle0 - d[0], self.angle0 - d[1], self.angle0 - d[2]]
    }

    fn read(r: &mut Reader) -> Result<SweepDiffs> {
        let angle0 = r.f32()?;
        Ok(SweepDiffs { angle0, diffs: [r.u16()?, r.u16()?, r.u16()?] })
    }

    fn write(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.angle0.to_le_bytes());
        for d in self.diffs {
            out.extend_from_slice(&d.to_le_bytes());
        }
    }
}

/// Angle stream packet (type 10): calibrated LH1(-equivalent) angles of the 4 deck sensors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AngleStreamPacket {
    /// Base-station slot (0-based).
    pub base_station: u8,
    /// Sweep 0 (horizontal) and sweep 1 (vertical).
    pub sweeps: [SweepDiffs; 2],
}

impl AngleStreamPacket {
    /// Payload length.
    pub const SIZE: usize = 22;

    /// Builds a packet from `angles[sweep][sensor]` as the firmware does.
    pub fn from_angles(base_station: u8, angles: [[f32; 4]; 2]) -> AngleStreamPacket {
        AngleStreamPacket { base_station, sweeps: angles.map(SweepDiffs::from_angles) }
    }

    /// `angles[sweep][sensor]`, radians (sweep 0 horizontal, 1 vertical).
    pub fn angles(&self) -> [[f32; 4]; 2] {
        self.sweeps.map(|s| s.angles())
    }

    /// Per sensor `(horizontal, vertical)` angles, radians, sensor order 0..=3
    /// (the layout of the geometry crate's `BsVectors`).
    pub fn sensor_angles(&self) -> [(f32, f32); 4] {
        let [h, v] = self.angles();
        [(h[0], v[0]), (h[1], v[1]), (h[2], v[2]), (h[3], v[3])]
    }

    /// Decodes a 6:1 payload of type 10.
    pub fn decode(data: &[u8]) -> Result<AngleStreamPacket> {
        let mut r = Reader::new("angle stream packet", data);
        r.expect(LocPacketType::AngleStream as u8)?;
        Self::read_body(&mut r)
    }

    fn read_body(r: &mut Reader) -> Result<AngleStreamPacket> {
        let base_station = r.u8()?;
        let s0 = SweepDiffs::read(r)?;
        let s1 = SweepDiffs::read(r)?;
        Ok(AngleStreamPacket { base_station, sweeps: [s0, s1] })
    }

    fn write_body(&self, out: &mut Vec<u8>) {
        out.push(self.base_station);
        for s in &self.sweeps {
            s.write(out);
        }
    }

    /// The 22-byte payload.
    pub fn encode(&self) -> Vec<u8> {
        let mut v = vec![LocPacketType::AngleStream as u8];
        self.write_body(&mut v);
        v
    }

    /// The packet on 6:1 (device side).
    pub fn to_packet(&self) -> CrtpPacket {
        loc_packet(self.encode())
    }
}

/// Matched angle stream packet (type 12).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MatchedAngleStreamPacket {
    /// The angles (same layout as type 10).
    pub angles: AngleStreamPacket,
    /// Group id, 0..=15 (wraps).
    pub group_id: u8,
    /// Number of packets in the group, 0..=15.
    pub bs_count: u8,
}

impl MatchedAngleStreamPacket {
    /// Payload length.
    pub const SIZE: usize = 23;

    /// Decodes a 6:1 payload of type 12.
    pub fn decode(data: &[u8]) -> Result<MatchedAngleStreamPacket> {
        let mut r = Reader::new("matched angle stream packet", data);
        r.expect(LocPacketType::MatchedAngleStream as u8)?;
        let angles = AngleStreamPacket::read_body(&mut r)?;
        let g = r.u8()?;
        Ok(MatchedAngleStreamPacket { angles, group_id: g >> 4, bs_count: g & 0x0F })
    }

    /// The 23-byte payload. `Err` if group id or count exceed 15.
    pub fn encode(&self) -> Result<Vec<u8>> {
        for (what, v) in [("matched group id", self.group_id), ("matched bs count", self.bs_count)] {
            if v > 15 {
                return Err(ProtocolError::OutOfRange { what, value: v.into(), min: 0, max: 15 });
            }
        }
        let mut v = vec![LocPacketType::MatchedAngleStream as u8];
        self.angles.write_body(&mut v);
        v.push(self.group_id << 4 | self.bs_count);
        Ok(v)
    }

    /// The packet on 6:1 (device side).
    pub fn to_packet(&self) -> Result<CrtpPacket> {
        Ok(loc_packet(self.encode()?))
    }
}

/// Persist request: store the RAM geometry/calibration of the masked slots to flash.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PersistRequest {
    geo: BsBitmap,
    calib: BsBitmap,
}

impl PersistRequest {
    /// Payload length.
    pub const SIZE: usize = 5;

    /// A request for the slots in the masks, for a Lighthouse memory with `layout`.
    /// Bits ≥ N are ignored by the firmware and allowed (cflib sends all 16); bits of
    /// existing slots above 9 are refused because the firmware's key generation asserts.
    pub fn new(geo_mask: u16, calib_mask: u16, layout: LighthouseLayout) -> Result<PersistRequest> {
        let dangerous: u16 = (u32::from(MAX_PERSIST_SLOT) + 1..u32::from(layout.slots())).fold(0, |m, i| m | (1 << i));
        if (geo_mask | calib_mask) & dangerous != 0 {
            return Err(ProtocolError::Forbidden {
                what: "persist of a slot above 9 (firmware key generation asserts)",
            });
        }
        Ok(PersistRequest { geo: BsBitmap(geo_mask), calib: BsBitmap(calib_mask) })
    }

    /// Geometry mask.
    pub fn geo_mask(&self) -> BsBitmap {
        self.geo
    }

    /// Calibration mask.
    pub fn calib_mask(&self) -> BsBitmap {
        self.calib
    }

    /// `[0x0B, geo:u16, calib:u16]`.
    pub fn encode(&self) -> Vec<u8> {
        let mut v = vec![LocPacketType::PersistData as u8];
        v.extend_from_slice(&self.geo.0.to_le_bytes());
        v.extend_from_slice(&self.calib.0.to_le_bytes());
        v
    }

    /// The request on 6:1.
    pub fn to_packet(&self) -> CrtpPacket {
        loc_packet(self.encode())
    }

    /// Device side: decodes the request (masks as sent, unvalidated).
    pub fn decode(data: &[u8]) -> Result<PersistRequest> {
        let mut r = Reader::new("persist request", data);
        r.expect(LocPacketType::PersistData as u8)?;
        let geo = BsBitmap(r.u16()?);
        let calib = BsBitmap(r.u16()?);
        r.finish()?;
        Ok(PersistRequest { geo, calib })
    }
}

/// Persist reply `[0x0B, result]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PersistReply {
    /// 1 = all stored, 0 = failure.
    pub result: u8,
}

impl PersistReply {
    /// `true` if the firmware reports success (result ≠ 0).
    pub fn is_success(&self) -> bool {
        self.result != 0
    }

    /// Decodes the reply payload.
    pub fn decode(data: &[u8]) -> Result<PersistReply> {
        let mut r = Reader::new("persist reply", data);
        r.expect(LocPacketType::PersistData as u8)?;
        let result = r.u8()?;
        r.finish()?;
        Ok(PersistReply { result })
    }

    /// `[0x0B, result]`.
    pub fn encode(&self) -> Vec<u8> {
        vec![LocPacketType::PersistData as u8, self.result]
    }

    /// The reply on 6:1 (device side).
    pub fn to_packet(&self) -> CrtpPacket {
        loc_packet(self.encode())
    }
}

/// A packet the Crazyflie sends on 6:1.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum LocPacket {
    /// Type 10.
    AngleStream(AngleStreamPacket),
    /// Type 12.
    MatchedAngleStream(MatchedAngleStreamPacket),
    /// Type 11 reply.
    PersistReply(PersistReply),
    /// Another type (not decoded).
    Other {
        /// Byte 0.
        packet_type: u8,
    },
}

impl LocPacket {
    /// Decodes a 6:1 payload from the Crazyflie.
    pub fn decode(data: &[u8]) -> Result<LocPacket> {
        let t = *data.first().ok_or(ProtocolError::Truncated { what: "localization packet", expected: 1, got: 0 })?;
        Ok(match t {
            10 => LocPacket::AngleStream(AngleStreamPacket::decode(data)?),
            11 => LocPacket::PersistReply(PersistReply::decode(data)?),
            12 => LocPacket::MatchedAngleStream(MatchedAngleStreamPacket::decode(data)?),
            packet_type => LocPacket::Other { packet_type },
        })
    }

    /// Decodes a packet if it is on 6:1 (`Ok(None)` for other ports/channels).
    pub fn from_packet(p: &CrtpPacket) -> Result<Option<LocPacket>> {
        if p.header() != Header::new(Port::LOCALIZATION, GENERIC_CHANNEL) {
            return Ok(None);
        }
        LocPacket::decode(p.data()).map(Some)
    }
}

fn loc_packet(data: Vec<u8>) -> CrtpPacket {
    // every payload built here is at most 23 bytes
    CrtpPacket::with_header(Header::new(Port::LOCALIZATION, GENERIC_CHANNEL), data)
        .unwrap_or_else(|_| CrtpPacket::null())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference decoder in f64 from the binary16 definition.
    fn f16_reference(h: u16) -> f64 {
        let s = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
        let e = i32::from((h >> 10) & 0x1F);
        let m = f64::from(h & 0x3FF);
        match e {
            0 => s * m * 2f64.powi(-24),
            31 if m == 0.0 => s * f64::INFINITY,
            31 => f64::NAN,
            _ => s * (1.0 + m / 1024.0) * 2f64.powi(e - 15),
        }
    }

    #[test]
    fn f16_decoder_exhaustive() {
        for h in 0..=u16::MAX {
            let got = f16_to_f32(h);
            let want = f16_reference(h);
            if want.is_nan() {
                assert!(got.is_nan(), "{h:#06x}");
            } else {
                assert_eq!(f64::from(got), want, "{h:#06x}");
                assert_eq!(got.is_sign_negative(), h & 0x8000 != 0, "{h:#06x}");
            }
        }
    }

    #[test]
    fn firmware_encoder_round_trips_normals() {
        for h in 0..=u16::MAX {
            let e = (h >> 10) & 0x1F;
            if (1..31).contains(&e) {
                assert_eq!(f32_to_f16_firmware(f16_to_f32(h)), h, "{h:#06x}");
            }
        }
    }

    #[test]
    fn firmware_encoder_vectors() {
        assert_eq!(f32_to_f16_firmware(1.0), 0x3C00);
        assert_eq!(f32_to_f16_firmware(-2.0), 0xC000);
        assert_eq!(f32_to_f16_firmware(0.0), 0x0000);
        assert_eq!(f32_to_f16_firmware(-0.0), 0x0000);
        assert_eq!(f32_to_f16_firmware(65504.0), 0x7BFF);
        assert_eq!(f32_to_f16_firmware(65536.0), 0x7C00);
        assert_eq!(f32_to_f16_firmware(-1e9), 0xFC00);
        assert_eq!(f32_to_f16_firmware(f32::INFINITY), 0x7C00);
        assert_eq!(f32_to_f16_firmware(f32::NEG_INFINITY), 0xFC00);
        assert_eq!(f32_to_f16_firmware(f32::NAN), 0x7E00);
        // round half-up (IEEE round-to-even would give 0x3C00)
        assert_eq!(f32_to_f16_firmware(1.0 + 2f32.powi(-11)), 0x3C01);
        // below 2^-15 flushes to zero; [2^-15, 2^-14) keeps only mantissa bits
        assert_eq!(f32_to_f16_firmware(2f32.powi(-16)), 0x0000);
        assert_eq!(f32_to_f16_firmware(1.5 * 2f32.powi(-15)), 0x0200);
        assert_eq!(f32_to_f16_firmware(2f32.powi(-14)), 0x0400);
        // carry from mantissa into exponent
        assert_eq!(f32_to_f16_firmware(f16_to_f32(0x3BFF) + 2f32.powi(-12)), 0x3C00);
    }

    const ANGLE_VECTOR: [u8; 22] = [
        0x0A, 0x01, // type, bs 1
        0x00, 0x00, 0x00, 0x3F, // x0 = 0.5
        0x00, 0x2C, 0x00, 0xA8, 0x00, 0x38, // 0.0625, -0.03125, 0.5
        0x00, 0x00, 0x80, 0xBE, // y0 = -0.25
        0x00, 0x3C, 0x00, 0x00, 0x00, 0xC0, // 1.0, 0.0, -2.0
    ];

    #[test]
    fn angle_stream_vector() {
        let p = AngleStreamPacket::decode(&ANGLE_VECTOR).unwrap();
        assert_eq!(p.base_station, 1);
        assert_eq!(p.angles(), [[0.5, 0.4375, 0.53125, 0.0], [-0.25, -1.25, -0.25, 1.75]]);
        assert_eq!(p.sensor_angles()[1], (0.4375, -1.25));
        assert_eq!(p.encode(), ANGLE_VECTOR.to_vec());
        let q = AngleStreamPacket::from_angles(1, p.angles());
        assert_eq!(q, p);
        assert_eq!(q.to_packet().to_bytes()[0], 0x61);
        assert!(AngleStreamPacket::decode(&ANGLE_VECTOR[..21]).is_err());
        let mut wrong = ANGLE_VECTOR;
        wrong[0] = 0x0C;
        assert!(AngleStreamPacket::decode(&wrong).is_err());
        assert_eq!(LocPacket::decode(&ANGLE_VECTOR).unwrap(), LocPacket::AngleStream(p));
    }

    #[test]
    fn matched_stream_vector() {
        let mut v = ANGLE_VECTOR.to_vec();
        v[0] = 0x0C;
        v.push(0x53); // group 5, 3 base stations
        let m = MatchedAngleStreamPacket::decode(&v).unwrap();
        assert_eq!((m.group_id, m.bs_count, m.angles.base_station), (5, 3, 1));
        assert_eq!(m.encode().unwrap(), v);
        assert!(MatchedAngleStreamPacket::decode(&v[..22]).is_err());
        assert!(MatchedAngleStreamPacket { group_id: 16, ..m }.encode().is_err());
        assert_eq!(LocPacket::decode(&v).unwrap(), LocPacket::MatchedAngleStream(m));
    }

    #[test]
    fn angles_survive_encoding_within_fp16_precision() {
        let a = [[0.1234f32, 0.1300, 0.1100, 0.1250], [-0.5, -0.4871, -0.5123, -0.50001]];
        let p = AngleStreamPacket::decode(&AngleStreamPacket::from_angles(3, a).encode()).unwrap();
        for (s, sweep) in p.angles().iter().enumerate() {
            for (k, &x) in sweep.iter().enumerate() {
                // fp16 half-ulp at these magnitudes is < 4e-6; diffs below 2^-15 flush to 0
                assert!((x - a[s][k]).abs() < 3.1e-5, "{s} {k} {x}");
            }
        }
    }

    #[test]
    fn persist_vectors() {
        let layout = LighthouseLayout::with_slots(4).unwrap();
        // masks 0xAAAA (calibration) and 0x5555 (geometry): bits >= N are ignored by the firmware
        let p = PersistRequest::new(0x5555, 0xAAAA, layout).unwrap();
        assert_eq!(p.encode(), vec![0x0B, 0x55, 0x55, 0xAA, 0xAA]);
        assert_eq!(p.to_packet().to_bytes(), vec![0x61, 0x0B, 0x55, 0x55, 0xAA, 0xAA]);
        assert_eq!(PersistRequest::decode(&p.encode()).unwrap(), p);
        assert_eq!(p.geo_mask().iter().collect::<Vec<_>>(), vec![0, 2, 4, 6, 8, 10, 12, 14]);
        let p = PersistRequest::new(0b0011, 0, layout).unwrap();
        assert_eq!(p.encode(), vec![0x0B, 0x03, 0x00, 0x00, 0x00]);
        // a custom build with 16 slots would assert on bit 10..15
        let big = LighthouseLayout::with_slots(16).unwrap();
        assert!(matches!(PersistRequest::new(1 << 10, 0, big), Err(ProtocolError::Forbidden { .. })));
        assert!(PersistRequest::new(0, 1 << 15, big).is_err());
        assert!(PersistRequest::new(0x03FF, 0x03FF, big).is_ok());
        assert!(PersistRequest::decode(&[0x0B, 1, 0, 0]).is_err());

        let ok = PersistReply::decode(&[0x0B, 1]).unwrap();
        assert!(ok.is_success());
        assert!(!PersistReply::decode(&[0x0B, 0]).unwrap().is_success());
        assert_eq!(ok.encode(), vec![0x0B, 1]);
        assert_eq!(LocPacket::decode(&[0x0B, 1]).unwrap(), LocPacket::PersistReply(ok));
        assert_eq!(LocPacket::decode(&[0x08, 1, 2]).unwrap(), LocPacket::Other { packet_type: 8 });
        assert!(LocPacket::decode(&[]).is_err());
        let other_port = CrtpPacket::new(Port::LOG, Channel::C1, vec![0x0B, 1]).unwrap();
        assert_eq!(LocPacket::from_packet(&other_port).unwrap(), None);
        assert_eq!(LocPacket::from_packet(&ok.to_packet()).unwrap(), Some(LocPacket::PersistReply(ok)));
    }
}
