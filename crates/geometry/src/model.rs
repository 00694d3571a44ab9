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
