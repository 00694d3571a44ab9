//! Hand-made µSD event logs for the tests, built byte by byte as the
//! firmware writes them (usddeck.c, `usdWriteTask`, `usddeckWriteEventData`;
//! lighthouse_core.c, `usePulseResult`, for the order of `lhAngle` events).
#![allow(dead_code)] // each test binary uses part of it

use lhgeo_geometry::model::{lh2_of_lh1, Lh2Sweeps};
use lhgeo_geometry::Lh1Angles;

/// CRC-32 as zlib's `crc32` (bitwise, independent of the crate's table).
pub fn zlib_crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

pub fn seal(mut v: Vec<u8>) -> Vec<u8> {
    let c = zlib_crc32(&v);
    v.extend_from_slice(&c.to_le_bytes());
    v
}

/// Header of a version-2 log declaring `lhAngle` as the dataset's
/// firmware does (id 7 here) and `activeMarkerModeChanged` (id 0).
pub fn header() -> Vec<u8> {
    let mut v = b"\xBC\x02\x00\x02\x00".to_vec();
    v.extend_from_slice(b"\x00\x00activeMarkerModeChanged\x00\x01\x00mode(B)\x00");
    v.extend_from_slice(b"\x07\x00lhAngle\x00\x05\x00");
    v.extend_from_slice(b"sensor(B)\x00basestation(B)\x00sweep(B)\x00angle(f)\x00correctedAngle(f)\x00");
    v
}

pub fn lh_angle(v: &mut Vec<u8>, t_us: u64, sensor: u8, bs: u8, sweep: u8, angle: f32, corrected: f32) {
    v.extend_from_slice(&7u16.to_le_bytes());
    v.extend_from_slice(&t_us.to_le_bytes());
    v.extend_from_slice(&[sensor, bs, sweep]);
    v.extend_from_slice(&angle.to_le_bytes());
    v.extend_from_slice(&corrected.to_le_bytes());
}

pub type Set = [[f32; 2]; 4];

/// One `usePulseResult` burst: every station's set, in the firmware's loop
/// order (sensor, station, sweep), 5 µs apart.
pub fn burst(v: &mut Vec<u8>, t_us: u64, sets: &[(u8, Set, Set)]) {
    let mut t = t_us;
    for sensor in 0..4 {
        for (bs, raw, cor) in sets {
            for sweep in 0..2 {
                lh_angle(v, t, sensor as u8, *bs, sweep as u8, raw[sensor][sweep], cor[sensor][sweep]);
                t += 5;
            }
        }
    }
}

/// LH2 sweep angles of four sensors around an LH1 direction `(h, v)`.
pub fn lh2_set(h: f64, v: f64) -> (Set, [Lh1Angles; 4]) {
    let lh1: [Lh1Angles; 4] =
        std::array::from_fn(|s| Lh1Angles { horizontal: h + 0.003 * s as f64, vertical: v - 0.002 * s as f64 });
    let set = lh1.map(|a| {
        let Lh2Sweeps { first, second } = lh2_of_lh1(&a);
        [first as f32, second as f32]
    });
    (set, lh1)
}

/// Two LH2 stations turning every 20 ms, station 1 10 ms after station 0,
/// for `n` rotations each; each burst repeats the other station's last set.
pub fn two_station_log(n: usize) -> Vec<u8> {
    let mut v = header();
    // the active-marker event the dataset uses to align clocks
    v.extend_from_slice(b"\x00\x00");
    v.extend_from_slice(&1_000_000u64.to_le_bytes());
    v.push(1);
    let mut last: Vec<(u8, Set, Set)> = Vec::new();
    for k in 0..n {
        for bs in 0..2u8 {
            let t = 1_000_000 + (k as u64) * 20_000 + u64::from(bs) * 10_000;
            let (cor, _) = lh2_set(0.1 * f64::from(bs) + 1e-3 * k as f64, 0.05 - 1e-3 * k as f64);
            let raw = cor.map(|p| p.map(|a| a - 0.01));
            last.retain(|(b, _, _)| *b != bs);
            last.push((bs, raw, cor));
            last.sort_by_key(|(b, _, _)| *b);
            burst(&mut v, t, &last);
        }
    }
    seal(v)
}
