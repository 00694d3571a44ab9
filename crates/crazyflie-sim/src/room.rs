//! What a real room does to the angle stream on top of the exact angles of the geometry
//! crate's scene: sweep noise, lost packets, short occlusions of one station, reflections,
//! and the deck's limit on stations received at once. Field of view, range and incidence are
//! not here: [`lhgeo_geometry::sim::Visibility`] already decides them (LH2 150° × 110°, the
//! scene's range, 80° incidence) in [`crate::SimCrazyflie::angles_at`].
//!
//! [`RoomEffects::none`] is the perfect room (and the default, so existing figures stay
//! exact); [`RoomEffects::classroom`] is the realistic preset the page's classroom uses.
//!
//! Determinism: occlusions are a pure function of (seed, station, time), so the angle stream
//! and the `bsReceive` log variable agree and do not depend on how often the simulator is
//! polled; loss, noise and reflections come from the Crazyflie's own seeded room RNG, drawn
//! in packet-time order.

use std::time::Duration;

use lhgeo_geometry::sim::{NoiseDomain, NoiseModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Imperfections of the simulated room (module docs). Units: rad, s, probabilities 0..=1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoomEffects {
    /// Gaussian noise of every packet: σ in rad, on each LH2 sweep angle
    /// ([`NoiseDomain::Lh2`]) or on each LH1 angle. σ = 0: exact angles.
    pub noise: NoiseModel,
    /// Probability that the deck decodes nothing of one rotation of a station (a packet
    /// missing from the stream), per packet.
    pub packet_loss: f64,
    /// Mean rate of occlusions of one station (someone walks through its beam), per second;
    /// at most one starts per station per [`OCCLUSION_BIN`].
    pub occlusion_rate_hz: f64,
    /// Shortest and longest occlusion (uniform in between; the longest is capped at
    /// [`OCCLUSION_BIN`]).
    pub occlusion: [Duration; 2],
    /// Probability that a packet is a reflection: one sweep angle of one sensor timed off a
    /// wall or a window instead of the direct beam, per packet.
    pub reflection_rate: f64,
    /// Smallest and largest offset of that sweep angle, rad (sign random, uniform between).
    pub reflection_offset: [f64; 2],
    /// At most this many stations received at once (`None`: every one in view). Among the
    /// stations in view and not occluded the deck takes those whose light is strongest at
    /// it: the largest cos(incidence) / range² (irradiance of a beam on the sensor plane).
    pub max_stations: Option<usize>,
    /// A station that stops being received keeps its place this long before another one
    /// takes it (the receiver re-locks on the next station only after it lost one), so any
    /// time window shorter than this holds at most `max_stations` stations.
    pub handover: Duration,
}

/// Time bins of the occlusion schedule: each station may start one occlusion per bin.
pub const OCCLUSION_BIN: Duration = Duration::from_secs(1);

impl Default for RoomEffects {
    fn default() -> Self {
        RoomEffects::none()
    }
}

impl RoomEffects {
    /// The perfect room: exact angles, every packet of every station in view.
    pub fn none() -> RoomEffects {
        RoomEffects {
            noise: NoiseModel { sigma: 0.0, domain: NoiseDomain::Lh2 },
            packet_loss: 0.0,
            occlusion_rate_hz: 0.0,
            occlusion: [Duration::ZERO; 2],
            reflection_rate: 0.0,
            reflection_offset: [0.0; 2],
            max_stations: None,
            handover: Duration::ZERO,
        }
    }

    /// A realistic LH2 room for the classroom:
    /// * σ = 4e-5 rad per sweep angle: the static noise of the real 16-station recording
    ///   (2–5e-5 rad per angle, the same σ as the geometry crate's benchmark scenes);
    /// * 2 % of the rotations not decoded;
    /// * each station occluded about once every 10 s, for 0.1–0.3 s (shorter than the
    ///   capture's 0.3 s look-back, so a space sample finds a window with every station);
    /// * 1 packet in 1000 a reflection, one sweep angle off by 1–4° (the real recording
    ///   has none in 11 000 static packets: a classroom has more walls and windows near);
    /// * at most 4 stations received at once, hand-over after 100 ms (5 rotations).
    pub fn classroom() -> RoomEffects {
        RoomEffects {
            noise: NoiseModel { sigma: 4e-5, domain: NoiseDomain::Lh2 },
            packet_loss: 0.02,
            occlusion_rate_hz: 0.1,
            occlusion: [Duration::from_millis(100), Duration::from_millis(300)],
            reflection_rate: 1e-3,
            reflection_offset: [1f64.to_radians(), 4f64.to_radians()],
            max_stations: Some(4),
            handover: Duration::from_millis(100),
        }
    }

    /// Is station `slot` occluded at `t` (pure in `seed`, `slot`, `t`; module docs)?
    pub fn occluded(&self, seed: u64, slot: u8, t: Duration) -> bool {
        if self.occlusion_rate_hz <= 0.0 || self.occlusion[1].is_zero() {
            return false;
        }
        let bin = OCCLUSION_BIN.as_secs_f64();
        let k = (t.as_secs_f64() / bin).floor() as u64;
        // An occlusion is at most one bin long: only this bin's and the previous one's reach t.
        (k.saturating_sub(1)..=k).any(|b| {
            let (start, len) = self.occlusion_in_bin(seed, slot, b);
            let from = b as f64 * bin + start;
            len > 0.0 && (from..from + len).contains(&t.as_secs_f64())
        })
    }

    /// (start within the bin, length) of station `slot`'s occlusion in bin `b`, s; length 0
    /// when none starts there.
    fn occlusion_in_bin(&self, seed: u64, slot: u8, b: u64) -> (f64, f64) {
        let bin = OCCLUSION_BIN.as_secs_f64();
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed ^ mix((u64::from(slot) << 56) ^ b)));
        if !rng.random_bool((self.occlusion_rate_hz * bin).clamp(0.0, 1.0)) {
            return (0.0, 0.0);
        }
        let start = rng.random::<f64>() * bin;
        let (lo, hi) = (self.occlusion[0].as_secs_f64().min(bin), self.occlusion[1].as_secs_f64().min(bin));
        let len = if hi > lo { rng.random_range(lo..=hi) } else { hi };
        (start, len)
    }
}

/// SplitMix64's finaliser: well-spread seeds from (seed, station, bin).
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn occlusions_are_as_frequent_and_as_long_as_configured() {
        let fx = RoomEffects::classroom();
        let step = Duration::from_millis(10);
        let (mut occluded, mut starts, mut was, mut run, mut longest) = (0u32, 0u32, false, 0u32, 0u32);
        let n = 100_000; // 1000 s
        for i in 0..n {
            let o = fx.occluded(7, 3, step * i);
            occluded += o as u32;
            starts += (o && !was) as u32;
            run = if o { run + 1 } else { 0 };
            longest = longest.max(run);
            was = o;
        }
        // 0.1 per second for 1000 s: ≈ 100 occlusions of 0.2 s on average (2 % of the time).
        assert!((70..130).contains(&starts), "{starts} occlusions");
        let share = occluded as f64 / n as f64;
        assert!((0.01..0.03).contains(&share), "occluded {share}");
        assert!(longest as u64 * 10 <= 300 + 10, "longest {} ms", longest * 10);
        assert!(!RoomEffects::none().occluded(7, 3, Duration::from_secs(3)));
    }
}
