"""Pure-Python twin of `crates/cfcore/src/geometry.rs`: rotations, angle wrapping and the
camera (pinhole with skew and one of OpenCV's lens models, `twin.lens`) applied to points.

Scalar work is written in the same operations and order as the Rust core (Python floats and
the C library's sin/cos/atan2/sqrt), so both backends agree to the last bits even where a
problem is ill-conditioned; the per-point Newton inversion runs in plain Python for the same
reason (and because for the 4 corners of a marker it is faster than numpy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from cfvision.core.twin import checks
from cfvision.core.twin.checks import f64_array
from cfvision.core.twin.lens import LensDistortion

F64 = npt.NDArray[np.float64]
# A float or a float64 array: the lens polynomial takes either.
T = TypeVar("T", float, F64)

# Same constants as geometry.rs (see there for why each has its value).
SMALL_ANGLE_RAD = 1e-4
ROTATION_TOL = 1e-6
GIMBAL_LOCK_COS = 1e-9
CAMERA_MATRIX_TOL = 1e-9
MIN_FOCAL_PX = 1e-9
UNDISTORT_MAX_ITER = 50
UNDISTORT_MAX_HALVINGS = 30
UNDISTORT_STEP_TOL = 1e-14
UNDISTORT_RESIDUAL_TOL = 1e-12
MIN_LENS_JACOBIAN_DET = 1e-9


# --- argument checks (see checks.py, the twin of py/checks.rs) ------------------------------
def finite_scalar(name: str, value: object, positive: bool = False) -> float:
    """A real number that is finite, and positive when asked (see checks.real)."""
    return checks.positive(name, value) if positive else checks.finite(name, value)


def check_rotation(name: str, rotation: F64) -> None:
    """ValueError unless `rotation` is a rotation matrix within ROTATION_TOL."""
    with np.errstate(all="ignore"):  # huge entries overflow to inf: refused just below
        off = float(np.max(np.abs(rotation.T @ rotation - np.eye(3))))
        det = float(np.linalg.det(rotation))
    if not (off <= ROTATION_TOL and abs(det - 1.0) <= ROTATION_TOL):
        raise ValueError(f"{name}: not a rotation matrix: max |R^T R - I| = {off:.3e}, det = {det}")


# --- rotations ------------------------------------------------------------------------------
def wrap_angle(angle_rad: float) -> float:
    """Wraps an angle to [-pi, pi)."""
    a = finite_scalar("angle_rad", angle_rad)
    return _wrap(a)


def _wrap(a: float) -> float:
    # Angles already in range come back unchanged (bit for bit).
    if -math.pi <= a < math.pi:
        return a
    # Euclidean remainder, as Rust's rem_euclid: fmod, then shift negatives up.
    r = math.fmod(a + math.pi, 2.0 * math.pi)
    if r < 0.0:
        r = r + 2.0 * math.pi
    wrapped = r - math.pi
    # The shift can round up to exactly 2 pi for tiny negative inputs.
    return wrapped - 2.0 * math.pi if wrapped >= math.pi else wrapped


def _rotation_from_rvec(x: float, y: float, z: float) -> F64:
    theta2 = x * x + y * y + z * z
    theta = math.sqrt(theta2)
    # R = c I + a [r]x + b r r^T with a = sin(t)/t, b = (1 - cos t)/t^2 (series when small).
    if theta < SMALL_ANGLE_RAD:
        c, a, b = 1.0 - theta2 / 2.0, 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        half_sin = math.sin(theta / 2.0)
        c, a, b = math.cos(theta), math.sin(theta) / theta, 2.0 * half_sin * half_sin / theta2
    return np.array(
        [
            [c + b * x * x, b * x * y - a * z, b * x * z + a * y],
            [b * x * y + a * z, c + b * y * y, b * y * z - a * x],
            [b * x * z - a * y, b * y * z + a * x, c + b * z * z],
        ]
    )


def matrix_from_rodrigues(rvec: F64) -> F64:
    """(3,) rotation vector -> (3, 3) rotation matrix."""
    r = f64_array("rvec", rvec, (3,))
    x, y, z = float(r[0]), float(r[1]), float(r[2])
    if not math.isfinite(x * x + y * y + z * z):
        # The angle overflows (the Rust core's sin(inf) is NaN): refused by both.
        raise ValueError("rvec: the rotation matrix overflows the float64 range (angle too large)")
    return _rotation_from_rvec(x, y, z)


def rvec_from_rotation(rotation: F64) -> F64:
    """Unchecked rotation -> rotation vector through the quaternion (Shepperd's branches)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
    trace = r00 + r11 + r22
    if trace >= r00 and trace >= r11 and trace >= r22:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = s / 4.0, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, s / 4.0, (r01 + r10) / s, (r02 + r20) / s
    elif r11 >= r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, s / 4.0, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, s / 4.0
    # q and -q are the same rotation; w >= 0 puts the angle in [0, pi].
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return np.zeros(3)
    scale = 2.0 * math.atan2(n, w) / n
    return np.array([x * scale, y * scale, z * scale])


def rodrigues_from_matrix(rotation: F64) -> F64:
    """(3, 3) rotation matrix -> (3,) rotation vector (angle in [0, pi])."""
    r = f64_array("rotation", rotation, (3, 3))
    check_rotation("rotation", r)
    return rvec_from_rotation(r)


def euler_zyx_from_matrix(rotation: F64) -> tuple[float, float, float]:
    """(3, 3) R = Rz(yaw) Ry(pitch) Rx(roll) -> (yaw, pitch, roll), thesis eqs. 3.17-3.19; at
    gimbal lock yaw is 0 and roll carries the rotation."""
    r = f64_array("rotation", rotation, (3, 3))
    check_rotation("rotation", r)
    (r00, r01, r02), (r10, _, _), (r20, r21, r22) = r.tolist()
    cos_pitch = math.sqrt(r00 * r00 + r10 * r10)
    if cos_pitch > GIMBAL_LOCK_COS:
        return (
            _wrap(math.atan2(r10, r00)),
            math.atan2(-r20, cos_pitch),
            _wrap(math.atan2(r21, r22)),
        )
    if r20 < 0.0:
        # eq. 3.18 with yaw = 0: r01 = sin(roll), r02 = cos(roll).
        return (0.0, math.pi / 2.0, _wrap(math.atan2(r01, r02)))
    # eq. 3.19 with yaw = 0: r01 = -sin(roll), r02 = -cos(roll).
    return (0.0, -math.pi / 2.0, _wrap(math.atan2(-r01, -r02)))


def matrix_from_euler_zyx(yaw_rad: float, pitch_rad: float, roll_rad: float) -> F64:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (thesis eq. 3.12)."""
    yaw = finite_scalar("yaw_rad", yaw_rad)
    pitch = finite_scalar("pitch_rad", pitch_rad)
    roll = finite_scalar("roll_rad", roll_rad)
    sy, cy = math.sin(yaw), math.cos(yaw)
    sp, cp = math.sin(pitch), math.cos(pitch)
    sr, cr = math.sin(roll), math.cos(roll)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def rotation_angle_between(a: F64, b: F64) -> float:
    """Geodesic angle (rad, in [0, pi]) between two rotations: the angle of a^T b."""
    al, bl = a.tolist(), b.tolist()

    def m(i: int, j: int) -> float:
        return al[0][i] * bl[0][j] + al[1][i] * bl[1][j] + al[2][i] * bl[2][j]

    trace = m(0, 0) + m(1, 1) + m(2, 2)
    sx = m(2, 1) - m(1, 2)
    sy = m(0, 2) - m(2, 0)
    sz = m(1, 0) - m(0, 1)
    return math.atan2(math.sqrt(sx * sx + sy * sy + sz * sz), trace - 1.0)


# --- the lens model -------------------------------------------------------------------------
class UndistortError(ValueError):
    """A point has no undistorted preimage under the lens model."""


@dataclass(frozen=True)
class CameraModel:
    """Pinhole with skew and one of OpenCV's lens models (`LensDistortion`):
    (xd, yd) = lens(x, y), u = fx xd + skew yd + cx, v = fy yd + cy."""

    fx: float
    fy: float
    skew: float
    cx: float
    cy: float
    lens: LensDistortion

    @staticmethod
    def from_arrays(
        camera_matrix: object, dist_coeffs: object, lens_model: object = None
    ) -> CameraModel:
        """Checked construction from a (3, 3) camera matrix, the coefficients and the
        optional model name (`LensDistortion.from_coeffs`)."""
        k = f64_array("camera_matrix", camera_matrix, (3, 3))
        lens = LensDistortion.from_coeffs(dist_coeffs, lens_model)
        zeros = (k[1, 0], k[2, 0], k[2, 1], k[2, 2] - 1.0)
        if any(abs(v) > CAMERA_MATRIX_TOL for v in zeros):
            raise ValueError(
                "camera_matrix: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got rows "
                f"[_, _, _], [{k[1, 0]}, _, _], [{k[2, 0]}, {k[2, 1]}, {k[2, 2]}]"
            )
        fx, fy = float(k[0, 0]), float(k[1, 1])
        if abs(fx) < MIN_FOCAL_PX or abs(fy) < MIN_FOCAL_PX:
            raise ValueError(f"camera_matrix: singular matrix: fx = {fx}, fy = {fy}")
        if fx < 0.0 or fy < 0.0:
            raise ValueError(
                f"camera_matrix: focal lengths must be positive, got fx = {fx}, fy = {fy}"
            )
        return CameraModel(fx, fy, float(k[0, 1]), float(k[0, 2]), float(k[1, 2]), lens)

    @property
    def camera_matrix(self) -> F64:
        """K, with the skew."""
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def _lens_map(self, x: T, y: T, jacobian: bool) -> tuple[T, T, tuple[T, T, T, T] | None]:
        """(xd, yd) and, when asked, the Jacobian (dxd/dx, dxd/dy, dyd/dx, dyd/dy)."""
        return self.lens.apply(x, y, jacobian)

    def distort_norm(self, x: T, y: T) -> tuple[T, T]:
        """Lens distortion in normalised coordinates: (x, y) -> (xd, yd)."""
        xd, yd, _ = self._lens_map(x, y, False)
        return xd, yd

    def distort_jacobian(self, x: T, y: T) -> tuple[T, T, T, T]:
        """Jacobian (dxd/dx, dxd/dy, dyd/dx, dyd/dy) of `distort_norm`."""
        jac = self._lens_map(x, y, True)[2]
        assert jac is not None
        return jac

    def distort(self, x: T, y: T) -> tuple[T, T]:
        """Normalised undistorted point -> distorted pixel (floats or arrays)."""
        xd, yd = self.distort_norm(x, y)
        return self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy

    def distort_with_jacobian(self, x: T, y: T) -> tuple[T, T, tuple[T, T, T, T]]:
        """(u, v) and the pixel Jacobian (du/dx, du/dy, dv/dx, dv/dy) at (x, y)."""
        xd, yd, jac = self._lens_map(x, y, True)
        assert jac is not None
        j00, j01, j10, j11 = jac
        pix_jac = (
            self.fx * j00 + self.skew * j10,
            self.fx * j01 + self.skew * j11,
            self.fy * j10,
            self.fy * j11,
        )
        return self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy, pix_jac

    def distorted_norm_of_pixel(self, u: T, v: T) -> tuple[T, T]:
        """Pixel -> normalised distorted coordinates (K^-1, with skew)."""
        yd = (v - self.cy) / self.fy
        xd = (u - self.cx - self.skew * yd) / self.fx
        return xd, yd

    def undistort(self, u: float, v: float) -> tuple[float, float] | str:
        """Distorted pixel -> normalised point by Newton's method with backtracking, to
        convergence; on failure a short reason instead."""
        xd, yd = self.distorted_norm_of_pixel(u, v)
        return self._invert(xd, yd, xd, yd, MIN_LENS_JACOBIAN_DET)

    def undistort_near(
        self, u: F64, v: F64, guess_x: F64, guess_y: F64, min_det: float
    ) -> tuple[F64, F64, npt.NDArray[np.bool_]]:
        """Many pixels at once from guesses (normalised undistorted), refusing solutions with
        a lens Jacobian determinant below `min_det`: (x, y, ok). Each point takes exactly
        the steps `undistort` (and geometry.rs's `undistort_near`) would take."""
        xd, yd = self.distorted_norm_of_pixel(u, v)
        min_det = max(min_det, MIN_LENS_JACOBIAN_DET)
        n = len(xd)
        x, y = np.empty(n), np.empty(n)
        ok = np.zeros(n, dtype=bool)
        for i, (a, b, c, d) in enumerate(
            zip(xd.tolist(), yd.tolist(), guess_x.tolist(), guess_y.tolist(), strict=True)
        ):
            out = self._invert(a, b, c, d, min_det)
            if not isinstance(out, str):
                x[i], y[i] = out
                ok[i] = True
        return x, y, ok

    def _invert(
        self, xd: float, yd: float, x: float, y: float, min_det: float
    ) -> tuple[float, float] | str:
        """Solves distort_norm(x, y) = (xd, yd) by backtracking Newton from (x, y)."""
        lens_map = self.lens.apply  # bound once: this loop is the twin refinement's inner loop
        px, py, _ = lens_map(x, y, False)
        ex, ey = px - xd, py - yd
        err2 = ex * ex + ey * ey
        for _ in range(UNDISTORT_MAX_ITER):
            if err2 == 0.0:
                break
            _, _, jac = lens_map(x, y, True)
            assert jac is not None
            j00, j01, j10, j11 = jac
            det = j00 * j11 - j01 * j10
            if math.isnan(det) or det <= min_det:
                return "it lies beyond the fold of the lens model"
            dx = -(j11 * ex - j01 * ey) / det
            dy = -(j00 * ey - j10 * ex) / det
            step = 1.0
            accepted = False
            for _ in range(UNDISTORT_MAX_HALVINGS):
                nx, ny = x + step * dx, y + step * dy
                px, py, _ = lens_map(nx, ny, False)
                nex, ney = px - xd, py - yd
                nerr2 = nex * nex + ney * ney
                if nerr2 <= err2:
                    x, y, ex, ey, err2 = nx, ny, nex, ney, nerr2
                    accepted = True
                    break
                step *= 0.5
            # No step improves the residual: at the rounding floor (or stuck).
            if not accepted:
                break
            if max(abs(step * dx), abs(step * dy)) <= UNDISTORT_STEP_TOL * (
                1.0 + max(abs(x), abs(y))
            ):
                break
        worst = max(abs(ex), abs(ey))
        if math.isnan(worst) or worst > UNDISTORT_RESIDUAL_TOL:
            return "the lens model does not reach it"
        j00, j01, j10, j11 = self.distort_jacobian(x, y)
        det = j00 * j11 - j01 * j10
        if math.isnan(det) or det <= min_det:
            return "it lies beyond the fold of the lens model"
        return x, y

    def undistort_checked(self, name: str, index: int, u: float, v: float) -> tuple[float, float]:
        """As `undistort`, raising ValueError naming `name` and the point on failure."""
        out = self.undistort(u, v)
        if isinstance(out, str):
            raise UndistortError(
                f"{name}: point {index} ({u}, {v}) cannot be undistorted: {out} (outside the "
                "valid image area of dist_coeffs)"
            )
        return out


def undistort_points(
    points_px: F64, camera_matrix: F64, dist_coeffs: F64, *, lens_model: str | None = None
) -> F64:
    """(N, 2) distorted pixels -> (N, 2) normalised undistorted points (the lens model inverted
    by Newton's method to convergence; camera_matrix may have skew)."""
    pts = f64_array("points_px", points_px, (None, 2), checks.MAX_POINTS)
    cam = CameraModel.from_arrays(camera_matrix, dist_coeffs, lens_model)
    out = np.empty((pts.shape[0], 2))
    for i, (u, v) in enumerate(pts.tolist()):
        out[i] = cam.undistort_checked("points_px", i, u, v)
    return out


def distort_points(
    points_norm: F64, camera_matrix: F64, dist_coeffs: F64, *, lens_model: str | None = None
) -> F64:
    """(N, 2) normalised undistorted points -> (N, 2) distorted pixels (the forward model)."""
    pts = f64_array("points_norm", points_norm, (None, 2), checks.MAX_POINTS)
    cam = CameraModel.from_arrays(camera_matrix, dist_coeffs, lens_model)
    with np.errstate(all="ignore"):  # an overflow is refused below, as by the Rust core
        u, v = cam.distort(pts[:, 0], pts[:, 1])
    out = np.stack([u, v], axis=1)
    checks.finite_result("points_norm", "distorted points", out)
    return out
