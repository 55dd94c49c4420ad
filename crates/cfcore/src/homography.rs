//! Plane-to-plane homographies: the Hartley-normalised DLT for N >= 4 point pairs, and the
//! closed form that maps a centred square onto a quadrilateral (used by the pose code).

use nalgebra::{DMatrix, Matrix3};

use crate::error::{CoreError, CoreResult};

/// Points whose normalised scatter has a smaller eigenvalue than this (the larger one is
/// about 1 after Hartley normalisation) count as collinear.
const COLLINEAR_TOL: f64 = 1e-10;
/// The DLT solution is not unique when the second-smallest singular value of the design
/// matrix is below this fraction of the largest.
const NULLSPACE_TOL: f64 = 1e-10;
/// A normalised homography with |det H| / |H|_F^3 below this is singular (maps a plane to a
/// line), e.g. when three of four points are collinear on one side only.
const SINGULAR_H_TOL: f64 = 1e-12;
/// H[2, 2] must exceed this fraction of |H|_F to be scaled to 1.
const MIN_H22: f64 = 1e-12;
/// Iteration cap for the SVD (it converges in a few dozen sweeps on finite input).
const SVD_MAX_ITER: usize = 10_000;

/// Hartley normalisation: translates the centroid to the origin and scales so the mean
/// distance from it is sqrt(2). Returns (scale, cx, cy), or an error if the points coincide
/// or are collinear.
fn hartley_normalisation(name: &'static str, points: &[[f64; 2]]) -> CoreResult<(f64, f64, f64)> {
    let n = points.len() as f64;
    let (mut sx, mut sy) = (0.0, 0.0);
    for p in points {
        sx += p[0];
        sy += p[1];
    }
    let (cx, cy) = (sx / n, sy / n);
    let mut mean_dist = 0.0;
    for p in points {
        let (dx, dy) = (p[0] - cx, p[1] - cy);
        mean_dist += (dx * dx + dy * dy).sqrt();
    }
    mean_dist /= n;
    if !(cx.is_finite() && cy.is_finite() && mean_dist.is_finite()) {
        return Err(CoreError::invalid(
            name,
            "coordinates too large: their centroid or spread overflows the float64 range",
        ));
    }
    let scale_limit = f64::EPSILON * (cx.abs() + cy.abs()).max(f64::MIN_POSITIVE);
    if mean_dist <= scale_limit {
        return Err(CoreError::degenerate(name, "all points coincide"));
    }
    let scale = std::f64::consts::SQRT_2 / mean_dist;
    // Scatter of the normalised points; its smaller eigenvalue is 0 for collinear points.
    let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = ((p[0] - cx) * scale, (p[1] - cy) * scale);
        cxx += dx * dx;
        cxy += dx * dy;
        cyy += dy * dy;
    }
    let (cxx, cxy, cyy) = (cxx / n, cxy / n, cyy / n);
    let half_tr = 0.5 * (cxx + cyy);
    let disc = (0.25 * (cxx - cyy) * (cxx - cyy) + cxy * cxy).sqrt();
    let lambda_min = half_tr - disc;
    if lambda_min < COLLINEAR_TOL {
        return Err(CoreError::degenerate(
            name,
            format!("points are collinear (normalised scatter eigenvalue {lambda_min:.3e})"),
        ));
    }
    Ok((scale, cx, cy))
}

/// Normalised DLT: H with dst ~ H src and H[2, 2] = 1, from N >= 4 pairs (least squares in
/// the algebraic error for N > 4). Degenerate input (coincident or collinear points, a
/// non-unique or singular solution) is an error.
pub fn homography_dlt(src: &[[f64; 2]], dst: &[[f64; 2]]) -> CoreResult<Matrix3<f64>> {
    if src.len() != dst.len() {
        return Err(CoreError::invalid(
            "dst",
            format!(
                "expected as many points as src ({}), got {}",
                src.len(),
                dst.len()
            ),
        ));
    }
    if src.len() < 4 {
        return Err(CoreError::invalid(
            "src",
            format!("need at least 4 point pairs, got {}", src.len()),
        ));
    }
    let (s_src, cx_src, cy_src) = hartley_normalisation("src", src)?;
    let (s_dst, cx_dst, cy_dst) = hartley_normalisation("dst", dst)?;
    // Two rows per pair; at least 9 rows so the SVD yields the full 9x9 V (zero padding).
    let rows = (2 * src.len()).max(9);
    let mut a = DMatrix::<f64>::zeros(rows, 9);
    for (i, (p, q)) in src.iter().zip(dst).enumerate() {
        let (x, y) = ((p[0] - cx_src) * s_src, (p[1] - cy_src) * s_src);
        let (u, v) = ((q[0] - cx_dst) * s_dst, (q[1] - cy_dst) * s_dst);
        let r0 = 2 * i;
        let r1 = r0 + 1;
        a[(r0, 3)] = -x;
        a[(r0, 4)] = -y;
        a[(r0, 5)] = -1.0;
        a[(r0, 6)] = v * x;
        a[(r0, 7)] = v * y;
        a[(r0, 8)] = v;
        a[(r1, 0)] = x;
        a[(r1, 1)] = y;
        a[(r1, 2)] = 1.0;
        a[(r1, 6)] = -u * x;
        a[(r1, 7)] = -u * y;
        a[(r1, 8)] = -u;
    }
    let svd = nalgebra::SVD::try_new(a, false, true, f64::EPSILON, SVD_MAX_ITER)
        .ok_or_else(|| CoreError::singular("src", "the DLT's SVD did not converge"))?;
    let v_t = svd
        .v_t
        .as_ref()
        .ok_or_else(|| CoreError::singular("src", "the DLT's SVD has no V"))?;
    // `try_new` sorts the singular values in decreasing order.
    let sv = &svd.singular_values;
    let (s_max, s_second) = (sv[0], sv[7]);
    if s_second <= NULLSPACE_TOL * s_max {
        return Err(CoreError::degenerate(
            "src",
            format!(
                "the homography is not unique (singular value ratio {:.3e})",
                s_second / s_max
            ),
        ));
    }
    let h = v_t.row(8);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let det = hn.determinant();
    let norm = hn.norm();
    if det.abs() <= SINGULAR_H_TOL * norm * norm * norm {
        return Err(CoreError::degenerate(
            "src",
            "the best homography is singular (three points collinear on one side only?)",
        ));
    }
    // Undo the normalisation: H = T_dst^-1 Hn T_src.
    let t_src = Matrix3::new(
        s_src,
        0.0,
        -s_src * cx_src,
        0.0,
        s_src,
        -s_src * cy_src,
        0.0,
        0.0,
        1.0,
    );
    let t_dst_inv = Matrix3::new(
        1.0 / s_dst,
        0.0,
        cx_dst,
        0.0,
        1.0 / s_dst,
        cy_dst,
        0.0,
        0.0,
        1.0,
    );
    let full = t_dst_inv * hn * t_src;
    let h22 = full[(2, 2)];
    if h22.abs() <= MIN_H22 * full.norm() {
        return Err(CoreError::degenerate(
            "src",
            "the homography maps the origin of src to infinity (H[2, 2] = 0)",
        ));
    }
    let h = full / h22;
    crate::error::ensure_finite_result("src", "homography", h.as_slice())?;
    Ok(h)
}

/// The homography from the marker plane, with corners (-h, h), (h, h), (h, -h), (-h, -h)
/// (h = half the side), onto the quadrilateral `quad` (same order), normalised to
/// H[2, 2] = 1. Closed form: the unit-square-to-quad projective map composed with the map
/// from the centred square onto the unit square. `quad` must be convex (checked by callers);
/// otherwise an error may result.
pub fn homography_from_square(
    name: &'static str,
    quad: &[[f64; 2]; 4],
    half_length: f64,
) -> CoreResult<Matrix3<f64>> {
    let [[x0, y0], [x1, y1], [x2, y2], [x3, y3]] = *quad;
    let sx = x0 - x1 + x2 - x3;
    let sy = y0 - y1 + y2 - y3;
    let dx1 = x1 - x2;
    let dx2 = x3 - x2;
    let dy1 = y1 - y2;
    let dy2 = y3 - y2;
    let den = dx1 * dy2 - dx2 * dy1;
    if den == 0.0 {
        return Err(CoreError::degenerate(name, "corners 1, 2, 3 are collinear"));
    }
    // Unit square (0,0), (1,0), (1,1), (0,1) -> quad: M = [[a, b, c], [d, e, f], [g, h, 1]].
    let g = (sx * dy2 - dx2 * sy) / den;
    let h = (dx1 * sy - sx * dy1) / den;
    let a = x1 - x0 + g * x1;
    let b = x3 - x0 + h * x3;
    let d = y1 - y0 + g * y1;
    let e = y3 - y0 + h * y3;
    // Marker plane -> unit square: u = x / L + 1/2, v = 1/2 - y / L with L = 2 h.
    let inv_len = 1.0 / (2.0 * half_length);
    let m20 = g * inv_len;
    let m21 = -h * inv_len;
    let m22 = 0.5 * g + 0.5 * h + 1.0;
    if m22 == 0.0 {
        return Err(CoreError::degenerate(
            name,
            "the marker centre maps to infinity",
        ));
    }
    let m02 = 0.5 * a + 0.5 * b + x0;
    let m12 = 0.5 * d + 0.5 * e + y0;
    Ok(Matrix3::new(
        a * inv_len / m22,
        -b * inv_len / m22,
        m02 / m22,
        d * inv_len / m22,
        -e * inv_len / m22,
        m12 / m22,
        m20 / m22,
        m21 / m22,
        1.0,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn apply(h: &Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
        let w = h[(2, 0)] * p[0] + h[(2, 1)] * p[1] + h[(2, 2)];
        [
            (h[(0, 0)] * p[0] + h[(0, 1)] * p[1] + h[(0, 2)]) / w,
            (h[(1, 0)] * p[0] + h[(1, 1)] * p[1] + h[(1, 2)]) / w,
        ]
    }

    fn truth() -> Matrix3<f64> {
        Matrix3::new(1.2, 0.1, 30.0, -0.05, 0.9, 12.0, 1e-3, -2e-3, 1.0)
    }

    #[test]
    fn dlt_recovers_exact_homography() {
        let h = truth();
        let src = [
            [0.0, 0.0],
            [100.0, 0.0],
            [100.0, 80.0],
            [0.0, 80.0],
            [50.0, 30.0],
            [20.0, 70.0],
        ];
        for n in [4, 5, 6] {
            let dst: Vec<[f64; 2]> = src[..n].iter().map(|p| apply(&h, *p)).collect();
            let est = homography_dlt(&src[..n], &dst).unwrap();
            assert_relative_eq!(est, h, epsilon = 1e-10, max_relative = 1e-9);
        }
    }

    #[test]
    fn dlt_rejects_degenerate_input() {
        let line = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
        let quad = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(matches!(
            homography_dlt(&line, &quad),
            Err(CoreError::Degenerate { name: "src", .. })
        ));
        assert!(matches!(
            homography_dlt(&quad, &line),
            Err(CoreError::Degenerate { name: "dst", .. })
        ));
        let same = [[1.0, 1.0]; 4];
        assert!(homography_dlt(&same, &quad).is_err());
        let three_on_a_line = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]];
        assert!(homography_dlt(&three_on_a_line, &quad).is_err());
        assert!(homography_dlt(&quad[..3], &quad[..3]).is_err());
    }

    #[test]
    fn square_closed_form_matches_dlt() {
        let quad = [
            [310.0, 200.0],
            [402.0, 215.0],
            [395.0, 290.0],
            [300.0, 280.0],
        ];
        let half = 0.1;
        let h = homography_from_square("corners", &quad, half).unwrap();
        let model = [[-half, half], [half, half], [half, -half], [-half, -half]];
        for (m, q) in model.iter().zip(&quad) {
            let p = apply(&h, *m);
            assert_relative_eq!(p[0], q[0], epsilon = 1e-9);
            assert_relative_eq!(p[1], q[1], epsilon = 1e-9);
        }
        let dlt = homography_dlt(&model, &quad).unwrap();
        assert_relative_eq!(dlt, h, max_relative = 1e-9);
    }
}
