"""Quads as (4, 2) float arrays of image pixels, corner i to i + 1 a side: lengths, centre,
signed area and point-in-quad tests. In plain floats where numpy's per-call overhead on a
(4, 2) array would be most of the cost (these run per candidate and per detection)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def sides(q: F64) -> list[float]:
    """The four side lengths of a quad (side i from corner i to i + 1), in plain floats: numpy's
    per-call overhead on a (4, 2) array is most of what the hot path spends here."""
    p = q.tolist()
    return [math.dist(p[i], p[(i + 1) % 4]) for i in range(4)]


def mean_side(q: F64) -> float:
    return sum(sides(q)) / 4.0


def centre(q: F64) -> tuple[float, float]:
    p = q.tolist()
    return (
        (p[0][0] + p[1][0] + p[2][0] + p[3][0]) / 4.0,
        (p[0][1] + p[1][1] + p[2][1] + p[3][1]) / 4.0,
    )


def area2(q: F64) -> float:
    """Twice the signed area of a quad; positive when clockwise in the image (y down)."""
    x, y = q[:, 0], q[:, 1]
    return float(
        (x[0] * y[1] - x[1] * y[0])
        + (x[1] * y[2] - x[2] * y[1])
        + (x[2] * y[3] - x[3] * y[2])
        + (x[3] * y[0] - x[0] * y[3])
    )


def areas2(qs: F64) -> npt.NDArray[np.float64]:
    """`area2` of each of (N, 4, 2) quads: the cross product of the diagonals (fewer numpy
    calls than the shoelace sum; this runs on every OpenCV candidate)."""
    x, y = qs[:, :, 0], qs[:, :, 1]
    out: npt.NDArray[np.float64] = (x[:, 2] - x[:, 0]) * (y[:, 3] - y[:, 1]) - (
        x[:, 3] - x[:, 1]
    ) * (y[:, 2] - y[:, 0])
    return out


def inside(p: F64, q: F64) -> bool:
    """Whether point p lies inside the clockwise convex quad q (arrays)."""
    return _in_quad(float(p[0]), float(p[1]), np.asarray(q, dtype=np.float64).tolist())


def _in_quad(px: float, py: float, c: list[list[float]]) -> bool:
    """Whether (px, py) lies inside the clockwise convex quad c (edges included)."""
    for i in range(4):
        (ax, ay), (bx, by) = c[i], c[(i + 1) % 4]
        if (bx - ax) * (py - ay) - (by - ay) * (px - ax) < 0:
            return False
    return True


def inside_any(p: tuple[float, float], quads: list[list[list[float]]]) -> bool:
    """Whether point p lies inside any of the clockwise convex quads (as nested lists)."""
    return any(_in_quad(p[0], p[1], c) for c in quads)


class QuadSet:
    """Clockwise convex quads for repeated `inside_any` tests: each quad's bounding box is
    kept with it, so a point far from a quad costs four comparisons, not a cross product (a
    board of 40 markers is tested against every candidate of every pass)."""

    __slots__ = ("_items",)

    def __init__(self, quads: list[F64] | None = None) -> None:
        self._items: list[tuple[float, float, float, float, list[list[float]]]] = []
        for q in quads or []:
            self.add(q)

    def add(self, q: F64) -> None:
        p = q.tolist()
        xs = (p[0][0], p[1][0], p[2][0], p[3][0])
        ys = (p[0][1], p[1][1], p[2][1], p[3][1])
        self._items.append((min(xs), max(xs), min(ys), max(ys), p))

    def __len__(self) -> int:
        return len(self._items)

    def contains(self, p: tuple[float, float]) -> bool:
        """Whether point p lies inside any of the quads (as `inside_any`)."""
        px, py = p
        return any(
            _in_quad(px, py, c)
            for x0, x1, y0, y1, c in self._items
            if x0 <= px <= x1 and y0 <= py <= y1
        )
