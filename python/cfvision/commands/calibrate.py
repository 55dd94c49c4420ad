"""`cfvision calibrate`: a camera's intrinsics from views of a ChArUco board.

SOURCE is a camera index, a video file, a folder of images, or `sim` (the simulator's camera
looking at the board, `sim.camera.board`). From a live source (camera, video, sim) a view is
kept only when it adds coverage or a new tilt (`vision.lens_fit.ViewCollector`), up to
`--views`; a folder's images are all used. The fit is refused, with the reason and nothing
written, when it is poor (`vision.lens_fit.refusals`) unless `--force`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cfvision.commands.errors import EXIT_OK, EXIT_USAGE, InputError, one_line
from cfvision.commands.inputs import (
    board_squares,
    calibration_arg,
    labelled_frames,
    number_arg,
    seed_arg,
)

if TYPE_CHECKING:
    from cfvision.vision.calibration import CameraCalibration
    from cfvision.vision.charuco import CharucoSpec
    from cfvision.vision.lens_fit import LensFit, ViewCollector

HELP = "calibrate a camera from views of a ChArUco board (camera, video, image folder or sim)"

MODELS = ("brown5", "rational", "fisheye")
COEFF_NAMES = {
    "brown5": ("k1", "k2", "p1", "p2", "k3"),
    "rational": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    "fisheye": ("k1", "k2", "k3", "k4"),
}
OUT_SUFFIXES = (".yaml", ".yml", ".xml", ".json")
# A camera is read until this many frames when --max-frames is not given (about 100 s at 30 fps);
# the simulator renders at most this many frames per view asked for.
CAMERA_MAX_FRAMES = 3000
SIM_FRAMES_PER_VIEW = 10
MIN_FIT_VIEWS = 3  # what cv2.calibrateCamera needs at the least


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "source",
        metavar="SOURCE",
        help="camera index (0), video file, folder of images, or 'sim' (the simulator's camera)",
    )
    parser.add_argument(
        "--charuco",
        metavar="ROWSxCOLS",
        type=board_squares,
        required=True,
        help="the board's squares, as printed by cfvision marker --charuco",
    )
    parser.add_argument("--square-mm", type=float, default=30.0, help="side of a square")
    parser.add_argument("--marker-mm", type=float, default=22.0, help="side of a marker")
    parser.add_argument("--dict", default="ARUCO_MIP_36h12", help="the board's marker dictionary")
    parser.add_argument(
        "--model",
        choices=MODELS,
        default="brown5",
        help="lens model: brown5 (k1 k2 p1 p2 k3, what cfvision flies with), rational "
        "(OpenCV's 8 coefficients) or fisheye (equidistant, 4)",
    )
    parser.add_argument(
        "--out",
        metavar="FILE",
        default="calib.yaml",
        help="OpenCV FileStorage file to write, replaced if it exists (.yaml, .yml, .xml, .json)",
    )
    parser.add_argument("--views", type=int, default=25, help="views to collect from a live source")
    parser.add_argument(
        "--max-frames",
        type=int,
        default=None,
        help=f"frames to look at from a live source (default: a camera {CAMERA_MAX_FRAMES}, "
        f"a video all, sim {SIM_FRAMES_PER_VIEW} per view)",
    )
    parser.add_argument("--min-views", type=int, default=10, help="fewer views are refused")
    parser.add_argument(
        "--min-coverage",
        type=float,
        default=40.0,
        help="percent of the frame's 8x6 cells the corners must reach",
    )
    parser.add_argument(
        "--max-rms", type=float, default=0.8, help="largest RMS reprojection error, px"
    )
    parser.add_argument(
        "--force", action="store_true", help="write the calibration even when it is refused"
    )
    parser.add_argument("--save-views", metavar="DIR", help="save each kept view as a PNG here")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    sim = parser.add_argument_group("sim source")
    sim.add_argument(
        "--sim-lens",
        metavar="NAME|FILE",
        default=None,
        help="the simulated camera's lens (a calibration file or built-in name); "
        "default: the simulator's camera (thesis_whole_frame)",
    )
    sim.add_argument("--noise", type=float, default=2.0, help="sensor noise sigma, grey levels")
    sim.add_argument("--blur", type=float, default=0.0, help="optical blur sigma, px")
    sim.add_argument("--max-tilt-deg", type=float, default=45.0, help="board tilt limit")
    sim.add_argument("--seed", type=int, default=0, help="seed of the poses and the noise")


# --- sources ------------------------------------------------------------------------------
def _sim_frames(
    args: argparse.Namespace, spec: CharucoSpec, truth: CameraCalibration
) -> Iterator[tuple[str, Any]]:
    from cfvision.sim.camera.board import BoardRenderer, BoardViewSettings

    try:
        settings = BoardViewSettings(
            noise_sigma=args.noise, blur_sigma_px=args.blur, max_tilt_deg=args.max_tilt_deg
        )
        renderer = BoardRenderer(truth, spec, settings, seed=args.seed)
    except ValueError as exc:
        raise InputError(f"sim: {exc}") from None
    for k, (image, _, _) in enumerate(renderer.views()):
        yield f"sim frame {k}", image


def _camera_frames(index: int) -> Iterator[tuple[str, Any]]:
    from cfvision.camera.capture import VideoCaptureSource

    try:
        source = VideoCaptureSource(index)
    except ValueError as exc:
        raise InputError(f"SOURCE: {exc}") from None
    try:
        k = 0
        while True:
            image = source.read()
            if image is None:
                return
            yield f"camera {index} frame {k}", image
            k += 1
    finally:
        source.release()


def _is_folder(arg: str) -> bool:
    return Path(arg).is_dir()


# --- the run ------------------------------------------------------------------------------
def _spec(args: argparse.Namespace) -> CharucoSpec:
    from cfvision.vision.charuco import BoardError, CharucoSpec

    try:
        return CharucoSpec(args.dict, args.charuco, args.square_mm, args.marker_mm)
    except BoardError as exc:
        raise InputError(str(exc)) from None


def _check_args(args: argparse.Namespace) -> None:
    out = Path(args.out)
    if out.suffix.lower() not in OUT_SUFFIXES:
        raise InputError(f"--out: a {', '.join(OUT_SUFFIXES)} file, got {out.name!r}")
    if out.is_dir():
        raise InputError(f"--out: {out} is a folder; give a file name such as calib.yaml")
    if args.views < MIN_FIT_VIEWS:
        raise InputError(f"--views: at least {MIN_FIT_VIEWS}, got {args.views}")
    if args.max_frames is not None and args.max_frames < 1:
        raise InputError(f"--max-frames: at least 1, got {args.max_frames}")
    if args.min_views < MIN_FIT_VIEWS:
        raise InputError(
            f"--min-views: at least {MIN_FIT_VIEWS} (a fit needs them), got {args.min_views}"
        )
    number_arg(args.min_coverage, "--min-coverage", 0.0, 100.0)
    number_arg(args.max_rms, "--max-rms", 0.0, lo_open=True)
    if args.source == "sim":
        number_arg(args.noise, "--noise", 0.0, 255.0)
        number_arg(args.blur, "--blur", 0.0, 20.0)
    seed_arg(args.seed)


def _collect(
    args: argparse.Namespace, spec: CharucoSpec, truth: CameraCalibration | None
) -> ViewCollector:
    import cv2

    from cfvision.camera.capture import to_gray
    from cfvision.vision.lens_fit import ViewCollector

    src = args.source
    live = not _is_folder(src)
    if src == "sim":
        assert truth is not None
        frames = _sim_frames(args, spec, truth)
        limit = args.max_frames or SIM_FRAMES_PER_VIEW * args.views
    elif src.strip().isdigit():
        frames = _camera_frames(int(src))
        limit = args.max_frames or CAMERA_MAX_FRAMES
    else:
        frames = labelled_frames(src)
        limit = args.max_frames or sys.maxsize
    save = Path(args.save_views) if args.save_views else None
    if save is not None:
        save.mkdir(parents=True, exist_ok=True)
    collector = ViewCollector(spec, keep_all=not live)
    progress = sys.stderr
    try:
        for label, frame in frames:
            try:
                gray = to_gray(np.asarray(frame))
                verdict = collector.offer(gray, label)
            except ValueError as exc:
                raise InputError(f"SOURCE: {one_line(str(exc))}") from None
            if verdict == "kept":
                n = len(collector.views)
                view = collector.views[-1]
                print(
                    f"view {n}{f'/{args.views}' if live else ''} kept ({label}): "
                    f"{len(view.ids)} corners, coverage {100 * collector.coverage():.0f} %",
                    file=progress,
                    flush=True,
                )
                if save is not None:
                    cv2.imwrite(str(save / f"view_{n:03d}.png"), gray)
            if live and (len(collector.views) >= args.views or collector.frames_seen >= limit):
                break
    except KeyboardInterrupt:
        print("interrupted: calibrating with the views so far", file=progress)
    return collector


def run(args: argparse.Namespace) -> int:
    from cfvision.vision.lens_fit import FitError, Limits, fit_lens, refusals, refusals_before_fit

    _check_args(args)
    spec = _spec(args)
    truth = None
    if args.source == "sim":
        if args.sim_lens is not None:
            truth = calibration_arg(args.sim_lens, "--sim-lens")
        else:
            from cfvision.sim.camera.camera import SimCameraConfig

            truth = SimCameraConfig().calibration()
    elif not args.source.strip().isdigit() and not Path(args.source).exists():
        raise InputError(f"SOURCE: no such file or folder {args.source!r} (or a camera index, sim)")
    limits = Limits(args.min_views, args.min_coverage / 100.0, args.max_rms)
    started = time.monotonic()
    collector = _collect(args, spec, truth)
    board_text = f"{spec.rows}x{spec.cols} {args.dict}"
    if collector.frames_with_board == 0:
        raise InputError(
            f"SOURCE: no ChArUco board {board_text} found in any of the "
            f"{collector.frames_seen} frames (check --charuco and --dict)"
        )
    # --force cannot help where no fit is possible (min_views >= MIN_FIT_VIEWS always)
    early = refusals_before_fit(len(collector.views), limits)
    if early and (not args.force or len(collector.views) < MIN_FIT_VIEWS):
        return _refused(args, early, None)
    assert collector.image_size is not None
    try:
        fit = fit_lens(
            spec, collector.views, collector.image_size, args.model, collector.coverage()
        )
    except FitError as exc:
        raise InputError(str(exc)) from None
    reasons = refusals(fit, limits)
    summary = _summary(args, spec, collector, fit, truth, time.monotonic() - started)
    if reasons and not args.force:
        return _refused(args, reasons, summary)
    out = Path(args.out)
    try:
        _write(out, fit, spec, args.dict)
    except OSError as exc:
        raise InputError(f"--out: cannot write {out}: {exc.strerror or exc}") from None
    summary.update(accepted=not reasons, refused=reasons, written=str(out))
    if args.json:
        print(json.dumps(summary))
    else:
        _print_text(summary)
        for r in reasons:
            print(f"warning: {r} (written anyway: --force)")
        print(f"wrote {out}")
    return EXIT_OK


def _refused(args: argparse.Namespace, reasons: list[str], summary: dict[str, Any] | None) -> int:
    if summary is not None:
        summary.update(accepted=False, refused=reasons, written=None)
        if args.json:
            print(json.dumps(summary))
        else:
            _print_text(summary)
    elif args.json:
        print(json.dumps({"accepted": False, "refused": reasons, "written": None}))
    print(
        f"cfvision calibrate: refused, nothing written: {'; '.join(reasons)} "
        "(--force writes it anyway)",
        file=sys.stderr,
    )
    return EXIT_USAGE


def _finite(value: float) -> float | None:
    return round(value, 3) if math.isfinite(value) else None


def _summary(
    args: argparse.Namespace,
    spec: CharucoSpec,
    collector: ViewCollector,
    fit: LensFit,
    truth: CameraCalibration | None,
    elapsed_s: float,
) -> dict[str, Any]:
    K = fit.camera_matrix
    out: dict[str, Any] = {
        "source": args.source,
        "model": fit.model,
        "image_width": fit.image_size[0],
        "image_height": fit.image_size[1],
        "rms_px": round(fit.rms_px, 4),
        "views_used": len(fit.per_view_rms_px),
        "frames_seen": collector.frames_seen,
        "frames_with_board": collector.frames_with_board,
        "corners_used": fit.points,
        "coverage": round(fit.coverage, 4),
        "fx": round(float(K[0, 0]), 4),
        "fy": round(float(K[1, 1]), 4),
        "cx": round(float(K[0, 2]), 4),
        "cy": round(float(K[1, 2]), 4),
        "distortion": [float(f"{c:.6g}") for c in fit.dist_coeffs],
        "distortion_names": list(COEFF_NAMES[fit.model]),
        "per_view_rms_px": [
            {"view": label, "rms_px": round(e, 4)}
            for label, e in zip(fit.labels, fit.per_view_rms_px, strict=True)
        ],
        "invertible_radius_px": _finite(fit.invertible_radius_px),
        "frame_corner_radius_px": round(fit.frame_corner_radius_px, 3),
        "folds_inside_frame": fit.folds_inside_frame,
        "board": {
            "dictionary": args.dict,
            "rows": spec.rows,
            "cols": spec.cols,
            "square_mm": spec.square_mm,
            "marker_mm": spec.marker_mm,
        },
        "elapsed_s": round(elapsed_s, 2),
    }
    if truth is not None:
        out["sim_truth"] = {
            "fx": truth.fx,
            "fy": truth.fy,
            "cx": truth.cx,
            "cy": truth.cy,
            "skew": truth.skew,
            "distortion": [float(c) for c in truth.dist_coeffs],
            "fx_error_pct": round(100.0 * (float(K[0, 0]) / truth.fx - 1.0), 4),
            "fy_error_pct": round(100.0 * (float(K[1, 1]) / truth.fy - 1.0), 4),
        }
    return out


def _print_text(s: dict[str, Any]) -> None:
    print(
        f"{s['model']} from {s['views_used']} views ({s['corners_used']} corners, "
        f"{s['frames_seen']} frames), coverage {100 * s['coverage']:.0f} %, "
        f"{s['image_width']}x{s['image_height']}"
    )
    print(f"  fx {s['fx']:.3f}  fy {s['fy']:.3f}  cx {s['cx']:.3f}  cy {s['cy']:.3f}")
    coeffs = "  ".join(
        f"{n} {c:.6g}" for n, c in zip(s["distortion_names"], s["distortion"], strict=True)
    )
    print(f"  distortion {coeffs}")
    worst = max(s["per_view_rms_px"], key=lambda v: v["rms_px"])
    print(f"  RMS {s['rms_px']:.3f} px (worst view {worst['rms_px']:.3f} px: {worst['view']})")
    if s["invertible_radius_px"] is None:
        print(
            f"  one-to-one everywhere (the frame's corners: {s['frame_corner_radius_px']:.0f} px)"
        )
    else:
        where = "inside" if s["folds_inside_frame"] else "beyond"
        print(
            f"  one-to-one to {s['invertible_radius_px']:.0f} px from the principal point, "
            f"{where} the frame's corners ({s['frame_corner_radius_px']:.0f} px)"
        )
    truth = s.get("sim_truth")
    if truth is not None:
        print(
            f"  sim truth: fx {truth['fx']:.3f} ({truth['fx_error_pct']:+.3f} %)  "
            f"fy {truth['fy']:.3f} ({truth['fy_error_pct']:+.3f} %)  "
            f"cx {truth['cx']:.3f}  cy {truth['cy']:.3f}"
        )


def _write(path: Path, fit: LensFit, spec: CharucoSpec, dictionary: str) -> None:
    """The OpenCV FileStorage file `vision.calibration` reads (the format follows the
    extension), written whole or not at all."""
    import cv2

    fs = cv2.FileStorage(path.suffix.lower(), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("calibration_time", time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    fs.write("model", fit.model)
    fs.write("image_width", int(fit.image_size[0]))
    fs.write("image_height", int(fit.image_size[1]))
    fs.write("camera_matrix", np.ascontiguousarray(fit.camera_matrix))
    fs.write("distortion_coefficients", fit.dist_coeffs.reshape(1, -1).copy())
    fs.write("rms_px", float(fit.rms_px))
    fs.write("views_used", len(fit.per_view_rms_px))
    fs.write("coverage", float(fit.coverage))
    fs.write("per_view_rms_px", np.asarray(fit.per_view_rms_px, dtype=np.float64).reshape(-1, 1))
    if math.isfinite(fit.invertible_radius_px):
        fs.write("invertible_radius_px", float(fit.invertible_radius_px))
    fs.write("frame_corner_radius_px", float(fit.frame_corner_radius_px))
    fs.write("board_dictionary", dictionary)
    fs.write("board_rows", spec.rows)
    fs.write("board_cols", spec.cols)
    fs.write("board_square_mm", float(spec.square_mm))
    fs.write("board_marker_mm", float(spec.marker_mm))
    text = fs.releaseAndGetString()
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
