"""`cfvision detect PATH...`: the marker detector on images or videos, one line per frame."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np
import numpy.typing as npt

HELP = "detect markers in images or videos (one JSON line per frame with --json)"

VIDEO_SUFFIXES = {".avi", ".mp4", ".mkv", ".mov", ".m4v", ".mpg", ".mpeg", ".webm", ".wmv"}
U8 = npt.NDArray[np.uint8]


class InputError(ValueError):
    """An input (file or frame) that cannot be processed; the run goes on with the rest."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH", help="images or videos")
    parser.add_argument("--dict", default="ARUCO_MIP_36h12", help="marker dictionary")
    parser.add_argument("--calib", default=None, help="calibration file (pose needs it)")
    parser.add_argument("--marker-length", type=float, default=0.2, help="marker side, metres")
    parser.add_argument("--id", type=int, default=None, help="report only this marker id")
    parser.add_argument("--backend", choices=("rust", "python"), default="rust")
    parser.add_argument("--json", action="store_true", help="one JSON object per frame")
    parser.add_argument(
        "--annotate", default=None, metavar="OUT", help="directory for annotated frames/videos"
    )


def to_gray(frame: Any, where: str) -> U8:
    """A (H, W) uint8 view or conversion of a decoded frame; InputError for anything else."""
    if not isinstance(frame, np.ndarray) or frame.size == 0:
        raise InputError(f"{where}: empty frame")
    if frame.dtype != np.uint8:
        raise InputError(f"{where}: unsupported pixel type {frame.dtype} (need 8-bit)")
    if frame.ndim == 2:
        return frame
    if frame.ndim == 3 and frame.shape[2] == 1:
        return frame[:, :, 0]
    if frame.ndim == 3 and frame.shape[2] == 3:
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    raise InputError(f"{where}: unsupported shape {frame.shape} (need gray, BGR or BGRA)")


def frames_of(path: Path) -> Iterator[tuple[int, Any]]:
    """(index, decoded frame) of an image (one) or a video (each)."""
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if path.suffix.lower() in VIDEO_SUFFIXES:
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise InputError(f"{path}: cannot open as a video")
        try:
            index = 0
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                yield index, frame
                index += 1
            if index == 0:
                raise InputError(f"{path}: video has no readable frames")
        finally:
            cap.release()
        return
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{path}: not a readable image")
    yield 0, image


def _record(path: Path, index: int, detections: list[Any]) -> dict[str, Any]:
    out: list[dict[str, Any]] = []
    for d in detections:
        item: dict[str, Any] = {
            "id": d.id,
            "corners": np.round(d.corners, 4).tolist(),
            "refined": d.quality.refined,
            "refine_method": d.quality.refine_method,
        }
        if d.pose is not None:
            item["pose"] = {
                "rvec": np.round(d.pose.rvec, 6).tolist(),
                "tvec_m": np.round(d.pose.tvec, 6).tolist(),
                "distance_m": round(d.pose.distance_m, 6),
                "reprojection_error_px": round(d.pose.reprojection_error_px, 4),
                "ambiguous": d.quality.ambiguous,
            }
        out.append(item)
    return {"path": str(path), "frame": index, "detections": out}


def _human(rec: dict[str, Any], stream: TextIO) -> None:
    """One line per frame: how many markers, and each one's id, centre and side in pixels
    (several of one id are listed each), distance with a pose, "unrefined" for OpenCV's
    corners."""
    parts = []
    for d in rec["detections"]:
        c = np.asarray(d["corners"], dtype=np.float64)
        side = float(np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1).mean())
        x, y = c.mean(axis=0)
        s = f"id {d['id']} at ({x:.0f}, {y:.0f}) {side:.0f} px"
        if "pose" in d:
            s += f" {d['pose']['distance_m']:.3f} m"
        if not d["refined"]:
            s += " unrefined"
        parts.append(s)
    n = len(parts)
    found = f"{n} marker{'s' if n != 1 else ''}: " + ", ".join(parts) if n else "no marker"
    print(f"{rec['path']} [{rec['frame']}]: {found}", file=stream)


def run(args: argparse.Namespace) -> int:
    from cfvision.vision.calibration import CameraCalibration
    from cfvision.vision.detector import MarkerDetector
    from cfvision.vision.draw import annotate

    camera = None
    if args.calib is not None:
        try:
            camera = CameraCalibration.load(args.calib)
        except (OSError, ValueError) as exc:
            print(f"cfvision detect: --calib: {exc}", file=sys.stderr)
            return 2
    try:
        MarkerDetector(args.dict, args.marker_length, camera, args.backend, target_id=args.id)
    except (TypeError, ValueError) as exc:
        print(f"cfvision detect: {exc}", file=sys.stderr)
        return 2
    out_dir = Path(args.annotate) if args.annotate else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    failures = 0
    for name in args.paths:
        path = Path(name)
        # A fresh detector per input: tracking never carries over between files.
        detector = MarkerDetector(
            args.dict, args.marker_length, camera, args.backend, target_id=args.id
        )
        writer: cv2.VideoWriter | None = None
        try:
            for index, frame in frames_of(path):
                where = f"{path} frame {index}"
                try:
                    gray = to_gray(frame, where)
                    detections = detector.detect(gray)
                except InputError as exc:
                    print(f"cfvision detect: {exc}", file=sys.stderr)
                    failures += 1
                    continue
                rec = _record(path, index, detections)
                if args.json:
                    print(json.dumps(rec), flush=True)
                else:
                    _human(rec, sys.stdout)
                if out_dir is not None:
                    drawn = annotate(
                        frame if frame.ndim == 3 else gray, detections, camera, args.marker_length
                    )
                    if path.suffix.lower() in VIDEO_SUFFIXES:
                        if writer is None:
                            h, w = drawn.shape[:2]
                            writer = cv2.VideoWriter(
                                str(out_dir / f"{path.stem}_annotated.avi"),
                                cv2.VideoWriter.fourcc(*"MJPG"),
                                25.0,
                                (w, h),
                            )
                        writer.write(drawn)
                    else:
                        cv2.imwrite(str(out_dir / f"{path.stem}_annotated.png"), drawn)
        except InputError as exc:
            print(f"cfvision detect: {exc}", file=sys.stderr)
            failures += 1
        finally:
            if writer is not None:
                writer.release()
    return 1 if failures else 0
