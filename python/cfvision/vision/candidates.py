"""The candidate stage: OpenCV's `ArucoDetector` on a (decimated) frame or a region of it, one
adaptive-threshold window set and contour-length bound per cached detector, its quads returned
in full-frame pixels, decoded or not (undecoded ones are read again after refinement)."""

from __future__ import annotations

import itertools
import math
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.vision.quads import areas2

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

# minDistanceToBorder: a marker cut by the image border has a wrong corner (its edge ends at
# the border, not at the corner).
MIN_DISTANCE_TO_BORDER_PX = 3
# The smallest marker a full search looks at: this many pixels per module (a code finer than
# that has no bits left to read). OpenCV's own default (3 % of the image's longer side) is
# 4.8 px at 640 px and 38 px at 5000 px: the bound is kept where it is larger.
MIN_MODULE_PX = 1.25
OPENCV_MIN_PERIMETER_RATE = 0.03
# While tracking, candidates smaller than this fraction of the tracked marker's side are not
# the marker (it changes by a few percent between frames).
TRACK_MIN_SIDE_FRACTION = 0.5
# The contour-length rate is rounded down to this step (a detector is cached per step) and
# kept below OpenCV's largest (maxMarkerPerimeterRate, 4).
PERIMETER_RATE_STEP = 0.05
MAX_PERIMETER_RATE = 3.5
# Undecoded quads are returned with sides of at least this (pixels).
MIN_REREAD_SIDE_PX = 10.0


class CandidateFinder:
    """OpenCV's candidates of one dictionary, with error correction at `error_correction_rate`
    (OpenCV's errorCorrectionRate); a detector per window set and contour bound, cached."""

    def __init__(self, dictionary: cv2.aruco.Dictionary, error_correction_rate: float) -> None:
        self.dictionary = dictionary
        self.error_correction_rate = float(error_correction_rate)
        self._detectors: dict[tuple[float, ...], cv2.aruco.ArucoDetector] = {}

    def detector(self, windows: tuple[int, ...], perimeter_rate: float) -> cv2.aruco.ArucoDetector:
        key = (*sorted(set(windows)), perimeter_rate)
        det = self._detectors.get(key)
        if det is None:
            wins = key[:-1]
            p = cv2.aruco.DetectorParameters()
            p.minMarkerPerimeterRate = perimeter_rate
            # OpenCV sweeps min..max by step: the windows asked for, no others.
            p.adaptiveThreshWinSizeMin = int(wins[0])
            p.adaptiveThreshWinSizeMax = int(wins[-1])
            steps = {int(b - a) for a, b in itertools.pairwise(wins)}
            if len(steps) > 1:
                raise ValueError(f"threshold windows {wins} are not evenly spaced")
            p.adaptiveThreshWinSizeStep = steps.pop() if steps else 10
            p.errorCorrectionRate = self.error_correction_rate
            p.minDistanceToBorder = MIN_DISTANCE_TO_BORDER_PX
            p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
            det = cv2.aruco.ArucoDetector(self.dictionary, p)
            self._detectors[key] = det
        return det

    def find(
        self,
        gray: U8,
        x0: int,
        y0: int,
        x1: int,
        y1: int,
        d: int,
        windows: tuple[int, ...],
        min_side_px: float,
        target_id: int | None = None,
        reread: bool = True,
        also_ids: frozenset[int] = frozenset(),
    ) -> list[tuple[int | None, F64]]:
        """(id, rough corners in full-frame pixels) found in gray[y0:y1, x0:x1] decimated by
        d; id None for a quad OpenCV could not decode (read again after refinement).
        min_side_px: the smallest marker side wanted, in pixels of the searched image. With
        target_id, only that id is returned, and no undecoded quads once it is found; reread:
        return undecoded quads (big enough to read) at all; also_ids: with target_id, ids
        returned as well (the other markers of a map)."""
        region = gray[y0:y1, x0:x1]
        if d > 1:
            h, w = region.shape
            if h // d < 16 or w // d < 16:
                return []
            region = np.asarray(
                cv2.resize(region, (w // d, h // d), interpolation=cv2.INTER_AREA), dtype=np.uint8
            )
        # OpenCV drops contours shorter than a rate of the searched image's longer side before
        # approximating and reading them (most of its work on the small ones: a marker's own
        # code cells, texture): from the smallest side wanted, rounded down to a cached step.
        h_s, w_s = region.shape
        rate = 4.0 * min_side_px / max(h_s, w_s)
        rate = min(MAX_PERIMETER_RATE, math.floor(rate / PERIMETER_RATE_STEP) * PERIMETER_RATE_STEP)
        rate = max(rate, OPENCV_MIN_PERIMETER_RATE)
        corners, ids, rejected = self.detector(windows, rate).detectMarkers(region)
        out: list[tuple[int | None, F64]] = []
        got_target = False
        ids_flat = [] if ids is None else [int(i) for i in np.asarray(ids).ravel()]
        for q, mid in zip(to_frame(corners, d, x0, y0), ids_flat, strict=True):
            if target_id is not None and mid != target_id and mid not in also_ids:
                continue
            got_target = got_target or mid == target_id
            out.append((mid, q))
        if got_target or not reread:
            return out
        # Quads OpenCV found but could not decode: the small and blurred markers are among them.
        quads = to_frame(rejected, d, x0, y0)
        big = areas2(quads) > (MIN_REREAD_SIDE_PX**2) * 2
        out.extend((None, q) for q in quads[big])
        return out


def to_frame(cs: Any, d: int, x0: int, y0: int) -> F64:
    """(N, 4, 2) full-frame pixels, clockwise in the image (y down) as OpenCV orders its
    markers, of OpenCV's N quads found in a region at (x0, y0) decimated by d."""
    pts = np.asarray(cs, dtype=np.float64).reshape(-1, 4, 2)
    if not len(pts):
        return pts
    if d > 1:
        # Pixel centres: decimated pixel j covers full pixels [j d, (j + 1) d).
        pts = (pts + 0.5) * d - 0.5
    pts = pts + np.array([x0, y0], dtype=np.float64)
    flip = areas2(pts) < 0
    if flip.any():
        pts[flip] = pts[flip][:, [0, 3, 2, 1]]
    return pts
