//! One pose from every mapped marker in view: the pose of the target frame T (the target
//! marker's object frame, in which the map places the others) in the camera.
//!
//! Each usable marker gives its two IPPE solutions ([`solve_square_pose`]); mapped into T
//! they are the candidate starts, and the one with the lowest reprojection error over all
//! observed corners wins. Levenberg-Marquardt then fits (R_C_T, t_C_T) to all 4N corners in
//! normalised undistorted coordinates (Marquardt's diagonal damping, the rotation updated on
//! the left by exp([w]x)). With a single usable marker nothing is refined: its two IPPE
//! solutions are handed back, mapped into T, so that the caller can still resolve the planar
//! ambiguity (against a filter); at the identity placement they are the single-marker path's
//! own solutions. Every step is scalar arithmetic so the pure-Python twin
//! (`cfvision.core.twin.marker_set`) follows the same operations in the same order.

use nalgebra::{Matrix3, Vector3};

use crate::error::{ensure_finite, CoreError, CoreResult};
use crate::geometry::{
    check_rotation, matrix_from_rodrigues, rodrigues_from_rotation, CameraModel,
};
use crate::pose::{solve_square_pose, square_model_points, undistort_corners, PoseSolution};

/// Iterations of the joint fit; it converges in 3 to 6 from an IPPE start.
pub const MAX_ITERATIONS: usize = 30;
/// With three markers or more, one is dropped (wrong corners, or a map that misplaces it) when
/// the RMS reprojection error of the fit of all exceeds both this and [`OUTLIER_FACTOR`]
/// times the RMS of the fit without it. With two neither can be blamed: none is dropped.
pub const OUTLIER_FLOOR_PX: f64 = 2.0;
pub const OUTLIER_FACTOR: f64 = 3.0;
const LAMBDA_START: f64 = 1e-3;
const LAMBDA_MAX: f64 = 1e10;
/// The fit stops when a step changes the cost by less than this fraction.
const COST_RTOL: f64 = 1e-12;

type M3 = [[f64; 3]; 3];
type V3 = [f64; 3];
type Quad = [[f64; 2]; 4];

/// A marker's half side beyond this is no marker (and twice it could overflow).
pub const MAX_HALF_LENGTH_M: f64 = 50.0;

/// Where a marker sits in the target frame T: p_T = R_T_O p_O + t_T_O.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerPlacement {
    pub id: i64,
    pub half_length_m: f64,
    pub r_t_o: Matrix3<f64>,
    pub t_t_o: Vector3<f64>,
}

impl MarkerPlacement {
    /// The target itself: at the identity of T.
    pub fn target(id: i64, length_m: f64) -> Self {
        Self {
            id,
            half_length_m: 0.5 * length_m,
            r_t_o: Matrix3::identity(),
            t_t_o: Vector3::zeros(),
        }
    }

    /// Checks the placement; an error names the map array at fault.
    pub fn check(&self) -> CoreResult<()> {
        let id = self.id;
        let h = self.half_length_m;
        if !(h > 0.0 && h <= MAX_HALF_LENGTH_M) {
            return Err(CoreError::invalid(
                "half_lengths",
                format!("marker {id}: must be in (0, {MAX_HALF_LENGTH_M}] m, got {h}"),
            ));
        }
        if check_rotation("rotations", &self.r_t_o).is_err() {
            return Err(CoreError::invalid(
                "rotations",
                format!("marker {id}: not a rotation matrix"),
            ));
        }
        if !self.t_t_o.iter().all(|v| v.is_finite()) {
            return Err(CoreError::invalid(
                "translations",
                format!("marker {id}: must be finite"),
            ));
        }
        Ok(())
    }
}

/// One observed marker: its placement and its 4 corners (distorted pixels, OpenCV order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerView {
    pub placement: MarkerPlacement,
    pub corners_px: Quad,
}

/// The outcome of [`solve_marker_set_pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerSetPose {
    /// Poses of T in the camera (R_C_T, t_C_T): the two IPPE solutions (lowest error first)
    /// when one marker was used, the joint fit alone when several were.
    pub solutions: Vec<PoseSolution>,
    /// How many markers the pose rests on.
    pub markers_used: usize,
    /// Why each skipped marker was skipped (index into the views, the error).
    pub skipped: Vec<(usize, CoreError)>,
}

fn m3(r: &Matrix3<f64>) -> M3 {
    [
        [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
        [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
        [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
    ]
}

fn to_matrix(m: &M3) -> Matrix3<f64> {
    Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

fn mul(a: &M3, b: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}

/// a b^T.
fn mul_t(a: &M3, b: &M3) -> M3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[j][0] + a[i][1] * b[j][1] + a[i][2] * b[j][2];
        }
    }
    out
}

fn apply(r: &M3, p: &V3) -> V3 {
    [
        r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2],
        r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2],
        r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2],
    ]
}

/// The pose of T from a pose of marker O: R_C_T = R_C_O R_T_O^T, t_C_T = t_C_O - R_C_T t_T_O.
fn to_target(r_c_o: &M3, t_c_o: &V3, place: &MarkerPlacement) -> (M3, V3) {
    // The target itself keeps the single-marker path's numbers bit for bit (a product with
    // the identity could only turn a -0.0 into 0.0, but nothing is left to chance).
    if place.r_t_o == Matrix3::identity() && place.t_t_o == Vector3::zeros() {
        return (*r_c_o, *t_c_o);
    }
    let r = mul_t(r_c_o, &m3(&place.r_t_o));
    let rt = apply(&r, &[place.t_t_o[0], place.t_t_o[1], place.t_t_o[2]]);
    (r, [t_c_o[0] - rt[0], t_c_o[1] - rt[1], t_c_o[2] - rt[2]])
}

/// A marker's 4 corners in T.
fn corners_in_target(place: &MarkerPlacement) -> [V3; 4] {
    let r = m3(&place.r_t_o);
    let model = square_model_points(place.half_length_m);
    let mut out = [[0.0; 3]; 4];
    for (o, [mx, my]) in out.iter_mut().zip(model) {
        let p = apply(&r, &[mx, my, 0.0]);
        *o = [
            p[0] + place.t_t_o[0],
            p[1] + place.t_t_o[1],
            p[2] + place.t_t_o[2],
        ];
    }
    out
}

/// Sum of squared pixel distances over one marker's corners and whether all lie in front.
fn marker_sq_error_px(
    r: &M3,
    t: &V3,
    points: &[V3; 4],
    corners_px: &Quad,
    camera: &CameraModel,
) -> f64 {
    let mut sum = 0.0;
    for (p, c) in points.iter().zip(corners_px) {
        let q = apply(r, p);
        let (x, y, z) = (q[0] + t[0], q[1] + t[1], q[2] + t[2]);
        if z <= 0.0 {
            return f64::INFINITY;
        }
        let d = camera.distort(x / z, y / z);
        let (dx, dy) = (d[0] - c[0], d[1] - c[1]);
        sum += dx * dx + dy * dy;
    }
    sum
}

/// The markers taking part in the joint fit.
struct Fit {
    points: Vec<[V3; 4]>,
    norm: Vec<Quad>,
    pixels: Vec<Quad>,
    views: Vec<usize>,
}

impl Fit {
    /// The same markers but the `k`-th.
    fn without(&self, k: usize) -> Fit {
        let keep = |v: &[usize]| -> Vec<usize> { v.iter().copied().filter(|i| *i != k).collect() };
        let idx = keep(&(0..self.views.len()).collect::<Vec<_>>());
        Fit {
            points: idx.iter().map(|i| self.points[*i]).collect(),
            norm: idx.iter().map(|i| self.norm[*i]).collect(),
            pixels: idx.iter().map(|i| self.pixels[*i]).collect(),
            views: idx.iter().map(|i| self.views[*i]).collect(),
        }
    }

    fn rms_px(&self, r: &M3, t: &V3, camera: &CameraModel) -> f64 {
        let mut sum = 0.0;
        for (p, c) in self.points.iter().zip(&self.pixels) {
            sum += marker_sq_error_px(r, t, p, c, camera);
        }
        (sum / (4 * self.points.len()) as f64).sqrt()
    }

    /// Sum of squared residuals in normalised coordinates (inf if a corner is behind).
    fn cost(&self, r: &M3, t: &V3) -> f64 {
        let mut sum = 0.0;
        for (pts, obs) in self.points.iter().zip(&self.norm) {
            for (p, o) in pts.iter().zip(obs) {
                let q = apply(r, p);
                let (x, y, z) = (q[0] + t[0], q[1] + t[1], q[2] + t[2]);
                if z <= 0.0 {
                    return f64::INFINITY;
                }
                let (ex, ey) = (x / z - o[0], y / z - o[1]);
                sum += ex * ex + ey * ey;
            }
        }
        sum
    }

    /// J^T J (upper triangle used) and J^T e for the parameters (w, t), w a rotation applied
    /// on the left: d(R p)/dw = -[R p]x.
    fn normal_equations(&self, r: &M3, t: &V3) -> ([[f64; 6]; 6], [f64; 6]) {
        let mut h = [[0.0; 6]; 6];
        let mut g = [0.0; 6];
        for (pts, obs) in self.points.iter().zip(&self.norm) {
            for (p, o) in pts.iter().zip(obs) {
                let q = apply(r, p);
                let (x, y, z) = (q[0] + t[0], q[1] + t[1], q[2] + t[2]);
                let iz = 1.0 / z;
                let (u, v) = (x * iz, y * iz);
                let (ex, ey) = (u - o[0], v - o[1]);
                let (ju, jv) = jacobian_rows(q, iz, u, v);
                for a in 0..6 {
                    g[a] += ju[a] * ex + jv[a] * ey;
                    for b in a..6 {
                        h[a][b] += ju[a] * ju[b] + jv[a] * jv[b];
                    }
                }
            }
        }
        (h, g)
    }
}

/// Rows of d(u, v)/d(w, t) for the rotated point q = R p, with (u, v) its normalised image
/// and iz = 1/z of R p + t.
fn jacobian_rows(q: V3, iz: f64, u: f64, v: f64) -> ([f64; 6], [f64; 6]) {
    let (qx, qy, qz) = (q[0], q[1], q[2]);
    // d(R p)/dw = -[q]x = [[0, qz, -qy], [-qz, 0, qx], [qy, -qx, 0]].
    // du = (dx - u dz) / z, dv = (dy - v dz) / z.
    let ju = [
        iz * (0.0 - u * qy),
        iz * (qz + u * qx),
        iz * (-qy),
        iz,
        0.0,
        -u * iz,
    ];
    let jv = [
        iz * (-qz - v * qy),
        iz * (0.0 + v * qx),
        iz * qx,
        0.0,
        iz,
        -v * iz,
    ];
    (ju, jv)
}

/// Solves (H + lambda diag(H)) d = -g by Cholesky (H symmetric, upper triangle given);
/// None if the damped matrix is not positive definite. (Indexed loops: the twin's text.)
#[allow(clippy::needless_range_loop)]
fn damped_step(h: &[[f64; 6]; 6], g: &[f64; 6], lambda: f64) -> Option<[f64; 6]> {
    let mut a = [[0.0; 6]; 6];
    for i in 0..6 {
        for j in i..6 {
            a[i][j] = h[i][j];
            a[j][i] = h[i][j];
        }
        a[i][i] = h[i][i] * (1.0 + lambda);
    }
    // Lower-triangular L with L L^T = a.
    let mut l = [[0.0; 6]; 6];
    for i in 0..6 {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [0.0; 6];
    for i in 0..6 {
        let mut s = -g[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut d = [0.0; 6];
    for i in (0..6).rev() {
        let mut s = y[i];
        for k in i + 1..6 {
            s -= l[k][i] * d[k];
        }
        d[i] = s / l[i][i];
    }
    Some(d)
}

/// Levenberg-Marquardt from (r, t) over the fit's corners.
fn refine(fit: &Fit, r0: M3, t0: V3) -> (M3, V3) {
    let (mut r, mut t) = (r0, t0);
    let mut cost = fit.cost(&r, &t);
    let mut lambda = LAMBDA_START;
    for _ in 0..MAX_ITERATIONS {
        let (h, g) = fit.normal_equations(&r, &t);
        let mut improved = false;
        while lambda <= LAMBDA_MAX {
            let Some(d) = damped_step(&h, &g, lambda) else {
                lambda *= 10.0;
                continue;
            };
            let dr = m3(&matrix_from_rodrigues(&Vector3::new(d[0], d[1], d[2])));
            let r_new = mul(&dr, &r);
            let t_new = [t[0] + d[3], t[1] + d[4], t[2] + d[5]];
            let cost_new = fit.cost(&r_new, &t_new);
            if cost_new < cost {
                let done = cost - cost_new <= COST_RTOL * cost;
                (r, t, cost) = (r_new, t_new, cost_new);
                lambda *= 0.1;
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (r, t)
}

fn solution_of(r: &M3, t: &V3, reprojection_error_px: f64) -> PoseSolution {
    let rotation = to_matrix(r);
    PoseSolution {
        rotation,
        tvec: Vector3::new(t[0], t[1], t[2]),
        rvec: rodrigues_from_rotation(&rotation),
        reprojection_error_px,
    }
}

/// The pose of the target frame T from every view (see the module's text). A view whose
/// corners give no pose (degenerate, not undistortable) is skipped and listed in `skipped`;
/// if none is usable, the first view's error is returned. Non-finite corners and bad
/// placements are errors.
pub fn solve_marker_set_pose(
    views: &[MarkerView],
    camera: &CameraModel,
) -> CoreResult<MarkerSetPose> {
    if views.is_empty() {
        return Err(CoreError::invalid(
            "corners_px",
            "need at least one observed marker",
        ));
    }
    for v in views {
        v.placement.check()?;
        ensure_finite("corners_px", v.corners_px.as_flattened())?;
    }
    let mut skipped = Vec::new();
    // Candidates (R_C_T, t_C_T) of each usable view, and the single-marker solutions.
    let mut starts: Vec<(M3, V3)> = Vec::new();
    let mut fit = Fit {
        points: Vec::new(),
        norm: Vec::new(),
        pixels: Vec::new(),
        views: Vec::new(),
    };
    let mut single: Option<[PoseSolution; 2]> = None;
    for (i, v) in views.iter().enumerate() {
        let length = 2.0 * v.placement.half_length_m;
        let solved = solve_square_pose(&v.corners_px, camera, length)
            .and_then(|s| undistort_corners(&v.corners_px, camera).map(|n| (s, n)));
        let (sols, norm) = match solved {
            Ok(x) => x,
            Err(err) => {
                skipped.push((i, err));
                continue;
            }
        };
        let mut mapped = [sols[0], sols[1]];
        for (m, s) in mapped.iter_mut().zip(&sols) {
            let (r, t) = to_target(
                &m3(&s.rotation),
                &[s.tvec[0], s.tvec[1], s.tvec[2]],
                &v.placement,
            );
            starts.push((r, t));
            // The reprojection error of one marker's corners does not depend on the frame.
            *m = solution_of(&r, &t, s.reprojection_error_px);
        }
        if single.is_none() {
            single = Some(mapped);
        }
        fit.points.push(corners_in_target(&v.placement));
        fit.norm.push(norm);
        fit.pixels.push(v.corners_px);
        fit.views.push(i);
    }
    match fit.views.len() {
        0 => {
            let (_, err) = skipped.swap_remove(0);
            return Err(err);
        }
        1 => {
            let solutions = single.map(|s| s.to_vec()).unwrap_or_default();
            return Ok(MarkerSetPose {
                solutions,
                markers_used: 1,
                skipped,
            });
        }
        _ => {}
    }
    // The start with the lowest error over every corner (first on ties).
    let mut best = 0;
    let mut best_err = f64::INFINITY;
    for (k, (r, t)) in starts.iter().enumerate() {
        let err = fit.rms_px(r, t, camera);
        if err < best_err {
            best = k;
            best_err = err;
        }
    }
    if !best_err.is_finite() {
        return Err(CoreError::degenerate(
            "corners_px",
            "no marker's pose puts every observed marker in front of the camera",
        ));
    }
    let (mut r, mut t) = refine(&fit, starts[best].0, starts[best].1);
    // Outliers: while the fit of all leaves more than the floor, refit without each marker
    // in turn; the one whose absence fits the others best is dropped if the fit of all is
    // much worse than that (noise alone raises the RMS of a fit by a few per cent per
    // marker; a marker that disagrees, by its pixel error times its share of the corners).
    // A pose from two markers cannot be judged this way: a third must agree.
    while fit.views.len() >= 3 {
        let full = fit.rms_px(&r, &t, camera);
        if full.is_nan() || full <= OUTLIER_FLOOR_PX {
            break;
        }
        let mut best: Option<(usize, f64, M3, V3)> = None;
        for k in 0..fit.views.len() {
            let rest = fit.without(k);
            let (rk, tk) = refine(&rest, r, t);
            let rest_err = rest.rms_px(&rk, &tk, camera);
            if best.as_ref().is_none_or(|b| rest_err < b.1) {
                best = Some((k, rest_err, rk, tk));
            }
        }
        let Some((k, rest_err, rk, tk)) = best else {
            break;
        };
        let limit = OUTLIER_FLOOR_PX.max(OUTLIER_FACTOR * rest_err);
        if full <= limit {
            break;
        }
        let view = fit.views[k];
        skipped.push((
            view,
            CoreError::invalid(
                "corners_px",
                format!(
                    "marker {}: an outlier (the fit of all reprojects {full:.2} px RMS, \
                     without it {rest_err:.2} px)",
                    views[view].placement.id
                ),
            ),
        ));
        fit = fit.without(k);
        (r, t) = (rk, tk);
    }
    let err = fit.rms_px(&r, &t, camera);
    let sol = solution_of(&r, &t, err);
    crate::error::ensure_finite_result(
        "corners_px",
        "pose from the observed markers",
        &[
            sol.rotation.as_slice(),
            sol.tvec.as_slice(),
            sol.rvec.as_slice(),
        ]
        .concat(),
    )?;
    skipped.sort_by_key(|(i, _)| *i);
    Ok(MarkerSetPose {
        solutions: vec![sol],
        markers_used: fit.views.len(),
        skipped,
    })
}

#[cfg(test)]
mod tests;
