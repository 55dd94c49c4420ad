"""`cfvision detect PATH...`: the marker detector on images or videos, one line per frame.

    cfvision detect --sample                          # a rendered image and clip, no files needed
    cfvision detect photo.png clips/ --calib thesis   # a folder means its images and videos
    cfvision detect flight.avi --calib calib.yaml --json --annotate out/

An input that cannot be read (missing, not an image, too large, a frame too small) is
reported in one line on stderr and the others are still processed; the exit status is then 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import stat
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.commands import MAX_IMAGE_PIXELS
from cfvision.commands.errors import EXIT_USAGE, InputError, one_line
from cfvision.commands.inputs import calibration_arg, number_arg, out_dir_arg
from cfvision.commands.viewing import add_view_arguments, serve_until_interrupted, view_args

if TYPE_CHECKING:
    from cfvision.view.detections import DetectionView
    from cfvision.vision.calibration import CameraCalibration
    from cfvision.vision.detector import MarkerDetector

HELP = "detect markers in images or videos (one JSON line per frame with --json)"

VIDEO_SUFFIXES = {".avi", ".mp4", ".mkv", ".mov", ".m4v", ".mpg", ".mpeg", ".webm", ".wmv"}
# What cv2.imread decodes (OpenCV's imgcodecs), for picking a folder's images.
IMAGE_SUFFIXES = {
    ".png", ".jpg", ".jpeg", ".jpe", ".bmp", ".dib", ".tif", ".tiff", ".webp", ".pgm",
    ".ppm", ".pbm", ".pnm", ".pxm", ".sr", ".ras", ".jp2", ".exr", ".hdr", ".pic", ".avif",
}  # fmt: skip
MAX_IMAGE_FILE_BYTES = 1 << 28
SAMPLE_IMAGE_DISTANCE_M = 1.0
SAMPLE_CLIP_DISTANCES_M = (1.6, 1.4, 1.2, 1.0, 0.8, 0.6, 0.5, 0.4)
SAMPLE_FPS = 10.0
U8 = npt.NDArray[np.uint8]


class FrameError(ValueError):
    """An input (file or frame) that cannot be processed; the run goes on with the rest."""


def _calib_help() -> str:
    from cfvision.vision.calibration import BUILTIN_CALIBRATIONS

    names = "; ".join(f"{name}: {doc}" for name, (_, doc) in BUILTIN_CALIBRATIONS.items())
    return (
        "calibration for the pose: a built-in name or a file (OpenCV FileStorage YAML/XML/JSON"
        f" or thesis-style YAML; ./NAME for a file named like a built-in). Built-in: {names}"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "paths",
        nargs="*",
        metavar="PATH",
        help="images, videos, or folders of them (each folder's files, sorted by name)",
    )
    parser.add_argument(
        "--sample",
        action="store_true",
        help="also run on a rendered sample image and clip of the thesis marker (no files"
        " needed; implies --calib thesis unless --calib is given)",
    )
    parser.add_argument("--dict", default="ARUCO_MIP_36h12", help="marker dictionary")
    parser.add_argument("--calib", default=None, metavar="NAME|FILE", help=_calib_help())
    parser.add_argument("--marker-length", type=float, default=0.2, help="marker side, metres")
    parser.add_argument("--id", type=int, default=None, help="report only this marker id")
    parser.add_argument(
        "--backend", choices=("rust", "python"), default="rust", help="refinement and pose core"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per frame")
    parser.add_argument(
        "--annotate",
        default=None,
        metavar="OUT",
        help="directory for annotated frames/videos (each file written is named)",
    )
    add_view_arguments(parser, live="--view", save="--view-save")


def to_gray(frame: Any, where: str) -> U8:
    """A (H, W) uint8 view or conversion of a decoded frame; FrameError for anything else."""
    if not isinstance(frame, np.ndarray) or frame.size == 0:
        raise FrameError(f"{where}: empty frame")
    if frame.dtype != np.uint8:
        raise FrameError(f"{where}: unsupported pixel type {frame.dtype} (need 8-bit)")
    if frame.ndim == 2:
        return frame
    if frame.ndim == 3 and frame.shape[2] == 1:
        return frame[:, :, 0]
    if frame.ndim == 3 and frame.shape[2] == 3:
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    raise FrameError(f"{where}: unsupported shape {frame.shape} (need gray, BGR or BGRA)")


@dataclass
class Source:
    """One input: a file, or a rendered sample."""

    label: str  # the "path" of its records
    stem: str  # names its annotated output
    is_video: bool
    frames: Callable[[], Iterator[tuple[int, Any]]]
    truth_m: tuple[float, ...] = ()  # samples: the rendered distance of each frame
    fps: float = 25.0  # of its annotated video


@contextlib.contextmanager
def _native_stderr_quiet() -> Iterator[None]:
    """Silences what C libraries print straight to file descriptor 2 (libpng's "Not enough
    image data", FFmpeg's demuxer errors) while a file is decoded: the problem is reported
    in one line of ours instead."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # not a real file (e.g. captured)
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, fd)
        finally:
            os.close(devnull)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _regular_file(path: Path) -> None:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FrameError(f"{path}: no such file") from None
    except OSError as exc:
        raise FrameError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        # a FIFO or device would block the decoder or read forever
        raise FrameError(f"{path}: not a regular file")


def _read_image(path: Path) -> Any:
    _regular_file(path)
    size = path.stat().st_size
    if size > MAX_IMAGE_FILE_BYTES:
        raise FrameError(f"{path}: too large for an image ({size} bytes)")
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise FrameError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        with _native_stderr_quiet():
            image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        # e.g. a header claiming more pixels than OPENCV_IO_MAX_IMAGE_PIXELS
        raise FrameError(f"{path}: cannot decode ({_cv_reason(exc)})") from None
    if image is None:
        raise FrameError(f"{path}: not a readable image")
    return image


def _cv_reason(exc: cv2.error) -> str:
    text = one_line(str(exc))
    if "validateInputImageSize" in text or "CV_IO_MAX_IMAGE" in text:
        limit = os.environ.get("OPENCV_IO_MAX_IMAGE_PIXELS", MAX_IMAGE_PIXELS)
        return f"its header claims more than {limit} pixels"
    return text


def _video_frames(path: Path) -> Iterator[tuple[int, Any]]:
    _regular_file(path)
    with _native_stderr_quiet():
        cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise FrameError(f"{path}: cannot open as a video")
    try:
        index = 0
        while True:
            try:
                with _native_stderr_quiet():
                    ok, frame = cap.read()
            except cv2.error as exc:
                raise FrameError(f"{path} frame {index}: {_cv_reason(exc)}") from None
            if not ok:
                break
            yield index, frame
            index += 1
        if index == 0:
            raise FrameError(f"{path}: video has no readable frames")
    finally:
        cap.release()


def frames_of(path: Path) -> Iterator[tuple[int, Any]]:
    """(index, decoded frame) of an image (one) or a video (each)."""
    if path.suffix.lower() in VIDEO_SUFFIXES:
        yield from _video_frames(path)
        return
    yield 0, _read_image(path)


def _file_source(path: Path) -> Source:
    return Source(
        str(path), path.stem, path.suffix.lower() in VIDEO_SUFFIXES, lambda: frames_of(path)
    )


def sources_of(arg: str) -> list[Source]:
    """The inputs one PATH argument names: a file, or a folder's images and videos."""
    path = Path(arg)
    if not path.is_dir():
        return [_file_source(path)]
    try:
        entries = sorted(path.iterdir())
    except OSError as exc:
        raise FrameError(f"{path}: cannot list ({exc.strerror or exc})") from None
    media = [
        p for p in entries if p.suffix.lower() in IMAGE_SUFFIXES | VIDEO_SUFFIXES and not p.is_dir()
    ]
    if not media:
        raise FrameError(f"{path}: directory has no images or videos")
    return [_file_source(p) for p in media]


def sample_sources(camera: CameraCalibration, dictionary: str, marker_id: int) -> list[Source]:
    """A rendered image and clip of the marker (the simulator's renderer, the given lens),
    with the true distance of each frame, so detection can be tried without any file."""
    from cfvision.sim.camera.effects import Effects
    from cfvision.sim.camera.render import marker_pose_facing, render_marker_view
    from cfvision.sim.camera.scene import MarkerSpec

    try:
        marker = MarkerSpec(dictionary=dictionary, marker_id=marker_id)
    except ValueError as exc:
        raise InputError(f"--sample: {exc}") from None
    effects = Effects(noise_sigma=2.0, blur_sigma_px=0.6)

    def render(distance_m: float, yaw_deg: float, seed: int) -> U8:
        R, t = marker_pose_facing(distance_m, yaw_deg=yaw_deg, offset_C_m=(0.05, 0.02))
        try:
            image, _ = render_marker_view(
                R, t, calibration=camera, marker=marker, effects=effects, seed=seed
            )
        except ValueError as exc:  # e.g. a calibration the renderer cannot draw
            raise InputError(f"--sample: {exc}") from None
        return image

    image = render(SAMPLE_IMAGE_DISTANCE_M, 20.0, 1)
    clip = [
        render(d, 25.0 * (1.0 - k / len(SAMPLE_CLIP_DISTANCES_M)), 2 + k)
        for k, d in enumerate(SAMPLE_CLIP_DISTANCES_M)
    ]
    return [
        Source("sample:image", "sample", False, lambda: iter([(0, image)]),
               (SAMPLE_IMAGE_DISTANCE_M,)),
        Source("sample:clip", "sample_clip", True, lambda: enumerate(clip),
               SAMPLE_CLIP_DISTANCES_M, SAMPLE_FPS),
    ]  # fmt: skip


def _record(label: str, index: int, detections: list[Any]) -> dict[str, Any]:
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
    return {"path": label, "frame": index, "detections": out}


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
    truth = rec.get("truth")
    suffix = f" (rendered at {truth['distance_m']:.3f} m)" if truth else ""
    n = len(parts)
    found = f"{n} marker{'s' if n != 1 else ''}: " + ", ".join(parts) if n else "no marker"
    print(f"{rec['path']} [{rec['frame']}]: {found}{suffix}", file=stream)


def _check_args(args: argparse.Namespace) -> None:
    if not args.paths and not args.sample:
        raise InputError("give at least one PATH, or --sample to try a rendered image and clip")
    number_arg(args.marker_length, "--marker-length", 0.0, 100.0, lo_open=True)
    if args.id is not None and args.id < 0:
        raise InputError(f"--id: must be >= 0, got {args.id}")
    if args.annotate is not None:
        out_dir_arg(args.annotate, "--annotate")
    view_args(args.view, args.view_save, "--view", "--view-save")


# The detector's argument names -> the options that set them.
_OPTION_OF = {"dictionary": "--dict", "target_id": "--id", "marker_length_m": "--marker-length"}


class _Annotator:
    """Writes annotated frames under OUT (made on the first write), one name per input."""

    def __init__(
        self, out_dir: Path, camera: CameraCalibration | None, marker_length_m: float
    ) -> None:
        self.out_dir = out_dir
        self.camera = camera
        self.marker_length_m = marker_length_m
        self._used: set[str] = set()
        self._writer: cv2.VideoWriter | None = None
        self.path: Path | None = None

    def begin(self, source: Source) -> None:
        name = f"{source.stem}_annotated{'.avi' if source.is_video else '.png'}"
        n = 2
        while name in self._used:  # a.png and a.jpg, or two folders' a.png
            name = f"{source.stem}_annotated-{n}{'.avi' if source.is_video else '.png'}"
            n += 1
        self._used.add(name)
        self.path = self.out_dir / name
        self._is_video = source.is_video
        self._fps = source.fps

    def write(self, frame: Any, gray: U8, detections: list[Any]) -> None:
        from cfvision.vision.draw import annotate

        assert self.path is not None
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(
                f"--annotate {self.out_dir}: cannot create ({exc.strerror or exc})"
            ) from None
        base = frame if frame.ndim == 3 and frame.shape[2] in (3, 4) else gray
        if base.ndim == 3 and base.shape[2] == 4:
            base = cv2.cvtColor(base, cv2.COLOR_BGRA2BGR)
        drawn = annotate(base, detections, self.camera, self.marker_length_m)
        if self._is_video:
            if self._writer is None:
                h, w = drawn.shape[:2]
                self._writer = cv2.VideoWriter(
                    str(self.path), cv2.VideoWriter.fourcc(*"MJPG"), self._fps, (w, h)
                )
                if not self._writer.isOpened():
                    raise InputError(f"--annotate: cannot write {self.path}")
            self._writer.write(drawn)
        elif not cv2.imwrite(str(self.path), drawn):
            raise InputError(f"--annotate: cannot write {self.path}")

    def end(self) -> Path | None:
        """The file written for this input (None: nothing was)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        written = self.path if self.path is not None and self.path.exists() else None
        self.path = None
        return written


def _quiet_opencv() -> None:
    """OpenCV logs its own warnings for unreadable files; each input's problem is reported
    here in one line instead (what C libraries print directly: `_native_stderr_quiet`)."""
    with contextlib.suppress(AttributeError):  # an OpenCV built without its logging module
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


def run(args: argparse.Namespace) -> int:
    from cfvision.vision.calibration import CameraCalibration
    from cfvision.vision.detector import MarkerDetector

    _check_args(args)
    _quiet_opencv()
    camera = None
    if args.calib is not None:
        camera = calibration_arg(args.calib)
    elif args.sample:
        camera = CameraCalibration.default()

    def new_detector() -> MarkerDetector:
        try:
            return MarkerDetector(
                args.dict, args.marker_length, camera, args.backend, target_id=args.id
            )
        except (TypeError, ValueError) as exc:
            name, _, rest = str(exc).partition(":")
            if name in _OPTION_OF:
                raise InputError(f"{_OPTION_OF[name]}:{rest}") from None
            raise InputError(str(exc)) from None

    new_detector()  # the options, checked before any input is read
    sources: list[Source] = []
    failures = 0
    if args.sample:
        assert camera is not None
        sources += sample_sources(camera, args.dict, 24 if args.id is None else args.id)
    for name in args.paths:
        try:
            sources += sources_of(name)
        except FrameError as exc:
            print(f"cfvision detect: {exc}", file=sys.stderr)
            failures += 1
    annotator = None
    if args.annotate is not None:
        annotator = _Annotator(Path(args.annotate), camera, args.marker_length)
    view = _open_view(args, camera)
    try:
        for source in sources:
            failures += _process(source, new_detector(), camera, annotator, args.json, view)
    finally:
        if view is not None and view.recording.uri is None:
            view.close()
    if view is not None and view.recording.uri is not None:
        with contextlib.suppress(KeyboardInterrupt):
            serve_until_interrupted(view.recording.uri, "cfvision detect")
        view.close()
    return EXIT_USAGE if failures else 0


def _open_view(args: argparse.Namespace, camera: CameraCalibration | None) -> DetectionView | None:
    """The Rerun view of the detections (--view, --view-save), or None."""
    if not args.view and args.view_save is None:
        return None
    from cfvision.view.detections import DetectionView
    from cfvision.view.recording import open_recording

    recording = open_recording("detect", serve=args.view, save=args.view_save)
    return DetectionView(recording, camera, args.marker_length)


def _process(
    source: Source,
    detector: MarkerDetector,
    camera: CameraCalibration | None,
    annotator: _Annotator | None,
    as_json: bool,
    view: DetectionView | None = None,
) -> int:
    """Runs one input (a fresh detector: tracking never carries over between inputs);
    returns 1 if it failed (its first error reported, later ones counted), else 0."""
    first_error = ""
    errors = 0
    frames = 0
    if annotator is not None:
        annotator.begin(source)
    try:
        for index, frame in source.frames():
            frames += 1
            where = f"{source.label} frame {index}"
            try:
                gray = to_gray(frame, where)
                if camera is not None and (gray.shape[1], gray.shape[0]) != camera.image_size:
                    w, h = camera.image_size
                    raise FrameError(
                        f"{where}: {gray.shape[1]}x{gray.shape[0]} pixels, but the calibration"
                        f" is for {w}x{h} (leave out --calib for corners only)"
                    )
                detections = detector.detect(gray)
            except (FrameError, ValueError, TypeError) as exc:
                errors += 1
                if not first_error:
                    first_error = str(exc)
                    if not first_error.startswith(source.label):
                        first_error = f"{where}: {first_error}"
                    print(f"cfvision detect: {one_line(first_error)}", file=sys.stderr)
                continue
            rec = _record(source.label, index, detections)
            if index < len(source.truth_m):
                rec["truth"] = {"distance_m": source.truth_m[index]}
            if annotator is not None:
                annotator.write(frame, gray, detections)
                rec["annotated"] = str(annotator.path)
            if view is not None:
                view.frame(source.label, index, gray, detections)
            if as_json:
                print(json.dumps(rec), flush=True)
            else:
                _human(rec, sys.stdout)
    except FrameError as exc:
        errors += 1
        if not first_error:
            print(f"cfvision detect: {one_line(str(exc))}", file=sys.stderr)
        elif errors > 1:
            print(f"cfvision detect: {source.label}: {one_line(str(exc))}", file=sys.stderr)
        return 1
    finally:
        written = annotator.end() if annotator is not None else None
        if written is not None and not as_json:
            print(f"annotated: {written}")
    if errors > 1:
        print(
            f"cfvision detect: {source.label}: {errors} of {frames} frames failed"
            f" (the first is above)",
            file=sys.stderr,
        )
    return 1 if errors else 0
