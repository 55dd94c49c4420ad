"""Reading a marker's code from refined corners.

OpenCV decodes its candidates from its own rough corners; on small markers (about 20 px, 2.5 px
per module) those corners are off by most of a pixel and, with error correction off, the code
read is often wrong by a bit or two, so the marker is rejected. With the sub-pixel corners from
the edge refinement the module centres are known much better: this module samples each module
near its centre and looks the code up exactly (no bit corrected), which recovers such markers
without risking false ids.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.core import load_backend

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
Sampler = Callable[[U8, F64, F64], F64 | None]
"""`sample_quad` of a core backend: (image, corners (4, 2), unit-square points (N, 2)) -> (N,)
grey levels, or None when a point leaves the image."""


def _sampler(sample: Sampler | None) -> Sampler:
    if sample is not None:
        return sample
    fn: Sampler = load_backend("rust").sample_quad
    return fn


# Each module is read at 3x3 points spread over its central part (fraction of a module).
SAMPLE_SPREAD = 0.15
# The white reference is read this far (modules) outside the black border.
WHITE_RING_MODULES = 0.5
# Border modules (the black ring) may be this fraction misread and the candidate still count.
MAX_BORDER_ERROR_FRACTION = 0.1
# Weight of the neighbourhood mean in each module's threshold (the rest: the global one).
LOCAL_WEIGHT = 0.5
# Black and white references must differ by at least this many grey levels.
MIN_CONTRAST = 12.0
# `lighter_around` looks this far (modules) outside each edge: a quiet zone that narrow still
# counts.
QUIET_CHECK_MODULES = 0.5

_OFFSETS = np.array([-SAMPLE_SPREAD, 0.0, SAMPLE_SPREAD])


def _median(v: F64) -> float:
    """np.median of a 1-D array, without its per-call overhead (the checks run per candidate)."""
    n = v.size
    k = n // 2
    if n % 2:
        return float(np.partition(v, k)[k])
    part = np.partition(v, (k - 1, k))
    return 0.5 * float(part[k - 1] + part[k])


def _median_rows(a: F64) -> F64:
    """np.median(a, axis=1) of a 2-D array, as one sort (np.median's checks and partition cost
    more than the sort on the few short rows these checks read)."""
    n = a.shape[1]
    s = np.sort(a, axis=1)
    k = n // 2
    if n % 2:
        out: F64 = s[:, k]
        return out
    mid: F64 = 0.5 * (s[:, k - 1] + s[:, k])
    return mid


@lru_cache(maxsize=8)
def _code_grid(m: int) -> F64:
    """Unit-square sample points of `read_code` for m modules across: 3x3 points around each
    module centre (row-major), then a ring WHITE_RING_MODULES outside the border."""
    centres = (np.arange(m) + 0.5) / m
    gu, gv = np.meshgrid(centres, centres)  # gv: row, gu: column
    ou, ov = np.meshgrid(_OFFSETS / m, _OFFSETS / m)
    su = (gu[:, :, None] + ou.ravel()[None, None, :]).ravel()
    sv = (gv[:, :, None] + ov.ravel()[None, None, :]).ravel()
    ring = np.linspace(0.0, 1.0, 4 * m, endpoint=False)
    out = WHITE_RING_MODULES / m
    wu = np.concatenate([ring, np.full_like(ring, 1 + out), 1 - ring, np.full_like(ring, -out)])
    wv = np.concatenate([np.full_like(ring, -out), ring, np.full_like(ring, 1 + out), 1 - ring])
    uv = np.ascontiguousarray(np.column_stack([np.concatenate([su, wu]), np.concatenate([sv, wv])]))
    uv.setflags(write=False)
    return uv


def read_code(
    image: U8,
    corners_px: F64,
    dictionary: cv2.aruco.Dictionary,
    correction_rate: float = 0.0,
    sample: Sampler | None = None,
) -> tuple[int, F64] | None:
    """(id, corners rotated into OpenCV's order) if the quad's modules spell a code of
    `dictionary` exactly, else None. corners_px: (4, 2) in any rotation, clockwise in the image
    (as OpenCV orders candidates). correction_rate: as OpenCV's errorCorrectionRate (0:
    exact codes only). sample: a core's `sample_quad` (default: the Rust core's)."""
    m = int(dictionary.markerSize) + 2
    values = _sampler(sample)(image, corners_px, _code_grid(m))
    if values is None:
        return None
    modules = values[: m * m * 9].reshape(m, m, 9).mean(axis=2)
    white = _median(values[m * m * 9 :])
    border = np.concatenate([modules[0, :], modules[-1, :], modules[1:-1, 0], modules[1:-1, -1]])
    black = _median(border)
    if white - black < MIN_CONTRAST:
        return None
    threshold = 0.5 * (white + black)
    if np.count_nonzero(border > threshold) > MAX_BORDER_ERROR_FRACTION * border.size:
        return None
    # Blur spreads a module into its neighbours: an isolated white module among black ones
    # reads darker than the global mid-level, an isolated black one brighter. Each code module
    # is compared with the mean of the global threshold and its 8 neighbours' mean instead
    # (all inside the grid: the code is ringed by the border).
    box = sum(modules[dy : dy + m - 2, dx : dx + m - 2] for dy in range(3) for dx in range(3))
    code = modules[1:-1, 1:-1]
    local = LOCAL_WEIGHT * (box - code) / 8.0 + (1.0 - LOCAL_WEIGHT) * threshold
    bits = (code > local).astype(np.uint8)
    found, idx, rotation = dictionary.identify(bits, correction_rate)
    if not found:
        return None
    # identify() reports how many quarter turns the sampled code is from the stored one; the
    # corners turn back by as many steps (checked against OpenCV's order in the tests).
    ordered = np.roll(corners_px, int(rotation), axis=0)
    return int(idx), ordered


@lru_cache(maxsize=8)
def _centre_grid(m: int) -> F64:
    """Unit-square centres of the m x m modules, row-major."""
    c = (np.arange(m) + 0.5) / m
    gu, gv = np.meshgrid(c, c)
    grid = np.ascontiguousarray(np.column_stack([gu.ravel(), gv.ravel()]))
    grid.setflags(write=False)
    return grid


def may_hold_code(image: U8, corners_px: F64, modules: int, sample: Sampler | None = None) -> bool:
    """Whether some code module inside the quad is brighter than its border by MIN_CONTRAST,
    read at the module centres: a quad that is dark all over (a chessboard square, a shadow)
    holds no code however well it is refined, so it is not refined to be read. False if the
    samples leave the image."""
    values = _sampler(sample)(image, corners_px, _centre_grid(modules))
    if values is None:
        return False
    grid = values.reshape(modules, modules)
    border = np.concatenate([grid[0, :], grid[-1, :], grid[1:-1, 0], grid[1:-1, -1]])
    return float(grid[1:-1, 1:-1].max()) - _median(border) >= MIN_CONTRAST


@lru_cache(maxsize=8)
def _contrast_grid(modules: int, outside: float) -> npt.NDArray[np.float64]:
    """Unit-square sample points of `edge_contrasts`: per edge, a row of points `outside`
    modules outside (the quiet zone) and a row half a module inside (the black border)."""
    out_d = outside / modules
    in_d = 0.5 / modules
    along = np.linspace(1.5 / modules, 1.0 - 1.5 / modules, 3 * modules)
    one = np.ones_like(along)
    rows = [
        (along, -out_d * one),
        (1 + out_d * one, along),
        (1 - along, 1 + out_d * one),
        (-out_d * one, 1 - along),
        (along, in_d * one),
        (1 - in_d * one, along),
        (1 - along, 1 - in_d * one),
        (in_d * one, 1 - along),
    ]
    grid = np.ascontiguousarray(np.concatenate([np.column_stack(r) for r in rows]))
    grid.setflags(write=False)
    return grid


def edge_contrasts(
    image: U8,
    corners_px: F64,
    modules: int,
    sample: Sampler | None = None,
    outside: float = 1.0,
) -> F64 | None:
    """(4,) contrast of each border edge (edge i from corner i to i + 1): the median over the
    edge of the grey level `outside` modules outside minus half a module inside. An occluder
    or a shadow over the quiet zone next to one edge lowers that edge's contrast; None if the
    samples leave the image."""
    values = _sampler(sample)(image, corners_px, _contrast_grid(modules, outside))
    if values is None:
        return None
    rows = _median_rows(values.reshape(8, -1))
    result: F64 = rows[:4] - rows[4:]
    return result


def lighter_around(image: U8, corners_px: F64, modules: int, sample: Sampler | None = None) -> bool:
    """Whether some edge of the quad has a lighter surround than its border (half a module
    out against half a module in). A marker's black border lies on a lighter quiet zone; a
    light square between dark ones (a chessboard's, a window pane's) is the reverse on every
    edge and is no marker however it is refined. True when the samples leave the image (not
    known here)."""
    contrast = edge_contrasts(image, corners_px, modules, sample, QUIET_CHECK_MODULES)
    return contrast is None or float(contrast.max()) > 0.0


# The border-width check samples each edge's depth profile over this many modules inward, at
# this many points per module.
WIDTH_PROFILE_MODULES = 2.0
WIDTH_STEPS_PER_MODULE = 12


@lru_cache(maxsize=64)
def _width_grid(n: int, bits_key: bytes) -> tuple[F64, tuple[int, ...]]:
    """Unit-square sample points of `border_widths`: for each edge and each code module next
    to it that is white, a profile from the edge inward (WIDTH_PROFILE_MODULES deep); and the
    number of such profiles per edge."""
    bits = np.frombuffer(bits_key, dtype=np.uint8).reshape(n, n)
    m = n + 2
    depth = (
        np.linspace(
            0.0, WIDTH_PROFILE_MODULES, round(WIDTH_PROFILE_MODULES * WIDTH_STEPS_PER_MODULE) + 1
        )
        / m
    )
    # Edge i runs from corner i to i + 1 (clockwise from top-left): the code modules along it,
    # in the direction of travel.
    rows = (bits[0, :], bits[:, -1], bits[-1, ::-1], bits[::-1, 0])
    pts: list[F64] = []
    counts = []
    for edge, row in enumerate(rows):
        k = 0
        for j, bit in enumerate(row):
            if not bit:
                continue
            a = np.full_like(depth, (j + 1.5) / m)
            b = depth
            u, v = [(a, b), (1 - b, a), (1 - a, 1 - b), (b, 1 - a)][edge]
            pts.append(np.column_stack([u, v]))
            k += 1
        counts.append(k)
    grid = np.ascontiguousarray(np.concatenate(pts) if pts else np.zeros((0, 2)))
    grid.setflags(write=False)
    return grid, tuple(counts)


def border_widths(
    image: U8,
    corners_px: F64,
    dictionary: cv2.aruco.Dictionary,
    marker_id: int,
    sample: Sampler | None = None,
) -> F64 | None:
    """(4,) width of the black border along each edge, in modules (1 for a whole border), from
    the code modules next to it that are white: where the profile from the edge inward rises
    through the midpoint between the border's black and that module's white. NaN for an edge
    with no white module next to it; None if the samples leave the image. An occluder over the
    edge leaves a narrower border; glare or a shadow over the quiet zone does not."""
    n = int(dictionary.markerSize)
    bits = cv2.aruco.Dictionary.getBitsFromByteList(
        dictionary.bytesList[marker_id : marker_id + 1], n
    ).astype(np.uint8)
    grid, counts = _width_grid(n, bits.tobytes())
    if not grid.shape[0]:
        return None
    values = _sampler(sample)(image, corners_px, grid)
    if values is None:
        return None
    steps = WIDTH_STEPS_PER_MODULE
    profiles = values.reshape(-1, round(WIDTH_PROFILE_MODULES * steps) + 1)
    # Per profile: the border's black and the module's white, the midpoint between them and
    # the first sample past a quarter module that rises above it (linear interpolation with
    # the sample before); a profile without contrast or without a crossing gives NaN.
    black = _median_rows(profiles[:, steps // 4 : 3 * steps // 4 + 1])
    white = _median_rows(profiles[:, 5 * steps // 4 : 7 * steps // 4 + 1])
    mid = 0.5 * (black + white)
    tail = profiles[:, steps // 4 :]
    above = tail > mid[:, None]
    first = np.argmax(above, axis=1) + steps // 4
    rows = np.arange(len(profiles))
    lo, hi = profiles[rows, first - 1], profiles[rows, first]
    with np.errstate(divide="ignore", invalid="ignore"):
        widths = (first - 1 + (mid - lo) / (hi - lo)) / steps
    widths[(white - black < MIN_CONTRAST) | ~above.any(axis=1)] = np.nan
    out = np.full(4, np.nan)
    start = 0
    for edge, k in enumerate(counts):
        edge_widths = widths[start : start + k]
        edge_widths = edge_widths[~np.isnan(edge_widths)]
        start += k
        if edge_widths.size:
            out[edge] = _median(edge_widths)
    return out
