"""Corner refinement along curved edges in image pixels: the twin of
`crates/cfcore/src/refine/curves.rs` (why and how: its module docstring).

For a quad with a corner beyond or close to the lens model's fold, each corner is refined
from two arms, parabolas s = a0 + a1 t + a2 t^2 fitted in the image along the two edges that
meet there: grown in stages from the rough corner (derivative centroid), intersected, then
located again along the fitted curves by the profile's integral between the dark and bright
levels (free of the pixel-phase bias a short arm cannot average out). Constants and order
follow the Rust.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cfvision.core.twin.refine.fit import (
    MAD_TO_SIGMA,
    MAX_EDGE_RMS_PX,
    MIN_EDGE_POINTS,
    MIN_INLIER_FRACTION,
    MIN_LINE_SINE,
    OUTLIER_FLOOR_PX,
    OUTLIER_MADS,
    _area2,
    _is_convex,
)
from cfvision.core.twin.refine.image import _Image
from cfvision.core.twin.refine.outcome import LATER_SEARCH_PX, SHIFT_SLACK_PX, RefineResult
from cfvision.core.twin.refine.profile import (
    CORNER_MARGIN_PX,
    MAX_SAMPLES,
    MIN_LEVEL_CONTRAST,
    MIN_SAMPLES,
    PROFILE_STEP_PX,
    SAMPLE_SPACING_PX,
    _bright_levels,
    _dark_level,
    _Probes,
    _sample,
)

F64 = npt.NDArray[np.float64]

ARM_PX = 24.0
ARM_FRACTION = 0.5


@dataclass(frozen=True)
class Schedule:
    """The arms' growth stages (pixels) before their full length, and the integral cycles
    after (refine/curves.rs Schedule)."""

    grow_px: tuple[float, ...]
    final_cycles: int


# A corner at or beyond the lens model's fold; no calibration (a mild lens's bow).
AT_FOLD = Schedule((12.0,), 2)
MILD = Schedule((), 1)
MAX_INTEGRAL_HALF_PX = 2.0
MIN_INTEGRAL_HALF_PX = 0.75
INTEGRAL_HALF_PER_EXTENT = 1.0 / 30.0
MAX_ARM_MARGIN_FRACTION = 0.5
MEET_ITERATIONS = 20
MEET_TOLERANCE_PX = 1e-12


@dataclass
class _Arm:
    c: F64
    u: F64
    n: F64
    length: float
    a: F64
    window: int
    t0: float = 0.0

    def offset(self, t: F64 | float) -> F64 | float:
        return self.a[0] + t * (self.a[1] + t * self.a[2])

    def slope(self, t: F64 | float) -> F64 | float:
        return self.a[1] + 2.0 * self.a[2] * t

    def point(self, t: float) -> F64:
        s = float(self.offset(t))
        return np.array(
            [self.c[0] + t * self.u[0] + s * self.n[0], self.c[1] + t * self.u[1] + s * self.n[1]]
        )

    def tangent(self, t: float) -> F64:
        m = float(self.slope(t))
        return np.array([self.u[0] + m * self.n[0], self.u[1] + m * self.n[1]])


@dataclass
class _Placed:
    t: F64
    s: F64
    m: F64
    h: F64
    probes: _Probes
    count: int


def _probe_arm(image: _Image, arm: _Arm, length: float, range_px: float, final: bool) -> _Placed:
    margin = min(range_px + CORNER_MARGIN_PX, MAX_ARM_MARGIN_FRACTION * length)
    span = length - margin
    wanted = math.floor(max(span / SAMPLE_SPACING_PX, 0.0) + 0.5)
    n = min(max(wanted, MIN_SAMPLES), MAX_SAMPLES)
    k = np.arange(n, dtype=np.float64)
    t = arm.t0 + margin + span * (k + 0.5) / n
    s = np.asarray(arm.offset(t))
    m = np.asarray(arm.slope(t))
    h = np.sqrt(1.0 + m * m)
    p = np.stack(
        [arm.c[0] + t * arm.u[0] + s * arm.n[0], arm.c[1] + t * arm.u[1] + s * arm.n[1]], -1
    )
    n_p = np.stack([(arm.n[0] - m * arm.u[0]) / h, (arm.n[1] - m * arm.u[1]) / h], -1)
    eye = np.broadcast_to(np.eye(2), (n, 2, 2))
    probes = _sample(image, p, p, n_p, eye, np.ones(n), range_px, final)
    return _Placed(t, s, m, h, probes, n)


def _integral_window(across_px: float) -> int:
    """Half-width in profile samples of the integral across an edge of a marker whose extent
    across that edge is `across_px` (refine/curves.rs `integral_window`)."""
    half_px = min(
        max(INTEGRAL_HALF_PER_EXTENT * across_px, MIN_INTEGRAL_HALF_PX), MAX_INTEGRAL_HALF_PX
    )
    return math.floor(half_px / PROFILE_STEP_PX + 0.5)


def _integral_offsets(
    pr: _Probes, bright: F64, dark: float, w: int
) -> tuple[F64, npt.NDArray[np.bool_]]:
    """Edge offsets from the window centre by the profile's integral over w samples either
    side (refine/curves.rs)."""
    half_px = w * PROFILE_STEP_PX
    r = pr.reach
    n = len(bright)
    if w > r:
        return np.zeros(n), np.zeros(n, dtype=bool)
    contrast = bright - dark
    safe = np.where(contrast >= MIN_LEVEL_CONTRAST, contrast, 1.0)
    g = (pr.profile[:, r - w : r + w + 1] - dark) / safe[:, None]
    integral = PROFILE_STEP_PX * (g.sum(axis=1) - 0.5 * (g[:, 0] + g[:, -1]))
    offset = half_px - integral
    found = (contrast >= MIN_LEVEL_CONTRAST) & (np.abs(offset) <= half_px)
    return offset, found


def _fit_poly(t: F64, s: F64, w: F64, degree: int) -> F64 | None:
    basis = np.stack([np.ones_like(t), t, t * t][: degree + 1], -1)
    ata = (basis * w[:, None]).T @ basis
    atb = (basis * w[:, None]).T @ s
    try:
        coef = np.linalg.solve(ata, atb)
    except np.linalg.LinAlgError:
        return None
    if not np.isfinite(coef).all():
        return None
    out = np.zeros(3)
    out[: degree + 1] = coef
    return out


def _residuals(a: F64, t: F64, s: F64) -> F64:
    m = a[1] + 2.0 * a[2] * t
    out: F64 = (s - (a[0] + t * (a[1] + t * a[2]))) / np.sqrt(1.0 + m * m)
    return out


def _robust_poly(t: F64, s: F64, w: F64, degree: int, needed: int) -> tuple[F64 | None, float, int]:
    """(coefficients, rms_px, inliers); coefficients None when too few inliers remain."""
    if len(t) < needed:
        return None, math.nan, len(t)
    first = _fit_poly(t, s, w, degree)
    if first is None:
        return None, math.nan, len(t)
    abs_res = np.abs(_residuals(first, t, s))
    limit = max(
        OUTLIER_MADS * MAD_TO_SIGMA * float(np.median(abs_res)),
        OUTLIER_FLOOR_PX,
    )
    keep = abs_res <= limit
    inliers = int(keep.sum())
    if inliers < needed:
        return None, math.nan, inliers
    a = _fit_poly(t[keep], s[keep], w[keep], degree)
    if a is None:
        return None, math.nan, inliers
    r = _residuals(a, t[keep], s[keep])
    return a, math.sqrt(float((r * r).sum()) / inliers), inliers


def _meet(a: _Arm, b: _Arm) -> tuple[F64, float, float] | None:
    ta, tb = a.t0, b.t0
    for _ in range(MEET_ITERATIONS):
        f = a.point(ta) - b.point(tb)
        da = a.tangent(ta)
        db = b.tangent(tb)
        det = -da[0] * db[1] + db[0] * da[1]
        if abs(det) < MIN_LINE_SINE * math.hypot(*da) * math.hypot(*db):
            return None
        step_a = (-f[0] * db[1] + db[0] * f[1]) / det
        step_b = (da[0] * f[1] - da[1] * f[0]) / det
        ta -= step_a
        tb -= step_b
        if max(abs(step_a), abs(step_b)) < MEET_TOLERANCE_PX:
            return a.point(ta), ta, tb
    return None


def _edge_of(k: int) -> int:
    return (k // 2 + 3) % 4 if k % 2 == 0 else k // 2


def refine_curved(image: _Image, rough: F64, search_px: float, schedule: Schedule) -> RefineResult:
    """Refines rough corners (distorted pixels, either winding) from curved edges near each
    corner; per-edge figures combine its two arms (RMS: the larger; points: the sum)."""
    nan4 = np.full(4, math.nan)
    arm_rms = np.full(8, math.nan)
    arm_inliers = np.zeros(8, dtype=np.int64)

    def summary() -> tuple[F64, npt.NDArray[np.int64]]:
        rms = nan4.copy()
        pts = np.zeros(4, dtype=np.int64)
        for k in range(8):
            e = _edge_of(k)
            rms[e] = arm_rms[k] if math.isnan(rms[e]) else max(rms[e], arm_rms[k])
            pts[e] += arm_inliers[k]
        return rms, pts

    def failed(reason: str, with_fits: bool = True) -> RefineResult:
        rms, pts = summary() if with_fits else (nan4, np.zeros(4, dtype=np.int64))
        return RefineResult(rough.copy(), False, rms, pts, reason, "curves")

    area = _area2(rough)
    orientation = math.copysign(1.0, area) if area != 0.0 else 0.0
    if orientation == 0.0 or not _is_convex(rough, orientation):
        return failed("bad rough quad: the rough corners do not form a convex quad", False)
    arms: list[_Arm] = []
    for k in range(8):
        i = k // 2
        j = (i + 3) % 4 if k % 2 == 0 else (i + 1) % 4
        d = rough[j] - rough[i]
        length = float(np.hypot(*d))
        u = d / length
        sign = -orientation if k % 2 == 0 else orientation
        # The marker's extent across this edge, near this corner: the corner's other edge.
        other = (i + 1) % 4 if k % 2 == 0 else (i + 3) % 4
        across = float(np.hypot(*(rough[other] - rough[i])))
        arms.append(
            _Arm(
                rough[i].copy(),
                u,
                np.array([sign * u[1], -sign * u[0]]),
                min(ARM_PX, ARM_FRACTION * length),
                np.zeros(3),
                _integral_window(across),
            )
        )

    later = min(LATER_SEARCH_PX, search_px)
    grow = schedule.grow_px
    n_grow = len(grow) + 1
    corners = rough.copy()
    for cycle in range(n_grow + schedule.final_cycles):
        growing = cycle < n_grow
        range_px = search_px if cycle == 0 else later
        degree = 1 if cycle == 0 else 2
        placed = [
            _probe_arm(
                image,
                arm,
                min(grow[cycle], arm.length) if cycle < len(grow) else arm.length,
                range_px,
                not growing,
            )
            for arm in arms
        ]
        brights = [] if growing else [_bright_levels(pl.probes) for pl in placed]
        dark = None if growing else _dark_level([pl.probes for pl in placed], brights)
        for k, pl in enumerate(placed):
            pr = pl.probes
            if dark is None:
                offset, use = pr.centroid, pr.ok
            else:
                offset, found = _integral_offsets(pr, brights[k], dark, arms[k].window)
                use = pr.ok & found
            o = offset[use]
            t = pl.t[use] - o * pl.m[use] / pl.h[use]
            s = pl.s[use] + o / pl.h[use]
            needed = max(MIN_EDGE_POINTS, math.ceil(MIN_INLIER_FRACTION * pl.count))
            a, fit_rms, n_in = _robust_poly(t, s, pr.strength[use], degree, needed)
            arm_inliers[k] = n_in
            if a is None:
                return failed(f"edge {_edge_of(k)}: {n_in} usable points, need {needed}")
            arms[k].a = a
            arm_rms[k] = fit_rms
        if cycle + 1 >= n_grow:
            nxt = np.empty((4, 2))
            for i in range(4):
                met = _meet(arms[2 * i], arms[2 * i + 1])
                if met is None:
                    return failed(f"corner {i}: neighbouring edges are nearly parallel")
                nxt[i], arms[2 * i].t0, arms[2 * i + 1].t0 = met
            corners = nxt
            if not _is_convex(corners, orientation):
                return failed("refined quad is not convex")
    rms, pts = summary()
    for edge in range(4):
        if rms[edge] > MAX_EDGE_RMS_PX:
            return failed(
                f"edge {edge}: points scatter {rms[edge]:.3f} px RMS about the fitted edge"
            )
    for i in range(4):
        shift = float(np.hypot(*(corners[i] - rough[i])))
        if math.isnan(shift) or shift > search_px + SHIFT_SLACK_PX:
            return failed(f"corner {i} moved {shift:.2f} px, more than the search range")
    return RefineResult(corners, True, rms, pts, "ok", "curves")
