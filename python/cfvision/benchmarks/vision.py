"""The vision section of `cfvision bench`: accuracy of our detector next to OpenCV's (SUBPIX
corners + solvePnP IPPE_SQUARE) on rendered frames, and per-frame time of the pipelines.

Frames come from the simulator's renderer with the thesis camera, noise and blur on. Accuracy:
detection rate, median distance error and corner RMS over distance (0.15-3 m) and over tilt
(0-85 deg at 0.75 m). Speed: 640x480 gray frame -> pose, one OpenCV thread, for our detector
tracking (region around the last marker) and in full search, for the Python backend, and for
the thesis-style path (full-frame cv2.undistort, full-resolution detectMarkers with OpenCV's
defaults, solvePnP with its default ITERATIVE method on the undistorted corners, as
estimatePoseSingleMarkers did).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.sim.camera.effects import Effects
from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
from cfvision.vision.calibration import CameraCalibration
from cfvision.vision.detector import MarkerDetector

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

MARKER_LENGTH_M = 0.2
EFFECTS = Effects(noise_sigma=2.0, blur_sigma_px=0.7)
DISTANCES_M = (0.15, 0.2, 0.3, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0)
QUICK_DISTANCES_M = (0.15, 0.5, 1.0, 2.0, 2.5, 3.0)
TILTS_DEG = tuple(range(0, 90, 5))
QUICK_TILTS_DEG = (0, 30, 60, 75, 85)
TILT_DISTANCE_M = 0.75
BASELINE = "OpenCV ArucoDetector defaults + CORNER_REFINE_SUBPIX, solvePnP IPPE_SQUARE"
# A distance counts as reached when at least this fraction of its frames is detected.
REACH_RATE = 0.9


def _object_points(length_m: float) -> F64:
    h = length_m / 2
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


class _OpenCvSubpix:
    """OpenCV's default detector with SUBPIX corners, pose by solvePnP IPPE_SQUARE."""

    def __init__(self, camera: CameraCalibration) -> None:
        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_MIP_36H12)
        self.detector = cv2.aruco.ArucoDetector(d, p)
        self.camera = camera
        self.obj = _object_points(MARKER_LENGTH_M)

    def detect(self, gray: U8, marker_id: int = 24) -> tuple[F64, F64] | None:
        corners, ids, _ = self.detector.detectMarkers(gray)
        for c, i in zip(corners, np.asarray(ids).ravel() if ids is not None else [], strict=False):
            if int(i) == marker_id:
                pts = np.asarray(c, dtype=np.float64).reshape(4, 2)
                _, _, tvec = cv2.solvePnP(
                    self.obj,
                    pts,
                    self.camera.camera_matrix,
                    self.camera.dist_coeffs,
                    flags=cv2.SOLVEPNP_IPPE_SQUARE,
                )
                return pts, np.asarray(tvec, dtype=np.float64).ravel()
        return None


def _corner_rms(a: F64, b: F64) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).mean()))


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _sweep(
    camera: CameraCalibration,
    poses: list[tuple[float, list[tuple[F64, F64]]]],
    seed: int,
) -> list[dict[str, Any]]:
    """For each (key, [poses]): detection rate, median |distance error| in %, median corner
    RMS for ours and OpenCV's, and how many frames OpenCV detected that ours missed."""
    ours = MarkerDetector(camera=camera, marker_length_m=MARKER_LENGTH_M, tracking=False)
    ocv = _OpenCvSubpix(camera)
    rows = []
    for key, frames in poses:
        stats: dict[str, dict[str, list[float]]] = {
            name: {"dist": [], "corner": []} for name in ("ours", "opencv")
        }
        hits = {"ours": 0, "opencv": 0}
        missed = 0
        for k, (R, t) in enumerate(frames):
            img, truth = render_marker_view(R, t, camera, effects=EFFECTS, seed=seed + k)
            dist = float(np.linalg.norm(t))
            got_ours = [d for d in ours.detect(img) if d.id == 24]
            got_cv = ocv.detect(img)
            if got_ours:
                hits["ours"] += 1
                d = got_ours[0]
                stats["ours"]["corner"].append(_corner_rms(d.corners, truth))
                if d.pose is not None:
                    stats["ours"]["dist"].append(100 * abs(d.pose.distance_m / dist - 1))
            if got_cv is not None:
                hits["opencv"] += 1
                pts, tvec = got_cv
                stats["opencv"]["corner"].append(_corner_rms(pts, truth))
                stats["opencv"]["dist"].append(100 * abs(float(np.linalg.norm(tvec)) / dist - 1))
                missed += not got_ours
        n = len(frames)
        row: dict[str, Any] = {"key": key, "frames": n, "opencv_only": missed}
        for name in ("ours", "opencv"):
            row[name] = {
                "rate": hits[name] / n,
                "distance_error_pct_p50": _median(stats[name]["dist"]),
                "corner_rms_px_p50": _median(stats[name]["corner"]),
            }
        rows.append(row)
    return rows


def _distance_poses(quick: bool) -> list[tuple[float, list[tuple[F64, F64]]]]:
    rng = np.random.default_rng(1)
    n = 3 if quick else 12
    out = []
    for dist in QUICK_DISTANCES_M if quick else DISTANCES_M:
        frames = []
        for _ in range(n):
            yaw = float(rng.uniform(-30, 30))
            pitch = float(rng.uniform(-10, 10))
            roll = float(rng.uniform(-20, 20))
            # Keep the marker well inside the lens model's exact region.
            off = rng.uniform(-0.08, 0.08, 2) * dist
            frames.append(
                marker_pose_facing(dist, yaw, pitch, roll, (float(off[0]), float(off[1])))
            )
        out.append((dist, frames))
    return out


def _tilt_poses(quick: bool) -> list[tuple[float, list[tuple[F64, F64]]]]:
    rng = np.random.default_rng(2)
    n = 2 if quick else 8
    out = []
    for tilt in QUICK_TILTS_DEG if quick else TILTS_DEG:
        frames = [
            marker_pose_facing(
                TILT_DISTANCE_M, float(tilt) * (1 if k % 2 else -1), 0.0, float(rng.uniform(-5, 5))
            )
            for k in range(n)
        ]
        out.append((float(tilt), frames))
    return out


def _summary(distance: list[dict[str, Any]], tilt: list[dict[str, Any]]) -> dict[str, Any]:
    def reach(name: str) -> float:
        ok = [r["key"] for r in distance if r[name]["rate"] >= REACH_RATE]
        return max(ok) if ok else 0.0

    def worst(name: str, field: str, lo: float, hi: float) -> float | None:
        vals = [
            r[name][field] for r in distance if lo <= r["key"] <= hi and r[name][field] is not None
        ]
        return max(vals) if vals else None

    ratios = [
        r["ours"]["corner_rms_px_p50"] / r["opencv"]["corner_rms_px_p50"]
        for r in distance
        if r["key"] > 1.0
        and r["ours"]["corner_rms_px_p50"] is not None
        and r["opencv"]["corner_rms_px_p50"]
    ]
    max_tilt = {
        name: max([r["key"] for r in tilt if r[name]["rate"] >= REACH_RATE], default=None)
        for name in ("ours", "opencv")
    }
    return {
        "opencv_only_frames": sum(r["opencv_only"] for r in distance + tilt),
        "reach_m": {"ours": reach("ours"), "opencv": reach("opencv")},
        "max_tilt_deg": max_tilt,
        "distance_error_pct_p50_worst_to_2m": {
            "ours": worst("ours", "distance_error_pct_p50", 0, 2.0),
            "opencv": worst("opencv", "distance_error_pct_p50", 0, 2.0),
        },
        "distance_error_pct_p50_at_3m": {
            name: next(
                (r[name]["distance_error_pct_p50"] for r in distance if r["key"] == 3.0), None
            )
            for name in ("ours", "opencv")
        },
        "corner_rms_px_p50_worst_to_2m": {
            "ours": worst("ours", "corner_rms_px_p50", 0, 2.0),
            "opencv": worst("opencv", "corner_rms_px_p50", 0, 2.0),
        },
        "corner_rms_ratio_ours_over_opencv_beyond_1m_worst": max(ratios) if ratios else None,
    }


# --- speed ------------------------------------------------------------------------------------
def _sequence(camera: CameraCalibration, n: int) -> list[U8]:
    """A marker drifting slowly at about 1 m (what tracking sees in flight)."""
    frames = []
    for k in range(n):
        s = k / max(n - 1, 1)
        R, t = marker_pose_facing(
            1.0 + 0.3 * s, 20.0 - 15.0 * s, 5.0, 3.0 * s, (0.05 * math.sin(3 * s), 0.02 * s)
        )
        img, _ = render_marker_view(R, t, camera, effects=EFFECTS, seed=100 + k)
        frames.append(img)
    return frames


def _time_frames(step: Callable[[U8], object], frames: list[U8], repeats: int) -> dict[str, float]:
    times = []
    for _ in range(repeats):
        for img in frames:
            t0 = time.perf_counter()
            step(img)
            times.append((time.perf_counter() - t0) * 1e3)
    arr = np.asarray(times)
    return {"p50": float(np.percentile(arr, 50)), "p99": float(np.percentile(arr, 99))}


def _thesis_step(camera: CameraCalibration) -> Callable[[U8], object]:
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_MIP_36H12),
        cv2.aruco.DetectorParameters(),
    )
    obj = _object_points(MARKER_LENGTH_M)
    K = camera.camera_matrix
    D = camera.dist_coeffs
    zero = np.zeros(5)

    def step(gray: U8) -> object:
        und = cv2.undistort(gray, K, D)
        corners, _ids, _ = det.detectMarkers(und)
        poses = []
        for c in corners:
            poses.append(cv2.solvePnP(obj, c.reshape(4, 2).astype(np.float64), K, zero))
        return poses

    return step


def _pipelines(camera: CameraCalibration, quick: bool) -> dict[str, Any]:
    frames = _sequence(camera, 20 if quick else 60)
    repeats = 1 if quick else 4

    def tracked(backend: str) -> Callable[[U8], object]:
        det = MarkerDetector(camera=camera, backend=backend)
        det.detect(frames[0])  # the track starts before the timed frames

        def step(img: U8) -> object:
            out = det.detect(img)
            if not out:
                raise RuntimeError("vision bench: the tracked marker was lost")
            return out

        return step

    # As the mission runs it: with its target id, a full search stops at the first pass
    # that finds the target (without one it runs every pass, as on the real photos).
    full = MarkerDetector(camera=camera, tracking=False, target_id=24)
    out: dict[str, Any] = {
        "rust_tracking": {"frame_ms": _time_frames(tracked("rust"), frames, repeats)},
        "rust_full": {"frame_ms": _time_frames(full.detect, frames, repeats)},
        "python": {"frame_ms": _time_frames(tracked("python"), frames, 1)},
        "thesis_baseline": {"frame_ms": _time_frames(_thesis_step(camera), frames, repeats)},
    }
    base = out["thesis_baseline"]["frame_ms"]["p50"]
    for name in ("rust_tracking", "rust_full", "python"):
        out[name]["speedup_vs_thesis"] = base / out[name]["frame_ms"]["p50"]
    return out


def run_vision_bench(quick: bool, real_photos: Path | None = None) -> dict[str, Any]:
    """{"vision": accuracy tables and summary (and "real_photos" with a folder), "pipelines":
    per-frame times}."""
    camera = CameraCalibration.thesis_default()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        distance = _sweep(camera, _distance_poses(quick), seed=10)
        tilt = _sweep(camera, _tilt_poses(quick), seed=500)
        pipelines = _pipelines(camera, quick)
        from cfvision.benchmarks.artefacts import run_artefacts_bench

        artefacts = run_artefacts_bench(camera, quick)
        photos = run_real_photos(real_photos, quick) if real_photos is not None else None
    finally:
        cv2.setNumThreads(threads)
    return {
        "vision": {
            "camera": "thesis_5_1",
            "effects": {"noise_sigma": EFFECTS.noise_sigma, "blur_sigma_px": EFFECTS.blur_sigma_px},
            "baseline": BASELINE,
            "summary": _summary(distance, tilt),
            "distance": distance,
            "tilt_at_0_75m": tilt,
            "artefacts": artefacts,
            "real_photos": photos
            if photos is not None
            else f"skipped: no --real-photos DIR (or ${REAL_PHOTOS_ENV})",
        },
        "pipelines": pipelines,
    }


# --- real photographs -------------------------------------------------------------------------
REAL_PHOTOS_ENV = "CFVISION_REAL_PHOTOS"
APRILTAG_FAMILIES = {
    "APRILTAG_36H11": "tag36h11",
    "APRILTAG_25H9": "tag25h9",
    "APRILTAG_16H5": "tag16h5",
}


def real_photos_dir(arg: str | None) -> Path | None:
    """The folder of real photos: the argument, else $CFVISION_REAL_PHOTOS, else None."""
    value = arg or os.environ.get(REAL_PHOTOS_ENV)
    return Path(value) if value else None


def load_manifest(root: Path) -> list[dict[str, Any]]:
    """The images of a folder in the real-photos manifest format (manifest.json with
    "images": [{"file", "dictionary", "repo", "reference": [{"id", "corners"}]}], files under
    images/); ValueError naming the file for anything else."""
    path = root / "manifest.json"
    try:
        data = json.loads(path.read_text())
        images = data["images"]
        for e in images:
            if not (isinstance(e["file"], str) and isinstance(e["dictionary"], str)):
                raise TypeError("file and dictionary must be strings")
            for r in e["reference"]:
                if np.asarray(r["corners"], dtype=np.float64).shape != (4, 2):
                    raise ValueError("reference corners must be 4 x 2")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a real-photos manifest ({exc})") from exc
    return list(images)


def _inside_quad(p: F64, q: F64) -> bool:
    s = [
        (q[(i + 1) % 4, 0] - q[i, 0]) * (p[1] - q[i, 1])
        - (q[(i + 1) % 4, 1] - q[i, 1]) * (p[0] - q[i, 0])
        for i in range(4)
    ]
    return all(v >= 0 for v in s) or all(v <= 0 for v in s)


def match_reference(
    found: list[tuple[int, F64]], reference: list[dict[str, Any]]
) -> tuple[int, list[tuple[int, list[float]]]]:
    """(reference markers found, [(id, centre)] of found markers where no reference marker of
    that id is). A found marker matches a reference one of its id whose quad holds its centre;
    each reference marker matches once."""
    used: set[int] = set()
    outside: list[tuple[int, list[float]]] = []
    for mid, corners in found:
        centre = np.asarray(corners, dtype=np.float64).reshape(4, 2).mean(axis=0)
        hit = None
        for j, r in enumerate(reference):
            quad = np.asarray(r["corners"], dtype=np.float64)
            if j not in used and int(r["id"]) == mid and _inside_quad(centre, quad):
                hit = j
                break
        if hit is None:
            outside.append((mid, [round(float(v), 1) for v in centre]))
        else:
            used.add(hit)
    return len(used), outside


def _real_photo_detectors(dictionary: str) -> dict[str, Callable[[U8], list[tuple[int, F64]]]]:
    ours = MarkerDetector(dictionary=dictionary, tracking=False)
    name = dictionary.upper().removeprefix("DICT_")
    aruco = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, "DICT_" + name)),
        cv2.aruco.DetectorParameters(),
    )

    def cfvision_detect(gray: U8) -> list[tuple[int, F64]]:
        return [(d.id, d.corners) for d in ours.detect(gray)]

    def opencv_detect(gray: U8) -> list[tuple[int, F64]]:
        corners, ids, _ = aruco.detectMarkers(gray)
        if ids is None:
            return []
        return [
            (int(i), np.asarray(c, dtype=np.float64).reshape(4, 2))
            for c, i in zip(corners, np.asarray(ids).ravel(), strict=True)
        ]

    out: dict[str, Callable[[U8], list[tuple[int, F64]]]] = {
        "cfvision": cfvision_detect,
        "opencv_default": opencv_detect,
    }
    family = APRILTAG_FAMILIES.get(name)
    if family is not None:
        try:
            import pupil_apriltags
        except ImportError:
            return out
        tags = pupil_apriltags.Detector(families=family, nthreads=1, quad_decimate=1.0)

        def apriltag_detect(gray: U8) -> list[tuple[int, F64]]:
            # AprilTag's corners run counter-clockwise from bottom-left; only the centre and
            # id are compared here.
            return [
                (int(r.tag_id), np.asarray(r.corners, dtype=np.float64)) for r in tags.detect(gray)
            ]

        out["apriltag3"] = apriltag_detect
    return out


def run_real_photos(root: Path, quick: bool) -> dict[str, Any]:
    """Recall, markers outside the reference and time per image, per source and detector, one
    thread; each image timed `repeats` times (median), the detectors in turn on each image."""
    images = load_manifest(root)
    repeats = 1 if quick else 3
    try:
        import pupil_apriltags  # noqa: F401

        apriltag = "pupil-apriltags (quad_decimate 1)"
    except ImportError:
        apriltag = "skipped: pupil-apriltags is not installed (pip install 'cfvision[bench]')"
    per: dict[str, dict[str, dict[str, Any]]] = {}
    times: dict[tuple[str, str], list[float]] = {}
    for e in images:
        path = root / "images" / e["file"]
        read = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if read is None:
            raise ValueError(f"{path}: not a readable image")
        gray: U8 = np.asarray(read, dtype=np.uint8)
        source = str(e.get("repo", "unknown"))
        for name, detect in _real_photo_detectors(e["dictionary"]).items():
            ts = []
            found: list[tuple[int, F64]] = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                found = detect(gray)
                ts.append((time.perf_counter() - t0) * 1e3)
            hits, outside = match_reference(found, e["reference"])
            row = per.setdefault(source, {}).setdefault(
                name, {"found": 0, "reference": 0, "outside_reference": []}
            )
            row["found"] += hits
            row["reference"] += len(e["reference"])
            row["outside_reference"].extend(
                {"file": e["file"], "id": mid, "centre": c} for mid, c in outside
            )
            times.setdefault((source, name), []).append(float(np.median(ts)))
    total: dict[str, dict[str, Any]] = {}
    for source, rows in per.items():
        for name, row in rows.items():
            ms = np.asarray(times[(source, name)])
            row["recall"] = row["found"] / row["reference"] if row["reference"] else None
            row["false_positives"] = len(row["outside_reference"])
            row["ms_per_image"] = {
                "p50": float(np.percentile(ms, 50)),
                "p99": float(np.percentile(ms, 99)),
            }
            t = total.setdefault(name, {"found": 0, "reference": 0, "false_positives": 0, "ms": []})
            t["found"] += row["found"]
            t["reference"] += row["reference"]
            t["false_positives"] += row["false_positives"]
            t["ms"].extend(ms.tolist())
    for t in total.values():
        ms = np.asarray(t.pop("ms"))
        t["recall"] = t["found"] / t["reference"] if t["reference"] else None
        t["ms_per_image"] = {
            "p50": float(np.percentile(ms, 50)),
            "p99": float(np.percentile(ms, 99)),
        }
    return {
        "folder": str(root),
        "images": len(images),
        "apriltag3": apriltag,
        "note": "false_positives: found markers where no reference marker of that id is "
        "(some may be real markers the reference lacks: see outside_reference)",
        "sources": per,
        "total": total,
    }
