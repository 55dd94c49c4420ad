"""A map of markers from views of them (what `cfvision map` runs): each view's marker corners,
a first guess of every pose by chaining single-marker poses from the origin marker outwards,
then the bundle adjustment of `vision.bundle`.

The first guess: each marker's pose in a view from its four corners (IPPE for squares,
Collins & Bartoli 2014; of its two solutions the one with the lower reprojection error); for
every pair of markers seen together, their relative pose as the medoid of its estimates over
the views (a view whose marker flipped to the wrong IPPE solution is outvoted); the markers
joined to the origin along the pairs seen most often; each camera from the marker in its view
that reprojects all of them best, then refined on all its corners.

A marker is used in a view only if all four of its corners lie where the calibration's model
is one-to-one (`CameraCalibration.normalized_from_pixels`): a strongly distorting polynomial
folds back towards the image's edge, and a pixel out there has no ray the model can give, so
its corners would pull the whole adjustment (tens of pixels off, in frames a flight's camera
took with the markers at the edge of its view).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.vision.bundle import (
    BundleResult,
    Observation,
    Pose,
    adjust,
    project,
    square_corners,
)
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.marker_map import MapMarker, MarkerMap

F64 = npt.NDArray[np.float64]

# An observation whose corners miss by more than this (RMS px), and by more than
# OUTLIER_FACTOR times the median observation's, is dropped and the map adjusted again (the
# median, not the RMS: a few observations tens of pixels off make the RMS itself large).
OUTLIER_MIN_PX = 3.0
OUTLIER_FACTOR = 5.0
OUTLIER_ROUNDS = 5
# 1 cm counts as much as 1 degree when the medoid of a pair's estimates is chosen.
MEDOID_M_PER_DEG = 0.01


class MappingError(ValueError):
    """The views cannot give a map: no views, the origin unseen, a marker not joined to it."""


@dataclass(frozen=True)
class View:
    """The markers found in one image: corners (4, 2) px by id."""

    label: str
    corners: dict[int, F64]


@dataclass(frozen=True)
class MapResult:
    marker_map: MarkerMap
    bundle: BundleResult
    views: int  # views given
    views_used: int  # views that saw a mapped marker
    used_labels: tuple[str, ...]
    observations_dropped: int
    observations_unmodelled: int  # marker views with a corner where the model has no ray


def _inverse(T: Pose) -> Pose:
    return Pose(T.R.T, -T.R.T @ T.t)


def _compose(a: Pose, b: Pose) -> Pose:
    """a after b: x -> a(b(x))."""
    return Pose(a.R @ b.R, a.R @ b.t + a.t)


def _angle_deg(R: F64) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))))


def _reprojection(T_C_O: Pose, corners_O: F64, corners_px: F64, K: F64, D: F64) -> float:
    px, _ = project(T_C_O.apply(corners_O), K, D)
    return float(np.sqrt(np.mean(np.sum((px - corners_px) ** 2, axis=1))))


def _normalized(corners_px: F64, K: F64) -> F64:
    """Pixels -> distorted normalised points by the full K (OpenCV's solvers drop its skew;
    given these and an identity matrix, they solve the project's camera model)."""
    A = K[:2, :2]
    return np.asarray(np.linalg.solve(A, (corners_px - K[:2, 2]).T).T, dtype=np.float64)


_EYE = np.eye(3)


def ippe_poses(corners_px: F64, length_m: float, K: F64, D: F64) -> list[tuple[Pose, float]]:
    """Both IPPE poses T_C_O of one marker, with their reprojection RMS (px), best first."""
    obj = square_corners(length_m)
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        obj, _normalized(corners_px, K).reshape(4, 1, 2), _EYE, D,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )  # fmt: skip
    out = []
    for rvec, tvec in zip(rvecs[:n], tvecs[:n], strict=True):
        R, _ = cv2.Rodrigues(rvec)
        T = Pose(np.asarray(R, dtype=np.float64), np.asarray(tvec, dtype=np.float64).reshape(3))
        out.append((T, _reprojection(T, obj, corners_px, K, D)))
    return sorted(out, key=lambda p: p[1])


def _medoid(poses: list[Pose]) -> Pose:
    if len(poses) <= 2:
        return poses[0]
    best, best_score = poses[0], math.inf
    for a in poses:
        score = sum(
            _angle_deg(a.R.T @ b.R) + float(np.linalg.norm(a.t - b.t)) / MEDOID_M_PER_DEG
            for b in poses
        )
        if score < best_score:
            best, best_score = a, score
    return best


def initial_markers(
    single: list[dict[int, list[tuple[Pose, float]]]], origin: int
) -> dict[int, Pose]:
    """T_map_O of every marker joined to `origin` through markers seen together."""
    pairs: dict[tuple[int, int], list[Pose]] = {}
    for poses in single:
        ids = sorted(poses)
        for a in ids:
            for b in ids:
                if a != b:
                    T_a_b = _compose(_inverse(poses[a][0][0]), poses[b][0][0])
                    pairs.setdefault((a, b), []).append(T_a_b)
    # Dijkstra: a pair seen in more views is the surer step.
    markers = {origin: Pose(np.eye(3), np.zeros(3))}
    queue: list[tuple[float, int]] = [(0.0, origin)]
    cost = {origin: 0.0}
    while queue:
        d, a = heapq.heappop(queue)
        if d > cost.get(a, math.inf):
            continue
        for (p, b), estimates in pairs.items():
            if p != a:
                continue
            nd = d + 1.0 / len(estimates)
            if nd < cost.get(b, math.inf):
                cost[b] = nd
                markers[b] = _compose(markers[a], _medoid(estimates))
                heapq.heappush(queue, (nd, b))
    return markers


def initial_camera(
    view: View,
    poses: dict[int, list[tuple[Pose, float]]],
    markers: dict[int, Pose],
    lengths: dict[int, float],
    K: F64,
    D: F64,
) -> Pose | None:
    """T_C_map of one view: from the candidate (marker, IPPE solution) that reprojects all its
    mapped markers best, refined on all their corners; None if it sees no mapped marker."""
    seen = [m for m in poses if m in markers]
    if not seen:
        return None
    obj = np.vstack([markers[m].apply(square_corners(lengths[m])) for m in seen])
    img = np.vstack([view.corners[m] for m in seen])
    best, best_err = None, math.inf
    for m in seen:
        for T_C_O, _ in poses[m]:
            cand = _compose(T_C_O, _inverse(markers[m]))
            err = _reprojection(cand, obj, img, K, D)
            if err < best_err:
                best, best_err = cand, err
    assert best is not None
    if len(seen) > 1:
        rvec, _ = cv2.Rodrigues(best.R)
        ok, rvec, tvec = cv2.solvePnP(
            obj, _normalized(img, K), _EYE, D, rvec, best.t.copy(), useExtrinsicGuess=True,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )  # fmt: skip
        if ok:
            R, _ = cv2.Rodrigues(rvec)
            refined = Pose(np.asarray(R, dtype=np.float64), np.asarray(tvec, np.float64).reshape(3))
            if _reprojection(refined, obj, img, K, D) < best_err:
                best = refined
    return best


def build_map(
    views: Sequence[View],
    lengths: dict[int, float],
    origin: int,
    calibration: CameraCalibration,
    dictionary: str,
) -> MapResult:
    """The map of every marker in `views`, in the frame of marker `origin`. `lengths` gives
    each id's side (every id seen must have one)."""
    if not views:
        raise MappingError("no views: the source gave no images")
    views, unmodelled = _modelled(views, calibration)
    seen_ids = sorted({m for v in views for m in v.corners})
    if not seen_ids:
        raise MappingError(f"no marker found in any of the {len(views)} views")
    if origin not in seen_ids:
        raise MappingError(f"--origin: marker {origin} is never seen (ids seen: {seen_ids})")
    K = np.asarray(calibration.camera_matrix, dtype=np.float64)
    D = np.asarray(calibration.dist_coeffs, dtype=np.float64).reshape(-1)
    if calibration.model == "fisheye":
        # OpenCV's pinhole solvers below take Brown's and the rational coefficients only: a
        # fisheye's corners are undistorted once, to the pixels of the same K without a
        # lens, and solved there (its reprojection errors are then in those pixels)
        views = [_undistorted_view(v, calibration) for v in views]
        D = np.zeros(5)
    single = [
        {m: ippe_poses(c, lengths[m], K, D) for m, c in v.corners.items()} for v in views
    ]  # fmt: skip
    markers = initial_markers(single, origin)
    lost = [m for m in seen_ids if m not in markers]
    if lost:
        raise MappingError(
            f"markers {lost} are never seen together with the origin marker {origin} or a "
            "marker joined to it: add views that show them with the others"
        )
    cameras: dict[int, Pose] = {}
    observations: list[Observation] = []
    for k, v in enumerate(views):
        cam = initial_camera(v, single[k], markers, lengths, K, D)
        if cam is None:
            continue
        cameras[k] = cam
        observations += [Observation(k, m, np.asarray(c, np.float64)) for m, c in v.corners.items()]
    result = adjust(observations, lengths, origin, markers, cameras, K, D)
    kept = observations
    # Each round judges every observation against the latest adjustment, so one dropped
    # while bad observations still pulled the map can come back.
    for _ in range(OUTLIER_ROUNDS):
        now = _without_outliers(observations, result, lengths, K, D)
        if now == kept:
            break
        kept = now
        cams = {v: result.cameras.get(v, cameras[v]) for v in {o.view for o in kept}}
        result = adjust(kept, lengths, origin, result.markers, cams, K, D)
    dropped = len(observations) - len(kept)
    mapped = sorted(result.markers)
    missing = [m for m in seen_ids if m not in mapped]
    if missing:
        raise MappingError(f"markers {missing}: every view of them was dropped as an outlier")
    used = sorted({o.view for o in kept})
    marker_map = MarkerMap(
        dictionary=dictionary,
        origin_id=origin,
        markers=tuple(
            MapMarker(
                marker_id=m,
                length_m=lengths[m],
                R_map_O=_orthonormal(result.markers[m].R),
                t_map_O=result.markers[m].t,
                sigma_t_m=result.sigma_t_m[m],
                sigma_angle_deg=result.sigma_angle_deg[m],
            )
            for m in mapped
        ),
        reprojection_rms_px=result.rms_px,
        views=len(used),
    )
    return MapResult(
        marker_map,
        result,
        len(views),
        len(used),
        tuple(views[k].label for k in used),
        dropped,
        unmodelled,
    )


def _undistorted_view(view: View, calibration: CameraCalibration) -> View:
    """`view` with every corner moved to where a lens-free camera of the same K sees it."""
    K = np.asarray(calibration.camera_matrix, dtype=np.float64)
    corners: dict[int, F64] = {}
    for m, c in view.corners.items():
        xy, _ = calibration.normalized_from_pixels(c)  # _modelled kept only corners with a ray
        corners[m] = np.column_stack([xy, np.ones(len(xy))]) @ K[:2].T
    return View(view.label, corners)


def _modelled(views: Sequence[View], calibration: CameraCalibration) -> tuple[list[View], int]:
    """The views without the markers that have a corner where the model has no ray, and how
    many marker views that took out."""
    items = [(k, m, c) for k, v in enumerate(views) for m, c in v.corners.items()]
    if not items:
        return list(views), 0
    # one Newton inversion of every corner at once
    _, ok = calibration.normalized_from_pixels(np.vstack([c for _, _, c in items]))
    good = [bool(g) for g in np.all(np.asarray(ok).reshape(-1, 4), axis=1, keepdims=False).tolist()]
    kept: list[dict[int, F64]] = [{} for _ in views]
    for (k, m, c), g in zip(items, good, strict=True):
        if g:
            kept[k][m] = c
    out = [View(v.label, kept[k]) for k, v in enumerate(views)]
    removed = len(items) - sum(good)
    return out, removed


def _orthonormal(R: F64) -> F64:
    U, _, Vt = np.linalg.svd(R)
    return np.asarray(U @ Vt, dtype=np.float64)


def _without_outliers(
    observations: list[Observation],
    result: BundleResult,
    lengths: dict[int, float],
    K: F64,
    D: F64,
) -> list[Observation]:
    errors = []
    for o in observations:
        if o.view not in result.cameras or o.marker not in result.markers:
            errors.append(math.inf)  # its view or marker left the adjustment
            continue
        T = _compose(result.cameras[o.view], result.markers[o.marker])
        errors.append(_reprojection(T, square_corners(lengths[o.marker]), o.corners, K, D))
    limit = max(
        OUTLIER_MIN_PX, OUTLIER_FACTOR * float(np.median([e for e in errors if e < math.inf]))
    )
    return [o for o, e in zip(observations, errors, strict=True) if e <= limit]
