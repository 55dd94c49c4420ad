"""Marker detection: OpenCV candidates on a decimated frame or a tracking region, sub-pixel
corners from the core's quad refinement at full resolution, and pose from IPPE with the
two-fold planar ambiguity resolved over time.

Per frame (no full-frame undistort, no copy of a C-contiguous frame):

1. candidates from `cv2.aruco.ArucoDetector` (`candidates.CandidateFinder`: one
   adaptive-threshold window per pass, the dictionary's safe error correction, contours below
   the smallest wanted marker skipped) on a region around the predicted marker while tracking
   (a view of the frame), else on the whole frame in two passes, decimated by a factor chosen
   from the image size; quads OpenCV could not decode are read again after refinement
   (those dark all over, or lighter than their surround on every edge, are not refined);
2. `refine_quad` of the chosen backend at full resolution, fitting the border edges in
   undistorted coordinates when a calibration is given (a marker with a corner beyond or close
   to the calibration's fold gets corners from curved edges in the image); candidates
   whose refinement fails (edge cut by the image border, occluded, not straight) are dropped
   unless asked otherwise;
3. with a calibration: `solve_square_pose` (both IPPE solutions) and `select_pose`: when the
   two solutions' reprojection errors are close, the one nearest the previous (or a given
   predicted) rotation wins and the detection is flagged ambiguous.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass, replace
from types import ModuleType
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.core import load_backend
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.candidates import (
    MIN_MODULE_PX,
    TRACK_MIN_SIDE_FRACTION,
    CandidateFinder,
)
from cfvision.vision.decode import (
    Sampler,
    border_widths,
    edge_contrasts,
    lighter_around,
    may_hold_code,
    read_code,
)
from cfvision.vision.detections import Detection, DetectionQuality, MarkerPose
from cfvision.vision.dictionaries import (
    aruco_dictionary,
    safe_correction_bits,
    safe_error_correction_rate,
)
from cfvision.vision.quads import QuadSet, area2, centre, inside, mean_side, sides

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

# The smallest marker side (pixels, in the searched image) OpenCV decodes reliably: about
# 2.5 px per module for a 6x6 code with its border.
MIN_SEARCH_SIDE_PX = 20.0
# Largest automatic decimation factor.
MAX_DECIMATION = 4
# Tracking region: the predicted marker's bounding box grown by this fraction of its side on
# every side (and at least ROI_MIN_MARGIN_PX), so motion between frames stays inside.
ROI_MARGIN_FRACTION = 0.6
ROI_MIN_MARGIN_PX = 12
# A track older than this many frames is not used to predict a region.
MAX_TRACK_AGE_FRAMES = 3
# OpenCV's corners (no refinement) are off by about 0.75 px at full resolution and by about
# the decimation factor on a decimated frame: the refinement searches that far, plus margin.
REFINE_SEARCH_BASE_PX = 1.5
DEFAULT_AMBIGUITY_RATIO = 0.6
# OpenCV's adaptive-threshold window (pixels of the searched image) while tracking: about one
# module of the tracked marker, between these.
FULL_SEARCH_WINDOW_PX = 7
MAX_WINDOW_PX = 23
# A full search runs OpenCV's candidate stage in passes, each (extra decimation, threshold
# windows): one window misses what another finds (a marker set in a checkerboard or a tag
# array, a tiny one, need a 3 px window to split it from its neighbours; blurred ones a 7 px
# one), as OpenCV's own default sweeps 3, 13 and 23 px. Separate passes, not one sweep: the
# first pass's candidate of a marker wins, and OpenCV's merged candidates of a 16 px marker
# refine worse. With a target id, the passes stop at the first that finds it. (A coarse pass
# on a 2x decimated frame found nothing more on the development set of real photos.)
FULL_SEARCH_PASSES: tuple[tuple[int, tuple[int, ...]], ...] = ((1, (7,)), (1, (3,)))
# A full search decimates the frame to at most this many pixels first (a 12-Mpixel photo
# is not searched at full resolution).
FULL_SEARCH_MAX_PIXELS = 1.3e6
# Every border edge must have at least this fraction of the strongest edge's contrast: an
# occluder next to an edge (or a marker seen past its quiet zone) lowers it, and the edge found
# there is the occluder's, not the marker's. Glare and shading on real markers leave an edge at
# a third of another's; an occluder flush with an edge leaves none.
MIN_EDGE_CONTRAST_RATIO = 0.6
# An edge below that ratio is kept when the black border behind it is a module wide within
# this (modules); an occluder over 2 px of a 6.5 px module leaves 0.7.
MAX_BORDER_WIDTH_ERROR_MODULES = 0.2
# ... or when its contrast reaches the ratio this close outside the edge (modules): a quiet
# zone that narrow still lets the edge be fitted.
NEAR_QUIET_MODULES = 0.5
# The refinement searches the rough corners' error: REFINE_SEARCH_BASE_PX plus the decimation,
# plus this fraction of the marker's side (OpenCV's corners on a large, defocused marker are
# off by a few percent of the side: its contour follows the blurred threshold).
REFINE_SEARCH_SIDE_FRACTION = 0.04
MAX_REFINE_SEARCH_PX = 16.0
# Without a calibration, a marker with every side at least this long (two full arms of the
# curved-edge refinement, refine/curves.rs ARM_PX) is refined from curved edges: on the
# thesis lens their corners are better than straight lines' from 0.2 m to 1 m, worse on
# smaller markers (too short arms), where the edges' curvature matters less.
CURVES_MIN_SIDE_PX = 48.0
# Without a calibration, an OpenCV-decoded marker whose refinement fails is still reported
# (OpenCV's SUBPIX corners, refined=False) in a dictionary that can safely correct this many
# bits (dictionaries.safe_correction_bits: 36h11 and the 6x6 ones).
MIN_BITS_FOR_UNREFINED = 2
# Undecoded OpenCV candidates read again after refinement: at most this many per search, each
# with sides of at least MIN_REREAD_SIDE_PX.
MAX_REREAD = 8


@dataclass
class _Track:
    id: int
    corners: F64
    velocity_px: F64
    rotation: F64 | None
    frame: int


Found = tuple[int | None, F64, int, tuple[int, int, int, int] | None, int | None]
"""(id or None, rough corners, decimation, tracking region, track key or None)."""


def _odd(n: float) -> int:
    k = max(3, round(n))
    return k if k % 2 == 1 else k + 1


class MarkerDetector:
    """Detects markers of one dictionary in gray frames; see the module docstring.

    dictionary: any OpenCV predefined dictionary name. marker_length_m: the black square's
    side. camera: calibration for lens-aware refinement and pose (None: corners only).
    backend: "rust" or "python" (refinement and pose). target_id: report only this id (and
    track only it). also_ids: with target_id, these ids too (the other markers of a map, each
    tracked on its own; a full search still stops at the pass that finds the target; their
    poses assume marker_length_m, their corners are what a map's user takes).
    decimation: a factor >= 1, or "auto" (a full search: from the image size, and from
    min_marker_px for a full search of a frame up to FULL_SEARCH_MAX_PIXELS with a
    target id; tracking: from the tracked marker's size). min_marker_px: the smallest marker side
    a full search must find. tracking: search a region around the predicted marker first.
    error_correction_rate: OpenCV's bit-error correction; None (default): the dictionary's
    safe rate (`dictionaries.safe_correction_bits`: 2 bits on 36h11 and the 6x6 dictionaries,
    none on the 4x4 and 5x5 ones); 0: exact codes only.
    ambiguity_ratio: IPPE error ratio above which the two solutions count as ambiguous.
    keep_unrefined: also report candidates whose refinement failed (with OpenCV's corners);
    without a calibration this is the default for dictionaries of far-apart codes
    (MIN_BITS_FOR_UNREFINED).
    reread_rejected: read the code of quads OpenCV could not decode again from the refined
    corners (exact codes only): this finds small, blurred markers OpenCV misreads.
    threshold_window_px: OpenCV's adaptive-threshold window, one for every search (default:
    FULL_SEARCH_PASSES for a full search, from the tracked marker's size while tracking).

    Several markers of one id in a frame are separate detections, each tracked on its own.
    """

    def __init__(
        self,
        dictionary: str = "ARUCO_MIP_36h12",
        marker_length_m: float = 0.2,
        camera: CameraCalibration | None = None,
        backend: str = "rust",
        *,
        target_id: int | None = None,
        also_ids: Collection[int] = (),
        decimation: int | str = "auto",
        min_marker_px: float = MIN_SEARCH_SIDE_PX,
        tracking: bool = True,
        error_correction_rate: float | None = None,
        ambiguity_ratio: float = DEFAULT_AMBIGUITY_RATIO,
        keep_unrefined: bool = False,
        reread_rejected: bool = True,
        threshold_window_px: int | None = None,
    ) -> None:
        self._dictionary = aruco_dictionary(dictionary)
        self.dictionary_name = dictionary
        if not (isinstance(marker_length_m, int | float) and math.isfinite(marker_length_m)):
            raise ValueError(f"marker_length_m: must be a finite number, got {marker_length_m!r}")
        if marker_length_m <= 0:
            raise ValueError(f"marker_length_m: must be positive, got {marker_length_m}")
        self.marker_length_m = float(marker_length_m)
        if camera is not None and not isinstance(camera, CameraCalibration):
            raise TypeError(
                f"camera: expected a CameraCalibration or None, got {type(camera).__name__}"
            )
        self.camera = camera
        self.backend_name = backend
        self._core: ModuleType = load_backend(backend)
        self._sample: Sampler = self._core.sample_quad
        n_ids = int(self._dictionary.bytesList.shape[0])
        if target_id is not None and not (
            isinstance(target_id, int)
            and not isinstance(target_id, bool)
            and 0 <= target_id < n_ids
        ):
            raise ValueError(
                f"target_id: must be an id in [0, {n_ids}) of {dictionary}, got {target_id!r}"
            )
        self.target_id = target_id
        bad = [
            i
            for i in also_ids
            if not (isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n_ids)
        ]
        if bad:
            raise ValueError(f"also_ids: must be ids in [0, {n_ids}) of {dictionary}, got {bad!r}")
        self.also_ids = frozenset(also_ids) - {target_id}
        if decimation != "auto" and not (
            isinstance(decimation, int) and not isinstance(decimation, bool) and decimation >= 1
        ):
            raise ValueError(f"decimation: must be 'auto' or an integer >= 1, got {decimation!r}")
        self.decimation = decimation
        if not (math.isfinite(min_marker_px) and min_marker_px >= 8):
            raise ValueError(f"min_marker_px: must be at least 8 pixels, got {min_marker_px}")
        self.min_marker_px = float(min_marker_px)
        self.tracking = bool(tracking)
        # Search the whole frame when the tracks found other markers but not the target (a
        # route switching targets relies on it; off: a frame whose tracks found any marker
        # is not searched again).
        self.search_without_target = False
        if error_correction_rate is None:
            error_correction_rate = safe_error_correction_rate(dictionary)
        if not (
            isinstance(error_correction_rate, int | float) and 0.0 <= error_correction_rate <= 1.0
        ):
            raise ValueError(
                f"error_correction_rate: must be None or in [0, 1], got {error_correction_rate!r}"
            )
        if not 0.0 <= ambiguity_ratio <= 1.0:
            raise ValueError(f"ambiguity_ratio: must be in [0, 1], got {ambiguity_ratio}")
        self.ambiguity_ratio = float(ambiguity_ratio)
        self.keep_unrefined = bool(keep_unrefined)
        self.reread_rejected = bool(reread_rejected)
        self._error_correction_rate = float(error_correction_rate)
        self._safe_bits = safe_correction_bits(dictionary)
        self._window = threshold_window_px
        self._min_code_side_px = MIN_MODULE_PX * (self._dictionary.markerSize + 2)
        self._finder = CandidateFinder(self._dictionary, self._error_correction_rate)
        self._tracks: dict[int, _Track] = {}
        self._next_track = 0
        self._frame = 0
        if camera is not None:
            self._K = np.ascontiguousarray(camera.camera_matrix, dtype=np.float64)
            self._D = np.ascontiguousarray(camera.dist_coeffs, dtype=np.float64)
            self._lens_model = camera.model

    def _window_for(self, side_px: float) -> int:
        if self._window is not None:
            return _odd(self._window)
        # About one module of the code (and no less than the full search's window, which
        # copes with blur and low contrast).
        modules = self._dictionary.markerSize + 2
        return min(max(_odd(1.2 * side_px / modules), FULL_SEARCH_WINDOW_PX), MAX_WINDOW_PX)

    def _decimation_for(self, side_px: float) -> int:
        if self.decimation != "auto":
            return int(self.decimation)
        return int(max(1, min(MAX_DECIMATION, math.floor(side_px / MIN_SEARCH_SIDE_PX / 1.25))))

    def _full_decimation(self, h: int, w: int) -> int:
        """The base decimation of a full search: from the image size (at most
        FULL_SEARCH_MAX_PIXELS searched), and for a target in a frame of that size from the
        smallest marker it must find."""
        if self.decimation != "auto":
            return int(self.decimation)
        by_size = max(1, math.ceil(math.sqrt(h * w / FULL_SEARCH_MAX_PIXELS) - 1e-9))
        if self.target_id is not None and by_size == 1:
            return self._decimation_for(self.min_marker_px)
        return by_size

    def _rereads(self, found: list[Found], accepted: list[Detection]) -> list[Found]:
        """The undecoded quads worth reading again: the MAX_REREAD largest, none where a
        marker was accepted (a quad inside another may be the marker: both are kept)."""
        quads = sorted((f for f in found if f[0] is None), key=lambda f: -area2(f[1]))
        taken = QuadSet([det.corners for det in accepted])
        out: list[Found] = []
        for f in quads:
            if len(out) >= MAX_REREAD:
                break
            if taken.contains(centre(f[1])):
                continue
            out.append(f)
        return out

    # --- per-frame ---------------------------------------------------------------------
    def reset(self) -> None:
        """Forgets the tracks (next frame is a full search without a pose reference)."""
        self._tracks.clear()

    def detect(self, gray: Any, predicted_rotation: F64 | None = None) -> list[Detection]:
        """Markers in a (H, W) uint8 gray frame. predicted_rotation: R_cam_marker expected now
        (e.g. from a filter); it resolves an ambiguous pose of the target (or only) marker,
        else the previous frame's pose of the same track does."""
        frame = _check_gray(gray)
        self._frame += 1
        h, w = frame.shape
        detections: list[Detection] = []
        if self.tracking:
            found: list[Found] = []
            searched = 0
            for key, track in list(self._tracks.items()):
                if self._frame - track.frame > MAX_TRACK_AGE_FRAMES:
                    del self._tracks[key]
                    continue
                age = self._frame - track.frame
                pred = track.corners + age * track.velocity_px
                side = mean_side(pred)
                margin = max(ROI_MIN_MARGIN_PX, ROI_MARGIN_FRACTION * side)
                rx0 = max(0, math.floor(pred[:, 0].min() - margin))
                ry0 = max(0, math.floor(pred[:, 1].min() - margin))
                rx1 = min(w, math.ceil(pred[:, 0].max() + margin) + 1)
                ry1 = min(h, math.ceil(pred[:, 1].max() + margin) + 1)
                if rx1 - rx0 < 16 or ry1 - ry0 < 16:
                    continue
                d = self._decimation_for(side)
                cands = self._finder.find(
                    frame,
                    rx0,
                    ry0,
                    rx1,
                    ry1,
                    d,
                    (self._window_for(side / d),),
                    TRACK_MIN_SIDE_FRACTION * side / d,
                    self.target_id,
                    self.reread_rejected,
                    self.also_ids,
                )
                searched += 1
                roi = (rx0, ry0, rx1, ry1)
                found.extend((m, c, d, roi, key) for m, c in cands if m in (track.id, None))
            decoded = [f for f in found if f[0] is not None]
            detections = self._finish_all(frame, decoded, predicted_rotation, detections)
            if len(detections) < searched:
                # A tracked marker not decoded in its region: its quad may read after
                # refinement.
                rereads = self._rereads(found, detections)
                detections = self._finish_all(frame, rereads, predicted_rotation, detections)
        if not detections or (
            self.search_without_target
            and self.target_id is not None
            and not any(det.id == self.target_id for det in detections)
        ):
            base = self._full_decimation(h, w)
            passes = FULL_SEARCH_PASSES
            if self._window is not None:
                passes = ((1, (_odd(self._window),)),)
            for extra, windows in passes:
                d = base * extra
                cands = self._finder.find(
                    frame,
                    0,
                    0,
                    w,
                    h,
                    d,
                    windows,
                    self._min_code_side_px,
                    self.target_id,
                    self.reread_rejected,
                    self.also_ids,
                )
                found = [(m, c, d, None, None) for m, c in cands]
                decoded = [f for f in found if f[0] is not None]
                detections = self._finish_all(frame, decoded, predicted_rotation, detections)
                if self.target_id is not None and any(
                    det.id == self.target_id for det in detections
                ):
                    break
                # Undecoded quads read again after each pass (another window's quad of the
                # same marker may read where the first did not).
                rereads = self._rereads(found, detections)
                detections = self._finish_all(frame, rereads, predicted_rotation, detections)
        if self.tracking or self.camera is not None:
            # Tracks give the tracking regions and a calibrated detector's pose reference;
            # nothing else reads them (a survey of photos without a calibration keeps none).
            self._update_tracks(detections)
        return detections

    def _finish_all(
        self,
        frame: U8,
        found: list[Found],
        predicted_rotation: F64 | None,
        accepted: list[Detection],
    ) -> list[Detection]:
        """`accepted` and the new detections from `found`: a candidate whose centre lies in an
        accepted marker is the same marker (another window or scale found it again), others
        of the same id are other markers."""
        detections = list(accepted)
        quads = QuadSet([det.corners for det in detections])
        for mid, rough, d, roi, key in found:
            if quads.contains(centre(rough)):
                continue
            det = self._finish(frame, mid, rough, d, roi, predicted_rotation, len(found), key)
            if det is None:
                continue
            if quads.contains(centre(det.corners)):
                continue
            detections.append(det)
            quads.add(det.corners)
        return detections

    def _finish(
        self,
        frame: U8,
        mid: int | None,
        rough: F64,
        d: int,
        roi: tuple[int, int, int, int] | None,
        predicted_rotation: F64 | None,
        n_found: int,
        key: int | None = None,
    ) -> Detection | None:
        modules = self._dictionary.markerSize + 2
        if mid is None and not (
            may_hold_code(frame, rough, modules, self._sample)
            and lighter_around(frame, rough, modules, self._sample)
        ):
            # Not refined to be read: dark all over, or light inside dark (the refinement of
            # such a quad fails, at a few times the cost of these checks).
            return None
        search = REFINE_SEARCH_BASE_PX + d
        res = self._refine(frame, rough, search)
        if not res.ok:
            # OpenCV's corners on a large or defocused marker are off by more than the base
            # range: once more with a range that grows with the side. (Not first: a wide
            # first window lets clutter next to an edge pull the fit.)
            side = mean_side(rough)
            wide = min(MAX_REFINE_SEARCH_PX, search + REFINE_SEARCH_SIDE_FRACTION * side)
            if wide > search + 0.5:
                res = self._refine(frame, rough, wide)
        # Without a calibration (corners only, no pose to spoil), a marker OpenCV decoded in a
        # dictionary whose codes lie far apart is evidence enough without a refined edge; a
        # dense dictionary's code alone is not (a blurred window frame reads as ARUCO id 0).
        unrefined_ok = self.keep_unrefined or (
            self.camera is None and self._safe_bits >= MIN_BITS_FOR_UNREFINED
        )
        # Each attribute of the core's result is a call (and an array) of its own: read once.
        ok = bool(res.ok)
        if not ok and (mid is None or not unrefined_ok):
            return None
        corners = res.corners
        if not ok:
            # Decoded by OpenCV, not refined (a small or blurred marker's edges too few or
            # too scattered): OpenCV's SUBPIX corners, flagged refined=False with the reason.
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
            pts = rough.astype(np.float32).reshape(-1, 1, 2)
            cv2.cornerSubPix(frame, pts, (3, 3), (-1, -1), crit)
            corners = pts.reshape(4, 2).astype(np.float64)
        reason = str(res.reason)
        if mid is None:
            read = read_code(
                frame, corners, self._dictionary, self._error_correction_rate, self._sample
            )
            if read is None or (
                self.target_id is not None
                and read[0] != self.target_id
                and read[0] not in self.also_ids
            ):
                return None
            mid, corners = read
            # The rough corners follow the same turn as the refined ones.
            shift = int(np.argmin(np.linalg.norm(rough - corners[0], axis=1)))
            rough = np.roll(rough, -shift, axis=0)
        # The check samples straight rows a module outside and inside each edge: it does not
        # apply to curved edges (they bow away from the rows), nor to a marker that close
        # (the outer row leaves the frame); there the arms' own outlier checks must do.
        # A low contrast alone is no occluder (glare, a shadow, a neighbour close to a real
        # marker lower it too): an edge below the ratio must also have a border of the full
        # width behind it, which an occluder over the edge narrows.
        # Without a calibration the curves are those of a mild lens on a marker of at least
        # CURVES_MIN_SIDE_PX (a sagitta well under the module the rows stand off): checked.
        method = str(res.method)
        if ok and (method == "lines" or self.camera is None):
            contrast = edge_contrasts(frame, corners, self._dictionary.markerSize + 2, self._sample)
            if contrast is None or contrast.max() <= 0:
                return None
            low = contrast < MIN_EDGE_CONTRAST_RATIO * contrast.max()
            if low.any():
                widths = border_widths(frame, corners, self._dictionary, mid, self._sample)
                if widths is not None:
                    low &= ~(np.abs(widths - 1.0) <= MAX_BORDER_WIDTH_ERROR_MODULES)
            if low.any():
                # No whole border behind a low edge (or no white module next to it to
                # measure it by): a quiet zone narrower than a module (a sign's tag with a
                # thin white margin) still shows half a module out; an occluder flush with
                # the edge does not.
                near = edge_contrasts(frame, corners, modules, self._sample, NEAR_QUIET_MODULES)
                if near is None or np.any(near[low] < MIN_EDGE_CONTRAST_RATIO * near.max()):
                    return None
        rms = res.edge_rms_px.tolist()
        quality = DetectionQuality(
            refined=ok,
            refine_reason=reason,
            edge_rms_px=(rms[0], rms[1], rms[2], rms[3]),
            decimation=d,
            roi=roi,
            refine_method=method,
        )
        if self.camera is None:
            return Detection(mid, corners, rough, quality)
        try:
            sols = self._core.solve_square_pose(
                corners, self._K, self._D, self.marker_length_m, lens_model=self._lens_model
            )
        except ValueError:
            # A corner beyond the calibration's fold has no ray: corners without a pose.
            return Detection(mid, corners, rough, quality)
        poses = tuple(
            MarkerPose(
                rvec=np.asarray(s.rvec, dtype=np.float64),
                tvec=np.asarray(s.tvec, dtype=np.float64),
                rotation=np.asarray(s.rotation, dtype=np.float64),
                reprojection_error_px=float(s.reprojection_error_px),
            )
            for s in sols
        )
        reference = None
        if predicted_rotation is not None and (self.target_id == mid or n_found == 1):
            reference = np.asarray(predicted_rotation, dtype=np.float64)
        else:
            track = self._tracks.get(key) if key is not None else self._track_near(mid, corners)
            if track is not None:
                reference = track.rotation
        index, ambiguous = self._core.select_pose(list(sols), reference, self.ambiguity_ratio)
        errs = [p.reprojection_error_px for p in poses]
        # As select_pose counts it: equal errors (both zero included) are a ratio of 1.
        ratio = math.nan
        if len(errs) > 1:
            ratio = 1.0 if errs[0] == errs[1] else errs[0] / errs[1]
        quality = replace(
            quality,
            ambiguous=bool(ambiguous),
            error_ratio=float(ratio),
            resolved_by="reference" if (ambiguous and reference is not None) else "error",
        )
        return Detection(mid, corners, rough, quality, poses[int(index)], poses)

    def _refine(self, frame: U8, rough: F64, search: float) -> Any:
        if self.camera is not None:
            return self._core.refine_quad(
                frame, rough, self._K, self._D, search_px=search, lens_model=self._lens_model
            )
        side = min(sides(rough))
        if side >= CURVES_MIN_SIDE_PX:
            # No calibration to straighten the edges: a lens bends a near marker's border,
            # and straight lines fitted to it miss the corners (0.5-1 px on the thesis lens
            # at 0.2-0.5 m); arms fitted near each corner follow the curve. A failed curved
            # fit falls back to the lines.
            res = self._core.refine_quad(frame, rough, search_px=search, curved=True)
            if res.ok:
                return res
        return self._core.refine_quad(frame, rough, search_px=search)

    def _track_near(self, mid: int, corners: F64) -> _Track | None:
        """The live track of id `mid` whose last centre lies inside `corners`, if any."""
        for track in self._tracks.values():
            if track.id == mid and inside(track.corners.mean(axis=0), corners):
                return track
        return None

    def _update_tracks(self, detections: list[Detection]) -> None:
        """Each detection continues the live track of its id whose predicted centre is
        nearest (within a side of it), or starts a new one; tracks too old to predict from are
        dropped (without tracking too: a long video would grow them without bound)."""
        for key in [
            k for k, t in self._tracks.items() if self._frame - t.frame > MAX_TRACK_AGE_FRAMES
        ]:
            del self._tracks[key]
        # The live tracks by id, each with its predicted centre, worked out once per frame
        # (not once per detection: a board of 40 markers would make that 1600 predictions).
        free: dict[int, dict[int, tuple[float, float]]] = {}
        for key, track in self._tracks.items():
            age = self._frame - track.frame
            cx, cy = centre(track.corners)
            vx, vy = centre(track.velocity_px)
            free.setdefault(track.id, {})[key] = (cx + age * vx, cy + age * vy)
        for det in detections:
            here = centre(det.corners)
            side = det.side_px  # once per detection, not per track
            best, best_dist = None, math.inf
            for key, predicted in free.get(det.id, {}).items():
                dist = math.dist(predicted, here)
                if dist < best_dist and dist <= side:
                    best, best_dist = key, dist
            velocity = np.zeros((4, 2))
            if best is None:
                best = self._next_track
                self._next_track += 1
            else:
                del free[det.id][best]
                prev = self._tracks[best]
                if self._frame > prev.frame:
                    velocity = (det.corners - prev.corners) / (self._frame - prev.frame)
            rotation = det.pose.rotation if det.pose is not None else None
            self._tracks[best] = _Track(det.id, det.corners.copy(), velocity, rotation, self._frame)


def _check_gray(gray: Any) -> U8:
    if not isinstance(gray, np.ndarray):
        raise TypeError(f"gray: expected a (H, W) uint8 numpy array, got {type(gray).__name__}")
    if gray.dtype != np.uint8:
        raise TypeError(f"gray: expected dtype uint8, got {gray.dtype}")
    if gray.ndim == 3 and gray.shape[2] == 1:
        gray = gray[:, :, 0]
    if gray.ndim != 2:
        raise ValueError(
            f"gray: expected a single-channel (H, W) frame, got shape {tuple(gray.shape)} "
            "(convert colour frames with cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))"
        )
    if gray.shape[0] < 16 or gray.shape[1] < 16:
        raise ValueError(f"gray: frame of {gray.shape[1]}x{gray.shape[0]} is too small")
    if not gray.flags.c_contiguous:
        # The one copy the pipeline makes, only for a strided input.
        gray = np.ascontiguousarray(gray)
    return gray
