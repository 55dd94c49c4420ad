"""Quad refinement in numpy: the twin of `crates/cfcore/src/refine.rs`, same steps, same answers.

Rough corners of a dark-bordered quad are refined from its four border edges: points along each
edge, the profile across the edge locates it (first cycle: centroid of the squared positive
derivative; later cycles: where the profile crosses the midpoint between the quad's pooled dark
level and the point's bright level, which thin blurred borders do not push outward), a weighted
total-least-squares line per edge with one round of outlier removal, neighbouring lines
intersected, two cycles. With a lens model the lines are fitted in undistorted
normalised coordinates (a straight border is curved in the distorted image; a quad with a
corner beyond or close to the model's fold is refined from curved edges in the image by
`refine_curves`), through the one
lens model of `twin.geometry` (as refine.rs uses geometry.rs's). The constants and the order of
operations follow the Rust module so that corners agree to far below 1e-6 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cfvision.core.twin.geometry import CameraModel, f64_array

F64 = npt.NDArray[np.float64]

PROFILE_STEP_PX = 0.25
DIFF_STEPS = 2
PASSES = 2
LATER_SEARCH_PX = 1.5
CORNER_MARGIN_PX = 2.0
MAX_MARGIN_FRACTION = 0.3
SAMPLE_SPACING_PX = 1.0
MIN_SAMPLES = 8
MAX_SAMPLES = 48
MIN_INLIER_FRACTION = 0.4
MIN_EDGE_POINTS = 5
OUTLIER_FLOOR_PX = 0.5
OUTLIER_MADS = 3.0
MAD_TO_SIGMA = 1.4826
MAX_EDGE_RMS_PX = 1.0
MIN_EDGE_GRADIENT = 2.0
MIN_SEARCH_PX = 0.5
MAX_SEARCH_PX = 16.0
SHIFT_SLACK_PX = 1.0
MIN_SIDE_PX = 6.0
MIN_LINE_SINE = 0.05
MIN_DISTORTION_DET = 1e-3
MIN_STRAIGHTENING_DET = 0.5
LEVEL_NEAR_STEPS = 6
LEVEL_FAR_STEPS = 12
NOISE_NEAR_STEPS = 9
DARK_QUANTILE = 0.02
DARK_NOISE_Z = 2.054
MIN_LEVEL_CONTRAST = 8.0
MAX_PROFILE = 160


class RefineResult:
    """The outcome of `refine_quad` (same properties as the Rust class)."""

    __slots__ = ("_corners", "_edge_points", "_edge_rms_px", "_method", "_ok", "_reason")

    def __init__(
        self,
        corners: F64,
        ok: bool,
        edge_rms_px: F64,
        edge_points: npt.NDArray[np.int64],
        reason: str,
        method: str = "lines",
    ) -> None:
        self._corners = corners
        self._ok = ok
        self._edge_rms_px = edge_rms_px
        self._edge_points = edge_points
        self._reason = reason
        self._method = method

    @property
    def corners(self) -> F64:
        return self._corners.copy()

    @property
    def ok(self) -> bool:
        return self._ok

    @property
    def edge_rms_px(self) -> F64:
        return self._edge_rms_px.copy()

    @property
    def edge_points(self) -> npt.NDArray[np.int64]:
        return self._edge_points.copy()

    @property
    def method(self) -> str:
        return self._method

    @property
    def reason(self) -> str:
        return self._reason

    def __repr__(self) -> str:
        return (
            f"RefineResult(ok={str(self._ok).lower()}, method={self._method!r}, "
            f"reason={self._reason!r}, "
            f"edge_rms_px={self._edge_rms_px.tolist()})"
        )


def _lens_from_args(camera_matrix: object, dist_coeffs: object) -> CameraModel | None:
    if camera_matrix is None:
        if dist_coeffs is not None:
            raise ValueError("dist_coeffs: given without camera_matrix")
        return None
    k = f64_array("camera_matrix", camera_matrix, (3, 3))
    d = np.zeros(5) if dist_coeffs is None else f64_array("dist_coeffs", dist_coeffs, (None,))
    if len(d) not in (4, 5):
        raise ValueError(
            f"dist_coeffs: expected 4 or 5 coefficients (k1, k2, p1, p2[, k3]), got {len(d)}"
        )
    return CameraModel.from_arrays(k, np.concatenate([d, np.zeros(5 - len(d))]))


class _Image:
    """Bilinear sampling of a borrowed uint8 image (pixel centres at integer coordinates)."""

    def __init__(self, image: npt.NDArray[np.uint8]) -> None:
        self.data = image
        self.h, self.w = image.shape

    def bilinear(self, x: F64, y: F64) -> tuple[F64, npt.NDArray[np.bool_]]:
        valid = (x >= 0.0) & (y >= 0.0) & (x <= self.w - 1) & (y <= self.h - 1)
        xs = np.where(valid, x, 0.0)
        ys = np.where(valid, y, 0.0)
        x0f = np.floor(xs)
        y0f = np.floor(ys)
        fx = xs - x0f
        fy = ys - y0f
        x0 = x0f.astype(np.intp)
        y0 = y0f.astype(np.intp)
        x1 = np.minimum(x0 + 1, self.w - 1)
        y1 = np.minimum(y0 + 1, self.h - 1)
        d = self.data
        a = d[y0, x0].astype(np.float64)
        b = d[y0, x1].astype(np.float64)
        c = d[y1, x0].astype(np.float64)
        e = d[y1, x1].astype(np.float64)
        top = a + fx * (b - a)
        bottom = c + fx * (e - c)
        return top + fy * (bottom - top), valid


@dataclass
class _Points:
    q: F64  # (n, 2) fitting-space points
    weight: F64
    scale: F64


class _Space:
    """Image pixels (no lens) or undistorted normalised coordinates."""

    def __init__(self, lens: CameraModel | None) -> None:
        self.lens = lens

    def pixel_of(self, q: F64) -> F64:
        if self.lens is None:
            return q.copy()
        u, v = self.lens.distort(q[..., 0], q[..., 1])
        return np.stack([u, v], -1)

    def pixel_and_jacobian(self, q: F64) -> tuple[F64, F64]:
        """Pixels (n, 2) of q (n, 2) and the Jacobians d(pixel)/dq (n, 2, 2)."""
        if self.lens is None:
            return q.copy(), np.broadcast_to(np.eye(2), (*q.shape[:-1], 2, 2)).copy()
        u, v, (j00, j01, j10, j11) = self.lens.distort_with_jacobian(q[..., 0], q[..., 1])
        jac = np.empty((*q.shape[:-1], 2, 2))
        jac[..., 0, 0], jac[..., 0, 1], jac[..., 1, 0], jac[..., 1, 1] = j00, j01, j10, j11
        return np.stack([u, v], -1), jac

    def point_of_pixel(self, p: F64, guess: F64) -> tuple[F64, npt.NDArray[np.bool_]]:
        if self.lens is None:
            return p.copy(), np.ones(len(p), dtype=bool)
        x, y, ok = self.lens.undistort_near(
            p[:, 0], p[:, 1], guess[:, 0], guess[:, 1], MIN_DISTORTION_DET
        )
        return np.stack([x, y], -1), ok


@dataclass
class _Probes:
    """The points sampled across one edge: where, which way, and the intensity profiles."""

    q: F64  # (n, 2) fitting-space points on the current edge line
    p: F64  # (n, 2) their pixels
    n_p: F64  # (n, 2) unit pixel normals, dark -> bright
    j: F64  # (n, 2, 2) d(pixel)/dq
    scale: F64  # pixels per fitting-space unit across the edge
    profile: F64  # (n, 2 * reach + 1) samples at s = (k - reach) * PROFILE_STEP_PX
    strength: F64  # sum of squared positive derivatives (the fit weight before scaling)
    centroid: F64  # the derivative-weighted mean offset (first cycle)
    ok: npt.NDArray[np.bool_]  # inside the image, with a strong enough edge
    reach: int


def _reach(range_px: float, final: bool) -> tuple[int, int]:
    """(half, reach): derivative offsets -half..half, profile samples -reach..reach."""
    half = math.ceil(range_px / PROFILE_STEP_PX)
    reach = half + DIFF_STEPS
    if final:
        reach = max(reach, LEVEL_FAR_STEPS)
    return half, reach


def _probe_edge(
    image: _Image, space: _Space, a: F64, b: F64, out: F64, range_px: float, final: bool
) -> tuple[_Probes, int]:
    pa = space.pixel_of(a)
    pb = space.pixel_of(b)
    len_px = float(np.hypot(*(pb - pa)))
    margin_px = min(range_px + CORNER_MARGIN_PX, MAX_MARGIN_FRACTION * len_px)
    t0 = margin_px / len_px
    t1 = 1.0 - t0
    # Rust's f64::round rounds halves away from zero; floor(x + 0.5) does the same for x >= 0.
    wanted = math.floor(max((len_px - 2.0 * margin_px) / SAMPLE_SPACING_PX, 0.0) + 0.5)
    n_samples = min(max(wanted, MIN_SAMPLES), MAX_SAMPLES)
    direction = b - a
    len_w = float(np.hypot(*direction))
    t_w = direction / len_w
    k = np.arange(n_samples, dtype=np.float64)
    t = t0 + (t1 - t0) * (k + 0.5) / n_samples
    q = np.stack([a[0] + t * direction[0], a[1] + t * direction[1]], -1)
    p, j = space.pixel_and_jacobian(q)
    tan_p = np.stack(
        [j[:, 0, 0] * t_w[0] + j[:, 0, 1] * t_w[1], j[:, 1, 0] * t_w[0] + j[:, 1, 1] * t_w[1]], -1
    )
    tan_len = np.hypot(tan_p[:, 0], tan_p[:, 1])
    out_p = np.stack(
        [j[:, 0, 0] * out[0] + j[:, 0, 1] * out[1], j[:, 1, 0] * out[0] + j[:, 1, 1] * out[1]], -1
    )
    n_p = np.stack([-tan_p[:, 1] / tan_len, tan_p[:, 0] / tan_len], -1)
    flip = n_p[:, 0] * out_p[:, 0] + n_p[:, 1] * out_p[:, 1] < 0.0
    n_p[flip] = -n_p[flip]
    scale = np.abs(j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]) / tan_len

    return _sample(image, q, p, n_p, j, scale, range_px, final), n_samples


def _sample(
    image: _Image, q: F64, p: F64, n_p: F64, j: F64, scale: F64, range_px: float, final: bool
) -> _Probes:
    """Profiles across the edge at pixels p (n, 2) along unit normals n_p, with the
    derivative's strength and centroid (see refine.rs `profile_at`)."""
    half, reach = _reach(range_px, final)
    count = 2 * reach + 1
    n = len(p)
    if count > MAX_PROFILE:
        zeros = np.zeros(n)
        prof = np.zeros((n, count))
        none = np.zeros(n, dtype=bool)
        return _Probes(q, p, n_p, j, scale, prof, zeros, zeros, none, reach)
    s_all = (np.arange(count, dtype=np.float64) - float(reach)) * PROFILE_STEP_PX
    xs = p[:, 0:1] + s_all[None, :] * n_p[:, 0:1]
    ys = p[:, 1:2] + s_all[None, :] * n_p[:, 1:2]
    prof, valid = image.bilinear(xs, ys)
    ok = valid.all(axis=1)
    lo = reach - half
    g = (
        prof[:, lo + DIFF_STEPS : lo + DIFF_STEPS + 2 * half + 1]
        - prof[:, lo - DIFF_STEPS : lo - DIFF_STEPS + 2 * half + 1]
    )
    sj = (np.arange(2 * half + 1, dtype=np.float64) - float(half)) * PROFILE_STEP_PX
    pos = g > 0.0
    w = np.where(pos, g * g, 0.0)
    sum_w = w.sum(axis=1)
    sum_ws = (w * sj[None, :]).sum(axis=1)
    peak = np.where(pos, g, 0.0).max(axis=1)
    h2 = 2.0 * DIFF_STEPS * PROFILE_STEP_PX
    ok &= (sum_w > 0.0) & (peak / h2 >= MIN_EDGE_GRADIENT)
    centroid = np.where(ok, sum_ws / np.where(sum_w > 0.0, sum_w, 1.0), 0.0)
    return _Probes(q, p, n_p, j, scale, prof, sum_w, centroid, ok, reach)


def _bright_levels(pr: _Probes) -> F64:
    """Each probe's bright level: the median of its samples LEVEL_NEAR..LEVEL_FAR outside."""
    r = pr.reach
    outside = np.sort(pr.profile[:, r + LEVEL_NEAR_STEPS : r + LEVEL_FAR_STEPS + 1], axis=1)
    return outside[:, (LEVEL_FAR_STEPS - LEVEL_NEAR_STEPS) // 2]


def _dark_level(probes: list[_Probes], brights: list[F64]) -> float | None:
    """The quad's dark level (see refine.rs `dark_level`): a low quantile of the samples
    LEVEL_NEAR..LEVEL_FAR inside every edge, pooled over the quad, moved up by the noise
    that a low quantile of clean black samples sits below their centre."""
    inner = []
    devs = []
    for pr, bright in zip(probes, brights, strict=True):
        r = pr.reach
        inner.append(pr.profile[pr.ok, r - LEVEL_FAR_STEPS : r - LEVEL_NEAR_STEPS + 1].ravel())
        far_out = pr.profile[pr.ok, r + NOISE_NEAR_STEPS : r + LEVEL_FAR_STEPS + 1]
        devs.append(np.abs(far_out - bright[pr.ok][:, None]).ravel())
    values = np.concatenate(inner)
    if values.size == 0:
        return None
    k = math.floor(DARK_QUANTILE * (values.size - 1))
    low = float(np.partition(values, k)[k])
    dev = np.concatenate(devs)
    m = (dev.size - 1) // 2  # the lower median, as refine.rs selects it
    return low + DARK_NOISE_Z * (MAD_TO_SIGMA * float(np.partition(dev, m)[m]))


def _crossings(pr: _Probes, bright: F64, dark: float) -> tuple[F64, npt.NDArray[np.bool_]]:
    """Offsets where each profile rises through the midpoint between the dark level and its
    own bright level, nearest the window centre."""
    r = pr.reach
    level = 0.5 * (dark + bright)
    a = pr.profile[:, :-1]
    b = pr.profile[:, 1:]
    lv = level[:, None]
    rising = (a < lv) & (lv <= b)
    s = (np.arange(2 * r, dtype=np.float64) - float(r)) * PROFILE_STEP_PX
    with np.errstate(divide="ignore", invalid="ignore"):
        x = s[None, :] + (lv - a) / (b - a) * PROFILE_STEP_PX
    dist = np.where(rising, np.abs(x), np.inf)
    best = np.argmin(dist, axis=1)
    rows = np.arange(len(best))
    found = np.isfinite(dist[rows, best]) & (bright - dark >= MIN_LEVEL_CONTRAST)
    return np.where(found, x[rows, best], 0.0), found


def _edge_points(space: _Space, pr: _Probes, offset: F64, use: npt.NDArray[np.bool_]) -> _Points:
    """The edge points found at `offset` along each probe's normal, in the fitting space."""
    q, j, n_p = pr.q, pr.j, pr.n_p
    e_p = np.stack([pr.p[:, 0] + offset * n_p[:, 0], pr.p[:, 1] + offset * n_p[:, 1]], -1)
    # First-order guess q + J^-1 (offset n_p): Newton then needs one or two steps.
    det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
    sx = offset * n_p[:, 0]
    sy = offset * n_p[:, 1]
    guess = np.stack(
        [
            q[:, 0] + (j[:, 1, 1] * sx - j[:, 0, 1] * sy) / det,
            q[:, 1] + (j[:, 0, 0] * sy - j[:, 1, 0] * sx) / det,
        ],
        -1,
    )
    e_q, inv_ok = space.point_of_pixel(e_p[use], guess[use])
    sel_strength = pr.strength[use][inv_ok]
    sel_scale = pr.scale[use][inv_ok]
    return _Points(e_q[inv_ok], sel_strength * sel_scale * sel_scale, sel_scale)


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


def _check_image(image: object) -> npt.NDArray[np.uint8]:
    if not isinstance(image, np.ndarray):
        raise TypeError("image: expected a 2-D uint8 numpy array (H, W)")
    if image.dtype != np.uint8:
        raise TypeError(f"image: expected dtype uint8, got {image.dtype.str}")
    if image.ndim != 2:
        raise ValueError(f"image: expected a 2-D (H, W) grey image, got shape {list(image.shape)}")
    if not image.flags.c_contiguous:
        raise ValueError("image: must be C-contiguous (use numpy.ascontiguousarray)")
    if image.shape[0] < 2 or image.shape[1] < 2:
        raise ValueError(
            f"image: must be at least 2x2 pixels, got {image.shape[0]}x{image.shape[1]}"
        )
    return image


def refine_quad(
    image: npt.NDArray[np.uint8],
    corners_px: F64,
    camera_matrix: F64 | None = None,
    dist_coeffs: F64 | None = None,
    search_px: float = 2.0,
    curved: bool = False,
) -> RefineResult:
    """Sub-pixel corners of a dark-bordered quad from rough corners (see `_cfcore.pyi`)."""
    img = _Image(_check_image(image))
    rough = f64_array("corners_px", corners_px, (4, 2)).copy()
    lens = _lens_from_args(camera_matrix, dist_coeffs)
    if curved and lens is not None:
        raise ValueError(
            "curved: the curved-edge refinement takes no camera_matrix (it fits the image)"
        )
    search_px = float(search_px)
    if not math.isfinite(search_px) or search_px <= 0.0:
        raise ValueError(f"search_px: must be positive and finite, got {search_px}")
    if not MIN_SEARCH_PX <= search_px <= MAX_SEARCH_PX:
        raise ValueError(
            f"search_px: must be in [{MIN_SEARCH_PX}, {MAX_SEARCH_PX}] pixels, got {search_px}"
        )
    nan4 = np.full(4, math.nan)
    zeros = np.zeros(4, dtype=np.int64)

    def failed(reason: str, rms: F64 = nan4, pts: npt.NDArray[np.int64] = zeros) -> RefineResult:
        return RefineResult(rough.copy(), False, rms.copy(), pts.copy(), reason)

    for i in range(4):
        side = float(np.hypot(*(rough[(i + 1) % 4] - rough[i])))
        if side < MIN_SIDE_PX:
            return failed(
                f"bad rough quad: side {i} is {side:.2f} px, shorter than {MIN_SIDE_PX:g} px"
            )
    if curved:
        from cfvision.core.twin.refine_curves import refine_curved

        return refine_curved(img, rough, search_px)
    space = _Space(lens)
    if lens is None:
        corners = rough.copy()
    else:
        xd, yd = lens.distorted_norm_of_pixel(rough[:, 0], rough[:, 1])
        corners, valid = space.point_of_pixel(rough, np.stack([xd, yd], -1))
        j00, j01, j10, j11 = lens.distort_jacobian(corners[:, 0], corners[:, 1])
        valid &= j00 * j11 - j01 * j10 >= MIN_STRAIGHTENING_DET
        if not valid.all():
            # Beyond the fold (or close to it, see refine.rs MIN_STRAIGHTENING_DET): no straight
            # edges to fit, curved ones in the image. (Imported here: refine_curves builds on
            # this module.)
            from cfvision.core.twin.refine_curves import refine_curved

            return refine_curved(img, rough, search_px)
    orientation = math.copysign(1.0, _area2(corners)) if _area2(corners) != 0.0 else 0.0
    if orientation == 0.0 or not _is_convex(corners, orientation):
        return failed("bad rough quad: the rough corners do not form a convex quad")

    rms = nan4.copy()
    inliers = zeros.copy()
    for pass_ in range(PASSES):
        range_px = search_px if pass_ == 0 else min(LATER_SEARCH_PX, search_px)
        final = pass_ > 0
        probes: list[_Probes] = []
        counts: list[int] = []
        for edge in range(4):
            a = corners[edge]
            b = corners[(edge + 1) % 4]
            d = b - a
            length = float(np.hypot(*d))
            out = np.array([orientation * d[1] / length, -orientation * d[0] / length])
            pr, n_samples = _probe_edge(img, space, a, b, out, range_px, final)
            probes.append(pr)
            counts.append(n_samples)
        brights = [_bright_levels(pr) for pr in probes] if final else []
        dark = _dark_level(probes, brights) if final else None
        lines: list[tuple[F64, float]] = []
        for edge in range(4):
            pr, n_samples = probes[edge], counts[edge]
            if dark is None:
                offset, use = pr.centroid, pr.ok
            else:
                offset, found = _crossings(pr, brights[edge], dark)
                use = pr.ok & found
            pts = _edge_points(space, pr, offset, use)
            needed = max(MIN_EDGE_POINTS, math.ceil(MIN_INLIER_FRACTION * n_samples))
            line, edge_rms, n_in = _robust_fit(pts, needed)
            if line is None:
                inliers[edge] = n_in
                return failed(f"edge {edge}: {n_in} usable points, need {needed}", rms, inliers)
            lines.append(line)
            rms[edge] = edge_rms
            inliers[edge] = n_in
        nxt = np.empty((4, 2))
        for i in range(4):
            c = _intersect(lines[(i + 3) % 4], lines[i])
            if c is None:
                return failed(f"corner {i}: neighbouring edges are nearly parallel", rms, inliers)
            nxt[i] = c
        if not _is_convex(nxt, orientation):
            return failed("refined quad is not convex", rms, inliers)
        corners = nxt
    for edge in range(4):
        if rms[edge] > MAX_EDGE_RMS_PX:
            return failed(
                f"edge {edge}: points scatter {rms[edge]:.3f} px RMS about the fitted edge",
                rms,
                inliers,
            )
    out_px = space.pixel_of(corners)
    for i in range(4):
        shift = float(np.hypot(*(out_px[i] - rough[i])))
        if math.isnan(shift) or shift > search_px + SHIFT_SLACK_PX:
            return failed(
                f"corner {i} moved {shift:.2f} px, more than the search range", rms, inliers
            )
    return RefineResult(out_px, True, rms, inliers, "ok")
