"""Quad refinement in numpy: the twin of `crates/cfcore/src/refine/`, same steps, same answers.

Rough corners of a dark-bordered quad are refined from its four border edges: points along each
edge, the profile across the edge locates it (first cycle: centroid of the squared positive
derivative; later cycles: where the profile crosses the midpoint between the quad's pooled dark
level and the point's bright level, which thin blurred borders do not push outward), a weighted
total-least-squares line per edge with one round of outlier removal, neighbouring lines
intersected, two cycles. With a lens model the lines are fitted in undistorted
normalised coordinates (a straight border is curved in the distorted image; a quad with a
corner beyond or close to the model's fold is refined from curved edges in the image by
`curves`), through the one
lens model of `twin.geometry` (as refine/ uses geometry.rs). The constants and the order of
operations follow the Rust module so that corners agree to far below 1e-6 px. The stages sit in
modules as the Rust ones do: image, sampling, profile, fit, curves; outcome holds the result
class and the limits; this module the quad.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from cfvision.core.twin.geometry import CameraModel, f64_array
from cfvision.core.twin.refine.curves import AT_FOLD, MILD, refine_curved
from cfvision.core.twin.refine.fit import (
    MAX_EDGE_RMS_PX,
    MIN_EDGE_POINTS,
    MIN_INLIER_FRACTION,
    _area2,
    _intersect,
    _is_convex,
    _robust_fit,
)
from cfvision.core.twin.refine.image import _check_image, _Image
from cfvision.core.twin.refine.outcome import (
    LATER_SEARCH_PX,
    MAX_SEARCH_PX,
    MIN_SEARCH_PX,
    MIN_SIDE_PX,
    MIN_STRAIGHTENING_DET,
    PASSES,
    SHIFT_SLACK_PX,
    RefineResult,
)
from cfvision.core.twin.refine.profile import (
    _bright_levels,
    _crossings,
    _dark_level,
    _edge_points,
    _probe_edge,
    _Probes,
    _Space,
)

F64 = npt.NDArray[np.float64]


def _lens_from_args(
    camera_matrix: object, dist_coeffs: object, lens_model: object
) -> CameraModel | None:
    if camera_matrix is None:
        if dist_coeffs is not None:
            raise ValueError("dist_coeffs: given without camera_matrix")
        if lens_model is not None:
            raise ValueError("lens_model: given without camera_matrix and dist_coeffs")
        return None
    k = f64_array("camera_matrix", camera_matrix, (3, 3))
    if dist_coeffs is None:
        return CameraModel.from_arrays(k, np.zeros(5))
    return CameraModel.from_arrays(k, dist_coeffs, lens_model)


def refine_quad(
    image: npt.NDArray[np.uint8],
    corners_px: F64,
    camera_matrix: F64 | None = None,
    dist_coeffs: F64 | None = None,
    search_px: float = 2.0,
    curved: bool = False,
    lens_model: str | None = None,
) -> RefineResult:
    """Sub-pixel corners of a dark-bordered quad from rough corners (see `_cfcore.pyi`)."""
    img = _Image(_check_image(image))
    rough = f64_array("corners_px", corners_px, (4, 2)).copy()
    lens = _lens_from_args(camera_matrix, dist_coeffs, lens_model)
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
        return refine_curved(img, rough, search_px, MILD)
    space = _Space(lens)
    if lens is None:
        corners = rough.copy()
    else:
        xd, yd = lens.distorted_norm_of_pixel(rough[:, 0], rough[:, 1])
        corners, valid = space.point_of_pixel(rough, np.stack([xd, yd], -1))
        j00, j01, j10, j11 = lens.distort_jacobian(corners[:, 0], corners[:, 1])
        valid &= j00 * j11 - j01 * j10 >= MIN_STRAIGHTENING_DET
        if not valid.all():
            # Beyond the fold (or close to it, see refine/mod.rs MIN_STRAIGHTENING_DET): no straight
            # edges to fit, curved ones in the image.
            return refine_curved(img, rough, search_px, AT_FOLD)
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
