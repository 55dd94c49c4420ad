"""The lens the simulated camera sees through: cfvision's camera model (`vision.calibration`,
docs/frames.md "Camera model"), points to pixels and pixels back to rays.

The model is the full camera matrix fx, fy, skew, cx, cy and the calibration's lens model
(`vision.lens_models`: Brown k1 k2 p1 p2 k3, rational k1..k6 p1 p2, or fisheye k1..k4), so
u = fx xd + skew yd + cx. That is OpenCV's `projectPoints` (`cv2.fisheye.projectPoints`) with
the skew K[0, 1] applied as well (OpenCV drops it): the detector, refinement and pose, which
use the full K, see the scene exactly. A strongly distorting polynomial (the thesis's Brown
calibration is one) stops growing with the radius and folds back; out there it describes no
lens. From the radius where the radial curve's slope has fallen to `BLEND_SLOPE` on (before
the fold), the lens continues it as a straight line (and holds the tangential terms), so every
pixel still sees one direction and the periphery looks like a wide-angle lens. Inside that
radius (`LensModel.exact_radius`) the model is the calibration's exactly; a model that never
folds (`CameraCalibration.thesis_whole_frame`) is exact over the whole frame.

The renderer traces the pixel grid's rays (`ray_grid`), inverted from the model by Newton's
method once per calibration.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from cfvision.core import load_backend
from cfvision.core.twin.geometry import CameraModel
from cfvision.sim.camera.scene import MarkerSpec
from cfvision.vision import lens_models
from cfvision.vision.calibration import CameraCalibration

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

# Where the extended lens model leaves the polynomial: slope of rd(r) fallen to this.
BLEND_SLOPE = 0.5
NEWTON_ITERATIONS = 25
# Longest cycle of Newton iterates (in their last bits) told apart from a pixel still moving.
NEWTON_CYCLE_MAX = 4


class LensModel:
    """The pinhole with skew + lens model of `CameraCalibration`, continued linearly beyond
    `exact_radius` when the radial curve folds back."""

    def __init__(self, calibration: CameraCalibration, backend: str | None = None) -> None:
        """`backend` ("rust" or "python", `core.load_backend`): the core that projects points
        where the model is the calibration's over the whole frame (the same pixels as the
        numpy path here, to the bit); None: numpy throughout."""
        self.calibration = calibration
        self.model = calibration.model
        self._core = load_backend(backend) if backend is not None else None
        self.fx, self.fy, self.skew = calibration.fx, calibration.fy, calibration.skew
        self.cx, self.cy = calibration.cx, calibration.cy
        d = [float(c) for c in calibration.dist_coeffs]
        if self.model == "brown5":
            k1, k2, p1, p2, k3 = d
            self.k1, self.k2, self.p1, self.p2, self.k3 = k1, k2, p1, p2, k3
        else:
            # the tangential terms of the rational model are Brown's; the fisheye has none
            self.p1, self.p2 = (d[2], d[3]) if self.model == "rational" else (0.0, 0.0)
            self._exact = CameraModel.from_arrays(
                calibration.camera_matrix, calibration.dist_coeffs, self.model
            )
        self.exact_radius = self._blend_radius()
        rb = self.exact_radius
        if not math.isfinite(rb):
            self._g_b, self._m_b = math.inf, 1.0
        elif self.model == "brown5":
            s = rb * rb
            self._g_b = rb * (1.0 + s * (k1 + s * (k2 + s * k3)))
            self._m_b = 1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * 7.0 * k3))
        else:
            h = 1e-6 * rb
            g = lens_models.radial_map(self.model, calibration.dist_coeffs, [rb - h, rb, rb + h])
            self._g_b, self._m_b = float(g[1]), float((g[2] - g[0]) / (2.0 * h))

    def _blend_radius(self) -> float:
        fold = self.calibration.max_valid_radius()
        if not math.isfinite(fold):
            return math.inf
        if self.model != "brown5":
            rs = np.linspace(0.0, fold, 20001)
            slope = np.gradient(
                lens_models.radial_map(self.model, self.calibration.dist_coeffs, rs), rs
            )
            below = np.nonzero(slope <= BLEND_SLOPE)[0]
            return float(rs[below[0]]) if below.size else fold
        # slope 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 (s = r^2) falls from 1 at 0 to 0 at the fold
        rs = np.linspace(0.0, fold, 20001)
        s = rs * rs
        slope = 1.0 + s * (3.0 * self.k1 + s * (5.0 * self.k2 + s * 7.0 * self.k3))
        below = np.nonzero(slope <= BLEND_SLOPE)[0]
        return float(rs[below[0]]) if below.size else fold

    @property
    def exact_radius_px(self) -> float:
        """Approximate pixel radius around the principal point inside which the model is
        the calibration's exactly (inf when the polynomial never folds)."""
        if not math.isfinite(self.exact_radius):
            return math.inf
        return self._g_b * min(self.fx, self.fy)

    def distort(self, x: npt.NDArray, y: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray]:
        """Normalised undistorted -> normalised distorted coordinates."""
        if self.model != "brown5":
            return self._distort_other(np.asarray(x, np.float64), np.asarray(y, np.float64))
        r2 = x * x + y * y
        q = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xt, yt = x, y
        if math.isfinite(self.exact_radius):
            r = np.sqrt(r2)
            outside = r > self.exact_radius
            if np.any(outside):
                r_safe = np.where(outside, r, 1.0)
                q = np.where(outside, (self._g_b + self._m_b * (r - self.exact_radius)) / r_safe, q)
                # the tangential terms are held at their value on the blend circle
                shrink = np.where(outside, self.exact_radius / r_safe, 1.0)
                xt, yt = x * shrink, y * shrink
        rt2 = xt * xt + yt * yt
        xd = x * q + 2.0 * self.p1 * xt * yt + self.p2 * (rt2 + 2.0 * xt * xt)
        yd = y * q + self.p1 * (rt2 + 2.0 * yt * yt) + 2.0 * self.p2 * xt * yt
        return xd, yd

    def _distort_other(self, x: F64, y: F64) -> tuple[F64, F64]:
        """`distort` for the rational and fisheye models: the core's (twin's) lens map, and
        beyond `exact_radius` the straight continuation with the tangential terms held."""
        with np.errstate(all="ignore"):  # beyond a fold or pole: replaced just below
            xd, yd = self._exact.distort_norm(x, y)
        if not math.isfinite(self.exact_radius):
            return xd, yd
        r = np.hypot(x, y)
        outside = r > self.exact_radius
        if not np.any(outside):
            return xd, yd
        r_safe = np.where(outside, r, 1.0)
        q = (self._g_b + self._m_b * (r - self.exact_radius)) / r_safe
        shrink = self.exact_radius / r_safe
        xt, yt = x * shrink, y * shrink
        rt2 = xt * xt + yt * yt
        xo = x * q + 2.0 * self.p1 * xt * yt + self.p2 * (rt2 + 2.0 * xt * xt)
        yo = y * q + self.p1 * (rt2 + 2.0 * yt * yt) + 2.0 * self.p2 * xt * yt
        return np.where(outside, xo, xd), np.where(outside, yo, yd)

    def pixels(self, x: npt.NDArray, y: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray]:
        xd, yd = self.distort(x, y)
        return self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy

    def project(self, points_C: npt.ArrayLike) -> F64:
        """Pixels (N, 2) of camera-frame points (N, 3) with z > 0."""
        p = np.asarray(points_C, dtype=np.float64).reshape(-1, 3)
        if self._core is not None and not math.isfinite(self.exact_radius):
            # One call instead of a score of array operations: the renderer projects a plane's
            # outline and a few points every frame. (A point that overflows is the numpy
            # path's to give as inf.)
            xy = np.column_stack([p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]])
            cal = self.calibration
            with contextlib.suppress(ValueError):
                return np.asarray(
                    self._core.distort_points(
                        xy, cal.camera_matrix, cal.dist_coeffs, lens_model=self.model
                    )
                )
        u, v = self.pixels(p[:, 0] / p[:, 2], p[:, 1] / p[:, 2])
        return np.stack([u, v], axis=1)

    def rays(self, u: npt.NDArray, v: npt.NDArray) -> tuple[F64, F64]:
        """Pixels -> undistorted normalised coordinates (the inverse of `pixels`)."""
        yd = (np.asarray(v, dtype=np.float64) - self.cy) / self.fy
        xd = (np.asarray(u, dtype=np.float64) - self.cx - self.skew * yd) / self.fx
        # Start from the inverse of the radial curve alone (monotone by construction).
        rd = np.hypot(xd, yd)
        r_max = max(4.0, float(rd.max()) * 4.0) if rd.size else 4.0
        table_r = np.linspace(0.0, r_max, 8192)
        table_x, _ = self.distort(table_r, np.zeros_like(table_r))
        # remove the (tiny) tangential contribution so the table is the radial curve only
        table_g = table_x - self.p2 * table_r * table_r
        if math.isfinite(self.exact_radius):
            out = table_r > self.exact_radius
            table_g[out] = self._g_b + self._m_b * (table_r[out] - self.exact_radius)
        r0 = np.interp(rd, table_g, table_r)
        scale = np.where(rd > 0.0, r0 / np.where(rd > 0.0, rd, 1.0), 1.0)
        shape = np.shape(xd)
        x, y = (xd * scale).ravel(), (yd * scale).ravel()
        xd, yd = np.ravel(xd), np.ravel(yd)
        # Each pixel's step depends on that pixel alone, so a pixel whose iterates repeat
        # (a fixed point, or a cycle in the last bits of up to NEWTON_CYCLE_MAX steps) goes
        # on repeating: its value after the last step is known then, and it is dropped. The
        # result is NEWTON_ITERATIONS steps for every pixel, to the bit, in a fraction of the
        # time (most pixels settle within a few steps).
        active = np.arange(x.size)
        recent: list[tuple[F64, F64]] = []  # the active pixels' last iterates, newest last
        for k in range(1, NEWTON_ITERATIONS + 1):
            xa, ya = x[active], y[active]
            nx, ny = self.newton_step(xa, ya, xd[active], yd[active])
            x[active], y[active] = nx, ny
            recent = [*recent[-(NEWTON_CYCLE_MAX - 1) :], (xa, ya)]
            done = np.zeros(active.size, dtype=bool)
            for period in range(1, len(recent) + 1):
                # iterate k repeats iterate k - period (NaN never does: it keeps stepping)
                px, py = recent[-period]
                cyc = ~done & (nx == px) & (ny == py)
                if not cyc.any():
                    continue
                # From here on iterate j is iterate j - period: the last one is among them.
                back = period - (NEWTON_ITERATIONS - k) % period
                if back < period:
                    fx, fy = recent[-back]
                    x[active[cyc]], y[active[cyc]] = fx[cyc], fy[cyc]
                done |= cyc
            if done.any():
                keep = ~done
                active = active[keep]
                recent = [(rx[keep], ry[keep]) for rx, ry in recent]
            if not active.size:
                break
        return x.reshape(shape), y.reshape(shape)

    def newton_step(self, x: F64, y: F64, xd: F64, yd: F64) -> tuple[F64, F64]:
        """One Newton step of undistorted (x, y) towards the distorted target (xd, yd),
        the Jacobian by forward differences; elementwise (each point's step is its own)."""
        h = 1e-7
        fx_, fy_ = self.distort(x, y)
        ex, ey = fx_ - xd, fy_ - yd
        ax, ay = self.distort(x + h, y)
        bx, by = self.distort(x, y + h)
        j00, j10 = (ax - fx_) / h, (ay - fy_) / h
        j01, j11 = (bx - fx_) / h, (by - fy_) / h
        det = j00 * j11 - j01 * j10
        det = np.where(np.abs(det) > 1e-12, det, 1e-12)
        return x - (j11 * ex - j01 * ey) / det, y - (j00 * ey - j10 * ex) / det


def plane_pixel_box(
    lens: LensModel,
    R_C_O: npt.NDArray[np.float64],
    t_C_O: npt.NDArray[np.float64],
    rect_O: tuple[float, float, float, float],
    size: tuple[int, int],
    samples: int = 17,
    sag_O: Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]] | None = None,
) -> tuple[int, int, int, int] | None:
    """Pixel box (x0, y0, x1, y1) of an image of `size` holding the rectangle
    rect_O = (ax, bx, ay, by) of a plane (z = 0 in O, posed R_C_O, t_C_O): its outline is
    projected at `samples` points a side (a distorted edge bows). `sag_O(x)` bows the plane
    along its z by that much at O's x. None if it is behind the camera or off the image; the
    whole image if it reaches the camera's plane."""
    width, height = size
    outline = _outline(tuple(float(c) for c in rect_O), samples)
    pts_C = outline @ R_C_O[:, :2].T + t_C_O
    if sag_O is not None:
        pts_C = pts_C + np.outer(sag_O(outline[:, 0]), R_C_O[:, 2])
    if np.all(pts_C[:, 2] <= 0.0):
        return None
    if np.any(pts_C[:, 2] <= 1e-3):
        return (0, 0, width, height)
    px = lens.project(pts_C)
    x0 = int(max(math.floor(px[:, 0].min()) - 2, 0))
    y0 = int(max(math.floor(px[:, 1].min()) - 2, 0))
    x1 = int(min(math.ceil(px[:, 0].max()) + 3, width))
    y1 = int(min(math.ceil(px[:, 1].max()) + 3, height))
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


@functools.lru_cache(maxsize=64)
def _outline(rect_O: tuple[float, float, float, float], samples: int) -> F64:
    """`samples` points a side around the rectangle (ax, bx, ay, by), (4 samples, 2)."""
    ax, bx, ay, by = rect_O
    s = np.linspace(0.0, 1.0, samples)
    out = np.vstack(
        [
            np.column_stack([ax + (bx - ax) * s, np.full_like(s, ay)]),
            np.column_stack([np.full_like(s, bx), ay + (by - ay) * s]),
            np.column_stack([bx + (ax - bx) * s, np.full_like(s, by)]),
            np.column_stack([np.full_like(s, ax), by + (ay - by) * s]),
        ]
    )
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=8)
def ray_grid(calibration: CameraCalibration, step: int) -> tuple[F32, F32]:
    """Undistorted normalised rays of the image's pixel centres (step 1), or of the centres of
    step x step blocks (what cv2.resize maps a coarse grid's pixels to)."""
    w, h = calibration.image_size
    lens = LensModel(calibration)
    off = (step - 1) / 2.0
    us = np.arange(w // step) * step + off
    vs = np.arange(h // step) * step + off
    uu, vv = np.meshgrid(us, vs)
    x, y = lens.rays(uu, vv)
    return x.astype(np.float32), y.astype(np.float32)


@functools.lru_cache(maxsize=8)
def ray_pairs(calibration: CameraCalibration, step: int) -> F32:
    """`ray_grid` as one read-only (h, w, 2) array of (x, y) per pixel, what the renderer's
    kernels (`core.load_backend(...).blend_plane`, `trace_room`) take."""
    rx, ry = ray_grid(calibration, step)
    out = np.ascontiguousarray(np.dstack([rx, ry]), dtype=np.float32)
    out.setflags(write=False)
    return out


def corners_in_view(
    lens: LensModel,
    marker: MarkerSpec,
    R_C_O: F64,
    t_C_O: F64,
    corners_O: F64 | None = None,
) -> tuple[F64, bool]:
    """The marker's outer corners in pixels (4, 2) for the pose (R_C_O, t_C_O), and whether
    all are in front, in the image and inside the lens model's exact region. `corners_O`:
    the corners in O when they are not the flat marker's (a bowed sheet)."""
    if corners_O is None:
        corners_O = marker.corners_O()
    pts_C = corners_O @ np.asarray(R_C_O).T + np.asarray(t_C_O).reshape(1, 3)
    if np.any(pts_C[:, 2] <= 1e-6):
        return np.full((4, 2), np.nan), False
    px = lens.project(pts_C)
    w, h = lens.calibration.image_size
    inside = bool(np.all((px >= 0) & (px <= [w - 1, h - 1])))
    r = np.hypot(pts_C[:, 0] / pts_C[:, 2], pts_C[:, 1] / pts_C[:, 2])
    return px, inside and bool(np.all(r <= lens.exact_radius))
