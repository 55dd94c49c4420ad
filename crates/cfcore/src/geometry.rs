//! Rotations (Rodrigues, ZYX Euler), angle wrapping, and the camera: a pinhole with skew and
//! one of OpenCV's lens models (`lens`: Brown, rational, fisheye) applied to points (forward
//! and iteratively inverted).
//!
//! The inner math is written out in scalar form on purpose: it is allocation-free, and the
//! pure-Python twin (`cfvision.core.twin.geometry`) performs the same operations in the same
//! order, so the two backends agree to the last few bits even where a problem is
//! ill-conditioned.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Matrix3, Vector3};

use crate::error::{CoreError, CoreResult};

mod lens;
pub use lens::{LensDistortion, LENS_MODELS};

/// Below this rotation angle (rad) the Rodrigues coefficients use their Taylor series; the
/// first neglected term is O(theta^4) ~ 1e-16 relative.
const SMALL_ANGLE_RAD: f64 = 1e-4;
/// A matrix is accepted as a rotation when max |R^T R - I| and |det R - 1| are below this.
pub const ROTATION_TOL: f64 = 1e-6;
/// cos(pitch) below which the ZYX decomposition is treated as gimbal lock (thesis 3.18/3.19).
pub const GIMBAL_LOCK_COS: f64 = 1e-9;
/// Entries of the camera matrix that must be 0 (or 1) are compared with this tolerance.
const CAMERA_MATRIX_TOL: f64 = 1e-9;
/// Smallest focal length (pixels) that is not treated as singular.
const MIN_FOCAL_PX: f64 = 1e-9;
/// Newton iterations allowed to invert the lens model for one point.
const UNDISTORT_MAX_ITER: usize = 50;
/// Step halvings allowed per Newton iteration (backtracking on the residual norm).
const UNDISTORT_MAX_HALVINGS: usize = 30;
/// Newton stops when its step is below this, relative to (1 + |x|) in normalised units.
const UNDISTORT_STEP_TOL: f64 = 1e-14;
/// A point counts as undistorted when the forward model reproduces it to this (normalised
/// units, about 2.5e-10 px at f = 250 px).
const UNDISTORT_RESIDUAL_TOL: f64 = 1e-12;
/// The lens map must stay orientation-preserving (Jacobian determinant above this) at the
/// solution; beyond the fold of the radial polynomial there is no valid inverse.
const MIN_LENS_JACOBIAN_DET: f64 = 1e-9;

/// Wraps an angle to [-pi, pi).
pub fn wrap_angle(angle_rad: f64) -> f64 {
    // Angles already in range come back unchanged (bit for bit).
    if (-PI..PI).contains(&angle_rad) {
        return angle_rad;
    }
    let wrapped = (angle_rad + PI).rem_euclid(TAU) - PI;
    // rem_euclid can round up to exactly TAU for tiny negative inputs.
    if wrapped >= PI {
        wrapped - TAU
    } else {
        wrapped
    }
}

/// Rotation vector (axis times angle, rad) -> rotation matrix.
pub fn matrix_from_rodrigues(rvec: &Vector3<f64>) -> Matrix3<f64> {
    let (x, y, z) = (rvec[0], rvec[1], rvec[2]);
    let theta2 = x * x + y * y + z * z;
    let theta = theta2.sqrt();
    // R = c I + a [r]x + b r r^T with a = sin(t)/t, b = (1 - cos t)/t^2.
    let (c, a, b) = if theta < SMALL_ANGLE_RAD {
        (1.0 - theta2 / 2.0, 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
    } else {
        let half_sin = (theta / 2.0).sin();
        (
            theta.cos(),
            theta.sin() / theta,
            2.0 * half_sin * half_sin / theta2,
        )
    };
    Matrix3::new(
        c + b * x * x,
        b * x * y - a * z,
        b * x * z + a * y,
        b * x * y + a * z,
        c + b * y * y,
        b * y * z - a * x,
        b * x * z - a * y,
        b * y * z + a * x,
        c + b * z * z,
    )
}

/// Checks that `rotation` is a rotation matrix within [`ROTATION_TOL`].
pub fn check_rotation(name: &'static str, rotation: &Matrix3<f64>) -> CoreResult<()> {
    let gram = rotation.transpose() * rotation - Matrix3::identity();
    let off = gram.amax();
    let det = rotation.determinant();
    let bad = |v: f64| v.is_nan() || v > ROTATION_TOL;
    if bad(off) || bad((det - 1.0).abs()) {
        return Err(CoreError::invalid(
            name,
            format!("not a rotation matrix: max |R^T R - I| = {off:.3e}, det = {det}"),
        ));
    }
    Ok(())
}

/// Rotation matrix -> rotation vector with angle in [0, pi], accurate at 0 and at pi
/// (through the quaternion, taking the best-conditioned of Shepperd's four branches).
/// `rotation` is assumed to be a rotation (see [`check_rotation`]).
pub fn rodrigues_from_rotation(rotation: &Matrix3<f64>) -> Vector3<f64> {
    let r = rotation;
    let (r00, r01, r02) = (r[(0, 0)], r[(0, 1)], r[(0, 2)]);
    let (r10, r11, r12) = (r[(1, 0)], r[(1, 1)], r[(1, 2)]);
    let (r20, r21, r22) = (r[(2, 0)], r[(2, 1)], r[(2, 2)]);
    let trace = r00 + r11 + r22;
    // Each branch computes 4 times one quaternion component from a well-conditioned sqrt.
    let (w, x, y, z) = if trace >= r00 && trace >= r11 && trace >= r22 {
        let s = 2.0 * (1.0 + trace).sqrt();
        (s / 4.0, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    } else if r00 >= r11 && r00 >= r22 {
        let s = 2.0 * (1.0 + r00 - r11 - r22).sqrt();
        ((r21 - r12) / s, s / 4.0, (r01 + r10) / s, (r02 + r20) / s)
    } else if r11 >= r22 {
        let s = 2.0 * (1.0 + r11 - r00 - r22).sqrt();
        ((r02 - r20) / s, (r01 + r10) / s, s / 4.0, (r12 + r21) / s)
    } else {
        let s = 2.0 * (1.0 + r22 - r00 - r11).sqrt();
        ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, s / 4.0)
    };
    // q and -q are the same rotation; w >= 0 puts the angle in [0, pi].
    let (w, x, y, z) = if w < 0.0 {
        (-w, -x, -y, -z)
    } else {
        (w, x, y, z)
    };
    let n = (x * x + y * y + z * z).sqrt();
    if n == 0.0 {
        return Vector3::zeros();
    }
    let scale = 2.0 * n.atan2(w) / n;
    Vector3::new(x * scale, y * scale, z * scale)
}

/// Checked rotation matrix -> rotation vector (angle in [0, pi]).
pub fn rodrigues_from_matrix(rotation: &Matrix3<f64>) -> CoreResult<Vector3<f64>> {
    check_rotation("rotation", rotation)?;
    Ok(rodrigues_from_rotation(rotation))
}

/// ZYX Euler angles, R = Rz(yaw) Ry(pitch) Rx(roll).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerZyx {
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
}

/// Rotation -> ZYX Euler angles (thesis eqs. 3.17-3.19): pitch in [-pi/2, pi/2], yaw and roll
/// in [-pi, pi). At gimbal lock (|pitch| = pi/2, cos(pitch) < [`GIMBAL_LOCK_COS`]) yaw and roll
/// are not separable; as in the thesis, yaw is set to 0 and roll carries the rotation.
pub fn euler_zyx_from_rotation(rotation: &Matrix3<f64>) -> EulerZyx {
    let r = rotation;
    let (r00, r10, r20) = (r[(0, 0)], r[(1, 0)], r[(2, 0)]);
    let cos_pitch = (r00 * r00 + r10 * r10).sqrt();
    if cos_pitch > GIMBAL_LOCK_COS {
        // The first solution of eq. 3.17 (cos(pitch) > 0), with atan2 for accuracy.
        EulerZyx {
            yaw_rad: wrap_angle(r10.atan2(r00)),
            pitch_rad: (-r20).atan2(cos_pitch),
            roll_rad: wrap_angle(r[(2, 1)].atan2(r[(2, 2)])),
        }
    } else if r20 < 0.0 {
        // eq. 3.18 with yaw = 0: R = Ry(pi/2) Rx(roll), r01 = sin(roll), r02 = cos(roll).
        EulerZyx {
            yaw_rad: 0.0,
            pitch_rad: FRAC_PI_2,
            roll_rad: wrap_angle(r[(0, 1)].atan2(r[(0, 2)])),
        }
    } else {
        // eq. 3.19 with yaw = 0: R = Ry(-pi/2) Rx(roll), r01 = -sin(roll), r02 = -cos(roll).
        EulerZyx {
            yaw_rad: 0.0,
            pitch_rad: -FRAC_PI_2,
            roll_rad: wrap_angle((-r[(0, 1)]).atan2(-r[(0, 2)])),
        }
    }
}

/// Checked rotation -> ZYX Euler angles.
pub fn euler_zyx_from_matrix(rotation: &Matrix3<f64>) -> CoreResult<EulerZyx> {
    check_rotation("rotation", rotation)?;
    Ok(euler_zyx_from_rotation(rotation))
}

/// R = Rz(yaw) Ry(pitch) Rx(roll) (thesis eq. 3.12).
pub fn matrix_from_euler_zyx(yaw_rad: f64, pitch_rad: f64, roll_rad: f64) -> Matrix3<f64> {
    let (sy, cy) = yaw_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    let (sr, cr) = roll_rad.sin_cos();
    Matrix3::new(
        cp * cy,
        sr * sp * cy - cr * sy,
        cr * sp * cy + sr * sy,
        cp * sy,
        sr * sp * sy + cr * cy,
        cr * sp * sy - sr * cy,
        -sp,
        sr * cp,
        cr * cp,
    )
}

/// Geodesic angle (rad, in [0, pi]) between two rotations: the angle of `a^T b`.
pub fn rotation_angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    // m = a^T b written out; angle = atan2(|vee(m - m^T)| / 2, (tr m - 1) / 2).
    let m =
        |i: usize, j: usize| a[(0, i)] * b[(0, j)] + a[(1, i)] * b[(1, j)] + a[(2, i)] * b[(2, j)];
    let trace = m(0, 0) + m(1, 1) + m(2, 2);
    let sx = m(2, 1) - m(1, 2);
    let sy = m(0, 2) - m(2, 0);
    let sz = m(1, 0) - m(0, 1);
    let sin2 = (sx * sx + sy * sy + sz * sz).sqrt();
    sin2.atan2(trace - 1.0)
}

/// A pinhole camera with skew and one of OpenCV's lens models (`LensDistortion`):
/// (xd, yd) = lens(x, y), u = fx xd + skew yd + cx, v = fy yd + cy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub fx: f64,
    pub fy: f64,
    pub skew: f64,
    pub cx: f64,
    pub cy: f64,
    pub lens: LensDistortion,
}

/// Why one point could not be undistorted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UndistortFailure {
    /// Newton did not reach [`UNDISTORT_RESIDUAL_TOL`] (the point is outside the image of
    /// the lens model).
    NotConverged,
    /// The only solution found lies beyond the fold of the radial polynomial.
    Folded,
}

impl CameraModel {
    /// Builds the model from a (row-major) camera matrix `[[fx, skew, cx], [0, fy, cy],
    /// [0, 0, 1]]` and Brown's `[k1, k2, p1, p2, k3]`, both assumed finite.
    pub fn new(camera_matrix: &Matrix3<f64>, dist_coeffs: &[f64; 5]) -> CoreResult<Self> {
        Self::with_lens(camera_matrix, LensDistortion::Brown5(*dist_coeffs))
    }

    /// Builds the model from a camera matrix (as [`Self::new`]) and any lens model.
    pub fn with_lens(camera_matrix: &Matrix3<f64>, lens: LensDistortion) -> CoreResult<Self> {
        let k = camera_matrix;
        let zeros = [k[(1, 0)], k[(2, 0)], k[(2, 1)], k[(2, 2)] - 1.0];
        if zeros.iter().any(|v| v.abs() > CAMERA_MATRIX_TOL) {
            return Err(CoreError::invalid(
                "camera_matrix",
                format!(
                    "expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got rows [_, _, _], \
                     [{}, _, _], [{}, {}, {}]",
                    k[(1, 0)],
                    k[(2, 0)],
                    k[(2, 1)],
                    k[(2, 2)]
                ),
            ));
        }
        let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
        if fx.abs() < MIN_FOCAL_PX || fy.abs() < MIN_FOCAL_PX {
            return Err(CoreError::singular(
                "camera_matrix",
                format!("fx = {fx}, fy = {fy}"),
            ));
        }
        if fx < 0.0 || fy < 0.0 {
            return Err(CoreError::invalid(
                "camera_matrix",
                format!("focal lengths must be positive, got fx = {fx}, fy = {fy}"),
            ));
        }
        Ok(Self {
            fx,
            fy,
            skew: k[(0, 1)],
            cx: k[(0, 2)],
            cy: k[(1, 2)],
            lens,
        })
    }

    /// The lens map in normalised coordinates, (x, y) -> (xd, yd), and with `jacobian` also
    /// its Jacobian [[dxd/dx, dxd/dy], [dyd/dx, dyd/dy]]: every other method (and quad
    /// refinement) goes through it.
    #[inline(always)]
    fn lens_map(&self, x: f64, y: f64, jacobian: bool) -> (f64, f64, [f64; 4]) {
        self.lens.apply(x, y, jacobian)
    }

    /// Lens distortion in normalised coordinates: (x, y) -> (xd, yd).
    #[inline]
    pub fn distort_norm(&self, x: f64, y: f64) -> (f64, f64) {
        let (xd, yd, _) = self.lens_map(x, y, false);
        (xd, yd)
    }

    /// Jacobian [[dxd/dx, dxd/dy], [dyd/dx, dyd/dy]] of [`Self::distort_norm`] (row-major).
    #[inline]
    pub fn distort_jacobian(&self, x: f64, y: f64) -> [f64; 4] {
        self.lens_map(x, y, true).2
    }

    /// Normalised undistorted point -> distorted pixel (the forward model, as projectPoints
    /// but with the skew).
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> [f64; 2] {
        let (xd, yd) = self.distort_norm(x, y);
        self.pixel_from_distorted_norm(xd, yd)
    }

    /// Normalised undistorted point -> (distorted pixel, Jacobian d(u, v)/d(x, y) row-major).
    #[inline]
    pub fn distort_with_jacobian(&self, x: f64, y: f64) -> ([f64; 2], [f64; 4]) {
        let (xd, yd, [j00, j01, j10, j11]) = self.lens_map(x, y, true);
        let jac = [
            self.fx * j00 + self.skew * j10,
            self.fx * j01 + self.skew * j11,
            self.fy * j10,
            self.fy * j11,
        ];
        (self.pixel_from_distorted_norm(xd, yd), jac)
    }

    /// Normalised distorted coordinates -> pixel (K, with skew).
    #[inline]
    pub fn pixel_from_distorted_norm(&self, xd: f64, yd: f64) -> [f64; 2] {
        [
            self.fx * xd + self.skew * yd + self.cx,
            self.fy * yd + self.cy,
        ]
    }

    /// Pixel -> normalised distorted coordinates (K^-1, with skew).
    #[inline]
    pub fn pixel_to_distorted_norm(&self, u: f64, v: f64) -> (f64, f64) {
        let yd = (v - self.cy) / self.fy;
        let xd = (u - self.cx - self.skew * yd) / self.fx;
        (xd, yd)
    }

    /// Distorted pixel -> normalised undistorted point: Newton's method on the 2-D lens map
    /// from (xd, yd), with backtracking, iterated to convergence.
    pub fn undistort(&self, u: f64, v: f64) -> Result<[f64; 2], UndistortFailure> {
        let (xd, yd) = self.pixel_to_distorted_norm(u, v);
        self.invert(xd, yd, [xd, yd], MIN_LENS_JACOBIAN_DET)
    }

    /// As [`Self::undistort`], starting from `guess` (normalised undistorted) and refusing
    /// solutions where the lens map's Jacobian determinant is below `min_det` (a margin from
    /// the fold; at least the fold test of `undistort`).
    pub fn undistort_near(
        &self,
        u: f64,
        v: f64,
        guess: [f64; 2],
        min_det: f64,
    ) -> Result<[f64; 2], UndistortFailure> {
        let (xd, yd) = self.pixel_to_distorted_norm(u, v);
        self.invert(xd, yd, guess, min_det.max(MIN_LENS_JACOBIAN_DET))
    }

    /// Solves distort_norm(x, y) = (xd, yd) by backtracking Newton from `start`.
    fn invert(
        &self,
        xd: f64,
        yd: f64,
        start: [f64; 2],
        min_det: f64,
    ) -> Result<[f64; 2], UndistortFailure> {
        let residual = |x: f64, y: f64| {
            let (px, py) = self.distort_norm(x, y);
            (px - xd, py - yd)
        };
        let [mut x, mut y] = start;
        let (mut ex, mut ey) = residual(x, y);
        let mut err2 = ex * ex + ey * ey;
        for _ in 0..UNDISTORT_MAX_ITER {
            if err2 == 0.0 {
                break;
            }
            let [j00, j01, j10, j11] = self.distort_jacobian(x, y);
            let det = j00 * j11 - j01 * j10;
            if det.is_nan() || det <= min_det {
                return Err(UndistortFailure::Folded);
            }
            let dx = -(j11 * ex - j01 * ey) / det;
            let dy = -(j00 * ey - j10 * ex) / det;
            let mut step = 1.0;
            let mut accepted = false;
            for _ in 0..UNDISTORT_MAX_HALVINGS {
                let (nx, ny) = (x + step * dx, y + step * dy);
                let (nex, ney) = residual(nx, ny);
                let nerr2 = nex * nex + ney * ney;
                if nerr2 <= err2 {
                    x = nx;
                    y = ny;
                    ex = nex;
                    ey = ney;
                    err2 = nerr2;
                    accepted = true;
                    break;
                }
                step *= 0.5;
            }
            // No step improves the residual: we sit at the rounding floor (or are stuck).
            if !accepted {
                break;
            }
            let step_norm = (step * dx).abs().max((step * dy).abs());
            if step_norm <= UNDISTORT_STEP_TOL * (1.0 + x.abs().max(y.abs())) {
                break;
            }
        }
        let worst = ex.abs().max(ey.abs());
        if worst.is_nan() || worst > UNDISTORT_RESIDUAL_TOL {
            return Err(UndistortFailure::NotConverged);
        }
        let [j00, j01, j10, j11] = self.distort_jacobian(x, y);
        let det = j00 * j11 - j01 * j10;
        if det.is_nan() || det <= min_det {
            return Err(UndistortFailure::Folded);
        }
        Ok([x, y])
    }
}

/// Undistorts pixels to normalised points; errors name `name` and the failing point.
pub fn undistort_points(
    name: &'static str,
    points_px: &[[f64; 2]],
    camera: &CameraModel,
) -> CoreResult<Vec<[f64; 2]>> {
    points_px
        .iter()
        .enumerate()
        .map(|(i, p)| {
            camera
                .undistort(p[0], p[1])
                .map_err(|why| undistort_error(name, i, p, why))
        })
        .collect()
}

/// The error for a point that cannot be undistorted.
pub fn undistort_error(
    name: &'static str,
    index: usize,
    point: &[f64; 2],
    why: UndistortFailure,
) -> CoreError {
    let reason = match why {
        UndistortFailure::NotConverged => "the lens model does not reach it",
        UndistortFailure::Folded => "it lies beyond the fold of the lens model",
    };
    CoreError::invalid(
        name,
        format!(
            "point {index} ({}, {}) cannot be undistorted: {reason} (outside the valid image \
             area of dist_coeffs)",
            point[0], point[1]
        ),
    )
}

/// Projects normalised undistorted points to distorted pixels.
pub fn distort_points(points_norm: &[[f64; 2]], camera: &CameraModel) -> Vec<[f64; 2]> {
    points_norm
        .iter()
        .map(|p| camera.distort(p[0], p[1]))
        .collect()
}

#[cfg(test)]
mod tests;
