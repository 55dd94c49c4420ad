"""Twin of refine/profile.rs: probes across the edges, their profiles, levels and crossings."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cfvision.core.twin.geometry import CameraModel
from cfvision.core.twin.refine.fit import MAD_TO_SIGMA, _Points
from cfvision.core.twin.refine.image import _Image

F64 = npt.NDArray[np.float64]

PROFILE_STEP_PX = 0.25


DIFF_STEPS = 2


CORNER_MARGIN_PX = 2.0


MAX_MARGIN_FRACTION = 0.3


SAMPLE_SPACING_PX = 1.0


MIN_SAMPLES = 8


MAX_SAMPLES = 48


MIN_EDGE_GRADIENT = 2.0


MIN_DISTORTION_DET = 1e-3


LEVEL_NEAR_STEPS = 6


LEVEL_FAR_STEPS = 12


NOISE_NEAR_STEPS = 9


DARK_QUANTILE = 0.02


DARK_NOISE_Z = 2.054


MIN_LEVEL_CONTRAST = 8.0


MAX_PROFILE = 160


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
    derivative's strength and centroid (see refine/profile.rs `profile_at`)."""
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
    """The quad's dark level (see refine/profile.rs `dark_level`): a low quantile of the samples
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
    m = (dev.size - 1) // 2  # the lower median, as refine/profile.rs selects it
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
