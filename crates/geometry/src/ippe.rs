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
//! 2. Homography `H` (model plane → image) by the normalised DLT (Hartley),
//!    scaled so that `H₃₃ = 1`.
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
//!    `lh1(bs_from_cf · sensor) − measured`.

#![allow(clippy::neg_cmp_op_on_partial_ord)] // `!(x > 0.0)` deliberately also rejects NaN

use nalgebra::{DMatrix, Matrix2, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};

use crate::model::lh1_of_point;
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
    if deck.sensors.iter().any(|p| !p.coords.iter().all(|c| c.is_finite())) {
        return Vec::new();
    }
    let Some((cf_from_plane, model)) = plane_frame(&deck.sensors) else {
        return Vec::new();
    };
    let bs_from_c = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, //
        1.0, 0.0, 0.0, //
        0.0, 1.0, 0.0,
    ));
    let plane_from_cf = cf_from_plane.inverse();
    let mut out: Vec<IppeCandidate> = ippe_planar(&model, &image)
        .into_iter()
        .filter_map(|(r, t)| {
            let c_from_plane = Pose::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r));
            let bs_from_c = Pose::from_parts(Translation3::identity(), UnitQuaternion::from_rotation_matrix(&bs_from_c));
            let bs_from_cf = bs_from_c * c_from_plane * plane_from_cf;
            let rms = reprojection_rms(deck, angles, &bs_from_cf)?;
            Some(IppeCandidate { bs_from_cf, reprojection_rms: rms })
        })
        .collect();
    out.sort_by(|a, b| a.reprojection_rms.total_cmp(&b.reprojection_rms));
    out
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
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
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
    if !(mean_dist > 0.0) || !mean_dist.is_finite() {
        return None;
    }
    // Collinear points (e.g. a deck seen edge-on) have no homography.
    let scatter = pts.iter().fold(Matrix2::zeros(), |m, p| {
        let d = p.coords - c;
        m + d * d.transpose()
    });
    let tr = scatter.trace();
    if !(scatter.determinant() > 1e-12 * tr * tr) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Some(Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0))
}

/// Normalised DLT homography `image ≃ H · model`, scaled to `H₃₃ = 1`.
fn homography(model: &[Point2<f64>], image: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    let tm = normalising_transform(model)?;
    let ti = normalising_transform(image)?;
    let n = model.len();
    let rows = (2 * n).max(9);
    let mut a = DMatrix::<f64>::zeros(rows, 9);
    for (k, (m, q)) in model.iter().zip(image).enumerate() {
        let m = tm * m.to_homogeneous();
        let q = ti * q.to_homogeneous();
        let (x, y) = (m.x / m.z, m.y / m.z);
        let (u, w) = (q.x / q.z, q.y / q.z);
        let r0 = [0.0, 0.0, 0.0, -x, -y, -1.0, w * x, w * y, w];
        let r1 = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u];
        for j in 0..9 {
            a[(2 * k, j)] = r0[j];
            a[(2 * k + 1, j)] = r1[j];
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = v_t.row(imin);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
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
/// with the plane in front of the camera (`t_z > 0`), unsorted.
pub fn ippe_planar(model: &[Point2<f64>], image: &[Point2<f64>]) -> Vec<(Rotation3<f64>, Vector3<f64>)> {
    if model.len() < 4 || model.len() != image.len() {
        return Vec::new();
    }
    let Some(h) = homography(model, image) else {
        return Vec::new();
    };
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
        return Vec::new();
    };
    let a = b_inv * j;
    let gamma = largest_singular_value_2x2(&a);
    if !(gamma > 0.0) || !gamma.is_finite() {
        return Vec::new();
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
    let mut out = Vec::with_capacity(2);
    for m in [m1, m2] {
        let rot = Rotation3::from_matrix_eps(&(rv * m), 1e-12, 100, Rotation3::identity());
        if let Some(tr) = translation_least_squares(&rot, model, image) {
            if tr.z > 0.0 {
                out.push((rot, tr));
            }
        }
    }
    out
}

/// Largest singular value of a 2×2 matrix (closed form).
fn largest_singular_value_2x2(a: &Matrix2<f64>) -> f64 {
    let f2 = a.norm_squared();
    let det = a.determinant();
    let disc = (f2 * f2 - 4.0 * det * det).max(0.0).sqrt();
    (0.5 * (f2 + disc)).sqrt()
}

/// Step 7: `t` minimising Σ of the 2N linear perspective equations.
fn translation_least_squares(rot: &Rotation3<f64>, model: &[Point2<f64>], image: &[Point2<f64>]) -> Option<Vector3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (m, q) in model.iter().zip(image) {
        let p = rot * Vector3::new(m.x, m.y, 0.0);
        // −t_x + u t_z = p_x − u p_z ;  −t_y + w t_z = p_y − w p_z
        for (row, rhs) in [
            (Vector3::new(-1.0, 0.0, q.x), p.x - q.x * p.z),
            (Vector3::new(0.0, -1.0, q.y), p.y - q.y * p.z),
        ] {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    let t = ata.cholesky()?.solve(&atb);
    t.iter().all(|x| x.is_finite()).then_some(t)
}
