//! IPPE — Infinitesimal Plane-based Pose Estimation of the deck from one base
//! station's four sensor angles.
//!
//! Reference: T. Collins and A. Bartoli, "Infinitesimal Plane-based Pose
//! Estimation", International Journal of Computer Vision 109(3), 2014.
//! Written from the paper; no OpenCV, no upstream port.
//!
//! ## Contract
//! [`ippe`] returns **0–2 candidates** `bs_from_cf`, sorted by reprojection
//! error (best first). It returns an empty `Vec` — never panics — when the
//! input is degenerate: fewer than 4 sensors' worth of finite angles, angles
//! at or beyond ±90° (no projection on the plane x = 1), collinear or
//! non-coplanar model points, a singular homography, or when no candidate
//! puts the deck in front of the base station.
//!
//! ## Camera convention
//! IPPE is stated for a pinhole camera looking along +z with normalised image
//! points `(u, w) = (x/z, y/z)`. The base-station frame looks along +X; with
//! the cyclic (hence proper) relabelling `c = (y_bs, z_bs, x_bs)` the image
//! point of a sensor is exactly `(u, w) = (tan h, tan v)` of its LH1 angles.
//! `bs_from_c` maps `(c_x, c_y, c_z) ↦ (c_z, c_x, c_y)`.
//!
//! ## Algorithm (symbols are the paper's; only used as locals)
//! Steps 3–6 are the paper's Algorithm 1 (the two rotations from the
//! homography Jacobian `J` at the model origin and the image point `v`).
//! 1. Model: the sensors in a plane frame (centroid at 0, plane z = 0):
//!    `mᵢ ∈ ℝ²`. `cf_from_plane` comes from the scatter matrix's eigenvectors.
//! 2. Homography `H` (model plane → image), scaled so that `H₃₃ = 1`. With
//!    exactly 4 points (the deck) it is the exact interpolating homography,
//!    in closed form through the unit square (see *Four-point homography*
//!    below; the deck's half `M` is computed once per deck in [`IppeDeck`]);
//!    with more points, the normalised DLT (Hartley) by an SVD.
//! 3. Its Jacobian at the model origin (the paper's first-order expansion):
//!    `J = [[H₁₁ − H₃₁H₁₃, H₁₂ − H₃₂H₁₃], [H₂₁ − H₃₁H₂₃, H₂₂ − H₃₂H₂₃]]`, and the
//!    image of the origin `v = (H₁₃, H₂₃)`.
//! 4. `R_v` = the rotation taking the optical axis `ẑ` onto the ray `(v, 1)`:
//!    with `s = ‖(v, 1)‖`, `t = ‖v‖`, `K = [[0,0,v₁],[0,0,v₂],[−v₁,−v₂,0]]/t`,
//!    `R_v = I + (t/s)·K + (1 − 1/s)·K²` (`R_v = I` if `t = 0`).
//! 5. `B = [I₂ | −v]·R_v[:, 0..2]`, `A = B⁻¹J`, `γ = σ_max(A)`, `R̃ = A/γ`.
//!    Complete `R̃` to a 3×2 matrix with orthonormal columns by the row
//!    `bᵀ = (√(1 − r₁₁² − r₂₁²), ±√(1 − r₁₂² − r₂₂²))` (sign making the columns
//!    orthogonal), third column `(c, a)` = cross product of the first two.
//! 6. The two solutions (the planar two-fold ambiguity):
//!    `R₁ = R_v·[[R̃, c],[bᵀ, a]]`, `R₂ = R_v·[[R̃, −c],[−bᵀ, a]]`.
//! 7. For each `R`, the translation by linear least squares of the 2N
//!    perspective equations `u·(Rm + t)_z = (Rm + t)_x`, `w·(Rm + t)_z = (Rm + t)_y`
//!    (the paper solves the same system in closed form).
//! 8. Reprojection error: RMS over the 8 LH1 angles (rad) of
//!    `lh1(bs_from_cf · sensor) − measured`, evaluated without trig from the
//!    image points' tangents (`reprojection_rms_tan`).
//!
//! ## Four-point homography
//! Four correspondences in general position (no three collinear) determine
//! the homography exactly (8 equations, 8 unknowns), so the DLT's SVD only
//! finds its exact null vector. Instead, `H = Q·M`: `M` maps the model points
//! onto the unit square's corners `(0,0), (1,0), (1,1), (0,1)` and `Q` maps
//! those corners onto the image points `q₀…q₃`. `Q` has a closed form (the
//! square-to-quadrilateral map, Heckbert 1989, *Fundamentals of Texture
//! Mapping and Image Warping*, §2.2.3), derived here as follows. With
//! `Q = [[a, b, c], [d, e, f], [g, h, 1]]`, the corner `(0,0) ↦ q₀` gives
//! `(c, f) = q₀`; `(1,0) ↦ q₁` and `(0,1) ↦ q₃` give
//! `(a, d) = q₁ − q₀ + g·q₁` and `(b, e) = q₃ − q₀ + h·q₃`; then `(1,1) ↦ q₂`
//! leaves the 2×2 linear system `g·(q₁ − q₂) + h·(q₃ − q₂) = q₀ − q₁ + q₂ − q₃`
//! (Cramer's rule; `g = h = 0`, an affine map, when the quad is a
//! parallelogram). Its determinant vanishes iff `q₁, q₂, q₃` are collinear.
//! `M = P⁻¹` with `P` the same map onto the model points.

#![allow(clippy::neg_cmp_op_on_partial_ord)] // `!(x > 0.0)` deliberately also rejects NaN

use nalgebra::{
    DMatrix, Matrix2, Matrix3, Point2, Point3, Rotation3, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3,
};

use crate::model::lh1_of_point;
use crate::residual::atan2_small;
use crate::types::{BsVectors, DeckGeometry, Pose};

/// One IPPE solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IppeCandidate {
    /// Pose of the deck in the base-station frame: `p_in_bs = bs_from_cf · p_in_cf`.
    pub bs_from_cf: Pose,
    /// RMS over the 8 angles of (reprojected − measured), rad.
    pub reprojection_rms: f64,
}

/// Largest |angle| accepted, rad (just under 90°: the projection `tan` must be finite).
const MAX_ANGLE: f64 = 1.55;

/// Both IPPE candidates of the deck pose from one base station's angles,
/// best (smallest reprojection RMS) first. See the module docs for the
/// contract: 0–2 candidates, empty if degenerate.
pub fn ippe(deck: &DeckGeometry, angles: &BsVectors) -> Vec<IppeCandidate> {
    match IppeDeck::new(deck) {
        Some(prepared) => prepared.ippe(deck, angles),
        None => Vec::new(),
    }
}

/// The deck-only part of [`ippe`] (its plane frame), computed once for many
/// measurements of the same deck: `IppeDeck::new(deck)?.ippe(deck, angles)`
/// is exactly `ippe(deck, angles)` (`None` = every `ippe` call is empty).
#[derive(Clone, Copy, Debug)]
pub(crate) struct IppeDeck {
    model: [Point2<f64>; 4],
    /// `M`: model plane → unit square (module docs, *Four-point homography*).
    square_from_model: Matrix3<f64>,
    plane_from_cf: Pose,
    bs_from_c: Pose,
}

impl IppeDeck {
    pub(crate) fn new(deck: &DeckGeometry) -> Option<Self> {
        if deck.sensors.iter().any(|p| !p.coords.iter().all(|c| c.is_finite())) {
            return None;
        }
        let (cf_from_plane, model) = plane_frame(&deck.sensors)?;
        let bs_from_c = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 0.0, 1.0, //
            1.0, 0.0, 0.0, //
            0.0, 1.0, 0.0,
        ));
        let bs_from_c = Pose::from_parts(Translation3::identity(), UnitQuaternion::from_rotation_matrix(&bs_from_c));
        let square_from_model = square_from_quad(&model)?;
        Some(IppeDeck { model, square_from_model, plane_from_cf: cf_from_plane.inverse(), bs_from_c })
    }

    /// [`ippe`] for the deck this was made from.
    pub(crate) fn ippe(&self, deck: &DeckGeometry, angles: &BsVectors) -> Vec<IppeCandidate> {
        let mut image = [Point2::origin(); 4];
        for (i, a) in angles.0.iter().enumerate() {
            if !(a.horizontal.is_finite() && a.vertical.is_finite())
                || a.horizontal.abs() > MAX_ANGLE
                || a.vertical.abs() > MAX_ANGLE
            {
                return Vec::new();
            }
            image[i] = Point2::new(a.horizontal.tan(), a.vertical.tan());
        }
        let Some(h) = homography4(&self.square_from_model, &image) else {
            return Vec::new();
        };
        let mut out: Vec<IppeCandidate> = ippe_from_homography(&h, &self.model, &image)
            .into_iter()
            .flatten()
            .filter_map(|(r, t)| {
                let c_from_plane = Pose::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r));
                let bs_from_cf = self.bs_from_c * c_from_plane * self.plane_from_cf;
                let rms = reprojection_rms_tan(deck, &image, &bs_from_cf)?;
                Some(IppeCandidate { bs_from_cf, reprojection_rms: rms })
            })
            .collect();
        crate::ordered::sort_by(&mut out, |a, b| a.reprojection_rms.total_cmp(&b.reprojection_rms));
        out
    }
}

/// RMS over the 8 angles of (reprojected − measured) for a deck pose, rad;
/// `None` if a sensor is not in front of the base station (x ≤ 0).
pub fn reprojection_rms(deck: &DeckGeometry, angles: &BsVectors, bs_from_cf: &Pose) -> Option<f64> {
    let mut sum = 0.0;
    for (s, a) in deck.sensors.iter().zip(angles.0.iter()) {
        let p = bs_from_cf * s;
        if !(p.x > 0.0) {
            return None;
        }
        let m = lh1_of_point(&p);
        sum += (m.horizontal - a.horizontal).powi(2) + (m.vertical - a.vertical).powi(2);
    }
    let rms = (sum / 8.0).sqrt();
    rms.is_finite().then_some(rms)
}

/// [`reprojection_rms`] to rounding (more accurate: no difference of two
/// large angles), given the measured angles' tangents `image` (the IPPE
/// image points) — no trig in the common case: for `x > 0` and a measured
/// angle `m` with `tan m = u`, `atan2(y, x) − m = atan2(y − u·x, x + u·y)`
/// (rotate `(x, y)` by `−m` and divide by `cos m > 0`), evaluated by
/// crate::residual::atan2_small.
fn reprojection_rms_tan(deck: &DeckGeometry, image: &[Point2<f64>; 4], bs_from_cf: &Pose) -> Option<f64> {
    let mut sum = 0.0;
    for (s, q) in deck.sensors.iter().zip(image) {
        let p = bs_from_cf * s;
        if !(p.x > 0.0) {
            return None;
        }
        let dh = atan2_small(p.y - q.x * p.x, p.x + q.x * p.y);
        let dv = atan2_small(p.z - q.y * p.x, p.x + q.y * p.z);
        sum += dh * dh + dv * dv;
    }
    let rms = (sum / 8.0).sqrt();
    rms.is_finite().then_some(rms)
}

/// `cf_from_plane` (plane frame: centroid at the origin, the sensors in its
/// z = 0 plane) and the sensors' 2-D coordinates in that plane; `None` if the
/// sensors are collinear or not coplanar (relative tolerance 1e-6).
fn plane_frame(sensors: &[Point3<f64>; 4]) -> Option<(Pose, [Point2<f64>; 4])> {
    let centroid = sensors.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / 4.0;
    let scatter = sensors.iter().fold(Matrix3::zeros(), |s, p| {
        let d = p.coords - centroid;
        s + d * d.transpose()
    });
    let eig = scatter.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    crate::ordered::sort_by(&mut idx, |&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]).then(a.cmp(&b)));
    let (l0, l1, l2) = (eig.eigenvalues[idx[0]], eig.eigenvalues[idx[1]], eig.eigenvalues[idx[2]]);
    if !(l0 > 0.0) || l1 < 1e-6 * l0 || l2 > 1e-6 * l0 {
        return None;
    }
    // Prefer the deck's own axes when it already lies in z = 0 (exact and readable).
    let (e1, e2) = if sensors.iter().all(|p| (p.z - centroid.z).abs() <= 1e-12 * (1.0 + l0.sqrt())) {
        (Vector3::x(), Vector3::y())
    } else {
        let e1: Vector3<f64> = eig.eigenvectors.column(idx[0]).into_owned();
        let e2: Vector3<f64> = eig.eigenvectors.column(idx[1]).into_owned();
        (e1, e2)
    };
    let n = e1.cross(&e2);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[e1, e2, n]));
    let cf_from_plane = Pose::from_parts(Translation3::from(centroid), UnitQuaternion::from_rotation_matrix(&rot));
    let model = sensors.map(|p| {
        let d = p.coords - centroid;
        Point2::new(e1.dot(&d), e2.dot(&d))
    });
    Some((cf_from_plane, model))
}

/// Similarity `T` (3×3) moving `pts` to centroid 0 and mean distance √2.
fn normalising_transform(pts: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector2::zeros(), |s, p| s + p.coords) / n;
    let mean_dist = pts.iter().map(|p| (p.coords - c).norm()).sum::<f64>() / n;
    if !(mean_dist > 0.0) || !mean_dist.is_finite() || !spread_in_2d(pts, &c) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Some(Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0))
}

/// Whether `pts` (centroid `c`) are not (nearly) collinear: collinear points
/// (e.g. a deck seen edge-on) have no homography.
fn spread_in_2d(pts: &[Point2<f64>], c: &Vector2<f64>) -> bool {
    let scatter = pts.iter().fold(Matrix2::zeros(), |m, p| {
        let d = p.coords - c;
        m + d * d.transpose()
    });
    let tr = scatter.trace();
    scatter.determinant() > 1e-12 * tr * tr
}

/// `Q`: the homography taking the unit square's corners `(0,0), (1,0), (1,1),
/// (0,1)` onto `q[0..4]`, with `Q₃₃ = 1` (module docs, *Four-point
/// homography*). Computed about the quad's centroid (better conditioned when
/// the quad is small and far from the origin, as a deck's image is).
/// `None` if `q₁, q₂, q₃` are (nearly) collinear or the input is not finite.
fn square_to_quad(q: &[Point2<f64>; 4]) -> Option<Matrix3<f64>> {
    let c = (q[0].coords + q[1].coords + q[2].coords + q[3].coords) / 4.0;
    let [p0, p1, p2, p3] = q.map(|p| p.coords - c);
    let d1 = p1 - p2;
    let d3 = p3 - p2;
    let sum = p0 - p1 + p2 - p3;
    let det = d1.x * d3.y - d3.x * d1.y;
    // Relative test: `det` scales with the square of the quad's size.
    let size = d1.norm_squared().max(d3.norm_squared());
    if !(det.abs() > 1e-12 * size) || !det.is_finite() {
        return None;
    }
    let g = (sum.x * d3.y - d3.x * sum.y) / det;
    let h = (d1.x * sum.y - sum.x * d1.y) / det;
    let col0 = p1 - p0 + p1 * g;
    let col1 = p3 - p0 + p3 * h;
    // Centred map, then the translation back by `c` (pre-multiplication).
    let (a, d) = (col0.x + c.x * g, col0.y + c.y * g);
    let (b, e) = (col1.x + c.x * h, col1.y + c.y * h);
    Some(Matrix3::new(a, b, p0.x + c.x, d, e, p0.y + c.y, g, h, 1.0))
}

/// `M`: the homography taking the four model points onto the unit square
/// (the inverse of [`square_to_quad`]); `None` if degenerate.
fn square_from_quad(model: &[Point2<f64>; 4]) -> Option<Matrix3<f64>> {
    let m = square_to_quad(model)?.try_inverse()?;
    m.iter().all(|x| x.is_finite()).then_some(m)
}

/// The exact 4-point homography `image ≃ H · model` as `Q·M`, with
/// `M = square_from_model` (from [`square_from_quad`]), scaled to `H₃₃ = 1`.
/// `None` for collinear or degenerate image points (the same collinearity
/// test as the DLT path).
fn homography4(square_from_model: &Matrix3<f64>, image: &[Point2<f64>; 4]) -> Option<Matrix3<f64>> {
    let c = image.iter().fold(Vector2::zeros(), |s, p| s + p.coords) / 4.0;
    if !spread_in_2d(image, &c) {
        return None;
    }
    let h = square_to_quad(image)? * square_from_model;
    if !(h[(2, 2)].abs() > 1e-12 * h.norm()) {
        return None;
    }
    let h = h / h[(2, 2)];
    h.iter().all(|x| x.is_finite()).then_some(h)
}

/// Normalised DLT homography `image ≃ H · model`, scaled to `H₃₃ = 1`.
fn homography(model: &[Point2<f64>], image: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    homography_with(model, image, true)
}

/// [`homography`]; `allow_fixed = false` forces the heap-allocated SVD (tests).
fn homography_with(model: &[Point2<f64>], image: &[Point2<f64>], allow_fixed: bool) -> Option<Matrix3<f64>> {
    let tm = normalising_transform(model)?;
    let ti = normalising_transform(image)?;
    let n = model.len();
    let rows = (2 * n).max(9);
    let fill = |a: &mut dyn FnMut(usize, usize, f64)| {
        for (k, (m, q)) in model.iter().zip(image).enumerate() {
            let m = tm * m.to_homogeneous();
            let q = ti * q.to_homogeneous();
            let (x, y) = (m.x / m.z, m.y / m.z);
            let (u, w) = (q.x / q.z, q.y / q.z);
            let r0 = [0.0, 0.0, 0.0, -x, -y, -1.0, w * x, w * y, w];
            let r1 = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u];
            for j in 0..9 {
                a(2 * k, j, r0[j]);
                a(2 * k + 1, j, r1[j]);
            }
        }
    };
    // The same SVD either way; the fixed-size one (the deck's 4 sensors,
    // padded to 9 rows) avoids the heap.
    // the right singular vector of the smallest singular value, as a 3×3
    macro_rules! null_vector {
        ($a:expr) => {{
            let svd = $a.svd(false, true);
            let v_t = svd.v_t?;
            let (imin, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
            let h = v_t.row(imin);
            Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8])
        }};
    }
    let hn = if rows == 9 && allow_fixed {
        let mut a = SMatrix::<f64, 9, 9>::zeros();
        fill(&mut |r, c, v| a[(r, c)] = v);
        null_vector!(a)
    } else {
        let mut a = DMatrix::<f64>::zeros(rows, 9);
        fill(&mut |r, c, v| a[(r, c)] = v);
        null_vector!(a)
    };
    let h = ti.try_inverse()? * hn * tm;
    if !(h[(2, 2)].abs() > 1e-12 * h.norm()) {
        return None;
    }
    let h = h / h[(2, 2)];
    h.iter().all(|x| x.is_finite()).then_some(h)
}

/// IPPE in the paper's setting: planar model points (plane z = 0, centred on
/// the origin for best conditioning) and normalised image points of a
/// +z-looking camera. Returns 0–2 `(c_from_plane rotation, translation)`
/// with the plane in front of the camera (`t_z > 0`), unsorted. Exactly 4
/// points use the closed-form homography, more the DLT (module docs).
pub fn ippe_planar(model: &[Point2<f64>], image: &[Point2<f64>]) -> Vec<(Rotation3<f64>, Vector3<f64>)> {
    if model.len() < 4 || model.len() != image.len() {
        return Vec::new();
    }
    let h = match (<&[Point2<f64>; 4]>::try_from(model), <&[Point2<f64>; 4]>::try_from(image)) {
        // Exactly 4 points: the closed-form homography (module docs). The
        // model must be spread in 2-D too (the DLT path tests both).
        (Ok(m), Ok(q)) if spread_in_2d(model, &(m.iter().fold(Vector2::zeros(), |s, p| s + p.coords) / 4.0)) => {
            square_from_quad(m).and_then(|sm| homography4(&sm, q))
        }
        (Ok(_), Ok(_)) => None,
        _ => homography(model, image),
    };
    let Some(h) = h else {
        return Vec::new();
    };
    ippe_from_homography(&h, model, image).into_iter().flatten().collect()
}

/// Steps 3–7 from the homography `h` (`H₃₃ = 1`): the 0–2 solutions with
/// the plane in front of the camera.
fn ippe_from_homography(
    h: &Matrix3<f64>,
    model: &[Point2<f64>],
    image: &[Point2<f64>],
) -> [Option<(Rotation3<f64>, Vector3<f64>)>; 2] {
    let none = [None, None];
    // Step 3: Jacobian of the homography at the model origin, image of the origin.
    let j = Matrix2::new(
        h[(0, 0)] - h[(2, 0)] * h[(0, 2)],
        h[(0, 1)] - h[(2, 1)] * h[(0, 2)],
        h[(1, 0)] - h[(2, 0)] * h[(1, 2)],
        h[(1, 1)] - h[(2, 1)] * h[(1, 2)],
    );
    let v = Vector2::new(h[(0, 2)], h[(1, 2)]);
    // Step 4: R_v.
    let t = v.norm();
    let s = (t * t + 1.0).sqrt();
    let rv = if t <= f64::EPSILON {
        Matrix3::identity()
    } else {
        let k = Matrix3::new(0.0, 0.0, v.x, 0.0, 0.0, v.y, -v.x, -v.y, 0.0) / t;
        Matrix3::identity() + k * (t / s) + k * k * (1.0 - 1.0 / s)
    };
    // Step 5.
    let b = Matrix2::new(
        rv[(0, 0)] - v.x * rv[(2, 0)],
        rv[(0, 1)] - v.x * rv[(2, 1)],
        rv[(1, 0)] - v.y * rv[(2, 0)],
        rv[(1, 1)] - v.y * rv[(2, 1)],
    );
    let Some(b_inv) = b.try_inverse() else {
        return none;
    };
    let a = b_inv * j;
    let gamma = largest_singular_value_2x2(&a);
    if !(gamma > 0.0) || !gamma.is_finite() {
        return none;
    }
    let r = a / gamma;
    let b1 = (1.0 - r[(0, 0)].powi(2) - r[(1, 0)].powi(2)).max(0.0).sqrt();
    let mut b2 = (1.0 - r[(0, 1)].powi(2) - r[(1, 1)].powi(2)).max(0.0).sqrt();
    if r[(0, 0)] * r[(0, 1)] + r[(1, 0)] * r[(1, 1)] > 0.0 {
        b2 = -b2;
    }
    let col1 = Vector3::new(r[(0, 0)], r[(1, 0)], b1);
    let col2 = Vector3::new(r[(0, 1)], r[(1, 1)], b2);
    let col3 = col1.cross(&col2);
    // Step 6: the two solutions differ by the signs of (c, bᵀ).
    let m1 = Matrix3::from_columns(&[col1, col2, col3]);
    let flip = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
    let m2 = flip * m1 * flip;
    let mut out = none;
    for (m, slot) in [m1, m2].into_iter().zip(out.iter_mut()) {
        let rm = rv * m;
        // Start the projection onto SO(3) from the Gram–Schmidt rotation of
        // `rm` (a few iterations instead of dozens from the identity; the
        // same fixed point to the 1e-12 tolerance).
        let rot = Rotation3::from_matrix_eps(&rm, 1e-12, 100, gram_schmidt(&rm).unwrap_or_else(Rotation3::identity));
        if let Some(tr) = translation_least_squares(&rot, model, image) {
            if tr.z > 0.0 {
                *slot = Some((rot, tr));
            }
        }
    }
    out
}

/// The proper rotation from orthonormalising the first two columns of `m`
/// (third = their cross product); `None` if they are (nearly) dependent.
fn gram_schmidt(m: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    let c0 = m.column(0).into_owned();
    let c1 = m.column(1).into_owned();
    let n0 = c0.norm();
    if !(n0 > 1e-9) {
        return None;
    }
    let e0 = c0 / n0;
    let c1 = c1 - e0 * e0.dot(&c1);
    let n1 = c1.norm();
    if !(n1 > 1e-9) {
        return None;
    }
    let e1 = c1 / n1;
    let r = Matrix3::from_columns(&[e0, e1, e0.cross(&e1)]);
    r.iter().all(|x| x.is_finite()).then(|| Rotation3::from_matrix_unchecked(r))
}

/// Largest singular value of a 2×2 matrix (closed form).
fn largest_singular_value_2x2(a: &Matrix2<f64>) -> f64 {
    let f2 = a.norm_squared();
    let det = a.determinant();
    let disc = (f2 * f2 - 4.0 * det * det).max(0.0).sqrt();
    (0.5 * (f2 + disc)).sqrt()
}

/// Step 7: `t` minimising Σ of the 2N linear perspective equations.
fn translation_least_squares(
    rot: &Rotation3<f64>,
    model: &[Point2<f64>],
    image: &[Point2<f64>],
) -> Option<Vector3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (m, q) in model.iter().zip(image) {
        let p = rot * Vector3::new(m.x, m.y, 0.0);
        // −t_x + u t_z = p_x − u p_z ;  −t_y + w t_z = p_y − w p_z
        for (row, rhs) in
            [(Vector3::new(-1.0, 0.0, q.x), p.x - q.x * p.z), (Vector3::new(0.0, -1.0, q.y), p.y - q.y * p.z)]
        {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    let t = ata.cholesky()?.solve(&atb);
    t.iter().all(|x| x.is_finite()).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    type Quad = [Point2<f64>; 4];

    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut x: u64 = seed;
        move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    /// Plane model of the default deck and the image of a random pose
    /// (1–6 m in front, tilted up to ±0.6 rad, anywhere in a ±0.8 field):
    /// (model, image, true rotation, true translation).
    fn random_view(rnd: &mut impl FnMut() -> f64) -> (Quad, Quad, Rotation3<f64>, Vector3<f64>) {
        let deck = IppeDeck::new(&DeckGeometry::default()).expect("deck");
        let r = Rotation3::from_euler_angles(1.2 * rnd(), 1.2 * rnd(), 6.0 * rnd());
        let z = 3.5 + 5.0 * rnd();
        let t = Vector3::new(1.6 * rnd() * z, 1.6 * rnd() * z, z);
        let image = deck.model.map(|m| {
            let p = r * Vector3::new(m.x, m.y, 0.0) + t;
            Point2::new(p.x / p.z, p.y / p.z)
        });
        (deck.model, image, r, t)
    }

    fn rel_diff(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        (a - b).norm() / a.norm().max(b.norm())
    }

    /// The closed-form square-to-quad map interpolates its four corners.
    #[test]
    fn square_to_quad_maps_the_corners() {
        let mut rnd = rng(0x1234_5678_9abc_def1);
        let corners = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)];
        for _ in 0..2000 {
            let c = Vector2::new(3.0 * rnd(), 3.0 * rnd());
            let s = 10f64.powf(4.0 * rnd());
            let q: [Point2<f64>; 4] = std::array::from_fn(|_| Point2::from(c + Vector2::new(rnd(), rnd()) * s));
            let Some(h) = square_to_quad(&q) else { continue };
            for (k, (x, y)) in corners.iter().enumerate() {
                let p = h * Vector3::new(*x, *y, 1.0);
                let err = (Vector2::new(p.x / p.z, p.y / p.z) - q[k].coords).norm();
                assert!(err <= 1e-9 * (s + c.norm()), "corner {k}: {err} (scale {s})");
            }
        }
        // Collinear q₁, q₂, q₃: no homography.
        let line = [Point2::new(0.0, 1.0), Point2::new(0.0, 0.0), Point2::new(1.0, 0.0), Point2::new(2.0, 0.0)];
        assert!(square_to_quad(&line).is_none());
    }

    /// Noise-free exactness: `H·mᵢ ≃ qᵢ` for the deck's image under random poses.
    #[test]
    fn four_point_homography_is_exact() {
        let mut rnd = rng(0x0bad_cafe_f00d_1234);
        for _ in 0..2000 {
            let (model, image, _, _) = random_view(&mut rnd);
            let sm = square_from_quad(&model).expect("model");
            let h = homography4(&sm, &image).expect("homography");
            assert_eq!(h[(2, 2)], 1.0);
            for (m, q) in model.iter().zip(&image) {
                let p = h * m.to_homogeneous();
                let err = (Vector2::new(p.x / p.z, p.y / p.z) - q.coords).norm();
                assert!(err < 1e-13, "{err}");
            }
        }
    }

    /// The closed form equals the DLT's exact solution (4 points: the DLT
    /// null vector is exact too), on deck views and on random quads.
    #[test]
    fn four_point_homography_matches_dlt() {
        let mut rnd = rng(0x5eed_5eed_5eed_5eed);
        let mut worst: f64 = 0.0;
        for i in 0..4000 {
            let (model, image) = if i % 2 == 0 {
                let (m, q, _, _) = random_view(&mut rnd);
                // noisy image: still exactly 4 points, still one exact homography
                (m, q.map(|p| p + Vector2::new(rnd(), rnd()) * 2e-4))
            } else {
                let m: [Point2<f64>; 4] = std::array::from_fn(|_| Point2::new(0.03 * rnd(), 0.03 * rnd()));
                (m, std::array::from_fn(|_| Point2::new(rnd(), rnd())))
            };
            let dlt = homography_with(&model, &image, false);
            let fast = square_from_quad(&model).and_then(|sm| homography4(&sm, &image));
            match (dlt, fast) {
                (Some(a), Some(b)) => {
                    let d = rel_diff(&a, &b);
                    // random quads can be arbitrarily ill-conditioned (near-collinear triples)
                    if i % 2 == 0 {
                        assert!(d < 1e-9, "view {i}: {d}");
                        worst = worst.max(d);
                    }
                }
                (a, b) => assert!(i % 2 == 1, "view {i}: dlt {a:?} fast {b:?}"),
            }
        }
        assert!(worst < 1e-9, "{worst}");
    }

    /// Angle between two rotations (quaternion form: `Rotation3::angle_to`
    /// is NaN by `acos` rounding at 0).
    fn ang(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
        UnitQuaternion::from_rotation_matrix(a).angle_to(&UnitQuaternion::from_rotation_matrix(b))
    }

    /// The fast path of `ippe_planar` gives the SVD path's poses (noise-free:
    /// the true pose, up to rounding; noisy: the same two candidates).
    #[test]
    fn ippe_fast_path_matches_svd_path() {
        let mut rnd = rng(0xfeed_beef_dead_0042);
        for i in 0..2000 {
            let (model, image, r_true, t_true) = random_view(&mut rnd);
            let image =
                if i % 2 == 0 { image } else { image.map(|p| p + Vector2::new(rnd(), rnd()) * 1e-4 / t_true.z) };
            let fast = ippe_planar(&model, &image);
            let h = homography_with(&model, &image, false).expect("dlt");
            let slow: Vec<_> = ippe_from_homography(&h, &model, &image).into_iter().flatten().collect();
            assert_eq!(fast.len(), slow.len(), "view {i}");
            for ((rf, tf), (rs, ts)) in fast.iter().zip(&slow) {
                // both differ from the truth by up to ~1e-8 near fronto-parallel views (see below)
                assert!(ang(rf, rs) < 1e-7, "view {i}: {}", ang(rf, rs));
                assert!((tf - ts).norm() < 1e-7 * t_true.norm(), "view {i}: {}", (tf - ts).norm());
            }
            if i % 2 == 0 {
                let best =
                    fast.iter().min_by(|a, b| ang(&a.0, &r_true).total_cmp(&ang(&b.0, &r_true))).expect("a candidate");
                assert!(ang(&best.0, &r_true) < 1e-7, "view {i}: {}", ang(&best.0, &r_true));
                assert!((best.1 - t_true).norm() < 1e-7 * t_true.norm(), "view {i}");
            }
        }
    }

    /// Noise-free, the fast path is as accurate as the SVD path against the
    /// truth (the rotation error of either is ~1e-10 typically and ~1e-8 at
    /// worst: near views where the plane faces the camera ray, step 5's
    /// `b = √(1 − ‖r‖²)` turns rounding ε into √ε).
    #[test]
    fn ippe_fast_path_is_as_accurate_as_svd_path() {
        let mut rnd = rng(0x0123_4567_89ab_cdef);
        let n = 4000;
        let (mut sum_fast, mut sum_svd, mut max_fast) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            let (model, image, r_true, t_true) = random_view(&mut rnd);
            let best = |c: Vec<(Rotation3<f64>, Vector3<f64>)>| {
                c.iter()
                    .map(|(r, t)| (ang(r, &r_true), (t - t_true).norm() / t_true.norm()))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .expect("a candidate")
            };
            let (rf, tf) = best(ippe_planar(&model, &image));
            let h = homography_with(&model, &image, false).expect("dlt");
            let (rs, _) = best(ippe_from_homography(&h, &model, &image).into_iter().flatten().collect());
            assert!(tf < 1e-7, "{tf}");
            sum_fast += rf * rf;
            sum_svd += rs * rs;
            max_fast = max_fast.max(rf);
        }
        let (rms_fast, rms_svd) = ((sum_fast / n as f64).sqrt(), (sum_svd / n as f64).sqrt());
        assert!(rms_fast < 1e-9 && rms_fast < 2.0 * rms_svd, "rms fast {rms_fast:e} svd {rms_svd:e}");
        assert!(max_fast < 1e-7, "{max_fast:e}");
    }

    /// The trig-free reprojection RMS equals the definition to rounding.
    #[test]
    fn tangent_reprojection_matches_definition() {
        let mut rnd = rng(0x7777_1234_abcd_0001);
        let deck = DeckGeometry::default();
        let prepared = IppeDeck::new(&deck).expect("deck");
        for i in 0..2000 {
            let r = UnitQuaternion::from_euler_angles(1.2 * rnd(), 1.2 * rnd(), 6.0 * rnd());
            let x = 1.0 + 5.0 * (rnd() + 0.5);
            let pose = Pose::from_parts(Translation3::new(x, 1.6 * rnd() * x, 1.6 * rnd() * x), r);
            // measured: the true angles plus noise from 0 up to 0.1 rad (both branches)
            let sigma = [0.0, 1e-5, 1e-3, 0.1][i % 4];
            let mut angles = BsVectors(deck.sensors.map(|s| lh1_of_point(&(pose * s))));
            for a in angles.0.iter_mut() {
                a.horizontal += sigma * rnd();
                a.vertical += sigma * rnd();
            }
            let image = angles.0.map(|a| Point2::new(a.horizontal.tan(), a.vertical.tan()));
            let exact = reprojection_rms(&deck, &angles, &pose).expect("in front");
            let fast = reprojection_rms_tan(&deck, &image, &pose).expect("in front");
            assert!((exact - fast).abs() < 1e-14, "{i}: {exact} vs {fast}");
            // and the candidates' RMS is that of their poses
            for c in prepared.ippe(&deck, &angles) {
                let e = reprojection_rms(&deck, &angles, &c.bs_from_cf).expect("in front");
                assert!((e - c.reprojection_rms).abs() < 1e-14, "{i}: {e} vs {}", c.reprojection_rms);
            }
        }
    }

    /// The fixed-size SVD path gives bit-identical homographies.
    #[test]
    fn fixed_size_homography_is_identical() {
        let mut rnd = rng(0x9e37_79b9_7f4a_7c15);
        let bits = |m: Option<Matrix3<f64>>| m.map(|m| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
        for _ in 0..2000 {
            let model: Vec<Point2<f64>> = (0..4).map(|_| Point2::new(0.03 * rnd(), 0.03 * rnd())).collect();
            let image: Vec<Point2<f64>> = (0..4).map(|_| Point2::new(rnd(), rnd())).collect();
            assert_eq!(bits(homography_with(&model, &image, true)), bits(homography_with(&model, &image, false)));
        }
    }
}
