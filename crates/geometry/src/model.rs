//! Lighthouse angle models: a point in the base-station frame ⇄ LH1 angles ⇄
//! LH2 sweep angles, and the ray of an LH1 angle pair.
//!
//! Frames and units: see the crate docs. All angles in radians.
//!
//! * LH1: `h = atan2(y, x)`, `v = atan2(z, x)` of `p_in_bs = (x, y, z)`.
//! * LH2: two light planes tilted by ∓[`LH2_TILT`]. With
//!   `q = tan v / √(1 + tan² h)` (= z / √(x² + y²)):
//!   `a₁ = h + asin(q · tan(−t))`, `a₂ = h + asin(q · tan(+t))`.
//!   Inverse: `h = (a₁ + a₂)/2`, `v = atan2(sin(a₂ − a₁), tan t · (cos a₁ + cos a₂))`.

use nalgebra::{Point3, Unit, Vector3};

use crate::types::Lh1Angles;

/// Tilt of the LH2 light planes, rad (30°).
pub const LH2_TILT: f64 = std::f64::consts::FRAC_PI_6;

/// The two LH2 sweep angles of one sensor, rad: `first` from the plane
/// tilted by −30°, `second` from the plane tilted by +30°.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lh2Sweeps {
    pub first: f64,
    pub second: f64,
}

/// LH1 angles of a point given in the base-station frame.
pub fn lh1_of_point(p_in_bs: &Point3<f64>) -> Lh1Angles {
    Lh1Angles { horizontal: p_in_bs.y.atan2(p_in_bs.x), vertical: p_in_bs.z.atan2(p_in_bs.x) }
}

/// Unit ray in the base-station frame along which a sensor with these LH1
/// angles lies: `normalize(1, tan h, tan v)` (valid for points in front, x > 0).
pub fn ray_of_lh1(a: &Lh1Angles) -> Unit<Vector3<f64>> {
    Unit::new_normalize(Vector3::new(1.0, a.horizontal.tan(), a.vertical.tan()))
}

/// LH1 → LH2 sweep angles.
pub fn lh2_of_lh1(a: &Lh1Angles) -> Lh2Sweeps {
    let th = a.horizontal.tan();
    let q = a.vertical.tan() / (1.0 + th * th).sqrt();
    let tt = LH2_TILT.tan();
    Lh2Sweeps {
        first: a.horizontal + (q * -tt).clamp(-1.0, 1.0).asin(),
        second: a.horizontal + (q * tt).clamp(-1.0, 1.0).asin(),
    }
}

/// LH2 sweep angles → LH1 angles (the firmware's conversion).
pub fn lh1_of_lh2(s: &Lh2Sweeps) -> Lh1Angles {
    Lh1Angles {
        horizontal: 0.5 * (s.first + s.second),
        vertical: (s.second - s.first).sin().atan2(LH2_TILT.tan() * (s.first.cos() + s.second.cos())),
    }
}

/// LH2 rotor periods of channels 0..=15 in counts of a 48 MHz clock, as the
/// stations announce them (the firmware's `CYCLE_PERIODS`,
/// `pulse_processor_v2.c`, which halves them for its 24 MHz clock).
const LH2_CYCLE_48MHZ: [u32; 16] = [
    959000, 957000, 953000, 949000, 947000, 943000, 941000, 939000, 937000, 929000, 919000, 911000, 907000, 901000,
    893000, 887000,
];

/// Rotor period of the LH2 station on channel `bs` (0-based), s (≈ 18.5–20 ms).
pub fn lh2_rotor_period_s(bs: u8) -> Option<f64> {
    LH2_CYCLE_48MHZ.get(usize::from(bs)).map(|&c| f64::from(c) / 48e6)
}

/// Sweep `k` (0 first, 1 second) of an LH2 rotor reaches raw angle `a` at
/// rotor phase `(a + PHASE[k]) / 2π` of the revolution: the firmware's
/// angle of a sweep is `offset · 2π / period − π ± π/3`
/// (`calculateAngles`, `pulse_processor_v2.c`), i.e. the first plane is at
/// angle 0 a third of a revolution after the rotor's start, the second two
/// thirds after it.
const LH2_SWEEP_PHASE: [f64; 2] = [2.0 * std::f64::consts::FRAC_PI_3, 4.0 * std::f64::consts::FRAC_PI_3];

/// When each sweep crossed each sensor, s, relative to the packet's time
/// taken as the instant the second sweep crossed the deck (the mean of the
/// four sensors' second-sweep instants): `[sensor][sweep]`.
///
/// `raw` are the angles as measured, before calibration (the rotor phase at
/// the crossing *is* the raw angle; a station's calibration moves the
/// plane, not the clock). An LH2 packet is complete, and the firmware
/// computes its angles, when the second sweep has passed, so a packet's
/// recording or receive time is that instant plus a latency common to all
/// packets, which a moving sample's reference time absorbs.
///
/// The first sweep is ≈ a third of a revolution (6.5 ms) earlier: a deck at
/// 1 m/s moves 6.5 mm between the two planes, 2 mrad at 3 m, fifty times
/// the angle noise, so the two sweeps of one packet are two measurements at
/// two poses, not one.
pub fn lh2_sweep_offsets_s(raw: &[Lh2Sweeps; 4], period_s: f64) -> [[f64; 2]; 4] {
    let mean_second = raw.iter().map(|s| s.second).sum::<f64>() / 4.0;
    let to_s = period_s / (2.0 * std::f64::consts::PI);
    let ref_phase = mean_second + LH2_SWEEP_PHASE[1];
    raw.map(|s| [(s.first + LH2_SWEEP_PHASE[0] - ref_phase) * to_s, (s.second + LH2_SWEEP_PHASE[1] - ref_phase) * to_s])
}

/// Ideal LH2 sweep angle of a point in the base-station frame for sweep `k`
/// (0: plane tilted −30°, 1: +30°): `atan2(y, x) + asin(z·tan(t_k)/√(x²+y²))`
/// (the forward half of [`lh2_of_lh1`]), and its gradient in the point,
/// `∂a/∂q` (1×3, rad/m):
/// ```text
/// ρ² = x² + y²,  u = z·T/ρ,  c = 1/√(1 − u²)
/// ∂a/∂q = (−y/ρ² − c·u·x/ρ², x/ρ² − c·u·y/ρ², c·T/ρ)
/// ```
#[inline]
pub fn lh2_sweep_of_point(q: &Vector3<f64>, k: usize) -> (f64, Vector3<f64>) {
    let t = if k == 0 { -LH2_TILT_TAN } else { LH2_TILT_TAN };
    // the gradient as [`lh2_sweep_residual`] forms it (one reciprocal of ρ)
    let rho2 = (q.x * q.x + q.y * q.y).max(1e-300);
    let inv_rho = 1.0 / rho2.sqrt();
    let inv_rho2 = inv_rho * inv_rho;
    let u = (q.z * t * inv_rho).clamp(-1.0, 1.0);
    let c = 1.0 / (1.0 - u * u).max(1e-300).sqrt();
    let a = q.y.atan2(q.x) + u.asin();
    let cu = c * u * inv_rho2;
    (a, Vector3::new(-q.y * inv_rho2 - cu * q.x, q.x * inv_rho2 - cu * q.y, c * t * inv_rho))
}

/// `wrap(m − a_k(q))` for a measured sweep angle `m` given as `(cos m,
/// sin m)`, and `∂a_k/∂q` (both as in [`lh2_sweep_of_point`]). The cosine
/// and sine of the predicted angle `atan2(y, x) + asin(u)` follow from those
/// of its two terms, `(x, y)/ρ` and `(√(1 − u²), u)`, so only the small
/// difference from the measurement needs an arctangent
/// (crate::residual::atan2_small): no `atan2` or `asin` call for an inlier,
/// the same value to rounding. The gradient's `1/ρ²` and `1/ρ` are products
/// of one reciprocal: this runs for every sweep of every trial step, and a
/// division costs several multiplications (on the lighthouse16 hall the
/// seven divisions of the plain formula were a fifth of the moving samples'
/// linearisation).
#[inline]
pub fn lh2_sweep_residual(q: &Vector3<f64>, k: usize, cos_m: f64, sin_m: f64) -> (f64, Vector3<f64>) {
    let t = if k == 0 { -LH2_TILT_TAN } else { LH2_TILT_TAN };
    let rho2 = (q.x * q.x + q.y * q.y).max(1e-300);
    let inv_rho = 1.0 / rho2.sqrt();
    let inv_rho2 = inv_rho * inv_rho;
    let u = (q.z * t * inv_rho).clamp(-1.0, 1.0);
    let cos_b = (1.0 - u * u).max(1e-300).sqrt();
    let c = 1.0 / cos_b;
    // ρ·(cos a, sin a) of the predicted angle a, then the angle of m − a
    let (ca, sa) = (q.x * cos_b - q.y * u, q.y * cos_b + q.x * u);
    let r = crate::residual::atan2_small(sin_m * ca - cos_m * sa, cos_m * ca + sin_m * sa);
    let cu = c * u * inv_rho2;
    (r, Vector3::new(-q.y * inv_rho2 - cu * q.x, q.x * inv_rho2 - cu * q.y, c * t * inv_rho))
}

/// `tan(30°)`.
const LH2_TILT_TAN: f64 = 0.577_350_269_189_625_8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lh2_round_trip() {
        for &(h, v) in &[(0.0, 0.0), (0.123, -0.987), (-0.6, 0.4), (1.0, 0.0)] {
            let a = Lh1Angles { horizontal: h, vertical: v };
            let b = lh1_of_lh2(&lh2_of_lh1(&a));
            assert!((a.horizontal - b.horizontal).abs() < 1e-12, "{a:?} {b:?}");
            assert!((a.vertical - b.vertical).abs() < 1e-12, "{a:?} {b:?}");
        }
    }

    #[test]
    fn sweep_residual_matches_the_angle_difference() {
        let mut n = 0;
        for i in 0..2000 {
            let f = i as f64;
            let q = Vector3::new(1.0 + 3.0 * (0.37 * f).sin().abs(), 2.0 * (0.71 * f).cos(), 1.5 * (0.53 * f).sin());
            let k = i % 2;
            let (a, da) = lh2_sweep_of_point(&q, k);
            // measurements near the prediction (inliers) and far from it
            let m = a + if i % 3 == 0 { 2.5 * (1.3 * f).sin() } else { 1e-3 * (1.7 * f).cos() };
            let (r, dr) = lh2_sweep_residual(&q, k, m.cos(), m.sin());
            let want = crate::residual::wrap_angle(m - a);
            assert!((r - want).abs() < 1e-14, "{q:?} {k}: {r} vs {want}");
            assert_eq!(dr, da);
            n += 1;
        }
        assert_eq!(n, 2000);
    }

    #[test]
    fn zero_vertical_gives_equal_sweeps() {
        let s = lh2_of_lh1(&Lh1Angles { horizontal: 1.0, vertical: 0.0 });
        assert_eq!(s.first, s.second);
    }

    #[test]
    fn ray_matches_point_direction() {
        let p = Point3::new(2.0, -0.5, 0.7);
        let r = ray_of_lh1(&lh1_of_point(&p));
        assert!((r.into_inner() - p.coords.normalize()).norm() < 1e-12);
    }
}
