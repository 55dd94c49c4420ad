"""Twin of refine/fit.rs: robust weighted lines and their intersections."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


@dataclass
class _Points:
    q: F64  # (n, 2) fitting-space points
    weight: F64
    scale: F64


MIN_INLIER_FRACTION = 0.4


MIN_EDGE_POINTS = 5


OUTLIER_FLOOR_PX = 0.5


OUTLIER_MADS = 3.0


MAD_TO_SIGMA = 1.4826


MAX_EDGE_RMS_PX = 1.0


MIN_LINE_SINE = 0.05


def _fit_line(pts: _Points, keep: npt.NDArray[np.bool_]) -> tuple[F64, float] | None:
    w = pts.weight[keep]
    q = pts.q[keep]
    sw = float(w.sum())
    if sw <= 0.0:
        return None
    mx = float((w * q[:, 0]).sum()) / sw
    my = float((w * q[:, 1]).sum()) / sw
    dx = q[:, 0] - mx
    dy = q[:, 1] - my
    cxx = float((w * dx * dx).sum())
    cyy = float((w * dy * dy).sum())
    cxy = float((w * dx * dy).sum())
    theta = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)
    n = np.array([-math.sin(theta), math.cos(theta)])
    return n, float(n[0] * mx + n[1] * my)


def _robust_fit(pts: _Points, needed: int) -> tuple[tuple[F64, float] | None, float, int]:
    """(line, rms_px, inliers); line None when too few inliers remain."""
    keep = np.ones(len(pts.q), dtype=bool)
    if len(pts.q) < needed:
        return None, math.nan, len(pts.q)
    first = _fit_line(pts, keep)
    if first is None:
        return None, math.nan, len(pts.q)

    def residual(line: tuple[F64, float]) -> F64:
        n, d = line
        out: F64 = (n[0] * pts.q[:, 0] + n[1] * pts.q[:, 1] - d) * pts.scale
        return out

    abs_res = np.abs(residual(first))
    limit = max(OUTLIER_MADS * MAD_TO_SIGMA * float(np.median(abs_res)), OUTLIER_FLOOR_PX)
    keep = abs_res <= limit
    inliers = int(keep.sum())
    if inliers < needed:
        return None, math.nan, inliers
    line = _fit_line(pts, keep)
    if line is None:
        return None, math.nan, inliers
    r = residual(line)[keep]
    return line, math.sqrt(float((r * r).sum()) / inliers), inliers


def _intersect(a: tuple[F64, float], b: tuple[F64, float]) -> F64 | None:
    (an, ad), (bn, bd) = a, b
    det = an[0] * bn[1] - an[1] * bn[0]
    if abs(det) < MIN_LINE_SINE:
        return None
    return np.array([(ad * bn[1] - an[1] * bd) / det, (an[0] * bd - ad * bn[0]) / det])


def _cross(a: F64, b: F64) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _area2(c: F64) -> float:
    return sum(_cross(c[i], c[(i + 1) % 4]) for i in range(4))


def _is_convex(c: F64, sign: float) -> bool:
    return all(
        _cross(c[(i + 1) % 4] - c[i], c[(i + 2) % 4] - c[(i + 1) % 4]) * sign > 0.0
        for i in range(4)
    )
