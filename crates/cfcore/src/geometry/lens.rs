//! The three lens models of OpenCV that cfvision flies with, as maps from the normalised
//! undistorted point (x, y) = (X/Z, Y/Z) to the normalised distorted one (xd, yd), with their
//! Jacobians:
//!
//! - `Brown5`: k1 k2 p1 p2 k3, radial factor 1 + k1 s + k2 s^2 + k3 s^3 (s = r^2) plus the
//!   tangential terms (`cv2.calibrateCamera`'s default).
//! - `Rational`: k1 k2 p1 p2 k3 k4 k5 k6 in OpenCV's `distCoeffs` order, radial factor
//!   (1 + k1 s + k2 s^2 + k3 s^3) / (1 + k4 s + k5 s^2 + k6 s^3), the same tangential terms
//!   (`CALIB_RATIONAL_MODEL`). Where the denominator is not positive the model has a pole and
//!   describes no lens: the map is NaN there, so no solution is ever found beyond it.
//! - `Fisheye`: k1 k2 k3 k4 of the equidistant (Kannala-Brandt) model of `cv2.fisheye`,
//!   theta = atan(r), theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8),
//!   (xd, yd) = (theta_d / r) (x, y).
//!
//! The pure-Python twin (`cfvision.core.twin.lens`) performs the same operations in the same
//! order.

use crate::error::{ensure_finite, CoreError, CoreResult};

/// One lens model and its coefficients (in OpenCV's order for each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LensDistortion {
    /// k1, k2, p1, p2, k3.
    Brown5([f64; 5]),
    /// k1, k2, p1, p2, k3, k4, k5, k6.
    Rational([f64; 8]),
    /// k1, k2, k3, k4 (`cv2.fisheye`).
    Fisheye([f64; 4]),
}

/// The model names `from_coeffs` accepts.
pub const LENS_MODELS: [&str; 3] = ["brown5", "rational", "fisheye"];

impl LensDistortion {
    /// The model from its coefficients and, optionally, its name. Without a name the count
    /// decides as OpenCV's lengths do: 4 or 5 are Brown (k3 = 0 when 4), 8 rational; a fisheye
    /// model must be named, its 4 coefficients look like Brown's.
    pub fn from_coeffs(coeffs: &[f64], model: Option<&str>) -> CoreResult<Self> {
        ensure_finite("dist_coeffs", coeffs)?;
        let named = model;
        let model = match model {
            None if coeffs.len() == 8 => "rational",
            None => "brown5",
            Some(m) if LENS_MODELS.contains(&m) => m,
            Some(m) => {
                return Err(CoreError::invalid(
                    "lens_model",
                    format!("unknown lens model {m:?}, expected one of {LENS_MODELS:?}"),
                ))
            }
        };
        let n = coeffs.len();
        if named.is_none() && !matches!(n, 4 | 5 | 8) {
            return Err(CoreError::invalid(
                "dist_coeffs",
                format!(
                    "expected 4 or 5 coefficients (brown5: k1, k2, p1, p2[, k3]), 8 (rational: \
                     k1, k2, p1, p2, k3, k4, k5, k6), or 4 with lens_model 'fisheye'; got {n}"
                ),
            ));
        }
        let wrong = |want: &str| {
            CoreError::invalid(
                "dist_coeffs",
                format!("the {model} lens model takes {want}, got {n} coefficients"),
            )
        };
        match model {
            "brown5" => {
                if !(n == 4 || n == 5) {
                    return Err(wrong(
                        "4 or 5 coefficients (k1, k2, p1, p2[, k3]) (or 8 for rational)",
                    ));
                }
                let mut k = [0.0; 5];
                k[..n].copy_from_slice(coeffs);
                Ok(Self::Brown5(k))
            }
            "rational" => {
                let k: [f64; 8] = coeffs
                    .try_into()
                    .map_err(|_| wrong("8 coefficients (k1, k2, p1, p2, k3, k4, k5, k6)"))?;
                Ok(Self::Rational(k))
            }
            _ => {
                let k: [f64; 4] = coeffs
                    .try_into()
                    .map_err(|_| wrong("4 coefficients (k1, k2, k3, k4)"))?;
                Ok(Self::Fisheye(k))
            }
        }
    }

    /// The model's name (one of [`LENS_MODELS`]).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Brown5(_) => "brown5",
            Self::Rational(_) => "rational",
            Self::Fisheye(_) => "fisheye",
        }
    }

    /// The coefficients, in OpenCV's order for the model.
    pub fn coeffs(&self) -> &[f64] {
        match self {
            Self::Brown5(k) => k,
            Self::Rational(k) => k,
            Self::Fisheye(k) => k,
        }
    }

    /// (x, y) -> (xd, yd) and, with `jacobian`, [[dxd/dx, dxd/dy], [dyd/dx, dyd/dy]]
    /// (row-major; zeros without): the one implementation of the lens maps.
    #[inline(always)]
    pub(crate) fn apply(&self, x: f64, y: f64, jacobian: bool) -> (f64, f64, [f64; 4]) {
        match *self {
            Self::Brown5([k1, k2, p1, p2, k3]) => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                // d(radial)/d(r2), times 2 for d/dx = 2x d/d(r2).
                let dradial = if jacobian {
                    2.0 * (k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3))
                } else {
                    0.0
                };
                tangential(x, y, r2, radial, dradial, p1, p2, jacobian)
            }
            Self::Rational([k1, k2, p1, p2, k3, k4, k5, k6]) => {
                let r2 = x * x + y * y;
                let num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                let den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
                // At and beyond the pole there is no lens (module docs).
                let radial = if den > 0.0 { num / den } else { f64::NAN };
                let dradial = if jacobian {
                    let dnum = 2.0 * (k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3));
                    let dden = 2.0 * (k4 + r2 * (2.0 * k5 + r2 * 3.0 * k6));
                    (dnum - radial * dden) / den
                } else {
                    0.0
                };
                tangential(x, y, r2, radial, dradial, p1, p2, jacobian)
            }
            Self::Fisheye([k1, k2, k3, k4]) => {
                let r2 = x * x + y * y;
                if r2 == 0.0 {
                    // theta_d / r -> 1 at the centre; the Jacobian is the identity there.
                    return (x, y, [1.0, 0.0, 0.0, 1.0]);
                }
                let r = r2.sqrt();
                let theta = r.atan();
                let t2 = theta * theta;
                let theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
                let scale = theta_d / r;
                let (xd, yd) = (scale * x, scale * y);
                if !jacobian {
                    return (xd, yd, [0.0; 4]);
                }
                // d(theta_d)/dr = d(theta_d)/d(theta) / (1 + r^2); d(scale)/dr divided by r,
                // (d(theta_d)/dr - scale) / r^2, multiplies x x, x y, y y (its cancellation
                // near r = 0 costs only ~1e-16 absolute there, as x x / r^2 <= 1).
                let dtheta_d =
                    1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
                let g = (dtheta_d / (1.0 + r2) - scale) / r2;
                let j01 = g * x * y;
                (xd, yd, [scale + g * x * x, j01, j01, scale + g * y * y])
            }
        }
    }
}

/// The tangential terms shared by the Brown and rational models, on top of the radial factor
/// `radial` and twice its derivative in r^2, `dradial`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tangential(
    x: f64,
    y: f64,
    r2: f64,
    radial: f64,
    dradial: f64,
    p1: f64,
    p2: f64,
    jacobian: bool,
) -> (f64, f64, [f64; 4]) {
    let xy2 = 2.0 * x * y;
    let xd = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2;
    if !jacobian {
        return (xd, yd, [0.0; 4]);
    }
    let j00 = radial + x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x;
    let j01 = x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
    let j11 = radial + y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x;
    // The mixed derivatives are equal: dxd/dy = dyd/dx.
    (xd, yd, [j00, j01, j01, j11])
}
