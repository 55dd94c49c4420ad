//! Planar pose of a square marker: IPPE (Collins & Bartoli 2014, both solutions), the classic
//! decomposition H = K^-1 H~ = [r1 r2 t] (thesis eq. 3.38), reprojection error, and the choice
//! between the two IPPE solutions (the planar ambiguity).
//!
//! Corners are undistorted point by point (never the whole frame), the homography from the
//! marker plane to normalised image coordinates is formed in closed form, and every step is
//! written out in scalar arithmetic so that the pure-Python twin (`cfvision.core.twin.pose`)
//! can follow the same operations in the same order.

use nalgebra::{Matrix3, Vector3};

use crate::error::{ensure_finite_result, ensure_positive, CoreError, CoreResult};
use crate::geometry::{
    check_rotation, rodrigues_from_rotation, rotation_angle_between, undistort_error, CameraModel,
};
use crate::homography::homography_from_square;

/// |sin| of the angle at each corner of the undistorted quad must exceed this: below it the
/// corners are treated as collinear.
pub const MIN_CORNER_SINE: f64 = 1e-6;
/// An edge shorter than this fraction of the quad's perimeter means two corners coincide.
const MIN_EDGE_FRACTION: f64 = 1e-9;
/// The largest singular value of IPPE's 2x2 matrix A is 1/depth (normalised units); below
/// this the marker would be absurdly far away and the pose is meaningless.
const MIN_IPPE_GAMMA: f64 = 1e-12;
/// Default `ratio_threshold` of [`select_pose`]: an error ratio best/second above it marks
/// the two IPPE solutions as ambiguous.
pub const DEFAULT_AMBIGUITY_RATIO: f64 = 0.6;

type M3 = [[f64; 3]; 3];
type Quad = [[f64; 2]; 4];

/// One pose of the marker in the camera frame (x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSolution {
    /// R_cam_marker.
    pub rotation: Matrix3<f64>,
    /// t_cam_marker: the marker centre in the camera frame, metres.
    pub tvec: Vector3<f64>,
    /// Rotation vector of `rotation` (angle in [0, pi]).
    pub rvec: Vector3<f64>,
    /// RMS distance over the 4 corners between the observed and the reprojected corner, in
    /// distorted pixels; infinite if a corner would lie behind the camera.
    pub reprojection_error_px: f64,
}

/// The outcome of [`select_pose`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoseChoice {
    /// Index of the chosen solution.
    pub index: usize,
    /// True when the best and the second-best reprojection errors were too close to tell the
    /// solutions apart (ratio above the threshold).
    pub ambiguous: bool,
}

/// The marker's corners in its own plane, in OpenCV's order: (-h, h), (h, h), (h, -h), (-h, -h).
pub fn square_model_points(half_length: f64) -> [[f64; 2]; 4] {
    [
        [-half_length, half_length],
        [half_length, half_length],
        [half_length, -half_length],
        [-half_length, -half_length],
    ]
}

/// Undistorts the 4 corners to normalised coordinates.
pub fn undistort_corners(
    corners_px: &[[f64; 2]; 4],
    camera: &CameraModel,
) -> CoreResult<[[f64; 2]; 4]> {
    let mut out = [[0.0; 2]; 4];
    for (i, (p, o)) in corners_px.iter().zip(out.iter_mut()).enumerate() {
        *o = camera
            .undistort(p[0], p[1])
            .map_err(|why| undistort_error("corners_px", i, p, why))?;
    }
    Ok(out)
}

/// Requires a strictly convex quadrilateral (the image of a square in front of the camera):
/// no coinciding corners, no three collinear, no self-intersection.
pub fn check_convex_quad(name: &'static str, quad: &[[f64; 2]; 4]) -> CoreResult<()> {
    let mut edges = [[0.0; 2]; 4];
    let mut lengths = [0.0; 4];
    for i in 0..4 {
        let (p, q) = (quad[i], quad[(i + 1) % 4]);
        edges[i] = [q[0] - p[0], q[1] - p[1]];
        lengths[i] = (edges[i][0] * edges[i][0] + edges[i][1] * edges[i][1]).sqrt();
    }
    let perimeter = lengths[0] + lengths[1] + lengths[2] + lengths[3];
    for (i, length) in lengths.iter().enumerate() {
        if *length <= MIN_EDGE_FRACTION * perimeter {
            return Err(CoreError::degenerate(
                name,
                format!("corners {i} and {} coincide", (i + 1) % 4),
            ));
        }
    }
    let mut sign = 0.0;
    for i in 0..4 {
        let (a, b) = (edges[(i + 3) % 4], edges[i]);
        let sine = (a[0] * b[1] - a[1] * b[0]) / (lengths[(i + 3) % 4] * lengths[i]);
        if sine.abs() <= MIN_CORNER_SINE {
            return Err(CoreError::degenerate(
                name,
                format!(
                    "corners {}, {i}, {} are collinear (|sin| = {:.3e})",
                    (i + 3) % 4,
                    (i + 1) % 4,
                    sine.abs()
                ),
            ));
        }
        if sign == 0.0 {
            sign = sine.signum();
        } else if sine.signum() != sign {
            return Err(CoreError::degenerate(
                name,
                "the corners do not form a convex quadrilateral (self-intersecting or out of \
                 order)",
            ));
        }
    }
    Ok(())
}

#[inline]
fn mul3(a: &M3, b: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}

fn to_matrix(m: &M3) -> Matrix3<f64> {
    Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

/// The two IPPE rotations from the homography `h` (H[2, 2] = 1) that maps the centred marker
/// plane onto normalised image coordinates. IPPE works with the first-order (affine)
/// behaviour of `h` at the marker centre: its Jacobian J there and the ray v to the centre.
pub fn ippe_rotations(h: &Matrix3<f64>) -> CoreResult<(Matrix3<f64>, Matrix3<f64>)> {
    // The centre (0, 0) images to v; J = d(image)/d(plane) at the centre.
    let v0 = h[(0, 2)];
    let v1 = h[(1, 2)];
    let j00 = h[(0, 0)] - h[(2, 0)] * v0;
    let j01 = h[(0, 1)] - h[(2, 1)] * v0;
    let j10 = h[(1, 0)] - h[(2, 0)] * v1;
    let j11 = h[(1, 1)] - h[(2, 1)] * v1;
    // Rv: the rotation turning the optical axis onto the unit ray p through the centre.
    let n = (v0 * v0 + v1 * v1 + 1.0).sqrt();
    let (px, py, c) = (v0 / n, v1 / n, 1.0 / n);
    let k = 1.0 / (1.0 + c);
    let rv: M3 = [
        [1.0 - px * px * k, -px * py * k, px],
        [-px * py * k, 1.0 - py * py * k, py],
        [-px, -py, 1.0 - (px * px + py * py) * k],
    ];
    // In the frame rotated by Rv, J = B R22 / depth with B = [I | -v] Rv[:, :2]; so
    // A = B^-1 J is the top-left 2x2 block of a rotation, scaled by 1/depth.
    let b00 = rv[0][0] - v0 * rv[2][0];
    let b01 = rv[0][1] - v0 * rv[2][1];
    let b10 = rv[1][0] - v1 * rv[2][0];
    let b11 = rv[1][1] - v1 * rv[2][1];
    let det_b = b00 * b11 - b01 * b10;
    let a00 = (b11 * j00 - b01 * j10) / det_b;
    let a01 = (b11 * j01 - b01 * j11) / det_b;
    let a10 = (b00 * j10 - b10 * j00) / det_b;
    let a11 = (b00 * j11 - b10 * j01) / det_b;
    // gamma = largest singular value of A, from the eigenvalues of A^T A.
    let ata00 = a00 * a00 + a10 * a10;
    let ata01 = a00 * a01 + a10 * a11;
    let ata11 = a01 * a01 + a11 * a11;
    let diff = ata00 - ata11;
    let gamma = (0.5 * (ata00 + ata11 + (diff * diff + 4.0 * ata01 * ata01).sqrt())).sqrt();
    if gamma.is_nan() || gamma < MIN_IPPE_GAMMA {
        return Err(CoreError::degenerate(
            "corners_px",
            format!("IPPE: the homography has no usable Jacobian (gamma = {gamma:.3e})"),
        ));
    }
    let r00 = a00 / gamma;
    let r01 = a01 / gamma;
    let r10 = a10 / gamma;
    let r11 = a11 / gamma;
    // Complete the two columns to unit length; b0 b1 = -(c0 . c1) keeps them orthogonal.
    // The clamp absorbs rounding when the marker faces the camera (b -> 0).
    let b0 = (1.0 - r00 * r00 - r10 * r10).max(0.0).sqrt();
    let mut b1 = (1.0 - r01 * r01 - r11 * r11).max(0.0).sqrt();
    if r00 * r01 + r10 * r11 > 0.0 {
        b1 = -b1;
    }
    // Third column = first x second; the second solution flips the sign of (b0, b1).
    let c0 = r10 * b1 - b0 * r11;
    let c1 = b0 * r01 - r00 * b1;
    let c2 = r00 * r11 - r10 * r01;
    let first: M3 = [[r00, r01, c0], [r10, r11, c1], [b0, b1, c2]];
    let second: M3 = [[r00, r01, -c0], [r10, r11, -c1], [-b0, -b1, c2]];
    Ok((
        to_matrix(&mul3(&rv, &first)),
        to_matrix(&mul3(&rv, &second)),
    ))
}

/// The translation that, with rotation `r`, best fits the model points to the normalised
/// image points in the linear (algebraic) least-squares sense: for each point,
/// t0 - u t2 = u rz - rx and t1 - v t2 = v rz - ry, with (rx, ry, rz) = R [X, Y, 0].
pub fn translation_for_rotation(
    r: &Matrix3<f64>,
    model: &[[f64; 2]; 4],
    image_norm: &[[f64; 2]; 4],
) -> Vector3<f64> {
    let mut bx = [0.0; 4];
    let mut by = [0.0; 4];
    let (mut su, mut sv, mut sbx, mut sby) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..4 {
        let [mx, my] = model[i];
        let [u, v] = image_norm[i];
        let rx = r[(0, 0)] * mx + r[(0, 1)] * my;
        let ry = r[(1, 0)] * mx + r[(1, 1)] * my;
        let rz = r[(2, 0)] * mx + r[(2, 1)] * my;
        bx[i] = u * rz - rx;
        by[i] = v * rz - ry;
        su += u;
        sv += v;
        sbx += bx[i];
        sby += by[i];
    }
    // Normal equations solved with centred image coordinates (no cancellation for small,
    // off-axis markers).
    let (mu, mv) = (su / 4.0, sv / 4.0);
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..4 {
        let du = image_norm[i][0] - mu;
        let dv = image_norm[i][1] - mv;
        num += du * bx[i] + dv * by[i];
        den += du * du + dv * dv;
    }
    let t2 = -num / den;
    Vector3::new(sbx / 4.0 + mu * t2, sby / 4.0 + mv * t2, t2)
}

/// RMS over the 4 corners of the distance between `corners_px` and the model corners
/// projected with (R, t) through the lens model; infinite if a corner is behind the camera.
pub fn reprojection_error_px(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    model: &[[f64; 2]; 4],
    corners_px: &[[f64; 2]; 4],
    camera: &CameraModel,
) -> f64 {
    let mut sum = 0.0;
    for i in 0..4 {
        let [mx, my] = model[i];
        let x = r[(0, 0)] * mx + r[(0, 1)] * my + t[0];
        let y = r[(1, 0)] * mx + r[(1, 1)] * my + t[1];
        let z = r[(2, 0)] * mx + r[(2, 1)] * my + t[2];
        if z <= 0.0 {
            return f64::INFINITY;
        }
        let p = camera.distort(x / z, y / z);
        let dx = p[0] - corners_px[i][0];
        let dy = p[1] - corners_px[i][1];
        sum += dx * dx + dy * dy;
    }
    (sum / 4.0).sqrt()
}

fn solution(
    rotation: Matrix3<f64>,
    tvec: Vector3<f64>,
    model: &[[f64; 2]; 4],
    corners_px: &[[f64; 2]; 4],
    camera: &CameraModel,
) -> PoseSolution {
    PoseSolution {
        rotation,
        tvec,
        rvec: rodrigues_from_rotation(&rotation),
        reprojection_error_px: reprojection_error_px(&rotation, &tvec, model, corners_px, camera),
    }
}

const OVERFLOW_NAME: &str = "marker_length_m";
const OVERFLOW_WHAT: &str = "pose from corners_px, camera_matrix and marker_length_m";

/// Finite inputs can still overflow (e.g. marker_length_m = 1e308): such a pose is refused
/// rather than handed on with inf or NaN in it (the reprojection error may be inf).
fn ensure_finite_pose(sol: &PoseSolution) -> CoreResult<()> {
    let values = [
        sol.rotation.as_slice(),
        sol.tvec.as_slice(),
        sol.rvec.as_slice(),
    ]
    .concat();
    ensure_finite_result(OVERFLOW_NAME, OVERFLOW_WHAT, &values)
}

/// Undistorted, checked corners and the marker-plane-to-normalised-image homography.
fn prepare(
    corners_px: &[[f64; 2]; 4],
    camera: &CameraModel,
    marker_length_m: f64,
) -> CoreResult<(Quad, Quad, Matrix3<f64>)> {
    ensure_positive("marker_length_m", marker_length_m)?;
    // Checked in pixels (what the detector saw) and again after undistortion (what the
    // homography uses): the lens bends lines, so either may fail alone.
    check_convex_quad("corners_px", corners_px)?;
    let norm = undistort_corners(corners_px, camera)?;
    check_convex_quad("corners_px", &norm)?;
    let half = 0.5 * marker_length_m;
    let h = homography_from_square("corners_px", &norm, half)?;
    Ok((square_model_points(half), norm, h))
}

/// IPPE for a square marker of side `marker_length_m`: both solutions, lowest reprojection
/// error first (ties keep IPPE's order). `corners_px` are distorted pixels in OpenCV's order
/// (see [`square_model_points`]).
pub fn solve_square_pose(
    corners_px: &[[f64; 2]; 4],
    camera: &CameraModel,
    marker_length_m: f64,
) -> CoreResult<[PoseSolution; 2]> {
    let (model, norm, h) = prepare(corners_px, camera, marker_length_m)?;
    let (r_a, r_b) = ippe_rotations(&h)?;
    let t_a = translation_for_rotation(&r_a, &model, &norm);
    let t_b = translation_for_rotation(&r_b, &model, &norm);
    let a = solution(r_a, t_a, &model, corners_px, camera);
    let b = solution(r_b, t_b, &model, corners_px, camera);
    ensure_finite_pose(&a)?;
    ensure_finite_pose(&b)?;
    if b.reprojection_error_px < a.reprojection_error_px {
        Ok([b, a])
    } else {
        Ok([a, b])
    }
}

/// The classic decomposition (thesis eq. 3.38): with H the homography from the marker plane to
/// normalised (K^-1, undistorted) coordinates, [r1 r2 t] = lambda H, lambda = 2 / (|h1| + |h2|)
/// (the mean of the two column norms; its sign puts the marker in front, t_z > 0),
/// r3 = r1 x r2, and R the nearest rotation (SVD).
pub fn pose_from_homography(
    corners_px: &[[f64; 2]; 4],
    camera: &CameraModel,
    marker_length_m: f64,
) -> CoreResult<PoseSolution> {
    let (model, _norm, h) = prepare(corners_px, camera, marker_length_m)?;
    let h1 = h.column(0).into_owned();
    let h2 = h.column(1).into_owned();
    let h3 = h.column(2).into_owned();
    let mut lambda = 2.0 / (h1.norm() + h2.norm());
    if h3[2] * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = h1 * lambda;
    let r2 = h2 * lambda;
    let r3 = r1.cross(&r2);
    let tvec = h3 * lambda;
    // A non-finite scale (the columns' norms underflow for a huge marker) would also stall
    // the SVD below: refuse it first.
    ensure_finite_result(
        OVERFLOW_NAME,
        OVERFLOW_WHAT,
        &[r1.as_slice(), r2.as_slice(), r3.as_slice(), tvec.as_slice()].concat(),
    )?;
    let m = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = m.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => {
            return Err(CoreError::singular(
                "corners_px",
                "the SVD of [r1 r2 r3] failed",
            ))
        }
    };
    // Nearest rotation: flip the weakest direction if U V^T is a reflection.
    let d = (u * v_t).determinant().signum();
    let rotation = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
    let sol = solution(rotation, tvec, &model, corners_px, camera);
    ensure_finite_pose(&sol)?;
    Ok(sol)
}

/// Reprojection-error ratio best/other, with equal errors (0/0, inf/inf) counting as 1.
fn error_ratio(best: f64, other: f64) -> f64 {
    if best == other {
        1.0
    } else {
        best / other
    }
}

/// Resolves the planar pose ambiguity. The solutions are ambiguous when
/// err_best / err_second > `ratio_threshold` (errors too close to trust the lower one). Then,
/// if `reference_rotation` (e.g. the previous or predicted R_cam_marker) is given, the
/// solution nearest to it (geodesic angle) among those within the ratio is chosen; otherwise,
/// and whenever the solutions are not ambiguous, the lowest error wins (first on ties).
pub fn select_pose(
    solutions: &[PoseSolution],
    reference_rotation: Option<&Matrix3<f64>>,
    ratio_threshold: f64,
) -> CoreResult<PoseChoice> {
    if solutions.is_empty() {
        return Err(CoreError::invalid(
            "solutions",
            "need at least one pose solution",
        ));
    }
    if !(0.0..=1.0).contains(&ratio_threshold) {
        return Err(CoreError::invalid(
            "ratio_threshold",
            format!("must be in [0, 1], got {ratio_threshold}"),
        ));
    }
    if let Some(reference) = reference_rotation {
        check_rotation("reference_rotation", reference)?;
    }
    if let Some(i) = solutions
        .iter()
        .position(|s| s.reprojection_error_px.is_nan() || s.reprojection_error_px < 0.0)
    {
        return Err(CoreError::invalid(
            "solutions",
            format!(
                "solution {i} has reprojection error {}",
                solutions[i].reprojection_error_px
            ),
        ));
    }
    let mut best = 0;
    for (i, s) in solutions.iter().enumerate() {
        if s.reprojection_error_px < solutions[best].reprojection_error_px {
            best = i;
        }
    }
    let err_best = solutions[best].reprojection_error_px;
    let err_second = solutions
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != best)
        .map(|(_, s)| s.reprojection_error_px)
        .fold(f64::INFINITY, f64::min);
    if solutions.len() == 1 {
        return Ok(PoseChoice {
            index: 0,
            ambiguous: false,
        });
    }
    let ambiguous = error_ratio(err_best, err_second) > ratio_threshold;
    let index = match (ambiguous, reference_rotation) {
        (true, Some(reference)) => {
            let mut chosen = best;
            let mut chosen_angle = rotation_angle_between(reference, &solutions[best].rotation);
            for (i, s) in solutions.iter().enumerate() {
                if i == best || error_ratio(err_best, s.reprojection_error_px) <= ratio_threshold {
                    continue;
                }
                let angle = rotation_angle_between(reference, &s.rotation);
                let better_error =
                    s.reprojection_error_px < solutions[chosen].reprojection_error_px;
                if angle < chosen_angle || (angle == chosen_angle && better_error) {
                    chosen = i;
                    chosen_angle = angle;
                }
            }
            chosen
        }
        _ => best,
    };
    Ok(PoseChoice { index, ambiguous })
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod robustness_tests;
